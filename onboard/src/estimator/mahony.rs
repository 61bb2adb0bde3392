//! Mahony attitude filter (Mahony, Hamel & Pflimlin 2008, "explicit complementary filter"):
//! a unit quaternion driven by the bias-corrected gyro, pulled towards the accelerometer's
//! vertical by a proportional term and de-biased by an integral one. Allocation-free; time
//! passed in.
//!
//! Over [`super::complementary`] it adds:
//! - **gyro-bias estimation**: the integral term learns the roll/pitch-axis bias the
//!   accelerometer makes observable (yaw is not: no magnetometer; the ground closes ψ from
//!   motion capture), so a bias no longer leaves a standing tilt error b·τ;
//! - **a thrust-aware accelerometer fade** (see [`MahonyGains::tilt_gate_rad`]).
//!
//! Why a fade with the estimated tilt and not a subtraction of the commanded collective: with
//! the rotors' thrust along body −z, in flight the accelerometer reads f ≈ (0, 0, −T/m) + drag
//! whatever the tilt; removing the thrust's known contribution leaves only rotor/body drag, no
//! gravity to level with. What the thrust does tell is that a tilted vehicle under thrust
//! accelerates horizontally, so a reading along body −z at an estimated tilt α is explained
//! by that acceleration, not by an attitude error of α (under thrust the innovation angle is
//! the estimated tilt). In flight the correction is therefore faded linearly to zero as the
//! estimated tilt grows to `tilt_gate_rad`, with a slow `kp` (the reading is gravity only on
//! average over a position-held flight) and the bias-corrected gyro carrying the attitude
//! through a manoeuvre. On the ground the fade is off (the reading is gravity) and faster gains
//! level the estimate and learn the bias before arming. The |‖f‖ − g| gate of the
//! complementary filter stays: it catches vertical acceleration and shocks. The measurements
//! behind the defaults are in docs/estimator.md.

use core::time::Duration;

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::complementary::{MAX_STEP_S, accel_tilt};
use super::euler_rates;
use crate::backend::ImuSample;
use crate::law::AttitudeState;

/// The Mahony filter's gains (the `[estimator.mahony]` table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MahonyGains {
    /// Proportional gain in flight [rad/s per unit error] (1/kp is the levelling time constant
    /// near hover). Default 0.05 (20 s: in flight the accelerometer is right only on
    /// average; 0.1 flew the paper scenarios ~30 % worse, docs/estimator.md). Range 0..=20.
    pub kp: f64,
    /// Proportional gain with the motors off [rad/s]: the accelerometer reads gravity, so the
    /// estimate levels fast before arming. Default 2 (0.5 s). Range 0..=20.
    pub kp_ground: f64,
    /// Integral (bias) gain in flight [rad/s² per unit error]; 0 freezes the bias learnt on the
    /// ground. Default 0.02 (with kp 0.05: ωn 0.14 rad/s, a 44 s period, slower than any
    /// manoeuvre). Range 0..=10.
    pub ki: f64,
    /// Integral (bias) gain with the motors off [rad/s²]: with `kp_ground` it sets how fast the
    /// roll/pitch bias is learnt before arming (ωn = √ki_ground). Default 1 (critically damped
    /// with kp_ground 2: settled in ~5 s). Range 0..=10.
    pub ki_ground: f64,
    /// Largest learnt bias per axis [rad/s]: bounds the integral against wind-up during long
    /// manoeuvres. Default 0.1 rad/s (5.7 °/s; a MEMS gyro's uncalibrated bias is ~1 °/s).
    /// Range 0..=1.
    pub bias_max_rad_s: f64,
    /// In-flight tilt fade [rad]: the accelerometer's correction falls linearly from full
    /// weight with the estimate level to none at this estimated tilt. Default π/2 (a 20° tilt
    /// keeps 78 % of the weight): in the lockstep a tight gate (0.25–0.4 rad) held a 20° tilt
    /// better open loop but flew the paper scenarios worse and seed-dependent (2–11 mm MAE ξ
    /// against 3.7–4.2 mm, docs/estimator.md). Range (0, π/2].
    pub tilt_gate_rad: f64,
}

impl Default for MahonyGains {
    fn default() -> Self {
        Self {
            kp: 0.05,
            kp_ground: 2.0,
            ki: 0.02,
            ki_ground: 1.0,
            bias_max_rad_s: 0.1,
            tilt_gate_rad: core::f64::consts::FRAC_PI_2,
        }
    }
}

