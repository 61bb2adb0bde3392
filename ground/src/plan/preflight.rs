//! The check every runner does before it flies a waypoint scenario: load the vehicle file, check the
//! plan against it and the law's gains, and say in one line what the plan asks for.

use std::path::Path;

use onboard::vehicle::VehicleParams;

use super::check::{FlightLimits, PlanReport};
use crate::gains::GroundGains;
use crate::scenario::{Scenario, ScenarioError};

/// Why the pre-flight check failed.
#[derive(Debug, thiserror::Error)]
pub enum PreflightError {
    /// The vehicle file could not be read or is invalid.
    #[error("vehicle file '{path}': {message}")]
    Vehicle {
        /// The path.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// The plan is refused.
    #[error(transparent)]
    Plan(#[from] ScenarioError),
}

/// Reads a vehicle TOML (onboard's `VehicleParams`; `None`: the paper's vehicle).
pub fn load_vehicle(path: Option<&Path>) -> Result<VehicleParams, PreflightError> {
    let Some(p) = path else {
        return Ok(VehicleParams::paper());
    };
    let err = |message: String| PreflightError::Vehicle {
        path: p.display().to_string(),
        message,
    };
    let text = std::fs::read_to_string(p).map_err(|e| err(e.to_string()))?;
    VehicleParams::from_toml_str(&text).map_err(err)
}

/// Checks `scenario`'s plan (if it has one) with `gains` and `vehicle`; the report on success.
pub fn preflight(
    scenario: &Scenario,
    gains: &GroundGains,
    vehicle: &VehicleParams,
) -> Result<Option<PlanReport>, ScenarioError> {
    scenario.check_flight(&FlightLimits::new(gains, vehicle))
}

/// One line for a log: legs, duration and the peaks the plan asks for.
pub fn summary_line(scenario: &Scenario, r: &PlanReport) -> String {
    let o = &r.overall;
    let legs = r.legs.len();
    let duty = if r.collective_range_n.is_some() {
        format!(
            ", PWM {:.0}–{:.0} % (headroom {:.0} %-points{})",
            100.0 * o.duty_min().value,
            100.0 * o.duty_max.value,
            r.pwm_headroom_pct(),
            if r.pwm_saturated { ", SATURATED" } else { "" }
        )
    } else {
        String::new()
    };
    format!(
        "plan {}: {} waypoints, {legs} legs, {:.1} s; peak speed {:.2} m/s, acceleration {:.2} m/s², \
         tilt {:.1}° (θd/φd {:.1}°){duty}",
        scenario.name,
        legs + 1,
        scenario.duration_s,
        o.speed.value,
        o.accel.value,
        o.tilt.value.to_degrees(),
        o.angle.value.to_degrees(),
    )
}
