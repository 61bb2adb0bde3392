//! SIGINT/SIGTERM as a counter, for the `serve` and `demo` commands.
//!
//! tokio's signal driver installs a handler (it does not block the signals), so child processes started
//! afterwards get the default disposition back at `exec` and can be stopped with SIGINT themselves.

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};

use anyhow::{Context, Result};
use tokio::signal::unix::{SignalKind, signal};

/// Counts SIGINT and SIGTERM from the moment this returns.
pub fn counter() -> Result<Arc<AtomicU32>> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("building the signal runtime")?;
    // Register before returning, so no signal can arrive between here and the thread starting.
    let (mut int, mut term) = {
        let _g = rt.enter();
        (
            signal(SignalKind::interrupt()).context("SIGINT handler")?,
            signal(SignalKind::terminate()).context("SIGTERM handler")?,
        )
    };
    let count = Arc::new(AtomicU32::new(0));
    let c = Arc::clone(&count);
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            rt.block_on(async move {
                loop {
                    tokio::select! {
                        _ = int.recv() => {}
                        _ = term.recv() => {}
                    }
                    c.fetch_add(1, Ordering::SeqCst);
                }
            })
        })
        .context("spawning the signal thread")?;
    Ok(count)
}
