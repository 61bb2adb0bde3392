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
    /// θd, φd of the setpoint the hold gives [rad].
    held_tilt: [f64; 2],
    /// The ground's ũ [m/s²]: what hover costs as the ground knows it (δz before any push).
    ground_u: f64,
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
            held_tilt: [0.0; 2],
            ground_u: 0.3,
        }
    }
    fn inputs(&self) -> SupervisorInputs {
        SupervisorInputs {
            link_age: self.last_setpoint.map(|t| self.now - t),
            imu_age: Some(Duration::ZERO),
            euler: [0.0; 3],
            tilt_trig: None,
            heading_trig: None,
            accel: self.plant.accel_reading(),
            // The ground's hover ũ compensates δz (its β estimate).
            setpoint_u_tilde: Some(self.ground_u),
            held_tilt: Some(self.held_tilt),
            preflight_failed: None,
            preview: false,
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
            // The ground flies hover: its ũ is what it knows hover costs.
            Control::Follow | Control::Hold { .. } => Some(self.ground_u),
            Control::FollowDescend { u_tilde } | Control::Level { u_tilde, .. } => Some(u_tilde),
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
        link_age: Some(crate::failsafe_config::DEFAULT_STALE_AFTER + Duration::from_millis(50)),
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

/// A failed pre-flight check refuses the Arm with it (after the supervisor's own reasons), and
/// the refusal's code names the check; the motors never run: no tick is armed.
#[test]
fn a_failed_preflight_refuses_arm_with_the_check_and_no_tick_is_armed() {
    use crate::preflight::PreflightRefusal;
    use protocol::{PreflightCheck, RefusalReason};
    let mut sup = Supervisor::new(FailsafeConfig::default());
    let mut now = Duration::from_secs(1);
    let good = SupervisorInputs {
        link_age: Some(Duration::from_millis(10)),
        imu_age: Some(Duration::from_millis(1)),
        accel: [0.0, 0.0, -G],
        ..Default::default()
    };
    let still = PreflightRefusal::GyroNotStill {
        rate: 0.3,
        limit: 0.1,
    };
    let failing = SupervisorInputs {
        preflight_failed: Some(still),
        ..good
    };
    let r = sup
        .command(CommandKind::Arm, now, &failing)
        .expect_err("refused");
    assert_eq!(r, Refusal::Preflight(still));
    assert_eq!(
        r.reason(),
        RefusalReason::Preflight(PreflightCheck::GyroNotStill)
    );
    assert_eq!(
        r.to_string(),
        "pre-flight failed: gyro not still: 0.300 rad/s > preflight.gyro_still_rad_s = 0.1 \
         (keep the vehicle still)"
    );
    // Stale setpoints are named first: the ground can fix those.
    let both = SupervisorInputs {
        link_age: None,
        ..failing
    };
    assert_eq!(
        sup.command(CommandKind::Arm, now, &both),
        Err(Refusal::StaleSetpoints)
    );
    for _ in 0..100 {
        let out = sup.update(now, &failing);
        assert_eq!((out.arm, out.control), (ArmState::Disarmed, Control::Off));
        now += DT;
    }
    // Once the check passes, the same Arm is accepted.
    assert_eq!(sup.command(CommandKind::Arm, now, &good), Ok(()));
    assert_eq!(sup.update(now, &good).control, Control::Follow);
    // In flight the verdict does not matter (it refuses arming only).
    now += DT;
    assert_eq!(sup.update(now, &failing).control, Control::Follow);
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
    let mut rig = Rig::armed_hovering(2.0);
    let h0 = rig.plant.altitude();
    rig.link_up = false;
    let loss = rig.last_setpoint.expect("had link");

    // Up to `stale_after` (200 ms) of silence: still Nominal (ordinary loss).
    let stale = crate::failsafe_config::DEFAULT_STALE_AFTER;
    while rig.now < loss + stale - Duration::from_millis(1) {
        assert_eq!(rig.step().failsafe, FailsafeState::Nominal);
    }
    rig.run(Duration::from_millis(2));
    // 0.2 .. 0.5 s: Hold, still following the (held) setpoint.
    while rig.now < loss + Duration::from_millis(499) {
        let out = rig.step();
        assert_eq!(out.failsafe, FailsafeState::Hold);
        assert!(matches!(out.control, Control::Hold { .. }), "{out:?}");
    }
    rig.run(Duration::from_millis(2));
    let out = rig.step();
    assert_eq!(out.failsafe, FailsafeState::LevelDescend);
    assert!(matches!(out.control, Control::Level { .. }));

    // 2.5 s of LevelDescend: descending at about the configured 0.2 m/s, not disarmed.
    let out = rig.run(Duration::from_millis(2500));
    assert_eq!(out.arm, ArmState::Armed);
    let Control::Level { u_tilde, .. } = out.control else {
        panic!("expected Level, got {out:?}")
    };
    assert!(
        (u_tilde - 0.3).abs() < 0.1,
        "steady descent needs ũ ≈ trim, got {u_tilde}"
    );
    assert!(
        // Measured 0.225 m/s: the PI loop (ζ = 1) still settling from the integral the
        // hover-to-descent ramp built up.
        (rig.sup.vertical_speed() - 0.2).abs() < 0.035,
        "v̂ {}",
        rig.sup.vertical_speed()
    );
    assert!(
        (rig.plant.v - 0.2).abs() < 0.035,
        "true speed {}",
        rig.plant.v
    );
    let lost = h0 - rig.plant.altitude();
    // Measured 0.45 m: ≈ 0.2 m/s for 2.5 s less the ramp from hover.
    assert!((0.38..0.5).contains(&lost), "lost {lost} m of altitude");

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
fn an_overdue_descent_is_reported_once_and_not_cut() {
    let mut rig = Rig::armed_hovering(50.0);
    rig.link_up = false;
    let loss = rig.now;
    let mut overdue = Vec::new();
    for _ in 0..25_000 {
        let out = rig.step();
        assert_eq!(out.auto_disarm, None, "cut in the air at {:?}", rig.now);
        if out.descent_overdue {
            overdue.push(rig.now);
        }
    }
    assert_eq!(overdue.len(), 1, "{overdue:?}");
    // 0.5 s to LevelDescend, then `descent_timeout_s` = 20 s.
    let after = (overdue[0] - loss).as_secs_f64();
    assert!((20.4..20.7).contains(&after), "{after}");
    assert_eq!(rig.sup.arm_state(), ArmState::Armed);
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
fn imu_loss_cuts_motors_only_after_imu_lost_s() {
    let mut rig = Rig::armed_hovering(0.5);
    let mut inputs = rig.inputs();
    // Beyond `imu_timeout_s` (arming) but within `imu_lost_s` = 0.6 s: coasted, still flying.
    inputs.imu_age = Some(Duration::from_millis(599));
    assert_eq!(rig.sup.update(rig.now, &inputs).control, Control::Follow);
    inputs.imu_age = Some(Duration::from_millis(600));
    let out = rig.sup.update(rig.now, &inputs);
    assert_eq!(
        (out.control, out.auto_disarm),
        (Control::Off, Some(AutoDisarm::ImuLost))
    );
    assert_eq!(out.arm, ArmState::Disarmed);
}

#[test]
fn arm_while_armed_or_landing_is_refused_as_such() {
    let mut rig = Rig::new(0.5);
    rig.run(Duration::from_millis(100));
    assert_eq!(rig.command(CommandKind::Arm), Ok(()));
    // The ground's resend of the same Arm (its ack lost) within 3 s: accepted, no change.
    rig.run(Duration::from_millis(2_900));
    assert_eq!(rig.command(CommandKind::Arm), Ok(()));
    assert_eq!(rig.step().arm, ArmState::Armed);
    // Later: a new ground's Arm on a flying vehicle.
    rig.run(Duration::from_millis(200));
    assert_eq!(rig.command(CommandKind::Arm), Err(Refusal::AlreadyArmed));
    assert_eq!(rig.step().arm, ArmState::Armed);
    assert_eq!(rig.command(CommandKind::Land), Ok(()));
    assert_eq!(rig.command(CommandKind::Arm), Err(Refusal::AlreadyArmed));
    assert_eq!(rig.step().arm, ArmState::Landing);
}

#[test]
fn the_stage_reads_nominal_while_disarmed_at_boot_and_after_touchdown() {
    let mut rig = Rig::new(0.0);
    rig.link_up = false;
    // Boot, no setpoint ever: disarmed, and not "LevelDescend".
    let out = rig.run(Duration::from_secs(1));
    assert_eq!(
        (out.arm, out.failsafe),
        (ArmState::Disarmed, FailsafeState::Nominal)
    );
    let mut rig = Rig::armed_hovering(0.3);
    rig.link_up = false;
    let mut landed = false;
    for _ in 0..10_000 {
        let out = rig.step();
        if out.auto_disarm == Some(AutoDisarm::Touchdown) {
            landed = true;
            assert_eq!(out.failsafe, FailsafeState::Nominal);
        }
    }
    assert!(landed);
    assert_eq!(rig.sup.failsafe_state(), FailsafeState::Nominal);
}

#[test]
fn hold_decays_the_held_tilt_towards_level_and_bounds_it() {
    let mut rig = Rig::armed_hovering(2.0);
    // The last frame asked for 17°, beyond the 15° bound.
    rig.held_tilt = [0.3, -0.1];
    rig.link_up = false;
    let loss = rig.last_setpoint.expect("had link");
    let mut seen = Vec::new();
    while rig.now < loss + Duration::from_millis(499) {
        if let Control::Hold { theta_d, phi_d } = rig.step().control {
            seen.push((rig.now - loss, theta_d, phi_d));
        }
    }
    let (_, t0, p0) = seen[0];
    assert!(
        (t0 - 0.26).abs() < 1e-9 && (p0 + 0.1).abs() < 0.01,
        "{:?}",
        seen[0]
    );
    let (at, t1, p1) = *seen.last().expect("held");
    // exp(−0.3 s / 0.2 s) = 0.223 of 0.3 rad after 0.3 s of Hold (0.2 .. 0.5 s).
    assert!(at >= Duration::from_millis(498), "{at:?}");
    assert!(
        (t1 - 0.3 * (-1.5f64).exp()).abs() < 0.005,
        "θd {t1} at {at:?}"
    );
    assert!((p1 + 0.1 * (-1.5f64).exp()).abs() < 0.005, "φd {p1}");
    assert!(seen.windows(2).all(|w| w[1].1 <= w[0].1), "θd not decaying");
}

#[test]
fn a_3_s_outage_at_0_56_m_descends_without_a_mid_air_touchdown() {
    // Issue 10: "pose lost 3 s" hovered at 0.56 m, touchdown was declared in mid-air and the
    // motors cut. With the PI loop the vehicle keeps descending and the link comes back.
    let mut rig = Rig::armed_hovering(0.56);
    rig.link_up = false;
    for _ in 0..3000 {
        assert_eq!(
            rig.step().auto_disarm,
            None,
            "cut at {:.3} m",
            rig.plant.altitude()
        );
    }
    // Measured 0.08 m above the floor after 3 s (≈ 0.2 m/s for 2.5 s).
    let h = rig.plant.altitude();
    assert!((0.02..0.2).contains(&h), "at {h} m");
    rig.link_up = true;
    let out = rig.run(Duration::from_millis(100));
    assert_eq!(
        (out.arm, out.failsafe),
        (ArmState::Armed, FailsafeState::Nominal)
    );
}

#[test]
fn a_mid_air_hover_is_never_a_touchdown_and_an_updraft_is_descended_through() {
    // An unknown upward push of 0.5 m/s² that the trim never saw: the P term alone would leave
    // a climb; the integral takes it out and the vehicle lands. No touchdown above the floor.
    let mut rig = Rig::armed_hovering(1.5);
    rig.plant.delta_z = 0.3 + 0.5;
    rig.link_up = false;
    let mut touchdown = None;
    for _ in 0..30_000 {
        let out = rig.step();
        if out.auto_disarm.is_some() {
            touchdown = Some((out.auto_disarm, rig.plant.altitude()));
            break;
        }
    }
    assert_eq!(touchdown, Some((Some(AutoDisarm::Touchdown), 0.0)));
}

#[test]
fn a_tilt_beyond_cut_tilt_cuts_and_anything_less_keeps_flying() {
    let mut rig = Rig::armed_hovering(1.0);
    let mut inputs = rig.inputs();
    inputs.euler = [1.2, 0.0, 0.0];
    assert_eq!(rig.sup.update(rig.now, &inputs).auto_disarm, None);
    inputs.euler = [0.0, -1.35, 0.0];
    let out = rig.sup.update(rig.now + DT, &inputs);
    assert_eq!(
        (out.auto_disarm, out.control),
        (Some(AutoDisarm::Tumbled), Control::Off)
    );
}

/// With a valid preview on board the link stages come at `preview_stale_after_s` /
/// `preview_level_after_s` (1.5 s / 2 s by default); without one exactly at `stale_after_s` /
/// `level_after_s` (0.2 s / 0.5 s), and the Hold decay counts from the stage's own start.
#[test]
fn a_valid_preview_moves_the_link_stages_later_and_none_keeps_todays() {
    let ms = Duration::from_millis;
    for preview in [false, true] {
        let mut sup = Supervisor::new(FailsafeConfig::default());
        let at = |age: u64| SupervisorInputs {
            link_age: Some(ms(age)),
            imu_age: Some(ms(1)),
            accel: [0.0, 0.0, -G],
            held_tilt: Some([0.1, 0.0]),
            preview,
            ..Default::default()
        };
        let now = Duration::from_secs(1);
        assert_eq!(sup.command(CommandKind::Arm, now, &at(10)), Ok(()));
        let stages: Vec<FailsafeState> = [199, 200, 499, 500, 1499, 1500, 1999, 2000]
            .iter()
            .enumerate()
            .map(|(i, &a)| sup.update(now + ms(i as u64), &at(a)).failsafe)
            .collect();
        use FailsafeState::{Hold, LevelDescend as Ld, Nominal};
        let want = if preview {
            [Nominal, Nominal, Nominal, Nominal, Nominal, Hold, Hold, Ld]
        } else {
            [Nominal, Hold, Hold, Ld, Ld, Ld, Ld, Ld]
        };
        assert_eq!(stages, want, "preview {preview}");
    }
    // The Hold's decay starts at the preview's stale time: at its start the tilt is undecayed.
    let mut sup = Supervisor::new(FailsafeConfig::default());
    let inputs = |age: u64| SupervisorInputs {
        link_age: Some(ms(age)),
        imu_age: Some(ms(1)),
        accel: [0.0, 0.0, -G],
        held_tilt: Some([0.1, 0.0]),
        preview: true,
        ..Default::default()
    };
    let now = Duration::from_secs(1);
    assert_eq!(sup.command(CommandKind::Arm, now, &inputs(10)), Ok(()));
    match sup.update(now, &inputs(1500)).control {
        Control::Hold { theta_d, .. } => assert_eq!(theta_d, 0.1),
        c => panic!("{c:?}"),
    }
}
