//! VehicleNode end to end over encoded bytes with virtual time: arming rules, kill/disarm,
//! link loss (hold → level-descend → recovery), telemetry contents and rates, parameters.

use std::time::Duration;

use onboard::backend::ImuSample;
use onboard::vehicle_node::{Actuation, NodeConfig, NodeEvent, VehicleNode};
use protocol::{
    ArmState, Command, CommandAck, CommandKind, Decoder, FailsafeState, Message, ParamGet,
    ParamSet, ParamValue, Setpoint, Telemetry,
};

const G: f64 = 9.81;

fn frame(m: &Message, seq: u8) -> Vec<u8> {
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    let n = protocol::encode(m, seq, &mut buf).expect("encodes");
    buf[..n].to_vec()
}

/// A node, a virtual clock, a ground that sends a tilted setpoint at 50 Hz, and a level IMU.
struct Rig {
    node: VehicleNode,
    now: Duration,
    seq: u8,
    link_up: bool,
    setpoint: Setpoint,
    imu_euler: [f64; 3],
    sent: Vec<Message>,
}

impl Rig {
    fn new() -> Self {
        Self {
            node: VehicleNode::new(&NodeConfig::paper()),
            now: Duration::from_secs(10),
            seq: 0,
            link_up: true,
            setpoint: Setpoint {
                theta_d: 0.05,
                phi_d: -0.03,
                u_tilde: 0.0,
                ..Default::default()
            },
            imu_euler: [0.0; 3],
            sent: Vec::new(),
        }
    }
    fn send(&mut self, m: Message) {
        let bytes = frame(&m, self.seq);
        self.seq = self.seq.wrapping_add(1);
        // Deliver in two uneven chunks, as a serial port would.
        let (a, b) = bytes.split_at(bytes.len() / 3);
        self.node.handle_bytes(a, self.now);
        self.node.handle_bytes(b, self.now);
    }
    fn command(&mut self, kind: CommandKind) -> bool {
        self.send(Message::Command(Command { kind }));
        self.drain();
        let ack = self.sent.iter().rev().find_map(|m| match m {
            Message::CommandAck(a) if a.kind == kind => Some(*a),
            _ => None,
        });
        ack.expect("every command is acked").accepted
    }
    fn imu(&self) -> ImuSample {
        ImuSample {
            at: self.now,
            euler: self.imu_euler,
            euler_rates: [0.0; 3],
            accel: [0.0, 0.0, -G],
        }
    }
    fn step(&mut self) -> Actuation {
        if self.link_up && self.now.as_millis().is_multiple_of(20) {
            self.send(Message::Setpoint(self.setpoint));
        }
        let imu = self.imu();
        let a = self.node.tick(Some(&imu), self.now);
        self.drain();
        self.now += Duration::from_millis(1);
        a
    }
    fn run(&mut self, ms: u64) -> Actuation {
        let mut a = self.step();
        for _ in 1..ms {
            a = self.step();
        }
        a
    }
    fn drain(&mut self) {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let mut dec = Decoder::new();
        while let Some(n) = self.node.poll_transmit(self.now, &mut buf) {
            dec.feed(&buf[..n], |f| self.sent.push(f.message));
        }
        assert_eq!(dec.stats().crc_errors, 0);
    }
    fn telemetry(&self) -> Vec<Telemetry> {
        self.sent
            .iter()
            .filter_map(|m| match m {
                Message::Telemetry(t) => Some(*t),
                _ => None,
            })
            .collect()
    }
}

fn hovering(a: &Actuation) -> bool {
    a.armed && a.duty.iter().all(|d| (0.3..0.7).contains(d))
}

#[test]
fn arming_needs_fresh_setpoints_and_kill_latches() {
    let mut rig = Rig::new();
    // No setpoint yet: motors off and arm refused.
    let a = rig.node.tick(Some(&rig.imu()), rig.now);
    assert_eq!(
        a,
        Actuation {
            duty: [0.0; 4],
            armed: false
        }
    );
    assert!(!rig.command(CommandKind::Arm));
    assert_eq!(rig.node.arm_state(), ArmState::Disarmed);

    // Setpoints flowing: still off until armed.
    let a = rig.run(100);
    assert!(!a.armed && a.duty == [0.0; 4]);
    // Tilted vehicle: refused.
    rig.imu_euler = [0.6, 0.0, 0.0];
    rig.run(5);
    assert!(!rig.command(CommandKind::Arm));
    rig.imu_euler = [0.0; 3];
    rig.run(5);
    assert!(rig.command(CommandKind::Arm));
    let a = rig.run(200);
    assert!(hovering(&a), "{a:?}");

    // Kill: zero on the very next tick, latched.
    assert!(rig.command(CommandKind::Kill));
    let a = rig.step();
    assert_eq!(
        a,
        Actuation {
            duty: [0.0; 4],
            armed: false
        }
    );
    assert_eq!(rig.node.arm_state(), ArmState::Killed);
    assert!(!rig.command(CommandKind::Arm));
    assert!(!rig.run(50).armed);
    assert!(rig.command(CommandKind::Disarm));
    assert_eq!(rig.node.arm_state(), ArmState::Disarmed);
    assert!(rig.command(CommandKind::Arm));
    assert!(hovering(&rig.run(50)));
    assert!(rig.command(CommandKind::Disarm));
    assert!(!rig.step().armed);

    let events: Vec<NodeEvent> = std::iter::from_fn(|| rig.node.poll_event()).collect();
    assert!(events.contains(&NodeEvent::Arm {
        from: ArmState::Armed,
        to: ArmState::Killed
    }));
}

