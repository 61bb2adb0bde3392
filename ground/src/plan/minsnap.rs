//! Minimum-snap interpolation of one flat output through waypoints, for given segment durations.
//!
//! Formulation (Mellinger & Kumar 2011, in the unconstrained form of Richter, Bry & Roy 2013): each
//! segment is a degree-9 polynomial, written through its Hermite data, the derivatives 0..=4 at its two
//! ends. Neighbouring segments share the derivatives at their common knot, so the result is C⁴ at every
//! joint by construction, not by a constraint that a solver meets approximately. The cost
//! `J = Σᵢ ∫ (p⁽⁴⁾)² dt` is a quadratic form in the knot derivatives; the fixed ones are the waypoint
//! values and, at the first and last knot, zero derivatives 1..=4 (start and end at rest, so holding
//! before and after is C⁴ as well). The free ones (derivatives 1..=4 at interior knots, and an
//! interior value that the waypoint leaves open, such as an unspecified yaw) minimise J:
//! `H_ff d_f = −H_fp d_p`, solved by Cholesky after a symmetric diagonal scaling.
//!
//! Degree 9 rather than the classic 7: ten Hermite conditions per segment are what fixing derivatives
//! 0..=4 at both ends takes, and law (9) needs h⁽⁴⁾ continuous also where the plan starts and stops.

use nalgebra::{DMatrix, DVector, SMatrix};

use super::poly::{COEFFS, PiecewisePoly, falling};

/// Derivatives carried per knot (0..=4).
const D: usize = 5;

type M10 = SMatrix<f64, COEFFS, COEFFS>;

/// Maps the coefficients in τ to the Hermite data `[p⁽ʳ⁾(0)]_{r<5} ++ [p⁽ʳ⁾(1)]_{r<5}` (τ-derivatives).
fn hermite_matrix() -> M10 {
    let mut a = M10::zeros();
    for r in 0..D {
        a[(r, r)] = falling(r, r);
        for k in r..COEFFS {
            a[(D + r, k)] = falling(k, r);
        }
    }
    a
}

/// `∫₀¹ (d⁴p/dτ⁴)² dτ = cᵀ Q₀ c`.
fn snap_gram() -> M10 {
    let mut q = M10::zeros();
    for j in 4..COEFFS {
        for k in 4..COEFFS {
            q[(j, k)] = falling(j, 4) * falling(k, 4) / (j + k - 7) as f64;
        }
    }
    q
}

/// The constant matrices: A⁻¹ (Hermite data → coefficients) and `M = A⁻ᵀ Q₀ A⁻¹`.
struct Basis {
    a_inv: M10,
    m: M10,
}

fn basis() -> &'static Basis {
    static B: std::sync::OnceLock<Basis> = std::sync::OnceLock::new();
    B.get_or_init(|| {
        // The Hermite matrix of degree 9 is invertible (unique interpolant of ten conditions).
        let a_inv = hermite_matrix()
            .try_inverse()
            .expect("degree-9 Hermite matrix is invertible");
        let m = a_inv.transpose() * snap_gram() * a_inv;
        Basis { a_inv, m }
    })
}

/// `diag(Tʳ)` for both ends: physical derivatives → τ-derivatives.
fn tau_scale(dur: f64) -> [f64; COEFFS] {
    let mut s = [0.0; COEFFS];
    for r in 0..D {
        s[r] = dur.powi(r as i32);
        s[D + r] = s[r];
    }
    s
}

/// Snap cost of one segment as a quadratic form in its physical Hermite data (10×10).
fn segment_hessian(dur: f64) -> M10 {
    let s = tau_scale(dur);
    let m = &basis().m;
    let w = dur.powi(-7);
    M10::from_fn(|i, j| w * s[i] * m[(i, j)] * s[j])
}

