//! The onboard estimators side by side under the realistic IMU model
//! ([`ImuProfile::REALISTIC`]): docs/estimator.md's table, its example
//! (`cargo run --release -p sim-link --example estimator_compare`) and its acceptance test
//! (`sim-link/tests/estimator.rs`) all call these.
//!
//! Two measurements:
//! - [`open_loop`]: every estimator in shadow on one 1 kHz IMU stream of a thrust-only vehicle
//!   flying a scripted attitude trajectory (so every estimator sees the same samples and the
//!   true attitude is known exactly): 5 s on the ground, then 60 s of roll/pitch manoeuvres up
//!   to ±11°, then a 20° roll held for 1 s at constant altitude: the case, where the
//!   accelerometer reads the thrust axis, (0, 0, −g/cos 20°), not gravity.
//! - [`closed_loop`]: the paper scenarios flown in the lockstep with each estimator in the
//!   loop (the `lab` profile with the realistic IMU), MAE ξ.

use std::time::Duration;

use ground::scenario::Scenario;
use nalgebra::{UnitQuaternion, Vector3};
use onboard::backend::ImuSample;
use onboard::estimator::{Estimator, EstimatorConfig, EstimatorKind};
use onboard::vehicle_node::VehicleNode;

use crate::lockstep::{FlightConfig, fly};
use crate::plant::{RigidState, VehicleAirframe, w_times};
use crate::profile::{ImuProfile, Profile};
use crate::sensors::Imu;

/// g [m/s²] of the scripted vehicle.
const G: f64 = 9.81;
/// On the ground, motors off, before the manoeuvres [s].
const GROUND_S: f64 = 5.0;
/// Roll/pitch manoeuvres in flight [s].
const MANOEUVRE_S: f64 = 60.0;
/// Ramp into the held tilt [s].
const RAMP_S: f64 = 0.2;
/// The held tilt [rad] (20°) and how long it is held [s].
const HELD_TILT_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;
const HOLD_S: f64 = 1.0;

/// The estimators compared: the default complementary filter (τ = 10 s), the complementary
/// filter at the τ = 0.5 s, and Mahony with its defaults.
pub fn candidates() -> [(&'static str, EstimatorConfig); 3] {
    let comp = EstimatorConfig {
        kind: EstimatorKind::Complementary,
        ..EstimatorConfig::default()
    };
    [
        ("complementary τ=10 s", comp),
        (
            "complementary τ=0.5 s",
            EstimatorConfig { tau_s: 0.5, ..comp },
        ),
        (
            "mahony",
            EstimatorConfig {
                kind: EstimatorKind::Mahony,
                ..EstimatorConfig::default()
            },
        ),
    ]
}

/// One estimator's open-loop figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpenLoop {
    /// RMS of the tilt error (φ and θ pooled) over the manoeuvres [rad].
    pub rms_tilt_rad: f64,
    /// Largest |φ or θ error| over the manoeuvres [rad].
    pub max_tilt_rad: f64,
    /// Estimated φ 0.5 s into the 20° hold [rad].
    pub held_at_0_5_s: f64,
    /// Estimated φ 1 s into the hold [rad].
    pub held_at_1_s: f64,
}

/// True roll, pitch [rad] and their rates [rad/s] of the manoeuvre at flight time `t` [s]:
/// two incommensurate sines per axis, ±11° at most.
fn manoeuvre(t: f64) -> ([f64; 2], [f64; 2]) {
    use std::f64::consts::TAU;
    let (a1, f1, a2, f2) = (0.12, 0.3, 0.07, 1.1);
    let (b1, g1, b2, g2) = (0.10, 0.2, 0.06, 0.7);
    let phi = a1 * (TAU * f1 * t).sin() + a2 * (TAU * f2 * t).sin();
    let dphi = a1 * TAU * f1 * (TAU * f1 * t).cos() + a2 * TAU * f2 * (TAU * f2 * t).cos();
    let theta = b1 * (TAU * g1 * t).sin() + b2 * (TAU * g2 * t).sin();
    let dtheta = b1 * TAU * g1 * (TAU * g1 * t).cos() + b2 * TAU * g2 * (TAU * g2 * t).cos();
    ([phi, theta], [dphi, dtheta])
}

/// Runs every candidate on one IMU stream under `imu` (seed `seed`), returns their figures in
/// [`candidates`] order.
pub fn open_loop(imu: ImuProfile, seed: u64) -> Vec<(&'static str, OpenLoop)> {
    open_loop_of(&candidates(), imu, seed)
}

