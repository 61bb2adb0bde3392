//! The NatNet client's state, sans-IO: what to send on the command channel and when, which sender's
//! frames to believe, the bitstream version and clock from `NAT_SERVERINFO`, the rigid body chosen by
//! id or by name, the per-frame latency, the counters, and the warning that names the likely cause
//! when frames arrive but no pose comes out. Time is passed in; [`super::source`] does the sockets.

use core::time::Duration;
use std::collections::BTreeSet;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};

use super::AxisMap;
use super::command::{
    self, BodyDescription, NAT_MODELDEF, NAT_SERVERINFO, ServerInfo, parse_modeldef,
    parse_server_info,
};
use super::frame::{MESSAGE_FRAME_OF_DATA, NatNetError, parse_frame};
use super::version::NatNetVersion;
use crate::pose::PoseSample;

/// How often `NAT_CONNECT` is repeated until Motive answers, and how often a unicast client sends
/// `NAT_KEEPALIVE` (NaturalPoint's sample clients send one at least every 2 s) [s].
pub const COMMAND_PERIOD: Duration = Duration::from_secs(1);
/// Silence from a connected server after which the client connects again (Motive restarted) [s].
pub const RECONNECT_AFTER: Duration = Duration::from_secs(3);
/// How often the diagnosis runs while no pose comes out [s].
pub const DIAGNOSIS_PERIOD: Duration = Duration::from_secs(5);
/// Distinct rigid-body ids or senders remembered for a warning [entries].
const SEEN_CAP: usize = 16;

/// What the session needs to know.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    /// Motive's command address (port 1510); `None` to only listen (no version, clock or unicast).
    pub server: Option<SocketAddr>,
    /// The bitstream version to assume; `None` takes it from `NAT_SERVERINFO` (4.1 when listening
    /// only). With a server the server's version wins, with a warning if they differ.
    pub version: Option<NatNetVersion>,
    /// Streaming id of the vehicle's rigid body (used unless `rigid_body_name` is set).
    pub rigid_body_id: i32,
    /// Name of the vehicle's rigid body in Motive, resolved through `NAT_REQUEST_MODELDEF`.
    pub rigid_body_name: Option<String>,
    /// Motive → NED.
    pub axis_map: AxisMap,
    /// Latency assumed when a frame carries no usable stamps or the clock is unknown [s].
    pub fallback_latency: Duration,
}

/// The counters that go into the ground's summary JSON (`natnet` object).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct NatNetStats {
    /// The server's command address, if one is configured.
    pub server: Option<String>,
    /// "Motive 2.1.0.0" as `NAT_SERVERINFO` named it.
    pub server_app: Option<String>,
    /// The bitstream version in use.
    pub natnet_version: Option<NatNetVersion>,
    /// The server's clock [ticks/s].
    pub clock_hz: Option<u64>,
    /// The streaming id flown on (resolved from the name if one was configured).
    pub rigid_body_id: Option<i32>,
    /// Frames of data from the accepted sender that parsed [frames].
    pub frames: u64,
    /// Frames that did not parse with the version in use (or carried a non-finite pose) [frames].
    pub rejected: u64,
    /// Frames with the rigid body flagged untracked [frames].
    pub untracked: u64,
    /// Frames without the rigid body's id [frames].
    pub unknown_id: u64,
    /// Frames while the rigid body's name was not resolved yet [frames].
    pub unresolved_name: u64,
    /// Datagrams from any sender but the server (or, listening only, the first sender) [datagrams].
    pub foreign: u64,
    /// Frames that came before the version was known [frames].
    pub before_server_info: u64,
    /// Poses whose latency came from the frame's stamps [poses].
    pub latency_from_stamps: u64,
    /// Poses that used the configured latency_ms [poses].
    pub latency_fallback: u64,
    /// Mean latency of the stamped poses [ms].
    pub latency_ms_mean: Option<f64>,
    /// Largest latency of the stamped poses [ms].
    pub latency_ms_max: Option<f64>,
    /// Frames that ended with the end-of-data tag [frames].
    pub frames_with_eod: u64,
    /// Rigid-body ids seen in the frames (at most 16).
    pub bodies_seen: Vec<i32>,
}

