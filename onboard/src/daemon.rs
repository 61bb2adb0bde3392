//! The onboard daemon's wiring: backends, serial I/O thread, the 1 kHz loop thread, logging,
//! shutdown. Everything that decides anything lives in [`VehicleNode`]; this file only moves
//! bytes and samples between it and the world.
//!
//! Threads: `rt-loop` (SCHED_FIFO when permitted; owns the node and the backends; never blocks
//! or allocates per tick), `serial-io` (owns the port; reopens it), and the main thread (logs
//! what the loop reports through a bounded channel, since formatting a log line allocates).

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{RecvTimeoutError, SyncSender, sync_channel};
use std::time::Duration;

use common::link_auth::{InsecureWarning, LinkAuth};
use common::realtime::{RealtimeRequest, RealtimeStatus, enter_realtime};
use common::signals::Shutdown;
use protocol::{Direction, LinkDecoder, LinkSender};

use crate::backend::linux::SysfsPwmMotors;
use crate::backend::{Imu, Motors, sim};
use crate::config::{BackendKind, Config};
use crate::preflight::{Preflight, PreflightConfig, PreflightRefusal, TickHealth};
use crate::rt::periodic::{LoopStats, LoopSummary, run_periodic_spin};
use crate::serial_io::{self, Backoff, SerialStatus};
use crate::vehicle::VehicleParams;
use crate::vehicle_node::{Actuation, LandCause, NodeConfig, NodeCounters, NodeEvent, VehicleNode};
use crate::watchdog::Watchdog;

/// How the daemon ended badly. `Setup` errors are the operator's input (exit code 2).
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Bad config, missing device, unreadable file.
    #[error("{0}")]
    Setup(String),
    /// Something failed while running.
    #[error("{0}")]
    Runtime(String),
}

impl DaemonError {
    /// Process exit code: 2 for setup problems, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            DaemonError::Setup(_) => 2,
            DaemonError::Runtime(_) => 1,
        }
    }
}

/// Options that are not part of the config file.
#[derive(Debug, Clone, Copy)]
pub struct RunOptions {
    /// Period of the loop-statistics log line.
    pub stats_every: Duration,
}

/// What the loop thread reports to the main thread.
#[derive(Debug, Clone, Copy)]
// Not boxed: the loop thread must not allocate; 224 bytes through a bounded channel is cheap.
#[allow(clippy::large_enum_variant)]
enum Report {
    Realtime(RealtimeStatus),
    Event(NodeEvent),
    Stats(
        LoopSummary,
        BackendFaults,
        protocol::LinkStats,
        NodeCounters,
    ),
    /// An arming that got past the node's pre-flight refusal, turned into a disarm (never
    /// expected: the node refuses the Arm).
    Preflight(PreflightRefusal),
    /// The battery monitor latched a level (with the voltage [V]).
    Battery(crate::battery::BatteryLevel, Option<f64>),
    /// The loop ran again after a stall of this long (the deadlines skipped).
    Stall(Duration, u64),
}

/// The keyed link's counters, shared between the loop thread (which owns the sender and the
/// decoder and must not do file I/O) and the main thread (which persists them).
#[derive(Debug, Default)]
struct AuthCounters {
    /// The sender's next counter (written by the loop every tick).
    tx_next: AtomicU64,
    /// The sender's reservation as the loop knows it.
    tx_limit: AtomicU64,
    /// A new reservation persisted by the main thread, for the loop to apply (0: none).
    tx_extend: AtomicU64,
    /// Highest accepted up-link counter + 1 (0: none yet).
    rx_highest_plus1: AtomicU64,
}

/// Backend fault counters, reported with the loop statistics.
#[derive(Debug, Clone, Copy, Default)]
struct BackendFaults {
    imu: u64,
    motors: u64,
}

/// What the loop thread returns at exit.
struct LoopResult {
    summary: LoopSummary,
    faults: BackendFaults,
    counters: NodeCounters,
    link: protocol::LinkStats,
    watchdog: Option<Watchdog>,
    watchdog_lost: bool,
}

