//! The lockstep runner: the whole system in one thread on simulated time, running the very
//! nodes the daemons run — [`Station`] on the ground, [`VehicleNode`] on board — around the
//! [`SimVehicle`] the real-time runner steps too, with bytes both ways through a [`LinkModel`] per
//! direction (the real-time link thread's model).
//!
//! One fixed pipeline per 1 kHz tick (Crazyflie `stabilizer.c` style):
//!
//! 1. [`SimVehicle::sense`]: IMU sample and mocap pose (after its latency) at the current state;
//!    the pose → `Station::handle_pose` (pose filter, ground law, mission);
//! 2. `Station::poll_transmit` (setpoints at 50 Hz, commands with retry, heartbeats) → uplink;
//!    bytes due now → `VehicleNode::handle_bytes` and the uplink [`Tap`];
//! 3. IMU → `VehicleNode::tick` (estimator, supervisor, hold, air law, (14), mixer) → duties;
//!    `VehicleNode::poll_transmit` (telemetry, acks, heartbeats) → downlink; bytes due now →
//!    `Station::handle_bytes` and the downlink [`Tap`];
//! 4. [`SimVehicle::step`]: record, crash check, perturbation (17) at mission time, one 1 ms RK4
//!    plant step with the motor lag exact at its stages.
//!
//! The mission is the ground daemon's: wait for pose → arm → fly the scenario → land → disarm.
//! Metrics and samples compare the plant with the scenario's reference at *mission time*
//! (t = 0 when the arm is acknowledged and the scenario starts, as in the paper's figures; the
//! ground's clock, which stands still while its take-off waits for lift-off) over
//! [0, duration]; the perturbation acts over the same window. Link outages and IMU outages of the
//! [`FaultPlan`] are in mission time too. Deterministic for a given seed; no allocation inside
//! the loop by the simulator itself (sample buffer and radio buffers are reserved up front).

use std::time::{Duration, Instant};

use common::controller_kind::ControllerKind;
use ground::gains::GroundGains;
use ground::pid::GroundController;
use ground::pose_filter::{PoseFilter, PoseFilterParams, PoseFilterStats, PoseMeasurement};
use ground::scenario::Scenario;
use ground::station::{MissionPhase, Station, StationConfig};
use ground::station_record::{RecordedEvent, StationSnapshot};
use onboard::backend::ImuSample as OnboardImu;
use onboard::estimator::EstimatorConfig;
use onboard::vehicle_node::{NodeConfig, VehicleNode};
use protocol::auth::{
    AuthDecoder, AuthSender, Direction as AuthDirection, Key, LinkDecoder, LinkSender,
};
use protocol::{ArmState, FailsafeState, MAX_FRAME_LEN};

pub use crate::disturbance::{beta_order, gate_of, is_zero};
use crate::faults::{Direction, FaultPlan};
use crate::link_model::LinkModel;
use crate::metrics::{LinkCounts, Metrics, Sample};
use crate::pid_gains::PidGains;
use crate::plant::{Airframe, RigidBodyParams, VehicleAirframe};
use crate::profile::Profile;
use crate::sensors::ImuReading;
use crate::sim_vehicle::{MissionView, Observed, SimVehicle, SimVehicleConfig};
use crate::taps::Tap;
use onboard::vehicle::VehicleParams;

/// Control (onboard) rate [Hz].
pub const CONTROL_HZ: u32 = 1000;
/// Simulated time allowed beyond the scenario for waiting for pose, arming, landing and
/// disarming before the run is cut off [s].
pub const MISSION_MARGIN_S: f64 = 60.0;

/// After an aborted mission, how long the vehicle is flown on once it is disarmed [ticks of
/// 1 ms]: its touchdown is in the record.
const ABORTED_TAIL_TICKS: u64 = 500;

