//! sim-link as a Motive stand-in: the simulated pose as NatNet frames of data, and Motive's command
//! channel (NAT_CONNECT → NAT_SERVERINFO, NAT_KEEPALIVE, NAT_REQUEST_MODELDEF → NAT_MODELDEF), so the
//! ground daemon's NatNet path, and any third-party NatNet client, runs end to end without a
//! motion-capture system.
//!
//! The encoders here are written from the NatNet layout independently of the ground's parser (they
//! share only the version type and the axis map), so a round trip through both is a real check of
//! each. A frame is complete the way Motive sends it: one marker set, no legacy markers, the rigid
//! body, no skeletons, (4.1+: no assets), no labeled markers, no force plates, no devices, the frame
//! suffix with the three high-resolution stamps, and the 4-byte end-of-data tag the header length
//! counts.
//!
//! Like Motive, it streams either unicast, to every client that connected on the command port and
//! keeps the connection alive (to the address it connected from), or multicast to a group, which is
//! sent out of an explicit interface (loopback by default, so a test never multicasts onto a LAN).

use core::time::Duration;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};

use ground::pose::natnet::{AxisMap, MESSAGE_FRAME_OF_DATA, NatNetVersion};
use nalgebra::{Rotation3, UnitQuaternion, Vector3};

/// The stand-in host's high-resolution clock [ticks/s] (Windows' QueryPerformanceFrequency, which
/// Motive reports, is 10 MHz on current PCs).
pub const CLOCK_HZ: u64 = 10_000_000;
/// A unicast client that sent nothing (no keep-alive) for this long stops getting frames [s].
pub const CLIENT_TIMEOUT: Duration = Duration::from_secs(5);
/// Application version reported in NAT_SERVERINFO (a Motive 3.1 look-alike).
pub const APP_VERSION: [u8; 4] = [3, 1, 0, 0];
/// Application name reported in NAT_SERVERINFO.
pub const APP_NAME: &str = "sim-link";

const NAT_CONNECT: u16 = 0;
const NAT_SERVERINFO: u16 = 1;
const NAT_REQUEST: u16 = 2;
const NAT_RESPONSE: u16 = 3;
const NAT_REQUEST_MODELDEF: u16 = 4;
const NAT_MODELDEF: u16 = 5;
const NAT_DISCONNECT: u16 = 9;
const NAT_KEEPALIVE: u16 = 10;
const NAT_UNRECOGNIZED_REQUEST: u16 = 100;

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

/// When a frame was exposed and sent, on the host clock since its start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TxTimes {
    /// Camera mid-exposure (the simulated capture instant).
    pub capture: Duration,
    /// Frame handed to the network.
    pub transmit: Duration,
}

/// How long the stand-in host had been up when the simulation started [s]. Motive's stamps are
/// QueryPerformanceCounter ticks since the host booted, so a live session never stamps 0; clients
/// (ours included) read a zero mid-exposure as "no stamp" (NatNet before 3.0 sends zeros). Counting
/// from simulated t = 0 made the frame captured at t = 0 look unstamped, and whether the ground saw
/// that frame was a race.
pub const HOST_UPTIME_AT_START: Duration = Duration::from_secs(3600);

/// Simulated time `d` on the host clock [s since boot].
fn host(d: Duration) -> Duration {
    d + HOST_UPTIME_AT_START
}

fn ticks(host: Duration) -> u64 {
    (host.as_nanos() * u128::from(CLOCK_HZ) / 1_000_000_000) as u64
}

