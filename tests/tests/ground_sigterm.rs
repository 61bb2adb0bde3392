//! SIGTERM to the ground mid-flight, as a process (issue 10): it lands the vehicle, exits 0, and its
//! telemetry CSV holds every row its summary counts (flushed on this exit path too).
//!
//! Waits are on events (a line, a file, an exit).

use std::time::Duration;

use e2e_tests::{flight_lock, read_json};
use nix::sys::signal::Signal;

mod ground_rig;
use ground_rig::{Flight, exit_0};

#[test]
fn sigterm_lands_and_loses_no_telemetry_row() {
    let _one_at_a_time = flight_lock();
    let mut f = Flight::start("ground-sigterm", true);
    let mut ground = f.ground("ground", "ground.json");
    f.wait_flying(&mut ground, 3.0);
    ground.signal(Signal::SIGTERM);
    exit_0(&mut ground, Duration::from_secs(30));
    let g = read_json(&f.out.join("ground.json"));
    assert_eq!(g["phase"], "done", "{g}");
    assert_eq!(g["interrupted"], true, "{g}");
    assert!(g["telemetry_csv_error"].is_null(), "{g}");
    let rows = std::fs::read_to_string(&f.csv)
        .expect("csv")
        .lines()
        .count()
        - 1;
    assert_eq!(Some(rows as u64), g["telemetry_csv_rows"].as_u64(), "{g}");
    assert_eq!(Some(rows as u64), g["telemetry_received"].as_u64(), "{g}");
    assert!(
        ground.log_text().contains("Land acknowledged"),
        "{}",
        ground.log_text()
    );
    f.onboard.signal(Signal::SIGINT);
    exit_0(&mut f.onboard, Duration::from_secs(10));
    exit_0(&mut f.serve, Duration::from_secs(60));
}