/// Settings of one lockstep flight.
#[derive(Debug, Clone)]
pub struct FlightConfig {
    /// The mission.
    pub scenario: Scenario,
    /// Realism profile.
    pub profile: Profile,
    /// Seed of every random source.
    pub seed: u64,
    /// The vehicle the onboard software and the ground believe in (the profile's motor lag
    /// replaces its `motor_time_constant_s`, see [`FlightConfig::vehicle`]).
    pub vehicle: VehicleParams,
    /// The vehicle the plant is, before the profile's `plant` scales (`None`: `vehicle`); see
    /// [`FlightConfig::plant_vehicle`].
    pub plant: Option<VehicleParams>,
    /// Record 100 Hz samples (needed for CSV and figures; metrics do not need them).
    pub record: bool,
    /// Scheduled link and IMU outages.
    pub faults: FaultPlan,
    /// The link key, if the flight is authenticated (both nodes and the simulator's taps use it).
    pub auth: Option<Key>,
    /// Control law of both nodes (docs/baseline.md); `pid` flies [`FlightConfig::pid`].
    pub controller: ControllerKind,
    /// The PID cascade's gains (used when `controller` is `pid`).
    pub pid: PidGains,
    /// Whether the station uploads the trajectory preview (docs/failsafe.md, "Preview"; default
    /// on, as the daemon): `false` flies the vehicle's gaps on its hold, as before the preview.
    pub preview: bool,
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
    /// How long the ground's take-off waited for the vehicle to lift off, its mission clock
    /// standing still [s] (0 for a vehicle that follows the climb).
    pub takeoff_wait_s: f64,
    /// Time of the scenario window the vehicle's failsafe spent in `hold` [s].
    pub hold_s: f64,
    /// Time of the scenario window the vehicle's failsafe spent in `level-descend` [s].
    pub level_s: f64,
    /// What the ground's pose filter refused (gate, repeats, frozen runs, stamps).
    pub pose_filter: PoseFilterStats,
}

/// One change of the vehicle's arming or failsafe state, as the node reports it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct VehicleStateChange {
    /// Simulated time [s].
    pub t_s: f64,
    /// Mission time [s] (`None` before take-off).
    pub mission_t_s: Option<f64>,
    /// Arming state from then on.
    pub arm: ArmState,
    /// Failsafe stage from then on.
    pub failsafe: FailsafeState,
}

/// State changes reserved for up front, so a flight does not allocate for them.
const TIMELINE_CAPACITY: usize = 64;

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
    /// Every change of the vehicle's (arm, failsafe) state, the initial one first.
    pub timeline: Vec<VehicleStateChange>,
    /// The station's events (telemetry, phase changes, acks) with its state at each (empty unless
    /// `record`), for the flight log.
    pub events: Vec<RecordedEvent>,
}

/// The onboard backend's view of one simulated IMU sample (the sim backend builds the same from
/// the datagram).
pub fn onboard_imu(at: Duration, r: &ImuReading) -> OnboardImu {
    OnboardImu {
        at,
        gyro: r.gyro,
        accel: r.accel,
        exact_attitude: Some(r.attitude),
    }
}

