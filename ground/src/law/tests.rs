use super::*;
use crate::trajectory::Reference;

fn still_ref(x: f64, y: f64, z: f64, psi: f64) -> RefSample {
    RefSample {
        x: [x, 0.0, 0.0, 0.0, 0.0],
        y: [y, 0.0, 0.0, 0.0, 0.0],
        z: [z, 0.0, 0.0, 0.0, 0.0],
        psi: [psi, 0.0, 0.0, 0.0, 0.0],
    }
}

fn at(x: f64, y: f64, z: f64, psi: f64) -> PoseEstimate {
    PoseEstimate {
        pos: Vector3::new(x, y, z),
        vel: Vector3::zeros(),
        psi,
        psi_rate: 0.0,
        ..Default::default()
    }
}

#[test]
fn blocks_match_hand_computed_values() {
    let mut law = GroundLaw::new(GroundGains::paper());
    // 0.1 m too low (z = −0.4 vs −0.5) and 0.2 m behind in x, at rest, ψ = 0.
    let out = law.update(
        &at(0.0, 0.0, -0.4, 0.0),
        &still_ref(0.2, 0.0, -0.5, 0.0),
        0.01,
    );
    // Hand values (python): v1z = tanh(2.5·−0.1), ũ = 1.96 tanh(2.55 v1z).
    assert!((out.e1[0] + 0.1).abs() < 1e-12);
    assert!((out.e2[0] - -0.244_918_662_403_709_13).abs() < 1e-12);
    assert!((out.u_tilde - -1.086_394_527_042_226_2).abs() < 1e-12);
    // Upward (negative, NED) acceleration when too low: the sign convention of (4).
    assert!(out.u_tilde < 0.0);
    // v3x = tanh(3.2·0.2) = e4x, w = 2 tanh(1.9 e4x), v4x = w/(ũ − g), θd = atan(v4x).
    assert!((out.e4[0] - 0.564_899_552_846_225_1).abs() < 1e-12);
    assert!((out.theta_d - -0.144_125_148_967_278_9).abs() < 1e-12);
    // Nose down (θ < 0) to accelerate towards +x; nothing in y.
    assert!(out.phi_d.abs() < 1e-15);
    assert_eq!(out.tau_psi_tilde, 0.0);
    // β starts at zero and integrates K e after the step.
    assert_eq!(out.beta1, [0.0, 0.0]);
    let b = law.beta1();
    assert!((b[0] - 15.0 * out.e2[0] * 0.01).abs() < 1e-15);
    assert!((law.beta2()[0] - 1.0 * out.e4[0] * 0.01).abs() < 1e-15);
}

#[test]
fn roll_sign_and_yaw_rotation() {
    let mut law = GroundLaw::new(GroundGains::paper());
    // Target in +y: roll right (φ > 0) at ψ = 0.
    let out = law.update(
        &at(0.0, 0.0, -0.5, 0.0),
        &still_ref(0.0, 0.3, -0.5, 0.0),
        0.0,
    );
    assert!(out.phi_d > 0.0 && out.theta_d.abs() < 1e-12);
    // Facing +y (ψ = π/2), a target in +y is straight ahead: pitch down, no roll.
    let out = law.update(
        &at(0.0, 0.0, -0.5, core::f64::consts::FRAC_PI_2),
        &still_ref(0.0, 0.3, -0.5, core::f64::consts::FRAC_PI_2),
        0.0,
    );
    assert!(out.theta_d < 0.0 && out.phi_d.abs() < 1e-12, "{out:?}");
}

#[test]
fn corrections_never_exceed_their_bounds() {
    let g = GroundGains::paper();
    let mut law = GroundLaw::new(g);
    law.set_integrating(false);
    for &e in &[-1e6, -50.0, -1.0, 0.0, 0.3, 7.0, 1e6] {
        // Velocities equal the (zero) reference velocity, so ė = 0 and v̇ = ẍd = 0:
        // e2 − (ẋ1d − x2) = A11 tanh(A12 e1) and ũ − ẍ1d − β1 = A21 tanh(A22 e2).
        let out = law.update(&at(e, e, e, 0.0), &still_ref(0.0, 0.0, 0.0, 0.0), 0.01);
        assert!(out.e2[0].abs() <= g.a11[0] + 1e-12);
        assert!(out.e4[0].abs() <= g.a31[0] + 1e-12);
        assert!(out.e4[1].abs() <= g.a31[1] + 1e-12);
        assert!(out.u_tilde.abs() <= g.a21[0] + 1e-12);
        // |G v4| = |w| ≤ A41 (β2 = 0, v̇3 = 0): tan θd ≤ A41/(g − ũ).
        let max_tan = g.a41[0] / (g.gravity_mps2 - out.u_tilde);
        assert!(out.theta_d.tan().abs() <= max_tan + 1e-12);
    }
}

