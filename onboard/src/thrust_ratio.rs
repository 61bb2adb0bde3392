//! Thrust-ratio estimator: how much specific force the plant makes per unit the model expects,
//! from the accelerometer (the idea of PX4's `mc_hover_thrust_estimator`, fitted as a slope).
//!
//! ```text
//! f = R(η̂) f_b                    measured specific force, world frame (NED) [m/s²]
//! u = c_τm · R(η̂)(−e3)            the model's thrust acceleration: c = u_sent / m_model through a
//!                                 first-order lag of the model's motor time constant τm
//! f ≈ r u + d                     r: thrust ratio, d: every other force / mass (constant here)
//! r̂ → clamp(cov(u, f) / var(u), R_MIN, R_MAX)   exponentially weighted over WINDOW_S, pooled
//!                                 over the three axes, at most MAX_RATE_PER_S; held while
//!                                 var(u) < MIN_VARIANCE
//! ```
//! The linearization (14) then sends `u/r̂` for the `u` it wants (`crate::controller`), so the
//! plant accelerates as the model says. r̂ holds the part of a thrust-to-mass error that grows with
//! the commanded acceleration: a mass the software does not know, a thrust constant off
//! (`pwm.max_thrust_n`), a payload. Why a slope and not the plain ratio |f|/c: a constant force d
//! (the perturbations of (17), wind, a vertical push) enters f as an offset. A ratio would take a
//! vertical d for a lighter vehicle and scale the whole thrust vector, so a 0.5 m/s² δz (paper-18)
//! would cost 5 % of the horizontal authority (measured: paper-18 `ideal` MAE ξ 1.38 → 4.41 mm).
//! The fit leaves d to the integral states β of the paper's law, which hold constants, and takes
//! only what they cannot: the error proportional to the thrust. Where the thrust vector does not
//! vary (a hover) r is not observable and not needed: the mass error is then a constant that β
//! holds.
//!
//! Updated only when the measurement means what the equation says ([`RatioInput::usable`]): the
//! motors run, the vehicle has lifted off the floor ([`crate::liftoff`]; on the floor f is the
//! normal force whatever the rotors do, and the fit would see a slope of zero and drive r̂ to its
//! minimum), and the thrust sent is within [`MIN_THRUST_FRACTION`, `MAX_THRUST_FRACTION`] of the
//! rotors' total and not saturated in the mixer or PWM map (then `u_sent` is not what the rotors
//! make). Otherwise the statistics hold. At arm everything restarts at r̂ = 1 (the model).
//!
//! Before the lift-off the floor says one thing: the thrust sent has not lifted the vehicle. When
//! the ground asks for a climb that does not happen, r̂ is lowered to what lifts it
//! ([`ThrustRatio::update`], [`FLOOR_MARGIN`]).
//!
//! Why this is not in the paper's law: (9) assumes the model's m and holds the error in the
//! integral states β, which only hold a constant; a mass error gives δ = (m_model/m_true − 1)·(the
//! commanded specific force), which varies with the commanded acceleration
//! (docs/paper-to-code.md, "Thrust-ratio estimator").
//!
//! Sans-IO: `dt` is passed in, no allocation.

/// Gravity [m/s²] (the floor's bound).
const G: f64 = 9.81;

/// Exponential window of the fit [s], > 0.
///
/// The paper trajectories' fastest thrust-vector swing (y of (15), 10/π rad/s) has a 2 s period;
/// 2 s covers one swing, averages the 0.05–0.15 m/s² accelerometer noise of `lab`/`harsh` (the
/// slope's noise is ≈ σ/(σ_u √(window/dt)) < 0.5 %), and is far above the motor lag (≤ 0.1 s in
/// every profile and the envelope's sweep). u carries the model's τm lag, so only a lag the model
/// does not know biases the slope (−0.5 % for a 100 ms plant against the model's 20 ms in the unit
/// test's swing).
pub const WINDOW_S: f64 = 2.0;

/// Smallest variance of u over the window that the slope is taken from [m²/s⁴], > 0: a thrust
/// vector swinging by ±1 m/s² (σ ≈ 0.7). Paper-15 swings by ±5 m/s², paper-18 by ±3.2; a hover or
/// a vertical climb does not reach it and r̂ holds.
pub const MIN_VARIANCE: f64 = 0.5;

