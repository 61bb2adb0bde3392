//! `sim-link demo`: the whole system on one machine. Starts the real-time session, the `onboard` and
//! `ground` daemons (the binaries next to this one) over its pseudo-terminals, lets the ground arm, fly the
//! scenario, land and disarm, prints one progress line per second, stops everything cleanly and writes the
//! report (as `fly` does, plus `link.json`, the daemons' logs, the telemetry CSV, the ground's `flight.mcap`
//! and `demo.json`).
//! Run through `cargo run`, it first builds the two daemons so the README's first command just works.
//!
//! Ctrl-C lands: the demo forwards SIGINT to the ground daemon (which lands and disarms), then stops the
//! onboard daemon and writes the report of what was flown. A second Ctrl-C kills the motors.

use std::fs::File;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use common::process::{vm_rss_kib, wait_timeout};
use common::signals::Shutdown;
use ground::station::MissionPhase;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde::Serialize;

use super::serve::{PoseMode, RtArgs, free_udp_port};
use crate::realtime::Session;
use crate::realtime::ground_config::ground_sim_toml;
use crate::realtime::onboard_config::onboard_sim_toml;
use crate::realtime::session::SessionReport;
use crate::realtime::session::{daemon_baud, link_profile};

/// Arguments of `sim-link demo`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    #[command(flatten)]
    pub rt: RtArgs,
    /// Fly only the first S seconds of the scenario, then land (default: the whole scenario, 100 s
    /// for paper-18).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Output directory.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Directory holding the `ground` and `onboard` binaries (default: next to this executable).
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
    /// No progress lines.
    #[arg(long)]
    pub quiet: bool,
    /// Serve the ground's flight log live over the Foxglove WebSocket protocol on ADDR (e.g.
    /// 127.0.0.1:8765; passed to the ground daemon as --foxglove). The file is written either way.
    #[arg(long, value_name = "ADDR")]
    pub foxglove: Option<SocketAddr>,
    /// Fly the radio link unauthenticated. By default the demo writes a fresh 256-bit key for the
    /// run (`<out>/link.key`, mode 0600) and both daemons fly with `--key`.
    #[arg(long)]
    pub insecure: bool,
    /// Pass `--mavlink URL` to the ground daemon: a MAVLink GCS (QGroundControl on
    /// udp:127.0.0.1:14550) watches the flight and arms it (docs/mavlink.md).
    #[arg(long, value_name = "URL")]
    pub mavlink: Option<String>,
    /// Control law both daemons fly (backstepping or pid, docs/baseline.md), with their built-in
    /// gains.
    #[arg(long, value_name = "KIND", default_value = "backstepping")]
    pub controller: common::controller_kind::ControllerKind,
}

/// A fresh key for this run in `<out>/link.key` (the previous run's key and counter files are
/// removed first: a new key starts fresh counters), loaded back for the simulator's taps.
fn fresh_run_key(out: &Path) -> Result<(PathBuf, protocol::auth::Key)> {
    let path = out.join("link.key");
    for p in [
        path.clone(),
        common::link_auth::default_state_file(&path, "ground"),
        common::link_auth::default_state_file(&path, "onboard"),
    ] {
        match std::fs::remove_file(&p) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("removing {}", p.display())),
        }
    }
    common::link_auth::generate_key_file(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    let key = common::link_auth::load_key(&path)
        .with_context(|| format!("reading {}", path.display()))?;
    Ok((path, key))
}

/// Peak resident memory seen per process [kB].
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Rss {
    /// ground daemon.
    pub ground_kb: u64,
    /// onboard daemon.
    pub onboard_kb: u64,
    /// sim-link itself (plant, link, report buffers).
    pub sim_link_kb: u64,
}

#[derive(Serialize)]
struct DemoJson<'a> {
    scenario: &'a str,
    profile: &'a str,
    duration_s: Option<f64>,
    ground_exit: Option<i32>,
    onboard_exit: Option<i32>,
    interrupted: bool,
    peak_rss: Rss,
    median_rss: Rss,
    rss_samples: usize,
    ground_cmd: String,
    onboard_cmd: String,
}

fn find_binary(dir: &Path, name: &str) -> Result<PathBuf> {
    let p = dir.join(name);
    if p.is_file() {
        Ok(p)
    } else {
        bail!(
            "cannot find the `{name}` binary in {} — build all three first: \
             cargo build --release -p ground -p onboard -p sim-link",
            dir.display()
        )
    }
}

