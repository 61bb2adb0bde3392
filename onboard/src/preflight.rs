//! Pre-flight checks the daemon applies at the moment the vehicle arms, on top of the
//! supervisor's own (fresh setpoints, fresh IMU, level, not killed): each refusal is named.
//!
//! * **gyro calibrated**: the Linux IMU's start-up bias calibration (`linux.gyro_cal_s`) is done;
//! * **gyro still**: every gyro sample of the last second below `gyro_still_rad_s` (a vehicle
//!   carried or wobbling on the pad, or a gyro with a large offset, is not armed);
//! * **loop healthy**: at most `max_missed_ticks` deadlines missed in the last second, and at
//!   most as many ticks whose compute time exceeded the period. Counted, not "any": one tick
//!   stretched by the scheduler on a shared machine is not a loop that cannot keep up (a single
//!   1.36 ms tick once refused an Arm in CI), while a loop that regularly overruns is refused
//!   within the second;
//! * **PWM writes working**: no failed motor write in the last second;
//! * **link present**: the serial port is open;
//! * **battery above threshold** (with a `[battery]` source): a fresh pack voltage at or above
//!   `battery.cells × battery.arm_min_cell_v` ([`Preflight::with_battery_min`]).
//!
//! Sans-IO and allocation-free: the loop feeds one tick at a time (ten 100 ms buckets).
//! Every tick, before the commands received are handled, the daemon hands the verdict to the
//! node ([`crate::vehicle_node::VehicleNode::set_preflight`]); the supervisor refuses an Arm
//! while it fails ([`crate::supervisor::Refusal::Preflight`]), and the ack names the check
//! ([`PreflightRefusal::kind`], protocol codes 0x10..=0x18), so the ground sees a refused Arm,
//! not an accepted one. No pulse reaches the ESCs: the refused Arm never arms.

use core::time::Duration;

use protocol::PreflightCheck;
use serde::{Deserialize, Serialize};

/// `\[preflight\]` in the config file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PreflightConfig {
    /// Apply the checks at arming.
    pub enabled: bool,
    /// Largest gyro rate on any axis in the last second to count as still \[rad/s\].
    pub gyro_still_rad_s: f64,
    /// Most deadlines the loop may miss in the last second to arm [ticks], 0..=1000; also the
    /// most ticks whose compute time may exceed the period in it.
    pub max_missed_ticks: u64,
    /// Most deadlines the loop may miss in any second in flight [ticks], 1..=1000: above it the
    /// vehicle lands ([`Preflight::loop_failing`]). 0 = never. Larger than `max_missed_ticks`:
    /// a loop that misses a tenth of its deadlines still controls, but is not to be trusted
    /// for the rest of a flight.
    pub flight_max_missed_ticks: u64,
}

impl Default for PreflightConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            // 0.1 rad/s = 5.7 °/s: far above a still gyro's noise and offset, below a hand's wobble.
            gyro_still_rad_s: 0.1,
            max_missed_ticks: 10,
            flight_max_missed_ticks: 100,
        }
    }
}

impl PreflightConfig {
    /// Ranges.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.gyro_still_rad_s > 0.0 && self.gyro_still_rad_s <= 1.0) {
            return Err(format!(
                "preflight.gyro_still_rad_s = {}: expected 0 < x <= 1",
                self.gyro_still_rad_s
            ));
        }
        for (name, v) in [
            ("max_missed_ticks", self.max_missed_ticks),
            ("flight_max_missed_ticks", self.flight_max_missed_ticks),
        ] {
            if v > 1000 {
                return Err(format!(
                    "preflight.{name} = {v}: expected at most 1000 (ticks per second)"
                ));
            }
        }
        Ok(())
    }
}

