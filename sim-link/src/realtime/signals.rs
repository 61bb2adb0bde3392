//! The workspace's one signal handling is [`common::signals::Shutdown`] (signal-hook; SIGINT, SIGTERM and
//! SIGHUP counted; handlers, not a blocked mask, so children started later get the default dispositions
//! back at `exec` and can be stopped with SIGINT themselves). This module only keeps the name `serve`
//! calls.

use anyhow::{Context, Result};
pub use common::signals::Shutdown;

/// Counts shutdown signals from the moment this returns ([`Shutdown::count`], [`Shutdown::requested`]).
pub fn counter() -> Result<Shutdown> {
    Shutdown::install().context("installing the signal handlers")
}
