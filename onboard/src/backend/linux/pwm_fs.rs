//! The file operations the sysfs PWM backend performs, behind a trait: [`RealFs`] on a vehicle,
//! and in tests a model of the kernel's PWM core (onboard/tests/support/fake_pwm.rs) that refuses
//! what the core refuses (duty > period, period 0, polarity while enabled, files udev has not yet
//! made writable) — which a tree of plain files cannot do.

use std::fmt::Debug;
use std::io;
use std::path::Path;

use super::sysfs_file::SysfsAttr;

/// One attribute opened once for repeated writes from the 1 kHz loop.
pub trait PwmAttr: Send + Debug {
    /// Writes `value` as decimal text and a newline. Must not allocate.
    fn write_u64(&self, value: u64) -> io::Result<()>;
}

/// The PWM class's file operations (start-up only, except [`PwmAttr`]).
pub trait PwmFs: Send + Sync + Debug {
    /// Whether `path` is an existing directory (a chip, an exported channel).
    fn is_dir(&self, path: &Path) -> bool;
    /// Whether `path` exists at all.
    fn exists(&self, path: &Path) -> bool;
    /// The attribute's text.
    fn read(&self, path: &Path) -> io::Result<String>;
    /// One write of `text` to the attribute (`export`, `period`, …).
    fn write(&self, path: &Path, text: &str) -> io::Result<()>;
    /// Opens the attribute for writing; fails like `open(2)` does (EACCES before udev's rule ran).
    fn open_attr(&self, path: &Path) -> io::Result<Box<dyn PwmAttr>>;
    /// An exclusive, non-blocking lock on `dir` held as long as the returned guard lives
    /// (`None`: this filesystem has no locks). WouldBlock when another process holds it.
    fn lock_exclusive(&self, dir: &Path) -> io::Result<Option<Box<dyn Debug + Send>>> {
        let _ = dir;
        Ok(None)
    }
}

/// The real sysfs.
#[derive(Debug, Clone, Copy, Default)]
pub struct RealFs;

impl PwmAttr for SysfsAttr {
    fn write_u64(&self, value: u64) -> io::Result<()> {
        SysfsAttr::write_u64(self, value).map_err(|e| match e {
            super::sysfs_file::SysfsError::Io { source, .. } => source,
            other => io::Error::other(other.to_string()),
        })
    }
}

impl PwmFs for RealFs {
    fn is_dir(&self, path: &Path) -> bool {
        path.is_dir()
    }

    fn exists(&self, path: &Path) -> bool {
        path.exists()
    }

    fn read(&self, path: &Path) -> io::Result<String> {
        std::fs::read_to_string(path)
    }

    fn write(&self, path: &Path, text: &str) -> io::Result<()> {
        std::fs::write(path, text)
    }

    fn open_attr(&self, path: &Path) -> io::Result<Box<dyn PwmAttr>> {
        match SysfsAttr::open_write(path) {
            Ok(a) => Ok(Box::new(a)),
            Err(super::sysfs_file::SysfsError::Io { source, .. }) => Err(source),
            Err(other) => Err(io::Error::other(other.to_string())),
        }
    }

    fn lock_exclusive(&self, dir: &Path) -> io::Result<Option<Box<dyn Debug + Send>>> {
        use nix::fcntl::{Flock, FlockArg};
        let file = std::fs::File::open(dir)?;
        match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
            Ok(lock) => Ok(Some(Box::new(lock))),
            Err((_, errno)) => Err(io::Error::from(errno)),
        }
    }
}
