//! Feasibility check before flight: would the law, tracking the plan exactly, stay within its tilt
//! limit and the vehicle within its thrust range? And how much PWM headroom is left?
//!
//! On exact tracking (all errors zero, β = 0) law (9) commands `ũ = z̈d` and, with
//! `v4 = R(ψd) [ẍd ÿd]ᵀ / (ũ − g)`, `θd = atan(v4x)`, `φd = atan(v4y / √(1 + v4x²))`; the vehicle then
//! asks for the collective `u = m (g − ũ) / (cos θd cos φd)` of (14) and the torque `τ = J [φ̈d θ̈d ψ̈d]`,
//! which its mixer turns into rotor thrusts and its PWM map into duties. This module evaluates that
//! chain densely along the plan (every 5 ms, at least 200 points per leg), with θ̈d and φ̈d carried
//! exactly by [`super::jet::Jet`] from the plan's jerk and snap, using the onboard crate's own
//! [`Linearization`], [`Mixer`] and PWM map. Refused: |θd| or |φd| beyond the law's tilt limit, ũ outside
//! the law's clamp range, a collective above the four rotors' maximum. Reported: the peaks per leg
//! and the duty range, whose distance to 100 % is the headroom left for the feedback.

use nalgebra::Vector3;
use onboard::linearization::Linearization;
use onboard::mixer::Mixer;
use onboard::vehicle::VehicleParams;

use super::allocate::thrust_tilt;
use super::jet::Jet;
use super::{Plan, PlanError};
use crate::gains::GroundGains;

/// Sampling step of the check \[s\].
pub const CHECK_STEP_S: f64 = 0.005;

/// What the law and the vehicle can give.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightLimits {
    /// |θd|, |φd| limit of the ground law \[rad\] (`gains.tilt_limit_rad`, at most
    /// `protocol::TILT_LIMIT_RAD` = π/3).
    pub tilt_limit_rad: f64,
    /// g in the law [m/s²].
    pub gravity: f64,
    /// Clamp range of ũ in the law [m/s²] (`gains.u_tilde_min`, `gains.u_tilde_max`).
    pub u_tilde_range: [f64; 2],
    /// The vehicle the onboard software flies (mass, inertia, mixer, PWM map); `None`: check the
    /// law's limits only (what no vehicle could fly), report no thrust or duty.
    pub vehicle: Option<VehicleParams>,
}

impl FlightLimits {
    /// The limits of `gains` with `vehicle`.
    pub fn new(gains: &GroundGains, vehicle: &VehicleParams) -> Self {
        FlightLimits {
            tilt_limit_rad: gains.tilt_limit_rad,
            gravity: gains.gravity_mps2,
            u_tilde_range: [gains.u_tilde_min, gains.u_tilde_max],
            vehicle: Some(vehicle.clone()),
        }
    }

    /// The paper's gains and vehicle.
    pub fn paper() -> Self {
        Self::new(&GroundGains::paper(), &VehicleParams::paper())
    }

    /// The paper gains' tilt limit (π/3) and ũ range, no vehicle: what [`crate::scenario::Scenario`]
    /// checks when it loads a waypoint file.
    pub fn law_only() -> Self {
        FlightLimits {
            vehicle: None,
            ..Self::paper()
        }
    }
}

/// A peak and when it happens.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Peak {
    /// The value (unit of the quantity).
    pub value: f64,
    /// Mission time \[s\].
    pub t: f64,
}

impl Peak {
    fn max(&mut self, value: f64, t: f64) {
        if value > self.value {
            *self = Peak { value, t };
        }
    }
}

/// Peaks of one leg (or of the whole plan).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LegReport {
    /// ‖v‖ [m/s].
    pub speed: Peak,
    /// ‖a‖ [m/s²].
    pub accel: Peak,
    /// Tilt of the thrust from vertical \[rad\].
    pub tilt: Peak,
    /// max(|θd|, |φd|) \[rad\].
    pub angle: Peak,
    /// |ψ̇d| [rad/s].
    pub yaw_rate: Peak,
    /// Collective u of (14) \[N\].
    pub collective: Peak,
    /// Highest rotor duty \[0..1\].
    pub duty_max: Peak,
    /// Lowest rotor duty \[0..1\] (stored negated so that `Peak::max` finds it; see [`Self::duty_min`]).
    duty_min_neg: Peak,
}

impl LegReport {
    /// Lowest rotor duty \[0..1\] and when.
    pub fn duty_min(&self) -> Peak {
        Peak {
            value: -self.duty_min_neg.value,
            t: self.duty_min_neg.t,
        }
    }

    fn merge(&mut self, o: &LegReport) {
        for (a, b) in [
            (&mut self.speed, o.speed),
            (&mut self.accel, o.accel),
            (&mut self.tilt, o.tilt),
            (&mut self.angle, o.angle),
            (&mut self.yaw_rate, o.yaw_rate),
            (&mut self.collective, o.collective),
            (&mut self.duty_max, o.duty_max),
            (&mut self.duty_min_neg, o.duty_min_neg),
        ] {
            a.max(b.value, b.t);
        }
    }
}

/// The result of a passed check.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanReport {
    /// Per leg.
    pub legs: Vec<LegReport>,
    /// Over the whole plan.
    pub overall: LegReport,
    /// The mixer had to reduce something somewhere (feed-forward alone saturates a rotor).
    pub pwm_saturated: bool,
    /// Hover collective m g \[N\] and the maximum 4 × max rotor thrust \[N\] (`None` without a
    /// vehicle; then the collective and duty peaks are 0).
    pub collective_range_n: Option<[f64; 2]>,
}

