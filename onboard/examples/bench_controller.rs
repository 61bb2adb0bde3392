//! Times `AttitudeController::tick` (the 1 kHz pipeline: air law → (14) → mixer → PWM).
//!
//! `cargo run --release -p onboard --example bench_controller`
//!
//! Runs 9 batches of 200 000 ticks over 1024 precomputed setpoint/attitude pairs (so nothing is
//! constant-folded)
//! and prints the per-tick median and spread over the batches. Target: ≤ 5 µs per tick.

use std::hint::black_box;
use std::time::{Duration, Instant};

use onboard::controller::AttitudeController;
use onboard::law::{AirGains, AttitudeSetpoint, AttitudeState};
use onboard::setpoint_hold::HeldSetpoint;
use onboard::vehicle::VehicleParams;

fn main() {
    let params = VehicleParams::paper();
    let mut c = AttitudeController::new(&params, AirGains::paper());
    // The inputs are open loop, so an integrating β3 would wind up and park the mixer in saturation;
    // freeze it to time the normal path (integration itself is two multiply-adds).
    c.air_law_mut().set_integrating(false);
    const N: usize = 200_000;
    let mut per_tick_ns = Vec::new();
    // Inputs are precomputed (1024 distinct, cycled) so only the pipeline is timed.
    let inputs: Vec<(HeldSetpoint, AttitudeState)> = (0..1024)
        .map(|i| {
            let t = i as f64 * 1e-2;
            let sp = HeldSetpoint {
                attitude: AttitudeSetpoint {
                    theta_d: 0.2 * (1.3 * t).sin(),
                    phi_d: 0.2 * (1.7 * t).cos(),
                    theta_rate_d: 0.26 * (1.3 * t).cos(),
                    phi_rate_d: -0.34 * (1.7 * t).sin(),
                    ..Default::default()
                },
                u_tilde: 0.3 * (0.5 * t).sin(),
                tau_psi_tilde: 0.1,
                age: Duration::from_millis(5),
            };
            let att = AttitudeState {
                theta: 0.19 * (1.3 * t).sin(),
                phi: 0.21 * (1.7 * t).cos(),
                theta_rate: 0.25 * (1.3 * t).cos(),
                phi_rate: -0.3 * (1.7 * t).sin(),
                ..Default::default()
            };
            (sp, att)
        })
        .collect();
    let mut sink = 0.0;
    for _batch in 0..9 {
        let start = Instant::now();
        for i in 0..N {
            let (sp, att) = &inputs[i & 1023];
            let out = c.tick(black_box(sp), black_box(att), black_box(1e-3));
            sink += out.duty[0];
        }
        per_tick_ns.push(start.elapsed().as_nanos() as f64 / N as f64);
    }
    black_box(sink);
    per_tick_ns.sort_by(f64::total_cmp);
    println!(
        "AttitudeController::tick: median {:.1} ns, min {:.1} ns, max {:.1} ns over 9 batches of {N}",
        per_tick_ns[4], per_tick_ns[0], per_tick_ns[8]
    );
}
