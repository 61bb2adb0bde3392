//! The bridge on virtual time: a real `Station`, a scripted vehicle speaking the real radio protocol,
//! and a GCS whose messages go through rust-mavlink's encoder and parser as bytes.

use core::time::Duration;

use mavlink::MavHeader;
use mavlink::dialects::common::*;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use protocol::{
    ArmState, CommandAck, CommandKind, Decoder, FailsafeState, LinkCounters, Message,
    PreflightCheck, RefusalReason, Sender, Telemetry,
};

use super::commands::StationRequest;
use super::*;
use crate::config::Config;
use crate::law::GroundLaw;
use crate::pose_filter::{PoseFilter, PoseMeasurement};
use crate::scenario::Scenario;
use crate::station::{MissionPhase, Station};

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

/// 0.5 m up by mission time 1 s, down again by 3 s.
const SCENARIO: &str = r#"
name = "bridge"
duration_s = 3.0
[reference.x]
type = "const"
value = 0.0
[reference.y]
type = "const"
value = 0.0
[reference.psi]
type = "const"
value = 0.0
[reference.z]
type = "product"
factors = [{ type = "const", value = -0.5 }, { type = "gate", t1 = 0.5, t2 = 2.5, p1 = 8.0, p2 = 8.0 }]
"#;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

/// Station + bridge + a vehicle that acks every command, reports its state at 10 Hz and sits on the
/// reference; everything the bridge sends is kept, decoded from bytes.
struct Rig {
    st: Station,
    bridge: Bridge,
    now: Duration,
    arm: ArmState,
    failsafe: FailsafeState,
    attitude: [f32; 3],
    rates: [f32; 3],
    vehicle_tx: Sender,
    vehicle_rx: Decoder,
    commands: Vec<(Duration, CommandKind)>,
    /// Everything the GCS heard: (when, message).
    heard: Vec<(Duration, MavHeader, MavMessage)>,
    telemetry_on: bool,
    uplink_received: u16,
    /// A command the vehicle refuses, with the reason its ack gives.
    refuse: Option<(CommandKind, RefusalReason)>,
}

impl Rig {
    /// A ground with the bridge on, configured as `ground --mavlink …` (`arm` as given).
    fn new(arm: ArmAuthority) -> Self {
        let mut cfg = Config::default();
        cfg.mavlink.url = Some("udp:127.0.0.1:14550".into());
        cfg.mavlink.arm = arm;
        cfg.mission.duration_s = Some(3.0);
        cfg.validate().expect("valid config");
        // This scripted vehicle does not answer the trajectory preview's chunks: without the
        // upload, the arm goes after the pre-arm wait as the stream counts below assume.
        let station_cfg = crate::station::StationConfig {
            preview: false,
            ..cfg.station()
        };
        let st = Station::new(
            station_cfg,
            Scenario::from_toml_str(SCENARIO).expect("scenario"),
            GroundLaw::new(cfg.gains),
            PoseFilter::new(cfg.filter),
        );
        let bridge = Bridge::new(
            BridgeConfig {
                gcs_arms: cfg.mavlink.gcs_arms(),
                touchdown_height: cfg.mission.touchdown_height_m,
                ..BridgeConfig::default()
            },
            params::ParamTable::new(&cfg.gains, &cfg.mission),
        );
        Self {
            st,
            bridge,
            now: Duration::ZERO,
            arm: ArmState::Disarmed,
            failsafe: FailsafeState::Nominal,
            attitude: [0.01, -0.02, 0.3],
            rates: [0.1, 0.2, -0.3],
            vehicle_tx: Sender::new(),
            vehicle_rx: Decoder::new(),
            commands: Vec::new(),
            heard: Vec::new(),
            telemetry_on: true,
            uplink_received: 0,
            refuse: None,
        }
    }

    fn reply(&mut self, msg: Message) {
        let mut b = [0u8; protocol::MAX_FRAME_LEN];
        let n = self.vehicle_tx.encode_next(&msg, &mut b).expect("encode");
        self.st.handle_bytes(&b[..n], self.now);
    }

