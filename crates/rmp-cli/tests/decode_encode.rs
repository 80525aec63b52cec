//! `rmp decode` and `rmp encode`, run as the real binary.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

fn rmp(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run rmp");
    let written = child
        .stdin
        .take()
        .expect("stdin")
        .write_all(stdin.as_bytes());
    // rmp may exit before reading its input (a bad --platform): a closed pipe is fine.
    if let Err(e) = written {
        assert_eq!(e.kind(), std::io::ErrorKind::BrokenPipe, "write stdin: {e}");
    }
    child.wait_with_output().expect("wait for rmp")
}

fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).expect("utf-8 stdout")
}

fn stderr(o: &Output) -> String {
    String::from_utf8(o.stderr.clone()).expect("utf-8 stderr")
}

fn json_lines(o: &Output) -> Vec<serde_json::Value> {
    stdout(o)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect()
}

/// The keys of a JSON object in the order they appear in the text.
struct OrderedKeys(Vec<String>);

impl<'de> serde::Deserialize<'de> for OrderedKeys {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = OrderedKeys;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut m: A,
            ) -> Result<OrderedKeys, A::Error> {
                let mut keys = Vec::new();
                while let Some((k, _)) = m.next_entry::<String, serde::de::IgnoredAny>()? {
                    keys.push(k);
                }
                Ok(OrderedKeys(keys))
            }
        }
        d.deserialize_map(V)
    }
}

/// Key order of every output line.
fn line_keys(o: &Output) -> Vec<Vec<String>> {
    stdout(o)
        .lines()
        .map(|l| serde_json::from_str::<OrderedKeys>(l).expect("object").0)
        .collect()
}

fn sample_log() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/rmp100-status.candump")
}

fn temp_file(name: &str, text: &str) -> PathBuf {
    let path = std::env::temp_dir().join(format!("rmp-cli-test-{}-{name}", std::process::id()));
    std::fs::write(&path, text).expect("write temp file");
    path
}

#[test]
fn decodes_both_candump_formats_to_the_same_values() {
    let log = "(1700000000.123456) can0 401#FFF7004E80007FFF\n  can0  401   [8]  FF F7 00 4E 80 00 7F FF\n";
    let out = rmp(&["decode"], log);
    assert!(out.status.success(), "{}", stderr(&out));
    let v = json_lines(&out);
    assert_eq!(v.len(), 2);
    assert_eq!(v[0]["t"], 1_700_000_000.123_456);
    assert!(v[1]["t"].is_null());
    assert_eq!(v[0]["iface"], "can0");
    assert_eq!(v[0]["id"], 0x401);
    assert_eq!(v[0]["name"], "pitch_roll");
    for k in [
        "pitch_rad",
        "pitch_rate_rad_s",
        "roll_rad",
        "roll_rate_rad_s",
    ] {
        assert_eq!(v[0][k], v[1][k], "{k}");
    }
    let pitch = v[0]["pitch_rad"].as_f64().unwrap();
    assert!((pitch - (-9.0 / 7.8_f64).to_radians()).abs() < 1e-12);
    assert_eq!(
        line_keys(&out)[0],
        [
            "t",
            "iface",
            "id",
            "name",
            "pitch_rad",
            "pitch_rate_rad_s",
            "roll_rad",
            "roll_rate_rad_s"
        ]
    );
}

