//! Every encoder read back by its decoder, floats bit for bit; the descriptors read back by
//! the descriptor reader. (The independent other end, Python's `protobuf` decoding real logs
//! from these descriptors, is `crates/rmp-cli/tests/log_protobuf.rs`.)

use super::{decode, descriptor, encode, schema};
use crate::record::*;

/// xorshift64*: deterministic test values without a dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn f64(&mut self) -> f64 {
        match self.next() % 8 {
            0 => f64::from_bits(self.next()),
            1 => [0.0, -0.0, f64::NAN, f64::INFINITY, f64::MIN_POSITIVE, 1e300]
                [(self.next() % 6) as usize],
            _ => (self.next() as i64 as f64) * 1e-18,
        }
    }
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits()
}

#[test]
fn numeric_records_read_back_bit_for_bit() {
    let mut r = Rng(0x1234_5678_9abc_def1);
    let mut out = Vec::new();
    for _ in 0..2000 {
        let t_ns = r.next() >> (r.next() % 64);
        let mut s = StatusRecord::zeroed(r.next(), t_ns);
        s.pitch_rad = r.f64();
        s.pitch_rate_rad_s = r.f64();
        s.roll_rad = r.f64();
        s.roll_rate_rad_s = r.f64();
        s.left_wheel_m_s = r.f64();
        s.right_wheel_m_s = r.f64();
        s.yaw_rate_rad_s = r.f64();
        s.servo_frames = r.next() as u16;
        s.left_wheel_m = r.f64();
        s.right_wheel_m = r.f64();
        s.fore_aft_m = r.f64();
        s.yaw_rad = r.f64();
        s.left_torque_nm = r.f64();
        s.right_torque_nm = r.f64();
        s.operational_mode = r.next() as u16;
        s.gain_schedule = r.next() as u16;
        s.ui_battery_v = r.f64();
        s.base_battery_v = r.f64();
        s.velocity_echo_m_s = r.f64();
        s.turn_echo_rad_s = r.f64();
        s.cu_mode = r.next() as u16;
        s.status_word1 = r.next() as u16;
        s.status_word2 = r.next() as u16;
        out.clear();
        encode::status(&mut out, &s);
        let got = decode::status(t_ns, &out).expect("status decodes");
        assert_eq!(format!("{got:?}"), format!("{s:?}"));

        let c = CommandRecord {
            cycle: r.next(),
            t_ns,
            v_cmd_m_s: r.f64(),
            omega_cmd_rad_s: r.f64(),
            v_ctrl_m_s: r.f64(),
            omega_ctrl_rad_s: r.f64(),
            velocity_counts: r.next() as i16,
            turn_counts: r.next() as i16,
            config_id: r.next() as u16,
            config_value: r.next() as u16,
            source: [
                CommandSource::Controller,
                CommandSource::Hold,
                CommandSource::Zero,
                CommandSource::Ramp,
            ][(r.next() % 4) as usize],
            supervisor: Default::default(),
        };
        out.clear();
        encode::command(&mut out, &c);
        let got = decode::command(t_ns, &out).expect("command decodes");
        assert_eq!(format!("{got:?}"), format!("{c:?}"));

        let t = TimingRecord {
            cycle: r.next(),
            t_ns,
            period_s: r.f64(),
            wake_jitter_s: r.f64(),
            compute_s: r.f64(),
            latency_s: r.f64(),
            status_age_s: r.f64(),
            overruns: r.next(),
            missed_cycles: r.next(),
        };
        out.clear();
        encode::timing(&mut out, &t);
        let got = decode::timing(t_ns, &out).expect("timing decodes");
        assert_eq!(format!("{got:?}"), format!("{t:?}"));

        let p = PoseRecord {
            cycle: r.next(),
            t_ns,
            x_m: r.f64(),
            y_m: r.f64(),
            theta_rad: r.f64(),
            pitch_rad: r.f64(),
            pitch_rate_rad_s: r.f64(),
            v_m_s: r.f64(),
            omega_rad_s: r.f64(),
        };
        out.clear();
        encode::pose(&mut out, &p);
        let got = decode::pose(t_ns, &out).expect("pose decodes");
        assert_eq!(format!("{got:?}"), format!("{p:?}"));

        let st = SimTruthRecord {
            cycle: p.cycle,
            t_ns,
            x_m: p.x_m,
            y_m: p.y_m,
            theta_rad: p.theta_rad,
            pitch_rad: p.pitch_rad,
            pitch_rate_rad_s: p.pitch_rate_rad_s,
            v_m_s: p.v_m_s,
            omega_rad_s: p.omega_rad_s,
        };
        out.clear();
        encode::sim_truth(&mut out, &st);
        let got = decode::sim_truth(t_ns, &out).expect("truth decodes");
        assert_eq!(format!("{got:?}"), format!("{st:?}"));
    }
}

