//! Feedback linearization: from the new inputs (ũ, τ̃) of model (4) to thrust u and torque τ.
//!
//! The onboard loop uses the simplified form (14) of paper section 4.1: `u = m(g − ũ)/(CθCφ)`,
//! `τ = J τ̃`. The full form (3) is kept for reference and tests.
//!
//! Guard: `1/(CθCφ)` grows without bound as the tilt approaches π/2. The product is floored at
//! [`MIN_COS_PRODUCT`] = 0.25 (its value with θ = φ = π/3, the tilt limit of the ground law), so the
//! thrust is never more than 4 m(g − ũ); beyond that attitude the law is outside Assumption 1 anyway
//! and a bounded thrust is safer than a huge one. Thrust is also floored at 0 (ũ > g would ask the
//! rotors to pull down).

use nalgebra::{Matrix3, Vector3};

use crate::estimator::EulerTrig;
use crate::vehicle::VehicleParams;

/// Smallest CθCφ used in (14) \[-\] (see module docs).
pub const MIN_COS_PRODUCT: f64 = 0.25;

/// Mass, gravity and inertia needed by (3) and (14).
#[derive(Debug, Clone, Copy)]
pub struct Linearization {
    mass_kg: f64,
    gravity: f64,
    inertia: Vector3<f64>,
}

/// W of paper section 2 (Ω = W η̇), with η = [φ θ ψ].
pub fn w_matrix(phi: f64, theta: f64) -> Matrix3<f64> {
    let (sp, cp) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    Matrix3::new(1.0, 0.0, -st, 0.0, cp, ct * sp, 0.0, -sp, ct * cp)
}

/// Ẇ for angles (φ, θ) and their rates (φ̇, θ̇).
pub fn w_dot(phi: f64, theta: f64, phi_rate: f64, theta_rate: f64) -> Matrix3<f64> {
    let (sp, cp) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    Matrix3::new(
        0.0,
        0.0,
        -ct * theta_rate,
        0.0,
        -sp * phi_rate,
        -st * sp * theta_rate + ct * cp * phi_rate,
        0.0,
        -cp * phi_rate,
        -st * cp * theta_rate - ct * sp * phi_rate,
    )
}

impl Linearization {
    /// From the vehicle's mass, gravity and inertia.
    pub fn new(params: &VehicleParams) -> Self {
        let j = params.inertia_kgm2;
        Linearization {
            mass_kg: params.mass_kg,
            gravity: params.gravity,
            inertia: Vector3::new(j[0], j[1], j[2]),
        }
    }

    /// Total thrust u \[N\] of (14) for ũ [m/s²] at pitch θ and roll φ \[rad\] (guarded, ≥ 0).
    pub fn thrust(&self, u_tilde: f64, theta: f64, phi: f64) -> f64 {
        self.thrust_with(u_tilde, &EulerTrig::new(phi, theta))
    }

    /// [`Self::thrust`] from the sines and cosines of the attitude's φ, θ (θ not clamped: bit
    /// for bit the same).
    pub fn thrust_with(&self, u_tilde: f64, trig: &EulerTrig) -> f64 {
        let ((_, cos_phi), (_, cos_theta)) = trig.tilt_sin_cos();
        let cc = (cos_theta * cos_phi).max(MIN_COS_PRODUCT);
        (self.mass_kg * (self.gravity - u_tilde) / cc).max(0.0)
    }

    /// Body torque τ = J τ̃ \[N·m\] of (14); `tau_tilde` = [τ̃φ, τ̃θ, τ̃ψ] [rad/s²].
    pub fn torque(&self, tau_tilde: Vector3<f64>) -> Vector3<f64> {
        self.inertia.component_mul(&tau_tilde)
    }

    /// The simplified linearization (14): (u \[N\], τ \[N·m\]).
    pub fn simplified(
        &self,
        u_tilde: f64,
        tau_tilde: Vector3<f64>,
        theta: f64,
        phi: f64,
    ) -> (f64, Vector3<f64>) {
        (self.thrust(u_tilde, theta, phi), self.torque(tau_tilde))
    }

    /// [`Self::simplified`] at the attitude whose φ, θ sines and cosines `trig` holds.
    pub fn simplified_with(
        &self,
        u_tilde: f64,
        tau_tilde: Vector3<f64>,
        trig: &EulerTrig,
    ) -> (f64, Vector3<f64>) {
        (self.thrust_with(u_tilde, trig), self.torque(tau_tilde))
    }

