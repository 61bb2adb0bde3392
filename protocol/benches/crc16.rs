//! The hand-written slice-by-8 CRC-16/M17 (`protocol::checksum::crc16`) against the `crc` crate's
//! implementations of the same parameters, side by side in one run: `Table<1>` (bytewise, the crate's
//! default), `Table<16>` (slice-by-16) and `NoTable` (bitwise), on the two lengths that matter: a setpoint
//! frame's 14 checked bytes and the longest CRC-16 frame (30 bytes).
//!
//! ```sh
//! cargo bench -p protocol --bench crc16
//! ```
//! First prints medians of interleaved rounds (all four alternate, so load on a shared machine hits them
//! alike; docs/benchmarks.md quotes these), then runs the criterion groups; their medians are in
//! `target/criterion/crc16_<n>B/<impl>/new/estimates.json` (`median.point_estimate`, ns).

use std::hint::black_box;
use std::time::Duration;

use crc::{CRC_16_M17, Crc, NoTable, Table};
use criterion::{Criterion, criterion_group};
use protocol::checksum::crc16;

const SLICE16: Crc<u16, Table<16>> = Crc::<u16, Table<16>>::new(&CRC_16_M17);
const BYTEWISE: Crc<u16, Table<1>> = Crc::<u16, Table<1>>::new(&CRC_16_M17);
const BITWISE: Crc<u16, NoTable> = Crc::<u16, NoTable>::new(&CRC_16_M17);

/// `protocol::checksum::crc16`: the hand-written slice-by-8.
fn hand_slice8(bytes: &[u8]) -> u16 {
    crc16(bytes)
}

/// A setpoint frame's header + payload (what its CRC covers).
fn setpoint_body() -> Vec<u8> {
    let mut buf = [0u8; protocol::MAX_FRAME_LEN];
    let n = protocol::encode(
        &protocol::Message::Setpoint(protocol::samples::SETPOINT),
        7,
        &mut buf,
    )
    .expect("fits");
    buf[..n - 2].to_vec()
}

/// The longest body CRC-16 covers.
fn long_body() -> Vec<u8> {
    (0..protocol::MAX_CRC16_DATA_LEN as u8)
        .map(|i| i.wrapping_mul(37) ^ 0x5A)
        .collect()
}

fn bench(c: &mut Criterion) {
    let (frame, long) = (setpoint_body(), long_body());
    for data in [&frame[..], &long[..]] {
        let want = crc16(data);
        assert_eq!(SLICE16.checksum(data), want);
        assert_eq!(BYTEWISE.checksum(data), want);
        assert_eq!(BITWISE.checksum(data), want);
        let mut g = c.benchmark_group(format!("crc16_{}B", data.len()));
        g.measurement_time(Duration::from_secs(3));
        g.bench_function("hand_slice8", |b| b.iter(|| hand_slice8(black_box(data))));
        g.bench_function("crc_table16", |b| {
            b.iter(|| SLICE16.checksum(black_box(data)))
        });
        g.bench_function("crc_table1", |b| {
            b.iter(|| BYTEWISE.checksum(black_box(data)))
        });
        g.bench_function("crc_notable", |b| {
            b.iter(|| BITWISE.checksum(black_box(data)))
        });
        g.finish();
    }
}

/// Interleaved rounds: in each round every implementation runs `CALLS` dependent checksums, in a
/// rotating order, so background load on a shared machine hits all of them alike; the medians over
/// the rounds and the median of the per-round ratios are printed.
fn interleaved(name: &str, data: &[u8]) {
    const ROUNDS: usize = 101;
    const CALLS: u32 = 100_000;
    type Impl<'a> = (&'a str, &'a dyn Fn(&[u8]) -> u16);
    let impls: [Impl; 4] = [
        ("hand_slice8", &hand_slice8),
        ("crc_table16", &|d| SLICE16.checksum(d)),
        ("crc_table1", &|d| BYTEWISE.checksum(d)),
        ("crc_notable", &|d| BITWISE.checksum(d)),
    ];
    let mut ns = vec![Vec::with_capacity(ROUNDS); impls.len()];
    for round in 0..ROUNDS {
        for k in 0..impls.len() {
            let i = (k + round) % impls.len();
            let f = impls[i].1;
            // Each call's input depends on the previous result (its first byte), so this is the
            // latency of one checksum, as a receiver sees it, not the throughput of overlapped calls.
            let mut buf = data.to_vec();
            let t0 = std::time::Instant::now();
            let mut acc = 0u16;
            for _ in 0..CALLS {
                buf[0] ^= acc as u8;
                acc = f(black_box(&buf));
            }
            black_box(acc);
            ns[i].push(t0.elapsed().as_secs_f64() * 1e9 / f64::from(CALLS));
        }
    }
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let ratios: Vec<f64> = ns[1].iter().zip(&ns[0]).map(|(t16, h)| t16 / h).collect();
    print!("interleaved {name} ({ROUNDS} rounds x {CALLS} calls), median ns/call:");
    for (i, (label, _)) in impls.iter().enumerate() {
        print!(" {label} {:.2}", median(&ns[i]));
    }
    println!(
        "; crc_table16 / hand_slice8 = {:.3} (median of per-round ratios)",
        median(&ratios)
    );
}

criterion_group!(benches, bench);

fn main() {
    let (frame, long) = (setpoint_body(), long_body());
    interleaved(&format!("crc16_{}B", frame.len()), &frame);
    interleaved(&format!("crc16_{}B", long.len()), &long);
    benches();
    Criterion::default().configure_from_args().final_summary();
}
