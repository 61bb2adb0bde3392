//! Helpers for the end-to-end tests in `tests/tests/`: find (and if needed build) the three release
//! binaries, run them with their output captured line by line, wait on what they say and do (a line
//! in their output, a file appearing, a process exiting), stop them with signals, read their reports.
//!
//! Nothing here waits on elapsed time as synchronisation: every wait is on an event, with a generous
//! deadline that only turns a hang into a failure with the logs attached.
//!
//! Why the tests build the binaries themselves: a package's integration tests only get
//! `CARGO_BIN_EXE_*` for its *own* binaries, and the daemons live in other packages. `cargo test
//! --workspace --release` builds every workspace binary before running any test, so in CI the build
//! below finds everything fresh and returns at once; run alone (`cargo test -p e2e-tests --release`)
//! it compiles what is missing. Cargo releases its build lock before it runs test executables, so the
//! nested `cargo build` does not deadlock (checked with both invocations; see docs/demo.md).

pub mod python;

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

/// The workspace root (this package lives in `tests/`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// `target/release`, honouring `CARGO_TARGET_DIR`.
pub fn release_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("target"));
    target.join("release")
}

/// Builds the three daemons once per test process and returns the directory holding them
/// (`E2E_BIN_DIR` set: that directory, unbuilt).
pub fn binaries() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        // A directory of prebuilt binaries (for example a known-good build while the tree is being
        // edited) skips the build.
        if let Some(dir) = std::env::var_os("E2E_BIN_DIR") {
            return PathBuf::from(dir);
        }
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let status = Command::new(cargo)
            .current_dir(workspace_root())
            .args([
                "build",
                "--release",
                "-p",
                "ground",
                "-p",
                "onboard",
                "-p",
                "sim-link",
                "--bins",
            ])
            .status()
            .expect("running cargo build for the daemons");
        assert!(status.success(), "cargo build of the daemons failed");
        let dir = release_dir();
        for b in ["ground", "onboard", "sim-link"] {
            assert!(dir.join(b).is_file(), "{} missing after the build", b);
        }
        dir
    })
}

/// Real-time flights share two cores: one at a time.
pub fn flight_lock() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// A fresh, empty output directory for one test, private to this test process: two `cargo test`
/// runs on one machine (two developers, or CI next to a developer) must not read each other's
/// `info.json` and open each other's serial devices.
pub fn out_dir(name: &str) -> PathBuf {
    let d = release_dir()
        .join("e2e-out")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("creating the test output directory");
    d
}

/// What a child has written so far (stdout and stderr interleaved by line), and how many of its two
/// pipes are still open: both closed means it has exited (or closed them, which it never does).
#[derive(Default)]
struct Output {
    text: String,
    open_pipes: usize,
}

