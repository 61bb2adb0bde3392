//! Named realism profiles, so that everyone measures the same thing.
//!
//! `docs/simulator.md` shows them as [`markdown_table`] renders them; a test fails when the two
//! differ and prints the table to paste.

use std::fmt;
use std::str::FromStr;

/// Motion-capture (pose) sensor model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MocapProfile {
    /// Sample rate [Hz].
    pub rate_hz: f64,
    /// Standard deviation of the position noise, per axis [m].
    pub pos_noise_m: f64,
    /// Standard deviation of the yaw noise [rad].
    pub psi_noise_rad: f64,
    /// Capture-to-delivery latency [s].
    pub latency_s: f64,
}

/// IMU model: raw gyro and accelerometer with white noise, as the onboard estimator reads them.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ImuProfile {
    /// Standard deviation of each gyro axis, per 1 kHz sample [rad/s].
    pub gyro_noise_rad_s: f64,
    /// Standard deviation of each accelerometer axis, per 1 kHz sample [m/s²].
    pub accel_noise_m_s2: f64,
}

/// Gilbert–Elliott two-state loss model: bursts of loss while "bad". Stepped once per frame by the
/// lockstep link channel and once per write chunk (in practice one frame) by the real-time link emulator.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LossProfile {
    /// P(good → bad) per frame [0..1].
    pub p_good_to_bad: f64,
    /// P(bad → good) per frame [0..1].
    pub p_bad_to_good: f64,
    /// Loss probability while good [0..1].
    pub loss_good: f64,
    /// Loss probability while bad [0..1].
    pub loss_bad: f64,
}

impl LossProfile {
    /// No loss at all.
    pub const NONE: Self = Self {
        p_good_to_bad: 0.0,
        p_bad_to_good: 1.0,
        loss_good: 0.0,
        loss_bad: 0.0,
    };

    /// Independent losses with probability `p`.
    pub const fn bernoulli(p: f64) -> Self {
        Self {
            p_good_to_bad: 0.0,
            p_bad_to_good: 1.0,
            loss_good: p,
            loss_bad: p,
        }
    }

    /// Long-run fraction of frames lost.
    pub fn mean_loss(&self) -> f64 {
        let denom = self.p_good_to_bad + self.p_bad_to_good;
        if denom == 0.0 {
            return self.loss_good;
        }
        let pi_bad = self.p_good_to_bad / denom;
        (1.0 - pi_bad) * self.loss_good + pi_bad * self.loss_bad
    }
}

/// Ground → vehicle setpoint link.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LinkProfile {
    /// Propagation and radio latency from encode to decode [s], on top of the time the
    /// frame takes on the wire at `baud`.
    pub latency_s: f64,
    /// Serial rate of the radio link [bit/s], 8N1 (10 bits per byte); `None` means
    /// infinitely fast.
    pub baud: Option<u32>,
    /// Frame loss model.
    pub loss: LossProfile,
    /// Probability that any one bit of a delivered frame is flipped.
    pub bit_error_rate: f64,
    /// Bytes the radio holds in flight before it drops new ones [bytes].
    pub buffer_bytes: usize,
}

/// Radio buffer of every named profile: an XBee holds a few hundred bytes; this is more than a
/// second of frames at 57 600 baud, so only a link whose traffic exceeds its line rate overflows.
pub const RADIO_BUFFER_BYTES: usize = 4096;

/// A complete realism profile.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Profile {
    /// Name as given on the command line.
    pub name: &'static str,
    /// Pose sensor.
    pub mocap: MocapProfile,
    /// IMU; `None` means exact rates and specific force, and the vehicle flies the `ideal`
    /// estimator (the exact attitude), as the paper's simulation does. With a model the vehicle
    /// flies the complementary estimator on the raw samples, as on hardware.
    pub imu: Option<ImuProfile>,
    /// Motor time constant τm [s]; 0 means thrust follows the duty instantly.
    pub motor_lag_s: f64,
    /// Setpoint link.
    pub link: LinkProfile,
}

