//! The 1 kHz path allocates nothing: a counting global allocator watches VehicleNode ticks
//! (setpoints decoded, arm/kill commands, parameter traffic, telemetry encoded, the whole
//! failsafe sequence, the complementary estimator on every sample, a trajectory preview uploaded,
//! aligned and flown through the gap), the sim UDP backend and the loop statistics, after
//! construction.

// The counting global allocator (counting_alloc/) implements the unsafe `GlobalAlloc` trait; it only
// forwards to `System`. Nothing in this file is unsafe.
#![allow(unsafe_code)]

mod counting_alloc;

use std::net::UdpSocket;
use std::time::Duration;

use common::preview_ref::{AxisTree, MAX_BLOB_LEN, Node, PreviewReference};
use onboard::backend::sim_imu_wire::ImuPacket;
use onboard::backend::{Imu, ImuSample, Motors, sim};
use onboard::estimator::EstimatorConfig;
use onboard::rt::periodic::LoopStats;
use onboard::vehicle_node::{NodeConfig, NodeEvent, VehicleNode};
use protocol::wire::preview::{CHUNK_DATA_LEN, MissionClock, PreviewChunk};
use protocol::{Command, CommandKind, FailsafeState, Message, ParamGet, ParamSet, Setpoint};

fn encode(m: &Message, seq: u8, out: &mut [u8; protocol::MAX_FRAME_LEN]) -> usize {
    protocol::encode(m, seq, out).expect("encodes")
}

fn main() {
    counting_alloc::run(
        "vehicle_pipeline_and_sim_backend_do_not_allocate",
        vehicle_pipeline_and_sim_backend_do_not_allocate,
    );
}

