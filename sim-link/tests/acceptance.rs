//! The acceptance bounds, flown in-process with the lockstep runner.
//!
//! Each test flies a full 100 s mission (about 0.1–0.5 s in a release build).

use ground::scenario::Scenario;
use sim_link::lockstep::{FlightConfig, fly_paper};
use sim_link::metrics::Metrics;
use sim_link::profile::Profile;

fn fly(scenario: &str, profile: Profile, seed: u64) -> Metrics {
    let scenario = Scenario::load(scenario).expect("built-in scenario");
    fly_paper(&FlightConfig::paper(scenario, profile, seed, false)).metrics
}

fn assert_flight(m: &Metrics, mae_max_m: f64, ame_max_m: f64, pwm_range: (f64, f64)) {
    let ctx = serde_json::to_string(m).unwrap_or_default();
    assert!(!m.crashed, "crashed: {ctx}");
    assert!(
        (m.sim_s - 100.0).abs() < 1e-9,
        "flew the whole mission: {ctx}"
    );
    assert!(
        m.mae_xi_m <= mae_max_m,
        "MAE {} > {mae_max_m}: {ctx}",
        m.mae_xi_m
    );
    assert!(
        m.ame_xi_m <= ame_max_m,
        "AME {} > {ame_max_m}: {ctx}",
        m.ame_xi_m
    );
    assert!(
        m.pwm_pct.min >= pwm_range.0 && m.pwm_pct.max <= pwm_range.1,
        "PWM {:?} outside {pwm_range:?}: {ctx}",
        m.pwm_pct
    );
    // It really flew: the mean duty carries the weight (hover is 50 %).
    assert!((m.pwm_pct.mean - 50.0).abs() < 5.0, "{ctx}");
}

/// β has converged: while the perturbation is on, mean |β − δ| is a small fraction of mean |δ|.
fn assert_beta_converged(m: &Metrics, fraction: f64) {
    let errs = m.beta_error.as_array();
    let scale = m.delta_mean_abs.as_array();
    let mut checked = 0;
    for (e, d) in errs.iter().zip(scale) {
        if let (Some(e), Some(d)) = (e, d) {
            assert!(
                *e <= fraction * d,
                "mean |beta - delta| {e} vs mean |delta| {d}: {:?}",
                m.beta_error
            );
            checked += 1;
        }
    }
    assert_eq!(
        checked, 4,
        "paper-18 perturbs z, psi, x and y: {:?}",
        m.beta_error
    );
}

#[test]
fn ideal_paper_15() {
    let m = fly("paper-15", Profile::IDEAL, 1);
    assert_flight(&m, 0.003, 0.015, (35.0, 70.0));
    assert_eq!(m.link.frames_lost, 0);
}

#[test]
fn ideal_paper_18_and_beta_converges() {
    let m = fly("paper-18", Profile::IDEAL, 1);
    assert_flight(&m, 0.004, 0.030, (35.0, 70.0));
    assert_beta_converged(&m, 0.05);
}

#[test]
fn lab_paper_15() {
    let m = fly("paper-15", Profile::LAB, 1);
    assert_flight(&m, 0.008, 0.040, (5.0, 95.0));
    assert!(m.link.frames_dropped > 0, "the lab link loses frames");
}

#[test]
fn lab_paper_18() {
    let m = fly("paper-18", Profile::LAB, 1);
    assert_flight(&m, 0.008, 0.040, (5.0, 95.0));
}

#[test]
fn lockstep_is_deterministic_per_seed() {
    let a = fly("paper-18", Profile::LAB, 3);
    let b = fly("paper-18", Profile::LAB, 3);
    let c = fly("paper-18", Profile::LAB, 4);
    let strip = |m: &Metrics| Metrics {
        wall_s: 0.0,
        ..m.clone()
    };
    assert_eq!(strip(&a), strip(&b));
    assert_ne!(strip(&a), strip(&c));
}
