//! Sensor models: motion capture (pose at its own rate, noise, latency) and the IMU (raw gyro
//! and accelerometer with white noise, plus the exact attitude that only the `ideal` estimator
//! reads). Deterministic for a given seed.
//!
//! Each sensor owns its own PCG stream, so adding noise to one sensor never changes the
//! noise drawn by another.

use std::collections::VecDeque;
use std::time::Duration;

use nalgebra::Vector3;
use rand::Rng as _;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

use crate::plant::RigidState;
use crate::profile::{ImuProfile, MocapProfile};
use common::angle::wrap_pi;
use onboard::law::AttitudeState;

/// Builds the PCG stream for one random source; `stream` separates sources sharing a seed.
pub fn rng_for(seed: u64, stream: u64) -> Pcg64Mcg {
    // Spread (seed, stream) over the 128-bit state so neighbouring seeds are unrelated.
    let mix = (u128::from(seed) << 64 | u128::from(stream))
        .wrapping_mul(0x2360_ED05_1FC6_5DA4_4385_DF64_9FCC_F645);
    Pcg64Mcg::new(mix | 1)
}

fn gauss(rng: &mut Pcg64Mcg, sigma: f64) -> f64 {
    if sigma == 0.0 {
        return 0.0;
    }
    let n: f64 = StandardNormal.sample(rng);
    sigma * n
}

/// One mocap pose, stamped with the moment it was captured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapSample {
    /// Measured position, NED [m].
    pub pos: Vector3<f64>,
    /// Measured yaw [rad].
    pub psi: f64,
    /// Capture time on the simulation clock.
    pub captured_at: Duration,
}

/// Motion capture: samples the true pose at `rate_hz`, adds noise, loses a capture with
/// probability `dropout_prob` and delivers the others `latency_s` after their capture, in order.
#[derive(Debug)]
pub struct Mocap {
    profile: MocapProfile,
    period: Duration,
    latency: Duration,
    next_capture: Duration,
    in_flight: VecDeque<MocapSample>,
    rng: Pcg64Mcg,
    /// Draws the dropouts, a stream of its own so that the noise draws stay the same.
    dropout_rng: Pcg64Mcg,
}

impl Mocap {
    /// A mocap with the given profile; the first capture happens at t = 0.
    pub fn new(profile: MocapProfile, seed: u64) -> Self {
        let period = Duration::from_secs_f64(1.0 / profile.rate_hz);
        let latency = Duration::from_secs_f64(profile.latency_s);
        // Enough room for every sample that can be in flight, so `push_back` never
        // reallocates inside the loop.
        let capacity = (profile.latency_s * profile.rate_hz).ceil() as usize + 2;
        Self {
            profile,
            period,
            latency,
            next_capture: Duration::ZERO,
            in_flight: VecDeque::with_capacity(capacity),
            rng: rng_for(seed, 1),
            dropout_rng: rng_for(seed, 5),
        }
    }

    /// Captures if a capture is due at `now` (true state `state`), then returns the
    /// newest sample whose latency has elapsed, if any arrived since the last call.
    pub fn update(&mut self, now: Duration, state: &RigidState) -> Option<MocapSample> {
        self.update_with_psi(now, state, || state.euler().psi)
    }

    /// [`Self::update`] with the true yaw given by `psi` [rad] (called at a capture only): the
    /// vehicle's tick has the Euler attitude of `state` already.
    pub fn update_with_psi(
        &mut self,
        now: Duration,
        state: &RigidState,
        psi: impl FnOnce() -> f64,
    ) -> Option<MocapSample> {
        if now >= self.next_capture {
            let noise = Vector3::new(
                gauss(&mut self.rng, self.profile.pos_noise_m),
                gauss(&mut self.rng, self.profile.pos_noise_m),
                gauss(&mut self.rng, self.profile.pos_noise_m),
            );
            let psi = wrap_pi(psi() + gauss(&mut self.rng, self.profile.psi_noise_rad));
            let lost = self.profile.dropout_prob > 0.0
                && self.dropout_rng.random::<f64>() < self.profile.dropout_prob;
            if !lost {
                self.in_flight.push_back(MocapSample {
                    pos: state.pos + noise,
                    psi,
                    captured_at: now,
                });
            }
            self.next_capture += self.period;
        }
        let mut delivered = None;
        while let Some(front) = self.in_flight.front() {
            if front.captured_at + self.latency > now {
                break;
            }
            delivered = self.in_flight.pop_front();
        }
        delivered
    }
}

