//! IMU through the IIO **buffered** interface: one device with gyro and accelerometer scan
//! elements (inv_mpu6050, bmi160, …), read as whole scans from `/dev/iio:deviceN` (non-blocking,
//! pre-allocated buffer, no allocation per tick), stamped with the sensor's `in_timestamp` on
//! CLOCK_MONOTONIC so the supervisor's IMU age is the sample's real age.
//!
//! At open, in this order (the buffer must be off while its configuration changes):
//! `buffer/enable` 0; `current_timestamp_clock` = monotonic; `sampling_frequency` written and read
//! back (refused if the driver chose another rate); any extra attributes (range, filter) written
//! and read back; `trigger/current_trigger` if asked; the six channels and `in_timestamp`
//! enabled; the scan layout computed from every enabled element; `buffer/length`;
//! `buffer/enable` 1.
//!
//! Per read, every complete scan available is decoded; the newest valid one is returned. Counted:
//! duplicates (timestamp not after the previous), gaps (missing samples by the timestamps against
//! the configured rate), all-zero vectors (a chip reset: dropped), frozen vectors (identical raw
//! values [`FROZEN_RUN`] times in a row: a stuck sensor, dropped), partial (torn) scans carried to
//! the next read, read errors. Dropped samples make the IMU go stale, so the supervisor's
//! `imu_timeout_s` failsafe sees a stuck sensor as what it is.
//!
//! Devices that split gyro and accelerometer into two IIO devices (inv_icm42600, st_lsm6dsx) are
//! not supported by this backend yet: use the sysfs interface for them.

use core::time::Duration;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use super::iio::{find_device, read_calibration};
use super::iio_scan::{ScanLayout, ScanType};
use super::imu_frame::AxisMap;
use super::sysfs_file::SysfsError;
use crate::backend::{Imu, ImuSample};

/// Identical raw vectors in a row that mark a frozen sensor (0.05 s at 1 kHz: sensor noise makes
/// even one exact repeat of six 16-bit values rare).
pub const FROZEN_RUN: u32 = 50;

/// Scans the read buffer holds.
const BUFFER_SCANS: usize = 64;

/// The six channels, in [`ImuSample`] order.
const CHANNELS: [&str; 6] = [
    "in_anglvel_x",
    "in_anglvel_y",
    "in_anglvel_z",
    "in_accel_x",
    "in_accel_y",
    "in_accel_z",
];

/// Where the buffered device is and how to set it up.
#[derive(Debug, Clone)]
pub struct IioBufferConfig {
    /// Root of the sysfs tree (`/sys`).
    pub sysfs_root: PathBuf,
    /// Where the character devices are (`/dev`).
    pub dev_root: PathBuf,
    /// Device directory name (`iio:device0`); `None` = the first with gyro scan elements.
    pub device: Option<String>,
    /// Chip-to-body rotation.
    pub axes: AxisMap,
    /// Compose the device's mount matrix before `axes`.
    pub use_mount_matrix: bool,
    /// `sampling_frequency` to set \[Hz\]; `None` keeps (and reads) the driver's.
    pub sample_hz: Option<f64>,
    /// Further attributes written and read back, in order (e.g. `in_accel_scale`, a filter).
    pub attrs: Vec<(String, String)>,
    /// The chip's digital low-pass \[Hz\], written to and read back from every
    /// [`FILTER_ATTRS`] the device has (an error if none); `None` keeps the driver's.
    pub filter_hz: Option<f64>,
    /// `trigger/current_trigger` to set (`None`: the driver's default).
    pub trigger: Option<String>,
    /// `buffer/length` [scans].
    pub buffer_length: u32,
}

/// What the buffered reader has counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IioBufferStats {
    /// Valid scans decoded.
    pub samples: u64,
    /// Scans whose timestamp was not after the previous one.
    pub duplicates: u64,
    /// Gaps in the timestamps (each one or more missing samples).
    pub gaps: u64,
    /// Samples missing in those gaps.
    pub missing: u64,
    /// All-zero vectors dropped.
    pub zeros: u64,
    /// Frozen vectors dropped.
    pub frozen: u64,
    /// Reads that ended inside a scan (the rest is carried).
    pub partial: u64,
    /// Failed reads.
    pub read_errors: u64,
    /// Timestamps not on CLOCK_MONOTONIC: arrival time used instead.
    pub clock_fallback: bool,
}

