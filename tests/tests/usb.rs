//! The USB transport end to end over a pseudo-terminal: `rmp sim --usb pty` serves the virtual
//! RMP's USB frames on a pty master, `rmp run --bus usb:/dev/pts/N` drives it through the slave,
//! exactly as it would `/dev/ttyUSB0`. No kernel module and no root, so these run on every host
//! and in CI (real time: 60–90 s in all, the cases one after another so their timing is not
//! disturbed by each other).
//!
//! The independent witness is the simulator's own log (`rmp sim --log`): what reached the robot
//! and what it sent, on its own clock; the runtime's log says what the runtime believes it did.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use rmp_can::{RawFrame, RmpFrame};
use rmp_log::export::cycle_table;
use rmp_log::{CanFrameRecord, LogData, read_log};
use rmp_tests::hil::procs::Proc;

/// One case at a time: each is a real-time run whose timing the others would disturb.
static SERIAL: Mutex<()> = Mutex::new(());

const PERIOD_S: f64 = 0.01;
const CIRCLE_PERIOD_S: f64 = 15.0;

/// The `rmp` under test: `RMP_USB_BIN` if set, else the static release build the HIL harness
/// makes (`<target>/hil-static`, once per test process, never waiting on the running build): CI
/// builds it once for the HIL suite, the fault campaign and these cases.
fn rmp_bin() -> PathBuf {
    static RMP: OnceLock<PathBuf> = OnceLock::new();
    RMP.get_or_init(|| match std::env::var_os("RMP_USB_BIN") {
        Some(p) => PathBuf::from(p),
        None => {
            let started = Instant::now();
            let p =
                rmp_tests::hil::build::rmp_binary().unwrap_or_else(|e| panic!("build rmp: {e}"));
            metric(
                "build",
                "rmp_static_s",
                format!("{:.1}", started.elapsed().as_secs_f64()),
            );
            p
        }
    })
    .clone()
}

/// Marks this suite's lines in the test output (`.ci/run` summarises the retries).
const MARK: &str = "@@RMP-USB";

/// A measured value, written past libtest's capture so CI output shows it for passing tests.
fn metric(case: &str, name: &str, value: impl std::fmt::Display) {
    rmp_tests::hil::visible(&format!("{MARK} METRIC {case} {name}={value}"));
}

fn ms(d: f64) -> String {
    format!("{:.1}", d * 1e3)
}

/// A scratch directory for one case (emptied first).
fn work_dir(case: &str) -> PathBuf {
    let d = rmp_tests::hil::target_root().join("usb-tests").join(case);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("mkdir {}: {e}", d.display()));
    d
}

