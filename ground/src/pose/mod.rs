//! Where the ground daemon's pose comes from: one interface, [`PoseSource`], with a `sim` implementation
//! (datagrams from sim-link, [`sim_pose_wire`]) and an OptiTrack NatNet implementation ([`natnet`]).
//!
//! A source only receives and converts; stamping, filtering and the law live in [`crate::station`].

pub mod natnet;
pub mod sim_pose_wire;

use core::time::Duration;
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};

use nalgebra::Vector3;

pub use natnet::session::NatNetStats;
pub use natnet::source::{NatNetSettings, NatNetSource};
use sim_pose_wire::{PoseDatagram, StatusDatagram};

/// One pose measurement as a source delivers it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    /// Position in NED [m].
    pub pos: Vector3<f64>,
    /// Heading ψ [rad].
    pub psi: f64,
    /// How old the measurement already was when it arrived [s] (capture-to-receive latency).
    pub age: Duration,
    /// The source's frame counter [frames].
    pub frame: u64,
}

/// Errors a pose source can report. A malformed datagram is not one: it is counted and skipped.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    /// The socket failed.
    #[error("pose socket: {0}")]
    Io(#[from] std::io::Error),
}

/// A stream of pose measurements.
pub trait PoseSource: Send {
    /// Waits up to `timeout` for the next measurement; `Ok(None)` when none came in time.
    fn recv(&mut self, timeout: Duration) -> Result<Option<PoseSample>, PoseError>;
    /// Hands the mission status to whoever simulates the world, if anyone listens (sim-link does).
    fn report_status(&mut self, _status: &StatusDatagram) {}
    /// Datagrams that arrived but were not usable poses.
    fn rejected(&self) -> u64;
    /// A human description for logs.
    fn describe(&self) -> String;
    /// The NatNet counters for the summary (NatNet sources only).
    fn natnet_stats(&self) -> Option<NatNetStats> {
        None
    }
}

pub(crate) fn recv_with_timeout(
    sock: &UdpSocket,
    buf: &mut [u8],
    timeout: Duration,
) -> Result<Option<(usize, SocketAddr)>, PoseError> {
    // A zero read timeout means "block forever" to the OS, so never pass one.
    sock.set_read_timeout(Some(timeout.max(Duration::from_micros(100))))?;
    match sock.recv_from(buf) {
        Ok(r) => Ok(Some(r)),
        Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => Ok(None),
        // A signal (SIGINT to land, SIGCONT after a stop) interrupts a timed receive, and Linux does
        // not restart one with a timeout even under SA_RESTART: no pose yet, not a failure.
        Err(e) if e.kind() == ErrorKind::Interrupted => Ok(None),
        // Linux reports an earlier ICMP port-unreachable (our status datagram to a sim-link that has
        // gone) on the next receive; that is not a receive failure.
        Err(e) if e.kind() == ErrorKind::ConnectionRefused => Ok(None),
        Err(e) => Err(e.into()),
    }
}

/// Pose from sim-link: [`PoseDatagram`]s on a UDP port; status goes back to whoever sent the last pose.
#[derive(Debug)]
pub struct SimPoseSource {
    sock: UdpSocket,
    peer: Option<SocketAddr>,
    rejected: u64,
    buf: [u8; 512],
}

impl SimPoseSource {
    /// Binds the listening socket (for example `127.0.0.1:14600`).
    pub fn bind(addr: SocketAddr) -> Result<Self, PoseError> {
        Ok(Self {
            sock: UdpSocket::bind(addr)?,
            peer: None,
            rejected: 0,
            buf: [0; 512],
        })
    }

    /// The bound address (useful when binding port 0).
    pub fn local_addr(&self) -> Result<SocketAddr, PoseError> {
        Ok(self.sock.local_addr()?)
    }
}

