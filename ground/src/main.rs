//! `ground`: the ground-station daemon. Reads pose (sim-link or OptiTrack NatNet), runs the ground side of
//! the control law at the pose rate, sends setpoint frames at 50 Hz over a serial radio, commands the
//! mission (arm, fly, land, disarm) and logs the vehicle's telemetry to CSV.
//!
//! Exit codes: 0 mission finished or interrupted and disarmed; 1 runtime failure or mission aborted;
//! 2 bad configuration or command line (including a missing, unreadable or too widely readable key
//! file, and a link budget above 90 % of the line rate).
//!
//! The radio link is authenticated with `--key PATH` (or `[auth] key_file`); `ground keygen PATH`
//! writes a new key. Unauthenticated operation needs `--insecure` (or `auth = "off"`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use common::link_auth::{self, AuthMode, InsecureWarning, LinkAuth};
use common::realtime::{RealtimeRequest, enter_realtime};
use common::signals::Shutdown;
use serde::Serialize;

use ground::config::{Config, PoseKind};
use ground::daemon_log::{DaemonLog, DaemonLogArgs};
use ground::mavlink_bridge::MavlinkUdp;
use ground::pose::{NatNetSource, PoseSource, SimPoseSource};
use ground::pose_filter::{PoseFilter, PoseMeasurement};
use ground::scenario::Scenario;
use ground::serial_link::{SerialLink, SerialStats};
use ground::station::{MissionPhase, Station, StationEvent, StationStats};
use ground::telemetry_log::TelemetryLog;
use protocol::{CommandKind, Direction, LinkDecoder, LinkSender};

/// Ground-station daemon: pose in, setpoint frames out over a serial radio.
#[derive(Debug, Parser)]
#[command(
    name = "ground",
    version,
    after_help = "Authentication: --key PATH (make one with `ground keygen PATH`, copy it to the vehicle, \
                  mode 0600), or --insecure for an unauthenticated link. docs/deploy.md."
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
    /// Key file of the authenticated link (overrides auth.key_file); every frame is then
    /// authenticated and every unauthenticated frame refused.
    #[arg(long, value_name = "PATH")]
    key: Option<PathBuf>,
    /// Run the link unauthenticated (same as auth = "off"): anyone on the channel can command the
    /// vehicle. Logged as a warning at start and every minute.
    #[arg(long)]
    insecure: bool,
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
    /// Vehicle TOML (onboard's format; default: the paper's vehicle) against which a waypoint
    /// scenario's plan is checked before flight (collective thrust, PWM headroom; docs/planner.md).
    #[arg(long, value_name = "FILE")]
    vehicle: Option<PathBuf>,
    /// Pose source (overrides pose.source).
    #[arg(long, value_enum)]
    pose: Option<PoseKind>,
    /// Address to receive pose on (overrides pose.bind).
    #[arg(long, value_name = "ADDR")]
    pose_bind: Option<std::net::SocketAddr>,
    /// NatNet server (Motive) to connect to, `IP` or `IP:PORT` (overrides pose.server).
    #[arg(long, value_name = "ADDR")]
    natnet_server: Option<String>,
    /// Where to send mission status with a NatNet source (overrides pose.status_to).
    #[arg(long, value_name = "ADDR")]
    status_to: Option<std::net::SocketAddr>,
    /// Telemetry CSV output (overrides telemetry.csv).
    #[arg(long, value_name = "PATH")]
    telemetry_csv: Option<PathBuf>,
    /// JSON summary written at exit (overrides telemetry.summary_json).
    #[arg(long, value_name = "PATH")]
    summary_json: Option<PathBuf>,
    /// MAVLink GCS bridge, e.g. udp:127.0.0.1:14550 for QGroundControl (overrides mavlink.url;
    /// docs/mavlink.md). With it the GCS arms unless mavlink.arm = "auto".
    #[arg(long, value_name = "URL")]
    mavlink: Option<String>,
    /// Write the flight log to DIR/flight.mcap (MCAP, for Foxglove and PlotJuggler; docs/logs.md).
    #[arg(long, value_name = "DIR")]
    log: Option<PathBuf>,
    /// Serve the flight log's channels live over the Foxglove WebSocket protocol on ADDR (e.g.
    /// 127.0.0.1:8765; port 0 picks a free one). Off by default.
    #[arg(long, value_name = "ADDR")]
    foxglove: Option<std::net::SocketAddr>,
    /// Control law: backstepping (the paper's) or pid (the PX4-style baseline, docs/baseline.md);
    /// overrides `controller`. The vehicle must run the same one.
    #[arg(long, value_name = "KIND")]
    controller: Option<common::controller_kind::ControllerKind>,
    /// What to do when the vehicle is found armed (flying) at start: land (default), hold where it
    /// is, or resume the mission from its start point (overrides mission.on_attach). The ground never
    /// arms an armed vehicle.
    #[arg(long, value_enum, value_name = "MODE")]
    on_attach: Option<ground::station::AttachMode>,
}

