//! Hand-written JSON of the log's messages, into a reused buffer.
//!
//! The writer thread encodes ~10 messages every cycle; `serde_json::to_writer` per message
//! (and a splice of the `t_s` field) was a large part of its cost. These encoders write the
//! same bytes serde_json writes for the same values (same field order, numbers through the
//! same shortest round-trip float formatter `zmij`, `null` for NaN and infinities, the same
//! string escapes), so every float reads back bit for bit; the unit tests check the output
//! against serde_json.

use super::record::{
    CanFrameRecord, CommandRecord, CommandSource, NS_PER_S, PoseRecord, SimTruthRecord,
    StatusRecord, TimingRecord, ns_to_s,
};

/// A value that writes itself as JSON.
pub(crate) trait Json {
    /// Appends the JSON of `self` to `out`.
    fn put(&self, out: &mut Vec<u8>);
}

impl Json for f64 {
    #[inline]
    fn put(&self, out: &mut Vec<u8>) {
        if self.is_finite() {
            let mut b = zmij::Buffer::new();
            out.extend_from_slice(b.format_finite(*self).as_bytes());
        } else {
            out.extend_from_slice(b"null");
        }
    }
}

macro_rules! json_int {
    ($($t:ty),*) => {$(
        impl Json for $t {
            #[inline]
            fn put(&self, out: &mut Vec<u8>) {
                let mut b = itoa::Buffer::new();
                out.extend_from_slice(b.format(*self).as_bytes());
            }
        }
    )*};
}
json_int!(u8, u16, u32, u64, i16);

impl Json for str {
    #[inline]
    fn put(&self, out: &mut Vec<u8>) {
        string(out, self);
    }
}

impl<T: Json + ?Sized> Json for &T {
    #[inline]
    fn put(&self, out: &mut Vec<u8>) {
        (**self).put(out);
    }
}

impl<T: Json> Json for [T] {
    fn put(&self, out: &mut Vec<u8>) {
        out.push(b'[');
        for (i, v) in self.iter().enumerate() {
            if i > 0 {
                out.push(b',');
            }
            v.put(out);
        }
        out.push(b']');
    }
}

impl Json for CommandSource {
    fn put(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(match self {
            CommandSource::Controller => b"\"controller\"",
            CommandSource::Hold => b"\"hold\"",
            CommandSource::Zero => b"\"zero\"",
            CommandSource::Ramp => b"\"ramp\"",
        });
    }
}

/// A nested object written by a closure.
struct Obj<F: Fn(&mut Vec<u8>)>(F);

impl<F: Fn(&mut Vec<u8>)> Json for Obj<F> {
    #[inline]
    fn put(&self, out: &mut Vec<u8>) {
        (self.0)(out);
    }
}

/// `{"k1":v1,"k2":v2,…}` with the keys as literals (no escaping needed: they are plain
/// identifiers).
macro_rules! object {
    ($out:expr; $k0:literal => $v0:expr $(, $k:literal => $v:expr)* $(,)?) => {{
        let out: &mut Vec<u8> = $out;
        out.extend_from_slice(concat!("{\"", $k0, "\":").as_bytes());
        Json::put(&$v0, out);
        $(
            out.extend_from_slice(concat!(",\"", $k, "\":").as_bytes());
            Json::put(&$v, out);
        )*
        out.push(b'}');
    }};
}

const HEX: &[u8; 16] = b"0123456789abcdef";

/// A JSON string with serde_json's escapes (`\"`, `\\`, `\b`, `\f`, `\n`, `\r`, `\t`, other
/// control characters as `\u00XX`).
pub(crate) fn string(out: &mut Vec<u8>, s: &str) {
    out.push(b'"');
    string_contents(out, s);
    out.push(b'"');
}

/// Longest text (bytes) written for one string: longer ones are cut at a character boundary,
/// which bounds every message's size (the loop encodes into a buffer that must never grow).
pub(crate) const MAX_TEXT_BYTES: usize = 255;

/// The escaped characters of a JSON string (at most [`MAX_TEXT_BYTES`] of it), without the
/// quotes.
fn string_contents(out: &mut Vec<u8>, s: &str) {
    let mut n = s.len().min(MAX_TEXT_BYTES);
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    let bytes = &s.as_bytes()[..n];
    let mut start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        let esc: &[u8] = match b {
            b'"' => b"\\\"",
            b'\\' => b"\\\\",
            0x08 => b"\\b",
            0x0c => b"\\f",
            b'\n' => b"\\n",
            b'\r' => b"\\r",
            b'\t' => b"\\t",
            0..=0x1f => &[],
            _ => continue,
        };
        out.extend_from_slice(&bytes[start..i]);
        if esc.is_empty() {
            out.extend_from_slice(b"\\u00");
            out.push(HEX[usize::from(b >> 4)]);
            out.push(HEX[usize::from(b & 0xf)]);
        } else {
            out.extend_from_slice(esc);
        }
        start = i + 1;
    }
    out.extend_from_slice(&bytes[start..]);
}

