use nalgebra::{Matrix2, Vector2, Vector3};

use super::*;
use crate::trajectory::Reference;

fn hover_ref(z: f64, psi: f64) -> RefSample {
    RefSample {
        x: [0.0; 5],
        y: [0.0; 5],
        z: [z, 0.0, 0.0, 0.0, 0.0],
        psi: [psi, 0.0, 0.0, 0.0, 0.0],
    }
}

/// Model (5) with a perfect attitude loop (x5 = x5d) under a constant perturbation δ = [δx, δy, δz, δψ]
/// [m/s², rad/s²]; returns the law's outputs at every step and the final state.
struct Model {
    pos: Vector3<f64>,
    vel: Vector3<f64>,
    psi: f64,
    psi_rate: f64,
}

impl Model {
    fn est(&self) -> PoseEstimate {
        PoseEstimate {
            pos: self.pos,
            vel: self.vel,
            psi: self.psi,
            psi_rate: self.psi_rate,
            ..PoseEstimate::default()
        }
    }

    fn step(&mut self, o: &GroundOutput, delta: [f64; 4], dt: f64) {
        let g = PidGroundGains::tuned().gravity_mps2;
        let phi_x5 = Vector2::new(o.theta_d.tan(), o.phi_d.tan() / o.theta_d.cos());
        let (s, c) = self.psi.sin_cos();
        let acc_xy = Matrix2::new(c, s, s, -c) * phi_x5 * (o.u_tilde - g);
        let acc = Vector3::new(
            acc_xy[0] - delta[0],
            acc_xy[1] - delta[1],
            o.u_tilde - delta[2],
        );
        let psi_acc = o.tau_psi_tilde - delta[3];
        self.pos += self.vel * dt + acc * (0.5 * dt * dt);
        self.vel += acc * dt;
        self.psi += self.psi_rate * dt + 0.5 * psi_acc * dt * dt;
        self.psi_rate += psi_acc * dt;
    }
}

#[test]
fn on_the_reference_at_hover_everything_is_zero() {
    let mut law = PidGroundLaw::new(PidGroundGains::tuned());
    let est = PoseEstimate {
        pos: Vector3::new(0.0, 0.0, -1.0),
        ..Default::default()
    };
    let o = law.update(&est, &hover_ref(-1.0, 0.0), 0.01);
    assert_eq!(
        [
            o.theta_d,
            o.phi_d,
            o.theta_rate_d,
            o.phi_rate_d,
            o.u_tilde,
            o.tau_psi_tilde
        ],
        [0.0; 6]
    );
    assert!(!o.tilt_limited && !o.thrust_limited);
}

#[test]
fn signs_follow_ned_and_the_tilt_map() {
    let mut law = PidGroundLaw::new(PidGroundGains::tuned());
    // Vehicle 0.1 m below (z larger) and 0.1 m behind (x smaller) the reference, heading 0.
    let est = PoseEstimate {
        pos: Vector3::new(-0.1, 0.0, -0.9),
        ..Default::default()
    };
    let o = law.update(&est, &hover_ref(-1.0, 0.0), 0.01);
    assert!(o.u_tilde < 0.0, "climb needs upward (negative) ũ: {o:?}");
    // ẍ = (ũ − g) tan θ: forward needs θ < 0 (nose down) in this convention.
    assert!(o.theta_d < 0.0 && o.phi_d.abs() < 1e-12, "{o:?}");
    // Yaw error +0.2 rad → positive yaw acceleration.
    let o = law.update(
        &PoseEstimate { psi: -0.2, ..est },
        &hover_ref(-1.0, 0.0),
        0.01,
    );
    assert!(o.tau_psi_tilde > 0.0);
}

#[test]
fn integrators_converge_to_a_constant_perturbation() {
    let delta = [0.25, -0.2, 0.5, 1.0];
    let dt = 0.01;
    let mut law = PidGroundLaw::new(PidGroundGains::tuned());
    let mut m = Model {
        pos: Vector3::new(0.3, -0.2, -0.8),
        vel: Vector3::zeros(),
        psi: 0.3,
        psi_rate: 0.0,
    };
    let r = hover_ref(-1.0, 0.0);
    for _ in 0..3000 {
        let o = law.update(&m.est(), &r, dt);
        m.step(&o, delta, dt);
    }
    let o = law.update(&m.est(), &r, dt);
    let err = (m.pos - Vector3::new(0.0, 0.0, -1.0)).norm();
    println!("after 30 s: |e| {err:.2e} m, I {:?} {:?}", o.beta2, o.beta1);
    assert!(err < 1e-4, "position error {err}");
    assert!(m.psi.abs() < 1e-4);
    for (got, want) in [o.beta2[0], o.beta2[1], o.beta1[0], o.beta1[1]]
        .into_iter()
        .zip(delta)
    {
        assert!((got - want).abs() < 1e-3, "integrator {got} vs δ {want}");
    }
}

