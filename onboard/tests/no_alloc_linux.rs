//! The Linux backends' per-tick paths allocate nothing after construction: sysfs PWM writes
//! (armed, disarmed, the enable/disable transitions), the IIO buffered read (scans waiting, a
//! torn scan, nothing waiting), the motor watchdog's heartbeat and the pre-flight window.

// The counting global allocator (counting_alloc/) implements the unsafe `GlobalAlloc` trait; it only
// forwards to `System`. Nothing in this file is unsafe.
#![allow(unsafe_code)]

mod counting_alloc;

mod support;

use std::fs;
use std::path::PathBuf;
use std::time::Duration;

use onboard::backend::linux::iio_buffer::{IioBufferConfig, IioBufferImu};
use onboard::backend::linux::{AxisMap, PwmConfig, SysfsPwmMotors};
use onboard::backend::{Imu, Motors};
use onboard::esc::{EscConfig, EscOutputs};
use onboard::preflight::{Preflight, PreflightConfig, TickHealth};
use onboard::rt::clock::monotonic_now;
use onboard::watchdog::{Watchdog, WatchdogConfig};
use support::fake_iio_buffer::{FakeIioBuffer, scan, send};

fn counted(what: &str, f: impl FnOnce()) {
    counting_alloc::start();
    f();
    assert_eq!(counting_alloc::stop(), 0, "{what} allocated");
}

fn main() {
    counting_alloc::run(
        "linux_backends_watchdog_and_preflight_do_not_allocate_per_tick",
        linux_backends_watchdog_and_preflight_do_not_allocate_per_tick,
    );
}

fn linux_backends_watchdog_and_preflight_do_not_allocate_per_tick() {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_nanos();
    let root: PathBuf =
        std::env::temp_dir().join(format!("onboard-noalloc-{}-{nanos}", std::process::id()));
    // PWM on plain files.
    let chip = root.join("sys/class/pwm/pwmchip0");
    fs::create_dir_all(&chip).expect("mkdir");
    for ch in 0..4 {
        for a in ["period", "duty_cycle", "enable"] {
            let p = chip.join(format!("pwm{ch}/{a}"));
            fs::create_dir_all(p.parent().expect("parent")).expect("mkdir");
            fs::write(p, "0\n").expect("write");
        }
    }
    let mut motors = SysfsPwmMotors::open(&PwmConfig {
        sysfs_root: root.join("sys"),
        chip: 0,
        channels: [0, 1, 2, 3],
        period_ns: 2_500_000,
        esc: EscOutputs::resolve(&EscConfig::default(), 1_000_000, 2_000_000, 2_500_000)
            .expect("valid"),
        permission_wait: Duration::from_millis(10),
    })
    .expect("pwm");
    let fake = FakeIioBuffer::new(&root);
    let mut imu = IioBufferImu::open(&IioBufferConfig {
        sysfs_root: fake.sys.clone(),
        dev_root: root.join("dev"),
        device: None,
        axes: AxisMap::default(),
        use_mount_matrix: false,
        sample_hz: Some(1000.0),
        attrs: Vec::new(),
        filter_hz: None,
        trigger: None,
        buffer_length: 16,
    })
    .expect("imu");
    let mut w = fake.writer();
    let plan = motors.stop_plan().expect("plan");
    let mut wd = Watchdog::spawn(
        std::path::Path::new(env!("CARGO_BIN_EXE_onboard")),
        &plan,
        &WatchdogConfig {
            timeout_s: 2.0,
            ..WatchdogConfig::default()
        },
        None,
    )
    .expect("watchdog");
    let mut pre = Preflight::new(PreflightConfig::default(), Duration::from_millis(1));
    let t0 = monotonic_now();
    // Scans written outside the counted window (the writer is the test, not the loop).
    let scans: Vec<[u8; 24]> = (0..40)
        .map(|i| {
            scan(
                t0.as_nanos() as i64 + i * 1_000_000,
                [i, 1, 2048],
                [1, i, 0],
            )
        })
        .collect();
    for (i, s) in scans.iter().enumerate() {
        if i % 10 == 9 {
            // A torn scan: half now, the rest with the next batch.
            send(&mut w, &s[..7]);
        } else {
            send(&mut w, s);
        }
        let now = monotonic_now();
        let rest = (i % 10 == 9).then(|| s[7..].to_vec());
        counted("one tick", || {
            let sample = imu.read(now);
            let armed = i % 4 != 0;
            motors.write(&[0.5; 4], armed, now);
            wd.kick().expect("watchdog alive");
            pre.on_tick(
                now,
                &TickHealth {
                    gyro: sample.map(|s| s.gyro),
                    missed: 0,
                    compute: Duration::from_micros(30),
                    motor_faults: motors.faults(),
                    link_open: true,
                    gyro_calibrated: true,
                    battery_v: Some(12.0),
                },
            );
            let _ = pre.check(now);
        });
        if let Some(rest) = rest {
            send(&mut w, &rest);
        }
    }
    let now = monotonic_now();
    counted("a read with nothing waiting", || {
        assert!(imu.read(now).is_some(), "the last completed scan");
        assert!(imu.read(now).is_none());
    });
    assert!(imu.stats().samples >= 35, "{:?}", imu.stats());
    assert_eq!(imu.stats().partial, 4);
    assert_eq!(motors.write_errors(), 0);
    assert!(
        wd.finish(Duration::from_secs(5))
            .is_some_and(|s| s.success())
    );
    drop(motors);
    let _ = fs::remove_dir_all(&root);
}
