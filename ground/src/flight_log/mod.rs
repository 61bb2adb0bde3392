//! The flight log: one set of typed channels, recorded to an MCAP file and, optionally, served live over
//! the Foxglove WebSocket protocol (docs/logs.md lists the channels).
//!
//! Built on the `foxglove` crate: a [`foxglove::Context`] binds the channels to the sinks, so the file
//! and the live server carry exactly the same channels and messages. Poses and transforms use Foxglove's
//! well-known schemas (`foxglove.PoseInFrame`, `foxglove.FrameTransforms`, `foxglove.PosesInFrame`,
//! `foxglove.Log`, protobuf-encoded), so Foxglove's 3D panel shows the vehicle, its reference and the
//! planned path; everything else is a JSON channel with a JSON Schema ([`messages`]), which PlotJuggler
//! and Foxglove's plot panel read field by field.
//!
//! Time: every message is logged at `epoch + t`, where `t` is the writer's clock (the ground daemon's
//! monotonic clock, or a simulation's clock) and `epoch` the Unix time it started at [ns] (0 for a
//! simulated flight, whose clock starts at 0). Logging allocates (each message is serialised, as the CSV
//! writer's rows are); the ground daemon's loop already does, the onboard loop never calls it.

pub mod frames;
mod live;
pub mod messages;
pub mod recorder;
#[cfg(test)]
mod tests;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use foxglove::messages::{
    FrameTransform, FrameTransforms, Log, Pose, PoseInFrame, PosesInFrame, Quaternion, Timestamp,
    Vector3, log::Level,
};
use foxglove::{Channel, Context, McapWriterHandle, RawChannel, Schema};
use serde::Serialize;

use frames::{BODY, NED, Quat, WORLD, WORLD_FROM_NED};
pub use live::LiveServer;

/// The MCAP file's name inside a log directory (`--log DIR`, `fly --out DIR`).
pub const FILE_NAME: &str = "flight.mcap";

/// Topic names, in one place (docs/logs.md describes each).
pub mod topics {
    /// The vehicle's pose, `foxglove.PoseInFrame` in `ned`.
    pub const POSE: &str = "/pose";
    /// `world → ned` and `ned → base_link`, `foxglove.FrameTransforms`.
    pub const TF: &str = "/tf";
    /// The reference (desired) pose, `foxglove.PoseInFrame` in `ned`.
    pub const REFERENCE: &str = "/reference";
    /// The whole planned trajectory, `foxglove.PosesInFrame`, logged once at the start.
    pub const REFERENCE_PATH: &str = "/reference_path";
    /// The ground law's setpoint, JSON.
    pub const SETPOINT: &str = "/setpoint";
    /// The vehicle's telemetry (the CSV's columns), JSON.
    pub const TELEMETRY: &str = "/telemetry";
    /// The extended states β, JSON.
    pub const BETA: &str = "/beta";
    /// The perturbation δ a simulator applied, JSON (simulated flights only).
    pub const DISTURBANCE: &str = "/disturbance";
    /// Motor duties, JSON.
    pub const DUTIES: &str = "/duties";
    /// Link statistics of both ends, JSON.
    pub const LINK: &str = "/link";
    /// Changes of the vehicle's arming and failsafe state, JSON.
    pub const FAILSAFE: &str = "/failsafe";
    /// Changes of the ground's mission phase, JSON.
    pub const PHASE: &str = "/phase";
    /// Failsafe and phase changes as text, `foxglove.Log`.
    pub const LOG: &str = "/log";
}

/// Where a flight log goes.
#[derive(Debug, Clone, Default)]
pub struct LogTargets {
    /// The MCAP file to write (created or truncated), if any.
    pub mcap: Option<PathBuf>,
    /// The address to serve the Foxglove WebSocket protocol on, if any.
    pub live: Option<SocketAddr>,
    /// Unix time of the writer's clock zero [ns].
    pub epoch_unix_ns: u64,
}

/// A JSON channel: a raw channel with a JSON Schema.
struct JsonChannel(Arc<RawChannel>);

impl JsonChannel {
    fn new<T: Serialize>(ctx: &Arc<Context>, topic: &str, title: &str, sample: &T) -> Self {
        let schema = messages::schema_of(title, sample).to_string().into_bytes();
        let ch = ctx
            .channel_builder(topic)
            .message_encoding("json")
            .schema(Schema::new(title, "jsonschema", schema))
            .build_raw()
            .expect("each topic is created once per context");
        Self(ch)
    }

    fn log<T: Serialize>(&self, msg: &T, log_time: u64) {
        let bytes = serde_json::to_vec(msg).expect("a flight-log message always serialises");
        self.0
            .log_with_meta(&bytes, foxglove::PartialMetadata::with_log_time(log_time));
    }
}

