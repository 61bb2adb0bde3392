//! `--controller` and `--pid-gains`, shared by `fly` and `sweep` (docs/baseline.md).

use std::path::PathBuf;

use common::controller_kind::ControllerKind;

use crate::lockstep::FlightConfig;
use crate::pid_gains::PidGains;

/// Which law both nodes fly.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ControllerArgs {
    /// Control law of both nodes: backstepping (the paper's) or pid (the PX4-style baseline).
    #[arg(long, value_name = "KIND", default_value = "backstepping")]
    pub controller: ControllerKind,
    /// PID gains file (`[ground]`, `[air]`; missing keys keep the tuned values of
    /// tuning/pid-gains.toml). Only with `--controller pid`.
    #[arg(long, value_name = "FILE")]
    pub pid_gains: Option<PathBuf>,
}

impl ControllerArgs {
    /// The controller and the gains it flies with; a gains file without `--controller pid` is a
    /// usage error (it would be silently ignored).
    pub fn resolve(&self) -> anyhow::Result<(ControllerKind, PidGains)> {
        let gains = match &self.pid_gains {
            Some(p) if self.controller != ControllerKind::Pid => {
                anyhow::bail!(
                    "--pid-gains {} needs --controller pid (the backstepping law has its own gains)",
                    p.display()
                )
            }
            Some(p) => PidGains::load(p)?,
            None => PidGains::tuned(),
        };
        Ok((self.controller, gains))
    }

    /// `cfg` flown with this controller.
    pub fn apply(&self, cfg: FlightConfig) -> anyhow::Result<FlightConfig> {
        let (kind, gains) = self.resolve()?;
        Ok(cfg.with_controller(kind, gains))
    }
}
