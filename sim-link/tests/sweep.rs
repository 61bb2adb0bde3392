//! `sim-link sweep`: the same study gives the same lines whatever the thread count, the grid is
//! the product of its axes in a fixed order, and bad input fails in one line without a panic.

use std::process::Command;

use ground::scenario::Scenario;
use sim_link::cli::sweep::{GridAxis, Sweep, summarize};
use sim_link::faults::FaultPlan;

/// A 6 s hover (the reference climbs from 5 s on), so a flight costs a few milliseconds.
fn short_hover() -> Scenario {
    let mut s = Scenario::builtin("hover").expect("built-in");
    s.duration_s = 6.0;
    s
}

fn study() -> Sweep {
    Sweep::new(
        vec![short_hover()],
        &["lab".to_owned(), "ideal".to_owned()],
        &[],
        vec!["link.latency_s=0,0.05".parse().expect("axis")],
        vec![1, 2, 3],
        FaultPlan::default(),
    )
    .expect("a valid study")
}

fn lines_with(threads: usize, sweep: &Sweep) -> Vec<String> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| sweep.run(&|_, _| {}))
        .into_iter()
        .map(|f| f.line)
        .collect()
}

#[test]
fn the_same_lines_on_one_thread_and_on_two() {
    let sweep = study();
    assert_eq!(sweep.len(), 12);
    let one = lines_with(1, &sweep);
    let two = lines_with(2, &sweep);
    assert_eq!(one, two);
    assert_eq!(one.len(), 12);
    // (point, seed) order: profile lab before ideal, latency 0 before 0.05, seeds ascending.
    let parsed: Vec<serde_json::Value> = one
        .iter()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    for (i, v) in parsed.iter().enumerate() {
        assert_eq!(v["point"], (i / 3) as u64, "{v}");
        assert_eq!(v["seed"], (i % 3 + 1) as u64, "{v}");
        assert_eq!(v["profile"], if i < 6 { "lab" } else { "ideal" }, "{v}");
        let latency = if (i / 3) % 2 == 0 { 0.0 } else { 0.05 };
        assert_eq!(v["knobs"]["link.latency_s"], latency, "{v}");
        assert!(v.get("wall_s").is_none(), "no machine-dependent field: {v}");
        assert!(v["max_excursion_m"].as_f64().is_some(), "{v}");
        assert_eq!(v["crashed"], false, "{v}");
    }
    // Distinct seeds give distinct flights in lab; ideal has no random source at all.
    assert_ne!(parsed[0]["mae_xi_m"], parsed[1]["mae_xi_m"]);
    assert_eq!(parsed[6]["mae_xi_m"], parsed[7]["mae_xi_m"]);
}

#[test]
fn the_knob_reaches_the_flight_and_the_summary_counts_every_seed() {
    let sweep = study();
    let flights = sweep.run(&|_, _| {});
    let rows = summarize(&sweep, &flights);
    assert_eq!(rows.len(), 4);
    for r in &rows {
        assert_eq!((r.n, r.crashes), (3, 0), "{r:?}");
        assert!(r.mae_xi_median_m <= r.mae_xi_worst_m);
        assert!(r.ame_xi_median_m <= r.ame_xi_worst_m);
    }
    // 50 ms of uplink latency makes the lab hover worse than none.
    assert!(
        rows[1].mae_xi_median_m > rows[0].mae_xi_median_m,
        "{rows:?}"
    );
    // The median of three is the middle flight.
    let mut maes: Vec<f64> = flights[..3].iter().map(|f| f.mae_xi_m).collect();
    maes.sort_by(f64::total_cmp);
    assert_eq!(rows[0].mae_xi_median_m, maes[1]);
    assert_eq!(rows[0].mae_xi_worst_m, maes[2]);
}

#[test]
fn a_bad_key_fails_before_any_flight() {
    let err = Sweep::new(
        vec![short_hover()],
        &["lab".to_owned()],
        &[],
        vec![GridAxis {
            key: "link.latency".to_owned(),
            values: vec!["0.1".to_owned()],
        }],
        vec![1],
        FaultPlan::default(),
    )
    .expect_err("an unknown key");
    assert!(format!("{err:#}").contains("link.latency"), "{err:#}");
}

/// Runs the binary with `args`; returns (exit code, stdout, stderr).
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

#[test]
fn bad_input_is_one_line_and_exit_code_1() {
    for (args, needle) in [
        (&["--seeds", "5..=1"][..], "empty range"),
        (&["--seeds", "x"][..], "is not a seed"),
        (&["--grid", "link.latency_s"][..], "expected KEY=V1,V2"),
        (&["--grid", "link.latency_s=0,,1"][..], "empty value"),
        (&["--grid", "no.such.key=1,2"][..], "no.such.key"),
        (&["--grid", "link.latency_s=fast"][..], "link.latency_s"),
        (&["--set", "mocap.latency_s"][..], "KEY=VALUE"),
        (&["--profile", "nope"][..], "nope"),
        (&["--scenario", "nope"][..], "nope"),
        (
            &["--out", "/proc/no-such-dir/out"][..],
            "/proc/no-such-dir/out",
        ),
    ] {
        let mut full = vec!["sweep", "--scenario", "hover", "--quiet"];
        if !args.contains(&"--seeds") {
            full.extend_from_slice(&["--seeds", "1"]);
        }
        full.extend_from_slice(args);
        let (code, stdout, stderr) = sim_link(&full);
        assert_eq!(code, Some(1), "{args:?}: {stderr}");
        assert_eq!(stdout, "", "{args:?}");
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(
            stderr.starts_with("sim-link: error: "),
            "{args:?}: {stderr}"
        );
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

#[test]
fn the_cli_writes_lines_table_and_figures() {
    let dir = std::env::temp_dir().join(format!("sim-link-sweep-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let scenario = dir.join("hover-short.toml");
    std::fs::create_dir_all(&dir).expect("temp dir");
    std::fs::write(
        &scenario,
        "name = \"hover-short\"\nduration_s = 6.0\n\n[reference.z]\ntype = \"product\"\nfactors = [\n    { type = \"const\", value = -0.3 },\n    { type = \"gate\", t1 = 1.0, t2 = 5.0, p1 = 0.95, p2 = 0.95 },\n]\n",
    )
    .expect("scenario file");
    let out = dir.join("out");
    let scenario = scenario.to_string_lossy().into_owned();
    let out_s = out.to_string_lossy().into_owned();
    let (code, stdout, stderr) = sim_link(&[
        "sweep",
        "--scenario",
        &scenario,
        "--profile",
        "ideal",
        "--seeds",
        "1..3",
        "--grid",
        "link.latency_s=0,0.02",
        "--grid",
        "motor_lag_s=0,0.02",
        "--out",
        &out_s,
        "--threads",
        "2",
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stdout.contains("| 3 | hover-short | ideal | 0.02 | 0.02 | 2 |"),
        "{stdout}"
    );
    let jsonl = std::fs::read_to_string(out.join("flights.jsonl")).expect("flights.jsonl");
    assert_eq!(jsonl.lines().count(), 8);
    for name in [
        "summary.md",
        "summary.json",
        "sweep_link_latency_s.png",
        "sweep_motor_lag_s.png",
        "stability_link_latency_s_motor_lag_s.png",
    ] {
        let len = std::fs::metadata(out.join(name))
            .map(|m| m.len())
            .unwrap_or(0);
        let least = if name.ends_with(".png") { 10_000 } else { 300 };
        assert!(len > least, "{name}: {len} bytes");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
