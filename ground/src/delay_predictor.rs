//! The pose the vehicle will have when a setpoint computed now is applied (sans-IO, time passed in).
//!
//! A setpoint computed at `now` acts at `now + h` (the wait for its slot plus the uplink delay,
//! docs/latency.md). Until then the vehicle flies the setpoints already computed, the last `h`
//! seconds of them. Their accelerations are known through the law's own model,
//!
//! ```text
//! z̈ = ũ − β1z     ψ̈ = τ̃ψ − β1ψ     (ẍ, ÿ) = (ũ − g) R(ψ) v4 − β2,
//! v4 = (tan θd, tan φd · √(1 + tan² θd)),  R(ψ) = [[cψ, sψ], [sψ, −cψ]]
//! ```
//!
//! (the inverse of the law's x5d(v4) mapping, with the perturbation taken as its estimate β). The
//! command of time s acts at s + h, so from the filter's pose at `now`
//!
//! ```text
//! p(now + h) = p + v·h + ∫[now−h, now] (now − s)·a(s) ds      v(now + h) = v + ∫[now−h, now] a(s) ds
//! ```
//!
//! This is a Smith predictor: the law sees the loop without its delay, and only the model's error
//! (attitude and motor lag, δ − β) comes back late. A constant-acceleration extrapolation of the
//! filter's estimate instead (what the pose filter does for the mocap latency) runs the
//! acceleration of h ago on: measured on paper-15 `lab`, it crashes from 100 ms of uplink delay on,
//! where the uncompensated law still flies (docs/latency.md).

use core::time::Duration;

use nalgebra::Vector3;

use crate::law::{GroundOutput, PoseEstimate};

/// Commands kept [count]: 2.56 s at the 100 Hz law rate, 0.71 s at a 360 Hz mocap's, more than
/// the longest look-ahead (`latency_compensation_max`, at most 0.5 s). The law runs once per pose.
const RING: usize = 256;

/// Setpoints sent kept [count]: 1.28 s at the 50 Hz setpoint rate, more than the uplink delay
/// plus the response delay can reach back (at most 0.25 + 0.1 s).
const SENT_RING: usize = 64;

/// One command's model acceleration.
#[derive(Debug, Clone, Copy, Default)]
struct Command {
    /// When the law computed it.
    at: Duration,
    /// ẍ, ÿ, z̈ [m/s²], NED.
    acc: Vector3<f64>,
    /// ψ̈ [rad/s²].
    psi_acc: f64,
}

/// The law's recent commands.
#[derive(Debug, Clone)]
pub struct DelayPredictor {
    gravity: f64,
    ring: [Command; RING],
    len: usize,
    head: usize,
    /// The commands sent, `at` their send time, oldest first from `sent_head`.
    sent: [Command; SENT_RING],
    sent_len: usize,
    sent_head: usize,
}

impl DelayPredictor {
    /// A predictor for a law whose model has gravity `gravity` [m/s²].
    pub fn new(gravity: f64) -> Self {
        DelayPredictor {
            gravity,
            ring: [Command::default(); RING],
            len: 0,
            head: 0,
            sent: [Command::default(); SENT_RING],
            sent_len: 0,
            sent_head: 0,
        }
    }

    /// Forgets every command (before a take-off: nothing flown yet).
    pub fn reset(&mut self) {
        self.len = 0;
        self.head = 0;
        self.sent_len = 0;
        self.sent_head = 0;
    }

    /// The newest recorded command went out in a setpoint at `now` (not every command does: the
    /// law runs at the pose rate, the setpoints at their own).
    pub fn mark_sent(&mut self, now: Duration) {
        if self.len == 0 {
            return;
        }
        let cmd = Command {
            at: now,
            ..self.ring[(self.head + self.len - 1) % RING]
        };
        let i = (self.sent_head + self.sent_len) % SENT_RING;
        self.sent[i] = cmd;
        if self.sent_len < SENT_RING {
            self.sent_len += 1;
        } else {
            self.sent_head = (self.sent_head + 1) % SENT_RING;
        }
    }

