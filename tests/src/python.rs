//! The Python venv with the independent tools the tests check rmp against (cantools, the `mcap`
//! reader, jsonschema, …), made by `scripts/setup.sh` from `scripts/requirements.txt`.
//!
//! A test that needs one of them calls [`python`]: there is no skip. The README's test command
//! runs the setup first, so a missing venv is a broken set-up and fails the test, loudly.

use std::path::PathBuf;
use std::process::{Command, Output};

/// The workspace root (the folder holding `scripts/`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// Path of the venv's interpreter; panics with the fix when the venv is missing.
pub fn python() -> PathBuf {
    let py = std::env::var_os("RMP_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv/bin/python3"));
    assert!(
        py.exists(),
        "{} not found: run scripts/setup.sh (the README's test command does) or set RMP_PYTHON",
        py.display()
    );
    py
}

/// Runs `python -c SCRIPT ARGS…` in the venv and returns its output (not checked).
pub fn run_script(script: &str, args: &[&std::ffi::OsStr]) -> Output {
    Command::new(python())
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("start the venv's python")
}
