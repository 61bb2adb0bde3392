//! Battery monitor: the flight battery's voltage in, three things out, sans-IO (time passed in,
//! no allocation):
//!
//! * **sag compensation**: a motor's speed follows the voltage its ESC chops, ω ∝ V·duty, and
//!   thrust ∝ ω², so at a fixed duty the thrust falls with V²: (10.5/12.6)² = 0.69, the ~30 %
//!   loss from a full to an empty 3S pack. The thrust map ([`crate::pwm`]) was identified at
//!   `ref_cell_v`; scaling every armed duty by V_ref/V restores the thrust it promises
//!   ([`Battery::duty_scale`], bounded by `max_compensation`).
//! * **low-voltage warning** and **landing request**: the filtered voltage below
//!   `warn_cell_v` / `land_cell_v` for `hold_s` latches [`BatteryLevel::Low`] /
//!   [`BatteryLevel::Critical`]. They latch because a loaded pack recovers when the throttle
//!   drops, and a warning that flaps at every descent is noise. The monitor only reports:
//!   the landing itself is the supervisor's (it reads [`BatteryStatus::land_requested`]
//!   through `VehicleNode::battery`, docs/deploy.md "Battery").
//! * **pre-flight**: [`BatteryStatus::voltage`] against `arm_min_cell_v` ([`crate::preflight`]).
//!
//! The voltage comes from an IIO ADC (`in_voltageN_raw × in_voltageN_scale`, mV, times the
//! board's divider) or a `power_supply` class device (`voltage_now`, µV): see
//! [`crate::backend::linux::battery`].

use core::time::Duration;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Where the voltage comes from (`battery.source`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BatterySource {
    /// No voltage input: no compensation, no low-voltage failsafe, no pre-flight check.
    #[default]
    None,
    /// An IIO ADC channel: `<sysfs>/bus/iio/devices/<iio_device>/in_voltage<iio_channel>_raw`
    /// × `in_voltage<iio_channel>_scale` [mV] × `divider`.
    Iio,
    /// `<sysfs>/class/power_supply/<power_supply>/voltage_now` [µV].
    PowerSupply,
}

/// `[battery]` in the config file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BatteryConfig {
    /// Voltage input. Default `none`.
    pub source: BatterySource,
    /// IIO device with the ADC (`iio:device1`), for `source = "iio"`.
    pub iio_device: Option<String>,
    /// ADC channel N of `in_voltageN_raw`, 0..=31. Default 0.
    pub iio_channel: u32,
    /// Voltage-divider ratio in front of the ADC [1]: pack voltage / ADC-pin voltage (a
    /// 10 kΩ : 1 kΩ divider is 11). Default 1. Range 1..=100.
    pub divider: f64,
    /// `power_supply` class device name (`BAT0`), for `source = "power_supply"`.
    pub power_supply: Option<String>,
    /// Series cells of the pack, 1..=14. Default 3 (3S LiPo, 12.6 V full).
    pub cells: u32,
    /// Per-cell voltage the thrust map was identified at [V]; the compensation scales the duty
    /// by cells·ref_cell_v / V. Default 4.2 (full). Range 3.0..=4.5.
    pub ref_cell_v: f64,
    /// Scale the armed duties for sag. Default true (with a source).
    pub compensate: bool,
    /// Largest duty scale [1], ≥ 1: bounds the compensation of a nearly empty or misread pack.
    /// Default 1.35 (12.6 V / 9.3 V). Range 1..=2.
    pub max_compensation: f64,
    /// Warning threshold per cell [V]. Default 3.5. Range 2.5..=4.3.
    pub warn_cell_v: f64,
    /// Landing-request threshold per cell [V], below `warn_cell_v`. Default 3.3. Range 2.5..=4.3.
    pub land_cell_v: f64,
    /// Pre-flight minimum per cell [V]: arming is refused below it. Default 3.7 (≈ 30 % charge
    /// at rest). Range 2.5..=4.3.
    pub arm_min_cell_v: f64,
    /// Low-pass time constant of the voltage [s]: rides through current spikes. Default 0.5.
    /// Range 0..=10.
    pub filter_s: f64,
    /// How long the filtered voltage must stay below a threshold to latch it [s]. Default 2.
    /// Range 0..=30.
    pub hold_s: f64,
    /// Voltage read period [s] (a sysfs ADC read is a bus transaction; not every tick).
    /// Default 0.1. Range 0.01..=5.
    pub read_period_s: f64,
    /// Largest gap between good readings before the input counts as lost [s] (refuses arming;
    /// the compensation falls back to 1). Default 1. Range 0.05..=30.
    pub stale_s: f64,
}

