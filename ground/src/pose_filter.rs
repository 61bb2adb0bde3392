//! Kalman filter for motion-capture poses: velocity from noisy, delayed positions, predicted to now.
//!
//! Each of x, y, z and ψ is an independent constant-acceleration model (state [p, ṗ, p̈]) driven by
//! white jerk of power spectral density `q` (the discrete Q is the exact integral over the step).
//! Measurements carry their capture time; the filter keeps its state at the time of the last
//! measurement it used and, for the law, predicts from there to `now` without touching the state,
//! which compensates the mocap latency. Measurements not newer than the last one used (duplicates,
//! out-of-order packets) are ignored. ψ residuals are wrapped into (−π, π] and the output ψ is
//! wrapped; the internal ψ state is continuous so the velocity does not jump at ±π.
//! A gap longer than `reset_after_s` (tracking lost) restarts the filter from the next measurement.
//!
//! What the filter refuses, each counted in [`PoseFilterStats`] and reported per measurement as a
//! [`PoseVerdict`] (the station treats only [`PoseVerdict::Accepted`] as a fresh pose):
//! - an innovation gate: a position farther than `gate_m` from the prediction is rejected (one frame
//!   1 m off is a mocap glitch, not a vehicle that jumped); `gate_run_loss` rejections in a row are a
//!   pose loss, and once `reset_after_s` has passed without an accepted measurement the filter restarts
//!   from the next one (re-acquisition, not a jump taken as truth);
//! - content staleness: a pose bit-identical to the previous one while the filter sees the body move
//!   (more than 0.1 mm between the two) is a frozen stream re-sending its last frame, not fresh
//!   whatever its stamp says; and `frozen_run` bit-identical poses in a row are a frozen stream
//!   even when the body looks still (a hovering vehicle seen by a camera system with sub-millimetre
//!   noise never repeats its pose 20 times; only a noise-free simulator does, which sets
//!   `frozen_run = 0`);
//! - stamps that go backwards or repeat;
//! - extrapolation beyond `max_extrapolation_s`: the prediction to `now` stops there instead of
//!   running the last velocity and acceleration on (the station withholds setpoints once the newest
//!   accepted pose is older than its `pose_timeout`, and the vehicle holds).

use core::time::Duration;

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

use crate::law::PoseEstimate;
use common::angle::wrap_pi;

/// Tuning of [`PoseFilter`].
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseFilterParams {
    /// Standard deviation of the position measurement noise \[m\].
    pub pos_noise_std_m: f64,
    /// Standard deviation of the ψ measurement noise \[rad\].
    pub psi_noise_std_rad: f64,
    /// White-jerk power spectral density for x, y, z [m²/s⁵], on a step without a known
    /// acceleration input: all of the motion.
    pub pos_jerk_psd: f64,
    /// White-jerk power spectral density for x, y, z on a step with the known acceleration input
    /// ([`PoseFilter::set_known_acceleration`]) [m²/s⁵]: only what the input does not know.
    pub input_jerk_psd: f64,
    /// Time constant of the input PSD's adaptation on x and y \[s\], 0..=10 (0: off, the PSD
    /// stays `input_jerk_psd`). Per axis the normalised innovation squared ν²/S is averaged over
    /// this time and the PSD multiplied by e^(ln(average)·Δt/τ) at each step: covariance
    /// matching, a right PSD's innovations have ν²/S = 1 on average, a PSD too low for the motion
    /// larger. It starts at `input_jerk_psd` and stays at or above it while the reference moves on
    /// the axis; only while it stands still (no acceleration, no jerk) may it fall to
    /// `still_min_bandwidth_rad_s`, which is where the hover's θd noise comes from. z is not
    /// adapted: it costs paper-15's MAE (2.27 → 2.38 mm in `lab`) for 0.25 mrad of θd noise
    /// (docs/paper-to-code.md, "The adapted PSD").
    pub adapt_tau_s: f64,
    /// Lowest bandwidth of the adapted x, y filter while the reference stands still, (q/r)^(1/6)
    /// \[rad/s\], 0.1..=100: sets the PSD's floor there, r·this⁶ (`lab`'s 0.5 mm: 0.002 m²/s⁵).
    /// Not 0: the adaptation multiplies the PSD, and one at 0 would never rise again.
    pub still_min_bandwidth_rad_s: f64,
    /// Highest adapted PSD [m²/s⁵], 1e-6..=1e6 (a floor above it wins).
    pub input_jerk_psd_max: f64,
    /// Lowest bandwidth of the x, y, z filter, (q/r)^(1/6) with q the jerk PSD and r the
    /// measurement variance \[rad/s\], 0..=100 (0: none): with a noisier mocap q is raised to
    /// r·this⁶, because the loop does not fly a slower filter (at 5 mm of noise, 4.0 rad/s lost
    /// half the MAE and 3.2 rad/s crashed 5/5; docs/paper-to-code.md, "Desired-angle rates").
    pub min_bandwidth_rad_s: f64,
    /// White-jerk power spectral density for ψ [rad²/s⁵].
    pub psi_jerk_psd: f64,
    /// Restart after this long without a usable measurement \[s\].
    pub reset_after_s: f64,
    /// Innovation gate: a position this far from the prediction is rejected \[m\], 0.01..=10.
    pub gate_m: f64,
    /// Gate rejections in a row that count as a pose loss \[count\], 1..=1000.
    pub gate_run_loss: u32,
    /// Longest prediction from the last accepted measurement to `now` \[s\], 0..=1.
    pub max_extrapolation_s: f64,
    /// Bit-identical poses in a row after which the stream is frozen whatever the motion
    /// \[count\], 0..=1000; 0 turns the test off (a noise-free source, as sim-link's `ideal`).
    pub frozen_run: u32,
}