    /// The model acceleration ẍ, ÿ, z̈ [m/s²] the vehicle flies at `at`, for setpoints that
    /// reach it `delay` \[s\] after they are sent: linear between consecutive setpoints' arrivals
    /// (the vehicle extrapolates its setpoint between frames), the newest one's after it. `None`
    /// before the first setpoint's arrival (nothing known).
    pub fn applied_acc(&self, at: Duration, delay: f64) -> Option<Vector3<f64>> {
        if self.sent_len == 0 || !delay.is_finite() {
            return None;
        }
        let t = at.as_secs_f64() - delay.max(0.0);
        let c = |i: usize| &self.sent[(self.sent_head + i) % SENT_RING];
        let i = (0..self.sent_len)
            .rev()
            .find(|&i| c(i).at.as_secs_f64() <= t)?;
        if i + 1 == self.sent_len {
            return Some(c(i).acc);
        }
        let (a, b) = (c(i), c(i + 1));
        let (ta, tb) = (a.at.as_secs_f64(), b.at.as_secs_f64());
        let f = if tb > ta { (t - ta) / (tb - ta) } else { 1.0 };
        Some(a.acc + (b.acc - a.acc) * f)
    }

    /// The law's output at `now`, for a vehicle at heading `psi` [rad]. A non-finite
    /// acceleration (a degenerate output) is recorded as zero.
    pub fn record(&mut self, now: Duration, out: &GroundOutput, psi: f64) {
        let (s, c) = psi.sin_cos();
        let vx = out.theta_d.tan();
        let vy = out.phi_d.tan() * (1.0 + vx * vx).sqrt();
        let k = out.u_tilde - self.gravity;
        let ax = k * (c * vx + s * vy) - out.beta2[0];
        let ay = k * (s * vx - c * vy) - out.beta2[1];
        let az = out.u_tilde - out.beta1[0];
        let psi_acc = out.tau_psi_tilde - out.beta1[1];
        let f = |v: f64| if v.is_finite() { v } else { 0.0 };
        let cmd = Command {
            at: now,
            acc: Vector3::new(f(ax), f(ay), f(az)),
            psi_acc: f(psi_acc),
        };
        let i = (self.head + self.len) % RING;
        self.ring[i] = cmd;
        if self.len < RING {
            self.len += 1;
        } else {
            self.head = (self.head + 1) % RING;
        }
    }

