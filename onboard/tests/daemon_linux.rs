//! The real `onboard` binary with `--imu linux --motors linux` against a fake sysfs tree (IIO
//! gyro/accelerometer files, a PWM chip with four exported channels) and a PTY radio: arming
//! drives the PWM duty files inside the ESC pulse range, SIGINT writes the stop pulse and
//! disables the outputs.

use std::fs;
use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use protocol::{CommandKind, Message, Setpoint};
use serialport::{SerialPort, TTYPort};

const BIN: &str = env!("CARGO_BIN_EXE_onboard");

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

#[test]
fn linux_backends_drive_sysfs_pwm_and_stop_on_sigint() {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_nanos();
    let root: PathBuf =
        std::env::temp_dir().join(format!("onboard-sysfs-{}-{nanos}", std::process::id()));
    fake_sysfs(&root);
    let config = root.join("onboard.toml");
    write(
        &config,
        &format!(
            "[imu]\nbackend = \"linux\"\n[motors]\nbackend = \"linux\"\n[linux]\nsysfs_root = \"{}\"\n",
            root.display()
        ),
    );

    let (mut master, slave) = TTYPort::pair().expect("pty pair");
    let name = slave.name().expect("name");
    drop(slave);
    // SAFETY: fcntl(F_SETFD) on an fd we own; no memory is passed.
    let rc = unsafe { libc::fcntl(master.as_raw_fd(), libc::F_SETFD, libc::FD_CLOEXEC) };
    assert_eq!(rc, 0);
    master
        .set_timeout(Duration::from_millis(5))
        .expect("timeout");
    let mut child = Command::new(BIN)
        .args([
            "--config",
            config.to_str().expect("utf8"),
            "--serial",
            &name,
        ])
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn onboard");

    let chip = root.join("class/pwm/pwmchip0");
    // Opening the backends set the period and enabled the outputs at the stop pulse.
    let deadline = Instant::now() + Duration::from_secs(10);
    while first_line(&chip.join("pwm3/enable")) != "1" {
        assert!(Instant::now() < deadline, "PWM never enabled");
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(first_line(&chip.join("pwm0/period")), "2500000");
    assert_eq!(first_line(&chip.join("pwm0/duty_cycle")), "1000000");

    // Setpoints at 50 Hz, arm after 0.3 s, fly 0.5 s.
    let mut sink = [0u8; 512];
    for seq in 0..40u8 {
        let m = if seq == 15 {
            Message::Command(protocol::Command {
                kind: CommandKind::Arm,
            })
        } else {
            Message::Setpoint(Setpoint::default())
        };
        let _ = master.write_all(&frame(&m, seq));
        let _ = master.read(&mut sink);
        std::thread::sleep(Duration::from_millis(20));
    }
    let pulses: Vec<u64> = (0..4)
        .map(|ch| {
            first_line(&chip.join(format!("pwm{ch}/duty_cycle")))
                .parse()
                .expect("number")
        })
        .collect();
    // Hover is about 50 % duty → about 1.5 ms; anything strictly inside the range means armed.
    for p in &pulses {
        assert!((1_200_000..1_800_000).contains(p), "pulses {pulses:?}");
    }

    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).expect("signal");
    let status = child.wait().expect("wait");
    let mut stderr = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut stderr);
    }
    assert_eq!(status.code(), Some(0), "stderr:\n{stderr}");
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
    assert!(stderr.contains("imu Linux, motors Linux"), "{stderr}");
    let _ = fs::remove_dir_all(&root);
}
