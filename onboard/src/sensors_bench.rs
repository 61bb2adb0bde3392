//! `onboard sensors`: the IMU as the flight loop would see it, printed for a builder checking
//! axis signs and sample timing before the first arming (docs/deploy.md, "IMU: IIO, axes and the sensors bench").
//!
//! Each line: samples per second, duplicates (a vector identical to the previous one: the sensor
//! is slower than the read rate or stuck), read faults, the gap between samples (min/mean/max),
//! body rates p, q, r [°/s], specific force [m/s²] and |f|, and the estimator's φ, θ, ψ [°].
//! Checks: level and still → φ ≈ θ ≈ 0, f ≈ (0, 0, −9.8); nose up → θ grows and q > 0 while
//! moving; right side down → φ grows and p > 0; nose right → r > 0.

use std::io::Write;
use std::time::{Duration, Instant};

use crate::config::{BackendKind, Config};
use crate::estimator::Estimator;
use crate::rt::clock::monotonic_now;

/// Runs for `seconds`, printing a line every `every` seconds; reads at the loop rate.
pub fn run(cfg: &Config, seconds: f64, every: f64, out: &mut dyn Write) -> Result<(), String> {
    if cfg.imu.backend != BackendKind::Linux {
        return Err(
            "sensors reads the Linux IIO IMU: set imu.backend = \"linux\" in the config".into(),
        );
    }
    if !(seconds.is_finite() && seconds > 0.0 && every.is_finite() && every > 0.0) {
        return Err("--seconds and --every must be positive".into());
    }
    let mut imu = cfg.open_linux_imu()?;
    let shutdown = common::signals::Shutdown::install()
        .map_err(|e| format!("cannot install signal handlers: {e}"))?;
    let mut est = Estimator::new(
        &cfg.estimator,
        crate::vehicle::VehicleParams::paper().gravity,
    );
    let period = Duration::from_nanos(1_000_000_000 / u64::from(cfg.rt_loop.rate_hz));
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut w = Window::default();
    let mut next_print = Instant::now() + Duration::from_secs_f64(every);
    let _ = writeln!(
        out,
        "sensors: axes {:?}; columns: rate [Hz] dup faults | gap min/mean/max [ms] | p q r [°/s] | f [m/s²] |f| | φ θ ψ [°]",
        cfg.linux.imu_axes
    );
    while Instant::now() < end && !shutdown.requested() {
        let now = monotonic_now();
        if let Some(s) = imu.read(now) {
            w.add(&s);
            if let Ok(a) = est.update(&s, now) {
                w.att = [a.phi, a.theta, a.psi];
            }
        }
        if Instant::now() >= next_print {
            let _ = writeln!(out, "{}", w.line(every, imu.faults()));
            w = Window {
                att: w.att,
                prev: w.prev,
                ..Window::default()
            };
            next_print += Duration::from_secs_f64(every);
        }
        std::thread::sleep(period);
    }
    Ok(())
}

/// One printing window's statistics.
#[derive(Debug, Default)]
struct Window {
    n: u64,
    dup: u64,
    gap_min: Option<Duration>,
    gap_max: Duration,
    gap_sum: Duration,
    gaps: u64,
    prev: Option<crate::backend::ImuSample>,
    gyro: [f64; 3],
    accel: [f64; 3],
    att: [f64; 3],
}

impl Window {
    fn add(&mut self, s: &crate::backend::ImuSample) {
        if let Some(p) = self.prev {
            if p.gyro == s.gyro && p.accel == s.accel {
                self.dup += 1;
            }
            let gap = s.at.saturating_sub(p.at);
            self.gap_min = Some(self.gap_min.map_or(gap, |m| m.min(gap)));
            self.gap_max = self.gap_max.max(gap);
            self.gap_sum += gap;
            self.gaps += 1;
        }
        self.n += 1;
        self.gyro = s.gyro;
        self.accel = s.accel;
        self.prev = Some(*s);
    }

    fn line(&self, every: f64, faults: u64) -> String {
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        let deg = |r: f64| r.to_degrees();
        let a = self.accel;
        format!(
            "{:6.0} Hz dup {:4} faults {} | gap {:.2}/{:.2}/{:.2} ms | p {:+7.2} q {:+7.2} r {:+7.2} | f {:+6.2} {:+6.2} {:+6.2} |f| {:5.2} | φ {:+6.1} θ {:+6.1} ψ {:+6.1}",
            self.n as f64 / every,
            self.dup,
            faults,
            ms(self.gap_min.unwrap_or_default()),
            if self.gaps > 0 {
                ms(self.gap_sum) / self.gaps as f64
            } else {
                0.0
            },
            ms(self.gap_max),
            deg(self.gyro[0]),
            deg(self.gyro[1]),
            deg(self.gyro[2]),
            a[0],
            a[1],
            a[2],
            (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt(),
            deg(self.att[0]),
            deg(self.att[1]),
            deg(self.att[2]),
        )
    }
}
