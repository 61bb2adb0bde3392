//! Times one ground-side step: `Reference::sample` (trajectory (15) with 4 derivatives) plus
//! `GroundLaw::update` (law (9) lines 1–4 with the chain-rule angle rates).
//!
//! `cargo run --release -p ground --example bench_ground_law`
//!
//! 9 batches of 200 000 steps along the 100 s mission; prints the per-step median and spread.

use std::hint::black_box;
use std::time::Instant;

use ground::gains::GroundGains;
use ground::law::{GroundLaw, PoseEstimate};
use ground::trajectory::Reference;
use nalgebra::Vector3;

fn main() {
    let reference = Reference::paper15();
    let mut law = GroundLaw::new(GroundGains::paper());
    const N: usize = 200_000;
    let mut sample_ns = Vec::new();
    let mut step_ns = Vec::new();
    let mut sink = 0.0;
    for _ in 0..9 {
        let start = Instant::now();
        for i in 0..N {
            let t = black_box(i as f64 * 5e-4);
            sink += reference.sample(t).x[0];
        }
        sample_ns.push(start.elapsed().as_nanos() as f64 / N as f64);
        let start = Instant::now();
        for i in 0..N {
            let t = i as f64 * 5e-4;
            let r = reference.sample(t);
            // A pose a little off the reference so the tanh terms are not saturated or zero.
            let est = PoseEstimate {
                pos: Vector3::new(r.x[0] + 0.01, r.y[0] - 0.01, r.z[0] + 0.005),
                vel: Vector3::new(r.x[1], r.y[1], r.z[1]),
                psi: 0.01,
                psi_rate: 0.0,
                ..Default::default()
            };
            let out = law.update(black_box(&est), black_box(&r), black_box(0.01));
            sink += out.theta_rate_d;
        }
        step_ns.push(start.elapsed().as_nanos() as f64 / N as f64);
    }
    black_box(sink);
    sample_ns.sort_by(f64::total_cmp);
    step_ns.sort_by(f64::total_cmp);
    println!(
        "Reference::sample: median {:.1} ns (min {:.1}, max {:.1}); sample + GroundLaw::update: median {:.1} ns (min {:.1}, max {:.1}); 9 batches of {N}",
        sample_ns[4], sample_ns[0], sample_ns[8], step_ns[4], step_ns[0], step_ns[8]
    );
}
