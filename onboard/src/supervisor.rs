//! Arming and link-loss supervisor. Sans-IO: every input, including `now`, is passed in.
//!
//! ```text
//!     Arm (fresh setpoints, fresh IMU, level, pre-flight)  Land
//!  Disarmed ─────────────────────────────────────▶ Armed ─────────▶ Landing
//!     ▲  ▲                                          │  ▲               │
//!     │  └──── touchdown / tumble / IMU lost ◀───────────────────────────┘
//!     │                                             │  │
//!     │ Disarm            Kill (any state, latched) ▼  │
//!     └──────────────────────────────────────── Killed
//!
//!  link stage while Armed (setpoint age a):
//!    a < stale_after: Nominal ─▶ a ≥ stale_after: Hold (held setpoint, tilt decaying to level)
//!    ─▶ a ≥ level_after: LevelDescend (damping tilt, onboard descent) ─▶ touchdown: Disarmed
//!    fresh setpoints in Hold or LevelDescend: back to Nominal.
//!    with a valid trajectory preview on board, preview_stale_after and preview_level_after
//!    take the places of stale_after and level_after.
//! ```
//!
//! The descent ([`descent`]) is a PI loop on the accelerometer's vertical speed around ũ_trim, a
//! 1 s low-pass of the ground's ũ learned while Nominal (what hover costs, the ground's
//! disturbance compensation included); touchdown is stillness at a thrust well below the trim.
//! While levelling, the tilt damps the onboard horizontal velocity estimate ([`horizontal`]); in
//! Hold the held tilt decays towards level. Nothing but Kill, a touchdown or a tilt beyond
//! `cut_tilt` stops the motors of an armed vehicle with a live IMU; an IMU gap is coasted
//! ([`imu_guard`]) and cuts only after `imu_lost_s`.
//! When disarmed or killed the failsafe is not active and the stage reads Nominal.

use core::time::Duration;

use protocol::{ArmState, CommandKind, FailsafeState, RefusalReason};

use crate::estimator::{EulerTrig, HeadingTrig};
use crate::failsafe_config::FailsafeConfig;
use crate::preflight::PreflightRefusal;
use crate::vertical_speed::VerticalSpeed;

pub mod descent;
pub mod horizontal;
pub mod imu_guard;

use descent::DescentLoop;
use horizontal::{Damping, HorizontalVelocity};

/// Time constant of the ũ trim low-pass \[s\].
const TRIM_TAU_S: f64 = 1.0;
/// Leak and bias time constants of the vertical-speed estimate \[s\] (see `vertical_speed`).
/// Long, because whatever the leak and the bias learning take out of a climb in progress is
/// missing from v̂ when the link goes: with 2 s / 10 s a take-off climb read as "still" and the
/// descent loop held the climb (issue 10). With 20 s / 30 s a 0.5 m take-off leaves ≈ 0.03 m/s.
const VZ_LEAK_TAU_S: f64 = 20.0;
const VZ_BIAS_TAU_S: f64 = 30.0;
/// The same for the horizontal velocity estimate \[s\]: paper-18 moves at up to 1.3 m/s with
/// periods of 2.5–5 s, which a 5 s leak passes with ≈ 10 % error; the 15 s bias low-pass removes
/// the offset the complementary filter's tilt error leaves (≈ 0.04 m/s², 0.2 m/s through the
/// leak alone). Chosen on the paper-18 landing campaign (sim-link/tests/failsafe.rs) among
/// 2–20 s / 5–30 s.
const VH_LEAK_TAU_S: f64 = 5.0;
const VH_BIAS_TAU_S: f64 = 15.0;
/// An Arm this soon after the vehicle armed is a retransmission whose ack was lost (the ground
/// resends every 100 ms, 30 times: ground `link.command_retry_ms`, `command_attempts`), accepted
/// again without effect \[s\]. Later, Arm while armed is refused as `AlreadyArmed`.
const ARM_REPEAT_WINDOW: Duration = Duration::from_secs(3);
/// Standard gravity [m/s²] for the damping tilt.
const G: f64 = 9.81;

