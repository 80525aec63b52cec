//! `rmp sweep` end to end through the binary: the same spec gives byte-identical folders on
//! 1 and 2 threads, the merge of its three shards is byte-identical to the whole run, and a
//! failed case's `rmp run` command line from the table reproduces that case.

use std::path::{Path, PathBuf};
use std::process::Command;

const RMP: &str = env!("CARGO_BIN_EXE_rmp");

/// Two controllers × pushes that one holds and one does not × two masses × two random
/// COM heights: 16 cases of 4 s.
const SPEC: &str = r#"
seed = 11
controllers = ["lqr-regulator", "lqr-integral"]
mode = "tractor"
duration_s = 4.0
faults = ["impulse@1.5={impulse_n_s}"]
samples = 2

[grid]
impulse_n_s = { values = [12.0, 30.0] }
"sim.robot.pendulum.mass_kg" = { values = [0.9, 1.1], relative = true }

[random]
"sim.robot.pendulum.com_distance_m" = { normal = [1.0, 0.05], relative = true }
"#;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rmp-sweep-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn sweep(dir: &Path, extra: &[&str]) {
    let out = Command::new(RMP)
        .arg("sweep")
        .arg(dir.join("spec.toml"))
        .args(extra)
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rmp sweep {extra:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Every file of `dir`, sorted, with its bytes.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

fn assert_same(a: &Path, b: &Path) {
    let (fa, fb) = (files(a), files(b));
    let names = |f: &[(String, Vec<u8>)]| f.iter().map(|x| x.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&fa), names(&fb), "{} vs {}", a.display(), b.display());
    for ((n, x), (_, y)) in fa.iter().zip(&fb) {
        assert!(
            x == y,
            "{n} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
}

fn setup(name: &str) -> PathBuf {
    let d = tmp(name);
    std::fs::write(d.join("spec.toml"), SPEC).unwrap();
    d
}

#[test]
fn one_or_two_threads_and_three_shards_merged_write_the_same_bytes() {
    let d = setup("threads");
    sweep(&d, &["-q", "--threads", "1", "-o", "one"]);
    sweep(&d, &["-q", "--threads", "2", "-o", "two"]);
    assert_same(&d.join("one"), &d.join("two"));
    for k in 1..=3 {
        sweep(
            &d,
            &[
                "-q",
                "--threads",
                "2",
                "--shard",
                &format!("{k}/3"),
                "-o",
                &format!("s{k}"),
            ],
        );
    }
    let out = Command::new(RMP)
        .args(["sweep", "merge", "s1", "s2", "s3", "-q", "-o", "merged"])
        .current_dir(&d)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_same(&d.join("one"), &d.join("merged"));
    // A shard missing, or given twice, is refused.
    let out = Command::new(RMP)
        .args(["sweep", "merge", "s1", "s2", "s2", "-q", "-o", "bad"])
        .current_dir(&d)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("given twice"));

    // The sweep found both outcomes (else the other checks prove little).
    let table = std::fs::read_to_string(d.join("one/cases.csv")).unwrap();
    assert_eq!(table.lines().count(), 17, "{table}");
    assert!(table.contains(",stood,"), "{table}");
    assert!(table.contains(",fell,"), "{table}");
    for f in [
        "report.json",
        "heatmap-lqr-regulator.svg",
        "heatmap-lqr-regulator.png",
        "pitch-envelope.svg",
    ] {
        assert!(d.join("one").join(f).is_file(), "{f}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("one/report.json")).unwrap()).unwrap();
    let pr = &report["push_recovery"]["lqr-regulator"];
    assert_eq!(pr["max_recovered_impulse_n_s"], 12.0, "{pr}");
    assert_eq!(pr["first_failed_impulse_n_s"], 30.0, "{pr}");
    let _ = std::fs::remove_dir_all(&d);
}

/// Splits a command line of plain words and single-quoted ones (what the sweep writes).
fn shell_words(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut any = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (false, '\'') | (true, '\'') => {
                quoted = !quoted;
                any = true;
            }
            (false, '\\') => {
                if let Some(n) = chars.next() {
                    cur.push(n);
                }
            }
            (false, ' ') => {
                if any || !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
                any = false;
            }
            (_, c) => cur.push(c),
        }
    }
    if any || !cur.is_empty() {
        out.push(cur);
    }
    out
}

#[test]
fn a_failed_cases_command_line_reproduces_it() {
    let d = setup("repro");
    sweep(&d, &["-q", "-o", "out", "--log-failures", "logs"]);
    let table = std::fs::read_to_string(d.join("out/cases.csv")).unwrap();
    let head: Vec<&str> = table.lines().next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (outcome, cause, stop_s, case) = (
        col("outcome"),
        col("cause"),
        col("safe_stop_s"),
        col("case"),
    );
    let mut checked = [0, 0];
    for line in table.lines().skip(1) {
        // the command line is the last field, quoted when it holds a comma
        let (fields, command) = match line.split_once(",\"rmp run") {
            Some((f, c)) => (
                f,
                format!("rmp run{}", c.trim_end_matches('"').replace("\"\"", "\"")),
            ),
            None => {
                let (f, c) = line.rsplit_once(',').unwrap();
                (f, c.to_string())
            }
        };
        let f: Vec<&str> = fields.split(',').collect();
        let failed = f[outcome] != "stood";
        if checked[usize::from(failed)] >= 2 {
            continue;
        }
        checked[usize::from(failed)] += 1;
        let words = shell_words(&command);
        assert_eq!(words[..2], ["rmp", "run"]);
        let out = Command::new(RMP)
            .args(&words[1..])
            .arg("--json")
            .current_dir(&d)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{command}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        if failed {
            assert_eq!(
                j["stop_reason"].as_str().unwrap(),
                format!("fault: {}", f[cause]),
                "{command}"
            );
            assert_eq!(
                j["first_safe_stop_s"].as_f64().unwrap(),
                f[stop_s].parse::<f64>().unwrap(),
                "{command}"
            );
            assert!(
                d.join("logs")
                    .join(format!("case-{}.mcap", f[case]))
                    .is_file()
            );
        } else {
            assert_eq!(j["stop_reason"], "duration end", "{command}");
            assert!(j["first_safe_stop"].is_null(), "{command}");
        }
    }
    assert_eq!(checked, [2, 2], "{table}");
    let _ = std::fs::remove_dir_all(&d);
}

/// `rmp bench sweep` on a spec file: the report's shape and counts (its numbers are timings,
/// judged in the bench's own report, never here), and the ceiling's scratch folder is gone.
#[test]
fn bench_sweep_reports_both_speedups() {
    let dir = tmp("bench");
    std::fs::write(dir.join("spec.toml"), SPEC).unwrap();
    let out = Command::new(RMP)
        .args(["bench", "sweep"])
        .arg(dir.join("spec.toml"))
        .args(["--repeats", "1", "--threads", "2", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rmp bench sweep: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["cases"], 16);
    assert_eq!(r["threads"], 2);
    assert_eq!(r["target_speedup"], 1.8);
    for key in [
        "one_thread_cases_per_s",
        "n_threads_cases_per_s",
        "process_speedups",
    ] {
        let v = r[key].as_array().unwrap_or_else(|| panic!("{key}: {r}"));
        assert_eq!(v.len(), 1, "{key}");
        assert!(
            v.iter().all(|x| x.as_f64().is_some_and(|x| x > 0.0)),
            "{key}: {r}"
        );
    }
    assert!(r["speedup_median"].as_f64().is_some_and(|x| x > 0.0));
    let pid_dirs = std::fs::read_dir(std::env::temp_dir())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with("rmp-bench-sweep-")
        })
        .count();
    assert_eq!(pid_dirs, 0, "the ceiling's scratch folder was left behind");
    let bad = Command::new(RMP)
        .args(["bench", "sweep", "/nonexistent/spec.toml"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("/nonexistent/spec.toml"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
