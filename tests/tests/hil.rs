//! Hardware-in-the-loop tests over a real Linux vcan bus.
//!
//! Each test is a `rmp_tests::hil::case`: on a host with vcan it runs here; on a host without
//! CAN the first one boots a VM with every case inside and each reports the guest's verdict; with
//! neither, a visible skip (a failure under `RMP_HIL_REQUIRED=1`). See `tests/src/hil/mod.rs`.

use std::io;
use std::time::{Duration, Instant};

use rmp_tests::hil::{self, Ctx, can};
use socketcan::{CanFrame, EmbeddedFrame, Frame, Socket};

/// `CAN_ERR_BUSOFF` from linux/can/error.h: the controller went bus-off.
const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
/// `CAN_ERR_CRTL` from linux/can/error.h: controller problems (details in data[1]).
const CAN_ERR_CRTL: u32 = 0x0000_0004;

macro_rules! hil_test {
    ($(#[$meta:meta])* fn $name:ident($ctx:ident) $body:block) => {
        $(#[$meta])*
        #[test]
        fn $name() {
            hil::case(stringify!($name), |$ctx: &Ctx| $body)
        }
    };
}

fn expect_frame(sock: &socketcan::CanSocket, what: &str) -> CanFrame {
    match can::read_within(sock, Duration::from_secs(2)) {
        Ok(Some(f)) => f,
        Ok(None) => panic!("{what}: nothing received within 2 s"),
        Err(e) => panic!("{what}: read failed: {e}"),
    }
}

hil_test! {
    /// The kernel CAN stack the other cases stand on: raw sockets on the bus see each other's
    /// frames byte for byte, an error filter lets exactly the subscribed sockets see an injected
    /// bus-off error frame, short-DLC frames pass unchanged, and a sender writing as fast as it
    /// can gets no error at all: vcan delivers within the write and never pushes back.
    fn vcan_stack(ctx) {
        let bus = ctx.bus();
        let tx = can::open(bus, false).expect("open tx socket");
        let errs = can::open(bus, true).expect("open error-subscribed socket");
        let plain = can::open(bus, false).expect("open plain socket");

        // 1. Data frames cross the bus unchanged.
        let payload = [1, 2, 3, 4, 5, 6, 7, 8];
        tx.write_frame(&can::data_frame(0x123, &payload)).expect("write 0x123");
        for (sock, who) in [(&errs, "error-subscribed"), (&plain, "plain")] {
            let f = expect_frame(sock, who);
            assert_eq!(f.raw_id() & 0x7FF, 0x123, "{who}: id");
            assert_eq!(f.data(), payload, "{who}: payload");
        }

        // 2. An injected bus-off error frame reaches only the socket with an error filter.
        let err = can::error_frame(CAN_ERR_BUSOFF | CAN_ERR_CRTL, &[0; 8]);
        tx.write_frame(&err).expect("write error frame");
        tx.write_frame(&can::data_frame(0x124, &[0xAA])).expect("write 0x124");
        match expect_frame(&errs, "error-subscribed, error frame") {
            CanFrame::Error(e) => {
                assert!(e.error_bits() & CAN_ERR_BUSOFF != 0, "bus-off bit: {:#x}", e.error_bits())
            }
            other => panic!("expected the error frame first, got {other:?}"),
        }
        let f = expect_frame(&errs, "error-subscribed, after error");
        assert_eq!(f.raw_id() & 0x7FF, 0x124);
        let f = expect_frame(&plain, "plain, error filtered out");
        assert!(!f.is_error_frame(), "plain socket received an error frame: {f:?}");
        assert_eq!(f.raw_id() & 0x7FF, 0x124, "plain socket: first frame after the error");

        // 3. A frame with a DLC too short for its id is carried as is (the runtime must reject it).
        tx.write_frame(&can::frame_with_dlc(0x400, 2, [9; 8])).expect("write short 0x400");
        let f = expect_frame(&plain, "short DLC");
        assert_eq!((f.raw_id() & 0x7FF, f.len()), (0x400, 2));

        // 4. Outrunning the bus: count what non-blocking writes return.
        drop(errs);
        drop(plain);
        let blaster = can::open(bus, false).expect("open blaster");
        blaster.set_nonblocking(true).expect("non-blocking");
        let frame = can::data_frame(0x7F0, &[0x55; 8]);
        let (mut ok, mut full, mut other) = (0u64, 0u64, Vec::new());
        let started = Instant::now();
        while started.elapsed() < Duration::from_millis(500) {
            match blaster.write_frame(&frame) {
                Ok(()) => ok += 1,
                Err(e) if e.raw_os_error() == Some(libc::ENOBUFS)
                    || e.kind() == io::ErrorKind::WouldBlock => full += 1,
                Err(e) => other.push(e.to_string()),
            }
        }
        let rate = ok as f64 / started.elapsed().as_secs_f64();
        ctx.metric("vcan_write_frames_per_s", format!("{rate:.0}"));
        ctx.metric("vcan_write_queue_full", full);
        assert!(other.is_empty(), "unexpected write errors: {:?}", &other[..other.len().min(5)]);
        assert!(ok > 1000, "only {ok} frames written in 0.5 s");
        // vcan has no transmit queue: the kernel hands each frame to its receivers within the
        // write (measured: 0 refusals in ≈ 21 000 writes), so it never pushes back. A refusal here
        // means the bus under the HIL cases is no longer the instant one they were written for
        // (their timing bounds assume it); the runtime's queue-full path is tested against a
        // scripted bus (crates/rmp-cli/tests/executor_safety.rs).
        assert_eq!(full, 0, "vcan refused {full} of {} writes with ENOBUFS/EAGAIN", ok + full);

        // 5. After the burst the bus still carries frames to a fresh reader.
        let reader = can::open(bus, false).expect("open reader");
        std::thread::sleep(Duration::from_millis(20));
        tx.write_frame(&can::data_frame(0x125, &[7])).expect("write 0x125");
        let f = expect_frame(&reader, "after burst");
        assert_eq!(f.raw_id() & 0x7FF, 0x125);
    }
}

// ---------------------------------------------------------------- the runtime against the sim

use rmp_can::{ConfigCommand, ModeRequest};
use rmp_log::export::cycle_table;
use rmp_log::{CommandSource, LogData, read_log};
use rmp_tests::hil::procs::Proc;
use rmp_tests::hil::rig::{Rig, wait_for_motion};
use rmp_tests::hil::trace::{self, Trace};

/// The controller and reference of the thesis' self-balance experiment: the Oriolo tracker on
/// the 1 m circle (period 15 s).
const CIRCLE: [&str; 8] = [
    "--mode",
    "balance",
    "--controller",
    "oriolo-tracker",
    "--trajectory",
    "circle",
    "--json",
    "--spin-us",
];
const CIRCLE_PERIOD_S: f64 = 15.0;
/// The runtime's period.
const PERIOD_S: f64 = 0.01;

/// `rmp run` arguments for the circle, with `--duration` when given, and SCHED_FIFO where
/// permitted (root: the guest, or a root CI host).
fn circle_args(duration_s: Option<f64>) -> Vec<String> {
    let mut a: Vec<String> = CIRCLE.iter().map(|s| s.to_string()).collect();
    a.push("200".into());
    if let Some(d) = duration_s {
        a.extend(["--duration".into(), format!("{d}")]);
    }
    a.extend(rt_args());
    a
}

fn rt_args() -> Vec<String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        vec!["--rt-priority".into(), "80".into()]
    } else {
        Vec::new()
    }
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// The JSON summary `rmp run --json` printed.
fn summary(run: &Proc) -> serde_json::Value {
    let out = run.stdout();
    let start = out
        .find('{')
        .unwrap_or_else(|| panic!("no JSON summary\n{}", run.output()));
    serde_json::from_str(&out[start..])
        .unwrap_or_else(|e| panic!("bad JSON summary: {e}\n{}", run.output()))
}

fn log_of(rig: &Rig) -> LogData {
    read_log(rig.run_log())
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", rig.run_log().display()))
}

fn events<'a>(log: &'a LogData, kind: &str) -> Vec<&'a rmp_log::EventEntry> {
    log.events.iter().filter(|e| e.kind == kind).collect()
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Starts the simulator and waits until its first status set is on the bus.
fn start_sim(rig: &Rig, extra: &[&str]) -> Proc {
    let mut sim = rig.sim(extra);
    let sock = can::open(rig_bus(rig), false).expect("open");
    let until = Instant::now() + Duration::from_secs(20);
    while Instant::now() < until {
        if let Ok(Some(f)) = can::read_within(&sock, Duration::from_millis(100))
            && f.raw_id() & 0x7FF == 0x407
        {
            return sim;
        }
        assert!(sim.running(), "rmp sim exited early\n{}", sim.output());
    }
    panic!("rmp sim sent no status set within 20 s\n{}", sim.output());
}

fn rig_bus<'a>(rig: &'a Rig) -> &'a str {
    rig.bus()
}

/// The runtime's own logged lateness (wake-up jitter + compute, s) of the cycle that wrote the
/// first command with `source` after `after_cycle`, and that cycle: the only excuse a wall-clock
/// bound accepts is lateness the runtime measured and logged itself.
fn first_command_after(
    log: &LogData,
    after_cycle: u64,
    pred: impl Fn(&rmp_log::CommandRecord) -> bool,
) -> Option<(u64, f64)> {
    let c = log
        .command
        .iter()
        .find(|c| c.cycle > after_cycle && pred(c))?;
    let late = log
        .timing
        .iter()
        .find(|t| t.cycle == c.cycle)
        .map_or(0.0, |t| t.wake_jitter_s.max(0.0) + t.compute_s.max(0.0));
    Some((c.cycle, late))
}

/// What a wall-clock bound on a safe stop forgives: the runtime's own logged lateness of the
/// stopping cycle, capped at one period — a runtime slower than that is late, not excused.
fn lateness_allowance_s(logged_s: f64) -> f64 {
    logged_s.clamp(0.0, PERIOD_S)
}

/// How long a latched safe stop must show zero commands on the bus after its first zero.
const LATCH_SEEN: Duration = Duration::from_millis(500);
/// The same when the stop may be SIGINT's controlled stop, whose zero hold is 0.5 s: 50
/// commands span 490 ms on the bus, less when a late cycle skips one (CI saw exactly 500 ms).
const CONTROLLED_STOP_ZEROS: Duration = Duration::from_millis(440);

