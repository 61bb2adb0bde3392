//! OptiTrack NatNet frame-of-data parsing (message id 7) for rigid bodies, and the conversion from
//! Motive's frame to the paper's NED frame.
//!
//! Layout read here (all little-endian), NatNet 3.0 and later:
//!
//! ```text
//! u16 message id (7 = NAT_FRAMEOFDATA), u16 payload length [bytes]
//! i32 frame number
//! i32 marker-set count, [i32 section bytes (4.1+)], per set: name (NUL-terminated), i32 n, n × 3 f32
//! i32 legacy "other marker" count, [i32 section bytes (4.1+)], n × 3 f32
//! i32 rigid-body count, [i32 section bytes (4.1+)], per body (38 bytes):
//!     i32 id, 3 f32 position [m], 4 f32 quaternion (qx, qy, qz, qw), f32 mean marker error [m],
//!     i16 params (bit 0: tracking valid)
//! ... skeletons, assets (4.1+), labeled markers, force plates, devices, frame suffix: not needed here.
//! ```
//!
//! NatNet 4.1 added the per-section byte counts; 3.x and 4.0 do not have them. Motive does not say which
//! layout it sends inside the packet (the client learns it from the server-info reply on the command
//! port), so the version is configuration: [`NatNetVersion`].

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// `NAT_FRAMEOFDATA`.
pub const MESSAGE_FRAME_OF_DATA: u16 = 7;
/// Bytes of one rigid body in NatNet 3.0+.
pub const RIGID_BODY_LEN: usize = 38;

/// Which frame layout the server sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
pub enum NatNetVersion {
    /// NatNet 3.0 .. 4.0: no per-section byte counts.
    #[serde(rename = "3")]
    V3,
    /// NatNet 4.1 and later (Motive 3.x): every section count is followed by its byte size.
    #[serde(rename = "4.1")]
    V41,
}

impl NatNetVersion {
    fn has_section_sizes(self) -> bool {
        matches!(self, NatNetVersion::V41)
    }
}

/// Why a packet was not a usable frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NatNetError {
    /// Shorter than its own header or than what its counts promise.
    #[error("NatNet packet truncated at byte {0}")]
    Truncated(usize),
    /// A message other than frame-of-data (server info, model definitions, ...): not an error to log
    /// loudly, the data port only carries frames in practice.
    #[error("NatNet message id {0} is not a frame of data")]
    NotFrame(u16),
    /// The header's length disagrees with the datagram.
    #[error("NatNet header says {header} payload bytes, datagram has {actual}")]
    Length {
        /// Length from the header [bytes].
        header: usize,
        /// Payload bytes present [bytes].
        actual: usize,
    },
    /// A count that is negative or absurd.
    #[error("NatNet count {0} is out of range")]
    Count(i32),
}

/// One rigid body from a frame, still in Motive's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBody {
    /// Streaming id set in Motive's rigid-body properties.
    pub id: i32,
    /// Position [m], Motive frame.
    pub pos: [f32; 3],
    /// Orientation quaternion (qx, qy, qz, qw), Motive frame.
    pub quat: [f32; 4],
    /// Mean marker error [m].
    pub mean_error: f32,
    /// Whether Motive tracked the body in this frame.
    pub tracking_valid: bool,
}

/// The parts of a frame of data this crate uses.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Motive's frame counter.
    pub frame_number: i32,
    /// Every rigid body in the frame.
    pub rigid_bodies: Vec<RigidBody>,
}