    /// The GCS sends `msg` (as bytes through rust-mavlink); returns the request the bridge made.
    fn gcs(&mut self, msg: MavMessage) -> Option<StationRequest> {
        let mut bytes = Vec::new();
        codec::encode(GCS, &msg, &mut bytes);
        let mut req = None;
        for (h, m) in codec::decode_datagram(&bytes) {
            let view = StationView::of(&self.st, self.now);
            if let Some(r) = self.bridge.handle_message(&h, &m, &view, self.now) {
                r.apply(&mut self.st, self.now);
                req = Some(r);
            }
        }
        self.pass();
        req
    }

    fn pass(&mut self) {
        self.bridge
            .update(&StationView::of(&self.st, self.now), self.now);
        while let Some((h, m)) = self.bridge.poll_transmit() {
            let mut bytes = Vec::new();
            codec::encode(h, &m, &mut bytes);
            let mut got = codec::decode_datagram(&bytes);
            assert_eq!(got.len(), 1, "one frame per message");
            let (h, m) = got.remove(0);
            self.heard.push((self.now, h, m));
        }
    }

    fn run_until(&mut self, t: Duration) {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        while self.now < t {
            self.now += ms(1);
            if self.now.as_millis().is_multiple_of(10) {
                let r = self.st.reference();
                let mut pos = Vector3::new(r.x[0], r.y[0], r.z[0]);
                if self.arm == ArmState::Landing {
                    // Landing, the vehicle's own descent loop sets the vertical (0.3 m/s here).
                    pos.z = (self.st.estimate().pos.z + 0.003).min(0.0);
                }
                let meas = PoseMeasurement {
                    pos,
                    psi: 0.0,
                    captured_at: self.now,
                };
                self.st.handle_pose(meas, self.now);
            }
            while let Some(n) = self.st.poll_transmit(self.now, &mut buf) {
                let mut frames = Vec::new();
                self.vehicle_rx.feed(&buf[..n], |f| frames.push(f));
                for f in frames {
                    self.uplink_received = self.uplink_received.wrapping_add(1);
                    if let Message::Command(c) = f.message {
                        self.commands.push((self.now, c.kind));
                        if let Some((kind, reason)) = self.refuse
                            && kind == c.kind
                        {
                            self.reply(Message::CommandAck(CommandAck::refused(kind, reason)));
                            continue;
                        }
                        self.arm = match c.kind {
                            CommandKind::Arm => ArmState::Armed,
                            CommandKind::Disarm => ArmState::Disarmed,
                            CommandKind::Kill => ArmState::Killed,
                            CommandKind::Land => ArmState::Landing,
                        };
                        self.reply(Message::CommandAck(CommandAck::accepted(c.kind)));
                    }
                }
            }
            if self.telemetry_on && self.now.as_millis() % 100 == 5 {
                let tm = Telemetry {
                    attitude_rad: self.attitude,
                    rates_rad_s: self.rates,
                    beta3: [0.0; 2],
                    pwm_duty: [0.5; 4],
                    arm: self.arm,
                    failsafe: self.failsafe,
                    link: LinkCounters {
                        received: self.uplink_received,
                        ..LinkCounters::default()
                    },
                    echo: None,
                };
                self.reply(Message::Telemetry(tm));
            }
            self.pass();
        }
    }

    fn acks(&self, cmd: MavCmd) -> Vec<MavResult> {
        self.heard
            .iter()
            .filter_map(|(_, _, m)| match m {
                MavMessage::COMMAND_ACK(a) if a.command == cmd => Some(a.result),
                _ => None,
            })
            .collect()
    }

    fn texts(&self) -> Vec<(MavSeverity, String)> {
        self.heard
            .iter()
            .filter_map(|(_, _, m)| match m {
                MavMessage::STATUSTEXT(t) => {
                    Some((t.severity, t.text.to_str().expect("utf8").to_owned()))
                }
                _ => None,
            })
            .collect()
    }

    fn count(&self, f: impl Fn(&MavMessage) -> bool, from: Duration, to: Duration) -> usize {
        self.heard
            .iter()
            .filter(|(t, _, m)| *t >= from && *t < to && f(m))
            .count()
    }

