//! What the lockstep fault tests measure over a window of mission time of a recorded flight
//! (shared by `failsafe.rs`, `sensor_faults.rs`, `latency.rs` and `late_frames.rs`).
#![allow(dead_code)]

use std::time::Duration;

use ground::station::StationEvent;
use ground::vehicle_link::LinkState;
use sim_link::lockstep::FlightResult;
use sim_link::metrics::Sample;

/// When the ground first heard the vehicle (its link went connected): it starts sending
/// setpoints then, so an uplink queue starts there.
pub fn heard_at(r: &FlightResult) -> Duration {
    r.events
        .iter()
        .find_map(|e| match e.event {
            StationEvent::Link {
                to: LinkState::Connected,
                at,
                ..
            } => Some(at),
            _ => None,
        })
        .expect("the vehicle was heard")
}

/// Distance from the reference [m].
pub fn err(s: &Sample) -> f64 {
    (0..3)
        .map(|i| (s.pos_d[i] - s.pos[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Mean and worst distance from the reference over mission time [t0, t1) [m].
pub fn tracking(r: &FlightResult, t0: f64, t1: f64) -> (f64, f64) {
    let e: Vec<f64> = r
        .samples
        .iter()
        .filter(|s| (t0..t1).contains(&s.t))
        .map(err)
        .collect();
    assert!(!e.is_empty(), "no samples in [{t0}, {t1})");
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    (mean, e.iter().copied().fold(0.0, f64::max))
}

/// Largest |θ|, |φ| over mission time [t0, t1) [rad].
pub fn max_tilt(r: &FlightResult, t0: f64, t1: f64) -> f64 {
    r.samples
        .iter()
        .filter(|s| (t0..t1).contains(&s.t))
        .map(|s| s.theta.abs().max(s.phi.abs()))
        .fold(0.0, f64::max)
}
