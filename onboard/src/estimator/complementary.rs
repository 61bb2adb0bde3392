//! Complementary attitude filter: gyro integration for the fast part, accelerometer tilt for the
//! slow part. Allocation-free; time passed in.
//!
//! Why this and not an EKF: the air law needs φ, θ and their rates at 1 kHz; the gyro gives the
//! rates directly and the accelerometer removes the gyro's drift on a time scale of `tau` \[s\].
//! ψ has no absolute reference onboard (no magnetometer in the paper's set-up; the ground closes
//! yaw from motion capture through τ̃ψ), so ψ is gyro-only and drifts slowly.
//!
//! Known limit: a quadrotor's accelerometer reads the thrust direction, not gravity, whenever it
//! accelerates horizontally (‖f‖ stays close to g, so the gate does not catch it). A sustained
//! tilt is then pulled towards level on the time scale `tau`; the gyro keeps the fast part.

use core::time::Duration;

use common::angle::wrap_pi;

use super::EulerTrig;
use crate::backend::ImuSample;
use crate::law::AttitudeState;

/// Longest interval integrated in one step \[s\]: after a gap in the samples (an IMU hiccup, a
/// stalled loop) the last rate is not extrapolated over the whole gap.
pub const MAX_STEP_S: f64 = 0.05;

/// Filter state: Euler angles φ, θ, ψ \[rad\] (ZYX, NED/FRD).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComplementaryFilter {
    /// Crossover time constant in flight \[s\]: below 1/tau the accelerometer wins, above it the gyro.
    tau: f64,
    /// Crossover time constant with the motors off \[s\] (the accelerometer reads gravity there).
    tau_ground: f64,
    /// Whether the motors run (selects `tau` over `tau_ground`).
    flying: bool,
    /// Accelerometer corrections are skipped when |‖f‖ − g| exceeds this [m/s²].
    accel_reject: f64,
    /// g [m/s²]: the specific-force magnitude of a vehicle at rest.
    gravity: f64,
    euler: [f64; 3],
    initialised: bool,
    last_update: Option<Duration>,
    last_out: AttitudeState,
    /// The trigonometry of the last estimate's φ, θ, for the next step's rates.
    trig: EulerTrig,
}

impl ComplementaryFilter {
    /// New filter with crossover `tau` \[s\], accelerometer gate `accel_reject` [m/s²] and
    /// gravity `gravity` [m/s²]; the first sample initialises φ, θ from the accelerometer.
    pub fn new(tau: f64, accel_reject: f64, gravity: f64) -> Self {
        Self {
            tau,
            tau_ground: tau,
            flying: false,
            accel_reject,
            gravity,
            euler: [0.0; 3],
            initialised: false,
            last_update: None,
            last_out: AttitudeState::default(),
            trig: EulerTrig::new(0.0, 0.0),
        }
    }

    /// The same filter with crossover `tau_ground` \[s\] while not flying (default: `tau`).
    pub fn with_ground_tau(mut self, tau_ground: f64) -> Self {
        self.tau_ground = tau_ground;
        self
    }

    /// The sines and cosines of the last estimate's φ, θ (of the initial level attitude before
    /// the first step).
    pub fn trig(&self) -> EulerTrig {
        self.trig
    }

    /// Selects the in-flight crossover (`true`) or the ground one (`false`).
    pub fn set_flying(&mut self, flying: bool) {
        self.flying = flying;
    }

    /// Forces the estimate to `euler` (φ, θ, ψ \[rad\]); the accelerometer initialisation is
    /// skipped. For tests and for a known start attitude.
    pub fn reset_to(&mut self, euler: [f64; 3]) {
        self.euler = [euler[0], euler[1], wrap_pi(euler[2])];
        self.initialised = true;
    }

    /// Current φ, θ, ψ \[rad\].
    pub fn euler(&self) -> [f64; 3] {
        self.euler
    }

    /// One sample consumed at `now`: integrates over the time since the previous update (zero
    /// for the first, at most [`MAX_STEP_S`]).
    pub fn update(&mut self, imu: &ImuSample, now: Duration) -> AttitudeState {
        let dt = self
            .last_update
            .map_or(0.0, |t| now.saturating_sub(t).as_secs_f64());
        self.last_update = Some(now);
        self.step(imu.gyro, imu.accel, dt)
    }

