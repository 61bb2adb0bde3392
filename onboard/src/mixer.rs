//! Mixer: total thrust and body torque ↔ the four rotor thrusts.
//!
//! Body frame NED: x forward, y right, z down. Rotor i at (pxᵢ, pyᵢ) pushes with fᵢ ≥ 0 along −z, so
//! it contributes `τx = −pyᵢ fᵢ`, `τy = +pxᵢ fᵢ` and, through its drag, `τz = ±k fᵢ` by spin
//! ([`crate::vehicle::RotorSpin`]). With `B` the 4×4 allocation matrix of columns
//! `[1, −pyᵢ, pxᵢ, sᵢ k]`, `[u, τx, τy, τz] = B f`. Rotor numbering: [`crate::vehicle::FrameGeometry`].
//!
//! Saturation (a rotor below 0 or above its maximum): roll/pitch authority is kept first, then
//! collective thrust, then yaw, as in PX4's multirotor mixer: roll/pitch is scaled down only if its
//! spread alone exceeds the rotor range, the collective is moved as little as possible to make the
//! roll/pitch part fit, and the yaw part is scaled down to whatever room is left.

use nalgebra::{Matrix4, Vector3, Vector4};

use crate::vehicle::VehicleParams;

/// Result of [`Mixer::mix`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MixOutput {
    /// Thrust of rotors 1..4 \[N\], each in [0, max].
    pub rotor_n: [f64; 4],
    /// The request could not be met exactly (something was reduced).
    pub saturated: bool,
}

/// Allocation between (u, τ) and rotor thrusts for one airframe.
#[derive(Debug, Clone)]
pub struct Mixer {
    /// B by rows (row-major, for [`Mixer::unmix`]).
    alloc: [[f64; 4]; 4],
    inv: Matrix4<f64>,
    max_rotor_n: f64,
}

impl Mixer {
    /// Builds the allocation for `params` (geometry, arm length, yaw coefficient, spins, PWM max).
    pub fn new(params: &VehicleParams) -> Self {
        let pos = params.rotor_positions();
        let k = params.yaw_moment_coeff_m;
        let mut alloc = Matrix4::zeros();
        for i in 0..4 {
            let (px, py) = pos[i];
            alloc[(0, i)] = 1.0;
            alloc[(1, i)] = -py;
            alloc[(2, i)] = px;
            alloc[(3, i)] = params.spin[i].yaw_sign() * k;
        }
        // Both geometries with positive arm and k, and alternating spins (checked by
        // VehicleParams::validate), give an invertible B.
        let inv = alloc.try_inverse().unwrap_or_else(Matrix4::zeros);
        Mixer {
            alloc: core::array::from_fn(|i| core::array::from_fn(|j| alloc[(i, j)])),
            inv,
            // `max` also maps NaN to 0, so the clamps below can never see crossed bounds.
            max_rotor_n: params.pwm.max_thrust_n.max(0.0),
        }
    }

    /// Maximum thrust of one rotor \[N\].
    pub fn max_rotor_n(&self) -> f64 {
        self.max_rotor_n
    }

