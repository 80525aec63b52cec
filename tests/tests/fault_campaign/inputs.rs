//! Fault campaign: inputs (issue 17, items 13–16). Bad configuration values, bad candump input
//! and bad command-line values, each given to the `rmp` binary; and the DBC read by cantools
//! and canmatrix, decoding random frames of every id, compared with `rmp decode` field by field.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use crate::common::rmp_bin;

fn scratch(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("rmp-campaign-inputs-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

fn rmp(args: &[&str], dir: &Path) -> Output {
    Command::new(rmp_bin())
        .args(args)
        .current_dir(dir)
        .stdin(Stdio::null())
        .output()
        .expect("run rmp")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Each bad value, with the `file:line:column: field `…`` the error must start with.
const BAD_CONFIGS: &[(&str, &str, &str)] = &[
    (
        "[executor]\nlog_queue_capacity = 1000000000000\n",
        "2:1",
        "executor.log_queue_capacity",
    ),
    (
        "[sim.firmware]\nwatchdog_timeout_s = 0\n",
        "2:1",
        "sim.firmware.watchdog_timeout_s",
    ),
    (
        "[supervisor]\nsettle_sets = 0\n",
        "2:1",
        "supervisor.settle_sets",
    ),
    ("[limits]\nmax_v_m_s = 1e308\n", "2:1", "limits.max_v_m_s"),
    (
        "[controller.oriolo-tracker]\nkp1 = 1e308\n",
        "2:1",
        "controller.oriolo-tracker.kp1",
    ),
    (
        "[controller.lqr-regulator]\nq_diag = [1.0, 1.0, 1.0, 1.0, 1.0, 1e308]\n",
        "2:1",
        "controller.lqr-regulator.q_diag[5]",
    ),
    ("[run]\nx0 = [0.0, 0.0, 0.0, 0.0, 5.0]\n", "2:1", "run.x0"),
    // the column of the unknown name in its header
    ("[controller.bogus]\nkp = 1.0\n", "1:13", "controller.bogus"),
    // a typo in a section of a controller that is not the one to run
    (
        "[run]\ncontroller = \"oriolo-tracker\"\n\n[controller.mpc-balance]\nhorizn = 20\n",
        "5:1",
        "controller.mpc-balance.horizn",
    ),
    // a wrong type inside a controller section: located in the file, not in a copy at 1:1
    (
        "[controller.mpc-balance]\n\nhorizon = -5\n",
        "3:11",
        "controller.mpc-balance.horizon",
    ),
    (
        "[run]\nduration_s = 10\n\n[sim]\nfaults = [\"impulse@30=20\"]\n",
        "5:1",
        "sim.faults",
    ),
];

/// `config check` and `run` refuse the same values, naming file, line, column and field.
#[test]
fn config_check_and_run_refuse_unphysical_values_where_they_stand() {
    let dir = scratch("bounds");
    for (i, (text, at, field)) in BAD_CONFIGS.iter().enumerate() {
        let name = format!("bad{i}.toml");
        std::fs::write(dir.join(&name), text).expect("write config");
        let want = format!("{name}:{at}: field `{field}`: ");
        for args in [
            vec!["config", "check", name.as_str()],
            vec!["run", "--config", name.as_str(), "--duration", "0.05"],
        ] {
            let out = rmp(&args, &dir);
            let err = stderr(&out);
            assert_eq!(out.status.code(), Some(1), "{args:?} on {text:?}: {err}");
            assert!(
                err.contains(&want),
                "{args:?} on {text:?}: want {want:?}\n{err}"
            );
            assert!(!err.contains("panicked"), "{err}");
        }
    }
    assert!(
        !dir.join("runs").exists(),
        "a refused run must not start (no log written)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `rmp model --config` reads what `rmp config print-default` prints (and `config check`
/// accepts it).
#[test]
fn model_reads_the_printed_default_configuration() {
    let dir = scratch("model");
    let printed = rmp(&["config", "print-default"], &dir);
    assert!(printed.status.success());
    std::fs::write(dir.join("rmp.toml"), &printed.stdout).expect("write");
    let check = rmp(&["config", "check", "rmp.toml"], &dir);
    assert!(check.status.success(), "{}", stderr(&check));
    let eig = rmp(&["model", "eigen", "--config", "rmp.toml", "--json"], &dir);
    assert!(eig.status.success(), "{}", stderr(&eig));
    let default = rmp(&["model", "eigen", "--json"], &dir);
    assert_eq!(
        eig.stdout, default.stdout,
        "the printed config is the RMP-100"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A small deterministic generator (xorshift64*), so the random frames are the same each run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn bytes(&mut self) -> [u8; 8] {
        self.next().to_be_bytes()
    }
}

fn hex(data: &[u8]) -> String {
    data.iter().map(|b| format!("{b:02X}")).collect()
}

/// Runs `rmp decode` on `input` (bytes on stdin) and returns its output.
fn decode(args: &[&str], input: Vec<u8>) -> Output {
    let mut child = Command::new(rmp_bin())
        .arg("decode")
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run rmp decode");
    let mut stdin = child.stdin.take().expect("stdin");
    let writer = std::thread::spawn(move || stdin.write_all(&input));
    let out = child.wait_with_output().expect("wait");
    writer.join().expect("writer").expect("write stdin");
    out
}

fn json_lines(o: &Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect()
}

/// 20 000 random 0x413 frames all keep their velocity and turn; the configuration command is
/// shown as sent (raw id and value), also the value beside id 0.
#[test]
fn every_random_0x413_keeps_its_motion_fields() {
    let mut rng = Rng(0x0413_0413);
    let mut input = String::new();
    let mut sent = Vec::new();
    for _ in 0..20_000 {
        let d = rng.bytes();
        input.push_str(&format!("can0 413#{}\n", hex(&d)));
        sent.push(d);
    }
    // id 0 with a value beside it
    input.push_str("can0 413#0000000000001234\n");
    sent.push([0, 0, 0, 0, 0, 0, 0x12, 0x34]);
    let out = decode(&[], input.into_bytes());
    assert!(out.status.success(), "{}", stderr(&out));
    let v = json_lines(&out);
    assert_eq!(v.len(), sent.len());
    for (o, d) in v.iter().zip(&sent) {
        let counts = |i: usize| f64::from(i16::from_be_bytes([d[i], d[i + 1]]));
        assert_eq!(o["name"], "command", "{o}");
        let vel = o["velocity_m_s"].as_f64().expect("velocity");
        let turn = o["turn_rad_s"].as_f64().expect("turn");
        assert!((vel - counts(0) / 401.0).abs() < 1e-12, "{o}");
        // the wire's turn is clockwise positive: rmp negates it
        assert!((turn + counts(2) / 413.6755).abs() < 1e-12, "{o}");
        assert_eq!(o["config"]["id"], u16::from_be_bytes([d[4], d[5]]), "{o}");
        assert_eq!(
            o["config"]["value"],
            u16::from_be_bytes([d[6], d[7]]),
            "{o}"
        );
    }
    let last = v.last().expect("one");
    assert_eq!(last["config"]["command"], "none");
    assert_eq!(last["config"]["value"], 0x1234);
}

/// Bad lines are counted on stderr and make the exit status 1; an invalid UTF-8 line is
/// skipped; a line of 64 MiB is skipped without being held in memory.
#[test]
fn decode_counts_bad_lines_skips_invalid_utf8_and_bounds_its_memory() {
    let good = b"can0 401#0000000000000000\n";
    let mut input = Vec::new();
    input.extend_from_slice(good);
    input.extend_from_slice(b"can0 401#00\xC3\x28\n");
    input.extend_from_slice(b"not a candump line\n");
    input.extend_from_slice(good);
    let out = decode(&[], input);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(json_lines(&out).len(), 2);
    let err = stderr(&out);
    assert!(err.contains("<stdin>:2: not UTF-8"), "{err}");
    assert!(err.contains("2 of 4 lines did not decode"), "{err}");

    // Peak memory while a 64 MiB line streams through: read from /proc before the input ends.
    let mut child = Command::new(rmp_bin())
        .arg("decode")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run rmp decode");
    let mut stdin = child.stdin.take().expect("stdin");
    stdin.write_all(good).expect("write");
    let block = vec![b'A'; 1 << 20];
    for _ in 0..64 {
        stdin.write_all(&block).expect("write long line");
    }
    stdin.write_all(b"\n").expect("write");
    stdin.write_all(good).expect("write");
    stdin.flush().expect("flush");
    std::thread::sleep(std::time::Duration::from_millis(200));
    let status = std::fs::read_to_string(format!("/proc/{}/status", child.id())).expect("status");
    drop(stdin);
    let out = child.wait_with_output().expect("wait");
    let hwm_kib: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("VmHWM");
    eprintln!("rmp decode peak RSS with a 64 MiB line: {hwm_kib} KiB");
    assert!(
        hwm_kib < 32 * 1024,
        "peak RSS {hwm_kib} KiB for a 64 MiB line"
    );
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(json_lines(&out).len(), 2);
    assert!(
        stderr(&out).contains(":2: line of 67108864 bytes"),
        "{}",
        stderr(&out)
    );
}

/// Command-line values: an empty `--fault`, one after the run has ended, an impulse beyond
/// the physical range (1e10 flung the body, 1e300 did nothing), `--platform bogus`,
/// `bench --repeats 0`.
#[test]
fn command_line_values_are_refused_with_what_is_wrong() {
    let dir = scratch("cli");
    let cases: &[(&[&str], &str)] = &[
        (&["run", "--duration", "1", "--fault", ""], "empty item"),
        (&["run", "--duration", "1", "--fault", " , "], "empty item"),
        (
            &["run", "--duration", "10", "--fault", "impulse@30=20"],
            "after the run has ended",
        ),
        (
            &["run", "--duration", "1", "--fault", "impulse@0.5=1e10"],
            "physical range of ±300 N·s",
        ),
        (
            &["run", "--duration", "1", "--fault", "impulse@0.5=1e300"],
            "physical range of ±300 N·s",
        ),
        (
            &["run", "--duration", "1", "--fault", "bias:pitch@0.5=7"],
            "physical range",
        ),
        (&["decode", "--platform", "bogus"], "rmp100, rmp200"),
        (
            &["encode", "command", "--platform", "bogus"],
            "rmp100, rmp200",
        ),
        (&["bench", "virtual", "--repeats", "0"], "1..=1000"),
        (&["bench", "virtual", "--duration", "0"], "(0, 86400]"),
    ];
    for (args, want) in cases {
        let out = rmp(args, &dir);
        let err = stderr(&out);
        assert_ne!(out.status.code(), Some(0), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: want {want:?} in\n{err}");
        assert!(!err.contains("No such file"), "{args:?}: {err}");
    }
    assert!(!dir.join("runs").exists(), "a refused run must not start");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The Python side of [`the_dbc_decodes_like_rmp_decode_in_cantools_and_canmatrix`]: load the
/// DBC strictly, decode every frame, compare each signal with rmp decode's JSON by the mapping
/// rmp-can's frame description gives.
const DBC_CHECK: &str = r#"
import json, math, re, sys
import cantools, canmatrix.formats

dbc_path, frames_path, decoded_path, mapping_path = sys.argv[1:5]
db = cantools.database.load_file(dbc_path)  # strict (the default): overlaps are errors
cm = canmatrix.formats.loadp(dbc_path)[""]
frames = [json.loads(l) for l in open(frames_path)]
decoded = [json.loads(l) for l in open(decoded_path)]
mapping = json.load(open(mapping_path))
assert len(frames) == len(decoded), (len(frames), len(decoded))

def path(obj, dotted):
    for part in dotted.split("."):
        obj = obj[int(part)] if isinstance(obj, list) else obj[part]
    return obj

def snake(camel):
    return re.sub(r"(?<=[a-z])(?=[A-Z0-9])|(?<=[0-9])(?=[A-Za-z])", "_", camel).lower()

DERIVED = {  # rmp's SI values of the raw counter words, from docs/protocol.md's scales
    "left_wheel_displacement_m": ("left_wheel_counts", 1 / 40181),
    "right_wheel_displacement_m": ("right_wheel_counts", 1 / 40181),
    "fore_aft_displacement_m": ("fore_aft_counts", 1 / 40181),
    "yaw_displacement_rad": ("yaw_counts", -2 * math.pi / 117031),
}
bad, compared, per_id = [], 0, {}
for f, js in zip(frames, decoded):
    fid, data = f["id"], bytes.fromhex(f["data"])
    if js.get("id") != fid or "error" in js:
        bad.append(f"{fid:#x}: rmp decode gave {js}")
        continue
    msg = db.get_message_by_frame_id(fid)
    raw = msg.decode(data, decode_choices=False, scaling=False)
    phys = msg.decode(data, decode_choices=False, scaling=True)
    named = msg.decode(data, decode_choices=True, scaling=True)
    cmraw = {k: v.raw_value for k, v in cm.frame_by_id(canmatrix.ArbitrationId(fid)).decode(bytearray(data)).items()} if msg.signals else {}
    covered = {"t", "iface", "id", "name"}
    for s in mapping[str(fid)]:
        name, kind, key = s["name"], s["kind"], s["key"]
        r, p = raw[name], phys[name]
        covered.add(key.split(".")[0])
        if cmraw.get(name) != r:
            bad.append(f"{fid:#x} {name}: canmatrix raw {cmraw.get(name)} cantools raw {r}")
        if kind == "value":
            want = path(js, key)
            ok = abs(p - want) <= 1e-9 * (1 + abs(want))
        elif kind == "raw":
            want = path(js, key); ok = r == want
        elif kind == "element":
            want = js[key][s["index"]]; ok = r == want
        elif kind == "counter_low":
            want = js[key] & 0xFFFF; ok = r == want
        elif kind == "counter_high":
            want = js[key] >> 16; ok = r == want
        elif kind == "bits":
            want = (path(js, key) >> s["lsb"]) & ((1 << s["len"]) - 1); ok = r == want
        elif kind == "choice":
            v = named[name]
            want = js[key]
            ok = (str(v) == want) if isinstance(v, cantools.database.namedsignalvalue.NamedSignalValue) else want == "unknown"
        else:
            raise SystemExit(f"unknown kind {kind}")
        compared += 1
        if not ok:
            bad.append(f"{fid:#x} {name} ({kind} {key}): cantools {p if kind == 'value' else r} rmp {want}")
    for k, (counts_key, scale) in DERIVED.items():
        if k in js:
            covered.add(k)
            if abs(js[k] - js[counts_key] * scale) > 1e-9 * (1 + abs(js[k])):
                bad.append(f"{fid:#x} {k}: rmp {js[k]} from counts {js[counts_key]}")
    if "flags" in js:
        covered.add("flags")
        want = sorted(snake(n.split("_", 1)[1]) for n, v in raw.items()
                      if n.startswith("SW") and v and not re.match(r"SW\d_Bit\d+$", n))
        if sorted(js["flags"]) != want:
            bad.append(f"{fid:#x} flags: cantools {want} rmp {js['flags']}")
    if "config" in js:
        covered.add("config")
        v = named["ConfigCommandId"]
        want = str(v) if isinstance(v, cantools.database.namedsignalvalue.NamedSignalValue) else "unknown"
        if js["config"]["command"] != want:
            bad.append(f"{fid:#x} config.command: cantools {want} rmp {js['config']['command']}")
    extra = set(js) - covered
    if extra:
        bad.append(f"{fid:#x}: rmp decode fields no DBC signal covers: {sorted(extra)}")
    per_id[fid] = per_id.get(fid, 0) + 1
print(json.dumps({"frames": len(frames), "signals_compared": compared, "ids": len(per_id), "mismatches": bad[:20], "mismatch_count": len(bad)}))
sys.exit(1 if bad else 0)
"#;

/// The DBC loads in cantools' default strict mode and in canmatrix; random frames of every id
/// decode there exactly as `rmp decode` decodes them, signal by signal.
#[test]
fn the_dbc_decodes_like_rmp_decode_in_cantools_and_canmatrix() {
    use rmp_can::dbc::{FRAMES, Json};
    let dir = scratch("dbc");
    let platform = rmp_can::Platform::rmp100();
    let mut rng = Rng(0xDBC0_DBC0);
    let (mut candump, mut frames) = (String::new(), String::new());
    for frame in FRAMES {
        for _ in 0..200 {
            let d = rng.bytes();
            candump.push_str(&format!("can0 {:03X}#{}\n", frame.id, hex(&d)));
            frames.push_str(&format!(
                "{}\n",
                serde_json::json!({"id": frame.id, "data": hex(&d)})
            ));
        }
    }
    let mut mapping = serde_json::Map::new();
    for frame in FRAMES {
        let mut signals = Vec::new();
        frame.for_each_signal(&platform, |s| {
            let (kind, key, index) = match s.json {
                Json::Value(k) => ("value", k, 0),
                Json::Raw(k) => ("raw", k, 0),
                Json::Element(k, i) => ("element", k, i),
                Json::CounterLow(k) => ("counter_low", k, 0),
                Json::CounterHigh(k) => ("counter_high", k, 0),
                Json::Bits(k) => ("bits", k, 0),
                Json::Choice(k) => ("choice", k, 0),
            };
            signals.push(serde_json::json!({
                "name": s.name.to_string(), "kind": kind, "key": key, "index": index,
                "lsb": s.lsb, "len": s.len,
            }));
        });
        mapping.insert(frame.id.to_string(), serde_json::Value::Array(signals));
    }
    let out = decode(&["--strict"], candump.into_bytes());
    assert!(out.status.success(), "rmp decode: {}", stderr(&out));
    let paths = [
        rmp_tests::python::workspace_root().join("crates/rmp-can/rmp100.dbc"),
        dir.join("frames.jsonl"),
        dir.join("decoded.jsonl"),
        dir.join("mapping.json"),
    ];
    std::fs::write(&paths[1], frames).expect("write frames");
    std::fs::write(&paths[2], &out.stdout).expect("write decoded");
    std::fs::write(&paths[3], serde_json::Value::Object(mapping).to_string()).expect("mapping");
    let args: Vec<&std::ffi::OsStr> = paths.iter().map(|p| p.as_os_str()).collect();
    let py = rmp_tests::python::run_script(DBC_CHECK, &args);
    let report = String::from_utf8_lossy(&py.stdout);
    eprintln!("cantools/canmatrix vs rmp decode: {report}");
    assert!(
        py.status.success(),
        "{report}\n{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(report.trim()).expect("report");
    assert_eq!(v["ids"], FRAMES.len());
    assert!(v["signals_compared"].as_u64().unwrap() > 10_000, "{v}");
    let _ = std::fs::remove_dir_all(&dir);
}