/// One IMU sample as the simulated sensor produces it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuReading {
    /// Body angular rate (p, q, r), FRD, with noise [rad/s].
    pub gyro: [f64; 3],
    /// Specific force in the body frame, FRD, with noise [m/s²] (level at rest ≈ (0, 0, −g)).
    pub accel: [f64; 3],
    /// The exact attitude and Euler rates, for the `ideal` estimator of the paper-comparison
    /// profile only (a real IMU has no such output).
    pub attitude: AttitudeState,
}

/// IMU: the true body rate and specific force, scaled by (1 + scale error), plus white noise,
/// a bias that starts at the profile's and random-walks, and vibration noise that grows with
/// the rotors' load (`None` profile: exact).
///
/// The order of operations is a real sensor's: the MEMS element's scale error multiplies the
/// true quantity, bias and noise add after. The walk and the vibration draw from streams of
/// their own, so switching them on leaves the white-noise draws (and the named profiles'
/// figures) unchanged.
#[derive(Debug)]
pub struct Imu {
    profile: Option<ImuProfile>,
    rng: Pcg64Mcg,
    walk_rng: Pcg64Mcg,
    vibration_rng: Pcg64Mcg,
    /// The gyro bias now (p, q, r) [rad/s]: the profile's plus the walk so far.
    gyro_bias: [f64; 3],
}

/// The IMU's sample period [s] (one sample per 1 kHz tick), the bias walk's step.
const SAMPLE_PERIOD_S: f64 = 0.001;

impl Imu {
    /// An IMU with the given noise profile.
    pub fn new(profile: Option<ImuProfile>, seed: u64) -> Self {
        Self {
            gyro_bias: profile.map_or([0.0; 3], |p| p.gyro_bias_rad_s),
            profile,
            rng: rng_for(seed, 2),
            walk_rng: rng_for(seed, 6),
            vibration_rng: rng_for(seed, 7),
        }
    }

    /// The gyro bias at the last sample (p, q, r) [rad/s].
    pub fn gyro_bias(&self) -> [f64; 3] {
        self.gyro_bias
    }

