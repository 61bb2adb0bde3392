//! Scalar time signals with exact derivatives up to the 4th order.
//!
//! The paper's trajectories (15), (18) and perturbations (17) are built from three blocks: constants,
//! sinusoids and the smooth gate `Sf` (16), combined by sums and products. The control law (9) needs
//! the reference and up to four of its derivatives (h(t) is class C⁴), so every block carries its
//! derivatives in closed form and products use the Leibniz rule. No finite differences anywhere.
//!
//! Evaluation does not allocate: the `Vec`s inside `Sum`/`Product` are built once when the signal is
//! constructed or deserialised.

use serde::Deserialize;

/// The per-block arithmetic is shared with the vehicle's preview evaluator (`common::waveform`), so
/// that both compute the same numbers for the same description.
pub use common::waveform::{Deriv, TANH_SATURATED, deriv_add, deriv_mul, tanh_deriv, tanh_exact};
use common::waveform::{ONE, gate_deriv, gate_value, product_start, sin_deriv, sin_value};

/// A composable scalar signal of time `t` [s since mission start].
///
/// In TOML each node is a table with a `type` key, e.g.
/// `{ type = "sin", amp = 0.5, omega_per_pi = 10.0 }` for `0.5 sin(10 t / π)`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Signal {
    /// A constant `value` (unit of the quantity it describes).
    Const {
        /// The constant value.
        value: f64,
    },
    /// `amp · sin(ω t + phase)` with `ω = omega + omega_per_pi / π`.
    ///
    /// `omega_per_pi` exists because the paper writes frequencies as `5t/π` or `t/(2π)`: writing
    /// `omega_per_pi = 5` (or `0.5`) keeps the file readable and bit-identical to the built-ins.
    Sin {
        /// Amplitude (unit of the quantity it describes).
        amp: f64,
        /// Angular frequency part in [rad/s].
        #[serde(default)]
        omega: f64,
        /// Angular frequency part in [rad/s] multiplied by π: contributes `omega_per_pi / π`.
        #[serde(default)]
        omega_per_pi: f64,
        /// Phase \[rad\].
        #[serde(default)]
        phase: f64,
    },
    /// The smooth gate (16): `Sf(t,t1,t2,p1,p2) = (tanh((t-t1)p1)+1)(1-tanh((t-t2)p2))/4`.
    Gate {
        /// Switch-on time \[s\].
        t1: f64,
        /// Switch-off time \[s\].
        t2: f64,
        /// Switch-on rate [1/s].
        p1: f64,
        /// Switch-off rate [1/s].
        p2: f64,
    },
    /// A smooth step from 0 to 1: `(1 + tanh((t - t0) p)) / 2` (a gate that never closes).
    Rise {
        /// Time of the half-way point \[s\].
        t0: f64,
        /// Rate [1/s].
        p: f64,
    },
    /// A step of height `value` at `t0`: 0 before, `value` after. With `rise_s` = 0 (the default)
    /// the step is sharp (discontinuous: perturbations and wind only); with `rise_s` > 0 it goes
    /// from 0 at `t0` to `value` at `t0 + rise_s` along the 9th-degree smoothstep
    /// `126x⁵ − 420x⁶ + 540x⁷ − 315x⁸ + 70x⁹` (x = (t − t0)/rise_s), whose first four derivatives
    /// vanish at both ends: C⁴, usable in a reference.
    Step {
        /// Height of the step (unit of the quantity it describes).
        value: f64,
        /// Start of the step \[s\].
        t0: f64,
        /// Duration of the smooth transition \[s\] (0: a sharp step).
        #[serde(default)]
        rise_s: f64,
    },
    /// A ramp: 0 before `t0`, `slope · (t − t0)` from `t0`, held at `slope · (t1 − t0)` after `t1`
    /// if given. Kinks at `t0` and `t1` (C⁰): perturbations and wind only.
    Ramp {
        /// Slope (unit of the quantity per second).
        slope: f64,
        /// Start \[s\].
        t0: f64,
        /// End \[s\] (none: the ramp goes on).
        #[serde(default)]
        t1: Option<f64>,
    },
    /// Linear interpolation between `(time [s], value)` points in increasing time, held constant
    /// before the first and after the last. C⁰: perturbations and wind only.
    Table {
        /// The points, `[[t, value], ...]`, times strictly increasing.
        points: Vec<[f64; 2]>,
    },
    /// Sum of the terms (an empty sum is 0).
    Sum {
        /// The terms.
        terms: Vec<Signal>,
    },
    /// Product of the factors (an empty product is 1).
    Product {
        /// The factors.
        factors: Vec<Signal>,
    },
    /// A minimum-snap piecewise polynomial made by the planner from `[[waypoint]]` entries
    /// (`crate::plan`); C⁴, its end values held outside its knots. Not written in TOML directly.
    #[serde(skip)]
    Poly(std::sync::Arc<crate::plan::poly::PiecewisePoly>),
}

