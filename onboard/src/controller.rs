//! The 1 kHz attitude pipeline: air law (9) → linearization (14) → thrust ratio → mixer → PWM.
//!
//! The thrust of (14) is divided by the onboard thrust-ratio estimate r̂ ([`crate::thrust_ratio`],
//! fed by [`AttitudeController::observe`] with the accelerometer and the thrust sent the tick
//! before), so a plant heavier or lighter than the model accelerates as the model says.
//!
//! The same code runs in the lockstep simulator and in the onboard daemon. Like PX4's rate
//! controller, it clamps `dt` and checks every value is finite before anything reaches a motor;
//! the failsafe (what to do when the link is stale) lives outside, in the supervisor.

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::estimator::{EulerTrig, HeadingTrig};
use crate::law::{AirGains, AirLaw, AirOutput, AttitudeState};
use crate::liftoff::LiftOff;
use crate::linearization::Linearization;
use crate::mixer::Mixer;
use crate::motor_lag::MotorLagCompensator;
use crate::pwm::PwmMap;
use crate::setpoint_hold::HeldSetpoint;
use crate::thrust_ratio::{RatioInput, ThrustRatio};
use crate::vehicle::VehicleParams;

/// Nominal loop period \[s\] (used when `dt` is not a number).
pub const NOMINAL_DT_S: f64 = 1e-3;
/// Smallest accepted `dt` \[s\].
pub const MIN_DT_S: f64 = 2e-4;
/// Largest accepted `dt` \[s\] (a late tick must not make one huge β3 step).
pub const MAX_DT_S: f64 = 2e-2;

/// Everything one tick produces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorOutput {
    /// PWM duty of rotors 1..4, each in [0, 1].
    pub duty: [f64; 4],
    /// Rotor thrusts after mixing and saturation \[N\].
    pub rotor_n: [f64; 4],
    /// Total thrust requested: u of (14) divided by the thrust ratio r̂ \[N\].
    pub thrust_n: f64,
    /// Body torque τ requested by (14) \[N·m\], order [x (roll), y (pitch), z (yaw)].
    pub torque_nm: Vector3<f64>,
    /// The mixer could not meet (u, τ) and reduced collective or yaw (or roll/pitch).
    pub mixer_saturated: bool,
    /// A rotor thrust was outside the PWM map's range.
    pub pwm_saturated: bool,
    /// An input or intermediate value was not finite and a safe value was used instead.
    pub nonfinite: bool,
    /// The air law's outputs and internals.
    pub air: AirOutput,
}

/// Air law + linearization + mixer + PWM map for one vehicle. Allocation-free.
#[derive(Debug, Clone)]
pub struct AttitudeController {
    air: AirLaw,
    /// The PID cascade's air loops instead of `air` (docs/baseline.md); `None`: backstepping.
    pid: Option<crate::pid::PidAirLaw>,
    lin: Linearization,
    mixer: Mixer,
    pwm: PwmMap,
    hover_thrust_n: f64,
    /// The model's mass [kg] (the thrust ratio's denominator is thrust sent / this).
    mass_kg: f64,
    ratio: ThrustRatio,
    /// Feeds the backstepping law the lag-free state ([`crate::motor_lag`]).
    lag: MotorLagCompensator,
    liftoff: LiftOff,
    /// The accelerometer sample [m/s²] and attitude (the sines and cosines of φ, θ and ψ)
    /// [`AttitudeController::observe`] passed for the next tick.
    fresh_accel: Option<([f64; 3], EulerTrig, HeadingTrig)>,
    /// Total thrust the last tick sent to the rotors \[N\] and whether it was limited; `None`
    /// before the first tick since arm.
    last_sent: Option<(f64, bool)>,
}

fn finite_att(a: &AttitudeState) -> bool {
    [a.phi, a.theta, a.psi, a.phi_rate, a.theta_rate, a.psi_rate]
        .iter()
        .all(|v| v.is_finite())
}

impl AttitudeController {
    /// Pipeline for `params` with air-side `gains`.
    pub fn new(params: &VehicleParams, gains: AirGains) -> Self {
        AttitudeController {
            air: AirLaw::new(gains),
            pid: None,
            lin: Linearization::new(params),
            mixer: Mixer::new(params),
            pwm: params.pwm,
            hover_thrust_n: params.mass_kg * params.gravity,
            mass_kg: params.mass_kg,
            ratio: ThrustRatio::new(params.motor_time_constant_s),
            lag: MotorLagCompensator::new(params.motor_time_constant_s, params.inertia_kgm2),
            liftoff: LiftOff::new(),
            fresh_accel: None,
            last_sent: None,
        }
    }

