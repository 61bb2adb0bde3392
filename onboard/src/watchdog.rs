//! The motor watchdog: a separate, tiny process (`onboard watchdog`, started by the daemon) that
//! stops the motors when the 1 kHz loop stops ticking **or its process dies**.
//!
//! The loop writes one byte per tick into a pipe whose read end is the watchdog's stdin. The
//! watchdog `poll`s it with the timeout:
//! * bytes arrive: the loop is alive;
//! * nothing for `timeout_s`: the loop thread is stuck (deadlock, a blocking syscall, a priority
//!   inversion, a runaway higher-priority thread): **trip**;
//! * end of file: every write end is closed, i.e. the daemon exited — cleanly, by a panic or abort,
//!   or by SIGKILL (including systemd's stop-timeout escalation), which an in-process thread could
//!   never observe: **trip**.
//!
//! Tripping writes each channel's stop pulse to `duty_cycle`, holds it `hold_ms` so the ESCs see
//! a few stop pulses, writes 0 to `enable` (no pulses: an ESC that loses its signal stops) and
//! exits. The daemon's next tick then fails to write the pipe (EPIPE), disarms and exits 1, so a
//! loop that recovers after a stall does not fight the watchdog. The watchdog ignores
//! SIGINT/SIGTERM/SIGHUP (a Ctrl-C or systemd's SIGTERM reaches the whole process group; the
//! daemon's clean shutdown closes the pipe and the watchdog follows), runs SCHED_FIFO one
//! priority above the loop and locks its memory.
//!
//! What it cannot cover: SIGKILL of the watchdog itself together with the daemon (systemd's final
//! SIGKILL of the whole cgroup: `ExecStopPost=onboard motors-off` covers that), a kernel panic or
//! hang, a dead CPU or power rail, a PWM controller (PCA9685) that keeps its last outputs through
//! all of these. Only hardware covers those: an output-enable line driven by a GPIO that must keep
//! toggling (a retriggerable monostable / the MCU's own watchdog), or an I/O microcontroller with
//! its own failsafe (PX4's I/O coprocessor). docs/deploy.md, "Motor watchdog and hardware cut-off".

use std::io::{self, Read, Write};
use std::os::fd::AsFd;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::backend::StopPlan;

/// `\[watchdog\]` in the config file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WatchdogConfig {
    /// Start the watchdog process with sysfs PWM motors (off only for a bench without motors).
    pub enabled: bool,
    /// Loop silence that trips it \[s\], 0.01..=2. 0.25 s is 250 missed 1 kHz ticks: the vehicle is
    /// already falling, but well short of ArduCopter's 2 s, and far above scheduling jitter.
    pub timeout_s: f64,
    /// How long the stop pulse is held before the outputs are disabled \[s\], 0..=1.
    pub hold_s: f64,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            timeout_s: 0.25,
            hold_s: 0.05,
        }
    }
}

impl WatchdogConfig {
    /// Ranges of the two times.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.01..=2.0).contains(&self.timeout_s) {
            return Err(format!(
                "watchdog.timeout_s = {}: expected 0.01..=2",
                self.timeout_s
            ));
        }
        if !(0.0..=1.0).contains(&self.hold_s) {
            return Err(format!("watchdog.hold_s = {}: expected 0..=1", self.hold_s));
        }
        Ok(())
    }
}

/// The daemon's end: the child and the heartbeat pipe (non-blocking).
#[derive(Debug)]
pub struct Watchdog {
    child: Child,
    pipe: Option<ChildStdin>,
}

/// The watchdog process is gone (it tripped, or was killed): the loop must not fly on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WatchdogGone;

impl Watchdog {
    /// Starts `exe watchdog …` with `plan`; `fifo_priority` is the loop's (the watchdog takes one
    /// more, capped at 99; `None` = no real-time request).
    pub fn spawn(
        exe: &Path,
        plan: &StopPlan,
        cfg: &WatchdogConfig,
        fifo_priority: Option<i32>,
    ) -> io::Result<Self> {
        let mut cmd = Command::new(exe);
        cmd.arg("watchdog")
            .arg("--timeout-ms")
            .arg(((cfg.timeout_s * 1e3).round() as u64).to_string())
            .arg("--hold-ms")
            .arg(((cfg.hold_s * 1e3).round() as u64).to_string());
        if let Some(p) = fifo_priority {
            cmd.arg("--fifo-priority").arg((p + 1).min(99).to_string());
        }
        for (path, ns) in &plan.pulses {
            cmd.arg("--pulse").arg(format!("{}={ns}", path.display()));
        }
        for path in &plan.disables {
            cmd.arg("--disable").arg(path);
        }
        let mut child = cmd.stdin(Stdio::piped()).stdout(Stdio::piped()).spawn()?;
        let pipe = child.stdin.take().expect("stdin piped");
        set_nonblocking(&pipe)?;
        // Wait for "ready": from then on it has blocked the group's signals and holds its
        // real-time settings; a Ctrl-C before that would kill it.
        let mut out = child.stdout.take().expect("stdout piped");
        if let Err(e) = wait_ready(&mut out, READY_WAIT) {
            let _ = child.kill();
            let _ = child.wait();
            return Err(e);
        }
        Ok(Self {
            child,
            pipe: Some(pipe),
        })
    }

