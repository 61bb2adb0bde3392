//! The ground daemon paused mid-flight (SIGSTOP for 1 s, then SIGCONT), as a process: it survives
//! (no EINTR death), logs the pause, drops the poses queued during it instead of flying them as
//! current, finishes the mission and writes a summary that counts the pause (issue 10).
//!
//! Waits are on events (a line, a file, an exit). The one timed thing is the fault itself: the
//! 1 s the process stays stopped.

use std::time::Duration;

use e2e_tests::{flight_lock, read_json};
use nix::sys::signal::Signal;

mod ground_rig;
use ground_rig::{Flight, exit_0};

#[test]
fn a_stopped_and_continued_ground_survives_logs_the_pause_and_drops_the_stale_poses() {
    let _one_at_a_time = flight_lock();
    let mut f = Flight::start("ground-pause", true);
    let mut ground = f.ground("ground", "ground.json");
    f.wait_flying(&mut ground, 3.0);
    ground.signal(Signal::SIGSTOP);
    std::thread::sleep(Duration::from_secs(1));
    ground.signal(Signal::SIGCONT);
    ground.wait_line("the ground was paused for", Duration::from_secs(10));
    // It survives and finishes the mission by itself.
    exit_0(&mut ground, Duration::from_secs(60));
    let g = read_json(&f.out.join("ground.json"));
    assert_eq!(g["phase"], "done", "{g}");
    assert_eq!(g["pauses"]["pauses"], 1, "{g}");
    // Measured 1006 ms (real time: the stop plus the signal delivery, wider on a loaded machine).
    let longest = g["pauses"]["longest_ms"].as_f64().expect("longest_ms");
    assert!((990.0..1500.0).contains(&longest), "{g}");
    // 1 s of 100 Hz poses were queued; they are dropped, not flown (measured 101), and the filter
    // restarts from the first live one.
    let dropped = g["pauses"]["poses_dropped"]
        .as_f64()
        .expect("poses_dropped");
    assert!((90.0..=150.0).contains(&dropped), "{g}");
    assert!(g["pose_filter"]["resets"].as_f64() >= Some(1.0), "{g}");
    assert!(g["telemetry_csv_error"].is_null(), "{g}");
    assert!(
        !ground.log_text().contains("Interrupted"),
        "{}",
        ground.log_text()
    );
    f.onboard.signal(Signal::SIGINT);
    exit_0(&mut f.onboard, Duration::from_secs(10));
    exit_0(&mut f.serve, Duration::from_secs(60));
    let m = read_json(&f.out.join("report").join("metrics.json"));
    assert_eq!(m["crashed"], false, "{m}");
}
