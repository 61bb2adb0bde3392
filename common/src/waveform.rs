//! The per-block arithmetic of the paper's signals (constants, sinusoids and the smooth gate (16)),
//! with exact time derivatives 0..=4, and the Leibniz and sum rules that combine them.
//!
//! It exists once: the ground's `Signal::eval` (ground/src/waveform.rs) and the vehicle's preview
//! evaluator ([`crate::preview_ref`]) both call it, so the vehicle flies the very numbers the
//! ground computes for the same description, bit for bit.

/// Value and time derivatives 0..=4 of a signal at one instant: `[f, f', f'', f''', f'''']`.
pub type Deriv = [f64; 5];

/// Binomial coefficients C(n, k) for n ≤ 4, used by the Leibniz rule.
const BINOM: [[f64; 5]; 5] = [
    [1.0, 0.0, 0.0, 0.0, 0.0],
    [1.0, 1.0, 0.0, 0.0, 0.0],
    [1.0, 2.0, 1.0, 0.0, 0.0],
    [1.0, 3.0, 3.0, 1.0, 0.0],
    [1.0, 4.0, 6.0, 4.0, 1.0],
];

/// The constant 1 with its (zero) derivatives: the empty product.
pub const ONE: Deriv = [1.0, 0.0, 0.0, 0.0, 0.0];

/// Derivatives of a product, `(f g)^(n) = Σ_k C(n,k) f^(k) g^(n-k)`.
#[inline]
pub fn deriv_mul(f: &Deriv, g: &Deriv) -> Deriv {
    let mut out = [0.0; 5];
    for (n, o) in out.iter_mut().enumerate() {
        for k in 0..=n {
            *o += BINOM[n][k] * f[k] * g[n - k];
        }
    }
    out
}

/// Derivatives of a sum.
#[inline]
pub fn deriv_add(f: &Deriv, g: &Deriv) -> Deriv {
    let mut out = *f;
    for (o, gi) in out.iter_mut().zip(g) {
        *o += gi;
    }
    out
}

/// The start of a product's fold, `ONE · f`, without the multiply where it changes nothing.
///
/// `deriv_mul(&ONE, &f)` has entry n `0 + f[n] + Σ 0·f[..]`: for finite f the zero terms add ±0
/// to a sum that started at +0, which changes nothing, so it is `0 + f[n]` exactly. A non-finite
/// f takes the plain multiply (0 · ∞ = NaN).
#[inline]
pub fn product_start(f: Deriv) -> Deriv {
    if f.iter().all(|v| v.is_finite()) {
        f.map(|v| 0.0 + v)
    } else {
        deriv_mul(&ONE, &f)
    }
}

/// `tanh(p (t - t0))` and its first four time derivatives.
///
/// With `T = tanh(s)`, `dT/ds = 1 - T²`, and repeated differentiation gives
/// `T'' = -2T(1-T²)`, `T''' = (1-T²)(6T²-2)`, `T'''' = (1-T²)(16T - 24T³)`;
/// the chain rule multiplies the k-th derivative by `p^k`.
#[inline]
pub fn tanh_deriv(t: f64, t0: f64, p: f64) -> Deriv {
    let th = tanh_exact(p * (t - t0));
    let s = 1.0 - th * th;
    let d1 = s;
    let d2 = -2.0 * th * s;
    let d3 = s * (6.0 * th * th - 2.0);
    let d4 = s * (16.0 * th - 24.0 * th * th * th);
    [th, p * d1, p * p * d2, p.powi(3) * d3, p.powi(4) * d4]
}

/// Beyond this |x| libm's `tanh(x)` is exactly ±1 in f64 (1 − tanh x < 2·e⁻³⁹ ≈ 2.3e-17, under
/// half an ulp of 1, from |x| ≈ 19.1 on): see [`tanh_exact`].
pub const TANH_SATURATED: f64 = 19.5;