/// The estimator a profile flies: `ideal` (exact attitude, the paper's simulation) when the profile
/// has no IMU model, the complementary filter on the raw samples otherwise. Not the onboard
/// default (Mahony, docs/estimator.md): the `lab`/`harsh` figures pinned across the tests and
/// docs were measured with the complementary filter; switching them re-pins every one.
pub fn estimator_for(profile: &Profile) -> EstimatorConfig {
    match profile.imu {
        None => EstimatorConfig::ideal(),
        Some(_) => EstimatorConfig::complementary(),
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
    let max_ticks = ((duration + MISSION_MARGIN_S) * f64::from(CONTROL_HZ)).round() as u64;
    let mut down_ticks: u64 = 0;
    let window_ticks = (duration * f64::from(CONTROL_HZ)).round() as u64;

    let mut vehicle = SimVehicle::new(SimVehicleConfig {
        scenario,
        profile,
        seed: cfg.seed,
        body: cfg.plant_body(),
        airframe,
        faults: &cfg.faults,
        record: cfg.record,
    });
    let outages = &cfg.faults.link_outages;
    let mut uplink = LinkModel::new(profile.link, Direction::Uplink, outages, cfg.seed);
    let mut downlink = LinkModel::new(profile.link, Direction::Downlink, outages, cfg.seed);
    let (mut up_tap, mut down_tap) = match &cfg.auth {
        Some(k) => (
            Tap::keyed(k, AuthDirection::GroundToVehicle),
            Tap::keyed(k, AuthDirection::VehicleToGround),
        ),
        None => (Tap::new(), Tap::new()),
    };
    let mut tx = [0u8; MAX_FRAME_LEN];
    let mut takeoff_tick: Option<u64> = None;
    let (mut hold_ticks, mut level_ticks) = (0u64, 0u64);
    let mut last_tick = 0u64;
    let mut timeline = Vec::with_capacity(TIMELINE_CAPACITY);
    // Telemetry at up to 50 Hz plus a few phase changes and acks, reserved so the loop does not allocate.
    let mut events = Vec::with_capacity(if cfg.record {
        (max_ticks / 20) as usize + TIMELINE_CAPACITY
    } else {
        0
    });

    for k in 0..=max_ticks {
        last_tick = k;
        let now = Duration::from_millis(k);
        // The ground's mission clock: it starts at the arm's ack, which arrives on a tick, and
        // stands still in whole ticks while the take-off waits for lift-off, so it is whole ticks.
        let mission_t = station.mission_time(now);

        // 1. Sensors; pose to the ground.
        let sensed = vehicle.sense(now, mission_t);
        if let Some(p) = sensed.pose {
            let meas = PoseMeasurement {
                pos: p.pos,
                psi: p.psi,
                captured_at: p.captured_at,
            };
            station.handle_pose(meas, now);
        }

        // 2. Uplink.
        while let Some(n) = station.poll_transmit(now, &mut tx) {
            uplink.push(now, &tx[..n]);
        }
        uplink.poll(now, |bytes| {
            up_tap.feed(bytes);
            node.handle_bytes(bytes, now);
        });

        // 3. Onboard at 1 kHz, then the downlink.
        let imu = sensed.imu.map(|r| onboard_imu(now, &r));
        let act = node.tick(imu.as_ref(), now);
        while let Some(n) = node.poll_transmit(now, &mut tx) {
            downlink.push(now, &tx[..n]);
        }
        downlink.poll(now, |bytes| {
            down_tap.feed(bytes);
            station.handle_bytes(bytes, now);
        });
        // Kept for the flight log when recording; otherwise only drained.
        while let Some(event) = station.poll_event() {
            if cfg.record {
                let snapshot = StationSnapshot::of(station, now);
                events.push(RecordedEvent { snapshot, event });
            }
        }
        while node.poll_event().is_some() {}

        if takeoff_tick.is_none() && station.mission_time(now).is_some() {
            takeoff_tick = Some(k);
            uplink.set_mission_start(now);
            downlink.set_mission_start(now);
        }
        let mission_tick = station.mission_elapsed(now).map(|e| e.as_millis() as u64);
        let state = (node.arm_state(), node.failsafe_state());
        if timeline
            .last()
            .is_none_or(|c: &VehicleStateChange| (c.arm, c.failsafe) != state)
        {
            timeline.push(VehicleStateChange {
                t_s: k as f64 * dt_ctrl,
                mission_t_s: station.mission_time(now),
                arm: state.0,
                failsafe: state.1,
            });
        }
        if mission_tick.is_some_and(|m| m <= window_ticks) {
            match node.failsafe_state() {
                FailsafeState::Nominal => {}
                FailsafeState::Hold => hold_ticks += 1,
                FailsafeState::LevelDescend => level_ticks += 1,
            }
        }

        // 4. The vehicle: record, crash check, perturbation, plant.
        let status = station.status(now);
        let observed = Observed {
            setpoint: up_tap.setpoint(),
            beta12: status.beta12,
            beta3: down_tap.beta3(),
            failsafe: node.failsafe_state(),
            off_reference: station.phase() == MissionPhase::Landing,
        };
        // A mission the ground aborts (flying blind, tracking error) may leave the vehicle in the
        // air: the world goes on, recorded and perturbed, until the vehicle's own failsafe has
        // had it disarmed for ABORTED_TAIL_TICKS.
        let aborted = station.phase() == MissionPhase::Aborted;
        down_ticks = if matches!(node.arm_state(), ArmState::Armed | ArmState::Landing) {
            0
        } else {
            down_ticks + 1
        };
        let mission = MissionView {
            t: station.mission_time(now),
            finished: station.phase().flight_over() && !aborted,
        };
        vehicle.step(&act.duty, mission, &observed);
        let over = station.phase().is_finished() && (!aborted || down_ticks >= ABORTED_TAIL_TICKS);
        if vehicle.crashed() || over || k == max_ticks {
            break;
        }
    }

    let uplink_counts = LinkCounts::of(&uplink, node.link_stats());
    let (metrics, samples) = vehicle.finish(
        profile.name,
        cfg.seed,
        wall_start.elapsed().as_secs_f64(),
        uplink_counts,
    );
    FlightResult {
        metrics,
        downlink: LinkCounts::of(&downlink, station.link_stats()),
        mission: MissionOutcome {
            phase: station.phase(),
            takeoff_at_s: takeoff_tick.map(|k| k as f64 * dt_ctrl),
            end_s: last_tick as f64 * dt_ctrl,
            takeoff_wait_s: station.takeoff_waited().as_secs_f64(),
            hold_s: hold_ticks as f64 * dt_ctrl,
            level_s: level_ticks as f64 * dt_ctrl,
            pose_filter: station.pose_filter_stats(),
        },
        samples,
        timeline,
        events,
    }
}

/// The ground pose filter tuned to the profile's mocap noise.
pub fn pose_filter_for(profile: &Profile) -> PoseFilter {
    let defaults = PoseFilterParams::default();
    PoseFilter::new(PoseFilterParams {
        pos_noise_std_m: profile.mocap.pos_noise_m.max(1e-6),
        psi_noise_std_rad: profile.mocap.psi_noise_rad.max(1e-6),
        frozen_run: frozen_run_for(profile),
        ..defaults
    })
}

/// The ground's `filter.frozen_run` for the profile's mocap: off for a noise-free one, whose poses
/// are bit-identical in a converged hover or on the floor without any fault.
pub fn frozen_run_for(profile: &Profile) -> u32 {
    if profile.mocap.pos_noise_m == 0.0 && profile.mocap.psi_noise_rad == 0.0 {
        0
    } else {
        PoseFilterParams::default().frozen_run
    }
}

impl FlightConfig {
    /// The paper's vehicle flying `scenario` under `profile`.
    pub fn paper(scenario: Scenario, profile: Profile, seed: u64, record: bool) -> Self {
        Self {
            scenario,
            profile,
            seed,
            vehicle: VehicleParams::paper(),
            plant: None,
            record,
            faults: FaultPlan::default(),
            auth: None,
            controller: ControllerKind::Backstepping,
            pid: PidGains::tuned(),
            preview: true,
        }
    }

    /// The same flight with the trajectory preview on or off ([`Self::preview`]).
    pub fn with_preview(mut self, preview: bool) -> Self {
        self.preview = preview;
        self
    }

    /// The same flight with the `kind` controller (the PID one with `pid`'s gains).
    pub fn with_controller(mut self, kind: ControllerKind, pid: PidGains) -> Self {
        self.controller = kind;
        self.pid = pid;
        self
    }

    /// The same flight over an authenticated link keyed with `key`.
    pub fn with_auth(mut self, key: Key) -> Self {
        self.auth = Some(key);
        self
    }

    /// The same flight with another vehicle (e.g. from `--vehicle FILE.toml`), for the software
    /// and, unless [`FlightConfig::with_plant`] gives it another, the plant.
    pub fn with_vehicle(mut self, vehicle: VehicleParams) -> Self {
        self.vehicle = vehicle;
        self
    }

    /// The same flight with a plant that is `plant` (e.g. from `--plant FILE.toml`) while the
    /// onboard node and the ground keep [`FlightConfig::vehicle`]. The profile's `plant` scales
    /// still apply on top.
    pub fn with_plant(mut self, plant: VehicleParams) -> Self {
        self.plant = Some(plant);
        self
    }

    /// The vehicle description with this profile's motor lag: the profile decides how realistic the
    /// motors are (`ideal` has none), the vehicle file everything else.
    pub fn vehicle(&self) -> VehicleParams {
        let mut vehicle = self.vehicle.clone();
        vehicle.motor_time_constant_s = self.profile.motor_lag_s;
        vehicle
    }

    /// The vehicle the plant simulates: [`FlightConfig::plant`] (else `vehicle`) with the
    /// profile's motor lag and its `plant` scales (mass, inertia, thrust constant, arm length).
    /// Equal to [`FlightConfig::vehicle`] for a nominal plant.
    pub fn plant_vehicle(&self) -> VehicleParams {
        let mut base = self.plant.clone().unwrap_or_else(|| self.vehicle.clone());
        base.motor_time_constant_s = self.profile.motor_lag_s;
        self.profile.plant.plant_of(&base)
    }

    /// Rigid-body parameters of the plant ([`FlightConfig::plant_vehicle`]).
    pub fn plant_body(&self) -> RigidBodyParams {
        RigidBodyParams::from_vehicle(&self.plant_vehicle())
    }

    /// The same flight with these faults scheduled.
    pub fn with_faults(mut self, faults: FaultPlan) -> Self {
        self.faults = faults;
        self
    }

    /// The onboard node as the daemon builds it for the paper's vehicle, with the estimator the
    /// profile calls for.
    pub fn node_config(&self) -> NodeConfig {
        let mut failsafe = NodeConfig::paper().failsafe;
        if self.profile.imu.is_none() {
            // Exact, noise-free samples are bit-identical in a steady hover: not a frozen sensor.
            failsafe.imu_frozen_samples = 0;
        }
        NodeConfig {
            vehicle: self.vehicle(),
            estimator: estimator_for(&self.profile),
            failsafe,
            ..NodeConfig::paper()
        }
    }

    /// The ground station as the daemon builds it: default timing, the paper's gains, the
    /// pose filter tuned to the profile.
    pub fn station(&self) -> Station {
        self.station_with(|_| {})
    }

    /// [`Self::station`] with its configuration changed by `change` first (e.g. the trajectory
    /// preview off: `|c| c.preview = false`).
    pub fn station_with(&self, change: impl FnOnce(&mut StationConfig)) -> Station {
        let mut cfg = StationConfig {
            link_baud: self.profile.link.baud,
            preview: self.preview,
            ..StationConfig::default()
        };
        change(&mut cfg);
        Station::new(
            cfg,
            self.scenario.clone(),
            GroundController::new(self.controller, GroundGains::paper(), self.pid.ground),
            pose_filter_for(&self.profile),
        )
    }
}

/// Flies `cfg` with the paper's vehicle node, airframe and ground station.
pub fn fly_paper(cfg: &FlightConfig) -> FlightResult {
    let airframe = VehicleAirframe::new(&cfg.plant_vehicle());
    let mut node = VehicleNode::new(&cfg.node_config());
    if cfg.controller == ControllerKind::Pid {
        node = node.with_pid(cfg.pid.air);
    }
    let mut station = cfg.station();
    if let Some(key) = &cfg.auth {
        // Fresh counters on both sides, as two daemons with a new key start.
        let (up, down) = (
            AuthDirection::GroundToVehicle,
            AuthDirection::VehicleToGround,
        );
        node = node.with_link(
            LinkSender::Auth(AuthSender::new(key, down, 0, u64::MAX)),
            LinkDecoder::Auth(AuthDecoder::new(key, up, None)),
        );
        station = station.with_link(
            LinkSender::Auth(AuthSender::new(key, up, 0, u64::MAX)),
            LinkDecoder::Auth(AuthDecoder::new(key, down, None)),
        );
    }
    fly(cfg, &airframe, &mut node, &mut station)
}

/// A key derived from `seed`, for reproducible authenticated lockstep flights (not for a radio).
pub fn test_key(seed: u64) -> Key {
    let mut bytes = [0u8; protocol::auth::KEY_LEN];
    for (i, chunk) in bytes.chunks_mut(8).enumerate() {
        let v = (seed ^ 0x6B65_795F_6C6F_636B).wrapping_mul(0x9E37_79B9_7F4A_7C15 ^ i as u64);
        chunk.copy_from_slice(&v.to_le_bytes());
    }
    Key::from_bytes(bytes)
}
