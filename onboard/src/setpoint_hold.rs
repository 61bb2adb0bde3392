//! Holds the last ground setpoint between the 50 Hz frames for the 1 kHz loop.
//!
//! θ̈d, φ̈d (the ẍ5d of v̇5 in the air law) are not sent by the ground. They are estimated here as the
//! difference of the rates of two consecutive frames over their send spacing. The frames carry no
//! send time, so the spacing is the arrival interval rounded to whole frame periods: link jitter below
//! half a period does not enter the estimate, one lost frame makes it a 40 ms difference (still the
//! mean acceleration over that span), and a frame arriving right behind a late one counts as one
//! period. A frame whose values equal the previous one's and that arrives less than half a period
//! after it is a duplicate and is ignored. When the previous frame is older than the extrapolation
//! horizon (and before the first pair) there is no estimate: 0. The estimate is clamped to
//! ±[`DEFAULT_ANGLE_ACC_LIMIT`] and can be low-passed ([`SetpointHold::with_acc_filter`], off by
//! default: on the paper's scenarios it changed no ideal/lab MAE by more than 1.3 %).
//!
//! θd and φd are extrapolated from the frame's arrival time: to second order (θ̇d grows by θ̈d·h)
//! for the first frame period (`DEFAULT_SECOND_ORDER_HORIZON`), then at that rate, for at most
//! `max_extrapolation` (default 200 ms = 10 frame periods; the node sets it to the failsafe's
//! `stale_after_s`, so extrapolation ends exactly when the link stops being Nominal). Past that
//! the angles freeze and their rates and accelerations are reported as zero, so the air law is
//! not asked to keep rotating towards an angle it is no longer being moved to and the failsafe's
//! level setpoint is not polluted; the failsafe supervisor decides what happens next from `age`.
//! Extrapolated angles are also kept within ±π/3, the ground law's tilt limit (a clamped axis has
//! zero rate and acceleration).
//!
//! Why 200 ms (issue 8, item 6): a loss burst on paper-15's tilted trajectory is flown on this
//! extrapolation. With 100 ms the Hold stage began levelling the vehicle mid-burst while the
//! trajectory still needed its tilt; the velocity error that built up (0.5–0.7 m/s when frames
//! returned) became a decimetre-scale excursion under the ground's bounded law. First order only:
//! the θ̈d estimate is too noisy to extrapolate that far, and 300 ms extrapolates transient rates
//! too far (figures: docs/simulator.md, "Loss bursts").
//!
//! Why: the rates' LSB is 2⁻¹¹ rad/s, so the difference's quantisation is only 0.024 rad/s², while on
//! paper-15 |φ̈d| reaches 4.3 rad/s². Without the estimate e_φ reaches 18 mrad and β3φ swings
//! ±4.8 rad/s² to make up for it; paper-15's MAE ξ is 1.40 mm without it, 0.55 mm with it and first
//! order extrapolation, 0.08 mm with the second-order hold (figures, commands and the sweep behind
//! the defaults in docs/paper-to-code.md, "θ̈d, φ̈d onboard").
//!
//! τ̃ψ is the last frame's up to 100 ms of age, then a 1 s low-pass of the frames' τ̃ψ (the yaw
//! trim, [`SetpointHold::with_yaw_trim_after`]): a yaw acceleration is not flown open loop through a
//! loss burst.
//!
//! Before the first frame, the hold returns a level, zero-rate attitude with ũ = g, which the
//! linearization (14) turns into zero thrust: nothing spins up on its own.

use core::time::Duration;

use crate::law::AttitudeSetpoint;

/// Default extrapolation horizon: 10 frame periods at 50 Hz. It is the failsafe's default
/// `stale_after_s`, and the node keeps the two equal ([`FailsafeConfig::hold_horizon`]): the
/// hold extrapolates while the link is Nominal, the Hold stage holds what was reached.
///
/// [`FailsafeConfig::hold_horizon`]: crate::failsafe_config::FailsafeConfig::hold_horizon
pub const DEFAULT_MAX_EXTRAPOLATION: Duration = crate::failsafe_config::DEFAULT_STALE_AFTER;