/// `x.tanh()`, bit for bit, without the libm call where the result is exactly ±1
/// (|x| ≥ [`TANH_SATURATED`]): the gates (16) of a 100 s mission sit there most of the time.
#[inline]
pub fn tanh_exact(x: f64) -> f64 {
    if x.abs() >= TANH_SATURATED {
        x.signum()
    } else {
        x.tanh()
    }
}

/// A constant `value` with its (zero) derivatives.
#[inline]
pub fn const_deriv(value: f64) -> Deriv {
    [value, 0.0, 0.0, 0.0, 0.0]
}

/// `amp · sin(w t + phase)` (w [rad/s], phase \[rad\]) and its first four derivatives.
#[inline]
pub fn sin_deriv(amp: f64, w: f64, phase: f64, t: f64) -> Deriv {
    let (s, c) = (w * t + phase).sin_cos();
    [
        amp * s,
        amp * w * c,
        -amp * w * w * s,
        -amp * w.powi(3) * c,
        amp * w.powi(4) * s,
    ]
}

/// `amp · sin(w t + phase)`: exactly `sin_deriv(..)[0]`.
#[inline]
pub fn sin_value(amp: f64, w: f64, phase: f64, t: f64) -> f64 {
    amp * (w * t + phase).sin_cos().0
}

/// The smooth gate (16), `Sf(t,t1,t2,p1,p2) = (tanh((t-t1)p1)+1)(1-tanh((t-t2)p2))/4`
/// (t1, t2 \[s\], p1, p2 [1/s]), and its first four derivatives.
#[inline]
pub fn gate_deriv(t: f64, t1: f64, t2: f64, p1: f64, p2: f64) -> Deriv {
    let mut on = tanh_deriv(t, t1, p1);
    on[0] += 1.0;
    let mut off = tanh_deriv(t, t2, p2);
    for v in off.iter_mut() {
        *v = -*v;
    }
    off[0] += 1.0;
    let mut g = deriv_mul(&on, &off);
    for v in g.iter_mut() {
        *v *= 0.25;
    }
    g
}

/// The gate (16)'s value: exactly `gate_deriv(..)[0]` (entry 0 of the Leibniz product is
/// `0 + on·off`, repeated here in that order).
#[inline]
pub fn gate_value(t: f64, t1: f64, t2: f64, p1: f64, p2: f64) -> f64 {
    let on = tanh_exact(p1 * (t - t1)) + 1.0;
    let off = -tanh_exact(p2 * (t - t2)) + 1.0;
    (0.0 + on * off) * 0.25
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_shortcut_is_exact() {
        for x in [19.5f64, 20.0, 50.0, 1e6] {
            assert_eq!(x.tanh(), 1.0);
            assert_eq!(tanh_exact(x), x.tanh());
            assert_eq!(tanh_exact(-x), (-x).tanh());
        }
        assert_eq!(tanh_exact(0.3), 0.3f64.tanh());
    }

    #[test]
    fn values_are_entry_zero_of_the_derivatives_bit_for_bit() {
        for i in -2000..=110_000 {
            let t = f64::from(i) * 1e-3;
            let g = gate_deriv(t, 20.0, 88.0, 0.3, 0.3);
            assert_eq!(
                gate_value(t, 20.0, 88.0, 0.3, 0.3).to_bits(),
                g[0].to_bits()
            );
            let s = sin_deriv(-0.5, 5.0 / core::f64::consts::PI, 0.0, t);
            assert_eq!(
                sin_value(-0.5, 5.0 / core::f64::consts::PI, 0.0, t).to_bits(),
                s[0].to_bits()
            );
        }
    }

    #[test]
    fn product_start_is_the_plain_multiply_by_one() {
        for f in [
            [1.0, -2.0, 0.0, -0.0, 3.5],
            [f64::INFINITY, 0.0, 1.0, 2.0, 3.0],
        ] {
            let want = deriv_mul(&ONE, &f);
            let got = product_start(f);
            for (a, b) in got.iter().zip(want) {
                assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
            }
        }
    }
}
