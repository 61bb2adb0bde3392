//! The ground daemon's flight log: `--log DIR` writes `DIR/flight.mcap`, `--foxglove ADDR` serves the
//! same channels live (docs/logs.md). A thin hook so `main.rs` calls it in a few lines; built without the
//! `foxglove` feature it is an empty shell, and asking for either output is a configuration error.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use crate::scenario::Scenario;
use crate::station::{Station, StationEvent};

/// What the operator asked for.
#[derive(Debug, Clone, Default)]
pub struct DaemonLogArgs {
    /// Directory of `flight.mcap`.
    pub dir: Option<PathBuf>,
    /// Address of the live Foxglove WebSocket server.
    pub live: Option<SocketAddr>,
}

impl DaemonLogArgs {
    /// Whether any output is asked for.
    pub fn any(&self) -> bool {
        self.dir.is_some() || self.live.is_some()
    }
}

#[cfg(feature = "foxglove")]
struct Inner {
    log: crate::flight_log::FlightLog,
    recorder: crate::flight_log::recorder::StationRecorder,
    next_flush: Duration,
}

/// The daemon's flight log (nothing, when none was asked for).
#[derive(Default)]
pub struct DaemonLog {
    #[cfg(feature = "foxglove")]
    inner: Option<Inner>,
}

impl DaemonLog {
    /// Opens the outputs of `args` for a mission flying `scenario` for `duration` [s]; the log's clock
    /// zero is now. Call it before the process turns real-time (the live server's thread must not
    /// inherit SCHED_FIFO).
    pub fn open(args: &DaemonLogArgs, scenario: &Scenario, duration: f64) -> anyhow::Result<Self> {
        if !args.any() {
            return Ok(Self::default());
        }
        #[cfg(feature = "foxglove")]
        {
            use crate::flight_log::{FILE_NAME, FlightLog, LogTargets, recorder::StationRecorder};
            let epoch_unix_ns = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
            let targets = LogTargets {
                mcap: args.dir.as_ref().map(|d| d.join(FILE_NAME)),
                live: args.live,
                epoch_unix_ns,
            };
            let meta = [
                ("source", "ground".to_owned()),
                ("scenario", scenario.name.clone()),
                ("duration_s", duration.to_string()),
                ("pose", "ground estimate".to_owned()),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_owned(), v))
            .collect();
            let log = FlightLog::create(&targets, false, meta)?;
            if let Some(p) = log.mcap_path() {
                tracing::info!("flight log {}", p.display());
            }
            if let Some(a) = log.live_addr() {
                tracing::info!("Foxglove live server on ws://{a}");
            }
            StationRecorder::reference_path(&log, scenario, duration, Duration::ZERO);
            Ok(Self {
                inner: Some(Inner {
                    log,
                    recorder: StationRecorder::new(),
                    next_flush: Duration::from_secs(1),
                }),
            })
        }
        #[cfg(not(feature = "foxglove"))]
        {
            let _ = (scenario, duration);
            anyhow::bail!(
                "--log and --foxglove need the `foxglove` feature, which this ground binary was built \
                 without (cargo build --release -p ground --features foxglove)"
            )
        }
    }

    /// After `Station::handle_pose` at `now`.
    pub fn pose(&mut self, station: &Station, now: Duration) {
        #[cfg(feature = "foxglove")]
        if let Some(i) = self.inner.as_mut() {
            i.recorder.pose(&i.log, station, now);
            if now >= i.next_flush {
                i.next_flush = now + Duration::from_secs(1);
                if let Err(e) = i.log.flush() {
                    tracing::warn!("{e:#}; no more flight log will be written");
                    self.inner = None;
                }
            }
        }
        #[cfg(not(feature = "foxglove"))]
        let _ = (station, now);
    }

    /// One station event, polled at `now`.
    pub fn event(&mut self, station: &Station, ev: &StationEvent, now: Duration) {
        #[cfg(feature = "foxglove")]
        if let Some(i) = self.inner.as_mut() {
            let snap = crate::station_record::StationSnapshot::of(station, now);
            i.recorder.event(&i.log, ev, &snap);
        }
        #[cfg(not(feature = "foxglove"))]
        let _ = (station, ev, now);
    }

    /// Finishes the file and stops the live server.
    pub fn finish(self) -> anyhow::Result<()> {
        #[cfg(feature = "foxglove")]
        if let Some(i) = self.inner {
            return i.log.close();
        }
        Ok(())
    }
}
