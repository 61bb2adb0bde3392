//! `onboard`: the vehicle-side daemon. Reads setpoints and commands from the serial radio, runs
//! the 1 kHz attitude loop against an IMU and motors (`sim` = sim-link over UDP, `linux` = IIO +
//! sysfs PWM), sends telemetry back. SIGINT/SIGTERM: disarm, stop motors, exit 0.
//!
//! The radio link is authenticated with `--key PATH` (or `[auth] key_file`; the key comes from
//! `ground keygen`); unauthenticated operation needs `--insecure` (or `auth = "off"`).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use common::link_auth::{self, AuthMode, LinkAuth};
use onboard::config::{BackendKind, Config};
use onboard::daemon::{self, RunOptions};

#[derive(Parser, Debug)]
#[command(
    name = "onboard",
    version,
    about = "Quadrotor onboard daemon: serial setpoints in, 1 kHz attitude loop, motors out, telemetry down",
    after_help = "Config keys and defaults: docs/deploy.md (\"Onboard config reference\"). Flags override the file.\n\
                  Authentication: --key PATH (the key file `ground keygen` wrote, mode 0600), or --insecure.\n\
                  Exit codes: 0 after SIGINT/SIGTERM (motors stopped), 2 bad config, device, key file or link budget, 1 runtime failure.\n\
                  Logs: RUST_LOG=debug|info|warn (default info), to stderr."
)]
struct Cli {
    /// TOML config file (every key optional).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Serial device of the radio (overrides serial.device).
    #[arg(long, value_name = "DEV")]
    serial: Option<PathBuf>,
    /// Baud rate, 8N1 (overrides serial.baud).
    #[arg(long, value_name = "N")]
    baud: Option<u32>,
    /// IMU backend (overrides imu.backend).
    #[arg(long, value_enum)]
    imu: Option<BackendKind>,
    /// Motor backend (overrides motors.backend).
    #[arg(long, value_enum)]
    motors: Option<BackendKind>,
    /// sim-link's UDP address for the sim backends (overrides sim.addr).
    #[arg(long, value_name = "ADDR")]
    sim_addr: Option<SocketAddr>,
    /// Telemetry rate in Hz, must divide the loop rate (overrides telemetry.rate_hz).
    #[arg(long, value_name = "N")]
    telemetry_hz: Option<u32>,
    /// Do not ask for SCHED_FIFO or mlockall (same as loop.fifo_priority = 0, loop.lock_memory = false).
    #[arg(long)]
    no_realtime: bool,
    /// Key file of the authenticated link (overrides auth.key_file): only authenticated frames are
    /// accepted, every unauthenticated one is refused and counted.
    #[arg(long, value_name = "PATH")]
    key: Option<PathBuf>,
    /// Run the link unauthenticated (same as auth = "off"): anyone on the channel can command the
    /// vehicle. Logged as a warning at start and every minute.
    #[arg(long)]
    insecure: bool,
    /// Air law: backstepping (the paper's) or pid (the baseline, docs/baseline.md); overrides
    /// `controller`. The ground must run the same one.
    #[arg(long, value_name = "KIND")]
    controller: Option<common::controller_kind::ControllerKind>,
    /// Period of the loop-timing log line, in seconds.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    stats_every: f64,
}

fn build_config(cli: &Cli) -> Result<(Config, AuthMode), String> {
    let mut cfg = match &cli.config {
        Some(path) => Config::load(path).map_err(|e| e.to_string())?,
        None => Config::default(),
    };
    if let Some(d) = &cli.serial {
        cfg.serial.device = d.clone();
    }
    if let Some(b) = cli.baud {
        cfg.serial.baud = b;
    }
    if let Some(k) = cli.imu {
        cfg.imu.backend = k;
    }
    if let Some(k) = cli.motors {
        cfg.motors.backend = k;
    }
    if let Some(a) = cli.sim_addr {
        cfg.sim.addr = a;
    }
    if let Some(hz) = cli.telemetry_hz {
        cfg.telemetry.rate_hz = hz;
    }
    if let Some(c) = cli.controller {
        cfg.controller = c;
    }
    if cli.no_realtime {
        cfg.rt_loop.fifo_priority = 0;
        cfg.rt_loop.lock_memory = false;
    }
    cfg.validate().map_err(|e| e.to_string())?;
    let mode = link_auth::resolve_auth(&cfg.auth, cli.key.as_deref(), cli.insecure, "onboard")?;
    cfg.check_link_budget(matches!(mode, AuthMode::Keyed { .. }))?;
    Ok((cfg, mode))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let (cfg, mode) = match build_config(&cli) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("onboard: error: {e}");
            return ExitCode::from(2);
        }
    };
    if !(cli.stats_every.is_finite() && cli.stats_every > 0.0) {
        eprintln!("onboard: error: --stats-every must be a positive number of seconds");
        return ExitCode::from(2);
    }
    let auth = match &mode {
        AuthMode::Insecure => None,
        AuthMode::Keyed {
            key_file,
            state_file,
        } => match LinkAuth::open(key_file, state_file) {
            Ok(a) => Some(a),
            Err(e) => {
                eprintln!("onboard: error: {e}");
                return ExitCode::from(2);
            }
        },
    };
    let opts = RunOptions {
        stats_every: Duration::from_secs_f64(cli.stats_every),
    };
    match daemon::run(&cfg, opts, auth) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("onboard: error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
