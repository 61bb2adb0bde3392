//! A mission: a reference trajectory, a duration, and (for simulation) the perturbations (17).

use std::path::Path;
use std::sync::Arc;

use serde::Deserialize;

use crate::plan::check::{FlightLimits, PlanReport};
use crate::plan::{Plan, PlanError, PlanLimits, WaypointSpec};
use crate::trajectory::Reference;
use crate::waveform::Signal;

/// Names accepted by [`Scenario::builtin`].
pub const BUILTIN_NAMES: [&str; 3] = ["paper-15", "paper-18", "hover"];

/// Perturbations in the units of model (4): δx, δy, δz [m/s²] and δψ, δθ, δφ [rad/s²].
///
/// They are subtracted in (4) (`z̈ = ũ − δz`), so a positive δz pushes the vehicle up (−z).
/// Every channel is zero unless the scenario sets it.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Perturbation {
    /// δx [m/s²].
    #[serde(default)]
    pub x: Signal,
    /// δy [m/s²].
    #[serde(default)]
    pub y: Signal,
    /// δz [m/s²].
    #[serde(default)]
    pub z: Signal,
    /// δψ [rad/s²].
    #[serde(default)]
    pub psi: Signal,
    /// δθ [rad/s²].
    #[serde(default)]
    pub theta: Signal,
    /// δφ [rad/s²].
    #[serde(default)]
    pub phi: Signal,
}

/// Wind velocity over mission time, NED [m/s], for the simulated plant's drag (the drag
/// coefficients are the realism profile's `plant.drag_n_s_m`; without drag the wind does nothing).
/// Every axis is zero unless the scenario sets it; any signal type works (only values are used).
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Wind {
    /// North [m/s].
    #[serde(default)]
    pub x: Signal,
    /// East [m/s].
    #[serde(default)]
    pub y: Signal,
    /// Down [m/s].
    #[serde(default)]
    pub z: Signal,
}

/// Index of each channel in the array returned by [`Perturbation::at`].
pub mod channel {
    /// δx [m/s²].
    pub const X: usize = 0;
    /// δy [m/s²].
    pub const Y: usize = 1;
    /// δz [m/s²].
    pub const Z: usize = 2;
    /// δψ [rad/s²].
    pub const PSI: usize = 3;
    /// δθ [rad/s²].
    pub const THETA: usize = 4;
    /// δφ [rad/s²].
    pub const PHI: usize = 5;
}

impl Perturbation {
    /// Values at `t` \[s\], ordered `[δx, δy, δz, δψ, δθ, δφ]` (see [`channel`]).
    pub fn at(&self, t: f64) -> [f64; 6] {
        [
            self.x.value(t),
            self.y.value(t),
            self.z.value(t),
            self.psi.value(t),
            self.theta.value(t),
            self.phi.value(t),
        ]
    }

    /// The perturbations (17): `(a + a/10 · sin(t/(kπ))) · Sf(t, 12, 92, 1.77, 1.77)` with
    /// (a, k) = (0.5, 2) for z, (3, 3) for ψ, (0.25, 2.5) for x, (0.2, 1.5) for y; δθ = δφ = 0.
    pub fn paper17() -> Self {
        let ch = |a: f64, k: f64| {
            Signal::product(vec![
                Signal::sum(vec![
                    Signal::constant(a),
                    Signal::sin_per_pi(a / 10.0, 1.0 / k),
                ]),
                Signal::gate(12.0, 92.0, 1.77, 1.77),
            ])
        };
        Perturbation {
            x: ch(0.25, 2.5),
            y: ch(0.2, 1.5),
            z: ch(0.5, 2.0),
            psi: ch(3.0, 3.0),
            theta: Signal::zero(),
            phi: Signal::zero(),
        }
    }

    fn validate(&self) -> Result<(), String> {
        for (name, s) in [
            ("x", &self.x),
            ("y", &self.y),
            ("z", &self.z),
            ("psi", &self.psi),
            ("theta", &self.theta),
            ("phi", &self.phi),
        ] {
            s.validate()
                .map_err(|e| format!("perturbation.{name}: {e}"))?;
        }
        Ok(())
    }
}

/// A complete mission description.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Human-readable name (used in reports).
    pub name: String,
    /// Mission length \[s\].
    pub duration_s: f64,
    /// Desired trajectory h(t).
    pub reference: Reference,
    /// Simulated perturbations (zero when absent).
    #[serde(default)]
    pub perturbation: Perturbation,
    /// Wind for the simulated plant's drag (zero when absent).
    #[serde(default)]
    pub wind: Wind,
    /// The waypoint plan the reference was made from (`[[waypoint]]` files; `None` otherwise).
    #[serde(skip)]
    pub plan: Option<Arc<Plan>>,
}

