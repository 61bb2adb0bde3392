//! Motors through the Linux sysfs PWM class: `<root>/class/pwm/pwmchipN/export`, then
//! `pwmK/{period,duty_cycle,polarity,enable}` in nanoseconds, with ESC semantics from
//! [`crate::esc`].
//!
//! **Bring-up, in the order the PWM core accepts** (it applies every write as a whole state and
//! refuses `period == 0` and `duty_cycle > period` with EINVAL, and the ABI allows a polarity
//! change only while disabled):
//! 1. export the channel if absent, then wait (bounded, [`PwmConfig::permission_wait`]) until its
//!    files open for writing: the kernel creates them root-only and udev's rule changes the group
//!    a few ms later;
//! 2. disable it if a previous process left it enabled;
//! 3. read `period`; if it is not 0 write `duty_cycle` 0 (so any new period is ≥ the duty; with
//!    period 0 a duty write is itself EINVAL, and a fresh channel's duty is 0 anyway);
//! 4. write `period`, then the stop pulse to `duty_cycle`;
//! 5. `polarity` to `normal` if it is not (still disabled);
//! 6. leave it **disabled**: outputs are enabled by the first [`Motors::write`] that needs pulses
//!    (armed, or a configured disarmed pulse), i.e. only once the loop runs, after the radio opened.
//!
//! The chip directory is `flock`ed for the process's lifetime so a motor test or an ESC
//! calibration cannot drive the outputs under a running daemon (and vice versa).

use core::time::Duration;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use super::pwm_fs::{PwmAttr, PwmFs, RealFs};
use super::sysfs_file::SysfsError;
use crate::backend::{Motors, StopPlan};
use crate::esc::EscOutputs;

/// Which PWM outputs drive the motors and how.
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
    /// Pulse table: disarmed, armed idle, per-channel min/max.
    pub esc: EscOutputs,
    /// Longest wait after `export` for the channel's files to become writable \[s\] (udev).
    pub permission_wait: Duration,
}

impl PwmConfig {
    /// Checks the pulse table against the period.
    pub fn validate(&self) -> Result<(), String> {
        self.esc.validate(self.period_ns)
    }

    /// `<root>/class/pwm/pwmchipN`.
    pub fn chip_dir(&self) -> PathBuf {
        self.sysfs_root
            .join(format!("class/pwm/pwmchip{}", self.chip))
    }
}

/// Four sysfs PWM outputs, configured at open, enabled on demand, disabled on drop.
#[derive(Debug)]
pub struct SysfsPwmMotors {
    duty: [Box<dyn PwmAttr>; 4],
    enable: [Box<dyn PwmAttr>; 4],
    /// Channel directories `pwmchipN/pwmK`, for the watchdog's stop plan.
    dirs: [PathBuf; 4],
    /// Whether the four outputs are enabled (they are switched together).
    enabled: bool,
    esc: EscOutputs,
    period_ns: u64,
    write_errors: u64,
    _lock: Option<Box<dyn std::fmt::Debug + Send>>,
}

impl SysfsPwmMotors {
    /// Brings the four channels up on the real sysfs (see the module docs).
    pub fn open(cfg: &PwmConfig) -> Result<Self, SysfsError> {
        Self::open_with(cfg, Arc::new(RealFs))
    }

