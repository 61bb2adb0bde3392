use super::*;
use crate::sim_vehicle::mission_time;
use ground::scenario::Scenario;
use nalgebra::Vector3;
use protocol::Setpoint;

/// The real-time plant's tick and the lockstep's use of the vehicle build the same samples from the
/// same inputs: one duty sequence, one mission clock, one observation, bit for bit. The only
/// conversions on the real-time path are the wire's: duties arrive as `f32` (so the sequence is
/// chosen `f32`-exact) and mission time comes from the ground's status datagram.
#[test]
fn the_plant_node_and_a_directly_stepped_vehicle_record_identical_samples() {
    let scenario = Scenario::load("paper-18").expect("paper-18");
    let profile = Profile::LAB;
    let vehicle = VehicleParams::paper();
    let airframe = VehicleAirframe::new(&vehicle);
    let faults = FaultPlan {
        imu_outages: vec!["0.3:0.1".parse().expect("window")],
        ..FaultPlan::default()
    };
    let cfg = SimVehicleConfig {
        scenario: &scenario,
        profile: &profile,
        seed: 9,
        body: RigidBodyParams::from_vehicle(&vehicle),
        airframe: &airframe,
        faults: &faults,
        record: true,
    };
    let start = Duration::from_millis(200);
    let status = StatusDatagram {
        phase: MissionPhase::Flying.code(),
        mission_t: 0.0,
        ref_pos: Vector3::new(0.0, 0.0, -1.0),
        ref_psi: 0.0,
        frames_sent: 0,
        beta12: [0.25, -0.5, 0.125, 1.0],
    };
    let link = TapLatest {
        setpoint: Some(Setpoint {
            theta_d: 0.01,
            phi_d: -0.02,
            theta_rate_d: 0.1,
            phi_rate_d: 0.0,
            u_tilde: 0.3,
            tau_psi_tilde: 0.0,
        }),
        beta3: [0.5, -0.25],
        ..TapLatest::default()
    };
    let duty_at = |k: u64| -> f32 { 0.52 + 0.002 * ((k % 50) as f32) };

    // The real-time path: packets in, datagrams out.
    let mut node = PlantNode::new(SimVehicle::new(cfg));
    let mut rt_imu = Vec::new();
    for k in 0..1200u64 {
        let now = Duration::from_millis(k);
        node.handle_motor(
            &MotorPacket {
                seq: k as u32,
                time_us: k * 1000,
                duty: [duty_at(k), duty_at(k + 1), duty_at(k + 2), duty_at(k + 3)],
                armed: true,
            },
            now,
        );
        if now == start {
            node.handle_status(status, now);
        }
        rt_imu.push(node.sense(now).imu);
        node.step(now, &link);
    }
    let (rt_metrics, rt_samples) =
        node.into_vehicle()
            .finish("lab", 9, 0.0, crate::metrics::LinkCounts::default());

    // The lockstep's way: the vehicle stepped directly.
    let mut v = SimVehicle::new(cfg);
    let observed = Observed {
        setpoint: link.setpoint,
        beta12: status.beta12,
        beta3: link.beta3,
        failsafe: link.failsafe,
        off_reference: false,
    };
    let mut ls_imu = Vec::new();
    for k in 0..1200u64 {
        let now = Duration::from_millis(k);
        let t = (now >= start).then(|| mission_time(now, start));
        ls_imu.push(v.sense(now, t).map_imu(|r| imu_packet(0, now, &r)));
        let duty = [duty_at(k), duty_at(k + 1), duty_at(k + 2), duty_at(k + 3)].map(f64::from);
        v.step(&duty, MissionView { t, finished: false }, &observed);
    }
    let (ls_metrics, ls_samples) = v.finish("lab", 9, 0.0, crate::metrics::LinkCounts::default());

    assert_eq!(rt_samples.len(), 100, "1 s of mission at 100 Hz");
    assert_eq!(rt_samples, ls_samples, "bit for bit");
    assert_eq!(rt_metrics, ls_metrics);
    // The IMU datagrams carry the same readings (sequence numbers aside), and both fall silent in
    // the IMU outage at mission time 0.3 s.
    let strip = |p: &Option<ImuPacket>| p.map(|p| ImuPacket { seq: 0, ..p });
    assert_eq!(
        rt_imu.iter().map(strip).collect::<Vec<_>>(),
        ls_imu.iter().map(strip).collect::<Vec<_>>()
    );
    assert_eq!(rt_imu.iter().filter(|p| p.is_none()).count(), 100);
}
