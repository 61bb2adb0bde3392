//! The PID baseline's tuning procedure (docs/baseline.md, "Tuning"): coordinate descent over gain
//! groups, in the lockstep simulator, on tuning scenarios that the comparison does not use.
//!
//! ```text
//! cargo run --release -p sim-link --example tune_pid            # prints every step and the result
//! cargo run --release -p sim-link --example tune_pid -- --write # also writes tuning/pid-gains.toml
//! ```
//!
//! - Flights: `tuning/circle-gust.toml`, `tuning/fast-eight.toml` and
//!   `ground/scenarios/figure-eight-wind.toml` under the `lab` profile, seeds 101–102 (the
//!   comparison uses seeds 1–10): 6 flights per candidate.
//! - Constraint (PWM headroom): every flight completes (mission `done`), does not crash, and keeps
//!   every rotor within [10 %, 90 %] duty while airborne; a candidate that breaks it in any flight
//!   is discarded.
//! - Objective: mean MAE ξ over the 6 flights for the position/attitude groups, mean MAE ψ for the
//!   yaw groups.
//! - Search: start at the hand-set guess of `start` (PX4's defaults are infeasible), then rounds over
//!   the groups in order (at most 8; stop when a round improves neither objective by 1 %); each group tries its candidates (× 0.6, 0.8, 1, 1.25, 1.6 of the current
//!   value, rounded to 3 digits, for gains; fixed sets for the D gains and feed-forward weights) with
//!   all other gains held,
//!   and keeps the best (ties keep the current value). Deterministic: same output on every run.

use common::controller_kind::ControllerKind;
use ground::scenario::Scenario;
use rayon::prelude::*;
use sim_link::lockstep::{FlightConfig, fly_paper};
use sim_link::pid_gains::PidGains;

const SEEDS: [u64; 2] = [101, 102];
const SCENARIOS: [&str; 3] = [
    "tuning/circle-gust.toml",
    "tuning/fast-eight.toml",
    "ground/scenarios/figure-eight-wind.toml",
];
const PWM_MIN_PCT: f64 = 10.0;
const PWM_MAX_PCT: f64 = 90.0;
const FACTORS: [f64; 5] = [0.6, 0.8, 1.0, 1.25, 1.6];
/// Rounds at most; the search stops earlier once a round improves neither objective by `MIN_GAIN`.
const MAX_ROUNDS: usize = 8;
const MIN_GAIN: f64 = 0.01;

type Get = fn(&PidGains) -> f64;
type Set = fn(&mut PidGains, f64);

/// A gain group: one value written to one or more fields.
struct Group {
    name: &'static str,
    yaw: bool,
    get: Get,
    set: Set,
    /// Absolute candidates (`None`: multiplicative `FACTORS` around the current value).
    values: Option<&'static [f64]>,
}

macro_rules! group {
    ($name:literal, $yaw:expr, |$g:ident| $get:expr, |$s:ident, $v:ident| $set:expr, $values:expr) => {
        Group {
            name: $name,
            yaw: $yaw,
            get: |$g| $get,
            set: |$s, $v| $set,
            values: $values,
        }
    };
}