/// Fastest change of r̂ [1/s], > 0. The ground's integral β1z holds whatever r̂ has not yet
/// learnt; a sudden step of r̂ (the fit converges within a fraction of a second on a take-off's
/// swing) would leave that β1z as a vertical step of the same size while it unwinds (measured:
/// ×1.6 overshoots the take-off by 0.37 m unlimited). At this rate a ×1.6 error is taken over in
/// ~4 s, the pace β1z follows.
pub const MAX_RATE_PER_S: f64 = 0.1;

/// Before the lift-off: how much more than gravity the model's vertical thrust acceleration may
/// be, with the vehicle still on the floor, before r̂ is lowered [1], > 0 (see
/// [`ThrustRatio::update`]). A vehicle the model describes lifts off at a margin of 0 and its
/// lift-off is seen within 0.1 s at 0.1 g; the nominal take-offs ask for at most 0.07 g
/// before the lift-off is seen (`harsh`: ũ ≥ −0.66 m/s²), so they never reach it.
pub const FLOOR_MARGIN: f64 = 0.1;
/// Time constant of the low-pass on the model's vertical thrust acceleration before the floor's
/// bound [s], > 0: the ground's ũ carries the mocap noise (σ ≈ 1 m/s² at 10 mm), and a one-sided
/// bound on its raw value would ratchet r̂ down on every noise spike (measured: mocap σ 10 mm
/// crashed 2/5 seeds unfiltered).
pub const FLOOR_FILTER_S: f64 = 0.1;
/// Fastest change of r̂ on the floor [1/s], > 0: a ×1.6 plant (r = 0.625) asked for a 0.2 g climb
/// is lifted 0.34 s later (unit test), in paper-15 with the reference.
pub const FLOOR_RATE_PER_S: f64 = 1.0;

/// Smallest r̂ [1] (a plant twice as heavy, or half as strong, as the model), > 0.
pub const R_MIN: f64 = 0.5;
/// Largest r̂ [1] (a plant half as heavy, or twice as strong, as the model), > R_MIN.
pub const R_MAX: f64 = 2.0;

/// Thrust sent below this fraction of the rotors' total maximum is not used [1], 0..1: at idle the
/// thrust map is least accurate and a landing's last centimetres (floor contact) run there. The
/// paper vehicle hovers at 0.25.
pub const MIN_THRUST_FRACTION: f64 = 0.1;
/// Thrust sent above this fraction of the rotors' total maximum is not used [1], 0..1: near full
/// duty a rotor saturates before the mixer reports it.
pub const MAX_THRUST_FRACTION: f64 = 0.9;

/// One sample for [`ThrustRatio::update`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RatioInput {
    /// Measured specific force rotated to the world frame, R(η̂)·accel [m/s²] (NED).
    pub measured_world: [f64; 3],
    /// Thrust direction in the world frame, R(η̂)·(0, 0, −1) (unit, NED).
    pub thrust_dir_world: [f64; 3],
    /// Total thrust sent to the rotors (after the mixer) / the model's mass [m/s²].
    pub commanded_m_s2: f64,
    /// Thrust sent / the rotors' total maximum [1].
    pub thrust_fraction: f64,
    /// The mixer or the PWM map limited the request.
    pub saturated: bool,
    /// Lifted off ([`crate::liftoff::LiftOff::airborne`]).
    pub airborne: bool,
}

impl RatioInput {
    /// Whether the sample measures the thrust ratio (see module docs).
    pub fn usable(&self) -> bool {
        self.airborne
            && !self.saturated
            && (MIN_THRUST_FRACTION..=MAX_THRUST_FRACTION).contains(&self.thrust_fraction)
            && self.commanded_m_s2.is_finite()
            && self
                .measured_world
                .iter()
                .chain(&self.thrust_dir_world)
                .all(|v| v.is_finite())
    }
}

/// Exponentially weighted first and second moments of u and f.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Moments {
    u: [f64; 3],
    f: [f64; 3],
    /// Σ_i u_i².
    uu: f64,
    /// Σ_i u_i f_i.
    uf: f64,
}

/// Estimator state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustRatio {
    /// The model's motor time constant τm [s], ≥ 0 ([`crate::vehicle::VehicleParams`]).
    motor_tau_s: f64,
    /// c through the model's motor lag [m/s²]; `None` before the first sample since arm.
    lagged: Option<f64>,
    moments: Option<Moments>,
    ratio: f64,
    /// r̂ as last learnt airborne (1 at arm): what the floor's bound returns to when it stops
    /// biting.
    prior: f64,
    /// The model's vertical thrust acceleration c_τm·CθCφ on the floor through the
    /// [`FLOOR_FILTER_S`] low-pass [m/s²]; `None` airborne.
    floor_vertical: Option<f64>,
}

