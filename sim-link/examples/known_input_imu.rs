//! Which part of the realistic IMU makes the ground's known acceleration input cost accuracy
//! (docs/estimator.md, "What makes it"): paper-15, `lab` with `ImuProfile::REALISTIC` less one
//! part at a time, the Mahony estimator, seeds 1–3, the station with its known input on and off.
//! Prints median MAE ξ [mm] per case.
//!
//! `cargo run --release -p sim-link --example known_input_imu`

use ground::gains::GroundGains;
use ground::pid::GroundController;
use ground::scenario::Scenario;
use ground::station::{Station, StationConfig};
use onboard::estimator::EstimatorConfig;
use onboard::vehicle_node::VehicleNode;
use sim_link::estimator_compare::lab_realistic;
use sim_link::lockstep::{FlightConfig, fly, pose_filter_for};
use sim_link::plant::VehicleAirframe;
use sim_link::profile::{ImuProfile, Profile};

fn main() {
    let r = ImuProfile::REALISTIC;
    let cases = [
        ("all of it", r),
        (
            "without the vibration",
            ImuProfile {
                vibration_gyro_rad_s: 0.0,
                vibration_accel_m_s2: 0.0,
                ..r
            },
        ),
        (
            "without the scale errors",
            ImuProfile {
                gyro_scale_error: [0.0; 3],
                accel_scale_error: [0.0; 3],
                ..r
            },
        ),
        (
            "without the biases and bias walk",
            ImuProfile {
                gyro_bias_rad_s: [0.0; 3],
                accel_bias_m_s2: [0.0; 3],
                gyro_bias_walk_rad_s_sqrt_s: 0.0,
                ..r
            },
        ),
    ];
    let scenario = Scenario::load("paper-15").expect("built-in scenario");
    println!("| realistic IMU | known input on | off |");
    println!("| --- | --- | --- |");
    for (name, imu) in cases {
        let profile = Profile {
            imu: Some(imu),
            ..lab_realistic()
        };
        let median = |known: bool| {
            let mut maes: Vec<f64> = (1..=3)
                .map(|seed| {
                    let cfg = FlightConfig::paper(scenario.clone(), profile, seed, false);
                    let mut node_cfg = cfg.node_config();
                    node_cfg.estimator = EstimatorConfig::default();
                    let mut node = VehicleNode::new(&node_cfg);
                    let mut station = Station::new(
                        StationConfig {
                            link_baud: cfg.profile.link.baud,
                            known_acceleration: known,
                            ..StationConfig::default()
                        },
                        cfg.scenario.clone(),
                        GroundController::new(cfg.controller, GroundGains::paper(), cfg.pid.ground),
                        pose_filter_for(&cfg.profile),
                    );
                    let airframe = VehicleAirframe::new(&cfg.vehicle());
                    fly(&cfg, &airframe, &mut node, &mut station)
                        .metrics
                        .mae_xi_m
                        * 1e3
                })
                .collect();
            maes.sort_by(f64::total_cmp);
            maes[1]
        };
        println!("| {name} | {:.2} | {:.2} |", median(true), median(false));
    }
}
