//! Named realism profiles, so that everyone measures the same thing.
//!
//! `docs/simulator.md` shows them as [`markdown_table`] renders them; a test fails when the two
//! differ and prints the table to paste.

use std::fmt;
use std::str::FromStr;
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

/// Motion-capture (pose) sensor model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MocapProfile {
    /// Sample rate [Hz].
    pub rate_hz: f64,
    /// Standard deviation of the position noise, per axis [m].
    pub pos_noise_m: f64,
    /// Standard deviation of the yaw noise [rad].
    pub psi_noise_rad: f64,
    /// Capture-to-delivery latency [s].
    pub latency_s: f64,
    /// Probability that a capture is lost (never delivered) [0..1]; 0 in every named profile.
    #[serde(default)]
    pub dropout_prob: f64,
}

/// IMU model: raw gyro and accelerometer with white noise and a constant bias, as the onboard
/// estimator reads them. Every field defaults to 0 in a file or a `--set`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuProfile {
    /// Standard deviation of each gyro axis, per 1 kHz sample [rad/s].
    pub gyro_noise_rad_s: f64,
    /// Standard deviation of each accelerometer axis, per 1 kHz sample [m/s²].
    pub accel_noise_m_s2: f64,
    /// Constant gyro bias per body axis (p, q, r) [rad/s]; 0 in every named profile.
    pub gyro_bias_rad_s: [f64; 3],
    /// Constant accelerometer bias per body axis (x, y, z) [m/s²]; 0 in every named profile.
    pub accel_bias_m_s2: [f64; 3],
    /// Gyro bias random walk (in-run drift) per axis [rad/s/√s]: the bias takes an independent
    /// Gaussian step of σ = this·√dt every sample, starting from `gyro_bias_rad_s`. 0 in every
    /// named profile; a consumer MEMS gyro is ~1e-4.
    pub gyro_bias_walk_rad_s_sqrt_s: f64,
    /// Gyro scale-factor error per axis (p, q, r) [1]: the reading is (1 + e)·ω (0.01: +1 %).
    /// 0 in every named profile.
    pub gyro_scale_error: [f64; 3],
    /// Accelerometer scale-factor error per axis (x, y, z) [1]: the reading is (1 + e)·f.
    /// 0 in every named profile.
    pub accel_scale_error: [f64; 3],
    /// Vibration on the gyro at hover [rad/s]: σ of extra white noise per axis, scaled by the
    /// rotors' load (total thrust / weight, i.e. rotor speed²; 0 with the motors off). 0 in
    /// every named profile.
    pub vibration_gyro_rad_s: f64,
    /// Vibration on the accelerometer at hover [m/s²]: as `vibration_gyro_rad_s`. 0 in every
    /// named profile; a soft-mounted flight controller sees ~0.5–2, a hard-mounted one more.
    pub vibration_accel_m_s2: f64,
}

impl ImuProfile {
    /// No noise, bias, drift, scale error or vibration (every field 0).
    pub const EXACT: Self = Self {
        gyro_noise_rad_s: 0.0,
        accel_noise_m_s2: 0.0,
        gyro_bias_rad_s: [0.0; 3],
        accel_bias_m_s2: [0.0; 3],
        gyro_bias_walk_rad_s_sqrt_s: 0.0,
        gyro_scale_error: [0.0; 3],
        accel_scale_error: [0.0; 3],
        vibration_gyro_rad_s: 0.0,
        vibration_accel_m_s2: 0.0,
    };

    /// A consumer MEMS IMU on a quadrotor, after a start-up calibration: the `lab` noise plus a
    /// residual gyro bias of (3, −2, 1) mrad/s (0.2 °/s), a bias walk of 1e-4 rad/s/√s, ±1 % gyro
    /// and ±2 % accelerometer scale errors, and vibration of 0.02 rad/s / 0.5 m/s² σ at hover.
    /// Not a named profile (their figures stay as pinned); the estimator comparison flies it
    /// (docs/estimator.md), and `--set` reaches every field.
    pub const REALISTIC: Self = Self {
        gyro_noise_rad_s: 0.01,
        accel_noise_m_s2: 0.05,
        gyro_bias_rad_s: [0.003, -0.002, 0.001],
        accel_bias_m_s2: [0.05, -0.03, 0.08],
        gyro_bias_walk_rad_s_sqrt_s: 1.0e-4,
        gyro_scale_error: [0.01, -0.01, 0.005],
        accel_scale_error: [0.02, -0.01, 0.02],
        vibration_gyro_rad_s: 0.02,
        vibration_accel_m_s2: 0.5,
    };
}

