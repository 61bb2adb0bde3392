//! Timing benchmark of the onboard loop: the real RT loop (`rt::periodic`, absolute deadlines,
//! SCHED_FIFO + mlockall when permitted) against a tokio `interval(1 ms)` loop, both running the
//! same real `VehicleNode` work per tick (setpoint frames decoded at 50 Hz, supervisor,
//! `AttitudeController`, telemetry encoded at 10 Hz). Prints lateness p50/p99/max and per-tick
//! compute time for both, their ratio, and resident memory.
//!
//!     cargo run --release -p onboard --example onboard-timing -- --secs 60
//!
//! An example, not one of the daemon crate's binaries: tokio is only here (for the comparison), so it
//! is a dev-dependency of `onboard`, not something the daemon links.
//!
//! `--mode concurrent` (default) runs the two loops at the same time on separate threads, so they
//! see the same background load; `--mode sequential` runs RT first, then tokio.
//! `--daemon BIN` additionally starts the real onboard daemon on a PTY with a fake sim-link for
//! a few seconds and reports its VmRSS.

use std::io::Read;
use std::net::UdpSocket;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use common::realtime::{RealtimeRequest, enter_realtime};
use onboard::backend::ImuSample;
use onboard::backend::sim_imu_wire::{ImuPacket, MotorPacket};
use onboard::rt::clock::monotonic_now;
use onboard::rt::histogram::Histogram;
use onboard::rt::periodic::{LoopStats, LoopSummary, run_periodic_spin};
use onboard::vehicle_node::{NodeConfig, VehicleNode};
use protocol::{Command, CommandKind, Message, Setpoint};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    Concurrent,
    Sequential,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Work {
    /// VehicleNode: decode, supervisor, AttitudeController, telemetry.
    Node,
    /// An empty body: the floor of the compute measurement (clock reads, cache state).
    Null,
}

#[derive(Parser, Debug)]
#[command(
    name = "onboard-timing",
    about = "RT loop vs tokio interval(1 ms): lateness and compute per tick"
)]
struct Args {
    /// Seconds each loop runs.
    #[arg(long, default_value_t = 60.0)]
    secs: f64,
    /// Run both loops at once (same load) or one after the other.
    #[arg(long, value_enum, default_value_t = Mode::Concurrent)]
    mode: Mode,
    /// SCHED_FIFO priority for the RT loop (0 = do not ask).
    #[arg(long, default_value_t = 50)]
    fifo_priority: i32,
    /// Busy-wait this long before each RT deadline instead of sleeping, in µs (0 = pure sleep).
    #[arg(long, default_value_t = 0)]
    spin_us: u64,
    /// Pin the RT loop thread to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Per-tick work: the real node, or nothing (to see the measurement floor).
    #[arg(long, value_enum, default_value_t = Work::Node)]
    work: Work,
    /// Also measure the resident memory of this onboard daemon binary.
    #[arg(long, value_name = "BIN")]
    daemon: Option<std::path::PathBuf>,
}

/// The per-tick work of both loops: a real, armed VehicleNode fed like the daemon feeds it.
struct Workload {
    node: VehicleNode,
    frames: Vec<Vec<u8>>,
    txbuf: [u8; protocol::MAX_FRAME_LEN],
    tx_bytes: u64,
    tick: u64,
    null: bool,
}

impl Workload {
    fn new(work: Work) -> Self {
        let mut node = VehicleNode::new(&NodeConfig::paper());
        // Pre-encode 50 distinct setpoints (a slow circle) so decoding is real work.
        let frames: Vec<Vec<u8>> = (0..50u8)
            .map(|i| {
                let a = f32::from(i) * 0.1256;
                let sp = Setpoint {
                    theta_d: 0.1 * a.sin(),
                    phi_d: 0.1 * a.cos(),
                    theta_rate_d: 0.05 * a.cos(),
                    phi_rate_d: -0.05 * a.sin(),
                    u_tilde: 0.1,
                    tau_psi_tilde: 0.0,
                };
                let mut buf = [0u8; protocol::MAX_FRAME_LEN];
                let n = protocol::encode(&Message::Setpoint(sp), i, &mut buf).expect("encodes");
                buf[..n].to_vec()
            })
            .collect();
        let now = monotonic_now();
        node.handle_bytes(&frames[0], now);
        node.tick(Some(&imu(now, 0)), now);
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let n = protocol::encode(
            &Message::Command(Command {
                kind: CommandKind::Arm,
            }),
            200,
            &mut buf,
        )
        .expect("encodes");
        node.handle_bytes(&buf[..n], now);
        Self {
            node,
            frames,
            txbuf: [0; protocol::MAX_FRAME_LEN],
            tx_bytes: 0,
            tick: 0,
            null: work == Work::Null,
        }
    }

