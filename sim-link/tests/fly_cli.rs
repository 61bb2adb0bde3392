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

/// Runs `sim-link ARGS` expecting success; stdout.
fn run_ok(args: &[&str]) -> String {
    let out = sim_link().args(args).output().expect("binary runs");
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

/// The metrics of `fly ARGS --json` without the wall-clock time.
fn fly_json(args: &[&str]) -> serde_json::Value {
    let mut all = vec!["fly", "--json"];
    all.extend_from_slice(args);
    let mut v: serde_json::Value = serde_json::from_str(&run_ok(&all)).expect("one JSON object");
    v.as_object_mut().expect("object").remove("wall_s");
    v
}

/// Exit status and stderr of a run that must fail on one line, without a panic.
fn fails(args: &[&str]) -> (i32, String) {
    let out = sim_link().args(args).output().expect("binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success(), "{args:?} should fail");
    assert!(out.stdout.is_empty(), "nothing on stdout for {args:?}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    (out.status.code().expect("exit code"), stderr)
}

#[test]
fn a_profile_is_data_on_the_command_line() {
    let tmp = std::env::temp_dir().join(format!("sim-link-knobs-cli-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).expect("tmp");
    // --print-profile writes a file that flies exactly like the named profile.
    let lab = run_ok(&["fly", "--profile", "lab", "--print-profile"]);
    let file = tmp.join("lab.toml");
    std::fs::write(&file, &lab).expect("write");
    let file_s = file.to_string_lossy().to_string();
    assert_eq!(
        fly_json(&["--scenario", "hover", "--profile", "lab"]),
        fly_json(&["--scenario", "hover", "--profile", &file_s])
    );
    // --set shows in the resolved profile and changes the flight.
    let shown = run_ok(&[
        "fly",
        "--profile",
        &file_s,
        "--set",
        "mocap.latency_s=0.04",
        "--print-profile",
    ]);
    assert!(shown.contains("latency_s = 0.04\n"), "{shown}");
    let late = fly_json(&[
        "--scenario",
        "hover",
        "--profile",
        "lab",
        "--set",
        "mocap.latency_s=0.04",
    ]);
    assert_eq!(late["profile"], "lab");
    assert_ne!(
        late["mae_xi_m"],
        fly_json(&["--scenario", "hover", "--profile", "lab"])["mae_xi_m"]
    );
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn bad_knobs_are_one_line_errors_naming_the_key() {
    for (set, needle) in [
        ("mocap.latncy_s=0.04", "`mocap.latncy_s`"),
        ("link.baud=fast", "link.baud=fast"),
        ("mocap.latency_s=-0.01", "mocap.latency_s = -0.01 must be"),
        ("link.loss.loss_bad=1.5", "link.loss.loss_bad"),
        ("link.baud=0", "link.baud = 0"),
        ("motors.thrust_scale=[1,1]", "motors.thrust_scale"),
        ("mocap.latency_s", "KEY=VALUE"),
    ] {
        for cmd in ["fly", "serve"] {
            let (code, stderr) = fails(&[cmd, "--set", set, "--out", "/tmp/sim-link-never"]);
            assert_eq!(code, 1, "{cmd} --set {set}: {stderr}");
            assert_eq!(stderr.lines().count(), 1, "{stderr}");
            assert!(
                stderr.contains(needle),
                "{cmd} --set {set}: {stderr:?} lacks {needle:?}"
            );
        }
    }
    let (code, stderr) = fails(&["fly", "--set"]);
    assert_eq!(code, 2, "{stderr}");
    let (code, stderr) = fails(&["fly", "--profile", "/no/such/profile.toml"]);
    assert_eq!(code, 1);
    assert!(stderr.contains("/no/such/profile.toml"), "{stderr}");
}

#[test]
fn the_plant_file_differs_from_the_model_and_motor_lag_is_never_silently_overridden() {
    let tmp = std::env::temp_dir();
    let pid = std::process::id();
    let heavy = tmp.join(format!("sim-link-plant-heavy-{pid}.toml"));
    std::fs::write(&heavy, "mass_kg = 0.74\n").expect("temp file");
    let heavy_s = heavy.to_string_lossy().to_string();
    let nominal = fly_json(&["--scenario", "hover"]);
    let plant = fly_json(&["--scenario", "hover", "--plant", &heavy_s]);
    let both = fly_json(&["--scenario", "hover", "--vehicle", &heavy_s]);
    let mean = |v: &serde_json::Value| v["pwm_pct"]["mean"].as_f64().expect("pwm mean");
    // The same heavier airframe: the same hover duty, whether the software knows it or not …
    let ratio = mean(&plant) / mean(&nominal);
    assert!((1.07..1.12).contains(&ratio), "duty ratio {ratio}");
    assert!((mean(&plant) / mean(&both) - 1.0).abs() < 0.01);
    // … but only the flight whose software believes the nominal mass has to learn it.
    let ame = |v: &serde_json::Value| v["ame_xi_m"].as_f64().expect("ame");
    assert!(
        ame(&plant) > 2.0 * ame(&both),
        "{} vs {}",
        ame(&plant),
        ame(&both)
    );

    let lag = tmp.join(format!("sim-link-lag-{pid}.toml"));
    std::fs::write(&lag, "motor_time_constant_s = 0.05\n").expect("temp file");
    let lag_s = lag.to_string_lossy().to_string();
    for flag in ["--vehicle", "--plant"] {
        let (code, stderr) = fails(&["fly", "--profile", "lab", flag, &lag_s]);
        assert_eq!(code, 1);
        assert!(
            stderr.contains("motor_time_constant_s = 0.05")
                && stderr.contains("--set motor_lag_s=0.05"),
            "{stderr}"
        );
    }
    // Agreeing with the profile is fine, and so is saying it with --set.
    run_ok(&[
        "fly",
        "--scenario",
        "hover",
        "--profile",
        "lab",
        "--set",
        "motor_lag_s=0.05",
        "--vehicle",
        &lag_s,
        "--json",
    ]);
    std::fs::remove_file(&heavy).ok();
    std::fs::remove_file(&lag).ok();
}
