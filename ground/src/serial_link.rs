//! The ground end of the serial radio: any device path through `serialport`, and a port that vanishes
//! mid-flight (USB radio unplugged, sim-link's PTY closed) is reopened with exponential backoff instead of
//! ending the daemon.
//!
//! Only the *first* open is allowed to fail the daemon: a missing device at start is a configuration
//! error the user must see at once. Once flying, giving up would leave the vehicle without setpoints for
//! good, so the link keeps trying (the vehicle's failsafe covers the gap).

use core::time::Duration;
use std::io::{ErrorKind, Read, Write};
use std::path::PathBuf;

use common::backoff::{Backoff, OpenError};
use serialport::{SerialPort, TTYPort};

/// Counters for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SerialStats {
    /// Bytes written [bytes].
    pub bytes_written: u64,
    /// Bytes read [bytes].
    pub bytes_read: u64,
    /// Frames not written because the port was down or full.
    pub writes_dropped: u64,
    /// Times the port was lost.
    pub losses: u64,
    /// Times it was reopened.
    pub reopens: u64,
}

/// A serial port that survives being unplugged.
pub struct SerialLink {
    path: String,
    baud: u32,
    port: Option<TTYPort>,
    /// Lost by a read or write, not yet scheduled for reopening (the next `maintain` does, with its `now`).
    lost: bool,
    backoff: Backoff,
    stats: SerialStats,
}

fn open_port(path: &str, baud: u32) -> Result<TTYPort, serialport::Error> {
    // Zero timeout: reads and writes never block the 100 Hz loop; it polls instead.
    let p = serialport::new(path, baud)
        .timeout(Duration::ZERO)
        .open_native()?;
    // serialport opens exclusively (TIOCEXCL): a second ground daemon cannot share the radio by mistake.
    // Stale input from before this open belongs to no frame we are waiting for.
    let _ = p.clear(serialport::ClearBuffer::Input);
    Ok(p)
}

impl SerialLink {
    /// Opens the device; fails with a clear message if it does not exist or cannot be configured.
    /// Reopens after a loss follow [`Backoff::default`] (100 ms, doubling, capped at 2 s).
    pub fn open(path: &str, baud: u32) -> Result<Self, OpenError> {
        let port = open_port(path, baud).map_err(|source| OpenError {
            path: PathBuf::from(path),
            baud,
            source: source.into(),
        })?;
        Ok(Self {
            path: path.into(),
            baud,
            port: Some(port),
            lost: false,
            backoff: Backoff::default(),
            stats: SerialStats::default(),
        })
    }

    /// Whether the port is open right now.
    pub fn is_open(&self) -> bool {
        self.port.is_some()
    }

    /// Counters so far.
    pub fn stats(&self) -> SerialStats {
        self.stats
    }

    fn lose(&mut self, what: &str, e: &std::io::Error) {
        self.port = None;
        self.lost = true;
        self.stats.losses += 1;
        tracing::warn!("serial {}: {what} failed ({e}); port lost", self.path);
    }

    /// Schedules the reopen of a port lost since the last call, and tries to reopen it when its backoff
    /// delay has passed. `now`: the caller's monotonic clock (any epoch, the same on every call).
    pub fn maintain(&mut self, now: Duration) {
        if self.port.is_some() {
            return;
        }
        if self.lost {
            self.lost = false;
            let delay = self.backoff.failed(now);
            tracing::info!(
                "serial {}: reopening in {} ms",
                self.path,
                delay.as_millis()
            );
            return;
        }
        if !self.backoff.due(now) {
            return;
        }
        match open_port(&self.path, self.baud) {
            Ok(p) => {
                self.port = Some(p);
                self.stats.reopens += 1;
                self.backoff.succeeded();
                tracing::info!("serial {}: reopened", self.path);
            }
            Err(e) => {
                let delay = self.backoff.failed(now);
                tracing::warn!(
                    "serial {}: reopen failed ({e}); next try in {} ms",
                    self.path,
                    delay.as_millis()
                );
            }
        }
    }

