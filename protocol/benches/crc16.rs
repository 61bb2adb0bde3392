//! The hand-written slice-by-8 CRC-16/M17 (what `protocol::checksum::crc16` was; kept here) against the `crc` crate's
//! implementations of the same parameters, side by side in one run: `Table<1>` (bytewise, the crate's
//! default), `Table<16>` (slice-by-16) and `NoTable` (bitwise), on the two lengths that matter: a setpoint
//! frame's 14 checked bytes and the longest CRC-16 frame (30 bytes). `protocol::checksum::crc16` is now
//! `Table<16>`.
//!
//! ```sh
//! cargo bench -p protocol --bench crc16
//! ```
//! Medians: `target/criterion/crc16_<n>B/<impl>/new/estimates.json` (`median.point_estimate`, ns).

use std::hint::black_box;
use std::time::Duration;

use crc::{CRC_16_M17, Crc, NoTable, Table};
use criterion::{Criterion, criterion_group, criterion_main};
use protocol::checksum::{INIT, POLY as POLY16, crc16};

const SLICE16: Crc<u16, Table<16>> = Crc::<u16, Table<16>>::new(&CRC_16_M17);
const BYTEWISE: Crc<u16, Table<1>> = Crc::<u16, Table<1>>::new(&CRC_16_M17);
const BITWISE: Crc<u16, NoTable> = Crc::<u16, NoTable>::new(&CRC_16_M17);

/// Slice-by-8 tables: `TABLES[k][x]` is the CRC register contribution of byte `x` followed by `k`
/// zero bytes, starting from a zero register. Eight bytes per step shorten the serial dependency
/// chain of the bytewise algorithm, which is what bounds decode time: a 14-byte setpoint body takes
/// three dependent steps (8 + 4 + 2 bytes) instead of fourteen. 4 KiB of tables.
const TABLES: [[u16; 256]; 8] = build_tables();

const fn build_tables() -> [[u16; 256]; 8] {
    let mut t = [[0u16; 256]; 8];
    let mut x = 0;
    while x < 256 {
        let mut reg = (x as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            reg = if reg & 0x8000 != 0 {
                (reg << 1) ^ POLY16
            } else {
                reg << 1
            };
            bit += 1;
        }
        t[0][x] = reg;
        x += 1;
    }
    let mut k = 1;
    while k < 8 {
        let mut x = 0;
        while x < 256 {
            let prev = t[k - 1][x];
            t[k][x] = (prev << 8) ^ t[0][(prev >> 8) as usize];
            x += 1;
        }
        k += 1;
    }
    t
}

/// CRC-16/M17 of `bytes`, slice-by-8 (the version `protocol::checksum` had before it used `crc`).
#[inline]
fn hand_slice8(bytes: &[u8]) -> u16 {
    let t = &TABLES;
    let mut reg = INIT;
    let mut rest = bytes;
    // The register is folded into the first two bytes of each block; after that every byte's
    // contribution is a table lookup independent of the others.
    while let Some((b, tail)) = rest.split_first_chunk::<8>() {
        let c = reg ^ u16::from_be_bytes([b[0], b[1]]);
        reg = t[7][usize::from(c >> 8)]
            ^ t[6][usize::from(c & 0xFF)]
            ^ t[5][usize::from(b[2])]
            ^ t[4][usize::from(b[3])]
            ^ t[3][usize::from(b[4])]
            ^ t[2][usize::from(b[5])]
            ^ t[1][usize::from(b[6])]
            ^ t[0][usize::from(b[7])];
        rest = tail;
    }
    if let Some((b, tail)) = rest.split_first_chunk::<4>() {
        let c = reg ^ u16::from_be_bytes([b[0], b[1]]);
        reg = t[3][usize::from(c >> 8)]
            ^ t[2][usize::from(c & 0xFF)]
            ^ t[1][usize::from(b[2])]
            ^ t[0][usize::from(b[3])];
        rest = tail;
    }
    if let Some((b, tail)) = rest.split_first_chunk::<2>() {
        let c = reg ^ u16::from_be_bytes([b[0], b[1]]);
        reg = t[1][usize::from(c >> 8)] ^ t[0][usize::from(c & 0xFF)];
        rest = tail;
    }
    if let Some(&b) = rest.first() {
        reg = (reg << 8) ^ t[0][usize::from((reg >> 8) as u8 ^ b)];
    }
    reg
}

fn bench(c: &mut Criterion) {
    // A setpoint frame's header + payload, and the longest body CRC-16 covers.
    let frame = {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        let n = protocol::encode(
            &protocol::Message::Setpoint(protocol::samples::SETPOINT),
            7,
            &mut buf,
        )
        .expect("fits");
        buf[..n - 2].to_vec()
    };
    let long: Vec<u8> = (0..protocol::MAX_CRC16_DATA_LEN as u8)
        .map(|i| i.wrapping_mul(37) ^ 0x5A)
        .collect();
    for data in [&frame[..], &long[..]] {
        let want = hand_slice8(data);
        assert_eq!(crc16(data), want);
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

criterion_group!(benches, bench);
criterion_main!(benches);
