//! What the ground knows of its link to the vehicle, from what the vehicle sends back (sans-IO, time
//! passed in).
//!
//! Telemetry (10 Hz by default) is the ground's only view of the vehicle's state, heartbeats (2 Hz)
//! only say that it is alive. So:
//! - **connected**: telemetry no older than `telemetry_timeout`;
//! - **degraded**: telemetry older than that, but a frame (telemetry or heartbeat) within `lost_after`;
//! - **lost**: nothing from the vehicle for `lost_after`;
//! - **unknown**: nothing ever heard (a ground started before its vehicle, or with the radio unplugged).
//!
//! "Flying blind" is flying without fresh telemetry, whatever the heartbeats say: [`VehicleLink::blind_for`]
//! is how long, and the station aborts to land after its configured limit.

use core::time::Duration;

use serde::Serialize;

/// The link's state as the ground sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LinkState {
    /// Nothing received from the vehicle yet.
    #[default]
    Unknown,
    /// Fresh telemetry.
    Connected,
    /// Telemetry stale, the vehicle still heard from.
    Degraded,
    /// Nothing from the vehicle for `lost_after`.
    Lost,
}

impl LinkState {
    /// Lower-case name for logs.
    pub fn name(self) -> &'static str {
        match self {
            LinkState::Unknown => "unknown",
            LinkState::Connected => "connected",
            LinkState::Degraded => "degraded",
            LinkState::Lost => "lost",
        }
    }
}

/// Counters of the link state for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LinkStateStats {
    /// State changes seen [count].
    pub changes: u64,
    /// Entries into `degraded` [count].
    pub degraded: u64,
    /// Entries into `lost` [count].
    pub lost: u64,
    /// Longest time without fresh telemetry while the ground was flying [ms].
    pub longest_blind_ms: u64,
}

/// The tracker.
#[derive(Debug, Clone)]
pub struct VehicleLink {
    telemetry_timeout: Duration,
    lost_after: Duration,
    last_telemetry: Option<Duration>,
    last_heard: Option<Duration>,
    state: LinkState,
    stats: LinkStateStats,
}

impl VehicleLink {
    /// A tracker with telemetry counting as fresh for `telemetry_timeout` [s] and the link as lost after
    /// `lost_after` [s] of silence (`lost_after` ≥ `telemetry_timeout`, checked by the config).
    pub fn new(telemetry_timeout: Duration, lost_after: Duration) -> Self {
        Self {
            telemetry_timeout,
            lost_after: lost_after.max(telemetry_timeout),
            last_telemetry: None,
            last_heard: None,
            state: LinkState::Unknown,
            stats: LinkStateStats::default(),
        }
    }

    /// A telemetry frame arrived at `now`.
    pub fn on_telemetry(&mut self, now: Duration) {
        self.last_telemetry = Some(now);
        self.last_heard = Some(now);
    }

    /// Any other authentic frame from the vehicle (heartbeat, ack, link status) arrived at `now`.
    pub fn on_frame(&mut self, now: Duration) {
        self.last_heard = Some(now);
    }

    /// The state at `now`, and the previous one if it changed since the last call.
    pub fn update(&mut self, now: Duration) -> Option<(LinkState, LinkState)> {
        let fresh = |t: Option<Duration>, limit: Duration| {
            t.is_some_and(|t| now.saturating_sub(t) <= limit)
        };
        let state = if self.last_heard.is_none() {
            LinkState::Unknown
        } else if fresh(self.last_telemetry, self.telemetry_timeout) {
            LinkState::Connected
        } else if fresh(self.last_heard, self.lost_after) {
            LinkState::Degraded
        } else {
            LinkState::Lost
        };
        if state == self.state {
            return None;
        }
        let was = self.state;
        self.state = state;
        self.stats.changes += 1;
        match state {
            LinkState::Degraded => self.stats.degraded += 1,
            LinkState::Lost => self.stats.lost += 1,
            _ => {}
        }
        Some((was, state))
    }

    /// The state as of the last [`Self::update`].
    pub fn state(&self) -> LinkState {
        self.state
    }

    /// When the latest telemetry arrived.
    pub fn last_telemetry(&self) -> Option<Duration> {
        self.last_telemetry
    }

    /// How long the ground has been without fresh telemetry at `now`, counted from `since` (the start
    /// of flight) when telemetry is older than that or never came [s].
    pub fn blind_for(&self, now: Duration, since: Duration) -> Duration {
        let from = self.last_telemetry.map_or(since, |t| t.max(since));
        now.saturating_sub(from)
    }

    /// Notes a blind stretch of `blind` while flying, for the summary's longest one.
    pub fn note_blind(&mut self, blind: Duration) {
        let ms = blind.as_millis() as u64;
        self.stats.longest_blind_ms = self.stats.longest_blind_ms.max(ms);
    }

    /// Counters.
    pub fn stats(&self) -> LinkStateStats {
        self.stats
    }
}

/// The vehicle's fault counters for the log lines (progress, exit, and each change).
pub fn health_text(h: Option<&protocol::VehicleHealth>) -> String {
    match h {
        None => "none yet".into(),
        Some(h) => format!(
            "imu spikes {} stale {} frozen {} gaps {} estimator refused {} | missed deadlines {} | \
             failsafe transitions {} auto-disarms {} self-lands {}{}",
            h.imu_spikes,
            h.imu_stale,
            h.imu_freezes,
            h.imu_gaps,
            h.estimator_refused,
            h.missed_deadlines,
            h.failsafe_transitions,
            h.auto_disarms,
            h.self_lands,
            match h.last_self_land {
                Some(protocol::SelfLandCause::Battery) => " (last: battery)",
                Some(protocol::SelfLandCause::LoopDeadlines) => " (last: loop deadlines)",
                None => "",
            }
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn states_follow_telemetry_and_heartbeats() {
        let mut l = VehicleLink::new(ms(500), ms(2000));
        assert_eq!(l.update(ms(0)), None);
        assert_eq!(l.state(), LinkState::Unknown);
        l.on_telemetry(ms(100));
        assert_eq!(
            l.update(ms(100)),
            Some((LinkState::Unknown, LinkState::Connected))
        );
        // 500 ms after the last telemetry still connected, 501 ms degraded.
        assert_eq!(l.update(ms(600)), None);
        assert_eq!(
            l.update(ms(601)),
            Some((LinkState::Connected, LinkState::Degraded))
        );
        // Heartbeats keep it degraded, not lost.
        l.on_frame(ms(1500));
        assert_eq!(l.update(ms(3500)), None);
        assert_eq!(
            l.update(ms(3501)),
            Some((LinkState::Degraded, LinkState::Lost))
        );
        l.on_telemetry(ms(4000));
        assert_eq!(
            l.update(ms(4000)),
            Some((LinkState::Lost, LinkState::Connected))
        );
        let s = l.stats();
        assert_eq!((s.changes, s.degraded, s.lost), (4, 1, 1));
    }

    #[test]
    fn blind_time_counts_from_the_later_of_telemetry_and_takeoff() {
        let mut l = VehicleLink::new(ms(500), ms(2000));
        assert_eq!(l.blind_for(ms(3000), ms(1000)), ms(2000));
        l.on_telemetry(ms(2500));
        assert_eq!(l.blind_for(ms(3000), ms(1000)), ms(500));
        assert_eq!(l.blind_for(ms(3000), ms(2800)), ms(200));
    }
}