/// The output and a condition variable signalled on every line and on every pipe closing.
#[derive(Default)]
struct Shared {
    out: Mutex<Output>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Output> {
        self.out.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A child process whose stdout and stderr are read line by line as they come (kept in memory and,
/// if a log path is given, copied to `<dir>/<name>.log`), killed if dropped while running.
pub struct Proc {
    /// The process.
    pub child: Child,
    /// Its log file (empty path when not logged to a file).
    pub log: PathBuf,
    name: String,
    shared: Arc<Shared>,
    readers: Vec<JoinHandle<()>>,
}

/// Copies one pipe of a child into the shared text (and the log file), line by line, waking waiters.
fn pump_pipe(mut pipe: impl Read, shared: &Shared, log: Option<&Mutex<File>>) {
    let mut r = BufReader::new(&mut pipe);
    let mut line = Vec::new();
    loop {
        line.clear();
        match r.read_until(b'\n', &mut line) {
            Ok(0) | Err(_) => break,
            Ok(_) => {
                if let Some(f) = log {
                    let mut f = f.lock().unwrap_or_else(|p| p.into_inner());
                    let _ = f.write_all(&line);
                }
                let text = strip_ansi(&String::from_utf8_lossy(&line));
                shared.lock().text.push_str(&text);
                shared.changed.notify_all();
            }
        }
    }
    shared.lock().open_pipes -= 1;
    shared.changed.notify_all();
}

/// Drops ANSI colour sequences (`ESC [ ... m`), so that tests match on the words of a log line.
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\x1b' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

impl Proc {
    /// Starts `bin` with `args`, logging to `<dir>/<name>.log`.
    pub fn spawn(bin: &Path, args: &[String], dir: &Path, name: &str) -> Self {
        Self::start(bin, args, Some(dir.join(format!("{name}.log"))), name)
    }

    /// Starts `bin` with `args`; its output is kept in memory and, with `log`, copied to that file.
    pub fn start(bin: &Path, args: &[String], log: Option<PathBuf>, name: &str) -> Self {
        let mut child = Command::new(bin)
            .args(args)
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", bin.display()));
        let file = log
            .as_ref()
            .map(|p| Arc::new(Mutex::new(File::create(p).expect("creating a log file"))));
        let shared = Arc::new(Shared::default());
        shared.lock().open_pipes = 2;
        let stdout = child.stdout.take().expect("stdout piped");
        let stderr = child.stderr.take().expect("stderr piped");
        let (s1, f1) = (shared.clone(), file.clone());
        let (s2, f2) = (shared.clone(), file);
        let readers = vec![
            std::thread::spawn(move || pump_pipe(stdout, &s1, f1.as_deref())),
            std::thread::spawn(move || pump_pipe(stderr, &s2, f2.as_deref())),
        ];
        Self {
            child,
            log: log.unwrap_or_default(),
            name: name.into(),
            shared,
            readers,
        }
    }

    /// Sends a signal.
    pub fn signal(&self, sig: Signal) {
        let _ = kill(Pid::from_raw(self.child.id() as i32), sig);
    }

    /// Waits up to `limit` for the process to exit; `None` if still running. On exit, also waits
    /// for the last of its output (its pipes close when it exits).
    pub fn wait_for(&mut self, limit: Duration) -> Option<ExitStatus> {
        let until = Instant::now() + limit;
        let status = common::process::wait_timeout(&mut self.child, limit).expect("waiting")?;
        let mut out = self.shared.lock();
        while out.open_pipes > 0 {
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            out = self
                .shared
                .changed
                .wait_timeout(out, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        drop(out);
        for r in self.readers.drain(..) {
            let _ = r.join();
        }
        Some(status)
    }

    /// Still running?
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// The output so far (colour codes removed).
    pub fn log_text(&self) -> String {
        self.shared.lock().text.clone()
    }

    /// Length of the output so far: pass it to [`Self::wait_line_after`] to wait for a line that comes
    /// after this point.
    pub fn mark(&self) -> usize {
        self.shared.lock().text.len()
    }

    /// Waits up to `limit` for a line containing `needle` and returns that line. Panics (with the
    /// output) at the deadline or if the process closes its output (exits) first.
    pub fn wait_line(&self, needle: &str, limit: Duration) -> String {
        self.wait_line_after(0, needle, limit)
    }

    /// [`Self::wait_line`] for a line starting at or after byte `from` of the output.
    pub fn wait_line_after(&self, from: usize, needle: &str, limit: Duration) -> String {
        let until = Instant::now() + limit;
        let mut out = self.shared.lock();
        loop {
            let tail = out.text.get(from..).unwrap_or("");
            if let Some(line) = tail.lines().find(|l| l.contains(needle)) {
                return line.to_owned();
            }
            let left = until.saturating_duration_since(Instant::now());
            assert!(
                out.open_pipes > 0,
                "{} exited before printing {needle:?}; output:\n{}",
                self.name,
                out.text
            );
            assert!(
                !left.is_zero(),
                "{} did not print {needle:?} within {limit:?}; output:\n{}",
                self.name,
                out.text
            );
            out = self
                .shared
                .changed
                .wait_timeout(out, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// Name given at spawn.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.running() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Runs a binary to completion (bad-input cases) and returns (exit status, stdout + stderr).
pub fn run_to_end(bin: &Path, args: &[&str], limit: Duration) -> (ExitStatus, String) {
    let args: Vec<String> = args.iter().map(|a| (*a).to_owned()).collect();
    let mut p = Proc::start(bin, &args, None, &bin.display().to_string());
    let status = p.wait_for(limit).unwrap_or_else(|| {
        panic!(
            "{} {:?} did not exit within {limit:?} (a hang on bad input)",
            bin.display(),
            args
        )
    });
    (status, p.log_text())
}

/// The onboard daemon's command line for the simulated vehicle `sim-link serve` described in its
/// `--info-json` (its config file, the vehicle's PTY at 57600 baud, the sim IMU and motors at the
/// motor address), without the link's `--key`/`--insecure`: the caller adds those.
pub fn onboard_sim_args(info: &serde_json::Value) -> Vec<String> {
    let field = |k: &str| {
        info[k]
            .as_str()
            .unwrap_or_else(|| panic!("info.json has no {k}: {info}"))
            .to_owned()
    };
    [
        "--config".to_owned(),
        field("onboard_config"),
        "--serial".to_owned(),
        field("vehicle_tty"),
    ]
    .into_iter()
    .chain(
        [
            "--baud",
            "57600",
            "--imu",
            "sim",
            "--motors",
            "sim",
            "--sim-addr",
        ]
        .map(str::to_owned),
    )
    .chain([field("motor_addr")])
    .collect()
}

/// Runs `sim-link demo ARGS --out OUT --bin-dir <the built binaries> --quiet` to completion (at most
/// 120 s) and returns (exit status, stdout + stderr): the real daemons over PTYs, one flight.
pub fn run_demo(out: &Path, args: &[&str]) -> (ExitStatus, String) {
    let out = out.display().to_string();
    let bins = binaries().display().to_string();
    let mut all = vec!["demo"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--out", &out, "--bin-dir", &bins, "--quiet"]);
    run_to_end(&binaries().join("sim-link"), &all, Duration::from_secs(120))
}

/// Waits for something `owner` produces to appear on disk: re-reads `path` (a short, growing nap
/// between reads; the file appearing or growing is the event) until `check` returns `Some`. Panics at
/// the deadline or if `owner` exits first, with its output.
pub fn wait_file<T>(
    path: &Path,
    owner: &mut Proc,
    limit: Duration,
    mut check: impl FnMut(&str) -> Option<T>,
) -> T {
    let until = Instant::now() + limit;
    let mut nap = Duration::from_millis(1);
    loop {
        if let Ok(text) = std::fs::read_to_string(path)
            && let Some(v) = check(&text)
        {
            return v;
        }
        assert!(
            owner.running(),
            "{} exited before {} was ready; output:\n{}",
            owner.name(),
            path.display(),
            owner.log_text()
        );
        assert!(
            Instant::now() < until,
            "{} not ready within {limit:?}; {} output:\n{}",
            path.display(),
            owner.name(),
            owner.log_text()
        );
        std::thread::sleep(nap);
        nap = (nap * 2).min(Duration::from_millis(20));
    }
}

/// Waits until `path` (written by `owner`) exists and parses as JSON.
pub fn wait_json(path: &Path, owner: &mut Proc, limit: Duration) -> serde_json::Value {
    wait_file(path, owner, limit, |t| serde_json::from_str(t).ok())
}

/// Reads a JSON file.
pub fn read_json(path: &Path) -> serde_json::Value {
    let t =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&t).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

/// A CSV file with a header line, as rows of text fields looked up by column name.
pub struct Csv {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Csv {
    /// Parses CSV text (no quoting: the daemons write none). A last line without its newline (a file
    /// being written) is left out.
    pub fn parse(text: &str) -> Option<Self> {
        let complete = &text[..text.rfind('\n')? + 1];
        let mut lines = complete.lines();
        let header = lines.next()?.split(',').map(str::to_owned).collect();
        let rows = lines
            .map(|l| l.split(',').map(str::to_owned).collect())
            .collect();
        Some(Self { header, rows })
    }

    /// Column index by name.
    pub fn col(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.header))
    }

    /// The rows.
    pub fn rows(&self) -> &[Vec<String>] {
        &self.rows
    }
}

/// `samples.csv` as rows of named columns.
pub struct Samples {
    header: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl Samples {
    /// Loads the file.
    pub fn load(path: &Path) -> Self {
        let text = std::fs::read_to_string(path)
            .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
        let mut lines = text.lines();
        let header = lines
            .next()
            .expect("a header")
            .split(',')
            .map(str::to_owned)
            .collect();
        let rows = lines
            .map(|l| {
                l.split(',')
                    .map(|v| v.parse().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        Self { header, rows }
    }

    /// Column index by name.
    pub fn col(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.header))
    }

    /// Rows with `t_s` in `[a, b)`, as (row) slices.
    pub fn between(&self, a: f64, b: f64) -> Vec<&[f64]> {
        let t = self.col("t_s");
        self.rows
            .iter()
            .filter(|r| r[t] >= a && r[t] < b)
            .map(Vec::as_slice)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ansi_colours_are_stripped() {
        assert_eq!(
            strip_ansi("\x1b[2m2026\x1b[0m \x1b[32m INFO\x1b[0m phase -> flying\n"),
            "2026  INFO phase -> flying\n"
        );
    }

    #[test]
    fn csv_leaves_out_a_line_being_written() {
        let c = Csv::parse("a,b\n1,2\n3,").expect("csv");
        assert_eq!(c.rows(), &[vec!["1".to_owned(), "2".to_owned()]]);
        assert_eq!(c.col("b"), 1);
        assert!(Csv::parse("a,b").is_none());
    }

    #[test]
    fn waits_on_lines_and_on_exit() {
        let sh = Path::new("/bin/sh");
        let args = ["-c", "echo one; echo two >&2; echo one again"].map(str::to_owned);
        let mut p = Proc::start(sh, &args, None, "sh");
        assert_eq!(p.wait_line("two", Duration::from_secs(10)), "two");
        let st = p.wait_for(Duration::from_secs(10)).expect("exited");
        assert!(st.success());
        // Every line is there once the process has exited, stdout and stderr alike.
        let text = p.log_text();
        let after_first = text.find("one").expect("one") + 1;
        assert_eq!(
            p.wait_line_after(after_first, "one", Duration::from_secs(10)),
            "one again"
        );
        assert_eq!(text.lines().count(), 3);
    }
}
