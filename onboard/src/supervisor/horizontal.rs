//! Horizontal damping while the failsafe levels: the vehicle has no position, but its
//! accelerometer and attitude give the horizontal acceleration, whose integral is a velocity
//! estimate good for the few seconds of a landing. The failsafe tilts against it so the vehicle
//! stops instead of coasting metres on the speed it had when the link went.
//!
//! a_h = first two rows of R(φ, θ, ψ)·f (gravity has no horizontal part), f the body specific
//! force. As for the vertical speed (`vertical_speed`), while the ground flies the vehicle a slow
//! low-pass of a_h is taken as bias (its mean over tens of seconds is zero for a vehicle that
//! stays in the room) and the integral leaks; in failsafe both freeze and it integrates only.
//! Sans-IO, `dt` passed in, no allocation.

use crate::estimator::{EulerTrig, HeadingTrig};

/// Horizontal velocity estimate, NED x and y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HorizontalVelocity {
    /// Leak time constant while nominal \[s\].
    pub leak_tau: f64,
    /// Bias low-pass time constant while nominal \[s\].
    pub bias_tau: f64,
    v: [f64; 2],
    bias: [f64; 2],
}

impl HorizontalVelocity {
    /// At rest, no bias.
    pub fn new(leak_tau: f64, bias_tau: f64) -> Self {
        Self {
            leak_tau,
            bias_tau,
            v: [0.0; 2],
            bias: [0.0; 2],
        }
    }

    /// Advances by `dt` \[s\] with attitude `euler` (φ, θ, ψ) \[rad\] and specific force `f`
    /// [m/s²] (FRD); `nominal`: learn the bias and leak.
    pub fn update(&mut self, euler: [f64; 3], f: [f64; 3], dt: f64, nominal: bool) {
        let (trig, heading) = (
            EulerTrig::new(euler[0], euler[1]),
            HeadingTrig::new(euler[2]),
        );
        self.update_with(&trig, &heading, f, dt, nominal);
    }

    /// [`Self::update`] with the sines and cosines of the attitude's φ, θ and ψ already taken
    /// (the node's tick takes them once for all its stages).
    pub fn update_with(
        &mut self,
        trig: &EulerTrig,
        heading: &HeadingTrig,
        f: [f64; 3],
        dt: f64,
        nominal: bool,
    ) {
        let dt = if dt.is_finite() {
            dt.clamp(0.0, 0.05)
        } else {
            0.0
        };
        let a = horizontal_accel_with(trig, heading, f);
        if !a.iter().all(|v| v.is_finite()) {
            return;
        }
        let (bias_tau, leak_tau) = (self.bias_tau, self.leak_tau);
        for ((v, b), a) in self.v.iter_mut().zip(self.bias.iter_mut()).zip(a) {
            if nominal && bias_tau > 0.0 {
                *b += (a - *b) * (dt / (bias_tau + dt));
            }
            let leak = if nominal && leak_tau > 0.0 {
                *v / leak_tau
            } else {
                0.0
            };
            *v += (a - *b - leak) * dt;
        }
    }

    /// Velocity estimate [m/s], NED x, y.
    pub fn velocity(&self) -> [f64; 2] {
        self.v
    }

    /// Forgets the velocity (at arming: the vehicle sits still).
    pub fn reset(&mut self) {
        self.v = [0.0; 2];
    }
}

/// NED horizontal acceleration [m/s²] from attitude (ZYX) and body specific force.
pub fn horizontal_accel(euler: [f64; 3], f: [f64; 3]) -> [f64; 2] {
    let trig = EulerTrig::new(euler[0], euler[1]);
    horizontal_accel_with(&trig, &HeadingTrig::new(euler[2]), f)
}

/// [`horizontal_accel`] from the sines and cosines of φ, θ (θ not clamped: bit for bit the
/// same) and of ψ.
pub fn horizontal_accel_with(trig: &EulerTrig, heading: &HeadingTrig, f: [f64; 3]) -> [f64; 2] {
    let ((sp, cp), (st, ct)) = trig.tilt_sin_cos();
    let (ss, cs) = heading.sin_cos();
    [
        cs * ct * f[0] + (cs * st * sp - ss * cp) * f[1] + (cs * st * cp + ss * sp) * f[2],
        ss * ct * f[0] + (ss * st * sp + cs * cp) * f[1] + (ss * st * cp - cs * sp) * f[2],
    ]
}

