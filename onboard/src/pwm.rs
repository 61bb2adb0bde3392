//! Rotor thrust ↔ PWM duty map.
//!
//! A fixed-pitch propeller makes thrust proportional to the square of its speed, and an ESC under
//! PWM control sets the speed roughly proportional to the duty, so `f = f_max · d²` with duty
//! `d ∈ [0, 1]`. `f_max` is chosen so that the paper's vehicle hovers at 50 % duty, as in its
//! Fig. 7: four rotors carry `m g = 0.616 · 9.81 = 6.043 N`, i.e. 1.511 N each = `f_max · 0.5²`,
//! so `f_max = 6.043 N` per rotor.
//!
//! Real ESC/motor/propeller sets are between quadratic and linear in duty (ESCs with their own
//! throttle linearisation, motors that do not reach the no-load speed), so the map has PX4's
//! thrust-model factor `k` (`THR_MDL_FAC`): `f = f_max · (k·d² + (1 − k)·d)`. `k = 1` is the
//! quadratic map above (the default, what the paper's vehicle and the simulator assume);
//! measure it on a thrust stand (`onboard motor-test` and a scale) and fit `k`.

use serde::Deserialize;

/// Paper vehicle: mass \[kg\] × gravity [m/s²] / 4 rotors / 0.5² (hover at 50 % duty) \[N\].
pub const PAPER_MAX_ROTOR_THRUST_N: f64 = 0.616 * 9.81 / 4.0 / 0.25;

/// Thrust map `f = max_thrust_n · (k·duty² + (1 − k)·duty)`, `k = thrust_model_factor`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PwmMap {
    /// Thrust of one rotor at 100 % duty \[N\], > 0.
    pub max_thrust_n: f64,
    /// Share of the quadratic term `k` [1], 0..=1 (PX4's `THR_MDL_FAC`): 1 = thrust ∝ duty²,
    /// 0 = thrust ∝ duty. Default 1.
    pub thrust_model_factor: f64,
}

impl Default for PwmMap {
    fn default() -> Self {
        Self::paper()
    }
}

impl PwmMap {
    /// Hover of the paper vehicle at 50 % duty (see module docs).
    pub fn paper() -> Self {
        PwmMap {
            max_thrust_n: PAPER_MAX_ROTOR_THRUST_N,
            thrust_model_factor: 1.0,
        }
    }

    /// Ranges of the two coefficients.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.max_thrust_n.is_finite() && self.max_thrust_n > 0.0) {
            return Err(format!(
                "pwm.max_thrust_n = {}: expected a positive thrust [N]",
                self.max_thrust_n
            ));
        }
        if !(0.0..=1.0).contains(&self.thrust_model_factor) {
            return Err(format!(
                "pwm.thrust_model_factor = {}: expected 0..=1",
                self.thrust_model_factor
            ));
        }
        Ok(())
    }

    /// Duty in [0, 1] that produces `thrust_n` \[N\], and whether it had to be clipped
    /// (negative, above `max_thrust_n`, or not a number → 0).
    pub fn thrust_to_duty(&self, thrust_n: f64) -> (f64, bool) {
        if !thrust_n.is_finite() {
            return (0.0, true);
        }
        if thrust_n < 0.0 {
            return (0.0, true);
        }
        if thrust_n > self.max_thrust_n {
            return (1.0, true);
        }
        let r = thrust_n / self.max_thrust_n;
        let k = self.thrust_model_factor;
        if k <= 0.0 {
            return (r, false);
        }
        // The positive root of k·d² + (1 − k)·d − r = 0; for k = 1 exactly √r, as before.
        let b = 1.0 - k;
        let d = if b == 0.0 {
            r.sqrt()
        } else {
            // 2r / (b + √(b² + 4kr)): the stable form of (−b + √(b² + 4kr)) / 2k near r = 0.
            2.0 * r / (b + (b * b + 4.0 * k * r).sqrt())
        };
        (d.clamp(0.0, 1.0), false)
    }

    /// Thrust \[N\] produced by `duty` (clipped into [0, 1]).
    pub fn duty_to_thrust(&self, duty: f64) -> f64 {
        let d = if duty.is_finite() {
            duty.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let k = self.thrust_model_factor;
        self.max_thrust_n * (k * d * d + (1.0 - k) * d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_vehicle_hovers_at_half_duty() {
        let m = PwmMap::paper();
        let (d, sat) = m.thrust_to_duty(0.616 * 9.81 / 4.0);
        assert!(!sat);
        assert!((d - 0.5).abs() < 1e-12);
    }

    #[test]
    fn round_trip_and_saturation() {
        let m = PwmMap {
            max_thrust_n: 8.0,
            thrust_model_factor: 1.0,
        };
        for &f in &[0.0, 0.1, 2.0, 7.9, 8.0] {
            let (d, sat) = m.thrust_to_duty(f);
            assert!(!sat);
            assert!((m.duty_to_thrust(d) - f).abs() < 1e-12);
        }
        assert_eq!(m.thrust_to_duty(-0.1), (0.0, true));
        assert_eq!(m.thrust_to_duty(8.1), (1.0, true));
        assert_eq!(m.thrust_to_duty(f64::NAN), (0.0, true));
        assert_eq!(m.duty_to_thrust(1.5), 8.0);
        assert_eq!(m.duty_to_thrust(f64::NAN), 0.0);
    }

    #[test]
    fn the_thrust_model_factor_spans_quadratic_to_linear_and_inverts() {
        for k in [0.0, 0.3, 0.7, 1.0] {
            let m = PwmMap {
                max_thrust_n: 6.0,
                thrust_model_factor: k,
            };
            m.validate().expect("valid");
            for d in [0.0, 1e-6, 0.1, 0.5, 0.9, 1.0] {
                let f = m.duty_to_thrust(d);
                assert!((f - 6.0 * (k * d * d + (1.0 - k) * d)).abs() < 1e-12);
                let (back, sat) = m.thrust_to_duty(f);
                assert!(!sat && (back - d).abs() < 1e-12, "k {k} d {d}: {back}");
            }
        }
        // At half thrust: linear needs 50 % duty, quadratic 70.7 %.
        let half = |k| {
            PwmMap {
                max_thrust_n: 6.0,
                thrust_model_factor: k,
            }
            .thrust_to_duty(3.0)
            .0
        };
        assert!((half(0.0) - 0.5).abs() < 1e-12);
        assert!((half(1.0) - 0.5f64.sqrt()).abs() < 1e-12);
        for bad in [-0.1, 1.1, f64::NAN] {
            let m = PwmMap {
                max_thrust_n: 6.0,
                thrust_model_factor: bad,
            };
            assert!(m.validate().is_err(), "{bad}");
        }
    }
}
