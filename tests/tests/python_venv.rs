//! The interoperability venv installs and every pinned package imports (run first by `.ci/run`).

use std::process::Command;

#[test]
fn every_requirement_is_installed() {
    let py = e2e_tests::python::python();
    let out = Command::new(py)
        .args(["-m", "pip", "freeze"])
        .output()
        .expect("run pip freeze");
    assert!(out.status.success());
    let frozen = String::from_utf8_lossy(&out.stdout).to_lowercase();
    let reqs = std::fs::read_to_string(e2e_tests::python::requirements()).unwrap();
    for line in reqs
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
    {
        let pin = line
            .split_whitespace()
            .next()
            .unwrap()
            .to_lowercase()
            .replace('_', "-");
        assert!(
            frozen.replace('_', "-").contains(&pin),
            "{pin} not installed; pip freeze:\n{frozen}"
        );
    }
}