impl Default for PoseFilterParams {
    /// Tuned for the `lab` profile: 0.5 mm / 100 Hz mocap and the paper's trajectories
    /// (jerk up to ≈ 16 m/s³ in y of (15)).
    fn default() -> Self {
        PoseFilterParams {
            pos_noise_std_m: 0.5e-3,
            psi_noise_std_rad: 2e-3,
            pos_jerk_psd: 10.0,
            // θd at hover in `lab` 6.8 mrad RMS (10 m²/s⁵: 12.2), every MAE of the acceptance
            // cases and the envelope better than 10's; 0.02 reaches 3 mrad but loses the envelope
            // (docs/paper-to-code.md, "Desired-angle rates").
            input_jerk_psd: 1.0,
            // θd at hover in `lab` 6.90 → 2.84 mrad, the paper cases and the envelope as with
            // the PSD fixed (docs/paper-to-code.md, "The adapted PSD").
            adapt_tau_s: 0.1,
            still_min_bandwidth_rad_s: 4.5,
            input_jerk_psd_max: 10.0,
            // `lab` (0.5 mm) with the input is above it at 8.3 rad/s; 5 mm gets q = 1.17 m²/s⁵.
            min_bandwidth_rad_s: 6.0,
            psi_jerk_psd: 20.0,
            reset_after_s: 0.5,
            // At 100 Hz a vehicle at 2 m/s moves 2 cm a frame; the prediction is good to millimetres.
            gate_m: 0.25,
            // 50 ms of rejected frames at 100 Hz.
            gate_run_loss: 5,
            // Twice the pose timeout's share of a normal latency: 0.1 s.
            max_extrapolation_s: 0.1,
            // 0.2 s at 100 Hz: with 0.5 mm of noise, a genuine repeat of all four values is a
            // one-in-millions event per frame, twenty in a row never happens.
            frozen_run: 20,
        }
    }
}

/// One motion-capture sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseMeasurement {
    /// Position x, y, z \[m\], NED.
    pub pos: Vector3<f64>,
    /// Yaw ψ \[rad\].
    pub psi: f64,
    /// When the cameras captured it (now − latency), same epoch as `now`.
    pub captured_at: Duration,
}

/// Motion between two poses [m] above which bit-identical poses cannot be genuine: well above the
/// f32 resolution of a lab-sized position (≈ 1e-7 m), well below any mocap noise (≈ 1e-4 m and more).
/// A vehicle at rest (on the floor, a noise-free simulator's converged hover) may repeat its pose.
const FROZEN_MOTION_M: f64 = 1e-4;

/// What the filter did with one measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseVerdict {
    /// Used: the pose is fresh.
    Accepted,
    /// Farther than the gate from the prediction.
    Gated,
    /// Bit-identical to the previous measurement while the body moves, or the `frozen_run`-th
    /// identical one in a row or later (a frozen stream).
    Repeated,
    /// Its capture stamp is not newer than the last one used.
    OutOfOrder,
    /// NaN or infinite values.
    NotFinite,
}

/// Counters of refused measurements for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct PoseFilterStats {
    /// Rejected by the innovation gate [count].
    pub gated: u64,
    /// Runs of `gate_run_loss` gate rejections in a row (pose losses) [count].
    pub gate_losses: u64,
    /// Bit-identical repeats refused [count].
    pub repeated: u64,
    /// Runs of `frozen_run` identical poses or more (frozen streams while still) [count].
    pub frozen_runs: u64,
    /// Stamps not newer than the last one used [count].
    pub out_of_order: u64,
    /// Not finite [count].
    pub not_finite: u64,
    /// Restarts after `reset_after_s` without an accepted measurement [count].
    pub resets: u64,
}

/// One axis: state [p, v, a] and covariance.
#[derive(Debug, Clone, Copy)]
struct Axis {
    x: Vector3<f64>,
    p: Matrix3<f64>,
}

fn transition(dt: f64) -> Matrix3<f64> {
    Matrix3::new(1.0, dt, 0.5 * dt * dt, 0.0, 1.0, dt, 0.0, 0.0, 1.0)
}

fn process_noise(q: f64, dt: f64) -> Matrix3<f64> {
    let (d2, d3) = (dt * dt, dt * dt * dt);
    let (d4, d5) = (d3 * dt, d3 * d2);
    Matrix3::new(
        d5 / 20.0,
        d4 / 8.0,
        d3 / 6.0,
        d4 / 8.0,
        d3 / 3.0,
        d2 / 2.0,
        d3 / 6.0,
        d2 / 2.0,
        dt,
    ) * q
}

