//! The real `onboard` binary with `--imu linux --motors linux` against a fake sysfs tree (IIO
//! gyro/accelerometer files, a PWM chip with four exported channels) and a PTY radio: arming
//! drives the PWM duty files inside the ESC pulse range, SIGINT writes the stop pulse and
//! disables the outputs.
//!
//! Every wait is on an event (a sysfs file taking a value, a frame from the vehicle, the exit), with
//! a generous deadline only as a failure guard.

use std::fs;
use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use protocol::{
    CommandAck, CommandKind, Decoder, Message, PreflightCheck, RefusalReason, Setpoint,
};
use serialport::{SerialPort, TTYPort};

mod support;

const BIN: &str = env!("CARGO_BIN_EXE_onboard");
/// Failure guard for every wait: far above what any of them takes on a loaded machine.
const DEADLINE: Duration = Duration::from_secs(10);

fn write(path: &Path, text: &str) {
    fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    fs::write(path, text).expect("write");
}

/// First line of a sysfs-like file (the daemon overwrites at offset 0 without truncating).
fn first_line(path: &Path) -> String {
    fs::read_to_string(path)
        .expect("read")
        .lines()
        .next()
        .unwrap_or("")
        .to_string()
}

fn fake_pwm(sys: &Path) {
    let chip = sys.join("class/pwm/pwmchip0");
    write(&chip.join("export"), "");
    for ch in 0..4 {
        for attr in ["period", "duty_cycle", "enable"] {
            write(&chip.join(format!("pwm{ch}/{attr}")), "0\n");
        }
    }
}

fn fake_sysfs(root: &Path) {
    // Level and still: gyro 0, accelerometer +g on the chip's z (FLU mounting).
    let dev = root.join("bus/iio/devices/iio:device0");
    for axis in ["x", "y", "z"] {
        write(&dev.join(format!("in_anglvel_{axis}_raw")), "0\n");
        let raw = if axis == "z" { "981\n" } else { "0\n" };
        write(&dev.join(format!("in_accel_{axis}_raw")), raw);
    }
    write(&dev.join("in_anglvel_scale"), "0.001\n");
    write(&dev.join("in_accel_scale"), "0.01\n");
    let chip = root.join("class/pwm/pwmchip0");
    write(&chip.join("export"), "");
    for ch in 0..4 {
        for attr in ["period", "duty_cycle", "enable"] {
            write(&chip.join(format!("pwm{ch}/{attr}")), "0\n");
        }
    }
}

fn frame(m: &Message, seq: u8) -> Vec<u8> {
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    let n = protocol::encode(m, seq, &mut buf).expect("encodes");
    buf[..n].to_vec()
}

/// The four channels' pulse widths [ns].
fn pulses(chip: &Path) -> Vec<u64> {
    (0..4)
        .map(|ch| {
            first_line(&chip.join(format!("pwm{ch}/duty_cycle")))
                .parse()
                .expect("number")
        })
        .collect()
}

/// Waits until `done` holds, re-reading the files it looks at between naps that grow from 1 to 10 ms
/// (the daemon writing the file is the event; sysfs-like files give no notification).
fn wait_files(what: &str, mut done: impl FnMut() -> bool) {
    let until = Instant::now() + DEADLINE;
    let mut nap = Duration::from_millis(1);
    while !done() {
        assert!(Instant::now() < until, "{what}: not within {DEADLINE:?}");
        std::thread::sleep(nap);
        nap = (nap * 2).min(Duration::from_millis(10));
    }
}

/// The ground end of the radio: setpoints at 50 Hz, the vehicle's frames decoded.
struct Ground {
    port: TTYPort,
    seq: u8,
    decoder: Decoder,
    received: Vec<Message>,
}

impl Ground {
    fn send(&mut self, m: &Message) {
        let _ = self.port.write_all(&frame(m, self.seq));
        self.seq = self.seq.wrapping_add(1);
    }

