//! The ground daemon's TOML configuration. Every field has a default, so an empty file (or none) is a
//! valid configuration for flying against sim-link; `docs/deploy.md` has the full reference.
//!
//! ```toml
//! [vehicle]
//! name = "hummingbird"
//!
//! [serial]
//! device = "/dev/ttyUSB0"   # the radio; required (here or --serial)
//! baud = 57600
//!
//! [pose]
//! source = "natnet"          # or "sim"
//! bind = "0.0.0.0:1511"
//! multicast = "239.255.42.99"
//! rigid_body_id = 1
//!
//! [mission]
//! scenario = "paper-18"      # or a path to a scenario TOML
//!
//! [gains]                    # any subset of ground::gains::GroundGains
//! a41 = [2.5, 2.5]
//!
//! [filter]                   # ground::pose_filter::PoseFilterParams
//! pos_noise_std_m = 0.0005
//! ```

use std::net::{Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;

use crate::gains::GroundGains;
use crate::pose::NatNetSettings;
use crate::pose::natnet::{AxisMap, NatNetVersion};
use crate::pose_filter::PoseFilterParams;
use crate::station::StationConfig;

/// A configuration problem, with enough context to fix it.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid TOML for this schema.
    #[error("malformed config {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// A value is out of range.
    #[error("invalid config: {0}")]
    Invalid(String),
}

/// `[vehicle]`: which vehicle this ground station flies. The ground side needs no physical parameters
/// (the law's ground lines use only g and the gains); the name goes into logs and the summary.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleConfig {
    /// Free-form vehicle name.
    pub name: String,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        Self {
            name: "quadrotor".into(),
        }
    }
}

/// `[serial]`: the radio.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SerialConfig {
    /// Device path (`/dev/ttyUSB0`, `/dev/serial/by-id/...`, a PTY from sim-link).
    pub device: Option<String>,
    /// Line rate [bit/s]; must match the radio's air/UART setting.
    pub baud: u32,
}

impl Default for SerialConfig {
    fn default() -> Self {
        Self {
            device: None,
            baud: 57_600,
        }
    }
}

/// Which pose source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum PoseKind {
    /// Datagrams from sim-link.
    Sim,
    /// OptiTrack Motive over NatNet.
    Natnet,
}

/// `[pose]`: where the vehicle's pose comes from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseConfig {
    /// `sim` or `natnet`.
    pub source: PoseKind,
    /// Local address to listen on; default 127.0.0.1:14600 for sim, 0.0.0.0:1511 for NatNet.
    pub bind: Option<SocketAddr>,
    /// NatNet multicast group (Motive's default is 239.255.42.99); unset for unicast.
    pub multicast: Option<Ipv4Addr>,
    /// Local interface address for the multicast join.
    pub interface: Ipv4Addr,
    /// NatNet Motive server: its address, `"192.168.1.10"` (command port 1510) or `"host:port"`. Set,
    /// the ground connects on the command channel and takes the version, clock and unicast/multicast
    /// from Motive (docs/natnet.md); unset, it only listens.
    pub server: Option<String>,
    /// NatNet bitstream version ("3.0", "4.0", "4.1", ...; Motive 2.x streams 3.x, Motive 3.0 4.0 with
    /// the 3.x layout, Motive 3.1+ 4.1+). Unset: the server's, or 4.1 when only listening.
    pub natnet_version: Option<NatNetVersion>,
    /// Motive streaming id of the vehicle's rigid body.
    pub rigid_body_id: i32,
    /// Or the rigid body's name in Motive (needs `server`; overrides `rigid_body_id`).
    pub rigid_body_name: Option<String>,
    /// Motive axis feeding north, east, down (default Motive Y-up: `["+x", "+z", "-y"]`).
    pub axis_map: Vec<String>,
    /// NatNet latency to assume when a frame carries no usable stamps (no server clock) [ms] (sim
    /// sends its own).
    pub latency_ms: f64,
    /// Where to send mission status datagrams when the source is NatNet (sim-link's status port).
    pub status_to: Option<SocketAddr>,
}

impl Default for PoseConfig {
    fn default() -> Self {
        Self {
            source: PoseKind::Sim,
            bind: None,
            multicast: None,
            interface: Ipv4Addr::UNSPECIFIED,
            server: None,
            natnet_version: None,
            rigid_body_id: 1,
            rigid_body_name: None,
            axis_map: vec!["+x".into(), "+z".into(), "-y".into()],
            latency_ms: 5.0,
            status_to: None,
        }
    }
}

