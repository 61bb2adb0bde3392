//! Telemetry from the vehicle, one CSV row per received telemetry frame, written by the `csv` crate from
//! one row struct ([`Row`]): the header is the struct's field names, so it cannot drift from the rows.

use std::fs::File;
use std::path::Path;

use protocol::{ArmState, FailsafeState, Telemetry};
use serde::Serialize;

/// One CSV row. Field names are the column names, in this order.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Row<'a> {
    /// The ground's clock [s].
    pub t_s: f64,
    /// Mission time [s]; NaN before takeoff.
    pub mission_t_s: f64,
    /// The station's mission phase.
    pub phase: &'a str,
    /// Attitude φ, θ, ψ [rad].
    pub phi_rad: f64,
    pub theta_rad: f64,
    pub psi_rad: f64,
    /// Body rates p, q, r [rad/s].
    pub p_rad_s: f64,
    pub q_rad_s: f64,
    pub r_rad_s: f64,
    /// β3 estimates (θ, φ).
    pub beta3_theta: f64,
    pub beta3_phi: f64,
    /// PWM duties [0..1].
    pub pwm1: f64,
    pub pwm2: f64,
    pub pwm3: f64,
    pub pwm4: f64,
    /// Arming state (`Disarmed`, `Armed`, ...).
    pub arm: ArmState,
    /// Failsafe stage (`Nominal`, ...).
    pub failsafe: FailsafeState,
    /// The vehicle's 16-bit wrapping link counters.
    pub rx_frames: u16,
    pub rx_lost: u16,
    pub rx_crc_errors: u16,
    pub rx_resyncs: u16,
    /// The newest setpoint the vehicle had accepted: its sequence number and its age on the
    /// vehicle's clock when the frame was queued [ms] (empty before the first).
    pub echo_seq: Option<u8>,
    pub echo_age_ms: Option<f64>,
}

/// Rounds to `decimals` places, so the shortest round-trip form the writer prints stays short (the
/// telemetry itself is 16-bit fixed point: more digits would be noise).
fn round(x: f64, decimals: i32) -> f64 {
    let k = 10f64.powi(decimals);
    (x * k).round() / k
}

impl<'a> Row<'a> {
    /// The row for telemetry `tm` received at ground time `t` [s], mission time `mission_t` [s] (NaN
    /// before takeoff), in phase `phase`.
    pub fn new(t: f64, mission_t: f64, phase: &'a str, tm: &Telemetry) -> Self {
        let [phi, theta, psi] = tm.attitude_rad.map(|v| round(f64::from(v), 5));
        let [p, q, r] = tm.rates_rad_s.map(|v| round(f64::from(v), 4));
        let [b_theta, b_phi] = tm.beta3.map(|v| round(f64::from(v), 4));
        let [pwm1, pwm2, pwm3, pwm4] = tm.pwm_duty.map(|v| round(f64::from(v), 4));
        let l = tm.link;
        Self {
            t_s: round(t, 4),
            mission_t_s: round(mission_t, 4),
            phase,
            phi_rad: phi,
            theta_rad: theta,
            psi_rad: psi,
            p_rad_s: p,
            q_rad_s: q,
            r_rad_s: r,
            beta3_theta: b_theta,
            beta3_phi: b_phi,
            pwm1,
            pwm2,
            pwm3,
            pwm4,
            arm: tm.arm,
            failsafe: tm.failsafe,
            rx_frames: l.received,
            rx_lost: l.lost,
            rx_crc_errors: l.crc_errors,
            rx_resyncs: l.resyncs,
            echo_seq: tm.echo.map(|e| e.seq),
            echo_age_ms: tm.echo.map(|e| round(e.age_s() * 1e3, 1)),
        }
    }
}

/// The CSV header line (without the newline), derived from [`Row`].
pub fn header() -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.serialize(Row::new(0.0, 0.0, "", &Telemetry::default()))
        .expect("a Row always serializes");
    let bytes = w.into_inner().expect("in-memory writer");
    let text = String::from_utf8(bytes).expect("ASCII field names");
    text.lines().next().unwrap_or_default().to_owned()
}

/// Longest time rows stay buffered [s]: a killed daemon loses at most this much telemetry.
pub const FLUSH_EVERY_S: f64 = 1.0;

