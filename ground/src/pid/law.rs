//! One step of the ground half of the PID cascade (PX4 `PositionControl` style, NED):
//!
//! ```text
//! v_sp = Kp_pos (p_d − p) + ṗ_d                     (|v_sp,xy| ≤ vel_max_xy, |v_sp,z| ≤ vel_max_z)
//! a_sp = w_ff p̈_d + Kp_vel (v_sp − v) + I − Kd_vel LPF(dv/dt)     İ = Ki_vel (v_sp − v), |I| ≤ I_max
//! ũ = a_sp,z                                          (clamped into [u_tilde_min, u_tilde_max])
//! [θd, φd] = x5d(a_sp,xy, ũ, ψ)                       (the tilt map of model (4), as in the paper)
//! r_sp = Kp_ψ wrap(ψ_d − ψ) + ψ̇_d,  τ̃ψ = w_ff ψ̈_d + Kp_r (r_sp − ψ̇) + I_ψ    İ_ψ = Ki_r (r_sp − ψ̇)
//! ```
//!
//! The tilt map is the same kinematic inversion the backstepping law uses (G = (ũ − g) R(ψ),
//! θd = atan(v4x), φd = atan(v4y/√(1+v4x²)) with v4 = G⁻¹ a_sp,xy): PX4 computes its attitude from the
//! thrust vector a_sp − g the same way, so the two controllers differ in the feedback laws only.
//!
//! The frame's rate fields: θ̇d, φ̇d are the rates of that map when a_sp moves with the reference's
//! jerk alone (ȧ_sp ≈ w_ff p⃛_d; the feedback part's rate is not differentiated), scaled by
//! `tilt_rate_ff`. The integrators are PX4's disturbance estimates: with model (5),
//! p̈ = a_sp − δ, so I → δ in steady state and is reported in the backstepping law's β1/β2 slots
//! (same units, same sign), which is what "β vs δ" compares for this controller.
//!
//! Anti-windup: each integrator is bounded, z stops integrating while ũ is clamped, x and y while the
//! tilt is clipped (PX4 freezes or limits the same way).

use nalgebra::{Matrix2, Vector2, Vector3};

use common::angle::wrap_pi;

use crate::law::{GroundOutput, PoseEstimate};
use crate::pid::gains::PidGroundGains;
use crate::trajectory::RefSample;

/// State of the cascade: the velocity and yaw-rate integrators and the D-term filter.
#[derive(Debug, Clone)]
pub struct PidGroundLaw {
    gains: PidGroundGains,
    /// Velocity integrator [m/s²], `[x, y, z]`.
    vel_int: Vector3<f64>,
    /// Yaw-rate integrator [rad/s²].
    yaw_int: f64,
    /// Low-passed measured acceleration [m/s²] for the D term.
    acc_filt: Vector3<f64>,
    /// Velocity of the previous step [m/s] (`None` after a reset).
    prev_vel: Option<Vector3<f64>>,
    integrating: bool,
}

impl PidGroundLaw {
    /// Integrators at zero, integrating.
    pub fn new(gains: PidGroundGains) -> Self {
        PidGroundLaw {
            gains,
            vel_int: Vector3::zeros(),
            yaw_int: 0.0,
            acc_filt: Vector3::zeros(),
            prev_vel: None,
            integrating: true,
        }
    }

    /// The gains in use.
    pub fn gains(&self) -> &PidGroundGains {
        &self.gains
    }

    /// The velocity integrator [m/s²], `[x, y, z]`.
    pub fn velocity_integral(&self) -> [f64; 3] {
        [self.vel_int.x, self.vel_int.y, self.vel_int.z]
    }

    /// Integrators and filter to zero.
    pub fn reset(&mut self) {
        self.vel_int = Vector3::zeros();
        self.yaw_int = 0.0;
        self.acc_filt = Vector3::zeros();
        self.prev_vel = None;
    }

    /// Freezes (false) or resumes (true) the integrators (on the ground, link down).
    pub fn set_integrating(&mut self, on: bool) {
        self.integrating = on;
    }

    /// Whether the integrators run.
    pub fn is_integrating(&self) -> bool {
        self.integrating
    }