    /// One heartbeat (one byte, non-blocking; a full pipe is fine: the watchdog is behind on
    /// reading, not starved of heartbeats). No allocation.
    pub fn kick(&mut self) -> Result<(), WatchdogGone> {
        let Some(pipe) = self.pipe.as_mut() else {
            return Err(WatchdogGone);
        };
        match pipe.write(b"k") {
            Ok(_) => Ok(()),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(()),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => Ok(()),
            Err(_) => Err(WatchdogGone),
        }
    }

    /// Closes the pipe (the watchdog stops the motors once more and exits) and reaps it, waiting
    /// at most `limit`. Returns its exit status if it ended in time.
    pub fn finish(mut self, limit: Duration) -> Option<std::process::ExitStatus> {
        drop(self.pipe.take());
        common::process::wait_timeout(&mut self.child, limit)
            .ok()
            .flatten()
    }

    /// The watchdog's process id (for logs and tests).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

/// Longest wait for the watchdog's "ready" line.
const READY_WAIT: Duration = Duration::from_secs(5);
/// What the watchdog prints on stdout once it supervises.
pub const READY: &[u8] = b"ready\n";

/// Reads the child's stdout until [`READY`], waiting at most `limit`.
pub fn wait_ready(out: &mut (impl Read + AsFd), limit: Duration) -> io::Result<()> {
    use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
    let until = std::time::Instant::now() + limit;
    let mut got = Vec::with_capacity(READY.len());
    while got.len() < READY.len() {
        let left = until.saturating_duration_since(std::time::Instant::now());
        let ms = u16::try_from(left.as_millis()).unwrap_or(u16::MAX);
        let mut fds = [PollFd::new(out.as_fd(), PollFlags::POLLIN)];
        if poll(&mut fds, PollTimeout::from(ms)).map_err(io::Error::from)? == 0 {
            return Err(io::Error::new(
                io::ErrorKind::TimedOut,
                "the motor watchdog did not report ready",
            ));
        }
        let mut b = [0u8; 8];
        let n = out.read(&mut b)?;
        if n == 0 {
            return Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "the motor watchdog exited before it was ready",
            ));
        }
        got.extend_from_slice(&b[..n]);
    }
    if got != READY {
        return Err(io::Error::other(format!(
            "the motor watchdog said {:?} instead of ready",
            String::from_utf8_lossy(&got)
        )));
    }
    Ok(())
}

fn set_nonblocking(fd: &impl AsFd) -> io::Result<()> {
    use nix::fcntl::{FcntlArg, OFlag, fcntl};
    let flags = fcntl(fd.as_fd(), FcntlArg::F_GETFL).map_err(io::Error::from)?;
    let flags = OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK;
    fcntl(fd.as_fd(), FcntlArg::F_SETFL(flags)).map_err(io::Error::from)?;
    Ok(())
}

/// Why the watchdog stopped the motors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trip {
    /// The pipe closed: the daemon exited (cleanly or not).
    DaemonGone,
    /// No heartbeat for the timeout: the loop is stuck.
    Stalled,
}

/// The child's side: heartbeats on `input` until EOF or `timeout` of silence, then `plan`.
/// Returns why it tripped and how many writes of the plan failed.
pub fn supervise(
    input: &mut (impl Read + AsFd),
    plan: &StopPlan,
    timeout: Duration,
    hold: Duration,
) -> (Trip, usize) {
    use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
    let ms = u16::try_from(timeout.as_millis()).unwrap_or(u16::MAX);
    let mut buf = [0u8; 4096];
    let trip = loop {
        let mut fds = [PollFd::new(input.as_fd(), PollFlags::POLLIN)];
        match poll(&mut fds, PollTimeout::from(ms)) {
            Ok(0) => break Trip::Stalled,
            Ok(_) => match input.read(&mut buf) {
                Ok(0) => break Trip::DaemonGone,
                Ok(_) => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(_) => break Trip::DaemonGone,
            },
            Err(nix::errno::Errno::EINTR) => {}
            Err(_) => break Trip::DaemonGone,
        }
    };
    (trip, apply_plan(plan, hold))
}

