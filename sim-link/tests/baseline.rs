//! The PID baseline (docs/baseline.md): its gains file, the arming handshake that keeps both nodes
//! on the same controller, and the headline row of the comparison table. Lockstep, deterministic,
//! a few seconds in a release build.

use common::controller_kind::ControllerKind;
use ground::scenario::Scenario;
use protocol::ArmState;
use sim_link::lockstep::{FlightConfig, FlightResult, fly, fly_paper};
use sim_link::pid_gains::{PidGains, TUNED_TOML};
use sim_link::plant::VehicleAirframe;
use sim_link::profile::Profile;

fn flight(scenario: &str, profile: Profile, seed: u64, kind: ControllerKind) -> FlightResult {
    let cfg = FlightConfig::paper(
        Scenario::load(scenario).expect("scenario"),
        profile,
        seed,
        false,
    )
    .with_controller(kind, PidGains::tuned());
    fly_paper(&cfg)
}

#[test]
fn gains_file_equals_the_built_in_tuned_gains() {
    let file = PidGains::from_toml_str(TUNED_TOML).expect("the shipped gains file parses");
    assert_eq!(file, PidGains::tuned());
    assert!(PidGains::from_toml_str("[air]\natt_p = [0.0, 1.0]\n").is_err());
    assert!(PidGains::from_toml_str("[ground]\nkp = 1.0\n").is_err());
}

/// Flies `cfg` with the ground running `ground` and the vehicle `vehicle`.
fn mixed(ground: ControllerKind, vehicle: ControllerKind) -> FlightResult {
    let cfg = FlightConfig::paper(
        Scenario::load("hover").expect("hover"),
        Profile::IDEAL,
        1,
        false,
    )
    .with_controller(ground, PidGains::tuned());
    let airframe = VehicleAirframe::new(&cfg.plant_vehicle());
    let mut node = onboard::vehicle_node::VehicleNode::new(&cfg.node_config());
    if vehicle == ControllerKind::Pid {
        node = node.with_pid(PidGains::tuned().air);
    }
    assert_eq!(node.controller_kind(), vehicle);
    let mut station = cfg.station();
    assert_eq!(station.controller(), ground);
    fly(&cfg, &airframe, &mut node, &mut station)
}

#[test]
fn mismatched_controllers_never_arm() {
    for (ground, vehicle) in [
        (ControllerKind::Pid, ControllerKind::Backstepping),
        (ControllerKind::Backstepping, ControllerKind::Pid),
    ] {
        let r = mixed(ground, vehicle);
        assert!(
            r.timeline.iter().all(|c| c.arm != ArmState::Armed),
            "{ground} ground, {vehicle} vehicle armed: {:?}",
            r.timeline
        );
        assert_eq!(r.mission.takeoff_at_s, None, "{ground}/{vehicle}");
        assert_eq!(r.mission.phase.name(), "aborted", "{ground}/{vehicle}");
    }
    // Matched, both fly the whole mission.
    for kind in ControllerKind::ALL {
        let r = mixed(kind, kind);
        assert_eq!(r.mission.phase.name(), "done", "{kind}");
        assert!(!r.metrics.crashed, "{kind}: {:?}", r.metrics.crash);
    }
}

/// Mean MAE ξ [m] over seeds 1–10 of `scenario` under `profile`, asserting no crash.
fn mean_mae(scenario: &str, profile: Profile, kind: ControllerKind) -> f64 {
    let mut sum = 0.0;
    for seed in 1..=10 {
        let r = flight(scenario, profile, seed, kind);
        assert!(
            !r.metrics.crashed,
            "{kind} seed {seed}: {:?}",
            r.metrics.crash
        );
        assert_eq!(r.mission.phase.name(), "done", "{kind} seed {seed}");
        sum += r.metrics.mae_xi_m;
    }
    sum / 10.0
}

/// The headline row of docs/baseline.md: paper-18 under (17), `lab`, seeds 1–10. The target
/// "backstepping MAE ξ ≤ half the PID's" does not hold here: the tuned cascade is about 5× better.
#[test]
fn headline_row_paper18_under_17_lab() {
    let bs = mean_mae("paper-18", Profile::LAB, ControllerKind::Backstepping);
    let pid = mean_mae("paper-18", Profile::LAB, ControllerKind::Pid);
    println!(
        "paper-18 (17), lab, seeds 1–10: MAE ξ backstepping {:.3} mm, pid {:.3} mm",
        bs * 1e3,
        pid * 1e3
    );
    // Measured: backstepping 2.661 mm (3.572 mm before the known acceleration input (docs/latency.md), 4.50 mm before the
    // ground compensated the uplink delay), PID 0.905 mm.
    assert!((2.61e-3..2.71e-3).contains(&bs), "backstepping {bs}");
    assert!((0.85e-3..0.95e-3).contains(&pid), "pid {pid}");
    assert!(
        bs > 0.5 * pid,
        "the paper's claim would hold: backstepping {bs} ≤ half of pid {pid}; update docs/baseline.md"
    );
}
