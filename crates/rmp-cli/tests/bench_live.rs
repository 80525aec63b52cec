//! `rmp bench realtime --live-clients N --json`, run briefly: the report's shape, and that
//! every run collected what it reports (CPU samples, client messages, latency samples). No
//! timing bounds: speed is the bench's business, not a unit test's.

use std::process::Command;

use serde_json::Value;

fn number(v: &Value, path: &str) -> f64 {
    let mut x = v;
    for key in path.split('.') {
        x = &x[key];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path} is not a number in {v:#}"))
}

fn check_phase(p: &Value, clients: u64, what: &str) {
    assert_eq!(p["clients"].as_u64(), Some(clients), "{what}: clients");
    assert_eq!(
        p["clients_connected"].as_u64(),
        Some(clients),
        "{what}: every client connected: {p:#}"
    );
    // Counts, not timing: a loaded machine running a debug build overruns, skips cycles and
    // may even safe-stop (the plain realtime bench does too), so only "samples were taken"
    // and the bounds no run can break are checked.
    let cycles = number(p, "cycles");
    assert!(cycles > 0.0, "{what}: {cycles} cycles");
    let n = number(p, "loop_cpu_us.count");
    // The armed cycles up to the duration's end (2 s at 100 Hz): some, never more than 200.
    assert!(n > 0.0 && n <= 200.0, "{what}: {n} CPU samples");
    let (median, p99, max) = (
        number(p, "loop_cpu_us.median"),
        number(p, "loop_cpu_us.p99"),
        number(p, "loop_cpu_us.max"),
    );
    assert!(
        0.0 < median && median <= p99 && p99 <= max,
        "{what}: CPU median {median}, p99 {p99}, max {max}"
    );
    let per_client = p["per_client"].as_array().expect("per_client");
    assert_eq!(per_client.len() as u64, clients, "{what}: per_client");
    for (i, c) in per_client.iter().enumerate() {
        assert!(c["error"].is_null(), "{what}: client {i}: {c:#}");
        assert_eq!(c["decode_errors"].as_u64(), Some(0), "{what}: client {i}");
        // Every fixed channel of the log and the live extras (the /control one comes later).
        assert!(number(c, "channels") >= 8.0, "{what}: client {i}: {c:#}");
        // ~10 records a cycle on ~8 channels: far more than one a cycle.
        assert!(number(c, "messages") > cycles, "{what}: client {i}: {c:#}");
    }
}

#[test]
fn a_brief_live_bench_reports_every_figure_with_its_samples() {
    let out = Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args([
            "bench",
            "realtime",
            "--duration",
            "2",
            "--live-clients",
            "2",
            "--json",
        ])
        .output()
        .expect("rmp runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {stderr}", out.status);
    let r: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&out.stdout)));
    assert_eq!(r["clients"].as_u64(), Some(2));
    assert_eq!(number(&r, "duration_s"), 2.0);
    assert!(
        r["loop_cpu_measure"]
            .as_str()
            .is_some_and(|s| s.contains("CPU"))
    );
    check_phase(&r["without_clients"], 0, "without clients");
    check_phase(&r["with_clients"], 2, "with clients");
    let lat = &r["latency"];
    check_phase(&lat["run"], 2, "latency run");
    assert_eq!(lat["run"]["controller"], "external");
    assert_eq!(lat["run"]["mode"], "balance");
    // The differences are the runs' own figures subtracted.
    let d = number(&r, "loop_cpu_median_delta_us");
    let expect = number(&r, "with_clients.loop_cpu_us.median")
        - number(&r, "without_clients.loop_cpu_us.median");
    assert!((d - expect).abs() < 1e-9, "median delta {d} vs {expect}");
    assert_eq!(number(&r, "target_loop_cpu_delta_us"), 2.0);
    assert!((number(&r, "ratio_to_target") - d / 2.0).abs() < 1e-9);
    // Steps 60–110 ms apart from arming to half a second before the end: at least a few.
    let sent = number(lat, "steps_sent");
    let samples = number(lat, "samples");
    assert!(samples >= 2.0, "latency samples: {lat:#}");
    assert_eq!(samples + number(lat, "unmatched"), sent, "{lat:#}");
    let (median, p99, max) = (
        number(lat, "median_ms"),
        number(lat, "p99_ms"),
        number(lat, "max_ms"),
    );
    assert!(
        0.0 < median && median <= p99 && p99 <= max,
        "latency median {median}, p99 {p99}, max {max}"
    );
    assert_eq!(number(lat, "target_p99_ms"), 12.0);
    assert!((number(lat, "ratio_to_target") - p99 / 12.0).abs() < 1e-9);
}

#[test]
fn live_clients_is_refused_with_a_log_path_and_out_of_range() {
    for (args, says) in [
        (
            vec!["--live-clients", "2", "--log", "x.mcap"],
            "not with --live-clients",
        ),
        (vec!["--live-clients", "0"], "must be within 1..=64"),
        (vec!["--live-clients", "65"], "must be within 1..=64"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_rmp"))
            .args(["bench", "realtime", "--duration", "1"])
            .args(&args)
            .output()
            .expect("rmp runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} accepted");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
}