impl MahonyGains {
    /// Checks every gain's range; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        let check = |key: &str, v: f64, lo: f64, hi: f64, unit: &str| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!(
                    "estimator.mahony.{key} = {v}: expected {lo}..={hi} {unit}"
                ))
            }
        };
        check("kp", self.kp, 0.0, 20.0, "rad/s")?;
        check("kp_ground", self.kp_ground, 0.0, 20.0, "rad/s")?;
        check("ki", self.ki, 0.0, 10.0, "rad/s²")?;
        check("ki_ground", self.ki_ground, 0.0, 10.0, "rad/s²")?;
        check("bias_max_rad_s", self.bias_max_rad_s, 0.0, 1.0, "rad/s")?;
        if !(self.tilt_gate_rad.is_finite()
            && self.tilt_gate_rad > 0.0
            && self.tilt_gate_rad <= core::f64::consts::FRAC_PI_2)
        {
            return Err(format!(
                "estimator.mahony.tilt_gate_rad = {}: expected 0 < value <= π/2 rad",
                self.tilt_gate_rad
            ));
        }
        Ok(())
    }
}

/// Filter state: attitude quaternion (body FRD → NED) and gyro bias.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MahonyFilter {
    gains: MahonyGains,
    /// Accelerometer corrections are skipped when |‖f‖ − g| exceeds this [m/s²].
    accel_reject: f64,
    /// g [m/s²].
    gravity: f64,
    flying: bool,
    q: UnitQuaternion<f64>,
    /// Estimated gyro bias (p, q, r) [rad/s], subtracted from every reading.
    bias: Vector3<f64>,
    initialised: bool,
    last_update: Option<Duration>,
    last_out: AttitudeState,
}

impl MahonyFilter {
    /// New filter; `accel_reject` [m/s²] and `gravity` [m/s²] as for the complementary filter.
    /// The first sample initialises φ, θ from the accelerometer.
    pub fn new(gains: MahonyGains, accel_reject: f64, gravity: f64) -> Self {
        Self {
            gains,
            accel_reject,
            gravity,
            flying: false,
            q: UnitQuaternion::identity(),
            bias: Vector3::zeros(),
            initialised: false,
            last_update: None,
            last_out: AttitudeState::default(),
        }
    }

    /// Selects the in-flight gains and gate (`true`) or the ground ones (`false`).
    pub fn set_flying(&mut self, flying: bool) {
        self.flying = flying;
    }

    /// Forces the estimate to `euler` (φ, θ, ψ \[rad\]); the accelerometer initialisation is
    /// skipped. For tests and for a known start attitude.
    pub fn reset_to(&mut self, euler: [f64; 3]) {
        self.q = UnitQuaternion::from_euler_angles(euler[0], euler[1], euler[2]);
        self.initialised = true;
    }

    /// Current gyro-bias estimate (p, q, r) [rad/s].
    pub fn bias(&self) -> [f64; 3] {
        self.bias.into()
    }

    /// One sample consumed at `now`: integrates over the time since the previous update (zero
    /// for the first, at most [`MAX_STEP_S`]).
    pub fn update(&mut self, imu: &ImuSample, now: Duration) -> AttitudeState {
        let dt = self
            .last_update
            .map_or(0.0, |t| now.saturating_sub(t).as_secs_f64());
        self.last_update = Some(now);
        self.step(imu.gyro, imu.accel, dt)
    }

