//! `ground`: the ground-station daemon. Reads pose (sim-link or OptiTrack NatNet), runs the ground side of
//! the control law at the pose rate, sends setpoint frames at 50 Hz over a serial radio, commands the
//! mission (arm, fly, land, disarm) and logs the vehicle's telemetry to CSV.
//!
//! Exit codes: 0 mission finished or interrupted and disarmed; 1 runtime failure or mission aborted;
//! 2 bad configuration or command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use common::realtime::{RealtimeRequest, enter_realtime};
use common::signals::Shutdown;
use serde::Serialize;

use ground::config::{Config, PoseKind};
use ground::law::GroundLaw;
use ground::pose::{NatNetSource, PoseSource, SimPoseSource};
use ground::pose_filter::{PoseFilter, PoseMeasurement};
use ground::scenario::Scenario;
use ground::serial_link::{SerialLink, SerialStats};
use ground::station::{MissionPhase, Station, StationEvent, StationStats};
use ground::telemetry_log::TelemetryLog;

/// Ground-station daemon: pose in, setpoint frames out over a serial radio.
#[derive(Debug, Parser)]
#[command(name = "ground", version)]
struct Cli {
    /// TOML configuration file (every setting has a default; see docs/deploy.md).
    #[arg(long, short)]
    config: Option<PathBuf>,
    /// Serial device of the radio (overrides serial.device).
    #[arg(long)]
    serial: Option<String>,
    /// Baud rate [bit/s] (overrides serial.baud).
    #[arg(long)]
    baud: Option<u32>,
    /// Scenario: paper-15, paper-18, hover, or a scenario TOML path (overrides mission.scenario).
    #[arg(long)]
    scenario: Option<String>,
    /// Fly only the first S seconds of the scenario, then land (overrides mission.duration_s).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Pose source (overrides pose.source).
    #[arg(long, value_enum)]
    pose: Option<PoseKind>,
    /// Address to receive pose on (overrides pose.bind).
    #[arg(long, value_name = "ADDR")]
    pose_bind: Option<std::net::SocketAddr>,
    /// Where to send mission status with a NatNet source (overrides pose.status_to).
    #[arg(long, value_name = "ADDR")]
    status_to: Option<std::net::SocketAddr>,
    /// Telemetry CSV output (overrides telemetry.csv).
    #[arg(long, value_name = "PATH")]
    telemetry_csv: Option<PathBuf>,
    /// JSON summary written at exit (overrides telemetry.summary_json).
    #[arg(long, value_name = "PATH")]
    summary_json: Option<PathBuf>,
}

fn configure(cli: &Cli) -> Result<Config> {
    let mut cfg = match &cli.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if let Some(s) = &cli.serial {
        cfg.serial.device = Some(s.clone());
    }
    if let Some(b) = cli.baud {
        cfg.serial.baud = b;
    }
    if let Some(s) = &cli.scenario {
        cfg.mission.scenario = s.clone();
    }
    if let Some(d) = cli.duration {
        cfg.mission.duration_s = Some(d);
    }
    if let Some(p) = cli.pose {
        cfg.pose.source = p;
    }
    if let Some(a) = cli.pose_bind {
        cfg.pose.bind = Some(a);
    }
    if let Some(a) = cli.status_to {
        cfg.pose.status_to = Some(a);
    }
    if let Some(p) = &cli.telemetry_csv {
        cfg.telemetry.csv = Some(p.clone());
    }
    if let Some(p) = &cli.summary_json {
        cfg.telemetry.summary_json = Some(p.clone());
    }
    cfg.validate()?;
    Ok(cfg)
}

