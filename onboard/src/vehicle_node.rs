//! The whole vehicle pipeline, sans-IO (Crazyflie `stabilizer.c` style, quinn-proto style API):
//!
//! - [`VehicleNode::handle_bytes`]: serial bytes → protocol decoder → setpoints into the hold and
//!   link monitor (echoed only, while the ground's heartbeats say the uplink is late:
//!   [`crate::uplink_lateness`]), commands into the supervisor (acks queued), parameter get/set
//!   (replies queued);
//! - [`VehicleNode::tick`]: one 1 kHz step, fixed order: IMU sample → [`Estimator`] (attitude)
//!   → supervisor → setpoint (held, or the failsafe's) → `AttitudeController` → duties, zero when
//!   disarmed or killed, the air law's β3 frozen while the motors are off;
//! - [`VehicleNode::poll_transmit`]: next outgoing frame (acks, parameter replies, heartbeat,
//!   telemetry at the configured rate), encoded with `protocol`.
//!
//! Time is always passed in. Nothing here allocates after construction, so the daemon's RT
//! thread, the lockstep simulator and the tests run exactly this code.

use core::time::Duration;

use protocol::{
    AckStatus, ArmState, Command, CommandAck, CommandKind, Decoder, FailsafeState, Frame,
    Heartbeat, LinkDecoder, LinkMonitor, LinkSender, LinkStatus, Message, ParamValue, Role,
    SelfLandCause, Sender, SetpointEcho, Telemetry, VehicleHealth,
};

use crate::backend::ImuSample;
use crate::controller::AttitudeController;
use crate::estimator::{Estimator, EstimatorConfig, EstimatorError, EulerTrig, HeadingTrig};
use crate::failsafe_config::FailsafeConfig;
use crate::law::{AirGains, AttitudeSetpoint, AttitudeState};
use crate::params::{self, Tunables};
use crate::preflight::PreflightRefusal;
use crate::preview::{Correction, Gap};
use crate::preview_link::{MissionAlignment, PreviewUpload};
use crate::ring::Ring;
use crate::setpoint_hold::{HeldSetpoint, SetpointHold};
use crate::supervisor::imu_guard::{COAST_AFTER, Coast, ImuFault, ImuFaultCounts, ImuGuard};
use crate::supervisor::{
    AutoDisarm, Control, Refusal, Supervisor, SupervisorInputs, SupervisorOutput,
};
use crate::uplink_lateness::{LateChange, UplinkLateness};
use crate::vehicle::VehicleParams;

/// Static settings of a node.
#[derive(Debug, Clone)]
pub struct NodeConfig {
    /// Physical vehicle.
    pub vehicle: VehicleParams,
    /// Initial air-side gains.
    pub gains: AirGains,
    /// Initial supervisor settings; `failsafe.stale_after_s` is also the setpoint hold's
    /// extrapolation horizon.
    pub failsafe: FailsafeConfig,
    /// Attitude estimator and its gains.
    pub estimator: EstimatorConfig,
    /// Tick rate \[Hz\] (1000).
    pub loop_hz: u32,
    /// Telemetry rate \[Hz\]; must divide `loop_hz`.
    pub telemetry_hz: u32,
    /// Heartbeat rate \[Hz\]; must divide `loop_hz`.
    pub heartbeat_hz: u32,
    /// LinkStatus rate \[Hz\] (the decoder's security counters for the ground); 0: not sent.
    pub link_status_hz: u32,
    /// VehicleHealth rate \[Hz\] (the fault counters for the ground, docs/protocol.md §4.10);
    /// 0: not sent.
    pub vehicle_health_hz: u32,
}

impl NodeConfig {
    /// Paper vehicle, the flight gains ([`AirGains::flight`]: the paper's with A51 bounded), default failsafe, the `ideal` estimator (the paper's simulations
    /// feed the law the exact attitude), 1 kHz, telemetry 10 Hz, heartbeat 2 Hz.
    pub fn paper() -> Self {
        Self {
            vehicle: VehicleParams::paper(),
            gains: AirGains::flight(),
            failsafe: FailsafeConfig::default(),
            estimator: EstimatorConfig::ideal(),
            loop_hz: 1000,
            telemetry_hz: 10,
            heartbeat_hz: 2,
            // Off in the paper configuration, so the lockstep's downlink (and its loss
            // realisations) stays as measured; the daemon sends it at 1 Hz.
            link_status_hz: 0,
            vehicle_health_hz: 0,
        }
    }
}

/// Something the daemon should log (the RT thread cannot: formatting allocates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NodeEvent {
    /// A command was handled.
    Command {
        kind: CommandKind,
        refused: Option<Refusal>,
    },
    /// A parameter was set (`ok` false: refused).
    ParamSet { id: u16, value: f32, ok: bool },
    /// Arming state changed.
    Arm { from: ArmState, to: ArmState },
    /// Link stage changed.
    Failsafe {
        from: FailsafeState,
        to: FailsafeState,
    },
    /// The supervisor disarmed by itself.
    AutoDisarm(AutoDisarm),
    /// A descent has lasted `failsafe.descent_timeout_s` and goes on (no cut in the air).
    DescentOverdue,
    /// The estimator refused an IMU sample (pushed at the first of a run of refusals; the
    /// samples are not used, so the IMU looks lost to the supervisor).
    Estimator(EstimatorError),
    /// The IMU guard refused a sample as implausible (pushed at the first of a run).
    ImuFault(ImuFault),
    /// No plausible IMU sample for [`COAST_AFTER`] in flight: the attitude is coasted on the
    /// gyro model until one arrives (or `failsafe.imu_lost_s` cuts the motors).
    ImuCoasting,
    /// A plausible sample arrived again after coasting for `ticks` ticks.
    ImuResumed { ticks: u32 },
    /// The vehicle started a landing of its own in flight.
    SelfLand(LandCause),
    /// A ground heartbeat arrived later than `failsafe.setpoint_late_s` behind the freshest one:
    /// from now on setpoints do not count as fresh (the link stages run as on a lost link).
    SetpointsLate {
        /// The heartbeat's lateness \[s\].
        lateness_s: f64,
    },
    /// The lateness fell below half the limit (or the ground restarted): setpoints count again.
    SetpointsOnTime {
        /// The heartbeat's lateness \[s\].
        lateness_s: f64,
        /// Setpoints ignored as late in the episode.
        ignored: u64,
    },
}

/// Why the vehicle lands by itself (as on a Land command).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LandCause {
    /// The battery monitor latched Critical ([`crate::battery::BatteryStatus::land_requested`]).
    Battery,
    /// The loop missed this many deadlines in the last second, more than
    /// `preflight.flight_max_missed_ticks` ([`crate::preflight::Preflight::loop_failing`]).
    LoopMissedTicks(u64),
}

/// What one tick commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// Duties of motors 1..4, fraction 0..=1; all zero unless `armed`.
    pub duty: [f64; 4],
    /// Motors may turn.
    pub armed: bool,
}

