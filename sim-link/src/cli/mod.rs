//! Subcommands of the `sim-link` binary, one module each.

pub mod fly;
