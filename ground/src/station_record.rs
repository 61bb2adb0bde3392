//! A station event together with what a flight recorder needs to know about the station at that moment
//! (phase, mission time, the downlink decoder's counts, the ground law's β1 and β2). The ground daemon
//! records events as they come; the lockstep simulator keeps them ([`RecordedEvent`]) and writes its
//! flight log after the flight, through the same recorder. Plain data: no feature needed to build it.

use std::time::Duration;

use protocol::LinkStats;

use crate::station::{MissionPhase, Station, StationEvent};

/// The station's state that goes into a log next to an event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StationSnapshot {
    /// When [s on the station's clock].
    pub at: Duration,
    /// Mission phase.
    pub phase: MissionPhase,
    /// Mission time [s] (`None` before take-off).
    pub mission_t: Option<f64>,
    /// The ground's decoder of the downlink.
    pub downlink: LinkStats,
    /// β1z [m/s²], β1ψ [rad/s²], β2x, β2y [m/s²] of the latest law step.
    pub beta12: [f64; 4],
}

impl StationSnapshot {
    /// `station`'s state at `at`.
    pub fn of(station: &Station, at: Duration) -> Self {
        let out = station.output();
        Self {
            at,
            phase: station.phase(),
            mission_t: station.mission_time(at),
            downlink: *station.link_stats(),
            beta12: [out.beta1[0], out.beta1[1], out.beta2[0], out.beta2[1]],
        }
    }
}

/// One event as a recorder gets it.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedEvent {
    /// The station when it happened.
    pub snapshot: StationSnapshot,
    /// What happened.
    pub event: StationEvent,
}