/// Writes the stop pulses, holds, disables; returns the number of failed writes. Each write is
/// attempted whatever happened to the others.
pub fn apply_plan(plan: &StopPlan, hold: Duration) -> usize {
    let mut failed = 0;
    for (path, ns) in &plan.pulses {
        if std::fs::write(path, format!("{ns}\n")).is_err() {
            failed += 1;
        }
    }
    std::thread::sleep(hold);
    for path in &plan.disables {
        if std::fs::write(path, "0\n").is_err() {
            failed += 1;
        }
    }
    failed
}

/// `onboard watchdog`: blocks the group's signals, asks for SCHED_FIFO `fifo_priority`, then
/// [`supervise`]s stdin. Exit 0 after the daemon closed the pipe, 3 after a stall, 4 if a stop
/// write failed.
pub fn run_child(
    plan: &StopPlan,
    timeout_ms: u64,
    hold_ms: u64,
    fifo_priority: Option<i32>,
) -> std::process::ExitCode {
    use std::process::ExitCode;
    if let Err(e) = ignore_group_signals() {
        tracing::warn!("motor watchdog: cannot block SIGINT/SIGTERM/SIGHUP: {e}");
    }
    let status = common::realtime::enter_realtime(&common::realtime::RealtimeRequest {
        fifo_priority,
        lock_memory: true,
        cpu: None,
    });
    tracing::debug!(
        "motor watchdog: SCHED_FIFO {}, mlockall {}",
        status.fifo,
        status.locked
    );
    {
        let mut stdout = std::io::stdout().lock();
        let _ = stdout.write_all(READY).and_then(|()| stdout.flush());
    }
    let mut stdin = std::io::stdin().lock();
    let (trip, failed) = supervise(
        &mut stdin,
        plan,
        Duration::from_millis(timeout_ms),
        Duration::from_millis(hold_ms),
    );
    match trip {
        Trip::DaemonGone => tracing::info!(
            "motor watchdog: the daemon's heartbeat pipe closed; motors stopped, outputs disabled"
        ),
        Trip::Stalled => tracing::error!(
            "motor watchdog: no loop tick for {timeout_ms} ms; motors stopped, outputs disabled"
        ),
    }
    if failed > 0 {
        tracing::error!("motor watchdog: {failed} stop write(s) failed");
        return ExitCode::from(4);
    }
    match trip {
        Trip::DaemonGone => ExitCode::SUCCESS,
        Trip::Stalled => ExitCode::from(3),
    }
}

/// Parses `PATH=NS` (a `--pulse` argument).
pub fn parse_pulse(arg: &str) -> Result<(PathBuf, u64), String> {
    let (path, ns) = arg
        .rsplit_once('=')
        .ok_or_else(|| format!("--pulse {arg:?}: expected PATH=NANOSECONDS"))?;
    let ns = ns
        .parse()
        .map_err(|_| format!("--pulse {arg:?}: {ns:?} is not a number of nanoseconds"))?;
    Ok((PathBuf::from(path), ns))
}

/// Blocks the signals a terminal or systemd sends to the whole group (they stay pending and are
/// never delivered to this single-threaded process), so the watchdog outlives the daemon's clean
/// shutdown and then sees EOF.
pub fn ignore_group_signals() -> io::Result<()> {
    use nix::sys::signal::{SigSet, Signal};
    let mut set = SigSet::empty();
    for s in [Signal::SIGINT, Signal::SIGTERM, Signal::SIGHUP] {
        set.add(s);
    }
    set.thread_block().map_err(io::Error::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pulse_arguments_parse_or_say_why() {
        assert_eq!(
            parse_pulse("/sys/class/pwm/pwmchip0/pwm1/duty_cycle=1000000"),
            Ok((
                PathBuf::from("/sys/class/pwm/pwmchip0/pwm1/duty_cycle"),
                1_000_000
            ))
        );
        assert!(parse_pulse("/x").expect_err("no =").contains("PATH="));
        assert!(parse_pulse("/x=fast").expect_err("nan").contains("fast"));
    }

    #[test]
    fn config_ranges() {
        WatchdogConfig::default().validate().expect("default valid");
        let c = WatchdogConfig {
            timeout_s: 5.0,
            ..WatchdogConfig::default()
        };
        assert!(c.validate().expect_err("too long").contains("timeout_s"));
    }
}
