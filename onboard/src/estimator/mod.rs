//! Attitude estimation, the "estimate" stage of the node's pipeline (sensors → estimate →
//! control, as in Crazyflie's `stabilizer.c`): raw IMU samples in, the air law's
//! [`AttitudeState`] (φ, θ, ψ and η̇) out. The node owns one [`Estimator`], so the filter the
//! hardware flies is the one the simulator flies.
//!
//! - [`complementary`]: gyro integration corrected by accelerometer tilt; what a real vehicle
//!   (and the simulator's realistic profiles) fly.
//! - [`mahony`]: quaternion filter with gyro-bias estimation and a thrust-aware accelerometer
//!   gate (docs/estimator.md compares the two under the simulator's realistic IMU model).
//! - [`ideal`]: passes through the exact attitude that only a simulator can provide
//!   ([`ImuSample::exact_attitude`]); the paper-comparison profile.
//!
//! Sans-IO: no allocation, no I/O, time passed in.

use core::time::Duration;

use serde::{Deserialize, Serialize};

use crate::backend::ImuSample;
use crate::law::AttitudeState;

pub mod complementary;
pub mod gyro_filter;
pub mod ideal;
pub mod mahony;

pub use complementary::ComplementaryFilter;
pub use ideal::IdealEstimator;
pub use mahony::{MahonyFilter, MahonyGains};

/// Standard gravity [m/s²], the bound the accelerometer rejection is checked against.
const STANDARD_GRAVITY: f64 = 9.81;

/// Which estimator the node runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum EstimatorKind {
    /// [`ComplementaryFilter`] on gyro and accelerometer: no bias estimate; what the
    /// simulator's named `lab`/`harsh` profiles fly (their pinned figures).
    Complementary,
    /// [`MahonyFilter`]: gyro + accelerometer with bias estimation and the thrust-aware gate.
    /// The default: under the realistic IMU model it halves the complementary filter's MAE ξ
    /// and cuts its tilt RMS two- to fivefold (docs/estimator.md).
    #[default]
    Mahony,
    /// [`IdealEstimator`]: the simulator's exact attitude; refused by backends without one.
    Ideal,
}

/// The estimator choice and its gains (the daemon's `[estimator]` table). Every key has a
/// default, so a config file may set any subset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Which estimator.
    pub kind: EstimatorKind,
    /// Complementary crossover in flight \[s\]: the accelerometer corrects gyro drift on this
    /// time scale, the gyro wins above 1/`tau_s`. Default 10 s: a multirotor's accelerometer
    /// reads the thrust axis, not gravity, so in flight it pulls every sustained tilt towards
    /// level on this time scale; at 0.5 s the lab profile crashed paper-15 and paper-18 (the
    /// sweep: `cargo run --release -p sim-link --example estimator_sweep`, docs/simulator.md).
    /// The price is drift: a gyro bias b leaves a tilt error up to b·τ (20 mrad for a calibrated
    /// 2 mrad/s). Range 0.01..=60 s.
    pub tau_s: f64,
    /// Complementary crossover while the motors are off \[s\]: on the ground the accelerometer
    /// does read gravity, so the estimate settles quickly to the true tilt before arming (the
    /// arming check reads it). Default 0.5 s. Range 0.01..=60 s.
    pub tau_ground_s: f64,
    /// Accelerometer gate of both filters [m/s²]: corrections are skipped while |‖f‖ − g|
    /// exceeds it, since then the specific force is manoeuvre, not gravity. Default 2 m/s².
    /// Range (0, 9.81): at g or above a free-fall reading (‖f‖ = 0) would pass as gravity.
    pub accel_reject: f64,
    /// The Mahony filter's gains (`[estimator.mahony]`; used when `kind = "mahony"`).
    pub mahony: MahonyGains,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            kind: EstimatorKind::Mahony,
            tau_s: 10.0,
            tau_ground_s: 0.5,
            accel_reject: 2.0,
            mahony: MahonyGains::default(),
        }
    }
}

impl EstimatorConfig {
    /// The complementary filter with the default gains.
    pub fn complementary() -> Self {
        Self {
            kind: EstimatorKind::Complementary,
            ..Self::default()
        }
    }

    /// The paper-comparison choice: the simulator's exact attitude, default gains kept.
    pub fn ideal() -> Self {
        Self {
            kind: EstimatorKind::Ideal,
            ..Self::default()
        }
    }