fn groups() -> Vec<Group> {
    vec![
        group!(
            "air.att_p",
            false,
            |g| g.air.att_p[0],
            |g, v| g.air.att_p = [v; 2],
            None
        ),
        group!(
            "air.rate_p",
            false,
            |g| g.air.rate_p[0],
            |g, v| g.air.rate_p = [v; 2],
            None
        ),
        group!(
            "air.rate_i",
            false,
            |g| g.air.rate_i[0],
            |g, v| g.air.rate_i = [v; 2],
            None
        ),
        group!(
            "air.rate_d",
            false,
            |g| g.air.rate_d[0],
            |g, v| g.air.rate_d = [v; 2],
            Some(&[0.0, 0.02, 0.05, 0.1])
        ),
        group!(
            "air.rate_ff",
            false,
            |g| g.air.rate_ff,
            |g, v| g.air.rate_ff = v,
            Some(&[0.0, 0.5, 1.0])
        ),
        group!(
            "ground.pos_p[xy]",
            false,
            |g| g.ground.pos_p[0],
            |g, v| {
                g.ground.pos_p[0] = v;
                g.ground.pos_p[1] = v;
            },
            None
        ),
        group!(
            "ground.pos_p[z]",
            false,
            |g| g.ground.pos_p[2],
            |g, v| g.ground.pos_p[2] = v,
            None
        ),
        group!(
            "ground.vel_p[xy]",
            false,
            |g| g.ground.vel_p[0],
            |g, v| {
                g.ground.vel_p[0] = v;
                g.ground.vel_p[1] = v;
            },
            None
        ),
        group!(
            "ground.vel_p[z]",
            false,
            |g| g.ground.vel_p[2],
            |g, v| g.ground.vel_p[2] = v,
            None
        ),
        group!(
            "ground.vel_i[xy]",
            false,
            |g| g.ground.vel_i[0],
            |g, v| {
                g.ground.vel_i[0] = v;
                g.ground.vel_i[1] = v;
            },
            None
        ),
        group!(
            "ground.vel_i[z]",
            false,
            |g| g.ground.vel_i[2],
            |g, v| g.ground.vel_i[2] = v,
            None
        ),
        group!(
            "ground.vel_d[xy]",
            false,
            |g| g.ground.vel_d[0],
            |g, v| {
                g.ground.vel_d[0] = v;
                g.ground.vel_d[1] = v;
            },
            Some(&[0.0, 0.05, 0.1, 0.2])
        ),
        group!(
            "ground.tilt_rate_ff",
            false,
            |g| g.ground.tilt_rate_ff,
            |g, v| g.ground.tilt_rate_ff = v,
            Some(&[0.0, 0.5, 1.0])
        ),
        group!(
            "ground.yaw_p",
            true,
            |g| g.ground.yaw_p,
            |g, v| g.ground.yaw_p = v,
            None
        ),
        group!(
            "ground.yaw_rate_p",
            true,
            |g| g.ground.yaw_rate_p,
            |g, v| g.ground.yaw_rate_p = v,
            None
        ),
        group!(
            "ground.yaw_rate_i",
            true,
            |g| g.ground.yaw_rate_i,
            |g, v| g.ground.yaw_rate_i = v,
            None
        ),
    ]
}

/// The starting point: a hand-set guess (pos_p 1.8/2, vel_p 4/6, vel_i 2/4, att_p 8, rate_p 30,
/// rate_i 40, both feed-forwards on; the values of `git show 5e7de59:tuning/pid-gains.toml`). PX4's
/// default proportions (MPC_XY_P 0.95, MPC_XY_VEL_P_ACC 1.8, MPC_XY_VEL_I_ACC 0.4, no feed-forward
/// of the tilt rate) break the constraint: the gust of circle-gust pushes them more than 0.5 m off
/// the reference for over 0.5 s (a crash by the simulator's definition).
fn start() -> PidGains {
    let mut g = PidGains::tuned();
    g.ground.pos_p = [1.8, 1.8, 2.0];
    g.ground.vel_p = [4.0, 4.0, 6.0];
    g.ground.vel_i = [2.0, 2.0, 4.0];
    g.ground.vel_d = [0.0; 3];
    g.ground.tilt_rate_ff = 1.0;
    g.ground.yaw_p = 2.8;
    g.ground.yaw_rate_p = 6.0;
    g.ground.yaw_rate_i = 4.0;
    g.air.att_p = [8.0, 8.0];
    g.air.rate_p = [30.0, 30.0];
    g.air.rate_i = [40.0, 40.0];
    g.air.rate_d = [0.0; 2];
    g.air.rate_ff = 1.0;
    g
}

