//! OptiTrack NatNet: the frame-of-data parser ([`frame`]), the command channel's messages
//! ([`command`]), the bitstream version ([`version`]), the connection state ([`session`]), the socket
//! wrapper ([`source`]), and the conversion from Motive's frame to the paper's NED frame ([`AxisMap`]).
//!
//! docs/natnet.md describes the whole path: which Motive streams which version, unicast and
//! multicast, the latency, and what the sender checks do and do not protect against.

pub mod command;
pub mod frame;
pub mod session;
pub mod source;
pub mod version;

pub use frame::{
    Frame, FrameStamps, MESSAGE_FRAME_OF_DATA, NatNetError, RIGID_BODY_LEN, RigidBody, parse_frame,
};
pub use version::NatNetVersion;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Which Motive axis (with sign) becomes each NED axis.
///
/// Motive's default is Y up, X and Z on the floor. The default mapping `["+x", "+z", "-y"]` reads: north =
/// Motive +X, east = Motive +Z, down = Motive −Y, a proper rotation (right-handed to right-handed). Point
/// Motive's +X along the lab's north when you calibrate the ground plane, or change the mapping. For a
/// Z-up Motive project use `["+x", "-y", "-z"]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMap {
    /// Row i holds the Motive axis feeding NED axis i: `c * v_motive = v_ned`.
    c: Matrix3<f64>,
}

impl Default for AxisMap {
    fn default() -> Self {
        Self::parse(&["+x", "+z", "-y"]).expect("the default axis map is a rotation")
    }
}

impl AxisMap {
    /// Builds from three entries like `"+x"`, `"-y"`; fails unless they form a proper rotation.
    pub fn parse<S: AsRef<str>>(axes: &[S]) -> Result<Self, String> {
        if axes.len() != 3 {
            return Err(format!(
                "axis map needs 3 entries (north, east, down), got {}",
                axes.len()
            ));
        }
        let mut c = Matrix3::<f64>::zeros();
        for (row, a) in axes.iter().enumerate() {
            let a = a.as_ref().trim();
            let (sign, axis) = match a.split_at_checked(1) {
                Some(("+", ax)) => (1.0, ax),
                Some(("-", ax)) => (-1.0, ax),
                _ => (1.0, a),
            };
            let col = match axis {
                "x" | "X" => 0,
                "y" | "Y" => 1,
                "z" | "Z" => 2,
                _ => {
                    return Err(format!(
                        "axis map entry {a:?} is not one of +x -x +y -y +z -z"
                    ));
                }
            };
            c[(row, col)] = sign;
        }
        let det = c.determinant();
        if (det - 1.0).abs() > 1e-9 {
            return Err(format!(
                "axis map {:?} is not a proper rotation (determinant {det}); a mirror would flip the vehicle",
                axes.iter().map(|a| a.as_ref()).collect::<Vec<_>>()
            ));
        }
        Ok(Self { c })
    }

    /// The matrix taking Motive coordinates to NED.
    pub fn matrix(&self) -> &Matrix3<f64> {
        &self.c
    }

    /// Position in NED [m] and heading ψ [rad] from a rigid body.
    ///
    /// The body's own axes are mapped like the world's (Motive's rigid-body frame uses the same up-axis
    /// convention), so the body attitude in NED is `C · R_motive · Cᵀ` and ψ is the yaw of its ZYX Euler
    /// decomposition, `atan2(R₁₀, R₀₀)`.
    pub fn to_ned(&self, body: &RigidBody) -> (Vector3<f64>, f64) {
        let p = Vector3::new(
            f64::from(body.pos[0]),
            f64::from(body.pos[1]),
            f64::from(body.pos[2]),
        );
        let [qx, qy, qz, qw] = body.quat.map(f64::from);
        let q = UnitQuaternion::from_quaternion(Quaternion::new(qw, qx, qy, qz));
        let r = self.c * q.to_rotation_matrix().matrix() * self.c.transpose();
        (self.c * p, r[(1, 0)].atan2(r[(0, 0)]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body_with_quat(q: UnitQuaternion<f64>) -> RigidBody {
        let c = q.coords; // (x, y, z, w)
        RigidBody {
            id: 1,
            pos: [1.0, 2.0, 3.0],
            quat: [c.x as f32, c.y as f32, c.z as f32, c.w as f32],
            mean_error: 0.0,
            tracking_valid: true,
        }
    }

    #[test]
    fn default_map_is_y_up_to_ned() {
        let m = AxisMap::default();
        let (p, psi) = m.to_ned(&body_with_quat(UnitQuaternion::identity()));
        // Motive (x=1, y=2 up, z=3) -> north 1, east 3, down -2.
        assert_eq!(p, Vector3::new(1.0, 3.0, -2.0));
        assert!(psi.abs() < 1e-9);
    }

    #[test]
    fn yaw_about_motive_up_is_heading() {
        let m = AxisMap::default();
        // A turn of +0.7 rad about NED down is a turn of -0.7 rad about Motive +Y (up).
        let q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -0.7);
        let (_, psi) = m.to_ned(&body_with_quat(q));
        assert!((psi - 0.7).abs() < 1e-6, "psi = {psi}");
    }

    #[test]
    fn z_up_map_and_mirrors() {
        let m = AxisMap::parse(&["+x", "-y", "-z"]).expect("z-up map");
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -1.2);
        let (p, psi) = m.to_ned(&body_with_quat(q));
        assert_eq!(p, Vector3::new(1.0, -2.0, -3.0));
        assert!((psi - 1.2).abs() < 1e-6);
        assert!(AxisMap::parse(&["+x", "+y", "-z"]).is_err());
        assert!(AxisMap::parse(&["+x", "+x", "-z"]).is_err());
        assert!(AxisMap::parse(&["+q", "+y", "+z"]).is_err());
        assert!(AxisMap::parse(&["+x", "+y"]).is_err());
    }
}
