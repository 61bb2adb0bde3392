//! Knobs: a realism profile by name or from a TOML file, then `--set KEY=VALUE` overrides of any
//! of its fields, checked for unknown keys, types and ranges.
//!
//! The keys are the profile's serde structure, dotted (`mocap.latency_s`, `link.loss.loss_bad`,
//! `plant.mass_scale`); [`KEYS`] lists every one with its unit, and `docs/simulator.md` shows them
//! as [`markdown_key_table`] renders them (a test compares). Three convenience keys set the
//! Gilbert–Elliott parameters from what one usually means: `link.loss.independent = p`,
//! `link.loss.mean = m`, `link.loss.burst_len = L` (see [`set_loss`]).
//!
//! The one entry point for every runner (and `sim-link sweep`): [`resolve`].

use std::path::Path;

use anyhow::{Context, anyhow, bail};
use onboard::vehicle::VehicleParams;
use toml::{Table, Value};

use crate::profile::{LossProfile, Profile, UnknownProfile};

/// Every key `--set` accepts (and a profile file holds), with its unit and meaning.
pub const KEYS: &[(&str, &str)] = &[
    ("name", "string: the name in the reports"),
    ("mocap.rate_hz", "[Hz] pose rate"),
    ("mocap.pos_noise_m", "[m] σ of the position noise, per axis"),
    ("mocap.psi_noise_rad", "[rad] σ of the yaw noise"),
    ("mocap.latency_s", "[s] capture to delivery"),
    (
        "mocap.dropout_prob",
        "[0..1) probability that a capture is lost",
    ),
    (
        "imu",
        "`none`: no IMU model, the exact attitude (the `ideal` estimator); setting any `imu.*` key gives the profile a model (the complementary estimator), its other fields 0",
    ),
    (
        "imu.gyro_noise_rad_s",
        "[rad/s] σ per gyro axis, per 1 kHz sample",
    ),
    (
        "imu.accel_noise_m_s2",
        "[m/s²] σ per accelerometer axis, per 1 kHz sample",
    ),
    (
        "imu.gyro_bias_rad_s",
        "[rad/s] constant gyro bias, array of 3 (p, q, r)",
    ),
    (
        "imu.accel_bias_m_s2",
        "[m/s²] constant accelerometer bias, array of 3 (body x, y, z)",
    ),
    (
        "imu.gyro_bias_walk_rad_s_sqrt_s",
        "[rad/s/√s] gyro bias random walk (in-run drift), per axis, from `imu.gyro_bias_rad_s`",
    ),
    (
        "imu.gyro_scale_error",
        "[1] gyro scale-factor error, array of 3 (p, q, r): reading (1 + e)·ω",
    ),
    (
        "imu.accel_scale_error",
        "[1] accelerometer scale-factor error, array of 3 (x, y, z): reading (1 + e)·f",
    ),
    (
        "imu.vibration_gyro_rad_s",
        "[rad/s] σ of vibration noise per gyro axis at hover, × total thrust / weight (0 motors off)",
    ),
    (
        "imu.vibration_accel_m_s2",
        "[m/s²] σ of vibration noise per accelerometer axis at hover, × total thrust / weight",
    ),
    (
        "motor_lag_s",
        "[s] first-order motor time constant τm of the plant (0: none)",
    ),
    (
        "motors.thrust_scale",
        "[1] thrust of rotors 1..4 against the PWM map, array of 4 (0.8: 20 % lost)",
    ),
    ("link.latency_s", "[s] on top of the wire time"),
    (
        "link.baud",
        "[bit/s] 8N1 line rate, both directions (`none`: unpaced)",
    ),
    (
        "link.loss.p_good_to_bad",
        "[0..1] Gilbert–Elliott P(good → bad) per frame",
    ),
    (
        "link.loss.p_bad_to_good",
        "[0..1] Gilbert–Elliott P(bad → good) per frame",
    ),
    ("link.loss.loss_good", "[0..1] loss probability while good"),
    ("link.loss.loss_bad", "[0..1] loss probability while bad"),
    (
        "link.loss.independent",
        "[0..1] convenience: independent loss with this probability (sets the four above)",
    ),
    (
        "link.loss.mean",
        "[0..1) convenience: mean loss, keeping the burst length if the loss is bursty, else independent",
    ),
    (
        "link.loss.burst_len",
        "[frames ≥ 1] convenience: mean burst length, keeping the mean loss (loss 0 good / 1 bad)",
    ),
    ("link.bit_error_rate", "[0..1] per delivered bit"),
    (
        "link.buffer_bytes",
        "[bytes] radio buffer; a byte that finds it full is dropped",
    ),
    (
        "plant.mass_scale",
        "[1] plant mass / the mass the software believes",
    ),
    (
        "plant.inertia_scale",
        "[1] plant inertia / model's, all axes",
    ),
    (
        "plant.thrust_scale",
        "[1] plant thrust constant / model's, all rotors",
    ),
    ("plant.arm_scale", "[1] plant arm length / model's"),
    (
        "plant.drag_n_s_m",
        "[N·s/m] linear drag per world axis (N, E, D), array of 3: force −c·(v − wind)",
    ),
    (
        "plant.wind_m_s",
        "[m/s] constant wind (N, E, D), array of 3, added to the scenario's `wind` signals",
    ),
];

