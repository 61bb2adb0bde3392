//! The `linux` backend against a fake sysfs tree in a temporary directory: IIO channel discovery
//! and scaling, axis mapping, raw samples that the node's estimator turns into attitude, PWM export/period/duty/enable, and clear
//! errors for a missing device.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

use onboard::backend::linux::{AxisMap, IioConfig, IioImu, PwmConfig, SysfsPwmMotors};
use onboard::backend::{Imu, Motors};
use onboard::esc::{EscConfig, EscOutputs};
use onboard::estimator::{Estimator, EstimatorConfig};

/// A fresh directory under the system temp dir, removed on drop.
struct TempTree(PathBuf);

impl TempTree {
    fn new(tag: &str) -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .expect("clock after 1970")
            .as_nanos();
        let dir =
            std::env::temp_dir().join(format!("onboard-{tag}-{}-{nanos}", std::process::id()));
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

/// First line of a sysfs-like file (the backend overwrites at offset 0 without truncating).
fn first_line(path: &Path) -> String {
    fs::read_to_string(path)
        .expect("read")
        .lines()
        .next()
        .unwrap_or("")
        .to_string()
}

/// IMU chip lying flat, printed axes x forward, y left, z up (FLU): at rest accel z = +g.
/// Gyro on device0 with a shared scale; accel on device1 with per-axis scale and an offset.
fn fake_iio(root: &Path, gyro_raw: [i64; 3], accel_raw: [i64; 3]) {
    let dev0 = root.join("bus/iio/devices/iio:device0");
    for (axis, raw) in ["x", "y", "z"].iter().zip(gyro_raw) {
        write(
            &dev0.join(format!("in_anglvel_{axis}_raw")),
            &format!("{raw}\n"),
        );
    }
    write(&dev0.join("in_anglvel_scale"), "0.001000000\n");
    let dev1 = root.join("bus/iio/devices/iio:device1");
    for (axis, raw) in ["x", "y", "z"].iter().zip(accel_raw) {
        write(
            &dev1.join(format!("in_accel_{axis}_raw")),
            &format!("{raw}\n"),
        );
        write(&dev1.join(format!("in_accel_{axis}_scale")), "0.01\n");
    }
    write(&dev1.join("in_accel_offset"), "-10\n");
}

fn iio_cfg(root: &Path) -> IioConfig {
    IioConfig {
        sysfs_root: root.to_path_buf(),
        gyro_device: None,
        accel_device: None,
        axes: AxisMap::default(),
        use_mount_matrix: false,
    }
}

#[test]
fn iio_imu_returns_raw_scaled_mapped_samples_the_estimator_levels() {
    let tree = TempTree::new("iio");
    // Rolled right by 0.2 rad: f_FRD = (0, −g sin φ, −g cos φ), and the FLU chip reads
    // f_chip = (f_x, −f_y, −f_z).
    let phi: f64 = 0.2;
    let g = 9.81;
    let f_chip = [0.0, g * phi.sin(), g * phi.cos()];
    // raw = value/scale − offset, scale 0.01, offset −10.
    let accel_raw = f_chip.map(|v| (v / 0.01).round() as i64 + 10);
    fake_iio(&tree.0, [100, -50, 25], accel_raw);

    let mut imu = IioImu::open(&iio_cfg(&tree.0)).expect("opens fake IIO tree");
    let s = imu.read(Duration::from_millis(1)).expect("sample");
    // Accelerometer in FRD: (0, −g sin φ, −g cos φ) within the raw quantisation.
    assert!((s.accel[1] + g * phi.sin()).abs() < 0.01, "{:?}", s.accel);
    assert!((s.accel[2] + g * phi.cos()).abs() < 0.01, "{:?}", s.accel);
    assert!(s.accel[0].abs() < 0.01, "{:?}", s.accel);
    // Gyro (chip) 0.1, −0.05, 0.025 rad/s → FRD (0.1, 0.05, −0.025), unfiltered.
    assert_eq!(s.gyro, [0.1, 0.05, -0.025]);
    assert_eq!(s.exact_attitude, None, "a real IMU has no exact attitude");
    // The node's estimator: the first sample initialises the tilt from gravity, and the Euler
    // rates come from the gyro through W⁻¹ (φ̇ = p + …, θ̇ = cos φ·q − sin φ·r at θ = 0).
    let mut est = Estimator::new(&EstimatorConfig::default(), g);
    let a = est
        .update(&s, s.at)
        .expect("the default estimator takes raw samples");
    assert!((a.phi - phi).abs() < 2e-3, "phi {}", a.phi);
    assert!(a.theta.abs() < 2e-3);
    assert!((a.phi_rate - 0.1).abs() < 1e-3, "{a:?}");
    assert!((a.theta_rate - (phi.cos() * 0.05 - phi.sin() * -0.025)).abs() < 1e-4);

    // A changed raw value is seen on the next read (files are re-read, not cached).
    write(
        &tree.0.join("bus/iio/devices/iio:device0/in_anglvel_x_raw"),
        "-300\n",
    );
    let s2 = imu.read(Duration::from_millis(2)).expect("sample");
    assert_eq!(s2.gyro[0], -0.3);
    assert_eq!(imu.read_errors(), 0);

    // A channel that turns to garbage makes read() return None and counts the error.
    write(
        &tree.0.join("bus/iio/devices/iio:device0/in_anglvel_y_raw"),
        "oops\n",
    );
    assert_eq!(imu.read(Duration::from_millis(3)), None);
    assert_eq!(imu.read_errors(), 1);
}

#[test]
fn iio_missing_device_or_scale_is_a_clear_error() {
    let tree = TempTree::new("iio-missing");
    let err = IioImu::open(&iio_cfg(&tree.0)).expect_err("no devices");
    assert!(err.to_string().contains("bus/iio/devices"), "{err}");

    fake_iio(&tree.0, [0; 3], [0, 0, 1000]);
    fs::remove_file(tree.0.join("bus/iio/devices/iio:device0/in_anglvel_scale")).expect("rm");
    let err = IioImu::open(&iio_cfg(&tree.0)).expect_err("no scale");
    assert!(err.to_string().contains("in_anglvel_scale"), "{err}");

    let mut cfg = iio_cfg(&tree.0);
    cfg.gyro_device = Some("iio:device7".into());
    let err = IioImu::open(&cfg).expect_err("wrong device");
    assert!(err.to_string().contains("iio:device7"), "{err}");
}

#[test]
fn axis_map_parsing() {
    let ok = AxisMap::parse(&["x".into(), "-y".into(), "-z".into()]).expect("valid");
    assert_eq!(ok, AxisMap::default());
    assert!(AxisMap::parse(&["x".into(), "x".into(), "z".into()]).is_err());
    assert!(AxisMap::parse(&["x".into(), "w".into(), "z".into()]).is_err());
}

fn fake_pwm_chip(root: &Path, exported: &[u32]) -> PathBuf {
    let chip = root.join("class/pwm/pwmchip0");
    write(&chip.join("export"), "");
    write(&chip.join("npwm"), "4\n");
    for ch in exported {
        for attr in ["period", "duty_cycle", "enable"] {
            write(&chip.join(format!("pwm{ch}/{attr}")), "0\n");
        }
    }
    chip
}

fn pwm_cfg(root: &Path) -> PwmConfig {
    PwmConfig {
        sysfs_root: root.to_path_buf(),
        chip: 0,
        channels: [0, 1, 2, 3],
        period_ns: 2_500_000,
        esc: EscOutputs::resolve(&EscConfig::default(), 1_000_000, 2_000_000, 2_500_000)
            .expect("valid"),
        permission_wait: Duration::from_millis(50),
    }
}

/// The real file operations on a plain tree (the PWM core's rules are tests/pwm_core.rs, on a
/// model of it): files take the values, and the chip is locked against a second user.
#[test]
fn pwm_on_real_files_configures_then_enables_on_arming_and_locks_the_chip() {
    let tree = TempTree::new("pwm");
    let chip = fake_pwm_chip(&tree.0, &[0, 1, 2, 3]);
    {
        let mut motors = SysfsPwmMotors::open(&pwm_cfg(&tree.0)).expect("opens");
        assert_eq!(first_line(&chip.join("pwm0/period")), "2500000");
        assert_eq!(first_line(&chip.join("pwm0/duty_cycle")), "1000000");
        assert_eq!(
            first_line(&chip.join("pwm0/enable")),
            "0",
            "disabled until armed"
        );
        let err = SysfsPwmMotors::open(&pwm_cfg(&tree.0)).expect_err("locked");
        assert!(
            err.to_string().contains("in use by another process"),
            "{err}"
        );
        motors.write(&[0.0, 0.5, 1.0, 1.7], true, Duration::ZERO);
        let pulses: Vec<String> = (0..4)
            .map(|ch| first_line(&chip.join(format!("pwm{ch}/duty_cycle"))))
            .collect();
        // Duty 0 armed is the 5 % idle, not a stopped rotor.
        assert_eq!(pulses, ["1050000", "1500000", "2000000", "2000000"]);
        assert_eq!(first_line(&chip.join("pwm3/enable")), "1");
        assert_eq!(motors.write_errors(), 0);
    }
    // Dropped: outputs disabled, lock released.
    assert_eq!(first_line(&chip.join("pwm3/enable")), "0");
    drop(SysfsPwmMotors::open(&pwm_cfg(&tree.0)).expect("lock released"));

    let mut cfg = pwm_cfg(&tree.0);
    cfg.chip = 4;
    let err = SysfsPwmMotors::open(&cfg).expect_err("no chip");
    assert!(err.to_string().contains("pwmchip4"), "{err}");
}

#[test]
fn the_mount_matrix_is_composed_when_asked_and_a_mirrored_one_refused() {
    let tree = TempTree::new("iio-mount");
    fake_iio(&tree.0, [100, 0, 0], [10, 10, 10]);
    let dev0 = tree.0.join("bus/iio/devices/iio:device0");
    // 90° about z: chip x is the board's −y.
    write(
        &dev0.join("in_anglvel_mount_matrix"),
        "0, 1, 0; -1, 0, 0; 0, 0, 1\n",
    );
    let mut cfg = iio_cfg(&tree.0);
    let mut imu = IioImu::open(&cfg).expect("opens");
    // Ignored by default: chip x 0.1 rad/s → body forward.
    assert_eq!(
        imu.read(Duration::ZERO).expect("sample").gyro,
        [0.1, 0.0, 0.0]
    );
    cfg.use_mount_matrix = true;
    let mut imu = IioImu::open(&cfg).expect("opens");
    // chip x → board −y → (imu_axes FLU → FRD) body +y.
    let g = imu.read(Duration::ZERO).expect("sample").gyro;
    assert!(
        g[0].abs() < 1e-12 && (g[1] - 0.1).abs() < 1e-12 && g[2].abs() < 1e-12,
        "{g:?}"
    );
    write(
        &dev0.join("in_anglvel_mount_matrix"),
        "1, 0, 0; 0, 1, 0; 0, 0, -1\n",
    );
    let e = IioImu::open(&cfg).expect_err("mirrored mount matrix");
    assert!(e.to_string().contains("mirrored"), "{e}");
}

#[test]
fn the_daemon_refuses_a_mirrored_axis_map_with_exit_2() {
    let tree = TempTree::new("mirror");
    let config = tree.0.join("onboard.toml");
    write(&config, "[linux]\nimu_axes = [\"x\", \"y\", \"-z\"]\n");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_onboard"))
        .args(["--config", config.to_str().expect("utf8"), "--insecure"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("linux.imu_axes") && err.contains("mirrored"),
        "{err}"
    );
}