impl Default for BatteryConfig {
    fn default() -> Self {
        Self {
            source: BatterySource::None,
            iio_device: None,
            iio_channel: 0,
            divider: 1.0,
            power_supply: None,
            cells: 3,
            ref_cell_v: 4.2,
            compensate: true,
            max_compensation: 1.35,
            warn_cell_v: 3.5,
            land_cell_v: 3.3,
            arm_min_cell_v: 3.7,
            filter_s: 0.5,
            hold_s: 2.0,
            read_period_s: 0.1,
            stale_s: 1.0,
        }
    }
}

impl BatteryConfig {
    /// Ranges and the source's required keys; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        let range = |key: &str, v: f64, lo: f64, hi: f64, unit: &str| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("battery.{key} = {v}: expected {lo}..={hi} {unit}"))
            }
        };
        range("divider", self.divider, 1.0, 100.0, "")?;
        range("ref_cell_v", self.ref_cell_v, 3.0, 4.5, "V")?;
        range("max_compensation", self.max_compensation, 1.0, 2.0, "")?;
        range("warn_cell_v", self.warn_cell_v, 2.5, 4.3, "V")?;
        range("land_cell_v", self.land_cell_v, 2.5, 4.3, "V")?;
        range("arm_min_cell_v", self.arm_min_cell_v, 2.5, 4.3, "V")?;
        range("filter_s", self.filter_s, 0.0, 10.0, "s")?;
        range("hold_s", self.hold_s, 0.0, 30.0, "s")?;
        range("read_period_s", self.read_period_s, 0.01, 5.0, "s")?;
        range("stale_s", self.stale_s, 0.05, 30.0, "s")?;
        if !(1..=14).contains(&self.cells) {
            return Err(format!("battery.cells = {}: expected 1..=14", self.cells));
        }
        if self.iio_channel > 31 {
            return Err(format!(
                "battery.iio_channel = {}: expected 0..=31",
                self.iio_channel
            ));
        }
        if self.land_cell_v >= self.warn_cell_v {
            return Err(format!(
                "battery.land_cell_v = {} must be below battery.warn_cell_v = {}",
                self.land_cell_v, self.warn_cell_v
            ));
        }
        match self.source {
            BatterySource::Iio if self.iio_device.is_none() => Err(
                "battery.source = \"iio\" needs battery.iio_device (e.g. \"iio:device1\")".into(),
            ),
            BatterySource::PowerSupply if self.power_supply.is_none() => Err(
                "battery.source = \"power_supply\" needs battery.power_supply (e.g. \"BAT0\")"
                    .into(),
            ),
            _ => Ok(()),
        }
    }

    /// The file the voltage is read from under `sysfs_root` (`None` for `source = "none"`).
    pub fn voltage_path(&self, sysfs_root: &std::path::Path) -> Option<PathBuf> {
        match self.source {
            BatterySource::None => None,
            BatterySource::Iio => Some(
                sysfs_root
                    .join("bus/iio/devices")
                    .join(self.iio_device.as_deref().unwrap_or_default())
                    .join(format!("in_voltage{}_raw", self.iio_channel)),
            ),
            BatterySource::PowerSupply => Some(
                sysfs_root
                    .join("class/power_supply")
                    .join(self.power_supply.as_deref().unwrap_or_default())
                    .join("voltage_now"),
            ),
        }
    }
}

/// How low the pack is (latched: it only gets worse until the daemon restarts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum BatteryLevel {
    /// Above the warning threshold (or no reading yet).
    #[default]
    Ok,
    /// Below `warn_cell_v` for `hold_s`: land soon.
    Low,
    /// Below `land_cell_v` for `hold_s`: a landing is requested.
    Critical,
}

/// The monitor's output, as the node and the pre-flight check see it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BatteryStatus {
    /// Filtered pack voltage [V]; `None` before the first reading or when the input is stale.
    pub voltage: Option<f64>,
    /// Latched level.
    pub level: BatteryLevel,
    /// The supervisor should land: `level == Critical`.
    pub land_requested: bool,
}

/// The monitor.
#[derive(Debug, Clone)]
pub struct Battery {
    cfg: BatteryConfig,
    filtered: Option<f64>,
    last_good: Option<Duration>,
    below_warn_since: Option<Duration>,
    below_land_since: Option<Duration>,
    level: BatteryLevel,
}

