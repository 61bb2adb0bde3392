//! Supervisor transitions under virtual time, with a one-axis vertical plant so the descent,
//! touchdown and recovery are exercised against physics rather than hand-made sensor values.

use super::*;

const G: f64 = 9.81;
const DT: Duration = Duration::from_millis(1);

/// Vertical plant: z̈ = ũ − δz (NED, z down, floor at z = 0), accelerometer f_z = z̈ − g.
struct Plant {
    z: f64,
    v: f64,
    delta_z: f64,
    last_accel: f64,
}

impl Plant {
    fn at_altitude(h: f64) -> Self {
        Self {
            z: -h,
            v: 0.0,
            delta_z: 0.3,
            last_accel: 0.0,
        }
    }
    fn step(&mut self, u_tilde: Option<f64>, dt: f64) {
        // Motors off: the vehicle is on a stand or in a hand; falling is not what we test.
        let mut a = match u_tilde {
            Some(u) => u - self.delta_z,
            None => {
                self.v = 0.0;
                0.0
            }
        };
        let v0 = self.v;
        self.v += a * dt;
        self.z += self.v * dt;
        if self.z >= 0.0 {
            // Floor: stops the vehicle; the reaction shows in the accelerometer.
            self.z = 0.0;
            self.v = 0.0;
            a = (self.v - v0) / dt;
        }
        self.last_accel = a;
    }
    fn accel_reading(&self) -> [f64; 3] {
        [0.0, 0.0, self.last_accel - G]
    }
    fn altitude(&self) -> f64 {
        -self.z
    }
}

/// A supervisor, a plant, and a ground station that sends hover setpoints when the link is up.
struct Rig {
    sup: Supervisor,
    plant: Plant,
    now: Duration,
    last_setpoint: Option<Duration>,
    link_up: bool,
    out: Option<SupervisorOutput>,
}

impl Rig {
    fn new(h: f64) -> Self {
        Self {
            sup: Supervisor::new(FailsafeConfig::default()),
            plant: Plant::at_altitude(h),
            now: Duration::from_secs(100),
            last_setpoint: None,
            link_up: true,
            out: None,
        }
    }
    fn inputs(&self) -> SupervisorInputs {
        SupervisorInputs {
            link_age: self.last_setpoint.map(|t| self.now - t),
            imu_age: Some(Duration::ZERO),
            euler: [0.0; 3],
            accel: self.plant.accel_reading(),
            // The ground's hover ũ compensates δz (its β estimate).
            setpoint_u_tilde: Some(self.plant.delta_z),
        }
    }
    fn command(&mut self, kind: CommandKind) -> Result<(), Refusal> {
        let inputs = self.inputs();
        self.sup.command(kind, self.now, &inputs)
    }
    fn step(&mut self) -> SupervisorOutput {
        // Setpoints at 50 Hz while the link is up.
        if self.link_up && self.now.as_millis().is_multiple_of(20) {
            self.last_setpoint = Some(self.now);
        }
        let out = self.sup.update(self.now, &self.inputs());
        let u = match out.control {
            Control::Off => None,
            Control::Follow => Some(self.plant.delta_z),
            Control::FollowDescend { u_tilde } | Control::Level { u_tilde } => Some(u_tilde),
        };
        self.plant.step(u, DT.as_secs_f64());
        self.now += DT;
        self.out = Some(out);
        out
    }
    fn run(&mut self, d: Duration) -> SupervisorOutput {
        let end = self.now + d;
        let mut out = self.step();
        while self.now < end {
            out = self.step();
        }
        out
    }
    fn armed_hovering(h: f64) -> Self {
        let mut rig = Rig::new(h);
        rig.run(Duration::from_millis(100));
        assert_eq!(rig.command(CommandKind::Arm), Ok(()));
        let out = rig.run(Duration::from_secs(3));
        assert_eq!(out.control, Control::Follow);
        rig
    }
}