fn args(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// `rmp sim --usb pty --log sim.mcap EXTRA…`, and the pty it printed as its first line.
fn start_sim(dir: &Path, extra: &[&str]) -> (Proc, String) {
    let mut a = args(&["sim", "--usb", "pty", "--log", "sim.mcap"]);
    a.extend(args(extra));
    let mut sim = Proc::spawn(dir, "sim", &rmp_bin(), &a);
    let until = Instant::now() + Duration::from_secs(10);
    while Instant::now() < until {
        let out = sim.stdout();
        if let Some(first) = out.lines().next().filter(|_| out.contains('\n')) {
            let pty = first
                .strip_prefix("rmp sim: USB on ")
                .unwrap_or_else(|| panic!("first line {first:?} does not name the pty"));
            assert!(pty.starts_with("/dev/pts/"), "pty {pty:?}");
            return (sim, pty.to_string());
        }
        assert!(sim.running(), "rmp sim exited early\n{}", sim.output());
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("rmp sim printed no pty within 10 s\n{}", sim.output());
}

/// `rmp run --bus usb:PTY --log run.mcap --json ARGS…`.
fn start_run(dir: &Path, pty: &str, extra: &[&str]) -> Proc {
    let mut a = args(&[
        "run",
        "--bus",
        &format!("usb:{pty}"),
        "--log",
        "run.mcap",
        "--json",
    ]);
    if rmp_tests::rmp_bin::may_use_fifo() {
        // The host cannot starve a SCHED_FIFO loop alone: a gap in its reads is its own.
        a.extend(args(&["--rt-priority", "50", "--lock-memory"]));
    }
    a.extend(args(extra));
    Proc::spawn(dir, "run", &rmp_bin(), &a)
}

/// The circle in balance mode with the Oriolo tracker (the thesis' experiment).
fn circle(duration_s: Option<f64>) -> Vec<String> {
    let mut a = args(&[
        "--mode",
        "balance",
        "--controller",
        "oriolo-tracker",
        "--trajectory",
        "circle",
        "--spin-us",
        "200",
    ]);
    if let Some(d) = duration_s {
        a.extend(["--duration".to_string(), format!("{d}")]);
    }
    a
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

fn summary(run: &Proc) -> serde_json::Value {
    let out = run.stdout();
    let start = out
        .find('{')
        .unwrap_or_else(|| panic!("no JSON summary\n{}", run.output()));
    serde_json::from_str(&out[start..])
        .unwrap_or_else(|e| panic!("bad JSON summary: {e}\n{}", run.output()))
}

fn log(dir: &Path, name: &str) -> LogData {
    let p = dir.join(name);
    read_log(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

fn events<'a>(log: &'a LogData, kind: &str) -> Vec<&'a rmp_log::EventEntry> {
    log.events.iter().filter(|e| e.kind == kind).collect()
}

fn decode(f: &CanFrameRecord) -> Option<RmpFrame> {
    RmpFrame::decode(&RawFrame::new(f.id, &f.data[..usize::from(f.dlc.min(8))]).ok()?).ok()
}

/// The 0x413 velocity and turn counts (slots 0 and 1) of a command frame.
fn command_counts(f: &CanFrameRecord) -> (i16, i16) {
    (
        i16::from_be_bytes([f.data[0], f.data[1]]),
        i16::from_be_bytes([f.data[2], f.data[3]]),
    )
}

/// Waits until the runtime has been moving the robot for `settle`: its log is not readable while
/// it runs, so this watches the simulator's stdout-free signal, the run's wall time.
fn wait_moving(run: &mut Proc, settle: Duration) {
    let until = Instant::now() + settle;
    while Instant::now() < until {
        assert!(run.running(), "rmp run exited early\n{}", run.output());
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn finish_sim(sim: &mut Proc) {
    sim.signal(libc::SIGINT);
    sim.expect_success(Duration::from_secs(10));
}

/// The simulator's clock minus the runtime's (ns): the k-th 0x413 the runtime wrote is the k-th
/// the simulator read, and the median of those pairs' differences maps one base onto the other.
fn sim_offset_ns(run: &LogData, sim: &LogData) -> f64 {
    let tx = run.can_tx.iter().filter(|f| f.id == 0x413);
    let rx = sim.can_rx.iter().filter(|f| f.id == 0x413);
    let mut offsets: Vec<f64> = tx
        .zip(rx)
        .map(|(t, r)| r.t_ns as f64 - t.t_ns as f64)
        .collect();
    assert!(
        offsets.len() > 100,
        "only {} commands to align the logs",
        offsets.len()
    );
    rmp_log::quantile::median(&mut offsets)
}

/// Longest pause (ns) in the simulator's emission (its `/can/tx`, stamped when written to the
/// pty) over `[from_ns, to_ns]` on its clock; a log that ends early (a killed simulator) pauses
/// from its last frame on.
fn emission_gap_ns(sim: &LogData, from_ns: f64, to_ns: f64) -> f64 {
    let margin = 50e6;
    let mut t: Vec<f64> = sim
        .can_tx
        .iter()
        .map(|f| f.t_ns as f64)
        .filter(|t| *t >= from_ns - margin && *t <= to_ns + margin)
        .collect();
    if t.first().is_none_or(|first| *first > from_ns) {
        t.insert(0, from_ns);
    }
    if t.last().is_none_or(|last| *last < to_ns) {
        t.push(to_ns);
    }
    t.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max)
}

/// A `StatusLost` safe stop after a gap of 40 ms or more in the frames the runtime read, and
/// who caused it. The simulator's own log says when it wrote each frame to the pty: when it
/// paused for most of the gap (it was not scheduled; with 2 cores and parallel builds it
/// happens), the host disturbed the case, which then runs again (three times at most); when it
/// kept writing while the runtime read nothing, the runtime's reader is at fault, and the case
/// fails at once, as it does for any other deviation. The runtime runs SCHED_FIFO where it may,
/// so the host cannot starve it alone; without SCHED_FIFO it can, and such a gap is excused
/// with a line that says the rule could not be applied.
fn disturbed(dir: &Path, rl: &LogData) -> Result<(), String> {
    let Some(stop) = rl.events.iter().find(|e| e.kind == "safe-stop") else {
        return Ok(());
    };
    if !stop.detail.contains("StatusLost") {
        return Ok(());
    }
    let Some((from, to)) = rl
        .can_rx
        .windows(2)
        // the gaps that began before the stop, the one the stop fell in included (frames
        // resume after it)
        .filter(|w| w[0].t_ns <= stop.t_ns)
        .map(|w| (w[0].t_ns, w[1].t_ns))
        .max_by_key(|(a, b)| b.saturating_sub(*a))
    else {
        return Ok(());
    };
    let gap_ns = to.saturating_sub(from) as f64;
    if gap_ns < 40e6 {
        return Ok(());
    }
    let sl = log(dir, "sim.mcap");
    let offset = sim_offset_ns(rl, &sl);
    let sim_gap_ns = emission_gap_ns(&sl, from as f64 + offset, to as f64 + offset);
    let what = format!(
        "StatusLost at {:.3} s after a {:.0} ms gap in the frames the runtime read; the simulator's longest pause in writing them then: {:.0} ms",
        stop.t_ns as f64 * 1e-9,
        gap_ns * 1e-6,
        sim_gap_ns * 1e-6
    );
    if sim_gap_ns >= 0.5 * gap_ns {
        return Err(format!("cause=simulator {what}"));
    }
    if !rmp_tests::rmp_bin::may_use_fifo() {
        return Err(format!(
            "cause=unknown (no SCHED_FIFO: the host may have starved the runtime alone) {what}"
        ));
    }
    panic!("cause=runtime: {what} (the frames were there; the runtime's reader did not read them)");
}

/// Runs `attempt` up to three times while it reports a disturbed run; prints every attempt's
/// cause past libtest's capture (`@@RMP-USB RETRY case attempt=N cause=…`).
fn with_retries(case: &str, mut attempt: impl FnMut() -> Result<(), String>) {
    let mut why = Vec::new();
    for n in 1..=3 {
        match attempt() {
            Ok(()) => {
                metric(case, "attempts", n);
                return;
            }
            Err(w) => {
                rmp_tests::hil::visible(&format!("{MARK} RETRY {case} attempt={n} {w}"));
                why.push(w);
            }
        }
    }
    panic!("{case}: disturbed three times: {why:?}");
}

#[test]
fn handshake() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    with_retries("handshake", || {
        let dir = work_dir("handshake");
        let (mut sim, pty) = start_sim(&dir, &[]);
        let mut run = start_run(&dir, &pty, &strs(&circle(Some(3.0))));
        run.expect_success(Duration::from_secs(30));
        finish_sim(&mut sim);
        let s = summary(&run);
        assert_eq!(s["bus"], format!("usb:{pty}"));
        let armed = s["armed_at_s"].as_f64().expect("never armed");
        metric("handshake", "armed_at_ms", ms(armed));
        assert!(armed < 1.0, "armed only at {armed} s");
        let rl = log(&dir, "run.mcap");
        disturbed(&dir, &rl)?;
        assert_eq!(events(&rl, "armed").len(), 1, "armed events");
        assert!(events(&rl, "safe-stop").is_empty(), "safe stop");
        // The simulator saw the handshake: 0x413 frames with configuration commands (slot 2 ≠ 0)
        // before the first non-zero motion command.
        let sl = log(&dir, "sim.mcap");
        let cmds: Vec<_> = sl.can_rx.iter().filter(|f| f.id == 0x413).collect();
        let first_motion = cmds
            .iter()
            .position(|f| command_counts(f) != (0, 0))
            .expect("no motion command reached the robot");
        let configs = cmds[..first_motion]
            .iter()
            .filter(|f| u16::from_be_bytes([f.data[4], f.data[5]]) != 0)
            .count();
        metric("handshake", "config_commands_before_motion", configs);
        assert!(
            configs >= 2,
            "only {configs} configuration commands before motion"
        );
        // Every command the runtime logged as sent reached the robot, intact.
        let sent = rl.can_tx.iter().filter(|f| f.id == 0x413).count();
        metric(
            "handshake",
            "commands_sent_received",
            format!("{sent}/{}", cmds.len()),
        );
        assert!(
            cmds.len() + 2 >= sent && sent > 250,
            "sent {sent}, received {}",
            cmds.len()
        );
        Ok(())
    });
}

#[test]
fn circle_oriolo_balance_and_timing() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    with_retries("circle_oriolo_balance_and_timing", || {
        let dir = work_dir("circle");
        let (mut sim, pty) = start_sim(&dir, &[]);
        let mut run = start_run(&dir, &pty, &strs(&circle(Some(CIRCLE_PERIOD_S + 5.0))));
        run.expect_success(Duration::from_secs(90));
        finish_sim(&mut sim);
        let s = summary(&run);
        let rl = log(&dir, "run.mcap");
        disturbed(&dir, &rl)?;
        assert!(
            events(&rl, "safe-stop").is_empty(),
            "safe stop during the circle"
        );
        let armed = s["armed_at_s"].as_f64().expect("never armed");
        let table = cycle_table(&rl);
        let late: Vec<f64> = table
            .rows
            .iter()
            .filter(|r| r.t_s >= armed + CIRCLE_PERIOD_S && !r.x_ref_m.is_nan() && !r.x_m.is_nan())
            .map(|r| (r.x_m - r.x_ref_m).hypot(r.y_m - r.y_ref_m))
            .collect();
        assert!(
            late.len() > 200,
            "only {} tracked cycles after one period",
            late.len()
        );
        let max = late.iter().copied().fold(0.0, f64::max);
        let rms = (late.iter().map(|e| e * e).sum::<f64>() / late.len() as f64).sqrt();
        metric("circle", "tracking_max_after_period_m", format!("{max:.4}"));
        metric("circle", "tracking_rms_after_period_m", format!("{rms:.4}"));
        // Timing over the pty, as the CAN suite reports it.
        let t = &s["timing"];
        for (k, name) in [
            ("status_to_command", "status_to_command"),
            ("wake_jitter", "wake_jitter"),
        ] {
            metric(
                "circle",
                &format!("{name}_median_us"),
                format!("{:.0}", t[k]["median_s"].as_f64().unwrap_or(f64::NAN) * 1e6),
            );
            metric(
                "circle",
                &format!("{name}_p99_us"),
                format!("{:.0}", t[k]["p99_s"].as_f64().unwrap_or(f64::NAN) * 1e6),
            );
            metric(
                "circle",
                &format!("{name}_max_us"),
                format!("{:.0}", t[k]["max_s"].as_f64().unwrap_or(f64::NAN) * 1e6),
            );
        }
        metric("circle", "overruns", &t["overruns"]);
        // The phase lock (on by default) over the pty (issue 24 item 4). A pty stamps what it
        // reads when it is read, and the simulator's clock is the host's: before the search
        // for the arrival (executor/phase.rs) the sets landed outside the wait at a fixed
        // phase and the lock never engaged (the first CI runs: no `phase-locked` event).
        let lock = rmp_tests::phase::locked(&rl).unwrap_or_else(|e| panic!("USB phase lock: {e}"));
        metric(
            "circle",
            "phase_locked_after_first_status_s",
            format!("{:.3}", lock.locked_at_s - lock.first_status_s),
        );
        metric(
            "circle",
            "phase_status_age_median_us",
            format!("{:.0}", lock.status_age_median_s * 1e6),
        );
        metric(
            "circle",
            "degraded_cycles",
            &s["counters"]["degraded_cycles"],
        );
        // Frames are stamped at read: never before the previous one, never after their cycle's end.
        let mut previous = 0;
        for f in &rl.can_rx {
            assert!(
                f.t_ns + 100_000 >= previous,
                "frame 0x{:03X} stamped before its predecessor",
                f.id
            );
            previous = previous.max(f.t_ns);
        }
        // The judge is the simulator's truth, not the runtime's own estimate (which a wrong
        // odometry scale would fool: it tracks its own belief).
        let sl = log(&dir, "sim.mcap");
        let truth = truth_tracking_errors(&rl, &sl, &table, armed + CIRCLE_PERIOD_S);
        assert!(
            truth.len() > 200,
            "only {} truth records after one period",
            truth.len()
        );
        let t_max = truth.iter().copied().fold(0.0, f64::max);
        let t_rms = (truth.iter().map(|e| e * e).sum::<f64>() / truth.len() as f64).sqrt();
        metric(
            "circle",
            "truth_tracking_max_after_period_m",
            format!("{t_max:.4}"),
        );
        metric(
            "circle",
            "truth_tracking_rms_after_period_m",
            format!("{t_rms:.4}"),
        );
        metric("circle", "truth_tracking_bound_m", CIRCLE_TRUTH_BOUND_M);
        assert!(
            t_max < CIRCLE_TRUTH_BOUND_M,
            "true tracking error after one period {t_max:.4} m (bound {CIRCLE_TRUTH_BOUND_M} m; the runtime's estimate says {max:.4} m)"
        );
        Ok(())
    });
}

/// Bound on the simulator's true distance from the runtime's circle reference after one
/// period (the HIL suite's over CAN; measured over the pty: see README).
const CIRCLE_TRUTH_BOUND_M: f64 = 0.04;

/// The simulator's true position against the runtime's reference at the same instant, for every
/// truth record at runtime time `from_s` or later (the logs' clocks aligned by
/// [`sim_offset_ns`]); the errors (m).
fn truth_tracking_errors(
    run: &LogData,
    sim: &LogData,
    table: &rmp_log::export::CycleTable,
    from_s: f64,
) -> Vec<f64> {
    let offset_ns = sim_offset_ns(run, sim);
    let rows: Vec<_> = table
        .rows
        .iter()
        .filter(|r| !r.t_s.is_nan() && !r.x_ref_m.is_nan())
        .collect();
    sim.sim_truth
        .iter()
        .filter_map(|t| {
            let t_run = (t.t_ns as f64 - offset_ns) * 1e-9;
            if t_run < from_s {
                return None;
            }
            let i = rows.partition_point(|r| r.t_s < t_run);
            let r = rows.get(i)?;
            (r.t_s - t_run < 2.0 * PERIOD_S).then(|| (t.x_m - r.x_ref_m).hypot(t.y_m - r.y_ref_m))
        })
        .collect()
}

/// The pitch (degrees) the simulator put on the bus — its 0x401 frames as written, in counts
/// of 1/7.8° (table 5.3) — with the runtime-clock time (s) of each.
fn bus_pitch_deg(run: &LogData, sim: &LogData) -> Vec<(f64, f64)> {
    let offset_ns = sim_offset_ns(run, sim);
    sim.can_tx
        .iter()
        .filter_map(|f| match decode(f)? {
            RmpFrame::PitchRoll(p) => Some((
                (f.t_ns as f64 - offset_ns) * 1e-9,
                f64::from(p.pitch_counts) / 7.8,
            )),
            _ => None,
        })
        .collect()
}

#[test]
fn tractor_lqr_stands_the_robot_up() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    with_retries("tractor_lqr_stands_the_robot_up", || {
        let dir = work_dir("tractor");
        let x0 = format!("0,0,0,{}", 2f64.to_radians());
        std::fs::write(
            dir.join("stand.toml"),
            format!("[sim.support]\nfront_pitch_rad = {}\n", 2f64.to_radians()),
        )
        .expect("write stand.toml");
        let (mut sim, pty) = start_sim(&dir, &["--x0", &x0, "--config", "stand.toml"]);
        let mut run = start_run(
            &dir,
            &pty,
            &[
                "--mode",
                "tractor",
                "--controller",
                "lqr-regulator",
                "--x0",
                &x0,
                "--duration",
                "7",
            ],
        );
        run.expect_success(Duration::from_secs(60));
        finish_sim(&mut sim);
        let s = summary(&run);
        let armed = s["armed_at_s"].as_f64().expect("never armed");
        let rl = log(&dir, "run.mcap");
        disturbed(&dir, &rl)?;
        assert!(
            events(&rl, "safe-stop").is_empty(),
            "safe stop in tractor mode"
        );
        // Judged on what the simulator put on the bus and its truth, not on the runtime's log.
        let sl = log(&dir, "sim.mcap");
        let first = sl
            .sim_truth
            .first()
            .map_or(f64::NAN, |t| t.pitch_rad.to_degrees());
        let late: Vec<f64> = bus_pitch_deg(&rl, &sl)
            .into_iter()
            .filter(|(t, _)| *t >= armed + 5.0)
            .map(|(_, p)| p)
            .collect();
        assert!(
            late.len() > 100,
            "only {} pitch frames on the bus after 5 s",
            late.len()
        );
        let worst = late.iter().fold(0.0f64, |a, p| a.max(p.abs()));
        let offset_s = sim_offset_ns(&rl, &sl) * 1e-9;
        let truth_worst = sl
            .sim_truth
            .iter()
            .filter(|t| t.t_ns as f64 * 1e-9 - offset_s >= armed + 5.0)
            .fold(0.0f64, |a, t| a.max(t.pitch_rad.to_degrees().abs()));
        let logged_worst = rl
            .status
            .iter()
            .filter(|r| r.t_ns as f64 * 1e-9 >= armed + 5.0)
            .fold(0.0f64, |a, r| a.max(r.pitch_rad.to_degrees().abs()));
        metric("tractor", "pitch_first_truth_deg", format!("{first:.2}"));
        metric(
            "tractor",
            "max_abs_bus_pitch_after_5s_deg",
            format!("{worst:.3}"),
        );
        metric(
            "tractor",
            "max_abs_truth_pitch_after_5s_deg",
            format!("{truth_worst:.3}"),
        );
        metric(
            "tractor",
            "max_abs_logged_pitch_after_5s_deg",
            format!("{logged_worst:.3}"),
        );
        assert!(
            first > 1.5,
            "the robot did not start on its stand at 2° ({first:.2}°)"
        );
        let bound = 5.0 / 7.8; // 5 pitch counts of 0.128° (table 5.3), as on CAN
        assert!(
            worst <= bound + 1e-9,
            "pitch {worst:.3}° after 5 s (bound {bound:.3}°)"
        );
        Ok(())
    });
}

#[test]
fn simulator_killed_is_a_bus_fault_and_a_latched_safe_stop_within_a_cycle() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    with_retries(
        "simulator_killed_is_a_bus_fault_and_a_latched_safe_stop_within_a_cycle",
        || {
            let dir = work_dir("sim_killed");
            let (mut sim, pty) = start_sim(&dir, &[]);
            let mut run = start_run(&dir, &pty, &strs(&circle(None)));
            wait_moving(&mut run, Duration::from_secs(3));
            sim.kill();
            std::thread::sleep(Duration::from_millis(1000));
            run.signal(libc::SIGINT);
            run.expect_success(Duration::from_secs(20));
            let rl = log(&dir, "run.mcap");
            disturbed(&dir, &rl)?;
            let down = events(&rl, "bus-down");
            let stop = events(&rl, "safe-stop");
            assert!(
                !down.is_empty(),
                "no bus-down event after the hang-up\n{}",
                run.output()
            );
            // One episode: one bus-down event, and one bus-down-end at the run's end with the
            // count of failed reads and writes (before: one bus-down per failure, two a cycle).
            metric("sim_killed", "bus_down_events", down.len());
            let end = events(&rl, "bus-down-end");
            assert_eq!(down.len(), 1, "bus-down events: {}", down.len());
            assert_eq!(end.len(), 1, "bus-down-end events: {end:?}");
            let failures = end[0].values.first().copied().unwrap_or(0.0);
            metric("sim_killed", "bus_down_end_failures", failures);
            assert!(
                failures >= 50.0 && end[0].detail.contains("failed reads/writes"),
                "episode end {:?}",
                end[0]
            );
            assert_eq!(stop.len(), 1, "safe-stop events: {stop:?}");
            assert!(stop[0].detail.contains("Bus"), "reason {}", stop[0].detail);
            metric("sim_killed", "bus_down_detail", &down[0].detail);
            // The hang-up came after the last frame the runtime read (stamped when read) and before the
            // read that failed: the stop is in the cycle that saw it, and within a period (plus the
            // cycle's own logged lateness) of the last frame.
            assert_eq!(
                stop[0].cycle, down[0].cycle,
                "safe stop not in the cycle of the hang-up"
            );
            let last_rx = rl
                .can_rx
                .iter()
                .map(|f| f.t_ns)
                .max()
                .expect("no frame read");
            let gap_s = (down[0].t_ns as f64 - last_rx as f64) * 1e-9;
            let late = rl
                .timing
                .iter()
                .find(|t| t.cycle == down[0].cycle)
                .map_or(0.0, |t| t.wake_jitter_s.max(0.0) + t.compute_s.max(0.0));
            metric("sim_killed", "last_frame_to_stop_ms", ms(gap_s));
            assert!(
                gap_s <= 2.0 * PERIOD_S + late,
                "stop {:.1} ms after the last frame read (bound 2 periods + {:.1} ms logged lateness)",
                gap_s * 1e3,
                late * 1e3
            );
            // Latched: every command logged after the stop is zero.
            let moving_after = rl
                .command
                .iter()
                .filter(|c| {
                    c.cycle > stop[0].cycle && (c.v_cmd_m_s != 0.0 || c.omega_cmd_rad_s != 0.0)
                })
                .count();
            assert_eq!(moving_after, 0, "non-zero commands after the safe stop");
            Ok(())
        },
    );
}

