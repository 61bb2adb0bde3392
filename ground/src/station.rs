//! The ground pipeline, sans-IO: poses in → pose filter → ground law at the pose rate → setpoint frames at
//! 50 Hz out, plus the mission (wait for pose → arm → fly the scenario → land → disarm), commands with
//! retry until acknowledged, heartbeats, and the decoding of what the vehicle sends back.
//!
//! quinn-proto style: `handle_*` take inputs, `poll_*` hand out outputs, `now` is always a parameter (a
//! monotonic [`Duration`] since an arbitrary epoch). The daemon, the tests and any simulator drive the very
//! same code.
//!
//! Why the integrators freeze: β1, β2 integrate tracking errors. While the vehicle is not flying under the
//! ground's setpoints (before takeoff, after touchdown, or while its failsafe holds/levels because frames
//! are not arriving) the errors say nothing about the perturbation, and integrating them would wind β up
//! so that the vehicle lurches when frames return. So the law integrates only while the mission is flying
//! *and* the latest telemetry (fresh, ≤ [`StationConfig::telemetry_timeout`]) says Armed + Nominal.

use core::time::Duration;
use std::collections::VecDeque;

use nalgebra::Vector3;
use protocol::{
    AckStatus, ArmState, Command, CommandAck, CommandKind, Decoder, FailsafeState, Heartbeat,
    LinkDecoder, LinkSender, LinkStats, Message, MessageType, RefusalReason, Role, Sender,
    Setpoint, Telemetry, VehicleHealth,
};

use crate::delay_predictor::DelayPredictor;
use crate::law::{GroundOutput, PoseEstimate};
use crate::pid::GroundController;
use crate::pid::handshake::{CONTROLLER_PARAM_ID, ControllerHandshake, ControllerKind};
use crate::pose::sim_pose_wire::StatusDatagram;
use crate::pose_filter::{PoseFilter, PoseFilterStats, PoseMeasurement, PoseVerdict};
use crate::preview_upload::{PreviewUploader, UploadState};
use crate::response_delay::ResponseDelay;
use crate::scenario::Scenario;
use crate::takeoff_gate::TakeoffGate;
use crate::trajectory::{RefSample, SampleMemo};
use crate::uplink_latency::{DelayReport, UplinkLatency, UplinkLatencyStats};
use crate::vehicle_link::{LinkState, VehicleLink};
use crate::waveform::Deriv;

/// What a ground started next to an already armed, flying vehicle does after it attached (holding the
/// vehicle where it is): `--on-attach`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum AttachMode {
    /// Land from where it is (the default: an unknown situation ends on the floor).
    #[default]
    Land,
    /// Hold the position until the operator lands (SIGINT) or the mission is aborted.
    Hold,
    /// Fly to the scenario's start point at `land_speed` and fly the mission from there.
    Resume,
}

/// Timing and mission settings. Defaults are the paper's rates and conservative lab values.
#[derive(Debug, Clone, PartialEq)]
pub struct StationConfig {
    /// Setpoint frame period [s]; 20 ms is the paper's 50 Hz.
    pub setpoint_period: Duration,
    /// Heartbeat period [s].
    pub heartbeat_period: Duration,
    /// Delay before a command without ack is resent [s].
    pub command_retry: Duration,
    /// Sends of one command before giving up [count].
    pub command_attempts: u32,
    /// Setpoints sent before the arm command, so the vehicle sees them fresh [s].
    pub pre_arm: Duration,
    /// No setpoints are sent when the newest pose is older than this [s]: without pose the ground cannot
    /// control, and silence lets the vehicle's failsafe act instead of flying on a stale command.
    pub pose_timeout: Duration,
    /// Telemetry older than this counts as "vehicle state unknown" (integrators freeze) and the link as
    /// degraded [s].
    pub telemetry_timeout: Duration,
    /// Nothing at all from the vehicle for this long: link lost [s] (≥ `telemetry_timeout`).
    pub link_lost_after: Duration,
    /// Flying without fresh telemetry for this long aborts the mission to land [s].
    pub blind_abort_after: Duration,
    /// Distance between the estimate and the reference above which the mission aborts to land [m].
    pub max_tracking_error: f64,
    /// How long the error must stay above `max_tracking_error` before the abort [s] (one noisy
    /// sample is not a fault).
    pub tracking_error_hold: Duration,
    /// After the vehicle was in a failsafe stage (or the ground without telemetry), the tracking error
    /// is not checked for this long [s]: while levelled the vehicle drifts metres (4.4 m in a 3 s
    /// outage on paper-18) and flies back once it follows again; that error says nothing about control.
    pub tracking_error_grace: Duration,
    /// Horizontal distance from the origin beyond which the mission aborts to land [m].
    pub geofence_radius: f64,
    /// Height above the floor beyond which the mission aborts to land [m].
    pub geofence_height: f64,
    /// What to do after attaching to a vehicle found armed.
    pub on_attach: AttachMode,
    /// Descent speed of the landing reference [m/s].
    pub land_speed: f64,
    /// Height above the floor at which the vehicle counts as landed [m].
    pub touchdown_height: f64,
    /// Time spent at or below `touchdown_height` before disarming [s].
    pub touchdown_settle: Duration,
    /// Arm and fly as soon as pose arrives; `false` waits for [`Station::request_start`].
    pub auto_start: bool,
    /// Mission length override [s]; `None` uses the scenario's `duration_s`.
    pub duration: Option<f64>,
    /// Line rate of the serial link [bit/s, 8N1] (`None`: unpaced): the air time of a setpoint
    /// and a telemetry frame, which the uplink-delay measurement takes out of the round trip.
    pub link_baud: Option<u32>,
    /// Longest look-ahead of the delay compensation [s], 0..=0.5 (0: off). The law aims at the
    /// time its setpoint will be applied: it runs on the pose predicted that far ahead and the
    /// reference at that time, by the measured uplink delay plus the wait for the next setpoint
    /// slot (docs/latency.md). 0.25 s: the pose filter's constant-acceleration prediction over
    /// it errs by jerk·h³/6 ≈ 4 cm at paper-15's 16 m/s³, and a longer delay is beyond what the
    /// vehicle should be flown at anyway (the growth report's bound).
    pub latency_compensation_max: Duration,
    /// Whether the pose filter takes the model acceleration of the setpoints the vehicle flies as
    /// its known input, with the vehicle's response delay measured on it and added to the
    /// look-ahead (docs/latency.md, "The known input"); backstepping law only. `false`: neither;
    /// the filter's `pos_jerk_psd` then covers all of the motion and its lag stands in for the
    /// response delay.
    pub known_acceleration: bool,
    /// Longest wait for a vehicle to lift off after arming [s]: while it has not, the mission
    /// clock stands still (`takeoff_gate`); past this the mission aborts to land. 5 s: β1z makes
    /// up a thrust shortfall of a vehicle 1.6× heavier than the model in about 1 s.
    pub takeoff_timeout: Duration,
    /// Whether a previewable reference is uploaded to the vehicle before arm (with the 1 Hz
    /// MissionClock in flight) so that it flies the trajectory through a setpoint gap
    /// (docs/failsafe.md, "Preview"). Default on; a reference outside the preview's class is
    /// never uploaded (logged once).
    pub preview: bool,
}

impl Default for StationConfig {
    fn default() -> Self {
        Self {
            setpoint_period: Duration::from_millis(20),
            heartbeat_period: Duration::from_millis(500),
            command_retry: Duration::from_millis(100),
            command_attempts: 30,
            pre_arm: Duration::from_millis(300),
            pose_timeout: Duration::from_millis(200),
            telemetry_timeout: Duration::from_millis(500),
            link_lost_after: Duration::from_secs(2),
            blind_abort_after: Duration::from_secs(5),
            max_tracking_error: 2.0,
            tracking_error_hold: Duration::from_millis(500),
            tracking_error_grace: Duration::from_secs(10),
            geofence_radius: 20.0,
            geofence_height: 5.0,
            on_attach: AttachMode::Land,
            land_speed: 0.3,
            touchdown_height: 0.05,
            touchdown_settle: Duration::from_millis(500),
            auto_start: true,
            duration: None,
            link_baud: None,
            latency_compensation_max: Duration::from_millis(250),
            known_acceleration: true,
            takeoff_timeout: Duration::from_secs(5),
            preview: true,
        }
    }
}

