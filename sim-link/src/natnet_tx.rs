//! sim-link as a Motive stand-in: the simulated pose as NatNet frame-of-data packets (message id 7), so the
//! ground daemon's NatNet path runs end to end without a motion-capture system.
//!
//! The encoder here is written from the NatNet layout independently of the ground's parser (it only shares
//! the version enum and the axis map), so a round trip through both is a real check of each. It emits a
//! complete frame the way Motive does: one marker set, no legacy markers, the rigid body, no skeletons,
//! (4.1+: no assets), no labeled markers, no force plates, no devices, and the frame suffix.

use std::net::{SocketAddr, UdpSocket};

use ground::pose::natnet::{AxisMap, MESSAGE_FRAME_OF_DATA, NatNetVersion};
use nalgebra::{Rotation3, UnitQuaternion, Vector3};

/// One rigid body to put in a frame, already in Motive's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TxBody {
    /// Streaming id.
    pub id: i32,
    /// Position [m], Motive frame.
    pub pos: [f32; 3],
    /// Orientation (qx, qy, qz, qw), Motive frame.
    pub quat: [f32; 4],
    /// Whether to flag tracking valid.
    pub tracked: bool,
}

fn section(out: &mut Vec<u8>, version: NatNetVersion, count: i32, body: &[u8]) {
    out.extend_from_slice(&count.to_le_bytes());
    if version == NatNetVersion::V41 {
        out.extend_from_slice(&(body.len() as i32).to_le_bytes());
    }
    out.extend_from_slice(body);
}

/// Encodes a whole frame-of-data packet (header included).
pub fn encode_frame(
    frame_number: i32,
    timestamp_s: f64,
    bodies: &[TxBody],
    version: NatNetVersion,
) -> Vec<u8> {
    let mut p = Vec::with_capacity(128 + 38 * bodies.len());
    p.extend_from_slice(&frame_number.to_le_bytes());
    // One marker set named after the vehicle, holding its centroid as the only marker.
    let mut ms = b"sim-link\0".to_vec();
    ms.extend_from_slice(&(bodies.len() as i32).to_le_bytes());
    for b in bodies {
        for v in b.pos {
            ms.extend_from_slice(&v.to_le_bytes());
        }
    }
    section(&mut p, version, 1, &ms);
    section(&mut p, version, 0, &[]);
    let mut rb = Vec::with_capacity(38 * bodies.len());
    for b in bodies {
        rb.extend_from_slice(&b.id.to_le_bytes());
        for v in b.pos.iter().chain(b.quat.iter()) {
            rb.extend_from_slice(&v.to_le_bytes());
        }
        rb.extend_from_slice(&0.0002f32.to_le_bytes());
        rb.extend_from_slice(&i16::from(b.tracked).to_le_bytes());
    }
    section(&mut p, version, bodies.len() as i32, &rb);
    section(&mut p, version, 0, &[]); // skeletons
    if version == NatNetVersion::V41 {
        section(&mut p, version, 0, &[]); // assets
    }
    section(&mut p, version, 0, &[]); // labeled markers
    section(&mut p, version, 0, &[]); // force plates
    section(&mut p, version, 0, &[]); // devices
    p.extend_from_slice(&0u32.to_le_bytes()); // timecode
    p.extend_from_slice(&0u32.to_le_bytes()); // timecode sub-frame
    p.extend_from_slice(&timestamp_s.to_le_bytes());
    let ticks = (timestamp_s * 1e7) as u64;
    for t in [ticks, ticks, ticks] {
        p.extend_from_slice(&t.to_le_bytes()); // mid-exposure, received, transmit
    }
    if version == NatNetVersion::V41 {
        p.extend_from_slice(&(timestamp_s as u32).to_le_bytes());
        p.extend_from_slice(&((timestamp_s.fract() * 4_294_967_296.0) as u32).to_le_bytes());
    }
    p.extend_from_slice(&0i16.to_le_bytes()); // params
    let mut out = Vec::with_capacity(4 + p.len());
    out.extend_from_slice(&MESSAGE_FRAME_OF_DATA.to_le_bytes());
    out.extend_from_slice(&(p.len() as u16).to_le_bytes());
    out.extend_from_slice(&p);
    out
}