/// Gilbert–Elliott two-state loss model: bursts of loss while "bad". Stepped once per frame by the
/// lockstep link channel and once per write chunk (in practice one frame) by the real-time link emulator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkProfile {
    /// Propagation and radio latency from encode to decode [s], on top of the time the
    /// frame takes on the wire at `baud`.
    pub latency_s: f64,
    /// Serial rate of the radio link [bit/s], 8N1 (10 bits per byte); `None` means
    /// infinitely fast (a file leaves the key out; `--set link.baud=none`).
    #[serde(default)]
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

/// The rotors as the plant has them, beyond the vehicle file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotorsProfile {
    /// Thrust of rotors 1..4 relative to what the PWM map promises [1] (1 = nominal, 0.8 = a
    /// rotor that lost 20 %); the onboard software does not know.
    pub thrust_scale: [f64; 4],
}

impl MotorsProfile {
    /// Every rotor as the vehicle file says.
    pub const NOMINAL: Self = Self {
        thrust_scale: [1.0; 4],
    };
}

impl Default for MotorsProfile {
    fn default() -> Self {
        Self::NOMINAL
    }
}

/// The plant as it differs from the vehicle the software believes in, and the air it flies in.
///
/// The scales multiply the plant's vehicle (`--plant FILE`, else `--vehicle`, else the paper's);
/// the onboard node and the ground keep the nominal vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantProfile {
    /// Plant mass / model mass [1].
    pub mass_scale: f64,
    /// Plant inertia / model inertia, all three axes [1].
    pub inertia_scale: f64,
    /// Plant thrust constant (PWM map `max_thrust_n`) / model's, all rotors [1].
    pub thrust_scale: f64,
    /// Plant arm length / model's [1] (the torque each rotor's thrust makes).
    pub arm_scale: f64,
    /// Linear drag per world axis (N, E, D) [N·s/m]: force −c·(v − wind), inside the integrator.
    pub drag_n_s_m: [f64; 3],
    /// Constant wind (N, E, D) [m/s], added to the scenario's `wind` signals if it has them.
    pub wind_m_s: [f64; 3],
}

impl PlantProfile {
    /// The plant is the model; no drag, no wind.
    pub const NOMINAL: Self = Self {
        mass_scale: 1.0,
        inertia_scale: 1.0,
        thrust_scale: 1.0,
        arm_scale: 1.0,
        drag_n_s_m: [0.0; 3],
        wind_m_s: [0.0; 3],
    };

    /// The plant's vehicle: `nominal` with the scales applied (bit-identical at scale 1).
    pub fn plant_of(
        &self,
        nominal: &onboard::vehicle::VehicleParams,
    ) -> onboard::vehicle::VehicleParams {
        let mut v = nominal.clone();
        v.mass_kg *= self.mass_scale;
        v.inertia_kgm2 = v.inertia_kgm2.map(|j| j * self.inertia_scale);
        v.pwm.max_thrust_n *= self.thrust_scale;
        v.arm_length_m *= self.arm_scale;
        v
    }

    /// True when drag or wind act on the plant.
    pub fn has_air(&self) -> bool {
        self.drag_n_s_m.iter().any(|c| *c != 0.0)
    }
}

impl Default for PlantProfile {
    fn default() -> Self {
        Self::NOMINAL
    }
}

/// A complete realism profile: everything the simulator varies, as data.
///
/// [`Profile::IDEAL`], [`Profile::LAB`] and [`Profile::HARSH`] are the named ones; a TOML file
/// with the same keys (see [`Profile::to_toml`]) and `--set KEY=VALUE` overrides make any other
/// (`crate::knobs`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// Name as given on the command line or in the file (file stem if the file has none);
    /// interned, see [`intern_name`].
    #[serde(default, deserialize_with = "deserialize_name")]
    pub name: &'static str,
    /// Pose sensor.
    pub mocap: MocapProfile,
    /// IMU; `None` means exact rates and specific force, and the vehicle flies the `ideal`
    /// estimator (the exact attitude), as the paper's simulation does. With a model the vehicle
    /// flies the complementary estimator on the raw samples, as on hardware.
    #[serde(default)]
    pub imu: Option<ImuProfile>,
    /// Motor time constant τm [s]; 0 means thrust follows the duty instantly.
    pub motor_lag_s: f64,
    /// Setpoint link.
    pub link: LinkProfile,
    /// Per-rotor thrust loss.
    #[serde(default)]
    pub motors: MotorsProfile,
    /// Plant against model, drag and wind.
    #[serde(default)]
    pub plant: PlantProfile,
}

