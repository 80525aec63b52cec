//! A long run's log split into parts (`run.log_split_mb`, `run.log_split_minutes`) is the
//! unsplit log, record for record, and each part is a complete MCAP file that reads alone.
//!
//! One 6-minute virtual-time run of the real executor on the simulator feeds three log
//! writers the same records (a sink on the first writer's publisher hands every record to
//! the other two): unsplit, split by size, split by time. Then:
//!
//! - rmp's own reader: the first part, a middle part and the run's name all name the same
//!   parts ([`rmp_log::parts::run_parts`]); [`rmp_log::read_run`] of the run split by time
//!   gives the unsplit log's records, every one, in order; each part of the run split by size
//!   read alone ([`rmp_log::read_log`]) is finished, undamaged, carries the run metadata, holds
//!   whole cycles only (none in two parts), and the parts joined are the unsplit records.
//! - the independent reader: the Python `mcap` reader with every CRC checked reads each part
//!   alone (its summary: statistics, channels, schemas; its `rmp.run` and `rmp.part` metadata)
//!   and the messages of the parts in order, on every channel but the writer's own
//!   `/log/stats`, are the unsplit file's: same topics, log and publish times and bytes.

use std::path::{Path, PathBuf};
use std::process::Command;

use rmp_cli::cmd::run::{build_control, build_sim};
use rmp_cli::config::Config;
use rmp_log::{LogData, LogOptions, LogRecord, LogSender, LogSplit, LogWriter, RunMetadata, Sink};
use rmp_runtime::bus::sim::SimBus;
use rmp_runtime::clock::VirtualClock;
use rmp_runtime::executor::{Executor, RunSignals};

/// Robot time of the run, s (6 minutes: a 30-minute run with 30 MB and 7-minute parts took
/// 151 s of CI's time for the same checks; sizes and counts scale with it).
const RUN_S: f64 = 360.0;
/// The size split, bytes.
const PART_BYTES: u64 = 6_000_000;
/// The time split: 84 s (parts 0-84, 84-168, 168-252, 252-336, 336-360 s).
const PART_NS: u64 = 84 * 1_000_000_000;

/// Hands every record the first writer gets to the other writers too.
struct Tee(Vec<LogSender>);

impl Sink for Tee {
    fn record(&mut self, record: &LogRecord) {
        for s in &mut self.0 {
            assert!(s.send_or_wait(*record), "a tee'd writer refused a record");
        }
    }
}

fn python() -> PathBuf {
    std::env::var_os("RMP_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python3")
        })
}

fn scratch() -> PathBuf {
    let base = std::env::var_os("CARGO_TARGET_TMPDIR")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    let dir = base.join(format!("rmp-log-split-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for sub in ["whole", "size", "time"] {
        std::fs::create_dir_all(dir.join(sub)).expect("scratch dir");
    }
    dir
}

fn options(split: LogSplit) -> LogOptions {
    let mut meta = RunMetadata::for_this_build();
    meta.controller = "oriolo-tracker".into();
    let mut o = LogOptions::new()
        .with_sync_on_flush(false)
        .with_metadata(meta)
        .with_split(split);
    o.queue_capacity = 1 << 15;
    o
}

/// Runs the default configuration for [`RUN_S`] in virtual time into the three logs.
fn record(whole: &Path, by_size: &Path, by_time: &Path) -> u64 {
    let mut cfg = Config::default();
    cfg.run.duration_s = RUN_S;
    cfg.validate(None, None).expect("valid config");
    let (control, supervisor) = build_control(&cfg).expect("control");
    let (mut log, whole_h) = LogWriter::create(whole, options(LogSplit::default())).expect("log");
    let (size_tx, size_h) = LogWriter::create(
        by_size,
        options(LogSplit {
            max_bytes: PART_BYTES,
            max_duration_ns: 0,
        }),
    )
    .expect("log by size");
    let (time_tx, time_h) = LogWriter::create(
        by_time,
        options(LogSplit {
            max_bytes: 0,
            max_duration_ns: PART_NS,
        }),
    )
    .expect("log by time");
    log.attach_sink(Tee(vec![size_tx, time_tx]));
    let signals = RunSignals::new();
    let mut exec = Executor::new(
        SimBus::new(build_sim(&cfg).expect("sim")),
        VirtualClock::new(),
        cfg.platform().expect("platform"),
        control,
        supervisor,
        Some(log),
        cfg.executor.clone(),
        signals,
    );
    let report = exec.run(Some(cfg.run.duration_s));
    drop(exec.take_log());
    let w = whole_h.finish().expect("whole log");
    let s = size_h.finish().expect("log by size");
    let t = time_h.finish().expect("log by time");
    eprintln!(
        "{} cycles; unsplit {:.1} MB; by size {} parts, {:.1} MB, longest split {:.2} ms; by time {} parts, {:.1} MB, longest split {:.2} ms",
        report.cycles,
        w.bytes as f64 / 1e6,
        s.parts,
        s.bytes as f64 / 1e6,
        s.split_ns_max as f64 / 1e6,
        t.parts,
        t.bytes as f64 / 1e6,
        t.split_ns_max as f64 / 1e6
    );
    assert_eq!(w.dropped + s.dropped + t.dropped, 0, "records dropped");
    assert_eq!((w.written, w.parts), (s.written, 1), "whole vs by size");
    assert_eq!(s.written, t.written, "by size vs by time");
    assert!(s.parts >= 3, "by size: {} parts", s.parts);
    assert_eq!(t.parts, 5, "by time");
    report.cycles
}

fn files_in(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("dir")
        .map(|e| e.expect("entry").path())
        .collect();
    v.sort();
    v
}

/// The first and last cycle of any record in `d`.
fn cycle_span(d: &LogData) -> (u64, u64) {
    let cycles: Vec<u64> = (d.status.iter().map(|r| r.cycle))
        .chain(d.pose.iter().map(|r| r.cycle))
        .chain(d.command.iter().map(|r| r.cycle))
        .chain(d.signals.iter().map(|r| r.cycle))
        .chain(d.timing.iter().map(|r| r.cycle))
        .chain(d.can_rx.iter().map(|r| r.cycle))
        .chain(d.can_tx.iter().map(|r| r.cycle))
        .chain(d.sim_truth.iter().map(|r| r.cycle))
        .chain(d.events.iter().map(|r| r.cycle))
        .collect();
    let min = cycles.iter().min().copied().expect("a part has records");
    let max = cycles.iter().max().copied().expect("a part has records");
    (min, max)
}

/// `a` and `b` hold the same records in the same order (compared by their `Debug` text, in
/// which a NaN equals itself and -0.0 differs from 0.0; the first difference is reported).
fn same_list<T: std::fmt::Debug>(a: &[T], b: &[T], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: number of records");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let (x, y) = (format!("{x:?}"), format!("{y:?}"));
        assert!(x == y, "{what}, record {i}: {x} != {y}");
    }
}

