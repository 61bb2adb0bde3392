//! The comparison table of docs/baseline.md: both controllers over seeds 1–10, one Markdown row per
//! (case, profile, controller).
//!
//! ```text
//! cargo run --release -p sim-link --example baseline_table                       # the whole table
//! cargo run --release -p sim-link --example baseline_table -- paper-18 lab       # one case, one profile
//! ```
//!
//! Cases: paper-15, paper-18 (with (17)), step-gust, lissajous-fast (ground/scenarios/) and
//! mass-1.25 (paper-15 with `--set plant.mass_scale=1.25`: the plant is 25 % heavier than the
//! model both controllers use). Every flight is `sim-link fly --scenario S --profile P --seed N
//! --controller C [--set …] --json`; the columns aggregate those JSON objects over the ten seeds:
//! mean of MAE ξ and MAE ψ, largest AME ξ and AME ψ, smallest and largest rotor duty, mean |β − δ|
//! per perturbed channel (the PID's integrators sit in β's slots, see docs/baseline.md), crashes.

use common::controller_kind::ControllerKind;
use ground::scenario::Scenario;
use rayon::prelude::*;
use sim_link::lockstep::{FlightConfig, FlightResult, fly_paper};
use sim_link::pid_gains::PidGains;

/// (case name, scenario, `--set`s).
const CASES: [(&str, &str, &[&str]); 5] = [
    ("paper-15", "paper-15", &[]),
    ("paper-18 (17)", "paper-18", &[]),
    ("step-gust", "ground/scenarios/step-gust.toml", &[]),
    (
        "lissajous-fast",
        "ground/scenarios/lissajous-fast.toml",
        &[],
    ),
    (
        "mass ×1.25 (paper-15)",
        "paper-15",
        &["plant.mass_scale=1.25"],
    ),
];
const PROFILES: [&str; 3] = ["ideal", "lab", "harsh"];
const SEEDS: std::ops::RangeInclusive<u64> = 1..=10;

fn short(case: &str) -> &str {
    match case {
        "paper-18 (17)" => "paper-18",
        "mass ×1.25 (paper-15)" => "mass-1.25",
        c => c,
    }
}

/// One β channel: its name and how to read its |β − δ| from a flight.
type BetaChannel = (&'static str, fn(&FlightResult) -> Option<f64>);

fn row(case: &str, profile: &str, kind: ControllerKind, flights: &[FlightResult]) -> String {
    let n = flights.len() as f64;
    let m = |f: fn(&FlightResult) -> f64| flights.iter().map(f).sum::<f64>() / n;
    let mx = |f: fn(&FlightResult) -> f64| flights.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
    let mn = |f: fn(&FlightResult) -> f64| flights.iter().map(f).fold(f64::INFINITY, f64::min);
    let beta = {
        let chans: [BetaChannel; 4] = [
            ("z", |r| r.metrics.beta_error.z),
            ("ψ", |r| r.metrics.beta_error.psi),
            ("x", |r| r.metrics.beta_error.x),
            ("y", |r| r.metrics.beta_error.y),
        ];
        let parts: Vec<String> = chans
            .iter()
            .filter_map(|(name, f)| {
                let v: Vec<f64> = flights.iter().filter_map(f).collect();
                (!v.is_empty())
                    .then(|| format!("{name} {:.3}", v.iter().sum::<f64>() / v.len() as f64))
            })
            .collect();
        if parts.is_empty() {
            "–".to_string()
        } else {
            parts.join(", ")
        }
    };
    let crashes = flights.iter().filter(|r| r.metrics.crashed).count();
    format!(
        "| {case} | {profile} | {kind} | {:.2} | {:.1} | {:.2} | {:.1} | {:.1} / {:.1} | {beta} | {crashes}/{} |",
        m(|r| r.metrics.mae_xi_m) * 1e3,
        mx(|r| r.metrics.ame_xi_m) * 1e3,
        m(|r| r.metrics.mae_psi_rad) * 1e3,
        mx(|r| r.metrics.ame_psi_rad) * 1e3,
        mn(|r| r.metrics.pwm_pct.min),
        mx(|r| r.metrics.pwm_pct.max),
        flights.len(),
    )
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let want_case = args.first().cloned();
    let want_profile = args.get(1).cloned();
    println!(
        "| case | profile | controller | MAE ξ mean [mm] | AME ξ max [mm] | MAE ψ mean [mrad] | AME ψ max [mrad] | PWM min / max [%] | mean abs(β − δ) [m/s², rad/s²] | crashed |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (case, scen, sets) in CASES {
        if want_case.as_deref().is_some_and(|c| c != short(case)) {
            continue;
        }
        let path = root.join(scen);
        let scenario = if path.exists() {
            Scenario::load(path.to_str().unwrap_or(scen))?
        } else {
            Scenario::load(scen)?
        };
        for profile_name in PROFILES {
            if want_profile.as_deref().is_some_and(|p| p != profile_name) {
                continue;
            }
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            let profile = sim_link::knobs::resolve(profile_name, &sets)?;
            for kind in ControllerKind::ALL {
                let flights: Vec<FlightResult> = SEEDS
                    .into_par_iter()
                    .map(|seed| {
                        let cfg = FlightConfig::paper(scenario.clone(), profile, seed, false)
                            .with_controller(kind, PidGains::tuned());
                        fly_paper(&cfg)
                    })
                    .collect();
                println!("{}", row(case, profile_name, kind, &flights));
            }
        }
    }
    Ok(())
}
