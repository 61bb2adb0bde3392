//! Arming and link-loss supervisor. Sans-IO: every input, including `now`, is passed in.
//!
//! ```text
//!            Arm (fresh setpoints, fresh IMU, level)        Land
//!  Disarmed ─────────────────────────────────────▶ Armed ─────────▶ Landing
//!     ▲  ▲                                          │  ▲               │
//!     │  └──── touchdown / descent timeout / IMU lost ◀──────────────────┘
//!     │                                             │  │
//!     │ Disarm            Kill (any state, latched) ▼  │
//!     └──────────────────────────────────────── Killed
//!
//!  link stage while Armed (setpoint age a):
//!    a < stale_after: Nominal ─▶ a ≥ stale_after: Hold (held setpoint, extrapolated)
//!    ─▶ a ≥ level_after: LevelDescend (θd = φd = 0, onboard descent) ─▶ touchdown: Disarmed
//!    fresh setpoints in Hold or LevelDescend: back to Nominal.
//! ```
//!
//! The descent needs a vertical thrust command without position: ũ = ũ_trim + k·(v_d − v̂),
//! clamped to ±`descent_accel_limit`, where ũ_trim is a 1 s low-pass of the ground's ũ learned
//! while Nominal (it carries the ground's disturbance compensation, i.e. what hover costs) and
//! v̂ comes from [`VerticalSpeed`]. Touchdown = after `touchdown_arm_delay`, |v̂| and |a_z|
//! small for `touchdown_time` while descending is commanded: the floor stopped the vehicle.

use core::time::Duration;

use protocol::{ArmState, CommandKind, FailsafeState};

use crate::failsafe_config::FailsafeConfig;
use crate::vertical_speed::VerticalSpeed;

/// Time constant of the ũ trim low-pass \[s\].
const TRIM_TAU_S: f64 = 1.0;
/// Leak and bias time constants of the vertical-speed estimate \[s\] (see `vertical_speed`).
const VZ_LEAK_TAU_S: f64 = 2.0;
const VZ_BIAS_TAU_S: f64 = 10.0;

/// What the supervisor is told each tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SupervisorInputs {
    /// Age of the newest valid setpoint; `None` if none ever arrived.
    pub link_age: Option<Duration>,
    /// Age of the newest IMU sample; `None` if none ever arrived.
    pub imu_age: Option<Duration>,
    /// φ, θ, ψ \[rad\].
    pub euler: [f64; 3],
    /// Body specific force [m/s²], FRD.
    pub accel: [f64; 3],
    /// ũ of the newest received setpoint [m/s²] (NED, positive down), if any.
    pub setpoint_u_tilde: Option<f64>,
}

/// What the control pipeline should do this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Control {
    /// Motors stopped, controller integrators frozen.
    Off,
    /// Follow the held ground setpoint.
    Follow,
    /// Ground's attitude setpoint with the onboard descent ũ [m/s²] (Landing with a live link).
    FollowDescend { u_tilde: f64 },
    /// θd = φd = 0, rates 0, τ̃ψ = 0, onboard descent ũ [m/s²].
    Level { u_tilde: f64 },
}

/// Why the supervisor stopped the motors on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutoDisarm {
    /// Descent stopped by the floor.
    Touchdown,
    /// Descent lasted `descent_timeout`.
    DescentTimeout,
    /// No IMU sample for `imu_timeout`.
    ImuLost,
}

/// Why an arm (or land) command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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
}

/// The state machine.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: FailsafeConfig,
    /// `cfg`'s timeouts as `Duration`s, converted once rather than on every 1 kHz update.
    limits: Limits,
    arm: ArmState,
    stage: FailsafeState,
    descent_start: Option<Duration>,
    quiet_since: Option<Duration>,
    trim: f64,
    vz: VerticalSpeed,
    last_update: Option<Duration>,
}

/// The timeouts [`Supervisor::update`] checks every tick, as `FailsafeConfig::dur` gives them.
#[derive(Debug, Clone, Copy)]
struct Limits {
    stale_after: Duration,
    level_after: Duration,
    imu_timeout: Duration,
}