    /// Sends setpoints at 50 Hz, blocking on the PTY for the vehicle's bytes in between, until `done`.
    fn until(&mut self, what: &str, mut done: impl FnMut(&Ground) -> bool) {
        let until = Instant::now() + DEADLINE;
        let mut next = Instant::now();
        let mut buf = [0u8; 512];
        while !done(self) {
            assert!(
                Instant::now() < until,
                "{what}: not within {DEADLINE:?}; received {:?}",
                self.received.last()
            );
            let now = Instant::now();
            if now >= next {
                self.send(&Message::Setpoint(Setpoint::default()));
                next = (next + Duration::from_millis(20)).max(now);
            }
            let wait = next.saturating_duration_since(Instant::now());
            self.port
                .set_timeout(wait.max(Duration::from_millis(1)))
                .expect("timeout");
            match self.port.read(&mut buf) {
                Ok(n) => {
                    let received = &mut self.received;
                    self.decoder.feed(&buf[..n], |f| received.push(f.message));
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                // The vehicle has not opened its end yet (EIO at once): wait for the next slot.
                Err(_) => std::thread::sleep(wait),
            }
        }
    }
}

/// A running daemon on the fake tree, armed and flying (PWM inside the throttle range).
struct Armed {
    /// Feeds the buffered IMU's FIFO until the daemon closes it.
    feeder: Option<std::thread::JoinHandle<u64>>,
    root: PathBuf,
    chip: PathBuf,
    child: std::process::Child,
    ground: Ground,
    stderr: std::thread::JoinHandle<String>,
}

/// How the fake IMU is read: `in_*_raw` files, or the IIO buffer fed at 1 kHz.
#[derive(Clone, Copy, PartialEq)]
enum ImuKind {
    Sysfs,
    Buffer,
}

/// Writes level, still scans stamped with CLOCK_MONOTONIC every millisecond into the FIFO until
/// the reader goes away; returns the number written.
fn feed(node: PathBuf) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        use support::fake_iio_buffer::scan;
        // Blocks until the daemon opened its end.
        let mut w = fs::OpenOptions::new()
            .write(true)
            .open(&node)
            .expect("FIFO");
        let mut n = 0u64;
        loop {
            let now = onboard::rt::clock::monotonic_now().as_nanos() as i64;
            // ±1 LSB of gyro noise, as a real sensor has: not a frozen vector.
            let noise = (n % 3) as i64 - 1;
            if w.write_all(&scan(now, [0, 0, 2048], [noise, 0, 0]))
                .is_err()
            {
                return n;
            }
            n += 1;
            std::thread::sleep(Duration::from_millis(1));
        }
    })
}

fn start_and_arm(tag: &str) -> Armed {
    start_and_arm_with(tag, ImuKind::Sysfs)
}

