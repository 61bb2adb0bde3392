//! The ground's MAVLink bridge against a third-party GCS: pymavlink (from PyPI, pinned in
//! tests/python/requirements.txt) listens where QGroundControl would (udpin), `sim-link demo
//! --mavlink udp:127.0.0.1:PORT` flies the real daemons in real time, and the script does what an
//! operator does in a GCS: waits for the vehicle's heartbeat, fetches the parameters, arms (the ground
//! waits for that arm), watches the flight, lands it and waits for the disarm.
//!
//! The test then holds what pymavlink decoded against the simulator's own samples (`samples.csv`,
//! 100 Hz, mission time): ATTITUDE against the plant's φ, θ, ψ and LOCAL_POSITION_NED against its
//! x, y, z, both in NED; and it checks that the vehicle really armed on the GCS's command and landed on
//! the GCS's command (the ground's log, the simulator's heights, the vehicle's last reported state).
//! Every wait is on an event (a line the script prints, a process exiting).

use std::time::Duration;

use e2e_tests::{Proc, Samples, binaries, flight_lock, out_dir, read_json, workspace_root};
use serde_json::Value;

/// The GCS: pymavlink's own connection, parser and command helpers. Prints one line per milestone
/// and writes every message it received, as JSON, to the log file.
const GCS: &str = r#"
import json, sys, time
from pymavlink import mavutil

port, log_path = int(sys.argv[1]), sys.argv[2]
M = mavutil.mavlink
m = mavutil.mavlink_connection("udpin:127.0.0.1:%d" % port, source_system=255,
                               source_component=190, dialect="common")
log = open(log_path, "w")
print("listening", flush=True)

def recv(types, timeout, cond=lambda msg: True):
    until = time.time() + timeout
    while time.time() < until:
        msg = m.recv_match(blocking=True, timeout=0.5)
        if msg is None or msg.get_type() == "BAD_DATA":
            continue
        d = msg.to_dict()
        d["src"] = [msg.get_srcSystem(), msg.get_srcComponent()]
        log.write(json.dumps(d) + "\n")
        log.flush()
        if msg.get_type() in types and cond(msg):
            return msg
    sys.exit("no %s within %s s" % (types, timeout))

def armed(hb):
    return bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

hb = recv(["HEARTBEAT"], 60)
print("heartbeat type=%d autopilot=%d armed=%d status=%d src=%d/%d" % (
    hb.type, hb.autopilot, armed(hb), hb.system_status, hb.get_srcSystem(), hb.get_srcComponent()),
    flush=True)
m.target_system, m.target_component = hb.get_srcSystem(), hb.get_srcComponent()

m.mav.param_request_list_send(m.target_system, m.target_component)
first = recv(["PARAM_VALUE"], 10)
names = {first.param_id: first.param_value}
while len(names) < first.param_count:
    p = recv(["PARAM_VALUE"], 10)
    names[p.param_id] = p.param_value
