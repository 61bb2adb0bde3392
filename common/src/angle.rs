//! Angle wrapping.

use core::f64::consts::{PI, TAU};

/// Wraps an angle to (−π, π] [rad]. Finite inputs only (NaN and ±∞ stay NaN).
pub fn wrap_pi(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_the_half_open_interval() {
        for (a, want) in [
            (0.0, 0.0),
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (TAU + 0.5, 0.5),
            (-TAU - 0.5, -0.5),
            (1e6, 1e6 - TAU * ((1e6 + PI) / TAU).floor()),
        ] {
            let w = wrap_pi(a);
            assert!((w - want).abs() < 1e-9, "wrap_pi({a}) = {w}, want {want}");
            assert!(w > -PI && w <= PI);
        }
        assert!(wrap_pi(f64::NAN).is_nan());
    }
}
