//! The I/O side of the authenticated link (`docs/protocol.md` §11.5, `docs/deploy.md`): key files and
//! the persisted counter state. The protocol crate stays I/O-free; both daemons use this.
//!
//! * Key file: 64 hexadecimal digits (256 bits) and a newline, mode 0600. [`generate_key_file`] writes
//!   one from the operating system's RNG; [`load_key`] refuses a file that group or others can read
//!   (or write), and never puts the key into an error message.
//! * State file (`<key file>.<role>.state` unless configured): `key_id`, `tx_reserved`, `rx_highest`,
//!   written atomically. The sender reserves counters in blocks of [`TX_BLOCK`] before using them, so
//!   a crash never leads to a counter used twice.

use std::fmt;
use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::time::Duration;

use protocol::auth::{COUNTER_LIMIT, KEY_LEN};
use protocol::{AuthDecoder, AuthSender, Direction, Key};

/// Counters reserved per state-file write (2²⁰: 5.6 h of a 52 frames/s up-link).
pub const TX_BLOCK: u64 = 1 << 20;
/// How often the receiver's highest accepted counter is written while it changes.
pub const RX_PERSIST_EVERY: Duration = Duration::from_secs(1);
/// Least margin \[frames\] added to the receiver's mark in the periodic writes (see
/// [`LinkAuth::maintain_counters`]).
/// 128: 2.5 s of the up-link's 50 Hz setpoints, 2 Hz heartbeats and 10 Hz command retries.
pub const RX_CRASH_MARGIN_MIN: u64 = 128;

/// Why the link could not be keyed. Messages name the file, never the key.
#[derive(Debug, thiserror::Error)]
pub enum AuthSetupError {
    /// The key file cannot be read.
    #[error("key file {path}: {source}")]
    Read {
        /// The key file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Group or others may read or write the key file.
    #[error(
        "key file {path} has mode {mode:04o}: group or others can access it; \
         run `chmod 600 {path}` (a key others can read is not a secret)"
    )]
    Permissions {
        /// The key file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// Not 64 hexadecimal digits.
    #[error(
        "key file {path} is not a key: expected 64 hexadecimal digits (256 bits) and a newline, \
         as `ground keygen` writes"
    )]
    Format {
        /// The key file.
        path: PathBuf,
    },
    /// The key file exists already (keygen never overwrites).
    #[error("{path} exists already; keygen does not overwrite a key (remove it first)")]
    Exists {
        /// The path.
        path: PathBuf,
    },
    /// Writing the key file failed.
    #[error("writing key file {path}: {source}")]
    Write {
        /// The path.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The operating system's RNG failed.
    #[error("the operating system's random number generator failed: {0}")]
    Rng(String),
    /// The state file is unreadable or corrupt.
    #[error("counter state file {path}: {reason}")]
    State {
        /// The state file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// The `auth` setting of a daemon's config file: `auth = "off"` (unauthenticated, explicitly), or a
/// table `[auth] key_file = "…"` (and optionally `state_file = "…"`). Absent: neither, and the
/// daemon refuses to start until one is chosen (`--key` or `--insecure` on the command line).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum AuthConfig {
    /// Not configured.
    #[default]
    Unset,
    /// `auth = "off"`.
    Off,
    /// `[auth] key_file = …`.
    Key {
        /// The key file (64 hex digits, mode 0600).
        key_file: PathBuf,
        /// The counter state file (default `<key_file>.<role>.state`).
        state_file: Option<PathBuf>,
    },
}

impl<'de> serde::Deserialize<'de> for AuthConfig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Table {
            key_file: PathBuf,
            state_file: Option<PathBuf>,
        }
        #[derive(serde::Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Mode(String),
            Table(Table),
        }
        match Raw::deserialize(d).map_err(|_| {
            serde::de::Error::custom(
                "auth: expected auth = \"off\" or a table [auth] with key_file = \"PATH\" \
                 (and optionally state_file)",
            )
        })? {
            Raw::Mode(m) if m == "off" => Ok(AuthConfig::Off),
            Raw::Mode(m) => Err(serde::de::Error::custom(format!(
                "auth = {m:?}: the only string value is \"off\"; for a keyed link use \
                 [auth] key_file = \"PATH\""
            ))),
            Raw::Table(t) => Ok(AuthConfig::Key {
                key_file: t.key_file,
                state_file: t.state_file,
            }),
        }
    }
}