type ImuBox = Box<dyn Imu + Send>;
type MotorsBox = Box<dyn Motors + Send>;

fn build_backends(cfg: &Config) -> Result<(ImuBox, MotorsBox), DaemonError> {
    let setup = |what: &str, e: &dyn std::fmt::Display| DaemonError::Setup(format!("{what}: {e}"));
    let needs_sim = cfg.imu.backend == BackendKind::Sim || cfg.motors.backend == BackendKind::Sim;
    let (sim_imu, sim_motors) = if needs_sim {
        let (i, m) = sim::open(cfg.sim.bind, cfg.sim.addr).map_err(|e| {
            setup(
                &format!(
                    "sim backend (bind {}, sim-link {})",
                    cfg.sim.bind, cfg.sim.addr
                ),
                &e,
            )
        })?;
        (Some(i), Some(m))
    } else {
        (None, None)
    };
    let imu: ImuBox = match (cfg.imu.backend, sim_imu) {
        (BackendKind::Sim, Some(i)) => Box::new(i),
        _ => cfg.open_linux_imu().map_err(DaemonError::Setup)?,
    };
    let motors: MotorsBox = match (cfg.motors.backend, sim_motors) {
        (BackendKind::Sim, Some(m)) => Box::new(m),
        _ => {
            let pwm = cfg.pwm_config().map_err(DaemonError::Setup)?;
            Box::new(SysfsPwmMotors::open(&pwm).map_err(|e| setup("sysfs PWM motors", &e))?)
        }
    };
    Ok((imu, motors))
}

fn load_vehicle(path: Option<&Path>) -> Result<VehicleParams, DaemonError> {
    let Some(path) = path else {
        return Ok(VehicleParams::paper());
    };
    let text = std::fs::read_to_string(path).map_err(|e| {
        DaemonError::Setup(format!("cannot read vehicle file {}: {e}", path.display()))
    })?;
    VehicleParams::from_toml_str(&text)
        .map_err(|e| DaemonError::Setup(format!("malformed vehicle file {}: {e}", path.display())))
}