/// Counts since the last diagnosis.
#[derive(Debug, Default, Clone)]
struct Window {
    datagrams: u64,
    poses: u64,
    frames: u64,
    rejected: u64,
    untracked: u64,
    unknown_id: u64,
    unresolved: u64,
    foreign: u64,
    early: u64,
    foreign_senders: BTreeSet<IpAddr>,
    bodies: BTreeSet<i32>,
    last_error: Option<NatNetError>,
    parses_as: Option<NatNetVersion>,
}

/// The client's state.
#[derive(Debug)]
pub struct Session {
    cfg: SessionConfig,
    info: Option<ServerInfo>,
    version: Option<NatNetVersion>,
    body_id: Option<i32>,
    described: Vec<BodyDescription>,
    /// The only sender whose datagrams count: the server, or the first sender of a valid frame.
    accepted: Option<IpAddr>,
    connects_sent: u32,
    next_command: Duration,
    last_from_server: Option<Duration>,
    modeldef_due: bool,
    next_diagnosis: Option<Duration>,
    window: Window,
    stats: NatNetStats,
    latency_sum_ms: f64,
}

impl Session {
    /// A session that has sent nothing yet.
    pub fn new(cfg: SessionConfig) -> Self {
        let version = match cfg.server {
            Some(_) => cfg.version,
            None => Some(cfg.version.unwrap_or(NatNetVersion::V41)),
        };
        let body_id = cfg.rigid_body_name.is_none().then_some(cfg.rigid_body_id);
        let stats = NatNetStats {
            server: cfg.server.map(|s| s.to_string()),
            natnet_version: version,
            rigid_body_id: body_id,
            ..NatNetStats::default()
        };
        Self {
            accepted: cfg.server.map(|s| s.ip()),
            modeldef_due: cfg.rigid_body_name.is_some(),
            cfg,
            info: None,
            version,
            body_id,
            described: Vec::new(),
            connects_sent: 0,
            next_command: Duration::ZERO,
            last_from_server: None,
            next_diagnosis: None,
            window: Window::default(),
            stats,
            latency_sum_ms: 0.0,
        }
    }

    /// The server's reply, once it came.
    pub fn server_info(&self) -> Option<&ServerInfo> {
        self.info.as_ref()
    }

    /// The version frames are parsed with (`None` until the server says).
    pub fn version(&self) -> Option<NatNetVersion> {
        self.version
    }

    /// The rigid body flown on (`None` while its name is unresolved).
    pub fn body_id(&self) -> Option<i32> {
        self.body_id
    }

    /// The counters.
    pub fn stats(&self) -> NatNetStats {
        let mut s = self.stats.clone();
        s.bodies_seen.sort_unstable();
        s
    }

    /// The group and port to listen on when the server streams multicast.
    pub fn multicast(&self) -> Option<(Ipv4Addr, Option<u16>)> {
        let i = self.info.as_ref()?;
        Some((i.multicast?, i.data_port))
    }

    fn unicast(&self) -> bool {
        self.info.as_ref().is_some_and(|i| i.multicast.is_none())
    }

    /// The next command-channel message to send to the server at `now`, if one is due.
    pub fn poll_transmit(&mut self, now: Duration) -> Option<Vec<u8>> {
        self.cfg.server?;
        if now < self.next_command {
            return None;
        }
        let silent = self
            .last_from_server
            .is_none_or(|t| now.saturating_sub(t) > RECONNECT_AFTER);
        let msg = if self.info.is_none() || silent {
            self.connects_sent += 1;
            command::connect()
        } else if self.modeldef_due {
            self.modeldef_due = false;
            command::request_modeldef()
        } else if self.unicast() {
            command::keep_alive()
        } else {
            return None;
        };
        self.next_command = now + COMMAND_PERIOD;
        Some(msg)
    }

