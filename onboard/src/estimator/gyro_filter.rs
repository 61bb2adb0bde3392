//! Gyro conditioning before the estimator: a start-up bias calibration with a stillness check,
//! a second-order low-pass and an optional notch (both biquads, RBJ cookbook). Sans-IO,
//! allocation-free; the sample period is fixed at construction (the loop's).
//!
//! Why here and not only in the sensor: the IIO drivers' digital low-pass
//! (`filter_low_pass_3db_frequency`) is coarse and chip-specific, and a frame resonance or the
//! rotors' frequency needs a notch no MEMS chip has. Why a calibration although Mahony learns the
//! bias: it learns only the part perpendicular to gravity (yaw is not observable without a
//! magnetometer) and slowly; a still vehicle on the pad gives all three axes in two seconds.

use core::f64::consts::PI;
use core::time::Duration;

/// One biquad section, direct form II transposed, per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    z: [[f64; 2]; 3],
}

impl Biquad {
    /// Butterworth low-pass at `fc` \[Hz\] for sample rate `fs` \[Hz\] (Q = 1/√2).
    fn low_pass(fc: f64, fs: f64) -> Self {
        let w = 2.0 * PI * fc / fs;
        let (s, c) = w.sin_cos();
        let alpha = s / (2.0 * core::f64::consts::FRAC_1_SQRT_2);
        let a0 = 1.0 + alpha;
        Self::normalised(
            [(1.0 - c) / 2.0, 1.0 - c, (1.0 - c) / 2.0],
            [a0, -2.0 * c, 1.0 - alpha],
        )
    }

    /// Notch at `f0` \[Hz\] with −3 dB bandwidth `bw` \[Hz\] for sample rate `fs` \[Hz\].
    fn notch(f0: f64, bw: f64, fs: f64) -> Self {
        let w = 2.0 * PI * f0 / fs;
        let (s, c) = w.sin_cos();
        let alpha = s / (2.0 * (f0 / bw));
        Self::normalised([1.0, -2.0 * c, 1.0], [1.0 + alpha, -2.0 * c, 1.0 - alpha])
    }

    fn normalised(b: [f64; 3], a: [f64; 3]) -> Self {
        Self {
            b: b.map(|v| v / a[0]),
            a: [a[1] / a[0], a[2] / a[0]],
            z: [[0.0; 2]; 3],
        }
    }

    /// Starts every axis in steady state at `x` (no start-up transient).
    fn prime(&mut self, x: [f64; 3]) {
        let dc = (self.b[0] + self.b[1] + self.b[2]) / (1.0 + self.a[0] + self.a[1]);
        for (z, x) in self.z.iter_mut().zip(x) {
            let y = dc * x;
            z[1] = self.b[2] * x - self.a[1] * y;
            z[0] = self.b[1] * x - self.a[0] * y + z[1];
        }
    }

    fn step(&mut self, x: [f64; 3]) -> [f64; 3] {
        let mut y = [0.0; 3];
        for ((z, &x), y) in self.z.iter_mut().zip(&x).zip(&mut y) {
            *y = self.b[0] * x + z[0];
            z[0] = self.b[1] * x - self.a[0] * *y + z[1];
            z[1] = self.b[2] * x - self.a[1] * *y;
        }
        y
    }
}

/// Settings of [`GyroConditioner`] (the `[linux]` keys `gyro_*`, docs/deploy.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroFilterConfig {
    /// Sample rate \[Hz\] the filters are designed for (the loop rate).
    pub sample_hz: f64,
    /// Low-pass cut-off \[Hz\]; `None`: none.
    pub lpf_hz: Option<f64>,
    /// Notch centre \[Hz\]; `None`: none.
    pub notch_hz: Option<f64>,
    /// Notch −3 dB bandwidth \[Hz\].
    pub notch_bw_hz: f64,
    /// Calibration window \[s\]; 0: no calibration (the bias is taken as 0).
    pub cal_s: f64,
    /// Largest |ω − mean| on any axis during the window for the vehicle to count as still
    /// [rad/s]; otherwise the window restarts.
    pub cal_still_rad_s: f64,
    /// Largest accepted bias per axis [rad/s]: a larger mean is a rotating vehicle or a broken
    /// gyro, and the window restarts.
    pub cal_max_bias_rad_s: f64,
}

