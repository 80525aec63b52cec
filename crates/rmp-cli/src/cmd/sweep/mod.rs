//! `rmp sweep SPEC.toml`: grid and Monte-Carlo sweeps of closed-loop simulations — the
//! controllers of the spec over the robots, pushes and faults it draws — run in virtual time
//! through `rmp run`'s own executor, supervisor and simulator, in parallel (rayon), with a
//! report of how often each controller held and where it failed.
//!
//! - [`spec`]: the spec file; [`cases`]: its cases, each an `rmp run` command line;
//! - [`metrics`]: one case run and measured; [`table`]: the CSV tables;
//! - [`report`]: success rates, intervals, percentiles, worst cases, push recovery;
//! - [`plots`]: heat maps and pitch envelopes; [`output`]: the `-o` folder;
//! - [`shard`]: `--shard K/N` and `rmp sweep merge`.
//!
//! Determinism: a case is a function of the spec and its index; results are collected in
//! case order whatever thread ran them, so 1 or N threads, or N shards merged, write the same
//! bytes.

pub mod cases;
pub mod metrics;
pub mod output;
pub mod plots;
pub mod report;
pub mod shard;
pub mod spec;
pub mod table;

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use rayon::prelude::*;

use cases::Plan;
use metrics::{Envelope, Outcome};
use output::{Meta, Results};
use shard::Shard;
use spec::Spec;
use table::Row;

/// Arguments of `rmp sweep`.
#[derive(Debug, Clone, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    /// `merge`: combine shards.
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    /// The sweep spec (TOML; see examples/sweeps/).
    #[arg(required = true, value_name = "SPEC.toml")]
    pub spec: Option<PathBuf>,
    /// The output folder: table, report, figures (default: `sweep-<spec name>`).
    #[arg(short, long, value_name = "DIR")]
    pub output: Option<PathBuf>,
    /// Worker threads (default: one per core).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Run only shard K of N (cases K-1, K-1+N, …); merge the shards' folders with `rmp sweep
    /// merge`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<Shard>,
    /// Keep the MCAP log of every failed case in DIR (`case-<index>.mcap`, replaced if there;
    /// the case is run again with a log).
    #[arg(long, value_name = "DIR")]
    pub log_failures: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// No progress bar and no summary on stdout.
    #[arg(long, short)]
    pub quiet: bool,
    /// Write no figures.
    #[arg(long)]
    pub no_plots: bool,
}

/// `rmp sweep`'s subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum SweepCommand {
    /// Combine the folders of every shard of one sweep into what the whole run writes.
    Merge(MergeArgs),
}

/// Arguments of `rmp sweep merge`.
#[derive(Debug, Clone, clap::Args)]
pub struct MergeArgs {
    /// The shards' output folders (each written by `rmp sweep SPEC --shard K/N -o DIR`).
    #[arg(required = true, value_name = "DIR")]
    pub inputs: Vec<PathBuf>,
    /// The merged output folder.
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// No summary on stdout.
    #[arg(long, short)]
    pub quiet: bool,
    /// Write no figures.
    #[arg(long)]
    pub no_plots: bool,
}

/// Why a sweep could not run.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The spec is unusable.
    #[error(transparent)]
    Spec(#[from] spec::SpecError),
    /// Anything else, with what and where.
    #[error("rmp sweep: {0}")]
    Other(String),
}

impl From<String> for SweepError {
    fn from(s: String) -> Self {
        SweepError::Other(s)
    }
}

/// How to run a plan's cases.
#[derive(Debug, Clone, Default)]
pub struct RunSettings {
    /// Worker threads (None: rayon's default, one per core).
    pub threads: Option<usize>,
    /// Keep the failed cases' logs here.
    pub log_failures: Option<PathBuf>,
    /// Show a progress bar.
    pub progress: bool,
}

/// Runs the cases `indices` of `plan`; the rows in case order and the envelopes.
pub fn run_cases(
    plan: &Plan,
    indices: &[u64],
    settings: &RunSettings,
) -> Result<(Vec<Row>, BTreeMap<String, Envelope>), String> {
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = settings.threads {
        pool = pool.num_threads(n.max(1));
    }
    let pool = pool
        .build()
        .map_err(|e| format!("cannot start the worker threads: {e}"))?;
    if let Some(d) = &settings.log_failures {
        std::fs::create_dir_all(d).map_err(|e| format!("cannot create {}: {e}", d.display()))?;
    }
    let bar = progress_bar(indices.len() as u64, settings.progress);
    let results: Vec<Result<(Row, Envelope), String>> = pool.install(|| {
        indices
            .par_iter()
            .map(|&i| {
                let r = run_one(plan, i, settings.log_failures.as_deref());
                bar.inc(1);
                r
            })
            .collect()
    });
    bar.finish_and_clear();
    let mut rows = Vec::with_capacity(results.len());
    let mut envelopes: BTreeMap<String, Envelope> = BTreeMap::new();
    for r in results {
        let (row, env) = r?;
        match envelopes.get_mut(&row.controller) {
            Some(acc) => acc.merge(&env),
            None => {
                envelopes.insert(row.controller.clone(), env);
            }
        }
        rows.push(row);
    }
    Ok((rows, envelopes))
}