/// The buffered IMU.
#[derive(Debug)]
pub struct IioBufferImu {
    dev_dir: PathBuf,
    file: File,
    layout: ScanLayout,
    /// Offset and type per channel, [`CHANNELS`] order.
    fields: [(usize, ScanType); 6],
    timestamp: Option<(usize, ScanType)>,
    scale: [f64; 6],
    offset: [f64; 6],
    gyro_axes: AxisMap,
    accel_axes: AxisMap,
    period_ns: Option<u64>,
    buf: Vec<u8>,
    filled: usize,
    last_ts: Option<i64>,
    last_raw: Option<[i64; 6]>,
    same_run: u32,
    stats: IioBufferStats,
}

fn io_err(path: &Path, source: std::io::Error) -> SysfsError {
    SysfsError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn read_text(path: &Path) -> Result<String, SysfsError> {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_string())
        .map_err(|e| io_err(path, e))
}

fn write_text(path: &Path, text: &str, what: &str) -> Result<(), SysfsError> {
    std::fs::write(path, format!("{text}\n")).map_err(|source| SysfsError::Op {
        path: path.to_path_buf(),
        what: what.to_string(),
        source,
    })
}

/// Writes `value` and checks the driver kept it (numerically within 0.1 %, else as text).
/// Refuses a value not in `<attr>_available` when that is a list of numbers (IIO gives ranges
/// as `[min step max]`: not checked here, the read-back is).
fn check_available(path: &Path, value: &str) -> Result<(), SysfsError> {
    let avail = path.with_file_name(format!(
        "{}_available",
        path.file_name().and_then(|n| n.to_str()).unwrap_or("")
    ));
    let Ok(list) = read_text(&avail) else {
        return Ok(());
    };
    let Ok(want) = value.trim().parse::<f64>() else {
        return Ok(());
    };
    if list.starts_with('[') {
        return Ok(());
    }
    let nums: Vec<f64> = list
        .split_whitespace()
        .filter_map(|v| v.parse().ok())
        .collect();
    if !nums.is_empty()
        && !nums
            .iter()
            .any(|a| (a - want).abs() <= 1e-3 * a.abs().max(want.abs()))
    {
        return Err(SysfsError::Missing(format!(
            "{}: {value} is not one of the driver's values ({list})",
            path.display()
        )));
    }
    Ok(())
}

fn set_and_check(path: &Path, value: &str) -> Result<(), SysfsError> {
    check_available(path, value)?;
    write_text(path, value, &format!("writing {value}"))?;
    let back = read_text(path)?;
    let same = match (value.trim().parse::<f64>(), back.parse::<f64>()) {
        (Ok(a), Ok(b)) => (a - b).abs() <= 1e-3 * a.abs().max(b.abs()),
        _ => back == value.trim(),
    };
    if !same {
        let avail = path.with_file_name(format!(
            "{}_available",
            path.file_name().and_then(|n| n.to_str()).unwrap_or("")
        ));
        let hint = read_text(&avail).map_or(String::new(), |a| format!(" (available: {a})"));
        return Err(SysfsError::Missing(format!(
            "{}: wrote {value}, the driver reads back {back}{hint}",
            path.display()
        )));
    }
    Ok(())
}

/// The IIO ABI's low-pass attributes (device-wide and per channel type).
pub const FILTER_ATTRS: [&str; 3] = [
    "filter_low_pass_3db_frequency",
    "in_anglvel_filter_low_pass_3db_frequency",
    "in_accel_filter_low_pass_3db_frequency",
];

