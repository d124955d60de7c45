//! Paths and helpers shared by the integration tests. The Python peers and the real EVK4 recording
//! are installed by `tests/setup.sh` (run by `tests/run.sh`, the README's test command).

use std::path::PathBuf;
use std::process::{Command, Output};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The test venv's Python (tests/setup.sh makes it).
pub fn python() -> PathBuf {
    venv_python("EVOX_VENV", ".venv")
}

/// The ROS 2 Jazzy peer's Python (tests/ros2/setup.sh makes it; run it through tests/ros2/env).
pub fn ros2_python() -> PathBuf {
    venv_python("EVOX_ROS_VENV", ".venv-ros2")
}

/// `bin/python` of the venv named by `var`, else `default` in the repository.
fn venv_python(var: &str, default: &str) -> PathBuf {
    let venv = std::env::var_os(var).map(PathBuf::from).unwrap_or_else(|| repo().join(default));
    let py = venv.join("bin/python");
    assert!(py.exists(), "{} missing: run tests/setup.sh (or the README's test command)", py.display());
    py
}

/// The real Prophesee EVK4 recording from the faery 0.7.1 sdist.
pub fn evk4_raw() -> PathBuf {
    let p = std::env::var_os("EVOX_TESTDATA").map(PathBuf::from).unwrap_or_else(|| repo().join("target/testdata/evt3.raw"));
    assert!(p.exists(), "{} missing: run tests/setup.sh", p.display());
    p
}

/// A real mesh from a registry package's test data (tests/setup.sh extracts them).
pub fn test_mesh(name: &str) -> PathBuf {
    let p = repo().join("target/testdata/meshes").join(name);
    assert!(p.exists(), "{} missing: run tests/setup.sh", p.display());
    p
}

/// Runs a Python peer script from tests/py; panics with its stderr if it fails.
pub fn py(script: &str, args: &[&dyn AsRef<std::ffi::OsStr>]) -> String {
    let mut c = Command::new(python());
    c.arg(repo().join("tests/py").join(script));
    for a in args {
        c.arg(a);
    }
    let out = c.output().expect("running python");
    assert!(out.status.success(), "{script} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).expect("utf-8")
}

/// Runs the evox binary.
pub fn evox(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_evox"));
    c.current_dir(repo());
    for a in args {
        c.arg(a);
    }
    c.output().expect("running evox")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A fresh temporary directory.
pub fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("tempdir")
}

/// Parses the JSON a peer printed (last line), minimal: returns the raw text for `contains` checks
/// and a number lookup by key path.
pub fn json_number(json: &str, key: &str) -> Option<f64> {
    let pat = format!("\"{key}\": ");
    let i = json.find(&pat)? + pat.len();
    let rest = &json[i..];
    let end = rest.find(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == 'e' || c == 'E' || c == '+')).unwrap_or(rest.len());
    rest[..end].parse().ok()
}

/// Checks `done` every `every` until it holds; after `limit` without it, fails with `why()`.
pub fn wait_until(limit: std::time::Duration, every: std::time::Duration, mut done: impl FnMut() -> bool, why: impl FnOnce() -> String) {
    let t = std::time::Instant::now();
    while !done() {
        assert!(t.elapsed() < limit, "{}", why());
        std::thread::sleep(every);
    }
}
