//! The emulated serial radio between the two pseudo-terminal masters, on the wall clock.
//!
//! Four decoding taps watch the bytes: what the ground sent (before the radio), what the vehicle got
//! (after it), and the same two for the downlink. The "sent" taps measure the daemons themselves (the
//! setpoint rate is the ground's, not the radio's); the "received" taps see exactly what each daemon's
//! decoder sees, so their CRC and malformed counts are the decode errors of the run.

use core::time::Duration;
use std::os::fd::AsFd;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::Result;
use ground::station::MissionPhase;
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use protocol::auth::{AuthDecoder, Direction as AuthDirection, Key, LinkDecoder};
use protocol::{ArmState, Decoder, FailsafeState, LinkStats, Message, Setpoint};
use serde::Serialize;

use super::Shared;
use super::attack::{AttackIo, Capture, MAX_INJECT_LEN, Target};
use crate::faults::{Direction, Outage, Window};
use crate::link_model::{LinkModel, LinkModelStats};
use crate::profile::LinkProfile;
use crate::pty::PtyPair;
use crate::sim_vehicle::mission_time;
use crate::taps::Tap;

/// What the taps pass to the plant loop for its samples.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TapLatest {
    /// The latest setpoint delivered to the vehicle.
    pub setpoint: Option<Setpoint>,
    /// β3 from the latest telemetry delivered to the ground [rad/s²].
    pub beta3: [f32; 2],
    /// Arming state from that telemetry.
    pub arm: ArmState,
    /// Failsafe stage from that telemetry.
    pub failsafe: FailsafeState,
    /// When that telemetry was delivered, on the runner's clock (`None` before any).
    pub telemetry_at: Option<Duration>,
}

/// One change of the vehicle's reported state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StateChange {
    /// Runner clock [s].
    pub t_s: f64,
    /// Mission time [s], NaN before takeoff.
    pub mission_t_s: f64,
    /// Arming state, as its name.
    pub arm: &'static str,
    /// Failsafe stage, as its name.
    pub failsafe: &'static str,
}

/// One direction of the radio in the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct DirectionReport {
    /// What the link model did.
    pub emulator: LinkModelStats,
    /// Decoded from the sender's bytes, before the radio.
    pub sent: LinkStats,
    /// Decoded from the bytes delivered to the receiver.
    pub received: LinkStats,
    /// Bytes the receiver's PTY did not take (it was not reading) [bytes].
    pub bytes_not_taken: u64,
    /// Bytes an attacker injected towards this direction's receiver (`--inject`) [bytes].
    pub injected_bytes: u64,
    /// Bursts (datagrams) injected, each delivered whole between two legitimate frames.
    pub injected_bursts: u64,
}

/// Everything the link thread measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LinkReport {
    /// Ground → vehicle.
    pub uplink: DirectionReport,
    /// Vehicle → ground.
    pub downlink: DirectionReport,
    /// Setpoint frames the ground sent while the mission was flying [frames].
    pub setpoints_sent_flying: u64,
    /// Their mean rate: (n − 1) / (last − first) [Hz].
    pub setpoint_rate_hz: f64,
    /// Median interval between consecutive sent setpoints [ms].
    pub setpoint_interval_p50_ms: f64,
    /// Largest interval [ms].
    pub setpoint_interval_max_ms: f64,
    /// The vehicle's reported arm/failsafe changes, in order.
    pub vehicle_states: Vec<StateChange>,
    /// The outages applied, in runner time [s].
    pub outages_applied: Vec<(f64, f64)>,
    /// When the ground's port was unplugged and plugged back in, in runner time [s].
    pub ground_port_vanished: Option<(f64, f64)>,
    /// Bytes for the ground dropped while its port was gone [bytes].
    pub bytes_to_vanished_port: u64,
    /// Injection datagrams refused (empty, or no `U`/`D` direction byte).
    pub injections_refused: u64,
}

/// Unplugging the ground's radio: the ground PTY pair is closed (the daemon's port hangs up and the
/// device node disappears) and a new one appears behind the same symlink when the window ends, like a
/// USB radio pulled and plugged back in under its udev name.
#[derive(Debug, Clone, PartialEq)]
pub struct Vanish {
    /// When, in mission time.
    pub window: Window,
    /// The stable name the ground daemon opens (a symlink to the current `/dev/pts/N`).
    pub link: PathBuf,
}

/// Points `link` at `target`, replacing whatever was there.
pub fn relink(link: &Path, target: &Path) -> std::io::Result<()> {
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(target, link)
}

/// Settings of the link thread.
#[derive(Debug, Clone)]
pub struct LinkLoopConfig {
    /// The radio, the same both ways.
    pub link: LinkProfile,
    /// Seed of both directions' random streams.
    pub seed: u64,
    /// Outages to apply once the mission has started.
    pub outages: Vec<Outage>,
    /// Unplug the ground's port for a while.
    pub vanish: Option<Vanish>,
    /// The run's link key, when the daemons fly authenticated: the taps verify with it.
    pub auth: Option<Key>,
}

