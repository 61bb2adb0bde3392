//! Third-party NatNet clients from PyPI against sim-link's Motive stand-in (`sim-link serve --pose
//! natnet`): Tim Schneider's `natnet` and NaturalPoint's own `natnetsdk` (its NatNetClient.py sample
//! client, published on PyPI as natnetsdk), in NatNet 4.1 and 3.0, each connecting on the command
//! channel in unicast (NAT_CONNECT, NAT_SERVERINFO, keep-alive) and, for `natnet`, reading the model
//! definitions. Every frame must parse with the right values: the frame numbers consecutive, the rigid
//! body with its id at the simulated vehicle's pose, tracking valid, the stamps 6 ms apart on the
//! 10 MHz clock the server reports (the simulated mocap latency), and — the bug this guards — nothing
//! left over or missing: the 4-byte end-of-data tag is in every frame and counted by its header.
//!
//! The vehicle sits at the hover scenario's start (no daemons fly it), on the ideal profile (no noise),
//! so its pose is known exactly.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use e2e_tests::{Proc, binaries, out_dir, wait_json};
use nix::sys::signal::Signal;

/// The client side, run by the venv's Python: connects, collects `n` frames, writes one JSON object
/// to the file named by its fourth argument.
const CLIENT: &str = r#"
import contextlib, io, json, sys, time
kind, port, n, result = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
captured = io.StringIO()
out = {"client": kind, "frames": []}
deadline = time.time() + 20

def body(b, valid):
    return [b.id_num, *[float(v) for v in b.pos], *[float(v) for v in b.rot], bool(valid)]

with contextlib.redirect_stdout(captured):
    if kind == "natnet":
        from natnet import NatNetClient
        c = NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
                         command_port=port, use_multicast=False)
        descs = []
        def on_frame(f):
            s = f.suffix
            out["frames"].append({
                "frame": f.prefix.frame_number,
                "bodies": [body(b, b.tracking_valid) for b in f.rigid_bodies],
                "timestamp": s.timestamp, "mid": s.stamp_camera_mid_exposure,
                "received": s.stamp_data_received, "transmit": s.stamp_transmit})
        c.on_data_frame_received_event.handlers.append(on_frame)
        c.on_data_description_received_event.handlers.append(descs.append)
        c.connect(timeout=10)
        pv = c.server_info.nat_net_protocol_version
        out["server"] = {"app": c.server_info.application_name,
                         "version": "%d.%d" % (pv.major, pv.minor)}
        c.request_modeldef()
        while (len(out["frames"]) < n or not descs) and time.time() < deadline:
            c.update_sync()
            time.sleep(0.001)
        out["rigid_bodies"] = [[d.name, d.id_num] for dd in descs for d in dd.rigid_bodies]
        c.shutdown()
    else:
        from natnetsdk.NatNetClient import NatNetClient
        unpack = NatNetClient._NatNetClient__unpack_mocap_data
        def wrapped(self, data, packet_size, major, minor):
            used, m = unpack(self, data, packet_size, major, minor)
            s = m.suffix_data
            out["frames"].append({
                "frame": m.prefix_data.frame_number,
                "bodies": [body(b, b.tracking_valid) for b in m.rigid_body_data.rigid_body_list],
                "timestamp": s.timestamp, "mid": s.stamp_camera_mid_exposure,
                "received": s.stamp_data_received, "transmit": s.stamp_transmit,
                "parsed": used, "length": packet_size, "datagram": len(data) + 4})
            return used, m
        NatNetClient._NatNetClient__unpack_mocap_data = wrapped
        c = NatNetClient()
        c.set_client_address("127.0.0.1")
        c.set_server_address("127.0.0.1")
        c.set_use_multicast(False)
        c.command_port = port
        c.set_print_level(0)
        assert c.run(), "natnetsdk did not start"
        while len(out["frames"]) < n and time.time() < deadline:
            time.sleep(0.01)
        v = c.get_nat_net_version_server()
        out["server"] = {"app": c.get_application_name(), "version": "%d.%d" % (v[0], v[1])}
        # natnetsdk's shutdown() joins a data thread blocked for ever in recvfrom on its unused
        # unicast data socket: print and leave instead.
out["stdout"] = captured.getvalue()
# To a file, not stdout: natnetsdk's data thread goes on printing "MoCap Frame: N" to the real
# stdout once the redirect ends, and could land in the middle of the JSON line.
with open(result, "w") as f:
    json.dump(out, f)
import os
os._exit(0)
"#;

