//! What the bridge reads of the station on each pass, as plain data: tests build it by hand, the
//! daemon takes it from the running [`Station`] with [`StationView::of`].

use core::time::Duration;

use protocol::{CommandKind, LinkStats, RefusalReason, Setpoint, Telemetry};

use crate::law::{GroundOutput, PoseEstimate};
use crate::station::{MissionPhase, Station};
use crate::trajectory::RefSample;

/// A snapshot of the ground station.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StationView {
    /// Mission phase.
    pub phase: MissionPhase,
    /// Mission time [s] (`None` before take-off).
    pub mission_t: Option<f64>,
    /// The pose filter's estimate (NED, predicted to the arrival of the latest pose).
    pub estimate: PoseEstimate,
    /// Poses handled so far [count]: a change means a new estimate.
    pub poses: u64,
    /// The reference of the latest law step (NED, with derivatives).
    pub reference: RefSample,
    /// The latest law output (the setpoint the ground sends, before quantisation).
    pub output: GroundOutput,
    /// Whether setpoints are being produced (a law step has run with a finite result).
    pub has_setpoint: bool,
    /// The vehicle's latest telemetry and when it arrived (ground clock).
    pub telemetry: Option<(Duration, Telemetry)>,
    /// The station's decoder of the downlink.
    pub downlink: LinkStats,
    /// Whether the ground law's integrators run (the vehicle follows the ground's setpoints).
    pub integrating: bool,
    /// Why the mission was aborted (or is being landed to abort), if it was.
    pub abort_reason: Option<&'static str>,
    /// The last command the vehicle refused and the reason its ack gave.
    pub refusal: Option<(CommandKind, RefusalReason)>,
}

impl StationView {
    /// The station's state at `now`.
    pub fn of(station: &Station, now: Duration) -> Self {
        let stats = station.stats();
        let output = *station.output();
        Self {
            phase: station.phase(),
            mission_t: station.mission_time(now),
            estimate: *station.estimate(),
            poses: stats.poses,
            reference: *station.reference(),
            output,
            has_setpoint: stats.law_steps > 0 && finite(&output.to_setpoint()),
            telemetry: station.telemetry().copied(),
            downlink: *station.link_stats(),
            integrating: station.integrating(),
            abort_reason: station.abort_reason(),
            refusal: station.refusal(),
        }
    }
}

fn finite(sp: &Setpoint) -> bool {
    sp.to_array().iter().all(|v| v.is_finite())
}
