//! The ground's failsafe behaviour on virtual time (issue 10, ground side): the vehicle-link state,
//! flying blind, refusals, the Land command, tracking-error and geofence aborts, attaching to an
//! airborne vehicle.

use core::time::Duration;

use ground::station::{AttachMode, MissionPhase, StationConfig, StationEvent};
use ground::vehicle_link::LinkState;
use nalgebra::Vector3;
use protocol::{AckStatus, ArmState, CommandKind, Message, PreflightCheck, RefusalReason};

mod rig;
use rig::{Rig, ms};

fn events(rig: &mut Rig) -> Vec<StationEvent> {
    std::iter::from_fn(|| rig.st.poll_event())
        .filter(|e| !matches!(e, StationEvent::Telemetry { .. }))
        .collect()
}

fn commands(rig: &Rig, kind: CommandKind) -> Vec<Duration> {
    rig.sent
        .iter()
        .filter(|(_, m)| matches!(m, Message::Command(c) if c.kind == kind))
        .map(|(t, _)| *t)
        .collect()
}

fn link_changes(ev: &[StationEvent]) -> Vec<(Duration, LinkState)> {
    ev.iter()
        .filter_map(|e| match e {
            StationEvent::Link { at, to, .. } => Some((*at, *to)),
            _ => None,
        })
        .collect()
}

fn warnings(ev: &[StationEvent]) -> Vec<&'static str> {
    ev.iter()
        .filter_map(|e| match e {
            StationEvent::Warning { message, .. } => Some(*message),
            _ => None,
        })
        .collect()
}