#[test]
fn the_yaw_command_is_bounded_by_tau_psi_max() {
    // The vehicle back from a loss burst: 0.2 rad of yaw error and spinning away at 3 rad/s
    // (paper-15 harsh seed 14). Unbounded, the v̇1 term (A11·A12·sech²·ė1 ≈ 4/s × 3 rad/s) and the
    // tanh term add up to ≈ −18 rad/s².
    let g = GroundGains::paper();
    let spinning = PoseEstimate {
        psi_rate: 3.0,
        ..at(0.0, 0.0, -0.5, 0.2)
    };
    let still = still_ref(0.0, 0.0, -0.5, 0.0);
    let loose = GroundGains {
        tau_psi_max: 1e3,
        ..g
    };
    let raw = GroundLaw::new(loose).update(&spinning, &still, 0.01);
    assert!(raw.tau_psi_tilde < -15.0, "{}", raw.tau_psi_tilde);
    let out = GroundLaw::new(g).update(&spinning, &still, 0.01);
    assert_eq!(out.tau_psi_tilde, -g.tau_psi_max);
    // Within the bound the command is the paper's, bit for bit.
    let small = at(0.0, 0.0, -0.5, 0.05);
    assert_eq!(
        GroundLaw::new(g).update(&small, &still, 0.01),
        GroundLaw::new(loose).update(&small, &still, 0.01)
    );
}

#[test]
fn yaw_error_is_wrapped() {
    let mut law = GroundLaw::new(GroundGains::paper());
    let out = law.update(
        &at(0.0, 0.0, -0.5, 3.1),
        &still_ref(0.0, 0.0, -0.5, -3.1),
        0.0,
    );
    let want = core::f64::consts::TAU - 6.2;
    assert!((out.e1[1] - want).abs() < 1e-12, "{}", out.e1[1]);
    assert!(out.tau_psi_tilde > 0.0);
}

#[test]
fn g_singularity_is_guarded() {
    let g = GroundGains::paper();
    let mut law = GroundLaw::new(g);
    // Ask for 30 m/s² downwards (more than free fall) while also asking for x motion.
    let mut r = still_ref(0.2, 0.0, -0.5, 0.0);
    r.z[2] = 30.0;
    let out = law.update(&at(0.0, 0.0, -0.5, 0.0), &r, 0.01);
    assert!(out.thrust_limited);
    assert_eq!(out.u_tilde, g.u_tilde_max);
    assert!(out.theta_d.is_finite() && out.theta_rate_d.is_finite() && out.phi_rate_d.is_finite());
    // Exactly at ũ = g the unguarded formula would divide by zero; the clamp keeps |ũ − g| ≥ 2.
    assert!(g.gravity_mps2 - out.u_tilde >= 2.0 - 1e-12);
    // And the other way: a huge upward demand is clamped at the thrust bound.
    r.z[2] = -100.0;
    let out = law.update(&at(0.0, 0.0, -0.5, 0.0), &r, 0.01);
    assert!(out.thrust_limited && out.u_tilde == g.u_tilde_min);
}

#[test]
fn tilt_limit_clips_angle_and_rate() {
    let g = GroundGains::paper();
    let mut law = GroundLaw::new(g);
    let mut r = still_ref(0.0, 0.0, -0.5, 0.0);
    r.x[2] = 30.0; // 30 m/s² forward: tan θ ≈ 3 > tan(π/3)
    r.x[3] = 5.0; // and a jerk, so the unclipped rate is not zero
    let out = law.update(&at(0.0, 0.0, -0.5, 0.0), &r, 0.01);
    assert!(out.tilt_limited);
    assert_eq!(out.theta_d, -g.tilt_limit_rad);
    assert_eq!(out.theta_rate_d, 0.0);
    assert!(out.phi_d.abs() <= g.tilt_limit_rad);
    let out = law.update(
        &at(0.0, 0.0, -0.5, 0.0),
        &still_ref(0.0, 0.0, -0.5, 0.0),
        0.01,
    );
    assert!(!out.tilt_limited);
}

