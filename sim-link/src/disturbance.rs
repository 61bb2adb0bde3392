//! Perturbations (17) turned into the force and torque that enter the plant (1).
//!
//! The paper states the perturbations in the units of model (4): accelerations
//! δ = (δx, δy, δz) [m/s²] and angular accelerations (δφ, δθ, δψ) [rad/s²], related to
//! the physical ones by δξ = m·(δx, δy, δz) and δη = J·W(φ, θ)·(δφ, δθ, δψ). Both are
//! subtracted in (1), so a positive δz pushes the vehicle up (NED z is down), exactly as
//! z̈ = ũ − δz in (4).
//!
//! The lockstep runner evaluates this once per 1 kHz control tick and holds it over the
//! plant step of that millisecond: the perturbations of (17) vary on a
//! time scale of seconds, and W changes little in 1 ms, so the hold costs nothing in
//! accuracy and keeps sines and W out of the hot loop.

use common::waveform::tanh_exact;
use ground::scenario::Perturbation;
use ground::waveform::Signal;
use nalgebra::Vector3;

use onboard::estimator::EulerTrig;

use crate::plant::{DisturbanceWrench, RigidBodyParams, w_times, w_times_with};

/// One sample of the perturbation in model-(4) units.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Delta {
    /// δx [m/s²].
    pub x: f64,
    /// δy [m/s²].
    pub y: f64,
    /// δz [m/s²].
    pub z: f64,
    /// δφ [rad/s²].
    pub phi: f64,
    /// δθ [rad/s²].
    pub theta: f64,
    /// δψ [rad/s²].
    pub psi: f64,
}

impl Delta {
    /// True when every channel is exactly zero (no perturbation at all).
    pub fn is_zero(&self) -> bool {
        [self.x, self.y, self.z, self.phi, self.theta, self.psi]
            .iter()
            .all(|v| *v == 0.0)
    }
}

/// Value of a scenario signal at `t` [s] without its derivatives.
///
/// The perturbation is needed 1000 times per simulated second and only as a value, so this
/// walks the tree and computes the value alone. It predates `Signal::value` (ground's
/// value-only path, which takes `sin_cos().0` where this takes `sin()`); the two are kept
/// apart because the flights' pinned figures were measured with this one, and merging them
/// would first need a bit-for-bit comparison over the scenarios' perturbations.
pub fn signal_value(signal: &Signal, t: f64) -> f64 {
    match signal {
        Signal::Const { value } => *value,
        Signal::Sin {
            amp,
            omega,
            omega_per_pi,
            phase,
        } => amp * ((omega + omega_per_pi / std::f64::consts::PI) * t + phase).sin(),
        Signal::Gate { t1, t2, p1, p2 } => gate(t, *t1, *t2, *p1, *p2),
        Signal::Rise { t0, p } => 0.5 * (1.0 + tanh_exact((t - t0) * p)),
        Signal::Step { .. } | Signal::Ramp { .. } | Signal::Table { .. } | Signal::Poly(_) => {
            signal.eval(t)[0]
        }
        Signal::Sum { terms } => terms.iter().map(|s| signal_value(s, t)).sum(),
        Signal::Product { factors } => factors.iter().map(|s| signal_value(s, t)).product(),
    }
}

/// The gate (16) at `t` [s].
#[inline]
fn gate(t: f64, t1: f64, t2: f64, p1: f64, p2: f64) -> f64 {
    0.25 * (tanh_exact((t - t1) * p1) + 1.0) * (1.0 - tanh_exact((t - t2) * p2))
}

/// The perturbation of a scenario prepared once for evaluation at every 1 kHz tick.
///
/// Gives exactly [`signal_value`]'s values for each channel. Channels of the paper's shape (17),
/// `(c + amp·sin(ω t + phase)) · gate`, are evaluated in closed form: ω is combined once,
/// no tree is walked, and a gate shared by several channels (all four of (17) share one) is
/// evaluated once per tick. The closed form is the tree's arithmetic with its identities
/// removed: the sum folds from −0 (−0 + c = c) and the product from 1 (1 · x = x), so the
/// bits are the same. Other channels fall back to [`signal_value`].
#[derive(Debug, Clone)]
pub struct PerturbationEval<'a> {
    /// In [`Delta`] field order: x, y, z, φ, θ, ψ.
    channels: [Channel<'a>; 6],
    /// Distinct gates (t1, t2, p1, p2) of the closed-form channels.
    gates: Vec<[f64; 4]>,
    /// Their values at `gate_t`, reused every tick.
    gate_values: Vec<f64>,
    /// The time [s] of the last [`Self::at`] (NaN before the first), for [`Self::gates_beta`].
    gate_t: f64,
}