/// Every command after the first zero one at or after `from` is zero: the stop is latched, and
/// the bus shows it for longer than `min_zero` (the evidence a latch needs; a controlled stop's
/// own zero hold of 0.5 s spans only 49 periods from its first command to its last).
fn assert_latched_zero(trace: &Trace, from: Duration, min_zero: Duration, what: &str) -> Duration {
    let cmds = trace.commands();
    let first_zero = cmds
        .iter()
        .find(|c| c.t >= from && trace::is_zero(&c.v))
        .unwrap_or_else(|| panic!("{what}: no zero command after {:.3} s", from.as_secs_f64()));
    let moving: Vec<_> = cmds
        .iter()
        .filter(|c| c.t > first_zero.t && !trace::is_zero(&c.v))
        .collect();
    assert!(
        moving.is_empty(),
        "{what}: the stop is not latched: {} non-zero commands after the first zero at {:.3} s, first {:?} at {:.3} s",
        moving.len(),
        first_zero.t.as_secs_f64(),
        moving[0].v,
        moving[0].t.as_secs_f64()
    );
    let tail = cmds.last().map_or(Duration::ZERO, |c| c.t) - first_zero.t;
    assert!(
        tail > min_zero,
        "{what}: zero commands only for {:.0} ms (bound {:.0} ms)",
        ms(tail),
        ms(min_zero)
    );
    first_zero.t
}

/// A scenario whose set-up was disturbed before its fault was injected (the runtime had
/// already stopped, e.g. because the shared host starved the VM): it is run again, up to three
/// times in all; every attempt is reported.
struct Disturbed(String);

fn with_retries(ctx: &Ctx, mut attempt: impl FnMut(u32) -> Result<(), Disturbed>) {
    let mut why = Vec::new();
    for n in 1..=3 {
        match attempt(n) {
            Ok(()) => {
                ctx.metric("attempts", n);
                return;
            }
            Err(Disturbed(w)) => {
                ctx.metric(&format!("disturbed_attempt_{n}"), w.replace(' ', "_"));
                why.push(w);
            }
        }
    }
    panic!("every attempt was disturbed before the fault was injected: {why:?}");
}

/// Whether the runtime was moving the robot just before `t` (its last command before `t` is
/// non-zero): the precondition of every injected fault. A runtime that had already stopped is
/// a disturbed attempt only when the bus explains the stop (the simulator fell silent: the
/// shared host starved the VM, see [`unexplained_stops`]); a stop the runtime made on its own,
/// or one no log can explain, fails the case instead of being retried away.
fn moving_before(trace: &Trace, log: Option<&LogData>, t: Duration) -> Result<(), Disturbed> {
    let last = trace.commands().iter().rfind(|c| c.t < t).copied();
    if last.is_some_and(|c| !trace::is_zero(&c.v)) {
        return Ok(());
    }
    let at = last.map_or_else(
        || "no command before the fault".to_string(),
        |c| {
            format!(
                "runtime already stopped at {:.3}s (command {:?})",
                c.t.as_secs_f64(),
                c.v
            )
        },
    );
    let Some(log) = log else {
        panic!("{at}, and no readable log says why: the runtime's cause cannot be excluded");
    };
    let stops = unexplained_stops(trace, log, Duration::ZERO)
        .map_err(|Disturbed(why)| Disturbed(format!("{at}: {why}")))?;
    panic!(
        "{at}: the runtime stopped on its own before the fault (cause=runtime, not retried); \
         safe stops: {stops:?}\n{}",
        timeline(trace, log, t.saturating_sub(Duration::from_secs(1)), t)
    );
}

/// A readable timeline for failure messages: bus frames (status-set ends, commands, errors) and
/// the runtime's events, between `from` and `to` on the bus time base.
fn timeline(trace: &Trace, log: &LogData, from: Duration, to: Duration) -> String {
    let mut out = String::from("--- bus ---\n");
    for s in trace.seen.iter().filter(|s| s.t >= from && s.t <= to) {
        let what = match s.data_id() {
            Some(0x407) => "set end (0x407)".to_string(),
            Some(0x413) => format!("cmd {:02X?}", &s.data()[..s.data().len().min(4)]),
            Some(id) if (0x400..0x407).contains(&id) => continue,
            Some(id) => format!("id {id:#05x} dlc {}", s.data().len()),
            None => format!("{:?}", s.frame),
        };
        out.push_str(&format!("{:9.4} {what}\n", s.t.as_secs_f64()));
    }
    out.push_str("--- runtime events ---\n");
    for e in &log.events {
        out.push_str(&format!(
            "cycle {:5} t {:8.3} {} {} {}\n",
            e.cycle,
            e.t_ns as f64 * 1e-9,
            e.kind,
            e.message,
            e.detail
        ));
    }
    out
}

/// A status-loss safe stop that the bus explains (the simulator was silent > 45 ms in the
/// 150 ms before the runtime's first zero command) is a disturbance; any other safe stop is a
/// failure of the case.
fn unexplained_stops(
    trace: &Trace,
    log: &LogData,
    from: Duration,
) -> Result<Vec<String>, Disturbed> {
    let stops = events(log, "safe-stop");
    if stops.is_empty() {
        return Ok(Vec::new());
    }
    let cmds = trace.commands();
    let moving = cmds
        .iter()
        .position(|c| c.t >= from && !trace::is_zero(&c.v));
    let t_zero = moving.and_then(|i| cmds[i..].iter().find(|c| trace::is_zero(&c.v)).map(|c| c.t));
    if let Some(t_zero) = t_zero {
        let gap = longest_set_gap_in(
            trace,
            t_zero.saturating_sub(Duration::from_millis(150)),
            t_zero,
        );
        if stops[0].detail.contains("StatusLost") && gap > Duration::from_millis(45) {
            return Err(Disturbed(format!(
                "simulator silent for {:.0} ms before the stop at {:.3}s",
                ms(gap),
                t_zero.as_secs_f64()
            )));
        }
    }
    Ok(stops
        .iter()
        .map(|e| format!("cycle {} {}", e.cycle, e.detail))
        .collect())
}

/// The longest silence between two status sets (0x407) with the later one in `[from, to]`,
/// counting the silence up to `to` itself.
fn longest_set_gap_in(trace: &Trace, from: Duration, to: Duration) -> Duration {
    let ends: Vec<Duration> = trace.echoes().iter().map(|e| e.t).collect();
    let mut worst = Duration::ZERO;
    for w in ends.windows(2) {
        if w[1] >= from && w[0] <= to {
            worst = worst.max(w[1].min(to) - w[0]);
        }
    }
    if let Some(last) = ends.iter().rfind(|t| **t <= to) {
        worst = worst.max(to - *last);
    }
    worst
}

/// How far the pre-run drive of `handshake` moves the robot at least (0.5 m/s for 0.8 s, less
/// the firmware's ramps).
/// Measured: 0.60 m.
const PRE_DRIVE_MIN_M: f64 = 0.3;

/// Drives the simulated robot from the test's own socket (≈ 0.5 m/s, turning, for 0.8 s), then
/// waits 1.5 s: the firmware holds the last command 0.4 s and ramps to a stop. Afterwards the
/// integrators read what a robot that was moved before the run shows.
fn drive_before_the_runtime(bus: &str) {
    let sock = can::open(bus, false).expect("open the pre-run driver's socket");
    let cmd = rmp_can::RmpFrame::Command(rmp_can::CommandFrame {
        velocity_counts: 200,
        turn_counts: 100,
        config: ConfigCommand::None,
    })
    .to_raw();
    let frame = can::data_frame(0x413, cmd.data());
    let start = Instant::now();
    for k in 0..80u32 {
        let due = start + Duration::from_millis(10) * k;
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        sock.write_frame(&frame)
            .expect("write a pre-run drive command");
    }
    std::thread::sleep(Duration::from_millis(1500));
}

hil_test! {
    /// Start-up handshake over the bus: zero commands until complete status sets arrive, the
    /// integrators (non-zero: the robot was driven before the run) reset and read back about
    /// zero, scales and lockout, the operational mode
    /// set and confirmed in 0x406, and only then motion.
    fn handshake(ctx) {
        let mut rig = Rig::new(ctx);
        // The robot was driven before the run (balancing on its own CU, so that it is still
        // upright when the runtime asks for balance mode): its integrators do not read zero when
        // the runtime starts, so only the runtime's reset can bring them to zero.
        let balancing = ctx.work_dir().join("balancing.toml");
        std::fs::write(&balancing, "[sim.firmware]\ninitial_mode = \"balance\"\n")
            .expect("write balancing.toml");
        let mut sim = start_sim(&rig, &["--config", balancing.to_str().unwrap_or_default()]);
        drive_before_the_runtime(ctx.bus());
        let t_runtime = rig.now();
        let mut run = rig.run(&strs(&circle_args(Some(4.0))));
        run.expect_success(Duration::from_secs(40));
        sim.signal(libc::SIGINT);
        sim.expect_success(Duration::from_secs(10));
        let trace = rig.trace();
        let cmds: Vec<_> = trace.commands().into_iter().filter(|c| c.t >= t_runtime).collect();
        assert!(!cmds.is_empty(), "no command on the bus\n{}", run.output());
        let t_first = cmds[0].t;
        let at = |pred: &dyn Fn(&ConfigCommand) -> bool, what: &str| {
            cmds.iter()
                .find(|c| pred(&c.v.config))
                .map(|c| c.t)
                .unwrap_or_else(|| panic!("no {what} command on the bus"))
        };
        let t_reset = at(&|c| matches!(c, ConfigCommand::ResetIntegrators(_)), "reset-integrators");
        let t_lockout = at(&|c| matches!(c, ConfigCommand::BalanceLockout(_)), "balance-lockout");
        let t_mode = at(
            &|c| matches!(c, ConfigCommand::OperationalMode(ModeRequest::Balance)),
            "operational-mode balance",
        );
        let sets_before_reset = trace.echoes().iter().filter(|e| e.t < t_reset).count();
        assert!(sets_before_reset >= 3, "reset after only {sets_before_reset} status sets");
        assert!(t_first < t_reset && t_reset < t_lockout && t_lockout <= t_mode, "order: first {t_first:?} reset {t_reset:?} lockout {t_lockout:?} mode {t_mode:?}");
        // The integrators read what the drive left until the reset, about zero after it (before
        // the mode change).
        let fore_aft = trace.fore_aft_m();
        let before_reset = fore_aft.iter().rfind(|d| d.t < t_reset).map_or(f64::NAN, |d| d.v);
        ctx.metric("fore_aft_before_reset_m", format!("{before_reset:.3}"));
        assert!(
            before_reset.abs() >= PRE_DRIVE_MIN_M,
            "fore/aft displacement {before_reset:.3} m before the reset: the pre-run drive did not move the robot (≥ {PRE_DRIVE_MIN_M} m expected)"
        );
        let zeroed = fore_aft
            .iter()
            .find(|d| d.t > t_reset && d.t < t_mode && d.v.abs() < 0.005)
            .map(|d| d.t);
        assert!(zeroed.is_some(), "no fore/aft displacement read ~0 between reset and mode (it read {before_reset:.3} m before the reset)");
        let t_confirm = trace
            .reported_modes()
            .iter()
            .find(|m| m.t > t_mode && m.v == 2)
            .map(|m| m.t)
            .expect("0x406 never reported balance mode after the mode command");
        let t_motion = cmds
            .iter()
            .find(|c| !trace::is_zero(&c.v))
            .map(|c| c.t)
            .expect("no motion command after the handshake");
        assert!(t_motion > t_confirm, "motion at {t_motion:?} before the mode was confirmed at {t_confirm:?}");
        for c in cmds.iter().filter(|c| c.t < t_motion) {
            assert!(trace::is_zero(&c.v), "non-zero command during the handshake: {:?}", c.v);
        }
        let log = log_of(&rig);
        assert!(log.finished, "log not finished: {:?}", log.stop_reason);
        assert_eq!(events(&log, "armed").len(), 1, "armed events");
        let trace_stops = events(&log, "safe-stop");
        assert!(trace_stops.is_empty(), "safe stop during the handshake run: {:?}", trace_stops.first().map(|e| &e.detail));
        let rel = |t: Duration| format!("{:.0}", ms(t - t_first));
        ctx.metric("reset_after_first_command_ms", rel(t_reset));
        ctx.metric("mode_confirmed_ms", rel(t_confirm));
        ctx.metric("first_motion_ms", rel(t_motion));
    }
}

