//! The serial side of the daemon: one I/O thread owns the port, moves received bytes to the
//! real-time thread and frames from it to the port, through bounded channels of fixed-size
//! chunks (`sync_channel` pre-allocates its ring, so `try_send`/`try_recv` on the RT side never
//! allocate or block).
//!
//! If the port vanishes (USB radio unplugged, PTY peer gone) the thread logs it, keeps draining
//! the outgoing channel (so the RT side never sees it fill), and reopens with exponential
//! backoff ([`common::backoff::Backoff`], the same policy as the ground's, fed this thread's clock).
//! The vehicle meanwhile sees its setpoints go stale and follows the failsafe.

use std::io::ErrorKind;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use common::backoff::{Backoff, OpenError};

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

/// Opens the port and discards whatever is already waiting in its input queue: a restarted (or
/// reconnected) daemon must not take the frames queued while it was not reading for current
/// ones (issue 10: a restarted onboard flew 102 stale setpoints from the port buffer).
fn open_port(path: &Path, baud: u32) -> Result<Box<dyn serialport::SerialPort>, OpenError> {
    let port = open_raw(path, baud)?;
    match flush_input(port.as_ref()) {
        Ok(0) => {}
        Ok(n) => tracing::warn!(
            "serial: discarded {n} stale bytes waiting in {} at open",
            path.display()
        ),
        Err(e) => tracing::warn!(
            "serial: could not flush the input of {}: {e}; stale frames may follow",
            path.display()
        ),
    }
    Ok(port)
}

/// Empties the input queue (tcflush TCIFLUSH); returns how many bytes were waiting.
fn flush_input(port: &dyn serialport::SerialPort) -> serialport::Result<u32> {
    let waiting = port.bytes_to_read()?;
    port.clear(serialport::ClearBuffer::Input)?;
    Ok(waiting)
}

fn open_raw(path: &Path, baud: u32) -> Result<Box<dyn serialport::SerialPort>, OpenError> {
    serialport::new(path.to_string_lossy(), baud)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .timeout(READ_TIMEOUT)
        .open()
        .map_err(|source| OpenError {
            path: path.to_path_buf(),
            baud,
            source: source.into(),
        })
}

/// Opens the port now (so a wrong path fails at start-up with a clear message) and starts the
/// I/O thread. The thread exits when `stop` is set; `backoff` paces the reopens after a loss.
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
    let io = IoThread {
        path: path.to_path_buf(),
        baud,
        backoff,
        epoch: Instant::now(),
        stop,
        status,
        to_rt: rx_tx,
        from_rt: tx_rx,
    };
    let handle = std::thread::Builder::new()
        .name("serial-io".into())
        .spawn(move || io.run(port))
        .map_err(|e| OpenError {
            path: path.to_path_buf(),
            baud,
            source: std::io::Error::other(format!("starting the serial-io thread: {e}")),
        })?;
    Ok((
        SerialEnds {
            rx: rx_rx,
            tx: tx_tx,
        },
        handle,
    ))
}

/// What the I/O thread owns besides the port.
struct IoThread {
    path: PathBuf,
    baud: u32,
    backoff: Backoff,
    /// Origin of the clock handed to `backoff`.
    epoch: Instant,
    stop: Arc<AtomicBool>,
    status: Arc<SerialStatus>,
    /// Received bytes, to the RT thread.
    to_rt: SyncSender<Chunk>,
    /// Bytes to send, from the RT thread.
    from_rt: Receiver<Chunk>,
}

impl IoThread {
    fn run(mut self, port: Box<dyn serialport::SerialPort>) {
        let mut port = Some(port);
        let mut buf = [0u8; CHUNK_LEN];
        while !self.stop.load(Ordering::Relaxed) {
            let Some(p) = port.as_mut() else {
                port = self.disconnected();
                continue;
            };
            if let Some(e) = self.pump(p.as_mut(), &mut buf) {
                tracing::warn!(
                    "serial: lost {} ({e}); vehicle follows the failsafe, reopening with backoff",
                    self.path.display()
                );
                self.status.connected.store(false, Ordering::Relaxed);
                port = None;
                self.backoff.failed(self.epoch.elapsed());
            }
        }
    }