    /// Rotor thrusts for total thrust `thrust_n` \[N\] and body torque `torque_nm` \[N·m\].
    pub fn mix(&self, thrust_n: f64, torque_nm: Vector3<f64>) -> MixOutput {
        let fmax = self.max_rotor_n;
        if !(thrust_n.is_finite() && torque_nm.iter().all(|t| t.is_finite())) {
            return MixOutput {
                rotor_n: [0.0; 4],
                saturated: true,
            };
        }
        let rp = self.inv * Vector4::new(0.0, torque_nm.x, torque_nm.y, 0.0);
        let yaw = self.inv * Vector4::new(0.0, 0.0, 0.0, torque_nm.z);
        let coll = self.inv * Vector4::new(thrust_n, 0.0, 0.0, 0.0);
        let full = rp + yaw + coll;
        if full.iter().all(|f| (0.0..=fmax).contains(f)) {
            return MixOutput {
                rotor_n: [full[0], full[1], full[2], full[3]],
                saturated: false,
            };
        }
        // 1. Roll/pitch alone too wide for the rotor range: scale it (unavoidable loss).
        let mut rp = rp;
        let spread = rp.max() - rp.min();
        if spread > fmax {
            rp *= fmax / spread;
        }
        // 2. Collective: the uniform per-rotor thrust closest to the request that fits roll/pitch.
        //    (For these symmetric frames B⁻¹[u,0,0,0] = u/4 on every rotor.)
        let c_req = coll.mean();
        let (lo, hi) = (-rp.min(), fmax - rp.max());
        // After the scaling above lo ≤ hi up to rounding; never call clamp with crossed bounds.
        let c = if lo <= hi {
            c_req.clamp(lo, hi)
        } else {
            0.5 * (lo + hi)
        };
        let base = rp.add_scalar(c);
        // 3. Yaw: the largest fraction of it that still fits.
        let mut s: f64 = 1.0;
        for i in 0..4 {
            if yaw[i] > 0.0 {
                s = s.min((fmax - base[i]) / yaw[i]);
            } else if yaw[i] < 0.0 {
                s = s.min(base[i] / -yaw[i]);
            }
        }
        let s = s.clamp(0.0, 1.0);
        let f = base + yaw * s;
        MixOutput {
            rotor_n: [
                bound(f[0], fmax),
                bound(f[1], fmax),
                bound(f[2], fmax),
                bound(f[3], fmax),
            ],
            saturated: true,
        }
    }

    /// Total thrust \[N\] and body torque \[N·m\] produced by rotor thrusts `rotor_n` \[N\].
    ///
    /// `B f` written out row by row (the plant calls this three times per 1 ms step): each row summed from rotor 1
    /// to 4, the order of nalgebra's `Matrix4 * Vector4` (a column at a time), so the bits are the
    /// same as `B * f` with B a `Matrix4` (`unmix_is_the_matrix_product_bit_for_bit`).
    #[inline]
    pub fn unmix(&self, rotor_n: [f64; 4]) -> (f64, Vector3<f64>) {
        let f = rotor_n;
        let row = |r: &[f64; 4]| r[0] * f[0] + r[1] * f[1] + r[2] * f[2] + r[3] * f[3];
        let b = &self.alloc;
        (row(&b[0]), Vector3::new(row(&b[1]), row(&b[2]), row(&b[3])))
    }
}

