//! The simulated vehicle, sans-IO: plant (1) at 1 kHz, motor lag, IMU, motion capture,
//! perturbation (17), the crash check and the 100 Hz recorder, stepped once per 1 kHz tick by
//! both runners.
//!
//! A tick is two calls, in this order:
//!
//! 1. [`SimVehicle::sense`] reads the sensors at the current state: the IMU sample for the
//!    onboard side (nothing while an IMU outage of the [`FaultPlan`] is in force) and the mocap
//!    pose for the ground, if one is due after its latency;
//! 2. [`SimVehicle::step`] takes the duties the vehicle software commanded for this millisecond,
//!    records the sample of this tick (state before the step, duties applied during it), checks
//!    for a crash, and integrates the plant over the millisecond ([`PLANT_SUBSTEPS`] RK4 steps,
//!    the rotor lag exact) under the perturbation at mission time.
//!
//! The lockstep calls them around function calls into the nodes; the real-time plant thread
//! calls them around sockets. Every sample column therefore has one definition, the same in
//! `fly` and `demo`:
//!
//! * reference `pos_d`, `psi_d`: the scenario at mission time;
//! * `theta_d`, `phi_d`, their rates, `u_tilde`, `tau_psi_tilde`: the latest setpoint the radio
//!   *delivered* to the vehicle (what it flies, not what the ground computed);
//! * `beta` z, ψ, x, y: the ground's status report; θ, φ: the latest telemetry the radio
//!   delivered to the ground;
//! * true state, duties, δ and gates: the plant's.
//!
//! Terminal crashes are checked every tick, in every phase: tilt past π/2, outside the ±10 m box,
//! or a non-finite state or duty; [`SimVehicle::crashed`] reports them and the runners stop. The
//! outcome crashes (a sustained excursion from the reference, floor contact while the reference
//! is airborne) and the outcome metrics (floor contact, rotor saturation, failsafe stages) are
//! counted on the ticks inside the window (see [`crate::metrics`]).

use core::time::Duration;

use ground::scenario::Scenario;
use nalgebra::Vector3;
use protocol::{FailsafeState, Setpoint};

use crate::disturbance::{
    Delta, PerturbationEval, SignalEval, beta_order, is_zero, signal_value, wrench_with,
};
use crate::faults::{FaultPlan, IMU_SPIKE_RAD_S};
use crate::metrics::{
    AIRBORNE_Z_M, LinkCounts, Metrics, MetricsAccumulator, Sample, TickObservation,
};
use crate::plant::{Airframe, MotorLag, RigidBody, RigidBodyParams, RigidState};
use crate::profile::Profile;
use crate::sensors::{Imu, ImuReading, Mocap, MocapSample};
use onboard::estimator::EulerTrig;
use onboard::law::AttitudeState;

/// Physics steps per 1 ms tick: one RK4 step per tick (1 kHz), the rotor lag sampled exactly at
/// the step's start, middle and end ([`MotorLag`]).
///
/// Truncation error: the duties are held over the tick, so within it the plant is a smooth ODE
/// whose fastest motions are the 20–30 ms rotor lag and body rates of a few rad/s. Per 1 ms step
/// (h), RK4 integrates the lag's exponential as Simpson's rule does, relative error
/// (h/τ)⁴/2880 ≈ 2·10⁻⁹ at τ = 20 ms, and the rotation with (hΩ)⁵/120 ≈ 3·10⁻¹⁴ at Ω = 5 rad/s.
/// Floor contact (take-off, touch-down) is decided once per step, i.e. per millisecond. Measured on the plant alone (`plant::tests::one_step_per_millisecond_…`:
/// 10 s of open-loop tumbling under a command changing every millisecond, 191 m flown): 1.4·10⁻⁸ m
/// and 1.7·10⁻¹⁰ rad from a 100 kHz plant (2 steps per tick: 8.4·10⁻¹⁰ m), against 4.6 mm for the
/// 10 kHz plant this replaced, which held each 0.1 ms substep at its end-of-substep lagged thrust
/// (a first-order error). In closed loop (`sim-link fly --scenario paper-15|paper-18 --profile
/// ideal|lab|harsh --seed 1`) 1 step per tick moves MAE ξ and AME ξ by at most 0.55 % from 100
/// steps per tick (lab paper-15 AME ξ 11.868 → 11.803 mm; harsh MAE ξ ≤ 0.42 %, ideal ≤ 0.08 %),
/// no more than 2 or 10 steps do (harsh paper-18 MAE ξ −0.46 % at 10): a noise-driven flight
/// amplifies any change in the last bits that much. The acceptance tests' band is 2 %. It costs
/// ≈ 0.6× the CPU per flight of the 10-step plant.
pub const PLANT_SUBSTEPS: u32 = 1;
/// Length of one tick [s].
pub const TICK_S: f64 = 1e-3;
/// Interval between recorded samples, in mission time [s] (100 Hz).
pub const SAMPLE_PERIOD_S: f64 = 0.01;

