//! `sim-link plan FILE`: plan a waypoint scenario, check it against the vehicle, print the timing and
//! the peaks per leg, and draw it. Exit 2 (from main) when the plan is refused or malformed.

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::{Context, bail};
use ground::gains::GroundGains;
use ground::plan::Plan;
use ground::plan::check::PlanReport;
use ground::plan::preflight::{load_vehicle, preflight};
use ground::scenario::Scenario;

/// Arguments of `sim-link plan`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Waypoint scenario TOML (`[[waypoint]]` entries; docs/planner.md).
    pub file: String,
    /// Vehicle TOML (onboard's `VehicleParams`; default: the paper's vehicle) for the thrust check
    /// and the PWM headroom.
    #[arg(long, value_name = "FILE")]
    pub vehicle: Option<PathBuf>,
    /// Directory for `plan.png` (created if missing).
    #[arg(long, default_value = "out/plan")]
    pub out: PathBuf,
    /// Print only, draw nothing.
    #[arg(long)]
    pub no_figure: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let scenario =
        Scenario::load(&args.file).with_context(|| format!("scenario {:?}", args.file))?;
    let Some(plan) = scenario.plan.clone() else {
        bail!(
            "{:?} has no [[waypoint]] entries: `sim-link plan` plans waypoint scenarios \
             (docs/planner.md)",
            args.file
        );
    };
    let vehicle = load_vehicle(args.vehicle.as_deref())?;
    let gains = GroundGains::paper();
    let report = preflight(&scenario, &gains, &vehicle)
        .with_context(|| format!("scenario {:?}", args.file))?
        .context("a waypoint scenario has a report")?;
    let mut out = std::io::stdout().lock();
    write!(out, "{}", table(&scenario, &plan, &report)).context("cannot write to stdout")?;
    if !args.no_figure {
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("cannot create output directory {}", args.out.display()))?;
        let path = args.out.join("plan.png");
        crate::report::plan_plots::write_plan_figure(
            &path,
            &scenario.name,
            &plan,
            gains.tilt_limit_rad,
        )?;
        writeln!(out, "wrote {}", path.display()).context("cannot write to stdout")?;
    }
    Ok(())
}

/// The printed report: one line per leg, then the totals.
pub fn table(scenario: &Scenario, plan: &Plan, r: &PlanReport) -> String {
    let t = plan.times();
    let l = plan.limits();
    let mut s = format!(
        "plan {}: {} waypoints, {} legs, last waypoint at {:.2} s, mission {:.2} s (then the ground lands)\n",
        scenario.name,
        plan.waypoints().len(),
        plan.segments(),
        plan.end_time(),
        scenario.duration_s
    );
    s += &format!(
        "limits for allocated legs: speed {} m/s, acceleration {} m/s², tilt {}°, yaw rate {}°/s\n",
        l.max_speed_mps, l.max_accel_mps2, l.max_tilt_deg, l.max_yaw_rate_dps
    );
    s += "leg  from→to   t0 [s]   t1 [s]  dur [s]  timing     speed [m/s]  accel [m/s²]  tilt [°]  θd/φd [°]  yaw rate [°/s]\n";
    for (i, leg) in r.legs.iter().enumerate() {
        s += &format!(
            "{i:>3}  {:>2} → {:<2}  {:>7.2}  {:>7.2}  {:>7.2}  {:<9}  {:>11.2}  {:>12.2}  {:>8.1}  {:>9.1}  {:>14.1}\n",
            i,
            i + 1,
            t[i],
            t[i + 1],
            t[i + 1] - t[i],
            if plan.is_fixed(i) {
                "fixed (t)"
            } else {
                "allocated"
            },
            leg.speed.value,
            leg.accel.value,
            leg.tilt.value.to_degrees(),
            leg.angle.value.to_degrees(),
            leg.yaw_rate.value.to_degrees(),
        );
    }
    let o = &r.overall;
    s += &format!(
        "peak speed {:.2} m/s at {:.2} s, acceleration {:.2} m/s² at {:.2} s, tilt {:.1}° at {:.2} s \
         (θd/φd {:.1}°, law limit ±60°)\n",
        o.speed.value,
        o.speed.t,
        o.accel.value,
        o.accel.t,
        o.tilt.value.to_degrees(),
        o.tilt.t,
        o.angle.value.to_degrees()
    );
    if let Some([hover, max]) = r.collective_range_n {
        s += &format!(
            "collective {:.2} N peak at {:.2} s (hover {hover:.2} N, vehicle maximum {max:.2} N); \
             PWM duty {:.1}–{:.1} % with the feed-forward torques, headroom {:.1} %-points{}\n",
            o.collective.value,
            o.collective.t,
            100.0 * o.duty_min().value,
            100.0 * o.duty_max.value,
            r.pwm_headroom_pct(),
            if r.pwm_saturated {
                " (the mixer saturates somewhere: fly slower)"
            } else {
                ""
            }
        );
    }
    s += "feasible: within the law's tilt limit and ũ range and the vehicle's thrust\n";
    s
}