/// Where the mission is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissionPhase {
    /// No pose yet: nothing to control.
    WaitPose,
    /// Pose is there; sending setpoints for t = 0 and, after `pre_arm`, the arm command.
    Arming,
    /// Flying the scenario's reference.
    Flying,
    /// Following a reference that descends to the floor.
    Landing,
    /// Disarm sent, waiting for the ack.
    Disarming,
    /// Disarmed after a completed (or interrupted) mission.
    Done,
    /// Gave up: a command was never acknowledged, or the vehicle disarmed itself in flight.
    Aborted,
}

impl MissionPhase {
    /// Code in [`StatusDatagram::phase`].
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The phase with wire code `code`, if there is one.
    pub fn from_code(code: u8) -> Option<Self> {
        [
            MissionPhase::WaitPose,
            MissionPhase::Arming,
            MissionPhase::Flying,
            MissionPhase::Landing,
            MissionPhase::Disarming,
            MissionPhase::Done,
            MissionPhase::Aborted,
        ]
        .into_iter()
        .find(|p| p.code() == code)
    }

    /// Whether the flight itself is over: disarming, done or aborted (a simulator stops recording).
    pub fn flight_over(self) -> bool {
        matches!(
            self,
            MissionPhase::Disarming | MissionPhase::Done | MissionPhase::Aborted
        )
    }

    /// Lower-case name for logs and CSV.
    pub fn name(self) -> &'static str {
        match self {
            MissionPhase::WaitPose => "wait-pose",
            MissionPhase::Arming => "arming",
            MissionPhase::Flying => "flying",
            MissionPhase::Landing => "landing",
            MissionPhase::Disarming => "disarming",
            MissionPhase::Done => "done",
            MissionPhase::Aborted => "aborted",
        }
    }

    /// Whether the mission is over (nothing more will be commanded).
    pub fn is_finished(self) -> bool {
        matches!(self, MissionPhase::Done | MissionPhase::Aborted)
    }
}

/// Things the daemon may want to log or record.
#[derive(Debug, Clone, PartialEq)]
pub enum StationEvent {
    /// Telemetry arrived.
    Telemetry {
        /// When it arrived.
        at: Duration,
        /// What it said.
        telemetry: Telemetry,
    },
    /// The mission changed phase.
    Phase {
        /// When.
        at: Duration,
        /// New phase.
        phase: MissionPhase,
        /// Why, for the log.
        reason: &'static str,
    },
    /// A command was acknowledged (a refusal is logged at WARN with its reason).
    Ack {
        /// Which.
        kind: CommandKind,
        /// Accepted, or refused and why.
        status: AckStatus,
    },
    /// The vehicle link changed state (logged at WARN unless it became connected).
    Link {
        /// When.
        at: Duration,
        /// The state before.
        from: LinkState,
        /// The state now.
        to: LinkState,
    },
    /// The uplink's queue is growing, or its delay is beyond
    /// [`crate::uplink_latency::LATE_BOUND_S`] (logged at WARN with the figures).
    LinkDelay {
        /// When.
        at: Duration,
        /// The measured delay and its trend.
        report: DelayReport,
    },
    /// A VehicleHealth frame whose fault counters (all but the missed deadlines) differ from the
    /// previous one: the vehicle counted new faults (logged at WARN with the counts).
    VehicleHealth {
        /// When it arrived.
        at: Duration,
        /// The counters now.
        health: VehicleHealth,
    },
    /// Something the operator must know about (logged at WARN): an abort, a refusal, an attach.
    Warning {
        /// When.
        at: Duration,
        /// What happened, for the log.
        message: &'static str,
    },
}

/// Counters for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StationStats {
    /// Setpoint frames produced [frames].
    pub setpoints_sent: u64,
    /// Heartbeats produced [frames].
    pub heartbeats_sent: u64,
    /// Command frames produced, resends included [frames].
    pub commands_sent: u64,
    /// Law steps run [steps].
    pub law_steps: u64,
    /// Poses handled [poses].
    pub poses: u64,
    /// Telemetry frames received [frames].
    pub telemetry_received: u64,
    /// Setpoint slots skipped because the pose was stale [slots].
    pub setpoints_withheld: u64,
    /// Commands the vehicle explicitly refused [count].
    pub commands_refused: u64,
}

#[derive(Debug, Clone, Copy)]
struct PendingCommand {
    kind: CommandKind,
    next_send: Duration,
    attempts: u32,
}

#[derive(Debug, Clone, Copy)]
struct Landing {
    start: Duration,
    from: Vector3<f64>,
    psi: f64,
}

/// A fixed position to hold (after an attach), and where to go from there on `resume`.
#[derive(Debug, Clone, Copy)]
struct Hold {
    start: Duration,
    at: Vector3<f64>,
    psi: f64,
    /// Resume: fly from `at` to the scenario's start at `land_speed`, then start the mission.
    resume: bool,
}

/// The ground station pipeline.
pub struct Station {
    cfg: StationConfig,
    scenario: Scenario,
    filter: PoseFilter,
    law: GroundController,
    handshake: ControllerHandshake,
    sender: LinkSender,
    decoder: LinkDecoder,
    phase: MissionPhase,
    phase_since: Duration,
    mission_start: Option<Duration>,
    /// The take-off gate from arming until lift-off (`None` after an attach: already airborne).
    takeoff: Option<TakeoffGate>,
    /// While the gate holds: the mission time the reference stands still at [s].
    takeoff_hold_t: Option<f64>,
    /// How long the take-off waited for lift-off in all [s].
    takeoff_waited: Duration,
    landing: Option<Landing>,
    arm_at: Option<Duration>,
    touchdown_since: Option<Duration>,
    pending: Option<PendingCommand>,
    last_law_at: Option<Duration>,
    last_pose_at: Option<Duration>,
    est: PoseEstimate,
    output: GroundOutput,
    reference: RefSample,
    /// The scenario reference's last samples ([`Station::reference_at`] asks for some twice).
    reference_memo: SampleMemo,
    setpoint: Option<Setpoint>,
    next_setpoint: Option<Duration>,
    next_heartbeat: Duration,
    started_at: Option<Duration>,
    telemetry: Option<(Duration, Telemetry)>,
    /// The vehicle decoder's counters, from its latest LinkStatus frame.
    vehicle_link: Option<protocol::LinkStatus>,
    /// The vehicle's fault counters, from its latest VehicleHealth frame.
    vehicle_health: Option<VehicleHealth>,
    /// The uplink's delay, from the setpoint echo in telemetry.
    latency: UplinkLatency,
    /// The look-ahead of the last law step [s].
    horizon: f64,
    /// The law's recent commands, to predict the pose over the look-ahead.
    predictor: DelayPredictor,
    /// The vehicle's response delay, measured on the pose filter.
    response: ResponseDelay,
    /// Capture time of the last pose the response delay was measured on.
    response_at: Option<Duration>,
    vehicle_heartbeat: Option<(Duration, Heartbeat)>,
    events: VecDeque<StationEvent>,
    stats: StationStats,
    link: VehicleLink,
    /// Why the mission was aborted while airborne: it still lands, then ends `Aborted`.
    abort: Option<&'static str>,
    /// The last command the vehicle refused, and its reason (for the exit line and summary).
    refusal: Option<(CommandKind, RefusalReason)>,
    /// The reason given when the phase became `Aborted` (an abort before take-off, e.g. a
    /// refused Arm, sets no `abort`).
    aborted_because: Option<&'static str>,
    /// Since when the tracking error is above its limit.
    tracking_error_since: Option<Duration>,
    /// When the vehicle was last seen not following (failsafe stage, or no fresh telemetry).
    unfollowed_at: Option<Duration>,
    /// Holding a position instead of flying the scenario (attach).
    hold: Option<Hold>,
    /// Whether the ground attached to an airborne vehicle instead of arming it.
    attached: bool,
    /// Whether the "waiting for the vehicle's state" warning was given.
    warned_unknown: bool,
    /// Whether an Arm command was ever sent (a vehicle found armed after that is ours, not an attach).
    arm_sent: bool,
    /// Arms resent after a transient refusal ([`ARM_RETRIES`] at most).
    arm_retries: u32,
    /// Since when the ground flies the vehicle (arm acknowledged or attached).
    airborne_since: Option<Duration>,
    /// Whether the filter is in a pose loss: a run of gate rejections or a frozen stream (for the
    /// warning on entry).
    in_pose_loss: bool,
    /// The trajectory preview's upload (`None`: off, or the reference is not previewable).
    preview: Option<PreviewUploader>,
    /// Mission time [s] the current `setpoint` was computed for, while it follows the running
    /// scenario reference (`None` otherwise: take-off wait, hold, landing).
    setpoint_for: Option<f64>,
    /// Sequence number and mission time [µs, modulo 2³²: the wire's `t_us`] of the newest
    /// setpoint sent with one.
    sent_for: Option<(u8, u32)>,
    next_mission_clock: Duration,
    /// When the next "withheld" mark may go out (at most [`WITHHELD_MARK_PERIOD`] apart).
    next_withheld_mark: Duration,
    /// The last setpoint slot withheld one because the pose was not fresh.
    withholding: bool,
}

