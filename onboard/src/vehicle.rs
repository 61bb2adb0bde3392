//! Physical parameters of the vehicle (paper section 4.2 and the AscTec Hummingbird).

use serde::Deserialize;

use crate::pwm::PwmMap;

/// Arrangement of the four rotors in the body frame (x forward, y right, z down).
///
/// Rotor numbering (seen from above, nose up the page):
/// - `Plus`: 1 front (+x), 2 right (+y), 3 back (−x), 4 left (−y).
/// - `X`: 1 front-right, 2 back-right, 3 back-left, 4 front-left.
///
/// In both, rotors 1 and 3 are opposite, as are 2 and 4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FrameGeometry {
    /// + frame (the Hummingbird).
    #[default]
    Plus,
    /// × frame.
    X,
}

/// Spin direction of a rotor seen from above.
///
/// The rotor's drag torque on the frame opposes its spin: a counter-clockwise rotor yaws the frame
/// clockwise from above, which is +ψ in NED (z down). So `Ccw` gives `τz = +k f`, `Cw` gives `−k f`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RotorSpin {
    /// Clockwise seen from above.
    Cw,
    /// Counter-clockwise seen from above.
    Ccw,
}

impl RotorSpin {
    /// Sign of the yaw torque this rotor's drag puts on the frame (NED, +z down).
    pub fn yaw_sign(self) -> f64 {
        match self {
            RotorSpin::Ccw => 1.0,
            RotorSpin::Cw => -1.0,
        }
    }
}

/// Everything about the airframe that the onboard pipeline and the simulated plant share.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleParams {
    /// Mass m \[kg\].
    pub mass_kg: f64,
    /// Gravitational acceleration g [m/s²].
    pub gravity: f64,
    /// Diagonal of the inertia J = diag(Jxx, Jyy, Jzz) [kg·m²].
    pub inertia_kgm2: [f64; 3],
    /// Rotor layout.
    pub geometry: FrameGeometry,
    /// Distance from the centre of mass to each rotor axis \[m\].
    pub arm_length_m: f64,
    /// Rotor drag torque per unit thrust k (τz = ±k f) \[m\].
    pub yaw_moment_coeff_m: f64,
    /// Spin of rotors 1..4 (opposite rotors spin the same way).
    pub spin: [RotorSpin; 4],
    /// Thrust ↔ duty map of each rotor.
    pub pwm: PwmMap,
    /// First-order motor time constant τm \[s\], ≥ 0 (0 = instantaneous): the rotors' lag, which
    /// the onboard thrust-ratio fit (`thrust_ratio`) and the motor-lag compensation (`motor_lag`)
    /// model. The simulator sets it, for its plant and for this model alike, from the profile's
    /// `motor_lag_s`.
    pub motor_time_constant_s: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self::paper()
    }
}

impl VehicleParams {
    /// The paper's vehicle (m = 0.616 kg, J = diag(3.605, 3.721, 7.031)·10⁻³ kg·m²) on a Hummingbird
    /// + frame with 0.17 m arms, k = 0.016 m, hover at 50 % duty, 20 ms motor lag.
    pub fn paper() -> Self {
        VehicleParams {
            mass_kg: 0.616,
            gravity: 9.81,
            inertia_kgm2: [3.605e-3, 3.721e-3, 7.031e-3],
            geometry: FrameGeometry::Plus,
            arm_length_m: 0.17,
            yaw_moment_coeff_m: 0.016,
            spin: [RotorSpin::Cw, RotorSpin::Ccw, RotorSpin::Cw, RotorSpin::Ccw],
            pwm: PwmMap::paper(),
            motor_time_constant_s: 0.02,
        }
    }

    /// Parses TOML (missing keys keep the paper values) and validates.
    pub fn from_toml_str(text: &str) -> Result<Self, String> {
        let v: VehicleParams =
            toml::from_str(text).map_err(|e| format!("invalid vehicle TOML: {e}"))?;
        v.validate()?;
        Ok(v)
    }