hil_test! {
    /// The thesis' circle in self-balance mode with the Oriolo tracker, closed through the bus:
    /// after one period (15 s) the simulator's true position stays near the runtime's reference.
    fn circle_oriolo_balance(ctx) {
        with_retries(ctx, |_| {
            let mut rig = Rig::new(ctx);
            let sim_log = ctx.work_dir().join("sim.mcap");
            let mut sim = start_sim(&rig, &["--log", sim_log.to_str().unwrap_or_default()]);
            let duration = CIRCLE_PERIOD_S + 5.0;
            let mut run = rig.run(&strs(&circle_args(Some(duration))));
            run.expect_success(Duration::from_secs(90));
            sim.signal(libc::SIGINT);
            let _ = sim.wait_for(Duration::from_secs(5));
            let trace = rig.trace();
            let s = summary(&run);
            let log = log_of(&rig);
            let stops = unexplained_stops(&trace, &log, Duration::ZERO)?;
            assert!(stops.is_empty(), "safe stop during the circle: {stops:?}");
            // /can/rx carries each frame's kernel receive time (SO_TIMESTAMPNS) in read order:
            // never decreasing beyond the mapping's clock-read noise (100 µs), and not the
            // cycle's nominal time the frames were read in. The kernel stamps a vcan frame as
            // it is queued on the writing CPU's backlog, and the two CPUs' backlogs are drained
            // independently, so the read order can invert two stamps: the likely cause of what
            // the emulated guest showed, 0–6 inversions in ~16,000 frames, by up to 1.1 ms,
            // between frames read in the same cycle. At most one inversion per thousand frames
            // is allowed (counted as reorderings: the cycles with one), none longer than a fifth of a
            // period (a mapping off by a period fails).
            let mut previous = (0u64, 0u16, 0u64);
            let mut at_nominal = 0usize;
            let mut before_read_us = Vec::with_capacity(log.can_rx.len());
            let mut inversions = Vec::new();
            for f in &log.can_rx {
                if f.t_ns + RX_ORDER_NOISE_NS < previous.0 {
                    inversions.push(format!(
                        "0x{:03X} of cycle {} at {} ns after 0x{:03X} of cycle {} at {} ns",
                        f.id, f.cycle, f.t_ns, previous.1, previous.2, previous.0
                    ));
                    assert!(f.t_ns + RX_ORDER_INVERSION_MAX_NS >= previous.0, "frame {}", inversions[inversions.len() - 1]);
                }
                if f.t_ns >= previous.0 {
                    previous = (f.t_ns, f.id, f.cycle);
                }
                let nominal = f.cycle * 10_000_000;
                if f.t_ns == nominal {
                    at_nominal += 1;
                }
                before_read_us.push((nominal as f64 - f.t_ns as f64) * 1e-3);
            }
            assert!(log.can_rx.len() > 1000, "only {} frames logged", log.can_rx.len());
            // One backlog drained late inverts the run of frames queued behind it at once, so the
            // bound counts such events (the cycles with an inversion), not the frames of each
            // run: a run of six frames is one reordering, not six.
            let inverted_cycles: std::collections::BTreeSet<&str> = inversions
                .iter()
                .filter_map(|i| i.split(" of cycle ").nth(1)?.split(' ').next())
                .collect();
            ctx.metric("rx_order_inversions", inversions.len());
            ctx.metric("rx_order_inverted_cycles", inverted_cycles.len());
            for (i, inv) in inversions.iter().take(3).enumerate() {
                ctx.metric(&format!("rx_order_inversion_{i}"), inv.replace(' ', "_"));
            }
            assert!(
                inverted_cycles.len() * 1000 <= log.can_rx.len(),
                "{} of {} frames ({} cycles) logged with a receive time before the frame ahead of them: {inversions:?}",
                inversions.len(),
                log.can_rx.len(),
                inverted_cycles.len()
            );
            assert!(
                at_nominal * 10 < log.can_rx.len(),
                "{at_nominal} of {} frames stamped with their cycle's nominal time",
                log.can_rx.len()
            );
            ctx.metric(
                "rx_before_cycle_start_median_us",
                format!("{:.0}", rmp_log::quantile::median(&mut before_read_us)),
            );
            let armed = s["armed_at_s"].as_f64().expect("never armed");
            let table = cycle_table(&log);
            assert!(table.has_reference, "no reference signals in the log");
            let late: Vec<f64> = table
                .rows
                .iter()
                .filter(|r| r.t_s >= armed + CIRCLE_PERIOD_S && !r.x_ref_m.is_nan() && !r.x_m.is_nan())
                .map(|r| (r.x_m - r.x_ref_m).hypot(r.y_m - r.y_ref_m))
                .collect();
            assert!(
                late.len() > 200,
                "only {} tracked cycles after one period (armed at {armed} s, {} rows, last t {:?}, {} with reference)",
                late.len(),
                table.rows.len(),
                table.rows.last().map(|r| r.t_s),
                table.rows.iter().filter(|r| !r.x_ref_m.is_nan()).count()
            );
            let (max, rms) = max_rms(&late);
            ctx.metric("estimate_tracking_max_after_period_m", format!("{max:.4}"));
            ctx.metric("estimate_tracking_rms_after_period_m", format!("{rms:.4}"));
            ctx.metric("overruns", &s["timing"]["overruns"]);
            // The judge is the simulator's truth, not the runtime's own estimate.
            let sl = read_log(&sim_log).unwrap_or_else(|e| panic!("sim log {}: {e}", sim_log.display()));
            let (offset_ms, truth) = truth_tracking_errors(&log, &sl, &table, armed + CIRCLE_PERIOD_S);
            assert!(truth.len() > 200, "only {} truth records after one period", truth.len());
            let (max, rms) = max_rms(&truth);
            ctx.metric("sim_to_runtime_clock_offset_ms", format!("{offset_ms:.1}"));
            ctx.metric("truth_tracking_max_after_period_m", format!("{max:.4}"));
            ctx.metric("truth_tracking_rms_after_period_m", format!("{rms:.4}"));
            ctx.metric("truth_tracking_bound_m", CIRCLE_TRUTH_BOUND_M);
            assert!(
                max < CIRCLE_TRUTH_BOUND_M,
                "true tracking error after one period {max:.4} m (bound {CIRCLE_TRUTH_BOUND_M} m)"
            );
            Ok(())
        });
    }
}

/// Bound on the simulator's true distance from the runtime's circle reference after one period.
/// Measured: 0.022 m in virtual time (`rmp run`, in-process simulator); over the bus in the
/// emulated VM, 0.023 m and 0.0234 m max (0.018 m RMS) in two full CI runs. The bound leaves
/// 0.017 m (≈ 70 %) for a VM whose loop overruns now and then on a loaded host; it is about what
/// a tracker lagging the reference by 0.1 s at the circle's 0.42 m/s would show.
const CIRCLE_TRUTH_BOUND_M: f64 = 0.04;

fn max_rms(e: &[f64]) -> (f64, f64) {
    let max = e.iter().cloned().fold(0.0, f64::max);
    let rms = (e.iter().map(|e| e * e).sum::<f64>() / e.len().max(1) as f64).sqrt();
    (max, rms)
}

/// The simulator's true position against the runtime's reference at the same instant, for every
/// truth record at runtime time `from_s` or later. The logs have separate time bases: the k-th
/// 0x413 the runtime wrote is the k-th the simulator received, and the median of those pairs'
/// time differences maps one base onto the other. Returns that offset (ms) and the errors (m).
fn truth_tracking_errors(
    run: &LogData,
    sim: &LogData,
    table: &rmp_log::export::CycleTable,
    from_s: f64,
) -> (f64, Vec<f64>) {
    let tx = run.can_tx.iter().filter(|f| f.id == 0x413);
    let rx = sim.can_rx.iter().filter(|f| f.id == 0x413);
    let mut offsets: Vec<f64> = tx
        .zip(rx)
        .map(|(t, r)| r.t_ns as f64 - t.t_ns as f64)
        .collect();
    assert!(
        offsets.len() > 1000,
        "only {} commands to align the logs",
        offsets.len()
    );
    let offset_ns = rmp_log::quantile::median(&mut offsets);
    let rows: Vec<_> = table
        .rows
        .iter()
        .filter(|r| !r.t_s.is_nan() && !r.x_ref_m.is_nan())
        .collect();
    let errors = sim
        .sim_truth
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
        .collect();
    (offset_ns * 1e-6, errors)
}