#[test]
fn every_frame_has_exactly_the_documented_keys() {
    let log = "\
can0 400#0001000200030004
can0 401#0000000000000000
can0 402#0191FE6F004E0064
can0 403#FE06FFFF00000100
can0 404#9CF500000000FFFF
can0 405#05B7FA4900000000
can0 406#00020001019001E0
can0 407#00C9005300000000
can0 680#0000018000020000
can0 688#0000000001500000
can0 412#
can0 413#00C900530032000F
";
    let out = rmp(&["decode", "--strict"], log);
    assert!(out.status.success(), "{}", stderr(&out));
    let v = json_lines(&out);
    let head = ["t", "iface", "id", "name"];
    let expect: [(&str, &[&str]); 12] = [
        ("set_start", &["raw"]),
        (
            "pitch_roll",
            &[
                "pitch_rad",
                "pitch_rate_rad_s",
                "roll_rad",
                "roll_rate_rad_s",
            ],
        ),
        (
            "wheel_velocity_yaw_rate",
            &[
                "left_wheel_velocity_m_s",
                "right_wheel_velocity_m_s",
                "yaw_rate_rad_s",
                "servo_frames",
            ],
        ),
        (
            "wheel_displacement",
            &[
                "left_wheel_displacement_m",
                "right_wheel_displacement_m",
                "left_wheel_counts",
                "right_wheel_counts",
            ],
        ),
        (
            "fore_aft_yaw_displacement",
            &[
                "fore_aft_displacement_m",
                "yaw_displacement_rad",
                "fore_aft_counts",
                "yaw_counts",
            ],
        ),
        (
            "motor_torque",
            &["left_motor_torque_nm", "right_motor_torque_nm", "unused"],
        ),
        (
            "mode_battery",
            &[
                "operational_mode",
                "gain_schedule",
                "ui_battery_v",
                "powerbase_battery_v",
            ],
        ),
        (
            "command_echo",
            &["velocity_command_m_s", "turn_command_rad_s", "unused"],
        ),
        (
            "cu_status",
            &[
                "controller_mode",
                "status_word1",
                "status_word2",
                "raw3",
                "flags",
            ],
        ),
        (
            "ui_heartbeat",
            &["raw", "ui_battery_bits", "ui_status_bits"],
        ),
        ("shutdown", &[]),
        ("command", &["velocity_m_s", "turn_rad_s", "config"]),
    ];
    assert_eq!(v.len(), expect.len());
    for ((obj, keys), (name, extra)) in v.iter().zip(line_keys(&out)).zip(expect) {
        assert_eq!(obj["name"], name);
        let mut want: Vec<&str> = head.to_vec();
        want.extend_from_slice(extra);
        assert_eq!(keys, want, "{name}");
    }
    // Values, in SI, with the RMP-100 table.
    assert_eq!(v[0]["raw"], serde_json::json!([1, 2, 3, 4]));
    assert_eq!(v[2]["left_wheel_velocity_m_s"], 1.0);
    assert_eq!(v[2]["right_wheel_velocity_m_s"], -1.0);
    assert_eq!(v[2]["servo_frames"], 100);
    let yaw_rate = v[2]["yaw_rate_rad_s"].as_f64().unwrap();
    assert!(
        (yaw_rate + 10.0_f64.to_radians()).abs() < 1e-12,
        "clockwise wire → negative"
    );
    assert_eq!(v[3]["left_wheel_counts"], -506);
    assert_eq!(v[3]["right_wheel_counts"], 0x0100_0000);
    assert_eq!(v[4]["fore_aft_counts"], 40181);
    assert_eq!(v[4]["fore_aft_displacement_m"], 1.0);
    assert_eq!(v[4]["yaw_counts"], -65536);
    assert_eq!(v[5]["left_motor_torque_nm"], 1.0);
    assert_eq!(v[6]["operational_mode"], "balance");
    assert_eq!(v[6]["gain_schedule"], "tall");
    assert_eq!(v[6]["powerbase_battery_v"], 120.0);
    assert!((v[6]["ui_battery_v"].as_f64().unwrap() - 6.4).abs() < 1e-12);
    assert_eq!(
        v[8]["flags"],
        serde_json::json!(["motors_enabled", "balance_mode", "estop_open_a"])
    );
    assert_eq!(
        v[11]["config"],
        serde_json::json!({"command": "reset_integrators", "id": 50, "value": 15})
    );
    let turn = v[11]["turn_rad_s"].as_f64().unwrap();
    assert!((turn + 83.0 / 413.6755).abs() < 1e-12);
}

