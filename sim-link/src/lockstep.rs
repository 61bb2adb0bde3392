//! The lockstep runner: the whole system in one thread on simulated time, running the very
//! nodes the daemons run — [`Station`] on the ground, [`VehicleNode`] on board — with bytes
//! both ways through a [`LinkChannel`] per direction.
//!
//! One fixed pipeline per 1 kHz tick (Crazyflie `stabilizer.c` style):
//!
//! 1. mocap (or, for the ideal profile, the exact pose every 10th tick) → `Station::handle_pose`
//!    (pose filter, ground law, mission);
//! 2. `Station::poll_transmit` (setpoints at 50 Hz, commands with retry, heartbeats) → uplink;
//!    frames due now → `VehicleNode::handle_bytes`;
//! 3. IMU → `VehicleNode::tick` (supervisor, hold, air law, (14), mixer) → duties;
//!    `VehicleNode::poll_transmit` (telemetry, acks, heartbeats) → downlink; frames due now →
//!    `Station::handle_bytes`;
//! 4. perturbation (17) at mission time, held for the millisecond;
//! 5. ten 0.1 ms RK4 plant steps: duty → thrust → motor lag → unmix → rigid body (1).
//!
//! The mission is the ground daemon's: wait for pose → arm → fly the scenario → land → disarm.
//! Metrics and samples compare the plant with the scenario's reference at *mission time*
//! (t = 0 when the arm is acknowledged and the scenario starts, as in the paper's figures) over
//! [0, duration]; the perturbation acts over the same window. Before take-off and while landing
//! only the crash check runs. Deterministic for a given seed; no allocation inside the loop by
//! the simulator itself (the sample buffer is reserved up front).

use std::time::{Duration, Instant};

use ground::gains::GroundGains;
use ground::law::GroundLaw;
use ground::pose_filter::{PoseFilter, PoseFilterParams, PoseMeasurement};
use ground::scenario::{Perturbation, Scenario};
use ground::waveform::Signal;
use ground::station::{MissionPhase, Station, StationConfig};
use nalgebra::Vector3;
use onboard::backend::ImuSample as OnboardImu;
use onboard::vehicle_node::{NodeConfig, VehicleNode};
use protocol::{FailsafeState, MAX_FRAME_LEN};

pub use crate::disturbance::delta_at;
use crate::disturbance::{Delta, PerturbationEval, signal_value, wrench};
use crate::link_channel::{DOWNLINK_STREAM, LinkChannel, UPLINK_STREAM};
use crate::metrics::{AIRBORNE_Z_M, LinkCounts, Metrics, MetricsAccumulator, Sample};
use crate::plant::{Airframe, MotorLag, RigidBody, RigidBodyParams, RigidState, VehicleAirframe};
use crate::profile::Profile;
use crate::sensors::{Imu, Mocap};
use onboard::vehicle::VehicleParams;

/// Control (onboard) rate [Hz].
pub const CONTROL_HZ: u32 = 1000;
/// Plant steps per control tick (10 kHz physics).
pub const PLANT_SUBSTEPS: u32 = 10;
/// Control ticks per exact pose handed to the ground in the ideal profile (100 Hz).
pub const EXACT_POSE_DIVIDER: u64 = 10;
/// Control ticks per recorded sample (100 Hz, counted in mission time).
pub const SAMPLE_DIVIDER: u64 = 10;
/// Simulated time allowed beyond the scenario for waiting for pose, arming, landing and
/// disarming before the run is cut off [s].
pub const MISSION_MARGIN_S: f64 = 60.0;

/// The gate (16) factor of a perturbation channel at `t`: the product of its `gate`
/// and `rise` factors (1 if it has none).
pub fn gate_of(signal: &Signal, t: f64) -> f64 {
    match signal {
        Signal::Gate { .. } | Signal::Rise { .. } => signal_value(signal, t),
        Signal::Product { factors } => factors.iter().map(|f| gate_of(f, t)).product(),
        Signal::Sum { terms } => terms.iter().map(|f| gate_of(f, t)).fold(0.0, f64::max),
        _ => 1.0,
    }
}

/// True when the signal is exactly zero at 1001 points spread over `duration_s`.
pub fn is_zero(signal: &Signal, duration_s: f64) -> bool {
    (0..=1000).all(|i| signal.value(duration_s * i as f64 / 1000.0) == 0.0)
}