    /// `est` (the filter's estimate at `now`) run `h` seconds ahead on the recorded commands;
    /// `None` if they do not reach back `h` (just after a take-off or a reset).
    pub fn predict(&self, est: &PoseEstimate, now: Duration, h: f64) -> Option<PoseEstimate> {
        if self.len == 0 || h.is_nan() || h <= 0.0 {
            return None;
        }
        let now_s = now.as_secs_f64();
        let from = now_s - h;
        let oldest = self.ring[self.head].at.as_secs_f64();
        if oldest > from {
            return None;
        }
        // ∫ (now − s) a(s) ds and ∫ a(s) ds over [now − h, now], a piecewise constant from each
        // command's time to the next one's (the newest to now).
        let (mut dp, mut dv) = (Vector3::zeros(), Vector3::zeros());
        let (mut dpsi, mut dpsi_rate) = (0.0, 0.0);
        let mut end = now_s;
        for i in (0..self.len).rev() {
            let c = &self.ring[(self.head + i) % RING];
            let start = c.at.as_secs_f64().max(from);
            if end > start {
                // ∫[start, end] (now − s) ds = ((now − start)² − (now − end)²) / 2
                let w = 0.5 * ((now_s - start).powi(2) - (now_s - end).powi(2));
                let d = end - start;
                dp += c.acc * w;
                dv += c.acc * d;
                dpsi += c.psi_acc * w;
                dpsi_rate += c.psi_acc * d;
            }
            if start <= from {
                break;
            }
            end = start;
        }
        let last = &self.ring[(self.head + self.len - 1) % RING];
        Some(PoseEstimate {
            pos: est.pos + est.vel * h + dp,
            vel: est.vel + dv,
            acc: last.acc,
            psi: common::angle::wrap_pi(est.psi + est.psi_rate * h + dpsi),
            psi_rate: est.psi_rate + dpsi_rate,
            psi_acc: last.psi_acc,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hover(u_tilde: f64, theta_d: f64) -> GroundOutput {
        GroundOutput {
            u_tilde,
            theta_d,
            ..GroundOutput::default()
        }
    }

    #[test]
    fn constant_commands_integrate_to_the_parabola_and_gaps_in_history_refuse() {
        let mut p = DelayPredictor::new(9.81);
        let est = PoseEstimate {
            vel: Vector3::new(1.0, 0.0, 0.0),
            ..PoseEstimate::default()
        };
        // ũ = −1 m/s² (climb) and θd = atan(0.1): ẍ = (−1 − 9.81)·0.1 = −1.081 m/s², z̈ = −1.
        for k in 0..=20u64 {
            p.record(
                Duration::from_millis(10 * k),
                &hover(-1.0, 0.1f64.atan()),
                0.0,
            );
        }
        let now = Duration::from_millis(200);
        let q = p.predict(&est, now, 0.1).expect("history reaches back");
        // x = 1·0.1 − 1.081·0.1²/2, z = −0.1²/2.
        assert!((q.pos.x - (0.1 - 1.081 * 0.005)).abs() < 1e-9, "{q:?}");
        assert!((q.pos.z + 0.005).abs() < 1e-9, "{q:?}");
        assert!((q.vel.x - (1.0 - 0.1081)).abs() < 1e-9, "{q:?}");
        assert_eq!(
            p.predict(&est, now, 0.25),
            None,
            "0.25 s before the first command"
        );
        assert_eq!(p.predict(&est, now, 0.0), None);
        p.reset();
        assert_eq!(p.predict(&est, now, 0.1), None);
    }

    #[test]
    fn the_applied_acceleration_follows_the_sent_commands_delayed_and_interpolated() {
        let mut p = DelayPredictor::new(9.81);
        assert_eq!(p.applied_acc(Duration::from_millis(100), 0.0), None);
        // Commands every 10 ms with z̈ = −k·0.1 m/s²; every other one is sent (50 Hz).
        for k in 0..=10u64 {
            let now = Duration::from_millis(10 * k);
            p.record(now, &hover(-0.1 * k as f64, 0.0), 0.0);
            if k % 2 == 0 {
                p.mark_sent(now);
            }
        }
        let z = |at_ms: u64, delay: f64| {
            p.applied_acc(Duration::from_millis(at_ms), delay)
                .unwrap()
                .z
        };
        // Sent at 40 ms (−0.4) and 60 ms (−0.6), 15 ms on the way: at 60 ms, a quarter between.
        assert!((z(60, 0.015) + 0.45).abs() < 1e-12, "{}", z(60, 0.015));
        // After the newest arrival (100 ms + 15 ms): the newest, −1.0.
        assert!((z(130, 0.015) + 1.0).abs() < 1e-12);
        // Before the first arrival: nothing.
        assert_eq!(p.applied_acc(Duration::from_millis(10), 0.015), None);
        p.reset();
        assert_eq!(p.applied_acc(Duration::from_millis(130), 0.015), None);
    }

    #[test]
    fn a_step_in_the_commands_weighs_by_how_long_it_acts() {
        let mut p = DelayPredictor::new(9.81);
        // z̈ = 0 until 150 ms, then −2 m/s²: over [100, 200] ms, 50 ms of it, acting for the
        // last 50 ms before now + h: Δz = −2·0.05²/2 = −2.5 mm, Δż = −0.1 m/s.
        for k in 0..=20u64 {
            let u = if k >= 15 { -2.0 } else { 0.0 };
            p.record(Duration::from_millis(10 * k), &hover(u, 0.0), 0.0);
        }
        let q = p
            .predict(&PoseEstimate::default(), Duration::from_millis(200), 0.1)
            .expect("history");
        assert!((q.pos.z + 0.0025).abs() < 1e-9, "{q:?}");
        assert!((q.vel.z + 0.1).abs() < 1e-9, "{q:?}");
    }
}
