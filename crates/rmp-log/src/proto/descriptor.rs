//! The `.proto` descriptors of the log's channels, as the serialized
//! `google.protobuf.FileDescriptorSet` an MCAP schema record of encoding `protobuf` carries.
//!
//! Each message type is described once, in [`messages`] (Foxglove's well-known schemas field for
//! field as Foxglove publishes them — MIT-licensed facts: names, numbers, types — and rmp's own
//! messages), and [`file_descriptor_set`] writes the set a schema needs: one file per message
//! (`foxglove/PoseInFrame.proto`, `rmp/Status.proto`, the well-known
//! `google/protobuf/timestamp.proto`), each after the files it imports, as `protoc
//! --include_imports` would. The per-controller `/control/<name>` message is made at run time
//! from the controller's signal names ([`control_message`]).

use super::pb;

/// A field's type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ty {
    /// `double`.
    Double,
    /// `uint64`.
    Uint64,
    /// `uint32`.
    Uint32,
    /// `int64`.
    Int64,
    /// `int32`.
    Int32,
    /// `sint64` (zigzag varint).
    Sint64,
    /// `fixed32`.
    Fixed32,
    /// `bool`.
    Bool,
    /// `string`.
    String,
    /// `bytes`.
    Bytes,
    /// A message, by full name (`foxglove.Pose`).
    Message(&'static str),
    /// An enum, by full name (`foxglove.Log.Level`).
    Enum(&'static str),
}

impl Ty {
    /// `FieldDescriptorProto.Type` number.
    fn number(self) -> u64 {
        match self {
            Ty::Double => 1,
            Ty::Int64 => 3,
            Ty::Uint64 => 4,
            Ty::Int32 => 5,
            Ty::Fixed32 => 7,
            Ty::Bool => 8,
            Ty::String => 9,
            Ty::Message(_) => 11,
            Ty::Bytes => 12,
            Ty::Uint32 => 13,
            Ty::Enum(_) => 14,
            Ty::Sint64 => 18,
        }
    }
}

/// One field of a message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    /// Field name (a protobuf identifier).
    pub name: String,
    /// Field number.
    pub number: u32,
    /// Type.
    pub ty: Ty,
    /// `repeated`.
    pub repeated: bool,
    /// The JSON name, when the name had to be changed into an identifier (a signal name that
    /// is not one): readers that know `json_name` show the original.
    pub json_name: Option<String>,
}