    /// Feeds this tick's accelerometer sample (body specific force `accel` [m/s²], FRD; `None`
    /// when no fresh sample arrived) at attitude `euler` (φ, θ, ψ) \[rad\], `dt` \[s\] after
    /// the last call, every tick armed or not; `armed`: the motors run. Call it before
    /// [`AttitudeController::tick`], which uses the sample for the thrust ratio if `learn`: the
    /// vehicle follows the ground's setpoints. Not in a failsafe stage: there the onboard descent
    /// changes the manoeuvre and a gust may start with it (the failsafe's updraft), and a fit
    /// over a window that holds both takes part of the force for thrust; r̂ holds instead.
    pub fn observe(
        &mut self,
        accel: Option<[f64; 3]>,
        euler: [f64; 3],
        armed: bool,
        learn: bool,
        dt: f64,
    ) {
        let (trig, heading) = (
            EulerTrig::new(euler[0], euler[1]),
            HeadingTrig::new(euler[2]),
        );
        self.observe_with(accel, &trig, &heading, armed, learn, dt);
    }

    /// [`Self::observe`] at the attitude whose sines and cosines of φ, θ (`trig`) and ψ
    /// (`heading`) are already taken (the node's tick takes them once for all its stages).
    pub fn observe_with(
        &mut self,
        accel: Option<[f64; 3]>,
        trig: &EulerTrig,
        heading: &HeadingTrig,
        armed: bool,
        learn: bool,
        dt: f64,
    ) {
        if let Some(a) = accel {
            self.liftoff.update_with(trig, a, dt, armed);
        }
        self.fresh_accel = accel.filter(|_| learn).map(|a| (a, *trig, *heading));
    }

    /// The thrust-ratio estimate r̂ [1] the thrust is divided by.
    pub fn thrust_ratio(&self) -> f64 {
        self.ratio.ratio()
    }

    /// Whether the vehicle has lifted off since arm ([`crate::liftoff`]).
    pub fn airborne(&self) -> bool {
        self.liftoff.airborne()
    }

    /// One step of the thrust-ratio estimator with this tick's sample and the last tick's thrust.
    fn update_ratio(&mut self, dt: f64) {
        let (Some((accel, trig, heading)), Some((sent_n, limited))) =
            (self.fresh_accel.take(), self.last_sent)
        else {
            return;
        };
        let r = body_to_world(&trig, &heading);
        // The accelerometer's gain as the floor measured it: the fit's slope is the plant's r
        // times that gain, which would otherwise become a thrust error of the same size.
        let f = r * Vector3::from(accel) / self.liftoff.floor_gain();
        let dir = r * Vector3::new(0.0, 0.0, -1.0);
        let max_total_n = 4.0 * self.mixer.max_rotor_n();
        self.ratio.update(
            &RatioInput {
                measured_world: [f.x, f.y, f.z],
                thrust_dir_world: [dir.x, dir.y, dir.z],
                commanded_m_s2: sent_n / self.mass_kg,
                thrust_fraction: sent_n / max_total_n,
                saturated: limited,
                airborne: self.liftoff.airborne(),
            },
            dt,
        );
    }

    /// The air law (for β3, gains, freezing the integrator).
    pub fn air_law(&self) -> &AirLaw {
        &self.air
    }

    /// Mutable access to the air law.
    pub fn air_law_mut(&mut self) -> &mut AirLaw {
        &mut self.air
    }

    /// The same pipeline with the PID cascade's attitude/rate loops in place of the backstepping air
    /// law; (14), the mixer and the PWM map stay.
    pub fn with_pid(mut self, gains: crate::pid::PidAirGains) -> Self {
        self.pid = Some(crate::pid::PidAirLaw::new(gains));
        self
    }

    /// Which air law runs.
    pub fn kind(&self) -> common::controller_kind::ControllerKind {
        match self.pid {
            Some(_) => common::controller_kind::ControllerKind::Pid,
            None => common::controller_kind::ControllerKind::Backstepping,
        }
    }

    /// The running law's integrator: β3, or the PID's rate integrator [rad/s²].
    pub fn beta3(&self) -> [f64; 2] {
        self.pid.as_ref().map_or(self.air.beta3(), |p| p.integral())
    }

    /// Freezes or resumes the running law's integrator.
    pub fn set_integrating(&mut self, on: bool) {
        self.air.set_integrating(on);
        if let Some(p) = &mut self.pid {
            p.set_integrating(on);
        }
    }