/// What the supervisor is told each tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SupervisorInputs {
    /// Age of the newest valid setpoint; `None` if none ever arrived.
    pub link_age: Option<Duration>,
    /// Age of the newest IMU sample; `None` if none ever arrived.
    pub imu_age: Option<Duration>,
    /// φ, θ, ψ \[rad\].
    pub euler: [f64; 3],
    /// The sines and cosines of `euler`'s φ, θ if the caller has taken them (the node's tick,
    /// once for all its stages); used only if of exactly those angles, else taken here.
    pub tilt_trig: Option<EulerTrig>,
    /// The same for `euler`'s ψ.
    pub heading_trig: Option<HeadingTrig>,
    /// Body specific force [m/s²], FRD.
    pub accel: [f64; 3],
    /// ũ of the newest received setpoint [m/s²] (NED, positive down), if any.
    pub setpoint_u_tilde: Option<f64>,
    /// θd, φd the setpoint hold gives now \[rad\] (frozen once it stops extrapolating), if any.
    pub held_tilt: Option<[f64; 2]>,
    /// The daemon's pre-flight check over the last second, if it failed (`None`: passed, or
    /// no check runs, as in the lockstep): an Arm is then refused with it.
    pub preflight_failed: Option<PreflightRefusal>,
    /// A valid trajectory preview is on board (an accepted upload and a fresh alignment, while
    /// armed): the link stages use `preview_stale_after_s` and `preview_level_after_s`.
    pub preview: bool,
}

/// What the control pipeline should do this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Control {
    /// Motors stopped, controller integrators frozen.
    Off,
    /// Follow the held ground setpoint.
    Follow,
    /// Hold: the held setpoint with θd, φd \[rad\] replaced (decaying towards level, bounded),
    /// their rates and accelerations zero.
    Hold { theta_d: f64, phi_d: f64 },
    /// Ground's attitude setpoint with the onboard descent ũ [m/s²] (Landing with a live link).
    FollowDescend { u_tilde: f64 },
    /// θd, φd \[rad\] from the horizontal damping (0 without it), rates 0, yaw-rate damping,
    /// onboard descent ũ [m/s²].
    Level {
        u_tilde: f64,
        theta_d: f64,
        phi_d: f64,
    },
}

/// Why the supervisor stopped the motors on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutoDisarm {
    /// Descent stopped by the floor.
    Touchdown,
    /// Tilted beyond `cut_tilt`: not recoverable.
    Tumbled,
    /// No plausible IMU sample for `imu_lost_s`.
    ImuLost,
}

/// Why an arm (or land) command was refused; [`Refusal::reason`] is what the ack carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Refusal {
    /// Killed: a disarm must clear the latch first.
    Killed,
    /// No setpoint within `stale_after`.
    StaleSetpoints,
    /// No IMU sample within `imu_timeout`.
    StaleImu,
    /// Tilted beyond `arm_max_tilt`.
    NotLevel,
    /// Land while disarmed.
    NotFlying,
    /// Arm on a vehicle running the PID cascade before the ground asked which controller it runs
    /// (a backstepping ground never asks: docs/baseline.md, "Selecting the controller").
    ControllerUnconfirmed,
    /// Arm while armed (or landing).
    AlreadyArmed,
    /// Arm refused by the daemon's pre-flight check (checked after the ones above).
    Preflight(PreflightRefusal),
}

impl Refusal {
    /// The reason code the ack carries (the pre-flight check's name, not its values).
    pub fn reason(&self) -> RefusalReason {
        match self {
            Refusal::Killed => RefusalReason::Killed,
            Refusal::StaleSetpoints => RefusalReason::StaleSetpoints,
            Refusal::StaleImu => RefusalReason::StaleImu,
            Refusal::NotLevel => RefusalReason::NotLevel,
            Refusal::NotFlying => RefusalReason::NotFlying,
            Refusal::ControllerUnconfirmed => RefusalReason::ControllerUnconfirmed,
            Refusal::AlreadyArmed => RefusalReason::AlreadyArmed,
            Refusal::Preflight(r) => RefusalReason::Preflight(r.kind()),
        }
    }
}

