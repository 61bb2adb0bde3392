//! Parameter table: protocol `ParamGet`/`ParamSet` ids → the air-side gains and failsafe
//! settings, with units and ranges. A set is applied only if the value is in range *and* the
//! whole gain set / failsafe config still validates; otherwise the reply carries `ok = false`
//! and the value in force. docs/failsafe.md ("Parameter table") lists the same table: [`markdown_rows`]
//! prints it, and a test fails when the docs and [`PARAMS`] differ.
//!
//! Ids: 0x01xx air gains (x = [θ, φ] pairs), 0x02xx failsafe. Unknown ids answer `ok = false`.

use crate::failsafe_config::{FAILSAFE_KEYS, FailsafeConfig, failsafe_key_index};
use crate::law::AirGains;

/// Everything a parameter can change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tunables {
    /// Air-side gains (onboard::law).
    pub gains: AirGains,
    /// Supervisor settings.
    pub failsafe: FailsafeConfig,
}

/// One parameter.
#[derive(Debug, Clone, Copy)]
pub struct ParamDef {
    /// Wire id.
    pub id: u16,
    /// Name as in the config file.
    pub name: &'static str,
    /// Unit, for docs and logs.
    pub unit: &'static str,
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
    target: Target,
}

/// Where a parameter lives.
#[derive(Debug, Clone, Copy)]
enum Target {
    /// An air gain, with its accessors.
    Gain {
        get: fn(&Tunables) -> f64,
        set: fn(&mut Tunables, f64),
    },
    /// `FAILSAFE_KEYS[i]`: its range and accessors are the config loader's.
    Failsafe(usize),
}

macro_rules! gain {
    ($id:expr, $name:literal, $unit:literal, $field:ident, $axis:expr, $max:expr) => {
        ParamDef {
            id: $id,
            name: $name,
            unit: $unit,
            min: 1e-6,
            max: $max,
            target: Target::Gain {
                get: |t| t.gains.$field[$axis],
                set: |t, v| t.gains.$field[$axis] = v,
            },
        }
    };
}

/// A `[failsafe]` key by field name: unit and range from [`FAILSAFE_KEYS`] (a name that is not
/// a key does not compile).
macro_rules! failsafe {
    ($id:expr, $field:ident) => {{
        const K: usize = failsafe_key_index(stringify!($field));
        ParamDef {
            id: $id,
            name: concat!("failsafe.", stringify!($field)),
            unit: FAILSAFE_KEYS[K].unit,
            min: FAILSAFE_KEYS[K].min,
            max: FAILSAFE_KEYS[K].max,
            target: Target::Failsafe(K),
        }
    }};
}

/// The table, sorted by id. Every `[failsafe]` key has an id (tested); new keys take the next
/// free id, so a ground's ids never change meaning.
pub const PARAMS: &[ParamDef] = &[
    gain!(0x0100, "gains.a51[theta]", "rad/s", a51, 0, 1e3),
    gain!(0x0101, "gains.a51[phi]", "rad/s", a51, 1, 1e3),
    gain!(0x0102, "gains.a52[theta]", "1/rad", a52, 0, 1e3),
    gain!(0x0103, "gains.a52[phi]", "1/rad", a52, 1, 1e3),
    gain!(0x0104, "gains.a61[theta]", "rad/s²", a61, 0, 1e4),
    gain!(0x0105, "gains.a61[phi]", "rad/s²", a61, 1, 1e4),
    gain!(0x0106, "gains.a62[theta]", "s/rad", a62, 0, 1e3),
    gain!(0x0107, "gains.a62[phi]", "s/rad", a62, 1, 1e3),
    gain!(0x0108, "gains.k3[theta]", "1/s", k3, 0, 1e4),
    gain!(0x0109, "gains.k3[phi]", "1/s", k3, 1, 1e4),
    failsafe!(0x0200, stale_after_s),
    failsafe!(0x0201, level_after_s),
    failsafe!(0x0202, descent_timeout_s),
    failsafe!(0x0203, descent_speed),
    failsafe!(0x0204, descent_gain),
    failsafe!(0x0205, descent_accel_limit),
    failsafe!(0x0206, touchdown_speed),
    failsafe!(0x0207, touchdown_accel),
    failsafe!(0x0208, touchdown_time_s),
    failsafe!(0x0209, touchdown_arm_delay_s),
    failsafe!(0x020A, arm_max_tilt),
    failsafe!(0x020B, imu_timeout_s),
    failsafe!(0x020C, descent_integral_gain),
    failsafe!(0x020D, touchdown_thrust_drop),
    failsafe!(0x020E, touchdown_ramp),
    failsafe!(0x020F, hold_decay_s),
    failsafe!(0x0210, hold_max_tilt),
    failsafe!(0x0211, level_damping),
    failsafe!(0x0212, level_damping_integral),
    failsafe!(0x0213, level_max_accel),
    failsafe!(0x0214, cut_tilt),
    failsafe!(0x0215, imu_lost_s),
    failsafe!(0x0216, imu_frozen_samples),
    failsafe!(0x0217, imu_gyro_jump),
    failsafe!(0x0218, setpoint_late_s),
    failsafe!(0x0219, preview_after_s),
    failsafe!(0x021A, preview_stale_after_s),
    failsafe!(0x021B, preview_level_after_s),
    failsafe!(0x021C, preview_align_max_age_s),
    failsafe!(0x021D, preview_correction_decay_s),
];