fn start_and_arm_with(tag: &str, imu: ImuKind) -> Armed {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_nanos();
    let root: PathBuf = std::env::temp_dir().join(format!(
        "onboard-sysfs-{tag}-{}-{nanos}",
        std::process::id()
    ));
    let (sys, linux_extra, feeder) = match imu {
        ImuKind::Sysfs => {
            fake_sysfs(&root);
            (root.clone(), String::new(), None)
        }
        ImuKind::Buffer => {
            let fake = support::fake_iio_buffer::FakeIioBuffer::new(&root);
            fake_pwm(&fake.sys);
            let extra = format!(
                "imu_interface = \"buffer\"\ndev_root = \"{}\"\nimu_sample_hz = 1000.0\n",
                root.join("dev").display()
            );
            (fake.sys.clone(), extra, Some(feed(fake.node.clone())))
        }
    };
    let config = root.join("onboard.toml");
    write(
        &config,
        &format!(
            // No start-up gyro calibration: these tests arm as soon as the link is up.
            "[imu]\nbackend = \"linux\"\n[motors]\nbackend = \"linux\"\n[linux]\nsysfs_root = \"{}\"\ngyro_cal_s = 0.0\n{linux_extra}",
            sys.display()
        ),
    );

    let (master, slave) = TTYPort::pair().expect("pty pair");
    let name = slave.name().expect("name");
    drop(slave);
    // The child must not inherit the master (posix_openpt gives no O_CLOEXEC).
    common::fd::set_cloexec_raw(master.as_raw_fd()).expect("set FD_CLOEXEC");
    let mut child = Command::new(BIN)
        .args([
            "--config",
            config.to_str().expect("utf8"),
            "--serial",
            &name,
            "--insecure",
        ])
        .env("NO_COLOR", "1")
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn onboard");
    // Read the log as it comes, so the daemon never blocks on a full pipe. It ends when every
    // writer is gone: the daemon and its motor watchdog.
    let mut err_pipe = child.stderr.take().expect("stderr piped");
    let stderr = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = err_pipe.read_to_string(&mut text);
        text
    });

    let chip = sys.join("class/pwm/pwmchip0");
    // Opening the backends configured the outputs at the stop pulse and left them disabled.
    wait_files("PWM outputs configured", || {
        first_line(&chip.join("pwm3/period")) == "2500000"
    });
    assert_eq!(first_line(&chip.join("pwm0/duty_cycle")), "1000000");
    assert_eq!(
        first_line(&chip.join("pwm0/enable")),
        "0",
        "no pulses while disarmed"
    );

    let mut ground = Ground {
        port: master,
        seq: 0,
        decoder: Decoder::new(),
        received: Vec::new(),
    };
    // Setpoints until the vehicle is heard (radio open, Disarmed: still no pulses), then Arm until
    // it is accepted, and setpoints until the duty files leave the stop pulse.
    ground.until("the vehicle's first heartbeat", |g| {
        g.received
            .iter()
            .any(|m| matches!(m, Message::Heartbeat(_) | Message::Telemetry(_)))
    });
    assert_eq!(
        first_line(&chip.join("pwm0/enable")),
        "0",
        "radio open and the vehicle Disarmed: still no pulses"
    );
    arm_until_accepted(&mut ground);
    ground.until("PWM above the stop pulse", |_| {
        pulses(&chip).iter().all(|&p| p > 1_000_000)
    });
    let pulses = pulses(&chip);
    // Hover is about 50 % duty → about 1.5 ms; anything strictly inside the range means armed.
    for p in &pulses {
        assert!((1_200_000..1_800_000).contains(p), "pulses {pulses:?}");
    }
    for ch in 0..4 {
        assert_eq!(
            first_line(&chip.join(format!("pwm{ch}/enable"))),
            "1",
            "armed"
        );
    }
    Armed {
        feeder,
        root,
        chip,
        child,
        ground,
        stderr,
    }
}

fn assert_stopped(chip: &Path) {
    for ch in 0..4 {
        assert_eq!(
            first_line(&chip.join(format!("pwm{ch}/duty_cycle"))),
            "1000000",
            "stop pulse"
        );
        assert_eq!(
            first_line(&chip.join(format!("pwm{ch}/enable"))),
            "0",
            "outputs disabled"
        );
    }
}

#[test]
fn linux_backends_drive_sysfs_pwm_and_stop_on_sigint() {
    let Armed {
        root,
        chip,
        mut child,
        ground,
        stderr,
        ..
    } = start_and_arm("sigint");
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).expect("signal");
    let status = common::process::wait_timeout(&mut child, DEADLINE)
        .expect("wait")
        .unwrap_or_else(|| panic!("onboard did not exit within {DEADLINE:?} of SIGINT"));
    let stderr = stderr.join().expect("stderr reader");
    drop(ground);
    assert_eq!(status.code(), Some(0), "stderr:\n{stderr}");
    assert_stopped(&chip);
    assert!(stderr.contains("imu Linux, motors Linux"), "{stderr}");
    assert!(stderr.contains("motor watchdog: pid"), "{stderr}");
    let _ = fs::remove_dir_all(&root);
}

/// SIGKILL leaves no chance to the daemon's own shutdown path: the motor watchdog process sees
/// its heartbeat pipe close and writes the stop pulse, then disables the outputs.
#[test]
fn sigkill_of_the_armed_daemon_ends_with_the_motors_stopped_by_the_watchdog() {
    let Armed {
        root,
        chip,
        mut child,
        ground,
        stderr,
        ..
    } = start_and_arm("sigkill");
    child.kill().expect("SIGKILL");
    let status = common::process::wait_timeout(&mut child, DEADLINE)
        .expect("wait")
        .expect("SIGKILL ends it");
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&status),
        Some(9)
    );
    // The stderr pipe closes when the watchdog, its last writer, has done its job and exited.
    let stderr = stderr.join().expect("stderr reader");
    drop(ground);
    assert_stopped(&chip);
    assert!(
        stderr.contains("heartbeat pipe closed; motors stopped, outputs disabled"),
        "{stderr}"
    );
    let _ = fs::remove_dir_all(&root);
}