    /// The running law's integrator to zero, the thrust ratio back to 1 and the vehicle on the
    /// floor (at arm).
    pub fn reset(&mut self) {
        self.ratio.reset();
        self.lag.reset();
        self.liftoff.reset();
        self.fresh_accel = None;
        self.last_sent = None;
        self.air.reset();
        if let Some(p) = &mut self.pid {
            p.reset();
        }
    }

    /// The mixer in use.
    pub fn mixer(&self) -> &Mixer {
        &self.mixer
    }

    /// One tick. `dt` \[s\] is clamped to [`MIN_DT_S`, `MAX_DT_S`] ([`NOMINAL_DT_S`] if not finite).
    pub fn tick(&mut self, sp: &HeldSetpoint, att: &AttitudeState, dt: f64) -> MotorOutput {
        self.tick_with(sp, att, &EulerTrig::new(att.phi, att.theta), dt)
    }

    /// [`Self::tick`] with the sines and cosines of `att`'s φ, θ already taken (the node's tick
    /// takes them once for all its stages); used only if of exactly those angles.
    pub fn tick_with(
        &mut self,
        sp: &HeldSetpoint,
        att: &AttitudeState,
        trig: &EulerTrig,
        dt: f64,
    ) -> MotorOutput {
        let trig = &trig.reuse_for(att.phi, att.theta);
        let dt = if dt.is_finite() {
            dt.clamp(MIN_DT_S, MAX_DT_S)
        } else {
            NOMINAL_DT_S
        };
        self.update_ratio(dt);
        let r = self.ratio.ratio();
        let a = &sp.attitude;
        let sp_ok = [
            a.theta_d,
            a.phi_d,
            a.theta_rate_d,
            a.phi_rate_d,
            a.theta_acc_d,
            a.phi_acc_d,
            sp.u_tilde,
            sp.tau_psi_tilde,
        ]
        .iter()
        .all(|v| v.is_finite());
        let inputs_ok = sp_ok && finite_att(att);

        let (air, mut thrust, mut torque) = if inputs_ok {
            let air = match &mut self.pid {
                Some(p) => p.update(a, att, dt),
                None => {
                    let (sp_free, att_free) = self.lag.lag_free(a, att, dt);
                    self.air.update(&sp_free, &att_free, dt)
                }
            };
            let tau_tilde = Vector3::new(air.tau_phi_tilde, air.tau_theta_tilde, sp.tau_psi_tilde);
            let (u, tau) = self.lin.simplified_with(sp.u_tilde, tau_tilde, trig);
            (air, u / r, tau)
        } else {
            (
                AirOutput {
                    beta3: self.beta3(),
                    ..AirOutput::default()
                },
                f64::NAN,
                Vector3::new(f64::NAN, f64::NAN, f64::NAN),
            )
        };
        let mut nonfinite = !inputs_ok;
        if !thrust.is_finite() {
            // Safe value: the level linearization of the (finite) ũ, else hover thrust.
            thrust = if sp.u_tilde.is_finite() {
                self.lin.thrust(sp.u_tilde, 0.0, 0.0) / r
            } else {
                self.hover_thrust_n / r
            };
            nonfinite = true;
        }
        if !torque.iter().all(|t| t.is_finite()) {
            torque = Vector3::zeros();
            nonfinite = true;
        }
        let mix = self.mixer.mix(thrust, torque);
        let mut duty = [0.0; 4];
        let mut pwm_saturated = false;
        for (d, f) in duty.iter_mut().zip(mix.rotor_n) {
            let (v, s) = self.pwm.thrust_to_duty(f);
            *d = v;
            pwm_saturated |= s;
        }
        self.last_sent = Some((mix.rotor_n.iter().sum(), mix.saturated || pwm_saturated));
        if self.lag.compensated_lag_s() > 0.0 {
            // The torque the rotors were sent, after saturation (none to model without a lag).
            let (_, sent_torque) = self.mixer.unmix(mix.rotor_n);
            self.lag
                .sent([sent_torque.x, sent_torque.y, sent_torque.z], dt);
        }
        MotorOutput {
            duty,
            rotor_n: mix.rotor_n,
            thrust_n: thrust,
            torque_nm: torque,
            mixer_saturated: mix.saturated,
            pwm_saturated,
            nonfinite,
            air,
        }
    }
}