impl IioBufferImu {
    /// Configures the device and enables its buffer (see the module docs).
    pub fn open(cfg: &IioBufferConfig) -> Result<Self, SysfsError> {
        let dev = find_device(
            &cfg.sysfs_root,
            cfg.device.as_deref(),
            "scan_elements/in_anglvel_x_en",
        )?;
        let name = dev
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("iio:device0")
            .to_string();
        let scan = dev.join("scan_elements");
        write_text(
            &dev.join("buffer/enable"),
            "0",
            "disabling the buffer to configure it",
        )?;
        let clock = dev.join("current_timestamp_clock");
        let mut clock_fallback = !clock.exists();
        if !clock_fallback {
            set_and_check(&clock, "monotonic")?;
        }
        let period_ns = match cfg.sample_hz {
            Some(hz) => {
                set_and_check(&dev.join("sampling_frequency"), &format!("{hz}"))?;
                Some((1e9 / hz).round() as u64)
            }
            None => read_text(&dev.join("sampling_frequency"))
                .ok()
                .and_then(|s| s.parse::<f64>().ok())
                .filter(|hz| *hz > 0.0)
                .map(|hz| (1e9 / hz).round() as u64),
        };
        for (attr, value) in &cfg.attrs {
            set_and_check(&dev.join(attr), value)?;
        }
        if let Some(hz) = cfg.filter_hz {
            let present: Vec<_> = FILTER_ATTRS
                .iter()
                .map(|a| dev.join(a))
                .filter(|p| p.exists())
                .collect();
            if present.is_empty() {
                return Err(SysfsError::Missing(format!(
                    "{}: linux.imu_filter_hz is set but the driver has none of {}",
                    dev.display(),
                    FILTER_ATTRS.join(", ")
                )));
            }
            for p in present {
                set_and_check(&p, &format!("{hz}"))?;
            }
        }
        if let Some(t) = &cfg.trigger {
            set_and_check(&dev.join("trigger/current_trigger"), t)?;
        }
        for ch in CHANNELS {
            write_text(
                &scan.join(format!("{ch}_en")),
                "1",
                "enabling the scan element",
            )?;
        }
        let has_ts = scan.join("in_timestamp_en").exists();
        if has_ts {
            write_text(&scan.join("in_timestamp_en"), "1", "enabling the timestamp")?;
        } else {
            clock_fallback = true;
        }
        let layout = read_layout(&scan)?;
        let field = |n: &str| {
            layout.find(n).ok_or_else(|| {
                SysfsError::Missing(format!(
                    "{}: {n} is not enabled in the scan",
                    scan.display()
                ))
            })
        };
        let fields = [
            field(CHANNELS[0])?,
            field(CHANNELS[1])?,
            field(CHANNELS[2])?,
            field(CHANNELS[3])?,
            field(CHANNELS[4])?,
            field(CHANNELS[5])?,
        ];
        let timestamp = if has_ts {
            Some(field("in_timestamp")?)
        } else {
            None
        };
        let mut scale = [0.0; 6];
        let mut offset = [0.0; 6];
        for (i, ch) in CHANNELS.iter().enumerate() {
            let (kind, axis) = ch
                .trim_start_matches("in_")
                .split_once('_')
                .expect("in_<kind>_<axis>");
            scale[i] = read_calibration(&dev, kind, axis, "scale")?.ok_or_else(|| {
                SysfsError::Missing(format!("{}: no in_{kind}_scale", dev.display()))
            })?;
            offset[i] = read_calibration(&dev, kind, axis, "offset")?.unwrap_or(0.0);
        }
        let axes_for = |kind: &str| -> Result<AxisMap, SysfsError> {
            let mm = dev.join(format!("in_{kind}_mount_matrix"));
            if cfg.use_mount_matrix && mm.exists() {
                let m = AxisMap::parse_mount_matrix(&read_text(&mm)?)
                    .map_err(|e| SysfsError::Missing(format!("{}: {e}", mm.display())))?;
                Ok(cfg.axes.after(&m))
            } else {
                Ok(cfg.axes)
            }
        };
        let (gyro_axes, accel_axes) = (axes_for("anglvel")?, axes_for("accel")?);
        write_text(
            &dev.join("buffer/length"),
            &cfg.buffer_length.to_string(),
            "setting the buffer length",
        )?;
        write_text(&dev.join("buffer/enable"), "1", "enabling the buffer")?;
        let node = cfg.dev_root.join(&name);
        let file = open_nonblocking(&node)?;
        Ok(Self {
            dev_dir: dev,
            file,
            buf: vec![0; layout.size * BUFFER_SCANS],
            layout,
            fields,
            timestamp,
            scale,
            offset,
            gyro_axes,
            accel_axes,
            period_ns,
            filled: 0,
            last_ts: None,
            last_raw: None,
            same_run: 0,
            stats: IioBufferStats {
                clock_fallback,
                ..IioBufferStats::default()
            },
        })
    }

    /// The counters so far.
    pub fn stats(&self) -> IioBufferStats {
        self.stats
    }

    /// Bytes per scan.
    pub fn scan_size(&self) -> usize {
        self.layout.size
    }