#[test]
fn feed_forward_rates_are_the_derivative_of_the_tilt_on_the_reference() {
    // Started exactly on trajectory (15) with the exact model, the errors stay near zero, so the
    // feed-forward rates must equal the tilt's time derivative. Without the D term: PX4's D acts on
    // the measured acceleration, so it pulls a_sp off the reference's acceleration on purpose.
    let dt = 1e-3;
    let reference = Reference::paper15();
    let gains = PidGroundGains {
        vel_d: [0.0; 3],
        ..PidGroundGains::tuned()
    };
    let mut law = PidGroundLaw::new(gains);
    let r0 = reference.sample(40.0);
    let mut m = Model {
        pos: Vector3::new(r0.x[0], r0.y[0], r0.z[0]),
        vel: Vector3::new(r0.x[1], r0.y[1], r0.z[1]),
        psi: r0.psi[0],
        psi_rate: r0.psi[1],
    };
    let mut outs = Vec::new();
    for k in 0..4000 {
        let o = law.update(&m.est(), &reference.sample(40.0 + k as f64 * dt), dt);
        m.step(&o, [0.0; 4], dt);
        outs.push(o);
    }
    let (mut gap, mut peak) = (0.0f64, 0.0f64);
    for w in outs.windows(3) {
        let fd = (w[2].phi_d - w[0].phi_d) / (2.0 * dt);
        let fd_t = (w[2].theta_d - w[0].theta_d) / (2.0 * dt);
        gap = gap
            .max((fd - w[1].phi_rate_d).abs())
            .max((fd_t - w[1].theta_rate_d).abs());
        peak = peak.max(w[1].phi_rate_d.abs());
    }
    println!("feed-forward tilt rate: peak {peak:.3} rad/s, gap {gap:.2e} rad/s");
    assert!(peak > 0.5, "trajectory (15) turns: {peak}");
    assert!(gap < 0.01 * peak, "gap {gap} of {peak}");
    // Off: zero rates.
    let mut off = PidGroundLaw::new(PidGroundGains {
        tilt_rate_ff: 0.0,
        ..PidGroundGains::tuned()
    });
    let o = off.update(&m.est(), &reference.sample(44.0), dt);
    assert_eq!([o.theta_rate_d, o.phi_rate_d], [0.0, 0.0]);
}

#[test]
fn integrators_are_bounded_and_freeze_when_told() {
    let g = PidGroundGains::tuned();
    let mut law = PidGroundLaw::new(g);
    let est = PoseEstimate {
        pos: Vector3::new(0.0, 0.0, -1.0),
        vel: Vector3::new(-0.5, 0.5, 0.0),
        ..Default::default()
    };
    for _ in 0..100_000 {
        law.update(&est, &hover_ref(-1.0, 0.0), 0.01);
    }
    let i = law.velocity_integral();
    assert_eq!(
        [i[0].abs(), i[1].abs()],
        [g.vel_i_limit[0], g.vel_i_limit[1]]
    );
    law.reset();
    law.set_integrating(false);
    law.update(&est, &hover_ref(-1.0, 0.0), 0.01);
    law.update(&est, &hover_ref(-1.0, 0.0), 0.01);
    assert_eq!(law.velocity_integral(), [0.0; 3]);
    // Non-finite input: finite, safe outputs and untouched state.
    law.set_integrating(true);
    let bad = PoseEstimate {
        pos: Vector3::new(f64::NAN, 0.0, 0.0),
        ..est
    };
    let o = law.update(&bad, &hover_ref(-1.0, 0.0), 0.01);
    assert!(o.theta_d.is_finite() && o.u_tilde.is_finite() && o.tilt_limited);
    assert!(law.velocity_integral().iter().all(|x| x.is_finite()));
}
