//! The downlink's health counters and the uplink delay, flown in the lockstep: the ground sees the
//! vehicle's IMU faults (VehicleHealth), measures the uplink delay from the setpoint echo,
//! compensates it (docs/latency.md), and reports a queue that grows. Deterministic, virtual time;
//! the bounds sit close to the values measured when they were written (in the comments).

use core::time::Duration;

use ground::gains::GroundGains;
use ground::pid::GroundController;
use ground::scenario::Scenario;
use ground::station::{Station, StationConfig, StationEvent};
use onboard::vehicle_node::{NodeConfig, VehicleNode};
use protocol::VehicleHealth;
use sim_link::faults::{FaultPlan, Window};
use sim_link::lockstep::{FlightConfig, FlightResult, fly, pose_filter_for};
use sim_link::plant::VehicleAirframe;

mod flight_window;

/// Flies `cfg` with the paper's nodes, the vehicle sending VehicleHealth at 1 Hz (off in
/// `NodeConfig::paper`, as LinkStatus, so the pinned flights keep their downlink); returns the
/// result and the station after the flight.
fn fly_with_health(cfg: &FlightConfig) -> (FlightResult, Station) {
    let airframe = VehicleAirframe::new(&cfg.plant_vehicle());
    let mut node = VehicleNode::new(&NodeConfig {
        vehicle_health_hz: 1,
        ..cfg.node_config()
    });
    let mut station = cfg.station();
    let r = fly(cfg, &airframe, &mut node, &mut station);
    (r, station)
}

fn lab_with(scenario: &str, sets: &[&str], record: bool) -> FlightConfig {
    let profile = sim_link::knobs::resolve(
        "lab",
        &sets.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
    )
    .expect("knob");
    FlightConfig::paper(
        Scenario::load(scenario).expect("built-in scenario"),
        profile,
        1,
        record,
    )
}

/// Mission time [s] and counters of every VehicleHealth change the ground saw.
fn health_changes(r: &FlightResult) -> Vec<(f64, VehicleHealth)> {
    r.events
        .iter()
        .filter_map(|e| match e.event {
            StationEvent::VehicleHealth { health, .. } => {
                Some((e.snapshot.mission_t.unwrap_or(f64::NAN), health))
            }
            _ => None,
        })
        .collect()
}

#[test]
fn the_ground_sees_the_vehicles_imu_fault_count_rise_after_an_imu_gap() {
    // A 100 ms IMU gap at mission time 30 s on paper-18: coasted (docs/failsafe.md). The next
    // 1 Hz VehicleHealth tells the ground.
    let cfg = lab_with("paper-18", &[], true).with_faults(FaultPlan {
        imu_outages: vec![Window {
            start_s: 30.0,
            duration_s: 0.1,
        }],
        ..FaultPlan::default()
    });
    let (r, station) = fly_with_health(&cfg);
    assert!(!r.metrics.crashed);
    let changes = health_changes(&r);
    // Before the gap the vehicle counted no IMU fault; the first change after it says one gap.
    let first = changes
        .iter()
        .find(|(_, h)| h.imu_faults() > 0)
        .expect("a change with the IMU fault");
    // Measured: seen at mission time 30.71 s (the first 1 Hz report after the gap).
    assert!((30.1..31.1).contains(&first.0), "{changes:?}");
    assert_eq!(first.1.imu_gaps, 1, "{changes:?}");
    assert!(
        changes
            .iter()
            .all(|(t, h)| *t >= 30.0 || h.imu_faults() == 0)
    );
    assert_eq!(station.vehicle_health().map(|h| h.imu_gaps), Some(1));

    // The same flight without the gap: the ground sees no IMU fault at all.
    let (base, station) = fly_with_health(&lab_with("paper-18", &[], true));
    assert!(
        health_changes(&base)
            .iter()
            .all(|(_, h)| h.imu_faults() == 0)
    );
    assert_eq!(station.vehicle_health().map(|h| h.imu_faults()), Some(0));
}

#[test]
fn a_150_ms_uplink_delay_is_measured_and_compensated_paper_15_holds() {
    // Issue 8's latency row: 150 ms on top of the wire time, both directions. Without the
    // compensation this crashed (5/5 seeds from 120 ms; docs/simulator.md "Envelope").
    let cfg = lab_with("paper-15", &["link.latency_s=0.15"], false);
    let (r, station) = fly_with_health(&cfg);
    assert!(!r.metrics.crashed, "{:?}", r.metrics.crash);
    // Measured: MAE ξ 12.67 mm, AME ξ 67.5 mm (seed 1; the target is AME ≤ 200 mm).
    assert!(r.metrics.mae_xi_m < 0.0130, "{}", r.metrics.mae_xi_m);
    assert!(r.metrics.ame_xi_m < 0.070, "{}", r.metrics.ame_xi_m);
    // The uplink takes 150 ms + 2.78 ms of air time (16 B at 57 600 baud); measured 153.2 ms
    // (the echo's age is taken on the 1 kHz tick, the arrival within it).
    let up = station.uplink_delay().expect("measured");
    assert!((up - 0.1528).abs() < 0.001, "{up}");
    assert_eq!(station.uplink_latency().growth_reports, 0);
}