/// θd, φd \[rad\] that give the horizontal acceleration `a` [m/s²] (NED x, y) at heading `psi`
/// \[rad\] with vertical command ũ [m/s²]: the ground law's mapping (θd = atan(v4x), φd =
/// atan(v4y/√(1+v4x²)), v4 = R(ψ)·a/(ũ − g)). ũ is kept below g so it stays finite.
pub fn tilt_for_accel(a: [f64; 2], psi: f64, u_tilde: f64, gravity: f64) -> (f64, f64) {
    let k = 1.0 / (u_tilde.min(gravity - 1.0) - gravity);
    let (s, c) = psi.sin_cos();
    let v4 = [(c * a[0] + s * a[1]) * k, (s * a[0] - c * a[1]) * k];
    let theta = v4[0].atan();
    let phi = (v4[1] / (1.0 + v4[0] * v4[0]).sqrt()).atan();
    if theta.is_finite() && phi.is_finite() {
        (theta, phi)
    } else {
        (0.0, 0.0)
    }
}

/// The damping loop's state: ∫v̂ dt [m] per NED axis.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Damping {
    integral: [f64; 2],
}

impl Damping {
    /// Forgets the integral.
    pub fn reset(&mut self) {
        self.integral = [0.0; 2];
    }

    /// a = −k·v̂ − k_i·∫v̂ with |a| ≤ `max_accel` [m/s²] (the integral stops growing while the
    /// bound is reached), as θd, φd \[rad\] at heading `psi` and vertical command `u_tilde`.
    #[allow(clippy::too_many_arguments)]
    pub fn tilt(
        &mut self,
        v: [f64; 2],
        dt: f64,
        gain: f64,
        integral_gain: f64,
        max_accel: f64,
        psi: f64,
        u_tilde: f64,
        gravity: f64,
    ) -> (f64, f64) {
        let a = |i: [f64; 2]| {
            [
                -gain * v[0] - integral_gain * i[0],
                -gain * v[1] - integral_gain * i[1],
            ]
        };
        let next = [self.integral[0] + v[0] * dt, self.integral[1] + v[1] * dt];
        let n = a(next);
        if n.iter().all(|x| x.is_finite()) && n[0].hypot(n[1]) <= max_accel {
            self.integral = next;
        }
        limited_tilt(a(self.integral), max_accel, psi, u_tilde, gravity)
    }
}

/// The damping tilt without integral: a = −k·v̂, |a| limited to `max_accel` [m/s²], as θd, φd
/// \[rad\].
pub fn damping_tilt(
    v: [f64; 2],
    gain: f64,
    max_accel: f64,
    psi: f64,
    u_tilde: f64,
    gravity: f64,
) -> (f64, f64) {
    limited_tilt(
        [-gain * v[0], -gain * v[1]],
        max_accel,
        psi,
        u_tilde,
        gravity,
    )
}

fn limited_tilt(
    mut a: [f64; 2],
    max_accel: f64,
    psi: f64,
    u_tilde: f64,
    gravity: f64,
) -> (f64, f64) {
    let n = a[0].hypot(a[1]);
    if !(n.is_finite()) {
        return (0.0, 0.0);
    }
    if n > max_accel {
        a = [a[0] * max_accel / n, a[1] * max_accel / n];
    }
    tilt_for_accel(a, psi, u_tilde, gravity)
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;

    #[test]
    fn the_tilt_for_an_acceleration_produces_it() {
        // Thrust along −body z with magnitude m(g − ũ)/(cosθ cosφ) (the linearization (14)):
        // the resulting world acceleration equals the one asked for, at any heading.
        for psi in [0.0, 0.7, -2.5] {
            let want = [0.8, -1.3];
            let u = 0.2;
            let (theta, phi) = tilt_for_accel(want, psi, u, G);
            let t = (G - u) / (theta.cos() * phi.cos());
            let got = horizontal_accel([phi, theta, psi], [0.0, 0.0, -t]);
            assert!((got[0] - want[0]).abs() < 1e-9, "{got:?} at ψ {psi}");
            assert!((got[1] - want[1]).abs() < 1e-9, "{got:?} at ψ {psi}");
        }
    }

    #[test]
    fn integrates_a_push_and_damping_opposes_it() {
        let mut h = HorizontalVelocity::new(5.0, 20.0);
        // Level, 1 s of a 0.5 m/s² push along +x (a force: the accelerometer sees it).
        for _ in 0..1000 {
            h.update([0.0; 3], [0.5, 0.0, -G], 0.001, false);
        }
        assert!((h.velocity()[0] - 0.5).abs() < 1e-9);
        let (theta, phi) = damping_tilt(h.velocity(), 2.0, 2.0, 0.0, 0.0, G);
        // Decelerate along −x: nose up (θ > 0 in NED/FRD), no roll.
        assert!((theta - (1.0f64 / G).atan()).abs() < 1e-9 && phi.abs() < 1e-12);
        // Bounded.
        let (theta, _) = damping_tilt([-10.0, 0.0], 2.0, 2.0, 0.0, 0.0, G);
        assert!((theta + (2.0 / G).atan()).abs() < 1e-9);
    }
}
