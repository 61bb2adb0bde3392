//! Motors through the Linux sysfs PWM class: `<root>/class/pwm/pwmchipN/export`, then
//! `pwmK/{period,duty_cycle,enable}` in nanoseconds.
//!
//! A duty fraction d ∈ [0, 1] becomes a pulse of `pulse_min_ns + d·(pulse_max_ns − pulse_min_ns)`.
//! For an ESC (400 Hz, 1000–2000 µs) that is the usual throttle range; for brushed motors on a
//! MOSFET set `pulse_min_ns = 0`, `pulse_max_ns = period_ns` and d is the electrical duty.

use core::time::Duration;
use std::path::{Path, PathBuf};

use super::sysfs_file::{SysfsAttr, SysfsError, write_once};
use crate::backend::Motors;

/// Which PWM outputs drive the motors and the pulse range.
#[derive(Debug, Clone)]
pub struct PwmConfig {
    /// Root of the sysfs tree (`/sys` on a vehicle).
    pub sysfs_root: PathBuf,
    /// `pwmchipN` index.
    pub chip: u32,
    /// PWM channel of motors 1..4 (mixer numbering).
    pub channels: [u32; 4],
    /// PWM period \[ns\] (2 500 000 = 400 Hz).
    pub period_ns: u64,
    /// Pulse width for duty 0, i.e. motor stopped \[ns\].
    pub pulse_min_ns: u64,
    /// Pulse width for duty 1, i.e. full thrust \[ns\].
    pub pulse_max_ns: u64,
}

impl PwmConfig {
    /// Checks the pulse range against the period.
    pub fn validate(&self) -> Result<(), String> {
        if self.period_ns == 0
            || self.pulse_min_ns >= self.pulse_max_ns
            || self.pulse_max_ns > self.period_ns
        {
            return Err(format!(
                "pwm: need 0 <= pulse_min_ns < pulse_max_ns <= period_ns, got {} / {} / {}",
                self.pulse_min_ns, self.pulse_max_ns, self.period_ns
            ));
        }
        Ok(())
    }
}

/// Four sysfs PWM outputs, exported and enabled at open, stopped on drop.
#[derive(Debug)]
pub struct SysfsPwmMotors {
    duty: [SysfsAttr; 4],
    enable: [SysfsAttr; 4],
    cfg: PwmConfig,
    write_errors: u64,
}

impl SysfsPwmMotors {
    /// Exports the channels if needed, sets the period, writes the stop pulse and enables them.
    pub fn open(cfg: &PwmConfig) -> Result<Self, SysfsError> {
        cfg.validate().map_err(SysfsError::Missing)?;
        let chip = cfg
            .sysfs_root
            .join(format!("class/pwm/pwmchip{}", cfg.chip));
        if !chip.is_dir() {
            return Err(SysfsError::Missing(format!(
                "{}: no such PWM chip",
                chip.display()
            )));
        }
        let mut duty = Vec::with_capacity(4);
        let mut enable = Vec::with_capacity(4);
        for ch in cfg.channels {
            let dir = export(&chip, ch)?;
            // Order matters on real hardware: duty must not exceed period at any moment.
            write_once(&dir.join("duty_cycle"), &format!("{}\n", cfg.pulse_min_ns))?;
            write_once(&dir.join("period"), &format!("{}\n", cfg.period_ns))?;
            write_once(&dir.join("duty_cycle"), &format!("{}\n", cfg.pulse_min_ns))?;
            write_once(&dir.join("enable"), "1\n")?;
            duty.push(SysfsAttr::open_write(&dir.join("duty_cycle"))?);
            enable.push(SysfsAttr::open_write(&dir.join("enable"))?);
        }
        let to4 =
            |v: Vec<SysfsAttr>| -> [SysfsAttr; 4] { v.try_into().expect("exactly four channels") };
        Ok(Self {
            duty: to4(duty),
            enable: to4(enable),
            cfg: cfg.clone(),
            write_errors: 0,
        })
    }

    /// Pulse width \[ns\] for a duty fraction; NaN and out-of-range values saturate.
    pub fn pulse_ns(&self, duty: f64) -> u64 {
        let d = if duty.is_finite() {
            duty.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let span = (self.cfg.pulse_max_ns - self.cfg.pulse_min_ns) as f64;
        self.cfg.pulse_min_ns + (d * span).round() as u64
    }

    /// Failed duty writes so far.
    pub fn write_errors(&self) -> u64 {
        self.write_errors
    }
}

/// `pwmchipN/pwmK`, exporting it first when absent.
fn export(chip: &Path, channel: u32) -> Result<PathBuf, SysfsError> {
    let dir = chip.join(format!("pwm{channel}"));
    if !dir.is_dir() {
        write_once(&chip.join("export"), &format!("{channel}\n"))?;
        // The kernel creates the directory synchronously (udev may still fix permissions).
        if !dir.is_dir() {
            return Err(SysfsError::Missing(format!(
                "{}: did not appear after writing {channel} to export",
                dir.display()
            )));
        }
    }
    Ok(dir)
}

impl Motors for SysfsPwmMotors {
    fn faults(&self) -> u64 {
        self.write_errors
    }

    fn write(&mut self, duties: &[f64; 4], armed: bool, _now: Duration) {
        for (i, attr) in self.duty.iter().enumerate() {
            let pulse = if armed {
                self.pulse_ns(duties[i])
            } else {
                self.cfg.pulse_min_ns
            };
            if attr.write_u64(pulse).is_err() {
                self.write_errors += 1;
            }
        }
    }

    fn stop(&mut self) {
        for attr in &self.duty {
            if attr.write_u64(self.cfg.pulse_min_ns).is_err() {
                self.write_errors += 1;
            }
        }
    }
}

impl Drop for SysfsPwmMotors {
    fn drop(&mut self) {
        self.stop();
        for attr in &self.enable {
            let _ = attr.write_u64(0);
        }
    }
}