/// Send period of the ground's setpoint frames (50 Hz), the unit the arrival intervals are
/// rounded to.
pub const DEFAULT_FRAME_PERIOD: Duration = Duration::from_millis(20);

/// Bound of the θ̈d, φ̈d estimate \[rad/s²\]. About 5× paper-15's peak |φ̈d| (4.3 rad/s²) and
/// below the air law's own correction bound A61 = 50 rad/s², so a corrupted or jumping rate cannot
/// command more feed-forward torque than the feedback can take back.
pub const DEFAULT_ANGLE_ACC_LIMIT: f64 = 20.0;

/// Default second-order extrapolation horizon (see [`SetpointHold::with_second_order_horizon`]).
pub const DEFAULT_SECOND_ORDER_HORIZON: Duration = Duration::from_millis(20);

/// Age of the last frame past which τ̃ψ is the trim instead of that frame's value (see
/// [`SetpointHold::with_yaw_trim_after`]): five frame periods, longer than any gap of `lab`'s 1 %
/// independent loss, so only a burst sees it.
pub const DEFAULT_YAW_TRIM_AFTER: Duration = Duration::from_millis(100);

/// Time constant of the τ̃ψ trim, a low-pass over the frames' τ̃ψ \[s\] (as the failsafe's ũ
/// trim): long against the ground's yaw corrections, short against its disturbance estimate β1ψ.
pub const YAW_TRIM_TAU_S: f64 = 1.0;

/// Extrapolated angles are limited to this \[rad\] (the ground law's tilt limit, π/3).
pub const TILT_LIMIT_RAD: f64 = protocol::TILT_LIMIT_RAD;

/// The six ground values of one setpoint frame, in f64 (units as in [`protocol::Setpoint`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SetpointValues {
    /// θd \[rad\].
    pub theta_d: f64,
    /// φd \[rad\].
    pub phi_d: f64,
    /// θ̇d [rad/s].
    pub theta_rate_d: f64,
    /// φ̇d [rad/s].
    pub phi_rate_d: f64,
    /// ũ [m/s²].
    pub u_tilde: f64,
    /// τ̃ψ [rad/s²].
    pub tau_psi_tilde: f64,
}

impl From<&protocol::Setpoint> for SetpointValues {
    fn from(s: &protocol::Setpoint) -> Self {
        SetpointValues {
            theta_d: s.theta_d as f64,
            phi_d: s.phi_d as f64,
            theta_rate_d: s.theta_rate_d as f64,
            phi_rate_d: s.phi_rate_d as f64,
            u_tilde: s.u_tilde as f64,
            tau_psi_tilde: s.tau_psi_tilde as f64,
        }
    }
}

/// What the 1 kHz loop uses at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldSetpoint {
    /// Attitude setpoint (extrapolated θd, φd; their rates; the estimated θ̈d, φ̈d).
    pub attitude: AttitudeSetpoint,
    /// ũ [m/s²] of the last frame.
    pub u_tilde: f64,
    /// τ̃ψ [rad/s²]: the last frame's, or the trim once that frame is older than the yaw-trim
    /// threshold ([`SetpointHold::with_yaw_trim_after`]).
    pub tau_psi_tilde: f64,
    /// Time since the last frame arrived (`Duration::MAX` before the first one).
    pub age: Duration,
}

/// Zero-order hold with first-order angle extrapolation and a frame-difference estimate of θ̈d, φ̈d
/// (sans-IO: `now` is passed in).
#[derive(Debug, Clone)]
pub struct SetpointHold {
    last: Option<(SetpointValues, Duration)>,
    /// [θ̈d, φ̈d] \[rad/s²\], already clamped and filtered.
    acc: [f64; 2],
    max_extrapolation: Duration,
    gravity: f64,
    frame_period: Duration,
    acc_limit: f64,
    acc_filter: Duration,
    second_order_horizon: Duration,
    /// Low-pass of the frames' τ̃ψ [rad/s²] (`None` before the first frame).
    yaw_trim: Option<f64>,
    yaw_trim_after: Duration,
}

impl Default for SetpointHold {
    fn default() -> Self {
        Self::new(DEFAULT_MAX_EXTRAPOLATION, 9.81)
    }
}