/// Why a minimum-snap solve failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// Fewer than two waypoints, a length mismatch, or a non-positive duration.
    #[error("{0}")]
    Shape(String),
    /// The first or last value is missing.
    #[error("the first and the last waypoint must fix the value")]
    OpenEnd,
    /// The linear system could not be solved (non-finite input).
    #[error("the minimum-snap system is singular (non-finite durations or values?)")]
    Singular,
}

/// The minimum-snap piecewise polynomial through `values` (one per knot; `None`: free) with segment
/// durations `durations` \[s\], starting at `t0` \[s\], at rest at both ends.
pub fn solve(
    t0: f64,
    durations: &[f64],
    values: &[Option<f64>],
) -> Result<PiecewisePoly, SolveError> {
    solve_with(t0, durations, values, &[])
}

/// [`solve`] with the vehicle at rest (derivatives 1..=4 zero) at the knots where `stops` is true.
pub fn solve_with_stops(
    t0: f64,
    durations: &[f64],
    values: &[Option<f64>],
    stops: &[bool],
) -> Result<PiecewisePoly, SolveError> {
    let pins: Vec<(usize, usize, f64)> = stops
        .iter()
        .enumerate()
        .filter(|(_, s)| **s)
        .flat_map(|(j, _)| (1..D).map(move |r| (j, r, 0.0)))
        .collect();
    solve_with(t0, durations, values, &pins)
}

/// [`solve`] with one more derivative fixed: `(knot, order, value)` (optimality tests: any other
/// C⁴ interpolant through the same points and times costs more snap).
pub fn solve_pinned(
    t0: f64,
    durations: &[f64],
    values: &[Option<f64>],
    pin: (usize, usize, f64),
) -> Result<PiecewisePoly, SolveError> {
    solve_with(t0, durations, values, &[pin])
}

fn solve_with(
    t0: f64,
    durations: &[f64],
    values: &[Option<f64>],
    pins: &[(usize, usize, f64)],
) -> Result<PiecewisePoly, SolveError> {
    let n = durations.len();
    if n == 0 || values.len() != n + 1 {
        return Err(SolveError::Shape(format!(
            "{} durations need {} values, got {}",
            n,
            n + 1,
            values.len()
        )));
    }
    if let Some(i) = durations.iter().position(|d| !(d.is_finite() && *d > 0.0)) {
        return Err(SolveError::Shape(format!(
            "segment {i}: duration {} s must be positive",
            durations[i]
        )));
    }
    let (Some(first), Some(last)) = (values[0], values[n]) else {
        return Err(SolveError::OpenEnd);
    };
    // Knot derivatives: index D·j + r. Fixed values in `known`; free ones listed in `free`.
    let nv = D * (n + 1);
    let mut known = vec![0.0; nv];
    let mut is_free = vec![false; nv];
    known[0] = first;
    known[D * n] = last;
    for (j, v) in values.iter().enumerate().take(n).skip(1) {
        match v {
            Some(v) => known[D * j] = *v,
            None => is_free[D * j] = true,
        }
        for r in 1..D {
            is_free[D * j + r] = true;
        }
    }
    for &(j, r, v) in pins {
        if j > n || r >= D {
            return Err(SolveError::Shape(format!("no derivative {r} at knot {j}")));
        }
        is_free[D * j + r] = false;
        known[D * j + r] = v;
    }
    let free: Vec<usize> = (0..nv).filter(|i| is_free[*i]).collect();
    let mut slot = vec![usize::MAX; nv];
    for (k, i) in free.iter().enumerate() {
        slot[*i] = k;
    }
    let nf = free.len();
    let mut h = DMatrix::<f64>::zeros(nf, nf);
    let mut rhs = DVector::<f64>::zeros(nf);
    for (seg, dur) in durations.iter().enumerate() {
        let hs = segment_hessian(*dur);
        let global = |l: usize| D * (seg + l / D) + l % D;
        for a in 0..COEFFS {
            let ga = global(a);
            if !is_free[ga] {
                continue;
            }
            for b in 0..COEFFS {
                let gb = global(b);
                if is_free[gb] {
                    h[(slot[ga], slot[gb])] += hs[(a, b)];
                } else {
                    rhs[slot[ga]] -= hs[(a, b)] * known[gb];
                }
            }
        }
    }
    let mut d = known;
    if nf > 0 {
        // Jacobi scaling: the entries scale as T^(r+s−7), decades apart for long and short segments.
        let s = DVector::from_iterator(nf, (0..nf).map(|i| 1.0 / h[(i, i)].abs().sqrt()));
        if s.iter().any(|v| !v.is_finite()) {
            return Err(SolveError::Singular);
        }
        let hs = DMatrix::from_fn(nf, nf, |i, j| s[i] * h[(i, j)] * s[j]);
        let bs = rhs.component_mul(&s);
        let y = match hs.clone().cholesky() {
            Some(c) => c.solve(&bs),
            None => hs.lu().solve(&bs).ok_or(SolveError::Singular)?,
        };
        for (k, i) in free.iter().enumerate() {
            d[*i] = y[k] * s[k];
        }
    }
    let a_inv = &basis().a_inv;
    let mut knots = Vec::with_capacity(n + 1);
    let mut coeffs = Vec::with_capacity(n);
    let mut t = t0;
    knots.push(t);
    for (seg, dur) in durations.iter().enumerate() {
        let s = tau_scale(*dur);
        let data = SMatrix::<f64, COEFFS, 1>::from_fn(|l, _| s[l] * d[D * (seg + l / D) + l % D]);
        let c = a_inv * data;
        let mut arr = [0.0; COEFFS];
        arr.copy_from_slice(c.as_slice());
        coeffs.push(arr);
        t += dur;
        knots.push(t);
    }
    if coeffs.iter().flatten().any(|c| !c.is_finite()) {
        return Err(SolveError::Singular);
    }
    Ok(PiecewisePoly::new(knots, coeffs))
}

