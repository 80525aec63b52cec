//! Helpers shared by the campaign's areas: the `rmp` binary and a scratch directory.
#![allow(dead_code)]

use std::path::PathBuf;

/// The `rmp` binary under test: `RMP_BIN` when set (a prebuilt `rmp`, as for the HIL suite),
/// otherwise the static release build the HIL harness makes (built once per test process into
/// its own target directory, so it never waits on the running build).
pub fn rmp_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("RMP_BIN") {
        return PathBuf::from(p);
    }
    rmp_tests::hil::build::rmp_binary().unwrap_or_else(|e| panic!("build rmp: {e}"))
}
