//! The lockstep runner: the whole system in one thread on simulated time.
//!
//! One fixed pipeline per 1 kHz tick (Crazyflie `stabilizer.c` style, slower loops as
//! `tick % n == 0`):
//!
//! 1. every 10th tick (100 Hz): mocap (or the exact state) → pose filter → ground law;
//!    every 20th tick (50 Hz): its setpoint → real encoder → [`LinkChannel`];
//! 2. bytes due now → real decoder → the vehicle node;
//! 3. IMU → vehicle node tick (air law, linearization (14), mixer, PWM map) → duties;
//! 4. perturbation (17) evaluated once and held for the millisecond;
//! 5. ten 0.1 ms RK4 plant steps: duty → thrust → motor lag → unmix → rigid body (1).
//!
//! The vehicle side is behind the [`VehicleNode`] trait so that a fuller sans-IO
//! vehicle node (arming, failsafe) can replace the bare attitude controller without
//! touching the loop. Deterministic for a given seed; no allocation inside the loop
//! (the sample buffer is reserved up front).

use std::time::{Duration, Instant};

use ground::law::{GroundLaw, GroundOutput, PoseEstimate};
use ground::scenario::{Perturbation, Scenario};
use ground::signal::Signal;
use nalgebra::Vector3;
use protocol::Setpoint;

pub use crate::disturbance::delta_at;
use crate::disturbance::{signal_value, wrench};
use crate::link_channel::LinkChannel;
use crate::metrics::{AIRBORNE_Z_M, LinkCounts, Metrics, MetricsAccumulator, Sample};
use crate::plant::{Airframe, MotorLag, RigidBody, RigidBodyParams, RigidState, VehicleAirframe};
use crate::profile::Profile;
use crate::sensors::{Imu, ImuSample, Mocap, MocapSample};
use ground::gains::GroundGains;
use ground::pose_filter::{PoseFilter, PoseFilterParams, PoseMeasurement};
use onboard::controller::AttitudeController;
use onboard::law::{AirGains, AttitudeState};
use onboard::setpoint_hold::{DEFAULT_MAX_EXTRAPOLATION, SetpointHold};
use onboard::vehicle::VehicleParams;

/// Control (onboard) rate [Hz].
pub const CONTROL_HZ: u32 = 1000;
/// Plant steps per control tick (10 kHz physics).
pub const PLANT_SUBSTEPS: u32 = 10;
/// Control ticks per ground-law tick (100 Hz).
pub const GROUND_DIVIDER: u64 = 10;
/// Control ticks per setpoint frame (50 Hz).
pub const FRAME_DIVIDER: u64 = 20;
/// Control ticks per recorded sample (100 Hz).
pub const SAMPLE_DIVIDER: u64 = 10;

/// What the vehicle node hands to the motors each tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NodeOutput {
    /// Rotor duties, 0..1.
    pub duty: [f64; 4],
    /// β3 = [β3θ, β3φ] [rad/s²], for the report.
    pub beta3: [f64; 2],
}

/// The vehicle's software as the lockstep runner drives it: sans-IO, time passed in.
pub trait VehicleNode {
    /// A setpoint decoded from the link at `now`.
    fn handle_setpoint(&mut self, setpoint: &Setpoint, now: Duration);
    /// One control tick with the IMU reading; `dt` [s] since the previous tick.
    fn tick(&mut self, imu: &ImuSample, now: Duration, dt: f64) -> NodeOutput;
}

/// The ground side's pose filter, as the lockstep runner drives it.
pub trait PoseEstimator {
    /// A mocap sample delivered at `now`.
    fn handle(&mut self, sample: &MocapSample, now: Duration);
    /// The estimate predicted to `now`.
    fn estimate(&mut self, now: Duration) -> PoseEstimate;
}

/// Where the ground law's pose estimate comes from.
enum PoseSource<'a> {
    /// The exact plant state (ideal profile).
    Exact,
    /// Mocap model → the ground's pose filter.
    Measured(Box<Mocap>, &'a mut dyn PoseEstimator),
}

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
    /// Rigid-body parameters of the simulated vehicle.
    pub body: RigidBodyParams,
    /// Record 100 Hz samples (needed for CSV and figures; metrics do not need them).
    pub record: bool,
}

/// Result of a flight.
#[derive(Debug, Clone)]
pub struct FlightResult {
    /// The figures of merit.
    pub metrics: Metrics,
    /// 100 Hz samples (empty unless `record`).
    pub samples: Vec<Sample>,
}

