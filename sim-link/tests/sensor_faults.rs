//! Sensor faults of issue 10 that the fault plan injects in the lockstep: a frozen mocap stream
//! (the same pose, bit for bit, with fresh stamps) while hovering and while moving, and gyro
//! spikes. Deterministic, virtual time, `lab`, seed 1; bounds sit close to the values measured
//! when they were written (in the comments).

use ground::scenario::Scenario;
use ground::station::MissionPhase;
use protocol::{ArmState, FailsafeState};
use sim_link::faults::{FaultPlan, Window};
use sim_link::knobs;
use sim_link::lockstep::{FlightConfig, FlightResult, fly_paper};
use sim_link::profile::Profile;

mod flight_window;
use flight_window::{max_tilt, tracking};

fn fly(scenario: &str, faults: FaultPlan) -> FlightResult {
    fly_with(scenario, Profile::LAB, faults)
}

/// With the trajectory preview (the default): the ground, blind while the mocap is frozen,
/// withholds its setpoints and says so with the "withheld" mark, so the vehicle holds and levels as
/// without a preview (docs/failsafe.md, "Preview"). Without the mark, paper-18's freeze below was
/// flown open loop on the preview, came back 0.49 m off at 32.1 s and crashed (sustained excursion)
/// at 32.12 s; the figures pinned below are the ones measured before the preview existed.
fn fly_with(scenario: &str, profile: Profile, faults: FaultPlan) -> FlightResult {
    let s = Scenario::load(scenario).expect("built-in scenario");
    fly_paper(&FlightConfig::paper(s, profile, 1, true).with_faults(faults))
}

fn window(start_s: f64, duration_s: f64) -> Window {
    Window {
        start_s,
        duration_s,
    }
}

/// Worst distance from the reference over mission time [t0, t1) [m].
fn worst_error(r: &FlightResult, t0: f64, t1: f64) -> f64 {
    tracking(r, t0, t1).1
}

fn mocap_frozen(scenario: &str, profile: Profile, w: Window) -> FlightResult {
    fly_with(
        scenario,
        profile,
        FaultPlan {
            mocap_frozen: vec![w],
            ..FaultPlan::default()
        },
    )
}

/// Issue 10: "mocap frozen 2 s (same pose repeated): not detected". A hovering body seen by a
/// very good camera system (50 µm of noise here) looks still to the filter, so only the run of
/// identical poses gives the freeze away: the 20th identical pose (0.2 s in) is refused, the ground
/// withholds setpoints at once, the vehicle holds and levels, and the ground takes it back when the
/// stream moves again. (With `lab`'s 0.5 mm the filter's velocity noise already makes the first
/// repeat a "moving body" repeat: all 200 refused.)
#[test]
fn a_mocap_stream_frozen_while_hovering_is_detected_and_the_hover_resumes() {
    let quiet = knobs::resolve("lab", &["mocap.pos_noise_m=0.00005".to_owned()]).expect("knob");
    let r = mocap_frozen("hover", quiet, window(10.0, 2.0));
    let f = r.mission.pose_filter;
    // Measured: one frozen run, 181 poses refused (2 s at 100 Hz less the 19 let through).
    assert_eq!((f.frozen_runs, f.repeated), (1, 181), "{f:?}");
    assert!(!r.metrics.crashed, "{:?}", r.metrics.crash);
    assert_eq!(r.mission.phase, MissionPhase::Done);
    let during: Vec<_> = r
        .timeline
        .iter()
        .filter_map(|c| {
            c.mission_t_s
                .filter(|t| (10.0..12.5).contains(t))
                .map(|t| (t, c.failsafe))
        })
        .collect();
    // Measured: Hold at 10.394 s (0.2 s after the last fresh pose, `stale_after_s` 0.2 s after the
    // last setpoint), LevelDescend at 10.694 s, Nominal at 12.014 s.
    let states: Vec<_> = during.iter().map(|(_, f)| *f).collect();
    assert_eq!(
        states,
        [
            FailsafeState::Hold,
            FailsafeState::LevelDescend,
            FailsafeState::Nominal
        ],
        "setpoints withheld: the vehicle's own failsafe flies the freeze ({during:?})"
    );
    assert!((10.38..10.41).contains(&during[0].0), "{during:?}");
    assert_eq!(
        r.timeline.last().map(|c| (c.arm, c.failsafe)),
        Some((ArmState::Disarmed, FailsafeState::Nominal))
    );
    // Measured: worst tilt 0.106 rad over the freeze and the recapture, worst error 0.229 m (the
    // level-descend drop), back within 5 mm 4 s later.
    let tilt = max_tilt(&r, 10.0, 16.0);
    assert!(tilt < 0.12, "tilt {tilt}");
    let worst = worst_error(&r, 10.0, 16.0);
    assert!(worst < 0.25, "worst {worst}");
    let after = worst_error(&r, 16.0, 20.0);
    assert!(after < 0.015, "after {after}");
}

