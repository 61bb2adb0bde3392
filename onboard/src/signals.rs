//! SIGINT/SIGTERM → a flag the loop polls. The handler only stores to an atomic, which is
//! async-signal-safe; the loop then disarms, stops the motors and exits 0.

use std::sync::atomic::{AtomicBool, Ordering};

use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};

static STOP_REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP_REQUESTED.store(true, Ordering::SeqCst);
}

/// Installs the handlers for SIGINT and SIGTERM.
// sigaction is unsafe in nix because a handler could do anything; ours only stores an atomic.
#[allow(unsafe_code)]
pub fn install() -> nix::Result<()> {
    // No SA_RESTART: a blocking call in another thread may return EINTR, which is what lets a
    // stuck read notice the stop request sooner.
    let action = SigAction::new(
        SigHandler::Handler(on_signal),
        SaFlags::empty(),
        SigSet::empty(),
    );
    for sig in [Signal::SIGINT, Signal::SIGTERM] {
        // SAFETY: the handler only performs an atomic store (async-signal-safe) and we replace
        // no handler that other code relies on.
        unsafe { sigaction(sig, &action) }?;
    }
    Ok(())
}

/// True once SIGINT or SIGTERM arrived.
pub fn stop_requested() -> bool {
    STOP_REQUESTED.load(Ordering::SeqCst)
}