    /// One datagram from `from` at `now` (data port or command port): a pose if it was a usable
    /// frame for the vehicle.
    pub fn handle_datagram(
        &mut self,
        bytes: &[u8],
        from: SocketAddr,
        now: Duration,
    ) -> Option<PoseSample> {
        self.next_diagnosis.get_or_insert(now + DIAGNOSIS_PERIOD);
        self.window.datagrams += 1;
        if self.accepted.is_some_and(|a| a != from.ip()) {
            self.stats.foreign += 1;
            self.window.foreign += 1;
            if self.window.foreign_senders.len() < SEEN_CAP {
                self.window.foreign_senders.insert(from.ip());
            }
            return None;
        }
        let Some((id, payload)) = command::split(bytes) else {
            // Shorter than its header, or than the length the header claims.
            self.stats.rejected += 1;
            self.window.rejected += 1;
            self.window.last_error = Some(NatNetError::Truncated(bytes.len()));
            return None;
        };
        if self.cfg.server.is_some() {
            self.last_from_server = Some(now);
        }
        match id {
            NAT_SERVERINFO if self.cfg.server.is_some() => {
                self.on_server_info(payload);
                None
            }
            NAT_MODELDEF if self.cfg.server.is_some() => {
                self.model_definitions(payload);
                None
            }
            MESSAGE_FRAME_OF_DATA => self.frame(bytes, from, now),
            other => {
                tracing::debug!("NatNet message {other} from {from} ignored");
                None
            }
        }
    }

    fn on_server_info(&mut self, payload: &[u8]) {
        let info = match parse_server_info(payload) {
            Ok(i) => i,
            Err(e) => {
                tracing::warn!("NatNet: malformed NAT_SERVERINFO ({e})");
                return;
            }
        };
        if self.info.as_ref() == Some(&info) {
            return; // a reply to a reconnect: nothing changed
        }
        let v = info.natnet_version;
        if v < NatNetVersion::OLDEST {
            tracing::warn!(
                "NatNet: the server streams NatNet {v}, older than 3.0: set Motive's bitstream to 3.0 \
                 or later; frames are not read"
            );
            self.version = None;
        } else {
            if let Some(c) = self.cfg.version.filter(|&c| c != v) {
                tracing::warn!(
                    "NatNet: pose.natnet_version is {c} but the server streams {v}; using {v}"
                );
            }
            self.version = Some(v);
        }
        let a = info.app_version;
        tracing::info!(
            "NatNet: connected to {} {}.{}.{}.{} at {}, bitstream {v}, clock {}, {}",
            info.app_name,
            a[0],
            a[1],
            a[2],
            a[3],
            self.cfg.server.map(|s| s.to_string()).unwrap_or_default(),
            info.clock_hz
                .map(|f| format!("{f} Hz"))
                .unwrap_or_else(|| "unknown (latency_ms is used)".into()),
            match info.multicast {
                Some(g) => format!(
                    "multicast {g}:{}",
                    info.data_port.unwrap_or(command::DATA_PORT)
                ),
                None => "unicast (keep-alive every 1 s)".into(),
            }
        );
        self.stats.server_app = Some(format!(
            "{} {}.{}.{}.{}",
            info.app_name, a[0], a[1], a[2], a[3]
        ));
        self.stats.natnet_version = self.version;
        self.stats.clock_hz = info.clock_hz;
        self.info = Some(info);
        if self.cfg.rigid_body_name.is_some() {
            self.modeldef_due = true;
        }
    }

    fn model_definitions(&mut self, payload: &[u8]) {
        let Some(v) = self.version else { return };
        let Some(name) = self.cfg.rigid_body_name.clone() else {
            return;
        };
        match parse_modeldef(payload, v) {
            Ok(bodies) => {
                let found = bodies.iter().find(|b| b.name == name).map(|b| b.id);
                if found != self.body_id {
                    match found {
                        Some(id) => {
                            tracing::info!("NatNet: rigid body {name:?} has streaming id {id}")
                        }
                        None => tracing::warn!(
                            "NatNet: Motive has no rigid body named {name:?}; it has {}",
                            list_bodies(&bodies)
                        ),
                    }
                }
                self.body_id = found;
                self.stats.rigid_body_id = found;
                self.described = bodies;
            }
            Err(e) => tracing::warn!("NatNet: malformed NAT_MODELDEF ({e})"),
        }
    }