/// What a daemon runs with, after the config and the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AuthMode {
    /// Unauthenticated version-1 frames, chosen explicitly.
    Insecure,
    /// Authenticated frames only.
    Keyed {
        /// The key file.
        key_file: PathBuf,
        /// The counter state file.
        state_file: PathBuf,
    },
}

/// Combines the config's `auth` with `--key` / `--insecure` (the flags win over the file; both
/// flags together are an error). `role` names the default state file. The error says what to do.
pub fn resolve_auth(
    cfg: &AuthConfig,
    cli_key: Option<&Path>,
    cli_insecure: bool,
    role: &str,
) -> Result<AuthMode, String> {
    let keyed = |key_file: &Path, state_file: Option<&Path>| AuthMode::Keyed {
        key_file: key_file.to_owned(),
        state_file: state_file
            .map(Path::to_owned)
            .unwrap_or_else(|| default_state_file(key_file, role)),
    };
    match (cli_key, cli_insecure, cfg) {
        (Some(_), true, _) => Err("--key and --insecure contradict each other: choose one".into()),
        (Some(k), false, AuthConfig::Key { state_file, .. }) => Ok(keyed(k, state_file.as_deref())),
        (Some(k), false, _) => Ok(keyed(k, None)),
        (None, true, _) | (None, false, AuthConfig::Off) => Ok(AuthMode::Insecure),
        (
            None,
            false,
            AuthConfig::Key {
                key_file,
                state_file,
            },
        ) => Ok(keyed(key_file, state_file.as_deref())),
        (None, false, AuthConfig::Unset) => Err(format!(
            "the radio link is not authenticated unless you say so: pass --key PATH (make a key \
             with `ground keygen PATH`, copy it to both machines, mode 0600) or set [auth] key_file \
             in the config; to run unauthenticated (anyone on the channel can fly or disarm the \
             vehicle) pass --insecure or set auth = \"off\" ({role})"
        )),
    }
}

/// Logs the insecure-link warning at start and then every [`INSECURE_WARN_EVERY`].
#[derive(Debug, Clone, Copy, Default)]
pub struct InsecureWarning {
    next: Option<Duration>,
}

/// Period of the insecure-link warning.
pub const INSECURE_WARN_EVERY: Duration = Duration::from_secs(60);

impl InsecureWarning {
    /// Logs at WARN if due at `now` (the first call always is).
    pub fn poll(&mut self, now: Duration, role: &str) {
        if self.next.is_none_or(|t| now >= t) {
            self.next = Some(now + INSECURE_WARN_EVERY);
            tracing::warn!(
                "{role}: the radio link is UNAUTHENTICATED (--insecure / auth = \"off\"): anyone \
                 on the channel can send setpoints and commands; use --key for flight"
            );
        }
    }
}

/// Writes a new 256-bit key from the OS RNG to `path` (created, never overwritten, mode 0600).
pub fn generate_key_file(path: &Path) -> Result<(), AuthSetupError> {
    let mut key = [0u8; KEY_LEN];
    getrandom::fill(&mut key).map_err(|e| AuthSetupError::Rng(e.to_string()))?;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                AuthSetupError::Exists {
                    path: path.to_owned(),
                }
            } else {
                AuthSetupError::Write {
                    path: path.to_owned(),
                    source: e,
                }
            }
        })?;
    let mut text = String::with_capacity(2 * KEY_LEN + 1);
    for b in key {
        text.push_str(&format!("{b:02x}"));
    }
    text.push('\n');
    let w = f.write_all(text.as_bytes()).and_then(|()| f.sync_all());
    w.map_err(|e| AuthSetupError::Write {
        path: path.to_owned(),
        source: e,
    })
}