/// Runs one flight to the end of the scenario (or until a crash). `filter` is used
/// unless the profile gives the ground law the exact state.
pub fn fly(
    cfg: &FlightConfig,
    airframe: &dyn Airframe,
    node: &mut dyn VehicleNode,
    law: &mut GroundLaw,
    filter: &mut dyn PoseEstimator,
) -> FlightResult {
    let wall_start = Instant::now();
    let scenario = &cfg.scenario;
    let profile = &cfg.profile;
    let dt_ctrl = 1.0 / f64::from(CONTROL_HZ);
    let dt_plant = dt_ctrl / f64::from(PLANT_SUBSTEPS);
    let ticks = (scenario.duration_s * f64::from(CONTROL_HZ)).round() as u64;

    // Start at rest on the floor below the trajectory's start point, armed.
    let r0 = scenario.reference.sample(0.0);
    let start = RigidState::at_rest(Vector3::new(r0.x[0], r0.y[0], 0.0), r0.psi[0]);
    let mut body = RigidBody::new(cfg.body, start);
    let mut lag = MotorLag::new(profile.motor_lag_s, dt_plant);
    let mut imu = Imu::new(profile.imu, cfg.seed);
    let mut link = LinkChannel::new(profile.link, cfg.seed);
    let mut pose = if profile.mocap.exact {
        PoseSource::Exact
    } else {
        PoseSource::Measured(Box::new(Mocap::new(profile.mocap, cfg.seed)), filter)
    };

    let channels = beta_order(&scenario.perturbation);
    let perturbed = channels.map(|s| !is_zero(s, scenario.duration_s));
    let mut acc = MetricsAccumulator::new(perturbed);
    let mut samples = Vec::with_capacity(if cfg.record {
        (ticks / SAMPLE_DIVIDER + 1) as usize
    } else {
        0
    });
    let mut ground_out = GroundOutput::default();
    let mut ground_ref = r0;
    let mut encode_failures = 0u64;
    let mut last_tick = 0u64;

    for k in 0..=ticks {
        last_tick = k;
        let now = Duration::from_micros(k * 1000);
        let t = k as f64 * dt_ctrl;
        let state = *body.state();
        let euler = state.euler();
        let delta = delta_at(&scenario.perturbation, t);

        // 1. Ground station at 100 Hz, frames at 50 Hz.
        if k % GROUND_DIVIDER == 0 {
            let est = match &mut pose {
                PoseSource::Exact => PoseEstimate {
                    pos: state.pos,
                    vel: state.vel,
                    psi: euler.psi,
                    psi_rate: euler.psi_rate,
                },
                PoseSource::Measured(mocap, filter) => {
                    if let Some(m) = mocap.update(now, &state) {
                        filter.handle(&m, now);
                    }
                    filter.estimate(now)
                }
            };
            ground_ref = scenario.reference.sample(t);
            ground_out = law.update(&est, &ground_ref, dt_ctrl * GROUND_DIVIDER as f64);
            if k % FRAME_DIVIDER == 0 && link.send(now, &ground_out.to_setpoint()).is_err() {
                encode_failures += 1;
            }
        } else if let PoseSource::Measured(mocap, filter) = &mut pose {
            // The mocap runs on its own clock; keep feeding it between ground ticks.
            if let Some(m) = mocap.update(now, &state) {
                filter.handle(&m, now);
            }
        }

        // 2. Link delivery.
        if let Some(sp) = link.poll(now) {
            node.handle_setpoint(&sp, now);
        }

        // 3. Onboard control at 1 kHz.
        let reading = imu.read_euler(&euler);
        let out = node.tick(&reading, now, dt_ctrl);
        let pwm_pct = out.duty.map(|d| 100.0 * d);
        acc.observe_pwm(&pwm_pct, ground_ref.z[0] <= -AIRBORNE_Z_M);

        // Record at 100 Hz, state at time t.
        if k % SAMPLE_DIVIDER == 0 {
            let e = euler;
            let b1 = ground_out.beta1;
            let b2 = ground_out.beta2;
            let s = Sample {
                t,
                pos_d: [ground_ref.x[0], ground_ref.y[0], ground_ref.z[0]],
                pos: state.pos.into(),
                psi_d: ground_ref.psi[0],
                psi: e.psi,
                theta_d: ground_out.theta_d,
                phi_d: ground_out.phi_d,
                theta: e.theta,
                phi: e.phi,
                theta_rate_d: ground_out.theta_rate_d,
                phi_rate_d: ground_out.phi_rate_d,
                theta_rate: e.theta_rate,
                phi_rate: e.phi_rate,
                psi_rate: e.psi_rate,
                u_tilde: ground_out.u_tilde,
                tau_psi_tilde: ground_out.tau_psi_tilde,
                pwm_pct,
                delta,
                gate: channels.map(|c| gate_of(c, t)),
                beta: [b1[0], b1[1], b2[0], b2[1], out.beta3[0], out.beta3[1]],
            };
            acc.observe_sample(&s);
            if cfg.record {
                samples.push(s);
            }
        }

        acc.check_crash(
            t,
            &state.pos.into(),
            state.cos_tilt(),
            &[
                out.duty[0],
                out.duty[1],
                out.duty[2],
                out.duty[3],
                ground_out.u_tilde,
            ],
        );
        if acc.crashed() || k == ticks {
            break;
        }

        // 4. Perturbation, held for this millisecond.
        let dist = wrench(&delta, euler.phi, euler.theta, &cfg.body);

        // 5. Plant at 10 kHz.
        let command = out.duty.map(|d| airframe.duty_to_thrust(d.clamp(0.0, 1.0)));
        let steady = airframe.unmix(&command);
        for _ in 0..PLANT_SUBSTEPS {
            let input = if profile.motor_lag_s > 0.0 {
                airframe.unmix(&lag.step(&command))
            } else {
                steady
            };
            body.step(&input, &dist, dt_plant);
        }
    }

    let sim_s = last_tick as f64 * dt_ctrl;
    let metrics = acc.finish(
        &scenario.name,
        profile.name,
        cfg.seed,
        sim_s,
        wall_start.elapsed().as_secs_f64(),
        LinkCounts {
            frames_unencodable: encode_failures,
            ..link.counts()
        },
    );
    FlightResult { metrics, samples }
}

