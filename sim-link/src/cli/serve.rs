//! `sim-link serve`: the simulated vehicle in real time, for daemons started by hand (or by a test).
//!
//! Creates the two pseudo-terminals and the sockets, prints the command lines to start `ground` and
//! `onboard` with, and runs until SIGINT/SIGTERM (or, with `--exit-when-done`, until the ground reports
//! its mission finished). Then it writes the same report as `fly` plus `link.json` into `--out`.

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use ground::pose::natnet::{AxisMap, NatNetVersion};
use ground::scenario::Scenario;
use onboard::vehicle::VehicleParams;

use crate::cli::attack_args::AttackArgs;
use crate::cli::fault_args::FaultArgs;
use crate::cli::knob_args::KnobArgs;
use crate::faults::Window;
use crate::natnet_tx::NatNetTxConfig;
use crate::profile::Profile;
use crate::realtime::ground_config::ground_sim_toml;
use crate::realtime::onboard_config::onboard_sim_toml;
use crate::realtime::plant_loop::PoseOut;
use crate::realtime::session::{daemon_baud, link_profile};
use crate::realtime::{Session, SessionConfig, signals};
use ground::station::MissionPhase;

/// How sim-link hands pose to the ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PoseMode {
    /// sim-link's own pose datagrams.
    Sim,
    /// OptiTrack NatNet frames (unicast), as Motive would send them.
    Natnet,
}

/// Options shared by `serve` and `demo`.
#[derive(clap::Args, Debug, Clone)]
pub struct RtArgs {
    /// Scenario: paper-15, paper-18, hover, or a scenario TOML path (its perturbation is applied).
    #[arg(long, default_value = "paper-18")]
    pub scenario: String,
    /// Realism profile: ideal, lab, harsh, or a profile TOML file.
    #[arg(long, default_value = "lab")]
    pub profile: String,
    /// Seed of every random source.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Scheduled link and IMU outages.
    #[command(flatten)]
    pub faults: FaultArgs,
    /// Radio baud rate [bit/s] (default: the profile's).
    #[arg(long)]
    pub baud: Option<u32>,
    /// Turn the profile's random frame loss and bit errors off (outages still apply).
    #[arg(long)]
    pub no_random_faults: bool,
    /// Pose path to the ground: sim datagrams or NatNet frames.
    #[arg(long, value_enum, default_value = "sim")]
    pub pose: PoseMode,
    /// NatNet bitstream to emit: 3.0, 3.1, 4.0 (the 3.x layout, Motive 3.0), 4.1, 4.2 (the same
    /// spellings as the ground's pose.natnet_version).
    #[arg(long, default_value = "4.1")]
    pub natnet_version: String,
    /// Rigid-body streaming id in NatNet frames.
    #[arg(long, default_value_t = 1)]
    pub rigid_body_id: i32,
    /// Rigid-body name in the NatNet model definitions.
    #[arg(long, default_value = "quad")]
    pub rigid_body_name: String,
    /// NatNet command address of the Motive stand-in (port 0: a free one); the ground connects here.
    #[arg(long, default_value = "127.0.0.1:0")]
    pub natnet_command: SocketAddr,
    /// Stream NatNet multicast to GROUP:PORT (Motive: 239.255.42.99:1511) instead of unicast to the
    /// connected clients.
    #[arg(long, value_name = "GROUP:PORT")]
    pub natnet_multicast: Option<std::net::SocketAddrV4>,
    /// Interface NatNet multicast leaves through (loopback keeps it on this machine).
    #[arg(long, default_value = "127.0.0.1")]
    pub natnet_interface: std::net::Ipv4Addr,
    /// Vehicle parameters TOML (the onboard crate's format; default: the paper's vehicle) of the
    /// simulated airframe; the daemons read their own (give them the same file). A
    /// `motor_time_constant_s` that disagrees with the profile's motor lag is an error.
    #[arg(long, value_name = "FILE")]
    pub vehicle: Option<PathBuf>,
    /// Profile overrides (`--set`) and the plant's vehicle file (`--plant`, instead of --vehicle).
    #[command(flatten)]
    pub knobs: KnobArgs,
    /// Give the ground's serial device this stable name (a symlink to the PTY), like a udev name.
    #[arg(long, value_name = "PATH")]
    pub ground_link: Option<PathBuf>,
    /// Unplug the ground's serial port for DURATION s from mission time START, then plug a new one in
    /// behind --ground-link (tests the ground's reopen with backoff).
    #[arg(long, value_name = "START:DURATION", requires = "ground_link")]
    pub vanish_ground_port: Option<Window>,
    /// Capture and injection by an attacker on the channel.
    #[command(flatten)]
    pub attack: AttackArgs,
}

