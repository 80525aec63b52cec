//! `rmp bench`: the executor's speed and timing targets as a report (never timed unit tests:
//! machines are shared and noisy). Medians over repeats, ratios to the targets.
//!
//! - `rmp bench virtual`: `rmp run` in virtual time with full MCAP logging — robot time per
//!   wall time (target ≥ 1000× with the Oriolo tracker, ≥ 30× with an MPC), peak memory
//!   (target ≤ 50 MB).
//! - `rmp bench realtime`: a simulated run paced at wall-clock speed — wake-up jitter p99
//!   (target ≤ 200 µs), overruns (target 0), status-set-complete → command-written latency p99
//!   (target ≤ 100 µs with LQR).
//! - `rmp bench realtime --live-clients N`: the same with the live Foxglove server on, without
//!   and with N subscribed WebSocket clients — the loop's CPU per cycle and its difference
//!   (target ≤ +2 µs with 4 clients) — and a client's `/cmd_vel` → 0x413 on the bus latency
//!   p99 (target one period plus 2 ms). See [`super::bench_live`].
//! - `rmp bench sweep`: `rmp sweep`'s cases per second on one thread and on every core, and
//!   the speedup (target ≥ 1.8 on two cores). See [`super::bench_sweep`].

use std::path::PathBuf;
use std::process::ExitCode;

use serde::Serialize;

use super::print_stdout;
use super::run::{Args as RunArgs, BusChoice, RunError, RunOptions, execute, prepare_config};
use rmp_log::LogCompressionSetting;
use rmp_runtime::supervisor::DriveMode;

/// Arguments of `rmp bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Which benchmark.
    #[command(subcommand)]
    pub which: Which,
    /// Print the report as JSON.
    #[arg(long, global = true)]
    pub json: bool,
}

/// A whole number within `range`, or what is wrong with `text`.
fn count_within(text: &str, range: std::ops::RangeInclusive<usize>) -> Result<usize, String> {
    let n: usize = text
        .parse()
        .map_err(|_| format!("`{text}` is not a whole number"))?;
    if range.contains(&n) {
        Ok(n)
    } else {
        Err(format!(
            "must be within {}..={}, got {n}",
            range.start(),
            range.end()
        ))
    }
}

/// `--repeats`: a count in 1..=1000 (0 runs would report a median of nothing).
fn repeat_count(text: &str) -> Result<usize, String> {
    count_within(text, 1..=1000)
}

/// `--live-clients`: 1..=64 WebSocket clients.
fn client_count(text: &str) -> Result<usize, String> {
    count_within(text, 1..=64)
}

/// `--threads`: 1..=1024 worker threads.
fn thread_count(text: &str) -> Result<usize, String> {
    count_within(text, 1..=1024)
}

/// `--duration`: finite seconds > 0 (0 would mean "until SIGINT", a bench that never ends).
fn positive_seconds(text: &str) -> Result<f64, String> {
    let v: f64 = text
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))?;
    if v.is_finite() && v > 0.0 && v <= 86_400.0 {
        Ok(v)
    } else {
        Err(format!("must be within (0, 86400] s, got {text}"))
    }
}