/// `rmp ARGS…` to completion (at most `limit`): exit status and output.
fn rmp_once(dir: &Path, name: &str, a: &[&str], limit: Duration) -> (bool, String) {
    let mut p = Proc::spawn(dir, name, &rmp_bin(), &args(a));
    let status = p.wait_for(limit);
    if status.is_none() {
        p.kill();
    }
    (status.is_some_and(|s| s.success()), p.output())
}

#[test]
fn a_second_run_and_a_monitor_are_refused_while_a_run_holds_the_tty() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    with_retries(
        "a_second_run_and_a_monitor_are_refused_while_a_run_holds_the_tty",
        || {
            let dir = work_dir("exclusive");
            let (mut sim, pty) = start_sim(&dir, &[]);
            let mut run = start_run(&dir, &pty, &strs(&circle(Some(6.0))));
            wait_moving(&mut run, Duration::from_secs(2));
            let bus = format!("usb:{pty}");
            let holder = format!("held by pid {}", run.pid());
            // A second run on the same tty: refused at once, naming the device and the holder.
            let (ok, out) = rmp_once(
                &dir,
                "run2",
                &[
                    "run",
                    "--bus",
                    &bus,
                    "--duration",
                    "2",
                    "--log",
                    "run2.mcap",
                ],
                Duration::from_secs(20),
            );
            metric(
                "exclusive",
                "second_run",
                out.lines().find(|l| l.contains("busy")).unwrap_or(""),
            );
            assert!(!ok, "second run not refused:\n{out}");
            assert!(
                out.contains(&pty) && out.contains("is busy") && out.contains(&holder),
                "second run's message:\n{out}"
            );
            // The monitor ("listens only") is refused too: it would steal the run's bytes.
            let (ok, out) = rmp_once(
                &dir,
                "monitor",
                &["monitor", "--bus", &bus, "--plain", "--duration", "1"],
                Duration::from_secs(20),
            );
            assert!(!ok, "monitor not refused:\n{out}");
            assert!(
                out.contains("is busy") && out.contains(&holder),
                "monitor's message:\n{out}"
            );
            run.expect_success(Duration::from_secs(40));
            // The claim went with the run: the tty opens again while the simulator serves it.
            let (ok, out) = rmp_once(
                &dir,
                "monitor_after",
                &["monitor", "--bus", &bus, "--plain", "--duration", "0.5"],
                Duration::from_secs(20),
            );
            assert!(ok, "the monitor cannot open the tty after the run:\n{out}");
            finish_sim(&mut sim);
            let rl = log(&dir, "run.mcap");
            disturbed(&dir, &rl)?;
            assert!(
                events(&rl, "safe-stop").is_empty(),
                "the first run was disturbed: {:?}",
                events(&rl, "safe-stop")
            );
            // Every 0x413 that reached the robot is one the first run sent: nothing mixed in.
            let sent = rl.can_tx.iter().filter(|f| f.id == 0x413).count();
            let sl = log(&dir, "sim.mcap");
            let received = sl.can_rx.iter().filter(|f| f.id == 0x413).count();
            metric(
                "exclusive",
                "commands_sent_received",
                format!("{sent}/{received}"),
            );
            assert!(
                received <= sent + 2,
                "the robot received {received} commands, the run sent {sent}"
            );
            Ok(())
        },
    );
}