fn vehicle_pipeline_and_sim_backend_do_not_allocate() {
    // Everything the loop owns is built first.
    // The Mahony estimator (the default): the one with the most state and arithmetic per sample.
    let mut node = VehicleNode::new(&NodeConfig {
        estimator: EstimatorConfig::default(),
        ..NodeConfig::paper()
    });
    let sim_link = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let (mut imu, mut motors) = sim::open(
        "127.0.0.1:0".parse().expect("addr"),
        sim_link.local_addr().expect("addr"),
    )
    .expect("open");
    let mut stats = LoopStats::default();
    let mut frame = [0u8; protocol::MAX_FRAME_LEN];
    let mut tx = [0u8; protocol::MAX_FRAME_LEN];
    let mut now = Duration::from_secs(5);
    // Learn onboard's address so sim-link can send IMU packets back.
    motors.write(&[0.0; 4], false, now);
    let mut buf = [0u8; 64];
    let (_, onboard_addr) = sim_link.recv_from(&mut buf).expect("motor packet");
    // Two samples alternating: a live sensor is never bit-constant, and the node's frozen-IMU
    // detection would (rightly) refuse a constant one in flight.
    let imu_bytes = [0.0f32, 1e-6].map(|r| {
        ImuPacket {
            gyro: [0.0, 0.0, r],
            accel: [0.0, 0.0, -9.81],
            ..Default::default()
        }
        .encode()
    });

    // A trajectory preview (y_d = 0.5 sin(10 t / π) · Sf(t, 1, 90, 0.6, 0.6)), its chunks built
    // before the count starts.
    let y = AxisTree::new(&[
        Node::Product(2),
        Node::Sin {
            amp: 0.5,
            w: 10.0 / core::f64::consts::PI,
            phase: 0.0,
        },
        Node::Gate {
            t1: 1.0,
            t2: 90.0,
            p1: 0.6,
            p2: 0.6,
        },
    ])
    .expect("tree");
    let reference = PreviewReference {
        axes: [AxisTree::default(), y, AxisTree::default()],
    };
    let mut blob = [0u8; MAX_BLOB_LEN];
    let len = reference.encode(CHUNK_DATA_LEN, &mut blob).expect("fits");
    let count = (len / CHUNK_DATA_LEN) as u8;
    let chunks: Vec<Message> = (0..count)
        .map(|i| {
            let mut data = [0u8; CHUNK_DATA_LEN];
            let at = usize::from(i) * CHUNK_DATA_LEN;
            data.copy_from_slice(&blob[at..at + CHUNK_DATA_LEN]);
            Message::PreviewChunk(PreviewChunk {
                upload: 1,
                index: i,
                count,
                data,
            })
        })
        .collect();

    counting_alloc::start();
    let mut seq = 0u8;
    let mut last_setpoint_seq = 0u8;
    let mut level_descends = 0;
    for tick in 0u64..6000 {
        now += Duration::from_millis(1);
        // Link up for 2 s, down for 3 s (hold, level-descend), up again.
        let link_up = !(2000..5000).contains(&tick);
        if link_up && tick.is_multiple_of(20) {
            let n = encode(&Message::Setpoint(Setpoint::default()), seq, &mut frame);
            node.handle_bytes(&frame[..n], now);
            last_setpoint_seq = seq;
            seq = seq.wrapping_add(1);
        }
        let command = match tick {
            // The preview's upload before arm, its alignment after.
            10..40 => chunks.get((tick - 10) as usize).copied(),
            601 => Some(Message::MissionClock(MissionClock {
                seq: last_setpoint_seq,
                t_us: 500_000,
            })),
            100 => Some(Message::Command(Command {
                kind: CommandKind::Arm,
            })),
            300 => Some(Message::ParamSet(ParamSet {
                id: 0x0108,
                value: 40.0,
            })),
            301 => Some(Message::ParamGet(ParamGet { id: 0x0201 })),
            5900 => Some(Message::Command(Command {
                kind: CommandKind::Kill,
            })),
            _ => None,
        };
        if let Some(m) = command {
            let n = encode(&m, seq, &mut frame);
            node.handle_bytes(&frame[..n], now);
            seq = seq.wrapping_add(1);
        }
        let _ = sim_link.send_to(&imu_bytes[(tick % 2) as usize], onboard_addr);
        let sample = imu.read(now).or(Some(ImuSample {
            at: now,
            gyro: [0.0, 0.0, 1e-6 * (tick % 2) as f64],
            accel: [0.0, 0.0, -9.81],
            exact_attitude: None,
        }));
        let act = node.tick(sample.as_ref(), now);
        motors.write(&act.duty, act.armed, now);
        while node.poll_transmit(now, &mut tx).is_some() {}
        while let Some(ev) = node.poll_event() {
            if ev
                == (NodeEvent::Failsafe {
                    from: FailsafeState::Hold,
                    to: FailsafeState::LevelDescend,
                })
            {
                level_descends += 1;
            }
        }
        stats.lateness.record(Duration::from_micros(tick % 50));
        stats.compute.record(Duration::from_nanos(tick % 5000));
        // Keep the fake sim-link's receive queue short (not part of the vehicle side).
        let _ = sim_link.set_nonblocking(true);
        while sim_link.recv_from(&mut buf).is_ok() {}
    }
    let allocs = counting_alloc::stop();
    assert_eq!(allocs, 0, "{allocs} allocations in 6000 ticks");
    assert!(node.attitude().is_some() && node.counters().estimator_refused == 0);
    // The run really went through the whole sequence.
    let c = node.counters();
    // 3 s of link at 50 Hz, two commands, two parameter requests, one level-descend (the
    // preview's: Hold at 1.5 s, LevelDescend at 2 s into the gap), the preview flown from 60 ms
    // into the gap until LevelDescend.
    assert!(
        c.setpoints == 150 && c.commands == 2 && c.param_requests == 2,
        "{c:?}"
    );
    assert_eq!(
        (c.preview_chunks, c.mission_clocks, c.preview_ticks),
        (u64::from(count), 1, 1939),
        "{c:?}"
    );
    assert_eq!(level_descends, 1);
    assert_eq!(node.arm_state(), protocol::ArmState::Killed);
}
