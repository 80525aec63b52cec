//! The phase lock in real time against the simulator paced by `CLOCK_MONOTONIC`
//! (`SimBus::realtime`), whose CU clock drifts by ±500 ppm from an arbitrary phase.
//!
//! The witness is the simulator's own clock: every 0x413 is stamped with the simulator's time
//! when it reached the firmware, and the RMP period it fell in is that time divided by the
//! status period (the simulator emits a set at every multiple of it). Locked, each period holds
//! exactly one command. The bounds are loose (a shared, loaded machine: wake-ups late by
//! milliseconds happen and are the overrun policy's, not the lock's); the 1 ms status-age goal
//! is measured by `rmp run --realtime --json` (`timing.status_age`), not asserted here.

use std::collections::BTreeMap;
use std::path::PathBuf;

use rmp_can::RawFrame;
use rmp_cli::cmd::run::{build_control, build_sim};
use rmp_cli::config::Config;
use rmp_log::{LogOptions, LogWriter, TimingRecord, read_log};
use rmp_runtime::bus::sim::SimBus;
use rmp_runtime::bus::{Bus, BusEvent, RecvError, SendError, Truth};
use rmp_runtime::clock::MonotonicClock;
use rmp_runtime::executor::{Executor, RunReport, RunSignals};

/// The real-time simulator bus, recording the simulator's time of every command. With
/// `read_times` it stamps each frame with the time it was read, as a USB serial link does (no
/// kernel arrival times): a set found waiting at the wake-up then says only that it came before.
struct Witness {
    inner: SimBus,
    command_sim_ns: Vec<u64>,
    read_times: bool,
    last_read: Option<std::time::SystemTime>,
}

impl Bus for Witness {
    fn describe(&self) -> &str {
        "sim"
    }
    fn sync(&mut self, t_s: f64) {
        self.inner.sync(t_s)
    }
    fn try_recv(&mut self) -> Result<Option<BusEvent>, RecvError> {
        self.last_read = Some(std::time::SystemTime::now());
        self.inner.try_recv()
    }
    fn try_send(&mut self, frame: &RawFrame) -> Result<(), SendError> {
        let r = self.inner.try_send(frame);
        self.command_sim_ns.push(self.inner.simulator().now_ns());
        r
    }
    fn last_receive_time(&self) -> Option<std::time::SystemTime> {
        if self.read_times {
            self.last_read
        } else {
            self.inner.last_receive_time()
        }
    }
    fn receive_times_are_arrivals(&self) -> bool {
        !self.read_times && self.inner.receive_times_are_arrivals()
    }
    fn wait_readable(&mut self, timeout: std::time::Duration) -> bool {
        self.inner.wait_readable(timeout)
    }
    fn truth(&self) -> Option<Truth> {
        self.inner.truth()
    }
}

fn scratch(name: &str) -> PathBuf {
    let base = std::env::var_os("CARGO_TARGET_TMPDIR")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    base.join(format!("rmp-phase-{}-{name}.mcap", std::process::id()))
}

/// What a run gave: the report, the simulator's time of each command, the log's events
/// (kind, t_s) and its timing records.
type Outcome = (RunReport, Vec<u64>, Vec<(String, f64)>, Vec<TimingRecord>);

/// How the link stamps what it receives.
#[derive(Clone, Copy, PartialEq)]
enum Stamps {
    /// When the frame reached the host (a kernel timestamp: CAN).
    Arrivals,
    /// When it was read (a USB serial link).
    ReadTimes,
}

/// A real-time run of `duration_s` with the CU clock at `ppm` from `phase_s`; the report,
/// the simulator's time of each command, and the log's events (kind, t_s).
fn run(
    name: &str,
    ppm: f64,
    phase_s: f64,
    duration_s: f64,
    faults: &[&str],
    lock: bool,
) -> Outcome {
    run_with(
        name,
        ppm,
        phase_s,
        duration_s,
        faults,
        lock,
        Stamps::Arrivals,
    )
}