/// How many times an Arm refused for a transient reason ([`RefusalReason::is_transient`]) is
/// sent again, each after the pre-arm setpoints (`mission.pre_arm_ms`), before the refusal ends
/// the mission: 3, about a second of retrying at the default 300 ms.
pub const ARM_RETRIES: u32 = 3;

/// Period of the "withheld" marks (MissionClock with [`protocol::MissionClock::WITHHELD_US`])
/// while the station withholds setpoints for a stale pose: 10 Hz, so a mark lost on the link is
/// followed by another within 0.1 s, at 90 B/s in place of the 800 B/s of setpoints not sent.
const WITHHELD_MARK_PERIOD: Duration = Duration::from_millis(100);

fn constant(v: f64) -> Deriv {
    [v, 0.0, 0.0, 0.0, 0.0]
}

/// Rounds of the preview's upload (each resends the chunks not yet held) before the station
/// gives up and arms without it: a vehicle that does not know the messages holds the arm for
/// 5 rounds (1.6 s with no baud limit, ≈ 10 s at 9600 baud), not the 30 command attempts' worth.
const UPLOAD_ROUNDS: u32 = 5;

impl Station {
    /// A station flying `scenario` with the given law (a `GroundLaw`, a `PidGroundLaw` or a
    /// [`GroundController`]) and pose filter.
    pub fn new(
        cfg: StationConfig,
        scenario: Scenario,
        law: impl Into<GroundController>,
        filter: PoseFilter,
    ) -> Self {
        let law = law.into();
        let cfg_link = (cfg.telemetry_timeout, cfg.link_lost_after);
        let baud = cfg.link_baud;
        Self {
            cfg,
            scenario,
            filter,
            handshake: ControllerHandshake::new(law.kind()),
            law,
            sender: LinkSender::Plain(Sender::new()),
            decoder: LinkDecoder::Plain(Decoder::new()),
            phase: MissionPhase::WaitPose,
            phase_since: Duration::ZERO,
            mission_start: None,
            takeoff: None,
            takeoff_hold_t: None,
            takeoff_waited: Duration::ZERO,
            landing: None,
            arm_at: None,
            touchdown_since: None,
            pending: None,
            last_law_at: None,
            last_pose_at: None,
            est: PoseEstimate::default(),
            output: GroundOutput::default(),
            reference: RefSample::default(),
            reference_memo: SampleMemo::default(),
            setpoint: None,
            next_setpoint: None,
            next_heartbeat: Duration::ZERO,
            started_at: None,
            telemetry: None,
            vehicle_link: None,
            vehicle_health: None,
            latency: UplinkLatency::new(
                baud,
                MessageType::Setpoint.frame_len(),
                MessageType::Telemetry.frame_len(),
            ),
            horizon: 0.0,
            // The paper's g, that of every law the station runs (GroundGains::paper, PID).
            predictor: DelayPredictor::new(crate::gains::PAPER_GRAVITY),
            response: ResponseDelay::new(),
            response_at: None,
            vehicle_heartbeat: None,
            events: VecDeque::new(),
            stats: StationStats::default(),
            link: VehicleLink::new(cfg_link.0, cfg_link.1),
            abort: None,
            refusal: None,
            aborted_because: None,
            tracking_error_since: None,
            unfollowed_at: None,
            hold: None,
            attached: false,
            warned_unknown: false,
            arm_sent: false,
            arm_retries: 0,
            airborne_since: None,
            in_pose_loss: false,
            preview: None,
            setpoint_for: None,
            sent_for: None,
            next_mission_clock: Duration::ZERO,
            next_withheld_mark: Duration::ZERO,
            withholding: false,
        }
        .with_preview()
    }

    /// The preview's upload of the scenario's reference, if on and previewable (else logged once).
    fn with_preview(mut self) -> Self {
        if self.cfg.preview {
            match PreviewUploader::new(&self.scenario.reference, 1) {
                Ok(u) => self.preview = Some(u),
                Err(e) => tracing::info!(
                    "trajectory preview: not uploaded, the vehicle flies gaps on its hold: {e}"
                ),
            }
        }
        self
    }

    /// Whether the vehicle holds the preview.
    pub fn preview_state(&self) -> Option<UploadState> {
        self.preview.as_ref().map(PreviewUploader::state)
    }

    /// Time between two chunks of the upload: what the line carries beside the periodic
    /// streams (at 100 %: the upload is short and before arm), at most one per setpoint period;
    /// `None` if the line has no room for it (the upload is then not made).
    fn chunk_pace(&self) -> Option<Duration> {
        use protocol::budget::{Budget, frame_bytes, ground_uplink, line_bytes_per_s};
        let period = self.cfg.setpoint_period;
        let Some(baud) = self.cfg.link_baud else {
            return Some(period);
        };
        let auth = self.decoder.is_authenticated();
        let hz = |d: Duration| 1.0 / d.as_secs_f64().max(1e-3);
        let periodic = Budget::of(
            &ground_uplink(hz(self.cfg.setpoint_period), hz(self.cfg.heartbeat_period)),
            auth,
            baud,
        )
        .bytes_per_s;
        let spare = line_bytes_per_s(baud) - periodic;
        let chunk = frame_bytes(MessageType::PreviewChunk, auth) as f64;
        // Less than a chunk's worth of room per second: 11 chunks would hold the arm for
        // longer than the whole pre-arm wait is worth.
        if spare <= chunk {
            return None;
        }
        Some(period.max(Duration::from_secs_f64(chunk / spare)))
    }

    /// Mission length [s].
    pub fn duration(&self) -> f64 {
        self.cfg.duration.unwrap_or(self.scenario.duration_s)
    }

    /// Current phase.
    pub fn phase(&self) -> MissionPhase {
        self.phase
    }

    /// Mission time [s] (`None` before takeoff). It stands still while the take-off waits for
    /// lift-off (`takeoff_gate`), so it can lag the time since arming.
    pub fn mission_time(&self, now: Duration) -> Option<f64> {
        self.mission_elapsed(now).map(|e| e.as_secs_f64())
    }

    /// How long the take-off has waited for lift-off, the mission clock standing still [s].
    pub fn takeoff_waited(&self) -> Duration {
        self.takeoff_waited
    }

