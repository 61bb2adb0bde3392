//! The NatNet source against a Motive stand-in that speaks the command channel as Motive does: it
//! answers NAT_CONNECT with NAT_SERVERINFO, NAT_REQUEST_MODELDEF with NAT_MODELDEF, and streams frames
//! (the 4.1 fixture) either unicast to each client that connected and keeps sending NAT_KEEPALIVE, or
//! multicast to a group on loopback. A second sender on 127.0.0.2 plays the spoofer.

use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ground::pose::natnet::{AxisMap, NatNetVersion};
use ground::pose::{NatNetSettings, NatNetSource, PoseSample, PoseSource};

fn fixture() -> Vec<u8> {
    let path = format!(
        "{}/tests/fixtures/natnet_4_1_frame.hex",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read_to_string(&path)
        .expect("fixture")
        .lines()
        .map(|l| l.split('#').next().unwrap_or(""))
        .flat_map(str::split_whitespace)
        .map(|h| u8::from_str_radix(h, 16).expect("hex"))
        .collect()
}

/// The fixture with body 3 moved: what a spoofer would send.
fn spoofed() -> Vec<u8> {
    let mut f = fixture();
    let genuine = 0.5f32.to_le_bytes();
    let at = f
        .windows(8)
        .position(|w| w[..4] == 3i32.to_le_bytes() && w[4..] == genuine)
        .expect("body 3 in the fixture");
    f[at + 4..at + 8].copy_from_slice(&9.0f32.to_le_bytes());
    f
}

fn message(id: u16, payload: &[u8]) -> Vec<u8> {
    let mut m = id.to_le_bytes().to_vec();
    m.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    m.extend_from_slice(payload);
    m
}

struct Motive {
    addr: SocketAddr,
    keep_alives: Arc<AtomicU64>,
    connects: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Motive {
    /// Starts the stand-in: unicast, or multicast to `group`.
    fn start(group: Option<(Ipv4Addr, u16)>) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("command socket");
        sock.set_read_timeout(Some(Duration::from_millis(5)))
            .expect("timeout");
        let addr = sock.local_addr().expect("addr");
        let mc = group.map(|(g, port)| {
            let s = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::DGRAM, None)
                .expect("socket");
            s.set_multicast_if_v4(&Ipv4Addr::LOCALHOST).expect("if");
            s.set_multicast_loop_v4(true).expect("loop");
            s.bind(&SocketAddr::from(([127, 0, 0, 1], 0)).into())
                .expect("bind");
            (UdpSocket::from(s), SocketAddr::from((g, port)))
        });
        let (keep_alives, connects, stop) = (
            Arc::new(AtomicU64::new(0)),
            Arc::new(AtomicU64::new(0)),
            Arc::new(AtomicBool::new(false)),
        );
        let (k, c, st) = (keep_alives.clone(), connects.clone(), stop.clone());
        let clients: Arc<Mutex<Vec<(SocketAddr, Instant)>>> = Arc::default();
        let thread = std::thread::spawn(move || {
            let frame = fixture();
            let mut buf = [0u8; 2048];
            let mut next_frame = Instant::now();
            while !st.load(Ordering::Relaxed) {
                if let Ok((n, from)) = sock.recv_from(&mut buf) {
                    let id = u16::from_le_bytes([buf[0], buf[1]]);
                    let mut cl = clients.lock().expect("clients");
                    let touch = |cl: &mut Vec<(SocketAddr, Instant)>| {
                        cl.retain(|x| x.0 != from);
                        cl.push((from, Instant::now()));
                    };
                    match id {
                        0 => {
                            c.fetch_add(1, Ordering::Relaxed);
                            touch(&mut cl);
                            // sSender_Server: name, app version, NatNet version, clock, data port,
                            // multicast flag, group.
                            let mut p = vec![0u8; 256];
                            p[..6].copy_from_slice(b"Motive");
                            p.extend_from_slice(&[3, 1, 0, 0, 4, 1, 0, 0]);
                            p.extend_from_slice(&10_000_000u64.to_le_bytes());
                            let (g, port) = group.unwrap_or((Ipv4Addr::UNSPECIFIED, 1511));
                            p.extend_from_slice(&port.to_le_bytes());
                            p.push(u8::from(group.is_some()));
                            p.extend_from_slice(&g.octets());
                            sock.send_to(&message(1, &p), from).expect("server info");
                        }
                        4 => {
                            // Two rigid bodies, 4.1 layout (a byte count per dataset).
                            let mut p = 2i32.to_le_bytes().to_vec();
                            for (name, rb) in [("prop", 1i32), ("quad", 3)] {
                                let mut d = format!("{name}\0").into_bytes();
                                d.extend_from_slice(&rb.to_le_bytes());
                                d.extend_from_slice(&(-1i32).to_le_bytes());
                                d.extend_from_slice(&[0; 12]);
                                d.extend_from_slice(&0i32.to_le_bytes());
                                p.extend_from_slice(&1i32.to_le_bytes());
                                p.extend_from_slice(&(d.len() as i32).to_le_bytes());
                                p.extend_from_slice(&d);
                            }
                            sock.send_to(&message(5, &p), from).expect("modeldef");
                        }
                        10 => {
                            k.fetch_add(1, Ordering::Relaxed);
                            touch(&mut cl);
                        }
                        _ => {}
                    }
                    let _ = n;
                }
                if Instant::now() >= next_frame {
                    next_frame += Duration::from_millis(10);
                    match &mc {
                        Some((s, to)) => {
                            s.send_to(&frame, to).expect("multicast frame");
                        }
                        None => {
                            let mut cl = clients.lock().expect("clients");
                            // Motive drops a unicast client that stopped sending keep-alives.
                            cl.retain(|x| x.1.elapsed() < Duration::from_secs(3));
                            for (to, _) in cl.iter() {
                                let _ = sock.send_to(&frame, to);
                            }
                        }
                    }
                }
            }
        });
        Self {
            addr,
            keep_alives,
            connects,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Motive {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn settings(server: SocketAddr, name: Option<&str>) -> NatNetSettings {
    NatNetSettings {
        bind: SocketAddr::from(([0, 0, 0, 0], 0)),
        multicast: None,
        interface: Ipv4Addr::UNSPECIFIED,
        server: Some(server),
        version: None,
        rigid_body_id: 1,
        rigid_body_name: name.map(String::from),
        axis_map: AxisMap::default(),
        latency: Duration::from_millis(9),
        status_to: None,
    }
}

/// Receives until `done` holds for a pose (or the deadline).
fn receive_until(
    src: &mut NatNetSource,
    limit: Duration,
    mut done: impl FnMut(&NatNetSource, &PoseSample) -> bool,
) -> Vec<PoseSample> {
    let t0 = Instant::now();
    let mut got = Vec::new();
    while t0.elapsed() < limit {
        if let Some(p) = src.recv(Duration::from_millis(20)).expect("recv") {
            got.push(p);
            if done(src, &p) {
                return got;
            }
        }
    }
    panic!(
        "not done in {limit:?}: {} poses, stats {:?}",
        got.len(),
        src.stats()
    );
}

fn assert_genuine(p: &PoseSample) {
    // Motive (0.5, 1.2, -0.3), Y up -> N 0.5, E -0.3, D -1.2.
    assert!(
        (p.pos.x - 0.5).abs() < 1e-6
            && (p.pos.y + 0.3).abs() < 1e-6
            && (p.pos.z + 1.2).abs() < 1e-6,
        "{:?}",
        p.pos
    );
}

#[test]
fn unicast_needs_connect_and_keep_alive_and_ignores_other_senders() {
    let motive = Motive::start(None);
    let mut src = NatNetSource::open(settings(motive.addr, Some("quad"))).expect("open");
    let spoofer = UdpSocket::bind("127.0.0.2:0").expect("a second loopback address");
    let mut spoofed_sent = 0;
    let poses = receive_until(&mut src, Duration::from_secs(10), |s, _| {
        // Aim at the socket Motive streams to, as an attacker who sniffed the port would.
        if let Some(a) = s.command_addr() {
            spoofer.send_to(&spoofed(), a).expect("spoof");
            spoofed_sent += 1;
        }
        // Run past two keep-alives: Motive would have dropped a client that sent none for 3 s.
        motive.keep_alives.load(Ordering::Relaxed) >= 2 && s.stats().foreign >= 5
    });
    for p in &poses {
        assert_genuine(p);
        // The frames' own stamps: 20 000 ticks at 10 MHz, not the 9 ms fallback.
        assert_eq!(p.age, Duration::from_millis(2));
    }
    let st = src.stats();
    assert_eq!(st.natnet_version, Some(NatNetVersion::V41));
    assert_eq!(st.clock_hz, Some(10_000_000));
    assert_eq!(st.rigid_body_id, Some(3), "resolved from the name");
    assert_eq!(st.server_app.as_deref(), Some("Motive 3.1.0.0"));
    assert_eq!(st.latency_fallback, 0);
    assert!(st.foreign >= 5 && st.foreign <= spoofed_sent, "{st:?}");
    assert!(
        poses.len() > 100,
        "{} poses in over 2 s at 100 Hz",
        poses.len()
    );
    assert_eq!(motive.connects.load(Ordering::Relaxed), 1);
    assert!(
        src.describe()
            .contains(&format!("from server {}", motive.addr))
    );
}

#[test]
fn multicast_from_server_info_on_loopback_shares_the_port() {
    let group = Ipv4Addr::new(239, 255, 42, 99);
    let port = UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("port")
        .port();
    let motive = Motive::start(Some((group, port)));
    let mut cfg = settings(motive.addr, None);
    cfg.rigid_body_id = 3;
    let mut src = NatNetSource::open(cfg).expect("open");
    // Another listener on the same port, as NaturalPoint's sample client opens it (SO_REUSEADDR).
    let other = ground::pose::natnet::source::multicast_socket(group, port, Ipv4Addr::LOCALHOST);
    let spoofer = UdpSocket::bind("127.0.0.2:0").expect("a second loopback address");
    socket2::SockRef::from(&spoofer)
        .set_multicast_if_v4(&Ipv4Addr::LOCALHOST)
        .expect("if");
    let poses = receive_until(&mut src, Duration::from_secs(10), |s, _| {
        spoofer.send_to(&spoofed(), (group, port)).expect("spoof");
        s.stats().foreign >= 5
    });
    poses.iter().for_each(assert_genuine);
    assert_eq!(src.session().multicast(), Some((group, Some(port))));
    assert!(
        src.describe()
            .contains(&format!("multicast {group}:{port} on 127.0.0.1"))
    );
    // Motive's multicast needs no keep-alive.
    assert_eq!(motive.keep_alives.load(Ordering::Relaxed), 0);
    let other = other.expect("a second listener binds the same group and port");
    other
        .set_read_timeout(Some(Duration::from_secs(2)))
        .expect("timeout");
    let mut buf = [0u8; 2048];
    let n = other
        .recv(&mut buf)
        .expect("the other listener gets frames too");
    assert_eq!(n, fixture().len());
}

#[test]
fn a_server_that_never_answers_gives_no_pose_and_no_error() {
    // A bound socket that never replies stands for a Motive with streaming off.
    let silent = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let mut src =
        NatNetSource::open(settings(silent.local_addr().expect("addr"), None)).expect("open");
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(1200) {
        assert!(src.recv(Duration::from_millis(50)).expect("recv").is_none());
    }
    silent
        .set_read_timeout(Some(Duration::from_secs(1)))
        .expect("timeout");
    let mut buf = [0u8; 64];
    let mut connects = 0;
    while let Ok(n) = silent.recv(&mut buf) {
        assert_eq!(&buf[..n], b"\x00\x00\x05\x00Ping\0", "NAT_CONNECT");
        connects += 1;
        if connects == 2 {
            break;
        }
    }
    assert_eq!(connects, 2, "NAT_CONNECT repeated every second");
}
