//! VehicleNode end to end over encoded bytes with virtual time: arming rules, kill/disarm,
//! link loss (hold → level-descend → recovery), telemetry contents and rates, parameters, the
//! estimator stage (complementary on raw samples, ideal refused without an exact attitude) and
//! the hold horizon following `failsafe.stale_after_s`.

use std::time::Duration;

use onboard::backend::ImuSample;
use onboard::estimator::{EstimatorConfig, EstimatorError, EstimatorKind};
use onboard::law::AttitudeState;
use onboard::setpoint_hold::SetpointHold;
use onboard::vehicle_node::{Actuation, LandCause, NodeConfig, NodeEvent, VehicleNode};
use protocol::{
    AckStatus, ArmState, Command, CommandAck, CommandKind, Decoder, FailsafeState, Message,
    ParamGet, ParamSet, ParamValue, PreflightCheck, RefusalReason, Setpoint, Telemetry,
};

const G: f64 = 9.81;

fn frame(m: &Message, seq: u8) -> Vec<u8> {
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    let n = protocol::encode(m, seq, &mut buf).expect("encodes");
    buf[..n].to_vec()
}

/// Specific force of a vehicle at rest at roll φ, pitch θ [m/s²], FRD.
fn gravity_reading(phi: f64, theta: f64) -> [f64; 3] {
    [
        G * theta.sin(),
        -G * phi.sin() * theta.cos(),
        -G * phi.cos() * theta.cos(),
    ]
}

/// A node, a virtual clock, a ground that sends a tilted setpoint at 50 Hz, and an IMU at rest
/// at `imu_euler` (raw gravity reading, zero gyro, and the exact attitude unless `imu_exact` is
/// off, as from a real IMU).
struct Rig {
    node: VehicleNode,
    now: Duration,
    seq: u8,
    link_up: bool,
    setpoint: Setpoint,
    imu_euler: [f64; 3],
    imu_exact: bool,
    sent: Vec<Message>,
}

