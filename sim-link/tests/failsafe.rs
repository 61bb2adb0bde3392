//! The link-loss and IMU-loss failsafe, flown in the lockstep with the fault plan: deterministic,
//! virtual time, tight bounds (each flight takes a fraction of a second in a release build).
//!
//! The onboard defaults under test (docs/failsafe.md): a setpoint older than `stale_after_s` =
//! 0.1 s → Hold (the last setpoint, extrapolated); older than `level_after_s` = 0.5 s →
//! LevelDescend (level, descend at 0.12 m/s); touchdown → Disarmed; frames back → Nominal. No IMU
//! sample for `imu_timeout_s` = 50 ms → motors cut. Outages start at mission time 30 s on paper-18
//! (moving, under the perturbation (17)) or 10 s on the hover scenario, `lab` profile, seed 1.
//! Bounds sit close to the values measured when they were written (in the comments).

use ground::scenario::Scenario;
use ground::station::MissionPhase;
use protocol::{ArmState, FailsafeState};
use sim_link::faults::{Direction, FaultPlan, Outage, Window};
use sim_link::lockstep::{FlightConfig, FlightResult, fly_paper};
use sim_link::metrics::Sample;
use sim_link::profile::Profile;

fn fly(scenario: &str, faults: FaultPlan) -> FlightResult {
    let s = Scenario::load(scenario).expect("built-in scenario");
    fly_paper(&FlightConfig::paper(s, Profile::LAB, 1, true).with_faults(faults))
}

fn link_outage(scenario: &str, outage: Outage) -> FlightResult {
    fly(
        scenario,
        FaultPlan {
            link_outages: vec![outage],
            ..FaultPlan::default()
        },
    )
}

/// The vehicle's state changes after take-off: (mission time [s], arm, failsafe).
fn transitions(r: &FlightResult) -> Vec<(f64, ArmState, FailsafeState)> {
    r.timeline
        .iter()
        .filter_map(|c| c.mission_t_s.map(|t| (t, c.arm, c.failsafe)))
        .collect()
}

/// Mission time of the first change into `failsafe` (with `arm`) at or after `after`.
fn first(r: &FlightResult, arm: ArmState, failsafe: FailsafeState, after: f64) -> Option<f64> {
    transitions(r)
        .into_iter()
        .find(|&(t, a, f)| t >= after && a == arm && f == failsafe)
        .map(|(t, ..)| t)
}

