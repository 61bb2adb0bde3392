//! sim-link: the simulated vehicle and the link between the daemons.
//!
//! The lockstep pieces (plant, disturbances, sensors, link channel, runner, metrics,
//! report) are plain sans-IO structs on simulated time; the CLI in [`cli`] wires them up.

pub mod cli;
pub mod disturbance;
pub mod link_channel;
pub mod link_emulator;
pub mod lockstep;
pub mod metrics;
pub mod natnet_tx;
pub mod plant;
pub mod profile;
pub mod pty;
pub mod realtime;
pub mod report;
pub mod sensors;