/// SCHED_FIFO for the whole ground process at `priority` (0 = leave SCHED_OTHER), set on the main thread
/// before any other starts so they all inherit it. The ground's loop is 100 Hz and needs well under 1 % of
/// a core, but on a PC busy with other work an ordinary thread can be kept off the CPU for 100 ms and more
/// (seen as 135 ms gaps between setpoint frames in a demo run while compilers ran), which the vehicle
/// would see as a stale-setpoint hold. Best effort: without CAP_SYS_NICE or an RLIMIT_RTPRIO
/// [`enter_realtime`] logs and the daemon carries on.
fn raise_priority(priority: i32) {
    if priority <= 0 {
        return;
    }
    let status = enter_realtime(&RealtimeRequest {
        fifo_priority: Some(priority),
        lock_memory: false,
        cpu: None,
    });
    if status.fifo {
        tracing::info!("SCHED_FIFO priority {priority}");
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    let (cfg, scenario) = match configure(&cli).and_then(|c| {
        let s = Scenario::load(&c.mission.scenario)
            .map_err(|e| anyhow::anyhow!("scenario {:?}: {e}", c.mission.scenario))?;
        Ok((c, s))
    }) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("ground: error: {e:#}");
            return ExitCode::from(2);
        }
    };
    match run(cfg, scenario) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("ground: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn run(cfg: Config, scenario: Scenario) -> Result<ExitCode> {
    raise_priority(cfg.realtime.fifo_priority);
    let shutdown = Shutdown::install().context("installing the signal handlers")?;
    let mut d = Daemon::open(&cfg, scenario, shutdown)?;
    while !d.station.phase().is_finished() {
        d.step()?;
    }
    d.finish(cfg.telemetry.summary_json.as_deref())
}

/// Telemetry outputs; the CSV is dropped (with one warning) after a write error.
struct Outputs {
    csv: Option<TelemetryLog>,
}

/// What answers the operator's signals: land on the first, kill on the second, and disarm where it is if
/// the landing takes longer than `land_timeout`.
struct ShutdownPolicy {
    signals: Shutdown,
    seen: usize,
    since: Option<Duration>,
    land_timeout: Duration,
}

impl ShutdownPolicy {
    fn apply(&mut self, station: &mut Station, now: Duration) {
        let sigs = self.signals.count();
        if sigs > self.seen {
            self.seen = sigs;
            if sigs == 1 {
                tracing::info!(
                    "shutdown requested in phase {}: landing/disarming",
                    station.phase().name()
                );
                self.since = Some(now);
                station.request_land(now);
            } else {
                tracing::warn!("second signal: kill");
                station.request_kill(now);
            }
        }
        if let Some(at) = self.since
            && now.saturating_sub(at) > self.land_timeout
            && station.phase() == MissionPhase::Landing
        {
            tracing::warn!(
                "landing took longer than {:?}: disarming where it is",
                self.land_timeout
            );
            station.request_disarm(now);
        }
    }
}

/// The running daemon: the sans-IO station and the I/O around it.
struct Daemon {
    station: Station,
    serial: SerialLink,
    source: Box<dyn PoseSource>,
    out: Outputs,
    shutdown: ShutdownPolicy,
    epoch: Instant,
    next_progress: Duration,
    rx: [u8; 512],
    tx: [u8; protocol::MAX_FRAME_LEN],
}

impl Daemon {
    /// Opens the serial port, the pose source and the telemetry CSV; builds the station.
    fn open(cfg: &Config, scenario: Scenario, signals: Shutdown) -> Result<Self> {
        let device = cfg.serial.device.clone().context(
            "no serial device: set serial.device in the config or pass --serial /dev/ttyUSB0",
        )?;
        let serial = SerialLink::open(&device, cfg.serial.baud)?;
        let source: Box<dyn PoseSource> = match cfg.pose.source {
            PoseKind::Sim => Box::new(
                SimPoseSource::bind(cfg.pose.bind_addr())
                    .with_context(|| format!("binding sim pose socket {}", cfg.pose.bind_addr()))?,
            ),
            PoseKind::Natnet => Box::new(
                NatNetSource::open(cfg.pose.natnet()?)
                    .with_context(|| format!("opening NatNet socket {}", cfg.pose.bind_addr()))?,
            ),
        };
        let csv = match &cfg.telemetry.csv {
            Some(p) => Some(
                TelemetryLog::create(p)
                    .with_context(|| format!("creating telemetry CSV {}", p.display()))?,
            ),
            None => None,
        };
        tracing::info!(
            "ground: vehicle {:?}, scenario {} ({:.0} s), serial {} at {} baud, {}",
            cfg.vehicle.name,
            scenario.name,
            cfg.mission.duration_s.unwrap_or(scenario.duration_s),
            device,
            cfg.serial.baud,
            source.describe()
        );
        let station = Station::new(
            cfg.station(),
            scenario,
            GroundLaw::new(cfg.gains),
            PoseFilter::new(cfg.filter),
        );
        Ok(Self {
            station,
            serial,
            source,
            out: Outputs { csv },
            shutdown: ShutdownPolicy {
                signals,
                seen: 0,
                since: None,
                land_timeout: Duration::from_secs_f64(cfg.mission.shutdown_land_timeout_s.max(0.0)),
            },
            epoch: Instant::now(),
            next_progress: Duration::from_secs(5),
            rx: [0; 512],
            tx: [0; protocol::MAX_FRAME_LEN],
        })
    }

