//! Static builds of `rmp` and of the HIL test binary, for the VM (and for the host path).
//!
//! The binaries are linked statically (`-C target-feature=+crt-static` on the gnu target) so the
//! initramfs needs no libc, and built into their own target directory (`<target>/hil-static`) so
//! the nested cargo never waits on, or invalidates, the build that is running the tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::Instant;

use super::{MARK, report::tail, target_root, visible, workspace_root};

/// Paths of the statically linked executables.
#[derive(Debug, Clone)]
pub struct Artifacts {
    /// The `rmp` binary (rmp-cli).
    pub rmp: PathBuf,
    /// The `hil` integration-test binary of rmp-tests, when it was asked for.
    pub hil_tests: Option<PathBuf>,
}

/// The target triple the static binaries are built for (the host's architecture, gnu libc).
pub fn triple() -> String {
    format!("{}-unknown-linux-gnu", std::env::consts::ARCH)
}

/// Where the static build goes.
pub fn target_dir() -> PathBuf {
    target_root().join("hil-static")
}

/// Builds (once per process) a static `rmp`.
pub fn rmp_binary() -> Result<PathBuf, String> {
    static RMP: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    RMP.get_or_init(|| static_build(false).map(|a| a.rmp))
        .clone()
}

/// Builds `rmp` and, when `with_tests`, the `hil` test binary, statically, in release mode
/// without debug info. Returns the executables cargo reports.
pub fn static_build(with_tests: bool) -> Result<Artifacts, String> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let ws = workspace_root();
    let mut cmd = Command::new(&cargo);
    cmd.arg("build")
        .arg("--manifest-path")
        .arg(ws.join("Cargo.toml"))
        .args(["--release", "--target", &triple()])
        .args(["--config", "profile.release.debug=false"])
        .args(["--config", "profile.release.strip=true"])
        .args(["-p", "rmp-cli", "--bin", "rmp"]);
    if with_tests {
        cmd.args(["-p", "rmp-tests", "--test", "hil"]);
    }
    cmd.arg("--message-format=json-render-diagnostics")
        .current_dir(&ws)
        .env("CARGO_TARGET_DIR", target_dir())
        .env("CARGO_ENCODED_RUSTFLAGS", "-Ctarget-feature=+crt-static")
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_BUILD_RUSTFLAGS")
        .env_remove("CARGO_BUILD_TARGET")
        .env_remove("CARGO_BUILD_TARGET_DIR")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let started = Instant::now();
    visible(&format!(
        "{MARK} BUILD static rmp{} into {} ...",
        if with_tests { " + hil tests" } else { "" },
        target_dir().display()
    ));
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run {}: {e}", Path::new(&cargo).display()))?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        return Err(format!(
            "static build failed ({}):\n{}",
            out.status,
            tail(&stderr, 60)
        ));
    }
    let mut rmp = None;
    let mut hil_tests = None;
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let Ok(msg) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        if msg["reason"] != "compiler-artifact" {
            continue;
        }
        let Some(exe) = msg["executable"].as_str() else {
            continue;
        };
        let name = msg["target"]["name"].as_str().unwrap_or_default();
        let is_test = msg["profile"]["test"].as_bool().unwrap_or(false);
        match (name, is_test) {
            ("rmp", false) => rmp = Some(PathBuf::from(exe)),
            ("hil", true) => hil_tests = Some(PathBuf::from(exe)),
            _ => {}
        }
    }
    visible(&format!(
        "{MARK} BUILD done in {:.1}s",
        started.elapsed().as_secs_f64()
    ));
    let rmp = rmp.ok_or_else(|| "cargo reported no rmp executable".to_string())?;
    if with_tests && hil_tests.is_none() {
        return Err("cargo reported no hil test executable".to_string());
    }
    Ok(Artifacts { rmp, hil_tests })
}
