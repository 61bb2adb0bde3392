//! Vehicle side: the attitude loop that runs at 1 kHz on the companion computer.
//!
//! Sans-IO math and state machines (used by the daemon, the lockstep simulator and the tests alike):
//! [`law`] (paper eq. (9), last two lines), [`linearization`] (14), [`mixer`], [`pwm`],
//! [`setpoint_hold`], [`estimator`] (raw IMU → attitude), [`thrust_ratio`] and [`liftoff`] (the
//! plant's thrust-to-mass ratio from the accelerometer), [`controller`] (one 1 kHz tick),
//! [`supervisor`] (arming and link-loss failsafe), [`vehicle_node`] (bytes in, tick, frames out).
//! I/O around them: [`backend`] (IMU and motors), [`rt`] (the real-time loop), [`serial_io`],
//! [`daemon`].
#![deny(unsafe_code)]

pub mod backend;
pub mod battery;
pub mod bench_tools;
pub mod config;
pub mod controller;
pub mod daemon;
pub mod esc;
pub mod estimator;
pub mod failsafe_config;
pub mod law;
pub mod liftoff;
pub mod linearization;
pub mod mixer;
pub mod motor_lag;
pub mod params;
pub mod pid;
pub mod preflight;
pub mod preview;
pub mod preview_link;
pub mod pwm;
pub mod ring;
pub mod rt;
pub mod sensors_bench;
pub mod serial_io;
pub mod setpoint_hold;
pub mod supervisor;
pub mod thrust_ratio;
pub mod uplink_lateness;
pub mod vehicle;
pub mod vehicle_node;
pub mod vertical_speed;
pub mod watchdog;
