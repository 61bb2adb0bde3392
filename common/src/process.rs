//! Child processes and what /proc says about a process.

use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

/// Resident memory (VmRSS) of process `pid` [KiB], from `/proc/<pid>/status`; `None` if the process or
/// /proc is gone or the line is missing. `vm_rss_kib(std::process::id())` for this process.
pub fn vm_rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    parse_vm_rss(&status)
}

fn parse_vm_rss(status: &str) -> Option<u64> {
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Waits up to `limit` for `child` to exit: `Some(status)` if it did (reaped), `None` if it is still
/// running at the deadline (not killed: the caller decides). Polls `try_wait` at 1 ms, growing to 20 ms,
/// so a quick exit is seen quickly and a long wait costs little.
pub fn wait_timeout(child: &mut Child, limit: Duration) -> std::io::Result<Option<ExitStatus>> {
    let until = Instant::now() + limit;
    let mut nap = Duration::from_millis(1);
    loop {
        if let Some(s) = child.try_wait()? {
            return Ok(Some(s));
        }
        let now = Instant::now();
        if now >= until {
            return Ok(None);
        }
        std::thread::sleep(nap.min(until - now));
        nap = (nap * 2).min(Duration::from_millis(20));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;

    #[test]
    fn parses_the_status_line() {
        assert_eq!(
            parse_vm_rss("Name:\tx\nVmRSS:\t   3456 kB\nVmSwap: 0 kB\n"),
            Some(3456)
        );
        assert_eq!(parse_vm_rss("Name:\tx\n"), None);
        let own = vm_rss_kib(std::process::id()).expect("own VmRSS");
        // A test binary is at least a few hundred KiB resident and far below a GiB.
        assert!((100..1 << 20).contains(&own), "{own} KiB");
        assert_eq!(vm_rss_kib(u32::MAX), None);
    }

    #[test]
    fn returns_the_status_of_a_child_that_exits() {
        let mut c = Command::new("sh")
            .args(["-c", "exit 3"])
            .spawn()
            .expect("sh");
        let s = wait_timeout(&mut c, Duration::from_secs(10)).expect("wait");
        assert_eq!(s.and_then(|s| s.code()), Some(3));
    }

    #[test]
    fn gives_up_at_the_limit_without_killing() {
        let mut c = Command::new("sleep").arg("30").spawn().expect("sleep");
        let t0 = Instant::now();
        let s = wait_timeout(&mut c, Duration::from_millis(50)).expect("wait");
        let waited = t0.elapsed();
        assert!(s.is_none());
        assert!(waited >= Duration::from_millis(50), "{waited:?}");
        assert!(c.try_wait().expect("try_wait").is_none(), "still running");
        c.kill().expect("kill");
        assert!(
            wait_timeout(&mut c, Duration::from_secs(10))
                .expect("wait")
                .is_some()
        );
    }
}
