//! Time allocation: how long each leg takes.
//!
//! 1. A first guess per leg from a trapezoidal speed profile under its speed and acceleration limits
//!    (the acceleration limit is the smaller of `max_accel_mps2` and g·tan(`max_tilt_deg`)), and the
//!    yaw turn at the yaw-rate limit; at least [`MIN_SEGMENT_S`].
//! 2. Legs between two waypoints with a `t` share that interval in proportion to their guesses; their
//!    durations are then fixed (only the feasibility check of [`super::check`] applies to them).
//! 3. The free legs are rescaled until each one's peak speed, acceleration, tilt and yaw rate meet
//!    the limits: a leg flown k times slower has k times the speed and k² the acceleration, so its
//!    duration is multiplied by the largest of `v/v_max`, `√(a/a_max)`, `√(tan tilt/tan tilt_max)`,
//!    `ψ̇/ψ̇_max`. First in both directions (legs far under their limits get shorter, 20 rounds),
//!    then only longer until no free leg exceeds a limit.

use std::sync::Arc;

use super::minsnap;
use super::spec::{PlanLimits, WaypointSpec};
use super::{Plan, PlanError};
use crate::gains::PAPER_GRAVITY;
use crate::waveform::Deriv;

/// Shortest leg the allocation makes \[s\].
pub const MIN_SEGMENT_S: f64 = 0.2;

/// Samples per leg when measuring its peaks during the allocation.
const SAMPLES: usize = 64;

/// A limit counts as met within this relative margin.
const TOLERANCE: f64 = 1e-3;

/// Peak values of one leg.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Peaks {
    /// ‖v‖ [m/s].
    pub speed: f64,
    /// ‖a‖ [m/s²].
    pub accel: f64,
    /// Tilt of the thrust from vertical, `atan(‖a_xy‖ / (g − a_z))` \[rad\] (π/2 if g − a_z ≤ 0).
    pub tilt: f64,
    /// |ψ̇| [rad/s].
    pub yaw_rate: f64,
}

/// Thrust tilt \[rad\] for the acceleration `[ẍ, ÿ, z̈]` (NED) at gravity `g`.
pub fn thrust_tilt(a: [f64; 3], g: f64) -> f64 {
    let up = g - a[2];
    let h = a[0].hypot(a[1]);
    if up <= 0.0 {
        core::f64::consts::FRAC_PI_2
    } else {
        h.atan2(up)
    }
}

/// Peak values from the four derivative samples of one instant.
fn peaks_at(d: [Deriv; 4]) -> Peaks {
    let [x, y, z, psi] = d;
    Peaks {
        speed: (x[1] * x[1] + y[1] * y[1] + z[1] * z[1]).sqrt(),
        accel: (x[2] * x[2] + y[2] * y[2] + z[2] * z[2]).sqrt(),
        tilt: thrust_tilt([x[2], y[2], z[2]], PAPER_GRAVITY),
        yaw_rate: psi[1].abs(),
    }
}

fn max_peaks(a: Peaks, b: Peaks) -> Peaks {
    Peaks {
        speed: a.speed.max(b.speed),
        accel: a.accel.max(b.accel),
        tilt: a.tilt.max(b.tilt),
        yaw_rate: a.yaw_rate.max(b.yaw_rate),
    }
}

/// Peaks of leg `i` of `plan`, sampled at `samples + 1` points.
pub fn segment_peaks(plan: &Plan, i: usize, samples: usize) -> Peaks {
    let axes = plan.axes();
    let t = plan.times();
    (0..=samples)
        .map(|k| {
            let s = t[i] + (t[i + 1] - t[i]) * k as f64 / samples as f64;
            peaks_at([0, 1, 2, 3].map(|a| axes[a].eval_segment(i, s)))
        })
        .fold(Peaks::default(), max_peaks)
}

/// Trapezoidal-profile duration of a rest-to-rest move of `d` at speed `v` and acceleration `a`.
fn trapezoid(d: f64, v: f64, a: f64) -> f64 {
    if d * a > v * v {
        d / v + v / a
    } else {
        2.0 * (d / a).sqrt()
    }
}