fn packet(id: u16, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(4 + payload.len());
    out.extend_from_slice(&id.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

fn section(out: &mut Vec<u8>, version: NatNetVersion, count: i32, body: &[u8]) {
    out.extend_from_slice(&count.to_le_bytes());
    if version.has_section_sizes() {
        out.extend_from_slice(&(body.len() as i32).to_le_bytes());
    }
    out.extend_from_slice(body);
}

/// Encodes a whole frame-of-data packet (header included).
pub fn encode_frame(
    frame_number: i32,
    times: TxTimes,
    bodies: &[TxBody],
    version: NatNetVersion,
) -> Vec<u8> {
    let mut p = Vec::with_capacity(160 + 38 * bodies.len());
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
    if version.has_assets() {
        section(&mut p, version, 0, &[]);
    }
    section(&mut p, version, 0, &[]); // labeled markers
    section(&mut p, version, 0, &[]); // force plates
    section(&mut p, version, 0, &[]); // devices
    p.extend_from_slice(&0u32.to_le_bytes()); // timecode
    p.extend_from_slice(&0u32.to_le_bytes()); // timecode sub-frame
    // Every clock in the suffix is the host's, so the software timestamp is the mid-exposure in
    // seconds (what NaturalPoint's clients assume when they subtract them).
    let capture = host(times.capture);
    p.extend_from_slice(&capture.as_secs_f64().to_le_bytes());
    let mid = ticks(capture);
    let sent = ticks(host(times.transmit)).max(mid);
    // The cameras' data reach the host half-way: exposure readout, then the solver.
    let received = mid + (sent - mid) / 2;
    for t in [mid, received, sent] {
        p.extend_from_slice(&t.to_le_bytes());
    }
    if version.has_precision_timestamp() {
        p.extend_from_slice(&(capture.as_secs() as u32).to_le_bytes());
        let frac = (u64::from(capture.subsec_nanos()) << 32) / 1_000_000_000;
        p.extend_from_slice(&(frac as u32).to_le_bytes());
    }
    p.extend_from_slice(&0i16.to_le_bytes()); // params
    p.extend_from_slice(&0i32.to_le_bytes()); // end-of-data tag
    packet(MESSAGE_FRAME_OF_DATA, &p)
}

/// How the stand-in streams, as NAT_SERVERINFO reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Streaming {
    /// Bitstream version.
    pub version: NatNetVersion,
    /// Data port.
    pub data_port: u16,
    /// Multicast group, `None` for unicast.
    pub multicast: Option<Ipv4Addr>,
}

/// `NAT_SERVERINFO` (NatNet 3.0+: with the clock frequency and the streaming settings).
pub fn encode_server_info(s: &Streaming) -> Vec<u8> {
    let mut p = vec![0u8; 256];
    p[..APP_NAME.len()].copy_from_slice(APP_NAME.as_bytes());
    p.extend_from_slice(&APP_VERSION);
    p.extend_from_slice(&[s.version.major, s.version.minor, 0, 0]);
    p.extend_from_slice(&CLOCK_HZ.to_le_bytes());
    p.extend_from_slice(&s.data_port.to_le_bytes());
    p.push(u8::from(s.multicast.is_some()));
    p.extend_from_slice(&s.multicast.unwrap_or(Ipv4Addr::UNSPECIFIED).octets());
    packet(NAT_SERVERINFO, &p)
}

/// `NAT_MODELDEF`: one marker set and one rigid body named `name` with streaming id `id`, no markers.
pub fn encode_modeldef(name: &str, id: i32, version: NatNetVersion) -> Vec<u8> {
    let mut p = 2i32.to_le_bytes().to_vec();
    let mut dataset = |kind: i32, body: Vec<u8>| {
        p.extend_from_slice(&kind.to_le_bytes());
        if version.has_section_sizes() {
            p.extend_from_slice(&(body.len() as i32).to_le_bytes());
        }
        p.extend_from_slice(&body);
    };
    let mut ms = name.as_bytes().to_vec();
    ms.push(0);
    ms.extend_from_slice(&0i32.to_le_bytes()); // no marker names
    dataset(0, ms);
    let mut rb = name.as_bytes().to_vec();
    rb.push(0);
    rb.extend_from_slice(&id.to_le_bytes());
    rb.extend_from_slice(&(-1i32).to_le_bytes()); // no parent
    rb.extend_from_slice(&[0u8; 12]); // pivot offset
    if version >= NatNetVersion::new(4, 2) {
        rb.extend_from_slice(&[0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x80, 0x3f]); // identity
    }
    rb.extend_from_slice(&0i32.to_le_bytes()); // no markers
    dataset(1, rb);
    packet(NAT_MODELDEF, &p)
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

/// The stand-in's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct NatNetTxConfig {
    /// The command socket's address (Motive: port 1510; port 0 picks one).
    pub command: SocketAddr,
    /// Multicast destination (group and data port); `None` streams unicast to connected clients.
    pub multicast: Option<SocketAddrV4>,
    /// The interface multicast leaves through (127.0.0.1 keeps it on this machine).
    pub interface: Ipv4Addr,
    /// Bitstream version.
    pub version: NatNetVersion,
    /// The rigid body's streaming id.
    pub body_id: i32,
    /// The rigid body's name in the model definitions.
    pub body_name: String,
    /// NED → Motive mapping (the inverse of the ground's).
    pub map: AxisMap,
}

/// What the stand-in counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TxCounts {
    /// NAT_CONNECT requests answered.
    pub connects: u64,
    /// NAT_KEEPALIVE messages.
    pub keep_alives: u64,
    /// NAT_MODELDEF replies.
    pub modeldefs: u64,
    /// Frames sent (one per destination).
    pub frames_sent: u64,
}

