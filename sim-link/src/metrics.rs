//! Figures of merit of one flight, as the paper reports them, plus crash detection.
//!
//! Sampling: tracking errors, desired angles and β − δ are accumulated from the 100 Hz
//! [`Sample`]s (the ground rate, the rate the paper's figures are drawn at); PWM and the
//! crash check run at the 1 kHz control rate so that short PWM peaks and brief excursions
//! are not missed.
//!
//! Crashes come in two kinds. *Terminal* ones end the run (the state is meaningless past them):
//! tilt past π/2, leaving the ±[`CRASH_BOX_M`] box, a non-finite state or duty. *Outcome* ones
//! are what a pilot calls a crash although the physics goes on: a distance from the reference
//! beyond [`EXCURSION_CRASH_M`] held for longer than [`EXCURSION_CRASH_HOLD_S`], and floor
//! contact while the reference is airborne held for longer than [`FLOOR_CRASH_HOLD_S`]. The
//! runners stop only on terminal ones, so MAE/AME of a flight with an outcome crash still cover the
//! whole window; `crashed` is true for either kind and `crash` names the first met. An outcome
//! condition that begins in, or passes through, failsafe level-descend (or begins less than
//! [`FAILSAFE_RECOVERY_S`] after it, while the vehicle flies back) is the failsafe's doing
//! (it levels and descends without position on purpose, and lands if the link stays out), and one
//! that begins in or passes through a stretch off the reference (`Observed::off_reference`: the
//! ground landing from wherever the vehicle was, or a real-time runner blind to the failsafe) is
//! not the scenario's to judge: they show in `max_excursion_m`, `floor_contact_s` and
//! `failsafe_level_s`, not in `crashed`.
//!
//! Take-off: the vehicle counts as airborne while the reference is at least
//! [`AIRBORNE_Z_M`] above the floor (z_d ≤ −0.05 m, NED); PWM statistics cover only
//! those ticks, so the idle duty on the floor before take-off and after landing does not
//! enter the min/mean/max.

use std::f64::consts::FRAC_PI_2;

use serde::Serialize;

use crate::disturbance::Delta;
use common::angle::wrap_pi;
use protocol::FailsafeState;

