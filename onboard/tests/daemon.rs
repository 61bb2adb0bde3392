//! The real `onboard` binary over a pseudo-terminal with a fake sim-link on UDP: arm, fly on
//! setpoints, kill, SIGINT → disarmed and exit 0; the port vanishing mid-flight; bad input gives
//! exit code 2 and a clear message. PTY tests run one at a time (serialport-rs does the same).

use std::io::{Read, Write};
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use onboard::backend::sim_imu_wire::{ImuPacket, MotorPacket};
use protocol::{ArmState, CommandKind, Decoder, Message, Setpoint};
use serialport::{SerialPort, TTYPort};

static PTY_LOCK: Mutex<()> = Mutex::new(());
const BIN: &str = env!("CARGO_BIN_EXE_onboard");

/// Fake sim-link: answers motor packets with level IMU samples at 1 kHz, records the last motor
/// packet.
struct FakeSim {
    addr: std::net::SocketAddr,
    last_motor: Arc<Mutex<Option<(MotorPacket, Instant)>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl FakeSim {
    fn start() -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
        sock.set_read_timeout(Some(Duration::from_millis(1)))
            .expect("timeout");
        let addr = sock.local_addr().expect("addr");
        let last_motor = Arc::new(Mutex::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let (lm, st) = (last_motor.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut peer = None;
            let mut seq = 0u32;
            let mut buf = [0u8; 128];
            while !st.load(Ordering::Relaxed) {
                if let Ok((n, from)) = sock.recv_from(&mut buf)
                    && let Ok(m) = MotorPacket::decode(&buf[..n])
                {
                    *lm.lock().expect("lock") = Some((m, Instant::now()));
                    peer = Some(from);
                }
                if let Some(p) = peer {
                    let imu = ImuPacket {
                        seq,
                        accel: [0.0, 0.0, -9.81],
                        ..Default::default()
                    };
                    seq += 1;
                    let _ = sock.send_to(&imu.encode(), p);
                }
            }
        });
        Self {
            addr,
            last_motor,
            stop,
            thread: Some(thread),
        }
    }
    fn motor(&self) -> Option<MotorPacket> {
        self.last_motor.lock().expect("lock").map(|(m, _)| m)
    }
}