/// Runs the daemon until SIGINT/SIGTERM/SIGHUP; returns after the motors were stopped.
/// Runs the daemon until a signal. `auth`: the keyed link's key and counter state (None: the
/// operator chose `--insecure`).
pub fn run(cfg: &Config, opts: RunOptions, mut auth: Option<LinkAuth>) -> Result<(), DaemonError> {
    cfg.validate()
        .map_err(|e| DaemonError::Setup(e.to_string()))?;
    let vehicle = load_vehicle(cfg.vehicle.params_file.as_deref())?;
    let budget = cfg
        .check_link_budget(auth.is_some())
        .map_err(DaemonError::Setup)?;
    let shutdown = Shutdown::install()
        .map_err(|e| DaemonError::Runtime(format!("cannot install signal handlers: {e}")))?;
    let (imu, motors) = build_backends(cfg)?;
    let watchdog = start_watchdog(cfg, &*motors)?;

    let serial_stop = Arc::new(AtomicBool::new(false));
    let serial_status = Arc::new(SerialStatus::default());
    let backoff = Backoff::new(
        Duration::from_secs_f64(cfg.serial.reopen_initial_s),
        Duration::from_secs_f64(cfg.serial.reopen_max_s),
    );
    let (ends, serial_thread) = serial_io::spawn(
        &cfg.serial.device,
        cfg.serial.baud,
        backoff,
        serial_stop.clone(),
        serial_status.clone(),
    )
    .map_err(|e| DaemonError::Setup(e.to_string()))?;
    tracing::info!(
        "onboard: serial {} at {} baud, imu {:?}, motors {:?}, loop {} Hz, telemetry {} Hz, controller {}",
        cfg.serial.device.display(),
        cfg.serial.baud,
        cfg.imu.backend,
        cfg.motors.backend,
        cfg.rt_loop.rate_hz,
        cfg.telemetry.rate_hz,
        cfg.controller
    );
    let mut insecure = None;
    match &auth {
        Some(a) => tracing::info!(
            "onboard: link authenticated (HMAC-SHA256, 64-bit tag), unauthenticated frames refused; \
             counters from {}{}; down-link {:.0} B/s = {:.0} % of the line",
            a.state_path().display(),
            if a.fresh { " (new)" } else { "" },
            budget.bytes_per_s,
            budget.load() * 100.0
        ),
        None => {
            let mut w = InsecureWarning::default();
            w.poll(Duration::ZERO, "onboard");
            insecure = Some(w);
            tracing::info!(
                "onboard: down-link {:.0} B/s = {:.0} % of the line",
                budget.bytes_per_s,
                budget.load() * 100.0
            );
        }
    }

    let node_cfg = NodeConfig {
        vehicle,
        gains: cfg.gains,
        failsafe: cfg.failsafe,
        estimator: cfg.estimator,
        loop_hz: cfg.rt_loop.rate_hz,
        telemetry_hz: cfg.telemetry.rate_hz,
        heartbeat_hz: cfg.telemetry.heartbeat_hz,
        link_status_hz: protocol::wire::link_status::LINK_STATUS_HZ,
        vehicle_health_hz: protocol::wire::vehicle_health::VEHICLE_HEALTH_HZ,
    };
    let rt_req = RealtimeRequest {
        fifo_priority: (cfg.rt_loop.fifo_priority > 0).then_some(cfg.rt_loop.fifo_priority),
        lock_memory: cfg.rt_loop.lock_memory,
        cpu: cfg.rt_loop.cpu,
    };
    let (report_tx, report_rx) = sync_channel::<Report>(256);
    let rate = cfg.rt_loop.rate_hz;
    let timing = LoopTiming {
        preflight: cfg.preflight,
        rate_hz: rate,
        spin: Duration::from_micros(u64::from(cfg.rt_loop.spin_us)),
        stats_every_ticks: (opts.stats_every.as_secs_f64() * f64::from(rate)).max(1.0) as u64,
        realtime: rt_req,
    };
    let io = LoopIo {
        imu,
        motors,
        serial: ends,
        serial_status: serial_status.clone(),
        reports: report_tx,
        shutdown,
        watchdog,
        battery: crate::backend::linux::battery::BatteryLink::open(
            &cfg.battery,
            &cfg.linux.sysfs_root,
        )
        .map_err(DaemonError::Runtime)?,
    };
    let mut node = VehicleNode::new(&node_cfg);
    if cfg.controller == common::controller_kind::ControllerKind::Pid {
        node = node.with_pid(cfg.pid);
    }
    let counters = Arc::new(AuthCounters::default());
    if let Some(a) = &auth {
        let tx = a.sender(Direction::VehicleToGround);
        counters.tx_next.store(tx.next_counter(), Ordering::Relaxed);
        counters
            .tx_limit
            .store(tx.reserved_until(), Ordering::Relaxed);
        let rx = a.decoder(Direction::GroundToVehicle);
        node = node.with_link(LinkSender::Auth(tx), LinkDecoder::Auth(rx));
    }
    let loop_counters = counters.clone();
    let loop_thread = std::thread::Builder::new()
        .name("rt-loop".into())
        .spawn(move || rt_thread(node, io, timing, &loop_counters))
        .map_err(|e| DaemonError::Runtime(format!("cannot start loop thread: {e}")))?;
    let epoch = std::time::Instant::now();
    let mut auth_write_failed = false;
    let mut persist = |auth: &mut Option<LinkAuth>, force: bool| {
        let Some(a) = auth.as_mut() else {
            return;
        };
        let tx = (
            counters.tx_next.load(Ordering::Relaxed),
            counters.tx_limit.load(Ordering::Relaxed),
        );
        let rx = counters
            .rx_highest_plus1
            .load(Ordering::Relaxed)
            .checked_sub(1);
        let (extend, r) = a.maintain_counters(Some(tx), rx, epoch.elapsed(), force);
        if let Some(limit) = extend {
            counters.tx_extend.store(limit, Ordering::Relaxed);
        }
        if let Err(e) = r
            && !auth_write_failed
        {
            auth_write_failed = true;
            tracing::error!(
                "cannot write the link counter state {}: {e}; the down-link stops when its counter \
                 reservation is used up rather than reuse a counter",
                a.state_path().display()
            );
        }
    };

    // Main thread: log what the loop reports until it ends; persist the link counters.
    loop {
        persist(&mut auth, false);
        if let Some(w) = insecure.as_mut() {
            w.poll(epoch.elapsed(), "onboard");
        }
        match report_rx.recv_timeout(Duration::from_millis(200)) {
            Ok(Report::Realtime(s)) => {
                tracing::info!(
                    "rt-loop: SCHED_FIFO {}, mlockall {}, pinned {}",
                    s.fifo,
                    s.locked,
                    s.pinned
                )
            }
            Ok(Report::Event(ev)) => log_event(&ev),
            Ok(Report::Preflight(r)) => tracing::error!(
                "armed despite a failed pre-flight check ({r}): disarmed before any pulse"
            ),
            Ok(Report::Battery(level, v)) => {
                tracing::warn!(
                    "battery {level:?} at {v:.2?} V (a Critical pack requests a landing)"
                )
            }
            Ok(Report::Stall(gap, skipped)) => tracing::warn!(
                "the control loop stalled for {:.0} ms ({skipped} deadlines skipped, not run in a \
                 burst): the process was stopped, the machine paused or the thread starved; the \
                 motors held their last output meanwhile",
                gap.as_secs_f64() * 1e3
            ),
            Ok(Report::Stats(s, f, l, c)) => {
                tracing::info!("rt-loop: {s}");
                tracing::info!("link: {l} ({})", link_kind(auth.is_some()));
                tracing::info!("{}", SafetyCounters(&c));
                if f.imu + f.motors > 0 {
                    tracing::warn!("backend faults so far: imu {} motors {}", f.imu, f.motors);
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
    }
    let result = loop_thread
        .join()
        .map_err(|_| DaemonError::Runtime("loop thread panicked".into()))?;
    // Let the I/O thread write the final disarmed heartbeat/telemetry, then stop it.
    std::thread::sleep(Duration::from_millis(50));
    serial_stop.store(true, Ordering::Relaxed);
    let _ = serial_thread.join();
    persist(&mut auth, true);
    let watchdog_lost = result.watchdog_lost;
    if let Some(w) = result.watchdog {
        // Closing its pipe makes it stop the motors once more and exit.
        match w.finish(Duration::from_secs(2)) {
            Some(s) if s.success() => {}
            other => tracing::warn!("motor watchdog ended with {other:?}"),
        }
    }

    let rss = common::process::vm_rss_kib(std::process::id())
        .map_or("?".to_string(), |k| format!("{k} KiB"));
    tracing::info!("onboard: stopped, motors off. {}", result.summary);
    tracing::info!(
        "onboard: link ({}) {} | setpoints {} commands {} | serial reopens {} rx_dropped {} tx_dropped {} | backend faults imu {} motors {} | VmRSS {rss}",
        link_kind(auth.is_some()),
        result.link,
        result.counters.setpoints,
        result.counters.commands,
        serial_status.reopens.load(Ordering::Relaxed),
        serial_status.rx_dropped.load(Ordering::Relaxed),
        serial_status.tx_dropped.load(Ordering::Relaxed),
        result.faults.imu,
        result.faults.motors,
    );
    tracing::info!("onboard: {}", SafetyCounters(&result.counters));
    if watchdog_lost {
        return Err(DaemonError::Runtime(
            "the motor watchdog stopped the motors (loop stalled or watchdog killed)".into(),
        ));
    }
    Ok(())
}

fn log_event(ev: &NodeEvent) {
    match ev {
        NodeEvent::Command {
            kind,
            refused: None,
        } => tracing::info!("command {kind:?} accepted"),
        NodeEvent::Command {
            kind,
            refused: Some(r),
        } => tracing::warn!("command {kind:?} refused: {r}"),
        NodeEvent::ParamSet { id, value, ok } => tracing::info!(
            "param 0x{id:04X} = {value}: {}",
            if *ok { "set" } else { "refused" }
        ),
        NodeEvent::Arm { from, to } => tracing::info!("arm state {from:?} -> {to:?}"),
        NodeEvent::Failsafe { from, to } => tracing::warn!("failsafe {from:?} -> {to:?}"),
        NodeEvent::AutoDisarm(reason) => tracing::warn!("supervisor disarmed: {reason:?}"),
        NodeEvent::DescentOverdue => {
            tracing::warn!("failsafe descent past failsafe.descent_timeout_s, still descending")
        }
        NodeEvent::Estimator(e) => tracing::error!("IMU sample refused: {e}"),
        NodeEvent::ImuFault(f) => tracing::warn!("IMU sample implausible ({f:?}): refused"),
        NodeEvent::ImuCoasting => tracing::warn!(
            "IMU: no plausible sample, coasting the attitude on the gyro model \
             (motors cut after failsafe.imu_lost_s)"
        ),
        NodeEvent::ImuResumed { ticks } => {
            tracing::warn!("IMU: plausible samples again after {ticks} ticks of coasting")
        }
        NodeEvent::SelfLand(LandCause::Battery) => {
            tracing::warn!("battery critical in flight: landing (as on a Land command)")
        }
        NodeEvent::SetpointsLate { lateness_s } => tracing::warn!(
            "uplink late: a ground heartbeat arrived {:.0} ms behind the freshest one \
             (> failsafe.setpoint_late_s): setpoints ignored, link failsafe as on a lost link",
            lateness_s * 1e3
        ),
        NodeEvent::SetpointsOnTime {
            lateness_s,
            ignored,
        } => tracing::warn!(
            "uplink on time again ({:.0} ms behind the freshest heartbeat): {ignored} late \
             setpoints were ignored",
            lateness_s * 1e3
        ),
        NodeEvent::SelfLand(LandCause::LoopMissedTicks(n)) => tracing::error!(
            "loop unhealthy in flight: {n} missed deadlines in the last second \
             > preflight.flight_max_missed_ticks: landing (as on a Land command)"
        ),
    }
}

/// The failsafe's and the IMU guard's counters, for the periodic line and the exit summary.
struct SafetyCounters<'a>(&'a NodeCounters);

impl std::fmt::Display for SafetyCounters<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = self.0;
        let i = &c.imu;
        write!(
            f,
            "failsafe: transitions {} auto-disarms {} | imu faults: spikes {} stale {} frozen {} \
             ({} samples) gaps coasted {} ({} ticks) estimator refused {} | self-lands {}{} | late \
             setpoints {} ({} episodes)",
            c.failsafe_transitions,
            c.auto_disarms,
            i.spikes,
            i.stale,
            i.freezes,
            i.frozen_samples,
            i.gaps,
            i.coast_ticks,
            c.estimator_refused,
            c.self_lands,
            match c.last_self_land {
                Some(protocol::SelfLandCause::Battery) => " (last: battery)",
                Some(protocol::SelfLandCause::LoopDeadlines) => " (last: loop deadlines)",
                None => "",
            },
            c.setpoints_late,
            c.late_episodes,
        )
    }
}