#[test]
fn can_batches_events_and_signals_read_back() {
    let mut r = Rng(42);
    let mut out = Vec::new();
    for i in 0..500u64 {
        let n = 1 + (r.next() % 12) as usize;
        let cycle = r.next();
        let frames: Vec<CanFrameRecord> = (0..n)
            .map(|_| {
                let b = r.next().to_le_bytes();
                let dlc = (r.next() % 16) as u8;
                CanFrameRecord::new(cycle, r.next(), (r.next() & 0x7ff) as u16, dlc, &b)
            })
            .collect();
        out.clear();
        encode::can_batch_open(&mut out, cycle);
        for f in &frames {
            encode::can_frame(&mut out, f, frames[0].t_ns);
        }
        let mut got = Vec::new();
        decode::can_frames(frames[0].t_ns, &out, |f| got.push(f)).expect("frames decode");
        assert_eq!(got, frames);

        let values: Vec<f64> = (0..r.next() % 4).map(|_| r.f64()).collect();
        let detail = if i % 2 == 0 { "" } else { "0x401 ü" };
        let e = encode::EventFields {
            t_ns: r.next(),
            cycle: i,
            level: (i % 5 + 1) as u8,
            message: "pitch limit",
            detail,
            kind: "safe-stop",
            values: &values,
        };
        out.clear();
        encode::event(&mut out, &e);
        let got = decode::event(&out).expect("event decodes");
        assert_eq!(got.cycle, i);
        assert_eq!(got.level.foxglove_level(), e.level);
        assert_eq!(got.kind, "safe-stop");
        assert_eq!(got.detail, detail);
        let want = if detail.is_empty() {
            "pitch limit".to_string()
        } else {
            format!("pitch limit: {detail}")
        };
        assert_eq!(got.message, want);
        assert_eq!(got.values.len(), values.len());
        assert!(got.values.iter().zip(&values).all(|(a, b)| same(*a, *b)));

        let names = ["x_ref_m", "e·rr", "cycle", "u"];
        let vals = [r.f64(), r.f64(), r.f64(), 0.0];
        let (name, set) = schema::control("oriolo-tracker", names);
        assert_eq!(name, "rmp.control.oriolo_tracker");
        let fields = schema::control_fields(&name, &set).expect("descriptor reads");
        out.clear();
        assert!(encode::signals(
            &mut out,
            i,
            &names,
            names.into_iter().zip(vals)
        ));
        let (c, mut sig) = decode::signals(&out, &fields).expect("signals decode");
        assert_eq!(c, i);
        sig.sort_by(|a, b| a.0.cmp(&b.0));
        let mut want: Vec<(String, f64)> = names.iter().map(|n| n.to_string()).zip(vals).collect();
        want.sort_by(|a, b| a.0.cmp(&b.0));
        assert_eq!(sig.len(), want.len());
        for ((a, x), (b, y)) in sig.iter().zip(&want) {
            assert!(a == b && same(*x, *y), "{a}={x} against {b}={y}");
        }
        // A signal the schema does not name asks for a new schema.
        out.clear();
        assert!(!encode::signals(
            &mut out,
            i,
            &names,
            [("other", 1.0)].into_iter()
        ));
    }
}

#[test]
fn control_messages_name_their_signals_as_identifiers() {
    let m = descriptor::control_message("lqr-tracker", ["x_ref_m", "2nd", "a b", "a_b", "t_s"]);
    let names: Vec<(&str, Option<&str>)> = m
        .fields
        .iter()
        .map(|f| (f.name.as_str(), f.json_name.as_deref()))
        .collect();
    assert_eq!(
        names,
        [
            ("cycle", None),
            ("x_ref_m", None),
            ("_2nd", Some("2nd")),
            ("a_b", Some("a b")),
            ("a_b_", Some("a_b")),
            ("t_s_", Some("t_s")),
        ]
    );
}