impl PoseSource for SimPoseSource {
    fn recv(&mut self, timeout: Duration) -> Result<Option<PoseSample>, PoseError> {
        let Some((n, from)) = recv_with_timeout(&self.sock, &mut self.buf, timeout)? else {
            return Ok(None);
        };
        match PoseDatagram::decode(&self.buf[..n]) {
            Ok(d) => {
                self.peer = Some(from);
                Ok(Some(PoseSample {
                    pos: d.pos,
                    psi: d.psi,
                    age: d.latency,
                    frame: u64::from(d.frame),
                }))
            }
            Err(e) => {
                self.rejected += 1;
                tracing::debug!("sim pose datagram from {from} rejected: {e}");
                Ok(None)
            }
        }
    }

    fn report_status(&mut self, status: &StatusDatagram) {
        if let Some(peer) = self.peer {
            // Best effort: a lost status datagram costs sim-link one sample of mission clock.
            let _ = self.sock.send_to(&status.encode(), peer);
        }
    }

    fn rejected(&self) -> u64 {
        self.rejected
    }

    fn describe(&self) -> String {
        match self.sock.local_addr() {
            Ok(a) => format!("sim pose on udp {a}"),
            Err(_) => "sim pose".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A signal during a blocked receive (the daemon's SIGINT, a SIGCONT after a stop) is "no pose
    /// yet", not a pose-source failure that ends the flight.
    #[test]
    fn a_signal_during_a_receive_is_no_pose_not_an_error() {
        use std::sync::atomic::AtomicBool;
        use std::sync::{Arc, mpsc};
        signal_hook::flag::register(
            signal_hook::consts::SIGUSR1,
            Arc::new(AtomicBool::new(false)),
        )
        .expect("handle SIGUSR1");
        let sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let (tx, rx) = mpsc::channel();
        let (id_tx, id_rx) = mpsc::channel();
        let waiter = std::thread::spawn(move || {
            id_tx
                .send(nix::sys::pthread::pthread_self())
                .expect("send id");
            let mut buf = [0u8; 64];
            let r = recv_with_timeout(&sock, &mut buf, Duration::from_secs(30))
                .map_err(|e| e.to_string());
            tx.send(r).expect("send result");
        });
        let id = id_rx.recv().expect("thread id");
        // Signal until the receive returns (the first signal may land before it blocks).
        let result = loop {
            nix::sys::pthread::pthread_kill(id, nix::sys::signal::Signal::SIGUSR1).expect("signal");
            if let Ok(r) = rx.recv_timeout(Duration::from_millis(20)) {
                break r;
            }
        };
        waiter.join().expect("join");
        assert_eq!(result, Ok(None));
    }

    #[test]
    fn sim_source_receives_and_answers_status() {
        let mut src = SimPoseSource::bind("127.0.0.1:0".parse().expect("addr")).expect("bind");
        let to = src.local_addr().expect("addr");
        let sim = UdpSocket::bind("127.0.0.1:0").expect("bind sim");
        assert!(src.recv(Duration::from_millis(1)).expect("recv").is_none());
        sim.send_to(b"junk", to).expect("send");
        let d = PoseDatagram {
            frame: 3,
            latency: Duration::from_millis(10),
            pos: Vector3::new(0.1, 0.2, -0.3),
            psi: 0.4,
        };
        sim.send_to(&d.encode(), to).expect("send");
        assert!(
            src.recv(Duration::from_millis(200))
                .expect("recv")
                .is_none()
        );
        assert_eq!(src.rejected(), 1);
        let s = src
            .recv(Duration::from_millis(200))
            .expect("recv")
            .expect("a pose");
        assert_eq!(s.frame, 3);
        assert_eq!(s.pos, d.pos);
        assert_eq!(s.age, Duration::from_millis(10));
        let st = StatusDatagram {
            phase: 1,
            mission_t: 2.5,
            ref_pos: Vector3::zeros(),
            ref_psi: 0.0,
            frames_sent: 9,
            beta12: [0.0; 4],
        };
        src.report_status(&st);
        sim.set_read_timeout(Some(Duration::from_secs(1)))
            .expect("timeout");
        let mut b = [0u8; 128];
        let n = sim.recv(&mut b).expect("status back");
        assert_eq!(StatusDatagram::decode(&b[..n]).expect("decode"), st);
    }
}
