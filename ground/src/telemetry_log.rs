//! Telemetry from the vehicle, one CSV row per received telemetry frame.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use protocol::Telemetry;

/// The CSV header; the column order of [`TelemetryLog::write`].
pub const HEADER: &str = "t_s,mission_t_s,phase,phi_rad,theta_rad,psi_rad,p_rad_s,q_rad_s,r_rad_s,\
beta3_theta,beta3_phi,pwm1,pwm2,pwm3,pwm4,arm,failsafe,rx_frames,rx_lost,rx_crc_errors,rx_resyncs";

/// A CSV file of telemetry rows.
pub struct TelemetryLog {
    out: BufWriter<File>,
    rows: u64,
}

impl TelemetryLog {
    /// Creates (truncates) the file and writes the header.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let mut out = BufWriter::new(File::create(path)?);
        writeln!(out, "{HEADER}")?;
        Ok(Self { out, rows: 0 })
    }

    /// Appends one row. `t` is the ground's clock [s]; `mission_t` is NaN before takeoff.
    pub fn write(
        &mut self,
        t: f64,
        mission_t: f64,
        phase: &str,
        tm: &Telemetry,
    ) -> std::io::Result<()> {
        let a = tm.attitude_rad;
        let r = tm.rates_rad_s;
        let b = tm.beta3;
        let p = tm.pwm_duty;
        let l = tm.link;
        writeln!(
            self.out,
            "{t:.4},{mission_t:.4},{phase},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:?},{:?},{},{},{},{}",
            a[0],
            a[1],
            a[2],
            r[0],
            r[1],
            r[2],
            b[0],
            b[1],
            p[0],
            p[1],
            p[2],
            p[3],
            tm.arm,
            tm.failsafe,
            l.received,
            l.lost,
            l.crc_errors,
            l.resyncs
        )?;
        self.rows += 1;
        // Flush about once a second of telemetry, so a killed daemon loses little.
        if self.rows.is_multiple_of(50) {
            self.out.flush()?;
        }
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes buffered rows to disk.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_header_and_rows_with_matching_columns() {
        let path = std::env::temp_dir().join(format!("ground-tlm-{}.csv", std::process::id()));
        let mut log = TelemetryLog::create(&path).expect("create");
        let tm = Telemetry {
            attitude_rad: [0.1, -0.2, 0.3],
            rates_rad_s: [0.0; 3],
            beta3: [0.5, -0.5],
            pwm_duty: [0.5; 4],
            arm: protocol::ArmState::Armed,
            failsafe: protocol::FailsafeState::Nominal,
            link: protocol::LinkCounters::default(),
        };
        log.write(1.5, 0.25, "flying", &tm).expect("row");
        log.flush().expect("flush");
        let text = std::fs::read_to_string(&path).expect("read");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[0], HEADER);
        assert_eq!(
            lines[1].split(',').count(),
            HEADER.split(',').count(),
            "{}",
            lines[1]
        );
        assert!(lines[1].starts_with("1.5000,0.2500,flying,0.10000,-0.20000"));
        assert!(lines[1].contains(",Armed,Nominal,"));
        let _ = std::fs::remove_file(&path);
    }
}