impl Axis {
    fn new(p0: f64, r: f64) -> Self {
        Axis {
            x: Vector3::new(p0, 0.0, 0.0),
            // Position as good as one measurement; velocity and acceleration unknown (±1 m/s, ±10 m/s²).
            p: Matrix3::from_diagonal(&Vector3::new(r, 1.0, 100.0)),
        }
    }

    /// One step of `dt` \[s\] with the known jerk `j` \[m/s³\] (constant over the step) as input.
    fn predict(&mut self, dt: f64, q: f64, j: f64) {
        let f = transition(dt);
        self.x = f * self.x + Vector3::new(dt * dt * dt / 6.0, dt * dt / 2.0, dt) * j;
        self.p = f * self.p * f.transpose() + process_noise(q, dt);
    }

    /// Scalar update with measurement residual `y` and variance `r` (H = [1 0 0]).
    fn update(&mut self, y: f64, r: f64) {
        let s = self.p[(0, 0)] + r;
        let k = self.p.column(0) / s;
        self.x += k * y;
        let p0 = self.p.row(0).into_owned();
        self.p -= k * p0;
        // Keep P symmetric against rounding.
        self.p = (self.p + self.p.transpose()) * 0.5;
    }

    /// Position, rate and acceleration predicted `dt` \[s\] ahead (constant acceleration).
    fn extrapolate(&self, dt: f64) -> (f64, f64, f64) {
        (
            self.x[0] + self.x[1] * dt + 0.5 * self.x[2] * dt * dt,
            self.x[1] + self.x[2] * dt,
            self.x[2],
        )
    }
}

/// One step of the PSD's adaptation: `nis` this step's ν²/S, `k` = Δt/τ (≤ 1), the PSD kept
/// within `floor..=max(floor, ceil)` [m²/s⁵].
fn adapt_step((q, mean): &mut (f64, f64), nis: f64, k: f64, floor: f64, ceil: f64) {
    if !nis.is_finite() {
        return;
    }
    *mean += (nis - *mean) * k;
    // `mean` > 0 once any innovation was non-zero; a run of exact zeros (a noise-free source)
    // takes it to 0, ln → −∞, and the PSD to its floor, as it should.
    *q = (*q * (mean.ln() * k).exp()).clamp(floor, ceil.max(floor));
}

/// Per-axis constant-acceleration Kalman filter with latency compensation (sans-IO).
#[derive(Debug, Clone)]
pub struct PoseFilter {
    params: PoseFilterParams,
    axes: Option<([Axis; 4], Duration)>,
    last_raw: Option<(Vector3<f64>, f64)>,
    /// Identical poses in a row after the first.
    same_run: u32,
    gate_run: u32,
    stats: PoseFilterStats,
    /// The known acceleration [m/s²] at the next measurement's capture time, and at the last one's.
    acc_input: Option<Vector3<f64>>,
    acc_last: Option<Vector3<f64>>,
    /// x and y: the adapted input PSD [m²/s⁵] and the averaged ν²/S.
    adapt: [(f64, f64); 2],
    /// x and y: whether the reference stands still at the next measurement's capture.
    still: [bool; 2],
}

impl PoseFilter {
    /// A filter that has seen nothing yet.
    pub fn new(params: PoseFilterParams) -> Self {
        PoseFilter {
            params,
            axes: None,
            last_raw: None,
            same_run: 0,
            gate_run: 0,
            stats: PoseFilterStats::default(),
            acc_input: None,
            acc_last: None,
            adapt: [(params.input_jerk_psd, 1.0); 2],
            still: [false; 2],
        }
    }

    /// Whether the reference stands still (no acceleration, no jerk) on x and y at the capture
    /// time of the next measurement: only then may the adapted PSD fall below `input_jerk_psd`.
    pub fn set_reference_still(&mut self, still: [bool; 2]) {
        self.still = still;
    }

    /// The input steps' PSD of x and y now [m²/s⁵] (`input_jerk_psd` unless adapted).
    pub fn input_psd(&self) -> [f64; 2] {
        self.adapt.map(|(q, _)| q)
    }

    /// The known acceleration of x, y, z [m/s²] at the capture time of the next measurement (what
    /// the vehicle was commanded to do, e.g. the reference's acceleration while it follows it), or
    /// `None` when nothing is known. The prediction to that measurement takes the change since the
    /// previous measurement's as a constant jerk over the step, so the filter's acceleration state
    /// carries only what the input does not know and its jerk PSD covers only that; a step with
    /// either end unknown has no input.
    pub fn set_known_acceleration(&mut self, acc: Option<Vector3<f64>>) {
        self.acc_input = acc.filter(|a| a.iter().all(|v| v.is_finite()));
    }

    /// The tuning.
    pub fn params(&self) -> &PoseFilterParams {
        &self.params
    }

    /// Whether a measurement has been used since creation or the last reset.
    pub fn is_initialised(&self) -> bool {
        self.axes.is_some()
    }

