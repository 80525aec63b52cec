//! The protobuf encoders of every channel, into a reused buffer (appending; nothing else is
//! allocated). Field numbers are those of [`super::descriptor::messages`]; the unit tests of
//! [`super::decode`] read every encoder's output back, and the Python test decodes real logs
//! with `protobuf` from the descriptors alone.

use super::descriptor::{FIRST_SIGNAL_FIELD, RMP_EXTENSION_FIELDS as X};
use super::pb;
use crate::json::body_quaternion;
use crate::record::{
    CanFrameRecord, CommandRecord, CommandSource, PoseRecord, SimTruthRecord, StatusRecord,
    TimingRecord,
};
use crate::schema::ODOM_FRAME_ID;
use crate::tf::{Entity, NO_ROTATION, Transform};

/// `cycle` (field 2) of rmp's own messages. Their time is the MCAP log time alone (field 1,
/// `t_s`, repeated it until 0.2.0: 9 bytes a message).
#[inline]
fn stamp(out: &mut Vec<u8>, cycle: u64) {
    pb::uint(out, 2, cycle);
}

/// `/rmp/status` (`rmp.Status`).
pub fn status(out: &mut Vec<u8>, s: &StatusRecord) {
    stamp(out, s.cycle);
    pb::double(out, 3, s.pitch_rad);
    pb::double(out, 4, s.pitch_rate_rad_s);
    pb::double(out, 5, s.roll_rad);
    pb::double(out, 6, s.roll_rate_rad_s);
    pb::double(out, 7, s.left_wheel_m_s);
    pb::double(out, 8, s.right_wheel_m_s);
    pb::double(out, 9, s.yaw_rate_rad_s);
    pb::uint(out, 10, s.servo_frames.into());
    pb::double(out, 11, s.left_wheel_m);
    pb::double(out, 12, s.right_wheel_m);
    pb::double(out, 13, s.fore_aft_m);
    pb::double(out, 14, s.yaw_rad);
    pb::double(out, 15, s.left_torque_nm);
    pb::double(out, 16, s.right_torque_nm);
    pb::uint(out, 17, s.operational_mode.into());
    pb::uint(out, 18, s.gain_schedule.into());
    pb::double(out, 19, s.ui_battery_v);
    pb::double(out, 20, s.base_battery_v);
    pb::double(out, 21, s.velocity_echo_m_s);
    pb::double(out, 22, s.turn_echo_rad_s);
    pb::uint(out, 23, s.cu_mode.into());
    pb::uint(out, 24, s.status_word1.into());
    pb::uint(out, 25, s.status_word2.into());
}

fn vec3(out: &mut Vec<u8>, field: u32, v: [f64; 3]) {
    pb::message(out, field, |o| {
        pb::double(o, 1, v[0]);
        pb::double(o, 2, v[1]);
        pb::double(o, 3, v[2]);
    });
}

fn quat(out: &mut Vec<u8>, field: u32, q: [f64; 4]) {
    pb::message(out, field, |o| {
        pb::double(o, 1, q[0]);
        pb::double(o, 2, q[1]);
        pb::double(o, 3, q[2]);
        pb::double(o, 4, q[3]);
    });
}

/// A `foxglove.Pose` field.
fn pose_of(out: &mut Vec<u8>, field: u32, position: [f64; 3], orientation: [f64; 4]) {
    pb::message(out, field, |o| {
        vec3(o, 1, position);
        quat(o, 2, orientation);
    });
}

/// `/rmp/pose`: a `foxglove.PoseInFrame` with the planar estimate alongside (fields from
/// [`X`](super::descriptor::RMP_EXTENSION_FIELDS) on, which a reader with Foxglove's own
/// descriptor skips).
pub fn pose(out: &mut Vec<u8>, p: &PoseRecord) {
    pb::time(out, 1, p.t_ns);
    pb::string(out, 2, ODOM_FRAME_ID);
    pose_of(
        out,
        3,
        [p.x_m, p.y_m, 0.0],
        body_quaternion(p.theta_rad, p.pitch_rad),
    );
    pb::uint(out, X + 1, p.cycle);
    pb::double(out, X + 2, p.x_m);
    pb::double(out, X + 3, p.y_m);
    pb::double(out, X + 4, p.theta_rad);
    pb::double(out, X + 5, p.pitch_rad);
    pb::double(out, X + 6, p.pitch_rate_rad_s);
    pb::double(out, X + 7, p.v_m_s);
    pb::double(out, X + 8, p.omega_rad_s);
}

