//! Bench commands that drive the ESCs directly, without the flight loop: `onboard motor-test`,
//! `onboard esc-calibrate` and `onboard motors-off` (docs/deploy.md, "ESCs: outputs, calibration, motor test").
//!
//! Safety interlocks: the spinning commands refuse to start without `--props-off` (the operator
//! states the propellers are removed), cap the throttle at [`MAX_TEST_THROTTLE`] and the time at
//! [`MAX_TEST_SECONDS`], stop at once on Ctrl-C, and take the PWM chip's lock, so they cannot run
//! while the flight daemon owns the outputs (and the daemon cannot start while they run). Every
//! way out (done, error, Ctrl-C) ends with the stop pulse and the outputs disabled
//! ([`SysfsPwmMotors`]'s `Drop`).

use std::io::{BufRead, Write};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::backend::linux::pwm_fs::PwmFs;
use crate::backend::linux::{PwmConfig, SysfsPwmMotors};

/// Highest throttle a motor test accepts [fraction of the range]: enough to see the direction.
pub const MAX_TEST_THROTTLE: f64 = 0.3;
/// Longest motor test \[s\].
pub const MAX_TEST_SECONDS: f64 = 5.0;

/// What a motor test does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorTest {
    /// Motor 1..=4 (mixer numbering), or `None` for each motor in turn.
    pub motor: Option<usize>,
    /// Throttle [fraction of the min..max range], 0..=[`MAX_TEST_THROTTLE`].
    pub throttle: f64,
    /// How long each motor spins \[s\], 0..=[`MAX_TEST_SECONDS`].
    pub seconds: f64,
    /// Stop pulse held with the outputs enabled before spinning, so the ESCs arm \[s\].
    pub esc_arm_s: f64,
    /// The operator's statement that the propellers are off.
    pub props_off: bool,
}

/// Why a bench command refused or failed.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// Refused before touching an output (exit 2).
    #[error("{0}")]
    Refused(String),
    /// The PWM bring-up failed (exit 2: a device problem).
    #[error("{0}")]
    Device(String),
    /// Stopped by Ctrl-C or the end of the input (motors stopped; exit 1).
    #[error("{0}")]
    Aborted(String),
}

impl MotorTest {
    /// The interlocks and ranges.
    pub fn check(&self) -> Result<(), BenchError> {
        if !self.props_off {
            return Err(BenchError::Refused(
                "motor-test spins the motors: remove every propeller, then pass --props-off".into(),
            ));
        }
        if let Some(m) = self.motor
            && !(1..=4).contains(&m)
        {
            return Err(BenchError::Refused(format!(
                "--motor {m}: expected 1..=4 (mixer numbering, docs/deploy.md)"
            )));
        }
        if !(0.0..=MAX_TEST_THROTTLE).contains(&self.throttle) {
            return Err(BenchError::Refused(format!(
                "--throttle {}: expected 0..={MAX_TEST_THROTTLE}",
                self.throttle
            )));
        }
        if !(0.0..=MAX_TEST_SECONDS).contains(&self.seconds)
            || !(0.0..=10.0).contains(&self.esc_arm_s)
        {
            return Err(BenchError::Refused(format!(
                "--seconds {} / --esc-arm-s {}: expected 0..={MAX_TEST_SECONDS} / 0..=10",
                self.seconds, self.esc_arm_s
            )));
        }
        Ok(())
    }
}

fn open(cfg: &PwmConfig, fs: Arc<dyn PwmFs>) -> Result<SysfsPwmMotors, BenchError> {
    SysfsPwmMotors::open_with(cfg, fs).map_err(|e| BenchError::Device(e.to_string()))
}

/// Sleeps `d` in small steps; `Err` as soon as `stop()` says so.
fn wait(d: Duration, stop: &dyn Fn() -> bool) -> Result<(), BenchError> {
    let until = Instant::now() + d;
    while Instant::now() < until {
        if stop() {
            return Err(BenchError::Aborted(
                "interrupted: motors stopped, outputs disabled".into(),
            ));
        }
        std::thread::sleep((until - Instant::now()).min(Duration::from_millis(10)));
    }
    Ok(())
}