/// Counters for logs and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeCounters {
    /// Setpoints accepted.
    pub setpoints: u64,
    /// Setpoints refused (non-finite).
    pub setpoints_rejected: u64,
    /// Setpoints that arrived while the uplink was late (valid, echoed, but not flown).
    pub setpoints_late: u64,
    /// Episodes of a late uplink ([`NodeEvent::SetpointsLate`]).
    pub late_episodes: u64,
    /// Commands handled.
    pub commands: u64,
    /// Parameter requests handled.
    pub param_requests: u64,
    /// Frames of a type the vehicle does not expect (telemetry, acks …).
    pub unexpected: u64,
    /// Outgoing frames that could not be encoded (non-finite) or queued (outbox full).
    pub tx_dropped: u64,
    /// Ticks whose controller output was not finite (safe values used).
    pub nonfinite_ticks: u64,
    /// Telemetry frames queued.
    pub telemetry_sent: u64,
    /// IMU samples the estimator refused.
    pub estimator_refused: u64,
    /// IMU samples the guard refused, by kind, and gaps coasted.
    pub imu: ImuFaultCounts,
    /// Link-stage changes (Nominal ↔ Hold ↔ LevelDescend).
    pub failsafe_transitions: u64,
    /// Motor stops the supervisor decided on its own (touchdown, tumble, IMU lost).
    pub auto_disarms: u64,
    /// Landings the vehicle started by itself ([`NodeEvent::SelfLand`]).
    pub self_lands: u64,
    /// The cause of the last of them.
    pub last_self_land: Option<SelfLandCause>,
    /// Loop deadlines missed since the daemon started (set by the daemon; 0 in the simulator).
    pub missed_deadlines: u64,
    /// PreviewChunk frames received (docs/protocol.md §4.11).
    pub preview_chunks: u64,
    /// MissionClock frames that aligned the mission time.
    pub mission_clocks: u64,
    /// Ticks flown on the trajectory preview.
    pub preview_ticks: u64,
}

/// Yaw-rate damping of the level failsafe [1/s]: τ̃ψ = −k·ψ̇. Without mocap the ground's yaw
/// loop is gone; damping the rate stops a spin from persisting (ψ itself drifts freely).
pub const LEVEL_YAW_DAMPING: f64 = 4.0;
/// Bound of that yaw command [rad/s²]: the paper's A21 yaw-acceleration bound, 6.28 = 2π.
pub const LEVEL_YAW_ACCEL_LIMIT: f64 = core::f64::consts::TAU;

/// The failsafe's level setpoint: θd = φd = 0 with zero rates, the descent ũ [m/s²], and
/// yaw-rate damping from the IMU's ψ̇ [rad/s].
pub fn level_setpoint(u_tilde: f64, psi_rate: f64, age: Duration) -> HeldSetpoint {
    let tau_psi = if psi_rate.is_finite() {
        (-LEVEL_YAW_DAMPING * psi_rate).clamp(-LEVEL_YAW_ACCEL_LIMIT, LEVEL_YAW_ACCEL_LIMIT)
    } else {
        0.0
    };
    HeldSetpoint {
        attitude: AttitudeSetpoint::default(),
        u_tilde,
        tau_psi_tilde: tau_psi,
        age,
    }
}

/// The vehicle pipeline.
#[derive(Debug, Clone)]
pub struct VehicleNode {
    decoder: LinkDecoder,
    monitor: LinkMonitor,
    /// How late the ground's frames arrive (from its heartbeats); while late, setpoints are
    /// echoed but refresh neither the monitor nor the hold.
    lateness: UplinkLateness,
    /// `setpoints_late` when the current late episode began.
    late_since: u64,
    hold: SetpointHold,
    supervisor: Supervisor,
    controller: AttitudeController,
    estimator: Estimator,
    tunables: Tunables,
    sender: LinkSender,
    outbox: Ring<Message, 16>,
    events: Ring<NodeEvent, 32>,
    /// Newest sample the estimator accepted.
    last_imu: Option<ImuSample>,
    /// The estimate from it.
    attitude: Option<AttitudeState>,
    /// The estimator refused the last sample (events are pushed on the transition only).
    estimator_failing: bool,
    /// Plausibility checks on the raw samples.
    imu_guard: ImuGuard,
    /// Dead reckoning while no plausible sample arrives in flight, and its length in ticks.
    coast: Option<(Coast, u32)>,
    /// Body torque the motors were last commanded [N·m] (what the coast integrates).
    last_torque: [f64; 3],
    /// Inertia diagonal [kg·m²].
    inertia: [f64; 3],
    /// The battery monitor's output (set by the daemon).
    battery: Option<crate::battery::BatteryStatus>,
    /// Deadlines the loop missed in the last second, when too many (set by the daemon).
    loop_failing: Option<u64>,
    /// The daemon's pre-flight verdict (set every tick; `Ok` where no check runs).
    preflight: Result<(), PreflightRefusal>,
    last_tick: Option<Duration>,
    epoch: Option<Duration>,
    ticks: u64,
    telemetry_every: u64,
    heartbeat_every: u64,
    /// Ticks between LinkStatus frames (None: not sent).
    link_status_every: Option<u64>,
    /// Ticks between VehicleHealth frames (None: not sent).
    health_every: Option<u64>,
    /// Sequence number and arrival time of the newest setpoint accepted (for the echo).
    last_setpoint: Option<(u8, Duration)>,
    last: Actuation,
    last_out: Option<SupervisorOutput>,
    counters: NodeCounters,
    /// A ground asked for the controller parameter since the last arm (the PID vehicle's arming
    /// condition, [`common::controller_kind::CONTROLLER_PARAM_ID`]).
    controller_asked: bool,
    /// The trajectory preview's upload (docs/failsafe.md, "Preview").
    preview_upload: PreviewUpload,
    /// Mission time at the vehicle's clock, from the ground's MissionClock frames.
    alignment: MissionAlignment,
    /// g [m/s²] (the preview's map).
    gravity: f64,
    /// The steady part of the ground's correction in the frames (the preview holds it).
    correction: Correction,
    /// Arrival of the previous frame the correction took.
    correction_at: Option<Duration>,
}

impl VehicleNode {
    /// New, disarmed node. `cfg` rates must divide `loop_hz` (validated by the config loader;
    /// a zero rate is treated as 1 Hz rather than dividing by zero).
    pub fn new(cfg: &NodeConfig) -> Self {
        let every = |hz: u32| u64::from((cfg.loop_hz / hz.max(1)).max(1));
        Self {
            decoder: LinkDecoder::Plain(Decoder::new()),
            monitor: LinkMonitor::new(FailsafeConfig::dur(cfg.failsafe.stale_after_s)),
            lateness: UplinkLateness::default(),
            late_since: 0,
            hold: SetpointHold::new(cfg.failsafe.hold_horizon(), cfg.vehicle.gravity),
            supervisor: Supervisor::new(cfg.failsafe),
            controller: AttitudeController::new(&cfg.vehicle, cfg.gains),
            estimator: Estimator::new(&cfg.estimator, cfg.vehicle.gravity),
            tunables: Tunables {
                gains: cfg.gains,
                failsafe: cfg.failsafe,
            },
            sender: LinkSender::Plain(Sender::new()),
            outbox: Ring::default(),
            events: Ring::default(),
            last_imu: None,
            attitude: None,
            estimator_failing: false,
            imu_guard: ImuGuard::default(),
            coast: None,
            last_torque: [0.0; 3],
            inertia: cfg.vehicle.inertia_kgm2,
            battery: None,
            loop_failing: None,
            preflight: Ok(()),
            last_tick: None,
            epoch: None,
            ticks: 0,
            telemetry_every: every(cfg.telemetry_hz),
            heartbeat_every: every(cfg.heartbeat_hz),
            link_status_every: (cfg.link_status_hz > 0).then(|| every(cfg.link_status_hz)),
            health_every: (cfg.vehicle_health_hz > 0).then(|| every(cfg.vehicle_health_hz)),
            last_setpoint: None,
            last: Actuation {
                duty: [0.0; 4],
                armed: false,
            },
            last_out: None,
            counters: NodeCounters::default(),
            controller_asked: false,
            preview_upload: PreviewUpload::default(),
            alignment: MissionAlignment::default(),
            gravity: cfg.vehicle.gravity,
            correction: Correction::default(),
            correction_at: None,
        }
    }