hil_test! {
    /// Tractor mode, the runtime's LQR balancing the robot itself from 2°: pitch within 5
    /// counts (±0.64°) after 5 s, read from the runtime's log and from the bus.
    fn tractor_lqr_from_2deg(ctx) {
        let rig = Rig::new(ctx);
        // The robot starts leaning 2° forward on a stand (the simulator's front support moved
        // to 2°): in tractor mode it rests there, whatever the handshake takes, until the
        // runtime's LQR lifts it.
        let x0 = format!("0,0,0,{}", 2f64.to_radians());
        let stand = ctx.work_dir().join("stand.toml");
        std::fs::write(
            &stand,
            format!("[sim.support]\nfront_pitch_rad = {}\n", 2f64.to_radians()),
        )
        .expect("write stand.toml");
        let mut sim = start_sim(&rig, &["--x0", &x0, "--config", stand.to_str().unwrap_or_default()]);
        let mut args = vec![
            "--mode".to_string(), "tractor".into(), "--controller".into(), "lqr-regulator".into(),
            "--x0".into(), x0.clone(), "--duration".into(), "7".into(), "--json".into(),
        ];
        args.extend(rt_args());
        let mut run = rig.run(&strs(&args));
        run.expect_success(Duration::from_secs(60));
        sim.signal(libc::SIGINT);
        let _ = sim.wait_for(Duration::from_secs(5));
        let s = summary(&run);
        let armed = s["armed_at_s"].as_f64().expect("never armed");
        let log = log_of(&rig);
        assert!(events(&log, "safe-stop").is_empty(), "safe stop in tractor mode");
        let late: Vec<f64> = log
            .status
            .iter()
            .filter(|r| r.t_ns as f64 * 1e-9 >= armed + 5.0)
            .map(|r| r.pitch_rad.to_degrees())
            .collect();
        assert!(late.len() > 100, "only {} status records after 5 s", late.len());
        let worst = late.iter().cloned().fold(0.0, |a: f64, p| a.max(p.abs()));
        let pitch_at = |t: f64| {
            log.status
                .iter()
                .find(|r| r.t_ns as f64 * 1e-9 >= t)
                .map_or(f64::NAN, |r| r.pitch_rad.to_degrees())
        };
        ctx.metric("pitch_first_status_deg", format!("{:.2}", pitch_at(0.0)));
        ctx.metric("pitch_at_arming_deg", format!("{:.2}", pitch_at(armed)));
        ctx.metric("max_abs_pitch_after_5s_deg", format!("{worst:.3}"));
        // The bound is in pitch counts (0.128° each, table 5.3): 5 counts, 0.64°. In the
        // emulated VM the runtime's cycle is not phase-locked to the status cadence, so a set can
        // be up to a period old when read; runs settle at 3–4 counts.
        let bound = 5.0 / 7.8;
        assert!(worst <= bound + 1e-9, "pitch {worst:.3}° after 5 s (bound {bound:.3}°, 5 counts)");
    }
}

hil_test! {
    /// The simulator stops sending (its process is frozen with SIGSTOP): the runtime safe-stops
    /// within 50 ms of the cycle that read the last complete status set, and stays stopped
    /// when the sets come back.
    fn sim_silence_safe_stop(ctx) {
        with_retries(ctx, |n| {
            let mut rig = Rig::new(ctx);
            let mut sim = start_sim(&rig, &[]);
            let mut run = rig.run(&strs(&circle_args(None)));
            assert!(wait_for_motion(ctx.bus(), Duration::from_secs(30)), "never moved\n{}", run.output());
            std::thread::sleep(Duration::from_secs(2));
            sim.signal(libc::SIGSTOP);
            let t_stop = rig.now();
            std::thread::sleep(Duration::from_millis(1500));
            sim.signal(libc::SIGCONT);
            std::thread::sleep(Duration::from_millis(1500));
            run.signal(libc::SIGINT);
            run.expect_success(Duration::from_secs(20));
            sim.signal(libc::SIGINT);
            let _ = sim.wait_for(Duration::from_secs(5));
            let trace = rig.trace();
            let log = log_of(&rig);
            let t_last_set = trace
                .echoes()
                .iter()
                .rfind(|e| e.t <= t_stop)
                .map(|e| e.t)
                .expect("no status set before the freeze");
            moving_before(&trace, Some(&log), t_last_set)?;
            let diag = || timeline(&trace, &log, t_last_set - Duration::from_millis(60), t_last_set + Duration::from_millis(250));
            let t_zero = assert_latched_zero(&trace, t_last_set, LATCH_SEEN, "sim silence");
            let stops = events(&log, "safe-stop");
            assert_eq!(stops.len(), 1, "safe-stop events\n{}", diag());
            assert!(stops[0].detail.contains("StatusLost"), "reason: {}\n{}", stops[0].detail, diag());
            assert!(!events(&log, "degraded").is_empty(), "no degraded phase logged before the stop");
            let (_, late) = first_command_after(&log, stops[0].cycle.saturating_sub(1), |c| {
                c.source == CommandSource::Zero
            })
            .expect("no zero command logged after the safe stop");
            // The runtime's cycles are not phase-locked to the robot's status cadence: the last
            // set can reach the bus up to a period before the cycle that reads it. The rule
            // counts the runtime's cycles from that read: 5 periods (50 ms) without a new set.
            let t_read = trace
                .commands()
                .iter()
                .find(|c| c.t > t_last_set)
                .map(|c| c.t)
                .expect("no command after the last complete set");
            let gap = t_zero - t_read;
            let age = t_zero - t_last_set;
            let allowed = lateness_allowance_s(late);
            ctx.metric(&format!("last_read_to_zero_command_ms_{n}"), format!("{:.1}", ms(gap)));
            ctx.metric(&format!("last_set_to_zero_command_ms_{n}"), format!("{:.1}", ms(age)));
            ctx.metric(&format!("logged_lateness_ms_{n}"), format!("{:.1}", late * 1e3));
            ctx.metric(&format!("lateness_allowance_ms_{n}"), format!("{:.1}", allowed * 1e3));
            assert!(
                gap.as_secs_f64() <= 0.050 + 0.2 * PERIOD_S + allowed,
                "zero command {:.1} ms after the cycle that read the last complete set (bound 50 ms + 2 ms + {:.1} ms logged lateness, at most one period)\n{}",
                ms(gap),
                allowed * 1e3,
                diag()
            );
            // The set's age counts from its kernel receive time, so the stop is also within
            // 50 ms of the set on the bus.
            assert!(
                age.as_secs_f64() <= 0.050 + 0.2 * PERIOD_S + allowed,
                "zero command {:.1} ms after the last complete set on the bus (bound 50 ms + 2 ms + {:.1} ms logged lateness, at most one period)\n{}",
                ms(age),
                allowed * 1e3,
                diag()
            );
            Ok(())
        });
    }
}

hil_test! {
    /// The runtime is SIGKILLed mid-circle: the simulator's firmware holds the last command for
    /// 0.4 s (its 0x407 echo shows it), then brings the wheels to a stop. The simulator's log
    /// says what it received and did.
    fn runtime_killed_firmware_holds_then_stops(ctx) {
        with_retries(ctx, |_| {
            let mut rig = Rig::new(ctx);
            let sim_log = ctx.work_dir().join("sim.mcap");
            // A retry's log replaces the last attempt's (rmp never overwrites a log unasked).
            let _ = std::fs::remove_file(&sim_log);
            let mut sim = start_sim(&rig, &["--log", sim_log.to_str().unwrap_or_default()]);
            let mut run = rig.run(&strs(&circle_args(None)));
            assert!(wait_for_motion(ctx.bus(), Duration::from_secs(30)), "never moved\n{}", run.output());
            std::thread::sleep(Duration::from_secs(3));
            run.kill();
            std::thread::sleep(Duration::from_millis(3000));
            sim.signal(libc::SIGINT);
            sim.expect_success(Duration::from_secs(10));
            let trace = rig.trace();
            let cmds = trace.commands();
            let last = *cmds.last().expect("no commands");
            let log = read_log(rig.run_log()).ok();
            moving_before(&trace, log.as_ref(), last.t + Duration::from_millis(1))?;
            let echoes = trace.echoes();
            let held: Vec<_> = echoes.iter().filter(|e| e.t > last.t).collect();
            let expiry = held
                .iter()
                .find(|e| e.v.velocity_command_counts == 0 && e.v.turn_command_counts == 0)
                .map(|e| e.t)
                .expect("the firmware never dropped the held command");
            // The echo is the firmware's held command re-encoded from SI (equal within a count),
            // reported a status set or two after it arrived; from then until expiry, only it.
            let same = |e: &rmp_can::CommandEcho| {
                (i32::from(e.velocity_command_counts) - i32::from(last.v.velocity_counts)).abs() <= 1
                    && (i32::from(e.turn_command_counts) - i32::from(last.v.turn_counts)).abs() <= 1
            };
            let shown = held
                .iter()
                .find(|e| same(&e.v))
                .map(|e| e.t)
                .unwrap_or_else(|| panic!("the echo never showed the last command {:?}", last.v));
            assert!(shown - last.t < Duration::from_millis(50), "echo of the last command after {:.0} ms", ms(shown - last.t));
            for e in held.iter().filter(|e| e.t >= shown && e.t < expiry) {
                assert!(same(&e.v), "echo {:?} during the hold differs from the last command {:?}", e.v, last.v);
            }
            let hold = expiry - last.t;
            ctx.metric("hold_ms", format!("{:.0}", ms(hold)));
            assert!(
                (0.38..=0.47).contains(&hold.as_secs_f64()),
                "the firmware held the last command {:.0} ms (expected 400 ms)",
                ms(hold)
            );
            let speeds = trace.wheel_speed_m_s();
            let final_speed = speeds
                .iter()
                .filter(|s| s.t > expiry + Duration::from_millis(2000))
                .map(|s| s.v.abs())
                .fold(0.0, f64::max);
            ctx.metric("wheel_speed_2s_after_expiry_m_s", format!("{final_speed:.4}"));
            assert!(final_speed < 0.05, "wheels still at {final_speed:.3} m/s 2 s after the hold");
            // The simulator's own record: it received the same last command and its truth stops.
            let sl = read_log(&sim_log).unwrap_or_else(|e| panic!("sim log: {e}"));
            let last_rx = sl.can_rx.iter().rfind(|f| f.id == 0x413).expect("sim received no command");
            assert_eq!(&last_rx.data[..4], &trace.with_id(0x413).last().map(|s| s.data().to_vec()).unwrap_or_default()[..4]);
            let v_end = sl.sim_truth.last().map_or(f64::NAN, |t| t.v_m_s.abs());
            ctx.metric("sim_truth_final_speed_m_s", format!("{v_end:.4}"));
            assert!(v_end < 0.05, "simulator truth still moving at {v_end:.3} m/s");
            Ok(())
        });
    }
}

hil_test! {
    /// A CAN error frame with CAN_ERR_BUSOFF, injected through a raw socket: latched safe stop
    /// within one cycle.
    fn error_frame_busoff_safe_stop(ctx) {
        with_retries(ctx, |n| {
            let mut rig = Rig::new(ctx);
            let mut sim = start_sim(&rig, &[]);
            let mut run = rig.run(&strs(&circle_args(None)));
            assert!(wait_for_motion(ctx.bus(), Duration::from_secs(30)), "never moved\n{}", run.output());
            std::thread::sleep(Duration::from_secs(2));
            let inj = can::open(ctx.bus(), false).expect("open injector");
            inj.write_frame(&can::error_frame(CAN_ERR_BUSOFF, &[0; 8])).expect("inject");
            std::thread::sleep(Duration::from_millis(1500));
            run.signal(libc::SIGINT);
            run.expect_success(Duration::from_secs(20));
            sim.signal(libc::SIGINT);
            let _ = sim.wait_for(Duration::from_secs(5));
            let trace = rig.trace();
            let log = log_of(&rig);
            let t_err = trace.error_frames().first().map(|s| s.t).expect("monitor missed the error frame");
            moving_before(&trace, Some(&log), t_err)?;
            let diag = || timeline(&trace, &log, t_err - Duration::from_millis(30), t_err + Duration::from_millis(60));
            let t_zero = assert_latched_zero(&trace, t_err, LATCH_SEEN, "bus-off");
            let stops = events(&log, "safe-stop");
            assert_eq!(stops.len(), 1, "safe-stop events\n{}", diag());
            assert!(stops[0].detail.contains("ErrorFrame"), "reason {}\n{}", stops[0].detail, diag());
            let err_ev = events(&log, "can-error");
            assert_eq!(err_ev.len(), 1, "can-error events");
            assert!(stops[0].cycle <= err_ev[0].cycle + 1, "safe stop at cycle {} after the error at cycle {}", stops[0].cycle, err_ev[0].cycle);
            let (_, late) = first_command_after(&log, stops[0].cycle.saturating_sub(1), |c| c.source == CommandSource::Zero)
                .expect("no zero command logged");
            let gap = t_zero - t_err;
            let allowed = lateness_allowance_s(late);
            ctx.metric(&format!("error_to_zero_command_ms_{n}"), format!("{:.1}", ms(gap)));
            ctx.metric(&format!("logged_lateness_ms_{n}"), format!("{:.1}", late * 1e3));
            ctx.metric(&format!("lateness_allowance_ms_{n}"), format!("{:.1}", allowed * 1e3));
            assert!(
                gap.as_secs_f64() <= PERIOD_S * 1.2 + allowed,
                "zero command {:.1} ms after the error frame (one cycle + 2 ms + {:.1} ms logged lateness, at most one period)\n{}",
                ms(gap), allowed * 1e3, diag()
            );
            Ok(())
        });
    }
}

