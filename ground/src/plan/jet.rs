//! Second-order Taylor jets: a value with its first two time derivatives, carried exactly through
//! the arithmetic of the flatness map (accelerations → θd, φd → their rates and accelerations), so the
//! feasibility check gets θ̈d and φ̈d without differencing.

use core::ops::{Add, Div, Mul, Neg, Sub};

/// `(f, ḟ, f̈)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jet {
    /// Value.
    pub v: f64,
    /// First time derivative.
    pub d: f64,
    /// Second time derivative.
    pub dd: f64,
}

impl Jet {
    /// A jet from its three parts.
    pub const fn new(v: f64, d: f64, dd: f64) -> Self {
        Jet { v, d, dd }
    }

    /// A constant.
    pub const fn constant(v: f64) -> Self {
        Jet { v, d: 0.0, dd: 0.0 }
    }

    /// `g(f)` from `g(v)`, `g'(v)`, `g''(v)`: `(g, g' ḟ, g'' ḟ² + g' f̈)`.
    fn chain(self, g: f64, g1: f64, g2: f64) -> Self {
        Jet {
            v: g,
            d: g1 * self.d,
            dd: g2 * self.d * self.d + g1 * self.dd,
        }
    }

    /// atan.
    pub fn atan(self) -> Self {
        let q = 1.0 + self.v * self.v;
        self.chain(self.v.atan(), 1.0 / q, -2.0 * self.v / (q * q))
    }

    /// Square root (of a positive jet).
    pub fn sqrt(self) -> Self {
        let s = self.v.sqrt();
        self.chain(s, 0.5 / s, -0.25 / (s * s * s))
    }

    /// sin.
    pub fn sin(self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(s, c, -s)
    }

    /// cos.
    pub fn cos(self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(c, -s, -c)
    }
}

impl Add for Jet {
    type Output = Jet;
    fn add(self, o: Jet) -> Jet {
        Jet::new(self.v + o.v, self.d + o.d, self.dd + o.dd)
    }
}

impl Sub for Jet {
    type Output = Jet;
    fn sub(self, o: Jet) -> Jet {
        Jet::new(self.v - o.v, self.d - o.d, self.dd - o.dd)
    }
}

impl Neg for Jet {
    type Output = Jet;
    fn neg(self) -> Jet {
        Jet::new(-self.v, -self.d, -self.dd)
    }
}

impl Mul for Jet {
    type Output = Jet;
    fn mul(self, o: Jet) -> Jet {
        Jet::new(
            self.v * o.v,
            self.d * o.v + self.v * o.d,
            self.dd * o.v + 2.0 * self.d * o.d + self.v * o.dd,
        )
    }
}

impl Div for Jet {
    type Output = Jet;
    fn div(self, o: Jet) -> Jet {
        // f / g = f · (1/g), with (1/g)' = −ġ/g², (1/g)'' = 2ġ²/g³ − g̈/g².
        let inv = Jet::new(
            1.0 / o.v,
            -o.d / (o.v * o.v),
            2.0 * o.d * o.d / (o.v * o.v * o.v) - o.dd / (o.v * o.v),
        );
        self * inv
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_closed_forms() {
        // f(t) = atan(sin(t) / sqrt(1 + t²)) at t = 0.7, against central differences of f.
        let f = |t: f64| (t.sin() / (1.0 + t * t).sqrt()).atan();
        let t = 0.7;
        let tj = Jet::new(t, 1.0, 0.0);
        let j = (tj.sin() / (Jet::constant(1.0) + tj * tj).sqrt()).atan();
        let h = 1e-4;
        let d1 = (f(t + h) - f(t - h)) / (2.0 * h);
        let d2 = (f(t + h) - 2.0 * f(t) + f(t - h)) / (h * h);
        assert!((j.v - f(t)).abs() < 1e-15);
        assert!((j.d - d1).abs() < 1e-8, "{} vs {d1}", j.d);
        assert!((j.dd - d2).abs() < 1e-6, "{} vs {d2}", j.dd);
        let c = tj.cos() - (-tj).sin();
        assert!((c.d - (-t.sin() + t.cos())).abs() < 1e-15);
    }
}
