//! Late frames seen by the vehicle (docs/latency.md, "The vehicle's view: late frames"): the
//! vehicle measures how late the ground's heartbeats arrive against the freshest one and, beyond
//! `failsafe.setpoint_late_s` (0.3 s), stops flying the setpoints that come with them. Flown in
//! the lockstep, deterministic; bounds sit close to the values measured when they were written
//! (in the comments).

use ground::scenario::Scenario;
use ground::station::MissionPhase;
use onboard::failsafe_config::FailsafeConfig;
use onboard::vehicle_node::{NodeConfig, VehicleNode};
use protocol::{ArmState, FailsafeState};
use sim_link::faults::{FaultPlan, Outage};
use sim_link::lockstep::{FlightConfig, FlightResult, fly};
use sim_link::plant::VehicleAirframe;

mod flight_window;

/// `failsafe.setpoint_late_s` at its maximum: the check as good as off (what the tree flew
/// before it).
const OFF_S: f64 = 10.0;

fn config(profile: &str, scenario: &str, sets: &[&str], seed: u64) -> FlightConfig {
    let profile = sim_link::knobs::resolve(
        profile,
        &sets.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
    )
    .expect("knob");
    FlightConfig::paper(
        Scenario::load(scenario).expect("built-in scenario"),
        profile,
        seed,
        true,
    )
}

/// Flies `cfg` with the vehicle's `setpoint_late_s` set to `late_s`; the node after the flight.
fn fly_with(cfg: &FlightConfig, late_s: f64) -> (FlightResult, VehicleNode) {
    let airframe = VehicleAirframe::new(&cfg.plant_vehicle());
    let base = cfg.node_config();
    let mut node = VehicleNode::new(&NodeConfig {
        failsafe: FailsafeConfig {
            setpoint_late_s: late_s,
            ..base.failsafe
        },
        ..base
    });
    let mut station = cfg.station();
    let r = fly(cfg, &airframe, &mut node, &mut station);
    (r, node)
}

/// Lockstep time [s] of the first change into (`arm`, `failsafe`).
fn first(r: &FlightResult, arm: ArmState, failsafe: FailsafeState) -> Option<f64> {
    r.timeline
        .iter()
        .find(|c| c.arm == arm && c.failsafe == failsafe)
        .map(|c| c.t_s)
}

#[test]
fn at_4800_baud_the_vehicle_sees_its_setpoints_late_and_lands_instead_of_flying_them() {
    // 4800 baud carries 480 B/s; the uplink needs 820 B/s: the queue grows by 0.7 s every second
    // from the first setpoint (docs/latency.md). Before the check the vehicle flew ever-later
    // setpoints and crashed 5/5 (docs/simulator.md "Envelope"); it does here with the check off.
    for seed in 1..=5 {
        let cfg = config("lab", "paper-18", &["link.baud=4800"], seed);
        let (r, node) = fly_with(&cfg, FailsafeConfig::default().setpoint_late_s);
        let c = node.counters();
        let late = node.uplink_lateness();
        assert!(!r.metrics.crashed, "seed {seed}: {:?}", r.metrics.crash);
        assert_eq!(c.late_episodes, 1, "seed {seed}");
        let since = late.late_since().expect("still late at the end");
        // Measured: late 0.776 s after the onset (0.114 s → 0.890 s) on seeds 1, 2, 3, 5, on the
        // heartbeat sent at 0.5 s (0.35 s late); seed 4 loses that heartbeat on the 1 %-lossy
        // link and is late on the next, 1.663 s after the onset (at 1.777 s).
        let after = (since - flight_window::heard_at(&r)).as_secs_f64();
        let want = if seed == 4 { 1.663 } else { 0.776 };
        assert!(
            (after - want).abs() < 0.0015,
            "seed {seed}: late {after} s after the onset"
        );
        // Then as on a lost link from the last fresh setpoint: Hold within `stale_after_s`,
        // LevelDescend 0.3 s later, the touchdown. Measured on seed 1: 1.069, 1.369, 3.335 s.
        let hold = first(&r, ArmState::Armed, FailsafeState::Hold).expect("hold");
        let level = first(&r, ArmState::Armed, FailsafeState::LevelDescend).expect("level");
        let since_s = since.as_secs_f64();
        assert!(
            hold > since_s && hold <= since_s + 0.2,
            "seed {seed}: hold {hold}"
        );
        assert!(
            (level - hold - 0.3).abs() < 1e-9,
            "seed {seed}: level {level}"
        );
        let down = r.timeline.last().expect("states");
        assert_eq!(
            (down.arm, c.auto_disarms),
            (ArmState::Disarmed, 1),
            "seed {seed}"
        );
        // Touched down 1.94–1.96 s into the descent (1 s before touchdown is checked, 0.5 s
        // still, the ramp).
        assert!(
            (1.9..2.0).contains(&(down.t_s - level)),
            "seed {seed}: {}",
            down.t_s
        );
        if seed == 1 {
            assert_eq!((hold, level, down.t_s), (1.069, 1.369, 3.335));
        }
        // It never got far off the floor: the highest point 34 mm (seed 1), 74 mm worst (seed 4).
        let highest = -r.samples.iter().map(|s| s.pos[2]).fold(0.0, f64::min);
        assert!(highest < 0.08, "seed {seed}: up to {highest} m");
        // 83–85 setpoints echoed, not flown; the queue reached 1.47 s (1.82 s on seed 4).
        assert!((83..=85).contains(&c.setpoints_late), "seed {seed}: {c:?}");
        assert!((1.4..1.9).contains(&late.max_lateness_s()), "seed {seed}");
        // The ground gives up on a vehicle that disarmed itself in flight.
        assert_eq!(r.mission.phase, MissionPhase::Aborted, "seed {seed}");

        // The check off: the old flight, ever-later setpoints, crashed (the measured queue 3.95 s).
        let (off, node) = fly_with(&cfg, OFF_S);
        assert!(off.metrics.crashed, "seed {seed} without the check");
        assert_eq!(node.counters().late_episodes, 0);
        assert!(node.uplink_lateness().max_lateness_s() > 3.9);
    }
}