impl RtArgs {
    /// Loads and checks everything, so bad input fails before anything starts.
    pub fn resolve(&self) -> Result<(Scenario, Profile, VehicleParams, NatNetVersion)> {
        let scenario = Scenario::load(&self.scenario)
            .with_context(|| format!("scenario {:?}", self.scenario))?;
        let knobs = self.knobs.resolve(&self.profile, self.vehicle.as_deref())?;
        // A waypoint plan is checked against the vehicle before the session starts (the ground
        // daemon checks it again with its own --vehicle).
        ground::plan::preflight::preflight(
            &scenario,
            &ground::gains::GroundGains::paper(),
            &knobs.vehicle,
        )
        .with_context(|| format!("scenario {:?}", self.scenario))?;
        let profile = knobs.profile;
        // The simulated airframe: the plant's file if given, else the vehicle's (the profile's
        // `plant` scales are applied by the plant loop).
        let vehicle = knobs.plant.unwrap_or(knobs.vehicle);
        let version = NatNetVersion::parse(&self.natnet_version)
            .map_err(|e| anyhow::anyhow!("--natnet-version: {e}"))?;
        if let Some(m) = self.natnet_multicast
            && !m.ip().is_multicast()
        {
            bail!(
                "--natnet-multicast {m}: {} is not a multicast group",
                m.ip()
            );
        }
        if self.baud == Some(0) {
            bail!("--baud must be positive");
        }
        Ok((scenario, profile, vehicle, version))
    }

    /// A session configuration sending pose to `ground_pose`.
    pub fn session(
        &self,
        ground_pose: SocketAddr,
        motor_bind: SocketAddr,
    ) -> Result<SessionConfig> {
        let (scenario, profile, vehicle, version) = self.resolve()?;
        let pose_out = match self.pose {
            PoseMode::Sim => PoseOut::Sim {
                ground: ground_pose,
            },
            PoseMode::Natnet => {
                let mut command = self.natnet_command;
                if command.port() == 0 {
                    // Known before the plant thread binds it, so the ground's command line can say it.
                    command.set_port(free_udp_port()?);
                }
                PoseOut::NatNet {
                    tx: NatNetTxConfig {
                        command,
                        multicast: self.natnet_multicast,
                        interface: self.natnet_interface,
                        version,
                        body_id: self.rigid_body_id,
                        body_name: self.rigid_body_name.clone(),
                        map: AxisMap::default(),
                    },
                }
            }
        };
        Ok(SessionConfig {
            scenario,
            profile,
            seed: self.seed,
            vehicle,
            pose_out,
            motor_bind,
            status_bind: SocketAddr::from(([127, 0, 0, 1], 0)),
            faults: self.faults.plan(),
            baud: self.baud,
            no_random_faults: self.no_random_faults,
            record: true,
            ground_link: self.ground_link.clone(),
            vanish_ground_port: self.vanish_ground_port,
            auth: None,
            attack: self.attack.config(),
        })
    }
}

/// A free UDP port on 127.0.0.1 (bound and released; fine for a local test rig).
pub fn free_udp_port() -> Result<u16> {
    let s = UdpSocket::bind("127.0.0.1:0").context("finding a free UDP port")?;
    Ok(s.local_addr()?.port())
}