    /// The same node flying the PID cascade's attitude/rate loops (docs/baseline.md); it then arms
    /// only for a ground that asked which controller it runs.
    pub fn with_pid(mut self, gains: crate::pid::PidAirGains) -> Self {
        self.controller = self.controller.with_pid(gains);
        self
    }

    /// Which air law the node runs.
    pub fn controller_kind(&self) -> common::controller_kind::ControllerKind {
        self.controller.kind()
    }

    /// Replaces the setpoint hold (the simulator's tests compare hold variants on the real node).
    /// Its extrapolation horizon is set to `failsafe.stale_after_s`, the one source of it.
    pub fn with_hold(mut self, mut hold: SetpointHold) -> Self {
        hold.set_max_extrapolation(self.tunables.failsafe.hold_horizon());
        self.hold = hold;
        self
    }

    /// Replaces the link's two ends: a keyed link is `LinkSender::Auth` (direction vehicle → ground)
    /// and `LinkDecoder::Auth` (ground → vehicle), which refuses every unauthenticated frame;
    /// [`VehicleNode::new`] builds an unauthenticated one.
    pub fn with_link(mut self, sender: LinkSender, decoder: LinkDecoder) -> Self {
        self.sender = sender;
        self.decoder = decoder;
        self
    }

    /// Whether the link is authenticated.
    pub fn is_authenticated(&self) -> bool {
        self.decoder.is_authenticated()
    }

    /// The transmit side (a keyed daemon extends its counter reservation through it).
    pub fn link_sender_mut(&mut self) -> &mut LinkSender {
        &mut self.sender
    }

    /// The highest counter accepted on a keyed uplink (to persist).
    pub fn rx_highest_counter(&self) -> Option<u64> {
        self.decoder.highest_counter()
    }

    /// Serial bytes received at `now`, in any chunking.
    pub fn handle_bytes(&mut self, bytes: &[u8], now: Duration) {
        for &b in bytes {
            if let Some(frame) = self.decoder.push(b) {
                self.handle_frame(frame, now);
                while let Some(frame) = self.decoder.poll() {
                    self.handle_frame(frame, now);
                }
            }
        }
    }

    fn handle_frame(&mut self, frame: Frame, now: Duration) {
        // The ground's heartbeats note their own arrival (after checking the silence before it).
        if !matches!(frame.message, Message::Heartbeat(hb) if hb.role == Role::Ground) {
            self.lateness.on_frame(now);
        }
        match frame.message {
            // Echoed, so the ground still measures the delay; not flown: as if lost.
            Message::Setpoint(_) if self.lateness.is_late() => {
                self.counters.setpoints_late += 1;
                self.last_setpoint = Some((frame.seq, now));
            }
            Message::Setpoint(sp) => {
                if self.hold.on_setpoint(&sp, now) {
                    self.monitor.on_setpoint(now);
                    self.counters.setpoints += 1;
                    self.last_setpoint = Some((frame.seq, now));
                    self.alignment.on_setpoint(frame.seq, now);
                    self.note_correction(&sp, now);
                } else {
                    self.counters.setpoints_rejected += 1;
                }
            }
            Message::Command(Command { kind }) => self.handle_command(kind, now),
            Message::ParamGet(get) if get.id == common::controller_kind::CONTROLLER_PARAM_ID => {
                self.counters.param_requests += 1;
                self.controller_asked = true;
                self.queue(Message::ParamValue(ParamValue {
                    id: get.id,
                    value: f32::from(self.controller.kind().code()),
                    ok: true,
                }));
            }
            Message::ParamGet(get) => {
                self.counters.param_requests += 1;
                let value = params::get(&self.tunables, get.id);
                self.queue(Message::ParamValue(ParamValue {
                    id: get.id,
                    value: value.unwrap_or(0.0) as f32,
                    ok: value.is_some(),
                }));
            }
            Message::ParamSet(set) => {
                self.counters.param_requests += 1;
                let ok = params::set(&mut self.tunables, set.id, f64::from(set.value)).is_ok();
                if ok {
                    self.controller.air_law_mut().set_gains(self.tunables.gains);
                    self.supervisor.set_config(self.tunables.failsafe);
                    self.hold
                        .set_max_extrapolation(self.tunables.failsafe.hold_horizon());
                }
                let value = params::get(&self.tunables, set.id).unwrap_or(0.0) as f32;
                self.events.push(NodeEvent::ParamSet {
                    id: set.id,
                    value: set.value,
                    ok,
                });
                self.queue(Message::ParamValue(ParamValue {
                    id: set.id,
                    value,
                    ok,
                }));
            }
            // Liveness is the setpoints; the ground's clock in its heartbeat says how late they come.
            Message::Heartbeat(hb) if hb.role == Role::Ground => self.on_ground_heartbeat(hb, now),
            Message::Heartbeat(_) => {}
            Message::CommandAck(_)
            | Message::Telemetry(_)
            | Message::ParamValue(_)
            | Message::LinkStatus(_)
            | Message::VehicleHealth(_)
            | Message::PreviewAck(_) => self.counters.unexpected += 1,
            Message::PreviewChunk(c) => {
                self.counters.preview_chunks += 1;
                let flying = matches!(self.arm_state(), ArmState::Armed | ArmState::Landing);
                let ack = self.preview_upload.on_chunk(&c, flying);
                self.queue(Message::PreviewAck(ack));
            }
            Message::MissionClock(m) => {
                if self.alignment.on_clock(&m, now) {
                    self.counters.mission_clocks += 1;
                }
            }
        }
    }

    fn on_ground_heartbeat(&mut self, hb: Heartbeat, now: Duration) {
        let limit = self.tunables.failsafe.setpoint_late_s;
        match self.lateness.on_heartbeat(hb.uptime_ms, now, limit) {
            Some(LateChange::Late { lateness_s }) => {
                self.counters.late_episodes += 1;
                self.late_since = self.counters.setpoints_late;
                self.events.push(NodeEvent::SetpointsLate { lateness_s });
            }
            Some(LateChange::OnTime { lateness_s }) => {
                self.events.push(NodeEvent::SetpointsOnTime {
                    lateness_s,
                    ignored: self.counters.setpoints_late - self.late_since,
                });
            }
            None => {}
        }
    }

    /// The uplink's lateness estimate (from the ground's heartbeats).
    pub fn uplink_lateness(&self) -> &UplinkLateness {
        &self.lateness
    }

    fn handle_command(&mut self, kind: CommandKind, now: Duration) {
        self.counters.commands += 1;
        let before = self.supervisor.arm_state();
        let inputs = self.supervisor_inputs(now, &self.hold.at(now), None);
        let unconfirmed = kind == CommandKind::Arm
            && before != ArmState::Armed
            && self.controller.kind() == common::controller_kind::ControllerKind::Pid
            && !self.controller_asked;
        let result = if unconfirmed {
            Err(Refusal::ControllerUnconfirmed)
        } else {
            self.supervisor.command(kind, now, &inputs)
        };
        let after = self.supervisor.arm_state();
        if before != ArmState::Armed && after == ArmState::Armed {
            // Fresh start: no β3 carried over from a previous flight; the next arm needs a new ask.
            self.controller.reset();
            self.controller_asked = false;
        }
        self.note_arm(before, after);
        self.events.push(NodeEvent::Command {
            kind,
            refused: result.err(),
        });
        self.queue(Message::CommandAck(CommandAck {
            kind,
            status: result
                .map_or_else(|r| AckStatus::Refused(r.reason()), |()| AckStatus::Accepted),
        }));
    }