#[test]
fn every_schema_has_its_root_message_and_every_import() {
    for (name, set) in [
        schema::can_frames(),
        schema::status(),
        schema::pose(),
        schema::command(),
        schema::timing(),
        schema::events(),
        schema::sim_truth(),
        schema::log_stats(),
        schema::frame_transforms(),
        schema::scene_update(),
    ] {
        assert!(!set.is_empty(), "{name}");
        let fields = descriptor::field_names(&set, name).expect("reads");
        let want = descriptor::known(name).expect("known");
        assert_eq!(fields.len(), want.fields.len(), "{name}");
    }
}

/// The field names of each protobuf message are the JSON log's, recursively (nested messages
/// and the items of arrays included): Foxglove message paths and layouts made on a JSON log
/// keep working on a protobuf one. The exceptions, and only they: `t_s` (the message's log
/// time, not repeated in the protobuf log) and a CAN frame's `t_ns`, which the protobuf log
/// writes as `dt_ns`, its offset from the message's log time.
#[test]
fn field_names_are_the_json_schemas_property_names() {
    use crate::schema as json;
    let all = descriptor::messages();
    fn walk(json: &serde_json::Value, msg: &str, all: &[descriptor::Message], path: &str) {
        let m = all
            .iter()
            .find(|m| m.full_name == msg)
            .unwrap_or_else(|| panic!("{path}: no message {msg}"));
        let props = json["properties"]
            .as_object()
            .unwrap_or_else(|| panic!("{path}: no properties in {json}"));
        fn renamed<'a>(msg: &str, n: &'a str) -> Option<&'a str> {
            match (msg, n) {
                (_, "t_s") => None,
                ("rmp.CanFrame", "t_ns") => Some("dt_ns"),
                _ => Some(n),
            }
        }
        let mut want: Vec<&str> = props.keys().filter_map(|k| renamed(msg, k)).collect();
        let mut got: Vec<&str> = m.fields.iter().map(|f| f.name.as_str()).collect();
        want.sort_unstable();
        got.sort_unstable();
        assert_eq!(got, want, "{path} ({msg})");
        for f in &m.fields {
            if let descriptor::Ty::Message(sub) = f.ty {
                let p = &props[&f.name];
                let item = if f.repeated { &p["items"] } else { p };
                // Foxglove's time objects are {sec, nsec} in JSON, google.protobuf.Timestamp
                // {seconds, nanos} in protobuf: the well-known types keep their own names.
                if sub.starts_with("google.protobuf.") {
                    continue;
                }
                // JSON schemas that leave an array's items open say nothing to compare.
                if item.get("properties").is_none() {
                    continue;
                }
                walk(item, sub, all, &format!("{path}.{}", f.name));
            }
        }
    }
    for ((name, j), (pname, _)) in [
        (json::can_frame(), schema::can_frames()),
        (json::status(), schema::status()),
        (json::pose(), schema::pose()),
        (json::command(), schema::command()),
        (json::timing(), schema::timing()),
        (json::events(), schema::events()),
        (json::sim_truth(), schema::sim_truth()),
        (json::log_stats(), schema::log_stats()),
        (json::frame_transforms(), schema::frame_transforms()),
        (json::scene_update(), schema::scene_update()),
    ] {
        assert_eq!(name, pname);
        walk(&j, name, &all, name);
    }
    let names = ["x_ref_m", "e_x_m", "xi"];
    let (_, j) = json::control("oriolo-tracker", names.into_iter());
    let m = descriptor::control_message("oriolo-tracker", names);
    let mut want: Vec<&str> = j["properties"]
        .as_object()
        .expect("properties")
        .keys()
        .map(String::as_str)
        .filter(|k| *k != "t_s")
        .collect();
    let mut got: Vec<&str> = m.fields.iter().map(|f| f.name.as_str()).collect();
    want.sort_unstable();
    got.sort_unstable();
    assert_eq!(got, want);
}