/// The `rmp.Command.Source` number.
pub fn source_number(s: CommandSource) -> u64 {
    match s {
        CommandSource::Controller => 0,
        CommandSource::Hold => 1,
        CommandSource::Zero => 2,
        CommandSource::Ramp => 3,
    }
}

/// `/rmp/command` (`rmp.Command`).
pub fn command(out: &mut Vec<u8>, c: &CommandRecord) {
    stamp(out, c.cycle);
    pb::double(out, 3, c.v_cmd_m_s);
    pb::double(out, 4, c.omega_cmd_rad_s);
    pb::double(out, 5, c.v_ctrl_m_s);
    pb::double(out, 6, c.omega_ctrl_rad_s);
    pb::int32(out, 7, c.velocity_counts.into());
    pb::int32(out, 8, c.turn_counts.into());
    pb::uint(out, 9, c.config_id.into());
    pb::uint(out, 10, c.config_value.into());
    pb::uint(out, 11, source_number(c.source));
}

/// `/executor/timing` (`rmp.ExecutorTiming`).
pub fn timing(out: &mut Vec<u8>, t: &TimingRecord) {
    stamp(out, t.cycle);
    pb::double(out, 3, t.period_s);
    pb::double(out, 4, t.wake_jitter_s);
    pb::double(out, 5, t.compute_s);
    pb::double(out, 6, t.latency_s);
    pb::double(out, 7, t.status_age_s);
    pb::uint(out, 8, t.overruns);
    pb::uint(out, 9, t.missed_cycles);
}

/// `/sim/truth` (`rmp.SimTruth`).
pub fn sim_truth(out: &mut Vec<u8>, s: &SimTruthRecord) {
    stamp(out, s.cycle);
    pb::double(out, 3, s.x_m);
    pb::double(out, 4, s.y_m);
    pb::double(out, 5, s.theta_rad);
    pb::double(out, 6, s.pitch_rad);
    pb::double(out, 7, s.pitch_rate_rad_s);
    pb::double(out, 8, s.v_m_s);
    pb::double(out, 9, s.omega_rad_s);
}

/// The start of a `/can/*` message (`rmp.CanFrames`): its `cycle`. Frames follow with
/// [`can_frame`], each appended as it comes (a protobuf message is the concatenation of its
/// fields, so there is nothing to close).
pub fn can_batch_open(out: &mut Vec<u8>, cycle: u64) {
    stamp(out, cycle);
}

/// One frame of a `/can/*` message logged at `message_t_ns` (its `frames` field, an
/// `rmp.CanFrame`): the frame's time as its offset from the message's (0, not written, for a
/// frame of the message's own time; a full stamp took 6 bytes a frame).
pub fn can_frame(out: &mut Vec<u8>, f: &CanFrameRecord, message_t_ns: u64) {
    pb::message(out, 3, |o| {
        pb::sint64(o, 1, f.t_ns.wrapping_sub(message_t_ns) as i64);
        pb::uint(o, 2, f.id.into());
        pb::uint(o, 3, f.dlc.into());
        pb::bytes(o, 4, f.payload());
    });
}

/// `/control/<controller>`: `cycle`, then each signal as the field its name has in
/// `names` (the channel's message, [`super::descriptor::control_message`]). Returns false
/// (with `out` holding a partial message) when a signal's name is not in `names`: the channel
/// needs a new schema.
pub fn signals<'a>(
    out: &mut Vec<u8>,
    cycle: u64,
    names: &[&str],
    signals: impl Iterator<Item = (&'a str, f64)>,
) -> bool {
    stamp(out, cycle);
    for (k, (name, value)) in signals.enumerate() {
        // Signals come in the same order every cycle: try the same position first.
        let at = match names.get(k) {
            Some(n) if core::ptr::eq(*n, name) || *n == name => k,
            _ => match names.iter().position(|n| *n == name) {
                Some(i) => i,
                None => return false,
            },
        };
        // A signal's field number is its position from FIRST_SIGNAL_FIELD; NaN and -0.0 are
        // written, +0.0 is the default.
        pb::double(out, FIRST_SIGNAL_FIELD + at as u32, value);
    }
    true
}

