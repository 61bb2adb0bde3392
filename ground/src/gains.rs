//! Gains and limits of the ground side of the control law (9), paper section 4.2.
//!
//! Every `[f64; 2]` is the diagonal of a 2×2 gain matrix, ordered like the state it acts on:
//! `[z, ψ]` for subscripts 1–2 (x1, x2) and `[x, y]` for subscripts 3–4 (x3, x4).

use serde::Deserialize;

/// Gravity used by the paper [m/s²].
pub const PAPER_GRAVITY: f64 = 9.81;

/// Ground-side gains and limits. Deserialises with every missing field at its paper value, so a TOML
/// file can override single gains (`a41 = [2.5, 2.5]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundGains {
    /// A11: bound of the correction in v1 = [vz, vψ] [m/s, rad/s].
    pub a11: [f64; 2],
    /// A12: slope of tanh in v1 [1/s] (per unit of e1: [1/m·m/s / (m/s)] = 1/s times the bound).
    pub a12: [f64; 2],
    /// A21: bound of the correction in u1 = [ũ, τ̃ψ] [m/s², rad/s²].
    pub a21: [f64; 2],
    /// A22: slope of tanh in u1 [s/m, s/rad] (per unit of e2).
    pub a22: [f64; 2],
    /// K1: integral gain of β1 [1/s] (β̇1 = K1 e2; β1 in [m/s², rad/s²]).
    pub k1: [f64; 2],
    /// A31: bound of the correction in v3 = [vx, vy] [m/s].
    pub a31: [f64; 2],
    /// A32: slope of tanh in v3 [1/m] (per unit of e3).
    pub a32: [f64; 2],
    /// A41: bound of the correction in G v4 [m/s²].
    pub a41: [f64; 2],
    /// A42: slope of tanh in G v4 [s/m] (per unit of e4).
    pub a42: [f64; 2],
    /// K2: integral gain of β2 [1/s] (β̇2 = K2 e4; β2 in [m/s²]).
    pub k2: [f64; 2],
    /// Gravity g in G = (ũ − g)[...] [m/s²].
    pub gravity_mps2: f64,
    /// Implementation-only limit on |θd| and |φd| (paper section 2) \[rad\].
    pub tilt_limit_rad: f64,
    /// Upper bound on ũ [m/s²] (Remark 2: ũ = g would make G singular, i.e. command free fall).
    /// Must be below `gravity_mps2`; the default g − 2 keeps |ũ − g| ≥ 2 m/s².
    pub u_tilde_max: f64,
    /// Lower bound on ũ [m/s²] (ũ < 0 is upward acceleration; the thrust needed is m(g − ũ)/(CθCφ)).
    /// Default −2g: with the default PWM map (4 × 6.04 N) level flight can do about −29 m/s², so this
    /// leaves room for tilt.
    pub u_tilde_min: f64,
    /// Bound on the yaw acceleration command τ̃ψ sent to the vehicle [rad/s²] (> 0; default 6.28,
    /// the paper's A21ψ). Not in the paper: (9) bounds only the tanh term of u1ψ, while its v̇1 term
    /// (A11·A12·sech²·ė1, ≈ 4 1/s × the yaw-rate error) is unbounded. After a loss burst the
    /// vehicle returns with a yaw error and rate (it flew the last τ̃ψ open loop), the ground answered
    /// with up to ±15 rad/s² and the yaw loop rang at that amplitude; with the paper's vehicle
    /// (k = 0.016 m, J_z = 7.0e-3 kg m²) 15 rad/s² is ±1.6 N per rotor against 1.5 N of hover,
    /// so the mixer drove rotors to 0 %. Measured on `harsh` seeds 1–20 (docs/simulator.md,
    /// "Loss bursts"): time with a rotor at 0 % 1.34 → 0.49 s (paper-15) and 0.54 → 0.12 s
    /// (paper-18), MAE and AME unchanged; `ideal` and `lab` never reach it (bit-identical). The
    /// paper-18 perturbation δψ ≈ 3.3 rad/s² needs room: a bound of 3.14 crashed paper-18.
    pub tau_psi_max: f64,
    /// Where the desired-angle rates θ̇d, φ̇d (and the rate of ũ) come from; see [`DesiredRates`].
    pub desired_rates: DesiredRates,
}