/// A scenario file as written: either a `[reference]` of signals, or `[[waypoint]]` entries (with
/// optional `[plan]` limits) that the planner turns into one.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    /// Required with `[reference]`; with waypoints, the last arrival plus `plan.hold_s` by default.
    #[serde(default)]
    duration_s: Option<f64>,
    #[serde(default)]
    reference: Option<Reference>,
    #[serde(default)]
    perturbation: Perturbation,
    #[serde(default)]
    wind: Wind,
    #[serde(default)]
    plan: Option<PlanLimits>,
    #[serde(default)]
    waypoint: Vec<WaypointSpec>,
}

impl ScenarioFile {
    /// The scenario, planning the waypoints if there are any.
    fn build(self) -> Result<Scenario, ScenarioError> {
        let invalid = |message: String| ScenarioError::Invalid {
            origin: None,
            message,
        };
        let (reference, duration_s, plan) = match (self.reference, self.waypoint.is_empty()) {
            (Some(_), false) => {
                return Err(invalid(
                    "a scenario has either a [reference] or [[waypoint]] entries, not both".into(),
                ));
            }
            (Some(r), true) => {
                if self.plan.is_some() {
                    return Err(invalid(
                        "[plan] limits apply to [[waypoint]] entries; this file has none".into(),
                    ));
                }
                let d = self.duration_s.ok_or_else(|| {
                    invalid("duration_s is missing (needed with a [reference])".into())
                })?;
                (r, d, None)
            }
            (None, true) => {
                return Err(invalid(
                    "no trajectory: give a [reference] or at least two [[waypoint]] entries".into(),
                ));
            }
            (None, false) => {
                let plan =
                    Plan::new(self.waypoint, self.plan.unwrap_or_default()).map_err(|error| {
                        ScenarioError::Plan {
                            origin: None,
                            error,
                        }
                    })?;
                // The law's limits hold for any vehicle: refuse here what no vehicle could fly. The
                // thrust range needs the vehicle file ([`Scenario::check_flight`]).
                crate::plan::check::check(&plan, &FlightLimits::law_only()).map_err(|error| {
                    ScenarioError::Plan {
                        origin: None,
                        error,
                    }
                })?;
                let d = match self.duration_s {
                    Some(d) if d < plan.end_time() => {
                        return Err(invalid(format!(
                            "duration_s = {d} ends before the last waypoint is reached at {:.2} s",
                            plan.end_time()
                        )));
                    }
                    Some(d) => d,
                    None => plan.duration_s(),
                };
                (plan.reference(), d, Some(Arc::new(plan)))
            }
        };
        Ok(Scenario {
            name: self.name,
            duration_s,
            reference,
            perturbation: self.perturbation,
            wind: self.wind,
            plan,
        })
    }
}

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Not a built-in name and not a file.
    #[error(
        "unknown scenario '{name}': not a built-in ({}) and no such file",
        BUILTIN_NAMES.join(", ")
    )]
    Unknown {
        /// What the user passed.
        name: String,
    },
    /// The file exists but could not be read.
    #[error("cannot read scenario file '{path}': {source}")]
    Io {
        /// The path.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Syntax or schema error in the TOML text (the message gives line and column).
    #[error("invalid scenario TOML{}: {message}", origin.as_deref().map(|p| format!(" in '{p}'")).unwrap_or_default())]
    Toml {
        /// File the text came from, if any.
        origin: Option<String>,
        /// The parser's message, with the position.
        message: String,
    },
    /// The waypoints could not be planned, or the plan is refused (it names the segment and limit).
    #[error("scenario{}: {error}", origin.as_deref().map(|p| format!(" '{p}'")).unwrap_or_default())]
    Plan {
        /// File the text came from, if any.
        origin: Option<String>,
        /// What is wrong.
        error: PlanError,
    },
    /// Well-formed but meaningless (non-finite parameter, non-positive duration...).
    #[error("invalid scenario{}: {message}", origin.as_deref().map(|p| format!(" '{p}'")).unwrap_or_default())]
    Invalid {
        /// File the text came from, if any.
        origin: Option<String>,
        /// What is wrong.
        message: String,
    },
}

impl ScenarioError {
    /// The waypoints could not be planned or the plan was refused: a configuration error (exit 2).
    pub fn is_plan(&self) -> bool {
        matches!(self, ScenarioError::Plan { .. })
    }

    fn with_origin(self, origin: Option<&str>) -> Self {
        let o = origin.map(str::to_string);
        match self {
            ScenarioError::Plan { error, .. } => ScenarioError::Plan { origin: o, error },
            ScenarioError::Invalid { message, .. } => ScenarioError::Invalid { origin: o, message },
            other => other,
        }
    }
}