/// For the daemon's log: the variant's name and the ack's text (`StaleSetpoints: no fresh
/// setpoints`), or the pre-flight check with its values.
impl core::fmt::Display for Refusal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Refusal::Preflight(r) => write!(f, "pre-flight failed: {r}"),
            other => write!(f, "{other:?}: {}", other.reason()),
        }
    }
}

/// One tick's decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorOutput {
    /// Arming state after this tick.
    pub arm: ArmState,
    /// Link stage after this tick.
    pub failsafe: FailsafeState,
    /// What the pipeline should do.
    pub control: Control,
    /// Set on the tick the supervisor disarmed by itself.
    pub auto_disarm: Option<AutoDisarm>,
    /// Set on the one tick a descent passes `descent_timeout_s` (reported, not acted on).
    pub descent_overdue: bool,
}

/// The state machine.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: FailsafeConfig,
    /// `cfg`'s timeouts as `Duration`s, converted once rather than on every 1 kHz update.
    limits: Limits,
    arm: ArmState,
    stage: FailsafeState,
    descent: DescentLoop,
    damping: Damping,
    descent_start: Option<Duration>,
    overdue_reported: bool,
    /// When the current arming happened.
    armed_at: Option<Duration>,
    trim: f64,
    vz: VerticalSpeed,
    vh: HorizontalVelocity,
    last_update: Option<Duration>,
}

/// The timeouts [`Supervisor::update`] checks every tick, as `FailsafeConfig::dur` gives them.
#[derive(Debug, Clone, Copy)]
struct Limits {
    stale_after: Duration,
    level_after: Duration,
    preview_stale_after: Duration,
    preview_level_after: Duration,
    imu_timeout: Duration,
    imu_lost: Duration,
}

impl Limits {
    fn of(cfg: &FailsafeConfig) -> Self {
        Self {
            stale_after: FailsafeConfig::dur(cfg.stale_after_s),
            level_after: FailsafeConfig::dur(cfg.level_after_s),
            preview_stale_after: FailsafeConfig::dur(cfg.preview_stale_after_s),
            preview_level_after: FailsafeConfig::dur(cfg.preview_level_after_s),
            imu_timeout: FailsafeConfig::dur(cfg.imu_timeout_s),
            imu_lost: FailsafeConfig::dur(cfg.imu_lost_s),
        }
    }
}

impl Supervisor {
    /// Disarmed supervisor with `cfg` (validated by the caller).
    pub fn new(cfg: FailsafeConfig) -> Self {
        Self {
            limits: Limits::of(&cfg),
            cfg,
            arm: ArmState::Disarmed,
            stage: FailsafeState::Nominal,
            descent: DescentLoop::default(),
            damping: Damping::default(),
            descent_start: None,
            overdue_reported: false,
            armed_at: None,
            trim: 0.0,
            vz: VerticalSpeed::new(VZ_LEAK_TAU_S, VZ_BIAS_TAU_S),
            vh: HorizontalVelocity::new(VH_LEAK_TAU_S, VH_BIAS_TAU_S),
            last_update: None,
        }
    }

    /// Current settings.
    pub fn config(&self) -> &FailsafeConfig {
        &self.cfg
    }

    /// Replaces the settings (parameter writes); takes effect on the next update.
    pub fn set_config(&mut self, cfg: FailsafeConfig) {
        self.cfg = cfg;
        self.limits = Limits::of(&cfg);
    }

    /// Arming state.
    pub fn arm_state(&self) -> ArmState {
        self.arm
    }

    /// Link stage as of the last update.
    pub fn failsafe_state(&self) -> FailsafeState {
        self.stage
    }

    /// Onboard vertical speed estimate [m/s], NED.
    pub fn vertical_speed(&self) -> f64 {
        self.vz.speed()
    }

    /// Onboard horizontal velocity estimate [m/s], NED x, y.
    pub fn horizontal_velocity(&self) -> [f64; 2] {
        self.vh.velocity()
    }

