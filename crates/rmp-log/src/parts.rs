//! A run's log in parts: how the parts are named, how a tool finds all of a run's parts from
//! any one of them, and how rmp tells its own files from anyone else's.
//!
//! A run with splitting off (`run.log_split_mb = 0` and `run.log_split_minutes = 0`, the
//! default) writes one file, `<run>.mcap`, as always. With splitting on, every part is
//! numbered from the start, `<run>-0001.mcap`, `<run>-0002.mcap`, … (at least
//! [`PART_DIGITS`] digits, more past 9999; a run that ends in its first part is still
//! `<run>-0001.mcap`): a part's name never changes while it is written or after, and `ls`
//! lists them in order. Each part is a complete MCAP file (header, the run metadata, its own
//! chunks, summary and footer) and starts, right after its header, with the metadata record
//! [`PART_METADATA_NAME`] (`run` = the run's name, `part` = its number): that record, not the
//! name alone, makes a file a part, so a user's `notes-2024.mcap` is never taken for part
//! 2024 of `notes`.
//!
//! [`run_parts`] is the rule every tool follows: given a part (any one), or the run's name
//! (`runs/<run>` or `runs/<run>.mcap` when no such file exists), it returns every part of
//! the run in order; given any other file, that file alone.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use super::error::LogError;

/// Name of the MCAP metadata record that makes a file a part of a split run: `run` (the run's
/// name, the file name without `-NNNN.mcap`) and `part` (its number, from 1).
pub const PART_METADATA_NAME: &str = "rmp.part";

/// Fewest digits of a part number in a file name (`-0001`).
pub const PART_DIGITS: usize = 4;

/// The header's library string of every file rmp writes starts with this.
pub const LIBRARY_PREFIX: &str = "rmp ";

/// How much of a file's start [`read_head`] reads at most: the header and the `rmp.part`
/// record are a few dozen bytes (retention reads this much of every candidate file).
const HEAD_BYTES: u64 = 4096;

/// Part `part`'s path of the run whose name (path without `.mcap`) is `stem`:
/// `<stem>-0001.mcap`.
pub fn part_path(stem: &Path, part: u32) -> PathBuf {
    let name = stem.file_name().unwrap_or_default().to_string_lossy();
    stem.with_file_name(format!("{name}-{part:0width$}.mcap", width = PART_DIGITS))
}

/// The run's name (`runs/X` for `runs/X.mcap` or `runs/X`): what [`part_path`] numbers.
pub fn run_stem(log: &Path) -> PathBuf {
    match log.extension() {
        Some(e) if e == "mcap" => log.with_extension(""),
        _ => log.to_path_buf(),
    }
}

/// `("X", 12)` for the file name `X-0012.mcap` (a part's name); None for any other name.
pub fn split_part_name(name: &str) -> Option<(&str, u32)> {
    let base = name.strip_suffix(".mcap")?;
    let (stem, digits) = base.rsplit_once('-')?;
    if stem.is_empty() || digits.len() < PART_DIGITS || !digits.bytes().all(|b| b.is_ascii_digit())
    {
        return None;
    }
    let n: u32 = digits.parse().ok()?;
    // `-0012` and `-12345` are part names; `-00012` is not (no writer makes it).
    (n >= 1 && format!("{n:0width$}", width = PART_DIGITS) == digits).then_some((stem, n))
}

/// What the start of an MCAP file says: its writer and, for a part, which run and part.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Head {
    /// The header's library string (`rmp 0.1.0` for rmp's logs).
    pub library: String,
    /// `(run, part)` from the `rmp.part` record right after the header.
    pub part: Option<(String, u32)>,
}

impl Head {
    /// True when rmp wrote the file (its library string starts with `rmp `).
    pub fn written_by_rmp(&self) -> bool {
        self.library.starts_with(LIBRARY_PREFIX)
    }
}

/// The [`Head`] of `path`; None when it is not an MCAP file (or not readable as one).
pub fn read_head(path: &Path) -> Option<Head> {
    let mut bytes = Vec::new();
    File::open(path)
        .ok()?
        .take(HEAD_BYTES)
        .read_to_end(&mut bytes)
        .ok()?;
    let rest = bytes.strip_prefix(crate::mcap_file::MAGIC.as_slice())?;
    let (op, body, rest) = record_at(rest)?;
    let mcap::records::Record::Header(h) = mcap::parse_record(op, body).ok()? else {
        return None;
    };
    let mut head = Head {
        library: h.library,
        part: None,
    };
    if let Some((op, body, _)) = record_at(rest)
        && let Ok(mcap::records::Record::Metadata(m)) = mcap::parse_record(op, body)
        && m.name == PART_METADATA_NAME
    {
        head.part = part_of(&m.metadata);
    }
    Some(head)
}

/// The `(run, part)` an `rmp.part` record names.
pub fn part_of(m: &BTreeMap<String, String>) -> Option<(String, u32)> {
    Some((m.get("run")?.clone(), m.get("part")?.parse().ok()?))
}

