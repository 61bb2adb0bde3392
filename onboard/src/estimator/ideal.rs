//! The `ideal` estimator: the exact attitude a simulator attaches to its IMU samples, passed
//! through unchanged. It exists so the paper-comparison profile measures the control law alone,
//! as the paper's own simulations do; a real IMU has no exact attitude and is refused.

use crate::backend::ImuSample;
use crate::law::AttitudeState;

use super::EstimatorError;

/// Pass-through of [`ImuSample::exact_attitude`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IdealEstimator;

impl IdealEstimator {
    /// The sample's exact attitude, or [`EstimatorError::NoExactAttitude`] if it carries none.
    pub fn update(&mut self, imu: &ImuSample) -> Result<AttitudeState, EstimatorError> {
        imu.exact_attitude.ok_or(EstimatorError::NoExactAttitude)
    }
}

#[cfg(test)]
mod tests {
    use core::time::Duration;

    use super::*;

    #[test]
    fn passes_the_exact_attitude_through_and_refuses_a_sample_without_one() {
        let exact = AttitudeState {
            phi: 0.1,
            theta: -0.2,
            psi: 3.0,
            phi_rate: 0.4,
            theta_rate: -0.5,
            psi_rate: 0.6,
        };
        let mut s = ImuSample {
            at: Duration::from_millis(3),
            gyro: [9.0; 3],
            accel: [0.0, 0.0, -9.81],
            exact_attitude: Some(exact),
        };
        assert_eq!(IdealEstimator.update(&s), Ok(exact));
        s.exact_attitude = None;
        let e = IdealEstimator.update(&s).unwrap_err();
        assert_eq!(e, EstimatorError::NoExactAttitude);
        assert!(e.to_string().contains("complementary"), "{e}");
    }
}
