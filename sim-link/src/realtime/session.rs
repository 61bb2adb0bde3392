//! One real-time session: the PTY pairs, the sockets, the plant and link threads, and the report.

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use ground::scenario::Scenario;
use onboard::vehicle::VehicleParams;
use serde::Serialize;

use super::Shared;
use super::link_loop::{self, LinkLoopConfig, LinkReport, Outage, TapLatest, Vanish, relink};
use super::plant_loop::{self, PlantLoopConfig, PlantReport, PlantSockets, PoseOut};
use crate::link_emulator::LinkConfig;
use crate::metrics::LinkCounts;
use crate::profile::{LossProfile, Profile};
use crate::pty::PtyPair;

/// Everything a session needs.
#[derive(Debug, Clone)]
pub struct SessionConfig {
    /// The mission (for the perturbation and the start point).
    pub scenario: Scenario,
    /// Realism profile.
    pub profile: Profile,
    /// Seed of every random source.
    pub seed: u64,
    /// The simulated airframe.
    pub vehicle: VehicleParams,
    /// Where pose goes.
    pub pose_out: PoseOut,
    /// Where the onboard daemon sends motor packets (port 0: any free port).
    pub motor_bind: SocketAddr,
    /// Where the ground sends status datagrams when the pose is NatNet (port 0: any free port).
    pub status_bind: SocketAddr,
    /// Outages in mission time.
    pub outages: Vec<Outage>,
    /// Baud override [bit/s] (`None`: the profile's).
    pub baud: Option<u32>,
    /// Turn the profile's random loss and bit errors off (fault-free run; outages still apply).
    pub no_random_faults: bool,
    /// Keep samples for CSV and figures.
    pub record: bool,
    /// A stable name (symlink) for the ground's serial device; required by `vanish_ground_port`.
    pub ground_link: Option<PathBuf>,
    /// Unplug the ground's port during this window of mission time (and plug it back in).
    pub vanish_ground_port: Option<Outage>,
}

/// The radio of a profile, as the emulator takes it.
pub fn link_config(profile: &Profile, baud: Option<u32>, no_random_faults: bool) -> LinkConfig {
    let l = &profile.link;
    let loss = if no_random_faults {
        LossProfile::NONE
    } else {
        l.loss
    };
    LinkConfig {
        baud: baud.or(l.baud).unwrap_or(0),
        latency: Duration::from_secs_f64(l.latency_s.max(0.0)),
        loss,
        bit_error_rate: if no_random_faults {
            0.0
        } else {
            l.bit_error_rate
        },
        // A few hundred bytes of radio buffer, like an XBee; more than a second of frames at 57600 baud.
        buffer_bytes: 4096,
    }
}

/// SCHED_FIFO priority of the plant and link threads: below the onboard daemon's loop (50), whose timing
/// is what the benchmarks measure, above every ordinary process, so that compiler jobs sharing the two
/// cores cannot stall the simulated IMU past the vehicle's 50 ms IMU timeout.
pub const SIM_FIFO_PRIORITY: i32 = 45;

/// Best effort: without the privilege the threads stay SCHED_OTHER (noted in the report).
fn raise_priority(shared: &Shared) {
    let st = onboard::rt::realtime::enter_realtime(&onboard::rt::realtime::RealtimeRequest {
        fifo_priority: Some(SIM_FIFO_PRIORITY),
        // mlockall is process-wide: sim-link is a few MB, and a page fault in the plant loop is a gap
        // in the vehicle's IMU stream.
        lock_memory: true,
        cpu: None,
    });
    if !st.fifo {
        shared.note_no_fifo();
    }
}

/// A running session.
pub struct Session {
    shared: Arc<Shared>,
    ground_tty: PathBuf,
    vehicle_tty: PathBuf,
    motor_addr: SocketAddr,
    status_addr: SocketAddr,
    epoch: Instant,
    plant: Option<JoinHandle<Result<PlantReport>>>,
    link: Option<JoinHandle<Result<LinkReport>>>,
    profile: Profile,
    link_cfg: LinkConfig,
    outages: Vec<Outage>,
}

