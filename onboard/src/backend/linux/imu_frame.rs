//! Chip axes → body FRD axes: a proper rotation (orthonormal, det = +1), given as signed axis
//! names (`["x", "-y", "-z"]`), a full 3×3 matrix, and optionally composed with the kernel's
//! `in_*_mount_matrix`.
//!
//! Mirrored maps (det = −1, e.g. `["x", "y", "-z"]`) are refused: no physical mounting produces
//! one, and with it a roll or pitch rate comes out inverted while a static tilt still looks
//! right, so a bench check of the angles alone passes and the vehicle flips at take-off.

/// Body FRD = `R` · chip, row `i` = body axis `i` in chip coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMap(pub [[f64; 3]; 3]);

/// Largest deviation from orthonormality accepted in a given matrix (entries are typed by hand
/// or come with 6 decimals from the kernel).
const ORTHO_TOL: f64 = 1e-3;

impl AxisMap {
    /// Parses three entries like `["x", "-y", "-z"]` (body forward, right, down).
    pub fn parse(spec: &[String; 3]) -> Result<Self, String> {
        let mut m = [[0.0f64; 3]; 3];
        let mut used = [false; 3];
        for (row, s) in m.iter_mut().zip(spec) {
            let (sign, axis) = match s.trim().strip_prefix('-') {
                Some(rest) => (-1.0, rest),
                None => (1.0, s.trim().trim_start_matches('+')),
            };
            let idx = match axis {
                "x" => 0,
                "y" => 1,
                "z" => 2,
                _ => {
                    return Err(format!(
                        "imu axis {s:?}: expected x, y or z with an optional '-'"
                    ));
                }
            };
            if used[idx] {
                return Err(format!("imu axes {spec:?}: chip axis {axis} used twice"));
            }
            used[idx] = true;
            row[idx] = sign;
        }
        Self::from_matrix(m).map_err(|e| format!("imu axes {spec:?}: {e}"))
    }

    /// A full rotation (rows: body forward, right, down in chip coordinates); refuses a matrix
    /// that is not orthonormal or is mirrored.
    pub fn from_matrix(m: [[f64; 3]; 3]) -> Result<Self, String> {
        if m.iter().flatten().any(|v| !v.is_finite()) {
            return Err("matrix has a non-finite entry".into());
        }
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| m[i][k] * m[j][k]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                if (dot - want).abs() > ORTHO_TOL {
                    return Err(format!(
                        "not a rotation: rows {i} and {j} have dot product {dot:.4}, expected {want}"
                    ));
                }
            }
        }
        let det = det3(&m);
        if det < 0.0 {
            return Err(format!(
                "mirrored map (determinant {det:.3}): no real mounting does that, and it would \
                 invert a roll or pitch rate while static angles still look right; flip the sign \
                 of one more axis (e.g. [\"x\", \"-y\", \"-z\"] for a chip printed x forward, y \
                 left, z up)"
            ));
        }
        Ok(Self(m))
    }

    /// `self` after `first` (body = self · first · chip): `first` is the kernel's mount matrix,
    /// which takes chip axes to the board's.
    pub fn after(&self, first: &AxisMap) -> AxisMap {
        let (a, b) = (self.0, first.0);
        let mut m = [[0.0; 3]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        AxisMap(m)
    }

    /// Chip vector → body FRD.
    pub fn apply(&self, v: [f64; 3]) -> [f64; 3] {
        let m = &self.0;
        [0, 1, 2].map(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
    }

    /// Whether this is the identity (a mount matrix that changes nothing).
    pub fn is_identity(&self) -> bool {
        (0..3).all(|i| (0..3).all(|j| (self.0[i][j] - f64::from(u8::from(i == j))).abs() < 1e-9))
    }

    /// Parses the IIO ABI's `mount_matrix` text: `"x1, y1, z1; x2, y2, z2; x3, y3, z3"`.
    pub fn parse_mount_matrix(text: &str) -> Result<Self, String> {
        let rows: Vec<&str> = text.trim().split(';').collect();
        if rows.len() != 3 {
            return Err(format!(
                "mount matrix {text:?}: expected three rows separated by ';'"
            ));
        }
        let mut m = [[0.0; 3]; 3];
        for (r, row) in rows.iter().enumerate() {
            let vals: Vec<&str> = row.split(',').collect();
            if vals.len() != 3 {
                return Err(format!("mount matrix {text:?}: row {r} needs three values"));
            }
            for (c, v) in vals.iter().enumerate() {
                m[r][c] = v
                    .trim()
                    .parse()
                    .map_err(|_| format!("mount matrix {text:?}: {v:?} is not a number"))?;
            }
        }
        Self::from_matrix(m).map_err(|e| format!("mount matrix {text:?}: {e}"))
    }
}

fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

impl Default for AxisMap {
    /// Chip x forward, y left, z up (FLU, the usual breakout-board print) → FRD.
    fn default() -> Self {
        Self([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(a: &str, b: &str, c: &str) -> [String; 3] {
        [a.into(), b.into(), c.into()]
    }

    #[test]
    fn mirrored_maps_are_refused_rotations_accepted() {
        assert_eq!(AxisMap::parse(&s("x", "-y", "-z")), Ok(AxisMap::default()));
        // The example: pitch and roll rates inverted.
        let e = AxisMap::parse(&s("x", "y", "-z")).expect_err("mirrored");
        assert!(e.contains("mirrored"), "{e}");
        assert!(
            AxisMap::parse(&s("y", "x", "z")).is_err(),
            "a swap is a mirror"
        );
        AxisMap::parse(&s("y", "-x", "z")).expect("90° yaw");
        // 45° yaw as a full matrix.
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let r = AxisMap::from_matrix([[c, c, 0.0], [-c, c, 0.0], [0.0, 0.0, 1.0]]).expect("rot");
        let v = r.apply([1.0, 0.0, 0.0]);
        assert!((v[0] - c).abs() < 1e-12 && (v[1] + c).abs() < 1e-12);
        let e = AxisMap::from_matrix([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
            .expect_err("mirror");
        assert!(e.contains("mirrored"));
        let e = AxisMap::from_matrix([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
            .expect_err("sheared");
        assert!(e.contains("not a rotation"));
    }

    #[test]
    fn mount_matrix_text_and_composition() {
        let m = AxisMap::parse_mount_matrix("0, 1, 0; -1, 0, 0; 0, 0, 1\n").expect("rotation");
        assert_eq!(m.apply([1.0, 0.0, 0.0]), [0.0, -1.0, 0.0]);
        assert!(
            AxisMap::parse_mount_matrix("1, 0, 0; 0, 1, 0; 0, 0, 1")
                .expect("id")
                .is_identity()
        );
        assert!(AxisMap::parse_mount_matrix("1, 0, 0; 0, 1, 0; 0, 0, -1").is_err());
        assert!(AxisMap::parse_mount_matrix("1, 0, 0; 0, 1, 0").is_err());
        let body = AxisMap::default().after(&m);
        // chip x → board −y → body +y (FLU board).
        assert_eq!(body.apply([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]);
    }
}