/// Why arming was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PreflightRefusal {
    /// No IMU sample in the last second.
    NoImu,
    /// The gyro's start-up bias calibration has not finished (the vehicle was not still).
    GyroNotCalibrated,
    /// The largest gyro rate of the last second \[rad/s\] is above the limit.
    GyroNotStill { rate: f64, limit: f64 },
    /// Deadlines missed in the last second.
    LoopMissedTicks { missed: u64, limit: u64 },
    /// More ticks of the last second than allowed took longer than the period; `compute` is
    /// the worst of them.
    LoopOverrun {
        overruns: u64,
        limit: u64,
        compute: Duration,
        period: Duration,
    },
    /// Motor writes failed in the last second.
    PwmWritesFailing { failed: u64 },
    /// The serial port is not open.
    NoLink,
    /// A battery input is configured but gives no fresh reading.
    NoBatteryReading,
    /// The pack voltage \[V\] is below the pre-flight minimum \[V\].
    BatteryLow { volts: f64, min: f64 },
}

impl PreflightRefusal {
    /// Which check failed, as the ack names it (the values stay in the vehicle's log).
    pub fn kind(&self) -> PreflightCheck {
        match self {
            Self::NoLink => PreflightCheck::NoLink,
            Self::NoImu => PreflightCheck::NoImu,
            Self::GyroNotCalibrated => PreflightCheck::GyroNotCalibrated,
            Self::GyroNotStill { .. } => PreflightCheck::GyroNotStill,
            Self::LoopMissedTicks { .. } => PreflightCheck::LoopMissedTicks,
            Self::LoopOverrun { .. } => PreflightCheck::LoopOverrun,
            Self::PwmWritesFailing { .. } => PreflightCheck::PwmWritesFailing,
            Self::NoBatteryReading => PreflightCheck::NoBatteryReading,
            Self::BatteryLow { .. } => PreflightCheck::BatteryLow,
        }
    }
}

impl core::fmt::Display for PreflightRefusal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NoImu => write!(f, "no IMU sample in the last second"),
            Self::GyroNotCalibrated => write!(
                f,
                "gyro not calibrated: keep the vehicle still for linux.gyro_cal_s after start"
            ),
            Self::GyroNotStill { rate, limit } => write!(
                f,
                "gyro not still: {rate:.3} rad/s > preflight.gyro_still_rad_s = {limit} (keep the vehicle still)"
            ),
            Self::LoopMissedTicks { missed, limit } => write!(
                f,
                "loop unhealthy: {missed} missed ticks in the last second > preflight.max_missed_ticks = {limit}"
            ),
            Self::LoopOverrun {
                overruns,
                limit,
                compute,
                period,
            } => write!(
                f,
                "loop unhealthy: {overruns} ticks in the last second took longer than the {:.0} µs period (worst {:.0} µs) > preflight.max_missed_ticks = {limit}",
                period.as_secs_f64() * 1e6,
                compute.as_secs_f64() * 1e6,
            ),
            Self::PwmWritesFailing { failed } => {
                write!(f, "PWM writes failing: {failed} in the last second")
            }
            Self::NoLink => write!(f, "no link: the serial port is not open"),
            Self::NoBatteryReading => write!(
                f,
                "no battery reading: battery.source is set but gives no fresh voltage"
            ),
            Self::BatteryLow { volts, min } => write!(
                f,
                "battery low: {volts:.2} V < {min:.2} V (battery.cells × battery.arm_min_cell_v; charge or swap the pack)"
            ),
        }
    }
}

/// Buckets of the one-second window.
const BUCKETS: usize = 10;
/// Width of a bucket.
const BUCKET: Duration = Duration::from_millis(100);

#[derive(Debug, Clone, Copy, Default)]
struct Bucket {
    /// Index of the 100 ms slot this bucket holds (since the epoch).
    slot: u64,
    used: bool,
    imu_samples: u64,
    gyro_max: f64,
    missed: u64,
    compute_max: Duration,
    /// Ticks whose compute time exceeded the period.
    overruns: u64,
    motor_faults: u64,
}

/// One tick's observations.
#[derive(Debug, Clone, Copy)]
pub struct TickHealth {
    /// The gyro of the sample this tick received, if any \[rad/s\].
    pub gyro: Option<[f64; 3]>,
    /// Deadlines missed since the previous tick.
    pub missed: u64,
    /// Compute time of the previous tick.
    pub compute: Duration,
    /// Motor write failures since the previous tick.
    pub motor_faults: u64,
    /// Serial port open.
    pub link_open: bool,
    /// The IMU's gyro calibration is done ([`crate::backend::Imu::gyro_calibrated`]).
    pub gyro_calibrated: bool,
    /// Fresh filtered pack voltage \[V\] (`None`: no battery input, or stale).
    pub battery_v: Option<f64>,
}

