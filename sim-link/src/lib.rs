//! sim-link: the simulated vehicle and the link between the daemons.
//!
//! One simulated vehicle ([`sim_vehicle`]) and one link model ([`link_model`]), both sans-IO on
//! time passed in, serve both runners: the deterministic [`lockstep`] (everything in one thread on
//! simulated time) and the [`realtime`] runner (the real daemons over pseudo-terminals on the wall
//! clock). The CLI in [`cli`] wires them up.

pub mod cli;
pub mod disturbance;
pub mod estimator_compare;
pub mod faults;
pub mod knobs;
pub mod link_model;
pub mod lockstep;
pub mod metrics;
pub mod natnet_tx;
pub mod pid_gains;
pub mod plant;
pub mod profile;
pub mod pty;
pub mod realtime;
pub mod report;
pub mod sensors;
pub mod sim_vehicle;
pub mod taps;
