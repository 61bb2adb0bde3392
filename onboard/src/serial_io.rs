//! The serial side of the daemon: one I/O thread owns the port, moves received bytes to the
//! real-time thread and frames from it to the port, through bounded channels of fixed-size
//! chunks (`sync_channel` pre-allocates its ring, so `try_send`/`try_recv` on the RT side never
//! allocate or block).
//!
//! If the port vanishes (USB radio unplugged, PTY peer gone) the thread logs it, keeps draining
//! the outgoing channel (so the RT side never sees it fill), and reopens with exponential
//! backoff. The vehicle meanwhile sees its setpoints go stale and follows the failsafe.

use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::Duration;

/// Bytes per chunk; larger than any protocol frame.
pub const CHUNK_LEN: usize = 64;
/// Chunks buffered each way (64 × 64 B ≈ 0.4 s of 9600 baud).
const CHANNEL_DEPTH: usize = 64;
/// Read timeout of the I/O thread, i.e. its polling period for outgoing chunks.
const READ_TIMEOUT: Duration = Duration::from_millis(2);

/// Up to [`CHUNK_LEN`] bytes, by value.
#[derive(Debug, Clone, Copy)]
pub struct Chunk {
    len: u8,
    data: [u8; CHUNK_LEN],
}

impl Chunk {
    /// Copies `bytes` (at most [`CHUNK_LEN`]; longer input is cut, callers split it).
    pub fn new(bytes: &[u8]) -> Self {
        let n = bytes.len().min(CHUNK_LEN);
        let mut data = [0u8; CHUNK_LEN];
        data[..n].copy_from_slice(&bytes[..n]);
        Self { len: n as u8, data }
    }

