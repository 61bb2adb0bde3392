//! The ground half of the PX4-style PID cascade baseline (docs/baseline.md): position P → velocity
//! PID with acceleration feed-forward → thrust (ũ) and tilt (θd, φd) setpoints, plus yaw P → yaw-rate
//! PI → τ̃ψ, in the same 12-byte frame the backstepping law sends. Sans-IO, time passed in.
//!
//! - [`gains`]: every gain and limit with its unit; the tuned values (`tuning/pid-gains.toml`).
//! - [`law`]: one step of the cascade (`PidGroundLaw::update`), producing a [`crate::law::GroundOutput`].
//! - [`select`]: [`GroundController`], the law a [`crate::station::Station`] runs.
//! - [`handshake`]: the arming check that the vehicle runs the same controller.

pub mod gains;
pub mod handshake;
pub mod law;
pub mod select;

pub use gains::PidGroundGains;
pub use law::PidGroundLaw;
pub use select::GroundController;
