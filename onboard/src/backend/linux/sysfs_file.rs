//! Pre-opened sysfs attribute files read and written with `pread`/`pwrite` at offset 0 into
//! fixed stack buffers: no path lookups, no allocation, one syscall per access, so they can be
//! used from the 1 kHz loop.

use std::fs::{File, OpenOptions};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// Errors of the Linux backends, each naming the file involved.
#[derive(Debug, thiserror::Error)]
pub enum SysfsError {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A file did not contain the number expected.
    #[error("{path}: expected a number, found {found:?}")]
    Parse { path: PathBuf, found: String },
    /// Something required is absent (device, channel, exported PWM).
    #[error("{0}")]
    Missing(String),
    /// A step of a bring-up failed (what was being done, with the kernel's answer).
    #[error("{path}: {what}: {source}")]
    Op {
        path: PathBuf,
        what: String,
        source: std::io::Error,
    },
}

/// One attribute file, opened once.
#[derive(Debug)]
pub struct SysfsAttr {
    file: File,
    path: PathBuf,
}

impl SysfsAttr {
    /// Opens `path` for reading.
    pub fn open_read(path: &Path) -> Result<Self, SysfsError> {
        let file = File::open(path).map_err(|source| SysfsError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            file,
            path: path.to_path_buf(),
        })
    }

    /// Opens `path` for writing (no truncation: sysfs attributes are not regular files, and a
    /// fake tree in tests is overwritten at offset 0 by [`Self::write_u64`]).
    pub fn open_write(path: &Path) -> Result<Self, SysfsError> {
        let file = OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|source| SysfsError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Self {
            file,
            path: path.to_path_buf(),
        })
    }

    /// Path, for error messages.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads an integer attribute (e.g. `in_anglvel_x_raw`). No allocation on success.
    pub fn read_i64(&self) -> Result<i64, SysfsError> {
        let mut buf = [0u8; 32];
        let n = self.read_into(&mut buf)?;
        parse_i64(&buf[..n]).ok_or_else(|| self.parse_error(&buf[..n]))
    }

    /// Reads a decimal attribute (e.g. `in_anglvel_scale` = "0.001064724"). Used at start-up only.
    pub fn read_f64(&self) -> Result<f64, SysfsError> {
        let mut buf = [0u8; 64];
        let n = self.read_into(&mut buf)?;
        core::str::from_utf8(&buf[..n])
            .ok()
            .and_then(|s| s.trim().parse::<f64>().ok())
            .filter(|v| v.is_finite())
            .ok_or_else(|| self.parse_error(&buf[..n]))
    }

    /// Writes `value` as decimal text followed by a newline, at offset 0. No allocation.
    pub fn write_u64(&self, value: u64) -> Result<(), SysfsError> {
        let mut buf = [0u8; 24];
        let n = format_u64(value, &mut buf);
        self.file
            .write_at(&buf[..n], 0)
            .map(drop)
            .map_err(|source| SysfsError::Io {
                path: self.path.clone(),
                source,
            })
    }

    fn read_into(&self, buf: &mut [u8]) -> Result<usize, SysfsError> {
        self.file.read_at(buf, 0).map_err(|source| SysfsError::Io {
            path: self.path.clone(),
            source,
        })
    }

    fn parse_error(&self, bytes: &[u8]) -> SysfsError {
        SysfsError::Parse {
            path: self.path.clone(),
            found: String::from_utf8_lossy(bytes).into_owned(),
        }
    }
}

/// Writes `text` to the file at `path` once (e.g. `export`, `period`); start-up only.
pub fn write_once(path: &Path, text: &str) -> Result<(), SysfsError> {
    std::fs::write(path, text).map_err(|source| SysfsError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Parses an optionally signed decimal integer surrounded by ASCII whitespace.
fn parse_i64(bytes: &[u8]) -> Option<i64> {
    let s = bytes.trim_ascii();
    let (neg, digits) = match s.split_first() {
        Some((b'-', rest)) => (true, rest),
        Some((b'+', rest)) => (false, rest),
        _ => (false, s),
    };
    if digits.is_empty() {
        return None;
    }
    let mut v: i64 = 0;
    for &d in digits {
        if !d.is_ascii_digit() {
            return None;
        }
        v = v.checked_mul(10)?.checked_add(i64::from(d - b'0'))?;
    }
    Some(if neg { -v } else { v })
}

/// Formats `v` as decimal plus '\n' into `buf`, returning the length used.
fn format_u64(mut v: u64, buf: &mut [u8; 24]) -> usize {
    let mut digits = [0u8; 20];
    let mut n = 0;
    loop {
        digits[n] = b'0' + (v % 10) as u8;
        n += 1;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    for i in 0..n {
        buf[i] = digits[n - 1 - i];
    }
    buf[n] = b'\n';
    n + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_parsing_and_formatting() {
        assert_eq!(parse_i64(b"  -1234\n"), Some(-1234));
        assert_eq!(parse_i64(b"+7"), Some(7));
        assert_eq!(parse_i64(b"12a"), None);
        assert_eq!(parse_i64(b"-"), None);
        assert_eq!(parse_i64(b"99999999999999999999"), None);
        let mut buf = [0u8; 24];
        let n = format_u64(1_500_000, &mut buf);
        assert_eq!(&buf[..n], b"1500000\n");
        let n = format_u64(0, &mut buf);
        assert_eq!(&buf[..n], b"0\n");
        let n = format_u64(u64::MAX, &mut buf);
        assert_eq!(&buf[..n], b"18446744073709551615\n");
    }
}