/// Under `cargo run` (which sets `CARGO`), builds the two daemons in the same profile first, so that
/// `cargo run --release -p sim-link -- demo` works from a fresh checkout and never flies stale
/// binaries. Outside cargo nothing is built: the binaries must be there.
fn build_siblings_under_cargo(bin_dir: &Path) -> Result<()> {
    let Some(cargo) = std::env::var_os("CARGO") else {
        return Ok(());
    };
    let release = bin_dir.file_name().is_some_and(|n| n == "release");
    let mut cmd = Command::new(cargo);
    cmd.args(["build", "-p", "ground", "-p", "onboard", "--bins"]);
    if release {
        cmd.arg("--release");
    }
    eprintln!(
        "sim-link demo: building the ground and onboard daemons (cargo build -p ground -p onboard)"
    );
    let status = cmd
        .status()
        .context("running cargo build for the daemons")?;
    if !status.success() {
        bail!("building the ground and onboard daemons failed ({status})");
    }
    Ok(())
}

fn send(child: &Child, sig: Signal) {
    if let Ok(pid) = i32::try_from(child.id()) {
        let _ = kill(Pid::from_raw(pid), sig);
    }
}

fn phase_name(code: u8) -> &'static str {
    MissionPhase::from_code(code).map_or("?", MissionPhase::name)
}

/// Waits until `path` holds a line containing `needle` (the onboard daemon's "rt-loop:" report:
/// its port is open and its loop runs), or `child` exits, or `limit` passes.
fn wait_for_log_line(path: &Path, needle: &str, child: &mut Child, limit: Duration) -> Result<()> {
    let deadline = std::time::Instant::now() + limit;
    let mut nap = Duration::from_millis(1);
    loop {
        if std::fs::read_to_string(path).is_ok_and(|t| t.contains(needle)) {
            return Ok(());
        }
        if let Some(st) = child.try_wait().context("waiting for onboard")? {
            bail!(
                "onboard exited ({st}) before it was ready; see {}",
                path.display()
            );
        }
        if std::time::Instant::now() >= deadline {
            bail!("onboard not ready after {limit:?}; see {}", path.display());
        }
        // A file has no change notification here; the nap grows so a slow start costs few reads.
        std::thread::sleep(nap);
        nap = (nap * 2).min(Duration::from_millis(20));
    }
}

fn median(v: &mut [u64]) -> u64 {
    if v.is_empty() {
        return 0;
    }
    v.sort_unstable();
    v[v.len() / 2]
}

/// Where the daemons' binaries are: `--bin-dir`, else next to this executable.
fn bin_dir(args: &Args) -> Result<PathBuf> {
    match &args.bin_dir {
        Some(d) => Ok(d.clone()),
        None => std::env::current_exe()
            .context("locating this executable")?
            .parent()
            .map(Path::to_path_buf)
            .context("this executable has no directory"),
    }
}

/// The two daemons' command lines, before spawning.
struct DaemonCommands {
    onboard: Command,
    ground: Command,
}

impl DaemonCommands {
    fn new(
        args: &Args,
        session: &Session,
        bins: [&Path; 2],
        baud: u32,
        ground_pose: SocketAddr,
        key_file: Option<&Path>,
    ) -> Self {
        let [onboard_bin, ground_bin] = bins;
        let mut onboard = Command::new(onboard_bin);
        onboard
            .arg("--config")
            .arg(args.out.join("onboard-sim.toml"))
            .arg("--serial")
            .arg(session.vehicle_tty())
            .args([
                "--baud",
                &baud.to_string(),
                "--imu",
                "sim",
                "--motors",
                "sim",
            ])
            .args(["--sim-addr", &session.motor_addr().to_string()]);
        let mut ground = Command::new(ground_bin);
        ground
            .arg("--config")
            .arg(args.out.join("ground-sim.toml"))
            .arg("--serial")
            .arg(session.ground_tty())
            .args(["--baud", &baud.to_string(), "--scenario", &args.rt.scenario])
            .args(["--pose-bind", &ground_pose.to_string()])
            .arg("--telemetry-csv")
            .arg(args.out.join("telemetry.csv"))
            .arg("--summary-json")
            .arg(args.out.join("ground-summary.json"))
            .arg("--log")
            .arg(&args.out);
        if let Some(a) = args.foxglove {
            ground.arg("--foxglove").arg(a.to_string());
        }
        for c in [&mut onboard, &mut ground] {
            c.args(["--controller", args.controller.name()]);
            match key_file {
                Some(k) => c.arg("--key").arg(k),
                None => c.arg("--insecure"),
            };
        }
        match args.rt.pose {
            PoseMode::Sim => {
                ground.args(["--pose", "sim"]);
            }
            PoseMode::Natnet => {
                ground
                    .args(["--pose", "natnet", "--status-to"])
                    .arg(session.status_addr().to_string());
                if let Some(a) = session.natnet_server() {
                    ground.arg("--natnet-server").arg(a.to_string());
                }
            }
        }
        if let Some(d) = args.duration {
            ground.args(["--duration", &d.to_string()]);
        }
        if let Some(u) = &args.mavlink {
            ground.args(["--mavlink", u]);
        }
        if let Some(v) = &args.rt.vehicle {
            // The ground checks a waypoint plan against the same vehicle as the simulator.
            ground.arg("--vehicle").arg(v);
        }
        for c in [&mut onboard, &mut ground] {
            // Own process groups: a Ctrl-C at the terminal reaches only the demo, which stops the
            // daemons in the safe order (ground lands and disarms first).
            std::os::unix::process::CommandExt::process_group(c, 0);
            c.stdin(Stdio::null());
        }
        Self { onboard, ground }
    }