/// Yaw at each waypoint \[rad\]: given, free (interior), 0 for an open first, the last given for an
/// open last.
fn yaw_values(w: &[WaypointSpec]) -> Vec<Option<f64>> {
    let mut v: Vec<Option<f64>> = w.iter().map(|p| p.yaw_deg.map(f64::to_radians)).collect();
    if v[0].is_none() {
        v[0] = Some(0.0);
    }
    let n = v.len() - 1;
    if v[n].is_none() {
        v[n] = v.iter().rev().find_map(|x| *x);
    }
    v
}

struct Legs {
    /// Speed limit per leg [m/s].
    speed: Vec<f64>,
    /// Acceleration limit (with the tilt's) [m/s²].
    accel: f64,
    tan_tilt: f64,
    yaw_rate: f64,
}

impl Legs {
    /// Factor by which leg `i` should be longer (> 1) or may be shorter (< 1).
    fn ratio(&self, i: usize, p: Peaks) -> f64 {
        let tilt = (p.tilt.min(1.5).tan() / self.tan_tilt).sqrt();
        (p.speed / self.speed[i])
            .max((p.accel / self.accel).sqrt())
            .max(tilt)
            .max(p.yaw_rate / self.yaw_rate)
    }
}

/// Builds the plan (inputs already validated).
pub(super) fn plan(waypoints: Vec<WaypointSpec>, limits: PlanLimits) -> Result<Plan, PlanError> {
    let n = waypoints.len() - 1;
    let tan_tilt = limits.max_tilt_deg.to_radians().tan();
    let legs = Legs {
        speed: (1..=n)
            .map(|i| {
                waypoints[i]
                    .max_speed_mps
                    .map_or(limits.max_speed_mps, |v| v.min(limits.max_speed_mps))
            })
            .collect(),
        accel: limits.max_accel_mps2.min(PAPER_GRAVITY * tan_tilt),
        tan_tilt,
        yaw_rate: limits.max_yaw_rate_dps.to_radians(),
    };
    let yaw = yaw_values(&waypoints);
    let mut dur: Vec<f64> = (0..n)
        .map(|i| {
            let (a, b) = (waypoints[i].pos, waypoints[i + 1].pos);
            let d = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
            let turn = match (yaw[i], yaw[i + 1]) {
                (Some(p), Some(q)) => 2.0 * (q - p).abs() / legs.yaw_rate,
                _ => 0.0,
            };
            trapezoid(d, legs.speed[i], legs.accel)
                .max(turn)
                .max(MIN_SEGMENT_S)
        })
        .collect();
    // Waypoint times: the first defaults to 0; legs between two fixed times share the interval.
    let mut fixed_at: Vec<(usize, f64)> = waypoints
        .iter()
        .enumerate()
        .filter_map(|(i, w)| w.t.map(|t| (i, t)))
        .collect();
    if fixed_at.first().is_none_or(|(i, _)| *i != 0) {
        fixed_at.insert(0, (0, 0.0));
    }
    let t0 = fixed_at[0].1;
    let mut fixed = vec![false; n];
    for w in fixed_at.windows(2) {
        let ((i, ti), (j, tj)) = (w[0], w[1]);
        let guess: f64 = dur[i..j].iter().sum();
        for (k, d) in dur.iter_mut().enumerate().take(j).skip(i) {
            *d *= (tj - ti) / guess;
            fixed[k] = true;
        }
    }
    let axis_values: [Vec<Option<f64>>; 4] = [
        waypoints.iter().map(|w| Some(w.pos[0])).collect(),
        waypoints.iter().map(|w| Some(w.pos[1])).collect(),
        waypoints.iter().map(|w| Some(w.pos[2])).collect(),
        yaw,
    ];
    let stops: Vec<bool> = waypoints.iter().map(|w| w.stop).collect();
    let build = |dur: &[f64]| -> Result<Plan, PlanError> {
        let mut axes = Vec::with_capacity(4);
        for v in &axis_values {
            let p = minsnap::solve_with_stops(t0, dur, v, &stops)
                .map_err(|e| PlanError::Invalid(e.to_string()))?;
            axes.push(Arc::new(p));
        }
        let axes: [Arc<_>; 4] = axes.try_into().expect("four axes");
        Ok(Plan {
            waypoints: waypoints.clone(),
            limits,
            fixed: fixed.clone(),
            axes,
        })
    };
    let free: Vec<usize> = (0..n).filter(|i| !fixed[*i]).collect();
    let mut plan = build(&dur)?;
    if free.is_empty() {
        return Ok(plan);
    }
    let ratios = |plan: &Plan| -> Vec<f64> {
        free.iter()
            .map(|i| legs.ratio(*i, segment_peaks(plan, *i, SAMPLES)))
            .collect()
    };
    // Phase 1: per-leg steps towards each leg's own limits (damped: a leg made much longer than its
    // neighbours can bulge and get faster, so this is a search, not a fixed-point iteration). Each
    // candidate is scored by its total time once uniformly scaled to meet every limit.
    let free_total = |d: &[f64]| free.iter().map(|i| d[*i]).sum::<f64>();
    let mut r = ratios(&plan);
    let worst = |r: &[f64]| r.iter().copied().fold(0.0, f64::max);
    let mut best = (free_total(&dur) * worst(&r).max(1e-3), dur.clone());
    for _ in 0..15 {
        for (k, i) in free.iter().enumerate() {
            dur[*i] = (dur[*i] * r[k].sqrt().clamp(0.8, 1.25)).max(MIN_SEGMENT_S);
        }
        plan = build(&dur)?;
        r = ratios(&plan);
        let score = free_total(&dur) * worst(&r).max(1e-3);
        if score < best.0 {
            best = (score, dur.clone());
        }
    }
    // Phase 2: the best candidate, all free legs scaled together (a uniform scaling by k divides
    // speeds by k and accelerations by k² exactly when no leg is fixed, nearly otherwise).
    dur = best.1;
    for _ in 0..100 {
        plan = build(&dur)?;
        let k = worst(&ratios(&plan));
        if (0.95..=1.0 + TOLERANCE).contains(&k) {
            return tighten(plan, dur, &free, &ratios, &build);
        }
        let k = if k > 1.0 {
            k * (1.0 + TOLERANCE)
        } else {
            k.max(0.5)
        };
        for i in &free {
            dur[*i] = (dur[*i] * k).max(MIN_SEGMENT_S);
        }
        // Every free leg at its floor and still under the limits: done.
        if k < 1.0 && free.iter().all(|i| dur[*i] <= MIN_SEGMENT_S) {
            return build(&dur);
        }
    }
    // Not met within the rounds: the last plan if it meets the limits, else an error.
    if worst(&ratios(&plan)) <= 1.0 + TOLERANCE {
        return Ok(plan);
    }
    Err(PlanError::Invalid(
        "time allocation did not meet the limits in 100 rounds (please report this plan)".into(),
    ))
}

/// Phase 3: the uniform scaling left the legs whose own limits are looser than the binding one's
/// slower than they need be; shorten each in turn while the whole plan still meets every limit
/// (greedy, so the result stays feasible).
fn tighten(
    mut plan: Plan,
    mut dur: Vec<f64>,
    free: &[usize],
    ratios: &dyn Fn(&Plan) -> Vec<f64>,
    build: &dyn Fn(&[f64]) -> Result<Plan, PlanError>,
) -> Result<Plan, PlanError> {
    let ok = |r: &[f64]| r.iter().all(|v| *v <= 1.0 + TOLERANCE);
    for _ in 0..30 {
        let mut improved = false;
        let mut r = ratios(&plan);
        for (k, i) in free.iter().enumerate() {
            if r[k] >= 0.97 || dur[*i] <= MIN_SEGMENT_S {
                continue;
            }
            let mut trial = dur.clone();
            trial[*i] = (dur[*i] * r[k].max(0.85)).max(MIN_SEGMENT_S);
            let p = build(&trial)?;
            let rt = ratios(&p);
            if ok(&rt) {
                dur = trial;
                plan = p;
                r = rt;
                improved = true;
            }
        }
        if !improved {
            break;
        }
    }
    Ok(plan)
}
