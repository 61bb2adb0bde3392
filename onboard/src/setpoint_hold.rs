//! Holds the last ground setpoint between the 50 Hz frames for the 1 kHz loop.
//!
//! θd and φd are extrapolated from the frame's arrival time by the rates the frame carries
//! (first order), for at most `max_extrapolation` (default 100 ms = 5 frame periods). Past that the
//! angles freeze and their rates are reported as zero, so the air law is not asked to keep rotating
//! towards an angle it is no longer being moved to; the failsafe supervisor decides what happens next
//! from `age`. Extrapolated angles are also kept within ±π/3, the ground law's tilt limit.
//!
//! θ̈d, φ̈d are set to zero. The ground law's rates are exact (chain rule), but a second derivative
//! estimated from consecutive frames' rates would be a 20 ms-lagged difference of 16-bit fixed-point
//! values fed straight into the torque (u2 = v̇5 + …, v̇5 = ẍ5d + …). For the paper's trajectories
//! |θ̈d| stays below about 0.5 rad/s² while the attitude loop's stiffness is A51·A52·A61·A62 = 900 s⁻²,
//! so omitting it costs well under a milliradian of lag, less than the quantisation noise it would add.
//!
//! Before the first frame, the hold returns a level, zero-rate attitude with ũ = g, which the
//! linearization (14) turns into zero thrust: nothing spins up on its own.

use core::time::Duration;

use crate::law::AttitudeSetpoint;

/// Default extrapolation horizon: 5 frame periods at 50 Hz.
pub const DEFAULT_MAX_EXTRAPOLATION: Duration = Duration::from_millis(100);

/// Extrapolated angles are limited to this \[rad\] (the ground law's tilt limit, π/3).
pub const TILT_LIMIT_RAD: f64 = core::f64::consts::FRAC_PI_3;

/// The six ground values of one setpoint frame, in f64 (units as in [`protocol::Setpoint`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SetpointValues {
    /// θd \[rad\].
    pub theta_d: f64,
    /// φd \[rad\].
    pub phi_d: f64,
    /// θ̇d [rad/s].
    pub theta_rate_d: f64,
    /// φ̇d [rad/s].
    pub phi_rate_d: f64,
    /// ũ [m/s²].
    pub u_tilde: f64,
    /// τ̃ψ [rad/s²].
    pub tau_psi_tilde: f64,
}

impl From<&protocol::Setpoint> for SetpointValues {
    fn from(s: &protocol::Setpoint) -> Self {
        SetpointValues {
            theta_d: s.theta_d as f64,
            phi_d: s.phi_d as f64,
            theta_rate_d: s.theta_rate_d as f64,
            phi_rate_d: s.phi_rate_d as f64,
            u_tilde: s.u_tilde as f64,
            tau_psi_tilde: s.tau_psi_tilde as f64,
        }
    }
}

/// What the 1 kHz loop uses at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldSetpoint {
    /// Attitude setpoint (extrapolated θd, φd; their rates; θ̈d = φ̈d = 0).
    pub attitude: AttitudeSetpoint,
    /// ũ [m/s²] of the last frame.
    pub u_tilde: f64,
    /// τ̃ψ [rad/s²] of the last frame.
    pub tau_psi_tilde: f64,
    /// Time since the last frame arrived (`Duration::MAX` before the first one).
    pub age: Duration,
}

/// Zero-order hold with first-order angle extrapolation (sans-IO: `now` is passed in).
#[derive(Debug, Clone)]
pub struct SetpointHold {
    last: Option<(SetpointValues, Duration)>,
    max_extrapolation: Duration,
    gravity: f64,
}

impl Default for SetpointHold {
    fn default() -> Self {
        Self::new(DEFAULT_MAX_EXTRAPOLATION, 9.81)
    }
}

impl SetpointHold {
    /// `max_extrapolation`: horizon of the angle extrapolation; `gravity` [m/s²]: the ũ that means
    /// zero thrust, used before the first frame.
    pub fn new(max_extrapolation: Duration, gravity: f64) -> Self {
        SetpointHold {
            last: None,
            max_extrapolation,
            gravity,
        }
    }

    /// A frame arrived at `now`. Returns false (and keeps the previous one) if a field is not finite.
    pub fn on_setpoint(&mut self, sp: &protocol::Setpoint, now: Duration) -> bool {
        self.on_values(&SetpointValues::from(sp), now)
    }

    /// Same as [`Self::on_setpoint`] from f64 values.
    pub fn on_values(&mut self, sp: &SetpointValues, now: Duration) -> bool {
        let ok = [
            sp.theta_d,
            sp.phi_d,
            sp.theta_rate_d,
            sp.phi_rate_d,
            sp.u_tilde,
            sp.tau_psi_tilde,
        ]
        .iter()
        .all(|v| v.is_finite());
        if ok {
            self.last = Some((*sp, now));
        }
        ok
    }

