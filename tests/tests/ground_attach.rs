//! A ground killed mid-flight and a new one started next to the airborne vehicle, as processes (issue
//! 10): the new ground sends nothing before it has heard the vehicle, attaches instead of arming
//! (no pre-arm setpoints to the take-off point, no Arm to an armed vehicle), lands it with the Land
//! command, and writes its telemetry next to the first ground's CSV instead of truncating it.
//!
//! Waits are on events (a line, a file, an exit).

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
fn a_new_ground_attaches_to_the_airborne_vehicle_and_lands_it() {
    let _one_at_a_time = flight_lock();
    let bins = binaries();
    let out: PathBuf = out_dir("ground-attach");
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
    let ground_args = |summary: &str| {
        vec![
            s("--serial"),
            field("ground_tty"),
            s("--baud"),
            s("57600"),
            s("--pose"),
            s("sim"),
            s("--pose-bind"),
            pose.clone(),
            s("--scenario"),
            scenario.clone(),
            s("--telemetry-csv"),
            csv.display().to_string(),
            s("--summary-json"),
            out.join(summary).display().to_string(),
            s("--insecure"),
        ]
    };
    let mut first = Proc::spawn(
        &bins.join("ground"),
        &ground_args("first.json"),
        &out,
        "ground-1",
    );
    wait_file(&csv, &mut first, Duration::from_secs(40), |text| {
        let c = Csv::parse(text)?;
        let (mt, arm, fs) = (c.col("mission_t_s"), c.col("arm"), c.col("failsafe"));
        c.rows().iter().find_map(|row| {
            let t: f64 = row[mt].parse().ok()?;
            (t >= 3.0 && row[arm] == "Armed" && row[fs] == "Nominal").then_some(t)
        })
    });
    first.signal(Signal::SIGKILL);
    assert!(
        first.wait_for(Duration::from_secs(10)).is_some(),
        "ground 1 did not die"
    );
    let first_csv = std::fs::read_to_string(&csv).expect("the first ground's csv");
    // The vehicle, without setpoints, is in its failsafe; a new ground comes up next to it.
    let mut second = Proc::spawn(
        &bins.join("ground"),
        &ground_args("second.json"),
        &out,
        "ground-2",
    );
    second.wait_line(
        "attached to a vehicle that was already armed",
        Duration::from_secs(20),
    );
    exit_0(&mut second, Duration::from_secs(60));
    let g = read_json(&out.join("second.json"));
    assert_eq!(g["attached"], true, "{g}");
    assert_eq!(g["phase"], "done", "{g}");
    // The first ground's rows are untouched; the second's are next to them.
    assert_eq!(std::fs::read_to_string(&csv).expect("csv"), first_csv);
    assert_eq!(
        g["telemetry_csv"].as_str(),
        Some(out.join("telemetry.1.csv").display().to_string().as_str()),
        "{g}"
    );
    let log = second.log_text();
    assert!(!log.contains("Arm acknowledged"), "{log}");
    onboard.signal(Signal::SIGINT);
    exit_0(&mut onboard, Duration::from_secs(10));
    let vehicle = onboard.log_text();
    // One arm in the whole flight (the first ground's), and the second ground's Land.
    assert_eq!(vehicle.matches("command Arm").count(), 1, "{vehicle}");
    assert!(vehicle.contains("command Land accepted"), "{vehicle}");
    serve.signal(Signal::SIGINT);
    exit_0(&mut serve, Duration::from_secs(60));
    let m = read_json(&out.join("report").join("metrics.json"));
    assert_eq!(m["crashed"], false, "{m}");
}
