//! The simulated vehicle on the wall clock: one 1 kHz tick per millisecond of absolute deadline,
//! IMU out and motor duties in over UDP (the onboard `sim` backend's wire format), pose out to the
//! ground (sim datagrams or NatNet), the ground's mission status in.
//!
//! The tick itself is [`PlantNode`], sans-IO: the same [`SimVehicle`] the lockstep steps, with
//! datagrams where the lockstep has function calls. What differs from the lockstep is only what
//! real time brings: the duties applied in a tick are the newest the onboard daemon sent (computed
//! from an earlier IMU sample, not this tick's), mission time comes from the ground's status
//! datagrams, and duties travel as `f32`. If the thread falls behind (a stall of the machine), it
//! catches up at most [`MAX_CATCH_UP`] ticks at once and then drops the rest, counting them, so
//! simulated time never drifts from the wall clock.

use core::time::Duration;
use std::net::{SocketAddr, UdpSocket};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::{Context, Result};
use ground::pose::sim_pose_wire::{PoseDatagram, StatusDatagram};
use ground::scenario::Scenario;
use ground::station::MissionPhase;
use nalgebra::UnitQuaternion;
use onboard::backend::sim_imu_wire::{ImuPacket, MotorPacket};
use onboard::vehicle::VehicleParams;

use super::Shared;
use super::link_loop::TapLatest;
use crate::faults::FaultPlan;
use crate::metrics::{Metrics, Sample};
use crate::natnet_tx::{NatNetTx, NatNetTxConfig, TxTimes};
use crate::plant::{RigidBodyParams, VehicleAirframe};
use crate::profile::Profile;
use crate::realtime::mission_clock::MissionClock;
use crate::sensors::{ImuReading, MocapSample};
use crate::sim_vehicle::{MissionView, Observed, SimVehicle, SimVehicleConfig};

/// Ticks the loop may run back to back to catch up after a stall.
pub const MAX_CATCH_UP: u64 = 50;
/// Motor commands older than this stop the motors, like an ESC's signal-loss cut-off [s].
pub const MOTOR_TIMEOUT: Duration = Duration::from_millis(50);
/// With no telemetry for longer than this the plant thread cannot see the vehicle's failsafe (a
/// link outage cuts telemetry too) and, the onboard failsafe levelling after 0.5 s without
/// setpoints, marks the vehicle off the reference: outcome crashes are not judged (metrics).
pub const TELEMETRY_BLIND: Duration = Duration::from_millis(500);

/// Where pose goes.
#[derive(Debug, Clone)]
pub enum PoseOut {
    /// [`PoseDatagram`]s to the ground's sim pose socket.
    Sim {
        /// The ground's pose address.
        ground: SocketAddr,
    },
    /// NatNet frames and Motive's command channel, as Motive would serve them.
    NatNet {
        /// The stand-in's sockets, version and rigid body.
        tx: NatNetTxConfig,
    },
}

impl PoseOut {
    /// The NatNet stand-in's command address (the ground's `--natnet-server`).
    pub fn natnet_server(&self) -> Option<SocketAddr> {
        match self {
            PoseOut::NatNet { tx } => Some(tx.command),
            PoseOut::Sim { .. } => None,
        }
    }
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
    /// The simulated airframe, before the profile's `plant` scales.
    pub vehicle: VehicleParams,
    /// Scheduled IMU outages (link outages are the link thread's).
    pub faults: FaultPlan,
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

/// What the plant thread counted (in `link.json` under these names).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct PlantCounts {
    /// Ticks run [ticks].
    #[serde(rename = "plant_ticks")]
    pub ticks: u64,
    /// Ticks dropped because the thread fell too far behind [ticks].
    #[serde(rename = "plant_ticks_dropped")]
    pub ticks_dropped: u64,
    /// Largest lateness of a tick behind its deadline [ms].
    #[serde(rename = "plant_max_lateness_ms")]
    pub max_lateness_ms: f64,
    /// Motor packets received [packets].
    pub motor_packets: u64,
    /// IMU samples sent [samples].
    pub imu_sent: u64,
    /// Pose samples sent [samples].
    pub poses_sent: u64,
    /// Datagrams rejected (bad length, magic, version, non-finite) [datagrams].
    pub bad_datagrams: u64,
}

/// What the plant thread produced.
#[derive(Debug, Clone)]
pub struct PlantReport {
    /// Figures of merit over the recorded mission.
    pub metrics: Metrics,
    /// 100 Hz samples (empty unless `record`).
    pub samples: Vec<Sample>,
    /// Tick timing and datagram counts.
    pub counts: PlantCounts,
}

/// What one tick hands to the sockets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOut {
    /// The IMU datagram for the onboard daemon (`None` during an IMU outage).
    pub imu: Option<ImuPacket>,
    /// A mocap pose for the ground, with its frame number.
    pub pose: Option<(u32, MocapSample)>,
}

