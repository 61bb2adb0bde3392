//! The real-time runner: the simulated vehicle on the wall clock, talking to the real daemons.
//!
//! Two threads:
//!
//! * [`plant_loop`]: the plant (2) stepped at 10 kHz in 1 ms batches against absolute deadlines, IMU
//!   datagrams to the onboard daemon at 1 kHz, pose (sim datagrams or NatNet) to the ground daemon at the
//!   mocap rate with the profile's noise and latency, motor duties applied as they arrive, perturbations
//!   (17) at the ground's mission time, 100 Hz samples recorded for the report.
//! * [`link_loop`]: the serial radio: two pseudo-terminal pairs, one per daemon, and a
//!   [`crate::link_emulator::LinkEmulator`] per direction between their masters, plus decoding taps that
//!   count what each side sent and what each side received.
//!
//! [`Session`] starts both and collects the [`SessionReport`]; `sim-link serve` and `sim-link demo` are
//! thin shells around it.

pub mod attack;
pub mod ground_config;
pub mod link_loop;
pub mod mission_clock;
pub mod onboard_config;
pub mod plant_loop;
pub mod session;
pub mod signals;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

pub use session::{Session, SessionConfig, SessionReport};

/// Sentinel for "mission start not known yet".
const UNKNOWN: u64 = u64::MAX;

/// State the threads share, all atomics: the plant and link threads run SCHED_FIFO, and a mutex shared
/// with an ordinary thread (the demo's progress printer) could be held by that thread while it is
/// preempted, stalling the simulator for as long as the scheduler pleases (priority inversion; seen as
/// 70 ms IMU gaps under a loaded machine before this was lock-free).
#[derive(Debug)]
pub struct Shared {
    stop: AtomicBool,
    mission_start_us: AtomicU64,
    mission_phase: AtomicU64,
    no_fifo: AtomicBool,
    mission_t: AtomicF64,
    phase: AtomicU64,
    pos_err_m: AtomicF64,
    height_m: AtomicF64,
    pwm_pct: [AtomicF64; 4],
    setpoints_tx: AtomicU64,
    setpoints_rx: AtomicU64,
    chunks_lost: AtomicU64,
    crc_errors: AtomicU64,
    outage: AtomicBool,
}

/// An `f64` in an `AtomicU64` (relaxed: each field is a sample for display, not a synchronisation).
#[derive(Debug)]
struct AtomicF64(AtomicU64);

impl AtomicF64 {
    fn new(v: f64) -> Self {
        Self(AtomicU64::new(v.to_bits()))
    }
    fn set(&self, v: f64) {
        self.0.store(v.to_bits(), Ordering::Relaxed);
    }
    fn get(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
}

/// What the demo prints once a second.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Progress {
    /// Mission time [s] (NaN before takeoff).
    pub mission_t: f64,
    /// Ground's mission phase code.
    pub phase: u8,
    /// Distance from the reference [m].
    pub pos_err_m: f64,
    /// Height above the floor [m].
    pub height_m: f64,
    /// Rotor duties [%].
    pub pwm_pct: [f64; 4],
    /// Setpoint frames the ground sent while flying (uplink tap) [frames].
    pub setpoints_tx: u64,
    /// Frames the vehicle decoded [frames].
    pub setpoints_rx: u64,
    /// Frames lost by the emulated radio, both directions [chunks].
    pub chunks_lost: u64,
    /// CRC errors seen by either receiver tap [frames].
    pub crc_errors: u64,
    /// Whether a link outage is in force.
    pub outage: bool,
}

impl Shared {
    /// Fresh shared state.
    pub fn new() -> Self {
        Self {
            stop: AtomicBool::new(false),
            mission_start_us: AtomicU64::new(UNKNOWN),
            mission_phase: AtomicU64::new(0),
            no_fifo: AtomicBool::new(false),
            mission_t: AtomicF64::new(f64::NAN),
            phase: AtomicU64::new(0),
            pos_err_m: AtomicF64::new(f64::NAN),
            height_m: AtomicF64::new(0.0),
            pwm_pct: std::array::from_fn(|_| AtomicF64::new(0.0)),
            setpoints_tx: AtomicU64::new(0),
            setpoints_rx: AtomicU64::new(0),
            chunks_lost: AtomicU64::new(0),
            crc_errors: AtomicU64::new(0),
            outage: AtomicBool::new(false),
        }
    }

    fn note_no_fifo(&self) {
        self.no_fifo.store(true, Ordering::SeqCst);
    }

    /// Whether a simulator thread had to run without SCHED_FIFO (timing then depends on the load).
    pub fn ran_without_fifo(&self) -> bool {
        self.no_fifo.load(Ordering::SeqCst)
    }

    /// Asks both threads to finish.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    /// Whether a stop was requested.
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }

    /// Mission start on the runner's clock [µs], once the ground has reported it.
    pub fn mission_start_us(&self) -> Option<u64> {
        match self.mission_start_us.load(Ordering::SeqCst) {
            UNKNOWN => None,
            v => Some(v),
        }
    }

    fn set_mission_start_us(&self, us: u64) {
        let _ =
            self.mission_start_us
                .compare_exchange(UNKNOWN, us, Ordering::SeqCst, Ordering::SeqCst);
    }

    /// The ground's mission phase code (see `ground::station::MissionPhase`).
    pub fn mission_phase(&self) -> u8 {
        self.mission_phase.load(Ordering::SeqCst) as u8
    }

    fn set_mission_phase(&self, code: u8) {
        self.mission_phase.store(u64::from(code), Ordering::SeqCst);
    }

    /// A snapshot of the latest progress (fields may come from slightly different instants).
    pub fn progress(&self) -> Progress {
        Progress {
            mission_t: self.mission_t.get(),
            phase: self.phase.load(Ordering::Relaxed) as u8,
            pos_err_m: self.pos_err_m.get(),
            height_m: self.height_m.get(),
            pwm_pct: std::array::from_fn(|i| self.pwm_pct[i].get()),
            setpoints_tx: self.setpoints_tx.load(Ordering::Relaxed),
            setpoints_rx: self.setpoints_rx.load(Ordering::Relaxed),
            chunks_lost: self.chunks_lost.load(Ordering::Relaxed),
            crc_errors: self.crc_errors.load(Ordering::Relaxed),
            outage: self.outage.load(Ordering::Relaxed),
        }
    }

    fn set_plant_progress(&self, mission_t: f64, phase: u8, err: f64, height: f64, pwm: [f64; 4]) {
        self.mission_t.set(mission_t);
        self.phase.store(u64::from(phase), Ordering::Relaxed);
        self.pos_err_m.set(err);
        self.height_m.set(height);
        for (a, v) in self.pwm_pct.iter().zip(pwm) {
            a.set(v);
        }
    }

    fn set_link_progress(&self, tx: u64, rx: u64, lost: u64, crc: u64, outage: bool) {
        self.setpoints_tx.store(tx, Ordering::Relaxed);
        self.setpoints_rx.store(rx, Ordering::Relaxed);
        self.chunks_lost.store(lost, Ordering::Relaxed);
        self.crc_errors.store(crc, Ordering::Relaxed);
        self.outage.store(outage, Ordering::Relaxed);
    }
}

impl Default for Shared {
    fn default() -> Self {
        Self::new()
    }
}