/// Reads a key file, refusing one that group or others can access.
pub fn load_key(path: &Path) -> Result<Key, AuthSetupError> {
    let read_err = |e| AuthSetupError::Read {
        path: path.to_owned(),
        source: e,
    };
    let meta = std::fs::metadata(path).map_err(read_err)?;
    let mode = meta.permissions().mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Err(AuthSetupError::Permissions {
            path: path.to_owned(),
            mode,
        });
    }
    let text = std::fs::read(path).map_err(read_err)?;
    parse_key(&text).ok_or_else(|| AuthSetupError::Format {
        path: path.to_owned(),
    })
}

fn parse_key(text: &[u8]) -> Option<Key> {
    let hex = text.strip_suffix(b"\n").unwrap_or(text);
    if hex.len() != 2 * KEY_LEN {
        return None;
    }
    let digit = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    let mut key = [0u8; KEY_LEN];
    for (k, pair) in key.iter_mut().zip(hex.chunks(2)) {
        *k = digit(pair[0])? << 4 | digit(pair[1])?;
    }
    Some(Key::from_bytes(key))
}

/// A public identifier of a key (not the key): the first 8 bytes of HMAC-SHA256(key, "key-id") in
/// hex. Written into the state file so that a new key starts fresh counters.
pub fn key_id(key: &Key) -> String {
    let id = protocol::auth::hmac_sha256(key.expose_bytes(), &[b"quadrotor link key-id"]);
    id[..8].iter().map(|b| format!("{b:02x}")).collect()
}

/// The persisted counters of one daemon for one key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CounterState {
    /// Identifier of the key the counters belong to.
    pub key_id: String,
    /// The sender may use counters below this.
    pub tx_reserved: u64,
    /// Highest counter the receiver accepted.
    pub rx_highest: Option<u64>,
}

impl CounterState {
    fn render(&self) -> String {
        let rx = self
            .rx_highest
            .map_or_else(|| "none".to_owned(), |v| v.to_string());
        format!(
            "# quadrotor link counters: do not edit, do not copy to another machine\n\
             key_id {}\ntx_reserved {}\nrx_highest {rx}\n",
            self.key_id, self.tx_reserved
        )
    }

    fn parse(text: &str) -> Result<Self, String> {
        let (mut id, mut tx, mut rx) = (None, None, None);
        for line in text.lines().map(str::trim) {
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let (k, v) = line
                .split_once(' ')
                .ok_or_else(|| format!("bad line {line:?}"))?;
            let num = |v: &str| {
                v.parse::<u64>()
                    .map_err(|_| format!("{k}: {v:?} is not a number"))
            };
            match k {
                "key_id" => id = Some(v.to_owned()),
                "tx_reserved" => tx = Some(num(v)?),
                "rx_highest" if v == "none" => rx = Some(None),
                "rx_highest" => rx = Some(Some(num(v)?)),
                _ => return Err(format!("unknown key {k:?}")),
            }
        }
        Ok(CounterState {
            key_id: id.ok_or("no key_id")?,
            tx_reserved: tx.ok_or("no tx_reserved")?,
            rx_highest: rx.ok_or("no rx_highest")?,
        })
    }
}

/// Writes `text` to `path` atomically: temporary file in the same directory, fsync, rename.
fn write_atomic(path: &Path, text: &str) -> std::io::Result<()> {
    let tmp = path.with_extension("state.tmp");
    {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && let Ok(d) = std::fs::File::open(dir)
    {
        let _ = d.sync_all();
    }
    Ok(())
}

/// A keyed link's set-up: the key, the state file and what has been persisted.
pub struct LinkAuth {
    key: Key,
    state_path: PathBuf,
    state: CounterState,
    /// The counter the sender starts at.
    tx_start: u64,
    /// True if the state file did not exist or belonged to another key.
    pub fresh: bool,
    last_rx_persist: Option<Duration>,
    /// The receiver's highest accepted counter at the last periodic write.
    rx_at_last_persist: Option<u64>,
}

impl fmt::Debug for LinkAuth {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LinkAuth")
            .field("state_path", &self.state_path)
            .field("state", &self.state)
            .finish_non_exhaustive()
    }
}