#[derive(Debug, Clone)]
enum Channel<'a> {
    Const(f64),
    /// (offset + amp·sin(w t + phase)) · gates[gate].
    GatedSine {
        offset: f64,
        amp: f64,
        w: f64,
        phase: f64,
        gate: usize,
    },
    /// scale · gates[gate]: `Product[Const, Gate]`, e.g. the reference altitude of (15), (18).
    ScaledGate {
        scale: f64,
        gate: usize,
    },
    Tree(&'a Signal),
}

impl<'a> Channel<'a> {
    /// The closed form of `s` if it has one, its gate added to `gates` unless already there.
    fn prepare(s: &'a Signal, gates: &mut Vec<[f64; 4]>) -> Self {
        let mut gate_index = |t1: f64, t2: f64, p1: f64, p2: f64| {
            let key = [t1, t2, p1, p2];
            let same = |g: &[f64; 4]| g.map(f64::to_bits) == key.map(f64::to_bits);
            gates.iter().position(same).unwrap_or_else(|| {
                gates.push(key);
                gates.len() - 1
            })
        };
        match s {
            Signal::Const { value } => Channel::Const(*value),
            Signal::Product { factors } => match factors.as_slice() {
                [Signal::Const { value }, Signal::Gate { t1, t2, p1, p2 }] => Channel::ScaledGate {
                    scale: *value,
                    gate: gate_index(*t1, *t2, *p1, *p2),
                },
                [Signal::Sum { terms }, Signal::Gate { t1, t2, p1, p2 }] => {
                    match terms.as_slice() {
                        [
                            Signal::Const { value },
                            Signal::Sin {
                                amp,
                                omega,
                                omega_per_pi,
                                phase,
                            },
                        ] => Channel::GatedSine {
                            offset: *value,
                            amp: *amp,
                            w: omega + omega_per_pi / std::f64::consts::PI,
                            phase: *phase,
                            gate: gate_index(*t1, *t2, *p1, *p2),
                        },
                        _ => Channel::Tree(s),
                    }
                }
                _ => Channel::Tree(s),
            },
            _ => Channel::Tree(s),
        }
    }

    /// [`signal_value`] at `t` [s], given the values `g` of the gates at `t`.
    #[inline]
    fn value(&self, t: f64, g: &[f64]) -> f64 {
        match *self {
            Channel::Const(v) => v,
            Channel::GatedSine {
                offset,
                amp,
                w,
                phase,
                gate,
            } => (offset + amp * (w * t + phase).sin()) * g[gate],
            // The product folds from 1: (1 · scale) · gate = scale · gate.
            Channel::ScaledGate { scale, gate } => scale * g[gate],
            Channel::Tree(s) => signal_value(s, t),
        }
    }

    /// [`gate_of`] at `t` [s], given the values `g` of the gates at `t`: 1 for a constant, the
    /// gate of a closed form (its product folds from 1 and the gate of its other factor is 1:
    /// 1 · 1 · gate = gate).
    #[inline]
    fn gate(&self, t: f64, g: &[f64]) -> f64 {
        match *self {
            Channel::Const(_) => 1.0,
            Channel::GatedSine { gate, .. } | Channel::ScaledGate { gate, .. } => g[gate],
            Channel::Tree(s) => gate_of(s, t),
        }
    }
}

/// One signal prepared for its value at every tick: exactly [`signal_value`], in the closed
/// forms of [`PerturbationEval`] where it has one.
#[derive(Debug, Clone)]
pub struct SignalEval<'a> {
    channel: Channel<'a>,
    gates: Vec<[f64; 4]>,
}