impl Battery {
    /// A monitor with no reading yet.
    pub fn new(cfg: BatteryConfig) -> Self {
        Self {
            cfg,
            filtered: None,
            last_good: None,
            below_warn_since: None,
            below_land_since: None,
            level: BatteryLevel::Ok,
        }
    }

    /// One voltage reading [V] taken at `now`; a non-finite or non-positive one is ignored (the
    /// input then goes stale after `stale_s`). Returns the level if this reading latched a new
    /// one, for the log.
    pub fn on_reading(&mut self, volts: f64, now: Duration) -> Option<BatteryLevel> {
        if !(volts.is_finite() && volts > 0.0) {
            return None;
        }
        let v = match (self.filtered, self.last_good) {
            (Some(f), Some(t)) if self.cfg.filter_s > 0.0 => {
                let dt = now.saturating_sub(t).as_secs_f64();
                let a = dt / (self.cfg.filter_s + dt);
                f + a * (volts - f)
            }
            _ => volts,
        };
        self.filtered = Some(v);
        self.last_good = Some(now);
        let cells = f64::from(self.cfg.cells);
        let hold = Duration::from_secs_f64(self.cfg.hold_s);
        let since = |below: bool, s: &mut Option<Duration>| -> bool {
            if below {
                let t0 = *s.get_or_insert(now);
                now.saturating_sub(t0) >= hold
            } else {
                *s = None;
                false
            }
        };
        let warn = since(v < self.cfg.warn_cell_v * cells, &mut self.below_warn_since);
        let land = since(v < self.cfg.land_cell_v * cells, &mut self.below_land_since);
        let new = if land {
            BatteryLevel::Critical
        } else if warn {
            BatteryLevel::Low
        } else {
            BatteryLevel::Ok
        };
        (new > self.level).then(|| {
            self.level = new;
            new
        })
    }

    /// The status at `now` (the voltage is `None` once stale).
    pub fn status(&self, now: Duration) -> BatteryStatus {
        BatteryStatus {
            voltage: self.fresh_voltage(now),
            level: self.level,
            land_requested: self.level == BatteryLevel::Critical,
        }
    }

    fn fresh_voltage(&self, now: Duration) -> Option<f64> {
        let stale = Duration::from_secs_f64(self.cfg.stale_s);
        match (self.filtered, self.last_good) {
            (Some(v), Some(t)) if now.saturating_sub(t) <= stale => Some(v),
            _ => None,
        }
    }

    /// The factor for every armed duty at `now` [1]: cells·ref_cell_v / V, between 1 and
    /// `max_compensation`; 1 without compensation or without a fresh reading. (A pack above the
    /// reference voltage is not scaled down: a fresh pack's surface charge is gone in seconds.)
    pub fn duty_scale(&self, now: Duration) -> f64 {
        if !self.cfg.compensate {
            return 1.0;
        }
        match self.fresh_voltage(now) {
            Some(v) => (f64::from(self.cfg.cells) * self.cfg.ref_cell_v / v)
                .clamp(1.0, self.cfg.max_compensation),
            None => 1.0,
        }
    }

    /// The pre-flight minimum [V] (cells × `arm_min_cell_v`).
    pub fn arm_min_v(&self) -> f64 {
        f64::from(self.cfg.cells) * self.cfg.arm_min_cell_v
    }
}