/// The Motive stand-in: a command socket and the frames.
#[derive(Debug)]
pub struct NatNetTx {
    cmd: UdpSocket,
    mc: Option<(UdpSocket, SocketAddrV4)>,
    clients: Vec<(SocketAddr, Duration)>,
    cfg: NatNetTxConfig,
    frame: i32,
    counts: TxCounts,
}

impl NatNetTx {
    /// Binds the command socket and, for multicast, a sender on the interface.
    pub fn new(cfg: NatNetTxConfig) -> std::io::Result<Self> {
        let cmd = UdpSocket::bind(cfg.command)?;
        cmd.set_nonblocking(true)?;
        let mc = match cfg.multicast {
            Some(to) => {
                use socket2::{Domain, Protocol, Socket, Type};
                let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
                s.set_multicast_if_v4(&cfg.interface)?;
                s.set_multicast_loop_v4(true)?;
                // One hop: never past the first router even on a real interface.
                s.set_multicast_ttl_v4(1)?;
                s.bind(&SocketAddrV4::new(cfg.interface, 0).into())?;
                Some((s.into(), to))
            }
            None => None,
        };
        Ok(Self {
            cmd,
            mc,
            clients: Vec::new(),
            cfg,
            frame: 0,
            counts: TxCounts::default(),
        })
    }

    /// Where clients connect (the ground's `--natnet-server`).
    pub fn command_addr(&self) -> std::io::Result<SocketAddr> {
        self.cmd.local_addr()
    }

    /// The counters.
    pub fn counts(&self) -> TxCounts {
        self.counts
    }

    /// The unicast clients currently streamed to.
    pub fn clients(&self) -> Vec<SocketAddr> {
        self.clients.iter().map(|c| c.0).collect()
    }

    fn streaming(&self) -> Streaming {
        Streaming {
            version: self.cfg.version,
            data_port: self.cfg.multicast.map(|m| m.port()).unwrap_or(1511),
            multicast: self.cfg.multicast.map(|m| *m.ip()),
        }
    }

    fn touch(&mut self, from: SocketAddr, now: Duration) {
        match self.clients.iter_mut().find(|c| c.0 == from) {
            Some(c) => c.1 = now,
            None => self.clients.push((from, now)),
        }
    }

    /// Answers every waiting command at `now` and forgets silent unicast clients.
    pub fn poll_commands(&mut self, now: Duration) {
        let mut buf = [0u8; 1024];
        while let Ok((n, from)) = self.cmd.recv_from(&mut buf) {
            if n < 4 {
                continue;
            }
            let id = u16::from_le_bytes([buf[0], buf[1]]);
            let reply = match id {
                NAT_CONNECT => {
                    self.counts.connects += 1;
                    self.touch(from, now);
                    Some(encode_server_info(&self.streaming()))
                }
                NAT_KEEPALIVE => {
                    self.counts.keep_alives += 1;
                    self.touch(from, now);
                    None
                }
                NAT_REQUEST_MODELDEF => {
                    self.counts.modeldefs += 1;
                    self.touch(from, now);
                    Some(encode_modeldef(
                        &self.cfg.body_name,
                        self.cfg.body_id,
                        self.cfg.version,
                    ))
                }
                NAT_DISCONNECT => {
                    self.clients.retain(|c| c.0 != from);
                    None
                }
                NAT_REQUEST => {
                    // The one query clients make on connect; every other command is Motive's own.
                    let cmd = &buf[4..n];
                    if cmd.starts_with(b"Bitstream") && !cmd.contains(&b',') {
                        let v = format!("Bitstream,{}\0", self.cfg.version);
                        Some(packet(NAT_RESPONSE, v.as_bytes()))
                    } else {
                        Some(packet(NAT_UNRECOGNIZED_REQUEST, &[]))
                    }
                }
                _ => Some(packet(NAT_UNRECOGNIZED_REQUEST, &[])),
            };
            if let Some(r) = reply {
                let _ = self.cmd.send_to(&r, from);
            }
        }
        self.clients
            .retain(|c| now.saturating_sub(c.1) <= CLIENT_TIMEOUT);
    }

