//! `rmp urdf` read back by independent URDF parsers: ROS's `urdf_parser_py` (PyPI
//! `urdf-parser-py`, in the venv `scripts/setup.sh` makes) for the links, the joints (names and
//! types as `/joint_states` and `/tf` use them) and every inertial against the `[robot]`
//! parameters, for the built-in robot and for a config that changes them; and urdfdom's
//! `check_urdf` (Debian's liburdfdom-tools, installed by the setup), the C++ parser that
//! robot_state_publisher and rviz2 load a description with.

use std::path::PathBuf;
use std::process::{Command, Output};

use rmp_model::Parameters;
use serde_json::Value;

/// Parses the URDF on stdin with urdf_parser_py and prints what it read, as JSON. Any warning
/// the parser prints (an unknown element or attribute) goes to stderr, and the test demands
/// none; lxml (the parser's XML layer) rejects a document that is not well-formed.
const READ: &str = r#"
import json, sys
from lxml import etree
from urdf_parser_py.urdf import URDF
text = sys.stdin.read()
etree.fromstring(text.encode())
robot = URDF.from_xml_string(text)
def origin(o):
    return {"xyz": list(o.xyz), "rpy": list(o.rpy)} if o is not None else None
links = {}
for l in robot.links:
    i = l.inertial
    links[l.name] = {
        "mass": i.mass if i else None,
        "origin": origin(i.origin) if i else None,
        "inertia": {k: getattr(i.inertia, k) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")} if i else None,
        "visuals": [v.name for v in l.visuals],
        "collisions": [c.name for c in l.collisions],
    }
joints = {j.name: {"type": j.type, "parent": j.parent, "child": j.child,
                   "origin": origin(j.origin), "axis": list(j.axis)} for j in robot.joints}
print(json.dumps({"name": robot.name, "root": robot.get_root(), "links": links, "joints": joints}))
"#;

fn python() -> PathBuf {
    std::env::var_os("RMP_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python3")
        })
}

fn rmp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args(args)
        .output()
        .expect("run rmp")
}