    /// Forces a disarm (SIGINT/SIGTERM path); the next tick outputs zero duty.
    pub fn force_disarm(&mut self, now: Duration) {
        self.handle_command(CommandKind::Disarm, now);
    }

    /// `held` is `self.hold.at(now)`, passed in because the tick needs it too.
    /// `trig`: the sines and cosines of the estimate's φ, θ and ψ if the caller took them.
    fn supervisor_inputs(
        &self,
        now: Duration,
        held: &HeldSetpoint,
        trig: Option<(EulerTrig, HeadingTrig)>,
    ) -> SupervisorInputs {
        let imu = self.last_imu.unwrap_or_default();
        let att = self.attitude.unwrap_or_default();
        SupervisorInputs {
            link_age: self.monitor.age(now),
            imu_age: self.last_imu.map(|s| now.saturating_sub(s.at)),
            euler: [att.phi, att.theta, att.psi],
            tilt_trig: trig.map(|t| t.0),
            heading_trig: trig.map(|t| t.1),
            accel: imu.accel,
            setpoint_u_tilde: self.hold.has_setpoint().then_some(held.u_tilde),
            held_tilt: self
                .hold
                .has_setpoint()
                .then_some([held.attitude.theta_d, held.attitude.phi_d]),
            preflight_failed: self.preflight.err(),
            preview: false,
        }
    }

    /// A valid preview is on board: armed (not landing: a Land ends it), an accepted upload,
    /// and a mission-time alignment learnt within `preview_align_max_age_s` of the last frame.
    fn preview_valid(&self) -> bool {
        let Some((_, arrival)) = self.hold.last_frame() else {
            return false;
        };
        let max_age = FailsafeConfig::dur(self.tunables.failsafe.preview_align_max_age_s);
        self.supervisor.arm_state() == ArmState::Armed
            && self.preview_upload.reference().is_some()
            && self
                .alignment
                .mission_time(arrival, arrival, max_age)
                .is_some()
    }

    /// The steady correction learns from a frame arriving at `now` (with an accepted upload and
    /// an alignment only).
    fn note_correction(&mut self, sp: &protocol::Setpoint, now: Duration) {
        let max_age = FailsafeConfig::dur(self.tunables.failsafe.preview_align_max_age_s);
        let (Some(reference), Some(t)) = (
            self.preview_upload.reference(),
            self.alignment.mission_time(now, now, max_age),
        ) else {
            return;
        };
        let dt = self
            .correction_at
            .map_or(0.0, |at| now.saturating_sub(at).as_secs_f64());
        self.correction_at = Some(now);
        let psi = self.attitude.map_or(0.0, |a| a.psi);
        let frame = crate::setpoint_hold::SetpointValues::from(sp);
        self.correction
            .on_frame(reference, &frame, t, psi, self.gravity, dt);
    }

    /// The preview's setpoint at `now` in place of `held`, while the last frame is older than
    /// `preview_after_s` and younger than `preview_level_after_s` (the preview's hard limit).
    fn preview_at(&self, held: &HeldSetpoint, now: Duration) -> Option<HeldSetpoint> {
        let f = &self.tunables.failsafe;
        if held.age <= FailsafeConfig::dur(f.preview_after_s)
            || held.age >= FailsafeConfig::dur(f.preview_level_after_s)
        {
            return None;
        }
        let (frame, arrival) = self.hold.last_frame()?;
        let max_age = FailsafeConfig::dur(f.preview_align_max_age_s);
        let t = self.alignment.mission_time(now, arrival, max_age)?;
        let t_last = self.alignment.mission_time(arrival, arrival, max_age)?;
        let gap = Gap {
            reference: self.preview_upload.reference()?,
            frame,
            t_last,
            gravity: self.gravity,
            steady: self.correction.steady(),
            decay_s: f.preview_correction_decay_s,
        };
        let psi = self.attitude.map_or(0.0, |a| a.psi);
        Some(gap.setpoint(held, t, psi))
    }

