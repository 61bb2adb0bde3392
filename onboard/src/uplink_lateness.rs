//! How late the ground's frames arrive, measured on the vehicle from the ground's heartbeat clock
//! (docs/latency.md, "The vehicle's view: late frames"). Sans-IO: the arrival time is passed in.
//!
//! The setpoint carries no timestamp, but the ground's Heartbeat (every 500 ms) carries its
//! `uptime_ms`, and it travels in the same FIFO as the setpoints: a heartbeat's lateness is the
//! queue's at that moment. For each one the offset `o = rx − uptime` (vehicle clock minus ground
//! clock) is the clocks' unknown difference plus the frame's delay. The smallest offset seen is
//! the freshest path (the baseline); `lateness = o − baseline` is how much later than that this
//! frame came. The baseline may rise by [`DRIFT_PPM`] of the elapsed time, so the two clocks'
//! drift is absorbed while a growing queue (tens of percent) is not.
//!
//! Discontinuities: a ground uptime that goes back (the ground restarted) starts over, not late;
//! the 32-bit uptime wraps (49.7 days) and is unwrapped; a vehicle clock that goes back keeps the
//! lateness as it was (a clock fault never makes the link look fresher); a lost heartbeat just
//! widens the drift allowance of the next; after [`PEER_LOST`] without any frame an on-time link
//! starts over as a new link (a queue that does not grow drains; one that grows is seen again).

use core::time::Duration;

/// How fast the baseline may rise, as a fraction of the elapsed vehicle time \[ppm = µs/s\].
/// Crystal oscillators (the ground PC's and the vehicle SBC's) are specified to ±20–100 ppm over
/// temperature; 200 ppm covers two of the worst against each other. A queue that grows is far
/// faster: a link 10 % over its line rate grows its delay by 100 000 ppm, the 4800-baud radio of
/// docs/latency.md by 700 000 ppm. A slower clock needs no allowance (the minimum follows it down).
pub const DRIFT_PPM: f64 = 200.0;

/// No frame of any kind for this long is a lost peer (docs/protocol.md §7: three heartbeats),
/// and the next heartbeat starts a new baseline unless the link is late. A ground that ran briefly
/// (one heartbeat, uptime 0) and a new one started later share uptimes that do not go back; the
/// silence between them tells them apart. Why a new baseline is safe: a backlog that the radio
/// delivers after the silence either drains (the line carries more than the traffic) or grows
/// (it carries less) and is seen again. The exception is a full radio buffer, which holds a static
/// queue by dropping the excess: hence not while late.
pub const PEER_LOST: Duration = Duration::from_millis(1500);

/// Late → on time once the lateness is below this fraction of the limit: a queue sitting at the
/// limit does not toggle the link on every heartbeat, and half the default limit (0.15 s) is well
/// within what the ground's delay compensation aims through (0.25 s).
pub const RECOVER_FRACTION: f64 = 0.5;

/// A change of the late verdict, reported by [`UplinkLateness::on_heartbeat`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LateChange {
    /// The lateness went above the limit \[s\].
    Late { lateness_s: f64 },
    /// It fell below [`RECOVER_FRACTION`] of it, or the ground restarted \[s\].
    OnTime { lateness_s: f64 },
}

/// The state since the first heartbeat of the current ground.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Track {
    /// Vehicle time of the newest heartbeat.
    last_rx: Duration,
    /// Its `uptime_ms` as sent.
    last_uptime: u32,
    /// The ground's clock, unwrapped, since the first heartbeat \[ms\].
    ground_ms: u64,
    /// Vehicle time of the first heartbeat \[s\] (the origin of the offsets, so they stay small).
    origin_s: f64,
    /// Smallest offset seen, risen by the drift allowance \[s\].
    baseline_s: f64,
    /// Lateness of the newest heartbeat \[s\].
    lateness_s: f64,
}

/// The uplink's lateness and the late verdict with hysteresis.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UplinkLateness {
    track: Option<Track>,
    late: bool,
    /// Arrival of the heartbeat that began the current late episode.
    late_at: Option<Duration>,
    /// Largest lateness seen \[s\].
    max_s: f64,
    /// Ground restarts seen (uptime going back).
    restarts: u64,
    /// New links started after a silence of [`PEER_LOST`].
    new_links: u64,
    /// Arrival of the newest frame of any kind.
    last_frame: Option<Duration>,
    /// A gap of [`PEER_LOST`] between two frames since the last heartbeat.
    silence: bool,
}