/// A message type.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Message {
    /// Full name, `package.Name`.
    pub full_name: String,
    /// Fields.
    pub fields: Vec<Field>,
    /// Enums declared inside the message: name and `(value name, number)` pairs.
    pub enums: Vec<(&'static str, &'static [(&'static str, i32)])>,
}

fn f(name: &str, number: u32, ty: Ty) -> Field {
    Field {
        name: name.to_string(),
        number,
        ty,
        repeated: false,
        json_name: None,
    }
}

fn rep(name: &str, number: u32, ty: Ty) -> Field {
    Field {
        repeated: true,
        ..f(name, number, ty)
    }
}

fn msg(full_name: &str, fields: Vec<Field>) -> Message {
    Message {
        full_name: full_name.to_string(),
        fields,
        enums: Vec::new(),
    }
}

/// Doubles numbered from `first`, in order.
fn doubles(first: u32, names: &[&str]) -> Vec<Field> {
    names
        .iter()
        .zip(first..)
        .map(|(n, k)| f(n, k, Ty::Double))
        .collect()
}

/// First field number of rmp's fields added to a Foxglove message (`/rmp/pose`, `/events`):
/// far above Foxglove's own, so a later Foxglove field cannot collide with them, and still a
/// two-byte key.
pub const RMP_EXTENSION_FIELDS: u32 = 1001;

const TIME: Ty = Ty::Message("google.protobuf.Timestamp");
const VEC3: Ty = Ty::Message("foxglove.Vector3");
const QUAT: Ty = Ty::Message("foxglove.Quaternion");
const POSE: Ty = Ty::Message("foxglove.Pose");
const COLOR: Ty = Ty::Message("foxglove.Color");
const POINT3: Ty = Ty::Message("foxglove.Point3");

/// Every message type with a fixed layout the log uses.
pub fn messages() -> Vec<Message> {
    use Ty::*;
    // A message's time is its MCAP log time (and its `timestamp`, where Foxglove's schema has
    // one): field 1, `t_s` until 0.2.0, is no longer written.
    let stamp = || vec![f("cycle", 2, Uint64)];
    let with = |mut a: Vec<Field>, b: Vec<Field>| {
        a.extend(b);
        a
    };
    let x = RMP_EXTENSION_FIELDS;
    let planar = [
        "x_m",
        "y_m",
        "theta_rad",
        "pitch_rad",
        "pitch_rate_rad_s",
        "v_m_s",
        "omega_rad_s",
    ];
    let mut log = msg(
        "foxglove.Log",
        vec![
            f("timestamp", 1, TIME),
            f("level", 2, Enum("foxglove.Log.Level")),
            f("message", 3, String),
            f("name", 4, String),
            f("file", 5, String),
            f("line", 6, Fixed32),
            f("cycle", x + 1, Uint64),
            f("kind", x + 2, String),
            f("detail", x + 3, String),
            rep("values", x + 4, Double),
        ],
    );
    log.enums.push((
        "Level",
        &[
            ("UNKNOWN", 0),
            ("DEBUG", 1),
            ("INFO", 2),
            ("WARNING", 3),
            ("ERROR", 4),
            ("FATAL", 5),
        ],
    ));
    let mut command = msg(
        "rmp.Command",
        with(
            stamp(),
            with(
                doubles(
                    3,
                    &[
                        "v_cmd_m_s",
                        "omega_cmd_rad_s",
                        "v_ctrl_m_s",
                        "omega_ctrl_rad_s",
                    ],
                ),
                vec![
                    f("velocity_counts", 7, Int32),
                    f("turn_counts", 8, Int32),
                    f("config_id", 9, Uint32),
                    f("config_value", 10, Uint32),
                    f("source", 11, Enum("rmp.Command.Source")),
                ],
            ),
        ),
    );
    // The JSON's strings as the value names (Foxglove and protobuf's JSON mapping show them).
    command.enums.push((
        "Source",
        &[("controller", 0), ("hold", 1), ("zero", 2), ("ramp", 3)],
    ));
    let mut line = msg(
        "foxglove.LinePrimitive",
        vec![
            f("type", 1, Enum("foxglove.LinePrimitive.Type")),
            f("pose", 2, POSE),
            f("thickness", 3, Double),
            f("scale_invariant", 4, Bool),
            rep("points", 5, POINT3),
            f("color", 6, COLOR),
            rep("colors", 7, COLOR),
            rep("indices", 8, Fixed32),
        ],
    );
    line.enums.push((
        "Type",
        &[("LINE_STRIP", 0), ("LINE_LOOP", 1), ("LINE_LIST", 2)],
    ));
    let mut deletion = msg(
        "foxglove.SceneEntityDeletion",
        vec![
            f("timestamp", 1, TIME),
            f("type", 2, Enum("foxglove.SceneEntityDeletion.Type")),
            f("id", 3, String),
        ],
    );
    deletion
        .enums
        .push(("Type", &[("MATCHING_ID", 0), ("ALL", 1)]));
    vec![
        msg(
            "google.protobuf.Timestamp",
            vec![f("seconds", 1, Int64), f("nanos", 2, Int32)],
        ),
        msg(
            "google.protobuf.Duration",
            vec![f("seconds", 1, Int64), f("nanos", 2, Int32)],
        ),
        msg("foxglove.Vector3", doubles(1, &["x", "y", "z"])),
        msg("foxglove.Point3", doubles(1, &["x", "y", "z"])),
        msg("foxglove.Quaternion", doubles(1, &["x", "y", "z", "w"])),
        msg("foxglove.Color", doubles(1, &["r", "g", "b", "a"])),
        msg(
            "foxglove.Pose",
            vec![f("position", 1, VEC3), f("orientation", 2, QUAT)],
        ),
        msg(
            "foxglove.PoseInFrame",
            with(
                vec![
                    f("timestamp", 1, TIME),
                    f("frame_id", 2, String),
                    f("pose", 3, POSE),
                    f("cycle", x + 1, Uint64),
                ],
                doubles(x + 2, &planar),
            ),
        ),
        log,
        msg(
            "foxglove.FrameTransform",
            vec![
                f("timestamp", 1, TIME),
                f("parent_frame_id", 2, String),
                f("child_frame_id", 3, String),
                f("translation", 4, VEC3),
                f("rotation", 5, QUAT),
            ],
        ),
        msg(
            "foxglove.FrameTransforms",
            vec![rep("transforms", 1, Message("foxglove.FrameTransform"))],
        ),
        msg(
            "foxglove.KeyValuePair",
            vec![f("key", 1, String), f("value", 2, String)],
        ),
        msg(
            "foxglove.ArrowPrimitive",
            with(
                vec![f("pose", 1, POSE)],
                with(
                    doubles(
                        2,
                        &[
                            "shaft_length",
                            "shaft_diameter",
                            "head_length",
                            "head_diameter",
                        ],
                    ),
                    vec![f("color", 6, COLOR)],
                ),
            ),
        ),
        msg(
            "foxglove.CubePrimitive",
            vec![f("pose", 1, POSE), f("size", 2, VEC3), f("color", 3, COLOR)],
        ),
        msg(
            "foxglove.SpherePrimitive",
            vec![f("pose", 1, POSE), f("size", 2, VEC3), f("color", 3, COLOR)],
        ),
        msg(
            "foxglove.CylinderPrimitive",
            vec![
                f("pose", 1, POSE),
                f("size", 2, VEC3),
                f("bottom_scale", 3, Double),
                f("top_scale", 4, Double),
                f("color", 5, COLOR),
            ],
        ),
        line,
        msg(
            "foxglove.TriangleListPrimitive",
            vec![
                f("pose", 1, POSE),
                rep("points", 2, POINT3),
                f("color", 3, COLOR),
                rep("colors", 4, COLOR),
                rep("indices", 5, Fixed32),
            ],
        ),
        msg(
            "foxglove.TextPrimitive",
            vec![
                f("pose", 1, POSE),
                f("billboard", 2, Bool),
                f("font_size", 3, Double),
                f("scale_invariant", 4, Bool),
                f("color", 5, COLOR),
                f("text", 6, String),
            ],
        ),
        msg(
            "foxglove.ModelPrimitive",
            vec![
                f("pose", 1, POSE),
                f("scale", 2, VEC3),
                f("color", 3, COLOR),
                f("override_color", 4, Bool),
                f("url", 5, String),
                f("media_type", 6, String),
                f("data", 7, Bytes),
            ],
        ),
        msg(
            "foxglove.SceneEntity",
            vec![
                f("timestamp", 1, TIME),
                f("frame_id", 2, String),
                f("id", 3, String),
                f("lifetime", 4, Message("google.protobuf.Duration")),
                f("frame_locked", 5, Bool),
                rep("metadata", 6, Message("foxglove.KeyValuePair")),
                rep("arrows", 7, Message("foxglove.ArrowPrimitive")),
                rep("cubes", 8, Message("foxglove.CubePrimitive")),
                rep("spheres", 9, Message("foxglove.SpherePrimitive")),
                rep("cylinders", 10, Message("foxglove.CylinderPrimitive")),
                rep("lines", 11, Message("foxglove.LinePrimitive")),
                rep("triangles", 12, Message("foxglove.TriangleListPrimitive")),
                rep("texts", 13, Message("foxglove.TextPrimitive")),
                rep("models", 14, Message("foxglove.ModelPrimitive")),
            ],
        ),
        deletion,
        msg(
            "foxglove.SceneUpdate",
            vec![
                rep("deletions", 1, Message("foxglove.SceneEntityDeletion")),
                rep("entities", 2, Message("foxglove.SceneEntity")),
            ],
        ),
        msg(
            "rmp.Status",
            with(
                stamp(),
                vec![
                    f("pitch_rad", 3, Double),
                    f("pitch_rate_rad_s", 4, Double),
                    f("roll_rad", 5, Double),
                    f("roll_rate_rad_s", 6, Double),
                    f("left_wheel_m_s", 7, Double),
                    f("right_wheel_m_s", 8, Double),
                    f("yaw_rate_rad_s", 9, Double),
                    f("servo_frames", 10, Uint32),
                    f("left_wheel_m", 11, Double),
                    f("right_wheel_m", 12, Double),
                    f("fore_aft_m", 13, Double),
                    f("yaw_rad", 14, Double),
                    f("left_torque_nm", 15, Double),
                    f("right_torque_nm", 16, Double),
                    f("operational_mode", 17, Uint32),
                    f("gain_schedule", 18, Uint32),
                    f("ui_battery_v", 19, Double),
                    f("base_battery_v", 20, Double),
                    f("velocity_echo_m_s", 21, Double),
                    f("turn_echo_rad_s", 22, Double),
                    f("cu_mode", 23, Uint32),
                    f("status_word1", 24, Uint32),
                    f("status_word2", 25, Uint32),
                ],
            ),
        ),
        command,
        msg(
            "rmp.ExecutorTiming",
            with(
                stamp(),
                with(
                    doubles(
                        3,
                        &[
                            "period_s",
                            "wake_jitter_s",
                            "compute_s",
                            "latency_s",
                            "status_age_s",
                        ],
                    ),
                    vec![f("overruns", 8, Uint64), f("missed_cycles", 9, Uint64)],
                ),
            ),
        ),
        msg("rmp.SimTruth", with(stamp(), doubles(3, &planar))),
        msg(
            "rmp.CanFrame",
            vec![
                // Receive (or send) time minus the message's log time, ns.
                f("dt_ns", 1, Sint64),
                f("id", 2, Uint32),
                f("dlc", 3, Uint32),
                f("data", 4, Bytes),
            ],
        ),
        msg(
            "rmp.CanFrames",
            with(stamp(), vec![rep("frames", 3, Message("rmp.CanFrame"))]),
        ),
        msg(
            "rmp.LogStats",
            vec![
                f("sent", 2, Uint64),
                f("dropped", 3, Uint64),
                f("written", 4, Uint64),
                f("flushes", 5, Uint64),
            ],
        ),
    ]
}

/// Package of the per-controller signal messages.
pub const CONTROL_PACKAGE: &str = "rmp.control";

/// `name` as a protobuf identifier: every character outside `[A-Za-z0-9_]` becomes `_`, and a
/// leading digit (or an empty name) gets a `_` in front.
pub fn identifier(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.starts_with(|c: char| c.is_ascii_digit()) {
        s.insert(0, '_');
    }
    s
}

/// First field number of the signals of a `/control/<name>` message (2 is `cycle`; 1 was
/// `t_s` until 0.2.0).
pub const FIRST_SIGNAL_FIELD: u32 = 3;

/// The `/control/<controller>` message: `cycle`, then one `double` per signal, numbered
/// from [`FIRST_SIGNAL_FIELD`] in the order given. A name that is not a protobuf identifier
/// (or that repeats one already taken) is made into one, with the name itself as its
/// `json_name`; `t_s` and `cycle` themselves are taken (`t_s` stays reserved).
pub fn control_message<'a>(
    controller: &str,
    signals: impl IntoIterator<Item = &'a str>,
) -> Message {
    let mut fields = vec![f("cycle", 2, Ty::Uint64)];
    for (name, number) in signals.into_iter().zip(FIRST_SIGNAL_FIELD..) {
        let mut id = identifier(name);
        while id == "t_s" || fields.iter().any(|x| x.name == id) {
            id.push('_');
        }
        let json_name = (id != name).then(|| name.to_string());
        fields.push(Field {
            json_name,
            ..f(&id, number, Ty::Double)
        });
    }
    msg(
        &format!("{CONTROL_PACKAGE}.{}", identifier(controller)),
        fields,
    )
}

/// The file a message is declared in: `foxglove/PoseInFrame.proto`, the well-known
/// `google/protobuf/timestamp.proto`.
fn file_name(full_name: &str) -> String {
    match full_name {
        "google.protobuf.Timestamp" => "google/protobuf/timestamp.proto".into(),
        "google.protobuf.Duration" => "google/protobuf/duration.proto".into(),
        _ => format!("{}.proto", full_name.replace('.', "/")),
    }
}

fn split(full_name: &str) -> (&str, &str) {
    full_name.rsplit_once('.').unwrap_or(("", full_name))
}

/// The message an enum's or nested name belongs to (`foxglove.Log.Level` → `foxglove.Log`).
fn owner<'a>(type_name: &'a str, all: &[&Message]) -> Option<&'a str> {
    if all.iter().any(|m| m.full_name == type_name) {
        return Some(type_name);
    }
    split(type_name).0.into()
}

