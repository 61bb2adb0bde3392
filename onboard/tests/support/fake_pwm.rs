//! A model of the kernel's sysfs PWM class for one chip, behind the backend's `PwmFs` trait, that
//! refuses what the PWM core refuses (drivers/pwm/core.c and sysfs.c,
//! Documentation/ABI/testing/sysfs-class-pwm):
//! * every attribute write applies the whole state: `period == 0` or `duty_cycle > period` is
//!   EINVAL (so on a driver without `get_state`, whose fresh channel reports period 0, even
//!   `duty_cycle` 0 and `enable` are EINVAL until a period is set);
//! * `polarity` only while disabled (EBUSY), only `normal`/`inversed` (EINVAL);
//! * `export` of an exported channel is EBUSY, of a channel ≥ npwm EINVAL;
//! * after an export the channel's files are root-only until udev's rule runs: opening or
//!   writing them is EACCES for `writable_after` (reads work, as for a 0644 file);
//! * a non-numeric value is EINVAL, an unknown file ENOENT.
//!
//! Every write (accepted or not) is logged as `pwmK/attr=value` or `pwmK/attr=value !EINVAL`.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::fmt;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use onboard::backend::linux::pwm_fs::{PwmAttr, PwmFs};

/// One channel's state as the core keeps it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Chan {
    pub period: u64,
    pub duty: u64,
    pub inversed: bool,
    pub enabled: bool,
    /// Files writable from this instant on (udev's chgrp/chmod ran).
    pub writable_at: Option<Instant>,
}

impl Chan {
    /// A channel a previous user left behind (already writable).
    pub fn left_over(period: u64, duty: u64, inversed: bool, enabled: bool) -> Self {
        Self {
            period,
            duty,
            inversed,
            enabled,
            writable_at: None,
        }
    }
}

#[derive(Debug)]
struct Core {
    npwm: u32,
    channels: BTreeMap<u32, Chan>,
    /// (period, duty) a fresh export reports: (0, 0) for a driver without `get_state`.
    fresh: (u64, u64),
    writable_after: Duration,
    log: Vec<String>,
    locked: bool,
}

/// The chip `<root>/class/pwm/pwmchip0`.
#[derive(Debug, Clone)]
pub struct FakePwmChip {
    chip: PathBuf,
    core: Arc<Mutex<Core>>,
}

fn err(code: nix::errno::Errno) -> io::Error {
    io::Error::from_raw_os_error(code as i32)
}

impl FakePwmChip {
    /// A chip with `npwm` channels, none exported; fresh exports report period 0 and become
    /// writable `writable_after` after the export.
    pub fn new(root: &Path, npwm: u32, writable_after: Duration) -> Self {
        Self {
            chip: root.join("class/pwm/pwmchip0"),
            core: Arc::new(Mutex::new(Core {
                npwm,
                channels: BTreeMap::new(),
                fresh: (0, 0),
                writable_after,
                log: Vec::new(),
                locked: false,
            })),
        }
    }

    /// Puts a channel in a given state (exported by someone before).
    pub fn set_channel(&self, ch: u32, state: Chan) {
        self.core.lock().expect("core").channels.insert(ch, state);
    }

    /// The core's state of channel `ch` (`None` = not exported).
    pub fn channel(&self, ch: u32) -> Option<Chan> {
        self.core.lock().expect("core").channels.get(&ch).copied()
    }

    /// Every write so far, in order.
    pub fn log(&self) -> Vec<String> {
        self.core.lock().expect("core").log.clone()
    }

    /// Forgets the log.
    pub fn clear_log(&self) {
        self.core.lock().expect("core").log.clear();
    }

    /// `Arc<dyn PwmFs>` for `SysfsPwmMotors::open_with`.
    pub fn fs(&self) -> Arc<dyn PwmFs> {
        Arc::new(self.clone())
    }