impl Drop for FakeSim {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The ground end of the PTY: sends frames, decodes what comes back.
struct Ground {
    port: TTYPort,
    seq: u8,
    decoder: Decoder,
    received: Vec<Message>,
}

impl Ground {
    fn send(&mut self, m: &Message) {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let n = protocol::encode(m, self.seq, &mut buf).expect("encode");
        self.seq = self.seq.wrapping_add(1);
        // Before onboard opened its end (or after it closed it) the PTY refuses writes: a radio
        // would just lose the frame too.
        let _ = self.port.write_all(&buf[..n]);
    }
    /// Waits until onboard's first heartbeat shows it has the port open.
    fn wait_for_vehicle(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(10);
        while !self
            .received
            .iter()
            .any(|m| matches!(m, Message::Heartbeat(_)))
        {
            assert!(
                Instant::now() < deadline,
                "no heartbeat from onboard within 10 s"
            );
            self.pump();
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    fn pump(&mut self) {
        let mut buf = [0u8; 512];
        while let Ok(n) = self.port.read(&mut buf) {
            if n == 0 {
                break;
            }
            let received = &mut self.received;
            self.decoder.feed(&buf[..n], |f| received.push(f.message));
        }
    }
    /// Sends hover setpoints at 50 Hz for `d`, reading replies.
    fn fly(&mut self, d: Duration) {
        let end = Instant::now() + d;
        while Instant::now() < end {
            self.send(&Message::Setpoint(Setpoint::default()));
            self.pump();
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    fn acked(&self, kind: CommandKind) -> Option<bool> {
        self.received.iter().rev().find_map(|m| match m {
            Message::CommandAck(a) if a.kind == kind => Some(a.accepted),
            _ => None,
        })
    }
}

/// Keeps sending setpoints until the motors report armed (at most 5 s). A fixed window flaked
/// here when the shared machine stalled the daemon for a few hundred milliseconds.
fn fly_until_armed(ground: &mut Ground, sim: &FakeSim) {
    let end = Instant::now() + Duration::from_secs(5);
    while Instant::now() < end {
        ground.fly(Duration::from_millis(100));
        if sim.motor().is_some_and(|m| m.armed) {
            return;
        }
    }
    panic!("motors not armed 5 s after the arm command");
}

fn pty_pair() -> (TTYPort, String) {
    let (mut master, slave) = TTYPort::pair().expect("pty pair");
    let name = slave.name().expect("slave has a name");
    drop(slave);
    // posix_openpt gives no O_CLOEXEC: without this the onboard child inherits the master and
    // the PTY can never vanish while it runs.
    use std::os::fd::AsRawFd;
    // SAFETY: fcntl(F_SETFD) on an fd we own; no memory is passed.
    let rc = unsafe { libc::fcntl(master.as_raw_fd(), libc::F_SETFD, libc::FD_CLOEXEC) };
    assert_eq!(rc, 0, "set FD_CLOEXEC");
    master
        .set_timeout(Duration::from_millis(5))
        .expect("timeout");
    (master, name)
}

/// A PTY pair, the onboard daemon on its slave side, and a fake ground station on its master.
fn start_onboard(sim: &FakeSim) -> (Child, Ground) {
    let (master, name) = pty_pair();
    let child = spawn_onboard(&name, sim);
    let ground = Ground {
        port: master,
        seq: 0,
        decoder: Decoder::new(),
        received: Vec::new(),
    };
    (child, ground)
}

fn spawn_onboard(serial: &str, sim: &FakeSim) -> Child {
    Command::new(BIN)
        .args([
            "--serial", serial, "--baud", "57600", "--imu", "sim", "--motors", "sim",
        ])
        .args([
            "--sim-addr",
            &sim.addr.to_string(),
            "--telemetry-hz",
            "50",
            "--stats-every",
            "1",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn onboard")
}

fn sigint_and_wait(
    child: &mut Child,
    mut ground: Option<&mut Ground>,
) -> (std::process::ExitStatus, String) {
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).expect("signal");
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            let mut err = String::new();
            if let Some(mut e) = child.stderr.take() {
                let _ = e.read_to_string(&mut err);
            }
            return (status, err);
        }
        assert!(
            Instant::now() < deadline,
            "onboard did not exit within 5 s of SIGINT"
        );
        // Keep reading: the final heartbeat must be taken before the PTY's slave side closes.
        if let Some(g) = ground.as_deref_mut() {
            g.pump();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn arm_fly_kill_and_sigint_over_a_pty() {
    let _guard = PTY_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let sim = FakeSim::start();
    let (mut child, mut ground) = start_onboard(&sim);
    ground.wait_for_vehicle();

    ground.fly(Duration::from_millis(500));
    let m = sim
        .motor()
        .expect("onboard sends motor packets while disarmed");
    assert!(!m.armed && m.duty == [0.0; 4]);

    ground.send(&Message::Command(protocol::Command {
        kind: CommandKind::Arm,
    }));
    ground.fly(Duration::from_millis(500));
    assert_eq!(ground.acked(CommandKind::Arm), Some(true));
    let m = sim.motor().expect("motor packet");
    assert!(m.armed, "{m:?}");
    // Level hover setpoint with ũ = 0 and a level IMU: about the 50 % hover duty.
    assert!(m.duty.iter().all(|d| (0.3..0.7).contains(d)), "{m:?}");
    let tel: Vec<_> = ground
        .received
        .iter()
        .filter_map(|m| {
            if let Message::Telemetry(t) = m {
                Some(*t)
            } else {
                None
            }
        })
        .collect();
    assert!(
        tel.len() >= 30,
        "telemetry at 50 Hz for 1 s, got {}",
        tel.len()
    );
    assert_eq!(tel.last().expect("telemetry").arm, ArmState::Armed);

    ground.send(&Message::Command(protocol::Command {
        kind: CommandKind::Kill,
    }));
    ground.fly(Duration::from_millis(100));
    assert_eq!(ground.acked(CommandKind::Kill), Some(true));
    let m = sim.motor().expect("motor packet");
    assert!(!m.armed && m.duty == [0.0; 4], "{m:?}");

    ground.send(&Message::Command(protocol::Command {
        kind: CommandKind::Disarm,
    }));
    ground.send(&Message::Command(protocol::Command {
        kind: CommandKind::Arm,
    }));
    ground.fly(Duration::from_millis(200));
    assert!(sim.motor().expect("motor").armed);

    let (status, stderr) = sigint_and_wait(&mut child, Some(&mut ground));
    assert_eq!(status.code(), Some(0), "stderr:\n{stderr}");
    let m = sim.motor().expect("motor packet");
    assert!(
        !m.armed && m.duty == [0.0; 4],
        "last motor packet after SIGINT: {m:?}"
    );
    assert!(stderr.contains("disarmed and motors stopped"), "{stderr}");
    assert!(stderr.contains("lateness p50"), "{stderr}");
    let last_state = ground.received.iter().rev().find_map(|m| match m {
        Message::Heartbeat(h) => Some(h.arm),
        _ => None,
    });
    assert_eq!(
        last_state,
        Some(ArmState::Disarmed),
        "final heartbeat says disarmed"
    );
}

#[test]
fn port_vanishing_mid_flight_falls_back_to_failsafe_and_still_exits_cleanly() {
    let _guard = PTY_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let sim = FakeSim::start();
    let (mut child, mut ground) = start_onboard(&sim);
    ground.wait_for_vehicle();
    ground.fly(Duration::from_millis(300));
    ground.send(&Message::Command(protocol::Command {
        kind: CommandKind::Arm,
    }));
    fly_until_armed(&mut ground, &sim);

    drop(ground); // The radio is gone: the PTY disappears.
    std::thread::sleep(Duration::from_millis(1500));
    // Still running, still armed, now descending on the failsafe (no touchdown: the fake IMU
    // reports no motion, and the backstop is 20 s).
    assert!(
        child.try_wait().expect("wait").is_none(),
        "onboard must survive a vanished port"
    );
    assert!(sim.motor().expect("motor").armed);

    let (status, stderr) = sigint_and_wait(&mut child, None);
    assert_eq!(status.code(), Some(0), "stderr:\n{stderr}");
    assert!(stderr.contains("serial: lost"), "{stderr}");
    assert!(stderr.contains("LevelDescend"), "{stderr}");
    assert!(!sim.motor().expect("motor").armed);
}

fn run_expect_exit2(args: &[&str]) -> String {
    let out = Command::new(BIN).args(args).output().expect("run onboard");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(2),
        "args {args:?}, stderr:\n{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

#[test]
fn bad_input_exits_2_with_a_clear_message() {
    let e = run_expect_exit2(&["--serial", "/dev/ttyNOPE", "--no-realtime"]);
    assert!(e.contains("cannot open /dev/ttyNOPE"), "{e}");

    let dir = std::env::temp_dir().join(format!("onboard-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("mkdir");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[serial]\nbaud = \"fast\"\n").expect("write");
    let e = run_expect_exit2(&["--config", bad.to_str().expect("utf8")]);
    assert!(e.contains("malformed config") && e.contains("baud"), "{e}");
    let e = run_expect_exit2(&["--config", dir.join("missing.toml").to_str().expect("utf8")]);
    assert!(e.contains("cannot read config"), "{e}");
    let e = run_expect_exit2(&["--telemetry-hz", "7"]);
    assert!(e.contains("telemetry.rate_hz"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);

    // Unknown flag / backend name: clap's own usage error, also exit 2.
    let e = run_expect_exit2(&["--imu", "gpu"]);
    assert!(e.contains("gpu"), "{e}");
}

#[test]
fn the_port_is_reopened_when_it_comes_back_and_the_vehicle_recovers() {
    let _guard = PTY_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let sim = FakeSim::start();
    // A stable name for the radio (a udev symlink on a vehicle), pointing at PTY A.
    let link = std::env::temp_dir().join(format!("onboard-radio-{}", std::process::id()));
    let _ = std::fs::remove_file(&link);
    let (master_a, name_a) = pty_pair();
    std::os::unix::fs::symlink(&name_a, &link).expect("symlink");
    let mut child = spawn_onboard(link.to_str().expect("utf8"), &sim);
    let mut ground = Ground {
        port: master_a,
        seq: 0,
        decoder: Decoder::new(),
        received: Vec::new(),
    };
    ground.wait_for_vehicle();
    ground.fly(Duration::from_millis(300));
    ground.send(&Message::Command(protocol::Command {
        kind: CommandKind::Arm,
    }));
    fly_until_armed(&mut ground, &sim);

    // The radio vanishes for 1 s (the vehicle goes to LevelDescend), then comes back as PTY B
    // under the same name.
    drop(ground);
    std::thread::sleep(Duration::from_millis(1000));
    let (master_b, name_b) = pty_pair();
    std::fs::remove_file(&link).expect("rm symlink");
    std::os::unix::fs::symlink(&name_b, &link).expect("symlink");
    let mut ground = Ground {
        port: master_b,
        seq: 0,
        decoder: Decoder::new(),
        received: Vec::new(),
    };
    // Backoff is at most 2 s; frames resume and the vehicle is Nominal again, still armed.
    ground.fly(Duration::from_millis(3500));
    let last = ground
        .received
        .iter()
        .rev()
        .find_map(|m| match m {
            Message::Telemetry(t) => Some(*t),
            _ => None,
        })
        .expect("telemetry through the reopened port");
    assert_eq!(last.arm, ArmState::Armed);
    assert_eq!(last.failsafe, protocol::FailsafeState::Nominal);
    assert!(sim.motor().expect("motor").armed);

    let (status, stderr) = sigint_and_wait(&mut child, Some(&mut ground));
    let _ = std::fs::remove_file(&link);
    assert_eq!(status.code(), Some(0), "stderr:\n{stderr}");
    assert!(stderr.contains("serial: lost"), "{stderr}");
    assert!(stderr.contains("serial: reopened"), "{stderr}");
    // Once when the first setpoint arrives, once more on recovery.
    assert!(
        stderr.matches("LevelDescend -> Nominal").count() >= 2,
        "{stderr}"
    );
}
