#!/bin/sh
# Reruns the lockstep sweeps behind docs/simulator.md: the named profiles over seeds 1-20 and the
# envelope, one knob at a time from `lab` (paper-15, seeds 1-5), then prints every summary table.
# Usage: docs/envelope.sh [OUT_DIR]   (default out/envelope; about 25 s on 2 free cores)
set -eu
OUT=${1:-out/envelope}
cargo build --release -q -p sim-link
S=./target/release/sim-link
$S sweep --scenario paper-15 --scenario paper-18 --profile ideal --profile lab --profile harsh \
    --seeds 1..=20 --no-figures --quiet --out "$OUT/named" > /dev/null
env_sweep() {
    name=$1
    shift
    $S sweep --scenario paper-15 --profile lab --seeds 1..=5 --no-figures --quiet \
        --out "$OUT/$name" "$@" > /dev/null
}
env_sweep latency --grid link.latency_s=0.005,0.05,0.1,0.12,0.15,0.19,0.2
env_sweep motor_lag --grid motor_lag_s=0.02,0.04,0.06,0.08,0.085,0.09,0.1,0.12
env_sweep loss --grid link.loss.independent=0.1,0.3,0.5,0.7
env_sweep bursts --set link.loss.mean=0.1 --grid link.loss.burst_len=2,4,8,16,32
env_sweep mocap_noise --grid mocap.pos_noise_m=0.001,0.002,0.005,0.01
env_sweep mass --grid plant.mass_scale=0.5,0.6,0.7,0.8,1.3,1.6,1.8
env_sweep baud --grid link.baud=4800,9600,19200
for d in named latency motor_lag loss bursts mocap_noise mass baud; do
    echo "### $d"
    echo
    cat "$OUT/$d/summary.md"
    echo
done