/// The rolling one-second window.
#[derive(Debug, Clone)]
pub struct Preflight {
    cfg: PreflightConfig,
    period: Duration,
    buckets: [Bucket; BUCKETS],
    link_open: bool,
    gyro_calibrated: bool,
    battery_v: Option<f64>,
    battery_min_v: Option<f64>,
}

impl Preflight {
    /// Checks for a loop of `period`.
    pub fn new(cfg: PreflightConfig, period: Duration) -> Self {
        Self {
            cfg,
            period,
            buckets: [Bucket::default(); BUCKETS],
            link_open: false,
            gyro_calibrated: false,
            battery_v: None,
            battery_min_v: None,
        }
    }

    /// The same checks plus "battery at or above `min_v` \[V\]" (for a configured battery input).
    pub fn with_battery_min(mut self, min_v: f64) -> Self {
        self.battery_min_v = Some(min_v);
        self
    }

    /// Adds one tick at `now`.
    pub fn on_tick(&mut self, now: Duration, h: &TickHealth) {
        let slot = (now.as_nanos() / BUCKET.as_nanos()) as u64;
        let b = &mut self.buckets[(slot % BUCKETS as u64) as usize];
        if !b.used || b.slot != slot {
            *b = Bucket {
                slot,
                used: true,
                ..Bucket::default()
            };
        }
        if let Some(g) = h.gyro {
            b.imu_samples += 1;
            // f64::max skips NaN: a non-finite rate counts as not still.
            let m = if g.iter().all(|v| v.is_finite()) {
                g.iter().fold(0.0f64, |m, v| m.max(v.abs()))
            } else {
                f64::INFINITY
            };
            b.gyro_max = b.gyro_max.max(m);
        }
        b.missed += h.missed;
        b.compute_max = b.compute_max.max(h.compute);
        b.overruns += u64::from(h.compute > self.period);
        b.motor_faults += h.motor_faults;
        self.link_open = h.link_open;
        self.battery_v = h.battery_v;
        self.gyro_calibrated = h.gyro_calibrated;
    }

    /// In flight: the deadlines missed in the last second before `now` when above
    /// `flight_max_missed_ticks` (the vehicle should land), else `None`. Independent of `enabled`
    /// (that switches the arming checks only).
    pub fn loop_failing(&self, now: Duration) -> Option<u64> {
        let limit = self.cfg.flight_max_missed_ticks;
        let slot = (now.as_nanos() / BUCKET.as_nanos()) as u64;
        let missed: u64 = self
            .buckets
            .iter()
            .filter(|b| b.used && b.slot + BUCKETS as u64 > slot && b.slot <= slot)
            .map(|b| b.missed)
            .sum();
        (limit > 0 && missed > limit).then_some(missed)
    }

