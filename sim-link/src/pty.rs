//! Pseudo-terminal pairs that stand in for the two serial ports.
//!
//! sim-link keeps the master end of each pair and hands the slave's path (`/dev/pts/N`) to a daemon,
//! which opens it exactly as it would open `/dev/ttyUSB0`. sim-link also keeps its own descriptor of the
//! slave open for the pair's whole life: without it, the master would read `EIO` whenever the daemon
//! closes and reopens its port, and the path would vanish.

use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nix::fcntl::{FcntlArg, OFlag, fcntl};
use nix::pty::openpty;
use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};

/// One pseudo-terminal pair: the master that sim-link reads and writes, and the slave path a daemon opens.
#[derive(Debug)]
pub struct PtyPair {
    master: OwnedFd,
    // Held open on purpose (see the module doc); never read or written here.
    _slave: OwnedFd,
    slave_path: PathBuf,
}

impl PtyPair {
    /// Opens a new pair in raw mode with a non-blocking master.
    pub fn open() -> Result<Self> {
        let pty = openpty(None, None).context("openpty failed (is /dev/ptmx available?)")?;
        for fd in [&pty.master, &pty.slave] {
            let mut t = tcgetattr(fd.as_fd()).context("tcgetattr on a new pty")?;
            // Raw: no echo, no line discipline, no CR/LF mangling; a serial radio passes bytes as they are.
            cfmakeraw(&mut t);
            tcsetattr(fd.as_fd(), SetArg::TCSANOW, &t).context("tcsetattr raw on a new pty")?;
        }
        let flags = fcntl(&pty.master, FcntlArg::F_GETFL).context("F_GETFL on pty master")?;
        let flags = OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK;
        fcntl(&pty.master, FcntlArg::F_SETFL(flags)).context("F_SETFL on pty master")?;
        let slave_path = nix::unistd::ttyname(pty.slave.as_fd()).context("ttyname of pty slave")?;
        Ok(Self {
            master: pty.master,
            _slave: pty.slave,
            slave_path,
        })
    }

    /// The path a daemon opens, like `/dev/pts/7`.
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The master end, for polling.
    pub fn master(&self) -> &OwnedFd {
        &self.master
    }

    /// Reads what the daemon wrote; `Ok(0)` when nothing is waiting.
    pub fn read(&self, buf: &mut [u8]) -> Result<usize> {
        match nix::unistd::read(&self.master, buf) {
            Ok(n) => Ok(n),
            Err(nix::errno::Errno::EAGAIN) => Ok(0),
            Err(e) => Err(e).context("read from pty master"),
        }
    }

    /// Writes towards the daemon; returns how many bytes the kernel took (it may take fewer when the
    /// daemon does not read and the tty buffer is full).
    pub fn write(&self, buf: &[u8]) -> Result<usize> {
        match nix::unistd::write(&self.master, buf) {
            Ok(n) => Ok(n),
            Err(nix::errno::Errno::EAGAIN) => Ok(0),
            Err(e) => Err(e).context("write to pty master"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs::OpenOptions;
    use std::io::{Read, Write};
    use std::time::{Duration, Instant};

    fn read_until(p: &PtyPair, want: usize) -> Vec<u8> {
        let deadline = Instant::now() + Duration::from_secs(2);
        let mut got = Vec::new();
        let mut buf = [0u8; 256];
        while got.len() < want && Instant::now() < deadline {
            let n = p.read(&mut buf).expect("read master");
            got.extend_from_slice(&buf[..n]);
            if n == 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        got
    }

    #[test]
    fn bytes_cross_the_pair_unchanged_both_ways() {
        let p = PtyPair::open().expect("open pty");
        assert!(p.slave_path().starts_with("/dev/pts"));
        let mut dev = OpenOptions::new()
            .read(true)
            .write(true)
            .open(p.slave_path())
            .expect("open slave");
        // Bytes a cooked tty would eat or rewrite: CR, LF, ^C, ^D, XON/XOFF, 0xFF.
        let payload = [0x0D, 0x0A, 0x03, 0x04, 0x11, 0x13, 0xFF, 0x00, 0x7F];
        dev.write_all(&payload).expect("write slave");
        assert_eq!(read_until(&p, payload.len()), payload);
        assert_eq!(p.write(&payload).expect("write master"), payload.len());
        let mut back = [0u8; 9];
        dev.read_exact(&mut back).expect("read slave");
        assert_eq!(back, payload);
    }

    #[test]
    fn master_survives_the_daemon_closing_its_port() {
        let p = PtyPair::open().expect("open pty");
        drop(
            OpenOptions::new()
                .write(true)
                .open(p.slave_path())
                .expect("open"),
        );
        let mut buf = [0u8; 8];
        assert_eq!(p.read(&mut buf).expect("no EIO after close"), 0);
        let mut dev = OpenOptions::new()
            .write(true)
            .open(p.slave_path())
            .expect("reopen");
        dev.write_all(b"x").expect("write");
        assert_eq!(read_until(&p, 1), b"x");
    }
}
