//! linkdump: decode a captured radio byte stream into readable frames and link statistics.
//!
//! ```text
//! linkdump --hex "A0 10 66 06 ..."   bytes given as hex (spaces, ':', ',', '-' and 0x prefixes allowed)
//! linkdump --hex-file capture.txt    a text file of hex
//! linkdump capture.bin               a raw byte capture ("-" reads standard input)
//! options: --quiet (statistics only)
//!          --key FILE (verify the tags of authenticated frames with this key file)
//! ```
//! Both protocol versions are decoded. An authenticated (version-2) frame shows its counter (the
//! low 32 bits on the wire and, with `--key`, the full 48-bit value it verified at) and its tag;
//! with `--key` each one is judged as a receiver in each direction would: `ok` (new counter),
//! `replay` (genuine tag, counter already seen or too old) or `BAD TAG` (valid in neither
//! direction). The key is never printed. Exit status: 0 on success (even if no frame was found),
//! 2 on bad usage, an unreadable input or an unusable key file.

use std::io::Read;
use std::process::ExitCode;

use protocol::auth::{self, AuthError, AuthReceiver, Direction, KEY_LEN, Key};
use protocol::{DecodeError, Frame, Message, MessageType, decode_frame};

const USAGE: &str =
    "usage: linkdump [--quiet] [--key FILE] (--hex HEX | --hex-file FILE | FILE | -)";

enum Source {
    Hex(String),
    HexFile(String),
    Raw(String),
}

struct Opts {
    source: Source,
    quiet: bool,
    key: Option<String>,
}

fn parse_args(args: &[String]) -> Result<Opts, String> {
    let mut quiet = false;
    let mut key = None;
    let mut source = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let next = match a.as_str() {
            "--quiet" | "-q" => {
                quiet = true;
                continue;
            }
            "--key" => {
                key = Some(it.next().ok_or("--key needs a key file")?.clone());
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
    Ok(Opts {
        source: source.ok_or("no input given")?,
        quiet,
        key,
    })
}

/// Reads a key file as the daemons do (64 hex digits and a newline, no group/other access); errors
/// name the file, never its contents.
fn load_key(path: &str) -> Result<Key, String> {
    use std::os::unix::fs::PermissionsExt;
    let meta = std::fs::metadata(path).map_err(|e| format!("key file {path}: {e}"))?;
    let mode = meta.permissions().mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Err(format!(
            "key file {path} has mode {mode:04o}: group or others can access it; run `chmod 600 {path}`"
        ));
    }
    let text = std::fs::read(path).map_err(|e| format!("key file {path}: {e}"))?;
    let hex = text.strip_suffix(b"\n").unwrap_or(&text);
    let digit = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    let mut key = [0u8; KEY_LEN];
    if hex.len() != 2 * KEY_LEN {
        return Err(format!(
            "key file {path} is not a key: expected 64 hexadecimal digits"
        ));
    }
    for (k, pair) in key.iter_mut().zip(hex.chunks(2)) {
        *k = match (digit(pair[0]), digit(pair[1])) {
            (Some(a), Some(b)) => a << 4 | b,
            _ => {
                return Err(format!(
                    "key file {path} is not a key: expected 64 hexadecimal digits"
                ));
            }
        };
    }
    Ok(Key::from_bytes(key))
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
    let opts = match parse_args(&args) {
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
    let bytes = match read_input(&opts.source) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("linkdump: {e}");
            return ExitCode::from(2);
        }
    };
    let key = match opts.key.as_deref().map(load_key).transpose() {
        Ok(k) => k,
        Err(e) => {
            eprintln!("linkdump: {e}");
            return ExitCode::from(2);
        }
    };
    let mut dump = Dump::new(key.as_ref(), opts.quiet);
    dump.run(&bytes);
    dump.summary(bytes.len());
    ExitCode::SUCCESS
}

/// Searches per direction for the high 16 bits of the counter (not on the wire) while no frame of
/// that direction has verified yet: a capture that starts mid-session (counters above 2³²) is
/// verified from its first frame on. 65 536 tags per search (about 15 ms), at most
/// [`MAX_SEARCHES`] per direction so that a capture of forgeries stays quick.
fn find_epoch(
    key: &Key,
    rx: &mut [AuthReceiver; 2],
    searches: &mut [u32; 2],
    cand: &[u8],
) -> Option<(usize, u64)> {
    let dirs = [Direction::GroundToVehicle, Direction::VehicleToGround];
    for i in 0..2 {
        if rx[i].highest().is_some() || searches[i] >= MAX_SEARCHES {
            continue;
        }
        searches[i] += 1;
        for hi in 0..1u64 << 16 {
            let probe = AuthReceiver::new(key, dirs[i], Some(hi << 32));
            if let Some(c) = probe.verify(cand) {
                // A receiver just below it, so that this frame is judged new.
                rx[i] = AuthReceiver::new(key, dirs[i], c.checked_sub(1));
                return Some((i, c));
            }
        }
    }
    None
}

/// Counter searches per direction (see [`find_epoch`]).
const MAX_SEARCHES: u32 = 8;

