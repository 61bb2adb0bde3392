//! Vehicle side: the attitude loop that runs at 1 kHz on the companion computer.
pub mod backend;
pub mod rt;