/// Body (FRD) to world (NED) of the ZYX Euler angles φ, θ, ψ (their sines and cosines in `trig`
/// and `heading`): nalgebra's `Rotation3::from_euler_angles` written out with the same products
/// in the same order, so bit for bit the same matrix without taking sin φ, cos φ, sin θ, cos θ
/// again.
fn body_to_world(trig: &EulerTrig, heading: &HeadingTrig) -> Rotation3<f64> {
    let ((sr, cr), (sp, cp)) = trig.tilt_sin_cos();
    let (sy, cy) = heading.sin_cos();
    Rotation3::from_matrix_unchecked(Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::AttitudeSetpoint;
    use core::time::Duration;

    fn held(theta_d: f64, u_tilde: f64) -> HeldSetpoint {
        HeldSetpoint {
            attitude: AttitudeSetpoint {
                theta_d,
                ..Default::default()
            },
            u_tilde,
            tau_psi_tilde: 0.0,
            age: Duration::ZERO,
        }
    }

    /// The thrust ratio's rotation from the tick's trigonometry is nalgebra's, bit for bit
    /// (θ also beyond the Euler rates' clamp).
    #[test]
    fn body_to_world_is_nalgebras_euler_rotation_bit_for_bit() {
        for phi in [0.0, 0.3, -1.2, 2.9] {
            for theta in [0.0, -0.4, 1.3, 1.56, -2.0] {
                for psi in [0.0, 0.7, -3.1] {
                    let want = Rotation3::from_euler_angles(phi, theta, psi);
                    let got = body_to_world(&EulerTrig::new(phi, theta), &HeadingTrig::new(psi));
                    let bits = |r: &Rotation3<f64>| r.matrix().map(f64::to_bits);
                    assert_eq!(bits(&got), bits(&want), "φ {phi} θ {theta} ψ {psi}");
                }
            }
        }
    }

    #[test]
    fn level_hover_is_half_duty_everywhere() {
        let p = VehicleParams::paper();
        let mut c = AttitudeController::new(&p, AirGains::paper());
        let out = c.tick(&held(0.0, 0.0), &AttitudeState::default(), 1e-3);
        for d in out.duty {
            assert!((d - 0.5).abs() < 1e-12, "{out:?}");
        }
        assert!(!out.mixer_saturated && !out.pwm_saturated && !out.nonfinite);
        assert!((out.thrust_n - p.mass_kg * p.gravity).abs() < 1e-12);
    }

    #[test]
    fn pitch_up_request_speeds_front_rotor() {
        let p = VehicleParams::paper();
        let mut c = AttitudeController::new(&p, AirGains::paper());
        let out = c.tick(&held(0.1, 0.0), &AttitudeState::default(), 1e-3);
        // Plus frame: rotor 1 front, 3 back; nose-up torque (τy > 0) needs the front rotor.
        assert!(out.torque_nm.y > 0.0);
        assert!(out.duty[0] > out.duty[2]);
        // τ = J τ̃ exactly.
        assert!((out.torque_nm.y - p.inertia_kgm2[1] * out.air.tau_theta_tilde).abs() < 1e-15);
    }

    #[test]
    fn non_finite_inputs_give_safe_finite_duties() {
        let p = VehicleParams::paper();
        let mut c = AttitudeController::new(&p, AirGains::paper());
        let bad = AttitudeState {
            phi: f64::NAN,
            ..Default::default()
        };
        let out = c.tick(&held(0.1, 0.0), &bad, 1e-3);
        assert!(out.nonfinite);
        assert!(
            out.duty
                .iter()
                .all(|d| d.is_finite() && (0.0..=1.0).contains(d))
        );
        // Level hover thrust for ũ = 0 and no torque.
        assert!((out.thrust_n - p.mass_kg * p.gravity).abs() < 1e-12);
        assert_eq!(out.torque_nm, Vector3::zeros());
        assert_eq!(c.air_law().beta3(), [0.0; 2]);
        let out = c.tick(
            &held(0.0, f64::INFINITY),
            &AttitudeState::default(),
            f64::NAN,
        );
        assert!(out.nonfinite && out.duty.iter().all(|d| d.is_finite()));
    }

    #[test]
    fn dt_is_clamped() {
        let p = VehicleParams::paper();
        let mut a = AttitudeController::new(&p, AirGains::paper());
        let mut b = AttitudeController::new(&p, AirGains::paper());
        a.tick(&held(0.1, 0.0), &AttitudeState::default(), 10.0);
        b.tick(&held(0.1, 0.0), &AttitudeState::default(), MAX_DT_S);
        assert_eq!(a.air_law().beta3(), b.air_law().beta3());
    }

    #[test]
    fn zero_thrust_before_first_frame() {
        let p = VehicleParams::paper();
        let mut c = AttitudeController::new(&p, AirGains::paper());
        let hold = crate::setpoint_hold::SetpointHold::default();
        let out = c.tick(
            &hold.at(Duration::from_secs(1)),
            &AttitudeState::default(),
            1e-3,
        );
        assert_eq!(out.duty, [0.0; 4]);
    }

    /// With a motor lag beyond the tolerated one the law is fed the lag-free state (a tilt
    /// request moves the torque differently from the uncompensated pipeline after a few ticks),
    /// and the reset at arm forgets the torque history: the next tick equals a fresh controller's.
    #[test]
    fn motor_lag_compensation_acts_and_resets_at_arm() {
        let mut p = VehicleParams::paper();
        p.motor_time_constant_s = 0.08;
        let mut c = AttitudeController::new(&p, AirGains::flight());
        let mut plain = AttitudeController::new(&VehicleParams::paper(), AirGains::flight());
        let att = AttitudeState {
            theta_rate: 0.5,
            ..Default::default()
        };
        let (mut a, mut b) = (MotorOutput::default(), MotorOutput::default());
        for _ in 0..20 {
            a = c.tick(&held(0.1, 0.0), &att, 1e-3);
            b = plain.tick(&held(0.1, 0.0), &att, 1e-3);
        }
        // y = θ + τc θ̇ is ahead of θ: less pitch-up torque than the plain law asks.
        assert!(a.torque_nm.y < b.torque_nm.y, "{a:?} {b:?}");
        c.reset();
        let mut fresh = AttitudeController::new(&p, AirGains::flight());
        assert_eq!(
            c.tick(&held(0.1, 0.0), &att, 1e-3),
            fresh.tick(&held(0.1, 0.0), &att, 1e-3)
        );
    }

    /// The pipeline end to end: accelerometer samples of a plant 1.6× heavier than the model,
    /// climbing off the floor and rolling ±0.4 rad, teach r̂ = 1/1.6 through `observe`, and the
    /// thrust sent is (14) divided by it. On the floor, asked for no climb, r̂ stays 1.
    #[test]
    fn a_heavy_plant_is_learnt_airborne_and_its_thrust_divided() {
        let p = VehicleParams::paper();
        let lin = Linearization::new(&p);
        let mut c = AttitudeController::new(&p, AirGains::flight());
        let dt = 1e-3;
        let mut sent = 0.0;
        let mut on_floor_ratio = None;
        for i in 0..10_000 {
            let t = f64::from(i) * dt;
            // 1 s on the floor (the reading is gravity) at ũ = 0 (no climb asked: the floor's
            // bound stays out), then a hard climb and free flight.
            let airborne = i >= 1_000;
            let u_tilde = if airborne { -8.0 } else { 0.0 };
            let phi = if airborne { 0.4 * (3.0 * t).sin() } else { 0.0 };
            let att = AttitudeState {
                phi,
                phi_rate: if airborne { 1.2 * (3.0 * t).cos() } else { 0.0 },
                ..Default::default()
            };
            let accel = if airborne {
                [0.0, 0.0, -sent / (1.6 * p.mass_kg)]
            } else {
                [0.0, 0.0, -p.gravity]
            };
            c.observe(Some(accel), [phi, 0.0, 0.0], true, true, dt);
            let mut sp = held(0.0, u_tilde);
            sp.attitude.phi_d = att.phi;
            sp.attitude.phi_rate_d = att.phi_rate;
            let out = c.tick(&sp, &att, dt);
            sent = out.rotor_n.iter().sum();
            if i == 999 {
                on_floor_ratio = Some((c.thrust_ratio(), c.airborne()));
            }
            let want = lin.thrust(u_tilde, 0.0, phi) / c.thrust_ratio();
            assert!((out.thrust_n - want).abs() < 1e-9, "{i}: {out:?}");
        }
        assert_eq!(on_floor_ratio, Some((1.0, false)));
        assert!(c.airborne());
        // Measured 0.62352 (−0.24 %: the model's 20 ms motor lag on u, which this plant lacks).
        assert!(
            (c.thrust_ratio() / 0.625 - 1.0).abs() < 4e-3,
            "{}",
            c.thrust_ratio()
        );
        c.reset();
        assert_eq!((c.thrust_ratio(), c.airborne()), (1.0, false));
    }
}
