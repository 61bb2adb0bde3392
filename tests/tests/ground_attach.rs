//! A ground killed mid-flight and a new one started next to the airborne vehicle, as processes (issue
//! 10): the new ground sends nothing before it has heard the vehicle, attaches instead of arming
//! (no pre-arm setpoints to the take-off point, no Arm to an armed vehicle), lands it with the Land
//! command, and writes its telemetry next to the first ground's CSV instead of truncating it.
//!
//! Waits are on events (a line, a file, an exit).

use std::time::Duration;

use e2e_tests::{flight_lock, read_json};
use nix::sys::signal::Signal;

mod ground_rig;
use ground_rig::{Flight, exit_0};

#[test]
fn a_new_ground_attaches_to_the_airborne_vehicle_and_lands_it() {
    let _one_at_a_time = flight_lock();
    let mut f = Flight::start("ground-attach", false);
    let mut first = f.ground("ground-1", "first.json");
    f.wait_flying(&mut first, 3.0);
    first.signal(Signal::SIGKILL);
    assert!(
        first.wait_for(Duration::from_secs(10)).is_some(),
        "ground 1 did not die"
    );
    let first_csv = std::fs::read_to_string(&f.csv).expect("the first ground's csv");
    // The vehicle, without setpoints, is in its failsafe; a new ground comes up next to it.
    let mut second = f.ground("ground-2", "second.json");
    second.wait_line(
        "attached to a vehicle that was already armed",
        Duration::from_secs(20),
    );
    exit_0(&mut second, Duration::from_secs(60));
    let g = read_json(&f.out.join("second.json"));
    assert_eq!(g["attached"], true, "{g}");
    assert_eq!(g["phase"], "done", "{g}");
    // The first ground's rows are untouched; the second's are next to them.
    assert_eq!(std::fs::read_to_string(&f.csv).expect("csv"), first_csv);
    assert_eq!(
        g["telemetry_csv"].as_str(),
        Some(f.out.join("telemetry.1.csv").display().to_string().as_str()),
        "{g}"
    );
    let log = second.log_text();
    assert!(!log.contains("Arm acknowledged"), "{log}");
    f.onboard.signal(Signal::SIGINT);
    exit_0(&mut f.onboard, Duration::from_secs(10));
    let vehicle = f.onboard.log_text();
    // One arm in the whole flight (the first ground's), and the second ground's Land.
    assert_eq!(vehicle.matches("command Arm").count(), 1, "{vehicle}");
    assert!(vehicle.contains("command Land accepted"), "{vehicle}");
    f.serve.signal(Signal::SIGINT);
    exit_0(&mut f.serve, Duration::from_secs(60));
    let m = read_json(&f.out.join("report").join("metrics.json"));
    assert_eq!(m["crashed"], false, "{m}");
}