impl Profile {
    /// Exact state, no delay, no noise, no motor lag, no frame loss.
    pub const IDEAL: Self = Self {
        name: "ideal",
        mocap: MocapProfile {
            rate_hz: 100.0,
            pos_noise_m: 0.0,
            psi_noise_rad: 0.0,
            latency_s: 0.0,
        },
        imu: None,
        motor_lag_s: 0.0,
        link: LinkProfile {
            latency_s: 0.0,
            baud: None,
            loss: LossProfile::NONE,
            bit_error_rate: 0.0,
            buffer_bytes: RADIO_BUFFER_BYTES,
        },
    };

    /// An OptiTrack-class lab: 100 Hz mocap with 0.5 mm / 0.1° noise and 10 ms latency,
    /// 0.01 rad/s gyro and 0.05 m/s² accelerometer noise, 20 ms motor lag, 57 600 baud + 5 ms link latency, 1 %
    /// frame loss.
    pub const LAB: Self = Self {
        name: "lab",
        mocap: MocapProfile {
            rate_hz: 100.0,
            pos_noise_m: 0.5e-3,
            psi_noise_rad: 0.1 * std::f64::consts::PI / 180.0,
            latency_s: 0.010,
        },
        imu: Some(ImuProfile {
            gyro_noise_rad_s: 0.01,
            accel_noise_m_s2: 0.05,
        }),
        motor_lag_s: 0.020,
        link: LinkProfile {
            latency_s: 0.005,
            baud: Some(57_600),
            loss: LossProfile::bernoulli(0.01),
            bit_error_rate: 0.0,
            buffer_bytes: RADIO_BUFFER_BYTES,
        },
    };

    /// A bad day: 1 mm / 0.3° mocap noise and 20 ms latency, 0.03 rad/s gyro and 0.15 m/s²
    /// accelerometer noise, 30 ms motor lag, 9600 baud + 5 ms link latency, 10 % bursty loss
    /// (Gilbert–Elliott: mean burst 4 frames), bit error rate 1e-4.
    pub const HARSH: Self = Self {
        name: "harsh",
        mocap: MocapProfile {
            rate_hz: 100.0,
            pos_noise_m: 1.0e-3,
            psi_noise_rad: 0.3 * std::f64::consts::PI / 180.0,
            latency_s: 0.020,
        },
        imu: Some(ImuProfile {
            gyro_noise_rad_s: 0.03,
            accel_noise_m_s2: 0.15,
        }),
        motor_lag_s: 0.030,
        link: LinkProfile {
            latency_s: 0.005,
            baud: Some(9_600),
            // π_bad = 0.0278/(0.0278+0.25) = 0.1; loss only while bad ⇒ 10 % mean loss,
            // bursts of mean length 1/0.25 = 4 frames.
            loss: LossProfile {
                p_good_to_bad: 0.25 / 9.0,
                p_bad_to_good: 0.25,
                loss_good: 0.0,
                loss_bad: 1.0,
            },
            bit_error_rate: 1e-4,
            buffer_bytes: RADIO_BUFFER_BYTES,
        },
    };

    /// All named profiles.
    pub const ALL: [Self; 3] = [Self::IDEAL, Self::LAB, Self::HARSH];
}

/// A profile name that is not one of [`Profile::ALL`].
#[derive(Debug, Clone, PartialEq)]
pub struct UnknownProfile(pub String);

impl fmt::Display for UnknownProfile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<&str> = Profile::ALL.iter().map(|p| p.name).collect();
        write!(
            f,
            "unknown profile {:?} (expected one of: {})",
            self.0,
            names.join(", ")
        )
    }
}

impl std::error::Error for UnknownProfile {}

impl FromStr for Profile {
    type Err = UnknownProfile;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Profile::ALL
            .into_iter()
            .find(|p| p.name == s)
            .ok_or_else(|| UnknownProfile(s.to_owned()))
    }
}