fn err(s: &Sample) -> f64 {
    (0..3)
        .map(|i| (s.pos_d[i] - s.pos[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Mean and worst distance from the reference over mission time [t0, t1) [m].
fn tracking(r: &FlightResult, t0: f64, t1: f64) -> (f64, f64) {
    let e: Vec<f64> = r
        .samples
        .iter()
        .filter(|s| (t0..t1).contains(&s.t))
        .map(err)
        .collect();
    assert!(!e.is_empty(), "no samples in [{t0}, {t1})");
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    (mean, e.iter().copied().fold(0.0, f64::max))
}

fn sample_at(r: &FlightResult, t: f64) -> &Sample {
    r.samples
        .iter()
        .find(|s| s.t >= t - 1e-9)
        .expect("a sample at that time")
}

/// Largest |θ|, |φ| over mission time [t0, t1) [rad].
fn max_tilt(r: &FlightResult, t0: f64, t1: f64) -> f64 {
    r.samples
        .iter()
        .filter(|s| (t0..t1).contains(&s.t))
        .map(|s| s.theta.abs().max(s.phi.abs()))
        .fold(0.0, f64::max)
}

fn assert_within(what: &str, got: f64, lo: f64, hi: f64) {
    assert!(
        (lo..=hi).contains(&got),
        "{what} = {got}, expected {lo}..={hi}"
    );
}

#[test]
fn a_0_2_s_outage_holds_and_never_levels() {
    let r = link_outage("paper-18", Outage::both(30.0, 0.2));
    // The last frame before the outage left at ≤ 30.0 s and arrived 5 ms later; Hold 0.1 s after.
    let hold = first(&r, ArmState::Armed, FailsafeState::Hold, 29.0).expect("hold");
    assert_within("hold at", hold, 30.09, 30.10);
    let back = first(&r, ArmState::Armed, FailsafeState::Nominal, hold).expect("recovers");
    assert_within("nominal again at", back, 30.2, 30.22);
    assert_eq!(
        first(&r, ArmState::Armed, FailsafeState::LevelDescend, 0.0),
        None
    );
    // Extrapolating the last setpoint for 0.1 s costs millimetres (measured 13 mm worst).
    let (_, worst) = tracking(&r, 30.0, 31.0);
    assert!(worst < 0.02, "worst error around the outage {worst} m");
    assert_eq!(r.mission.phase, MissionPhase::Done);
    assert!(!r.metrics.crashed);
}

#[test]
fn a_1_s_outage_levels_descends_and_recovers_within_2_s() {
    let r = link_outage("paper-18", Outage::both(30.0, 1.0));
    let hold = first(&r, ArmState::Armed, FailsafeState::Hold, 29.0).expect("hold");
    let level = first(&r, ArmState::Armed, FailsafeState::LevelDescend, hold).expect("level");
    assert_within("hold at", hold, 30.09, 30.10);
    assert_within("level-descend at", level, 30.49, 30.50);
    let back = first(&r, ArmState::Armed, FailsafeState::Nominal, level).expect("recovers");
    assert_within("nominal again at", back, 31.0, 31.02);
    // Levelled: from 0.2 s into the stage the tilt is within 0.05 rad (measured 0.029).
    assert!(max_tilt(&r, level + 0.2, back) < 0.05);
    // Tracking again 2 s after the link returns (measured mean 37 mm, worst 57 mm over 33–35 s).
    let (mean, worst) = tracking(&r, 33.0, 35.0);
    assert!(mean < 0.045 && worst < 0.07, "mean {mean} worst {worst}");
    assert_eq!(r.mission.phase, MissionPhase::Done);
}

#[test]
fn a_3_s_outage_descends_and_recovers_within_6_s() {
    let r = link_outage("paper-18", Outage::both(30.0, 3.0));
    let level = first(&r, ArmState::Armed, FailsafeState::LevelDescend, 29.0).expect("level");
    assert_within("level-descend at", level, 30.49, 30.50);
    let back = first(&r, ArmState::Armed, FailsafeState::Nominal, level).expect("recovers");
    assert_within("nominal again at", back, 33.0, 33.02);
    // 2.5 s at 0.12 m/s: 0.30 m of descent (measured 0.32 m, NED z up is negative).
    let climb = sample_at(&r, 33.0).pos[2] - sample_at(&r, 30.0).pos[2];
    assert_within("descent", climb, 0.28, 0.36);
    assert!(max_tilt(&r, level + 0.2, back) < 0.05);
    // Nothing on board knows position: the perturbation's 0.25 m/s² push drifts it metres while
    // levelled (measured 4.4 m mean over 33–35 s). 6–8 s after the link returns it tracks again
    // (measured mean 19 mm, worst 29 mm).
    let (mean, worst) = tracking(&r, 39.0, 41.0);
    assert!(mean < 0.025 && worst < 0.04, "mean {mean} worst {worst}");
    assert_eq!(r.mission.phase, MissionPhase::Done);
    assert!(!r.metrics.crashed);
}

#[test]
fn an_8_s_outage_lands_and_disarms_on_the_floor() {
    let r = link_outage("hover", Outage::both(10.0, 8.0));
    let level = first(&r, ArmState::Armed, FailsafeState::LevelDescend, 9.0).expect("level");
    assert_within("level-descend at", level, 10.49, 10.50);
    // 0.5 m at 0.12 m/s plus the touchdown test (0.5 s still, armed after 1 s of descent):
    // disarmed at 15.44 s.
    let disarm = transitions(&r)
        .into_iter()
        .find(|&(t, a, _)| t > level && a == ArmState::Disarmed)
        .map(|(t, ..)| t)
        .expect("disarms");
    assert_within("disarmed at", disarm, 15.3, 15.6);
    // On the floor when the motors stop, not in mid-air.
    let z = sample_at(&r, disarm).pos[2];
    assert!(z > -0.01, "disarmed at height {} m", -z);
    assert!(!r.metrics.crashed);
    // The ground sees a vehicle that disarmed in flight and gives up (issue 10 makes this a land).
    assert_eq!(r.mission.phase, MissionPhase::Aborted);
}

#[test]
fn an_uplink_only_outage_is_a_link_loss_and_a_downlink_only_one_is_not() {
    let both = link_outage("paper-18", Outage::both(30.0, 3.0));
    let up = link_outage("paper-18", Outage::both(30.0, 3.0).only(Direction::Uplink));
    let down = link_outage(
        "paper-18",
        Outage::both(30.0, 3.0).only(Direction::Downlink),
    );
    // The vehicle only hears the uplink: cutting it alone gives the same failsafe timeline.
    let states = |r: &FlightResult| {
        transitions(r)
            .into_iter()
            .map(|(t, a, f)| ((t * 1e3).round() as i64, a, f))
            .collect::<Vec<_>>()
    };
    assert_eq!(states(&up), states(&both));
    // Without telemetry for 3 s the vehicle flies on as if nothing happened (measured MAE ξ
    // 4.55 mm against 4.53 mm without the outage).
    assert_eq!(
        first(&down, ArmState::Armed, FailsafeState::Hold, 0.0),
        None
    );
    assert_within(
        "downlink-only MAE xi",
        down.metrics.mae_xi_m,
        0.0044,
        0.0047,
    );
    assert!(down.downlink.bytes_outage > 0 && down.metrics.link.bytes_outage == 0);
    assert!(up.metrics.link.bytes_outage > 0 && up.downlink.bytes_outage == 0);
}

#[test]
fn an_imu_gap_shorter_than_the_timeout_is_flown_through() {
    let r = fly(
        "paper-18",
        FaultPlan {
            imu_outages: vec![Window {
                start_s: 30.0,
                duration_s: 0.03,
            }],
            ..FaultPlan::default()
        },
    );
    // Armed before take-off; after it, only the disarm after landing.
    let after: Vec<_> = transitions(&r)
        .into_iter()
        .map(|(_, a, f)| (a, f))
        .collect();
    assert_eq!(after, [(ArmState::Disarmed, FailsafeState::Nominal)]);
    assert_eq!(r.mission.phase, MissionPhase::Done);
    assert_within("MAE xi", r.metrics.mae_xi_m, 0.0044, 0.0047);
}

#[test]
fn imu_loss_longer_than_the_timeout_cuts_the_motors_after_50_ms() {
    let r = fly(
        "paper-18",
        FaultPlan {
            imu_outages: vec![Window {
                start_s: 30.0,
                duration_s: 0.1,
            }],
            ..FaultPlan::default()
        },
    );
    let cut = transitions(&r)
        .into_iter()
        .find(|&(t, a, _)| t > 29.0 && a == ArmState::Disarmed)
        .map(|(t, ..)| t)
        .expect("motors cut");
    // The last sample came at 29.999 s; the cut comes at the 50 ms timeout (measured 30.049 s).
    assert_within("cut at", cut, 30.048, 30.051);
    // Today this is a fall from 0.5 m (issue 10 coasts on the gyro instead).
    assert_eq!(r.mission.phase, MissionPhase::Aborted);
}

#[test]
fn a_flight_with_faults_is_bit_reproducible() {
    let plan = FaultPlan {
        link_outages: vec![
            Outage::both(30.0, 1.0),
            Outage::both(50.0, 0.5).only(Direction::Uplink),
        ],
        imu_outages: vec![Window {
            start_s: 60.0,
            duration_s: 0.02,
        }],
    };
    let a = fly("paper-18", plan.clone());
    let b = fly("paper-18", plan);
    assert_eq!(a.samples, b.samples);
    assert_eq!(a.timeline, b.timeline);
}

/// Found by the process smoke tests: an outage while the vehicle is still climbing to its hover
/// height (hover scenario, 6 s) gives a level-descend that climbs 8.5 cm over 2.5 s instead of
/// descending 0.30 m. The accelerometer speed estimate leaks towards zero while flying nominal, so
/// the climb in progress at the outage reads as "still"; the descent loop then holds the climb.
/// The failsafe rework (issue 10: a vertical-speed loop that lands) must make this pass.
#[test]
#[ignore = "known defect: the failsafe descent right after take-off (issue 10)"]
fn an_outage_right_after_take_off_descends() {
    let r = link_outage("hover", Outage::both(6.0, 3.0));
    let level = first(&r, ArmState::Armed, FailsafeState::LevelDescend, 5.0).expect("level");
    let drop = sample_at(&r, 9.0).pos[2] - sample_at(&r, level).pos[2];
    assert!(drop > 0.2, "descended {drop} m in the level-descend stage");
}
