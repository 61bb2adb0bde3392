//! The failsafe's vertical loop without position: a PI loop on the accelerometer's vertical
//! speed, and the touchdown test. Sans-IO, `now` and `dt` passed in.
//!
//! ũ = ũ_trim + clamp(k_p·(v_d − v̂) + I, ±descent_accel_limit), İ = k_i·(v_d − v̂), I clamped to
//! the same bound (NED: a positive correction is less thrust, i.e. descend). The integral is what
//! lets the vehicle descend against a vertical disturbance the trim does not know about (a push
//! that started during the outage, a trim learned while accelerating): the proportional term alone
//! would leave a speed error of δ/k_p, which for δ = 0.5 m/s² and k_p = 2 1/s is a climb.
//!
//! Touchdown is decided on thrust *and* motion together, as PX4's land detector does: once the
//! vehicle is still (|v̂| < `touchdown_speed`, |a_z| < `touchdown_accel`) while descent is
//! commanded, the thrust is ramped down at `touchdown_ramp` (instead of the integral's slow
//! k_i·v_d). Airborne, that lower thrust makes it move again, which ends the ramp and hands back
//! to the PI loop; on the floor nothing moves, the correction reaches `touchdown_thrust_drop`, and
//! after `touchdown_time_s` of stillness at that low thrust it is a touchdown. A hover in mid-air
//! therefore never counts: it would need an unknown upward force of at least the thrust drop.

use core::time::Duration;

use crate::failsafe_config::FailsafeConfig;

/// What the descent asks for this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DescentCommand {
    /// ũ [m/s²], NED.
    pub u_tilde: f64,
    /// Touchdown: the motors may stop.
    pub touchdown: bool,
}

/// Loop state of one descent.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DescentLoop {
    start: Option<Duration>,
    integral: f64,
    /// Since when the vehicle has been still at the touchdown thrust.
    landed_since: Option<Duration>,
    /// Low-passed vertical acceleration [m/s²] (time constant [`ACCEL_LP_TAU_S`]).
    accel_lp: f64,
    /// Whether the last update found the vehicle still.
    still: bool,
}

/// Time constant of the low-pass on a_z the stillness test reads \[s\]: a real airframe's
/// vibration is far above 1/(2π·0.05 s) = 3 Hz, an impact still shows within a few ticks.
pub const ACCEL_LP_TAU_S: f64 = 0.05;

impl DescentLoop {
    /// Forgets the descent (recovery, disarm).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Whether a descent is in progress.
    pub fn active(&self) -> bool {
        self.start.is_some()
    }

    /// Whether the vehicle was still at the last update (the touchdown ramp runs).
    pub fn still(&self) -> bool {
        self.still
    }

    /// The correction I [m/s²] (for logs and tests).
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// One tick at `now` (`dt` \[s\] since the last) with vertical speed `v` [m/s] and vertical
    /// acceleration `a_z` [m/s²] (NED, bias-corrected) and the hover trim ũ_trim [m/s²].
    pub fn update(
        &mut self,
        c: &FailsafeConfig,
        now: Duration,
        dt: f64,
        v: f64,
        a_z: f64,
        trim: f64,
    ) -> DescentCommand {
        let start = *self.start.get_or_insert(now);
        let in_descent = now.saturating_sub(start);
        let armed_test = in_descent >= FailsafeConfig::dur(c.touchdown_arm_delay_s);
        let lim = c.descent_accel_limit;
        let err = c.descent_speed - v;
        if a_z.is_finite() && dt.is_finite() {
            self.accel_lp += (a_z - self.accel_lp) * (dt / (ACCEL_LP_TAU_S + dt));
        }
        let still = v.abs() < c.touchdown_speed && self.accel_lp.abs() < c.touchdown_accel;
        self.still = armed_test && still;
        let rate = if armed_test && still {
            c.touchdown_ramp
        } else {
            c.descent_integral_gain * err
        };
        if rate.is_finite() && dt.is_finite() {
            self.integral = (self.integral + rate * dt).clamp(-lim, lim);
        }
        let correction = (c.descent_gain * err + self.integral).clamp(-lim, lim);
        let correction = if correction.is_finite() {
            correction
        } else {
            0.0
        };
        let landed = armed_test && still && correction >= c.touchdown_thrust_drop;
        let touchdown = if landed {
            let since = *self.landed_since.get_or_insert(now);
            now.saturating_sub(since) >= FailsafeConfig::dur(c.touchdown_time_s)
        } else {
            self.landed_since = None;
            false
        };
        DescentCommand {
            u_tilde: trim + correction,
            touchdown,
        }
    }
}
