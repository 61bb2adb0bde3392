//! COMMAND_LONG from a GCS → what the ground does about it, and when the GCS hears the result.
//!
//! | command | when | does | COMMAND_ACK |
//! | --- | --- | --- | --- |
//! | COMPONENT_ARM_DISARM, param1 = 1 | arming phase, vehicle heard | `request_start` (the mission starts) | IN_PROGRESS, then ACCEPTED once the vehicle acknowledged the arm (phase flying), FAILED if the ground gives up |
//! | | flying or landing | nothing (already armed; arming is idempotent on the link too) | ACCEPTED |
//! | | no pose yet, or vehicle not heard | nothing | TEMPORARILY_REJECTED + STATUSTEXT |
//! | | mission over | nothing (one mission per ground run) | DENIED + STATUSTEXT |
//! | COMPONENT_ARM_DISARM, param1 = 0 | on the floor (not flying, or below 2 × touchdown height) | `request_disarm` | IN_PROGRESS, then ACCEPTED once disarmed (phase done) |
//! | | in the air | nothing: a plain disarm in flight would drop the vehicle (PX4 refuses it too) | DENIED + STATUSTEXT |
//! | COMPONENT_ARM_DISARM, param1 = 0, param2 = 21196 | always | `request_kill` (motors off at once, latched) | IN_PROGRESS, then ACCEPTED once the vehicle acknowledged |
//! | DO_FLIGHTTERMINATION, param1 ≥ 0.5 | always | `request_kill` | as the forced disarm |
//! | NAV_LAND | flying | `request_land` (the reference descends to the floor; the ground disarms on touchdown) | ACCEPTED once the phase is landing |
//! | | landing | nothing | ACCEPTED |
//! | | otherwise | nothing | DENIED + STATUSTEXT |
//! | anything else | | nothing | UNSUPPORTED |
//!
//! A forced *arm* (param2 = 2989 or 21196) is a plain arm: the ground has no checks of its own to
//! bypass, and the vehicle's (fresh setpoints) are not the GCS's to skip.

use mavlink::dialects::common::{COMMAND_LONG_DATA, MavCmd, MavResult};

use super::view::StationView;
use crate::station::{MissionPhase, Station};
use core::time::Duration;

/// MAVLink's magic `param2` of COMPONENT_ARM_DISARM that forces a disarm in flight.
pub const FORCE_DISARM_CODE: f32 = 21196.0;

/// What the bridge asks of the station: the same requests the ground's own operator makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StationRequest {
    /// Start the mission (`Station::request_start`): arm after the pre-arm setpoints.
    Start,
    /// Land from where the vehicle is (`Station::request_land`).
    Land,
    /// Disarm (`Station::request_disarm`).
    Disarm,
    /// Kill the motors (`Station::request_kill`).
    Kill,
}

impl StationRequest {
    /// Passes the request to the station.
    pub fn apply(self, station: &mut Station, now: Duration) {
        match self {
            StationRequest::Start => station.request_start(now),
            StationRequest::Land => station.request_land(now),
            StationRequest::Disarm => station.request_disarm(now),
            StationRequest::Kill => station.request_kill(now),
        }
    }
}

/// The station state a deferred command waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Awaiting {
    /// Phase flying (the vehicle acknowledged the arm).
    Armed,
    /// Phase done (the vehicle acknowledged the disarm or kill).
    Disarmed,
    /// Phase landing or later.
    Landing,
}

impl Awaiting {
    /// The final result once `phase` settles it, `None` while it does not.
    pub fn resolve(self, phase: MissionPhase) -> Option<MavResult> {
        use MissionPhase as P;
        let ok = Some(MavResult::MAV_RESULT_ACCEPTED);
        let failed = Some(MavResult::MAV_RESULT_FAILED);
        match (self, phase) {
            (Awaiting::Armed, P::Flying | P::Landing) => ok,
            (Awaiting::Armed, P::Disarming | P::Done | P::Aborted) => failed,
            (Awaiting::Disarmed, P::Done) => ok,
            (Awaiting::Disarmed, P::Aborted) => failed,
            (Awaiting::Landing, P::Landing | P::Disarming | P::Done) => ok,
            (Awaiting::Landing, P::Aborted) => failed,
            _ => None,
        }
    }
}

/// The decision about one command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Answer now with this result (and, for a refusal, say why in a STATUSTEXT).
    Answer(MavResult, Option<&'static str>),
    /// Make the request (if any), then answer once the station reaches the awaited state.
    Defer(Option<StationRequest>, Awaiting),
}

/// What the command asks, given the station's state. `vehicle_heard`: fresh telemetry;
/// `touchdown_height`: the mission's touchdown height \[m\].
pub fn decide(
    cmd: &COMMAND_LONG_DATA,
    view: &StationView,
    vehicle_heard: bool,
    touchdown_height: f64,
) -> Decision {
    use Decision::{Answer, Defer};
    use MavResult::*;
    use MissionPhase as P;
    let over = matches!(view.phase, P::Disarming | P::Done | P::Aborted);
    match cmd.command {
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if cmd.param1 >= 0.5 => match view.phase {
            P::Flying | P::Landing => Answer(MAV_RESULT_ACCEPTED, None),
            P::WaitPose => Answer(
                MAV_RESULT_TEMPORARILY_REJECTED,
                Some("Arm refused: no pose from the mocap yet"),
            ),
            P::Arming if !vehicle_heard => Answer(
                MAV_RESULT_TEMPORARILY_REJECTED,
                Some("Arm refused: vehicle not heard on the radio"),
            ),
            P::Arming => Defer(Some(StationRequest::Start), Awaiting::Armed),
            P::Disarming | P::Done | P::Aborted => Answer(
                MAV_RESULT_DENIED,
                Some("Arm refused: mission over, restart the ground"),
            ),
        },
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if cmd.param2 == FORCE_DISARM_CODE => {
            Defer(Some(StationRequest::Kill), Awaiting::Disarmed)
        }
        MavCmd::MAV_CMD_DO_FLIGHTTERMINATION if cmd.param1 >= 0.5 => {
            Defer(Some(StationRequest::Kill), Awaiting::Disarmed)
        }
        MavCmd::MAV_CMD_DO_FLIGHTTERMINATION => Answer(MAV_RESULT_ACCEPTED, None),
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
            let height = -view.estimate.pos.z;
            let in_air =
                matches!(view.phase, P::Flying | P::Landing) && height > 2.0 * touchdown_height;
            match view.phase {
                _ if in_air => Answer(
                    MAV_RESULT_DENIED,
                    Some("Disarm refused in flight: land, or force (kill)"),
                ),
                P::Done => Answer(MAV_RESULT_ACCEPTED, None),
                P::Disarming => Defer(None, Awaiting::Disarmed),
                _ => Defer(Some(StationRequest::Disarm), Awaiting::Disarmed),
            }
        }
        MavCmd::MAV_CMD_NAV_LAND => match view.phase {
            P::Flying => Defer(Some(StationRequest::Land), Awaiting::Landing),
            P::Landing => Answer(MAV_RESULT_ACCEPTED, None),
            _ if over => Answer(MAV_RESULT_DENIED, Some("Land refused: mission over")),
            _ => Answer(MAV_RESULT_DENIED, Some("Land refused: not flying")),
        },
        _ => Answer(MAV_RESULT_UNSUPPORTED, None),
    }
}
