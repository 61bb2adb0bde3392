//! The real-time side of the onboard daemon: a monotonic clock, absolute-deadline sleeping,
//! the fixed-rate loop, and allocation-free timing statistics. SCHED_FIFO/mlockall set-up with a
//! logged fallback is [`common::realtime`] (re-exported as [`realtime`]); VmRSS is
//! [`common::process::vm_rss_kib`].
//!
//! Everything here is plumbing around a closure: the control pipeline itself is the sans-IO
//! `VehicleNode`, so the same code runs here, in the lockstep simulator and in tests.

pub mod clock;
pub mod histogram;
pub mod periodic;