    /// Checks the gains' ranges (also for `ideal`, so switching kind cannot expose a bad
    /// value); the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        for (key, v) in [("tau_s", self.tau_s), ("tau_ground_s", self.tau_ground_s)] {
            if !(v.is_finite() && (0.01..=60.0).contains(&v)) {
                return Err(format!("estimator.{key} = {v}: expected 0.01..=60 s"));
            }
        }
        if !(self.accel_reject.is_finite()
            && self.accel_reject > 0.0
            && self.accel_reject < STANDARD_GRAVITY)
        {
            return Err(format!(
                "estimator.accel_reject = {}: expected 0 < value < 9.81 m/s²",
                self.accel_reject
            ));
        }
        self.mahony.validate()
    }
}

/// Why a sample produced no attitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EstimatorError {
    /// The `ideal` estimator got a sample without an exact attitude (a real IMU backend).
    #[error(
        "estimator `ideal` needs the exact attitude only a simulator provides; this IMU sample has none (use `complementary`)"
    )]
    NoExactAttitude,
}

/// The attitude estimator a node owns.
#[derive(Debug, Clone)]
pub enum Estimator {
    /// Gyro + accelerometer.
    Complementary(ComplementaryFilter),
    /// Mahony quaternion filter.
    Mahony(MahonyFilter),
    /// Exact attitude pass-through.
    Ideal(IdealEstimator),
}

impl Estimator {
    /// A fresh estimator; `gravity` [m/s²] is the vehicle's (the accelerometer gate's reference).
    pub fn new(cfg: &EstimatorConfig, gravity: f64) -> Self {
        match cfg.kind {
            EstimatorKind::Complementary => Estimator::Complementary(
                ComplementaryFilter::new(cfg.tau_s, cfg.accel_reject, gravity)
                    .with_ground_tau(cfg.tau_ground_s),
            ),
            EstimatorKind::Mahony => {
                Estimator::Mahony(MahonyFilter::new(cfg.mahony, cfg.accel_reject, gravity))
            }
            EstimatorKind::Ideal => Estimator::Ideal(IdealEstimator),
        }
    }

    /// Which kind this is.
    pub fn kind(&self) -> EstimatorKind {
        match self {
            Estimator::Complementary(_) => EstimatorKind::Complementary,
            Estimator::Mahony(_) => EstimatorKind::Mahony,
            Estimator::Ideal(_) => EstimatorKind::Ideal,
        }
    }

    /// Tells the estimator whether the motors are running: a complementary filter trusts the
    /// accelerometer more on the ground, where it reads gravity, than in flight.
    pub fn set_flying(&mut self, flying: bool) {
        match self {
            Estimator::Complementary(f) => f.set_flying(flying),
            Estimator::Mahony(f) => f.set_flying(flying),
            Estimator::Ideal(_) => {}
        }
    }

    /// The sines and cosines of the last estimate's φ, θ if the filter keeps them (the
    /// complementary filter does, for its next step), so the node need not take them again.
    pub fn trig(&self) -> Option<EulerTrig> {
        match self {
            Estimator::Complementary(f) => Some(f.trig()),
            Estimator::Mahony(_) | Estimator::Ideal(_) => None,
        }
    }

    /// Consumes one sample taken at (or consumed at) `now`, returns the attitude at it.
    pub fn update(
        &mut self,
        imu: &ImuSample,
        now: Duration,
    ) -> Result<AttitudeState, EstimatorError> {
        match self {
            Estimator::Complementary(f) => Ok(f.update(imu, now)),
            Estimator::Mahony(f) => Ok(f.update(imu, now)),
            Estimator::Ideal(i) => i.update(imu),
        }
    }
}

/// Largest |θ| \[rad\] [`euler_rates`] evaluates at (88.8°): keeps the result finite at the
/// ZYX singularity θ = ±π/2 (paper Assumption 1), where Euler rates mean nothing anyway.
pub const EULER_RATES_MAX_THETA: f64 = 1.55;

/// η̇ = W⁻¹(φ, θ) ω: body rates ω = (p, q, r) [rad/s] (FRD) to ZYX Euler rates (φ̇, θ̇, ψ̇)
/// [rad/s], the paper's W inverted in closed form. θ \[rad\] is clamped to
/// ±[`EULER_RATES_MAX_THETA`]; below that the map is exact. The one copy in the workspace (the
/// estimator and sim-link's plant both use it).
#[inline]
pub fn euler_rates(phi: f64, theta: f64, omega: [f64; 3]) -> [f64; 3] {
    EulerTrig::new(phi, theta).rates(omega)
}

/// The sines and cosines [`euler_rates`] takes of φ and θ \[rad\], kept with the angles they
/// belong to: a filter whose next step starts from the attitude it just output reuses them
/// instead of calling `sin_cos` twice more (the same values, so the same bits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerTrig {
    phi: f64,
    theta: f64,
    sp: f64,
    cp: f64,
    st: f64,
    ct: f64,
}

