//! `sim-link sweep`: Monte Carlo and grid studies in the lockstep simulator.
//!
//! A study is the Cartesian product of scenarios × profiles × grid axes (grid points), each flown
//! with every seed. A grid axis is one profile key and the values it takes, applied as
//! `KEY=VALUE` strings through [`crate::knobs::resolve`] (the same function as `fly --set`), after
//! the `--set` overrides common to every point. Everything is resolved and validated before the
//! first flight (a typo in a key fails at once, not after an hour), scenarios are loaded once and
//! profiles resolved once per grid point.
//!
//! The flights run in parallel on rayon's pool (all cores unless `--threads`); the results come
//! back in (grid point, seed) order whatever the thread count, and a flight's JSON line holds
//! nothing that depends on the machine (the wall-clock time is left out), so the same command
//! prints the same lines.
//!
//! Output: one JSON line per flight (stdout, or `--out DIR/flights.jsonl`), a Markdown summary
//! table per grid point (median and worst MAE ξ, worst AME ξ, crashes/N; stdout with `--out`,
//! else stderr), with `--out` also `summary.json` and the figures of [`crate::report::sweep_plots`].

use std::io::{IsTerminal as _, Write as _};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, anyhow, bail};
use ground::scenario::Scenario;
use rayon::prelude::*;
use serde::Serialize;

use crate::cli::fault_args::FaultArgs;
use crate::faults::FaultPlan;
use crate::lockstep::{FlightConfig, fly_paper};
use crate::metrics::{LinkCounts, Metrics};
use crate::profile::Profile;

/// Arguments of `sim-link sweep`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Scenario name or TOML file (repeatable: each is a grid axis value).
    #[arg(long = "scenario", default_value = "paper-18")]
    pub scenarios: Vec<String>,
    /// Profile name or TOML file (repeatable).
    #[arg(long = "profile", default_value = "lab")]
    pub profiles: Vec<String>,
    /// Seeds: `N`, `A..=B`, `A..B` (B excluded), or a comma-separated list of those.
    #[arg(long, default_value = "1..=10")]
    pub seeds: String,
    /// A profile override applied to every flight, `KEY=VALUE` (repeatable; see `fly --set`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// A grid axis: a profile key and its values, `KEY=V1,V2,...` (repeatable; the grid is the
    /// product of the axes). Commas inside brackets belong to the value: `motors.thrust=[1,1,0.8,1]`.
    #[arg(long = "grid", value_name = "KEY=V1,V2,...")]
    pub grid: Vec<String>,
    /// Scheduled link and IMU outages, the same for every flight.
    #[command(flatten)]
    pub faults: FaultArgs,
    /// Directory for flights.jsonl, summary.md, summary.json and the figures (created if missing);
    /// without it the JSON lines go to stdout and the table to stderr.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Skip the figures (with `--out`).
    #[arg(long)]
    pub no_figures: bool,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Control law of every flight (backstepping or pid) and the PID gains file.
    #[command(flatten)]
    pub controller: crate::cli::controller_args::ControllerArgs,
}

/// One grid axis: a profile key and the values it takes, in the order given.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GridAxis {
    /// Dotted profile key, e.g. `link.latency_s`.
    pub key: String,
    /// The values, as written (TOML syntax, see [`crate::knobs::apply_set`]).
    pub values: Vec<String>,
}

impl std::str::FromStr for GridAxis {
    type Err = anyhow::Error;