    /// Checks that the numbers describe a vehicle that can be mixed and flown.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} = {v} must be positive and finite"))
            }
        };
        pos("mass_kg", self.mass_kg)?;
        pos("gravity", self.gravity)?;
        for (i, j) in self.inertia_kgm2.iter().enumerate() {
            pos(&format!("inertia_kgm2[{i}]"), *j)?;
        }
        pos("arm_length_m", self.arm_length_m)?;
        pos("yaw_moment_coeff_m", self.yaw_moment_coeff_m)?;
        pos("pwm.max_thrust_n", self.pwm.max_thrust_n)?;
        self.pwm.validate()?;
        if !(self.motor_time_constant_s.is_finite() && self.motor_time_constant_s >= 0.0) {
            return Err(format!(
                "motor_time_constant_s = {} must be ≥ 0",
                self.motor_time_constant_s
            ));
        }
        if self.spin[0] != self.spin[2]
            || self.spin[1] != self.spin[3]
            || self.spin[0] == self.spin[1]
        {
            return Err("spin: opposite rotors (1,3) and (2,4) must share a direction, adjacent ones differ".into());
        }
        if 4.0 * self.pwm.max_thrust_n <= self.mass_kg * self.gravity {
            return Err(format!(
                "4 × pwm.max_thrust_n = {} N cannot lift m g = {} N",
                4.0 * self.pwm.max_thrust_n,
                self.mass_kg * self.gravity
            ));
        }
        Ok(())
    }

    /// Body position (px, py) \[m\] of rotors 1..4 (see [`FrameGeometry`] for the numbering).
    pub fn rotor_positions(&self) -> [(f64, f64); 4] {
        let l = self.arm_length_m;
        match self.geometry {
            FrameGeometry::Plus => [(l, 0.0), (0.0, l), (-l, 0.0), (0.0, -l)],
            FrameGeometry::X => {
                let a = l * core::f64::consts::FRAC_1_SQRT_2;
                [(a, a), (-a, a), (-a, -a), (a, -a)]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_defaults_are_valid() {
        let v = VehicleParams::paper();
        assert!(v.validate().is_ok());
        assert_eq!(v.geometry, FrameGeometry::Plus);
    }

    #[test]
    fn toml_overrides() {
        let v = VehicleParams::from_toml_str(
            "geometry = \"x\"\nmass_kg = 0.7\n[pwm]\nmax_thrust_n = 7.0\n",
        )
        .expect("valid");
        assert_eq!(v.geometry, FrameGeometry::X);
        assert_eq!(v.mass_kg, 0.7);
        assert_eq!(v.pwm.max_thrust_n, 7.0);
        assert_eq!(v.inertia_kgm2, VehicleParams::paper().inertia_kgm2);
        assert!(VehicleParams::from_toml_str("mass_kg = -1.0\n").is_err());
        assert!(VehicleParams::from_toml_str("[pwm]\nmax_thrust_n = 1.0\n").is_err());
        assert!(VehicleParams::from_toml_str("spin = [\"cw\", \"cw\", \"cw\", \"cw\"]\n").is_err());
        assert!(VehicleParams::from_toml_str("wings = 2\n").is_err());
    }

    #[test]
    fn the_vehicle_file_in_deploy_md_is_the_paper_vehicle() {
        let doc =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/deploy.md"))
                .expect("docs/deploy.md");
        let block = doc
            .split("### Vehicle file")
            .nth(1)
            .and_then(|s| s.split("```toml\n").nth(1))
            .and_then(|b| b.split("```").next())
            .expect("a toml block");
        let v = VehicleParams::from_toml_str(block)
            .unwrap_or_else(|e| panic!("docs/deploy.md vehicle file: {e}"));
        let p = VehicleParams::paper();
        // The file rounds f_max to 6.043 N.
        assert!((v.pwm.max_thrust_n - p.pwm.max_thrust_n).abs() < 1e-3);
        assert_eq!(VehicleParams { pwm: p.pwm, ..v }, p);
    }
}