/// `check_urdf` (urdfdom) on `text`: its report; a failure or a missing tool fails the test.
fn check_urdf(text: &[u8]) -> String {
    let file = std::env::temp_dir().join(format!(
        "rmp-urdf-check-{}-{:?}.urdf",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::write(&file, text).expect("write the URDF");
    let out = Command::new("check_urdf")
        .arg(&file)
        .output()
        .expect("run check_urdf (liburdfdom-tools: run scripts/setup.sh)");
    let _ = std::fs::remove_file(&file);
    let report = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "check_urdf: {report}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    report
}

/// `rmp urdf ARGS` read back by urdf_parser_py (after urdfdom's `check_urdf` accepted it).
fn parsed(args: &[&str]) -> Value {
    let out = rmp(&[&["urdf"], args].concat());
    assert!(
        out.status.success(),
        "rmp urdf: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = check_urdf(&out.stdout);
    assert!(report.contains("has 2 child(ren)"), "check_urdf: {report}");
    let py = python();
    assert!(
        py.exists(),
        "{} not found: run scripts/setup.sh",
        py.display()
    );
    let mut child = Command::new(&py)
        .args(["-c", READ])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start python");
    {
        use std::io::Write;
        let mut stdin = child.stdin.take().expect("stdin");
        stdin.write_all(&out.stdout).expect("write the URDF");
    }
    let res = child.wait_with_output().expect("python");
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(
        res.status.success(),
        "urdf_parser_py (is urdf-parser-py in the venv? run scripts/setup.sh): {stderr}"
    );
    assert!(stderr.trim().is_empty(), "the parser warned: {stderr}");
    serde_json::from_slice(&res.stdout).expect("the reader's JSON")
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn xyz(v: &Value) -> [f64; 3] {
    [num(&v[0]), num(&v[1]), num(&v[2])]
}

/// The document against `p`: names and types, then each inertial, exactly (the generator
/// prints shortest round-trip decimals), the pendulum's roll moment `ixx` as documented
/// (clamped into the triangle inequality's range).
fn check(u: &Value, p: &Parameters, base: &str) {
    assert_eq!(u["root"], base, "{u}");
    let mut links: Vec<&str> = u["links"]
        .as_object()
        .expect("links")
        .keys()
        .map(String::as_str)
        .collect();
    links.sort_unstable();
    let mut want = vec![base, "left_wheel", "right_wheel"];
    want.sort_unstable();
    assert_eq!(links, want);
    for (joint, child, y) in [
        ("left_wheel_joint", "left_wheel", p.half_track_m),
        ("right_wheel_joint", "right_wheel", -p.half_track_m),
    ] {
        let j = &u["joints"][joint];
        assert_eq!(j["type"], "continuous", "{joint}: {j}");
        assert_eq!(
            (j["parent"].as_str(), j["child"].as_str()),
            (Some(base), Some(child))
        );
        assert_eq!(
            xyz(&j["origin"]["xyz"]),
            [0.0, y, p.wheel_radius_m],
            "{joint}"
        );
        assert_eq!(xyz(&j["axis"]), [0.0, 1.0, 0.0], "{joint}");
    }
    assert_eq!(u["joints"].as_object().map(|o| o.len()), Some(2));

    let b = &u["links"][base];
    let pe = &p.pendulum;
    assert_eq!(num(&b["mass"]), pe.mass_kg);
    assert_eq!(
        xyz(&b["origin"]["xyz"]),
        [0.0, 0.0, p.wheel_radius_m + pe.com_distance_m]
    );
    let i = &b["inertia"];
    let roll = pe.inertia_x_kg_m2.clamp(
        (pe.inertia_y_kg_m2 - pe.inertia_z_kg_m2).abs(),
        pe.inertia_y_kg_m2 + pe.inertia_z_kg_m2,
    );
    assert_eq!(num(&i["ixx"]), roll);
    assert_eq!(num(&i["iyy"]), pe.inertia_y_kg_m2);
    assert_eq!(num(&i["izz"]), pe.inertia_z_kg_m2);
    for k in ["ixy", "ixz", "iyz"] {
        assert_eq!(num(&i[k]), 0.0, "{k}");
    }
    let visuals = b["visuals"].as_array().expect("visuals");
    for v in ["powerbase", "pendulum", "front_support", "rear_support"] {
        assert!(visuals.iter().any(|n| n == v), "no visual {v}: {visuals:?}");
        assert!(
            b["collisions"]
                .as_array()
                .is_some_and(|c| c.iter().any(|n| n == v))
        );
    }
    let mut total = num(&b["mass"]);
    for (link, w) in [
        ("left_wheel", &p.left_wheel),
        ("right_wheel", &p.right_wheel),
    ] {
        let l = &u["links"][link];
        assert_eq!(num(&l["mass"]), w.mass_kg, "{link}");
        assert_eq!(xyz(&l["origin"]["xyz"]), [0.0; 3], "{link}");
        let i = &l["inertia"];
        assert_eq!(
            num(&i["iyy"]),
            w.inertia_spin_kg_m2,
            "{link}: spin about the axle"
        );
        assert_eq!(num(&i["ixx"]), w.inertia_diametral_kg_m2, "{link}");
        assert_eq!(num(&i["izz"]), w.inertia_diametral_kg_m2, "{link}");
        total += num(&l["mass"]);
    }
    let robot = pe.mass_kg + p.left_wheel.mass_kg + p.right_wheel.mass_kg;
    assert!(
        (total - robot).abs() < 1e-12,
        "{total} kg against {robot} kg"
    );
}

#[test]
fn the_builtin_rmp100_reads_back_with_its_parameters() {
    let u = parsed(&[]);
    assert_eq!(u["name"], "segway_rmp100");
    let p = Parameters::rmp100();
    check(&u, &p, "base_link");
    // Table 4.2's I_px = 0 is not a rigid body's: the URDF carries I_py − I_pz.
    let ixx = num(&u["links"]["base_link"]["inertia"]["ixx"]);
    assert!((ixx - (3.5920 - 1.8394)).abs() < 1e-12, "{ixx}");
    let total: f64 = ["base_link", "left_wheel", "right_wheel"]
        .iter()
        .map(|l| num(&u["links"][l]["mass"]))
        .sum();
    assert!((total - 58.3825).abs() < 1e-9, "{total} kg");
}

#[test]
fn a_config_changes_the_robot_and_the_base_frame() {
    let dir = std::env::temp_dir().join(format!("rmp-urdf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let file = dir.join("robot.toml");
    let text = "[robot]\nwheel_radius_m = 0.25\nhalf_track_m = 0.3\n\
                [robot.pendulum]\nmass_kg = 60.5\ncom_distance_m = 0.2\n\
                inertia_x_kg_m2 = 2.25\ninertia_y_kg_m2 = 3.5\ninertia_z_kg_m2 = 1.75\n\
                [robot.left_wheel]\nmass_kg = 3.0\ninertia_spin_kg_m2 = 0.07\ninertia_diametral_kg_m2 = 0.04\n\
                [ros2]\nbase_frame = \"base_footprint\"\n";
    std::fs::write(&file, text).expect("write config");
    let u = parsed(&["--config", file.to_str().expect("utf-8 path")]);
    let cfg: toml::Value = toml::from_str(text).expect("toml");
    let mut p = Parameters::rmp100();
    p.wheel_radius_m = 0.25;
    p.half_track_m = 0.3;
    p.pendulum.mass_kg = 60.5;
    p.pendulum.com_distance_m = 0.2;
    p.pendulum.inertia_x_kg_m2 = 2.25;
    p.pendulum.inertia_y_kg_m2 = 3.5;
    p.pendulum.inertia_z_kg_m2 = 1.75;
    p.left_wheel.mass_kg = 3.0;
    p.left_wheel.inertia_spin_kg_m2 = 0.07;
    p.left_wheel.inertia_diametral_kg_m2 = 0.04;
    assert_eq!(cfg["robot"]["pendulum"]["mass_kg"].as_float(), Some(60.5));
    check(&u, &p, "base_footprint");
    // A physical body: every moment is the parameter's.
    assert_eq!(num(&u["links"]["base_footprint"]["inertia"]["ixx"]), 2.25);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn errors_name_the_file_and_the_field() {
    let out = rmp(&["urdf", "--config", "/nonexistent/robot.toml"]);
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("/nonexistent/robot.toml"), "{e}");
    assert!(out.stdout.is_empty(), "nothing on stdout: {:?}", out.stdout);

    let dir = std::env::temp_dir().join(format!("rmp-urdf-err-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let file = dir.join("bad.toml");
    std::fs::write(&file, "[robot]\nwheel_radius_m = -0.2\n").expect("write");
    let out = rmp(&["urdf", "--config", file.to_str().expect("utf-8 path")]);
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{e}");
    assert!(
        e.contains("bad.toml:2") && e.contains("robot.wheel_radius_m"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