    /// Whether any frame has been received since creation or [`Self::clear`].
    pub fn has_setpoint(&self) -> bool {
        self.last.is_some()
    }

    /// Forgets the last frame.
    pub fn clear(&mut self) {
        self.last = None;
    }

    /// The setpoint to use at `now`.
    pub fn at(&self, now: Duration) -> HeldSetpoint {
        let Some((sp, arrived)) = self.last else {
            return HeldSetpoint {
                attitude: AttitudeSetpoint::default(),
                u_tilde: self.gravity,
                tau_psi_tilde: 0.0,
                age: Duration::MAX,
            };
        };
        let age = now.saturating_sub(arrived);
        let (horizon, rate_scale) = if age > self.max_extrapolation {
            (self.max_extrapolation, 0.0)
        } else {
            (age, 1.0)
        };
        let h = horizon.as_secs_f64();
        let lim = TILT_LIMIT_RAD;
        let theta = (sp.theta_d + sp.theta_rate_d * h).clamp(-lim, lim);
        let phi = (sp.phi_d + sp.phi_rate_d * h).clamp(-lim, lim);
        // A clamped angle is constant: its rate is zero.
        let theta_rate = if theta.abs() >= lim {
            0.0
        } else {
            sp.theta_rate_d * rate_scale
        };
        let phi_rate = if phi.abs() >= lim {
            0.0
        } else {
            sp.phi_rate_d * rate_scale
        };
        HeldSetpoint {
            attitude: AttitudeSetpoint {
                theta_d: theta,
                phi_d: phi,
                theta_rate_d: theta_rate,
                phi_rate_d: phi_rate,
                theta_acc_d: 0.0,
                phi_acc_d: 0.0,
            },
            u_tilde: sp.u_tilde,
            tau_psi_tilde: sp.tau_psi_tilde,
            age,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn before_first_frame_is_zero_thrust_level() {
        let h = SetpointHold::default();
        let s = h.at(ms(5));
        assert_eq!(s.age, Duration::MAX);
        assert_eq!(s.u_tilde, 9.81);
        assert_eq!(s.attitude, AttitudeSetpoint::default());
    }

    #[test]
    fn extrapolates_then_caps() {
        let mut h = SetpointHold::default();
        let sp = protocol::Setpoint {
            theta_d: 0.1,
            phi_d: -0.2,
            theta_rate_d: 0.5,
            phi_rate_d: -1.0,
            u_tilde: -0.3,
            tau_psi_tilde: 0.7,
        };
        assert!(h.on_setpoint(&sp, ms(1000)));
        let s = h.at(ms(1010));
        assert_eq!(s.age, ms(10));
        assert!((s.attitude.theta_d - (0.1f32 as f64 + 0.5 * 0.01)).abs() < 1e-9);
        assert!((s.attitude.phi_d - (-0.2f32 as f64 - 0.01)).abs() < 1e-9);
        assert_eq!(s.attitude.theta_rate_d, 0.5);
        assert!((s.u_tilde - -0.3f32 as f64).abs() < 1e-12);
        // Past the horizon: frozen at the 100 ms value, zero rates.
        let s = h.at(ms(1500));
        assert!((s.attitude.theta_d - (0.1f32 as f64 + 0.05)).abs() < 1e-9);
        assert_eq!(s.attitude.theta_rate_d, 0.0);
        assert_eq!(s.attitude.phi_rate_d, 0.0);
        assert_eq!(s.age, ms(500));
        // A clock that went backwards gives age 0, not a panic.
        assert_eq!(h.at(ms(900)).age, Duration::ZERO);
    }

    #[test]
    fn extrapolation_respects_tilt_limit() {
        let mut h = SetpointHold::default();
        let v = SetpointValues {
            theta_d: 1.0,
            theta_rate_d: 2.0,
            ..Default::default()
        };
        h.on_values(&v, ms(0));
        let s = h.at(ms(90));
        assert_eq!(s.attitude.theta_d, TILT_LIMIT_RAD);
        assert_eq!(s.attitude.theta_rate_d, 0.0);
    }

    #[test]
    fn rejects_non_finite_frames() {
        let mut h = SetpointHold::default();
        let good = SetpointValues {
            theta_d: 0.1,
            ..Default::default()
        };
        assert!(h.on_values(&good, ms(0)));
        let bad = SetpointValues {
            u_tilde: f64::NAN,
            ..Default::default()
        };
        assert!(!h.on_values(&bad, ms(10)));
        assert_eq!(h.at(ms(10)).attitude.theta_d, 0.1);
        h.clear();
        assert!(!h.has_setpoint());
    }
}
