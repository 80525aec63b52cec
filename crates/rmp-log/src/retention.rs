//! Retention: which old runs' logs to delete so the log directory stays under a quota
//! (`run.log_keep_gb`) and an age (`run.log_keep_days`), and the disk check before a run.
//!
//! Only rmp's own runs are ever deleted. A file is rmp's when both hold:
//!
//! - its name is one `rmp run` gives a log by default: `<UTC timestamp>.mcap`
//!   (`20261224T013000Z.mcap`, with `-N` when two runs start in the same second) or a part of
//!   such a run (`20261224T013000Z-0003.mcap`); a `--log` name the user chose is the user's;
//! - its MCAP header's library string starts with `rmp ` (see [`crate::parts::read_head`]):
//!   a file of another program that happens to be named like a run survives.
//!
//! A run is its unsplit file or all of its parts. Runs are deleted whole, oldest first (by the
//! modification time of their newest file), until the directory's rmp files fit the quota,
//! and every run whose newest file is older than the age. A run any of whose files is locked
//! (the writer holds an exclusive `flock` on the file it writes: this run, or another rmp
//! process writing to the same directory) is never touched. The run being written goes last:
//! only when every other run is gone and it alone is over the quota (a service that runs for
//! months is one run), its oldest closed parts are deleted; never the part being written.

use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use super::parts::{read_head, split_part_name};

/// Bytes in a gigabyte of `run.log_keep_gb` (decimal, as `df -H` and the run summary's MB).
pub const GB: f64 = 1e9;

/// What to keep in the log directory. Zero (the default) turns a limit off.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Retention {
    /// Most bytes of rmp's logs in the directory (0: no quota).
    pub keep_bytes: u64,
    /// Oldest a finished run may be (zero: no age limit).
    pub keep_age: Duration,
    /// Room left free under the quota for the part about to be written (its size limit).
    pub reserve_bytes: u64,
}

impl Retention {
    /// True when either limit is set.
    pub fn is_on(&self) -> bool {
        self.keep_bytes > 0 || !self.keep_age.is_zero()
    }
}

/// Why a file was deleted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Why {
    /// The directory was over `run.log_keep_gb`.
    Quota,
    /// The run was older than `run.log_keep_days`.
    Age,
}

impl Why {
    /// `quota` or `age`.
    pub fn as_str(self) -> &'static str {
        match self {
            Why::Quota => "quota",
            Why::Age => "age",
        }
    }
}

/// One file retention deleted (or would delete).
#[derive(Clone, Debug, PartialEq)]
pub struct Deletion {
    /// The file.
    pub path: PathBuf,
    /// Its size, bytes.
    pub bytes: u64,
    /// Why.
    pub why: Why,
    /// It was a closed part of the run being written (nothing else was left to delete).
    pub current_run: bool,
}

/// One of rmp's files in the directory.
#[derive(Clone, Debug)]
struct OwnFile {
    path: PathBuf,
    bytes: u64,
    modified: SystemTime,
    locked: bool,
}

/// One run: its unsplit file or its parts (in part order).
#[derive(Clone, Debug)]
struct OwnRun {
    name: String,
    files: Vec<OwnFile>,
}

impl OwnRun {
    fn newest(&self) -> SystemTime {
        self.files
            .iter()
            .map(|f| f.modified)
            .max()
            .unwrap_or(SystemTime::UNIX_EPOCH)
    }
    fn bytes(&self) -> u64 {
        self.files.iter().map(|f| f.bytes).sum()
    }
    fn locked(&self) -> bool {
        self.files.iter().any(|f| f.locked)
    }
}

/// True for a run name `rmp run` makes: `YYYYMMDDTHHMMSSZ`, optionally `-N`.
pub fn is_default_run_name(name: &str) -> bool {
    let b = name.as_bytes();
    if b.len() < 16 {
        return false;
    }
    let stamp = b[..8].iter().all(u8::is_ascii_digit)
        && b[8] == b'T'
        && b[9..15].iter().all(u8::is_ascii_digit)
        && b[15] == b'Z';
    let rest = &name[16..];
    stamp
        && (rest.is_empty()
            || rest
                .strip_prefix('-')
                .is_some_and(|n| !n.is_empty() && n.bytes().all(|c| c.is_ascii_digit())))
}

/// The run a file name of rmp's belongs to: `X` for `X.mcap` and (a part) `X-0003.mcap`.
fn run_of_file_name(name: &str) -> Option<&str> {
    if let Some((run, _)) = split_part_name(name)
        && is_default_run_name(run)
    {
        return Some(run);
    }
    let run = name.strip_suffix(".mcap")?;
    is_default_run_name(run).then_some(run)
}

