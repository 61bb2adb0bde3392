//! From the ground station to the flight log: what the ground daemon (and the lockstep simulator, after
//! its flight) records. The pose channels carry the ground's estimate (position and yaw from the pose
//! filter; roll and pitch from the vehicle's latest telemetry, the ground has no other measurement of
//! them); telemetry, β, duties, link statistics and failsafe changes come with each telemetry frame.

use std::time::Duration;

use protocol::{ArmState, FailsafeState};

use super::FlightLog;
use super::messages::{Beta, Duties, Failsafe, Link, Phase, Setpoint, Telemetry};
use crate::scenario::Scenario;
use crate::station::{Station, StationEvent};
use crate::station_record::StationSnapshot;

/// Spacing of the points of `/reference_path` [s]: 20 Hz draws the paper's trajectories smoothly.
pub const PATH_STEP_S: f64 = 0.05;

/// The recorder's memory between events.
#[derive(Debug)]
pub struct StationRecorder {
    /// The vehicle's last reported (arm, failsafe) state.
    state: Option<(ArmState, FailsafeState)>,
    /// Log `/beta` and `/duties` from telemetry (the daemon; a simulator logs the true values itself).
    beta_and_duties: bool,
}

impl Default for StationRecorder {
    fn default() -> Self {
        Self::new()
    }
}

fn secs(t: Duration) -> f64 {
    t.as_secs_f64()
}

impl StationRecorder {
    /// A recorder that has seen nothing.
    pub fn new() -> Self {
        Self {
            state: None,
            beta_and_duties: true,
        }
    }

    /// A recorder that leaves `/beta` and `/duties` to its caller (a simulator, which knows every β
    /// and the duties at the control rate, not only what telemetry carries).
    pub fn without_beta_and_duties() -> Self {
        Self {
            beta_and_duties: false,
            ..Self::new()
        }
    }

    /// The scenario's trajectory over `[0, duration]` [s], once, at clock `t`.
    pub fn reference_path(log: &FlightLog, scenario: &Scenario, duration: f64, t: Duration) {
        let n = (duration.max(0.0) / PATH_STEP_S).ceil() as usize;
        log.reference_path(
            t,
            (0..=n).map(|i| {
                let r = scenario
                    .reference
                    .sample((i as f64 * PATH_STEP_S).min(duration));
                ([r.x[0], r.y[0], r.z[0]], r.psi[0])
            }),
        );
    }

    /// After `Station::handle_pose` at `now`: the estimate (`/pose`, `/tf`), the reference and the
    /// setpoint of the law step it ran.
    pub fn pose(&self, log: &FlightLog, station: &Station, now: Duration) {
        let e = station.estimate();
        let [phi, theta] = station.telemetry().map_or([0.0; 2], |(_, tm)| {
            [f64::from(tm.attitude_rad[0]), f64::from(tm.attitude_rad[1])]
        });
        log.pose(now, e.pos.into(), [phi, theta, e.psi]);
        let r = station.reference();
        log.reference(now, [r.x[0], r.y[0], r.z[0]], r.psi[0]);
        let o = station.output();
        log.setpoint(
            now,
            &Setpoint {
                t_s: secs(now),
                mission_t_s: station.mission_time(now).unwrap_or(f64::NAN),
                theta_d_rad: o.theta_d,
                phi_d_rad: o.phi_d,
                theta_rate_d_rad_s: o.theta_rate_d,
                phi_rate_d_rad_s: o.phi_rate_d,
                u_tilde_m_s2: o.u_tilde,
                tau_psi_tilde_rad_s2: o.tau_psi_tilde,
            },
        );
    }

    /// One station event, with the station's state when it happened.
    pub fn event(&mut self, log: &FlightLog, ev: &StationEvent, snap: &StationSnapshot) {
        let mt = snap.mission_t.unwrap_or(f64::NAN);
        match ev {
            StationEvent::Telemetry { at, telemetry: tm } => {
                let t_s = secs(*at);
                log.telemetry(*at, &Telemetry::new(t_s, mt, snap.phase.name(), tm));
                let [theta3, phi3] = tm.beta3.map(f64::from);
                let [z, psi, x, y] = snap.beta12;
                let [pwm1_pct, pwm2_pct, pwm3_pct, pwm4_pct] =
                    tm.pwm_duty.map(|d| 100.0 * f64::from(d));
                if self.beta_and_duties {
                    log.beta(
                        *at,
                        &Beta {
                            t_s,
                            mission_t_s: mt,
                            z,
                            psi,
                            x,
                            y,
                            theta: theta3,
                            phi: phi3,
                        },
                    );
                    log.duties(
                        *at,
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
                log.link(
                    *at,
                    &Link {
                        t_s,
                        mission_t_s: mt,
                        downlink: snap.downlink,
                        vehicle_rx_frames: tm.link.received,
                        vehicle_rx_lost: tm.link.lost,
                        vehicle_rx_crc_errors: tm.link.crc_errors,
                        vehicle_rx_resyncs: tm.link.resyncs,
                    },
                );
                let state = (tm.arm, tm.failsafe);
                if self.state != Some(state) {
                    self.state = Some(state);
                    let msg = Failsafe {
                        t_s,
                        mission_t_s: mt,
                        arm: format!("{:?}", tm.arm),
                        failsafe: format!("{:?}", tm.failsafe),
                        phase: snap.phase.name().into(),
                    };
                    log.text(
                        *at,
                        tm.failsafe != FailsafeState::Nominal,
                        format!("vehicle {} / failsafe {}", msg.arm, msg.failsafe),
                    );
                    log.failsafe(*at, &msg);
                }
            }
            StationEvent::Phase { at, phase, reason } => {
                log.phase(
                    *at,
                    &Phase {
                        t_s: secs(*at),
                        mission_t_s: mt,
                        phase: phase.name().into(),
                        reason: (*reason).into(),
                    },
                );
                log.text(*at, false, format!("phase {} ({reason})", phase.name()));
            }
            StationEvent::Ack { kind, status } => log.text(
                snap.at,
                status.refusal().is_some(),
                match status.refusal() {
                    None => format!("{kind:?} acknowledged"),
                    Some(reason) => format!("vehicle refused {kind:?}: {reason}"),
                },
            ),
            StationEvent::Link { at, from, to } => log.text(
                *at,
                *to != crate::vehicle_link::LinkState::Connected,
                format!("vehicle link {} -> {}", from.name(), to.name()),
            ),
            StationEvent::Warning { at, message } => log.text(*at, true, (*message).to_string()),
            StationEvent::LinkDelay { at, report } => {
                log.text(*at, true, crate::uplink_latency::describe(report))
            }
            StationEvent::VehicleHealth { at, health } => log.text(
                *at,
                true,
                format!(
                    "vehicle health: {}",
                    crate::vehicle_link::health_text(Some(health))
                ),
            ),
        }
    }
}