/// Where the calibration is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Calibration {
    /// Collecting a still window.
    Running,
    /// Done: the bias subtracted from every sample [rad/s].
    Done([f64; 3]),
}

/// Calibration, then notch, then low-pass, on the raw gyro.
#[derive(Debug, Clone)]
pub struct GyroConditioner {
    cfg: GyroFilterConfig,
    lpf: Option<Biquad>,
    notch: Option<Biquad>,
    primed: bool,
    cal: Calibration,
    window_start: Option<Duration>,
    sum: [f64; 3],
    min: [f64; 3],
    max: [f64; 3],
    n: u64,
    /// Windows restarted because the vehicle moved.
    restarts: u64,
}

impl GyroConditioner {
    /// A conditioner; the calibration starts with the first sample.
    pub fn new(cfg: GyroFilterConfig) -> Self {
        let fs = cfg.sample_hz;
        Self {
            lpf: cfg.lpf_hz.map(|fc| Biquad::low_pass(fc, fs)),
            notch: cfg
                .notch_hz
                .map(|f0| Biquad::notch(f0, cfg.notch_bw_hz, fs)),
            primed: false,
            cal: if cfg.cal_s > 0.0 {
                Calibration::Running
            } else {
                Calibration::Done([0.0; 3])
            },
            cfg,
            window_start: None,
            sum: [0.0; 3],
            min: [f64::INFINITY; 3],
            max: [f64::NEG_INFINITY; 3],
            n: 0,
            restarts: 0,
        }
    }

    /// The calibration's state.
    pub fn calibration(&self) -> Calibration {
        self.cal
    }

    /// Calibration windows restarted because the gyro was not still.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// One raw gyro sample [rad/s] taken at `at`: the conditioned rate. During calibration the
    /// sample is passed through filtered but uncorrected (the node is disarmed then; the
    /// pre-flight check refuses arming until [`Calibration::Done`]). A non-finite sample is
    /// returned as is (the estimator ignores it) and not fed to the filters.
    pub fn step(&mut self, gyro: [f64; 3], at: Duration) -> [f64; 3] {
        if !gyro.iter().all(|v| v.is_finite()) {
            return gyro;
        }
        if self.cal == Calibration::Running {
            self.calibrate(gyro, at);
        }
        let bias = match self.cal {
            Calibration::Done(b) => b,
            Calibration::Running => [0.0; 3],
        };
        let mut x = [gyro[0] - bias[0], gyro[1] - bias[1], gyro[2] - bias[2]];
        if !self.primed {
            for f in [&mut self.notch, &mut self.lpf].into_iter().flatten() {
                f.prime(x);
            }
            self.primed = true;
        }
        if let Some(f) = &mut self.notch {
            x = f.step(x);
        }
        if let Some(f) = &mut self.lpf {
            x = f.step(x);
        }
        x
    }

