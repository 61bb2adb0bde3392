//! `flight.mcap` of a lockstep flight (`sim-link fly --out DIR`), with the channels of the ground
//! daemon's flight log (`ground::flight_log`, docs/logs.md) on the simulation's clock (0 = the start of
//! the run; the mission starts at `takeoff_at_s`, in the file's `flight` metadata):
//!
//! - from the 100 Hz samples (the rows of `samples.csv`): `/pose` and `/tf` (the plant's true pose),
//!   `/reference`, `/setpoint` (as the vehicle held it), `/beta` (all six), `/disturbance` (δ applied),
//!   `/duties` (the plant's);
//! - from the ground station's events, through the daemon's own recorder: `/telemetry`, `/link`,
//!   `/failsafe`, `/phase`, `/log`;
//! - `/reference_path`: the scenario's whole trajectory, once.

use std::path::{Path, PathBuf};
use std::time::Duration;

use ground::flight_log::messages::{Beta, Duties, Setpoint};
use ground::flight_log::recorder::StationRecorder;
use ground::flight_log::{FILE_NAME, FlightLog, LogTargets};

use crate::lockstep::{FlightConfig, FlightResult};
use crate::metrics::Sample;

/// Writes `dir/flight.mcap` for the flight `result` of `cfg`; returns its path.
pub fn write(dir: &Path, cfg: &FlightConfig, result: &FlightResult) -> anyhow::Result<PathBuf> {
    let path = dir.join(FILE_NAME);
    let takeoff = result.mission.takeoff_at_s.unwrap_or(0.0);
    let meta = [
        ("source", "sim-link fly".to_owned()),
        ("scenario", cfg.scenario.name.clone()),
        ("profile", cfg.profile.name.to_owned()),
        ("seed", cfg.seed.to_string()),
        ("duration_s", cfg.scenario.duration_s.to_string()),
        ("takeoff_at_s", takeoff.to_string()),
        ("pose", "simulator truth".to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    let targets = LogTargets {
        mcap: Some(path.clone()),
        live: None,
        epoch_unix_ns: 0,
    };
    let log = FlightLog::create(&targets, true, meta)?;
    StationRecorder::reference_path(&log, &cfg.scenario, cfg.scenario.duration_s, Duration::ZERO);
    // Samples and events interleaved in time order, so the file reads like a recording.
    let mut recorder = StationRecorder::without_beta_and_duties();
    let mut events = result.events.iter().peekable();
    for s in &result.samples {
        let at = Duration::from_secs_f64(takeoff + s.t);
        while let Some(e) = events.next_if(|e| e.snapshot.at <= at) {
            recorder.event(&log, &e.event, &e.snapshot);
        }
        sample(&log, at, s);
    }
    for e in events {
        recorder.event(&log, &e.event, &e.snapshot);
    }
    log.close()?;
    Ok(path)
}

/// The channels one sample fills, at clock `at`.
fn sample(log: &FlightLog, at: Duration, s: &Sample) {
    let (t_s, mt) = (at.as_secs_f64(), s.t);
    log.pose(at, s.pos, [s.phi, s.theta, s.psi]);
    log.reference(at, s.pos_d, s.psi_d);
    log.setpoint(
        at,
        &Setpoint {
            t_s,
            mission_t_s: mt,
            theta_d_rad: s.theta_d,
            phi_d_rad: s.phi_d,
            theta_rate_d_rad_s: s.theta_rate_d,
            phi_rate_d_rad_s: s.phi_rate_d,
            u_tilde_m_s2: s.u_tilde,
            tau_psi_tilde_rad_s2: s.tau_psi_tilde,
        },
    );
    let six = |v: [f64; 6]| Beta {
        t_s,
        mission_t_s: mt,
        z: v[0],
        psi: v[1],
        x: v[2],
        y: v[3],
        theta: v[4],
        phi: v[5],
    };
    log.beta(at, &six(s.beta));
    log.disturbance(at, &six(s.delta_in_beta_order()));
    let [pwm1_pct, pwm2_pct, pwm3_pct, pwm4_pct] = s.pwm_pct;
    log.duties(
        at,
        &Duties {
            t_s,
            mission_t_s: mt,
            pwm1_pct,
            pwm2_pct,
            pwm3_pct,
            pwm4_pct,
        },
    );
}