    /// The command line as one string (for demo.json).
    fn describe(c: &Command) -> String {
        std::iter::once(c.get_program())
            .chain(c.get_args())
            .map(|a| a.to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// Starts onboard, then (once it listens) the ground, each logging to `<out>/<name>.log`.
    fn spawn(mut self, out: &Path) -> Result<(Child, Child)> {
        let log = |name: &str| -> Result<File> {
            let p = out.join(name);
            File::create(&p).with_context(|| format!("creating {}", p.display()))
        };
        let onboard_log = log("onboard.log")?;
        let mut onboard = self
            .onboard
            .stdout(onboard_log.try_clone().context("onboard.log")?)
            .stderr(onboard_log)
            .spawn()
            .with_context(|| {
                format!("starting {}", self.onboard.get_program().to_string_lossy())
            })?;
        // The ground starts once onboard's loop runs (its port is open by then), so the ground's
        // first setpoints are read as they come, not lost to a closed port.
        if let Err(e) = wait_for_log_line(
            &out.join("onboard.log"),
            "rt-loop:",
            &mut onboard,
            Duration::from_secs(20),
        ) {
            send(&onboard, Signal::SIGINT);
            let _ = wait_timeout(&mut onboard, Duration::from_secs(5));
            return Err(e);
        }
        let ground_log = log("ground.log")?;
        match self
            .ground
            .stdout(ground_log.try_clone().context("ground.log")?)
            .stderr(ground_log)
            .spawn()
        {
            Ok(g) => Ok((onboard, g)),
            Err(e) => {
                send(&onboard, Signal::SIGINT);
                let _ = wait_timeout(&mut onboard, Duration::from_secs(5));
                Err(e).with_context(|| {
                    format!("starting {}", self.ground.get_program().to_string_lossy())
                })
            }
        }
    }
}

/// What watching the flight produced.
struct Watched {
    ground_exit: Option<ExitStatus>,
    interrupted: bool,
    /// (ground, onboard, sim-link) VmRSS [KiB], once a second.
    rss: Vec<(u64, u64, u64)>,
}

/// Watches the flight until the ground daemon exits: forwards Ctrl-C (first: land, second: kill),
/// lands on overrun, stops on an early onboard exit or a simulator failure, samples memory and prints
/// one progress line per second.
fn watch(
    args: &Args,
    session: &Session,
    shutdown: &Shutdown,
    ground: &mut Child,
    onboard: &mut Child,
    mission_s: f64,
) -> Result<Watched> {
    let started = Instant::now();
    // Generous: take-off wait, the mission, landing and disarm.
    let hard_limit = Duration::from_secs_f64(mission_s + 60.0);
    let mut next_line = Duration::from_secs(1);
    let mut interrupted = false;
    let mut signals_seen = 0;
    let mut forced_at: Option<Instant> = None;
    let mut rss: Vec<(u64, u64, u64)> = Vec::new();
    let ground_exit = loop {
        // Waits on the signal counter (woken at once by Ctrl-C), at most 50 ms.
        let sigs = shutdown.wait_past(signals_seen, Duration::from_millis(50));
        if let Some(s) = ground.try_wait()? {
            break Some(s);
        }
        if let Some(s) = onboard.try_wait()? {
            eprintln!(
                "sim-link demo: the onboard daemon exited early ({s}); see {}",
                args.out.join("onboard.log").display()
            );
            send(ground, Signal::SIGINT);
            break wait_timeout(ground, Duration::from_secs(15))?;
        }
        if session.thread_failed() {
            eprintln!("sim-link demo: the simulator stopped; shutting the daemons down");
            send(ground, Signal::SIGINT);
            break wait_timeout(ground, Duration::from_secs(15))?;
        }
        if sigs > signals_seen {
            signals_seen = sigs;
            interrupted = true;
            // First: land and disarm. Second: kill.
            send(ground, Signal::SIGINT);
            eprintln!(
                "sim-link demo: {}",
                if sigs == 1 {
                    "interrupted: landing and disarming (Ctrl-C again to kill the motors)"
                } else {
                    "killing the motors"
                }
            );
        }
        if started.elapsed() > hard_limit && forced_at.is_none() {
            eprintln!("sim-link demo: the mission overran {hard_limit:?}; landing");
            send(ground, Signal::SIGINT);
            forced_at = Some(Instant::now());
        }
        if let Some(at) = forced_at
            && at.elapsed() > Duration::from_secs(30)
        {
            let _ = ground.kill();
            break ground.try_wait()?;
        }
        let el = session.elapsed();
        if el >= next_line {
            next_line += Duration::from_secs(1);
            if let (Some(g), Some(o)) = (vm_rss_kib(ground.id()), vm_rss_kib(onboard.id())) {
                rss.push((g, o, vm_rss_kib(std::process::id()).unwrap_or(0)));
            }
            if !args.quiet {
                print_progress(session);
            }
        }
    };
    Ok(Watched {
        ground_exit,
        interrupted,
        rss,
    })
}

fn print_progress(session: &Session) {
    let p = session.shared().progress();
    println!(
        "t={:>6.1}s {:<9} err={:>6.1} mm h={:>5.2} m pwm=[{:>4.1} {:>4.1} {:>4.1} {:>4.1}]% \
         frames tx={} rx={} lost={} crc={}{}",
        if p.mission_t.is_finite() {
            p.mission_t
        } else {
            0.0
        },
        phase_name(p.phase),
        p.pos_err_m * 1e3,
        p.height_m,
        p.pwm_pct[0],
        p.pwm_pct[1],
        p.pwm_pct[2],
        p.pwm_pct[3],
        p.setpoints_tx,
        p.setpoints_rx,
        p.chunks_lost,
        p.crc_errors,
        if p.outage { " OUTAGE" } else { "" }
    );
}

/// SIGINT to the onboard daemon (the ground has disarmed the vehicle); killed if it does not stop.
fn stop_onboard(onboard: &mut Child) -> Result<Option<ExitStatus>> {
    send(onboard, Signal::SIGINT);
    Ok(match wait_timeout(onboard, Duration::from_secs(10))? {
        Some(s) => Some(s),
        None => {
            eprintln!("sim-link demo: the onboard daemon did not stop on SIGINT; killing it");
            let _ = onboard.kill();
            None
        }
    })
}

/// Peak and median of the memory samples.
fn rss_figures(rss: &[(u64, u64, u64)]) -> (Rss, Rss) {
    let col = |f: fn(&(u64, u64, u64)) -> u64| rss.iter().map(f).collect::<Vec<_>>();
    let (mut g, mut o, mut s) = (col(|r| r.0), col(|r| r.1), col(|r| r.2));
    let peak = Rss {
        ground_kb: g.iter().copied().max().unwrap_or(0),
        onboard_kb: o.iter().copied().max().unwrap_or(0),
        sim_link_kb: s.iter().copied().max().unwrap_or(0),
    };
    let med = Rss {
        ground_kb: median(&mut g),
        onboard_kb: median(&mut o),
        sim_link_kb: median(&mut s),
    };
    (peak, med)
}

/// The three closing lines: tracking, link and memory, files written.
fn print_results(report: &SessionReport, peak: &Rss, files: usize, out: &Path) {
    let m = &report.plant.metrics;
    let l = &report.link;
    println!(
        "sim-link demo: flew {:.1} s; MAE x/y/z {:.1}/{:.1}/{:.1} mm (ξ {:.1} mm), AME ξ {:.1} mm, \
         PWM {:.1}..{:.1} %",
        m.sim_s,
        m.mae_m.x * 1e3,
        m.mae_m.y * 1e3,
        m.mae_m.z * 1e3,
        m.mae_xi_m * 1e3,
        m.ame_xi_m * 1e3,
        m.pwm_pct.min,
        m.pwm_pct.max
    );
    println!(
        "sim-link demo: setpoints {:.2} Hz (p50 interval {:.2} ms), uplink lost {} of {} chunks, \
         CRC errors up/down {}/{}; peak RSS ground {} kB, onboard {} kB",
        l.setpoint_rate_hz,
        l.setpoint_interval_p50_ms,
        l.uplink.emulator.chunks_lost,
        l.uplink.emulator.chunks_in,
        l.uplink.received.crc_errors,
        l.downlink.received.crc_errors,
        peak.ground_kb,
        peak.onboard_kb
    );
    println!(
        "sim-link demo: wrote {files} files to {} (+ demo.json, telemetry.csv, flight.mcap, ground.log, onboard.log)",
        out.display()
    );
}

/// Runs the subcommand: set up, start, watch, stop, report.
pub fn run(args: Args) -> Result<()> {
    if let Some(d) = args.duration
        && !(d > 0.0 && d.is_finite())
    {
        bail!("--duration must be a positive number of seconds, got {d}");
    }
    let bin_dir = bin_dir(&args)?;
    // Bad arguments fail before anything is built or started.
    let ground_pose = SocketAddr::from(([127, 0, 0, 1], free_udp_port()?));
    let mut cfg = args
        .rt
        .session(ground_pose, SocketAddr::from(([127, 0, 0, 1], 0)))?;
    if args.bin_dir.is_none() {
        build_siblings_under_cargo(&bin_dir)?;
    }
    let ground_bin = find_binary(&bin_dir, "ground")?;
    let onboard_bin = find_binary(&bin_dir, "onboard")?;
    let baud = daemon_baud(&link_profile(&cfg.profile, cfg.baud, cfg.no_random_faults));
    let profile_name = cfg.profile.name;
    let onboard_toml = onboard_sim_toml(&cfg.profile);
    let ground_toml = ground_sim_toml(&cfg.profile, baud, !args.insecure);
    let scenario_name = cfg.scenario.name.clone();
    let mission_s = args.duration.unwrap_or(cfg.scenario.duration_s);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating output directory {}", args.out.display()))?;
    let key_file = if args.insecure {
        None
    } else {
        let (path, key) = fresh_run_key(&args.out)?;
        cfg.auth = Some(key);
        Some(path)
    };
    let shutdown = Shutdown::install().context("installing the signal handlers")?;
    let session = Session::start(cfg)?;
    let onboard_cfg = args.out.join("onboard-sim.toml");
    std::fs::write(&onboard_cfg, onboard_toml)
        .with_context(|| format!("writing {}", onboard_cfg.display()))?;
    let ground_cfg = args.out.join("ground-sim.toml");
    std::fs::write(&ground_cfg, ground_toml)
        .with_context(|| format!("writing {}", ground_cfg.display()))?;
    let cmds = DaemonCommands::new(
        &args,
        &session,
        [&onboard_bin, &ground_bin],
        baud,
        ground_pose,
        key_file.as_deref(),
    );
    let (onboard_line, ground_line) = (
        DaemonCommands::describe(&cmds.onboard),
        DaemonCommands::describe(&cmds.ground),
    );
    let (mut onboard, mut ground) = cmds.spawn(&args.out)?;
    if !args.quiet {
        println!(
            "sim-link demo: {scenario_name} with the {profile_name} profile, {mission_s:.0} s of mission, \
             logs and report in {}",
            args.out.display()
        );
    }
    let watched = watch(
        &args,
        &session,
        &shutdown,
        &mut ground,
        &mut onboard,
        mission_s,
    )?;
    // The ground is done (it disarmed the vehicle); now the onboard daemon.
    let onboard_exit = stop_onboard(&mut onboard)?;
    let ground_exit = watched.ground_exit;
    let report = session.finish()?;
    let written = report.write(&args.out)?;
    let (peak, med) = rss_figures(&watched.rss);
    let demo = DemoJson {
        scenario: &scenario_name,
        profile: profile_name,
        duration_s: args.duration,
        ground_exit: ground_exit.and_then(|s| s.code()),
        onboard_exit: onboard_exit.and_then(|s| s.code()),
        interrupted: watched.interrupted,
        peak_rss: peak,
        median_rss: med,
        rss_samples: watched.rss.len(),
        ground_cmd: ground_line,
        onboard_cmd: onboard_line,
    };
    let demo_path = args.out.join("demo.json");
    std::fs::write(&demo_path, serde_json::to_string_pretty(&demo)? + "\n")
        .with_context(|| format!("writing {}", demo_path.display()))?;
    print_results(&report, &peak, written.len(), &args.out);
    let m = &report.plant.metrics;
    let g_ok = ground_exit.is_some_and(|s| s.success());
    let o_ok = onboard_exit.is_some_and(|s| s.success());
    if !g_ok || !o_ok || m.crashed {
        bail!(
            "demo did not finish cleanly: ground {:?}, onboard {:?}, crashed {} (see the logs in {})",
            ground_exit,
            onboard_exit,
            m.crashed,
            args.out.display()
        );
    }
    Ok(())
}
