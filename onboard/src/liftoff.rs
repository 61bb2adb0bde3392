//! Lift-off detector: has the vehicle left the floor since it was armed?
//!
//! On the floor the accelerometer reads the normal force, so the measured specific force is g
//! whatever the rotors push: a thrust estimator fed with it would learn that the vehicle is
//! lighter than it is (see [`crate::thrust_ratio`]). The onboard has no height, so lift-off is
//! seen in the only signal it has, the vertical acceleration a_z from the accelerometer
//! ([`crate::vertical_speed::vertical_accel`], NED): while the vehicle sits on the floor its true
//! vertical acceleration is zero, so the reading's mean is the accelerometer's bias b̂; once the
//! bias-corrected reading has integrated to an upward speed of [`LIFTOFF_SPEED_M_S`] the vehicle
//! is climbing and so airborne. Airborne ends at a touchdown, seen as the impact: an upward
//! vertical acceleration beyond [`IMPACT_M_S2`], more than the ground's law can command (a vehicle
//! that hops off the floor at arm and lands again, as a plant lighter than the model does while the
//! reference still sits on the floor, is on the floor again), or at the next arm ([`LiftOff::reset`]).
//!
//! ```text
//! on the floor:  b̂ += (a_z − b̂)·α,  α = max(1/n, dt/(τ + dt))    (n: samples so far)
//!                v̂ += (a_z − b̂ − v̂/τ)·dt                          (leaky, τ = FLOOR_TAU_S)
//! ```
//! The 1/n term makes b̂ the plain mean of the first τ/dt samples, so a bias is learnt from the
//! first samples on rather than leaking into v̂ as a step at power-up (a 0.08 m/s² bias
//! learnt from zero at τ = 2 s would integrate to 0.12 m/s and fake a lift-off).
//!
//! Known limit: a touchdown softer than [`IMPACT_M_S2`] is not seen; [`crate::thrust_ratio`] keeps
//! out of a slow landing's last moments by its lower thrust bound.
//!
//! Sans-IO: `dt` is passed in, no allocation.

use crate::estimator::EulerTrig;
use crate::vertical_speed::vertical_accel_with;

/// Upward speed estimate at which the vehicle counts as airborne [m/s], > 0.
///
/// The paper's take-off gate climbs at up to 0.24 m/s; 0.05 m/s is reached 0.29 s after a
/// lift-off at 0.2 m/s² and is 3σ of the speed noise that 0.5 m/s² of rotor vibration (the
/// `realistic` IMU) leaves in the leaky integral (σ ≈ 0.5·√(dt·τ/2) ≈ 0.016 m/s).
pub const LIFTOFF_SPEED_M_S: f64 = 0.05;

/// Time constant of the floor's bias estimate and of the speed integral's leak [s], > 0.
///
/// Long against a lift-off (a climb at 0.2 m/s² still integrates to 0.05 m/s in 0.29 s: the
/// speed is a·t·e^(−t/τ)), short against a bias that drifts while the vehicle waits on the floor.
pub const FLOOR_TAU_S: f64 = 2.0;

/// Upward vertical acceleration (bias-corrected) that means the floor stopped a descent [m/s²]
/// (positive). The ground's law commands at most 2 g upwards (`u_tilde_min` = −2 g) and the thrust ratio
/// makes the plant follow it, so 3 g is beyond flight; the lockstep's floor stops the vehicle in one
/// 1 ms tick (a 0.1 m/s touchdown reads 100 m/s²), landing legs over a few milliseconds (0.1 m/s
/// in 3 ms is 33 m/s²).
pub const IMPACT_M_S2: f64 = 3.0 * 9.81;

/// Range of [`LiftOff::floor_gain`] [1]: a consumer MEMS accelerometer after calibration is within
/// a few percent; a reading outside ±10 % is a fault, not a gain to divide by.
pub const FLOOR_GAIN_RANGE: [f64; 2] = [0.9, 1.1];

/// Lift-off detector state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiftOff {
    bias: f64,
    speed: f64,
    samples: u64,
    airborne: bool,
    gain: f64,
}