/// The benchmarks.
#[derive(Debug, clap::Subcommand)]
pub enum Which {
    /// Virtual-time runs with full logging: speed and peak memory.
    Virtual {
        /// Controllers to run (`NAME` or `NAME@tractor`); default: oriolo-tracker, mpc-tracker,
        /// mpc-balance@tractor.
        #[arg(long = "controller", value_name = "NAME[@MODE]")]
        controllers: Vec<String>,
        /// Robot time per run, s (> 0).
        #[arg(long, default_value_t = 60.0, value_parser = positive_seconds)]
        duration: f64,
        /// Runs per controller, 1..=1000 (the median is reported).
        #[arg(long, default_value_t = 3, value_parser = repeat_count)]
        repeats: usize,
        /// Directory for the logs (deleted afterwards).
        #[arg(long, value_name = "DIR")]
        log_dir: Option<PathBuf>,
        /// Run without a log (the loop's own speed, for comparison).
        #[arg(long)]
        no_log: bool,
        /// Chunk compression of the logs (`run.log_compression`; `auto` is none in virtual
        /// time).
        #[arg(long, value_enum, default_value_t = LogCompressionSetting::Auto)]
        log_compression: LogCompressionSetting,
    },
    /// A simulated run at wall-clock speed: jitter, overruns, latency.
    Realtime {
        /// Controller.
        #[arg(long, default_value = "lqr-regulator")]
        controller: String,
        /// Mode.
        #[arg(long, default_value = "tractor")]
        mode: DriveMode,
        /// Robot (= wall) time, s (> 0).
        #[arg(long, default_value_t = 60.0, value_parser = positive_seconds)]
        duration: f64,
        /// Busy-wait before each deadline, µs (the executor's default).
        #[arg(long, default_value_t = 300)]
        spin_us: u64,
        /// SCHED_FIFO priority (needs CAP_SYS_NICE).
        #[arg(long)]
        rt_priority: Option<u8>,
        /// Initial pitch, rad (the LQR balances from it).
        #[arg(long, default_value_t = 0.035, allow_hyphen_values = true)]
        pitch: f64,
        /// Write the log here (default: a temporary file, deleted; not with --live-clients).
        #[arg(long, value_name = "PATH")]
        log: Option<PathBuf>,
        /// Run with the live Foxglove server on, without and with N subscribed WebSocket
        /// clients (loop CPU per cycle), then with controller `external` in balance mode and
        /// N clients, one publishing `/cmd_vel` steps (publish → 0x413 latency): three runs
        /// of `--duration` each.
        #[arg(long, value_name = "N", value_parser = client_count)]
        live_clients: Option<usize>,
    },
    /// `rmp sweep`'s cases per second on one thread and on N, alternating, and the speedup.
    Sweep {
        /// A sweep spec (default: a built-in one, 48 tractor cases of 10 s with pushes).
        #[arg(value_name = "SPEC.toml")]
        spec: Option<PathBuf>,
        /// Worker threads of the parallel side (default: one per core).
        #[arg(long, value_name = "N", value_parser = thread_count)]
        threads: Option<usize>,
        /// Pairs of runs (1 thread, N threads), 1..=1000 (medians are reported).
        #[arg(long, default_value_t = 5, value_parser = repeat_count)]
        repeats: usize,
        /// Skip the machine's ceiling (the same cases as N `rmp sweep` processes at once).
        #[arg(long)]
        no_ceiling: bool,
    },
}

/// One virtual-time benchmark line.
#[derive(Debug, Serialize)]
pub struct VirtualResult {
    /// Controller.
    pub controller: String,
    /// Mode.
    pub mode: String,
    /// Robot time per run, s.
    pub robot_time_s: f64,
    /// Chunk compression of the logs (`none` for a run without a log).
    pub log_compression: &'static str,
    /// Wall time of each run, s.
    pub wall_s: Vec<f64>,
    /// Median wall time, s.
    pub wall_median_s: f64,
    /// Robot time / median wall time (log completion included).
    pub speed_x_realtime: f64,
    /// Robot time / median wall time of the loop alone.
    pub loop_speed_x_realtime: f64,
    /// Target speed.
    pub target_x_realtime: f64,
    /// Speed / target.
    pub ratio_to_target: f64,
    /// Log records written per run.
    pub log_records: u64,
    /// Log records dropped.
    pub log_dropped: u64,
    /// Log size, bytes.
    pub log_bytes: u64,
    /// Median CPU time of the control thread per cycle (loop, simulator, logging's
    /// control-thread side), µs: robust against a loaded machine, unlike wall time.
    pub loop_cpu_us_per_cycle: f64,
    /// Median CPU time of the log writer thread per cycle (JSON, MCAP, compression, I/O), µs.
    pub writer_cpu_us_per_cycle: f64,
    /// Log records the writer turns out per second of its own CPU time (median run).
    pub writer_records_per_cpu_s: f64,
    /// Median wall time of opening the log (file, header, metadata, first sync), ms; not in
    /// `wall_s`.
    pub log_open_ms: f64,
    /// Median wall time from the loop's end to the log being closed (the writer's backlog,
    /// then the summary and final sync), ms; part of `wall_s`.
    pub log_close_ms: f64,
    /// Of that, the median time of closing the file itself (summary section, footer, final
    /// sync), ms.
    pub log_finish_ms: f64,
    /// Controller compute (whole cycle) median / p99, µs.
    pub cycle_compute_median_us: f64,
    /// p99, µs.
    pub cycle_compute_p99_us: f64,
    /// Safe stops (should be 0).
    pub safe_stops: u64,
}