#[test]
fn integration_can_be_frozen_and_reset() {
    let mut law = GroundLaw::new(GroundGains::paper());
    law.set_integrating(false);
    law.update(
        &at(0.0, 0.0, -0.4, 0.0),
        &still_ref(0.2, 0.1, -0.5, 0.0),
        0.01,
    );
    assert_eq!(law.beta1(), [0.0, 0.0]);
    law.set_integrating(true);
    law.update(
        &at(0.0, 0.0, -0.4, 0.0),
        &still_ref(0.2, 0.1, -0.5, 0.0),
        0.01,
    );
    assert!(law.beta1()[0] != 0.0 && law.beta2()[1] != 0.0);
    // Bad dt does not integrate.
    let b = law.beta1();
    law.update(
        &at(0.0, 0.0, -0.4, 0.0),
        &still_ref(0.2, 0.1, -0.5, 0.0),
        f64::NAN,
    );
    assert_eq!(law.beta1(), b);
    law.reset();
    assert_eq!(law.beta1(), [0.0, 0.0]);
    assert_eq!(law.beta2(), [0.0, 0.0]);
}

/// Simulates model (5) with a perfect attitude loop (φ(x5) = v4, i.e. x5 = x5d) and returns the
/// largest gap between the analytic θ̇d, φ̇d and central differences of θd, φd, plus the largest rate.
fn closed_loop_rate_gap(
    delta: [f64; 4],
    integrating: bool,
    dt: f64,
    t0: f64,
    t1: f64,
    check_from: f64,
) -> (f64, f64) {
    closed_loop_rate_gap_with(
        GroundGains::paper(),
        delta,
        integrating,
        dt,
        t0,
        t1,
        check_from,
    )
}

/// [`closed_loop_rate_gap`] with chosen gains; the estimate carries the plant's acceleration of the
/// previous step (what a perfect acceleration sensor one step late would give).
fn closed_loop_rate_gap_with(
    g: GroundGains,
    delta: [f64; 4],
    integrating: bool,
    dt: f64,
    t0: f64,
    t1: f64,
    check_from: f64,
) -> (f64, f64) {
    let mut law = GroundLaw::new(g);
    law.set_integrating(integrating);
    let reference = Reference::paper15();
    let r0 = reference.sample(t0);
    // Start off the reference so the tanh corrections are active.
    let mut pos = Vector3::new(r0.x[0] + 0.05, r0.y[0] - 0.04, r0.z[0] + 0.03);
    let mut vel = Vector3::new(r0.x[1], r0.y[1], r0.z[1]);
    let (mut psi, mut psi_rate) = (0.2, 0.0);
    let (mut last_acc, mut last_psi_acc) = (Vector3::zeros(), 0.0);
    let n = ((t1 - t0) / dt).round() as usize;
    let mut outs = Vec::with_capacity(n);
    for k in 0..n {
        let t = t0 + k as f64 * dt;
        let est = PoseEstimate {
            pos,
            vel,
            psi,
            psi_rate,
            acc: last_acc,
            psi_acc: last_psi_acc,
        };
        let o = law.update(&est, &reference.sample(t), dt);
        outs.push((t, o));
        // Plant (5): φ(x5) evaluated at the commanded angles.
        let phi_x5 = Vector2::new(o.theta_d.tan(), o.phi_d.tan() / o.theta_d.cos());
        let (s, c) = psi.sin_cos();
        let acc_xy = Matrix2::new(c, s, s, -c) * phi_x5 * (o.u_tilde - g.gravity_mps2);
        let acc = Vector3::new(
            acc_xy[0] - delta[0],
            acc_xy[1] - delta[1],
            o.u_tilde - delta[2],
        );
        let psi_acc = o.tau_psi_tilde - delta[3];
        (last_acc, last_psi_acc) = (acc, psi_acc);
        // Exact integration of a constant acceleration over the step.
        pos += vel * dt + acc * (0.5 * dt * dt);
        vel += acc * dt;
        psi += psi_rate * dt + 0.5 * psi_acc * dt * dt;
        psi_rate += psi_acc * dt;
    }
    let mut gap: f64 = 0.0;
    let mut peak: f64 = 0.0;
    for w in outs.windows(3) {
        let (t, o) = w[1];
        if t < check_from {
            continue;
        }
        assert!(!o.tilt_limited && !o.thrust_limited);
        let fd_theta = (w[2].1.theta_d - w[0].1.theta_d) / (2.0 * dt);
        let fd_phi = (w[2].1.phi_d - w[0].1.phi_d) / (2.0 * dt);
        gap = gap
            .max((fd_theta - o.theta_rate_d).abs())
            .max((fd_phi - o.phi_rate_d).abs());
        peak = peak.max(o.theta_rate_d.abs()).max(o.phi_rate_d.abs());
    }
    (gap, peak)
}

