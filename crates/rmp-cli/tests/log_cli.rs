//! `rmp log summary|export` and `rmp plot` from the command line, on a synthetic log.

mod log_common;

use std::process::Command;

use log_common::*;
use rmp_cli::log::{LogOptions, LogWriter};

fn rmp(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args(args)
        .output()
        .expect("run rmp")
}

#[test]
fn summary_export_and_plot_from_the_command_line() {
    let dir = scratch_dir("cli");
    let log = dir.join("run.mcap");
    let (mut tx, handle) =
        LogWriter::create(&log, LogOptions::new().with_metadata(metadata())).expect("create");
    send_run(&mut tx, 500);
    drop(tx);
    handle.finish().expect("finish");
    let log_s = log.to_str().expect("utf-8");

    let out = rmp(&["log", "summary", log_s, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(s["cycles"], 500);
    assert_eq!(s["finished"], true);
    assert_eq!(s["dropped_records"], 0);
    assert_eq!(s["channels"]["/rmp/pose"], 500);
    assert!(s["period_s"]["p99"].as_f64().is_some());

    let out = rmp(&["log", "summary", log_s]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("cycles    500"), "{text}");
    assert!(text.contains("jitter"), "{text}");

    let csv = dir.join("run.csv");
    let out = rmp(&[
        "log",
        "export",
        log_s,
        "--csv",
        "-o",
        csv.to_str().expect("utf-8"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).expect("csv");
    assert_eq!(text.lines().count(), 501);
    assert!(text.starts_with("cycle,t_s,x_m,y_m,theta_rad,pitch_rad"));

    // --csv is required (other formats may come later).
    assert!(!rmp(&["log", "export", log_s]).status.success());

    let png = dir.join("run.png");
    let out = rmp(&["plot", log_s, "-o", png.to_str().expect("utf-8")]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(file_len(&png) > 10_000);

    // A file that is not a log is a clear error naming it, not a panic.
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").expect("junk");
    let out = rmp(&["log", "summary", junk.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("junk.mcap") && err.contains("not an MCAP file"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// `rmp run --json | head`: a reader that closed its end before the summary is printed makes
/// `rmp` stop printing, not panic; the exit status is still the run's.
#[test]
fn run_to_a_closed_stdout_exits_normally() {
    use std::process::Stdio;
    let dir = scratch_dir("cli-pipe");
    let log = dir.join("run.mcap");
    for json in [true, false] {
        let mut args = vec![
            "run",
            "--duration",
            "0.5",
            "--log",
            log.to_str().expect("utf-8"),
        ];
        if json {
            args.push("--json");
        }
        let mut child = Command::new(env!("CARGO_BIN_EXE_rmp"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("run rmp");
        // Close the read end at once: every write to stdout fails with EPIPE.
        drop(child.stdout.take());
        let out = child.wait_with_output().expect("wait");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "json={json}: {stderr}");
        assert!(out.status.success(), "json={json}: {stderr}");
    }
}
