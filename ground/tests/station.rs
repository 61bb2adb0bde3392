//! The ground station pipeline on virtual time, against a scripted vehicle that speaks the real protocol.

use core::time::Duration;

use ground::gains::GroundGains;
use ground::law::GroundLaw;
use ground::pose_filter::{PoseFilter, PoseFilterParams, PoseMeasurement};
use ground::scenario::Scenario;
use ground::station::{MissionPhase, Station, StationConfig, StationEvent};
use nalgebra::Vector3;
use protocol::{
    ArmState, CommandKind, FailsafeState, Key, LinkCounters, Message, Telemetry, encode,
};

mod rig;
use rig::{Rig, ms};

#[test]
fn setpoints_go_out_exactly_every_20_ms() {
    let mut rig = Rig::new(StationConfig::default(), "paper-18");
    rig.run_until(ms(10_000));
    let t = rig.setpoint_times();
    // First pose at 10 ms, then one frame per 20 ms to the end.
    assert!((495..=500).contains(&t.len()), "{} setpoints", t.len());
    assert!(
        t.windows(2).all(|w| w[1] - w[0] == ms(20)),
        "uneven spacing"
    );
    assert_eq!(rig.st.stats().setpoints_sent, t.len() as u64);
}

#[test]
fn arms_after_pre_arm_setpoints_then_flies_on_mission_time() {
    let mut rig = Rig::new(StationConfig::default(), "paper-18");
    rig.run_until(ms(5));
    assert_eq!(rig.st.phase(), MissionPhase::WaitPose);
    assert!(
        rig.sent
            .iter()
            .all(|(_, m)| !matches!(m, Message::Setpoint(_)))
    );
    rig.run_until(ms(200));
    assert_eq!(rig.st.phase(), MissionPhase::Arming);
    rig.run_until(ms(1000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    let arm_at = rig
        .sent
        .iter()
        .find(|(_, m)| matches!(m, Message::Command(_)))
        .map(|(t, _)| *t)
        .expect("an arm command");
    // Pre-arm: 300 ms of setpoints after the first pose (10 ms) before the arm command.
    assert!(arm_at >= ms(300), "armed at {arm_at:?}");
    let first_sp = rig.setpoint_times()[0];
    assert!(first_sp < arm_at);
    let mt = rig.st.mission_time(rig.now).expect("mission time");
    assert!(
        (mt - (rig.now - arm_at).as_secs_f64()).abs() < 0.01,
        "mission time {mt}"
    );
}

#[test]
fn commands_are_resent_until_acknowledged() {
    let cfg = StationConfig {
        command_attempts: 5,
        ..StationConfig::default()
    };
    let mut rig = Rig::new(cfg, "hover");
    // A vehicle that reports it is disarmed but never answers a command.
    rig.acks_on = false;
    rig.run_until(ms(2000));
    let arms: Vec<Duration> = rig
        .sent
        .iter()
        .filter(|(_, m)| matches!(m, Message::Command(c) if c.kind == CommandKind::Arm))
        .map(|(t, _)| *t)
        .collect();
    // No ack: 5 sends 100 ms apart, then the mission gives up.
    assert_eq!(arms.len(), 5);
    assert!(arms.windows(2).all(|w| w[1] - w[0] == ms(100)));
    assert_eq!(rig.st.phase(), MissionPhase::Aborted);
}

#[test]
fn integrators_freeze_while_the_vehicle_is_in_failsafe() {
    let mut rig = Rig::new(StationConfig::default(), "paper-18");
    rig.run_until(ms(2000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    assert!(rig.st.integrating());
    rig.failsafe = FailsafeState::Hold;
    rig.run_until(ms(2100));
    assert!(
        !rig.st.integrating(),
        "β integrates during a vehicle failsafe"
    );
    rig.failsafe = FailsafeState::Nominal;
    rig.run_until(ms(2200));
    assert!(rig.st.integrating());
}

#[test]
fn integrators_freeze_when_telemetry_stops() {
    let mut rig = Rig::new(StationConfig::default(), "paper-18");
    rig.run_until(ms(2000));
    assert!(rig.st.integrating());
    // Telemetry older than 500 ms: the vehicle's state is unknown.
    let last = rig.st.telemetry().expect("telemetry").0;
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    for k in 1..=700u64 {
        let now = last + ms(k);
        if k % 10 == 0 {
            rig.st.handle_pose(
                PoseMeasurement {
                    pos: Vector3::new(0.0, 0.0, -0.01),
                    psi: 0.0,
                    captured_at: now,
                },
                now,
            );
        }
        while rig.st.poll_transmit(now, &mut buf).is_some() {}
    }
    assert!(!rig.st.integrating());
}

#[test]
fn stale_pose_withholds_setpoints_so_the_vehicle_failsafe_acts() {
    let mut rig = Rig::new(StationConfig::default(), "paper-18");
    rig.run_until(ms(2000));
    let before = rig.setpoint_times().len();
    rig.poses_on = false;
    rig.run_until(ms(3000));
    let during = rig.setpoint_times().len() - before;
    // 200 ms of pose timeout lets about 10 more frames out, then nothing.
    assert!(
        (9..=11).contains(&during),
        "{during} setpoints without pose"
    );
    assert!(rig.st.stats().setpoints_withheld >= 39);
    rig.poses_on = true;
    rig.next_pose = rig.now;
    rig.run_until(ms(3500));
    assert!(rig.setpoint_times().len() - before - during >= 24);
}

#[test]
fn mission_lands_and_disarms_at_the_end() {
    let cfg = StationConfig {
        duration: Some(8.0),
        ..StationConfig::default()
    };
    let mut rig = Rig::new(cfg, "paper-18");
    rig.run_until(ms(8000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    // Mission ends 8 s after the arm (~0.3 s): then it descends at 0.3 m/s from ~0.45 m.
    rig.run_until(ms(14_000));
    assert_eq!(rig.st.phase(), MissionPhase::Done);
    let disarm = rig
        .sent
        .iter()
        .filter(|(_, m)| matches!(m, Message::Command(c) if c.kind == CommandKind::Disarm))
        .count();
    assert!(disarm >= 1);
    assert_eq!(rig.arm, ArmState::Disarmed);
    // Nothing is commanded once done.
    let n = rig.sent.len();
    rig.run_until(ms(15_000));
    assert!(
        rig.sent[n..]
            .iter()
            .all(|(_, m)| matches!(m, Message::Heartbeat(_)))
    );
}

#[test]
fn landing_on_request_descends_from_where_the_vehicle_is() {
    let mut rig = Rig::new(StationConfig::default(), "hover");
    rig.run_until(ms(6000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    let height = -rig.pos.z;
    assert!(
        height > 0.3,
        "hover scenario should be airborne, at {height} m"
    );
    rig.st.request_land(rig.now);
    assert_eq!(rig.st.phase(), MissionPhase::Landing);
    rig.run_until(rig.now + ms(1000));
    assert!(
        -rig.pos.z < height - 0.25,
        "not descending: {} m",
        -rig.pos.z
    );
    rig.run_until(rig.now + Duration::from_secs_f64(height / 0.3 + 2.0));
    assert_eq!(rig.st.phase(), MissionPhase::Done);
}

#[test]
fn a_vehicle_that_disarms_itself_in_flight_aborts_the_mission() {
    let mut rig = Rig::new(StationConfig::default(), "hover");
    rig.run_until(ms(3000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    rig.arm = ArmState::Disarmed;
    rig.run_until(ms(3100));
    assert_eq!(rig.st.phase(), MissionPhase::Aborted);
}

#[test]
fn stopping_before_any_vehicle_is_seen_finishes_at_once() {
    let mut st = Station::new(
        StationConfig::default(),
        Scenario::load("hover").expect("hover"),
        GroundLaw::new(GroundGains::paper()),
        PoseFilter::new(PoseFilterParams::default()),
    );
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    while st.poll_transmit(ms(100), &mut buf).is_some() {}
    st.request_land(ms(100));
    assert_eq!(st.phase(), MissionPhase::Done);
}

#[test]
fn stopping_while_arming_disarms_with_acknowledgement() {
    let mut rig = Rig::new(StationConfig::default(), "hover");
    rig.run_until(ms(100));
    assert_eq!(rig.st.phase(), MissionPhase::Arming);
    rig.st.request_land(rig.now);
    assert_eq!(rig.st.phase(), MissionPhase::Disarming);
    rig.run_until(ms(200));
    assert_eq!(rig.st.phase(), MissionPhase::Done);
    assert!(
        rig.sent
            .iter()
            .any(|(_, m)| matches!(m, Message::Command(c) if c.kind == CommandKind::Disarm))
    );
}

#[test]
fn status_reports_mission_clock_and_reference() {
    let mut rig = Rig::new(StationConfig::default(), "paper-18");
    rig.run_until(ms(100));
    assert!(rig.st.status(rig.now).mission_t.is_nan());
    rig.run_until(ms(3000));
    let s = rig.st.status(rig.now);
    assert_eq!(s.phase, MissionPhase::Flying.code());
    assert!(s.mission_t > 2.0 && s.mission_t < 3.0);
    assert_eq!(s.frames_sent, rig.st.stats().setpoints_sent);
}

#[test]
fn a_keyed_station_flies_authenticated_and_refuses_unauthenticated_telemetry() {
    let key = Key::from_bytes([7; 32]);
    let cfg = StationConfig {
        duration: Some(3.0),
        ..StationConfig::default()
    };
    let mut rig = Rig::keyed(cfg, "hover", &key);
    rig.run_until(ms(2000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    assert!(rig.st.is_authenticated());
    // Forged, unauthenticated telemetry saying the vehicle disarmed itself: refused and counted,
    // the mission goes on (a v1 frame would otherwise abort it).
    let forged = Message::Telemetry(Telemetry {
        attitude_rad: [0.0; 3],
        rates_rad_s: [0.0; 3],
        beta3: [0.0; 2],
        pwm_duty: [0.0; 4],
        arm: ArmState::Disarmed,
        failsafe: FailsafeState::Nominal,
        link: LinkCounters::default(),
        echo: None,
    });
    let mut b = [0u8; protocol::MAX_FRAME_LEN];
    for seq in 0..5 {
        let n = encode(&forged, seq, &mut b).expect("encode");
        rig.st.handle_bytes(&b[..n], rig.now);
    }
    rig.run_until(ms(2500));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    assert_eq!(rig.st.link_stats().downgrades, 5);
    rig.run_until(ms(9000));
    assert_eq!(rig.st.phase(), MissionPhase::Done);
    let s = *rig.st.link_stats();
    assert!(s.frames > 100, "{s:?}");
    assert_eq!(
        (s.mac_failures, s.replays, s.crc_errors, s.lost),
        (0, 0, 0, 0)
    );
    // The vehicle side accepted every station frame as authenticated.
    let v = *rig.vehicle_rx.stats();
    assert_eq!(v.frames as usize, rig.sent.len());
    assert_eq!(
        (v.downgrades, v.mac_failures, v.replays, v.lost),
        (0, 0, 0, 0)
    );
    assert_eq!(rig.st.rx_highest_counter(), Some(s.frames - 1));
}

#[test]
fn the_vehicles_link_counters_arrive_in_link_status_frames() {
    let key = Key::from_bytes([9; 32]);
    let mut rig = Rig::keyed(StationConfig::default(), "hover", &key);
    rig.run_until(ms(500));
    assert_eq!(rig.st.vehicle_link(), None);
    let status = protocol::LinkStatus {
        frames: 120,
        replays: 50,
        downgrades: 3,
        mac_failures: 2,
        ..protocol::LinkStatus::default()
    };
    rig.reply(Message::LinkStatus(status));
    assert_eq!(rig.st.vehicle_link(), Some(&status));
    // A forged (unauthenticated) LinkStatus claiming a clean link is refused: the last genuine
    // counts stay.
    let mut b = [0u8; protocol::MAX_FRAME_LEN];
    let n = encode(
        &Message::LinkStatus(protocol::LinkStatus::default()),
        0,
        &mut b,
    )
    .expect("encode");
    rig.st.handle_bytes(&b[..n], rig.now);
    assert_eq!(rig.st.vehicle_link(), Some(&status));
    assert_eq!(rig.st.link_stats().downgrades, 1);
}

#[test]
fn the_vehicles_fault_counters_arrive_in_vehicle_health_frames_and_changes_are_events() {
    let mut rig = Rig::new(StationConfig::default(), "hover");
    rig.run_until(ms(500));
    assert_eq!(rig.st.vehicle_health(), None);
    while rig.st.poll_event().is_some() {}
    let health = protocol::VehicleHealth {
        imu_spikes: 2,
        imu_gaps: 1,
        missed_deadlines: 40,
        self_lands: 1,
        last_self_land: Some(protocol::SelfLandCause::LoopDeadlines),
        ..protocol::VehicleHealth::default()
    };
    let events = |rig: &mut Rig| {
        std::iter::from_fn(|| rig.st.poll_event())
            .filter(|e| matches!(e, StationEvent::VehicleHealth { .. }))
            .count()
    };
    // All zero, as the first report of a healthy vehicle: nothing to say.
    rig.reply(Message::VehicleHealth(protocol::VehicleHealth::default()));
    assert_eq!(events(&mut rig), 0);
    rig.reply(Message::VehicleHealth(health));
    assert_eq!(rig.st.vehicle_health(), Some(&health));
    assert_eq!(events(&mut rig), 1);
    // The same counts a second later: no new event.
    rig.reply(Message::VehicleHealth(health));
    assert_eq!(events(&mut rig), 0);
    // More missed deadlines alone (a loaded computer): counted, not an event.
    let busier = protocol::VehicleHealth {
        missed_deadlines: 45,
        ..health
    };
    rig.reply(Message::VehicleHealth(busier));
    assert_eq!(rig.st.vehicle_health(), Some(&busier));
    assert_eq!(events(&mut rig), 0);
    // A new fault with them: an event.
    rig.reply(Message::VehicleHealth(protocol::VehicleHealth {
        imu_spikes: 3,
        ..busier
    }));
    assert_eq!(events(&mut rig), 1);
}

/// The trajectory preview (docs/protocol.md §4.11): paper-15's reference goes up in 11 chunks
/// before the arm, the arm waits for the vehicle's accepted ack, and in flight a MissionClock
/// once a second names the sequence number of the setpoint just sent and the mission time it was
/// computed for.
#[test]
fn the_preview_is_uploaded_before_arm_and_the_mission_clock_follows_the_setpoints() {
    let mut rig = Rig::new(StationConfig::default(), "paper-15");
    rig.run_until(ms(5000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    assert_eq!(
        rig.st.preview_state(),
        Some(ground::preview_upload::UploadState::Accepted)
    );
    let chunks: Vec<Duration> = rig
        .sent
        .iter()
        .filter(|(_, m)| matches!(m, Message::PreviewChunk(_)))
        .map(|(t, _)| *t)
        .collect();
    let arm_at = rig
        .sent
        .iter()
        .find(|(_, m)| matches!(m, Message::Command(c) if c.kind == CommandKind::Arm))
        .map(|(t, _)| *t)
        .expect("arm");
    // Each chunk once, one per 20 ms (no baud rate: the setpoint period), all before the arm.
    assert_eq!(chunks.len(), 11);
    assert!(chunks.windows(2).all(|w| w[1] - w[0] == ms(20)));
    assert!(*chunks.last().expect("chunks") < arm_at);
    // The mission clocks: each names the setpoint sent just before it, 1 s apart.
    let mut clocks = Vec::new();
    for (i, (t, m)) in rig.sent.iter().enumerate() {
        if let Message::MissionClock(c) = m {
            clocks.push((*t, *c, i));
        }
    }
    assert!((3..=5).contains(&clocks.len()), "{}", clocks.len());
    assert!(clocks.windows(2).all(|w| w[1].0 - w[0].0 >= ms(1000)));
    for (t, c, _) in &clocks {
        // Poses and setpoints are exact here and no delay is measured: the setpoint is for the
        // mission time at its computation (the latest pose, ≤ 10 ms before).
        let mt = rig.st.mission_time(*t).expect("flying");
        let got = f64::from(c.t_us) * 1e-6;
        assert!(
            got <= mt && mt - got < 0.011,
            "clock {got} at mission time {mt}"
        );
    }
    assert!(
        clocks
            .iter()
            .all(|(_, _, i)| matches!(rig.sent[i - 1].1, Message::Setpoint(_)))
    );
}

/// A ground that cannot see the vehicle withholds its setpoints; it says so with the "withheld"
/// mark at 10 Hz (docs/protocol.md §4.11), so the vehicle does not fly its preview open loop through
/// that gap, and names the first setpoint after the pose returns in a MissionClock at once.
#[test]
fn a_stale_pose_withholds_setpoints_with_the_withheld_mark_and_the_clock_returns_with_them() {
    let mut rig = Rig::new(StationConfig::default(), "paper-15");
    rig.run_until(ms(5000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    let before = rig.sent.len();
    // The mocap stops for 1 s: setpoints stop once the pose is older than pose_timeout (0.2 s).
    rig.poses_on = false;
    rig.run_until(ms(6000));
    rig.poses_on = true;
    rig.next_pose = rig.now;
    rig.run_until(ms(6500));
    let window: Vec<&(Duration, Message)> = rig.sent[before..].iter().collect();
    let marks: Vec<Duration> = window
        .iter()
        .filter(|(_, m)| matches!(m, Message::MissionClock(c) if c.is_withheld()))
        .map(|(t, _)| *t)
        .collect();
    let setpoints = |from: Duration, to: Duration| {
        window
            .iter()
            .filter(|(t, m)| matches!(m, Message::Setpoint(_)) && *t >= from && *t < to)
            .count()
    };
    // Setpoints until the pose is 0.2 s old, none while blind, back with the pose.
    assert!(setpoints(ms(5000), ms(5200)) >= 9);
    assert_eq!(setpoints(ms(5220), ms(6000)), 0);
    // Marks every 0.1 s from the first withheld slot (5.2 s) to the pose's return (6 s): 8.
    assert_eq!(marks.len(), 8, "{marks:?}");
    assert!(marks[0] >= ms(5200) && marks[0] <= ms(5220), "{marks:?}");
    assert!(marks.windows(2).all(|w| w[1] - w[0] == ms(100)));
    // No real MissionClock while blind: it would name the last setpoint and re-align the vehicle.
    assert!(
        window.iter().all(
            |(t, m)| !(matches!(m, Message::MissionClock(c) if !c.is_withheld())
                && *t >= ms(5200)
                && *t < ms(6000))
        ),
        "a clock while withholding"
    );
    // The first setpoint after the return is followed by a MissionClock naming its time.
    let back = window
        .iter()
        .position(|(t, m)| *t >= ms(6000) && matches!(m, Message::Setpoint(_)))
        .expect("setpoints return");
    assert!(
        matches!(window[back + 1].1, Message::MissionClock(c) if !c.is_withheld()),
        "{:?}",
        window[back + 1]
    );
}

/// A vehicle that never answers the chunks (one that does not know them): the upload gives up
/// after its 5 rounds and the arm goes without it; no MissionClock is sent.
#[test]
fn an_unanswered_upload_delays_the_arm_then_flies_without_preview() {
    let mut rig = Rig::new(StationConfig::default(), "paper-15");
    rig.preview_acks_on = false;
    rig.run_until(ms(3000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    let chunks = rig
        .sent
        .iter()
        .filter(|(_, m)| matches!(m, Message::PreviewChunk(_)))
        .count();
    assert_eq!(chunks, 55, "5 rounds of 11");
    assert!(
        rig.sent
            .iter()
            .all(|(_, m)| !matches!(m, Message::MissionClock(_)))
    );
    assert!(matches!(
        rig.st.preview_state(),
        Some(ground::preview_upload::UploadState::Failed(_))
    ));
}

/// A waypoint plan is not previewable, and `preview = false` turns the upload off: nothing is
/// uploaded and no MissionClock sent.
#[test]
fn a_reference_outside_the_class_or_preview_off_uploads_nothing() {
    let off = StationConfig {
        preview: false,
        ..StationConfig::default()
    };
    for (cfg, scenario) in [
        (StationConfig::default(), "scenarios/waypoints-five.toml"),
        (off, "paper-15"),
    ] {
        let mut rig = Rig::new(cfg, scenario);
        rig.run_until(ms(3000));
        assert_eq!(rig.st.phase(), MissionPhase::Flying, "{scenario}");
        assert_eq!(rig.st.preview_state(), None, "{scenario}");
        assert!(
            rig.sent
                .iter()
                .all(|(_, m)| !matches!(m, Message::PreviewChunk(_) | Message::MissionClock(_)))
        );
    }
}

/// MissionClock's time is the mission time modulo 2³² µs (docs/protocol.md §4.11): a mission
/// longer than 71.6 min keeps naming its setpoints' times, wrapped, never as the "withheld" mark.
#[test]
fn the_mission_clock_wraps_after_71_6_minutes_and_never_sends_the_mark_for_a_real_time() {
    let cfg = StationConfig {
        duration: Some(5000.0),
        ..StationConfig::default()
    };
    let mut rig = Rig::new(cfg, "paper-15");
    // Mission time 2³² µs = 4294.97 s comes a few seconds after the same vehicle time (the
    // arm and take-off come first): 4310 s of vehicle time is past it.
    rig.run_until(ms(4_310_000));
    assert_eq!(rig.st.phase(), MissionPhase::Flying);
    let clocks: Vec<(Duration, protocol::MissionClock)> = rig
        .sent
        .iter()
        .filter_map(|(t, m)| match m {
            Message::MissionClock(c) => Some((*t, *c)),
            _ => None,
        })
        .collect();
    let wrap_us = 1u64 << 32;
    let mut after_wrap = 0;
    for (t, c) in &clocks {
        assert!(!c.is_withheld(), "a real time sent as the mark at {t:?}");
        let mt_us = (rig.st.mission_time(*t).expect("flying") * 1e6).round() as u64;
        // As in the test above: the setpoint is for the mission time at its computation, at
        // most 10 ms (one pose period) before the clock; modulo 2³² µs.
        let behind = (mt_us as u32).wrapping_sub(c.t_us);
        assert!(
            behind < 11_000,
            "clock t_us {} at mission time {mt_us} µs",
            c.t_us
        );
        if mt_us >= wrap_us + 11_000 {
            after_wrap += 1;
            assert!(u64::from(c.t_us) < mt_us - wrap_us + 1);
        }
    }
    // A clock a second (measured: 4310), 15 of them past the wrap (measured).
    assert!((4290..=4310).contains(&clocks.len()), "{}", clocks.len());
    assert!((13..=15).contains(&after_wrap), "{after_wrap}");
}
