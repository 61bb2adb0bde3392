//! One 1 kHz step of the vehicle half of the PID cascade, per axis i ∈ {θ, φ}:
//!
//! ```text
//! ω_sp = Kp_att (x5d − x5) + w_ff ẋ5d                (|ω_sp| ≤ rate_max)
//! e_ω  = ω_sp − x6
//! τ̃    = Kp_rate e_ω + I − Kd_rate LPF(dx6/dt)        İ = Ki_rate e_ω,  |I| ≤ I_max,  |τ̃| ≤ acc_max
//! ```
//!
//! With model (5), ẍ5 = τ̃ − δ, so I → δ in steady state: it is reported in the backstepping law's β3
//! slot (same unit and sign). The integrator runs only while told to (motors on), like β3, and stops
//! while the output is bounded (anti-windup).

use crate::law::{AirOutput, AttitudeSetpoint, AttitudeState};
use crate::pid::gains::PidAirGains;

/// State of the attitude/rate loops: integrators and the D-term filter.
#[derive(Debug, Clone)]
pub struct PidAirLaw {
    gains: PidAirGains,
    /// Rate integrator [rad/s²], [θ, φ].
    int: [f64; 2],
    /// Low-passed measured angular acceleration [rad/s²].
    acc_filt: [f64; 2],
    /// Rates of the previous step [rad/s] (`None` after a reset).
    prev_rate: Option<[f64; 2]>,
    integrating: bool,
}

impl PidAirLaw {
    /// Integrators at zero, integrating.
    pub fn new(gains: PidAirGains) -> Self {
        PidAirLaw {
            gains,
            int: [0.0; 2],
            acc_filt: [0.0; 2],
            prev_rate: None,
            integrating: true,
        }
    }

    /// The gains in use.
    pub fn gains(&self) -> &PidAirGains {
        &self.gains
    }

    /// The rate integrator [rad/s²], [θ, φ].
    pub fn integral(&self) -> [f64; 2] {
        self.int
    }

    /// Integrators and filter to zero.
    pub fn reset(&mut self) {
        self.int = [0.0; 2];
        self.acc_filt = [0.0; 2];
        self.prev_rate = None;
    }

    /// Freezes (false) or resumes (true) the integrator.
    pub fn set_integrating(&mut self, on: bool) {
        self.integrating = on;
    }

    /// Whether the integrator runs.
    pub fn is_integrating(&self) -> bool {
        self.integrating
    }