    /// One tick of daemon work, minus the syscalls (serial channel, UDP) the daemon adds.
    fn step(&mut self, now: Duration) {
        if self.null {
            self.tick += 1;
            std::hint::black_box(now);
            return;
        }
        if self.tick.is_multiple_of(20) {
            let f = &self.frames[((self.tick / 20) % 50) as usize];
            self.node.handle_bytes(f, now);
        }
        let a = self.node.tick(Some(&imu(now, self.tick)), now);
        std::hint::black_box(a);
        while let Some(n) = self.node.poll_transmit(now, &mut self.txbuf) {
            self.tx_bytes += n as u64;
        }
        while self.node.poll_event().is_some() {}
        self.tick += 1;
    }
}

/// A vehicle rocking gently, so the controller is not fed constants.
fn imu(now: Duration, tick: u64) -> ImuSample {
    let t = tick as f64 * 1e-3;
    ImuSample {
        at: now,
        gyro: [0.1 * (2.0 * t).cos(), -0.075 * (1.5 * t).sin(), 0.0],
        accel: [0.0, 0.0, -9.81],
        exact_attitude: Some(onboard::law::AttitudeState {
            phi: 0.05 * (2.0 * t).sin(),
            theta: 0.05 * (1.5 * t).cos(),
            psi: 0.0,
            phi_rate: 0.1 * (2.0 * t).cos(),
            theta_rate: -0.075 * (1.5 * t).sin(),
            psi_rate: 0.0,
        }),
    }
}

fn run_rt(
    secs: f64,
    fifo_priority: i32,
    spin: Duration,
    cpu: Option<usize>,
    work: Work,
) -> (LoopSummary, String, bool) {
    let status = enter_realtime(&RealtimeRequest {
        fifo_priority: (fifo_priority > 0).then_some(fifo_priority),
        lock_memory: true,
        cpu,
    });
    let mut work = Workload::new(work);
    let mut stats = LoopStats::default();
    let stop = AtomicBool::new(false);
    let end = monotonic_now() + Duration::from_secs_f64(secs);
    run_periodic_spin(
        Duration::from_millis(1),
        spin,
        &stop,
        &mut stats,
        |tick, _| {
            work.step(tick.now);
            tick.now < end
        },
    );
    let armed = work.node.arm_state() == protocol::ArmState::Armed;
    (
        stats.summary(),
        format!(
            "SCHED_FIFO {}, mlockall {}, pinned {}, spin {} µs",
            status.fifo,
            status.locked,
            status.pinned,
            spin.as_micros()
        ),
        armed,
    )
}

fn run_tokio(secs: f64, work: Work) -> (LoopSummary, bool) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .expect("tokio runtime");
    rt.block_on(async move {
        let mut work = Workload::new(work);
        let mut lateness = Histogram::new(20_000);
        let mut compute = Histogram::with_resolution(50_000, 100);
        let mut ticks = 0u64;
        let mut interval = tokio::time::interval(Duration::from_millis(1));
        let start = tokio::time::Instant::now();
        let end = start + Duration::from_secs_f64(secs);
        loop {
            let deadline = interval.tick().await;
            let woke = tokio::time::Instant::now();
            if woke >= end {
                break;
            }
            lateness.record(woke.saturating_duration_since(deadline));
            let t0 = monotonic_now();
            work.step(t0);
            compute.record(monotonic_now().saturating_sub(t0));
            ticks += 1;
        }
        let q = |h: &Histogram| [h.quantile(0.5), h.quantile(0.99), h.max()];
        let armed = work.node.arm_state() == protocol::ArmState::Armed;
        (
            LoopSummary {
                ticks,
                missed: 0,
                stalls: 0,
                longest_stall: Duration::ZERO,
                lateness: q(&lateness),
                compute: q(&compute),
                compute_mean: compute.mean(),
            },
            armed,
        )
    })
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