/// How the loop thread runs: rate, spin before each deadline, report period, real-time request.
#[derive(Debug, Clone, Copy)]
struct LoopTiming {
    preflight: PreflightConfig,
    rate_hz: u32,
    spin: Duration,
    stats_every_ticks: u64,
    realtime: RealtimeRequest,
}

/// What the loop thread talks to: the backends, the serial I/O thread's channel ends, the main thread's
/// report channel and the shutdown request it polls every tick.
struct LoopIo {
    imu: ImuBox,
    motors: MotorsBox,
    serial: serial_io::SerialEnds,
    serial_status: Arc<SerialStatus>,
    reports: SyncSender<Report>,
    shutdown: Shutdown,
    /// The motor watchdog process (sysfs PWM motors only), kicked every tick.
    watchdog: Option<Watchdog>,
    /// The battery monitor and its reader (`[battery]` with a source).
    battery: Option<crate::backend::linux::battery::BatteryLink>,
}

/// Publishes the keyed link's counters for the main thread and applies a reservation it persisted.
fn sync_auth(node: &mut VehicleNode, c: &AuthCounters) {
    let highest = node.rx_highest_counter();
    if let Some(tx) = node.link_sender_mut().auth_mut() {
        let ext = c.tx_extend.load(Ordering::Relaxed);
        if ext > tx.reserved_until() {
            tx.extend_reservation(ext);
        }
        c.tx_next.store(tx.next_counter(), Ordering::Relaxed);
        c.tx_limit.store(tx.reserved_until(), Ordering::Relaxed);
        c.rx_highest_plus1
            .store(highest.map_or(0, |h| h + 1), Ordering::Relaxed);
    }
}