    /// `KEY=V1,V2,...`; commas inside `[...]` or `"..."` do not split.
    fn from_str(s: &str) -> anyhow::Result<Self> {
        let (key, list) = s
            .split_once('=')
            .ok_or_else(|| anyhow!("--grid {s:?}: expected KEY=V1,V2,..."))?;
        let key = key.trim();
        if key.is_empty() {
            bail!("--grid {s:?}: empty key");
        }
        let (mut values, mut cur, mut depth, mut quoted) = (Vec::new(), String::new(), 0i32, false);
        for c in list.chars() {
            match c {
                '"' => quoted = !quoted,
                '[' if !quoted => depth += 1,
                ']' if !quoted => depth -= 1,
                ',' if depth == 0 && !quoted => {
                    values.push(std::mem::take(&mut cur).trim().to_owned());
                    continue;
                }
                _ => {}
            }
            cur.push(c);
        }
        values.push(cur.trim().to_owned());
        if depth != 0 || quoted {
            bail!("--grid {s:?}: unbalanced brackets or quotes");
        }
        if values.iter().any(String::is_empty) {
            bail!("--grid {s:?}: empty value");
        }
        Ok(Self {
            key: key.to_owned(),
            values,
        })
    }
}

/// Parses `--seeds`: `N`, `A..=B`, `A..B`, or a comma-separated list of those, in that order.
pub fn parse_seeds(s: &str) -> anyhow::Result<Vec<u64>> {
    let num = |v: &str| {
        v.trim()
            .parse::<u64>()
            .map_err(|_| anyhow!("--seeds {s:?}: {v:?} is not a seed (a whole number ≥ 0)"))
    };
    let mut seeds = Vec::new();
    for part in s.split(',') {
        if let Some((a, b)) = part.split_once("..=") {
            let (a, b) = (num(a)?, num(b)?);
            if a > b {
                bail!("--seeds {s:?}: empty range {part:?}");
            }
            seeds.extend(a..=b);
        } else if let Some((a, b)) = part.split_once("..") {
            let (a, b) = (num(a)?, num(b)?);
            if a >= b {
                bail!("--seeds {s:?}: empty range {part:?}");
            }
            seeds.extend(a..b);
        } else {
            seeds.push(num(part)?);
        }
    }
    Ok(seeds)
}

/// A study, resolved.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// Every grid point, in order (scenario slowest, then profile, then the axes in the order
    /// given, the last fastest).
    pub points: Vec<GridPoint>,
    /// The grid axes.
    pub axes: Vec<GridAxis>,
    /// The seeds each point is flown with.
    pub seeds: Vec<u64>,
    /// Faults of every flight.
    pub faults: FaultPlan,
    /// Control law of every flight and the PID gains ([`Sweep::with_controller`]).
    pub controller: (
        common::controller_kind::ControllerKind,
        crate::pid_gains::PidGains,
    ),
}

/// One grid point: what a flight needs except the seed.
#[derive(Debug, Clone)]
pub struct GridPoint {
    /// Position in [`Sweep::points`].
    pub index: usize,
    /// The scenario.
    pub scenario: Scenario,
    /// The profile as named on the command line (before overrides).
    pub profile_name: String,
    /// The axis values of this point, `(key, value)` in axis order.
    pub knobs: Vec<(String, String)>,
    /// The resolved profile (base, `--set`s, then this point's knobs).
    pub profile: Profile,
}

impl Sweep {
    /// Resolves every grid point; fails on the first bad profile, key or value.
    pub fn new(
        scenarios: Vec<Scenario>,
        profiles: &[String],
        sets: &[String],
        axes: Vec<GridAxis>,
        seeds: Vec<u64>,
        faults: FaultPlan,
    ) -> anyhow::Result<Self> {
        if seeds.is_empty() || scenarios.is_empty() || profiles.is_empty() {
            bail!("nothing to fly: at least one scenario, profile and seed is needed");
        }
        // Every combination of axis values, the last axis fastest.
        let mut combos: Vec<Vec<(String, String)>> = vec![Vec::new()];
        for axis in &axes {
            combos = combos
                .iter()
                .flat_map(|c| {
                    axis.values.iter().map(move |v| {
                        let mut c = c.clone();
                        c.push((axis.key.clone(), v.clone()));
                        c
                    })
                })
                .collect();
        }
        let mut points = Vec::new();
        for scenario in &scenarios {
            for name in profiles {
                for knobs in &combos {
                    let all: Vec<String> = sets
                        .iter()
                        .cloned()
                        .chain(knobs.iter().map(|(k, v)| format!("{k}={v}")))
                        .collect();
                    let profile = crate::knobs::resolve(name, &all)?;
                    points.push(GridPoint {
                        index: points.len(),
                        scenario: scenario.clone(),
                        profile_name: name.clone(),
                        knobs: knobs.clone(),
                        profile,
                    });
                }
            }
        }
        Ok(Self {
            points,
            axes,
            seeds,
            faults,
            controller: Default::default(),
        })
    }