/// The serialized `FileDescriptorSet` for the message `root` out of `known` (plus `extra`,
/// e.g. a control message): the root's file and, before it, every file it imports.
/// Returns None when `root` or a type it uses is not known.
pub fn file_descriptor_set(root: &Message, known: &[Message]) -> Option<Vec<u8>> {
    let all: Vec<&Message> = known.iter().chain(core::iter::once(root)).collect();
    let find = |name: &str| all.iter().rev().copied().find(|m| m.full_name == name);
    // Depth-first: dependencies first, each file once.
    let mut order: Vec<&Message> = Vec::new();
    fn visit<'m>(
        m: &'m Message,
        find: &dyn Fn(&str) -> Option<&'m Message>,
        all: &[&Message],
        order: &mut Vec<&'m Message>,
        depth: usize,
    ) -> Option<()> {
        if order.iter().any(|o| o.full_name == m.full_name) || depth > 32 {
            return Some(());
        }
        for fd in &m.fields {
            if let Ty::Message(t) | Ty::Enum(t) = fd.ty {
                let dep = owner(t, all)?;
                if dep != m.full_name {
                    visit(find(dep)?, find, all, order, depth + 1)?;
                }
            }
        }
        order.push(m);
        Some(())
    }
    visit(root, &find, &all, &mut order, 0)?;
    let mut out = Vec::new();
    for m in &order {
        pb::message(&mut out, 1, |o| file(o, m, &all));
    }
    Some(out)
}

