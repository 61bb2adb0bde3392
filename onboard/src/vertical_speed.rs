//! Onboard vertical-speed estimate from the accelerometer alone, for the failsafe descent and
//! touchdown detection (the vehicle has no position without the ground station).
//!
//! a_z (NED, down positive) = third row of R(φ, θ) · f + g, with f the body specific force.
//! Integrating it drifts, so while the vehicle flies under nominal (ground) control two slow
//! loops keep it honest:
//! - an accelerometer bias estimate b̂: a low-pass of a_z (time constant `bias_tau`) — over
//!   seconds a flying vehicle's mean vertical acceleration is zero, so the mean reading is bias;
//! - a leak on v̂ (time constant `leak_tau`), so any remaining bias b gives a bounded error
//!   b·leak_tau instead of a growing one.
//!
//! In failsafe both are frozen (`nominal = false`): the estimate becomes a pure integral of the
//! bias-corrected acceleration, because a leak would slowly forget the steady descent speed
//! (and make the speed loop descend faster and faster) and bias learning would learn the
//! descent itself away. Over a descent of T seconds the error is then b_residual·T.
//!
//! Sans-IO: `dt` is passed in, no allocation.

use crate::estimator::EulerTrig;

/// Standard gravity [m/s²].
const G: f64 = 9.81;

/// Vertical speed estimator state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerticalSpeed {
    /// Leak time constant of the speed integrator \[s\].
    pub leak_tau: f64,
    /// Time constant of the accelerometer-bias low-pass \[s\].
    pub bias_tau: f64,
    v: f64,
    bias: f64,
    accel: f64,
}

impl VerticalSpeed {
    /// Estimator at rest (v̂ = 0, b̂ = 0).
    pub fn new(leak_tau: f64, bias_tau: f64) -> Self {
        Self {
            leak_tau,
            bias_tau,
            v: 0.0,
            bias: 0.0,
            accel: 0.0,
        }
    }

    /// Advances by `dt` \[s\] with attitude `euler` (φ, θ, ψ) \[rad\] and body specific force
    /// `accel` [m/s²] (FRD). `nominal` while the vehicle flies under ground control: learn
    /// the bias and leak the speed; otherwise integrate only.
    pub fn update(&mut self, euler: [f64; 3], accel: [f64; 3], dt: f64, nominal: bool) {
        self.update_with(&EulerTrig::new(euler[0], euler[1]), accel, dt, nominal);
    }

    /// [`Self::update`] with the sines and cosines of the attitude's φ, θ already taken (the
    /// node's tick takes them once for all its stages); ψ plays no part.
    pub fn update_with(&mut self, trig: &EulerTrig, accel: [f64; 3], dt: f64, nominal: bool) {
        let dt = if dt.is_finite() {
            dt.clamp(0.0, 0.05)
        } else {
            0.0
        };
        let a = vertical_accel_with(trig, accel);
        if !a.is_finite() {
            return;
        }
        if nominal && self.bias_tau > 0.0 {
            self.bias += (a - self.bias) * (dt / (self.bias_tau + dt));
        }
        self.accel = a - self.bias;
        let leak = if nominal && self.leak_tau > 0.0 {
            self.v / self.leak_tau
        } else {
            0.0
        };
        self.v += (self.accel - leak) * dt;
    }

    /// Vertical speed estimate [m/s], NED (positive = descending).
    pub fn speed(&self) -> f64 {
        self.v
    }

    /// Bias-corrected vertical acceleration of the last update [m/s²], NED.
    pub fn accel(&self) -> f64 {
        self.accel
    }

    /// Current accelerometer-bias estimate along NED z [m/s²].
    pub fn bias(&self) -> f64 {
        self.bias
    }

    /// Forgets the speed (e.g. at arming, when the vehicle is known to sit still); keeps b̂.
    pub fn reset_speed(&mut self) {
        self.v = 0.0;
    }
}

/// NED vertical acceleration [m/s²] from attitude and body specific force.
pub fn vertical_accel(euler: [f64; 3], f: [f64; 3]) -> f64 {
    vertical_accel_with(&EulerTrig::new(euler[0], euler[1]), f)
}

/// [`vertical_accel`] from the sines and cosines of φ, θ (θ not clamped: bit for bit the same).
pub fn vertical_accel_with(trig: &EulerTrig, f: [f64; 3]) -> f64 {
    let ((sp, cp), (st, ct)) = trig.tilt_sin_cos();
    -st * f[0] + sp * ct * f[1] + cp * ct * f[2] + G
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_rest_reads_zero_in_any_attitude() {
        let (phi, theta) = (0.3_f64, -0.2_f64);
        let f = [
            G * theta.sin(),
            -G * phi.sin() * theta.cos(),
            -G * phi.cos() * theta.cos(),
        ];
        assert!(vertical_accel([phi, theta, 1.0], f).abs() < 1e-12);
    }

    #[test]
    fn integrates_a_descent_and_stops_at_impact() {
        let mut v = VerticalSpeed::new(5.0, 5.0);
        // 0.5 s at +0.3 m/s² (downwards), integrate-only → 0.15 m/s down.
        for _ in 0..500 {
            v.update([0.0; 3], [0.0, 0.0, -G + 0.3], 0.001, false);
        }
        assert!((v.speed() - 0.15).abs() < 1e-3, "v {}", v.speed());
        // Impact: −15 m/s² for 10 ms takes the speed to about zero.
        for _ in 0..10 {
            v.update([0.0; 3], [0.0, 0.0, -G - 15.0], 0.001, false);
        }
        assert!(v.speed().abs() < 0.01, "v {}", v.speed());
    }

    #[test]
    fn learned_bias_is_removed_and_frozen_in_failsafe() {
        let mut v = VerticalSpeed::new(2.0, 1.0);
        // Accelerometer reads 0.1 m/s² too much along z (bias) while hovering.
        for _ in 0..10_000 {
            v.update([0.0; 3], [0.0, 0.0, -G + 0.1], 0.001, true);
        }
        assert!((v.bias() - 0.1).abs() < 1e-3);
        assert!(v.speed().abs() < 0.01);
        v.reset_speed();
        // Real descent acceleration in failsafe (bias frozen): seen in full.
        for _ in 0..100 {
            v.update([0.0; 3], [0.0, 0.0, -G + 0.1 + 1.0], 0.001, false);
        }
        assert!((v.speed() - 0.1).abs() < 0.005, "v {}", v.speed());
        assert!((v.bias() - 0.1).abs() < 1e-3);
    }
}
