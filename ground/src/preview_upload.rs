//! The ground's side of the trajectory preview's upload (docs/protocol.md §4.11): the chunks of
//! the reference's description, paced below the line rate, resent until the vehicle's ack holds
//! them all and carries the blob's CRC. Sans-IO, time passed in.

use core::time::Duration;

use common::preview_ref::MAX_BLOB_LEN;
use protocol::PreviewStatus;
use protocol::checksum::crc32c;
use protocol::wire::preview::{CHUNK_DATA_LEN, PreviewAck, PreviewChunk};

use crate::trajectory::Reference;

/// How an upload ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UploadState {
    /// Chunks still to confirm.
    Sending,
    /// The vehicle holds the description (its CRC is ours).
    Accepted,
    /// Given up: the reason, for the log.
    Failed(&'static str),
}

/// One upload.
#[derive(Debug, Clone)]
pub struct PreviewUploader {
    id: u8,
    blob: [u8; MAX_BLOB_LEN],
    count: u8,
    crc: u32,
    /// Chunks the vehicle has acknowledged holding.
    held: u16,
    /// Next chunk index to consider in this round.
    cursor: u8,
    /// Rounds started (each sends every chunk not yet held).
    rounds: u32,
    next_send: Duration,
    state: UploadState,
}

impl PreviewUploader {
    /// The upload of `reference`, or why it has none (not previewable).
    pub fn new(reference: &Reference, id: u8) -> Result<Self, String> {
        let d = crate::preview_ref::describe(reference)?;
        let mut blob = [0u8; MAX_BLOB_LEN];
        let len = d
            .encode(CHUNK_DATA_LEN, &mut blob)
            .map_err(|e| format!("description {e}"))?;
        Ok(PreviewUploader {
            id,
            crc: crc32c(&blob[..len]),
            blob,
            count: (len / CHUNK_DATA_LEN) as u8,
            held: 0,
            cursor: 0,
            rounds: 0,
            next_send: Duration::ZERO,
            state: UploadState::Sending,
        })
    }

    /// Where the upload stands.
    pub fn state(&self) -> UploadState {
        self.state
    }

    /// Chunks in the upload.
    pub fn chunks(&self) -> u8 {
        self.count
    }

    /// The next chunk to send at `now`: chunks not yet held, one per `pace`, a new round
    /// `retry` after the last of a round, at most `attempts` rounds (then `Failed`).
    pub fn poll(
        &mut self,
        now: Duration,
        pace: Duration,
        retry: Duration,
        attempts: u32,
    ) -> Option<PreviewChunk> {
        if self.state != UploadState::Sending || now < self.next_send {
            return None;
        }
        if self.cursor == 0 {
            if self.rounds >= attempts {
                self.state = UploadState::Failed("not acknowledged");
                return None;
            }
            self.rounds += 1;
        }
        while self.cursor < self.count && self.held & (1 << self.cursor) != 0 {
            self.cursor += 1;
        }
        if self.cursor >= self.count {
            // The round is over: wait for the acks, then send what is still missing.
            self.cursor = 0;
            self.next_send = now + retry;
            return None;
        }
        let i = self.cursor;
        self.cursor += 1;
        self.next_send = now + pace;
        let at = usize::from(i) * CHUNK_DATA_LEN;
        let mut data = [0u8; CHUNK_DATA_LEN];
        data.copy_from_slice(&self.blob[at..at + CHUNK_DATA_LEN]);
        Some(PreviewChunk {
            upload: self.id,
            index: i,
            count: self.count,
            data,
        })
    }

    /// Ends the upload unsent (`why` for the log), if it is still sending.
    pub fn give_up(&mut self, why: &'static str) {
        if self.state == UploadState::Sending {
            self.state = UploadState::Failed(why);
        }
    }

    /// The vehicle's answer to a chunk.
    pub fn on_ack(&mut self, ack: &PreviewAck) {
        if ack.upload != self.id || self.state != UploadState::Sending {
            return;
        }
        self.held |= ack.received;
        self.state = match ack.status {
            PreviewStatus::Receiving => UploadState::Sending,
            PreviewStatus::Accepted if ack.crc == self.crc => UploadState::Accepted,
            PreviewStatus::Accepted => UploadState::Failed("the vehicle's CRC differs"),
            PreviewStatus::RefusedArmed => UploadState::Failed("refused: the vehicle is armed"),
            PreviewStatus::Invalid => UploadState::Failed("refused as invalid by the vehicle"),
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(k: u64) -> Duration {
        Duration::from_millis(k)
    }

    fn ack(u: &PreviewUploader, status: PreviewStatus, received: u16, crc: u32) -> PreviewAck {
        PreviewAck {
            upload: u.id,
            status,
            received,
            crc,
        }
    }

    #[test]
    fn chunks_are_paced_resent_until_held_and_end_on_the_crc() {
        let mut u = PreviewUploader::new(&Reference::paper15(), 3).expect("previewable");
        // paper-15: 172 bytes, 11 chunks.
        assert_eq!(u.chunks(), 11);
        let mut sent = Vec::new();
        for k in 0..400u64 {
            if let Some(c) = u.poll(ms(k), ms(20), ms(100), 30) {
                sent.push((k, c.index));
            }
        }
        // One per 20 ms, then 100 ms after the round's end (no ack yet) all again.
        let first: Vec<u64> = sent.iter().take(11).map(|s| s.0).collect();
        assert_eq!(first, (0..11).map(|i| i * 20).collect::<Vec<_>>());
        assert_eq!(sent[11], (320, 0));
        // The vehicle holds all but 4 and 7: only those go in the next round.
        let mut u = PreviewUploader::new(&Reference::paper15(), 3).expect("previewable");
        for k in 0..=220u64 {
            u.poll(ms(k), ms(20), ms(100), 30);
        }
        u.on_ack(&ack(
            &u,
            PreviewStatus::Receiving,
            0x07FF & !(1 << 4 | 1 << 7),
            0,
        ));
        let again: Vec<u8> = (221..700u64)
            .filter_map(|k| u.poll(ms(k), ms(20), ms(100), 30))
            .map(|c| c.index)
            .take(2)
            .collect();
        assert_eq!(again, [4, 7]);
        u.on_ack(&ack(&u, PreviewStatus::Accepted, 0x07FF, 1));
        assert_eq!(u.state(), UploadState::Failed("the vehicle's CRC differs"));
        let mut u = PreviewUploader::new(&Reference::paper15(), 3).expect("previewable");
        let crc = u.crc;
        u.on_ack(&ack(&u, PreviewStatus::Accepted, 0x07FF, crc));
        assert_eq!(u.state(), UploadState::Accepted);
        assert_eq!(u.poll(Duration::from_secs(9), ms(1), ms(1), 30), None);
    }

    #[test]
    fn an_unanswered_upload_gives_up_after_its_rounds() {
        let mut u = PreviewUploader::new(&Reference::hover(0.5), 1).expect("previewable");
        let n = (0..10_000u64)
            .filter(|&k| u.poll(ms(k), ms(1), ms(10), 3).is_some())
            .count();
        assert_eq!(n, 3 * usize::from(u.chunks()));
        assert_eq!(u.state(), UploadState::Failed("not acknowledged"));
    }
}
