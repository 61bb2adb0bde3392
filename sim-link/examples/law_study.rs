//! Two studies of docs/paper-to-code.md, flown in the lockstep over the paper scenarios, the realism
//! profiles and points of the envelope, side by side on the same seeds:
//!
//! - `cargo run --release -p sim-link --example law_study -- rates` ("Desired-angle rates"): each
//!   candidate source of θ̇d, φ̇d (`ground::gains::DesiredRates`), then per candidate the θd noise at
//!   hover in `lab` (RMS about the mean, t > 5 s);
//! - `cargo run --release -p sim-link --example law_study -- a51` ("Bounding the attitude-rate
//!   correction"): the air law's A51 from the paper's 50 rad/s down to 2 rad/s, A52 scaled so that
//!   A51·A52 stays 30 /s.
//!
//! - `cargo run --release -p sim-link --example law_study -- psd` ("Desired-angle rates", the θd
//!   noise): the pose filter's jerk PSD without the known acceleration input at 10 m²/s⁵
//!   (`pos_jerk_psd`, as before it), then with it (`input_jerk_psd`) from 10 down to 0.02, with the
//!   ground's delay compensation on, over the acceptance cases (harsh seeds 1–20) and the lab
//!   envelope points, then the θd noise at hover in `lab` per candidate.
//!
//! - `cargo run --release -p sim-link --example law_study -- adapt` ("The adapted PSD"): the input
//!   PSD fixed at 1 against adapted to the innovations (`filter.adapt_tau_s`), over the hover
//!   scenario under the profiles and envelope points that need a fast filter, then the `psd`
//!   cases; first the θd noise at hover in `lab`.
//!
//! Each prints one markdown table: medians over the seeds; "x/N" counts crashes under the honest
//! definition (docs/simulator.md, "Outcome metrics").

use ground::gains::{DesiredRates, GroundGains};
use ground::law::GroundLaw;
use ground::pose_filter::{PoseFilter, PoseFilterParams};
use ground::scenario::Scenario;
use ground::station::{Station, StationConfig};
use onboard::law::AirGains;
use onboard::vehicle_node::VehicleNode;
use rayon::prelude::*;
use sim_link::lockstep::{FlightConfig, fly, pose_filter_for};
use sim_link::plant::VehicleAirframe;

struct Case {
    name: &'static str,
    scenario: &'static str,
    profile: &'static str,
    sets: &'static [&'static str],
    seeds: std::ops::RangeInclusive<u64>,
}

