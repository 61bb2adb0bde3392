//! A user writes a five-waypoint file and flies it through the real daemons with one command:
//! `sim-link demo --scenario ground/scenarios/waypoints-five.toml`. The ground daemon plans it, checks
//! it before arming (its log says what the plan asks for), flies it and lands; the tracking is close
//! to the lockstep's (sim-link/tests/planner.rs: MAE ξ 1.68 mm under `lab`). A plan beyond the law's
//! tilt limit is refused by both binaries with exit 2 before anything starts.

use std::time::Duration;

use e2e_tests::{binaries, flight_lock, out_dir, read_json, run_demo, run_to_end, workspace_root};

#[test]
fn a_five_waypoint_file_flies_through_the_real_daemons_with_one_command() {
    let _lock = flight_lock();
    let out = out_dir("planner-demo");
    let example = workspace_root().join("ground/scenarios/waypoints-five.toml");
    let (status, output) = run_demo(
        &out,
        &[
            "--scenario",
            &example.display().to_string(),
            "--profile",
            "lab",
        ],
    );
    assert!(status.success(), "demo failed: {output}");
    let ground = std::fs::read_to_string(out.join("ground.log")).expect("ground log");
    assert!(
        ground.contains("plan waypoints-five: 5 waypoints, 4 legs") && ground.contains("headroom"),
        "{ground}"
    );
    let m = read_json(&out.join("metrics.json"));
    let num = |k: &str| m[k].as_f64().unwrap_or_else(|| panic!("{k} in {m}"));
    assert_eq!(m["crashed"], serde_json::Value::Bool(false), "{m}");
    // The whole plan was flown (18.27 s of mission) and tracked: 1.63 mm measured in a demo run,
    // 1.68 mm in the lockstep; the real-time runner adds scheduling jitter, hence the margin.
    assert!(num("sim_s") >= 18.2, "{m}");
    assert!(num("mae_xi_m") < 2.5e-3, "MAE ξ {} m: {m}", num("mae_xi_m"));
    assert!(num("ame_xi_m") < 15e-3, "AME ξ {} m: {m}", num("ame_xi_m"));
    let demo = read_json(&out.join("demo.json"));
    assert_eq!(demo["ground_exit"], serde_json::json!(0), "{demo}");
}

#[test]
fn a_plan_beyond_the_tilt_limit_is_refused_by_the_demo_and_the_ground_with_exit_2() {
    let out = out_dir("planner-refused");
    std::fs::create_dir_all(&out).expect("out dir");
    let steep = out.join("steep.toml");
    std::fs::write(
        &steep,
        "name = \"steep\"\n[[waypoint]]\npos = [0, 0, -1]\n[[waypoint]]\npos = [0, 0, -1]\nt = 1\n\
         stop = true\n[[waypoint]]\npos = [2, 0, -1]\nt = 1.83\n",
    )
    .expect("write");
    let steep = steep.display().to_string();
    let demo_out = out.join("demo").display().to_string();
    for (bin, args) in [
        (
            "sim-link",
            vec![
                "demo",
                "--scenario",
                &steep,
                "--out",
                &demo_out,
                "--bin-dir",
                &binaries().display().to_string(),
            ],
        ),
        (
            "ground",
            vec!["--scenario", &steep, "--serial", "/dev/null", "--insecure"],
        ),
    ] {
        let (status, output) = run_to_end(&binaries().join(bin), &args, Duration::from_secs(30));
        assert_eq!(status.code(), Some(2), "{bin}: {output}");
        assert!(
            output.contains("segment 1 (waypoint 1 → 2") && output.contains("tilt limit ±60.0°"),
            "{bin}: {output}"
        );
    }
    assert!(
        !out.join("demo").join("ground.log").exists(),
        "nothing was started"
    );
}