/// Mission time [s] at runner time `now` for a mission that started at `start`: the one formula
/// both runners use, so the same instants give the same bits.
pub fn mission_time(now: Duration, start: Duration) -> f64 {
    now.saturating_sub(start).as_secs_f64()
}

/// What the radio and the ground reported, for the sample columns that do not come from the plant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Observed {
    /// The latest setpoint delivered to the vehicle.
    pub setpoint: Option<Setpoint>,
    /// The ground law's β1z, β1ψ, β2x, β2y from its status [m/s², rad/s², m/s², m/s²].
    pub beta12: [f32; 4],
    /// β3θ, β3φ from the latest telemetry delivered to the ground [rad/s²].
    pub beta3: [f32; 2],
    /// The vehicle's failsafe stage: the node's own in the lockstep, the latest telemetry's in
    /// real time (counted per tick into `failsafe_hold_s`, `failsafe_level_s`).
    pub failsafe: FailsafeState,
    /// The vehicle is not flying the scenario's reference, on purpose or as far as the runner can
    /// tell: the ground is landing (its own descent from wherever the vehicle was), or, in real
    /// time, no telemetry has come for longer than the failsafe needs to level. Outcome crashes
    /// that begin or pass through such a stretch are not judged (see [`crate::metrics`]).
    pub off_reference: bool,
}

/// Where the mission is, as the runner knows it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MissionView {
    /// Mission time [s]; `None` before the scenario started.
    pub t: Option<f64>,
    /// The ground has finished (landing done, disarmed or aborted): nothing more is recorded.
    pub finished: bool,
}

/// What the sensors produced this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensed {
    /// The IMU sample (`None` during an IMU outage).
    pub imu: Option<ImuReading>,
    /// A mocap pose whose latency has elapsed, if one arrived this tick.
    pub pose: Option<MocapSample>,
}

impl Sensed {
    /// The IMU sample through `f` (e.g. into a datagram).
    pub fn map_imu<T>(&self, f: impl FnOnce(ImuReading) -> T) -> Option<T> {
        self.imu.map(f)
    }
}

/// Everything a simulated vehicle needs.
#[derive(Clone, Copy)]
pub struct SimVehicleConfig<'a> {
    /// The mission: start point, reference, perturbation (17).
    pub scenario: &'a Scenario,
    /// Realism profile (sensors, motor lag).
    pub profile: &'a Profile,
    /// Seed of every random source.
    pub seed: u64,
    /// Rigid-body parameters of the plant.
    pub body: RigidBodyParams,
    /// Rotors: duty → thrust → wrench.
    pub airframe: &'a dyn Airframe,
    /// Scheduled sensor faults.
    pub faults: &'a FaultPlan,
    /// Keep the samples (CSV, figures); metrics never need them.
    pub record: bool,
}

/// The simulated vehicle.
pub struct SimVehicle<'a> {
    scenario: &'a Scenario,
    airframe: &'a dyn Airframe,
    faults: &'a FaultPlan,
    body: RigidBody,
    lag: Option<MotorLag>,
    imu: Imu,
    mocap: Mocap,
    perturbation: PerturbationEval<'a>,
    /// The reference's z_d prepared for the airborne test of every tick.
    ref_z: SignalEval<'a>,
    gravity: Vector3<f64>,
    prev_vel: Vector3<f64>,
    acc: MetricsAccumulator,
    record: bool,
    samples: Vec<Sample>,
    next_sample: u64,
    last_t_in_window: Option<f64>,
    /// The Euler attitude of the current state and the sines and cosines of its φ, θ,
    /// extracted once per tick by `sense` for `step`.
    euler: Option<(AttitudeState, EulerTrig)>,
    /// Thrust of each rotor against what the airframe promises (the profile's
    /// `motors.thrust_scale`) [1].
    rotor_scale: [f64; 4],
    /// Linear drag per world axis [N·s/m] (the profile's `plant.drag_n_s_m`); all zero: none.
    drag: Vector3<f64>,
    /// The profile's constant wind [m/s], to which the scenario's wind signals add.
    wind_const: Vector3<f64>,
    /// The last IMU reading delivered, repeated while the fault plan freezes the IMU.
    last_imu: Option<ImuReading>,
    /// The last pose delivered before a mocap freeze (what a frozen stream repeats).
    last_pose: Option<MocapSample>,
    /// Total commanded thrust / weight of the last step [1]: the IMU's vibration scale.
    rotor_load: f64,
}