#[derive(Debug, clap::Subcommand)]
enum Cmd {
    /// Write a new 256-bit link key (from the OS random number generator) to PATH, mode 0600.
    /// Never overwrites. Copy it to the vehicle over a trusted channel (scp, a USB stick), never
    /// over the radio.
    Keygen {
        /// Where to write the key.
        path: PathBuf,
    },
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
    if let Some(a) = &cli.natnet_server {
        cfg.pose.server = Some(a.clone());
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
    if let Some(u) = &cli.mavlink {
        cfg.mavlink.url = Some(u.clone());
    }
    if let Some(c) = cli.controller {
        cfg.controller = c;
    }
    if let Some(a) = cli.on_attach {
        cfg.mission.on_attach = a;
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
    if let Some(Cmd::Keygen { path }) = &cli.command {
        return match link_auth::generate_key_file(path) {
            Ok(()) => {
                println!(
                    "ground: wrote a new 256-bit key to {} (mode 0600); copy it to the vehicle over \
                     a trusted channel and start both daemons with --key",
                    path.display()
                );
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("ground: error: {e}");
                ExitCode::from(2)
            }
        };
    }
    let (cfg, scenario, auth, flight) = match configure(&cli).and_then(|c| {
        let s = Scenario::load(&c.mission.scenario)
            .map_err(|e| anyhow::anyhow!("scenario {:?}: {e}", c.mission.scenario))?;
        let vehicle = ground::plan::preflight::load_vehicle(cli.vehicle.as_deref())?;
        if let Some(r) = ground::plan::preflight::preflight(&s, &c.gains, &vehicle)? {
            tracing::info!("{}", ground::plan::preflight::summary_line(&s, &r));
        }
        let mode = link_auth::resolve_auth(&c.auth, cli.key.as_deref(), cli.insecure, "ground")
            .map_err(anyhow::Error::msg)?;
        c.check_link_budget(matches!(mode, AuthMode::Keyed { .. }))
            .map_err(anyhow::Error::msg)?;
        let auth = match &mode {
            AuthMode::Insecure => None,
            AuthMode::Keyed {
                key_file,
                state_file,
            } => Some(LinkAuth::open(key_file, state_file)?),
        };
        // Before `run` turns the process real-time: the live server's thread must not inherit it.
        let logs = DaemonLogArgs {
            dir: cli.log.clone(),
            live: cli.foxglove,
        };
        let flight = DaemonLog::open(&logs, &s, c.mission.duration_s.unwrap_or(s.duration_s))?;
        Ok((c, s, auth, flight))
    }) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("ground: error: {e:#}");
            return ExitCode::from(2);
        }
    };
    match run(cfg, scenario, auth, flight) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("ground: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn run(
    cfg: Config,
    scenario: Scenario,
    auth: Option<LinkAuth>,
    flight: DaemonLog,
) -> Result<ExitCode> {
    raise_priority(cfg.realtime.fifo_priority);
    let shutdown = Shutdown::install().context("installing the signal handlers")?;
    let mut d = Daemon::open(&cfg, scenario, shutdown, auth)?;
    d.out.flight = flight;
    while !d.station.phase().is_finished() {
        d.step()?;
    }
    d.finish(cfg.telemetry.summary_json.as_deref())
}

/// Telemetry outputs; the CSV is dropped (with one warning) after a write error.
struct Outputs {
    csv: Option<TelemetryLog>,
    /// `--log DIR` and `--foxglove ADDR`.
    flight: DaemonLog,
    /// The telemetry CSV's path and rows written (kept after a write error drops the writer).
    csv_path: Option<PathBuf>,
    csv_rows: u64,
    /// The first telemetry CSV write or flush error: in the summary, and the exit code is 1.
    csv_error: Option<String>,
}

impl Outputs {
    fn csv_failed(&mut self, what: &str, e: &std::io::Error) {
        tracing::error!("telemetry CSV {what} failed ({e}); no more rows will be written");
        if let Some(c) = self.csv.take() {
            self.csv_rows = c.rows();
        }
        self.csv_error.get_or_insert_with(|| format!("{what}: {e}"));
    }
}

/// Loop pauses: a pass of the loop that began longer than the pose timeout after the previous one
/// (SIGSTOP/SIGCONT, a VM stall, a machine too busy for the process).
#[derive(Debug, Clone, Copy, Default, Serialize)]
struct PauseStats {
    /// Pauses seen [count].
    pauses: u64,
    /// The longest [ms].
    longest_ms: u64,
    /// Queued poses dropped after pauses (they were current before the pause, not now) [count].
    poses_dropped: u64,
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
    /// The keyed link's counters on disk (None: insecure).
    auth: Option<LinkAuth>,
    /// The GCS bridge (`--mavlink`).
    mavlink: Option<MavlinkUdp>,
    insecure: Option<InsecureWarning>,
    auth_write_failed: bool,
    /// The filter's counters at the last progress line (a WARN when they grew).
    pose_filter_seen: ground::pose_filter::PoseFilterStats,
    /// When the previous pass of the loop began.
    last_step: Option<Duration>,
    /// A gap between passes longer than this is a pause [s] (the pose timeout).
    pause_after: Duration,
    pause: PauseStats,
}

impl Daemon {
    /// Opens the serial port, the pose source and the telemetry CSV; builds the station.
    fn open(
        cfg: &Config,
        scenario: Scenario,
        signals: Shutdown,
        auth: Option<LinkAuth>,
    ) -> Result<Self> {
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
        if let (Some(c), Some(p)) = (&csv, &cfg.telemetry.csv)
            && c.path() != p.as_path()
        {
            tracing::warn!(
                "{} exists (an earlier run): telemetry goes to {}",
                p.display(),
                c.path().display()
            );
        }
        tracing::info!(
            "ground: vehicle {:?}, controller {}, scenario {} ({:.0} s), serial {} at {} baud, {}",
            cfg.vehicle.name,
            cfg.controller,
            scenario.name,
            cfg.mission.duration_s.unwrap_or(scenario.duration_s),
            device,
            cfg.serial.baud,
            source.describe()
        );
        let mavlink = match cfg.mavlink.enabled() {
            true => Some(MavlinkUdp::open(cfg).map_err(anyhow::Error::msg)?),
            false => None,
        };
        if let Some(m) = &mavlink {
            tracing::info!(
                "ground: {}; {}",
                m.describe(),
                if cfg.mavlink.gcs_arms() {
                    "waiting for a GCS to arm"
                } else {
                    "the ground arms by itself"
                }
            );
        }
        let mut station = Station::new(
            cfg.station(),
            scenario,
            ground::pid::GroundController::new(cfg.controller, cfg.gains, cfg.pid),
            PoseFilter::new(cfg.filter),
        );
        let budget = cfg
            .check_link_budget(auth.is_some())
            .map_err(anyhow::Error::msg)?;
        let mut insecure = None;
        if let Some(a) = &auth {
            station = station.with_link(
                LinkSender::Auth(a.sender(Direction::GroundToVehicle)),
                LinkDecoder::Auth(a.decoder(Direction::VehicleToGround)),
            );
            tracing::info!(
                "ground: link authenticated (HMAC-SHA256, 64-bit tag); counters from {}{}; up-link \
                 {:.0} B/s = {:.0} % of the line",
                a.state_path().display(),
                if a.fresh { " (new)" } else { "" },
                budget.bytes_per_s,
                budget.load() * 100.0
            );
        } else {
            let mut w = InsecureWarning::default();
            w.poll(Duration::ZERO, "ground");
            insecure = Some(w);
            tracing::info!(
                "ground: up-link {:.0} B/s = {:.0} % of the line",
                budget.bytes_per_s,
                budget.load() * 100.0
            );
        }
        Ok(Self {
            station,
            serial,
            source,
            out: Outputs {
                csv_path: csv.as_ref().map(|c| c.path().to_path_buf()),
                csv,
                flight: DaemonLog::default(),
                csv_rows: 0,
                csv_error: None,
            },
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
            auth,
            mavlink,
            insecure,
            auth_write_failed: false,
            pose_filter_seen: Default::default(),
            last_step: None,
            pause_after: cfg.station().pose_timeout,
            pause: PauseStats::default(),
        })
    }