    /// Mission time as a duration (`None` before takeoff): see [`Self::mission_time`].
    pub fn mission_elapsed(&self, now: Duration) -> Option<Duration> {
        self.mission_start.map(|s| now.saturating_sub(s))
    }

    /// The latest pose estimate.
    pub fn estimate(&self) -> &PoseEstimate {
        &self.est
    }

    /// The latest law output.
    pub fn output(&self) -> &GroundOutput {
        &self.output
    }

    /// The reference used by the latest law step.
    pub fn reference(&self) -> &RefSample {
        &self.reference
    }

    /// The latest telemetry and when it arrived.
    pub fn telemetry(&self) -> Option<&(Duration, Telemetry)> {
        self.telemetry.as_ref()
    }

    /// The vehicle's link counters (replays, MAC failures, downgrades … it refused), from its
    /// latest LinkStatus frame (1 Hz); None before the first.
    pub fn vehicle_link(&self) -> Option<&protocol::LinkStatus> {
        self.vehicle_link.as_ref()
    }

    /// Whether the law's integrators (β1, β2) are running.
    pub fn integrating(&self) -> bool {
        self.law.is_integrating()
    }

    /// The controller this station runs (the vehicle must run the same: [`ControllerHandshake`]).
    pub fn controller(&self) -> ControllerKind {
        self.law.kind()
    }

    /// Counters.
    pub fn stats(&self) -> StationStats {
        self.stats
    }

    /// What the pose filter refused.
    pub fn pose_filter_stats(&self) -> PoseFilterStats {
        self.filter.stats()
    }

    /// The vehicle link's state (as of the latest input or poll).
    pub fn link_state(&self) -> LinkState {
        self.link.state()
    }

    /// The vehicle link's counters.
    pub fn link_state_stats(&self) -> crate::vehicle_link::LinkStateStats {
        self.link.stats()
    }

