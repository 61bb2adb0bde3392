//! IMU plausibility and the coast across a short IMU gap. Sans-IO, no allocation.
//!
//! [`ImuGuard::check`] refuses a sample the attitude estimator must not see:
//! - **spike**: a value not finite, a rate beyond the gyro's full scale ([`GYRO_FULL_SCALE`]),
//!   or, in flight, a gyro step larger than `imu_gyro_jump` from the last
//!   accepted sample (the airframe cannot change its rate that fast in one sample). At most
//!   [`MAX_SPIKE_RUN`] steps in a row are refused: a rate that stays is real (a collision) and is
//!   taken;
//! - **stale**: a timestamp that does not advance past the last accepted one (a driver handing
//!   the same sample again, or a clock that went back);
//! - **frozen**, in flight only: more than `imu_frozen_samples` samples in a row bit-identical in
//!   all six axes. A live sensor's noise (and a flying airframe's vibration) makes even two in a
//!   row rare; a hung driver re-reading a stale register delivers them on time for ever. On the
//!   ground a sensor at rest may be constant, hence in flight only; a noise-free simulated sensor
//!   is constant in a steady hover too, so `imu_frozen_samples = 0` turns the test off (sim-link
//!   does that for profiles without an IMU model).
//!
//! A refused sample is treated as a missing one. While flying, the node coasts across the gap
//! ([`Coast`]): from the last accepted sample it integrates the body rates with the torque the
//! motors were last commanded (ω̇ = J⁻¹·τ) and feeds the estimator synthetic samples, so the
//! attitude loop keeps damping what it believes the airframe does instead of freezing its
//! attitude. The supervisor cuts the motors only once no real sample has been accepted for
//! `imu_lost_s`.

use core::time::Duration;

use crate::backend::ImuSample;
use crate::estimator::euler_rates;
use crate::law::AttitudeState;

/// Gyro full scale [rad/s]: 2000 °/s, the largest range of the usual MEMS IMUs (MPU-6000,
/// ICM-42688, BMI088). A reading beyond it is not a measurement.
pub const GYRO_FULL_SCALE: f64 = 34.9;
/// Longest run of gyro steps refused as spikes before the new rate is believed.
pub const MAX_SPIKE_RUN: u32 = 3;
/// Coasting starts when the newest accepted sample is this old \[s\]: two missed 1 kHz samples,
/// so one late sample (scheduling jitter) does not count as a gap.
pub const COAST_AFTER: Duration = Duration::from_millis(2);

/// Why a sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImuFault {
    /// Not finite, beyond full scale, or an implausible gyro step.
    Spike,
    /// Timestamp not after the last accepted sample's.
    Stale,
    /// Bit-identical to the previous samples beyond `imu_frozen_samples`.
    Frozen,
}

/// Refused samples per kind, and gaps coasted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ImuFaultCounts {
    /// Samples refused as spikes.
    pub spikes: u64,
    /// Samples refused as stale.
    pub stale: u64,
    /// Samples refused as frozen.
    pub frozen_samples: u64,
    /// Runs of frozen samples (each one event).
    pub freezes: u64,
    /// Gaps coasted (each one event).
    pub gaps: u64,
    /// Ticks flown on a synthetic sample.
    pub coast_ticks: u64,
}

/// Plausibility state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ImuGuard {
    /// The newest sample received (accepted or not), for the frozen test.
    prev: Option<([f64; 3], [f64; 3])>,
    /// How many received samples in a row equalled their predecessor bit for bit.
    same_run: u32,
    /// The newest accepted sample's time and gyro.
    accepted: Option<(Duration, [f64; 3])>,
    spike_run: u32,
    counts: ImuFaultCounts,
}

fn bits(v: &[f64; 3]) -> [u64; 3] {
    v.map(f64::to_bits)
}

impl ImuGuard {
    /// Counters so far.
    pub fn counts(&self) -> ImuFaultCounts {
        self.counts
    }