fn arm_name(a: ArmState) -> &'static str {
    match a {
        ArmState::Disarmed => "disarmed",
        ArmState::Armed => "armed",
        ArmState::Landing => "landing",
        ArmState::Killed => "killed",
    }
}

fn failsafe_name(f: FailsafeState) -> &'static str {
    match f {
        FailsafeState::Nominal => "nominal",
        FailsafeState::Hold => "hold",
        FailsafeState::LevelDescend => "level-descend",
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// The ground's serial port, which a [`Vanish`] may unplug and plug back in.
struct GroundPort {
    pty: Option<PtyPair>,
    vanish: Option<Vanish>,
    /// The unplugged window on the runner's clock, once the mission start is known.
    window: Option<(Duration, Duration)>,
    replugged: bool,
}

impl GroundPort {
    fn new(pty: PtyPair, vanish: Option<Vanish>) -> Self {
        Self {
            pty: Some(pty),
            vanish,
            window: None,
            replugged: false,
        }
    }

    /// Unplugs or plugs back in as the window says.
    fn update(
        &mut self,
        now: Duration,
        mission_start: Option<Duration>,
        report: &mut LinkReport,
    ) -> Result<()> {
        let Some(v) = &self.vanish else {
            return Ok(());
        };
        if let (Some(start), None) = (mission_start, self.window) {
            let at = start + Duration::from_secs_f64(v.window.start_s);
            self.window = Some((at, at + Duration::from_secs_f64(v.window.duration_s)));
        }
        let Some((a, b)) = self.window else {
            return Ok(());
        };
        if self.pty.is_some() && !self.replugged && now >= a {
            // Closing both ends hangs the daemon's port up; removing the name makes reopening fail.
            self.pty = None;
            let _ = std::fs::remove_file(&v.link);
        }
        if self.pty.is_none() && now >= b {
            let pty = PtyPair::open()?;
            relink(&v.link, pty.slave_path())?;
            self.pty = Some(pty);
            self.replugged = true;
            report.ground_port_vanished = Some((a.as_secs_f64(), now.as_secs_f64()));
        }
        Ok(())
    }
}

/// One direction of the radio with its two taps: what the sender wrote, what the receiver got.
struct Radio {
    model: LinkModel,
    sent: LinkDecoder,
    received: Tap,
    /// What the sender wrote, recorded for the attacker (`--capture`).
    capture: Option<Capture>,
    /// Injected bytes waiting for the receiver to be between frames.
    pending: Vec<u8>,
    /// Injected bursts waiting in `pending`.
    pending_bursts: u64,
}

impl Radio {
    fn new(cfg: &LinkLoopConfig, direction: Direction, capture: Option<Capture>) -> Self {
        let dir = match direction {
            Direction::Downlink => AuthDirection::VehicleToGround,
            _ => AuthDirection::GroundToVehicle,
        };
        let (sent, received) = match &cfg.auth {
            Some(k) => (
                LinkDecoder::Auth(AuthDecoder::new(k, dir, None)),
                Tap::keyed(k, dir),
            ),
            None => (LinkDecoder::Plain(Decoder::new()), Tap::new()),
        };
        Self {
            model: LinkModel::new(cfg.link, direction, &cfg.outages, cfg.seed),
            sent,
            received,
            capture,
            pending: Vec::new(),
            pending_bursts: 0,
        }
    }

    /// Queues an attacker's burst for this direction's receiver.
    fn inject(&mut self, bytes: &[u8]) {
        self.pending.extend_from_slice(bytes);
        self.pending_bursts += 1;
    }

    /// Moves everything `from` has written into the radio; `on_frame` sees each frame the sender
    /// wrote (before the radio).
    fn take_from(
        &mut self,
        from: &PtyPair,
        buf: &mut [u8],
        now: Duration,
        mut on_frame: impl FnMut(protocol::Frame),
    ) -> Result<()> {
        loop {
            let n = from.read(buf)?;
            if n == 0 {
                return Ok(());
            }
            self.sent.feed(&buf[..n], &mut on_frame);
            if let Some(c) = &mut self.capture {
                c.record(&buf[..n])?;
            }
            self.model.push(now, &buf[..n]);
        }
    }

    /// Writes every byte due by `now` to `to` (dropped if the port is unplugged) and feeds what it
    /// took to the receive tap, then any injected bytes if the receiver is between frames; returns
    /// the newest telemetry among them.
    fn deliver_to(
        &mut self,
        to: Option<&PtyPair>,
        out: &mut Vec<u8>,
        now: Duration,
        report: &mut DirectionReport,
        unplugged: &mut u64,
    ) -> Result<Option<protocol::Telemetry>> {
        out.clear();
        let mut newest = None;
        if self.model.poll(now, |b| out.extend_from_slice(b)) > 0 {
            let took = match to {
                Some(p) => p.write(out)?,
                None => {
                    *unplugged += out.len() as u64;
                    0
                }
            };
            report.bytes_not_taken += (out.len() - took) as u64;
            newest = self.received.feed(&out[..took]);
        }
        // The tap holds exactly what the receiver's decoder holds: nothing means between frames.
        if let Some(p) = to
            && !self.pending.is_empty()
            && self.received.buffered() == 0
        {
            let took = p.write(&self.pending)?;
            report.bytes_not_taken += (self.pending.len() - took) as u64;
            report.injected_bytes += self.pending.len() as u64;
            report.injected_bursts += std::mem::take(&mut self.pending_bursts);
            let t = self.received.feed(&self.pending[..took]);
            self.pending.clear();
            newest = t.or(newest);
        }
        Ok(newest)
    }

    fn report(&self, into: &mut DirectionReport) {
        into.emulator = self.model.stats();
        into.sent = *self.sent.stats();
        into.received = *self.received.stats();
    }
}

/// Blocks until a master has bytes or the next delivery is due, at most 1 ms (poll's granularity).
fn wait_for_io(
    ground: Option<&PtyPair>,
    vehicle: &PtyPair,
    next: Option<Duration>,
    now: Duration,
) -> Result<()> {
    let timeout = match next {
        Some(t) if t <= now => PollTimeout::ZERO,
        _ => PollTimeout::from(1u8),
    };
    let mut fds: Vec<PollFd> = [ground, Some(vehicle)]
        .into_iter()
        .flatten()
        .map(|p| PollFd::new(p.master().as_fd(), PollFlags::POLLIN))
        .collect();
    match poll(&mut fds, timeout) {
        Ok(_) | Err(nix::errno::Errno::EINTR) => Ok(()),
        Err(e) => Err(e.into()),
    }
}

/// Mean rate [Hz], median and largest interval [ms] of the setpoints sent at `times_us`.
fn setpoint_timing(times_us: &[u64], report: &mut LinkReport) {
    report.setpoints_sent_flying = times_us.len() as u64;
    let (Some(first), Some(last)) = (times_us.first(), times_us.last()) else {
        return;
    };
    if last <= first {
        return;
    }
    report.setpoint_rate_hz = (times_us.len() - 1) as f64 / ((last - first) as f64 * 1e-6);
    let mut gaps: Vec<f64> = times_us
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64 * 1e-3)
        .collect();
    gaps.sort_by(f64::total_cmp);
    report.setpoint_interval_p50_ms = percentile(&gaps, 0.5);
    report.setpoint_interval_max_ms = gaps.last().copied().unwrap_or(f64::NAN);
}