#[test]
fn a_queue_that_grows_is_reported_within_a_second() {
    // 4800 baud carries 480 B/s; the uplink needs 820 B/s (50 Hz setpoints, 2 Hz heartbeats): its
    // queue grows by 0.7 s every second from the first setpoint. The daemons refuse such a
    // configuration (protocol::budget); the lockstep flies it.
    let cfg = lab_with("hover", &["link.baud=4800"], true);
    let (r, station) = fly_with_health(&cfg);
    // The onset: the vehicle heard, so setpoints start (nothing is sent before).
    let heard = flight_window::heard_at(&r);
    let (report_at, report) = r
        .events
        .iter()
        .find_map(|e| match e.event {
            StationEvent::LinkDelay { at, report } => Some((at, report)),
            _ => None,
        })
        .expect("queue growth reported");
    let after = report_at.saturating_sub(heard).as_secs_f64();
    // Measured: reported 0.39 s after the onset (0.51 s into the run), the uplink delay then
    // 86 ms and rising 0.16 s/s.
    assert!(
        after <= 0.5,
        "reported {after} s after the onset: {report:?}"
    );
    assert!(report.slope > 0.15 && report.uplink_s > 0.08, "{report:?}");
    assert_eq!(station.uplink_latency().growth_reports, 1);
    // Since the vehicle sees its setpoints late (docs/latency.md, "The vehicle's view") it lands
    // at 3.3 s instead of flying on: the estimate reaches 768 ms by then (1.41 s before, over a
    // longer flight).
    let max = station.uplink_latency().max_uplink_ms.expect("measured");
    assert!((740.0..800.0).contains(&max), "{max}");
}

#[test]
fn with_the_compensation_off_lab_flies_as_before_it() {
    // `latency_compensation_max = 0`: the echo is still measured, the law aims at now. lab
    // paper-15 seed 1 then flies the figures pinned before the compensation (MAE ξ 4.727 mm,
    // AME 21.9 mm; 2.908 / 11.8 mm with it, sim-link/tests/acceptance.rs).
    let cfg = lab_with("paper-15", &[], false);
    let airframe = VehicleAirframe::new(&cfg.plant_vehicle());
    let mut node = VehicleNode::new(&cfg.node_config());
    let mut station = Station::new(
        StationConfig {
            link_baud: cfg.profile.link.baud,
            latency_compensation_max: Duration::ZERO,
            // Nor the known input, which came after, nor the trajectory preview.
            known_acceleration: false,
            preview: false,
            ..StationConfig::default()
        },
        cfg.scenario.clone(),
        GroundController::new(cfg.controller, GroundGains::paper(), cfg.pid.ground),
        pose_filter_for(&cfg.profile),
    );
    let r = fly(&cfg, &airframe, &mut node, &mut station);
    assert!(
        (r.metrics.mae_xi_m / 4.7268e-3 - 1.0).abs() < 0.005,
        "{}",
        r.metrics.mae_xi_m
    );
    assert!(
        (r.metrics.ame_xi_m / 21.872e-3 - 1.0).abs() < 0.005,
        "{}",
        r.metrics.ame_xi_m
    );
    assert_eq!(station.compensation_horizon(), 0.0);
    // Measured all the same: 5 ms + 2.78 ms of air time = 7.78 ms; measured 8.24 ms (the 1 kHz
    // tick on which the vehicle takes the age).
    let up = station.uplink_delay().expect("measured");
    assert!((0.0077..0.0088).contains(&up), "{up}");
}

#[test]
fn the_response_delay_is_measured_where_the_attitude_estimator_lags_and_nowhere_else() {
    // paper-15 seed 1 (docs/latency.md, "The known input"): `lab` flies the complementary
    // attitude estimator on its IMU, measured 7.2 ms; with the exact attitude (`imu=none`) and in
    // `ideal` nothing lags: 0.
    let delay = |cfg: &FlightConfig| {
        let airframe = VehicleAirframe::new(&cfg.plant_vehicle());
        let mut node = VehicleNode::new(&cfg.node_config());
        let mut station = cfg.station();
        let r = fly(cfg, &airframe, &mut node, &mut station);
        assert!(!r.metrics.crashed);
        station.response_delay()
    };
    let lab = delay(&lab_with("paper-15", &[], false));
    assert!((lab - 7.2e-3).abs() < 0.3e-3, "lab {lab} s");
    let exact = delay(&lab_with("paper-15", &["imu=none"], false));
    assert!(exact < 0.5e-3, "imu=none {exact} s");
    let ideal = FlightConfig::paper(
        Scenario::load("paper-15").expect("built-in scenario"),
        sim_link::profile::Profile::IDEAL,
        1,
        false,
    );
    assert_eq!(delay(&ideal), 0.0);
}
