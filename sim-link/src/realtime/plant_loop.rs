//! The simulated vehicle on the wall clock: one 1 kHz tick per millisecond of absolute deadline, ten
//! 0.1 ms RK4 plant steps per tick, IMU out and motor duties in over UDP (the onboard `sim` backend's wire
//! format), pose out to the ground (sim datagrams or NatNet), the ground's mission status in.
//!
//! The tick pipeline is the lockstep runner's, with sockets where the lockstep has function calls:
//! motor duties in → status in → IMU out → mocap out → perturbation at mission time → plant → record.
//! If the thread falls behind (a stall of the machine), it catches up at most [`MAX_CATCH_UP`] ticks at
//! once and then drops the rest, counting them, so simulated time never drifts from the wall clock.

use core::time::Duration;
use std::net::{SocketAddr, UdpSocket};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::{Context, Result};
use ground::pose::natnet::{AxisMap, NatNetVersion};
use ground::pose::sim_pose_wire::{PoseDatagram, StatusDatagram};
use ground::scenario::Scenario;
use nalgebra::{UnitQuaternion, Vector3};
use onboard::backend::sim_imu_wire::{ImuPacket, MotorPacket};
use onboard::vehicle::VehicleParams;

use super::Shared;
use super::link_loop::TapLatest;
use crate::disturbance::{Delta, wrench};
use crate::lockstep::{beta_order, delta_at, gate_of, is_zero};
use crate::metrics::{AIRBORNE_Z_M, Metrics, MetricsAccumulator, Sample};
use crate::natnet_tx::NatNetTx;
use crate::plant::{Airframe, MotorLag, RigidBody, RigidBodyParams, RigidState, VehicleAirframe};
use crate::profile::Profile;
use crate::sensors::{Imu, Mocap};

/// Physics steps per 1 ms tick (10 kHz).
pub const SUBSTEPS: u32 = 10;
/// Ticks the loop may run back to back to catch up after a stall.
pub const MAX_CATCH_UP: u64 = 50;
/// Mission phases in which nothing is recorded (ground `Disarming`, `Done`, `Aborted`).
const PHASE_FINISHED: [u8; 3] = [4, 5, 6];
/// Motor commands older than this stop the motors, like an ESC's signal-loss cut-off [s].
const MOTOR_TIMEOUT: Duration = Duration::from_millis(50);

/// Where pose goes.
#[derive(Debug, Clone)]
pub enum PoseOut {
    /// [`PoseDatagram`]s to the ground's sim pose socket.
    Sim {
        /// The ground's pose address.
        ground: SocketAddr,
    },
    /// NatNet frames, as Motive would send them.
    NatNet {
        /// Destination (unicast address or multicast group with port).
        to: SocketAddr,
        /// Layout.
        version: NatNetVersion,
        /// Streaming id.
        body_id: i32,
        /// NED → Motive mapping (the inverse of the ground's).
        map: AxisMap,
    },
}

/// Settings of the plant thread.
#[derive(Debug, Clone)]
pub struct PlantLoopConfig {
    /// The mission, for its perturbation (17) and start point.
    pub scenario: Scenario,
    /// Realism profile (mocap, IMU, motor lag).
    pub profile: Profile,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// The simulated airframe.
    pub vehicle: VehicleParams,
    /// Pose destination.
    pub pose_out: PoseOut,
    /// Keep the 100 Hz samples (CSV and figures need them).
    pub record: bool,
}

/// The sockets the plant thread owns.
#[derive(Debug)]
pub struct PlantSockets {
    /// Receives [`MotorPacket`]s; IMU goes back to their source.
    pub motor: UdpSocket,
    /// Receives the ground's [`StatusDatagram`]s (for `Sim` it also sends the pose).
    pub status: UdpSocket,
}

