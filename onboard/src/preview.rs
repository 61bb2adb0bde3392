//! Flying the uploaded reference through a gap in the setpoints (docs/failsafe.md, "Preview").
//! Pure: the reference, the last frame, the mission times and the yaw are passed in.
//!
//! Once the last frame is older than `failsafe.preview_after_s`, the vehicle flies that frame
//! moved by the reference's change since, in acceleration. The frame's θd, φd, ũ are inverted
//! through the ground law's map (ground/src/law.rs: v4 = R(ψ) w / (ũ − g), θd = atan v4x,
//! φd = atan(v4y / √(1 + v4x²))) to the world acceleration it commanded, a_cmd;
//! a(t) = a_ref(t) + c(t) is mapped back to θd, φd, ũ; the rates come from the reference's jerk
//! through the map's chain rule (ψ̇ taken as 0), θ̈d, φ̈d from differencing those rates over
//! ±[`ACC_DIFF_S`]. The correction c = a_cmd − a_ref is the ground's correction and β in the
//! frame. Horizontally its steady part (a 1 s low-pass over the frames, [`Correction`]: a
//! disturbance, a thrust mismatch) is held and the rest of the last frame's decays with
//! `failsafe.preview_correction_decay_s` (a frame sent right after a gap carries the ground's
//! answer to the error of that gap, which flown open loop for a second would throw the vehicle
//! the other way); vertically the last frame's is held whole. τ̃ψ stays the hold's (the yaw
//! trim).

use common::preview_ref::PreviewReference;

use crate::law::AttitudeSetpoint;
use crate::setpoint_hold::{HeldSetpoint, SetpointValues};

/// Half-width of the difference that gives θ̈d, φ̈d from the preview's rates \[s\].
pub const ACC_DIFF_S: f64 = 0.005;
/// Bound of that θ̈d, φ̈d [rad/s²], as the hold's own estimate (`DEFAULT_ANGLE_ACC_LIMIT`).
pub const ACC_LIMIT: f64 = 20.0;
/// The ground law's tilt limit \[rad\] (ground `GroundGains::tilt_limit_rad`, π/3): the map
/// clips there as the ground does.
pub const TILT_LIMIT: f64 = protocol::TILT_LIMIT_RAD;
/// ũ bounds relative to g [m/s²], as the ground law's defaults (ground/src/gains.rs:
/// `u_tilde_max = g − 2`, `u_tilde_min = −2 g`).
pub const U_MAX_BELOW_G: f64 = 2.0;
/// See [`U_MAX_BELOW_G`]: `u_tilde_min = −U_MIN_TIMES_G · g`.
pub const U_MIN_TIMES_G: f64 = 2.0;

/// θd, φd, θ̇d, φ̇d of the ground law's map for world acceleration `w` [m/s²] with rate `dw`
/// [m/s³], vertical ũ with rate `du`, at yaw `psi` (ψ̇ = 0), gravity `g` [m/s²].
fn attitude_of(w: [f64; 2], dw: [f64; 2], u: f64, du: f64, psi: f64, g: f64) -> [f64; 4] {
    let (s, c) = psi.sin_cos();
    let k = 1.0 / (u - g);
    let rw = [c * w[0] + s * w[1], s * w[0] - c * w[1]];
    let rdw = [c * dw[0] + s * dw[1], s * dw[0] - c * dw[1]];
    let (a, b) = (rw[0] * k, rw[1] * k);
    let da = rdw[0] * k - rw[0] * du * k * k;
    let db = rdw[1] * k - rw[1] * du * k * k;
    let one_a2 = 1.0 + a * a;
    let sq = one_a2.sqrt();
    let q = b / sq;
    let dq = db / sq - b * a * da / (one_a2 * sq);
    [a.atan(), q.atan(), da / one_a2, dq / (1.0 + q * q)]
}

/// Time constant of the correction's low-pass over the frames \[s\] (as the supervisor's ũ trim).
pub const CORRECTION_TAU_S: f64 = 1.0;