#[test]
fn unknown_modes_are_named_unknown() {
    let out = rmp(
        &["decode"],
        "can0 406#0009000701900120\ncan0 406#0000000001900120\n",
    );
    let v = json_lines(&out);
    assert_eq!(v[0]["operational_mode"], "unknown");
    assert_eq!(v[0]["gain_schedule"], "unknown");
    assert_eq!(v[1]["operational_mode"], "disabled");
}

#[test]
fn bad_frames_print_an_error_object_and_decoding_goes_on() {
    let log = "can0 401#0011\ncan0 123#00\ncan0 413#000000000063000\ncan0 413#0000000000630000\ncan0 401#0000000000000000\n";
    let out = rmp(&["decode"], log);
    // every line was read, but three failed: the run says so and exits 1
    assert_eq!(out.status.code(), Some(1));
    let v = json_lines(&out);
    assert_eq!(v.len(), 4, "the malformed line 3 prints nothing on stdout");
    assert_eq!(line_keys(&out)[0], ["id", "error"]);
    assert_eq!(v[0]["id"], 0x401);
    assert!(v[0]["error"].as_str().unwrap().contains("line 1"));
    assert!(v[0]["error"].as_str().unwrap().contains("DLC 2"));
    assert_eq!(v[1]["id"], 0x123);
    // an unknown configuration command keeps the frame's motion fields
    assert_eq!(v[2]["name"], "command");
    assert_eq!(v[2]["velocity_m_s"], 0.0);
    assert_eq!(v[2]["config"]["command"], "unknown");
    assert_eq!(v[2]["config"]["id"], 99);
    assert!(
        v[2]["config"]["error"]
            .as_str()
            .unwrap()
            .contains("configuration command id 99")
    );
    assert_eq!(v[3]["name"], "pitch_roll");
    let err = stderr(&out);
    assert!(err.contains("<stdin>:3:"), "{err}");
    assert!(
        err.contains("<stdin>: 3 of 5 lines did not decode"),
        "{err}"
    );
}

#[test]
fn strict_stops_at_the_first_error_with_its_line_number() {
    let log = "can0 401#0000000000000000\n\ncan0 999\ncan0 401#0000000000000000\n";
    let out = rmp(&["decode", "--strict"], log);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(json_lines(&out).len(), 1);
    assert!(stderr(&out).contains("<stdin>:3:"), "{}", stderr(&out));
    let out = rmp(
        &["decode", "--strict"],
        "can0 401#0000000000000000\ncan0 7FF#00\n",
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains(":2:"));
    assert!(stderr(&out).contains("0x7ff"));
    // Without --strict the whole input is read, and the bad line still makes the exit 1.
    let out = rmp(&["decode"], log);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(json_lines(&out).len(), 2);
    assert!(stderr(&out).contains("1 of 4 lines"), "{}", stderr(&out));
}

#[test]
fn platform_selects_the_scale_table() {
    let log = "can0 402#014C014C00000000\n";
    let v = json_lines(&rmp(&["decode", "--platform", "rmp200"], log));
    assert_eq!(v[0]["left_wheel_velocity_m_s"], 1.0);
    let toml = temp_file(
        "p.toml",
        "base = \"rmp100\"\nwheel_velocity_counts_per_m_s = 166.0\n",
    );
    let v = json_lines(&rmp(&["decode", "--platform", toml.to_str().unwrap()], log));
    assert_eq!(v[0]["left_wheel_velocity_m_s"], 2.0);
    let bad = temp_file(
        "bad.toml",
        "base = \"rmp100\"\nwheel_velocity_counts_per_m_s = -1.0\n",
    );
    let out = rmp(&["decode", "--platform", bad.to_str().unwrap()], log);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("wheel_velocity_counts_per_m_s"),
        "{}",
        stderr(&out)
    );
    let typo = temp_file("typo.toml", "wheel_velocity = 1.0\n");
    let out = rmp(&["decode", "--platform", typo.to_str().unwrap()], log);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("wheel_velocity"), "{}", stderr(&out));
    let out = rmp(&["decode", "--platform", "/nonexistent/rmp.toml"], log);
    assert!(stderr(&out).contains("/nonexistent/rmp.toml"));
    // a mistyped profile name lists the profiles, not "No such file"
    for cmd in [
        &["decode", "--platform", "bogus"][..],
        &["encode", "command", "--platform", "bogus"],
    ] {
        let out = rmp(cmd, log);
        assert_eq!(out.status.code(), Some(1));
        let err = stderr(&out);
        assert!(err.contains("--platform bogus: unknown platform"), "{err}");
        assert!(err.contains("rmp100") && err.contains("rmp200"), "{err}");
        assert!(!err.contains("No such file"), "{err}");
    }
}

