//! The live view: the flight log's channels served over the Foxglove WebSocket protocol
//! (`ground --foxglove ADDR`), by the `foxglove` crate's server.
//!
//! The server runs on a thread of its own, in a single-threaded tokio runtime: one thread, not a worker
//! per core, and never the daemon's control loop. Start it before the daemon raises itself to
//! SCHED_FIFO: a thread inherits its creator's scheduling, and a network server has no business at
//! real-time priority. Logging from the daemon's thread only queues a message per subscribed client (the
//! server drops what a slow client cannot take), so a viewer cannot stall the loop.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use anyhow::Context as _;
use foxglove::{Context, WebSocketServer};

/// How often the server's thread looks at its stop flag [ms] (only matters at shutdown).
const STOP_POLL_MS: u64 = 50;

/// A running live server.
pub struct LiveServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl LiveServer {
    /// Binds `addr` (port 0: any free port, see [`LiveServer::addr`]) and serves `ctx`'s channels.
    pub fn start(ctx: &Arc<Context>, addr: SocketAddr) -> anyhow::Result<Self> {
        let (tx, rx) = std::sync::mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let ctx = ctx.clone();
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("foxglove-live".into())
            .spawn(move || serve(&ctx, addr, &flag, &tx))
            .context("starting the Foxglove live server thread")?;
        match rx.recv() {
            Ok(Ok(bound)) => Ok(Self {
                addr: bound,
                stop,
                thread: Some(thread),
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => {
                let _ = thread.join();
                anyhow::bail!("the Foxglove live server thread stopped before it started")
            }
        }
    }

    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Closes the connections and stops the thread.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn serve(
    ctx: &Arc<Context>,
    addr: SocketAddr,
    stop: &AtomicBool,
    started: &std::sync::mpsc::Sender<anyhow::Result<SocketAddr>>,
) {
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            let _ = started.send(Err(
                anyhow::Error::new(e).context("creating the tokio runtime")
            ));
            return;
        }
    };
    let server = WebSocketServer::new()
        .name("ground")
        .bind(addr.ip().to_string(), addr.port())
        .context(ctx)
        .tokio_runtime(rt.handle());
    let handle = match rt.block_on(server.start()) {
        Ok(h) => h,
        Err(e) => {
            let _ = started.send(Err(anyhow::Error::new(e)
                .context(format!("serving the Foxglove WebSocket protocol on {addr}"))));
            return;
        }
    };
    let bound = SocketAddr::new(addr.ip(), handle.port());
    let _ = started.send(Ok(bound));
    rt.block_on(async {
        while !stop.load(Ordering::Relaxed) {
            tokio::time::sleep(Duration::from_millis(STOP_POLL_MS)).await;
        }
        handle.stop().wait().await;
    });
}
