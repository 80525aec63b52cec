//! A driver that waits for its robot (issue 23 item 5), in virtual time against the in-process
//! simulator: a robot silent for the first 1.5 s (`drop-status@0+1.5`: waited for, nothing
//! written, then the handshake) and a CAN bus that goes bus-off for 0.3 s and recovers
//! (`bus-off@4+0.3`: the error frame's safe stop, waiting, the handshake again, the circle's plan
//! held at zero until the end). Deterministic: bit for bit the same every run, ~1 s.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn bin() -> PathBuf {
    std::env::var_os("RMP_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| env!("CARGO_BIN_EXE_rmp").into())
}

fn json_of(out: &[u8]) -> Value {
    let text = String::from_utf8_lossy(out);
    let start = text
        .find('{')
        .unwrap_or_else(|| panic!("no JSON in {text}"));
    serde_json::from_str(&text[start..]).unwrap_or_else(|e| panic!("bad JSON {e}: {text}"))
}

#[test]
fn a_silent_robot_is_waited_for_and_a_bus_off_is_a_rejoin_that_holds_the_plan() {
    let dir = std::env::temp_dir().join(format!("rmp-wait-for-robot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let log = dir.join("run.mcap");
    let out = Command::new(bin())
        .args([
            "run",
            "--wait-for-robot",
            "--controller",
            "oriolo-tracker",
            "--trajectory",
            "circle",
            "--duration",
            "8",
            "--fault",
            "drop-status@0+1.5",
            "--fault",
            "bus-off@4+0.3",
            "--log",
        ])
        .arg(&log)
        .arg("--json")
        .output()
        .expect("run rmp");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = json_of(&out.stdout);
    assert_eq!(s["stop_reason"], "duration end", "{s}");
    let armed_at = s["armed_at_s"].as_f64().unwrap_or(f64::NAN);
    let data = rmp_log::read_log(&log).expect("read log");
    let of = |kind: &str| {
        data.events
            .iter()
            .filter(|e| e.kind == kind)
            .collect::<Vec<_>>()
    };
    let brief: Vec<String> = data
        .events
        .iter()
        .map(|e| format!("{:.2} {} {}", e.t_ns as f64 * 1e-9, e.kind, e.detail))
        .collect();
    let waiting = of("waiting");
    let armed = of("armed");
    let stops = of("safe-stop");
    eprintln!("armed at {armed_at} s; events:\n{}", brief.join("\n"));
    // Silent at the start: waiting, nothing written until the first set (1.5 s).
    assert_eq!(waiting.first().map(|w| w.cycle), Some(0), "{brief:?}");
    let first_tx = data
        .can_tx
        .iter()
        .map(|f| f.t_ns)
        .min()
        .expect("frames written");
    assert!(
        first_tx as f64 * 1e-9 >= 1.5 - 1e-9,
        "a frame written at {:.3} s, while the robot was silent",
        first_tx as f64 * 1e-9
    );
    assert!(armed.len() >= 2, "{brief:?}");
    assert!(
        (1.5..1.8).contains(&(armed[0].t_ns as f64 * 1e-9)),
        "{brief:?}"
    );
    // The bus-off: an error-frame safe stop, waiting, armed again (no operator).
    assert_eq!(stops.len(), 1, "{brief:?}");
    assert!(stops[0].detail.contains("ErrorFrame"), "{brief:?}");
    let stop_s = stops[0].t_ns as f64 * 1e-9;
    assert!((4.0..4.05).contains(&stop_s), "stop at {stop_s}");
    let rejoin = armed.last().expect("armed again");
    let rejoin_s = rejoin.t_ns as f64 * 1e-9;
    assert!(
        waiting.iter().any(|w| w.cycle > stops[0].cycle),
        "{brief:?}"
    );
    assert!(
        rejoin_s > 4.3 && rejoin_s < 4.8,
        "re-armed at {rejoin_s} s\n{brief:?}"
    );
    eprintln!(
        "bus-off recovered (4.3 s) -> armed: {:.0} ms",
        (rejoin_s - 4.3) * 1e3
    );
    // Moving before, held at zero after the rejoin (the plan not resumed).
    let moving = |from: u64, to: u64| {
        data.command
            .iter()
            .filter(|c| c.cycle > from && c.cycle < to)
            .filter(|c| c.v_cmd_m_s != 0.0 || c.omega_cmd_rad_s != 0.0)
            .count()
    };
    assert!(moving(armed[0].cycle, stops[0].cycle) > 100);
    // The counters' jumps while not controlling (the robot's own counters back, the integrator
    // reset) are rebased, not estimator faults.
    assert!(of("fault").is_empty(), "{brief:?}");
    assert_eq!(moving(rejoin.cycle, u64::MAX), 0, "moved after the rejoin");
    let _ = std::fs::remove_dir_all(&dir);
}
