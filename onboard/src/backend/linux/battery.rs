//! The flight battery's voltage from sysfs, per the kernel ABI:
//!
//! * IIO ADC (`Documentation/ABI/testing/sysfs-bus-iio`): `in_voltageN_raw`, with
//!   `in_voltageN_scale` (or the shared `in_voltage_scale`) in mV per LSB and an optional
//!   `in_voltageN_offset` in LSB: V = (raw + offset) · scale / 1000 · divider;
//! * `power_supply` class (`sysfs-class-power`): `voltage_now` in µV.
//!
//! Scale and offset are read once at open. [`BatteryFeed`] reads on a thread of its own at
//! `read_period_s` (an ADC read is a bus transaction; the 1 kHz loop only loads an atomic).

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use super::sysfs_file::{SysfsAttr, SysfsError};
use crate::battery::{BatteryConfig, BatterySource};

/// An opened voltage input.
#[derive(Debug)]
pub struct VoltageInput {
    attr: SysfsAttr,
    /// Volts per raw unit (with the divider).
    volts_per_unit: f64,
    /// Added to the raw value before scaling [raw units].
    offset: f64,
}

impl VoltageInput {
    /// Opens the configured input under `sysfs_root`; `None` for `source = "none"`.
    pub fn open(cfg: &BatteryConfig, sysfs_root: &Path) -> Result<Option<Self>, SysfsError> {
        let Some(path) = cfg.voltage_path(sysfs_root) else {
            return Ok(None);
        };
        let attr = SysfsAttr::open_read(&path)?;
        let (volts_per_unit, offset) = match cfg.source {
            BatterySource::None => unreachable!("no path without a source"),
            BatterySource::PowerSupply => (1e-6, 0.0),
            BatterySource::Iio => {
                let dir = path.parent().expect("an attribute has a directory");
                let n = cfg.iio_channel;
                let scale = [format!("in_voltage{n}_scale"), "in_voltage_scale".into()]
                    .iter()
                    .map(|f| dir.join(f))
                    .find(|p| p.exists())
                    .ok_or_else(|| {
                        SysfsError::Missing(format!(
                            "{}: neither in_voltage{n}_scale nor in_voltage_scale (the ADC's mV per LSB)",
                            dir.display()
                        ))
                    })?;
                let mv = SysfsAttr::open_read(&scale)?.read_f64()?;
                let off = dir.join(format!("in_voltage{n}_offset"));
                let offset = if off.exists() {
                    SysfsAttr::open_read(&off)?.read_f64()?
                } else {
                    0.0
                };
                (mv * 1e-3 * cfg.divider, offset)
            }
        };
        Ok(Some(Self {
            attr,
            volts_per_unit,
            offset,
        }))
    }

    /// One reading [V].
    pub fn read(&self) -> Result<f64, SysfsError> {
        let raw = self.attr.read_i64()? as f64;
        Ok((raw + self.offset) * self.volts_per_unit)
    }
}

/// The newest reading, shared between the reader thread and the loop.
#[derive(Debug, Default)]
struct Shared {
    /// f64 bits of the newest good reading [V].
    volts: AtomicU64,
    /// Good readings so far (0: none yet).
    seq: AtomicU64,
    /// Failed reads so far.
    errors: AtomicU64,
    stop: AtomicBool,
}

/// A thread reading a [`VoltageInput`] every `period`; stopped on drop.
#[derive(Debug)]
pub struct BatteryFeed {
    shared: Arc<Shared>,
    seen: u64,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl BatteryFeed {
    /// Starts reading `input` every `period`.
    pub fn spawn(input: VoltageInput, period: Duration) -> std::io::Result<Self> {
        let shared = Arc::new(Shared::default());
        let s = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("battery".into())
            .spawn(move || {
                while !s.stop.load(Ordering::Relaxed) {
                    match input.read() {
                        Ok(v) => {
                            s.volts.store(v.to_bits(), Ordering::Relaxed);
                            s.seq.fetch_add(1, Ordering::Release);
                        }
                        Err(_) => {
                            s.errors.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    std::thread::park_timeout(period);
                }
            })?;
        Ok(Self {
            shared,
            seen: 0,
            thread: Some(thread),
        })
    }

    /// The reading taken since the last call, if any [V]. Allocation-free (the loop's call).
    pub fn poll(&mut self) -> Option<f64> {
        let seq = self.shared.seq.load(Ordering::Acquire);
        if seq == self.seen {
            return None;
        }
        self.seen = seq;
        Some(f64::from_bits(self.shared.volts.load(Ordering::Relaxed)))
    }

    /// Failed reads so far.
    pub fn errors(&self) -> u64 {
        self.shared.errors.load(Ordering::Relaxed)
    }
}

impl Drop for BatteryFeed {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

/// The monitor fed by a [`BatteryFeed`]: what the daemon's loop holds when `[battery]` has a
/// source.
#[derive(Debug)]
pub struct BatteryLink {
    monitor: crate::battery::Battery,
    feed: BatteryFeed,
}

impl BatteryLink {
    /// Opens the configured input (reading it once, so a wrong path or scale fails at start)
    /// and starts its reader; `None` for `source = "none"`. Errors name the file.
    pub fn open(cfg: &BatteryConfig, sysfs_root: &Path) -> Result<Option<Self>, String> {
        let Some(input) = VoltageInput::open(cfg, sysfs_root).map_err(|e| e.to_string())? else {
            return Ok(None);
        };
        let v = input.read().map_err(|e| e.to_string())?;
        if !(v.is_finite() && v > 0.0) {
            return Err(format!(
                "battery: the first reading is {v} V (check battery.divider and the channel)"
            ));
        }
        let period = Duration::from_secs_f64(cfg.read_period_s);
        let feed = BatteryFeed::spawn(input, period)
            .map_err(|e| format!("cannot start the battery reader: {e}"))?;
        Ok(Some(Self {
            monitor: crate::battery::Battery::new(cfg.clone()),
            feed,
        }))
    }

    /// Takes the newest reading into the monitor at `now`; a newly latched level is returned
    /// (for the log). Allocation-free.
    pub fn tick(&mut self, now: Duration) -> Option<crate::battery::BatteryLevel> {
        let v = self.feed.poll()?;
        self.monitor.on_reading(v, now)
    }

    /// The monitor (status, duty scale, pre-flight minimum).
    pub fn monitor(&self) -> &crate::battery::Battery {
        &self.monitor
    }

    /// Failed reads so far.
    pub fn read_errors(&self) -> u64 {
        self.feed.errors()
    }
}
