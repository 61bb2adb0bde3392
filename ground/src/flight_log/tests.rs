//! The flight log read back with the `mcap` crate's reader: channels, schemas, log times, and what the
//! recorder makes of station events; and a live server that cannot bind is an error, not a panic.

use std::collections::BTreeMap;
use std::time::Duration;

use protocol::{ArmState, FailsafeState, Telemetry};

use super::recorder::StationRecorder;
use super::*;
use crate::station::{MissionPhase, StationEvent};
use crate::station_record::StationSnapshot;

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("ground-flight-log-{}-{name}", std::process::id()))
}

/// (topic, schema name, schema encoding, message encoding, log time, data) of every message.
type Read = Vec<(String, String, String, String, u64, Vec<u8>)>;

fn read_back(path: &Path) -> Read {
    let bytes = std::fs::read(path).expect("read the file");
    mcap::MessageStream::new(&bytes)
        .expect("an MCAP file")
        .map(|m| {
            let m = m.expect("a valid message");
            let s = m
                .channel
                .schema
                .as_ref()
                .expect("every channel has a schema");
            (
                m.channel.topic.clone(),
                s.name.clone(),
                s.encoding.clone(),
                m.channel.message_encoding.clone(),
                m.log_time,
                m.data.into_owned(),
            )
        })
        .collect()
}

fn snapshot(at: Duration, phase: MissionPhase) -> StationSnapshot {
    StationSnapshot {
        at,
        phase,
        mission_t: None,
        downlink: protocol::LinkStats {
            frames: 12,
            crc_errors: 1,
            ..Default::default()
        },
        beta12: [0.1, 0.2, 0.3, 0.4],
    }
}

#[test]
fn messages_come_back_on_their_channels_with_their_schemas_and_times() {
    let path = temp("roundtrip.mcap");
    let targets = LogTargets {
        mcap: Some(path.clone()),
        live: None,
        epoch_unix_ns: 1_000_000_000,
    };
    let meta = BTreeMap::from([("source".to_owned(), "unit test".to_owned())]);
    let log = FlightLog::create(&targets, false, meta).expect("create");
    log.pose(Duration::from_millis(10), [1.0, 2.0, -0.5], [0.0, 0.0, 0.3]);
    let mut rec = StationRecorder::new();
    let tm = Telemetry {
        beta3: [0.5, -0.25],
        pwm_duty: [0.5, 0.25, 0.75, 1.0],
        arm: ArmState::Armed,
        ..Telemetry::default()
    };
    let at = Duration::from_millis(20);
    let ev = StationEvent::Telemetry { at, telemetry: tm };
    rec.event(&log, &ev, &snapshot(at, MissionPhase::Flying));
    // The same state again: no second failsafe message.
    let at2 = Duration::from_millis(120);
    let ev2 = StationEvent::Telemetry {
        at: at2,
        telemetry: tm,
    };
    rec.event(&log, &ev2, &snapshot(at2, MissionPhase::Flying));
    log.close().expect("close");

    let msgs = read_back(&path);
    let on = |topic: &str| msgs.iter().filter(|m| m.0 == topic).collect::<Vec<_>>();
    let pose = on(topics::POSE);
    assert_eq!(pose.len(), 1);
    assert_eq!(
        (pose[0].1.as_str(), pose[0].2.as_str(), pose[0].3.as_str()),
        ("foxglove.PoseInFrame", "protobuf", "protobuf")
    );
    assert_eq!(pose[0].4, 1_010_000_000);
    assert_eq!(on(topics::TF).len(), 1);
    assert_eq!(on(topics::TELEMETRY).len(), 2);
    assert_eq!(on(topics::FAILSAFE).len(), 1);
    let beta = on(topics::BETA);
    assert_eq!(
        (beta[0].1.as_str(), beta[0].2.as_str()),
        ("Beta", "jsonschema")
    );
    let b: serde_json::Value = serde_json::from_slice(&beta[0].5).expect("json");
    assert_eq!(b["z"], 0.1);
    assert_eq!(b["y"], 0.4);
    assert_eq!(b["theta"], 0.5);
    assert_eq!(b["phi"], -0.25);
    assert!(b["mission_t_s"].is_null());
    let d: serde_json::Value = serde_json::from_slice(&on(topics::DUTIES)[1].5).expect("json");
    assert_eq!(on(topics::DUTIES)[1].4, 1_120_000_000);
    assert_eq!(d["pwm2_pct"], 25.0);
    assert_eq!(d["pwm4_pct"], 100.0);
    let l: serde_json::Value = serde_json::from_slice(&on(topics::LINK)[0].5).expect("json");
    assert_eq!(l["downlink"]["frames"], 12);
    assert_eq!(l["downlink"]["crc_errors"], 1);
    let f: serde_json::Value = serde_json::from_slice(&on(topics::FAILSAFE)[0].5).expect("json");
    assert_eq!(f["arm"], "Armed");
    assert_eq!(f["failsafe"], format!("{:?}", FailsafeState::Nominal));
    assert_eq!(f["phase"], "flying");
    // No simulator here: no /disturbance channel, and nothing on /setpoint was logged.
    assert!(on(topics::DISTURBANCE).is_empty());
    let _ = std::fs::remove_file(&path);
}

#[test]
fn a_simulator_recorder_leaves_beta_and_duties_to_its_caller() {
    let path = temp("sim.mcap");
    let targets = LogTargets {
        mcap: Some(path.clone()),
        ..LogTargets::default()
    };
    let log = FlightLog::create(&targets, true, BTreeMap::new()).expect("create");
    let mut rec = StationRecorder::without_beta_and_duties();
    let at = Duration::from_millis(5);
    let ev = StationEvent::Telemetry {
        at,
        telemetry: Telemetry::default(),
    };
    rec.event(&log, &ev, &snapshot(at, MissionPhase::Arming));
    log.disturbance(at, &messages::Disturbance::default());
    log.close().expect("close");
    let msgs = read_back(&path);
    let topics_seen: std::collections::BTreeSet<&str> = msgs.iter().map(|m| m.0.as_str()).collect();
    assert!(topics_seen.contains(topics::TELEMETRY));
    assert!(topics_seen.contains(topics::LINK));
    assert!(topics_seen.contains(topics::DISTURBANCE));
    assert!(!topics_seen.contains(topics::BETA));
    assert!(!topics_seen.contains(topics::DUTIES));
    let _ = std::fs::remove_file(&path);
}

#[test]
fn a_live_address_in_use_is_an_error_naming_it() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let addr = taken.local_addr().expect("addr");
    let targets = LogTargets {
        live: Some(addr),
        ..LogTargets::default()
    };
    let err = FlightLog::create(&targets, false, BTreeMap::new())
        .err()
        .expect("the port is taken");
    assert!(format!("{err:#}").contains(&addr.to_string()), "{err:#}");
}

#[test]
fn an_unwritable_file_is_an_error_naming_it() {
    let targets = LogTargets {
        mcap: Some(PathBuf::from("/proc/no-such-dir/flight.mcap")),
        ..LogTargets::default()
    };
    let err = FlightLog::create(&targets, false, BTreeMap::new())
        .err()
        .expect("cannot create");
    assert!(format!("{err:#}").contains("/proc/no-such-dir"), "{err:#}");
}
