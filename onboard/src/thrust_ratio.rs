//! Thrust-ratio estimator: how much specific force the plant makes per unit the model expects,
//! from the accelerometer (the idea of PX4's `mc_hover_thrust_estimator`, as a plain ratio).
//!
//! ```text
//! f = −accel_z                       measured specific force along the thrust axis [m/s²]
//! c = u_sent / m_model               what the model says the thrust sent gives [m/s²]
//! f̄ = LP_τ(f),  c̄ = LP_τ(c)          the same first-order low-pass on both
//! r̂ = clamp(f̄ / c̄, R_MIN, R_MAX)     ≈ (thrust efficiency)·m_model / m_true
//! ```
//! The linearization (14) then sends `u/r̂` for the `u` it wants (`crate::controller`), so the
//! plant accelerates as the model says. r̂ holds any constant thrust-to-mass error: a mass the
//! software does not know, a thrust constant off (`pwm.max_thrust_n`), a payload. Along body z the
//! specific force is thrust/mass whatever the attitude (gravity is not in an accelerometer's
//! reading), so no attitude enters.
//!
//! Updated only when the measurement means what the equation says ([`RatioInput::usable`]): the
//! motors run, the vehicle has lifted off the floor ([`crate::liftoff`]; on the floor the reading
//! is the normal force and would make r̂ believe the vehicle lighter, cutting the thrust that
//! should lift it), and the thrust sent is within [`MIN_THRUST_FRACTION`, `MAX_THRUST_FRACTION`]
//! of the rotors' total and not saturated in the mixer or PWM map (then `u_sent` is not what the
//! rotors make). Otherwise both filters hold. At arm everything restarts at r̂ = 1 (the model).
//!
//! Why this is not in the paper's law: (9) assumes the model's m and holds the error in the
//! integral states β, which only hold a constant; a mass error gives δz = (m_model/m_true − 1)(g + …)
//! that varies with the commanded acceleration (docs/paper-to-code.md, "Thrust-ratio estimator").
//!
//! Sans-IO: `dt` is passed in, no allocation.

/// Gravity the filters start from [m/s²] (only the ratio of the two matters).
const G: f64 = 9.81;

/// Time constant of the low-pass on f and c [s], > 0.
///
/// The accelerometer sees the thrust through the motor lag τm (≤ 0.1 s in every profile and the
/// envelope's sweep): with τ ≫ τm the two filtered signals differ by a relative ≈ τm/τ only while
/// the thrust changes, and the ratio is unbiased in steady flight. 1 s is 10 τm at the largest lag,
/// it averages the 0.05–0.15 m/s² accelerometer noise of `lab`/`harsh` to < 0.1 % of g, and it is
/// short against a mission (r̂ is within 2 % of its value 4 s after lift-off).
pub const TAU_S: f64 = 1.0;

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
    /// Measured specific force along the thrust axis, −accel_z (FRD) [m/s²].
    pub measured_m_s2: f64,
    /// Total thrust sent to the rotors (after the mixer) / the model's mass [m/s²].
    pub commanded_m_s2: f64,
    /// Thrust sent / the rotors' total maximum [1].
    pub thrust_fraction: f64,
    /// The mixer or the PWM map limited the request.
    pub saturated: bool,
    /// Lifted off since arm ([`crate::liftoff::LiftOff::airborne`]).
    pub airborne: bool,
}

impl RatioInput {
    /// Whether the sample measures the thrust ratio (see module docs).
    pub fn usable(&self) -> bool {
        self.airborne
            && !self.saturated
            && (MIN_THRUST_FRACTION..=MAX_THRUST_FRACTION).contains(&self.thrust_fraction)
            && self.measured_m_s2.is_finite()
            && self.commanded_m_s2.is_finite()
    }
}

/// Estimator state: the two filtered signals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustRatio {
    measured: f64,
    commanded: f64,
}

impl Default for ThrustRatio {
    fn default() -> Self {
        Self::new()
    }
}

impl ThrustRatio {
    /// r̂ = 1: both filters at g.
    pub fn new() -> Self {
        ThrustRatio {
            measured: G,
            commanded: G,
        }
    }

