//! The link-loss and IMU-loss failsafe, flown in the lockstep with the fault plan: deterministic,
//! virtual time, tight bounds (each flight takes a fraction of a second in a release build).
//!
//! The onboard defaults under test (docs/failsafe.md): a setpoint older than `stale_after_s` =
//! 0.2 s → Hold (the last setpoint, extrapolated); older than `level_after_s` = 0.5 s →
//! LevelDescend (level with horizontal damping, descend at 0.2 m/s); touchdown → Disarmed; frames
//! back → Nominal. An IMU gap is coasted on the gyro model; no plausible IMU sample for
//! `imu_lost_s` = 0.6 s → motors cut. Outages start at mission time 30 s on paper-18
//! (moving, under the perturbation (17)) or 10 s on the hover scenario, `lab` profile, seed 1.
//! Bounds sit close to the values measured when they were written (in the comments). These
//! flights are without the trajectory preview (`with_preview(false)`: the stages as on a vehicle
//! without one); the last tests fly it.

use ground::scenario::Scenario;
use ground::station::MissionPhase;
use protocol::{ArmState, FailsafeState};
use sim_link::faults::{Direction, FaultPlan, Outage, Updraft, Window};
use sim_link::lockstep::{FlightConfig, FlightResult, fly_paper};
use sim_link::metrics::Sample;
use sim_link::profile::Profile;

mod flight_window;
use flight_window::{err, max_tilt, tracking};

