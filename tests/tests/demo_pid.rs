//! The PID baseline through the real daemons (docs/baseline.md): `sim-link demo --controller pid`
//! starts both with `--controller pid`, the ground confirms the vehicle's controller before arming
//! (parameter 0x0300), and the mission flies to the end and lands.

use e2e_tests::{flight_lock, out_dir, run_demo};

#[test]
fn the_demo_flies_the_pid_cascade_through_both_daemons() {
    let _lock = flight_lock();
    let out = out_dir("demo-pid");
    let (status, output) = run_demo(
        &out,
        &[
            "--controller",
            "pid",
            "--scenario",
            "hover",
            "--profile",
            "lab",
            "--duration",
            "3",
        ],
    );
    assert!(status.success(), "demo failed: {output}");
    let ground = std::fs::read_to_string(out.join("ground.log")).expect("ground log");
    let onboard = std::fs::read_to_string(out.join("onboard.log")).expect("onboard log");
    assert!(ground.contains("controller pid"), "{ground}");
    assert!(onboard.contains("controller pid"), "{onboard}");
    // Armed only after the handshake, then flew the scenario, landed and disarmed.
    for phase in ["phase -> flying", "phase -> landing", "phase -> done"] {
        assert!(ground.contains(phase), "no {phase:?} in {ground}");
    }
    assert!(!ground.contains("not arming"), "{ground}");
}
