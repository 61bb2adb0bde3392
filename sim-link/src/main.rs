//! `sim-link` command line: one subcommand per module in `cli/`.
//!
//! Each subcommand owns its clap `Args` struct and a `run(args) -> anyhow::Result<()>`;
//! this file only parses and dispatches, so adding a subcommand is one enum variant
//! and one match arm.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use sim_link::cli;

#[derive(Parser, Debug)]
#[command(
    name = "sim-link",
    version,
    about = "Simulated quadrotor: plant, sensors, link, runners"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Fly a scenario in the lockstep simulator (simulated time, deterministic).
    Fly(cli::fly::Args),
    /// Fly the real daemons over pseudo-terminals: starts sim-link, onboard and ground, writes the report.
    Demo(cli::demo::Args),
    /// Run the simulated vehicle in real time for daemons started by hand.
    Serve(cli::serve::Args),
    /// Monte Carlo and grid studies in the lockstep: seeds × scenarios × profiles × knob values, in parallel.
    Sweep(cli::sweep::Args),
    /// Plan a waypoint scenario: timing, peak speed/acceleration/tilt, feasibility, plan.png.
    Plan(cli::plan::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Fly(args) => cli::fly::run(args),
        Command::Demo(args) => cli::demo::run(args),
        Command::Serve(args) => cli::serve::run(args),
        Command::Sweep(args) => cli::sweep::run(args),
        Command::Plan(args) => cli::plan::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("sim-link: error: {err:#}");
            // A waypoint file that cannot be planned or whose plan is refused is a configuration
            // error, as in the ground daemon (docs/planner.md).
            let plan = err.chain().any(|e| {
                e.downcast_ref::<ground::scenario::ScenarioError>()
                    .is_some_and(ground::scenario::ScenarioError::is_plan)
            });
            if plan {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