/// What a session measured.
#[derive(Debug, Clone)]
pub struct SessionReport {
    /// Plant side: metrics, samples, tick timing.
    pub plant: PlantReport,
    /// Link side: frame and emulator counts, setpoint rate, vehicle states.
    pub link: LinkReport,
    /// Wall time of the session [s].
    pub wall_s: f64,
    /// Whether the plant and link threads got SCHED_FIFO.
    pub sim_fifo: bool,
    /// The profile flown.
    pub profile: Profile,
    /// The radio as emulated.
    pub link_cfg: LinkConfig,
    /// The outages requested.
    pub outages: Vec<Outage>,
}

#[derive(Serialize)]
struct LinkJson<'a> {
    profile: &'a str,
    baud: u32,
    latency_ms: f64,
    outages: &'a [Outage],
    link: &'a LinkReport,
    plant_ticks: u64,
    plant_ticks_dropped: u64,
    plant_max_lateness_ms: f64,
    motor_packets: u64,
    imu_sent: u64,
    poses_sent: u64,
    bad_datagrams: u64,
    sim_fifo: bool,
    wall_s: f64,
}

impl Session {
    /// Opens the PTYs and sockets and starts both threads.
    pub fn start(cfg: SessionConfig) -> Result<Self> {
        let ground_pty = PtyPair::open().context("ground-side pty")?;
        let ground_tty = match &cfg.ground_link {
            Some(link) => {
                relink(link, ground_pty.slave_path())
                    .with_context(|| format!("creating the symlink {}", link.display()))?;
                link.clone()
            }
            None => ground_pty.slave_path().to_path_buf(),
        };
        let vanish = match (cfg.vanish_ground_port, &cfg.ground_link) {
            (Some(window), Some(link)) => Some(Vanish {
                window,
                link: link.clone(),
            }),
            (Some(_), None) => {
                return Err(anyhow!(
                    "unplugging the ground port needs a stable name for it (--ground-link PATH)"
                ));
            }
            (None, _) => None,
        };
        let vehicle_pty = Arc::new(PtyPair::open().context("vehicle-side pty")?);
        let motor = UdpSocket::bind(cfg.motor_bind)
            .with_context(|| format!("binding the motor socket {}", cfg.motor_bind))?;
        let status_bind = match cfg.pose_out {
            // With sim pose, status comes back to the socket the pose leaves from.
            PoseOut::Sim { .. } => SocketAddr::from(([127, 0, 0, 1], 0)),
            PoseOut::NatNet { .. } => cfg.status_bind,
        };
        let status = UdpSocket::bind(status_bind)
            .with_context(|| format!("binding the status socket {status_bind}"))?;
        let motor_addr = motor.local_addr()?;
        let status_addr = status.local_addr()?;
        let shared = Arc::new(Shared::new());
        let latest = Arc::new(Mutex::new(TapLatest::default()));
        let epoch = Instant::now();
        let link_cfg = link_config(&cfg.profile, cfg.baud, cfg.no_random_faults);

        let plant_cfg = PlantLoopConfig {
            scenario: cfg.scenario.clone(),
            profile: cfg.profile,
            seed: cfg.seed,
            vehicle: cfg.vehicle.clone(),
            pose_out: cfg.pose_out.clone(),
            record: cfg.record,
        };
        let (s, l) = (Arc::clone(&shared), Arc::clone(&latest));
        let plant = std::thread::Builder::new()
            .name("plant".into())
            .spawn(move || {
                raise_priority(&s);
                let r = plant_loop::run(plant_cfg, PlantSockets { motor, status }, epoch, &s, &l);
                if r.is_err() {
                    s.request_stop();
                }
                r
            })
            .context("spawning the plant thread")?;
        let link_loop_cfg = LinkLoopConfig {
            uplink: link_cfg.clone(),
            downlink: link_cfg.clone(),
            seed: cfg.seed,
            outages: cfg.outages.clone(),
            vanish,
        };
        let (s, l) = (Arc::clone(&shared), Arc::clone(&latest));
        let v = Arc::clone(&vehicle_pty);
        let link = std::thread::Builder::new()
            .name("link".into())
            .spawn(move || {
                raise_priority(&s);
                let r = link_loop::run(link_loop_cfg, ground_pty, &v, epoch, &s, &l);
                if r.is_err() {
                    s.request_stop();
                }
                r
            })
            .context("spawning the link thread")?;
        Ok(Self {
            shared,
            ground_tty,
            vehicle_tty: vehicle_pty.slave_path().to_path_buf(),
            motor_addr,
            status_addr,
            epoch,
            plant: Some(plant),
            link: Some(link),
            profile: cfg.profile,
            link_cfg,
            outages: cfg.outages,
        })
    }