    /// The descent loop's integral [m/s²].
    pub fn descent_integral(&self) -> f64 {
        self.descent.integral()
    }

    /// Learned ũ trim [m/s²].
    pub fn trim(&self) -> f64 {
        self.trim
    }

    /// Handles a command at `now`; `Ok` means accepted (the ack says so).
    pub fn command(
        &mut self,
        kind: CommandKind,
        now: Duration,
        inputs: &SupervisorInputs,
    ) -> Result<(), Refusal> {
        match kind {
            CommandKind::Kill => {
                self.arm = ArmState::Killed;
                self.end_descent();
                self.stage = FailsafeState::Nominal;
                Ok(())
            }
            CommandKind::Disarm => {
                self.arm = ArmState::Disarmed;
                self.end_descent();
                self.stage = FailsafeState::Nominal;
                Ok(())
            }
            CommandKind::Arm => match self.arm {
                // The same Arm again, its ack lost: accepted, nothing changes.
                ArmState::Armed
                    if self
                        .armed_at
                        .is_some_and(|t| now.saturating_sub(t) < ARM_REPEAT_WINDOW) =>
                {
                    Ok(())
                }
                // Already flying: an Arm is not a take-off (a new ground must not think it
                // started one), so it is refused as such.
                ArmState::Armed | ArmState::Landing => Err(Refusal::AlreadyArmed),
                ArmState::Killed => Err(Refusal::Killed),
                ArmState::Disarmed => {
                    self.arm_checks(inputs)?;
                    self.arm = ArmState::Armed;
                    self.armed_at = Some(now);
                    self.vz.reset_speed();
                    self.vh.reset();
                    self.trim = inputs.setpoint_u_tilde.unwrap_or(0.0);
                    self.end_descent();
                    Ok(())
                }
            },
            CommandKind::Land => match self.arm {
                ArmState::Armed => {
                    self.arm = ArmState::Landing;
                    self.descent_start.get_or_insert(now);
                    Ok(())
                }
                ArmState::Landing => Ok(()),
                ArmState::Killed => Err(Refusal::Killed),
                ArmState::Disarmed => Err(Refusal::NotFlying),
            },
        }
    }

    fn arm_checks(&self, inputs: &SupervisorInputs) -> Result<(), Refusal> {
        if inputs.link_age.is_none_or(|a| a >= self.limits.stale_after) {
            return Err(Refusal::StaleSetpoints);
        }
        if inputs.imu_age.is_none_or(|a| a >= self.limits.imu_timeout) {
            return Err(Refusal::StaleImu);
        }
        if inputs.euler[0].abs().max(inputs.euler[1].abs()) > self.cfg.arm_max_tilt {
            return Err(Refusal::NotLevel);
        }
        // Last: the supervisor's own reasons name what the ground can fix first.
        if let Some(r) = inputs.preflight_failed {
            return Err(Refusal::Preflight(r));
        }
        Ok(())
    }

    fn end_descent(&mut self) {
        self.descent.reset();
        self.damping.reset();
        self.descent_start = None;
        self.overdue_reported = false;
    }

