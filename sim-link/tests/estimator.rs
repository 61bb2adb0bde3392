//! The estimator comparison of docs/estimator.md, pinned: under the realistic IMU model
//! (`ImuProfile::REALISTIC`) Mahony beats the complementary filter open loop (tilt RMS) and
//! closed loop (MAE ξ), and holds a 20° tilt under thrust that the τ = 0.5 s
//! complementary filter lets decay. Seed 1; bounds around the measured values (stated).

use ground::scenario::Scenario;
use onboard::estimator::EstimatorConfig;
use sim_link::estimator_compare::{candidates, closed_loop, lab_realistic, open_loop};
use sim_link::profile::ImuProfile;

fn near(what: &str, got: f64, want: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: {got:.4}, expected {want} ± {tol}"
    );
}

#[test]
fn open_loop_tilt_error_and_the_held_20_degree_tilt() {
    let r = open_loop(ImuProfile::REALISTIC, 1);
    let names: Vec<&str> = r.iter().map(|(n, _)| *n).collect();
    assert_eq!(
        names,
        ["complementary τ=10 s", "complementary τ=0.5 s", "mahony"]
    );
    let deg = |x: f64| x.to_degrees();
    let (comp, fast, mahony) = (r[0].1, r[1].1, r[2].1);
    // Tilt RMS over 60 s of ±11° manoeuvres [°]: measured 1.067, 3.627, 0.497.
    near("complementary rms", deg(comp.rms_tilt_rad), 1.067, 0.01);
    near(
        "complementary τ 0.5 rms",
        deg(fast.rms_tilt_rad),
        3.627,
        0.01,
    );
    near("mahony rms", deg(mahony.rms_tilt_rad), 0.497, 0.01);
    // The 20° hold [°] at 0.5 s / 1 s: the τ = 0.5 s filter 7.78 / 2.82 (7.4 / 2.7
    // without the IMU errors), the default complementary 20.56 / 19.59 (its bias error b·τ),
    // Mahony 19.74 / 19.27 (its slow in-flight levelling, kp 0.05, at 78 % weight).
    near("τ 0.5 held 0.5 s", deg(fast.held_at_0_5_s), 7.78, 0.02);
    near("τ 0.5 held 1 s", deg(fast.held_at_1_s), 2.82, 0.02);
    near(
        "complementary held 0.5 s",
        deg(comp.held_at_0_5_s),
        20.56,
        0.02,
    );
    near("complementary held 1 s", deg(comp.held_at_1_s), 19.59, 0.02);
    near("mahony held 0.5 s", deg(mahony.held_at_0_5_s), 19.74, 0.02);
    near("mahony held 1 s", deg(mahony.held_at_1_s), 19.27, 0.02);
}

#[test]
fn closed_loop_mahony_flies_the_paper_scenarios_with_half_the_error() {
    let [(_, comp), _, (_, mahony)] = candidates();
    assert_eq!(
        mahony.kind,
        EstimatorConfig::default().kind,
        "Mahony is the default"
    );
    // MAE ξ [mm], seed 1, lab with the realistic IMU: measured complementary 4.373 / 4.264,
    // Mahony 2.658 / 2.884 (paper-15 / paper-18) since the ground's known acceleration input
    // (docs/latency.md; worse but for complementary paper-18, with the input's PSD at 10 too:
    // Mahony 2.546 / 2.926; not understood yet, docs/paper-to-code.md "Desired-angle rates");
    // 3.777 / 4.553 and 2.163 / 2.694 before it; 3.729 / 4.511 and 2.125 / 2.635 before the
    // onboard thrust-ratio estimator (its fit reads the accelerometer's scale error as thrust:
    // 4.394 and 2.777 on paper-15 until it divided by the floor's gain, `LiftOff::floor_gain`);
    // 5.487 / 5.37 and 2.68 / 3.10 before the ground compensated the uplink delay
    // (docs/latency.md).
    for (scenario, want_c, want_m) in [("paper-15", 4.373, 2.658), ("paper-18", 4.264, 2.884)] {
        let s = Scenario::load(scenario).expect("built-in scenario");
        let (mae_c, crash_c) = closed_loop(&s, lab_realistic(), comp, 1);
        let (mae_m, crash_m) = closed_loop(&s, lab_realistic(), mahony, 1);
        assert!(!crash_c && !crash_m, "{scenario}");
        near(
            &format!("{scenario} complementary MAE ξ mm"),
            mae_c * 1e3,
            want_c,
            0.05,
        );
        near(
            &format!("{scenario} mahony MAE ξ mm"),
            mae_m * 1e3,
            want_m,
            0.05,
        );
    }
}
