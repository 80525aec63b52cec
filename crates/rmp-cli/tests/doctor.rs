//! `rmp doctor` on this machine's real state (no CAN interface here: the CAN check must fail with
//! its fix, not crash), its `--json` validated by Python's `jsonschema` (.venv) against the
//! schema rmp ships, and prepared failures reached through the command line (a missing USB
//! device, a broken config). The checks' own unit tests (src/cmd/doctor/checks.rs) cover an
//! interface down, a wrong bit rate, bus-off and a full disk.

use std::path::{Path, PathBuf};
use std::process::Command;

fn doctor(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rmp"))
        .arg("doctor")
        .args(args)
        .output()
        .expect("run rmp doctor");
    assert!(
        out.stderr.is_empty(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    (
        out.status.code().expect("exited, not killed"),
        String::from_utf8(out.stdout).expect("UTF-8"),
    )
}

fn python() -> PathBuf {
    std::env::var_os("RMP_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python3"))
}

/// Validates `json` against the shipped schema with the `jsonschema` package.
fn validate(json: &str) {
    let schema = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/doctor.schema.json");
    let script = "import json, sys, jsonschema\n\
        schema = json.load(open(sys.argv[1]))\n\
        jsonschema.Draft202012Validator.check_schema(schema)\n\
        jsonschema.Draft202012Validator(schema).validate(json.loads(sys.stdin.read()))\n\
        print('valid')";
    let mut child = Command::new(python())
        .args(["-c", script])
        .arg(&schema)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the venv's python (scripts/setup.sh makes it)");
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(json.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "schema validation failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn check<'a>(report: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    report["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap_or_else(|| panic!("no check {name} in {report}"))
}

#[test]
fn this_machine_without_can_fails_the_can_check_with_its_fix() {
    let has_can0 = Path::new("/sys/class/net/can0").exists();
    let (code, json) = doctor(&["--json", "--bus", "can0"]);
    validate(&json);
    let r: serde_json::Value = serde_json::from_str(&json).unwrap();
    let can = check(&r, "can.exists");
    eprintln!("{}", serde_json::to_string(&r["checks"]).unwrap());
    if !has_can0 {
        assert_eq!(can["level"], "FAIL", "{can}");
        assert!(
            can["fix"].as_str().unwrap().contains("ip link set can0"),
            "{can}"
        );
        assert_eq!(code, 1);
    }
    let fails = r["checks"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["level"] == "FAIL")
        .count();
    assert_eq!(r["fail"].as_u64().unwrap() as usize, fails);
    for name in [
        "rt.rtprio",
        "rt.memlock",
        "cpu.governor",
        "kernel.preempt_rt",
        "disk.free",
        "clock.ntp",
        "config",
    ] {
        check(&r, name);
    }
    // The text form: one verdict per line, then the counts.
    let (code_text, text) = doctor(&["--bus", "can0"]);
    assert_eq!(code_text, code);
    let lines: Vec<&str> = text.lines().collect();
    let (summary, verdicts) = lines.split_last().unwrap();
    assert!(summary.starts_with("rmp doctor: "), "{text}");
    for l in verdicts {
        assert!(
            l.starts_with("PASS ") || l.starts_with("WARN ") || l.starts_with("FAIL "),
            "{l}"
        );
        assert_eq!(l.starts_with("PASS "), !l.contains(" — fix: "), "{l}");
    }
}

#[test]
fn a_missing_usb_device_and_a_broken_config_fail() {
    let dir = std::env::temp_dir().join(format!("rmp-doctor-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[run]\nbogus = 1\n").unwrap();
    let (code, json) = doctor(&[
        "--json",
        "--bus",
        "usb:/dev/rmp-doctor-test-absent",
        "--config",
        bad.to_str().unwrap(),
    ]);
    validate(&json);
    let r: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(code, 1);
    assert_eq!(check(&r, "usb.exists")["level"], "FAIL");
    let cfg = check(&r, "config");
    assert_eq!(cfg["level"], "FAIL");
    assert!(cfg["detail"].as_str().unwrap().contains("bogus"), "{cfg}");
    // ROS 2 checks appear with a domain from the environment.
    let out = Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args(["doctor", "--json", "--bus", "sim"])
        .env("ROS_DOMAIN_ID", "300")
        .output()
        .unwrap();
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(check(&r, "ros2.domain")["level"], "FAIL");
    check(&r, "ros2.interfaces");
    let _ = std::fs::remove_dir_all(&dir);
}