    /// The bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

/// Counters shared between the I/O thread and whoever reports them.
#[derive(Debug, Default)]
pub struct SerialStatus {
    /// The port is open right now.
    pub connected: AtomicBool,
    /// Successful reopens after a loss.
    pub reopens: AtomicU64,
    /// Received chunks dropped because the RT side did not keep up.
    pub rx_dropped: AtomicU64,
    /// Outgoing chunks dropped (port closed, or channel full).
    pub tx_dropped: AtomicU64,
    /// Bytes received.
    pub rx_bytes: AtomicU64,
    /// Bytes written.
    pub tx_bytes: AtomicU64,
}

/// The RT side's ends of the channels.
#[derive(Debug)]
pub struct SerialEnds {
    /// Received bytes.
    pub rx: Receiver<Chunk>,
    /// Bytes to send.
    pub tx: SyncSender<Chunk>,
}

impl SerialEnds {
    /// Queues `bytes` for sending without blocking; drops (and counts) when full.
    pub fn send(&self, bytes: &[u8], status: &SerialStatus) {
        for part in bytes.chunks(CHUNK_LEN) {
            if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) =
                self.tx.try_send(Chunk::new(part))
            {
                status.tx_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// Port opening failure, worded for the operator.
#[derive(Debug, thiserror::Error)]
#[error("cannot open {path}: {source}")]
pub struct OpenError {
    pub path: PathBuf,
    #[source]
    pub source: serialport::Error,
}

/// Reopen policy.
#[derive(Debug, Clone, Copy)]
pub struct Backoff {
    /// First delay \[s\].
    pub initial: Duration,
    /// Cap \[s\].
    pub max: Duration,
}

fn open_port(path: &Path, baud: u32) -> Result<Box<dyn serialport::SerialPort>, OpenError> {
    serialport::new(path.to_string_lossy(), baud)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .timeout(READ_TIMEOUT)
        .open()
        .map_err(|source| OpenError {
            path: path.to_path_buf(),
            source,
        })
}

/// Opens the port now (so a wrong path fails at start-up with a clear message) and starts the
/// I/O thread. The thread exits when `stop` is set.
pub fn spawn(
    path: &Path,
    baud: u32,
    backoff: Backoff,
    stop: Arc<AtomicBool>,
    status: Arc<SerialStatus>,
) -> Result<(SerialEnds, JoinHandle<()>), OpenError> {
    let port = open_port(path, baud)?;
    status.connected.store(true, Ordering::Relaxed);
    let (rx_tx, rx_rx) = sync_channel::<Chunk>(CHANNEL_DEPTH);
    let (tx_tx, tx_rx) = sync_channel::<Chunk>(CHANNEL_DEPTH);
    let path = path.to_path_buf();
    let handle = std::thread::Builder::new()
        .name("serial-io".into())
        .spawn(move || io_thread(port, &path, baud, backoff, &stop, &status, &rx_tx, &tx_rx))
        .map_err(|e| OpenError {
            path: PathBuf::from("serial-io thread"),
            source: serialport::Error::from(e),
        })?;
    Ok((
        SerialEnds {
            rx: rx_rx,
            tx: tx_tx,
        },
        handle,
    ))
}

#[allow(clippy::too_many_arguments)]
fn io_thread(
    port: Box<dyn serialport::SerialPort>,
    path: &Path,
    baud: u32,
    backoff: Backoff,
    stop: &AtomicBool,
    status: &SerialStatus,
    to_rt: &SyncSender<Chunk>,
    from_rt: &Receiver<Chunk>,
) {
    let mut port = Some(port);
    let mut delay = backoff.initial;
    let mut next_attempt = std::time::Instant::now();
    let mut buf = [0u8; CHUNK_LEN];
    while !stop.load(Ordering::Relaxed) {
        let Some(p) = port.as_mut() else {
            // Disconnected: drop outgoing frames (they would be stale by reconnection anyway).
            while from_rt.try_recv().is_ok() {
                status.tx_dropped.fetch_add(1, Ordering::Relaxed);
            }
            if std::time::Instant::now() >= next_attempt {
                match open_port(path, baud) {
                    Ok(p) => {
                        tracing::info!("serial: reopened {}", path.display());
                        status.reopens.fetch_add(1, Ordering::Relaxed);
                        status.connected.store(true, Ordering::Relaxed);
                        port = Some(p);
                        delay = backoff.initial;
                    }
                    Err(e) => {
                        tracing::debug!("serial: {e}; retrying in {delay:?}");
                        next_attempt = std::time::Instant::now() + delay;
                        delay = (delay * 2).min(backoff.max);
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(10));
            continue;
        };
        let failure = match p.read(&mut buf) {
            Ok(0) => Some(std::io::Error::new(
                ErrorKind::UnexpectedEof,
                "end of file (peer hung up)",
            )),
            Ok(n) => {
                status.rx_bytes.fetch_add(n as u64, Ordering::Relaxed);
                if to_rt.try_send(Chunk::new(&buf[..n])).is_err() {
                    status.rx_dropped.fetch_add(1, Ordering::Relaxed);
                }
                None
            }
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                ) =>
            {
                None
            }
            Err(e) => Some(e),
        };
        let failure = failure.or_else(|| {
            while let Ok(chunk) = from_rt.try_recv() {
                if let Err(e) = p.write_all(chunk.bytes()) {
                    status.tx_dropped.fetch_add(1, Ordering::Relaxed);
                    return Some(e);
                }
                status
                    .tx_bytes
                    .fetch_add(chunk.bytes().len() as u64, Ordering::Relaxed);
            }
            None
        });
        if let Some(e) = failure {
            tracing::warn!(
                "serial: lost {} ({e}); vehicle follows the failsafe, reopening with backoff",
                path.display()
            );
            status.connected.store(false, Ordering::Relaxed);
            port = None;
            next_attempt = std::time::Instant::now() + backoff.initial;
            delay = backoff.initial;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunk_copies_and_truncates() {
        let c = Chunk::new(&[1, 2, 3]);
        assert_eq!(c.bytes(), &[1, 2, 3]);
        let long = [7u8; 100];
        assert_eq!(Chunk::new(&long).bytes().len(), CHUNK_LEN);
    }

    #[test]
    fn missing_device_is_a_clear_error() {
        let err = spawn(
            Path::new("/dev/does-not-exist-onboard"),
            57_600,
            Backoff {
                initial: Duration::from_millis(10),
                max: Duration::from_millis(20),
            },
            Arc::new(AtomicBool::new(false)),
            Arc::new(SerialStatus::default()),
        )
        .expect_err("no such device");
        assert!(
            err.to_string()
                .starts_with("cannot open /dev/does-not-exist-onboard:"),
            "{err}"
        );
    }
}
