//! The onboard daemon paused mid-flight (SIGSTOP for 200 ms, then SIGCONT), as a process: issue
//! 10's "onboard SIGSTOP 200 ms" row ("199 deadlines skipped, no burst; 0.26 m drop; the stall
//! visible only in the INFO stats line"). The loop skips the missed deadlines (no burst of dt ≈ 0
//! steps), the stall is logged at WARN the moment the loop runs again and counted in the exit
//! summary, and the mission goes on.
//!
//! Waits are on events (a line, a file, an exit). The one timed thing is the fault itself: the
//! 200 ms the process stays stopped.

use std::time::Duration;

use e2e_tests::{flight_lock, read_json};
use nix::sys::signal::Signal;

mod ground_rig;
use ground_rig::{Flight, exit_0};

/// The length [ms] of the first stall of at least `min_ms` logged after byte `from`.
fn stall_at_least(p: &e2e_tests::Proc, mut from: usize, min_ms: f64) -> f64 {
    const NEEDLE: &str = "the control loop stalled for ";
    loop {
        let line = p.wait_line_after(from, NEEDLE, Duration::from_secs(10));
        let ms: f64 = line
            .split(NEEDLE)
            .nth(1)
            .and_then(|r| r.split(" ms").next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no duration in {line:?}"));
        if ms >= min_ms {
            return ms;
        }
        let text = p.log_text();
        from = text[from..]
            .find(&line)
            .map_or(text.len(), |i| from + i + line.len());
    }
}

#[test]
fn a_stopped_and_continued_onboard_logs_the_stall_and_the_mission_goes_on() {
    let _one_at_a_time = flight_lock();
    let mut f = Flight::start("onboard-pause", true);
    let mut ground = f.ground("ground", "ground.json");
    f.wait_flying(&mut ground, 3.0);
    let before = f.onboard.mark();
    f.onboard.signal(Signal::SIGSTOP);
    std::thread::sleep(Duration::from_millis(200));
    f.onboard.signal(Signal::SIGCONT);
    // Measured "… stalled for 201 ms (200 deadlines skipped, …": the stop plus the signal delivery.
    // A loaded machine adds stalls of its own (10–20 ms seen in CI): the first one of at least the
    // stop's length is the stop.
    let ms = stall_at_least(&f.onboard, before, 190.0);
    assert!(ms < 600.0, "stalled for {ms} ms");
    exit_0(&mut ground, Duration::from_secs(60));
    let g = read_json(&f.out.join("ground.json"));
    assert_eq!(g["phase"], "done", "{g}");
    f.onboard.signal(Signal::SIGINT);
    exit_0(&mut f.onboard, Duration::from_secs(10));
    let log = f.onboard.log_text();
    let summary = log
        .lines()
        .find(|l| l.contains("onboard: stopped, motors off."))
        .unwrap_or_else(|| panic!("no exit summary:\n{log}"));
    // At least this stall; a loaded machine may add its own.
    let stalls: u64 = summary
        .split("stalls ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no stall count in {summary:?}"));
    assert!(stalls >= 1, "{summary}");
    exit_0(&mut f.serve, Duration::from_secs(60));
    let m = read_json(&f.out.join("report").join("metrics.json"));
    assert_eq!(m["crashed"], false, "{m}");
    // The simulated ESCs stop 50 ms after the last command (sim-link's MOTOR_TIMEOUT, as the
    // motor watchdog stops a real vehicle's), so the vehicle falls for ≈ 150 ms and catches itself
    // when the loop runs again: measured 0.259 m off the reference at worst (issue 10: 0.26 m).
    let worst = m["max_excursion_m"].as_f64().expect("max_excursion_m");
    assert!(worst < 0.3, "{m}");
}