    /// Forgets everything.
    pub fn reset(&mut self) {
        self.axes = None;
        self.adapt = [(self.params.input_jerk_psd, 1.0); 2];
    }

    /// Time of the last measurement used.
    pub fn last_capture(&self) -> Option<Duration> {
        self.axes.map(|(_, t)| t)
    }

    /// Uses `meas` (unless it is stale or not finite) and returns the estimate predicted to `now`.
    pub fn update(&mut self, meas: &PoseMeasurement, now: Duration) -> PoseEstimate {
        self.update_checked(meas, now).0
    }

    /// As [`Self::update`], with what was done with `meas`.
    pub fn update_checked(
        &mut self,
        meas: &PoseMeasurement,
        now: Duration,
    ) -> (PoseEstimate, PoseVerdict) {
        let verdict = self.check(meas);
        match verdict {
            PoseVerdict::Accepted => self.ingest(meas),
            PoseVerdict::Gated => self.stats.gated += 1,
            PoseVerdict::Repeated => self.stats.repeated += 1,
            PoseVerdict::OutOfOrder => self.stats.out_of_order += 1,
            PoseVerdict::NotFinite => self.stats.not_finite += 1,
        }
        if verdict == PoseVerdict::Gated {
            self.gate_run += 1;
            if self.gate_run == self.params.gate_run_loss {
                self.stats.gate_losses += 1;
            }
        } else if verdict == PoseVerdict::Accepted {
            self.gate_run = 0;
        }
        (self.predict(now), verdict)
    }

    /// Whether the latest measurements ended a run of `gate_run_loss` gate rejections or more (a pose
    /// loss: the station withholds setpoints as for no pose).
    pub fn in_gate_loss(&self) -> bool {
        self.gate_run >= self.params.gate_run_loss
    }

    /// Whether the latest measurement was the `frozen_run`-th identical pose in a row or later (a
    /// frozen stream: the station withholds setpoints as for no pose).
    pub fn in_frozen_run(&self) -> bool {
        self.params.frozen_run > 0 && self.same_run >= self.params.frozen_run
    }

    /// Refusal counters.
    pub fn stats(&self) -> PoseFilterStats {
        self.stats
    }

    fn check(&mut self, meas: &PoseMeasurement) -> PoseVerdict {
        let finite = meas.pos.iter().all(|v| v.is_finite()) && meas.psi.is_finite();
        if !finite {
            return PoseVerdict::NotFinite;
        }
        let raw = (meas.pos, meas.psi);
        let repeated = self.last_raw == Some(raw);
        self.last_raw = Some(raw);
        self.same_run = if repeated {
            self.same_run.saturating_add(1)
        } else {
            0
        };
        if self.in_frozen_run() {
            if self.same_run == self.params.frozen_run {
                self.stats.frozen_runs += 1;
            }
            return PoseVerdict::Repeated;
        }
        let Some((axes, t_last)) = &self.axes else {
            return PoseVerdict::Accepted;
        };
        if meas.captured_at <= *t_last {
            return PoseVerdict::OutOfOrder;
        }
        let gap = (meas.captured_at - *t_last).as_secs_f64();
        let speed = Vector3::new(axes[0].x[1], axes[1].x[1], axes[2].x[1]).norm();
        if repeated && speed * gap > FROZEN_MOTION_M {
            // A body the filter sees moving cannot give the same pose twice: the stream is frozen.
            // Checked before the restart below, so a frozen stream is never re-acquired as truth.
            return PoseVerdict::Repeated;
        }
        if gap > self.params.reset_after_s {
            // Tracking was lost long enough that the old state says nothing: start over from this one.
            return PoseVerdict::Accepted;
        }
        let predicted = Vector3::new(
            axes[0].extrapolate(gap).0,
            axes[1].extrapolate(gap).0,
            axes[2].extrapolate(gap).0,
        );
        if (meas.pos - predicted).norm() > self.params.gate_m {
            return PoseVerdict::Gated;
        }
        PoseVerdict::Accepted
    }

