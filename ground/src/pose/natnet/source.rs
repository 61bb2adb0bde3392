//! The NatNet pose source: the sockets around a [`Session`].
//!
//! With `server` set (Motive's command address) the ground connects the way NaturalPoint's clients do:
//! a command socket on an ephemeral port sends `NAT_CONNECT`, reads `NAT_SERVERINFO` (version, clock,
//! unicast or multicast), asks for the model definitions when the rigid body is chosen by name, and in
//! unicast keeps the connection alive; Motive then sends the frames to that socket. In multicast the
//! frames come on a data socket bound to the group and port, joined on the configured interface only.
//! Without a server the ground only listens on `bind` (and the group, if configured), believing the
//! first sender of a valid frame.
//!
//! The data socket sets SO_REUSEADDR and SO_REUSEPORT, so Motive's own sample client or another
//! listener can share port 1511 on the same PC (every multicast listener gets every frame).

use core::time::Duration;
use std::io::ErrorKind;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::time::Instant;

use socket2::{Domain, Protocol, Socket, Type};

use super::AxisMap;
use super::session::{NatNetStats, Session, SessionConfig};
use super::version::NatNetVersion;
use crate::pose::sim_pose_wire::StatusDatagram;
use crate::pose::{PoseError, PoseSample, PoseSource, recv_with_timeout};

/// How to receive NatNet frames.
#[derive(Debug, Clone, PartialEq)]
pub struct NatNetSettings {
    /// Local address of the data socket (Motive's data port is 1511); used for multicast, and for
    /// unicast only when no server is configured.
    pub bind: SocketAddr,
    /// Multicast group to join (Motive's default 239.255.42.99); with a server, the server's reply
    /// decides.
    pub multicast: Option<Ipv4Addr>,
    /// Local interface for the multicast join and the command socket (127.0.0.1 in tests, the lab
    /// network's address otherwise). 0.0.0.0: the interface facing the server, or, with no server,
    /// the OS's choice (with a warning).
    pub interface: Ipv4Addr,
    /// Motive's command address (`192.168.1.10:1510`); `None` to only listen.
    pub server: Option<SocketAddr>,
    /// Frame layout to assume; `None` takes the server's.
    pub version: Option<NatNetVersion>,
    /// Streaming id of the vehicle's rigid body in Motive.
    pub rigid_body_id: i32,
    /// Or its name in Motive (needs a server).
    pub rigid_body_name: Option<String>,
    /// Motive → NED axis mapping.
    pub axis_map: AxisMap,
    /// Latency when a frame has no usable stamps [s].
    pub latency: Duration,
    /// Where to send [`StatusDatagram`]s (a sim-link emitting NatNet listens there); `None` to not send.
    pub status_to: Option<SocketAddr>,
}

/// A UDP socket for the multicast group, sharing the port, joined on `interface` only.
pub fn multicast_socket(
    group: Ipv4Addr,
    port: u16,
    interface: Ipv4Addr,
) -> std::io::Result<UdpSocket> {
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
    s.set_reuse_address(true)?;
    s.set_reuse_port(true)?;
    // Bound to the group, the socket gets only datagrams sent to the group: a unicast datagram to
    // port 1511 from anyone on the network never reaches it.
    s.bind(&SocketAddrV4::new(group, port).into())?;
    s.join_multicast_v4(&group, &interface)?;
    // Linux delivers a group's datagrams to every socket bound to it once any socket on the host
    // joined it on any interface; only this socket's own join (on `interface`) should count.
    #[cfg(target_os = "linux")]
    s.set_multicast_all_v4(false)?;
    Ok(s.into())
}

/// The local address the OS routes to `server` from (no datagram is sent).
fn interface_towards(server: SocketAddr) -> Option<Ipv4Addr> {
    let probe = UdpSocket::bind((Ipv4Addr::UNSPECIFIED, 0)).ok()?;
    probe.connect(server).ok()?;
    match probe.local_addr().ok()?.ip() {
        std::net::IpAddr::V4(ip) if !ip.is_unspecified() => Some(ip),
        _ => None,
    }
}

/// A unicast UDP socket with SO_REUSEADDR (a unicast datagram goes to one socket only, so sharing a
/// unicast port is never useful; the flag only lets a restart rebind at once).
fn unicast_socket(addr: SocketAddr) -> std::io::Result<UdpSocket> {
    let s = Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP))?;
    s.set_reuse_address(true)?;
    s.bind(&addr.into())?;
    Ok(s.into())
}

/// Pose from OptiTrack Motive over NatNet.
#[derive(Debug)]
pub struct NatNetSource {
    session: Session,
    cfg: NatNetSettings,
    /// Command socket (with a server): commands, replies, and the frames in unicast.
    cmd: Option<UdpSocket>,
    /// Data socket: the multicast group, or `bind` when only listening.
    data: Option<UdpSocket>,
    /// The group `data` is joined to.
    group: Option<(Ipv4Addr, u16)>,
    epoch: Instant,
    join_failed: bool,
    buf: Vec<u8>,
}

