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
use super::link_loop::{self, LinkLoopConfig, LinkReport, TapLatest, Vanish, relink};
use super::plant_loop::{self, PlantCounts, PlantLoopConfig, PlantReport, PlantSockets, PoseOut};
use crate::faults::{FaultPlan, Outage, Window};
use crate::metrics::LinkCounts;
use crate::profile::{LinkProfile, LossProfile, Profile};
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
    /// Link and IMU outages in mission time.
    pub faults: FaultPlan,
    /// Baud override [bit/s] (`None`: the profile's).
    pub baud: Option<u32>,
    /// Turn the profile's random loss and bit errors off (fault-free run; outages still apply).
    pub no_random_faults: bool,
    /// Keep samples for CSV and figures.
    pub record: bool,
    /// A stable name (symlink) for the ground's serial device; required by `vanish_ground_port`.
    pub ground_link: Option<PathBuf>,
    /// Unplug the ground's port during this window of mission time (and plug it back in).
    pub vanish_ground_port: Option<Window>,
    /// The link key when the daemons fly authenticated (the simulator's taps verify with it).
    pub auth: Option<protocol::auth::Key>,
    /// An attacker on the channel: capture files and an injection socket (`--capture`, `--inject`).
    pub attack: super::attack::AttackConfig,
}

/// The radio of a profile with the session's overrides: another baud rate, or the random faults
/// (loss, bit errors) off.
pub fn link_profile(profile: &Profile, baud: Option<u32>, no_random_faults: bool) -> LinkProfile {
    let mut l = profile.link;
    l.baud = baud.or(l.baud);
    if no_random_faults {
        l.loss = LossProfile::NONE;
        l.bit_error_rate = 0.0;
    }
    l
}

/// The baud rate to give the daemons for a link: the profile's, or 57 600 for an unpaced one
/// (`ideal`): a pseudo-terminal ignores it, and the daemons refuse 0.
pub fn daemon_baud(link: &LinkProfile) -> u32 {
    link.baud.filter(|&b| b > 0).unwrap_or(57_600)
}

/// SCHED_FIFO priority of the plant and link threads: below the onboard daemon's loop (50), whose timing
/// is what the benchmarks measure, above every ordinary process, so that compiler jobs sharing the two
/// cores cannot stall the simulated IMU past the vehicle's 50 ms IMU timeout.
pub const SIM_FIFO_PRIORITY: i32 = 45;

/// Best effort: without the privilege the threads stay SCHED_OTHER (noted in the report).
fn raise_priority(shared: &Shared) {
    let st = common::realtime::enter_realtime(&common::realtime::RealtimeRequest {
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
    natnet_server: Option<SocketAddr>,
    epoch: Instant,
    plant: Option<JoinHandle<Result<PlantReport>>>,
    link: Option<JoinHandle<Result<LinkReport>>>,
    profile: Profile,
    link_cfg: LinkProfile,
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
    pub link_cfg: LinkProfile,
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
    #[serde(flatten)]
    plant: PlantCounts,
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
        let link_cfg = link_profile(&cfg.profile, cfg.baud, cfg.no_random_faults);
        // Before any thread starts: a bad capture or socket path is a start-up error.
        let attack = super::attack::AttackIo::open(&cfg.attack)?;

        let plant_cfg = PlantLoopConfig {
            scenario: cfg.scenario.clone(),
            profile: cfg.profile,
            seed: cfg.seed,
            vehicle: cfg.vehicle.clone(),
            faults: cfg.faults.clone(),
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
            link: link_cfg,
            seed: cfg.seed,
            outages: cfg.faults.link_outages.clone(),
            vanish,
            auth: cfg.auth.clone(),
        };
        let (s, l) = (Arc::clone(&shared), Arc::clone(&latest));
        let v = Arc::clone(&vehicle_pty);
        let link = std::thread::Builder::new()
            .name("link".into())
            .spawn(move || {
                raise_priority(&s);
                let r = link_loop::run(link_loop_cfg, attack, ground_pty, &v, epoch, &s, &l);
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
            natnet_server: cfg.pose_out.natnet_server(),
            epoch,
            plant: Some(plant),
            link: Some(link),
            profile: cfg.profile,
            link_cfg,
            outages: cfg.faults.link_outages,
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

    /// The NatNet stand-in's command address (the ground's `--natnet-server`), with a NatNet pose.
    pub fn natnet_server(&self) -> Option<SocketAddr> {
        self.natnet_server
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
            bytes_outage: up.emulator.bytes_outage,
            bytes_overflow: up.emulator.bytes_overflow,
            ..LinkCounts::default()
        };
        Ok(SessionReport {
            plant,
            link,
            wall_s: self.epoch.elapsed().as_secs_f64(),
            sim_fifo: !self.shared.ran_without_fifo(),
            profile: self.profile,
            link_cfg: self.link_cfg,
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
        baud: report.link_cfg.baud.unwrap_or(0),
        latency_ms: report.link_cfg.latency_s * 1e3,
        outages: &report.outages,
        link: &report.link,
        plant: p.counts,
        sim_fifo: report.sim_fifo,
        wall_s: report.wall_s,
    };
    let path = dir.join("link.json");
    let text = serde_json::to_string_pretty(&json).context("serialising link.json")?;
    std::fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests;
