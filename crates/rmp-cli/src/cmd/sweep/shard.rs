//! Shards and their merge. `--shard K/N` runs the cases whose index is `K-1` modulo `N`
//! (round robin: neighbouring cases, often alike in cost, spread over the shards); `rmp sweep
//! merge OUT1 … -o OUT` checks that the folders are the N shards of one spec, exactly once
//! each, and writes from their rows and envelopes what the whole run writes.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::metrics::Envelope;
use super::output::{Meta, Results};
use super::spec::Spec;

/// A share of a sweep: shard `k` (1-based) of `n`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shard {
    /// Which, 1..=n.
    pub k: u64,
    /// Of how many.
    pub n: u64,
}

impl FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let err = || format!("'{s}': expected K/N with 1 <= K <= N (e.g. 3/8)");
        let (k, n) = s.split_once('/').ok_or_else(err)?;
        let k: u64 = k.trim().parse().map_err(|_| err())?;
        let n: u64 = n.trim().parse().map_err(|_| err())?;
        if k == 0 || n == 0 || k > n {
            return Err(err());
        }
        Ok(Shard { k, n })
    }
}

impl Shard {
    /// The whole sweep (`1/1`).
    pub const WHOLE: Shard = Shard { k: 1, n: 1 };

    /// The case indices of this shard among `total`.
    pub fn cases(self, total: u64) -> impl Iterator<Item = u64> {
        (self.k - 1..total).step_by(self.n as usize)
    }
}

/// Merges the results of every shard of one sweep into the whole run's.
pub fn merge(parts: Vec<(PathBuf, Spec, Results)>) -> Result<(Spec, Results), String> {
    let Some((first_dir, spec, first)) = parts.first().cloned() else {
        return Err("merge: give the shards' folders".into());
    };
    let n = match first.meta.shard {
        Some(s) => s.n,
        None => {
            return Err(format!(
                "{}: a whole run, not a shard (meta.json has no shard)",
                first_dir.display()
            ));
        }
    };
    let mut seen: BTreeMap<u64, PathBuf> = BTreeMap::new();
    for (dir, _, r) in &parts {
        if r.spec_text != first.spec_text {
            return Err(format!(
                "{}: another spec than {}'s (spec.toml differs)",
                dir.display(),
                first_dir.display()
            ));
        }
        if r.meta.spec_path != first.meta.spec_path || r.meta.sweep_cases != first.meta.sweep_cases
        {
            return Err(format!(
                "{}: meta.json disagrees with {}'s",
                dir.display(),
                first_dir.display()
            ));
        }
        let s = r
            .meta
            .shard
            .filter(|s| s.n == n)
            .ok_or_else(|| format!("{}: not a shard of {n}", dir.display()))?;
        if let Some(other) = seen.insert(s.k, dir.clone()) {
            return Err(format!(
                "shard {}/{n} given twice: {} and {}",
                s.k,
                other.display(),
                dir.display()
            ));
        }
    }
    let missing: Vec<String> = (1..=n)
        .filter(|k| !seen.contains_key(k))
        .map(|k| format!("{k}/{n}"))
        .collect();
    if !missing.is_empty() {
        return Err(format!("missing shards: {}", missing.join(", ")));
    }
    let mut rows: Vec<_> = parts.iter().flat_map(|(_, _, r)| r.rows.clone()).collect();
    rows.sort_by_key(|r| r.case);
    let total = first.meta.sweep_cases;
    if rows.len() as u64 != total || rows.iter().enumerate().any(|(i, r)| r.case != i as u64) {
        return Err(format!(
            "the shards hold {} rows, not the sweep's {total} cases once each",
            rows.len()
        ));
    }
    let mut envelopes: BTreeMap<String, Envelope> = BTreeMap::new();
    for (_, _, r) in &parts {
        for (c, e) in &r.envelopes {
            match envelopes.get_mut(c) {
                Some(acc) => acc.merge(e),
                None => {
                    envelopes.insert(c.clone(), e.clone());
                }
            }
        }
    }
    Ok((
        spec,
        Results {
            spec_text: first.spec_text,
            meta: Meta {
                spec_path: first.meta.spec_path,
                sweep_cases: total,
                shard: None,
            },
            rows,
            envelopes,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_cases() {
        let mut all: Vec<u64> = (1..=3)
            .flat_map(|k| Shard { k, n: 3 }.cases(10).collect::<Vec<_>>())
            .collect();
        all.sort();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
        assert_eq!(Shard::WHOLE.cases(4).collect::<Vec<_>>(), [0, 1, 2, 3]);
        assert_eq!("2/5".parse::<Shard>(), Ok(Shard { k: 2, n: 5 }));
        for bad in ["0/3", "4/3", "3", "a/b"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }
}