/// `Σᵢ ∫ (p⁽⁴⁾)² dt` of a plan built by [`solve`], from its coefficients (exact).
pub fn snap_cost(p: &PiecewisePoly) -> f64 {
    let q = snap_gram();
    let knots = p.knots();
    (0..p.segments())
        .map(|i| {
            let dur = knots[i + 1] - knots[i];
            // Recover the coefficients from the Hermite data at τ = 0 and 1.
            let mut data = SMatrix::<f64, COEFFS, 1>::zeros();
            let (a, b) = (p.eval_segment(i, knots[i]), p.eval_segment(i, knots[i + 1]));
            let s = tau_scale(dur);
            for r in 0..D {
                data[r] = a[r] * s[r];
                data[D + r] = b[r] * s[r];
            }
            let c = basis().a_inv * data;
            (c.transpose() * q * c)[(0, 0)] * dur.powi(-7)
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_segment_is_the_smoothstep_of_the_step_signal() {
        // Rest to rest with derivatives 1..=4 zero at both ends is the 9th-degree smoothstep.
        let p = solve(2.0, &[1.5], &[Some(0.0), Some(0.5)]).expect("solves");
        for i in 0..=30 {
            let t = 2.0 + 1.5 * f64::from(i) / 30.0;
            let want = crate::waveform::step_deriv(t, 0.5, 2.0, 1.5);
            let got = p.eval(t);
            for k in 0..5 {
                assert!(
                    (got[k] - want[k]).abs() < 1e-10,
                    "t={t} k={k}: {got:?} vs {want:?}"
                );
            }
        }
    }

    #[test]
    fn bad_shapes_are_errors() {
        assert!(matches!(
            solve(0.0, &[], &[Some(0.0)]),
            Err(SolveError::Shape(_))
        ));
        assert!(matches!(
            solve(0.0, &[1.0, -1.0], &[Some(0.0), Some(1.0), Some(2.0)]),
            Err(SolveError::Shape(_))
        ));
        assert_eq!(
            solve(0.0, &[1.0], &[None, Some(1.0)]),
            Err(SolveError::OpenEnd)
        );
    }
}