/// The profiles as the Markdown table in `docs/simulator.md`.
pub fn markdown_table() -> String {
    fn loss(l: &LossProfile) -> String {
        if l.mean_loss() == 0.0 {
            "0".into()
        } else if l.p_good_to_bad == 0.0 {
            format!("{} % independent", 100.0 * l.loss_good)
        } else {
            format!(
                "{:.0} % bursty: Gilbert–Elliott P(g→b) = {:.4}, P(b→g) = {}, loss {} good / {} bad (mean burst {} frames)",
                100.0 * l.mean_loss(),
                l.p_good_to_bad,
                l.p_bad_to_good,
                l.loss_good,
                l.loss_bad,
                1.0 / l.p_bad_to_good
            )
        }
    }
    type Cell = fn(&Profile) -> String;
    let rows: [(&str, Cell); 13] = [
        ("mocap rate", |p| format!("{} Hz", p.mocap.rate_hz)),
        ("mocap position noise (σ, per axis)", |p| {
            format!("{} mm", p.mocap.pos_noise_m * 1e3)
        }),
        ("mocap ψ noise (σ)", |p| {
            format!("{:.2}°", p.mocap.psi_noise_rad.to_degrees())
        }),
        ("mocap latency", |p| {
            format!("{} ms", p.mocap.latency_s * 1e3)
        }),
        ("onboard estimator", |p| match p.imu {
            None => "ideal (exact attitude)".into(),
            Some(_) => "complementary on raw gyro + accelerometer".into(),
        }),
        ("gyro noise (σ, per axis, per 1 kHz sample)", |p| {
            match p.imu {
                None => "0".into(),
                Some(i) => format!("{} rad/s", i.gyro_noise_rad_s),
            }
        }),
        ("accelerometer noise (σ, per axis)", |p| match p.imu {
            None => "0".into(),
            Some(i) => format!("{} m/s²", i.accel_noise_m_s2),
        }),
        ("motor time constant τm", |p| {
            format!("{} ms", p.motor_lag_s * 1e3)
        }),
        ("link baud (8N1)", |p| match p.link.baud {
            None => "∞".into(),
            Some(b) => b.to_string(),
        }),
        ("link latency on top of wire time", |p| {
            format!("{} ms", p.link.latency_s * 1e3)
        }),
        ("frame loss", |p| loss(&p.link.loss)),
        ("bit error rate", |p| match p.link.bit_error_rate {
            0.0 => "0".into(),
            b => format!("{b:e} per bit"),
        }),
        ("radio buffer", |p| format!("{} bytes", p.link.buffer_bytes)),
    ];
    let mut out = String::from("| |");
    for p in Profile::ALL {
        out += &format!(" `{}` |", p.name);
    }
    out += "\n| --- |";
    out += &" --- |".repeat(Profile::ALL.len());
    out += "\n";
    for (name, cell) in rows {
        out += &format!("| {name} |");
        for p in &Profile::ALL {
            out += &format!(" {} |", cell(p));
        }
        out += "\n";
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_docs_show_the_profiles_as_they_are() {
        let doc =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/simulator.md"))
                .expect("docs/simulator.md");
        let table = markdown_table();
        assert!(
            doc.contains(&table),
            "docs/simulator.md does not show the profiles as profile.rs defines them; paste:\n{table}"
        );
    }

    #[test]
    fn names_parse_and_unknown_is_an_error_naming_the_choices() {
        for p in Profile::ALL {
            assert_eq!(p.name.parse::<Profile>(), Ok(p));
        }
        let err = "windy".parse::<Profile>().unwrap_err().to_string();
        assert!(
            err.contains("windy") && err.contains("ideal, lab, harsh"),
            "{err}"
        );
    }

    #[test]
    fn loss_rates_are_as_documented() {
        assert_eq!(Profile::IDEAL.link.loss.mean_loss(), 0.0);
        assert!((Profile::LAB.link.loss.mean_loss() - 0.01).abs() < 1e-12);
        assert!((Profile::HARSH.link.loss.mean_loss() - 0.10).abs() < 1e-12);
    }
}