/// Sends frames at `rate_hz` for `duration` from a third socket; returns how many were written.
fn inject_for(
    bus: &str,
    rate_hz: f64,
    duration: Duration,
    mut make: impl FnMut(u64) -> CanFrame,
) -> u64 {
    let sock = can::open(bus, false).expect("open injector");
    let start = Instant::now();
    let mut n = 0u64;
    let mut written = 0u64;
    while start.elapsed() < duration {
        let due = start + Duration::from_secs_f64(n as f64 / rate_hz);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        if sock.write_frame(&make(n)).is_ok() {
            written += 1;
        }
        n += 1;
    }
    written
}

/// A small deterministic generator for payloads (xorshift).
fn xorshift(state: &mut u64) -> u64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    *state
}

hil_test! {
    /// Malformed frames at 1 kHz (wrong DLC on status ids, unknown ids with random payloads,
    /// remote and extended frames): counted, logged, and without effect on control.
    fn malformed_frames_1khz(ctx) {
        with_retries(ctx, |_| {
            let mut rig = Rig::new(ctx);
            let mut sim = start_sim(&rig, &[]);
            let mut run = rig.run(&strs(&circle_args(None)));
            assert!(wait_for_motion(ctx.bus(), Duration::from_secs(30)), "never moved\n{}", run.output());
            std::thread::sleep(Duration::from_secs(1));
            let t_start = rig.now();
            let mut rng = 0x9E37_79B9_7F4A_7C15u64;
            let sent = inject_for(ctx.bus(), 1000.0, Duration::from_secs(4), |n| {
                let r = xorshift(&mut rng);
                let payload = r.to_le_bytes();
                match n % 4 {
                    0 => can::frame_with_dlc(0x401 + (r % 7) as u16, (r >> 8) as u8 % 8, payload),
                    1 => can::data_frame([0x123, 0x555, 0x7FF, 0x410][(r % 4) as usize], &payload),
                    2 => can::remote_frame(0x401),
                    _ => can::extended_frame(0x1234_0000 | (r as u32 & 0xFFFF), &payload),
                }
            });
            std::thread::sleep(Duration::from_secs(1));
            run.signal(libc::SIGINT);
            run.expect_success(Duration::from_secs(20));
            sim.signal(libc::SIGINT);
            let _ = sim.wait_for(Duration::from_secs(5));
            let trace = rig.trace();
            let s = summary(&run);
            let log = log_of(&rig);
            moving_before(&trace, Some(&log), t_start)?;
            let stops = match unexplained_stops(&trace, &log, Duration::ZERO) {
                Ok(s) => s,
                Err(d) => {
                    let ends: Vec<Duration> = trace.echoes().iter().map(|e| e.t).collect();
                    let gaps: Vec<String> = ends
                        .windows(2)
                        .filter(|w| w[1] - w[0] > Duration::from_millis(20))
                        .map(|w| format!("{:.3}s+{:.0}ms", w[0].as_secs_f64(), ms(w[1] - w[0])))
                        .collect();
                    println!("{} (injection from {:.3}s); set gaps > 20 ms: {gaps:?}", d.0, t_start.as_secs_f64());
                    return Err(d);
                }
            };
            let c = &s["counters"];
            let counted = c["assembly_events"].as_u64().unwrap_or(0) + c["foreign_frames"].as_u64().unwrap_or(0);
            ctx.metric("malformed_sent", sent);
            ctx.metric("malformed_counted", counted);
            ctx.metric("degraded_cycles", &c["degraded_cycles"]);
            let logged = log.events.iter().filter(|e| e.kind != "overrun" && e.level != rmp_log::EventLevel::Info).count();
            ctx.metric("malformed_events_logged", logged);
            assert!(sent > 3500, "only {sent} malformed frames sent");
            assert!(counted as f64 >= 0.95 * sent as f64, "counted {counted} of {sent} malformed frames: {c}");
            assert!(logged as f64 >= 0.95 * sent as f64, "{logged} events logged for {sent} malformed frames");
            assert!(
                stops.is_empty(),
                "safe stop while malformed frames arrived: {stops:?}\n{}",
                timeline(&trace, &log, t_start, t_start + Duration::from_millis(100))
            );
            assert_eq!(c["control_faults"].as_u64(), Some(0), "control faults");
            Ok(())
        });
    }
}

/// Frames per second a 500 kbit/s bus carries at most with 8-byte standard frames (111 bits +
/// 3 bits intermission each).
const BUS_CAPACITY_FRAMES_S: f64 = 500_000.0 / 114.0;
/// Clock-read noise of the receive-time mapping (kernel wall-clock stamp → run clock).
const RX_ORDER_NOISE_NS: u64 = 100_000;
/// Longest a frame's logged receive time may fall before the frame logged ahead of it.
const RX_ORDER_INVERSION_MAX_NS: u64 = 2_000_000;

/// Share of the flood's target rate the injector and the bus must reach for the case to count.
/// Measured in the emulated VM: 3,437–3,508 of 3,509 frames/s (98–100 %) in the last three full
/// CI runs; 37–46 % when the 2-core host ran at a load of 11–18 and the starved guest could not
/// write faster (each write then costs it ≈ 0.6 ms). A flood at 39 % of its rate is not the
/// flood the case is about, so it is not counted as one: the bound keeps a fifth of the rate
/// for emulation on a busy host. One clean run of 2,790 frames/s (79.5 %) was seen as the
/// case ran first after the VM's boot on a host at load ≈ 2: an injector that writes less than
/// this share is a disturbed attempt (measured again, at most three times, and any retry is
/// reported by CI's summary); frames written and not seen on the bus fail the case.
const FLOOD_RATE_MIN_SHARE: f64 = 0.8;

hil_test! {
    /// A third process floods the bus at 80 % of a 500 kbit/s CAN bus (≈3500 8-byte frames/s,
    /// ids above the RMP's priority) while the robot moves: the flood reaches the bus at ≥ 80 %
    /// of that rate, no cycle hits the read limit, no safe stop happens that the bus does not
    /// explain, every overrun is logged, and after SIGINT's ramp only zero commands cross the bus.
    fn bus_flood_80_percent(ctx) {
        with_retries(ctx, |_| {
            let mut rig = Rig::new(ctx);
            let mut sim = start_sim(&rig, &[]);
            let mut run = rig.run(&strs(&circle_args(None)));
            assert!(wait_for_motion(ctx.bus(), Duration::from_secs(30)), "never moved\n{}", run.output());
            std::thread::sleep(Duration::from_secs(1));
            let target = 0.8 * BUS_CAPACITY_FRAMES_S;
            let flood = Duration::from_secs(5);
            let t_flood = rig.now();
            let mut rng = 1u64;
            let sent = inject_for(ctx.bus(), target, flood, |_| {
                let r = xorshift(&mut rng);
                can::data_frame(0x100 + (r % 0x100) as u16, &r.to_le_bytes())
            });
            let t_flood_end = rig.now();
            std::thread::sleep(Duration::from_secs(1));
            run.signal(libc::SIGINT);
            run.expect_success(Duration::from_secs(20));
            sim.signal(libc::SIGINT);
            let _ = sim.wait_for(Duration::from_secs(5));
            let trace = rig.trace();
            let s = summary(&run);
            let log = log_of(&rig);
            moving_before(&trace, Some(&log), t_flood)?;
            let t = &s["timing"];
            let seconds = (t_flood_end - t_flood).as_secs_f64();
            let on_bus = trace
                .seen
                .iter()
                .filter(|f| f.t >= t_flood && f.data_id().is_some_and(|id| (0x100..0x200).contains(&id)))
                .count();
            let bus_rate = on_bus as f64 / seconds;
            ctx.metric("flood_target_frames_per_s", format!("{target:.0}"));
            ctx.metric("flood_frames_per_s", format!("{:.0}", sent as f64 / seconds));
            ctx.metric("flood_on_bus_frames_per_s", format!("{bus_rate:.0}"));
            ctx.metric("overruns", &t["overruns"]);
            ctx.metric("latency_p99_ms", format!("{:.3}", t["status_to_command"]["p99_s"].as_f64().unwrap_or(f64::NAN) * 1e3));
            ctx.metric("degraded_cycles", &s["counters"]["degraded_cycles"]);
            // An injector that could not write the flood (a starved guest) disturbed the
            // attempt: measured again. Frames written and not seen on the bus fail it.
            let written_rate = sent as f64 / seconds;
            if written_rate < FLOOD_RATE_MIN_SHARE * target {
                return Err(Disturbed(format!("the injector wrote only {written_rate:.0} frames/s of {target:.0}")));
            }
            assert!(
                bus_rate >= FLOOD_RATE_MIN_SHARE * target,
                "the flood reached the bus at {bus_rate:.0} frames/s ({sent} written in {seconds:.2} s), below {:.0} % of {target:.0}",
                FLOOD_RATE_MIN_SHARE * 100.0
            );
            let overruns = t["overruns"].as_u64().unwrap_or(u64::MAX);
            let overrun_events = events(&log, "overrun").len() as u64;
            assert_eq!(overrun_events, overruns, "every overrun is logged");
            let stops = events(&log, "safe-stop");
            ctx.metric("safe_stops", stops.len());
            let read_limit_hits = s["counters"]["read_limit_hits"].as_u64();
            ctx.metric("read_limit_hits", read_limit_hits.map_or("missing".into(), |n| n.to_string()));
            // The flood is 80 % of the bus, the RMP's frames the rest: a cycle reads ≈ 44 frames,
            // far below `max_frames_per_cycle` (256), so the reader keeps up and the robot keeps
            // going. A read limit that is hit, or a safe stop the bus does not explain (the
            // simulator silent while the VM was starved), fails the case.
            // A stall of the machine (an overrun) leaves a backlog the next cycle drains up to
            // the limit: at most two hits an overrun are the machine's; with the limit at 24 a
            // cycle's ≈ 44 frames hit it every cycle.
            let hits = read_limit_hits.unwrap_or(u64::MAX);
            assert!(hits <= overruns.saturating_mul(2), "{hits} cycles hit the read limit under the flood with {overruns} overruns\n{}", timeline(&trace, &log, t_flood, t_flood_end));
            let unexplained = unexplained_stops(&trace, &log, t_flood)?;
            assert!(unexplained.is_empty(), "the flood forced a safe stop: {unexplained:?}\n{}", timeline(&trace, &log, t_flood, t_flood_end));
            // SIGINT's ramp: after the first zero command since the flood began, every command
            // on the bus is zero.
            assert_latched_zero(&trace, t_flood, CONTROLLED_STOP_ZEROS, "flood");
            Ok(())
        });
    }
}

