//! The folder `rmp sweep -o OUT` writes, and reads back for `rmp sweep merge`:
//!
//! | file | what |
//! |---|---|
//! | `spec.toml` | the spec, verbatim |
//! | `meta.json` | the spec's path as given, the sweep's case count, the shard (`null` for a whole run) |
//! | `cases.csv` | one row per case: axes, outcome, metrics, its `rmp run` command line |
//! | `envelope.csv` | per controller and 50 ms bin: min and max of the true pitch |
//! | `report.json`, `report.txt` | the report ([`super::report`]) |
//! | `heatmap-<controller>.{svg,png}`, `pitch-envelope.{svg,png}` | the figures |
//!
//! Nothing in it depends on the wall clock, the thread count or the machine: one run, any
//! thread count, and a merge of its shards write the same bytes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::metrics::Envelope;
use super::report::Report;
use super::spec::Spec;
use super::table::{self, Row};
use super::{plots, shard::Shard};

/// `meta.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Meta {
    /// The spec file as given to `rmp sweep`.
    pub spec_path: String,
    /// Cases of the whole sweep.
    pub sweep_cases: u64,
    /// The shard these results are, if a share.
    pub shard: Option<Shard>,
}

/// A sweep's results.
#[derive(Debug, Clone)]
pub struct Results {
    /// The spec's text.
    pub spec_text: String,
    /// `meta.json`.
    pub meta: Meta,
    /// The rows, in case order.
    pub rows: Vec<Row>,
    /// The envelopes per controller.
    pub envelopes: BTreeMap<String, Envelope>,
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn read(path: &Path) -> Result<String, String> {
    std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))
}

impl Results {
    /// Writes the folder; returns the report and the files written.
    pub fn write(
        &self,
        spec: &Spec,
        dir: &Path,
        plots: bool,
    ) -> Result<(Report, Vec<PathBuf>), String> {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        let axes = spec.axis_names();
        let report = Report::build(spec, &self.rows);
        let mut meta = serde_json::to_string_pretty(&self.meta).map_err(|e| e.to_string())?;
        meta.push('\n');
        let files: [(&str, String); 6] = [
            ("spec.toml", self.spec_text.clone()),
            ("meta.json", meta),
            ("cases.csv", table::to_csv(&axes, &self.rows)),
            ("envelope.csv", table::envelopes_to_csv(&self.envelopes)),
            ("report.json", report.json()),
            ("report.txt", report.text()),
        ];
        let mut written = Vec::new();
        for (name, text) in files {
            let p = dir.join(name);
            write(&p, &text)?;
            written.push(p);
        }
        if plots {
            written.extend(plots::write_all(dir, &report.heatmaps, &self.envelopes)?);
        }
        Ok((report, written))
    }

    /// Reads a folder written by [`Results::write`].
    pub fn read(dir: &Path) -> Result<(Spec, Results), String> {
        let spec_text = read(&dir.join("spec.toml"))?;
        let spec = Spec::parse(&spec_text).map_err(|e| format!("{}: {e}", dir.display()))?;
        let meta: Meta = serde_json::from_str(&read(&dir.join("meta.json"))?)
            .map_err(|e| format!("{}/meta.json: {e}", dir.display()))?;
        let rows = table::from_csv(&read(&dir.join("cases.csv"))?, &spec.axis_names())
            .map_err(|e| format!("{}/cases.csv: {e}", dir.display()))?;
        let envelopes = table::envelopes_from_csv(&read(&dir.join("envelope.csv"))?)
            .map_err(|e| format!("{}/envelope.csv: {e}", dir.display()))?;
        Ok((
            spec,
            Results {
                spec_text,
                meta,
                rows,
                envelopes,
            },
        ))
    }
}