/// `f` limited to [0, fmax]; anything non-finite is 0 (a motor never sees NaN).
fn bound(f: f64, fmax: f64) -> f64 {
    if f.is_finite() {
        f.clamp(0.0, fmax)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::FrameGeometry;

    fn params(geometry: FrameGeometry) -> VehicleParams {
        VehicleParams {
            geometry,
            ..VehicleParams::paper()
        }
    }

    #[test]
    fn mix_then_unmix_is_identity_when_unsaturated() {
        for geometry in [FrameGeometry::Plus, FrameGeometry::X] {
            let m = Mixer::new(&params(geometry));
            for &(u, tx, ty, tz) in &[
                (6.04, 0.0, 0.0, 0.0),
                (6.0, 0.05, -0.03, 0.01),
                (8.0, -0.1, 0.12, -0.02),
            ] {
                let tau = Vector3::new(tx, ty, tz);
                let out = m.mix(u, tau);
                assert!(!out.saturated, "{geometry:?} {out:?}");
                let (u2, tau2) = m.unmix(out.rotor_n);
                assert!((u2 - u).abs() < 1e-12);
                assert!(
                    (tau2 - tau).norm() < 1e-12,
                    "{geometry:?}: {tau2:?} vs {tau:?}"
                );
            }
        }
    }

    #[test]
    fn unmix_is_the_matrix_product_bit_for_bit() {
        for geometry in [FrameGeometry::Plus, FrameGeometry::X] {
            let m = Mixer::new(&params(geometry));
            let b = Matrix4::from_fn(|i, j| m.alloc[i][j]);
            // Thrusts whose sums round: summed right to left, pairwise or from rotor 4 the thrust
            // row of the first one differs in its last bit, so another order fails here.
            for f in [
                [1.248539817, 2.77, 0.55772, 0.36267],
                [1.0 / 3.0, 2.0 / 7.0, 1.5e-3, 1.1],
                [1.51, 1.49, 1.5000001, 0.1 + 0.2],
                [0.0, 2.9, 1e-17, 2.2],
            ] {
                let (u, tau) = m.unmix(f);
                let w = b * Vector4::from(f);
                assert_eq!(
                    [u, tau.x, tau.y, tau.z].map(f64::to_bits),
                    [w[0], w[1], w[2], w[3]].map(f64::to_bits),
                    "{geometry:?} {f:?}"
                );
            }
        }
    }

    #[test]
    fn torque_signs_follow_ned_geometry() {
        let m = Mixer::new(&params(FrameGeometry::Plus));
        // Positive roll torque (right wing down) needs more thrust on the left rotor (4).
        let f = m.mix(6.0, Vector3::new(0.05, 0.0, 0.0)).rotor_n;
        assert!(f[3] > f[1]);
        // Positive pitch torque (nose up) needs more thrust on the front rotor (1).
        let f = m.mix(6.0, Vector3::new(0.0, 0.05, 0.0)).rotor_n;
        assert!(f[0] > f[2]);
        // Positive yaw torque needs more thrust on the CCW rotors (2, 4).
        let f = m.mix(6.0, Vector3::new(0.0, 0.0, 0.01)).rotor_n;
        assert!(f[1] > f[0] && f[3] > f[2]);
    }

    #[test]
    fn saturation_is_reported_and_roll_pitch_kept() {
        let p = params(FrameGeometry::Plus);
        let m = Mixer::new(&p);
        let fmax = p.pwm.max_thrust_n;
        // Full collective plus roll: the collective gives way, the roll torque is kept exactly.
        let tau = Vector3::new(0.3, 0.0, 0.0);
        let out = m.mix(4.0 * fmax, tau);
        assert!(out.saturated);
        assert!(out.rotor_n.iter().all(|f| (0.0..=fmax).contains(f)));
        let (u, t) = m.unmix(out.rotor_n);
        assert!((t.x - 0.3).abs() < 1e-9, "roll kept: {t:?}");
        assert!(u < 4.0 * fmax);
        // Roll plus a large yaw near hover: yaw is reduced first, roll is kept, collective kept.
        let out = m.mix(6.0, Vector3::new(0.4, 0.0, 0.2));
        assert!(out.saturated);
        let (u, t) = m.unmix(out.rotor_n);
        assert!(
            (t.x - 0.4).abs() < 1e-9 && (u - 6.0).abs() < 1e-9,
            "{u} {t:?}"
        );
        assert!(t.z < 0.2 && t.z >= 0.0);
        // Negative thrust request: nothing below zero.
        let out = m.mix(-1.0, Vector3::zeros());
        assert!(out.saturated && out.rotor_n == [0.0; 4]);
        // Roll/pitch wider than the rotor range (the scaled spread equals fmax up to rounding):
        // no panic, everything within range, roll/pitch direction kept.
        for i in 0..2000 {
            let tx = 1.1 + 0.003 * i as f64;
            let out = m.mix(4.0 * fmax / 2.0, Vector3::new(tx, 0.7 * tx, 0.01));
            assert!(out.saturated);
            assert!(
                out.rotor_n.iter().all(|f| (0.0..=fmax).contains(f)),
                "{out:?}"
            );
            let (_, t) = m.unmix(out.rotor_n);
            assert!((t.y / t.x - 0.7).abs() < 1e-9, "{t:?}");
        }
        // Non-finite input: all rotors off, reported.
        let out = m.mix(f64::NAN, Vector3::zeros());
        assert!(out.saturated && out.rotor_n == [0.0; 4]);
    }
}