    fn frame(&mut self, bytes: &[u8], from: SocketAddr, now: Duration) -> Option<PoseSample> {
        let Some(v) = self.version else {
            self.stats.before_server_info += 1;
            self.window.early += 1;
            return None;
        };
        let frame = match parse_frame(bytes, v) {
            Ok(f) => f,
            Err(e) => {
                self.stats.rejected += 1;
                self.window.rejected += 1;
                if self.window.parses_as.is_none() {
                    self.window.parses_as = [NatNetVersion::V3, NatNetVersion::V41]
                        .into_iter()
                        .filter(|&alt| alt.has_section_sizes() != v.has_section_sizes())
                        .find(|&alt| parse_frame(bytes, alt).is_ok());
                }
                tracing::debug!("NatNet frame from {from} rejected: {e}");
                self.window.last_error = Some(e);
                return None;
            }
        };
        // Listening only: the first sender of a valid frame is the one believed from now on.
        self.accepted.get_or_insert(from.ip());
        self.stats.frames += 1;
        self.stats.frames_with_eod += u64::from(frame.has_eod);
        self.window.frames += 1;
        for b in &frame.rigid_bodies {
            if self.stats.bodies_seen.len() < SEEN_CAP && !self.stats.bodies_seen.contains(&b.id) {
                self.stats.bodies_seen.push(b.id);
            }
            if self.window.bodies.len() < SEEN_CAP {
                self.window.bodies.insert(b.id);
            }
        }
        if frame.models_changed() && self.cfg.rigid_body_name.is_some() {
            self.modeldef_due = true;
        }
        let Some(id) = self.body_id else {
            self.stats.unresolved_name += 1;
            self.window.unresolved += 1;
            return None;
        };
        let Some(body) = frame.body(id) else {
            self.stats.unknown_id += 1;
            self.window.unknown_id += 1;
            return None;
        };
        if !body.tracking_valid {
            self.stats.untracked += 1;
            self.window.untracked += 1;
            return None;
        }
        let (pos, psi) = self.cfg.axis_map.to_ned(body);
        if !pos.iter().all(|v| v.is_finite()) || !psi.is_finite() {
            self.stats.rejected += 1;
            self.window.rejected += 1;
            return None;
        }
        let stamped = self
            .info
            .as_ref()
            .and_then(|i| i.clock_hz)
            .and_then(|hz| frame.stamps.system_latency(hz));
        let age = match stamped {
            Some(s) => {
                self.stats.latency_from_stamps += 1;
                let ms = s * 1e3;
                self.latency_sum_ms += ms;
                self.stats.latency_ms_mean =
                    Some(self.latency_sum_ms / self.stats.latency_from_stamps as f64);
                self.stats.latency_ms_max = Some(self.stats.latency_ms_max.unwrap_or(0.0).max(ms));
                Duration::from_secs_f64(s)
            }
            None => {
                self.stats.latency_fallback += 1;
                self.cfg.fallback_latency
            }
        };
        self.window.poses += 1;
        let _ = now;
        Some(PoseSample {
            pos,
            psi,
            age,
            frame: u64::from(frame.frame_number.unsigned_abs()),
        })
    }

    /// Every [`DIAGNOSIS_PERIOD`] without a pose: the likely cause, worded for the operator. `None`
    /// while poses come, or before the period is up. `where_` names the sockets for the message when
    /// nothing arrives at all.
    pub fn diagnose(&mut self, now: Duration, where_: &str) -> Option<String> {
        let due = *self.next_diagnosis.get_or_insert(now + DIAGNOSIS_PERIOD);
        if now < due {
            return None;
        }
        self.next_diagnosis = Some(now + DIAGNOSIS_PERIOD);
        let w = std::mem::take(&mut self.window);
        if w.poses > 0 {
            return None;
        }
        let secs = DIAGNOSIS_PERIOD.as_secs();
        let accepted = self
            .accepted
            .map(|a| a.to_string())
            .unwrap_or_else(|| "the first sender".into());
        let id = self.body_id.unwrap_or(self.cfg.rigid_body_id);
        Some(
            if let (Some(server), None) = (self.cfg.server, &self.info) {
                format!(
                    "no NAT_SERVERINFO from the NatNet server {server} ({} NAT_CONNECT sent): is Motive \
                 running with streaming on, and is {} its Local Interface?",
                    self.connects_sent,
                    server.ip()
                )
            } else if w.frames == 0 && w.foreign > 0 {
                format!(
                    "{} NatNet datagrams in {secs} s from {} ignored: only {accepted} is accepted (if \
                 Motive streams from that address, set pose.server to it)",
                    w.foreign,
                    join(w.foreign_senders.iter())
                )
            } else if w.frames == 0 && w.rejected > 0 {
                let v = self.version.map(|v| v.to_string()).unwrap_or_default();
                match w.parses_as {
                    Some(alt) => format!(
                        "{} NatNet frames in {secs} s do not parse as NatNet {v} but do as {alt}: set \
                     pose.natnet_version = \"{alt}\" (Motive 2.x and 3.0 stream the 3.x layout, 3.1+ \
                     4.1), or set pose.server to learn it from Motive",
                        w.rejected
                    ),
                    None => format!(
                        "{} NatNet frames in {secs} s do not parse as NatNet {v} ({})",
                        w.rejected,
                        w.last_error.map(|e| e.to_string()).unwrap_or_default()
                    ),
                }
            } else if w.unresolved > 0 {
                format!(
                    "frames arrive but Motive has no rigid body named {:?}; it has {}",
                    self.cfg.rigid_body_name.as_deref().unwrap_or(""),
                    list_bodies(&self.described)
                )
            } else if w.unknown_id > 0 && w.untracked == 0 {
                format!(
                    "frames arrive but none for rigid body {id}; bodies seen: {} (set pose.rigid_body_id \
                 to the Streaming ID in the rigid body's properties)",
                    if w.bodies.is_empty() {
                        "none".into()
                    } else {
                        join(w.bodies.iter())
                    }
                )
            } else if w.untracked > 0 {
                format!(
                    "rigid body {id} is in {} of {} frames in {secs} s but never tracked: are its markers \
                 in the cameras' view?",
                    w.untracked, w.frames
                )
            } else if w.early > 0 {
                format!(
                    "{} NatNet frames in {secs} s came before the server's version was known",
                    w.early
                )
            } else {
                format!("no NatNet frames in {secs} s on {where_}")
            },
        )
    }
}

