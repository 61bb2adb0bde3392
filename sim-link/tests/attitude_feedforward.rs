//! Regression test for the θ̈d, φ̈d feed-forward of `onboard::setpoint_hold`.
//!
//! The ground sends θ̇d, φ̇d but not θ̈d, φ̈d; `SetpointHold` estimates them from consecutive
//! frames, feeds them to the air law and extrapolates θd, φd with them to second order for one frame
//! period. On paper-15 |φ̈d| reaches 4.3 rad/s²; without the estimate e_φ reaches 18 mrad and the
//! tracking error is 17 times larger. These tests fly the real `VehicleNode` (with its hold
//! replaced) against the real ground `Station` in the lockstep simulator, with the estimate as
//! shipped and with it switched off (bound 0), everything else equal, and assert the improvement.
//!
//! `cargo test -p sim-link --release --test attitude_feedforward -- --nocapture` prints the pairs;
//! `... -- --ignored --nocapture` also runs the sweep behind the defaults (filter, bound, second-order
//! extrapolation).

use std::time::Duration;

use ground::scenario::Scenario;
use onboard::setpoint_hold::{
    DEFAULT_ANGLE_ACC_LIMIT, DEFAULT_MAX_EXTRAPOLATION, DEFAULT_SECOND_ORDER_HORIZON, SetpointHold,
};
use onboard::vehicle_node::VehicleNode;
use sim_link::lockstep::{FlightConfig, fly};
use sim_link::metrics::Metrics;
use sim_link::plant::VehicleAirframe;
use sim_link::profile::Profile;

/// How the hold is set up for one flight.
#[derive(Debug, Clone, Copy)]
struct Variant {
    /// Bound of the estimate [rad/s²]; 0 switches the feed-forward off.
    acc_limit: f64,
    /// Low-pass time constant on the estimate.
    acc_filter: Duration,
    /// Second-order extrapolation horizon of the hold (zero: first order).
    second_order: Duration,
}

const SHIPPED: Variant = Variant {
    acc_limit: DEFAULT_ANGLE_ACC_LIMIT,
    acc_filter: Duration::ZERO,
    second_order: DEFAULT_SECOND_ORDER_HORIZON,
};

const OFF: Variant = Variant {
    acc_limit: 0.0,
    ..SHIPPED
};

fn fly_variant(scenario: &str, profile: Profile, seed: u64, variant: Variant) -> Metrics {
    let cfg = FlightConfig::paper(
        Scenario::load(scenario).expect("built-in scenario"),
        profile,
        seed,
        false,
    );
    let v = cfg.vehicle();
    let hold = SetpointHold::new(DEFAULT_MAX_EXTRAPOLATION, v.gravity)
        .with_acc_limit(variant.acc_limit)
        .with_acc_filter(variant.acc_filter)
        .with_second_order_horizon(variant.second_order);
    let mut node = VehicleNode::new(&cfg.node_config()).with_hold(hold);
    let mut station = cfg.station();
    let r = fly(&cfg, &VehicleAirframe::new(&v), &mut node, &mut station);
    assert!(r.mission.takeoff_at_s.is_some(), "{:?}", r.mission);
    r.metrics
}

/// Flies `scenario` with the feed-forward off and as shipped; returns (off, shipped).
fn off_and_shipped(scenario: &str, profile: Profile) -> (Metrics, Metrics) {
    let off = fly_variant(scenario, profile, 1, OFF);
    let on = fly_variant(scenario, profile, 1, SHIPPED);
    println!(
        "{scenario} {:<5}: MAE xi {:.2} -> {:.2} mm, AME xi {:.1} -> {:.1} mm (feed-forward off -> on)",
        profile.name,
        off.mae_xi_m * 1e3,
        on.mae_xi_m * 1e3,
        off.ame_xi_m * 1e3,
        on.ame_xi_m * 1e3
    );
    assert!(!off.crashed && !on.crashed);
    (off, on)
}

#[test]
fn feedforward_cuts_paper_15_ideal_error() {
    let (off, on) = off_and_shipped("paper-15", Profile::IDEAL);
    assert!(off.mae_xi_m > 1.2e-3, "without it: {} m", off.mae_xi_m);
    assert!(on.mae_xi_m < 0.3e-3, "MAE xi {} m", on.mae_xi_m);
    assert!(on.ame_xi_m < 2e-3, "AME xi {} m", on.ame_xi_m);
    assert!(on.mae_xi_m < 0.25 * off.mae_xi_m);
}

#[test]
fn feedforward_helps_under_lab_noise_and_loss() {
    // Since lab flies the complementary estimator, its tilt error (not the missing θ̈d) dominates
    // the lab figure: the feed-forward's gain fell from 4.1× (exact attitude) to 5 % (4.99 -> 4.73).
    let (off, on) = off_and_shipped("paper-15", Profile::LAB);
    assert!(
        on.mae_xi_m < 0.96 * off.mae_xi_m,
        "lab: {} -> {} m",
        off.mae_xi_m,
        on.mae_xi_m
    );
    let (off, on) = off_and_shipped("paper-18", Profile::IDEAL);
    assert!(on.mae_xi_m < 0.85 * off.mae_xi_m);
}

/// The sweep behind the defaults; asserts the shipped variant is within 5 % of the best MAE on
/// paper-15 ideal and lab. harsh is printed for the failsafe work (loss bursts dominate it).
#[test]
#[ignore = "sweep (about 30 flights); run with --ignored"]
fn sweep_filter_bound_and_second_order() {
    let mut variants = vec![SHIPPED, OFF];
    for ms in [10, 20, 40] {
        variants.push(Variant {
            acc_filter: Duration::from_millis(ms),
            ..SHIPPED
        });
    }
    variants.push(Variant {
        acc_limit: 50.0,
        ..SHIPPED
    });
    variants.push(Variant {
        acc_limit: 5.0,
        ..SHIPPED
    });
    for ms in [0, 10, 40, 100] {
        variants.push(Variant {
            second_order: Duration::from_millis(ms),
            ..SHIPPED
        });
    }
    let cases = [
        ("paper-15", Profile::IDEAL),
        ("paper-15", Profile::LAB),
        ("paper-18", Profile::IDEAL),
        ("paper-18", Profile::LAB),
        ("paper-15", Profile::HARSH),
        ("paper-18", Profile::HARSH),
    ];
    for (scenario, profile) in cases {
        let mut best = f64::INFINITY;
        let mut shipped = f64::NAN;
        for (i, v) in variants.iter().enumerate() {
            let m = fly_variant(scenario, profile, 1, *v);
            println!(
                "{scenario} {:<5} limit {:>4.1} filter {:>2} ms 2nd-order {:>3} ms: MAE xi {:.3} mm AME xi {:.1} mm MAE psi {:.2} mrad crashed {}",
                profile.name,
                v.acc_limit,
                v.acc_filter.as_millis(),
                v.second_order.as_millis(),
                m.mae_xi_m * 1e3,
                m.ame_xi_m * 1e3,
                m.mae_psi_rad * 1e3,
                m.crashed
            );
            assert!(!m.crashed);
            if i == 0 {
                shipped = m.mae_xi_m;
            }
            best = best.min(m.mae_xi_m);
        }
        if scenario == "paper-15" && profile.name != "harsh" {
            assert!(
                shipped < 1.05 * best,
                "{scenario} {}: shipped {shipped}, best {best}",
                profile.name
            );
        }
    }
}