impl<'a> SignalEval<'a> {
    /// Prepares `s` for [`Self::value`].
    pub fn new(s: &'a Signal) -> Self {
        let mut gates = Vec::new();
        let channel = Channel::prepare(s, &mut gates);
        Self { channel, gates }
    }

    /// `signal_value(s, t)`, bit for bit.
    pub fn value(&self, t: f64) -> f64 {
        let mut g = [0.0; 1];
        match self.gates.as_slice() {
            [] => self.channel.value(t, &[]),
            [[t1, t2, p1, p2]] => {
                g[0] = gate(t, *t1, *t2, *p1, *p2);
                self.channel.value(t, &g)
            }
            _ => unreachable!("one channel has at most one gate"),
        }
    }
}

impl<'a> PerturbationEval<'a> {
    /// Prepares `p` for [`Self::at`].
    pub fn new(p: &'a Perturbation) -> Self {
        let mut gates: Vec<[f64; 4]> = Vec::new();
        let channels =
            [&p.x, &p.y, &p.z, &p.phi, &p.theta, &p.psi].map(|s| Channel::prepare(s, &mut gates));
        let gate_values = vec![0.0; gates.len()];
        Self {
            channels,
            gates,
            gate_values,
            gate_t: f64::NAN,
        }
    }

    /// The perturbation at `t` [s], model-(4) units.
    pub fn at(&mut self, t: f64) -> Delta {
        for (v, &[t1, t2, p1, p2]) in self.gate_values.iter_mut().zip(&self.gates) {
            *v = gate(t, t1, t2, p1, p2);
        }
        self.gate_t = t;
        let g = &self.gate_values;
        let [x, y, z, phi, theta, psi] = &self.channels;
        Delta {
            x: x.value(t, g),
            y: y.value(t, g),
            z: z.value(t, g),
            phi: phi.value(t, g),
            theta: theta.value(t, g),
            psi: psi.value(t, g),
        }
    }

    /// [`gate_of`] of each channel at `t` [s], in β order (z, ψ, x, y, θ, φ, [`beta_order`]):
    /// the gates of the last [`Self::at`] when it was at this `t` (the recorder's sample
    /// follows the tick's perturbation), computed afresh otherwise.
    pub fn gates_beta(&self, t: f64) -> [f64; 6] {
        let [x, y, z, phi, theta, psi] = &self.channels;
        let beta = [z, psi, x, y, theta, phi];
        if t.to_bits() == self.gate_t.to_bits() {
            beta.map(|c| c.gate(t, &self.gate_values))
        } else {
            beta.map(|c| match c {
                Channel::Const(_) => 1.0,
                Channel::Tree(s) => gate_of(s, t),
                Channel::GatedSine { gate: i, .. } | Channel::ScaledGate { gate: i, .. } => {
                    let [t1, t2, p1, p2] = self.gates[*i];
                    gate(t, t1, t2, p1, p2)
                }
            })
        }
    }
}

/// The gate (16) factor of a perturbation channel at `t`: the product of its `gate`
/// and `rise` factors (1 if it has none).
pub fn gate_of(signal: &Signal, t: f64) -> f64 {
    match signal {
        Signal::Gate { .. } | Signal::Rise { .. } => signal_value(signal, t),
        Signal::Product { factors } => factors.iter().map(|f| gate_of(f, t)).product(),
        Signal::Sum { terms } => terms.iter().map(|f| gate_of(f, t)).fold(0.0, f64::max),
        _ => 1.0,
    }
}

/// True when the signal is exactly zero at 1001 points spread over `duration_s`.
pub fn is_zero(signal: &Signal, duration_s: f64) -> bool {
    (0..=1000).all(|i| signal.value(duration_s * i as f64 / 1000.0) == 0.0)
}

/// Channels of a perturbation in β order (z, ψ, x, y, θ, φ).
pub fn beta_order(p: &Perturbation) -> [&Signal; 6] {
    [&p.z, &p.psi, &p.x, &p.y, &p.theta, &p.phi]
}