impl<'a> SimVehicle<'a> {
    /// At rest on the floor below the reference's start point, heading its start yaw.
    pub fn new(cfg: SimVehicleConfig<'a>) -> Self {
        let scenario = cfg.scenario;
        let r0 = scenario.reference.sample(0.0);
        let start = RigidState::at_rest(Vector3::new(r0.x[0], r0.y[0], 0.0), r0.psi[0]);
        let dt_plant = TICK_S / f64::from(PLANT_SUBSTEPS);
        let perturbed =
            beta_order(&scenario.perturbation).map(|s| !is_zero(s, scenario.duration_s));
        let capacity = if cfg.record {
            (scenario.duration_s / SAMPLE_PERIOD_S).ceil() as usize + 2
        } else {
            0
        };
        Self {
            scenario,
            airframe: cfg.airframe,
            faults: cfg.faults,
            body: RigidBody::new(cfg.body, start),
            lag: (cfg.profile.motor_lag_s > 0.0)
                .then(|| MotorLag::new(cfg.profile.motor_lag_s, dt_plant)),
            imu: Imu::new(cfg.profile.imu, cfg.seed),
            mocap: Mocap::new(cfg.profile.mocap, cfg.seed),
            perturbation: PerturbationEval::new(&scenario.perturbation),
            ref_z: SignalEval::new(&scenario.reference.z),
            gravity: Vector3::new(0.0, 0.0, cfg.body.gravity),
            prev_vel: start.vel,
            acc: MetricsAccumulator::new(perturbed),
            record: cfg.record,
            samples: Vec::with_capacity(capacity),
            next_sample: 0,
            last_t_in_window: None,
            euler: None,
            rotor_scale: cfg.profile.motors.thrust_scale,
            drag: Vector3::from(cfg.profile.plant.drag_n_s_m),
            wind_const: Vector3::from(cfg.profile.plant.wind_m_s),
            last_imu: None,
            last_pose: None,
            rotor_load: 0.0,
        }
    }

    /// Wind at mission time `t` [s] (`None`: before the mission; the profile's constant alone).
    fn wind(&self, t: Option<f64>) -> Vector3<f64> {
        let w = &self.scenario.wind;
        match t {
            Some(t) => {
                self.wind_const
                    + Vector3::new(
                        signal_value(&w.x, t),
                        signal_value(&w.y, t),
                        signal_value(&w.z, t),
                    )
            }
            None => self.wind_const,
        }
    }

    /// The true state.
    pub fn state(&self) -> &RigidState {
        self.body.state()
    }

    /// True once a terminal crash condition was met (tilt past π/2, the box, non-finite): the
    /// runners stop there. Outcome crashes only show in [`Metrics::crashed`].
    pub fn crashed(&self) -> bool {
        self.acc.crashed()
    }

    /// Step 1 of a tick: the sensors at the current state, at runner time `now` and mission time
    /// `mission_t` (for the fault plan).
    pub fn sense(&mut self, now: Duration, mission_t: Option<f64>) -> Sensed {
        let state = *self.body.state();
        // Specific force from the velocity change over the last tick: what an accelerometer reads.
        let accel_world = (state.vel - self.prev_vel) / TICK_S;
        self.prev_vel = state.vel;
        let specific = state.attitude().inverse() * (accel_world - self.gravity);
        let (euler, trig) = state.euler_and_trig();
        self.euler = Some((euler, trig));
        let imu = if self.faults.imu_out(mission_t) {
            None
        } else if self.faults.imu_frozen(mission_t) && self.last_imu.is_some() {
            self.last_imu
        } else {
            Some(self.imu.read(&state, &euler, &specific, self.rotor_load))
        };
        if imu.is_some() {
            self.last_imu = imu;
        }
        let imu = imu.map(|mut r| {
            if self.faults.imu_spike(mission_t) {
                r.gyro[0] += IMU_SPIKE_RAD_S;
            }
            r
        });
        // The yaw of this state's Euler attitude, taken above (a capture needs it).
        let mut pose = self.mocap.update_with_psi(now, &state, || euler.psi);
        if let Some(p) = &mut pose {
            match self.last_pose {
                // The content of the last pose before the fault, the stamp of this one.
                Some(last) if self.faults.mocap_frozen(mission_t) => {
                    (p.pos, p.psi) = (last.pos, last.psi);
                }
                _ => self.last_pose = Some(*p),
            }
        }
        Sensed { imu, pose }
    }