    /// Every flight with the `kind` controller (the PID one with `pid`'s gains).
    pub fn with_controller(
        mut self,
        kind: common::controller_kind::ControllerKind,
        pid: crate::pid_gains::PidGains,
    ) -> Self {
        self.controller = (kind, pid);
        self
    }

    /// Number of flights.
    pub fn len(&self) -> usize {
        self.points.len() * self.seeds.len()
    }

    /// True if there is nothing to fly.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Flies every (point, seed) on the current rayon pool; `progress(done, total)` is called
    /// after each flight, from the worker that flew it. The results are in (point, seed) order.
    pub fn run(&self, progress: &(dyn Fn(usize, usize) + Sync)) -> Vec<Flight> {
        let total = self.len();
        let done = AtomicUsize::new(0);
        let n_seeds = self.seeds.len();
        (0..total)
            .into_par_iter()
            .map(|i| {
                let point = &self.points[i / n_seeds];
                let seed = self.seeds[i % n_seeds];
                let cfg = FlightConfig::paper(point.scenario.clone(), point.profile, seed, false)
                    .with_faults(self.faults.clone())
                    .with_controller(self.controller.0, self.controller.1);
                let r = fly_paper(&cfg);
                let flight = Flight {
                    point: point.index,
                    seed,
                    line: json_line(point, &r.metrics, &r.downlink, r.mission.phase.name()),
                    mae_xi_m: r.metrics.mae_xi_m,
                    ame_xi_m: r.metrics.ame_xi_m,
                    crashed: r.metrics.crashed,
                    wall_s: r.metrics.wall_s,
                };
                progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                flight
            })
            .collect()
    }
}

/// One flight's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Flight {
    /// Its grid point.
    pub point: usize,
    /// Its seed.
    pub seed: u64,
    /// Its JSON line (no trailing newline; machine-independent: no wall-clock time).
    pub line: String,
    /// MAE ξ [m].
    pub mae_xi_m: f64,
    /// AME ξ [m].
    pub ame_xi_m: f64,
    /// Crashed under the honest definition (see [`crate::metrics`]).
    pub crashed: bool,
    /// Wall-clock time of the flight [s] (not in the line).
    pub wall_s: f64,
}

#[derive(Serialize)]
struct Line<'a> {
    point: usize,
    /// Axis values; numbers as numbers.
    knobs: serde_json::Map<String, serde_json::Value>,
    #[serde(flatten)]
    metrics: &'a Metrics,
    downlink: &'a LinkCounts,
    phase: &'static str,
}

fn knob_value(v: &str) -> serde_json::Value {
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() => serde_json::json!(x),
        _ => serde_json::Value::String(v.to_owned()),
    }
}

fn json_line(p: &GridPoint, m: &Metrics, downlink: &LinkCounts, phase: &'static str) -> String {
    let line = Line {
        point: p.index,
        knobs: p
            .knobs
            .iter()
            .map(|(k, v)| (k.clone(), knob_value(v)))
            .collect(),
        metrics: m,
        downlink,
        phase,
    };
    match serde_json::to_value(&line) {
        Ok(serde_json::Value::Object(mut map)) => {
            map.remove("wall_s");
            serde_json::Value::Object(map).to_string()
        }
        // Serialising plain numbers and strings cannot fail; keep the line anyway.
        _ => String::from("{}"),
    }
}

