//! Moved: the daemons' one signal handling is [`common::signals::Shutdown`] (signal-hook, counted,
//! SIGINT/SIGTERM/SIGHUP). Kept as a re-export only until `pub mod signals;` leaves `lib.rs`.

pub use common::signals::Shutdown;
