//! The vehicle reports its decoder's security counters to the ground: a LinkStatus frame once a
//! second (half a telemetry period after a telemetry frame), carrying what the keyed decoder
//! refused.

use core::time::Duration;

use onboard::vehicle_node::{NodeConfig, VehicleNode};
use protocol::{
    AuthDecoder, AuthSender, Command, CommandKind, Direction, Key, LinkDecoder, LinkSender,
    LinkStatus, Message, encode, encode_auth,
};

#[test]
fn link_status_goes_out_at_1_hz_with_replays_and_downgrades() {
    let key = Key::from_bytes([3; 32]);
    let cfg = NodeConfig {
        link_status_hz: 1,
        ..NodeConfig::paper()
    };
    let mut node = VehicleNode::new(&cfg).with_link(
        LinkSender::Auth(AuthSender::new(
            &key,
            Direction::VehicleToGround,
            0,
            1 << 40,
        )),
        LinkDecoder::Auth(AuthDecoder::new(&key, Direction::GroundToVehicle, None)),
    );
    let mut ground = AuthDecoder::new(&key, Direction::VehicleToGround, None);
    // The attack: a genuine disarm, the same frame twice more (replays), a version-1 kill.
    let mut f = [0u8; protocol::MAX_FRAME_LEN];
    let disarm = Message::Command(Command {
        kind: CommandKind::Disarm,
    });
    let n = encode_auth(&key, Direction::GroundToVehicle, 5, &disarm, &mut f).expect("encode");
    let genuine = f[..n].to_vec();
    let kill = Message::Command(Command {
        kind: CommandKind::Kill,
    });
    let m = encode(&kill, 0, &mut f).expect("encode");
    let v1 = f[..m].to_vec();
    let mut statuses = Vec::new();
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    for ms in 0..3000u64 {
        let now = Duration::from_millis(ms);
        if ms == 1200 {
            for bytes in [&genuine, &genuine, &genuine, &v1] {
                node.handle_bytes(bytes, now);
            }
        }
        node.tick(None, now);
        while let Some(n) = node.poll_transmit(now, &mut buf) {
            ground.feed(&buf[..n], |fr| {
                if let Message::LinkStatus(s) = fr.message {
                    statuses.push((ms, s));
                }
            });
        }
    }
    // Ticks 50, 1050, 2050: once a second, 50 ms after the telemetry of ticks 0, 1000, 2000.
    let at: Vec<u64> = statuses.iter().map(|(t, _)| *t).collect();
    assert_eq!(at, [50, 1050, 2050]);
    assert_eq!(statuses[1].1, LinkStatus::default());
    assert_eq!(
        statuses[2].1,
        LinkStatus {
            frames: 1,
            replays: 2,
            downgrades: 1,
            ..LinkStatus::default()
        }
    );
    assert_eq!(ground.stats().mac_failures, 0);
}

#[test]
fn the_paper_configuration_sends_none() {
    let mut node = VehicleNode::new(&NodeConfig::paper());
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    let mut d = protocol::Decoder::new();
    let mut n_status = 0;
    for ms in 0..2100u64 {
        let now = Duration::from_millis(ms);
        node.tick(None, now);
        while let Some(n) = node.poll_transmit(now, &mut buf) {
            d.feed(&buf[..n], |fr| {
                if matches!(fr.message, Message::LinkStatus(_)) {
                    n_status += 1;
                }
            });
        }
    }
    assert_eq!(n_status, 0);
    assert!(d.stats().frames > 20);
}