/// The most a stop-ramp step may take off the velocity and turn commands, in counts: the
/// supervisor's default deceleration × one period, plus two counts (quantisation of both ends).
fn ramp_step_counts(p: &rmp_can::Platform) -> (f64, f64) {
    use rmp_can::Quantity;
    let sup = rmp_runtime::supervisor::SupervisorConfig::default();
    let per = |q: Quantity| 1.0 / p.to_si(q, 1).abs();
    (
        sup.stop_decel_m_s2 * PERIOD_S * per(Quantity::VelocityCommand) + 2.0,
        sup.stop_turn_decel_rad_s2 * PERIOD_S * per(Quantity::TurnCommand) + 2.0,
    )
}

hil_test! {
    /// SIGINT: a controlled stop — the command ramps down at the deceleration limit (never
    /// faster, never up), zero commands for 0.5 s, exit 0, and
    /// a complete log.
    fn sigint_controlled_stop(ctx) {
        with_retries(ctx, |_| {
            let mut rig = Rig::new(ctx);
            let mut sim = start_sim(&rig, &[]);
            let mut run = rig.run(&strs(&circle_args(None)));
            assert!(wait_for_motion(ctx.bus(), Duration::from_secs(30)), "never moved\n{}", run.output());
            std::thread::sleep(Duration::from_secs(3));
            let t_sig = rig.now();
            run.signal(libc::SIGINT);
            run.expect_success(Duration::from_secs(20));
            sim.signal(libc::SIGINT);
            let _ = sim.wait_for(Duration::from_secs(5));
            let trace = rig.trace();
            let log = log_of(&rig);
            moving_before(&trace, Some(&log), t_sig)?;
            let stops = unexplained_stops(&trace, &log, Duration::ZERO)?;
            assert!(stops.is_empty(), "safe stop during the SIGINT run: {stops:?}");
            let logged_tx = log.can_tx.iter().filter(|f| f.id == 0x413).count();
            let on_bus = trace.with_id(0x413).len();
            assert_eq!(logged_tx, on_bus, "the log has every command the bus carried");
            // The ramp on the bus: from the last controller command (the k-th 0x413 in the log is
            // the k-th on the bus) to the first zero, each step towards zero by at most the
            // supervisor's deceleration × one period, plus two counts of quantisation.
            let first_ramp = log
                .command
                .iter()
                .find(|c| c.source == CommandSource::Ramp)
                .map(|c| c.cycle)
                .expect("no ramp command logged after SIGINT");
            let before_ramp = log.can_tx.iter().filter(|f| f.id == 0x413 && f.cycle < first_ramp).count();
            let all = trace.commands();
            let from = before_ramp.checked_sub(1).expect("no controller command before the ramp");
            let cmds = &all[from..];
            let first_zero = cmds.iter().position(|c| trace::is_zero(&c.v)).expect("never reached zero");
            let (dv_max, dw_max) = ramp_step_counts(trace.platform());
            let (mut dv_worst, mut dw_worst) = (0u16, 0u16);
            for w in cmds[..=first_zero].windows(2) {
                let (v0, v1) = (w[0].v.velocity_counts.unsigned_abs(), w[1].v.velocity_counts.unsigned_abs());
                let (t0, t1) = (w[0].v.turn_counts.unsigned_abs(), w[1].v.turn_counts.unsigned_abs());
                assert!(v1 <= v0 && t1 <= t0, "the stop ramp went up: {:?} then {:?}", w[0].v, w[1].v);
                dv_worst = dv_worst.max(v0 - v1);
                dw_worst = dw_worst.max(t0 - t1);
                assert!(
                    f64::from(v0 - v1) <= dv_max && f64::from(t0 - t1) <= dw_max,
                    "the stop ramp fell faster than the deceleration limit: {:?} then {:?} at {:.3} s (at most {dv_max:.1} velocity / {dw_max:.1} turn counts per cycle)",
                    w[0].v, w[1].v, w[1].t.as_secs_f64()
                );
            }
            ctx.metric("ramp_cycles", first_zero);
            ctx.metric("ramp_start_velocity_counts", cmds[0].v.velocity_counts);
            ctx.metric("ramp_worst_step_counts", format!("{dv_worst}/{dw_worst}"));
            ctx.metric("ramp_step_bound_counts", format!("{dv_max:.1}/{dw_max:.1}"));
            let zeros = &cmds[first_zero..];
            assert!(zeros.iter().all(|c| trace::is_zero(&c.v)), "non-zero after the ramp");
            let zero_tail = zeros.last().map_or(Duration::ZERO, |c| c.t) - zeros[0].t;
            ctx.metric("ramp_ms", format!("{:.0}", ms(zeros[0].t - t_sig)));
            ctx.metric("zero_commands", zeros.len());
            ctx.metric("zero_tail_ms", format!("{:.0}", ms(zero_tail)));
            // 0.5 s of zero commands: on the bus (two frames' jitter allowed) and in the
            // runtime's own nominal time (cycles skipped by overruns count as time).
            assert!(
                zero_tail.as_secs_f64() >= 0.5 - 2.0 * PERIOD_S,
                "zero commands for {:.0} ms after the ramp",
                ms(zero_tail)
            );
            let stopping = events(&log, "stopping").first().map_or(0, |e| e.cycle);
            let zero_log: Vec<_> = log
                .command
                .iter()
                .filter(|c| c.cycle >= stopping && c.source == CommandSource::Zero)
                .collect();
            // Up to the cycle that finished the run: a last hold cycle skipped by an overrun
            // still counts as time.
            let finished = events(&log, "finished").first().map_or(0, |e| e.cycle);
            let held = zero_log.last().map_or(0, |c| c.cycle + 1).max(finished)
                - zero_log.first().map_or(0, |c| c.cycle);
            ctx.metric("zero_hold_cycles", held);
            assert!(held as f64 * PERIOD_S >= 0.5 - 1e-9, "zero held for {held} cycles");
            assert!(log.finished, "log not finished: {:?}", log.stop_reason);
            assert_eq!(events(&log, "stopping").len(), 1);
            assert_eq!(events(&log, "finished").len(), 1);
            Ok(())
        });
    }
}

