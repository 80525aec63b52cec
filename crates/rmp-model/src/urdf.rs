//! A URDF of the robot built from its [`Parameters`]: what rviz2's RobotModel display draws
//! and what `rmp run --ros2` publishes on `/robot_description` (`rmp urdf` prints it).
//!
//! # Links, joints and frames
//!
//! The names agree with what rmp-ros2 publishes: `/tf` carries `odom → base_link` (planar, on
//! the floor) and `base_link → left_wheel | right_wheel`; `/joint_states` carries the two
//! wheel joints.
//!
//! | element | name | what |
//! |---|---|---|
//! | link | `base_link` (`[ros2] base_frame`) | the floor point under the axle midpoint, level, x forward, z up (REP 103/105); carries the pendulum body: its inertial, the powerbase and tower visuals, the front and rear supports |
//! | link | `left_wheel`, `right_wheel` | each wheel, its origin on the axle at `(0, ±L, r)` |
//! | joint | `left_wheel_joint`, `right_wheel_joint` | `continuous`, parent `base_link`, axis `+y` (positive rolls the robot forward): the angles of `/joint_states` |
//!
//! The supports are visuals and collisions of `base_link` (named `front_support`,
//! `rear_support`), not links: a fixed link would need a `/tf_static` that no one publishes
//! when rmp runs without robot_state_publisher.
//!
//! # Inertials (which parameter gives which number)
//!
//! | URDF | value |
//! |---|---|
//! | `base_link` mass | `pendulum.mass_kg` (`m_p`) |
//! | `base_link` inertial origin | `(0, 0, wheel_radius_m + pendulum.com_distance_m)` (`r + l_p`: the centre of mass above the floor, upright) |
//! | `base_link` `ixx`, `iyy`, `izz` | `pendulum.inertia_x_kg_m2`, `inertia_y_kg_m2`, `inertia_z_kg_m2` (about the centre of mass; see below) |
//! | wheel mass | `left_wheel.mass_kg` / `right_wheel.mass_kg` |
//! | wheel inertial origin | the wheel's centre (its link origin) |
//! | wheel `iyy` (spin) | `*.inertia_spin_kg_m2` |
//! | wheel `ixx`, `izz` (diameters) | `*.inertia_diametral_kg_m2` |
//!
//! Products of inertia are 0 (the model's axes are principal). Visual sizes other than `r`,
//! `L` and `l_p` are drawn, not measured (the thesis gives none): the same shapes as the
//! Foxglove scene (`rmp-log::tf`).
//!
//! # Difference from the parameters: a physical inertia
//! A rigid body's principal moments obey the triangle inequality (`I_x + I_y ≥ I_z` and its
//! permutations). Table 4.2's pendulum does not (`I_px = 0`, `I_py = 3.5920`, `I_pz = 1.8394`),
//! and URDF consumers (Gazebo, rviz2's inertia display, physics engines) reject or mis-draw
//! such a body. The URDF therefore clamps the roll moment `I_px`, the one the planar model
//! depends on least, into `[|I_py − I_pz|, I_py + I_pz]` (1.7526 kg·m² for the RMP-100) and
//! says so in an XML comment; a wheel whose spin moment exceeds twice its diametral one gets
//! the diametral moment raised to half the spin moment. Every other number is the parameter's,
//! printed with Rust's shortest round-trip formatting, so a parser reads back the same `f64`.

use std::fmt::Write;

use crate::Parameters;
use crate::params::WheelParameters;

