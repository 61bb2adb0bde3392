//! The flight logs against third-party readers (issue 11, "Foxglove and PlotJuggler"): the `mcap` reader
//! from PyPI opens the `flight.mcap` of a lockstep `fly --out` and of a demo, and a WebSocket client on
//! PyPI's `websockets` subscribes to the ground's live Foxglove server during a demo. The Python side only
//! decodes (tests/python/mcap_dump.py, tests/python/foxglove_ws_client.py); every check is here, against
//! `samples.csv`, `telemetry.csv` and the daemons' own summaries.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use e2e_tests::{
    Proc, Samples, binaries, flight_lock, out_dir, python::python, read_json, wait_file,
};
use serde_json::Value;

/// Every channel of a ground daemon's log: (topic, schema name, schema encoding, message encoding).
const GROUND_CHANNELS: [(&str, &str, &str, &str); 12] = [
    ("/pose", "foxglove.PoseInFrame", "protobuf", "protobuf"),
    ("/tf", "foxglove.FrameTransforms", "protobuf", "protobuf"),
    ("/reference", "foxglove.PoseInFrame", "protobuf", "protobuf"),
    (
        "/reference_path",
        "foxglove.PosesInFrame",
        "protobuf",
        "protobuf",
    ),
    ("/log", "foxglove.Log", "protobuf", "protobuf"),
    ("/setpoint", "Setpoint", "jsonschema", "json"),
    ("/telemetry", "Telemetry", "jsonschema", "json"),
    ("/beta", "Beta", "jsonschema", "json"),
    ("/duties", "Duties", "jsonschema", "json"),
    ("/link", "Link", "jsonschema", "json"),
    ("/failsafe", "Failsafe", "jsonschema", "json"),
    ("/phase", "Phase", "jsonschema", "json"),
];

fn script(name: &str) -> std::path::PathBuf {
    e2e_tests::workspace_root().join("tests/python").join(name)
}