/// The reference must be this far above the floor for the vehicle to count as airborne [m].
pub const AIRBORNE_Z_M: f64 = 0.05;
/// Half-width of the box the vehicle must stay in, centred on the origin [m].
pub const CRASH_BOX_M: f64 = 10.0;
/// Distance from the reference (‖p − p_d‖, 3-D) beyond which an excursion counts towards a crash [m].
///
/// Half a metre: the paper's trajectories fly at 0.5 m altitude inside a ±0.5 m square, so an
/// error this large is the size of the whole manoeuvre, and downwards it is the floor; in a
/// room-scale mocap volume it is the net or the wall. (The envelope's "holds" bound on AME ξ is
/// 0.2 m, well inside.)
pub const EXCURSION_CRASH_M: f64 = 0.5;
/// An excursion beyond [`EXCURSION_CRASH_M`] lasting longer than this is a crash [s] (measured on
/// the 100 Hz samples).
pub const EXCURSION_CRASH_HOLD_S: f64 = 0.5;
/// Floor contact while the reference is airborne lasting longer than this is a crash [s] (1 kHz
/// ticks). Not zero: a grace of a few control periods for a vehicle whose take-off lags the
/// reference (motor lag is swept up to ~0.1 s); the ideal, lab and harsh paper flights (seed 1)
/// measure no contact at all.
pub const FLOOR_CRASH_HOLD_S: f64 = 0.1;
/// An outcome condition that begins within this long after the failsafe left level-descend, or
/// after the vehicle came back on the reference, is still the failsafe's doing [s]: the vehicle
/// flies back from wherever it was left (in the real-time outage test it is back within 0.05 m
/// 1.5 s after a 1.5 s outage, after a peak of 0.5–0.7 m).
pub const FAILSAFE_RECOVERY_S: f64 = 2.0;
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
    /// True if the vehicle tipped past π/2, left the ±10 m box, produced a non-finite value
    /// (terminal: the run stops), or stayed farther than [`EXCURSION_CRASH_M`] from the reference
    /// for longer than [`EXCURSION_CRASH_HOLD_S`], or sat on the floor while the reference was
    /// airborne for longer than [`FLOOR_CRASH_HOLD_S`] (the run goes on; not when that began in
    /// or passed through failsafe level-descend, see the module doc).
    pub crashed: bool,
    /// First crash condition met, if any; its `t` is when the violation began [s, mission time].
    pub crash: Option<Crash>,
    /// Largest distance ‖p − p_d‖ from the reference over the window, 100 Hz samples [m].
    pub max_excursion_m: f64,
    /// Time on the floor while the reference is airborne (z_d ≤ −[`AIRBORNE_Z_M`]), 1 kHz ticks [s].
    pub floor_contact_s: f64,
    /// Time with at least one rotor at 0 % duty while the reference is airborne [s].
    pub saturated_low_s: f64,
    /// Time with at least one rotor at 100 % duty while the reference is airborne [s].
    pub saturated_high_s: f64,
    /// Time of the window the vehicle's failsafe reported `hold` [s].
    pub failsafe_hold_s: f64,
    /// Time of the window the vehicle's failsafe reported `level-descend` [s].
    pub failsafe_level_s: f64,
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
    /// Ticks (of [`MetricsAccumulator::observe_tick`]) and their length [s].
    tick_s: f64,
    floor_ticks: u64,
    sat_low_ticks: u64,
    sat_high_ticks: u64,
    hold_ticks: u64,
    level_ticks: u64,
    /// The current floor contact while the reference is airborne, if in one.
    floor: Option<Episode>,
    /// The current excursion beyond [`EXCURSION_CRASH_M`], if in one.
    excursion: Option<Episode>,
    /// On the latest tick the failsafe is in level-descend or the vehicle is off the reference,
    /// or was less than [`FAILSAFE_RECOVERY_S`] ago.
    excused_now: bool,
    /// Mission time until which a new episode is excused [s].
    excused_until: f64,
    max_excursion: f64,
    /// First terminal crash (the runners stop).
    terminal: Option<Crash>,
    /// First outcome crash (excursion, floor contact).
    outcome: Option<Crash>,
}

/// One stretch of an outcome condition (an excursion, a floor contact while airborne).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Episode {
    /// When it began [s].
    since: f64,
    /// It began in, or passed through, failsafe level-descend or a stretch off the reference:
    /// the failsafe's or the ground's doing (they abandon the reference on purpose), not a crash.
    excused: bool,
}

impl Episode {
    /// The episode in `slot` at `t` (started now if there was none), excused if `excused_now`.
    fn update(slot: &mut Option<Episode>, t: f64, excused_now: bool) -> Episode {
        let e = slot.get_or_insert(Episode {
            since: t,
            excused: false,
        });
        e.excused |= excused_now;
        *e
    }
}