/// The base link's default name (`[ros2] base_frame`).
pub const BASE_LINK: &str = "base_link";
/// The left wheel's link (and `/tf` frame).
pub const LEFT_WHEEL_LINK: &str = "left_wheel";
/// The right wheel's link (and `/tf` frame).
pub const RIGHT_WHEEL_LINK: &str = "right_wheel";
/// The left wheel's joint, as in `/joint_states`.
pub const LEFT_WHEEL_JOINT: &str = "left_wheel_joint";
/// The right wheel's joint, as in `/joint_states`.
pub const RIGHT_WHEEL_JOINT: &str = "right_wheel_joint";
/// Drawn width of a wheel, m.
pub const WHEEL_WIDTH_M: f64 = 0.08;
/// Radius of the drawn support caster, m.
pub const SUPPORT_RADIUS_M: f64 = 0.03;
/// Half the fore/aft depth of the drawn powerbase, m.
const POWERBASE_HALF_DEPTH_M: f64 = 0.175;

/// Which wheel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// At `+L`.
    Left,
    /// At `−L`.
    Right,
}

/// What the URDF needs besides the parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrdfOptions<'a> {
    /// The `<robot name>`.
    pub robot_name: &'a str,
    /// The base link's name (`[ros2] base_frame`, default `base_link`).
    pub base_link: &'a str,
    /// Pitch at which the body rests on its front support, rad (> 0; the simulator's
    /// `[sim.support] front_pitch_rad`, default 0.26).
    pub front_support_pitch_rad: f64,
    /// Pitch at which it rests on its rear support, rad (< 0; default −0.26).
    pub rear_support_pitch_rad: f64,
}

impl Default for UrdfOptions<'_> {
    fn default() -> Self {
        Self {
            robot_name: "segway_rmp100",
            base_link: BASE_LINK,
            front_support_pitch_rad: 0.26,
            rear_support_pitch_rad: -0.26,
        }
    }
}

/// A link's mass properties as the URDF states them (principal axes along the link's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertial {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass in the link frame, m.
    pub com_m: [f64; 3],
    /// `ixx`, `iyy`, `izz` about the centre of mass, kg·m².
    pub inertia_kg_m2: [f64; 3],
}

/// Clamps `a` into the range the triangle inequality allows with `b` and `c`.
fn triangle_clamp(a: f64, b: f64, c: f64) -> f64 {
    a.clamp((b - c).abs(), b + c)
}

/// The pendulum body on `base_link` (see the module docs for the clamped roll moment).
pub fn body_inertial(p: &Parameters) -> Inertial {
    let b = &p.pendulum;
    Inertial {
        mass_kg: b.mass_kg,
        com_m: [0.0, 0.0, p.wheel_radius_m + b.com_distance_m],
        inertia_kg_m2: [
            triangle_clamp(b.inertia_x_kg_m2, b.inertia_y_kg_m2, b.inertia_z_kg_m2),
            b.inertia_y_kg_m2,
            b.inertia_z_kg_m2,
        ],
    }
}

fn wheel(p: &Parameters, side: Side) -> &WheelParameters {
    match side {
        Side::Left => &p.left_wheel,
        Side::Right => &p.right_wheel,
    }
}

/// One wheel in its link frame.
pub fn wheel_inertial(p: &Parameters, side: Side) -> Inertial {
    let w = wheel(p, side);
    let diametral = w.inertia_diametral_kg_m2.max(0.5 * w.inertia_spin_kg_m2);
    Inertial {
        mass_kg: w.mass_kg,
        com_m: [0.0; 3],
        inertia_kg_m2: [diametral, w.inertia_spin_kg_m2, diametral],
    }
}

/// The wheel joint's origin in `base_link`, m: on the axle, `r` above the floor, at `±L`.
pub fn wheel_origin_m(p: &Parameters, side: Side) -> [f64; 3] {
    let y = match side {
        Side::Left => p.half_track_m,
        Side::Right => -p.half_track_m,
    };
    [0.0, y, p.wheel_radius_m]
}