/// `mcap_dump.py FILE [TOPIC...]`, parsed.
fn dump(file: &Path, topics: &[&str]) -> Value {
    let out = Command::new(python())
        .arg(script("mcap_dump.py"))
        .arg(file)
        .args(topics)
        .output()
        .expect("running mcap_dump.py");
    assert!(
        out.status.success(),
        "mcap_dump.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("mcap_dump.py prints JSON")
}

/// Checks the channel list against `expected` and that the file's statistics count what was read.
fn check_channels(d: &Value, expected: &[(&str, &str, &str, &str)]) {
    let channels = d["channels"].as_object().expect("channels");
    let mut topics: Vec<&str> = channels.keys().map(String::as_str).collect();
    topics.sort_unstable();
    let mut want: Vec<&str> = expected.iter().map(|c| c.0).collect();
    want.sort_unstable();
    assert_eq!(topics, want);
    for (topic, schema, schema_enc, msg_enc) in expected {
        let c = &channels[*topic];
        assert_eq!(c["schema"], *schema, "{topic}");
        assert_eq!(c["schema_encoding"], *schema_enc, "{topic}");
        assert_eq!(c["message_encoding"], *msg_enc, "{topic}");
        assert_eq!(
            c["count"], c["read"],
            "{topic}: statistics disagree with the messages"
        );
        assert!(c["count"].as_u64().expect("count") > 0, "{topic} is empty");
        if *schema_enc == "jsonschema" {
            // The first message has exactly the fields the schema lists.
            let mut props: Vec<&String> = c["json_schema"]["properties"]
                .as_object()
                .expect("an object schema")
                .keys()
                .collect();
            let mut fields: Vec<&String> = c["first"].as_object().expect("object").keys().collect();
            props.sort_unstable();
            fields.sort_unstable();
            assert_eq!(props, fields, "{topic}: schema and message disagree");
        }
    }
    let tf: Vec<Vec<String>> = serde_json::from_value(d["tf_frames"].clone()).expect("tf frames");
    assert_eq!(tf, [["world", "ned"], ["ned", "base_link"]]);
}

fn count(d: &Value, topic: &str) -> u64 {
    d["channels"][topic]["count"].as_u64().expect("count")
}

/// Z-Y-X Euler angles to Foxglove's `[x, y, z, w]`, written out again here so the test does not trust
/// the code it checks.
fn quat(phi: f64, theta: f64, psi: f64) -> [f64; 4] {
    let (sr, cr) = (phi / 2.0).sin_cos();
    let (sp, cp) = (theta / 2.0).sin_cos();
    let (sy, cy) = (psi / 2.0).sin_cos();
    [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn a_lockstep_flight_log_opens_in_the_mcap_reader_and_its_pose_is_samples_csv() {
    let out = out_dir("mcap-fly");
    let res = Command::new(binaries().join("sim-link"))
        .args([
            "fly",
            "--scenario",
            "paper-15",
            "--profile",
            "lab",
            "--json",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("running sim-link fly");
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let report: Value = serde_json::from_slice(&res.stdout).expect("fly --json");
    let takeoff = f(&report["mission"]["takeoff_at_s"]);
    let d = dump(&out.join("flight.mcap"), &["/setpoint", "/telemetry"]);

    let mut expected = GROUND_CHANNELS.to_vec();
    expected.push(("/disturbance", "Disturbance", "jsonschema", "json"));
    check_channels(&d, &expected);
    let meta = &d["metadata"]["flight"];
    assert_eq!(meta["source"], "sim-link fly");
    assert_eq!(meta["scenario"], "paper-15");
    assert_eq!(meta["profile"], "lab");
    assert_eq!(num_text(&meta["takeoff_at_s"]), takeoff);

    // One pose (and one of each 100 Hz channel) per row of samples.csv, equal to the row.
    let samples = Samples::load(&out.join("samples.csv"));
    let rows = samples.between(f64::NEG_INFINITY, f64::INFINITY);
    for topic in [
        "/pose",
        "/tf",
        "/reference",
        "/setpoint",
        "/beta",
        "/duties",
        "/disturbance",
    ] {
        assert_eq!(count(&d, topic), rows.len() as u64, "{topic}");
    }
    let col = |n: &str| samples.col(n);
    let (t, x, y, z) = (col("t_s"), col("x_m"), col("y_m"), col("z_m"));
    let (phi, theta, psi) = (col("phi_rad"), col("theta_rad"), col("psi_rad"));
    let poses = d["poses"].as_array().expect("poses");
    let mut max_pos_err = 0.0f64;
    for (row, p) in rows.iter().zip(poses) {
        let p = p.as_array().expect("pose");
        let log_time = p[0].as_u64().expect("log time") as f64 * 1e-9;
        assert!(
            (log_time - (takeoff + row[t])).abs() < 1e-6,
            "{log_time} vs {}",
            row[t]
        );
        assert_eq!(p[0], p[1], "header stamp and log time differ");
        assert_eq!(p[2], "ned");
        for (k, c) in [x, y, z].into_iter().enumerate() {
            // samples.csv prints 7 significant digits.
            let err = (f(&p[3 + k]) - row[c]).abs();
            assert!(
                err <= 1e-6 * row[c].abs().max(1e-3),
                "{} vs {}",
                p[3 + k],
                row[c]
            );
            max_pos_err = max_pos_err.max(err);
        }
        let q = quat(row[phi], row[theta], row[psi]);
        let dot: f64 = (0..4).map(|k| q[k] * f(&p[6 + k])).sum();
        assert!(
            dot.abs() > 1.0 - 1e-9,
            "attitude at t = {}: dot {dot}",
            row[t]
        );
    }
    assert!(max_pos_err < 1e-6, "{max_pos_err}");
    // The flight moved: paper-15 flies a figure over ±0.5 m.
    let xs: Vec<f64> = rows.iter().map(|r| r[x]).collect();
    let span =
        xs.iter().cloned().fold(f64::MIN, f64::max) - xs.iter().cloned().fold(f64::MAX, f64::min);
    assert!(span > 0.5, "x spans only {span} m");

    // A JSON channel decodes field by field: /setpoint's θd is samples.csv's.
    let sp = d["dumped"]["/setpoint"].as_array().expect("setpoints");
    let theta_d = col("theta_d_rad");
    for (row, m) in rows.iter().zip(sp) {
        assert!(
            (f(&m[1]["theta_d_rad"]) - row[theta_d]).abs() <= 1e-6 * row[theta_d].abs().max(1e-3)
        );
        assert!((f(&m[1]["mission_t_s"]) - row[t]).abs() < 1e-9);
    }

    // Telemetry at the node's 10 Hz over the whole run, and as many link records.
    let end = f(&report["mission"]["end_s"]);
    let tlm = count(&d, "/telemetry");
    assert_eq!(count(&d, "/link"), tlm);
    assert!(
        (tlm as f64 - 10.0 * end).abs() <= 10.0,
        "{tlm} telemetry for {end} s"
    );
    // The failsafe channel (from telemetry) shows the node's own state changes (fly's timeline), in
    // order; the telemetry may miss one that lasted less than a frame, or the last after the disarm.
    let fs = d["events"]["/failsafe"]
        .as_array()
        .expect("failsafe events");
    let state = |e: &Value| {
        (
            e["arm"].as_str().map(str::to_owned),
            e["failsafe"].as_str().map(str::to_owned),
        )
    };
    let logged: Vec<_> = fs.iter().map(state).collect();
    let timeline: Vec<_> = report["timeline"]
        .as_array()
        .expect("timeline")
        .iter()
        .map(state)
        .collect();
    let mut rest = timeline.iter();
    for s in &logged {
        assert!(
            rest.any(|t| t == s),
            "{logged:?} is not in order in the timeline {timeline:?}"
        );
    }
    assert!(
        logged.len() + 1 >= timeline.len(),
        "{logged:?} misses changes of {timeline:?}"
    );
    assert!(
        logged.contains(&(Some("Armed".into()), Some("Nominal".into()))),
        "{logged:?}"
    );
    let phases: Vec<&str> = d["events"]["/phase"]
        .as_array()
        .expect("phases")
        .iter()
        .map(|e| e["phase"].as_str().unwrap())
        .collect();
    assert_eq!(phases.first(), Some(&"arming"));
    assert_eq!(phases.last(), Some(&"done"));
    assert!(
        phases.contains(&"flying") && phases.contains(&"landing"),
        "{phases:?}"
    );
    // The planned path: the scenario's duration at 20 Hz.
    let duration = num_text(&meta["duration_s"]);
    assert_eq!(d["reference_path_len"], (duration / 0.05).ceil() as u64 + 1);
}

/// A number the metadata holds as text.
fn num_text(v: &Value) -> f64 {
    v.as_str()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("not a number as text: {v}"))
}

#[test]
fn a_demo_serves_its_channels_live_and_its_log_matches_the_simulated_flight() {
    let _lock = flight_lock();
    // The venv first: installing it while the demo flies would miss the flight.
    let py = python();
    let out = out_dir("mcap-demo");
    let args: Vec<String> = [
        "demo",
        "--scenario",
        "hover",
        "--profile",
        "lab",
        "--duration",
        "3",
        "--quiet",
        "--foxglove",
        "127.0.0.1:0",
        "--bin-dir",
    ]
    .iter()
    .map(|s| (*s).to_owned())
    .chain([
        binaries().display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ])
    .collect();
    let mut demo = Proc::spawn(&binaries().join("sim-link"), &args, &out, "sim-link-demo");
    // The ground says where it serves (port 0: the OS chose one).
    let url = wait_file(
        &out.join("ground.log"),
        &mut demo,
        Duration::from_secs(60),
        |t| {
            t.lines()
                .find_map(|l| l.split("Foxglove live server on ").nth(1))
                .map(|u| u.trim().to_owned())
        },
    );
    // Subscribes until the ground closes the server at the end of its mission (60 s cap).
    let client = Command::new(py)
        .arg(script("foxglove_ws_client.py"))
        .args([url.as_str(), "1000000", "60", "/pose", "/telemetry"])
        .output()
        .expect("running foxglove_ws_client.py");
    assert!(
        client.status.success(),
        "foxglove_ws_client.py failed:\n{}",
        String::from_utf8_lossy(&client.stderr)
    );
    let live: Value = serde_json::from_slice(&client.stdout).expect("client prints JSON");
    let status = demo
        .wait_for(Duration::from_secs(60))
        .expect("the demo ends");
    assert!(status.success(), "demo failed:\n{}", demo.log_text());

    // The live server advertised every channel of the file, with the same schemas.
    assert_eq!(live["server"], "ground");
    assert_eq!(live["subprotocol"], "foxglove.sdk.v1");
    let advertised = live["channels"].as_object().expect("advertised channels");
    assert_eq!(advertised.len(), GROUND_CHANNELS.len());
    for (topic, schema, schema_enc, msg_enc) in GROUND_CHANNELS {
        let c = &advertised[topic];
        assert_eq!(
            (
                c["schema"].as_str(),
                c["schema_encoding"].as_str(),
                c["message_encoding"].as_str()
            ),
            (Some(schema), Some(schema_enc), Some(msg_enc)),
            "{topic}"
        );
    }

    // The file: the ground's channels, one pose per pose the ground handled, one telemetry record per
    // telemetry frame (as its summary and telemetry.csv count them).
    let d = dump(&out.join("flight.mcap"), &["/setpoint"]);
    check_channels(&d, &GROUND_CHANNELS);
    assert_eq!(d["metadata"]["flight"]["source"], "ground");
    let summary = read_json(&out.join("ground-summary.json"));
    assert_eq!(
        count(&d, "/pose"),
        summary["poses"].as_u64().expect("poses")
    );
    assert_eq!(count(&d, "/setpoint"), count(&d, "/pose"));
    let tlm = summary["telemetry_received"].as_u64().expect("telemetry");
    assert_eq!(count(&d, "/telemetry"), tlm);
    let csv_rows = std::fs::read_to_string(out.join("telemetry.csv"))
        .expect("telemetry.csv")
        .lines()
        .count() as u64
        - 1;
    assert_eq!(csv_rows, tlm);

    // Every pose received live is in the file, identical, and none in between was skipped.
    let file_poses: Vec<&Vec<Value>> = d["poses"]
        .as_array()
        .expect("poses")
        .iter()
        .map(|p| p.as_array().expect("pose"))
        .collect();
    let got = live["received"]["/pose"].as_array().expect("live poses");
    assert!(got.len() >= 100, "only {} poses live", got.len());
    let first = got[0][0].as_u64().expect("log time");
    let start = file_poses
        .iter()
        .position(|p| p[0].as_u64() == Some(first))
        .expect("the first live pose is in the file");
    for (k, g) in got.iter().enumerate() {
        let p = file_poses[start + k];
        assert_eq!(g[0], p[0], "live pose {k}: log time");
        let vals = g[1].as_array().expect("pose values");
        for i in 0..7 {
            assert_eq!(vals[i], p[3 + i], "live pose {k}, field {i}");
        }
    }
    assert!(
        !live["received"]["/telemetry"]
            .as_array()
            .expect("telemetry")
            .is_empty(),
        "no telemetry live"
    );

    // The ground's pose (its filter's estimate) follows the simulated vehicle: at the mission time of
    // each pose (from the /setpoint logged with it), within 5 mm of samples.csv's true position.
    let mission_t: BTreeMap<u64, f64> = d["dumped"]["/setpoint"]
        .as_array()
        .expect("setpoints")
        .iter()
        .filter_map(|m| Some((m[0].as_u64()?, m[1]["mission_t_s"].as_f64()?)))
        .collect();
    let samples = Samples::load(&out.join("samples.csv"));
    let rows = samples.between(f64::NEG_INFINITY, f64::INFINITY);
    let (t, x, y, z) = (
        samples.col("t_s"),
        samples.col("x_m"),
        samples.col("y_m"),
        samples.col("z_m"),
    );
    let end = rows.last().expect("samples")[t];
    let (mut compared, mut max_err) = (0, 0.0f64);
    for p in &file_poses {
        let Some(&mt) = mission_t.get(&p[0].as_u64().expect("log time")) else {
            continue;
        };
        if !(rows[0][t]..end).contains(&mt) {
            continue;
        }
        let i = rows.partition_point(|r| r[t] <= mt).max(1);
        let (a, b) = (rows[i - 1], rows[i]);
        let w = (mt - a[t]) / (b[t] - a[t]);
        for (k, c) in [x, y, z].into_iter().enumerate() {
            let truth = a[c] + w * (b[c] - a[c]);
            max_err = max_err.max((f(&p[3 + k]) - truth).abs());
        }
        compared += 1;
    }
    assert!(
        compared >= 250,
        "only {compared} poses inside the mission window"
    );
    assert!(
        max_err < 0.005,
        "ground pose {max_err} m from the simulated vehicle"
    );
}