    /// Writes one whole frame or nothing (a half-written frame would only cost the far decoder a resync,
    /// but nothing is gained by it).
    pub fn write_frame(&mut self, frame: &[u8]) -> bool {
        let Some(port) = self.port.as_mut() else {
            self.stats.writes_dropped += 1;
            return false;
        };
        match port.write_all(frame) {
            Ok(()) => {
                self.stats.bytes_written += frame.len() as u64;
                true
            }
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => {
                // Output buffer full (a slow radio): drop this frame, the next one supersedes it.
                self.stats.writes_dropped += 1;
                false
            }
            Err(e) => {
                self.stats.writes_dropped += 1;
                self.lose("write", &e);
                false
            }
        }
    }

    /// Reads whatever is waiting (never blocks); 0 when nothing is there or the port is down.
    pub fn read(&mut self, buf: &mut [u8]) -> usize {
        let Some(port) = self.port.as_mut() else {
            return 0;
        };
        match port.read(buf) {
            Ok(0) => {
                // End of file on a tty means the other end hung up.
                let e = std::io::Error::new(ErrorKind::UnexpectedEof, "hang-up");
                self.lose("read", &e);
                0
            }
            Ok(n) => {
                self.stats.bytes_read += n as u64;
                n
            }
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => 0,
            Err(e) if e.kind() == ErrorKind::Interrupted => 0,
            Err(e) => {
                self.lose("read", &e);
                0
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn a_missing_device_is_a_clear_error() {
        let Err(e) = SerialLink::open("/dev/does-not-exist-ttyQ9", 57600) else {
            panic!("opened a device that does not exist");
        };
        let msg = e.to_string();
        assert!(
            msg.starts_with("cannot open /dev/does-not-exist-ttyQ9 at 57600 baud: "),
            "{msg}"
        );
    }

    #[test]
    fn a_vanished_port_is_reopened_after_backoff() {
        // The daemon opens a stable name (a symlink, as udev gives /dev/serial/by-id/...); dropping the pty
        // master makes the slave hang up like an unplugged USB radio, and a new pty behind the same name is
        // the radio plugged back in. The backoff runs on virtual time (`t0 + ...`): no sleeps.
        let dir = std::env::temp_dir().join(format!("ground-serial-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let name = dir.join("radio");
        let _ = std::fs::remove_file(&name);
        let (master, slave) = TTYPort::pair().expect("pty pair");
        std::os::unix::fs::symlink(slave.name().expect("slave name"), &name).expect("symlink");
        let path = name.to_str().expect("utf-8 path").to_owned();
        let mut link = SerialLink::open(&path, 57600).expect("open");
        assert!(link.write_frame(b"abc"));
        drop(master);
        drop(slave);
        let mut buf = [0u8; 16];
        // The hang-up is an I/O event: poll for it (it is there at the first read on Linux).
        let deadline = Instant::now() + Duration::from_secs(2);
        while link.is_open() && Instant::now() < deadline {
            link.read(&mut buf);
            link.write_frame(b"x");
        }
        assert!(!link.is_open(), "the hang-up was not noticed");
        assert_eq!(link.stats().losses, 1);
        let t0 = Duration::from_secs(1000);
        link.maintain(t0); // schedules the first retry at t0 + 100 ms
        // Still unplugged: the retry at 100 ms fails and backs off 200 ms without panicking.
        std::fs::remove_file(&name).expect("unplug");
        link.maintain(t0 + 99 * MS);
        link.maintain(t0 + 100 * MS);
        assert!(!link.is_open());
        assert!(!link.write_frame(b"y"));
        // Plugged back in: not before its delay (t0 + 300 ms), then bytes flow again.
        let (mut master2, slave2) = TTYPort::pair().expect("pty pair");
        std::os::unix::fs::symlink(slave2.name().expect("slave name"), &name).expect("symlink");
        link.maintain(t0 + 299 * MS);
        assert!(!link.is_open(), "retried before its backoff delay");
        link.maintain(t0 + 300 * MS);
        assert!(link.is_open());
        assert_eq!(link.stats().reopens, 1);
        assert_eq!(link.stats().losses, 1);
        assert!(link.write_frame(b"hello"));
        master2
            .set_timeout(Duration::from_secs(1))
            .expect("timeout");
        let mut got = [0u8; 5];
        master2.read_exact(&mut got).expect("read back");
        assert_eq!(&got, b"hello");
        drop(slave2);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