/// The convenience keys, handled by [`set_loss`] rather than by the serde structure.
const LOSS_KEYS: [&str; 3] = [
    "link.loss.independent",
    "link.loss.mean",
    "link.loss.burst_len",
];

/// A named profile (`ideal`, `lab`, `harsh`) or a profile TOML file (a name that ends in `.toml`
/// or names an existing file), whose `name` defaults to the file stem.
pub fn load(name_or_path: &str) -> anyhow::Result<Profile> {
    if let Ok(p) = name_or_path.parse::<Profile>() {
        return Ok(p);
    }
    let path = Path::new(name_or_path);
    if !(name_or_path.ends_with(".toml") || path.is_file()) {
        bail!(
            "{} (or a profile TOML file)",
            UnknownProfile(name_or_path.to_owned())
        );
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read profile file {}", path.display()))?;
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or(name_or_path);
    Profile::from_toml_str(&text, stem).map_err(|e| anyhow!("profile file {}: {e}", path.display()))
}

/// The profile `name_or_path` (see [`load`]) with the `KEY=VALUE` overrides applied in order,
/// validated. Errors name the key (unknown key, wrong type, out of range).
pub fn resolve(name_or_path: &str, sets: &[String]) -> anyhow::Result<Profile> {
    let mut p = load(name_or_path)?;
    for set in sets {
        p = apply_set(&p, set)?;
    }
    Ok(p)
}

/// One `KEY=VALUE` override (VALUE in TOML syntax: `0.04`, `8`, `[1, 1, 0.8, 1]`, `"name"`; a
/// bare word is a string; `none` removes an optional key: `imu`, `link.baud`).
pub fn apply_set(profile: &Profile, set: &str) -> anyhow::Result<Profile> {
    let (key, raw) = set
        .split_once('=')
        .ok_or_else(|| anyhow!("--set {set:?}: expected KEY=VALUE"))?;
    let (key, raw) = (key.trim(), raw.trim());
    if LOSS_KEYS.contains(&key) {
        let v: f64 = raw
            .parse()
            .map_err(|_| anyhow!("--set {key}={raw}: expected a number"))?;
        let mut p = *profile;
        p.link.loss =
            set_loss(&p.link.loss, key, v).map_err(|e| anyhow!("--set {key}={raw}: {e}"))?;
        return Ok(p);
    }
    if !KEYS.iter().any(|(k, _)| *k == key) {
        let section = key.split('.').next().unwrap_or(key);
        let near: Vec<&str> = KEYS
            .iter()
            .map(|(k, _)| *k)
            .filter(|k| k.split('.').next() == Some(section))
            .collect();
        if near.is_empty() {
            bail!(
                "--set: unknown key `{key}` (the keys are listed in docs/simulator.md, \"Knobs\")"
            );
        }
        bail!(
            "--set: unknown key `{key}` (keys under `{section}`: {})",
            near.join(", ")
        );
    }
    let mut root = match Value::try_from(profile).context("serialising the profile")? {
        Value::Table(t) => t,
        _ => unreachable!("a profile serialises to a table"),
    };
    let path: Vec<&str> = key.split('.').collect();
    let (leaf, parents) = path.split_last().expect("split yields one part");
    let mut table: &mut Table = &mut root;
    for part in parents {
        let entry = table
            .entry(part.to_string())
            .or_insert_with(|| Value::Table(Table::new()));
        table = entry
            .as_table_mut()
            .ok_or_else(|| anyhow!("--set {key}: `{part}` is not a section"))?;
    }
    if raw == "none" {
        table.remove(*leaf);
    } else {
        table.insert(leaf.to_string(), parse_value(raw));
    }
    let name = profile.name;
    let mut p: Profile = Value::Table(root)
        .try_into()
        .map_err(|e: toml::de::Error| anyhow!("--set {key}={raw}: {}", e.message().trim()))?;
    if p.name.is_empty() {
        p.name = name;
    }
    p.validate()
        .map_err(|e| anyhow!("--set {key}={raw}: {e}"))?;
    Ok(p)
}

/// A `--set` value: TOML if it parses as one, else the bare word as a string.
fn parse_value(raw: &str) -> Value {
    format!("v = {raw}")
        .parse::<Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| Value::String(raw.to_owned()))
}