impl Default for Signal {
    fn default() -> Self {
        Signal::zero()
    }
}

impl Signal {
    /// The zero signal.
    pub fn zero() -> Self {
        Signal::Const { value: 0.0 }
    }

    /// A constant.
    pub fn constant(value: f64) -> Self {
        Signal::Const { value }
    }

    /// `amp · sin(t · omega_per_pi / π)`: the paper's `sin(k t / π)` with `k = omega_per_pi`.
    pub fn sin_per_pi(amp: f64, omega_per_pi: f64) -> Self {
        Signal::Sin {
            amp,
            omega: 0.0,
            omega_per_pi,
            phase: 0.0,
        }
    }

    /// The paper's gate `Sf(t, t1, t2, p1, p2)` (16).
    pub fn gate(t1: f64, t2: f64, p1: f64, p2: f64) -> Self {
        Signal::Gate { t1, t2, p1, p2 }
    }

    /// Sum of two or more signals.
    pub fn sum(terms: Vec<Signal>) -> Self {
        Signal::Sum { terms }
    }

    /// Product of two or more signals.
    pub fn product(factors: Vec<Signal>) -> Self {
        Signal::Product { factors }
    }

    /// [`Self::eval`] of a block, inlined into the sum or product that holds it (no call per
    /// leaf); a sum or product is a call of [`Self::eval`].
    #[inline(always)]
    fn eval_part(&self, t: f64) -> Deriv {
        match self {
            Signal::Const { value } => [*value, 0.0, 0.0, 0.0, 0.0],
            Signal::Sin {
                amp,
                omega,
                omega_per_pi,
                phase,
            } => sin_deriv(*amp, sin_omega(*omega, *omega_per_pi), *phase, t),
            Signal::Gate { t1, t2, p1, p2 } => gate_deriv(t, *t1, *t2, *p1, *p2),
            Signal::Rise { t0, p } => {
                let mut r = tanh_deriv(t, *t0, *p);
                r[0] += 1.0;
                for v in r.iter_mut() {
                    *v *= 0.5;
                }
                r
            }
            Signal::Step { value, t0, rise_s } => step_deriv(t, *value, *t0, *rise_s),
            Signal::Ramp { slope, t0, t1 } => {
                let end = t1.unwrap_or(f64::INFINITY);
                if t <= *t0 {
                    [0.0; 5]
                } else if t < end {
                    [slope * (t - t0), *slope, 0.0, 0.0, 0.0]
                } else {
                    [slope * (end - t0), 0.0, 0.0, 0.0, 0.0]
                }
            }
            Signal::Table { points } => table_deriv(points, t),
            Signal::Poly(p) => p.eval(t),
            Signal::Sum { .. } | Signal::Product { .. } => self.eval(t),
        }
    }