    /// Back to r̂ = 1 (at arm).
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// Advances both filters by `dt` \[s\] if `input` is usable; returns whether it was.
    pub fn update(&mut self, input: &RatioInput, dt: f64) -> bool {
        if !input.usable() || !dt.is_finite() || dt <= 0.0 {
            return false;
        }
        let k = dt / (TAU_S + dt);
        self.measured += (input.measured_m_s2 - self.measured) * k;
        self.commanded += (input.commanded_m_s2 - self.commanded) * k;
        true
    }

    /// r̂ [1], in [`R_MIN`, `R_MAX`].
    pub fn ratio(&self) -> f64 {
        let r = self.measured / self.commanded;
        if r.is_finite() {
            r.clamp(R_MIN, R_MAX)
        } else {
            1.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(measured: f64, commanded: f64) -> RatioInput {
        RatioInput {
            measured_m_s2: measured,
            commanded_m_s2: commanded,
            thrust_fraction: 0.3,
            saturated: false,
            airborne: true,
        }
    }

    /// A plant 1.6× heavier than the model with a first-order motor lag of `lag_s`, hovering while
    /// the loop divides its thrust by r̂: r̂ converges to 1/1.6 whatever the lag.
    fn converge(lag_s: f64) -> (f64, f64) {
        let dt = 1e-3;
        let mut est = ThrustRatio::new();
        let mut rotor = G; // thrust the rotors make / m_model [m/s²]
        let mut at_1s = 0.0;
        for i in 0..8_000 {
            // The model asks for hover plus a 1 Hz manoeuvre of ±2 m/s².
            let want = G + 2.0 * (i as f64 * dt * std::f64::consts::TAU).sin();
            let sent = want / est.ratio();
            rotor += (sent - rotor) * dt / lag_s;
            est.update(&sample(rotor / 1.6, sent), dt);
            if i == 999 {
                at_1s = est.ratio();
            }
        }
        (at_1s, est.ratio())
    }

    #[test]
    fn learns_a_heavy_plant_through_the_motor_lag() {
        // (lag, bound on |r̂/0.625 − 1| after 8 τ). Measured: 0.0015 % at 20 ms; 0.81 % at 100 ms,
        // the 1 Hz manoeuvre's ripple through the lag (in steady hover it is 0).
        for (lag, bound) in [(0.02, 1e-4), (0.1, 1e-2)] {
            let (at_1s, end) = converge(lag);
            // About 68 % of the way after one τ (measured 0.748 at 20 ms, 0.744 at 100 ms).
            assert!(at_1s < 0.76 && at_1s > 0.73, "lag {lag}: {at_1s}");
            assert!((end / 0.625 - 1.0).abs() < bound, "lag {lag}: {end}");
        }
    }

    #[test]
    fn holds_when_not_usable_and_restarts_at_one() {
        let mut est = ThrustRatio::new();
        for bad in [
            RatioInput {
                airborne: false,
                ..sample(G, 2.0 * G)
            },
            RatioInput {
                saturated: true,
                ..sample(G, 2.0 * G)
            },
            RatioInput {
                thrust_fraction: 0.05,
                ..sample(G, 2.0 * G)
            },
            RatioInput {
                thrust_fraction: 0.95,
                ..sample(G, 2.0 * G)
            },
            sample(f64::NAN, G),
            sample(G, f64::INFINITY),
        ] {
            assert!(!est.update(&bad, 1e-3), "{bad:?}");
        }
        assert!(!est.update(&sample(G, 2.0 * G), f64::NAN));
        assert_eq!(est.ratio(), 1.0);
        for _ in 0..20_000 {
            est.update(&sample(G, 2.0 * G), 1e-3);
        }
        assert!((est.ratio() - 0.5).abs() < 1e-6);
        est.reset();
        assert_eq!(est.ratio(), 1.0);
    }

    #[test]
    fn the_ratio_is_bounded() {
        let mut est = ThrustRatio::new();
        for _ in 0..20_000 {
            est.update(&sample(G, 0.2 * G), 1e-3);
        }
        assert_eq!(est.ratio(), R_MAX);
        for _ in 0..40_000 {
            est.update(&sample(0.1 * G, G), 1e-3);
        }
        assert_eq!(est.ratio(), R_MIN);
    }
}