/// The fields of one `/events` message.
pub use crate::json::EventFields;

/// `/events`: a `foxglove.Log` (message = "message[: detail]", name = `rmp.<kind>`) with
/// `cycle`, `kind`, `detail` and `values` alongside (fields from
/// [`X`](super::descriptor::RMP_EXTENSION_FIELDS)). Texts are cut to
/// [`crate::json::MAX_TEXT_BYTES`] at a character boundary, as in the JSON.
pub fn event(out: &mut Vec<u8>, e: &EventFields<'_>) {
    let cut = |s: &'_ str| -> usize {
        let mut n = s.len().min(crate::json::MAX_TEXT_BYTES);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        n
    };
    let (message, detail, kind) = (
        &e.message[..cut(e.message)],
        &e.detail[..cut(e.detail)],
        &e.kind[..cut(e.kind)],
    );
    pb::time(out, 1, e.t_ns);
    pb::uint(out, 2, e.level.into());
    if detail.is_empty() {
        pb::string(out, 3, message);
    } else {
        pb::string_parts(out, 3, &[message, ": ", detail]);
    }
    pb::string_parts(out, 4, &["rmp.", kind]);
    pb::uint(out, X + 1, e.cycle);
    pb::string(out, X + 2, kind);
    pb::string(out, X + 3, detail);
    pb::packed_doubles(out, X + 4, e.values);
}

/// `/log/stats` (`rmp.LogStats`).
pub fn log_stats(out: &mut Vec<u8>, s: &crate::writer::LogStats, flushes: u64) {
    pb::uint(out, 2, s.sent);
    pb::uint(out, 3, s.dropped);
    pb::uint(out, 4, s.written);
    pb::uint(out, 5, flushes);
}

/// `/tf` (`foxglove.FrameTransforms`) at `t_ns`.
pub fn frame_transforms(out: &mut Vec<u8>, t_ns: u64, frames: &[Transform]) {
    for tr in frames {
        pb::message(out, 1, |o| {
            pb::time(o, 1, t_ns);
            pb::string(o, 2, tr.parent);
            pb::string(o, 3, tr.child);
            // As in the JSON: a non-finite pose (none yet) draws at the origin.
            vec3(o, 4, tr.translation.map(finite));
            quat(o, 5, tr.rotation.map(finite));
        });
    }
}

fn finite(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

fn color(out: &mut Vec<u8>, field: u32, c: [f64; 4]) {
    pb::message(out, field, |o| {
        pb::double(o, 1, c[0]);
        pb::double(o, 2, c[1]);
        pb::double(o, 3, c[2]);
        pb::double(o, 4, c[3]);
    });
}

/// `/scene` (`foxglove.SceneUpdate`) at `t_ns`: the entities, each locked to its frame and
/// living until replaced (lifetime 0).
pub fn scene_update(out: &mut Vec<u8>, t_ns: u64, entities: &[Entity]) {
    for e in entities {
        pb::message(out, 2, |o| {
            pb::time(o, 1, t_ns);
            pb::string(o, 2, e.frame);
            pb::string(o, 3, e.id);
            pb::time(o, 4, 0);
            pb::boolean(o, 5, true);
            for (position, size, c) in &e.cubes {
                pb::message(o, 8, |o| {
                    pose_of(o, 1, *position, NO_ROTATION);
                    vec3(o, 2, *size);
                    color(o, 3, *c);
                });
            }
            for (position, orientation, size, c) in &e.cylinders {
                pb::message(o, 10, |o| {
                    pose_of(o, 1, *position, *orientation);
                    vec3(o, 2, *size);
                    pb::double(o, 3, 1.0);
                    pb::double(o, 4, 1.0);
                    color(o, 5, *c);
                });
            }
        });
    }
}