impl EulerTrig {
    /// sin, cos of `phi` and of `theta` clamped to ±[`EULER_RATES_MAX_THETA`].
    #[inline]
    pub fn new(phi: f64, theta: f64) -> Self {
        let (sp, cp) = phi.sin_cos();
        let (st, ct) = theta
            .clamp(-EULER_RATES_MAX_THETA, EULER_RATES_MAX_THETA)
            .sin_cos();
        Self {
            phi,
            theta,
            sp,
            cp,
            st,
            ct,
        }
    }

    /// `self` if it was made of exactly these angles (bit for bit), else a new one.
    #[inline]
    pub fn reuse_for(self, phi: f64, theta: f64) -> Self {
        if self.phi.to_bits() == phi.to_bits() && self.theta.to_bits() == theta.to_bits() {
            self
        } else {
            Self::new(phi, theta)
        }
    }

    /// `known` if it was made of exactly these angles, else a new one: how a consumer takes the
    /// tick's trigonometry handed down to it without trusting that it matches.
    #[inline]
    pub fn known_or_new(known: Option<Self>, phi: f64, theta: f64) -> Self {
        match known {
            Some(t) => t.reuse_for(phi, theta),
            None => Self::new(phi, theta),
        }
    }

    /// ((sin φ, cos φ), (sin θ, cos θ)) of θ itself, not clamped: the stored values inside
    /// ±[`EULER_RATES_MAX_THETA`] (where the clamp changes nothing), else computed. What a
    /// rotation by the estimate (R(φ, θ, ψ), the thrust axis) takes, bit for bit
    /// `phi.sin_cos()` and `theta.sin_cos()`.
    #[inline]
    pub fn tilt_sin_cos(&self) -> ((f64, f64), (f64, f64)) {
        let theta = if self.theta.abs() <= EULER_RATES_MAX_THETA {
            (self.st, self.ct)
        } else {
            self.theta.sin_cos()
        };
        ((self.sp, self.cp), theta)
    }

    /// The angles (φ, θ) \[rad\] these are of, θ as given (before the clamp).
    #[inline]
    pub fn angles(&self) -> (f64, f64) {
        (self.phi, self.theta)
    }

    /// ((sin φ, cos φ), (sin θ, cos θ)), θ clamped to ±[`EULER_RATES_MAX_THETA`] (so of θ
    /// itself only inside that range).
    #[inline]
    pub fn sin_cos(&self) -> ((f64, f64), (f64, f64)) {
        ((self.sp, self.cp), (self.st, self.ct))
    }

    /// [`euler_rates`] at these angles.
    #[inline]
    pub fn rates(&self, omega: [f64; 3]) -> [f64; 3] {
        let (sp, cp, st, ct) = (self.sp, self.cp, self.st, self.ct);
        let [p, q, r] = omega;
        let qr = sp * q + cp * r;
        [p + st / ct * qr, cp * q - sp * r, qr / ct]
    }
}

/// sin, cos of a heading ψ \[rad\], kept with it: the node's tick takes them once for the two
/// stages that rotate by the estimate's heading (the supervisor's horizontal velocity, the thrust
/// ratio's body-to-world rotation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingTrig {
    psi: f64,
    s: f64,
    c: f64,
}

impl HeadingTrig {
    /// sin, cos of `psi`.
    #[inline]
    pub fn new(psi: f64) -> Self {
        let (s, c) = psi.sin_cos();
        Self { psi, s, c }
    }

    /// `known` if it was made of exactly this heading (bit for bit), else a new one.
    #[inline]
    pub fn known_or_new(known: Option<Self>, psi: f64) -> Self {
        match known {
            Some(h) if h.psi.to_bits() == psi.to_bits() => h,
            _ => Self::new(psi),
        }
    }

    /// The heading ψ \[rad\] these are of.
    #[inline]
    pub fn psi(&self) -> f64 {
        self.psi
    }