/// Profile names live as long as the program: each distinct name read from a file is leaked once
/// (a few bytes), so [`Profile`] stays `Copy` and the named profiles stay `const`.
pub fn intern_name(name: &str) -> &'static str {
    static NAMES: Mutex<Vec<&'static str>> = Mutex::new(Vec::new());
    if let Some(p) = Profile::ALL.iter().find(|p| p.name == name) {
        return p.name;
    }
    let mut names = NAMES.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(n) = names.iter().find(|n| **n == name) {
        return n;
    }
    let leaked: &'static str = Box::leak(name.to_owned().into_boxed_str());
    names.push(leaked);
    leaked
}

fn deserialize_name<'de, D: serde::Deserializer<'de>>(d: D) -> Result<&'static str, D::Error> {
    let s = String::deserialize(d)?;
    Ok(intern_name(&s))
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
            dropout_prob: 0.0,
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
        motors: MotorsProfile::NOMINAL,
        plant: PlantProfile::NOMINAL,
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
            dropout_prob: 0.0,
        },
        imu: Some(ImuProfile {
            gyro_noise_rad_s: 0.01,
            accel_noise_m_s2: 0.05,
            gyro_bias_rad_s: [0.0; 3],
            accel_bias_m_s2: [0.0; 3],
            ..ImuProfile::EXACT
        }),
        motor_lag_s: 0.020,
        link: LinkProfile {
            latency_s: 0.005,
            baud: Some(57_600),
            loss: LossProfile::bernoulli(0.01),
            bit_error_rate: 0.0,
            buffer_bytes: RADIO_BUFFER_BYTES,
        },
        motors: MotorsProfile::NOMINAL,
        plant: PlantProfile::NOMINAL,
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
            dropout_prob: 0.0,
        },
        imu: Some(ImuProfile {
            gyro_noise_rad_s: 0.03,
            accel_noise_m_s2: 0.15,
            gyro_bias_rad_s: [0.0; 3],
            accel_bias_m_s2: [0.0; 3],
            ..ImuProfile::EXACT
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
        motors: MotorsProfile::NOMINAL,
        plant: PlantProfile::NOMINAL,
    };

    /// All named profiles.
    pub const ALL: [Self; 3] = [Self::IDEAL, Self::LAB, Self::HARSH];

    /// The profile as a TOML file that [`Profile::from_toml_str`] reads back exactly (floats are
    /// written in their shortest round-tripping form).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a profile is plain data")
    }

    /// Reads a profile file: every key of [`Profile::to_toml`] (`imu` and `link.baud` may be left
    /// out: no IMU model, an unpaced link; `motors`, `plant`, `mocap.dropout_prob` and the IMU
    /// biases default to nominal), unknown keys rejected; `name` defaults to `default_name`.
    pub fn from_toml_str(text: &str, default_name: &str) -> Result<Self, String> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| e.to_string())?;
        let mut p: Profile = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| e.message().trim().to_owned())?;
        if p.name.is_empty() {
            p.name = intern_name(default_name);
        }
        p.validate()?;
        Ok(p)
    }

    /// Checks every number against its range; the error names the key (`mocap.latency_s = -0.01
    /// must be ≥ 0`).
    pub fn validate(&self) -> Result<(), String> {
        fn check(key: &str, v: f64, ok: bool, what: &str) -> Result<(), String> {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(format!("{key} = {v} must be {what}"))
            }
        }
        let nonneg = |key: &str, v: f64| check(key, v, v >= 0.0, "≥ 0 and finite");
        let positive = |key: &str, v: f64| check(key, v, v > 0.0, "> 0 and finite");
        let prob = |key: &str, v: f64| check(key, v, (0.0..=1.0).contains(&v), "in [0, 1]");
        let finite = |key: &str, v: f64| check(key, v, true, "finite");
        let m = &self.mocap;
        positive("mocap.rate_hz", m.rate_hz)?;
        nonneg("mocap.pos_noise_m", m.pos_noise_m)?;
        nonneg("mocap.psi_noise_rad", m.psi_noise_rad)?;
        nonneg("mocap.latency_s", m.latency_s)?;
        check(
            "mocap.dropout_prob",
            m.dropout_prob,
            (0.0..1.0).contains(&m.dropout_prob),
            "in [0, 1)",
        )?;
        if let Some(i) = &self.imu {
            nonneg("imu.gyro_noise_rad_s", i.gyro_noise_rad_s)?;
            nonneg("imu.accel_noise_m_s2", i.accel_noise_m_s2)?;
            for (k, b) in i.gyro_bias_rad_s.iter().enumerate() {
                finite(&format!("imu.gyro_bias_rad_s[{k}]"), *b)?;
            }
            for (k, b) in i.accel_bias_m_s2.iter().enumerate() {
                finite(&format!("imu.accel_bias_m_s2[{k}]"), *b)?;
            }
            nonneg(
                "imu.gyro_bias_walk_rad_s_sqrt_s",
                i.gyro_bias_walk_rad_s_sqrt_s,
            )?;
            for (key, scale) in [
                ("imu.gyro_scale_error", i.gyro_scale_error),
                ("imu.accel_scale_error", i.accel_scale_error),
            ] {
                for (k, e) in scale.iter().enumerate() {
                    check(&format!("{key}[{k}]"), *e, e.abs() < 0.5, "in (−0.5, 0.5)")?;
                }
            }
            nonneg("imu.vibration_gyro_rad_s", i.vibration_gyro_rad_s)?;
            nonneg("imu.vibration_accel_m_s2", i.vibration_accel_m_s2)?;
        }
        nonneg("motor_lag_s", self.motor_lag_s)?;
        let l = &self.link;
        nonneg("link.latency_s", l.latency_s)?;
        if l.baud == Some(0) {
            return Err(
                "link.baud = 0 must be > 0 (leave it out, or `none`, for an unpaced link)".into(),
            );
        }
        prob("link.loss.p_good_to_bad", l.loss.p_good_to_bad)?;
        prob("link.loss.p_bad_to_good", l.loss.p_bad_to_good)?;
        prob("link.loss.loss_good", l.loss.loss_good)?;
        prob("link.loss.loss_bad", l.loss.loss_bad)?;
        if l.loss.p_good_to_bad > 0.0 && l.loss.p_bad_to_good == 0.0 {
            return Err(
                "link.loss.p_bad_to_good = 0 with p_good_to_bad > 0 never leaves the bad state"
                    .into(),
            );
        }
        prob("link.bit_error_rate", l.bit_error_rate)?;
        if l.buffer_bytes == 0 {
            return Err("link.buffer_bytes = 0 must be > 0".into());
        }
        for (k, t) in self.motors.thrust_scale.iter().enumerate() {
            nonneg(&format!("motors.thrust_scale[{k}]"), *t)?;
        }
        let pl = &self.plant;
        positive("plant.mass_scale", pl.mass_scale)?;
        positive("plant.inertia_scale", pl.inertia_scale)?;
        positive("plant.thrust_scale", pl.thrust_scale)?;
        positive("plant.arm_scale", pl.arm_scale)?;
        for (k, c) in pl.drag_n_s_m.iter().enumerate() {
            nonneg(&format!("plant.drag_n_s_m[{k}]"), *c)?;
        }
        for (k, w) in pl.wind_m_s.iter().enumerate() {
            finite(&format!("plant.wind_m_s[{k}]"), *w)?;
        }
        Ok(())
    }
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
    let rows: [(&str, Cell); 16] = [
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
        ("mocap dropouts", |p| {
            format!("{} %", 100.0 * p.mocap.dropout_prob)
        }),
        ("IMU bias", |p| match p.imu {
            Some(i) if i.gyro_bias_rad_s != [0.0; 3] || i.accel_bias_m_s2 != [0.0; 3] => format!(
                "gyro {:?} rad/s, accelerometer {:?} m/s²",
                i.gyro_bias_rad_s, i.accel_bias_m_s2
            ),
            _ => "0".into(),
        }),
        ("plant against the model, drag, wind", |p| {
            if p.motors == MotorsProfile::NOMINAL && p.plant == PlantProfile::NOMINAL {
                "none (the plant is the model)".into()
            } else {
                format!("{:?}, {:?}", p.motors, p.plant)
            }
        }),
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
