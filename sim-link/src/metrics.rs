//! Figures of merit of one flight, as the paper reports them, plus crash detection.
//!
//! Sampling: tracking errors, desired angles and β − δ are accumulated from the 100 Hz
//! [`Sample`]s (the ground rate, the rate the paper's figures are drawn at); PWM and the
//! crash check run at the 1 kHz control rate so that short PWM peaks and brief excursions
//! are not missed.
//!
//! Take-off: the vehicle counts as airborne while the reference is at least
//! [`AIRBORNE_Z_M`] above the floor (z_d ≤ −0.05 m, NED); PWM statistics cover only
//! those ticks, so the idle duty on the floor before take-off and after landing does not
//! enter the min/mean/max.

use std::f64::consts::FRAC_PI_2;

use serde::Serialize;

use crate::disturbance::Delta;
use common::angle::wrap_pi;

/// The reference must be this far above the floor for the vehicle to count as airborne [m].
pub const AIRBORNE_Z_M: f64 = 0.05;
/// Half-width of the box the vehicle must stay in, centred on the origin [m].
pub const CRASH_BOX_M: f64 = 10.0;
/// A perturbation channel counts as "on" while its gate exceeds this (dimensionless).
pub const BETA_GATE_ON: f64 = 0.99;

/// One 100 Hz record of a flight (the rows of `samples.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Sample {
    /// Simulation time [s].
    pub t: f64,
    /// Desired position (x_d, y_d, z_d), NED [m].
    pub pos_d: [f64; 3],
    /// True position, NED [m].
    pub pos: [f64; 3],
    /// Desired yaw ψ_d [rad].
    pub psi_d: f64,
    /// True yaw ψ [rad].
    pub psi: f64,
    /// Desired pitch θ_d from the ground law [rad].
    pub theta_d: f64,
    /// Desired roll φ_d from the ground law [rad].
    pub phi_d: f64,
    /// True pitch θ [rad].
    pub theta: f64,
    /// True roll φ [rad].
    pub phi: f64,
    /// Desired pitch rate θ̇_d [rad/s].
    pub theta_rate_d: f64,
    /// Desired roll rate φ̇_d [rad/s].
    pub phi_rate_d: f64,
    /// True θ̇ [rad/s].
    pub theta_rate: f64,
    /// True φ̇ [rad/s].
    pub phi_rate: f64,
    /// True ψ̇ [rad/s].
    pub psi_rate: f64,
    /// ũ from the ground law [m/s²].
    pub u_tilde: f64,
    /// τ̃ψ from the ground law [rad/s²].
    pub tau_psi_tilde: f64,
    /// Rotor duties [%].
    pub pwm_pct: [f64; 4],
    /// Applied perturbation, model-(4) units.
    pub delta: Delta,
    /// Gate of each perturbation channel, ordered like [`BetaChannels`] (z, ψ, x, y, θ, φ).
    pub gate: [f64; 6],
    /// Extended states ordered like [`BetaChannels`]: β1z, β1ψ, β2x, β2y, β3θ, β3φ.
    pub beta: [f64; 6],
}

impl Sample {
    /// δ in the order of [`Sample::beta`]: z, ψ, x, y, θ, φ.
    pub fn delta_in_beta_order(&self) -> [f64; 6] {
        let d = &self.delta;
        [d.z, d.psi, d.x, d.y, d.theta, d.phi]
    }
}

/// Names of the β channels, in [`Sample::beta`] order.
pub const BETA_NAMES: [&str; 6] = ["z", "psi", "x", "y", "theta", "phi"];

/// A value per position axis.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Axes {
    /// x [m].
    pub x: f64,
    /// y [m].
    pub y: f64,
    /// z [m].
    pub z: f64,
}

/// Minimum, mean and maximum of a signal.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct MinMeanMax {
    /// Smallest value.
    pub min: f64,
    /// Mean value.
    pub mean: f64,
    /// Largest value.
    pub max: f64,
}

/// Mean |β − δ| per perturbed channel while its perturbation is on; `None` when the
/// channel is not perturbed in this scenario. Units of δ ([m/s²] or [rad/s²]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct BetaChannels {
    /// δz vs β1z [m/s²].
    pub z: Option<f64>,
    /// δψ vs β1ψ [rad/s²].
    pub psi: Option<f64>,
    /// δx vs β2x [m/s²].
    pub x: Option<f64>,
    /// δy vs β2y [m/s²].
    pub y: Option<f64>,
    /// δθ vs β3θ [rad/s²].
    pub theta: Option<f64>,
    /// δφ vs β3φ [rad/s²].
    pub phi: Option<f64>,
}