#[test]
fn the_sample_log_decodes_strictly_into_complete_sets() {
    let path = sample_log();
    let out = rmp(&["decode", "--strict", path.to_str().unwrap()], "");
    assert!(out.status.success(), "{}", stderr(&out));
    let v = json_lines(&out);
    assert!(v.len() >= 200, "a few hundred ms at 100 Hz");
    let names: Vec<&str> = v.iter().map(|o| o["name"].as_str().unwrap()).collect();
    // Each cycle: the host's command, then the status set in order, then the CU status.
    let cycle = [
        "command",
        "set_start",
        "pitch_roll",
        "wheel_velocity_yaw_rate",
        "wheel_displacement",
        "fore_aft_yaw_displacement",
        "motor_torque",
        "mode_battery",
        "command_echo",
        "cu_status",
    ];
    for (i, chunk) in names.chunks(cycle.len()).enumerate() {
        assert_eq!(chunk, cycle, "cycle {i}");
    }
    // Timestamps increase; the robot is balancing and nearly upright.
    let times: Vec<f64> = v.iter().map(|o| o["t"].as_f64().unwrap()).collect();
    assert!(times.windows(2).all(|w| w[1] > w[0]));
    for o in v.iter().filter(|o| o["name"] == "pitch_roll") {
        assert!(o["pitch_rad"].as_f64().unwrap().abs() < 1.0_f64.to_radians());
    }
    for o in v.iter().filter(|o| o["name"] == "mode_battery") {
        assert_eq!(o["operational_mode"], "balance");
    }
}

#[test]
fn reads_a_file_argument_and_reports_a_missing_one() {
    let path = temp_file("log.candump", "can0 412#\n");
    let v = json_lines(&rmp(&["decode", path.to_str().unwrap()], ""));
    assert_eq!(v[0]["name"], "shutdown");
    let out = rmp(&["decode", "/nonexistent/log.candump"], "");
    assert!(!out.status.success());
    assert!(stderr(&out).contains("/nonexistent/log.candump"));
}

