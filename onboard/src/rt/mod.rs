//! The real-time side of the onboard daemon: a monotonic clock, absolute-deadline sleeping,
//! SCHED_FIFO/mlockall set-up with a logged fallback, the fixed-rate loop, and allocation-free
//! timing statistics.
//!
//! Everything here is plumbing around a closure: the control pipeline itself is the sans-IO
//! `VehicleNode`, so the same code runs here, in the lockstep simulator and in tests.

pub mod clock;
pub mod histogram;
pub mod memory;
pub mod periodic;
pub mod realtime;
