//! `rmp identify` end to end: the simulated RMP with parameters that differ from the thesis'
//! tables (hidden here, never given to the fit), sensor noise on, the firmware's
//! quantisation, driven through the excitation manoeuvre by the runtime's tractor-mode LQR
//! tracker; the fit from its log alone; then an LQR designed on the result against one
//! designed on the tables, on the same differing robot under the same pushes.
//!
//! CI budget: ≈ 2–3 min in a debug build (five 90 s runs and two 20 s runs in virtual time,
//! two at a time).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn rmp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args(args)
        .output()
        .expect("run rmp")
}

fn rmp_ok(args: &[&str]) -> Output {
    let out = rmp(args);
    assert!(
        out.status.success(),
        "rmp {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rmp-identify-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// A hidden robot: `[sim.robot]` overrides (the table values elsewhere).
struct Robot {
    mass_kg: f64,
    com_distance_m: f64,
    inertia_y_kg_m2: f64,
    inertia_z_kg_m2: f64,
    viscous_nm_s_rad: f64,
    coulomb_nm: f64,
}

const ROBOTS: [Robot; 3] = [
    // A payload high on the mast, worn gearboxes.
    Robot {
        mass_kg: 63.0,
        com_distance_m: 0.19,
        inertia_y_kg_m2: 4.4,
        inertia_z_kg_m2: 2.3,
        viscous_nm_s_rad: 0.4,
        coulomb_nm: 1.2,
    },
    // Lighter batteries, low COM.
    Robot {
        mass_kg: 47.0,
        com_distance_m: 0.125,
        inertia_y_kg_m2: 3.0,
        inertia_z_kg_m2: 1.5,
        viscous_nm_s_rad: 0.8,
        coulomb_nm: 0.6,
    },
    // A wide, heavy payload.
    Robot {
        mass_kg: 70.0,
        com_distance_m: 0.16,
        inertia_y_kg_m2: 5.2,
        inertia_z_kg_m2: 3.1,
        viscous_nm_s_rad: 0.25,
        coulomb_nm: 2.0,
    },
];

impl Robot {
    fn sim_toml(&self) -> String {
        self.sim_toml_reporting("period-mean")
    }

    /// The hidden robot with `[sim] torque_report = report`.
    fn sim_toml_reporting(&self, report: &str) -> String {
        format!(
            "[sim]\ntorque_report = \"{report}\"\n\n[sim.robot.pendulum]\nmass_kg = {}\ncom_distance_m = {}\ninertia_x_kg_m2 = 0.0\ninertia_y_kg_m2 = {}\ninertia_z_kg_m2 = {}\n\n[sim.robot.friction]\nviscous_nm_s_rad = {}\ncoulomb_nm = {}\n",
            self.mass_kg,
            self.com_distance_m,
            self.inertia_y_kg_m2,
            self.inertia_z_kg_m2,
            self.viscous_nm_s_rad,
            self.coulomb_nm
        )
    }

    /// (config path, truth, tolerance).
    fn checks(&self) -> [(&'static str, f64, f64); 6] {
        [
            ("robot.pendulum.mass_kg", self.mass_kg, 0.10),
            ("robot.pendulum.com_distance_m", self.com_distance_m, 0.05),
            ("robot.pendulum.inertia_y_kg_m2", self.inertia_y_kg_m2, 0.10),
            ("robot.pendulum.inertia_z_kg_m2", self.inertia_z_kg_m2, 0.10),
            (
                "robot.friction.viscous_nm_s_rad",
                self.viscous_nm_s_rad,
                0.15,
            ),
            ("robot.friction.coulomb_nm", self.coulomb_nm, 0.15),
        ]
    }
}

/// Writes `text` to `dir/name` and returns the path as a string.
fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write");
    p.to_str().expect("utf-8").to_string()
}

/// `rmp run` in tractor mode with the runtime's LQR tracker on the excitation, noise on.
fn excitation_run(dir: &Path, robot: &Robot, seed: u64) -> String {
    excitation_run_for(dir, &robot.sim_toml(), seed, "92")
}

/// [`excitation_run`] with the simulator config `sim_toml` for `duration_s`.
fn excitation_run_for(dir: &Path, sim_toml: &str, seed: u64, duration_s: &str) -> String {
    let cfg = write(dir, "truth.toml", sim_toml);
    let log = dir.join("excitation.mcap");
    let log_s = log.to_str().expect("utf-8");
    let seed = seed.to_string();
    rmp_ok(&[
        "run",
        "--config",
        &cfg,
        "--mode",
        "tractor",
        "--controller",
        "lqr-tracker",
        "--trajectory",
        "excitation",
        "--duration",
        duration_s,
        "--noise",
        "1",
        "--seed",
        &seed,
        "--log",
        log_s,
        "-q",
    ]);
    log_s.to_string()
}

fn identify_json(args: &[&str]) -> Value {
    let mut all = vec!["identify", "--json"];
    all.extend_from_slice(args);
    let out = rmp_ok(&all);
    serde_json::from_slice(&out.stdout).expect("identify --json")
}

#[test]
fn recovers_hidden_robots_and_closes_the_loop() {
    let results: Vec<(usize, Value, PathBuf)> = std::thread::scope(|s| {
        let handles: Vec<_> = ROBOTS
            .iter()
            .enumerate()
            .map(|(i, robot)| {
                s.spawn(move || {
                    let dir = scratch(&format!("robot{i}"));
                    let log = excitation_run(&dir, robot, 11 + i as u64);
                    let out = dir.join("robot.toml");
                    let v = identify_json(&[&log, "-o", out.to_str().expect("utf-8")]);
                    (i, v, dir)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("thread"))
            .collect()
    });
    for (i, v, _) in &results {
        let params = &v["parameters"];
        for (path, truth, tol) in ROBOTS[*i].checks() {
            let p = &params[path];
            let value = p["value"]
                .as_f64()
                .unwrap_or_else(|| panic!("robot {i}: {path}: {}", p["verdict"]));
            let std = p["std"].as_f64().expect("std");
            let err = (value - truth) / truth;
            eprintln!(
                "robot {i}: {path:<34} {value:>9.4} ± {std:.4}  truth {truth:<7} error {:+.2} % ({:+.2} σ)",
                100.0 * err,
                (value - truth) / std
            );
            assert!(
                err.abs() < tol,
                "robot {i}: {path} = {value} ± {std}, truth {truth}"
            );
            assert_eq!(p["verdict"], "identified");
            // Honest on a long log too: within 3 reported standard errors of the truth (before
            // the sensitivity term: COM −3.1 σ, viscous +4.2 σ on these 92 s runs).
            let z = (value - truth) / std;
            assert!(
                z.abs() <= 3.0,
                "robot {i}: {path} = {value} ± {std}, truth {truth}: {z:+.2} σ, a confident wrong number"
            );
        }
        // The fitted model re-simulates the log at least ten times better than the tables do,
        // in every quantity (measured: 30-60 times; a fit that barely improves fails).
        let val = &v["fit"]["validation"];
        let (fit, prior) = (&val["fitted"], &val["prior"]);
        eprintln!("robot {i}: re-simulation RMS fitted {fit}, tables {prior}");
        for q in ["pitch_rms_rad", "velocity_rms_m_s", "yaw_rate_rms_rad_s"] {
            let (f, t) = (fit[q].as_f64().expect(q), prior[q].as_f64().expect(q));
            assert!(f <= 0.1 * t, "robot {i}: {q} fitted {f} against tables {t}");
        }
    }

    // Closing the loop on robot 0: an LQR regulator designed on the identified [robot] against
    // one designed on the tables, the same pushes, the same seed.
    let (_, _, dir) = &results[0];
    // The -o file's [robot] (the design) with the hidden robot as the simulator's.
    let identified = std::fs::read_to_string(dir.join("robot.toml")).expect("robot.toml");
    let mut table: toml::Table = toml::from_str(&identified).expect("robot.toml is TOML");
    assert!(table.contains_key("robot") && table.contains_key("sim"));
    table.remove("sim");
    let design = toml::to_string(&table).expect("toml");
    let truth = ROBOTS[0].sim_toml();
    let with_fit = write(dir, "fitted-loop.toml", &format!("{design}\n{truth}"));
    let with_tables = write(dir, "tables-loop.toml", &truth);
    let pitch_rms = |cfg: &str, name: &str| -> f64 {
        let log = dir.join(name);
        rmp_ok(&[
            "run",
            "--config",
            cfg,
            "--mode",
            "tractor",
            "--controller",
            "lqr-regulator",
            "--duration",
            "20",
            "--noise",
            "1",
            "--seed",
            "5",
            "--fault",
            "impulse@3=12",
            "--fault",
            "impulse@8=-12",
            "--fault",
            "impulse@13=18",
            "--log",
            log.to_str().expect("utf-8"),
            "-q",
        ]);
        let data = rmp_log::read_log(&log).expect("read log");
        let pitch: Vec<f64> = data.sim_truth.iter().map(|t| t.pitch_rad).collect();
        assert!(pitch.len() > 1500, "{} truth samples", pitch.len());
        (pitch.iter().map(|p| p * p).sum::<f64>() / pitch.len() as f64).sqrt()
    };
    let fitted = pitch_rms(&with_fit, "fitted-loop.mcap");
    let tables = pitch_rms(&with_tables, "tables-loop.mcap");
    eprintln!(
        "closed loop on robot 0: pitch RMS {:.4}° with the identified LQR, {:.4}° with the tables' LQR",
        fitted.to_degrees(),
        tables.to_degrees()
    );
    // At least 5 % better (measured 8 %, deterministic: same seed, same pushes).
    assert!(
        fitted <= 0.95 * tables,
        "identified {fitted} rad vs tables {tables} rad"
    );
    for (_, _, dir) in &results {
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// Balancing in place (no excitation): verdicts, never confident numbers.
#[test]
fn no_excitation_is_not_identifiable() {
    let dir = scratch("still");
    let cfg = write(&dir, "truth.toml", &ROBOTS[0].sim_toml());
    let log = dir.join("still.mcap");
    let log_s = log.to_str().expect("utf-8");
    rmp_ok(&[
        "run",
        "--config",
        &cfg,
        "--mode",
        "tractor",
        "--controller",
        "lqr-regulator",
        "--duration",
        "40",
        "--noise",
        "1",
        "--seed",
        "3",
        "--log",
        log_s,
        "-q",
    ]);
    // The JSON report is still printed when nothing is identifiable (exit 1 without
    // --allow-priors, checked below).
    let v = identify_json(&[log_s, "--allow-priors"]);
    for (path, p) in v["parameters"].as_object().expect("parameters") {
        let verdict = p["verdict"].as_str().expect("verdict");
        eprintln!("{path}: {verdict}");
        assert!(
            verdict.starts_with("not identifiable (missing excitation: "),
            "{path}: {p}"
        );
        assert!(p["value"].is_null() && p["std"].is_null(), "{path}: {p}");
    }
    // The text output says the same, and nothing identifiable is a failure that writes nothing
    // (before: exit 0 and a robot.toml labelled "identified" holding the priors).
    let out = dir.join("robot.toml");
    let refused = rmp(&["identify", log_s, "-o", out.to_str().expect("utf-8")]);
    let text = String::from_utf8_lossy(&refused.stdout);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        text.contains("not identifiable (missing excitation: "),
        "{text}"
    );
    assert_eq!(refused.status.code(), Some(1), "{err}");
    assert!(
        err.contains("nothing in these logs is identifiable") && err.contains("--allow-priors"),
        "{err}"
    );
    assert!(
        !out.exists(),
        "robot.toml written although nothing was identified"
    );
    // Asked for, the priors are written, labelled as priors.
    let ok = rmp_ok(&[
        "identify",
        log_s,
        "--allow-priors",
        "-o",
        out.to_str().expect("utf-8"),
    ]);
    assert!(String::from_utf8_lossy(&ok.stderr).contains("priors only"));
    let written = std::fs::read_to_string(&out).expect("robot.toml");
    assert!(
        written.starts_with("# PRIORS ONLY, NOTHING IDENTIFIED"),
        "{written}"
    );
    // An existing -o file is not overwritten without --force.
    let again = rmp(&[
        "identify",
        log_s,
        "--allow-priors",
        "-o",
        out.to_str().expect("utf-8"),
    ]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    // The written [robot] is a config `rmp config check` and `rmp run` accept.
    let out_s = out.to_str().expect("utf-8");
    rmp_ok(&["config", "check", out_s]);
    rmp_ok(&[
        "run",
        "--config",
        out_s,
        "--duration",
        "1",
        "--no-log",
        "-q",
    ]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Never a confident wrong number: on hidden robots (mass, COM, inertias, friction unknown to
/// the fit) with both `[sim] torque_report`s, every reported value lies within 3 reported
/// standard errors of the truth, or is flagged not identifiable. Before the fix the default
/// report (a snapshot of the last millisecond) gave a 63 kg body 43.94 ± 0.78 kg (24 σ off).
/// Short runs (46 s of virtual time each, four runs, two at a time).
#[test]
fn reported_errors_cover_the_truth_with_both_torque_reports() {
    let cases: Vec<(usize, &str)> = [0, 1]
        .into_iter()
        .flat_map(|i| [(i, "instant"), (i, "period-mean")])
        .collect();
    let mut misses = Vec::new();
    for pair in cases.chunks(2) {
        let results: Vec<(usize, &str, Output)> = std::thread::scope(|s| {
            let handles: Vec<_> = pair
                .iter()
                .map(|&(i, report)| {
                    s.spawn(move || {
                        let dir = scratch(&format!("honest{i}-{report}"));
                        let toml = ROBOTS[i].sim_toml_reporting(report);
                        let log = excitation_run_for(&dir, &toml, 20 + i as u64, "46");
                        let out = rmp(&["identify", "--json", &log]);
                        let _ = std::fs::remove_dir_all(&dir);
                        (i, report, out)
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("thread"))
                .collect()
        });
        for (i, report, out) in results {
            let Ok(v) = serde_json::from_slice::<Value>(&out.stdout) else {
                // Nothing identifiable may end the command without a report: nothing claimed.
                assert!(!out.status.success(), "robot {i} {report}: no JSON");
                eprintln!(
                    "robot {i} {report}: nothing reported ({})",
                    String::from_utf8_lossy(&out.stderr).trim()
                );
                continue;
            };
            for (path, truth, _) in ROBOTS[i].checks() {
                let p = &v["parameters"][path];
                let verdict = p["verdict"].as_str().expect("verdict");
                match (p["value"].as_f64(), p["std"].as_f64()) {
                    (Some(value), Some(std)) => {
                        let z = (value - truth) / std;
                        eprintln!(
                            "robot {i} {report:<11} {path:<34} {value:>9.4} ± {std:.4}  truth {truth:<7} {z:+.2} σ"
                        );
                        if z.abs() > 3.0 {
                            misses.push(format!("robot {i} {report}: {path} = {value} ± {std}, truth {truth} ({z:+.1} σ)"));
                        }
                    }
                    _ => {
                        assert!(verdict.starts_with("not identifiable ("), "{path}: {p}");
                        eprintln!("robot {i} {report:<11} {path:<34} flagged: {verdict}");
                    }
                }
            }
        }
    }
    assert!(
        misses.is_empty(),
        "confident wrong numbers:\n{}",
        misses.join("\n")
    );
}