    /// One control step at `now` with the IMU sample that arrived since the last tick (`None`
    /// if none did: the previous estimate is reused until `imu_timeout`). Each sample goes
    /// through the estimator exactly once, so pass a sample to one tick only.
    pub fn tick(&mut self, imu: Option<&ImuSample>, now: Duration) -> Actuation {
        self.epoch.get_or_insert(now);
        let dt = self.last_tick.map_or(crate::controller::NOMINAL_DT_S, |t| {
            now.saturating_sub(t).as_secs_f64()
        });
        self.last_tick = Some(now);
        let flying = matches!(self.arm_state(), ArmState::Armed | ArmState::Landing);
        let plausible = imu.filter(|s| self.imu_plausible(s, flying));
        let estimated = plausible.is_some_and(|s| self.estimate(s, now));
        if estimated {
            if let Some((_, ticks)) = self.coast.take() {
                self.events.push(NodeEvent::ImuResumed { ticks });
            }
        } else if flying {
            self.coast_tick(now, dt);
        } else {
            self.coast = None;
        }

        // The hold does not change within a tick: extrapolate it once for the supervisor
        // and the controller.
        let held_now = self.hold.at(now);
        let preview = self.preview_valid();
        let previewing = preview.then(|| self.preview_at(&held_now, now)).flatten();
        let held_now = match previewing {
            Some(p) => {
                self.counters.preview_ticks += 1;
                p
            }
            None => held_now,
        };
        // The estimate's sin, cos of φ and θ (kept from the filter's own step if it has them) and
        // of ψ, taken once for the supervisor's velocity estimates, the lift-off detector, the
        // thrust ratio and the linearization (14).
        let att = self.attitude.unwrap_or_default();
        let trig = EulerTrig::known_or_new(self.estimator.trig(), att.phi, att.theta);
        let heading = HeadingTrig::new(att.psi);
        let mut inputs = self.supervisor_inputs(now, &held_now, Some((trig, heading)));
        inputs.preview = preview;
        let before = self
            .last_out
            .map_or((ArmState::Disarmed, FailsafeState::Nominal), |o| {
                (o.arm, o.failsafe)
            });
        let before_arm = self.supervisor.arm_state();
        let cause = if self.battery.is_some_and(|b| b.land_requested) {
            Some(LandCause::Battery)
        } else {
            self.loop_failing.map(LandCause::LoopMissedTicks)
        };
        if before_arm == ArmState::Armed
            && let Some(cause) = cause
            && self
                .supervisor
                .command(CommandKind::Land, now, &inputs)
                .is_ok()
        {
            // Landed as the ground's Land command would (the onboard descent under the ground's
            // attitude setpoints, or level if the link is gone); the ground sees Landing in the
            // telemetry. Armed only: Land is refused otherwise.
            self.events.push(NodeEvent::SelfLand(cause));
            self.counters.self_lands += 1;
            self.counters.last_self_land = Some(match cause {
                LandCause::Battery => SelfLandCause::Battery,
                LandCause::LoopMissedTicks(_) => SelfLandCause::LoopDeadlines,
            });
        }
        let out = self.supervisor.update(now, &inputs);
        self.note_arm(before_arm, out.arm);
        if before.1 != out.failsafe && self.last_out.is_some() {
            self.counters.failsafe_transitions += 1;
            self.events.push(NodeEvent::Failsafe {
                from: before.1,
                to: out.failsafe,
            });
        }
        if let Some(reason) = out.auto_disarm {
            self.counters.auto_disarms += 1;
            self.events.push(NodeEvent::AutoDisarm(reason));
        }
        if out.descent_overdue {
            self.events.push(NodeEvent::DescentOverdue);
        }
        self.last_out = Some(out);

        let held = match out.control {
            Control::Off => None,
            Control::Follow => Some(held_now),
            Control::FollowDescend { u_tilde } => Some(HeldSetpoint {
                u_tilde,
                ..held_now
            }),
            Control::Hold { theta_d, phi_d } => Some(HeldSetpoint {
                attitude: AttitudeSetpoint {
                    theta_d,
                    phi_d,
                    ..AttitudeSetpoint::default()
                },
                ..held_now
            }),
            Control::Level {
                u_tilde,
                theta_d,
                phi_d,
            } => {
                let psi_rate = self.attitude.map_or(0.0, |a| a.psi_rate);
                let mut s = level_setpoint(u_tilde, psi_rate, held_now.age);
                s.attitude.theta_d = theta_d;
                s.attitude.phi_d = phi_d;
                Some(s)
            }
        };
        // The thrust ratio's accelerometer input: fresh samples only (not a coast's synthetic one).
        let accel = estimated.then(|| self.last_imu.map(|s| s.accel)).flatten();
        // Not while the preview flies: the thrust ratio learns what the ground's closed loop
        // commands, and on the open loop it learnt the ground's β1z away (a climb).
        let learn = matches!(out.control, Control::Follow) && previewing.is_none();
        self.controller
            .observe_with(accel, &trig, &heading, held.is_some(), learn, dt);
        self.last = match (held, self.attitude) {
            (Some(held), Some(att)) => {
                self.controller.set_integrating(true);
                let m = self.controller.tick_with(&held, &att, &trig, dt);
                if m.nonfinite {
                    self.counters.nonfinite_ticks += 1;
                }
                let tau = [m.torque_nm.x, m.torque_nm.y, m.torque_nm.z];
                self.last_torque = if tau.iter().all(|t| t.is_finite()) {
                    tau
                } else {
                    [0.0; 3]
                };
                // Last line of defence before a motor: finite and within 0..=1.
                let duty = m.duty.map(|d| {
                    if d.is_finite() {
                        d.clamp(0.0, 1.0)
                    } else {
                        0.0
                    }
                });
                Actuation { duty, armed: true }
            }
            _ => {
                self.controller.set_integrating(false);
                Actuation {
                    duty: [0.0; 4],
                    armed: false,
                }
            }
        };

        if self.ticks.is_multiple_of(self.heartbeat_every) {
            self.queue_heartbeat(now);
        }
        if self.ticks.is_multiple_of(self.telemetry_every) {
            self.queue_telemetry(now);
        }
        // Half a telemetry period after a telemetry frame, so the two never leave together.
        if let Some(every) = self.link_status_every
            && self.ticks % every == (self.telemetry_every / 2) % every
        {
            self.queue(Message::LinkStatus(LinkStatus::from(self.decoder.stats())));
        }
        // A quarter of a telemetry period after one, so it never leaves with a telemetry or
        // LinkStatus frame.
        if let Some(every) = self.health_every
            && self.ticks % every == (self.telemetry_every / 4) % every
        {
            self.queue(Message::VehicleHealth(self.health()));
        }
        self.ticks += 1;
        self.last
    }

    /// The guard stage: whether `s` is plausible (an event at the first of a run of refusals).
    fn imu_plausible(&mut self, s: &ImuSample, flying: bool) -> bool {
        let c = &self.tunables.failsafe;
        let r = self
            .imu_guard
            .check(s, flying, c.imu_frozen_samples, c.imu_gyro_jump);
        self.counters.imu = self.imu_guard.counts();
        match r {
            Ok(()) => true,
            Err((fault, first)) => {
                if first {
                    self.events.push(NodeEvent::ImuFault(fault));
                }
                false
            }
        }
    }

    /// In flight without a plausible sample: once the last one is [`COAST_AFTER`] old, the
    /// estimator is fed the coast's synthetic sample (the supervisor still sees the real
    /// sample's age, and cuts at `imu_lost_s`).
    fn coast_tick(&mut self, now: Duration, dt: f64) {
        let (Some(last), Some(att)) = (self.last_imu, self.attitude) else {
            return;
        };
        if now.saturating_sub(last.at) < COAST_AFTER {
            return;
        }
        let first = self.coast.is_none();
        let (coast, ticks) = self
            .coast
            .get_or_insert_with(|| (Coast::start(&last, att), 0));
        *ticks = ticks.saturating_add(1);
        let synthetic = coast.step(now, dt, self.last_torque, self.inertia);
        self.imu_guard.note_coast(first);
        self.counters.imu = self.imu_guard.counts();
        if first {
            self.events.push(NodeEvent::ImuCoasting);
        }
        let flying = matches!(self.arm_state(), ArmState::Armed | ArmState::Landing);
        self.estimator.set_flying(flying);
        if let Ok(a) = self.estimator.update(&synthetic, now) {
            self.attitude = Some(a);
        }
    }

    /// The estimate stage: an accepted sample becomes the attitude and the IMU reading the
    /// supervisor sees (`true`); a refused one is dropped and coasted like a gap in flight (its
    /// age then runs into `imu_lost_s`).
    fn estimate(&mut self, s: &ImuSample, now: Duration) -> bool {
        let flying = matches!(self.arm_state(), ArmState::Armed | ArmState::Landing);
        self.estimator.set_flying(flying);
        match self.estimator.update(s, now) {
            Ok(att) => {
                self.last_imu = Some(*s);
                self.attitude = Some(att);
                self.estimator_failing = false;
                true
            }
            Err(e) => {
                self.counters.estimator_refused += 1;
                if !self.estimator_failing {
                    self.events.push(NodeEvent::Estimator(e));
                }
                self.estimator_failing = true;
                false
            }
        }
    }

    fn queue_heartbeat(&mut self, now: Duration) {
        // The wire field wraps after 49.7 days (docs/protocol.md): keep the low 32 bits.
        let uptime =
            (now.saturating_sub(self.epoch.unwrap_or(now)).as_millis() & 0xFFFF_FFFF) as u32;
        self.queue(Message::Heartbeat(Heartbeat {
            role: Role::Vehicle,
            uptime_ms: uptime,
            arm: self.supervisor.arm_state(),
            failsafe: self.supervisor.failsafe_state(),
        }));
    }

    fn queue_telemetry(&mut self, now: Duration) {
        let t = Telemetry {
            echo: self.setpoint_echo(now),
            ..self.telemetry()
        };
        self.queue(Message::Telemetry(t));
        self.counters.telemetry_sent += 1;
    }

    /// Queues a heartbeat and a telemetry frame now, outside their schedule (e.g. at shutdown,
    /// so the ground sees the final state at once).
    pub fn queue_status(&mut self, now: Duration) {
        self.queue_heartbeat(now);
        self.queue_telemetry(now);
    }

    /// The echo of the newest setpoint accepted, with its age at `now` on this clock (what the
    /// ground's round-trip measurement subtracts).
    pub fn setpoint_echo(&self, now: Duration) -> Option<SetpointEcho> {
        self.last_setpoint
            .map(|(seq, at)| SetpointEcho::new(seq, now.saturating_sub(at).as_secs_f64()))
    }