/// The flight's channels and sinks. Dropping it closes the file; [`FlightLog::close`] reports errors.
pub struct FlightLog {
    epoch_unix_ns: u64,
    pose: Channel<PoseInFrame>,
    tf: Channel<FrameTransforms>,
    reference: Channel<PoseInFrame>,
    reference_path: Channel<PosesInFrame>,
    log: Channel<Log>,
    setpoint: JsonChannel,
    telemetry: JsonChannel,
    beta: JsonChannel,
    disturbance: Option<JsonChannel>,
    duties: JsonChannel,
    link: JsonChannel,
    failsafe: JsonChannel,
    phase: JsonChannel,
    mcap: Option<(McapWriterHandle<BufWriter<File>>, PathBuf)>,
    live: Option<LiveServer>,
    // Last: the channels and sinks above belong to it.
    _ctx: Arc<Context>,
}

impl FlightLog {
    /// Opens the sinks of `targets` and creates the channels (`/disturbance` only if `simulated`).
    /// `metadata` goes into the file's `flight` metadata record (scenario, profile, source, ...).
    pub fn create(
        targets: &LogTargets,
        simulated: bool,
        metadata: BTreeMap<String, String>,
    ) -> anyhow::Result<Self> {
        let ctx = Context::new();
        // Sinks first, so that the file holds every message from the first one.
        let mcap = match &targets.mcap {
            Some(path) => {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir)
                        .with_context(|| format!("creating {}", dir.display()))?;
                }
                let file = File::create(path)
                    .with_context(|| format!("creating flight log {}", path.display()))?;
                let handle = ctx
                    .mcap_writer()
                    .create(BufWriter::new(file))
                    .with_context(|| format!("writing flight log {}", path.display()))?;
                handle
                    .write_metadata("flight", metadata)
                    .with_context(|| format!("writing flight log {}", path.display()))?;
                Some((handle, path.clone()))
            }
            None => None,
        };
        let live = match targets.live {
            Some(addr) => Some(LiveServer::start(&ctx, addr)?),
            None => None,
        };
        let build = |topic: &str| ctx.channel_builder(topic);
        let sample_row = messages::Telemetry::new(0.0, 0.0, "", &protocol::Telemetry::default());
        Ok(Self {
            epoch_unix_ns: targets.epoch_unix_ns,
            pose: build(topics::POSE).build(),
            tf: build(topics::TF).build(),
            reference: build(topics::REFERENCE).build(),
            reference_path: build(topics::REFERENCE_PATH).build(),
            log: build(topics::LOG).build(),
            setpoint: JsonChannel::new(
                &ctx,
                topics::SETPOINT,
                "Setpoint",
                &messages::Setpoint::default(),
            ),
            telemetry: JsonChannel::new(&ctx, topics::TELEMETRY, "Telemetry", &sample_row),
            beta: JsonChannel::new(&ctx, topics::BETA, "Beta", &messages::Beta::default()),
            disturbance: simulated.then(|| {
                JsonChannel::new(
                    &ctx,
                    topics::DISTURBANCE,
                    "Disturbance",
                    &messages::Disturbance::default(),
                )
            }),
            duties: JsonChannel::new(&ctx, topics::DUTIES, "Duties", &messages::Duties::default()),
            link: JsonChannel::new(&ctx, topics::LINK, "Link", &messages::Link::default()),
            failsafe: JsonChannel::new(
                &ctx,
                topics::FAILSAFE,
                "Failsafe",
                &messages::Failsafe::default(),
            ),
            phase: JsonChannel::new(&ctx, topics::PHASE, "Phase", &messages::Phase::default()),
            mcap,
            live,
            _ctx: ctx,
        })
    }

    /// The live server's address (with the port the OS chose for port 0), if serving.
    pub fn live_addr(&self) -> Option<SocketAddr> {
        self.live.as_ref().map(LiveServer::addr)
    }

    /// The MCAP file's path, if writing one.
    pub fn mcap_path(&self) -> Option<&Path> {
        self.mcap.as_ref().map(|(_, p)| p.as_path())
    }

    /// Log time of clock reading `t` [ns since the Unix epoch].
    fn stamp(&self, t: Duration) -> u64 {
        self.epoch_unix_ns
            .saturating_add(u64::try_from(t.as_nanos()).unwrap_or(u64::MAX))
    }

    fn timestamp(ns: u64) -> Timestamp {
        Timestamp::new(
            u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
            (ns % 1_000_000_000) as u32,
        )
    }

    fn pose_msg(pos: [f64; 3], q: Quat) -> Pose {
        Pose {
            position: Some(Vector3 {
                x: pos[0],
                y: pos[1],
                z: pos[2],
            }),
            orientation: Some(Quaternion {
                x: q[0],
                y: q[1],
                z: q[2],
                w: q[3],
            }),
        }
    }

    /// The vehicle at clock `t`: position `pos` (NED) [m] and Z-Y-X Euler attitude `[φ, θ, ψ]` [rad],
    /// on `/pose` and, as `ned → base_link`, on `/tf`.
    pub fn pose(&self, t: Duration, pos: [f64; 3], euler: [f64; 3]) {
        let ns = self.stamp(t);
        let ts = Some(Self::timestamp(ns));
        let q = frames::quat_from_euler(euler[0], euler[1], euler[2]);
        let pose = Self::pose_msg(pos, q);
        self.pose.log_with_time(
            &PoseInFrame {
                timestamp: ts,
                frame_id: NED.into(),
                pose: Some(pose),
            },
            ns,
        );
        let world = FrameTransform {
            timestamp: ts,
            parent_frame_id: WORLD.into(),
            child_frame_id: NED.into(),
            translation: Some(Vector3::default()),
            rotation: Self::pose_msg([0.0; 3], WORLD_FROM_NED).orientation,
        };
        let body = FrameTransform {
            timestamp: ts,
            parent_frame_id: NED.into(),
            child_frame_id: BODY.into(),
            translation: pose.position,
            rotation: pose.orientation,
        };
        self.tf.log_with_time(
            &FrameTransforms {
                transforms: vec![world, body],
            },
            ns,
        );
    }

    /// The reference at clock `t`: position `pos` (NED) [m], yaw `psi` [rad], on `/reference`.
    pub fn reference(&self, t: Duration, pos: [f64; 3], psi: f64) {
        let ns = self.stamp(t);
        self.reference.log_with_time(
            &PoseInFrame {
                timestamp: Some(Self::timestamp(ns)),
                frame_id: NED.into(),
                pose: Some(Self::pose_msg(pos, frames::quat_from_euler(0.0, 0.0, psi))),
            },
            ns,
        );
    }

    /// The planned trajectory as `(position [m], yaw [rad])` points, on `/reference_path`.
    pub fn reference_path(&self, t: Duration, points: impl IntoIterator<Item = ([f64; 3], f64)>) {
        let ns = self.stamp(t);
        self.reference_path.log_with_time(
            &PosesInFrame {
                timestamp: Some(Self::timestamp(ns)),
                frame_id: NED.into(),
                poses: points
                    .into_iter()
                    .map(|(p, psi)| Self::pose_msg(p, frames::quat_from_euler(0.0, 0.0, psi)))
                    .collect(),
            },
            ns,
        );
    }

    /// A line of text on `/log` (`warning` marks a failsafe stage other than nominal).
    pub fn text(&self, t: Duration, warning: bool, message: String) {
        let ns = self.stamp(t);
        self.log.log_with_time(
            &Log {
                timestamp: Some(Self::timestamp(ns)),
                level: if warning { Level::Warning } else { Level::Info } as i32,
                message,
                name: "flight".into(),
                ..Log::default()
            },
            ns,
        );
    }

    /// `/setpoint` at clock `t`.
    pub fn setpoint(&self, t: Duration, msg: &messages::Setpoint) {
        self.setpoint.log(msg, self.stamp(t));
    }

    /// `/telemetry` at clock `t`.
    pub fn telemetry(&self, t: Duration, msg: &messages::Telemetry<'_>) {
        self.telemetry.log(msg, self.stamp(t));
    }

    /// `/beta` at clock `t`.
    pub fn beta(&self, t: Duration, msg: &messages::Beta) {
        self.beta.log(msg, self.stamp(t));
    }

    /// `/disturbance` at clock `t` (dropped unless the log was created `simulated`).
    pub fn disturbance(&self, t: Duration, msg: &messages::Disturbance) {
        if let Some(ch) = &self.disturbance {
            ch.log(msg, self.stamp(t));
        }
    }

    /// `/duties` at clock `t`.
    pub fn duties(&self, t: Duration, msg: &messages::Duties) {
        self.duties.log(msg, self.stamp(t));
    }

    /// `/link` at clock `t`.
    pub fn link(&self, t: Duration, msg: &messages::Link) {
        self.link.log(msg, self.stamp(t));
    }

    /// `/failsafe` at clock `t`.
    pub fn failsafe(&self, t: Duration, msg: &messages::Failsafe) {
        self.failsafe.log(msg, self.stamp(t));
    }

    /// `/phase` at clock `t`.
    pub fn phase(&self, t: Duration, msg: &messages::Phase) {
        self.phase.log(msg, self.stamp(t));
    }

    /// Writes what is buffered to the file (the daemon calls it about once a second, so a killed
    /// daemon loses little; the file's summary is written only by [`FlightLog::close`]).
    pub fn flush(&self) -> anyhow::Result<()> {
        if let Some((h, p)) = &self.mcap {
            h.flush()
                .with_context(|| format!("writing flight log {}", p.display()))?;
        }
        Ok(())
    }

    /// Finishes the file (summary, index) and stops the live server.
    pub fn close(mut self) -> anyhow::Result<()> {
        if let Some(live) = self.live.take() {
            live.stop();
        }
        if let Some((h, p)) = self.mcap.take() {
            h.close()
                .map_err(anyhow::Error::from)
                .and_then(|w| {
                    w.into_inner()
                        .map_err(|e| anyhow::Error::from(e.into_error()))
                })
                .and_then(|f| f.sync_all().map_err(anyhow::Error::from))
                .with_context(|| format!("finishing flight log {}", p.display()))?;
        }
        Ok(())
    }
}
