//! The battery voltage input against fake sysfs trees laid out as the kernel's ABI has them:
//! an IIO ADC (`in_voltageN_raw`, `in_voltageN_scale` in mV, optional `in_voltageN_offset`,
//! a shared `in_voltage_scale`) and a `power_supply` class device (`voltage_now` in µV).

use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use onboard::backend::linux::battery::{BatteryLink, VoltageInput};
use onboard::battery::{BatteryConfig, BatterySource};

struct TempTree(PathBuf);

impl TempTree {
    fn new(tag: &str) -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .expect("clock after 1970")
            .as_nanos();
        let dir = std::env::temp_dir().join(format!(
            "onboard-battery-{tag}-{}-{nanos}",
            std::process::id()
        ));
        fs::create_dir_all(&dir).expect("create temp dir");
        Self(dir)
    }
}

impl Drop for TempTree {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

fn write(path: &Path, text: &str) {
    fs::create_dir_all(path.parent().expect("has parent")).expect("mkdir");
    fs::write(path, text).expect("write");
}

fn iio_cfg(channel: u32, divider: f64) -> BatteryConfig {
    BatteryConfig {
        source: BatterySource::Iio,
        iio_device: Some("iio:device1".into()),
        iio_channel: channel,
        divider,
        ..BatteryConfig::default()
    }
}

#[test]
fn iio_adc_raw_times_scale_in_millivolts_times_the_divider() {
    let t = TempTree::new("iio");
    let dev = t.0.join("bus/iio/devices/iio:device1");
    // A 12-bit ADC with a 3.3 V reference: 0.805664062 mV per LSB; an 11:1 divider.
    write(&dev.join("in_voltage2_raw"), "1422\n");
    write(&dev.join("in_voltage2_scale"), "0.805664062\n");
    let input = VoltageInput::open(&iio_cfg(2, 11.0), &t.0)
        .expect("opens")
        .expect("a source");
    let v = input.read().expect("reads");
    // 1422 × 0.805664062 mV × 11 = 12.602 V.
    assert!((v - 12.602_197).abs() < 1e-5, "{v}");
    // Re-read on every call (a changed value is seen), with the offset applied.
    write(&dev.join("in_voltage2_raw"), "1185\n");
    assert!((input.read().expect("reads") - 10.501_7).abs() < 1e-3);
    write(&dev.join("in_voltage2_offset"), "10\n");
    let input = VoltageInput::open(&iio_cfg(2, 11.0), &t.0)
        .expect("opens")
        .expect("a source");
    assert!((input.read().expect("reads") - 1195.0 * 0.805_664_062e-3 * 11.0).abs() < 1e-9);
}

#[test]
fn a_shared_scale_is_accepted_and_a_missing_one_is_named() {
    let t = TempTree::new("shared");
    let dev = t.0.join("bus/iio/devices/iio:device1");
    write(&dev.join("in_voltage0_raw"), "2000\n");
    let e = VoltageInput::open(&iio_cfg(0, 1.0), &t.0).expect_err("no scale");
    assert!(e.to_string().contains("in_voltage0_scale"), "{e}");
    write(&dev.join("in_voltage_scale"), "2.5\n");
    let input = VoltageInput::open(&iio_cfg(0, 1.0), &t.0)
        .expect("opens")
        .expect("a source");
    assert_eq!(input.read().expect("reads"), 5.0);
    // A missing channel names its file.
    let e = VoltageInput::open(&iio_cfg(3, 1.0), &t.0).expect_err("no channel");
    assert!(e.to_string().contains("in_voltage3_raw"), "{e}");
    // Garbage names the file too.
    write(&dev.join("in_voltage0_raw"), "n/a\n");
    let e = input.read().expect_err("garbage");
    assert!(e.to_string().contains("in_voltage0_raw"), "{e}");
}

#[test]
fn power_supply_voltage_now_in_microvolts_and_none_without_a_source() {
    let t = TempTree::new("psy");
    write(
        &t.0.join("class/power_supply/BAT0/voltage_now"),
        "11840000\n",
    );
    let cfg = BatteryConfig {
        source: BatterySource::PowerSupply,
        power_supply: Some("BAT0".into()),
        ..BatteryConfig::default()
    };
    let input = VoltageInput::open(&cfg, &t.0)
        .expect("opens")
        .expect("a source");
    assert!((input.read().expect("reads") - 11.84).abs() < 1e-12);
    assert!(
        VoltageInput::open(&BatteryConfig::default(), &t.0)
            .expect("none")
            .is_none()
    );
    assert!(
        BatteryLink::open(&BatteryConfig::default(), &t.0)
            .expect("none")
            .is_none()
    );
}

#[test]
fn the_link_feeds_the_monitor_from_its_reader_thread() {
    let t = TempTree::new("link");
    let file = t.0.join("class/power_supply/BAT0/voltage_now");
    write(&file, "10500000\n");
    let cfg = BatteryConfig {
        source: BatterySource::PowerSupply,
        power_supply: Some("BAT0".into()),
        read_period_s: 0.01,
        ..BatteryConfig::default()
    };
    let mut link = BatteryLink::open(&cfg, &t.0)
        .expect("opens")
        .expect("a source");
    // Wait for the reader's first reading (an event, bounded by a generous deadline).
    let deadline = Instant::now() + Duration::from_secs(10);
    let now = Duration::from_secs(1);
    while link.monitor().status(now).voltage.is_none() {
        assert!(
            Instant::now() < deadline,
            "no reading from the reader thread"
        );
        let _ = link.tick(now);
        std::thread::yield_now();
    }
    let s = link.monitor().status(now);
    assert_eq!(s.voltage, Some(10.5));
    // 10.5 V on a 3S pack identified at 12.6 V: duty × 1.2.
    assert!((link.monitor().duty_scale(now) - 1.2).abs() < 1e-12);
    assert_eq!(link.monitor().arm_min_v(), 3.0 * 3.7);
    assert_eq!(link.read_errors(), 0);
    // A first reading of 0 V (wrong channel or divider) refuses to start.
    write(&file, "0\n");
    let e = BatteryLink::open(&cfg, &t.0).expect_err("0 V");
    assert!(e.contains("battery.divider"), "{e}");
}
