//! The real `onboard` binary over a pseudo-terminal with a fake sim-link on UDP: arm, fly on
//! setpoints, kill, SIGINT → disarmed and exit 0; the port vanishing mid-flight; bad input gives
//! exit code 2 and a clear message. PTY tests run one at a time (serialport-rs does the same).
//!
//! Every wait is on an event the daemon produces (a frame decoded from its telemetry, a motor packet
//! with a given state, a line in its log, its exit), with a generous deadline only as a failure guard.
//! The fake ground sends setpoints at 50 Hz while it waits, as a ground station would: between two
//! setpoints it blocks on the PTY for the vehicle's bytes.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::UdpSocket;
use std::os::fd::AsRawFd;
use std::process::{Child, ChildStderr, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use onboard::backend::sim_imu_wire::{ImuPacket, MotorPacket};
use protocol::{
    ArmState, AuthDecoder, AuthSender, CommandKind, Decoder, Direction, FailsafeState, Key,
    LinkDecoder, LinkSender, Message, Sender, Setpoint, Telemetry,
};
use serialport::{SerialPort, TTYPort};

static PTY_LOCK: Mutex<()> = Mutex::new(());
const BIN: &str = env!("CARGO_BIN_EXE_onboard");
/// Failure guard for every wait: far above what any of them takes on a loaded machine.
const DEADLINE: Duration = Duration::from_secs(10);

/// The newest motor packet, and a condition variable signalled on every packet.
type MotorSlot = Arc<(Mutex<Option<MotorPacket>>, Condvar)>;

/// Fake sim-link: answers motor packets with level IMU samples at 1 kHz, records the last motor
/// packet.
struct FakeSim {
    addr: std::net::SocketAddr,
    last_motor: MotorSlot,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl FakeSim {
    fn start() -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
        sock.set_read_timeout(Some(Duration::from_millis(1)))
            .expect("timeout");
        let addr = sock.local_addr().expect("addr");
        let last_motor: MotorSlot = Arc::new((Mutex::new(None), Condvar::new()));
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
                    *lm.0.lock().expect("lock") = Some(m);
                    lm.1.notify_all();
                    peer = Some(from);
                }
                if let Some(p) = peer {
                    // A live sensor is never bit-constant: the 1e-6 rad/s yaw-rate dither keeps
                    // the vehicle's frozen-IMU detection from (rightly) refusing this one.
                    let imu = ImuPacket {
                        seq,
                        gyro: [0.0, 0.0, 1e-6 * (seq % 2) as f32],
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
    /// The newest motor packet.
    fn motor(&self) -> Option<MotorPacket> {
        *self.last_motor.0.lock().expect("lock")
    }
    /// Forgets the packets so far: [`Self::motor`] is `None` until the daemon sends the next one.
    fn clear(&self) {
        *self.last_motor.0.lock().expect("lock") = None;
    }
    /// The next motor packet after [`Self::clear`] (or the newest one).
    fn wait_motor(&self) -> MotorPacket {
        let until = Instant::now() + DEADLINE;
        let (lock, cv) = &*self.last_motor;
        let mut g = lock.lock().expect("lock");
        loop {
            if let Some(m) = *g {
                return m;
            }
            let left = until.saturating_duration_since(Instant::now());
            assert!(!left.is_zero(), "no motor packet within {DEADLINE:?}");
            g = cv.wait_timeout(g, left).expect("lock").0;
        }
    }
    fn armed(&self) -> bool {
        self.motor().is_some_and(|m| m.armed)
    }
    fn stopped(&self) -> bool {
        self.motor().is_some_and(|m| !m.armed && m.duty == [0.0; 4])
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

/// The onboard process with its stderr read line by line as it comes (so a waiting test wakes on the
/// line it waits for, and a chatty daemon never blocks on a full pipe).
struct Daemon {
    child: Child,
    log: Arc<(Mutex<(String, bool)>, Condvar)>,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl Daemon {
    fn spawn(serial: &str, sim: &FakeSim) -> Self {
        Self::spawn_with(serial, sim, &["--insecure"])
    }

    /// With `auth`: `--insecure` or `--key PATH`.
    fn spawn_with(serial: &str, sim: &FakeSim, auth: &[&str]) -> Self {
        let mut child = Command::new(BIN)
            .args([
                "--serial", serial, "--baud", "57600", "--imu", "sim", "--motors", "sim",
            ])
            .args(auth)
            .args([
                "--sim-addr",
                &sim.addr.to_string(),
                "--telemetry-hz",
                "50",
                "--stats-every",
                "1",
            ])
            .env("NO_COLOR", "1")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn onboard");
        let stderr = child.stderr.take().expect("stderr piped");
        let log = Arc::new((Mutex::new((String::new(), false)), Condvar::new()));
        let l = log.clone();
        let reader = std::thread::spawn(move || read_lines(stderr, &l));
        Self {
            child,
            log,
            reader: Some(reader),
        }
    }

    fn stderr(&self) -> String {
        self.log.0.lock().expect("lock").0.clone()
    }

    /// Length of the log so far, for [`Self::wait_log`] to look only at what comes after.
    fn mark(&self) -> usize {
        self.log.0.lock().expect("lock").0.len()
    }

    /// Waits for a log line containing `needle` at or after byte `from`.
    fn wait_log(&self, from: usize, needle: &str) {
        let until = Instant::now() + DEADLINE;
        let (lock, cv) = &*self.log;
        let mut g = lock.lock().expect("lock");
        while !g.0[from..].contains(needle) {
            let left = until.saturating_duration_since(Instant::now());
            assert!(!g.1, "onboard exited before logging {needle:?}:\n{}", g.0);
            assert!(
                !left.is_zero(),
                "onboard did not log {needle:?} within {DEADLINE:?}:\n{}",
                g.0
            );
            g = cv.wait_timeout(g, left).expect("lock").0;
        }
    }

    fn running(&mut self) -> bool {
        self.child.try_wait().expect("try_wait").is_none()
    }

    /// SIGINT, then waits for the exit (reading the ground's end meanwhile, if there is one: the final
    /// heartbeat must be taken before the PTY's slave side closes) and for the whole log.
    fn sigint_and_wait(mut self, mut ground: Option<&mut Ground>) -> (ExitStatus, String) {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).expect("signal");
        let until = Instant::now() + DEADLINE;
        let status = loop {
            if let Some(g) = ground.as_deref_mut() {
                if let Some(s) = self.child.try_wait().expect("wait") {
                    break s;
                }
                // Blocks until the vehicle sends something (or 5 ms pass): the loop turns on its bytes.
                g.read_for(Duration::from_millis(5));
            } else if let Some(s) =
                common::process::wait_timeout(&mut self.child, DEADLINE).expect("wait")
            {
                break s;
            }
            assert!(
                Instant::now() < until,
                "onboard did not exit within {DEADLINE:?} of SIGINT:\n{}",
                self.stderr()
            );
        };
        if let Some(g) = ground {
            // What the vehicle wrote just before it exited.
            g.read_for(Duration::from_millis(5));
        }
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        (status, self.stderr())
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if self.running() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn read_lines(stderr: ChildStderr, log: &(Mutex<(String, bool)>, Condvar)) {
    let mut r = BufReader::new(stderr);
    let mut line = Vec::new();
    while matches!(r.read_until(b'\n', &mut line), Ok(n) if n > 0) {
        log.0
            .lock()
            .expect("lock")
            .0
            .push_str(&String::from_utf8_lossy(&line));
        log.1.notify_all();
        line.clear();
    }
    log.0.lock().expect("lock").1 = true;
    log.1.notify_all();
}

/// The ground end of the PTY: sends frames, decodes what comes back.
struct Ground {
    port: TTYPort,
    sender: LinkSender,
    decoder: LinkDecoder,
    received: Vec<Message>,
    /// Every frame sent, as bytes (to replay).
    sent: Vec<Vec<u8>>,
}

/// The setpoint period of a ground station (50 Hz).
const SETPOINT_PERIOD: Duration = Duration::from_millis(20);

impl Ground {
    fn new(port: TTYPort) -> Self {
        Self {
            port,
            sender: LinkSender::Plain(Sender::new()),
            decoder: LinkDecoder::Plain(Decoder::new()),
            received: Vec::new(),
            sent: Vec::new(),
        }
    }

    /// An authenticated ground station with `key`.
    fn keyed(port: TTYPort, key: &Key) -> Self {
        Self {
            sender: LinkSender::Auth(AuthSender::new(
                key,
                Direction::GroundToVehicle,
                0,
                u64::MAX,
            )),
            decoder: LinkDecoder::Auth(AuthDecoder::new(key, Direction::VehicleToGround, None)),
            ..Self::new(port)
        }
    }

    fn send(&mut self, m: &Message) {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let n = self.sender.encode_next(m, &mut buf).expect("encode");
        self.sent.push(buf[..n].to_vec());
        self.send_raw(&buf[..n]);
    }

    fn send_raw(&mut self, bytes: &[u8]) {
        // Before onboard opened its end (or after it closed it) the PTY refuses writes: a radio
        // would just lose the frame too.
        let _ = self.port.write_all(bytes);
    }

    fn command(&mut self, kind: CommandKind) {
        self.send(&Message::Command(protocol::Command { kind }));
    }

    /// Reads what the vehicle sends for up to `d` (returns at the first bytes).
    fn read_for(&mut self, d: Duration) {
        let mut buf = [0u8; 512];
        self.port
            .set_timeout(d.max(Duration::from_millis(1)))
            .expect("timeout");
        match self.port.read(&mut buf) {
            Ok(n) => {
                let received = &mut self.received;
                self.decoder.feed(&buf[..n], |f| received.push(f.message));
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            // No process has the slave side open (the vehicle has not opened it yet, or has closed
            // it): the master reads EIO at once and there is nothing to wait on but the next
            // setpoint slot. Pacing of the 50 Hz stream, not synchronisation.
            Err(_) => std::thread::sleep(d),
        }
    }

    /// Sends hover setpoints at 50 Hz (if `setpoints`), reading what comes back, until `done` says
    /// so; panics after [`DEADLINE`] with `what` and what was received.
    fn until<T>(
        &mut self,
        what: &str,
        setpoints: bool,
        mut done: impl FnMut(&Ground) -> Option<T>,
    ) -> T {
        let until = Instant::now() + DEADLINE;
        let mut next = Instant::now();
        loop {
            if let Some(v) = done(self) {
                return v;
            }
            assert!(
                Instant::now() < until,
                "{what}: not within {DEADLINE:?}; received {} frames, last {:?}",
                self.received.len(),
                self.received.last()
            );
            let now = Instant::now();
            if now >= next {
                if setpoints {
                    self.send(&Message::Setpoint(Setpoint::default()));
                }
                next = (next + SETPOINT_PERIOD).max(now);
            }
            self.read_for(next.saturating_duration_since(Instant::now()));
        }
    }

    /// Waits (without sending) until onboard's first heartbeat shows it has the port open.
    fn wait_for_vehicle(&mut self) {
        self.until("a heartbeat from onboard", false, |g| {
            g.received
                .iter()
                .any(|m| matches!(m, Message::Heartbeat(_)))
                .then_some(())
        });
    }

    fn acked(&self, kind: CommandKind) -> Option<bool> {
        self.received.iter().rev().find_map(|m| match m {
            Message::CommandAck(a) if a.kind == kind => Some(a.is_accepted()),
            _ => None,
        })
    }

    fn acks(&self, kind: CommandKind) -> usize {
        self.received
            .iter()
            .filter(|m| matches!(m, Message::CommandAck(a) if a.kind == kind))
            .count()
    }

    fn telemetry(&self) -> impl Iterator<Item = &Telemetry> {
        self.received.iter().filter_map(|m| match m {
            Message::Telemetry(t) => Some(t),
            _ => None,
        })
    }

    fn last_telemetry(&self) -> Option<Telemetry> {
        self.telemetry().last().copied()
    }
}

/// Sends setpoints and Arm until the vehicle accepts it (a disarmed vehicle reports the stage
/// Nominal whether or not it has heard setpoints yet, so the only sign that they arrived is that
/// Arm is no longer refused as `StaleSetpoints`), then keeps sending setpoints until the motors
/// report armed. At most 50 refusals: each answer is an event, no sleeping.
fn arm(ground: &mut Ground, sim: &FakeSim) {
    let mut accepted = None;
    for _ in 0..50 {
        let acks = ground.acks(CommandKind::Arm);
        ground.command(CommandKind::Arm);
        accepted = ground.until("an answer to Arm", true, |g| {
            (g.acks(CommandKind::Arm) > acks).then(|| g.acked(CommandKind::Arm))
        });
        if accepted == Some(true) {
            break;
        }
    }
    assert_eq!(accepted, Some(true), "Arm refused");
    ground.until("armed motors after the Arm ack", true, |_| {
        sim.armed().then_some(())
    });
}

fn pty_pair() -> (TTYPort, String) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let name = slave.name().expect("slave has a name");
    drop(slave);
    // posix_openpt gives no O_CLOEXEC: without this the onboard child inherits the master and
    // the PTY can never vanish while it runs.
    common::fd::set_cloexec_raw(master.as_raw_fd()).expect("set FD_CLOEXEC");
    (master, name)
}

/// A PTY pair, the onboard daemon on its slave side, and a fake ground station on its master.
fn start_onboard(sim: &FakeSim) -> (Daemon, Ground) {
    let (master, name) = pty_pair();
    let daemon = Daemon::spawn(&name, sim);
    (daemon, Ground::new(master))
}

#[test]
fn arm_fly_kill_and_sigint_over_a_pty() {
    let _guard = PTY_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let sim = FakeSim::start();
    let (daemon, mut ground) = start_onboard(&sim);
    ground.wait_for_vehicle();

    // Setpoints, not armed: the motor packets say so.
    let m = ground.until("a motor packet while disarmed", true, |_| sim.motor());
    assert!(!m.armed && m.duty == [0.0; 4], "{m:?}");

    arm(&mut ground, &sim);
    // The vehicle's own telemetry reports the arm: ten frames of it, all armed.
    let before = ground.telemetry().count();
    ground.until("ten telemetry frames after the arm", true, |g| {
        (g.telemetry().count() >= before + 10).then_some(())
    });
    let tel: Vec<Telemetry> = ground.telemetry().skip(before).copied().collect();
    assert!(tel.iter().all(|t| t.arm == ArmState::Armed), "{tel:?}");
    // Level hover setpoint with ũ = 0 and a level IMU: about the 50 % hover duty.
    let m = sim.motor().expect("motor packet");
    assert!(m.armed, "{m:?}");
    assert!(m.duty.iter().all(|d| (0.3..0.7).contains(d)), "{m:?}");

    ground.command(CommandKind::Kill);
    ground.until("motors stopped after Kill", true, |g| {
        (g.acked(CommandKind::Kill) == Some(true) && sim.stopped()).then_some(())
    });
    let killed = ground.until("telemetry saying Killed", true, |g| {
        g.last_telemetry().filter(|t| t.arm == ArmState::Killed)
    });
    assert_eq!(killed.pwm_duty, [0.0; 4], "{killed:?}");

    ground.command(CommandKind::Disarm);
    arm(&mut ground, &sim);

    let (status, stderr) = daemon.sigint_and_wait(Some(&mut ground));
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
    let (mut daemon, mut ground) = start_onboard(&sim);
    ground.wait_for_vehicle();
    arm(&mut ground, &sim);

    let mark = daemon.mark();
    drop(ground); // The radio is gone: the PTY disappears.
    daemon.wait_log(mark, "serial: lost");
    daemon.wait_log(mark, "Hold -> LevelDescend");
    // Still running, still armed, now descending on the failsafe (no touchdown: the fake IMU
    // reports no motion, and the backstop is 20 s): a motor packet sent after the failsafe began
    // says so.
    sim.clear();
    let m = sim.wait_motor();
    assert!(m.armed, "{m:?}");
    assert!(daemon.running(), "onboard must survive a vanished port");

    let (status, stderr) = daemon.sigint_and_wait(None);
    assert_eq!(status.code(), Some(0), "stderr:\n{stderr}");
    assert!(!sim.armed(), "{:?}", sim.motor());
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
    let e = run_expect_exit2(&["--serial", "/dev/ttyNOPE", "--no-realtime", "--insecure"]);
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
    let daemon = Daemon::spawn(link.to_str().expect("utf8"), &sim);
    let mut ground = Ground::new(master_a);
    ground.wait_for_vehicle();
    arm(&mut ground, &sim);

    // The radio vanishes until the vehicle is in LevelDescend, then comes back as PTY B under the
    // same name.
    let mark = daemon.mark();
    drop(ground);
    daemon.wait_log(mark, "serial: lost");
    daemon.wait_log(mark, "Hold -> LevelDescend");
    let (master_b, name_b) = pty_pair();
    std::fs::remove_file(&link).expect("rm symlink");
    std::os::unix::fs::symlink(&name_b, &link).expect("symlink");
    let mut ground = Ground::new(master_b);
    // The daemon retries with backoff (at most 2 s); frames resume and the vehicle reports Nominal
    // again, still armed.
    let last = ground.until("Nominal telemetry through the reopened port", true, |g| {
        g.last_telemetry()
            .filter(|t| t.failsafe == FailsafeState::Nominal)
    });
    assert_eq!(last.arm, ArmState::Armed, "{last:?}");
    assert!(sim.armed(), "{:?}", sim.motor());

    let (status, stderr) = daemon.sigint_and_wait(Some(&mut ground));
    let _ = std::fs::remove_file(&link);
    assert_eq!(status.code(), Some(0), "stderr:\n{stderr}");
    assert!(stderr.contains("serial: lost"), "{stderr}");
    assert!(stderr.contains("serial: reopened"), "{stderr}");
    // On recovery (a disarmed vehicle reads Nominal from boot: no transition when the first
    // setpoint arrives).
    assert_eq!(
        stderr.matches("LevelDescend -> Nominal").count(),
        1,
        "{stderr}"
    );
    // The exit summary counts them: Nominal -> Hold -> LevelDescend -> Nominal.
    assert!(
        stderr.contains("onboard: failsafe: transitions 3 auto-disarms 0 | imu faults: spikes 0"),
        "{stderr}"
    );
}

#[test]
fn a_keyed_daemon_refuses_unauthenticated_and_replayed_commands_and_counts_them() {
    let _guard = PTY_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let sim = FakeSim::start();
    let dir = std::env::temp_dir().join(format!("onboard-keyed-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("mkdir");
    let key_path = dir.join("link.key");
    common::link_auth::generate_key_file(&key_path).expect("keygen");
    let key = common::link_auth::load_key(&key_path).expect("key");
    let hex = std::fs::read_to_string(&key_path).expect("read");
    let (master, name) = pty_pair();
    let daemon = Daemon::spawn_with(&name, &sim, &["--key", key_path.to_str().expect("utf8")]);
    let mut ground = Ground::keyed(master, &key);
    ground.wait_for_vehicle();

    // Downgrade: five unauthenticated setpoints and five unauthenticated arms, between keyed
    // setpoints. None is acted on: no ack, the motors stay off.
    let mut plain = Sender::new();
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    for _ in 0..5 {
        let n = plain
            .encode_next(&Message::Setpoint(Setpoint::default()), &mut buf)
            .expect("encode");
        ground.send_raw(&buf[..n]);
        let arm = Message::Command(protocol::Command {
            kind: CommandKind::Arm,
        });
        let n = plain.encode_next(&arm, &mut buf).expect("encode");
        ground.send_raw(&buf[..n]);
    }
    let before = ground.telemetry().count();
    ground.until("five telemetry frames after the downgrade", true, |g| {
        (g.telemetry().count() >= before + 5).then_some(())
    });
    assert_eq!(ground.acks(CommandKind::Arm), 0);
    assert!(!sim.armed());

    // Authenticated: arm, then disarm; capture the arm frame.
    arm(&mut ground, &sim);
    let arm_frame = ground
        .sent
        .iter()
        .rev()
        .find(|f| f[0] == 0xB2)
        .expect("the keyed arm frame")
        .clone();
    ground.command(CommandKind::Disarm);
    ground.until("motors off after Disarm", true, |g| {
        (g.acked(CommandKind::Disarm) == Some(true) && !sim.armed()).then_some(())
    });
    // Replay the captured arm three times: refused, not acked, the motors stay off.
    let acks = ground.acks(CommandKind::Arm);
    for _ in 0..3 {
        ground.send_raw(&arm_frame);
    }
    let before = ground.telemetry().count();
    ground.until("ten telemetry frames after the replays", true, |g| {
        (g.telemetry().count() >= before + 10).then_some(())
    });
    assert_eq!(
        ground.acks(CommandKind::Arm),
        acks,
        "a replayed arm was acked"
    );
    assert!(!sim.armed());
    assert_eq!(
        ground.last_telemetry().map(|t| t.arm),
        Some(ArmState::Disarmed)
    );

    let (status, stderr) = daemon.sigint_and_wait(Some(&mut ground));
    assert_eq!(status.code(), Some(0), "stderr:\n{stderr}");
    assert!(stderr.contains("link (authenticated)"), "{stderr}");
    assert!(stderr.contains("replays 3 "), "{stderr}");
    assert!(stderr.contains("downgrades 10 "), "{stderr}");
    assert!(stderr.contains("mac_failures 0 "), "{stderr}");
    assert!(!stderr.contains("UNAUTHENTICATED"), "{stderr}");
    assert!(
        !stderr.contains(hex.trim()) && !stderr.contains(&hex[..16]),
        "{stderr}"
    );
    // The ground's decoder refused nothing: every vehicle frame came authenticated.
    let s = ground.decoder.stats();
    assert_eq!((s.mac_failures, s.downgrades, s.replays), (0, 0, 0));
    assert!(dir.join("link.key.onboard.state").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
