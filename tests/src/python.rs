//! A Python virtualenv with the third-party packages of `tests/python/requirements.txt`, for tests that
//! check this stack against other people's implementations (a NatNet client, pymavlink, the `mcap`
//! reader). The packages come from PyPI, never from a copy written here.
//!
//! Created once under `target/py-venv` (honouring `CARGO_TARGET_DIR`), rebuilt when the requirements file
//! changes, guarded by a file lock so the test binaries that cargo runs one after another, or a developer's
//! parallel `cargo test`, never install into the same venv at once. `.ci/run` calls it ahead of the tests
//! through `cargo test -p e2e-tests --release --test python_venv`, so a missing network or a broken pin
//! fails early with pip's own message.

use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use crate::workspace_root;

/// The requirements file every interoperability test shares.
pub fn requirements() -> PathBuf {
    workspace_root().join("tests/python/requirements.txt")
}

fn venv_dir() -> PathBuf {
    crate::release_dir()
        .parent()
        .expect("target/release has a parent")
        .join("py-venv")
}

/// The venv's `python`, installing the requirements first if needed. Panics with pip's output when the
/// install fails: a test that needs third-party software must not pass without it.
pub fn python() -> &'static Path {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        let dir = venv_dir();
        fs::create_dir_all(dir.parent().expect("venv dir has a parent"))
            .expect("create target dir");
        let lock = File::create(dir.with_extension("lock")).expect("create venv lock file");
        lock.lock().expect("lock the venv");
        let wanted =
            fs::read_to_string(requirements()).expect("read tests/python/requirements.txt");
        let stamp = dir.join("requirements.installed");
        let py = dir.join("bin/python");
        if fs::read_to_string(&stamp).ok().as_deref() != Some(wanted.as_str()) || !py.exists() {
            let _ = fs::remove_dir_all(&dir);
            run(Command::new(python3()).args(["-m", "venv"]).arg(&dir));
            run(Command::new(&py)
                .args([
                    "-m",
                    "pip",
                    "install",
                    "--quiet",
                    "--disable-pip-version-check",
                    "-r",
                ])
                .arg(requirements()));
            fs::write(&stamp, &wanted).expect("write the venv stamp");
        }
        lock.unlock().expect("unlock the venv");
        py
    })
}

fn python3() -> String {
    std::env::var("PYTHON3").unwrap_or_else(|_| "python3".into())
}

fn run(cmd: &mut Command) {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