    fn clock(&self) -> Duration {
        self.epoch.elapsed()
    }

    /// One pass of the loop: signals, at most one pose (waiting up to 5 ms or the station's next
    /// deadline), serial in and out, events, the progress line.
    fn step(&mut self) -> Result<()> {
        let now = self.clock();
        self.shutdown.apply(&mut self.station, now);
        self.receive_pose(now)?;
        self.pump_serial();
        let now = self.clock();
        drain_events(&mut self.station, &mut self.out, now);
        self.log_progress();
        Ok(())
    }

    fn receive_pose(&mut self, now: Duration) -> Result<()> {
        let wait = self
            .station
            .next_deadline()
            .saturating_sub(now)
            .min(Duration::from_millis(5));
        match self.source.recv(wait) {
            Ok(Some(s)) => {
                let now = self.clock();
                let meas = PoseMeasurement {
                    pos: s.pos,
                    psi: s.psi,
                    captured_at: now.saturating_sub(s.age),
                };
                self.station.handle_pose(meas, now);
                self.source.report_status(&self.station.status(now));
                Ok(())
            }
            Ok(None) => Ok(()),
            Err(e) => Err(e).context("pose source failed"),
        }
    }

    fn pump_serial(&mut self) {
        self.serial.maintain(self.clock());
        loop {
            let n = self.serial.read(&mut self.rx);
            if n == 0 {
                break;
            }
            let now = self.clock();
            self.station.handle_bytes(&self.rx[..n], now);
        }
        while let Some(n) = self.station.poll_transmit(self.clock(), &mut self.tx) {
            self.serial.write_frame(&self.tx[..n]);
        }
    }

    fn log_progress(&mut self) {
        let now = self.clock();
        if now < self.next_progress {
            return;
        }
        self.next_progress = now + Duration::from_secs(5);
        let st = &self.station;
        let (e, r) = (st.estimate(), st.reference());
        tracing::info!(
            "t={:.1}s phase={} pos=({:+.3},{:+.3},{:+.3}) err={:.3}m setpoints={} tlm={} rx_crc={}",
            st.mission_time(now).unwrap_or(0.0),
            st.phase().name(),
            e.pos.x,
            e.pos.y,
            e.pos.z,
            ((e.pos.x - r.x[0]).powi(2) + (e.pos.y - r.y[0]).powi(2) + (e.pos.z - r.z[0]).powi(2))
                .sqrt(),
            st.stats().setpoints_sent,
            st.stats().telemetry_received,
            st.link_stats().crc_errors,
        );
    }

    /// After the mission: last status and frames out, CSV flushed, summary written; exit code 0 only if
    /// the mission ended `Done`.
    fn finish(mut self, summary_json: Option<&Path>) -> Result<ExitCode> {
        // Tell the simulator (if any) the mission is over: the loop only reports after poses.
        self.source
            .report_status(&self.station.status(self.clock()));
        // Let the last frames (the disarm ack exchange is done) leave the UART before closing.
        std::thread::sleep(Duration::from_millis(50));
        let now = self.clock();
        drain_events(&mut self.station, &mut self.out, now);
        if let Some(csv) = self.out.csv.as_mut() {
            csv.flush().context("flushing telemetry CSV")?;
        }
        let phase = self.station.phase();
        if let Some(p) = summary_json {
            let summary = Summary::new(
                &self.station,
                self.serial.stats(),
                self.shutdown.seen > 0,
                self.clock(),
            );
            write_summary(p, &summary)?;
        }
        tracing::info!(
            "ground: finished in phase {} (setpoints sent {}, telemetry {}, downlink crc errors {})",
            phase.name(),
            self.station.stats().setpoints_sent,
            self.station.stats().telemetry_received,
            self.station.link_stats().crc_errors
        );
        Ok(if phase == MissionPhase::Done {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        })
    }
}
fn drain_events(station: &mut Station, out: &mut Outputs, now: Duration) {
    while let Some(ev) = station.poll_event() {
        match ev {
            StationEvent::Telemetry { at, telemetry } => {
                if let Some(csv) = out.csv.as_mut() {
                    let mt = station.mission_time(at).unwrap_or(f64::NAN);
                    if let Err(e) =
                        csv.write(at.as_secs_f64(), mt, station.phase().name(), &telemetry)
                    {
                        tracing::warn!(
                            "telemetry CSV write failed ({e}); no more rows will be written"
                        );
                        out.csv = None;
                    }
                }
            }
            StationEvent::Phase { at, phase, reason } => {
                tracing::info!(
                    "t={:.3}s phase -> {} ({reason})",
                    at.as_secs_f64(),
                    phase.name()
                );
            }
            StationEvent::Ack { kind, accepted } => {
                tracing::info!(
                    "t={:.3}s {:?} {}",
                    now.as_secs_f64(),
                    kind,
                    if accepted {
                        "acknowledged"
                    } else {
                        "refused by the vehicle"
                    }
                );
            }
        }
    }
}