    /// The serial device the ground daemon opens.
    pub fn ground_tty(&self) -> &Path {
        &self.ground_tty
    }

    /// The serial device the onboard daemon opens.
    pub fn vehicle_tty(&self) -> &Path {
        &self.vehicle_tty
    }

    /// Where the onboard daemon's sim backend sends motor packets (`--sim-addr`).
    pub fn motor_addr(&self) -> SocketAddr {
        self.motor_addr
    }

    /// Where the ground sends status with a NatNet pose source (`--status-to`).
    pub fn status_addr(&self) -> SocketAddr {
        self.status_addr
    }

    /// State shared with the threads (progress, mission phase).
    pub fn shared(&self) -> &Shared {
        &self.shared
    }

    /// Seconds since the session started.
    pub fn elapsed(&self) -> Duration {
        self.epoch.elapsed()
    }

    /// Whether a thread has stopped (on its own, that is an error to collect with [`Session::finish`]).
    pub fn thread_failed(&self) -> bool {
        self.plant.as_ref().is_none_or(|h| h.is_finished())
            || self.link.as_ref().is_none_or(|h| h.is_finished())
    }

    /// Stops both threads and gathers what they measured.
    pub fn finish(mut self) -> Result<SessionReport> {
        self.shared.request_stop();
        let plant = self
            .plant
            .take()
            .ok_or_else(|| anyhow!("plant thread already collected"))?
            .join()
            .map_err(|_| anyhow!("the plant thread panicked"))??;
        let link = self
            .link
            .take()
            .ok_or_else(|| anyhow!("link thread already collected"))?
            .join()
            .map_err(|_| anyhow!("the link thread panicked"))??;
        let mut plant = plant;
        let up = &link.uplink;
        plant.metrics.link = LinkCounts {
            frames_sent: up.sent.frames,
            frames_dropped: up.emulator.chunks_lost,
            frames_received: up.received.frames,
            frames_lost: up.sent.frames.saturating_sub(up.received.frames),
            crc_errors: up.received.crc_errors,
            bits_flipped: up.emulator.bits_flipped,
            ..LinkCounts::default()
        };
        Ok(SessionReport {
            plant,
            link,
            wall_s: self.epoch.elapsed().as_secs_f64(),
            sim_fifo: !self.shared.ran_without_fifo(),
            profile: self.profile,
            link_cfg: self.link_cfg.clone(),
            outages: std::mem::take(&mut self.outages),
        })
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        self.shared.request_stop();
    }
}

impl SessionReport {
    /// Writes the flight report (`samples.csv`, `metrics.json`, figures, as `fly` does) and `link.json`
    /// into `dir`; returns the paths written.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        let mut written = crate::report::write_all(dir, &self.plant.samples, &self.plant.metrics)?;
        written.push(self.write_link_json(dir)?);
        Ok(written)
    }

    /// Writes only `link.json`.
    pub fn write_link_json(&self, dir: &Path) -> Result<PathBuf> {
        write_link_json(dir, self)
    }
}