    /// Sends one frame with the vehicle at `pos_ned` [m] with attitude `att_ned`, captured at
    /// `times.capture` and sent at `times.transmit`; returns the number of destinations.
    pub fn send(
        &mut self,
        times: TxTimes,
        pos_ned: &Vector3<f64>,
        att_ned: &UnitQuaternion<f64>,
    ) -> std::io::Result<usize> {
        self.frame = self.frame.wrapping_add(1);
        let body = ned_to_motive(&self.cfg.map, self.cfg.body_id, pos_ned, att_ned);
        let pkt = encode_frame(self.frame, times, &[body], self.cfg.version);
        let mut sent = 0;
        if let Some((s, to)) = &self.mc {
            s.send_to(&pkt, to)?;
            sent += 1;
        } else {
            for (c, _) in &self.clients {
                // A client that went away is its problem, not the stream's.
                if self.cmd.send_to(&pkt, c).is_ok() {
                    sent += 1;
                }
            }
        }
        self.counts.frames_sent += sent as u64;
        Ok(sent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ground::pose::natnet::command::{parse_modeldef, parse_server_info, split};
    use ground::pose::natnet::parse_frame;

    fn times() -> TxTimes {
        TxTimes {
            capture: Duration::from_millis(12_500),
            transmit: Duration::from_micros(12_505_500),
        }
    }

    #[test]
    fn the_ground_parser_reads_back_what_we_emit_in_every_layout() {
        let map = AxisMap::default();
        let pos = Vector3::new(0.3, -0.7, -1.1);
        let att = UnitQuaternion::from_euler_angles(0.05, -0.1, 1.3);
        for version in [NatNetVersion::V3, NatNetVersion::V40, NatNetVersion::V41] {
            let body = ned_to_motive(&map, 5, &pos, &att);
            let pkt = encode_frame(42, times(), &[body], version);
            // The header counts the whole payload, end-of-data tag included.
            assert_eq!(
                usize::from(u16::from_le_bytes([pkt[2], pkt[3]])),
                pkt.len() - 4
            );
            assert_eq!(&pkt[pkt.len() - 4..], &[0, 0, 0, 0]);
            let f = parse_frame(&pkt, version).expect("parses");
            assert!(f.has_eod);
            assert_eq!(f.frame_number, 42);
            let b = f.body(5).expect("body 5");
            assert!(b.tracking_valid);
            let (p, psi) = map.to_ned(b);
            assert!((p - pos).norm() < 1e-6, "{p} vs {pos}");
            assert!((psi - 1.3).abs() < 1e-5, "psi {psi}");
            let l = f.stamps.system_latency(CLOCK_HZ).expect("stamped");
            assert!((l - 0.0055).abs() < 1e-9, "latency {l}");
            assert_eq!(
                f.stamps.timestamp, 3612.5,
                "host clock: 1 h uptime + 12.5 s"
            );
        }
    }

    #[test]
    fn a_frame_captured_at_simulated_t0_is_stamped() {
        let map = AxisMap::default();
        let body = ned_to_motive(&map, 1, &Vector3::zeros(), &UnitQuaternion::identity());
        let t0 = TxTimes {
            capture: Duration::ZERO,
            transmit: Duration::from_millis(10),
        };
        let f = parse_frame(
            &encode_frame(0, t0, &[body], NatNetVersion::V41),
            NatNetVersion::V41,
        )
        .expect("parses");
        let l = f.stamps.system_latency(CLOCK_HZ).expect("stamped at t = 0");
        assert!((l - 0.010).abs() < 1e-9, "latency {l}");
    }

    #[test]
    fn server_info_and_modeldef_read_back() {
        let s = Streaming {
            version: NatNetVersion::V41,
            data_port: 1511,
            multicast: Some(Ipv4Addr::new(239, 255, 42, 99)),
        };
        let (id, payload) = split_owned(&encode_server_info(&s));
        assert_eq!(id, 1);
        let i = parse_server_info(&payload).expect("server info");
        assert_eq!(i.natnet_version, NatNetVersion::V41);
        assert_eq!(i.clock_hz, Some(CLOCK_HZ));
        assert_eq!(i.multicast, s.multicast);
        for v in [
            NatNetVersion::V3,
            NatNetVersion::V41,
            NatNetVersion::new(4, 2),
        ] {
            let (id, payload) = split_owned(&encode_modeldef("quad", 7, v));
            assert_eq!(id, 5);
            let bodies = parse_modeldef(&payload, v).expect("modeldef");
            assert_eq!(bodies.len(), 1);
            assert_eq!((bodies[0].name.as_str(), bodies[0].id), ("quad", 7));
        }
    }

    fn split_owned(p: &[u8]) -> (u16, Vec<u8>) {
        let (id, payload) = split(p).expect("whole message");
        (id, payload.to_vec())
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
    fn unicast_goes_to_connected_clients_until_they_fall_silent() {
        let mut tx = NatNetTx::new(NatNetTxConfig {
            command: "127.0.0.1:0".parse().expect("addr"),
            multicast: None,
            interface: Ipv4Addr::LOCALHOST,
            version: NatNetVersion::V41,
            body_id: 3,
            body_name: "quad".into(),
            map: AxisMap::default(),
        })
        .expect("tx");
        let client = UdpSocket::bind("127.0.0.1:0").expect("bind");
        client
            .set_read_timeout(Some(Duration::from_secs(2)))
            .expect("timeout");
        let pos = Vector3::new(0.0, 0.0, -1.0);
        let att = UnitQuaternion::identity();
        assert_eq!(tx.send(times(), &pos, &att).expect("send"), 0);
        client
            .send_to(b"\x00\x00\x05\x00Ping\0", tx.command_addr().expect("addr"))
            .expect("connect");
        let mut buf = [0u8; 2048];
        // The reply needs the stand-in to poll; poll until it is there.
        let n = loop {
            tx.poll_commands(Duration::from_secs(1));
            client.set_nonblocking(true).expect("nb");
            if let Ok(n) = client.recv(&mut buf) {
                break n;
            }
            std::thread::sleep(Duration::from_millis(1));
        };
        client.set_nonblocking(false).expect("blocking");
        assert_eq!(u16::from_le_bytes([buf[0], buf[1]]), 1, "NAT_SERVERINFO");
        assert_eq!(n, 4 + 279);
        assert_eq!(tx.send(times(), &pos, &att).expect("send"), 1);
        let n = client.recv(&mut buf).expect("frame");
        let f = parse_frame(&buf[..n], NatNetVersion::V41).expect("parse");
        assert_eq!(f.frame_number, 2);
        assert_eq!(f.body(3).expect("body").pos, [0.0, 1.0, 0.0]);
        // No keep-alive for longer than the timeout: dropped.
        tx.poll_commands(Duration::from_secs(1) + CLIENT_TIMEOUT + Duration::from_millis(1));
        assert!(tx.clients().is_empty());
        assert_eq!(tx.counts().connects, 1);
    }

    #[test]
    fn multicast_leaves_through_loopback_and_server_info_says_so() {
        let group = Ipv4Addr::new(239, 255, 42, 99);
        let port = UdpSocket::bind("127.0.0.1:0")
            .and_then(|s| s.local_addr())
            .expect("port")
            .port();
        let rx = ground::pose::natnet::source::multicast_socket(group, port, Ipv4Addr::LOCALHOST)
            .expect("join on loopback");
        rx.set_read_timeout(Some(Duration::from_secs(2)))
            .expect("timeout");
        let mut tx = NatNetTx::new(NatNetTxConfig {
            command: "127.0.0.1:0".parse().expect("addr"),
            multicast: Some(SocketAddrV4::new(group, port)),
            interface: Ipv4Addr::LOCALHOST,
            version: NatNetVersion::V3,
            body_id: 2,
            body_name: "quad".into(),
            map: AxisMap::default(),
        })
        .expect("tx");
        let pos = Vector3::new(0.0, 0.0, -1.0);
        assert_eq!(
            tx.send(times(), &pos, &UnitQuaternion::identity())
                .expect("send"),
            1
        );
        let mut buf = [0u8; 2048];
        let (n, from) = rx.recv_from(&mut buf).expect("the group gets the frame");
        assert_eq!(from.ip(), std::net::IpAddr::V4(Ipv4Addr::LOCALHOST));
        let f = parse_frame(&buf[..n], NatNetVersion::V3).expect("parse");
        assert_eq!(f.body(2).expect("body").pos, [0.0, 1.0, 0.0]);
        let info = encode_server_info(&tx.streaming());
        let i = parse_server_info(&info[4..]).expect("info");
        assert_eq!((i.multicast, i.data_port), (Some(group), Some(port)));
    }
}