    fn last_heartbeat(&self) -> HEARTBEAT_DATA {
        self.heard
            .iter()
            .rev()
            .find_map(|(_, _, m)| match m {
                MavMessage::HEARTBEAT(h) => Some(h.clone()),
                _ => None,
            })
            .expect("a heartbeat")
    }
}

fn arm_disarm(arm: bool, force: bool) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: if arm { 1.0 } else { 0.0 },
        param2: if force { 21196.0 } else { 0.0 },
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::default()
    })
}

fn land() -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_NAV_LAND,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::default()
    })
}

use MavResult::*;

#[test]
fn a_gcs_arm_starts_the_mission_through_the_acked_command_path_and_land_lands_it() {
    let mut rig = Rig::new(ArmAuthority::Gcs);
    rig.run_until(ms(2000));
    // Pose for 2 s and a vehicle on the radio, but nobody armed: the ground waits.
    assert_eq!(rig.st.phase(), MissionPhase::Arming);
    assert!(rig.commands.is_empty(), "{:?}", rig.commands);
    assert_eq!(
        rig.last_heartbeat().system_status,
        MavState::MAV_STATE_STANDBY
    );
    assert!(
        !rig.last_heartbeat()
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert!(
        rig.texts()
            .iter()
            .any(|(_, t)| t == "Ready to arm: arming starts the mission")
    );

    let at = rig.now;
    assert_eq!(
        rig.gcs(arm_disarm(true, false)),
        Some(StationRequest::Start)
    );
    assert_eq!(
        rig.acks(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        [MAV_RESULT_IN_PROGRESS]
    );
    // A GCS retry while it is under way gets the same answer and no second request.
    assert_eq!(rig.gcs(arm_disarm(true, false)), None);
    rig.run_until(at + ms(1000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    // The arm went over the radio once, after the 300 ms of pre-arm setpoints.
    let arms: Vec<_> = rig
        .commands
        .iter()
        .filter(|c| c.1 == CommandKind::Arm)
        .collect();
    assert_eq!(arms.len(), 1, "{:?}", rig.commands);
    assert_eq!(arms[0].0, at + ms(300));
    assert_eq!(
        rig.acks(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        [
            MAV_RESULT_IN_PROGRESS,
            MAV_RESULT_IN_PROGRESS,
            MAV_RESULT_ACCEPTED
        ]
    );
    let hb = rig.last_heartbeat();
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!(hb.system_status, MavState::MAV_STATE_ACTIVE);
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(hb.custom_mode, u32::from(MissionPhase::Flying.code()));

    // Airborne: a plain disarm is refused, nothing reaches the vehicle.
    rig.run_until(at + ms(2000));
    assert!(-rig.st.estimate().pos.z > 0.3, "{:?}", rig.st.estimate());
    assert_eq!(rig.gcs(arm_disarm(false, false)), None);
    assert_eq!(
        rig.acks(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM).last(),
        Some(&MAV_RESULT_DENIED)
    );
    assert_eq!(rig.st.phase(), MissionPhase::Flying);

    // Land: the reference descends, the ground disarms on touchdown, the mission ends done.
    assert_eq!(rig.gcs(land()), Some(StationRequest::Land));
    assert_eq!(rig.st.phase(), MissionPhase::Landing);
    assert_eq!(rig.acks(MavCmd::MAV_CMD_NAV_LAND), [MAV_RESULT_ACCEPTED]);
    let landed_from = rig.now;
    rig.run_until(landed_from + ms(5000));
    assert_eq!(rig.st.phase(), MissionPhase::Done);
    assert_eq!(rig.commands.last().map(|c| c.1), Some(CommandKind::Disarm));
    // The mission was 3 s long: it landed on the GCS's command, not at the end of the scenario.
    assert!(landed_from < at + ms(300 + 3000));
    assert!(rig.texts().iter().any(|(_, t)| t == "Mission: landing"));
}

#[test]
fn a_refusal_and_the_abort_reach_the_gcs_with_their_reasons() {
    let mut rig = Rig::new(ArmAuthority::Auto);
    rig.refuse = Some((
        CommandKind::Arm,
        RefusalReason::Preflight(PreflightCheck::GyroNotStill),
    ));
    rig.run_until(ms(1500));
    assert_eq!(rig.st.phase(), MissionPhase::Aborted);
    let texts = rig.texts();
    assert!(
        texts.contains(&(
            MavSeverity::MAV_SEVERITY_WARNING,
            "Arm refused: pre-flight failed: gyro not still".into()
        )),
        "{texts:?}"
    );
    assert!(
        texts.contains(&(
            MavSeverity::MAV_SEVERITY_CRITICAL,
            "Mission aborted: arm refused by the vehicle".into()
        )),
        "{texts:?}"
    );
    // Said once, not on every pass, and before the abort it causes.
    let at = |needle: &str| texts.iter().position(|(_, t)| t.starts_with(needle));
    assert_eq!(
        texts
            .iter()
            .filter(|(_, t)| t.starts_with("Arm refused"))
            .count(),
        1
    );
    assert!(at("Arm refused") < at("Mission aborted"), "{texts:?}");
}

#[test]
fn kill_is_the_forced_disarm_and_waits_for_the_vehicles_ack() {
    let mut rig = Rig::new(ArmAuthority::Auto);
    rig.run_until(ms(1500));
    // `arm = "auto"`: the ground armed by itself.
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    assert_eq!(rig.gcs(arm_disarm(false, true)), Some(StationRequest::Kill));
    assert_eq!(
        rig.acks(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        [MAV_RESULT_IN_PROGRESS]
    );
    rig.run_until(rig.now + ms(50));
    assert_eq!(rig.commands.last().map(|c| c.1), Some(CommandKind::Kill));
    assert_eq!(rig.st.phase(), MissionPhase::Done);
    assert_eq!(
        rig.acks(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        [MAV_RESULT_IN_PROGRESS, MAV_RESULT_ACCEPTED]
    );
    rig.run_until(rig.now + ms(1100));
    assert!(rig.texts().contains(&(
        MavSeverity::MAV_SEVERITY_EMERGENCY,
        "Motors killed (latched until disarm)".into()
    )));
    assert_eq!(
        rig.last_heartbeat().system_status,
        MavState::MAV_STATE_FLIGHT_TERMINATION
    );
}

#[test]
fn refusals_say_why_and_foreign_or_unknown_commands_are_handled() {
    let mut rig = Rig::new(ArmAuthority::Gcs);
    rig.run_until(ms(5));
    // No pose yet.
    assert_eq!(rig.gcs(arm_disarm(true, false)), None);
    assert_eq!(
        rig.acks(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        [MAV_RESULT_TEMPORARILY_REJECTED]
    );
    assert!(rig.texts().iter().any(|(_, t)| t.contains("no pose")));
    rig.run_until(ms(500));
    // Land on the ground.
    assert_eq!(rig.gcs(land()), None);
    assert_eq!(rig.acks(MavCmd::MAV_CMD_NAV_LAND), [MAV_RESULT_DENIED]);
    // For another system: no answer at all.
    let before = rig.heard.len();
    let mut other = arm_disarm(true, false);
    if let MavMessage::COMMAND_LONG(c) = &mut other {
        c.target_system = 7;
    }
    assert_eq!(rig.gcs(other), None);
    assert!(
        rig.heard[before..]
            .iter()
            .all(|(_, _, m)| !matches!(m, MavMessage::COMMAND_ACK(_)))
    );
    // Unknown to the bridge.
    rig.gcs(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_NAV_TAKEOFF,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::default()
    }));
    assert_eq!(
        rig.acks(MavCmd::MAV_CMD_NAV_TAKEOFF),
        [MAV_RESULT_UNSUPPORTED]
    );
    assert_eq!(rig.st.phase(), MissionPhase::Arming);
    assert!(rig.commands.is_empty());
}

#[test]
fn a_disarm_on_the_floor_before_take_off_ends_the_run() {
    let mut rig = Rig::new(ArmAuthority::Gcs);
    rig.run_until(ms(500));
    assert_eq!(
        rig.gcs(arm_disarm(false, false)),
        Some(StationRequest::Disarm)
    );
    rig.run_until(ms(700));
    assert_eq!(rig.st.phase(), MissionPhase::Done);
    assert_eq!(
        rig.acks(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        [MAV_RESULT_IN_PROGRESS, MAV_RESULT_ACCEPTED]
    );
}

#[test]
fn streams_run_at_their_rates_and_stop_when_the_vehicle_is_silent() {
    let mut rig = Rig::new(ArmAuthority::Auto);
    rig.run_until(ms(3000));
    let (a, b) = (ms(1000), ms(3000));
    let n = |f: fn(&MavMessage) -> bool| rig.count(f, a, b);
    assert_eq!(n(|m| matches!(m, MavMessage::HEARTBEAT(_))), 2);
    assert_eq!(n(|m| matches!(m, MavMessage::SYS_STATUS(_))), 2);
    assert_eq!(n(|m| matches!(m, MavMessage::RADIO_STATUS(_))), 2);
    // One ATTITUDE per telemetry frame (10 Hz), the rest at 10 Hz.
    assert_eq!(n(|m| matches!(m, MavMessage::ATTITUDE(_))), 20);
    assert_eq!(n(|m| matches!(m, MavMessage::LOCAL_POSITION_NED(_))), 20);
    assert_eq!(n(|m| matches!(m, MavMessage::ATTITUDE_TARGET(_))), 20);
    assert_eq!(
        n(|m| matches!(m, MavMessage::POSITION_TARGET_LOCAL_NED(_))),
        20
    );
    // Sequence numbers count up by one per message.
    let seqs: Vec<u8> = rig.heard.iter().map(|(_, h, _)| h.sequence).collect();
    assert!(seqs.windows(2).all(|w| w[1] == w[0].wrapping_add(1)));
    assert!(
        rig.heard
            .iter()
            .all(|(_, h, _)| h.system_id == 1 && h.component_id == 1)
    );

    // The vehicle falls silent: after 1.5 s nothing but the STATUSTEXT that says so.
    rig.telemetry_on = false;
    let silent_from = rig.now;
    rig.run_until(silent_from + ms(4000));
    let late: Vec<_> = rig
        .heard
        .iter()
        .filter(|(t, _, _)| *t > silent_from + ms(1600))
        .map(|(_, _, m)| m.clone())
        .collect();
    assert!(
        late.iter().all(|m| matches!(m, MavMessage::STATUSTEXT(_))),
        "{late:?}"
    );
    assert!(rig.texts().contains(&(
        MavSeverity::MAV_SEVERITY_CRITICAL,
        "Vehicle telemetry lost".into()
    )));
}

#[test]
fn attitude_and_position_carry_the_vehicle_and_the_estimate_in_ned() {
    let mut rig = Rig::new(ArmAuthority::Auto);
    rig.run_until(ms(2000));
    let (_, _, att) = rig
        .heard
        .iter()
        .rev()
        .find(|(_, _, m)| matches!(m, MavMessage::ATTITUDE(_)))
        .expect("attitude")
        .clone();
    let MavMessage::ATTITUDE(att) = att else {
        unreachable!()
    };
    // Stamped when the telemetry arrived (x05 ms on this rig), angles as the vehicle sent them
    // (to the wire's 2^-13 rad), rates converted from Euler rates to body rates.
    assert_eq!(att.time_boot_ms % 100, 5);
    for (got, want) in [att.roll, att.pitch, att.yaw].iter().zip(rig.attitude) {
        assert!((got - want).abs() <= 1.0 / 16384.0, "{got} vs {want}");
    }
    let eta = rig.attitude.map(f64::from);
    let want = mapping::body_rates(eta, rig.rates.map(f64::from));
    for (got, want) in [att.rollspeed, att.pitchspeed, att.yawspeed]
        .iter()
        .zip(want)
    {
        assert!((f64::from(*got) - want).abs() < 2e-3, "{got} vs {want}");
    }
    let lp = rig
        .heard
        .iter()
        .rev()
        .find_map(|(_, _, m)| match m {
            MavMessage::LOCAL_POSITION_NED(p) => Some(p.clone()),
            _ => None,
        })
        .expect("position");
    // 1.4 s into the mission the vehicle is up at 0.5 m: z negative.
    let e = rig.st.estimate();
    assert!(lp.z < -0.1, "{lp:?}");
    assert!((f64::from(lp.z) - e.pos.z).abs() < 0.05, "{lp:?} vs {e:?}");
    let pt = rig
        .heard
        .iter()
        .rev()
        .find_map(|(_, _, m)| match m {
            MavMessage::POSITION_TARGET_LOCAL_NED(p) => Some(p.clone()),
            _ => None,
        })
        .expect("position target");
    assert_eq!(pt.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
    assert!((f64::from(pt.z) - rig.st.reference().z[0]).abs() < 0.05);
}

#[test]
fn failsafe_transitions_become_statustext_and_heartbeat_state() {
    let mut rig = Rig::new(ArmAuthority::Auto);
    rig.run_until(ms(1500));
    rig.failsafe = FailsafeState::Hold;
    rig.run_until(ms(2600));
    assert_eq!(
        rig.last_heartbeat().system_status,
        MavState::MAV_STATE_CRITICAL
    );
    assert_eq!(rig.last_heartbeat().custom_mode >> 8, 1);
    rig.failsafe = FailsafeState::LevelDescend;
    rig.run_until(ms(3700));
    assert_eq!(
        rig.last_heartbeat().system_status,
        MavState::MAV_STATE_EMERGENCY
    );
    rig.failsafe = FailsafeState::Nominal;
    rig.run_until(ms(4800));
    let fs: Vec<_> = rig
        .texts()
        .into_iter()
        .filter(|(_, t)| t.starts_with("Failsafe"))
        .collect();
    assert_eq!(
        fs,
        [
            (
                MavSeverity::MAV_SEVERITY_WARNING,
                "Failsafe: setpoints stale, holding the last".into()
            ),
            (
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Failsafe: levelling and descending".into()
            ),
            (
                MavSeverity::MAV_SEVERITY_INFO,
                "Failsafe cleared: setpoints fresh".into()
            ),
        ]
    );
}

#[test]
fn parameters_are_listed_read_and_refuse_sets_with_the_value_in_force() {
    let mut rig = Rig::new(ArmAuthority::Gcs);
    rig.run_until(ms(100));
    let from = rig.heard.len();
    rig.gcs(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    let values: Vec<PARAM_VALUE_DATA> = rig.heard[from..]
        .iter()
        .filter_map(|(_, _, m)| match m {
            MavMessage::PARAM_VALUE(p) => Some(p.clone()),
            _ => None,
        })
        .collect();
    let gains = crate::gains::GroundGains::paper();
    assert_eq!(values.len(), 26);
    assert!(
        values
            .iter()
            .enumerate()
            .all(|(i, v)| v.param_index as usize == i && v.param_count == 26)
    );
    let a41_x = values
        .iter()
        .find(|v| v.param_id.to_str() == Ok("G_A41_X"))
        .expect("G_A41_X");
    assert_eq!(a41_x.param_value, gains.a41[0] as f32);
    let from = rig.heard.len();
    rig.gcs(MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 99.0,
        target_system: 1,
        target_component: 1,
        param_id: mapping::param_id("G_A41_X"),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    let echoed: Vec<_> = rig.heard[from..]
        .iter()
        .filter_map(|(_, _, m)| match m {
            MavMessage::PARAM_VALUE(p) => Some(p.param_value),
            _ => None,
        })
        .collect();
    assert_eq!(echoed, [gains.a41[0] as f32]);
    assert!(rig.texts().iter().any(|(_, t)| t.contains("read-only")));
    let from = rig.heard.len();
    rig.gcs(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: mapping::param_id("MIS_LAND_SPD"),
    }));
    assert!(matches!(
        &rig.heard[from..],
        [(_, _, MavMessage::PARAM_VALUE(p))] if p.param_value == 0.3 && p.param_index == 24
    ));
}

#[test]
fn the_quaternion_is_the_papers_rotation_and_body_rates_are_w_times_euler_rates() {
    for &(phi, theta, psi) in &[(0.1, -0.2, 0.3), (-0.7, 0.4, 2.9), (0.0, 0.0, -3.0)] {
        let (sf, cf) = f64::sin_cos(phi);
        let (st, ct) = f64::sin_cos(theta);
        let (sp, cp) = f64::sin_cos(psi);
        // The paper's R (section 2).
        let r = Matrix3::new(
            ct * cp,
            sf * st * cp - cf * sp,
            cf * st * cp + sf * sp,
            ct * sp,
            sf * st * sp + cf * cp,
            cf * st * sp - sf * cp,
            -st,
            sf * ct,
            cf * ct,
        );
        let [w, x, y, z] = mapping::quaternion(phi, theta, psi);
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        assert!((q.to_rotation_matrix().matrix() - r).abs().max() < 1e-12);
        // Ω = W η̇, column by column: a unit rate of each Euler angle.
        let wm = Matrix3::new(1.0, 0.0, -st, 0.0, cf, ct * sf, 0.0, -sf, ct * cf);
        for k in 0..3 {
            let mut rates = [0.0; 3];
            rates[k] = 1.0;
            let got = mapping::body_rates([phi, theta, psi], rates);
            for i in 0..3 {
                assert!((got[i] - wm[(i, k)]).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn datagrams_decode_every_frame_and_skip_garbage() {
    let mut bytes = vec![0x00, 0xFD, 0x42];
    codec::encode(GCS, &land(), &mut bytes);
    bytes.extend([0xFE, 0x01]);
    codec::encode(GCS, &arm_disarm(true, false), &mut bytes);
    let got = codec::decode_datagram(&bytes);
    assert_eq!(got.len(), 2, "{got:?}");
    assert!(matches!(&got[1].1, MavMessage::COMMAND_LONG(c) if c.param1 == 1.0));
    // A corrupted frame (CRC) is dropped, a truncated one too; neither panics nor loops.
    let mut bad = Vec::new();
    codec::encode(GCS, &land(), &mut bad);
    let n = bad.len();
    bad[n - 1] ^= 0xFF;
    assert!(codec::decode_datagram(&bad).is_empty());
    assert!(codec::decode_datagram(&bad[..n / 2]).is_empty());
    assert!(codec::decode_datagram(&[]).is_empty());
}

#[test]
fn urls_and_system_ids_are_checked() {
    assert_eq!(
        Endpoint::parse("udp:127.0.0.1:14550"),
        Ok(Endpoint::SendTo("127.0.0.1:14550".parse().expect("addr")))
    );
    assert_eq!(
        Endpoint::parse("udpin:0.0.0.0:14551"),
        Ok(Endpoint::Listen("0.0.0.0:14551".parse().expect("addr")))
    );
    for bad in [
        "127.0.0.1:14550",
        "tcp:127.0.0.1:5760",
        "udp:nowhere",
        "udp:1.2.3.4:99999",
    ] {
        let e = Endpoint::parse(bad).expect_err(bad);
        assert!(e.contains(bad), "{e}");
    }
    let mut c = Config::default();
    c.mavlink.system_id = 0;
    assert!(c.validate().is_err());
    c.mavlink.system_id = 1;
    c.mavlink.url = Some("serial:/dev/ttyUSB0".into());
    let e = c.validate().expect_err("serial");
    assert!(e.to_string().contains("mavlink"), "{e}");
    // Off by default; on, the GCS arms unless told otherwise.
    let mut c = Config::default();
    assert!(!c.mavlink.enabled() && c.station().auto_start);
    c.mavlink.url = Some("udp:127.0.0.1:14550".into());
    assert!(!c.station().auto_start);
    let c: Config = Config::from_toml(
        "[mavlink]\nurl = \"udp:127.0.0.1:14550\"\narm = \"auto\"\n",
        std::path::Path::new("x.toml"),
    )
    .expect("parses");
    assert!(c.station().auto_start);
}
