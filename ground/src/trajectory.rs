//! Desired trajectory h(t) = [x_d y_d z_d ψ_d] (paper section 3.1): class C⁴, NED, z down.

use serde::Deserialize;

use crate::waveform::{Deriv, Signal};

/// The reference and its derivatives 0..=4 at one instant. Positions \[m\], ψ \[rad\] (NED).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefSample {
    /// x_d and derivatives [m, m/s, m/s², m/s³, m/s⁴].
    pub x: Deriv,
    /// y_d and derivatives [m, m/s, ...].
    pub y: Deriv,
    /// z_d and derivatives [m, m/s, ...]; z is down, so altitude is −z_d.
    pub z: Deriv,
    /// ψ_d and derivatives [rad, rad/s, ...].
    pub psi: Deriv,
}

/// A desired trajectory: one [`Signal`] per flat output.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Reference {
    /// x_d(t) \[m\].
    #[serde(default)]
    pub x: Signal,
    /// y_d(t) \[m\].
    #[serde(default)]
    pub y: Signal,
    /// z_d(t) \[m\], NED (negative is up).
    #[serde(default)]
    pub z: Signal,
    /// ψ_d(t) \[rad\].
    #[serde(default)]
    pub psi: Signal,
}

impl Reference {
    /// Samples the reference at `t` [s since mission start].
    pub fn sample(&self, t: f64) -> RefSample {
        RefSample {
            x: self.x.eval(t),
            y: self.y.eval(t),
            z: self.z.eval(t),
            psi: self.psi.eval(t),
        }
    }

    /// The values `[x_d, y_d, z_d, ψ_d]` at `t` [s since mission start]: exactly the entries 0
    /// of [`Self::sample`], without the derivatives ([`Signal::value`]).
    pub fn values(&self, t: f64) -> [f64; 4] {
        [
            self.x.value(t),
            self.y.value(t),
            self.z.value(t),
            self.psi.value(t),
        ]
    }

    /// Shared shape of (15) and (18): `x_d = -(1 + sin(kx t/π))/2 · Sf(t,20,88,.3,.3)`,
    /// `y_d = sin(ky t/π)/2 · Sf(t,21.25,87.5,.6,.6)`, `z_d = -Sf(t,5,95,.95,.95)/2`, `ψ_d = 0`.
    fn paper_shape(kx: f64, ky: f64) -> Self {
        Reference {
            x: Signal::product(vec![
                Signal::sum(vec![Signal::constant(-0.5), Signal::sin_per_pi(-0.5, kx)]),
                Signal::gate(20.0, 88.0, 0.3, 0.3),
            ]),
            y: Signal::product(vec![
                Signal::sin_per_pi(0.5, ky),
                Signal::gate(21.25, 87.5, 0.6, 0.6),
            ]),
            z: Signal::product(vec![
                Signal::constant(-0.5),
                Signal::gate(5.0, 95.0, 0.95, 0.95),
            ]),
            psi: Signal::zero(),
        }
    }

    /// The high-acceleration trajectory (15): x_bt = −(1 + sin(5t/π))/2, y_bt = sin(10t/π)/2.
    pub fn paper15() -> Self {
        Self::paper_shape(5.0, 10.0)
    }

    /// The trajectory flown under perturbations (18): x_pt = −(1 + sin(4t/π))/2, y_pt = sin(8t/π)/2.
    pub fn paper18() -> Self {
        Self::paper_shape(4.0, 8.0)
    }

    /// Take off to `altitude_m` [m above the floor] (z_d = −altitude_m), hold over the origin, land:
    /// `z_d = −altitude_m · Sf(t, 5, 25, 0.95, 0.95)` (the paper's take-off/landing gate, 30 s mission).
    pub fn hover(altitude_m: f64) -> Self {
        Reference {
            x: Signal::zero(),
            y: Signal::zero(),
            z: Signal::product(vec![
                Signal::constant(-altitude_m),
                Signal::gate(5.0, 25.0, 0.95, 0.95),
            ]),
            psi: Signal::zero(),
        }
    }

    /// Checks every parameter is finite.
    pub fn validate(&self) -> Result<(), String> {
        for (name, s) in [
            ("x", &self.x),
            ("y", &self.y),
            ("z", &self.z),
            ("psi", &self.psi),
        ] {
            s.validate().map_err(|e| format!("reference.{name}: {e}"))?;
        }
        Ok(())
    }
}

