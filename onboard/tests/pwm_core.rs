//! The sysfs PWM backend against a model of the kernel's PWM core (tests/support/fake_pwm.rs):
//! bring-up order on a fresh export (period 0, permissions late), on a channel left enabled with
//! an inverted polarity and a duty longer than the new period, outputs enabled only when pulses
//! are needed, and the ESC pulse semantics on the wire.

mod support;

use std::path::PathBuf;
use std::time::Duration;

use onboard::backend::Motors;
use onboard::backend::linux::{PwmConfig, SysfsPwmMotors};
use onboard::esc::{EscConfig, EscOutputs};
use support::fake_pwm::{Chan, FakePwmChip};

fn root() -> PathBuf {
    PathBuf::from("/fake-sys")
}

fn cfg(esc: EscConfig) -> PwmConfig {
    PwmConfig {
        sysfs_root: root(),
        chip: 0,
        channels: [0, 1, 2, 3],
        period_ns: 2_500_000,
        esc: EscOutputs::resolve(&esc, 1_000_000, 2_000_000, 2_500_000).expect("valid"),
        permission_wait: Duration::from_millis(500),
    }
}

fn attr(ch: u32, a: &str) -> PathBuf {
    root().join(format!("class/pwm/pwmchip0/pwm{ch}/{a}"))
}

/// The model refuses what the kernel refuses: the old order (duty before period) on a fresh
/// channel, duty above period, polarity while enabled.
#[test]
fn the_model_enforces_the_core_rules() {
    let chip = FakePwmChip::new(&root(), 4, Duration::ZERO);
    let fs = chip.fs();
    fs.write(&root().join("class/pwm/pwmchip0/export"), "0\n")
        .expect("export");
    let e = fs.write(&root().join("class/pwm/pwmchip0/export"), "0\n");
    assert_eq!(e.expect_err("twice").raw_os_error(), Some(libc_ebusy()));
    // Period 0 after export: even duty 0 and enable are EINVAL.
    for (a, v) in [
        ("duty_cycle", "1000000"),
        ("duty_cycle", "0"),
        ("enable", "1"),
    ] {
        let e = fs.write(&attr(0, a), v).expect_err("period 0");
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput, "{a}={v}");
    }
    fs.write(&attr(0, "period"), "2500000").expect("period");
    let e = fs
        .write(&attr(0, "duty_cycle"), "2500001")
        .expect_err("duty > period");
    assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
    fs.write(&attr(0, "duty_cycle"), "1000000").expect("duty");
    let e = fs
        .write(&attr(0, "period"), "900000")
        .expect_err("period < duty");
    assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
    fs.write(&attr(0, "enable"), "1").expect("enable");
    let e = fs
        .write(&attr(0, "polarity"), "inversed")
        .expect_err("while enabled");
    assert_eq!(e.raw_os_error(), Some(libc_ebusy()));
    let e = fs.write(&root().join("class/pwm/pwmchip0/export"), "4\n");
    assert_eq!(
        e.expect_err("npwm 4").kind(),
        std::io::ErrorKind::InvalidInput
    );
}

fn libc_ebusy() -> i32 {
    nix::errno::Errno::EBUSY as i32
}

#[test]
fn fresh_export_waits_for_udev_and_sets_period_before_duty_and_stays_disabled() {
    // A driver without get_state (period 0 after export) and udev taking 40 ms.
    let chip = FakePwmChip::new(&root(), 8, Duration::from_millis(40));
    let t0 = std::time::Instant::now();
    let mut m = SysfsPwmMotors::open_with(&cfg(EscConfig::default()), chip.fs()).expect("opens");
    assert!(t0.elapsed() >= Duration::from_millis(40), "waited for udev");
    let log = chip.log();
    assert!(
        log.iter().all(|l| !l.contains('!')),
        "nothing refused after the wait: {log:#?}"
    );
    // Per channel: export, period, stop pulse; nothing enabled, no polarity write (already normal).
    for ch in 0..4 {
        let mine: Vec<&String> = log
            .iter()
            .filter(|l| l.starts_with(&format!("pwm{ch}/")) || **l == format!("export={ch}"))
            .collect();
        assert_eq!(
            mine,
            [
                &format!("export={ch}"),
                &format!("pwm{ch}/period=2500000"),
                &format!("pwm{ch}/duty_cycle=1000000"),
            ],
            "{log:#?}"
        );
        let c = chip.channel(ch).expect("exported");
        assert!(!c.enabled, "outputs stay off until the loop needs pulses");
    }
    assert!(!m.enabled());

    // Disarmed (default: no pulses): nothing is written, outputs stay disabled.
    chip.clear_log();
    m.write(&[0.7; 4], false, Duration::ZERO);
    assert!(chip.log().is_empty(), "{:?}", chip.log());
    // Armed: pulses first, then enable (an ESC never sees an enabled output with a stale pulse).
    m.write(&[0.0, 0.5, 1.0, f64::NAN], true, Duration::ZERO);
    let log = chip.log();
    assert_eq!(
        log,
        [
            "pwm0/duty_cycle=1050000",
            "pwm1/duty_cycle=1500000",
            "pwm2/duty_cycle=2000000",
            "pwm3/duty_cycle=1050000",
            "pwm0/enable=1",
            "pwm1/enable=1",
            "pwm2/enable=1",
            "pwm3/enable=1",
        ]
    );
    // Disarm: stop pulse, then disable; later disarmed ticks write nothing.
    chip.clear_log();
    m.write(&[0.0; 4], false, Duration::ZERO);
    m.write(&[0.0; 4], false, Duration::ZERO);
    assert_eq!(chip.log().len(), 8, "{:?}", chip.log());
    assert!(
        chip.log()[..4]
            .iter()
            .all(|l| l.ends_with("duty_cycle=1000000"))
    );
    assert!(chip.log()[4..].iter().all(|l| l.ends_with("enable=0")));
    assert!((0..4).all(|ch| !chip.channel(ch).expect("ch").enabled));
    assert_eq!(m.write_errors(), 0);
    // The chip is locked while the backend lives.
    let e = SysfsPwmMotors::open_with(&cfg(EscConfig::default()), chip.fs()).expect_err("busy");
    assert!(e.to_string().contains("in use"), "{e}");
    drop(m);
    SysfsPwmMotors::open_with(&cfg(EscConfig::default()), chip.fs()).expect("lock released");
}

