//! Motor-lag compensation: the air law (9) is fed the attitude in coordinates where the part of the
//! motor lag beyond what the law tolerates is gone.
//!
//! The rotors follow their commanded thrust through a first-order lag of time constant τm (the
//! model's [`crate::vehicle::VehicleParams::motor_time_constant_s`]), so per axis (θ, then φ) the
//! loop drives the chain
//!
//! ```text
//! ẋ = ω          ω̇ = a          ȧ = (u − a)/τm          (u = τ̃ sent, a = the Euler acceleration)
//! ```
//! whose pole at 1/τm eats the phase margin of the law's 30 /s loops: from `lab` the loop held 80 ms
//! only at the edge and crashed from 85 ms (docs/simulator.md, "Envelope"). With τc ≤ τm the change
//! of coordinates
//!
//! ```text
//! y = x + τc ω          z = ω + τc a          ⇒   ẏ = z,   ż = (τc/τm) u + (1 − τc/τm) a
//! ```
//! leaves the law a plant whose lag is (τc s + 1)/(τm s + 1) instead of 1/(τm s + 1); τc = τm is the
//! double integrator the law was designed for. τc = max(0, τm − [`TOLERATED_LAG_S`]): the lag the law
//! flies well by itself stays, only the rest is removed (why: [`TOLERATED_LAG_S`]). The setpoint is
//! moved the same way, `y_d = x_d + τc ẋ_d`, `z_d = ẋ_d + τc ẍ_d`; when y tracks y_d, x tracks x_d.
//!
//! Where each term comes from:
//! - `a` is the model's, not measured (differentiating the gyro would amplify its noise by the loop's
//!   gain): the torque the mixer actually sent (after saturation, [`crate::mixer::Mixer::unmix`])
//!   over J, through the model's lag τm (exact for a command held over the tick). What the model does
//!   not know (the perturbations of (17), a centre-of-mass offset) is a torque the integral state β3
//!   cancels, so in steady flight `a` reads −d while the true acceleration is 0 and z would carry a
//!   bias τc·d. A sustained angular acceleration does not exist in flight (the attitude is bounded),
//!   so the washout [`WASHOUT_S`] takes the constant part out of `a`, and out of ẍ_d alike.
//! - `ẋ_d` in y_d is the derivative of the x_d the vehicle is given, differenced through a
//!   first-order filter ([`SETPOINT_DIFF_S`]), not the ground's θ̇d: the ground computes θ̇d by the
//!   chain rule from its model's accelerations, which with a lagging vehicle can differ from the
//!   derivative of θd in sign (measured at 80 ms, `ideal`: θ̇d −0.55 rad/s while θd rose at
//!   +0.2 rad/s), and y_d weights it by τc·A51·A52 = 2.4 against 1 in the law's v5. With the
//!   ground's θ̇d in y_d, 80 ms `ideal` paper-15 flew at MAE ξ 15 mm instead of 3.0 mm.
//! - `ẍ_d` in z_d is the setpoint hold's θ̈d (weight 1 in e6, as the law's own θ̇d).
//!
//! The corrections stay bounded: τc ω by the attitude rates, the setpoint lead by τc/T times the
//! step of x_d, and whatever they do to e5 and e6 passes the law's tanh bounds (A51, A61).
//! τm ≤ [`TOLERATED_LAG_S`] makes every correction exactly zero: the law sees the measured state and
//! the setpoint bit for bit (the named profiles fly unchanged).
//! Sans-IO: `dt` is passed in; no allocation.

use crate::law::{AttitudeSetpoint, AttitudeState};

/// Part of the motor lag left to the law \[s\], ≥ 0: τc = max(0, τm − this).
///
/// The law without compensation flies a 30 ms lag nearly as well as none (`lab` paper-15 seeds 1–5
/// MAE ξ median 2.77 mm at 20 ms, 3.16 at 40 ms), while the coordinate change costs noise: it adds
/// τc·ω (gyro noise) to the angle and a τc-scaled lead of the ground's noisy θd. Compensating the whole
/// τm measured `lab` 20 ms MAE ξ 2.92 mm (+5 %) and `harsh` (30 ms) 7.27 mm (+11 %, 20 seeds);
/// leaving 30 ms was better at every lag from 40 to 120 ms too (80 ms: 4.82 mm against 5.18). Left
/// 20 or 40 ms instead, 80 ms measured 4.93 / 4.72 mm: the choice is flat; 30 ms is `harsh`'s lag,
/// so no named profile changes (docs/paper-to-code.md, "Motor-lag compensation").
pub const TOLERATED_LAG_S: f64 = 0.03;