/// The virtual-time report.
#[derive(Debug, Serialize)]
pub struct VirtualReport {
    /// Lines.
    pub runs: Vec<VirtualResult>,
    /// Peak RSS of the process over all runs, MB.
    pub peak_rss_mb: f64,
    /// Target peak RSS, MB.
    pub target_peak_rss_mb: f64,
}

/// The real-time report.
#[derive(Debug, Serialize)]
pub struct RealtimeReport {
    /// Controller.
    pub controller: String,
    /// Mode.
    pub mode: String,
    /// Wall time, s.
    pub duration_s: f64,
    /// Cycles.
    pub cycles: u64,
    /// Wake-up jitter median, µs.
    pub jitter_median_us: f64,
    /// Wake-up jitter p99, µs.
    pub jitter_p99_us: f64,
    /// Wake-up jitter max, µs.
    pub jitter_max_us: f64,
    /// Target jitter p99, µs.
    pub target_jitter_p99_us: f64,
    /// Overruns.
    pub overruns: u64,
    /// Skipped cycles.
    pub skipped_cycles: u64,
    /// Status-complete → command-written latency median, µs.
    pub latency_median_us: f64,
    /// p99, µs.
    pub latency_p99_us: f64,
    /// Max, µs.
    pub latency_max_us: f64,
    /// Target latency p99, µs.
    pub target_latency_p99_us: f64,
    /// Cycle compute median / p99, µs.
    pub compute_median_us: f64,
    /// p99, µs.
    pub compute_p99_us: f64,
    /// Period p99 deviation from 10 ms, µs.
    pub period_p99_us: f64,
    /// Log records dropped (the loop never waits for the log).
    pub log_dropped: u64,
    /// Spin window, µs.
    pub spin_us: u64,
    /// SCHED_FIFO priority in force.
    pub rt_priority: Option<u8>,
    /// Max |pitch| after arming, degrees.
    pub max_pitch_deg: f64,
    /// Safe stops.
    pub safe_stops: u64,
}

/// The median of the repeats (the reports' one rule: [`rmp_log::quantile`]); 0 for none.
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        rmp_log::quantile::median(v)
    }
}

