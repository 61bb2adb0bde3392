//! Ground side of the control law (9): the first four lines, giving θd, φd, their rates, ũ and τ̃ψ.
//!
//! ```text
//! e1 = x1d − x1            v1 = ẋ1d + A11 tanh(A12 e1)      e2 = v1 − x2
//! u1 = v̇1 + A21 tanh(A22 e2) + β1                         β̇1 = K1 e2
//! e3 = x3d − x3            v3 = ẋ3d + A31 tanh(A32 e3)      e4 = v3 − x4
//! v4 = G⁻¹ (v̇3 + A41 tanh(A42 e4) + β2)                  β̇2 = K2 e4
//! G = (ũ − g) [[Cψ, Sψ], [Sψ, −Cψ]]   θd = atan(v4x),   φd = atan(v4y / √(1 + v4x²))
//! ```
//!
//! Derivatives. v̇1 and v̇3 use the measured velocities (ė1 = ẋ1d − x2 is exact). The desired-angle
//! rates θ̇d, φ̇d are obtained by the chain rule, never by differencing θd. They need v̈1, v̈3, ė2, ė4,
//! which contain the unmeasured accelerations ẋ2, ẋ4; those are replaced by their closed-loop model
//! values ẋ2 ≈ u1 − β1 and ẋ4 ≈ G v4 − β2 (i.e. the perturbation is taken as its estimate β), so
//! ė2 ≈ −A21 tanh(A22 e2) and ė4 ≈ −A41 tanh(A42 e4); β̇ = K e is exact. The approximation is exact
//! when β has converged to δ and the attitude follows x5d.
//!
//! The yaw error e_ψ is wrapped into (−π, π] so that a heading measured across ±π does not command a
//! full turn.

use nalgebra::{Matrix2, Vector2, Vector3};

use crate::gains::{DesiredRates, GroundGains};
use crate::trajectory::RefSample;

/// Pose and velocity of the vehicle as the control law sees it (filtered, predicted to now).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseEstimate {
    /// Position x, y, z \[m\], NED (z down).
    pub pos: Vector3<f64>,
    /// Velocity ẋ, ẏ, ż [m/s], NED.
    pub vel: Vector3<f64>,
    /// Acceleration ẍ, ÿ, z̈ [m/s²], NED (the pose filter's estimate; used by
    /// [`DesiredRates::Measured`](crate::gains::DesiredRates::Measured)).
    pub acc: Vector3<f64>,
    /// Yaw ψ \[rad\].
    pub psi: f64,
    /// Yaw rate ψ̇ [rad/s] (Euler-angle rate).
    pub psi_rate: f64,
    /// Yaw acceleration ψ̈ [rad/s²].
    pub psi_acc: f64,
}

/// Everything one step of the ground law produces (outputs for the vehicle plus internals for logs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GroundOutput {
    /// Desired pitch θd \[rad\] (after the tilt limit).
    pub theta_d: f64,
    /// Desired roll φd \[rad\] (after the tilt limit).
    pub phi_d: f64,
    /// Desired pitch rate θ̇d [rad/s] (0 while θd is clipped).
    pub theta_rate_d: f64,
    /// Desired roll rate φ̇d [rad/s] (0 while φd is clipped).
    pub phi_rate_d: f64,
    /// ũ [m/s²]: desired vertical acceleration of model (4), NED (after the Remark-2 clamp).
    pub u_tilde: f64,
    /// τ̃ψ [rad/s²]: desired yaw acceleration of model (4), within ±`tau_psi_max`.
    pub tau_psi_tilde: f64,
    /// β1 = [β1z, β1ψ] [m/s², rad/s²] used in this step (before this step's integration).
    pub beta1: [f64; 2],
    /// β2 = [β2x, β2y] [m/s²] used in this step.
    pub beta2: [f64; 2],
    /// e1 = x1d − x1 = [ez, eψ] [m, rad].
    pub e1: [f64; 2],
    /// e2 = v1 − x2 [m/s, rad/s].
    pub e2: [f64; 2],
    /// e3 = x3d − x3 = [ex, ey] \[m\].
    pub e3: [f64; 2],
    /// e4 = v3 − x4 [m/s].
    pub e4: [f64; 2],
    /// θd or φd hit the tilt limit.
    pub tilt_limited: bool,
    /// ũ was clamped into [u_tilde_min, u_tilde_max].
    pub thrust_limited: bool,
}

