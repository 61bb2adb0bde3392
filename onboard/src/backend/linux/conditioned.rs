//! A Linux IMU with its gyro conditioned ([`crate::estimator::gyro_filter`]): the start-up bias
//! calibration, notch and low-pass applied to every sample before the node sees it, on the
//! sample's own timestamp.

use core::time::Duration;

use crate::backend::{Imu, ImuSample};
use crate::estimator::gyro_filter::{Calibration, GyroConditioner};

/// The wrapped IMU.
pub struct ConditionedImu {
    inner: Box<dyn Imu + Send>,
    cond: GyroConditioner,
}

impl ConditionedImu {
    /// `inner`'s samples through `cond`.
    pub fn new(inner: Box<dyn Imu + Send>, cond: GyroConditioner) -> Self {
        Self { inner, cond }
    }
}

impl Imu for ConditionedImu {
    fn read(&mut self, now: Duration) -> Option<ImuSample> {
        let mut s = self.inner.read(now)?;
        s.gyro = self.cond.step(s.gyro, s.at);
        Some(s)
    }

    fn faults(&self) -> u64 {
        self.inner.faults()
    }

    fn gyro_calibrated(&self) -> bool {
        matches!(self.cond.calibration(), Calibration::Done(_))
    }
}
