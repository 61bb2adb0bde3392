//! Waypoint plans: a list of waypoints becomes a minimum-snap trajectory h(t) that law (9) can follow.
//!
//! - [`spec`]: the file format (`[[waypoint]]`, `[plan]`);
//! - [`minsnap`]: the minimum-snap solve for given segment durations (C⁴ at every joint);
//! - [`allocate`]: segment durations under the speed, acceleration, tilt and yaw-rate limits;
//! - [`check`]: the feasibility check against the law's tilt limit and the vehicle's thrust range,
//!   with the PWM headroom;
//! - [`poly`]: the piecewise polynomial the reference evaluates.
//!
//! docs/planner.md has the formulation, the checks and the file format.

pub mod allocate;
pub mod check;
pub mod jet;
pub mod minsnap;
pub mod poly;
pub mod preflight;
pub mod spec;

use std::sync::Arc;

use crate::trajectory::{RefSample, Reference};
use crate::waveform::Signal;
use poly::PiecewisePoly;
pub use spec::{PlanLimits, WaypointSpec};

/// A planned trajectory through the waypoints.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    waypoints: Vec<WaypointSpec>,
    limits: PlanLimits,
    /// Whether each segment's duration was fixed by the waypoints' `t` (not allocated).
    fixed: Vec<bool>,
    /// x, y, z \[m\] and ψ \[rad\].
    axes: [Arc<PiecewisePoly>; 4],
}

/// Why a plan could not be made or is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The waypoints or limits are malformed.
    #[error("{0}")]
    Invalid(String),
    /// The plan needs more than the law or the vehicle can give (names the segment and the limit).
    #[error("plan refused: {0}")]
    Infeasible(String),
}

impl Plan {
    /// Plans through `waypoints` under `limits` (validated here).
    pub fn new(waypoints: Vec<WaypointSpec>, limits: PlanLimits) -> Result<Plan, PlanError> {
        limits.validate().map_err(PlanError::Invalid)?;
        spec::validate_waypoints(&waypoints).map_err(PlanError::Invalid)?;
        allocate::plan(waypoints, limits)
    }

    /// The waypoints as given.
    pub fn waypoints(&self) -> &[WaypointSpec] {
        &self.waypoints
    }

    /// The limits the allocation respected.
    pub fn limits(&self) -> &PlanLimits {
        &self.limits
    }

    /// Knot times t₀ … tₙ \[s\]: waypoint i is reached at `times()[i]`.
    pub fn times(&self) -> &[f64] {
        self.axes[0].knots()
    }

    /// Number of segments (legs).
    pub fn segments(&self) -> usize {
        self.axes[0].segments()
    }

    /// Whether segment `i`'s duration was fixed by waypoint times rather than allocated.
    pub fn is_fixed(&self, i: usize) -> bool {
        self.fixed[i]
    }

    /// Arrival at the last waypoint \[s\].
    pub fn end_time(&self) -> f64 {
        *self.times().last().unwrap_or(&0.0)
    }

    /// Mission length: the last arrival plus `plan.hold_s` \[s\].
    pub fn duration_s(&self) -> f64 {
        self.end_time() + self.limits.hold_s
    }

    /// The x, y, z and ψ polynomials.
    pub fn axes(&self) -> &[Arc<PiecewisePoly>; 4] {
        &self.axes
    }

    /// h(t) and its derivatives.
    pub fn sample(&self, t: f64) -> RefSample {
        RefSample {
            x: self.axes[0].eval(t),
            y: self.axes[1].eval(t),
            z: self.axes[2].eval(t),
            psi: self.axes[3].eval(t),
        }
    }

    /// The plan as a scenario reference (the four signals share the polynomials).
    pub fn reference(&self) -> Reference {
        let [x, y, z, psi] = self.axes.clone().map(Signal::Poly);
        Reference { x, y, z, psi }
    }

    /// "segment 2 (waypoint 2 → 3, t = 4.10–5.90 s)".
    pub fn describe_segment(&self, i: usize) -> String {
        let t = self.times();
        format!(
            "segment {i} (waypoint {i} → {}, t = {:.2}–{:.2} s{})",
            i + 1,
            t[i],
            t[i + 1],
            if self.fixed[i] {
                ", time fixed by the waypoints' t"
            } else {
                ""
            }
        )
    }
}

#[cfg(test)]
mod tests;