fn print_row(name: &str, s: &LoopSummary) {
    println!(
        "{name:<26} {:>8} {:>7} {:>9.0} {:>9.0} {:>9.0} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
        s.ticks,
        s.missed,
        us(s.lateness[0]),
        us(s.lateness[1]),
        us(s.lateness[2]),
        us(s.compute[0]),
        us(s.compute[1]),
        us(s.compute[2]),
        us(s.compute_mean)
    );
}

/// Starts the daemon on a PTY against a fake sim-link, arms it, reads VmRSS after `secs`.
fn daemon_rss(bin: &std::path::Path, secs: f64) -> Result<(u64, String), String> {
    use serialport::SerialPort;
    use std::io::Write;
    use std::os::fd::AsRawFd;
    let (mut master, slave) = serialport::TTYPort::pair().map_err(|e| format!("pty: {e}"))?;
    let name = slave.name().ok_or("pty has no name")?;
    drop(slave);
    // posix_openpt gives no O_CLOEXEC: without it the daemon inherits the master and never sees EOF.
    common::fd::set_cloexec_raw(master.as_raw_fd()).map_err(|e| format!("FD_CLOEXEC: {e}"))?;
    master
        .set_timeout(Duration::from_millis(5))
        .map_err(|e| e.to_string())?;
    let sock = UdpSocket::bind("127.0.0.1:0").map_err(|e| e.to_string())?;
    sock.set_read_timeout(Some(Duration::from_millis(1)))
        .map_err(|e| e.to_string())?;
    let addr = sock.local_addr().map_err(|e| e.to_string())?;
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let sim = std::thread::spawn(move || {
        let (mut peer, mut buf, mut seq) = (None, [0u8; 128], 0u32);
        while !stop2.load(Ordering::Relaxed) {
            if let Ok((n, from)) = sock.recv_from(&mut buf)
                && MotorPacket::decode(&buf[..n]).is_ok()
            {
                peer = Some(from);
            }
            if let Some(p) = peer {
                let pkt = ImuPacket {
                    seq,
                    accel: [0.0, 0.0, -9.81],
                    ..Default::default()
                };
                seq = seq.wrapping_add(1);
                let _ = sock.send_to(&pkt.encode(), p);
            }
        }
    });
    let mut child = std::process::Command::new(bin)
        .args([
            "--serial",
            &name,
            "--sim-addr",
            &addr.to_string(),
            "--telemetry-hz",
            "50",
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| format!("spawn {}: {e}", bin.display()))?;
    let start = Instant::now();
    let mut seq = 0u8;
    let mut sink = [0u8; 512];
    while start.elapsed().as_secs_f64() < secs {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let m = if seq == 10 {
            Message::Command(Command {
                kind: CommandKind::Arm,
            })
        } else {
            Message::Setpoint(Setpoint::default())
        };
        if let Ok(n) = protocol::encode(&m, seq, &mut buf) {
            let _ = master.write_all(&buf[..n]);
        }
        seq = seq.wrapping_add(1);
        let _ = master.read(&mut sink);
        std::thread::sleep(Duration::from_millis(20));
    }
    let rss = common::process::vm_rss_kib(child.id()).ok_or("no VmRSS for the daemon")?;
    let pid = i32::try_from(child.id()).map_err(|e| format!("pid: {e}"))?;
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid),
        nix::sys::signal::Signal::SIGINT,
    );
    let code = match common::process::wait_timeout(&mut child, Duration::from_secs(10)) {
        Ok(Some(s)) => s.code(),
        Ok(None) => {
            let _ = child.kill();
            let _ = child.wait();
            return Err("the daemon did not stop within 10 s of SIGINT; killed".into());
        }
        Err(e) => return Err(format!("waiting for the daemon: {e}")),
    };
    let mut log = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut log);
    }
    // The daemon's own loop figures (its compute includes the UDP and channel syscalls).
    let summary = log
        .lines()
        .find(|l| l.contains("stopped, motors off"))
        .and_then(|l| l.split("motors off. ").nth(1))
        .unwrap_or("(no summary line)")
        .to_string();
    stop.store(true, Ordering::Relaxed);
    let _ = sim.join();
    if code != Some(0) {
        return Err(format!("daemon exited with {code:?}"));
    }
    Ok((rss, summary))
}

