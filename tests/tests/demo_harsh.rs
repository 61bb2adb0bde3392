//! `demo --profile harsh` flies as it is, authenticated: before the simulator wrote the setpoint
//! rate the 9 600 baud line carries (25 Hz) and a gyro-still limit above the profile's noise, the
//! ground refused its 50 Hz authenticated setpoints (147 % of the line) and then the vehicle
//! refused every Arm ("gyro not still: 0.105 rad/s"). A 3 s hover: it arms, takes off, lands and
//! both daemons exit 0. Waits are on the demo's exit.

use e2e_tests::{flight_lock, out_dir, run_demo};

#[test]
fn the_harsh_demo_arms_and_flies_authenticated_at_the_rate_its_radio_carries() {
    let _lock = flight_lock();
    let out = out_dir("demo-harsh");
    let (status, output) = run_demo(
        &out,
        &[
            "--scenario",
            "hover",
            "--profile",
            "harsh",
            "--duration",
            "3",
        ],
    );
    assert!(status.success(), "demo failed: {output}");
    let ground = std::fs::read_to_string(out.join("ground.log")).expect("ground log");
    assert!(ground.contains("link authenticated"), "{ground}");
    assert!(!ground.contains("refused Arm"), "{ground}");
    assert!(ground.contains("phase -> flying"), "{ground}");
    let cfg = std::fs::read_to_string(out.join("ground-sim.toml")).expect("ground-sim.toml");
    assert!(cfg.contains("setpoint_hz = 25\n"), "{cfg}");
    // The setpoints went at 25 Hz: the demo's own rate over the flight ("setpoints 24.99 Hz").
    let hz: f64 = output
        .split("setpoints ")
        .nth(1)
        .and_then(|s| s.split(" Hz").next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no setpoint rate in {output}"));
    assert!((hz - 25.0).abs() < 0.5, "{hz} Hz: {output}");
    let onboard = std::fs::read_to_string(out.join("onboard-sim.toml")).expect("onboard-sim.toml");
    assert!(onboard.contains("gyro_still_rad_s = 0.18"), "{onboard}");
}
