//! The sweep behind the complementary estimator's default crossover: the paper scenarios in the
//! `lab` and `harsh` profiles with τ from 0.5 s to 60 s, seeds 1–3, lockstep. Prints one line per
//! (profile, scenario, τ): median MAE ξ and worst AME ξ [mm], crashes.
//!
//! `cargo run --release -p sim-link --example estimator_sweep`

use ground::scenario::Scenario;
use onboard::estimator::EstimatorConfig;
use onboard::vehicle_node::VehicleNode;
use sim_link::lockstep::{FlightConfig, fly};
use sim_link::plant::VehicleAirframe;
use sim_link::profile::Profile;

fn main() {
    let taus: Vec<f64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let taus = if taus.is_empty() {
        vec![0.5, 2.0, 5.0, 10.0, 30.0, 60.0]
    } else {
        taus
    };
    println!("profile scenario tau_s median_mae_xi_mm worst_ame_xi_mm crashes");
    for profile in [Profile::LAB, Profile::HARSH] {
        for name in ["paper-15", "paper-18"] {
            let scenario = Scenario::load(name).expect("built-in scenario");
            for &tau in &taus {
                let (mut maes, mut worst, mut crashes) = (Vec::new(), 0.0f64, 0);
                for seed in 1..=3 {
                    let cfg = FlightConfig::paper(scenario.clone(), profile, seed, false);
                    let mut node_cfg = cfg.node_config();
                    node_cfg.estimator = EstimatorConfig {
                        tau_s: tau,
                        ..node_cfg.estimator
                    };
                    let airframe = VehicleAirframe::new(&cfg.vehicle());
                    let mut node = VehicleNode::new(&node_cfg);
                    let mut station = cfg.station();
                    let r = fly(&cfg, &airframe, &mut node, &mut station);
                    maes.push(r.metrics.mae_xi_m * 1e3);
                    worst = worst.max(r.metrics.ame_xi_m * 1e3);
                    crashes += u32::from(r.metrics.crashed);
                }
                maes.sort_by(f64::total_cmp);
                println!(
                    "{} {name} {tau} {:.2} {:.1} {crashes}",
                    profile.name, maes[1], worst
                );
            }
        }
    }
}
