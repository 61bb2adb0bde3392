//! The ground end of the serial radio: any device path through `serialport`, and a port that vanishes
//! mid-flight (USB radio unplugged, sim-link's PTY closed) is reopened with exponential backoff instead of
//! ending the daemon.
//!
//! Only the *first* open is allowed to fail the daemon: a missing device at start is a configuration
//! error the user must see at once. Once flying, giving up would leave the vehicle without setpoints for
//! good, so the link keeps trying (the vehicle's failsafe covers the gap).

use core::time::Duration;
use std::io::{ErrorKind, Read, Write};
use std::time::Instant;

use serialport::{SerialPort, TTYPort};

/// Reopen delays: 100 ms, doubling, capped at 2 s.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    min: Duration,
    max: Duration,
    next: Duration,
}

impl Backoff {
    /// Starts at `min`, doubles up to `max`.
    pub fn new(min: Duration, max: Duration) -> Self {
        Self {
            min,
            max,
            next: min,
        }
    }

    /// The delay to wait now; the following one is twice as long (up to the cap).
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.next = (self.next * 2).min(self.max);
        d
    }

    /// Back to the shortest delay after a success.
    pub fn reset(&mut self) {
        self.next = self.min;
    }
}

impl Default for Backoff {
    fn default() -> Self {
        Self::new(Duration::from_millis(100), Duration::from_secs(2))
    }
}

/// Why the serial port could not be opened at start.
#[derive(Debug, thiserror::Error)]
#[error("cannot open serial device {path} at {baud} baud: {}", source.description)]
pub struct OpenError {
    /// The device path.
    pub path: String,
    /// The requested baud rate [bit/s].
    pub baud: u32,
    /// What the OS said.
    #[source]
    pub source: serialport::Error,
}

/// Counters for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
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
    backoff: Backoff,
    retry_at: Instant,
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
    pub fn open(path: &str, baud: u32) -> Result<Self, OpenError> {
        let port = open_port(path, baud).map_err(|source| OpenError {
            path: path.into(),
            baud,
            source,
        })?;
        Ok(Self {
            path: path.into(),
            baud,
            port: Some(port),
            backoff: Backoff::default(),
            retry_at: Instant::now(),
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
        self.stats.losses += 1;
        let delay = self.backoff.next_delay();
        self.retry_at = Instant::now() + delay;
        tracing::warn!(
            "serial {}: {what} failed ({e}); port lost, reopening in {} ms",
            self.path,
            delay.as_millis()
        );
    }

    /// Tries to reopen a lost port when its backoff delay has passed.
    pub fn maintain(&mut self) {
        if self.port.is_some() || Instant::now() < self.retry_at {
            return;
        }
        match open_port(&self.path, self.baud) {
            Ok(p) => {
                self.port = Some(p);
                self.stats.reopens += 1;
                self.backoff.reset();
                tracing::info!("serial {}: reopened", self.path);
            }
            Err(e) => {
                let delay = self.backoff.next_delay();
                self.retry_at = Instant::now() + delay;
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

    #[test]
    fn backoff_doubles_from_100ms_to_2s() {
        let mut b = Backoff::default();
        let got: Vec<u64> = (0..8).map(|_| b.next_delay().as_millis() as u64).collect();
        assert_eq!(got, [100, 200, 400, 800, 1600, 2000, 2000, 2000]);
        b.reset();
        assert_eq!(b.next_delay(), Duration::from_millis(100));
    }

    #[test]
    fn a_missing_device_is_a_clear_error() {
        let Err(e) = SerialLink::open("/dev/does-not-exist-ttyQ9", 57600) else {
            panic!("opened a device that does not exist");
        };
        let msg = e.to_string();
        assert!(msg.contains("/dev/does-not-exist-ttyQ9"), "{msg}");
        assert!(msg.contains("57600"), "{msg}");
    }

    #[test]
    fn a_vanished_port_is_reopened_after_backoff() {
        // The daemon opens a stable name (a symlink, as udev gives /dev/serial/by-id/...); dropping the pty
        // master makes the slave hang up like an unplugged USB radio, and a new pty behind the same name is
        // the radio plugged back in.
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
        let deadline = Instant::now() + Duration::from_secs(2);
        while link.is_open() && Instant::now() < deadline {
            link.read(&mut buf);
            link.write_frame(b"x");
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(!link.is_open(), "the hang-up was not noticed");
        assert_eq!(link.stats().losses, 1);
        // Still unplugged: the first retry (after 100 ms) fails and backs off without panicking.
        std::thread::sleep(Duration::from_millis(120));
        std::fs::remove_file(&name).expect("unplug");
        link.maintain();
        assert!(!link.is_open());
        assert!(!link.write_frame(b"y"));
        // Plugged back in: the next retry (200 ms later) opens it and bytes flow again.
        let (mut master2, slave2) = TTYPort::pair().expect("pty pair");
        std::os::unix::fs::symlink(slave2.name().expect("slave name"), &name).expect("symlink");
        link.maintain();
        assert!(!link.is_open(), "retried before its backoff delay");
        std::thread::sleep(Duration::from_millis(250));
        link.maintain();
        assert!(link.is_open());
        assert_eq!(link.stats().reopens, 1);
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