impl PoseConfig {
    /// The address to bind.
    pub fn bind_addr(&self) -> SocketAddr {
        self.bind.unwrap_or_else(|| match self.source {
            PoseKind::Sim => SocketAddr::from(([127, 0, 0, 1], 14_600)),
            PoseKind::Natnet => SocketAddr::from(([0, 0, 0, 0], 1_511)),
        })
    }

    /// NatNet receiver settings.
    pub fn natnet(&self) -> Result<NatNetSettings, ConfigError> {
        let server = self.server.as_deref().map(parse_server).transpose()?;
        if self.rigid_body_name.is_some() && server.is_none() {
            return Err(ConfigError::Invalid(
                "pose.rigid_body_name needs pose.server (the name is looked up in Motive's model list)"
                    .into(),
            ));
        }
        Ok(NatNetSettings {
            bind: self.bind_addr(),
            multicast: self.multicast,
            interface: self.interface,
            server,
            version: self.natnet_version,
            rigid_body_id: self.rigid_body_id,
            rigid_body_name: self.rigid_body_name.clone(),
            axis_map: AxisMap::parse(&self.axis_map).map_err(ConfigError::Invalid)?,
            latency: Duration::from_secs_f64(self.latency_ms.max(0.0) / 1000.0),
            status_to: self.status_to,
        })
    }
}

/// A NatNet server address: `host:port`, or an IPv4 address with Motive's command port 1510.
fn parse_server(s: &str) -> Result<SocketAddr, ConfigError> {
    s.parse::<SocketAddr>()
        .or_else(|_| {
            s.parse::<Ipv4Addr>()
                .map(|ip| SocketAddr::from((ip, crate::pose::natnet::command::COMMAND_PORT)))
        })
        .map_err(|_| {
            ConfigError::Invalid(format!(
                "pose.server = {s:?} is not an address like 192.168.1.10 or 192.168.1.10:1510"
            ))
        })
}

/// `[mission]`: what to fly.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MissionConfig {
    /// Built-in scenario name (`paper-15`, `paper-18`, `hover`) or path to a scenario TOML.
    pub scenario: String,
    /// Fly only the first `duration_s` seconds of the scenario, then land [s].
    pub duration_s: Option<f64>,
    /// Arm and take off as soon as pose arrives.
    pub auto_start: bool,
    /// Landing descent speed [m/s].
    pub land_speed_m_s: f64,
    /// Height that counts as touched down [m].
    pub touchdown_height_m: f64,
    /// Setpoints sent before the arm command [ms].
    pub pre_arm_ms: u64,
    /// Longest wait for the vehicle to lift off after arming [s], 1..=60: until it has, the
    /// mission clock stands still while the reference leads it (docs/failsafe.md, "Take-off");
    /// past this the mission aborts to land.
    pub takeoff_timeout_s: f64,
    /// After SIGINT, how long a landing may take before the ground disarms regardless [s], 1..=600.
    pub shutdown_land_timeout_s: f64,
    /// Flying without fresh telemetry this long aborts the mission to land [s], 0.5..=60.
    pub blind_abort_s: f64,
    /// Distance from the reference above which the mission aborts to land [m], 0.1..=50.
    pub max_tracking_error_m: f64,
    /// How long the error must stay above `max_tracking_error_m` before the abort [s], 0..=10.
    pub tracking_error_hold_s: f64,
    /// After a vehicle failsafe stage or a stretch without telemetry, the tracking error is not
    /// checked for this long [s], 0..=120 (the vehicle flies back from its drift).
    pub tracking_error_grace_s: f64,
    /// Horizontal distance from the origin beyond which the mission aborts to land [m], 0.5..=1000.
    pub geofence_radius_m: f64,
    /// Height above the floor beyond which the mission aborts to land [m], 0.2..=100.
    pub geofence_height_m: f64,
    /// After attaching to a vehicle found armed: `land` (default), `hold` or `resume`.
    pub on_attach: crate::station::AttachMode,
    /// Upload the scenario's reference before arm so that the vehicle flies it through a gap in
    /// the setpoints (the trajectory preview, docs/failsafe.md "Preview"); `false` flies the
    /// hold and the short failsafe stages only, as a vehicle without the feature.
    pub preview: bool,
}

impl Default for MissionConfig {
    fn default() -> Self {
        Self {
            scenario: "paper-18".into(),
            duration_s: None,
            auto_start: true,
            land_speed_m_s: 0.3,
            touchdown_height_m: 0.05,
            pre_arm_ms: 300,
            takeoff_timeout_s: 5.0,
            shutdown_land_timeout_s: 10.0,
            blind_abort_s: 5.0,
            max_tracking_error_m: 2.0,
            tracking_error_hold_s: 0.5,
            tracking_error_grace_s: 10.0,
            geofence_radius_m: 20.0,
            geofence_height_m: 5.0,
            on_attach: crate::station::AttachMode::Land,
            preview: true,
        }
    }
}

