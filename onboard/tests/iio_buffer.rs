//! The IIO buffered IMU against a fake device (tests/support/fake_iio_buffer.rs): configuration
//! written and read back, scans decoded with the sensor's timestamps as the sample time, and
//! duplicates, gaps, all-zero and frozen vectors, torn scans and a foreign clock detected.

mod support;

use std::fs;
use std::path::PathBuf;
use std::time::Duration;

use onboard::backend::Imu;
use onboard::backend::linux::AxisMap;
use onboard::backend::linux::iio_buffer::{FROZEN_RUN, IioBufferConfig, IioBufferImu};
use onboard::rt::clock::monotonic_now;
use support::fake_iio_buffer::{FakeIioBuffer, SCAN, scan, send};

struct Tmp(PathBuf);
impl Tmp {
    fn new(tag: &str) -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .expect("clock")
            .as_nanos();
        let d = std::env::temp_dir().join(format!(
            "onboard-iiobuf-{tag}-{}-{nanos}",
            std::process::id()
        ));
        std::fs::create_dir_all(&d).expect("mkdir");
        Self(d)
    }
}
impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn cfg(fake: &FakeIioBuffer, root: &std::path::Path) -> IioBufferConfig {
    IioBufferConfig {
        sysfs_root: fake.sys.clone(),
        dev_root: root.join("dev"),
        device: None,
        axes: AxisMap::default(),
        use_mount_matrix: false,
        sample_hz: Some(1000.0),
        attrs: vec![("in_accel_scale".into(), "0.004788".into())],
        filter_hz: None,
        trigger: None,
        buffer_length: 64,
    }
}

fn ns(d: Duration) -> i64 {
    d.as_nanos() as i64
}

#[test]
fn configures_the_device_and_decodes_timestamped_scans() {
    let t = Tmp::new("cfg");
    let fake = FakeIioBuffer::new(&t.0);
    let mut imu = IioBufferImu::open(&cfg(&fake, &t.0)).expect("opens");
    assert_eq!(fake.attr("sampling_frequency"), "1000");
    assert_eq!(fake.attr("current_timestamp_clock"), "monotonic");
    assert_eq!(fake.attr("buffer/enable"), "1");
    assert_eq!(fake.attr("buffer/length"), "64");
    assert_eq!(fake.attr("scan_elements/in_anglvel_z_en"), "1");
    assert_eq!(fake.attr("scan_elements/in_timestamp_en"), "1");
    assert_eq!(fake.attr("scan_elements/in_temp_en"), "0", "left as it was");
    assert_eq!(imu.scan_size(), SCAN);

    let mut w = fake.writer();
    assert_eq!(imu.read(monotonic_now()), None, "nothing written yet");
    // Level, FLU chip: accel z = +1 g = 2048 LSB; gyro x = 94 LSB ≈ 0.1 rad/s.
    let taken = monotonic_now();
    send(&mut w, &scan(ns(taken), [0, 0, 2048], [94, 0, 0]));
    let now = taken + Duration::from_millis(3);
    let s = imu.read(now).expect("sample");
    assert_eq!(
        s.at,
        Duration::from_nanos(ns(taken) as u64),
        "the sensor's time, not the read's"
    );
    assert!(
        (s.accel[2] + 2048.0 * 0.004788).abs() < 1e-9,
        "{:?}",
        s.accel
    );
    assert!((s.gyro[0] - 94.0 * 0.001064724).abs() < 1e-12);
    assert_eq!(imu.stats().samples, 1);
    assert!(!imu.stats().clock_fallback);
    drop(imu);
    assert_eq!(fake.attr("buffer/enable"), "0", "buffer off on drop");
}

#[test]
fn a_rate_or_range_the_driver_does_not_offer_is_refused() {
    let t = Tmp::new("refuse");
    let fake = FakeIioBuffer::new(&t.0);
    let mut c = cfg(&fake, &t.0);
    c.sample_hz = Some(800.0);
    let e = IioBufferImu::open(&c).expect_err("800 Hz not available");
    assert!(
        e.to_string().contains("sampling_frequency") && e.to_string().contains("1000"),
        "{e}"
    );
    let mut c = cfg(&fake, &t.0);
    c.attrs = vec![("in_accel_scale".into(), "0.01".into())];
    let e = IioBufferImu::open(&c).expect_err("range");
    assert!(e.to_string().contains("in_accel_scale"), "{e}");
}