/// The loss model with one convenience key applied.
///
/// * `link.loss.independent = p`: Bernoulli loss, P = p per frame.
/// * `link.loss.burst_len = L` (≥ 1 frame): Gilbert–Elliott with loss 0 while good and 1 while bad,
///   P(b→g) = 1/L, keeping the current mean loss m: P(g→b) = m/(1 − m) · P(b→g).
/// * `link.loss.mean = m` (in [0, 1)): keeps the burst length of a bursty model (loss 0 good / 1
///   bad), else makes the loss independent.
pub fn set_loss(loss: &LossProfile, key: &str, v: f64) -> Result<LossProfile, String> {
    let bursty = |m: f64, len: f64| -> Result<LossProfile, String> {
        if !(0.0..1.0).contains(&m) {
            return Err(format!("mean loss {m} must be in [0, 1)"));
        }
        let p_bg = 1.0 / len;
        let p_gb = m / (1.0 - m) * p_bg;
        if p_gb > 1.0 {
            return Err(format!(
                "mean loss {m} with bursts of {len} frames needs P(g→b) = {p_gb} > 1"
            ));
        }
        Ok(LossProfile {
            p_good_to_bad: p_gb,
            p_bad_to_good: p_bg,
            loss_good: 0.0,
            loss_bad: 1.0,
        })
    };
    let burst_len = (loss.loss_good == 0.0 && loss.loss_bad == 1.0 && loss.p_bad_to_good > 0.0)
        .then(|| 1.0 / loss.p_bad_to_good);
    match key {
        "link.loss.independent" => {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{v} must be in [0, 1]"));
            }
            Ok(LossProfile::bernoulli(v))
        }
        "link.loss.burst_len" => {
            if !(v.is_finite() && v >= 1.0) {
                return Err(format!("{v} must be ≥ 1 frame"));
            }
            bursty(loss.mean_loss(), v)
        }
        "link.loss.mean" => match burst_len {
            Some(len) => bursty(v, len),
            None if (0.0..1.0).contains(&v) => Ok(LossProfile::bernoulli(v)),
            None => Err(format!("{v} must be in [0, 1)")),
        },
        _ => Err(format!("not a loss key: {key}")),
    }
}

/// A vehicle file (`onboard::vehicle::VehicleParams`) for the plant, the software or both, checked
/// against the profile: a `motor_time_constant_s` that differs from the profile's `motor_lag_s` is
/// an error (the profile decides the plant's motor lag; nothing is silently overridden).
pub fn load_vehicle_file(path: &Path, profile: &Profile) -> anyhow::Result<VehicleParams> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read vehicle file {}", path.display()))?;
    let v = VehicleParams::from_toml_str(&text).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let table: Table = text
        .parse()
        .map_err(|e| anyhow!("{}: {e}", path.display()))?;
    if table.contains_key("motor_time_constant_s") && v.motor_time_constant_s != profile.motor_lag_s
    {
        bail!(
            "{}: motor_time_constant_s = {} s differs from the {} profile's motor lag {} s; the \
             profile decides the simulated motor lag: remove the key or pass --set motor_lag_s={}",
            path.display(),
            v.motor_time_constant_s,
            profile.name,
            profile.motor_lag_s,
            v.motor_time_constant_s
        );
    }
    Ok(v)
}

/// [`KEYS`] as the Markdown table in `docs/simulator.md`.
pub fn markdown_key_table() -> String {
    let mut out = String::from("| key | unit and meaning |\n| --- | --- |\n");
    for (k, doc) in KEYS {
        out += &format!("| `{k}` | {doc} |\n");
    }
    out
}

/// Every leaf key of a profile's serde structure (arrays are leaves), for the completeness test.
pub fn serde_keys(profile: &Profile) -> Vec<String> {
    fn walk(prefix: &str, t: &Table, out: &mut Vec<String>) {
        for (k, v) in t {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                Value::Table(sub) => walk(&key, sub, out),
                _ => out.push(key),
            }
        }
    }
    let mut out = Vec::new();
    if let Ok(Value::Table(t)) = Value::try_from(profile) {
        walk("", &t, &mut out);
    }
    out
}

#[cfg(test)]
mod tests;