impl Rig {
    fn new() -> Self {
        Self::with_config(&NodeConfig::paper())
    }
    fn with_config(cfg: &NodeConfig) -> Self {
        Self {
            node: VehicleNode::new(cfg),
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
            imu_exact: true,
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
        self.ack(kind).is_accepted()
    }
    /// Sends `kind` and returns its ack, decoded from the node's bytes.
    fn ack(&mut self, kind: CommandKind) -> CommandAck {
        self.send(Message::Command(Command { kind }));
        self.drain();
        let ack = self.sent.iter().rev().find_map(|m| match m {
            Message::CommandAck(a) if a.kind == kind => Some(*a),
            _ => None,
        });
        ack.expect("every command is acked")
    }
    fn imu(&self) -> ImuSample {
        let [phi, theta, psi] = self.imu_euler;
        // A live sensor is never bit-constant: without this 1e-9 rad/s yaw-rate dither the
        // node's frozen detection would (rightly) refuse this fake IMU in flight.
        let r = 1e-9 * (self.now.as_millis() % 2) as f64;
        ImuSample {
            at: self.now,
            gyro: [0.0, 0.0, r],
            accel: gravity_reading(phi, theta),
            exact_attitude: self.imu_exact.then_some(AttitudeState {
                phi,
                theta,
                psi,
                ..Default::default()
            }),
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

/// Every refusal goes out with its reason on the wire: the supervisor's (stale setpoints, not
/// level, killed, not flying, already armed) and a failed pre-flight check, which the daemon sets
/// every tick. An Arm refused by the pre-flight check leaves every tick disarmed with zero duty
/// (no accepted-then-disarmed), and the same Arm is accepted once the check passes.
#[test]
fn refusals_carry_their_reason_and_a_failed_preflight_refuses_arm() {
    let refused = |r: RefusalReason| AckStatus::Refused(r);
    let mut rig = Rig::new();
    rig.node.tick(Some(&rig.imu()), rig.now);
    assert_eq!(
        rig.ack(CommandKind::Arm).status,
        refused(RefusalReason::StaleSetpoints)
    );
    assert_eq!(
        rig.ack(CommandKind::Land).status,
        refused(RefusalReason::NotFlying)
    );
    rig.imu_euler = [0.6, 0.0, 0.0];
    rig.run(100);
    assert_eq!(
        rig.ack(CommandKind::Arm).status,
        refused(RefusalReason::NotLevel)
    );
    rig.imu_euler = [0.0; 3];
    rig.run(5);

    // The pre-flight check fails: Arm refused with the check's code.
    rig.node
        .set_preflight(Err(onboard::preflight::PreflightRefusal::GyroNotCalibrated));
    let ack = rig.ack(CommandKind::Arm);
    assert_eq!(
        ack.status,
        refused(RefusalReason::Preflight(PreflightCheck::GyroNotCalibrated))
    );
    let mut wire = [0u8; 2];
    ack.emit(&mut wire);
    assert_eq!(wire, [0x01, 0x12]);
    let events: Vec<NodeEvent> = std::iter::from_fn(|| rig.node.poll_event()).collect();
    assert!(
        events.contains(&NodeEvent::Command {
            kind: CommandKind::Arm,
            refused: Some(onboard::supervisor::Refusal::Preflight(
                onboard::preflight::PreflightRefusal::GyroNotCalibrated
            )),
        }),
        "{events:?}"
    );
    for _ in 0..500 {
        let a = rig.step();
        assert_eq!(
            a,
            Actuation {
                duty: [0.0; 4],
                armed: false
            }
        );
    }
    assert_eq!(rig.node.arm_state(), ArmState::Disarmed);
    assert!(
        !std::iter::from_fn(|| rig.node.poll_event()).any(|e| matches!(e, NodeEvent::Arm { .. }))
    );

    // It passes again: the same Arm is accepted and flies.
    rig.node.set_preflight(Ok(()));
    assert_eq!(rig.ack(CommandKind::Arm).status, AckStatus::Accepted);
    assert!(hovering(&rig.run(200)));
    // Past the 3 s resend window, an Arm to the flying vehicle says so.
    rig.run(3000);
    assert_eq!(
        rig.ack(CommandKind::Arm).status,
        refused(RefusalReason::AlreadyArmed)
    );
    assert!(rig.command(CommandKind::Kill));
    assert_eq!(
        rig.ack(CommandKind::Arm).status,
        refused(RefusalReason::Killed)
    );
}

/// A critical battery in flight lands the vehicle as a Land command would; in Landing the next
/// request changes nothing, and a disarmed vehicle is not armed or "landed" by it.
#[test]
fn a_critical_battery_in_flight_lands_the_vehicle() {
    use onboard::battery::{BatteryLevel, BatteryStatus};
    let critical = Some(BatteryStatus {
        voltage: Some(13.2),
        level: BatteryLevel::Critical,
        land_requested: true,
    });
    let mut rig = Rig::new();
    rig.node.set_battery(critical);
    rig.run(100);
    assert_eq!(rig.node.arm_state(), ArmState::Disarmed);
    rig.node.set_battery(None);
    assert!(rig.command(CommandKind::Arm));
    assert!(hovering(&rig.run(200)));
    rig.drain();
    while rig.node.poll_event().is_some() {}

    rig.node.set_battery(critical);
    let a = rig.step();
    assert_eq!(rig.node.arm_state(), ArmState::Landing);
    assert!(a.armed, "landing, not cut: {a:?}");
    rig.run(100);
    let events: Vec<NodeEvent> = std::iter::from_fn(|| rig.node.poll_event()).collect();
    assert_eq!(
        events
            .iter()
            .filter(|e| **e == NodeEvent::SelfLand(LandCause::Battery))
            .count(),
        1,
        "{events:?}"
    );
    assert!(events.contains(&NodeEvent::Arm {
        from: ArmState::Armed,
        to: ArmState::Landing
    }));
    // What the VehicleHealth frame tells the ground.
    let h = rig.node.health();
    assert_eq!(
        (h.self_lands, h.last_self_land),
        (1, Some(protocol::SelfLandCause::Battery))
    );
}

/// A loop that misses too many deadlines in flight lands the vehicle the same way.
#[test]
fn an_unhealthy_loop_in_flight_lands_the_vehicle() {
    let mut rig = Rig::new();
    rig.run(100);
    assert!(rig.command(CommandKind::Arm));
    assert!(hovering(&rig.run(200)));
    while rig.node.poll_event().is_some() {}
    rig.node.set_loop_failing(Some(150));
    assert!(rig.step().armed);
    assert_eq!(rig.node.arm_state(), ArmState::Landing);
    let events: Vec<NodeEvent> = std::iter::from_fn(|| rig.node.poll_event()).collect();
    assert!(
        events.contains(&NodeEvent::SelfLand(LandCause::LoopMissedTicks(150))),
        "{events:?}"
    );
    rig.node.set_missed_deadlines(1234);
    let h = rig.node.health();
    assert_eq!(
        (h.self_lands, h.last_self_land, h.missed_deadlines),
        (1, Some(protocol::SelfLandCause::LoopDeadlines), 1234)
    );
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

fn complementary() -> NodeConfig {
    NodeConfig {
        estimator: EstimatorConfig::complementary(),
        ..NodeConfig::paper()
    }
}

#[test]
fn complementary_estimator_flies_raw_samples_and_gates_arming_on_its_estimate() {
    let mut rig = Rig::with_config(&complementary());
    rig.imu_exact = false;
    assert_eq!(rig.node.estimator().kind(), EstimatorKind::Complementary);
    // Rolled 0.6 rad at rest: the first sample initialises the estimate from gravity.
    rig.imu_euler = [0.6, 0.0, 0.0];
    rig.run(100);
    let a = rig.node.attitude().expect("estimated");
    assert!((a.phi - 0.6).abs() < 1e-12, "{a:?}");
    assert!(
        !rig.command(CommandKind::Arm),
        "0.6 rad is above arm_max_tilt"
    );

    // Set level: the estimate decays as α^n, α = τ/(τ + dt) = 0.5/0.501, so the tilt gate
    // (0.35 rad) opens between 250 ms (0.364 rad) and 300 ms (0.329 rad).
    rig.imu_euler = [0.0; 3];
    rig.run(250);
    let alpha: f64 = 0.5 / 0.501;
    let phi = rig.node.attitude().expect("estimated").phi;
    assert!((phi - 0.6 * alpha.powi(250)).abs() < 1e-9, "phi {phi}");
    assert!(!rig.command(CommandKind::Arm), "phi {phi} still above 0.35");
    rig.run(50);
    let phi = rig.node.attitude().expect("estimated").phi;
    assert!((phi - 0.6 * alpha.powi(300)).abs() < 1e-9, "phi {phi}");
    assert!(rig.command(CommandKind::Arm), "phi {phi}");
    assert!(hovering(&rig.run(200)));
    // Telemetry reports the estimate (sent at most 100 ticks ago, so between the estimate now
    // and the one 100 decay steps back), not the (absent) exact attitude.
    let t = *rig.telemetry().last().expect("telemetry");
    let phi = rig.node.attitude().expect("estimated").phi;
    let sent = f64::from(t.attitude_rad[0]);
    assert!(
        sent >= phi - 1e-6 && sent <= phi / alpha.powi(100) + 1e-6,
        "sent {sent}, now {phi}"
    );
    assert_eq!(rig.node.counters().estimator_refused, 0);
}

#[test]
fn ideal_estimator_refuses_samples_without_exact_attitude_and_never_flies_them() {
    let mut rig = Rig::new();
    rig.imu_exact = false;
    rig.run(200);
    assert_eq!(rig.node.attitude(), None);
    assert!(
        !rig.command(CommandKind::Arm),
        "no attitude: arming refused"
    );
    assert!(!rig.run(10).armed);
    assert_eq!(rig.node.counters().estimator_refused, 210);
    let refusals: Vec<NodeEvent> = std::iter::from_fn(|| rig.node.poll_event())
        .filter(|e| matches!(e, NodeEvent::Estimator(_)))
        .collect();
    assert_eq!(
        refusals,
        [NodeEvent::Estimator(EstimatorError::NoExactAttitude)],
        "one event per run of refusals"
    );

    // Flying on exact samples, then they lose the exact attitude: the IMU looks lost, the
    // attitude is coasted and the supervisor cuts the motors after imu_lost_s (0.6 s).
    rig.imu_exact = true;
    rig.run(10);
    assert!(rig.command(CommandKind::Arm));
    assert!(hovering(&rig.run(100)));
    rig.imu_exact = false;
    assert!(rig.run(599).armed);
    assert!(!rig.run(3).armed);
    assert_eq!(rig.node.counters().imu.gaps, 1);
    assert_eq!(rig.node.arm_state(), ArmState::Disarmed);
    assert!(
        std::iter::from_fn(|| rig.node.poll_event())
            .any(|e| e == NodeEvent::Estimator(EstimatorError::NoExactAttitude))
    );
}

#[test]
fn hold_horizon_is_stale_after_at_start_on_param_set_and_with_a_replaced_hold() {
    let mut cfg = NodeConfig::paper();
    cfg.failsafe.stale_after_s = 0.06;
    let mut rig = Rig::with_config(&cfg);
    assert_eq!(
        rig.node.hold().max_extrapolation(),
        Duration::from_millis(60)
    );

    // Setpoint with a rate: θd extrapolates for 60 ms, then freezes.
    rig.setpoint.theta_rate_d = 0.5;
    rig.send(Message::Setpoint(rig.setpoint));
    let t0 = rig.now;
    let theta_at = |rig: &Rig, ms| rig.node.hold().at(t0 + Duration::from_millis(ms));
    let frozen = theta_at(&rig, 150).attitude;
    assert!(
        (frozen.theta_d - (0.05 + 0.5 * 0.06)).abs() < 1e-3,
        "{frozen:?}"
    );
    assert_eq!(frozen.theta_rate_d, 0.0);

    // stale_after set over the link: the hold follows.
    rig.send(Message::ParamSet(ParamSet {
        id: 0x0200,
        value: 0.2,
    }));
    rig.drain();
    assert!(rig.sent.contains(&Message::ParamValue(ParamValue {
        id: 0x0200,
        value: 0.2,
        ok: true
    })));
    // The parameter travels as f32: 0.2 is 0.2000000030 s.
    assert_eq!(
        rig.node.hold().max_extrapolation(),
        Duration::from_secs_f64(f64::from(0.2f32))
    );
    let moving = theta_at(&rig, 150).attitude;
    assert!(
        (moving.theta_d - (0.05 + 0.5 * 0.15)).abs() < 1e-3,
        "{moving:?}"
    );
    assert!((moving.theta_rate_d - 0.5).abs() < 1e-3);

    // A hold passed in by a caller gets the node's horizon too.
    let node = VehicleNode::new(&cfg).with_hold(SetpointHold::default());
    assert_eq!(node.hold().max_extrapolation(), Duration::from_millis(60));
}

/// The same node keyed: an authenticated ground (its own sender), frames captured as they were sent.
struct KeyedRig {
    rig: Rig,
    tx: protocol::AuthSender,
    rx: protocol::AuthDecoder,
    captured: Vec<(Message, Vec<u8>)>,
}

impl KeyedRig {
    fn new() -> Self {
        use protocol::{AuthDecoder, AuthSender, Direction, Key, LinkDecoder, LinkSender};
        let key = Key::from_bytes([0x42; 32]);
        let mut rig = Rig::new();
        rig.node = VehicleNode::new(&NodeConfig::paper()).with_link(
            LinkSender::Auth(AuthSender::new(
                &key,
                Direction::VehicleToGround,
                0,
                u64::MAX,
            )),
            LinkDecoder::Auth(AuthDecoder::new(&key, Direction::GroundToVehicle, None)),
        );
        KeyedRig {
            rig,
            tx: AuthSender::new(&key, Direction::GroundToVehicle, 0, u64::MAX),
            rx: AuthDecoder::new(&key, Direction::VehicleToGround, None),
            captured: Vec::new(),
        }
    }
    fn send(&mut self, m: Message) {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let n = self.tx.encode_next(&m, &mut buf).expect("encodes");
        self.captured.push((m, buf[..n].to_vec()));
        self.inject(&buf[..n]);
    }
    fn inject(&mut self, bytes: &[u8]) {
        self.rig.node.handle_bytes(bytes, self.rig.now);
    }
    /// Vehicle's frames since the last call, decoded by the keyed ground.
    fn drain(&mut self) -> Vec<Message> {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let mut got = Vec::new();
        while let Some(n) = self.rig.node.poll_transmit(self.rig.now, &mut buf) {
            assert_eq!(
                buf[0] >> 4,
                0xB,
                "a keyed vehicle sends only authenticated frames"
            );
            self.rx.feed(&buf[..n], |f| got.push(f.message));
        }
        got
    }
    fn run(&mut self, ms: u64) -> Actuation {
        let mut a = Actuation {
            duty: [0.0; 4],
            armed: false,
        };
        for _ in 0..ms {
            if self.rig.now.as_millis().is_multiple_of(20) {
                self.send(Message::Setpoint(self.rig.setpoint));
            }
            let imu = self.rig.imu();
            a = self.rig.node.tick(Some(&imu), self.rig.now);
            self.drain();
            self.rig.now += Duration::from_millis(1);
        }
        a
    }
    fn command(&mut self, kind: CommandKind) -> Option<bool> {
        self.send(Message::Command(Command { kind }));
        self.drain().iter().find_map(|m| match m {
            Message::CommandAck(a) if a.kind == kind => Some(a.is_accepted()),
            _ => None,
        })
    }
}

#[test]
fn keyed_vehicle_refuses_unauthenticated_and_replayed_frames_and_counts_them() {
    let mut k = KeyedRig::new();
    // Downgrade: unauthenticated setpoints for 200 ms, then an unauthenticated arm and kill.
    for i in 0..10u8 {
        k.inject(&frame(&Message::Setpoint(k.rig.setpoint), i));
    }
    for (i, kind) in [CommandKind::Arm, CommandKind::Kill]
        .into_iter()
        .enumerate()
    {
        k.inject(&frame(&Message::Command(Command { kind }), 10 + i as u8));
    }
    assert!(
        k.drain().is_empty(),
        "no ack for an unauthenticated command"
    );
    assert_eq!(k.rig.node.arm_state(), ArmState::Disarmed);
    let s = *k.rig.node.link_stats();
    assert_eq!((s.downgrades, s.frames, s.crc_errors), (12, 0, 0));
    assert_eq!(k.rig.node.counters().setpoints, 0);

    // Authenticated: setpoints, arm, hover.
    k.run(100);
    assert_eq!(k.command(CommandKind::Arm), Some(true));
    let arm_frame = k.captured.last().expect("sent").1.clone();
    assert!(hovering(&k.run(200)));
    // A manoeuvre, captured.
    let manoeuvre_from = k.captured.len();
    k.rig.setpoint.theta_d = 0.3;
    k.run(200);
    let manoeuvre: Vec<Vec<u8>> = k.captured[manoeuvre_from..]
        .iter()
        .map(|(_, b)| b.clone())
        .collect();
    assert!(manoeuvre.len() >= 10);
    k.rig.setpoint.theta_d = 0.05;
    k.run(100);
    assert_eq!(k.command(CommandKind::Land), Some(true));
    assert_eq!(k.command(CommandKind::Disarm), Some(true));
    assert_eq!(k.rig.node.arm_state(), ArmState::Disarmed);

    // Replays: the captured arm after the disarm, and the manoeuvre: refused, counted, not lost.
    let before = *k.rig.node.link_stats();
    let setpoints = k.rig.node.counters().setpoints;
    k.inject(&arm_frame);
    assert!(k.drain().is_empty(), "a replayed arm is not acked");
    assert_eq!(k.rig.node.arm_state(), ArmState::Disarmed);
    for f in &manoeuvre {
        k.inject(f);
    }
    let after = *k.rig.node.link_stats();
    assert_eq!(after.replays - before.replays, 1 + manoeuvre.len() as u64);
    assert_eq!(after.frames, before.frames);
    assert_eq!(after.lost, before.lost);
    assert_eq!(after.mac_failures, 0);
    assert_eq!(k.rig.node.counters().setpoints, setpoints);
    // The telemetry the ground decoded came authenticated, none refused.
    assert!(k.rx.stats().frames > 10);
    assert_eq!(
        (
            k.rx.stats().mac_failures,
            k.rx.stats().replays,
            k.rx.stats().downgrades
        ),
        (0, 0, 0)
    );
}