    /// The fault counters as VehicleHealth sends them (saturated to 16 bits).
    pub fn health(&self) -> VehicleHealth {
        use protocol::wire::vehicle_health::saturate_u16 as s;
        let c = &self.counters;
        VehicleHealth {
            imu_spikes: s(c.imu.spikes),
            imu_stale: s(c.imu.stale),
            imu_freezes: s(c.imu.freezes),
            imu_gaps: s(c.imu.gaps),
            estimator_refused: s(c.estimator_refused),
            missed_deadlines: s(c.missed_deadlines),
            failsafe_transitions: s(c.failsafe_transitions),
            auto_disarms: s(c.auto_disarms),
            self_lands: u8::try_from(c.self_lands.min(15)).unwrap_or(15),
            last_self_land: c.last_self_land,
        }
    }

    fn note_arm(&mut self, from: ArmState, to: ArmState) {
        if from != to {
            self.events.push(NodeEvent::Arm { from, to });
        }
        // Each flight flies the reference uploaded for it.
        if matches!(from, ArmState::Armed | ArmState::Landing)
            && matches!(to, ArmState::Disarmed | ArmState::Killed)
        {
            self.preview_upload.clear();
            self.alignment.clear();
            self.correction.clear();
            self.correction_at = None;
        }
    }

    /// Telemetry as of the last tick; non-finite values are sent as 0 rather than not at all.
    /// The setpoint echo is left out (it needs the time: the scheduled frames carry it).
    pub fn telemetry(&self) -> Telemetry {
        let a = self.attitude.unwrap_or_default();
        let f = |v: f64| if v.is_finite() { v as f32 } else { 0.0 };
        let beta3 = self.controller.beta3();
        Telemetry {
            attitude_rad: [a.phi, a.theta, a.psi].map(f),
            rates_rad_s: [a.phi_rate, a.theta_rate, a.psi_rate].map(f),
            beta3: beta3.map(f),
            pwm_duty: self.last.duty.map(f),
            arm: self.supervisor.arm_state(),
            failsafe: self.supervisor.failsafe_state(),
            link: self.decoder.stats().counters(),
            echo: None,
        }
    }

    fn queue(&mut self, m: Message) {
        if !self.outbox.push(m) {
            self.counters.tx_dropped += 1;
        }
    }

    /// Next frame to send, encoded into `buf` (at least `protocol::MAX_FRAME_LEN` bytes).
    pub fn poll_transmit(&mut self, _now: Duration, buf: &mut [u8]) -> Option<usize> {
        while let Some(m) = self.outbox.pop() {
            match self.sender.encode_next(&m, buf) {
                Ok(n) => return Some(n),
                Err(_) => self.counters.tx_dropped += 1,
            }
        }
        None
    }

    /// Oldest event not yet taken.
    pub fn poll_event(&mut self) -> Option<NodeEvent> {
        self.events.pop()
    }

    /// Arming state.
    pub fn arm_state(&self) -> ArmState {
        self.supervisor.arm_state()
    }

    /// Link stage.
    pub fn failsafe_state(&self) -> FailsafeState {
        self.supervisor.failsafe_state()
    }

    /// Last supervisor decision.
    pub fn last_output(&self) -> Option<SupervisorOutput> {
        self.last_out
    }

    /// The supervisor (vertical speed, trim) for logs and tests.
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// The attitude estimate of the newest accepted IMU sample.
    pub fn attitude(&self) -> Option<AttitudeState> {
        self.attitude
    }

    /// The estimator.
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// The daemon's battery monitor output, set every tick (`None`: no battery input). A
    /// [`BatteryStatus::land_requested`](crate::battery::BatteryStatus::land_requested) while
    /// Armed makes the next tick land ([`NodeEvent::SelfLand`]; docs/deploy.md "Battery").
    pub fn set_battery(&mut self, status: Option<crate::battery::BatteryStatus>) {
        self.battery = status;
    }

    /// The daemon's loop health, set every tick: `Some(missed)` when the loop missed more than
    /// `preflight.flight_max_missed_ticks` deadlines in the last second. While Armed the next
    /// tick lands ([`NodeEvent::SelfLand`]).
    pub fn set_loop_failing(&mut self, missed: Option<u64>) {
        self.loop_failing = missed;
    }

    /// The daemon's pre-flight verdict over the last second, set every tick before the received
    /// bytes are handled: while it is an `Err`, an Arm is refused with it
    /// ([`Refusal::Preflight`]) and the ack names the check. Nodes without a check (the
    /// lockstep) keep the initial `Ok`.
    pub fn set_preflight(&mut self, verdict: Result<(), PreflightRefusal>) {
        self.preflight = verdict;
    }

    /// Loop deadlines missed since the daemon started (for VehicleHealth and the counters).
    pub fn set_missed_deadlines(&mut self, missed: u64) {
        self.counters.missed_deadlines = missed;
    }

    /// The last [`VehicleNode::set_battery`].
    pub fn battery(&self) -> Option<crate::battery::BatteryStatus> {
        self.battery
    }

    /// The setpoint hold (its horizon follows `failsafe.stale_after_s`).
    pub fn hold(&self) -> &SetpointHold {
        &self.hold
    }

    /// Current tunables (gains, failsafe).
    pub fn tunables(&self) -> &Tunables {
        &self.tunables
    }

    /// Decoder statistics.
    pub fn link_stats(&self) -> &protocol::LinkStats {
        self.decoder.stats()
    }