impl BetaChannels {
    fn from_array(a: [Option<f64>; 6]) -> Self {
        Self {
            z: a[0],
            psi: a[1],
            x: a[2],
            y: a[3],
            theta: a[4],
            phi: a[5],
        }
    }

    /// The channels as an array in [`BETA_NAMES`] order.
    pub fn as_array(&self) -> [Option<f64>; 6] {
        [self.z, self.psi, self.x, self.y, self.theta, self.phi]
    }
}

/// Frame counts of the setpoint link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct LinkCounts {
    /// Frames handed to the channel by the ground side.
    pub frames_sent: u64,
    /// Setpoints the ground side could not encode (non-finite field) and so never sent.
    pub frames_unencodable: u64,
    /// Frames the channel dropped (loss model).
    pub frames_dropped: u64,
    /// Frames the decoder accepted.
    pub frames_received: u64,
    /// Frames that never reached the setpoint hold (sent − received).
    pub frames_lost: u64,
    /// Frames the decoder rejected for a bad CRC.
    pub crc_errors: u64,
    /// Bits flipped by the channel.
    pub bits_flipped: u64,
    /// Bytes cut by a scheduled outage.
    pub bytes_outage: u64,
    /// Bytes dropped because the radio buffer was full (traffic above the line rate).
    pub bytes_overflow: u64,
}

impl LinkCounts {
    /// The counts of one direction: what the model did and what the receiver's decoder saw. The
    /// lockstep hands the model one frame per chunk, so chunks are frames.
    pub fn of(model: &crate::link_model::LinkModel, rx: &protocol::LinkStats) -> Self {
        let m = model.stats();
        Self {
            frames_sent: m.chunks_in,
            frames_unencodable: 0,
            frames_dropped: m.chunks_lost,
            frames_received: rx.frames,
            frames_lost: m.chunks_in.saturating_sub(rx.frames),
            crc_errors: rx.crc_errors,
            bits_flipped: m.bits_flipped,
            bytes_outage: m.bytes_outage,
            bytes_overflow: m.bytes_overflow,
        }
    }
}

/// Why a flight was declared crashed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Crash {
    /// Time of the first violation [s].
    pub t: f64,
    /// What happened.
    pub reason: &'static str,
}

/// Everything `sim-link fly --json` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// Scenario name.
    pub scenario: String,
    /// Profile name.
    pub profile: String,
    /// Random seed.
    pub seed: u64,
    /// MAE of x, y, z over the whole flight [m].
    pub mae_m: Axes,
    /// Mean of the three axes' MAE: the paper's scalar MAE for ξ [m].
    pub mae_xi_m: f64,
    /// AME (largest absolute error) of x, y, z [m].
    pub ame_m: Axes,
    /// Largest of the three axes' AME [m].
    pub ame_xi_m: f64,
    /// MAE of ψ [rad].
    pub mae_psi_rad: f64,
    /// AME of ψ [rad].
    pub ame_psi_rad: f64,
    /// Rotor duty statistics over all four rotors while airborne [%].
    pub pwm_pct: MinMeanMax,
    /// max |θ_d| [rad].
    pub max_abs_theta_d_rad: f64,
    /// max |φ_d| [rad].
    pub max_abs_phi_d_rad: f64,
    /// Mean |β − δ| per perturbed channel while on.
    pub beta_error: BetaChannels,
    /// Mean |δ| per perturbed channel while on, the scale to judge `beta_error` against.
    pub delta_mean_abs: BetaChannels,
    /// True if the vehicle tipped past π/2, left the ±10 m box or produced a non-finite value.
    pub crashed: bool,
    /// First crash condition met, if any.
    pub crash: Option<Crash>,
    /// Simulated time flown [s].
    pub sim_s: f64,
    /// Wall-clock time the lockstep run took [s].
    pub wall_s: f64,
    /// Setpoint link counts.
    pub link: LinkCounts,
}

/// Streaming accumulator for [`Metrics`]; no allocation per observation.
#[derive(Debug, Clone)]
pub struct MetricsAccumulator {
    n_samples: u64,
    abs_err_sum: [f64; 4],
    abs_err_max: [f64; 4],
    max_abs_theta_d: f64,
    max_abs_phi_d: f64,
    perturbed: [bool; 6],
    beta_n: [u64; 6],
    beta_err_sum: [f64; 6],
    delta_abs_sum: [f64; 6],
    pwm_n: u64,
    pwm_sum: f64,
    pwm_min: f64,
    pwm_max: f64,
    crash: Option<Crash>,
}

