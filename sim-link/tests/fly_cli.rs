//! `sim-link fly` as a user runs it: stdout contract and bad-input handling.

use std::process::Command;

fn sim_link() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sim-link"))
}

#[test]
fn json_prints_exactly_one_object_and_out_dir_gets_the_report() {
    let dir = std::env::temp_dir().join(format!("sim-link-fly-cli-{}", std::process::id()));
    let out = sim_link()
        .args([
            "fly",
            "--scenario",
            "hover",
            "--profile",
            "lab",
            "--seed",
            "9",
            "--json",
            "--out",
        ])
        .arg(&dir)
        .output()
        .expect("binary runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).expect("utf-8");
    assert_eq!(stdout.lines().count(), 1, "one line: {stdout}");
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("one JSON object");
    assert_eq!(v["scenario"], "hover");
    assert_eq!(v["profile"], "lab");
    assert_eq!(v["seed"], 9);
    assert_eq!(v["crashed"], false);
    for key in [
        "mae_xi_m",
        "ame_xi_m",
        "mae_psi_rad",
        "max_abs_theta_d_rad",
        "sim_s",
        "wall_s",
    ] {
        assert!(v[key].is_number(), "{key} in {stdout}");
    }
    assert!(
        v["pwm_pct"]["mean"]
            .as_f64()
            .is_some_and(|p| (p - 50.0).abs() < 5.0)
    );
    assert!(v["link"]["frames_sent"].as_u64().is_some_and(|n| n > 1000));
    for f in [
        "samples.csv",
        "metrics.json",
        "trajectory.png",
        "states.png",
        "errors.png",
        "angles.png",
        "pwm.png",
    ] {
        assert!(dir.join(f).is_file(), "{f} written");
    }
    let csv = std::fs::read_to_string(dir.join("samples.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 1 + 3001, "header + 100 Hz for 30 s");
    std::fs::remove_dir_all(&dir).ok();
}

fn assert_fails_cleanly(args: &[&str], needle: &str) {
    let out = sim_link().args(args).output().expect("binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} should fail");
    assert!(out.stdout.is_empty(), "nothing on stdout for {args:?}");
    assert!(
        stderr.contains(needle),
        "{args:?}: stderr {stderr:?} lacks {needle:?}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn bad_input_is_a_clear_error_not_a_panic() {
    assert_fails_cleanly(
        &["fly", "--scenario", "paper-99", "--json"],
        "unknown scenario 'paper-99'",
    );
    assert_fails_cleanly(
        &["fly", "--profile", "windy", "--json"],
        "unknown profile \"windy\"",
    );
    assert_fails_cleanly(
        &[
            "fly",
            "--scenario",
            "hover",
            "--out",
            "/proc/no-such-dir",
            "--json",
        ],
        "output directory",
    );
    let bad = std::env::temp_dir().join(format!("sim-link-bad-{}.toml", std::process::id()));
    std::fs::write(&bad, "name = \"x\"\nduration_s = -1\n").expect("temp file");
    let bad_s = bad.to_string_lossy().to_string();
    assert_fails_cleanly(&["fly", "--scenario", &bad_s, "--json"], "scenario");
    std::fs::remove_file(&bad).ok();
}

#[test]
fn vehicle_file_changes_the_flown_vehicle_and_bad_files_are_refused() {
    let tmp = std::env::temp_dir();
    let pid = std::process::id();
    // 20 % heavier than the paper's vehicle: it still hovers, on visibly more throttle.
    let heavy = tmp.join(format!("sim-link-heavy-{pid}.toml"));
    std::fs::write(&heavy, "mass_kg = 0.74\n").expect("temp file");
    let fly = |extra: &[&str]| {
        let out = sim_link()
            .args(["fly", "--scenario", "hover", "--json"])
            .args(extra)
            .output()
            .expect("binary runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice::<serde_json::Value>(&out.stdout).expect("one JSON object")
    };
    let paper = fly(&[]);
    let heavy_s = heavy.to_string_lossy().to_string();
    let heavier = fly(&["--vehicle", &heavy_s]);
    assert_eq!(heavier["crashed"], false, "{heavier}");
    assert!(
        heavier["mae_xi_m"].as_f64().expect("mae") < 0.005,
        "{heavier}"
    );
    let mean = |v: &serde_json::Value| v["pwm_pct"]["mean"].as_f64().expect("pwm mean");
    // f = f_max d²: 1.2× the weight needs √1.2 ≈ 1.095× the duty.
    let ratio = mean(&heavier) / mean(&paper);
    assert!((1.07..1.12).contains(&ratio), "duty ratio {ratio}");

    let bad = tmp.join(format!("sim-link-bad-vehicle-{pid}.toml"));
    std::fs::write(&bad, "mass_kg = -1\n").expect("temp file");
    let bad_s = bad.to_string_lossy().to_string();
    assert_fails_cleanly(&["fly", "--vehicle", &bad_s, "--json"], "mass_kg");
    assert_fails_cleanly(
        &["fly", "--vehicle", "/no/such/vehicle.toml", "--json"],
        "cannot read vehicle file",
    );
    std::fs::remove_file(&heavy).ok();
    std::fs::remove_file(&bad).ok();
}