fn progress_bar(n: u64, enabled: bool) -> indicatif::ProgressBar {
    if !enabled {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(n);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} cases ({per_sec}, ETA {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// Runs case `index` (and again with a log, if it failed and `log_failures` is given).
fn run_one(
    plan: &Plan,
    index: u64,
    log_failures: Option<&Path>,
) -> Result<(Row, Envelope), String> {
    let case = plan.case(index);
    let r = metrics::run_case(plan, &case, None)?;
    if let Some(dir) = log_failures
        && r.metrics.outcome != Outcome::Stood
    {
        let log = dir.join(format!("case-{index}.mcap"));
        let again = metrics::run_case(plan, &case, Some(&log))?;
        if again.metrics != r.metrics {
            eprintln!(
                "rmp sweep: warning: case {index} measured differently when run again with a log ({})",
                log.display()
            );
        }
    }
    let row = Row {
        case: index,
        scenario: case.scenario,
        controller: case.controller.clone(),
        seed: case.seed,
        values: case.values.clone(),
        metrics: r.metrics,
        command: case.command_line(plan),
    };
    Ok((row, r.envelope))
}

/// The default output folder of a spec: `sweep-<file stem>`.
fn default_output(spec: &Path) -> PathBuf {
    let stem = spec
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "spec".into());
    PathBuf::from(format!("sweep-{stem}"))
}

fn print_report(report: &report::Report, json: bool, quiet: bool) {
    if json {
        super::print_stdout(&report.json());
    } else if !quiet {
        super::print_stdout(&report.text());
    }
}

/// Runs `rmp sweep`.
pub fn run(args: Args) -> Result<ExitCode, SweepError> {
    if let Some(SweepCommand::Merge(m)) = args.command {
        return run_merge(m);
    }
    let spec_path = args
        .spec
        .ok_or_else(|| SweepError::Other("give the spec file".into()))?;
    let (spec, spec_text) = Spec::load(&spec_path)?;
    let plan = Plan::new(spec, &spec_path).map_err(|m| spec::SpecError {
        file: spec_path.display().to_string(),
        message: m,
    })?;
    let shard = args.shard.unwrap_or(Shard::WHOLE);
    let indices: Vec<u64> = shard.cases(plan.len()).collect();
    let settings = RunSettings {
        threads: args.threads,
        log_failures: args.log_failures.clone(),
        progress: !args.quiet && !args.json && std::io::stderr().is_terminal(),
    };
    let t0 = Instant::now();
    let (rows, envelopes) = run_cases(&plan, &indices, &settings)?;
    let wall_s = t0.elapsed().as_secs_f64();
    let results = Results {
        spec_text,
        meta: Meta {
            spec_path: spec_path.display().to_string(),
            sweep_cases: plan.len(),
            shard: args.shard,
        },
        rows,
        envelopes,
    };
    let dir = args.output.unwrap_or_else(|| default_output(&spec_path));
    let (report, _) = results.write(&plan.spec, &dir, !args.no_plots)?;
    print_report(&report, args.json, args.quiet);
    if !args.quiet {
        let threads = args.threads.unwrap_or_else(rayon::current_num_threads);
        eprintln!(
            "rmp sweep: {} cases in {wall_s:.1} s ({:.1} cases/s, {threads} threads){}; results in {}",
            indices.len(),
            indices.len() as f64 / wall_s.max(1e-9),
            match args.shard {
                Some(s) => format!(", shard {}/{}", s.k, s.n),
                None => String::new(),
            },
            dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn run_merge(m: MergeArgs) -> Result<ExitCode, SweepError> {
    let parts = m
        .inputs
        .iter()
        .map(|d| Results::read(d).map(|(s, r)| (d.clone(), s, r)))
        .collect::<Result<Vec<_>, _>>()?;
    let (spec, merged) = shard::merge(parts)?;
    let (report, _) = merged.write(&spec, &m.output, !m.no_plots)?;
    print_report(&report, m.json, m.quiet);
    if !m.quiet {
        eprintln!(
            "rmp sweep merge: {} shards, {} cases; results in {}",
            m.inputs.len(),
            merged.rows.len(),
            m.output.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
