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

use clap::{Parser, Subcommand};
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
                  Logs: RUST_LOG=debug|info|warn (default info), to stderr.",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    /// A bench tool instead of the flight daemon.
    #[command(subcommand)]
    tool: Option<Tool>,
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

/// Bench tools (docs/deploy.md). Each reads the same config file as the daemon.
#[derive(Subcommand, Debug)]
enum Tool {
    /// Print IMU rates, angles and sample timing so axis signs can be checked before arming.
    Sensors {
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// How long to run [s] (Ctrl-C stops earlier).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Period of the printed line [s].
        #[arg(long, default_value_t = 0.5)]
        every: f64,
    },
    /// Spin one motor (or each in turn) at low throttle to check its position and direction.
    MotorTest {
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Motor 1..=4 (mixer numbering); absent: each in turn.
        #[arg(long)]
        motor: Option<usize>,
        /// Throttle, fraction 0..=0.3 of the pulse range.
        #[arg(long, default_value_t = 0.1)]
        throttle: f64,
        /// Seconds per motor (at most 5).
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// Stop pulse held first so the ESCs arm [s].
        #[arg(long, default_value_t = 2.0)]
        esc_arm_s: f64,
        /// Required: the propellers are removed.
        #[arg(long)]
        props_off: bool,
    },
    /// Teach the ESCs the throttle range (full, then zero throttle), interactively on stdin.
    EscCalibrate {
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Required: the propellers are removed.
        #[arg(long)]
        props_off: bool,
    },
    /// Stop pulse and outputs disabled on every motor channel (systemd ExecStopPost=).
    MotorsOff {
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
    },
    /// The motor watchdog process (started by the daemon; stdin is its heartbeat pipe).
    #[command(hide = true)]
    Watchdog {
        #[arg(long)]
        timeout_ms: u64,
        #[arg(long)]
        hold_ms: u64,
        #[arg(long)]
        fifo_priority: Option<i32>,
        /// DUTY_CYCLE_PATH=NS, once per channel.
        #[arg(long)]
        pulse: Vec<String>,
        /// ENABLE_PATH, once per channel.
        #[arg(long)]
        disable: Vec<PathBuf>,
    },
}

fn load_tool_config(path: Option<&PathBuf>) -> Result<Config, String> {
    let cfg = match path {
        Some(p) => Config::load(p).map_err(|e| e.to_string())?,
        None => Config::default(),
    };
    cfg.validate().map_err(|e| e.to_string())?;
    Ok(cfg)
}

fn run_tool(tool: Tool) -> ExitCode {
    use onboard::backend::linux::pwm_fs::RealFs;
    use onboard::bench_tools::{self, BenchError, MotorTest};
    let fs = || -> std::sync::Arc<dyn onboard::backend::linux::pwm_fs::PwmFs> {
        std::sync::Arc::new(RealFs)
    };
    let pwm = |config: Option<&PathBuf>| {
        let cfg = load_tool_config(config)?;
        cfg.pwm_config()
    };
    let bench = |r: Result<(), BenchError>| match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("onboard: {e}");
            ExitCode::from(match e {
                BenchError::Refused(_) | BenchError::Device(_) => 2,
                BenchError::Aborted(_) => 1,
            })
        }
    };
    let usage = |e: String| {
        eprintln!("onboard: error: {e}");
        ExitCode::from(2)
    };
    match tool {
        Tool::Watchdog {
            timeout_ms,
            hold_ms,
            fifo_priority,
            pulse,
            disable,
        } => {
            let pulses: Result<Vec<_>, String> = pulse
                .iter()
                .map(|p| onboard::watchdog::parse_pulse(p))
                .collect();
            let plan = match pulses {
                Ok(pulses) => onboard::backend::StopPlan {
                    pulses,
                    disables: disable,
                },
                Err(e) => return usage(e),
            };
            onboard::watchdog::run_child(&plan, timeout_ms, hold_ms, fifo_priority)
        }
        Tool::MotorsOff { config } => match pwm(config.as_ref()) {
            Ok(p) => bench(bench_tools::motors_off(&p, fs())),
            Err(e) => usage(e),
        },
        Tool::MotorTest {
            config,
            motor,
            throttle,
            seconds,
            esc_arm_s,
            props_off,
        } => {
            let t = MotorTest {
                motor,
                throttle,
                seconds,
                esc_arm_s,
                props_off,
            };
            // The interlock first: no config or device is touched without --props-off.
            if let Err(e) = t.check() {
                return bench(Err(e));
            }
            let p = match pwm(config.as_ref()) {
                Ok(p) => p,
                Err(e) => return usage(e),
            };
            let shutdown = match common::signals::Shutdown::install() {
                Ok(s) => s,
                Err(e) => return usage(format!("cannot install signal handlers: {e}")),
            };
            let stop = || shutdown.requested();
            bench(bench_tools::motor_test(
                &p,
                fs(),
                &t,
                &stop,
                &mut std::io::stdout(),
            ))
        }
        Tool::EscCalibrate { config, props_off } => {
            if !props_off {
                return bench(bench_tools::esc_calibrate(
                    &pwm(None).expect("defaults valid"),
                    fs(),
                    false,
                    &mut std::io::empty(),
                    &mut std::io::stdout(),
                ));
            }
            match pwm(config.as_ref()) {
                Ok(p) => bench(bench_tools::esc_calibrate(
                    &p,
                    fs(),
                    true,
                    &mut std::io::stdin().lock(),
                    &mut std::io::stdout(),
                )),
                Err(e) => usage(e),
            }
        }
        Tool::Sensors {
            config,
            seconds,
            every,
        } => {
            let cfg = match load_tool_config(config.as_ref()) {
                Ok(c) => c,
                Err(e) => return usage(e),
            };
            match onboard::sensors_bench::run(&cfg, seconds, every, &mut std::io::stdout()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => usage(e),
            }
        }
    }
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
    let mut cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    if let Some(tool) = cli.tool.take() {
        return run_tool(tool);
    }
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