print("params %d G_A41_X=%g" % (len(names), names["G_A41_X"]), flush=True)

ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
is_arm_ack = lambda a: a.command == ARM
for attempt in range(30):
    m.mav.command_long_send(m.target_system, m.target_component, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = recv(["COMMAND_ACK"], 10, is_arm_ack)
    if ack.result != M.MAV_RESULT_TEMPORARILY_REJECTED:
        break
    # Not ready (no pose yet): try again at the next heartbeat, as an operator would.
    recv(["HEARTBEAT"], 10)
results = [ack.result]
while results[-1] == M.MAV_RESULT_IN_PROGRESS:
    results.append(recv(["COMMAND_ACK"], 20, is_arm_ack).result)
print("arm acks %s after %d refusals" % (",".join(map(str, results)), attempt), flush=True)
recv(["HEARTBEAT"], 10, armed)
print("armed", flush=True)

# Watch 4 s of the flight (40 ATTITUDE at 10 Hz), then land.
for _ in range(40):
    recv(["ATTITUDE"], 5)
m.mav.command_long_send(m.target_system, m.target_component, M.MAV_CMD_NAV_LAND, 0,
                        0, 0, 0, 0, 0, 0, 0)
land = recv(["COMMAND_ACK"], 10, lambda a: a.command == M.MAV_CMD_NAV_LAND)
print("land ack %d" % land.result, flush=True)
# The disarm on touchdown and the end of the mission, in whichever order they come.
pending = {"disarmed", "done"}
while pending:
    msg = recv(["HEARTBEAT", "STATUSTEXT"], 40)
    if msg.get_type() == "HEARTBEAT" and not armed(msg) and "disarmed" in pending:
        pending.discard("disarmed")
        print("disarmed", flush=True)
    if msg.get_type() == "STATUSTEXT" and msg.text.startswith("Mission done"):
        pending.discard("done")
        print("done", flush=True)
"#;

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn s(v: &str) -> String {
    v.to_owned()
}

/// The ground clock time [s] of the log line `t=…s phase -> {phase}`.
fn phase_time(log: &str, phase: &str) -> f64 {
    let needle = format!("phase -> {phase}");
    let line = log
        .lines()
        .find(|l| l.contains(&needle))
        .unwrap_or_else(|| panic!("no {needle:?} in the ground log:\n{log}"));
    let t = line
        .split("t=")
        .nth(1)
        .expect("t=")
        .split('s')
        .next()
        .expect("s");
    t.parse()
        .unwrap_or_else(|e| panic!("{t:?} in {line:?}: {e}"))
}

/// Messages of `kind` from the GCS's log, as JSON.
fn messages(log: &[Value], kind: &str) -> Vec<Value> {
    log.iter()
        .filter(|m| m["mavpackettype"] == kind)
        .cloned()
        .collect()
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("{k} is not a number in {v}"))
}

/// Best lag [s] in 0..=max_lag (10 ms steps, the samples' period) between `(t, values)` from the GCS
/// and the sample columns `cols`, and at that lag the RMS and the worst error over every component.
fn match_samples(
    smp: &Samples,
    got: &[(f64, Vec<f64>)],
    cols: &[&str],
    max_lag_ms: u32,
) -> (f64, f64, f64) {
    let c: Vec<usize> = cols.iter().map(|n| smp.col(n)).collect();
    let at = |t: f64| -> Option<Vec<f64>> {
        let rows = smp.between(t - 0.005, t + 0.005);
        rows.first().map(|r| c.iter().map(|&i| r[i]).collect())
    };
    let mut best = (f64::NAN, f64::INFINITY, f64::INFINITY);
    for lag_ms in (0..=max_lag_ms).step_by(10) {
        let lag = f64::from(lag_ms) / 1e3;
        let (mut sq, mut n, mut worst) = (0.0, 0usize, 0.0f64);
        for (t, v) in got {
            let Some(want) = at(t - lag) else { continue };
            for (a, b) in v.iter().zip(&want) {
                let e = (a - b).abs();
                sq += e * e;
                n += 1;
                worst = worst.max(e);
            }
        }
        assert!(n > 0, "no samples next to the GCS's messages");
        let rms = (sq / n as f64).sqrt();
        if rms < best.1 {
            best = (lag, rms, worst);
        }
    }
    best
}

