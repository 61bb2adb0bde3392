//! `sim-link fly`: run one scenario in the lockstep simulator and report its metrics.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use ground::gains::GroundGains;
use ground::scenario::Scenario;

use crate::cli::fault_args::FaultArgs;
use crate::cli::knob_args::KnobArgs;
use crate::lockstep::{self, FlightConfig, FlightResult};
use crate::metrics::{BETA_NAMES, LinkCounts, Metrics};

/// Arguments of `sim-link fly`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Scenario name ("paper-15", "paper-18", "hover") or a path to a scenario TOML file.
    #[arg(long, default_value = "paper-15")]
    pub scenario: String,
    /// Realism profile: ideal, lab, harsh, or a profile TOML file (see --print-profile).
    #[arg(long, default_value = "ideal")]
    pub profile: String,
    /// Seed for every random source (sensor noise, frame loss, bit errors).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory for samples.csv, metrics.json, flight.mcap and the PNG figures (created if missing).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print exactly one JSON object with the metrics on stdout, nothing else.
    #[arg(long)]
    pub json: bool,
    /// Vehicle description (TOML, `onboard::vehicle::VehicleParams`; missing keys keep the paper's
    /// vehicle: m = 0.616 kg, J = diag(3.605, 3.721, 7.031)e-3 kg m², + frame). Flown by the plant and
    /// the onboard software alike (the plant's own: --plant); the profile decides the motor lag,
    /// and a `motor_time_constant_s` in the file that disagrees with it is an error.
    #[arg(long)]
    pub vehicle: Option<PathBuf>,
    /// Scheduled link and IMU outages.
    #[command(flatten)]
    pub faults: FaultArgs,
    /// Profile overrides and the plant's vehicle file.
    #[command(flatten)]
    pub knobs: KnobArgs,
    /// Control law (backstepping or pid) and the PID gains file.
    #[command(flatten)]
    pub controller: crate::cli::controller_args::ControllerArgs,
    /// Print the resolved profile (after every --set) as a profile TOML file and exit.
    #[arg(long)]
    pub print_profile: bool,
}

/// Fails early, before a long flight, if `dir` cannot hold the report (also `sweep`'s check).
pub fn check_writable(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output directory {}", dir.display()))?;
    let probe = dir.join(".sim-link-write-test");
    std::fs::write(&probe, b"")
        .with_context(|| format!("output directory {} is not writable", dir.display()))?;
    std::fs::remove_file(&probe).ok();
    Ok(())
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let knobs = args.knobs.resolve(&args.profile, args.vehicle.as_deref())?;
    if args.print_profile {
        write!(std::io::stdout().lock(), "{}", knobs.profile.to_toml())
            .context("cannot write to stdout")?;
        return Ok(());
    }
    let scenario = Scenario::load(&args.scenario)?;
    // A waypoint plan is checked against the vehicle the software flies before anything is flown.
    ground::plan::preflight::preflight(&scenario, &GroundGains::paper(), &knobs.vehicle)?;
    if let Some(dir) = &args.out {
        check_writable(dir)?;
    }
    let mut cfg = FlightConfig::paper(scenario, knobs.profile, args.seed, args.out.is_some())
        .with_faults(args.faults.plan())
        .with_vehicle(knobs.vehicle);
    cfg = args.controller.apply(cfg)?;
    if let Some(plant) = knobs.plant {
        cfg = cfg.with_plant(plant);
    }
    let result = lockstep::fly_paper(&cfg);
    let mut written = Vec::new();
    if let Some(dir) = &args.out {
        written = crate::report::write_all(dir, &result.samples, &result.metrics)?;
        #[cfg(feature = "foxglove")]
        written.push(crate::report::mcap::write(dir, &cfg, &result)?);
    }
    let mut stdout = std::io::stdout().lock();
    if args.json {
        let json =
            serde_json::to_string(&json_report(&result)).context("cannot serialise metrics")?;
        writeln!(stdout, "{json}").context("cannot write to stdout")?;
    } else {
        write!(stdout, "{}", summary(&result.metrics)).context("cannot write to stdout")?;
        write!(stdout, "{}", link_and_mission(&result)).context("cannot write to stdout")?;
        for path in written {
            writeln!(stdout, "wrote {}", path.display()).context("cannot write to stdout")?;
        }
    }
    Ok(())
}

/// `--json`: the metrics' keys in their order, then `downlink` (vehicle → ground counts; `link`
/// is the uplink) and `mission` (final phase, take-off and end times on the simulation clock [s]).
#[derive(serde::Serialize)]
struct JsonReport<'a> {
    #[serde(flatten)]
    metrics: &'a Metrics,
    downlink: &'a LinkCounts,
    mission: JsonMission,
    /// Every change of the vehicle's (arm, failsafe) state.
    timeline: &'a [crate::lockstep::VehicleStateChange],
}

