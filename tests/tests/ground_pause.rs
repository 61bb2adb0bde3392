//! The ground daemon paused mid-flight (SIGSTOP for 1 s, then SIGCONT), as a process: it survives
//! (no EINTR death), logs the pause, drops the poses queued during it instead of flying them as
//! current, finishes the mission and writes a summary that counts the pause (issue 10).
//!
//! Waits are on events (a line, a file, an exit). The one timed thing is the fault itself: the
//! 1 s the process stays stopped.

use std::path::PathBuf;
use std::time::Duration;

use e2e_tests::{
    Csv, Proc, binaries, flight_lock, out_dir, read_json, wait_file, wait_json, workspace_root,
};
use nix::sys::signal::Signal;

fn s(v: &str) -> String {
    v.to_owned()
}

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn exit_0(p: &mut Proc, limit: Duration) {
    match p.wait_for(limit) {
        Some(st) if st.success() => {}
        other => panic!("{} ended with {other:?}:\n{}", p.name(), p.log_text()),
    }
}

#[test]
fn a_stopped_and_continued_ground_survives_logs_the_pause_and_drops_the_stale_poses() {
    let _one_at_a_time = flight_lock();
    let bins = binaries();
    let out: PathBuf = out_dir("ground-pause");
    let scenario = workspace_root()
        .join("tests/scenarios/e2e-smoke.toml")
        .display()
        .to_string();
    let pose = format!("127.0.0.1:{}", free_port());
    let mut serve = Proc::spawn(
        &bins.join("sim-link"),
        &[
            s("serve"),
            s("--scenario"),
            scenario.clone(),
            s("--profile"),
            s("lab"),
            s("--ground-pose"),
            pose.clone(),
            s("--motor-bind"),
            s("127.0.0.1:0"),
            s("--info-json"),
            out.join("info.json").display().to_string(),
            s("--out"),
            out.join("report").display().to_string(),
            s("--exit-when-done"),
        ],
        &out,
        "sim-link",
    );
    let info = wait_json(&out.join("info.json"), &mut serve, Duration::from_secs(20));
    let field = |k: &str| info[k].as_str().expect("info.json field").to_owned();
    let mut onboard = Proc::spawn(
        &bins.join("onboard"),
        &[
            s("--config"),
            field("onboard_config"),
            s("--serial"),
            field("vehicle_tty"),
            s("--baud"),
            s("57600"),
            s("--imu"),
            s("sim"),
            s("--motors"),
            s("sim"),
            s("--sim-addr"),
            field("motor_addr"),
            s("--insecure"),
        ],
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
            s("--insecure"),
        ],
        &out,
        "ground",
    );
    // Stop it once the vehicle flies the mission (mission time ≥ 3 s of 10, armed and nominal).
    wait_file(&csv, &mut ground, Duration::from_secs(40), |text| {
        let c = Csv::parse(text)?;
        let (mt, arm, fs) = (c.col("mission_t_s"), c.col("arm"), c.col("failsafe"));
        c.rows().iter().find_map(|row| {
            let t: f64 = row[mt].parse().ok()?;
            (t >= 3.0 && row[arm] == "Armed" && row[fs] == "Nominal").then_some(t)
        })
    });
    ground.signal(Signal::SIGSTOP);
    std::thread::sleep(Duration::from_secs(1));
    ground.signal(Signal::SIGCONT);
    ground.wait_line("the ground was paused for", Duration::from_secs(10));
    // It survives and finishes the mission by itself.
    exit_0(&mut ground, Duration::from_secs(60));
    let g = read_json(&summary);
    assert_eq!(g["phase"], "done", "{g}");
    assert_eq!(g["pauses"]["pauses"], 1, "{g}");
    let longest = g["pauses"]["longest_ms"].as_f64().expect("longest_ms");
    assert!((950.0..2000.0).contains(&longest), "{g}");
    // 1 s of 100 Hz poses were queued; they are dropped, not flown.
    let dropped = g["pauses"]["poses_dropped"]
        .as_f64()
        .expect("poses_dropped");
    assert!(dropped >= 50.0, "{g}");
    assert!(g["telemetry_csv_error"].is_null(), "{g}");
    assert!(
        !ground.log_text().contains("Interrupted"),
        "{}",
        ground.log_text()
    );
    onboard.signal(Signal::SIGINT);
    exit_0(&mut onboard, Duration::from_secs(10));
    exit_0(&mut serve, Duration::from_secs(60));
    let m = read_json(&out.join("report").join("metrics.json"));
    assert_eq!(m["crashed"], false, "{m}");
}