/// What one 1 kHz tick inside the window contributes to the outcome metrics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickObservation {
    /// Mission time [s].
    pub t: f64,
    /// Rotor duties [%].
    pub pwm_pct: [f64; 4],
    /// The reference is airborne (z_d ≤ −[`AIRBORNE_Z_M`]).
    pub ref_airborne: bool,
    /// The plant sits on the floor.
    pub on_floor: bool,
    /// The vehicle's failsafe stage.
    pub failsafe: FailsafeState,
    /// The vehicle is not flying the scenario's reference (`Observed::off_reference`).
    pub off_reference: bool,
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
            tick_s: 1e-3,
            floor_ticks: 0,
            sat_low_ticks: 0,
            sat_high_ticks: 0,
            hold_ticks: 0,
            level_ticks: 0,
            floor: None,
            excursion: None,
            excused_now: false,
            excused_until: f64::NEG_INFINITY,
            max_excursion: 0.0,
            terminal: None,
            outcome: None,
        }
    }

    /// The same with ticks of `tick_s` [s] instead of 1 ms.
    pub fn with_tick(mut self, tick_s: f64) -> Self {
        self.tick_s = tick_s;
        self
    }

    fn outcome_crash(&mut self, t: f64, reason: &'static str) {
        if self.outcome.is_none() {
            self.outcome = Some(Crash { t, reason });
        }
    }

    /// Adds one control tick inside the window: PWM statistics (airborne only), rotor
    /// saturation, floor contact while the reference is airborne, failsafe stage.
    pub fn observe_tick(&mut self, o: &TickObservation) {
        self.observe_pwm(&o.pwm_pct, o.ref_airborne);
        match o.failsafe {
            FailsafeState::Nominal => {}
            FailsafeState::Hold => self.hold_ticks += 1,
            FailsafeState::LevelDescend => self.level_ticks += 1,
        }
        if o.failsafe == FailsafeState::LevelDescend || o.off_reference {
            self.excused_until = o.t + FAILSAFE_RECOVERY_S;
        }
        self.excused_now = o.t <= self.excused_until;
        if !o.ref_airborne {
            self.floor = None;
            return;
        }
        if o.pwm_pct.iter().any(|&p| p <= 0.0) {
            self.sat_low_ticks += 1;
        }
        if o.pwm_pct.iter().any(|&p| p >= 100.0) {
            self.sat_high_ticks += 1;
        }
        if o.on_floor {
            self.floor_ticks += 1;
            let e = Episode::update(&mut self.floor, o.t, self.excused_now);
            if !e.excused && o.t - e.since > FLOOR_CRASH_HOLD_S + 1e-9 {
                self.outcome_crash(e.since, "on the floor while the reference is airborne");
            }
        } else {
            self.floor = None;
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
        let excursion = (errs[0] * errs[0] + errs[1] * errs[1] + errs[2] * errs[2]).sqrt();
        // NaN never compares greater, so a non-finite sample does not hide the largest one.
        if excursion > self.max_excursion {
            self.max_excursion = excursion;
        }
        if excursion > EXCURSION_CRASH_M {
            let e = Episode::update(&mut self.excursion, s.t, self.excused_now);
            if !e.excused && s.t - e.since > EXCURSION_CRASH_HOLD_S + 1e-9 {
                self.outcome_crash(e.since, "sustained excursion from the reference");
            }
        } else {
            self.excursion = None;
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

    /// Checks the terminal crash conditions at time `t` [s]; the first one met is kept.
    /// `cos_tilt` is R₃₃ (tilt past π/2 ⇔ cos_tilt < 0), `values` any numbers that must be finite.
    pub fn check_crash(&mut self, t: f64, pos: &[f64; 3], cos_tilt: f64, values: &[f64]) {
        if self.terminal.is_some() {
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
            self.terminal = Some(Crash { t, reason });
        }
    }

    /// True once a terminal crash condition was met (the runners stop there).
    pub fn crashed(&self) -> bool {
        self.terminal.is_some()
    }

    /// The first crash of either kind, by the time its violation began.
    pub fn first_crash(&self) -> Option<Crash> {
        match (self.terminal, self.outcome) {
            (Some(a), Some(b)) => Some(if b.t < a.t { b } else { a }),
            (a, b) => a.or(b),
        }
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
            crashed: self.first_crash().is_some(),
            crash: self.first_crash(),
            max_excursion_m: self.max_excursion,
            floor_contact_s: self.floor_ticks as f64 * self.tick_s,
            saturated_low_s: self.sat_low_ticks as f64 * self.tick_s,
            saturated_high_s: self.sat_high_ticks as f64 * self.tick_s,
            failsafe_hold_s: self.hold_ticks as f64 * self.tick_s,
            failsafe_level_s: self.level_ticks as f64 * self.tick_s,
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

    fn tick(t: f64, pwm: f64, ref_airborne: bool, on_floor: bool) -> TickObservation {
        TickObservation {
            t,
            pwm_pct: [pwm; 4],
            ref_airborne,
            on_floor,
            failsafe: FailsafeState::Nominal,
            off_reference: false,
        }
    }

    /// 100 Hz samples with a 3-D error of `err` [m] over [t0, t1).
    fn excursion(acc: &mut MetricsAccumulator, t0: f64, t1: f64, err: f64) {
        let n = ((t1 - t0) / 0.01).round() as u64;
        for k in 0..n {
            let e = err / 3f64.sqrt();
            acc.observe_sample(&sample(t0 + k as f64 * 0.01, e, e, e));
        }
    }

    #[test]
    fn excursion_longer_than_the_hold_time_is_a_crash_shorter_is_not() {
        let over = EXCURSION_CRASH_M + 0.1;
        // 0.40 s beyond, back, 0.40 s beyond again: never sustained.
        let mut a = MetricsAccumulator::new([false; 6]);
        excursion(&mut a, 0.0, 1.0, 0.01);
        excursion(&mut a, 1.0, 1.4, over);
        excursion(&mut a, 1.4, 1.5, 0.01);
        excursion(&mut a, 1.5, 1.9, over);
        let m = a.finish("s", "p", 1, 2.0, 0.0, LinkCounts::default());
        assert!(!m.crashed, "{m:?}");
        assert!((m.max_excursion_m - over).abs() < 1e-12);
        // 0.60 s beyond: crashed, dated where it began.
        let mut b = MetricsAccumulator::new([false; 6]);
        excursion(&mut b, 0.0, 1.0, 0.01);
        excursion(&mut b, 1.0, 1.6, over);
        let m = b.finish("s", "p", 1, 2.0, 0.0, LinkCounts::default());
        assert!(m.crashed, "{m:?}");
        let c = m.crash.expect("crash");
        assert!((c.t - 1.0).abs() < 1e-9, "{c:?}");
        assert_eq!(c.reason, "sustained excursion from the reference");
        // Just inside the distance for as long as you like: no crash.
        let mut d = MetricsAccumulator::new([false; 6]);
        excursion(&mut d, 0.0, 5.0, EXCURSION_CRASH_M - 1e-6);
        assert!(
            !d.finish("s", "p", 1, 5.0, 0.0, LinkCounts::default())
                .crashed
        );
    }

    #[test]
    fn floor_contact_counts_only_while_the_reference_is_airborne() {
        let mut a = MetricsAccumulator::new([false; 6]);
        // 0.5 s on the floor with the reference down: nothing.
        for k in 0..500 {
            a.observe_tick(&tick(k as f64 * 1e-3, 5.0, false, true));
        }
        // 0.08 s on the floor with the reference up: counted, not a crash (≤ the hold time).
        for k in 500..580 {
            a.observe_tick(&tick(k as f64 * 1e-3, 0.0, true, true));
        }
        for k in 580..600 {
            a.observe_tick(&tick(k as f64 * 1e-3, 50.0, true, false));
        }
        let m = a.finish("s", "p", 1, 0.6, 0.0, LinkCounts::default());
        assert!((m.floor_contact_s - 0.080).abs() < 1e-9, "{m:?}");
        assert!((m.saturated_low_s - 0.080).abs() < 1e-9, "{m:?}");
        assert!(!m.crashed);
        // Then 0.2 s on the floor: crashed, dated at the start of that contact.
        for k in 600..800 {
            a.observe_tick(&tick(k as f64 * 1e-3, 50.0, true, true));
        }
        let m = a.finish("s", "p", 1, 0.8, 0.0, LinkCounts::default());
        assert!((m.floor_contact_s - 0.280).abs() < 1e-9, "{m:?}");
        let c = m.crash.expect("crash");
        assert!((c.t - 0.6).abs() < 1e-9, "{c:?}");
        assert_eq!(c.reason, "on the floor while the reference is airborne");
        // A floor contact does not stop the run.
        assert!(!a.crashed());
    }

    #[test]
    fn saturation_and_failsafe_time() {
        let mut a = MetricsAccumulator::new([false; 6]);
        let t = |pwm: [f64; 4], airborne: bool, failsafe: FailsafeState| TickObservation {
            pwm_pct: pwm,
            failsafe,
            ..tick(0.0, 0.0, airborne, false)
        };
        for _ in 0..30 {
            a.observe_tick(&t([0.0, 50.0, 50.0, 50.0], true, FailsafeState::Hold));
        }
        for _ in 0..20 {
            a.observe_tick(&t(
                [100.0, 0.0, 50.0, 50.0],
                true,
                FailsafeState::LevelDescend,
            ));
        }
        for _ in 0..10 {
            // On the ground: no saturation time, but the failsafe stage still counts.
            a.observe_tick(&t([0.0; 4], false, FailsafeState::LevelDescend));
        }
        for _ in 0..40 {
            a.observe_tick(&t([99.9, 0.1, 50.0, 50.0], true, FailsafeState::Nominal));
        }
        let m = a.finish("s", "p", 1, 0.1, 0.0, LinkCounts::default());
        assert!((m.saturated_low_s - 0.050).abs() < 1e-12, "{m:?}");
        assert!((m.saturated_high_s - 0.020).abs() < 1e-12, "{m:?}");
        assert!((m.failsafe_hold_s - 0.030).abs() < 1e-12, "{m:?}");
        assert!((m.failsafe_level_s - 0.030).abs() < 1e-12, "{m:?}");
        assert_eq!(m.pwm_pct.min, 0.0);
        assert_eq!(m.pwm_pct.max, 100.0);
        assert!(!m.crashed);
    }

    #[test]
    fn first_crash_is_the_earliest_of_either_kind() {
        let mut a = MetricsAccumulator::new([false; 6]);
        excursion(&mut a, 1.0, 2.0, 2.0 * EXCURSION_CRASH_M);
        a.check_crash(1.8, &[0.0, 0.0, -1.0], -1.0, &[]);
        let m = a.finish("s", "p", 1, 2.0, 0.0, LinkCounts::default());
        assert_eq!(m.crash.map(|c| c.t), Some(1.0));
        assert!(a.crashed());
    }

    #[test]
    fn what_the_failsafe_does_on_purpose_is_not_a_crash() {
        let level = |t: f64, on_floor: bool| TickObservation {
            failsafe: FailsafeState::LevelDescend,
            ..tick(t, 40.0, true, on_floor)
        };
        // An excursion that begins while levelling and lasts 2 s after the failsafe is back to
        // nominal, then a floor contact that begins while levelling: neither is a crash.
        let mut a = MetricsAccumulator::new([false; 6]);
        a.observe_tick(&level(1.0, false));
        excursion(&mut a, 1.0, 1.2, 2.0 * EXCURSION_CRASH_M);
        a.observe_tick(&tick(1.2, 40.0, true, false));
        excursion(&mut a, 1.2, 3.2, 2.0 * EXCURSION_CRASH_M);
        excursion(&mut a, 3.2, 3.3, 0.01);
        for k in 0..2000 {
            let t = 4.0 + k as f64 * 1e-3;
            a.observe_tick(&if k < 10 {
                level(t, true)
            } else {
                tick(t, 0.0, true, true)
            });
        }
        let m = a.finish("s", "p", 1, 6.0, 0.0, LinkCounts::default());
        assert!(!m.crashed, "{m:?}");
        assert!((m.floor_contact_s - 2.0).abs() < 1e-9, "{m:?}");
        assert!((m.failsafe_level_s - 0.011).abs() < 1e-9, "{m:?}");
        // Within FAILSAFE_RECOVERY_S of the last level-descend tick (4.009 s): flying back.
        a.observe_tick(&tick(5.9, 40.0, true, false));
        excursion(&mut a, 5.9, 6.6, 2.0 * EXCURSION_CRASH_M);
        excursion(&mut a, 6.6, 6.7, 0.01);
        assert!(
            !a.finish("s", "p", 1, 7.0, 0.0, LinkCounts::default())
                .crashed
        );
        // After it, in nominal flight: a crash.
        a.observe_tick(&tick(6.1, 40.0, true, false));
        excursion(&mut a, 6.1, 6.7, 2.0 * EXCURSION_CRASH_M);
        let m = a.finish("s", "p", 1, 7.0, 0.0, LinkCounts::default());
        assert_eq!(m.crash.map(|c| c.t), Some(6.1), "{m:?}");
        // Off the reference (the ground landing) excuses the same way.
        let mut b = MetricsAccumulator::new([false; 6]);
        b.observe_tick(&TickObservation {
            off_reference: true,
            ..tick(1.0, 40.0, true, false)
        });
        excursion(&mut b, 1.0, 2.0, 2.0 * EXCURSION_CRASH_M);
        assert!(
            !b.finish("s", "p", 1, 2.0, 0.0, LinkCounts::default())
                .crashed
        );
    }
}