fn virtual_bench(
    controllers: &[String],
    duration: f64,
    repeats: usize,
    log_dir: Option<PathBuf>,
    no_log: bool,
    log_compression: LogCompressionSetting,
) -> Result<VirtualReport, RunError> {
    let defaults = [
        "oriolo-tracker".to_string(),
        "mpc-tracker".to_string(),
        "mpc-balance@tractor".to_string(),
    ];
    let list: &[String] = if controllers.is_empty() {
        &defaults
    } else {
        controllers
    };
    let dir = log_dir
        .unwrap_or_else(|| std::env::temp_dir().join(format!("rmp-bench-{}", std::process::id())));
    if !no_log {
        std::fs::create_dir_all(&dir).map_err(|source| rmp_log::LogError::Io {
            path: dir.clone(),
            source,
        })?;
    }
    let mut runs = Vec::new();
    for spec in list {
        let (name, mode) = match spec.split_once('@') {
            Some((n, m)) => (
                n.to_string(),
                m.parse::<DriveMode>().map_err(|message| RunError::Arg {
                    option: "--controller",
                    message,
                })?,
            ),
            None => (spec.clone(), DriveMode::Balance),
        };
        let args = RunArgs {
            controller: Some(name.clone()),
            mode: Some(mode),
            duration: Some(duration),
            x0: (mode == DriveMode::Tractor).then(|| "0,0,0,0.035".to_string()),
            ..RunArgs::default()
        };
        let mut cfg = prepare_config(&args)?;
        cfg.run.log_compression = log_compression;
        let mut walls = Vec::new();
        let mut loops = Vec::new();
        let mut loop_cpu = Vec::new();
        let mut writer_cpu = Vec::new();
        let mut opens = Vec::new();
        let mut closes = Vec::new();
        let mut finishes = Vec::new();
        let mut last = None;
        for i in 0..repeats {
            let path = dir.join(format!("{name}-{i}.mcap"));
            let opts = RunOptions {
                bus: BusChoice::Sim,
                realtime: false,
                log_path: (!no_log).then(|| path.clone()),
                // The bench's own scratch files, reused run after run.
                overwrite_log: true,
                progress: false,
                signals: false,
                duration_s: Some(duration),
                live: None,
                wait_for_robot: false,
            };
            let cpu0 = rmp_log::thread_cpu_ns();
            let out = execute(&cfg, &opts)?;
            let cpu = rmp_log::thread_cpu_ns().saturating_sub(cpu0);
            let cycles = out.report.timing.cycles.max(1) as f64;
            loop_cpu.push(cpu as f64 * 1e-3 / cycles);
            if let Some((_, s)) = &out.log {
                writer_cpu.push(s.writer_cpu_ns as f64 * 1e-3 / cycles);
                opens.push(s.open_ns as f64 * 1e-6);
                finishes.push(s.finish_ns as f64 * 1e-6);
            }
            closes.push((out.wall_s - out.loop_wall_s) * 1e3);
            walls.push(out.wall_s);
            loops.push(out.loop_wall_s);
            let _ = std::fs::remove_file(&path);
            last = Some(out);
        }
        let out = last.expect("at least one run");
        let w = median(&mut walls.clone());
        let target = if name.starts_with("mpc") {
            30.0
        } else {
            1000.0
        };
        let speed = out.report.duration_s / w;
        let (records, dropped, bytes) = out
            .log
            .as_ref()
            .map_or((0, 0, 0), |(_, s)| (s.written, s.dropped, s.bytes));
        runs.push(VirtualResult {
            controller: name,
            mode: mode.as_str().into(),
            robot_time_s: out.report.duration_s,
            log_compression: if no_log {
                "none"
            } else {
                log_compression.resolve(true).as_str()
            },
            wall_s: walls,
            wall_median_s: w,
            speed_x_realtime: speed,
            loop_speed_x_realtime: out.report.duration_s / median(&mut loops),
            target_x_realtime: target,
            ratio_to_target: speed / target,
            log_records: records,
            log_dropped: dropped,
            log_bytes: bytes,
            loop_cpu_us_per_cycle: median(&mut loop_cpu),
            writer_cpu_us_per_cycle: median(&mut writer_cpu),
            writer_records_per_cpu_s: {
                let per_cycle_us = median(&mut writer_cpu.clone());
                let cycles = out.report.timing.cycles.max(1) as f64;
                if per_cycle_us > 0.0 {
                    records as f64 / (per_cycle_us * 1e-6 * cycles)
                } else {
                    0.0
                }
            },
            log_open_ms: median(&mut opens),
            log_close_ms: median(&mut closes),
            log_finish_ms: median(&mut finishes),
            cycle_compute_median_us: out.report.timing.compute.median_s * 1e6,
            cycle_compute_p99_us: out.report.timing.compute.p99_s * 1e6,
            safe_stops: out.report.counters.safe_stops,
        });
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(VirtualReport {
        runs,
        peak_rss_mb: super::run::peak_rss_bytes().unwrap_or(0) as f64 / 1e6,
        target_peak_rss_mb: 50.0,
    })
}

/// `rmp run`'s arguments for a simulated real-time bench run from `pitch` (rad) at rest.
fn realtime_args(
    controller: &str,
    mode: DriveMode,
    duration: f64,
    spin_us: u64,
    rt_priority: Option<u8>,
    pitch: f64,
) -> RunArgs {
    RunArgs {
        controller: Some(controller.to_string()),
        mode: Some(mode),
        duration: Some(duration),
        x0: Some(format!("0,0,0,{pitch}")),
        spin_us: Some(spin_us),
        rt_priority,
        ..RunArgs::default()
    }
}

#[allow(clippy::too_many_arguments)]
fn realtime_bench(
    controller: &str,
    mode: DriveMode,
    duration: f64,
    spin_us: u64,
    rt_priority: Option<u8>,
    pitch: f64,
    log: Option<PathBuf>,
) -> Result<RealtimeReport, RunError> {
    let args = realtime_args(controller, mode, duration, spin_us, rt_priority, pitch);
    let cfg = prepare_config(&args)?;
    let tmp = log.is_none();
    let path = log.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("rmp-bench-rt-{}.mcap", std::process::id()))
    });
    let opts = RunOptions {
        bus: BusChoice::Sim,
        realtime: true,
        log_path: Some(path.clone()),
        // A temporary file of the bench's own may be replaced; a --log the user named is not.
        overwrite_log: tmp,
        progress: false,
        signals: true,
        duration_s: Some(duration),
        live: None,
        wait_for_robot: false,
    };
    let out = execute(&cfg, &opts)?;
    if tmp {
        let _ = std::fs::remove_file(&path);
    }
    let t = &out.report.timing;
    let us = |s: f64| s * 1e6;
    Ok(RealtimeReport {
        controller: controller.to_string(),
        mode: mode.as_str().into(),
        duration_s: out.report.duration_s,
        cycles: t.cycles,
        jitter_median_us: us(t.wake_jitter.median_s),
        jitter_p99_us: us(t.wake_jitter.p99_s),
        jitter_max_us: us(t.wake_jitter.max_s),
        target_jitter_p99_us: 200.0,
        overruns: t.overruns,
        skipped_cycles: t.skipped_cycles,
        latency_median_us: us(t.status_to_command.median_s),
        latency_p99_us: us(t.status_to_command.p99_s),
        latency_max_us: us(t.status_to_command.max_s),
        target_latency_p99_us: 100.0,
        compute_median_us: us(t.compute.median_s),
        compute_p99_us: us(t.compute.p99_s),
        period_p99_us: us(t.period.p99_s),
        log_dropped: out.log.as_ref().map_or(0, |(_, s)| s.dropped),
        spin_us,
        rt_priority,
        max_pitch_deg: out.report.motion.max_abs_pitch_rad.to_degrees(),
        safe_stops: out.report.counters.safe_stops,
    })
}

