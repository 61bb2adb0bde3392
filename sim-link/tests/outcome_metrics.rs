//! The honest outcome metrics on constructed flights: a [`SimVehicle`] stepped by hand, so the
//! duties (and with them floor contact, saturation and the failsafe stage) are ours to choose.

use core::time::Duration;

use ground::scenario::Scenario;
use protocol::FailsafeState;
use sim_link::faults::FaultPlan;
use sim_link::lockstep::{FlightConfig, fly_paper};
use sim_link::metrics::{AIRBORNE_Z_M, FLOOR_CRASH_HOLD_S, LinkCounts, Metrics};
use sim_link::plant::{RigidBodyParams, VehicleAirframe};
use sim_link::profile::Profile;
use sim_link::sim_vehicle::{MissionView, Observed, SimVehicle, SimVehicleConfig, TICK_S};

/// Steps a vehicle through mission time 0..`secs` with `duty(k)` and `failsafe(k)` on tick k.
fn fly_by_hand(
    scenario: &Scenario,
    secs: f64,
    duty: impl Fn(u64) -> [f64; 4],
    failsafe: impl Fn(u64) -> FailsafeState,
) -> Metrics {
    let vehicle = onboard::vehicle::VehicleParams::paper();
    let airframe = VehicleAirframe::new(&vehicle);
    let faults = FaultPlan::default();
    let profile = Profile::IDEAL;
    let mut v = SimVehicle::new(SimVehicleConfig {
        scenario,
        profile: &profile,
        seed: 1,
        body: RigidBodyParams::from_vehicle(&vehicle),
        airframe: &airframe,
        faults: &faults,
        record: false,
    });
    let ticks = (secs / TICK_S).round() as u64;
    for k in 0..=ticks {
        let now = Duration::from_millis(k);
        let t = Some(k as f64 * TICK_S);
        v.sense(now, t);
        let obs = Observed {
            failsafe: failsafe(k),
            ..Observed::default()
        };
        v.step(&duty(k), MissionView { t, finished: false }, &obs);
        assert!(!v.crashed(), "no terminal crash at tick {k}");
    }
    v.finish("ideal", 1, 0.0, LinkCounts::default()).0
}

/// The first mission time [s] at which the reference is airborne, and how long it is airborne
/// within [0, secs], on the 1 ms grid.
fn reference_airborne(scenario: &Scenario, secs: f64) -> (f64, f64) {
    let ticks = (secs / TICK_S).round() as u64;
    let up: Vec<f64> = (0..=ticks)
        .map(|k| k as f64 * TICK_S)
        .filter(|&t| scenario.reference.sample(t).z[0] <= -AIRBORNE_Z_M)
        .collect();
    (up[0], up.len() as f64 * TICK_S)
}

#[test]
fn a_vehicle_left_on_the_floor_while_the_reference_climbs_crashed() {
    let scenario = Scenario::builtin("hover").expect("built-in");
    let secs = 8.0;
    let (t_up, airborne_s) = reference_airborne(&scenario, secs);
    assert!(airborne_s > 1.0, "the reference climbs before {secs} s");
    // Motors at 10 %: well below hover (≈ 50 %), so the vehicle never leaves the floor.
    let m = fly_by_hand(&scenario, secs, |_| [0.1; 4], |_| FailsafeState::Nominal);
    assert!(
        (m.floor_contact_s - airborne_s).abs() < 1.5e-3,
        "floor contact {} s, reference airborne {airborne_s} s",
        m.floor_contact_s
    );
    assert!(m.crashed, "{m:?}");
    let crash = m.crash.expect("a crash");
    assert_eq!(crash.reason, "on the floor while the reference is airborne");
    assert!((crash.t - t_up).abs() < 1.5e-3, "{crash:?} vs {t_up}");
    assert!(FLOOR_CRASH_HOLD_S < airborne_s);
    // Idle, not saturated: 10 % is neither 0 % nor 100 %.
    assert_eq!((m.saturated_low_s, m.saturated_high_s), (0.0, 0.0));
    // Sitting on the floor below the reference: the excursion is the reference's altitude.
    let top = scenario.reference.sample(secs).z[0].abs();
    assert!((m.max_excursion_m - top).abs() < 0.02, "{m:?} vs {top}");
}

#[test]
fn rotor_saturation_and_failsafe_stages_are_timed_per_tick() {
    let scenario = Scenario::builtin("hover").expect("built-in");
    let secs = 8.0;
    let (t_up, _) = reference_airborne(&scenario, secs);
    let k_up = (t_up / TICK_S).round() as u64;
    // Once the reference is up: 200 ticks with rotor 1 at 0 %, then 300 with rotor 3 at 100 %,
    // otherwise 10 %. Failsafe: hold on ticks 1000..1250, level-descend on 2000..2100.
    let duty = |k: u64| {
        let mut d = [0.1; 4];
        if (k_up..k_up + 200).contains(&k) {
            d[0] = 0.0;
        } else if (k_up + 200..k_up + 500).contains(&k) {
            d[2] = 1.0;
        }
        d
    };
    let failsafe = |k: u64| match k {
        1000..1250 => FailsafeState::Hold,
        2000..2100 => FailsafeState::LevelDescend,
        _ => FailsafeState::Nominal,
    };
    let m = fly_by_hand(&scenario, secs, duty, failsafe);
    assert!((m.saturated_low_s - 0.200).abs() < 1e-9, "{m:?}");
    assert!((m.saturated_high_s - 0.300).abs() < 1e-9, "{m:?}");
    assert!((m.failsafe_hold_s - 0.250).abs() < 1e-9, "{m:?}");
    assert!((m.failsafe_level_s - 0.100).abs() < 1e-9, "{m:?}");
}

/// The lockstep's failsafe time in the metrics is the mission outcome's, tick for tick.
#[test]
fn lockstep_failsafe_time_matches_the_mission_outcome() {
    let mut scenario = Scenario::builtin("hover").expect("built-in");
    scenario.duration_s = 12.0;
    let faults = FaultPlan {
        link_outages: vec![sim_link::faults::Outage::both(8.0, 1.5)],
        ..FaultPlan::default()
    };
    // Without the trajectory preview, which would fly most of the 1.5 s outage in Nominal.
    let cfg = FlightConfig::paper(scenario, Profile::LAB, 1, false)
        .with_faults(faults)
        .with_preview(false);
    let r = fly_paper(&cfg);
    let m = &r.metrics;
    assert!(m.failsafe_hold_s > 0.1, "{m:?}");
    assert_eq!(m.failsafe_hold_s, r.mission.hold_s);
    assert_eq!(m.failsafe_level_s, r.mission.level_s);
}