/// δξ = m·δ_lin (world frame) and δη = J·W(φ, θ)·δ_ang (body frame) at attitude (φ, θ) [rad].
pub fn wrench(delta: &Delta, phi: f64, theta: f64, params: &RigidBodyParams) -> DisturbanceWrench {
    wrench_of(delta, params, |ang| w_times(phi, theta, ang))
}

/// [`wrench`] at the attitude of `trig`, reusing its sines and cosines ([`w_times_with`]).
pub fn wrench_with(delta: &Delta, trig: &EulerTrig, params: &RigidBodyParams) -> DisturbanceWrench {
    wrench_of(delta, params, |ang| w_times_with(trig, ang))
}

#[inline]
fn wrench_of(
    delta: &Delta,
    params: &RigidBodyParams,
    w: impl FnOnce(&Vector3<f64>) -> Vector3<f64>,
) -> DisturbanceWrench {
    let lin = Vector3::new(delta.x, delta.y, delta.z);
    let ang = Vector3::new(delta.phi, delta.theta, delta.psi);
    DisturbanceWrench {
        force: lin * params.mass,
        torque: w(&ang).component_mul(&params.inertia),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{BodyWrench, RigidBody, RigidState, euler_rates};

    /// Each channel walked on its own: the reference the prepared form must equal.
    fn delta_at(p: &Perturbation, t: f64) -> Delta {
        let [x, y, z, phi, theta, psi] =
            [&p.x, &p.y, &p.z, &p.phi, &p.theta, &p.psi].map(|s| signal_value(s, t));
        Delta {
            x,
            y,
            z,
            phi,
            theta,
            psi,
        }
    }

    #[test]
    fn value_only_evaluation_matches_the_scenario_signals() {
        let p = Perturbation::paper17();
        let mut seen_on = false;
        for i in 0..=10_000 {
            let t = i as f64 * 0.01;
            let a = p.at(t);
            let d = delta_at(&p, t);
            let b = [d.x, d.y, d.z, d.psi, d.theta, d.phi];
            for c in 0..6 {
                assert!(
                    (a[c] - b[c]).abs() <= 1e-12 * (1.0 + a[c].abs()),
                    "t={t} channel {c}"
                );
            }
            seen_on |= d.psi > 2.5;
        }
        assert!(seen_on);
        let rise = Signal::Rise { t0: 2.0, p: 3.0 };
        for t in [0.0, 1.9, 2.0, 2.5, 9.0] {
            assert!((signal_value(&rise, t) - rise.value(t)).abs() < 1e-15);
        }
    }

    #[test]
    fn prepared_perturbation_equals_delta_at_bit_for_bit() {
        // The paper's (17) in closed form, and other shapes through the fallback.
        let mut other = Perturbation::paper17();
        other.theta = Signal::product(vec![
            Signal::Rise { t0: 30.0, p: 2.0 },
            Signal::sin_per_pi(0.1, 3.0),
        ]);
        other.phi = Signal::product(vec![
            Signal::sum(vec![Signal::constant(-0.05), Signal::sin_per_pi(0.3, 0.7)]),
            Signal::gate(20.0, 60.0, 0.5, 0.5),
        ]);
        other.y = Signal::constant(0.125);
        for p in [Perturbation::paper17(), other] {
            let mut prepared = PerturbationEval::new(&p);
            for i in 0..=20_000 {
                let t = i as f64 * 0.005;
                let (a, b) = (prepared.at(t), delta_at(&p, t));
                let bits = |d: Delta| [d.x, d.y, d.z, d.phi, d.theta, d.psi].map(f64::to_bits);
                assert_eq!(bits(a), bits(b), "t={t}");
            }
        }
        // Different gates are not confused with one another.
        let mut p2 = Perturbation::paper17();
        p2.y = Signal::gate(30.0, 60.0, 0.5, 0.5);
        let d = PerturbationEval::new(&p2).at(25.0);
        assert_eq!(d.y, signal_value(&p2.y, 25.0));
        assert!(d.y < 0.1 && d.x > 0.2, "{d:?}");
        // (17) multiplies four channels by one gate: it is evaluated once per tick.
        let p = Perturbation::paper17();
        let prepared = PerturbationEval::new(&p);
        assert_eq!(prepared.gates.len(), 1);
        assert!(matches!(prepared.channels[0], Channel::GatedSine { .. }));
    }

    #[test]
    fn scaled_gate_and_reused_gates_are_bit_for_bit() {
        // A `const · gate` channel (the closed form of the references' z_d) and a tree.
        let mut p = Perturbation::paper17();
        p.theta = Signal::product(vec![
            Signal::constant(-0.5),
            Signal::gate(5.0, 95.0, 0.95, 0.95),
        ]);
        p.phi = Signal::product(vec![
            Signal::Rise { t0: 30.0, p: 2.0 },
            Signal::sin_per_pi(0.1, 3.0),
        ]);
        let mut prepared = PerturbationEval::new(&p);
        assert!(matches!(prepared.channels[4], Channel::ScaledGate { .. }));
        assert_eq!(prepared.gates.len(), 2, "(17)'s gate and θ's");
        let bits = |g: [f64; 6]| g.map(f64::to_bits);
        for i in 0..=22_000 {
            let t = i as f64 * 0.005 - 5.0;
            let want = beta_order(&p).map(|c| gate_of(c, t));
            // Before this tick's perturbation (computed afresh), then after it (reused).
            assert_eq!(bits(prepared.gates_beta(t)), bits(want), "t={t}");
            let d = prepared.at(t);
            assert_eq!(
                d.theta.to_bits(),
                signal_value(&p.theta, t).to_bits(),
                "t={t}"
            );
            assert_eq!(bits(prepared.gates_beta(t)), bits(want), "t={t}");
        }
        // A single signal prepared on its own: the reference altitudes of (15), (18) and others.
        let r = ground::trajectory::Reference::paper18();
        for s in [&r.z, &r.x, &r.psi, &p.phi, &p.x] {
            let one = SignalEval::new(s);
            for i in 0..=22_000 {
                let t = i as f64 * 0.005 - 5.0;
                assert_eq!(
                    one.value(t).to_bits(),
                    signal_value(s, t).to_bits(),
                    "t={t}"
                );
            }
        }
        assert!(matches!(
            SignalEval::new(&r.z).channel,
            Channel::ScaledGate { .. }
        ));
    }

    #[test]
    fn level_wrench_is_mass_and_inertia_scaled() {
        let p = RigidBodyParams::paper();
        let d = Delta {
            x: 0.25,
            y: 0.2,
            z: 0.5,
            phi: 0.0,
            theta: 0.0,
            psi: 3.0,
        };
        let w = wrench(&d, 0.0, 0.0, &p);
        assert!((w.force - Vector3::new(0.25, 0.2, 0.5) * p.mass).norm() < 1e-15);
        assert!((w.torque - Vector3::new(0.0, 0.0, 3.0 * p.inertia.z)).norm() < 1e-15);
    }

    #[test]
    fn tilted_yaw_perturbation_decelerates_psi_by_delta_psi() {
        // With no rates and no rotor torque, (4) gives ψ̈ = −δψ at any attitude; check the
        // plant reproduces it through δη = J W δ_ang at a tilted attitude.
        let p = RigidBodyParams {
            gravity: 0.0,
            ..RigidBodyParams::paper()
        };
        let (phi, theta) = (0.3, -0.2);
        let q = nalgebra::UnitQuaternion::from_euler_angles(phi, theta, 0.0);
        let s = RigidState {
            pos: Vector3::new(0.0, 0.0, -1.0),
            vel: Vector3::zeros(),
            q: *q.quaternion(),
            omega: Vector3::zeros(),
        };
        let mut body = RigidBody::new(p, s).without_floor();
        let d = Delta {
            psi: 3.0,
            ..Delta::default()
        };
        let dt = 1e-5;
        let w = wrench(&d, phi, theta, &p);
        body.step(&BodyWrench::default(), &w, dt);
        let e = body.state().euler();
        let rates = euler_rates(e.phi, e.theta, &body.state().omega);
        assert!((rates.z / dt - (-3.0)).abs() < 1e-3, "{}", rates.z / dt);
        assert!((rates.x / dt).abs() < 1e-3 && (rates.y / dt).abs() < 1e-3);
    }
}