impl Default for LiftOff {
    fn default() -> Self {
        Self::new()
    }
}

impl LiftOff {
    /// On the floor, nothing learnt, gain 1.
    pub fn new() -> Self {
        LiftOff {
            bias: 0.0,
            speed: 0.0,
            samples: 0,
            airborne: false,
            gain: 1.0,
        }
    }

    /// Advances by `dt` \[s\] with attitude `euler` (φ, θ, ψ) \[rad\] and the body specific force
    /// `accel` [m/s²] (FRD). `armed`: the motors run (only an armed vehicle can lift off; a
    /// disarmed one only learns the floor's bias). Non-finite input is ignored.
    pub fn update(&mut self, euler: [f64; 3], accel: [f64; 3], dt: f64, armed: bool) {
        self.update_with(&EulerTrig::new(euler[0], euler[1]), accel, dt, armed);
    }

    /// [`Self::update`] with the sines and cosines of the attitude's φ, θ already taken (the
    /// node's tick takes them once for all its stages); ψ plays no part.
    pub fn update_with(&mut self, trig: &EulerTrig, accel: [f64; 3], dt: f64, armed: bool) {
        let a = vertical_accel_with(trig, accel);
        if !a.is_finite() || !dt.is_finite() {
            return;
        }
        if self.airborne {
            // NED: an upward acceleration is negative.
            if a - self.bias < -IMPACT_M_S2 {
                self.airborne = false;
                self.speed = 0.0;
            }
            return;
        }
        let dt = dt.clamp(0.0, 0.05);
        self.samples = self.samples.saturating_add(1);
        let alpha = (1.0 / self.samples as f64).max(dt / (FLOOR_TAU_S + dt));
        self.bias += (a - self.bias) * alpha;
        self.speed += (a - self.bias - self.speed / FLOOR_TAU_S) * dt;
        // NED: negative is up.
        if armed && self.speed < -LIFTOFF_SPEED_M_S {
            self.airborne = true;
        }
    }

    /// True from a lift-off until a touchdown or the next [`LiftOff::reset`].
    pub fn airborne(&self) -> bool {
        self.airborne
    }

    /// The accelerometer's gain along gravity as the floor measured it before the last arm [1]:
    /// the mean reading of the vertical specific force on the floor over g, (g − b̂)/g, limited
    /// to [`FLOOR_GAIN_RANGE`] (1 before the first arm). It holds a scale error of the axis that
    /// reads the thrust (body z on a level floor), less the bias along it over g. Taken at arm
    /// (motors still, no vibration) and held, so the first moments of a climb before the
    /// lift-off is seen do not leak into it.
    pub fn floor_gain(&self) -> f64 {
        self.gain
    }