    /// (sin ψ, cos ψ), bit for bit `psi.sin_cos()`.
    #[inline]
    pub fn sin_cos(&self) -> (f64, f64) {
        (self.s, self.c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// W(φ, θ) η̇ (the forward map), to check the inverse against.
    fn w_times(phi: f64, theta: f64, eta_dot: [f64; 3]) -> [f64; 3] {
        let (sp, cp) = phi.sin_cos();
        let (st, ct) = theta.sin_cos();
        let [a, b, c] = eta_dot;
        [a - st * c, cp * b + ct * sp * c, -sp * b + ct * cp * c]
    }

    /// What the node's consumers take from the tick's trigonometry is exactly what they took
    /// before: `sin_cos` of φ and of θ itself, also beyond the rates' clamp (1.56 rad, π/2, −2)
    /// and for a non-finite θ; a `known` of other angles is not used.
    #[test]
    fn tilt_sin_cos_is_sin_cos_of_the_angles_bit_for_bit() {
        let bits = |((a, b), (c, d)): ((f64, f64), (f64, f64))| [a, b, c, d].map(f64::to_bits);
        let thetas = [
            0.0,
            -0.3,
            1.55,
            -1.55,
            1.56,
            core::f64::consts::FRAC_PI_2,
            -2.0,
        ];
        for phi in [0.0_f64, 0.2, -1.1, 3.0] {
            for theta in thetas.into_iter().chain([f64::NAN]) {
                let want = bits((phi.sin_cos(), theta.sin_cos()));
                assert_eq!(bits(EulerTrig::new(phi, theta).tilt_sin_cos()), want);
                let other = Some(EulerTrig::new(phi + 0.1, 0.0));
                let known = EulerTrig::known_or_new(other, phi, theta);
                assert_eq!(bits(known.tilt_sin_cos()), want, "φ {phi} θ {theta}");
            }
        }
    }

    #[test]
    fn euler_rates_invert_w_and_equal_body_rates_when_level() {
        assert_eq!(euler_rates(0.0, 0.0, [0.1, 0.2, 0.3]), [0.1, 0.2, 0.3]);
        let (phi, theta) = (0.4, -0.7);
        let eta_dot = [0.3, -1.2, 2.5];
        let back = euler_rates(phi, theta, w_times(phi, theta, eta_dot));
        for (b, e) in back.iter().zip(eta_dot) {
            assert!((b - e).abs() < 1e-12, "{back:?}");
        }
        // At the singularity the clamp keeps the result finite.
        assert!(
            euler_rates(0.1, core::f64::consts::FRAC_PI_2, [0.0, 1.0, 1.0])
                .iter()
                .all(|v| v.is_finite())
        );
    }

    #[test]
    fn config_defaults_are_mahony_and_valid_and_bad_gains_are_named() {
        let c = EstimatorConfig::default();
        assert_eq!(c.kind, EstimatorKind::Mahony);
        assert_eq!(
            EstimatorConfig::complementary().kind,
            EstimatorKind::Complementary
        );
        assert_eq!(c.validate(), Ok(()));
        assert_eq!(EstimatorConfig::ideal().validate(), Ok(()));
        for bad in [0.0, 0.005, 61.0, f64::NAN] {
            let e = EstimatorConfig { tau_s: bad, ..c }.validate().unwrap_err();
            assert!(e.contains("estimator.tau_s"), "{e}");
        }
        for bad in [0.0, -1.0, 9.81, f64::INFINITY] {
            let e = EstimatorConfig {
                accel_reject: bad,
                ..c
            }
            .validate()
            .unwrap_err();
            assert!(e.contains("estimator.accel_reject"), "{e}");
        }
    }

    #[test]
    fn toml_table_parses_and_rejects_unknown_keys_and_kinds() {
        let c: EstimatorConfig = toml::from_str("kind = \"ideal\"\ntau_s = 2.0").expect("parses");
        assert_eq!(c.kind, EstimatorKind::Ideal);
        assert_eq!(c.tau_s, 2.0);
        assert_eq!(c.accel_reject, 2.0);
        assert!(toml::from_str::<EstimatorConfig>("tau = 1.0").is_err());
        assert!(toml::from_str::<EstimatorConfig>("kind = \"ekf\"").is_err());
        let m: EstimatorConfig =
            toml::from_str("kind = \"mahony\"\n[mahony]\nki = 0.04").expect("parses");
        assert_eq!(
            (m.kind, m.mahony.ki, m.mahony.kp),
            (EstimatorKind::Mahony, 0.04, 0.05)
        );
        assert!(toml::from_str::<EstimatorConfig>("[mahony]\nkd = 1.0").is_err());
        let bad = EstimatorConfig {
            mahony: MahonyGains {
                kp: 30.0,
                ..MahonyGains::default()
            },
            ..EstimatorConfig::default()
        };
        assert!(bad.validate().unwrap_err().contains("estimator.mahony.kp"));
    }

    #[test]
    fn new_builds_the_configured_kind() {
        let g = 9.81;
        assert_eq!(
            Estimator::new(&EstimatorConfig::complementary(), g).kind(),
            EstimatorKind::Complementary
        );
        assert_eq!(
            Estimator::new(&EstimatorConfig::ideal(), g).kind(),
            EstimatorKind::Ideal
        );
        assert_eq!(
            Estimator::new(&EstimatorConfig::default(), g).kind(),
            EstimatorKind::Mahony
        );
    }
}
