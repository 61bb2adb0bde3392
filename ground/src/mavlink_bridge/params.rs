//! The ground's gains and mission limits as a read-only MAVLink parameter table, so a GCS's
//! parameter screen shows what the ground flies with.
//!
//! Read-only on purpose: the ground's gains come from its configuration file and are fixed for a
//! run (the law has no path to change them in flight), and the vehicle's parameters live behind the
//! radio's ParamGet/ParamSet, which the station does not relay. A PARAM_SET is answered, as the
//! parameter protocol asks of a refused set, with PARAM_VALUE carrying the unchanged value.
//!
//! Names: `G_` + the gain's name in `ground::gains::GroundGains` + the axis it multiplies
//! (`Z`, `PSI` for x1 = [z ψ]; `X`, `Y` for x3 = [x y]), e.g. `G_A11_Z`.

use crate::config::MissionConfig;
use crate::gains::GroundGains;

/// One parameter: name (≤ 16 ASCII bytes) and value [the unit of the field it mirrors].
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// MAVLink `param_id`.
    pub name: String,
    /// Value (sent as REAL32).
    pub value: f32,
}

/// The table, in the order of PARAM_VALUE's `param_index`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ParamTable {
    params: Vec<Param>,
}

impl ParamTable {
    /// The ground gains and the mission limits the GCS may want to see.
    pub fn new(gains: &GroundGains, mission: &MissionConfig) -> Self {
        let mut t = Self::default();
        let zpsi = ["Z", "PSI"];
        let xy = ["X", "Y"];
        for (name, v, axes) in [
            ("A11", gains.a11, zpsi),
            ("A12", gains.a12, zpsi),
            ("A21", gains.a21, zpsi),
            ("A22", gains.a22, zpsi),
            ("K1", gains.k1, zpsi),
            ("A31", gains.a31, xy),
            ("A32", gains.a32, xy),
            ("A41", gains.a41, xy),
            ("A42", gains.a42, xy),
            ("K2", gains.k2, xy),
        ] {
            for (axis, value) in axes.iter().zip(v) {
                t.push(format!("G_{name}_{axis}"), value);
            }
        }
        t.push("G_GRAVITY".into(), gains.gravity_mps2);
        t.push("G_TILT_LIM".into(), gains.tilt_limit_rad);
        t.push("G_UT_MAX".into(), gains.u_tilde_max);
        t.push("G_UT_MIN".into(), gains.u_tilde_min);
        t.push("MIS_LAND_SPD".into(), mission.land_speed_m_s);
        t.push("MIS_TD_HEIGHT".into(), mission.touchdown_height_m);
        t
    }

    fn push(&mut self, name: String, value: f64) {
        debug_assert!(name.len() <= 16 && name.is_ascii(), "{name}");
        self.params.push(Param {
            name,
            value: value as f32,
        });
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.params.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// By index.
    pub fn get(&self, index: usize) -> Option<&Param> {
        self.params.get(index)
    }

    /// Index of the parameter called `name`.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.params.iter().position(|p| p.name == name)
    }
}