#[test]
fn on_links_within_their_line_rate_no_frame_is_ever_late_and_nothing_changes() {
    // A whole paper-18 flight, seed 1. Measured largest lateness: ideal 0 (no line rate, a fixed
    // latency), lab 9.9 ms (57 600 baud: a heartbeat waits behind a setpoint), lab at 9600 baud
    // 16.9 ms, harsh (9600 baud, 10 % bursty loss) 36.9 ms (43.2 before the known acceleration
    // input, 60.7 before the thrust-ratio estimator, each changing the flight's realisation): all
    // below half the 0.3 s limit.
    for (profile, sets, lo, hi) in [
        ("ideal", &[][..], 0.0, 1e-9),
        ("lab", &[][..], 0.009, 0.011),
        // 16.9 ms before the trajectory preview: its upload's chunks before the arm, paced to
        // the line's spare, still queue a heartbeat behind one at 9600 baud.
        ("lab", &["link.baud=9600"][..], 0.026, 0.028),
        // 36.9 ms before the trajectory preview (the upload, and the flight's realisation).
        ("harsh", &[][..], 0.045, 0.049),
    ] {
        let cfg = config(profile, "paper-18", sets, 1);
        let (r, node) = fly_with(&cfg, FailsafeConfig::default().setpoint_late_s);
        let c = node.counters();
        let what = format!("{profile} {sets:?}");
        assert_eq!((c.late_episodes, c.setpoints_late), (0, 0), "{what}");
        let max = node.uplink_lateness().max_lateness_s();
        assert!((lo..=hi).contains(&max), "{what}: {max}");
        assert_eq!(r.mission.phase, MissionPhase::Done, "{what}");
        // Never late, so the flight is the one flown without the check, to the bit (the pinned
        // acceptance figures cannot move).
        let (off, _) = fly_with(&cfg, OFF_S);
        assert_eq!(r.metrics.mae_xi_m, off.metrics.mae_xi_m, "{what}");
        assert_eq!(r.metrics.ame_xi_m, off.metrics.ame_xi_m, "{what}");
        assert_eq!(r.timeline.len(), off.timeline.len(), "{what}");
    }
}

#[test]
fn after_a_3_s_outage_the_link_starts_over_and_is_never_late() {
    // paper-18 `lab`, both directions out for 3 s from mission time 30 s (sim-link/tests/
    // failsafe.rs flies the same): no frame for longer than `PEER_LOST` (1.5 s), so the first
    // heartbeat after it is a new link's baseline; nothing queued through the outage, nothing late.
    let cfg = config("lab", "paper-18", &[], 1).with_faults(FaultPlan {
        link_outages: vec![Outage::both(30.0, 3.0)],
        ..FaultPlan::default()
    });
    let (r, node) = fly_with(&cfg, FailsafeConfig::default().setpoint_late_s);
    let late = node.uplink_lateness();
    assert_eq!((late.new_links(), late.ground_restarts()), (1, 0));
    assert_eq!(node.counters().late_episodes, 0);
    // Measured 9.9 ms, as without the outage.
    assert!(late.max_lateness_s() < 0.011, "{}", late.max_lateness_s());
    assert_eq!(r.mission.phase, MissionPhase::Done);
}
