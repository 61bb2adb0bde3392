//! Both halves of the PID cascade's gains, as the gains file (`tuning/pid-gains.toml`) holds them:
//! `[ground]` (ground::pid::PidGroundGains) and `[air]` (onboard::pid::PidAirGains); missing keys
//! keep the built-in tuned values. `sim-link fly/sweep --pid-gains FILE` and the tuning example
//! (`examples/tune_pid.rs`) use it; the daemons read the same tables as `[pid]` of their configs.

use std::path::Path;

use anyhow::Context;
use ground::pid::PidGroundGains;
use onboard::pid::PidAirGains;
use serde::{Deserialize, Serialize};

/// The tuned gains file, as shipped.
pub const TUNED_TOML: &str = include_str!("../../tuning/pid-gains.toml");

/// Ground and air PID gains.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PidGains {
    /// Position and velocity loops, yaw.
    pub ground: PidGroundGains,
    /// Attitude and rate loops.
    pub air: PidAirGains,
}

impl PidGains {
    /// The built-in tuned values.
    pub fn tuned() -> Self {
        PidGains {
            ground: PidGroundGains::tuned(),
            air: PidAirGains::tuned(),
        }
    }

    /// Parses and validates a gains file's text.
    pub fn from_toml_str(text: &str) -> anyhow::Result<Self> {
        let g: PidGains = toml::from_str(text).context("invalid PID gains file")?;
        g.ground.validate().map_err(anyhow::Error::msg)?;
        g.air.validate().map_err(anyhow::Error::msg)?;
        if g.ground.tilt_limit_rad > protocol::TILT_LIMIT_RAD {
            anyhow::bail!("ground.tilt_limit_rad above the vehicle's π/3");
        }
        Ok(g)
    }

    /// Reads a gains file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read PID gains file {}", path.display()))?;
        Self::from_toml_str(&text).with_context(|| format!("in {}", path.display()))
    }

    /// As a gains file.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}