    /// Step 2 of a tick: applies `duty` (fractions, clamped to 0..=1) for the next millisecond.
    pub fn step(&mut self, duty: &[f64; 4], mission: MissionView, observed: &Observed) {
        let state = *self.body.state();
        let (euler, trig) = self.euler.take().unwrap_or_else(|| state.euler_and_trig());
        let duration = self.scenario.duration_s;
        let in_window = mission
            .t
            .filter(|t| !mission.finished && (0.0..=duration + 1e-9).contains(t));
        let delta = match in_window {
            Some(t) => {
                let mut d = self.perturbation.at(t);
                d.z += self.faults.updraft(t);
                d
            }
            None => Delta::default(),
        };
        if let Some(t) = in_window {
            self.observe(t, &state, &euler, duty, &delta, observed);
        }
        self.acc.check_crash(
            mission.t.unwrap_or(0.0),
            &state.pos.into(),
            state.cos_tilt(),
            duty,
        );

        let dist = wrench_with(&delta, &trig, self.body.params());
        let dt_plant = TICK_S / f64::from(PLANT_SUBSTEPS);
        let mut command = duty.map(|d| self.airframe.duty_to_thrust(d.clamp(0.0, 1.0)));
        for (c, k) in command.iter_mut().zip(self.rotor_scale) {
            *c *= k;
        }
        let body = self.body.params();
        self.rotor_load = command.iter().sum::<f64>() / (body.mass * body.gravity);
        if self.drag != Vector3::zeros() {
            // The wind is held over the millisecond, like the perturbation.
            let wind = self.wind(mission.t);
            self.body.set_drag(self.drag, wind);
        }
        match &mut self.lag {
            Some(lag) => {
                // Each RK4 stage sees the wrench of the rotors' lagged thrusts at its instant.
                self.airframe.step_lagged(
                    &mut self.body,
                    lag,
                    &command,
                    &dist,
                    dt_plant,
                    PLANT_SUBSTEPS,
                );
            }
            None => {
                let input = self.airframe.unmix(&command);
                self.body.step_n(&input, &dist, dt_plant, PLANT_SUBSTEPS);
            }
        }
    }

    fn observe(
        &mut self,
        t: f64,
        state: &RigidState,
        e: &AttitudeState,
        duty: &[f64; 4],
        delta: &Delta,
        obs: &Observed,
    ) {
        self.last_t_in_window = Some(t);
        let pwm_pct = duty.map(|d| 100.0 * d);
        // Only the reference altitude is needed every tick, in closed form where it has one;
        // the values of the four signals only at the sample ticks. Same formulas, same value.
        let ref_airborne = self.ref_z.value(t) <= -AIRBORNE_Z_M;
        self.acc.observe_tick(&TickObservation {
            t,
            pwm_pct,
            ref_airborne,
            on_floor: self.body.on_floor(),
            failsafe: obs.failsafe,
            off_reference: obs.off_reference,
        });
        // Sample k is taken on the first tick at or after k·10 ms of mission time; a runner that
        // skipped ticks (a stalled machine) resumes on the next boundary instead of catching up.
        if t + 1e-9 < self.next_sample as f64 * SAMPLE_PERIOD_S {
            return;
        }
        self.next_sample = (t / SAMPLE_PERIOD_S + 1e-6).floor() as u64 + 1;
        // The entries 0 of `reference.sample(t)`, bit for bit, without the derivatives.
        let [x_d, y_d, z_d, psi_d] = self.scenario.reference.values(t);
        let sp = obs.setpoint.unwrap_or_default();
        let b = obs.beta12.map(f64::from);
        let s = Sample {
            t,
            pos_d: [x_d, y_d, z_d],
            pos: state.pos.into(),
            psi_d,
            psi: e.psi,
            theta_d: f64::from(sp.theta_d),
            phi_d: f64::from(sp.phi_d),
            theta: e.theta,
            phi: e.phi,
            theta_rate_d: f64::from(sp.theta_rate_d),
            phi_rate_d: f64::from(sp.phi_rate_d),
            theta_rate: e.theta_rate,
            phi_rate: e.phi_rate,
            psi_rate: e.psi_rate,
            u_tilde: f64::from(sp.u_tilde),
            tau_psi_tilde: f64::from(sp.tau_psi_tilde),
            pwm_pct,
            delta: *delta,
            // This tick's perturbation was taken at `t`: its gates are reused.
            gate: self.perturbation.gates_beta(t),
            beta: [
                b[0],
                b[1],
                b[2],
                b[3],
                f64::from(obs.beta3[0]),
                f64::from(obs.beta3[1]),
            ],
        };
        self.acc.observe_sample(&s);
        if self.record {
            self.samples.push(s);
        }
    }

    /// The figures of merit and the samples. `sim_s` is the last mission time flown inside the
    /// scenario window.
    pub fn finish(
        self,
        profile: &str,
        seed: u64,
        wall_s: f64,
        link: LinkCounts,
    ) -> (Metrics, Vec<Sample>) {
        let sim_s = self.last_t_in_window.unwrap_or(0.0);
        let m = self
            .acc
            .finish(&self.scenario.name, profile, seed, sim_s, wall_s, link);
        (m, self.samples)
    }
}

#[cfg(test)]
mod tests;
