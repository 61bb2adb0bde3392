//! `samples.csv`: one row per 100 Hz [`Sample`], SI units, angles in radians, PWM in %.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use anyhow::Context;

use crate::metrics::{BETA_NAMES, Sample};

/// Column names, in order.
pub fn header() -> String {
    let mut cols: Vec<String> = [
        "t_s",
        "x_d_m",
        "y_d_m",
        "z_d_m",
        "x_m",
        "y_m",
        "z_m",
        "psi_d_rad",
        "psi_rad",
        "theta_d_rad",
        "phi_d_rad",
        "theta_rad",
        "phi_rad",
        "theta_rate_d_rad_s",
        "phi_rate_d_rad_s",
        "theta_rate_rad_s",
        "phi_rate_rad_s",
        "psi_rate_rad_s",
        "u_tilde_m_s2",
        "tau_psi_tilde_rad_s2",
        "pwm1_pct",
        "pwm2_pct",
        "pwm3_pct",
        "pwm4_pct",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for name in BETA_NAMES {
        cols.push(format!("delta_{name}"));
    }
    for name in BETA_NAMES {
        cols.push(format!("beta_{name}"));
    }
    cols.join(",")
}

/// One row for `s`, columns as in [`header`].
pub fn row(s: &Sample) -> String {
    let mut vals = vec![s.t];
    vals.extend(s.pos_d);
    vals.extend(s.pos);
    vals.extend([
        s.psi_d,
        s.psi,
        s.theta_d,
        s.phi_d,
        s.theta,
        s.phi,
        s.theta_rate_d,
        s.phi_rate_d,
        s.theta_rate,
        s.phi_rate,
        s.psi_rate,
        s.u_tilde,
        s.tau_psi_tilde,
    ]);
    vals.extend(s.pwm_pct);
    vals.extend(s.delta_in_beta_order());
    vals.extend(s.beta);
    let mut out = String::with_capacity(vals.len() * 12);
    for (i, v) in vals.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "{v:.6e}");
    }
    out
}

/// Writes all samples to `path`.
pub fn write(path: &Path, samples: &[Sample]) -> anyhow::Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    let io = |e| anyhow::Error::new(e).context(format!("cannot write {}", path.display()));
    writeln!(w, "{}", header()).map_err(io)?;
    for s in samples {
        writeln!(w, "{}", row(s)).map_err(io)?;
    }
    w.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_rows_have_the_same_column_count_and_values_round_trip() {
        let s = Sample {
            t: 1.25,
            pos: [0.1, -0.2, -0.5],
            pwm_pct: [40.0, 50.0, 60.0, 70.0],
            beta: [0.5, 3.0, 0.25, 0.2, 0.0, 0.0],
            ..Sample::default()
        };
        let h = header();
        let r = row(&s);
        assert_eq!(h.split(',').count(), r.split(',').count());
        let cols: Vec<&str> = h.split(',').collect();
        let vals: Vec<f64> = r.split(',').map(|v| v.parse().expect("numeric")).collect();
        let get = |name: &str| vals[cols.iter().position(|c| *c == name).expect("column exists")];
        assert_eq!(get("t_s"), 1.25);
        assert_eq!(get("z_m"), -0.5);
        assert_eq!(get("pwm4_pct"), 70.0);
        assert_eq!(get("beta_psi"), 3.0);
    }
}
