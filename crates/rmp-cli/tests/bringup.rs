//! `rmp bringup --bus sim` against a simulated RMP whose own platform table (`[sim.platform.signs]`)
//! disagrees with the host's: bring-up must find every wrong sign, alone or all at once, and
//! write a table that `rmp config check` accepts and with which `rmp run` balances and tracks,
//! where the default table falls over or loses the robot's position.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rmp_can::WireSigns;

/// The eight signs a hand step measures, as `[sim.platform.signs]` keys.
const MEASURED: [&str; 8] = [
    "pitch",
    "pitch_rate",
    "left_wheel_velocity",
    "right_wheel_velocity",
    "left_wheel_displacement",
    "right_wheel_displacement",
    "yaw_rate",
    "yaw_displacement",
];

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rmp-bringup-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

fn rmp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args(args)
        .output()
        .expect("run rmp")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The default signs with `wrong` flipped, and its `[sim.platform.signs]` table.
fn sim_signs(wrong: &[&str]) -> (WireSigns, String) {
    let mut s = WireSigns::default();
    let mut toml = String::from("[sim.platform.signs]\n");
    for name in wrong {
        let x = s
            .field_mut(name)
            .unwrap_or_else(|| panic!("no sign field {name}"));
        *x = x.flipped();
    }
    for (name, sign) in s.fields() {
        toml.push_str(&format!("{name} = \"{}\"\n", sign.name()));
    }
    (s, toml)
}

/// Runs bring-up against the simulator with `sim_signs`, motors off (the hand steps), and
/// returns its output and the written file.
fn bringup(d: &Path, sim_signs: &str, extra: &[&str]) -> (Output, PathBuf) {
    let cfg = d.join("robot.toml");
    std::fs::write(
        &cfg,
        format!("[sim.firmware]\nmotors_enabled = false\n\n{sim_signs}"),
    )
    .expect("write config");
    let out = d.join("platform.toml");
    let mut args = vec![
        "bringup",
        "--bus",
        "sim",
        "--config",
        cfg.to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
    ];
    args.extend_from_slice(extra);
    (rmp(&args), out)
}