    /// Advances by `dt` \[s\] with body rates `gyro` (p, q, r) [rad/s] and specific force `accel`
    /// [m/s²], both FRD. A sample with a non-finite value is ignored (the previous output is
    /// returned): one bad reading must not poison the state for good.
    pub fn step(&mut self, gyro: [f64; 3], accel: [f64; 3], dt: f64) -> AttitudeState {
        if !gyro.iter().chain(&accel).all(|v| v.is_finite()) {
            return self.last_out;
        }
        let tilt = accel_tilt(accel);
        if !self.initialised {
            if let Some((phi, theta)) = tilt {
                self.euler[0] = phi;
                self.euler[1] = theta;
            }
            self.initialised = true;
        }
        let dt = if dt.is_finite() {
            dt.clamp(0.0, MAX_STEP_S)
        } else {
            0.0
        };
        let rates = self
            .trig
            .reuse_for(self.euler[0], self.euler[1])
            .rates(gyro);
        let mut e = [0.0; 3];
        for (i, v) in e.iter_mut().enumerate() {
            *v = self.euler[i] + rates[i] * dt;
        }
        let norm = (accel[0] * accel[0] + accel[1] * accel[1] + accel[2] * accel[2]).sqrt();
        if let Some((phi_a, theta_a)) =
            tilt.filter(|_| (norm - self.gravity).abs() <= self.accel_reject)
        {
            let tau = if self.flying {
                self.tau
            } else {
                self.tau_ground
            };
            let alpha = tau / (tau + dt);
            e[0] = alpha * e[0] + (1.0 - alpha) * phi_a;
            e[1] = alpha * e[1] + (1.0 - alpha) * theta_a;
        }
        e[2] = wrap_pi(e[2]);
        self.euler = e;
        // Rates at the attitude just estimated, so angles and rates describe one instant.
        self.trig = EulerTrig::new(e[0], e[1]);
        let [phi_rate, theta_rate, psi_rate] = self.trig.rates(gyro);
        self.last_out = AttitudeState {
            phi: e[0],
            theta: e[1],
            psi: e[2],
            phi_rate,
            theta_rate,
            psi_rate,
        };
        self.last_out
    }
}

