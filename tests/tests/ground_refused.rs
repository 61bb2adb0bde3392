//! A vehicle whose pre-flight check fails refuses the Arm, and the ground says why, as processes:
//! sim-link serve (`lab`, a noisy gyro), the onboard daemon with `preflight.gyro_still_rad_s`
//! below the gyro's noise (a vehicle that is never still), and a ground. The onboard answers the
//! Arm with a refusal naming the check (no accepted-then-disarmed), the ground sends it once,
//! logs "vehicle refused Arm: pre-flight failed: gyro not still", ends `aborted` with exit 1 and
//! the reason in its summary; nothing ever armed.
//!
//! The count of Arms sent is exact because nothing else can make a second one: the radio's random
//! loss is off (`--no-random-faults`) and the ground resends an unanswered command only after 5 s
//! (`link.command_retry_ms`), not the default 100 ms a loaded CI machine's round trip once
//! exceeded (the resend went out before the refusal came back: 2 sent, 1 refused).
//!
//! Waits are on events (a line, an exit).

use std::time::Duration;

use e2e_tests::{flight_lock, read_json};
use nix::sys::signal::Signal;

mod ground_rig;
use ground_rig::{Flight, exit_0};

#[test]
fn a_failed_preflight_check_is_a_refused_arm_and_the_ground_says_why() {
    let _one_at_a_time = flight_lock();
    let mut f = Flight::start_serving("ground-refused", false, &["--no-random-faults"], |config| {
        assert!(config.contains("[preflight]\n"), "{config}");
        // 1e-6 rad/s: far below the lab gyro's noise, so the vehicle is never still.
        config.replacen("[preflight]\n", "[preflight]\ngyro_still_rad_s = 1e-6\n", 1)
    });
    let mut ground = f.ground_with_config(
        "ground",
        "summary.json",
        "[link]\ncommand_retry_ms = 5000\n",
    );
    ground.wait_line(
        "vehicle refused Arm: pre-flight failed: gyro not still",
        Duration::from_secs(30),
    );
    let status = ground
        .wait_for(Duration::from_secs(30))
        .expect("the ground ends after the refusal");
    assert_eq!(status.code(), Some(1), "{}", ground.log_text());
    let log = ground.log_text();
    assert!(
        log.contains("ground: vehicle refused Arm: pre-flight failed: gyro not still: exit 1"),
        "{log}"
    );
    assert!(!log.contains("Arm acknowledged"), "{log}");
    let g = read_json(&f.out.join("summary.json"));
    assert_eq!(g["phase"], "aborted", "{g}");
    assert_eq!(g["abort_reason"], "arm refused by the vehicle", "{g}");
    assert_eq!(g["commands_refused"], 1, "{g}");
    // One Arm sent: a refusal is an answer, not a lost frame.
    assert_eq!(g["commands_sent"], 1, "{g}");
    assert_eq!(g["refusal"]["command"], "Arm", "{g}");
    assert_eq!(g["refusal"]["code"], 0x13, "{g}");
    assert_eq!(
        g["refusal"]["reason"], "pre-flight failed: gyro not still",
        "{g}"
    );
    f.onboard.signal(Signal::SIGINT);
    exit_0(&mut f.onboard, Duration::from_secs(10));
    let vehicle = f.onboard.log_text();
    assert!(
        vehicle.contains("command Arm refused: pre-flight failed: gyro not still: "),
        "{vehicle}"
    );
    // Never armed, not even for a tick: no accepted Arm, no disarm after one.
    assert!(!vehicle.contains("command Arm accepted"), "{vehicle}");
    assert!(
        !vehicle.contains("arm state Disarmed -> Armed"),
        "{vehicle}"
    );
    assert!(!vehicle.contains("armed despite"), "{vehicle}");
    f.serve.signal(Signal::SIGINT);
    exit_0(&mut f.serve, Duration::from_secs(60));
}
