//! The onboard daemon's configuration: a TOML file (`--config`), every key optional with a
//! default, then command-line flags on top. docs/deploy.md has the reference.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::estimator::{EstimatorConfig, EstimatorKind};
use crate::failsafe_config::FailsafeConfig;
use crate::law::AirGains;

/// Which IMU / motor implementation to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// UDP to sim-link (config table `sim`).
    Sim,
    /// Linux IIO + sysfs PWM (config table `linux`).
    Linux,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub serial: SerialConfig,
    pub imu: BackendSelect,
    pub motors: BackendSelect,
    pub sim: SimConfig,
    pub linux: LinuxConfig,
    pub telemetry: TelemetryConfig,
    #[serde(rename = "loop")]
    pub rt_loop: LoopConfig,
    pub failsafe: FailsafeConfig,
    /// `\[estimator\]`: `kind = "mahony" | "complementary" | "ideal"` and the gains
    /// (onboard::estimator::EstimatorConfig). Default mahony.
    pub estimator: EstimatorConfig,
    pub vehicle: VehicleConfig,
    /// `\[gains\]`: air-side gains (onboard::law::AirGains: a51, a52, a61, a62, k3 as [θ, φ]).
    pub gains: AirGains,
    /// `controller = "backstepping" | "pid"`: the air law (default backstepping). The ground must
    /// run the same; a `pid` vehicle arms only for a ground that asked (docs/baseline.md).
    pub controller: common::controller_kind::ControllerKind,
    /// `\[pid\]`: the PID cascade's air gains (onboard::pid::PidAirGains), tuned values by default.
    pub pid: crate::pid::PidAirGains,
    /// `auth = "off"` or `\[auth\] key_file = "…"` (and `state_file`): the radio link's
    /// authentication (docs/deploy.md). Neither: the daemon refuses to start without `--key` or
    /// `--insecure`.
    pub auth: common::link_auth::AuthConfig,
    /// `\[esc\]`: disarmed pulse, armed idle, per-channel ranges (onboard::esc::EscConfig).
    pub esc: crate::esc::EscConfig,
    /// `\[watchdog\]`: the separate motor-watchdog process (onboard::watchdog::WatchdogConfig).
    pub watchdog: crate::watchdog::WatchdogConfig,
    /// `\[preflight\]`: the daemon's checks at arming (onboard::preflight::PreflightConfig).
    pub preflight: crate::preflight::PreflightConfig,
    /// `\[battery\]`: voltage input, sag compensation, low-voltage thresholds
    /// (onboard::battery::BatteryConfig). Default: no input.
    pub battery: crate::battery::BatteryConfig,
}

/// `\[serial\]`: the radio.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SerialConfig {
    /// Device path (`/dev/ttyUSB0`, `/dev/serial0`, a PTY from sim-link).
    pub device: PathBuf,
    /// Baud rate [bit/s], 8N1. XBee default 9600; 57600 recommended (docs/deploy.md).
    pub baud: u32,
    /// First reopen delay after the port vanished \[s\]; doubles up to `reopen_max_s`.
    pub reopen_initial_s: f64,
    /// Longest reopen delay \[s\].
    pub reopen_max_s: f64,
}

impl Default for SerialConfig {
    fn default() -> Self {
        Self {
            device: PathBuf::from("/dev/ttyUSB0"),
            baud: 57_600,
            reopen_initial_s: 0.1,
            reopen_max_s: 2.0,
        }
    }
}

/// How the Linux IMU is read (`linux.imu_interface`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImuInterface {
    /// `in_*_raw` attributes.
    Sysfs,
    /// The IIO buffer with timestamps.
    Buffer,
}

/// `\[imu\]` / `\[motors\]`: backend choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BackendSelect {
    pub backend: BackendKind,
}

impl Default for BackendSelect {
    fn default() -> Self {
        Self {
            backend: BackendKind::Sim,
        }
    }
}

/// `\[sim\]`: where sim-link listens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// sim-link's UDP address for motor packets (it answers with IMU packets).
    pub addr: SocketAddr,
    /// Local address to bind (port 0 = any free port).
    pub bind: SocketAddr,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 14_600)),
            bind: SocketAddr::from(([127, 0, 0, 1], 0)),
        }
    }
}