    /// One step with the estimate, the reference and the time since the last step `dt` \[s\]; the
    /// integrators and the D filter advance (explicit Euler) after the outputs are computed, when `dt`
    /// is positive and finite.
    pub fn update(&mut self, est: &PoseEstimate, r: &RefSample, dt: f64) -> GroundOutput {
        let g = self.gains;
        let step_ok = dt.is_finite() && dt > 0.0;
        let pos_d = Vector3::new(r.x[0], r.y[0], r.z[0]);
        let vel_d = Vector3::new(r.x[1], r.y[1], r.z[1]);
        let acc_d = Vector3::new(r.x[2], r.y[2], r.z[2]);
        let jerk_d = Vector3::new(r.x[3], r.y[3], r.z[3]);

        // Position P → velocity setpoint, limited like PX4's (horizontal norm, vertical).
        let e_p = pos_d - est.pos;
        let mut v_sp = v3(g.pos_p).component_mul(&e_p) + vel_d;
        let xy = v_sp.xy().norm();
        if xy > g.vel_max_xy {
            let s = g.vel_max_xy / xy;
            v_sp.x *= s;
            v_sp.y *= s;
        }
        v_sp.z = v_sp.z.clamp(-g.vel_max_z, g.vel_max_z);

        // Velocity PID with acceleration feed-forward; D on the measurement, low-passed.
        let e_v = v_sp - est.vel;
        let a_sp = acc_d * g.acc_ff + v3(g.vel_p).component_mul(&e_v) + self.vel_int
            - v3(g.vel_d).component_mul(&self.acc_filt);

        // Thrust: ũ is the vertical acceleration of model (4).
        let u_raw = a_sp.z;
        let u_clamped = u_raw.max(g.u_tilde_min).min(g.u_tilde_max);
        let thrust_limited = u_clamped != u_raw || !u_raw.is_finite();
        let u_tilde = if u_clamped.is_finite() {
            u_clamped
        } else {
            0.0
        };

        // Tilt: v4 = G⁻¹ w with G = (ũ − g) R(ψ), R = R⁻¹ (as in the backstepping law).
        let w = Vector2::new(a_sp.x, a_sp.y);
        let (s, c) = est.psi.sin_cos();
        let rot = Matrix2::new(c, s, s, -c);
        let drot = Matrix2::new(-s, c, c, s) * est.psi_rate;
        let k = 1.0 / (u_tilde - g.gravity_mps2);
        let rw = rot * w;
        let v4 = rw * k;
        // Feed-forward rates: ȧ_sp ≈ w_ff p⃛_d.
        let ff = g.tilt_rate_ff;
        let dw = Vector2::new(jerk_d.x, jerk_d.y) * (g.acc_ff * ff);
        let du = if thrust_limited {
            0.0
        } else {
            jerk_d.z * g.acc_ff * ff
        };
        let dv4 = (drot * w * ff + rot * dw) * k - rw * (du * k * k);
        let (a, b) = (v4[0], v4[1]);
        let (da, db) = (dv4[0], dv4[1]);
        let one_a2 = 1.0 + a * a;
        let sq = one_a2.sqrt();
        let q = b / sq;
        let dq = db / sq - b * a * da / (one_a2 * sq);
        let (theta_d, theta_rate_d, t_lim) = clip_angle(a.atan(), da / one_a2, g.tilt_limit_rad);
        let (phi_d, phi_rate_d, p_lim) = clip_angle(q.atan(), dq / (1.0 + q * q), g.tilt_limit_rad);
        let tilt_limited = t_lim || p_lim;

        // Yaw: P on the angle → PI on the rate, with the reference's rate and acceleration fed forward.
        let e_psi = wrap_pi(r.psi[0] - est.psi);
        let r_sp = g.yaw_p * e_psi + r.psi[1];
        let e_r = r_sp - est.psi_rate;
        let tau_raw = r.psi[2] * g.acc_ff + g.yaw_rate_p * e_r + self.yaw_int;
        let tau_psi = if tau_raw.is_finite() {
            tau_raw.clamp(-g.yaw_acc_max, g.yaw_acc_max)
        } else {
            0.0
        };

        let out = GroundOutput {
            theta_d,
            phi_d,
            theta_rate_d,
            phi_rate_d,
            u_tilde,
            tau_psi_tilde: tau_psi,
            beta1: [self.vel_int.z, self.yaw_int],
            beta2: [self.vel_int.x, self.vel_int.y],
            e1: [e_p.z, e_psi],
            e2: [e_v.z, e_r],
            e3: [e_p.x, e_p.y],
            e4: [e_v.x, e_v.y],
            tilt_limited,
            thrust_limited,
        };

        if step_ok {
            // D filter: first-order low-pass of the differentiated measured velocity.
            if let Some(prev) = self.prev_vel {
                let acc = (est.vel - prev) / dt;
                let tau = 1.0 / (core::f64::consts::TAU * g.vel_d_cutoff_hz);
                let next = self.acc_filt + (acc - self.acc_filt) * (dt / (dt + tau));
                if next.iter().all(|x| x.is_finite()) {
                    self.acc_filt = next;
                }
            }
            if est.vel.iter().all(|x| x.is_finite()) {
                self.prev_vel = Some(est.vel);
            }
        }
        if self.integrating && step_ok {
            let frozen = [tilt_limited, tilt_limited, thrust_limited];
            for i in 0..3 {
                let lim = g.vel_i_limit[i];
                let next = self.vel_int[i] + g.vel_i[i] * e_v[i] * dt;
                if !frozen[i] && next.is_finite() {
                    self.vel_int[i] = next.clamp(-lim, lim);
                }
            }
            let next = self.yaw_int + g.yaw_rate_i * e_r * dt;
            if next.is_finite() {
                self.yaw_int = next.clamp(-g.yaw_rate_i_limit, g.yaw_rate_i_limit);
            }
        }
        out
    }
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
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
