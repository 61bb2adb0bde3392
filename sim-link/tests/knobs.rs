//! Every knob reaches the flight: profile overrides, the plant against the model, per-rotor
//! thrust, drag and wind, sensor dropouts and bias. Lockstep, deterministic, the hover scenario
//! (30 s, a few tenths of a second each in a release build).

use ground::scenario::Scenario;
use sim_link::knobs;
use sim_link::lockstep::{FlightConfig, FlightResult, fly_paper};
use sim_link::metrics::Sample;
use sim_link::profile::Profile;

fn sets(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn profile(base: &str, list: &[&str]) -> Profile {
    knobs::resolve(base, &sets(list)).unwrap_or_else(|e| panic!("{list:?}: {e:#}"))
}

fn cfg(scenario: &str, p: Profile) -> FlightConfig {
    FlightConfig::paper(Scenario::load(scenario).expect("scenario"), p, 1, true)
}

fn fly(scenario: &str, p: Profile) -> FlightResult {
    let r = fly_paper(&cfg(scenario, p));
    assert!(!r.metrics.crashed, "{:?}", r.metrics.crash);
    r
}

/// Samples of the last `secs` seconds of the scenario window (the vehicle hovering at 0.5 m).
fn tail(r: &FlightResult, secs: f64) -> Vec<&Sample> {
    let end = r.samples.last().expect("samples").t;
    r.samples.iter().filter(|s| s.t >= end - secs).collect()
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (n, s) = v.fold((0.0, 0.0), |(n, s), x| (n + 1.0, s + x));
    s / n
}

/// Metrics as JSON without the wall-clock time, for bit-for-bit comparisons.
fn metrics_json(r: &FlightResult) -> serde_json::Value {
    let mut v = serde_json::to_value(&r.metrics).expect("metrics serialise");
    v.as_object_mut().expect("object").remove("wall_s");
    v
}

#[test]
fn mocap_latency_set_reaches_the_flight() {
    let p = profile("lab", &["mocap.latency_s=0.04"]);
    assert_eq!(p.mocap.latency_s, 0.04);
    assert_eq!(p.name, "lab");
    let base = fly("hover", Profile::LAB);
    let late = fly("hover", p);
    // 40 ms instead of 10 ms of pose age: the same seed flies a different, worse hover
    // (measured 1.250 against 1.063 mm MAE ξ).
    assert!(
        late.metrics.mae_xi_m > 1.12 * base.metrics.mae_xi_m,
        "MAE xi {} vs {}",
        late.metrics.mae_xi_m,
        base.metrics.mae_xi_m
    );
}

#[test]
fn a_profile_file_of_lab_flies_bit_identically_to_lab() {
    let dir = std::env::temp_dir().join(format!("sim-link-knobs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let path = dir.join("lab.toml");
    std::fs::write(&path, Profile::LAB.to_toml()).expect("write");
    let from_file = profile(path.to_str().expect("utf-8"), &[]);
    assert_eq!(from_file, Profile::LAB);
    let a = fly("paper-18", Profile::LAB);
    let b = fly("paper-18", from_file);
    assert_eq!(metrics_json(&a), metrics_json(&b));
    // An override to the value it already has changes nothing either.
    let c = fly(
        "paper-18",
        profile("lab", &["link.baud=57600", "motor_lag_s=0.02"]),
    );
    assert_eq!(metrics_json(&a), metrics_json(&c));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_heavier_plant_than_the_model_needs_more_throttle_while_the_software_keeps_the_nominal_mass() {
    let p = profile("ideal", &["plant.mass_scale=1.3"]);
    let c = cfg("hover", p);
    assert_eq!(c.node_config().vehicle.mass_kg, 0.616);
    assert!((c.plant_vehicle().mass_kg - 1.3 * 0.616).abs() < 1e-15);
    assert_eq!(c.plant_body().mass, c.plant_vehicle().mass_kg);
    let nominal = fly("hover", Profile::IDEAL);
    let heavy = fly("hover", p);
    let duty =
        |r: &FlightResult| mean(tail(r, 5.0).iter().map(|s| mean(s.pwm_pct.iter().copied())));
    // Thrust ∝ duty²: 1.3× the weight on √1.3 = 1.140× the duty, once β has absorbed the mismatch.
    let ratio = duty(&heavy) / duty(&nominal);
    assert!(
        (ratio / 1.3f64.sqrt() - 1.0).abs() < 0.005,
        "duty ratio {ratio}"
    );
    // The mismatch shows as tracking error the nominal flight does not have.
    assert!(heavy.metrics.ame_xi_m > 2.0 * nominal.metrics.ame_xi_m);
}

#[test]
fn plant_thrust_inertia_and_arm_scales_reach_the_plant() {
    let c = cfg(
        "hover",
        profile(
            "ideal",
            &[
                "plant.thrust_scale=0.9",
                "plant.inertia_scale=1.2",
                "plant.arm_scale=1.1",
            ],
        ),
    );
    let (nominal, plant) = (c.vehicle(), c.plant_vehicle());
    assert!((plant.pwm.max_thrust_n - 0.9 * nominal.pwm.max_thrust_n).abs() < 1e-12);
    assert!((plant.inertia_kgm2[2] - 1.2 * nominal.inertia_kgm2[2]).abs() < 1e-15);
    assert!((plant.arm_length_m - 1.1 * nominal.arm_length_m).abs() < 1e-15);
    assert_eq!(c.node_config().vehicle, nominal);
    let weak = fly("hover", c.profile);
    let base = fly("hover", Profile::IDEAL);
    let duty =
        |r: &FlightResult| mean(tail(r, 5.0).iter().map(|s| mean(s.pwm_pct.iter().copied())));
    let ratio = duty(&weak) / duty(&base);
    assert!(
        (ratio * 0.9f64.sqrt() - 1.0).abs() < 0.005,
        "duty ratio {ratio}"
    );
}

#[test]
fn a_weak_rotor_is_flown_on_more_duty_by_that_rotor() {
    let r = fly(
        "hover",
        profile("ideal", &["motors.thrust_scale=[1, 1, 0.8, 1]"]),
    );
    let t = tail(&r, 5.0);
    let d = |i: usize| mean(t.iter().map(|s| s.pwm_pct[i]));
    // Hovering level needs equal thrust from opposite rotors 1 and 3: d3 = d1 / √0.8.
    let ratio = d(2) / d(0);
    assert!(
        (ratio * 0.8f64.sqrt() - 1.0).abs() < 0.01,
        "rotor 3 / rotor 1 duty {ratio}"
    );
    assert!((d(1) / d(3) - 1.0).abs() < 0.01);
    assert!(r.metrics.ame_xi_m < 0.05, "{}", r.metrics.ame_xi_m);
}

#[test]
fn drag_in_a_wind_is_held_against_by_tilting_into_it() {
    // 0.3 N·s/m in a 2 m/s northerly wind (blowing towards +x): 0.6 N on a 6.04 N vehicle.
    let p = profile(
        "ideal",
        &[
            "plant.drag_n_s_m=[0.3, 0.3, 0.3]",
            "plant.wind_m_s=[2, 0, 0]",
        ],
    );
    let r = fly("hover", p);
    let t = tail(&r, 5.0);
    let theta = mean(t.iter().map(|s| s.theta));
    let expect = (0.6f64 / (0.616 * 9.81)).atan();
    // Nose up (θ > 0: the thrust −u R e3 has x component −u sin θ) leans against the wind.
    assert!(
        (theta - expect).abs() < 0.02 * expect,
        "θ {theta} vs {expect}"
    );
    let x_err = mean(t.iter().map(|s| (s.pos[0] - s.pos_d[0]).abs()));
    assert!(x_err < 2e-3, "held in place: {x_err} m");
    // No wind, the same drag: a level hover.
    let calm = fly(
        "hover",
        profile("ideal", &["plant.drag_n_s_m=[0.3, 0.3, 0.3]"]),
    );
    let calm_theta = mean(tail(&calm, 5.0).iter().map(|s| s.theta.abs()));
    assert!(calm_theta < 1e-3, "{calm_theta}");
}

#[test]
fn a_scenario_wind_signal_adds_to_the_profile_wind() {
    // Hover at 0.5 m with a wind table towards +y going 0 → 3 m/s between 10 and 15 s, against a
    // constant 1 m/s towards −y from the profile.
    let mut scenario = Scenario::load("hover").expect("hover");
    scenario.wind.y = ground::waveform::Signal::Table {
        points: vec![[10.0, 0.0], [15.0, 3.0]],
    };
    let p = profile(
        "ideal",
        &[
            "plant.drag_n_s_m=[0.2, 0.2, 0.2]",
            "plant.wind_m_s=[0, -1, 0]",
        ],
    );
    let r = fly_paper(&FlightConfig::paper(scenario, p, 1, true));
    assert!(!r.metrics.crashed);
    let t = tail(&r, 5.0);
    // Net 2 m/s towards +y: 0.4 N, held by rolling left (φ < 0: the thrust's y component is u sin φ).
    let phi = mean(t.iter().map(|s| s.phi));
    let expect = (0.4f64 / (0.616 * 9.81)).atan();
    assert!((phi + expect).abs() < 0.02 * expect, "φ {phi} vs −{expect}");
}

#[test]
fn mocap_dropouts_and_imu_bias_change_the_flight_without_crashing_it() {
    let base = fly("hover", Profile::LAB);
    let lossy = fly("hover", profile("lab", &["mocap.dropout_prob=0.3"]));
    assert_ne!(metrics_json(&lossy), metrics_json(&base));
    assert!(lossy.metrics.mae_xi_m < 3.0 * base.metrics.mae_xi_m);
    // A 5 mrad/s gyro bias through the complementary filter (τ = 10 s) leaves up to 50 mrad of
    // tilt error: a hover visibly worse than lab's.
    let biased = fly(
        "hover",
        profile("lab", &["imu.gyro_bias_rad_s=[0.005, 0, 0]"]),
    );
    assert!(
        biased.metrics.mae_xi_m > 1.5 * base.metrics.mae_xi_m,
        "{} vs {}",
        biased.metrics.mae_xi_m,
        base.metrics.mae_xi_m
    );
}

#[test]
fn link_knobs_reach_the_radio() {
    let bursty = fly(
        "hover",
        profile("lab", &["link.loss.mean=0.1", "link.loss.burst_len=8"]),
    );
    let l = &bursty.metrics.link;
    let lost = l.frames_lost as f64 / l.frames_sent as f64;
    assert!((0.05..0.15).contains(&lost), "lost {lost}");
    let slow = fly(
        "hover",
        profile("lab", &["link.baud=19200", "link.loss.independent=0"]),
    );
    assert_eq!(slow.metrics.link.frames_dropped, 0);
    assert_ne!(
        metrics_json(&slow),
        metrics_json(&fly("hover", Profile::LAB))
    );
}
