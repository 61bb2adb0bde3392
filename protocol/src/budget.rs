//! Link budget: bytes per second of the periodic streams against the line rate (`docs/protocol.md`
//! §8). Daemons check it at start-up and refuse a configuration above [`MAX_LINK_LOAD`].

use crate::frame::MessageType;

/// Highest fraction of the line rate the periodic streams of one direction may take; the rest is
/// for command retries, acks, parameter traffic and resynchronisation after errors.
pub const MAX_LINK_LOAD: f64 = 0.9;

/// Bytes per second an 8N1 serial line carries at `baud` (10 bits per byte).
pub fn line_bytes_per_s(baud: u32) -> f64 {
    f64::from(baud) / 10.0
}

/// Frame length of `ty` \[bytes\], authenticated or not.
pub fn frame_bytes(ty: MessageType, authenticated: bool) -> usize {
    if authenticated {
        ty.auth_frame_len()
    } else {
        ty.frame_len()
    }
}

/// The vehicle's periodic downlink streams: telemetry and heartbeats at the given rates \[Hz\],
/// LinkStatus and VehicleHealth at their fixed 1 Hz.
pub fn vehicle_downlink(telemetry_hz: f64, heartbeat_hz: f64) -> [(MessageType, f64); 4] {
    [
        (MessageType::Telemetry, telemetry_hz),
        (MessageType::Heartbeat, heartbeat_hz),
        (
            MessageType::LinkStatus,
            f64::from(crate::wire::link_status::LINK_STATUS_HZ),
        ),
        (
            MessageType::VehicleHealth,
            f64::from(crate::wire::vehicle_health::VEHICLE_HEALTH_HZ),
        ),
    ]
}

/// The ground's periodic uplink streams: setpoints and heartbeats at the given rates \[Hz\], the
/// MissionClock at its fixed 1 Hz (docs/protocol.md §4.11; the preview's upload is before arm and
/// not periodic).
pub fn ground_uplink(setpoint_hz: f64, heartbeat_hz: f64) -> [(MessageType, f64); 3] {
    [
        (MessageType::Setpoint, setpoint_hz),
        (MessageType::Heartbeat, heartbeat_hz),
        (
            MessageType::MissionClock,
            f64::from(crate::wire::preview::MISSION_CLOCK_HZ),
        ),
    ]
}

/// One direction's periodic streams: (type, rate \[Hz\]) pairs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    /// Bytes per second the streams need.
    pub bytes_per_s: f64,
    /// Bytes per second the line carries.
    pub line_bytes_per_s: f64,
}

impl Budget {
    /// The load of `streams` on a line at `baud`.
    pub fn of(streams: &[(MessageType, f64)], authenticated: bool, baud: u32) -> Self {
        let bytes_per_s = streams
            .iter()
            .map(|&(ty, hz)| frame_bytes(ty, authenticated) as f64 * hz)
            .sum();
        Budget {
            bytes_per_s,
            line_bytes_per_s: line_bytes_per_s(baud),
        }
    }

    /// Fraction of the line rate used.
    pub fn load(&self) -> f64 {
        self.bytes_per_s / self.line_bytes_per_s
    }

    /// Whether the load is within [`MAX_LINK_LOAD`].
    pub fn fits(&self) -> bool {
        self.load() <= MAX_LINK_LOAD
    }

    /// Highest rate \[Hz\] of a stream of `ty` frames that keeps the load within
    /// [`MAX_LINK_LOAD`] next to `other` bytes per second.
    pub fn max_rate(ty: MessageType, authenticated: bool, baud: u32, other: f64) -> f64 {
        let room = MAX_LINK_LOAD * line_bytes_per_s(baud) - other;
        (room / frame_bytes(ty, authenticated) as f64).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use MessageType::{Heartbeat, LinkStatus, Setpoint, Telemetry, VehicleHealth};

    /// The numbers of docs/protocol.md §8.
    #[test]
    fn the_spec_table() {
        let up = ground_uplink(50.0, 2.0);
        let down = vehicle_downlink(20.0, 2.0);
        let pct = |s: &[(MessageType, f64)], auth, baud| {
            (Budget::of(s, auth, baud).load() * 1000.0).round() / 10.0
        };
        // Setpoints 800 (1350 keyed) + heartbeats 20 (42) + MissionClock 9 (20) B/s.
        assert_eq!(Budget::of(&up, true, 9600).bytes_per_s, 1412.0);
        assert_eq!(Budget::of(&up, false, 9600).bytes_per_s, 829.0);
        assert_eq!(
            [9600, 57_600, 115_200].map(|b| pct(&up, false, b)),
            [86.4, 14.4, 7.2]
        );
        assert_eq!(
            [9600, 57_600, 115_200].map(|b| pct(&up, true, b)),
            [147.1, 24.5, 12.3]
        );
        assert_eq!(
            [9600, 57_600, 115_200].map(|b| pct(&down, false, b)),
            [95.7, 16.0, 8.0]
        );
        assert_eq!(
            [9600, 57_600, 115_200].map(|b| pct(&down, true, b)),
            [123.2, 20.5, 10.3]
        );
        assert!(!Budget::of(&up, true, 9600).fits());
        assert!(Budget::of(&up, false, 9600).fits());
        // At 9600 baud, authenticated setpoints fit up to 29 Hz next to 2 Hz heartbeats and the
        // 1 Hz MissionClock (30 Hz before the MissionClock).
        let hb = 2.0 * frame_bytes(Heartbeat, true) as f64;
        let clock = frame_bytes(MessageType::MissionClock, true) as f64;
        let max = Budget::max_rate(Setpoint, true, 9600, hb + clock);
        assert!((29.0..30.0).contains(&max), "{max}");
        assert_eq!(pct(&ground_uplink(25.0, 2.0), true, 9600), 76.8);
        assert!(Budget::of(&ground_uplink(25.0, 2.0), true, 9600).fits());
        // Next to the heartbeats, LinkStatus and VehicleHealth: at most 13 Hz of authenticated
        // telemetry at 9600 baud (10 Hz, a divisor of the 1 kHz loop, takes 68.0 %), 18 Hz
        // unauthenticated.
        let side = hb + (frame_bytes(LinkStatus, true) + frame_bytes(VehicleHealth, true)) as f64;
        let max_tel = Budget::max_rate(Telemetry, true, 9600, side);
        assert!((13.0..14.0).contains(&max_tel), "{max_tel}");
        assert_eq!(pct(&vehicle_downlink(10.0, 2.0), true, 9600), 68.0);
        assert!(Budget::of(&vehicle_downlink(10.0, 2.0), true, 9600).fits());
        let side_v1 =
            20.0 + (frame_bytes(LinkStatus, false) + frame_bytes(VehicleHealth, false)) as f64;
        let max_v1 = Budget::max_rate(Telemetry, false, 9600, side_v1);
        assert!((18.0..19.0).contains(&max_v1), "{max_v1}");
        assert_eq!(Budget::of(&down, true, 9600).bytes_per_s, 1183.0);
        assert_eq!(Budget::of(&down, false, 9600).bytes_per_s, 919.0);
        let fifty = vehicle_downlink(50.0, 2.0);
        assert_eq!(
            [57_600, 115_200].map(|b| pct(&fifty, true, b)),
            [48.1, 24.1]
        );
    }
}