/// (objective ξ [m], objective ψ [rad]) or `None` if a flight breaks the constraint.
fn evaluate(
    gains: &PidGains,
    scenarios: &[Scenario],
    profile: &sim_link::profile::Profile,
) -> Option<(f64, f64)> {
    let jobs: Vec<(usize, u64)> = (0..scenarios.len())
        .flat_map(|s| SEEDS.iter().map(move |&seed| (s, seed)))
        .collect();
    let results: Vec<Option<(f64, f64)>> = jobs
        .par_iter()
        .map(|&(s, seed)| {
            let cfg = FlightConfig::paper(scenarios[s].clone(), *profile, seed, false)
                .with_controller(ControllerKind::Pid, *gains);
            let r = fly_paper(&cfg);
            let m = &r.metrics;
            let ok = !m.crashed
                && r.mission.phase.name() == "done"
                && m.pwm_pct.min >= PWM_MIN_PCT
                && m.pwm_pct.max <= PWM_MAX_PCT
                && m.mae_xi_m.is_finite();
            if !ok && std::env::var_os("TUNE_PID_VERBOSE").is_some() {
                eprintln!(
                    "infeasible: {} seed {seed}: crashed {} phase {} pwm {:.1}..{:.1} %",
                    m.scenario,
                    m.crashed,
                    r.mission.phase.name(),
                    m.pwm_pct.min,
                    m.pwm_pct.max
                );
            }
            ok.then_some((m.mae_xi_m, m.mae_psi_rad))
        })
        .collect();
    let n = results.len() as f64;
    let mut sum = (0.0, 0.0);
    for r in results {
        let (x, p) = r?;
        sum.0 += x;
        sum.1 += p;
    }
    Some((sum.0 / n, sum.1 / n))
}

/// `x` rounded to three significant digits (gains a person can read and type).
fn sig3(x: f64) -> f64 {
    format!("{x:.2e}").parse().unwrap_or(x)
}

fn main() -> anyhow::Result<()> {
    let write = std::env::args().any(|a| a == "--write");
    // Paths are relative to the workspace root.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let scenarios = SCENARIOS
        .iter()
        .map(|p| Scenario::load(root.join(p).to_str().unwrap_or(p)))
        .collect::<Result<Vec<_>, _>>()?;
    let profile = sim_link::knobs::resolve("lab", &[])?;
    let mut best = start();
    let mut score = evaluate(&best, &scenarios, &profile)
        .ok_or_else(|| anyhow::anyhow!("the starting point breaks the constraint"))?;
    println!(
        "start: MAE ξ {:.3} mm, MAE ψ {:.2} mrad",
        score.0 * 1e3,
        score.1 * 1e3
    );
    for round in 1..=MAX_ROUNDS {
        let before = score;
        for grp in groups() {
            let current = (grp.get)(&best);
            let candidates: Vec<f64> = match grp.values {
                Some(v) => v.to_vec(),
                None => FACTORS.iter().map(|f| sig3(current * f)).collect(),
            };
            let mut line = format!("round {round} {:<20}", grp.name);
            for v in candidates {
                if v == current {
                    line += &format!(" [{v:.3}]");
                    continue;
                }
                let mut g = best;
                (grp.set)(&mut g, v);
                match evaluate(&g, &scenarios, &profile) {
                    Some(s) => {
                        let (obj, cur) = if grp.yaw {
                            (s.1, score.1)
                        } else {
                            (s.0, score.0)
                        };
                        // A ξ group must not worsen ψ by more than 5 % and vice versa.
                        let other_ok = if grp.yaw {
                            s.0 <= score.0 * 1.05
                        } else {
                            s.1 <= score.1 * 1.05
                        };
                        line += &format!(" {v:.3}:{:.3}", obj * 1e3);
                        if obj < cur && other_ok {
                            best = g;
                            score = s;
                        }
                    }
                    None => line += &format!(" {v:.3}:infeasible"),
                }
            }
            println!(
                "{line}  → {:.3} (MAE ξ {:.3} mm, ψ {:.2} mrad)",
                (grp.get)(&best),
                score.0 * 1e3,
                score.1 * 1e3
            );
        }
        if score.0 > before.0 * (1.0 - MIN_GAIN) && score.1 > before.1 * (1.0 - MIN_GAIN) {
            println!(
                "round {round} improved both objectives by less than {:.0} %: stop",
                MIN_GAIN * 100.0
            );
            break;
        }
    }
    let toml = best.to_toml();
    println!(
        "\nresult: MAE ξ {:.3} mm, MAE ψ {:.2} mrad\n{toml}",
        score.0 * 1e3,
        score.1 * 1e3
    );
    if write {
        let path = root.join("tuning/pid-gains.toml");
        let header: String = sim_link::pid_gains::TUNED_TOML
            .lines()
            .take_while(|l| l.starts_with('#'))
            .map(|l| format!("{l}\n"))
            .collect();
        std::fs::write(&path, format!("{header}\n{toml}"))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
