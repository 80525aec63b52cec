//! The protobuf log against its independent other end: the Python `mcap` reader (every CRC
//! checked) with `mcap-protobuf-support`'s decoder builds each channel's message classes from
//! the schema's `FileDescriptorSet` alone, decodes every message of every channel, and finds
//! each message's bytes to be canonical protobuf (re-serialized they are the same bytes, so no
//! field is unknown to the descriptor or mis-typed); the values it decodes agree, bit for bit,
//! with what `rmp_log::read_log` gives back.

mod log_common;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;

use log_common::*;
use rmp_log::{LogOptions, LogWriter};

/// Prints one JSON line per message: topic, log time, and the decoded fields by name (doubles
/// as their IEEE bits, enums by value name, bytes as lists, nested messages as objects).
const DECODE: &str = r#"
import json, struct, sys
from google.protobuf.descriptor import FieldDescriptor as F
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

def value(fd, v):
    if fd.type == F.TYPE_DOUBLE:
        return {"bits": struct.unpack("<Q", struct.pack("<d", v))[0]}
    if fd.type == F.TYPE_MESSAGE:
        return fields(v)
    if fd.type == F.TYPE_ENUM:
        return fd.enum_type.values_by_number[v].name
    if fd.type == F.TYPE_BYTES:
        return list(v)
    return v

def fields(m):
    out = {}
    for fd in m.DESCRIPTOR.fields:
        v = getattr(m, fd.name)
        is_repeated = getattr(fd, "is_repeated", None)
        rep = is_repeated if is_repeated is not None else fd.label == F.LABEL_REPEATED
        out[fd.name] = [value(fd, x) for x in v] if rep else value(fd, v)
    return out

bad = 0
reader = make_reader(open(sys.argv[1], "rb"), validate_crcs=True, decoder_factories=[DecoderFactory()])
for schema, channel, message, decoded in reader.iter_decoded_messages():
    assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf", channel.topic
    again = decoded.SerializeToString(deterministic=True)
    if again != message.data:
        bad += 1
        print(f"NOT CANONICAL {channel.topic} at {message.log_time}: {message.data.hex()} != {again.hex()}", file=sys.stderr)
    print(json.dumps({"topic": channel.topic, "t": message.log_time, "schema": schema.name, "m": fields(decoded)}))
sys.exit(1 if bad else 0)
"#;

fn python() -> PathBuf {
    std::env::var_os("RMP_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python3")
        })
}

fn bits(v: &serde_json::Value) -> f64 {
    f64::from_bits(
        v["bits"]
            .as_u64()
            .unwrap_or_else(|| panic!("not a double: {v}")),
    )
}

fn same(a: f64, b: f64, what: &str) {
    assert_eq!(a.to_bits(), b.to_bits(), "{what}: python {a:e}, rmp {b:e}");
}