/// [`run`] on a link with the given receive stamps.
fn run_with(
    name: &str,
    ppm: f64,
    phase_s: f64,
    duration_s: f64,
    faults: &[&str],
    lock: bool,
    stamps: Stamps,
) -> Outcome {
    let mut cfg = Config::default();
    cfg.run.duration_s = duration_s;
    cfg.sim.clock_drift_ppm = ppm;
    cfg.sim.clock_phase_s = phase_s;
    cfg.sim.faults = faults.iter().map(|f| f.to_string()).collect();
    cfg.executor.phase_lock = lock;
    cfg.validate(None, None).expect("valid config");
    let (control, supervisor) = build_control(&cfg).expect("control");
    let bus = Witness {
        inner: SimBus::realtime(build_sim(&cfg).expect("sim")),
        command_sim_ns: Vec::new(),
        read_times: stamps == Stamps::ReadTimes,
        last_read: None,
    };
    let path = scratch(name);
    let (log, handle) =
        LogWriter::create(&path, LogOptions::new().with_overwrite(true)).expect("log");
    let mut exec = Executor::new(
        bus,
        MonotonicClock::with_spin(cfg.executor.spin_us * 1000),
        cfg.platform().expect("platform"),
        control,
        supervisor,
        Some(log),
        cfg.executor.clone(),
        RunSignals::new(),
    );
    let report = exec.run(Some(duration_s));
    drop(exec.take_log());
    handle.finish().expect("log");
    let (bus, _) = exec.into_parts();
    let data = read_log(&path).expect("read log");
    let _ = std::fs::remove_file(&path);
    let events = data
        .events
        .iter()
        .map(|e| (e.kind.clone(), e.t_ns as f64 * 1e-9))
        .collect();
    (report, bus.command_sim_ns, events, data.timing)
}

/// Median status age, s, of the cycles from `from_s` on that woke within 100 µs of their
/// deadline (on a loaded machine a late wake-up ages the set by its lateness, which is the
/// scheduler's, not the lock's), and how many there were.
fn on_time_status_age(timing: &[TimingRecord], from_s: f64) -> (f64, usize) {
    let mut v: Vec<f64> = timing
        .iter()
        .filter(|t| t.t_ns as f64 * 1e-9 >= from_s && t.wake_jitter_s < 100e-6)
        .map(|t| t.status_age_s)
        .filter(|a| a.is_finite())
        .collect();
    (rmp_log::quantile::median(&mut v), v.len())
}

/// Commands per RMP period (simulator time / status period) over `[from_s, to_s)` of the
/// simulator's clock: (periods with none, periods with two or more, periods).
fn per_period(command_sim_ns: &[u64], from_s: f64, to_s: f64) -> (usize, usize, usize) {
    const P: u64 = 10_000_000;
    let first = (from_s * 1e9) as u64 / P;
    let last = (to_s * 1e9) as u64 / P;
    let mut counts: BTreeMap<u64, u32> = (first..last).map(|n| (n, 0)).collect();
    for &t in command_sim_ns {
        if let Some(c) = counts.get_mut(&(t / P)) {
            *c += 1;
        }
    }
    let none = counts.values().filter(|&&c| c == 0).count();
    let doubled = counts.values().filter(|&&c| c >= 2).count();
    (none, doubled, counts.len())
}

fn check_locked(name: &str, ppm: f64, phase_s: f64) {
    check_locked_with(name, ppm, phase_s, Stamps::Arrivals)
}

fn check_locked_with(name: &str, ppm: f64, phase_s: f64, stamps: Stamps) {
    let (report, cmds, events, timing) = run_with(name, ppm, phase_s, 4.0, &[], true, stamps);
    let locked_at = events
        .iter()
        .find(|(k, _)| k == "phase-locked")
        .map(|&(_, t)| t)
        .unwrap_or_else(|| panic!("{name}: never locked; events {events:?}"));
    assert!(locked_at < 1.0, "{name}: locked only at {locked_at} s");
    assert!(
        !events.iter().any(|(k, _)| k == "phase-unlocked"),
        "{name}: lost the lock: {events:?}"
    );
    // From 0.5 s after the lock (the slew's ≤ 0.5 ms a cycle covers any phase by then) to the
    // end of the duration.
    let (none, doubled, n) = per_period(&cmds, locked_at + 0.5, 4.0);
    let t = &report.timing;
    eprintln!(
        "{name}: locked at {locked_at:.2} s; {n} RMP periods: {none} without a command, {doubled} with two or more; status age median {:.0} µs p99 {:.0} µs max {:.0} µs; {} overruns, {} skipped",
        t.status_age.median_s * 1e6,
        t.status_age.p99_s * 1e6,
        t.status_age.max_s * 1e6,
        t.overruns,
        t.skipped_cycles
    );
    // A skipped deadline (overrun) leaves one period without a command and a wake-up late
    // into the next period doubles one. The bound is fixed — 2.5 % of the periods, at least
    // 4 — not grown with rmp's own overrun count: an rmp that overruns by itself would excuse
    // its own misses (measured on the loaded 2-core machine: 0–1 of 338, 1–2 overruns).
    let allowed = (n / 40).max(4);
    assert!(
        none + doubled <= allowed,
        "{name}: {none} periods without and {doubled} with two commands of {n} (allowed {allowed}; rmp overran {} times, skipped {})",
        t.overruns,
        t.skipped_cycles
    );
    let (age, n_on_time) = on_time_status_age(&timing, locked_at + 0.5);
    eprintln!(
        "{name}: status age median of the {n_on_time} cycles on time: {:.0} µs",
        age * 1e6
    );
    assert!(
        n_on_time >= 50,
        "{name}: only {n_on_time} cycles woke on time"
    );
    // Guard 300 µs plus the cycle's own work up to the write (a debug build: ~0.3 ms).
    assert!(age < 1.5e-3, "{name}: status age {age} s on time");
}