impl PlanReport {
    /// Headroom to full duty of the highest rotor [%-points].
    pub fn pwm_headroom_pct(&self) -> f64 {
        100.0 * (1.0 - self.overall.duty_max.value)
    }
}

/// The nominal attitude (θd, φd) jets for accelerations `a` (with jerk and snap) and yaw `psi`.
fn attitude(a: [Jet; 3], psi: Jet, g: f64) -> (Jet, Jet) {
    let (c, s) = (psi.cos(), psi.sin());
    let den = a[2] - Jet::constant(g);
    let v4x = (c * a[0] + s * a[1]) / den;
    let v4y = (s * a[0] - c * a[1]) / den;
    let theta = v4x.atan();
    let phi = (v4y / (Jet::constant(1.0) + v4x * v4x).sqrt()).atan();
    (theta, phi)
}

/// Checks `plan` against `limits`; the first violation in time is the error.
pub fn check(plan: &Plan, limits: &FlightLimits) -> Result<PlanReport, PlanError> {
    let vehicle = limits
        .vehicle
        .as_ref()
        .map(|v| (v, Linearization::new(v), Mixer::new(v)));
    let times = plan.times();
    let axes = plan.axes();
    let deg = f64::to_degrees;
    let mut legs = Vec::with_capacity(plan.segments());
    let mut saturated = false;
    for i in 0..plan.segments() {
        let (ta, tb) = (times[i], times[i + 1]);
        let n = (((tb - ta) / CHECK_STEP_S).ceil() as usize).max(200);
        let mut leg = LegReport {
            duty_min_neg: Peak {
                value: f64::NEG_INFINITY,
                t: ta,
            },
            ..LegReport::default()
        };
        let refuse = |what: String| {
            Err(PlanError::Infeasible(format!(
                "{}: {what}",
                plan.describe_segment(i)
            )))
        };
        for k in 0..=n {
            let t = ta + (tb - ta) * k as f64 / n as f64;
            let [x, y, z, psi] = [0, 1, 2, 3].map(|a| axes[a].eval_segment(i, t));
            let acc = [x[2], y[2], z[2]];
            let u_tilde = z[2];
            let [u_min, u_max] = limits.u_tilde_range;
            if u_tilde > u_max {
                return refuse(format!(
                    "needs a downward acceleration z̈ = {u_tilde:.2} m/s² at t = {t:.2} s, above the \
                     law's limit ũ ≤ {u_max:.2} m/s² (gains.u_tilde_max: close to free fall)"
                ));
            }
            if u_tilde < u_min {
                return refuse(format!(
                    "needs an upward acceleration of {:.2} m/s² at t = {t:.2} s, beyond the law's \
                     limit ũ ≥ {u_min:.2} m/s² (gains.u_tilde_min)",
                    -u_tilde
                ));
            }
            let jets = [x, y, z].map(|d| Jet::new(d[2], d[3], d[4]));
            let (theta, phi) = attitude(jets, Jet::new(psi[0], psi[1], psi[2]), limits.gravity);
            for (name, a) in [("pitch θd", theta.v), ("roll φd", phi.v)] {
                if a.is_nan() || a.abs() > limits.tilt_limit_rad {
                    return refuse(format!(
                        "needs {name} = {:.1}° at t = {t:.2} s, beyond the law's tilt limit ±{:.1}° \
                         (gains.tilt_limit_rad, at most protocol::TILT_LIMIT_RAD = π/3)",
                        deg(a),
                        deg(limits.tilt_limit_rad)
                    ));
                }
            }
            if let Some((veh, lin, mixer)) = &vehicle {
                let collective = lin.thrust(u_tilde, theta.v, phi.v);
                let max_collective = 4.0 * mixer.max_rotor_n();
                if collective > max_collective {
                    return refuse(format!(
                        "needs a collective thrust of {collective:.2} N at t = {t:.2} s, above the \
                         vehicle's 4 × {:.2} N = {max_collective:.2} N (pwm.max_thrust_n)",
                        mixer.max_rotor_n()
                    ));
                }
                let j = veh.inertia_kgm2;
                let torque = Vector3::new(j[0] * phi.dd, j[1] * theta.dd, j[2] * psi[2]);
                let mix = mixer.mix(collective, torque);
                saturated |= mix.saturated;
                let duties = mix.rotor_n.map(|f| veh.pwm.thrust_to_duty(f).0);
                let (lo, hi) = duties
                    .iter()
                    .fold((f64::INFINITY, 0.0f64), |(l, h), d| (l.min(*d), h.max(*d)));
                leg.collective.max(collective, t);
                leg.duty_max.max(hi, t);
                leg.duty_min_neg.max(-lo, t);
            }
            leg.speed
                .max((x[1] * x[1] + y[1] * y[1] + z[1] * z[1]).sqrt(), t);
            leg.accel.max(
                (acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2]).sqrt(),
                t,
            );
            leg.tilt.max(thrust_tilt(acc, limits.gravity), t);
            leg.angle.max(theta.v.abs().max(phi.v.abs()), t);
            leg.yaw_rate.max(psi[1].abs(), t);
        }
        legs.push(leg);
    }
    let mut overall = LegReport {
        duty_min_neg: Peak {
            value: f64::NEG_INFINITY,
            t: 0.0,
        },
        ..LegReport::default()
    };
    for l in &legs {
        overall.merge(l);
    }
    Ok(PlanReport {
        legs,
        overall,
        pwm_saturated: saturated,
        collective_range_n: vehicle
            .as_ref()
            .map(|(v, _, m)| [v.mass_kg * v.gravity, 4.0 * m.max_rotor_n()]),
    })
}