/// The last two samples of a reference, by time: [`Reference::sample`] is a pure function of
/// `t`, so a sample asked for again at the same `t` (bit for bit) is the one already computed.
///
/// The station samples at the pose's arrival, at the look-ahead, and at the capture of the
/// next pose for its response delay; with a mocap latency of one pose period the capture is
/// the previous arrival, whose sample this keeps.
#[derive(Debug, Clone, Copy, Default)]
pub struct SampleMemo {
    /// (t as bits, its sample), the older of the two first.
    entries: [Option<(u64, RefSample)>; 2],
}

impl SampleMemo {
    /// `reference.sample(t)`, from the memo if `t` is one of the last two times.
    pub fn sample(&mut self, reference: &Reference, t: f64) -> RefSample {
        let key = t.to_bits();
        if let Some((_, r)) = self.entries.iter().flatten().find(|(k, _)| *k == key) {
            return *r;
        }
        let r = reference.sample(t);
        self.entries = [self.entries[1], Some((key, r))];
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    #[test]
    fn sample_memo_gives_the_sample_of_its_time() {
        let r = Reference::paper18();
        let mut memo = SampleMemo::default();
        // Arrival, look-ahead, then the next capture at the previous arrival, and so on.
        for k in 0..2_000u32 {
            let now = f64::from(k) * 0.01;
            for t in [now - 0.01, now, now + 0.013] {
                assert_eq!(memo.sample(&r, t), r.sample(t), "t = {t}");
            }
        }
        // Keyed by the bits: −0 and +0 are two times, each with its own sample.
        for t in [0.0, -0.0, 0.0] {
            let want = r.sample(t);
            let got = memo.sample(&r, t);
            assert_eq!(got.x.map(f64::to_bits), want.x.map(f64::to_bits), "t = {t}");
        }
    }

    #[test]
    fn paper15_matches_equation() {
        let r = Reference::paper15();
        let sf = |t: f64, t1: f64, t2: f64, p1: f64, p2: f64| {
            ((t - t1) * p1).tanh().mul_add(1.0, 1.0) * (1.0 - ((t - t2) * p2).tanh()) / 4.0
        };
        for &t in &[0.0, 10.0, 33.3, 70.0, 99.0] {
            let s = r.sample(t);
            let x = -0.5 * (1.0 + (5.0 * t / PI).sin()) * sf(t, 20.0, 88.0, 0.3, 0.3);
            let y = 0.5 * (10.0 * t / PI).sin() * sf(t, 21.25, 87.5, 0.6, 0.6);
            let z = -0.5 * sf(t, 5.0, 95.0, 0.95, 0.95);
            assert!((s.x[0] - x).abs() < 1e-12);
            assert!((s.y[0] - y).abs() < 1e-12);
            assert!((s.z[0] - z).abs() < 1e-12);
            assert_eq!(s.psi, [0.0; 5]);
        }
    }

    #[test]
    fn paper18_differs_in_frequency_only() {
        let r = Reference::paper18();
        let t = 50.0;
        let s = r.sample(t);
        assert!((s.x[0] - (-0.5 * (1.0 + (4.0 * t / PI).sin()))).abs() < 1e-6);
        assert!((s.y[0] - 0.5 * (8.0 * t / PI).sin()).abs() < 1e-6);
        // Peak lateral acceleration of (15) in the middle: (10/π)² · 0.5 ≈ 5.07 m/s² in y.
        let r15 = Reference::paper15();
        let peak = (0..10_000)
            .map(|i| r15.sample(40.0 + i as f64 * 1e-3).y[2].abs())
            .fold(0.0, f64::max);
        assert!(
            (peak - 0.5 * (10.0 / PI).powi(2)).abs() < 1e-3,
            "peak {peak}"
        );
    }

    #[test]
    fn hover_reaches_altitude() {
        let r = Reference::hover(1.2);
        assert!(r.sample(0.0).z[0].abs() < 0.01);
        assert!((r.sample(15.0).z[0] + 1.2).abs() < 1e-6);
        assert!(r.sample(30.0).z[0].abs() < 0.01);
    }
}
