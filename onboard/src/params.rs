//! Parameter table: protocol `ParamGet`/`ParamSet` ids → the air-side gains and failsafe
//! settings, with units and ranges. A set is applied only if the value is in range *and* the
//! whole gain set / failsafe config still validates; otherwise the reply carries `ok = false`
//! and the value in force. docs/failsafe.md ("Parameter table") lists the same table: [`markdown_rows`]
//! prints it, and a test fails when the docs and [`PARAMS`] differ.
//!
//! Ids: 0x01xx air gains (x = [θ, φ] pairs), 0x02xx failsafe. Unknown ids answer `ok = false`.

use crate::failsafe_config::FailsafeConfig;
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
    get: fn(&Tunables) -> f64,
    set: fn(&mut Tunables, f64),
}

macro_rules! gain {
    ($id:expr, $name:literal, $unit:literal, $field:ident, $axis:expr, $max:expr) => {
        ParamDef {
            id: $id,
            name: $name,
            unit: $unit,
            min: 1e-6,
            max: $max,
            get: |t| t.gains.$field[$axis],
            set: |t, v| t.gains.$field[$axis] = v,
        }
    };
}

macro_rules! failsafe {
    ($id:expr, $field:ident, $unit:literal, $min:expr, $max:expr) => {
        ParamDef {
            id: $id,
            name: concat!("failsafe.", stringify!($field)),
            unit: $unit,
            min: $min,
            max: $max,
            get: |t| t.failsafe.$field,
            set: |t, v| t.failsafe.$field = v,
        }
    };
}

/// The table, sorted by id.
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
    failsafe!(0x0200, stale_after_s, "s", 0.02, 5.0),
    failsafe!(0x0201, level_after_s, "s", 0.02, 10.0),
    failsafe!(0x0202, descent_timeout_s, "s", 1.0, 300.0),
    failsafe!(0x0203, descent_speed, "m/s", 0.02, 1.0),
    failsafe!(0x0204, descent_gain, "1/s", 0.1, 20.0),
    failsafe!(0x0205, descent_accel_limit, "m/s²", 0.1, 5.0),
    failsafe!(0x0206, touchdown_speed, "m/s", 0.005, 0.5),
    failsafe!(0x0207, touchdown_accel, "m/s²", 0.1, 10.0),
    failsafe!(0x0208, touchdown_time_s, "s", 0.05, 5.0),
    failsafe!(0x0209, touchdown_arm_delay_s, "s", 0.0, 10.0),
    failsafe!(0x020A, arm_max_tilt, "rad", 0.02, 1.0),
    failsafe!(0x020B, imu_timeout_s, "s", 0.002, 1.0),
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
    find(id).map(|p| (p.get)(t))
}

/// Sets `id` to `value` if valid; `t` is unchanged on error.
pub fn set(t: &mut Tunables, id: u16, value: f64) -> Result<(), ParamError> {
    let p = find(id).ok_or(ParamError::Unknown(id))?;
    if !(value.is_finite() && value >= p.min && value <= p.max) {
        return Err(ParamError::Rejected(format!(
            "{} = {value} outside {}..={} [{}]",
            p.name, p.min, p.max, p.unit
        )));
    }
    let mut next = *t;
    (p.set)(&mut next, value);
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
            // A value inside the range and distinct from the current one.
            let v = if before * 1.1 <= p.max {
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