/// Time constant of the washout that takes the constant part out of the model's angular
/// acceleration and of ẍ_d \[s\], > 0.
///
/// Long against the loop (the law's small-signal slopes are 30 /s) so that the coordinate change
/// stays exact where the phase margin is decided, short against a disturbance the law's β3 holds
/// (the (17) gates switch for seconds). Measured at 0.5, 1 and 3 s: 0.5 s best (80 ms: worst AME ξ
/// 22.9 mm against 32.0 and 41.7 with the whole τm compensated).
pub const WASHOUT_S: f64 = 0.5;

/// Time constant T of the filter through which x_d is differenced, ẋ_d ≈ (x_d − x_f)/T \[s\], > 0.
///
/// The setpoint arrives at 50 Hz (20 ms) and is extrapolated between frames; T = 20 ms spans one
/// frame. Measured (80 ms, `ideal` seed 1, MAE ξ): T = 2 ms 9.0 mm, 5 ms 4.0, 10 ms 3.1, 20 ms 3.0,
/// 50 ms 4.5.
pub const SETPOINT_DIFF_S: f64 = 0.02;

/// The model's lagged angular acceleration per axis ([θ̈, φ̈]), the washout and setpoint filters.
#[derive(Debug, Clone)]
pub struct MotorLagCompensator {
    /// The model's τm \[s\], ≥ 0.
    tau_m_s: f64,
    /// The compensated part τc = max(0, τm − [`TOLERATED_LAG_S`]) \[s\].
    tau_c_s: f64,
    /// 1/J of the pitch and roll axes, [1/Jyy, 1/Jxx] \[1/(kg·m²)\].
    inv_inertia: [f64; 2],
    /// Euler acceleration the rotors make now, by the model: [θ̈, φ̈] [rad/s²].
    accel: [f64; 2],
    /// Washout low-pass of `accel` [rad/s²].
    accel_mean: [f64; 2],
    /// Washout low-pass of the setpoint's [θ̈d, φ̈d] [rad/s²]; `None` before the first setpoint.
    accel_d_mean: Option<[f64; 2]>,
    /// Filtered [θd, φd] \[rad\] of the differencing; `None` before the first setpoint.
    x_d_filtered: Option<[f64; 2]>,
}

/// One step `x ← x + k (target − x)` per axis, kept only if finite.
fn follow(state: &mut Option<[f64; 2]>, target: [f64; 2], k: f64) {
    let next = match *state {
        None => target,
        Some(s) => [s[0] + k * (target[0] - s[0]), s[1] + k * (target[1] - s[1])],
    };
    if next.iter().all(|v| v.is_finite()) {
        *state = Some(next);
    }
}

/// The gain 1 − e^(−dt/τ) of an exact first-order step over `dt` (both > 0).
fn step_gain(dt: f64, tau: f64) -> f64 {
    1.0 - (-dt / tau).exp()
}

impl MotorLagCompensator {
    /// For a model motor time constant `tau_m_s` \[s\] (non-finite or negative: 0) and the inertia
    /// diagonal `inertia_kgm2` = [Jxx, Jyy, Jzz] [kg·m²].
    pub fn new(tau_m_s: f64, inertia_kgm2: [f64; 3]) -> Self {
        let tau_m_s = if tau_m_s.is_finite() && tau_m_s > 0.0 {
            tau_m_s
        } else {
            0.0
        };
        let inv = |j: f64| {
            if j.is_finite() && j > 0.0 {
                1.0 / j
            } else {
                0.0
            }
        };
        MotorLagCompensator {
            tau_m_s,
            tau_c_s: (tau_m_s - TOLERATED_LAG_S).max(0.0),
            inv_inertia: [inv(inertia_kgm2[1]), inv(inertia_kgm2[0])],
            accel: [0.0; 2],
            accel_mean: [0.0; 2],
            accel_d_mean: None,
            x_d_filtered: None,
        }
    }

