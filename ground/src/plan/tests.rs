//! The planner's acceptance tests: C⁴ joints, waypoints passed, optimality against the hand-made
//! alternative, limits met by the allocation, refusals that name the segment and the limit.

// Knot and axis indices are the subject of these tests.
#![allow(clippy::needless_range_loop)]

use super::allocate::segment_peaks;
use super::check::{FlightLimits, check};
use super::minsnap::snap_cost;
use super::*;
use crate::scenario::Scenario;
use crate::waveform::Signal;
use onboard::vehicle::VehicleParams;

fn wp(pos: [f64; 3]) -> WaypointSpec {
    WaypointSpec {
        pos,
        yaw_deg: None,
        t: None,
        max_speed_mps: None,
        stop: false,
    }
}

fn example() -> Scenario {
    Scenario::load(&format!(
        "{}/scenarios/waypoints-five.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .expect("the shipped example plans")
}

/// Plans exercising every kind of knot: the shipped example (a fixed time, free and given yaw, a
/// per-leg speed limit) and an eight-point zig-zag with a hover (repeated point with times).
fn plans() -> Vec<Plan> {
    let mut zig: Vec<WaypointSpec> = [
        [0.0, 0.0, 0.0],
        [0.0, 0.0, -0.8],
        [0.7, -0.4, -1.2],
        [1.1, 0.6, -0.9],
        [0.2, 1.0, -1.6],
        [0.2, 1.0, -1.6],
        [-0.6, 0.1, -1.0],
        [0.0, 0.0, -0.5],
    ]
    .into_iter()
    .map(wp)
    .collect();
    zig[2].yaw_deg = Some(-45.0);
    zig[4].t = Some(9.0);
    zig[5].t = Some(10.5);
    zig[6].yaw_deg = Some(120.0);
    let limits = PlanLimits {
        max_speed_mps: 1.5,
        max_accel_mps2: 3.0,
        ..PlanLimits::default()
    };
    vec![
        example().plan.expect("a plan").as_ref().clone(),
        Plan::new(zig, limits).expect("plans"),
    ]
}

#[test]
fn derivatives_0_to_4_are_continuous_at_every_joint() {
    for plan in plans() {
        let t = plan.times().to_vec();
        for axis in plan.axes() {
            for i in 1..plan.segments() {
                let (l, r) = (axis.eval_segment(i - 1, t[i]), axis.eval_segment(i, t[i]));
                for k in 0..5 {
                    assert!(
                        (l[k] - r[k]).abs() <= 1e-9,
                        "joint {i} derivative {k}: {} vs {}",
                        l[k],
                        r[k]
                    );
                }
            }
            // Start and end at rest: holding before and after is C⁴ too.
            let n = plan.segments();
            let (a, b) = (axis.eval_segment(0, t[0]), axis.eval_segment(n - 1, t[n]));
            for k in 1..5 {
                assert!(a[k].abs() <= 1e-9 && b[k].abs() <= 1e-9, "ends {a:?} {b:?}");
            }
        }
    }
}

#[test]
fn every_waypoint_is_passed_at_its_time() {
    for plan in plans() {
        for (i, (w, t)) in plan.waypoints().iter().zip(plan.times()).enumerate() {
            let s = plan.sample(*t);
            for (k, d) in [s.x, s.y, s.z].iter().enumerate() {
                assert!((d[0] - w.pos[k]).abs() <= 1e-9, "waypoint {i} axis {k}");
            }
            if let Some(y) = w.yaw_deg {
                assert!(
                    (s.psi[0] - y.to_radians()).abs() <= 1e-9,
                    "waypoint {i} yaw"
                );
            }
            if w.stop {
                for d in [s.x, s.y, s.z, s.psi] {
                    assert!(d[1..].iter().all(|v| v.abs() <= 1e-9), "stop {i}: {d:?}");
                }
            }
            if let Some(tw) = w.t {
                assert!((t - tw).abs() <= 1e-9, "waypoint {i} time {t} vs {tw}");
            }
        }
    }
}

/// ∫ (p⁽⁴⁾)² dt of any signal by 8-point Gauss–Legendre on each of `cuts` (exact for the degree-18
/// integrand of one polynomial piece if `cuts` holds the knots).
fn snap_integral(s: &Signal, cuts: &[f64]) -> f64 {
    const X: [f64; 4] = [
        0.183_434_642_495_649_8,
        0.525_532_409_916_329,
        0.796_666_477_413_626_7,
        0.960_289_856_497_536_3,
    ];
    const W: [f64; 4] = [
        0.362_683_783_378_362,
        0.313_706_645_877_887_3,
        0.222_381_034_453_374_5,
        0.101_228_536_290_376_3,
    ];
    let mut sum = 0.0;
    for c in cuts.windows(2) {
        let (m, h) = (0.5 * (c[0] + c[1]), 0.5 * (c[1] - c[0]));
        for (x, w) in X.iter().zip(W) {
            for t in [m - h * x, m + h * x] {
                sum += w * h * s.eval(t)[4].powi(2);
            }
        }
    }
    sum
}

#[test]
fn snap_cost_is_lower_than_a_chain_of_smooth_steps_through_the_same_points() {
    // The hand-made alternative a scenario file could already express: per axis, a sum of the
    // 9th-degree smooth `step` signals, one per leg with the leg's start and duration, i.e. a C⁴
    // spline that stops at every waypoint. Same points, same times.
    for plan in plans() {
        let t = plan.times();
        let axes = plan.axes();
        let mut total_plan = 0.0;
        let mut total_naive = 0.0;
        for a in 0..3 {
            let w = plan.waypoints();
            let naive = Signal::sum(
                std::iter::once(Signal::constant(w[0].pos[a]))
                    .chain((0..plan.segments()).map(|i| Signal::Step {
                        value: w[i + 1].pos[a] - w[i].pos[a],
                        t0: t[i],
                        rise_s: t[i + 1] - t[i],
                    }))
                    .collect(),
            );
            let minsnap = Signal::Poly(axes[a].clone());
            let (jp, jn) = (snap_integral(&minsnap, t), snap_integral(&naive, t));
            // The quadrature agrees with the exact quadratic form.
            assert!(
                (jp - snap_cost(&axes[a])).abs() <= 1e-9 * (1.0 + jp),
                "{jp}"
            );
            assert!(jp <= jn + 1e-12, "axis {a}: {jp} vs naive {jn}");
            total_plan += jp;
            total_naive += jn;
        }
        assert!(
            total_plan < 0.5 * total_naive,
            "minimum snap {total_plan} vs smooth steps {total_naive}"
        );
    }
}

#[test]
fn any_other_choice_of_interior_derivatives_costs_more_snap() {
    // Optimality: nudging one free derivative at an interior knot (a C⁴ spline through the same
    // points and times) raises the cost.
    let plan = &plans()[1];
    let axis = &plan.axes()[0];
    let base = snap_cost(axis);
    let t = plan.times();
    for (j, r, eps) in [(2, 1, 0.01), (3, 2, -0.05), (4, 4, 0.5), (6, 3, 0.1)] {
        let values: Vec<Option<f64>> = plan.waypoints().iter().map(|w| Some(w.pos[0])).collect();
        let durations: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        // Rebuild segments j−1 and j with derivative r at knot j moved by eps through a direct
        // Hermite construction: the minimum-snap solve with that derivative pinned.
        let nudged =
            minsnap::solve_pinned(t[0], &durations, &values, (j, r, axis.eval(t[j])[r] + eps))
                .expect("solves");
        assert!(snap_cost(&nudged) > base, "knot {j} derivative {r}");
    }
}

#[test]
fn allocation_meets_the_limits_and_reaches_them() {
    for plan in plans() {
        let l = plan.limits();
        let mut hit = false;
        for i in (0..plan.segments()).filter(|i| !plan.is_fixed(*i)) {
            let p = segment_peaks(&plan, i, 400);
            let vmax = plan.waypoints()[i + 1]
                .max_speed_mps
                .map_or(l.max_speed_mps, |v| v.min(l.max_speed_mps));
            assert!(p.speed <= vmax * 1.01, "leg {i}: {} m/s", p.speed);
            assert!(
                p.accel <= l.max_accel_mps2 * 1.01,
                "leg {i}: {} m/s²",
                p.accel
            );
            assert!(p.tilt <= l.max_tilt_deg.to_radians() * 1.01, "leg {i}");
            assert!(
                p.yaw_rate <= l.max_yaw_rate_dps.to_radians() * 1.01,
                "leg {i}"
            );
            hit |= p.speed > 0.97 * vmax || p.accel > 0.97 * l.max_accel_mps2;
        }
        assert!(hit, "no leg is at a limit: the allocation is too slow");
    }
}

/// Two hovering points 2 m apart flown in `dt` seconds.
fn dash(dt: f64) -> Plan {
    let mut w = vec![wp([0.0, 0.0, -1.0]), wp([2.0, 0.0, -1.0])];
    w[1].t = Some(dt);
    Plan::new(w, PlanLimits::default()).expect("plans")
}

#[test]
fn a_plan_needing_70_degrees_of_tilt_is_refused_naming_segment_and_limit() {
    // 2 m in 0.83 s peaks at about 70° of pitch.
    let plan = dash(0.83);
    let tilt = segment_peaks(&plan, 0, 2000).tilt.to_degrees();
    assert!((68.0..72.0).contains(&tilt), "{tilt}°");
    let e = check(&plan, &FlightLimits::paper())
        .expect_err("beyond ±60°")
        .to_string();
    assert!(
        e.contains("segment 0 (waypoint 0 → 1") && e.contains("pitch θd") && e.contains("±60.0°"),
        "{e}"
    );
    // The same through a scenario file: refused at load, before any vehicle is known.
    let text = "name = \"dash\"\n[[waypoint]]\npos = [0, 0, -1]\n[[waypoint]]\npos = [2, 0, -1]\nt = 0.83\n";
    let e = Scenario::from_toml_str(text).expect_err("refused");
    assert!(e.is_plan() && e.to_string().contains("tilt limit"), "{e}");
    // Slower, it passes: 2 m in 2 s needs about 24°.
    let ok = check(&dash(2.0), &FlightLimits::paper()).expect("feasible");
    assert!(ok.overall.angle.value.to_degrees() < 30.0);
}

#[test]
fn a_plan_beyond_the_vehicles_thrust_is_refused_and_headroom_is_reported() {
    // A climb of 1 m in 1.1 s needs about 1.65 g of collective at its peak.
    let mut w = vec![wp([0.0, 0.0, -0.5]), wp([0.0, 0.0, -1.5])];
    w[1].t = Some(1.1);
    let plan = Plan::new(w, PlanLimits::default()).expect("plans");
    let paper = check(&plan, &FlightLimits::paper()).expect("the paper vehicle has 4 g");
    let [hover, max] = paper.collective_range_n.expect("a vehicle");
    assert!(paper.overall.collective.value > 1.6 * hover, "{paper:?}");
    assert!(paper.overall.collective.value < max);
    let headroom = paper.pwm_headroom_pct();
    // Duty √(u / 4 f_max) at the peak collective, plus a little feed-forward torque: none here.
    let want = 100.0 * (1.0 - (paper.overall.collective.value / max).sqrt());
    assert!((headroom - want).abs() < 1e-6, "{headroom} vs {want}");
    let mut weak = VehicleParams::paper();
    weak.pwm.max_thrust_n = 0.616 * 9.81 / 4.0 * 1.5; // thrust-to-weight 1.5
    let limits = FlightLimits::new(&crate::gains::GroundGains::paper(), &weak);
    let e = check(&plan, &limits).expect_err("too weak").to_string();
    assert!(
        e.contains("segment 0") && e.contains("collective") && e.contains("pwm.max_thrust_n"),
        "{e}"
    );
}

#[test]
fn the_shipped_example_is_feasible_with_room_to_spare() {
    let s = example();
    let r = s
        .check_flight(&FlightLimits::paper())
        .expect("feasible")
        .expect("a plan");
    assert_eq!(r.legs.len(), 4);
    assert!(r.overall.angle.value.to_degrees() < 30.0, "{r:?}");
    assert!(r.pwm_headroom_pct() > 30.0, "{}", r.pwm_headroom_pct());
    assert!(!r.pwm_saturated);
    let plan = s.plan.as_ref().expect("plan");
    assert!((s.duration_s - plan.end_time() - 2.0).abs() < 1e-12);
    assert!((plan.times()[1] - 4.0).abs() < 1e-12);
    assert!(plan.is_fixed(0) && !plan.is_fixed(1));
}

#[test]
fn bad_waypoint_files_say_what_is_wrong() {
    let base = "name = \"w\"\n";
    let two = "[[waypoint]]\npos = [0, 0, 0]\n[[waypoint]]\npos = [1, 0, -1]\n";
    for (text, needle) in [
        (
            format!("{base}[[waypoint]]\npos = [0, 0, 0]\n"),
            "at least two",
        ),
        (
            format!("{base}{two}[[waypoint]]\npos = [1, 0, 0.5]\n"),
            "below the floor",
        ),
        (
            format!("{base}{two}[[waypoint]]\npos = [0, 0, -1]\nt = 0\n"),
            "is not after",
        ),
        (
            format!("{base}[plan]\nmax_tilt_deg = 65\n{two}"),
            "tilt limit",
        ),
        (
            format!("{base}[plan]\nmax_speed_mps = 0\n{two}"),
            "max_speed_mps",
        ),
        (
            format!("{base}duration_s = 1.0\n{two}"),
            "ends before the last waypoint",
        ),
        (
            format!("{base}duration_s = 5\n[reference]\n{two}"),
            "not both",
        ),
        (
            format!("{base}{two}[[waypoint]]\npos = [0, 0, -1]\nspeed = 3\n"),
            "unknown field",
        ),
        (format!("{base}[plan]\nhold_s = 1\n"), "no trajectory"),
    ] {
        let e = Scenario::from_toml_str(&text).expect_err(&text).to_string();
        assert!(e.contains(needle), "{text}: {e}");
    }
}