/// The plant thread's tick without sockets or clocks: motor packets and ground status in,
/// IMU and pose out, the [`SimVehicle`] in between.
pub struct PlantNode<'a> {
    vehicle: SimVehicle<'a>,
    duty: [f64; 4],
    last_motor_at: Option<Duration>,
    status: Option<StatusDatagram>,
    mission: MissionClock,
    imu_seq: u32,
    pose_frame: u32,
}

impl<'a> PlantNode<'a> {
    /// A node around `vehicle`.
    pub fn new(vehicle: SimVehicle<'a>) -> Self {
        Self {
            vehicle,
            duty: [0.0; 4],
            last_motor_at: None,
            status: None,
            mission: MissionClock::default(),
            imu_seq: 0,
            pose_frame: 0,
        }
    }

    /// The vehicle inside.
    pub fn vehicle(&self) -> &SimVehicle<'a> {
        &self.vehicle
    }

    /// Takes the vehicle out (for its metrics and samples).
    pub fn into_vehicle(self) -> SimVehicle<'a> {
        self.vehicle
    }

    /// A motor packet arrived at `now`: its duties hold until the next one (zero when disarmed).
    pub fn handle_motor(&mut self, p: &MotorPacket, now: Duration) {
        self.last_motor_at = Some(now);
        self.duty = if p.armed {
            p.duty.map(f64::from)
        } else {
            [0.0; 4]
        };
    }

    /// A status datagram from the ground arrived at `now`. The first one with a mission time fixes
    /// the mission start on this clock, later ones move it when the ground's clock stood still
    /// ([`MissionClock`]); returns it.
    pub fn handle_status(&mut self, st: StatusDatagram, now: Duration) -> Option<Duration> {
        self.mission.on_status(st.mission_t, now);
        self.status = Some(st);
        self.mission.start()
    }

    /// Mission time at `now` [s], once the ground has reported its start.
    pub fn mission_t(&self, now: Duration) -> Option<f64> {
        self.mission.at(now)
    }

    /// The ground's mission phase, as its status last reported it.
    pub fn phase(&self) -> Option<MissionPhase> {
        self.status.and_then(|s| MissionPhase::from_code(s.phase))
    }

    /// The duties in force (after the ESC signal-loss cut-off).
    pub fn duty(&self) -> [f64; 4] {
        self.duty
    }

    /// Step 1 of a tick: sensors at `now`, as datagrams.
    pub fn sense(&mut self, now: Duration) -> TickOut {
        let sensed = self.vehicle.sense(now, self.mission_t(now));
        let imu = sensed.imu.map(|r| {
            let p = imu_packet(self.imu_seq, now, &r);
            self.imu_seq = self.imu_seq.wrapping_add(1);
            p
        });
        let pose = sensed.pose.map(|m| {
            self.pose_frame = self.pose_frame.wrapping_add(1);
            (self.pose_frame, m)
        });
        TickOut { imu, pose }
    }

    /// Step 2 of a tick: the plant over the next millisecond under the newest duties.
    pub fn step(&mut self, now: Duration, link: &TapLatest) {
        if self
            .last_motor_at
            .is_none_or(|at| now.saturating_sub(at) > MOTOR_TIMEOUT)
        {
            // ESCs stop a motor whose command stream stops (the onboard daemon died or hung).
            self.duty = [0.0; 4];
        }
        let observed = Observed {
            setpoint: link.setpoint,
            beta12: self.status.map(|s| s.beta12).unwrap_or_default(),
            beta3: link.beta3,
            failsafe: link.failsafe,
            off_reference: self.phase() == Some(MissionPhase::Landing)
                || link
                    .telemetry_at
                    .is_some_and(|at| now.saturating_sub(at) > TELEMETRY_BLIND),
        };
        let mission = MissionView {
            t: self.mission_t(now),
            finished: self.phase().is_some_and(MissionPhase::flight_over),
        };
        self.vehicle.step(&self.duty, mission, &observed);
    }
}