    /// Value and derivatives 0..=4 at time `t` \[s\].
    pub fn eval(&self, t: f64) -> Deriv {
        match self {
            Signal::Sum { terms } => terms
                .iter()
                .fold([0.0; 5], |acc, s| deriv_add(&acc, &s.eval_part(t))),
            Signal::Product { factors } => {
                let mut rest = factors.iter();
                let Some(first) = rest.next() else {
                    return ONE;
                };
                let acc = product_start(first.eval_part(t));
                rest.fold(acc, |acc, s| deriv_mul(&acc, &s.eval_part(t)))
            }
            _ => self.eval_part(t),
        }
    }

    /// Value only at time `t` \[s\]: exactly `self.eval(t)[0]`, bit for bit, without the
    /// derivatives. Entry 0 of a sum, a product and the gate (16) depends on the entries 0 of
    /// their parts alone, so this repeats those operations on them in the same order.
    pub fn value(&self, t: f64) -> f64 {
        match self {
            Signal::Const { value } => *value,
            Signal::Sin {
                amp,
                omega,
                omega_per_pi,
                phase,
            } => sin_value(*amp, sin_omega(*omega, *omega_per_pi), *phase, t),
            Signal::Gate { t1, t2, p1, p2 } => gate_value(t, *t1, *t2, *p1, *p2),
            Signal::Rise { t0, p } => (tanh_exact(p * (t - t0)) + 1.0) * 0.5,
            Signal::Step { .. } | Signal::Ramp { .. } | Signal::Table { .. } | Signal::Poly(_) => {
                self.eval(t)[0]
            }
            Signal::Sum { terms } => terms.iter().fold(0.0, |acc, s| acc + s.value(t)),
            Signal::Product { factors } => {
                factors.iter().fold(1.0, |acc, s| 0.0 + acc * s.value(t))
            }
        }
    }

    /// True if the signal is C⁴ everywhere, as a reference must be (law (9) uses h⁽⁴⁾): every
    /// block except a sharp `step`, a `ramp` and a `table`.
    pub fn is_c4(&self) -> bool {
        match self {
            Signal::Const { .. }
            | Signal::Sin { .. }
            | Signal::Gate { .. }
            | Signal::Rise { .. }
            | Signal::Poly(_) => true,
            Signal::Step { rise_s, .. } => *rise_s > 0.0,
            Signal::Ramp { .. } | Signal::Table { .. } => false,
            Signal::Sum { terms: list } | Signal::Product { factors: list } => {
                list.iter().all(Signal::is_c4)
            }
        }
    }

    /// Checks that every parameter is finite; returns a description of the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} = {v} is not a finite number"))
            }
        };
        match self {
            Signal::Const { value } => finite("const.value", *value),
            Signal::Sin {
                amp,
                omega,
                omega_per_pi,
                phase,
            } => {
                finite("sin.amp", *amp)?;
                finite("sin.omega", *omega)?;
                finite("sin.omega_per_pi", *omega_per_pi)?;
                finite("sin.phase", *phase)
            }
            Signal::Gate { t1, t2, p1, p2 } => {
                finite("gate.t1", *t1)?;
                finite("gate.t2", *t2)?;
                finite("gate.p1", *p1)?;
                finite("gate.p2", *p2)
            }
            Signal::Rise { t0, p } => {
                finite("rise.t0", *t0)?;
                finite("rise.p", *p)
            }
            Signal::Step { value, t0, rise_s } => {
                finite("step.value", *value)?;
                finite("step.t0", *t0)?;
                finite("step.rise_s", *rise_s)?;
                if *rise_s < 0.0 {
                    return Err(format!("step.rise_s = {rise_s} must be ≥ 0"));
                }
                Ok(())
            }
            Signal::Ramp { slope, t0, t1 } => {
                finite("ramp.slope", *slope)?;
                finite("ramp.t0", *t0)?;
                if let Some(t1) = t1 {
                    finite("ramp.t1", *t1)?;
                    if t1 < t0 {
                        return Err(format!("ramp.t1 = {t1} must be ≥ ramp.t0 = {t0}"));
                    }
                }
                Ok(())
            }
            Signal::Table { points } => {
                if points.is_empty() {
                    return Err("table.points is empty".into());
                }
                for (i, [t, v]) in points.iter().enumerate() {
                    finite(&format!("table.points[{i}] time"), *t)?;
                    finite(&format!("table.points[{i}] value"), *v)?;
                }
                if let Some(i) = points.windows(2).position(|w| w[1][0] <= w[0][0]) {
                    return Err(format!(
                        "table.points: times must increase strictly (point {} at {} s after {} s)",
                        i + 1,
                        points[i + 1][0],
                        points[i][0]
                    ));
                }
                Ok(())
            }
            Signal::Poly(p) => p.validate(),
            Signal::Sum { terms: list } | Signal::Product { factors: list } => {
                list.iter().try_for_each(Signal::validate)
            }
        }
    }
}