/// The default state file of `role` ("ground", "onboard") for `key_file`.
pub fn default_state_file(key_file: &Path, role: &str) -> PathBuf {
    let mut s = key_file.as_os_str().to_owned();
    s.push(format!(".{role}.state"));
    PathBuf::from(s)
}

impl LinkAuth {
    /// Loads the key (permission check), reads the state file and **reserves the first block of
    /// counters on disk** before returning: from here on the sender may send.
    pub fn open(key_file: &Path, state_file: &Path) -> Result<Self, AuthSetupError> {
        let key = load_key(key_file)?;
        let id = key_id(&key);
        let state_err = |reason: String| AuthSetupError::State {
            path: state_file.to_owned(),
            reason,
        };
        let (state, fresh) = match std::fs::read_to_string(state_file) {
            Ok(text) => {
                let s = CounterState::parse(&text).map_err(state_err)?;
                if s.key_id == id {
                    (s, false)
                } else {
                    (
                        CounterState {
                            key_id: id,
                            tx_reserved: 0,
                            rx_highest: None,
                        },
                        true,
                    )
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => (
                CounterState {
                    key_id: id,
                    tx_reserved: 0,
                    rx_highest: None,
                },
                true,
            ),
            Err(e) => return Err(state_err(e.to_string())),
        };
        let tx_start = state.tx_reserved;
        if tx_start >= COUNTER_LIMIT - TX_BLOCK {
            return Err(state_err(
                "the 48-bit counter is used up: generate a new key".into(),
            ));
        }
        let mut me = LinkAuth {
            key,
            state_path: state_file.to_owned(),
            state,
            tx_start,
            fresh,
            last_rx_persist: None,
            rx_at_last_persist: None,
        };
        me.state.tx_reserved = tx_start + TX_BLOCK;
        me.save().map_err(|e| state_err(e.to_string()))?;
        Ok(me)
    }

    fn save(&self) -> std::io::Result<()> {
        write_atomic(&self.state_path, &self.state.render())
    }

    /// The state file.
    pub fn state_path(&self) -> &Path {
        &self.state_path
    }

    /// The persisted state (for logs and tests).
    pub fn state(&self) -> &CounterState {
        &self.state
    }

    /// The sender for frames travelling `dir`, starting at the persisted mark, limited to the
    /// reservation just written.
    pub fn sender(&self, dir: Direction) -> AuthSender {
        AuthSender::new(&self.key, dir, self.tx_start, self.state.tx_reserved)
    }

    /// The keyed stream decoder for frames travelling `dir`, refusing every counter at or below the
    /// persisted highest.
    pub fn decoder(&self, dir: Direction) -> AuthDecoder {
        AuthDecoder::new(&self.key, dir, self.state.rx_highest)
    }

    /// Call periodically (and with `force` at exit): extends the sender's reservation when half of it
    /// is used, and persists the receiver's highest counter every [`RX_PERSIST_EVERY`] while it
    /// changes. On a write error the reservation is not extended: the sender stops at its limit
    /// rather than reuse a counter.
    ///
    /// The periodic writes persist the highest counter **plus a margin**: twice the frames accepted
    /// between the two previous writes, at least [`RX_CRASH_MARGIN_MIN`]. A daemon killed between
    /// two writes (no exit write) has accepted fewer frames than that since the last one, so after
    /// its restart every frame it had accepted is still refused as a replay. The cost: the
    /// restarted daemon also refuses (as replays) the next genuine frames up to the mark, about
    /// 2.5 s of the up-link, while the restarted vehicle is disarmed anyway. The exit write
    /// (`force`) persists the exact value, so a clean restart refuses nothing genuine.
    pub fn maintain(
        &mut self,
        sender: Option<&mut AuthSender>,
        rx_highest: Option<u64>,
        now: Duration,
        force: bool,
    ) -> std::io::Result<()> {
        let tx = sender
            .as_ref()
            .map(|s| (s.next_counter(), s.reserved_until()));
        let (new_limit, r) = self.maintain_counters(tx, rx_highest, now, force);
        if let (Some(limit), Some(s)) = (new_limit, sender) {
            s.extend_reservation(limit);
        }
        r
    }

    /// [`LinkAuth::maintain`] for a sender owned by another thread: `tx` is its (next counter,
    /// reservation); returns the new reservation to hand to it, if one was persisted.
    pub fn maintain_counters(
        &mut self,
        tx: Option<(u64, u64)>,
        rx_highest: Option<u64>,
        now: Duration,
        force: bool,
    ) -> (Option<u64>, std::io::Result<()>) {
        let mut new_limit = None;
        if let Some((next, limit)) = tx
            && next + TX_BLOCK / 2 >= limit
            && limit < COUNTER_LIMIT
        {
            let new = (limit + TX_BLOCK).min(COUNTER_LIMIT);
            let old = self.state.tx_reserved;
            self.state.tx_reserved = new;
            if let Err(e) = self.save() {
                self.state.tx_reserved = old;
                return (None, Err(e));
            }
            new_limit = Some(new);
        }
        let due = force
            || self
                .last_rx_persist
                .is_none_or(|t| now.saturating_sub(t) >= RX_PERSIST_EVERY);
        if let Some(h) = rx_highest
            && due
            && (force || rx_highest != self.rx_at_last_persist)
        {
            let mark = if force {
                // Exact: nothing above it was accepted.
                h
            } else {
                let since = h.saturating_sub(self.rx_at_last_persist.unwrap_or(h));
                let m = (h + (2 * since).max(RX_CRASH_MARGIN_MIN)).min(COUNTER_LIMIT - 1);
                m.max(self.state.rx_highest.unwrap_or(0))
            };
            let old = self.state.rx_highest;
            self.state.rx_highest = Some(mark);
            self.last_rx_persist = Some(now);
            self.rx_at_last_persist = rx_highest;
            if let Err(e) = self.save() {
                self.state.rx_highest = old;
                return (new_limit, Err(e));
            }
        }
        (new_limit, Ok(()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{MAX_FRAME_LEN, samples::MESSAGES};

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("link-auth-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    #[test]
    fn keygen_writes_a_private_key_that_loads_and_never_overwrites() {
        let d = dir("keygen");
        let p = d.join("link.key");
        generate_key_file(&p).expect("keygen");
        let mode = std::fs::metadata(&p).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        let text = std::fs::read_to_string(&p).expect("read");
        assert_eq!(text.len(), 65);
        let k = load_key(&p).expect("loads");
        assert_eq!(format!("{k:?}"), "Key(<redacted>)");
        assert!(matches!(
            generate_key_file(&p),
            Err(AuthSetupError::Exists { .. })
        ));
        // Two keys differ (the RNG is not constant).
        let p2 = d.join("other.key");
        generate_key_file(&p2).expect("keygen");
        assert_ne!(std::fs::read(&p).unwrap(), std::fs::read(&p2).unwrap());
    }

    #[test]
    fn a_key_readable_by_others_is_refused_without_showing_it() {
        let d = dir("perm");
        let p = d.join("link.key");
        generate_key_file(&p).expect("keygen");
        let hex = std::fs::read_to_string(&p).unwrap();
        for mode in [0o640, 0o604, 0o620, 0o644] {
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
            let e = load_key(&p).expect_err("refused").to_string();
            assert!(e.contains("chmod 600") && e.contains("link.key"), "{e}");
            assert!(!e.contains(hex.trim()) && !e.contains(&hex[..16]), "{e}");
        }
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o400)).unwrap();
        load_key(&p).expect("0400 is fine");
        std::fs::write(d.join("bad.key"), "not a key\n").unwrap();
        std::fs::set_permissions(d.join("bad.key"), std::fs::Permissions::from_mode(0o600))
            .unwrap();
        let e = load_key(&d.join("bad.key"))
            .expect_err("format")
            .to_string();
        assert!(e.contains("64 hexadecimal digits"), "{e}");
    }

    #[test]
    fn counters_survive_restarts_without_reuse_and_replays_stay_refused() {
        let d = dir("state");
        let key = d.join("link.key");
        generate_key_file(&key).expect("keygen");
        let st = default_state_file(&key, "ground");
        assert!(st.display().to_string().ends_with("link.key.ground.state"));
        let dirn = Direction::GroundToVehicle;
        let mut buf = [0u8; MAX_FRAME_LEN];

        // Session 1: send 10 frames, receive them on a "vehicle" with its own state file.
        let g = LinkAuth::open(&key, &st).expect("open");
        assert!(g.fresh);
        assert_eq!(g.state().tx_reserved, TX_BLOCK);
        let mut tx = g.sender(dirn);
        let vst = default_state_file(&key, "onboard");
        let mut v = LinkAuth::open(&key, &vst).expect("open");
        let mut rx = v.decoder(dirn);
        let mut recorded = Vec::new();
        for _ in 0..10 {
            let n = tx.encode_next(&MESSAGES[0], &mut buf).expect("encode");
            recorded.push(buf[..n].to_vec());
            rx.feed(&buf[..n], |_| {});
        }
        assert_eq!(rx.stats().frames, 10);
        v.maintain(None, rx.receiver().highest(), Duration::ZERO, true)
            .expect("persist");
        drop((g, v));

        // Restart both (the ground "crashed": nothing persisted after open).
        let g = LinkAuth::open(&key, &st).expect("reopen");
        assert!(!g.fresh);
        let mut tx = g.sender(dirn);
        assert_eq!(
            tx.next_counter(),
            TX_BLOCK,
            "starts past everything reserved"
        );
        let v = LinkAuth::open(&key, &vst).expect("reopen");
        let mut rx = v.decoder(dirn);
        for f in &recorded {
            rx.feed(f, |_| panic!("a replay after restart was accepted"));
        }
        assert_eq!((rx.stats().replays, rx.stats().frames), (10, 0));
        let n = tx.encode_next(&MESSAGES[0], &mut buf).expect("encode");
        let mut got = 0;
        rx.feed(&buf[..n], |_| got += 1);
        assert_eq!(got, 1);
        // The ground and the vehicle state files name no key bytes.
        let text = std::fs::read_to_string(&st).unwrap();
        let hex = std::fs::read_to_string(&key).unwrap();
        assert!(!text.contains(&hex[..16]), "{text}");
    }

    #[test]
    fn auth_setting_from_config_and_flags() {
        #[derive(serde::Deserialize)]
        struct C {
            #[serde(default)]
            auth: AuthConfig,
        }
        let p = |t: &str| toml::from_str::<C>(t).map(|c| c.auth);
        assert_eq!(p("").unwrap(), AuthConfig::Unset);
        assert_eq!(p("auth = \"off\"").unwrap(), AuthConfig::Off);
        assert_eq!(
            p("[auth]\nkey_file = \"/etc/q/link.key\"").unwrap(),
            AuthConfig::Key {
                key_file: "/etc/q/link.key".into(),
                state_file: None
            }
        );
        assert!(p("auth = \"on\"").is_err());
        assert!(p("[auth]\nkey = \"abc\"").is_err());
        let e = resolve_auth(&AuthConfig::Unset, None, false, "ground").unwrap_err();
        assert!(e.contains("--key") && e.contains("--insecure"), "{e}");
        assert_eq!(
            resolve_auth(&AuthConfig::Off, None, false, "ground"),
            Ok(AuthMode::Insecure)
        );
        assert_eq!(
            resolve_auth(&AuthConfig::Unset, Some(Path::new("k")), false, "onboard"),
            Ok(AuthMode::Keyed {
                key_file: "k".into(),
                state_file: "k.onboard.state".into()
            })
        );
        assert!(resolve_auth(&AuthConfig::Unset, Some(Path::new("k")), true, "x").is_err());
    }

    /// A session recorded ground → vehicle: `n` frames from `tx`.
    fn record(tx: &mut AuthSender, n: usize) -> Vec<Vec<u8>> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        (0..n)
            .map(|i| {
                let k = tx
                    .encode_next(&MESSAGES[i % MESSAGES.len()], &mut buf)
                    .expect("encode");
                buf[..k].to_vec()
            })
            .collect()
    }

    /// Every frame of a session re-sent after a restart of either side, in order and shuffled:
    /// 0 accepted, all counted as replays; the vehicle killed (no exit write) between two periodic
    /// writes included.
    #[test]
    fn replays_after_a_restart_of_either_daemon_or_a_crash_are_all_refused() {
        let d = dir("crash");
        let key = d.join("link.key");
        generate_key_file(&key).expect("keygen");
        let (gst, vst) = (
            default_state_file(&key, "ground"),
            default_state_file(&key, "onboard"),
        );
        let dirn = Direction::GroundToVehicle;
        let g = LinkAuth::open(&key, &gst).expect("open");
        let mut tx = g.sender(dirn);
        let mut v = LinkAuth::open(&key, &vst).expect("open");
        let mut rx = v.decoder(dirn);
        let mut flight = record(&mut tx, 100);
        for f in &flight {
            rx.feed(f, |_| {});
        }
        // The periodic write at 100 frames, then 60 more, then the vehicle is killed (no exit write).
        v.maintain(None, rx.receiver().highest(), Duration::from_secs(1), false)
            .expect("persist");
        assert_eq!(v.state().rx_highest, Some(99 + RX_CRASH_MARGIN_MIN));
        let more = record(&mut tx, 60);
        for f in &more {
            rx.feed(f, |_| {});
        }
        assert_eq!(rx.stats().frames, 160);
        flight.extend(more);
        drop((v, rx));
        // Shuffled: the permutation i -> 37 i mod 160 (37 is prime to 160).
        let shuffled: Vec<Vec<u8>> = (0..flight.len())
            .map(|i| flight[i * 37 % flight.len()].clone())
            .collect();

        // Vehicle restarted: the whole flight, in order and shuffled, refused.
        let v = LinkAuth::open(&key, &vst).expect("reopen");
        let mut rx = v.decoder(dirn);
        for f in flight.iter().chain(&shuffled) {
            rx.feed(f, |_| {
                panic!("a frame of the flight was accepted after the crash")
            });
        }
        assert_eq!((rx.stats().frames, rx.stats().replays), (0, 320));
        // The ground, still running, goes on: frames up to the margin are refused, then accepted.
        let live = record(&mut tx, 80);
        let mut got = 0;
        for f in &live {
            rx.feed(f, |_| got += 1);
        }
        assert_eq!(got, 160 + 80 - (100 + RX_CRASH_MARGIN_MIN) as usize);

        // Ground restarted too: it starts past its reservation, the old flight stays refused and
        // its new frames are accepted.
        drop(g);
        let g = LinkAuth::open(&key, &gst).expect("reopen");
        let mut tx = g.sender(dirn);
        assert_eq!(tx.next_counter(), TX_BLOCK);
        let before = rx.stats().frames;
        for f in &shuffled {
            rx.feed(f, |_| panic!("replay accepted after the ground restarted"));
        }
        for f in record(&mut tx, 10) {
            rx.feed(&f, |_| {});
        }
        assert_eq!(rx.stats().frames, before + 10);
        // A clean exit writes the exact mark: a clean restart refuses nothing genuine.
        let mut v = v;
        v.maintain(None, rx.receiver().highest(), Duration::from_secs(9), true)
            .expect("exit write");
        assert_eq!(v.state().rx_highest, rx.receiver().highest());
    }

    /// A state file that cannot be written: at start the daemon refuses to run (the error names
    /// the file); in flight the reservation is not extended, so the sender stops at the end of the
    /// block already on disk (never reusing a counter), and resumes once a write succeeds.
    #[test]
    fn a_failing_state_write_stops_the_sender_at_its_reservation() {
        let d = dir("wfail");
        let key = d.join("link.key");
        generate_key_file(&key).expect("keygen");
        // At start: the state path is a directory (fails even for root).
        let bad = d.join("state-is-a-dir");
        std::fs::create_dir_all(&bad).expect("dir");
        let e = LinkAuth::open(&key, &bad).expect_err("refused").to_string();
        assert!(
            e.contains("counter state file") && e.contains("state-is-a-dir"),
            "{e}"
        );

        // In flight: the state directory disappears (a lost mount).
        let sd = d.join("state");
        std::fs::create_dir_all(&sd).expect("dir");
        let st = sd.join("onboard.state");
        let mut a = LinkAuth::open(&key, &st).expect("open");
        let k = load_key(&key).expect("key");
        let mut tx = AuthSender::new(&k, Direction::VehicleToGround, TX_BLOCK - 3, TX_BLOCK);
        std::fs::remove_dir_all(&sd).expect("rm");
        let err = a
            .maintain(Some(&mut tx), None, Duration::ZERO, false)
            .expect_err("the write fails");
        assert_eq!(err.kind(), std::io::ErrorKind::NotFound);
        assert_eq!(tx.reserved_until(), TX_BLOCK, "not extended");
        assert_eq!(a.state().tx_reserved, TX_BLOCK, "memory matches the disk");
        let mut buf = [0u8; MAX_FRAME_LEN];
        for _ in 0..3 {
            tx.encode_next(&MESSAGES[1], &mut buf)
                .expect("within the reservation");
        }
        assert_eq!(
            tx.encode_next(&MESSAGES[1], &mut buf),
            Err(protocol::EncodeError::CounterExhausted)
        );
        assert_eq!(tx.next_counter(), TX_BLOCK);
        // The receiver's mark is not advanced in memory either.
        assert!(a.maintain(None, Some(5), Duration::ZERO, true).is_err());
        assert_eq!(a.state().rx_highest, None);
        // The directory is back: the next write extends and the sender goes on.
        std::fs::create_dir_all(&sd).expect("dir");
        a.maintain(Some(&mut tx), None, Duration::ZERO, false)
            .expect("write");
        assert_eq!(tx.reserved_until(), 2 * TX_BLOCK);
        tx.encode_next(&MESSAGES[1], &mut buf).expect("sends again");
    }

    #[test]
    fn the_reservation_is_extended_before_it_runs_out() {
        let d = dir("extend");
        let key = d.join("k");
        generate_key_file(&key).expect("keygen");
        let st = d.join("k.state");
        let mut a = LinkAuth::open(&key, &st).expect("open");
        let mut tx = AuthSender::new(
            &load_key(&key).unwrap(),
            Direction::VehicleToGround,
            TX_BLOCK / 2,
            TX_BLOCK,
        );
        a.maintain(Some(&mut tx), None, Duration::ZERO, false)
            .expect("extend");
        assert_eq!(tx.reserved_until(), 2 * TX_BLOCK);
        assert_eq!(a.state().tx_reserved, 2 * TX_BLOCK);
        let back = std::fs::read_to_string(&st).unwrap();
        assert!(
            back.contains(&format!("tx_reserved {}", 2 * TX_BLOCK)),
            "{back}"
        );
    }
}
