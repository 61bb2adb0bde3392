//! Complementary attitude filter: gyro integration for the fast part, accelerometer tilt for the
//! slow part. Sans-IO, allocation-free, `dt` passed in.
//!
//! Why this and not an EKF: the air law needs φ, θ and their rates at 1 kHz; the gyro gives the
//! rates directly and the accelerometer removes the gyro's drift on a time scale of `tau` \[s\].
//! ψ has no absolute reference onboard (no magnetometer in the paper's set-up; the ground closes
//! yaw from motion capture through τ̃ψ), so ψ is gyro-only and drifts slowly.

/// Standard gravity [m/s²].
const G: f64 = 9.81;

/// Filter state: Euler angles φ, θ, ψ \[rad\] (ZYX, NED/FRD).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComplementaryFilter {
    /// Crossover time constant \[s\]: below 1/tau the accelerometer wins, above it the gyro.
    pub tau: f64,
    /// Accelerometer corrections are skipped when |‖f‖ − g| exceeds this [m/s²]: during strong
    /// manoeuvres the specific force is not gravity and would tilt the estimate.
    pub accel_reject: f64,
    euler: [f64; 3],
    initialised: bool,
}

/// One filter output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerEstimate {
    /// φ, θ, ψ \[rad\].
    pub euler: [f64; 3],
    /// φ̇, θ̇, ψ̇ [rad/s] from the gyro through the Euler kinematics.
    pub euler_rates: [f64; 3],
}

impl ComplementaryFilter {
    /// New filter; the first `update` initialises φ, θ from the accelerometer.
    pub fn new(tau: f64, accel_reject: f64) -> Self {
        Self {
            tau,
            accel_reject,
            euler: [0.0; 3],
            initialised: false,
        }
    }

    /// Advances by `dt` \[s\] with body rates `gyro` (p, q, r) [rad/s] and specific force `accel`
    /// [m/s²], both FRD.
    pub fn update(&mut self, gyro: [f64; 3], accel: [f64; 3], dt: f64) -> EulerEstimate {
        let tilt = accel_tilt(accel);
        if !self.initialised {
            if let Some((phi, theta)) = tilt {
                self.euler[0] = phi;
                self.euler[1] = theta;
            }
            self.initialised = true;
        }
        let rates = euler_rates(self.euler[0], self.euler[1], gyro);
        let dt = dt.clamp(0.0, 0.05);
        let mut predicted = [0.0; 3];
        for (i, p) in predicted.iter_mut().enumerate() {
            *p = self.euler[i] + rates[i] * dt;
        }
        let norm = (accel[0] * accel[0] + accel[1] * accel[1] + accel[2] * accel[2]).sqrt();
        if let Some((phi_a, theta_a)) = tilt.filter(|_| (norm - G).abs() <= self.accel_reject) {
            let alpha = self.tau / (self.tau + dt);
            predicted[0] = alpha * predicted[0] + (1.0 - alpha) * phi_a;
            predicted[1] = alpha * predicted[1] + (1.0 - alpha) * theta_a;
        }
        predicted[2] = wrap_pi(predicted[2]);
        self.euler = predicted;
        EulerEstimate {
            euler: self.euler,
            euler_rates: rates,
        }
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

/// Body rates (p, q, r) → Euler rates (φ̇, θ̇, ψ̇) for ZYX angles; θ is kept off ±90°.
pub fn euler_rates(phi: f64, theta: f64, gyro: [f64; 3]) -> [f64; 3] {
    let (sp, cp) = phi.sin_cos();
    let theta = theta.clamp(-1.55, 1.55);
    let (tt, ct) = (theta.tan(), theta.cos());
    let [p, q, r] = gyro;
    [
        p + sp * tt * q + cp * tt * r,
        cp * q - sp * r,
        (sp * q + cp * r) / ct,
    ]
}

fn wrap_pi(a: f64) -> f64 {
    let two_pi = core::f64::consts::TAU;
    let mut a = a % two_pi;
    if a > core::f64::consts::PI {
        a -= two_pi;
    } else if a < -core::f64::consts::PI {
        a += two_pi;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gravity_reading(phi: f64, theta: f64) -> [f64; 3] {
        [
            G * theta.sin(),
            -G * phi.sin() * theta.cos(),
            -G * phi.cos() * theta.cos(),
        ]
    }

    #[test]
    fn tilt_from_gravity_is_exact() {
        let (phi, theta) = accel_tilt(gravity_reading(0.3, -0.2)).expect("non-zero");
        assert!((phi - 0.3).abs() < 1e-12 && (theta + 0.2).abs() < 1e-12);
        assert_eq!(accel_tilt([0.0; 3]), None);
    }

    #[test]
    fn converges_to_accel_tilt_and_rejects_gyro_bias() {
        let mut f = ComplementaryFilter::new(0.5, 2.0);
        // Start level, vehicle actually at φ = 0.2; gyro has a 0.01 rad/s bias on p.
        let _ = f.update([0.0; 3], gravity_reading(0.0, 0.0), 0.001);
        let mut est = None;
        for _ in 0..5000 {
            est = Some(f.update([0.01, 0.0, 0.0], gravity_reading(0.2, 0.0), 0.001));
        }
        let est = est.expect("ran");
        // Steady-state error of a complementary filter with bias b is b·tau = 0.005 rad.
        assert!(
            (est.euler[0] - 0.2 - 0.005).abs() < 1e-3,
            "phi {}",
            est.euler[0]
        );
        assert!(est.euler[1].abs() < 1e-6);
    }

    #[test]
    fn follows_fast_rotation_from_gyro() {
        let mut f = ComplementaryFilter::new(1.0, 0.5);
        let _ = f.update([0.0; 3], gravity_reading(0.0, 0.0), 0.001);
        // 1 rad/s roll for 0.1 s with a (strong-manoeuvre) accel reading that is rejected.
        for _ in 0..100 {
            let _ = f.update([1.0, 0.0, 0.0], [0.0, 0.0, -20.0], 0.001);
        }
        let e = f.update([0.0; 3], [0.0, 0.0, -20.0], 0.0);
        assert!((e.euler[0] - 0.1).abs() < 1e-3, "phi {}", e.euler[0]);
    }

    #[test]
    fn euler_rates_level_equal_body_rates() {
        assert_eq!(euler_rates(0.0, 0.0, [0.1, 0.2, 0.3]), [0.1, 0.2, 0.3]);
        assert!((wrap_pi(3.5) - (3.5 - core::f64::consts::TAU)).abs() < 1e-12);
    }
}