/// `\[linux\]`: IIO and PWM.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinuxConfig {
    /// sysfs mount point.
    pub sysfs_root: PathBuf,
    /// IIO gyro device (`iio:device0`); absent = first with `in_anglvel_x_raw`.
    pub gyro_device: Option<String>,
    /// IIO accelerometer device; absent = first with `in_accel_x_raw`.
    pub accel_device: Option<String>,
    /// Body forward/right/down as chip axes, e.g. `["x", "-y", "-z"]` for a chip printed FLU.
    /// (The attitude filter's gains are in `\[estimator\]`.)
    pub imu_axes: [String; 3],
    /// Full chip→body rotation instead of `imu_axes` (rows: body forward, right, down in chip
    /// coordinates); must be orthonormal with determinant +1.
    pub imu_rotation: Option<[[f64; 3]; 3]>,
    /// How the IMU is read: `"sysfs"` (raw attributes, one read per channel and tick) or
    /// `"buffer"` (the IIO buffer `/dev/iio:deviceN` with the sensor's timestamps; one device with
    /// both gyro and accelerometer, `gyro_device`).
    pub imu_interface: ImuInterface,
    /// Where `iio:deviceN` character devices are (buffer interface).
    pub dev_root: PathBuf,
    /// `sampling_frequency` to set and read back \[Hz\] (buffer interface); absent = the driver's.
    pub imu_sample_hz: Option<f64>,
    /// Further IIO attributes written and read back in order (buffer interface), e.g.
    /// `[["in_accel_scale", "0.004788"]]` for ±16 g on an MPU-6050.
    pub imu_attrs: Vec<[String; 2]>,
    /// `trigger/current_trigger` to set (buffer interface); absent = the driver's default.
    pub imu_trigger: Option<String>,
    /// `buffer/length` [scans] (buffer interface): short, so a stalled loop reads fresh data.
    pub imu_buffer_length: u32,
    /// Apply the driver's `in_*_mount_matrix` (from the device tree) before `imu_axes`; then
    /// `imu_axes` describes the board's axes, not the chip's.
    pub use_mount_matrix: bool,
    /// `pwmchipN`.
    pub pwm_chip: u32,
    /// PWM channel of motors 1..4.
    pub pwm_channels: [u32; 4],
    /// PWM period \[ns\].
    pub pwm_period_ns: u64,
    /// Pulse for duty 0 \[ns\].
    pub pwm_pulse_min_ns: u64,
    /// Pulse for duty 1 \[ns\].
    pub pwm_pulse_max_ns: u64,
    /// Longest wait after exporting a PWM channel for udev to make its files writable \[s\].
    pub pwm_permission_wait_s: f64,
    /// `in_accel_scale` to set and read back [m/s² per LSB] (buffer interface): the range, e.g.
    /// 0.004788 for ±16 g on an MPU-6050 (its ±2 g default clips under vibration); absent =
    /// the driver's. Range (0, 1].
    pub imu_accel_scale: Option<f64>,
    /// `in_anglvel_scale` to set and read back [rad/s per LSB] (buffer interface), e.g.
    /// 0.001064724 for ±2000 °/s; absent = the driver's. Range (0, 0.1].
    pub imu_gyro_scale: Option<f64>,
    /// The chip's digital low-pass \[Hz\] (buffer interface): written to and read back from every
    /// `filter_low_pass_3db_frequency`, `in_anglvel_filter_low_pass_3db_frequency` and
    /// `in_accel_filter_low_pass_3db_frequency` the driver has (an error if it has none);
    /// absent = the driver's. Range (0, 10000].
    pub imu_filter_hz: Option<f64>,
    /// Software gyro low-pass cut-off \[Hz\] (2nd-order Butterworth at the loop rate); absent =
    /// none. Range (0, loop.rate_hz/2). Each pole adds lag: 80 Hz costs ~2.8 ms at low frequency.
    pub gyro_lpf_hz: Option<f64>,
    /// Software gyro notch centre \[Hz\] (a frame resonance, the rotors' frequency at hover);
    /// absent = none. Range (0, loop.rate_hz/2).
    pub gyro_notch_hz: Option<f64>,
    /// The notch's −3 dB bandwidth \[Hz\]. Default 20. Range (0, gyro_notch_hz].
    pub gyro_notch_bw_hz: f64,
    /// Gyro-bias calibration window at start \[s\]: the mean gyro over this much still time is
    /// subtracted from every sample; arming is refused until it is done. 0 = none. Default 2.
    /// Range 0..=30.
    pub gyro_cal_s: f64,
    /// Stillness during the calibration: largest |ω − mean| on any axis [rad/s]; a larger
    /// wobble restarts the window. Default 0.05 (3 °/s). Range (0, 1].
    pub gyro_cal_still_rad_s: f64,
    /// Largest accepted gyro bias per axis [rad/s]; a larger mean restarts the window (a turning
    /// vehicle, a broken gyro). Default 0.2 (11 °/s). Range (0, 1].
    pub gyro_cal_max_bias_rad_s: f64,
}