/// The `rmp.part` record's map.
pub fn part_metadata(run: &str, part: u32) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("run".to_string(), run.to_string()),
        ("part".to_string(), part.to_string()),
    ])
}

/// The record at the start of `b`: opcode, body, what follows.
fn record_at(b: &[u8]) -> Option<(u8, &[u8], &[u8])> {
    let op = *b.first()?;
    let len = usize::try_from(u64::from_le_bytes(b.get(1..9)?.try_into().ok()?)).ok()?;
    let body = b.get(9..9usize.checked_add(len)?)?;
    Some((op, body, &b[9 + len..]))
}

/// The parts of the run `stem` (a path without `.mcap`) found in its directory, in order:
/// each `<stem>-NNNN.mcap` whose `rmp.part` record names this run and this number.
pub fn parts_of_run(stem: &Path) -> Result<Vec<(u32, PathBuf)>, LogError> {
    let Some(run) = stem.file_name().and_then(|n| n.to_str()) else {
        return Ok(Vec::new());
    };
    let dir = match stem.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(LogError::Io {
                path: dir.to_path_buf(),
                source,
            });
        }
    };
    let mut parts = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some((s, n)) = name.to_str().and_then(split_part_name) else {
            continue;
        };
        if s != run {
            continue;
        }
        let path = stem.with_file_name(&name);
        if read_head(&path).and_then(|h| h.part) == Some((run.to_string(), n)) {
            parts.push((n, path));
        }
    }
    parts.sort();
    Ok(parts)
}

/// Every file of the run `log` names, in order (the rule of every `rmp log` tool, `rmp plot`,
/// `rmp replay` and `rmp identify`):
///
/// - a part of a split run (its name `<run>-NNNN.mcap` and its `rmp.part` record agree): all
///   the run's parts, whichever part was given;
/// - a path that does not exist, `runs/<run>` or `runs/<run>.mcap`, whose parts do: those;
/// - anything else: `log` alone (an unsplit run, a copy, a file of another program).
pub fn run_parts(log: &Path) -> Result<Vec<PathBuf>, LogError> {
    let stem = if log.exists() {
        let name = log.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        match split_part_name(name) {
            Some((run, n)) if read_head(log).and_then(|h| h.part) == Some((run.to_string(), n)) => {
                log.with_file_name(run)
            }
            _ => return Ok(vec![log.to_path_buf()]),
        }
    } else {
        run_stem(log)
    };
    let parts = parts_of_run(&stem)?;
    if parts.is_empty() {
        // Not a run's name: the caller's open reports the missing file.
        return Ok(vec![log.to_path_buf()]);
    }
    Ok(parts.into_iter().map(|(_, p)| p).collect())
}

/// Part numbers missing between the first and last of `parts` (deleted by hand; retention
/// deletes a run's oldest parts first, so a gap at the start is not a gap).
pub fn missing_parts(parts: &[PathBuf]) -> Vec<u32> {
    let numbers: Vec<u32> = parts
        .iter()
        .filter_map(|p| p.file_name()?.to_str().and_then(split_part_name))
        .map(|(_, n)| n)
        .collect();
    let (Some(&first), Some(&last)) = (numbers.first(), numbers.last()) else {
        return Vec::new();
    };
    (first..=last).filter(|n| !numbers.contains(n)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_names_round_trip() {
        let p = part_path(Path::new("runs/20261224T010203Z"), 7);
        assert_eq!(p, Path::new("runs/20261224T010203Z-0007.mcap"));
        assert_eq!(
            split_part_name("20261224T010203Z-0007.mcap"),
            Some(("20261224T010203Z", 7))
        );
        assert_eq!(
            split_part_name("a-b-12345.mcap"),
            Some(("a-b", 12345)),
            "past 9999 the number grows"
        );
        assert_eq!(part_path(Path::new("x"), 12345), Path::new("x-12345.mcap"));
        for not_a_part in [
            "20261224T010203Z.mcap",
            "20261224T010203Z-1.mcap",
            "x-0000.mcap",
            "x-00012.mcap",
            "-0001.mcap",
            "x-0001.mcap.tmp",
            "x-00a1.mcap",
        ] {
            assert_eq!(split_part_name(not_a_part), None, "{not_a_part}");
        }
        assert_eq!(run_stem(Path::new("runs/x.mcap")), Path::new("runs/x"));
        assert_eq!(run_stem(Path::new("runs/x")), Path::new("runs/x"));
    }

    #[test]
    fn gaps_are_listed() {
        let ps: Vec<PathBuf> = [2, 3, 5, 8]
            .iter()
            .map(|n| part_path(Path::new("r"), *n))
            .collect();
        assert_eq!(missing_parts(&ps), vec![4, 6, 7]);
        assert!(missing_parts(&[]).is_empty());
    }
}
