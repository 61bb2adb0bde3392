//! Motor test and ESC calibration against the model of the PWM core: the propellers-off interlock,
//! the throttle cap, the pulse sequence on the wire, the lock against a running daemon, and the
//! outputs disabled on every way out.

mod support;

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use onboard::backend::linux::{PwmConfig, SysfsPwmMotors};
use onboard::bench_tools::{BenchError, MotorTest, esc_calibrate, motor_test};
use onboard::esc::{EscConfig, EscOutputs};
use support::fake_pwm::FakePwmChip;

fn cfg() -> PwmConfig {
    PwmConfig {
        sysfs_root: PathBuf::from("/fake-sys"),
        chip: 0,
        channels: [0, 1, 2, 3],
        period_ns: 2_500_000,
        esc: EscOutputs::resolve(&EscConfig::default(), 1_000_000, 2_000_000, 2_500_000)
            .expect("valid"),
        permission_wait: Duration::from_millis(100),
    }
}

fn test(motor: Option<usize>, throttle: f64, props_off: bool) -> MotorTest {
    MotorTest {
        motor,
        throttle,
        seconds: 0.02,
        esc_arm_s: 0.0,
        props_off,
    }
}

/// Duty writes of the log, as (channel, pulse).
fn duties(chip: &FakePwmChip) -> Vec<(u32, u64)> {
    chip.log()
        .iter()
        .filter_map(|l| {
            let (ch, rest) = l.strip_prefix("pwm")?.split_once("/duty_cycle=")?;
            Some((ch.parse().ok()?, rest.parse().ok()?))
        })
        .collect()
}

#[test]
fn motor_test_needs_props_off_caps_throttle_and_spins_only_the_chosen_motor() {
    let chip = FakePwmChip::new(&PathBuf::from("/fake-sys"), 4, Duration::ZERO);
    let never = || false;
    let mut out = Vec::new();
    for (t, want) in [
        (test(Some(2), 0.1, false), "--props-off"),
        (test(Some(2), 0.5, true), "--throttle"),
        (test(Some(5), 0.1, true), "--motor 5"),
    ] {
        let e = motor_test(&cfg(), chip.fs(), &t, &never, &mut out).expect_err("refused");
        assert!(
            matches!(e, BenchError::Refused(_)) && e.to_string().contains(want),
            "{e}"
        );
    }
    assert!(chip.log().is_empty(), "refused before touching any output");

    motor_test(
        &cfg(),
        chip.fs(),
        &test(Some(3), 0.2, true),
        &never,
        &mut out,
    )
    .expect("runs");
    let d = duties(&chip);
    // Motor 3 (channel 2) at 20 % = 1200 µs, the others only ever at the stop pulse.
    assert!(d.contains(&(2, 1_200_000)), "{d:?}");
    assert!(
        d.iter()
            .filter(|(ch, _)| *ch != 2)
            .all(|&(_, p)| p == 1_000_000),
        "{d:?}"
    );
    assert_eq!(d.last(), Some(&(3, 1_000_000)));
    assert!(
        (0..4).all(|ch| !chip.channel(ch).expect("ch").enabled),
        "disabled at the end"
    );
    let text = String::from_utf8(out).expect("utf8");
    assert!(text.contains("motor 3 at 20 %"), "{text}");
}

#[test]
fn motor_test_stops_on_ctrl_c_and_refuses_while_the_daemon_holds_the_chip() {
    let chip = FakePwmChip::new(&PathBuf::from("/fake-sys"), 4, Duration::ZERO);
    let daemon = SysfsPwmMotors::open_with(&cfg(), chip.fs()).expect("daemon's outputs");
    let e = motor_test(
        &cfg(),
        chip.fs(),
        &test(None, 0.1, true),
        &|| false,
        &mut Vec::new(),
    )
    .expect_err("locked");
    assert!(e.to_string().contains("in use"), "{e}");
    drop(daemon);

    let mut t = test(None, 0.1, true);
    t.seconds = 5.0;
    let t0 = std::time::Instant::now();
    let e = motor_test(
        &cfg(),
        chip.fs(),
        &t,
        &|| t0.elapsed() > Duration::from_millis(30),
        &mut Vec::new(),
    )
    .expect_err("interrupted");
    assert!(matches!(e, BenchError::Aborted(_)), "{e}");
    assert!(
        t0.elapsed() < Duration::from_secs(2),
        "stopped at once, not after 5 s"
    );
    assert!((0..4).all(|ch| !chip.channel(ch).expect("ch").enabled));
    assert!(chip.channel(0).expect("ch").duty == 1_000_000);
}

#[test]
fn esc_calibration_sends_max_then_min_and_aborts_with_outputs_off_when_input_ends() {
    let chip = FakePwmChip::new(&PathBuf::from("/fake-sys"), 4, Duration::ZERO);
    let mut out = Vec::new();
    let e = esc_calibrate(&cfg(), chip.fs(), false, &mut &b"\n\n\n"[..], &mut out)
        .expect_err("interlock");
    assert!(e.to_string().contains("--props-off"), "{e}");

    esc_calibrate(&cfg(), chip.fs(), true, &mut &b"\n\n\n"[..], &mut out).expect("runs");
    let d: Vec<u64> = duties(&chip)
        .iter()
        .filter(|(ch, _)| *ch == 1)
        .map(|&(_, p)| p)
        .collect();
    // Bring-up stop pulse, full throttle, throttle 0, stop pulse at the end.
    assert_eq!(d, [1_000_000, 2_000_000, 1_000_000, 1_000_000]);
    assert!(!chip.channel(1).expect("ch").enabled);

    chip.clear_log();
    let e = esc_calibrate(&cfg(), chip.fs(), true, &mut &b"\n"[..], &mut out).expect_err("EOF");
    assert!(e.to_string().contains("NOT done"), "{e}");
    assert!(
        !chip.channel(1).expect("ch").enabled,
        "outputs off, full throttle gone"
    );
    assert_eq!(chip.channel(1).expect("ch").duty, 1_000_000);
}

#[test]
fn the_cli_refuses_a_motor_test_without_props_off_with_exit_2() {
    let out = Command::new(env!("CARGO_BIN_EXE_onboard"))
        .args(["motor-test", "--motor", "1"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("remove every propeller"), "{err}");
}