#[test]
fn python_decodes_every_message_of_every_channel_as_rmp_reads_it() {
    let dir = scratch_dir("protobuf");
    let log = dir.join("run.mcap");
    let (mut tx, handle) = LogWriter::create(
        &log,
        LogOptions::new()
            .with_metadata(metadata())
            .with_sync_on_flush(false),
    )
    .expect("create");
    send_run(&mut tx, 1300);
    // Values the JSON could not carry: -0.0, NaN payloads, infinities, subnormals.
    let mut s = rmp_log::StatusRecord::zeroed(1300, 13_000_000_000);
    s.pitch_rad = -0.0;
    s.roll_rad = f64::from_bits(0x7ff8_0000_dead_beef);
    s.yaw_rad = f64::NEG_INFINITY;
    s.left_torque_nm = 5e-324;
    assert!(tx.send_or_wait(s));
    drop(tx);
    handle.finish().expect("finish");

    let py = python();
    assert!(py.exists(), "{}: run scripts/setup.sh", py.display());
    let out = Command::new(&py)
        .arg("-c")
        .arg(DECODE)
        .arg(&log)
        .output()
        .expect("run python");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "python: {stderr}");
    let msgs: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();

    let data = rmp_log::read_log(&log).expect("read_log");
    let mut by_topic: BTreeMap<String, Vec<&serde_json::Value>> = BTreeMap::new();
    for m in &msgs {
        by_topic
            .entry(m["topic"].as_str().expect("topic").to_string())
            .or_default()
            .push(m);
    }
    // Every channel is there, and Python decoded as many messages as rmp read.
    for (topic, n) in &data.channel_counts {
        assert_eq!(
            by_topic.get(topic).map_or(0, Vec::len) as u64,
            *n,
            "{topic}"
        );
    }
    for topic in [
        "/can/rx",
        "/can/tx",
        "/rmp/status",
        "/rmp/pose",
        "/rmp/command",
        "/executor/timing",
        "/events",
        "/sim/truth",
        "/log/stats",
        "/tf",
        "/scene",
        "/control/oriolo-tracker",
    ] {
        assert!(
            by_topic.contains_key(topic),
            "no {topic}: {:?}",
            by_topic.keys()
        );
    }

    // Numeric channels: every field rmp reads, by name, bit for bit.
    fn check<T: serde::Serialize>(py: &[&serde_json::Value], ours: &[T], topic: &str) {
        assert_eq!(py.len(), ours.len(), "{topic}");
        for (p, r) in py.iter().zip(ours) {
            let r = serde_json::to_value(r).expect("serialize");
            for (k, v) in r.as_object().expect("object") {
                let got = &p["m"][k];
                match v {
                    serde_json::Value::String(s) => {
                        assert_eq!(got.as_str(), Some(s.as_str()), "{topic}.{k}")
                    }
                    v if got.get("bits").is_some() => {
                        let g = bits(got);
                        match v.as_f64() {
                            Some(x) if v.is_f64() => same(g, x, &format!("{topic}.{k}")),
                            Some(x) => assert_eq!(g, x, "{topic}.{k}"),
                            None => assert!(!g.is_finite(), "{topic}.{k}: {g} for null"),
                        }
                    }
                    v => assert_eq!(got, v, "{topic}.{k}"),
                }
            }
            assert_eq!(p["m"]["cycle"], r["cycle"], "{topic}");
        }
    }
    check(&by_topic["/rmp/status"], &data.status, "/rmp/status");
    check(&by_topic["/rmp/pose"], &data.pose, "/rmp/pose");
    check(&by_topic["/rmp/command"], &data.command, "/rmp/command");
    check(
        &by_topic["/executor/timing"],
        &data.timing,
        "/executor/timing",
    );
    check(&by_topic["/sim/truth"], &data.sim_truth, "/sim/truth");
    // The special values of the last status, bit for bit (serde's view above maps them to
    // null; here the bits themselves).
    let last = by_topic["/rmp/status"].last().expect("a status");
    let ours = data.status.last().expect("a status");
    same(bits(&last["m"]["pitch_rad"]), ours.pitch_rad, "-0.0");
    same(bits(&last["m"]["roll_rad"]), ours.roll_rad, "NaN payload");
    assert_eq!(ours.roll_rad.to_bits(), 0x7ff8_0000_dead_beef);
    same(bits(&last["m"]["yaw_rad"]), f64::NEG_INFINITY, "-inf");
    same(bits(&last["m"]["left_torque_nm"]), 5e-324, "subnormal");

    // The PoseInFrame part of /rmp/pose is Foxglove's: frame, position, timestamp.
    for (p, r) in by_topic["/rmp/pose"].iter().zip(&data.pose) {
        let m = &p["m"];
        assert_eq!(m["frame_id"], "odom");
        same(bits(&m["pose"]["position"]["x"]), r.x_m, "position.x");
        let ts = &m["timestamp"];
        let t_ns =
            ts["seconds"].as_u64().unwrap_or(0) * 1_000_000_000 + ts["nanos"].as_u64().unwrap_or(0);
        assert_eq!(t_ns, r.t_ns);
    }

    // CAN frames, one message per cycle and direction; a frame's time is the message's log
    // time plus its `dt_ns`.
    let frames: Vec<(u64, u64, u64, Vec<u8>)> = by_topic["/can/rx"]
        .iter()
        .flat_map(|m| {
            let t = m["t"].as_u64().expect("log time");
            let frames = m["m"]["frames"].as_array().expect("frames").clone();
            frames.into_iter().map(move |f| (t, f))
        })
        .map(|(t, f)| {
            let data = f["data"]
                .as_array()
                .expect("data")
                .iter()
                .map(|b| b.as_u64().unwrap_or(999) as u8)
                .collect();
            (
                t.wrapping_add(f["dt_ns"].as_i64().unwrap_or(i64::MIN) as u64),
                f["id"].as_u64().unwrap_or(0),
                f["dlc"].as_u64().unwrap_or(0),
                data,
            )
        })
        .collect();
    let ours: Vec<(u64, u64, u64, Vec<u8>)> = data
        .can_rx
        .iter()
        .map(|f| {
            (
                f.t_ns,
                u64::from(f.id),
                u64::from(f.dlc),
                f.payload().to_vec(),
            )
        })
        .collect();
    assert_eq!(frames, ours);

    // Controller signals by name, NaN included.
    let sig = &by_topic["/control/oriolo-tracker"];
    assert_eq!(sig.len(), data.signals.len());
    for (p, r) in sig.iter().zip(&data.signals) {
        for (name, v) in &r.signals {
            same(bits(&p["m"][name]), *v, name);
        }
    }

    // Events: foxglove.Log's fields and rmp's alongside.
    let ev = &by_topic["/events"];
    assert_eq!(ev.len(), data.events.len());
    assert!(!ev.is_empty());
    for (p, r) in ev.iter().zip(&data.events) {
        let m = &p["m"];
        assert_eq!(m["message"].as_str(), Some(r.message.as_str()));
        assert_eq!(m["name"].as_str(), Some(format!("rmp.{}", r.kind).as_str()));
        assert_eq!(
            m["level"].as_str(),
            Some(r.level.as_str().to_uppercase().as_str())
        );
        assert_eq!(m["kind"].as_str(), Some(r.kind.as_str()));
        assert_eq!(m["detail"].as_str(), Some(r.detail.as_str()));
        let vals: Vec<f64> = m["values"]
            .as_array()
            .expect("values")
            .iter()
            .map(bits)
            .collect();
        assert_eq!(vals, r.values);
    }

    // The 3D channels: three transforms a pose, the scene's three entities.
    let tf = &by_topic["/tf"][0]["m"]["transforms"];
    let kids: Vec<&str> = tf
        .as_array()
        .expect("transforms")
        .iter()
        .map(|t| t["child_frame_id"].as_str().unwrap_or(""))
        .collect();
    assert_eq!(kids, ["base_link", "left_wheel", "right_wheel"]);
    let scene = &by_topic["/scene"][0]["m"]["entities"];
    assert_eq!(scene.as_array().map(Vec::len), Some(3));
    assert_eq!(scene[0]["frame_locked"], true);
    let stats = by_topic["/log/stats"].last().expect("stats");
    assert_eq!(stats["m"]["dropped"], 0);
    let _ = std::fs::remove_dir_all(dir);
}