    /// Checks one sample; `flying` enables the in-flight tests, `frozen_samples` and
    /// `gyro_jump` [rad/s] are the failsafe config's `imu_frozen_samples`, `imu_gyro_jump`.
    /// `Err` carries the reason and whether it starts a new run of that fault (log it once).
    pub fn check(
        &mut self,
        s: &ImuSample,
        flying: bool,
        frozen_samples: u32,
        gyro_jump: f64,
    ) -> Result<(), (ImuFault, bool)> {
        let identical = self
            .prev
            .is_some_and(|(g, a)| bits(&g) == bits(&s.gyro) && bits(&a) == bits(&s.accel));
        self.prev = Some((s.gyro, s.accel));
        // 0 turns the test off (a noise-free simulated sensor).
        let frozen_after = if frozen_samples == 0 {
            u32::MAX
        } else {
            frozen_samples
        };
        let was_frozen = self.same_run > frozen_after;
        self.same_run = if identical {
            self.same_run.saturating_add(1)
        } else {
            0
        };
        let in_range = s.gyro.iter().all(|g| g.is_finite() && g.abs() <= GYRO_FULL_SCALE)
            // No range on the accelerometer: touchdown is seen as the impact's deceleration,
            // which a rigid floor (the simulator's) makes arbitrarily large, and a real
            // saturated sensor reads full scale, not beyond.
            && s.accel.iter().all(|a| a.is_finite());
        if !in_range {
            self.counts.spikes += 1;
            return Err((ImuFault::Spike, true));
        }
        if self.accepted.is_some_and(|(at, _)| s.at <= at) {
            self.counts.stale += 1;
            return Err((ImuFault::Stale, true));
        }
        if flying && self.same_run > frozen_after {
            self.counts.frozen_samples += 1;
            if !was_frozen {
                self.counts.freezes += 1;
            }
            return Err((ImuFault::Frozen, !was_frozen));
        }
        let step = self.accepted.map_or(0.0, |(_, g)| {
            (0..3).map(|i| (s.gyro[i] - g[i]).abs()).fold(0.0, f64::max)
        });
        if flying && step > gyro_jump && self.spike_run < MAX_SPIKE_RUN {
            self.spike_run += 1;
            self.counts.spikes += 1;
            return Err((ImuFault::Spike, self.spike_run == 1));
        }
        self.spike_run = 0;
        self.accepted = Some((s.at, s.gyro));
        Ok(())
    }

    /// Counts one coasted tick, and a new gap when `first`.
    pub fn note_coast(&mut self, first: bool) {
        self.counts.coast_ticks += 1;
        if first {
            self.counts.gaps += 1;
        }
    }
}

/// Dead reckoning across an IMU gap from the last accepted sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coast {
    /// Body rates p, q, r [rad/s].
    omega: [f64; 3],
    /// Specific force held from the last sample [m/s²].
    accel: [f64; 3],
    /// Attitude propagated alongside (the `ideal` estimator's "exact" attitude).
    att: AttitudeState,
}

impl Coast {
    /// Starts from the last accepted sample and the attitude estimated from it.
    pub fn start(last: &ImuSample, att: AttitudeState) -> Self {
        Self {
            omega: last.gyro,
            accel: last.accel,
            att,
        }
    }

