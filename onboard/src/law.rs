//! Air side of the control law (9): the last two lines, giving the pitch and roll inputs u2.
//!
//! ```text
//! e5 = x5d − x5      v5 = ẋ5d + A51 tanh(A52 e5)      e6 = v5 − x6
//! v̇5 = ẍ5d + A51 A52 sech²(A52 e5) (ẋ5d − x6)        (ė5 = ẋ5d − x6 is measured: exact)
//! u2 = [τ̃θ τ̃φ] = v̇5 + A61 tanh(A62 e6) + β3        β̇3 = K3 e6
//! ```
//! with x5 = [θ φ] and x6 = [θ̇ φ̇] (Euler angles and Euler-angle rates).
//!
//! One addition: β̇3 = K3 sat(e6) with |sat(e6)| ≤ `beta3_error_limit` (anti-windup, see the field).

use serde::Deserialize;

/// Air-side gains (paper section 4.2) plus one anti-windup limit; each `[f64; 2]` is a diagonal
/// ordered [θ, φ].
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AirGains {
    /// A51: bound of the correction in v5 [rad/s].
    pub a51: [f64; 2],
    /// A52: slope of tanh in v5 [1/rad] (per unit of e5).
    pub a52: [f64; 2],
    /// A61: bound of the correction in u2 [rad/s²].
    pub a61: [f64; 2],
    /// A62: slope of tanh in u2 [s/rad] (per unit of e6).
    pub a62: [f64; 2],
    /// K3: integral gain of β3 [1/s] (β̇3 = K3 e6; β3 in [rad/s²]).
    pub k3: [f64; 2],
    /// Anti-windup, not in the paper: e6 is limited to ±this before it is integrated into β3
    /// [rad/s]. In normal flight |e6| stays well below it (the `ideal` and `lab` flights are
    /// unchanged); after a burst of lost frames the attitude setpoint jumps, e6 becomes large for a
    /// moment and an unlimited K3 = 50 would wind β3 up into an oscillation.
    pub beta3_error_limit: [f64; 2],
}

impl Default for AirGains {
    fn default() -> Self {
        Self::flight()
    }
}

/// The bound A51 the vehicle flies \[rad/s\] ([`AirGains::flight`]).
pub const FLIGHT_A51: f64 = 6.0;

impl AirGains {
    /// What the daemons and the simulator fly: the paper's gains with the rate correction of v5
    /// actually bounded, A51 = [`FLIGHT_A51`] = 6 rad/s, and A52 = 5 /rad so that A51·A52 = 30 /s is
    /// the paper's small-signal slope (near the setpoint the law is the paper's: the `ideal` and
    /// `lab` figures move by < 1 %).
    ///
    /// Why: the paper's A51 = 50 rad/s is far above any rate the airframe reaches, so the tanh never
    /// bounds and v5 ≈ 30·e5. After a jump of the attitude setpoint (frames returning after a loss
    /// burst, a mass the model does not know, delay) e5 is large, v̇5 = A51A52 sech²(A52e5)ė5 is large
    /// too and cancels the bounded feedback A61 tanh(A62e6) in u2: the vehicle closes a 0.6 rad gap
    /// at only ≈ 2 rad/s while the ground, seeing the position error grow, asks for more tilt. With
    /// the bound at 6 rad/s, v5 saturates, v̇5 vanishes and the full A61 turns the vehicle. Measured
    /// (docs/paper-to-code.md, "Bounding the attitude-rate correction"): `harsh` paper-15 crashes
    /// 1/10 instead of 4/10, a plant 30 % lighter than the model flies (AME ξ 152 mm) instead of
    /// crashing 5/5.
    pub fn flight() -> Self {
        AirGains {
            a51: [FLIGHT_A51, FLIGHT_A51],
            a52: [30.0 / FLIGHT_A51, 30.0 / FLIGHT_A51],
            ..Self::paper()
        }
    }

    /// The values printed in section 4.2: A51 = 50 rad/s, A52 = 0.6, A61 = 50 rad/s², A62 = 0.6,
    /// K3 = 50, plus the anti-windup limit (not in the paper).
    pub fn paper() -> Self {
        AirGains {
            a51: [50.0, 50.0],
            a52: [0.6, 0.6],
            a61: [50.0, 50.0],
            a62: [0.6, 0.6],
            k3: [50.0, 50.0],
            beta3_error_limit: [2.0, 2.0],
        }
    }

    /// All gains strictly positive and finite.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("a51", self.a51),
            ("a52", self.a52),
            ("a61", self.a61),
            ("a62", self.a62),
            ("k3", self.k3),
            ("beta3_error_limit", self.beta3_error_limit),
        ] {
            if !v.iter().all(|x| x.is_finite() && *x > 0.0) {
                return Err(format!("gain {name} = {v:?} must be positive and finite"));
            }
        }
        Ok(())
    }
}

/// Desired pitch and roll with their first two derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AttitudeSetpoint {
    /// θd \[rad\].
    pub theta_d: f64,
    /// φd \[rad\].
    pub phi_d: f64,
    /// θ̇d [rad/s].
    pub theta_rate_d: f64,
    /// φ̇d [rad/s].
    pub phi_rate_d: f64,
    /// θ̈d [rad/s²].
    pub theta_acc_d: f64,
    /// φ̈d [rad/s²].
    pub phi_acc_d: f64,
}

