//! The NatNet command channel (Motive's UDP port 1510): the requests a client sends and the replies it
//! reads. Sans-IO: bytes in, bytes out.
//!
//! ```text
//! every message: u16 message id, u16 payload length [bytes], payload
//! NAT_CONNECT (0)          "Ping\0"; Motive answers NAT_SERVERINFO to the sender's address
//! NAT_SERVERINFO (1)       char[256] application name, u8[4] application version, u8[4] NatNet
//!                          bitstream version, (3.0+) u64 host clock frequency [ticks/s], u16 data
//!                          port, u8 multicast, u8[4] multicast group
//! NAT_REQUEST_MODELDEF (4) empty; answered by NAT_MODELDEF (5)
//! NAT_MODELDEF (5)         i32 datasets, per dataset: i32 type, [i32 bytes (4.1+)], description
//!   type 0 marker set:     name, i32 markers, markers × name
//!   type 1 rigid body:     name, i32 id, i32 parent id, 3 f32 offset, (4.2+) 4 f32 quaternion,
//!                          i32 markers, markers × 3 f32, markers × i32 label, (4.0+) markers × name
//!   type 2 skeleton:       name, i32 id, i32 bodies, bodies × rigid-body description
//! NAT_KEEPALIVE (10)       empty; a unicast client sends it so Motive keeps streaming to it
//! ```
//!
//! In unicast Motive sends the frames to the address the client connected from (its command
//! socket), only while that client keeps the connection alive.

use std::net::Ipv4Addr;

use super::frame::{NatNetError, Reader};
use super::version::NatNetVersion;

/// `NAT_CONNECT`.
pub const NAT_CONNECT: u16 = 0;
/// `NAT_SERVERINFO`.
pub const NAT_SERVERINFO: u16 = 1;
/// `NAT_REQUEST` (a command string).
pub const NAT_REQUEST: u16 = 2;
/// `NAT_RESPONSE`.
pub const NAT_RESPONSE: u16 = 3;
/// `NAT_REQUEST_MODELDEF`.
pub const NAT_REQUEST_MODELDEF: u16 = 4;
/// `NAT_MODELDEF`.
pub const NAT_MODELDEF: u16 = 5;
/// `NAT_MESSAGESTRING`.
pub const NAT_MESSAGESTRING: u16 = 8;
/// `NAT_DISCONNECT`.
pub const NAT_DISCONNECT: u16 = 9;
/// `NAT_KEEPALIVE`.
pub const NAT_KEEPALIVE: u16 = 10;
/// `NAT_UNRECOGNIZED_REQUEST`.
pub const NAT_UNRECOGNIZED_REQUEST: u16 = 100;
/// Motive's default command port.
pub const COMMAND_PORT: u16 = 1510;
/// Motive's default data port.
pub const DATA_PORT: u16 = 1511;
/// Bytes of the fixed name field in `NAT_SERVERINFO`.
pub const NAME_LEN: usize = 256;

/// A request with a payload.
fn message(id: u16, payload: &[u8]) -> Vec<u8> {
    let mut m = Vec::with_capacity(4 + payload.len());
    m.extend_from_slice(&id.to_le_bytes());
    m.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    m.extend_from_slice(payload);
    m
}

/// `NAT_CONNECT` as the NatNet SDK's simplest clients send it.
pub fn connect() -> Vec<u8> {
    message(NAT_CONNECT, b"Ping\0")
}

/// `NAT_KEEPALIVE`.
pub fn keep_alive() -> Vec<u8> {
    message(NAT_KEEPALIVE, &[])
}

/// `NAT_REQUEST_MODELDEF`.
pub fn request_modeldef() -> Vec<u8> {
    message(NAT_REQUEST_MODELDEF, &[])
}

/// The message id and payload of a command-channel datagram (the payload cut to the header's length).
pub fn split(datagram: &[u8]) -> Option<(u16, &[u8])> {
    let id = u16::from_le_bytes([*datagram.first()?, *datagram.get(1)?]);
    let len = usize::from(u16::from_le_bytes([*datagram.get(2)?, *datagram.get(3)?]));
    Some((id, datagram.get(4..4 + len)?))
}

/// What `NAT_SERVERINFO` says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerInfo {
    /// The streaming application ("Motive").
    pub app_name: String,
    /// Its version (major, minor, build, revision).
    pub app_version: [u8; 4],
    /// The bitstream version the frames use.
    pub natnet_version: NatNetVersion,
    /// The host's high-resolution clock [ticks/s] (NatNet 3.0+; `None` in older replies).
    pub clock_hz: Option<u64>,
    /// The data port Motive streams to (3.0+).
    pub data_port: Option<u16>,
    /// The multicast group when Motive streams multicast, `None` for unicast or an older reply.
    pub multicast: Option<Ipv4Addr>,
}