/// Channels of a perturbation in β order (z, ψ, x, y, θ, φ).
pub fn beta_order(p: &Perturbation) -> [&Signal; 6] {
    [&p.z, &p.psi, &p.x, &p.y, &p.theta, &p.phi]
}

/// Settings of one lockstep flight.
#[derive(Debug, Clone)]
pub struct FlightConfig {
    /// The mission.
    pub scenario: Scenario,
    /// Realism profile.
    pub profile: Profile,
    /// Seed of every random source.
    pub seed: u64,
    /// The vehicle, as both the onboard software and the plant see it (the profile's motor lag
    /// replaces its `motor_time_constant_s`, see [`FlightConfig::vehicle`]).
    pub vehicle: VehicleParams,
    /// Rigid-body parameters of the simulated vehicle (derived from `vehicle`).
    pub body: RigidBodyParams,
    /// Record 100 Hz samples (needed for CSV and figures; metrics do not need them).
    pub record: bool,
}

/// How far the ground's mission got.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionOutcome {
    /// Phase when the run ended (`done` after a full mission).
    pub phase: MissionPhase,
    /// Simulated time at which the arm was acknowledged and the scenario began [s]
    /// (`None`: it never started, and the metrics cover nothing).
    pub takeoff_at_s: Option<f64>,
    /// Simulated time when the run ended [s] (take-off wait and landing included).
    pub end_s: f64,
    /// Time of the scenario window the vehicle's failsafe spent in `hold` [s].
    pub hold_s: f64,
    /// Time of the scenario window the vehicle's failsafe spent in `level-descend` [s].
    pub level_s: f64,
}

/// Result of a flight.
#[derive(Debug, Clone)]
pub struct FlightResult {
    /// The figures of merit; `link` counts the uplink (ground → vehicle), `sim_s` the mission
    /// seconds of the scenario flown.
    pub metrics: Metrics,
    /// Downlink (vehicle → ground) counts.
    pub downlink: LinkCounts,
    /// The mission as the ground saw it.
    pub mission: MissionOutcome,
    /// 100 Hz samples over the scenario window (empty unless `record`).
    pub samples: Vec<Sample>,
}

fn onboard_imu(at: Duration, e: &crate::sensors::ImuSample, accel: Vector3<f64>) -> OnboardImu {
    OnboardImu {
        at,
        euler: [e.phi, e.theta, e.psi],
        euler_rates: [e.phi_rate, e.theta_rate, e.psi_rate],
        accel: accel.into(),
    }
}

