//! Retention (`run.log_keep_gb`, `run.log_keep_days`): under a small quota the writer deletes
//! the oldest finished runs first, keeps the newest ones and the run being written, and never
//! deletes a file rmp did not write (a user's `foo.mcap`, another program's MCAP file named
//! like a run, a file that is not MCAP at all) or a run another writer still holds; each
//! deletion is an `/events` message. A run that alone outgrows the quota loses its oldest
//! closed parts, never the one being written.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use rmp_log::retention::Retention;
use rmp_log::{
    LogHandle, LogOptions, LogSender, LogSplit, LogWriter, RETENTION_EVENT_KIND, StatusRecord,
};

const PERIOD_NS: u64 = 10_000_000;
const DAY: Duration = Duration::from_secs(86_400);

fn scratch(name: &str) -> PathBuf {
    let base = std::env::var_os("CARGO_TARGET_TMPDIR")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    let dir = base.join(format!("rmp-retention-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

fn options() -> LogOptions {
    LogOptions::new()
        .with_sync_on_flush(false)
        .with_compression(rmp_log::LogCompression::None)
}

fn send(tx: &mut LogSender, from: u64, n: u64) {
    for c in from..from + n {
        assert!(tx.send_or_wait(StatusRecord::zeroed(c, c * PERIOD_NS)));
    }
}

/// A finished run of `cycles` status records at `path`, last modified `age` ago.
fn old_run(path: &Path, split: LogSplit, cycles: u64, age: Duration) {
    let (mut tx, h) = LogWriter::create(path, options().with_split(split)).expect("create");
    send(&mut tx, 0, cycles);
    drop(tx);
    h.finish().expect("finish");
    let stem = path.with_extension("");
    for p in std::iter::once(path.to_path_buf())
        .chain((1..10).map(|n| rmp_log::parts::part_path(&stem, n)))
        .filter(|p| p.exists())
    {
        set_age(&p, age);
    }
}

/// Sets `p`'s modification time `ago` back.
fn set_age(p: &Path, ago: Duration) {
    File::options()
        .write(true)
        .open(p)
        .and_then(|f| f.set_modified(SystemTime::now() - ago))
        .expect("set mtime");
}

fn size(p: &Path) -> u64 {
    std::fs::metadata(p).map(|m| m.len()).unwrap_or(0)
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// An MCAP file of another program (the mcap crate's writer, its own library string).
fn foreign_mcap(path: &Path) {
    let f = std::io::BufWriter::new(File::create(path).expect("create"));
    let mut w = mcap::WriteOptions::new()
        .library("not-rmp 1.0")
        .create(f)
        .expect("writer");
    let ch = w
        .add_channel(0, "/chatter", "json", &BTreeMap::new())
        .expect("channel");
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 1,
            log_time: 1,
            publish_time: 1,
        },
        b"{}",
    )
    .expect("message");
    w.finish().expect("finish");
}

fn retention_events(log: &Path) -> Vec<rmp_log::EventEntry> {
    rmp_log::read_run(log)
        .expect("read the current run")
        .events
        .into_iter()
        .filter(|e| e.kind == RETENTION_EVENT_KIND)
        .collect()
}

#[test]
fn a_small_quota_keeps_the_newest_runs_the_current_one_and_every_foreign_file() {
    let dir = scratch("quota");
    let split = LogSplit {
        max_bytes: 150_000,
        max_duration_ns: 0,
    };
    // Four finished runs of ~0.3 MB, oldest first (the third split in parts).
    let runs = [
        ("20261201T000000Z.mcap", LogSplit::default(), 5),
        ("20261202T000000Z.mcap", LogSplit::default(), 4),
        ("20261203T000000Z.mcap", split, 3),
        ("20261204T000000Z-1.mcap", LogSplit::default(), 2),
    ];
    for (name, split, days) in runs {
        old_run(&dir.join(name), split, 5000, DAY * days);
    }
    // What must survive whatever its age: a user's log (rmp wrote it, but the user named it),
    // another program's MCAP file named like a run, a file that is not MCAP, and a run
    // another rmp process is still writing (its file locked).
    old_run(&dir.join("foo.mcap"), LogSplit::default(), 5000, DAY * 30);
    foreign_mcap(&dir.join("20261101T000000Z.mcap"));
    std::fs::write(dir.join("20261102T000000Z.mcap"), b"not an MCAP file").expect("write");
    std::fs::write(dir.join("notes.txt"), b"hello").expect("write");
    let (mut other_tx, other_h): (LogSender, LogHandle) =
        LogWriter::create(dir.join("20261130T000000Z.mcap"), options()).expect("other");
    send(&mut other_tx, 0, 100);
    std::thread::sleep(Duration::from_millis(1200)); // its first flush
    // All of them older than any run: without the rules that spare them, they would go first.
    for n in [
        "20261101T000000Z.mcap",
        "20261102T000000Z.mcap",
        "notes.txt",
        "20261130T000000Z.mcap",
    ] {
        set_age(&dir.join(n), DAY * 40);
    }
    let before = names(&dir);

    let run_bytes = size(&dir.join("20261201T000000Z.mcap"));
    let kept: u64 = ["20261203T000000Z-0001.mcap", "20261203T000000Z-0002.mcap"]
        .iter()
        .chain(&["20261204T000000Z-1.mcap", "20261130T000000Z.mcap"])
        .map(|n| size(&dir.join(n)))
        .sum();
    assert!(run_bytes > 250_000, "{run_bytes}");
    // Room for the two newest finished runs, the locked one and the current run's start.
    let quota = kept + run_bytes / 2;
    let current = dir.join("20261224T000000Z.mcap");
    let (mut tx, h) = LogWriter::create(
        &current,
        options().with_split(split).with_retention(Retention {
            keep_bytes: quota,
            ..Retention::default()
        }),
    )
    .expect("current run");
    send(&mut tx, 0, 1000);
    drop(tx);
    let stats = h.finish().expect("finish");
    drop(other_tx);
    other_h.finish().expect("other finish");

    let after = names(&dir);
    let deleted: Vec<&String> = before.iter().filter(|n| !after.contains(n)).collect();
    assert_eq!(
        deleted,
        ["20261201T000000Z.mcap", "20261202T000000Z.mcap"],
        "the two oldest runs, and nothing else; after: {after:?}"
    );
    for n in [
        "20261203T000000Z-0001.mcap",
        "20261203T000000Z-0002.mcap",
        "20261204T000000Z-1.mcap",
        "foo.mcap",
        "20261101T000000Z.mcap",
        "20261102T000000Z.mcap",
        "notes.txt",
        "20261130T000000Z.mcap",
        "20261224T000000Z-0001.mcap",
    ] {
        assert!(after.contains(&n.to_string()), "{n} kept; after: {after:?}");
    }
    assert_eq!(stats.deleted_files, 2);
    let events = retention_events(&current);
    assert_eq!(events.len(), 2, "{events:?}");
    assert!(
        events[0].detail.contains("20261201T000000Z.mcap (quota)"),
        "{events:?}"
    );
    assert!(
        events[1].detail.contains("20261202T000000Z.mcap (quota)"),
        "{events:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn runs_older_than_the_age_are_deleted_and_newer_ones_kept() {
    let dir = scratch("age");
    old_run(
        &dir.join("20261201T000000Z.mcap"),
        LogSplit::default(),
        100,
        DAY * 10,
    );
    old_run(
        &dir.join("20261220T000000Z.mcap"),
        LogSplit::default(),
        100,
        DAY,
    );
    old_run(&dir.join("mine.mcap"), LogSplit::default(), 100, DAY * 10);
    let current = dir.join("20261224T000000Z.mcap");
    let (mut tx, h) = LogWriter::create(
        &current,
        options().with_retention(Retention {
            keep_age: DAY * 3,
            ..Retention::default()
        }),
    )
    .expect("current run");
    send(&mut tx, 0, 10);
    drop(tx);
    h.finish().expect("finish");
    assert_eq!(
        names(&dir),
        [
            "20261220T000000Z.mcap",
            "20261224T000000Z.mcap",
            "mine.mcap"
        ]
    );
    let events = retention_events(&current);
    assert_eq!(events.len(), 1, "{events:?}");
    assert!(
        events[0].detail.ends_with("20261201T000000Z.mcap (age)"),
        "{events:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_over_the_quota_alone_loses_its_oldest_closed_parts_never_the_open_one() {
    let dir = scratch("alone");
    let current = dir.join("20261224T000000Z.mcap");
    let (mut tx, h) = LogWriter::create(
        &current,
        options()
            .with_split(LogSplit {
                max_bytes: 100_000,
                max_duration_ns: 0,
            })
            .with_retention(Retention {
                keep_bytes: 250_000,
                ..Retention::default()
            }),
    )
    .expect("current run");
    send(&mut tx, 0, 20_000);
    drop(tx);
    let stats = h.finish().expect("finish");
    assert!(stats.parts >= 6, "{} parts", stats.parts);
    let left = names(&dir);
    let last = format!("20261224T000000Z-{:04}.mcap", stats.parts);
    assert!(
        left.contains(&last),
        "the part written last is kept: {left:?}"
    );
    assert!(
        (2..=3).contains(&left.len()),
        "the newest parts within the quota: {left:?}"
    );
    let run = rmp_log::read_run(dir.join(&last)).expect("read what is left");
    assert!(run.missing_parts.is_empty(), "the oldest parts went first");
    assert_eq!(run.status.last().map(|s| s.cycle), Some(19_999));
    let events = retention_events(&dir.join(&last));
    assert!(
        events.iter().any(|e| e
            .message
            .starts_with("deleted a closed part of the run being written")),
        "{events:?}"
    );
    assert_eq!(
        stats.deleted_files as usize,
        stats.parts as usize - left.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_quota_below_one_part_keeps_only_the_part_being_written_and_says_so() {
    let dir = scratch("below");
    let current = dir.join("20261224T000000Z.mcap");
    // A part starts with the run's metadata, here 50 kB of config: each new part alone is
    // over the quota from its first byte.
    let mut meta = rmp_log::RunMetadata::for_this_build();
    meta.config_toml = "x = 1\n".repeat(10_000);
    let (mut tx, h) = LogWriter::create(
        &current,
        options()
            .with_metadata(meta)
            .with_split(LogSplit {
                max_bytes: 100_000,
                max_duration_ns: 0,
            })
            .with_retention(Retention {
                keep_bytes: 30_000,
                ..Retention::default()
            }),
    )
    .expect("current run");
    send(&mut tx, 0, 10_000);
    drop(tx);
    let stats = h.finish().expect("finish");
    assert!(stats.parts >= 3, "{} parts", stats.parts);
    let last = format!("20261224T000000Z-{:04}.mcap", stats.parts);
    assert_eq!(names(&dir), [last.as_str()], "only the part written last");
    let run = rmp_log::read_run(dir.join(&last)).expect("read the last part");
    assert_eq!(run.status.last().map(|s| s.cycle), Some(9_999));
    let events = retention_events(&dir.join(&last));
    assert!(
        events.iter().any(|e| e
            .message
            .starts_with("deleted a closed part of the run being written")),
        "{events:?}"
    );
    assert!(
        events
            .iter()
            .any(|e| e.message.starts_with("log directory over its quota")),
        "the part being written alone over the quota is said: {events:?}"
    );
    assert_eq!(stats.deleted_files, u64::from(stats.parts) - 1);
    let _ = std::fs::remove_dir_all(&dir);
}