/// Decodes a `NAT_SERVERINFO` payload (after the 4-byte header).
pub fn parse_server_info(payload: &[u8]) -> Result<ServerInfo, NatNetError> {
    let mut r = Reader { b: payload, at: 0 };
    let name = r.take(NAME_LEN)?;
    let app_name = String::from_utf8_lossy(name.split(|&c| c == 0).next().unwrap_or(&[])).into();
    let mut app_version = [0u8; 4];
    app_version.copy_from_slice(r.take(4)?);
    let nn = r.take(4)?;
    let natnet_version = NatNetVersion::from_bytes([nn[0], nn[1], nn[2], nn[3]]);
    let (mut clock_hz, mut data_port, mut multicast) = (None, None, None);
    if r.remaining() >= 8 + 2 + 1 + 4 {
        clock_hz = Some(r.u64()?).filter(|&f| f > 0);
        data_port = Some(r.u16()?);
        let is_mc = r.take(1)?[0] != 0;
        let g = r.take(4)?;
        multicast = is_mc.then(|| Ipv4Addr::new(g[0], g[1], g[2], g[3]));
    }
    Ok(ServerInfo {
        app_name,
        app_version,
        natnet_version,
        clock_hz,
        data_port,
        multicast,
    })
}

/// A rigid body Motive describes: its name and streaming id.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BodyDescription {
    /// The name in Motive's asset list.
    pub name: String,
    /// Streaming id (the id in the frames).
    pub id: i32,
}

fn rigid_body_description(
    r: &mut Reader<'_>,
    v: NatNetVersion,
) -> Result<BodyDescription, NatNetError> {
    let name = String::from_utf8_lossy(r.cstr()?).into_owned();
    let id = r.i32()?;
    r.take(4 + 12)?; // parent id, offset
    if v.has_description_quaternion() {
        r.take(16)?;
    }
    let markers = r.count()?;
    r.take(markers * 16)?; // positions, labels
    if v.has_marker_names() {
        for _ in 0..markers {
            r.cstr()?;
        }
    }
    Ok(BodyDescription { name, id })
}

/// The rigid bodies of a `NAT_MODELDEF` payload.
///
/// In 4.1+ every dataset carries its byte count, so unknown ones are skipped. Before 4.1 only marker
/// sets, rigid bodies and skeletons are walked; the first other dataset (force plates, devices,
/// cameras, which Motive lists after the rigid bodies) ends the walk with what was found.
pub fn parse_modeldef(
    payload: &[u8],
    v: NatNetVersion,
) -> Result<Vec<BodyDescription>, NatNetError> {
    let mut r = Reader { b: payload, at: 0 };
    let n = r.count()?;
    let mut bodies = Vec::new();
    for _ in 0..n {
        let kind = r.i32()?;
        let size = if v.has_section_sizes() {
            Some(r.count()?)
        } else {
            None
        };
        let start = r.at;
        match kind {
            0 => {
                r.cstr()?;
                let m = r.count()?;
                for _ in 0..m {
                    r.cstr()?;
                }
            }
            1 => bodies.push(rigid_body_description(&mut r, v)?),
            2 => {
                r.cstr()?;
                r.i32()?;
                let b = r.count()?;
                for _ in 0..b {
                    rigid_body_description(&mut r, v)?;
                }
            }
            _ => match size {
                Some(s) => {
                    r.take(s)?;
                }
                None => break,
            },
        }
        if let Some(s) = size {
            // Trust the count over the walk (newer fields appended to a description).
            r.at = start + s;
            if r.at > r.b.len() {
                return Err(NatNetError::Truncated(r.b.len()));
            }
        }
    }
    Ok(bodies)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn server_info_payload(version: [u8; 4], tail: bool) -> Vec<u8> {
        let mut p = vec![0u8; NAME_LEN];
        p[..6].copy_from_slice(b"Motive");
        p.extend_from_slice(&[2, 1, 0, 0]);
        p.extend_from_slice(&version);
        if tail {
            p.extend_from_slice(&10_000_000u64.to_le_bytes());
            p.extend_from_slice(&1511u16.to_le_bytes());
            p.push(1);
            p.extend_from_slice(&[239, 255, 42, 99]);
        }
        p
    }

    #[test]
    fn server_info_with_and_without_the_3_0_tail() {
        let s = parse_server_info(&server_info_payload([3, 1, 0, 0], true)).expect("parses");
        assert_eq!(s.app_name, "Motive");
        assert_eq!(s.app_version, [2, 1, 0, 0]);
        assert_eq!(s.natnet_version, NatNetVersion::new(3, 1));
        assert_eq!(s.clock_hz, Some(10_000_000));
        assert_eq!(s.data_port, Some(1511));
        assert_eq!(s.multicast, Some(Ipv4Addr::new(239, 255, 42, 99)));
        let old = parse_server_info(&server_info_payload([4, 0, 0, 0], false)).expect("parses");
        assert_eq!(old.natnet_version, NatNetVersion::V40);
        assert_eq!((old.clock_hz, old.multicast), (None, None));
        assert!(parse_server_info(&[0; 100]).is_err());
    }

    #[test]
    fn requests_have_honest_headers() {
        assert_eq!(connect(), b"\x00\x00\x05\x00Ping\0");
        assert_eq!(keep_alive(), [10, 0, 0, 0]);
        assert_eq!(request_modeldef(), [4, 0, 0, 0]);
        assert_eq!(split(&[5, 0, 2, 0, 9, 9, 7]), Some((5, &[9u8, 9][..])));
        assert_eq!(split(&[5, 0, 9, 0, 1]), None);
    }
}