/// Measured attitude: Euler angles η = [φ θ ψ] \[rad\] and Euler-angle rates η̇ [rad/s].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AttitudeState {
    /// Roll φ \[rad\].
    pub phi: f64,
    /// Pitch θ \[rad\].
    pub theta: f64,
    /// Yaw ψ \[rad\].
    pub psi: f64,
    /// φ̇ [rad/s].
    pub phi_rate: f64,
    /// θ̇ [rad/s].
    pub theta_rate: f64,
    /// ψ̇ [rad/s].
    pub psi_rate: f64,
}

/// One step of the air law.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AirOutput {
    /// τ̃θ [rad/s²].
    pub tau_theta_tilde: f64,
    /// τ̃φ [rad/s²].
    pub tau_phi_tilde: f64,
    /// e5 = [eθ, eφ] \[rad\].
    pub e5: [f64; 2],
    /// e6 = [eθ̇, eφ̇] [rad/s].
    pub e6: [f64; 2],
    /// β3 = [β3θ, β3φ] [rad/s²] used in this step (before this step's integration).
    pub beta3: [f64; 2],
}

/// The air law's state: β3.
#[derive(Debug, Clone)]
pub struct AirLaw {
    gains: AirGains,
    beta3: [f64; 2],
    integrating: bool,
}

impl AirLaw {
    /// β3 = 0, integrating.
    pub fn new(gains: AirGains) -> Self {
        AirLaw {
            gains,
            beta3: [0.0; 2],
            integrating: true,
        }
    }

    /// The gains in use.
    pub fn gains(&self) -> &AirGains {
        &self.gains
    }

    /// Replaces the gains (β3 kept).
    pub fn set_gains(&mut self, gains: AirGains) {
        self.gains = gains;
    }

    /// β3 [rad/s²].
    pub fn beta3(&self) -> [f64; 2] {
        self.beta3
    }

    /// β3 = 0.
    pub fn reset(&mut self) {
        self.beta3 = [0.0; 2];
    }

    /// Freezes (false) or resumes (true) the β3 integration (e.g. disarmed or on the ground).
    pub fn set_integrating(&mut self, on: bool) {
        self.integrating = on;
    }

    /// Whether β3 integrates.
    pub fn is_integrating(&self) -> bool {
        self.integrating
    }