/// The records of `a` and `b` are the same, every kind, in order.
fn same_records(a: &LogData, b: &LogData, what: &str) {
    same_list(&a.status, &b.status, &format!("{what}: /rmp/status"));
    same_list(&a.pose, &b.pose, &format!("{what}: /rmp/pose"));
    same_list(&a.command, &b.command, &format!("{what}: /rmp/command"));
    same_list(&a.signals, &b.signals, &format!("{what}: /control/*"));
    same_list(&a.timing, &b.timing, &format!("{what}: /executor/timing"));
    same_list(&a.events, &b.events, &format!("{what}: /events"));
    same_list(&a.can_rx, &b.can_rx, &format!("{what}: /can/rx"));
    same_list(&a.can_tx, &b.can_tx, &format!("{what}: /can/tx"));
    same_list(&a.sim_truth, &b.sim_truth, &format!("{what}: /sim/truth"));
    let counts = |d: &LogData| {
        let mut c = d.channel_counts.clone();
        c.remove("/log/stats");
        c
    };
    assert_eq!(counts(a), counts(b), "{what}: messages per channel");
    assert_eq!(a.run, b.run, "{what}: rmp.run");
}

/// For each group of files (a run: its parts in order), each file's summary and metadata, and
/// the digest of every channel's messages across the group (count and SHA-256 of each
/// message's log time, publish time and bytes, in order).
const DIGEST: &str = r#"
import hashlib, json, struct, sys
from mcap.reader import make_reader
out = []
for group in json.loads(sys.argv[1]):
    digests, files = {}, []
    for path in group:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics is not None, path
            n = 0
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                n += 1
                if channel.topic == "/log/stats":
                    continue
                d = digests.setdefault(channel.topic, [0, hashlib.sha256()])
                d[0] += 1
                d[1].update(struct.pack("<QQI", message.log_time, message.publish_time, len(message.data)))
                d[1].update(message.data)
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            files.append({
                "path": path,
                "messages": n,
                "statistics_messages": summary.statistics.message_count,
                "summary_channels": sorted(c.topic for c in summary.channels.values()),
                "summary_schemas": len(summary.schemas),
                "metadata": sorted(meta),
                "part": meta.get("rmp.part"),
                "controller": meta.get("rmp.run", {}).get("controller"),
            })
    out.append({"files": files, "digest": {t: [d[0], d[1].hexdigest()] for t, d in digests.items()}})
print(json.dumps(out))
"#;

