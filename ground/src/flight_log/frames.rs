//! The coordinate frames of the flight log and the one rotation between them.
//!
//! The stack works in NED (x north, y east, z down; the paper's and PX4's convention) and the body frame is
//! FRD. Foxglove's 3D panel draws its grid in the x-y plane with z up, so the log names three frames:
//! `world` (z up, the frame a viewer is fixed in), `ned` (the stack's frame, a fixed rotation of
//! `world`) and `base_link` (the vehicle's body). Positions and poses are logged in `ned`, untouched; the
//! fixed `world → ned` transform travels with every transform message, so a viewer that connects late
//! still has it.

/// Name of the viewer's z-up frame.
pub const WORLD: &str = "world";
/// Name of the stack's NED frame (every logged position is in it) [m].
pub const NED: &str = "ned";
/// Name of the vehicle's body frame (FRD).
pub const BODY: &str = "base_link";

/// A unit quaternion `[x, y, z, w]` (Foxglove's field order).
pub type Quat = [f64; 4];

/// The rotation taking `ned` coordinates to `world` (x east, y north, z up): π about (1, 1, 0)/√2, so
/// north becomes y, east x and down −z.
pub const WORLD_FROM_NED: Quat = [
    std::f64::consts::FRAC_1_SQRT_2,
    std::f64::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
];

/// The body-to-NED rotation of Z-Y-X Euler angles (yaw ψ, then pitch θ, then roll φ) [rad], the
/// convention of the paper's model (1) and of the telemetry's `attitude_rad`.
pub fn quat_from_euler(phi: f64, theta: f64, psi: f64) -> Quat {
    let (sr, cr) = (phi / 2.0).sin_cos();
    let (sp, cp) = (theta / 2.0).sin_cos();
    let (sy, cy) = (psi / 2.0).sin_cos();
    [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rotates `v` by the unit quaternion `q` (q v q*).
    fn rotate(q: Quat, v: [f64; 3]) -> [f64; 3] {
        let [x, y, z, w] = q;
        let u = [x, y, z];
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let t = cross(u, v).map(|c| 2.0 * c);
        let ut = cross(u, t);
        [0, 1, 2].map(|i| v[i] + w * t[i] + ut[i])
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn ned_north_east_down_become_world_y_x_minus_z() {
        assert!(close(
            rotate(WORLD_FROM_NED, [1.0, 0.0, 0.0]),
            [0.0, 1.0, 0.0]
        ));
        assert!(close(
            rotate(WORLD_FROM_NED, [0.0, 1.0, 0.0]),
            [1.0, 0.0, 0.0]
        ));
        assert!(close(
            rotate(WORLD_FROM_NED, [0.0, 0.0, 1.0]),
            [0.0, 0.0, -1.0]
        ));
    }

    #[test]
    fn euler_quaternion_matches_the_zyx_rotation_matrix() {
        let (phi, theta, psi) = (0.3_f64, -0.2_f64, 1.1_f64);
        let q = quat_from_euler(phi, theta, psi);
        assert!((q.iter().map(|c| c * c).sum::<f64>() - 1.0).abs() < 1e-12);
        // First column of R = Rz(ψ) Ry(θ) Rx(φ): where the body's x axis (forward) points in NED.
        let fwd = [
            theta.cos() * psi.cos(),
            theta.cos() * psi.sin(),
            -theta.sin(),
        ];
        assert!(close(rotate(q, [1.0, 0.0, 0.0]), fwd));
        // Third column: the body's z axis (down).
        let down = [
            phi.cos() * theta.sin() * psi.cos() + phi.sin() * psi.sin(),
            phi.cos() * theta.sin() * psi.sin() - phi.sin() * psi.cos(),
            phi.cos() * theta.cos(),
        ];
        assert!(close(rotate(q, [0.0, 0.0, 1.0]), down));
    }
}
