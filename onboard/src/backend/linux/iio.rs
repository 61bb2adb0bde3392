//! IMU from Linux IIO: gyroscope and accelerometer channels under
//! `<root>/bus/iio/devices/iio:deviceN/` (`in_anglvel_{x,y,z}_raw`, `in_accel_{x,y,z}_raw`, a
//! shared `in_*_scale` or per-axis `in_*_{x,y,z}_scale`, optional `in_*_offset`), turned into
//! FRD body rates and specific force, returned raw: no filtering here, the node's
//! [`crate::estimator`] turns them into an attitude (the same code the simulator flies).
//!
//! The sysfs "raw" interface is one synchronous read per channel (six `pread`s per tick on
//! pre-opened files, no allocation). On a bus IMU each read may cost a bus transaction; the
//! buffered `/dev/iio:deviceN` interface with a trigger would batch them and is the upgrade path.

use core::time::Duration;
use std::path::{Path, PathBuf};

use super::sysfs_file::{SysfsAttr, SysfsError};
use crate::backend::{Imu, ImuSample};

/// How the chip's axes map onto the body FRD axes: for each body axis, the chip axis index
/// (0 = x, 1 = y, 2 = z) and a sign.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMap(pub [(usize, f64); 3]);

impl AxisMap {
    /// Parses three entries like `["x", "-y", "-z"]` (body forward, right, down).
    pub fn parse(spec: &[String; 3]) -> Result<Self, String> {
        let mut out = [(0usize, 1.0f64); 3];
        let mut used = [false; 3];
        for (slot, s) in out.iter_mut().zip(spec) {
            let (sign, axis) = match s.trim().strip_prefix('-') {
                Some(rest) => (-1.0, rest),
                None => (1.0, s.trim().trim_start_matches('+')),
            };
            let idx = match axis {
                "x" => 0,
                "y" => 1,
                "z" => 2,
                _ => {
                    return Err(format!(
                        "imu axis {s:?}: expected x, y or z with an optional '-'"
                    ));
                }
            };
            if used[idx] {
                return Err(format!("imu axes {spec:?}: chip axis {axis} used twice"));
            }
            used[idx] = true;
            *slot = (idx, sign);
        }
        Ok(Self(out))
    }

    fn apply(&self, v: [f64; 3]) -> [f64; 3] {
        let m = self.0;
        [m[0].1 * v[m[0].0], m[1].1 * v[m[1].0], m[2].1 * v[m[2].0]]
    }
}

impl Default for AxisMap {
    /// Chip x forward, y left, z up (FLU, the usual breakout-board print) → FRD.
    fn default() -> Self {
        Self([(0, 1.0), (1, -1.0), (2, -1.0)])
    }
}

/// Where to find the IIO devices and how the chip is mounted.
#[derive(Debug, Clone)]
pub struct IioConfig {
    /// Root of the sysfs tree (`/sys` on a vehicle, a temporary directory in tests).
    pub sysfs_root: PathBuf,
    /// Gyro device directory name (`iio:device0`); `None` picks the first with `in_anglvel_x_raw`.
    pub gyro_device: Option<String>,
    /// Accelerometer device directory name; `None` picks the first with `in_accel_x_raw`.
    pub accel_device: Option<String>,
    /// Chip-to-body axis map, applied to both sensors.
    pub axes: AxisMap,
}

/// One three-axis IIO channel group with its calibration.
#[derive(Debug)]
struct Channel3 {
    raw: [SysfsAttr; 3],
    scale: [f64; 3],
    offset: [f64; 3],
}

impl Channel3 {
    fn open(dev: &Path, kind: &str) -> Result<Self, SysfsError> {
        let open_axis =
            |axis: &str| SysfsAttr::open_read(&dev.join(format!("in_{kind}_{axis}_raw")));
        let raw = [open_axis("x")?, open_axis("y")?, open_axis("z")?];
        let mut scale = [0.0; 3];
        let mut offset = [0.0; 3];
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            scale[i] = read_calibration(dev, kind, axis, "scale")?.ok_or_else(|| {
                SysfsError::Missing(format!(
                    "{}: neither in_{kind}_scale nor in_{kind}_{axis}_scale exists",
                    dev.display()
                ))
            })?;
            offset[i] = read_calibration(dev, kind, axis, "offset")?.unwrap_or(0.0);
        }
        Ok(Self { raw, scale, offset })
    }

    fn read(&self) -> Result<[f64; 3], SysfsError> {
        let mut out = [0.0; 3];
        for (i, o) in out.iter_mut().enumerate() {
            *o = (self.raw[i].read_i64()? as f64 + self.offset[i]) * self.scale[i];
        }
        Ok(out)
    }
}

/// Per-axis attribute if present, else the shared one, else `None`.
fn read_calibration(
    dev: &Path,
    kind: &str,
    axis: &str,
    what: &str,
) -> Result<Option<f64>, SysfsError> {
    for name in [
        format!("in_{kind}_{axis}_{what}"),
        format!("in_{kind}_{what}"),
    ] {
        let path = dev.join(name);
        if path.exists() {
            return SysfsAttr::open_read(&path)?.read_f64().map(Some);
        }
    }
    Ok(None)
}

fn find_device(root: &Path, wanted: Option<&str>, probe: &str) -> Result<PathBuf, SysfsError> {
    let devices = root.join("bus/iio/devices");
    if let Some(name) = wanted {
        let dev = devices.join(name);
        return if dev.join(probe).exists() {
            Ok(dev)
        } else {
            Err(SysfsError::Missing(format!(
                "{}: no {probe} (wrong IIO device?)",
                dev.display()
            )))
        };
    }
    let entries = std::fs::read_dir(&devices).map_err(|source| SysfsError::Io {
        path: devices.clone(),
        source,
    })?;
    let mut candidates: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join(probe).exists())
        .collect();
    candidates.sort();
    candidates.into_iter().next().ok_or_else(|| {
        SysfsError::Missing(format!("{}: no IIO device has {probe}", devices.display()))
    })
}

/// IMU backend reading IIO sysfs channels: calibrated, body-frame gyro and accelerometer.
#[derive(Debug)]
pub struct IioImu {
    gyro: Channel3,
    accel: Channel3,
    axes: AxisMap,
    read_errors: u64,
}

impl IioImu {
    /// Finds and opens the channels; every problem is reported with the path involved.
    pub fn open(cfg: &IioConfig) -> Result<Self, SysfsError> {
        let gyro_dev = find_device(
            &cfg.sysfs_root,
            cfg.gyro_device.as_deref(),
            "in_anglvel_x_raw",
        )?;
        let accel_dev = find_device(
            &cfg.sysfs_root,
            cfg.accel_device.as_deref(),
            "in_accel_x_raw",
        )?;
        Ok(Self {
            gyro: Channel3::open(&gyro_dev, "anglvel")?,
            accel: Channel3::open(&accel_dev, "accel")?,
            axes: cfg.axes,
            read_errors: 0,
        })
    }

    /// Failed sample reads so far (each one makes `read` return `None`).
    pub fn read_errors(&self) -> u64 {
        self.read_errors
    }
}

impl Imu for IioImu {
    fn faults(&self) -> u64 {
        self.read_errors
    }

    fn read(&mut self, now: Duration) -> Option<ImuSample> {
        let (gyro, accel) = match (self.gyro.read(), self.accel.read()) {
            (Ok(g), Ok(a)) => (self.axes.apply(g), self.axes.apply(a)),
            _ => {
                self.read_errors += 1;
                return None;
            }
        };
        Some(ImuSample {
            at: now,
            gyro,
            accel,
            exact_attitude: None,
        })
    }
}