/// The figures of one grid point over its seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PointSummary {
    /// Grid point index.
    pub point: usize,
    /// Scenario name.
    pub scenario: String,
    /// Profile as named.
    pub profile: String,
    /// Axis values, `(key, value)`.
    pub knobs: Vec<(String, String)>,
    /// Flights.
    pub n: usize,
    /// Median MAE ξ over the seeds [m] (mean of the two middle ones for an even count).
    pub mae_xi_median_m: f64,
    /// Largest MAE ξ [m].
    pub mae_xi_worst_m: f64,
    /// Median AME ξ [m].
    pub ame_xi_median_m: f64,
    /// Largest AME ξ [m].
    pub ame_xi_worst_m: f64,
    /// Flights that crashed.
    pub crashes: usize,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

fn worst(v: &[f64]) -> f64 {
    // A NaN (a non-finite flight) is the worst of all.
    v.iter().copied().fold(f64::NEG_INFINITY, |a, b| {
        if b.is_nan() || a.is_nan() {
            f64::NAN
        } else {
            a.max(b)
        }
    })
}

/// Per-point figures, in point order.
pub fn summarize(sweep: &Sweep, flights: &[Flight]) -> Vec<PointSummary> {
    sweep
        .points
        .iter()
        .map(|p| {
            let mine: Vec<&Flight> = flights.iter().filter(|f| f.point == p.index).collect();
            let mut mae: Vec<f64> = mine.iter().map(|f| f.mae_xi_m).collect();
            let mut ame: Vec<f64> = mine.iter().map(|f| f.ame_xi_m).collect();
            PointSummary {
                point: p.index,
                scenario: p.scenario.name.clone(),
                profile: p.profile_name.clone(),
                knobs: p.knobs.clone(),
                n: mine.len(),
                mae_xi_worst_m: worst(&mae),
                ame_xi_worst_m: worst(&ame),
                mae_xi_median_m: median(&mut mae),
                ame_xi_median_m: median(&mut ame),
                crashes: mine.iter().filter(|f| f.crashed).count(),
            }
        })
        .collect()
}

/// The summary as a Markdown table (lengths in mm).
pub fn table(axes: &[GridAxis], rows: &[PointSummary]) -> String {
    let mut s = String::from("| # | scenario | profile |");
    for a in axes {
        s += &format!(" {} |", a.key);
    }
    s += " N | MAE ξ median [mm] | MAE ξ worst [mm] | AME ξ median [mm] | AME ξ worst [mm] | crashed |\n";
    s += "|---|---|---|";
    for _ in axes {
        s += "---|";
    }
    s += "---|---|---|---|---|---|\n";
    for r in rows {
        s += &format!("| {} | {} | {} |", r.point, r.scenario, r.profile);
        for (_, v) in &r.knobs {
            s += &format!(" {v} |");
        }
        s += &format!(
            " {} | {:.2} | {:.2} | {:.1} | {:.1} | {}/{} |\n",
            r.n,
            r.mae_xi_median_m * 1e3,
            r.mae_xi_worst_m * 1e3,
            r.ame_xi_median_m * 1e3,
            r.ame_xi_worst_m * 1e3,
            r.crashes,
            r.n
        );
    }
    s
}