/// How the ground obtains θ̇d, φ̇d. The chain rule through (9) needs the accelerations ẋ2, ẋ4, which
/// mocap does not measure; the candidates differ in what stands in for them (docs/paper-to-code.md,
/// "Desired-angle rates", compares them across the envelope).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "method", deny_unknown_fields)]
pub enum DesiredRates {
    /// The closed-loop model's accelerations, ẋ2 = u1 − β1 and ẋ4 = G v4 − β2: exact only when β has
    /// converged to δ and the attitude already follows x5d.
    Model,
    /// The pose filter's acceleration estimate in the chain rule (what the vehicle actually does).
    Measured,
    /// A filtered numeric derivative of θd, φd: (x − x_f)/τ with x_f following x at time constant
    /// `tau_s` \[s\] (a "dirty derivative"; no model at all, τ of lag).
    Differenced {
        /// Time constant of the derivative filter \[s\], > 0.
        tau_s: f64,
    },
}

impl Default for GroundGains {
    fn default() -> Self {
        Self::paper()
    }
}

impl GroundGains {
    /// The values of paper section 4.2 and the limits described on each field.
    // The paper prints 1.57 and 6.28 (not π/2 and 2π): keep its numbers exactly.
    #[allow(clippy::approx_constant)]
    pub fn paper() -> Self {
        GroundGains {
            a11: [1.0, 1.57],
            a12: [2.5, 2.55],
            a21: [1.96, 6.28],
            a22: [2.55, 0.64],
            k1: [15.0, 7.0],
            a31: [1.0, 1.0],
            a32: [3.2, 3.2],
            a41: [2.0, 2.0],
            a42: [1.9, 1.9],
            k2: [1.0, 1.0],
            gravity_mps2: PAPER_GRAVITY,
            tilt_limit_rad: protocol::TILT_LIMIT_RAD,
            u_tilde_max: PAPER_GRAVITY - 2.0,
            u_tilde_min: -2.0 * PAPER_GRAVITY,
            tau_psi_max: 6.28,
            desired_rates: DesiredRates::Model,
        }
    }

    /// Parses a TOML table of overrides (missing keys keep paper values) and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, String> {
        let g: GroundGains =
            toml::from_str(text).map_err(|e| format!("invalid ground gains TOML: {e}"))?;
        g.validate()?;
        Ok(g)
    }

    /// Checks signs and limits: all A and K strictly positive and finite, u_tilde_min < u_tilde_max < g,
    /// 0 < tilt limit < π/2.
    pub fn validate(&self) -> Result<(), String> {
        let named = [
            ("a11", self.a11),
            ("a12", self.a12),
            ("a21", self.a21),
            ("a22", self.a22),
            ("k1", self.k1),
            ("a31", self.a31),
            ("a32", self.a32),
            ("a41", self.a41),
            ("a42", self.a42),
            ("k2", self.k2),
        ];
        for (name, v) in named {
            if !v.iter().all(|x| x.is_finite() && *x > 0.0) {
                return Err(format!("gain {name} = {v:?} must be positive and finite"));
            }
        }
        if !(self.gravity_mps2.is_finite() && self.gravity_mps2 > 0.0) {
            return Err(format!(
                "gravity_mps2 = {} must be positive",
                self.gravity_mps2
            ));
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
                "need u_tilde_min ({}) < u_tilde_max ({}) < gravity ({}) [m/s²] (Remark 2)",
                self.u_tilde_min, self.u_tilde_max, self.gravity_mps2
            ));
        }
        if !(self.tau_psi_max.is_finite() && self.tau_psi_max > 0.0) {
            return Err(format!(
                "tau_psi_max = {} [rad/s²] must be positive and finite",
                self.tau_psi_max
            ));
        }
        if let DesiredRates::Differenced { tau_s } = self.desired_rates
            && !(tau_s > 0.0 && tau_s <= 1.0)
        {
            return Err(format!("desired_rates.tau_s = {tau_s} must be in (0, 1] s"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::approx_constant)]
    fn paper_values_and_validation() {
        let g = GroundGains::paper();
        assert_eq!(g.a21, [1.96, 6.28]);
        assert_eq!(g.k1, [15.0, 7.0]);
        assert!(g.validate().is_ok());
        assert!(g.u_tilde_max < g.gravity_mps2);
    }

    #[test]
    fn toml_overrides_single_gain() {
        let g = GroundGains::from_toml_str("a41 = [2.5, 3.0]\n").expect("valid");
        assert_eq!(g.a41, [2.5, 3.0]);
        assert_eq!(g.a42, GroundGains::paper().a42);
        assert!(GroundGains::from_toml_str("u_tilde_max = 9.81\n").is_err());
        assert!(GroundGains::from_toml_str("k2 = [0.0, 1.0]\n").is_err());
        assert!(GroundGains::from_toml_str("kk = 1\n").is_err());
        assert_eq!(
            GroundGains::from_toml_str("tau_psi_max = 8.0\n")
                .expect("valid")
                .tau_psi_max,
            8.0
        );
        assert!(GroundGains::from_toml_str("tau_psi_max = 0.0\n").is_err());
    }
}