    fn ingest(&mut self, meas: &PoseMeasurement) {
        let prm = self.params;
        let r_pos = prm.pos_noise_std_m * prm.pos_noise_std_m;
        let r_psi = prm.psi_noise_std_rad * prm.psi_noise_std_rad;
        if let Some((_, t_last)) = self.axes
            && meas
                .captured_at
                .checked_sub(t_last)
                .is_some_and(|gap| gap.as_secs_f64() > prm.reset_after_s)
        {
            self.axes = None;
            self.adapt = [(prm.input_jerk_psd, 1.0); 2];
            self.stats.resets += 1;
        }
        match &mut self.axes {
            None => {
                self.axes = Some((
                    [
                        Axis::new(meas.pos.x, r_pos),
                        Axis::new(meas.pos.y, r_pos),
                        Axis::new(meas.pos.z, r_pos),
                        Axis::new(meas.psi, r_psi),
                    ],
                    meas.captured_at,
                ));
            }
            Some((axes, t_last)) => {
                if meas.captured_at <= *t_last {
                    return; // duplicate or out of order
                }
                let dt = (meas.captured_at - *t_last).as_secs_f64();
                let input = match (self.acc_input, self.acc_last) {
                    (Some(a), Some(b)) => Some((a - b) / dt),
                    _ => None,
                };
                let q_floor = r_pos * prm.min_bandwidth_rad_s.powi(6);
                let adapting = prm.adapt_tau_s > 0.0 && input.is_some();
                for (i, ax) in axes.iter_mut().enumerate() {
                    let (q, j) = match (i, input) {
                        (3, _) => (prm.psi_jerk_psd, 0.0),
                        // The adapted PSD carries its own floor (`adapt_step`).
                        (0 | 1, Some(j)) if adapting => (self.adapt[i].0, j[i]),
                        (_, Some(j)) => (prm.input_jerk_psd.max(q_floor), j[i]),
                        (_, None) => (prm.pos_jerk_psd.max(q_floor), 0.0),
                    };
                    ax.predict(dt, q, j);
                }
                for (i, (ax, m)) in axes.iter_mut().zip(meas.pos.iter()).enumerate() {
                    let y = m - ax.x[0];
                    let s = ax.p[(0, 0)] + r_pos;
                    ax.update(y, r_pos);
                    if adapting && i < 2 {
                        let floor = if self.still[i] {
                            r_pos * prm.still_min_bandwidth_rad_s.powi(6)
                        } else {
                            prm.input_jerk_psd.max(q_floor)
                        };
                        let k = (dt / prm.adapt_tau_s).min(1.0);
                        adapt_step(
                            &mut self.adapt[i],
                            y * y / s,
                            k,
                            floor,
                            prm.input_jerk_psd_max,
                        );
                    }
                }
                let y = wrap_pi(meas.psi - axes[3].x[0]);
                axes[3].update(y, r_psi);
                *t_last = meas.captured_at;
            }
        }
        self.acc_last = self.acc_input;
    }