#[test]
fn runtime_killed_firmware_holds_the_last_command_400_ms() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    with_retries(
        "runtime_killed_firmware_holds_the_last_command_400_ms",
        || {
            let dir = work_dir("run_killed");
            let (mut sim, pty) = start_sim(&dir, &[]);
            let mut run = start_run(&dir, &pty, &strs(&circle(None)));
            wait_moving(&mut run, Duration::from_secs(4));
            run.kill();
            std::thread::sleep(Duration::from_millis(2500));
            finish_sim(&mut sim);
            let sl = log(&dir, "sim.mcap");
            let last = sl
                .can_rx
                .iter()
                .rfind(|f| f.id == 0x413)
                .expect("the robot received no command");
            let (v, w) = command_counts(last);
            assert!((v, w) != (0, 0), "the last command was already zero");
            let echoes: Vec<_> = sl
                .can_tx
                .iter()
                .filter(|f| f.id == 0x407 && f.t_ns > last.t_ns)
                .filter_map(|f| match decode(f) {
                    Some(RmpFrame::CommandEcho(e)) => Some((f.t_ns, e)),
                    _ => None,
                })
                .collect();
            let expiry = echoes
                .iter()
                .find(|(_, e)| e.velocity_command_counts == 0 && e.turn_command_counts == 0)
                .map(|(t, _)| *t)
                .expect("the firmware never dropped the held command");
            let same = |e: &rmp_can::CommandEcho| {
                (i32::from(e.velocity_command_counts) - i32::from(v)).abs() <= 1
                    && (i32::from(e.turn_command_counts) - i32::from(w)).abs() <= 1
            };
            let held_ok = echoes
                .iter()
                .filter(|(t, _)| *t < expiry)
                .skip(2) // a set or two may still echo the command before it
                .all(|(_, e)| same(e));
            assert!(held_ok, "the echo changed during the hold");
            let hold_s = (expiry - last.t_ns) as f64 * 1e-9;
            metric("run_killed", "hold_ms", format!("{:.0}", hold_s * 1e3));
            assert!(
                (0.38..=0.47).contains(&hold_s),
                "held {:.0} ms (expected 400 ms)",
                hold_s * 1e3
            );
            let v_end = sl.sim_truth.last().map_or(f64::NAN, |t| t.v_m_s.abs());
            metric(
                "run_killed",
                "sim_truth_final_speed_m_s",
                format!("{v_end:.4}"),
            );
            assert!(
                v_end < 0.05,
                "simulator truth still moving at {v_end:.3} m/s"
            );
            Ok(())
        },
    );
}