    fn calibrate(&mut self, g: [f64; 3], at: Duration) {
        let start = *self.window_start.get_or_insert(at);
        for (k, &v) in g.iter().enumerate() {
            self.sum[k] += v;
            self.min[k] = self.min[k].min(v);
            self.max[k] = self.max[k].max(v);
        }
        self.n += 1;
        let n = self.n as f64;
        let mean = self.sum.map(|s| s / n);
        let moved = (0..3).any(|k| {
            (self.max[k] - mean[k]).max(mean[k] - self.min[k]) > self.cfg.cal_still_rad_s
                || mean[k].abs() > self.cfg.cal_max_bias_rad_s
        });
        if moved {
            self.restarts += 1;
            self.window_start = None;
            self.sum = [0.0; 3];
            self.min = [f64::INFINITY; 3];
            self.max = [f64::NEG_INFINITY; 3];
            self.n = 0;
            return;
        }
        if at.saturating_sub(start).as_secs_f64() >= self.cfg.cal_s {
            self.cal = Calibration::Done(mean);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> GyroFilterConfig {
        GyroFilterConfig {
            sample_hz: 1000.0,
            lpf_hz: None,
            notch_hz: None,
            notch_bw_hz: 20.0,
            cal_s: 2.0,
            cal_still_rad_s: 0.05,
            cal_max_bias_rad_s: 0.2,
        }
    }

    fn ms(k: u64) -> Duration {
        Duration::from_millis(k)
    }

    /// RMS gain of the filter on a sine of `f` \[Hz\] after its transient.
    fn gain(c: GyroFilterConfig, f: f64) -> f64 {
        let mut g = GyroConditioner::new(GyroFilterConfig { cal_s: 0.0, ..c });
        let (mut sx, mut sy) = (0.0, 0.0);
        for k in 0..4000u64 {
            let x = (2.0 * PI * f * k as f64 / 1000.0).sin();
            let y = g.step([x, 0.0, 0.0], ms(k))[0];
            if k >= 2000 {
                sx += x * x;
                sy += y * y;
            }
        }
        (sy / sx).sqrt()
    }

    #[test]
    fn the_bias_of_a_still_gyro_is_learnt_in_the_window_and_subtracted() {
        let mut g = GyroConditioner::new(cfg());
        let bias = [0.01, -0.02, 0.005];
        let mut out = [0.0; 3];
        for k in 0..=2000u64 {
            // ±0.01 rad/s of noise-like wobble around the bias.
            let w = if k % 2 == 0 { 0.01 } else { -0.01 };
            out = g.step([bias[0] + w, bias[1] - w, bias[2]], ms(k));
        }
        match g.calibration() {
            Calibration::Done(b) => {
                for k in 0..3 {
                    assert!((b[k] - bias[k]).abs() < 1e-5, "{b:?}");
                }
            }
            Calibration::Running => panic!("still running"),
        }
        // After: the bias is gone from the output (the wobble remains).
        assert!((out[2]).abs() < 1e-5, "{out:?}");
        assert_eq!(g.restarts(), 0);
    }

    #[test]
    fn a_vehicle_moved_during_the_window_restarts_it() {
        let mut g = GyroConditioner::new(cfg());
        for k in 0..1500u64 {
            g.step([0.0; 3], ms(k));
        }
        // Picked up at 1.5 s: 0.3 rad/s for 0.1 s.
        for k in 1500..1600u64 {
            g.step([0.3, 0.0, 0.0], ms(k));
        }
        assert_eq!(g.calibration(), Calibration::Running);
        assert!(g.restarts() > 0);
        // Still again: done 2 s after the last restart (the window restarted at the first
        // still sample, 1600 ms).
        for k in 1600..3599u64 {
            g.step([0.001, 0.0, 0.0], ms(k));
        }
        assert_eq!(g.calibration(), Calibration::Running);
        g.step([0.001, 0.0, 0.0], ms(3600));
        assert!(matches!(g.calibration(), Calibration::Done(b) if (b[0] - 0.001).abs() < 1e-12));
        // A mean beyond cal_max_bias_rad_s never completes (a turntable, a broken gyro).
        let mut g = GyroConditioner::new(cfg());
        for k in 0..5000u64 {
            g.step([0.3, 0.0, 0.0], ms(k));
        }
        assert_eq!(g.calibration(), Calibration::Running);
    }

    #[test]
    fn the_low_pass_and_the_notch_have_their_design_gains() {
        let lpf = GyroFilterConfig {
            lpf_hz: Some(80.0),
            ..cfg()
        };
        // Butterworth: −3 dB at the cut-off, flat well below, −12 dB/octave above.
        assert!((gain(lpf, 80.0) - core::f64::consts::FRAC_1_SQRT_2).abs() < 0.01);
        assert!((gain(lpf, 5.0) - 1.0).abs() < 1e-3);
        assert!(gain(lpf, 320.0) < 0.08, "{}", gain(lpf, 320.0));
        let notch = GyroFilterConfig {
            notch_hz: Some(150.0),
            notch_bw_hz: 20.0,
            ..cfg()
        };
        assert!(gain(notch, 150.0) < 0.01, "{}", gain(notch, 150.0));
        assert!((gain(notch, 10.0) - 1.0).abs() < 1e-3);
        // Primed at the first sample: a constant rate passes with no start-up transient.
        let mut g = GyroConditioner::new(GyroFilterConfig { cal_s: 0.0, ..lpf });
        for k in 0..10u64 {
            let y = g.step([0.5, 0.0, -0.2], ms(k));
            assert!(
                (y[0] - 0.5).abs() < 1e-12 && (y[2] + 0.2).abs() < 1e-12,
                "{y:?}"
            );
        }
        // Non-finite samples pass untouched and do not poison the state.
        assert!(g.step([f64::NAN, 0.0, 0.0], ms(10))[0].is_nan());
        assert!((g.step([0.5, 0.0, -0.2], ms(11))[0] - 0.5).abs() < 1e-12);
    }
}