hil_test! {
    /// Timing over a 60 s run on the bus: every cycle accounted for, overruns counted and
    /// logged (none when the machine gives the VM its CPU, or under RMP_HIL_STRICT_TIMING=1),
    /// and bounded everywhere: status-to-command latency p99, the share of overrun cycles, the
    /// longest gap between two commands on the bus.
    fn timing_60s(ctx) {
        let mut rig = Rig::new(ctx);
        let mut sim = start_sim(&rig, &[]);
        let probe = starvation_probe(Duration::from_secs(64));
        let mut run = rig.run(&strs(&circle_args(Some(60.0))));
        run.expect_success(Duration::from_secs(120));
        sim.signal(libc::SIGINT);
        let _ = sim.wait_for(Duration::from_secs(5));
        let probe = probe.join().unwrap_or(ProbeReport { worst_ms: f64::NAN, realtime: false, stalls: Vec::new() });
        let starved_ms = probe.worst_ms;
        let s = summary(&run);
        let log = log_of(&rig);
        let t = &s["timing"];
        let lat = &t["status_to_command"];
        for (k, v) in [("p50", "median_s"), ("p99", "p99_s"), ("max", "max_s")] {
            ctx.metric(&format!("latency_{k}_us"), format!("{:.0}", lat[v].as_f64().unwrap_or(f64::NAN) * 1e6));
            ctx.metric(&format!("wake_jitter_{k}_us"), format!("{:.0}", t["wake_jitter"][v].as_f64().unwrap_or(f64::NAN) * 1e6));
        }
        // The phase lock's measure (issue 14): set's last frame arrived → command written.
        ctx.metric("status_age_p99_s", format!("{:.6}", t["status_age"]["p99_s"].as_f64().unwrap_or(f64::NAN)));
        let overruns = t["overruns"].as_u64().unwrap_or(u64::MAX);
        ctx.metric("overruns", overruns);
        ctx.metric("probe_worst_lateness_ms", format!("{starved_ms:.1}"));
        assert_eq!(events(&log, "overrun").len() as u64, overruns, "every overrun is logged");
        let cycles = t["cycles"].as_u64().unwrap_or(0) + t["skipped_cycles"].as_u64().unwrap_or(0);
        assert!(cycles as f64 >= 59.0 / PERIOD_S, "only {cycles} cycles in 60 s");
        assert!(log.finished);
        // The phase lock (on by default) holds on the CAN bus (issue 24 item 4): judged after
        // every number is reported.
        let lock = rmp_tests::phase::locked(&log);
        if let Ok(l) = &lock {
            ctx.metric("phase_locked_after_first_status_s", format!("{:.3}", l.locked_at_s - l.first_status_s));
            ctx.metric("phase_locked_share_pct", format!("{:.1}", l.locked_share * 100.0));
            ctx.metric("phase_status_age_median_us", format!("{:.0}", l.status_age_median_s * 1e6));
        }
        // Bounds that hold under emulation too (measured values: README, hil.rs constants).
        let p99_s = lat["p99_s"].as_f64().unwrap_or(f64::INFINITY);
        let share = overruns as f64 / cycles.max(1) as f64;
        // The monitor's start, before `trace()` stops the monitor (after it `t0()` would be
        // now, and every stall of the probe would map to zero length at the start).
        let t0 = rig.t0();
        let trace = rig.trace();
        let cmds = trace.commands();
        let gap = cmds.windows(2).map(|w| w[1].t - w[0].t).max().unwrap_or(Duration::MAX);
        ctx.metric("overrun_share_pct", format!("{:.2}", share * 100.0));
        ctx.metric("command_gap_max_ms", format!("{:.1}", ms(gap)));
        ctx.metric("bounds", format!("latency_p99<{:.0}us,overrun_share<{:.1}%,command_gap<{:.0}ms", TIMING_LATENCY_P99_MAX_S * 1e6, TIMING_OVERRUN_SHARE_MAX * 100.0, TIMING_COMMAND_GAP_MAX_S * 1e3));
        assert!(p99_s <= TIMING_LATENCY_P99_MAX_S, "status-to-command latency p99 {:.0} µs (bound {:.0} µs)", p99_s * 1e6, TIMING_LATENCY_P99_MAX_S * 1e6);
        assert!(share <= TIMING_OVERRUN_SHARE_MAX, "{overruns} overruns in {cycles} cycles ({:.2} %, bound {:.1} %)", share * 100.0, TIMING_OVERRUN_SHARE_MAX * 100.0);
        assert!(gap.as_secs_f64() <= TIMING_COMMAND_GAP_MAX_S, "{:.1} ms between two commands on the bus (bound {:.0} ms)", ms(gap), TIMING_COMMAND_GAP_MAX_S * 1e3);
        // Relative to the machine: every late command on the bus needs a stall the probe saw
        // (on the same time base: the monitor's); one without is the runtime's own lateness.
        let stalls: Vec<(Duration, Duration)> = probe
            .stalls
            .iter()
            .map(|(a, b)| (a.saturating_duration_since(t0), b.saturating_duration_since(t0)))
            .collect();
        let (late, unexplained_at) = late_command_indices(&trace, &stalls);
        // The runtime's own view of those cycles (reported: the lead for item 2's cause).
        match runtime_view_of_late_commands(&trace, &log, &unexplained_at) {
            Some(v) => ctx.metric("unexplained_runtime_view", v.iter().take(20).cloned().collect::<Vec<_>>().join(",")),
            None => ctx.metric("unexplained_runtime_view", "not_aligned:_bus_and_log_commands_differ"),
        }
        let unexplained: Vec<(f64, f64)> = unexplained_at.iter().map(|&(_, t, l)| (t, l)).collect();
        // The first cycles as the runtime saw them (start-up cost: the first read, records, code).
        ctx.metric(
            "first_cycles",
            log.timing
                .iter()
                .take(3)
                .map(|r| format!("k={}:wake={:.1}ms,compute={:.1}ms,latency={:.1}ms", r.cycle, r.wake_jitter_s * 1e3, r.compute_s * 1e3, r.latency_s * 1e3))
                .collect::<Vec<_>>()
                .join(","),
        );
        ctx.metric("probe_realtime", probe.realtime);
        ctx.metric("probe_stalls", stalls.len());
        ctx.metric("late_commands", late);
        ctx.metric("unexplained_late_commands", unexplained.len());
        ctx.metric("unexplained_worst_ms", format!("{:.1}", unexplained.iter().map(|u| u.1).fold(0.0, f64::max) * 1e3));
        if let Err(e) = &lock {
            ctx.metric("phase_lock", e.replace(' ', "_"));
        }
        // SAFETY: geteuid has no preconditions.
        let root = unsafe { libc::geteuid() } == 0;
        assert!(probe.realtime || !root, "the starvation probe could not run at SCHED_FIFO 99 as root: it cannot tell the machine's stalls from the runtime's");
        if !probe.realtime {
            // Not root (a developer's host vcan): neither the runtime nor the probe is real-time,
            // so the probe's stalls do not separate the two. Said, not passed silently.
            ctx.metric("timing_relative_note", "not_root:_the_probe-relative_lateness_check_was_not_made");
        }
        if let Err(e) = lock {
            panic!("phase lock on {}: {e}", ctx.bus());
        }
        let forced = std::env::var("RMP_HIL_STRICT_TIMING").is_ok_and(|v| v == "1");
        if rmp_tests::hil::instruction_counted_clock() {
            // The VM's clock counts instructions (TCG, as in CI): no load on the host reaches
            // the guest's time, so every late command and every overrun is the work of the
            // code in the guest. None is allowed (measured: 0 and 0, latency p99 19 µs; a 12 ms
            // busy-wait every 200th cycle makes 30 of each).
            ctx.metric("vm_clock", "instruction_counted");
            // And the run it timed drove throughout: a safe stop would time a robot at rest.
            let stops: Vec<String> = events(&log, "safe-stop").iter().map(|e| format!("cycle {} {}", e.cycle, e.detail)).collect();
            ctx.metric("safe_stops", stops.len());
            assert!(stops.is_empty(), "safe stops in the timed run: {stops:?}");
            ctx.metric("timing_relative_check", "enforced:instruction-counted_clock");
            ctx.metric("timing_strict", "true(instruction-counted_clock)");
            assert!(
                late == 0 && overruns == 0,
                "{late} late commands and {overruns} overruns in 60 s on the VM's instruction-counted clock (none allowed: no host load reaches it){}",
                if unexplained.is_empty() { String::new() } else { format!("; late at {}", late_list(&unexplained)) }
            );
            return;
        }
        // On the host's clock (KVM, or a kernel with vcan): judged against the probe above the
        // runtime, where it is real-time (root). Until session 11 every late command looked
        // unexplained: the stalls were mapped against `rig.t0()` taken after `trace()` had
        // stopped the monitor (so "now"), and every stall became zero length at zero.
        ctx.metric("vm_clock", "host");
        ctx.metric(
            "timing_relative_check",
            if probe.realtime { "enforced" } else { "not_made_not_root" },
        );
        if probe.realtime && unexplained.len() > TIMING_UNEXPLAINED_LATE_MAX {
            ctx.metric("unexplained_late_at", late_list(&unexplained));
            panic!(
                "{} late commands in 60 s that no stall of the machine explains (at most {TIMING_UNEXPLAINED_LATE_MAX}): the runtime's own lateness",
                unexplained.len()
            );
        }
        // Overruns: none at all when forced; otherwise each needs the probe's stalls to cover
        // its lateness (where the probe is real-time and the log aligns with the bus).
        let overrun_check = unexplained_overruns(&trace, &log, &stalls).filter(|_| probe.realtime && !forced);
        let strict = forced || (overrun_check.is_none() && starved_ms < 8.0);
        ctx.metric("timing_strict", format!("{strict}{}", if forced { "(forced)" } else { "" }));
        if let Some(unexplained) = &overrun_check {
            ctx.metric("overruns_check", "each_covered_by_stalls");
            ctx.metric("unexplained_overruns", unexplained.len());
            assert!(
                unexplained.is_empty(),
                "{} of {overruns} overruns without stalls of the machine to explain them (the runtime's own): {}",
                unexplained.len(),
                unexplained.join(",")
            );
        }
        if strict {
            assert_eq!(overruns, 0, "overruns in 60 s while the probe saw at most {starved_ms:.1} ms lateness (strict: {})", if forced { "RMP_HIL_STRICT_TIMING=1" } else { "no stall ≥ 8 ms" });
        }
    }
}

/// Bounds of `timing_60s` that hold on every machine CI runs on, the emulated VM included.
/// Status-to-command latency p99: one period. Measured in the VM under TCG in full CI runs:
/// 1.04 ms and 1.30 ms (the probe saw stalls of up to 17.7 ms); a p99 past one period means
/// more than 1 % of the status sets were answered after the next one was due. On a host
/// starved at a load of 11–18 the VM measured 14.5, 34.4 and 49.5 ms, with the probe seeing
/// the guest stopped for 1.0–2.3 s: there this bound, like the command-gap bound, fails.
const TIMING_LATENCY_P99_MAX_S: f64 = 0.010;
/// Late commands in 60 s that no stall of the machine explains (see [`late_command_indices`]).
const TIMING_UNEXPLAINED_LATE_MAX: usize = 15;
/// Share of the 6000 cycles that may overrun.
const TIMING_OVERRUN_SHARE_MAX: f64 = 0.25;
/// Longest silence between two 0x413 commands on the bus: the firmware's 0.4 s command
/// watchdog, past which the robot stops on its own.
const TIMING_COMMAND_GAP_MAX_S: f64 = 0.4;

/// What the starvation probe saw: its worst lateness, whether it ran above the runtime's
/// priority, and every stall (a wake-up ≥ [`STALL_MIN_MS`] late) as the interval it covered.
struct ProbeReport {
    worst_ms: f64,
    realtime: bool,
    stalls: Vec<(Instant, Instant)>,
}

/// A probe wake-up this late is a stall of its CPU, ms.
const STALL_MIN_MS: f64 = 1.0;

/// One probe thread per CPU, each pinned to its CPU, at SCHED_FIFO 99 (above the runtime's 80
/// and the simulator's: the runtime's own work can never delay it), sleeping to 1 ms absolute
/// deadlines for `length`. A stall of the CPU (the host not running this VM's virtual CPU, the
/// kernel not preempting) of S ms makes a probe at least S − 1 ms late; the runtime's own
/// lateness does not. Each stall is kept with its interval, so a late command on the bus can be
/// matched with the stall that explains it (see [`late_command_indices`]).
fn starvation_probe(length: Duration) -> std::thread::JoinHandle<ProbeReport> {
    std::thread::spawn(move || {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let probes: Vec<_> = (0..cpus)
            .map(|cpu| {
                std::thread::spawn(move || {
                    // SAFETY: a zeroed cpu_set_t is valid; CPU_SET writes inside it; the
                    // scheduler calls take valid pointers to locals.
                    let realtime = unsafe {
                        let mut set: libc::cpu_set_t = std::mem::zeroed();
                        libc::CPU_SET(cpu, &mut set);
                        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
                        let param = libc::sched_param { sched_priority: 99 };
                        libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0
                    };
                    let start = Instant::now();
                    let mut worst: f64 = 0.0;
                    let mut stalls = Vec::new();
                    let mut k = 1u32;
                    while start.elapsed() < length {
                        let due = start + Duration::from_millis(1) * k;
                        let now = Instant::now();
                        if due > now {
                            std::thread::sleep(due - now);
                        }
                        let woke = Instant::now();
                        let late = ms(woke.saturating_duration_since(due));
                        worst = worst.max(late);
                        if late >= STALL_MIN_MS {
                            stalls.push((due, woke));
                        }
                        k += 1;
                    }
                    ProbeReport {
                        worst_ms: worst,
                        realtime,
                        stalls,
                    }
                })
            })
            .collect();
        let mut all = ProbeReport {
            worst_ms: 0.0,
            realtime: true,
            stalls: Vec::new(),
        };
        for p in probes {
            match p.join() {
                Ok(r) => {
                    all.worst_ms = all.worst_ms.max(r.worst_ms);
                    all.realtime &= r.realtime;
                    all.stalls.extend(r.stalls);
                }
                Err(_) => all.worst_ms = f64::INFINITY,
            }
        }
        all
    })
}

/// A command on the bus more than this late (after the one before it, less one period) is a
/// late command, s: beyond the status wait (2 ms) and the phase lock's corrections.
const LATE_COMMAND_S: f64 = 0.005;
/// A late command is explained by a probe stall overlapping its gap that is at least this much
/// shorter than its lateness, s (the status wait, and the stall's own 1 ms resolution).
const STALL_TOLERANCE_S: f64 = 0.003;

