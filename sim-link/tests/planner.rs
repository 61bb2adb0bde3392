//! Waypoint plans in the lockstep and through `sim-link plan` / `fly`: the five-waypoint example is
//! tracked (regression figures of seed 1, as in `acceptance.rs`), the check's predicted PWM range is
//! what the flown vehicle uses, and refused plans exit 2 naming the segment and the limit.

use std::process::Command;

use ground::plan::check::FlightLimits;
use ground::scenario::Scenario;
use sim_link::lockstep::{FlightConfig, fly_paper};
use sim_link::metrics::Metrics;
use sim_link::profile::Profile;

const EXAMPLE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../ground/scenarios/waypoints-five.toml"
);

fn fly(profile: Profile) -> Metrics {
    let s = Scenario::load(EXAMPLE).expect("the example plans");
    fly_paper(&FlightConfig::paper(s, profile, 1, false)).metrics
}

/// Today's figures (seed 1) within 5 %: MAE ξ [m], AME ξ [m], MAE ψ [rad].
fn assert_close(m: &Metrics, mae: f64, ame: f64, mae_psi: f64) {
    let ctx = serde_json::to_string(m).unwrap_or_default();
    assert!(!m.crashed, "{ctx}");
    for (name, got, want) in [
        ("MAE xi", m.mae_xi_m, mae),
        ("AME xi", m.ame_xi_m, ame),
        ("MAE psi", m.mae_psi_rad, mae_psi),
    ] {
        assert!(
            (got / want - 1.0).abs() <= 0.05,
            "{name} {got} vs {want}: {ctx}"
        );
    }
}

#[test]
fn the_five_waypoint_example_is_tracked_in_the_lockstep() {
    let s = Scenario::load(EXAMPLE).expect("plans");
    assert!((s.duration_s - 18.27).abs() < 0.01, "{}", s.duration_s);
    let ideal = fly(Profile::IDEAL);
    assert_close(&ideal, 3.04e-5, 4.62e-4, 7.43e-5);
    let lab = fly(Profile::LAB);
    assert_close(&lab, 1.675e-3, 7.48e-3, 9.23e-4);
    // Before flight the check predicted the duties of exact tracking; the ideal flight uses them.
    let r = s
        .check_flight(&FlightLimits::paper())
        .expect("feasible")
        .expect("a plan");
    let (lo, hi) = (
        100.0 * r.overall.duty_min().value,
        100.0 * r.overall.duty_max.value,
    );
    assert!(
        (ideal.pwm_pct.min - lo).abs() < 0.3,
        "{} vs predicted {lo}",
        ideal.pwm_pct.min
    );
    assert!(
        (ideal.pwm_pct.max - hi).abs() < 0.3,
        "{} vs predicted {hi}",
        ideal.pwm_pct.max
    );
}

fn sim_link(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sim-link"))
        .args(args)
        .output()
        .expect("sim-link runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("sim-link-planner-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

#[test]
fn plan_prints_the_timing_and_peaks_and_draws_the_plan() {
    let out = temp_dir("plan");
    let (code, stdout, stderr) =
        sim_link(&["plan", EXAMPLE, "--out", out.to_str().expect("utf-8")]);
    assert_eq!(code, Some(0), "{stderr}");
    for needle in [
        "5 waypoints, 4 legs",
        "fixed (t)",
        "allocated",
        "peak speed",
        "headroom",
        "feasible",
    ] {
        assert!(stdout.contains(needle), "{needle}: {stdout}");
    }
    assert_eq!(
        stdout.lines().filter(|l| l.contains(" → ")).count(),
        4,
        "{stdout}"
    );
    let png = std::fs::read(out.join("plan.png")).expect("plan.png written");
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "{} bytes",
        png.len()
    );
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn refused_plans_exit_2_naming_the_segment_and_the_limit() {
    let dir = temp_dir("refused");
    // 2 m in 0.83 s: about 70° of pitch, beyond the law's ±60°. Refused at load, by every command.
    let steep = dir.join("steep.toml");
    std::fs::write(
        &steep,
        "name = \"steep\"\n[[waypoint]]\npos = [0, 0, -1]\n[[waypoint]]\npos = [0, 0, -1]\nt = 1\nstop = true\n\
         [[waypoint]]\npos = [2, 0, -1]\nt = 1.83\n",
    )
    .expect("write");
    let steep = steep.to_str().expect("utf-8");
    for args in [
        vec!["plan", steep, "--no-figure"],
        vec!["fly", "--scenario", steep],
    ] {
        let (code, stdout, stderr) = sim_link(&args);
        assert_eq!(code, Some(2), "{args:?}: {stderr}");
        assert_eq!(stdout, "", "{args:?}");
        assert!(
            stderr.contains("segment 1 (waypoint 1 → 2") && stderr.contains("tilt limit ±60.0°"),
            "{args:?}: {stderr}"
        );
    }
    // A climb the paper vehicle makes but a vehicle with a thrust-to-weight ratio of 1.5 cannot:
    // refused once the vehicle file is known.
    let climb = dir.join("climb.toml");
    std::fs::write(
        &climb,
        "name = \"climb\"\n[[waypoint]]\npos = [0, 0, -0.5]\n[[waypoint]]\npos = [0, 0, -1.5]\nt = 1.1\n",
    )
    .expect("write");
    let weak = dir.join("weak.toml");
    std::fs::write(
        &weak,
        format!("[pwm]\nmax_thrust_n = {}\n", 0.616 * 9.81 / 4.0 * 1.5),
    )
    .expect("write");
    let climb = climb.to_str().expect("utf-8");
    let (code, _, stderr) = sim_link(&["plan", climb, "--no-figure"]);
    assert_eq!(code, Some(0), "{stderr}");
    for args in [
        vec![
            "plan",
            climb,
            "--no-figure",
            "--vehicle",
            weak.to_str().expect("utf-8"),
        ],
        vec![
            "fly",
            "--scenario",
            climb,
            "--vehicle",
            weak.to_str().expect("utf-8"),
        ],
    ] {
        let (code, _, stderr) = sim_link(&args);
        assert_eq!(code, Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains("segment 0")
                && stderr.contains("collective")
                && stderr.contains("pwm.max_thrust_n"),
            "{args:?}: {stderr}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
