//! A fake IIO buffered device following the kernel ABI: `iio:device0` in a sysfs tree with
//! `scan_elements/` as inv_mpu6050 has them (accel x y z at 0..2 and gyro x y z at 4..6 as
//! `be:s16/16>>0`, temperature at 3 left disabled, `in_timestamp` at 7 as `le:s64/64>>0`),
//! `sampling_frequency` (50 Hz after probe, like the real driver) with its `_available` list,
//! `current_timestamp_clock` (realtime by default, as in the kernel), `buffer/`, `trigger/`, and
//! `/dev/iio:device0` a FIFO the test writes scan-formatted samples into.

#![allow(dead_code)]

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use onboard::backend::linux::iio_scan::ScanType;

pub struct FakeIioBuffer {
    pub sys: PathBuf,
    pub dev: PathBuf,
    pub node: PathBuf,
}

fn put(path: &Path, text: &str) {
    fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    fs::write(path, text).expect("write");
}

/// Bytes per scan with accel, gyro and timestamp enabled: 6 + 6 data, padded to 16, ts, = 24.
pub const SCAN: usize = 24;

impl FakeIioBuffer {
    pub fn new(root: &Path) -> Self {
        let sys = root.join("sys");
        let dev = sys.join("bus/iio/devices/iio:device0");
        let scan = dev.join("scan_elements");
        let elems = [
            ("in_accel_x", 0, "be:s16/16>>0"),
            ("in_accel_y", 1, "be:s16/16>>0"),
            ("in_accel_z", 2, "be:s16/16>>0"),
            ("in_temp", 3, "be:s16/16>>0"),
            ("in_anglvel_x", 4, "be:s16/16>>0"),
            ("in_anglvel_y", 5, "be:s16/16>>0"),
            ("in_anglvel_z", 6, "be:s16/16>>0"),
            ("in_timestamp", 7, "le:s64/64>>0"),
        ];
        for (name, index, ty) in elems {
            put(&scan.join(format!("{name}_en")), "0\n");
            put(&scan.join(format!("{name}_index")), &format!("{index}\n"));
            put(&scan.join(format!("{name}_type")), &format!("{ty}\n"));
        }
        put(&dev.join("name"), "mpu6050\n");
        // ±2000 °/s: 1/16.4 °/s per LSB; ±16 g: 1/2048 g per LSB.
        put(&dev.join("in_anglvel_scale"), "0.001064724\n");
        put(&dev.join("in_accel_scale"), "0.004788\n");
        put(
            &dev.join("in_accel_scale_available"),
            "0.000598 0.001196 0.002392 0.004788\n",
        );
        put(&dev.join("sampling_frequency"), "50\n");
        put(
            &dev.join("sampling_frequency_available"),
            "10 20 50 100 200 500 1000\n",
        );
        put(&dev.join("current_timestamp_clock"), "realtime\n");
        put(&dev.join("buffer/enable"), "0\n");
        put(&dev.join("buffer/length"), "480\n");
        put(&dev.join("trigger/current_trigger"), "mpu6050-dev0\n");
        let node = root.join("dev/iio:device0");
        fs::create_dir_all(node.parent().expect("parent")).expect("mkdir");
        nix::unistd::mkfifo(&node, nix::sys::stat::Mode::from_bits_truncate(0o600))
            .expect("mkfifo");
        Self { sys, dev, node }
    }

    pub fn attr(&self, rel: &str) -> String {
        fs::read_to_string(self.dev.join(rel))
            .expect("read")
            .trim()
            .to_string()
    }

    /// The writer end (open after the reader, so it does not block).
    pub fn writer(&self) -> fs::File {
        fs::OpenOptions::new()
            .write(true)
            .open(&self.node)
            .expect("open FIFO for writing")
    }
}

/// One scan: accel and gyro raw values and the timestamp [ns].
pub fn scan(ts_ns: i64, accel: [i64; 3], gyro: [i64; 3]) -> [u8; SCAN] {
    let s16 = ScanType::parse("be:s16/16>>0").expect("type");
    let s64 = ScanType::parse("le:s64/64>>0").expect("type");
    let mut b = [0u8; SCAN];
    for (i, v) in accel.iter().enumerate() {
        s16.encode(*v, &mut b[2 * i..2 * i + 2]);
    }
    for (i, v) in gyro.iter().enumerate() {
        s16.encode(*v, &mut b[6 + 2 * i..8 + 2 * i]);
    }
    s64.encode(ts_ns, &mut b[16..24]);
    b
}

pub fn send(w: &mut fs::File, bytes: &[u8]) {
    w.write_all(bytes).expect("write scan");
}
