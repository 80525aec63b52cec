//! The robot in Foxglove's 3D panel: `/tf` (`foxglove.FrameTransforms`) and `/scene`
//! (`foxglove.SceneUpdate`), made from the records the loop already sends.
//!
//! Frames: `odom → base_link` (the axle midpoint, one wheel radius above the floor, turned by
//! the heading and pitched by the body's pitch), `base_link → left_wheel | right_wheel` (at
//! ±L on the axle, turned by the wheel's rolling angle d/r less the pitch, so a wheel turns
//! with the ground, not with the body). The scene draws the body as a box above the axle and
//! each wheel as a disc with a spoke, each entity locked to its frame, so one scene message
//! serves every later transform.
//!
//! The log writer and the live tap build these on the publisher thread from the typed pose and
//! status records ([`TfState::observe_record`]): the loop does no extra work.

use std::io::Write;

use super::schema::ODOM_FRAME_ID;

/// `/tf`.
pub const TOPIC_TF: &str = "/tf";
/// `/scene`.
pub const TOPIC_SCENE: &str = "/scene";
/// The body frame.
pub const BASE_FRAME_ID: &str = "base_link";
/// The left wheel's frame.
pub const LEFT_WHEEL_FRAME_ID: &str = "left_wheel";
/// The right wheel's frame.
pub const RIGHT_WHEEL_FRAME_ID: &str = "right_wheel";

/// What the 3D view needs of the robot's geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotGeometry {
    /// r, m.
    pub wheel_radius_m: f64,
    /// L, axle midpoint to each wheel, m.
    pub half_track_m: f64,
    /// Height of the drawn body above the axle, m (twice the centre-of-mass distance).
    pub body_height_m: f64,
}

impl RobotGeometry {
    /// From the robot's parameters.
    pub fn from_parameters(p: &rmp_model::Parameters) -> Self {
        Self {
            wheel_radius_m: p.wheel_radius_m,
            half_track_m: p.half_track_m,
            body_height_m: (2.0 * p.pendulum.com_distance_m.abs()).max(0.1),
        }
    }
}

impl Default for RobotGeometry {
    fn default() -> Self {
        Self::from_parameters(&rmp_model::Parameters::rmp100())
    }
}

/// One `/scene` a second of log time: a reader that seeks, or a live client that joins late,
/// finds one within a second.
pub const SCENE_INTERVAL_NS: u64 = 1_000_000_000;

/// When a sink's `/tf` and `/scene` are due: the latest pose and wheels ([`TfState`]) and the
/// last `/scene`'s time. The one decision the log writer and the live tap share.
#[derive(Debug, Clone)]
pub struct Robot3d {
    /// The robot drawn.
    pub geometry: RobotGeometry,
    /// The latest pose and wheel displacements.
    pub state: TfState,
    last_scene_ns: Option<u64>,
}

impl Robot3d {
    /// Nothing seen yet: the first pose makes a `/tf` and a `/scene`.
    pub fn new(geometry: RobotGeometry) -> Self {
        Self {
            geometry,
            state: TfState::default(),
            last_scene_ns: None,
        }
    }

    /// Takes a pose or status record. For a pose that makes a transform: `Some(scene_due)`,
    /// whether a `/scene` is due as well (one a [`SCENE_INTERVAL_NS`] of log time); else None.
    pub fn observe(&mut self, record: &crate::LogRecord) -> Option<bool> {
        if !self.state.observe_record(record) {
            return None;
        }
        let t_ns = record.t_ns();
        let due = self
            .last_scene_ns
            .is_none_or(|t| t_ns >= t.saturating_add(SCENE_INTERVAL_NS));
        if due {
            self.last_scene_ns = Some(t_ns);
        }
        Some(due)
    }
}

/// The latest pose and wheel displacements seen.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TfState {
    x_m: f64,
    y_m: f64,
    theta_rad: f64,
    pitch_rad: f64,
    left_wheel_m: f64,
    right_wheel_m: f64,
    have_pose: bool,
}