    /// The compensated part of the lag τc \[s\] (0: the law sees the measured state).
    pub fn compensated_lag_s(&self) -> f64 {
        self.tau_c_s
    }

    /// Rotors at rest and no setpoint yet (at arm).
    pub fn reset(&mut self) {
        self.accel = [0.0; 2];
        self.accel_mean = [0.0; 2];
        self.accel_d_mean = None;
        self.x_d_filtered = None;
    }

    /// The model's angular acceleration now minus its washout, [θ̈, φ̈] [rad/s²].
    pub fn fast_accel(&self) -> [f64; 2] {
        [
            self.accel[0] - self.accel_mean[0],
            self.accel[1] - self.accel_mean[1],
        ]
    }

    /// The setpoint and the measured state in the coordinates (y, z) for the air law, `dt` \[s\]
    /// after the last call (steps the setpoint filters; not finite or ≤ 0: they hold). Yaw passes
    /// through (its loop is on the ground).
    pub fn lag_free(
        &mut self,
        sp: &AttitudeSetpoint,
        att: &AttitudeState,
        dt: f64,
    ) -> (AttitudeSetpoint, AttitudeState) {
        let t = self.tau_c_s;
        if t == 0.0 {
            return (*sp, *att);
        }
        let x_d = [sp.theta_d, sp.phi_d];
        let acc_d = [sp.theta_acc_d, sp.phi_acc_d];
        let (kt, kw) = if dt.is_finite() && dt > 0.0 {
            (step_gain(dt, SETPOINT_DIFF_S), step_gain(dt, WASHOUT_S))
        } else {
            (0.0, 0.0)
        };
        follow(&mut self.x_d_filtered, x_d, kt);
        follow(&mut self.accel_d_mean, acc_d, kw);
        let xf = self.x_d_filtered.unwrap_or(x_d);
        let am = self.accel_d_mean.unwrap_or(acc_d);
        let a = self.fast_accel();
        let setpoint = AttitudeSetpoint {
            theta_d: x_d[0] + t * (x_d[0] - xf[0]) / SETPOINT_DIFF_S,
            phi_d: x_d[1] + t * (x_d[1] - xf[1]) / SETPOINT_DIFF_S,
            theta_rate_d: sp.theta_rate_d + t * (acc_d[0] - am[0]),
            phi_rate_d: sp.phi_rate_d + t * (acc_d[1] - am[1]),
            ..*sp
        };
        let state = AttitudeState {
            theta: att.theta + t * att.theta_rate,
            phi: att.phi + t * att.phi_rate,
            theta_rate: att.theta_rate + t * a[0],
            phi_rate: att.phi_rate + t * a[1],
            ..*att
        };
        (setpoint, state)
    }