/// `rmp bench realtime --live-clients N`: the bench's controller for the CPU runs, `external`
/// in balance mode (same spin and priority) for the latency run.
fn live_bench(
    controller: &str,
    mode: DriveMode,
    duration: f64,
    spin_us: u64,
    rt_priority: Option<u8>,
    pitch: f64,
    clients: usize,
) -> Result<super::bench_live::LiveReport, RunError> {
    let args = realtime_args(controller, mode, duration, spin_us, rt_priority, pitch);
    let cfg = prepare_config(&args)?;
    let latency_args = RunArgs {
        controller: Some("external".into()),
        mode: Some(DriveMode::Balance),
        x0: None,
        ..args
    };
    let latency_cfg = prepare_config(&latency_args)?;
    super::bench_live::live_bench(&cfg, &latency_cfg, duration, clients)
}

/// Runs `rmp bench`.
pub fn run(args: Args) -> Result<ExitCode, RunError> {
    match args.which {
        Which::Virtual {
            controllers,
            duration,
            repeats,
            log_dir,
            no_log,
            log_compression,
        } => {
            let r = virtual_bench(
                &controllers,
                duration,
                repeats,
                log_dir,
                no_log,
                log_compression,
            )?;
            let text = report_text(args.json, &r, virtual_text);
            print_stdout(&text);
        }
        Which::Realtime {
            controller,
            mode,
            duration,
            spin_us,
            rt_priority,
            pitch,
            log,
            live_clients,
        } => {
            let text = match live_clients {
                Some(clients) => {
                    if log.is_some() {
                        return Err(RunError::Arg {
                            option: "--log",
                            message:
                                "not with --live-clients (three runs, each with its own temporary log)"
                                    .into(),
                        });
                    }
                    let r = live_bench(
                        &controller,
                        mode,
                        duration,
                        spin_us,
                        rt_priority,
                        pitch,
                        clients,
                    )?;
                    report_text(args.json, &r, super::bench_live::LiveReport::text)
                }
                None => {
                    let r = realtime_bench(
                        &controller,
                        mode,
                        duration,
                        spin_us,
                        rt_priority,
                        pitch,
                        log,
                    )?;
                    report_text(args.json, &r, realtime_text)
                }
            };
            print_stdout(&text);
        }
        Which::Sweep {
            spec,
            threads,
            repeats,
            no_ceiling,
        } => {
            let r = super::bench_sweep::sweep_bench(spec.as_deref(), threads, repeats, !no_ceiling)
                .map_err(|message| RunError::Arg {
                    option: "SPEC.toml",
                    message,
                })?;
            print_stdout(&report_text(
                args.json,
                &r,
                super::bench_sweep::SweepBenchReport::text,
            ));
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The report as pretty JSON (`--json`) or as the text `text` makes of it; ends in a newline.
fn report_text<R: Serialize>(json: bool, r: &R, text: impl FnOnce(&R) -> String) -> String {
    if json {
        let mut t = serde_json::to_string_pretty(r).unwrap_or_default();
        t.push('\n');
        t
    } else {
        text(r)
    }
}

/// One line of `rmp bench realtime`'s text report.
fn realtime_text(r: &RealtimeReport) -> String {
    format!(
        "{} ({}) {:.1} s real time, {} cycles: wake-up jitter median {:.0} µs, p99 {:.0} µs (target ≤ {:.0}), max {:.0} µs; overruns {} (skipped {}); status→command latency median {:.1} µs, p99 {:.1} µs (target ≤ {:.0}), max {:.1} µs; compute p99 {:.1} µs; log drops {}\n",
        r.controller,
        r.mode,
        r.duration_s,
        r.cycles,
        r.jitter_median_us,
        r.jitter_p99_us,
        r.target_jitter_p99_us,
        r.jitter_max_us,
        r.overruns,
        r.skipped_cycles,
        r.latency_median_us,
        r.latency_p99_us,
        r.target_latency_p99_us,
        r.latency_max_us,
        r.compute_p99_us,
        r.log_dropped
    )
}

/// `rmp bench virtual`'s text report: a line per controller, then the peak memory.
fn virtual_text(r: &VirtualReport) -> String {
    let mut text = String::new();
    for x in &r.runs {
        text.push_str(&format!(
            "{:<18} {:<8} {:>6.1} s robot in {:.3} s wall (median of {}): {:>7.0}x real time (loop alone {:.0}x; target {:.0}x, ratio {:.2}); log {} records, {} dropped, {:.1} MB ({})\n",
            x.controller,
            x.mode,
            x.robot_time_s,
            x.wall_median_s,
            x.wall_s.len(),
            x.speed_x_realtime,
            x.loop_speed_x_realtime,
            x.target_x_realtime,
            x.ratio_to_target,
            x.log_records,
            x.log_dropped,
            x.log_bytes as f64 / 1e6,
            x.log_compression
        ));
        text.push_str(&format!(
            "{:<27} CPU per cycle: loop {:.2} µs, log writer {:.2} µs ({:.0} records/s of writer CPU); log open {:.1} ms, close {:.1} ms (file {:.1} ms)\n",
            "",
            x.loop_cpu_us_per_cycle,
            x.writer_cpu_us_per_cycle,
            x.writer_records_per_cpu_s,
            x.log_open_ms,
            x.log_close_ms,
            x.log_finish_ms
        ));
    }
    text.push_str(&format!(
        "peak memory (VmHWM): {:.1} MB (target ≤ {:.0} MB)\n",
        r.peak_rss_mb, r.target_peak_rss_mb
    ));
    text
}