impl TfState {
    /// Takes the fields it needs from a pose or status record (a non-finite value is not
    /// taken). Returns true for a pose whose four fields are finite (a transform is due).
    pub fn observe_record(&mut self, record: &crate::LogRecord) -> bool {
        match record {
            crate::LogRecord::Pose(p) => {
                let v = [p.x_m, p.y_m, p.theta_rad, p.pitch_rad];
                if v.iter().all(|x| x.is_finite()) {
                    [self.x_m, self.y_m, self.theta_rad, self.pitch_rad] = v;
                    self.have_pose = true;
                    return true;
                }
                false
            }
            crate::LogRecord::Status(s) => {
                if s.left_wheel_m.is_finite() {
                    self.left_wheel_m = s.left_wheel_m;
                }
                if s.right_wheel_m.is_finite() {
                    self.right_wheel_m = s.right_wheel_m;
                }
                false
            }
            _ => false,
        }
    }

    /// A pose has been seen.
    pub fn has_pose(&self) -> bool {
        self.have_pose
    }

    /// The three transforms of `/tf`: `odom → base_link`, `base_link → left_wheel`,
    /// `base_link → right_wheel`.
    pub fn frames(&self, g: &RobotGeometry) -> [Transform; 3] {
        let body = super::json::body_quaternion(self.theta_rad, self.pitch_rad);
        let r = g.wheel_radius_m.max(1e-6);
        let wheel = |d: f64| {
            let a = 0.5 * (d / r - self.pitch_rad);
            [0.0, a.sin(), 0.0, a.cos()]
        };
        [
            Transform {
                parent: ODOM_FRAME_ID,
                child: BASE_FRAME_ID,
                translation: [self.x_m, self.y_m, g.wheel_radius_m],
                rotation: body,
            },
            Transform {
                parent: BASE_FRAME_ID,
                child: LEFT_WHEEL_FRAME_ID,
                translation: [0.0, g.half_track_m, 0.0],
                rotation: wheel(self.left_wheel_m),
            },
            Transform {
                parent: BASE_FRAME_ID,
                child: RIGHT_WHEEL_FRAME_ID,
                translation: [0.0, -g.half_track_m, 0.0],
                rotation: wheel(self.right_wheel_m),
            },
        ]
    }

    /// The `/tf` message at `t_ns` into `out` (cleared first).
    pub fn transforms(&self, g: &RobotGeometry, t_ns: u64, out: &mut Vec<u8>) {
        out.clear();
        out.extend_from_slice(b"{\"transforms\":[");
        for (i, tr) in self.frames(g).iter().enumerate() {
            if i > 0 {
                out.push(b',');
            }
            transform(out, t_ns, tr.parent, tr.child, tr.translation, tr.rotation);
        }
        out.extend_from_slice(b"]}");
    }
}

/// One transform of `/tf` (a `foxglove.FrameTransform` without its timestamp).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    /// Parent frame id.
    pub parent: &'static str,
    /// Child frame id.
    pub child: &'static str,
    /// Translation of the child frame in the parent, m.
    pub translation: [f64; 3],
    /// Rotation, `(x, y, z, w)`.
    pub rotation: [f64; 4],
}

fn num(out: &mut Vec<u8>, v: f64) {
    if v.is_finite() {
        let _ = write!(out, "{v}");
    } else {
        out.extend_from_slice(b"0");
    }
}

fn time(out: &mut Vec<u8>, t_ns: u64) {
    let _ = write!(
        out,
        "{{\"sec\":{},\"nsec\":{}}}",
        t_ns / 1_000_000_000,
        t_ns % 1_000_000_000
    );
}

fn vec3(out: &mut Vec<u8>, v: [f64; 3]) {
    out.extend_from_slice(b"{\"x\":");
    num(out, v[0]);
    out.extend_from_slice(b",\"y\":");
    num(out, v[1]);
    out.extend_from_slice(b",\"z\":");
    num(out, v[2]);
    out.push(b'}');
}