/// The exit summary (`--summary-json`).
#[derive(Debug, Serialize)]
struct Summary {
    phase: &'static str,
    interrupted: bool,
    uptime_s: f64,
    setpoints_sent: u64,
    setpoints_withheld: u64,
    heartbeats_sent: u64,
    commands_sent: u64,
    law_steps: u64,
    poses: u64,
    telemetry_received: u64,
    /// The station's decoder of the downlink.
    downlink: protocol::LinkStats,
    serial: SerialStats,
}

impl Summary {
    fn new(station: &Station, serial: SerialStats, interrupted: bool, now: Duration) -> Self {
        let StationStats {
            setpoints_sent,
            heartbeats_sent,
            commands_sent,
            law_steps,
            poses,
            telemetry_received,
            setpoints_withheld,
        } = station.stats();
        Self {
            phase: station.phase().name(),
            interrupted,
            // Milliseconds are all the clock is good for here.
            uptime_s: (now.as_secs_f64() * 1e3).round() / 1e3,
            setpoints_sent,
            setpoints_withheld,
            heartbeats_sent,
            commands_sent,
            law_steps,
            poses,
            telemetry_received,
            downlink: *station.link_stats(),
            serial,
        }
    }
}

fn write_summary(path: &Path, summary: &Summary) -> Result<()> {
    let json = serde_json::to_string_pretty(summary)? + "\n";
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(path, json).with_context(|| format!("writing summary {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_json_has_the_documented_keys() {
        let cfg = Config::default();
        let station = Station::new(
            cfg.station(),
            Scenario::load("hover").expect("built-in scenario"),
            GroundLaw::new(cfg.gains),
            PoseFilter::new(cfg.filter),
        );
        let serial = SerialStats {
            bytes_written: 16,
            ..SerialStats::default()
        };
        let s = Summary::new(&station, serial, true, Duration::from_micros(1_234_567));
        let v: serde_json::Value =
            serde_json::from_str(&serde_json::to_string_pretty(&s).expect("json")).expect("parse");
        let keys = |v: &serde_json::Value| -> Vec<String> {
            v.as_object().expect("object").keys().cloned().collect()
        };
        let mut top = keys(&v);
        top.sort();
        assert_eq!(
            top,
            [
                "commands_sent",
                "downlink",
                "heartbeats_sent",
                "interrupted",
                "law_steps",
                "phase",
                "poses",
                "serial",
                "setpoints_sent",
                "setpoints_withheld",
                "telemetry_received",
                "uptime_s"
            ]
        );
        let mut down = keys(&v["downlink"]);
        down.sort();
        assert_eq!(
            down,
            [
                "bytes_discarded",
                "crc_errors",
                "downgrades",
                "frames",
                "lost",
                "mac_failures",
                "malformed",
                "reorders",
                "replays",
                "resyncs"
            ]
        );
        let mut ser = keys(&v["serial"]);
        ser.sort();
        assert_eq!(
            ser,
            [
                "bytes_read",
                "bytes_written",
                "losses",
                "reopens",
                "writes_dropped"
            ]
        );
        assert_eq!(v["interrupted"], true);
        assert_eq!(v["uptime_s"], 1.235);
        assert_eq!(v["serial"]["bytes_written"], 16);
        assert_eq!(v["phase"], station.phase().name());
    }
}