#[test]
fn arm_requires_fresh_setpoints_imu_and_level() {
    let mut sup = Supervisor::new(FailsafeConfig::default());
    let now = Duration::from_secs(1);
    let good = SupervisorInputs {
        link_age: Some(Duration::from_millis(10)),
        imu_age: Some(Duration::from_millis(1)),
        accel: [0.0, 0.0, -G],
        ..Default::default()
    };
    let no_link = SupervisorInputs {
        link_age: None,
        ..good
    };
    assert_eq!(
        sup.command(CommandKind::Arm, now, &no_link),
        Err(Refusal::StaleSetpoints)
    );
    let stale = SupervisorInputs {
        link_age: Some(Duration::from_millis(150)),
        ..good
    };
    assert_eq!(
        sup.command(CommandKind::Arm, now, &stale),
        Err(Refusal::StaleSetpoints)
    );
    let no_imu = SupervisorInputs {
        imu_age: Some(Duration::from_millis(80)),
        ..good
    };
    assert_eq!(
        sup.command(CommandKind::Arm, now, &no_imu),
        Err(Refusal::StaleImu)
    );
    let tilted = SupervisorInputs {
        euler: [0.5, 0.0, 0.0],
        ..good
    };
    assert_eq!(
        sup.command(CommandKind::Arm, now, &tilted),
        Err(Refusal::NotLevel)
    );
    assert_eq!(sup.arm_state(), ArmState::Disarmed);
    assert_eq!(sup.update(now, &good).control, Control::Off);
    assert_eq!(sup.command(CommandKind::Arm, now, &good), Ok(()));
    assert_eq!(sup.arm_state(), ArmState::Armed);
    assert_eq!(sup.update(now, &good).control, Control::Follow);
}

#[test]
fn kill_stops_at_once_and_latches_until_disarm() {
    let mut rig = Rig::armed_hovering(0.5);
    assert_eq!(rig.command(CommandKind::Kill), Ok(()));
    let out = rig.step();
    assert_eq!(out.control, Control::Off);
    assert_eq!(out.arm, ArmState::Killed);
    assert_eq!(rig.command(CommandKind::Arm), Err(Refusal::Killed));
    assert_eq!(rig.command(CommandKind::Land), Err(Refusal::Killed));
    assert_eq!(rig.step().arm, ArmState::Killed);
    assert_eq!(rig.command(CommandKind::Disarm), Ok(()));
    assert_eq!(rig.step().arm, ArmState::Disarmed);
    assert_eq!(rig.command(CommandKind::Arm), Ok(()));
    assert_eq!(rig.step().control, Control::Follow);
}

#[test]
fn disarm_stops_motors() {
    let mut rig = Rig::armed_hovering(0.5);
    assert_eq!(rig.command(CommandKind::Disarm), Ok(()));
    let out = rig.step();
    assert_eq!((out.arm, out.control), (ArmState::Disarmed, Control::Off));
    assert_eq!(rig.command(CommandKind::Land), Err(Refusal::NotFlying));
}

#[test]
fn trim_learns_the_grounds_hover_u_tilde() {
    let rig = Rig::armed_hovering(0.5);
    assert!(
        (rig.sup.trim() - 0.3).abs() < 0.02,
        "trim {}",
        rig.sup.trim()
    );
}