    /// The estimate extrapolated from the last measurement to `now` (state unchanged).
    /// Before the first measurement: all zero.
    pub fn predict(&self, now: Duration) -> PoseEstimate {
        let Some((axes, t_last)) = &self.axes else {
            return PoseEstimate::default();
        };
        // A `now` before the last capture (clock skew) is treated as "no extrapolation"; beyond
        // `max_extrapolation_s` the last velocity and acceleration are not run on further.
        let dt = now
            .saturating_sub(*t_last)
            .as_secs_f64()
            .min(self.params.max_extrapolation_s);
        let (x, vx, ax) = axes[0].extrapolate(dt);
        let (y, vy, ay) = axes[1].extrapolate(dt);
        let (z, vz, az) = axes[2].extrapolate(dt);
        let (psi, psi_rate, psi_acc) = axes[3].extrapolate(dt);
        PoseEstimate {
            pos: Vector3::new(x, y, z),
            vel: Vector3::new(vx, vy, vz),
            acc: Vector3::new(ax, ay, az),
            psi: wrap_pi(psi),
            psi_rate,
            psi_acc,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_like::Lcg;

    /// A tiny deterministic Gaussian source (Box–Muller on a 64-bit LCG) so the test needs no crate.
    mod rand_like {
        pub struct Lcg(pub u64);
        impl Lcg {
            fn uniform(&mut self) -> f64 {
                self.0 = self
                    .0
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            }
            pub fn gauss(&mut self) -> f64 {
                let (u1, u2) = (self.uniform(), self.uniform());
                (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
            }
        }
    }

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn velocity_beats_finite_difference_on_noisy_delayed_sinusoid() {
        // 0.5 sin(k t/π) at the paper's x (k = 5) and y (k = 10) frequencies of (15).
        for k in [5.0, 10.0] {
            velocity_rms(k / core::f64::consts::PI);
        }
    }

    /// 100 Hz, 0.5 mm noise, 10 ms latency; asserts and returns nothing.
    fn velocity_rms(w: f64) {
        let (amp, noise, latency) = (0.5, 0.5e-3, 0.010);
        let mut f = PoseFilter::new(PoseFilterParams::default());
        let mut rng = Lcg(7);
        let (mut se_kf, mut se_fd, mut n) = (0.0, 0.0, 0);
        let mut prev: Option<f64> = None;
        for k in 0..3000 {
            let now = 0.01 * k as f64 + latency;
            let t_cap = now - latency;
            let meas = PoseMeasurement {
                pos: Vector3::new(amp * (w * t_cap).sin() + noise * rng.gauss(), 0.0, 0.0),
                psi: 0.0,
                captured_at: Duration::from_secs_f64(t_cap),
            };
            let est = f.update(&meas, Duration::from_secs_f64(now));
            let true_v = amp * w * (w * now).cos();
            if let Some(p) = prev
                && k > 200
            {
                let fd = (meas.pos.x - p) / 0.01;
                se_fd += (fd - true_v).powi(2);
                se_kf += (est.vel.x - true_v).powi(2);
                n += 1;
            }
            prev = Some(meas.pos.x);
        }
        let (rms_kf, rms_fd) = ((se_kf / n as f64).sqrt(), (se_fd / n as f64).sqrt());
        eprintln!(
            "ω = {w:.3} rad/s: velocity RMS error Kalman {rms_kf:.4} m/s, finite difference {rms_fd:.4} m/s"
        );
        assert!(rms_kf < 0.35 * rms_fd, "Kalman {rms_kf} vs FD {rms_fd}");
        assert!(rms_kf < 0.03, "Kalman {rms_kf} m/s");
    }

    /// Velocity RMS error [m/s] on 0.5 sin(3t) at 100 Hz with 0.5 mm noise, t > 2 s, the jerk PSD
    /// of the steps 1 m²/s⁵, with or without the true acceleration as the known input.
    fn velocity_rms_with_input(known: bool) -> f64 {
        let prm = PoseFilterParams {
            pos_jerk_psd: 1.0,
            input_jerk_psd: 1.0,
            ..PoseFilterParams::default()
        };
        let mut f = PoseFilter::new(prm);
        let mut rng = Lcg(11);
        let (mut se, mut n) = (0.0, 0);
        for k in 0..1000u64 {
            let t = 0.01 * k as f64;
            f.set_known_acceleration(known.then(|| Vector3::new(-4.5 * (3.0 * t).sin(), 0.0, 0.0)));
            let meas = PoseMeasurement {
                pos: Vector3::new(0.5 * (3.0 * t).sin() + 0.5e-3 * rng.gauss(), 0.0, 0.0),
                psi: 0.0,
                captured_at: ms(10 * k),
            };
            let est = f.update(&meas, ms(10 * k));
            if t > 2.0 {
                se += (est.vel.x - 1.5 * (3.0 * t).cos()).powi(2);
                n += 1;
            }
        }
        (se / n as f64).sqrt()
    }

    #[test]
    fn the_known_acceleration_removes_the_lag_of_a_slow_filter() {
        let (with, without) = (
            velocity_rms_with_input(true),
            velocity_rms_with_input(false),
        );
        // Measured: 0.0087 m/s with the input (its noise), 0.0246 without (the lag of a
        // 1 m²/s⁵ filter on 13.5 m/s³ of jerk).
        assert!(with < 0.4 * without, "with {with} without {without}");
        assert!(with < 0.0095, "with {with}");
    }

    /// A hover on x at 100 Hz, 0.5 mm noise, the reference still and the known input 0, with the
    /// body's own motion `body(t)` [m] (unknown to the input): the filter, the velocity RMS error
    /// [m/s] and the geometric mean of the x PSD [m²/s⁵] for t > 5 s, and the first time [s] after
    /// 5 s the adapted x PSD exceeds `input_jerk_psd`.
    fn hover(
        adapt_tau_s: f64,
        body: impl Fn(f64) -> (f64, f64),
    ) -> (PoseFilter, f64, f64, Option<f64>) {
        let mut f = PoseFilter::new(PoseFilterParams {
            adapt_tau_s,
            ..PoseFilterParams::default()
        });
        let mut rng = Lcg(5);
        let (mut se, mut n, mut raised, mut log_q) = (0.0, 0, None, 0.0);
        for k in 0..2000u64 {
            let t = 0.01 * k as f64;
            f.set_known_acceleration(Some(Vector3::zeros()));
            f.set_reference_still([true, true]);
            let (p, v) = body(t);
            let meas = PoseMeasurement {
                pos: Vector3::new(p + 0.5e-3 * rng.gauss(), 0.0, 0.0),
                psi: 0.0,
                captured_at: ms(10 * k),
            };
            let est = f.update(&meas, ms(10 * k));
            if t > 5.0 {
                se += (est.vel.x - v).powi(2);
                log_q += f.input_psd()[0].ln();
                n += 1;
                if raised.is_none() && f.input_psd()[0] > f.params().input_jerk_psd {
                    raised = Some(t - 5.0);
                }
            }
        }
        let n = f64::from(n);
        (f, (se / n).sqrt(), (log_q / n).exp(), raised)
    }

    #[test]
    fn at_a_still_reference_the_adapted_psd_falls_to_its_floor_and_the_velocity_noise_with_it() {
        let still = |_| (0.0, 0.0);
        let (_, rms, q, raised) = hover(0.1, still);
        let (_, fixed_rms, fixed_q, _) = hover(0.0, still);
        assert_eq!(fixed_q, 1.0);
        // The floor: r·4.5⁶ = 0.5 mm² · 8304 = 0.0021 m²/s⁵. Measured: geometric mean 0.0052
        // from 1 (covariance matching finds next to nothing the input misses, and wanders).
        let floor = 0.5e-3f64.powi(2) * 4.5f64.powi(6);
        assert!(q < 3.0 * floor, "x PSD {q} against the floor {floor}");
        assert_eq!(raised, None);
        // Measured: 2.8 mm/s RMS adapted, 8.3 fixed at 1 m²/s⁵.
        assert!(rms < 0.4 * fixed_rms, "adapted {rms} fixed {fixed_rms}");
    }

    #[test]
    fn a_motion_the_input_does_not_know_raises_the_adapted_psd_within_a_fraction_of_a_second() {
        // From t = 5 s the body sways 1 cm at 10 rad/s (1 m/s², a gust the reference and the
        // input know nothing of).
        let sway = |t: f64| {
            let s = (t - 5.0).max(0.0);
            (
                0.01 * (10.0 * s).sin(),
                0.1 * (10.0 * s).cos() * f64::from(t > 5.0),
            )
        };
        let (adapted, rms, q, raised) = hover(0.1, sway);
        let (_, fixed_rms, _, _) = hover(0.0, sway);
        let raised = raised.expect("the PSD rises");
        // Measured: above 1 m²/s⁵ 0.26 s into the sway, geometric mean 4.1 over the 15 s; the
        // velocity error 18.9 mm/s RMS, fixed at 1: 19.7.
        assert!(raised < 0.3, "raised after {raised} s");
        assert!(q > 2.0, "x PSD {q}");
        assert!(rms < fixed_rms, "adapted {rms} fixed {fixed_rms}");
        // While the reference moves the PSD never falls below `input_jerk_psd`.
        let mut f = adapted;
        f.set_reference_still([false, false]);
        let mut rng = Lcg(9);
        for k in 2000..2500u64 {
            f.set_known_acceleration(Some(Vector3::zeros()));
            let meas = PoseMeasurement {
                pos: Vector3::new(0.5e-3 * rng.gauss(), 0.0, 0.0),
                psi: 0.0,
                captured_at: ms(10 * k),
            };
            f.update(&meas, ms(10 * k));
            assert!(f.input_psd()[0] >= f.params().input_jerk_psd);
        }
    }

    #[test]
    fn predicts_to_now_through_latency() {
        // Constant velocity 1 m/s in y, noise-free, 20 ms latency: the estimate is at the true
        // present position, not the delayed one.
        let mut f = PoseFilter::new(PoseFilterParams::default());
        let mut est = PoseEstimate::default();
        for k in 0..200u64 {
            let t_cap = ms(10 * k);
            let meas = PoseMeasurement {
                pos: Vector3::new(0.0, t_cap.as_secs_f64(), -1.0),
                psi: 0.3,
                captured_at: t_cap,
            };
            est = f.update(&meas, t_cap + ms(20));
        }
        let now = ms(10 * 199 + 20).as_secs_f64();
        assert!((est.pos.y - now).abs() < 1e-4, "{} vs {now}", est.pos.y);
        assert!((est.vel.y - 1.0).abs() < 1e-3);
        assert!((est.pos.z + 1.0).abs() < 1e-6 && (est.psi - 0.3).abs() < 1e-6);
    }

    #[test]
    fn stale_and_duplicate_measurements_are_ignored() {
        let mut f = PoseFilter::new(PoseFilterParams::default());
        let m = |x: f64, t: u64| PoseMeasurement {
            pos: Vector3::new(x, 0.0, 0.0),
            psi: 0.0,
            captured_at: ms(t),
        };
        f.update(&m(0.0, 100), ms(100));
        f.update(&m(0.001, 110), ms(110));
        let before = f.predict(ms(120));
        // Duplicate stamp with a wild value, and an older sample: no effect.
        f.update(&m(5.0, 110), ms(120));
        f.update(&m(-5.0, 50), ms(120));
        assert_eq!(f.predict(ms(120)), before);
        assert_eq!(f.last_capture(), Some(ms(110)));
        // Non-finite measurement: ignored.
        f.update(
            &PoseMeasurement {
                pos: Vector3::new(f64::NAN, 0.0, 0.0),
                psi: 0.0,
                captured_at: ms(130),
            },
            ms(130),
        );
        assert_eq!(f.last_capture(), Some(ms(110)));
    }

    #[test]
    fn yaw_wraps_without_a_velocity_jump() {
        // ψ turning at +1 rad/s through +π.
        let mut f = PoseFilter::new(PoseFilterParams::default());
        let mut est = PoseEstimate::default();
        for k in 0..300u64 {
            let t = 0.01 * k as f64;
            let meas = PoseMeasurement {
                pos: Vector3::zeros(),
                psi: wrap_pi(2.0 + t),
                captured_at: ms(10 * k),
            };
            est = f.update(&meas, ms(10 * k));
            if k > 50 {
                assert!(
                    (est.psi_rate - 1.0).abs() < 0.01,
                    "k={k} rate {}",
                    est.psi_rate
                );
            }
        }
        assert!((est.psi - wrap_pi(2.0 + 2.99)).abs() < 1e-3);
        assert!(est.psi <= core::f64::consts::PI && est.psi > -core::f64::consts::PI);
    }

    #[test]
    fn restarts_after_a_long_gap() {
        let mut f = PoseFilter::new(PoseFilterParams::default());
        for k in 0..50u64 {
            let meas = PoseMeasurement {
                pos: Vector3::new(0.01 * k as f64, 0.0, 0.0),
                psi: 0.0,
                captured_at: ms(10 * k),
            };
            f.update(&meas, ms(10 * k));
        }
        // Tracking lost for 2 s; the vehicle reappears elsewhere: no stale velocity carried over.
        let meas = PoseMeasurement {
            pos: Vector3::new(3.0, 0.0, 0.0),
            psi: 0.0,
            captured_at: ms(2490),
        };
        let est = f.update(&meas, ms(2490));
        assert_eq!(est.pos.x, 3.0);
        assert_eq!(est.vel.x, 0.0);
    }

    fn at(pos: Vector3<f64>, t: Duration) -> PoseMeasurement {
        PoseMeasurement {
            pos,
            psi: 0.0,
            captured_at: t,
        }
    }

    #[test]
    fn a_one_metre_jump_is_gated_and_a_run_of_them_is_a_loss_then_a_restart() {
        let mut f = PoseFilter::new(PoseFilterParams::default());
        // Hovering with 0.1 mm of alternating noise (bit-identical poses would be repeats).
        let p = |k: u64| Vector3::new(0.0, 1e-4 * (k % 2) as f64, -0.5);
        for k in 1..=50 {
            f.update(&at(p(k), ms(10 * k)), ms(10 * k));
        }
        let jump = |k: u64| p(k) + Vector3::new(1.0, 0.0, 0.0);
        let (est, v) = f.update_checked(&at(jump(51), ms(510)), ms(510));
        assert_eq!(v, PoseVerdict::Gated);
        assert!((est.pos - p(0)).norm() < 1e-3, "the estimate ignored it");
        assert!(!f.in_gate_loss());
        // Back on the truth: accepted, the run is over.
        assert_eq!(
            f.update_checked(&at(p(52), ms(520)), ms(520)).1,
            PoseVerdict::Accepted
        );
        // The jump persists: 5 rejections in a row are a pose loss …
        for k in 53..58 {
            let t = ms(10 * k);
            assert_eq!(f.update_checked(&at(jump(k), t), t).1, PoseVerdict::Gated);
        }
        assert!(f.in_gate_loss());
        // … and after reset_after_s (0.5 s) without an accepted pose the filter restarts there.
        let t = ms(1030);
        assert_eq!(
            f.update_checked(&at(jump(104), t), t).1,
            PoseVerdict::Accepted
        );
        assert!(!f.in_gate_loss());
        assert!((f.predict(t).pos - jump(104)).norm() < 1e-9);
        let s = f.stats();
        assert_eq!((s.gated, s.gate_losses, s.resets, s.repeated), (6, 1, 1, 0));
    }

    #[test]
    fn repeats_and_backward_stamps_are_not_fresh_and_extrapolation_stops() {
        let mut f = PoseFilter::new(PoseFilterParams::default());
        // Moving at 1 m/s in x.
        for k in 1..=50u64 {
            let t = ms(10 * k);
            f.update(&at(Vector3::new(t.as_secs_f64(), 0.0, -0.5), t), t);
        }
        let last = Vector3::new(0.5, 0.0, -0.5);
        assert_eq!(
            f.update_checked(&at(last, ms(510)), ms(510)).1,
            PoseVerdict::Repeated
        );
        let back = Vector3::new(0.49, 0.0, -0.5);
        assert_eq!(
            f.update_checked(&at(back, ms(400)), ms(520)).1,
            PoseVerdict::OutOfOrder
        );
        let s = f.stats();
        assert_eq!((s.repeated, s.out_of_order), (1, 1));
        // 1 s without a pose: predicted 0.1 s on (0.6 m), not 1 s (1.5 m).
        let est = f.predict(ms(1500));
        assert!((est.pos.x - 0.6).abs() < 0.01, "{}", est.pos.x);
    }

    #[test]
    fn a_stream_frozen_while_hovering_is_refused_from_the_frozen_run_th_repeat() {
        let hover = |k: u64| Vector3::new(0.0, 1e-4 * (k % 2) as f64, -0.5);
        for frozen_run in [20, 0] {
            let mut f = PoseFilter::new(PoseFilterParams {
                frozen_run,
                ..PoseFilterParams::default()
            });
            for k in 1..=50 {
                let t = ms(10 * k);
                assert_eq!(
                    f.update_checked(&at(hover(k), t), t).1,
                    PoseVerdict::Accepted
                );
            }
            // The stream freezes on frame 50's pose, with fresh stamps: the body looks still, so
            // only the run length gives it away.
            let verdicts: Vec<_> = (51..=80)
                .map(|k| f.update_checked(&at(hover(50), ms(10 * k)), ms(10 * k)).1)
                .collect();
            let refused = verdicts
                .iter()
                .filter(|v| **v == PoseVerdict::Repeated)
                .count();
            if frozen_run == 0 {
                assert_eq!(refused, 0, "the test is off for a noise-free source");
                continue;
            }
            // Repeats 1..=19 pass, the 20th (frame 70) and later are refused.
            assert_eq!(refused, 11);
            assert_eq!(verdicts[18], PoseVerdict::Accepted);
            assert_eq!(verdicts[19], PoseVerdict::Repeated);
            assert!(f.in_frozen_run());
            // It moves again: fresh at once, one run counted.
            let t = ms(810);
            assert_eq!(
                f.update_checked(&at(hover(81), t), t).1,
                PoseVerdict::Accepted
            );
            assert!(!f.in_frozen_run());
            let s = f.stats();
            assert_eq!((s.frozen_runs, s.repeated), (1, 11));
        }
    }
}
