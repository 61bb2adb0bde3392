//! Gains and limits of the vehicle half of the PID cascade; each `[f64; 2]` is ordered [θ, φ] like
//! the backstepping air gains.
//!
//! PX4's MC_PITCH_P / MC_PITCHRATE_{P,I,D} act on body rates and output a normalised torque; here
//! the loop acts on Euler-angle rates (what the estimator gives the backstepping law too; equal to the
//! body rates at small angles) and outputs an angular acceleration τ̃ [rad/s²], turned into a torque
//! by (14) τ = Jτ̃, so the gains are in physical units and independent of the inertia.

use serde::{Deserialize, Serialize};

/// Air-side PID gains. Deserialises with every missing field at its tuned value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PidAirGains {
    /// Attitude P: rate setpoint per radian of angle error [1/s] (MC_PITCH_P, MC_ROLL_P).
    pub att_p: [f64; 2],
    /// Rate P: angular acceleration per rad/s of rate error [1/s].
    pub rate_p: [f64; 2],
    /// Rate I: angular acceleration per radian of integrated rate error [1/s²].
    pub rate_i: [f64; 2],
    /// Rate D on the measured rate: angular acceleration per rad/s² of measured angular
    /// acceleration \[1\] (dimensionless), PX4's D on the estimate.
    pub rate_d: [f64; 2],
    /// Cut-off of the first-order low-pass on the differentiated rate \[Hz\] (PX4 IMU_DGYRO_CUTOFF).
    pub rate_d_cutoff_hz: f64,
    /// Bound of the rate integrator [rad/s²] (MC_*R_INT_LIM, in acceleration).
    pub rate_i_limit: [f64; 2],
    /// Bound of the rate setpoint [rad/s] (MC_PITCHRATE_MAX, MC_ROLLRATE_MAX).
    pub rate_max: [f64; 2],
    /// Weight of the frame's θ̇d, φ̇d added to the rate setpoint \[1\] (0: PX4's plain P).
    pub rate_ff: f64,
    /// Bound of the output τ̃θ, τ̃φ [rad/s²] (the mixer saturates beyond what the rotors give anyway;
    /// this keeps the integrator's and D's share finite).
    pub acc_max: [f64; 2],
}

impl Default for PidAirGains {
    fn default() -> Self {
        Self::tuned()
    }
}

impl PidAirGains {
    /// The result of the tuning procedure of docs/baseline.md (same numbers as
    /// `tuning/pid-gains.toml`, `[air]`).
    pub fn tuned() -> Self {
        PidAirGains {
            att_p: [12.8, 12.8],
            rate_p: [45.0, 45.0],
            rate_i: [76.8, 76.8],
            rate_d: [0.1, 0.1],
            rate_d_cutoff_hz: 30.0,
            rate_i_limit: [20.0, 20.0],
            rate_max: [3.84, 3.84],
            rate_ff: 1.0,
            acc_max: [200.0, 200.0],
        }
    }

    /// Parses a TOML table of overrides and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, String> {
        let g: PidAirGains =
            toml::from_str(text).map_err(|e| format!("invalid PID air gains TOML: {e}"))?;
        g.validate()?;
        Ok(g)
    }

    /// P gains and limits strictly positive, I, D, feed-forward non-negative, all finite.
    pub fn validate(&self) -> Result<(), String> {
        let positive: [(&str, &[f64]); 6] = [
            ("att_p", &self.att_p),
            ("rate_p", &self.rate_p),
            ("rate_i_limit", &self.rate_i_limit),
            ("rate_max", &self.rate_max),
            ("acc_max", &self.acc_max),
            ("rate_d_cutoff_hz", &[self.rate_d_cutoff_hz]),
        ];
        for (name, v) in positive {
            if !v.iter().all(|x| x.is_finite() && *x > 0.0) {
                return Err(format!(
                    "PID gain {name} = {v:?} must be positive and finite"
                ));
            }
        }
        let non_negative: [(&str, &[f64]); 3] = [
            ("rate_i", &self.rate_i),
            ("rate_d", &self.rate_d),
            ("rate_ff", &[self.rate_ff]),
        ];
        for (name, v) in non_negative {
            if !v.iter().all(|x| x.is_finite() && *x >= 0.0) {
                return Err(format!("PID gain {name} = {v:?} must be finite and ≥ 0"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tuned_values_validate_and_overrides_apply() {
        assert!(PidAirGains::tuned().validate().is_ok());
        let g = PidAirGains::from_toml_str("rate_p = [20.0, 25.0]\n").expect("valid");
        assert_eq!(g.rate_p, [20.0, 25.0]);
        assert_eq!(g.att_p, PidAirGains::tuned().att_p);
        assert!(PidAirGains::from_toml_str("att_p = [0.0, 1.0]\n").is_err());
        assert!(PidAirGains::from_toml_str("rate_d = [-0.1, 0.0]\n").is_err());
        assert!(PidAirGains::from_toml_str("k = 1\n").is_err());
    }
}