    /// The checks over the last second before `now` (disabled: always Ok).
    pub fn check(&self, now: Duration) -> Result<(), PreflightRefusal> {
        if !self.cfg.enabled {
            return Ok(());
        }
        let slot = (now.as_nanos() / BUCKET.as_nanos()) as u64;
        let recent = self
            .buckets
            .iter()
            .filter(|b| b.used && b.slot + BUCKETS as u64 > slot && b.slot <= slot);
        let (mut samples, mut gyro, mut missed, mut compute, mut overruns, mut faults) =
            (0u64, 0.0f64, 0u64, Duration::ZERO, 0u64, 0u64);
        for b in recent {
            samples += b.imu_samples;
            gyro = gyro.max(b.gyro_max);
            missed += b.missed;
            compute = compute.max(b.compute_max);
            overruns += b.overruns;
            faults += b.motor_faults;
        }
        if !self.link_open {
            return Err(PreflightRefusal::NoLink);
        }
        if samples == 0 {
            return Err(PreflightRefusal::NoImu);
        }
        if gyro > self.cfg.gyro_still_rad_s {
            return Err(PreflightRefusal::GyroNotStill {
                rate: gyro,
                limit: self.cfg.gyro_still_rad_s,
            });
        }
        // After the stillness check: a moving vehicle is also uncalibrated, and "not still"
        // names the cause.
        if !self.gyro_calibrated {
            return Err(PreflightRefusal::GyroNotCalibrated);
        }
        if missed > self.cfg.max_missed_ticks {
            return Err(PreflightRefusal::LoopMissedTicks {
                missed,
                limit: self.cfg.max_missed_ticks,
            });
        }
        if overruns > self.cfg.max_missed_ticks {
            return Err(PreflightRefusal::LoopOverrun {
                overruns,
                limit: self.cfg.max_missed_ticks,
                compute,
                period: self.period,
            });
        }
        if faults > 0 {
            return Err(PreflightRefusal::PwmWritesFailing { failed: faults });
        }
        if let Some(min) = self.battery_min_v {
            match self.battery_v {
                None => return Err(PreflightRefusal::NoBatteryReading),
                Some(volts) if volts < min => {
                    return Err(PreflightRefusal::BatteryLow { volts, min });
                }
                Some(_) => {}
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    fn healthy(gyro: [f64; 3]) -> TickHealth {
        TickHealth {
            gyro: Some(gyro),
            missed: 0,
            compute: Duration::from_micros(20),
            motor_faults: 0,
            link_open: true,
            gyro_calibrated: true,
            battery_v: None,
        }
    }

    fn run(p: &mut Preflight, from_ms: u64, to_ms: u64, h: impl Fn(u64) -> TickHealth) {
        for t in from_ms..to_ms {
            p.on_tick(MS * t as u32, &h(t));
        }
    }

    #[test]
    fn a_loop_missing_too_many_deadlines_in_flight_is_failing_for_a_second() {
        let mut p = Preflight::new(PreflightConfig::default(), MS);
        run(&mut p, 0, 1000, |_| healthy([0.0; 3]));
        assert_eq!(p.loop_failing(MS * 999), None);
        // 100 missed in the window: at the limit, not above it.
        run(&mut p, 1000, 1100, |_| TickHealth {
            missed: 1,
            ..healthy([0.0; 3])
        });
        assert_eq!(p.loop_failing(MS * 1099), None);
        p.on_tick(
            MS * 1100,
            &TickHealth {
                missed: 1,
                ..healthy([0.0; 3])
            },
        );
        assert_eq!(p.loop_failing(MS * 1100), Some(101));
        // Healthy again: failing until the misses are a second old.
        run(&mut p, 1101, 2000, |_| healthy([0.0; 3]));
        assert_eq!(p.loop_failing(MS * 1999), Some(101));
        run(&mut p, 2000, 2200, |_| healthy([0.0; 3]));
        assert_eq!(p.loop_failing(MS * 2199), None);
        // 0 turns it off.
        let off = PreflightConfig {
            flight_max_missed_ticks: 0,
            ..PreflightConfig::default()
        };
        let mut p = Preflight::new(off, MS);
        p.on_tick(
            MS,
            &TickHealth {
                missed: 1000,
                ..healthy([0.0; 3])
            },
        );
        assert_eq!(p.loop_failing(MS), None);
        assert!(
            PreflightConfig {
                flight_max_missed_ticks: 1001,
                ..PreflightConfig::default()
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn each_refusal_is_named_and_clears_after_a_second() {
        let mut p = Preflight::new(PreflightConfig::default(), MS);
        assert_eq!(p.check(Duration::ZERO), Err(PreflightRefusal::NoLink));
        run(&mut p, 0, 1000, |_| healthy([0.01, -0.02, 0.0]));
        assert_eq!(p.check(MS * 999), Ok(()));

        // A wobble at 1.5 s: refused until it is a second old.
        run(&mut p, 1000, 1500, |t| {
            healthy([if t == 1200 { 0.3 } else { 0.0 }, 0.0, 0.0])
        });
        assert!(matches!(
            p.check(MS * 1499),
            Err(PreflightRefusal::GyroNotStill { rate, .. }) if (rate - 0.3).abs() < 1e-12
        ));
        run(&mut p, 1500, 2400, |_| healthy([0.0; 3]));
        assert_eq!(p.check(MS * 2399), Ok(()));

        // Missed ticks: 11 in a second refuse, 10 do not.
        run(&mut p, 2400, 2411, |_| TickHealth {
            missed: 1,
            ..healthy([0.0; 3])
        });
        let e = p.check(MS * 2410).expect_err("11 missed");
        assert_eq!(
            e,
            PreflightRefusal::LoopMissedTicks {
                missed: 11,
                limit: 10
            }
        );
        assert!(e.to_string().contains("max_missed_ticks"), "{e}");
        run(&mut p, 2411, 3500, |_| healthy([0.0; 3]));
        assert_eq!(p.check(MS * 3499), Ok(()));

        // Overruns: one stretched tick (a scheduling stall) does not refuse, 11 in a second do.
        run(&mut p, 3500, 3501, |_| TickHealth {
            compute: MS * 2,
            ..healthy([0.0; 3])
        });
        assert_eq!(p.check(MS * 3500), Ok(()));
        run(&mut p, 3501, 3511, |t| TickHealth {
            compute: MS + Duration::from_micros(t - 3400),
            ..healthy([0.0; 3])
        });
        let e = p.check(MS * 3510).expect_err("11 overruns");
        assert_eq!(
            e,
            PreflightRefusal::LoopOverrun {
                overruns: 11,
                limit: 10,
                compute: MS * 2,
                period: MS,
            }
        );
        assert!(e.to_string().contains("11 ticks"), "{e}");
        run(&mut p, 3501, 4600, |_| healthy([0.0; 3]));
        run(&mut p, 4600, 4601, |_| TickHealth {
            motor_faults: 4,
            ..healthy([0.0; 3])
        });
        assert_eq!(
            p.check(MS * 4600),
            Err(PreflightRefusal::PwmWritesFailing { failed: 4 })
        );
        // No IMU for a second.
        run(&mut p, 4601, 5700, |_| TickHealth {
            gyro: None,
            ..healthy([0.0; 3])
        });
        assert_eq!(p.check(MS * 5699), Err(PreflightRefusal::NoImu));
        // Calibration not finished.
        run(&mut p, 5699, 5700, |_| TickHealth {
            gyro_calibrated: false,
            ..healthy([0.0; 3])
        });
        let e = p.check(MS * 5699).expect_err("not calibrated");
        assert_eq!(e, PreflightRefusal::GyroNotCalibrated);
        assert!(e.to_string().contains("gyro_cal_s"), "{e}");
        // NaN is not still.
        run(&mut p, 5700, 5701, |_| healthy([f64::NAN, 0.0, 0.0]));
        assert!(matches!(
            p.check(MS * 5700),
            Err(PreflightRefusal::GyroNotStill { .. })
        ));
        // Disabled: nothing refused.
        let off = Preflight::new(
            PreflightConfig {
                enabled: false,
                ..PreflightConfig::default()
            },
            MS,
        );
        assert_eq!(off.check(Duration::ZERO), Ok(()));
    }

    #[test]
    fn a_configured_battery_must_read_and_be_above_the_minimum() {
        // 3S at 3.7 V/cell: 11.1 V.
        let mut p = Preflight::new(PreflightConfig::default(), MS).with_battery_min(11.1);
        run(&mut p, 0, 1000, |_| healthy([0.0; 3]));
        assert_eq!(p.check(MS * 999), Err(PreflightRefusal::NoBatteryReading));
        run(&mut p, 1000, 1001, |_| TickHealth {
            battery_v: Some(10.9),
            ..healthy([0.0; 3])
        });
        let e = p.check(MS * 1000).expect_err("low");
        assert_eq!(
            e,
            PreflightRefusal::BatteryLow {
                volts: 10.9,
                min: 11.1
            }
        );
        assert!(e.to_string().contains("arm_min_cell_v"), "{e}");
        run(&mut p, 1001, 1002, |_| TickHealth {
            battery_v: Some(11.1),
            ..healthy([0.0; 3])
        });
        assert_eq!(p.check(MS * 1001), Ok(()));
        // Without a battery input the check does not apply.
        let mut q = Preflight::new(PreflightConfig::default(), MS);
        run(&mut q, 0, 1000, |_| healthy([0.0; 3]));
        assert_eq!(q.check(MS * 999), Ok(()));
    }
}