fn write_link_json(dir: &Path, report: &SessionReport) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let p = &report.plant;
    let json = LinkJson {
        profile: report.profile.name,
        baud: report.link_cfg.baud,
        latency_ms: report.link_cfg.latency.as_secs_f64() * 1e3,
        outages: &report.outages,
        link: &report.link,
        plant_ticks: p.ticks,
        plant_ticks_dropped: p.ticks_dropped,
        plant_max_lateness_ms: p.max_lateness_ms,
        motor_packets: p.motor_packets,
        imu_sent: p.imu_sent,
        poses_sent: p.poses_sent,
        bad_datagrams: p.bad_datagrams,
        sim_fifo: report.sim_fifo,
        wall_s: report.wall_s,
    };
    let path = dir.join("link.json");
    let text = serde_json::to_string_pretty(&json).context("serialising link.json")?;
    std::fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ground::pose::sim_pose_wire::{PoseDatagram, StatusDatagram};
    use nalgebra::Vector3;
    use onboard::backend::sim_imu_wire::{ImuPacket, MotorPacket};

    #[test]
    fn serves_imu_and_pose_applies_duties_and_follows_the_mission_clock() {
        let ground = UdpSocket::bind("127.0.0.1:0").expect("ground socket");
        ground
            .set_read_timeout(Some(Duration::from_millis(200)))
            .expect("timeout");
        let cfg = SessionConfig {
            scenario: Scenario::load("hover").expect("hover"),
            profile: Profile::IDEAL,
            seed: 1,
            vehicle: VehicleParams::paper(),
            pose_out: PoseOut::Sim {
                ground: ground.local_addr().expect("addr"),
            },
            motor_bind: SocketAddr::from(([127, 0, 0, 1], 0)),
            status_bind: SocketAddr::from(([127, 0, 0, 1], 0)),
            outages: vec![],
            baud: None,
            no_random_faults: false,
            record: true,
            ground_link: None,
            vanish_ground_port: None,
        };
        let session = Session::start(cfg).expect("session");
        assert!(session.ground_tty().starts_with("/dev/pts"));
        let onboard = UdpSocket::bind("127.0.0.1:0").expect("onboard socket");
        onboard.set_nonblocking(true).expect("nonblocking");
        let mut imu = Vec::new();
        let mut buf = [0u8; 256];
        // Half a second of full thrust: the vehicle must leave the floor.
        let start = Instant::now();
        let mut seq = 0;
        while start.elapsed() < Duration::from_millis(500) {
            let m = MotorPacket {
                seq,
                time_us: start.elapsed().as_micros() as u64,
                duty: [0.8; 4],
                armed: true,
            };
            seq += 1;
            onboard
                .send_to(&m.encode(), session.motor_addr())
                .expect("send motor");
            while let Ok(n) = onboard.recv(&mut buf) {
                imu.push(ImuPacket::decode(&buf[..n]).expect("valid IMU packet"));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        // At 1 kHz minus start-up: hundreds of samples, specific force about -g·(thrust/weight) upward.
        assert!(imu.len() > 300, "{} IMU packets", imu.len());
        let first = imu[0];
        assert!(
            (first.accel[2] + 9.81).abs() < 0.5,
            "at rest: {:?}",
            first.accel
        );
        // Pose datagrams reached the ground; the last one shows the climb (NED: z < 0).
        let mut poses = Vec::new();
        while let Ok((n, from)) = ground.recv_from(&mut buf) {
            poses.push((PoseDatagram::decode(&buf[..n]).expect("valid pose"), from));
            if poses.len() >= 40 {
                break;
            }
        }
        assert!(poses.len() >= 40, "{} poses", poses.len());
        let (last, sim_addr) = poses[poses.len() - 1];
        assert!(last.pos.z < -0.05, "did not climb: z = {}", last.pos.z);
        // The ground's status sets the mission clock.
        let st = StatusDatagram {
            phase: 2,
            mission_t: 0.2,
            ref_pos: Vector3::new(0.0, 0.0, -1.0),
            ref_psi: 0.0,
            frames_sent: 0,
            beta12: [0.0; 4],
        };
        ground.send_to(&st.encode(), sim_addr).expect("status");
        let until = Instant::now() + Duration::from_secs(1);
        while session.shared().mission_start_us().is_none() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        let start_us = session.shared().mission_start_us().expect("mission start");
        let expected = session.elapsed().as_secs_f64() - 0.2;
        assert!((start_us as f64 * 1e-6 - expected).abs() < 0.1);
        assert_eq!(session.shared().mission_phase(), 2);
        // Flying now: 100 Hz samples are recorded.
        std::thread::sleep(Duration::from_millis(100));
        let report = session.finish().expect("finish");
        assert!(report.plant.motor_packets > 300);
        assert!(report.plant.imu_sent > 300);
        let n = report.plant.samples.len();
        assert!(
            (5..=20).contains(&n),
            "{n} samples in 0.1 s of mission at 100 Hz"
        );
        assert!(report.plant.samples.iter().all(|s| s.pos_d[2] == -1.0));
    }
}