#[test]
fn link_loss_holds_then_levels_then_recovers() {
    let mut rig = Rig::new();
    rig.run(100);
    assert!(rig.command(CommandKind::Arm));
    let nominal = rig.run(500);
    assert!(hovering(&nominal));
    assert_eq!(rig.node.failsafe_state(), FailsafeState::Nominal);

    rig.link_up = false;
    rig.run(200);
    assert_eq!(rig.node.failsafe_state(), FailsafeState::Hold);
    let held = rig.step();
    rig.run(400);
    assert_eq!(rig.node.failsafe_state(), FailsafeState::LevelDescend);
    let level = rig.run(50);
    assert!(level.armed);
    // The held setpoint tilted the vehicle (θd 0.05, φd −0.03): the duty pattern is asymmetric;
    // levelling changes it, and a level hover with the IMU already level is nearly symmetric.
    let spread = |a: &Actuation| {
        let (lo, hi) = a
            .duty
            .iter()
            .fold((1.0f64, 0.0f64), |(l, h), &d| (l.min(d), h.max(d)));
        hi - lo
    };
    assert!(held.duty != level.duty);
    assert!(
        spread(&level) < spread(&held),
        "level {level:?} held {held:?}"
    );
    // Descent: total thrust below the nominal hover.
    let sum = |a: &Actuation| a.duty.iter().sum::<f64>();
    assert!(sum(&rig.run(500)) < sum(&nominal));

    rig.link_up = true;
    rig.run(30);
    assert_eq!(rig.node.failsafe_state(), FailsafeState::Nominal);
    assert_eq!(rig.node.arm_state(), ArmState::Armed);
    let events: Vec<NodeEvent> = std::iter::from_fn(|| rig.node.poll_event()).collect();
    let stages: Vec<(FailsafeState, FailsafeState)> = events
        .iter()
        .filter_map(|e| match e {
            NodeEvent::Failsafe { from, to } => Some((*from, *to)),
            _ => None,
        })
        .collect();
    assert!(stages.ends_with(&[
        (FailsafeState::Nominal, FailsafeState::Hold),
        (FailsafeState::Hold, FailsafeState::LevelDescend),
        (FailsafeState::LevelDescend, FailsafeState::Nominal),
    ]));
}

#[test]
fn telemetry_rate_and_contents() {
    let mut rig = Rig::new();
    rig.imu_euler = [0.02, -0.01, 0.5];
    // Setpoint equal to the (fixed) IMU attitude, so β3 does not wind up against a plant that
    // never moves and the duties stay steady.
    rig.setpoint.phi_d = 0.02;
    rig.setpoint.theta_d = -0.01;
    rig.run(100);
    assert!(rig.command(CommandKind::Arm));
    rig.sent.clear();
    let last = rig.run(1000);
    let tel = rig.telemetry();
    // 10 Hz default over exactly 1000 ticks.
    assert_eq!(tel.len(), 10);
    let heartbeats = rig
        .sent
        .iter()
        .filter(|m| matches!(m, Message::Heartbeat(_)))
        .count();
    assert_eq!(heartbeats, 2);
    let t = tel.last().expect("telemetry");
    assert_eq!(t.arm, ArmState::Armed);
    assert_eq!(t.failsafe, FailsafeState::Nominal);
    assert!((f64::from(t.attitude_rad[0]) - 0.02).abs() < 1e-3);
    assert!((f64::from(t.attitude_rad[2]) - 0.5).abs() < 1e-3);
    for (got, want) in t.pwm_duty.iter().zip(last.duty) {
        // Sent up to 100 ticks before the last tick: the same steady hover.
        assert!((f64::from(*got) - want).abs() < 0.01, "{got} vs {want}");
        assert!((0.45..0.55).contains(&want), "hover duty {want}");
    }
    // The last telemetry left ≥ 1000 ticks in: ≥ 50 setpoints at 50 Hz plus the arm command.
    assert!((51..=57).contains(&t.link.received), "{:?}", t.link);
    assert_eq!(t.link.crc_errors, 0);
    assert_eq!(rig.node.counters().tx_dropped, 0);
}

#[test]
fn params_get_set_over_the_wire() {
    let mut rig = Rig::new();
    rig.send(Message::ParamGet(ParamGet { id: 0x0108 }));
    rig.send(Message::ParamSet(ParamSet {
        id: 0x0201,
        value: 0.8,
    }));
    rig.send(Message::ParamSet(ParamSet {
        id: 0x0201,
        value: -3.0,
    }));
    rig.send(Message::ParamGet(ParamGet { id: 0x9999 }));
    rig.drain();
    let replies: Vec<ParamValue> = rig
        .sent
        .iter()
        .filter_map(|m| match m {
            Message::ParamValue(v) => Some(*v),
            _ => None,
        })
        .collect();
    assert_eq!(
        replies,
        [
            ParamValue {
                id: 0x0108,
                value: 50.0,
                ok: true
            },
            ParamValue {
                id: 0x0201,
                value: 0.8,
                ok: true
            },
            ParamValue {
                id: 0x0201,
                value: 0.8,
                ok: false
            },
            ParamValue {
                id: 0x9999,
                value: 0.0,
                ok: false
            },
        ]
    );
    assert!((rig.node.tunables().failsafe.level_after_s - 0.8).abs() < 1e-6);
    assert!(
        rig.sent
            .iter()
            .all(|m| !matches!(m, Message::CommandAck(CommandAck { .. })))
    );
}

#[test]
fn garbage_between_frames_is_survived() {
    let mut rig = Rig::new();
    rig.node
        .handle_bytes(&[0xFF, 0x00, 0x13, 0x37, 0x0A, 0x0A], rig.now);
    rig.run(100);
    assert!(rig.command(CommandKind::Arm));
    assert!(hovering(&rig.run(10)));
}
