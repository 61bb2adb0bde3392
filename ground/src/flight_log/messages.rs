//! The JSON channels of the flight log: one message struct per channel, serialised by serde, and its
//! JSON Schema derived from the serialised form of a sample value, so the schema a reader gets can never
//! disagree with the messages (PlotJuggler and Foxglove list every numeric field for plotting).
//!
//! Field names carry their unit, as the CSV columns do. `t_s` is the log clock (the MCAP log time, in
//! seconds); `mission_t_s` is mission time (0 at take-off, as in `samples.csv` and the paper's figures),
//! `null` before take-off.

use serde::Serialize;
use serde_json::{Map, Value, json};

use protocol::LinkStats;

/// `/setpoint`: the ground law's output as sent to the vehicle (paper eq. (9), first four lines).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Setpoint {
    /// Log clock [s].
    pub t_s: f64,
    /// Mission time [s] (`null` before take-off).
    pub mission_t_s: f64,
    /// Desired pitch θd [rad].
    pub theta_d_rad: f64,
    /// Desired roll φd [rad].
    pub phi_d_rad: f64,
    /// Desired pitch rate θ̇d [rad/s].
    pub theta_rate_d_rad_s: f64,
    /// Desired roll rate φ̇d [rad/s].
    pub phi_rate_d_rad_s: f64,
    /// ũ, desired vertical acceleration of model (4), NED [m/s²].
    pub u_tilde_m_s2: f64,
    /// τ̃ψ, desired yaw acceleration of model (4) [rad/s²].
    pub tau_psi_tilde_rad_s2: f64,
}

/// `/beta`: the extended states, the integral-backstepping law's estimates of the perturbation δ, in
/// `samples.csv`'s order. β1 and β2 come from the ground law, β3 from the vehicle's telemetry.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Beta {
    /// Log clock [s].
    pub t_s: f64,
    /// Mission time [s].
    pub mission_t_s: f64,
    /// β1z [m/s²].
    pub z: f64,
    /// β1ψ [rad/s²].
    pub psi: f64,
    /// β2x [m/s²].
    pub x: f64,
    /// β2y [m/s²].
    pub y: f64,
    /// β3θ [rad/s²].
    pub theta: f64,
    /// β3φ [rad/s²].
    pub phi: f64,
}

/// `/disturbance` (simulated flights only): the perturbation δ the simulator applied, same order and
/// units as [`Beta`].
pub type Disturbance = Beta;

/// `/duties`: the four motor duties [%] (0 = idle, 100 = full).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Duties {
    /// Log clock [s].
    pub t_s: f64,
    /// Mission time [s].
    pub mission_t_s: f64,
    /// Motor 1 [%].
    pub pwm1_pct: f64,
    /// Motor 2 [%].
    pub pwm2_pct: f64,
    /// Motor 3 [%].
    pub pwm3_pct: f64,
    /// Motor 4 [%].
    pub pwm4_pct: f64,
}

/// `/link`: both ends' link statistics. `downlink` is the ground's decoder (vehicle → ground, 64-bit
/// counts); the `vehicle_rx_*` fields are the vehicle's decoder as its telemetry reports it (uplink,
/// 16-bit wrapping counters).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Link {
    /// Log clock [s].
    pub t_s: f64,
    /// Mission time [s].
    pub mission_t_s: f64,
    /// The ground's decoder of the downlink [frames, bytes].
    pub downlink: LinkStats,
    /// Uplink frames the vehicle decoded [frames, mod 2¹⁶].
    pub vehicle_rx_frames: u16,
    /// Uplink frames the vehicle counts as lost [frames, mod 2¹⁶].
    pub vehicle_rx_lost: u16,
    /// Uplink CRC errors at the vehicle [frames, mod 2¹⁶].
    pub vehicle_rx_crc_errors: u16,
    /// Uplink resynchronisations at the vehicle [count, mod 2¹⁶].
    pub vehicle_rx_resyncs: u16,
}

/// `/failsafe`: one message per change of the vehicle's arming or failsafe state (the first telemetry
/// frame gives the initial state).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Failsafe {
    /// Log clock [s].
    pub t_s: f64,
    /// Mission time [s].
    pub mission_t_s: f64,
    /// Arming state from now on (`Disarmed`, `Armed`, `Killed`).
    pub arm: String,
    /// Failsafe stage from now on (`Nominal`, `Hold`, `LevelDescend`).
    pub failsafe: String,
    /// The ground's mission phase at the change.
    pub phase: String,
}