impl Scenario {
    /// One of [`BUILTIN_NAMES`]: "paper-15" (trajectory (15), no perturbation, 100 s),
    /// "paper-18" (trajectory (18) under perturbations (17), 100 s), "hover" (0.5 m for 30 s).
    pub fn builtin(name: &str) -> Option<Scenario> {
        let (reference, perturbation, duration_s) = match name {
            "paper-15" => (Reference::paper15(), Perturbation::default(), 100.0),
            "paper-18" => (Reference::paper18(), Perturbation::paper17(), 100.0),
            "hover" => (Reference::hover(0.5), Perturbation::default(), 30.0),
            _ => return None,
        };
        Some(Scenario {
            name: name.to_string(),
            duration_s,
            reference,
            perturbation,
            wind: Wind::default(),
            plan: None,
        })
    }

    /// Parses a scenario from TOML text (see `ground/scenarios/*.toml`).
    pub fn from_toml_str(text: &str) -> Result<Scenario, ScenarioError> {
        Self::parse(text, None)
    }

    fn parse(text: &str, origin: Option<&str>) -> Result<Scenario, ScenarioError> {
        let file: ScenarioFile = toml::from_str(text).map_err(|e| ScenarioError::Toml {
            origin: origin.map(str::to_string),
            message: e.to_string(),
        })?;
        let s = file.build().map_err(|e| e.with_origin(origin))?;
        s.validate().map_err(|message| ScenarioError::Invalid {
            origin: origin.map(str::to_string),
            message,
        })?;
        Ok(s)
    }

    /// For a waypoint scenario, the full feasibility check of its plan against the law's limits and
    /// the vehicle (`limits`), with the report (peaks, PWM headroom); `None` for other scenarios.
    /// Call it wherever the vehicle is known, before flying.
    pub fn check_flight(&self, limits: &FlightLimits) -> Result<Option<PlanReport>, ScenarioError> {
        match &self.plan {
            None => Ok(None),
            Some(p) => crate::plan::check::check(p, limits)
                .map(Some)
                .map_err(|error| ScenarioError::Plan {
                    origin: Some(self.name.clone()),
                    error,
                }),
        }
    }

