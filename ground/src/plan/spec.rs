//! The waypoint part of a scenario file: `[[waypoint]]` entries and the `[plan]` limits.
//!
//! ```toml
//! [plan]
//! max_speed_mps = 0.8      # time allocation: speed limit along the path [m/s]
//! [[waypoint]]
//! pos = [0.0, 0.0, 0.0]    # NED [m]: z is down, 1 m up is z = -1
//! [[waypoint]]
//! pos = [0.0, 0.0, -1.0]
//! t = 4.0                  # optional: reach it at this mission time [s]
//! [[waypoint]]
//! pos = [1.0, 0.5, -1.0]
//! yaw_deg = 90.0           # optional: heading here [deg]
//! max_speed_mps = 0.4      # optional: speed limit on the leg that ends here [m/s]
//! ```

use serde::Deserialize;

/// One waypoint as written in the file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaypointSpec {
    /// Position x, y, z \[m\], NED (z down; the floor is z = 0, so airborne points have z < 0).
    pub pos: [f64; 3],
    /// Heading ψ here [deg] (not wrapped: 350 then 370 turns 20° on). Absent: free at an interior
    /// waypoint (the minimum-snap yaw passes wherever is smoothest), 0 at the first, and at the last
    /// the last heading given.
    #[serde(default)]
    pub yaw_deg: Option<f64>,
    /// Mission time at which to be here \[s\] (t = 0 is the arm acknowledgement). Absent: allocated
    /// under the limits. The first waypoint defaults to t = 0.
    #[serde(default)]
    pub t: Option<f64>,
    /// Speed limit on the leg that ends at this waypoint [m/s] (tighter than `plan.max_speed_mps`).
    #[serde(default)]
    pub max_speed_mps: Option<f64>,
    /// Come to rest here (velocity, acceleration, jerk, snap and the yaw rate zero) instead of
    /// flying through: e.g. after a vertical take-off, so that the path does not start sideways near
    /// the floor. The first and the last waypoint are always stops.
    #[serde(default)]
    pub stop: bool,
}

/// `[plan]`: the limits the time allocation respects, and the hold after the last waypoint.
///
/// The defaults are for a small quadrotor indoors (about PX4's "slow" mission settings): 1 m/s,
/// 2 m/s², 30° (half the law's ±60°, leaving the feedback room) and 90°/s of yaw.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanLimits {
    /// Peak speed ‖v‖ on a leg whose time is allocated [m/s].
    pub max_speed_mps: f64,
    /// Peak acceleration ‖a‖ on a leg whose time is allocated [m/s²].
    pub max_accel_mps2: f64,
    /// Peak tilt of the thrust from vertical, `atan(‖a_xy‖ / (g − a_z))`, on a leg whose time is
    /// allocated [deg]; must stay below the law's limit (60°).
    pub max_tilt_deg: f64,
    /// Peak yaw rate on a leg whose time is allocated [deg/s].
    pub max_yaw_rate_dps: f64,
    /// Time to hold the last waypoint before the mission ends and the ground lands [s].
    pub hold_s: f64,
}

impl Default for PlanLimits {
    fn default() -> Self {
        PlanLimits {
            max_speed_mps: 1.0,
            max_accel_mps2: 2.0,
            max_tilt_deg: 30.0,
            max_yaw_rate_dps: 90.0,
            hold_s: 2.0,
        }
    }
}

impl PlanLimits {
    /// All limits positive and finite, the tilt below the law's limit, the hold ≥ 0.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("plan.max_speed_mps", self.max_speed_mps),
            ("plan.max_accel_mps2", self.max_accel_mps2),
            ("plan.max_tilt_deg", self.max_tilt_deg),
            ("plan.max_yaw_rate_dps", self.max_yaw_rate_dps),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v} must be positive and finite"));
            }
        }
        let law = protocol::TILT_LIMIT_RAD.to_degrees();
        if self.max_tilt_deg >= law {
            return Err(format!(
                "plan.max_tilt_deg = {} must be below the law's tilt limit of {law:.0}° \
                 (protocol::TILT_LIMIT_RAD)",
                self.max_tilt_deg
            ));
        }
        if !(self.hold_s.is_finite() && self.hold_s >= 0.0) {
            return Err(format!("plan.hold_s = {} must be ≥ 0", self.hold_s));
        }
        Ok(())
    }
}

/// Checks the waypoints on their own: at least two, finite, above the floor, times increasing.
pub fn validate_waypoints(w: &[WaypointSpec]) -> Result<(), String> {
    if w.len() < 2 {
        return Err(format!(
            "a plan needs at least two [[waypoint]] entries, got {}",
            w.len()
        ));
    }
    // The first waypoint is at t = 0 unless it says otherwise.
    let mut last_t: Option<(usize, f64)> = if w[0].t.is_none() {
        Some((0, 0.0))
    } else {
        None
    };
    for (i, p) in w.iter().enumerate() {
        if let Some(k) = p.pos.iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "waypoint {i}: pos[{k}] = {} is not finite",
                p.pos[k]
            ));
        }
        if p.pos[2] > 0.0 {
            return Err(format!(
                "waypoint {i}: z = {} m is below the floor (NED: z is down, 1 m up is z = -1)",
                p.pos[2]
            ));
        }
        if let Some(y) = p.yaw_deg
            && !y.is_finite()
        {
            return Err(format!("waypoint {i}: yaw_deg = {y} is not finite"));
        }
        if let Some(v) = p.max_speed_mps {
            if i == 0 {
                return Err(
                    "waypoint 0: max_speed_mps limits the leg that ends at a waypoint; \
                            the first has none"
                        .into(),
                );
            }
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "waypoint {i}: max_speed_mps = {v} must be positive"
                ));
            }
        }
        if let Some(t) = p.t {
            if !(t.is_finite() && t >= 0.0) {
                return Err(format!("waypoint {i}: t = {t} s must be ≥ 0"));
            }
            if let Some((j, tj)) = last_t
                && t <= tj
            {
                return Err(format!(
                    "waypoint {i}: t = {t} s is not after waypoint {j}'s t = {tj} s"
                ));
            }
            last_t = Some((i, t));
        }
    }
    Ok(())
}