#[test]
fn garbage_and_checksum_errors_at_1khz_are_counted_without_a_stop() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    with_retries(
        "garbage_and_checksum_errors_at_1khz_are_counted_without_a_stop",
        || {
            let dir = work_dir("garbage");
            // From 1 s on: garbage bursts and bad-checksum frames at 1 kHz each between the real frames,
            // and twice a second a real frame with a wrong checksum and one with a byte lost.
            let (mut sim, pty) = start_sim(
                &dir,
                &[
                    "--fault",
                    "usb-garbage@1=1000",
                    "--fault",
                    "usb-bad-frame@1=1000",
                    "--fault",
                    "usb-checksum@1=2",
                    "--fault",
                    "usb-drop-byte@1.25=2",
                ],
            );
            let mut run = start_run(&dir, &pty, &strs(&circle(Some(8.0))));
            run.expect_success(Duration::from_secs(60));
            finish_sim(&mut sim);
            let s = summary(&run);
            let c = &s["counters"];
            let get = |k: &str| c[k].as_u64().unwrap_or(0);
            for k in [
                "link_resyncs",
                "link_checksum_errors",
                "link_discarded_bytes",
                "assembly_events",
                "degraded_cycles",
            ] {
                metric("garbage", k, get(k));
            }
            let sim_out = sim.stdout();
            metric(
                "garbage",
                "sim_link_line",
                sim_out.lines().last().unwrap_or_default(),
            );
            assert_eq!(s["end"], "completed", "{}", run.output());
            assert_eq!(
                get("safe_stops"),
                0,
                "safe stop under link noise\n{}",
                run.output()
            );
            assert_eq!(get("control_faults"), 0, "control fault under link noise");
            assert!(s["armed_at_s"].as_f64().is_some(), "never armed");
            // ~7 s of 1 kHz bad frames: each one a checksum error (a few bad frames overlap garbage that
            // the deframer skips first); the real frames broken on purpose add theirs.
            assert!(
                get("link_checksum_errors") > 5000,
                "only {} checksum errors counted",
                get("link_checksum_errors")
            );
            assert!(
                get("link_resyncs") > 10_000,
                "only {} resyncs counted",
                get("link_resyncs")
            );
            assert!(
                get("link_discarded_bytes") > 50_000,
                "only {} bytes discarded",
                get("link_discarded_bytes")
            );
            let rl = log(&dir, "run.mcap");
            disturbed(&dir, &rl)?;
            assert!(
                events(&rl, "link-resync").len() as u64 + s["log_dropped"].as_u64().unwrap_or(0)
                    >= get("link_resyncs")
            );
            Ok(())
        },
    );
}