#[test]
fn a_channel_left_enabled_inversed_with_a_long_duty_is_brought_up_without_einval() {
    let chip = FakePwmChip::new(&root(), 4, Duration::ZERO);
    // A previous user: 50 Hz, 15 ms duty (longer than our 2.5 ms period), inversed, running.
    for ch in 0..4 {
        chip.set_channel(ch, Chan::left_over(20_000_000, 15_000_000, true, true));
    }
    let m = SysfsPwmMotors::open_with(&cfg(EscConfig::default()), chip.fs()).expect("opens");
    let log = chip.log();
    assert!(log.iter().all(|l| !l.contains('!')), "{log:#?}");
    assert_eq!(
        log.iter()
            .filter(|l| l.starts_with("pwm2/"))
            .collect::<Vec<_>>(),
        [
            "pwm2/enable=0",
            "pwm2/duty_cycle=0",
            "pwm2/period=2500000",
            "pwm2/duty_cycle=1000000",
            "pwm2/polarity=normal",
        ]
    );
    assert!(
        !log.iter().any(|l| l.starts_with("export")),
        "already exported"
    );
    let c = chip.channel(2).expect("ch");
    assert_eq!(
        (c.period, c.duty, c.inversed, c.enabled),
        (2_500_000, 1_000_000, false, false)
    );
    drop(m);
}

#[test]
fn permissions_that_never_appear_and_missing_channels_are_named() {
    let chip = FakePwmChip::new(&root(), 4, Duration::from_secs(60));
    let mut c = cfg(EscConfig::default());
    c.permission_wait = Duration::from_millis(30);
    let t0 = std::time::Instant::now();
    let e = SysfsPwmMotors::open_with(&c, chip.fs()).expect_err("udev never ran");
    let waited = t0.elapsed();
    assert!(
        waited >= Duration::from_millis(30) && waited < Duration::from_secs(2),
        "{waited:?}"
    );
    let msg = e.to_string();
    assert!(msg.contains("pwm0/enable") && msg.contains("udev"), "{msg}");

    let chip = FakePwmChip::new(&root(), 3, Duration::ZERO);
    let e = SysfsPwmMotors::open_with(&cfg(EscConfig::default()), chip.fs()).expect_err("npwm 3");
    assert!(
        e.to_string().contains("motor 4") && e.to_string().contains("npwm = 3"),
        "{e}"
    );
}

#[test]
fn a_disarmed_pulse_enables_the_outputs_at_the_first_tick_and_the_stop_plan_names_the_files() {
    let chip = FakePwmChip::new(&root(), 4, Duration::ZERO);
    let esc = EscConfig {
        disarmed_pulse_ns: 900_000,
        idle: 0.1,
        pulse_min_ns: Some([1_000_000, 1_100_000, 1_000_000, 1_000_000]),
        pulse_max_ns: None,
    };
    let mut m = SysfsPwmMotors::open_with(&cfg(esc), chip.fs()).expect("opens");
    // Brought up at the disarmed pulse, still disabled until the loop's first write.
    assert_eq!(chip.channel(1).expect("ch").duty, 900_000);
    assert!(!chip.channel(1).expect("ch").enabled);
    m.write(&[0.0; 4], false, Duration::ZERO);
    assert!((0..4).all(|ch| chip.channel(ch).expect("ch").enabled));
    m.write(&[0.0; 4], true, Duration::ZERO);
    // Motor 2: 1100..2000 µs with a 10 % idle = 1190 µs.
    assert_eq!(chip.channel(1).expect("ch").duty, 1_190_000);
    m.stop();
    assert_eq!(chip.channel(1).expect("ch").duty, 900_000);
    let plan = m.stop_plan().expect("files");
    assert_eq!(plan.pulses[1], (attr(1, "duty_cycle"), 900_000));
    assert_eq!(plan.disables[3], attr(3, "enable"));
    drop(m);
    assert!((0..4).all(|ch| !chip.channel(ch).expect("ch").enabled));
}