/// Centre of a support caster in `base_link` (upright), m: ahead of (`pitch_rad > 0`) or
/// behind the powerbase, low enough that the caster touches the floor when the body is
/// pitched by `pitch_rad` about the axle.
pub fn support_centre_m(p: &Parameters, pitch_rad: f64) -> [f64; 3] {
    let x = (POWERBASE_HALF_DEPTH_M + SUPPORT_RADIUS_M).copysign(pitch_rad);
    let a = pitch_rad.abs().clamp(1e-3, 1.5);
    // Floor height of a body point (x, z) about the axle at pitch α: z cos α − x sin α.
    let z_axle = ((x.abs() * a.sin()) - (p.wheel_radius_m - SUPPORT_RADIUS_M)) / a.cos();
    [x, 0.0, p.wheel_radius_m + z_axle]
}

/// `s` with the five XML special characters escaped (attribute values and comments).
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

fn xyz(v: [f64; 3]) -> String {
    std::format!("{} {} {}", v[0], v[1], v[2])
}

fn inertial_xml(out: &mut String, i: &Inertial) {
    let [ixx, iyy, izz] = i.inertia_kg_m2;
    // Writing into a String cannot fail.
    let _ = write!(
        out,
        "    <inertial>\n      <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n      <mass value=\"{}\"/>\n      \
         <inertia ixx=\"{ixx}\" ixy=\"0\" ixz=\"0\" iyy=\"{iyy}\" iyz=\"0\" izz=\"{izz}\"/>\n    </inertial>\n",
        xyz(i.com_m),
        i.mass_kg,
    );
}

fn box_xml(out: &mut String, name: &str, centre: [f64; 3], size: [f64; 3], material: &str) {
    for tag in ["visual", "collision"] {
        let _ = write!(
            out,
            "    <{tag} name=\"{name}\">\n      <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n      \
             <geometry><box size=\"{}\"/></geometry>\n",
            xyz(centre),
            xyz(size),
        );
        if tag == "visual" {
            let _ = writeln!(out, "      <material name=\"{material}\"/>");
        }
        let _ = writeln!(out, "    </{tag}>");
    }
}

fn sphere_xml(out: &mut String, name: &str, centre: [f64; 3], radius: f64) {
    for tag in ["visual", "collision"] {
        let _ = write!(
            out,
            "    <{tag} name=\"{name}\">\n      <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n      \
             <geometry><sphere radius=\"{radius}\"/></geometry>\n",
            xyz(centre),
        );
        if tag == "visual" {
            let _ = writeln!(out, "      <material name=\"dark\"/>");
        }
        let _ = writeln!(out, "    </{tag}>");
    }
}

fn base_link_xml(out: &mut String, p: &Parameters, o: &UrdfOptions<'_>) {
    let body = body_inertial(p);
    let _ = writeln!(out, "  <link name=\"{}\">", escape(o.base_link));
    if body.inertia_kg_m2[0] != p.pendulum.inertia_x_kg_m2 {
        let _ = writeln!(
            out,
            "    <!-- ixx: pendulum.inertia_x_kg_m2 = {} clamped to {} (the triangle inequality of a rigid body) -->",
            p.pendulum.inertia_x_kg_m2, body.inertia_kg_m2[0]
        );
    }
    inertial_xml(out, &body);
    let r = p.wheel_radius_m;
    let l = p.half_track_m;
    let h = (2.0 * p.pendulum.com_distance_m.abs()).max(0.1);
    let track = (2.0 * l - WHEEL_WIDTH_M - 0.04).max(0.05);
    box_xml(
        out,
        "powerbase",
        [0.0, 0.0, r],
        [2.0 * POWERBASE_HALF_DEPTH_M, track, 0.18],
        "grey",
    );
    box_xml(
        out,
        "pendulum",
        [0.0, 0.0, r + 0.09 + 0.5 * h],
        [0.18, 0.3, h],
        "grey",
    );
    let front = support_centre_m(p, o.front_support_pitch_rad);
    let rear = support_centre_m(p, o.rear_support_pitch_rad);
    sphere_xml(out, "front_support", front, SUPPORT_RADIUS_M);
    sphere_xml(out, "rear_support", rear, SUPPORT_RADIUS_M);
    let _ = writeln!(out, "  </link>");
}

