//! `ground`: the ground-station daemon. Reads pose (sim-link or OptiTrack NatNet), runs the ground side of
//! the control law at the pose rate, sends setpoint frames at 50 Hz over a serial radio, commands the
//! mission (arm, fly, land, disarm) and logs the vehicle's telemetry to CSV.
//!
//! Exit codes: 0 mission finished or interrupted and disarmed; 1 runtime failure or mission aborted;
//! 2 bad configuration or command line.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use nix::sys::signal::{SigSet, Signal};

use ground::config::{Config, PoseKind};
use ground::law::GroundLaw;
use ground::pose::{NatNetSource, PoseSource, SimPoseSource};
use ground::pose_filter::{PoseFilter, PoseMeasurement};
use ground::scenario::Scenario;
use ground::serial_link::SerialLink;
use ground::station::{MissionPhase, Station, StationEvent};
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

/// Blocks SIGINT/SIGTERM in every thread and counts them from one waiting thread; no unsafe handler.
fn install_signal_counter() -> Result<Arc<AtomicU32>> {
    let mut set = SigSet::empty();
    set.add(Signal::SIGINT);
    set.add(Signal::SIGTERM);
    set.thread_block().context("blocking SIGINT/SIGTERM")?;
    let count = Arc::new(AtomicU32::new(0));
    let c = Arc::clone(&count);
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            while let Ok(sig) = set.wait() {
                tracing::info!("received {sig:?}");
                c.fetch_add(1, Ordering::SeqCst);
            }
        })
        .context("spawning the signal thread")?;
    Ok(count)
}

/// SCHED_FIFO for the whole ground process at `priority` (0 = leave SCHED_OTHER). The ground's loop is
/// 100 Hz and needs well under 1 % of a core, but on a PC busy with other work an ordinary thread can be
/// kept off the CPU for 100 ms and more (seen as 135 ms gaps between setpoint frames in a demo run while
/// compilers ran), which the vehicle would see as a stale-setpoint hold. Best effort: without
/// CAP_SYS_NICE or an RLIMIT_RTPRIO it logs and carries on.
fn raise_priority(priority: i32) {
    if priority <= 0 {
        return;
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid, initialised sched_param that outlives the call; pid 0 is this
    // process; the call has no other memory effects.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        tracing::info!("SCHED_FIFO priority {priority}");
    } else {
        tracing::warn!(
            "SCHED_FIFO priority {priority} refused ({}); running SCHED_OTHER (grant CAP_SYS_NICE or \
             LimitRTPRIO to fix)",
            std::io::Error::last_os_error()
        );
    }
}