    /// Advances the model by `dt` \[s\] (> 0 and finite, else nothing changes) with the body torque
    /// `torque_nm` [x, y, z] \[N·m\] the rotors were sent at the start of the step; a non-finite
    /// component counts as none.
    pub fn sent(&mut self, torque_nm: [f64; 3], dt: f64) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        let u = [
            torque_nm[1] * self.inv_inertia[0],
            torque_nm[0] * self.inv_inertia[1],
        ];
        // Exact step of ȧ = (u − a)/τm for u held over dt; τm = 0: a = u.
        let k = if self.tau_m_s > 0.0 {
            step_gain(dt, self.tau_m_s)
        } else {
            1.0
        };
        let kw = step_gain(dt, WASHOUT_S);
        for ((a, mean), ui) in self.accel.iter_mut().zip(&mut self.accel_mean).zip(u) {
            let ui = if ui.is_finite() { ui } else { 0.0 };
            *a += k * (ui - *a);
            *mean += kw * (*a - *mean);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::{AirGains, AirLaw};

    const J: [f64; 3] = [3.605e-3, 3.721e-3, 7.031e-3];
    const DT: f64 = 1e-3;

    /// Worst |θ − θd| [rad] over 5–10 s of the flight air law on the pitch chain x, ω, a with a
    /// first-order rotor lag `tau` (stepped exactly as the plant steps it), tracking
    /// θd = 0.3 sin(3t) with its exact derivatives; `model_tau` is the τm the compensator knows.
    fn worst_pitch_error(tau: f64, model_tau: f64) -> f64 {
        let mut c = MotorLagCompensator::new(model_tau, J);
        let mut law = AirLaw::new(AirGains::flight());
        let (mut x, mut w, mut a) = (0.0_f64, 0.0_f64, 0.0_f64);
        let mut worst = 0.0_f64;
        for i in 0..10_000 {
            let t = f64::from(i) * DT;
            let sp = AttitudeSetpoint {
                theta_d: 0.3 * (3.0 * t).sin(),
                theta_rate_d: 0.9 * (3.0 * t).cos(),
                theta_acc_d: -2.7 * (3.0 * t).sin(),
                ..Default::default()
            };
            let att = AttitudeState {
                theta: x,
                theta_rate: w,
                ..Default::default()
            };
            let (sp_free, att_free) = c.lag_free(&sp, &att, DT);
            let u = law.update(&sp_free, &att_free, DT).tau_theta_tilde;
            c.sent([0.0, u * J[1], 0.0], DT);
            let a1 = a + step_gain(DT, tau) * (u - a);
            let w1 = w + 0.5 * (a + a1) * DT;
            x += 0.5 * (w + w1) * DT;
            (w, a) = (w1, a1);
            if t >= 5.0 {
                worst = worst.max((x - sp.theta_d).abs());
            }
        }
        worst
    }

    /// The point of the module: at 120 ms the law alone loses the pitch sine (measured 0.2419 rad
    /// worst error, the loop rings); compensated (τc = 90 ms, 30 ms left to the law) it tracks
    /// within 4 mrad (measured 3.905e-3), near what it does with no lag at all (0.91e-3).
    #[test]
    fn compensation_restores_tracking_at_120_ms() {
        let none = worst_pitch_error(0.12, 0.0);
        let comp = worst_pitch_error(0.12, 0.12);
        let ideal = worst_pitch_error(1e-9, 0.0);
        assert!((none - 0.2419).abs() < 2e-3, "{none}");
        assert!((comp - 3.905e-3).abs() < 0.05e-3, "{comp}");
        assert!((ideal - 0.91e-3).abs() < 0.05e-3, "{ideal}");
    }

    /// A model τm off from the plant's by a third to a half still tracks within 7.1 mrad (the
    /// law alone at 120 ms: 242 mrad). Measured: plant 120 ms with model 80 / 160 ms 1.83 / 7.10
    /// mrad, plant 80 ms with model 120 / 40 ms 5.09 / 1.32 mrad (40 ms: τc = 10 ms only, yet the
    /// 80 ms loop alone rings at 89 mrad).
    #[test]
    fn a_wrong_model_lag_degrades_gracefully() {
        for (plant, model, want) in [
            (0.12, 0.08, 1.826e-3),
            (0.12, 0.16, 7.095e-3),
            (0.08, 0.12, 5.091e-3),
            (0.08, 0.04, 1.320e-3),
        ] {
            let got = worst_pitch_error(plant, model);
            assert!((got / want - 1.0).abs() < 0.01, "{plant} {model}: {got}");
        }
        let alone = worst_pitch_error(0.08, 0.0);
        assert!((alone - 0.0894).abs() < 1e-3, "{alone}");
    }

    /// Up to the tolerated lag the law sees the measured state and setpoint bit for bit.
    #[test]
    fn lags_up_to_the_tolerated_one_pass_through() {
        for tau in [0.0, 0.02, TOLERATED_LAG_S, f64::NAN, -1.0] {
            let mut c = MotorLagCompensator::new(tau, J);
            assert_eq!(c.compensated_lag_s(), 0.0);
            let sp = AttitudeSetpoint {
                theta_d: 0.1,
                phi_d: -0.2,
                theta_rate_d: 0.3,
                phi_rate_d: 0.4,
                theta_acc_d: 5.0,
                phi_acc_d: -6.0,
            };
            let att = AttitudeState {
                phi: 0.01,
                theta: 0.02,
                psi: 0.03,
                phi_rate: 1.0,
                theta_rate: -1.0,
                psi_rate: 0.5,
            };
            c.sent([0.01, 0.02, 0.0], DT);
            assert_eq!(c.lag_free(&sp, &att, DT), (sp, att));
        }
        let c = MotorLagCompensator::new(0.08, J);
        assert!((c.compensated_lag_s() - 0.05).abs() < 1e-15);
    }

    /// The model's acceleration follows the torque sent through τm exactly, and the washout takes
    /// a constant out of it: after one τm, 1 − 1/e of the step (less the washout's share); after
    /// 10 washout time constants nothing is left.
    #[test]
    fn model_acceleration_lags_and_washes_out() {
        let mut c = MotorLagCompensator::new(0.08, J);
        let steps = 80;
        for _ in 0..steps {
            c.sent([J[0] * 2.0, J[1] * 1.0, 0.0], DT);
        }
        let lag = 1.0 - (-1.0_f64).exp();
        // [θ̈, φ̈] = [τy/Jyy, τx/Jxx] = [1, 2] through the lag; the washout has taken 9 %
        // (measured 0.57593 against 1 − 1/e = 0.63212).
        let a = c.fast_accel();
        assert!((a[0] - 0.57593).abs() < 1e-5, "{a:?}");
        assert!((a[1] / a[0] - 2.0).abs() < 1e-12, "{a:?}");
        assert!((c.accel[0] - lag).abs() < 1e-12, "{:?}", c.accel);
        for _ in 0..5_000 {
            c.sent([J[0] * 2.0, J[1] * 1.0, 0.0], DT);
        }
        let a = c.fast_accel();
        assert!(a[0].abs() < 1e-3 && a[1].abs() < 2e-3, "{a:?}");
        // Bad input leaves the state alone or counts as no torque; reset rests the rotors.
        let before = c.accel;
        c.sent([0.0, 1.0, 0.0], f64::NAN);
        c.sent([0.0, 1.0, 0.0], 0.0);
        assert_eq!(c.accel, before);
        c.sent([f64::NAN, f64::INFINITY, 0.0], DT);
        assert!(c.accel.iter().all(|v| v.is_finite()) && c.accel[0] < before[0]);
        c.reset();
        assert_eq!((c.accel, c.fast_accel()), ([0.0; 2], [0.0; 2]));
    }

    /// The setpoint is moved by τc times its own derivative: a θd ramp of 0.5 rad/s gives
    /// y_d = θd + τc·0.5 once the differencing filter has settled, and the angle by τc·θ̇.
    #[test]
    fn setpoint_and_angle_lead_by_the_compensated_lag() {
        let mut c = MotorLagCompensator::new(0.08, J);
        let tc = c.compensated_lag_s();
        let att = AttitudeState {
            theta: 0.1,
            theta_rate: 2.0,
            ..Default::default()
        };
        let mut out = None;
        for i in 0..200 {
            let sp = AttitudeSetpoint {
                theta_d: 0.5 * f64::from(i) * DT,
                ..Default::default()
            };
            out = Some((sp, c.lag_free(&sp, &att, DT)));
        }
        let (sp, (free_sp, free_att)) = out.unwrap();
        // The discrete filter's ramp lag after settling is dt(1/k − 1) with k = 1 − e^(−dt/T)
        // (19.5 ms for T = 20 ms), so the lead is τc·0.5·19.5/20 (e^(−10) of the start left).
        let k = step_gain(DT, SETPOINT_DIFF_S);
        let ramp_lag = DT * (1.0 / k - 1.0);
        let want = sp.theta_d + tc * 0.5 * ramp_lag / SETPOINT_DIFF_S;
        assert!((free_sp.theta_d - want).abs() < 1e-5, "{free_sp:?} {want}");
        assert_eq!(free_sp.phi_d, 0.0);
        assert!((free_att.theta - (0.1 + tc * 2.0)).abs() < 1e-15);
        assert_eq!(free_att.theta_rate, 2.0);
        // At arm the filter restarts from the first setpoint: no lead from the old one.
        c.reset();
        let sp = AttitudeSetpoint {
            theta_d: 0.3,
            ..Default::default()
        };
        let (free_sp, _) = c.lag_free(&sp, &AttitudeState::default(), DT);
        assert_eq!(free_sp.theta_d, 0.3);
    }
}