#[test]
fn analytic_angle_rates_match_finite_differences_along_closed_loop() {
    // No perturbation, β frozen at 0 = δ: the closed-loop model values are exact, and what is left
    // is the O(dt) effect of holding the inputs over a step (about dt · θ̈d); it halves with dt.
    let (gap1, peak) = closed_loop_rate_gap([0.0; 4], false, 1e-3, 20.0, 26.0, 20.0);
    let (gap2, _) = closed_loop_rate_gap([0.0; 4], false, 2.5e-4, 20.0, 26.0, 20.0);
    eprintln!(
        "exact model: peak {peak:.4} rad/s, gap {gap1:.2e} (dt 1 ms), {gap2:.2e} (dt 0.25 ms)"
    );
    assert!(
        peak > 0.1,
        "the path must exercise the rates (peak {peak} rad/s)"
    );
    assert!(gap2 < 3e-3 * peak, "gap {gap2} rad/s vs peak {peak} rad/s");
    assert!(
        gap2 < 0.4 * gap1,
        "gap must shrink with dt: {gap1} -> {gap2}"
    );
}

#[test]
fn analytic_angle_rates_stay_close_with_perturbation_and_integration() {
    // δ ≠ β while β converges: the model values are approximate, the rates still agree closely
    // once β has caught up with δ.
    let (gap, peak) = closed_loop_rate_gap([0.25, 0.2, 0.5, 3.0], true, 1e-3, 15.0, 45.0, 35.0);
    eprintln!("with δ and β: peak {peak:.4} rad/s, gap {gap:.2e} rad/s (dt 1 ms)");
    assert!(peak > 0.1, "peak {peak}");
    assert!(gap < 0.05 * peak, "gap {gap} rad/s vs peak {peak} rad/s");
}

#[test]
fn measured_accelerations_give_the_true_rates_while_beta_is_still_converging() {
    // Early in the flight β is far from δ, so the model's accelerations are wrong; the measured
    // ones (here exact, one step late) keep the chain-rule rates on the finite difference.
    let delta = [0.25, 0.2, 0.5, 3.0];
    let measured = GroundGains {
        desired_rates: DesiredRates::Measured,
        ..GroundGains::paper()
    };
    let (gap_model, peak) = closed_loop_rate_gap(delta, true, 1e-3, 15.0, 20.0, 15.5);
    let (gap_meas, _) = closed_loop_rate_gap_with(measured, delta, true, 1e-3, 15.0, 20.0, 15.5);
    eprintln!(
        "β converging: model gap {gap_model:.2e}, measured gap {gap_meas:.2e} (peak {peak:.3})"
    );
    assert!(
        gap_meas < 0.2 * gap_model,
        "model {gap_model}, measured {gap_meas}"
    );
}

#[test]
fn differenced_rates_follow_a_ramp_after_the_filter_settles() {
    // A reference that drifts at constant speed gives a slowly moving θd; the dirty derivative must
    // converge to the chain-rule rate within a few τ.
    let tau_s = 0.05;
    let (gap, peak) = closed_loop_rate_gap_with(
        GroundGains {
            desired_rates: DesiredRates::Differenced { tau_s },
            ..GroundGains::paper()
        },
        [0.0; 4],
        false,
        1e-3,
        20.0,
        26.0,
        20.5,
    );
    // The derivative lags by τ, so the gap is about τ·θ̈d: bounded by the peak rate, not by zero.
    eprintln!("differenced τ = {tau_s} s: gap {gap:.3e}, peak {peak:.3}");
    assert!(peak > 0.1 && gap < 0.16 * peak, "gap {gap}, peak {peak}");
}

#[test]
fn desired_rates_are_read_from_the_gains_file_and_checked() {
    let g =
        GroundGains::from_toml_str("desired_rates = { method = \"differenced\", tau_s = 0.05 }")
            .unwrap();
    assert_eq!(g.desired_rates, DesiredRates::Differenced { tau_s: 0.05 });
    let g = GroundGains::from_toml_str("desired_rates = { method = \"measured\" }").unwrap();
    assert_eq!(g.desired_rates, DesiredRates::Measured);
    let e = GroundGains::from_toml_str("desired_rates = { method = \"differenced\", tau_s = 0 }")
        .unwrap_err();
    assert!(e.contains("tau_s"), "{e}");
    assert!(GroundGains::from_toml_str("desired_rates = { method = \"guess\" }").is_err());
}