fn quat(out: &mut Vec<u8>, q: [f64; 4]) {
    out.extend_from_slice(b"{\"x\":");
    num(out, q[0]);
    out.extend_from_slice(b",\"y\":");
    num(out, q[1]);
    out.extend_from_slice(b",\"z\":");
    num(out, q[2]);
    out.extend_from_slice(b",\"w\":");
    num(out, q[3]);
    out.push(b'}');
}

fn transform(
    out: &mut Vec<u8>,
    t_ns: u64,
    parent: &str,
    child: &str,
    translation: [f64; 3],
    rotation: [f64; 4],
) {
    out.extend_from_slice(b"{\"timestamp\":");
    time(out, t_ns);
    let _ = write!(
        out,
        ",\"parent_frame_id\":\"{parent}\",\"child_frame_id\":\"{child}\",\"translation\":"
    );
    vec3(out, translation);
    out.extend_from_slice(b",\"rotation\":");
    quat(out, rotation);
    out.push(b'}');
}

fn pose(out: &mut Vec<u8>, position: [f64; 3], orientation: [f64; 4]) {
    out.extend_from_slice(b"{\"position\":");
    vec3(out, position);
    out.extend_from_slice(b",\"orientation\":");
    quat(out, orientation);
    out.push(b'}');
}

fn color(out: &mut Vec<u8>, c: [f64; 4]) {
    let _ = write!(
        out,
        "{{\"r\":{},\"g\":{},\"b\":{},\"a\":{}}}",
        c[0], c[1], c[2], c[3]
    );
}

/// The identity rotation `(x, y, z, w)`.
pub const NO_ROTATION: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

/// A box: centre, size, colour (RGBA).
pub type Cube = ([f64; 3], [f64; 3], [f64; 4]);
/// A cylinder: centre, orientation, size, colour (RGBA).
pub type Cylinder = ([f64; 3], [f64; 4], [f64; 3], [f64; 4]);

/// One entity of `/scene` (a `foxglove.SceneEntity` locked to its frame, living forever).
#[derive(Debug, Clone, PartialEq)]
pub struct Entity {
    /// The frame it is drawn in.
    pub frame: &'static str,
    /// Entity id.
    pub id: &'static str,
    /// Its boxes.
    pub cubes: arrayvec::ArrayVec<Cube, 2>,
    /// Its cylinders.
    pub cylinders: arrayvec::ArrayVec<Cylinder, 1>,
}

/// The entities of `/scene`: the body and both wheels.
pub fn scene_entities(g: &RobotGeometry) -> [Entity; 3] {
    let r = g.wheel_radius_m;
    let h = g.body_height_m;
    let track = 2.0 * g.half_track_m;
    // A cylinder's axis is its z: turn it onto the axle (y) with −90° about x.
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let axle = [-s, 0.0, 0.0, s];
    let grey = [0.55, 0.57, 0.6, 1.0];
    let dark = [0.12, 0.12, 0.12, 1.0];
    let orange = [0.95, 0.55, 0.1, 1.0];
    let wheel = |frame, id| Entity {
        frame,
        id,
        // a spoke, so the wheel is seen turning
        cubes: [([0.0, 0.0, 0.5 * r], [0.03, 0.1, r], orange)]
            .into_iter()
            .collect(),
        cylinders: [([0.0, 0.0, 0.0], axle, [2.0 * r, 2.0 * r, 0.08], dark)]
            .into_iter()
            .collect(),
    };
    [
        Entity {
            frame: BASE_FRAME_ID,
            id: "body",
            // the base between the wheels, and the tower above it
            cubes: [
                ([0.0, 0.0, 0.0], [0.35, track - 0.12, 0.18], grey),
                ([0.0, 0.0, 0.5 * h + 0.09], [0.18, 0.3, h], grey),
            ]
            .into_iter()
            .collect(),
            cylinders: arrayvec::ArrayVec::new(),
        },
        wheel(LEFT_WHEEL_FRAME_ID, "left_wheel"),
        wheel(RIGHT_WHEEL_FRAME_ID, "right_wheel"),
    ]
}

