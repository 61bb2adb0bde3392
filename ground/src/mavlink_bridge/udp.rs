//! The bridge's socket: a non-blocking UDP socket, and [`MavlinkUdp::pump`], which the daemon calls
//! once per loop pass to run [`Bridge`] against its [`Station`]. Nothing here blocks, so a GCS that
//! floods or vanishes cannot hold up the control loop: at most [`MAX_DATAGRAMS_PER_PASS`] datagrams
//! are read per pass, and a failed send is counted and dropped.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use super::bridge::{Bridge, BridgeConfig};
use super::codec;
use super::params::ParamTable;
use super::view::StationView;
use super::{ArmAuthority, Endpoint, MavlinkConfig};
use crate::config::Config;
use crate::station::Station;

/// Datagrams read per pass at most (the loop runs every ≤ 5 ms).
pub const MAX_DATAGRAMS_PER_PASS: usize = 32;

/// The bridge and its socket.
pub struct MavlinkUdp {
    sock: UdpSocket,
    endpoint: Endpoint,
    peer: Option<SocketAddr>,
    bridge: Bridge,
    rx: Vec<u8>,
    tx: Vec<u8>,
    send_errors: u64,
    warned: bool,
}

impl MavlinkUdp {
    /// Opens the socket for `cfg.mavlink` (which must have a url) with the ground's settings.
    pub fn open(cfg: &Config) -> Result<Self, String> {
        let m: &MavlinkConfig = &cfg.mavlink;
        let url = m.url.as_deref().ok_or("mavlink: no url")?;
        let endpoint = Endpoint::parse(url)?;
        let (bind, peer) = match endpoint {
            Endpoint::SendTo(to) => {
                let any: SocketAddr = if to.is_ipv4() {
                    ([0, 0, 0, 0], 0).into()
                } else {
                    (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
                };
                (any, Some(to))
            }
            Endpoint::Listen(at) => (at, None),
        };
        let sock = UdpSocket::bind(bind).map_err(|e| format!("mavlink {url}: bind {bind}: {e}"))?;
        sock.set_nonblocking(true)
            .map_err(|e| format!("mavlink {url}: {e}"))?;
        let station = cfg.station();
        let bridge = Bridge::new(
            BridgeConfig {
                system_id: m.system_id,
                gcs_arms: m.arm == ArmAuthority::Gcs,
                touchdown_height: cfg.mission.touchdown_height_m,
                pose_timeout: station.pose_timeout,
                ..BridgeConfig::default()
            },
            ParamTable::new(&cfg.gains, &cfg.mission),
        );
        Ok(Self {
            sock,
            endpoint,
            peer,
            bridge,
            rx: vec![0; 2048],
            tx: Vec::with_capacity(512),
            send_errors: 0,
            warned: false,
        })
    }

    /// The local address (for the log; a GCS in `udpin` mode connects to it).
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    /// One line for the daemon's start-up log.
    pub fn describe(&self) -> String {
        let local = self
            .local_addr()
            .map(|a| a.to_string())
            .unwrap_or_else(|_| "?".into());
        match self.endpoint {
            Endpoint::SendTo(to) => format!("MAVLink to {to} (from {local})"),
            Endpoint::Listen(_) => format!("MAVLink listening on {local}"),
        }
    }

    /// Reads what GCSs sent (passing their commands to `station`), runs the bridge at `now`, sends.
    pub fn pump(&mut self, station: &mut Station, now: Duration) {
        for _ in 0..MAX_DATAGRAMS_PER_PASS {
            let (n, from) = match self.sock.recv_from(&mut self.rx) {
                Ok(v) => v,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                // ICMP port-unreachable from an earlier send shows up here on Linux: not fatal.
                Err(_) => break,
            };
            if matches!(self.endpoint, Endpoint::Listen(_)) {
                self.peer = Some(from);
            }
            for (header, msg) in codec::decode_datagram(&self.rx[..n]) {
                let view = StationView::of(station, now);
                if let Some(req) = self.bridge.handle_message(&header, &msg, &view, now) {
                    tracing::info!("mavlink: {req:?} requested by GCS {}", header.system_id);
                    req.apply(station, now);
                }
            }
        }
        self.bridge.update(&StationView::of(station, now), now);
        while let Some((header, msg)) = self.bridge.poll_transmit() {
            let Some(peer) = self.peer else {
                continue;
            };
            self.tx.clear();
            codec::encode(header, &msg, &mut self.tx);
            if let Err(e) = self.sock.send_to(&self.tx, peer) {
                self.send_errors += 1;
                if !self.warned && e.kind() != io::ErrorKind::ConnectionRefused {
                    self.warned = true;
                    tracing::warn!(
                        "mavlink: sending to {peer} failed ({e}); dropping, carrying on"
                    );
                }
            }
        }
    }
}