/// True when another open file description holds an `flock` on `path` (a writer).
pub(crate) fn is_locked(path: &Path) -> bool {
    let Ok(f) = File::open(path) else {
        return false;
    };
    // SAFETY: flock on a descriptor this function owns; released when `f` closes.
    let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_SH | libc::LOCK_NB) };
    r != 0
}

/// rmp's runs in `dir` (see the module doc), each with its files.
fn own_runs(dir: &Path) -> std::io::Result<Vec<OwnRun>> {
    let mut runs: Vec<OwnRun> = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let Some(run) = run_of_file_name(name) else {
            continue;
        };
        let Ok(meta) = entry.metadata() else { continue };
        let path = entry.path();
        if !meta.is_file() || !read_head(&path).is_some_and(|h| h.written_by_rmp()) {
            continue;
        }
        let file = OwnFile {
            locked: is_locked(&path),
            bytes: meta.len(),
            modified: meta.modified().unwrap_or(SystemTime::UNIX_EPOCH),
            path,
        };
        match runs.iter_mut().find(|r| r.name == run) {
            Some(r) => r.files.push(file),
            None => runs.push(OwnRun {
                name: run.to_string(),
                files: vec![file],
            }),
        }
    }
    for r in &mut runs {
        r.files.sort_by(|a, b| a.path.cmp(&b.path));
    }
    runs.sort_by(|a, b| (a.newest(), &a.name).cmp(&(b.newest(), &b.name)));
    Ok(runs)
}

/// Bytes of rmp's logs in `dir` (what the quota counts).
pub fn own_bytes(dir: &Path) -> u64 {
    own_runs(dir)
        .map(|runs| runs.iter().map(OwnRun::bytes).sum())
        .unwrap_or(0)
}

/// What [`apply`] would delete in `dir` at `now`, `current` being the run being written.
pub fn plan(
    dir: &Path,
    current: Option<&str>,
    policy: &Retention,
    now: SystemTime,
) -> std::io::Result<Vec<Deletion>> {
    if !policy.is_on() {
        return Ok(Vec::new());
    }
    let runs = own_runs(dir)?;
    let mut total: u64 = runs.iter().map(OwnRun::bytes).sum();
    let target = policy.keep_bytes.saturating_sub(policy.reserve_bytes);
    let over = |total: u64| policy.keep_bytes > 0 && total > target;
    let too_old = |t: SystemTime| {
        !policy.keep_age.is_zero() && now.duration_since(t).unwrap_or_default() > policy.keep_age
    };
    let mut out = Vec::new();
    let (mine, others): (Vec<&OwnRun>, Vec<&OwnRun>) =
        runs.iter().partition(|r| Some(r.name.as_str()) == current);
    for run in others.into_iter().filter(|r| !r.locked()) {
        let why = if too_old(run.newest()) {
            Why::Age
        } else if over(total) {
            Why::Quota
        } else {
            continue;
        };
        for f in &run.files {
            out.push(Deletion {
                path: f.path.clone(),
                bytes: f.bytes,
                why,
                current_run: false,
            });
        }
        total -= run.bytes();
    }
    // Last, the run being written: its closed parts, oldest first, never the open one.
    for f in mine.iter().flat_map(|r| &r.files).filter(|f| !f.locked) {
        let why = if too_old(f.modified) {
            Why::Age
        } else if over(total) {
            Why::Quota
        } else {
            continue;
        };
        out.push(Deletion {
            path: f.path.clone(),
            bytes: f.bytes,
            why,
            current_run: true,
        });
        total -= f.bytes;
    }
    Ok(out)
}

/// Deletes what [`plan`] lists; returns each deletion, or the file and why it could not be
/// deleted.
pub fn apply(
    dir: &Path,
    current: Option<&str>,
    policy: &Retention,
) -> std::io::Result<Vec<Result<Deletion, (PathBuf, std::io::Error)>>> {
    let planned = plan(dir, current, policy, SystemTime::now())?;
    Ok(planned
        .into_iter()
        .map(|d| match std::fs::remove_file(&d.path) {
            Ok(()) => Ok(d),
            Err(e) => Err((d.path, e)),
        })
        .collect())
}

/// Free space the logs need before a run starts: the quota's room not yet used by rmp's logs
/// (`keep_bytes - own_bytes`) plus the next part, or without a quota a day of real-time
/// logging ([`LOG_BYTES_PER_DAY`]).
pub fn room_needed(policy: &Retention, own_bytes: u64) -> u64 {
    if policy.keep_bytes > 0 {
        policy
            .keep_bytes
            .saturating_sub(own_bytes)
            .saturating_add(policy.reserve_bytes)
    } else {
        LOG_BYTES_PER_DAY
    }
}

/// A day of real-time logging at ~4.7 MB a minute (zstd chunks), bytes.
pub const LOG_BYTES_PER_DAY: u64 = 4_700_000 * 60 * 24;