    /// A built-in name, else a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        if let Some(s) = Self::builtin(name_or_path) {
            return Ok(s);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(ScenarioError::Unknown {
                name: name_or_path.to_string(),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: name_or_path.to_string(),
            source,
        })?;
        Self::parse(&text, Some(name_or_path))
    }

    fn validate(&self) -> Result<(), String> {
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return Err(format!(
                "duration_s = {} must be a positive number of seconds",
                self.duration_s
            ));
        }
        self.reference.validate()?;
        let r = &self.reference;
        for (name, s) in [("x", &r.x), ("y", &r.y), ("z", &r.z), ("psi", &r.psi)] {
            if !s.is_c4() {
                return Err(format!(
                    "reference.{name}: law (9) needs a C⁴ reference; a sharp step, a ramp or a \
                     table is for perturbations and wind (use a step with rise_s > 0)"
                ));
            }
        }
        self.perturbation.validate()?;
        for (name, s) in [
            ("x", &self.wind.x),
            ("y", &self.wind.y),
            ("z", &self.wind.z),
        ] {
            s.validate().map_err(|e| format!("wind.{name}: {e}"))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario_file(name: &str) -> String {
        format!("{}/scenarios/{name}", env!("CARGO_MANIFEST_DIR"))
    }

    /// Compares two scenarios numerically (values and all derivatives) on a dense time grid.
    fn assert_same_numbers(a: &Scenario, b: &Scenario) {
        assert_eq!(a.duration_s, b.duration_s);
        let n = 2000;
        for i in 0..=n {
            let t = a.duration_s * i as f64 / n as f64;
            let (ra, rb) = (a.reference.sample(t), b.reference.sample(t));
            for (da, db) in [(ra.x, rb.x), (ra.y, rb.y), (ra.z, rb.z), (ra.psi, rb.psi)] {
                for k in 0..5 {
                    assert!(
                        (da[k] - db[k]).abs() <= 1e-12 * (1.0 + da[k].abs()),
                        "t={t} k={k}"
                    );
                }
            }
            let (pa, pb) = (a.perturbation.at(t), b.perturbation.at(t));
            for c in 0..6 {
                assert!((pa[c] - pb[c]).abs() <= 1e-12, "t={t} channel {c}");
            }
        }
    }

    #[test]
    fn toml_files_equal_builtins() {
        for name in ["paper-15", "paper-18"] {
            let file = Scenario::load(&scenario_file(&format!("{name}.toml")))
                .expect("shipped file loads");
            let builtin = Scenario::builtin(name).expect("builtin exists");
            assert_eq!(file.name, name);
            assert_same_numbers(&file, &builtin);
        }
    }

    #[test]
    fn shipped_example_loads() {
        let s = Scenario::load(&scenario_file("figure-eight-wind.toml")).expect("example loads");
        assert!(s.duration_s > 0.0);
        // The example has a steady wind in x once the gate is open.
        assert!(s.perturbation.at(40.0)[channel::X] > 0.0);
    }

    #[test]
    fn paper17_values() {
        let p = Perturbation::paper17();
        let t = 50.0;
        let gate = ((t - 12.0) * 1.77f64).tanh().mul_add(1.0, 1.0)
            * (1.0 - ((t - 92.0) * 1.77f64).tanh())
            / 4.0;
        let pi = core::f64::consts::PI;
        let v = p.at(t);
        assert!((v[channel::Z] - (0.5 + 0.05 * (t / (2.0 * pi)).sin()) * gate).abs() < 1e-12);
        assert!((v[channel::PSI] - (3.0 + 0.3 * (t / (3.0 * pi)).sin()) * gate).abs() < 1e-12);
        assert!((v[channel::X] - (0.25 + 0.025 * (t / (2.5 * pi)).sin()) * gate).abs() < 1e-12);
        assert!((v[channel::Y] - (0.2 + 0.02 * (t / (1.5 * pi)).sin()) * gate).abs() < 1e-12);
        assert_eq!(v[channel::THETA], 0.0);
        assert!(p.at(0.0)[channel::Z].abs() < 1e-8);
    }

    #[test]
    fn unknown_name_lists_builtins() {
        let e = Scenario::load("paper-16").expect_err("not a builtin");
        let msg = e.to_string();
        for n in BUILTIN_NAMES {
            assert!(msg.contains(n), "{msg}");
        }
    }

    #[test]
    fn bad_toml_says_where() {
        let e = Scenario::from_toml_str(
            "name = \"x\"\nduration_s = 10.0\nreference = { x = { type = \"sin\", amp = } }\n",
        )
        .expect_err("syntax error");
        let msg = e.to_string();
        assert!(msg.contains("line 3"), "{msg}");
        let e = Scenario::from_toml_str("name = \"x\"\nduration_s = -1.0\n[reference]\n")
            .expect_err("negative duration");
        assert!(e.to_string().contains("duration_s"), "{e}");
        let e = Scenario::from_toml_str("name = \"x\"\nduration_s = 1.0\n[reference]\nq = 3\n")
            .expect_err("unknown field");
        assert!(e.to_string().contains('q'), "{e}");
    }

    #[test]
    fn hover_builtin() {
        let s = Scenario::builtin("hover").expect("exists");
        assert_eq!(s.perturbation.at(10.0), [0.0; 6]);
        assert!((s.reference.sample(15.0).z[0] + 0.5).abs() < 1e-6);
    }

    #[test]
    fn a_reference_must_be_c4_while_perturbation_and_wind_take_any_signal() {
        let base = "name = \"t\"\nduration_s = 10.0\n[reference.z]\n";
        let smooth = format!("{base}type = \"step\"\nvalue = -1.0\nt0 = 1.0\nrise_s = 2.0\n");
        let s = Scenario::from_toml_str(&smooth).expect("a smooth step is a reference");
        assert_eq!(s.reference.z.value(3.0), -1.0);
        for bad in [
            "type = \"step\"\nvalue = -1.0\nt0 = 1.0\n",
            "type = \"ramp\"\nslope = -0.1\nt0 = 1.0\nt1 = 5.0\n",
            "type = \"table\"\npoints = [[0, 0], [5, -1]]\n",
        ] {
            let e = Scenario::from_toml_str(&format!("{base}{bad}"))
                .expect_err(bad)
                .to_string();
            assert!(e.contains("reference.z") && e.contains("C⁴"), "{e}");
        }
        let text = format!(
            "{smooth}[perturbation.x]\ntype = \"table\"\npoints = [[0, 0], [5, 0.3]]\n\
             [wind.y]\ntype = \"ramp\"\nslope = 0.5\nt0 = 2.0\nt1 = 4.0\n"
        );
        let s = Scenario::from_toml_str(&text).expect("any signal in perturbation and wind");
        assert_eq!(s.perturbation.x.value(2.5), 0.15);
        assert_eq!(s.wind.y.value(10.0), 1.0);
        assert_eq!(s.wind.x.value(10.0), 0.0);
        let e = Scenario::from_toml_str(&format!("{text}[wind.q]\ntype = \"const\"\nvalue = 1\n"))
            .expect_err("unknown wind axis")
            .to_string();
        assert!(e.contains("unknown field") && e.contains('q'), "{e}");
    }
}