fn wheel_xml(out: &mut String, p: &Parameters, o: &UrdfOptions<'_>, side: Side) {
    let (link, joint) = match side {
        Side::Left => (LEFT_WHEEL_LINK, LEFT_WHEEL_JOINT),
        Side::Right => (RIGHT_WHEEL_LINK, RIGHT_WHEEL_JOINT),
    };
    let w = wheel(p, side);
    let i = wheel_inertial(p, side);
    let _ = writeln!(out, "  <link name=\"{link}\">");
    if i.inertia_kg_m2[0] != w.inertia_diametral_kg_m2 {
        let _ = writeln!(
            out,
            "    <!-- ixx, izz: inertia_diametral_kg_m2 = {} raised to {} (half the spin moment: the triangle inequality) -->",
            w.inertia_diametral_kg_m2, i.inertia_kg_m2[0]
        );
    }
    inertial_xml(out, &i);
    // A URDF cylinder's axis is its z; rolled by π/2 about x it lies along the axle (y).
    for tag in ["visual", "collision"] {
        let _ = write!(
            out,
            "    <{tag} name=\"{link}\">\n      <origin xyz=\"0 0 0\" rpy=\"{} 0 0\"/>\n      \
             <geometry><cylinder radius=\"{}\" length=\"{WHEEL_WIDTH_M}\"/></geometry>\n",
            core::f64::consts::FRAC_PI_2,
            p.wheel_radius_m,
        );
        if tag == "visual" {
            let _ = writeln!(out, "      <material name=\"dark\"/>");
        }
        let _ = writeln!(out, "    </{tag}>");
    }
    let _ = writeln!(out, "  </link>");
    let _ = write!(
        out,
        "  <joint name=\"{joint}\" type=\"continuous\">\n    <parent link=\"{}\"/>\n    \
         <child link=\"{link}\"/>\n    <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n    <axis xyz=\"0 1 0\"/>\n  </joint>\n",
        escape(o.base_link),
        xyz(wheel_origin_m(p, side)),
    );
}

