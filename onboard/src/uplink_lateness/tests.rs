//! The estimator on synthetic heartbeat streams: the ground sends every 500 ms, each heartbeat
//! arrives after a delay the test chooses, on a vehicle clock with a chosen offset and drift.

use super::*;

/// Default `failsafe.setpoint_late_s` [s].
const LIMIT: f64 = 0.3;
const PERIOD_MS: u64 = 500;

/// One heartbeat's fate.
#[derive(Debug, Clone, Copy)]
struct Rx {
    /// Ground send time [s] since the stream began.
    sent_s: f64,
    lateness_s: f64,
    change: Option<LateChange>,
}

/// Feeds heartbeats sent at ground uptime `first_uptime + k·500 ms` for `duration_s` (lost where
/// `lost(sent_s)`) and setpoints every 20 ms between them, each frame delayed by `delay(sent_s)`
/// [s], in order of arrival, onto a vehicle clock 1000 s ahead of the ground and running `ppm`
/// fast. Returns the heartbeats that arrived.
fn stream(
    est: &mut UplinkLateness,
    first_uptime: u32,
    duration_s: f64,
    ppm: f64,
    delay: impl Fn(f64) -> f64,
    lost: impl Fn(f64) -> bool,
) -> Vec<Rx> {
    let mut frames = Vec::new();
    for j in 0..=(duration_s * 50.0) as u64 {
        let ms = j * 20;
        let sent_s = ms as f64 / 1000.0;
        let rx = Duration::from_secs_f64(1000.0 + (sent_s + delay(sent_s)) * (1.0 + ppm * 1e-6));
        // The setpoint leaves before the heartbeat of the same slot.
        frames.push((rx, None, sent_s));
        if ms % PERIOD_MS == 0 && !lost(sent_s) {
            frames.push((rx, Some(first_uptime.wrapping_add(ms as u32)), sent_s));
        }
    }
    frames.sort_by_key(|f| f.0);
    let mut out = Vec::new();
    for (rx, uptime, sent_s) in frames {
        let Some(uptime) = uptime else {
            est.on_frame(rx);
            continue;
        };
        let change = est.on_heartbeat(uptime, rx, LIMIT);
        out.push(Rx {
            sent_s,
            lateness_s: est.lateness_s().expect("a heartbeat arrived"),
            change,
        });
    }
    out
}

/// Nothing lost.
fn none(_: f64) -> bool {
    false
}

/// A radio's fixed 5 ms plus a deterministic 0–10 ms jitter (a frame waiting behind a setpoint,
/// the 1 kHz tick).
fn jitter(sent_s: f64) -> f64 {
    let k = (sent_s * 2.0).round() as u64;
    0.005 + 0.001 * ((k * 7) % 11) as f64
}

fn max_lateness(rx: &[Rx]) -> f64 {
    rx.iter().map(|r| r.lateness_s).fold(0.0, f64::max)
}

fn changes(rx: &[Rx]) -> Vec<(f64, LateChange)> {
    rx.iter()
        .filter_map(|r| r.change.map(|c| (r.sent_s, c)))
        .collect()
}

#[test]
fn before_and_at_the_first_heartbeat() {
    let mut e = UplinkLateness::default();
    assert_eq!(e.lateness_s(), None);
    assert!(!e.is_late());
    // Whatever its offset (here the first frame is already 2 s late), the first one is the
    // baseline: nothing to compare it with.
    assert_eq!(e.on_heartbeat(123_456, Duration::from_secs(7), LIMIT), None);
    assert_eq!(e.lateness_s(), Some(0.0));
    assert!(!e.is_late());
}

#[test]
fn a_fresh_stream_with_jitter_is_never_late() {
    let mut e = UplinkLateness::default();
    let rx = stream(&mut e, 0, 600.0, 0.0, jitter, none);
    assert!(changes(&rx).is_empty());
    // The lateness is the jitter above its minimum, at most 10 ms (plus the f64 rounding of
    // offsets 1000 s from their origin).
    assert!(max_lateness(&rx) <= 0.010 + 1e-9, "{}", max_lateness(&rx));
    assert!(max_lateness(&rx) >= 0.009, "{}", max_lateness(&rx));
}

