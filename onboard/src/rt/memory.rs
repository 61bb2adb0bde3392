//! Resident memory of this process, from /proc/self/status (for the exit summary and the
//! timing benchmark).

/// VmRSS \[KiB\], `None` if /proc is unavailable or the line is missing.
pub fn vm_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    parse_vm_rss(&status)
}

fn parse_vm_rss(status: &str) -> Option<u64> {
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse().ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_status_line() {
        assert_eq!(
            parse_vm_rss("Name:\tx\nVmRSS:\t   3456 kB\nVmSwap: 0 kB\n"),
            Some(3456)
        );
        assert_eq!(parse_vm_rss("Name:\tx\n"), None);
        assert!(vm_rss_kib().is_some_and(|k| k > 0));
    }
}