struct Outputs {
    csv: Option<TelemetryLog>,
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
    let signals = install_signal_counter()?;
    let device = cfg.serial.device.clone().context(
        "no serial device: set serial.device in the config or pass --serial /dev/ttyUSB0",
    )?;
    let mut serial = SerialLink::open(&device, cfg.serial.baud)?;
    let mut source: Box<dyn PoseSource> = match cfg.pose.source {
        PoseKind::Sim => Box::new(
            SimPoseSource::bind(cfg.pose.bind_addr())
                .with_context(|| format!("binding sim pose socket {}", cfg.pose.bind_addr()))?,
        ),
        PoseKind::Natnet => Box::new(
            NatNetSource::open(cfg.pose.natnet()?)
                .with_context(|| format!("opening NatNet socket {}", cfg.pose.bind_addr()))?,
        ),
    };
    let mut out = Outputs {
        csv: match &cfg.telemetry.csv {
            Some(p) => Some(
                TelemetryLog::create(p)
                    .with_context(|| format!("creating telemetry CSV {}", p.display()))?,
            ),
            None => None,
        },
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
    let mut station = Station::new(
        cfg.station(),
        scenario,
        GroundLaw::new(cfg.gains),
        PoseFilter::new(cfg.filter),
    );

    let epoch = Instant::now();
    let clock = || epoch.elapsed();
    let mut rx = [0u8; 512];
    let mut tx = [0u8; protocol::MAX_FRAME_LEN];
    let mut signals_seen = 0;
    let mut shutdown_at: Option<Duration> = None;
    let mut next_progress = Duration::from_secs(5);
    let land_timeout = Duration::from_secs_f64(cfg.mission.shutdown_land_timeout_s.max(0.0));

    while !station.phase().is_finished() {
        let now = clock();
        let sigs = signals.load(Ordering::SeqCst);
        if sigs > signals_seen {
            signals_seen = sigs;
            if sigs == 1 {
                tracing::info!(
                    "shutdown requested in phase {}: landing/disarming",
                    station.phase().name()
                );
                shutdown_at = Some(now);
                station.request_land(now);
            } else {
                tracing::warn!("second signal: kill");
                station.request_kill(now);
            }
        }
        if let Some(at) = shutdown_at
            && now.saturating_sub(at) > land_timeout
            && station.phase() == MissionPhase::Landing
        {
            tracing::warn!("landing took longer than {land_timeout:?}: disarming where it is");
            station.request_disarm(now);
        }

        let wait = station
            .next_deadline()
            .saturating_sub(now)
            .min(Duration::from_millis(5));
        match source.recv(wait) {
            Ok(Some(s)) => {
                let now = clock();
                let meas = PoseMeasurement {
                    pos: s.pos,
                    psi: s.psi,
                    captured_at: now.saturating_sub(s.age),
                };
                station.handle_pose(meas, now);
                source.report_status(&station.status(now));
            }
            Ok(None) => {}
            Err(e) => return Err(e).context("pose source failed"),
        }
        serial.maintain();
        loop {
            let n = serial.read(&mut rx);
            if n == 0 {
                break;
            }
            station.handle_bytes(&rx[..n], clock());
        }
        while let Some(n) = station.poll_transmit(clock(), &mut tx) {
            serial.write_frame(&tx[..n]);
        }
        drain_events(&mut station, &mut out, clock());
        let now = clock();
        if now >= next_progress {
            next_progress = now + Duration::from_secs(5);
            let e = station.estimate();
            let r = station.reference();
            tracing::info!(
                "t={:.1}s phase={} pos=({:+.3},{:+.3},{:+.3}) err={:.3}m setpoints={} tlm={} rx_crc={}",
                station.mission_time(now).unwrap_or(0.0),
                station.phase().name(),
                e.pos.x,
                e.pos.y,
                e.pos.z,
                ((e.pos.x - r.x[0]).powi(2)
                    + (e.pos.y - r.y[0]).powi(2)
                    + (e.pos.z - r.z[0]).powi(2))
                .sqrt(),
                station.stats().setpoints_sent,
                station.stats().telemetry_received,
                station.link_stats().crc_errors,
            );
        }
    }
    // Tell the simulator (if any) the mission is over: the loop above only reports after poses.
    source.report_status(&station.status(clock()));
    // Let the last frames (the disarm ack exchange is done) leave the UART before closing.
    std::thread::sleep(Duration::from_millis(50));
    drain_events(&mut station, &mut out, clock());
    if let Some(csv) = out.csv.as_mut() {
        csv.flush().context("flushing telemetry CSV")?;
    }
    let phase = station.phase();
    if let Some(p) = &cfg.telemetry.summary_json {
        write_summary(p, &station, &serial, signals_seen > 0, clock())?;
    }
    tracing::info!(
        "ground: finished in phase {} (setpoints sent {}, telemetry {}, downlink crc errors {})",
        phase.name(),
        station.stats().setpoints_sent,
        station.stats().telemetry_received,
        station.link_stats().crc_errors
    );
    Ok(if phase == MissionPhase::Done {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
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

fn write_summary(
    path: &std::path::Path,
    station: &Station,
    serial: &SerialLink,
    interrupted: bool,
    now: Duration,
) -> Result<()> {
    let s = station.stats();
    let l = station.link_stats();
    let ss = serial.stats();
    let json = format!(
        "{{\n  \"phase\": \"{}\",\n  \"interrupted\": {},\n  \"uptime_s\": {:.3},\n  \"setpoints_sent\": {},\n  \"setpoints_withheld\": {},\n  \"heartbeats_sent\": {},\n  \"commands_sent\": {},\n  \"law_steps\": {},\n  \"poses\": {},\n  \"telemetry_received\": {},\n  \"downlink\": {{\"frames\": {}, \"lost\": {}, \"crc_errors\": {}, \"resyncs\": {}, \"bytes_discarded\": {}, \"malformed\": {}}},\n  \"serial\": {{\"bytes_written\": {}, \"bytes_read\": {}, \"writes_dropped\": {}, \"losses\": {}, \"reopens\": {}}}\n}}\n",
        station.phase().name(),
        interrupted,
        now.as_secs_f64(),
        s.setpoints_sent,
        s.setpoints_withheld,
        s.heartbeats_sent,
        s.commands_sent,
        s.law_steps,
        s.poses,
        s.telemetry_received,
        l.frames,
        l.lost,
        l.crc_errors,
        l.resyncs,
        l.bytes_discarded,
        l.malformed,
        ss.bytes_written,
        ss.bytes_read,
        ss.writes_dropped,
        ss.losses,
        ss.reopens
    );
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(path, json).with_context(|| format!("writing summary {}", path.display()))
}
