//! SIGINT, SIGTERM and SIGHUP as a shutdown request, counted: the daemons land (ground) or disarm
//! (onboard) on the first, and the ground kills the motors on the second.
//!
//! One way for every binary: `signal-hook` installs the handlers (its handler only writes to a
//! self-pipe, which is async-signal-safe) and a thread named `signals` counts what arrives. Handlers,
//! not a blocked signal mask, so a child started later gets the default dispositions back at `exec`.
//! Reading the count is one atomic load: the 1 kHz loop polls [`Shutdown::requested`] every tick.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use signal_hook::iterator::Signals;

/// The signals that ask for a shutdown.
pub const SHUTDOWN_SIGNALS: [i32; 3] = [SIGINT, SIGTERM, SIGHUP];

#[derive(Debug, Default)]
struct Inner {
    count: AtomicUsize,
    lock: Mutex<()>,
    arrived: Condvar,
}

/// Counts shutdown signals from the moment [`Shutdown::install`] returns. Cheap to clone (shared count).
#[derive(Debug, Clone, Default)]
pub struct Shutdown {
    inner: Arc<Inner>,
}

impl Shutdown {
    /// Installs the handlers for [`SHUTDOWN_SIGNALS`] and starts the counting thread. The handlers are
    /// registered before this returns, so no signal is lost between here and the thread starting.
    pub fn install() -> std::io::Result<Self> {
        let mut signals = Signals::new(SHUTDOWN_SIGNALS)?;
        let me = Self::default();
        let inner = Arc::clone(&me.inner);
        std::thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                for sig in signals.forever() {
                    tracing::info!("received signal {sig}");
                    Self::bump(&inner);
                }
            })?;
        Ok(me)
    }

    /// A counter no signal reaches, for tests and for code that is stopped by other means.
    pub fn manual() -> Self {
        Self::default()
    }

    fn bump(inner: &Inner) {
        let _g = inner.lock.lock().unwrap_or_else(|p| p.into_inner());
        inner.count.fetch_add(1, Ordering::SeqCst);
        inner.arrived.notify_all();
    }

    /// Counts a request as if a signal had arrived (a programmatic stop).
    pub fn request(&self) {
        Self::bump(&self.inner);
    }

    /// Shutdown signals received so far.
    pub fn count(&self) -> usize {
        self.inner.count.load(Ordering::SeqCst)
    }

    /// At least one shutdown signal arrived. One atomic load: no lock, no allocation.
    pub fn requested(&self) -> bool {
        self.count() > 0
    }

    /// Blocks until more than `seen` signals have arrived or `timeout` passed; returns the count.
    /// Loops that have nothing else to wait for use this instead of sleeping.
    pub fn wait_past(&self, seen: usize, timeout: Duration) -> usize {
        let g = self.inner.lock.lock().unwrap_or_else(|p| p.into_inner());
        let (_g, _) = self
            .inner
            .arrived
            .wait_timeout_while(g, timeout, |_| self.count() <= seen)
            .unwrap_or_else(|p| p.into_inner());
        self.count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_real_signals() {
        // SIGHUP: the test harness has no handler of its own for it, and with ours installed it does
        // not end the process.
        let s = Shutdown::install().expect("install");
        assert!(!s.requested());
        signal_hook::low_level::raise(SIGHUP).expect("raise");
        assert_eq!(s.wait_past(0, Duration::from_secs(10)), 1);
        assert!(s.requested());
        signal_hook::low_level::raise(SIGHUP).expect("raise");
        assert_eq!(s.wait_past(1, Duration::from_secs(10)), 2);
    }

    #[test]
    fn manual_requests_wake_a_waiter() {
        let s = Shutdown::manual();
        assert_eq!(s.wait_past(0, Duration::from_millis(1)), 0);
        let s2 = s.clone();
        let waiter = std::thread::spawn(move || s2.wait_past(0, Duration::from_secs(10)));
        s.request();
        assert_eq!(waiter.join().expect("waiter"), 1);
        assert!(s.requested());
    }
}
