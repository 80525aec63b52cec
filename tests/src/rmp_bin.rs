//! The `rmp` binary that the process-level tests (live server, ROS 2 bridge) start.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::OnceLock;

use serde_json::Value;

/// `RMP_BIN` when set, else rmp-cli's debug build in this workspace's target directory (built
/// once per test process; cargo says where the executable is).
pub fn rmp_bin() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        if let Some(p) = std::env::var_os("RMP_BIN") {
            return PathBuf::from(p);
        }
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let out = Command::new(cargo)
            .args([
                "build",
                "-p",
                "rmp-cli",
                "--bin",
                "rmp",
                "--message-format=json",
            ])
            .current_dir(crate::python::workspace_root())
            .stderr(Stdio::inherit())
            .output()
            .expect("run cargo build");
        assert!(out.status.success(), "cargo build -p rmp-cli failed");
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| serde_json::from_str::<Value>(l).ok())
            .filter(|v| v["target"]["name"] == "rmp")
            .find_map(|v| v["executable"].as_str().map(PathBuf::from))
            .expect("cargo reports the rmp executable")
    })
    .clone()
}

/// Whether an `rmp` this process starts may use SCHED_FIFO (root, as in CI, or an RTPRIO limit
/// of at least 10): the suites then give it `--rt-priority` and assert "zero overruns" strictly.
pub fn may_use_fifo() -> bool {
    // SAFETY: plain libc query of this thread's scheduling limits; no pointers kept.
    unsafe {
        let mut rl = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        libc::geteuid() == 0
            || (libc::getrlimit(libc::RLIMIT_RTPRIO, &mut rl) == 0 && rl.rlim_cur >= 10)
    }
}