/// Roll and pitch \[rad\] that make `accel` (specific force, FRD) point along −z, i.e. the
/// attitude that explains the reading as gravity alone. `None` for a near-zero reading.
pub fn accel_tilt(f: [f64; 3]) -> Option<(f64, f64)> {
    let yz = (f[1] * f[1] + f[2] * f[2]).sqrt();
    if yz + f[0].abs() < 1e-3 {
        return None;
    }
    Some(((-f[1]).atan2(-f[2]), f[0].atan2(yz)))
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;
    const DT: f64 = 0.001;

    fn gravity_reading(phi: f64, theta: f64) -> [f64; 3] {
        [
            G * theta.sin(),
            -G * phi.sin() * theta.cos(),
            -G * phi.cos() * theta.cos(),
        ]
    }

    fn sample(k: u64, gyro: [f64; 3], accel: [f64; 3]) -> (ImuSample, Duration) {
        let at = Duration::from_millis(k);
        (
            ImuSample {
                at,
                gyro,
                accel,
                exact_attitude: None,
            },
            at,
        )
    }

    #[test]
    fn tilt_from_gravity_is_exact() {
        let (phi, theta) = accel_tilt(gravity_reading(0.3, -0.2)).expect("non-zero");
        assert!((phi - 0.3).abs() < 1e-12 && (theta + 0.2).abs() < 1e-12);
        assert_eq!(accel_tilt([0.0; 3]), None);
    }

    #[test]
    fn first_sample_initialises_tilt_from_gravity() {
        let mut f = ComplementaryFilter::new(0.5, 2.0, G);
        let a = f.step([0.0; 3], gravity_reading(0.2, -0.1), DT);
        assert!(
            (a.phi - 0.2).abs() < 1e-12 && (a.theta + 0.1).abs() < 1e-12,
            "{a:?}"
        );
        assert_eq!(a.psi, 0.0);
    }

    #[test]
    fn converges_to_accel_tilt_and_rejects_gyro_bias() {
        let mut f = ComplementaryFilter::new(0.5, 2.0, G);
        // Start level, vehicle actually at φ = 0.2; gyro has a 0.01 rad/s bias on p.
        let _ = f.step([0.0; 3], gravity_reading(0.0, 0.0), DT);
        let mut est = AttitudeState::default();
        for _ in 0..5000 {
            est = f.step([0.01, 0.0, 0.0], gravity_reading(0.2, 0.0), DT);
        }
        // Steady-state error of a complementary filter with bias b is b·tau = 0.005 rad.
        assert!((est.phi - 0.2 - 0.005).abs() < 1e-3, "phi {}", est.phi);
        assert!(est.theta.abs() < 1e-6);
    }

    #[test]
    fn trusts_the_accelerometer_on_the_ground_and_the_gyro_in_flight() {
        // The same 0.3 rad error, 100 ms of level readings: α = τ/(τ + dt) per step.
        let settle = |flying: bool| {
            let mut f = ComplementaryFilter::new(10.0, 2.0, G).with_ground_tau(0.5);
            f.set_flying(flying);
            f.reset_to([0.3, 0.0, 0.0]);
            (0..100)
                .map(|_| f.step([0.0; 3], gravity_reading(0.0, 0.0), DT))
                .last()
                .expect("stepped")
                .phi
        };
        let ground: f64 = 0.5 / (0.5 + DT);
        let air: f64 = 10.0 / (10.0 + DT);
        assert!((settle(false) - 0.3 * ground.powi(100)).abs() < 1e-12);
        assert!((settle(true) - 0.3 * air.powi(100)).abs() < 1e-12);
        // 82 % of the error left on the ground, 99 % in flight.
        assert!(settle(false) < 0.25 && settle(true) > 0.297);
    }

    #[test]
    fn reusing_the_last_steps_trigonometry_changes_no_bit() {
        // The same samples through a filter that reuses the sines and cosines of its last
        // estimate and one made to recompute them every step (the cache holds other angles).
        let mut cached = ComplementaryFilter::new(0.5, 2.0, G);
        let mut fresh = cached;
        for k in 0..3000 {
            let t = k as f64 * DT;
            let gyro = [0.3 * (3.0 * t).sin(), -0.2 * (2.0 * t).cos(), 0.1];
            let accel = gravity_reading(0.2 * (3.0 * t).cos(), 0.1 * (5.0 * t).sin());
            fresh.trig = EulerTrig::new(f64::NAN, f64::NAN);
            let (a, b) = (cached.step(gyro, accel, DT), fresh.step(gyro, accel, DT));
            let bits = |s: &AttitudeState| {
                [s.phi, s.theta, s.psi, s.phi_rate, s.theta_rate, s.psi_rate].map(f64::to_bits)
            };
            assert_eq!(bits(&a), bits(&b), "step {k}");
        }
    }

    #[test]
    fn converges_geometrically_from_a_wrong_start() {
        let mut f = ComplementaryFilter::new(0.5, 2.0, G);
        f.reset_to([0.3, -0.2, 0.0]);
        let mut est = AttitudeState::default();
        // 5 τ at rest, level: each step keeps α = τ/(τ + dt) of the error.
        for k in 1..=2500 {
            let (s, now) = sample(k, [0.0; 3], gravity_reading(0.0, 0.0));
            if k == 1 {
                // The first update only sets the clock (dt = 0).
                let _ = f.update(&s, now);
                continue;
            }
            est = f.update(&s, now);
        }
        let alpha: f64 = 0.5 / (0.5 + DT);
        let left = alpha.powi(2499);
        assert!((est.phi - 0.3 * left).abs() < 1e-12, "phi {}", est.phi);
        assert!(
            (est.theta + 0.2 * left).abs() < 1e-12,
            "theta {}",
            est.theta
        );
        // e^-5 of the start: 2.0 mrad of 0.3 rad left.
        assert!((est.phi - 0.002).abs() < 5e-5, "phi {}", est.phi);
    }

    #[test]
    fn tracks_a_constant_roll_rate_with_consistent_gravity() {
        let mut f = ComplementaryFilter::new(0.5, 2.0, G);
        let p = 0.5;
        let mut est = AttitudeState::default();
        for k in 0..=1000u64 {
            let phi = p * k as f64 * DT;
            let (s, now) = sample(k, [p, 0.0, 0.0], gravity_reading(phi, 0.0));
            est = f.update(&s, now);
        }
        // Gyro and accelerometer agree: the estimate is the true 0.5 rad after 1 s.
        assert!((est.phi - 0.5).abs() < 1e-9, "phi {}", est.phi);
        assert!(est.theta.abs() < 1e-12 && est.psi.abs() < 1e-12);
        assert!((est.phi_rate - p).abs() < 1e-12);
    }

    #[test]
    fn tracks_a_constant_yaw_rate_and_wraps_psi() {
        let mut f = ComplementaryFilter::new(0.5, 2.0, G);
        let mut est = AttitudeState::default();
        for k in 0..=4000u64 {
            let (s, now) = sample(k, [0.0, 0.0, 1.0], gravity_reading(0.0, 0.0));
            est = f.update(&s, now);
        }
        // 4 rad of yaw in 4 s, wrapped into (−π, π].
        let want = 4.0 - core::f64::consts::TAU;
        assert!((est.psi - want).abs() < 1e-9, "psi {}", est.psi);
        assert_eq!((est.phi, est.theta), (0.0, 0.0));
        assert_eq!(est.psi_rate, 1.0);
    }

    #[test]
    fn follows_fast_rotation_from_gyro_when_accel_is_rejected() {
        let mut f = ComplementaryFilter::new(1.0, 0.5, G);
        let _ = f.step([0.0; 3], gravity_reading(0.0, 0.0), DT);
        // 1 rad/s roll for 0.1 s with a (strong-manoeuvre) accel reading that is rejected.
        for _ in 0..100 {
            let _ = f.step([1.0, 0.0, 0.0], [0.0, 0.0, -20.0], DT);
        }
        let e = f.step([0.0; 3], [0.0, 0.0, -20.0], 0.0);
        assert!((e.phi - 0.1).abs() < 1e-12, "phi {}", e.phi);
    }

    #[test]
    fn is_deterministic_and_ignores_non_finite_samples() {
        let run = || {
            let mut f = ComplementaryFilter::new(0.5, 2.0, G);
            (0..2000u64)
                .map(|k| {
                    let t = k as f64 * DT;
                    let gyro = [0.3 * (3.0 * t).sin(), 0.2 * (2.0 * t).cos(), 0.1];
                    let accel = gravity_reading(0.1 * (3.0 * t).cos(), 0.05 * t.sin());
                    let (s, now) = sample(k, gyro, accel);
                    f.update(&s, now)
                })
                .collect::<Vec<_>>()
        };
        let a = run();
        assert_eq!(a, run(), "same inputs, bit-identical outputs");

        let mut f = ComplementaryFilter::new(0.5, 2.0, G);
        let good = f.step([0.1, 0.0, 0.0], gravity_reading(0.1, 0.0), DT);
        assert_eq!(f.step([f64::NAN, 0.0, 0.0], [0.0, 0.0, -G], DT), good);
        assert_eq!(f.step([0.0; 3], [0.0, f64::INFINITY, -G], DT), good);
        assert!(
            f.step([0.0; 3], gravity_reading(0.1, 0.0), DT)
                .phi
                .is_finite()
        );
    }

    #[test]
    fn a_long_gap_is_integrated_as_at_most_max_step() {
        let mut f = ComplementaryFilter::new(0.5, 0.5, G);
        let _ = f.step([0.0; 3], gravity_reading(0.0, 0.0), 0.0);
        let e = f.step([1.0, 0.0, 0.0], [0.0, 0.0, -20.0], 3.0);
        assert!((e.phi - MAX_STEP_S).abs() < 1e-12, "phi {}", e.phi);
    }
}