fn main() -> ExitCode {
    let args = Args::parse();
    if !(args.secs.is_finite() && args.secs > 0.0) {
        eprintln!("onboard-timing: --secs must be positive");
        return ExitCode::from(2);
    }
    let secs = args.secs;
    let fifo = args.fifo_priority;
    let spin = Duration::from_micros(args.spin_us);
    let cpu = args.cpu;
    let work = args.work;
    println!(
        "onboard-timing: {secs} s per loop, mode {:?}, {} CPUs",
        args.mode,
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    let ((rt, rt_status, rt_armed), (tk, tk_armed)) = match args.mode {
        Mode::Concurrent => {
            let rt = std::thread::Builder::new()
                .name("rt-loop".into())
                .spawn(move || run_rt(secs, fifo, spin, cpu, work))
                .expect("spawn");
            let tk = std::thread::Builder::new()
                .name("tokio-loop".into())
                .spawn(move || run_tokio(secs, work))
                .expect("spawn");
            (
                rt.join().expect("rt thread"),
                tk.join().expect("tokio thread"),
            )
        }
        Mode::Sequential => {
            let rt = std::thread::spawn(move || run_rt(secs, fifo, spin, cpu, work))
                .join()
                .expect("rt thread");
            let tk = std::thread::spawn(move || run_tokio(secs, work))
                .join()
                .expect("tokio thread");
            (rt, tk)
        }
    };
    if work == Work::Node {
        println!(
            "RT loop: {rt_status}; both workloads stayed armed: {}",
            rt_armed && tk_armed
        );
    } else {
        println!("RT loop: {rt_status}; empty per-tick body (measurement floor)");
    }
    println!(
        "{:<26} {:>8} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "loop",
        "ticks",
        "missed",
        "late p50",
        "late p99",
        "late max",
        "cpu p50",
        "cpu p99",
        "cpu max",
        "cpu mean"
    );
    println!(
        "{:<26} {:>8} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "", "", "", "[µs]", "[µs]", "[µs]", "[µs]", "[µs]", "[µs]", "[µs]"
    );
    print_row("rt (clock_nanosleep abs)", &rt);
    print_row("tokio interval(1 ms)", &tk);
    let ratio = |a: Duration, b: Duration| a.as_secs_f64() / b.as_secs_f64().max(1e-9);
    println!(
        "lateness ratio tokio/rt: p50 {:.1}x, p99 {:.1}x, max {:.1}x",
        ratio(tk.lateness[0], rt.lateness[0]),
        ratio(tk.lateness[1], rt.lateness[1]),
        ratio(tk.lateness[2], rt.lateness[2])
    );
    let rss =
        common::process::vm_rss_kib(std::process::id()).map_or("?".into(), |k| format!("{k} KiB"));
    println!("VmRSS of this benchmark process: {rss}");
    if let Some(bin) = &args.daemon {
        match daemon_rss(bin, 5.0) {
            Ok((k, summary)) => {
                println!(
                    "VmRSS of the onboard daemon after 5 s armed on a PTY + fake sim-link: {k} KiB"
                );
                println!(
                    "the daemon's own loop over those 5 s (compute includes UDP + channel syscalls): {summary}"
                );
            }
            Err(e) => {
                eprintln!("onboard-timing: daemon RSS: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    if work == Work::Node {
        let ok = rt.lateness[1] <= Duration::from_micros(300)
            && ratio(tk.lateness[1], rt.lateness[1]) >= 3.0
            && rt.compute[1] <= Duration::from_micros(5);
        println!(
            "targets (rt p99 ≤ 300 µs, ≥ 3× better p99 than tokio, compute p99 ≤ 5 µs): {}",
            if ok { "met" } else { "NOT met" }
        );
    }
    ExitCode::SUCCESS
}
