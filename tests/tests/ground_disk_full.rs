//! The ground's telemetry CSV on a full disk (`/dev/full`: every write fails with ENOSPC), as a
//! process (issue 10): the flight is unaffected, the failure is logged, recorded in the summary, and
//! the exit code is 1 even though the mission ended done.
//!
//! Waits are on events (a line, an exit).

use std::path::Path;
use std::time::Duration;

use e2e_tests::{flight_lock, read_json};
use nix::sys::signal::Signal;

mod ground_rig;
use ground_rig::{Flight, exit_0};

#[test]
fn a_full_disk_is_in_the_summary_and_the_exit_code() {
    let _one_at_a_time = flight_lock();
    let mut f = Flight::start("ground-disk-full", true);
    let mut ground = f.ground_with_csv("ground", "ground.json", Path::new("/dev/full"));
    // The first flush (after a second of telemetry) fails.
    ground.wait_line("telemetry CSV", Duration::from_secs(30));
    let st = ground
        .wait_for(Duration::from_secs(60))
        .expect("the ground finishes its mission");
    assert_eq!(st.code(), Some(1), "{}", ground.log_text());
    let g = read_json(&f.out.join("ground.json"));
    assert_eq!(g["phase"], "done", "{g}");
    let err = g["telemetry_csv_error"].as_str().unwrap_or_default();
    assert!(err.contains("No space left on device"), "{g}");
    f.onboard.signal(Signal::SIGINT);
    exit_0(&mut f.onboard, Duration::from_secs(10));
    exit_0(&mut f.serve, Duration::from_secs(60));
    let m = read_json(&f.out.join("report").join("metrics.json"));
    assert_eq!(m["crashed"], false, "{m}");
}