/// The buffered IIO interface in the real daemon: scans with the sensor's CLOCK_MONOTONIC
/// timestamps keep the IMU fresh for the arming check, and SIGINT stops it cleanly.
#[test]
fn the_buffered_imu_flies_the_daemon_from_timestamped_scans() {
    let Armed {
        feeder,
        root,
        chip,
        mut child,
        ground,
        stderr,
    } = start_and_arm_with("buffer", ImuKind::Buffer);
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).expect("signal");
    let status = common::process::wait_timeout(&mut child, DEADLINE)
        .expect("wait")
        .unwrap_or_else(|| panic!("onboard did not exit within {DEADLINE:?} of SIGINT"));
    let stderr = stderr.join().expect("stderr reader");
    drop(ground);
    let fed = feeder.expect("feeder").join().expect("feeder thread");
    assert_eq!(status.code(), Some(0), "stderr:\n{stderr}");
    // The arming above is the proof that the scans kept the IMU fresh (an Arm is refused with
    // StaleImu otherwise); how many the feeder got written before SIGINT is scheduling: 10 on a
    // loaded machine once, hundreds when idle.
    assert!(fed > 0, "scans written: {fed}");
    assert_stopped(&chip);
    assert_eq!(
        fs::read_to_string(root.join("sys/bus/iio/devices/iio:device0/sampling_frequency"))
            .expect("read")
            .trim(),
        "1000"
    );
    let _ = fs::remove_dir_all(&root);
}

/// The pre-flight check in the real daemon refuses the Arm itself: the ack says refused and
/// names `check`, no ack ever says accepted, no heartbeat or telemetry ever says Armed, and no
/// pulse reaches the (fake) ESCs.
/// Starts the daemon on a fake tree prepared by `setup` with `extra` appended to the config,
/// sends Arm (resent while it is refused for stale setpoints, as before the first setpoint) until
/// another answer, waits for a heartbeat after it, stops the daemon with SIGINT and returns its log.
fn arming_refused(tag: &str, setup: impl Fn(&Path), extra: &str, check: PreflightCheck) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_nanos();
    let root = std::env::temp_dir().join(format!(
        "onboard-preflight-{tag}-{}-{nanos}",
        std::process::id()
    ));
    fake_sysfs(&root);
    setup(&root);
    let config = root.join("onboard.toml");
    write(
        &config,
        &format!(
            "[imu]\nbackend = \"linux\"\n[motors]\nbackend = \"linux\"\n[linux]\nsysfs_root = \"{}\"\n{extra}",
            root.display()
        ),
    );
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let name = slave.name().expect("name");
    drop(slave);
    common::fd::set_cloexec_raw(master.as_raw_fd()).expect("set FD_CLOEXEC");
    let mut child = Command::new(BIN)
        .args([
            "--config",
            config.to_str().expect("utf8"),
            "--serial",
            &name,
            "--insecure",
        ])
        .env("NO_COLOR", "1")
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn onboard");
    let mut err_pipe = child.stderr.take().expect("stderr piped");
    let stderr = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = err_pipe.read_to_string(&mut text);
        text
    });
    let chip = root.join("class/pwm/pwmchip0");
    let mut ground = Ground {
        port: master,
        seq: 0,
        decoder: Decoder::new(),
        received: Vec::new(),
    };
    // Resent while refused for what a loaded test machine causes at start (setpoints not yet
    // heard, loop deadlines missed: the latter are checked before the battery).
    let answered = arm_until(&mut ground, |a| {
        !matches!(
            a.status.refusal(),
            Some(
                RefusalReason::StaleSetpoints
                    | RefusalReason::Preflight(
                        PreflightCheck::LoopMissedTicks | PreflightCheck::LoopOverrun
                    )
            )
        )
    });
    assert_eq!(
        ground.received[answered],
        Message::CommandAck(CommandAck::refused(
            CommandKind::Arm,
            RefusalReason::Preflight(check)
        ))
    );
    ground.until("a heartbeat after the refusal", |g| {
        g.received[answered..]
            .iter()
            .any(|m| matches!(m, Message::Heartbeat(_)))
    });
    let armed = ground.received.iter().any(|m| match m {
        Message::CommandAck(a) => a.is_accepted(),
        Message::Heartbeat(h) => h.arm != protocol::ArmState::Disarmed,
        Message::Telemetry(t) => t.arm != protocol::ArmState::Disarmed,
        _ => false,
    });
    assert!(
        !armed,
        "accepted or armed at some point: {:?}",
        ground.received
    );
    for ch in 0..4 {
        assert_eq!(
            first_line(&chip.join(format!("pwm{ch}/enable"))),
            "0",
            "no pulses"
        );
    }
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).expect("signal");
    let status = common::process::wait_timeout(&mut child, DEADLINE)
        .expect("wait")
        .expect("exits");
    let stderr = stderr.join().expect("stderr");
    drop(ground);
    assert_eq!(status.code(), Some(0), "{stderr}");
    let _ = fs::remove_dir_all(&root);
    stderr
}