const CASES: &[Case] = &[
    Case {
        name: "paper-15 ideal",
        scenario: "paper-15",
        profile: "ideal",
        sets: &[],
        seeds: 1..=1,
    },
    Case {
        name: "paper-18 ideal",
        scenario: "paper-18",
        profile: "ideal",
        sets: &[],
        seeds: 1..=1,
    },
    Case {
        name: "paper-15 lab",
        scenario: "paper-15",
        profile: "lab",
        sets: &[],
        seeds: 1..=5,
    },
    Case {
        name: "paper-18 lab",
        scenario: "paper-18",
        profile: "lab",
        sets: &[],
        seeds: 1..=5,
    },
    Case {
        name: "paper-15 harsh",
        scenario: "paper-15",
        profile: "harsh",
        sets: &[],
        seeds: 1..=10,
    },
    Case {
        name: "paper-18 harsh",
        scenario: "paper-18",
        profile: "harsh",
        sets: &[],
        seeds: 1..=10,
    },
    Case {
        name: "lab, uplink latency 100 ms",
        scenario: "paper-15",
        profile: "lab",
        sets: &["link.latency_s=0.1"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, uplink latency 150 ms",
        scenario: "paper-15",
        profile: "lab",
        sets: &["link.latency_s=0.15"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, mass ×0.7",
        scenario: "paper-15",
        profile: "lab",
        sets: &["plant.mass_scale=0.7"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, mass ×1.3",
        scenario: "paper-15",
        profile: "lab",
        sets: &["plant.mass_scale=1.3"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, motor lag 80 ms",
        scenario: "paper-15",
        profile: "lab",
        sets: &["motor_lag_s=0.08"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, mocap noise 5 mm",
        scenario: "paper-15",
        profile: "lab",
        sets: &["mocap.pos_noise_m=0.005"],
        seeds: 1..=5,
    },
];

/// The `psd` study's cases: the acceptance figures (ideal, lab, harsh seeds 1–20) and the lab
/// envelope points of docs/simulator.md.
const PSD_CASES: &[Case] = &[
    Case {
        name: "paper-15 ideal",
        scenario: "paper-15",
        profile: "ideal",
        sets: &[],
        seeds: 1..=1,
    },
    Case {
        name: "paper-18 ideal",
        scenario: "paper-18",
        profile: "ideal",
        sets: &[],
        seeds: 1..=1,
    },
    Case {
        name: "paper-15 lab",
        scenario: "paper-15",
        profile: "lab",
        sets: &[],
        seeds: 1..=5,
    },
    Case {
        name: "paper-18 lab",
        scenario: "paper-18",
        profile: "lab",
        sets: &[],
        seeds: 1..=5,
    },
    Case {
        name: "paper-15 harsh",
        scenario: "paper-15",
        profile: "harsh",
        sets: &[],
        seeds: 1..=20,
    },
    Case {
        name: "paper-18 harsh",
        scenario: "paper-18",
        profile: "harsh",
        sets: &[],
        seeds: 1..=20,
    },
    Case {
        name: "lab, uplink latency 100 ms",
        scenario: "paper-15",
        profile: "lab",
        sets: &["link.latency_s=0.1"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, uplink latency 150 ms",
        scenario: "paper-15",
        profile: "lab",
        sets: &["link.latency_s=0.15"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, mocap noise 5 mm",
        scenario: "paper-15",
        profile: "lab",
        sets: &["mocap.pos_noise_m=0.005"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, motor lag 80 ms",
        scenario: "paper-15",
        profile: "lab",
        sets: &["motor_lag_s=0.08"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, loss 50 %",
        scenario: "paper-15",
        profile: "lab",
        sets: &["link.loss.independent=0.5"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, mass ×0.6",
        scenario: "paper-15",
        profile: "lab",
        sets: &["plant.mass_scale=0.6"],
        seeds: 1..=5,
    },
    Case {
        name: "lab, mass ×1.6",
        scenario: "paper-15",
        profile: "lab",
        sets: &["plant.mass_scale=1.6"],
        seeds: 1..=5,
    },
];

/// The `adapt` study's extra cases: the hover scenario, where the adapted PSD goes lowest, under
/// the profile and envelope points that need the filter fast.
const HOVER_CASES: &[Case] = &[
    Case {
        name: "hover lab",
        scenario: "hover",
        profile: "lab",
        sets: &[],
        seeds: 1..=5,
    },
    Case {
        name: "hover harsh",
        scenario: "hover",
        profile: "harsh",
        sets: &[],
        seeds: 1..=20,
    },
    Case {
        name: "hover, uplink latency 150 ms",
        scenario: "hover",
        profile: "lab",
        sets: &["link.latency_s=0.15"],
        seeds: 1..=5,
    },
    Case {
        name: "hover, mocap noise 5 mm",
        scenario: "hover",
        profile: "lab",
        sets: &["mocap.pos_noise_m=0.005"],
        seeds: 1..=5,
    },
    Case {
        name: "hover, motor lag 80 ms",
        scenario: "hover",
        profile: "lab",
        sets: &["motor_lag_s=0.08"],
        seeds: 1..=5,
    },
    Case {
        name: "hover, mass ×0.6",
        scenario: "hover",
        profile: "lab",
        sets: &["plant.mass_scale=0.6"],
        seeds: 1..=5,
    },
    Case {
        name: "hover, bursts of 16 (10 %)",
        scenario: "hover",
        profile: "lab",
        sets: &["link.loss.burst_len=16", "link.loss.mean=0.1"],
        seeds: 1..=5,
    },
];

/// One way of flying: the ground's rate source, the air law's gains, the pose filter's jerk
/// PSD [m²/s⁵] (`None`: the default) and whether it has the known acceleration input
/// (`StationConfig::known_acceleration`).
#[derive(Clone, Copy)]
struct Variant {
    rates: DesiredRates,
    air: AirGains,
    jerk_psd: Option<f64>,
    known_acceleration: bool,
    /// (`adapt_tau_s`, `still_min_bandwidth_rad_s`, `input_jerk_psd_max`) of the input PSD's
    /// adaptation (`None`: the default).
    adapt: Option<(f64, f64, f64)>,
}

fn rate_candidates() -> Vec<(String, Variant)> {
    candidates()
        .into_iter()
        .map(|(n, rates)| {
            (
                n.to_string(),
                Variant {
                    rates,
                    air: AirGains::flight(),
                    jerk_psd: None,
                    known_acceleration: true,
                    adapt: None,
                },
            )
        })
        .collect()
}

fn a51_candidates() -> Vec<(String, Variant)> {
    let mut v = vec![(
        "paper (50)".to_string(),
        Variant {
            rates: DesiredRates::Model,
            air: AirGains::paper(),
            jerk_psd: None,
            known_acceleration: true,
            adapt: None,
        },
    )];
    for a51 in [15.0, 8.0, 6.0, 4.0, 3.0, 2.0] {
        let slope = AirGains::paper().a51[0] * AirGains::paper().a52[0];
        let air = AirGains {
            a51: [a51, a51],
            a52: [slope / a51, slope / a51],
            ..AirGains::paper()
        };
        v.push((
            format!("A51 = {a51}"),
            Variant {
                rates: DesiredRates::Model,
                air,
                jerk_psd: None,
                known_acceleration: true,
                adapt: None,
            },
        ));
    }
    v
}

/// Before the known input (PSD 10 without it), then with it from PSD 10 down to 0.02.
fn psd_candidates() -> Vec<(String, Variant)> {
    [
        (10.0, false),
        (10.0, true),
        (1.0, true),
        (0.3, true),
        (0.02, true),
    ]
    .into_iter()
    .map(|(q, known_acceleration)| {
        let input = if known_acceleration {
            "input"
        } else {
            "no input"
        };
        (
            format!("PSD {q}, {input}"),
            Variant {
                rates: DesiredRates::Model,
                air: AirGains::flight(),
                jerk_psd: Some(q),
                known_acceleration,
                adapt: None,
            },
        )
    })
    .collect()
}

/// The input PSD fixed at 1 (as before the adaptation), then adapted to the innovations (the
/// default).
fn adapt_candidates() -> Vec<(String, Variant)> {
    let adapted = Variant {
        rates: DesiredRates::Model,
        air: AirGains::flight(),
        jerk_psd: None,
        known_acceleration: true,
        adapt: None,
    };
    let fixed = Variant {
        adapt: Some((0.0, 4.5, 10.0)),
        ..adapted
    };
    vec![
        ("PSD 1, fixed".to_string(), fixed),
        ("adapted (default)".to_string(), adapted),
    ]
}

fn candidates() -> Vec<(&'static str, DesiredRates)> {
    let mut v = vec![
        ("model", DesiredRates::Model),
        ("measured", DesiredRates::Measured),
    ];
    for (name, tau_s) in [("diff 20 ms", 0.02), ("diff 50 ms", 0.05)] {
        v.push((name, DesiredRates::Differenced { tau_s }));
    }
    v
}

struct Outcome {
    mae_mm: f64,
    ame_mm: f64,
    crashed: bool,
}

fn flight(
    scenario: &str,
    profile: &str,
    sets: &[&str],
    seed: u64,
    v: Variant,
    record: bool,
) -> sim_link::lockstep::FlightResult {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let profile = sim_link::knobs::resolve(profile, &sets).expect("profile");
    let scenario = Scenario::builtin(scenario).expect("scenario");
    let cfg = FlightConfig::paper(scenario, profile, seed, record);
    let gains = GroundGains {
        desired_rates: v.rates,
        ..GroundGains::paper()
    };
    let filter = match v.jerk_psd {
        None => pose_filter_for(&cfg.profile),
        // The PSD of the steps the filter flies: with the input, `input_jerk_psd`.
        Some(q) if v.known_acceleration => PoseFilter::new(PoseFilterParams {
            input_jerk_psd: q,
            ..*pose_filter_for(&cfg.profile).params()
        }),
        Some(q) => PoseFilter::new(PoseFilterParams {
            pos_jerk_psd: q,
            ..*pose_filter_for(&cfg.profile).params()
        }),
    };
    let filter = match v.adapt {
        None => filter,
        Some((tau, bw, hi)) => PoseFilter::new(PoseFilterParams {
            adapt_tau_s: tau,
            still_min_bandwidth_rad_s: bw,
            input_jerk_psd_max: hi,
            ..*filter.params()
        }),
    };
    // As `FlightConfig::station` builds it: the link's baud rate sets the air times the delay
    // measurement subtracts.
    let mut station = Station::new(
        StationConfig {
            link_baud: cfg.profile.link.baud,
            known_acceleration: v.known_acceleration,
            ..StationConfig::default()
        },
        cfg.scenario.clone(),
        GroundLaw::new(gains),
        filter,
    );
    let airframe = VehicleAirframe::new(&cfg.plant_vehicle());
    let mut nc = cfg.node_config();
    nc.gains = v.air;
    let mut node = VehicleNode::new(&nc);
    fly(&cfg, &airframe, &mut node, &mut station)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() {
    let study = std::env::args().nth(1).unwrap_or_default();
    let cands = match study.as_str() {
        "rates" => rate_candidates(),
        "a51" => a51_candidates(),
        "psd" => psd_candidates(),
        "adapt" => adapt_candidates(),
        _ => {
            eprintln!("usage: law_study rates|a51|psd|adapt");
            std::process::exit(2);
        }
    };
    if study == "psd" || study == "adapt" {
        // First: it takes seconds, the case table minutes.
        hover_noise(&cands);
        println!();
    }
    let mut header = String::from("| case | N |");
    let mut rule = String::from("| --- | --- |");
    for (name, _) in &cands {
        header += &format!(" {name}: MAE / AME ξ [mm], crashed |");
        rule += " --- |";
    }
    println!("{header}\n{rule}");
    let cases: Vec<&Case> = match study.as_str() {
        "rates" | "a51" => CASES.iter().collect(),
        "psd" => PSD_CASES.iter().collect(),
        _ => HOVER_CASES.iter().chain(PSD_CASES).collect(),
    };
    for case in cases {
        let mut row = format!("| {} | {} |", case.name, case.seeds.clone().count());
        for (_, variant) in &cands {
            let outs: Vec<Outcome> = case
                .seeds
                .clone()
                .into_par_iter()
                .map(|seed| {
                    let r = flight(
                        case.scenario,
                        case.profile,
                        case.sets,
                        seed,
                        *variant,
                        false,
                    );
                    Outcome {
                        mae_mm: r.metrics.mae_xi_m * 1e3,
                        ame_mm: r.metrics.ame_xi_m * 1e3,
                        crashed: r.metrics.crashed,
                    }
                })
                .collect();
            let n = outs.len();
            let crashed = outs.iter().filter(|o| o.crashed).count();
            let mae = median(outs.iter().map(|o| o.mae_mm).collect());
            let ame = median(outs.iter().map(|o| o.ame_mm).collect());
            let worst = outs.iter().map(|o| o.ame_mm).fold(0.0, f64::max);
            if study != "rates" && study != "a51" {
                row += &format!(" {mae:.3} / {ame:.1} (worst {worst:.1}), {crashed}/{n} |");
            } else {
                row += &format!(" {mae:.2} / {ame:.0}, {crashed}/{n} |");
            }
        }
        println!("{row}");
    }
    if study == "rates" {
        println!();
        hover_noise(&cands);
    }
}

/// The θd and θ̇d noise at hover in `lab` (seed 1, RMS about the mean, t > 5 s) per candidate.
fn hover_noise(cands: &[(String, Variant)]) {
    println!("| candidate | θd RMS at hover, lab [mrad] | θ̇d RMS at hover, lab [mrad/s] |");
    println!("| --- | --- | --- |");
    for (name, variant) in cands {
        let r = flight("hover", "lab", &[], 1, *variant, true);
        let tail: Vec<_> = r.samples.iter().filter(|s| s.t > 5.0).collect();
        let rms = |f: &dyn Fn(&sim_link::metrics::Sample) -> f64| {
            let mean = tail.iter().map(|s| f(s)).sum::<f64>() / tail.len() as f64;
            (tail.iter().map(|s| (f(s) - mean).powi(2)).sum::<f64>() / tail.len() as f64).sqrt()
        };
        println!(
            "| {name} | {:.2} | {:.1} |",
            rms(&|s| s.theta_d) * 1e3,
            rms(&|s| s.theta_rate_d) * 1e3
        );
    }
}