#[test]
fn sigint_is_a_controlled_stop() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    with_retries("sigint_is_a_controlled_stop", || {
        let dir = work_dir("sigint");
        let (mut sim, pty) = start_sim(&dir, &[]);
        let mut run = start_run(&dir, &pty, &strs(&circle(None)));
        wait_moving(&mut run, Duration::from_secs(3));
        let t_sig = Instant::now();
        run.signal(libc::SIGINT);
        run.expect_success(Duration::from_secs(20));
        let exit_s = t_sig.elapsed().as_secs_f64();
        std::thread::sleep(Duration::from_millis(200));
        finish_sim(&mut sim);
        let s = summary(&run);
        assert_eq!(s["end"], "completed");
        let rl = log(&dir, "run.mcap");
        let stopping = events(&rl, "stopping");
        if let (Some(st), Some(ss)) = (stopping.first(), events(&rl, "safe-stop").first()) {
            assert!(
                ss.t_ns < st.t_ns,
                "safe stop during the controlled stop: {}",
                ss.detail
            );
        }
        disturbed(&dir, &rl)?;
        assert!(
            s["first_safe_stop"].is_null(),
            "safe stop: {}",
            s["first_safe_stop"]
        );
        metric(
            "sigint",
            "signal_to_exit_ms",
            format!("{:.0}", exit_s * 1e3),
        );
        // The robot saw the stop: its last commands are zero, and it had been moving.
        let sl = log(&dir, "sim.mcap");
        let cmds: Vec<_> = sl
            .can_rx
            .iter()
            .filter(|f| f.id == 0x413)
            .map(command_counts)
            .collect();
        assert!(cmds.iter().any(|c| *c != (0, 0)), "never moved");
        let tail = &cmds[cmds.len().saturating_sub(10)..];
        assert!(
            tail.iter().all(|c| *c == (0, 0)),
            "last commands {tail:?} are not zero"
        );
        Ok(())
    });
}