/// The steady part of the ground's correction: a low-pass of c = a_cmd − a_ref(t_frame) over
/// the frames, horizontal [m/s²] and vertical ũ [m/s²].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Correction {
    /// Low-passed [cx, cy, cz]; `None` before the first frame.
    lp: Option<[f64; 3]>,
}

impl Correction {
    /// The correction of the frame `sp` computed for mission time `t` \[s\], at yaw `psi`,
    /// `dt` \[s\] after the previous frame.
    pub fn on_frame(
        &mut self,
        reference: &PreviewReference,
        sp: &SetpointValues,
        t: f64,
        psi: f64,
        gravity: f64,
        dt: f64,
    ) {
        let c = correction_of(reference, sp, t, psi, gravity);
        if c.iter().any(|v| !v.is_finite()) {
            return;
        }
        let k = dt.max(0.0) / (CORRECTION_TAU_S + dt.max(0.0));
        self.lp = Some(match self.lp {
            None => c,
            Some(lp) => [0, 1, 2].map(|i| lp[i] + (c[i] - lp[i]) * k),
        });
    }

    /// The low-passed correction (`None` before the first frame).
    pub fn steady(&self) -> Option<[f64; 3]> {
        self.lp
    }

    /// Forgets it.
    pub fn clear(&mut self) {
        self.lp = None;
    }
}

/// c = a_cmd − a_ref(t) of frame `sp` (horizontal world acceleration and ũ).
fn correction_of(
    reference: &PreviewReference,
    sp: &SetpointValues,
    t: f64,
    psi: f64,
    g: f64,
) -> [f64; 3] {
    let w = commanded(sp, psi, g);
    let r = reference.sample(t);
    [w[0] - r[0][2], w[1] - r[1][2], sp.u_tilde - r[2][2]]
}

/// The world acceleration [ẍ, ÿ] [m/s²] the frame `sp` commanded at yaw `psi`, gravity `g`.
fn commanded(sp: &SetpointValues, psi: f64, g: f64) -> [f64; 2] {
    let v4x = sp.theta_d.tan();
    let v4y = sp.phi_d.tan() * (1.0 + v4x * v4x).sqrt();
    let m = sp.u_tilde - g;
    let (s, c) = psi.sin_cos();
    // R(ψ) is its own inverse.
    let (gx, gy) = (m * v4x, m * v4y);
    [c * gx + s * gy, s * gx - c * gy]
}

/// The preview of one gap: the last frame's commanded acceleration and its mission time.
#[derive(Debug, Clone, Copy)]
pub struct Gap<'a> {
    /// The uploaded reference.
    pub reference: &'a PreviewReference,
    /// The last frame.
    pub frame: SetpointValues,
    /// Mission time that frame was computed for \[s\].
    pub t_last: f64,
    /// Gravity \[m/s²\].
    pub gravity: f64,
    /// The steady correction ([`Correction::steady`]; `None`: the last frame's is held whole).
    pub steady: Option<[f64; 3]>,
    /// Time constant of the decay of the last frame's correction towards `steady` \[s\].
    pub decay_s: f64,
}