/// An entity with cubes and cylinders, locked to `frame`.
fn entity(out: &mut Vec<u8>, t_ns: u64, e: &Entity) {
    out.extend_from_slice(b"{\"timestamp\":");
    time(out, t_ns);
    let _ = write!(
        out,
        ",\"frame_id\":\"{}\",\"id\":\"{}\",\"lifetime\":{{\"sec\":0,\"nsec\":0}},\"frame_locked\":true,\"metadata\":[],\"arrows\":[],\"cubes\":[",
        e.frame, e.id
    );
    for (i, (position, size, c)) in e.cubes.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        out.extend_from_slice(b"{\"pose\":");
        pose(out, *position, NO_ROTATION);
        out.extend_from_slice(b",\"size\":");
        vec3(out, *size);
        out.extend_from_slice(b",\"color\":");
        color(out, *c);
        out.push(b'}');
    }
    out.extend_from_slice(b"],\"spheres\":[],\"cylinders\":[");
    for (i, (position, orientation, size, c)) in e.cylinders.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        out.extend_from_slice(b"{\"pose\":");
        pose(out, *position, *orientation);
        out.extend_from_slice(b",\"size\":");
        vec3(out, *size);
        out.extend_from_slice(b",\"bottom_scale\":1,\"top_scale\":1,\"color\":");
        color(out, *c);
        out.push(b'}');
    }
    out.extend_from_slice(b"],\"lines\":[],\"triangles\":[],\"texts\":[],\"models\":[]}");
}

/// The `/scene` message at `t_ns` into `out` (cleared first): the body and both wheels.
pub fn scene(g: &RobotGeometry, t_ns: u64, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(b"{\"deletions\":[],\"entities\":[");
    for (i, e) in scene_entities(g).iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        entity(out, t_ns, e);
    }
    out.extend_from_slice(b"]}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn takes_pose_and_wheels_from_the_records() {
        use crate::record::{PoseRecord, StatusRecord};
        let mut s = TfState::default();
        let pose = PoseRecord {
            cycle: 100,
            t_ns: 1_000_000_000,
            x_m: 1.5,
            y_m: -2.0,
            theta_rad: 0.25,
            pitch_rad: -0.01,
            pitch_rate_rad_s: 0.0,
            v_m_s: 0.0,
            omega_rad_s: 0.0,
        };
        assert!(s.observe_record(&crate::LogRecord::Pose(pose)));
        let mut status = StatusRecord::zeroed(100, 1_000_000_000);
        (status.left_wheel_m, status.right_wheel_m) = (0.2, -0.2);
        assert!(!s.observe_record(&crate::LogRecord::Status(status)));
        // A pose without a finite position makes no transform and keeps the last one.
        let lost = PoseRecord {
            x_m: f64::NAN,
            ..pose
        };
        assert!(!s.observe_record(&crate::LogRecord::Pose(lost)));
        let g = RobotGeometry::default();
        let mut out = Vec::new();
        s.transforms(&g, 1_500_000_000, &mut out);
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        let t = &v["transforms"];
        assert_eq!(t[0]["parent_frame_id"], "odom");
        assert_eq!(t[0]["child_frame_id"], "base_link");
        assert_eq!(t[0]["translation"]["x"], 1.5);
        assert_eq!(t[0]["translation"]["z"], 0.2);
        assert_eq!(t[0]["timestamp"]["nsec"], 500_000_000);
        // left wheel: 0.2 m of rolling on r = 0.2 m is 1 rad, less the pitch, about y
        let q = &t[1]["rotation"];
        let a = 2.0 * q["y"].as_f64().unwrap().atan2(q["w"].as_f64().unwrap());
        assert!((a - (1.0 + 0.01)).abs() < 1e-12, "{a}");
        assert_eq!(t[2]["translation"]["y"], -0.234);
        scene(&g, 0, &mut out);
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["entities"].as_array().unwrap().len(), 3);
        assert_eq!(v["entities"][1]["frame_id"], "left_wheel");
    }
}