/// [`open_loop`] for any list of (name, estimator).
pub fn open_loop_of(
    cands: &[(&'static str, EstimatorConfig)],
    imu: ImuProfile,
    seed: u64,
) -> Vec<(&'static str, OpenLoop)> {
    let mut ests: Vec<Estimator> = cands.iter().map(|(_, c)| Estimator::new(c, G)).collect();
    let mut sensor = Imu::new(Some(imu), seed);
    let psi_rate = 0.05;
    let (mut sq, mut max, mut n) = (vec![0.0; ests.len()], vec![0.0f64; ests.len()], 0u32);
    let mut held = vec![[0.0; 2]; ests.len()];
    let total_s = GROUND_S + MANOEUVRE_S + RAMP_S + HOLD_S;
    let ticks = (total_s * 1000.0).round() as u64;
    for k in 0..=ticks {
        let t = k as f64 * 1e-3;
        let flying = t >= GROUND_S;
        let ft = t - GROUND_S;
        let hold_start = MANOEUVRE_S + RAMP_S;
        let ([phi, theta], [dphi, dtheta]) = if !flying {
            ([0.0; 2], [0.0; 2])
        } else if ft < MANOEUVRE_S {
            manoeuvre(ft)
        } else if ft < hold_start {
            // The manoeuvre ends level (60 s is a whole number of every sine's periods), then
            // a linear ramp to the held roll.
            let r = (ft - MANOEUVRE_S) / RAMP_S;
            ([HELD_TILT_RAD * r, 0.0], [HELD_TILT_RAD / RAMP_S, 0.0])
        } else {
            ([HELD_TILT_RAD, 0.0], [0.0; 2])
        };
        let psi = if flying { psi_rate * ft } else { 0.0 };
        let dpsi = if flying { psi_rate } else { 0.0 };
        let omega = w_times(phi, theta, &Vector3::new(dphi, dtheta, dpsi));
        let q = UnitQuaternion::from_euler_angles(phi, theta, psi);
        let state = RigidState {
            omega,
            q: *q.quaternion(),
            ..RigidState::at_rest(Vector3::zeros(), 0.0)
        };
        // Thrust-only vehicle holding altitude: the accelerometer reads the thrust axis,
        // T/m = g/(cos φ cos θ); on the ground it reads gravity.
        let (specific, load) = if flying {
            let c = phi.cos() * theta.cos();
            (Vector3::new(0.0, 0.0, -G / c), 1.0 / c)
        } else {
            (q.inverse_transform_vector(&Vector3::new(0.0, 0.0, -G)), 0.0)
        };
        let reading = sensor.read(&state, &state.euler(), &specific, load);
        let sample = ImuSample {
            at: Duration::from_millis(k),
            gyro: reading.gyro,
            accel: reading.accel,
            exact_attitude: None,
        };
        for (i, e) in ests.iter_mut().enumerate() {
            e.set_flying(flying);
            let est = e.update(&sample, sample.at).expect("a real-IMU estimator");
            if flying && ft < MANOEUVRE_S {
                for err in [est.phi - phi, est.theta - theta] {
                    sq[i] += err * err;
                    max[i] = max[i].max(err.abs());
                }
            }
            let since_hold = ft - hold_start;
            if (since_hold - 0.5).abs() < 5e-4 {
                held[i][0] = est.phi;
            }
            if (since_hold - HOLD_S).abs() < 5e-4 {
                held[i][1] = est.phi;
            }
        }
        if flying && ft < MANOEUVRE_S {
            n += 2;
        }
    }
    cands
        .iter()
        .enumerate()
        .map(|(i, (name, _))| {
            (
                *name,
                OpenLoop {
                    rms_tilt_rad: (sq[i] / f64::from(n)).sqrt(),
                    max_tilt_rad: max[i],
                    held_at_0_5_s: held[i][0],
                    held_at_1_s: held[i][1],
                },
            )
        })
        .collect()
}

/// The `lab` profile with the realistic IMU model instead of lab's white noise.
pub fn lab_realistic() -> Profile {
    Profile {
        name: "lab+realistic-imu",
        imu: Some(ImuProfile::REALISTIC),
        ..Profile::LAB
    }
}

/// One closed-loop flight of `scenario` under `profile` with `estimator` in the loop:
/// (MAE ξ [m], crashed).
pub fn closed_loop(
    scenario: &Scenario,
    profile: Profile,
    estimator: EstimatorConfig,
    seed: u64,
) -> (f64, bool) {
    let cfg = FlightConfig::paper(scenario.clone(), profile, seed, false);
    let mut node_cfg = cfg.node_config();
    node_cfg.estimator = estimator;
    let airframe = VehicleAirframe::new(&cfg.vehicle());
    let mut node = VehicleNode::new(&node_cfg);
    let mut station = cfg.station();
    let r = fly(&cfg, &airframe, &mut node, &mut station);
    (r.metrics.mae_xi_m, r.metrics.crashed)
}