impl Default for LinuxConfig {
    fn default() -> Self {
        Self {
            sysfs_root: PathBuf::from("/sys"),
            gyro_device: None,
            accel_device: None,
            imu_axes: ["x".into(), "-y".into(), "-z".into()],
            imu_rotation: None,
            imu_interface: ImuInterface::Sysfs,
            dev_root: PathBuf::from("/dev"),
            imu_sample_hz: None,
            imu_attrs: Vec::new(),
            imu_trigger: None,
            imu_buffer_length: 16,
            use_mount_matrix: false,
            pwm_chip: 0,
            pwm_channels: [0, 1, 2, 3],
            // 400 Hz ESC framing with the standard 1000–2000 µs throttle pulse.
            pwm_period_ns: 2_500_000,
            pwm_pulse_min_ns: 1_000_000,
            pwm_pulse_max_ns: 2_000_000,
            pwm_permission_wait_s: 2.0,
            imu_accel_scale: None,
            imu_gyro_scale: None,
            imu_filter_hz: None,
            gyro_lpf_hz: None,
            gyro_notch_hz: None,
            gyro_notch_bw_hz: 20.0,
            gyro_cal_s: 2.0,
            gyro_cal_still_rad_s: 0.05,
            gyro_cal_max_bias_rad_s: 0.2,
        }
    }
}

/// `\[telemetry\]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TelemetryConfig {
    /// Telemetry frames per second \[Hz\], a divisor of the loop rate. Default 10 Hz: a 42-byte
    /// frame at 10 Hz uses 44 % of a 9600-baud link; at 57600 baud 50 Hz is fine.
    pub rate_hz: u32,
    /// Heartbeats per second \[Hz\], a divisor of the loop rate.
    pub heartbeat_hz: u32,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self {
            rate_hz: 10,
            heartbeat_hz: 2,
        }
    }
}

/// `\[loop\]`: the real-time loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopConfig {
    /// Control rate \[Hz\]; the paper's 1 kHz.
    pub rate_hz: u32,
    /// SCHED_FIFO priority 1..=99; 0 = do not ask for real-time scheduling.
    pub fifo_priority: i32,
    /// mlockall the process.
    pub lock_memory: bool,
    /// Pin the loop thread to this CPU.
    pub cpu: Option<usize>,
    /// Busy-wait this long before each deadline instead of sleeping \[µs\]; 0 = pure
    /// clock_nanosleep. Costs spin_us/period of a core; lowers wake-up lateness on VMs and
    /// CPUs with deep idle states (docs/benchmarks.md has measurements).
    pub spin_us: u32,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000,
            fifo_priority: 50,
            lock_memory: true,
            cpu: None,
            spin_us: 0,
        }
    }
}

/// `\[vehicle\]`: physical parameters and air-side gains.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleConfig {
    /// Vehicle-parameter TOML (onboard::vehicle::VehicleParams); absent = the paper's vehicle.
    pub params_file: Option<PathBuf>,
}

/// A config problem, with the file and key named.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("malformed config {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("invalid config: {0}")]
    Invalid(String),
}