    /// One tick. Never allocates.
    pub fn update(&mut self, now: Duration, inputs: &SupervisorInputs) -> SupervisorOutput {
        let dt = self
            .last_update
            .map_or(0.0, |t| now.saturating_sub(t).as_secs_f64());
        self.last_update = Some(now);
        let flying = matches!(self.arm, ArmState::Armed | ArmState::Landing);
        // With a valid preview on board the stages come later (docs/failsafe.md, "Preview").
        let (stale_after, level_after) = if inputs.preview {
            (
                self.limits.preview_stale_after,
                self.limits.preview_level_after,
            )
        } else {
            (self.limits.stale_after, self.limits.level_after)
        };
        self.stage = match inputs.link_age {
            _ if !flying => FailsafeState::Nominal,
            Some(a) if a < stale_after => FailsafeState::Nominal,
            Some(a) if a < level_after => FailsafeState::Hold,
            _ => FailsafeState::LevelDescend,
        };
        let nominal_flight = self.arm == ArmState::Armed && self.stage == FailsafeState::Nominal;
        let [phi, theta, psi] = inputs.euler;
        let trig = EulerTrig::known_or_new(inputs.tilt_trig, phi, theta);
        self.vz.update_with(&trig, inputs.accel, dt, nominal_flight);
        let heading = HeadingTrig::known_or_new(inputs.heading_trig, psi);
        self.vh
            .update_with(&trig, &heading, inputs.accel, dt, nominal_flight);
        if nominal_flight && let Some(u) = inputs.setpoint_u_tilde.filter(|u| u.is_finite()) {
            self.trim += (u - self.trim) * (dt / (TRIM_TAU_S + dt));
        }

        let mut auto_disarm = None;
        let mut descent_overdue = false;
        let control = if !flying {
            Control::Off
        } else {
            // In flight a gap is coasted (imu_guard) until `imu_lost_s`.
            let imu_ok = inputs.imu_age.is_some_and(|a| a < self.limits.imu_lost);
            let tilt = inputs.euler[0].abs().max(inputs.euler[1].abs());
            let descending =
                self.arm == ArmState::Landing || self.stage == FailsafeState::LevelDescend;
            if !descending {
                // Recovery from LevelDescend (or never left Nominal/Hold).
                self.end_descent();
            }
            if !imu_ok {
                auto_disarm = Some(AutoDisarm::ImuLost);
                Control::Off
            } else if tilt > self.cfg.cut_tilt {
                auto_disarm = Some(AutoDisarm::Tumbled);
                Control::Off
            } else if descending {
                let start = *self.descent_start.get_or_insert(now);
                if !self.overdue_reported
                    && now.saturating_sub(start) >= FailsafeConfig::dur(self.cfg.descent_timeout_s)
                {
                    self.overdue_reported = true;
                    descent_overdue = true;
                }
                let cmd = self.descent.update(
                    &self.cfg,
                    now,
                    dt,
                    self.vz.speed(),
                    self.vz.accel(),
                    self.trim,
                );
                let u_tilde = cmd.u_tilde;
                if cmd.touchdown {
                    auto_disarm = Some(AutoDisarm::Touchdown);
                    Control::Off
                } else if self.arm == ArmState::Landing && self.stage != FailsafeState::LevelDescend
                {
                    Control::FollowDescend { u_tilde }
                } else if self.descent.still() {
                    // On the floor (or about to find out): no tilt, or it would slide.
                    Control::Level {
                        u_tilde,
                        theta_d: 0.0,
                        phi_d: 0.0,
                    }
                } else {
                    let c = &self.cfg;
                    let (theta_d, phi_d) = self.damping.tilt(
                        self.vh.velocity(),
                        dt,
                        c.level_damping,
                        c.level_damping_integral,
                        c.level_max_accel,
                        inputs.euler[2],
                        u_tilde,
                        G,
                    );
                    Control::Level {
                        u_tilde,
                        theta_d,
                        phi_d,
                    }
                }
            } else if self.stage == FailsafeState::Hold {
                let [theta, phi] = inputs.held_tilt.unwrap_or_default();
                let since = inputs
                    .link_age
                    .map_or(0.0, |a| a.saturating_sub(stale_after).as_secs_f64());
                let k = (-since / self.cfg.hold_decay_s).exp();
                let lim = self.cfg.hold_max_tilt;
                let bound = |v: f64| {
                    if v.is_finite() {
                        (v * k).clamp(-lim, lim)
                    } else {
                        0.0
                    }
                };
                Control::Hold {
                    theta_d: bound(theta),
                    phi_d: bound(phi),
                }
            } else {
                Control::Follow
            }
        };
        if auto_disarm.is_some() {
            self.arm = ArmState::Disarmed;
            self.stage = FailsafeState::Nominal;
            self.end_descent();
        }
        SupervisorOutput {
            arm: self.arm,
            failsafe: self.stage,
            control,
            auto_disarm,
            descent_overdue,
        }
    }
}

#[cfg(test)]
mod tests;
