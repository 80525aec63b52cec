//! `rmp bench sweep`: `rmp sweep`'s throughput on one worker thread and on N (default: one per
//! core), as cases per second and their ratio (the issue's target: ≥ 1.8 on two cores).
//!
//! The runs alternate (1, N, 1, N, …) and the ratio is the median of each pair's ratio, so a
//! machine that slows down or speeds up during the bench moves both sides of a pair alike:
//! criterion's bench (`benches/sweep_throughput.rs`) measures one side after the other and
//! gave 1.69× and 2.2× a few minutes apart on the same quiet machine.
//!
//! The machine's own ceiling is measured beside it: the same cases as one `rmp sweep` process,
//! then as N processes at once (`--shard k/N`, sharing nothing: no allocator, no cache line, no
//! thread pool). What the threads reach of that ceiling is the sweep's own efficiency; the
//! ceiling itself is the cores'. (On this 2-vCPU VM one vCPU runs the same work 0–45 % slower
//! than the other from minute to minute, with no steal time reported.)

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::sweep::{RunSettings, cases::Plan, run_cases, spec::Spec};

/// The default bench spec: two tractor controllers, pushes of 10..33 N·s at 2 s, 10 s runs
/// (the length the issue's "10,000 cases of 10 s" asks about).
pub const DEFAULT_SPEC: &str = r#"
seed = 1
controllers = ["lqr-regulator", "lqr-recovery"]
mode = "tractor"
duration_s = 10.0
faults = ["impulse@2={impulse_n_s}"]
[grid]
impulse_n_s = { from = 10.0, to = 33.0, step = 1.0 }
"#;

/// The report.
#[derive(Debug, Serialize)]
pub struct SweepBenchReport {
    /// The spec (`built-in` for [`DEFAULT_SPEC`]).
    pub spec: String,
    /// Cases per run.
    pub cases: u64,
    /// Robot time of one case, s.
    pub case_duration_s: f64,
    /// Worker threads of the parallel side.
    pub threads: usize,
    /// Runs of each side.
    pub repeats: usize,
    /// Cases per second on one thread, each run.
    pub one_thread_cases_per_s: Vec<f64>,
    /// Cases per second on `threads`, each run.
    pub n_threads_cases_per_s: Vec<f64>,
    /// Medians of the two.
    pub one_thread_median_cases_per_s: f64,
    /// Median on `threads`.
    pub n_threads_median_cases_per_s: f64,
    /// Median of the pairs' ratios (N threads / 1 thread).
    pub speedup_median: f64,
    /// The target speedup (1.8 on two cores: 90 % of each added core).
    pub target_speedup: f64,
    /// Minutes a sweep of 10,000 such cases takes at the N-thread median.
    pub ten_thousand_cases_min: f64,
    /// The machine's ceiling, each repeat: one `rmp sweep` process's wall time over N shard
    /// processes' at once (0 when `--no-ceiling`).
    pub process_speedups: Vec<f64>,
    /// Median of `process_speedups`.
    pub process_speedup_median: f64,
    /// Median of each repeat's thread speedup over its process speedup: the sweep's own
    /// parallel efficiency against what the cores gave at that moment.
    pub efficiency_vs_processes_median: f64,
}

impl SweepBenchReport {
    /// A line of text.
    pub fn text(&self) -> String {
        format!(
            "rmp sweep, {} cases of {:.0} s ({}): 1 thread {:.1} cases/s, {} threads {:.1} cases/s (medians of {}); speedup {:.2} (median of the pairs; target ≥ {:.2}); the machine's ceiling ({} processes at once) {:.2}, reached at {:.0} %; 10,000 such cases: {:.1} min\n",
            self.cases,
            self.case_duration_s,
            self.spec,
            self.one_thread_median_cases_per_s,
            self.threads,
            self.n_threads_median_cases_per_s,
            self.repeats,
            self.speedup_median,
            self.target_speedup,
            self.threads,
            self.process_speedup_median,
            self.efficiency_vs_processes_median * 100.0,
            self.ten_thousand_cases_min
        )
    }
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    if v.is_empty() {
        0.0
    } else {
        rmp_log::quantile::median(&mut v)
    }
}

/// Runs every case of `plan` on `threads` threads; cases per second of wall time.
fn cases_per_s(plan: &Plan, cases: &[u64], threads: usize) -> Result<f64, String> {
    let settings = RunSettings {
        threads: Some(threads),
        ..Default::default()
    };
    let t0 = Instant::now();
    run_cases(plan, cases, &settings)?;
    Ok(cases.len() as f64 / t0.elapsed().as_secs_f64().max(1e-9))
}