/// The paper's vehicle software: `SetpointHold` → `AttitudeController` (air law, (14),
/// mixer, PWM map), always armed.
#[derive(Debug)]
pub struct PaperVehicle {
    hold: SetpointHold,
    controller: AttitudeController,
}

impl PaperVehicle {
    /// With the given vehicle description and the paper's air gains.
    pub fn new(params: &VehicleParams) -> Self {
        Self {
            hold: SetpointHold::new(DEFAULT_MAX_EXTRAPOLATION, params.gravity),
            controller: AttitudeController::new(params, AirGains::paper()),
        }
    }
}

impl VehicleNode for PaperVehicle {
    fn handle_setpoint(&mut self, setpoint: &Setpoint, now: Duration) {
        self.hold.on_setpoint(setpoint, now);
    }

    fn tick(&mut self, imu: &ImuSample, now: Duration, dt: f64) -> NodeOutput {
        let att = AttitudeState {
            phi: imu.phi,
            theta: imu.theta,
            psi: imu.psi,
            phi_rate: imu.phi_rate,
            theta_rate: imu.theta_rate,
            psi_rate: imu.psi_rate,
        };
        let out = self.controller.tick(&self.hold.at(now), &att, dt);
        NodeOutput {
            duty: out.duty,
            beta3: out.air.beta3,
        }
    }
}

impl PoseEstimator for PoseFilter {
    fn handle(&mut self, sample: &MocapSample, now: Duration) {
        let meas = PoseMeasurement {
            pos: sample.pos,
            psi: sample.psi,
            captured_at: sample.captured_at,
        };
        self.update(&meas, now);
    }

    fn estimate(&mut self, now: Duration) -> PoseEstimate {
        self.predict(now)
    }
}

/// The ground pose filter tuned to the profile's mocap noise.
pub fn pose_filter_for(profile: &Profile) -> PoseFilter {
    let defaults = PoseFilterParams::default();
    PoseFilter::new(PoseFilterParams {
        pos_noise_std_m: profile.mocap.pos_noise_m.max(1e-4),
        psi_noise_std_rad: profile.mocap.psi_noise_rad.max(1e-4),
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
            body: RigidBodyParams::from_vehicle(&VehicleParams::paper()),
            record,
        }
    }
}

/// Flies `cfg` with the paper's vehicle software, airframe and ground law.
pub fn fly_paper(cfg: &FlightConfig) -> FlightResult {
    let mut vehicle = VehicleParams::paper();
    vehicle.motor_time_constant_s = cfg.profile.motor_lag_s;
    let airframe = VehicleAirframe::new(&vehicle);
    let mut node = PaperVehicle::new(&vehicle);
    let mut law = GroundLaw::new(GroundGains::paper());
    let mut filter = pose_filter_for(&cfg.profile);
    fly(cfg, &airframe, &mut node, &mut law, &mut filter)
}