#[test]
fn the_chips_low_pass_is_set_and_read_back_where_the_driver_has_one() {
    let t = Tmp::new("filter");
    let fake = FakeIioBuffer::new(&t.0);
    let dev = fake.sys.join("bus/iio/devices/iio:device0");
    let mut c = cfg(&fake, &t.0);
    c.filter_hz = Some(42.0);
    // No filter attribute at all: the key cannot be honoured, and the error says so.
    let e = IioBufferImu::open(&c).expect_err("no filter attribute");
    assert!(
        e.to_string().contains("imu_filter_hz")
            && e.to_string().contains("filter_low_pass_3db_frequency"),
        "{e}"
    );
    // inv_mpu6050 style: one device-wide attribute with its list.
    fs::write(dev.join("filter_low_pass_3db_frequency"), "188\n").expect("write");
    fs::write(
        dev.join("filter_low_pass_3db_frequency_available"),
        "5 10 20 42 98 188\n",
    )
    .expect("write");
    let _imu = IioBufferImu::open(&c).expect("42 Hz is offered");
    let back = fs::read_to_string(dev.join("filter_low_pass_3db_frequency")).expect("read");
    assert_eq!(back.lines().next(), Some("42"));
    c.filter_hz = Some(50.0);
    let e = IioBufferImu::open(&c).expect_err("50 Hz is not offered");
    assert!(
        e.to_string().contains("filter_low_pass_3db_frequency"),
        "{e}"
    );
}

#[test]
fn duplicates_gaps_zeros_frozen_and_torn_scans_are_counted() {
    let t = Tmp::new("faults");
    let fake = FakeIioBuffer::new(&t.0);
    let mut imu = IioBufferImu::open(&cfg(&fake, &t.0)).expect("opens");
    let mut w = fake.writer();
    let t0 = ns(monotonic_now());
    let ms = 1_000_000;
    let mut k = 1;
    let mut next = || {
        k += 1;
        [k, -k, 2048]
    };
    // t0, t0+1 ms, a duplicate of t0+1 ms, then t0+4 ms (2 missing).
    for ts in [t0, t0 + ms, t0 + ms, t0 + 4 * ms] {
        send(&mut w, &scan(ts, next(), [1, 2, 3]));
    }
    let s = imu.read(monotonic_now()).expect("newest valid");
    assert_eq!(s.at.as_nanos() as i64, t0 + 4 * ms, "newest of the batch");
    let st = imu.stats();
    assert_eq!(
        (st.samples, st.duplicates, st.gaps, st.missing),
        (3, 1, 1, 2)
    );

    // A chip reset: all-zero vectors are dropped, not flown.
    send(&mut w, &scan(t0 + 5 * ms, [0; 3], [0; 3]));
    assert_eq!(imu.read(monotonic_now()), None);
    assert_eq!(imu.stats().zeros, 1);

    // A stuck sensor: the same raw vector FROZEN_RUN times; the last ones are dropped.
    for i in 0..i64::from(FROZEN_RUN) + 5 {
        send(&mut w, &scan(t0 + (6 + i) * ms, [7, 7, 2048], [5, 5, 5]));
    }
    imu.read(monotonic_now());
    assert_eq!(imu.stats().frozen, 6, "{:?}", imu.stats());
    assert!(imu.faults() >= 7);

    // A torn scan: half now, the rest later; nothing is lost or misaligned.
    let s = scan(t0 + 100 * ms, [1, 2, 2048], [9, 8, 7]);
    send(&mut w, &s[..10]);
    assert_eq!(imu.read(monotonic_now()), None);
    assert_eq!(imu.stats().partial, 1);
    send(&mut w, &s[10..]);
    let got = imu.read(monotonic_now()).expect("completed scan");
    assert!(
        (got.gyro[0] - 9.0 * 0.001064724).abs() < 1e-12,
        "{:?}",
        got.gyro
    );
}

