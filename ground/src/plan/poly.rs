//! A scalar piecewise polynomial of degree 9 with its derivatives 0..=4: one flat output of a plan.
//!
//! Each segment is stored in normalised time τ = (t − tᵢ)/Tᵢ ∈ [0, 1] (coefficients of τᵏ, in the unit
//! of the quantity), which keeps the coefficients of a 10 s segment and of a 0.2 s one alike in size.
//! Before the first knot the value of the first knot is held, after the last the last one: the
//! planner ends every plan at rest (derivatives 1..=4 zero), so holding is C⁴ too.

use crate::waveform::Deriv;

/// Coefficients per segment (degree 9).
pub const COEFFS: usize = 10;

/// `k! / (k − r)!` for k < 10, r ≤ 4: the factor of τ^(k−r) in the r-th derivative of τᵏ.
pub fn falling(k: usize, r: usize) -> f64 {
    if r > k {
        return 0.0;
    }
    ((k - r + 1)..=k).map(|j| j as f64).product()
}

/// Piecewise degree-9 polynomial over strictly increasing knots `t₀ < t₁ < … < tₙ` \[s\].
#[derive(Debug, Clone, PartialEq)]
pub struct PiecewisePoly {
    knots: Vec<f64>,
    coeffs: Vec<[f64; COEFFS]>,
}

impl PiecewisePoly {
    /// From knots (n + 1, strictly increasing) and the n segments' coefficients in τ.
    ///
    /// # Panics
    /// If the lengths disagree (a planner bug, not an input error).
    pub fn new(knots: Vec<f64>, coeffs: Vec<[f64; COEFFS]>) -> Self {
        assert_eq!(knots.len(), coeffs.len() + 1, "n segments need n + 1 knots");
        PiecewisePoly { knots, coeffs }
    }

    /// The knots \[s\].
    pub fn knots(&self) -> &[f64] {
        &self.knots
    }

    /// Number of segments.
    pub fn segments(&self) -> usize {
        self.coeffs.len()
    }

    /// The segment that holds `t` (the last one for t at or after the end, the first before it).
    pub fn segment_at(&self, t: f64) -> usize {
        let i = self.knots.partition_point(|k| *k <= t);
        i.saturating_sub(1).min(self.coeffs.len().saturating_sub(1))
    }

    /// Value and derivatives 0..=4 at `t` \[s\], holding the end values outside the knots.
    pub fn eval(&self, t: f64) -> Deriv {
        let (Some(&first), Some(&last)) = (self.knots.first(), self.knots.last()) else {
            return [0.0; 5];
        };
        if self.coeffs.is_empty() {
            return [0.0; 5];
        }
        if t <= first {
            return [self.eval_segment(0, first)[0], 0.0, 0.0, 0.0, 0.0];
        }
        if t >= last {
            let n = self.coeffs.len() - 1;
            return [self.eval_segment(n, last)[0], 0.0, 0.0, 0.0, 0.0];
        }
        self.eval_segment(self.segment_at(t), t)
    }

    /// Segment `i`'s polynomial and derivatives 0..=4 at `t` (also outside the segment: the joint
    /// tests evaluate both neighbours at the same knot).
    pub fn eval_segment(&self, i: usize, t: f64) -> Deriv {
        let c = &self.coeffs[i];
        let t0 = self.knots[i];
        let dur = self.knots[i + 1] - t0;
        let tau = (t - t0) / dur;
        let mut out = [0.0; 5];
        let mut scale = 1.0;
        for (r, o) in out.iter_mut().enumerate() {
            // Horner on Σ_{k≥r} k!/(k−r)! c_k τ^(k−r).
            let mut acc = 0.0;
            for k in (r..COEFFS).rev() {
                acc = acc * tau + falling(k, r) * c[k];
            }
            *o = acc / scale;
            scale *= dur;
        }
        out
    }

    /// Checks the knots are finite and strictly increasing and the coefficients finite.
    pub fn validate(&self) -> Result<(), String> {
        if self
            .knots
            .windows(2)
            .any(|w| w[1].partial_cmp(&w[0]) != Some(core::cmp::Ordering::Greater))
            || self.knots.iter().any(|k| !k.is_finite())
        {
            return Err("piecewise polynomial: knots must be finite and increase strictly".into());
        }
        if self.coeffs.iter().flatten().any(|c| !c.is_finite()) {
            return Err("piecewise polynomial: a coefficient is not finite".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_are_scaled_by_the_segment_length() {
        // p(t) = τ² on [1, 3]: τ = (t − 1)/2, p' = τ, p'' = 1/2.
        let mut c = [0.0; COEFFS];
        c[2] = 1.0;
        let p = PiecewisePoly::new(vec![1.0, 3.0], vec![c]);
        let d = p.eval(2.0);
        assert_eq!(d, [0.25, 0.5, 0.5, 0.0, 0.0]);
        assert_eq!(p.eval(0.0), [0.0; 5]);
        assert_eq!(p.eval(5.0), [1.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(falling(9, 4), 3024.0);
        assert_eq!(falling(3, 4), 0.0);
    }
}