    /// [`Self::open`] on any [`PwmFs`] (tests pass a model of the kernel's PWM core).
    pub fn open_with(cfg: &PwmConfig, fs: Arc<dyn PwmFs>) -> Result<Self, SysfsError> {
        cfg.validate().map_err(SysfsError::Missing)?;
        let chip = cfg.chip_dir();
        if !fs.is_dir(&chip) {
            return Err(SysfsError::Missing(format!(
                "{}: no such PWM chip (is the driver loaded? ls /sys/class/pwm)",
                chip.display()
            )));
        }
        let lock = lock_chip(&*fs, &chip)?;
        let npwm = fs
            .read(&chip.join("npwm"))
            .ok()
            .and_then(|s| s.trim().parse::<u32>().ok());
        let mut duty = Vec::with_capacity(4);
        let mut enable = Vec::with_capacity(4);
        let mut dirs = Vec::with_capacity(4);
        for (m, ch) in cfg.channels.into_iter().enumerate() {
            if let Some(n) = npwm
                && ch >= n
            {
                return Err(SysfsError::Missing(format!(
                    "{}: channel {ch} of motor {} does not exist (npwm = {n})",
                    chip.display(),
                    m + 1
                )));
            }
            let dir = bring_up(&*fs, &chip, ch, cfg, cfg.esc.stop_pulse(m))?;
            duty.push(open_attr(&*fs, &dir.join("duty_cycle"))?);
            enable.push(open_attr(&*fs, &dir.join("enable"))?);
            dirs.push(dir);
        }
        let to4 = |v: Vec<Box<dyn PwmAttr>>| -> [Box<dyn PwmAttr>; 4] {
            v.try_into().expect("exactly four channels")
        };
        Ok(Self {
            duty: to4(duty),
            enable: to4(enable),
            dirs: dirs.try_into().expect("exactly four channels"),
            enabled: false,
            esc: cfg.esc,
            period_ns: cfg.period_ns,
            write_errors: 0,
            _lock: lock,
        })
    }

    /// Failed writes so far.
    pub fn write_errors(&self) -> u64 {
        self.write_errors
    }

    /// Whether the outputs are enabled (pulses on the wire).
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// The pulse table in use.
    pub fn esc(&self) -> &EscOutputs {
        &self.esc
    }

    /// Raw pulses \[ns\] on all four outputs, enabled (motor test and ESC calibration only; the
    /// flight path goes through [`Motors::write`]). Pulses above the period are clipped to it.
    pub fn write_pulses(&mut self, pulses: [u64; 4]) {
        for (attr, p) in self.duty.iter().zip(pulses) {
            if attr.write_u64(p.min(self.period_ns)).is_err() {
                self.write_errors += 1;
            }
        }
        self.set_enabled(true);
    }

    fn write_all(&mut self, pulse: impl Fn(usize) -> u64) {
        for (m, attr) in self.duty.iter().enumerate() {
            if attr.write_u64(pulse(m)).is_err() {
                self.write_errors += 1;
            }
        }
    }

    /// Switches the four outputs; a failed write leaves `enabled` unchanged so the next tick retries.
    fn set_enabled(&mut self, on: bool) {
        if self.enabled == on {
            return;
        }
        let mut ok = true;
        for attr in &self.enable {
            if attr.write_u64(u64::from(on)).is_err() {
                self.write_errors += 1;
                ok = false;
            }
        }
        if ok {
            self.enabled = on;
        }
    }
}

/// Steps 1–5 of the bring-up for one channel; returns its directory.
fn bring_up(
    fs: &dyn PwmFs,
    chip: &Path,
    ch: u32,
    cfg: &PwmConfig,
    stop_ns: u64,
) -> Result<PathBuf, SysfsError> {
    let dir = chip.join(format!("pwm{ch}"));
    if !fs.is_dir(&dir) {
        let export = chip.join("export");
        fs.write(&export, &format!("{ch}\n"))
            .map_err(|source| SysfsError::Op {
                path: export.clone(),
                what: format!("exporting channel {ch}"),
                source,
            })?;
    }
    // The kernel creates the directory synchronously; udev fixes its permissions a little later.
    let deadline = Instant::now() + cfg.permission_wait;
    for attr in ["enable", "period", "duty_cycle"] {
        wait_writable(fs, &dir.join(attr), deadline, ch)?;
    }
    let op = |attr: &str, what: String, text: String| -> Result<(), SysfsError> {
        let path = dir.join(attr);
        fs.write(&path, &text)
            .map_err(|source| SysfsError::Op { path, what, source })
    };
    let read_u64 = |attr: &str| -> Result<u64, SysfsError> {
        let path = dir.join(attr);
        let text = fs.read(&path).map_err(|source| SysfsError::Io {
            path: path.clone(),
            source,
        })?;
        text.trim()
            .parse()
            .map_err(|_| SysfsError::Parse { path, found: text })
    };
    if read_u64("enable")? != 0 {
        op(
            "enable",
            "disabling a channel left enabled".into(),
            "0\n".into(),
        )?;
    }
    if read_u64("period")? != 0 && read_u64("duty_cycle")? != 0 {
        op(
            "duty_cycle",
            "zeroing the duty before the new period".into(),
            "0\n".into(),
        )?;
    }
    op(
        "period",
        format!("setting the period to {} ns", cfg.period_ns),
        format!("{}\n", cfg.period_ns),
    )?;
    op(
        "duty_cycle",
        format!("writing the stop pulse {stop_ns} ns"),
        format!("{stop_ns}\n"),
    )?;
    let polarity = dir.join("polarity");
    if fs.exists(&polarity) {
        let now = fs.read(&polarity).map_err(|source| SysfsError::Io {
            path: polarity.clone(),
            source,
        })?;
        if now.trim() != "normal" {
            wait_writable(fs, &polarity, deadline, ch)?;
            op(
                "polarity",
                format!("setting polarity normal (was {:?})", now.trim()),
                "normal\n".into(),
            )?;
        }
    }
    Ok(dir)
}

