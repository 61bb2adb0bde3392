//! How the trajectory preview's stage times were chosen (docs/simulator.md, "Trajectory preview"):
//! the lockstep flights of the loss-burst and `harsh` cases with the vehicle's
//! `failsafe.preview_stale_after_s` / `preview_level_after_s` varied (the product's defaults are
//! one row; "no preview" is the station with `preview = false`, i.e. the hold as before).
//!
//! `cargo run --release -p sim-link --example preview_timing`
//!
//! Prints one markdown row per variant: per case crashed, worst AME ξ [mm], rotor at 0 % summed
//! (`saturated_low_s`) [s].

use ground::scenario::Scenario;
use rayon::prelude::*;
use sim_link::lockstep::{FlightConfig, fly};
use sim_link::metrics::Metrics;
use sim_link::plant::VehicleAirframe;

/// One way of flying the gaps: `None` without preview, else (Hold, LevelDescend, correction
/// decay) [s].
/// `failsafe.preview_stale_after_s`, `preview_level_after_s`, `preview_correction_decay_s` [s].
type Timing = (f64, f64, f64);

const VARIANTS: &[(&str, Option<Timing>)] = &[
    ("no preview (hold as before)", None),
    (
        "Hold 2.0 s, LD 3.0 s, correction decay 10 s",
        Some((2.0, 3.0, 10.0)),
    ),
    (
        "Hold 2.0 s, LD 3.0 s, correction decay 1.0 s",
        Some((2.0, 3.0, 1.0)),
    ),
    (
        "Hold 2.0 s, LD 3.0 s, correction decay 0.3 s",
        Some((2.0, 3.0, 0.3)),
    ),
    (
        "Hold 2.0 s, LD 3.0 s, correction decay 0.1 s",
        Some((2.0, 3.0, 0.1)),
    ),
    (
        "Hold 1.5 s, LD 2.0 s, correction decay 0.1 s",
        Some((1.5, 2.0, 0.1)),
    ),
    (
        "Hold 1.0 s, LD 1.5 s, correction decay 0.1 s",
        Some((1.0, 1.5, 0.1)),
    ),
    (
        "Hold 0.7 s, LD 1.2 s, correction decay 0.1 s",
        Some((0.7, 1.2, 0.1)),
    ),
];

/// (name, scenario, profile, sets, seeds).
type Case = (
    &'static str,
    &'static str,
    &'static str,
    &'static [&'static str],
    u64,
);

const CASES: &[Case] = &[
    (
        "lab bursts of 4",
        "paper-15",
        "lab",
        &["link.loss.mean=0.1", "link.loss.burst_len=4"],
        5,
    ),
    (
        "lab bursts of 8",
        "paper-15",
        "lab",
        &["link.loss.mean=0.1", "link.loss.burst_len=8"],
        5,
    ),
    (
        "lab bursts of 16",
        "paper-15",
        "lab",
        &["link.loss.mean=0.1", "link.loss.burst_len=16"],
        5,
    ),
    (
        "lab bursts of 32",
        "paper-15",
        "lab",
        &["link.loss.mean=0.1", "link.loss.burst_len=32"],
        5,
    ),
    ("harsh paper-15", "paper-15", "harsh", &[], 20),
    ("harsh paper-18", "paper-18", "harsh", &[], 20),
];

fn flight(case: &Case, seed: u64, variant: Option<Timing>) -> Metrics {
    let (_, scenario, profile, sets, _) = case;
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let profile = sim_link::knobs::resolve(profile, &sets).expect("profile");
    let scenario = Scenario::builtin(scenario).expect("scenario");
    let cfg = FlightConfig::paper(scenario, profile, seed, false);
    let mut nc = cfg.node_config();
    if let Some((hold, level, decay)) = variant {
        nc.failsafe.preview_stale_after_s = hold;
        nc.failsafe.preview_level_after_s = level;
        nc.failsafe.preview_correction_decay_s = decay;
    }
    nc.failsafe.validate().expect("variant");
    let mut node = onboard::vehicle_node::VehicleNode::new(&nc);
    let mut station = cfg.station_with(|c| c.preview = variant.is_some());
    let airframe = VehicleAirframe::new(&cfg.plant_vehicle());
    fly(&cfg, &airframe, &mut node, &mut station).metrics
}

fn main() {
    print!("| variant |");
    for c in CASES {
        print!(" {} |", c.0);
    }
    println!();
    println!("|---|{}", "---|".repeat(CASES.len()));
    for (name, variant) in VARIANTS {
        print!("| {name} |");
        for case in CASES {
            let runs: Vec<Metrics> = (1..=case.4)
                .into_par_iter()
                .map(|seed| flight(case, seed, *variant))
                .collect();
            let crashed = runs.iter().filter(|m| m.crashed).count();
            let worst = runs.iter().map(|m| m.ame_xi_m).fold(0.0, f64::max) * 1e3;
            let low: f64 = runs.iter().map(|m| m.saturated_low_s).sum();
            print!(" {crashed}/{} {worst:.0} {low:.3} |", runs.len());
        }
        println!();
    }
}