    /// Why the mission was aborted, if it was.
    pub fn abort_reason(&self) -> Option<&'static str> {
        match self.phase {
            MissionPhase::Aborted => self.abort.or(self.aborted_because).or(Some("aborted")),
            _ => self.abort,
        }
    }

    /// The last command the vehicle refused and the reason its ack gave, if any.
    pub fn refusal(&self) -> Option<(CommandKind, RefusalReason)> {
        self.refusal
    }

    /// Whether the ground attached to a vehicle it found armed, instead of arming it.
    pub fn attached(&self) -> bool {
        self.attached
    }

    /// The vehicle's arming state from its newest telemetry or heartbeat no older than
    /// `link_lost_after`; `None` when nothing that recent came.
    pub fn vehicle_arm_state(&self, now: Duration) -> Option<ArmState> {
        let tm = self.telemetry.map(|(at, t)| (at, t.arm));
        let hb = self.vehicle_heartbeat.map(|(at, h)| (at, h.arm));
        let newest = match (tm, hb) {
            (Some(a), Some(b)) => Some(if b.0 > a.0 { b } else { a }),
            (a, b) => a.or(b),
        };
        newest
            .filter(|(at, _)| now.saturating_sub(*at) <= self.cfg.link_lost_after)
            .map(|(_, arm)| arm)
    }

    /// Replaces the link's two ends: a keyed link is `LinkSender::Auth` (direction ground → vehicle)
    /// and `LinkDecoder::Auth` (vehicle → ground); [`Station::new`] builds an unauthenticated one.
    pub fn with_link(mut self, sender: LinkSender, decoder: LinkDecoder) -> Self {
        self.sender = sender;
        self.decoder = decoder;
        let auth = self.decoder.is_authenticated();
        let len = |t: MessageType| protocol::budget::frame_bytes(t, auth);
        self.latency = UplinkLatency::new(
            self.cfg.link_baud,
            len(MessageType::Setpoint),
            len(MessageType::Telemetry),
        );
        self
    }

    /// The vehicle's fault counters, from its latest VehicleHealth frame.
    pub fn vehicle_health(&self) -> Option<&VehicleHealth> {
        self.vehicle_health.as_ref()
    }

    /// The uplink-delay measurement's figures.
    pub fn uplink_latency(&self) -> UplinkLatencyStats {
        self.latency.stats()
    }

    /// The measured uplink delay [s] (`None` before the first echo).
    pub fn uplink_delay(&self) -> Option<f64> {
        self.latency.estimate()
    }

    /// The vehicle's response delay as measured so far [s] (`ground::response_delay`; 0 with
    /// `known_acceleration` off).
    pub fn response_delay(&self) -> f64 {
        self.response.delay_s()
    }

    /// How far ahead the last law step aimed [s] (0: no compensation).
    pub fn compensation_horizon(&self) -> f64 {
        self.horizon
    }

    /// Whether the link is authenticated.
    pub fn is_authenticated(&self) -> bool {
        self.decoder.is_authenticated()
    }

    /// The transmit side (a keyed daemon extends its counter reservation through it).
    pub fn link_sender_mut(&mut self) -> &mut LinkSender {
        &mut self.sender
    }

    /// The highest counter accepted on a keyed downlink (to persist).
    pub fn rx_highest_counter(&self) -> Option<u64> {
        self.decoder.highest_counter()
    }

    /// What the decoder saw on the downlink.
    pub fn link_stats(&self) -> &LinkStats {
        self.decoder.stats()
    }

    /// Next event for the log, if any.
    pub fn poll_event(&mut self) -> Option<StationEvent> {
        self.events.pop_front()
    }

    /// The status datagram for a simulator.
    pub fn status(&self, now: Duration) -> StatusDatagram {
        StatusDatagram {
            phase: self.phase.code(),
            mission_t: self.mission_time(now).unwrap_or(f64::NAN),
            ref_pos: Vector3::new(
                self.reference.x[0],
                self.reference.y[0],
                self.reference.z[0],
            ),
            ref_psi: self.reference.psi[0],
            frames_sent: self.stats.setpoints_sent,
            beta12: [
                self.output.beta1[0] as f32,
                self.output.beta1[1] as f32,
                self.output.beta2[0] as f32,
                self.output.beta2[1] as f32,
            ],
        }
    }

    fn set_phase(&mut self, phase: MissionPhase, now: Duration, reason: &'static str) {
        if self.phase != phase {
            if phase == MissionPhase::Aborted {
                self.aborted_because.get_or_insert(reason);
            }
            self.phase = phase;
            self.phase_since = now;
            self.events.push_back(StationEvent::Phase {
                at: now,
                phase,
                reason,
            });
        }
    }

    fn queue(&mut self, kind: CommandKind, now: Duration) {
        self.pending = Some(PendingCommand {
            kind,
            next_send: now,
            attempts: 0,
        });
    }

    /// Starts the mission when `auto_start` is off.
    pub fn request_start(&mut self, now: Duration) {
        if self.phase == MissionPhase::Arming && self.arm_at.is_none() {
            self.arm_at = Some(now + self.cfg.pre_arm);
        }
    }

    /// Land now from wherever the vehicle is (SIGINT, operator). Before takeoff this disarms instead.
    pub fn request_land(&mut self, now: Duration) {
        match self.phase {
            MissionPhase::Flying => self.begin_landing(now, "land requested"),
            MissionPhase::WaitPose | MissionPhase::Arming => self.request_disarm(now),
            _ => {}
        }
    }

    /// Disarm now (stops the motors wherever the vehicle is).
    pub fn request_disarm(&mut self, now: Duration) {
        if self.phase.is_finished() && self.phase != MissionPhase::Aborted {
            return;
        }
        if self.phase == MissionPhase::WaitPose && self.telemetry.is_none() {
            // Never heard of a vehicle: nothing to disarm, nobody to wait for.
            self.set_phase(
                MissionPhase::Done,
                now,
                "stopped before any vehicle was seen",
            );
            return;
        }
        self.queue(CommandKind::Disarm, now);
        self.set_phase(MissionPhase::Disarming, now, "disarm requested");
    }

    /// Kill: motors off at once, latched on the vehicle.
    pub fn request_kill(&mut self, now: Duration) {
        self.queue(CommandKind::Kill, now);
        self.set_phase(MissionPhase::Disarming, now, "kill requested");
    }

    /// The end of a mission: `Done`, or `Aborted` with the abort's reason when it was aborted in the air
    /// (it landed, but the flight did not go as planned: exit 1).
    fn finish_mission(&mut self, now: Duration, reason: &'static str) {
        match self.abort {
            Some(why) => self.set_phase(MissionPhase::Aborted, now, why),
            None => self.set_phase(MissionPhase::Done, now, reason),
        }
    }

    fn warn(&mut self, now: Duration, message: &'static str) {
        self.events
            .push_back(StationEvent::Warning { at: now, message });
    }

    /// The take-off waits for lift-off (`takeoff_gate`): while the gate holds, the mission clock
    /// stands still; a vehicle that has not lifted off within `takeoff_timeout` aborts the mission.
    fn gate_takeoff(&mut self, now: Duration) {
        // A vehicle in a failsafe stage is not taking off on the ground's reference: the gate is
        // for a nominal take-off whose thrust is short, and the failsafe and tracking checks own
        // the rest. It ends for this flight.
        if self
            .telemetry
            .is_some_and(|(_, tm)| tm.failsafe != FailsafeState::Nominal)
        {
            self.takeoff = None;
            self.takeoff_hold_t = None;
        }
        let Some(gate) = self.takeoff.as_mut() else {
            return;
        };
        let was_holding = gate.holding();
        let pause = gate.step(now, self.est.pos.z, self.reference.z[0]);
        let (holding, lifted, waited) = (gate.holding(), gate.lifted(), gate.waited());
        self.takeoff_waited = waited;
        if let Some(start) = self.mission_start.as_mut() {
            *start += pause;
        }
        self.takeoff_hold_t = if holding {
            self.mission_time(now)
        } else {
            None
        };
        // The first hold of the flight (its first step is all it has waited yet).
        if holding && !was_holding && waited == pause {
            self.warn(
                now,
                "take-off: the vehicle has not lifted off (thrust short of its weight?); the reference waits for it",
            );
        }
        if lifted {
            if !waited.is_zero() {
                self.warn(now, "take-off: lifted off; the mission clock runs again");
            }
            self.takeoff = None;
        } else if waited > self.cfg.takeoff_timeout {
            self.takeoff = None;
            self.takeoff_hold_t = None;
            self.abort_to_land(
                now,
                "take-off: the vehicle did not lift off within takeoff_timeout_s (too heavy, a weak battery or a motor fault)",
            );
        }
    }

    /// Aborts the mission in the air: land from where the vehicle is, end `Aborted`.
    fn abort_to_land(&mut self, now: Duration, reason: &'static str) {
        if self.abort.is_some() {
            return;
        }
        self.abort = Some(reason);
        self.warn(now, reason);
        if self.phase == MissionPhase::Flying {
            self.begin_landing(now, reason);
        }
    }

    /// Takes over a vehicle found armed before the ground sent anything: hold it where it is, then land,
    /// hold or resume as `on_attach` says. Never arms, never sends the pre-arm setpoints of the take-off
    /// point.
    fn attach(&mut self, now: Duration, arm: ArmState) {
        self.attached = true;
        self.arm_at = None;
        self.airborne_since = Some(now);
        self.hold = Some(Hold {
            start: now,
            at: self.est.pos,
            psi: self.est.psi,
            resume: self.cfg.on_attach == AttachMode::Resume,
        });
        self.warn(
            now,
            "attached to a vehicle that was already armed: holding where it is",
        );
        self.set_phase(MissionPhase::Flying, now, "attached to an armed vehicle");
        if arm == ArmState::Landing || self.cfg.on_attach == AttachMode::Land {
            self.begin_landing(now, "attached: landing");
        }
    }

    fn begin_landing(&mut self, now: Duration, reason: &'static str) {
        // Descend from the current reference if the vehicle is near it, else from where it is.
        let here = self.est.pos;
        let r = Vector3::new(
            self.reference.x[0],
            self.reference.y[0],
            self.reference.z[0],
        );
        let from = if (r - here).norm() < 0.3 { r } else { here };
        self.landing = Some(Landing {
            start: now,
            from,
            psi: self.reference.psi[0],
        });
        self.touchdown_since = None;
        self.hold = None;
        // The vehicle's own landing (its descent loop owns the vertical, it disarms on touchdown); the
        // descending reference stays, for the horizontal and for a vehicle that refuses Land.
        self.queue(CommandKind::Land, now);
        self.set_phase(MissionPhase::Landing, now, reason);
    }

    fn landing_reference(&self, l: &Landing, now: Duration) -> RefSample {
        let t = now.saturating_sub(l.start).as_secs_f64();
        // Floor is z = 0 (NED). Aim at it, not below: the touchdown check ([`Self::advance`]) fires within
        // `touchdown_height` of it, and a reference under the floor would only wind the z error up.
        let target = 0.0;
        let (mut z, mut vz) = {
            let z = (l.from.z + self.cfg.land_speed * t).min(target);
            (z, if z < target { self.cfg.land_speed } else { 0.0 })
        };
        if self.vehicle_landing(now) {
            // The vehicle's descent loop sets the vertical (its own, slower speed): a reference running
            // ahead of it would only grow a z error that nobody acts on.
            z = self.est.pos.z.min(target);
            vz = self.est.vel.z;
        }
        RefSample {
            x: constant(l.from.x),
            y: constant(l.from.y),
            z: [z, vz, 0.0, 0.0, 0.0],
            psi: constant(l.psi),
        }
    }

    fn hold_reference(&self, h: &Hold, now: Duration) -> RefSample {
        let mut at = h.at;
        let mut vel = Vector3::zeros();
        if h.resume {
            let r0 = self.scenario.reference.sample(0.0);
            let target = Vector3::new(r0.x[0], r0.y[0], r0.z[0]);
            let d = target - h.at;
            let dist = d.norm();
            let t = now.saturating_sub(h.start).as_secs_f64();
            let s = self.cfg.land_speed * t;
            if s < dist {
                at = h.at + d * (s / dist);
                vel = d * (self.cfg.land_speed / dist);
            } else {
                at = target;
            }
        }
        RefSample {
            x: [at.x, vel.x, 0.0, 0.0, 0.0],
            y: [at.y, vel.y, 0.0, 0.0, 0.0],
            z: [at.z, vel.z, 0.0, 0.0, 0.0],
            psi: constant(h.psi),
        }
    }

    fn reference_at(&mut self, now: Duration) -> RefSample {
        match self.phase {
            MissionPhase::Flying if self.hold.is_some() => match &self.hold {
                Some(h) => self.hold_reference(h, now),
                None => self.scenario.reference.sample(0.0),
            },
            MissionPhase::Flying => match self.takeoff_hold_t {
                // Waiting for lift-off: the reference stands still where the clock stopped.
                Some(t) => {
                    let mut r = self.scenario.reference.sample(t.min(self.duration()));
                    for d in [&mut r.x, &mut r.y, &mut r.z, &mut r.psi] {
                        d[1..].iter_mut().for_each(|v| *v = 0.0);
                    }
                    r
                }
                None => {
                    let t = self.mission_time(now).unwrap_or(0.0).min(self.duration());
                    self.reference_memo.sample(&self.scenario.reference, t)
                }
            },
            MissionPhase::Landing => match &self.landing {
                Some(l) => self.landing_reference(l, now),
                None => self.scenario.reference.sample(0.0),
            },
            _ => self.scenario.reference.sample(0.0),
        }
    }

    /// Whether fresh telemetry says the vehicle is in its Landing state.
    fn vehicle_landing(&self, now: Duration) -> bool {
        self.telemetry.is_some_and(|(at, tm)| {
            now.saturating_sub(at) <= self.cfg.telemetry_timeout && tm.arm == ArmState::Landing
        })
    }

    fn vehicle_following(&self, now: Duration) -> bool {
        match &self.telemetry {
            Some((at, tm)) => {
                now.saturating_sub(*at) <= self.cfg.telemetry_timeout
                    && tm.arm == ArmState::Armed
                    && tm.failsafe == FailsafeState::Nominal
            }
            None => false,
        }
    }

    /// One pose measurement, received at `now`. Runs the filter and one law step.
    pub fn handle_pose(&mut self, meas: PoseMeasurement, now: Duration) {
        self.stats.poses += 1;
        self.started_at.get_or_insert(now);
        // What the vehicle was commanded to do at the capture: the setpoints that had reached it
        // by then, one response delay late; only while it flies them.
        let known = match self.latency.estimate() {
            Some(up) if self.known_input() && self.vehicle_following(now) => self
                .predictor
                .applied_acc(meas.captured_at, up + self.response.delay_s()),
            _ => None,
        };
        self.filter.set_known_acceleration(known);
        if known.is_some() {
            // The adapted PSD may go low only where the reference stands still (the hover's θd
            // noise); `reference_at` keeps this sample for `measure_response` below.
            let r = self.reference_at(meas.captured_at);
            let still = |d: &[f64; 5]| d[2] == 0.0 && d[3] == 0.0;
            self.filter.set_reference_still([still(&r.x), still(&r.y)]);
        }
        let (est, verdict) = self.filter.update_checked(&meas, now);
        self.est = est;
        if verdict == PoseVerdict::Accepted {
            self.last_pose_at = Some(now);
        }
        self.measure_response(&meas, known.filter(|_| verdict == PoseVerdict::Accepted));
        if verdict == PoseVerdict::Gated && self.filter.in_gate_loss() && !self.in_pose_loss {
            self.warn(
                now,
                "pose loss: a run of poses rejected by the innovation gate",
            );
        }
        if self.filter.in_frozen_run() && !self.in_pose_loss {
            self.warn(
                now,
                "pose stream frozen: the same pose, bit for bit, frozen_run times in a row",
            );
        }
        self.in_pose_loss = self.filter.in_gate_loss() || self.filter.in_frozen_run();
        if self.last_pose_at.is_none() {
            return;
        }
        if self.phase == MissionPhase::WaitPose {
            self.set_phase(MissionPhase::Arming, now, "pose received");
            if self.cfg.auto_start {
                self.arm_at = Some(now + self.cfg.pre_arm);
            }
        }
        self.advance(now);
        let dt = match self.last_law_at {
            // The law runs at the pose rate; clamp dt so a gap (lost poses) cannot make one step huge.
            Some(prev) => now.saturating_sub(prev).as_secs_f64().clamp(1e-4, 0.05),
            None => 0.01,
        };
        self.last_law_at = Some(now);
        let flying = matches!(self.phase, MissionPhase::Flying | MissionPhase::Landing);
        let near_floor = -self.est.pos.z < 2.0 * self.cfg.touchdown_height;
        self.law.set_integrating(
            flying
                && self.vehicle_following(now)
                && !(self.phase == MissionPhase::Landing && near_floor),
        );
        if !flying {
            // Before takeoff the law must not carry state from a previous attempt.
            self.law.reset();
            self.predictor.reset();
        }
        self.reference = self.reference_at(now);
        // Aim at the time the setpoint will be applied: the wait for its slot plus the measured
        // uplink delay, bounded (docs/latency.md).
        let wait = self
            .next_setpoint
            .map_or(0.0, |t| t.saturating_sub(now).as_secs_f64());
        let cap = self.cfg.latency_compensation_max.as_secs_f64();
        let response = if self.known_input() {
            self.response.delay_s()
        } else {
            0.0
        };
        let horizon = match self.latency.estimate() {
            Some(up) if cap > 0.0 => (up + wait + response).min(cap),
            _ => 0.0,
        };
        // Until the commands reach back over the look-ahead (a take-off), none.
        let aimed = self.predictor.predict(&self.est, now, horizon).map(|est| {
            (
                est,
                self.reference_at(now + Duration::from_secs_f64(horizon)),
            )
        });
        self.horizon = if aimed.is_some() { horizon } else { 0.0 };
        // What the setpoint is for, in mission time, while it follows the running reference.
        let running = self.phase == MissionPhase::Flying
            && self.hold.is_none()
            && self.takeoff_hold_t.is_none();
        let t_for = self.mission_time(now).map(|t| t + self.horizon);
        self.setpoint_for = t_for.filter(|t| running && *t <= self.duration());
        let (est, reference) = aimed.unwrap_or((self.est, self.reference));
        self.output = self.law.update(&est, &reference, dt);
        self.predictor.record(now, &self.output, est.psi);
        self.stats.law_steps += 1;
        let sp = self.output.to_setpoint();
        if sp.to_array().iter().all(|v| v.is_finite()) {
            self.setpoint = Some(sp);
        }
        if self.next_setpoint.is_none() {
            self.next_setpoint = Some(now);
        }
    }

    /// Whether the pose filter gets the known acceleration input: configured, and the law is the
    /// backstepping one, whose model the predictor's accelerations are (the PID baseline flies as
    /// it was measured, docs/baseline.md).
    fn known_input(&self) -> bool {
        self.cfg.known_acceleration && self.law.kind() == ControllerKind::Backstepping
    }

    /// One step of the response-delay measurement on the filter's acceleration beyond `known`, its
    /// input for `meas` (`None`: not used, and the next step starts afresh).
    fn measure_response(&mut self, meas: &PoseMeasurement, known: Option<Vector3<f64>>) {
        let Some(known) = known else {
            self.response_at = None;
            return;
        };
        if let Some(prev) = self.response_at {
            let dt = meas.captured_at.saturating_sub(prev).as_secs_f64();
            let r = self.reference_at(meas.captured_at);
            let jerk = Vector3::new(r.x[3], r.y[3], r.z[3]);
            self.response.update(dt, self.est.acc - known, jerk);
        }
        self.response_at = Some(meas.captured_at);
    }

    /// Mission transitions that depend on time and state.
    fn advance(&mut self, now: Duration) {
        if let Some((from, to)) = self.link.update(now) {
            self.events
                .push_back(StationEvent::Link { at: now, from, to });
        }
        if matches!(self.phase, MissionPhase::Flying | MissionPhase::Landing)
            && let Some(since) = self.airborne_since
        {
            let blind = self.link.blind_for(now, since);
            self.link.note_blind(blind);
            if self.phase == MissionPhase::Flying && blind > self.cfg.blind_abort_after {
                self.abort_to_land(now, "flying blind: no telemetry from the vehicle");
            }
        }
        if self.phase == MissionPhase::Flying {
            self.check_envelope(now);
        }
        match self.phase {
            MissionPhase::Arming => {
                let state = self.vehicle_arm_state(now);
                if !self.arm_sent
                    && let Some(arm @ (ArmState::Armed | ArmState::Landing)) = state
                {
                    self.attach(now, arm);
                    return;
                }
                if state.is_none() {
                    // Nothing is sent before the vehicle's state is known (it may be airborne): the arm
                    // waits, and its pre-arm setpoints with it.
                    if !self.warned_unknown {
                        self.warned_unknown = true;
                        self.warn(
                            now,
                            "waiting for the vehicle's telemetry before sending anything",
                        );
                    }
                    if self.arm_at.is_some() {
                        self.arm_at = Some(now + self.cfg.pre_arm);
                    }
                    return;
                }
                if let Some(reason) = self.handshake.failure() {
                    tracing::warn!("not arming: {reason}");
                    self.set_phase(MissionPhase::Aborted, now, reason);
                    return;
                }
                // The arm waits for the preview's upload to end (accepted or given up): an upload
                // is refused once the vehicle is armed.
                let uploading = self
                    .preview
                    .as_ref()
                    .is_some_and(|u| u.state() == UploadState::Sending);
                if let Some(at) = self.arm_at
                    && now >= at
                    && self.pending.is_none()
                    && self.handshake.confirmed()
                    && !uploading
                {
                    self.arm_at = None;
                    self.arm_sent = true;
                    self.queue(CommandKind::Arm, now);
                }
            }
            MissionPhase::Flying => {
                if let Some((_, tm)) = &self.telemetry
                    && matches!(tm.arm, ArmState::Disarmed | ArmState::Killed)
                    && now.saturating_sub(self.phase_since) > self.cfg.telemetry_timeout
                {
                    // The vehicle stopped its motors on its own (failsafe touchdown, kill switch). Re-arming
                    // by ourselves could start motors next to a person who just caught it: stop here.
                    self.set_phase(
                        MissionPhase::Aborted,
                        now,
                        "vehicle disarmed itself in flight",
                    );
                    return;
                }
                if self.vehicle_landing(now)
                    && now.saturating_sub(self.phase_since) > self.cfg.telemetry_timeout
                {
                    // Landing on its own (another ground's Land, an operator on the vehicle): follow it
                    // down instead of flying on.
                    self.begin_landing(now, "the vehicle is landing");
                    return;
                }
                self.gate_takeoff(now);
                if self.phase != MissionPhase::Flying {
                    return;
                }
                if let Some(h) = self.hold
                    && h.resume
                {
                    let r0 = self.scenario.reference.sample(0.0);
                    let d = (Vector3::new(r0.x[0], r0.y[0], r0.z[0]) - h.at).norm();
                    if now.saturating_sub(h.start).as_secs_f64() * self.cfg.land_speed >= d {
                        self.hold = None;
                        self.mission_start = Some(now);
                        self.warn(
                            now,
                            "attached vehicle at the scenario's start: resuming the mission",
                        );
                    }
                }
                if self.hold.is_none() && self.mission_time(now).unwrap_or(0.0) >= self.duration() {
                    self.begin_landing(now, "scenario finished");
                }
            }
            MissionPhase::Landing => {
                if -self.est.pos.z <= self.cfg.touchdown_height {
                    let since = *self.touchdown_since.get_or_insert(now);
                    if now.saturating_sub(since) >= self.cfg.touchdown_settle {
                        self.queue(CommandKind::Disarm, now);
                        self.set_phase(MissionPhase::Disarming, now, "touchdown");
                    }
                } else {
                    self.touchdown_since = None;
                }
                if let Some((_, tm)) = &self.telemetry
                    && tm.arm == ArmState::Disarmed
                    && now.saturating_sub(self.phase_since) > self.cfg.telemetry_timeout
                {
                    self.pending = None;
                    self.finish_mission(now, "vehicle disarmed on touchdown");
                }
            }
            MissionPhase::Disarming if self.pending.is_none() => {
                self.finish_mission(now, "disarmed");
            }
            _ => {}
        }
    }

    /// The abort checks of a flight: tracking error held above its limit, geofence.
    fn check_envelope(&mut self, now: Duration) {
        let p = self.est.pos;
        let r = &self.reference;
        let err = (p - Vector3::new(r.x[0], r.y[0], r.z[0])).norm();
        let fresh = self
            .telemetry
            .is_some_and(|(at, _)| now.saturating_sub(at) <= self.cfg.telemetry_timeout);
        let in_failsafe = self
            .telemetry
            .is_some_and(|(_, tm)| tm.failsafe != FailsafeState::Nominal);
        if !fresh || in_failsafe {
            self.unfollowed_at = Some(now);
        }
        let recovering = self
            .unfollowed_at
            .is_some_and(|t| now.saturating_sub(t) < self.cfg.tracking_error_grace);
        if err > self.cfg.max_tracking_error && !recovering {
            let since = *self.tracking_error_since.get_or_insert(now);
            if now.saturating_sub(since) >= self.cfg.tracking_error_hold {
                self.abort_to_land(now, "tracking error above mission.max_tracking_error_m");
                return;
            }
        } else {
            self.tracking_error_since = None;
        }
        if p.x.hypot(p.y) > self.cfg.geofence_radius || -p.z > self.cfg.geofence_height {
            self.abort_to_land(now, "outside the geofence");
        }
    }

    /// Bytes from the serial port.
    pub fn handle_bytes(&mut self, bytes: &[u8], now: Duration) {
        // Frame by frame, as `VehicleNode::handle_bytes` does: no buffer of frames, so the lockstep
        // simulator's loop stays free of allocation.
        for &b in bytes {
            if let Some(frame) = self.decoder.push(b) {
                self.handle_frame(frame, now);
                while let Some(frame) = self.decoder.poll() {
                    self.handle_frame(frame, now);
                }
            }
        }
        self.advance(now);
    }

    fn handle_frame(&mut self, f: protocol::Frame, now: Duration) {
        match f.message {
            Message::Telemetry(tm) => {
                self.stats.telemetry_received += 1;
                if let Some(echo) = tm.echo
                    && let Some(report) = self.latency.on_echo(echo, now)
                {
                    self.events
                        .push_back(StationEvent::LinkDelay { at: now, report });
                }
                self.telemetry = Some((now, tm));
                self.events.push_back(StationEvent::Telemetry {
                    at: now,
                    telemetry: tm,
                });
            }
            Message::Heartbeat(hb) if hb.role == Role::Vehicle => {
                self.vehicle_heartbeat = Some((now, hb));
            }
            Message::CommandAck(ack) => self.on_ack(ack, now),
            Message::LinkStatus(s) => self.vehicle_link = Some(s),
            Message::VehicleHealth(h) => {
                // Missed deadlines alone are not an event: a loaded companion computer misses a few
                // every second; they are in the progress line and the summary, and the vehicle
                // lands itself when they pass its limit (a self-land, which is an event).
                let old = self.vehicle_health.unwrap_or_default();
                let faults_changed = VehicleHealth {
                    missed_deadlines: old.missed_deadlines,
                    ..h
                } != old;
                if faults_changed {
                    self.events
                        .push_back(StationEvent::VehicleHealth { at: now, health: h });
                }
                self.vehicle_health = Some(h);
            }
            Message::ParamValue(v) => self.handshake.on_param_value(v.id, v.value, v.ok),
            Message::PreviewAck(a) => {
                if let Some(u) = self.preview.as_mut() {
                    let before = u.state();
                    u.on_ack(&a);
                    match u.state() {
                        s if s == before => {}
                        UploadState::Accepted => {
                            tracing::info!("trajectory preview: the vehicle holds the reference")
                        }
                        UploadState::Failed(why) => {
                            tracing::warn!("trajectory preview: not uploaded ({why})")
                        }
                        UploadState::Sending => {}
                    }
                }
            }
            _ => return,
        }
        if let Message::Telemetry(_) = f.message {
            self.link.on_telemetry(now);
        } else {
            self.link.on_frame(now);
        }
    }

    fn on_ack(&mut self, ack: CommandAck, now: Duration) {
        let CommandAck { kind, status } = ack;
        self.events.push_back(StationEvent::Ack { kind, status });
        let Some(p) = self.pending else { return };
        if p.kind != kind {
            return;
        }
        self.pending = None;
        if let AckStatus::Refused(reason) = status {
            // A refusal is an answer, not a lost frame: resending would only be refused again.
            // The Ack event above carries the reason (logged at WARN, and in the exit line).
            self.stats.commands_refused += 1;
            self.refusal = Some((kind, reason));
            match kind {
                // A refusal that passes by itself (setpoints lost in a burst at the arm, a
                // scheduling stall): the arm goes again after the pre-arm setpoints.
                CommandKind::Arm
                    if reason.is_transient()
                        && self.arm_retries < ARM_RETRIES
                        && self.phase == MissionPhase::Arming =>
                {
                    self.arm_retries += 1;
                    self.arm_at = Some(now + self.cfg.pre_arm);
                    self.warn(
                        now,
                        "arm refused for a reason that passes (stale setpoints, loop stall): arming again after the pre-arm setpoints",
                    );
                }
                CommandKind::Arm => {
                    self.set_phase(MissionPhase::Aborted, now, "arm refused by the vehicle");
                }
                CommandKind::Land => {
                    // Landing goes on with the ground's descending reference and its touchdown disarm.
                    self.warn(
                        now,
                        "the vehicle refused Land: descending on the ground's reference",
                    );
                }
                CommandKind::Disarm | CommandKind::Kill => {
                    self.set_phase(MissionPhase::Aborted, now, "disarm refused by the vehicle");
                }
            }
            return;
        }
        match kind {
            CommandKind::Arm if self.phase == MissionPhase::Arming => {
                self.mission_start = Some(now);
                self.takeoff = Some(TakeoffGate::new(self.est.pos.z));
                self.airborne_since = Some(now);
                self.set_phase(MissionPhase::Flying, now, "armed");
            }
            CommandKind::Disarm | CommandKind::Kill => {
                self.finish_mission(now, "disarm acknowledged");
            }
            _ => {}
        }
    }

    /// When `poll_transmit` next has something to send (for the daemon's sleep).
    pub fn next_deadline(&self) -> Duration {
        let mut d = self.next_heartbeat;
        if let Some(s) = self.next_setpoint {
            d = d.min(s);
        }
        if let Some(p) = &self.pending {
            d = d.min(p.next_send);
        }
        d
    }

    /// The next frame to send at `now`, encoded into `buf`; call until `None`.
    pub fn poll_transmit(&mut self, now: Duration, buf: &mut [u8]) -> Option<usize> {
        self.advance(now);
        if let Some(p) = self.pending
            && now >= p.next_send
        {
            if p.attempts >= self.cfg.command_attempts {
                self.pending = None;
                tracing::warn!(
                    "command {:?} not acknowledged after {} sends",
                    p.kind,
                    p.attempts
                );
                self.set_phase(MissionPhase::Aborted, now, "command not acknowledged");
            } else {
                self.pending = Some(PendingCommand {
                    next_send: now + self.cfg.command_retry,
                    attempts: p.attempts + 1,
                    ..p
                });
                self.stats.commands_sent += 1;
                let msg = Message::Command(Command { kind: p.kind });
                return self.sender.encode_next(&msg, buf).ok();
            }
        }
        if self.phase == MissionPhase::Arming
            && self
                .handshake
                .poll_query(now, self.cfg.command_retry, self.cfg.command_attempts)
        {
            let msg = Message::ParamGet(protocol::ParamGet {
                id: CONTROLLER_PARAM_ID,
            });
            return self.sender.encode_next(&msg, buf).ok();
        }
        if self.phase == MissionPhase::Arming
            && matches!(
                self.vehicle_arm_state(now),
                Some(ArmState::Disarmed | ArmState::Killed)
            )
        {
            let pace = self.chunk_pace();
            let retry = self.cfg.command_retry;
            let chunk = self.preview.as_mut().and_then(|u| {
                let before = u.state();
                let c = match pace {
                    Some(pace) => u.poll(now, pace, retry, UPLOAD_ROUNDS),
                    None => {
                        u.give_up("the line has no room beside the setpoints");
                        None
                    }
                };
                if let UploadState::Failed(why) = u.state()
                    && before == UploadState::Sending
                {
                    tracing::warn!("trajectory preview: not uploaded ({why})");
                }
                c
            });
            if let Some(c) = chunk {
                return self.sender.encode_next(&Message::PreviewChunk(c), buf).ok();
            }
        }
        if let Some(due) = self.next_setpoint
            && now >= due
        {
            // Exactly every period of `now`; after a stall, skip the missed slots instead of bursting.
            let mut next = due + self.cfg.setpoint_period;
            if next <= now {
                next = now + self.cfg.setpoint_period;
            }
            self.next_setpoint = Some(next);
            let pose_fresh = !self.in_pose_loss
                && self
                    .last_pose_at
                    .is_some_and(|t| now.saturating_sub(t) <= self.cfg.pose_timeout);
            let sending = match self.phase {
                MissionPhase::Done | MissionPhase::Aborted => false,
                // Pre-arm setpoints aim at the take-off point: only to a vehicle known to be on the floor.
                MissionPhase::WaitPose | MissionPhase::Arming => matches!(
                    self.vehicle_arm_state(now),
                    Some(ArmState::Disarmed | ArmState::Killed)
                ),
                _ => true,
            };
            if let Some(sp) = self.setpoint.filter(|_| pose_fresh && sending) {
                if self.withholding {
                    // Back from a stale pose: the vehicle forgot its alignment at the mark; name
                    // this setpoint's mission time at once instead of up to a second later.
                    self.withholding = false;
                    self.next_mission_clock = now;
                }
                self.stats.setpoints_sent += 1;
                let n = self.sender.encode_next(&Message::Setpoint(sp), buf).ok()?;
                // Byte 1 is the sequence number (version 1) or the counter's low byte (version
                // 2): what the vehicle's echo carries.
                self.latency.on_setpoint_sent(buf[1], now);
                self.predictor.mark_sent(now);
                self.sent_for = self.setpoint_for.map(|t| {
                    (
                        buf[1],
                        // Modulo 2³² µs, never the "withheld" mark (docs/protocol.md §4.11);
                        // the vehicle unwraps it. `as` saturates: a negative time is 0.
                        protocol::MissionClock::wire_time((t * 1e6).round() as u64),
                    )
                });
                return Some(n);
            }
            self.stats.setpoints_withheld += 1;
            // Withheld because the ground cannot see (not because nothing is to be sent): say so,
            // so that a vehicle holding the reference does not fly it open loop through the gap
            // as through a lossy link's (docs/protocol.md §4.11).
            if sending
                && !pose_fresh
                && self.setpoint.is_some()
                && now >= self.next_withheld_mark
                && self
                    .preview
                    .as_ref()
                    .is_some_and(|u| u.state() == UploadState::Accepted)
            {
                self.withholding = true;
                self.next_withheld_mark = now + WITHHELD_MARK_PERIOD;
                let m = protocol::MissionClock::withheld();
                return self.sender.encode_next(&Message::MissionClock(m), buf).ok();
            }
        }
        // The preview's alignment (docs/protocol.md §4.11): which mission time the newest
        // setpoint was for, once a second, only to a vehicle that holds the reference.
        // Not while withholding: a clock naming the last setpoint before the pose went stale would
        // re-align the vehicle the mark told to stop (the first setpoint back is named at once).
        if now >= self.next_mission_clock
            && !self.withholding
            && self
                .preview
                .as_ref()
                .is_some_and(|u| u.state() == UploadState::Accepted)
            && let Some((seq, t_us)) = self.sent_for.take()
        {
            self.next_mission_clock = now + Duration::from_secs(1);
            let m = protocol::MissionClock { seq, t_us };
            return self.sender.encode_next(&Message::MissionClock(m), buf).ok();
        }
        if now >= self.next_heartbeat {
            self.next_heartbeat = now + self.cfg.heartbeat_period;
            let (arm, failsafe) = self
                .telemetry
                .map(|(_, t)| (t.arm, t.failsafe))
                .unwrap_or_default();
            let uptime = now.saturating_sub(self.started_at.unwrap_or(now));
            let hb = Heartbeat {
                role: Role::Ground,
                // The wire field wraps after 49.7 days (docs/protocol.md): keep the low 32 bits.
                uptime_ms: (uptime.as_millis() & 0xFFFF_FFFF) as u32,
                arm,
                failsafe,
            };
            self.stats.heartbeats_sent += 1;
            return self.sender.encode_next(&Message::Heartbeat(hb), buf).ok();
        }
        None
    }
}