#[test]
fn a_growing_queue_is_tracked_and_declared_late_at_the_limit() {
    // From 10 s the queue grows by 0.7 s every second (the 4800-baud link of docs/latency.md).
    let growth = 0.7;
    let extra = |t: f64| (t - 10.0).max(0.0) * growth;
    let mut e = UplinkLateness::default();
    let rx = stream(&mut e, 0, 20.0, 0.0, |t| jitter(t) + extra(t), none);
    // Tracked within the jitter (10 ms) and the drift allowance (200 ppm of ≤ 20 s = 4 ms).
    for r in &rx {
        assert!(
            (r.lateness_s - extra(r.sent_s)).abs() <= 0.014,
            "at {} s: {} against {}",
            r.sent_s,
            r.lateness_s,
            extra(r.sent_s)
        );
    }
    // 0.35 s late the heartbeat sent at 10.5 s: late on it (it arrives at 10.855 s), and stays.
    let c = changes(&rx);
    assert_eq!(c.len(), 1, "{c:?}");
    assert_eq!(c[0].0, 10.5);
    assert!(matches!(c[0].1, LateChange::Late { lateness_s } if (lateness_s - 0.35).abs() < 0.011));
    assert!(e.is_late());
    assert!((e.max_lateness_s() - 7.0).abs() < 0.011);

    // A queue 10 % over the line rate: 0.1 s/s, late on the heartbeat sent 3.5 s into it (0.35 s;
    // 3.0 s would be 0.30 s, not above the limit).
    let mut e = UplinkLateness::default();
    let rx = stream(
        &mut e,
        0,
        20.0,
        0.0,
        |t| 0.005 + (t - 10.0).max(0.0) * 0.1,
        none,
    );
    assert_eq!(changes(&rx).first().map(|c| c.0), Some(13.5));
}

#[test]
fn clock_drift_within_the_bound_is_never_late_over_30_min() {
    for ppm in [100.0, -100.0, 200.0, -1000.0] {
        let mut e = UplinkLateness::default();
        let rx = stream(&mut e, 0, 1800.0, ppm, jitter, none);
        assert!(changes(&rx).is_empty(), "{ppm} ppm");
        // Measured: at most the 10 ms of jitter (+ 1 µs of the clock rate on the delay).
        assert!(
            max_lateness(&rx) < 0.0105,
            "{ppm} ppm: {}",
            max_lateness(&rx)
        );
    }
    // Beyond the bound the excess shows, as it must: 300 ppm is 100 ppm above the allowance,
    // 0.18 s after 30 min (the test that the bound is not infinite).
    let mut e = UplinkLateness::default();
    let rx = stream(&mut e, 0, 1800.0, 300.0, |_| 0.005, none);
    let last = rx.last().expect("heartbeats").lateness_s;
    assert!((last - 0.18).abs() < 0.001, "{last}");
}