    /// Decodes one scan; `Some` for a valid sample.
    fn decode(&mut self, scan_at: usize, now: Duration) -> Option<ImuSample> {
        let scan = &self.buf[scan_at..scan_at + self.layout.size];
        let raw: [i64; 6] = core::array::from_fn(|i| {
            let (off, ty) = self.fields[i];
            ty.decode(&scan[off..off + ty.bytes()])
        });
        let ts = self
            .timestamp
            .map(|(off, ty)| ty.decode(&scan[off..off + ty.bytes()]));
        if let Some(ts) = ts {
            if let Some(last) = self.last_ts {
                if ts <= last {
                    self.stats.duplicates += 1;
                    return None;
                }
                if let Some(p) = self.period_ns {
                    let delta = (ts - last) as u64;
                    if delta * 2 > p * 3 {
                        self.stats.gaps += 1;
                        self.stats.missing += (delta + p / 2) / p - 1;
                    }
                }
            }
            self.last_ts = Some(ts);
        }
        if raw == [0; 6] {
            self.stats.zeros += 1;
            return None;
        }
        if self.last_raw == Some(raw) {
            self.same_run += 1;
        } else {
            self.same_run = 0;
        }
        self.last_raw = Some(raw);
        if self.same_run + 1 >= FROZEN_RUN {
            self.stats.frozen += 1;
            return None;
        }
        self.stats.samples += 1;
        let at = match ts {
            // A timestamp more than 1 s away from now is not on our clock.
            Some(ts) if !self.stats.clock_fallback => {
                let t = Duration::from_nanos(ts.max(0) as u64);
                let off = t.abs_diff(now);
                if off > Duration::from_secs(1) {
                    self.stats.clock_fallback = true;
                    now
                } else {
                    t
                }
            }
            _ => now,
        };
        let v: [f64; 6] =
            core::array::from_fn(|i| (raw[i] as f64 + self.offset[i]) * self.scale[i]);
        Some(ImuSample {
            at,
            gyro: self.gyro_axes.apply([v[0], v[1], v[2]]),
            accel: self.accel_axes.apply([v[3], v[4], v[5]]),
            exact_attitude: None,
        })
    }
}

fn open_nonblocking(path: &Path) -> Result<File, SysfsError> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(nix::fcntl::OFlag::O_NONBLOCK.bits())
        .open(path)
        .map_err(|e| io_err(path, e))
}

/// Every enabled element of `scan_elements/` with its index and type.
fn read_layout(scan: &Path) -> Result<ScanLayout, SysfsError> {
    let entries = std::fs::read_dir(scan).map_err(|e| io_err(scan, e))?;
    let mut enabled = Vec::new();
    for e in entries.flatten() {
        let file = e.file_name();
        let Some(name) = file.to_str().and_then(|n| n.strip_suffix("_en")) else {
            continue;
        };
        if read_text(&e.path())? != "1" {
            continue;
        }
        let index: u32 = read_text(&scan.join(format!("{name}_index")))?
            .parse()
            .map_err(|_| SysfsError::Missing(format!("{}: bad {name}_index", scan.display())))?;
        let ty = ScanType::parse(&read_text(&scan.join(format!("{name}_type")))?)
            .map_err(|m| SysfsError::Missing(format!("{}: {m}", scan.display())))?;
        enabled.push((name.to_string(), index, ty));
    }
    Ok(ScanLayout::new(enabled))
}

impl Imu for IioBufferImu {
    fn read(&mut self, now: Duration) -> Option<ImuSample> {
        let mut newest = None;
        loop {
            let cap = self.buf.len();
            match self.file.read(&mut self.buf[self.filled..cap]) {
                // No writer (a FIFO in tests) or nothing buffered.
                Ok(0) => break,
                Ok(n) => {
                    self.filled += n;
                    let size = self.layout.size;
                    let whole = self.filled / size * size;
                    let mut at = 0;
                    while at < whole {
                        if let Some(s) = self.decode(at, now) {
                            newest = Some(s);
                        }
                        at += size;
                    }
                    if whole < self.filled {
                        self.stats.partial += 1;
                    }
                    self.buf.copy_within(whole..self.filled, 0);
                    self.filled -= whole;
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(_) => {
                    self.stats.read_errors += 1;
                    break;
                }
            }
        }
        newest
    }

    fn faults(&self) -> u64 {
        self.stats.read_errors + self.stats.zeros + self.stats.frozen
    }
}

impl Drop for IioBufferImu {
    fn drop(&mut self) {
        let _ = std::fs::write(self.dev_dir.join("buffer/enable"), "0\n");
    }
}