/// The same freeze in the middle of paper-18 (moving at up to 1.3 m/s): refused from the first
/// repeat by the motion test. Issue 10 measured θd 54°, a rotor at 0 % and 28.7° of tilt on
/// release; the vehicle now levels during the freeze and the ground flies it back.
#[test]
fn a_mocap_stream_frozen_while_moving_is_refused_from_the_first_repeat() {
    let r = mocap_frozen("paper-18", Profile::LAB, window(30.0, 2.0));
    let f = r.mission.pose_filter;
    assert_eq!(f.repeated, 200, "{f:?}");
    assert!(!r.metrics.crashed, "{:?}", r.metrics.crash);
    assert_eq!(r.mission.phase, MissionPhase::Done);
    // Measured over 30–40 s: worst tilt 0.432 rad (0.364 without the fault), worst θd, φd
    // 0.512 rad (0.375), no rotor at 0 % or 100 % (PWM 24.9–73.8 %), 1.82 m off the reference
    // (the level-descend while the reference moves on; 1.64 m with `stale_after_s` = 0.1 s).
    let tilt = max_tilt(&r, 30.0, 40.0);
    let cmd = r
        .samples
        .iter()
        .filter(|s| (30.0..40.0).contains(&s.t))
        .map(|s| s.theta_d.abs().max(s.phi_d.abs()))
        .fold(0.0, f64::max);
    assert!(tilt < 0.45 && cmd < 0.53, "tilt {tilt} command {cmd}");
    assert_eq!(
        (r.metrics.saturated_low_s, r.metrics.saturated_high_s),
        (0.0, 0.0)
    );
    assert!(
        r.metrics.max_excursion_m < 1.9,
        "{}",
        r.metrics.max_excursion_m
    );
}

/// Gyro spikes of 20 rad/s: two samples are refused by the onboard guard (a step > 5 rad/s) and
/// the flight does not see them; a 10 ms glitch is believed after three samples (a collision is
/// real), a 0.14 rad attitude error the vehicle rides out. (A 30 ms one, 0.54 rad, is not: see
/// docs/failsafe.md.)
#[test]
fn gyro_spikes_are_refused_and_a_10_ms_glitch_is_survived() {
    let spikes = |d: f64| {
        fly(
            "paper-18",
            FaultPlan {
                imu_spikes: vec![window(30.0, d)],
                ..FaultPlan::default()
            },
        )
    };
    let base = fly("paper-18", FaultPlan::default());
    let short = spikes(0.002);
    let (t0, e0) = (max_tilt(&base, 30.0, 32.0), worst_error(&base, 30.0, 32.0));
    let (t1, e1) = (
        max_tilt(&short, 30.0, 32.0),
        worst_error(&short, 30.0, 32.0),
    );
    assert!(
        (t1 - t0).abs() < 1e-3 && (e1 - e0).abs() < 1e-3,
        "tilt {t1} ({t0}) error {e1} ({e0})"
    );
    let long = spikes(0.01);
    assert!(!long.metrics.crashed, "{:?}", long.metrics.crash);
    assert_eq!(long.mission.phase, MissionPhase::Done);
    // Measured: 7 believed samples; worst tilt 0.509 rad, 0.272 m off the reference.
    let e2 = worst_error(&long, 30.0, 32.0);
    assert!(
        (0.2..0.3).contains(&e2),
        "the glitch is a real disturbance: {e2} vs {e1}"
    );
}