/// Looks up `id`.
pub fn find(id: u16) -> Option<&'static ParamDef> {
    PARAMS
        .binary_search_by_key(&id, |p| p.id)
        .ok()
        .map(|i| &PARAMS[i])
}

/// The docs' parameter table rows (`| id | name | unit | range |`), in [`PARAMS`] order, with the
/// axis written as the docs write it (`[θ]`, `[φ]`).
pub fn markdown_rows() -> Vec<String> {
    PARAMS
        .iter()
        .map(|p| {
            let name = p.name.replace("[theta]", "[θ]").replace("[phi]", "[φ]");
            format!(
                "| 0x{:04X} | {name} | {} | {} .. {} |",
                p.id,
                p.unit,
                fmt_bound(p.min),
                fmt_bound(p.max)
            )
        })
        .collect()
}

/// `1e-6`, `1e3`, `0.02`, `5`: how the docs write bounds.
fn fmt_bound(v: f64) -> String {
    let exp = v.abs().log10();
    if v != 0.0 && exp.fract() == 0.0 && exp.abs() >= 3.0 {
        format!("1e{exp}")
    } else {
        format!("{v}")
    }
}

/// Why a set was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamError {
    /// No such id.
    Unknown(u16),
    /// Outside the parameter's range, or makes the set inconsistent.
    Rejected(String),
}

/// Current value of `id` (`None` for an unknown id).
pub fn get(t: &Tunables, id: u16) -> Option<f64> {
    find(id).map(|p| match p.target {
        Target::Gain { get, .. } => get(t),
        Target::Failsafe(k) => FAILSAFE_KEYS[k].get(&t.failsafe),
    })
}