#[test]
fn link_loss_holds_then_levels_and_descends_then_recovers() {
    let mut rig = Rig::armed_hovering(0.5);
    let h0 = rig.plant.altitude();
    rig.link_up = false;
    let loss = rig.last_setpoint.expect("had link");

    // Up to 100 ms of silence: still Nominal (ordinary loss).
    while rig.now < loss + Duration::from_millis(99) {
        assert_eq!(rig.step().failsafe, FailsafeState::Nominal);
    }
    rig.run(Duration::from_millis(2));
    // 0.1 .. 0.5 s: Hold, still following the (held) setpoint.
    while rig.now < loss + Duration::from_millis(499) {
        let out = rig.step();
        assert_eq!(
            (out.failsafe, out.control),
            (FailsafeState::Hold, Control::Follow)
        );
    }
    rig.run(Duration::from_millis(2));
    let out = rig.step();
    assert_eq!(out.failsafe, FailsafeState::LevelDescend);
    assert!(matches!(out.control, Control::Level { .. }));

    // 2.5 s of LevelDescend: descending at about the configured 0.12 m/s, not disarmed.
    let out = rig.run(Duration::from_millis(2500));
    assert_eq!(out.arm, ArmState::Armed);
    let Control::Level { u_tilde } = out.control else {
        panic!("expected Level, got {out:?}")
    };
    assert!(
        (u_tilde - 0.3).abs() < 0.1,
        "steady descent needs ũ ≈ trim, got {u_tilde}"
    );
    assert!(
        (rig.sup.vertical_speed() - 0.12).abs() < 0.02,
        "v̂ {}",
        rig.sup.vertical_speed()
    );
    assert!(
        (rig.plant.v - 0.12).abs() < 0.02,
        "true speed {}",
        rig.plant.v
    );
    let lost = h0 - rig.plant.altitude();
    assert!((0.15..0.35).contains(&lost), "lost {lost} m of altitude");

    // Frames return: Nominal and Follow on the very next tick after a setpoint.
    rig.link_up = true;
    while !rig.now.as_millis().is_multiple_of(20) {
        rig.step();
    }
    let out = rig.step();
    assert_eq!(
        (out.failsafe, out.control),
        (FailsafeState::Nominal, Control::Follow)
    );
    assert_eq!(out.arm, ArmState::Armed);
}

#[test]
fn link_loss_ends_in_touchdown_disarm() {
    let mut rig = Rig::armed_hovering(0.5);
    rig.link_up = false;
    let mut touched_at = None;
    let mut disarm = None;
    for _ in 0..15_000 {
        let out = rig.step();
        if touched_at.is_none() && rig.plant.altitude() <= 0.0 {
            touched_at = Some(rig.now);
        }
        if let Some(reason) = out.auto_disarm {
            disarm = Some((reason, rig.now));
            break;
        }
    }
    let (reason, at) = disarm.expect("disarmed within 15 s");
    let touched = touched_at.expect("reached the floor before disarming");
    assert_eq!(reason, AutoDisarm::Touchdown);
    let delay = at - touched;
    assert!(
        delay >= Duration::from_millis(500) && delay < Duration::from_millis(1500),
        "{delay:?}"
    );
    assert_eq!(rig.sup.arm_state(), ArmState::Disarmed);
    // Link back after touchdown: stays disarmed until a new arm command.
    rig.link_up = true;
    assert_eq!(rig.run(Duration::from_millis(200)).control, Control::Off);
}

#[test]
fn descent_timeout_is_a_backstop() {
    let mut rig = Rig::armed_hovering(50.0);
    rig.link_up = false;
    let loss = rig.now;
    let mut disarm = None;
    for _ in 0..25_000 {
        if let Some(r) = rig.step().auto_disarm {
            disarm = Some((r, rig.now));
            break;
        }
    }
    let (reason, at) = disarm.expect("disarmed");
    assert_eq!(reason, AutoDisarm::DescentTimeout);
    let after = (at - loss).as_secs_f64();
    assert!((20.4..20.7).contains(&after), "{after}");
}

#[test]
fn land_follows_ground_attitude_descends_and_disarms() {
    let mut rig = Rig::armed_hovering(0.3);
    assert_eq!(rig.command(CommandKind::Land), Ok(()));
    let out = rig.step();
    assert_eq!(out.arm, ArmState::Landing);
    assert!(matches!(out.control, Control::FollowDescend { .. }));
    let mut disarmed = false;
    for _ in 0..10_000 {
        if rig.step().auto_disarm == Some(AutoDisarm::Touchdown) {
            disarmed = true;
            break;
        }
    }
    assert!(disarmed);
    assert_eq!(rig.plant.altitude(), 0.0);
}

#[test]
fn imu_loss_cuts_motors() {
    let mut rig = Rig::armed_hovering(0.5);
    let mut inputs = rig.inputs();
    inputs.imu_age = Some(Duration::from_millis(60));
    let out = rig.sup.update(rig.now, &inputs);
    assert_eq!(
        (out.control, out.auto_disarm),
        (Control::Off, Some(AutoDisarm::ImuLost))
    );
    assert_eq!(out.arm, ArmState::Disarmed);
}
