//! linkdump: decode a captured radio byte stream into readable frames and link statistics.
//!
//! ```text
//! linkdump --hex "A0 10 66 06 ..."   bytes given as hex (spaces, ':', ',', '-' and 0x prefixes allowed)
//! linkdump --hex-file capture.txt    a text file of hex
//! linkdump capture.bin               a raw byte capture ("-" reads standard input)
//! options: --quiet (statistics only)
//! ```
//! Exit status: 0 on success (even if no frame was found), 2 on bad usage or unreadable input.

use std::io::Read;
use std::process::ExitCode;

use protocol::{Decoder, Frame, Message};

const USAGE: &str = "usage: linkdump [--quiet] (--hex HEX | --hex-file FILE | FILE | -)";

enum Source {
    Hex(String),
    HexFile(String),
    Raw(String),
}

fn parse_args(args: &[String]) -> Result<(Source, bool), String> {
    let mut quiet = false;
    let mut source = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let next = match a.as_str() {
            "--quiet" | "-q" => {
                quiet = true;
                continue;
            }
            "--help" | "-h" => return Err(String::new()),
            "--hex" => Source::Hex(it.next().ok_or("--hex needs a hex string")?.clone()),
            "--hex-file" => {
                Source::HexFile(it.next().ok_or("--hex-file needs a file name")?.clone())
            }
            s if s.starts_with("--") => return Err(format!("unknown option {s}")),
            s => Source::Raw(s.to_string()),
        };
        if source.replace(next).is_some() {
            return Err("give exactly one input".into());
        }
    }
    Ok((source.ok_or("no input given")?, quiet))
}

/// Parses hex text: pairs of hex digits, optionally separated by whitespace, ':', ',' or '-',
/// each optionally prefixed by "0x".
fn parse_hex(text: &str) -> Result<Vec<u8>, String> {
    let cleaned = text.replace("0x", " ").replace("0X", " ");
    let mut digits = Vec::new();
    for (i, c) in cleaned.chars().enumerate() {
        match c {
            c if c.is_ascii_hexdigit() => digits.push(c.to_digit(16).expect("hex digit") as u8),
            c if c.is_whitespace() || matches!(c, ':' | ',' | '-') => {
                if digits.len() % 2 == 1 {
                    return Err(format!("odd number of hex digits before position {i}"));
                }
            }
            c => {
                return Err(format!(
                    "invalid character {c:?} at position {i} in hex input"
                ));
            }
        }
    }
    if digits.len() % 2 == 1 {
        return Err("odd number of hex digits".into());
    }
    Ok(digits.chunks(2).map(|p| p[0] << 4 | p[1]).collect())
}

fn read_input(source: &Source) -> Result<Vec<u8>, String> {
    match source {
        Source::Hex(s) => parse_hex(s),
        Source::HexFile(path) => {
            let text =
                std::fs::read_to_string(path).map_err(|e| format!("cannot read {path}: {e}"))?;
            parse_hex(&text).map_err(|e| format!("{path}: {e}"))
        }
        Source::Raw(path) if path == "-" => {
            let mut v = Vec::new();
            std::io::stdin()
                .read_to_end(&mut v)
                .map_err(|e| format!("cannot read standard input: {e}"))?;
            Ok(v)
        }
        Source::Raw(path) => std::fs::read(path).map_err(|e| format!("cannot read {path}: {e}")),
    }
}

fn describe(m: &Message) -> String {
    match m {
        Message::Setpoint(s) => {
            let sat = s.saturated();
            let flag = |i: usize| if sat[i] { "(sat)" } else { "" };
            format!(
                "Setpoint theta_d={:+.5}{} phi_d={:+.5}{} rad, theta_rate_d={:+.4}{} phi_rate_d={:+.4}{} rad/s, \
                 u_tilde={:+.4}{} m/s2, tau_psi_tilde={:+.4}{} rad/s2",
                s.theta_d,
                flag(0),
                s.phi_d,
                flag(1),
                s.theta_rate_d,
                flag(2),
                s.phi_rate_d,
                flag(3),
                s.u_tilde,
                flag(4),
                s.tau_psi_tilde,
                flag(5)
            )
        }
        other => format!("{other:?}"),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (source, quiet) = match parse_args(&args) {
        Ok(v) => v,
        Err(e) if e.is_empty() => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("linkdump: {e}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    let bytes = match read_input(&source) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("linkdump: {e}");
            return ExitCode::from(2);
        }
    };
    let mut d = Decoder::new();
    let mut read = 0usize;
    let show = |f: Frame, end: usize| {
        if !quiet {
            let len = f.message.message_type().frame_len();
            println!(
                "@{:<8} seq {:>3}  {}",
                end.saturating_sub(len),
                f.seq,
                describe(&f.message)
            );
        }
    };
    for &b in &bytes {
        read += 1;
        let mut next = d.push(b);
        while let Some(f) = next {
            show(f, read);
            next = d.poll();
        }
    }
    let s = d.stats();
    println!(
        "{} bytes: frames {}, lost (sequence gaps) {}, crc_errors {}, malformed {}, resyncs {}, \
         bytes_discarded {}, incomplete at end {}",
        bytes.len(),
        s.frames,
        s.lost,
        s.crc_errors,
        s.malformed,
        s.resyncs,
        s.bytes_discarded,
        d.buffered()
    );
    ExitCode::SUCCESS
}