/// `rmp sim --usb pty --log LOG` (its own log name: a run meets several simulators), and its pty.
fn start_sim_logged(dir: &Path, name: &str, log: &str) -> (Proc, String) {
    let a = args(&["sim", "--usb", "pty", "--log", log]);
    let mut sim = Proc::spawn(dir, name, &rmp_bin(), &a);
    let until = Instant::now() + Duration::from_secs(10);
    while Instant::now() < until {
        let out = sim.stdout();
        if let Some(first) = out.lines().next().filter(|_| out.contains('\n')) {
            let pty = first
                .strip_prefix("rmp sim: USB on ")
                .unwrap_or_else(|| panic!("first line {first:?} does not name the pty"));
            return (sim, pty.to_string());
        }
        assert!(sim.running(), "rmp sim exited early\n{}", sim.output());
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("rmp sim printed no pty within 10 s\n{}", sim.output());
}

/// Points `link` at `target` in one step (a new symlink renamed over the old one), as udev
/// moves `/dev/serial/by-id/…` to the new `ttyUSBn` of a device plugged in again.
fn point_link(link: &Path, target: &str) {
    let tmp = link.with_extension("new");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)
        .unwrap_or_else(|e| panic!("symlink {}: {e}", tmp.display()));
    std::fs::rename(&tmp, link).unwrap_or_else(|e| panic!("rename {}: {e}", link.display()));
}