    /// `(channel, attribute)` for a path under the chip; `None` outside it.
    fn parse<'a>(&self, path: &'a Path) -> Option<(Option<u32>, &'a str)> {
        let rest = path.strip_prefix(&self.chip).ok()?;
        let parts: Vec<&str> = rest.iter().filter_map(|c| c.to_str()).collect();
        match parts.as_slice() {
            [attr] => Some((None, attr)),
            [dir, attr] => Some((Some(dir.strip_prefix("pwm")?.parse().ok()?), attr)),
            _ => None,
        }
    }

    fn write_attr(&self, path: &Path, text: &str) -> io::Result<()> {
        use nix::errno::Errno::*;
        let mut core = self.core.lock().expect("core");
        let Some((ch, attr)) = self.parse(path) else {
            return Err(err(ENOENT));
        };
        let value = text.trim();
        let result = match ch {
            None => match attr {
                "export" => match value.parse::<u32>() {
                    Ok(n) if n >= core.npwm => Err(EINVAL),
                    Ok(n) if core.channels.contains_key(&n) => Err(EBUSY),
                    Ok(n) => {
                        let (period, duty) = core.fresh;
                        let at = Instant::now() + core.writable_after;
                        core.channels.insert(
                            n,
                            Chan {
                                period,
                                duty,
                                inversed: false,
                                enabled: false,
                                writable_at: Some(at),
                            },
                        );
                        Ok(())
                    }
                    Err(_) => Err(EINVAL),
                },
                "npwm" => Err(EACCES),
                _ => Err(ENOENT),
            },
            Some(n) => match core.channels.get_mut(&n) {
                None => Err(ENOENT),
                Some(c) if c.writable_at.is_some_and(|t| Instant::now() < t) => Err(EACCES),
                Some(c) => Self::apply(c, attr, value),
            },
        };
        let line = match (ch, &result) {
            (None, Ok(())) => format!("{attr}={value}"),
            (None, Err(e)) => format!("{attr}={value} !{e:?}"),
            (Some(n), Ok(())) => format!("pwm{n}/{attr}={value}"),
            (Some(n), Err(e)) => format!("pwm{n}/{attr}={value} !{e:?}"),
        };
        core.log.push(line);
        result.map_err(err)
    }

    /// The core's `pwm_apply` of one attribute's new value.
    fn apply(c: &mut Chan, attr: &str, value: &str) -> Result<(), nix::errno::Errno> {
        use nix::errno::Errno::*;
        let mut next = *c;
        match attr {
            "period" => next.period = value.parse().map_err(|_| EINVAL)?,
            "duty_cycle" => next.duty = value.parse().map_err(|_| EINVAL)?,
            "enable" => {
                next.enabled = match value {
                    "0" => false,
                    "1" => true,
                    _ => return Err(EINVAL),
                }
            }
            "polarity" => {
                next.inversed = match value {
                    "normal" => false,
                    "inversed" => true,
                    _ => return Err(EINVAL),
                };
                if c.enabled && next.inversed != c.inversed {
                    return Err(EBUSY);
                }
            }
            _ => return Err(ENOENT),
        }
        if next.period == 0 || next.duty > next.period {
            return Err(EINVAL);
        }
        *c = next;
        Ok(())
    }
}

impl PwmFs for FakePwmChip {
    fn is_dir(&self, path: &Path) -> bool {
        if path == self.chip {
            return true;
        }
        match self.parse(path) {
            Some((None, dir)) => dir
                .strip_prefix("pwm")
                .and_then(|n| n.parse::<u32>().ok())
                .is_some_and(|n| self.core.lock().expect("core").channels.contains_key(&n)),
            _ => false,
        }
    }

    fn exists(&self, path: &Path) -> bool {
        if self.is_dir(path) {
            return true;
        }
        match self.parse(path) {
            Some((None, a)) => matches!(a, "export" | "unexport" | "npwm"),
            Some((Some(n), a)) => {
                self.core.lock().expect("core").channels.contains_key(&n)
                    && matches!(a, "period" | "duty_cycle" | "enable" | "polarity")
            }
            None => false,
        }
    }

    fn read(&self, path: &Path) -> io::Result<String> {
        let core = self.core.lock().expect("core");
        match self.parse(path) {
            Some((None, "npwm")) => Ok(format!("{}\n", core.npwm)),
            Some((Some(n), attr)) => {
                let c = core
                    .channels
                    .get(&n)
                    .ok_or_else(|| err(nix::errno::Errno::ENOENT))?;
                Ok(match attr {
                    "period" => format!("{}\n", c.period),
                    "duty_cycle" => format!("{}\n", c.duty),
                    "enable" => format!("{}\n", u8::from(c.enabled)),
                    "polarity" => {
                        if c.inversed {
                            "inversed\n".into()
                        } else {
                            "normal\n".into()
                        }
                    }
                    _ => return Err(err(nix::errno::Errno::ENOENT)),
                })
            }
            _ => Err(err(nix::errno::Errno::ENOENT)),
        }
    }

    fn write(&self, path: &Path, text: &str) -> io::Result<()> {
        self.write_attr(path, text)
    }

    fn open_attr(&self, path: &Path) -> io::Result<Box<dyn PwmAttr>> {
        let core = self.core.lock().expect("core");
        match self.parse(path) {
            Some((Some(n), attr)) => match core.channels.get(&n) {
                None => Err(err(nix::errno::Errno::ENOENT)),
                Some(c) if c.writable_at.is_some_and(|t| Instant::now() < t) => {
                    Err(err(nix::errno::Errno::EACCES))
                }
                Some(_) => {
                    if !matches!(attr, "period" | "duty_cycle" | "enable" | "polarity") {
                        return Err(err(nix::errno::Errno::ENOENT));
                    }
                    Ok(Box::new(FakeAttr {
                        chip: self.clone(),
                        path: path.to_path_buf(),
                    }))
                }
            },
            _ => Err(err(nix::errno::Errno::ENOENT)),
        }
    }

    fn lock_exclusive(&self, _dir: &Path) -> io::Result<Option<Box<dyn fmt::Debug + Send>>> {
        let mut core = self.core.lock().expect("core");
        if core.locked {
            return Err(err(nix::errno::Errno::EWOULDBLOCK));
        }
        core.locked = true;
        Ok(Some(Box::new(Unlock(self.core.clone()))))
    }
}

/// Releases the fake lock on drop, like closing a flock'ed file.
struct Unlock(Arc<Mutex<Core>>);

impl fmt::Debug for Unlock {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Unlock")
    }
}

impl Drop for Unlock {
    fn drop(&mut self) {
        if let Ok(mut c) = self.0.lock() {
            c.locked = false;
        }
    }
}

#[derive(Debug)]
struct FakeAttr {
    chip: FakePwmChip,
    path: PathBuf,
}

impl PwmAttr for FakeAttr {
    fn write_u64(&self, value: u64) -> io::Result<()> {
        self.chip.write_attr(&self.path, &format!("{value}\n"))
    }
}