#[derive(serde::Serialize)]
struct JsonMission {
    phase: &'static str,
    takeoff_at_s: Option<f64>,
    takeoff_wait_s: f64,
    end_s: f64,
    hold_s: f64,
    level_s: f64,
}

fn json_report(r: &FlightResult) -> JsonReport<'_> {
    JsonReport {
        metrics: &r.metrics,
        downlink: &r.downlink,
        mission: JsonMission {
            phase: r.mission.phase.name(),
            takeoff_at_s: r.mission.takeoff_at_s,
            takeoff_wait_s: r.mission.takeoff_wait_s,
            end_s: r.mission.end_s,
            hold_s: r.mission.hold_s,
            level_s: r.mission.level_s,
        },
        timeline: &r.timeline,
    }
}

/// Downlink counts and the mission's course, for the human-readable report.
fn link_and_mission(r: &FlightResult) -> String {
    let l = &r.downlink;
    let mut s = format!(
        "downlink  sent {}  received {}  lost {}  (dropped by channel {}, crc errors {}, bits flipped {})\n",
        l.frames_sent,
        l.frames_received,
        l.frames_lost,
        l.frames_dropped,
        l.crc_errors,
        l.bits_flipped
    );
    let m = &r.mission;
    match m.takeoff_at_s {
        Some(t) => {
            s += &format!(
                "mission  armed at {t:.3} s, waited {:.2} s for lift-off, ended {} at {:.3} s (simulation clock); failsafe hold {:.2} s, level-descend {:.2} s\n",
                m.takeoff_wait_s,
                m.phase.name(),
                m.end_s,
                m.hold_s,
                m.level_s
            )
        }
        None => {
            s += &format!(
                "mission  NEVER STARTED (phase {} at {:.3} s)\n",
                m.phase.name(),
                m.end_s
            )
        }
    }
    s
}

/// The human-readable report.
pub fn summary(m: &Metrics) -> String {
    let mm = |v: f64| v * 1e3;
    let mut s = String::new();
    s += &format!(
        "scenario {}  profile {}  seed {}\n",
        m.scenario, m.profile, m.seed
    );
    s += &format!(
        "flew {:.1} s simulated in {:.3} s wall ({:.0}x real time)\n",
        m.sim_s,
        m.wall_s,
        m.sim_s / m.wall_s.max(1e-9)
    );
    match m.crash {
        Some(c) => s += &format!("CRASHED at t = {:.2} s: {}\n", c.t, c.reason),
        None => s += "no crash\n",
    }
    s += &format!(
        "MAE  x {:.2}  y {:.2}  z {:.2}  xi {:.2} mm   psi {:.2} mrad\n",
        mm(m.mae_m.x),
        mm(m.mae_m.y),
        mm(m.mae_m.z),
        mm(m.mae_xi_m),
        mm(m.mae_psi_rad)
    );
    s += &format!(
        "AME  x {:.2}  y {:.2}  z {:.2}  xi {:.2} mm   psi {:.2} mrad\n",
        mm(m.ame_m.x),
        mm(m.ame_m.y),
        mm(m.ame_m.z),
        mm(m.ame_xi_m),
        mm(m.ame_psi_rad)
    );
    s += &format!(
        "PWM airborne  min {:.1} %  mean {:.1} %  max {:.1} %\n",
        m.pwm_pct.min, m.pwm_pct.mean, m.pwm_pct.max
    );
    s += &format!(
        "max |theta_d| {:.3} rad   max |phi_d| {:.3} rad\n",
        m.max_abs_theta_d_rad, m.max_abs_phi_d_rad
    );
    for (i, (err, scale)) in m
        .beta_error
        .as_array()
        .iter()
        .zip(m.delta_mean_abs.as_array())
        .enumerate()
    {
        if let (Some(e), Some(d)) = (err, scale) {
            s += &format!(
                "beta_{:<5} mean |beta - delta| {:.4}   (mean |delta| {:.4})\n",
                BETA_NAMES[i], e, d
            );
        }
    }
    let l = &m.link;
    s += &format!(
        "uplink  sent {}  received {}  lost {}  (dropped by channel {}, crc errors {}, bits flipped {})\n",
        l.frames_sent,
        l.frames_received,
        l.frames_lost,
        l.frames_dropped,
        l.crc_errors,
        l.bits_flipped
    );
    s
}