fn time(t_ns: u64) -> Obj<impl Fn(&mut Vec<u8>)> {
    Obj(move |out: &mut Vec<u8>| {
        object!(out; "sec" => t_ns / NS_PER_S, "nsec" => t_ns % NS_PER_S);
    })
}

/// `/rmp/status`.
pub(crate) fn status(out: &mut Vec<u8>, s: &StatusRecord) {
    object!(out;
        "t_s" => ns_to_s(s.t_ns),
        "cycle" => s.cycle,
        "pitch_rad" => s.pitch_rad,
        "pitch_rate_rad_s" => s.pitch_rate_rad_s,
        "roll_rad" => s.roll_rad,
        "roll_rate_rad_s" => s.roll_rate_rad_s,
        "left_wheel_m_s" => s.left_wheel_m_s,
        "right_wheel_m_s" => s.right_wheel_m_s,
        "yaw_rate_rad_s" => s.yaw_rate_rad_s,
        "servo_frames" => s.servo_frames,
        "left_wheel_m" => s.left_wheel_m,
        "right_wheel_m" => s.right_wheel_m,
        "fore_aft_m" => s.fore_aft_m,
        "yaw_rad" => s.yaw_rad,
        "left_torque_nm" => s.left_torque_nm,
        "right_torque_nm" => s.right_torque_nm,
        "operational_mode" => s.operational_mode,
        "gain_schedule" => s.gain_schedule,
        "ui_battery_v" => s.ui_battery_v,
        "base_battery_v" => s.base_battery_v,
        "velocity_echo_m_s" => s.velocity_echo_m_s,
        "turn_echo_rad_s" => s.turn_echo_rad_s,
        "cu_mode" => s.cu_mode,
        "status_word1" => s.status_word1,
        "status_word2" => s.status_word2,
    );
}

/// Orientation of a body with heading `theta` (about z) and pitch `alpha` (about the body y
/// axis): q = q_z(theta) · q_y(alpha), as `(x, y, z, w)`.
pub(crate) fn body_quaternion(theta_rad: f64, pitch_rad: f64) -> [f64; 4] {
    let (sz, cz) = (0.5 * theta_rad).sin_cos();
    let (sy, cy) = (0.5 * pitch_rad).sin_cos();
    [-sz * sy, cz * sy, sz * cy, cz * cy]
}

/// `/rmp/pose`: a `foxglove.PoseInFrame` with the planar estimate alongside.
pub(crate) fn pose(out: &mut Vec<u8>, p: &PoseRecord) {
    let [qx, qy, qz, qw] = body_quaternion(p.theta_rad, p.pitch_rad);
    let (x, y) = (p.x_m, p.y_m);
    object!(out;
        "t_s" => ns_to_s(p.t_ns),
        "cycle" => p.cycle,
        "timestamp" => time(p.t_ns),
        "frame_id" => super::schema::ODOM_FRAME_ID,
        "pose" => Obj(|out: &mut Vec<u8>| object!(out;
            "position" => Obj(|out: &mut Vec<u8>| object!(out; "x" => x, "y" => y, "z" => 0.0f64)),
            "orientation" => Obj(|out: &mut Vec<u8>| object!(out; "x" => qx, "y" => qy, "z" => qz, "w" => qw)),
        )),
        "x_m" => p.x_m,
        "y_m" => p.y_m,
        "theta_rad" => p.theta_rad,
        "pitch_rad" => p.pitch_rad,
        "pitch_rate_rad_s" => p.pitch_rate_rad_s,
        "v_m_s" => p.v_m_s,
        "omega_rad_s" => p.omega_rad_s,
    );
}

/// `/rmp/command`.
pub(crate) fn command(out: &mut Vec<u8>, c: &CommandRecord) {
    object!(out;
        "t_s" => ns_to_s(c.t_ns),
        "cycle" => c.cycle,
        "v_cmd_m_s" => c.v_cmd_m_s,
        "omega_cmd_rad_s" => c.omega_cmd_rad_s,
        "v_ctrl_m_s" => c.v_ctrl_m_s,
        "omega_ctrl_rad_s" => c.omega_ctrl_rad_s,
        "velocity_counts" => c.velocity_counts,
        "turn_counts" => c.turn_counts,
        "config_id" => c.config_id,
        "config_value" => c.config_value,
        "source" => c.source,
    );
}