    /// At arm: on the floor again, speed zero; the learnt bias is kept and the floor's gain
    /// taken from it.
    pub fn reset(&mut self) {
        self.airborne = false;
        self.speed = 0.0;
        if self.samples > 0 {
            let g = 9.81;
            self.gain = ((g - self.bias) / g).clamp(FLOOR_GAIN_RANGE[0], FLOOR_GAIN_RANGE[1]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;

    /// Body specific force of a level vehicle with vertical acceleration `a_up` [m/s²] upwards
    /// and an accelerometer bias `bias` on z.
    fn level(a_up: f64, bias: f64) -> [f64; 3] {
        [0.0, 0.0, -G - a_up + bias]
    }

    #[test]
    fn a_biased_accelerometer_on_the_floor_is_never_airborne() {
        let mut l = LiftOff::new();
        // 5 s disarmed, then 20 s armed on the floor, with a 0.15 m/s² bias.
        for i in 0..25_000 {
            l.update([0.0; 3], level(0.0, -0.15), 1e-3, i >= 5_000);
            if i == 5_000 {
                l.reset();
            }
        }
        assert!(!l.airborne());
    }

    #[test]
    fn a_gentle_climb_is_seen_within_half_a_second() {
        let mut l = LiftOff::new();
        for _ in 0..5_000 {
            l.update([0.0; 3], level(0.0, 0.1), 1e-3, true);
        }
        let mut ticks = 0;
        while !l.airborne() {
            l.update([0.0; 3], level(0.2, 0.1), 1e-3, true);
            ticks += 1;
            assert!(ticks < 1_000, "not airborne after 1 s at 0.2 m/s²");
        }
        // v = a t e^(−t/τ) reaches 0.05 m/s at t ≈ 0.29 s.
        assert!((280..300).contains(&ticks), "{ticks}");
        // Held through any flight acceleration up to the law's 2 g, and at rest (a hover).
        for _ in 0..100 {
            l.update([0.0; 3], level(2.0 * G, 0.1), 1e-3, true);
        }
        for _ in 0..5_000 {
            l.update([0.0; 3], level(0.0, 0.1), 1e-3, true);
        }
        assert!(l.airborne());
        l.reset();
        assert!(!l.airborne());
    }

    #[test]
    fn a_touchdown_impact_ends_airborne_and_a_new_climb_starts_it_again() {
        let mut l = LiftOff::new();
        for _ in 0..1_000 {
            l.update([0.0; 3], level(0.0, 0.0), 1e-3, true);
        }
        for _ in 0..300 {
            l.update([0.3, 0.0, 0.0], level(1.0, 0.0), 1e-3, true);
        }
        assert!(l.airborne());
        // A 0.1 m/s descent stopped in one tick by the floor (tilted: the vertical part counts).
        l.update([0.3, 0.0, 0.0], level(100.0, 0.0), 1e-3, true);
        assert!(!l.airborne());
        for _ in 0..2_000 {
            l.update([0.0; 3], level(0.0, 0.0), 1e-3, true);
        }
        assert!(!l.airborne());
        for _ in 0..300 {
            l.update([0.0; 3], level(1.0, 0.0), 1e-3, true);
        }
        assert!(l.airborne());
    }

    #[test]
    fn a_bias_present_from_power_up_with_an_immediate_arm_is_no_lift_off() {
        // The `realistic` IMU's z bias, 0.15 m/s² of deterministic pseudo-noise, armed at once.
        let mut l = LiftOff::new();
        let mut x: u64 = 1;
        for _ in 0..20_000 {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            let noise = 0.15 * ((x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * 3f64.sqrt();
            l.update([0.0; 3], level(0.0, 0.08 + noise), 1e-3, true);
        }
        assert!(!l.airborne());
    }

    #[test]
    fn disarmed_never_latches() {
        let mut l = LiftOff::new();
        for _ in 0..2_000 {
            l.update([0.0; 3], level(3.0, 0.0), 1e-3, false);
        }
        assert!(!l.airborne());
    }

    #[test]
    fn the_floor_measures_the_accelerometer_gain_along_gravity() {
        let mut l = LiftOff::new();
        assert_eq!(l.floor_gain(), 1.0);
        // The realistic IMU's z: scale +2 %, bias +0.08 m/s² (reading −1.02 g + 0.08).
        for _ in 0..10_000 {
            l.update([0.0; 3], [0.0, 0.0, -1.02 * G + 0.08], 1e-3, false);
        }
        assert_eq!(l.floor_gain(), 1.0, "taken at arm");
        l.reset();
        let want = 1.02 - 0.08 / G;
        assert!((l.floor_gain() - want).abs() < 1e-9, "{}", l.floor_gain());
        // A climb afterwards does not move it.
        for _ in 0..300 {
            l.update([0.0; 3], [0.0, 0.0, -1.02 * (G + 2.0) + 0.08], 1e-3, true);
        }
        assert!(l.airborne());
        assert!((l.floor_gain() - want).abs() < 1e-9);
        let mut bad = LiftOff::new();
        bad.update([0.0; 3], [0.0, 0.0, -2.0 * G], 1e-3, false);
        bad.reset();
        assert_eq!(bad.floor_gain(), FLOOR_GAIN_RANGE[1]);
    }
}