/// `duty` (each in 0..=1) scaled by `scale` and clamped to 1.
pub fn compensate(duty: [f64; 4], scale: f64) -> [f64; 4] {
    duty.map(|d| (d * scale).min(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    fn battery() -> Battery {
        Battery::new(BatteryConfig {
            source: BatterySource::PowerSupply,
            power_supply: Some("BAT0".into()),
            ..BatteryConfig::default()
        })
    }

    #[test]
    fn compensation_restores_the_thrust_a_full_pack_gives() {
        let mut b = battery();
        // Full 3S: no scaling.
        b.on_reading(12.6, ms(0));
        assert!((b.duty_scale(ms(0)) - 1.0).abs() < 1e-12);
        b.on_reading(12.8, ms(1));
        assert_eq!(b.duty_scale(ms(1)), 1.0, "never scaled down");
        // 10.5 V (a settled reading): thrust at a fixed duty is (10.5/12.6)² = 0.694 of full,
        // the ~30 % loss; the duty scale 1.2 brings (V·duty)² back to full.
        let mut b = battery();
        b.on_reading(10.5, ms(0));
        let s = b.duty_scale(ms(0));
        assert!((s - 1.2).abs() < 1e-12, "{s}");
        let thrust_ratio = |v: f64, duty: f64| (v * duty / (12.6 * 0.5)).powi(2);
        assert!((thrust_ratio(10.5, 0.5) - 0.694).abs() < 1e-3);
        assert!((thrust_ratio(10.5, 0.5 * s) - 1.0).abs() < 1e-12);
        assert_eq!(
            compensate([0.5, 0.9, 0.0, 1.0], 1.2),
            [0.5 * 1.2, 1.0, 0.0, 1.0]
        );
        // Bounded, and 1 once the input is stale (1 s without a reading).
        let mut b = battery();
        b.on_reading(6.0, ms(0));
        assert_eq!(b.duty_scale(ms(0)), 1.35);
        assert_eq!(b.duty_scale(ms(1001)), 1.0);
        assert_eq!(b.status(ms(1001)).voltage, None);
    }

    #[test]
    fn low_and_critical_latch_after_hold_and_stay() {
        let mut b = Battery::new(BatteryConfig {
            filter_s: 0.0,
            ..battery().cfg
        });
        // 10.4 V < 3 × 3.5: Low after 2 s below, not before.
        let mut latched = Vec::new();
        for k in 0..=30u64 {
            if let Some(l) = b.on_reading(10.4, ms(100 * k)) {
                latched.push((k, l));
            }
        }
        assert_eq!(latched, [(20, BatteryLevel::Low)]);
        assert!(!b.status(ms(3000)).land_requested);
        // 9.8 V < 3 × 3.3 for 2 s: Critical, a landing requested.
        for k in 31..=51u64 {
            if let Some(l) = b.on_reading(9.8, ms(100 * k)) {
                latched.push((k, l));
            }
        }
        assert_eq!(latched[1], (51, BatteryLevel::Critical));
        // The pack recovers when the throttle drops: the level stays.
        b.on_reading(11.5, ms(5200));
        let s = b.status(ms(5200));
        assert_eq!((s.level, s.land_requested), (BatteryLevel::Critical, true));
    }

    #[test]
    fn a_dip_shorter_than_hold_or_smoothed_by_the_filter_does_not_latch() {
        let mut b = battery();
        b.on_reading(12.0, ms(0));
        // A 300 ms current spike to 9 V: the 0.5 s filter keeps the voltage above 10.5 V for
        // most of it, and it is far shorter than the 2 s hold anyway.
        for k in 1..=3u64 {
            assert_eq!(b.on_reading(9.0, ms(100 * k)), None);
        }
        for k in 4..=40u64 {
            assert_eq!(b.on_reading(12.0, ms(100 * k)), None);
        }
        assert_eq!(b.status(ms(4000)).level, BatteryLevel::Ok);
        // Garbage is ignored.
        assert_eq!(b.on_reading(f64::NAN, ms(4100)), None);
        assert_eq!(b.on_reading(-1.0, ms(4100)), None);
        let v = b.status(ms(4100)).voltage.expect("fresh");
        assert!((v - 12.0).abs() < 0.01, "{v}");
    }

    #[test]
    fn config_ranges_and_required_keys_are_named() {
        assert_eq!(BatteryConfig::default().validate(), Ok(()));
        let c = BatteryConfig::default();
        for (bad, key) in [
            (
                BatteryConfig {
                    land_cell_v: 3.6,
                    ..c.clone()
                },
                "land_cell_v",
            ),
            (
                BatteryConfig {
                    cells: 0,
                    ..c.clone()
                },
                "cells",
            ),
            (
                BatteryConfig {
                    divider: 0.5,
                    ..c.clone()
                },
                "divider",
            ),
            (
                BatteryConfig {
                    source: BatterySource::Iio,
                    ..c.clone()
                },
                "iio_device",
            ),
            (
                BatteryConfig {
                    source: BatterySource::PowerSupply,
                    ..c.clone()
                },
                "battery.power_supply",
            ),
        ] {
            let e = bad.validate().unwrap_err();
            assert!(e.contains(key), "{e}");
        }
        let t: BatteryConfig =
            toml::from_str("source = \"iio\"\niio_device = \"iio:device1\"\niio_channel = 2")
                .expect("parses");
        assert_eq!(
            t.voltage_path(std::path::Path::new("/sys")),
            Some(PathBuf::from(
                "/sys/bus/iio/devices/iio:device1/in_voltage2_raw"
            ))
        );
        assert!(toml::from_str::<BatteryConfig>("volts = 1").is_err());
    }
}