/// `/executor/timing`.
pub(crate) fn timing(out: &mut Vec<u8>, t: &TimingRecord) {
    object!(out;
        "t_s" => ns_to_s(t.t_ns),
        "cycle" => t.cycle,
        "period_s" => t.period_s,
        "wake_jitter_s" => t.wake_jitter_s,
        "compute_s" => t.compute_s,
        "latency_s" => t.latency_s,
        "overruns" => t.overruns,
        "missed_cycles" => t.missed_cycles,
    );
}

/// `/sim/truth`.
pub(crate) fn sim_truth(out: &mut Vec<u8>, s: &SimTruthRecord) {
    object!(out;
        "t_s" => ns_to_s(s.t_ns),
        "cycle" => s.cycle,
        "x_m" => s.x_m,
        "y_m" => s.y_m,
        "theta_rad" => s.theta_rad,
        "pitch_rad" => s.pitch_rad,
        "pitch_rate_rad_s" => s.pitch_rate_rad_s,
        "v_m_s" => s.v_m_s,
        "omega_rad_s" => s.omega_rad_s,
    );
}

/// A byte as a JSON number, pushed digit by digit (a frame has eight of them: cheaper than a
/// formatter and a copy each).
#[inline]
fn byte(out: &mut Vec<u8>, b: u8) {
    if b >= 100 {
        out.push(b'0' + b / 100);
    }
    if b >= 10 {
        out.push(b'0' + (b / 10) % 10);
    }
    out.push(b'0' + b % 10);
}

/// One frame of a `/can/*` message: `{"t_ns":…,"id":…,"dlc":…,"data":[…]}`.
pub(crate) fn can_frame(out: &mut Vec<u8>, f: &CanFrameRecord) {
    out.extend_from_slice(b"{\"t_ns\":");
    f.t_ns.put(out);
    out.extend_from_slice(b",\"id\":");
    f.id.put(out);
    out.extend_from_slice(b",\"dlc\":");
    byte(out, f.dlc);
    out.extend_from_slice(b",\"data\":[");
    for (k, &b) in f.payload().iter().enumerate() {
        if k > 0 {
            out.push(b',');
        }
        byte(out, b);
    }
    out.extend_from_slice(b"]}");
}

/// The start of a `/can/*` message, up to the frames: `{"t_s":…,"cycle":…,"frames":[`.
pub(crate) fn can_batch_open(out: &mut Vec<u8>, t_ns: u64, cycle: u64) {
    object!(out; "t_s" => ns_to_s(t_ns), "cycle" => cycle);
    out.pop();
    out.extend_from_slice(b",\"frames\":[");
}

/// The end of a `/can/*` message, after the frames.
pub(crate) const CAN_BATCH_CLOSE: &[u8] = b"]}";

/// `/can/rx` or `/can/tx`: the frames of one cycle and direction (at least one), with the
/// batch time and cycle of the first.
#[cfg(test)]
pub(crate) fn can_batch(out: &mut Vec<u8>, frames: &[CanFrameRecord]) {
    let (t_ns, cycle) = frames.first().map_or((0, 0), |f| (f.t_ns, f.cycle));
    can_batch_open(out, t_ns, cycle);
    for (i, f) in frames.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        can_frame(out, f);
    }
    out.extend_from_slice(CAN_BATCH_CLOSE);
}

/// `/control/<controller>`: `t_s`, `cycle`, then every signal by name.
pub(crate) fn signals<'a>(
    out: &mut Vec<u8>,
    t_ns: u64,
    cycle: u64,
    signals: impl Iterator<Item = (&'a str, f64)>,
) {
    object!(out; "t_s" => ns_to_s(t_ns), "cycle" => cycle);
    out.pop();
    for (name, value) in signals {
        out.push(b',');
        string(out, name);
        out.push(b':');
        value.put(out);
    }
    out.push(b'}');
}

/// The fields of one `/events` message.
pub(crate) struct EventFields<'a> {
    pub t_ns: u64,
    pub cycle: u64,
    pub level: u8,
    pub message: &'a str,
    pub detail: &'a str,
    pub kind: &'a str,
    pub values: &'a [f64],
}

