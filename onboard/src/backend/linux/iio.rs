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

pub use super::imu_frame::AxisMap;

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
    /// Compose each device's `in_<kind>_mount_matrix` (or `mount_matrix`) before `axes`.
    pub use_mount_matrix: bool,
}

/// The device's mount matrix for `kind`, if the driver provides one.
fn mount_matrix(dev: &Path, kind: &str) -> Result<Option<AxisMap>, SysfsError> {
    for name in [
        format!("in_{kind}_mount_matrix"),
        "mount_matrix".to_string(),
    ] {
        let path = dev.join(name);
        if path.exists() {
            let text = std::fs::read_to_string(&path).map_err(|source| SysfsError::Io {
                path: path.clone(),
                source,
            })?;
            return AxisMap::parse_mount_matrix(&text)
                .map(Some)
                .map_err(|e| SysfsError::Missing(format!("{}: {e}", path.display())));
        }
    }
    Ok(None)
}

/// `axes`, after the device's mount matrix when asked to; a non-identity matrix that is not
/// used is logged, since `imu_axes` must then describe the chip, not the board.
fn device_axes(dev: &Path, kind: &str, cfg: &IioConfig) -> Result<AxisMap, SysfsError> {
    match mount_matrix(dev, kind)? {
        Some(m) if cfg.use_mount_matrix => Ok(cfg.axes.after(&m)),
        Some(m) if !m.is_identity() => {
            tracing::warn!(
                "{}: the driver reports a mount matrix {:?} that linux.use_mount_matrix = false ignores; linux.imu_axes must describe the chip's own axes",
                dev.display(),
                m.0
            );
            Ok(cfg.axes)
        }
        _ => Ok(cfg.axes),
    }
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
pub(super) fn read_calibration(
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

pub(super) fn find_device(
    root: &Path,
    wanted: Option<&str>,
    probe: &str,
) -> Result<PathBuf, SysfsError> {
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
    gyro_axes: AxisMap,
    accel_axes: AxisMap,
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
            gyro_axes: device_axes(&gyro_dev, "anglvel", cfg)?,
            accel_axes: device_axes(&accel_dev, "accel", cfg)?,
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
            (Ok(g), Ok(a)) => (self.gyro_axes.apply(g), self.accel_axes.apply(a)),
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