impl GroundOutput {
    /// The six fields the vehicle needs, as sent on the wire (paper Fig. 17, 12 bytes).
    pub fn to_setpoint(&self) -> protocol::Setpoint {
        protocol::Setpoint {
            theta_d: self.theta_d as f32,
            phi_d: self.phi_d as f32,
            theta_rate_d: self.theta_rate_d as f32,
            phi_rate_d: self.phi_rate_d as f32,
            u_tilde: self.u_tilde as f32,
            tau_psi_tilde: self.tau_psi_tilde as f32,
        }
    }
}

use common::angle::wrap_pi;

/// Bounded correction `h(e) = A1 tanh(A2 e)` per component, with `h'` and `h''` (w.r.t. e).
#[derive(Debug, Clone, Copy)]
struct Bounded {
    h: Vector2<f64>,
    dh: Vector2<f64>,
    ddh: Vector2<f64>,
}

fn bounded(a1: [f64; 2], a2: [f64; 2], e: Vector2<f64>) -> Bounded {
    let mut b = Bounded {
        h: Vector2::zeros(),
        dh: Vector2::zeros(),
        ddh: Vector2::zeros(),
    };
    for i in 0..2 {
        let th = (a2[i] * e[i]).tanh();
        let sech2 = 1.0 - th * th;
        b.h[i] = a1[i] * th;
        b.dh[i] = a1[i] * a2[i] * sech2;
        b.ddh[i] = -2.0 * a1[i] * a2[i] * a2[i] * sech2 * th;
    }
    b
}

fn v2(a: [f64; 2]) -> Vector2<f64> {
    Vector2::new(a[0], a[1])
}

/// The ground law's state: the integral (extended) states β1, β2.
#[derive(Debug, Clone)]
pub struct GroundLaw {
    gains: GroundGains,
    beta1: Vector2<f64>,
    beta2: Vector2<f64>,
    integrating: bool,
    /// [`DesiredRates::Differenced`]: θd, φd after the derivative filter \[rad\] (`None` until the
    /// first step).
    angle_filter: Option<[f64; 2]>,
}

impl GroundLaw {
    /// A law with β = 0, integrating.
    pub fn new(gains: GroundGains) -> Self {
        GroundLaw {
            gains,
            beta1: Vector2::zeros(),
            beta2: Vector2::zeros(),
            integrating: true,
            angle_filter: None,
        }
    }

    /// The gains in use.
    pub fn gains(&self) -> &GroundGains {
        &self.gains
    }

    /// Replaces the gains (β kept).
    pub fn set_gains(&mut self, gains: GroundGains) {
        self.gains = gains;
    }

    /// β1 = [β1z, β1ψ] [m/s², rad/s²].
    pub fn beta1(&self) -> [f64; 2] {
        [self.beta1[0], self.beta1[1]]
    }

    /// β2 = [β2x, β2y] [m/s²].
    pub fn beta2(&self) -> [f64; 2] {
        [self.beta2[0], self.beta2[1]]
    }

    /// Sets β to zero.
    pub fn reset(&mut self) {
        self.beta1 = Vector2::zeros();
        self.beta2 = Vector2::zeros();
        self.angle_filter = None;
    }

    /// Freezes (false) or resumes (true) the β integration, e.g. while on the ground or the link is down.
    pub fn set_integrating(&mut self, on: bool) {
        self.integrating = on;
    }

    /// Whether β integrates.
    pub fn is_integrating(&self) -> bool {
        self.integrating
    }