impl MetricsAccumulator {
    /// `perturbed[i]` says whether β channel i (in [`BETA_NAMES`] order) has a non-zero
    /// perturbation in this scenario.
    pub fn new(perturbed: [bool; 6]) -> Self {
        Self {
            n_samples: 0,
            abs_err_sum: [0.0; 4],
            abs_err_max: [0.0; 4],
            max_abs_theta_d: 0.0,
            max_abs_phi_d: 0.0,
            perturbed,
            beta_n: [0; 6],
            beta_err_sum: [0.0; 6],
            delta_abs_sum: [0.0; 6],
            pwm_n: 0,
            pwm_sum: 0.0,
            pwm_min: f64::INFINITY,
            pwm_max: f64::NEG_INFINITY,
            crash: None,
        }
    }

    /// Adds one 100 Hz sample.
    pub fn observe_sample(&mut self, s: &Sample) {
        self.n_samples += 1;
        let errs = [
            s.pos_d[0] - s.pos[0],
            s.pos_d[1] - s.pos[1],
            s.pos_d[2] - s.pos[2],
            wrap_pi(s.psi_d - s.psi),
        ];
        for (i, e) in errs.iter().enumerate() {
            let a = e.abs();
            self.abs_err_sum[i] += a;
            self.abs_err_max[i] = self.abs_err_max[i].max(a);
        }
        self.max_abs_theta_d = self.max_abs_theta_d.max(s.theta_d.abs());
        self.max_abs_phi_d = self.max_abs_phi_d.max(s.phi_d.abs());
        let delta = s.delta_in_beta_order();
        for (i, d) in delta.iter().enumerate() {
            if self.perturbed[i] && s.gate[i] > BETA_GATE_ON {
                self.beta_n[i] += 1;
                self.beta_err_sum[i] += (s.beta[i] - d).abs();
                self.delta_abs_sum[i] += d.abs();
            }
        }
    }

    /// Adds one 1 kHz control tick: the duties [%] and whether the vehicle is airborne.
    pub fn observe_pwm(&mut self, pwm_pct: &[f64; 4], airborne: bool) {
        if !airborne {
            return;
        }
        for &p in pwm_pct {
            self.pwm_sum += p;
            self.pwm_min = self.pwm_min.min(p);
            self.pwm_max = self.pwm_max.max(p);
        }
        self.pwm_n += 4;
    }

    /// Checks the crash conditions at time `t` [s]; the first one met is kept.
    /// `cos_tilt` is R₃₃ (tilt past π/2 ⇔ cos_tilt < 0), `values` any numbers that must be finite.
    pub fn check_crash(&mut self, t: f64, pos: &[f64; 3], cos_tilt: f64, values: &[f64]) {
        if self.crash.is_some() {
            return;
        }
        let reason = if !(cos_tilt.is_finite() && pos.iter().chain(values).all(|v| v.is_finite())) {
            Some("non-finite state or output")
        } else if cos_tilt < FRAC_PI_2.cos() {
            Some("tilt past pi/2")
        } else if pos.iter().any(|p| p.abs() > CRASH_BOX_M) {
            Some("left the 10 m box")
        } else {
            None
        };
        if let Some(reason) = reason {
            self.crash = Some(Crash { t, reason });
        }
    }

    /// True once a crash condition was met.
    pub fn crashed(&self) -> bool {
        self.crash.is_some()
    }

