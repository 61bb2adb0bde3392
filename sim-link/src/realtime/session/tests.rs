use super::*;
use ground::pose::sim_pose_wire::{PoseDatagram, StatusDatagram};
use ground::station::MissionPhase;
use nalgebra::Vector3;
use onboard::backend::sim_imu_wire::{ImuPacket, MotorPacket};

/// A failure guard only: every wait below ends on an event (a datagram, a counter reached) long
/// before this.
const GUARD: Duration = Duration::from_secs(20);

fn recv_with_guard(socket: &UdpSocket, buf: &mut [u8], what: &str) -> (usize, SocketAddr) {
    socket.set_read_timeout(Some(GUARD)).expect("read timeout");
    socket
        .recv_from(buf)
        .unwrap_or_else(|e| panic!("no {what} within {GUARD:?}: {e}"))
}

/// The session plays the vehicle: IMU out for every tick once it knows where the onboard side is,
/// motor duties in, pose out to the ground, and the ground's status sets its mission clock. The
/// test plays both daemons, answering each IMU datagram with a motor datagram as the onboard loop
/// does, so every step waits on a datagram, not on the wall clock.
#[test]
fn serves_imu_and_pose_applies_duties_and_follows_the_mission_clock() {
    let ground = UdpSocket::bind("127.0.0.1:0").expect("ground socket");
    let scenario = Scenario::load("hover").expect("hover");
    let cfg = SessionConfig {
        scenario: scenario.clone(),
        profile: Profile::IDEAL,
        seed: 1,
        vehicle: VehicleParams::paper(),
        pose_out: PoseOut::Sim {
            ground: ground.local_addr().expect("addr"),
        },
        motor_bind: SocketAddr::from(([127, 0, 0, 1], 0)),
        status_bind: SocketAddr::from(([127, 0, 0, 1], 0)),
        faults: FaultPlan::default(),
        baud: None,
        no_random_faults: false,
        record: true,
        ground_link: None,
        vanish_ground_port: None,
        auth: None,
        attack: Default::default(),
    };
    let session = Session::start(cfg).expect("session");
    assert!(session.ground_tty().starts_with("/dev/pts"));
    let onboard = UdpSocket::bind("127.0.0.1:0").expect("onboard socket");
    let mut buf = [0u8; 256];
    let mut seq = 0u32;
    let mut send_motor = |duty: f32| {
        let m = MotorPacket {
            seq,
            time_us: u64::from(seq) * 1000,
            duty: [duty; 4],
            armed: true,
        };
        seq += 1;
        onboard
            .send_to(&m.encode(), session.motor_addr())
            .expect("send motor");
    };

    // The first motor packet tells the plant where to send IMU; then 400 IMU samples, each
    // answered at full thrust: the vehicle must leave the floor.
    send_motor(0.8);
    let mut imu = Vec::new();
    while imu.len() < 400 {
        let (n, _) = recv_with_guard(&onboard, &mut buf, "IMU datagram");
        imu.push(ImuPacket::decode(&buf[..n]).expect("valid IMU packet"));
        send_motor(0.8);
    }
    let first = imu[0];
    assert!(
        (first.accel[2] + 9.81).abs() < 0.5,
        "at rest: {:?}",
        first.accel
    );
    // IMU timestamps advance by one tick (1 ms) unless the plant thread was stalled.
    assert!(imu.windows(2).all(|w| w[1].time_us > w[0].time_us));

    // Pose datagrams reached the ground; the newest shows the climb (NED: z < 0).
    let (last, sim_addr) = loop {
        let (n, from) = recv_with_guard(&ground, &mut buf, "pose datagram");
        let p = PoseDatagram::decode(&buf[..n]).expect("valid pose");
        if p.pos.z < -0.05 {
            break (p, from);
        }
        send_motor(0.8);
    };
    assert!(last.frame > 1);

    // The ground's status sets the mission clock: from then on 100 Hz samples are recorded.
    let st = StatusDatagram {
        phase: MissionPhase::Flying.code(),
        mission_t: 0.2,
        ref_pos: Vector3::new(0.0, 0.0, -1.0),
        ref_psi: 0.0,
        frames_sent: 0,
        beta12: [0.5, 0.0, 0.0, 0.0],
    };
    ground.send_to(&st.encode(), sim_addr).expect("status");
    // Keep the duties fresh until the plant reports 0.3 s of mission time (ten samples past
    // 0.2 s); its progress is published every 100 ticks.
    onboard.set_nonblocking(true).expect("nonblocking");
    loop {
        let p = session.shared().progress();
        if p.mission_t >= 0.3 {
            break;
        }
        assert!(!session.thread_failed(), "a session thread stopped");
        match onboard.recv(&mut buf) {
            Ok(_) => send_motor(0.5),
            Err(_) => std::thread::yield_now(),
        }
    }
    assert_eq!(
        session.shared().mission_phase(),
        MissionPhase::Flying.code()
    );
    let start_us = session.shared().mission_start_us().expect("mission start");
    let report = session.finish().expect("finish");
    assert!(start_us > 0);
    assert!(report.plant.counts.motor_packets >= 400);
    assert!(report.plant.counts.imu_sent >= 400);
    let samples = &report.plant.samples;
    assert!(samples.len() >= 10, "{} samples", samples.len());
    // Samples start at the first 10 ms boundary after mission time 0.2 s and are 10 ms apart.
    assert!(
        (0.199..0.21).contains(&samples[0].t),
        "first at {}",
        samples[0].t
    );
    // Without dropped ticks (a stall longer than the catch-up allowance) they are 10 ms apart.
    if report.plant.counts.ticks_dropped == 0 {
        for w in samples.windows(2) {
            let dt = w[1].t - w[0].t;
            assert!((dt - 0.01).abs() < 1e-6, "sample spacing {dt}");
        }
    }
    // The reference is the scenario's at mission time, β from the ground's status.
    for s in samples {
        let r = scenario.reference.sample(s.t);
        assert_eq!(s.pos_d, [r.x[0], r.y[0], r.z[0]]);
        assert_eq!(s.beta[0], 0.5);
    }
}