/// Spins the chosen motor(s) one at a time at `t.throttle` for `t.seconds` each, after holding the
/// stop pulse `t.esc_arm_s`; `stop` is polled every 10 ms (Ctrl-C).
pub fn motor_test(
    cfg: &PwmConfig,
    fs: Arc<dyn PwmFs>,
    t: &MotorTest,
    stop: &dyn Fn() -> bool,
    out: &mut dyn Write,
) -> Result<(), BenchError> {
    t.check()?;
    let mut m = open(cfg, fs)?;
    let esc = *m.esc();
    let stop_pulses = [0, 1, 2, 3].map(|i| esc.stop_pulse(i));
    let _ = writeln!(
        out,
        "motor-test: stop pulse for {:.1} s so the ESCs arm",
        t.esc_arm_s
    );
    m.write_pulses(stop_pulses);
    wait(Duration::from_secs_f64(t.esc_arm_s), stop)?;
    let motors: Vec<usize> = match t.motor {
        Some(n) => vec![n - 1],
        None => (0..4).collect(),
    };
    for i in motors {
        let mut pulses = stop_pulses;
        // The plain range, no idle floor: throttle 0 means stopped here.
        let (lo, hi) = (esc.min_ns[i], esc.max_ns[i]);
        pulses[i] = lo + (t.throttle * (hi - lo) as f64).round() as u64;
        let _ = writeln!(
            out,
            "motor-test: motor {} at {:.0} % ({} µs) for {:.1} s: check its position and direction",
            i + 1,
            t.throttle * 100.0,
            pulses[i] / 1000,
            t.seconds
        );
        m.write_pulses(pulses);
        let r = wait(Duration::from_secs_f64(t.seconds), stop);
        m.write_pulses(stop_pulses);
        r?;
    }
    let _ = writeln!(out, "motor-test: done, motors stopped, outputs disabled");
    Ok(())
}

/// The classic all-at-once throttle-range calibration: full-throttle pulse with the ESCs
/// unpowered, the operator connects the battery (the ESCs learn the top), Enter, then the
/// throttle-0 pulse (they learn the bottom), Enter when they have confirmed. Input ending early
/// disables the outputs instead of finishing.
pub fn esc_calibrate(
    cfg: &PwmConfig,
    fs: Arc<dyn PwmFs>,
    props_off: bool,
    input: &mut dyn BufRead,
    out: &mut dyn Write,
) -> Result<(), BenchError> {
    if !props_off {
        return Err(BenchError::Refused(
            "esc-calibrate sends full throttle: remove every propeller, then pass --props-off"
                .into(),
        ));
    }
    let mut m = open(cfg, fs)?;
    let esc = *m.esc();
    let mut line = String::new();
    let mut enter = |out: &mut dyn Write, prompt: &str| -> Result<(), BenchError> {
        let _ = write!(out, "{prompt} ");
        let _ = out.flush();
        line.clear();
        match input.read_line(&mut line) {
            Ok(n) if n > 0 => Ok(()),
            _ => Err(BenchError::Aborted(
                "esc-calibrate: input ended; outputs disabled, calibration NOT done: disconnect \
                 the ESC battery"
                    .into(),
            )),
        }
    };
    enter(
        out,
        "esc-calibrate: DISCONNECT the ESC battery, propellers off. Press Enter to send full throttle.",
    )?;
    m.write_pulses(esc.max_ns);
    let _ = writeln!(
        out,
        "esc-calibrate: full throttle {:?} µs on motors 1..4.",
        esc.max_ns.map(|p| p / 1000)
    );
    enter(
        out,
        "esc-calibrate: CONNECT the battery now; after the ESCs' top-of-range beeps press Enter.",
    )?;
    m.write_pulses(esc.min_ns);
    let _ = writeln!(
        out,
        "esc-calibrate: throttle 0 {:?} µs on motors 1..4.",
        esc.min_ns.map(|p| p / 1000)
    );
    enter(
        out,
        "esc-calibrate: after the ESCs' confirmation beeps press Enter.",
    )?;
    drop(m);
    let _ = writeln!(
        out,
        "esc-calibrate: done; outputs disabled. Disconnect the battery; the ESCs keep the range."
    );
    Ok(())
}

/// Brings the outputs up and leaves them at the stop pulse, disabled (systemd `ExecStopPost=`,
/// or by hand after anything went wrong).
pub fn motors_off(cfg: &PwmConfig, fs: Arc<dyn PwmFs>) -> Result<(), BenchError> {
    drop(open(cfg, fs)?);
    Ok(())
}
