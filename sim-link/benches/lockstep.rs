//! Lockstep speed: `cargo bench -p sim-link --bench lockstep`.
//!
//! Prints medians over several runs, measured side by side in one process:
//! the plant's 1 ms RK4 step alone [ns/step] (one per 1 kHz tick), and whole 100 s flights [ms] (no recording,
//! as `fly` without `--out`). Plain `main` (harness = false) so the flight numbers are wall
//! times of exactly what the CLI does, not a statistical model of them.

use std::hint::black_box;
use std::time::Instant;

use ground::scenario::Scenario;
use nalgebra::Vector3;
use sim_link::lockstep::{FlightConfig, fly_paper};
use sim_link::plant::{BodyWrench, DisturbanceWrench, RigidBody, RigidBodyParams, RigidState};
use sim_link::profile::Profile;

/// CPU time of this thread [s]: on a shared machine, wall time also counts the time
/// other processes held the core; this does not.
fn thread_cpu_s() -> f64 {
    let ts = nix::time::clock_gettime(nix::time::ClockId::CLOCK_THREAD_CPUTIME_ID)
        .expect("clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    ts.tv_sec() as f64 + ts.tv_nsec() as f64 * 1e-9
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// (wall, thread CPU) nanoseconds per plant step.
fn plant_step_ns(steps: u32) -> (f64, f64) {
    let p = RigidBodyParams::paper();
    let mut s = RigidState::at_rest(Vector3::new(0.0, 0.0, -1.0), 0.0);
    s.omega = Vector3::new(0.3, -0.2, 0.1);
    let mut body = RigidBody::new(p, s);
    let input = BodyWrench {
        thrust: p.mass * p.gravity,
        torque: Vector3::new(1e-4, -1e-4, 0.0),
    };
    let dist = DisturbanceWrench {
        force: Vector3::new(0.1, 0.1, 0.3),
        torque: Vector3::new(0.0, 0.0, 0.02),
    };
    let start = Instant::now();
    let cpu = thread_cpu_s();
    for _ in 0..steps {
        body.step(black_box(&input), black_box(&dist), 1e-3);
    }
    black_box(body.state());
    let per = 1e9 / f64::from(steps);
    (
        start.elapsed().as_secs_f64() * per,
        (thread_cpu_s() - cpu) * per,
    )
}

/// (wall, thread CPU) milliseconds for one flight.
fn flight_ms(scenario: &Scenario, profile: Profile) -> (f64, f64) {
    let cfg = FlightConfig::paper(scenario.clone(), profile, 1, false);
    let start = Instant::now();
    let cpu = thread_cpu_s();
    let r = fly_paper(black_box(&cfg));
    let cpu_ms = (thread_cpu_s() - cpu) * 1e3;
    let ms = start.elapsed().as_secs_f64() * 1e3;
    assert!(!r.metrics.crashed);
    (ms, cpu_ms)
}

fn medians(runs: usize, mut f: impl FnMut() -> (f64, f64)) -> (f64, f64) {
    let (wall, cpu): (Vec<f64>, Vec<f64>) = (0..runs).map(|_| f()).unzip();
    (median(wall), median(cpu))
}

fn main() {
    // `cargo test --benches` runs this with `--test`-style flags; keep that quick.
    let quick = std::env::args().any(|a| a == "--test" || a == "--list");
    let runs = if quick { 1 } else { 9 };
    let steps = if quick { 10_000 } else { 1_000_000 };

    let (step, step_cpu) = medians(runs, || plant_step_ns(steps));
    println!(
        "plant RK4 step (1 ms)          median wall {step:7.1} ns/step  thread CPU {step_cpu:7.1} ns/step  ({runs} runs x {steps} steps)"
    );
    if quick {
        return;
    }
    for (name, profile) in [
        ("paper-18", Profile::IDEAL),
        ("paper-18", Profile::LAB),
        ("paper-15", Profile::IDEAL),
    ] {
        let scenario = Scenario::load(name).expect("built-in scenario");
        flight_ms(&scenario, profile); // warm-up
        let (ms, cpu) = medians(runs, || flight_ms(&scenario, profile));
        println!(
            "100 s {name} {:<5} flight   median wall {ms:7.1} ms       thread CPU {cpu:7.1} ms       ({:.0}x real time by CPU, {runs} runs)",
            profile.name,
            100_000.0 / cpu
        );
    }
}