/// Runs one flight: the ground's whole mission, or until a crash, or [`MISSION_MARGIN_S`]
/// past the scenario's length.
pub fn fly(
    cfg: &FlightConfig,
    airframe: &dyn Airframe,
    node: &mut VehicleNode,
    station: &mut Station,
) -> FlightResult {
    let wall_start = Instant::now();
    let scenario = &cfg.scenario;
    let profile = &cfg.profile;
    let duration = scenario.duration_s;
    let dt_ctrl = 1.0 / f64::from(CONTROL_HZ);
    let dt_plant = dt_ctrl / f64::from(PLANT_SUBSTEPS);
    let max_ticks = ((duration + MISSION_MARGIN_S) * f64::from(CONTROL_HZ)).round() as u64;
    let window_ticks = (duration * f64::from(CONTROL_HZ)).round() as u64;

    // Start at rest on the floor below the trajectory's start point, disarmed.
    let r0 = scenario.reference.sample(0.0);
    let start = RigidState::at_rest(Vector3::new(r0.x[0], r0.y[0], 0.0), r0.psi[0]);
    let mut body = RigidBody::new(cfg.body, start);
    let mut lag = MotorLag::new(profile.motor_lag_s, dt_plant);
    let mut imu = Imu::new(profile.imu, cfg.seed);
    let mut uplink = LinkChannel::new(profile.link, cfg.seed, UPLINK_STREAM);
    let mut downlink = LinkChannel::new(profile.link, cfg.seed, DOWNLINK_STREAM);
    let mut mocap = (!profile.mocap.exact).then(|| Mocap::new(profile.mocap, cfg.seed));
    let gravity = Vector3::new(0.0, 0.0, cfg.body.gravity);

    let channels = beta_order(&scenario.perturbation);
    let mut perturbation = PerturbationEval::new(&scenario.perturbation);
    let perturbed = channels.map(|s| !is_zero(s, duration));
    let mut acc = MetricsAccumulator::new(perturbed);
    let mut samples = Vec::with_capacity(if cfg.record {
        (window_ticks / SAMPLE_DIVIDER + 1) as usize
    } else {
        0
    });
    let mut tx = [0u8; MAX_FRAME_LEN];
    let mut prev_vel = start.vel;
    let mut takeoff_tick: Option<u64> = None;
    let mut flown_ticks = 0u64;
    let (mut hold_ticks, mut level_ticks) = (0u64, 0u64);
    let mut last_tick = 0u64;

    for k in 0..=max_ticks {
        last_tick = k;
        let now = Duration::from_millis(k);
        let state = *body.state();
        let euler = state.euler();

        // 1. Pose to the ground.
        match &mut mocap {
            None if k % EXACT_POSE_DIVIDER == 0 => {
                let meas = PoseMeasurement {
                    pos: state.pos,
                    psi: euler.psi,
                    captured_at: now,
                };
                station.handle_pose(meas, now);
            }
            None => {}
            Some(m) => {
                if let Some(s) = m.update(now, &state) {
                    let meas = PoseMeasurement {
                        pos: s.pos,
                        psi: s.psi,
                        captured_at: s.captured_at,
                    };
                    station.handle_pose(meas, now);
                }
            }
        }

        // 2. Uplink.
        while let Some(n) = station.poll_transmit(now, &mut tx) {
            uplink.send(now, &tx[..n]);
        }
        uplink.poll(now, |bytes| node.handle_bytes(bytes, now));

        // 3. Onboard at 1 kHz, then the downlink.
        let reading = imu.read_euler(&euler);
        let specific = state.attitude().inverse() * ((state.vel - prev_vel) / dt_ctrl - gravity);
        prev_vel = state.vel;
        let act = node.tick(Some(&onboard_imu(now, &reading, specific)), now);
        while let Some(n) = node.poll_transmit(now, &mut tx) {
            downlink.send(now, &tx[..n]);
        }
        downlink.poll(now, |bytes| station.handle_bytes(bytes, now));
        // Nobody logs in the simulator; keep the queues from growing.
        while station.poll_event().is_some() {}
        while node.poll_event().is_some() {}

        // Mission time in whole ticks; the ack arrives on a tick, so this is exact.
        if takeoff_tick.is_none() && station.mission_time(now).is_some() {
            takeoff_tick = Some(k);
        }
        let mission_tick = takeoff_tick.map(|s| k - s).filter(|m| *m <= window_ticks);
        let t = mission_tick.map_or(0.0, |m| m as f64 * dt_ctrl);
        let delta = match mission_tick {
            Some(_) => perturbation.at(t),
            None => Delta::default(),
        };

        if let Some(m) = mission_tick {
            flown_ticks = m;
            match node.failsafe_state() {
                FailsafeState::Nominal => {}
                FailsafeState::Hold => hold_ticks += 1,
                FailsafeState::LevelDescend => level_ticks += 1,
            }
            let pwm_pct = act.duty.map(|d| 100.0 * d);
            // Only the reference altitude is needed every tick; the full sample (four signals,
            // derivatives 0..=4 each) only at the 100 Hz sample ticks. Same formulas, so the
            // same value as `sample(t).z[0]`.
            let ref_airborne = signal_value(&scenario.reference.z, t) <= -AIRBORNE_Z_M;
            acc.observe_pwm(&pwm_pct, ref_airborne);
            if m % SAMPLE_DIVIDER == 0 {
                let r = scenario.reference.sample(t);
                let g = station.output();
                let beta3 = node.telemetry().beta3;
                let s = Sample {
                    t,
                    pos_d: [r.x[0], r.y[0], r.z[0]],
                    pos: state.pos.into(),
                    psi_d: r.psi[0],
                    psi: euler.psi,
                    theta_d: g.theta_d,
                    phi_d: g.phi_d,
                    theta: euler.theta,
                    phi: euler.phi,
                    theta_rate_d: g.theta_rate_d,
                    phi_rate_d: g.phi_rate_d,
                    theta_rate: euler.theta_rate,
                    phi_rate: euler.phi_rate,
                    psi_rate: euler.psi_rate,
                    u_tilde: g.u_tilde,
                    tau_psi_tilde: g.tau_psi_tilde,
                    pwm_pct,
                    delta,
                    gate: channels.map(|c| gate_of(c, t)),
                    beta: [
                        g.beta1[0],
                        g.beta1[1],
                        g.beta2[0],
                        g.beta2[1],
                        f64::from(beta3[0]),
                        f64::from(beta3[1]),
                    ],
                };
                acc.observe_sample(&s);
                if cfg.record {
                    samples.push(s);
                }
            }
        }

        acc.check_crash(
            t,
            &state.pos.into(),
            state.cos_tilt(),
            &[
                act.duty[0],
                act.duty[1],
                act.duty[2],
                act.duty[3],
                station.output().u_tilde,
            ],
        );
        if acc.crashed() || station.phase().is_finished() || k == max_ticks {
            break;
        }

        // 4. Perturbation, held for this millisecond.
        let dist = wrench(&delta, euler.phi, euler.theta, &cfg.body);

        // 5. Plant at 10 kHz.
        let command = act.duty.map(|d| airframe.duty_to_thrust(d.clamp(0.0, 1.0)));
        if profile.motor_lag_s > 0.0 {
            for _ in 0..PLANT_SUBSTEPS {
                body.step(&airframe.unmix(&lag.step(&command)), &dist, dt_plant);
            }
        } else {
            body.step_n(&airframe.unmix(&command), &dist, dt_plant, PLANT_SUBSTEPS);
        }
    }

    let metrics = acc.finish(
        &scenario.name,
        profile.name,
        cfg.seed,
        flown_ticks as f64 * dt_ctrl,
        wall_start.elapsed().as_secs_f64(),
        uplink.counts(node.link_stats()),
    );
    FlightResult {
        metrics,
        downlink: downlink.counts(station.link_stats()),
        mission: MissionOutcome {
            phase: station.phase(),
            takeoff_at_s: takeoff_tick.map(|k| k as f64 * dt_ctrl),
            end_s: last_tick as f64 * dt_ctrl,
            hold_s: hold_ticks as f64 * dt_ctrl,
            level_s: level_ticks as f64 * dt_ctrl,
        },
        samples,
    }
}