impl SetpointHold {
    /// `max_extrapolation`: horizon of the angle extrapolation; `gravity` [m/s²]: the ũ that means
    /// zero thrust, used before the first frame. Frame period, acceleration bound and filter take
    /// their defaults ([`DEFAULT_FRAME_PERIOD`], [`DEFAULT_ANGLE_ACC_LIMIT`], no filter).
    pub fn new(max_extrapolation: Duration, gravity: f64) -> Self {
        SetpointHold {
            last: None,
            acc: [0.0; 2],
            max_extrapolation,
            gravity,
            frame_period: DEFAULT_FRAME_PERIOD,
            acc_limit: DEFAULT_ANGLE_ACC_LIMIT,
            acc_filter: Duration::ZERO,
            second_order_horizon: DEFAULT_SECOND_ORDER_HORIZON,
            yaw_trim: None,
            yaw_trim_after: DEFAULT_YAW_TRIM_AFTER,
        }
    }

    /// Horizon of the angle extrapolation.
    pub fn max_extrapolation(&self) -> Duration {
        self.max_extrapolation
    }

    /// Changes the extrapolation horizon (the node sets it to `failsafe.stale_after_s` whenever
    /// that changes). Takes effect at the next [`Self::at`]; a stored frame is kept.
    pub fn set_max_extrapolation(&mut self, horizon: Duration) {
        self.max_extrapolation = horizon;
    }

    /// Send period of the frames (arrival intervals are rounded to multiples of it). A zero period
    /// is replaced by [`DEFAULT_FRAME_PERIOD`].
    pub fn with_frame_period(mut self, period: Duration) -> Self {
        self.frame_period = if period.is_zero() {
            DEFAULT_FRAME_PERIOD
        } else {
            period
        };
        self
    }

    /// Bound of the θ̈d, φ̈d estimate \[rad/s²\] (its absolute value; a non-finite bound means 0,
    /// i.e. no feed-forward).
    pub fn with_acc_limit(mut self, limit: f64) -> Self {
        self.acc_limit = if limit.is_finite() { limit.abs() } else { 0.0 };
        self
    }

    /// Time constant of a first-order low-pass on the θ̈d, φ̈d estimate, applied once per frame
    /// (`Duration::ZERO`, the default: no filter).
    pub fn with_acc_filter(mut self, time_constant: Duration) -> Self {
        self.acc_filter = time_constant;
        self
    }

    /// How long θd, φd are extrapolated to second order (θ̇d grows by θ̈d·h) before the rates are
    /// held; past it the angles continue at the last extrapolated rate. `Duration::ZERO`: first
    /// order only.
    pub fn with_second_order_horizon(mut self, horizon: Duration) -> Self {
        self.second_order_horizon = horizon;
        self
    }

    /// Age of the last frame past which τ̃ψ is the trim, a [`YAW_TRIM_TAU_S`] low-pass of the
    /// frames' τ̃ψ, instead of the last frame's value (default [`DEFAULT_YAW_TRIM_AFTER`]).
    ///
    /// Why: τ̃ψ is a yaw *acceleration*; the last frame's value flown open loop through a loss
    /// burst includes the ground's correction of that moment and spins the vehicle up (1.8 rad/s²
    /// for 0.38 s: 0.7 rad/s and 0.19 rad of yaw when frames returned, paper-15 `harsh` seed 14),
    /// and the ground's answer to that error rings the yaw loop. The trim is what the ground has
    /// been asking on average, i.e. its disturbance estimate β1ψ (≈ 3 rad/s² under paper-18's
    /// δψ; zeroing τ̃ψ instead spun paper-18 up). Figures: docs/simulator.md, "Loss bursts".
    pub fn with_yaw_trim_after(mut self, after: Duration) -> Self {
        self.yaw_trim_after = after;
        self
    }

    /// The τ̃ψ trim [rad/s²] (`None` before the first frame).
    pub fn yaw_trim(&self) -> Option<f64> {
        self.yaw_trim
    }

