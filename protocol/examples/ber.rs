//! Setpoint frames through a bit-error channel: how many arrive, how many are rejected, how many are
//! accepted with wrong content.
//!
//! ```sh
//! cargo run --release -p protocol --example ber -- [FRAMES] [BER] [SEED]   # defaults: 1000000 1e-3 1
//! ```

use std::process::ExitCode;

fn arg<T: std::str::FromStr>(
    args: &[String],
    i: usize,
    name: &str,
    default: T,
) -> Result<T, String> {
    match args.get(i) {
        None => Ok(default),
        Some(s) => s.parse().map_err(|_| format!("invalid {name} {s:?}")),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let parsed = (|| {
        let frames: u64 = arg(&args, 0, "frame count", 1_000_000)?;
        let ber: f64 = arg(&args, 1, "bit-error rate", 1e-3)?;
        let seed: u64 = arg(&args, 2, "seed", 1)?;
        if !(0.0..1.0).contains(&ber) {
            return Err(format!("bit-error rate must be in [0, 1), got {ber}"));
        }
        Ok((frames, ber, seed))
    })();
    let (frames, ber, seed) = match parsed {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: {e}\nusage: ber [FRAMES] [BER] [SEED]");
            return ExitCode::from(2);
        }
    };
    let r = protocol::ber::run(frames, ber, seed);
    let pct = |x: u64| 100.0 * x as f64 / r.sent.max(1) as f64;
    println!(
        "setpoint frames sent        {:>10}  (16 bytes each, BER {ber:e}, seed {seed})",
        r.sent
    );
    println!("bits flipped                {:>10}", r.bits_flipped);
    println!(
        "frames hit by >= 1 error    {:>10}  ({:.3} %)",
        r.corrupted_on_air,
        pct(r.corrupted_on_air)
    );
    println!(
        "arrived with sent content   {:>10}  ({:.3} %)",
        r.arrived,
        pct(r.arrived)
    );
    println!(
        "rejected (never delivered)  {:>10}  ({:.3} %)",
        r.rejected,
        pct(r.rejected)
    );
    println!("accepted with wrong content {:>10}", r.wrong_accepted);
    let s = r.stats;
    println!(
        "decoder: frames {} lost {} crc_errors {} malformed {} resyncs {} bytes_discarded {}",
        s.frames, s.lost, s.crc_errors, s.malformed, s.resyncs, s.bytes_discarded
    );
    ExitCode::SUCCESS
}