/// Arguments of `sim-link serve`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    #[command(flatten)]
    pub rt: RtArgs,
    /// Where the ground daemon listens for pose (its --pose-bind).
    #[arg(long, default_value = "127.0.0.1:14600")]
    pub ground_pose: SocketAddr,
    /// Where the onboard daemon sends motor packets (its --sim-addr); port 0 picks a free one.
    #[arg(long, default_value = "127.0.0.1:14700")]
    pub motor_bind: SocketAddr,
    /// Write the PTY paths and addresses as JSON here once ready.
    #[arg(long, value_name = "PATH")]
    pub info_json: Option<PathBuf>,
    /// Directory for the report (samples.csv, metrics.json, figures, link.json).
    #[arg(long, default_value = "out/serve")]
    pub out: PathBuf,
    /// Stop by itself 1 s after the ground reports its mission finished.
    #[arg(long)]
    pub exit_when_done: bool,
    /// The link key the daemons are started with (`ground keygen`): the simulator's taps verify
    /// with it and the printed command lines pass `--key` instead of `--insecure`.
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let mut cfg = args.rt.session(args.ground_pose, args.motor_bind)?;
    if let Some(k) = &args.key {
        cfg.auth = Some(common::link_auth::load_key(k)?);
    }
    let link_flag = match &args.key {
        Some(k) => format!("--key {}", k.display()),
        None => "--insecure".to_owned(),
    };
    let baud = daemon_baud(&link_profile(&cfg.profile, cfg.baud, cfg.no_random_faults));
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let onboard_cfg = args.out.join("onboard-sim.toml");
    std::fs::write(&onboard_cfg, onboard_sim_toml(&cfg.profile))
        .with_context(|| format!("writing {}", onboard_cfg.display()))?;
    let ground_cfg = args.out.join("ground-sim.toml");
    std::fs::write(
        &ground_cfg,
        ground_sim_toml(&cfg.profile, baud, args.key.is_some()),
    )
    .with_context(|| format!("writing {}", ground_cfg.display()))?;
    let signals = signals::counter()?;
    let session = Session::start(cfg)?;
    let pose_flag = match args.rt.pose {
        PoseMode::Sim => format!("--pose sim --pose-bind {}", args.ground_pose),
        PoseMode::Natnet => format!(
            "--pose natnet --natnet-server {} --status-to {}",
            session
                .natnet_server()
                .map(|a| a.to_string())
                .unwrap_or_default(),
            session.status_addr()
        ),
    };
    let ground_cmd = format!(
        "ground --config {} --serial {} --baud {baud} {pose_flag} --scenario {} {link_flag}",
        ground_cfg.display(),
        session.ground_tty().display(),
        args.rt.scenario
    );
    let onboard_cmd = format!(
        "onboard --config {} --serial {} --baud {baud} --imu sim --motors sim --sim-addr {} {link_flag}",
        onboard_cfg.display(),
        session.vehicle_tty().display(),
        session.motor_addr()
    );
    println!("sim-link serve: ready");
    println!("  ground:  {ground_cmd}");
    println!("  onboard: {onboard_cmd}");
    if let Some(p) = &args.info_json {
        let info = serde_json::json!({
            "ground_tty": session.ground_tty(),
            "vehicle_tty": session.vehicle_tty(),
            "motor_addr": session.motor_addr().to_string(),
            "status_addr": session.status_addr().to_string(),
            "natnet_server": session.natnet_server().map(|a| a.to_string()),
            "ground_pose": args.ground_pose.to_string(),
            "baud": baud,
            "ground_cmd": ground_cmd,
            "onboard_cmd": onboard_cmd,
            "onboard_config": onboard_cfg,
            "ground_config": ground_cfg,
            "inject_socket": args.rt.attack.inject,
            "capture_dir": args.rt.attack.capture,
        });
        let tmp = p.with_extension("tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(&info)? + "\n")
            .with_context(|| format!("writing {}", tmp.display()))?;
        // Rename so a reader polling for the file never sees half of it.
        std::fs::rename(&tmp, p).with_context(|| format!("writing {}", p.display()))?;
    }
    let mut done_since: Option<Duration> = None;
    loop {
        std::thread::sleep(Duration::from_millis(100));
        if signals.requested() {
            eprintln!("sim-link serve: signal received, stopping");
            break;
        }
        if session.thread_failed() {
            break;
        }
        if args.exit_when_done
            && MissionPhase::from_code(session.shared().mission_phase())
                .is_some_and(MissionPhase::is_finished)
        {
            let since = *done_since.get_or_insert(session.elapsed());
            if session.elapsed() - since > Duration::from_secs(1) {
                break;
            }
        }
    }
    let report = session.finish()?;
    let written = report.write(&args.out)?;
    let m = &report.plant.metrics;
    println!(
        "sim-link serve: flew {:.1} s, MAE ξ {:.1} mm, setpoints {:.2} Hz, uplink CRC errors {}; wrote {} files to {}",
        m.sim_s,
        m.mae_xi_m * 1e3,
        report.link.setpoint_rate_hz,
        report.link.uplink.received.crc_errors,
        written.len(),
        args.out.display()
    );
    Ok(())
}