    /// One step: outputs from the estimate and reference, then β += K e · dt (explicit Euler) when
    /// integrating and `dt` \[s\] is positive and finite.
    pub fn update(&mut self, est: &PoseEstimate, r: &RefSample, dt: f64) -> GroundOutput {
        let g = &self.gains;
        let grav = g.gravity_mps2;

        // --- z, ψ channel (x1, x2, u1) ---------------------------------------------------------
        let x1 = Vector2::new(est.pos.z, est.psi);
        let x2 = Vector2::new(est.vel.z, est.psi_rate);
        let x1d = Vector2::new(r.z[0], r.psi[0]);
        let dx1d = Vector2::new(r.z[1], r.psi[1]);
        let ddx1d = Vector2::new(r.z[2], r.psi[2]);
        let d3x1d = Vector2::new(r.z[3], r.psi[3]);
        let mut e1 = x1d - x1;
        e1[1] = wrap_pi(e1[1]);
        let de1 = dx1d - x2;
        let h1 = bounded(g.a11, g.a12, e1);
        let v1 = dx1d + h1.h;
        let e2 = v1 - x2;
        let dv1 = ddx1d + h1.dh.component_mul(&de1);
        let h2 = bounded(g.a21, g.a22, e2);
        let u1 = dv1 + h2.h + self.beta1;
        // ẋ2: the model's u1 − β1 (then ė2 = −h2(e2)), or the pose filter's estimate.
        let (de2, dde1) = match g.desired_rates {
            DesiredRates::Measured => {
                let a2 = Vector2::new(est.acc.z, est.psi_acc);
                (dv1 - a2, ddx1d - a2)
            }
            _ => (-h2.h, -h1.dh.component_mul(&de1) - h2.h),
        };
        let ddv1 =
            d3x1d + h1.ddh.component_mul(&de1).component_mul(&de1) + h1.dh.component_mul(&dde1);
        let dbeta1 = v2(g.k1).component_mul(&e2);
        // β̇ enters the rates only if β will actually move this step.
        let live = if self.integrating { 1.0 } else { 0.0 };
        let du1 = ddv1 + h2.dh.component_mul(&de2) + dbeta1 * live;

        let u_raw = u1[0];
        // max/min rather than clamp: unvalidated gains with crossed bounds must not panic.
        let u_tilde = u_raw.max(g.u_tilde_min).min(g.u_tilde_max);
        let thrust_limited = u_tilde != u_raw || !u_raw.is_finite();
        let u_tilde = if u_tilde.is_finite() { u_tilde } else { 0.0 };
        // A clamped ũ is constant, so its rate is zero.
        let du_tilde = if thrust_limited { 0.0 } else { du1[0] };

        // --- x, y channel (x3, x4, v4) ---------------------------------------------------------
        let x3 = Vector2::new(est.pos.x, est.pos.y);
        let x4 = Vector2::new(est.vel.x, est.vel.y);
        let x3d = Vector2::new(r.x[0], r.y[0]);
        let dx3d = Vector2::new(r.x[1], r.y[1]);
        let ddx3d = Vector2::new(r.x[2], r.y[2]);
        let d3x3d = Vector2::new(r.x[3], r.y[3]);
        let e3 = x3d - x3;
        let de3 = dx3d - x4;
        let h3 = bounded(g.a31, g.a32, e3);
        let v3 = dx3d + h3.h;
        let e4 = v3 - x4;
        let dv3 = ddx3d + h3.dh.component_mul(&de3);
        let h4 = bounded(g.a41, g.a42, e4);
        let w = dv3 + h4.h + self.beta2;
        // ẋ4: the model's G v4 − β2 = w − β2 (then ė4 = −h4(e4)), or the pose filter's estimate.
        let (de4, dde3) = match g.desired_rates {
            DesiredRates::Measured => {
                let a4 = Vector2::new(est.acc.x, est.acc.y);
                (dv3 - a4, ddx3d - a4)
            }
            _ => (-h4.h, -h3.dh.component_mul(&de3) - h4.h),
        };
        let ddv3 =
            d3x3d + h3.ddh.component_mul(&de3).component_mul(&de3) + h3.dh.component_mul(&dde3);
        let dbeta2 = v2(g.k2).component_mul(&e4);
        let dw = ddv3 + h4.dh.component_mul(&de4) + dbeta2 * live;

        // G = (ũ − g) R(ψ) with R = R⁻¹, so v4 = R w / (ũ − g); ũ ≤ u_tilde_max < g keeps it finite.
        let (s, c) = est.psi.sin_cos();
        let rot = Matrix2::new(c, s, s, -c);
        let drot = Matrix2::new(-s, c, c, s) * est.psi_rate;
        let k = 1.0 / (u_tilde - grav);
        let rw = rot * w;
        let v4 = rw * k;
        let dv4 = (drot * w + rot * dw) * k - rw * (du_tilde * k * k);

        // --- x5d(v4) and its rate ----------------------------------------------------------------
        let (a, b) = (v4[0], v4[1]);
        let (da, db) = (dv4[0], dv4[1]);
        let one_a2 = 1.0 + a * a;
        let sq = one_a2.sqrt();
        let theta_d = a.atan();
        let theta_rate_d = da / one_a2;
        let q = b / sq;
        let dq = db / sq - b * a * da / (one_a2 * sq);
        let phi_d = q.atan();
        let mut phi_rate_d = dq / (1.0 + q * q);
        let mut theta_rate_d = theta_rate_d;
        if let DesiredRates::Differenced { tau_s } = g.desired_rates {
            // Dirty derivative of the unclipped angles: x_f follows x with time constant τ, and
            // (x − x_f)/τ is the rate, lagged by τ. Exact-discretised so any dt is stable.
            let f = self.angle_filter.get_or_insert([theta_d, phi_d]);
            theta_rate_d = (theta_d - f[0]) / tau_s;
            phi_rate_d = (phi_d - f[1]) / tau_s;
            if dt.is_finite() && dt > 0.0 {
                let k = 1.0 - (-dt / tau_s).exp();
                f[0] += k * (theta_d - f[0]);
                f[1] += k * (phi_d - f[1]);
            }
            if !(f[0].is_finite() && f[1].is_finite()) {
                self.angle_filter = None;
            }
        }

        let lim = g.tilt_limit_rad;
        let (theta_d, theta_rate_d, t_lim) = clip_angle(theta_d, theta_rate_d, lim);
        let (phi_d, phi_rate_d, p_lim) = clip_angle(phi_d, phi_rate_d, lim);

        let out = GroundOutput {
            theta_d,
            phi_d,
            theta_rate_d,
            phi_rate_d,
            u_tilde,
            tau_psi_tilde: bound_abs(u1[1], g.tau_psi_max),
            beta1: [self.beta1[0], self.beta1[1]],
            beta2: [self.beta2[0], self.beta2[1]],
            e1: [e1[0], e1[1]],
            e2: [e2[0], e2[1]],
            e3: [e3[0], e3[1]],
            e4: [e4[0], e4[1]],
            tilt_limited: t_lim || p_lim,
            thrust_limited,
        };

        if self.integrating && dt.is_finite() && dt > 0.0 {
            let nb1 = self.beta1 + dbeta1 * dt;
            let nb2 = self.beta2 + dbeta2 * dt;
            // A non-finite input must not poison the integrators forever.
            if nb1.iter().chain(nb2.iter()).all(|x| x.is_finite()) {
                self.beta1 = nb1;
                self.beta2 = nb2;
            }
        }
        out
    }
}

/// Limits `v` to ±`lim`. Comparisons, not `clamp`: unvalidated gains must not panic, and a
/// non-finite `v` passes through (the station withholds such a setpoint).
fn bound_abs(v: f64, lim: f64) -> f64 {
    if v > lim {
        lim
    } else if v < -lim {
        -lim
    } else {
        v
    }
}

/// Limits `angle` to ±`lim` \[rad\]; the rate is zeroed while clipped (the clipped value is constant).
fn clip_angle(angle: f64, rate: f64, lim: f64) -> (f64, f64, bool) {
    if angle > lim {
        (lim, 0.0, true)
    } else if angle < -lim {
        (-lim, 0.0, true)
    } else if angle.is_finite() {
        (angle, if rate.is_finite() { rate } else { 0.0 }, false)
    } else {
        (0.0, 0.0, true)
    }
}

#[cfg(test)]
mod tests;
