//! An attacker with a second radio on the channel, against the real daemons flying authenticated:
//! `sim-link serve --capture DIR --inject SOCK` records every byte each daemon sends and lets this
//! test transmit bytes of its own towards either daemon (docs/simulator.md, "An attacker on the
//! link"). The test
//!
//! * replays, in flight, 50 captured setpoint frames of the lateral manoeuvre to the vehicle, one
//!   every 20 ms as the ground sent them (an accepted replay would alternate with the live
//!   setpoints and shake the vehicle), and 10 captured telemetry frames to the ground;
//! * replays, after landing, the last 25 captured setpoints and every captured Arm command (so that
//!   an accepted replay would find the fresh setpoints an arm needs);
//! * sends unauthenticated (version-1) setpoint, arm and kill frames to the keyed vehicle.
//!
//! Nothing of it is acted on: the vehicle accepts exactly the setpoints the ground sent, arms once,
//! stays disarmed after landing, and tracks through the in-flight replay as well as before; every
//! replayed frame is counted as a replay (none as lost) and every unauthenticated one as a downgrade,
//! in the onboard daemon's log, in the ground's summary (the vehicle's LinkStatus reports) and in the
//! simulator's receive taps. Every wait is on an event (a log line, a file); the only sleep is the
//! attack's own 50 Hz pacing.

use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::time::Duration;

use e2e_tests::{
    Proc, Samples, binaries, flight_lock, onboard_sim_args, out_dir, read_json, run_to_end,
    wait_file, wait_json, workspace_root,
};
use nix::sys::signal::Signal;
use protocol::auth::{AUTH_HEADER_LEN, any_frame_len};
use protocol::wire::setpoint::Setpoint;
use protocol::{Command, CommandKind, Message, MessageType};
use serde_json::Value;

fn s(v: &str) -> String {
    v.to_owned()
}

/// One frame as captured: its type and bytes.
#[derive(Debug, Clone)]
struct Captured {
    ty: MessageType,
    bytes: Vec<u8>,
}

/// Splits a capture (a daemon's own output, so frames back to back with no noise) into frames;
/// a last frame not yet complete is left out.
fn frames(capture: &[u8]) -> Vec<Captured> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < capture.len() {
        let len = any_frame_len(capture[at]).expect("a daemon writes only whole frames");
        let Some(bytes) = capture.get(at..at + len) else {
            break;
        };
        let ty = MessageType::from_auth_header(capture[at]).expect("an authenticated frame");
        out.push(Captured {
            ty,
            bytes: bytes.to_vec(),
        });
        at += len;
    }
    out
}

/// The setpoint an authenticated setpoint frame carries (the payload follows the 5-byte header).
fn setpoint(f: &Captured) -> Setpoint {
    let p: &[u8; Setpoint::WIRE_LEN] = f.bytes
        [AUTH_HEADER_LEN..AUTH_HEADER_LEN + Setpoint::WIRE_LEN]
        .try_into()
        .expect("payload");
    Setpoint::parse(p).expect("a captured setpoint parses")
}

fn tilt(sp: &Setpoint) -> f32 {
    sp.theta_d.abs().max(sp.phi_d.abs())
}

fn concat(frames: &[Captured]) -> Vec<u8> {
    frames
        .iter()
        .flat_map(|f| f.bytes.iter().copied())
        .collect()
}

fn inject(sock: &Path, to: u8, bytes: &[u8]) {
    let tx = UnixDatagram::unbound().expect("socket");
    let mut d = vec![to];
    d.extend_from_slice(bytes);
    tx.send_to(&d, sock).expect("injecting");
}

fn expect_exit_0(p: &mut Proc, limit: Duration) {
    let st = p
        .wait_for(limit)
        .unwrap_or_else(|| panic!("{} did not exit; log:\n{}", p.name(), p.log_text()));
    assert!(st.success(), "{} exited {st}:\n{}", p.name(), p.log_text());
    assert!(!p.log_text().contains("panicked"), "{}", p.log_text());
}

/// The number after `key ` in a `LinkStats` log line.
fn count(line: &str, key: &str) -> u64 {
    let words: Vec<&str> = line.split_whitespace().collect();
    let i = words
        .iter()
        .position(|w| *w == key)
        .unwrap_or_else(|| panic!("no {key} in {line:?}"));
    words[i + 1]
        .trim_end_matches([',', ')', '|'])
        .parse()
        .unwrap_or_else(|_| panic!("{key} in {line:?}"))
}

fn num(v: &Value, path: &[&str]) -> u64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_u64()
        .unwrap_or_else(|| panic!("{path:?} is not a count in {v}"))
}