/// Sends Arm (resent every 200 ms, as the ground does) with setpoints flowing until the vehicle
/// accepts it; returns the index of the accepting ack in `received`. A disarmed vehicle reads
/// Nominal whatever its setpoints' age, so only the ack says they were fresh; an Arm written before
/// the daemon opened its port is discarded with the stale input at open and never answered, and
/// one before the first setpoint is refused as StaleSetpoints.
fn arm_until_accepted(ground: &mut Ground) -> usize {
    arm_until(ground, CommandAck::is_accepted)
}

/// [`arm_until_accepted`] until an Arm ack for which `stop` holds; returns its index.
fn arm_until(ground: &mut Ground, stop: impl Fn(&CommandAck) -> bool) -> usize {
    let accepted_arm = |g: &Ground| {
        g.received.iter().position(
            |m| matches!(m, Message::CommandAck(a) if a.kind == CommandKind::Arm && stop(a)),
        )
    };
    // 50 × 200 ms: a loaded machine's loop may miss deadlines for a few seconds after start.
    for _ in 0..50 {
        if let Some(i) = accepted_arm(ground) {
            return i;
        }
        ground.send(&Message::Command(protocol::Command {
            kind: CommandKind::Arm,
        }));
        let sent = Instant::now();
        ground.until("the expected answer to Arm or a resend", |g| {
            accepted_arm(g).is_some() || sent.elapsed() > Duration::from_millis(200)
        });
    }
    accepted_arm(ground).unwrap_or_else(|| {
        let acks: Vec<&Message> = ground
            .received
            .iter()
            .filter(|m| matches!(m, Message::CommandAck(_)))
            .collect();
        panic!("Arm never answered as expected: {acks:?}")
    })
}

#[test]
fn arming_with_a_moving_gyro_is_refused_by_the_preflight_check_and_named() {
    let stderr = arming_refused(
        "gyro",
        |root| {
            write(
                &root.join("bus/iio/devices/iio:device0/in_anglvel_x_raw"),
                "300\n",
            )
        },
        "",
        PreflightCheck::GyroNotStill,
    );
    assert!(
        stderr.contains("command Arm refused: pre-flight failed: gyro not still: 0.300 rad/s"),
        "{stderr}"
    );
    assert!(!stderr.contains("armed despite"), "{stderr}");
}

#[test]
fn arming_on_a_low_battery_is_refused_by_the_preflight_check_and_named() {
    // An ADC on iio:device2 behind an 11:1 divider reading 10.90 V: below 3 × 3.7 V.
    let stderr = arming_refused(
        "battery",
        |root| {
            let adc = root.join("bus/iio/devices/iio:device2");
            write(&adc.join("in_voltage1_raw"), "1230\n");
            write(&adc.join("in_voltage1_scale"), "0.805664062\n");
        },
        "gyro_cal_s = 0.0\n[battery]\nsource = \"iio\"\niio_device = \"iio:device2\"\niio_channel = 1\ndivider = 11.0\n",
        PreflightCheck::BatteryLow,
    );
    assert!(
        stderr.contains("command Arm refused: pre-flight failed: battery low: 10.90 V < 11.10 V"),
        "{stderr}"
    );
}
