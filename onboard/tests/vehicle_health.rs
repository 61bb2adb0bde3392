//! The downlink carries what the vehicle counted (VehicleHealth, 1 Hz) and echoes the newest
//! setpoint it accepted, with its age on the vehicle's clock, in every telemetry frame.

use core::time::Duration;

use onboard::backend::ImuSample;
use onboard::law::AttitudeState;
use onboard::vehicle_node::{NodeConfig, VehicleNode};
use protocol::{Decoder, Frame, Message, Setpoint, VehicleHealth, encode};

fn level_sample(at: Duration) -> ImuSample {
    ImuSample {
        at,
        gyro: [0.0; 3],
        accel: [0.0, 0.0, -9.81],
        exact_attitude: Some(AttitudeState::default()),
    }
}

/// Ticks the node for `ms` milliseconds from `from`, feeding `imu(ms)`, and returns every frame
/// it sent with its send time.
fn run(
    node: &mut VehicleNode,
    from: u64,
    ms: u64,
    mut imu: impl FnMut(u64) -> Option<ImuSample>,
    out: &mut Vec<(u64, Frame)>,
) {
    let mut ground = Decoder::new();
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    for t in from..from + ms {
        let now = Duration::from_millis(t);
        node.tick(imu(t).as_ref(), now);
        while let Some(n) = node.poll_transmit(now, &mut buf) {
            ground.feed(&buf[..n], |f| out.push((t, f)));
        }
    }
}

#[test]
fn vehicle_health_goes_out_at_1_hz_and_counts_stale_imu_samples() {
    let cfg = NodeConfig {
        vehicle_health_hz: 1,
        ..NodeConfig::paper()
    };
    let mut node = VehicleNode::new(&cfg);
    let mut frames = Vec::new();
    // A good second, then a second in which every sample repeats the timestamp of 999 ms
    // (a driver re-delivering its last sample): stale, refused, counted, whether flying or not.
    run(
        &mut node,
        0,
        1000,
        |t| Some(level_sample(Duration::from_millis(t))),
        &mut frames,
    );
    run(
        &mut node,
        1000,
        1000,
        |_| Some(level_sample(Duration::from_millis(999))),
        &mut frames,
    );
    let health: Vec<(u64, VehicleHealth)> = frames
        .iter()
        .filter_map(|(t, f)| match f.message {
            Message::VehicleHealth(h) => Some((*t, h)),
            _ => None,
        })
        .collect();
    // Ticks 25 and 1025: a quarter of the 10 Hz telemetry period after a telemetry frame.
    assert_eq!(
        health.iter().map(|(t, _)| *t).collect::<Vec<_>>(),
        [25, 1025]
    );
    assert_eq!(health[0].1, VehicleHealth::default());
    // 1000..=1025: 26 stale samples refused by the time of the second report.
    assert_eq!(health[1].1.imu_stale, 26);
    assert_eq!(health[1].1.imu_faults(), 26);
    assert_eq!(node.health().imu_stale, 1000);
    // No telemetry or LinkStatus frame leaves on a VehicleHealth tick.
    for (t, _) in &health {
        assert_eq!(frames.iter().filter(|(u, _)| u == t).count(), 1, "tick {t}");
    }
}

#[test]
fn telemetry_echoes_the_newest_setpoint_and_its_age_on_the_vehicle_clock() {
    let mut node = VehicleNode::new(&NodeConfig::paper());
    let mut frames = Vec::new();
    run(&mut node, 0, 150, |_| None, &mut frames);
    let mut f = [0u8; protocol::MAX_FRAME_LEN];
    let n = encode(&Message::Setpoint(Setpoint::default()), 0x42, &mut f).expect("encode");
    node.handle_bytes(&f[..n], Duration::from_micros(150_300));
    run(&mut node, 150, 200, |_| None, &mut frames);
    let echoes: Vec<(u64, Option<(u8, u16)>)> = frames
        .iter()
        .filter_map(|(t, f)| match f.message {
            Message::Telemetry(tm) => Some((*t, tm.echo.map(|e| (e.seq, e.age_code)))),
            _ => None,
        })
        .collect();
    // 10 Hz: ticks 0, 100 before the setpoint (no echo), 200, 300 after it; age in 0.1 ms
    // from 150.3 ms: 49.7 ms and 149.7 ms.
    assert_eq!(
        echoes,
        [
            (0, None),
            (100, None),
            (200, Some((0x42, 497))),
            (300, Some((0x42, 1497)))
        ]
    );
}
