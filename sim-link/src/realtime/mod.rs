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

pub mod link_loop;
pub mod plant_loop;
pub mod session;
pub mod signals;

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

pub use session::{Session, SessionConfig, SessionReport};

/// Sentinel for "mission start not known yet".
const UNKNOWN: u64 = u64::MAX;

/// State the threads share. Atomics for what is read every tick; one mutex for the progress snapshot.
#[derive(Debug)]
pub struct Shared {
    stop: AtomicBool,
    mission_start_us: AtomicU64,
    mission_phase: AtomicU64,
    progress: Mutex<Progress>,
    no_fifo: AtomicBool,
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
    /// Setpoint frames the ground sent (uplink tap) [frames].
    pub setpoints_tx: u64,
    /// Setpoint frames delivered to the vehicle [frames].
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
            progress: Mutex::new(Progress {
                mission_t: f64::NAN,
                ..Progress::default()
            }),
            no_fifo: AtomicBool::new(false),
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

    /// A copy of the latest progress.
    pub fn progress(&self) -> Progress {
        match self.progress.lock() {
            Ok(p) => *p,
            Err(p) => *p.into_inner(),
        }
    }

    fn update_progress(&self, f: impl FnOnce(&mut Progress)) {
        let mut g = match self.progress.lock() {
            Ok(g) => g,
            Err(p) => p.into_inner(),
        };
        f(&mut g);
    }
}

impl Default for Shared {
    fn default() -> Self {
        Self::new()
    }
}