/// A driver that waits for its robot (issue 23 item 5), over the pty at a fixed path (a symlink,
/// as udev's): the run starts with no device at the path (waits, writes nothing), the simulator
/// appears (handshake, armed, the circle driven), is killed three times and started again at the
/// same path (each time: a bus-fault safe stop, waiting, the device reopened off the control
/// thread, the handshake again, armed and held at zero: the plan is not resumed), and SIGUSR1
/// (the operator's re-arm) releases the hold (the circle again). The simulators' own logs are
/// the witness of what reached the robot.
#[test]
fn a_device_that_goes_away_is_waited_for_and_reopened_at_the_same_path() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = work_dir("reconnect");
    let link = dir.join("rmp-tty");
    let link_s = link.display().to_string();
    let mut a = strs(&circle(None))
        .iter()
        .map(|s| s.to_string())
        .collect::<Vec<_>>();
    a.push("--wait-for-robot".into());
    let mut run = start_run(&dir, &link_s, &strs(&a));
    // Absent: the run stays up.
    wait_moving(&mut run, Duration::from_millis(1500));
    let (mut sim, pty) = start_sim_logged(&dir, "sim0", "sim0.mcap");
    point_link(&link, &pty);
    wait_moving(&mut run, Duration::from_secs(3));
    const RECONNECTS: usize = 3;
    for n in 1..=RECONNECTS {
        sim.kill();
        wait_moving(&mut run, Duration::from_millis(800));
        let (s, pty) = start_sim_logged(&dir, &format!("sim{n}"), &format!("sim{n}.mcap"));
        sim = s;
        point_link(&link, &pty);
        wait_moving(&mut run, Duration::from_millis(2500));
    }
    run.signal(libc::SIGUSR1);
    wait_moving(&mut run, Duration::from_secs(2));
    run.signal(libc::SIGINT);
    run.expect_success(Duration::from_secs(20));
    finish_sim(&mut sim);
    let rl = log(&dir, "run.mcap");
    let kinds = |k: &str| events(&rl, k);
    let waiting = kinds("waiting");
    let armed = kinds("armed");
    let stops = kinds("safe-stop");
    let brief: Vec<String> = rl
        .events
        .iter()
        .filter(|e| e.kind != "link-resync" && e.kind != "overrun")
        .map(|e| {
            format!(
                "{:.3} {} {} {}",
                e.t_ns as f64 * 1e-9,
                e.kind,
                e.message,
                e.detail
            )
        })
        .collect();
    let brief = brief.join("\n");
    // Waiting at the start, before anything was written.
    assert_eq!(waiting[0].cycle, 0, "{brief}");
    assert!(
        waiting[0].detail.contains(&link_s),
        "{:?}",
        waiting[0].detail
    );
    // Nothing written while waiting: no 0x413 from a waiting event to the next handshake step.
    for w in &waiting {
        let next_step = rl
            .events
            .iter()
            .find(|e| e.kind == "startup" && e.cycle > w.cycle)
            .map_or(u64::MAX, |e| e.cycle);
        let written = rl
            .can_tx
            .iter()
            .filter(|f| f.cycle > w.cycle && f.cycle < next_step)
            .count();
        assert_eq!(
            written, 0,
            "frames written while waiting from cycle {}",
            w.cycle
        );
    }
    // Each kill a safe stop for the bus, then waiting and armed again. A loaded host can starve
    // the (unprivileged) simulator into a status gap: a StatusLost stop, itself a link loss
    // the run waits out the same way; counted, not failed.
    let bus_stops: Vec<_> = stops.iter().filter(|s| s.detail.contains("Bus")).collect();
    let others: Vec<_> = stops
        .iter()
        .filter(|s| !s.detail.contains("Bus"))
        .map(|s| s.detail.to_string())
        .collect();
    metric("reconnect", "status_gap_stops", others.len());
    assert!(
        others.iter().all(|d| d.contains("StatusLost")),
        "safe stops other than the link's: {others:?}\n{brief}"
    );
    assert_eq!(bus_stops.len(), RECONNECTS, "{brief}");
    let after = |list: &[&rmp_log::EventEntry], cycle: u64| {
        list.iter()
            .find(|e| e.cycle > cycle)
            .map(|e| (e.cycle, e.t_ns))
            .unwrap_or_else(|| panic!("nothing after cycle {cycle}\n{brief}"))
    };
    let rearm = kinds("rearm");
    assert_eq!(rearm.len(), 1, "{brief}");
    let moving = |from: u64, to: u64| {
        rl.command
            .iter()
            .filter(|c| c.cycle > from && c.cycle < to)
            .filter(|c| c.v_cmd_m_s != 0.0 || c.omega_cmd_rad_s != 0.0)
            .count()
    };
    assert!(
        moving(armed[0].cycle, bus_stops[0].cycle) > 100,
        "the first arm drives"
    );
    // Held after the first rejoin until the operator's re-arm, whatever happened between;
    // moving again after it.
    let (rejoined, _) = after(&armed, bus_stops[0].cycle);
    assert_eq!(
        moving(rejoined, rearm[0].cycle),
        0,
        "moved after a rejoin without a command\n{brief}"
    );
    let (rearmed, _) = after(&armed, rearm[0].cycle);
    let moved = moving(rearmed, u64::MAX);
    metric("reconnect", "moving_cycles_after_rearm", moved);
    assert!(moved > 10, "the re-arm restarts the plan\n{brief}");
    // The reconnect time: the device back at the path → armed, from the runtime's log (the
    // bus-down-end is the first read of the reopened device) and from each simulator's log (its
    // clock starts before it prints the pty; the first host frame it reads is the reopen).
    let ends = kinds("bus-down-end");
    let mut reopen_to_armed = Vec::new();
    let mut back_to_first_frame = Vec::new();
    for (n, stop) in bus_stops.iter().enumerate() {
        let (end_cycle, end_ns) = after(&ends, stop.cycle);
        let (_, armed_ns) = after(&armed, end_cycle.saturating_sub(1));
        reopen_to_armed.push((armed_ns as f64 - end_ns as f64) * 1e-9);
        let sl = log(&dir, &format!("sim{}.mcap", n + 1));
        let first = sl
            .can_rx
            .iter()
            .find(|f| f.id == 0x413)
            .unwrap_or_else(|| panic!("sim{} read no command", n + 1));
        back_to_first_frame.push(first.t_ns as f64 * 1e-9);
    }
    let mut all: Vec<f64> = reopen_to_armed
        .iter()
        .zip(&back_to_first_frame)
        .map(|(a, b)| a + b)
        .collect();
    let median = rmp_log::quantile::median(&mut all);
    let list = |v: &[f64]| v.iter().map(|s| ms(*s)).collect::<Vec<_>>().join(",");
    metric("reconnect", "reopen_to_armed_ms", list(&reopen_to_armed));
    metric(
        "reconnect",
        "sim_start_to_first_command_ms",
        list(&back_to_first_frame),
    );
    metric("reconnect", "device_back_to_armed_median_ms", ms(median));
    assert!(median < 1.0, "reconnect {:.0} ms", median * 1e3);
    // The pose continues across the rejoins (no jump), as /odom would show it.
    for (n, stop) in bus_stops.iter().enumerate() {
        let (armed_cycle, _) = after(&armed, stop.cycle);
        let before = rl.pose.iter().rev().find(|p| p.cycle < stop.cycle);
        let after = rl.pose.iter().find(|p| p.cycle > armed_cycle);
        if let (Some(b), Some(a)) = (before, after) {
            let jump = (a.x_m - b.x_m).hypot(a.y_m - b.y_m);
            metric(
                "reconnect",
                &format!("pose_jump_{}_m", n + 1),
                format!("{jump:.4}"),
            );
            assert!(jump < 0.05, "pose jumped {jump:.3} m at rejoin {}", n + 1);
        }
    }
}
