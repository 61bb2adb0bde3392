//! Helpers for the end-to-end tests in `tests/tests/`: find (and if needed build) the three release
//! binaries, run them with logs captured, stop them with signals, read their reports.
//!
//! Why the tests build the binaries themselves: a package's integration tests only get
//! `CARGO_BIN_EXE_*` for its *own* binaries, and the daemons live in other packages. `cargo test
//! --workspace --release` builds every workspace binary before running any test, so in CI the build
//! below finds everything fresh and returns at once; run alone (`cargo test -p e2e-tests --release`)
//! it compiles what is missing. Cargo releases its build lock before it runs test executables, so the
//! nested `cargo build` does not deadlock (checked with both invocations; see docs/demo.md).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Mutex, MutexGuard, OnceLock};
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

/// A child process with its stdout and stderr in `<dir>/<name>.log`, killed if dropped while running.
pub struct Proc {
    /// The process.
    pub child: Child,
    /// Its log file.
    pub log: PathBuf,
    name: String,
}

impl Proc {
    /// Starts `bin` with `args`, logging to `<dir>/<name>.log`.
    pub fn spawn(bin: &Path, args: &[String], dir: &Path, name: &str) -> Self {
        let log = dir.join(format!("{name}.log"));
        let f = File::create(&log).expect("creating a log file");
        let child = Command::new(bin)
            .args(args)
            .stdin(Stdio::null())
            .stdout(f.try_clone().expect("log file"))
            .stderr(f)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", bin.display()));
        Self {
            child,
            log,
            name: name.into(),
        }
    }

    /// Sends a signal.
    pub fn signal(&self, sig: Signal) {
        let _ = kill(Pid::from_raw(self.child.id() as i32), sig);
    }

    /// Waits up to `limit`; `None` if still running.
    pub fn wait_for(&mut self, limit: Duration) -> Option<ExitStatus> {
        let until = Instant::now() + limit;
        loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                return Some(s);
            }
            if Instant::now() > until {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Still running?
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// The log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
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
    let mut child = Command::new(bin)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", bin.display()));
    let until = Instant::now() + limit;
    loop {
        if child.try_wait().expect("try_wait").is_some() {
            break;
        }
        if Instant::now() > until {
            let _ = child.kill();
            panic!(
                "{} {:?} did not exit within {limit:?} (a hang on bad input)",
                bin.display(),
                args
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("output");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status, text)
}

/// Polls until `path` exists and parses as JSON.
pub fn wait_json(path: &Path, limit: Duration) -> serde_json::Value {
    let until = Instant::now() + limit;
    loop {
        if let Ok(t) = std::fs::read_to_string(path)
            && let Ok(v) = serde_json::from_str(&t)
        {
            return v;
        }
        assert!(Instant::now() < until, "{} did not appear", path.display());
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Reads a JSON file.
pub fn read_json(path: &Path) -> serde_json::Value {
    let t =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&t).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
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