/// `/events`: a `foxglove.Log` (message = "message[: detail]", name = "rmp.<kind>") with the
/// kind, detail and values alongside.
pub(crate) fn event(out: &mut Vec<u8>, e: &EventFields<'_>) {
    object!(out;
        "t_s" => ns_to_s(e.t_ns),
        "cycle" => e.cycle,
        "timestamp" => time(e.t_ns),
        "level" => e.level,
        "message" => Obj(|out: &mut Vec<u8>| {
            out.push(b'"');
            string_contents(out, e.message);
            if !e.detail.is_empty() {
                out.extend_from_slice(b": ");
                string_contents(out, e.detail);
            }
            out.push(b'"');
        }),
        "name" => Obj(|out: &mut Vec<u8>| {
            out.extend_from_slice(b"\"rmp.");
            string_contents(out, e.kind);
            out.push(b'"');
        }),
        "file" => "",
        "line" => 0u32,
        "kind" => e.kind,
        "detail" => e.detail,
        "values" => e.values,
    );
}

/// `/log/stats`.
pub(crate) fn log_stats(out: &mut Vec<u8>, t_ns: u64, s: &super::writer::LogStats, flushes: u64) {
    object!(out;
        "t_s" => ns_to_s(t_ns),
        "sent" => s.sent,
        "dropped" => s.dropped,
        "written" => s.written,
        "flushes" => flushes,
    );
}

#[cfg(test)]
mod tests {
    //! The encoders against serde_json (what the log used to be written with): the same bytes
    //! for the same values.
    use super::*;
    use serde::Serialize;

