//! Gains and limits of the ground half of the PID cascade. Axes are ordered `[x, y, z]` (NED, z down).
//!
//! Names follow PX4's `mc_pos_control` (MPC_XY_P, MPC_XY_VEL_P_ACC, MPC_XY_VEL_I_ACC,
//! MPC_XY_VEL_D_ACC, MPC_Z_*): the velocity loop's output is an acceleration [m/s²], as in PX4 since
//! v1.12. The defaults are [`PidGroundGains::tuned`], produced by the procedure of docs/baseline.md
//! and stored in `tuning/pid-gains.toml` (a sim-link test checks that the two agree).

use serde::{Deserialize, Serialize};

use crate::gains::PAPER_GRAVITY;

/// Ground-side PID gains. Deserialises with every missing field at its tuned value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PidGroundGains {
    /// Position P: velocity setpoint per metre of position error [1/s], `[x, y, z]`.
    pub pos_p: [f64; 3],
    /// Velocity P: acceleration per m/s of velocity error [1/s], `[x, y, z]`.
    pub vel_p: [f64; 3],
    /// Velocity I: acceleration per metre of integrated velocity error [1/s²], `[x, y, z]`.
    pub vel_i: [f64; 3],
    /// Velocity D on the measured velocity: acceleration per m/s² of measured acceleration \[1\]
    /// (dimensionless: [m/s²]/[m/s²]), `[x, y, z]`; PX4 differentiates the estimate, not the error.
    pub vel_d: [f64; 3],
    /// Cut-off of the first-order low-pass on the D term's differentiated velocity \[Hz\].
    pub vel_d_cutoff_hz: f64,
    /// Bound of each velocity integrator [m/s²], `[x, y, z]` (PX4 limits its integrator too).
    pub vel_i_limit: [f64; 3],
    /// Horizontal speed limit of the velocity setpoint [m/s] (MPC_XY_VEL_MAX).
    pub vel_max_xy: f64,
    /// Vertical speed limit of the velocity setpoint [m/s] (MPC_Z_VEL_MAX_UP/DN, one value).
    pub vel_max_z: f64,
    /// Weight of the reference's acceleration feed-forward \[1\] (1: full, 0: none).
    pub acc_ff: f64,
    /// Weight of the tilt-rate feed-forward in the frame's θ̇d, φ̇d fields \[1\]: 1 sends the rates
    /// of the tilt that the reference's jerk alone would require (the feedback part's rate is not
    /// sent), 0 sends zero rates (PX4 itself sends no tilt rate to its attitude loop).
    pub tilt_rate_ff: f64,
    /// Yaw P: yaw-rate setpoint per radian of yaw error [1/s] (MC_YAW_P).
    pub yaw_p: f64,
    /// Yaw-rate P: yaw acceleration per rad/s of yaw-rate error [1/s].
    pub yaw_rate_p: f64,
    /// Yaw-rate I: yaw acceleration per radian of integrated yaw-rate error [1/s²].
    pub yaw_rate_i: f64,
    /// Bound of the yaw-rate integrator [rad/s²].
    pub yaw_rate_i_limit: f64,
    /// Bound of τ̃ψ [rad/s²] (the paper's A21ψ bound of the yaw correction, 6.28, plus feed-forward
    /// room).
    pub yaw_acc_max: f64,
    /// Gravity \[m/s²\] used in the tilt map, as in the backstepping law.
    pub gravity_mps2: f64,
    /// Limit on |θd| and |φd| \[rad\] (MPC_TILTMAX_AIR; the paper's ±π/3).
    pub tilt_limit_rad: f64,
    /// Upper bound on ũ [m/s²] (downward acceleration; < g so that some thrust remains).
    pub u_tilde_max: f64,
    /// Lower bound on ũ [m/s²] (upward acceleration).
    pub u_tilde_min: f64,
}

impl Default for PidGroundGains {
    fn default() -> Self {
        Self::tuned()
    }
}