impl Config {
    /// Reads and parses `path`; does not validate (flags may still change values).
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text).map_err(|message| ConfigError::Parse {
            path: path.to_path_buf(),
            message,
        })
    }

    /// Parses TOML text.
    pub fn parse(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    /// Cross-field checks; run after flags are applied.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        if self.serial.baud == 0 {
            return bad("serial.baud must be > 0".into());
        }
        if !(self.serial.reopen_initial_s > 0.0
            && self.serial.reopen_max_s >= self.serial.reopen_initial_s)
        {
            return bad("serial: need 0 < reopen_initial_s <= reopen_max_s".into());
        }
        let rate = self.rt_loop.rate_hz;
        if !(100..=4000).contains(&rate) {
            return bad(format!("loop.rate_hz = {rate}: expected 100..=4000"));
        }
        for (name, hz) in [
            ("telemetry.rate_hz", self.telemetry.rate_hz),
            ("telemetry.heartbeat_hz", self.telemetry.heartbeat_hz),
        ] {
            if hz == 0 || hz > rate || !rate.is_multiple_of(hz) {
                return bad(format!("{name} = {hz}: must divide loop.rate_hz = {rate}"));
            }
        }
        if u64::from(self.rt_loop.spin_us) * u64::from(rate) >= 500_000 {
            return bad(format!(
                "loop.spin_us = {}: must be below half the loop period",
                self.rt_loop.spin_us
            ));
        }
        if !(0..=99).contains(&self.rt_loop.fifo_priority) {
            return bad(format!(
                "loop.fifo_priority = {}: expected 0 (off) or 1..=99",
                self.rt_loop.fifo_priority
            ));
        }
        self.estimator.validate().map_err(ConfigError::Invalid)?;
        if self.estimator.kind == EstimatorKind::Ideal && self.imu.backend != BackendKind::Sim {
            return bad(format!(
                "estimator.kind = \"ideal\" needs the exact attitude only the sim backend provides; \
                 imu.backend = {:?} gives raw gyro/accelerometer: use \"complementary\"",
                self.imu.backend
            ));
        }
        self.failsafe.validate().map_err(ConfigError::Invalid)?;
        self.esc_outputs().map_err(ConfigError::Invalid)?;
        self.imu_axis_map().map_err(ConfigError::Invalid)?;
        if let Some(hz) = self.linux.imu_sample_hz
            && !(hz.is_finite() && hz > 0.0 && hz <= 32_000.0)
        {
            return bad(format!(
                "linux.imu_sample_hz = {hz}: expected 0 < hz <= 32000"
            ));
        }
        if !(1..=4096).contains(&self.linux.imu_buffer_length) {
            return bad(format!(
                "linux.imu_buffer_length = {}: expected 1..=4096 scans",
                self.linux.imu_buffer_length
            ));
        }
        if !(self.linux.pwm_permission_wait_s >= 0.0 && self.linux.pwm_permission_wait_s <= 60.0) {
            return bad(format!(
                "linux.pwm_permission_wait_s = {}: expected 0..=60",
                self.linux.pwm_permission_wait_s
            ));
        }
        self.validate_imu_conditioning()
            .map_err(ConfigError::Invalid)?;
        self.watchdog.validate().map_err(ConfigError::Invalid)?;
        self.preflight.validate().map_err(ConfigError::Invalid)?;
        self.battery.validate().map_err(ConfigError::Invalid)?;
        self.gains
            .validate()
            .map_err(|e| ConfigError::Invalid(format!("gains: {e}")))?;
        self.pid
            .validate()
            .map_err(|e| ConfigError::Invalid(format!("pid: {e}")))?;
        Ok(())
    }

    /// Ranges of the IMU range/filter and gyro-conditioning keys.
    fn validate_imu_conditioning(&self) -> Result<(), String> {
        let l = &self.linux;
        let nyquist = f64::from(self.rt_loop.rate_hz) / 2.0;
        let opt = |key: &str, v: Option<f64>, hi: f64, strict: bool| match v {
            Some(x) if !(x.is_finite() && x > 0.0 && (x < hi || (!strict && x == hi))) => {
                Err(format!(
                    "linux.{key} = {x}: expected 0 < value {} {hi}",
                    if strict { "<" } else { "<=" }
                ))
            }
            _ => Ok(()),
        };
        opt("imu_accel_scale", l.imu_accel_scale, 1.0, false)?;
        opt("imu_gyro_scale", l.imu_gyro_scale, 0.1, false)?;
        opt("imu_filter_hz", l.imu_filter_hz, 10_000.0, false)?;
        opt("gyro_lpf_hz", l.gyro_lpf_hz, nyquist, true)?;
        opt("gyro_notch_hz", l.gyro_notch_hz, nyquist, true)?;
        if let Some(f0) = l.gyro_notch_hz
            && !(l.gyro_notch_bw_hz > 0.0 && l.gyro_notch_bw_hz <= f0)
        {
            return Err(format!(
                "linux.gyro_notch_bw_hz = {}: expected 0 < value <= gyro_notch_hz = {f0}",
                l.gyro_notch_bw_hz
            ));
        }
        if !(l.gyro_cal_s.is_finite() && (0.0..=30.0).contains(&l.gyro_cal_s)) {
            return Err(format!(
                "linux.gyro_cal_s = {}: expected 0..=30 s",
                l.gyro_cal_s
            ));
        }
        for (key, v) in [
            ("gyro_cal_still_rad_s", l.gyro_cal_still_rad_s),
            ("gyro_cal_max_bias_rad_s", l.gyro_cal_max_bias_rad_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return Err(format!("linux.{key} = {v}: expected 0 < value <= 1 rad/s"));
            }
        }
        if self.linux.imu_interface == ImuInterface::Sysfs
            && (l.imu_accel_scale.is_some()
                || l.imu_gyro_scale.is_some()
                || l.imu_filter_hz.is_some())
        {
            return Err(
                "linux.imu_accel_scale / imu_gyro_scale / imu_filter_hz need imu_interface = \"buffer\""
                    .into(),
            );
        }
        Ok(())
    }

    /// The gyro conditioner the Linux IMU's samples go through.
    pub fn gyro_filter_config(&self) -> crate::estimator::gyro_filter::GyroFilterConfig {
        let l = &self.linux;
        crate::estimator::gyro_filter::GyroFilterConfig {
            sample_hz: f64::from(self.rt_loop.rate_hz),
            lpf_hz: l.gyro_lpf_hz,
            notch_hz: l.gyro_notch_hz,
            notch_bw_hz: l.gyro_notch_bw_hz,
            cal_s: l.gyro_cal_s,
            cal_still_rad_s: l.gyro_cal_still_rad_s,
            cal_max_bias_rad_s: l.gyro_cal_max_bias_rad_s,
        }
    }

    /// The chip→body map: `linux.imu_rotation` if given, else `linux.imu_axes`; mirrored maps
    /// are refused.
    pub fn imu_axis_map(&self) -> Result<crate::backend::linux::AxisMap, String> {
        use crate::backend::linux::AxisMap;
        match self.linux.imu_rotation {
            Some(m) => AxisMap::from_matrix(m).map_err(|e| format!("linux.imu_rotation: {e}")),
            None => {
                AxisMap::parse(&self.linux.imu_axes).map_err(|e| format!("linux.imu_axes: {e}"))
            }
        }
    }

    /// The IIO IMU's settings.
    pub fn iio_config(&self) -> Result<crate::backend::linux::IioConfig, String> {
        Ok(crate::backend::linux::IioConfig {
            sysfs_root: self.linux.sysfs_root.clone(),
            gyro_device: self.linux.gyro_device.clone(),
            accel_device: self.linux.accel_device.clone(),
            axes: self.imu_axis_map()?,
            use_mount_matrix: self.linux.use_mount_matrix,
        })
    }

    /// The Linux IMU, through the configured interface, its gyro conditioned
    /// ([`Config::gyro_filter_config`]).
    pub fn open_linux_imu(&self) -> Result<Box<dyn crate::backend::Imu + Send>, String> {
        use crate::backend::linux::conditioned::ConditionedImu;
        use crate::estimator::gyro_filter::GyroConditioner;
        let raw = self.open_linux_imu_raw()?;
        Ok(Box::new(ConditionedImu::new(
            raw,
            GyroConditioner::new(self.gyro_filter_config()),
        )))
    }

    /// The Linux IMU without the gyro conditioning (the `sensors` bench command shows raw rates).
    pub fn open_linux_imu_raw(&self) -> Result<Box<dyn crate::backend::Imu + Send>, String> {
        use crate::backend::linux::iio_buffer::{IioBufferConfig, IioBufferImu};
        match self.linux.imu_interface {
            ImuInterface::Sysfs => {
                let imu = crate::backend::linux::IioImu::open(&self.iio_config()?)
                    .map_err(|e| format!("IIO IMU: {e}"))?;
                Ok(Box::new(imu))
            }
            ImuInterface::Buffer => {
                let c = IioBufferConfig {
                    sysfs_root: self.linux.sysfs_root.clone(),
                    dev_root: self.linux.dev_root.clone(),
                    device: self.linux.gyro_device.clone(),
                    axes: self.imu_axis_map()?,
                    use_mount_matrix: self.linux.use_mount_matrix,
                    sample_hz: self.linux.imu_sample_hz,
                    attrs: [
                        ("in_accel_scale", self.linux.imu_accel_scale),
                        ("in_anglvel_scale", self.linux.imu_gyro_scale),
                    ]
                    .into_iter()
                    .filter_map(|(a, v)| v.map(|v| (a.to_string(), format!("{v}"))))
                    .chain(
                        self.linux
                            .imu_attrs
                            .iter()
                            .map(|[a, v]| (a.clone(), v.clone())),
                    )
                    .collect(),
                    filter_hz: self.linux.imu_filter_hz,
                    trigger: self.linux.imu_trigger.clone(),
                    buffer_length: self.linux.imu_buffer_length,
                };
                let imu = IioBufferImu::open(&c).map_err(|e| format!("IIO buffered IMU: {e}"))?;
                Ok(Box::new(imu))
            }
        }
    }

    /// The ESC pulse table (`\[esc\]` over `linux.pwm_pulse_{min,max}_ns`), validated.
    pub fn esc_outputs(&self) -> Result<crate::esc::EscOutputs, String> {
        crate::esc::EscOutputs::resolve(
            &self.esc,
            self.linux.pwm_pulse_min_ns,
            self.linux.pwm_pulse_max_ns,
            self.linux.pwm_period_ns,
        )
    }

    /// The sysfs PWM backend's settings.
    pub fn pwm_config(&self) -> Result<crate::backend::linux::PwmConfig, String> {
        Ok(crate::backend::linux::PwmConfig {
            sysfs_root: self.linux.sysfs_root.clone(),
            chip: self.linux.pwm_chip,
            channels: self.linux.pwm_channels,
            period_ns: self.linux.pwm_period_ns,
            esc: self.esc_outputs()?,
            permission_wait: std::time::Duration::from_secs_f64(
                self.linux.pwm_permission_wait_s.clamp(0.0, 60.0),
            ),
        })
    }

    /// Serial bytes per second the telemetry stream needs against what the baud rate gives
    /// (8N1 = 10 bits per byte), unauthenticated frames.
    pub fn telemetry_link_load(&self) -> f64 {
        let frame = protocol::MessageType::Telemetry.frame_len() as f64;
        frame * f64::from(self.telemetry.rate_hz) / (f64::from(self.serial.baud) / 10.0)
    }

    /// The down-link's periodic streams (telemetry and heartbeats) against the line rate, for a
    /// keyed (`authenticated`) or insecure link; an error above 90 % that says what to change.
    pub fn check_link_budget(
        &self,
        authenticated: bool,
    ) -> Result<protocol::budget::Budget, String> {
        use protocol::MessageType::{Heartbeat, LinkStatus, Telemetry, VehicleHealth};
        use protocol::budget::{Budget, MAX_LINK_LOAD, frame_bytes, vehicle_downlink};
        let (tel_hz, hb_hz) = (
            f64::from(self.telemetry.rate_hz),
            f64::from(self.telemetry.heartbeat_hz),
        );
        let ls_hz = f64::from(protocol::wire::link_status::LINK_STATUS_HZ);
        let vh_hz = f64::from(protocol::wire::vehicle_health::VEHICLE_HEALTH_HZ);
        let b = Budget::of(
            &vehicle_downlink(tel_hz, hb_hz),
            authenticated,
            self.serial.baud,
        );
        if b.fits() {
            return Ok(b);
        }
        let hb = hb_hz * frame_bytes(Heartbeat, authenticated) as f64
            + ls_hz * frame_bytes(LinkStatus, authenticated) as f64
            + vh_hz * frame_bytes(VehicleHealth, authenticated) as f64;
        let max_hz = Budget::max_rate(Telemetry, authenticated, self.serial.baud, hb).floor();
        let need_baud = (b.bytes_per_s * 10.0 / MAX_LINK_LOAD).ceil();
        Err(format!(
            "link budget: {} telemetry frames ({} B) at {tel_hz} Hz + heartbeats ({} B) at {hb_hz} Hz \
             + link status ({} B) at {ls_hz} Hz + vehicle health ({} B) at {vh_hz} Hz need {:.0} B/s, {:.0} % of {} baud ({:.0} B/s at 8N1); the limit is {:.0} %. Lower \
             telemetry.rate_hz / --telemetry-hz to {max_hz} or less (it must divide the loop rate), or \
             raise serial.baud / --baud to at least {need_baud:.0} (docs/protocol.md §8)",
            if authenticated {
                "authenticated"
            } else {
                "unauthenticated"
            },
            frame_bytes(Telemetry, authenticated),
            frame_bytes(Heartbeat, authenticated),
            frame_bytes(LinkStatus, authenticated),
            frame_bytes(VehicleHealth, authenticated),
            b.bytes_per_s,
            b.load() * 100.0,
            self.serial.baud,
            b.line_bytes_per_s,
            MAX_LINK_LOAD * 100.0,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimator_section_defaults_to_mahony_and_is_validated() {
        let c = Config::parse("").expect("parses");
        assert_eq!(c.estimator, EstimatorConfig::default());
        assert_eq!(c.estimator.kind, EstimatorKind::Mahony);

        let e = Config::parse("[estimator]\nkind = \"kalman\"").expect_err("unknown kind");
        assert!(e.contains("kalman"), "{e}");
        let e = Config::parse("[estimator]\ntau = 0.5").expect_err("unknown key");
        assert!(e.contains("tau"), "{e}");

        let c = Config::parse("[estimator]\ntau_s = 0.0").expect("parses");
        let e = c.validate().expect_err("tau 0").to_string();
        assert!(e.contains("estimator.tau_s"), "{e}");
        let c = Config::parse("[estimator]\naccel_reject = 12.0").expect("parses");
        let e = c.validate().expect_err("gate above g").to_string();
        assert!(e.contains("estimator.accel_reject"), "{e}");

        // ideal flies the simulator's exact attitude: fine with the sim IMU, refused with IIO.
        let c = Config::parse("[estimator]\nkind = \"ideal\"").expect("parses");
        c.validate().expect("ideal with the sim backend");
        let c = Config::parse("[imu]\nbackend = \"linux\"\n[estimator]\nkind = \"ideal\"")
            .expect("parses");
        let e = c
            .validate()
            .expect_err("ideal without exact attitude")
            .to_string();
        assert!(e.contains("ideal") && e.contains("complementary"), "{e}");
    }

    #[test]
    fn stale_after_is_checked_as_the_hold_horizon() {
        let c =
            Config::parse("[failsafe]\nstale_after_s = 0.8\nlevel_after_s = 2.0").expect("parses");
        let e = c.validate().expect_err("too long a horizon").to_string();
        assert!(e.contains("stale_after_s"), "{e}");
    }

    #[test]
    fn empty_file_is_all_defaults_and_valid() {
        let c = Config::parse("").expect("parses");
        assert_eq!(c, Config::default());
        c.validate().expect("defaults valid");
    }

    #[test]
    fn full_example_parses() {
        let text = r#"
            [serial]
            device = "/dev/ttyS1"
            baud = 9600
            [imu]
            backend = "linux"
            [motors]
            backend = "sim"
            [sim]
            addr = "127.0.0.1:15000"
            [linux]
            imu_axes = ["y", "x", "-z"]
            pwm_channels = [3, 2, 1, 0]
            [telemetry]
            rate_hz = 5
            [loop]
            fifo_priority = 0
            cpu = 1
            [failsafe]
            level_after_s = 0.8
            [estimator]
            kind = "complementary"
            tau_s = 1.5
            accel_reject = 1.0
            [gains]
            k3 = [40.0, 45.0]
        "#;
        let c = Config::parse(text).expect("parses");
        assert_eq!(c.serial.baud, 9600);
        assert_eq!(c.imu.backend, BackendKind::Linux);
        assert_eq!(c.linux.pwm_channels, [3, 2, 1, 0]);
        assert_eq!(c.rt_loop.cpu, Some(1));
        assert_eq!(c.failsafe.level_after_s, 0.8);
        assert_eq!(c.failsafe.stale_after_s, 0.2);
        assert_eq!(c.gains.k3, [40.0, 45.0]);
        assert_eq!(c.gains.a51, AirGains::flight().a51);
        assert_eq!(
            c.estimator,
            EstimatorConfig {
                kind: EstimatorKind::Complementary,
                tau_s: 1.5,
                accel_reject: 1.0,
                ..EstimatorConfig::default()
            }
        );
        c.validate().expect("valid");
        // 42 B (2 header + 36 payload + 4 CRC-32C) × 5 Hz over 960 B/s.
        assert!((c.telemetry_link_load() - 210.0 / 960.0).abs() < 1e-9);
    }

    #[test]
    fn malformed_and_invalid_configs_say_what_is_wrong() {
        let e = Config::parse("[serial]\nbaud = \"fast\"").expect_err("type error");
        assert!(e.contains("baud"), "{e}");
        let e = Config::parse("[serail]\n").expect_err("unknown table");
        assert!(e.contains("serail"), "{e}");
        let mut c = Config::default();
        c.telemetry.rate_hz = 7;
        assert!(
            c.validate()
                .expect_err("7 does not divide 1000")
                .to_string()
                .contains("telemetry.rate_hz")
        );
        let mut c = Config::default();
        c.failsafe.descent_speed = -1.0;
        assert!(
            c.validate()
                .expect_err("negative")
                .to_string()
                .contains("descent_speed")
        );
        let e = Config::parse("[linux]\nfilter_tau_s = 0.5").expect_err("moved to [estimator]");
        assert!(e.contains("filter_tau_s"), "{e}");
        let e = Config::load(Path::new("/nonexistent/onboard.toml")).expect_err("missing file");
        assert!(e.to_string().contains("/nonexistent/onboard.toml"));
    }

    #[test]
    fn imu_range_filter_and_gyro_conditioning_keys_are_checked_and_applied() {
        let c = Config::parse(
            "[linux]\nimu_interface = \"buffer\"\nimu_accel_scale = 0.004788\ngyro_lpf_hz = 80.0\n\
             gyro_notch_hz = 150.0\n",
        )
        .expect("parses");
        c.validate().expect("valid");
        let f = c.gyro_filter_config();
        assert_eq!(
            (f.sample_hz, f.lpf_hz, f.notch_hz),
            (1000.0, Some(80.0), Some(150.0))
        );
        assert_eq!((f.cal_s, f.cal_still_rad_s), (2.0, 0.05));
        for (text, key) in [
            ("[linux]\ngyro_lpf_hz = 500.0", "linux.gyro_lpf_hz"),
            (
                "[linux]\ngyro_notch_hz = 100.0\ngyro_notch_bw_hz = 120.0",
                "gyro_notch_bw_hz",
            ),
            ("[linux]\ngyro_cal_s = -1.0", "linux.gyro_cal_s"),
            (
                "[linux]\ngyro_cal_still_rad_s = 0.0",
                "gyro_cal_still_rad_s",
            ),
            (
                "[linux]\nimu_accel_scale = 0.004788",
                "imu_interface = \"buffer\"",
            ),
            ("[battery]\nsource = \"iio\"", "battery.iio_device"),
        ] {
            let e = Config::parse(text)
                .expect("parses")
                .validate()
                .expect_err(text)
                .to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
    }

    #[test]
    fn the_config_reference_in_deploy_md_parses_and_shows_the_defaults() {
        let doc =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/deploy.md"))
                .expect("docs/deploy.md");
        let section = doc
            .split("### Onboard config reference")
            .nth(1)
            .expect("the section");
        let block = section
            .split("```toml\n")
            .nth(1)
            .and_then(|b| b.split("```").next())
            .expect("a toml block");
        let c = Config::parse(block).unwrap_or_else(|e| panic!("docs/deploy.md example: {e}"));
        c.validate().expect("the example is valid");
        let d = Config::default();
        assert_eq!(c.gains, d.gains, "[gains] as AirGains::flight()");
        assert_eq!(c.estimator.kind, d.estimator.kind);
        assert_eq!(c.estimator.mahony.kp, d.estimator.mahony.kp);
        assert_eq!(c.estimator.tau_s, d.estimator.tau_s);
        assert_eq!(c.battery, d.battery);
        assert_eq!(c.linux.gyro_cal_s, d.linux.gyro_cal_s);
    }
}