#[test]
fn locks_with_the_cu_clock_500_ppm_fast() {
    check_locked("fast", 500.0, 0.0073);
}

#[test]
fn locks_with_the_cu_clock_500_ppm_slow() {
    check_locked("slow", -500.0, 0.0021);
}

/// A USB link stamps frames when they are read, and its robot's clock may run with the host's
/// (the simulator over a pseudo-terminal does exactly): each set arrives 5 ms after a deadline,
/// beyond the 2 ms wait, so it is always found waiting at the next wake-up and never measured
/// unless the grid searches for it.
#[test]
fn locks_on_a_link_with_read_times_and_no_drift() {
    check_locked_with("read-times", 0.0, 0.005, Stamps::ReadTimes);
}

/// The same with the robot's clock 500 ppm slow, from another phase.
#[test]
fn locks_on_a_link_with_read_times_500_ppm_slow() {
    check_locked_with("read-times-slow", -500.0, 0.0071, Stamps::ReadTimes);
}

#[test]
fn silence_unlocks_with_an_event_and_arrivals_relock() {
    let (_, _, events, _) = run(
        "silence",
        300.0,
        0.0045,
        3.5,
        &["drop-status@1.5+0.5"],
        true,
    );
    let kinds: Vec<&str> = events.iter().map(|(k, _)| k.as_str()).collect();
    let at = |kind: &str, after: f64| {
        events
            .iter()
            .find(|(k, t)| k == kind && *t >= after)
            .map(|&(_, t)| t)
    };
    let locked = at("phase-locked", 0.0).unwrap_or_else(|| panic!("never locked: {kinds:?}"));
    let unlocked =
        at("phase-unlocked", locked).unwrap_or_else(|| panic!("never unlocked: {kinds:?}"));
    assert!(
        (1.5..1.7).contains(&unlocked),
        "unlocked at {unlocked} s (silence from 1.5 s): {events:?}"
    );
    let relocked =
        at("phase-locked", unlocked).unwrap_or_else(|| panic!("never relocked: {kinds:?}"));
    assert!(
        (2.0..2.6).contains(&relocked),
        "relocked at {relocked} s (sets again from 2.0 s): {events:?}"
    );
}

#[test]
fn the_free_grid_without_the_lock_acts_on_older_sets() {
    // The comparison that shows the lock does something: the same drift and phase on the
    // free grid. Each set arrives 5 ms after a deadline (3.5 ms at the end: the CU runs 500 ppm
    // fast), beyond the 2 ms wait for a set in flight, so the next cycle acts on it 5–6.5 ms
    // after it arrived.
    let (report, _, events, timing) = run("free", 500.0, 0.005, 3.0, &[], false);
    assert!(!events.iter().any(|(k, _)| k.starts_with("phase-")));
    let t = &report.timing;
    let (age, n_on_time) = on_time_status_age(&timing, 0.5);
    eprintln!(
        "free grid: status age median {:.0} µs p99 {:.0} µs; of the {n_on_time} cycles on time {:.0} µs",
        t.status_age.median_s * 1e6,
        t.status_age.p99_s * 1e6,
        age * 1e6
    );
    assert!(n_on_time >= 20, "only {n_on_time} cycles woke on time");
    assert!(age > 3.0e-3, "free grid status age {age} s on time");
}