impl Gap<'_> {
    /// θd, φd, θ̇d, φ̇d and ũ at mission time `t` \[s\], yaw `psi` \[rad\].
    fn at(&self, t: f64, psi: f64) -> ([f64; 4], f64) {
        let g = self.gravity;
        let last = correction_of(self.reference, &self.frame, self.t_last, psi, g);
        let k = (-(t - self.t_last).max(0.0) / self.decay_s).exp();
        // Horizontal only: the vertical correction is the last frame's, held whole. Its low-pass
        // still carries the take-off's thrust transient seconds later, and decayed onto it the
        // vehicle climbed 1.5 m in a 3 s outage at 3 s (tests/scenarios/e2e-smoke.toml).
        let c = match self.steady {
            Some(s) => [
                s[0] + (last[0] - s[0]) * k,
                s[1] + (last[1] - s[1]) * k,
                last[2],
            ],
            None => last,
        };
        let r = self.reference.sample(t);
        let w = [r[0][2] + c[0], r[1][2] + c[1]];
        let u_raw = r[2][2] + c[2];
        let u = u_raw.clamp(-U_MIN_TIMES_G * g, g - U_MAX_BELOW_G);
        let du = if u == u_raw { r[2][3] } else { 0.0 };
        (attitude_of(w, [r[0][3], r[1][3]], u, du, psi, g), u)
    }

    /// The setpoint to fly at mission time `t` \[s\] in place of the hold's `held`.
    pub fn setpoint(&self, held: &HeldSetpoint, t: f64, psi: f64) -> HeldSetpoint {
        let (att, u) = self.at(t, psi);
        let (ahead, _) = self.at(t + ACC_DIFF_S, psi);
        let (behind, _) = self.at(t - ACC_DIFF_S, psi);
        let acc =
            |i: usize| ((ahead[i] - behind[i]) / (2.0 * ACC_DIFF_S)).clamp(-ACC_LIMIT, ACC_LIMIT);
        let axis = |angle: f64, rate: f64, acc: f64| {
            if angle.abs() >= TILT_LIMIT || !angle.is_finite() {
                let a = if angle.is_finite() { angle } else { 0.0 };
                (a.clamp(-TILT_LIMIT, TILT_LIMIT), 0.0, 0.0)
            } else {
                (angle, rate, acc)
            }
        };
        let (theta_d, theta_rate_d, theta_acc_d) = axis(att[0], att[2], acc(2));
        let (phi_d, phi_rate_d, phi_acc_d) = axis(att[1], att[3], acc(3));
        HeldSetpoint {
            attitude: AttitudeSetpoint {
                theta_d,
                phi_d,
                theta_rate_d,
                phi_rate_d,
                theta_acc_d,
                phi_acc_d,
            },
            u_tilde: if u.is_finite() { u } else { held.u_tilde },
            ..*held
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::preview_ref::{AxisTree, Node};
    use core::time::Duration;

    const G: f64 = 9.81;

    /// y_d = 0.5 sin(10 t / π), x_d = z_d = 0: paper-15's lateral shape without its gate.
    fn sine_y() -> PreviewReference {
        let y = AxisTree::new(&[Node::Sin {
            amp: 0.5,
            w: 10.0 / core::f64::consts::PI,
            phase: 0.0,
        }])
        .expect("tree");
        PreviewReference {
            axes: [AxisTree::default(), y, AxisTree::default()],
        }
    }

    fn held() -> HeldSetpoint {
        HeldSetpoint {
            attitude: AttitudeSetpoint::default(),
            u_tilde: 0.0,
            tau_psi_tilde: 0.125,
            age: Duration::from_millis(100),
        }
    }

    #[test]
    fn the_map_inverts_the_ground_laws_and_moves_with_the_reference_only() {
        let r = sine_y();
        let frame = SetpointValues {
            theta_d: 0.1,
            phi_d: -0.2,
            theta_rate_d: 0.0,
            phi_rate_d: 0.0,
            u_tilde: 0.3,
            tau_psi_tilde: 0.0,
        };
        for psi in [0.0, 0.7, -2.0] {
            let gap = Gap {
                reference: &r,
                frame,
                t_last: 3.0,
                gravity: G,
                steady: None,
                decay_s: 0.3,
            };
            // At t_last the preview is the frame itself: the map's round trip.
            let s = gap.setpoint(&held(), 3.0, psi);
            assert!((s.attitude.theta_d - 0.1).abs() < 1e-12, "{s:?}");
            assert!((s.attitude.phi_d + 0.2).abs() < 1e-12, "{s:?}");
            assert!((s.u_tilde - 0.3).abs() < 1e-15);
            assert_eq!(s.tau_psi_tilde, 0.125, "τ̃ψ is the hold's");
            // Later, the world acceleration moved by exactly a_ref(t) − a_ref(t_last).
            let t = 3.4;
            let s = gap.setpoint(&held(), t, psi);
            let w = commanded(&frame, psi, G);
            let w_then = commanded(
                &SetpointValues {
                    theta_d: s.attitude.theta_d,
                    phi_d: s.attitude.phi_d,
                    u_tilde: s.u_tilde,
                    ..frame
                },
                psi,
                G,
            );
            let (r0, r1) = (r.sample(3.0), r.sample(t));
            assert!((w_then[0] - w[0]).abs() < 1e-9, "x unchanged");
            assert!((w_then[1] - w[1] - (r1[1][2] - r0[1][2])).abs() < 1e-9);
            // The rates are the derivative of the angles (central difference, 1e-6 s).
            let h = 1e-6;
            let (a, b) = (
                gap.setpoint(&held(), t + h, psi),
                gap.setpoint(&held(), t - h, psi),
            );
            let d_phi = (a.attitude.phi_d - b.attitude.phi_d) / (2.0 * h);
            assert!((d_phi - s.attitude.phi_rate_d).abs() < 1e-5, "{d_phi}");
        }
    }

    #[test]
    fn beyond_the_tilt_limit_the_angle_is_clipped_and_its_rates_zero() {
        let r = sine_y();
        let frame = SetpointValues {
            theta_d: 0.0,
            phi_d: 1.04,
            theta_rate_d: 0.0,
            phi_rate_d: 0.0,
            u_tilde: 0.0,
            tau_psi_tilde: 0.0,
        };
        let gap = Gap {
            reference: &r,
            frame,
            t_last: 0.0,
            gravity: G,
            steady: None,
            decay_s: 0.3,
        };
        // y accelerates the other way after a quarter period: φd grows past π/3 on one side.
        let worst = (0..200)
            .map(|i| gap.setpoint(&held(), f64::from(i) * 0.01, 0.0))
            .find(|s| s.attitude.phi_d.abs() >= TILT_LIMIT);
        let s = worst.expect("reaches the limit");
        assert_eq!(s.attitude.phi_d.abs(), TILT_LIMIT);
        assert_eq!((s.attitude.phi_rate_d, s.attitude.phi_acc_d), (0.0, 0.0));
    }

    /// The last frame's correction decays towards the steady one: at t_last it is the frame's,
    /// after many time constants the steady one, and with no steady one it is held whole.
    #[test]
    fn the_correction_decays_to_its_steady_part() {
        let r = sine_y();
        let frame = SetpointValues {
            theta_d: 0.2,
            phi_d: 0.0,
            theta_rate_d: 0.0,
            phi_rate_d: 0.0,
            u_tilde: 0.0,
            tau_psi_tilde: 0.0,
        };
        let mut c = Correction::default();
        // Hover frames at t = 0 (no correction: y's acceleration is 0 there).
        let hover = SetpointValues {
            theta_d: 0.0,
            ..frame
        };
        for i in 0..250 {
            c.on_frame(&r, &hover, 0.0, 0.0, G, 0.02 * f64::from(i.min(1)));
        }
        let steady = c.steady().expect("frames");
        assert!(steady.iter().all(|v| v.abs() < 1e-9), "{steady:?}");
        let gap = Gap {
            reference: &r,
            frame,
            t_last: 0.0,
            gravity: G,
            steady: c.steady(),
            decay_s: 0.3,
        };
        let at = |t: f64| gap.setpoint(&held(), t, 0.0).attitude.theta_d;
        assert!((at(0.0) - 0.2).abs() < 1e-12);
        assert!(at(3.0).abs() < 1e-4, "{}", at(3.0));
        let held_whole = Gap {
            steady: None,
            ..gap
        };
        assert!((held_whole.setpoint(&held(), 3.0, 0.0).attitude.theta_d - 0.2).abs() < 1e-12);
    }
}