/// One `FileDescriptorProto`.
fn file(out: &mut Vec<u8>, m: &Message, all: &[&Message]) {
    let (package, name) = split(&m.full_name);
    pb::string(out, 1, &file_name(&m.full_name));
    pb::string(out, 2, package);
    let mut deps: Vec<String> = Vec::new();
    for fd in &m.fields {
        if let Ty::Message(t) | Ty::Enum(t) = fd.ty
            && let Some(o) = owner(t, all).filter(|o| *o != m.full_name)
        {
            let d = file_name(o);
            if !deps.contains(&d) {
                deps.push(d);
            }
        }
    }
    for d in &deps {
        pb::string(out, 3, d);
    }
    pb::message(out, 4, |o| descriptor(o, name, m));
    pb::string(out, 12, "proto3");
}

/// One `DescriptorProto`.
fn descriptor(out: &mut Vec<u8>, name: &str, m: &Message) {
    pb::string(out, 1, name);
    for fd in &m.fields {
        pb::message(out, 2, |o| {
            pb::string(o, 1, &fd.name);
            pb::uint(o, 3, u64::from(fd.number));
            pb::uint(o, 4, if fd.repeated { 3 } else { 1 });
            pb::uint(o, 5, fd.ty.number());
            if let Ty::Message(t) | Ty::Enum(t) = fd.ty {
                pb::string_parts(o, 6, &[".", t]);
            }
            if let Some(j) = &fd.json_name {
                pb::string(o, 10, j);
            }
        });
    }
    for (enum_name, values) in &m.enums {
        pb::message(out, 4, |o| {
            pb::string(o, 1, enum_name);
            for (v, n) in values.iter() {
                pb::message(o, 2, |o| {
                    pb::string(o, 1, v);
                    pb::int32(o, 2, *n);
                });
            }
        });
    }
}

