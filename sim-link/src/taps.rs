//! Decoding taps on what the radio delivered: the simulator's own view of the link, independent
//! of the daemons. Both runners feed every delivered byte of each direction through one, so the
//! sample columns that come from the link (the setpoint the vehicle flies, β3 from telemetry) and
//! the receive-side decode counts are built by the same code in `fly` and `demo`.

use protocol::auth::{AuthDecoder, Direction, Key, LinkDecoder};
use protocol::{Decoder, LinkStats, Message, Setpoint, Telemetry};

/// A decoder on one direction's delivered bytes, keeping the newest setpoint and telemetry.
#[derive(Debug)]
pub struct Tap {
    decoder: LinkDecoder,
    setpoint: Option<Setpoint>,
    telemetry: Option<Telemetry>,
}

impl Default for Tap {
    fn default() -> Self {
        Self::new()
    }
}

impl Tap {
    /// A tap that has seen nothing.
    pub fn new() -> Self {
        Self::with_decoder(LinkDecoder::Plain(Decoder::new()))
    }

    /// A tap on a keyed link: it verifies the tags of the frames travelling `dir` with `key`, as
    /// the receiving daemon does (the simulator is given the run's key, like a lab's own monitor).
    pub fn keyed(key: &Key, dir: Direction) -> Self {
        Self::with_decoder(LinkDecoder::Auth(AuthDecoder::new(key, dir, None)))
    }

    fn with_decoder(decoder: LinkDecoder) -> Self {
        Self {
            decoder,
            setpoint: None,
            telemetry: None,
        }
    }

    /// Decodes `bytes`; returns the newest telemetry frame among them, if any.
    pub fn feed(&mut self, bytes: &[u8]) -> Option<Telemetry> {
        let mut newest = None;
        let setpoint = &mut self.setpoint;
        self.decoder.feed(bytes, |f| match f.message {
            Message::Setpoint(s) => *setpoint = Some(s),
            Message::Telemetry(t) => newest = Some(t),
            _ => {}
        });
        if newest.is_some() {
            self.telemetry = newest;
        }
        newest
    }

    /// The newest setpoint seen.
    pub fn setpoint(&self) -> Option<Setpoint> {
        self.setpoint
    }

    /// The newest telemetry seen.
    pub fn telemetry(&self) -> Option<&Telemetry> {
        self.telemetry.as_ref()
    }

    /// β3θ, β3φ from the newest telemetry (0 before any) [rad/s²].
    pub fn beta3(&self) -> [f32; 2] {
        self.telemetry.map(|t| t.beta3).unwrap_or_default()
    }

    /// Bytes the tap holds of a frame not yet complete (0: the receiver is between frames).
    pub fn buffered(&self) -> usize {
        self.decoder.buffered()
    }

    /// What the tap's decoder counted.
    pub fn stats(&self) -> &LinkStats {
        self.decoder.stats()
    }
}
