//! `sim-link fly`: run one scenario in the lockstep simulator and report its metrics.

use std::path::PathBuf;

use anyhow::bail;

/// Arguments of `sim-link fly`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Scenario name ("paper-15", "paper-18", "hover") or a path to a scenario TOML file.
    #[arg(long, default_value = "paper-15")]
    pub scenario: String,
    /// Realism profile: ideal, lab or harsh.
    #[arg(long, default_value = "ideal")]
    pub profile: String,
    /// Seed for every random source (sensor noise, frame loss, bit errors).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory for samples.csv and the PNG figures (created if missing).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print exactly one JSON object with the metrics on stdout, nothing else.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    bail!(
        "fly: the lockstep runner is not wired up yet (scenario {:?}, profile {:?})",
        args.scenario,
        args.profile
    )
}