/// Wall time of `n` `rmp sweep SPEC --threads 1` processes at once, each one shard of `n`
/// (the whole spec when `n` is 1), s.
fn processes_wall_s(spec: &Path, n: usize, scratch: &Path) -> Result<f64, String> {
    let exe =
        std::env::current_exe().map_err(|e| format!("cannot find the rmp executable: {e}"))?;
    let t0 = Instant::now();
    let mut children = Vec::with_capacity(n);
    for k in 1..=n {
        let mut cmd = std::process::Command::new(&exe);
        cmd.arg("sweep")
            .arg(spec)
            .args(["--threads", "1", "--quiet", "--no-plots", "-o"])
            .arg(scratch.join(format!("shard-{k}")))
            .stdout(std::process::Stdio::null());
        if n > 1 {
            cmd.args(["--shard", &format!("{k}/{n}")]);
        }
        match cmd.spawn() {
            Ok(c) => children.push(c),
            Err(e) => {
                // No orphan keeps sweeping after the bench gave up.
                for mut c in children {
                    let _ = c.kill();
                    let _ = c.wait();
                }
                return Err(format!("cannot start {}: {e}", exe.display()));
            }
        }
    }
    // Every child waited for, then the first failure named.
    let statuses: Vec<_> = children.iter_mut().map(|c| c.wait()).collect();
    let wall_s = t0.elapsed().as_secs_f64();
    for s in statuses {
        match s {
            Ok(st) if st.success() => {}
            Ok(st) => return Err(format!("an rmp sweep process ended with {st}")),
            Err(e) => return Err(format!("rmp sweep process: {e}")),
        }
    }
    Ok(wall_s)
}

/// A scratch folder for the ceiling's processes: the spec and their outputs; removed on drop.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The bench: `spec` (a file, or [`DEFAULT_SPEC`]), `repeats` alternating pairs of one and
/// `threads` (default: one per core) worker threads, each followed by the machine's ceiling
/// (one process, then `threads` shard processes) unless `ceiling` is false.
pub fn sweep_bench(
    spec: Option<&Path>,
    threads: Option<usize>,
    repeats: usize,
    ceiling: bool,
) -> Result<SweepBenchReport, String> {
    let (text, name, path) = match spec {
        Some(p) => (
            std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?,
            p.display().to_string(),
            p.to_path_buf(),
        ),
        None => (
            DEFAULT_SPEC.to_string(),
            "built-in".to_string(),
            PathBuf::from("bench-sweep.toml"),
        ),
    };
    let parsed = Spec::parse(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let duration = parsed.duration_s;
    let plan = Plan::new(parsed, &path).map_err(|e| format!("{}: {e}", path.display()))?;
    let cases: Vec<u64> = (0..plan.len()).collect();
    let n = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let scratch =
        Scratch(std::env::temp_dir().join(format!("rmp-bench-sweep-{}", std::process::id())));
    let spec_file = scratch.0.join("spec.toml");
    if ceiling {
        std::fs::create_dir_all(&scratch.0)
            .and_then(|()| std::fs::write(&spec_file, &text))
            .map_err(|e| format!("cannot write {}: {e}", spec_file.display()))?;
    }
    // One unmeasured run: page faults, caches, the allocator's first arenas.
    cases_per_s(&plan, &cases, n)?;
    let (mut one, mut many, mut procs) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..repeats {
        one.push(cases_per_s(&plan, &cases, 1)?);
        many.push(cases_per_s(&plan, &cases, n)?);
        if ceiling {
            let alone = processes_wall_s(&spec_file, 1, &scratch.0)?;
            let together = processes_wall_s(&spec_file, n, &scratch.0)?;
            procs.push(alone / together.max(1e-9));
        }
    }
    let ratios: Vec<f64> = one.iter().zip(&many).map(|(a, b)| b / a).collect();
    let efficiency: Vec<f64> = ratios.iter().zip(&procs).map(|(t, p)| t / p).collect();
    let n_median = median(&many);
    Ok(SweepBenchReport {
        spec: name,
        cases: cases.len() as u64,
        case_duration_s: duration,
        threads: n,
        repeats,
        one_thread_median_cases_per_s: median(&one),
        n_threads_median_cases_per_s: n_median,
        speedup_median: median(&ratios),
        target_speedup: 1.0 + 0.8 * (n as f64 - 1.0),
        ten_thousand_cases_min: 10_000.0 / n_median.max(1e-9) / 60.0,
        one_thread_cases_per_s: one,
        n_threads_cases_per_s: many,
        process_speedup_median: median(&procs),
        efficiency_vs_processes_median: median(&efficiency),
        process_speedups: procs,
    })
}