/// The URDF document of a robot with parameters `p` (see the module docs).
pub fn urdf(p: &Parameters, o: &UrdfOptions<'_>) -> String {
    let mut out = String::with_capacity(6 * 1024);
    let _ = write!(
        out,
        "<?xml version=\"1.0\"?>\n<!-- Generated by rmp from its [robot] parameters (rmp urdf). -->\n\
         <robot name=\"{}\">\n  <material name=\"grey\"><color rgba=\"0.55 0.57 0.6 1\"/></material>\n  \
         <material name=\"dark\"><color rgba=\"0.12 0.12 0.12 1\"/></material>\n",
        escape(o.robot_name),
    );
    base_link_xml(&mut out, p, o);
    wheel_xml(&mut out, p, o, Side::Left);
    wheel_xml(&mut out, p, o, Side::Right);
    out.push_str("</robot>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A diagonal tensor positive semi-definite (Sylvester) with the three triangle
    /// inequalities, up to rounding (a clamp to `|b − c|` can leave `a + b` one ulp short of
    /// `c`; URDF consumers test with a tolerance too).
    fn physical(i: &Inertial) -> bool {
        let [a, b, c] = i.inertia_kg_m2;
        let tol = 1e-12 * (a + b + c);
        a >= 0.0 && b >= 0.0 && c >= 0.0 && a + b + tol >= c && b + c + tol >= a && a + c + tol >= b
    }

    #[test]
    fn rmp100_inertials_are_the_parameters_but_the_clamped_roll_moment() {
        let p = Parameters::rmp100();
        let b = body_inertial(&p);
        assert_eq!(b.mass_kg, 53.6825);
        assert_eq!(b.com_m, [0.0, 0.0, 0.2 + 0.1513]);
        assert!((b.inertia_kg_m2[0] - 1.7526).abs() < 1e-12, "{:?}", b);
        assert_eq!(&b.inertia_kg_m2[1..], &[3.5920, 1.8394]);
        assert!(
            b.inertia_kg_m2.iter().all(|&m| m > 0.0),
            "positive definite"
        );
        let w = wheel_inertial(&p, Side::Left);
        assert_eq!(
            (w.mass_kg, w.inertia_kg_m2),
            (2.35, [0.0282, 0.055, 0.0282])
        );
        assert_eq!(wheel_origin_m(&p, Side::Right), [0.0, -0.234, 0.2]);
    }

    #[test]
    fn document_names_agree_with_joint_states_and_escapes() {
        let o = UrdfOptions {
            robot_name: "a<b>&\"c'",
            ..UrdfOptions::default()
        };
        let x = urdf(&Parameters::rmp100(), &o);
        assert!(
            x.contains("<robot name=\"a&lt;b&gt;&amp;&quot;c&apos;\">"),
            "{x}"
        );
        for j in [LEFT_WHEEL_JOINT, RIGHT_WHEEL_JOINT] {
            assert!(x.contains(&std::format!("<joint name=\"{j}\" type=\"continuous\">")));
        }
        assert!(x.contains("<!-- ixx: pendulum.inertia_x_kg_m2 = 0 clamped to"));
        assert_eq!(x.matches("<link ").count(), 3);
    }

    #[test]
    fn supports_touch_the_floor_at_their_pitch() {
        let p = Parameters::rmp100();
        for a in [0.26, -0.26, 0.4] {
            let [x, _, z] = support_centre_m(&p, a);
            let (zc, r) = (z - p.wheel_radius_m, p.wheel_radius_m);
            // Height of the caster's centre above the floor at pitch a, less its radius.
            let lowest = r + zc * a.cos() - x * a.sin() - SUPPORT_RADIUS_M;
            assert!(lowest.abs() < 1e-12, "pitch {a}: {lowest}");
            assert!(
                z - SUPPORT_RADIUS_M > 0.0,
                "clear of the floor upright: {z}"
            );
        }
    }

    proptest! {
        #[test]
        fn inertials_are_physical_and_masses_sum(
            m in 1.0..100.0f64, lp in 0.0..0.5f64,
            ix in 0.0..5.0f64, iy in 0.0..5.0f64, iz in 0.0..5.0f64,
            mw in 0.0..5.0f64, spin in 0.0..0.2f64, diam in 0.0..0.2f64,
        ) {
            let mut p = Parameters::rmp100();
            p.pendulum.mass_kg = m;
            p.pendulum.com_distance_m = lp;
            p.pendulum.inertia_x_kg_m2 = ix;
            p.pendulum.inertia_y_kg_m2 = iy;
            p.pendulum.inertia_z_kg_m2 = iz;
            p.left_wheel = WheelParameters { mass_kg: mw, inertia_spin_kg_m2: spin, inertia_diametral_kg_m2: diam };
            let b = body_inertial(&p);
            let (l, r) = (wheel_inertial(&p, Side::Left), wheel_inertial(&p, Side::Right));
            for i in [&b, &l, &r] {
                prop_assert!(physical(i), "{:?}", i);
            }
            // Positive definite whenever the parameters leave room for it.
            if iy > 0.0 && iz > 0.0 && (iy - iz).abs() < ix && ix < iy + iz {
                prop_assert_eq!(b.inertia_kg_m2, [ix, iy, iz]);
            }
            if iy > 0.0 && iz > 0.0 && iy != iz {
                prop_assert!(b.inertia_kg_m2.iter().all(|&v| v > 0.0));
            }
            let total = b.mass_kg + l.mass_kg + r.mass_kg;
            let want = m + mw + p.right_wheel.mass_kg;
            prop_assert!((total - want).abs() <= 1e-12 * want);
            prop_assert_eq!(b.com_m[2], p.wheel_radius_m + lp);
            prop_assert_eq!(l.inertia_kg_m2[1], spin);
        }
    }
}
