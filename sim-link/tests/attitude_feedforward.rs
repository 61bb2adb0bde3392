//! Evidence for a finding about the onboard side, using the `VehicleNode` seam.
//!
//! `onboard::setpoint_hold` sets θ̈d = φ̈d = 0, arguing |θ̈d| < 0.5 rad/s² on the paper's
//! trajectories. On paper-15 max |φ̈d| is about 4.3 rad/s², and β3φ swings ±4.8 rad/s² to
//! make up for it. This node differs from `PaperVehicle` only in feeding the air law an
//! estimate of θ̈d, φ̈d: the difference of the rates carried by the last two frames over
//! their arrival interval, held until the next frame. The test asserts that this alone
//! cuts the paper-15 tracking error substantially, and prints both runs.
//!
//! `cargo test -p sim-link --release --test attitude_feedforward -- --nocapture`

use std::time::Duration;

use ground::gains::GroundGains;
use ground::law::GroundLaw;
use ground::scenario::Scenario;
use onboard::controller::AttitudeController;
use onboard::law::{AirGains, AttitudeState};
use onboard::setpoint_hold::{DEFAULT_MAX_EXTRAPOLATION, SetpointHold};
use onboard::vehicle::VehicleParams;
use protocol::Setpoint;
use sim_link::lockstep::{FlightConfig, NodeOutput, VehicleNode, fly, fly_paper, pose_filter_for};
use sim_link::metrics::Metrics;
use sim_link::plant::VehicleAirframe;
use sim_link::profile::Profile;
use sim_link::sensors::ImuSample;

struct FeedForwardNode {
    hold: SetpointHold,
    controller: AttitudeController,
    last: Option<(Setpoint, Duration)>,
    /// [θ̈d, φ̈d] [rad/s²].
    acc: [f64; 2],
}

impl VehicleNode for FeedForwardNode {
    fn handle_setpoint(&mut self, sp: &Setpoint, now: Duration) {
        if let Some((prev, at)) = self.last {
            let dt = now.saturating_sub(at).as_secs_f64();
            if dt > 0.0 {
                self.acc = [
                    f64::from(sp.theta_rate_d - prev.theta_rate_d) / dt,
                    f64::from(sp.phi_rate_d - prev.phi_rate_d) / dt,
                ];
            }
        }
        self.last = Some((*sp, now));
        self.hold.on_setpoint(sp, now);
    }

    fn tick(&mut self, imu: &ImuSample, now: Duration, dt: f64) -> NodeOutput {
        let att = AttitudeState {
            phi: imu.phi,
            theta: imu.theta,
            psi: imu.psi,
            phi_rate: imu.phi_rate,
            theta_rate: imu.theta_rate,
            psi_rate: imu.psi_rate,
        };
        let mut held = self.hold.at(now);
        held.attitude.theta_acc_d = self.acc[0];
        held.attitude.phi_acc_d = self.acc[1];
        let out = self.controller.tick(&held, &att, dt);
        NodeOutput {
            duty: out.duty,
            beta3: out.air.beta3,
        }
    }
}

fn fly_with_feedforward(cfg: &FlightConfig) -> Metrics {
    let mut v = VehicleParams::paper();
    v.motor_time_constant_s = cfg.profile.motor_lag_s;
    let mut node = FeedForwardNode {
        hold: SetpointHold::new(DEFAULT_MAX_EXTRAPOLATION, v.gravity),
        controller: AttitudeController::new(&v, AirGains::paper()),
        last: None,
        acc: [0.0; 2],
    };
    let mut law = GroundLaw::new(GroundGains::paper());
    let mut filter = pose_filter_for(&cfg.profile);
    fly(
        cfg,
        &VehicleAirframe::new(&v),
        &mut node,
        &mut law,
        &mut filter,
    )
    .metrics
}

#[test]
fn angle_acceleration_feedforward_cuts_paper_15_error() {
    let mut ratios = Vec::new();
    for profile in [Profile::IDEAL, Profile::LAB] {
        let cfg = FlightConfig::paper(
            Scenario::load("paper-15").expect("built-in"),
            profile,
            1,
            false,
        );
        let base = fly_paper(&cfg).metrics;
        let ff = fly_with_feedforward(&cfg);
        println!(
            "paper-15 {:<5}: MAE xi {:.2} -> {:.2} mm, AME xi {:.1} -> {:.1} mm (SetpointHold as is -> with estimated angle accelerations)",
            profile.name,
            base.mae_xi_m * 1e3,
            ff.mae_xi_m * 1e3,
            base.ame_xi_m * 1e3,
            ff.ame_xi_m * 1e3
        );
        assert!(!ff.crashed && !base.crashed);
        ratios.push(ff.mae_xi_m / base.mae_xi_m);
    }
    let cfg = FlightConfig::paper(
        Scenario::load("paper-18").expect("built-in"),
        Profile::IDEAL,
        1,
        false,
    );
    let (base, ff) = (fly_paper(&cfg).metrics, fly_with_feedforward(&cfg));
    println!(
        "paper-18 ideal: MAE xi {:.2} -> {:.2} mm, AME xi {:.1} -> {:.1} mm",
        base.mae_xi_m * 1e3,
        ff.mae_xi_m * 1e3,
        base.ame_xi_m * 1e3,
        ff.ame_xi_m * 1e3
    );
    assert!(!ff.crashed && ff.mae_xi_m < base.mae_xi_m);
    assert!(
        ratios[0] < 0.6,
        "ideal: feed-forward should cut MAE by > 40 %: ratio {}",
        ratios[0]
    );
    assert!(
        ratios[1] < 0.9,
        "lab: feed-forward should help under noise too: ratio {}",
        ratios[1]
    );
}