/// Runs until `shared.stopping()`; returns what it measured.
pub fn run(
    cfg: LinkLoopConfig,
    attack: AttackIo,
    ground: PtyPair,
    vehicle: &PtyPair,
    epoch: Instant,
    shared: &Shared,
    latest: &Arc<Mutex<TapLatest>>,
) -> Result<LinkReport> {
    let mut up = Radio::new(&cfg, Direction::Uplink, attack.uplink);
    let mut down = Radio::new(&cfg, Direction::Downlink, attack.downlink);
    let injector = attack.injector;
    let mut inject_buf = vec![0u8; MAX_INJECT_LEN];
    let mut report = LinkReport::default();
    let mut setpoint_times_us: Vec<u64> = Vec::with_capacity(8192);
    let mut mission_start: Option<Duration> = None;
    let mut buf = [0u8; 4096];
    let mut out = Vec::with_capacity(4096);
    let mut last_state: Option<(ArmState, FailsafeState)> = None;
    let mut ground = GroundPort::new(ground, cfg.vanish.clone());

    while !shared.stopping() {
        let now = epoch.elapsed();
        if mission_start.is_none()
            && let Some(us) = shared.mission_start_us()
        {
            let start = Duration::from_micros(us);
            mission_start = Some(start);
            up.model.set_mission_start(start);
            down.model.set_mission_start(start);
            for o in &cfg.outages {
                let at = start.as_secs_f64() + o.window.start_s;
                report.outages_applied.push((at, at + o.window.duration_s));
            }
        }
        ground.update(now, mission_start, &mut report)?;
        let next = [up.model.next_delivery(), down.model.next_delivery()]
            .into_iter()
            .flatten()
            .min();
        wait_for_io(ground.pty.as_ref(), vehicle, next, now)?;
        let now = epoch.elapsed();
        let flying = shared.mission_phase() == MissionPhase::Flying.code();

        // Both masters → radio.
        if let Some(g) = &ground.pty {
            up.take_from(g, &mut buf, now, |f| {
                if flying && matches!(f.message, Message::Setpoint(_)) {
                    setpoint_times_us.push(now.as_micros() as u64);
                }
            })?;
        }
        down.take_from(vehicle, &mut buf, now, |_| {})?;
        if let Some(inj) = &injector {
            report.injections_refused += inj.drain(&mut inject_buf, |to, bytes| match to {
                Target::Vehicle => up.inject(bytes),
                Target::Ground => down.inject(bytes),
            });
        }

        // Radio → both masters.
        let mut unplugged = 0;
        up.deliver_to(
            Some(vehicle),
            &mut out,
            now,
            &mut report.uplink,
            &mut unplugged,
        )?;
        if let Some(s) = up.received.setpoint()
            && let Ok(mut l) = latest.lock()
        {
            l.setpoint = Some(s);
        }
        let telemetry = down.deliver_to(
            ground.pty.as_ref(),
            &mut out,
            now,
            &mut report.downlink,
            &mut report.bytes_to_vanished_port,
        )?;
        if let Some(t) = telemetry {
            if let Ok(mut l) = latest.lock() {
                l.beta3 = t.beta3;
                l.arm = t.arm;
                l.failsafe = t.failsafe;
                l.telemetry_at = Some(now);
            }
            if last_state != Some((t.arm, t.failsafe)) {
                last_state = Some((t.arm, t.failsafe));
                report.vehicle_states.push(StateChange {
                    t_s: now.as_secs_f64(),
                    mission_t_s: mission_start.map_or(f64::NAN, |s| mission_time(now, s)),
                    arm: arm_name(t.arm),
                    failsafe: failsafe_name(t.failsafe),
                });
            }
        }

        let (us, ds) = (up.model.stats(), down.model.stats());
        let crc = up.received.stats().crc_errors + down.received.stats().crc_errors;
        let (sent, got) = (setpoint_times_us.len() as u64, up.received.stats().frames);
        let outage = up.model.outage_active(now);
        shared.set_link_progress(sent, got, us.chunks_lost + ds.chunks_lost, crc, outage);
    }

    up.report(&mut report.uplink);
    down.report(&mut report.downlink);
    setpoint_timing(&setpoint_times_us, &mut report);
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_cross_between_two_ptys_through_the_emulator() {
        use std::fs::OpenOptions;
        use std::io::{Read, Write};
        let ground = PtyPair::open().expect("pty");
        let vehicle = PtyPair::open().expect("pty");
        let shared = Arc::new(Shared::new());
        let latest = Arc::new(Mutex::new(TapLatest::default()));
        let mut g = OpenOptions::new()
            .read(true)
            .write(true)
            .open(ground.slave_path())
            .expect("open ground end");
        let mut v = OpenOptions::new()
            .read(true)
            .write(true)
            .open(vehicle.slave_path())
            .expect("open vehicle end");
        let mut frame = [0u8; protocol::MAX_FRAME_LEN];
        let sp = Setpoint {
            theta_d: 0.1,
            phi_d: 0.0,
            theta_rate_d: 0.0,
            phi_rate_d: 0.0,
            u_tilde: 0.0,
            tau_psi_tilde: 0.0,
        };
        let n = protocol::encode(&Message::Setpoint(sp), 1, &mut frame).expect("encode");
        let cfg = LinkLoopConfig {
            link: LinkProfile {
                baud: Some(57_600),
                ..crate::profile::Profile::IDEAL.link
            },
            seed: 1,
            outages: vec![],
            vanish: None,
            auth: None,
        };
        let report = std::thread::scope(|s| {
            let h = s.spawn(|| {
                run(
                    cfg,
                    AttackIo::default(),
                    ground,
                    &vehicle,
                    Instant::now(),
                    &shared,
                    &latest,
                )
            });
            g.write_all(&frame[..n]).expect("ground writes");
            let mut got = vec![0u8; n];
            v.read_exact(&mut got).expect("vehicle reads");
            assert_eq!(got, &frame[..n]);
            v.write_all(b"back").expect("vehicle writes");
            let mut back = [0u8; 4];
            g.read_exact(&mut back).expect("ground reads");
            assert_eq!(&back, b"back");
            shared.request_stop();
            h.join().expect("thread").expect("link loop")
        });
        assert_eq!(report.uplink.sent.frames, 1);
        assert_eq!(report.uplink.received.frames, 1);
        assert_eq!(report.uplink.emulator.bytes_out, n as u64);
        assert_eq!(report.downlink.emulator.bytes_out, 4);
        assert_eq!(report.uplink.emulator.bytes_in, n as u64);
        assert_eq!(
            latest
                .lock()
                .expect("lock")
                .setpoint
                .map(|s| s.theta_d > 0.09),
            Some(true)
        );
    }
}
