//! VehicleHealth (vehicle → ground, 1 Hz), 17 bytes: what the vehicle's supervisor, IMU guard and
//! loop counted, so the ground (and its operator) sees the faults the vehicle rode through.
//!
//! | bytes | field | meaning |
//! | --- | --- | --- |
//! | 0..2 | imu_spikes | IMU samples refused as spikes (non-finite, beyond full scale, gyro step) |
//! | 2..4 | imu_stale | IMU samples refused for a timestamp not advancing |
//! | 4..6 | imu_freezes | runs of bit-identical (frozen) IMU samples refused |
//! | 6..8 | imu_gaps | gaps coasted on the gyro model |
//! | 8..10 | estimator_refused | samples the attitude estimator refused |
//! | 10..12 | missed_deadlines | 1 kHz loop deadlines missed |
//! | 12..14 | failsafe_transitions | link-stage changes (Nominal ↔ Hold ↔ LevelDescend) |
//! | 14..16 | auto_disarms | motor stops the supervisor decided (touchdown, tumble, IMU lost) |
//! | 16 | self_land | bits 0–3: cause of the last landing the vehicle started by itself (0 none, 1 battery critical, 2 loop missing deadlines); bits 4–7: how many (saturating at 15) |
//!
//! Each counter is a u16, little-endian, counted since the onboard daemon started, **saturating** at
//! 65535 (never wrapping, as LinkStatus: a flood of faults cannot bring a count back to a
//! harmless-looking value). A cause code above 2, or a cause without a count (or a count without a
//! cause), is malformed, so every accepted payload re-encodes to its own bytes. 2 + 17 = 19 bytes are
//! checked (13 + 17 = 30 authenticated): CRC-16 in both versions.

use crate::DecodeError;

/// Rate the vehicle sends VehicleHealth at \[Hz\].
pub const VEHICLE_HEALTH_HZ: u32 = 1;

/// Why the vehicle started a landing of its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum SelfLandCause {
    /// The battery monitor latched Critical.
    Battery,
    /// The loop missed more deadlines in a second than the configuration allows.
    LoopDeadlines,
}

impl SelfLandCause {
    fn code(self) -> u8 {
        match self {
            SelfLandCause::Battery => 1,
            SelfLandCause::LoopDeadlines => 2,
        }
    }
}

/// The vehicle's fault counters, as sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct VehicleHealth {
    /// IMU samples refused as spikes.
    pub imu_spikes: u16,
    /// IMU samples refused as stale.
    pub imu_stale: u16,
    /// Runs of frozen IMU samples.
    pub imu_freezes: u16,
    /// IMU gaps coasted.
    pub imu_gaps: u16,
    /// Samples the estimator refused.
    pub estimator_refused: u16,
    /// Loop deadlines missed.
    pub missed_deadlines: u16,
    /// Link-stage changes.
    pub failsafe_transitions: u16,
    /// Motor stops decided by the supervisor.
    pub auto_disarms: u16,
    /// Landings the vehicle started by itself, 0..=15 (saturating).
    pub self_lands: u8,
    /// The cause of the last one (`None` iff `self_lands == 0`).
    pub last_self_land: Option<SelfLandCause>,
}

/// A u64 count as its saturated u16 wire value.
pub fn saturate_u16(v: u64) -> u16 {
    u16::try_from(v).unwrap_or(u16::MAX)
}

impl VehicleHealth {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 17;

    fn counters(&self) -> [u16; 8] {
        [
            self.imu_spikes,
            self.imu_stale,
            self.imu_freezes,
            self.imu_gaps,
            self.estimator_refused,
            self.missed_deadlines,
            self.failsafe_transitions,
            self.auto_disarms,
        ]
    }

    /// Writes the payload. A cause without a count is sent with a count of 1, a count without a
    /// cause as no landing, so what is written always parses.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) {
        for (i, v) in self.counters().into_iter().enumerate() {
            out[2 * i..2 * i + 2].copy_from_slice(&v.to_le_bytes());
        }
        out[16] = match self.last_self_land {
            Some(c) => self.self_lands.clamp(1, 15) << 4 | c.code(),
            None => 0,
        };
    }

    /// Reads a payload; an unknown cause code, or a count and cause that disagree, is `Malformed`.
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        let f = |i: usize| u16::from_le_bytes([b[2 * i], b[2 * i + 1]]);
        let (count, cause) = (b[16] >> 4, b[16] & 0x0F);
        let last_self_land = match (count, cause) {
            (0, 0) => None,
            (1.., 1) => Some(SelfLandCause::Battery),
            (1.., 2) => Some(SelfLandCause::LoopDeadlines),
            _ => return Err(DecodeError::Malformed),
        };
        Ok(VehicleHealth {
            imu_spikes: f(0),
            imu_stale: f(1),
            imu_freezes: f(2),
            imu_gaps: f(3),
            estimator_refused: f(4),
            missed_deadlines: f(5),
            failsafe_transitions: f(6),
            auto_disarms: f(7),
            self_lands: count,
            last_self_land,
        })
    }

    /// Total IMU faults (spikes, stale samples, freezes, gaps), saturating.
    pub fn imu_faults(&self) -> u32 {
        u32::from(self.imu_spikes)
            + u32::from(self.imu_stale)
            + u32::from(self.imu_freezes)
            + u32::from(self.imu_gaps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::VEHICLE_HEALTH;

    #[test]
    fn known_good_bytes_round_trip_and_malformed_causes() {
        let mut out = [0u8; VehicleHealth::WIRE_LEN];
        VEHICLE_HEALTH.emit(&mut out);
        assert_eq!(
            out,
            [3, 0, 1, 0, 2, 0, 1, 0, 0, 0, 0x39, 0x30, 4, 0, 1, 0, 0x12]
        );
        assert_eq!(VehicleHealth::parse(&out), Ok(VEHICLE_HEALTH));
        assert_eq!(VEHICLE_HEALTH.imu_faults(), 7);
        for bad in [0x01, 0x10, 0x13, 0x1F, 0xF0] {
            out[16] = bad;
            assert_eq!(
                VehicleHealth::parse(&out),
                Err(DecodeError::Malformed),
                "{bad:#x}"
            );
        }
        // Every valid last byte re-encodes to itself.
        for count in 0u8..16 {
            for cause in 0u8..3 {
                out[16] = count << 4 | cause;
                if let Ok(h) = VehicleHealth::parse(&out) {
                    let mut again = [0u8; VehicleHealth::WIRE_LEN];
                    h.emit(&mut again);
                    assert_eq!(again, out);
                }
            }
        }
        assert_eq!(saturate_u16(70_000), u16::MAX);
        assert_eq!(saturate_u16(7), 7);
        let mut all = [0xFF; VehicleHealth::WIRE_LEN];
        all[16] = 0;
        assert_eq!(
            VehicleHealth::parse(&all).map(|h| h.missed_deadlines),
            Ok(u16::MAX)
        );
    }
}