/// The datagram the onboard `sim` backend reads.
pub fn imu_packet(seq: u32, now: Duration, r: &ImuReading) -> ImuPacket {
    let a = &r.attitude;
    ImuPacket {
        seq,
        time_us: now.as_micros() as u64,
        euler: [a.phi as f32, a.theta as f32, a.psi as f32],
        euler_rates: [a.phi_rate as f32, a.theta_rate as f32, a.psi_rate as f32],
        gyro: r.gyro.map(|v| v as f32),
        accel: r.accel.map(|v| v as f32),
    }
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
    // The plant: the airframe with the profile's `plant` scales (bit-identical at scale 1).
    let plant = cfg.profile.plant.plant_of(&cfg.vehicle);
    let airframe = VehicleAirframe::new(&plant);
    let vehicle = SimVehicle::new(SimVehicleConfig {
        scenario: &cfg.scenario,
        profile: &cfg.profile,
        seed: cfg.seed,
        body: RigidBodyParams::from_vehicle(&plant),
        airframe: &airframe,
        faults: &cfg.faults,
        record: cfg.record,
    });
    let mut node = PlantNode::new(vehicle);
    let mut natnet = match &cfg.pose_out {
        PoseOut::NatNet { tx } => Some(
            NatNetTx::new(tx.clone())
                .with_context(|| format!("NatNet stand-in on {}", tx.command))?,
        ),
        PoseOut::Sim { .. } => None,
    };
    let mut onboard_addr: Option<SocketAddr> = None;
    let mut report = PlantCounts::default();
    let mut buf = [0u8; 256];
    let mut k: u64 = 0;

    while !shared.stopping() {
        let deadline = Duration::from_millis(k);
        let now_wall = epoch.elapsed();
        if now_wall < deadline {
            std::thread::sleep(deadline - now_wall);
        } else {
            let late = now_wall - deadline;
            report.max_lateness_ms = report.max_lateness_ms.max(late.as_secs_f64() * 1e3);
            let behind = late.as_millis() as u64;
            if behind > MAX_CATCH_UP {
                report.ticks_dropped += behind;
                k += behind;
                continue;
            }
        }
        let now = deadline;
        report.ticks += 1;

        // 1. Motor duties from the onboard daemon (the newest wins).
        while let Some((n, from)) = recv(&sockets.motor, &mut buf).context("motor socket")? {
            match MotorPacket::decode(&buf[..n]) {
                Ok(p) => {
                    report.motor_packets += 1;
                    onboard_addr = Some(from);
                    node.handle_motor(&p, now);
                }
                Err(_) => report.bad_datagrams += 1,
            }
        }
        // 2. Mission status from the ground.
        while let Some((n, _)) = recv(&sockets.status, &mut buf).context("status socket")? {
            match StatusDatagram::decode(&buf[..n]) {
                Ok(st) => {
                    shared.set_mission_phase(st.phase);
                    if let Some(start) = node.handle_status(st, now) {
                        shared.set_mission_start_us(start.as_micros() as u64);
                    }
                }
                Err(_) => report.bad_datagrams += 1,
            }
        }

        // 3. Sensors out: IMU to the onboard daemon, mocap to the ground (NatNet: to the clients
        //    connected on the command channel, or the group).
        if let Some(tx) = natnet.as_mut() {
            tx.poll_commands(now);
        }
        let out = node.sense(now);
        if let (Some(addr), Some(pkt)) = (onboard_addr, out.imu)
            && sockets.motor.send_to(&pkt.encode(), addr).is_ok()
        {
            report.imu_sent += 1;
        }
        if let Some((frame, m)) = out.pose {
            let sent = match (&cfg.pose_out, natnet.as_mut()) {
                (PoseOut::Sim { ground }, _) => {
                    let d = PoseDatagram {
                        frame,
                        latency: now.saturating_sub(m.captured_at),
                        pos: m.pos,
                        psi: m.psi,
                    };
                    sockets.status.send_to(&d.encode(), ground).is_ok()
                }
                (PoseOut::NatNet { .. }, Some(tx)) => {
                    let e = node.vehicle().state().euler();
                    let att = UnitQuaternion::from_euler_angles(e.phi, e.theta, m.psi);
                    // Stamped like Motive: mid-exposure at capture, transmit now, so the
                    // ground's stamp latency is the simulated mocap latency.
                    let times = TxTimes {
                        capture: m.captured_at,
                        transmit: now,
                    };
                    tx.send(times, &m.pos, &att).is_ok_and(|n| n > 0)
                }
                (PoseOut::NatNet { .. }, None) => false,
            };
            if sent {
                report.poses_sent += 1;
            }
        }

        // 4. The plant over this millisecond.
        let tap = latest.lock().map(|l| *l).unwrap_or_default();
        let state = *node.vehicle().state();
        node.step(now, &tap);

        if k.is_multiple_of(100) {
            let mission_t = node.mission_t(now);
            let err = mission_t
                .map(|t| {
                    let r = cfg.scenario.reference.sample(t);
                    let pos_d = nalgebra::Vector3::new(r.x[0], r.y[0], r.z[0]);
                    (pos_d - state.pos).norm()
                })
                .unwrap_or(f64::NAN);
            shared.set_plant_progress(
                mission_t.unwrap_or(f64::NAN),
                shared.mission_phase(),
                err,
                -state.pos.z,
                node.duty().map(|d| 100.0 * d),
            );
        }
        k += 1;
    }

    let (metrics, samples) = node.into_vehicle().finish(
        cfg.profile.name,
        cfg.seed,
        epoch.elapsed().as_secs_f64(),
        Default::default(),
    );
    Ok(PlantReport {
        metrics,
        samples,
        counts: report,
    })
}

/// One datagram if one is waiting; `None` when none is (or the peer's port is not open yet).
fn recv(socket: &UdpSocket, buf: &mut [u8]) -> std::io::Result<Option<(usize, SocketAddr)>> {
    match socket.recv_from(buf) {
        Ok(got) => Ok(Some(got)),
        Err(e)
            if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::ConnectionRefused
            ) =>
        {
            Ok(None)
        }
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests;
