//! The take-off waits for the vehicle.
//!
//! The paper's scenarios start on the floor and climb on a smooth curve. A vehicle heavier than
//! the software believes (or a weak battery, a damaged prop) cannot follow at first: its thrust is
//! short until β1z has learned the difference, and meanwhile the reference climbs away from a
//! vehicle still on its legs; when it does lift off it is already seconds behind its trajectory.
//! PX4 and the Crazyflie solve this the same way: the climb does not start until a land detector
//! says the vehicle is airborne. Here: until the vehicle has risen [`LIFTED_M`] above where it sat
//! at arming, the mission clock stands still while the reference is more than [`LEAD_M`] above
//! it, and the reference holds still (no velocity feed-forward the vehicle cannot follow). β keeps
//! integrating the error, so the thrust grows until the vehicle lifts.
//!
//! A nominal vehicle never trips it: on paper-15 and paper-18 the vehicle is within 1.3 mm of the
//! climbing reference in `harsh` (0.6 mm in `lab`), far below 40 mm.
//!
//! Pure state, time passed in: the station calls [`TakeoffGate::step`] once per law step.

use std::time::Duration;

/// The reference may lead a vehicle that has not lifted off by this much before the mission clock
/// stops [m]. Below the 5 cm at which the simulator's metrics call the reference airborne (so a
/// held take-off is not counted as floor contact) and 30 times the nominal take-off lag.
pub const LEAD_M: f64 = 0.04;
/// Risen this far above its height at arming, the vehicle has lifted off and the gate opens for
/// good [m]: twice the `lab` mocap noise's worst sample, a fraction of the paper's 0.5 m climb.
pub const LIFTED_M: f64 = 0.02;

/// The take-off gate of one flight.
#[derive(Debug, Clone, PartialEq)]
pub struct TakeoffGate {
    /// Height of the vehicle at arming (NED z, down positive) [m].
    floor_z: f64,
    lifted: bool,
    holding: bool,
    last: Option<Duration>,
    waited: Duration,
}

impl TakeoffGate {
    /// A gate for a vehicle armed at height `floor_z` [m, NED].
    pub fn new(floor_z: f64) -> Self {
        Self {
            floor_z,
            lifted: false,
            holding: false,
            last: None,
            waited: Duration::ZERO,
        }
    }

    /// One step at `now` with the vehicle at `z` and the reference at `z_ref` (NED, [m]). Returns
    /// how long the mission clock must stand still for since the previous step (zero while it
    /// runs). A non-finite height holds nothing.
    pub fn step(&mut self, now: Duration, z: f64, z_ref: f64) -> Duration {
        let since = self.last.map_or(Duration::ZERO, |l| now.saturating_sub(l));
        self.last = Some(now);
        if self.lifted || !(z.is_finite() && z_ref.is_finite()) {
            self.holding = false;
            return Duration::ZERO;
        }
        if z < self.floor_z - LIFTED_M {
            self.lifted = true;
            self.holding = false;
            return Duration::ZERO;
        }
        self.holding = z - z_ref > LEAD_M;
        if self.holding {
            self.waited += since;
            since
        } else {
            Duration::ZERO
        }
    }

    /// Whether the mission clock stands still now.
    pub fn holding(&self) -> bool {
        self.holding
    }

    /// Whether the vehicle has lifted off (the gate is open for good).
    pub fn lifted(&self) -> bool {
        self.lifted
    }

    /// How long the mission clock has stood still in all [s].
    pub fn waited(&self) -> Duration {
        self.waited
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn a_vehicle_that_follows_never_stops_the_clock() {
        let mut g = TakeoffGate::new(0.0);
        // Climbing with the reference, 1 mm behind, until lifted.
        for k in 0..100u64 {
            let z_ref = -0.001 * k as f64;
            assert_eq!(g.step(ms(10 * k), z_ref + 0.001, z_ref), Duration::ZERO);
            assert!(!g.holding());
        }
        assert!(g.lifted());
        assert_eq!(g.waited(), Duration::ZERO);
    }

    #[test]
    fn a_vehicle_on_its_legs_holds_the_clock_until_it_lifts() {
        let mut g = TakeoffGate::new(0.0);
        assert_eq!(g.step(ms(0), 0.0, -0.03), Duration::ZERO);
        // The reference 41 mm above a vehicle still on the floor: every step's time is held.
        assert_eq!(g.step(ms(10), 0.0, -0.041), ms(10));
        assert!(g.holding());
        assert_eq!(g.step(ms(30), 0.0, -0.041), ms(20));
        // Rising, but not yet lifted: held while the lead is over 40 mm, not once it is under.
        assert_eq!(g.step(ms(40), -0.0005, -0.041), ms(10));
        assert_eq!(g.step(ms(50), -0.002, -0.041), Duration::ZERO);
        assert!(!g.holding() && !g.lifted());
        assert_eq!(g.waited(), ms(40));
        // Lifted: 20 mm up. From then on nothing holds, however far the reference leads.
        assert_eq!(g.step(ms(60), -0.0201, -0.041), Duration::ZERO);
        assert!(g.lifted());
        assert_eq!(g.step(ms(70), 0.0, -0.5), Duration::ZERO);
        assert_eq!(g.waited(), ms(40));
    }

    #[test]
    fn the_arming_height_is_the_floor() {
        // A take-off pad 0.3 m above the mocap origin (z = −0.3): lifted is relative to it.
        let mut g = TakeoffGate::new(-0.3);
        g.step(ms(0), -0.3, -0.3);
        assert_eq!(g.step(ms(10), -0.31, -0.36), ms(10));
        g.step(ms(20), -0.3201, -0.36);
        assert!(g.lifted());
    }

    #[test]
    fn non_finite_heights_hold_nothing_and_a_clock_going_back_holds_zero() {
        let mut g = TakeoffGate::new(0.0);
        g.step(ms(100), 0.0, 0.0);
        assert_eq!(g.step(ms(110), f64::NAN, -0.1), Duration::ZERO);
        assert_eq!(g.step(ms(120), 0.0, f64::INFINITY), Duration::ZERO);
        assert_eq!(g.step(ms(50), 0.0, -0.1), Duration::ZERO);
        assert!(g.holding());
        assert_eq!(g.step(ms(60), 0.0, -0.1), ms(10));
    }
}