/// The known message called `full_name`.
pub fn known(full_name: &str) -> Option<Message> {
    messages().into_iter().find(|m| m.full_name == full_name)
}

/// The field names and numbers of the message `full_name` in a serialized
/// `FileDescriptorSet`, with the `json_name` where one is set (for reading `/control/*`
/// messages, whose fields are the controller's signals).
pub fn field_names(set: &[u8], full_name: &str) -> Result<Vec<(u32, String)>, pb::Malformed> {
    let (package, name) = split(full_name);
    for item in pb::fields(set) {
        let (k, file) = item?;
        if k != 1 {
            continue;
        }
        let mut pkg = "";
        let mut types = Vec::new();
        for item in pb::fields(file.bytes()) {
            match item? {
                (2, v) => pkg = core::str::from_utf8(v.bytes()).unwrap_or(""),
                (4, v) => types.push(v.bytes()),
                _ => {}
            }
        }
        if pkg != package {
            continue;
        }
        for t in types {
            let mut this = "";
            let mut fields = Vec::new();
            for item in pb::fields(t) {
                match item? {
                    (1, v) => this = core::str::from_utf8(v.bytes()).unwrap_or(""),
                    (2, v) => fields.push(v.bytes()),
                    _ => {}
                }
            }
            if this != name {
                continue;
            }
            let mut out = Vec::with_capacity(fields.len());
            for fd in fields {
                let (mut n, mut number, mut json) = (String::new(), 0u32, None);
                for item in pb::fields(fd) {
                    match item? {
                        (1, v) => n = String::from_utf8_lossy(v.bytes()).into_owned(),
                        (3, v) => number = v.u64() as u32,
                        (10, v) => json = Some(String::from_utf8_lossy(v.bytes()).into_owned()),
                        _ => {}
                    }
                }
                out.push((number, json.unwrap_or(n)));
            }
            return Ok(out);
        }
    }
    Ok(Vec::new())
}