    /// The full torque of (3): `τ = −JWη̇ × Wη̇ + JẆη̇ + JWτ̃` with η = [φ θ ψ], η̇ its rate,
    /// τ̃ = [τ̃φ τ̃θ τ̃ψ]. With this τ the rotational dynamics of (1) become η̈ = τ̃.
    pub fn full_torque(
        &self,
        eta: Vector3<f64>,
        eta_rate: Vector3<f64>,
        tau_tilde: Vector3<f64>,
    ) -> Vector3<f64> {
        let j = Matrix3::from_diagonal(&self.inertia);
        let w = w_matrix(eta.x, eta.y);
        let wd = w_dot(eta.x, eta.y, eta_rate.x, eta_rate.y);
        let omega = w * eta_rate;
        -(j * omega).cross(&omega) + j * wd * eta_rate + j * w * tau_tilde
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_thrust_is_weight() {
        let p = VehicleParams::paper();
        let l = Linearization::new(&p);
        assert!((l.thrust(0.0, 0.0, 0.0) - p.mass_kg * p.gravity).abs() < 1e-12);
        // Tilted: more thrust to keep the same vertical acceleration.
        let t = l.thrust(0.0, 0.3, 0.2);
        assert!((t - p.mass_kg * p.gravity / (0.3f64.cos() * 0.2f64.cos())).abs() < 1e-12);
        // ũ = −1 m/s² (accelerate up) needs m(g + 1).
        assert!((l.thrust(-1.0, 0.0, 0.0) - p.mass_kg * (p.gravity + 1.0)).abs() < 1e-12);
    }

    #[test]
    fn guard_bounds_thrust() {
        let p = VehicleParams::paper();
        let l = Linearization::new(&p);
        let w = p.mass_kg * p.gravity;
        assert!((l.thrust(0.0, 1.5, 1.5) - w / MIN_COS_PRODUCT).abs() < 1e-12);
        assert!((l.thrust(0.0, 3.0, 0.0) - w / MIN_COS_PRODUCT).abs() < 1e-12);
        assert_eq!(l.thrust(p.gravity + 1.0, 0.0, 0.0), 0.0);
    }

    #[test]
    fn torque_is_inertia_times_tau_tilde() {
        let p = VehicleParams::paper();
        let l = Linearization::new(&p);
        let t = l.torque(Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(t, Vector3::new(3.605e-3, 2.0 * 3.721e-3, 3.0 * 7.031e-3));
    }

    #[test]
    fn full_form_linearizes_the_rotational_dynamics() {
        // J Ω̇ = JΩ×Ω + τ with Ω = Wη̇ and Ω̇ = Ẇη̇ + Wη̈: substituting τ of (3) must give η̈ = τ̃.
        let p = VehicleParams::paper();
        let l = Linearization::new(&p);
        let j = Matrix3::from_diagonal(&Vector3::from(p.inertia_kgm2));
        let eta = Vector3::new(0.4, -0.3, 1.0);
        let eta_rate = Vector3::new(1.5, -2.0, 0.7);
        let tau_tilde = Vector3::new(3.0, -1.0, 0.5);
        let tau = l.full_torque(eta, eta_rate, tau_tilde);
        let w = w_matrix(eta.x, eta.y);
        let wd = w_dot(eta.x, eta.y, eta_rate.x, eta_rate.y);
        let omega = w * eta_rate;
        let omega_dot = j.try_inverse().expect("J invertible") * ((j * omega).cross(&omega) + tau);
        let eta_acc =
            w.try_inverse().expect("W invertible away from θ = ±π/2") * (omega_dot - wd * eta_rate);
        assert!((eta_acc - tau_tilde).norm() < 1e-9, "{eta_acc:?}");
        // At rest and level, (3) reduces to (14).
        let t0 = l.full_torque(Vector3::zeros(), Vector3::zeros(), tau_tilde);
        assert!((t0 - l.torque(tau_tilde)).norm() < 1e-15);
    }

    #[test]
    fn w_dot_matches_finite_difference() {
        let (phi, theta, dphi, dtheta) = (0.3, -0.2, 1.1, 0.7);
        let h = 1e-6;
        let fd = (w_matrix(phi + dphi * h, theta + dtheta * h)
            - w_matrix(phi - dphi * h, theta - dtheta * h))
            / (2.0 * h);
        assert!((fd - w_dot(phi, theta, dphi, dtheta)).norm() < 1e-8);
    }
}