impl Frame {
    /// The body with streaming id `id`, if present.
    pub fn body(&self, id: i32) -> Option<&RigidBody> {
        self.rigid_bodies.iter().find(|b| b.id == id)
    }
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], NatNetError> {
        let end = self
            .at
            .checked_add(n)
            .ok_or(NatNetError::Truncated(self.at))?;
        let s = self
            .b
            .get(self.at..end)
            .ok_or(NatNetError::Truncated(self.at))?;
        self.at = end;
        Ok(s)
    }
    fn i32(&mut self) -> Result<i32, NatNetError> {
        let s = self.take(4)?;
        Ok(i32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }
    fn f32(&mut self) -> Result<f32, NatNetError> {
        let s = self.take(4)?;
        Ok(f32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }
    fn count(&mut self) -> Result<usize, NatNetError> {
        let n = self.i32()?;
        // A datagram is at most 64 KiB, so no honest section holds more than that many entries.
        if !(0..=65_536).contains(&n) {
            return Err(NatNetError::Count(n));
        }
        Ok(n as usize)
    }
    fn skip_cstr(&mut self) -> Result<(), NatNetError> {
        let rest = self
            .b
            .get(self.at..)
            .ok_or(NatNetError::Truncated(self.at))?;
        let nul = rest
            .iter()
            .position(|&c| c == 0)
            .ok_or(NatNetError::Truncated(self.b.len()))?;
        self.at += nul + 1;
        Ok(())
    }
}

/// Parses one UDP datagram from the data port.
pub fn parse_frame(datagram: &[u8], version: NatNetVersion) -> Result<Frame, NatNetError> {
    let mut r = Reader { b: datagram, at: 0 };
    let head = r.take(4)?;
    let id = u16::from_le_bytes([head[0], head[1]]);
    let len = usize::from(u16::from_le_bytes([head[2], head[3]]));
    if id != MESSAGE_FRAME_OF_DATA {
        return Err(NatNetError::NotFrame(id));
    }
    if len > datagram.len() - 4 {
        return Err(NatNetError::Length {
            header: len,
            actual: datagram.len() - 4,
        });
    }
    // Parse only inside the declared payload.
    let mut r = Reader {
        b: &datagram[..4 + len],
        at: 4,
    };
    let frame_number = r.i32()?;
    let sets = r.count()?;
    if version.has_section_sizes() {
        r.i32()?;
    }
    for _ in 0..sets {
        r.skip_cstr()?;
        let n = r.count()?;
        r.take(n * 12)?;
    }
    let other = r.count()?;
    if version.has_section_sizes() {
        r.i32()?;
    }
    r.take(other * 12)?;
    let bodies = r.count()?;
    if version.has_section_sizes() {
        r.i32()?;
    }
    let mut rigid_bodies = Vec::with_capacity(bodies.min(64));
    for _ in 0..bodies {
        let id = r.i32()?;
        let pos = [r.f32()?, r.f32()?, r.f32()?];
        let quat = [r.f32()?, r.f32()?, r.f32()?, r.f32()?];
        let mean_error = r.f32()?;
        let p = r.take(2)?;
        let params = i16::from_le_bytes([p[0], p[1]]);
        rigid_bodies.push(RigidBody {
            id,
            pos,
            quat,
            mean_error,
            tracking_valid: params & 1 != 0,
        });
    }
    Ok(Frame {
        frame_number,
        rigid_bodies,
    })
}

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

    #[test]
    fn rejects_other_messages_and_truncation() {
        assert_eq!(
            parse_frame(&[1, 0, 0, 0], NatNetVersion::V3),
            Err(NatNetError::NotFrame(1))
        );
        assert!(matches!(
            parse_frame(&[7, 0, 200, 0, 1, 2], NatNetVersion::V3),
            Err(NatNetError::Length { .. })
        ));
        // Header fine, payload promises one marker set but ends.
        let p = [7u8, 0, 8, 0, 1, 0, 0, 0, 1, 0, 0, 0];
        assert!(matches!(
            parse_frame(&p, NatNetVersion::V3),
            Err(NatNetError::Truncated(_))
        ));
        let p = [7u8, 0, 8, 0, 1, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF];
        assert_eq!(
            parse_frame(&p, NatNetVersion::V3),
            Err(NatNetError::Count(-1))
        );
        assert!(parse_frame(&[7], NatNetVersion::V3).is_err());
    }
}
