//! The onboard daemon killed mid-flight (SIGKILL) and started again, as processes: issue 10's
//! "onboard killed" row ("the ground logged nothing for 10 s; the restarted onboard read 102 stale
//! setpoints from the port buffer"). The ground sees the vehicle link go degraded, then lost, and
//! says so at WARN; the restarted onboard discards what was queued in its port; the ground never
//! arms the new, disarmed vehicle and ends the mission aborted (exit 1).
//!
//! Waits are on events (a line, an exit).

use std::time::{Duration, Instant};

use e2e_tests::{flight_lock, read_json};
use nix::sys::signal::Signal;

mod ground_rig;
use ground_rig::{Flight, exit_0};

#[test]
fn a_killed_onboard_is_seen_by_the_ground_and_a_restarted_one_flies_nothing_stale() {
    let _one_at_a_time = flight_lock();
    let mut f = Flight::start("onboard-killed", false);
    let mut ground = f.ground("ground", "ground.json");
    f.wait_flying(&mut ground, 3.0);
    let killed = Instant::now();
    f.onboard.signal(Signal::SIGKILL);
    assert!(f.onboard.wait_for(Duration::from_secs(10)).is_some());
    // Telemetry comes at 10 Hz: degraded 0.5 s after the last, lost after 2 s of silence.
    ground.wait_line(
        "vehicle link connected -> degraded",
        Duration::from_secs(10),
    );
    ground.wait_line("vehicle link degraded -> lost", Duration::from_secs(10));
    assert!(
        killed.elapsed() < Duration::from_secs(8),
        "{:?}",
        killed.elapsed()
    );
    // The link emulator went on writing setpoints into the dead daemon's port meanwhile.
    let second = f.start_onboard("onboard-2");
    second.wait_line("serial: discarded", Duration::from_secs(5));
    // The new vehicle is disarmed: the ground sees that, lands nothing it has not armed, and ends
    // the mission aborted.
    let status = ground
        .wait_for(Duration::from_secs(60))
        .unwrap_or_else(|| panic!("the ground did not end:\n{}", ground.log_text()));
    assert_eq!(status.code(), Some(1), "{}", ground.log_text());
    let g = read_json(&f.out.join("ground.json"));
    assert_eq!(g["phase"], "aborted", "{g}");
    let mut second = second;
    second.signal(Signal::SIGINT);
    exit_0(&mut second, Duration::from_secs(10));
    let log = second.log_text();
    assert!(!log.contains("-> Armed"), "the new vehicle armed:\n{log}");
    f.serve.signal(Signal::SIGINT);
    exit_0(&mut f.serve, Duration::from_secs(30));
}