#[test]
fn encode_command_prints_cansend_syntax() {
    let out = rmp(
        &[
            "encode",
            "command",
            "--velocity",
            "0.5",
            "--turn",
            "-0.2",
            "--config",
            "reset-integrators=all",
        ],
        "",
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(stdout(&out), "413#00C900530032000F\n");
    assert_eq!(
        stdout(&rmp(&["encode", "command"], "")),
        "413#0000000000000000\n"
    );
    assert_eq!(
        stdout(&rmp(
            &["encode", "command", "--config", "current-limit-scale=256"],
            ""
        )),
        "413#00000000000E0100\n"
    );
    assert_eq!(
        stdout(&rmp(
            &["encode", "command", "--config", "operational-mode=balance"],
            ""
        )),
        "413#0000000000100002\n"
    );
    assert_eq!(
        stdout(&rmp(
            &[
                "encode",
                "command",
                "--velocity",
                "1",
                "--platform",
                "rmp200"
            ],
            ""
        )),
        "413#014C000000000000\n"
    );
}

#[test]
fn encode_reports_saturation_and_non_finite_input() {
    let out = rmp(
        &["encode", "command", "--velocity", "9", "--turn", "NaN"],
        "",
    );
    assert!(out.status.success());
    assert_eq!(stdout(&out), "413#0498000000000000\n");
    let err = stderr(&out);
    assert!(
        err.contains("--velocity") && err.contains("saturated"),
        "{err}"
    );
    assert!(err.contains("--turn") && err.contains("sent as 0"), "{err}");
}

#[test]
fn encode_rejects_bad_configuration_commands() {
    let out = rmp(
        &["encode", "command", "--config", "max-velocity-scale=17"],
        "",
    );
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("max-velocity-scale=17"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn encode_shutdown() {
    let out = rmp(&["encode", "shutdown"], "");
    assert!(out.status.success());
    assert_eq!(stdout(&out), "412#0000000000000000\n");
}

#[test]
fn decode_reads_back_what_encode_wrote() {
    let frame = stdout(&rmp(
        &[
            "encode",
            "command",
            "--velocity",
            "-1.25",
            "--turn",
            "0.75",
            "--config",
            "gain-schedule=heavy",
        ],
        "",
    ));
    let v = json_lines(&rmp(&["decode", "--strict"], &format!("can0 {frame}")));
    let vel = v[0]["velocity_m_s"].as_f64().unwrap();
    let turn = v[0]["turn_rad_s"].as_f64().unwrap();
    assert!((vel + 1.25).abs() <= 0.5 / 401.0);
    assert!((turn - 0.75).abs() <= 0.5 / 413.6755);
    assert_eq!(
        v[0]["config"],
        serde_json::json!({"command": "gain_schedule", "id": 13, "value": 2})
    );
}

#[test]
fn every_0x413_gives_its_motion_fields_and_its_raw_configuration_command() {
    // unknown id 7, value 0x1234; id 0 with a value beside it; a value out of range for id 10
    let log = "can0 413#00C9FFAD00071234\ncan0 413#00C9FFAD0000BEEF\ncan0 413#00C9FFAD000A0011\n";
    let out = rmp(&["decode"], log);
    assert!(out.status.success(), "{}", stderr(&out));
    let v = json_lines(&out);
    assert_eq!(v.len(), 3);
    for o in &v {
        assert_eq!(o["name"], "command");
        assert!((o["velocity_m_s"].as_f64().unwrap() - 201.0 / 401.0).abs() < 1e-12);
        assert!((o["turn_rad_s"].as_f64().unwrap() - 83.0 / 413.6755).abs() < 1e-12);
    }
    assert_eq!(v[0]["config"]["command"], "unknown");
    assert_eq!(v[0]["config"]["id"], 7);
    assert_eq!(v[0]["config"]["value"], 0x1234);
    assert!(v[0]["config"]["error"].is_string());
    assert_eq!(
        v[1]["config"],
        serde_json::json!({"command": "none", "id": 0, "value": 0xBEEF})
    );
    assert_eq!(v[2]["config"]["command"], "max_velocity_scale");
    assert_eq!(v[2]["config"]["value"], 17);
    assert!(v[2]["config"]["error"].as_str().unwrap().contains("17"));
}

#[test]
fn invalid_utf8_and_overlong_lines_are_skipped_and_counted() {
    let good = "can0 401#0000000000000000\n";
    let mut input = Vec::new();
    input.extend_from_slice(good.as_bytes());
    input.extend_from_slice(b"can0 401#\xff\xfe00\n");
    input.extend_from_slice(good.as_bytes());
    input.extend(std::iter::repeat_n(b'A', 1 << 20));
    input.push(b'\n');
    input.extend_from_slice(good.as_bytes());
    let mut child = Command::new(env!("CARGO_BIN_EXE_rmp"))
        .arg("decode")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run rmp");
    let mut stdin = child.stdin.take().expect("stdin");
    let writer = std::thread::spawn(move || stdin.write_all(&input));
    let out = child.wait_with_output().expect("wait");
    writer.join().expect("writer").expect("write stdin");
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(json_lines(&out).len(), 3, "every good line after a bad one");
    let err = stderr(&out);
    assert!(err.contains("<stdin>:2: not UTF-8"), "{err}");
    assert!(err.contains("<stdin>:4: line of 1048576 bytes"), "{err}");
    assert!(err.contains("2 of 5 lines did not decode"), "{err}");
}