#[test]
fn timestamps_on_another_clock_fall_back_to_the_arrival_time() {
    let t = Tmp::new("clock");
    let fake = FakeIioBuffer::new(&t.0);
    let mut imu = IioBufferImu::open(&cfg(&fake, &t.0)).expect("opens");
    let mut w = fake.writer();
    // CLOCK_REALTIME nanoseconds (2026), far from CLOCK_MONOTONIC.
    send(
        &mut w,
        &scan(1_781_000_000_000_000_000, [1, 1, 2048], [1, 1, 1]),
    );
    let now = monotonic_now();
    let s = imu.read(now).expect("sample");
    assert_eq!(s.at, now);
    assert!(imu.stats().clock_fallback);
}

/// `onboard sensors` on the buffered fake: lines with the sample rate and the level attitude.
#[test]
fn the_sensors_bench_prints_rates_and_angles() {
    let t = Tmp::new("bench");
    let fake = FakeIioBuffer::new(&t.0);
    let config = t.0.join("onboard.toml");
    std::fs::write(
        &config,
        format!(
            "[imu]\nbackend = \"linux\"\n[linux]\nsysfs_root = \"{}\"\ndev_root = \"{}\"\nimu_interface = \"buffer\"\nimu_sample_hz = 1000.0\n",
            fake.sys.display(),
            t.0.join("dev").display()
        ),
    )
    .expect("config");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_onboard"))
        .args([
            "sensors",
            "--config",
            config.to_str().expect("utf8"),
            "--seconds",
            "0.6",
            "--every",
            "0.2",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn");
    // Feed 1 kHz until the bench closes its end.
    let node = fake.node.clone();
    let feeder = std::thread::spawn(move || {
        use std::io::Write;
        let mut w = std::fs::OpenOptions::new()
            .write(true)
            .open(&node)
            .expect("FIFO");
        let mut n = 0i64;
        loop {
            let now = monotonic_now().as_nanos() as i64;
            // Nose 0.1 rad/s up (q > 0 in FRD: chip −y for an FLU chip), level.
            if w.write_all(&scan(now, [0, 0, 2048], [0, -94 + n % 2, 0]))
                .is_err()
            {
                return;
            }
            n += 1;
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    let out = child.wait_with_output().expect("runs");
    feeder.join().expect("feeder");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<&str> = text.lines().filter(|l| l.contains(" Hz dup")).collect();
    assert!(lines.len() >= 2, "{text}");
    let last = lines[lines.len() - 1];
    // The value after a label, e.g. "q" in "… | p +0.00 q +5.70 r +0.00 | …".
    let field = |label: &str| -> f64 {
        let words: Vec<&str> = last.split_whitespace().collect();
        let i = words
            .iter()
            .position(|w| *w == label)
            .unwrap_or_else(|| panic!("{label} in {last}"));
        words[i + 1]
            .parse()
            .unwrap_or_else(|_| panic!("{label} value in {last}"))
    };
    // 93.5 LSB × 0.001064724 rad/s = 5.70 °/s nose up; the rate reached the body q axis.
    assert!((field("q") - 5.70).abs() < 0.05, "{last}");
    assert!(field("p").abs() < 1e-9 && field("r").abs() < 1e-9, "{last}");
    // 1 kHz fed and read (the bench reads at the loop rate; allow for a loaded machine).
    assert!(field("dup") < 100.0, "{last}");
    let hz: f64 = last
        .split_whitespace()
        .next()
        .expect("rate")
        .parse()
        .expect("rate");
    assert!(hz > 300.0 && hz < 1100.0, "{last}");
    // Level: φ stays 0; θ grows with the gyro's pitch rate (0.6 s × 5.7 °/s at most).
    assert!(field("φ").abs() < 0.05, "{last}");
    assert!(field("θ") > 0.5 && field("θ") < 3.5, "{last}");
}
