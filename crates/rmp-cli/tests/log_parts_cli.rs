//! The command-line tools take a split run's parts as one: a 6 s run split every 1.5 s
//! (`run.log_split_minutes = 0.025`) into four or five parts (the stop after the 6 s); `rmp log summary` given the first part,
//! a middle part or the run's name sees the whole run (as many cycles as the run reported),
//! `rmp log export --csv` has a row per cycle, `rmp replay` re-runs all parts bit for bit,
//! `rmp plot` draws it, and `rmp log compress` compresses each part in place (and refuses one
//! `-o` for several parts). A user's file named like a part is read alone.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scratch(name: &str) -> PathBuf {
    let base = std::env::var_os("CARGO_TARGET_TMPDIR")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    let dir = base.join(format!("rmp-log-parts-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

fn rmp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args(args)
        .output()
        .expect("run rmp")
}

fn ok(args: &[&str]) -> String {
    let out = rmp(args);
    assert!(
        out.status.success(),
        "rmp {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

#[test]
fn every_tool_reads_a_split_run_from_any_part_or_its_name() {
    let dir = scratch("tools");
    let cfg = dir.join("rmp.toml");
    std::fs::write(&cfg, "[run]\nlog_split_minutes = 0.025\n").expect("config");
    let log = dir.join("run.mcap");
    let report: serde_json::Value = serde_json::from_str(&ok(&[
        "run",
        "--json",
        "--duration",
        "6",
        "--config",
        s(&cfg),
        "--log",
        s(&log),
    ]))
    .expect("run JSON");
    let summary = |given: &Path| -> serde_json::Value {
        serde_json::from_str(&ok(&["log", "summary", "--json", s(given)])).expect("JSON")
    };
    let cycles = summary(&dir.join("run"))["cycles"]
        .as_u64()
        .expect("cycles");
    assert!(cycles >= 600, "a 6 s run at 100 Hz: {cycles} cycles");
    let n_parts = report["log_stats"]["parts"].as_u64().expect("parts") as u32;
    assert!(
        (4..=5).contains(&n_parts),
        "6 s and the stop in 1.5 s parts: {report}"
    );
    let parts: Vec<PathBuf> = (1..=n_parts)
        .map(|n| dir.join(format!("run-{n:04}.mcap")))
        .collect();
    for p in &parts {
        assert!(p.exists(), "{}", p.display());
    }
    assert!(!log.exists(), "a split run has no plain run.mcap");
    assert_eq!(report["log"], s(&parts[0]), "{report}");

    for given in [&parts[0], &parts[1], &parts[3], &log] {
        let sm = summary(given);
        assert_eq!(sm["cycles"].as_u64(), Some(cycles), "{}", given.display());
        assert_eq!(sm["finished"], true);
    }
    // Each part alone holds only its own cycles.
    let alone = rmp_log::read_log(&parts[1]).expect("a part alone");
    assert!(
        alone.status.len() < cycles as usize / 2,
        "{}",
        alone.status.len()
    );

    // The same run unsplit (virtual time: the same cycles) exports as many rows.
    let whole = dir.join("whole.mcap");
    ok(&["run", "--quiet", "--duration", "6", "--log", s(&whole)]);
    assert_eq!(summary(&whole)["cycles"].as_u64(), Some(cycles));
    let rows = |p: &Path| ok(&["log", "export", "--csv", s(p)]).lines().count();
    assert_eq!(rows(&parts[3]), rows(&whole), "a row a cycle, all parts");

    let replay = ok(&["replay", s(&parts[1])]);
    assert!(replay.contains("bit-identical"), "{replay}");

    let png = dir.join("run.png");
    ok(&["plot", s(&parts[0]), "-o", s(&png)]);
    assert!(std::fs::metadata(&png).expect("png").len() > 1000);

    // Compress: each part in place; one -o for four parts is refused.
    let out = rmp(&[
        "log",
        "compress",
        s(&parts[0]),
        "-o",
        s(&dir.join("x.mcap")),
    ]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains(&format!("{n_parts} parts")),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let before: u64 = parts
        .iter()
        .map(|p| std::fs::metadata(p).expect("part").len())
        .sum();
    let text = ok(&["log", "compress", s(&dir.join("run"))]);
    assert_eq!(text.lines().count(), parts.len(), "{text}");
    let after: u64 = parts
        .iter()
        .map(|p| std::fs::metadata(p).expect("part").len())
        .sum();
    assert!(after * 2 < before, "{before} -> {after}");
    assert_eq!(
        summary(&parts[2])["cycles"].as_u64(),
        Some(cycles),
        "compressed parts still one run"
    );

    // The same --log again: refused (the parts exist); with --overwrite, the old parts go.
    let again = [
        "run",
        "--json",
        "--duration",
        "1",
        "--config",
        s(&cfg),
        "--log",
        s(&log),
    ];
    let out = rmp(&again);
    assert!(
        !out.status.success(),
        "an existing split run is not overwritten"
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("earlier run of this name"));
    let mut with_overwrite = again.to_vec();
    with_overwrite.push("--overwrite");
    let report: serde_json::Value = serde_json::from_str(&ok(&with_overwrite)).expect("run JSON");
    let n = report["log_stats"]["parts"].as_u64().expect("parts") as usize;
    let left = std::fs::read_dir(&dir)
        .expect("dir")
        .filter(|e| {
            let name = e.as_ref().expect("entry").file_name();
            let name = name.to_string_lossy();
            name.starts_with("run-") && name.ends_with(".mcap")
        })
        .count();
    assert_eq!(left, n, "only the new run's parts");

    // A user's unsplit log named like a part is itself alone.
    let other = dir.join("notes-2024.mcap");
    ok(&["run", "--quiet", "--duration", "1", "--log", s(&other)]);
    let n = summary(&other)["cycles"].as_u64().expect("cycles");
    assert!((100..200).contains(&n), "{n} cycles");
    let _ = std::fs::remove_dir_all(&dir);
}