/// Below this much free disk a run is as good as unlogged (an hour of logging with margin),
/// bytes: `rmp doctor` fails, `rmp run` warns.
pub const DISK_FULL_BYTES: u64 = 1 << 30;

/// What the free space in the log directory means for a run (`rmp run`'s up-front check and
/// `rmp doctor`'s `disk.free`, from the same numbers).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DiskVerdict {
    /// Room for what the retention settings let the logs grow to.
    Enough,
    /// Less free than the logs may take before retention deletes anything (the disk fills
    /// first): the text says how much.
    Low(String),
    /// Less than [`DISK_FULL_BYTES`] and less than the logs need.
    Full(String),
}

/// The [`DiskVerdict`] for `free_bytes` free, `own_bytes` of rmp's logs already in the
/// directory and `policy`.
pub fn disk_verdict(free_bytes: u64, own_bytes: u64, policy: &Retention) -> DiskVerdict {
    let needed = room_needed(policy, own_bytes);
    let gb = |b: u64| b as f64 / GB;
    if free_bytes >= needed {
        return DiskVerdict::Enough;
    }
    let what = if policy.keep_bytes > 0 {
        format!(
            "{:.2} GB free, but the logs may grow by {:.2} GB before run.log_keep_gb = {:.2} deletes old runs ({:.2} GB of rmp logs there now)",
            gb(free_bytes),
            gb(needed),
            gb(policy.keep_bytes),
            gb(own_bytes)
        )
    } else {
        format!(
            "{:.2} GB free, less than a day of real-time logging ({:.1} GB) and no run.log_keep_gb to delete old runs",
            gb(free_bytes),
            gb(needed)
        )
    };
    if free_bytes < DISK_FULL_BYTES.min(needed) {
        DiskVerdict::Full(what)
    } else {
        DiskVerdict::Low(what)
    }
}

/// Bytes available to this user on the file system of `dir` (or its nearest existing parent).
pub fn free_bytes(dir: &Path) -> std::io::Result<u64> {
    let mut d = dir.to_path_buf();
    while !d.exists() {
        d = match d.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
    }
    let c = std::ffi::CString::new(d.as_os_str().as_encoded_bytes())
        .map_err(|_| std::io::Error::other(format!("{}: a NUL in the path", d.display())))?;
    // SAFETY: statvfs writes one struct through a valid pointer; the path is NUL-terminated.
    let st = unsafe {
        let mut st: libc::statvfs = std::mem::zeroed();
        if libc::statvfs(c.as_ptr(), &mut st) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        st
    };
    Ok(st.f_bavail.saturating_mul(st.f_frsize))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_default_run_names_are_runs() {
        assert!(is_default_run_name("20261224T013000Z"));
        assert!(is_default_run_name("20261224T013000Z-2"));
        assert!(!is_default_run_name("20261224T013000Z-"));
        assert!(!is_default_run_name("20261224T013000"));
        assert!(!is_default_run_name("foo"));
        assert!(!is_default_run_name("20261224X013000Z"));
        assert_eq!(
            run_of_file_name("20261224T013000Z-0003.mcap"),
            Some("20261224T013000Z")
        );
        assert_eq!(
            run_of_file_name("20261224T013000Z-2.mcap"),
            Some("20261224T013000Z-2")
        );
        assert_eq!(run_of_file_name("foo.mcap"), None);
        assert_eq!(run_of_file_name("foo-0001.mcap"), None);
        assert_eq!(run_of_file_name("20261224T013000Z.mcap.tmp"), None);
    }

    #[test]
    fn the_disk_verdict_follows_the_quota() {
        let off = Retention::default();
        assert_eq!(disk_verdict(100 << 30, 0, &off), DiskVerdict::Enough);
        assert!(matches!(
            disk_verdict(3 << 30, 0, &off),
            DiskVerdict::Low(_)
        ));
        assert!(matches!(
            disk_verdict(100 << 20, 0, &off),
            DiskVerdict::Full(_)
        ));
        let quota = Retention {
            keep_bytes: 2_000_000_000,
            reserve_bytes: 100_000_000,
            ..Retention::default()
        };
        // 2 GB quota, 1.5 GB used: 0.6 GB more at most.
        assert_eq!(
            disk_verdict(700_000_000, 1_500_000_000, &quota),
            DiskVerdict::Enough
        );
        assert!(matches!(
            disk_verdict(500_000_000, 1_500_000_000, &quota),
            DiskVerdict::Full(_)
        ));
        // A quota larger than the disk: the disk fills first.
        let huge = Retention {
            keep_bytes: 1_000_000 * 1_000_000_000,
            ..Retention::default()
        };
        match disk_verdict(50 << 30, 0, &huge) {
            DiskVerdict::Low(t) => assert!(t.contains("run.log_keep_gb"), "{t}"),
            v => panic!("{v:?}"),
        }
    }
}
