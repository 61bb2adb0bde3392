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

/// Today's figures of one flight (seed 1): the lockstep is deterministic, so these are regression
/// bounds, not only acceptance bounds. Each is held to within [`REL`] of its value, so a change that
/// moves a figure (better or worse) has to update this table on purpose, and a 20× regression on a
/// 0.1 mm MAE fails instead of hiding under a 3 mm bound.
struct Expected {
    /// MAE ξ [m].
    mae_xi_m: f64,
    /// AME ξ [m].
    ame_xi_m: f64,
    /// MAE ψ [rad].
    mae_psi_rad: f64,
    /// PWM min and max while airborne [%].
    pwm_pct: (f64, f64),
}

/// Relative band around each expected figure (the values move by 1e-12 with float reordering, by
/// percent with any change to the law, the estimator, the link or the sensors).
const REL: f64 = 0.02;
/// Band around the PWM extremes [percentage points].
const PWM_BAND: f64 = 0.25;

fn assert_flight(m: &Metrics, e: &Expected) {
    let ctx = serde_json::to_string(m).unwrap_or_default();
    assert!(!m.crashed, "crashed: {ctx}");
    assert_figures(m, e);
}

/// [`assert_flight`] without the crash verdict: the figures of a flight that may have crashed
/// without stopping the run (an excursion or a floor contact, see `sim_link::metrics`).
fn assert_figures(m: &Metrics, e: &Expected) {
    let ctx = serde_json::to_string(m).unwrap_or_default();
    assert!(
        (m.sim_s - 100.0).abs() < 1e-9,
        "flew the whole mission: {ctx}"
    );
    for (name, got, want) in [
        ("MAE xi", m.mae_xi_m, e.mae_xi_m),
        ("AME xi", m.ame_xi_m, e.ame_xi_m),
        ("MAE psi", m.mae_psi_rad, e.mae_psi_rad),
    ] {
        assert!(
            (got / want - 1.0).abs() <= REL,
            "{name} {got} is not within {REL} of {want}: {ctx}"
        );
    }
    assert!(
        (m.pwm_pct.min - e.pwm_pct.0).abs() <= PWM_BAND
            && (m.pwm_pct.max - e.pwm_pct.1).abs() <= PWM_BAND,
        "PWM {:?} is not {:?} ± {PWM_BAND}: {ctx}",
        m.pwm_pct,
        e.pwm_pct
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
    assert_flight(
        &m,
        &Expected {
            // 0.098 09 mm, AME 0.6458 mm before the known
            // acceleration input (docs/latency.md).
            mae_xi_m: 0.094_89e-3,
            ame_xi_m: 0.618_6e-3,
            mae_psi_rad: 3.178_0e-3,
            pwm_pct: (49.02, 54.16),
        },
    );
    assert_eq!(m.link.frames_lost, 0);
}

#[test]
fn ideal_paper_18_and_beta_converges() {
    let m = fly("paper-18", Profile::IDEAL, 1);
    assert_flight(
        &m,
        &Expected {
            mae_xi_m: 1.367_5e-3,
            ame_xi_m: 23.462e-3,
            mae_psi_rad: 3.928_7e-3,
            pwm_pct: (41.45, 56.18),
        },
    );
    assert_beta_converged(&m, 0.05);
}

/// `lab` flies the complementary estimator on the raw IMU (τ = 10 s in flight, 0.5 s on the
/// ground), not the exact attitude.
#[test]
fn lab_paper_15() {
    let m = fly("paper-15", Profile::LAB, 1);
    assert_flight(
        &m,
        &Expected {
            // 2.908 mm, AME 11.77 mm, MAE ψ 4.126 mrad, PWM 34.20–67.40 % before the known
            // acceleration input (docs/latency.md). Then 2.336 mm, 11.45 mm, 4.152 mrad,
            // 40.64–61.95 % before the trajectory preview's upload: its 11 chunks before the arm
            // move which of the 1 % of frames the link loses (no gap reaches the preview here).
            mae_xi_m: 2.326_1e-3,
            ame_xi_m: 10.256e-3,
            mae_psi_rad: 4.160_6e-3,
            // PWM max 62.00 % with the pose filter's input PSD fixed (before its adaptation,
            // docs/paper-to-code.md "The adapted PSD"; MAE +0.07 %, the rest unchanged).
            pwm_pct: (41.14, 62.74),
        },
    );
    assert!(m.link.frames_dropped > 0, "the lab link loses frames");
}

#[test]
fn lab_paper_18() {
    let m = fly("paper-18", Profile::LAB, 1);
    assert_flight(
        &m,
        &Expected {
            // 3.634 mm, AME 24.65 mm, MAE ψ 4.504 mrad, PWM 34.19–61.49 % before the known
            // acceleration input (docs/latency.md).
            mae_xi_m: 2.625_8e-3,
            ame_xi_m: 23.250e-3,
            mae_psi_rad: 4.639_9e-3,
            // PWM min 37.01 % with the input PSD fixed (before its adaptation; MAE −0.1 %).
            pwm_pct: (36.14, 59.32),
        },
    );
}

/// `harsh` is not good enough yet over seeds 1–20 (the envelope issue's work); seed 1 is held here
/// so that it is known, and so that it can only change on purpose. Since the air law's rate
/// correction is bounded (A51 = 6 rad/s, `AirGains::flight`) loss bursts no longer turn into
/// metre-scale excursions (paper-15 seed 1: AME 0.38 → 0.25 m; docs/paper-to-code.md); since the
/// ground compensates the measured uplink delay (21.7 ms at 9600 baud, docs/latency.md) and the
/// vehicle holds for `stale_after_s` = 0.2 s ("Loss bursts" in docs/simulator.md): paper-15 MAE
/// 5.78 mm, AME 100 mm; paper-18 4.82 mm, 28.7 mm (each change alone: 5.95 / 150 and 4.98 / 81.4
/// with the compensation, 9.62 / 194 and 7.10 / 59.0 with the longer hold).
#[test]
fn harsh_paper_15_and_18_as_they_are_today() {
    let m = fly("paper-15", Profile::HARSH, 1);
    assert_flight(
        &m,
        &Expected {
            // 5.865 mm, AME 100.1 mm, MAE ψ 9.395 mrad, PWM min 20.60 % before the ground's τ̃ψ
            // bound and the vehicle's yaw trim in bursts (docs/simulator.md, "Loss bursts"):
            // MAE ψ −8 %, PWM min +1.3 pp, the rest within 1 %.
            // Then 5.864 mm, 100.9 mm, 8.643 mrad, 21.93–70.26 % before the known
            // acceleration input (docs/latency.md), which alone gave 4.257 mm, 51.9 mm, 8.005 mrad,
            // 21.39–66.72 %. With the plant's exact rotor lag at 1 kHz on top (alone < 0.6 % on
            // every figure) this flight's one excursion after a burst lands differently: AME
            // 51.9 → 94.0 mm, MAE +4 %; seeds 1–20 worst AME in docs/simulator.md.
            // Then 4.438 mm, 94.0 mm, 7.961 mrad, 23.06–69.09 % before the vehicle flew the
            // uploaded trajectory preview through the bursts (docs/simulator.md, "Trajectory
            // preview"): AME −81 %, MAE −24 %, PWM min +14 pp.
            mae_xi_m: 3.390_1e-3,
            ame_xi_m: 0.017_44,
            mae_psi_rad: 7.651_6e-3,
            // PWM 37.29–64.20 % with the input PSD fixed (before its adaptation; MAE +0.8 %).
            pwm_pct: (36.50, 65.53),
        },
    );
    let m = fly("paper-18", Profile::HARSH, 1);
    assert_flight(
        &m,
        &Expected {
            // 4.822 mm, AME 28.74 mm, MAE ψ 9.237 mrad, PWM min 11.41 % before the onboard
            // thrust-ratio estimator (+4.5 %, +3.1 %, +0.8 %, +1.1 pp; the ideal and lab pins stay
            // within 0.5 %). Then 5.040 mm, 29.63 mm, 9.315 mrad, 12.52 % before the τ̃ψ bound and
            // the yaw trim: MAE ψ −9 %, PWM min −3.7 pp (a return from a burst), the rest < 1 %.
            // Then 5.047 mm, 29.80 mm, 8.484 mrad, 8.84–66.77 % before the known
            // acceleration input (docs/latency.md) (AME
            // +21 %: one excursion after a burst; seeds 1–20 worst AME 233 → 214 mm).
            // Then 3.696 mm, 36.02 mm, 7.930 mrad, 27.51–67.13 % before the trajectory preview
            // (AME −23 %, MAE −4 %, MAE ψ +2.3 %).
            mae_xi_m: 3.591_8e-3,
            ame_xi_m: 0.027_66,
            mae_psi_rad: 8.125_1e-3,
            pwm_pct: (27.19, 66.01),
        },
    );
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

fn lab_with(set: &str) -> Metrics {
    let profile = sim_link::knobs::resolve("lab", &[set.to_string()]).expect("knob");
    fly("paper-15", profile, 1)
}

/// Holds each `(knob, MAE ξ [m], AME ξ [m])` flight of paper-15 `lab` seed 1: no crash, both
/// figures within [`REL`].
fn assert_envelope_points(points: &[(&str, f64, f64)]) {
    for &(set, mae_xi_m, ame_xi_m) in points {
        let m = lab_with(set);
        let ctx = serde_json::to_string(&m).unwrap_or_default();
        assert!(!m.crashed, "{set} crashed: {ctx}");
        for (name, got, want) in [
            ("MAE xi", m.mae_xi_m, mae_xi_m),
            ("AME xi", m.ame_xi_m, ame_xi_m),
        ] {
            assert!(
                (got / want - 1.0).abs() <= REL,
                "{set}: {name} {got} is not within {REL} of {want}"
            );
        }
    }
}

/// Points of the envelope (issue 8) that crashed with the paper's unbounded A51 and fly since it is
/// bounded (`AirGains::flight`), seed 1 of paper-15 from `lab`, one knob each: a plant 30 % lighter
/// than the software believes (crashed 5/5 seeds before; AME ξ 0.168 m with the bounded
/// correction alone, 0.120 m since the onboard thrust ratio, MAE ξ 29.1 → 3.87 mm), and a 100 ms
/// uplink latency (crashed 1/5, AME ξ 0.60 m median; 0.345 m with the bounded correction, 0.036 m
/// since the ground compensates the measured delay). Held to their measured figures like the rows
/// above.
#[test]
fn envelope_points_held_by_the_bounded_rate_correction() {
    assert_envelope_points(&[
        // 3.870 mm / 0.1199 m and 8.349 mm / 0.0358 m before the known input (docs/latency.md).
        ("plant.mass_scale=0.7", 3.424_9e-3, 0.119_65),
        ("link.latency_s=0.1", 5.461_5e-3, 0.025_00),
    ]);
}

/// The envelope's mass row (issue 8, ×0.6 to ×1.6) as the onboard thrust-ratio estimator flies it
/// (`onboard::thrust_ratio`), paper-15 `lab` seed 1. Before it: ×0.6 MAE ξ 38.7 mm, AME ξ 0.236 m;
/// ×1.3 30.0 mm, 0.152 m; ×1.6 55.9 mm, 0.265 m and a crash (0.5 s on the floor while the
/// reference climbed; the floor's bound now lifts it, and the ground's take-off gate holds the
/// reference 0.237 s until it has: 3.308 mm, 0.0511 m without the gate). What is left of ×0.6's
/// AME is the take-off: a light plant hops at arm (the thrust is the model's weight).
#[test]
fn envelope_mass_points_held_by_the_thrust_ratio() {
    assert_envelope_points(&[
        // Before the known input (docs/latency.md): 4.924 mm / 0.1848 m, 3.125 mm / 0.0380 m,
        // 3.093 mm / 0.0404 m. Then 4.613 / 0.1820, 2.571 / 0.0391, 2.663 / 0.0404 before the
        // preview's upload moved the link's loss realisation (no gap reaches the preview).
        ("plant.mass_scale=0.6", 4.646_3e-3, 0.178_96),
        ("plant.mass_scale=1.3", 2.634_4e-3, 0.039_20),
        ("plant.mass_scale=1.6", 2.588_8e-3, 0.040_38),
    ]);
}

/// The envelope's motor-lag row past its edge, as the onboard motor-lag compensation flies it
/// (`onboard::motor_lag`), paper-15 `lab` seed 1. Before it: 85 ms flew at MAE ξ 17.6 mm, AME ξ
/// 0.196 m (2/5 seeds crashed); 90 ms crashed (AME ξ 0.672 m), 120 ms crashed (0.617 m).
#[test]
fn envelope_motor_lag_points_held_by_the_compensation() {
    assert_envelope_points(&[
        // Before the known input (docs/latency.md): 5.139 mm / 15.3 mm, 5.457 / 17.1, 7.439 /
        // 34.4: past 80 ms it costs AME (and at 120 ms MAE), not yet understood. Then 4.921 /
        // 21.17, 5.280 / 25.28, 8.767 / 51.85 before the preview's upload moved the link's loss
        // realisation.
        ("motor_lag_s=0.085", 4.945_8e-3, 0.020_75),
        ("motor_lag_s=0.09", 5.304_7e-3, 0.024_60),
        ("motor_lag_s=0.12", 8.748_2e-3, 0.048_66),
    ]);
}
