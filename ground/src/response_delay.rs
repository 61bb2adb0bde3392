//! The vehicle's response delay: how long after a setpoint reaches the vehicle its acceleration
//! follows (sans-IO, time passed in).
//!
//! The delay compensation (docs/latency.md) aims at the time a setpoint is applied, and the pose
//! filter takes the acceleration of the setpoints the vehicle flies as its known input. Both need
//! the time from a setpoint's arrival to the acceleration it commands. The attitude loop's own
//! lag is part of it and not known to the ground: measured in the lockstep, 0 with an exact attitude
//! (`ideal`) and about 10 ms with the IMU and its attitude estimator (`lab`), where every millisecond
//! of it left out costs ≈ 1 mm of MAE on paper-15's y (1.6 m/s peak speed).
//!
//! It is measured on the pose filter: with the input `d` too early (the assumed delay too short by
//! ε), the filter's acceleration beyond the input, r = â − u(t − d), reads ≈ −ε·x⃛ with x⃛ the
//! vehicle's jerk (the reference's, known and free of the loop's noise). So
//!
//! ```text
//! ε̂ = −⟨r·x⃛⟩ / ⟨x⃛·x⃛⟩      (exponential averages over AVERAGE_S)
//! d ← d + ε̂·Δt / ADAPT_S     clamped to [0, MAX_S]
//! ```
//!
//! and only while the reference moves (⟨x⃛·x⃛⟩ ≥ MIN_JERK_SQ): at hover there is nothing to measure
//! and the delay stays where it was.

use nalgebra::Vector3;

/// Time constant of the averages ⟨r·x⃛⟩, ⟨x⃛·x⃛⟩ \[s\], > 0: several periods of the paper's slowest
/// motion (x of (18), 4/π rad/s: 4.9 s) so the estimate does not swing with the trajectory's phase.
pub const AVERAGE_S: f64 = 5.0;

/// Time constant of the delay's adaptation \[s\], > 0: the average's, so the estimate settles
/// within about 15 s of motion (paper-15 and -18 move for 60 s and more).
pub const ADAPT_S: f64 = 5.0;

/// Largest delay \[s\]: 0.1, ten times `lab`'s, well beyond what an attitude loop that flies the
/// paper's trajectories can have.
pub const MAX_S: f64 = 0.1;

/// Least mean square jerk for an estimate \[(m/s³)²\]: 1, paper-15's is ≈ 130 while it moves, a
/// hover's 0.
pub const MIN_JERK_SQ: f64 = 1.0;

/// Longest step between two measurements that counts \[s\]: a gap (lost poses) does not make one
/// step weigh more than 50 ms.
const MAX_STEP_S: f64 = 0.05;

/// The running estimate.
#[derive(Debug, Clone, Default)]
pub struct ResponseDelay {
    delay_s: f64,
    /// ⟨r·x⃛⟩ [m²/s⁵].
    rj: f64,
    /// ⟨x⃛·x⃛⟩ [m²/s⁶].
    jj: f64,
}

impl ResponseDelay {
    /// Starts at 0 (the attitude follows its setpoint at once).
    pub fn new() -> Self {
        Self::default()
    }

    /// The current estimate \[s\], in [0, `MAX_S`].
    pub fn delay_s(&self) -> f64 {
        self.delay_s
    }

    /// One measurement `dt` \[s\] after the previous one: `residual` the pose filter's acceleration
    /// beyond its known input [m/s²], `jerk` the reference's jerk at the capture time [m/s³].
    /// Non-finite inputs are ignored.
    pub fn update(&mut self, dt: f64, residual: Vector3<f64>, jerk: Vector3<f64>) {
        let (rj, jj) = (residual.dot(&jerk), jerk.dot(&jerk));
        if !(dt > 0.0 && rj.is_finite() && jj.is_finite()) {
            return;
        }
        let dt = dt.min(MAX_STEP_S);
        let w = dt / AVERAGE_S;
        self.rj += (rj - self.rj) * w;
        self.jj += (jj - self.jj) * w;
        if self.jj >= MIN_JERK_SQ {
            let eps = -self.rj / self.jj;
            self.delay_s = (self.delay_s + eps * dt / ADAPT_S).clamp(0.0, MAX_S);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vehicle whose acceleration follows the input `true_s` late, on a 0.5 sin(3t) motion: the
    /// residual the filter would see is a(t) − a(t − (true − d)) ≈ −(d − true)·ȧ... evaluated
    /// exactly on the sinusoid.
    fn settle(true_s: f64, secs: f64) -> f64 {
        let mut r = ResponseDelay::new();
        let (amp, w, dt) = (0.5, 3.0, 0.01);
        let acc = |t: f64| -amp * w * w * (w * t).sin();
        let jerk = |t: f64| -amp * w * w * w * (w * t).cos();
        for k in 0..(secs / dt) as u64 {
            let t = k as f64 * dt;
            // The vehicle's acceleration is the command of `true_s` ago; the input assumes d.
            let residual = acc(t - true_s) - acc(t - r.delay_s());
            r.update(
                dt,
                Vector3::new(residual, 0.0, 0.0),
                Vector3::new(jerk(t), 0.0, 0.0),
            );
        }
        r.delay_s()
    }

    #[test]
    fn converges_to_the_true_delay_and_stays_in_bounds() {
        // Measured: 12 ms → 12.0 ms after 60 s.
        assert!((settle(0.012, 60.0) - 0.012).abs() < 2e-4);
        // None: stays at 0 (clamped), not negative.
        assert_eq!(settle(0.0, 60.0), 0.0);
        // Beyond the bound: MAX_S.
        assert_eq!(settle(0.3, 200.0), MAX_S);
    }

    #[test]
    fn at_hover_nothing_moves() {
        let mut r = ResponseDelay::new();
        for _ in 0..10_000 {
            r.update(0.01, Vector3::new(0.3, -0.2, 0.1), Vector3::zeros());
        }
        assert_eq!(r.delay_s(), 0.0);
        r.update(f64::NAN, Vector3::zeros(), Vector3::zeros());
        assert_eq!(r.delay_s(), 0.0);
    }
}
