//! The ground's take-off waits for lift-off (`ground::takeoff_gate`), flown in the lockstep.
//!
//! A vehicle heavier than the software believes cannot follow the climb at first: without the
//! gate it sat on the floor 0.52 s while the reference rose past 5 cm (the honest crash
//! definition's floor contact, paper-15 `lab` ×1.6, 5/5 seeds). With it the ground's mission clock
//! stands still until the vehicle rises, and the metrics follow the ground's clock.

use ground::scenario::Scenario;
use ground::station::MissionPhase;
use protocol::ArmState;
use sim_link::lockstep::{FlightConfig, FlightResult, fly_paper};

fn fly_lab(sets: &[&str]) -> FlightResult {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let profile = sim_link::knobs::resolve("lab", &sets).expect("knob");
    let scenario = Scenario::load("paper-15").expect("built-in scenario");
    fly_paper(&FlightConfig::paper(scenario, profile, 1, false))
}

#[test]
fn a_vehicle_that_follows_the_climb_never_waits() {
    let r = fly_lab(&[]);
    assert_eq!(r.mission.takeoff_wait_s, 0.0);
    assert_eq!(r.metrics.floor_contact_s, 0.0);
    assert_eq!(r.mission.phase, MissionPhase::Done);
}

#[test]
fn a_heavier_vehicle_lifts_off_before_the_mission_goes_on() {
    let r = fly_lab(&["plant.mass_scale=1.6"]);
    let ctx = serde_json::to_string(&r.metrics).unwrap_or_default();
    // Measured: the clock stood still 0.237 s, while the onboard thrust ratio's floor bound
    // lowered r until the vehicle lifted (3.11 s before that estimator, β1z alone learning the
    // 0.6 g shortfall); no floor contact under an airborne reference, no crash (0.521 s of contact
    // and a crash before the gate). MAE ξ 2.663 mm (3.093 before the known acceleration input (docs/latency.md), 55.4 mm
    // before the estimator; 2.663 mm before the trajectory preview's upload moved the link's loss
    // realisation, no gap reaching the preview).
    let w = r.mission.takeoff_wait_s;
    assert!((0.21..0.27).contains(&w), "waited {w} s: {ctx}");
    assert_eq!(r.metrics.floor_contact_s, 0.0, "{ctx}");
    assert!(!r.metrics.crashed, "{ctx}");
    assert_eq!(r.mission.phase, MissionPhase::Done);
    assert!(
        (r.metrics.mae_xi_m / 2.589e-3 - 1.0).abs() < 0.02,
        "MAE ξ {}: {ctx}",
        r.metrics.mae_xi_m
    );
}

#[test]
fn a_vehicle_that_cannot_lift_off_aborts_the_mission_on_the_floor() {
    let r = fly_lab(&["plant.mass_scale=4"]);
    let ctx = serde_json::to_string(&r.metrics).unwrap_or_default();
    // Four times the mass the software believes: the rotors' full thrust (4× the model's hover) is
    // below its weight, whatever the thrust ratio and β1z learn (×3 lifts off). The ground gives up
    // after `takeoff_timeout` (5 s), lands from where the vehicle is (the floor) and disarms.
    assert_eq!(r.mission.phase, MissionPhase::Aborted, "{ctx}");
    let w = r.mission.takeoff_wait_s;
    assert!((5.0..5.05).contains(&w), "waited {w} s: {ctx}");
    assert!(!r.metrics.crashed, "{ctx}");
    // While it waited, none. After the abort the ground lands (off the reference, so no crash)
    // while the scenario's reference climbs on: 0.886 s measured until the touchdown disarm.
    let c = r.metrics.floor_contact_s;
    assert!((0.85..0.92).contains(&c), "floor contact {c} s: {ctx}");
    assert!(
        r.timeline
            .last()
            .is_some_and(|c| c.arm == ArmState::Disarmed)
    );
}