fn rt_thread(
    mut node: VehicleNode,
    io: LoopIo,
    timing: LoopTiming,
    auth: &AuthCounters,
) -> LoopResult {
    let LoopIo {
        mut imu,
        mut motors,
        serial,
        serial_status,
        reports,
        shutdown,
        mut watchdog,
        mut battery,
    } = io;
    let (serial_status, reports) = (&*serial_status, &reports);
    let LoopTiming {
        preflight,
        rate_hz,
        spin,
        stats_every_ticks,
        realtime: rt_req,
    } = timing;
    let status = enter_realtime(&rt_req);
    let _ = reports.try_send(Report::Realtime(status));
    let mut stats = LoopStats::default();
    let mut txbuf = [0u8; protocol::MAX_FRAME_LEN];
    let never = AtomicBool::new(false);
    let mut watchdog_lost = false;
    let period = Duration::from_nanos(1_000_000_000 / u64::from(rate_hz));
    let mut preflight = Preflight::new(preflight, period);
    if let Some(b) = &battery {
        preflight = preflight.with_battery_min(b.monitor().arm_min_v());
    }
    let (mut was_armed, mut last_compute, mut seen_missed, mut seen_faults) =
        (false, Duration::ZERO, 0u64, 0u64);
    let mut seen_stalls = 0u64;
    run_periodic_spin(period, spin, &never, &mut stats, |tick, stats| {
        let now = tick.now;
        // The pre-flight window first, with this tick's sample, so the verdict the node sees
        // when it handles an Arm is the one checked below before the motors are written.
        let sample = imu.read(now);
        let battery_status = battery.as_mut().map(|b| {
            if let Some(level) = b.tick(now) {
                let _ = reports.try_send(Report::Battery(level, b.monitor().status(now).voltage));
            }
            b.monitor().status(now)
        });
        let faults = motors.faults();
        preflight.on_tick(
            now,
            &TickHealth {
                gyro: sample.as_ref().map(|s| s.gyro),
                missed: stats.missed - seen_missed,
                compute: last_compute,
                motor_faults: faults - seen_faults,
                link_open: serial_status.connected.load(Ordering::Relaxed),
                gyro_calibrated: imu.gyro_calibrated(),
                battery_v: battery_status.and_then(|b| b.voltage),
            },
        );
        if stats.stalls > seen_stalls {
            let skipped = stats.last_stall.as_micros() / period.as_micros().max(1) - 1;
            let skipped = u64::try_from(skipped).unwrap_or(u64::MAX);
            let _ = reports.try_send(Report::Stall(stats.last_stall, skipped));
            seen_stalls = stats.stalls;
        }
        (seen_missed, seen_faults) = (stats.missed, faults);
        node.set_battery(battery_status);
        node.set_missed_deadlines(stats.missed);
        node.set_loop_failing(preflight.loop_failing(now));
        // An Arm received below is refused while this fails, and its ack names the check.
        node.set_preflight(preflight.check(now));
        while let Ok(chunk) = serial.rx.try_recv() {
            node.handle_bytes(chunk.bytes(), now);
        }
        let mut act = node.tick(sample.as_ref(), now);
        if act.armed
            && let Some(b) = battery.as_ref()
        {
            act.duty = crate::battery::compensate(act.duty, b.monitor().duty_scale(now));
        }
        if act.armed
            && !was_armed
            && let Err(r) = preflight.check(now)
        {
            // Defence in depth: the node refuses such an Arm, so this runs only if an arming
            // got past that (a bug). Before any pulse reaches the ESCs.
            node.force_disarm(now);
            act = Actuation {
                duty: [0.0; 4],
                armed: false,
            };
            let _ = reports.try_send(Report::Preflight(r));
        }
        was_armed = act.armed;
        motors.write(&act.duty, act.armed, now);
        if let Some(w) = watchdog.as_mut()
            && w.kick().is_err()
        {
            // It tripped (or was killed): the outputs are off and must stay off.
            watchdog_lost = true;
            return false;
        }
        while let Some(n) = node.poll_transmit(now, &mut txbuf) {
            serial.send(&txbuf[..n], serial_status);
        }
        while let Some(ev) = node.poll_event() {
            let _ = reports.try_send(Report::Event(ev));
        }
        sync_auth(&mut node, auth);
        last_compute = crate::rt::clock::monotonic_now().saturating_sub(now);
        if tick.index > 0 && tick.index.is_multiple_of(stats_every_ticks) {
            let faults = BackendFaults {
                imu: imu.faults(),
                motors: motors.faults(),
            };
            let _ = reports.try_send(Report::Stats(
                stats.summary(),
                faults,
                *node.link_stats(),
                node.counters(),
            ));
        }
        !shutdown.requested()
    });
    // Shutdown: disarm through the node (so telemetry/heartbeat say so), stop the motors.
    let now = crate::rt::clock::monotonic_now();
    node.force_disarm(now);
    let act = node.tick(None, now);
    motors.write(&act.duty, act.armed, now);
    motors.stop();
    if watchdog_lost {
        tracing::error!(
            "rt-loop: the motor watchdog process is gone (it stopped the motors after the loop \
             stalled, or it was killed); disarmed, motors stopped, exiting"
        );
    } else {
        tracing::info!("rt-loop: stop requested; disarmed and motors stopped");
    }
    // The ground sees the disarm at once, not at the next telemetry slot.
    node.queue_status(now);
    while let Some(n) = node.poll_transmit(now, &mut txbuf) {
        serial.send(&txbuf[..n], serial_status);
    }
    while let Some(ev) = node.poll_event() {
        let _ = reports.try_send(Report::Event(ev));
    }
    sync_auth(&mut node, auth);
    LoopResult {
        summary: stats.summary(),
        faults: BackendFaults {
            imu: imu.faults(),
            motors: motors.faults(),
        },
        counters: node.counters(),
        link: *node.link_stats(),
        watchdog,
        watchdog_lost,
    }
}