#[test]
fn a_6_minute_run_split_by_size_and_by_time_is_the_unsplit_run_record_for_record() {
    let dir = scratch();
    let (whole, by_size, by_time) = (
        dir.join("whole/run.mcap"),
        dir.join("size/run.mcap"),
        dir.join("time/run.mcap"),
    );
    let cycles = record(&whole, &by_size, &by_time);
    assert!(cycles as f64 >= RUN_S * 99.0, "{cycles} cycles");
    let size_parts = files_in(&dir.join("size"));
    let time_parts = files_in(&dir.join("time"));
    for p in size_parts.iter().chain(&time_parts) {
        let len = std::fs::metadata(p).expect("part").len();
        eprintln!("{}: {:.2} MB", p.display(), len as f64 / 1e6);
    }
    assert_eq!(files_in(&dir.join("whole")), vec![whole.clone()]);
    for (i, p) in time_parts.iter().enumerate() {
        let want = dir.join(format!("time/run-{:04}.mcap", i + 1));
        assert_eq!(p, &want, "part names");
    }
    for p in size_parts.iter().take(size_parts.len() - 1) {
        let len = std::fs::metadata(p).expect("part").len();
        // A part closes at the first cycle boundary once its bytes and the open chunk's
        // uncompressed bytes reach the limit: compressed, up to a chunk (1 MiB) under it; never
        // more than a cycle and the summary over.
        assert!(
            (PART_BYTES - 1_100_000..PART_BYTES + 200_000).contains(&len),
            "{}: {len} bytes",
            p.display()
        );
    }

    // rmp's reader: the run as one, from any part or the run's name.
    let unsplit = rmp_log::read_run(&whole).expect("read unsplit");
    assert_eq!(unsplit.parts, vec![whole.clone()]);
    assert!(unsplit.finished && unsplit.damage.is_empty());
    for given in [
        size_parts[0].clone(),
        size_parts[1].clone(),
        dir.join("size/run"),
        dir.join("size/run.mcap"),
    ] {
        let parts = rmp_log::parts::run_parts(&given).expect("the run's parts");
        assert_eq!(parts, size_parts, "from {}", given.display());
    }
    // By time: read as one from its last part.
    let run = rmp_log::read_run(time_parts.last().expect("parts")).expect("read by time");
    assert_eq!(run.parts, time_parts);
    assert!(run.finished && run.damage.is_empty() && run.stop_reason.is_none());
    same_records(&unsplit, &run, "by time, from its last part");
    assert_eq!(
        run.writer, unsplit.writer,
        "the last part counts the whole run"
    );
    drop(run);

    // By size: each part alone, then joined (the size limit falls anywhere in a cycle: this
    // is where a part could cut one).
    let mut joined = LogData::default();
    let mut last_cycle = None;
    for p in &size_parts {
        let d = rmp_log::read_log(p).expect("part alone");
        assert!(d.finished && d.damage.is_empty(), "{}", p.display());
        assert_eq!(d.run, unsplit.run, "{}: rmp.run", p.display());
        // No cycle is in two parts: every record of a part is of a later cycle than every
        // record of the part before.
        let (first, last) = cycle_span(&d);
        if let Some(c) = last_cycle {
            assert_eq!(
                first,
                c + 1,
                "{}: the cycle after the last part's",
                p.display()
            );
        }
        last_cycle = Some(last);
        joined.run = joined.run.or(d.run);
        for (topic, n) in d.channel_counts {
            *joined.channel_counts.entry(topic).or_insert(0) += n;
        }
        joined.status.extend(d.status);
        joined.pose.extend(d.pose);
        joined.command.extend(d.command);
        joined.signals.extend(d.signals);
        joined.timing.extend(d.timing);
        joined.events.extend(d.events);
        joined.can_rx.extend(d.can_rx);
        joined.can_tx.extend(d.can_tx);
        joined.sim_truth.extend(d.sim_truth);
    }
    same_records(
        &unsplit,
        &joined,
        "by size, its parts read alone and joined",
    );
    drop(joined);

    // The independent reader, CRCs checked.
    let py = python();
    assert!(py.exists(), "{}: run scripts/setup.sh", py.display());
    let groups = serde_json::json!([[whole], size_parts, time_parts]);
    let t0 = std::time::Instant::now();
    let out = Command::new(&py)
        .arg("-c")
        .arg(DIGEST)
        .arg(groups.to_string())
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "python: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("python: {:.1} s", t0.elapsed().as_secs_f64());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let digest = |g: usize| v[g]["digest"].clone();
    assert!(
        digest(0).as_object().is_some_and(|m| m.len() >= 10),
        "{}",
        digest(0)
    );
    assert_eq!(digest(1), digest(0), "by size vs unsplit");
    assert_eq!(digest(2), digest(0), "by time vs unsplit");
    for g in 1..=2 {
        for (i, f) in v[g]["files"].as_array().expect("files").iter().enumerate() {
            assert_eq!(f["messages"], f["statistics_messages"], "{f}");
            assert_eq!(f["part"]["run"], "run", "{f}");
            assert_eq!(f["part"]["part"], (i + 1).to_string(), "{f}");
            assert_eq!(f["controller"], "oriolo-tracker", "{f}");
            assert_eq!(
                f["metadata"],
                serde_json::json!(["rmp.log", "rmp.part", "rmp.run"])
            );
            assert!(
                f["summary_channels"]
                    .as_array()
                    .is_some_and(|c| c.len() >= 10),
                "{f}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