/// The angular frequency [rad/s] of a [`Signal::Sin`]: `omega + omega_per_pi / π`.
#[inline]
pub fn sin_omega(omega: f64, omega_per_pi: f64) -> f64 {
    omega + omega_per_pi / core::f64::consts::PI
}

/// Coefficients of the 9th-degree smoothstep `Σ c_k x^k`, k = 5..=9 (derivatives 1..=4 zero at
/// x = 0 and x = 1, value 0 and 1).
const SMOOTHSTEP9: [(i32, f64); 5] = [(5, 126.0), (6, -420.0), (7, 540.0), (8, -315.0), (9, 70.0)];

/// [`Signal::Step`]: value and derivatives 0..=4 at `t`.
pub fn step_deriv(t: f64, value: f64, t0: f64, rise_s: f64) -> Deriv {
    if t < t0 {
        return [0.0; 5];
    }
    if rise_s <= 0.0 || t >= t0 + rise_s {
        return [value, 0.0, 0.0, 0.0, 0.0];
    }
    let x = (t - t0) / rise_s;
    let mut out = [0.0; 5];
    for (n, o) in out.iter_mut().enumerate() {
        // d^n/dt^n of c x^k = c k!/(k−n)! x^(k−n) / rise_s^n.
        let mut sum = 0.0;
        for (k, c) in SMOOTHSTEP9 {
            let falling: f64 = (0..n as i32).map(|j| f64::from(k - j)).product();
            sum += c * falling * x.powi(k - n as i32);
        }
        *o = value * sum / rise_s.powi(n as i32);
    }
    out
}