impl Limits {
    fn of(cfg: &FailsafeConfig) -> Self {
        Self {
            stale_after: FailsafeConfig::dur(cfg.stale_after_s),
            level_after: FailsafeConfig::dur(cfg.level_after_s),
            imu_timeout: FailsafeConfig::dur(cfg.imu_timeout_s),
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
            stage: FailsafeState::LevelDescend,
            descent_start: None,
            quiet_since: None,
            trim: 0.0,
            vz: VerticalSpeed::new(VZ_LEAK_TAU_S, VZ_BIAS_TAU_S),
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
                self.descent_start = None;
                Ok(())
            }
            CommandKind::Disarm => {
                self.arm = ArmState::Disarmed;
                self.descent_start = None;
                Ok(())
            }
            CommandKind::Arm => match self.arm {
                ArmState::Armed | ArmState::Landing => Ok(()),
                ArmState::Killed => Err(Refusal::Killed),
                ArmState::Disarmed => {
                    self.arm_checks(inputs)?;
                    self.arm = ArmState::Armed;
                    self.vz.reset_speed();
                    self.trim = inputs.setpoint_u_tilde.unwrap_or(0.0);
                    self.descent_start = None;
                    self.quiet_since = None;
                    Ok(())
                }
            },
            CommandKind::Land => match self.arm {
                ArmState::Armed => {
                    self.arm = ArmState::Landing;
                    self.descent_start.get_or_insert(now);
                    self.quiet_since = None;
                    Ok(())
                }
                ArmState::Landing => Ok(()),
                ArmState::Killed => Err(Refusal::Killed),
                ArmState::Disarmed => Err(Refusal::NotFlying),
            },
        }
    }

    fn arm_checks(&self, inputs: &SupervisorInputs) -> Result<(), Refusal> {
        if inputs
            .link_age
            .is_none_or(|a| a >= FailsafeConfig::dur(self.cfg.stale_after_s))
        {
            return Err(Refusal::StaleSetpoints);
        }
        if inputs
            .imu_age
            .is_none_or(|a| a >= FailsafeConfig::dur(self.cfg.imu_timeout_s))
        {
            return Err(Refusal::StaleImu);
        }
        if inputs.euler[0].abs().max(inputs.euler[1].abs()) > self.cfg.arm_max_tilt {
            return Err(Refusal::NotLevel);
        }
        Ok(())
    }

    /// One tick. Never allocates.
    pub fn update(&mut self, now: Duration, inputs: &SupervisorInputs) -> SupervisorOutput {
        let dt = self
            .last_update
            .map_or(0.0, |t| now.saturating_sub(t).as_secs_f64());
        self.last_update = Some(now);
        self.stage = match inputs.link_age {
            Some(a) if a < self.limits.stale_after => FailsafeState::Nominal,
            Some(a) if a < self.limits.level_after => FailsafeState::Hold,
            _ => FailsafeState::LevelDescend,
        };
        let nominal_flight = self.arm == ArmState::Armed && self.stage == FailsafeState::Nominal;
        self.vz
            .update(inputs.euler, inputs.accel, dt, nominal_flight);
        if nominal_flight && let Some(u) = inputs.setpoint_u_tilde.filter(|u| u.is_finite()) {
            self.trim += (u - self.trim) * (dt / (TRIM_TAU_S + dt));
        }

        let mut auto_disarm = None;
        let control = match self.arm {
            ArmState::Disarmed | ArmState::Killed => Control::Off,
            ArmState::Armed | ArmState::Landing => {
                let imu_ok = inputs.imu_age.is_some_and(|a| a < self.limits.imu_timeout);
                let descending =
                    self.arm == ArmState::Landing || self.stage == FailsafeState::LevelDescend;
                if !descending {
                    // Recovery from LevelDescend (or never left Nominal/Hold).
                    self.descent_start = None;
                    self.quiet_since = None;
                }
                if !imu_ok {
                    auto_disarm = Some(AutoDisarm::ImuLost);
                    Control::Off
                } else if descending {
                    let start = *self.descent_start.get_or_insert(now);
                    auto_disarm = self.descent_end(now, start);
                    let u_tilde = self.descent_u_tilde();
                    match (auto_disarm, self.arm, self.stage) {
                        (Some(_), _, _) => Control::Off,
                        (None, ArmState::Landing, FailsafeState::Nominal | FailsafeState::Hold) => {
                            Control::FollowDescend { u_tilde }
                        }
                        _ => Control::Level { u_tilde },
                    }
                } else {
                    Control::Follow
                }
            }
        };
        if auto_disarm.is_some() {
            self.arm = ArmState::Disarmed;
            self.descent_start = None;
            self.quiet_since = None;
        }
        SupervisorOutput {
            arm: self.arm,
            failsafe: self.stage,
            control,
            auto_disarm,
        }
    }

    fn descent_u_tilde(&self) -> f64 {
        let c = &self.cfg;
        let correction = (c.descent_gain * (c.descent_speed - self.vz.speed()))
            .clamp(-c.descent_accel_limit, c.descent_accel_limit);
        self.trim + correction
    }

    /// Touchdown or timeout, if either happened by `now` in a descent started at `start`.
    fn descent_end(&mut self, now: Duration, start: Duration) -> Option<AutoDisarm> {
        let c = self.cfg;
        let in_descent = now.saturating_sub(start);
        if in_descent >= FailsafeConfig::dur(c.descent_timeout_s) {
            return Some(AutoDisarm::DescentTimeout);
        }
        let quiet =
            self.vz.speed().abs() < c.touchdown_speed && self.vz.accel().abs() < c.touchdown_accel;
        if in_descent < FailsafeConfig::dur(c.touchdown_arm_delay_s) || !quiet {
            self.quiet_since = None;
            return None;
        }
        let since = *self.quiet_since.get_or_insert(now);
        (now.saturating_sub(since) >= FailsafeConfig::dur(c.touchdown_time_s))
            .then_some(AutoDisarm::Touchdown)
    }
}

#[cfg(test)]
mod tests;
