//! Sensor and actuator backends behind two small traits, so the 1 kHz loop is the same code on
//! the real vehicle (`linux`: IIO + sysfs PWM) and against `sim-link` (`sim`: UDP).
//!
//! Both traits are called from the real-time thread: implementations must not allocate or block
//! in `read`/`write` (non-blocking sockets, pre-opened files, fixed buffers).

use core::time::Duration;

use crate::law::AttitudeState;

pub mod sim_imu_wire;

/// One raw IMU sample, as the sensor reports it; the node's [`crate::estimator`] turns it into
/// an attitude. Gyro and accelerometer are all a real IMU gives; a simulator also knows the
/// exact attitude.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    /// When the sample was taken, on the daemon's monotonic clock.
    pub at: Duration,
    /// Body angular rates p, q, r [rad/s], FRD (roll right, pitch nose up, yaw right positive).
    pub gyro: [f64; 3],
    /// Specific force in the body frame [m/s²], FRD (level at rest ≈ (0, 0, −9.81)).
    /// The estimator levels the attitude with it; the failsafe uses it for touchdown detection
    /// and the descent's vertical-speed estimate.
    pub accel: [f64; 3],
    /// Exact φ, θ, ψ \[rad\] (ZYX, NED/FRD) and φ̇, θ̇, ψ̇ [rad/s], which only a simulator can
    /// provide (`None` from a real IMU). Read only by the `ideal` estimator.
    pub exact_attitude: Option<AttitudeState>,
}

/// Source of IMU samples.
pub trait Imu {
    /// Newest sample available at `now`, or `None` if nothing new arrived since the last call.
    /// Must not block or allocate.
    fn read(&mut self, now: Duration) -> Option<ImuSample>;
    /// Failed or rejected reads so far (for the daemon's log; 0 if the backend cannot fail).
    fn faults(&self) -> u64 {
        0
    }
    /// Whether the gyro's start-up bias calibration is done (`true` for a backend without
    /// one); the pre-flight check refuses arming until it is.
    fn gyro_calibrated(&self) -> bool {
        true
    }
}

/// Sink for motor duties.
pub trait Motors {
    /// Applies the four duties (fraction 0.0..=1.0, already saturated) with the armed flag.
    /// Must not block or allocate.
    fn write(&mut self, duties: &[f64; 4], armed: bool, now: Duration);
    /// Stops every motor now (duty 0, outputs disabled where the hardware allows).
    fn stop(&mut self);
    /// Failed writes so far (for the daemon's log).
    fn faults(&self) -> u64 {
        0
    }
    /// What a separate process must write to stop these motors if this one dies or stalls
    /// ([`crate::watchdog`]); `None` when the outputs are not files (the sim backend).
    fn stop_plan(&self) -> Option<StopPlan> {
        None
    }
}

/// Files that stop the motors: first each `pulses` path gets its stop pulse \[ns\], then (after a
/// short hold so the ESCs see it) each `disables` path gets 0.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StopPlan {
    /// `duty_cycle` files and their stop pulse \[ns\].
    pub pulses: Vec<(std::path::PathBuf, u64)>,
    /// `enable` files.
    pub disables: Vec<std::path::PathBuf>,
}

pub mod linux;
pub mod sim;