#[test]
fn a_ground_restart_starts_over_without_a_false_late() {
    let mut e = UplinkLateness::default();
    // A ground up for 60 s, on time.
    let first = stream(&mut e, 0, 60.0, 0.0, jitter, none);
    assert!(changes(&first).is_empty());
    // It restarts at once: its uptime begins at 0 again 0.5 s after its last heartbeat (sent at
    // 60 s, arrived at 1060.008 s), before the link falls silent for `PEER_LOST`; the offset
    // jumps by 60 s, which the old baseline would read as 60 s late.
    let rx = Duration::from_secs_f64(1000.0 + 60.5);
    assert_eq!(e.on_heartbeat(0, rx, LIMIT), None);
    assert_eq!(e.lateness_s(), Some(0.0));
    assert_eq!((e.ground_restarts(), e.new_links()), (1, 0));
    let rx2 = Duration::from_secs_f64(1000.0 + 61.0);
    assert_eq!(e.on_heartbeat(500, rx2, LIMIT), None);
    assert!(e.lateness_s().expect("measured").abs() < 1e-9);

    // A ground that sent one heartbeat (uptime 0) and quit, and one started 5 s later: the
    // uptimes do not go back, but the silence between them starts a new link.
    let mut e = UplinkLateness::default();
    assert_eq!(e.on_heartbeat(0, Duration::from_secs(1000), LIMIT), None);
    assert_eq!(e.on_heartbeat(0, Duration::from_secs(1005), LIMIT), None);
    assert_eq!(e.lateness_s(), Some(0.0));
    assert_eq!((e.ground_restarts(), e.new_links()), (0, 1));
    assert_eq!(
        e.on_heartbeat(500, Duration::from_secs_f64(1005.5), LIMIT),
        None
    );
    assert!(e.lateness_s().expect("measured").abs() < 1e-9);

    // A restart while late ends the verdict (reported), the new ground's first heartbeat being
    // its baseline.
    let mut e = UplinkLateness::default();
    stream(
        &mut e,
        0,
        12.0,
        0.0,
        |t| 0.005 + (t - 10.0).max(0.0) * 0.7,
        none,
    );
    assert!(e.is_late());
    let c = e.on_heartbeat(0, Duration::from_secs(2000), LIMIT);
    assert_eq!(c, Some(LateChange::OnTime { lateness_s: 0.0 }));
    assert!(!e.is_late());
}

#[test]
fn a_silence_starts_a_new_link_only_while_on_time() {
    // Late (0.7 s/s from 10 s), then nothing for 3 s, then a heartbeat 1.5 s late: still late,
    // measured against the old baseline (a full radio buffer holds a static queue).
    let mut e = UplinkLateness::default();
    stream(
        &mut e,
        0,
        11.0,
        0.0,
        |t| 0.005 + (t - 10.0).max(0.0) * 0.7,
        none,
    );
    assert!(e.is_late());
    assert_eq!(
        e.on_heartbeat(13_000, Duration::from_secs_f64(1014.505), LIMIT),
        None
    );
    assert!(e.is_late());
    assert!((e.lateness_s().expect("measured") - 1.5).abs() < 1e-3);
    assert_eq!(e.new_links(), 0);
    // On time, the same silence followed by a 1.5 s backlog: a new link, on time at that depth
    // (the backlog drains, or grows and is seen again).
    let mut e = UplinkLateness::default();
    stream(&mut e, 0, 11.0, 0.0, |_| 0.005, none);
    assert_eq!(
        e.on_heartbeat(13_000, Duration::from_secs_f64(1014.505), LIMIT),
        None
    );
    assert_eq!((e.lateness_s(), e.new_links()), (Some(0.0), 1));
    // Heartbeats lost while setpoints arrive are no silence: see
    // `lost_heartbeats_change_nothing_but_the_sampling`.
}

#[test]
fn the_uptime_wrap_is_no_restart_and_no_false_late() {
    let mut e = UplinkLateness::default();
    // Starts 10 s before the 32-bit millisecond wrap (49.7 days up) and runs 60 s across it.
    let rx = stream(&mut e, u32::MAX - 9_999, 60.0, 0.0, jitter, none);
    assert!(changes(&rx).is_empty());
    assert_eq!(e.ground_restarts(), 0);
    assert!(max_lateness(&rx) <= 0.010 + 1e-9);
    // And a queue across the wrap is still seen.
    let mut e = UplinkLateness::default();
    let rx = stream(
        &mut e,
        u32::MAX - 9_999,
        20.0,
        0.0,
        |t| 0.005 + (t - 8.0).max(0.0) * 0.7,
        none,
    );
    assert_eq!(changes(&rx).first().map(|c| c.0), Some(8.5));
}