impl PidGroundGains {
    /// The result of the tuning procedure of docs/baseline.md (same numbers as
    /// `tuning/pid-gains.toml`, `[ground]`).
    pub fn tuned() -> Self {
        PidGroundGains {
            pos_p: [5.76, 5.76, 8.19],
            vel_p: [6.4, 6.4, 9.6],
            vel_i: [10.2, 10.2, 12.8],
            vel_d: [0.05, 0.05, 0.0],
            vel_d_cutoff_hz: 5.0,
            vel_i_limit: [4.0, 4.0, 6.0],
            vel_max_xy: 12.0,
            vel_max_z: 3.0,
            acc_ff: 1.0,
            tilt_rate_ff: 1.0,
            yaw_p: 11.2,
            yaw_rate_p: 7.5,
            yaw_rate_i: 6.4,
            yaw_rate_i_limit: 6.0,
            yaw_acc_max: 12.0,
            gravity_mps2: PAPER_GRAVITY,
            tilt_limit_rad: protocol::TILT_LIMIT_RAD,
            u_tilde_max: PAPER_GRAVITY - 2.0,
            u_tilde_min: -2.0 * PAPER_GRAVITY,
        }
    }

    /// Parses a TOML table of overrides (missing keys keep the tuned values) and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, String> {
        let g: PidGroundGains =
            toml::from_str(text).map_err(|e| format!("invalid PID ground gains TOML: {e}"))?;
        g.validate()?;
        Ok(g)
    }

    /// P gains and limits strictly positive, I, D and feed-forward weights non-negative, all
    /// finite; u_tilde_min < u_tilde_max < g; 0 < tilt limit < π/2.
    pub fn validate(&self) -> Result<(), String> {
        let positive: [(&str, &[f64]); 9] = [
            ("pos_p", &self.pos_p),
            ("vel_p", &self.vel_p),
            ("vel_i_limit", &self.vel_i_limit),
            ("vel_d_cutoff_hz", &[self.vel_d_cutoff_hz]),
            ("vel_max", &[self.vel_max_xy, self.vel_max_z]),
            ("yaw_p", &[self.yaw_p]),
            ("yaw_rate_p", &[self.yaw_rate_p]),
            ("yaw limits", &[self.yaw_rate_i_limit, self.yaw_acc_max]),
            ("gravity_mps2", &[self.gravity_mps2]),
        ];
        for (name, v) in positive {
            if !v.iter().all(|x| x.is_finite() && *x > 0.0) {
                return Err(format!(
                    "PID gain {name} = {v:?} must be positive and finite"
                ));
            }
        }
        let non_negative: [(&str, &[f64]); 4] = [
            ("vel_i", &self.vel_i),
            ("vel_d", &self.vel_d),
            ("acc_ff, tilt_rate_ff", &[self.acc_ff, self.tilt_rate_ff]),
            ("yaw_rate_i", &[self.yaw_rate_i]),
        ];
        for (name, v) in non_negative {
            if !v.iter().all(|x| x.is_finite() && *x >= 0.0) {
                return Err(format!("PID gain {name} = {v:?} must be finite and ≥ 0"));
            }
        }
        if !(self.tilt_limit_rad > 0.0 && self.tilt_limit_rad < core::f64::consts::FRAC_PI_2) {
            return Err(format!(
                "tilt_limit_rad = {} must be in (0, π/2)",
                self.tilt_limit_rad
            ));
        }
        if !(self.u_tilde_min.is_finite()
            && self.u_tilde_min < self.u_tilde_max
            && self.u_tilde_max < self.gravity_mps2)
        {
            return Err(format!(
                "need u_tilde_min ({}) < u_tilde_max ({}) < gravity ({}) [m/s²]",
                self.u_tilde_min, self.u_tilde_max, self.gravity_mps2
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tuned_values_validate_and_overrides_apply() {
        assert!(PidGroundGains::tuned().validate().is_ok());
        let g = PidGroundGains::from_toml_str("vel_p = [3.0, 3.0, 5.0]\n").expect("valid");
        assert_eq!(g.vel_p, [3.0, 3.0, 5.0]);
        assert_eq!(g.pos_p, PidGroundGains::tuned().pos_p);
        assert!(PidGroundGains::from_toml_str("pos_p = [0.0, 1.0, 1.0]\n").is_err());
        assert!(PidGroundGains::from_toml_str("vel_i = [-1.0, 1.0, 1.0]\n").is_err());
        assert!(PidGroundGains::from_toml_str("u_tilde_max = 9.81\n").is_err());
        assert!(PidGroundGains::from_toml_str("kp = 1\n").is_err());
    }
}