    /// While the port is down: drop outgoing frames (they would be stale by reconnection anyway) and
    /// try to reopen when the backoff says so.
    fn disconnected(&mut self) -> Option<Box<dyn serialport::SerialPort>> {
        while self.from_rt.try_recv().is_ok() {
            self.status.tx_dropped.fetch_add(1, Ordering::Relaxed);
        }
        let now = self.epoch.elapsed();
        let mut reopened = None;
        if self.backoff.due(now) {
            match open_port(&self.path, self.baud) {
                Ok(p) => {
                    tracing::info!("serial: reopened {}", self.path.display());
                    self.status.reopens.fetch_add(1, Ordering::Relaxed);
                    self.status.connected.store(true, Ordering::Relaxed);
                    self.backoff.succeeded();
                    reopened = Some(p);
                }
                Err(e) => {
                    let delay = self.backoff.failed(now);
                    tracing::debug!("serial: {e}; retrying in {delay:?}");
                }
            }
        }
        if reopened.is_none() {
            std::thread::sleep(Duration::from_millis(10));
        }
        reopened
    }

    /// One read (up to [`READ_TIMEOUT`]) and all pending writes; the error that lost the port, if any.
    fn pump(
        &self,
        p: &mut dyn serialport::SerialPort,
        buf: &mut [u8; CHUNK_LEN],
    ) -> Option<std::io::Error> {
        let failure = match p.read(buf) {
            Ok(0) => Some(std::io::Error::new(
                ErrorKind::UnexpectedEof,
                "end of file (peer hung up)",
            )),
            Ok(n) => {
                self.status.rx_bytes.fetch_add(n as u64, Ordering::Relaxed);
                if self.to_rt.try_send(Chunk::new(&buf[..n])).is_err() {
                    self.status.rx_dropped.fetch_add(1, Ordering::Relaxed);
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
        failure.or_else(|| {
            while let Ok(chunk) = self.from_rt.try_recv() {
                if let Err(e) = p.write_all(chunk.bytes()) {
                    self.status.tx_dropped.fetch_add(1, Ordering::Relaxed);
                    return Some(e);
                }
                self.status
                    .tx_bytes
                    .fetch_add(chunk.bytes().len() as u64, Ordering::Relaxed);
            }
            None
        })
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
    fn opening_discards_bytes_already_waiting() {
        use serialport::SerialPort as _;
        use std::io::{Read, Write};
        let (mut master, slave) = serialport::TTYPort::pair().expect("pty pair");
        let name = slave.name().expect("slave has a name");
        // A previous daemon left the line raw (a fresh pty is canonical and holds bytes back).
        drop(open_raw(Path::new(&name), 57_600).expect("open"));
        // Frames a ground wrote while no daemon read the port.
        master.write_all(&[0xAA; 102]).expect("write");
        master.flush().expect("flush");
        // The pty hands bytes to the slave's queue asynchronously: wait until they are there.
        let queued = |p: &dyn serialport::SerialPort, n: u32| {
            let t0 = std::time::Instant::now();
            while p.bytes_to_read().expect("queue") < n && t0.elapsed() < Duration::from_secs(5) {
                std::thread::yield_now();
            }
            p.bytes_to_read().expect("queue")
        };
        let raw = open_raw(Path::new(&name), 57_600).expect("open");
        assert_eq!(queued(raw.as_ref(), 102), 102);
        assert_eq!(flush_input(raw.as_ref()).expect("flush"), 102);
        drop(raw);
        // Again, watched through the pair's own slave fd: the daemon's open empties the queue
        // they share.
        master.write_all(&[0xBB; 7]).expect("write");
        master.flush().expect("flush");
        assert_eq!(queued(&slave, 7), 7);
        let port = open_port(Path::new(&name), 57_600).expect("open");
        assert_eq!(
            port.bytes_to_read().expect("queue"),
            0,
            "stale bytes survived the open"
        );
        assert_eq!(slave.bytes_to_read().expect("queue"), 0);
        // Bytes written after the open are read as usual.
        master.write_all(&[1, 2, 3]).expect("write");
        master.flush().expect("flush");
        let mut port = port;
        let mut buf = [0u8; 8];
        let n = port.read(&mut buf).expect("read");
        assert_eq!(&buf[..n], &[1, 2, 3]);
        drop(slave);
    }

    #[test]
    fn missing_device_is_a_clear_error() {
        let err = spawn(
            Path::new("/dev/does-not-exist-onboard"),
            57_600,
            Backoff::new(Duration::from_millis(10), Duration::from_millis(20)),
            Arc::new(AtomicBool::new(false)),
            Arc::new(SerialStatus::default()),
        )
        .expect_err("no such device");
        assert!(
            err.to_string()
                .starts_with("cannot open /dev/does-not-exist-onboard at 57600 baud: "),
            "{err}"
        );
    }
}
