//! The θd noise at hover in `lab` (issue 8 item 4's target: ≤ 3 mrad RMS, met since the pose
//! filter adapts its input PSD: 2.84; docs/paper-to-code.md, "The adapted PSD"). Pinned at today's
//! figure so that a change to the pose filter, the outer law or the delay compensation that moves
//! it, either way, is seen and the docs' figure re-measured with
//! `cargo run --release -p sim-link --example law_study -- adapt`.

use ground::scenario::Scenario;
use sim_link::lockstep::{FlightConfig, fly_paper};

/// RMS about the mean of θd [rad] over t > 5 s (after the climb to the hover point), seed 1.
fn hover_theta_d_rms(profile: &str) -> f64 {
    let profile = sim_link::knobs::resolve(profile, &[]).expect("built-in profile");
    let scenario = Scenario::load("hover").expect("built-in scenario");
    let r = fly_paper(&FlightConfig::paper(scenario, profile, 1, true));
    assert!(!r.metrics.crashed);
    let tail: Vec<f64> = r
        .samples
        .iter()
        .filter(|s| s.t > 5.0)
        .map(|s| s.theta_d)
        .collect();
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    (tail.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / tail.len() as f64).sqrt()
}

#[test]
fn lab_hover_theta_d_noise_is_the_pose_filters_velocity_noise() {
    // Measured 2.84 mrad (the input PSD adapted, `filter.adapt_tau_s` 0.1 s); 6.90 with it fixed
    // at 1 (6.86 before the trajectory preview), 12.45 before the known acceleration input
    // (pos_jerk_psd 10), 12.75 before the delay compensation. The target is 3.
    let rms = hover_theta_d_rms("lab");
    assert!((rms - 2.84e-3).abs() < 0.1e-3, "θd RMS {rms} rad");
    assert!(rms <= 3e-3, "θd RMS {rms} rad: issue 8's target is 3 mrad");
}