    /// Advances by `dt` \[s\] with body rates `gyro` [rad/s] and specific force `accel` [m/s²],
    /// both FRD. A sample with a non-finite value is ignored (the previous output returned).
    pub fn step(&mut self, gyro: [f64; 3], accel: [f64; 3], dt: f64) -> AttitudeState {
        if !gyro.iter().chain(&accel).all(|v| v.is_finite()) {
            return self.last_out;
        }
        if !self.initialised {
            if let Some((phi, theta)) = accel_tilt(accel) {
                self.q = UnitQuaternion::from_euler_angles(phi, theta, 0.0);
            }
            self.initialised = true;
        }
        let dt = if dt.is_finite() {
            dt.clamp(0.0, MAX_STEP_S)
        } else {
            0.0
        };
        let omega = Vector3::from(gyro) - self.bias;
        let f = Vector3::from(accel);
        let norm = f.norm();
        let mut correction = Vector3::zeros();
        if norm > 1e-3 && (norm - self.gravity).abs() <= self.accel_reject {
            let measured = f / norm;
            // The specific force a vehicle at rest at the estimated attitude reads: body −z of
            // the world's vertical.
            let predicted = self.q.inverse_transform_vector(&-Vector3::z());
            let err = measured.cross(&predicted);
            let g = &self.gains;
            let (kp, ki, weight) = if self.flying {
                // The estimated tilt: the angle between body −z and the estimated vertical.
                // Under thrust it is the innovation angle without the accelerometer's noise
                // (weighting by the noisy angle itself would weight samples by their noise).
                let tilt = (-predicted.z).clamp(-1.0, 1.0).acos();
                (g.kp, g.ki, (1.0 - tilt / g.tilt_gate_rad).max(0.0))
            } else {
                (g.kp_ground, g.ki_ground, 1.0)
            };
            if weight > 0.0 {
                let e = err * weight;
                let max = g.bias_max_rad_s;
                self.bias = (self.bias - e * (ki * dt)).map(|b| b.clamp(-max, max));
                correction = e * kp;
            }
        }
        // q̇ = ½ q ⊗ (0, ω + kp·e), integrated exactly for a constant rate over dt.
        let w = omega + correction;
        let dq = UnitQuaternion::from_scaled_axis(w * dt);
        self.q = UnitQuaternion::new_normalize((self.q * dq).into_inner());
        let (phi, theta, psi) = self.q.euler_angles();
        let [phi_rate, theta_rate, psi_rate] = euler_rates(phi, theta, omega.into());
        self.last_out = AttitudeState {
            phi,
            theta,
            psi,
            phi_rate,
            theta_rate,
            psi_rate,
        };
        self.last_out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;
    const DT: f64 = 0.001;

    fn gravity_reading(phi: f64, theta: f64) -> [f64; 3] {
        [
            G * theta.sin(),
            -G * phi.sin() * theta.cos(),
            -G * phi.cos() * theta.cos(),
        ]
    }

    fn filter() -> MahonyFilter {
        MahonyFilter::new(MahonyGains::default(), 2.0, G)
    }

    #[test]
    fn first_sample_initialises_tilt_from_gravity() {
        let a = filter().step([0.0; 3], gravity_reading(0.2, -0.1), DT);
        assert!((a.phi - 0.2).abs() < 1e-12 && (a.theta + 0.1).abs() < 1e-12);
        assert!(a.psi.abs() < 1e-12);
    }

    #[test]
    fn levels_on_the_ground_at_kp_ground() {
        // Without the integral the ground loop is first order at kp_ground = 2 /s.
        let mut f = MahonyFilter::new(
            MahonyGains {
                ki_ground: 0.0,
                ..MahonyGains::default()
            },
            2.0,
            G,
        );
        f.reset_to([0.3, -0.2, 0.0]);
        let mut est = AttitudeState::default();
        for _ in 0..500 {
            est = f.step([0.0; 3], gravity_reading(0.0, 0.0), DT);
        }
        // 0.5 s: about e^-1 of the 0.36 rad error left (the error is sin-shaped, so slightly
        // less than e^-1): measured φ 0.111, θ −0.074.
        assert!((est.phi - 0.111).abs() < 0.005, "phi {}", est.phi);
        assert!((est.theta + 0.074).abs() < 0.005, "theta {}", est.theta);
    }

    #[test]
    fn learns_a_roll_and_pitch_gyro_bias_at_rest() {
        let mut f = filter();
        let _ = f.step([0.0; 3], gravity_reading(0.1, 0.0), DT);
        let bias = [0.01, -0.02, 0.0];
        let mut est = AttitudeState::default();
        for _ in 0..10_000 {
            est = f.step(bias, gravity_reading(0.1, 0.0), DT);
        }
        // On the ground kp 2, ki 1: critically damped at ωn = 1 rad/s, so after 10 s
        // (1 + 10)·e^-10 = 0.05 % of the error is left. What is learnt is the bias's part
        // perpendicular to gravity (the accelerometer cannot see a rotation about the vertical):
        // with d the body-frame vertical, b − (b·d)d = (0.01, −0.0198, 0.0020).
        let d = [0.0, -(0.1f64).sin(), -(0.1f64).cos()];
        let along: f64 = bias.iter().zip(d).map(|(b, d)| b * d).sum();
        let b = f.bias();
        for k in 0..3 {
            let want = bias[k] - along * d[k];
            assert!((b[k] - want).abs() < 2e-5, "{b:?}");
        }
        assert!((est.phi - 0.1).abs() < 2e-5, "phi {}", est.phi);
        assert!(est.theta.abs() < 2e-5, "theta {}", est.theta);
    }

    #[test]
    fn holds_a_tilt_under_thrust_in_flight_where_the_accelerometer_reads_body_z() {
        // True attitude 20° roll held, altitude held: the accelerometer reads the thrust,
        // (0, 0, −g/cos 20°), 0.63 m/s² above g, inside the 2 m/s² magnitude gate.
        let tilt = 20f64.to_radians();
        let thrust = [0.0, 0.0, -G / tilt.cos()];
        let run = |gate: f64| {
            let mut f = MahonyFilter::new(
                MahonyGains {
                    tilt_gate_rad: gate,
                    ..MahonyGains::default()
                },
                2.0,
                G,
            );
            f.set_flying(true);
            f.reset_to([tilt, 0.0, 0.0]);
            (0..1000)
                .map(|_| f.step([0.0; 3], thrust, DT))
                .last()
                .expect("stepped")
                .phi
        };
        // A 0.4 rad gate: 13 % weight at 20°, so kp 0.05 pulls ~0.15° in 1 s (measured
        // 19.85°, the integral adding a little); the default π/2 (78 % weight) 19.10°; past a
        // 0.3 rad gate nothing pulls. The complementary filter at the τ = 0.5 s
        // is at 2.7° by then.
        let deg = |r: f64| r.to_degrees();
        assert!((deg(run(0.4)) - 19.85).abs() < 0.03, "{}", deg(run(0.4)));
        let ungated = deg(run(core::f64::consts::FRAC_PI_2));
        assert!((ungated - 19.10).abs() < 0.03, "{ungated}");
        assert!((run(0.3) - tilt).abs() < 1e-12);
    }

    #[test]
    fn corrects_near_hover_in_flight_with_a_weight_that_falls_with_the_angle() {
        let settle = |err: f64| {
            let mut f = MahonyFilter::new(
                MahonyGains {
                    ki: 0.0,
                    tilt_gate_rad: 0.1,
                    ..MahonyGains::default()
                },
                2.0,
                G,
            );
            f.set_flying(true);
            f.reset_to([err, 0.0, 0.0]);
            (0..1000)
                .map(|_| f.step([0.0; 3], gravity_reading(0.0, 0.0), DT))
                .last()
                .expect("stepped")
                .phi
        };
        // 0.02 rad error, gate 0.1 (weight 0.8 rising towards 1): kp 0.05 for 1 s leaves 96 %
        // (measured 0.01921).
        let small = settle(0.02);
        assert!((small - 0.01921).abs() < 1e-4, "{small}");
        // At the gate nothing happens.
        assert!((settle(0.1) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn rejects_a_reading_far_from_g_and_tracks_the_gyro() {
        let mut f = filter();
        let _ = f.step([0.0; 3], gravity_reading(0.0, 0.0), DT);
        for _ in 0..100 {
            let _ = f.step([1.0, 0.0, 0.0], [0.0, 0.0, -20.0], DT);
        }
        let e = f.step([0.0; 3], [0.0, 0.0, -20.0], 0.0);
        assert!((e.phi - 0.1).abs() < 1e-9, "phi {}", e.phi);
        assert_eq!(e.phi_rate, 0.0);
    }

    #[test]
    fn tracks_a_constant_yaw_rate_and_reports_bias_corrected_rates() {
        let mut f = filter();
        let mut est = AttitudeState::default();
        for _ in 0..4000 {
            est = f.step([0.0, 0.0, 1.0], gravity_reading(0.0, 0.0), DT);
        }
        let want = 4.0 - core::f64::consts::TAU;
        assert!((est.psi - want).abs() < 1e-9, "psi {}", est.psi);
        assert!(est.phi.abs() < 1e-9 && est.theta.abs() < 1e-9);
        assert!((est.psi_rate - 1.0).abs() < 1e-12);
    }

    #[test]
    fn is_deterministic_ignores_non_finite_samples_and_caps_a_long_gap() {
        let run = || {
            let mut f = filter();
            (0..2000u64)
                .map(|k| {
                    let t = k as f64 * DT;
                    let s = ImuSample {
                        at: Duration::from_millis(k),
                        gyro: [0.3 * (3.0 * t).sin(), 0.2 * (2.0 * t).cos(), 0.1],
                        accel: gravity_reading(0.1 * (3.0 * t).cos(), 0.05 * t.sin()),
                        exact_attitude: None,
                    };
                    f.update(&s, s.at)
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
        let mut f = filter();
        let good = f.step([0.1, 0.0, 0.0], gravity_reading(0.1, 0.0), DT);
        assert_eq!(f.step([f64::NAN, 0.0, 0.0], [0.0, 0.0, -G], DT), good);
        let mut f = filter();
        let _ = f.step([0.0; 3], gravity_reading(0.0, 0.0), 0.0);
        let e = f.step([1.0, 0.0, 0.0], [0.0, 0.0, -20.0], 3.0);
        assert!((e.phi - MAX_STEP_S).abs() < 1e-12, "phi {}", e.phi);
    }

    #[test]
    fn gains_out_of_range_are_named() {
        assert_eq!(MahonyGains::default().validate(), Ok(()));
        for (g, key) in [
            (
                MahonyGains {
                    kp: -1.0,
                    ..MahonyGains::default()
                },
                "kp",
            ),
            (
                MahonyGains {
                    ki: f64::NAN,
                    ..MahonyGains::default()
                },
                "ki",
            ),
            (
                MahonyGains {
                    tilt_gate_rad: 0.0,
                    ..MahonyGains::default()
                },
                "tilt_gate_rad",
            ),
        ] {
            let e = g.validate().unwrap_err();
            assert!(e.contains(&format!("estimator.mahony.{key}")), "{e}");
        }
    }
}