/// A NED pose as Motive would report it: `v_motive = Cᵀ v_ned`, `R_motive = Cᵀ R_ned C`.
pub fn ned_to_motive(
    map: &AxisMap,
    id: i32,
    pos_ned: &Vector3<f64>,
    att_ned: &UnitQuaternion<f64>,
) -> TxBody {
    let c = map.matrix();
    let p = c.transpose() * pos_ned;
    let r = c.transpose() * att_ned.to_rotation_matrix().matrix() * c;
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let qc = q.coords; // (x, y, z, w)
    TxBody {
        id,
        pos: [p.x as f32, p.y as f32, p.z as f32],
        quat: [qc.x as f32, qc.y as f32, qc.z as f32, qc.w as f32],
        tracked: true,
    }
}

/// Sends frames for one rigid body to one address (unicast; a multicast group address works too).
#[derive(Debug)]
pub struct NatNetTx {
    sock: UdpSocket,
    to: SocketAddr,
    version: NatNetVersion,
    body_id: i32,
    map: AxisMap,
    frame: i32,
}

impl NatNetTx {
    /// A sender from an ephemeral local port to `to`.
    pub fn new(
        to: SocketAddr,
        version: NatNetVersion,
        body_id: i32,
        map: AxisMap,
    ) -> std::io::Result<Self> {
        let sock = UdpSocket::bind("0.0.0.0:0")?;
        Ok(Self {
            sock,
            to,
            version,
            body_id,
            map,
            frame: 0,
        })
    }

    /// The socket, for receiving the ground's status datagrams on the same port.
    pub fn socket(&self) -> &UdpSocket {
        &self.sock
    }

    /// Sends one frame with the vehicle at `pos_ned` [m] with attitude `att_ned`.
    pub fn send(
        &mut self,
        timestamp_s: f64,
        pos_ned: &Vector3<f64>,
        att_ned: &UnitQuaternion<f64>,
    ) -> std::io::Result<()> {
        self.frame = self.frame.wrapping_add(1);
        let body = ned_to_motive(&self.map, self.body_id, pos_ned, att_ned);
        let pkt = encode_frame(self.frame, timestamp_s, &[body], self.version);
        self.sock.send_to(&pkt, self.to).map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ground::pose::natnet::parse_frame;

    #[test]
    fn the_ground_parser_reads_back_what_we_emit_in_both_layouts() {
        let map = AxisMap::default();
        let pos = Vector3::new(0.3, -0.7, -1.1);
        let att = UnitQuaternion::from_euler_angles(0.05, -0.1, 1.3);
        for version in [NatNetVersion::V3, NatNetVersion::V41] {
            let body = ned_to_motive(&map, 5, &pos, &att);
            let pkt = encode_frame(42, 12.5, &[body], version);
            let f = parse_frame(&pkt, version).expect("parses");
            assert_eq!(f.frame_number, 42);
            let b = f.body(5).expect("body 5");
            assert!(b.tracking_valid);
            let (p, psi) = map.to_ned(b);
            assert!((p - pos).norm() < 1e-6, "{p} vs {pos}");
            assert!((psi - 1.3).abs() < 1e-5, "psi {psi}");
        }
    }

    #[test]
    fn motive_sees_height_on_its_y_axis() {
        let b = ned_to_motive(
            &AxisMap::default(),
            1,
            &Vector3::new(1.0, 2.0, -0.5),
            &UnitQuaternion::identity(),
        );
        assert_eq!(b.pos, [1.0, 0.5, 2.0]);
    }

    #[test]
    fn frames_go_out_over_udp() {
        let rx = UdpSocket::bind("127.0.0.1:0").expect("bind");
        rx.set_read_timeout(Some(std::time::Duration::from_secs(1)))
            .expect("timeout");
        let mut tx = NatNetTx::new(
            rx.local_addr().expect("addr"),
            NatNetVersion::V41,
            3,
            AxisMap::default(),
        )
        .expect("tx");
        tx.send(
            0.01,
            &Vector3::new(0.0, 0.0, -1.0),
            &UnitQuaternion::identity(),
        )
        .expect("send");
        let mut buf = [0u8; 2048];
        let n = rx.recv(&mut buf).expect("recv");
        let f = parse_frame(&buf[..n], NatNetVersion::V41).expect("parse");
        assert_eq!(f.frame_number, 1);
        assert_eq!(f.body(3).expect("body").pos, [0.0, 1.0, 0.0]);
    }
}
