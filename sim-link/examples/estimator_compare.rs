//! docs/estimator.md's table: the onboard estimators under the realistic IMU model
//! (`ImuProfile::REALISTIC`), open loop (tilt RMS over 60 s of manoeuvres, the 20° tilt held
//! under thrust) for seeds 1–3, then closed loop (paper-15 and paper-18 in `lab` with the
//! realistic IMU, in `lab` and in `harsh`: median MAE ξ of seeds 1–3, crashes).
//!
//! `cargo run --release -p sim-link --example estimator_compare`

use ground::scenario::Scenario;
use sim_link::estimator_compare::{candidates, closed_loop, lab_realistic, open_loop};
use sim_link::profile::{ImuProfile, Profile};

fn main() {
    let deg = |r: f64| r.to_degrees();
    println!("open loop: estimator seed rms_tilt_deg max_tilt_deg held_20deg_at_0.5s held_at_1s");
    for seed in 1..=3 {
        for (name, r) in open_loop(ImuProfile::REALISTIC, seed) {
            println!(
                "{name} {seed} {:.3} {:.2} {:.2} {:.2}",
                deg(r.rms_tilt_rad),
                deg(r.max_tilt_rad),
                deg(r.held_at_0_5_s),
                deg(r.held_at_1_s)
            );
        }
    }
    for profile in [lab_realistic(), Profile::LAB, Profile::HARSH] {
        println!(
            "closed loop ({}): estimator scenario median_mae_xi_mm crashes",
            profile.name
        );
        for (name, est) in candidates() {
            for scenario in ["paper-15", "paper-18"] {
                let s = Scenario::load(scenario).expect("built-in scenario");
                let mut maes = Vec::new();
                let mut crashes = 0;
                for seed in 1..=3 {
                    let (mae, crashed) = closed_loop(&s, profile, est, seed);
                    maes.push(mae * 1e3);
                    crashes += u32::from(crashed);
                }
                maes.sort_by(f64::total_cmp);
                println!("{name} {scenario} {:.2} {crashes}", maes[1]);
            }
        }
    }
}