/// The ground pose filter tuned to the profile's mocap noise.
pub fn pose_filter_for(profile: &Profile) -> PoseFilter {
    let defaults = PoseFilterParams::default();
    PoseFilter::new(PoseFilterParams {
        pos_noise_std_m: profile.mocap.pos_noise_m.max(1e-6),
        psi_noise_std_rad: profile.mocap.psi_noise_rad.max(1e-6),
        ..defaults
    })
}

impl FlightConfig {
    /// The paper's vehicle flying `scenario` under `profile`.
    pub fn paper(scenario: Scenario, profile: Profile, seed: u64, record: bool) -> Self {
        Self {
            scenario,
            profile,
            seed,
            vehicle: VehicleParams::paper(),
            body: RigidBodyParams::from_vehicle(&VehicleParams::paper()),
            record,
        }
    }

    /// The same flight with another vehicle (e.g. from `--vehicle FILE.toml`).
    pub fn with_vehicle(mut self, vehicle: VehicleParams) -> Self {
        self.body = RigidBodyParams::from_vehicle(&vehicle);
        self.vehicle = vehicle;
        self
    }

    /// The vehicle description with this profile's motor lag: the profile decides how realistic the
    /// motors are (`ideal` has none), the vehicle file everything else.
    pub fn vehicle(&self) -> VehicleParams {
        let mut vehicle = self.vehicle.clone();
        vehicle.motor_time_constant_s = self.profile.motor_lag_s;
        vehicle
    }

    /// The onboard node as the daemon builds it for the paper's vehicle.
    pub fn node_config(&self) -> NodeConfig {
        NodeConfig {
            vehicle: self.vehicle(),
            ..NodeConfig::paper()
        }
    }

    /// The ground station as the daemon builds it: default timing, the paper's gains, the
    /// pose filter tuned to the profile.
    pub fn station(&self) -> Station {
        Station::new(
            StationConfig::default(),
            self.scenario.clone(),
            GroundLaw::new(GroundGains::paper()),
            pose_filter_for(&self.profile),
        )
    }
}

/// Flies `cfg` with the paper's vehicle node, airframe and ground station.
pub fn fly_paper(cfg: &FlightConfig) -> FlightResult {
    let airframe = VehicleAirframe::new(&cfg.vehicle());
    let mut node = VehicleNode::new(&cfg.node_config());
    let mut station = cfg.station();
    fly(cfg, &airframe, &mut node, &mut station)
}