    /// A frame arrived at `now`. Returns false (and keeps the previous one) if a field is not finite.
    pub fn on_setpoint(&mut self, sp: &protocol::Setpoint, now: Duration) -> bool {
        self.on_values(&SetpointValues::from(sp), now)
    }

    /// Same as [`Self::on_setpoint`] from f64 values.
    pub fn on_values(&mut self, sp: &SetpointValues, now: Duration) -> bool {
        let ok = [
            sp.theta_d,
            sp.phi_d,
            sp.theta_rate_d,
            sp.phi_rate_d,
            sp.u_tilde,
            sp.tau_psi_tilde,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !ok {
            return false;
        }
        if let Some((prev, arrived)) = self.last {
            let interval = now.saturating_sub(arrived);
            if *sp == prev && interval < self.frame_period / 2 {
                // The same frame delivered twice: its data is as old as the first copy's.
                return true;
            }
            self.acc = if interval > self.max_extrapolation {
                // The previous frame is stale: its rates say nothing about the present.
                [0.0; 2]
            } else {
                self.estimate_acc(&prev, sp, interval)
            };
        } else {
            self.acc = [0.0; 2];
        }
        // One step per frame: every frame weighs the same whatever gap preceded it.
        let p = self.frame_period.as_secs_f64();
        let trim = self.yaw_trim.get_or_insert(sp.tau_psi_tilde);
        *trim += (sp.tau_psi_tilde - *trim) * (p / (YAW_TRIM_TAU_S + p));
        self.last = Some((*sp, now));
        true
    }

    /// θ̈d, φ̈d from the rates of `prev` and `next`, which arrived `interval` apart.
    fn estimate_acc(
        &self,
        prev: &SetpointValues,
        next: &SetpointValues,
        interval: Duration,
    ) -> [f64; 2] {
        let period = self.frame_period.as_secs_f64();
        // Send spacing: whole periods, at least one (a frame right behind a late one).
        let periods = (interval.as_secs_f64() / period).round().max(1.0);
        let spacing = periods * period;
        let lim = self.acc_limit;
        let raw = [
            ((next.theta_rate_d - prev.theta_rate_d) / spacing).clamp(-lim, lim),
            ((next.phi_rate_d - prev.phi_rate_d) / spacing).clamp(-lim, lim),
        ];
        let tau = self.acc_filter.as_secs_f64();
        let alpha = if tau > 0.0 {
            1.0 - (-spacing / tau).exp()
        } else {
            1.0
        };
        [
            self.acc[0] + alpha * (raw[0] - self.acc[0]),
            self.acc[1] + alpha * (raw[1] - self.acc[1]),
        ]
    }

    /// The current [θ̈d, φ̈d] estimate \[rad/s²\] (before the staleness and tilt-limit checks of
    /// [`Self::at`]).
    pub fn angle_acc_estimate(&self) -> [f64; 2] {
        self.acc
    }

    /// The last frame accepted and its arrival time (`None` before the first one).
    pub fn last_frame(&self) -> Option<(SetpointValues, Duration)> {
        self.last
    }

    /// Whether any frame has been received since creation or [`Self::clear`].
    pub fn has_setpoint(&self) -> bool {
        self.last.is_some()
    }

    /// Forgets the last frame and the acceleration estimate.
    pub fn clear(&mut self) {
        self.last = None;
        self.acc = [0.0; 2];
        self.yaw_trim = None;
    }

    /// The setpoint to use at `now`.
    pub fn at(&self, now: Duration) -> HeldSetpoint {
        let Some((sp, arrived)) = self.last else {
            return HeldSetpoint {
                attitude: AttitudeSetpoint::default(),
                u_tilde: self.gravity,
                tau_psi_tilde: 0.0,
                age: Duration::MAX,
            };
        };
        let age = now.saturating_sub(arrived);
        let (horizon, rate_scale) = if age > self.max_extrapolation {
            (self.max_extrapolation, 0.0)
        } else {
            (age, 1.0)
        };
        let h = horizon.as_secs_f64();
        // The rates grow by θ̈d·h up to the second-order horizon and stay there after it.
        let h2 = horizon.min(self.second_order_horizon).as_secs_f64();
        let lim = TILT_LIMIT_RAD;
        let extrapolate = |angle: f64, rate: f64, acc: f64| {
            let angle = angle + rate * h + acc * h2 * (h - 0.5 * h2);
            (angle.clamp(-lim, lim), rate + acc * h2)
        };
        let (theta, theta_rate) = extrapolate(sp.theta_d, sp.theta_rate_d, self.acc[0]);
        let (phi, phi_rate) = extrapolate(sp.phi_d, sp.phi_rate_d, self.acc[1]);
        // A clamped angle is constant: its rate and acceleration are zero.
        let (theta_rate, theta_acc) = if theta.abs() >= lim {
            (0.0, 0.0)
        } else {
            (theta_rate * rate_scale, self.acc[0] * rate_scale)
        };
        let (phi_rate, phi_acc) = if phi.abs() >= lim {
            (0.0, 0.0)
        } else {
            (phi_rate * rate_scale, self.acc[1] * rate_scale)
        };
        HeldSetpoint {
            attitude: AttitudeSetpoint {
                theta_d: theta,
                phi_d: phi,
                theta_rate_d: theta_rate,
                phi_rate_d: phi_rate,
                theta_acc_d: theta_acc,
                phi_acc_d: phi_acc,
            },
            u_tilde: sp.u_tilde,
            tau_psi_tilde: match self.yaw_trim {
                Some(trim) if age > self.yaw_trim_after => trim,
                _ => sp.tau_psi_tilde,
            },
            age,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn before_first_frame_is_zero_thrust_level() {
        let h = SetpointHold::default();
        let s = h.at(ms(5));
        assert_eq!(s.age, Duration::MAX);
        assert_eq!(s.u_tilde, 9.81);
        assert_eq!(s.attitude, AttitudeSetpoint::default());
    }

    #[test]
    fn a_stale_frame_gives_the_yaw_trim_not_its_own_yaw_acceleration() {
        let mut h = SetpointHold::default();
        let frame = |tau: f32| protocol::Setpoint {
            tau_psi_tilde: tau,
            ..Default::default()
        };
        // A second of frames at the ground's disturbance estimate, then one correction.
        for i in 0..50 {
            assert!(h.on_setpoint(&frame(3.0), ms(1000 + 20 * i)));
        }
        assert_eq!(h.yaw_trim(), Some(3.0));
        assert!(h.on_setpoint(&frame(9.0), ms(2000)));
        // One frame's step of the 1 s low-pass: 6 · 0.02 / 1.02.
        let trim = 3.0 + 6.0 * 0.02 / 1.02;
        assert!((h.yaw_trim().unwrap() - trim).abs() < 1e-12);
        // Up to 100 ms the frame's own value (a lost frame or two changes nothing), then the trim.
        assert_eq!(h.at(ms(2100)).tau_psi_tilde, 9.0);
        assert!((h.at(ms(2101)).tau_psi_tilde - trim).abs() < 1e-12);
        assert!((h.at(ms(2600)).tau_psi_tilde - trim).abs() < 1e-12);
        // A fresh frame is flown as sent.
        assert!(h.on_setpoint(&frame(-1.0), ms(2700)));
        assert_eq!(h.at(ms(2700)).tau_psi_tilde, -1.0);
        h.clear();
        assert_eq!(h.yaw_trim(), None);
        assert_eq!(h.at(ms(2800)).tau_psi_tilde, 0.0);
    }

    #[test]
    fn extrapolates_then_caps() {
        let mut h = SetpointHold::default();
        let sp = protocol::Setpoint {
            theta_d: 0.1,
            phi_d: -0.2,
            theta_rate_d: 0.5,
            phi_rate_d: -1.0,
            u_tilde: -0.3,
            tau_psi_tilde: 0.7,
        };
        assert!(h.on_setpoint(&sp, ms(1000)));
        let s = h.at(ms(1010));
        assert_eq!(s.age, ms(10));
        assert!((s.attitude.theta_d - (0.1f32 as f64 + 0.5 * 0.01)).abs() < 1e-9);
        assert!((s.attitude.phi_d - (-0.2f32 as f64 - 0.01)).abs() < 1e-9);
        assert_eq!(s.attitude.theta_rate_d, 0.5);
        assert!((s.u_tilde - -0.3f32 as f64).abs() < 1e-12);
        // Past the 200 ms horizon: frozen at the 200 ms value, zero rates.
        let s = h.at(ms(1500));
        assert!((s.attitude.theta_d - (0.1f32 as f64 + 0.1)).abs() < 1e-9);
        assert_eq!(s.attitude.theta_rate_d, 0.0);
        assert_eq!(s.attitude.phi_rate_d, 0.0);
        assert_eq!(s.age, ms(500));
        // A clock that went backwards gives age 0, not a panic.
        assert_eq!(h.at(ms(900)).age, Duration::ZERO);
    }

    #[test]
    fn extrapolation_respects_tilt_limit() {
        let mut h = SetpointHold::default();
        let v = SetpointValues {
            theta_d: 1.0,
            theta_rate_d: 2.0,
            ..Default::default()
        };
        h.on_values(&v, ms(0));
        let s = h.at(ms(90));
        assert_eq!(s.attitude.theta_d, TILT_LIMIT_RAD);
        assert_eq!(s.attitude.theta_rate_d, 0.0);
    }

    #[test]
    fn rejects_non_finite_frames() {
        let mut h = SetpointHold::default();
        let good = SetpointValues {
            theta_d: 0.1,
            ..Default::default()
        };
        assert!(h.on_values(&good, ms(0)));
        let bad = SetpointValues {
            u_tilde: f64::NAN,
            ..Default::default()
        };
        assert!(!h.on_values(&bad, ms(10)));
        assert_eq!(h.at(ms(10)).attitude.theta_d, 0.1);
        assert_eq!(h.last_frame(), Some((good, ms(0))));
        h.clear();
        assert!(!h.has_setpoint());
        assert_eq!(h.last_frame(), None);
    }

    fn rates(theta_rate_d: f64, phi_rate_d: f64) -> SetpointValues {
        SetpointValues {
            theta_d: 0.1,
            phi_d: -0.2,
            theta_rate_d,
            phi_rate_d,
            ..Default::default()
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn first_frame_gives_no_acceleration() {
        let mut h = SetpointHold::default();
        assert!(h.on_values(&rates(0.5, -1.0), ms(1000)));
        assert_eq!(h.angle_acc_estimate(), [0.0, 0.0]);
        let s = h.at(ms(1010));
        assert_eq!((s.attitude.theta_acc_d, s.attitude.phi_acc_d), (0.0, 0.0));
        assert!(close(s.attitude.theta_rate_d, 0.5));
    }

    #[test]
    fn consecutive_frames_give_rate_difference_and_second_order_hold() {
        let mut h = SetpointHold::default();
        h.on_values(&rates(0.5, -1.0), ms(1000));
        h.on_values(&rates(0.6, -1.1), ms(1020));
        // (0.6 − 0.5) / 0.02 s = 5, (−1.1 + 1.0) / 0.02 s = −5 [rad/s²].
        let [ta, pa] = h.angle_acc_estimate();
        assert!(close(ta, 5.0) && close(pa, -5.0), "{ta} {pa}");
        // 10 ms in: θ = 0.1 + 0.6·0.01 + ½·5·0.01² = 0.10625, θ̇ = 0.6 + 5·0.01 = 0.65.
        let s = h.at(ms(1030)).attitude;
        assert!(close(s.theta_d, 0.10625), "{}", s.theta_d);
        assert!(close(s.theta_rate_d, 0.65));
        assert!(close(s.phi_d, -0.2 - 0.011 - 0.00025));
        assert!(close(s.phi_rate_d, -1.15));
        assert!(close(s.theta_acc_d, 5.0) && close(s.phi_acc_d, -5.0));
        // 30 ms in, past the 20 ms second-order horizon: the rate stays at 0.6 + 5·0.02 = 0.7
        // and θ = 0.1 + 0.6·0.03 + 5·0.02·(0.03 − 0.01) = 0.12.
        let s = h.at(ms(1050)).attitude;
        assert!(close(s.theta_rate_d, 0.7));
        assert!(close(s.theta_d, 0.12), "{}", s.theta_d);
        // First order only: the rate is the frame's.
        let mut h1 = SetpointHold::default().with_second_order_horizon(Duration::ZERO);
        h1.on_values(&rates(0.5, -1.0), ms(1000));
        h1.on_values(&rates(0.6, -1.1), ms(1020));
        let s = h1.at(ms(1030)).attitude;
        assert!(close(s.theta_rate_d, 0.6) && close(s.theta_d, 0.106));
        assert!(close(s.theta_acc_d, 5.0));
    }

    #[test]
    fn jitter_is_rounded_to_whole_frame_periods() {
        let mut h = SetpointHold::default();
        h.on_values(&rates(0.5, 0.0), ms(1000));
        h.on_values(&rates(0.6, 0.0), ms(1027));
        assert!(close(h.angle_acc_estimate()[0], 5.0));
        h.on_values(&rates(0.7, 0.0), ms(1041));
        assert!(close(h.angle_acc_estimate()[0], 5.0));
    }

    #[test]
    fn lost_frame_divides_by_two_periods() {
        let mut h = SetpointHold::default();
        h.on_values(&rates(0.5, 0.0), ms(1000));
        // The 1020 ms frame was lost: (0.7 − 0.5) / 0.04 s = 5.
        h.on_values(&rates(0.7, 0.0), ms(1040));
        assert!(close(h.angle_acc_estimate()[0], 5.0));
        // Four lost (100 ms, within the 200 ms horizon): (0.2 − 0.7) / 0.1 s = −5.
        h.on_values(&rates(0.2, 0.0), ms(1140));
        assert!(close(h.angle_acc_estimate()[0], -5.0));
    }

    #[test]
    fn duplicates_are_ignored_and_a_frame_behind_a_late_one_counts_one_period() {
        let mut h = SetpointHold::default();
        h.on_values(&rates(0.5, 0.0), ms(1000));
        h.on_values(&rates(0.6, 0.0), ms(1020));
        // The same frame again 3 ms later: no change, not even to the age.
        assert!(h.on_values(&rates(0.6, 0.0), ms(1023)));
        assert!(close(h.angle_acc_estimate()[0], 5.0));
        assert_eq!(h.at(ms(1030)).age, ms(10));
        // A new frame 1 ms behind a late one: (0.7 − 0.6) / 0.02 s = 5, not / 0.001 s.
        h.on_values(&rates(0.7, 0.0), ms(1048));
        h.on_values(&rates(0.8, 0.0), ms(1049));
        assert!(close(h.angle_acc_estimate()[0], 5.0));
        // Equal values a full period later are a real frame: zero acceleration.
        h.on_values(&rates(0.8, 0.0), ms(1069));
        assert_eq!(h.angle_acc_estimate(), [0.0, 0.0]);
        assert_eq!(h.at(ms(1069)).age, Duration::ZERO);
    }

    #[test]
    fn stale_hold_reports_no_acceleration_and_restarts_the_estimate() {
        let mut h = SetpointHold::default();
        h.on_values(&rates(0.5, 0.0), ms(1000));
        h.on_values(&rates(0.6, 0.0), ms(1020));
        let s = h.at(ms(1221)).attitude; // 201 ms old: past the 200 ms horizon
        assert_eq!((s.theta_acc_d, s.theta_rate_d), (0.0, 0.0));
        // Frozen at the 200 ms value: 0.1 + 0.6·0.2 + 5·0.02·(0.2 − 0.01) = 0.239.
        assert!(close(s.theta_d, 0.239), "{}", s.theta_d);
        // The next frame, 300 ms after the last: no estimate from so old a frame.
        h.on_values(&rates(0.0, 0.0), ms(1320));
        assert_eq!(h.angle_acc_estimate(), [0.0, 0.0]);
        h.on_values(&rates(0.1, 0.0), ms(1340));
        assert!(close(h.angle_acc_estimate()[0], 5.0));
    }

    #[test]
    fn a_burst_of_nine_lost_frames_is_ridden_through_on_the_held_rate() {
        // Issue 8, item 6: the default horizon (200 ms, the failsafe's default stale_after_s)
        // keeps the setpoint moving through a burst of nine lost frames (180 ms) instead of
        // stopping it after five (100 ms) while the trajectory still turns.
        let mut h = SetpointHold::default();
        assert_eq!(h.max_extrapolation(), ms(200));
        h.on_values(&rates(0.5, -1.0), ms(1000));
        h.on_values(&rates(0.6, -1.1), ms(1020));
        // 180 ms after the last frame: θ = 0.1 + 0.6·0.18 + 5·0.02·(0.18 − 0.01) = 0.225,
        // θ̇ = 0.6 + 5·0.02 = 0.7, still extrapolating.
        let s = h.at(ms(1200)).attitude;
        assert!(close(s.theta_d, 0.225), "{}", s.theta_d);
        assert!(close(s.theta_rate_d, 0.7));
        assert!(close(s.phi_d, -0.2 - 1.1 * 0.18 - 5.0 * 0.02 * 0.17));
        assert!(close(s.phi_rate_d, -1.2));
        // The eleventh period without a frame: frozen, rates zero (the Hold stage takes over).
        let s = h.at(ms(1240)).attitude;
        assert!(close(s.theta_d, 0.1 + 0.6 * 0.2 + 5.0 * 0.02 * 0.19));
        assert_eq!((s.theta_rate_d, s.phi_rate_d), (0.0, 0.0));
    }

    #[test]
    fn estimate_is_clamped() {
        let mut h = SetpointHold::default();
        h.on_values(&rates(0.0, 0.0), ms(0));
        // 1 rad/s in 20 ms = 50 rad/s², beyond the 20 rad/s² bound.
        h.on_values(&rates(1.0, -1.0), ms(20));
        let [ta, pa] = h.angle_acc_estimate();
        assert_eq!(
            (ta, pa),
            (DEFAULT_ANGLE_ACC_LIMIT, -DEFAULT_ANGLE_ACC_LIMIT)
        );
        let mut off = SetpointHold::default().with_acc_limit(0.0);
        off.on_values(&rates(0.0, 0.0), ms(0));
        off.on_values(&rates(1.0, -1.0), ms(20));
        assert_eq!(off.angle_acc_estimate(), [0.0, 0.0]);
    }

    #[test]
    fn low_pass_moves_by_one_minus_exp() {
        let mut h = SetpointHold::default().with_acc_filter(ms(20));
        h.on_values(&rates(0.5, 0.0), ms(1000));
        h.on_values(&rates(0.6, 0.0), ms(1020));
        // One frame period = one time constant: 5·(1 − e⁻¹).
        let expected = 5.0 * (1.0 - (-1.0f64).exp());
        assert!(close(h.angle_acc_estimate()[0], expected));
    }

    #[test]
    fn clear_and_bad_frames_leave_no_stale_estimate() {
        let mut h = SetpointHold::default();
        h.on_values(&rates(0.5, 0.0), ms(1000));
        h.on_values(&rates(0.6, 0.0), ms(1020));
        let bad = SetpointValues {
            phi_rate_d: f64::INFINITY,
            ..rates(9.0, 0.0)
        };
        assert!(!h.on_values(&bad, ms(1040)));
        assert!(close(h.angle_acc_estimate()[0], 5.0));
        h.clear();
        assert_eq!(h.angle_acc_estimate(), [0.0, 0.0]);
        h.on_values(&rates(0.9, 0.0), ms(1060));
        assert_eq!(h.angle_acc_estimate(), [0.0, 0.0]);
    }

    #[test]
    fn tilt_limited_axis_has_no_acceleration() {
        let mut h = SetpointHold::default();
        h.on_values(
            &SetpointValues {
                theta_d: 1.0,
                theta_rate_d: 1.0,
                ..Default::default()
            },
            ms(0),
        );
        h.on_values(
            &SetpointValues {
                theta_d: 1.04,
                theta_rate_d: 1.1,
                ..Default::default()
            },
            ms(20),
        );
        let s = h.at(ms(60)).attitude;
        assert_eq!(s.theta_d, TILT_LIMIT_RAD);
        assert_eq!((s.theta_rate_d, s.theta_acc_d), (0.0, 0.0));
    }
}