/// `[link]`: frame timing.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkConfig {
    /// Setpoint frame rate [Hz] (paper: 50).
    pub setpoint_hz: f64,
    /// Heartbeat period [ms].
    pub heartbeat_ms: u64,
    /// Command resend delay [ms].
    pub command_retry_ms: u64,
    /// Sends per command before giving up [count].
    pub command_attempts: u32,
    /// Setpoints stop when the newest pose is older than this [ms].
    pub pose_timeout_ms: u64,
    /// Telemetry older than this: vehicle link degraded, integrators frozen [ms], 100..=5000.
    pub telemetry_timeout_ms: u64,
    /// Nothing from the vehicle this long: vehicle link lost [ms], telemetry_timeout_ms..=60000.
    pub link_lost_ms: u64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            setpoint_hz: 50.0,
            heartbeat_ms: 500,
            command_retry_ms: 100,
            command_attempts: 30,
            pose_timeout_ms: 200,
            telemetry_timeout_ms: 500,
            link_lost_ms: 2000,
        }
    }
}

/// `[realtime]`: scheduling of the daemon.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RealtimeConfig {
    /// SCHED_FIFO priority 1..=99 for the ground process; 0 keeps SCHED_OTHER. Default 40: above
    /// ordinary processes, below the onboard daemon's loop (50) when both run on one machine (sim).
    pub fifo_priority: i32,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self { fifo_priority: 40 }
    }
}

/// `[telemetry]`: outputs.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct TelemetryConfig {
    /// Telemetry CSV path; unset for none.
    pub csv: Option<PathBuf>,
    /// JSON summary written at exit; unset for none.
    pub summary_json: Option<PathBuf>,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// `[vehicle]`.
    pub vehicle: VehicleConfig,
    /// `[serial]`.
    pub serial: SerialConfig,
    /// `[pose]`.
    pub pose: PoseConfig,
    /// `[mission]`.
    pub mission: MissionConfig,
    /// `[link]`.
    pub link: LinkConfig,
    /// `[gains]`: ground-side gains, paper values by default.
    pub gains: GroundGains,
    /// `controller = "backstepping" | "pid"`: the law to fly (default backstepping); the vehicle
    /// must be configured the same (checked before arming, docs/baseline.md).
    pub controller: common::controller_kind::ControllerKind,
    /// `[pid]`: the PID cascade's ground gains (ground::pid::PidGroundGains), tuned values by default.
    pub pid: crate::pid::PidGroundGains,
    /// `[filter]`: the pose filter's noise model.
    pub filter: PoseFilterParams,
    /// `[telemetry]`.
    pub telemetry: TelemetryConfig,
    /// `[realtime]`.
    pub realtime: RealtimeConfig,
    /// `auth = "off"` or `[auth] key_file = "…"` (and `state_file`): the radio link's
    /// authentication (docs/deploy.md). Neither: the daemon refuses to start without `--key` or
    /// `--insecure`.
    pub auth: common::link_auth::AuthConfig,
    /// `[mavlink]`: the GCS bridge (off unless `url` is set; docs/mavlink.md).
    pub mavlink: crate::mavlink_bridge::MavlinkConfig,
}