/// Counts of a dump.
#[derive(Default)]
struct Counts {
    frames: u64,
    lost: u64,
    crc_errors: u64,
    malformed: u64,
    resyncs: u64,
    discarded: u64,
    incomplete: usize,
    v2: u64,
    verified: u64,
    replays: u64,
    bad_tags: u64,
}

/// A capture scanned at every byte offset, as the daemons' decoders do.
struct Dump {
    /// One receiver per direction (ground → vehicle, vehicle → ground), with `--key`.
    rx: Option<[AuthReceiver; 2]>,
    key: Option<Key>,
    /// Searches of the counter's high 16 bits made per direction (before a frame verified).
    searches: [u32; 2],
    quiet: bool,
    last_seq: Option<u8>,
    in_sync: bool,
    c: Counts,
}

impl Dump {
    fn new(key: Option<&Key>, quiet: bool) -> Self {
        Self {
            rx: key.map(|k| {
                [
                    AuthReceiver::new(k, Direction::GroundToVehicle, None),
                    AuthReceiver::new(k, Direction::VehicleToGround, None),
                ]
            }),
            key: key.cloned(),
            searches: [0; 2],
            quiet,
            last_seq: None,
            in_sync: true,
            c: Counts::default(),
        }
    }

    fn run(&mut self, bytes: &[u8]) {
        let mut at = 0;
        while at < bytes.len() {
            let Some(need) = auth::any_frame_len(bytes[at]) else {
                self.skip(&mut at);
                continue;
            };
            let Some(cand) = bytes.get(at..at + need) else {
                self.c.incomplete = bytes.len() - at;
                return;
            };
            let ok = if MessageType::from_header(cand[0]).is_some() {
                self.v1(at, cand)
            } else {
                self.v2(at, cand)
            };
            if ok {
                if !self.in_sync {
                    self.c.resyncs += 1;
                    self.in_sync = true;
                }
                at += need;
            } else {
                self.skip(&mut at);
            }
        }
    }

    fn skip(&mut self, at: &mut usize) {
        self.c.discarded += 1;
        self.in_sync = false;
        *at += 1;
    }

    fn fail(&mut self, e: DecodeError) -> bool {
        match e {
            DecodeError::Malformed => self.c.malformed += 1,
            _ => self.c.crc_errors += 1,
        }
        false
    }

    fn v1(&mut self, at: usize, cand: &[u8]) -> bool {
        match decode_frame(cand) {
            Ok((f, _)) => {
                self.c.frames += 1;
                if let Some(prev) = self.last_seq {
                    let d = f.seq.wrapping_sub(prev);
                    if (1..=128).contains(&d) {
                        self.c.lost += u64::from(d - 1);
                    }
                }
                self.last_seq = Some(f.seq);
                self.show_v1(at, f);
                true
            }
            Err(e) => self.fail(e),
        }
    }

    fn show_v1(&self, at: usize, f: Frame) {
        if !self.quiet {
            println!("@{at:<8} seq {:>3}  {}", f.seq, describe(&f.message));
        }
    }

    fn v2(&mut self, at: usize, cand: &[u8]) -> bool {
        let u = match auth::inspect(cand) {
            Ok((u, _)) => u,
            Err(e) => return self.fail(e),
        };
        self.c.frames += 1;
        self.c.v2 += 1;
        let tag: String = u.tag.iter().map(|b| format!("{b:02x}")).collect();
        let verdict = match &mut self.rx {
            None => "not verified (no --key)".to_owned(),
            Some(rx) => {
                let mut found = (0..2).find_map(|i| rx[i].verify(cand).map(|c| (i, c)));
                if found.is_none()
                    && let Some(k) = &self.key
                {
                    found = find_epoch(k, rx, &mut self.searches, cand);
                }
                match found {
                    None => {
                        self.c.bad_tags += 1;
                        "BAD TAG".to_owned()
                    }
                    Some((i, counter)) => {
                        let dir = ["ground->vehicle", "vehicle->ground"][i];
                        self.c.verified += 1;
                        match rx[i].check(cand) {
                            Ok(_) => format!("ok {dir} counter {counter}"),
                            Err(AuthError::Replay) => {
                                self.c.replays += 1;
                                format!("replay {dir} counter {counter}")
                            }
                            Err(e) => format!("{e:?} {dir} counter {counter}"),
                        }
                    }
                }
            }
        };
        if !self.quiet {
            println!(
                "@{at:<8} v2 ctr {:#010x} tag {tag} {verdict}  {}",
                u.counter_low,
                describe(&u.message)
            );
        }
        true
    }

    fn summary(&self, n: usize) {
        let c = &self.c;
        println!(
            "{n} bytes: frames {}, lost (sequence gaps) {}, crc_errors {}, malformed {}, resyncs {}, \
             bytes_discarded {}, incomplete at end {}",
            c.frames, c.lost, c.crc_errors, c.malformed, c.resyncs, c.discarded, c.incomplete
        );
        if c.v2 > 0 || self.rx.is_some() {
            let how = if self.rx.is_some() {
                format!(
                    "tag verified {}, of them replays {}, bad tags {}",
                    c.verified, c.replays, c.bad_tags
                )
            } else {
                "tags not verified (no --key)".to_owned()
            };
            println!("authenticated frames {}: {how}", c.v2);
        }
    }
}