#[test]
fn a_vehicle_clock_going_back_keeps_the_lateness() {
    // Late, then the vehicle clock steps back 30 s: still late, lateness as it was, and the
    // queue's growth after the step is measured from there.
    let mut e = UplinkLateness::default();
    stream(
        &mut e,
        0,
        11.0,
        0.0,
        |t| 0.005 + (t - 10.0).max(0.0) * 0.7,
        none,
    );
    let before = e.lateness_s().expect("measured");
    // 0.7 s less the drift allowance since the baseline (200 ppm of 1.7 s, 0.34 ms).
    assert!(e.is_late() && (before - 0.6997).abs() < 1e-4, "{before}");
    // Sent at 11.5 s, 1.05 s late: arrives at 12.555 s, read as 982.555 s.
    assert_eq!(
        e.on_heartbeat(11_500, Duration::from_secs_f64(982.555), LIMIT),
        None
    );
    assert_eq!(e.lateness_s(), Some(before));
    assert!(e.is_late());
    // Sent at 12 s, 1.4 s late: 0.35 s later than the previous one.
    assert_eq!(
        e.on_heartbeat(12_000, Duration::from_secs_f64(983.405), LIMIT),
        None
    );
    assert!((e.lateness_s().expect("measured") - 1.05).abs() < 1e-3);

    // On time, the same step back does not make it late either.
    let mut e = UplinkLateness::default();
    stream(&mut e, 0, 11.0, 0.0, |_| 0.005, none);
    assert_eq!(
        e.on_heartbeat(11_500, Duration::from_secs_f64(981.505), LIMIT),
        None
    );
    assert!(e.lateness_s().expect("measured").abs() < 1e-9);
}

#[test]
fn lost_heartbeats_change_nothing_but_the_sampling() {
    // Nine of ten lost (one every 5 s): on time stays on time, and a queue is still seen, on the
    // first heartbeat that gets through after it passed the limit.
    let mut e = UplinkLateness::default();
    let keep = |t: f64| ((t * 2.0).round() as u64).is_multiple_of(10);
    let rx = stream(&mut e, 0, 600.0, 100.0, jitter, |t| !keep(t));
    assert!(changes(&rx).is_empty());
    assert!(max_lateness(&rx) <= 0.0105);
    let mut e = UplinkLateness::default();
    let rx = stream(
        &mut e,
        0,
        30.0,
        0.0,
        |t| 0.005 + (t - 12.0).max(0.0) * 0.1,
        |t| !keep(t),
    );
    assert_eq!(changes(&rx).first().map(|c| c.0), Some(20.0));
}

#[test]
fn the_verdict_has_hysteresis() {
    // A queue that builds to 0.4 s, sits at 0.2 s (between half the limit and the limit), then
    // drains: late at 0.35 s, still late at 0.2 s, on time below 0.15 s.
    let profile = |t: f64| -> f64 {
        match t {
            t if t < 10.0 => 0.0,
            t if t < 14.0 => (t - 10.0) * 0.1,
            t if t < 20.0 => 0.2,
            t => (0.2 - (t - 20.0) * 0.02).max(0.0),
        }
    };
    let mut e = UplinkLateness::default();
    let rx = stream(&mut e, 0, 40.0, 0.0, |t| 0.005 + profile(t), none);
    let c = changes(&rx);
    assert_eq!(c.len(), 2, "{c:?}");
    assert_eq!(c[0].0, 13.5);
    // The heartbeat sent at 22.5 s is 0.15 s late, read 0.1475 s: the baseline has risen by the
    // drift allowance since the last fresh one (sent at 10 s): 200 ppm of 12.6 s, 2.5 ms.
    assert_eq!(c[1].0, 22.5);
    assert!(
        matches!(c[1].1, LateChange::OnTime { lateness_s } if (lateness_s - 0.1475).abs() < 1e-4),
        "{c:?}"
    );
}