fn join<T: ToString>(items: impl Iterator<Item = T>) -> String {
    items.map(|i| i.to_string()).collect::<Vec<_>>().join(", ")
}

fn list_bodies(bodies: &[BodyDescription]) -> String {
    if bodies.is_empty() {
        return "no rigid bodies".into();
    }
    join(bodies.iter().map(|b| format!("{:?} (id {})", b.name, b.id)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(text: &str) -> Vec<u8> {
        text.lines()
            .map(|l| l.split('#').next().unwrap_or(""))
            .flat_map(str::split_whitespace)
            .map(|h| u8::from_str_radix(h, 16).expect("hex"))
            .collect()
    }

    /// Frame 48213: body 1 untracked, body 3 tracked; stamps 2 ms apart on a 10 MHz clock.
    fn frame_4_1() -> Vec<u8> {
        hex(include_str!("../../../tests/fixtures/natnet_4_1_frame.hex"))
    }

    fn frame_3_0() -> Vec<u8> {
        hex(include_str!("../../../tests/fixtures/natnet_3_0_frame.hex"))
    }

    fn server_info(version: [u8; 4], multicast: Option<Ipv4Addr>) -> Vec<u8> {
        let mut p = vec![0u8; 256];
        p[..6].copy_from_slice(b"Motive");
        p.extend_from_slice(&[2, 1, 0, 0]);
        p.extend_from_slice(&version);
        p.extend_from_slice(&10_000_000u64.to_le_bytes());
        p.extend_from_slice(&1511u16.to_le_bytes());
        p.push(u8::from(multicast.is_some()));
        p.extend_from_slice(&multicast.unwrap_or(Ipv4Addr::UNSPECIFIED).octets());
        let mut m = vec![1, 0];
        m.extend_from_slice(&(p.len() as u16).to_le_bytes());
        m.extend_from_slice(&p);
        m
    }

    fn cfg(server: Option<&str>, version: Option<NatNetVersion>, id: i32) -> SessionConfig {
        SessionConfig {
            server: server.map(|s| s.parse().expect("addr")),
            version,
            rigid_body_id: id,
            rigid_body_name: None,
            axis_map: AxisMap::default(),
            fallback_latency: Duration::from_millis(5),
        }
    }

    const MOTIVE: &str = "10.0.0.2:1510";

    fn at(ms: u64) -> Duration {
        Duration::from_millis(ms)
    }

    fn from(s: &str) -> SocketAddr {
        s.parse().expect("addr")
    }

    #[test]
    fn connects_then_keeps_unicast_alive_and_reconnects_after_silence() {
        let mut s = Session::new(cfg(Some(MOTIVE), None, 3));
        assert_eq!(s.poll_transmit(at(0)), Some(command::connect()));
        assert_eq!(s.poll_transmit(at(500)), None);
        assert_eq!(s.poll_transmit(at(1000)), Some(command::connect()));
        // A frame before the server said its version is not guessed at.
        assert!(
            s.handle_datagram(&frame_4_1(), from(MOTIVE), at(1100))
                .is_none()
        );
        assert_eq!(s.stats().before_server_info, 1);
        s.handle_datagram(&server_info([4, 1, 0, 0], None), from(MOTIVE), at(1200));
        assert_eq!(s.version(), Some(NatNetVersion::V41));
        assert_eq!(s.poll_transmit(at(2000)), Some(command::keep_alive()));
        let p = s
            .handle_datagram(&frame_4_1(), from(MOTIVE), at(2100))
            .expect("a pose");
        assert_eq!(p.frame, 48213);
        // The age is the frame's own system latency, not the 5 ms fallback.
        assert_eq!(p.age, Duration::from_millis(2));
        assert_eq!(s.stats().latency_from_stamps, 1);
        assert_eq!(s.stats().latency_ms_mean, Some(2.0));
        // Motive gone quiet for over 3 s: connect again.
        assert_eq!(s.poll_transmit(at(5200)), Some(command::connect()));
    }

    #[test]
    fn multicast_needs_no_keep_alive_and_names_the_group() {
        let g = Ipv4Addr::new(239, 255, 42, 99);
        let mut s = Session::new(cfg(Some(MOTIVE), None, 3));
        s.poll_transmit(at(0));
        s.handle_datagram(&server_info([3, 1, 0, 0], Some(g)), from(MOTIVE), at(10));
        assert_eq!(s.multicast(), Some((g, Some(1511))));
        assert_eq!(s.poll_transmit(at(1500)), None);
        assert_eq!(s.version(), Some(NatNetVersion::new(3, 1)));
        assert!(
            s.handle_datagram(&frame_3_0(), from("10.0.0.2:1511"), at(20))
                .is_some()
        );
    }

    #[test]
    fn only_the_server_is_believed() {
        let mut s = Session::new(cfg(Some(MOTIVE), Some(NatNetVersion::V41), 3));
        s.handle_datagram(&server_info([4, 1, 0, 0], None), from(MOTIVE), at(0));
        assert!(
            s.handle_datagram(&frame_4_1(), from("10.0.0.66:1511"), at(10))
                .is_none()
        );
        assert!(
            s.handle_datagram(&frame_4_1(), from("10.0.0.2:50000"), at(20))
                .is_some()
        );
        assert_eq!(s.stats().foreign, 1);
        assert_eq!(
            s.diagnose(at(5000), "x"),
            None,
            "a pose came in this period"
        );
        for t in 0..10 {
            s.handle_datagram(&frame_4_1(), from("10.0.0.66:1511"), at(5100 + t));
        }
        let w = s.diagnose(at(10_000), "x").expect("a warning");
        assert!(
            w.contains("10 NatNet datagrams in 5 s from 10.0.0.66 ignored: only 10.0.0.2"),
            "{w}"
        );
    }

    #[test]
    fn listening_only_pins_the_first_sender() {
        let mut s = Session::new(cfg(None, None, 3));
        assert_eq!(s.poll_transmit(at(0)), None);
        assert!(
            s.handle_datagram(&frame_4_1(), from("10.0.0.2:1511"), at(0))
                .is_some()
        );
        assert!(
            s.handle_datagram(&frame_4_1(), from("10.0.0.9:1511"), at(1))
                .is_none()
        );
        // No clock without the server: the configured latency.
        let p = s
            .handle_datagram(&frame_4_1(), from("10.0.0.2:1511"), at(2))
            .expect("pose");
        assert_eq!(p.age, Duration::from_millis(5));
        assert_eq!(s.stats().latency_fallback, 2);
        assert_eq!(s.stats().foreign, 1);
    }

    #[test]
    fn a_wrong_rigid_body_id_is_named_with_the_bodies_seen() {
        let mut s = Session::new(cfg(None, Some(NatNetVersion::V41), 7));
        for t in 0..50 {
            assert!(
                s.handle_datagram(&frame_4_1(), from("10.0.0.2:1511"), at(t))
                    .is_none()
            );
        }
        assert_eq!(s.diagnose(at(1000), "x"), None, "not before the period");
        let w = s.diagnose(at(5001), "x").expect("a warning");
        assert!(
            w.starts_with("frames arrive but none for rigid body 7; bodies seen: 1, 3"),
            "{w}"
        );
        let st = s.stats();
        assert_eq!((st.frames, st.unknown_id, st.untracked), (50, 50, 0));
        assert_eq!(st.bodies_seen, [1, 3]);
        assert_eq!(st.frames_with_eod, 50);
        // Nothing in the next period: say so, with where it listens.
        let w = s
            .diagnose(at(10_002), "udp 0.0.0.0:1511")
            .expect("a warning");
        assert_eq!(w, "no NatNet frames in 5 s on udp 0.0.0.0:1511");
    }

    #[test]
    fn an_untracked_body_and_a_wrong_version_are_told_apart() {
        let mut s = Session::new(cfg(None, Some(NatNetVersion::V41), 1));
        s.handle_datagram(&frame_4_1(), from("10.0.0.2:1511"), at(0));
        let w = s.diagnose(at(5000), "x").expect("warning");
        assert!(
            w.contains("rigid body 1 is in 1 of 1 frames in 5 s but never tracked"),
            "{w}"
        );
        let mut s = Session::new(cfg(None, Some(NatNetVersion::V3), 3));
        s.handle_datagram(&frame_4_1(), from("10.0.0.2:1511"), at(0));
        let w = s.diagnose(at(5000), "x").expect("warning");
        assert!(
            w.contains(
                "do not parse as NatNet 3.0 but do as 4.1: set pose.natnet_version = \"4.1\""
            ),
            "{w}"
        );
        assert_eq!(s.stats().rejected, 1);
        // Poses flowing: no warning.
        let mut s = Session::new(cfg(None, Some(NatNetVersion::V41), 3));
        s.handle_datagram(&frame_4_1(), from("10.0.0.2:1511"), at(0));
        assert_eq!(s.diagnose(at(5000), "x"), None);
    }

    #[test]
    fn a_silent_server_is_reported() {
        let mut s = Session::new(cfg(Some(MOTIVE), None, 1));
        for t in 0..6 {
            s.poll_transmit(at(t * 1000));
        }
        // The period starts at the first datagram or diagnosis.
        assert_eq!(s.diagnose(at(100), "x"), None);
        let w = s.diagnose(at(5100), "x").expect("warning");
        assert!(
            w.starts_with(
                "no NAT_SERVERINFO from the NatNet server 10.0.0.2:1510 (6 NAT_CONNECT sent)"
            ),
            "{w}"
        );
    }

    #[test]
    fn a_rigid_body_is_chosen_by_name() {
        let mut c = cfg(Some(MOTIVE), None, 1);
        c.rigid_body_name = Some("quad".into());
        let mut s = Session::new(c);
        assert_eq!(s.poll_transmit(at(0)), Some(command::connect()));
        s.handle_datagram(&server_info([4, 1, 0, 0], None), from(MOTIVE), at(5));
        assert_eq!(s.poll_transmit(at(1000)), Some(command::request_modeldef()));
        assert!(
            s.handle_datagram(&frame_4_1(), from(MOTIVE), at(1001))
                .is_none()
        );
        assert_eq!(s.stats().unresolved_name, 1);
        // NAT_MODELDEF, 4.1: two rigid bodies, "prop" (1) and "quad" (3), each with its byte count.
        let mut p = 2i32.to_le_bytes().to_vec();
        for (name, id) in [("prop", 1i32), ("quad", 3)] {
            let mut d = format!("{name}\0").into_bytes();
            d.extend_from_slice(&id.to_le_bytes());
            d.extend_from_slice(&(-1i32).to_le_bytes());
            d.extend_from_slice(&[0; 12]);
            d.extend_from_slice(&0i32.to_le_bytes());
            p.extend_from_slice(&1i32.to_le_bytes());
            p.extend_from_slice(&(d.len() as i32).to_le_bytes());
            p.extend_from_slice(&d);
        }
        let mut m = vec![5, 0];
        m.extend_from_slice(&(p.len() as u16).to_le_bytes());
        m.extend_from_slice(&p);
        s.handle_datagram(&m, from(MOTIVE), at(1002));
        assert_eq!(s.body_id(), Some(3));
        assert!(
            s.handle_datagram(&frame_4_1(), from(MOTIVE), at(1003))
                .is_some()
        );
        assert_eq!(s.stats().rigid_body_id, Some(3));
    }
}
