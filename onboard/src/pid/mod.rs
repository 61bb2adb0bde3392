//! The vehicle half of the PX4-style PID cascade baseline (docs/baseline.md): attitude P → rate PID
//! at 1 kHz, giving the same τ̃θ, τ̃φ [rad/s²] the backstepping air law gives, so (14), the mixer,
//! the PWM map, the setpoint hold and the failsafe are shared. Sans-IO, time passed in.
//!
//! - [`gains`]: every gain and limit with its unit; the tuned values (`tuning/pid-gains.toml`).
//! - [`law`]: `PidAirLaw::update`, producing a [`crate::law::AirOutput`].
//!
//! Selected by [`crate::controller::AttitudeController::with_pid`] (the vehicle's `controller` config key).

pub mod gains;
pub mod law;

pub use gains::PidAirGains;
pub use law::PidAirLaw;