/// Position error MAE ξ (mean of the x, y, z MAE) over mission time `[a, b)`.
fn mae_xi_between(smp: &Samples, a: f64, b: f64) -> f64 {
    let rows = smp.between(a, b);
    assert!(!rows.is_empty(), "no samples in [{a}, {b})");
    let mut sum = 0.0;
    for (p, d) in [("x_m", "x_d_m"), ("y_m", "y_d_m"), ("z_m", "z_d_m")] {
        let (p, d) = (smp.col(p), smp.col(d));
        sum += rows.iter().map(|r| (r[p] - r[d]).abs()).sum::<f64>() / rows.len() as f64;
    }
    sum / 3.0
}

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

#[test]
fn replayed_and_unauthenticated_frames_are_refused_and_counted_in_a_real_flight() {
    let _one_at_a_time = flight_lock();
    let bins = binaries();
    let out = out_dir("attacker");
    let key = out.join("link.key");
    let (st, text) = run_to_end(
        &bins.join("ground"),
        &["keygen", &key.display().to_string()],
        Duration::from_secs(20),
    );
    assert!(st.success(), "keygen: {text}");
    let key_s = key.display().to_string();
    let capture = out.join("capture");
    let sock: PathBuf = out.join("inject.sock");
    let scenario = workspace_root()
        .join("tests/scenarios/e2e-smoke.toml")
        .display()
        .to_string();
    let pose = format!("127.0.0.1:{}", free_port());
    let serve_args = vec![
        s("serve"),
        s("--scenario"),
        scenario.clone(),
        s("--profile"),
        s("lab"),
        // No random loss: the vehicle must accept exactly what the ground sent, no more.
        s("--no-random-faults"),
        s("--ground-pose"),
        pose.clone(),
        s("--motor-bind"),
        s("127.0.0.1:0"),
        s("--key"),
        key_s.clone(),
        s("--capture"),
        capture.display().to_string(),
        s("--inject"),
        sock.display().to_string(),
        s("--info-json"),
        out.join("info.json").display().to_string(),
        s("--out"),
        out.join("report").display().to_string(),
    ];
    let mut serve = Proc::spawn(&bins.join("sim-link"), &serve_args, &out, "sim-link");
    let info = wait_json(&out.join("info.json"), &mut serve, Duration::from_secs(20));
    let field = |k: &str| info[k].as_str().expect(k).to_owned();
    assert!(field("onboard_cmd").contains("--key"), "{info}");
    let mut onboard = Proc::spawn(
        &bins.join("onboard"),
        &[
            onboard_sim_args(&info),
            vec![
                s("--key"),
                key_s.clone(),
                // Its link counters once a second: what the test waits on.
                s("--stats-every"),
                s("1"),
            ],
        ]
        .concat(),
        &out,
        "onboard",
    );
    onboard.wait_line("rt-loop: SCHED_FIFO", Duration::from_secs(20));
    let csv = out.join("telemetry.csv");
    let summary = out.join("ground.json");
    let mut ground = Proc::spawn(
        &bins.join("ground"),
        &[
            s("--serial"),
            field("ground_tty"),
            s("--baud"),
            s("57600"),
            s("--pose"),
            s("sim"),
            s("--pose-bind"),
            pose,
            s("--scenario"),
            scenario,
            s("--telemetry-csv"),
            csv.display().to_string(),
            s("--summary-json"),
            summary.display().to_string(),
            s("--key"),
            key_s,
        ],
        &out,
        "ground",
    );

    // In flight, past the peak of the lateral manoeuvre (3-8 s): replay 50 of its setpoints. The
    // capture is written as the bytes pass (the telemetry CSV is buffered): mission time 6 s is
    // the 300th setpoint after the first arm command (the mission clock starts at the arm).
    // (wait_file hands its check the text of a file: given info.json, it re-reads the binary
    // capture itself at each try.)
    let t_inject = wait_file(
        &out.join("info.json"),
        &mut ground,
        Duration::from_secs(40),
        |_| {
            let bytes = std::fs::read(capture.join("uplink.bin")).ok()?;
            let up = frames(&bytes);
            let arm = up.iter().position(|f| {
                f.ty == MessageType::Command && f.bytes[AUTH_HEADER_LEN] == CommandKind::Arm.code()
            })?;
            let n = up[arm..]
                .iter()
                .filter(|f| f.ty == MessageType::Setpoint)
                .count();
            (n >= 300).then_some(n as f64 / 50.0)
        },
    );
    assert!(ground.running() && onboard.running());
    let up = frames(&std::fs::read(capture.join("uplink.bin")).expect("uplink capture"));
    let setpoints: Vec<&Captured> = up
        .iter()
        .filter(|f| f.ty == MessageType::Setpoint)
        .collect();
    let peak = (0..setpoints.len())
        .max_by(|&a, &b| tilt(&setpoint(setpoints[a])).total_cmp(&tilt(&setpoint(setpoints[b]))))
        .expect("setpoints captured");
    let from = peak.saturating_sub(25).min(setpoints.len() - 50);
    let manoeuvre: Vec<Captured> = setpoints[from..from + 50]
        .iter()
        .map(|f| (*f).clone())
        .collect();
    let peak_tilt = tilt(&setpoint(setpoints[peak]));
    assert!(
        peak_tilt > 0.05,
        "the captured manoeuvre tilts {peak_tilt} rad"
    );
    let down = frames(&std::fs::read(capture.join("downlink.bin")).expect("downlink capture"));
    let telemetry: Vec<Captured> = down
        .iter()
        .filter(|f| f.ty == MessageType::Telemetry)
        .take(10)
        .cloned()
        .collect();
    assert_eq!(telemetry.len(), 10);
    let mark = onboard.mark();
    inject(&sock, b'D', &concat(&telemetry));
    for f in &manoeuvre {
        inject(&sock, b'U', &f.bytes);
        // The attack's rate (the ground's setpoint rate), not a wait for anything.
        std::thread::sleep(Duration::from_millis(20));
    }
    let line = onboard.wait_line_after(mark, "replays 50 ", Duration::from_secs(10));
    assert!(count(&line, "frames") > 0, "{line}");

    // The ground finishes its mission (lands, disarms) and exits.
    expect_exit_0(&mut ground, Duration::from_secs(60));
    onboard.wait_line("-> Disarmed", Duration::from_secs(10));
    let g = read_json(&summary);
    assert_eq!(g["phase"], "done", "{g}");

    // After landing: the flight's last 25 setpoints and every arm command it sent, replayed.
    let up = frames(&std::fs::read(capture.join("uplink.bin")).expect("uplink capture"));
    let arms: Vec<Captured> = up
        .iter()
        .filter(|f| {
            f.ty == MessageType::Command && f.bytes[AUTH_HEADER_LEN] == CommandKind::Arm.code()
        })
        .cloned()
        .collect();
    assert!(!arms.is_empty(), "no arm command captured");
    let all: Vec<&Captured> = up
        .iter()
        .filter(|f| f.ty == MessageType::Setpoint)
        .collect();
    let last: Vec<Captured> = all[all.len() - 25..].iter().map(|f| (*f).clone()).collect();
    let mut burst = concat(&last);
    burst.extend(concat(&arms));
    let replayed = 50 + 25 + arms.len() as u64;
    let mark = onboard.mark();
    inject(&sock, b'U', &burst);
    onboard.wait_line_after(
        mark,
        &format!("replays {replayed} "),
        Duration::from_secs(10),
    );

    // Downgrade: unauthenticated setpoint, arm and kill frames, valid version-1 frames all.
    let mut v1 = Vec::new();
    let mut frame = [0u8; protocol::MAX_FRAME_LEN];
    let msgs = [
        Message::Setpoint(setpoint(&manoeuvre[0])),
        Message::Command(Command {
            kind: CommandKind::Arm,
        }),
        Message::Command(Command {
            kind: CommandKind::Kill,
        }),
    ];
    for (seq, m) in msgs.iter().enumerate() {
        let n = protocol::encode(m, seq as u8, &mut frame).expect("encode");
        v1.extend_from_slice(&frame[..n]);
    }
    let mark = onboard.mark();
    inject(&sock, b'U', &v1);
    onboard.wait_line_after(mark, "downgrades 3 ", Duration::from_secs(10));

    onboard.signal(Signal::SIGINT);
    expect_exit_0(&mut onboard, Duration::from_secs(10));
    serve.signal(Signal::SIGINT);
    expect_exit_0(&mut serve, Duration::from_secs(60));

    // The vehicle's own account: every replay and downgrade counted, nothing else went wrong, and
    // it accepted exactly the setpoints the ground sent.
    let log = onboard.log_text();
    let exit = log
        .lines()
        .find(|l| l.contains("onboard: link (authenticated)"))
        .expect("the exit summary");
    eprintln!("attacker: onboard exit summary: {exit}");
    assert_eq!(count(exit, "replays"), replayed, "{exit}");
    assert_eq!(count(exit, "downgrades"), 3, "{exit}");
    for k in [
        "lost",
        "crc_errors",
        "malformed",
        "mac_failures",
        "reorders",
    ] {
        assert_eq!(count(exit, k), 0, "{k}: {exit}");
    }
    assert_eq!(
        count(exit, "setpoints"),
        num(&g, &["setpoints_sent"]),
        "the vehicle accepted other setpoints than the ground's: {exit} / {g}"
    );
    assert_eq!(log.matches("Disarmed -> Armed").count(), 1, "{log}");
    assert_eq!(log.matches("command Arm").count(), 1, "{log}");
    assert!(!log.contains("command Kill"), "{log}");
    // The ground heard of the in-flight replays from the vehicle (LinkStatus, 1 Hz), and refused
    // the replayed telemetry itself.
    let vl = &g["vehicle_link"];
    assert_eq!(num(vl, &["replays"]), 50, "{g}");
    for k in [
        "downgrades",
        "mac_failures",
        "crc_errors",
        "malformed",
        "lost",
        "reorders",
    ] {
        assert_eq!(num(vl, &[k]), 0, "{k}: {g}");
    }
    assert!(
        ground.log_text().contains("vehicle_link: frames"),
        "{}",
        ground.log_text()
    );
    assert_eq!(num(&g, &["downlink", "replays"]), 10, "{g}");
    assert_eq!(num(&g, &["downlink", "mac_failures"]), 0, "{g}");

    // The simulator's view: the bursts went out whole, its receive taps judged them as the daemons
    // did, and the vehicle's reported state never left disarmed after the landing.
    let report = |f: &str| out.join("report").join(f);
    let link = read_json(&report("link.json"));
    let l = &link["link"];
    assert_eq!(num(l, &["uplink", "injected_bursts"]), 52, "{l}");
    assert_eq!(num(l, &["downlink", "injected_bursts"]), 1, "{l}");
    assert_eq!(num(l, &["uplink", "bytes_not_taken"]), 0, "{l}");
    assert_eq!(num(l, &["uplink", "received", "replays"]), replayed, "{l}");
    assert_eq!(num(l, &["uplink", "received", "downgrades"]), 3, "{l}");
    assert_eq!(num(l, &["downlink", "received", "replays"]), 10, "{l}");
    let states = l["vehicle_states"].as_array().expect("states");
    // Arming events, not armed records: a failsafe stage change while armed (a scheduling stall of
    // the link on a loaded machine) adds a record with arm = "armed" but is not a second arming.
    let armings = states
        .windows(2)
        .filter(|w| w[0]["arm"] != "armed" && w[1]["arm"] == "armed")
        .count()
        + usize::from(states.first().is_some_and(|s| s["arm"] == "armed"));
    assert_eq!(armings, 1, "{states:?}");
    assert_eq!(
        states.last().map(|s| &s["arm"]),
        Some(&Value::from("disarmed"))
    );

    // The flight: tracking through the in-flight replay as good as before it.
    let m = read_json(&report("metrics.json"));
    assert_eq!(m["crashed"], false, "{m}");
    let smp = Samples::load(&report("samples.csv"));
    let before = mae_xi_between(&smp, 1.0, t_inject);
    let during = mae_xi_between(&smp, t_inject, t_inject + 1.5);
    // Attitude over the replay against the reference's own demand: the replayed frames asked for
    // up to `peak_tilt`.
    let (phi, theta) = (smp.col("phi_rad"), smp.col("theta_rad"));
    let tilt_during = smp
        .between(t_inject, t_inject + 1.5)
        .iter()
        .map(|r| r[phi].abs().max(r[theta].abs()))
        .fold(0.0, f64::max);
    eprintln!(
        "attacker: manoeuvre peak tilt {peak_tilt:.3} rad replayed at mission {t_inject:.1} s; \
         MAE ξ before {:.1} mm, over the 1.5 s after {:.1} mm, max tilt then {tilt_during:.3} rad; \
         {} arm frames replayed",
        before * 1e3,
        during * 1e3,
        arms.len()
    );
    // Measured 4.4 and 5.0 mm (9 mm over the take-off and the start of the manoeuvre before it):
    // the vehicle kept tracking the live setpoints through the replay.
    assert!(
        during < 0.0075,
        "MAE ξ after the replay {:.1} mm",
        during * 1e3
    );
}

#[test]
fn an_injection_path_that_is_not_a_socket_is_refused_at_start() {
    let out = out_dir("attacker-bad");
    let file = out.join("not-a-socket");
    std::fs::write(&file, "keep me\n").expect("file");
    let (st, text) = run_to_end(
        &binaries().join("sim-link"),
        &[
            "serve",
            "--inject",
            &file.display().to_string(),
            "--out",
            &out.join("report").display().to_string(),
        ],
        Duration::from_secs(20),
    );
    assert!(!st.success(), "{text}");
    assert!(text.contains("not a socket"), "{text}");
    assert!(!text.contains("panicked"), "{text}");
    assert_eq!(
        std::fs::read_to_string(&file).expect("still there"),
        "keep me\n"
    );
}
