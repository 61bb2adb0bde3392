//! Hot-cache cost of one 1 kHz tick of the vehicle pipeline (criterion): the real
//! `VehicleNode` armed on setpoints, its complementary estimator on raw gyro/accelerometer, with a setpoint frame decoded every 20th tick and telemetry
//! encoded every 100th, as in the daemon. The RT-loop figures in docs/benchmarks.md
//! (`onboard-timing`) are the same work measured in place, with the caches as the loop finds them.
//!
//!     cargo bench -p onboard --bench node_tick

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use onboard::backend::ImuSample;
use onboard::estimator::EstimatorConfig;
use onboard::vehicle_node::{NodeConfig, VehicleNode};
use protocol::{Command, CommandKind, Message, Setpoint};

fn bench(c: &mut Criterion) {
    // The estimator a real vehicle flies (the default), so its cost is in the figure.
    let mut node = VehicleNode::new(&NodeConfig {
        estimator: EstimatorConfig::default(),
        ..NodeConfig::paper()
    });
    let mut frame = [0u8; protocol::MAX_FRAME_LEN];
    let sp = Setpoint {
        theta_d: 0.05,
        phi_d: -0.02,
        u_tilde: 0.1,
        ..Default::default()
    };
    let sp_len = protocol::encode(&Message::Setpoint(sp), 0, &mut frame).expect("encodes");
    let sp_bytes = frame[..sp_len].to_vec();
    let mut now = Duration::from_secs(1);
    // Rocking gently in roll at rest: gyro p = φ̇ and the gravity reading of that roll.
    let imu = |now: Duration, k: u64| {
        let phi = 0.02 * (k as f64 * 1e-3).sin();
        ImuSample {
            at: now,
            gyro: [0.02 * (k as f64 * 1e-3).cos(), 0.0, 0.0],
            accel: [0.0, -9.81 * phi.sin(), -9.81 * phi.cos()],
            exact_attitude: None,
        }
    };
    node.handle_bytes(&sp_bytes, now);
    node.tick(Some(&imu(now, 0)), now);
    let n = protocol::encode(
        &Message::Command(Command {
            kind: CommandKind::Arm,
        }),
        1,
        &mut frame,
    )
    .expect("encodes");
    node.handle_bytes(&frame[..n], now);
    let mut tx = [0u8; protocol::MAX_FRAME_LEN];
    let mut k = 0u64;
    c.bench_function("VehicleNode tick (rx 50 Hz, tx telemetry 10 Hz)", |b| {
        b.iter(|| {
            now += Duration::from_millis(1);
            if k.is_multiple_of(20) {
                node.handle_bytes(&sp_bytes, now);
            }
            let a = node.tick(Some(&imu(now, k)), now);
            while node.poll_transmit(now, &mut tx).is_some() {}
            k += 1;
            a
        })
    });
    assert_eq!(
        node.arm_state(),
        protocol::ArmState::Armed,
        "benchmark must measure an armed, flying node"
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
