//! MAVLink frames ↔ bytes, with rust-mavlink's own encoder and parser: MAVLink 2 out; MAVLink 1 or 2
//! in (MAVProxy and older GCSs may speak either), several frames per datagram, garbage skipped.

use mavlink::dialects::common::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkReader};

/// Every well-formed frame in one datagram, in order. Bytes that are not a frame with a valid CRC
/// (line noise, an unknown message id, a truncated tail) are skipped by the parser.
pub fn decode_datagram(datagram: &[u8]) -> Vec<(MavHeader, MavMessage)> {
    let mut reader = MavlinkReader::new(datagram);
    let mut out = Vec::new();
    // Every read consumes at least one frame's worth of bytes and the reader reports an I/O error
    // (end of input) at the end of the datagram; the bound is a second guarantee against a loop.
    for _ in 0..=datagram.len() {
        match reader.read_any_message::<MavMessage>() {
            Ok(frame) => out.push(frame),
            // A frame with a valid CRC whose payload does not parse (an enum value this dialect
            // does not know): skip it, keep reading.
            Err(MessageReadError::Parse(_)) => continue,
            Err(_) => break,
        }
    }
    out
}

/// Appends one MAVLink 2 frame to `out`.
pub fn encode(header: MavHeader, msg: &MavMessage, out: &mut Vec<u8>) {
    // Writing into a Vec cannot fail.
    let _ = mavlink::write_v2_msg(out, header, msg);
}
