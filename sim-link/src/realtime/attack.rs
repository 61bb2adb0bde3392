//! An attacker on the emulated radio channel, for tests of the authenticated link
//! (`docs/simulator.md`, "An attacker on the link").
//!
//! * Capture: every byte each daemon wrote, before the radio, appended to `<dir>/uplink.bin`
//!   (ground → vehicle) and `<dir>/downlink.bin` (vehicle → ground), as a receiver on the same
//!   channel would record them. `protocol`'s `linkdump` decodes these files.
//! * Injection: a Unix datagram socket. Each datagram is one direction byte, `U` (to the vehicle)
//!   or `D` (to the ground), then the bytes to transmit. They reach the receiver intact (the
//!   attacker's radio is close to it), as one burst between two frames of the legitimate stream:
//!   the link thread holds them until the receiver's decoder is not inside a frame, so the attack
//!   never corrupts a legitimate frame and every injected frame is judged whole.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// Where to capture and where to listen for injected bytes.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct AttackConfig {
    /// Directory for `uplink.bin` and `downlink.bin` (created).
    pub capture_dir: Option<PathBuf>,
    /// Path of the injection socket (a stale socket there is replaced).
    pub inject_socket: Option<PathBuf>,
}

/// The attacker's files and socket, opened before the link thread starts (so a bad path is an
/// error at start-up, not a thread that dies).
#[derive(Default)]
pub struct AttackIo {
    /// Uplink capture.
    pub uplink: Option<Capture>,
    /// Downlink capture.
    pub downlink: Option<Capture>,
    /// The injection socket.
    pub injector: Option<Injector>,
}

impl AttackIo {
    /// Creates the capture files and binds the socket that `cfg` asks for.
    pub fn open(cfg: &AttackConfig) -> Result<Self> {
        let (uplink, downlink) = match &cfg.capture_dir {
            Some(d) => (
                Some(Capture::create(d, "uplink.bin")?),
                Some(Capture::create(d, "downlink.bin")?),
            ),
            None => (None, None),
        };
        let injector = cfg
            .inject_socket
            .as_deref()
            .map(Injector::bind)
            .transpose()?;
        Ok(Self {
            uplink,
            downlink,
            injector,
        })
    }
}

/// Largest datagram taken [bytes]: a second of the uplink at 115 200 baud.
pub const MAX_INJECT_LEN: usize = 16 * 1024;

/// The capture file of one direction.
pub struct Capture {
    out: BufWriter<File>,
}

impl Capture {
    /// Creates (truncates) `<dir>/<name>`.
    pub fn create(dir: &Path, name: &str) -> Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(name);
        let f = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self {
            out: BufWriter::with_capacity(64 * 1024, f),
        })
    }

    /// Appends what a daemon wrote and makes it visible to readers of the file at once (a test
    /// reads the capture while the flight goes on).
    pub fn record(&mut self, bytes: &[u8]) -> Result<()> {
        self.out.write_all(bytes)?;
        self.out.flush()?;
        Ok(())
    }
}

/// The injection socket.
pub struct Injector {
    sock: UnixDatagram,
    path: PathBuf,
}

/// Which receiver an injected datagram is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The onboard daemon (uplink).
    Vehicle,
    /// The ground daemon (downlink).
    Ground,
}

impl Injector {
    /// Binds the socket at `path` (non-blocking).
    pub fn bind(path: &Path) -> Result<Self> {
        // A socket left by an earlier run; anything else at that path is the caller's mistake.
        if let Ok(meta) = std::fs::symlink_metadata(path) {
            use std::os::unix::fs::FileTypeExt;
            if !meta.file_type().is_socket() {
                bail!(
                    "--inject {}: exists and is not a socket; choose another path",
                    path.display()
                );
            }
            std::fs::remove_file(path).with_context(|| format!("removing {}", path.display()))?;
        }
        let sock = UnixDatagram::bind(path)
            .with_context(|| format!("binding the injection socket {}", path.display()))?;
        sock.set_nonblocking(true)?;
        Ok(Self {
            sock,
            path: path.to_owned(),
        })
    }

    /// Takes every datagram waiting; `on` gets each well-formed one. Returns how many datagrams
    /// were refused (empty, or an unknown direction byte).
    pub fn drain(&self, buf: &mut [u8], mut on: impl FnMut(Target, &[u8])) -> u64 {
        let mut refused = 0;
        while let Ok(n) = self.sock.recv(buf) {
            match buf[..n].split_first() {
                Some((b'U', rest)) => on(Target::Vehicle, rest),
                Some((b'D', rest)) => on(Target::Ground, rest),
                _ => refused += 1,
            }
        }
        refused
    }
}

impl Drop for Injector {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn datagrams_are_split_by_direction_and_bad_ones_refused() {
        let dir = std::env::temp_dir().join(format!("sim-attack-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("inject.sock");
        std::fs::write(&path, "x").unwrap();
        let e = Injector::bind(&path).err().expect("a file is not replaced");
        assert!(e.to_string().contains("not a socket"), "{e}");
        std::fs::remove_file(&path).unwrap();
        let inj = Injector::bind(&path).expect("bind");
        let tx = UnixDatagram::unbound().unwrap();
        for d in [&b"Uabc"[..], b"Dxy", b"", b"Qzz", b"U"] {
            tx.send_to(d, &path).unwrap();
        }
        let mut got = Vec::new();
        let mut buf = [0u8; MAX_INJECT_LEN];
        let refused = inj.drain(&mut buf, |t, b| got.push((t, b.to_vec())));
        assert_eq!(refused, 2);
        assert_eq!(
            got,
            vec![
                (Target::Vehicle, b"abc".to_vec()),
                (Target::Ground, b"xy".to_vec()),
                (Target::Vehicle, vec![]),
            ]
        );
        // A second bind replaces the stale socket; dropping removes it.
        drop(inj);
        assert!(!path.exists());
        let mut c = Capture::create(&dir, "uplink.bin").unwrap();
        c.record(b"\xb0\x01").unwrap();
        assert_eq!(std::fs::read(dir.join("uplink.bin")).unwrap(), b"\xb0\x01");
    }
}