impl NatNetSource {
    /// Opens the sockets (the server is contacted on the first receive).
    pub fn open(mut cfg: NatNetSettings) -> Result<Self, PoseError> {
        if cfg.interface.is_unspecified()
            && let Some(ip) = cfg.server.and_then(interface_towards)
        {
            // The interface this PC reaches Motive through is the one its stream arrives on.
            cfg.interface = ip;
        }
        if cfg.interface.is_unspecified() && cfg.multicast.is_some() {
            tracing::warn!(
                "NatNet: pose.interface is 0.0.0.0, so the OS picks the interface for the multicast \
                 join; set it to this PC's address on the Motive network"
            );
        }
        let cmd = match cfg.server {
            Some(_) => Some(UdpSocket::bind((cfg.interface, 0))?),
            None => None,
        };
        let mut src = Self {
            session: Session::new(SessionConfig {
                server: cfg.server,
                version: cfg.version,
                rigid_body_id: cfg.rigid_body_id,
                rigid_body_name: cfg.rigid_body_name.clone(),
                axis_map: cfg.axis_map,
                fallback_latency: cfg.latency,
            }),
            cmd,
            data: None,
            group: None,
            epoch: Instant::now(),
            join_failed: false,
            buf: vec![0; 65_536],
            cfg,
        };
        match (src.cfg.multicast, src.cfg.server) {
            (Some(g), _) => src.join(g, src.cfg.bind.port())?,
            (None, None) => src.data = Some(unicast_socket(src.cfg.bind)?),
            // Unicast or multicast: the server's reply says.
            (None, Some(_)) => {}
        }
        Ok(src)
    }

    fn join(&mut self, group: Ipv4Addr, port: u16) -> Result<(), PoseError> {
        self.data = Some(multicast_socket(group, port, self.cfg.interface)?);
        self.group = Some((group, port));
        Ok(())
    }

    /// The command socket's local address (unicast frames arrive there).
    pub fn command_addr(&self) -> Option<SocketAddr> {
        self.cmd.as_ref().and_then(|s| s.local_addr().ok())
    }

    /// The counters.
    pub fn stats(&self) -> NatNetStats {
        self.session.stats()
    }

    /// The connection state.
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Frames in which the rigid body was missing or flagged untracked.
    pub fn untracked(&self) -> u64 {
        let s = self.session.stats();
        s.untracked + s.unknown_id
    }

    fn now(&self) -> Duration {
        self.epoch.elapsed()
    }

    /// Sends what the session has due and follows the server's multicast group.
    fn maintain(&mut self) {
        let now = self.now();
        if let (Some(cmd), Some(server)) = (&self.cmd, self.cfg.server) {
            while let Some(msg) = self.session.poll_transmit(now) {
                if let Err(e) = cmd.send_to(&msg, server) {
                    tracing::debug!("NatNet command to {server}: {e}");
                    break;
                }
            }
        }
        if let Some((g, port)) = self.session.multicast() {
            let port = port.unwrap_or(self.cfg.bind.port());
            if self.group != Some((g, port)) && !self.join_failed {
                if let Some(c) = self.cfg.multicast.filter(|&c| c != g) {
                    tracing::warn!(
                        "NatNet: pose.multicast is {c} but Motive streams to {g}; joining {g}"
                    );
                }
                match self.join(g, port) {
                    Ok(()) => tracing::info!(
                        "NatNet: joined {g}:{port} on interface {}",
                        self.cfg.interface
                    ),
                    Err(e) => {
                        self.join_failed = true;
                        tracing::error!(
                            "NatNet: cannot join {g}:{port} on {}: {e}",
                            self.cfg.interface
                        );
                    }
                }
            }
        }
        let where_ = self.describe();
        if let Some(w) = self.session.diagnose(now, &where_) {
            tracing::warn!("NatNet: {w}");
        }
    }
}

fn try_recv(sock: &UdpSocket, buf: &mut [u8]) -> Result<Option<(usize, SocketAddr)>, PoseError> {
    match sock.recv_from(buf) {
        Ok(r) => Ok(Some(r)),
        Err(e)
            if matches!(
                e.kind(),
                ErrorKind::WouldBlock | ErrorKind::Interrupted | ErrorKind::ConnectionRefused
            ) =>
        {
            Ok(None)
        }
        Err(e) => Err(e.into()),
    }
}

impl PoseSource for NatNetSource {
    fn recv(&mut self, timeout: Duration) -> Result<Option<PoseSample>, PoseError> {
        self.maintain();
        let got = match (&self.cmd, &self.data) {
            (Some(cmd), Some(data)) => {
                // Replies (and unicast frames) first without waiting, then wait on the data port.
                cmd.set_nonblocking(true)?;
                let r = try_recv(cmd, &mut self.buf);
                cmd.set_nonblocking(false)?;
                match r? {
                    Some(r) => Some(r),
                    None => recv_with_timeout(data, &mut self.buf, timeout)?,
                }
            }
            (Some(s), None) | (None, Some(s)) => recv_with_timeout(s, &mut self.buf, timeout)?,
            (None, None) => None,
        };
        let Some((n, from)) = got else {
            return Ok(None);
        };
        let now = self.now();
        Ok(self.session.handle_datagram(&self.buf[..n], from, now))
    }

    fn report_status(&mut self, status: &StatusDatagram) {
        if let (Some(to), Some(s)) = (self.cfg.status_to, self.data.as_ref().or(self.cmd.as_ref()))
        {
            let _ = s.send_to(&status.encode(), to);
        }
    }

    fn rejected(&self) -> u64 {
        self.session.stats().rejected
    }

    fn natnet_stats(&self) -> Option<NatNetStats> {
        Some(self.session.stats())
    }

    fn describe(&self) -> String {
        let body = match &self.cfg.rigid_body_name {
            Some(n) => format!("rigid body {n:?}"),
            None => format!("rigid body {}", self.cfg.rigid_body_id),
        };
        let mut s = format!("NatNet {body}");
        if let Some(server) = self.cfg.server {
            s += &format!(" from server {server}");
            if let Some(a) = self.command_addr() {
                s += &format!(" (command socket {a})");
            }
        }
        match (self.group, &self.data) {
            (Some((g, p)), _) => s += &format!(" multicast {g}:{p} on {}", self.cfg.interface),
            (None, Some(d)) => {
                if let Ok(a) = d.local_addr() {
                    s += &format!(" on udp {a} (unicast)");
                }
            }
            (None, None) => s += " (unicast)",
        }
        s
    }
}