/// The signs of a written file, read by rmp-cli's own config loader.
fn written_signs(path: &Path) -> WireSigns {
    let cfg =
        rmp_cli::config::Config::load(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    cfg.platform().expect("platform").signs
}

fn run_json(config: &Path, args: &[&str]) -> serde_json::Value {
    let mut a = vec!["run", "--config", config.to_str().expect("utf-8")];
    a.extend_from_slice(args);
    a.extend_from_slice(&["--no-log", "--json"]);
    let o = rmp(&a);
    assert!(o.status.success(), "{}", text(&o));
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", text(&o)))
}

#[test]
fn every_wrong_sign_is_found_and_the_written_table_balances_and_tracks() {
    let d = dir("all");
    let (want, table) = sim_signs(&MEASURED);
    let (o, out) = bringup(&d, &table, &["--yes"]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("8 sign(s) disagree with the table"), "{t}");
    for name in MEASURED {
        assert!(t.contains(&format!("FAIL {name} sign:")), "{name}: {t}");
    }
    assert_eq!(written_signs(&out), want, "{t}");
    let check = rmp(&["config", "check", out.to_str().expect("utf-8")]);
    assert!(check.status.success(), "{}", text(&check));

    // The written table (host) against the same wrong-signed simulator, motors on: the tractor
    // LQR lifts the body from 2° and holds it; the default table falls over at once.
    let good = d.join("good.toml");
    let bad = d.join("bad.toml");
    let written = std::fs::read_to_string(&out).expect("read table");
    std::fs::write(&good, format!("{written}\n{table}")).expect("write");
    std::fs::write(&bad, &table).expect("write");
    let lqr = [
        "--mode",
        "tractor",
        "--controller",
        "lqr-regulator",
        "--x0",
        "0,0,0,0.035",
        "--duration",
        "5",
    ];
    let g = run_json(&good, &lqr);
    assert_eq!(g["stop_reason"], "duration end", "{g}");
    assert!(g["first_safe_stop"].is_null(), "{g}");
    // Measured 0.040 rad (the start at 0.035 rad).
    assert!(
        g["motion"]["max_abs_pitch_rad"].as_f64().expect("pitch") < 0.06,
        "{g}"
    );
    let b = run_json(&bad, &lqr);
    assert!(
        b["first_safe_stop"]
            .as_str()
            .is_some_and(|s| s.starts_with("Fall")),
        "{b}"
    );
    // Balance mode, the Oriolo tracker on the 1 m circle: the pose estimate follows the
    // simulator's truth with the written table (measured 6.6e-6 m RMS, final tracking error
    // 0.0047 m) and is lost with the default one (0.49 m RMS, tracking 1.6 m RMS, under the
    // balance-mode limits derived from the model; 1.76 m with the old 5 m/s² limit).
    let circle = ["--duration", "15"];
    let g = run_json(&good, &circle);
    assert!(
        g["motion"]["estimate_error_rms_m"].as_f64().expect("e") < 1e-3,
        "{g}"
    );
    assert!(
        g["motion"]["tracking_final_m"].as_f64().expect("f") < 0.05,
        "{g}"
    );
    let b = run_json(&bad, &circle);
    assert!(
        b["motion"]["estimate_error_rms_m"].as_f64().expect("e") > 0.1,
        "{b}"
    );
}

#[test]
fn each_wrong_sign_alone_is_found() {
    for name in MEASURED {
        let d = dir(name);
        let (want, table) = sim_signs(&[name]);
        let (o, out) = bringup(&d, &table, &["--yes"]);
        let t = text(&o);
        assert!(o.status.success(), "{name}: {t}");
        assert!(t.contains(&format!("FAIL {name} sign:")), "{name}: {t}");
        assert!(
            t.contains(&format!(
                "1 sign(s) disagree with the table and are fixed in the written one: {name}\n"
            )),
            "{name}: {t}"
        );
        assert_eq!(written_signs(&out), want, "{name}: {t}");
    }
}

#[test]
fn a_robot_that_agrees_passes_every_check_and_keeps_the_table() {
    let d = dir("agree");
    let (want, table) = sim_signs(&[]);
    let (o, out) = bringup(&d, &table, &["--yes"]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(!t.contains("FAIL"), "{t}");
    for check in [
        "PASS cadence: median period 10.000 ms",
        "PASS set completeness: 300 complete sets of 300 expected",
        "PASS battery",
        "PASS status words",
        "PASS mode",
        "PASS integrator reset",
        "PASS left/right wheels",
        "Every measured sign agrees with the table.",
    ] {
        assert!(t.contains(check), "{check}: {t}");
    }
    assert_eq!(written_signs(&out), want);
    // The file is never replaced without --overwrite, and is with it.
    let again = bringup(&d, &table, &["--yes"]).0;
    assert!(!again.status.success());
    assert!(
        text(&again).contains("the file exists (give --overwrite"),
        "{}",
        text(&again)
    );
    assert!(
        bringup(&d, &table, &["--yes", "--overwrite"])
            .0
            .status
            .success()
    );
}

#[test]
fn a_script_declines_the_reset_and_a_step_without_motion_fails() {
    let d = dir("script");
    let script = d.join("operator.txt");
    // No reset; the tilt step's hands stay still; the other two run with their own motions.
    std::fs::write(
        &script,
        "no   # the integrator reset\nstill\ngo 0.4 1.5\ngo 0.8 1.0\n",
    )
    .expect("write script");
    let (_, table) = sim_signs(&["pitch"]);
    let (o, out) = bringup(
        &d,
        &table,
        &[
            "--script",
            script.to_str().expect("utf-8"),
            "--step-timeout",
            "3",
        ],
    );
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("SKIP integrator reset: not sent"), "{t}");
    assert!(t.contains("FAIL tilt step: no tilt seen within 3 s"), "{t}");
    assert!(t.contains("rolled forward: +0.400 m"), "{t}");
    assert!(
        t.contains("Table not written: only 2 of the 3 steps were measured."),
        "{t}"
    );
    assert!(!out.exists());
    // A script that ends early is an error that says where.
    std::fs::write(&script, "yes\n").expect("write script");
    let (o, _) = bringup(&d, &table, &["--script", script.to_str().expect("utf-8")]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("the script ended before: tilt"),
        "{}",
        text(&o)
    );
}

/// Over the USB link: `rmp sim --usb pty` (its own process, real time, wrong signs in its table,
/// the hands' motions at fixed times) and `rmp bringup --bus usb:/dev/pts/N`. The cadence is
/// judged from read times on a shared machine, so only the signs are asserted; the cadence
/// line is printed.
#[test]
fn over_the_usb_pty_link_every_wrong_sign_is_found() {
    use std::io::BufRead as _;
    let d = dir("usb");
    let (want, table) = sim_signs(&MEASURED);
    let cfg = d.join("sim.toml");
    std::fs::write(
        &cfg,
        format!("[sim.firmware]\nmotors_enabled = false\n\n{table}"),
    )
    .expect("write config");
    let mut sim = Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args([
            "sim",
            "--usb",
            "pty",
            "--config",
            cfg.to_str().expect("utf-8"),
            "--fault",
            "hand:tilt@7+1.5=0.15",
            "--fault",
            "hand:roll@11+2=0.5",
            "--fault",
            "hand:turn@16+2=1.2",
            "--duration",
            "40",
            "-q",
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("start rmp sim");
    let mut line = String::new();
    std::io::BufReader::new(sim.stdout.take().expect("stdout"))
        .read_line(&mut line)
        .expect("first line");
    let pty = line
        .trim()
        .rsplit(' ')
        .next()
        .filter(|p| p.starts_with("/dev/"))
        .unwrap_or_else(|| panic!("no pty in `{line}`"))
        .to_string();
    let out = d.join("platform.toml");
    let o = rmp(&[
        "bringup",
        "--bus",
        &format!("usb:{pty}"),
        "--yes",
        "-o",
        out.to_str().expect("utf-8"),
    ]);
    let _ = sim.kill();
    let _ = sim.wait();
    let t = text(&o);
    for l in t
        .lines()
        .filter(|l| l.contains("cadence") || l.contains("seen at"))
    {
        println!("@@bringup-usb {l}");
    }
    assert!(t.contains("8 sign(s) disagree with the table"), "{t}");
    assert_eq!(written_signs(&out), want, "{t}");
}