/// Without the trajectory preview: the stages as they are without one (with a preview on board
/// they come later: `a_valid_preview_*` below and docs/failsafe.md, "Preview").
fn fly(scenario: &str, faults: FaultPlan) -> FlightResult {
    let s = Scenario::load(scenario).expect("built-in scenario");
    fly_paper(
        &FlightConfig::paper(s, Profile::LAB, 1, true)
            .with_faults(faults)
            .with_preview(false),
    )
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

fn sample_at(r: &FlightResult, t: f64) -> &Sample {
    r.samples
        .iter()
        .find(|s| s.t >= t - 1e-9)
        .expect("a sample at that time")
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
    // The last frame before the outage left at ≤ 30.0 s and arrived 5 ms later; Hold 0.2 s after.
    let hold = first(&r, ArmState::Armed, FailsafeState::Hold, 29.0).expect("hold");
    assert_within("hold at", hold, 30.19, 30.20);
    let back = first(&r, ArmState::Armed, FailsafeState::Nominal, hold).expect("recovers");
    assert_within("nominal again at", back, 30.2, 30.22);
    assert_eq!(
        first(&r, ArmState::Armed, FailsafeState::LevelDescend, 0.0),
        None
    );
    // Extrapolating the last setpoint through the whole outage (measured 16 mm worst; 38 mm
    // when `stale_after_s` was 0.1 s and Hold levelled the vehicle for the second 0.1 s).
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
    assert_within("hold at", hold, 30.19, 30.20);
    assert_within("level-descend at", level, 30.49, 30.50);
    let back = first(&r, ArmState::Armed, FailsafeState::Nominal, level).expect("recovers");
    assert_within("nominal again at", back, 31.0, 31.02);
    // Levelling with horizontal damping: the tilt stays within what `level_max_accel` = 2 m/s²
    // asks for, atan(2/9.81) = 0.2 rad (measured 0.183 rad; 0.126 rad when `stale_after_s` was
    // 0.1 s: riding 0.1 s longer on the trajectory's tilt, the vehicle enters LevelDescend faster;
    // 0.192 rad since the known acceleration input (docs/latency.md), which changed the state the outage starts from).
    let tilt = max_tilt(&r, level + 0.2, back);
    assert!(tilt < 0.195, "tilt {tilt}");
    // Tracking again 2 s after the link returns (measured mean 65 mm, worst 91 mm over 33–35 s;
    // 74 / 103 mm with `stale_after_s` 0.1 s; 37 / 57 mm when the descent was 0.12 m/s and the
    // level stage did not tilt to damp).
    let (mean, worst) = tracking(&r, 33.0, 35.0);
    assert!(mean < 0.075 && worst < 0.1, "mean {mean} worst {worst}");
    assert_eq!(r.mission.phase, MissionPhase::Done);
}

#[test]
fn a_3_s_outage_descends_and_recovers_within_6_s() {
    let r = link_outage("paper-18", Outage::both(30.0, 3.0));
    let level = first(&r, ArmState::Armed, FailsafeState::LevelDescend, 29.0).expect("level");
    assert_within("level-descend at", level, 30.49, 30.50);
    let back = first(&r, ArmState::Armed, FailsafeState::Nominal, level).expect("recovers");
    assert_within("nominal again at", back, 33.0, 33.02);
    // 2.5 s at 0.2 m/s: 0.5 m less the ramp (measured 0.476 m, NED z up is negative).
    let climb = sample_at(&r, 33.0).pos[2] - sample_at(&r, 30.0).pos[2];
    assert_within("descent", climb, 0.45, 0.50);
    // As in the 1 s outage (measured 0.192 rad; 0.183 before the known acceleration input (docs/latency.md)).
    let tilt = max_tilt(&r, level + 0.2, back);
    assert!(tilt < 0.195, "tilt {tilt}");
    // Nothing on board knows position, but the damping on the accelerometer's velocity stops
    // the drift: measured 1.67 m from the (moving) reference at 33 s (4.4 m without damping).
    let off = err(sample_at(&r, 33.0));
    assert!(off < 1.85, "off {off}");
    // 6–8 s after the link returns it tracks again (measured mean 11 mm, worst 24 mm; 13 / 30 mm
    // with `stale_after_s` 0.1 s).
    let (mean, worst) = tracking(&r, 39.0, 41.0);
    assert!(mean < 0.013 && worst < 0.03, "mean {mean} worst {worst}");
    assert_eq!(r.mission.phase, MissionPhase::Done);
    assert!(!r.metrics.crashed);
}

#[test]
fn an_8_s_outage_lands_and_disarms_on_the_floor() {
    let r = link_outage("hover", Outage::both(10.0, 8.0));
    let level = first(&r, ArmState::Armed, FailsafeState::LevelDescend, 9.0).expect("level");
    assert_within("level-descend at", level, 10.49, 10.50);
    // 0.5 m at 0.2 m/s, then the touchdown test (thrust ramped down at 2 m/s³ to 1.5 m/s²
    // below the trim while still, then 0.5 s): disarmed at 14.516 s.
    let disarm = transitions(&r)
        .into_iter()
        .find(|&(t, a, _)| t > level && a == ArmState::Disarmed)
        .map(|(t, ..)| t)
        .expect("disarms");
    // 14.405 s since the known acceleration input (docs/latency.md).
    assert_within("disarmed at", disarm, 14.35, 14.45);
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
    // 3.66 mm against 3.63 mm without the outage; the ground's delay compensation runs on its
    // last measurement meanwhile).
    assert_eq!(
        first(&down, ArmState::Armed, FailsafeState::Hold, 0.0),
        None
    );
    assert_within(
        "downlink-only MAE xi",
        down.metrics.mae_xi_m,
        // Measured 2.696 mm since the known acceleration input (docs/latency.md).
        0.0026,
        0.0028,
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
    // Armed before take-off; after it, only the mission's end: the ground's Land command, then the
    // disarm on the floor.
    let after: Vec<_> = transitions(&r)
        .into_iter()
        .map(|(_, a, f)| (a, f))
        .collect();
    assert_eq!(
        after,
        [
            (ArmState::Landing, FailsafeState::Nominal),
            (ArmState::Disarmed, FailsafeState::Nominal)
        ]
    );
    assert_eq!(r.mission.phase, MissionPhase::Done);
    // Measured 2.626 mm since the known acceleration input (docs/latency.md) (3.63 mm before, as without the gap).
    assert_within("MAE xi", r.metrics.mae_xi_m, 0.0025, 0.0028);
}

fn imu_fault(scenario: &str, outage: Option<Window>, frozen: Option<Window>) -> FlightResult {
    fly(
        scenario,
        FaultPlan {
            imu_outages: outage.into_iter().collect(),
            imu_frozen: frozen.into_iter().collect(),
            ..FaultPlan::default()
        },
    )
}

fn window(start_s: f64, duration_s: f64) -> Window {
    Window {
        start_s,
        duration_s,
    }
}

/// Issue 10: a 100 ms IMU gap cut the motors at 50 ms (3 m/s impact). Now the attitude is coasted
/// on the gyro model and the mission goes on.
#[test]
fn a_100_ms_imu_gap_is_coasted_and_the_mission_goes_on() {
    let r = imu_fault("paper-18", Some(window(30.0, 0.1)), None);
    let after: Vec<_> = transitions(&r)
        .into_iter()
        .map(|(_, a, f)| (a, f))
        .collect();
    assert_eq!(
        after,
        [
            (ArmState::Landing, FailsafeState::Nominal),
            (ArmState::Disarmed, FailsafeState::Nominal)
        ],
        "only the mission's end: the Land command and the disarm on the floor"
    );
    assert_eq!(r.mission.phase, MissionPhase::Done);
    assert!(!r.metrics.crashed);
    // Against the same flight without the fault, over 30–31 s: measured worst tilt 0.317 rad
    // (0.323 without), worst tracking error 14.1 mm (14.9 mm without): the gap is invisible.
    let base = fly("paper-18", FaultPlan::default());
    let (tilt, tilt0) = (max_tilt(&r, 30.0, 31.0), max_tilt(&base, 30.0, 31.0));
    let (worst, worst0) = (tracking(&r, 30.0, 31.0).1, tracking(&base, 30.0, 31.0).1);
    assert!(
        tilt < 0.33 && worst < 0.017,
        "tilt {tilt} ({tilt0}) worst {worst} ({worst0})"
    );
}

/// Issue 10: an IMU frozen for 0.5 s (the same sample, bit for bit, on time) flipped the vehicle
/// past 90° within 0.55 s. Now the frozen samples are refused after 10 and the attitude coasted.
#[test]
fn a_0_5_s_frozen_imu_is_detected_coasted_and_survived() {
    let r = imu_fault("paper-18", None, Some(window(30.0, 0.5)));
    assert!(!r.metrics.crashed, "{:?}", r.metrics.crash);
    assert_eq!(r.mission.phase, MissionPhase::Done);
    // Against the same flight without the fault, over 30–32 s: measured worst tilt 0.360 rad
    // (0.363 without), worst tracking error 23.9 mm (17.0 mm without); since the known acceleration input (docs/latency.md):
    // tilt 0.346 rad (0.352), worst 42.8 mm (9.6 mm without): the filter, given the acceleration
    // the vehicle was commanded, is slower to see the one a wrong attitude makes.
    let base = fly("paper-18", FaultPlan::default());
    let (tilt, tilt0) = (max_tilt(&r, 30.0, 32.0), max_tilt(&base, 30.0, 32.0));
    let (worst, worst0) = (tracking(&r, 30.0, 32.0).1, tracking(&base, 30.0, 32.0).1);
    assert!(
        tilt < 0.36 && worst < 0.045,
        "tilt {tilt} ({tilt0}) worst {worst} ({worst0})"
    );
}

/// A sensor gone for good: cut once no plausible sample came for `imu_lost_s` = 0.6 s.
#[test]
fn imu_loss_longer_than_imu_lost_s_cuts_the_motors() {
    let r = imu_fault("paper-18", Some(window(30.0, 5.0)), None);
    let cut = transitions(&r)
        .into_iter()
        .find(|&(t, a, _)| t > 29.0 && a == ArmState::Disarmed)
        .map(|(t, ..)| t)
        .expect("motors cut");
    // The last sample came at 29.999 s; the cut comes 0.6 s later (measured 30.599 s).
    assert_within("cut at", cut, 30.598, 30.601);
    // The coast flies on until then: worst tracking error until the cut measured 14.1 mm (the
    // simulated airframe is the coast's own model: rigid body, the mixer's torque, known J).
    let (_, worst) = tracking(&r, 30.0, cut);
    assert!(worst < 0.017, "worst {worst}");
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
        ..FaultPlan::default()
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
/// Fixed by the failsafe rework (issue 10): leak and bias time constants of 20 s / 30 s and a PI
/// speed loop (measured 0.39 m).
#[test]
fn an_outage_right_after_take_off_descends() {
    let r = link_outage("hover", Outage::both(6.0, 3.0));
    let level = first(&r, ArmState::Armed, FailsafeState::LevelDescend, 5.0).expect("level");
    let drop = sample_at(&r, 9.0).pos[2] - sample_at(&r, level).pos[2];
    assert!(drop > 0.35, "descended {drop} m in the level-descend stage");
}

// ---------------------------------------------------------------------------------------------
// The landing campaign of issue 10: link cut for good at t = 10, 30, 40 s on paper-18, seeds 1–10.

/// How a failsafe landing ended, from the 100 Hz samples and the vehicle's timeline.
#[derive(Debug, Clone, Copy)]
struct Landing {
    /// Mission time of the first sample on the floor [s].
    touchdown_s: f64,
    /// Vertical and horizontal speed over the 10 ms before it [m/s].
    v_vert: f64,
    v_horiz: f64,
    /// Horizontal distance from the position at the cut to the touchdown point [m].
    drift_m: f64,
    /// Height when the motors stopped [m] (`None`: still armed when the run ended).
    cut_height_m: Option<f64>,
}

/// Floor contact: within 2 mm of the floor (the plant's floor is z = 0, NED).
const ON_FLOOR_M: f64 = 0.002;

fn landing(r: &FlightResult, cut_s: f64) -> Option<Landing> {
    let s = &r.samples;
    let at_cut = sample_at(r, cut_s);
    let k = s
        .iter()
        .position(|x| x.t > cut_s && -x.pos[2] <= ON_FLOOR_M)?;
    let (a, b) = (&s[k - 1], &s[k]);
    let dt = b.t - a.t;
    let d = |i: usize| (b.pos[i] - a.pos[i]) / dt;
    let cut_height_m = transitions(r)
        .into_iter()
        .find(|&(t, a, _)| t > cut_s && a == ArmState::Disarmed)
        .map(|(t, ..)| -sample_at(r, t).pos[2]);
    Some(Landing {
        touchdown_s: b.t,
        v_vert: d(2),
        v_horiz: d(0).hypot(d(1)),
        drift_m: (b.pos[0] - at_cut.pos[0]).hypot(b.pos[1] - at_cut.pos[1]),
        cut_height_m,
    })
}

type Row = (f64, u64, Option<Landing>, Option<&'static str>);

/// The 30 flights: cut at 10, 30, 40 s, seeds 1–10, `lab`, paper-18, with `faults(cut)`.
fn campaign(faults: impl Fn(f64) -> FaultPlan) -> Vec<Row> {
    let s = Scenario::load("paper-18").expect("built-in scenario");
    let mut out = Vec::new();
    for cut in [10.0, 30.0, 40.0] {
        for seed in 1..=10 {
            let cfg = FlightConfig::paper(s.clone(), Profile::LAB, seed, true)
                .with_faults(faults(cut))
                .with_preview(false);
            let r = fly_paper(&cfg);
            out.push((
                cut,
                seed,
                landing(&r, cut),
                r.metrics.crash.map(|c| c.reason),
            ));
        }
    }
    out
}

/// Worst touchdown over a campaign: (vertical, horizontal speed [m/s], drift [m], highest cut
/// [m]); panics naming the flight if one did not land or was cut in the air.
fn worst(name: &str, rows: &[Row]) -> [f64; 4] {
    println!("{name}: cut seed touchdown_s v_vert v_horiz drift cut_height");
    let mut w = [0.0f64; 4];
    for &(cut, seed, l, crashed) in rows {
        let l = l.unwrap_or_else(|| panic!("{name}: cut {cut} seed {seed}: no touchdown"));
        let h = l
            .cut_height_m
            .unwrap_or_else(|| panic!("{name}: cut {cut} seed {seed}: never disarmed"));
        println!(
            "{cut:4} {seed:2} {:6.2} {:5.3} {:5.3} {:5.2} {h:5.3}",
            l.touchdown_s, l.v_vert, l.v_horiz, l.drift_m
        );
        assert_eq!(crashed, None, "{name}: cut {cut} seed {seed}");
        for (w, v) in w.iter_mut().zip([l.v_vert, l.v_horiz, l.drift_m, h]) {
            *w = w.max(v);
        }
    }
    println!("{name}: worst {w:.3?}");
    w
}

fn cut_for_good(cut: f64) -> FaultPlan {
    FaultPlan {
        link_outages: vec![Outage::both(cut, 200.0)],
        ..FaultPlan::default()
    }
}

/// Issue 10's targets: touchdown ≤ 0.5 m/s vertical and horizontal, drift ≤ 3 m, no motor cut
/// above 5 cm. Measured worst: 0.227 m/s, 0.424 m/s, 1.34 m, cut on the floor (table in
/// docs/failsafe.md).
#[test]
fn a_link_cut_for_good_lands_gently_near_where_it_was() {
    let [v, h, drift, cut] = worst("link cut", &campaign(cut_for_good));
    assert!(v < 0.25, "vertical {v} m/s");
    assert!(h < 0.45, "horizontal {h} m/s");
    assert!(drift < 1.4, "drift {drift} m");
    assert!(cut < 0.01, "cut at {cut} m");
}

/// The same with an upward push of 0.5 m/s² for the whole outage, unknown to the trim: the
/// speed loop's integral descends through it. Measured worst: 0.275 m/s, 0.487 m/s, 1.92 m
/// (0.588 m/s horizontal with `stale_after_s` = 0.1 s: now within issue 10's 0.5 m/s here too).
#[test]
fn a_link_cut_for_good_lands_against_an_updraft() {
    let rows = campaign(|cut| FaultPlan {
        updrafts: vec![Updraft {
            window: Window {
                start_s: cut,
                duration_s: 200.0,
            },
            up_m_s2: 0.5,
        }],
        ..cut_for_good(cut)
    });
    let [v, h, drift, cut] = worst("link cut + updraft 0.5 m/s²", &rows);
    assert!(v < 0.3, "vertical {v} m/s");
    assert!(h < 0.5, "horizontal {h} m/s");
    assert!(drift < 2.1, "drift {drift} m");
    assert!(cut < 0.01, "cut at {cut} m");
}

/// Issue 10's "pose lost 3 s": the ground stops sending for 3 s at hover height, then resumes.
/// The old descent hovered at 0.56 m, declared touchdown in mid-air and cut (3 m/s impact). Now
/// the vehicle is either still flying when the frames return or disarms on the floor.
#[test]
fn a_3_s_outage_in_hover_never_cuts_in_mid_air() {
    let r = link_outage("hover", Outage::both(10.0, 3.0));
    // Hold, LevelDescend, Nominal again when the frames return; the only disarm is the mission's
    // own landing at its end (measured 30.508 s).
    let states: Vec<_> = transitions(&r)
        .into_iter()
        .map(|(_, a, f)| (a, f))
        .collect();
    assert_eq!(
        states,
        [
            (ArmState::Armed, FailsafeState::Hold),
            (ArmState::Armed, FailsafeState::LevelDescend),
            (ArmState::Armed, FailsafeState::Nominal),
            (ArmState::Landing, FailsafeState::Nominal),
            (ArmState::Disarmed, FailsafeState::Nominal),
        ]
    );
    // 2.5 s at 0.2 m/s from 0.5 m: measured lowest 56 mm, still in the air and armed.
    let low = r
        .samples
        .iter()
        .filter(|s| (10.0..13.5).contains(&s.t))
        .map(|s| -s.pos[2])
        .fold(f64::INFINITY, f64::min);
    // 32.9 mm since the known acceleration input (docs/latency.md).
    assert_within("lowest height", low, 0.03, 0.075);
    assert_eq!(r.mission.phase, MissionPhase::Done);
    assert!(!r.metrics.crashed);
}

/// With the trajectory preview on board (the default): a 1 s outage on paper-18 is flown through
/// on the preview, Nominal all along (without it: Hold at 0.2 s, LevelDescend at 0.5 s, above);
/// a 3 s one reaches Hold at 1.5 s and LevelDescend at 2 s (`preview_stale_after_s`,
/// `preview_level_after_s`) and recovers.
#[test]
fn a_valid_preview_flies_an_outage_and_moves_the_stages_later() {
    let s = Scenario::load("paper-18").expect("built-in scenario");
    let fly_preview = |outage: Outage| {
        let faults = FaultPlan {
            link_outages: vec![outage],
            ..FaultPlan::default()
        };
        fly_paper(&FlightConfig::paper(s.clone(), Profile::LAB, 1, true).with_faults(faults))
    };
    let r = fly_preview(Outage::both(30.0, 1.0));
    assert!(!r.metrics.crashed);
    assert_eq!(first(&r, ArmState::Armed, FailsafeState::Hold, 0.0), None);
    let (_, e) = tracking(&r, 30.0, 33.0);
    // Measured: 74 mm worst over 30–33 s (the same outage without the preview levels and
    // descends: a_1_s_outage_levels_descends_and_recovers_within_2_s).
    assert!(e < 0.08, "worst tracking error {e} m");
    let r = fly_preview(Outage::both(30.0, 3.0));
    assert!(!r.metrics.crashed);
    let hold = first(&r, ArmState::Armed, FailsafeState::Hold, 30.0).expect("Hold");
    let level = first(&r, ArmState::Armed, FailsafeState::LevelDescend, 30.0).expect("Level");
    // The last frame arrived just before 30 s: the stages 1.5 s and 2 s after it.
    assert_within("Hold at", hold, 31.45, 31.5);
    assert_within("LevelDescend at", level, 31.95, 32.0);
    let back = first(&r, ArmState::Armed, FailsafeState::Nominal, 33.0).expect("recovered");
    assert!(back < 33.1, "Nominal again at {back}");
}