impl ThrustRatio {
    /// r̂ = 1, nothing learnt; `motor_tau_s` \[s\] is the model's motor time constant (< 0 or not
    /// finite: 0).
    pub fn new(motor_tau_s: f64) -> Self {
        ThrustRatio {
            motor_tau_s: if motor_tau_s.is_finite() {
                motor_tau_s.max(0.0)
            } else {
                0.0
            },
            lagged: None,
            moments: None,
            ratio: 1.0,
            prior: 1.0,
            floor_vertical: None,
        }
    }

    /// Back to r̂ = 1, nothing learnt (at arm).
    pub fn reset(&mut self) {
        *self = Self::new(self.motor_tau_s);
    }

    /// Advances by `dt` \[s\] (the motors run): the fit if `input` is usable (then `true`);
    /// before the lift-off, the floor's bound. On the floor the plant's vertical thrust
    /// acceleration r·c_τm·CθCφ has not exceeded g (else it would have lifted), so
    /// r̂ ≤ (1 + [`FLOOR_MARGIN`])·g/(c_τm CθCφ) (c_τm CθCφ through [`FLOOR_FILTER_S`]): r̂ moves
    /// at [`FLOOR_RATE_PER_S`] towards the lesser of that bound and its last airborne value.
    /// Since c = c_model/r̂, the bound is below r̂ exactly while the ground asks for a climb of
    /// more than FLOOR_MARGIN·g that does not happen: a plant heavier than the model is lifted
    /// off instead of sitting on the floor until the ground's integral has wound up.
    pub fn update(&mut self, input: &RatioInput, dt: f64) -> bool {
        let c = input.commanded_m_s2;
        if !c.is_finite() || !dt.is_finite() || dt <= 0.0 {
            return false;
        }
        let lagged = match self.lagged {
            Some(l) => l + (c - l) * (dt / (self.motor_tau_s + dt)),
            None => c,
        };
        self.lagged = Some(lagged);
        if !input.airborne {
            let vertical = -input.thrust_dir_world[2] * lagged;
            if !vertical.is_finite() {
                return false;
            }
            let v = self.floor_vertical.get_or_insert(vertical);
            *v += (vertical - *v) * (dt / (FLOOR_FILTER_S + dt));
            if !input.saturated && *v > 0.0 {
                let bound = (1.0 + FLOOR_MARGIN) * G / *v;
                let step = FLOOR_RATE_PER_S * dt;
                self.ratio += (self.prior.min(bound) - self.ratio).clamp(-step, step);
                self.ratio = self.ratio.clamp(R_MIN, R_MAX);
            }
            return false;
        }
        self.floor_vertical = None;
        if !input.usable() {
            return false;
        }
        let u = input.thrust_dir_world.map(|d| d * lagged);
        let f = input.measured_world;
        let dot = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let m = self.moments.get_or_insert(Moments {
            u,
            f,
            uu: dot(&u, &u),
            uf: dot(&u, &f),
        });
        let k = dt / (WINDOW_S + dt);
        for i in 0..3 {
            m.u[i] += (u[i] - m.u[i]) * k;
            m.f[i] += (f[i] - m.f[i]) * k;
        }
        m.uu += (dot(&u, &u) - m.uu) * k;
        m.uf += (dot(&u, &f) - m.uf) * k;
        let var = m.uu - dot(&m.u, &m.u);
        let cov = m.uf - dot(&m.u, &m.f);
        let r = cov / var;
        if var >= MIN_VARIANCE && r.is_finite() {
            let step = MAX_RATE_PER_S * dt;
            self.ratio += (r.clamp(R_MIN, R_MAX) - self.ratio).clamp(-step, step);
        }
        self.prior = self.ratio;
        true
    }