    /// One step; `dt` \[s\] (the caller clamps it). Integrator and filter advance after the output.
    pub fn update(&mut self, sp: &AttitudeSetpoint, att: &AttitudeState, dt: f64) -> AirOutput {
        let g = self.gains;
        let x5d = [sp.theta_d, sp.phi_d];
        let dx5d = [sp.theta_rate_d, sp.phi_rate_d];
        let x5 = [att.theta, att.phi];
        let x6 = [att.theta_rate, att.phi_rate];
        let step_ok = dt.is_finite() && dt > 0.0;
        let mut out = AirOutput {
            beta3: self.int,
            ..AirOutput::default()
        };
        let mut tau = [0.0; 2];
        let mut bounded = [false; 2];
        for i in 0..2 {
            let e_att = x5d[i] - x5[i];
            let w_sp =
                (g.att_p[i] * e_att + g.rate_ff * dx5d[i]).clamp(-g.rate_max[i], g.rate_max[i]);
            let e_w = w_sp - x6[i];
            let raw = g.rate_p[i] * e_w + self.int[i] - g.rate_d[i] * self.acc_filt[i];
            tau[i] = raw.clamp(-g.acc_max[i], g.acc_max[i]);
            bounded[i] = tau[i] != raw;
            out.e5[i] = e_att;
            out.e6[i] = e_w;
        }
        out.tau_theta_tilde = tau[0];
        out.tau_phi_tilde = tau[1];
        if step_ok {
            if let Some(prev) = self.prev_rate {
                let k = dt / (dt + 1.0 / (core::f64::consts::TAU * g.rate_d_cutoff_hz));
                for i in 0..2 {
                    let next = self.acc_filt[i] + ((x6[i] - prev[i]) / dt - self.acc_filt[i]) * k;
                    if next.is_finite() {
                        self.acc_filt[i] = next;
                    }
                }
            }
            if x6.iter().all(|x| x.is_finite()) {
                self.prev_rate = Some(x6);
            }
        }
        if self.integrating && step_ok {
            for (i, int) in self.int.iter_mut().enumerate() {
                let next = *int + g.rate_i[i] * out.e6[i] * dt;
                if !bounded[i] && next.is_finite() {
                    *int = next.clamp(-g.rate_i_limit[i], g.rate_i_limit[i]);
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ẍ5 = τ̃ − δ with a constant δ [rad/s²], exact integration over 1 ms steps.
    fn fly(
        gains: PidAirGains,
        delta: [f64; 2],
        target: [f64; 2],
        secs: f64,
    ) -> (PidAirLaw, AttitudeState) {
        let mut law = PidAirLaw::new(gains);
        let mut att = AttitudeState::default();
        let dt = 1e-3;
        let sp = AttitudeSetpoint {
            theta_d: target[0],
            phi_d: target[1],
            ..Default::default()
        };
        for _ in 0..(secs / dt) as usize {
            let o = law.update(&sp, &att, dt);
            let acc = [o.tau_theta_tilde - delta[0], o.tau_phi_tilde - delta[1]];
            att.theta += att.theta_rate * dt + 0.5 * acc[0] * dt * dt;
            att.phi += att.phi_rate * dt + 0.5 * acc[1] * dt * dt;
            att.theta_rate += acc[0] * dt;
            att.phi_rate += acc[1] * dt;
        }
        (law, att)
    }

    #[test]
    fn converges_on_a_double_integrator_and_the_integral_finds_delta() {
        let delta = [3.0, -2.0];
        // The tuned gains' slowest closed-loop mode (the rate integrator) still leaves 1.5e-6 rad
        // at 5 s; 8 s is within the 1e-6 bound.
        let (law, att) = fly(PidAirGains::tuned(), delta, [0.2, -0.1], 8.0);
        assert!(
            (att.theta - 0.2).abs() < 1e-6 && (att.phi + 0.1).abs() < 1e-6,
            "{att:?}"
        );
        let i = law.integral();
        assert!(
            (i[0] - delta[0]).abs() < 1e-4 && (i[1] - delta[1]).abs() < 1e-4,
            "{i:?}"
        );
    }

    #[test]
    fn step_response_is_fast_and_barely_overshoots() {
        // 0.2 rad step: 90 % within 0.5 s, overshoot below 25 %.
        let g = PidAirGains::tuned();
        let mut law = PidAirLaw::new(g);
        let mut att = AttitudeState::default();
        let sp = AttitudeSetpoint {
            theta_d: 0.2,
            ..Default::default()
        };
        let (mut t90, mut peak) = (None, 0.0f64);
        for k in 0..2000 {
            let o = law.update(&sp, &att, 1e-3);
            att.theta += att.theta_rate * 1e-3;
            att.theta_rate += o.tau_theta_tilde * 1e-3;
            peak = peak.max(att.theta);
            if att.theta >= 0.18 && t90.is_none() {
                t90 = Some(k as f64 * 1e-3);
            }
        }
        println!("0.2 rad step: t90 {t90:?} s, peak {peak:.4} rad");
        assert!(t90.is_some_and(|t| t < 0.5));
        assert!(peak < 0.25);
    }

    #[test]
    fn bounds_hold_and_freezing_stops_the_integral() {
        let g = PidAirGains::tuned();
        let mut law = PidAirLaw::new(g);
        let sp = AttitudeSetpoint {
            theta_d: 1.0,
            ..Default::default()
        };
        let att = AttitudeState {
            theta_rate: -50.0,
            ..Default::default()
        };
        let o = law.update(&sp, &att, 1e-3);
        assert_eq!(o.tau_theta_tilde, g.acc_max[0]);
        assert_eq!(o.e6[0], g.rate_max[0] + 50.0);
        // Saturated: no integration.
        assert_eq!(law.integral(), [0.0; 2]);
        let mut law = PidAirLaw::new(g);
        law.set_integrating(false);
        law.update(&sp, &AttitudeState::default(), 1e-3);
        assert_eq!(law.integral(), [0.0; 2]);
        law.set_integrating(true);
        for _ in 0..100_000 {
            law.update(&sp, &AttitudeState::default(), 1e-3);
        }
        assert_eq!(law.integral()[0], g.rate_i_limit[0]);
    }
}