/// Late commands on the bus (a gap to the previous command beyond one period +
/// [`LATE_COMMAND_S`]): how many, and those no probe stall explains (none overlapping the gap
/// as long as its lateness less [`STALL_TOLERANCE_S`]) with their index among the bus's
/// commands, time and lateness, s. The probe runs above the runtime's priority, so only the
/// machine's stalls show in it: a late command without one is the runtime's own.
fn late_command_indices(
    trace: &Trace,
    stalls: &[(Duration, Duration)],
) -> (usize, Vec<(usize, f64, f64)>) {
    let cmds = trace.commands();
    let mut late = 0;
    let mut unexplained = Vec::new();
    for (i, w) in cmds.windows(2).enumerate() {
        let lateness = (w[1].t - w[0].t).as_secs_f64() - PERIOD_S;
        if lateness <= LATE_COMMAND_S {
            continue;
        }
        late += 1;
        let stall = stalls
            .iter()
            .filter(|(from, to)| *to >= w[0].t && *from <= w[1].t)
            .map(|(from, to)| (*to - *from).as_secs_f64())
            .fold(0.0, f64::max);
        if stall < lateness - STALL_TOLERANCE_S {
            unexplained.push((i + 1, w[1].t.as_secs_f64(), lateness));
        }
    }
    (late, unexplained)
}

/// The cycle of every 0x413 the runtime logged, in order: the n-th is the n-th on the bus.
fn command_cycles(log: &LogData) -> Vec<u64> {
    log.can_tx
        .iter()
        .filter(|f| f.id == rmp_can::id::COMMAND)
        .map(|f| f.cycle)
        .collect()
}

/// Late commands as `<t>s+<lateness>ms`, the first 20.
fn late_list(late: &[(f64, f64)]) -> String {
    late.iter()
        .take(20)
        .map(|(t, l)| format!("{t:.3}s+{:.1}ms", l * 1e3))
        .collect::<Vec<_>>()
        .join(",")
}

/// An overrun is explained when the probe's stalls cover all of the overrun cycle's lateness
/// (its finish after its deadline) but this much, s: the cycle's own wake-up latency and
/// compute under emulation (p99 ≈ 2 ms) with a margin.
const OVERRUN_TOLERANCE_S: f64 = 0.003;

/// The overruns in the log that the probe's stalls do not explain, each as
/// `k=<cycle>+<lateness>ms(stalled=<covered>ms)`. Overrun cycle k ran from its deadline to its
/// finish, L later; its command went on the bus at its end (the bus's receive time t), so the
/// cycle covered [t − L, t]. The time any CPU's probe was stalled in that interval (each stall
/// widened by the probe's 1 ms resolution, overlaps merged) must reach L less
/// [`OVERRUN_TOLERANCE_S`]. The probe runs above the runtime, so a cycle that ran long on its
/// own work has no such stall. `None` when the bus and the log hold different numbers of
/// commands (no alignment, as in [`runtime_view_of_late_commands`]).
fn unexplained_overruns(
    trace: &Trace,
    log: &LogData,
    stalls: &[(Duration, Duration)],
) -> Option<Vec<String>> {
    let cmds = trace.commands();
    let sent = command_cycles(log);
    if sent.len() != cmds.len() || cmds.is_empty() {
        return None;
    }
    let resolution = Duration::from_millis(1);
    let mut widened: Vec<(Duration, Duration)> = stalls
        .iter()
        .map(|&(a, b)| (a.saturating_sub(resolution), b))
        .collect();
    widened.sort();
    let unexplained = events(log, "overrun")
        .into_iter()
        .filter_map(|e| {
            let lateness_s = e.values.get(1).copied().unwrap_or(f64::INFINITY);
            // Cycle k's command, or the first one after it when k sent none.
            let i = sent.partition_point(|&k| k < e.cycle).min(cmds.len() - 1);
            let end = cmds[i].t + resolution;
            let start = cmds[i]
                .t
                .saturating_sub(Duration::from_secs_f64(lateness_s.clamp(0.0, 1.0)) + resolution);
            let stalled = rmp_tests::hil::trace::covered(&widened, start, end).as_secs_f64();
            (stalled < lateness_s - OVERRUN_TOLERANCE_S).then(|| {
                format!(
                    "k={}+{:.1}ms(stalled={:.1}ms)",
                    e.cycle,
                    lateness_s * 1e3,
                    stalled * 1e3
                )
            })
        })
        .collect();
    Some(unexplained)
}

/// What the runtime's own log says of the cycles of the late commands no probe stall explains
/// (a report for the next investigation, never a verdict): the n-th 0x413 on the bus is the
/// n-th 0x413 the runtime logged, so each late command has its cycle k. Per command: the cycles
/// since the one before (2 or more: the runtime skipped cycles, an overrun), cycle k's wake-up
/// lateness and compute time, and cycle k−1's compute time, ms. `None` when the bus and the log
/// hold different numbers of commands (no alignment).
fn runtime_view_of_late_commands(
    trace: &Trace,
    log: &LogData,
    unexplained: &[(usize, f64, f64)],
) -> Option<Vec<String>> {
    let on_bus = trace.commands().len();
    let sent = command_cycles(log);
    if sent.len() != on_bus {
        return None;
    }
    let timing: std::collections::BTreeMap<u64, &rmp_log::TimingRecord> =
        log.timing.iter().map(|t| (t.cycle, t)).collect();
    let ms_of = |k: u64, f: fn(&rmp_log::TimingRecord) -> f64| {
        timing.get(&k).map_or(f64::NAN, |t| f(t) * 1e3)
    };
    Some(
        unexplained
            .iter()
            .filter(|(i, _, _)| *i >= 1 && *i < sent.len())
            .map(|&(i, t, late)| {
                let (k, before) = (sent[i], sent[i - 1]);
                format!(
                    "{t:.3}s+{:.1}ms:k={k},dk={},wake={:.1}ms,compute={:.1}ms,prev_compute={:.1}ms",
                    late * 1e3,
                    k.saturating_sub(before),
                    ms_of(k, |r| r.wake_jitter_s),
                    ms_of(k, |r| r.compute_s),
                    ms_of(k.saturating_sub(1), |r| r.compute_s),
                )
            })
            .collect(),
    )
}

hil_test! {
    /// Issue 23: `rmp run --wait-for-robot` started before the robot writes nothing on the bus
    /// while the robot is absent and arms when the simulator starts. A bus-off error frame stops
    /// it (zero commands), it waits, performs the handshake again and holds the robot still (the
    /// circle's plan at zero) until SIGUSR1 re-arms it; then it drives again. The simulator
    /// leaving (status lost) and returning at the same interface is the same: stop, silence
    /// while it is gone, handshake on its return, held still.
    fn waits_for_the_robot_and_rejoins(ctx) {
        let mut rig = Rig::new(ctx);
        let mut args = circle_args(None);
        args.push("--wait-for-robot".into());
        let mut run = rig.run(&strs(&args));
        std::thread::sleep(Duration::from_secs(2));
        let t_sim = rig.now();
        let mut sim = start_sim(&rig, &[]);
        assert!(wait_for_motion(ctx.bus(), Duration::from_secs(30)), "never moved after the robot appeared\n{}", run.output());
        std::thread::sleep(Duration::from_secs(2));
        let inj = can::open(ctx.bus(), false).expect("open injector");
        let t_err = rig.now();
        inj.write_frame(&can::error_frame(CAN_ERR_BUSOFF, &[0; 8])).expect("inject");
        std::thread::sleep(Duration::from_secs(3));
        let t_rearm = rig.now();
        run.signal(libc::SIGUSR1);
        assert!(wait_for_motion(ctx.bus(), Duration::from_secs(15)), "never moved after the re-arm\n{}", run.output());
        std::thread::sleep(Duration::from_secs(1));
        let t_gone = rig.now();
        sim.signal(libc::SIGINT);
        let _ = sim.wait_for(Duration::from_secs(5));
        std::thread::sleep(Duration::from_secs(2));
        let t_back = rig.now();
        let mut sim = start_sim(&rig, &[]);
        std::thread::sleep(Duration::from_secs(4));
        run.signal(libc::SIGINT);
        run.expect_success(Duration::from_secs(20));
        sim.signal(libc::SIGINT);
        let _ = sim.wait_for(Duration::from_secs(5));
        let trace = rig.trace();
        let log = log_of(&rig);
        let cmds = trace.commands();
        let diag = |from: Duration, to: Duration| timeline(&trace, &log, from, to);
        // Absent robot: no 0x413 at all (unacknowledged frames would only climb to bus-off).
        let early = cmds.iter().filter(|c| c.t < t_sim).count();
        assert_eq!(early, 0, "0x413 frames on the bus before the robot was there\n{}", diag(Duration::ZERO, t_sim));
        // After the bus-off: a handshake again (commands on the bus), all of them zero until the
        // operator's re-arm.
        let held: Vec<_> = cmds.iter().filter(|c| c.t > t_err + Duration::from_millis(30) && c.t < t_rearm).collect();
        assert!(held.len() > 100, "only {} commands between the bus-off and the re-arm: no handshake again\n{}", held.len(), diag(t_err, t_rearm));
        assert!(held.iter().all(|c| trace::is_zero(&c.v)), "a non-zero command after the bus-off before the re-arm\n{}", diag(t_err, t_rearm));
        // The simulator gone: silence once the stop is sent; back: handshake, held still.
        let gone_to_back: Vec<_> = cmds.iter().filter(|c| c.t > t_gone + Duration::from_millis(500) && c.t < t_back).collect();
        assert!(gone_to_back.is_empty(), "{} commands while the robot was gone\n{}", gone_to_back.len(), diag(t_gone, t_back));
        let after_back: Vec<_> = cmds.iter().filter(|c| c.t > t_back).collect();
        assert!(after_back.len() > 100, "only {} commands after the robot returned\n{}", after_back.len(), diag(t_back, rig.now()));
        assert!(after_back.iter().all(|c| trace::is_zero(&c.v)), "a non-zero command after the robot returned without a re-arm\n{}", diag(t_back, rig.now()));
        let rejoin_ms = ms(after_back[0].t - t_back);
        ctx.metric("first_command_after_return_ms", format!("{rejoin_ms:.0}"));
        let armed = events(&log, "armed");
        let waiting = events(&log, "waiting");
        ctx.metric("armed_events", armed.len());
        ctx.metric("waiting_events", waiting.len());
        // Armed at the start, after the bus-off, at the re-arm, after the return.
        assert!(armed.len() >= 4, "armed events {:?}", armed.iter().map(|e| (e.t_ns, &e.message)).collect::<Vec<_>>());
        assert!(waiting.len() >= 3, "waiting events {:?}", waiting.iter().map(|e| (e.t_ns, &e.message)).collect::<Vec<_>>());
    }
}