/// Sets `id` to `value` if valid; `t` is unchanged on error.
pub fn set(t: &mut Tunables, id: u16, value: f64) -> Result<(), ParamError> {
    let p = find(id).ok_or(ParamError::Unknown(id))?;
    let in_range = match p.target {
        Target::Gain { .. } => value.is_finite() && value >= p.min && value <= p.max,
        // The loader's test, so a count refuses a fraction too.
        Target::Failsafe(k) => FAILSAFE_KEYS[k].accepts(value),
    };
    if !in_range {
        return Err(ParamError::Rejected(format!(
            "{} = {value} outside {}..={} [{}]",
            p.name, p.min, p.max, p.unit
        )));
    }
    let mut next = *t;
    match p.target {
        Target::Gain { set, .. } => set(&mut next, value),
        Target::Failsafe(k) => FAILSAFE_KEYS[k].set(&mut next.failsafe, value),
    }
    next.gains.validate().map_err(ParamError::Rejected)?;
    next.failsafe.validate().map_err(ParamError::Rejected)?;
    *t = next;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tunables() -> Tunables {
        Tunables {
            gains: AirGains::paper(),
            failsafe: FailsafeConfig::default(),
        }
    }

    #[test]
    fn table_sorted_unique_and_every_entry_round_trips() {
        assert!(PARAMS.windows(2).all(|w| w[0].id < w[1].id));
        for p in PARAMS {
            let mut t = tunables();
            let before = get(&t, p.id).expect("known");
            // A value inside the range and distinct from the current one (a count: one more).
            let whole = matches!(p.target, Target::Failsafe(k) if FAILSAFE_KEYS[k].integer);
            let v = if whole {
                before + 1.0
            } else if before * 1.1 <= p.max {
                before * 1.1
            } else {
                (before + p.min) / 2.0
            };
            match set(&mut t, p.id, v) {
                Ok(()) => assert_eq!(get(&t, p.id), Some(v), "{}", p.name),
                // Only ordering constraints may refuse an in-range value (level_after ≥ stale_after).
                Err(e) => panic!("{}: {e:?}", p.name),
            }
        }
    }

    /// Every key the config file's `[failsafe]` can set (the table the loader checks, itself
    /// tested against the struct's fields) has a parameter id, with the loader's unit and range;
    /// each end is settable and just beyond it refused, as at start-up.
    #[test]
    fn every_failsafe_key_is_a_parameter_with_the_loaders_range() {
        for k in &FAILSAFE_KEYS {
            let name = format!("failsafe.{}", k.name);
            let p = PARAMS
                .iter()
                .find(|p| p.name == name)
                .unwrap_or_else(|| panic!("{name} has no parameter id"));
            assert_eq!((p.unit, p.min, p.max), (k.unit, k.min, k.max), "{name}");
            let t = tunables();
            assert_eq!(get(&t, p.id), Some(k.get(&t.failsafe)), "{name}");
            let step = if k.integer { 1.0 } else { 1e-6 };
            for bad in [k.min - step, k.max + step, f64::NAN] {
                let mut t = tunables();
                assert!(set(&mut t, p.id, bad).is_err(), "{name} = {bad}");
                assert_eq!(t, tunables());
                let mut c = t.failsafe;
                if !(k.integer && (bad < 0.0 || bad.is_nan())) {
                    k.set(&mut c, bad);
                    assert!(c.validate().is_err(), "the loader takes {name} = {bad}");
                }
            }
        }
        // Both ends, where the other keys' defaults allow them (the orderings apply too).
        let mut t = tunables();
        set(&mut t, 0x0214, 3.0).expect("cut_tilt at its maximum");
        set(&mut t, 0x0211, 0.0).expect("level_damping off");
        set(&mut t, 0x0216, 0.0).expect("frozen test off");
        assert_eq!(t.failsafe.imu_frozen_samples, 0);
        set(&mut t, 0x0216, 1000.0).expect("at its maximum");
        assert_eq!(t.failsafe.imu_frozen_samples, 1000);
        // A count takes no fraction, and 1 is no test (validate).
        assert!(set(&mut t, 0x0216, 10.5).is_err());
        assert!(set(&mut t, 0x0216, 1.0).is_err());
        assert_eq!(t.failsafe.imu_frozen_samples, 1000);
        // imu_lost_s below imu_timeout_s: refused as a whole.
        assert!(set(&mut t, 0x0215, 0.01).is_err());
        set(&mut t, 0x0215, 0.3).expect("valid");
        assert_eq!(t.failsafe.imu_lost_s, 0.3);
    }

    #[test]
    fn the_docs_table_is_the_code_table() {
        let doc = include_str!("../../docs/failsafe.md");
        let table: Vec<&str> = doc
            .split("## Parameter table")
            .nth(1)
            .expect("docs/failsafe.md has a \"## Parameter table\" section")
            .lines()
            .filter(|l| l.starts_with("| 0x"))
            .collect();
        let want = markdown_rows();
        assert_eq!(
            table,
            want,
            "docs/failsafe.md's parameter table differs from onboard::params::PARAMS; the rows should \
             read:\n{}",
            want.join("\n")
        );
    }

    /// Constants coupled across crates (here because this is the onboard file of shared settings).
    #[test]
    fn the_vehicle_tilt_limits_are_the_protocol_one() {
        assert_eq!(
            crate::setpoint_hold::TILT_LIMIT_RAD,
            protocol::TILT_LIMIT_RAD
        );
        let c = protocol::TILT_LIMIT_RAD.cos();
        assert!((crate::linearization::MIN_COS_PRODUCT - c * c).abs() < 1e-12);
    }

    #[test]
    fn bounds_print_as_the_docs_write_them() {
        let f: Vec<String> = [1e-6, 1e3, 1e4, 0.02, 5.0, 0.0, 10.0, 300.0, 0.005, 0.1]
            .map(fmt_bound)
            .into();
        assert_eq!(
            f,
            [
                "1e-6", "1e3", "1e4", "0.02", "5", "0", "10", "300", "0.005", "0.1"
            ]
        );
    }

    #[test]
    fn out_of_range_inconsistent_and_unknown_are_refused_unchanged() {
        let mut t = tunables();
        assert!(matches!(
            set(&mut t, 0x0100, -1.0),
            Err(ParamError::Rejected(_))
        ));
        assert!(matches!(
            set(&mut t, 0x0100, f64::NAN),
            Err(ParamError::Rejected(_))
        ));
        // level_after below stale_after breaks the ordering: refused as a whole.
        assert!(matches!(
            set(&mut t, 0x0201, 0.05),
            Err(ParamError::Rejected(_))
        ));
        assert_eq!(set(&mut t, 0x7777, 1.0), Err(ParamError::Unknown(0x7777)));
        assert_eq!(t, tunables());
        assert_eq!(get(&t, 0x7777), None);
        set(&mut t, 0x0201, 1.0).expect("valid");
        assert_eq!(t.failsafe.level_after_s, 1.0);
        set(&mut t, 0x0109, 20.0).expect("valid");
        assert_eq!(t.gains.k3, [50.0, 20.0]);
    }
}