    /// The final figures.
    pub fn finish(
        &self,
        scenario: &str,
        profile: &str,
        seed: u64,
        sim_s: f64,
        wall_s: f64,
        link: LinkCounts,
    ) -> Metrics {
        let n = self.n_samples.max(1) as f64;
        let mae = self.abs_err_sum.map(|s| s / n);
        let ame = self.abs_err_max;
        let beta = |sum: &[f64; 6]| {
            let mut out = [None; 6];
            for i in 0..6 {
                if self.perturbed[i] && self.beta_n[i] > 0 {
                    out[i] = Some(sum[i] / self.beta_n[i] as f64);
                }
            }
            BetaChannels::from_array(out)
        };
        let pwm_pct = if self.pwm_n > 0 {
            MinMeanMax {
                min: self.pwm_min,
                mean: self.pwm_sum / self.pwm_n as f64,
                max: self.pwm_max,
            }
        } else {
            MinMeanMax::default()
        };
        Metrics {
            scenario: scenario.to_owned(),
            profile: profile.to_owned(),
            seed,
            mae_m: Axes {
                x: mae[0],
                y: mae[1],
                z: mae[2],
            },
            mae_xi_m: (mae[0] + mae[1] + mae[2]) / 3.0,
            ame_m: Axes {
                x: ame[0],
                y: ame[1],
                z: ame[2],
            },
            ame_xi_m: ame[0].max(ame[1]).max(ame[2]),
            mae_psi_rad: mae[3],
            ame_psi_rad: ame[3],
            pwm_pct,
            max_abs_theta_d_rad: self.max_abs_theta_d,
            max_abs_phi_d_rad: self.max_abs_phi_d,
            beta_error: beta(&self.beta_err_sum),
            delta_mean_abs: beta(&self.delta_abs_sum),
            crashed: self.crash.is_some(),
            crash: self.crash,
            sim_s,
            wall_s,
            link,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, ex: f64, ey: f64, ez: f64) -> Sample {
        Sample {
            t,
            pos_d: [1.0, 2.0, -0.5],
            pos: [1.0 - ex, 2.0 - ey, -0.5 - ez],
            ..Sample::default()
        }
    }

    #[test]
    fn mae_and_ame_per_axis_and_scalar() {
        let mut acc = MetricsAccumulator::new([false; 6]);
        acc.observe_sample(&sample(0.0, 0.01, -0.02, 0.0));
        acc.observe_sample(&sample(0.01, -0.03, 0.0, 0.004));
        let m = acc.finish("s", "p", 1, 0.02, 0.0, LinkCounts::default());
        assert!((m.mae_m.x - 0.02).abs() < 1e-12);
        assert!((m.mae_m.y - 0.01).abs() < 1e-12);
        assert!((m.mae_m.z - 0.002).abs() < 1e-12);
        assert!((m.mae_xi_m - (0.02 + 0.01 + 0.002) / 3.0).abs() < 1e-12);
        assert!((m.ame_m.x - 0.03).abs() < 1e-12 && (m.ame_xi_m - 0.03).abs() < 1e-12);
        assert!(!m.crashed);
    }

    #[test]
    fn psi_error_wraps_around_pi() {
        let mut acc = MetricsAccumulator::new([false; 6]);
        acc.observe_sample(&Sample {
            psi_d: 3.1,
            psi: -3.1,
            ..Sample::default()
        });
        let m = acc.finish("s", "p", 1, 0.0, 0.0, LinkCounts::default());
        assert!((m.ame_psi_rad - (2.0 * std::f64::consts::PI - 6.2)).abs() < 1e-12);
    }

    #[test]
    fn pwm_counts_only_airborne_ticks() {
        let mut acc = MetricsAccumulator::new([false; 6]);
        acc.observe_pwm(&[5.0; 4], false);
        acc.observe_pwm(&[40.0, 50.0, 60.0, 50.0], true);
        let m = acc.finish("s", "p", 1, 0.0, 0.0, LinkCounts::default());
        assert_eq!(
            m.pwm_pct,
            MinMeanMax {
                min: 40.0,
                mean: 50.0,
                max: 60.0
            }
        );
    }

    #[test]
    fn beta_error_only_for_perturbed_channels_while_gate_is_on() {
        let mut acc = MetricsAccumulator::new([true, false, false, false, false, false]);
        let mut s = Sample {
            delta: Delta {
                z: 0.5,
                ..Delta::default()
            },
            beta: [0.4, 9.0, 0.0, 0.0, 0.0, 0.0],
            ..Sample::default()
        };
        s.gate = [0.5; 6]; // ramping: ignored
        acc.observe_sample(&s);
        s.gate = [1.0; 6];
        acc.observe_sample(&s);
        let m = acc.finish("s", "p", 1, 0.0, 0.0, LinkCounts::default());
        assert!((m.beta_error.z.unwrap_or(f64::NAN) - 0.1).abs() < 1e-12);
        assert_eq!(m.beta_error.psi, None);
        assert_eq!(m.delta_mean_abs.z, Some(0.5));
    }

    #[test]
    fn crash_conditions() {
        let mut a = MetricsAccumulator::new([false; 6]);
        a.check_crash(1.0, &[0.0, 0.0, -1.0], 0.9, &[0.5]);
        assert!(!a.crashed());
        a.check_crash(2.0, &[0.0, 0.0, -1.0], -0.1, &[]);
        assert_eq!(
            a.finish("s", "p", 1, 0.0, 0.0, LinkCounts::default())
                .crash
                .map(|c| c.t),
            Some(2.0)
        );
        let mut b = MetricsAccumulator::new([false; 6]);
        b.check_crash(1.0, &[10.5, 0.0, -1.0], 1.0, &[]);
        assert!(b.crashed());
        let mut c = MetricsAccumulator::new([false; 6]);
        c.check_crash(1.0, &[0.0, 0.0, -1.0], 1.0, &[f64::NAN]);
        assert!(c.crashed());
    }
}
