//! A MAVLink bridge on the ground daemon, so that QGroundControl, MAVProxy or any MAVLink GCS sees
//! the vehicle and can arm, land and kill it (docs/mavlink.md has the mapping and a walk-through).
//!
//! | file | job | I/O |
//! | --- | --- | --- |
//! | [`view`] | `StationView`: the snapshot of the station the bridge reads each pass | none |
//! | [`mapping`] | the pure conversions: HEARTBEAT mode/state, body rates, quaternions, link quality | none |
//! | [`commands`] | COMMAND_LONG → a decision (a station request, an immediate or a deferred ack) | none |
//! | [`params`] | the ground's gains as a read-only MAVLink parameter table | none |
//! | [`bridge`] | `Bridge`: state in → messages out, messages in → station requests, `now` passed in | none |
//! | [`codec`] | MAVLink 2 frames ↔ bytes of one datagram (rust-mavlink) | none |
//! | [`udp`] | `MavlinkUdp`: the socket, and the few lines that drive `Bridge` against a `Station` | UDP |
//!
//! The bridge never commands the vehicle itself: every GCS command becomes one of the requests the
//! ground already answers to its own operator (`Station::request_start`, `request_land`,
//! `request_disarm`, `request_kill`), so it travels the same acknowledged command path over the radio,
//! and the GCS's COMMAND_ACK reports what the vehicle acknowledged.

pub mod bridge;
pub mod codec;
pub mod commands;
pub mod mapping;
pub mod params;
pub mod udp;
pub mod view;

#[cfg(test)]
mod tests;

use std::net::{SocketAddr, ToSocketAddrs};

use serde::Deserialize;

pub use bridge::{Bridge, BridgeConfig};
pub use udp::MavlinkUdp;
pub use view::StationView;

/// Who starts the mission when the bridge is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ArmAuthority {
    /// The ground waits (pose in, setpoints for t = 0 streaming, motors off) until a GCS arms; the
    /// arm is the start of the mission. What a PX4 or ArduPilot user expects.
    #[default]
    Gcs,
    /// The ground arms by itself as soon as pose arrives (`mission.auto_start`), as without the
    /// bridge; the GCS watches and may land, disarm on the floor or kill.
    Auto,
}

/// `[mavlink]` in the ground's configuration (off unless `url` is set, or `--mavlink URL`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MavlinkConfig {
    /// `udp:HOST:PORT` / `udpout:HOST:PORT` (send to a GCS listening there, e.g. QGroundControl on
    /// 127.0.0.1:14550) or `udpin:ADDR:PORT` (listen; answer whoever spoke last). Unset: no bridge.
    pub url: Option<String>,
    /// Who arms: `"gcs"` (default) or `"auto"`.
    pub arm: ArmAuthority,
    /// MAVLink system id of the vehicle as the GCS sees it (1..=254).
    pub system_id: u8,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        Self {
            url: None,
            arm: ArmAuthority::Gcs,
            system_id: 1,
        }
    }
}

/// Where the bridge's datagrams go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    /// Send to this address from an ephemeral local port; replies come back to that port.
    SendTo(SocketAddr),
    /// Bind this address; answer the last address a datagram came from.
    Listen(SocketAddr),
}

impl Endpoint {
    /// Parses `udp:HOST:PORT`, `udpout:HOST:PORT` or `udpin:HOST:PORT`.
    pub fn parse(url: &str) -> Result<Self, String> {
        let (scheme, addr) = url.split_once(':').ok_or_else(|| {
            format!(
                "mavlink url {url:?}: expected udp:HOST:PORT, udpout:HOST:PORT or udpin:HOST:PORT"
            )
        })?;
        let resolve = |a: &str| -> Result<SocketAddr, String> {
            a.to_socket_addrs()
                .map_err(|e| format!("mavlink url {url:?}: {a:?} is not HOST:PORT ({e})"))?
                .next()
                .ok_or_else(|| format!("mavlink url {url:?}: {a:?} resolves to no address"))
        };
        match scheme {
            "udp" | "udpout" => Ok(Endpoint::SendTo(resolve(addr)?)),
            "udpin" => Ok(Endpoint::Listen(resolve(addr)?)),
            other => Err(format!(
                "mavlink url {url:?}: unknown scheme {other:?} (udp, udpout or udpin; serial and TCP \
                 are MAVProxy's job: point it at the ground with udpin/udpout)"
            )),
        }
    }
}

impl MavlinkConfig {
    /// Whether the bridge runs.
    pub fn enabled(&self) -> bool {
        self.url.is_some()
    }

    /// Whether the station must wait for a GCS to arm (bridge on and `arm = "gcs"`).
    pub fn gcs_arms(&self) -> bool {
        self.enabled() && self.arm == ArmAuthority::Gcs
    }

    /// Checks the url and the system id.
    pub fn validate(&self) -> Result<(), String> {
        if let Some(u) = &self.url {
            Endpoint::parse(u)?;
        }
        if !(1..=254).contains(&self.system_id) {
            return Err(format!(
                "mavlink.system_id = {} is outside 1..=254 (0 is broadcast, 255 is the GCS's)",
                self.system_id
            ));
        }
        Ok(())
    }
}