/// `/phase`: one message per change of the ground's mission phase.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Phase {
    /// Log clock [s].
    pub t_s: f64,
    /// Mission time [s].
    pub mission_t_s: f64,
    /// The new phase (`wait-pose`, `arming`, `flying`, ...).
    pub phase: String,
    /// Why it changed.
    pub reason: String,
}

/// `/telemetry` reuses the CSV's row ([`crate::telemetry_log::Row`]): the same columns, by the same
/// names, as `telemetry.csv`.
pub type Telemetry<'a> = crate::telemetry_log::Row<'a>;

/// The JSON Schema of the messages that serialise like `sample`: an object schema listing every field
/// with its JSON type. Floating-point fields also admit `null`, which is how serde_json writes NaN (a
/// mission time before take-off).
pub fn schema_of<T: Serialize>(title: &str, sample: &T) -> Value {
    let value = serde_json::to_value(sample).expect("a flight-log message always serialises");
    let mut schema = type_of(&value);
    if let Value::Object(m) = &mut schema {
        m.insert("title".into(), Value::String(title.into()));
        m.insert(
            "$schema".into(),
            Value::String("https://json-schema.org/draft/2020-12/schema".into()),
        );
    }
    schema
}

fn type_of(v: &Value) -> Value {
    match v {
        Value::Object(fields) => {
            let props: Map<String, Value> = fields
                .iter()
                .map(|(k, f)| (k.clone(), type_of(f)))
                .collect();
            let required: Vec<Value> = fields.keys().cloned().map(Value::String).collect();
            json!({"type": "object", "properties": props, "required": required})
        }
        Value::Number(n) if n.is_f64() => json!({"type": ["number", "null"]}),
        Value::Number(_) => json!({"type": "integer"}),
        Value::String(_) => json!({"type": "string"}),
        Value::Bool(_) => json!({"type": "boolean"}),
        Value::Array(items) => match items.first() {
            Some(first) => json!({"type": "array", "items": type_of(first)}),
            None => json!({"type": "array"}),
        },
        Value::Null => json!({}),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_lists_every_field_with_its_type() {
        let s = schema_of("Link", &Link::default());
        assert_eq!(s["type"], "object");
        assert_eq!(s["title"], "Link");
        let props = s["properties"].as_object().expect("properties");
        let mut names: Vec<&str> = props.keys().map(String::as_str).collect();
        names.sort_unstable();
        assert_eq!(
            names,
            [
                "downlink",
                "mission_t_s",
                "t_s",
                "vehicle_rx_crc_errors",
                "vehicle_rx_frames",
                "vehicle_rx_lost",
                "vehicle_rx_resyncs"
            ]
        );
        assert_eq!(props["t_s"]["type"], json!(["number", "null"]));
        assert_eq!(props["vehicle_rx_lost"]["type"], "integer");
        assert_eq!(
            props["downlink"]["properties"]["crc_errors"]["type"],
            "integer"
        );
    }

    #[test]
    fn a_nan_mission_time_is_written_as_null_which_the_schema_admits() {
        let msg = Setpoint {
            mission_t_s: f64::NAN,
            ..Setpoint::default()
        };
        let v = serde_json::to_value(msg).expect("json");
        assert!(v["mission_t_s"].is_null());
        let s = schema_of("Setpoint", &Setpoint::default());
        assert!(
            s["properties"]["mission_t_s"]["type"]
                .as_array()
                .expect("a type list")
                .contains(&json!("null"))
        );
    }

    #[test]
    fn telemetry_schema_has_the_csv_columns() {
        let row = Telemetry::new(0.0, 0.0, "", &protocol::Telemetry::default());
        let s = schema_of("Telemetry", &row);
        let cols: Vec<String> = crate::telemetry_log::header()
            .split(',')
            .map(str::to_owned)
            .collect();
        let props = s["properties"].as_object().expect("properties");
        assert_eq!(props.len(), cols.len());
        for c in &cols {
            assert!(props.contains_key(c), "{c} missing from the schema");
        }
        assert_eq!(props["arm"]["type"], "string");
    }
}