    /// Node counters.
    pub fn counters(&self) -> NodeCounters {
        self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_setpoint_is_level_and_damps_yaw_rate_within_bounds() {
        let s = level_setpoint(0.3, 0.5, Duration::from_secs(1));
        assert_eq!(s.attitude, AttitudeSetpoint::default());
        assert_eq!(s.u_tilde, 0.3);
        assert!((s.tau_psi_tilde + 2.0).abs() < 1e-12);
        assert_eq!(
            level_setpoint(0.0, -10.0, Duration::ZERO).tau_psi_tilde,
            LEVEL_YAW_ACCEL_LIMIT
        );
        assert_eq!(
            level_setpoint(0.0, f64::NAN, Duration::ZERO).tau_psi_tilde,
            0.0
        );
    }

    /// The ground's frames (setpoints at 50 Hz, heartbeats at 2 Hz with its uptime) as they
    /// arrive when each is delayed by `delay(sent)` [s], in order: (arrival [ms], bytes).
    fn delayed_uplink(until_ms: u64, delay: impl Fn(f64) -> f64) -> Vec<(u64, Vec<u8>)> {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let mut out = Vec::new();
        for (seq, t) in (0..until_ms).step_by(20).enumerate() {
            let sent = t as f64 / 1000.0;
            let mut push = |m: Message| {
                let n = protocol::encode(&m, seq as u8, &mut buf).expect("encodes");
                let at = t + (delay(sent) * 1000.0).round() as u64;
                out.push((at, buf[..n].to_vec()));
            };
            push(Message::Setpoint(protocol::Setpoint {
                u_tilde: 9.81,
                ..protocol::Setpoint::default()
            }));
            if t % 500 == 0 {
                push(Message::Heartbeat(Heartbeat {
                    role: Role::Ground,
                    uptime_ms: t as u32,
                    arm: ArmState::Disarmed,
                    failsafe: FailsafeState::Nominal,
                }));
            }
        }
        // A FIFO: the delay never shrinks faster than time passes, so this keeps the order.
        out.sort_by_key(|(at, _)| *at);
        out
    }

    /// Flies a hovering node (exact attitude, level) on `uplink` for `ticks` ms, arming at tick `arm_at`;
    /// returns the node and its events by tick (IMU events left out).
    fn fly_uplink(
        uplink: &[(u64, Vec<u8>)],
        ticks: u64,
        arm_at: u64,
    ) -> (VehicleNode, Vec<(u64, NodeEvent)>) {
        let mut node = VehicleNode::new(&NodeConfig::paper());
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let mut next = 0;
        let mut events = Vec::new();
        for k in 0..ticks {
            let now = Duration::from_millis(k);
            while next < uplink.len() && uplink[next].0 <= k {
                node.handle_bytes(&uplink[next].1, now);
                next += 1;
            }
            if k == arm_at {
                let n = protocol::encode(
                    &Message::Command(Command {
                        kind: CommandKind::Arm,
                    }),
                    0,
                    &mut buf,
                )
                .expect("encodes");
                node.handle_bytes(&buf[..n], now);
            }
            let s = ImuSample {
                at: now,
                gyro: [0.0, 0.0, 1e-6 * (k % 2) as f64],
                accel: [0.0, 0.0, -9.81],
                exact_attitude: Some(AttitudeState::default()),
            };
            node.tick(Some(&s), now);
            while let Some(e) = node.poll_event() {
                if !matches!(
                    e,
                    NodeEvent::ImuFault(_) | NodeEvent::ImuCoasting | NodeEvent::ImuResumed { .. }
                ) {
                    events.push((k, e));
                }
            }
        }
        (node, events)
    }

    /// The trajectory preview on a sans-IO node, virtual time: a reference uploaded before arm,
    /// one MissionClock, setpoints until 980 ms and then none. With both, the preview flies
    /// the gap past 60 ms (the hold before that, bit for bit) and the link stages come at 1.5 s /
    /// 2 s; an upload while armed is refused and keeps the reference. With the upload but no
    /// alignment, or no upload, the node flies exactly as without the feature (Hold at 0.2 s,
    /// LevelDescend at 0.5 s).
    #[test]
    fn a_valid_preview_flies_the_gap_and_moves_the_stages_later() {
        use common::preview_ref::{AxisTree, MAX_BLOB_LEN, Node, PreviewReference};
        use protocol::wire::preview::{CHUNK_DATA_LEN, MissionClock, PreviewChunk};
        use protocol::{PreviewAck, PreviewStatus};
        // y_d = 0.5 sin(10 t / π): accelerating sideways through the gap.
        let y = AxisTree::new(&[Node::Sin {
            amp: 0.5,
            w: 10.0 / core::f64::consts::PI,
            phase: 0.0,
        }])
        .expect("tree");
        let reference = PreviewReference {
            axes: [AxisTree::default(), y, AxisTree::default()],
        };
        let mut blob = [0u8; MAX_BLOB_LEN];
        let len = reference.encode(CHUNK_DATA_LEN, &mut blob).expect("fits");
        let count = (len / CHUNK_DATA_LEN) as u8;
        let frame = |m: Message, seq: u8| {
            let mut buf = [0u8; protocol::MAX_FRAME_LEN];
            let n = protocol::encode(&m, seq, &mut buf).expect("encodes");
            buf[..n].to_vec()
        };
        let chunk = |upload: u8, i: u8| {
            let mut data = [0u8; CHUNK_DATA_LEN];
            let at = usize::from(i) * CHUNK_DATA_LEN;
            data.copy_from_slice(&blob[at..at + CHUNK_DATA_LEN]);
            frame(
                Message::PreviewChunk(PreviewChunk {
                    upload,
                    index: i,
                    count,
                    data,
                }),
                200 + i,
            )
        };
        let arm = frame(
            Message::Command(Command {
                kind: CommandKind::Arm,
            }),
            250,
        );
        // Mission time runs 0.1 s behind the vehicle's clock.
        let clock = frame(
            Message::MissionClock(MissionClock {
                seq: 25,
                t_us: 400_000,
            }),
            251,
        );
        struct Flight {
            actuation: Vec<Actuation>,
            stages: Vec<FailsafeState>,
            acks: Vec<PreviewAck>,
            node: VehicleNode,
        }
        let fly = |upload: bool, align: bool| {
            let mut node = VehicleNode::new(&NodeConfig::paper());
            let mut f = Flight {
                actuation: Vec::new(),
                stages: Vec::new(),
                acks: Vec::new(),
                node: node.clone(),
            };
            let mut decoder = Decoder::new();
            let mut buf = [0u8; protocol::MAX_FRAME_LEN];
            for k in 0..4100u64 {
                let now = Duration::from_millis(k);
                if k % 20 == 0 && k <= 980 {
                    let sp = protocol::Setpoint::default();
                    node.handle_bytes(&frame(Message::Setpoint(sp), (k / 20) as u8), now);
                }
                if upload && (10..10 + u64::from(count)).contains(&k) {
                    node.handle_bytes(&chunk(1, (k - 10) as u8), now);
                }
                if upload && k == 200 {
                    node.handle_bytes(&chunk(2, 0), now);
                }
                if align && k == 505 {
                    node.handle_bytes(&clock, now);
                }
                if k == 100 {
                    node.handle_bytes(&arm, now);
                }
                let s = ImuSample {
                    at: now,
                    gyro: [0.0, 0.0, 1e-6 * (k % 2) as f64],
                    accel: [0.0, 0.0, -9.81],
                    exact_attitude: Some(AttitudeState::default()),
                };
                f.actuation.push(node.tick(Some(&s), now));
                f.stages.push(node.failsafe_state());
                while let Some(n) = node.poll_transmit(now, &mut buf) {
                    decoder.feed(&buf[..n], |fr| {
                        if let Message::PreviewAck(a) = fr.message {
                            f.acks.push(a);
                        }
                    });
                }
                while node.poll_event().is_some() {}
            }
            f.node = node;
            f
        };
        let plain = fly(false, false);
        let unaligned = fly(true, false);
        let preview = fly(true, true);
        // No preview (no upload, or no alignment): today's node, tick for tick.
        assert_eq!(plain.actuation, unaligned.actuation);
        assert_eq!(plain.stages, unaligned.stages);
        let first = |f: &Flight, st: FailsafeState| f.stages.iter().position(|s| *s == st);
        assert_eq!(first(&plain, FailsafeState::Hold), Some(1180));
        assert_eq!(first(&plain, FailsafeState::LevelDescend), Some(1480));
        // The preview: the hold's output up to 60 ms after the last frame, then its own.
        assert_eq!(plain.actuation[..=1040], preview.actuation[..=1040]);
        assert!((1041..1180).all(|k| plain.actuation[k] != preview.actuation[k]));
        assert_eq!(first(&preview, FailsafeState::Hold), Some(2480));
        assert_eq!(first(&preview, FailsafeState::LevelDescend), Some(2980));
        assert_eq!(preview.node.counters().preview_ticks, 2979 - 1041 + 1);
        assert_eq!(preview.node.counters().mission_clocks, 1);
        assert_eq!(unaligned.node.counters().preview_ticks, 0);
        // The acks: receiving, then accepted with the blob's CRC; the upload in flight refused.
        let crc = protocol::checksum::crc32c(&blob[..len]);
        let last = preview.acks[usize::from(count) - 1];
        assert_eq!(
            (last.upload, last.status, last.crc),
            (1, PreviewStatus::Accepted, crc)
        );
        assert!(
            preview.acks[..usize::from(count) - 1]
                .iter()
                .all(|a| a.status == PreviewStatus::Receiving)
        );
        let refused = preview.acks[usize::from(count)];
        assert_eq!(
            (refused.upload, refused.status),
            (2, PreviewStatus::RefusedArmed)
        );
        assert_eq!(preview.acks.len(), usize::from(count) + 1);
    }

    /// A queue builds from 2 s at 0.7 s/s to 0.56 s and drains at 0.5 s/s: late on the heartbeat
    /// sent at 2.5 s (0.35 s late, arriving at 2.85 s), the link stages run as on a lost link from
    /// the last fresh setpoint, and on time again on the heartbeat sent at 4 s (the one at 3.5 s is
    /// 0.21 s late, above half the limit).
    #[test]
    fn late_setpoints_are_echoed_not_flown_and_the_stages_follow_as_on_a_lost_link() {
        let delay = |t: f64| {
            let up = (t - 2.0).clamp(0.0, 0.8) * 0.7;
            (up - (t - 2.8).max(0.0) * 0.5).max(0.0)
        };
        let uplink = delayed_uplink(6000, delay);
        let (node, events) = fly_uplink(&uplink, 6000, 1000);
        let late: Vec<_> = events
            .iter()
            .filter(|(_, e)| !matches!(e, NodeEvent::Command { .. } | NodeEvent::Arm { .. }))
            .collect();
        // The last fresh setpoint is the one sent with that heartbeat (just before it, in the same
        // tick): Hold 0.2 s after it, LevelDescend 0.5 s after. On time at 4.0 s: the setpoint sent
        // with that heartbeat came just before it (late: 75 ignored, 2.86..=4.0 s), the next one
        // at 4.02 s is flown.
        assert_eq!(late.len(), 5, "{late:?}");
        assert!(
            matches!(late[0], (2850, NodeEvent::SetpointsLate { lateness_s }) if (lateness_s - 0.35).abs() < 1e-3),
            "{late:?}"
        );
        assert_eq!(
            (late[1].0, late[1].1),
            (
                3050,
                NodeEvent::Failsafe {
                    from: FailsafeState::Nominal,
                    to: FailsafeState::Hold
                }
            )
        );
        assert_eq!(
            (late[2].0, late[2].1),
            (
                3350,
                NodeEvent::Failsafe {
                    from: FailsafeState::Hold,
                    to: FailsafeState::LevelDescend
                }
            )
        );
        assert!(
            matches!(late[3], (4000, NodeEvent::SetpointsOnTime { lateness_s, ignored: 75 }) if lateness_s.abs() < 1e-3),
            "{late:?}"
        );
        assert_eq!(
            (late[4].0, late[4].1),
            (
                4020,
                NodeEvent::Failsafe {
                    from: FailsafeState::LevelDescend,
                    to: FailsafeState::Nominal
                }
            )
        );
        let c = node.counters();
        assert_eq!((c.late_episodes, c.setpoints_late), (1, 75));
        assert_eq!(c.setpoints + c.setpoints_late, 300);
        assert_eq!(node.arm_state(), ArmState::Armed);
        // Hold, LevelDescend, Nominal.
        assert_eq!(c.failsafe_transitions, 3);
    }

    /// Late for longer than `stale_after_s` when the Arm arrives: refused as without fresh
    /// setpoints (within `stale_after_s` of the verdict the last fresh one still counts, as on a
    /// lost link).
    #[test]
    fn a_late_uplink_refuses_to_arm() {
        // Late on the heartbeat sent at 0.5 s (0.35 s, arriving at 0.85 s), with the setpoint
        // that came just before it the last fresh one.
        let uplink = delayed_uplink(2000, |t| t * 0.7);
        let (node, events) = fly_uplink(&uplink, 2000, 1051);
        assert!(
            events.contains(&(
                1051,
                NodeEvent::Command {
                    kind: CommandKind::Arm,
                    refused: Some(Refusal::StaleSetpoints)
                }
            )),
            "{events:?}"
        );
        assert!(node.uplink_lateness().is_late());
        assert_eq!(node.arm_state(), ArmState::Disarmed);
        // No setpoint flown since 0.85 s, but each is echoed as it arrives (one every ≈ 34 ms at
        // this growth), so the ground keeps measuring the delay.
        let echo = node
            .setpoint_echo(Duration::from_millis(1999))
            .expect("echoed");
        assert!(echo.age_code < 350, "{echo:?}");
        assert!(node.counters().setpoints_late > 30);
        // The same stream on time arms.
        let (node, _) = fly_uplink(&delayed_uplink(2000, |_| 0.005), 2000, 1051);
        assert_eq!(node.arm_state(), ArmState::Armed);
        assert_eq!(node.uplink_lateness().max_lateness_s(), 0.0);
    }

    /// Hovering on the ideal estimator with a live (alternating) IMU, then the IMU freezes for
    /// 300 ms: refused after 10 identical samples, coasted, logged once each way and counted;
    /// the motors keep running and the vehicle stays armed.
    #[test]
    fn a_frozen_imu_is_refused_coasted_logged_and_counted() {
        let mut node = VehicleNode::new(&NodeConfig::paper());
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let mut now = Duration::from_secs(1);
        let mut seq = 0u8;
        let mut send = |node: &mut VehicleNode, m: Message, now: Duration| {
            let n = protocol::encode(&m, seq, &mut buf).expect("encodes");
            seq = seq.wrapping_add(1);
            node.handle_bytes(&buf[..n], now);
        };
        let sample = |now: Duration, k: u64| ImuSample {
            at: now,
            gyro: [0.0, 0.0, 1e-6 * (k % 2) as f64],
            accel: [0.0, 0.0, -9.81],
            exact_attitude: Some(AttitudeState::default()),
        };
        let mut frozen = None;
        let mut events = Vec::new();
        for k in 0..1000u64 {
            if k % 20 == 0 {
                send(
                    &mut node,
                    Message::Setpoint(protocol::Setpoint::default()),
                    now,
                );
            }
            if k == 50 {
                send(
                    &mut node,
                    Message::Command(Command {
                        kind: CommandKind::Arm,
                    }),
                    now,
                );
            }
            let s = if (400..700).contains(&k) {
                *frozen.get_or_insert(sample(now, k))
            } else {
                sample(now, k)
            };
            let s = ImuSample { at: now, ..s };
            let act = node.tick(Some(&s), now);
            if k > 60 {
                assert!(act.armed, "cut at tick {k}");
            }
            while let Some(e) = node.poll_event() {
                if matches!(
                    e,
                    NodeEvent::ImuFault(_) | NodeEvent::ImuCoasting | NodeEvent::ImuResumed { .. }
                ) {
                    events.push((k, e));
                }
            }
            now += Duration::from_millis(1);
        }
        // Ticks 400..=410 are the sample and 10 identical repeats, all taken; 411 is refused;
        // coasting starts 2 ms after the last accepted one; tick 700's live sample happens to
        // equal the frozen one (same parity), so 701 ends it.
        assert_eq!(
            events,
            [
                (411, NodeEvent::ImuFault(ImuFault::Frozen)),
                (412, NodeEvent::ImuCoasting),
                (701, NodeEvent::ImuResumed { ticks: 289 }),
            ]
        );
        let c = node.counters().imu;
        assert_eq!(
            (c.freezes, c.frozen_samples, c.gaps, c.coast_ticks),
            (1, 290, 1, 289)
        );
        assert_eq!(node.arm_state(), ArmState::Armed);
    }
}