/// A progress line on stderr: rewritten in place on a terminal, every 10 % otherwise.
fn progress_printer(total: usize, quiet: bool) -> impl Fn(usize, usize) + Sync {
    let tty = std::io::stderr().is_terminal();
    let start = Instant::now();
    move |done: usize, total_now: usize| {
        debug_assert_eq!(total, total_now);
        if quiet {
            return;
        }
        let step = (total / 10).max(1);
        if !tty && !done.is_multiple_of(step) && done != total {
            return;
        }
        let el = start.elapsed().as_secs_f64();
        let eta = el / done as f64 * (total - done) as f64;
        let bar_len = 30;
        let filled = bar_len * done / total.max(1);
        let bar: String = "#".repeat(filled) + &"-".repeat(bar_len - filled);
        let end = if tty && done != total { "\r" } else { "\n" };
        eprint!("sweep [{bar}] {done}/{total} flights  {el:.1} s  ETA {eta:.0} s{end}");
    }
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let seeds = parse_seeds(&args.seeds)?;
    let axes = args
        .grid
        .iter()
        .map(|g| g.parse::<GridAxis>())
        .collect::<anyhow::Result<Vec<_>>>()?;
    let scenarios = args
        .scenarios
        .iter()
        .map(|s| Scenario::load(s).map_err(anyhow::Error::from))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let sweep = Sweep::new(
        scenarios,
        &args.profiles,
        &args.sets,
        axes,
        seeds,
        args.faults.plan(),
    )?;
    let (kind, pid) = args.controller.resolve()?;
    let sweep = sweep.with_controller(kind, pid);
    if let Some(dir) = &args.out {
        crate::cli::fly::check_writable(dir)?;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()
        .context("cannot start the worker threads")?;
    let wall = Instant::now();
    let progress = progress_printer(sweep.len(), args.quiet);
    let flights = pool.install(|| sweep.run(&progress));
    let wall_s = wall.elapsed().as_secs_f64();
    let rows = summarize(&sweep, &flights);
    let table = table(&sweep.axes, &rows);
    let cpu_s: f64 = flights.iter().map(|f| f.wall_s).sum();
    let timing = format!(
        "{} flights in {wall_s:.2} s wall on {} threads ({:.3} s per flight per thread)\n",
        flights.len(),
        pool.current_num_threads(),
        cpu_s / flights.len().max(1) as f64
    );
    match &args.out {
        None => {
            let mut out = std::io::stdout().lock();
            for f in &flights {
                writeln!(out, "{}", f.line).context("cannot write to stdout")?;
            }
            eprint!("{table}{timing}");
        }
        Some(dir) => {
            let mut jsonl = String::with_capacity(flights.len() * 1500);
            for f in &flights {
                jsonl += &f.line;
                jsonl.push('\n');
            }
            let write = |name: &str, text: &str| -> anyhow::Result<PathBuf> {
                let path = dir.join(name);
                std::fs::write(&path, text)
                    .with_context(|| format!("cannot write {}", path.display()))?;
                Ok(path)
            };
            let mut written = vec![write("flights.jsonl", &jsonl)?];
            written.push(write("summary.md", &table)?);
            let json = serde_json::to_string_pretty(&rows).context("cannot serialise summary")?;
            written.push(write("summary.json", &(json + "\n"))?);
            if !args.no_figures {
                written.extend(crate::report::sweep_plots::write_figures(
                    dir, &sweep, &rows,
                )?);
            }
            let mut out = std::io::stdout().lock();
            write!(out, "{table}{timing}").context("cannot write to stdout")?;
            for p in written {
                writeln!(out, "wrote {}", p.display()).context("cannot write to stdout")?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_forms() {
        assert_eq!(parse_seeds("1..=3").unwrap(), vec![1, 2, 3]);
        assert_eq!(parse_seeds("1..3").unwrap(), vec![1, 2]);
        assert_eq!(parse_seeds("7").unwrap(), vec![7]);
        assert_eq!(parse_seeds("1,4..=5, 9").unwrap(), vec![1, 4, 5, 9]);
        for bad in ["", "a", "3..=1", "2..2", "-1", "1..=x"] {
            assert!(parse_seeds(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn grid_axis_splits_on_top_level_commas_only() {
        let a: GridAxis = "link.latency_s=0, 0.05,0.1".parse().unwrap();
        assert_eq!(a.key, "link.latency_s");
        assert_eq!(a.values, ["0", "0.05", "0.1"]);
        let b: GridAxis = "motors.thrust=[1,1,0.8,1],[1,1,1,1]".parse().unwrap();
        assert_eq!(b.values, ["[1,1,0.8,1]", "[1,1,1,1]"]);
        for bad in ["link.latency_s", "=1,2", "k=1,,2", "k=[1,2", "k="] {
            assert!(bad.parse::<GridAxis>().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn median_and_worst() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(worst(&[1.0, 5.0, 2.0]), 5.0);
        assert!(worst(&[1.0, f64::NAN, 2.0]).is_nan());
    }
}