    fn clock(&self) -> Duration {
        self.epoch.elapsed()
    }

    /// One pass of the loop: signals, at most one pose (waiting up to 5 ms or the station's next
    /// deadline), serial in and out, events, the progress line.
    fn step(&mut self) -> Result<()> {
        let now = self.clock();
        self.detect_pause(now);
        self.shutdown.apply(&mut self.station, now);
        self.receive_pose(now)?;
        self.pump_serial();
        let now = self.clock();
        if let Some(m) = self.mavlink.as_mut() {
            m.pump(&mut self.station, now);
        }
        drain_events(&mut self.station, &mut self.out, now);
        self.maintain_auth(now, false);
        if let Some(w) = self.insecure.as_mut() {
            w.poll(now, "ground");
        }
        self.log_progress();
        Ok(())
    }

    /// After a pause the pose socket holds the poses of the pause: each was current when sent, none is
    /// now. Drop them (the filter restarts from the next live one) instead of flying them as current.
    fn detect_pause(&mut self, now: Duration) {
        let gap = self
            .last_step
            .map_or(Duration::ZERO, |t| now.saturating_sub(t));
        self.last_step = Some(now);
        if gap <= self.pause_after {
            return;
        }
        let mut dropped = 0u64;
        // Bounded: a source that never runs dry (a flood) must not hold the loop.
        while dropped < 10_000 && matches!(self.source.recv(Duration::ZERO), Ok(Some(_))) {
            dropped += 1;
        }
        self.pause.pauses += 1;
        self.pause.longest_ms = self.pause.longest_ms.max(gap.as_millis() as u64);
        self.pause.poses_dropped += dropped;
        tracing::warn!(
            "the ground was paused for {} ms (SIGSTOP, a stall): {dropped} queued poses dropped",
            gap.as_millis()
        );
        self.last_step = Some(self.clock());
    }

