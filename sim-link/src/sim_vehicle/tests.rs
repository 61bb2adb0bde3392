use super::*;
use crate::faults::Window;
use crate::plant::VehicleAirframe;
use onboard::vehicle::VehicleParams;

fn hover() -> Scenario {
    Scenario::load("hover").expect("hover")
}

/// A vehicle of the paper's airframe flying `scenario` under `profile`.
fn with<'a>(
    scenario: &'a Scenario,
    profile: &'a Profile,
    airframe: &'a VehicleAirframe,
    faults: &'a FaultPlan,
) -> SimVehicle<'a> {
    SimVehicle::new(SimVehicleConfig {
        scenario,
        profile,
        seed: 1,
        body: RigidBodyParams::from_vehicle(&VehicleParams::paper()),
        airframe,
        faults,
        record: true,
    })
}

#[test]
fn samples_are_taken_every_10_ms_of_mission_time_inside_the_window_only() {
    let s = hover();
    let airframe = VehicleAirframe::new(&VehicleParams::paper());
    let faults = FaultPlan::default();
    let mut v = with(&s, &Profile::IDEAL, &airframe, &faults);
    let obs = Observed::default();
    let start = Duration::from_millis(500);
    for k in 0..=1500u64 {
        let now = Duration::from_millis(k);
        let t = (now >= start).then(|| mission_time(now, start));
        v.sense(now, t);
        let finished = k > 1200;
        v.step(&[0.0; 4], MissionView { t, finished }, &obs);
    }
    let (m, samples) = v.finish("ideal", 1, 0.0, LinkCounts::default());
    // Mission 0 ..= 0.7 s (finished after tick 1200): samples at 0, 10, ..., 700 ms.
    assert_eq!(samples.len(), 71);
    for (i, smp) in samples.iter().enumerate() {
        assert!(
            (smp.t - i as f64 * 0.01).abs() < 1e-12,
            "sample {i} at {}",
            smp.t
        );
    }
    assert!((m.sim_s - 0.7).abs() < 1e-12);
    // Resting on the floor with the motors off is not a crash.
    assert!(!m.crashed);
}

#[test]
fn an_imu_outage_silences_the_imu_for_its_window_only() {
    let s = hover();
    let airframe = VehicleAirframe::new(&VehicleParams::paper());
    let faults = FaultPlan {
        imu_outages: vec![Window {
            start_s: 0.1,
            duration_s: 0.05,
        }],
        ..FaultPlan::default()
    };
    let mut v = with(&s, &Profile::LAB, &airframe, &faults);
    let silent: Vec<u64> = (0..300u64)
        .filter(|&k| {
            let now = Duration::from_millis(k);
            let t = Some(mission_time(now, Duration::ZERO));
            let got = v.sense(now, t).imu.is_none();
            v.step(
                &[0.0; 4],
                MissionView { t, finished: false },
                &Observed::default(),
            );
            got
        })
        .collect();
    assert_eq!(silent, (100..150).collect::<Vec<_>>());
}

#[test]
fn full_thrust_climbs_and_a_flip_is_a_crash() {
    let s = hover();
    let airframe = VehicleAirframe::new(&VehicleParams::paper());
    let faults = FaultPlan::default();
    let mut v = with(&s, &Profile::IDEAL, &airframe, &faults);
    let obs = Observed::default();
    for k in 0..300u64 {
        let now = Duration::from_millis(k);
        let r = v.sense(now, None).imu.expect("imu");
        if k == 0 {
            // At rest the accelerometer reads −g along body z.
            assert!((r.accel[2] + 9.81).abs() < 1e-9, "{:?}", r.accel);
        }
        v.step(&[0.9; 4], MissionView::default(), &obs);
    }
    assert!(v.state().pos.z < -0.1, "z = {}", v.state().pos.z);
    assert!(!v.crashed());
    // Two rotors on one side only: it rolls over.
    for k in 300..1500u64 {
        v.sense(Duration::from_millis(k), None);
        v.step(&[0.9, 0.0, 0.0, 0.9], MissionView::default(), &obs);
    }
    assert!(v.crashed());
}