/// The path a new log goes to: `path` itself if no regular file is there (nothing, or a device or
/// pipe such as `/dev/stdout`), else the first free `stem.N.ext` (N = 1, 2, …), so a restarted
/// ground never truncates the previous run's log.
pub fn free_path(path: &Path) -> std::path::PathBuf {
    if !path.is_file() {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    (1u32..)
        .map(|n| path.with_file_name(format!("{stem}.{n}{ext}")))
        .find(|p| !p.exists())
        .unwrap_or_else(|| path.to_path_buf())
}

/// A CSV file of telemetry rows.
pub struct TelemetryLog {
    out: csv::Writer<File>,
    rows: u64,
    path: std::path::PathBuf,
    /// Ground clock of the last flush [s].
    flushed_at: Option<f64>,
}

impl TelemetryLog {
    /// Creates the file at [`free_path`] of `path` (never truncating an existing one) and buffers the
    /// header (flushed with the first second of rows, or at exit: a run without telemetry still
    /// leaves a file a CSV reader accepts).
    pub fn create(path: &Path) -> std::io::Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let path = free_path(path);
        let file = if path.exists() {
            // A device or a pipe (free_path never returns an existing regular file).
            std::fs::OpenOptions::new().write(true).open(&path)?
        } else {
            std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)?
        };
        let mut out = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(file);
        // Buffered with the rows: a full disk shows as a write error of the run (summary, exit 1),
        // the same as one that fills up later.
        out.write_record(header().split(','))?;
        Ok(Self {
            out,
            rows: 0,
            path,
            flushed_at: None,
        })
    }

    /// Where the rows go (the configured path, or the free name next to it).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one row. `t` is the ground's clock [s]; `mission_t` is NaN before takeoff.
    pub fn write(
        &mut self,
        t: f64,
        mission_t: f64,
        phase: &str,
        tm: &Telemetry,
    ) -> std::io::Result<()> {
        self.out.serialize(Row::new(t, mission_t, phase, tm))?;
        self.rows += 1;
        // At most FLUSH_EVERY_S of rows in the buffer, whatever the telemetry rate.
        let since = self.flushed_at.get_or_insert(t);
        if t - *since >= FLUSH_EVERY_S {
            self.flushed_at = Some(t);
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
    fn header_is_the_row_fields_in_order() {
        assert_eq!(
            header(),
            "t_s,mission_t_s,phase,phi_rad,theta_rad,psi_rad,p_rad_s,q_rad_s,r_rad_s,\
             beta3_theta,beta3_phi,pwm1,pwm2,pwm3,pwm4,arm,failsafe,rx_frames,rx_lost,rx_crc_errors,\
             rx_resyncs,echo_seq,echo_age_ms"
        );
    }

    #[test]
    fn writes_header_and_rows_with_matching_columns() {
        let path = std::env::temp_dir().join(format!("ground-tlm-{}.csv", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let mut log = TelemetryLog::create(&path).expect("create");
        let tm = Telemetry {
            attitude_rad: [0.1, -0.2, 0.3],
            rates_rad_s: [0.0; 3],
            beta3: [0.5, -0.5],
            pwm_duty: [0.5; 4],
            arm: protocol::ArmState::Armed,
            failsafe: protocol::FailsafeState::Nominal,
            link: protocol::LinkCounters {
                received: 7,
                lost: 1,
                crc_errors: 2,
                resyncs: 3,
            },
            echo: Some(protocol::SetpointEcho {
                seq: 9,
                age_code: 123,
            }),
        };
        log.write(1.5, 0.25, "flying", &tm).expect("row");
        log.write(2.0, f64::NAN, "arming", &tm).expect("row");
        log.flush().expect("flush");
        assert_eq!(log.rows(), 2);
        let text = std::fs::read_to_string(&path).expect("read");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[0], header());
        assert_eq!(
            lines[1],
            "1.5,0.25,flying,0.1,-0.2,0.3,0.0,0.0,0.0,0.5,-0.5,0.5,0.5,0.5,0.5,Armed,Nominal,7,1,2,3,9,12.3"
        );
        assert!(lines[2].starts_with("2.0,NaN,arming,"), "{}", lines[2]);
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn rows_reach_the_file_within_a_second_and_a_restart_never_truncates() {
        let dir = std::env::temp_dir().join(format!("ground-tlm-restart-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("t.csv");
        let tm = Telemetry::default();
        let mut log = TelemetryLog::create(&path).expect("create");
        assert_eq!(log.path(), path);
        let lines = |p: &Path| std::fs::read_to_string(p).expect("read").lines().count();
        // 10 Hz telemetry: rows at 0.0 … 0.9 s stay buffered, the one at 1.0 s flushes all 11.
        for k in 0..10 {
            log.write(f64::from(k) * 0.1, 0.0, "flying", &tm)
                .expect("row");
        }
        assert_eq!(
            lines(&path),
            0,
            "all buffered, the header too, before a second"
        );
        log.write(1.0, 0.0, "flying", &tm).expect("row");
        assert_eq!(lines(&path), 12);
        drop(log);
        // A second run next to it: a new file, the first one untouched.
        let log2 = TelemetryLog::create(&path).expect("create again");
        assert_eq!(log2.path(), dir.join("t.1.csv"));
        assert_eq!(lines(&path), 12);
        let log3 = TelemetryLog::create(&path).expect("and again");
        assert_eq!(log3.path(), dir.join("t.2.csv"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
