//! Sensor and actuator backends behind two small traits, so the 1 kHz loop is the same code on
//! the real vehicle (`linux`: IIO + sysfs PWM) and against `sim-link` (`sim`: UDP).
//!
//! Both traits are called from the real-time thread: implementations must not allocate or block
//! in `read`/`write` (non-blocking sockets, pre-opened files, fixed buffers).

use core::time::Duration;

pub mod sim_imu_wire;

/// What the attitude loop needs from the IMU side, already in the control law's terms.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    /// When the sample was taken, on the daemon's monotonic clock.
    pub at: Duration,
    /// φ, θ, ψ \[rad\] (ZYX Euler, NED/FRD).
    pub euler: [f64; 3],
    /// φ̇, θ̇, ψ̇ [rad/s].
    pub euler_rates: [f64; 3],
    /// Specific force in the body frame [m/s²], FRD (level at rest ≈ (0, 0, −9.81)).
    /// The failsafe uses it for touchdown detection and the descent's vertical-speed estimate.
    pub accel: [f64; 3],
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
}

pub mod linux;
pub mod sim;