/// [`Signal::Table`]: the interpolated value and its slope (higher derivatives 0) at `t`.
pub fn table_deriv(points: &[[f64; 2]], t: f64) -> Deriv {
    let (Some(first), Some(last)) = (points.first(), points.last()) else {
        return [0.0; 5];
    };
    if t <= first[0] {
        return [first[1], 0.0, 0.0, 0.0, 0.0];
    }
    if t >= last[0] {
        return [last[1], 0.0, 0.0, 0.0, 0.0];
    }
    // The first point after t (points are few; a binary search keeps long tables cheap).
    let i = points.partition_point(|p| p[0] <= t);
    let ([ta, va], [tb, vb]) = (points[i - 1], points[i]);
    let slope = (vb - va) / (tb - ta);
    [va + slope * (t - ta), slope, 0.0, 0.0, 0.0]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central finite difference of derivative `k` of `s`, compared with derivative `k+1`.
    fn check_fd(s: &Signal, t: f64, tol: f64) {
        let h = 1e-4;
        let a = s.eval(t + h);
        let b = s.eval(t - h);
        let m = s.eval(t);
        for k in 0..4 {
            let fd = (a[k] - b[k]) / (2.0 * h);
            let scale = 1.0 + m[k + 1].abs();
            assert!(
                (fd - m[k + 1]).abs() < tol * scale,
                "{s:?} at t={t}: derivative {} analytic {} vs finite difference {fd}",
                k + 1,
                m[k + 1]
            );
        }
    }

    #[test]
    fn smooth_step_is_c4_with_exact_derivatives_and_sharp_ramp_table_are_not() {
        let s = Signal::Step {
            value: 0.5,
            t0: 2.0,
            rise_s: 1.5,
        };
        for &t in &[2.1, 2.4, 2.75, 3.0, 3.4] {
            check_fd(&s, t, 1e-5);
        }
        assert_eq!(s.eval(1.9), [0.0; 5]);
        assert_eq!(s.eval(3.5), [0.5, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(s.value(2.75), 0.25, "half-way by symmetry");
        // Continuity of derivatives 1..=4 at both ends (they vanish there).
        for t in [2.0 + 1e-9, 3.5 - 1e-9] {
            let d = s.eval(t);
            assert!(d[1..].iter().all(|v| v.abs() < 1e-6), "{t}: {d:?}");
        }
        assert!(s.is_c4());
        let sharp = Signal::Step {
            value: 2.0,
            t0: 1.0,
            rise_s: 0.0,
        };
        assert_eq!((sharp.value(0.999), sharp.value(1.0)), (0.0, 2.0));
        assert!(!sharp.is_c4());
        let ramp = Signal::Ramp {
            slope: 0.5,
            t0: 1.0,
            t1: Some(3.0),
        };
        assert_eq!(
            [ramp.value(0.0), ramp.value(2.0), ramp.value(5.0)],
            [0.0, 0.5, 1.0]
        );
        assert_eq!(ramp.eval(2.0)[1], 0.5);
        assert!(!ramp.is_c4());
        let table = Signal::Table {
            points: vec![[0.0, 1.0], [2.0, 3.0], [4.0, -1.0]],
        };
        assert_eq!(
            [
                table.value(-1.0),
                table.value(1.0),
                table.value(3.0),
                table.value(9.0)
            ],
            [1.0, 2.0, 1.0, -1.0]
        );
        assert_eq!(table.eval(3.0)[1], -2.0);
        assert!(!table.is_c4());
        assert!(!Signal::sum(vec![Signal::constant(1.0), table.clone()]).is_c4());
        let bad = Signal::Table {
            points: vec![[0.0, 1.0], [0.0, 2.0]],
        };
        assert!(bad.validate().unwrap_err().contains("increase"));
        assert!(Signal::Table { points: vec![] }.validate().is_err());
        let parsed: Signal =
            toml::from_str("type = \"table\"\npoints = [[0, 0], [1, 2]]\n").expect("table");
        assert_eq!(parsed.value(0.5), 1.0);
        let parsed: Signal = toml::from_str("type = \"ramp\"\nslope = 1\nt0 = 0\n").expect("ramp");
        assert_eq!(parsed.value(7.0), 7.0);
        assert!(
            toml::from_str::<Signal>("type = \"step\"\nvalue = 1\nt0 = 0\nrise = 1\n").is_err()
        );
    }

    #[test]
    fn sin_derivatives_match_finite_differences() {
        let s = Signal::Sin {
            amp: 0.7,
            omega: 1.3,
            omega_per_pi: 5.0,
            phase: 0.4,
        };
        for &t in &[0.0, 1.1, 17.3, 55.0] {
            check_fd(&s, t, 1e-6);
        }
    }

    #[test]
    fn tanh_closed_form_matches_finite_differences() {
        // Check tanh_deriv directly on the steep part where the polynomials in T matter.
        for &t in &[19.0, 20.0, 20.7, 23.0] {
            let d = tanh_deriv(t, 20.0, 0.9);
            let h = 1e-4;
            let a = tanh_deriv(t + h, 20.0, 0.9);
            let b = tanh_deriv(t - h, 20.0, 0.9);
            for k in 0..4 {
                let fd = (a[k] - b[k]) / (2.0 * h);
                assert!(
                    (fd - d[k + 1]).abs() < 1e-6,
                    "k={k} t={t}: {fd} vs {}",
                    d[k + 1]
                );
            }
        }
    }

    #[test]
    fn gate_matches_definition_and_finite_differences() {
        let g = Signal::gate(5.0, 95.0, 0.95, 0.95);
        for &t in &[0.0f64, 4.0, 5.0, 6.3, 50.0, 94.0, 95.5, 100.0] {
            let direct =
                ((0.95 * (t - 5.0)).tanh() + 1.0) * (1.0 - (0.95 * (t - 95.0)).tanh()) / 4.0;
            assert!((g.value(t) - direct).abs() < 1e-15);
            check_fd(&g, t, 1e-6);
        }
        // Open in the middle, closed at the ends.
        assert!((g.value(50.0) - 1.0).abs() < 1e-12);
        assert!(g.value(0.0) < 0.01);
        assert!(g.value(100.0) < 0.01);
    }

    #[test]
    fn products_and_sums_follow_leibniz() {
        // x_bt S_f from trajectory (15): a product of a sum and a gate.
        let s = Signal::product(vec![
            Signal::sum(vec![Signal::constant(-0.5), Signal::sin_per_pi(-0.5, 5.0)]),
            Signal::gate(20.0, 88.0, 0.3, 0.3),
        ]);
        for &t in &[18.0, 20.0, 21.7, 60.0, 88.2] {
            check_fd(&s, t, 1e-5);
        }
        // Product of two sines against the trig identity sin a sin b = (cos(a-b) - cos(a+b))/2.
        let p = Signal::product(vec![
            Signal::sin_per_pi(1.0, 3.0),
            Signal::sin_per_pi(1.0, 2.0),
        ]);
        let t = 1.234;
        let pi = core::f64::consts::PI;
        let w1 = 3.0 / pi;
        let w2 = 2.0 / pi;
        // 4th derivative: ((w1-w2)^4 cos((w1-w2)t) - (w1+w2)^4 cos((w1+w2)t))/2
        let want = ((w1 - w2).powi(4) * ((w1 - w2) * t).cos()
            - (w1 + w2).powi(4) * ((w1 + w2) * t).cos())
            / 2.0;
        assert!((p.eval(t)[4] - want).abs() < 1e-12);
    }

    #[test]
    fn rise_goes_from_zero_to_one() {
        let r = Signal::Rise { t0: 3.0, p: 2.0 };
        assert!(r.value(-10.0) < 1e-9);
        assert!((r.value(3.0) - 0.5).abs() < 1e-15);
        assert!((r.value(20.0) - 1.0).abs() < 1e-9);
        check_fd(&r, 3.2, 1e-6);
    }

    #[test]
    fn deserialises_from_toml() {
        #[derive(Deserialize)]
        struct W {
            s: Signal,
        }
        let w: W = toml::from_str(
            r#"s = { type = "product", factors = [
                { type = "sin", amp = 0.5, omega_per_pi = 10.0 },
                { type = "gate", t1 = 21.25, t2 = 87.5, p1 = 0.6, p2 = 0.6 },
            ] }"#,
        )
        .expect("valid signal TOML");
        let want = Signal::product(vec![
            Signal::sin_per_pi(0.5, 10.0),
            Signal::gate(21.25, 87.5, 0.6, 0.6),
        ]);
        assert_eq!(w.s, want);
        let bad: Result<W, _> = toml::from_str(r#"s = { type = "cosine", amp = 1.0 }"#);
        assert!(bad.is_err());
    }

    /// The signals of the built-in scenarios and one of every other block, nested.
    fn zoo() -> Vec<Signal> {
        let r18 = crate::trajectory::Reference::paper18();
        let r15 = crate::trajectory::Reference::paper15();
        let p17 = crate::scenario::Perturbation::paper17();
        let mut v = vec![
            r18.x, r18.y, r18.z, r18.psi, r15.x, r15.y, r15.z, p17.x, p17.y, p17.z, p17.psi,
        ];
        v.push(Signal::product(vec![
            Signal::Rise { t0: 3.0, p: 2.0 },
            Signal::sum(vec![
                Signal::Step {
                    value: -0.5,
                    t0: 2.0,
                    rise_s: 1.5,
                },
                Signal::Ramp {
                    slope: 0.5,
                    t0: 1.0,
                    t1: Some(3.0),
                },
                Signal::Table {
                    points: vec![[0.0, 1.0], [2.0, 3.0], [4.0, -1.0]],
                },
                Signal::Sin {
                    amp: 0.7,
                    omega: 1.3,
                    omega_per_pi: 5.0,
                    phase: 0.4,
                },
            ]),
            Signal::gate(5.0, 95.0, -0.95, 30.0),
            Signal::product(vec![]),
            Signal::constant(-0.0),
        ]));
        v.push(Signal::product(vec![
            Signal::constant(0.0),
            Signal::constant(-1.0),
        ]));
        v.push(Signal::product(vec![
            Signal::constant(f64::MAX),
            Signal::sin_per_pi(1e300, 5.0),
        ]));
        // A first factor that overflows: the product takes the plain multiply (0 · ∞ = NaN).
        let inf = Signal::product(vec![Signal::constant(f64::MAX), Signal::constant(10.0)]);
        v.push(Signal::product(vec![inf, Signal::constant(2.0)]));
        v
    }

    /// The times of a 100 s flight at 1 kHz and some beyond.
    fn times() -> impl Iterator<Item = f64> {
        (-2000..=110_000).map(|i| f64::from(i) * 1e-3)
    }

    /// Product as it was before its first factor skipped the multiply by 1: the plain fold.
    fn eval_plain(s: &Signal, t: f64) -> Deriv {
        match s {
            Signal::Sum { terms } => terms
                .iter()
                .fold([0.0; 5], |acc, s| deriv_add(&acc, &eval_plain(s, t))),
            Signal::Product { factors } => factors
                .iter()
                .fold(ONE, |acc, s| deriv_mul(&acc, &eval_plain(s, t))),
            Signal::Gate { t1, t2, p1, p2 } => {
                // tanh_deriv with libm's tanh everywhere.
                let tanh = |t0: f64, p: f64| {
                    let th = (p * (t - t0)).tanh();
                    let s = 1.0 - th * th;
                    [
                        th,
                        p * s,
                        p * p * (-2.0 * th * s),
                        p.powi(3) * (s * (6.0 * th * th - 2.0)),
                        p.powi(4) * (s * (16.0 * th - 24.0 * th * th * th)),
                    ]
                };
                let mut on = tanh(*t1, *p1);
                on[0] += 1.0;
                let mut off = tanh(*t2, *p2).map(|v| -v);
                off[0] += 1.0;
                deriv_mul(&on, &off).map(|v| v * 0.25)
            }
            _ => s.eval(t),
        }
    }

    #[test]
    fn tanh_exact_is_libm_tanh_bit_for_bit() {
        // Past ±19.5 libm's tanh is ±1 exactly; below, tanh_exact calls it.
        for i in 0..2_000_000 {
            let x = 19.0 + f64::from(i) * 1e-4;
            for x in [x, -x] {
                assert_eq!(tanh_exact(x).to_bits(), x.tanh().to_bits(), "x = {x}");
            }
        }
        for x in [19.5, f64::MAX, f64::INFINITY, 1e300, 0.0, -0.0, 3.0] {
            assert_eq!(tanh_exact(x).to_bits(), x.tanh().to_bits(), "x = {x}");
            assert_eq!(tanh_exact(-x).to_bits(), (-x).tanh().to_bits(), "x = {x}");
        }
    }

    #[test]
    fn value_and_eval_fast_paths_are_bit_identical_to_the_plain_tree() {
        for s in zoo() {
            for t in times() {
                let want = eval_plain(&s, t);
                let got = s.eval(t);
                assert_eq!(
                    got.map(f64::to_bits),
                    want.map(f64::to_bits),
                    "{s:?} at {t}"
                );
                assert_eq!(s.value(t).to_bits(), want[0].to_bits(), "{s:?} at {t}");
            }
        }
    }

    #[test]
    fn validate_rejects_non_finite() {
        let s = Signal::sum(vec![Signal::constant(1.0), Signal::constant(f64::NAN)]);
        assert!(s.validate().is_err());
        assert!(Signal::gate(1.0, 2.0, 0.5, 0.5).validate().is_ok());
    }
}
