//! The NatNet source joining Motive's multicast group, on the loopback interface: a hand-built frame
//! (the 4.1 fixture) sent to 239.255.42.99 must come out as the vehicle's NED pose.

use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::time::Duration;

use ground::pose::natnet::{AxisMap, NatNetVersion};
use ground::pose::{NatNetSettings, NatNetSource, PoseSource};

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

/// A sender whose multicast leaves through loopback (std has no IP_MULTICAST_IF setter).
fn loopback_multicast_sender() -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").expect("bind sender");
    let addr = libc::in_addr {
        s_addr: u32::from_ne_bytes(Ipv4Addr::LOCALHOST.octets()),
    };
    // SAFETY: a valid socket descriptor, a pointer to a live in_addr and its exact size.
    #[allow(unsafe_code)]
    let rc = unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::IPPROTO_IP,
            libc::IP_MULTICAST_IF,
            (&addr as *const libc::in_addr).cast(),
            std::mem::size_of::<libc::in_addr>() as libc::socklen_t,
        )
    };
    assert_eq!(
        rc,
        0,
        "IP_MULTICAST_IF: {}",
        std::io::Error::last_os_error()
    );
    s.set_multicast_loop_v4(true).expect("loop");
    s
}

#[test]
fn multicast_frames_from_motive_give_the_ned_pose() {
    let group = Ipv4Addr::new(239, 255, 42, 99);
    // A free port (Motive's is 1511; a test must not need it free).
    let port = UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("port")
        .port();
    let mut src = NatNetSource::open(NatNetSettings {
        bind: SocketAddr::from(([0, 0, 0, 0], port)),
        multicast: Some(group),
        interface: Ipv4Addr::LOCALHOST,
        server: None,
        version: Some(NatNetVersion::V41),
        rigid_body_id: 3,
        rigid_body_name: None,
        axis_map: AxisMap::default(),
        latency: Duration::from_millis(5),
        status_to: None,
    })
    .expect("join the NatNet group on loopback");
    let tx = loopback_multicast_sender();
    let pkt = fixture();
    let mut got = None;
    for _ in 0..20 {
        tx.send_to(&pkt, (group, port)).expect("send to the group");
        if let Some(s) = src.recv(Duration::from_millis(100)).expect("recv") {
            got = Some(s);
            break;
        }
    }
    let s = got.expect("no NatNet frame arrived over multicast");
    assert_eq!(s.frame, 48213);
    assert!(
        (s.pos.x - 0.5).abs() < 1e-6
            && (s.pos.y + 0.3).abs() < 1e-6
            && (s.pos.z + 1.2).abs() < 1e-6
    );
    assert!((s.psi - 30f64.to_radians()).abs() < 1e-6);
    assert_eq!(s.age, Duration::from_millis(5));
    assert!(src.describe().contains("multicast 239.255.42.99"));
}

#[test]
fn a_frame_without_the_vehicle_is_counted_not_returned() {
    let port = UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("port")
        .port();
    let mut src = NatNetSource::open(NatNetSettings {
        bind: SocketAddr::from(([127, 0, 0, 1], port)),
        multicast: None,
        interface: Ipv4Addr::UNSPECIFIED,
        server: None,
        version: Some(NatNetVersion::V41),
        // Body 1 is in the fixture but flagged untracked; body 9 is not there at all.
        rigid_body_id: 1,
        rigid_body_name: None,
        axis_map: AxisMap::default(),
        latency: Duration::ZERO,
        status_to: None,
    })
    .expect("unicast socket");
    let tx = UdpSocket::bind("127.0.0.1:0").expect("sender");
    tx.send_to(&fixture(), ("127.0.0.1", port)).expect("send");
    assert!(
        src.recv(Duration::from_millis(500))
            .expect("recv")
            .is_none()
    );
    assert_eq!(src.untracked(), 1);
    tx.send_to(&[7, 0, 200, 0, 1], ("127.0.0.1", port))
        .expect("send");
    assert!(
        src.recv(Duration::from_millis(500))
            .expect("recv")
            .is_none()
    );
    assert_eq!(src.rejected(), 1);
}