/// Starts the motor watchdog process for motors that have a stop plan (sysfs PWM), unless
/// `watchdog.enabled = false`.
fn start_watchdog(cfg: &Config, motors: &dyn Motors) -> Result<Option<Watchdog>, DaemonError> {
    let Some(plan) = motors.stop_plan() else {
        return Ok(None);
    };
    if !cfg.watchdog.enabled {
        tracing::warn!(
            "watchdog.enabled = false: nothing stops the motors if this process dies or stalls"
        );
        return Ok(None);
    }
    let exe = std::env::current_exe().map_err(|e| {
        DaemonError::Runtime(format!("motor watchdog: cannot find own binary: {e}"))
    })?;
    let prio = (cfg.rt_loop.fifo_priority > 0).then_some(cfg.rt_loop.fifo_priority);
    let w = Watchdog::spawn(&exe, &plan, &cfg.watchdog, prio).map_err(|e| {
        DaemonError::Runtime(format!(
            "cannot start the motor watchdog {}: {e}",
            exe.display()
        ))
    })?;
    tracing::info!(
        "motor watchdog: pid {}, trips after {:.0} ms without a loop tick or when this process ends",
        w.pid(),
        cfg.watchdog.timeout_s * 1e3
    );
    Ok(Some(w))
}

/// How the logs name the link's mode.
pub fn link_kind(authenticated: bool) -> &'static str {
    if authenticated {
        "authenticated"
    } else {
        "UNAUTHENTICATED"
    }
}
