//! Ground station: trajectory planner, pose filter and the ground side of the control law.
#![deny(unsafe_code)]