/// Runs `client` against a fresh sim-link streaming `version`; returns the client's JSON.
fn run_client(client: &str, version: &str) -> (serde_json::Value, std::path::PathBuf) {
    let name = format!("natnet-interop-{client}-{version}");
    let out = out_dir(&name);
    let args: Vec<String> = [
        "serve",
        "--scenario",
        "hover",
        "--profile",
        "ideal",
        "--set",
        "mocap.latency_s=0.006",
        "--pose",
        "natnet",
        "--natnet-version",
        version,
        "--rigid-body-id",
        "4",
        "--rigid-body-name",
        "quad",
        "--motor-bind",
        "127.0.0.1:0",
        "--info-json",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([
        out.join("info.json").display().to_string(),
        "--out".into(),
        out.join("report").display().to_string(),
    ])
    .collect();
    let mut serve = Proc::spawn(&binaries().join("sim-link"), &args, &out, "sim-link");
    let info = wait_json(&out.join("info.json"), &mut serve, Duration::from_secs(30));
    let server = info["natnet_server"]
        .as_str()
        .expect("natnet_server in info.json");
    let port = server.rsplit(':').next().expect("port");
    let script = out.join("client.py");
    std::fs::write(&script, CLIENT).expect("write the client script");
    let py = e2e_tests::python::python();
    let r = Command::new(py)
        .arg(&script)
        .args([client, port, "200"])
        .arg(out.join("client.json"))
        .output()
        .expect("run the Python client");
    serve.signal(Signal::SIGINT);
    serve.wait_for(Duration::from_secs(30));
    assert!(
        r.status.success(),
        "{client} failed:\n{}\n{}",
        String::from_utf8_lossy(&r.stdout),
        String::from_utf8_lossy(&r.stderr)
    );
    let text = String::from_utf8_lossy(&r.stdout);
    let json = std::fs::read_to_string(out.join("client.json")).unwrap_or_default();
    let v = serde_json::from_str(&json)
        .unwrap_or_else(|e| panic!("{client} wrote no JSON ({e}); its stdout:\n{text}"));
    (v, out)
}

fn check(v: &serde_json::Value, version: &str, dir: &Path) {
    let client = v["client"].as_str().unwrap_or_default().to_owned();
    let ctx = format!("{client} {version} (see {})", dir.display());
    assert_eq!(v["server"]["app"], "sim-link", "{ctx}");
    assert_eq!(
        v["server"]["version"].as_str().unwrap_or_default(),
        if version == "3.0" { "3.0" } else { "4.1" },
        "{ctx}"
    );
    let frames = v["frames"].as_array().expect("frames");
    assert!(frames.len() >= 200, "{ctx}: {} frames", frames.len());
    let mut last: Option<i64> = None;
    let first_pos: Vec<f64> = (1..4)
        .map(|i| frames[0]["bodies"][0][i].as_f64().expect("pos"))
        .collect();
    for f in frames {
        let n = f["frame"].as_i64().expect("frame number");
        // Consecutive on one client (loopback loses nothing); each frame parsed on its own.
        if let Some(l) = last {
            assert_eq!(n, l + 1, "{ctx}: frame {n} after {l}");
        }
        last = Some(n);
        let bodies = f["bodies"].as_array().expect("bodies");
        assert_eq!(bodies.len(), 1, "{ctx}: frame {n}");
        let b = &bodies[0];
        assert_eq!(b[0], 4, "{ctx}: rigid body id");
        assert_eq!(b[8], true, "{ctx}: tracking valid");
        // At rest on the ideal profile: the same pose in every frame, level (identity quaternion),
        // on the floor (Motive's Y is height).
        for i in 0..3 {
            assert_eq!(
                b[i + 1].as_f64(),
                Some(first_pos[i]),
                "{ctx}: frame {n} pos"
            );
        }
        assert!(first_pos[1].abs() < 1e-6, "{ctx}: height {}", first_pos[1]);
        let q: Vec<f64> = (4..8).map(|i| b[i].as_f64().expect("quat")).collect();
        assert!(
            q[0].abs() < 1e-6
                && q[1].abs() < 1e-6
                && q[2].abs() < 1e-6
                && (q[3] - 1.0).abs() < 1e-6,
            "{ctx}: frame {n} quat {q:?}"
        );
        // The stamps: the simulated 6 ms mocap latency on the 10 MHz clock from mid-exposure to
        // transmit, received half-way, and the software timestamp is the mid-exposure in seconds. (A
        // latency off the plant's 1 ms tick, 5.5 ms, is delivered and stamped at 6 ms.)
        let (mid, rx, tx) = (
            f["mid"].as_i64().expect("mid"),
            f["received"].as_i64().expect("received"),
            f["transmit"].as_i64().expect("transmit"),
        );
        assert_eq!(tx - mid, 60_000, "{ctx}: frame {n} stamps {mid} {tx}");
        assert_eq!(rx - mid, 30_000, "{ctx}: frame {n}");
        let ts = f["timestamp"].as_f64().expect("timestamp");
        assert!((ts - mid as f64 / 1e7).abs() < 1e-9, "{ctx}: {ts} vs {mid}");
        if client == "natnetsdk" {
            // NaturalPoint's unpacker stops after the params: the header length counts exactly the 4
            // bytes of the end-of-data tag more, and the datagram is exactly header plus length.
            let (parsed, len, dgram) = (
                f["parsed"].as_i64().expect("parsed"),
                f["length"].as_i64().expect("length"),
                f["datagram"].as_i64().expect("datagram"),
            );
            assert_eq!(len - parsed, 4, "{ctx}: frame {n}");
            assert_eq!(
                dgram,
                len + 4,
                "{ctx}: the datagram is the header, the payload, nothing else"
            );
        }
    }
    let stdout = v["stdout"].as_str().unwrap_or_default();
    // natnet prints "Warning: actual packet size ... not consistent with packet size in the header",
    // natnetsdk "WARNING: Early return ..." or "ERROR: ..." when a frame runs short.
    let lower = stdout.to_lowercase();
    assert!(
        !lower.contains("warning") && !lower.contains("error"),
        "{ctx}: {stdout}"
    );
    if client == "natnet" {
        assert_eq!(
            v["rigid_bodies"],
            serde_json::json!([["quad", 4]]),
            "{ctx}: model definitions"
        );
    }
}

fn interop(client: &str, version: &str) {
    // One sim-link at a time: four real-time plants at once on a loaded 2-core machine would only
    // test the scheduler.
    let _one = e2e_tests::flight_lock();
    let (v, dir) = run_client(client, version);
    check(&v, version, &dir);
}

#[test]
fn natnet_from_pypi_reads_sim_link_4_1() {
    interop("natnet", "4.1");
}

#[test]
fn natnet_from_pypi_reads_sim_link_3_0() {
    interop("natnet", "3.0");
}

#[test]
fn naturalpoints_natnetsdk_reads_sim_link_4_1() {
    interop("natnetsdk", "4.1");
}

#[test]
fn naturalpoints_natnetsdk_reads_sim_link_3_0() {
    interop("natnetsdk", "3.0");
}

/// The ground daemon, told the wrong rigid body, says so at the default log level and counts it.
#[test]
fn a_wrong_rigid_body_id_is_named_in_a_warning_and_the_summary() {
    let _one = e2e_tests::flight_lock();
    let out = out_dir("natnet-wrong-body");
    let s = |v: &str| v.to_string();
    let mut serve = Proc::spawn(
        &binaries().join("sim-link"),
        &[
            s("serve"),
            s("--scenario"),
            s("hover"),
            s("--pose"),
            s("natnet"),
            s("--rigid-body-id"),
            s("2"),
            s("--motor-bind"),
            s("127.0.0.1:0"),
            s("--info-json"),
            out.join("info.json").display().to_string(),
            s("--out"),
            out.join("report").display().to_string(),
        ],
        &out,
        "sim-link",
    );
    let info = wait_json(&out.join("info.json"), &mut serve, Duration::from_secs(30));
    let cfg = out.join("ground.toml");
    std::fs::write(&cfg, "[pose]\nrigid_body_id = 1\n").expect("config");
    let summary = out.join("ground.json");
    let mut ground = Proc::spawn(
        &binaries().join("ground"),
        &[
            s("--config"),
            cfg.display().to_string(),
            s("--serial"),
            info["ground_tty"].as_str().expect("tty").to_owned(),
            s("--baud"),
            info["baud"].to_string(),
            s("--pose"),
            s("natnet"),
            s("--natnet-server"),
            info["natnet_server"].as_str().expect("server").to_owned(),
            s("--summary-json"),
            summary.display().to_string(),
            s("--insecure"),
        ],
        &out,
        "ground",
    );
    let line = ground.wait_line(
        "frames arrive but none for rigid body 1",
        Duration::from_secs(30),
    );
    assert!(line.contains("WARN"), "{line}");
    assert!(line.contains("bodies seen: 2"), "{line}");
    ground.signal(Signal::SIGINT);
    ground
        .wait_for(Duration::from_secs(30))
        .expect("ground exits");
    serve.signal(Signal::SIGINT);
    serve.wait_for(Duration::from_secs(30));
    let g = e2e_tests::read_json(&summary);
    let n = &g["natnet"];
    assert!(n["unknown_id"].as_u64().unwrap_or(0) > 100, "{n}");
    assert_eq!(n["frames"], n["unknown_id"], "{n}");
    assert_eq!(n["bodies_seen"], serde_json::json!([2]), "{n}");
    assert_eq!(g["poses"], 0, "{g}");
}