impl UplinkLateness {
    /// A valid frame other than a ground heartbeat arrived at `rx` (only its arrival matters:
    /// the silence of [`PEER_LOST`]).
    pub fn on_frame(&mut self, rx: Duration) {
        if let Some(f) = self.last_frame {
            self.silence |= rx.saturating_sub(f) >= PEER_LOST;
        }
        self.last_frame = Some(self.last_frame.map_or(rx, |f| f.max(rx)));
    }

    /// A ground heartbeat with `uptime_ms` arrived at `rx` (vehicle clock); `limit_s` is
    /// `failsafe.setpoint_late_s` \[s\]. Returns the change of the verdict, if any.
    pub fn on_heartbeat(
        &mut self,
        uptime_ms: u32,
        rx: Duration,
        limit_s: f64,
    ) -> Option<LateChange> {
        self.on_frame(rx);
        let silent = core::mem::take(&mut self.silence);
        let lateness = if silent && !self.late && self.track.is_some() {
            self.new_links += 1;
            self.start(uptime_ms, rx);
            0.0
        } else {
            self.measure(uptime_ms, rx)
        };
        self.max_s = self.max_s.max(lateness);
        if !self.late && lateness > limit_s {
            self.late = true;
            self.late_at = Some(rx);
            Some(LateChange::Late {
                lateness_s: lateness,
            })
        } else if self.late && lateness < limit_s * RECOVER_FRACTION {
            self.late = false;
            self.late_at = None;
            Some(LateChange::OnTime {
                lateness_s: lateness,
            })
        } else {
            None
        }
    }

    /// The lateness of this heartbeat \[s\], updating the track.
    fn measure(&mut self, uptime_ms: u32, rx: Duration) -> f64 {
        let Some(t) = self.track.as_mut() else {
            self.start(uptime_ms, rx);
            return 0.0;
        };
        // Forward within half the 32-bit range is the clock running (across a wrap, too);
        // anything else is a ground clock that went back: a new ground.
        let step = uptime_ms.wrapping_sub(t.last_uptime);
        if step > u32::MAX / 2 {
            self.restarts += 1;
            self.start(uptime_ms, rx);
            return 0.0;
        }
        t.ground_ms += u64::from(step);
        t.last_uptime = uptime_ms;
        let offset = rx.as_secs_f64() - t.origin_s - t.ground_ms as f64 / 1000.0;
        if rx < t.last_rx {
            // The vehicle clock went back: re-anchor so the lateness is what it was.
            t.baseline_s = offset - t.lateness_s;
        } else {
            let dt = (rx - t.last_rx).as_secs_f64();
            t.baseline_s = offset.min(t.baseline_s + DRIFT_PPM * 1e-6 * dt);
            t.lateness_s = offset - t.baseline_s;
        }
        t.last_rx = rx;
        t.lateness_s
    }

    /// The first heartbeat of a ground: its offset is the baseline, lateness 0 (so a verdict of
    /// late from the previous ground ends on this heartbeat).
    fn start(&mut self, uptime_ms: u32, rx: Duration) {
        self.track = Some(Track {
            last_rx: rx,
            last_uptime: uptime_ms,
            ground_ms: 0,
            origin_s: rx.as_secs_f64(),
            baseline_s: 0.0,
            lateness_s: 0.0,
        });
    }

    /// True while the frames count as late (from a heartbeat above the limit until one below
    /// [`RECOVER_FRACTION`] of it).
    pub fn is_late(&self) -> bool {
        self.late
    }

    /// When (vehicle clock) the current late episode began; `None` while on time.
    pub fn late_since(&self) -> Option<Duration> {
        self.late_at
    }

    /// Lateness of the newest heartbeat \[s\]; `None` before the first.
    pub fn lateness_s(&self) -> Option<f64> {
        self.track.map(|t| t.lateness_s)
    }

    /// Largest lateness seen since start \[s\].
    pub fn max_lateness_s(&self) -> f64 {
        self.max_s
    }

    /// Ground restarts seen (its uptime went back).
    pub fn ground_restarts(&self) -> u64 {
        self.restarts
    }

    /// New baselines after a silence of [`PEER_LOST`] on an on-time link.
    pub fn new_links(&self) -> u64 {
        self.new_links
    }
}

#[cfg(test)]
mod tests;