    /// Advances by `dt` \[s\] under body torque `torque` [N·m] with inertia diag `inertia`
    /// [kg·m²] (ω̇ = J⁻¹·τ, the gyroscopic term neglected over a gap of tenths of a second) and
    /// returns the synthetic sample for `now`.
    pub fn step(
        &mut self,
        now: Duration,
        dt: f64,
        torque: [f64; 3],
        inertia: [f64; 3],
    ) -> ImuSample {
        let dt = if dt.is_finite() {
            dt.clamp(0.0, 0.01)
        } else {
            0.0
        };
        for i in 0..3 {
            let w = self.omega[i] + torque[i] / inertia[i] * dt;
            if w.is_finite() {
                self.omega[i] = w.clamp(-GYRO_FULL_SCALE, GYRO_FULL_SCALE);
            }
        }
        let a = &mut self.att;
        let r = euler_rates(a.phi, a.theta, self.omega);
        if r.iter().all(|v| v.is_finite()) {
            a.phi += r[0] * dt;
            a.theta += r[1] * dt;
            a.psi = common::angle::wrap_pi(a.psi + r[2] * dt);
            [a.phi_rate, a.theta_rate, a.psi_rate] = r;
        }
        ImuSample {
            at: now,
            gyro: self.omega,
            accel: self.accel,
            exact_attitude: Some(self.att),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;

    fn sample(ms: u64, gyro: [f64; 3]) -> ImuSample {
        ImuSample {
            at: Duration::from_millis(ms),
            gyro,
            accel: [0.0, 0.0, -G],
            exact_attitude: None,
        }
    }

    #[test]
    fn a_frozen_sensor_is_refused_after_the_plausible_run_in_flight_only() {
        let mut g = ImuGuard::default();
        let s = |ms| sample(ms, [0.01, -0.02, 0.003]);
        // On the ground a constant reading is fine.
        for ms in 0..50 {
            assert_eq!(g.check(&s(ms), false, 10, 5.0), Ok(()));
        }
        // In flight: 10 more identical ones are still taken, the 11th is a freeze (one event).
        let mut g = ImuGuard::default();
        for ms in 0..=10 {
            assert_eq!(g.check(&s(ms), true, 10, 5.0), Ok(()), "{ms}");
        }
        assert_eq!(
            g.check(&s(11), true, 10, 5.0),
            Err((ImuFault::Frozen, true))
        );
        assert_eq!(
            g.check(&s(12), true, 10, 5.0),
            Err((ImuFault::Frozen, false))
        );
        // A changed sample ends it.
        assert_eq!(
            g.check(&sample(13, [0.011, -0.02, 0.003]), true, 10, 5.0),
            Ok(())
        );
        let c = g.counts();
        assert_eq!((c.freezes, c.frozen_samples), (1, 2));
        // 0: off.
        let mut g = ImuGuard::default();
        for ms in 0..100 {
            assert_eq!(g.check(&s(ms), true, 0, 5.0), Ok(()), "{ms}");
        }
    }

    #[test]
    fn spikes_and_stale_timestamps_are_refused_and_a_lasting_rate_is_believed() {
        let mut g = ImuGuard::default();
        assert_eq!(g.check(&sample(1, [0.0; 3]), true, 10, 5.0), Ok(()));
        assert_eq!(
            g.check(&sample(2, [f64::NAN, 0.0, 0.0]), true, 10, 5.0),
            Err((ImuFault::Spike, true))
        );
        assert_eq!(
            g.check(&sample(3, [0.0, 40.0, 0.0]), true, 10, 5.0),
            Err((ImuFault::Spike, true))
        );
        assert_eq!(
            g.check(&sample(1, [0.1, 0.0, 0.0]), true, 10, 5.0),
            Err((ImuFault::Stale, true))
        );
        // One sample 8 rad/s off: a spike; the next normal one is taken.
        assert_eq!(
            g.check(&sample(4, [8.0, 0.0, 0.0]), true, 10, 5.0),
            Err((ImuFault::Spike, true))
        );
        assert_eq!(g.check(&sample(5, [0.01, 0.0, 0.0]), true, 10, 5.0), Ok(()));
        // A step that lasts: refused MAX_SPIKE_RUN times, then believed.
        for ms in 6..9 {
            assert!(
                g.check(&sample(ms, [9.0, 0.0, 0.0]), true, 10, 5.0)
                    .is_err()
            );
        }
        assert_eq!(g.check(&sample(9, [9.0, 0.0, 0.0]), true, 10, 5.0), Ok(()));
        assert_eq!(g.counts().spikes, 6);
        assert_eq!(g.counts().stale, 1);
    }

    #[test]
    fn the_coast_integrates_the_commanded_torque() {
        let last = ImuSample {
            at: Duration::ZERO,
            gyro: [0.5, 0.0, 0.0],
            accel: [0.0, 0.0, -G],
            exact_attitude: None,
        };
        let mut c = Coast::start(&last, AttitudeState::default());
        let j = [0.0036, 0.0037, 0.007];
        // A torque braking the roll rate: −0.5 rad/s undone in 50 ms at 10 rad/s².
        let tau = [-10.0 * j[0], 0.0, 0.0];
        let mut s = last;
        for k in 1..=50 {
            s = c.step(Duration::from_millis(k), 0.001, tau, j);
        }
        assert!(s.gyro[0].abs() < 1e-9, "{:?}", s.gyro);
        // φ: ∫ (0.5 − 10 t) dt over 50 ms = 12.5 mrad.
        let phi = s.exact_attitude.expect("attitude").phi;
        // Semi-implicit Euler (rate first) at 1 ms: 12.25 mrad.
        assert!((phi - 0.0125).abs() < 3e-4, "φ {phi}");
        assert_eq!(s.accel, last.accel);
    }
}
