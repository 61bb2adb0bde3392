//! Vehicle side: the attitude loop that runs at 1 kHz on the companion computer.
pub mod backend;
pub mod rt;
pub mod failsafe_config;
pub mod supervisor;
pub mod vertical_speed;
pub mod config;
pub mod serial_io;
pub mod controller;
pub mod law;
pub mod linearization;
pub mod mixer;
pub mod pwm;
pub mod setpoint_hold;
pub mod vehicle;
