//! Ground station: trajectory planner, pose filter and the ground side of the control law.
#![deny(unsafe_code)]

pub mod pose;
pub mod scenario;
pub mod signal;
pub mod trajectory;
