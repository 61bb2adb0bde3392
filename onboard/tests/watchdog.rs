//! The motor watchdog process (`onboard watchdog`) on its own, against plain files: a stall trips
//! it after its timeout (not before), the end of its heartbeat pipe trips it at once, and the
//! signals a terminal or systemd send to the whole group do not kill it first.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_onboard");
const DEADLINE: Duration = Duration::from_secs(10);

fn tree(tag: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_nanos();
    let dir = std::env::temp_dir().join(format!("onboard-wd-{tag}-{}-{nanos}", std::process::id()));
    for ch in 0..2 {
        fs::create_dir_all(dir.join(format!("pwm{ch}"))).expect("mkdir");
        fs::write(dir.join(format!("pwm{ch}/duty_cycle")), "1500000\n").expect("write");
        fs::write(dir.join(format!("pwm{ch}/enable")), "1\n").expect("write");
    }
    dir
}

fn spawn(dir: &Path, timeout_ms: u64) -> std::process::Child {
    let mut cmd = Command::new(BIN);
    cmd.args([
        "watchdog",
        "--timeout-ms",
        &timeout_ms.to_string(),
        "--hold-ms",
        "20",
    ]);
    for ch in 0..2 {
        cmd.arg("--pulse").arg(format!(
            "{}=1000000",
            dir.join(format!("pwm{ch}/duty_cycle")).display()
        ));
        cmd.arg("--disable")
            .arg(dir.join(format!("pwm{ch}/enable")));
    }
    let mut child = cmd
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn watchdog");
    let mut out = child.stdout.take().expect("stdout");
    onboard::watchdog::wait_ready(&mut out, DEADLINE).expect("ready");
    child
}

fn stopped(dir: &Path) -> bool {
    (0..2).all(|ch| {
        fs::read_to_string(dir.join(format!("pwm{ch}/duty_cycle"))).expect("read") == "1000000\n"
            && fs::read_to_string(dir.join(format!("pwm{ch}/enable"))).expect("read") == "0\n"
    })
}

#[test]
fn a_stall_trips_after_the_timeout_and_not_before() {
    let dir = tree("stall");
    let mut child = spawn(&dir, 150);
    let mut pipe = child.stdin.take().expect("stdin");
    // 300 ms of heartbeats every 5 ms: alive, nothing written.
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(300) {
        pipe.write_all(b"k").expect("heartbeat");
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(!stopped(&dir), "tripped while heartbeats arrived");
    assert_eq!(child.try_wait().expect("try_wait"), None);
    // Silence with the pipe still open: a stalled loop.
    let last = Instant::now();
    let status = common::process::wait_timeout(&mut child, DEADLINE)
        .expect("wait")
        .expect("trips");
    let took = last.elapsed();
    assert_eq!(status.code(), Some(3), "exit 3 = stall");
    assert!(stopped(&dir));
    // 150 ms timeout + 20 ms hold; an upper bound only guards against "never".
    assert!(
        took >= Duration::from_millis(170),
        "tripped early: {took:?}"
    );
    drop(pipe);
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn the_pipe_closing_trips_at_once_and_group_signals_do_not_kill_it_first() {
    let dir = tree("eof");
    let mut child = spawn(&dir, 2000);
    let mut pipe = child.stdin.take().expect("stdin");
    pipe.write_all(b"k").expect("heartbeat");
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    // What Ctrl-C and systemd's SIGTERM deliver to every process of the group / cgroup.
    for sig in [
        nix::sys::signal::Signal::SIGINT,
        nix::sys::signal::Signal::SIGTERM,
    ] {
        nix::sys::signal::kill(pid, sig).expect("signal");
    }
    pipe.write_all(b"k")
        .expect("still alive after SIGINT and SIGTERM");
    let closed = Instant::now();
    drop(pipe);
    let status = common::process::wait_timeout(&mut child, DEADLINE)
        .expect("wait")
        .expect("exits on EOF");
    assert_eq!(status.code(), Some(0), "exit 0 = the daemon went away");
    assert!(stopped(&dir));
    // Far below the 2 s stall timeout: EOF, not a timeout, ended it.
    assert!(
        closed.elapsed() < Duration::from_millis(1500),
        "{:?}",
        closed.elapsed()
    );
    let _ = fs::remove_dir_all(&dir);
}
