//! The knob options `fly`, `serve` and `demo` share: `--set KEY=VALUE` on the chosen profile and
//! `--plant FILE.toml`, resolved by [`crate::knobs`] (one spelling, one set of checks).

use std::path::{Path, PathBuf};

use onboard::vehicle::VehicleParams;

use crate::knobs;
use crate::profile::Profile;

/// Profile overrides and the plant's own vehicle file.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct KnobArgs {
    /// Override one field of the profile, KEY=VALUE (repeatable, in order), e.g.
    /// --set mocap.latency_s=0.04 --set link.loss.burst_len=8 --set plant.mass_scale=1.3
    /// (the keys: docs/simulator.md, "Knobs").
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Vehicle file (TOML, `onboard::vehicle::VehicleParams`) for the plant only: the software keeps
    /// --vehicle (or the paper's vehicle). The profile's `plant.*` scales apply on top.
    #[arg(long, value_name = "FILE")]
    pub plant: Option<PathBuf>,
}

/// What the knob options resolve to.
#[derive(Debug, Clone)]
pub struct Knobs {
    /// The profile with every `--set` applied.
    pub profile: Profile,
    /// The vehicle the software believes in (`--vehicle`, else the paper's).
    pub vehicle: VehicleParams,
    /// The plant's own vehicle (`--plant`), if different.
    pub plant: Option<VehicleParams>,
}

impl KnobArgs {
    /// Resolves `profile` (a name or a file) with the overrides, and the vehicle files, checked
    /// against the profile (a vehicle file's `motor_time_constant_s` must agree with its motor lag).
    pub fn resolve(&self, profile: &str, vehicle: Option<&Path>) -> anyhow::Result<Knobs> {
        let profile = knobs::resolve(profile, &self.sets)?;
        let vehicle = match vehicle {
            Some(p) => knobs::load_vehicle_file(p, &profile)?,
            None => VehicleParams::paper(),
        };
        let plant = match &self.plant {
            Some(p) => Some(knobs::load_vehicle_file(p, &profile)?),
            None => None,
        };
        Ok(Knobs {
            profile,
            vehicle,
            plant,
        })
    }
}