/// A pose stream frozen while the vehicle hovers: the scripted vehicle sits on the hover reference
/// with 0.1 mm of mocap noise, then its poses repeat bit for bit, as a frozen tracker's would. With the filter's `frozen_run` on, the
/// 20th identical pose is a pose loss, warned once, and the station withholds setpoints at once
/// (the vehicle's own failsafe then holds).
#[test]
fn a_pose_stream_frozen_while_hovering_withholds_setpoints_with_a_warning() {
    let mut rig = Rig::with_filter(
        StationConfig::default(),
        "hover",
        ground::pose_filter::PoseFilterParams::default(),
    );
    rig.jitter_m = 1e-4;
    rig.run_until(ms(10_000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    assert_eq!(rig.st.pose_filter_stats().frozen_runs, 0);
    let flowing = rig.setpoint_times().len();
    (rig.jitter_m, rig.follow) = (0.0, false);
    rig.run_until(ms(20_000));
    let ev = events(&mut rig);
    let frozen: Vec<_> = warnings(&ev)
        .into_iter()
        .filter(|w| w.starts_with("pose stream frozen"))
        .collect();
    assert_eq!(frozen.len(), 1, "{:?}", warnings(&ev));
    let s = rig.st.pose_filter_stats();
    assert_eq!(s.frozen_runs, 1, "{s:?}");
    // The 20th repeat comes 0.2 s after the freeze: setpoints stop within one frame period of it.
    let t = rig.setpoint_times();
    assert!(t.len() > flowing, "setpoints went out before the freeze");
    let last = *t.last().expect("setpoints");
    assert!(
        (ms(10_180)..=ms(10_230)).contains(&last),
        "last setpoint at {last:?}"
    );
}

#[test]
fn the_link_goes_degraded_then_lost_and_flying_blind_aborts_to_land() {
    let mut rig = Rig::new(StationConfig::default(), "paper-18");
    rig.run_until(ms(2000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    assert_eq!(rig.st.link_state(), LinkState::Connected);
    let ev = events(&mut rig);
    // The first telemetry (t = 5 ms) connects.
    assert_eq!(link_changes(&ev), [(ms(5), LinkState::Connected)]);
    // Telemetry stops after the frame at 1985 ms (commands are still acknowledged).
    rig.telemetry_on = false;
    rig.run_until(ms(6900));
    let ev = events(&mut rig);
    // Degraded 500 ms after the last telemetry; lost 2 s after the last frame heard (the telemetry).
    assert_eq!(
        link_changes(&ev),
        [(ms(2486), LinkState::Degraded), (ms(3986), LinkState::Lost)]
    );
    assert_eq!(
        rig.st.phase(),
        MissionPhase::Flying,
        "5 s of blindness allowed"
    );
    rig.run_until(ms(7000));
    // 5 s after the last telemetry the mission aborts to land, with the vehicle's Land command.
    assert_eq!(rig.st.phase(), MissionPhase::Landing);
    let ev = events(&mut rig);
    assert_eq!(
        warnings(&ev),
        ["flying blind: no telemetry from the vehicle"]
    );
    let land = commands(&rig, CommandKind::Land);
    assert_eq!(land, [ms(6986)]);
    // The Land ack is a frame heard: degraded again.
    assert_eq!(link_changes(&ev), [(ms(6986), LinkState::Degraded)]);
    rig.run_until(ms(14_000));
    // It lands, and the mission ends aborted (exit 1), not done.
    assert_eq!(rig.st.phase(), MissionPhase::Aborted);
    assert_eq!(
        rig.st.abort_reason(),
        Some("flying blind: no telemetry from the vehicle")
    );
    let s = rig.st.link_state_stats();
    assert_eq!((s.degraded, s.lost), (2, 2));
    // Blind from the last telemetry (1985 ms) to the touchdown disarm: measured 6935 ms.
    assert_eq!(s.longest_blind_ms, 6935);
}

/// A refusal that passes by itself (here: setpoints not heard, as after a loss burst at the arm)
/// is answered with the arm again after the pre-arm setpoints, three times, then ends the mission
/// as any refusal; accepted on a retry, the mission flies.
#[test]
fn a_transient_arm_refusal_is_retried_three_times_after_the_pre_arm_setpoints() {
    let mut rig = Rig::new(StationConfig::default(), "hover");
    rig.refuse = Some(CommandKind::Arm);
    rig.refuse_with = RefusalReason::StaleSetpoints;
    rig.run_until(ms(3000));
    let arms = commands(&rig, CommandKind::Arm);
    assert_eq!(
        arms.len(),
        1 + ground::station::ARM_RETRIES as usize,
        "{arms:?}"
    );
    // Each retry one pre-arm (300 ms) after the refusal, which comes back at once here.
    assert!(
        arms.windows(2)
            .all(|w| w[1] - w[0] >= ms(300) && w[1] - w[0] <= ms(320)),
        "{arms:?}"
    );
    assert_eq!(rig.st.phase(), MissionPhase::Aborted);
    assert_eq!(rig.st.stats().commands_refused, 4);
    assert_eq!(rig.st.abort_reason(), Some("arm refused by the vehicle"));

    // Refused once, accepted on the retry: flying.
    let mut rig = Rig::new(StationConfig::default(), "hover");
    rig.refuse = Some(CommandKind::Arm);
    rig.refuse_with = RefusalReason::Preflight(PreflightCheck::LoopOverrun);
    while commands(&rig, CommandKind::Arm).is_empty() {
        let t = rig.now + ms(1);
        rig.run_until(t);
    }
    rig.refuse = None;
    rig.run_until(ms(3000));
    assert_eq!(commands(&rig, CommandKind::Arm).len(), 2);
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
}

#[test]
fn an_arm_refusal_stops_the_resends_and_aborts_with_its_reason() {
    let mut rig = Rig::new(StationConfig::default(), "hover");
    rig.refuse = Some(CommandKind::Arm);
    let gyro = RefusalReason::Preflight(PreflightCheck::GyroNotCalibrated);
    rig.refuse_with = gyro;
    rig.run_until(ms(3000));
    assert_eq!(
        commands(&rig, CommandKind::Arm).len(),
        1,
        "one send, no resends"
    );
    assert_eq!(rig.st.phase(), MissionPhase::Aborted);
    assert_eq!(rig.st.stats().commands_refused, 1);
    // The reason reaches the station: the event the daemon logs at WARN, and the exit line's.
    assert_eq!(rig.st.refusal(), Some((CommandKind::Arm, gyro)));
    assert_eq!(rig.st.abort_reason(), Some("arm refused by the vehicle"));
    assert_eq!(gyro.to_string(), "pre-flight failed: gyro not calibrated");
    let ev = events(&mut rig);
    assert!(
        ev.contains(&StationEvent::Ack {
            kind: CommandKind::Arm,
            status: AckStatus::Refused(gyro),
        }),
        "{ev:?}"
    );
    assert!(ev.iter().any(|e| matches!(
        e,
        StationEvent::Phase {
            phase: MissionPhase::Aborted,
            reason: "arm refused by the vehicle",
            ..
        }
    )));
    // Nothing more is commanded.
    let n = rig.sent.len();
    rig.run_until(ms(4000));
    assert!(
        rig.sent[n..]
            .iter()
            .all(|(_, m)| matches!(m, Message::Heartbeat(_)))
    );
}

/// An old vehicle's refusal (status 0, no reason) is still a refusal: one send, aborted.
#[test]
fn a_refusal_without_a_reason_is_still_an_answer() {
    let mut rig = Rig::new(StationConfig::default(), "hover");
    rig.refuse = Some(CommandKind::Arm);
    rig.run_until(ms(3000));
    assert_eq!(commands(&rig, CommandKind::Arm).len(), 1);
    assert_eq!(rig.st.phase(), MissionPhase::Aborted);
    assert_eq!(
        rig.st.refusal(),
        Some((CommandKind::Arm, RefusalReason::Unspecified))
    );
}

#[test]
fn a_refused_land_goes_on_with_the_grounds_descent() {
    let mut rig = Rig::new(StationConfig::default(), "hover");
    rig.run_until(ms(6000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    rig.refuse = Some(CommandKind::Land);
    rig.st.request_land(rig.now);
    rig.run_until(ms(12_000));
    assert_eq!(commands(&rig, CommandKind::Land).len(), 1);
    assert_eq!(rig.st.stats().commands_refused, 1);
    assert_eq!(rig.st.phase(), MissionPhase::Done);
    assert_eq!(commands(&rig, CommandKind::Disarm).len(), 1);
}

#[test]
fn landing_uses_the_vehicles_land_command_and_follows_its_descent() {
    let cfg = StationConfig {
        duration: Some(8.0),
        ..StationConfig::default()
    };
    let mut rig = Rig::new(cfg, "hover");
    rig.run_until(ms(8400));
    assert_eq!(rig.st.phase(), MissionPhase::Landing);
    let land = commands(&rig, CommandKind::Land);
    assert_eq!(land.len(), 1, "{land:?}");
    // The vehicle is landing: the reference's height is the vehicle's own, no z error builds up.
    rig.run_until(ms(8800));
    let (e, r) = (rig.st.estimate().pos, rig.st.reference());
    assert!(-e.z > 0.1, "still in the air: {}", e.z);
    assert!((e.z - r.z[0]).abs() < 1e-3, "{} vs {}", e.z, r.z[0]);
    rig.run_until(ms(12_000));
    assert_eq!(rig.st.phase(), MissionPhase::Done);
}

#[test]
fn a_vehicle_that_starts_landing_by_itself_is_followed_down() {
    let mut rig = Rig::new(StationConfig::default(), "hover");
    rig.run_until(ms(3000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    rig.arm = ArmState::Landing;
    rig.run_until(ms(3100));
    assert_eq!(rig.st.phase(), MissionPhase::Landing);
}

#[test]
fn a_vehicle_running_away_aborts_long_before_ten_metres_and_never_ends_done() {
    let mut rig = Rig::new(StationConfig::default(), "paper-18");
    rig.run_until(ms(3000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    // The vehicle no longer follows (a flip, a stuck rotor) and runs away at 2 m/s.
    rig.follow = false;
    let start = rig.pos;
    while rig.st.phase() == MissionPhase::Flying && rig.now < ms(8000) {
        rig.pos.x += 0.02;
        let t = rig.now + ms(10);
        rig.run_until(t);
    }
    assert_eq!(rig.st.phase(), MissionPhase::Landing);
    assert_eq!(
        rig.st.abort_reason(),
        Some("tracking error above mission.max_tracking_error_m")
    );
    // Measured: aborted 3.00 m away (the 2 m limit against a moving reference, then 0.5 s of hold at 2 m/s).
    let away = rig.pos.x - start.x;
    assert!((2.9..3.1).contains(&away), "aborted {away} m away");
    // Landing from where it is: the horizontal reference is the vehicle's position.
    assert!((rig.st.reference().x[0] - rig.pos.x).abs() < 0.05);
    rig.follow = true;
    rig.run_until(rig.now + ms(8000));
    assert_eq!(rig.st.phase(), MissionPhase::Aborted);
}

#[test]
fn a_drift_during_a_vehicle_failsafe_is_flown_back_not_aborted() {
    let mut rig = Rig::new(StationConfig::default(), "paper-18");
    rig.run_until(ms(3000));
    // The vehicle levels (its failsafe) and drifts 4 m; then it follows again and flies back over 5 s.
    rig.failsafe = protocol::FailsafeState::LevelDescend;
    rig.follow = false;
    while rig.now < ms(4000) {
        rig.pos.x += 0.04;
        let t = rig.now + ms(10);
        rig.run_until(t);
    }
    rig.failsafe = protocol::FailsafeState::Nominal;
    rig.run_until(ms(9000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    assert_eq!(rig.st.abort_reason(), None);
    // Still 4 m off (the last fresh pose; the stream then repeats it) 10 s after the failsafe ended
    // (last seen at 4004 ms), plus the 0.5 s hold: that is no longer a recovery.
    rig.run_until(ms(14_400));
    assert_eq!(rig.st.abort_reason(), None);
    rig.run_until(ms(14_600));
    assert_eq!(
        rig.st.abort_reason(),
        Some("tracking error above mission.max_tracking_error_m")
    );
}

#[test]
fn leaving_the_geofence_aborts_to_land() {
    let cfg = StationConfig {
        geofence_height: 0.3,
        ..StationConfig::default()
    };
    let mut rig = Rig::new(cfg, "hover");
    rig.run_until(ms(8000));
    assert_eq!(rig.st.abort_reason(), Some("outside the geofence"));
    assert_eq!(rig.st.phase(), MissionPhase::Aborted);
    assert_eq!(commands(&rig, CommandKind::Land).len(), 1);
}

/// A rig whose vehicle is armed and hovering at (3, 2, −1.5) before the ground starts.
fn airborne(on_attach: AttachMode) -> Rig {
    let cfg = StationConfig {
        on_attach,
        ..StationConfig::default()
    };
    let mut rig = Rig::new(cfg, "paper-18");
    rig.arm = ArmState::Armed;
    rig.pos = Vector3::new(3.0, 2.0, -1.5);
    rig.follow = false;
    rig
}

#[test]
fn nothing_is_sent_before_the_vehicle_is_heard() {
    let mut rig = Rig::new(StationConfig::default(), "hover");
    rig.telemetry_on = false;
    rig.run_until(ms(2000));
    assert_eq!(rig.st.phase(), MissionPhase::Arming);
    assert!(
        rig.sent
            .iter()
            .all(|(_, m)| matches!(m, Message::Heartbeat(_))),
        "only heartbeats"
    );
    let ev = events(&mut rig);
    assert_eq!(
        warnings(&ev),
        ["waiting for the vehicle's telemetry before sending anything"]
    );
    // Heard: the pre-arm setpoints start then, and the arm 300 ms later.
    rig.telemetry_on = true;
    rig.run_until(ms(3000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    let arm = commands(&rig, CommandKind::Arm);
    assert_eq!(arm.len(), 1);
    assert!(arm[0] >= ms(2005 + 300), "{arm:?}");
}

#[test]
fn attaching_to_an_airborne_vehicle_lands_it_from_where_it_is() {
    let mut rig = airborne(AttachMode::Land);
    rig.run_until(ms(1000));
    assert!(rig.st.attached());
    assert!(commands(&rig, CommandKind::Arm).is_empty(), "never arms");
    assert_eq!(commands(&rig, CommandKind::Land).len(), 1);
    assert_eq!(rig.st.phase(), MissionPhase::Landing);
    // Every setpoint aimed at where the vehicle is, never at the take-off point.
    let r = rig.st.reference();
    assert!(
        (r.x[0] - 3.0).abs() < 1e-6 && (r.y[0] - 2.0).abs() < 1e-6,
        "{r:?}"
    );
    let ev = events(&mut rig);
    assert!(
        warnings(&ev)
            .contains(&"attached to a vehicle that was already armed: holding where it is")
    );
}

#[test]
fn attach_hold_holds_until_told_to_land() {
    let mut rig = airborne(AttachMode::Hold);
    rig.run_until(ms(5000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    assert!(rig.st.mission_time(rig.now).is_none(), "no mission flown");
    let r = rig.st.reference();
    assert_eq!([r.x[0], r.y[0], r.z[0]], [3.0, 2.0, -1.5]);
    assert!(commands(&rig, CommandKind::Arm).is_empty());
    assert!(commands(&rig, CommandKind::Land).is_empty());
    rig.st.request_land(rig.now);
    assert_eq!(rig.st.phase(), MissionPhase::Landing);
}

#[test]
fn attach_resume_flies_to_the_start_then_the_mission() {
    let mut rig = airborne(AttachMode::Resume);
    rig.run_until(ms(15));
    assert!(rig.st.attached());
    // From here on the vehicle follows the reference.
    rig.follow = true;
    rig.run_until(ms(1000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    assert!(rig.st.mission_time(rig.now).is_none());
    // paper-18 starts at the origin on the floor: 3.9 m at 0.3 m/s is 13 s of transfer.
    rig.run_until(ms(16_000));
    let mt = rig.st.mission_time(rig.now).expect("mission started");
    assert!((1.5..3.5).contains(&mt), "mission time {mt}");
    assert!(commands(&rig, CommandKind::Arm).is_empty());
}

#[test]
fn one_mocap_frame_a_metre_off_is_rejected_and_counted() {
    let mut rig = Rig::new(StationConfig::default(), "paper-18");
    rig.run_until(ms(3000));
    let u_before = rig.st.output().u_tilde;
    // The next pose is 1 m off; the rig's following poses are on the vehicle again.
    let glitch = rig.pos + Vector3::new(1.0, 0.0, 0.0);
    rig.st.handle_pose(
        ground::pose_filter::PoseMeasurement {
            pos: glitch,
            psi: 0.0,
            captured_at: rig.now + ms(5),
        },
        rig.now + ms(5),
    );
    let est = rig.st.estimate().pos;
    assert!((est - rig.pos).norm() < 0.01, "estimate moved to {est:?}");
    assert!((rig.st.output().u_tilde - u_before).abs() < 0.5);
    rig.run_until(ms(4000));
    assert_eq!(rig.st.pose_filter_stats().gated, 1);
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
}

#[test]
fn a_frozen_mocap_stream_in_flight_is_not_fresh_and_setpoints_stop() {
    let mut rig = Rig::new(StationConfig::default(), "paper-18");
    rig.run_until(ms(3000));
    let before = rig.setpoint_times().len();
    // The stream repeats the last pose for 2 s.
    rig.follow = false;
    rig.run_until(ms(5000));
    let during = rig.setpoint_times().len() - before;
    // 200 ms of pose timeout: about 10 frames, then none (measured 10).
    assert!(
        (9..=11).contains(&during),
        "{during} setpoints on a frozen pose"
    );
    assert!(rig.st.pose_filter_stats().repeated >= 199);
}