impl Config {
    /// Parses TOML text (`path` is only for messages).
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.into(),
            message: e.to_string(),
        })
    }

    /// Reads and parses a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.into(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// The up-link's periodic streams (setpoints and heartbeats) against the line rate, for a keyed
    /// (`authenticated`) or insecure link; an error above 90 % that says what to change.
    pub fn check_link_budget(
        &self,
        authenticated: bool,
    ) -> Result<protocol::budget::Budget, String> {
        use protocol::MessageType::{Heartbeat, MissionClock, Setpoint};
        use protocol::budget::{Budget, MAX_LINK_LOAD, frame_bytes, ground_uplink};
        let hb_hz = 1000.0 / self.link.heartbeat_ms.max(1) as f64;
        let b = Budget::of(
            &ground_uplink(self.link.setpoint_hz, hb_hz),
            authenticated,
            self.serial.baud,
        );
        if b.fits() {
            return Ok(b);
        }
        let hb = hb_hz * frame_bytes(Heartbeat, authenticated) as f64
            + frame_bytes(MissionClock, authenticated) as f64
                * f64::from(protocol::wire::preview::MISSION_CLOCK_HZ);
        let max_hz = Budget::max_rate(Setpoint, authenticated, self.serial.baud, hb).floor();
        let need_baud = (b.bytes_per_s * 10.0 / MAX_LINK_LOAD).ceil();
        Err(format!(
            "link budget: {} setpoint frames ({} B) at {} Hz + heartbeats ({} B) every {} ms + the \
             1 Hz mission clock need {:.0} B/s, {:.0} % of {} baud ({:.0} B/s at 8N1); the limit is {:.0} %. Lower \
             link.setpoint_hz to {max_hz} or less, or raise serial.baud / --baud to at least {need_baud:.0} \
             (57600 is the next standard rate that fits: docs/protocol.md §8)",
            if authenticated {
                "authenticated"
            } else {
                "unauthenticated"
            },
            frame_bytes(Setpoint, authenticated),
            self.link.setpoint_hz,
            frame_bytes(Heartbeat, authenticated),
            self.link.heartbeat_ms,
            b.bytes_per_s,
            b.load() * 100.0,
            self.serial.baud,
            b.line_bytes_per_s,
            MAX_LINK_LOAD * 100.0,
        ))
    }

    /// Every numeric value of the file with its range and unit: `(key, value, min, max, unit)`, bounds
    /// inclusive. NaN is outside every range. The ranges are what the ground can fly with, not what
    /// the types hold: `touchdown_height_m = 0.6` would disarm in the air, `command_attempts = 0` would
    /// never command.
    pub fn ranges(&self) -> Vec<(&'static str, f64, f64, f64, &'static str)> {
        let (m, l, f) = (&self.mission, &self.link, &self.filter);
        vec![
            (
                "serial.baud",
                f64::from(self.serial.baud),
                1200.0,
                4e6,
                "bit/s",
            ),
            ("pose.latency_ms", self.pose.latency_ms, 0.0, 500.0, "ms"),
            (
                "mission.duration_s",
                m.duration_s.unwrap_or(1.0),
                0.1,
                86_400.0,
                "s",
            ),
            ("mission.land_speed_m_s", m.land_speed_m_s, 0.05, 2.0, "m/s"),
            (
                "mission.touchdown_height_m",
                m.touchdown_height_m,
                0.0,
                0.15,
                "m",
            ),
            (
                "mission.pre_arm_ms",
                m.pre_arm_ms as f64,
                100.0,
                10_000.0,
                "ms",
            ),
            (
                "mission.takeoff_timeout_s",
                m.takeoff_timeout_s,
                1.0,
                60.0,
                "s",
            ),
            (
                "mission.shutdown_land_timeout_s",
                m.shutdown_land_timeout_s,
                1.0,
                600.0,
                "s",
            ),
            ("mission.blind_abort_s", m.blind_abort_s, 0.5, 60.0, "s"),
            (
                "mission.max_tracking_error_m",
                m.max_tracking_error_m,
                0.1,
                50.0,
                "m",
            ),
            (
                "mission.tracking_error_hold_s",
                m.tracking_error_hold_s,
                0.0,
                10.0,
                "s",
            ),
            (
                "mission.tracking_error_grace_s",
                m.tracking_error_grace_s,
                0.0,
                120.0,
                "s",
            ),
            (
                "mission.geofence_radius_m",
                m.geofence_radius_m,
                0.5,
                1000.0,
                "m",
            ),
            (
                "mission.geofence_height_m",
                m.geofence_height_m,
                0.2,
                100.0,
                "m",
            ),
            ("link.setpoint_hz", l.setpoint_hz, 1.0, 1000.0, "Hz"),
            (
                "link.heartbeat_ms",
                l.heartbeat_ms as f64,
                50.0,
                5000.0,
                "ms",
            ),
            (
                "link.command_retry_ms",
                l.command_retry_ms as f64,
                10.0,
                5000.0,
                "ms",
            ),
            (
                "link.command_attempts",
                f64::from(l.command_attempts),
                1.0,
                1000.0,
                "count",
            ),
            (
                "link.pose_timeout_ms",
                l.pose_timeout_ms as f64,
                10.0,
                2000.0,
                "ms",
            ),
            (
                "link.telemetry_timeout_ms",
                l.telemetry_timeout_ms as f64,
                100.0,
                5000.0,
                "ms",
            ),
            (
                "link.link_lost_ms",
                l.link_lost_ms as f64,
                100.0,
                60_000.0,
                "ms",
            ),
            ("filter.pos_noise_std_m", f.pos_noise_std_m, 1e-6, 1.0, "m"),
            (
                "filter.psi_noise_std_rad",
                f.psi_noise_std_rad,
                1e-6,
                1.0,
                "rad",
            ),
            ("filter.pos_jerk_psd", f.pos_jerk_psd, 1e-6, 1e6, "m²/s⁵"),
            (
                "filter.input_jerk_psd",
                f.input_jerk_psd,
                1e-6,
                1e6,
                "m²/s⁵",
            ),
            ("filter.adapt_tau_s", f.adapt_tau_s, 0.0, 10.0, "s"),
            (
                "filter.still_min_bandwidth_rad_s",
                f.still_min_bandwidth_rad_s,
                0.1,
                100.0,
                "rad/s",
            ),
            (
                "filter.input_jerk_psd_max",
                f.input_jerk_psd_max,
                1e-6,
                1e6,
                "m²/s⁵",
            ),
            (
                "filter.min_bandwidth_rad_s",
                f.min_bandwidth_rad_s,
                0.0,
                100.0,
                "rad/s",
            ),
            ("filter.psi_jerk_psd", f.psi_jerk_psd, 1e-6, 1e6, "rad²/s⁵"),
            ("filter.reset_after_s", f.reset_after_s, 0.01, 10.0, "s"),
            ("filter.gate_m", f.gate_m, 0.01, 10.0, "m"),
            (
                "filter.gate_run_loss",
                f64::from(f.gate_run_loss),
                1.0,
                1000.0,
                "count",
            ),
            (
                "filter.max_extrapolation_s",
                f.max_extrapolation_s,
                0.0,
                1.0,
                "s",
            ),
            (
                "filter.frozen_run",
                f64::from(f.frozen_run),
                0.0,
                1000.0,
                "count",
            ),
            (
                "realtime.fifo_priority",
                f64::from(self.realtime.fifo_priority),
                0.0,
                99.0,
                "",
            ),
        ]
    }

    /// Checks ranges that the types cannot express ([`Config::ranges`]) and values that contradict
    /// each other.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        for (key, v, lo, hi, unit) in self.ranges() {
            // `contains` is false for NaN.
            if !(lo..=hi).contains(&v) {
                return bad(format!("{key} = {v} is outside {lo}..={hi} {unit}"));
            }
        }
        if self.link.link_lost_ms < self.link.telemetry_timeout_ms {
            return bad(format!(
                "link.link_lost_ms = {} is below link.telemetry_timeout_ms = {}: the link would be lost \
                 before it is degraded",
                self.link.link_lost_ms, self.link.telemetry_timeout_ms
            ));
        }
        if (self.link.pose_timeout_ms as f64) < 1000.0 / self.link.setpoint_hz {
            return bad(format!(
                "link.pose_timeout_ms = {} is shorter than one setpoint period at link.setpoint_hz = {}: \
                 every other frame would be withheld",
                self.link.pose_timeout_ms, self.link.setpoint_hz
            ));
        }
        AxisMap::parse(&self.pose.axis_map).map_err(ConfigError::Invalid)?;
        if self.pose.source == PoseKind::Natnet {
            self.pose.natnet()?;
        }
        self.mavlink.validate().map_err(ConfigError::Invalid)?;
        self.pid
            .validate()
            .map_err(|e| ConfigError::Invalid(format!("pid: {e}")))?;
        if self.pid.tilt_limit_rad > protocol::TILT_LIMIT_RAD {
            return bad(format!(
                "pid.tilt_limit_rad = {} is above the vehicle's limit (π/3)",
                self.pid.tilt_limit_rad
            ));
        }
        self.gains
            .validate()
            .map_err(|e| ConfigError::Invalid(format!("gains: {e}")))?;
        // Tighter is the ground's choice; looser would ask for angles the vehicle clips when it holds a
        // setpoint and that its linearization floor no longer covers.
        if self.gains.tilt_limit_rad > protocol::TILT_LIMIT_RAD {
            return bad(format!(
                "gains.tilt_limit_rad = {} is above the vehicle's limit protocol::TILT_LIMIT_RAD = {} (π/3)",
                self.gains.tilt_limit_rad,
                protocol::TILT_LIMIT_RAD
            ));
        }
        Ok(())
    }

    /// The station settings this configuration implies.
    pub fn station(&self) -> StationConfig {
        StationConfig {
            setpoint_period: Duration::from_secs_f64(1.0 / self.link.setpoint_hz),
            heartbeat_period: Duration::from_millis(self.link.heartbeat_ms.max(1)),
            command_retry: Duration::from_millis(self.link.command_retry_ms.max(1)),
            command_attempts: self.link.command_attempts.max(1),
            pre_arm: Duration::from_millis(self.mission.pre_arm_ms),
            pose_timeout: Duration::from_millis(self.link.pose_timeout_ms.max(1)),
            land_speed: self.mission.land_speed_m_s,
            touchdown_height: self.mission.touchdown_height_m,
            takeoff_timeout: Duration::from_secs_f64(self.mission.takeoff_timeout_s),
            // With a GCS bridge that arms (docs/mavlink.md), the GCS's arm is the start.
            auto_start: self.mission.auto_start && !self.mavlink.gcs_arms(),
            duration: self.mission.duration_s,
            telemetry_timeout: Duration::from_millis(self.link.telemetry_timeout_ms),
            link_lost_after: Duration::from_millis(self.link.link_lost_ms),
            blind_abort_after: Duration::from_secs_f64(self.mission.blind_abort_s),
            max_tracking_error: self.mission.max_tracking_error_m,
            tracking_error_hold: Duration::from_secs_f64(self.mission.tracking_error_hold_s),
            tracking_error_grace: Duration::from_secs_f64(self.mission.tracking_error_grace_s),
            geofence_radius: self.mission.geofence_radius_m,
            geofence_height: self.mission.geofence_height_m,
            on_attach: self.mission.on_attach,
            link_baud: Some(self.serial.baud),
            preview: self.mission.preview,
            ..StationConfig::default()
        }
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn the_tilt_limit_defaults_to_the_protocol_one_and_may_only_be_tighter() {
        let mut c = Config::default();
        assert_eq!(c.gains.tilt_limit_rad, protocol::TILT_LIMIT_RAD);
        c.gains.tilt_limit_rad = 0.5;
        c.validate()
            .expect("a tighter limit is the ground's choice");
        c.gains.tilt_limit_rad = protocol::TILT_LIMIT_RAD + 1e-9;
        let e = c.validate().expect_err("looser than the vehicle's");
        assert!(e.to_string().contains("gains.tilt_limit_rad"), "{e}");
    }

    use super::*;

    #[test]
    fn empty_file_is_the_default() {
        let c = Config::from_toml("", Path::new("x.toml")).expect("parses");
        assert_eq!(c, Config::default());
        c.validate().expect("valid");
        assert_eq!(c.station().setpoint_period, Duration::from_millis(20));
    }

    #[test]
    fn the_preview_is_on_by_default_and_mission_preview_turns_it_off() {
        assert!(Config::default().station().preview);
        let c =
            Config::from_toml("[mission]\npreview = false", Path::new("x.toml")).expect("parses");
        c.validate().expect("valid");
        assert!(!c.station().preview);
    }

    #[test]
    fn full_file_parses() {
        let text = r#"
            [vehicle]
            name = "hummingbird"
            [serial]
            device = "/dev/ttyUSB0"
            baud = 9600
            [pose]
            source = "natnet"
            multicast = "239.255.42.99"
            natnet_version = "3"
            rigid_body_id = 4
            axis_map = ["+x", "-y", "-z"]
            [mission]
            scenario = "hover"
            duration_s = 20.0
            [link]
            setpoint_hz = 25.0
            [gains]
            a41 = [2.5, 2.5]
            [telemetry]
            csv = "out/t.csv"
        "#;
        let c = Config::from_toml(text, Path::new("x.toml")).expect("parses");
        c.validate().expect("valid");
        assert_eq!(c.serial.baud, 9600);
        assert_eq!(c.pose.bind_addr(), "0.0.0.0:1511".parse().expect("addr"));
        let n = c.pose.natnet().expect("natnet");
        assert_eq!(n.rigid_body_id, 4);
        assert_eq!(n.version, Some(NatNetVersion::V3));
        assert_eq!(n.server, None);
        let c2 = Config::from_toml(
            "[pose]\nsource = \"natnet\"\nserver = \"10.0.0.2\"\nnatnet_version = 4.0\nrigid_body_name = \"quad\"\n",
            Path::new("y.toml"),
        )
        .expect("parses");
        c2.validate().expect("valid");
        let n = c2.pose.natnet().expect("natnet");
        assert_eq!(n.server, Some("10.0.0.2:1510".parse().expect("addr")));
        assert_eq!(n.version, Some(NatNetVersion::V40));
        for bad in [
            "[pose]\nsource = \"natnet\"\nserver = \"motive.local:x\"\n",
            "[pose]\nsource = \"natnet\"\nrigid_body_name = \"quad\"\n",
        ] {
            let c3 = Config::from_toml(bad, Path::new("z.toml")).expect("parses");
            assert!(c3.validate().is_err(), "{bad}");
        }
        assert!(
            Config::from_toml("[pose]\nnatnet_version = \"2.5\"\n", Path::new("v.toml")).is_err()
        );
        assert_eq!(c.gains.a41, [2.5, 2.5]);
        assert_eq!(c.station().setpoint_period, Duration::from_millis(40));
    }

    /// Every key of the file: a value that must be accepted, then values that must be refused (out of
    /// range, NaN, wrong type). A key missing from the schema fails the "accepted" half (unknown keys
    /// are refused), so the list cannot name keys that do not exist.
    const KEYS: &[(&str, &str, &str, &[&str])] = &[
        ("vehicle", "name", "\"quad\"", &["1"]),
        ("serial", "device", "\"/dev/ttyUSB0\"", &["1"]),
        ("serial", "baud", "115200", &["0", "-1", "\"fast\""]),
        ("pose", "source", "\"sim\"", &["\"vicon\""]),
        ("pose", "bind", "\"127.0.0.1:14600\"", &["\"nowhere\""]),
        ("pose", "multicast", "\"239.255.42.99\"", &["\"x\""]),
        ("pose", "interface", "\"0.0.0.0\"", &["\"x\""]),
        ("pose", "natnet_version", "\"4.1\"", &["\"2.5\""]),
        ("pose", "rigid_body_id", "2", &["\"a\""]),
        (
            "pose",
            "axis_map",
            "[\"+x\", \"+z\", \"-y\"]",
            &["[\"+x\", \"+x\", \"-y\"]"],
        ),
        ("pose", "latency_ms", "5.0", &["-1.0", "nan", "1e9"]),
        ("pose", "status_to", "\"127.0.0.1:14601\"", &["\"x\""]),
        ("mission", "scenario", "\"hover\"", &["1"]),
        (
            "mission",
            "duration_s",
            "10.0",
            &["0.0", "-1.0", "nan", "inf"],
        ),
        ("mission", "auto_start", "false", &["1"]),
        ("mission", "land_speed_m_s", "0.3", &["0.0", "5.0", "nan"]),
        (
            "mission",
            "touchdown_height_m",
            "0.05",
            &["0.6", "-0.1", "nan"],
        ),
        ("mission", "pre_arm_ms", "300", &["0", "-1"]),
        (
            "mission",
            "takeoff_timeout_s",
            "5.0",
            &["0.5", "61.0", "nan"],
        ),
        (
            "mission",
            "shutdown_land_timeout_s",
            "10.0",
            &["-1.0", "0.0", "nan", "1e6"],
        ),
        (
            "mission",
            "blind_abort_s",
            "3.0",
            &["0.0", "-3.0", "nan", "1e3"],
        ),
        (
            "mission",
            "max_tracking_error_m",
            "2.0",
            &["0.0", "nan", "1e3"],
        ),
        (
            "mission",
            "tracking_error_hold_s",
            "0.5",
            &["-0.5", "nan", "60.0"],
        ),
        (
            "mission",
            "tracking_error_grace_s",
            "10.0",
            &["-1.0", "nan", "1e3"],
        ),
        (
            "mission",
            "geofence_radius_m",
            "20.0",
            &["0.0", "nan", "1e5"],
        ),
        (
            "mission",
            "geofence_height_m",
            "5.0",
            &["0.0", "nan", "1e5"],
        ),
        ("mission", "on_attach", "\"hold\"", &["\"fly\""]),
        ("link", "setpoint_hz", "50.0", &["0.0", "nan", "5000.0"]),
        ("link", "heartbeat_ms", "500", &["0", "100000"]),
        ("link", "command_retry_ms", "100", &["0", "-5"]),
        ("link", "command_attempts", "30", &["0", "-1"]),
        ("link", "pose_timeout_ms", "200", &["0", "10", "100000"]),
        ("link", "telemetry_timeout_ms", "500", &["0", "3000"]),
        ("link", "link_lost_ms", "2000", &["400", "1000000"]),
        (
            "filter",
            "pos_noise_std_m",
            "0.001",
            &["0.0", "-1.0", "nan"],
        ),
        ("filter", "psi_noise_std_rad", "0.002", &["0.0", "nan"]),
        ("filter", "pos_jerk_psd", "10.0", &["0.0", "nan", "inf"]),
        ("filter", "input_jerk_psd", "1.0", &["0.0", "nan", "inf"]),
        ("filter", "adapt_tau_s", "0.1", &["-1.0", "nan", "11.0"]),
        (
            "filter",
            "still_min_bandwidth_rad_s",
            "4.5",
            &["0.0", "nan", "101.0"],
        ),
        (
            "filter",
            "input_jerk_psd_max",
            "10.0",
            &["0.0", "nan", "inf"],
        ),
        (
            "filter",
            "min_bandwidth_rad_s",
            "6.0",
            &["-1.0", "nan", "101.0"],
        ),
        ("filter", "psi_jerk_psd", "20.0", &["-1.0", "nan"]),
        ("filter", "reset_after_s", "0.5", &["0.0", "nan", "100.0"]),
        ("filter", "gate_m", "0.25", &["0.0", "nan", "100.0"]),
        ("filter", "gate_run_loss", "5", &["0", "-1"]),
        (
            "filter",
            "max_extrapolation_s",
            "0.1",
            &["-0.1", "nan", "5.0"],
        ),
        ("filter", "frozen_run", "20", &["-1", "1001"]),
        ("telemetry", "csv", "\"t.csv\"", &["1"]),
        ("telemetry", "summary_json", "\"s.json\"", &["1"]),
        ("realtime", "fifo_priority", "0", &["100", "-1"]),
    ];

    #[test]
    fn every_key_has_a_range_and_bad_values_are_refused() {
        for (table, key, good, bads) in KEYS {
            // `link_lost_ms` must stay above `telemetry_timeout_ms`; the test's bad value 3000 for the
            // latter is refused by its range, not by that contradiction.
            let text = format!("[{table}]\n{key} = {good}\n");
            let c = Config::from_toml(&text, Path::new("k.toml"))
                .unwrap_or_else(|e| panic!("{table}.{key} = {good}: {e}"));
            c.validate()
                .unwrap_or_else(|e| panic!("{table}.{key} = {good}: {e}"));
            for bad in *bads {
                let text = format!("[{table}]\n{key} = {bad}\n");
                let refused = Config::from_toml(&text, Path::new("k.toml"))
                    .and_then(|c| c.validate())
                    .is_err();
                assert!(refused, "{table}.{key} = {bad} accepted");
            }
        }
        // Every numeric range names a key of the list above.
        for (key, ..) in Config::default().ranges() {
            assert!(
                KEYS.iter().any(|(t, k, ..)| format!("{t}.{k}") == key),
                "{key} not enumerated"
            );
        }
        // A contradiction between two keys in range.
        let c = Config::from_toml(
            "[link]\ntelemetry_timeout_ms = 1000\nlink_lost_ms = 800\n",
            Path::new("k.toml"),
        )
        .expect("parses");
        let e = c.validate().expect_err("lost before degraded");
        assert!(e.to_string().contains("link.link_lost_ms"), "{e}");
    }

    #[test]
    fn malformed_and_invalid_files_say_what_is_wrong() {
        let e = Config::from_toml("[serial]\nbaud = \"fast\"\n", Path::new("my.toml"))
            .expect_err("type error");
        let m = e.to_string();
        assert!(m.contains("my.toml") && m.contains("baud"), "{m}");
        let e = Config::from_toml("[serail]\n", Path::new("my.toml")).expect_err("unknown table");
        assert!(e.to_string().contains("serail"), "{e}");
        let c = Config::from_toml(
            "[pose]\naxis_map = [\"+x\", \"+y\", \"+y\"]\n",
            Path::new("a"),
        )
        .expect("parses");
        assert!(c.validate().is_err());
        let c = Config::from_toml("[link]\nsetpoint_hz = 0.0\n", Path::new("a")).expect("parses");
        assert!(c.validate().is_err());
        assert!(matches!(
            Config::load(Path::new("/nonexistent/ground.toml")),
            Err(ConfigError::Read { .. })
        ));
    }

    #[test]
    fn the_config_reference_in_deploy_md_parses_and_shows_the_defaults() {
        let doc =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/deploy.md"))
                .expect("docs/deploy.md");
        let block = doc
            .split("### Ground config reference")
            .nth(1)
            .and_then(|s| s.split("```toml\n").nth(1))
            .and_then(|b| b.split("```").next())
            .expect("a toml block");
        let c = Config::from_toml(block, Path::new("docs/deploy.md"))
            .unwrap_or_else(|e| panic!("docs/deploy.md example: {e}"));
        c.validate().expect("the example is valid");
        let d = Config::default();
        assert_eq!(c.mission, d.mission, "[mission] as the defaults");
        assert_eq!(c.link, d.link, "[link] as the defaults");
        assert_eq!(c.filter, d.filter, "[filter] as the defaults");
    }
}
