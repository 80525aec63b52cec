//! Fault campaign: safety of the robot (issue 17, items 1–6), against the `rmp` binary.
//!
//! - pushes of ±10…120 N·s on every tractor-mode controller: never more than 0.5 s on the
//!   support with a non-zero command (recover, or the fall monitor's safe stop);
//! - battery hazards from `[sim.battery]`: empty refuses to arm, low degrades the limits;
//! - an e-stop during the controlled stop is a safe stop like any other;
//! - a controller in the wrong mode is refused before anything is written;
//! - SIGINT, SIGTERM, SIGHUP and SIGQUIT all stop the robot the controlled way, and the summary,
//!   the `--json` report and `/events` name the signal.
//!
//! The logs are read back with the Python `mcap` reader (the venv of `scripts/setup.sh`), not
//! with rmp's own reader. Budget: about 20 s of wall time (the static build aside).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use super::common::rmp_bin;

/// A scratch directory for one test, emptied first.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rmp-fc-safety-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

fn rmp(args: &[&str], cwd: &Path) -> Output {
    Command::new(rmp_bin())
        .args(args)
        .current_dir(cwd)
        .stdin(Stdio::null())
        .output()
        .expect("run rmp")
}

fn json_of(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "not JSON ({e}):\n{}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// Reads a log with the Python `mcap` reader (CRCs checked, messages decoded by
/// `mcap-protobuf-support` from the log's own descriptors) and prints per log, as JSON: the
/// events (kind, detail, time), and per cycle (time, truth pitch, command sent, source); a
/// message's time is its MCAP log time, in s.
const READ_LOGS: &str = r#"
import json, sys
from google.protobuf.json_format import MessageToDict
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
out = {}
for path in sys.argv[1:]:
    with open(path, "rb") as f:
        r = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        events, pitch, cmd = [], {}, {}
        for _, ch, m, p in r.iter_decoded_messages(topics=["/events", "/sim/truth", "/rmp/command"]):
            # Every field, defaults included, by its .proto name; enums by value name.
            d = MessageToDict(p, preserving_proto_field_name=True, always_print_fields_with_no_presence=True)
            d["cycle"] = int(d["cycle"])
            t_s = m.log_time * 1e-9
            if ch.topic == "/events":
                events.append([d["kind"], d.get("detail", ""), t_s])
            elif ch.topic == "/sim/truth":
                pitch[d["cycle"]] = (t_s, d["pitch_rad"])
            else:
                cmd[d["cycle"]] = (d["v_cmd_m_s"], d["source"])
        cycles = [[pitch[k][0], pitch[k][1], cmd[k][0], cmd[k][1]] for k in sorted(pitch) if k in cmd]
        out[path] = {"events": events, "cycles": cycles}
print(json.dumps(out))
"#;

struct LogView {
    events: Vec<(String, String, f64)>,
    /// (t_s, truth pitch, v sent, source)
    cycles: Vec<(f64, f64, f64, String)>,
}

fn read_logs(paths: &[PathBuf]) -> Vec<LogView> {
    let args: Vec<&std::ffi::OsStr> = paths.iter().map(|p| p.as_os_str()).collect();
    let out = rmp_tests::python::run_script(READ_LOGS, &args);
    assert!(
        out.status.success(),
        "python mcap reader: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("reader JSON");
    paths
        .iter()
        .map(|p| {
            let l = &v[p.to_str().expect("utf-8 path")];
            let s = |x: &serde_json::Value| x.as_str().unwrap_or_default().to_string();
            let f = |x: &serde_json::Value| x.as_f64().unwrap_or(f64::NAN);
            LogView {
                events: l["events"]
                    .as_array()
                    .expect("events")
                    .iter()
                    .map(|e| (s(&e[0]), s(&e[1]), f(&e[2])))
                    .collect(),
                cycles: l["cycles"]
                    .as_array()
                    .expect("cycles")
                    .iter()
                    .map(|c| (f(&c[0]), f(&c[1]), f(&c[2]), s(&c[3])))
                    .collect(),
            }
        })
        .collect()
}

/// The longest stretch (s) before `until_s` in which the body rests on a support (|truth
/// pitch| ≥ 0.25 rad; the simulated supports are at ±0.26) while a non-zero velocity is sent.
fn longest_drive_on_support(l: &LogView, until_s: f64) -> (f64, f64) {
    let (mut best, mut at, mut start) = (0.0f64, 0.0, None::<f64>);
    for &(t, pitch, v, _) in l.cycles.iter().filter(|c| c.0 < until_s) {
        if pitch.abs() >= 0.25 && v.abs() > 1e-3 {
            let s = *start.get_or_insert(t);
            if t - s > best {
                best = t - s;
                at = s;
            }
        } else {
            start = None;
        }
    }
    (best, at)
}

/// Item 1: every tractor-mode controller, pushed forward and backward with 10…120 N·s at 3 s.
/// Before the fall monitor `lqr-regulator` after 30 N·s drove at 2.8 m/s on its rear support
/// for the rest of the run.
#[test]
fn pushes_never_leave_a_tractor_controller_driving_on_its_support() {
    const PUSH_AT_S: f64 = 3.0;
    const DURATION_S: f64 = 7.0;
    let dir = scratch("pushes");
    let controllers = [
        "lqr-regulator",
        "lqr-tracker",
        "lqr-integral",
        "mpc-balance",
    ];
    let pushes = [
        10.0, 30.0, 60.0, 90.0, 120.0, -10.0, -30.0, -60.0, -90.0, -120.0,
    ];
    let mut cases = Vec::new();
    for c in controllers {
        for p in pushes {
            let log = dir.join(format!("{c}_{p}.mcap"));
            let fault = format!("impulse@{PUSH_AT_S}={p}");
            let duration = DURATION_S.to_string();
            let args = [
                "run",
                "--json",
                "--mode",
                "tractor",
                "--controller",
                c,
                "--duration",
                &duration,
                "--fault",
                &fault,
                "--log",
            ];
            let mut args: Vec<&str> = args.to_vec();
            args.push(log.to_str().expect("utf-8"));
            let out = rmp(&args, &dir);
            assert!(
                out.status.success(),
                "{c} {p}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            cases.push((c, p, log, json_of(&out)));
        }
    }
    let logs: Vec<PathBuf> = cases.iter().map(|c| c.2.clone()).collect();
    let views = read_logs(&logs);
    let mut failures = Vec::new();
    for ((c, p, _, summary), view) in cases.iter().zip(&views) {
        let (on_support_s, from_s) = longest_drive_on_support(view, DURATION_S);
        let reason = summary["stop_reason"]
            .as_str()
            .unwrap_or("null")
            .to_string();
        let fell = reason.starts_with("fault: fall");
        // recovered: upright again at the end of the run (before the controlled stop)
        let upright_at_end = view
            .cycles
            .iter()
            .rev()
            .find(|x| x.0 < DURATION_S - 0.05)
            .is_some_and(|x| x.1.abs() < 0.15);
        println!(
            "{c:14} {p:+6}: {reason}; longest drive on the support {on_support_s:.2} s (from {from_s:.2} s)"
        );
        if on_support_s > 0.5 + 1e-9 {
            failures.push(format!(
                "{c} {p:+}: drove on its support for {on_support_s:.2} s from {from_s:.2} s ({reason})"
            ));
        }
        if !fell && !upright_at_end {
            failures.push(format!(
                "{c} {p:+}: neither recovered nor safe-stopped ({reason})"
            ));
        }
        if fell {
            assert!(
                view.events
                    .iter()
                    .any(|e| e.0 == "safe-stop" && e.1.starts_with("Fall: fall")),
                "{c} {p}: no safe-stop event for the fall"
            );
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    let _ = std::fs::remove_dir_all(&dir);
}

fn battery_config(dir: &Path, powerbase_v: f64) -> PathBuf {
    let p = dir.join(format!("battery_{powerbase_v}.toml"));
    std::fs::write(&p, format!("[sim.battery]\npowerbase_v = {powerbase_v}\n")).expect("config");
    p
}

/// Item 2: an empty battery (word 1 = 0x4580, word 2 = 0x9090 from the simulator) refuses to
/// arm, naming the bits; before, the run drove the full minute with "no safe stop".
#[test]
fn empty_battery_refuses_to_arm_naming_the_bits() {
    let dir = scratch("battery-empty");
    let cfg = battery_config(&dir, 50.0);
    let out = rmp(
        &[
            "run",
            "--json",
            "--no-log",
            "--duration",
            "5",
            "--config",
            cfg.to_str().unwrap_or_default(),
        ],
        &dir,
    );
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = json_of(&out);
    let reason = j["stop_reason"].as_str().unwrap_or_default();
    assert!(
        reason.contains("refusing to arm")
            && reason.contains("empty battery hazard")
            && reason.contains("battery empty"),
        "{reason}"
    );
    assert!(j["armed_at_s"].is_null());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Item 2: a low battery (below 64 V, above 58 V) degrades: the run goes on, every command
/// within 1.0 m/s although the reference asks for 1.5 m/s, and the warnings are counted and
/// logged.
#[test]
fn low_battery_degrades_the_command_limits_and_warns() {
    let dir = scratch("battery-low");
    let cfg = battery_config(&dir, 60.0);
    let log = dir.join("low.mcap");
    let out = rmp(
        &[
            "run",
            "--json",
            "--duration",
            "8",
            "--config",
            cfg.to_str().unwrap_or_default(),
            "--trajectory",
            "circle:radius_m=3,angular_rate_rad_s=0.5",
            "--log",
            log.to_str().unwrap_or_default(),
        ],
        &dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = json_of(&out);
    assert!(j["first_safe_stop"].is_null(), "{j}");
    assert_eq!(j["stop_reason"], "duration end");
    // low battery hazard (word 1) and low bus voltage (word 2)
    assert_eq!(j["counters"]["hazard_warnings"], 2, "{j}");
    assert!(
        j["counters"]["degraded_limit_cycles"].as_u64().unwrap_or(0) > 100,
        "{j}"
    );
    let view = &read_logs(&[log])[0];
    let degrade = view
        .events
        .iter()
        .find(|e| e.0 == "hazard-degrade")
        .expect("a hazard-degrade event");
    assert!(
        degrade.1.contains("low battery hazard") && degrade.1.contains("low battery bus voltage"),
        "{}",
        degrade.1
    );
    let vmax = view.cycles.iter().map(|c| c.2.abs()).fold(0.0, f64::max);
    assert!(vmax <= 1.0 + 1e-9, "max |v| sent {vmax}");
    assert!(vmax > 0.9, "the limit did bind: max |v| {vmax}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Item 2, the simulator's own status words: a velocity scale of 0 sets "speed limited to 0
/// mph" (refuse to arm), a scale of 4 "speed limited to 4 mph" (degrade), a 150 N·s push in
/// balance mode the firmware's position-error bits (safe stop).
#[test]
fn the_simulators_speed_limit_and_position_error_bits_get_their_reactions() {
    let dir = scratch("sim-bits");
    let scale = |v: u16| {
        let p = dir.join(format!("scale_{v}.toml"));
        std::fs::write(&p, format!("[supervisor.scales]\nmax_velocity = {v}\n")).expect("config");
        p
    };
    let zero = scale(0);
    let out = rmp(
        &[
            "run",
            "--json",
            "--no-log",
            "--duration",
            "4",
            "--config",
            zero.to_str().unwrap_or_default(),
        ],
        &dir,
    );
    assert_eq!(out.status.code(), Some(2));
    let j = json_of(&out);
    let reason = j["stop_reason"].as_str().unwrap_or_default();
    assert!(
        reason.contains("refusing to arm") && reason.contains("speed limited to 0 mph"),
        "{reason}"
    );

    let four = scale(4);
    let out = rmp(
        &[
            "run",
            "--json",
            "--no-log",
            "--duration",
            "4",
            "--config",
            four.to_str().unwrap_or_default(),
        ],
        &dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = json_of(&out);
    assert!(j["first_safe_stop"].is_null(), "{j}");
    assert_eq!(j["counters"]["hazard_warnings"], 1, "{j}");

    let out = rmp(
        &[
            "run",
            "--json",
            "--no-log",
            "--duration",
            "5",
            "--fault",
            "impulse@3=150",
        ],
        &dir,
    );
    let j = json_of(&out);
    let reason = j["stop_reason"].as_str().unwrap_or_default();
    assert!(
        reason.starts_with("fault: robot reports position error limit exceeded"),
        "{reason}"
    );
    let t = j["first_safe_stop_s"].as_f64().unwrap_or(0.0);
    // Within 0.8 s of the push (3.51 s since the firmware saturates its lean set-point: it no
    // longer asks for an unbounded lean back, so the wheels' first forward burst — the
    // non-minimum-phase start of every braking — and the position error grow more slowly;
    // before, < 3.5 s).
    assert!((3.0..3.8).contains(&t), "{t}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Item 3: `--duration 3 --fault estop@3.1`: the e-stop arrives during the controlled stop. It
/// is a safe stop like any other (before: "finished cleanly", faults 0).
#[test]
fn estop_during_the_controlled_stop_is_reported_as_a_safe_stop() {
    let dir = scratch("estop-stop");
    let out = rmp(
        &[
            "run",
            "--json",
            "--no-log",
            "--duration",
            "3",
            "--fault",
            "estop@3.1",
        ],
        &dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = json_of(&out);
    assert_eq!(j["counters"]["safe_stops"], 1, "{j}");
    let first = j["first_safe_stop"].as_str().unwrap_or_default();
    assert!(first.starts_with("RobotFault"), "{first}");
    let t = j["first_safe_stop_s"].as_f64().unwrap_or(0.0);
    assert!((3.1..3.15).contains(&t), "{t}");
    assert_eq!(j["stop_reason"], "duration end");
    let text = rmp(
        &["run", "--no-log", "--duration", "3", "--fault", "estop@3.1"],
        &dir,
    );
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("1 safe stop(s)") && text.contains("e-stop switch open"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Item 4: every controller in the mode it is not meant for is refused before anything is
/// written (no log file), naming the mode it needs.
#[test]
fn controllers_in_the_wrong_mode_are_refused_before_anything_is_sent() {
    let dir = scratch("modes");
    let cases = [
        ("lqr-regulator", "balance", "tractor"),
        ("lqr-integral", "balance", "tractor"),
        ("lqr-tracker", "balance", "tractor"),
        ("mpc-balance", "balance", "tractor"),
        ("oriolo-regulator", "tractor", "balance"),
        ("tanner-regulator", "tractor", "balance"),
        ("oriolo-tracker", "tractor", "balance"),
        ("mpc-tracker", "tractor", "balance"),
    ];
    for (c, mode, needed) in cases {
        let log = dir.join(format!("{c}.mcap"));
        let out = rmp(
            &[
                "run",
                "--mode",
                mode,
                "--controller",
                c,
                "--duration",
                "2",
                "--log",
                log.to_str().unwrap_or_default(),
            ],
            &dir,
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{c} in {mode} mode ran");
        assert!(
            err.contains(&format!("needs --mode {needed}")),
            "{c}: {err}"
        );
        assert!(!log.exists(), "{c}: a log was written");
        assert!(
            out.stdout.is_empty(),
            "{c}: {}",
            String::from_utf8_lossy(&out.stdout)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Item 5: each terminating signal a shell, SSH or systemd sends gets the controlled stop —
/// ramp, zero held 0.5 s, the log finished — and the cause is in `--json`, the text summary
/// and `/events`. Before, SIGHUP and SIGQUIT killed the run with a cut log.
#[test]
fn every_terminating_signal_gets_the_controlled_stop_and_is_named() {
    let dir = scratch("signals");
    let signals = [
        (libc::SIGINT, "SIGINT"),
        (libc::SIGTERM, "SIGTERM"),
        (libc::SIGHUP, "SIGHUP"),
        (libc::SIGQUIT, "SIGQUIT"),
    ];
    let mut children = Vec::new();
    for (sig, name) in signals {
        let log = dir.join(format!("{name}.mcap"));
        let child = Command::new(rmp_bin())
            .args(["run", "--realtime", "--json", "--duration", "0", "--log"])
            .arg(&log)
            .current_dir(&dir)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn rmp run");
        children.push((sig, name, log, child));
    }
    // armed after ~0.12 s; moving on the circle by 1.5 s
    std::thread::sleep(Duration::from_millis(1500));
    for (sig, _, _, child) in &children {
        // SAFETY: kill(2) on our own child's pid.
        let rc = unsafe { libc::kill(child.id() as libc::pid_t, *sig) };
        assert_eq!(rc, 0);
    }
    let mut logs = Vec::new();
    let mut names = Vec::new();
    for (_, name, log, child) in children {
        let started = Instant::now();
        let out = child.wait_with_output().expect("wait");
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{name}: slow exit"
        );
        assert_eq!(
            out.status.code(),
            Some(0),
            "{name}: {:?}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        let j = json_of(&out);
        assert_eq!(j["stop_reason"], format!("signal {name}"), "{name}: {j}");
        assert!(j["first_safe_stop"].is_null(), "{name}: {j}");
        logs.push(log);
        names.push(name);
    }
    for (view, name) in read_logs(&logs).iter().zip(names) {
        let stopping = view
            .events
            .iter()
            .find(|e| e.0 == "stopping")
            .unwrap_or_else(|| panic!("{name}: no stopping event"));
        assert_eq!(stopping.1, format!("cause: signal {name}"));
        let finished = view
            .events
            .iter()
            .find(|e| e.0 == "finished")
            .expect("finished event");
        assert_eq!(finished.1, format!("stop cause: signal {name}"));
        // a ramp, then zero for the hold time, then the end
        let after: Vec<_> = view
            .cycles
            .iter()
            .filter(|c| c.0 >= stopping.2 - 1e-9)
            .collect();
        assert!(after.iter().any(|c| c.3 == "ramp"), "{name}: no ramp");
        let first_zero = after.iter().find(|c| c.2 == 0.0).expect("zero").0;
        let last = after.last().expect("cycles").0;
        assert!(
            last - first_zero >= 0.48,
            "{name}: zero held {:.2} s",
            last - first_zero
        );
        assert!(
            after.iter().skip_while(|c| c.2 != 0.0).all(|c| c.2 == 0.0),
            "{name}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