    /// r̂ [1], in [`R_MIN`, `R_MAX`].
    pub fn ratio(&self) -> f64 {
        self.ratio
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;

    fn sample(measured_world: [f64; 3], dir: [f64; 3], commanded: f64) -> RatioInput {
        RatioInput {
            measured_world,
            thrust_dir_world: dir,
            commanded_m_s2: commanded,
            thrust_fraction: 0.3,
            saturated: false,
            airborne: true,
        }
    }

    /// A plant `mass` times the model's, motor lag `lag_s` (the model believes 20 ms), rolling
    /// ±`roll` rad at 3 rad/s while the loop holds altitude and divides its thrust by r̂, pushed
    /// by the constant `d` [m/s²] (NED); 8 s. Returns r̂ after 2 s and at the end.
    fn fly(mass: f64, lag_s: f64, roll: f64, d: [f64; 3]) -> (f64, f64) {
        let dt = 1e-3;
        let mut est = ThrustRatio::new(0.02);
        let mut rotor = G; // thrust the rotors make / m_model [m/s²]
        let mut at_2s = 0.0;
        for i in 0..8_000 {
            let phi = roll * (3.0 * i as f64 * dt).sin();
            let dir = [0.0, phi.sin(), -phi.cos()];
            let sent = G / phi.cos() / est.ratio();
            rotor += (sent - rotor) * dt / lag_s;
            let f = [0, 1, 2].map(|k| rotor / mass * dir[k] + d[k]);
            assert!(est.update(&sample(f, dir, sent), dt));
            if i == 1_999 {
                at_2s = est.ratio();
            }
        }
        (at_2s, est.ratio())
    }

    #[test]
    fn learns_a_heavy_plant_and_leaves_a_constant_force_alone() {
        // The perturbations of (17) as constant forces: δz 0.5 up, δx 0.25.
        let d = [0.25, 0.0, -0.5];
        // (mass, plant lag, bound on |r̂/want − 1| at 8 s), want = 1/mass. Measured: +0.003 % at
        // ×1.6 / 20 ms, −0.53 % at ×1.6 / 100 ms (the lag the model does not know), +0.003 % at ×1
        // with the force (a ratio |f|/c would read 1.05), −0.005 % at ×0.6.
        for (mass, lag, bound) in [
            (1.6, 0.02, 1e-4),
            (1.6, 0.1, 1e-2),
            (1.0, 0.02, 1e-4),
            (0.6, 0.02, 1e-4),
        ] {
            let want = 1.0 / mass;
            let (at_2s, end) = fly(mass, lag, 0.4, d);
            // On its way at the rate limit after 2 s (measured 0.8307 and 1.1693: 1.69 s at
            // 0.1 /s once the window has seen its first swing).
            if mass != 1.0 {
                assert!(
                    (at_2s - 1.0).abs() <= 2.0 * MAX_RATE_PER_S && (at_2s - 1.0).abs() > 0.15,
                    "×{mass} lag {lag}: {at_2s}"
                );
            }
            assert!(
                (end / want - 1.0).abs() < bound,
                "×{mass} lag {lag}: {at_2s} {end}"
            );
        }
    }

    #[test]
    fn a_hover_or_a_vertical_force_alone_holds_the_model() {
        // No swing of the thrust vector: nothing to fit, r̂ stays 1 even on a heavy plant (the
        // integral states hold its constant error).
        let (_, end) = fly(1.6, 0.02, 0.0, [0.0, 0.0, -0.5]);
        assert_eq!(end, 1.0);
    }

    #[test]
    fn holds_when_not_usable_and_restarts_at_one() {
        let mut est = ThrustRatio::new(0.02);
        let up = [0.0, 0.0, -1.0];
        let good = sample([0.0, 0.0, -G], up, 2.0 * G);
        for bad in [
            // On the floor with the thrust sent below (1 + FLOOR_MARGIN) g: nothing learnt.
            RatioInput {
                airborne: false,
                commanded_m_s2: G,
                ..good
            },
            RatioInput {
                saturated: true,
                ..good
            },
            RatioInput {
                thrust_fraction: 0.05,
                ..good
            },
            RatioInput {
                thrust_fraction: 0.95,
                ..good
            },
            sample([f64::NAN, 0.0, -G], up, G),
            sample([0.0, 0.0, -G], up, f64::INFINITY),
        ] {
            assert!(!est.update(&bad, 1e-3), "{bad:?}");
        }
        assert!(!est.update(&good, f64::NAN));
        // A non-finite direction on the floor must not poison the floor's filter.
        let nan_floor = RatioInput {
            airborne: false,
            ..sample([0.0, 0.0, -G], [0.0, 0.0, f64::NAN], 2.0 * G)
        };
        assert!(!est.update(&nan_floor, 1e-3));
        assert_eq!(est.floor_vertical, None);
        assert_eq!(est.ratio(), 1.0);
        assert_eq!(est.moments, None);
    }

    /// `secs` of a ±0.4 rad roll at 3 rad/s on a plant whose specific force is `gain`·(the model's)
    /// (0: the floor, which reads gravity whatever the thrust).
    fn swing(est: &mut ThrustRatio, gain: f64, secs: u32) {
        for i in 0..secs * 1_000 {
            let phi = 0.4 * (3.0 * f64::from(i) * 1e-3).sin();
            let dir = [0.0, phi.sin(), -phi.cos()];
            let c = G / phi.cos();
            let f = if gain == 0.0 {
                [0.0, 0.0, -G]
            } else {
                dir.map(|x| gain * c * x)
            };
            est.update(&sample(f, dir, c), 1e-3);
        }
    }

    #[test]
    fn the_ratio_is_rate_limited_bounded_and_reset_to_one() {
        // A plant that makes 3× the model's thrust: at most 0.1 /s, then clamped to R_MAX.
        let mut est = ThrustRatio::new(0.0);
        swing(&mut est, 3.0, 1);
        assert!(est.ratio() > 1.0 && est.ratio() <= 1.0 + MAX_RATE_PER_S + 1e-9);
        swing(&mut est, 3.0, 11);
        assert_eq!(est.ratio(), R_MAX);
        est.reset();
        assert_eq!(est.ratio(), 1.0);
        // On the floor the reading does not follow the thrust at all: slope 0, clamped to R_MIN.
        swing(&mut est, 0.0, 6);
        assert_eq!(est.ratio(), R_MIN);
    }

    /// On the floor, the ground asking for a climb of `climb` [m/s²] (ũ = −climb) from a plant
    /// `mass` times the model's: ticks until it lifts (r·c > g), and r̂ then.
    fn take_off(mass: f64, climb: f64) -> (u32, f64) {
        let mut est = ThrustRatio::new(0.02);
        let up = [0.0, 0.0, -1.0];
        let mut rotor = G / est.ratio();
        for i in 0..5_000 {
            let sent = (G + climb) / est.ratio();
            rotor += (sent - rotor) * 1e-3 / 0.02;
            if rotor / mass > G {
                return (i, est.ratio());
            }
            let floor = RatioInput {
                airborne: false,
                ..sample([0.0, 0.0, -G], up, sent)
            };
            assert!(!est.update(&floor, 1e-3));
        }
        (5_000, est.ratio())
    }

    #[test]
    fn on_the_floor_a_climb_that_does_not_happen_lowers_the_ratio_until_it_lifts() {
        // ×1.6 asked for 2 m/s² (0.2 g, above the margin): lifts once r̂ < (G + 2)/(1.6 G) = 0.752,
        // falling at 1 /s once the 0.1 s filter has seen the request (measured 342 ticks, r̂ 0.741).
        let (ticks, r) = take_off(1.6, 2.0);
        assert!((335..350).contains(&ticks), "{ticks} {r}");
        assert!(r < 0.75 && r > 0.735, "{r}");
        // The nominal take-offs' largest climb request before their lift-off is seen (harsh,
        // 0.66 m/s²) on a plant that cannot lift at it: r̂ never moves.
        assert_eq!(take_off(1.6, 0.66), (5_000, 1.0));
    }

    #[test]
    fn the_floor_bound_lets_go_when_the_request_ends() {
        // A climb request that does not lift, then the ground asks for hover again (a noise spike
        // on ũ): r̂ goes back to its last airborne value (1) instead of ratcheting down.
        let mut est = ThrustRatio::new(0.02);
        let up = [0.0, 0.0, -1.0];
        let floor = |est: &mut ThrustRatio, c_model: f64, ticks: u32| {
            for _ in 0..ticks {
                let sent = c_model / est.ratio();
                let s = RatioInput {
                    airborne: false,
                    ..sample([0.0, 0.0, -G], up, sent)
                };
                est.update(&s, 1e-3);
            }
        };
        floor(&mut est, G + 3.0, 300);
        let low = est.ratio();
        // 0.3 s at the 1 /s limit (the filter starts at the first sample's request).
        assert!((low - 0.7).abs() < 1e-9, "{low}");
        floor(&mut est, G, 1_000);
        assert_eq!(est.ratio(), 1.0);
    }
}
