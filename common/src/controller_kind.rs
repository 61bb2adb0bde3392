//! Which flight controller a flight uses: the paper's integral backstepping law or the PX4-style PID
//! cascade baseline (docs/baseline.md). Both daemons and the simulator name it the same way.
//!
//! Both controllers speak the same 12-byte setpoint frame with the same meaning of every field
//! (θd, φd [rad], θ̇d, φ̇d [rad/s], ũ [m/s²], τ̃ψ [rad/s²]), so a mismatch cannot command anything
//! the vehicle would misread; it would silently fly a hybrid, which is what the arming handshake
//! ([`CONTROLLER_PARAM_ID`]) prevents.

use core::fmt;
use core::str::FromStr;

/// Read-only parameter the vehicle answers a `ParamGet` for with its [`ControllerKind::code`]
/// (not in the writable parameter table: a controller cannot be swapped in flight).
pub const CONTROLLER_PARAM_ID: u16 = 0x0300;

/// The control law of a flight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// The paper's integral backstepping law (9), split ground/vehicle as in its Fig. 17.
    #[default]
    Backstepping,
    /// PX4-style cascade: position P → velocity PID (ground), attitude P → rate PID (vehicle).
    Pid,
}

impl ControllerKind {
    /// Both, in code order.
    pub const ALL: [ControllerKind; 2] = [ControllerKind::Backstepping, ControllerKind::Pid];

    /// Value of [`CONTROLLER_PARAM_ID`] on the wire.
    pub fn code(self) -> u8 {
        match self {
            ControllerKind::Backstepping => 0,
            ControllerKind::Pid => 1,
        }
    }

    /// The kind with wire value `v` (a parameter value is an `f32`).
    pub fn from_code(v: f32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| f32::from(k.code()) == v)
    }

    /// Lower-case name, as in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Backstepping => "backstepping",
            ControllerKind::Pid => "pid",
        }
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ControllerKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                format!("unknown controller {s:?}: expected \"backstepping\" or \"pid\"")
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_codes_round_trip() {
        for k in ControllerKind::ALL {
            assert_eq!(k.name().parse::<ControllerKind>(), Ok(k));
            assert_eq!(ControllerKind::from_code(f32::from(k.code())), Some(k));
        }
        assert!("PID ".parse::<ControllerKind>().is_err());
        assert_eq!(ControllerKind::from_code(0.5), None);
        assert_eq!(ControllerKind::default(), ControllerKind::Backstepping);
    }
}