/// What the plant thread produced.
#[derive(Debug, Clone)]
pub struct PlantReport {
    /// Figures of merit over the recorded mission.
    pub metrics: Metrics,
    /// 100 Hz samples (empty unless `record`).
    pub samples: Vec<Sample>,
    /// Ticks dropped because the thread fell too far behind [ticks].
    pub ticks_dropped: u64,
    /// Ticks run [ticks].
    pub ticks: u64,
    /// Largest lateness of a tick behind its deadline [ms].
    pub max_lateness_ms: f64,
    /// Motor packets received [packets].
    pub motor_packets: u64,
    /// Datagrams rejected (bad length, magic, version, non-finite) [datagrams].
    pub bad_datagrams: u64,
    /// Pose samples sent [samples].
    pub poses_sent: u64,
    /// IMU samples sent [samples].
    pub imu_sent: u64,
}

struct Counts {
    ticks_dropped: u64,
    ticks: u64,
    max_lateness_ms: f64,
    motor_packets: u64,
    bad_datagrams: u64,
    poses_sent: u64,
    imu_sent: u64,
}

/// Runs until `shared.stopping()`.
pub fn run(
    cfg: PlantLoopConfig,
    sockets: PlantSockets,
    epoch: Instant,
    shared: &Shared,
    latest: &Arc<Mutex<TapLatest>>,
) -> Result<PlantReport> {
    sockets
        .motor
        .set_nonblocking(true)
        .context("motor socket nonblocking")?;
    sockets
        .status
        .set_nonblocking(true)
        .context("status socket nonblocking")?;
    let body_params = RigidBodyParams::from_vehicle(&cfg.vehicle);
    let airframe = VehicleAirframe::new(&cfg.vehicle);
    let r0 = cfg.scenario.reference.sample(0.0);
    let start = RigidState::at_rest(Vector3::new(r0.x[0], r0.y[0], 0.0), r0.psi[0]);
    let mut body = RigidBody::new(body_params, start);
    let dt_tick = 1e-3;
    let dt_plant = dt_tick / f64::from(SUBSTEPS);
    let mut lag = MotorLag::new(cfg.profile.motor_lag_s, dt_plant);
    let mut imu = Imu::new(cfg.profile.imu, cfg.seed);
    let mut mocap = Mocap::new(cfg.profile.mocap, cfg.seed);
    let mut natnet = match &cfg.pose_out {
        PoseOut::NatNet {
            to,
            version,
            body_id,
            map,
        } => Some(NatNetTx::new(*to, *version, *body_id, *map).context("NatNet sender")?),
        PoseOut::Sim { .. } => None,
    };
    let channels = beta_order(&cfg.scenario.perturbation);
    let perturbed = channels.map(|c| !is_zero(c, cfg.scenario.duration_s));
    let mut acc = MetricsAccumulator::new(perturbed);
    let mut samples = Vec::with_capacity(if cfg.record { 12_000 } else { 0 });

    let mut duty = [0.0f64; 4];
    let mut onboard_addr: Option<SocketAddr> = None;
    let mut status: Option<StatusDatagram> = None;
    let mut prev_vel = body.state().vel;
    let mut last_motor_at = Duration::ZERO;
    let mut report = Counts {
        ticks_dropped: 0,
        ticks: 0,
        max_lateness_ms: 0.0,
        motor_packets: 0,
        bad_datagrams: 0,
        poses_sent: 0,
        imu_sent: 0,
    };
    let mut pose_frame = 0u32;
    let mut imu_seq = 0u32;
    let mut buf = [0u8; 256];
    let mut k: u64 = 0;
    let mut first_sample_t: Option<f64> = None;
    let mut last_sample_t = 0.0;

    while !shared.stopping() {
        let deadline = Duration::from_micros(k * 1000);
        let now_wall = epoch.elapsed();
        if now_wall < deadline {
            std::thread::sleep(deadline - now_wall);
        } else {
            let late = now_wall - deadline;
            report.max_lateness_ms = report.max_lateness_ms.max(late.as_secs_f64() * 1e3);
            let behind = late.as_micros() as u64 / 1000;
            if behind > MAX_CATCH_UP {
                report.ticks_dropped += behind;
                k += behind;
                continue;
            }
        }
        let now = deadline;
        report.ticks += 1;

        // 1. Motor duties from the onboard daemon (the newest wins).
        loop {
            match sockets.motor.recv_from(&mut buf) {
                Ok((n, from)) => match MotorPacket::decode(&buf[..n]) {
                    Ok(p) => {
                        report.motor_packets += 1;
                        onboard_addr = Some(from);
                        last_motor_at = now;
                        duty = if p.armed {
                            p.duty.map(f64::from)
                        } else {
                            [0.0; 4]
                        };
                    }
                    Err(_) => report.bad_datagrams += 1,
                },
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => break,
                Err(e) => return Err(e).context("motor socket"),
            }
        }
        // 2. Mission status from the ground.
        loop {
            match sockets.status.recv_from(&mut buf) {
                Ok((n, _)) => match StatusDatagram::decode(&buf[..n]) {
                    Ok(st) => {
                        shared.set_mission_phase(st.phase);
                        if st.mission_t.is_finite() {
                            let start = now.as_secs_f64() - st.mission_t;
                            shared.set_mission_start_us((start.max(0.0) * 1e6) as u64);
                        }
                        status = Some(st);
                    }
                    Err(_) => report.bad_datagrams += 1,
                },
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => break,
                Err(e) => return Err(e).context("status socket"),
            }
        }
        if now.saturating_sub(last_motor_at) > MOTOR_TIMEOUT {
            // ESCs stop a motor whose command stream stops (the onboard daemon died or hung).
            duty = [0.0; 4];
        }
        let mission_t = shared
            .mission_start_us()
            .map(|s| now.as_secs_f64() - s as f64 * 1e-6);
        let state = *body.state();

        // 3. IMU to the onboard daemon.
        if let Some(addr) = onboard_addr {
            let e = imu.read(&state);
            let accel_world = (state.vel - prev_vel) / dt_tick;
            let g = Vector3::new(0.0, 0.0, body_params.gravity);
            let specific = state.attitude().inverse() * (accel_world - g);
            let pkt = ImuPacket {
                seq: imu_seq,
                time_us: now.as_micros() as u64,
                euler: [e.phi as f32, e.theta as f32, e.psi as f32],
                euler_rates: [e.phi_rate as f32, e.theta_rate as f32, e.psi_rate as f32],
                gyro: [
                    state.omega.x as f32,
                    state.omega.y as f32,
                    state.omega.z as f32,
                ],
                accel: [specific.x as f32, specific.y as f32, specific.z as f32],
            };
            imu_seq = imu_seq.wrapping_add(1);
            if sockets.motor.send_to(&pkt.encode(), addr).is_ok() {
                report.imu_sent += 1;
            }
        }
        prev_vel = state.vel;

        // 4. Mocap to the ground (the model delivers each capture after its latency).
        if let Some(m) = mocap.update(now, &state) {
            pose_frame = pose_frame.wrapping_add(1);
            let sent = match (&cfg.pose_out, natnet.as_mut()) {
                (PoseOut::Sim { ground }, _) => {
                    let d = PoseDatagram {
                        frame: pose_frame,
                        latency: now.saturating_sub(m.captured_at),
                        pos: m.pos,
                        psi: m.psi,
                    };
                    sockets.status.send_to(&d.encode(), ground).is_ok()
                }
                (PoseOut::NatNet { .. }, Some(tx)) => {
                    let e = state.euler();
                    let att = UnitQuaternion::from_euler_angles(e.phi, e.theta, m.psi);
                    tx.send(m.captured_at.as_secs_f64(), &m.pos, &att).is_ok()
                }
                (PoseOut::NatNet { .. }, None) => false,
            };
            if sent {
                report.poses_sent += 1;
            }
        }

        // 5. Perturbation (17) at mission time, held for the millisecond.
        let delta = match mission_t {
            Some(t) if t >= 0.0 => delta_at(&cfg.scenario.perturbation, t),
            _ => Delta::default(),
        };
        let e = state.euler();
        let dist = wrench(&delta, e.phi, e.theta, &body_params);

        // 6. Plant at 10 kHz.
        let command = duty.map(|d| airframe.duty_to_thrust(d.clamp(0.0, 1.0)));
        let steady = airframe.unmix(&command);
        for _ in 0..SUBSTEPS {
            let input = if cfg.profile.motor_lag_s > 0.0 {
                airframe.unmix(&lag.step(&command))
            } else {
                steady
            };
            body.step(&input, &dist, dt_plant);
        }

        // 7. Record the mission at 100 Hz.
        let pwm_pct = duty.map(|d| 100.0 * d);
        let finished = PHASE_FINISHED.contains(&shared.mission_phase());
        if let (Some(t), Some(st)) = (mission_t, status.as_ref())
            && t >= 0.0
            && !finished
        {
            acc.observe_pwm(&pwm_pct, st.ref_pos.z <= -AIRBORNE_Z_M);
            if k.is_multiple_of(10) {
                let tap = latest.lock().map(|l| *l).unwrap_or_default();
                let sp = tap.setpoint.unwrap_or_default();
                let e = state.euler();
                let s = Sample {
                    t,
                    pos_d: st.ref_pos.into(),
                    pos: state.pos.into(),
                    psi_d: st.ref_psi,
                    psi: e.psi,
                    theta_d: f64::from(sp.theta_d),
                    phi_d: f64::from(sp.phi_d),
                    theta: e.theta,
                    phi: e.phi,
                    theta_rate_d: f64::from(sp.theta_rate_d),
                    phi_rate_d: f64::from(sp.phi_rate_d),
                    theta_rate: e.theta_rate,
                    phi_rate: e.phi_rate,
                    psi_rate: e.psi_rate,
                    u_tilde: f64::from(sp.u_tilde),
                    tau_psi_tilde: f64::from(sp.tau_psi_tilde),
                    pwm_pct,
                    delta,
                    gate: channels.map(|c| gate_of(c, t)),
                    beta: [
                        f64::from(st.beta12[0]),
                        f64::from(st.beta12[1]),
                        f64::from(st.beta12[2]),
                        f64::from(st.beta12[3]),
                        f64::from(tap.beta3[0]),
                        f64::from(tap.beta3[1]),
                    ],
                };
                acc.observe_sample(&s);
                first_sample_t.get_or_insert(t);
                last_sample_t = t;
                if cfg.record {
                    samples.push(s);
                }
            }
            acc.check_crash(t, &state.pos.into(), state.cos_tilt(), &duty);
        }
        if k.is_multiple_of(100) {
            let err = status
                .as_ref()
                .map(|st| (st.ref_pos - state.pos).norm())
                .unwrap_or(f64::NAN);
            let phase = shared.mission_phase();
            shared.set_plant_progress(
                mission_t.unwrap_or(f64::NAN),
                phase,
                err,
                -state.pos.z,
                pwm_pct,
            );
        }
        k += 1;
    }

    let flown = first_sample_t.map(|f| last_sample_t - f).unwrap_or(0.0);
    let metrics = acc.finish(
        &cfg.scenario.name,
        cfg.profile.name,
        cfg.seed,
        flown,
        epoch.elapsed().as_secs_f64(),
        Default::default(),
    );
    Ok(PlantReport {
        metrics,
        samples,
        ticks_dropped: report.ticks_dropped,
        ticks: report.ticks,
        max_lateness_ms: report.max_lateness_ms,
        motor_packets: report.motor_packets,
        bad_datagrams: report.bad_datagrams,
        poses_sent: report.poses_sent,
        imu_sent: report.imu_sent,
    })
}
