//! The disk check before a run: `rmp run` warns up front when the free disk in the log
//! directory is less than its logs may still grow under the retention settings, and `rmp
//! doctor`'s `disk.free` says the same, from the same numbers. A nearly full disk is simulated
//! with a quota larger than any disk (`run.log_keep_gb = 1000000`, a petabyte), not by filling
//! one; a tiny quota (1 MB) on the same disk is no warning.

use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let base = std::env::var_os("CARGO_TARGET_TMPDIR")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    let dir = base.join(format!("rmp-log-disk-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// A config logging into `dir/runs` with `log_keep_gb = keep_gb`.
fn config(dir: &Path, keep_gb: &str) -> PathBuf {
    let p = dir.join("rmp.toml");
    let runs = dir.join("runs");
    std::fs::write(
        &p,
        format!(
            "[run]\nlog_dir = {:?}\nlog_keep_gb = {keep_gb}\nlog_split_minutes = 60.0\n",
            runs.display().to_string()
        ),
    )
    .expect("write config");
    p
}

/// `rmp run` for 0.2 s with `cfg`: its stderr.
fn run_stderr(cfg: &Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args(["run", "--quiet", "--duration", "0.2", "--config"])
        .arg(cfg)
        .output()
        .expect("run rmp run");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "rmp run: {stderr}");
    stderr
}

/// `rmp doctor --json`'s `disk.free` check for `cfg`.
fn doctor_disk(cfg: &Path) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args(["doctor", "--json", "--bus", "sim", "--config"])
        .arg(cfg)
        .output()
        .expect("run rmp doctor");
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).expect("doctor JSON");
    r["checks"]
        .as_array()
        .expect("checks")
        .iter()
        .find(|c| c["name"] == "disk.free")
        .cloned()
        .unwrap_or_else(|| panic!("no disk.free in {r}"))
}

#[test]
fn a_disk_smaller_than_the_quota_is_reported_before_the_run_and_by_doctor() {
    let dir = scratch("huge");
    let cfg = config(&dir, "1000000.0");
    let stderr = run_stderr(&cfg);
    let warning = stderr
        .lines()
        .find(|l| l.starts_with("rmp run: warning: disk low in"))
        .unwrap_or_else(|| panic!("no up-front disk warning: {stderr}"));
    assert!(
        warning.contains("before run.log_keep_gb = 1000000.00 deletes old runs"),
        "{warning}"
    );
    // The run itself went on and logged its first part.
    let runs: Vec<String> = std::fs::read_dir(dir.join("runs"))
        .expect("runs")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        runs.len() == 1 && runs[0].ends_with("-0001.mcap"),
        "{runs:?}"
    );
    let disk = doctor_disk(&cfg);
    assert_eq!(disk["level"], "WARN", "{disk}");
    let detail = disk["detail"].as_str().expect("detail");
    // Doctor and the run say the same, from the same numbers.
    let same = "the logs may grow by 1000000.00 GB before run.log_keep_gb = 1000000.00";
    assert!(
        detail.contains(same) && warning.contains(same),
        "{detail} / {warning}"
    );
    assert!(
        disk["fix"]
            .as_str()
            .expect("fix")
            .contains("run.log_keep_gb"),
        "{disk}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_quota_the_disk_holds_is_no_warning() {
    let dir = scratch("tiny");
    let cfg = config(&dir, "0.001");
    let stderr = run_stderr(&cfg);
    assert!(
        !stderr.contains("disk low") && !stderr.contains("disk nearly full"),
        "{stderr}"
    );
    assert_eq!(doctor_disk(&cfg)["level"], "PASS");
    let _ = std::fs::remove_dir_all(&dir);
}