/// Retries opening `path` for writing until it works or `deadline` passes: after an export the
/// files exist (or appear) root-only until udev's rule runs.
fn wait_writable(
    fs: &dyn PwmFs,
    path: &Path,
    deadline: Instant,
    ch: u32,
) -> Result<(), SysfsError> {
    loop {
        match fs.open_attr(path) {
            Ok(_) => return Ok(()),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::PermissionDenied | std::io::ErrorKind::NotFound
                ) && Instant::now() < deadline =>
            {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(source) => {
                return Err(SysfsError::Op {
                    path: path.to_path_buf(),
                    what: format!(
                        "channel {ch} not writable after export (udev rule for the pwm subsystem? docs/deploy.md)"
                    ),
                    source,
                });
            }
        }
    }
}

fn open_attr(fs: &dyn PwmFs, path: &Path) -> Result<Box<dyn PwmAttr>, SysfsError> {
    fs.open_attr(path).map_err(|source| SysfsError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// An exclusive non-blocking `flock` on the chip directory, held while the backend lives.
fn lock_chip(
    fs: &dyn PwmFs,
    chip: &Path,
) -> Result<Option<Box<dyn std::fmt::Debug + Send>>, SysfsError> {
    fs.lock_exclusive(chip).map_err(|source| SysfsError::Op {
        path: chip.to_path_buf(),
        what: "in use by another process (a running onboard daemon, motor test or ESC \
               calibration holds its lock): stop it first"
            .into(),
        source,
    })
}

impl Motors for SysfsPwmMotors {
    fn faults(&self) -> u64 {
        self.write_errors
    }

    fn write(&mut self, duties: &[f64; 4], armed: bool, _now: Duration) {
        if armed {
            let esc = self.esc;
            self.write_all(|m| esc.armed_pulse(m, duties[m]));
            self.set_enabled(true);
        } else if let Some(p) = self.esc.disarmed_ns {
            self.write_all(|_| p);
            self.set_enabled(true);
        } else if self.enabled {
            let esc = self.esc;
            self.write_all(|m| esc.stop_pulse(m));
            self.set_enabled(false);
        }
    }

    fn stop(&mut self) {
        let esc = self.esc;
        self.write_all(|m| esc.stop_pulse(m));
        if !esc.pulses_when_disarmed() {
            self.set_enabled(false);
        }
    }

    fn stop_plan(&self) -> Option<StopPlan> {
        Some(StopPlan {
            pulses: (0..4)
                .map(|m| (self.dirs[m].join("duty_cycle"), self.esc.stop_pulse(m)))
                .collect(),
            disables: self.dirs.iter().map(|d| d.join("enable")).collect(),
        })
    }
}

impl Drop for SysfsPwmMotors {
    fn drop(&mut self) {
        let esc = self.esc;
        self.write_all(|m| esc.stop_pulse(m));
        for attr in &self.enable {
            let _ = attr.write_u64(0);
        }
    }
}