    /// Persists the keyed link's counters (reservation ahead of the sender, highest accepted).
    fn maintain_auth(&mut self, now: Duration, force: bool) {
        let Some(a) = self.auth.as_mut() else {
            return;
        };
        let rx = self.station.rx_highest_counter();
        let tx = self.station.link_sender_mut().auth_mut();
        if let Err(e) = a.maintain(tx, rx, now, force) {
            if !self.auth_write_failed {
                tracing::error!(
                    "cannot write the link counter state {}: {e}; the up-link stops when its \
                     counter reservation is used up rather than reuse a counter",
                    a.state_path().display()
                );
            }
            self.auth_write_failed = true;
        }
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
                self.out.flight.pose(&self.station, now);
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
        let f = self.station.pose_filter_stats();
        if f != self.pose_filter_seen {
            self.pose_filter_seen = f;
            tracing::warn!(
                "poses refused so far: gated {} (pose losses {}), repeated {} (frozen runs {}), \
                 stamps back {}, not finite {}, filter restarts {}",
                f.gated,
                f.gate_losses,
                f.repeated,
                f.frozen_runs,
                f.out_of_order,
                f.not_finite,
                f.resets
            );
        }
        let st = &self.station;
        let (e, r) = (st.estimate(), st.reference());
        let l = st.link_stats();
        tracing::info!(
            "t={:.1}s phase={} link={} pos=({:+.3},{:+.3},{:+.3}) err={:.3}m setpoints={} tlm={} rx_crc={} \
             rx_malformed={} rx_replays={} rx_mac_failures={} rx_downgrades={} rx_reorders={} rx_lost={} \
             vehicle_link: {} | vehicle_health: {} | uplink delay {} (look-ahead {:.0} ms)",
            st.mission_time(now).unwrap_or(0.0),
            st.phase().name(),
            st.link_state().name(),
            e.pos.x,
            e.pos.y,
            e.pos.z,
            ((e.pos.x - r.x[0]).powi(2) + (e.pos.y - r.y[0]).powi(2) + (e.pos.z - r.z[0]).powi(2))
                .sqrt(),
            st.stats().setpoints_sent,
            st.stats().telemetry_received,
            l.crc_errors,
            l.malformed,
            l.replays,
            l.mac_failures,
            l.downgrades,
            l.reorders,
            l.lost,
            vehicle_link_text(st.vehicle_link()),
            ground::vehicle_link::health_text(st.vehicle_health()),
            delay_text(st.uplink_delay()),
            st.compensation_horizon() * 1e3,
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
        self.maintain_auth(now, true);
        if let Some(csv) = self.out.csv.as_mut() {
            self.out.csv_rows = csv.rows();
            if let Err(e) = csv.flush() {
                self.out.csv_failed("flush", &e);
            }
        }
        std::mem::take(&mut self.out.flight).finish()?;
        let phase = self.station.phase();
        if let Some(p) = summary_json {
            let mut summary = Summary::new(
                &self.station,
                self.serial.stats(),
                self.shutdown.seen > 0,
                self.clock(),
            );
            summary.natnet = self.source.natnet_stats();
            summary.pauses = self.pause;
            summary.telemetry_csv = self.out.csv_path.clone();
            summary.telemetry_csv_rows = self.out.csv_rows;
            summary.telemetry_csv_error = self.out.csv_error.clone();
            write_summary(p, &summary)?;
        }
        let l = *self.station.link_stats();
        tracing::info!(
            "ground: finished in phase {} (setpoints sent {}, telemetry {}; downlink {}: {l}; \
             vehicle_link: {}; vehicle_health: {}; uplink delay {}, max {}, queue-growth reports {})",
            phase.name(),
            self.station.stats().setpoints_sent,
            self.station.stats().telemetry_received,
            if self.auth.is_some() {
                "authenticated"
            } else {
                "UNAUTHENTICATED"
            },
            vehicle_link_text(self.station.vehicle_link()),
            ground::vehicle_link::health_text(self.station.vehicle_health()),
            delay_text(self.station.uplink_delay()),
            delay_text(
                self.station
                    .uplink_latency()
                    .max_uplink_ms
                    .map(|ms| ms * 1e-3)
            ),
            self.station.uplink_latency().growth_reports,
        );
        match self.station.refusal() {
            // The mission goes on after a refused Land (the ground's own descent).
            Some((kind @ CommandKind::Land, reason)) => {
                tracing::warn!("ground: vehicle refused {kind:?}: {reason}")
            }
            Some((kind, reason)) => {
                tracing::error!("ground: vehicle refused {kind:?}: {reason}: exit 1")
            }
            None => {}
        }
        if let Some(e) = &self.out.csv_error {
            tracing::error!("telemetry CSV incomplete ({e}): exit 1");
        }
        Ok(
            if phase == MissionPhase::Done && self.out.csv_error.is_none() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            },
        )
    }
}
fn drain_events(station: &mut Station, out: &mut Outputs, now: Duration) {
    while let Some(ev) = station.poll_event() {
        out.flight.event(station, &ev, now);
        match ev {
            StationEvent::Telemetry { at, telemetry } => {
                if let Some(csv) = out.csv.as_mut() {
                    let mt = station.mission_time(at).unwrap_or(f64::NAN);
                    match csv.write(at.as_secs_f64(), mt, station.phase().name(), &telemetry) {
                        Ok(()) => out.csv_rows = csv.rows(),
                        Err(e) => out.csv_failed("write", &e),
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
            StationEvent::Link { at, from, to } => {
                if to == ground::vehicle_link::LinkState::Connected {
                    tracing::info!(
                        "t={:.3}s vehicle link {} -> {}",
                        at.as_secs_f64(),
                        from.name(),
                        to.name()
                    );
                } else {
                    tracing::warn!(
                        "t={:.3}s vehicle link {} -> {}",
                        at.as_secs_f64(),
                        from.name(),
                        to.name()
                    );
                }
            }
            StationEvent::Warning { at, message } => {
                tracing::warn!("t={:.3}s {message}", at.as_secs_f64());
            }
            StationEvent::VehicleHealth { at, health } => {
                tracing::warn!(
                    "t={:.3}s vehicle health: {}",
                    at.as_secs_f64(),
                    ground::vehicle_link::health_text(Some(&health))
                );
            }
            StationEvent::LinkDelay { at, report } => {
                tracing::warn!(
                    "t={:.3}s {}",
                    at.as_secs_f64(),
                    ground::uplink_latency::describe(&report)
                );
            }
            StationEvent::Ack { kind, status } => match status.refusal() {
                None => tracing::info!("t={:.3}s {kind:?} acknowledged", now.as_secs_f64()),
                Some(reason) => tracing::warn!(
                    "t={:.3}s vehicle refused {kind:?}: {reason}",
                    now.as_secs_f64()
                ),
            },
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
    /// Commands the vehicle explicitly refused.
    commands_refused: u64,
    /// Why the mission was aborted (null when it was not).
    abort_reason: Option<&'static str>,
    /// The last command the vehicle refused and why (null: none refused).
    refusal: Option<RefusalSummary>,
    /// Whether the ground attached to a vehicle it found armed.
    attached: bool,
    /// The vehicle link's state at exit and its changes.
    link_state: ground::vehicle_link::LinkState,
    link_state_stats: ground::vehicle_link::LinkStateStats,
    /// Poses the filter refused (gate, repeats, stamps going back).
    pose_filter: ground::pose_filter::PoseFilterStats,
    law_steps: u64,
    poses: u64,
    telemetry_received: u64,
    /// The station's decoder of the downlink.
    downlink: protocol::LinkStats,
    /// The vehicle's decoder of the uplink, from its latest LinkStatus (null before any).
    vehicle_link: Option<protocol::LinkStatus>,
    /// The vehicle's fault counters, from its latest VehicleHealth (null before any).
    vehicle_health: Option<protocol::VehicleHealth>,
    /// The uplink delay measured from the setpoint echo, and the queue-growth reports.
    uplink_latency: ground::uplink_latency::UplinkLatencyStats,
    serial: SerialStats,
    /// The NatNet source's counters (absent with a sim pose source).
    #[serde(skip_serializing_if = "Option::is_none")]
    natnet: Option<ground::pose::NatNetStats>,
    /// Loop pauses and the stale poses dropped after them.
    pauses: PauseStats,
    /// Where the telemetry rows went (null: no CSV), how many were handed to the writer (after an
    /// error, the last second of them may not be on disk), and the first write error (null: none;
    /// set, the exit code is 1).
    telemetry_csv: Option<PathBuf>,
    telemetry_csv_rows: u64,
    telemetry_csv_error: Option<String>,
}

/// A refused command in the summary: `{"command": "Arm", "code": 18, "reason": "pre-flight
/// failed: gyro not calibrated"}` (code: the ack's status byte, docs/protocol.md §4.4).
#[derive(Debug, Serialize)]
struct RefusalSummary {
    command: String,
    code: u8,
    reason: &'static str,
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
            commands_refused,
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
            commands_refused,
            abort_reason: station.abort_reason(),
            refusal: station.refusal().map(|(kind, reason)| RefusalSummary {
                command: format!("{kind:?}"),
                code: reason.code(),
                reason: reason.text(),
            }),
            attached: station.attached(),
            link_state: station.link_state(),
            link_state_stats: station.link_state_stats(),
            pose_filter: station.pose_filter_stats(),
            law_steps,
            poses,
            telemetry_received,
            downlink: *station.link_stats(),
            vehicle_link: station.vehicle_link().copied(),
            vehicle_health: station.vehicle_health().copied(),
            uplink_latency: station.uplink_latency(),
            serial,
            natnet: None,
            pauses: PauseStats::default(),
            telemetry_csv: None,
            telemetry_csv_rows: 0,
            telemetry_csv_error: None,
        }
    }
}

/// A delay [s] for the log lines, in ms.
fn delay_text(s: Option<f64>) -> String {
    s.map_or_else(|| "not measured".into(), |s| format!("{:.1} ms", s * 1e3))
}

/// The vehicle's counters for the log line.
fn vehicle_link_text(s: Option<&protocol::LinkStatus>) -> String {
    match s {
        None => "none yet".into(),
        Some(s) => format!(
            "frames {} lost {} crc_errors {} malformed {} replays {} mac_failures {} downgrades {} \
             reorders {}",
            s.frames,
            s.lost,
            s.crc_errors,
            s.malformed,
            s.replays,
            s.mac_failures,
            s.downgrades,
            s.reorders
        ),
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
            ground::law::GroundLaw::new(cfg.gains),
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
                "abort_reason",
                "attached",
                "commands_refused",
                "commands_sent",
                "downlink",
                "heartbeats_sent",
                "interrupted",
                "law_steps",
                "link_state",
                "link_state_stats",
                "pauses",
                "phase",
                "pose_filter",
                "poses",
                "refusal",
                "serial",
                "setpoints_sent",
                "setpoints_withheld",
                "telemetry_csv",
                "telemetry_csv_error",
                "telemetry_csv_rows",
                "telemetry_received",
                "uplink_latency",
                "uptime_s",
                "vehicle_health",
                "vehicle_link"
            ]
        );
        assert!(v["vehicle_link"].is_null(), "no LinkStatus received yet");
        assert!(
            v["vehicle_health"].is_null(),
            "no VehicleHealth received yet"
        );
        let mut lat = keys(&v["uplink_latency"]);
        lat.sort();
        assert_eq!(
            lat,
            [
                "first_growth_at_s",
                "growth_reports",
                "ignored",
                "max_uplink_ms",
                "samples",
                "uplink_ms"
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