#[test]
fn pymavlink_watches_arms_and_lands_a_demo_flight_through_the_bridge() {
    let _one_at_a_time = flight_lock();
    let py = e2e_tests::python::python();
    let bins = binaries();
    let out = out_dir("mavlink");
    let port = free_port();
    let script = out.join("gcs.py");
    std::fs::write(&script, GCS).expect("write the GCS script");
    let gcs_log = out.join("gcs.jsonl");
    let gcs = Proc::spawn(
        py,
        &[
            script.display().to_string(),
            port.to_string(),
            gcs_log.display().to_string(),
        ],
        &out,
        "gcs",
    );
    gcs.wait_line("listening", Duration::from_secs(60));
    let scenario = workspace_root().join("tests/scenarios/e2e-smoke.toml");
    let mut demo = Proc::spawn(
        &bins.join("sim-link"),
        &[
            s("demo"),
            s("--scenario"),
            scenario.display().to_string(),
            s("--profile"),
            s("lab"),
            s("--duration"),
            s("8"),
            s("--out"),
            out.join("demo").display().to_string(),
            s("--bin-dir"),
            bins.display().to_string(),
            s("--quiet"),
            s("--insecure"),
            s("--mavlink"),
            format!("udp:127.0.0.1:{port}"),
        ],
        &out,
        "demo",
    );
    let hb = gcs.wait_line("heartbeat", Duration::from_secs(60));
    let params = gcs.wait_line("params", Duration::from_secs(30));
    let arm = gcs.wait_line("arm acks", Duration::from_secs(60));
    gcs.wait_line("armed", Duration::from_secs(30));
    let land = gcs.wait_line("land ack", Duration::from_secs(30));
    gcs.wait_line("disarmed", Duration::from_secs(60));
    gcs.wait_line("done", Duration::from_secs(60));
    let mut gcs = gcs;
    let st = gcs
        .wait_for(Duration::from_secs(20))
        .expect("the GCS exits");
    assert!(st.success(), "GCS script failed:\n{}", gcs.log_text());
    let st = demo
        .wait_for(Duration::from_secs(60))
        .expect("the demo exits");
    assert!(st.success(), "demo failed:\n{}", demo.log_text());

    // What the GCS saw first: a quadrotor of a generic autopilot, system 1 / component 1, disarmed
    // and in standby (the ground waits for the arm); the ground's gains as parameters.
    assert!(
        hb.contains("type=2 autopilot=0 armed=0") && hb.ends_with("src=1/1"),
        "{hb}"
    );
    assert!(hb.contains("status=3"), "not standby: {hb}");
    assert!(params.starts_with("params 26 G_A41_X="), "{params}");
    // Arm: in progress (the radio round trip after the pre-arm setpoints), then accepted.
    assert!(arm.starts_with("arm acks 5,0 "), "{arm}");
    assert_eq!(land, "land ack 0");

    let dir = out.join("demo");
    let glog = std::fs::read_to_string(dir.join("ground.log")).expect("ground log");
    // The mission started on the GCS's arm and landed on its land command, not on the scenario's end.
    let start_req = glog
        .find("Start requested by GCS 255")
        .expect("start request");
    let flying = glog.find("phase -> flying (armed)").expect("flying");
    assert!(start_req < flying, "{glog}");
    assert!(glog.contains("phase -> landing (land requested)"), "{glog}");
    assert!(glog.contains("Land requested by GCS 255"), "{glog}");
    let t_fly = phase_time(&glog, "flying");
    let t_land = phase_time(&glog, "landing") - t_fly;
    assert!(
        (3.5..7.0).contains(&t_land),
        "landed at mission time {t_land} s"
    );
    let summary = read_json(&dir.join("ground-summary.json"));
    assert_eq!(summary["phase"], "done", "{summary}");

    // The simulator saw it happen: up to the smoke scenario's 0.5 m, back on the floor at the end,
    // the vehicle's last reported state disarmed.
    let smp = Samples::load(&dir.join("samples.csv"));
    let z = smp.col("z_m");
    let flown = smp.between(0.0, 1e9);
    let top = flown.iter().map(|r| -r[z]).fold(f64::MIN, f64::max);
    let last = -flown.last().expect("samples")[z];
    assert!(top > 0.4, "never climbed: {top} m");
    // Since issue 10 the ground lands with the vehicle's Land command, and the vehicle's descent loop
    // (slower than the ground's old 0.3 m/s reference) outlasts the demo's recording: its last sample
    // was measured at 0.10 m, still descending. The touchdown itself is the ground's.
    assert!(last < 0.15, "not descending to the floor: {last} m");
    assert!(glog.contains("phase -> disarming (touchdown)"), "{glog}");
    let link = read_json(&dir.join("link.json"));
    let states = link["link"]["vehicle_states"].as_array().expect("states");
    assert_eq!(
        states.last().map(|s| &s["arm"]),
        Some(&Value::from("disarmed"))
    );

    // What pymavlink decoded against what the plant did, on mission time (time_boot_ms is the
    // ground's clock, the same clock as its log lines).
    let log: Vec<Value> = std::fs::read_to_string(&gcs_log)
        .expect("GCS log")
        .lines()
        .map(|l| serde_json::from_str(l).expect("json line"))
        .collect();
    let mission = |m: &Value| num(m, "time_boot_ms") / 1e3 - t_fly;
    let in_flight = |t: f64| (0.5..t_land).contains(&t);
    let att: Vec<(f64, Vec<f64>)> = messages(&log, "ATTITUDE")
        .iter()
        .map(|m| {
            (
                mission(m),
                vec![num(m, "roll"), num(m, "pitch"), num(m, "yaw")],
            )
        })
        .filter(|(t, _)| in_flight(*t))
        .collect();
    let pos: Vec<(f64, Vec<f64>)> = messages(&log, "LOCAL_POSITION_NED")
        .iter()
        .map(|m| (mission(m), vec![num(m, "x"), num(m, "y"), num(m, "z")]))
        .filter(|(t, _)| in_flight(*t))
        .collect();
    assert!(
        att.len() >= 25 && pos.len() >= 25,
        "{} / {}",
        att.len(),
        pos.len()
    );
    let tilt = att
        .iter()
        .map(|(_, v)| v[0].abs().max(v[1].abs()))
        .fold(0.0, f64::max);
    let travel = pos
        .iter()
        .map(|(_, v)| v[0].hypot(v[1]))
        .fold(0.0, f64::max);
    let (att_lag, att_rms, att_worst) =
        match_samples(&smp, &att, &["phi_rad", "theta_rad", "psi_rad"], 80);
    let (pos_lag, pos_rms, pos_worst) = match_samples(&smp, &pos, &["x_m", "y_m", "z_m"], 80);
    eprintln!(
        "mavlink interop: {} ATTITUDE, {} LOCAL_POSITION_NED in flight; max tilt {tilt:.3} rad, \
         lateral travel {travel:.3} m; attitude vs plant: lag {:.0} ms, rms {att_rms:.4} rad, worst \
         {att_worst:.4} rad; position vs plant: lag {:.0} ms, rms {:.1} mm, worst {:.1} mm; landed on \
         the GCS's command at mission time {t_land:.2} s",
        att.len(),
        pos.len(),
        att_lag * 1e3,
        pos_lag * 1e3,
        pos_rms * 1e3,
        pos_worst * 1e3,
    );
    // The flight moved enough for a swapped axis or a flipped sign to show.
    assert!(tilt > 0.05, "max tilt {tilt} rad");
    assert!(travel > 0.1, "lateral travel {travel} m");
    // Measured (lab profile, 2 busy cores): attitude at a 10 ms lag (the downlink), rms 2.5 mrad,
    // worst 6.0 mrad (the onboard estimate against the plant's truth, and the wire's 0.12 mrad
    // steps); position at 0 ms (the filter predicts over the mocap latency), rms 0.5 mm, worst 1.4 mm.
    assert!(att_lag <= 0.03, "attitude lag {att_lag} s");
    assert!(
        att_rms < 0.005 && att_worst < 0.012,
        "attitude rms {att_rms}, worst {att_worst}"
    );
    assert!(pos_lag <= 0.02, "position lag {pos_lag} s");
    assert!(
        pos_rms < 0.0015 && pos_worst < 0.004,
        "position rms {pos_rms}, worst {pos_worst}"
    );
    // STATUSTEXT told the operator about the mission's phases.
    let texts: Vec<String> = messages(&log, "STATUSTEXT")
        .iter()
        .map(|t| t["text"].as_str().unwrap_or("").to_owned())
        .collect();
    for want in [
        "Mission: flying the scenario",
        "Mission: landing",
        "Mission done: disarmed",
    ] {
        assert!(texts.iter().any(|t| t == want), "{want:?} not in {texts:?}");
    }
}

#[test]
fn a_bad_mavlink_url_is_a_usage_error() {
    let ground = binaries().join("ground");
    for (args, want) in [
        (
            &["--mavlink", "tcp:127.0.0.1:5760"][..],
            "unknown scheme \"tcp\"",
        ),
        (&["--mavlink", "udp:127.0.0.1"][..], "is not HOST:PORT"),
    ] {
        let mut all = vec!["--serial", "/dev/null", "--insecure"];
        all.extend_from_slice(args);
        let (st, text) = e2e_tests::run_to_end(&ground, &all, Duration::from_secs(20));
        assert_eq!(st.code(), Some(2), "{all:?}: {text}");
        assert!(text.contains(want), "{all:?}: {text}");
        assert!(!text.contains("panicked"), "{text}");
    }
}