    /// Reads the sensor at the true state, given its Euler attitude (extracted once per tick by
    /// the caller), the true specific force (body frame) [m/s²] and the rotors' load
    /// `rotor_load` [1] (total thrust / weight: ~1 in hover, 0 with the motors off), which
    /// scales the vibration.
    pub fn read(
        &mut self,
        state: &RigidState,
        attitude: &AttitudeState,
        specific_force: &Vector3<f64>,
        rotor_load: f64,
    ) -> ImuReading {
        let mut gyro: [f64; 3] = state.omega.into();
        let mut accel: [f64; 3] = (*specific_force).into();
        if let Some(p) = self.profile {
            if p.gyro_bias_walk_rad_s_sqrt_s > 0.0 {
                let step = p.gyro_bias_walk_rad_s_sqrt_s * SAMPLE_PERIOD_S.sqrt();
                for b in &mut self.gyro_bias {
                    *b += gauss(&mut self.walk_rng, step);
                }
            }
            let r = &mut self.rng;
            for ((g, b), e) in gyro.iter_mut().zip(self.gyro_bias).zip(p.gyro_scale_error) {
                *g = *g * (1.0 + e) + (gauss(r, p.gyro_noise_rad_s) + b);
            }
            for ((a, b), e) in accel
                .iter_mut()
                .zip(p.accel_bias_m_s2)
                .zip(p.accel_scale_error)
            {
                *a = *a * (1.0 + e) + (gauss(r, p.accel_noise_m_s2) + b);
            }
            let load = rotor_load.max(0.0);
            let v = &mut self.vibration_rng;
            let (vg, va) = (p.vibration_gyro_rad_s * load, p.vibration_accel_m_s2 * load);
            if vg > 0.0 {
                gyro.iter_mut().for_each(|g| *g += gauss(v, vg));
            }
            if va > 0.0 {
                accel.iter_mut().for_each(|a| *a += gauss(v, va));
            }
        }
        ImuReading {
            gyro,
            accel,
            attitude: *attitude,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::Profile;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn mocap_delivers_at_its_rate_after_its_latency() {
        let mut mocap = Mocap::new(Profile::LAB.mocap, 7);
        let mut s = RigidState::at_rest(Vector3::new(1.0, 2.0, -3.0), 0.0);
        let mut got = Vec::new();
        for k in 0..100u64 {
            s.pos.x = k as f64; // position encodes the time of capture
            if let Some(m) = mocap.update(ms(k), &s) {
                got.push((k, m));
            }
        }
        // 100 Hz capture, 10 ms latency: first delivery at 10 ms, then every 10 ms.
        let times: Vec<u64> = got.iter().map(|(k, _)| *k).collect();
        assert_eq!(times, (1..10).map(|i| i * 10).collect::<Vec<_>>());
        for (k, m) in &got {
            assert_eq!(m.captured_at, ms(k - 10));
            assert!((m.pos.x - (*k - 10) as f64).abs() < 5e-3);
        }
    }

    #[test]
    fn mocap_noise_has_the_profile_sigma_and_is_deterministic() {
        let profile = Profile::LAB.mocap;
        let s = RigidState::at_rest(Vector3::zeros(), 0.0);
        let run = |seed| {
            let mut mocap = Mocap::new(profile, seed);
            (0..200_000u64)
                .filter_map(|k| mocap.update(ms(k), &s))
                .map(|m| m.pos.y)
                .collect::<Vec<_>>()
        };
        let a = run(3);
        assert_eq!(a, run(3));
        assert_ne!(a, run(4));
        let sigma = (a.iter().map(|v| v * v).sum::<f64>() / a.len() as f64).sqrt();
        assert!(
            (sigma / profile.pos_noise_m - 1.0).abs() < 0.05,
            "sigma {sigma}"
        );
    }

    #[test]
    fn ideal_imu_is_exact_and_lab_imu_is_noisy_with_the_profile_sigmas() {
        let mut s = RigidState::at_rest(Vector3::zeros(), 0.4);
        s.omega = Vector3::new(0.1, 0.2, 0.3);
        let f = Vector3::new(0.0, 0.0, -9.81);
        let e = s.euler();
        let exact = Imu::new(None, 1).read(&s, &e, &f, 1.0);
        assert_eq!(exact.gyro, [0.1, 0.2, 0.3]);
        assert_eq!(exact.accel, [0.0, 0.0, -9.81]);
        assert_eq!(exact.attitude, s.euler());
        let p = Profile::LAB.imu.expect("lab has an IMU model");
        let mut imu = Imu::new(Some(p), 1);
        let n = 20_000;
        let (mut g2, mut a2) = (0.0, 0.0);
        for _ in 0..n {
            let r = imu.read(&s, &e, &f, 1.0);
            g2 += (r.gyro[0] - 0.1).powi(2);
            a2 += (r.accel[2] + 9.81).powi(2);
            assert_eq!(r.attitude, exact.attitude);
        }
        assert!(((g2 / f64::from(n)).sqrt() / p.gyro_noise_rad_s - 1.0).abs() < 0.03);
        assert!(((a2 / f64::from(n)).sqrt() / p.accel_noise_m_s2 - 1.0).abs() < 0.03);
    }

    #[test]
    fn mocap_dropouts_lose_that_fraction_of_captures_and_keep_the_noise_draws() {
        let s = RigidState::at_rest(Vector3::zeros(), 0.0);
        let lossy = MocapProfile {
            dropout_prob: 0.2,
            ..Profile::LAB.mocap
        };
        let run = |profile| {
            let mut mocap = Mocap::new(profile, 5);
            (0..100_000u64)
                .filter_map(|k| mocap.update(ms(k), &s))
                .map(|m| (m.captured_at, m.pos.y))
                .collect::<Vec<_>>()
        };
        let all = run(Profile::LAB.mocap);
        let kept = run(lossy);
        assert_eq!(
            all.len(),
            9_999,
            "100 Hz for 100 s, the last one still in flight"
        );
        let frac = 1.0 - kept.len() as f64 / all.len() as f64;
        assert!((frac - 0.2).abs() < 0.015, "lost {frac}");
        // Every delivered capture is the one the lossless mocap delivered at that instant.
        for (t, y) in &kept {
            let i = (t.as_millis() / 10) as usize;
            assert_eq!(all[i], (*t, *y));
        }
    }

    #[test]
    fn imu_bias_adds_to_every_sample() {
        let s = RigidState::at_rest(Vector3::zeros(), 0.0);
        let f = Vector3::new(0.0, 0.0, -9.81);
        let e = s.euler();
        let p = ImuProfile {
            gyro_bias_rad_s: [0.01, -0.02, 0.03],
            accel_bias_m_s2: [0.1, 0.0, -0.2],
            ..ImuProfile::default()
        };
        let r = Imu::new(Some(p), 1).read(&s, &e, &f, 1.0);
        assert_eq!(r.gyro, [0.01, -0.02, 0.03]);
        assert_eq!(r.accel, [0.1, 0.0, -9.81 - 0.2]);
    }

    #[test]
    fn scale_error_multiplies_the_true_value_before_the_bias_adds() {
        let mut s = RigidState::at_rest(Vector3::zeros(), 0.0);
        s.omega = Vector3::new(1.0, -2.0, 0.5);
        let f = Vector3::new(0.0, 0.0, -10.0);
        let e = s.euler();
        let p = ImuProfile {
            gyro_scale_error: [0.01, -0.02, 0.0],
            accel_scale_error: [0.0, 0.0, 0.03],
            gyro_bias_rad_s: [0.1, 0.0, 0.0],
            ..ImuProfile::EXACT
        };
        let r = Imu::new(Some(p), 1).read(&s, &e, &f, 1.0);
        assert_eq!(r.gyro, [1.01 + 0.1, -1.96, 0.5]);
        assert_eq!(r.accel, [0.0, 0.0, -10.3]);
    }

    #[test]
    fn the_gyro_bias_walks_with_the_profile_sigma_per_root_second() {
        let s = RigidState::at_rest(Vector3::zeros(), 0.0);
        let f = Vector3::new(0.0, 0.0, -9.81);
        let e = s.euler();
        let walk = 1.0e-3;
        let p = ImuProfile {
            gyro_bias_walk_rad_s_sqrt_s: walk,
            ..ImuProfile::EXACT
        };
        // 400 independent IMUs for 10 s each: the bias after T has σ = walk·√T per axis.
        let mut sq = 0.0;
        let n = 400;
        for seed in 0..n {
            let mut imu = Imu::new(Some(p), seed);
            let mut last = [0.0; 3];
            for _ in 0..10_000 {
                last = imu.read(&s, &e, &f, 0.0).gyro;
            }
            assert_eq!(last, imu.gyro_bias(), "at rest the reading is the bias");
            sq += last.iter().map(|b| b * b).sum::<f64>();
        }
        let sigma = (sq / (3 * n) as f64).sqrt();
        let want = walk * 10f64.sqrt();
        // 1200 samples: the σ estimate is within ±4 % (2σ of its spread); measured 0.99.
        assert!(
            (sigma / want - 1.0).abs() < 0.04,
            "sigma {sigma}, want {want}"
        );
    }

    #[test]
    fn vibration_grows_with_the_rotor_load_and_leaves_the_white_noise_draws_alone() {
        let s = RigidState::at_rest(Vector3::zeros(), 0.0);
        let f = Vector3::new(0.0, 0.0, -9.81);
        let e = s.euler();
        let lab = Profile::LAB.imu.expect("lab has an IMU model");
        let shaky = ImuProfile {
            vibration_gyro_rad_s: 0.05,
            vibration_accel_m_s2: 1.0,
            ..lab
        };
        let rms = |p: ImuProfile, load: f64| {
            let mut imu = Imu::new(Some(p), 9);
            let n = 20_000;
            let (mut g2, mut a2) = (0.0, 0.0);
            for _ in 0..n {
                let r = imu.read(&s, &e, &f, load);
                g2 += r.gyro[1].powi(2);
                a2 += (r.accel[0]).powi(2);
            }
            ((g2 / f64::from(n)).sqrt(), (a2 / f64::from(n)).sqrt())
        };
        // Motors off: exactly the lab IMU's draws.
        let mut a = Imu::new(Some(lab), 9);
        let mut b = Imu::new(Some(shaky), 9);
        for _ in 0..100 {
            assert_eq!(a.read(&s, &e, &f, 0.0), b.read(&s, &e, &f, 0.0));
        }
        // Hover (load 1) and full throttle (load 2): σ² adds, vibration σ × load.
        for load in [1.0, 2.0] {
            let (g, acc) = rms(shaky, load);
            let want_g = (lab.gyro_noise_rad_s.powi(2) + (0.05 * load).powi(2)).sqrt();
            let want_a = (lab.accel_noise_m_s2.powi(2) + (1.0 * load).powi(2)).sqrt();
            assert!((g / want_g - 1.0).abs() < 0.03, "gyro {g} want {want_g}");
            assert!(
                (acc / want_a - 1.0).abs() < 0.03,
                "accel {acc} want {want_a}"
            );
        }
    }
}