    /// xorshift64*: deterministic test values without a dependency.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }
        /// Any float: random bits (NaN, infinities, subnormals), or a "typical" value.
        fn f64(&mut self) -> f64 {
            match self.next() % 8 {
                0 => f64::from_bits(self.next()),
                1 => [0.0, -0.0, f64::NAN, f64::INFINITY, f64::MIN_POSITIVE, 1e300]
                    [(self.next() % 6) as usize],
                _ => (self.next() as i64 as f64) * 1e-18,
            }
        }
    }

    fn serde_stamped<T: Serialize>(t_ns: u64, v: &T) -> String {
        let body = serde_json::to_string(v).expect("serde");
        let t = serde_json::to_string(&ns_to_s(t_ns)).expect("serde");
        format!("{{\"t_s\":{t},{}", &body[1..])
    }

    fn ours(f: impl FnOnce(&mut Vec<u8>)) -> String {
        let mut out = Vec::new();
        f(&mut out);
        String::from_utf8(out).expect("utf-8")
    }

    #[test]
    fn numeric_records_match_serde_json() {
        let mut r = Rng(0x1234_5678_9abc_def1);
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
            assert_eq!(ours(|o| status(o, &s)), serde_stamped(t_ns, &s));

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
            };
            assert_eq!(ours(|o| command(o, &c)), serde_stamped(t_ns, &c));

            let t = TimingRecord {
                cycle: r.next(),
                t_ns,
                period_s: r.f64(),
                wake_jitter_s: r.f64(),
                compute_s: r.f64(),
                latency_s: r.f64(),
                overruns: r.next(),
                missed_cycles: r.next(),
            };
            assert_eq!(ours(|o| timing(o, &t)), serde_stamped(t_ns, &t));

            let st = SimTruthRecord {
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
            assert_eq!(ours(|o| sim_truth(o, &st)), serde_stamped(t_ns, &st));
        }
    }

    #[derive(Serialize)]
    struct Time {
        sec: u64,
        nsec: u64,
    }

    #[derive(Serialize)]
    struct V3 {
        x: f64,
        y: f64,
        z: f64,
    }

    #[derive(Serialize)]
    struct Q {
        x: f64,
        y: f64,
        z: f64,
        w: f64,
    }

    #[derive(Serialize)]
    struct FgPose {
        position: V3,
        orientation: Q,
    }

    #[derive(Serialize)]
    struct PoseWire<'a> {
        t_s: f64,
        cycle: u64,
        timestamp: Time,
        frame_id: &'a str,
        pose: FgPose,
        x_m: f64,
        y_m: f64,
        theta_rad: f64,
        pitch_rad: f64,
        pitch_rate_rad_s: f64,
        v_m_s: f64,
        omega_rad_s: f64,
    }

    #[derive(Serialize)]
    struct FrameWire<'a> {
        t_ns: u64,
        id: u16,
        dlc: u8,
        data: &'a [u8],
    }

    #[derive(Serialize)]
    struct CanBatchWire<'a> {
        t_s: f64,
        cycle: u64,
        frames: &'a [FrameWire<'a>],
    }

    #[derive(Serialize)]
    struct LogWire<'a> {
        t_s: f64,
        cycle: u64,
        timestamp: Time,
        level: u8,
        message: &'a str,
        name: &'a str,
        file: &'a str,
        line: u32,
        kind: &'a str,
        detail: &'a str,
        values: &'a [f64],
    }

    #[test]
    fn structured_records_match_serde_json() {
        let mut r = Rng(42);
        for _ in 0..500 {
            let t_ns = r.next() >> (r.next() % 64);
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
            let [qx, qy, qz, qw] = body_quaternion(p.theta_rad, p.pitch_rad);
            let wire = PoseWire {
                t_s: ns_to_s(t_ns),
                cycle: p.cycle,
                timestamp: Time {
                    sec: t_ns / NS_PER_S,
                    nsec: t_ns % NS_PER_S,
                },
                frame_id: "odom",
                pose: FgPose {
                    position: V3 {
                        x: p.x_m,
                        y: p.y_m,
                        z: 0.0,
                    },
                    orientation: Q {
                        x: qx,
                        y: qy,
                        z: qz,
                        w: qw,
                    },
                },
                x_m: p.x_m,
                y_m: p.y_m,
                theta_rad: p.theta_rad,
                pitch_rad: p.pitch_rad,
                pitch_rate_rad_s: p.pitch_rate_rad_s,
                v_m_s: p.v_m_s,
                omega_rad_s: p.omega_rad_s,
            };
            assert_eq!(
                ours(|o| pose(o, &p)),
                serde_json::to_string(&wire).expect("serde")
            );

            let n = 1 + (r.next() % 12) as usize;
            let cycle = r.next();
            let frames: Vec<CanFrameRecord> = (0..n)
                .map(|_| {
                    let b = r.next().to_le_bytes();
                    let dlc = (r.next() % 16) as u8;
                    CanFrameRecord::new(cycle, r.next(), (r.next() & 0x7ff) as u16, dlc, &b)
                })
                .collect();
            let fw: Vec<FrameWire<'_>> = frames
                .iter()
                .map(|f| FrameWire {
                    t_ns: f.t_ns,
                    id: f.id,
                    dlc: f.dlc,
                    data: f.payload(),
                })
                .collect();
            let batch = CanBatchWire {
                t_s: ns_to_s(frames[0].t_ns),
                cycle,
                frames: &fw,
            };
            assert_eq!(
                ours(|o| can_batch(o, &frames)),
                serde_json::to_string(&batch).expect("serde")
            );
        }
    }

    #[test]
    fn texts_are_escaped_like_serde_json() {
        let texts = [
            "",
            "plain",
            "quote \" and backslash \\",
            "tab\tnewline\ncr\rbell\u{7}nul\u{0}esc\u{1b}\u{8}\u{c}del\u{7f}",
            "ünïcødé — 0x401 ✓",
        ];
        for (i, &message) in texts.iter().enumerate() {
            let detail = texts[(i + 2) % texts.len()];
            let kind = texts[(i + 3) % texts.len()];
            let values = [1.5, f64::NAN, -0.0][..i % 4].to_vec();
            let e = EventFields {
                t_ns: 12_345_678_901,
                cycle: i as u64,
                level: (i % 5 + 1) as u8,
                message,
                detail,
                kind,
                values: &values,
            };
            let full = if detail.is_empty() {
                message.to_string()
            } else {
                format!("{message}: {detail}")
            };
            let name = format!("rmp.{kind}");
            let wire = LogWire {
                t_s: ns_to_s(e.t_ns),
                cycle: e.cycle,
                timestamp: Time {
                    sec: 12,
                    nsec: 345_678_901,
                },
                level: e.level,
                message: &full,
                name: &name,
                file: "",
                line: 0,
                kind,
                detail,
                values: &values,
            };
            assert_eq!(
                ours(|o| event(o, &e)),
                serde_json::to_string(&wire).expect("serde")
            );

            let mut map = serde_json::Map::new();
            map.insert("t_s".into(), serde_json::json!(1.25));
            map.insert("cycle".into(), serde_json::json!(3));
            let names = [message, "x_ref_m"];
            let vals = [0.1, f64::NAN];
            let got = ours(|o| signals(o, 1_250_000_000, 3, names.into_iter().zip(vals)));
            let want = format!(
                "{{\"t_s\":1.25,\"cycle\":3,{}:0.1,\"x_ref_m\":null}}",
                serde_json::to_string(message).expect("serde")
            );
            assert_eq!(got, want);
        }
    }
}