    /// One step; β3 += K3 e6 dt (explicit Euler, after the outputs) when integrating, `dt` \[s\] is
    /// positive and the result is finite.
    pub fn update(&mut self, sp: &AttitudeSetpoint, att: &AttitudeState, dt: f64) -> AirOutput {
        let g = &self.gains;
        let x5d = [sp.theta_d, sp.phi_d];
        let dx5d = [sp.theta_rate_d, sp.phi_rate_d];
        let ddx5d = [sp.theta_acc_d, sp.phi_acc_d];
        let x5 = [att.theta, att.phi];
        let x6 = [att.theta_rate, att.phi_rate];
        let mut out = AirOutput {
            beta3: self.beta3,
            ..AirOutput::default()
        };
        let mut u2 = [0.0; 2];
        for i in 0..2 {
            let e5 = x5d[i] - x5[i];
            let th5 = (g.a52[i] * e5).tanh();
            let v5 = dx5d[i] + g.a51[i] * th5;
            let e6 = v5 - x6[i];
            let dv5 = ddx5d[i] + g.a51[i] * g.a52[i] * (1.0 - th5 * th5) * (dx5d[i] - x6[i]);
            u2[i] = dv5 + g.a61[i] * (g.a62[i] * e6).tanh() + self.beta3[i];
            out.e5[i] = e5;
            out.e6[i] = e6;
        }
        out.tau_theta_tilde = u2[0];
        out.tau_phi_tilde = u2[1];
        if self.integrating && dt.is_finite() && dt > 0.0 {
            // max/min instead of clamp: unvalidated gains must not panic.
            // A non-finite e6 stays non-finite so the check below rejects the step.
            let lim = |e: f64, l: f64| {
                if e.is_finite() {
                    e.max(-l).min(l)
                } else {
                    f64::NAN
                }
            };
            let nb = [
                self.beta3[0] + g.k3[0] * lim(out.e6[0], g.beta3_error_limit[0]) * dt,
                self.beta3[1] + g.k3[1] * lim(out.e6[1], g.beta3_error_limit[1]) * dt,
            ];
            if nb.iter().all(|b| b.is_finite()) {
                self.beta3 = nb;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_step() {
        let mut law = AirLaw::new(AirGains::paper());
        let sp = AttitudeSetpoint {
            theta_d: 0.1,
            phi_d: -0.05,
            theta_rate_d: 0.2,
            ..Default::default()
        };
        let att = AttitudeState {
            theta: 0.08,
            phi_rate: 0.1,
            ..Default::default()
        };
        let out = law.update(&sp, &att, 0.001);
        // θ: e5 = 0.02, v5 = 0.2 + 50 tanh(0.012), e6 = v5 − 0,
        //    v̇5 = 50·0.6·sech²(0.012)·0.2, u2 = v̇5 + 50 tanh(0.6 e6).
        let th = (0.6f64 * 0.02).tanh();
        let v5 = 0.2 + 50.0 * th;
        let dv5 = 30.0 * (1.0 - th * th) * 0.2;
        let want = dv5 + 50.0 * (0.6 * v5).tanh();
        assert!((out.e5[0] - 0.02).abs() < 1e-15);
        assert!((out.e6[0] - v5).abs() < 1e-12);
        assert!((out.tau_theta_tilde - want).abs() < 1e-12);
        // φ: e5 = −0.05, ė5 = 0 − 0.1.
        let th = (0.6f64 * -0.05).tanh();
        let v5 = 50.0 * th;
        let e6 = v5 - 0.1;
        let want = 30.0 * (1.0 - th * th) * -0.1 + 50.0 * (0.6 * e6).tanh();
        assert!((out.tau_phi_tilde - want).abs() < 1e-12);
        // β3 integrates after the step.
        assert_eq!(out.beta3, [0.0, 0.0]);
        assert!((law.beta3()[0] - 50.0 * out.e6[0] * 0.001).abs() < 1e-15);
    }

    #[test]
    fn bounded_corrections() {
        let g = AirGains::paper();
        let mut law = AirLaw::new(g);
        law.set_integrating(false);
        for &e in &[-1e3, -1.0, 0.0, 0.5, 1e3] {
            let sp = AttitudeSetpoint::default();
            let att = AttitudeState {
                theta: e,
                phi: -e,
                ..Default::default()
            };
            let out = law.update(&sp, &att, 0.001);
            // ė5 = 0 so v̇5 = 0 and |u2| = |A61 tanh(..)| ≤ A61; |e6| = |v5| ≤ A51.
            assert!(out.tau_theta_tilde.abs() <= g.a61[0] + 1e-12);
            assert!(out.e6[0].abs() <= g.a51[0] + 1e-12);
        }
    }

    #[test]
    fn converges_on_a_double_integrator() {
        // θ̈ = u2 − δ with a constant δ: β3 must converge to δ and e5 to zero.
        let mut law = AirLaw::new(AirGains::paper());
        let (mut th, mut dth) = (0.3, 0.0);
        let delta = 2.0;
        let dt = 1e-3;
        for _ in 0..20_000 {
            let att = AttitudeState {
                theta: th,
                theta_rate: dth,
                ..Default::default()
            };
            let out = law.update(&AttitudeSetpoint::default(), &att, dt);
            let acc = out.tau_theta_tilde - delta;
            th += dth * dt + 0.5 * acc * dt * dt;
            dth += acc * dt;
        }
        assert!(th.abs() < 1e-4, "θ = {th}");
        assert!(
            (law.beta3()[0] - delta).abs() < 1e-3,
            "β3 = {:?}",
            law.beta3()
        );
    }

    #[test]
    fn beta3_integration_is_limited_for_large_e6_only() {
        let g = AirGains::paper();
        let dt = 1e-3;
        // Small error: exactly K3 e6 dt.
        let mut law = AirLaw::new(g);
        let sp = AttitudeSetpoint {
            theta_d: 0.01,
            ..Default::default()
        };
        let out = law.update(&sp, &AttitudeState::default(), dt);
        assert!(out.e6[0].abs() < g.beta3_error_limit[0]);
        assert!((law.beta3()[0] - g.k3[0] * out.e6[0] * dt).abs() < 1e-15);
        // A 0.5 rad step: e6 ≈ 50 tanh(0.3) ≈ 14.6 rad/s, integrated as 2 rad/s.
        let mut law = AirLaw::new(g);
        let sp = AttitudeSetpoint {
            theta_d: 0.5,
            phi_d: -0.5,
            ..Default::default()
        };
        let out = law.update(&sp, &AttitudeState::default(), dt);
        assert!(out.e6[0] > 10.0);
        assert!((law.beta3()[0] - g.k3[0] * g.beta3_error_limit[0] * dt).abs() < 1e-15);
        assert!((law.beta3()[1] + g.k3[1] * g.beta3_error_limit[1] * dt).abs() < 1e-15);
    }

    #[test]
    fn freeze_reset_and_nan() {
        let mut law = AirLaw::new(AirGains::paper());
        let sp = AttitudeSetpoint {
            theta_d: 0.1,
            ..Default::default()
        };
        law.set_integrating(false);
        law.update(&sp, &AttitudeState::default(), 0.001);
        assert_eq!(law.beta3(), [0.0; 2]);
        law.set_integrating(true);
        law.update(&sp, &AttitudeState::default(), 0.001);
        assert!(law.beta3()[0] > 0.0);
        let b = law.beta3();
        let bad = AttitudeState {
            theta: f64::NAN,
            ..Default::default()
        };
        law.update(&sp, &bad, 0.001);
        assert_eq!(law.beta3(), b, "NaN must not reach β3");
        law.reset();
        assert_eq!(law.beta3(), [0.0; 2]);
    }
}
