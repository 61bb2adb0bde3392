//! Loss bursts (issue 8, item 6): paper-15 from `lab` with 10 % mean uplink and downlink loss in
//! Gilbert–Elliott bursts, seeds 1–5, flown in the lockstep (deterministic; about half a second
//! per flight in a release build). The row of the envelope table in docs/simulator.md:
//!
//! ```text
//! sim-link sweep --scenario paper-15 --profile lab --seeds 1..=5 \
//!     --set link.loss.mean=0.1 --grid link.loss.burst_len=2,4,8,16,32
//! ```
//!
//! The vehicle rides a burst through on the extrapolated setpoint for `stale_after_s` = 0.2 s
//! before the Hold stage levels it. With 0.1 s (before) it levelled mid-burst while the trajectory
//! still needed its tilt, and the velocity error built up by the return became the excursion.
//! Bounds sit close to the measured values (in the comments) so that a regression fails.

use ground::scenario::Scenario;
use sim_link::knobs;
use sim_link::lockstep::{FlightConfig, fly_paper};
use sim_link::metrics::Metrics;

/// One paper-15 flight from `lab` with 10 % mean loss in bursts of `burst_len` frames.
fn fly(burst_len: u32, seed: u64) -> Metrics {
    let sets = [
        "link.loss.mean=0.1".to_string(),
        format!("link.loss.burst_len={burst_len}"),
    ];
    let profile = knobs::resolve("lab", &sets).expect("valid knobs");
    let scenario = Scenario::load("paper-15").expect("built-in scenario");
    fly_paper(&FlightConfig::paper(scenario, profile, seed, false)).metrics
}

/// (worst AME ξ [m], number crashed) over seeds 1–5.
fn seeds_1_to_5(burst_len: u32) -> (f64, usize) {
    let flights: Vec<Metrics> = (1..=5).map(|seed| fly(burst_len, seed)).collect();
    for m in &flights {
        assert!((m.sim_s - 100.0).abs() < 1e-9, "flew the whole mission");
        assert!(m.link.frames_lost > 400, "10 % of ~5250 frames lost");
    }
    let worst = flights.iter().map(|m| m.ame_xi_m).fold(0.0, f64::max);
    (worst, flights.iter().filter(|m| m.crashed).count())
}

#[test]
fn bursts_of_2_frames_stay_within_5_cm() {
    // Measured worst AME ξ 48.7 mm (102.6 mm with stale_after_s = 0.1 s).
    let (worst, crashed) = seeds_1_to_5(2);
    assert_eq!(crashed, 0);
    assert!(worst < 0.052, "worst AME ξ {worst} m");
}

#[test]
fn bursts_of_4_frames_do_not_crash() {
    // Measured 0/5 crashed, worst AME ξ 667 mm (seed 1); with stale_after_s = 0.1 s seed 4
    // crashed and seed 1 reached 1189 mm.
    let (worst, crashed) = seeds_1_to_5(4);
    assert_eq!(crashed, 0);
    assert!(worst < 0.70, "worst AME ξ {worst} m");
}
