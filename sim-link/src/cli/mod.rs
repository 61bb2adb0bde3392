//! Subcommands of the `sim-link` binary, one module each.

pub mod attack_args;
pub mod controller_args;
pub mod demo;
pub mod fault_args;
pub mod fly;
pub mod knob_args;
pub mod plan;
pub mod serve;
pub mod sweep;
