//! The cases of a sweep: every grid point × `samples` random draws (a scenario) × every
//! controller. Case `i` is scenario `i / controllers`, controller `i % controllers`, so each
//! controller meets the same robots, pushes and noise (common random numbers: their
//! difference is the controllers', not the draws').
//!
//! Everything about a case is a function of the spec and its index alone — the simulator's
//! seed and the random draws come from the spec's seed and the scenario index through
//! SplitMix64, never from the order threads take cases in — and a case is an `rmp run`
//! command line ([`Case::run_args`], [`Case::command_line`]): the sweep runs exactly that.

use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_distr::{Distribution as _, StandardNormal};

use super::spec::{Distribution, Spec};
use crate::cmd::run;
use crate::config::overrides;

/// Values of an axis.
#[derive(Debug, Clone, PartialEq)]
pub enum AxisKind {
    /// The grid's points.
    Grid(Vec<f64>),
    /// A distribution.
    Random(Distribution),
}

/// One axis of the sweep, resolved against the base configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Its name: a dotted configuration key or a fault template's `{name}`.
    pub name: String,
    /// Its values.
    pub kind: AxisKind,
    /// The value multiplying relative values (the base configuration's), else `None`.
    pub scale: Option<f64>,
    /// The key holds an integer (values are rounded).
    pub integer: bool,
}

impl Axis {
    /// `true` for a configuration key (`--set`), `false` for a fault template's value.
    pub fn is_setting(&self) -> bool {
        self.name.contains('.')
    }

    fn resolve(&self, raw: f64) -> f64 {
        let v = raw * self.scale.unwrap_or(1.0);
        if self.integer { v.round() } else { v }
    }
}

/// The sweep's cases, enumerated on demand.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The spec.
    pub spec: Spec,
    /// The spec file as given (the command lines name its base configuration from it).
    pub spec_path: PathBuf,
    /// The base configuration's file, as `rmp run --config` takes it.
    pub config_path: Option<PathBuf>,
    /// Grid axes first (key order), then random axes.
    pub axes: Vec<Axis>,
    /// Points of the grid.
    pub grid_points: u64,
}

/// One case.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// Index in the whole sweep.
    pub index: u64,
    /// Scenario (grid point × sample).
    pub scenario: u64,
    /// The controller's name.
    pub controller: String,
    /// The simulator's seed.
    pub seed: u64,
    /// One value per axis of the plan, in its order (absolute, after `relative`).
    pub values: Vec<f64>,
    /// The faults, templates filled.
    pub faults: Vec<String>,
    /// `--set KEY=VALUE` of each configuration axis.
    pub settings: Vec<String>,
}

/// SplitMix64's finaliser: a bijective mix of 64 bits.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of stream `stream` of scenario `scenario` of a sweep seeded `seed`: 63 bits,
/// as a TOML integer (the configuration's `run.seed`) holds at most `i64::MAX`.
pub fn derive_seed(seed: u64, scenario: u64, stream: u64) -> u64 {
    splitmix64(splitmix64(splitmix64(seed) ^ scenario) ^ stream) >> 1
}

impl Plan {
    /// Resolves `spec` (read from `spec_path`) against its base configuration.
    pub fn new(spec: Spec, spec_path: &Path) -> Result<Plan, String> {
        let config_path = spec.config_path(spec_path);
        let base = base_table(&spec, config_path.as_deref())?;
        let mut axes = Vec::new();
        let mut grid_points: u64 = 1;
        for (name, g) in &spec.grid {
            let pts = g.points(name)?;
            grid_points = grid_points
                .checked_mul(pts.len() as u64)
                .filter(|n| *n <= 1 << 40)
                .ok_or("the grid has too many points")?;
            axes.push(resolve_axis(name, AxisKind::Grid(pts), g.relative, &base)?);
        }
        for (name, r) in &spec.random {
            let d = r.distribution(name)?;
            axes.push(resolve_axis(name, AxisKind::Random(d), r.relative, &base)?);
        }
        let plan = Plan {
            spec,
            spec_path: spec_path.to_path_buf(),
            config_path,
            axes,
            grid_points,
        };
        // The first case must make a valid configuration (keys exist, values in range).
        let first = plan.case(0);
        let cfg = run::prepare_config(&first.run_args(&plan))
            .map_err(|e| format!("case 0 ({}): {e}", first.command_line(&plan)))?;
        for c in &plan.spec.controllers {
            run::check_controller_mode(c, cfg.run.mode).map_err(|e| e.to_string())?;
        }
        Ok(plan)
    }

    /// Scenarios: grid points × samples.
    pub fn scenarios(&self) -> u64 {
        self.grid_points * u64::from(self.spec.samples)
    }

    /// Cases: scenarios × controllers.
    pub fn len(&self) -> u64 {
        self.scenarios() * self.spec.controllers.len() as u64
    }

    /// `true` for a sweep without cases (never: a grid has at least one point).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Case `index` (< [`Plan::len`]).
    pub fn case(&self, index: u64) -> Case {
        let nc = self.spec.controllers.len() as u64;
        let scenario = index / nc;
        let controller = self.spec.controllers[(index % nc) as usize].clone();
        let samples = u64::from(self.spec.samples);
        let mut point = scenario / samples;
        // Mixed radix over the grid axes, the last fastest.
        let mut grid_idx = vec![0usize; self.axes.len()];
        for (i, a) in self.axes.iter().enumerate().rev() {
            if let AxisKind::Grid(p) = &a.kind {
                grid_idx[i] = (point % p.len() as u64) as usize;
                point /= p.len() as u64;
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(self.spec.seed, scenario, 1));
        let values: Vec<f64> = self
            .axes
            .iter()
            .zip(&grid_idx)
            .map(|(a, &gi)| {
                let raw = match &a.kind {
                    AxisKind::Grid(p) => p[gi],
                    AxisKind::Random(Distribution::Uniform(lo, hi)) => {
                        let u = (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
                        lo + (hi - lo) * u
                    }
                    AxisKind::Random(Distribution::Normal(m, s)) => {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        m + s * z
                    }
                };
                a.resolve(raw)
            })
            .collect();
        let faults = self
            .spec
            .faults
            .iter()
            .map(|f| fill_template(f, &self.axes, &values))
            .collect();
        let settings = self
            .axes
            .iter()
            .zip(&values)
            .filter(|(a, _)| a.is_setting())
            .map(|(a, v)| format!("{}={}", a.name, format_value(*v, a.integer)))
            .collect();
        Case {
            index,
            scenario,
            controller,
            seed: derive_seed(self.spec.seed, scenario, 0),
            values,
            faults,
            settings,
        }
    }

    /// The time of the first disturbance of a case's faults (where its settling time starts),
    /// s; 0 without faults.
    pub fn disturbance_s(case: &Case) -> f64 {
        case.faults
            .iter()
            .filter_map(|f| f.parse::<rmp_sim::FaultPlan>().ok())
            .flat_map(|p| p.faults)
            .map(|f| f.start_ns as f64 * 1e-9)
            .fold(f64::NAN, f64::min)
            .max(0.0)
    }
}

/// The value as `--set` and a fault take it: integers bare, floats so they read back exactly.
pub fn format_value(v: f64, integer: bool) -> String {
    if integer {
        format!("{}", v as i64)
    } else {
        format!("{v:?}")
    }
}

fn fill_template(t: &str, axes: &[Axis], values: &[f64]) -> String {
    let mut out = t.to_string();
    for (a, v) in axes.iter().zip(values) {
        out = out.replace(&format!("{{{}}}", a.name), &format!("{v}"));
    }
    out
}

/// The base configuration as a TOML table, with `[sim.robot]` / `[sim.platform]` standing
/// for what the simulator uses (the `[robot]` / `[platform]` unless given).
fn base_table(spec: &Spec, config: Option<&Path>) -> Result<toml::Table, String> {
    let args = run::Args {
        config: config.map(Path::to_path_buf),
        mode: spec.mode,
        ..Default::default()
    };
    let cfg = run::prepare_config(&args).map_err(|e| format!("base configuration: {e}"))?;
    if cfg.ros2.enabled {
        return Err(
            "base configuration: [ros2] enabled = true (a sweep runs in virtual time)".into(),
        );
    }
    let mut t = toml::Table::try_from(&cfg).map_err(|e| e.to_string())?;
    let sim = toml::Table::try_from(cfg.sim_config()).map_err(|e| e.to_string())?;
    t.insert("sim".into(), toml::Value::Table(sim));
    Ok(t)
}

fn resolve_axis(
    name: &str,
    kind: AxisKind,
    relative: bool,
    base: &toml::Table,
) -> Result<Axis, String> {
    let path: Vec<String> = name.split('.').map(String::from).collect();
    let found = if name.contains('.') {
        overrides::get(base, &path)
    } else {
        None
    };
    let integer = matches!(found, Some(toml::Value::Integer(_)));
    let scale = if relative {
        let v = found
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .ok_or_else(|| {
                format!("{name}: relative = true needs a number in the base configuration")
            })?;
        if v == 0.0 {
            return Err(format!(
                "{name}: relative = true, but the base configuration's value is 0 (give absolute values)"
            ));
        }
        Some(v)
    } else {
        None
    };
    if name.contains('.')
        && let Some(v) = found
        && !(v.is_float() || v.is_integer())
    {
        return Err(format!("{name}: not a number in the configuration ({v})"));
    }
    Ok(Axis {
        name: name.to_string(),
        kind,
        scale,
        integer,
    })
}

impl Case {
    /// The `rmp run` arguments of this case (no log).
    pub fn run_args(&self, plan: &Plan) -> run::Args {
        let s = &plan.spec;
        run::Args {
            sim: true,
            mode: s.mode,
            controller: Some(self.controller.clone()),
            trajectory: s.trajectory.clone(),
            x0: s.x0.clone(),
            duration: Some(s.duration_s),
            seed: Some(self.seed),
            noise: s.noise,
            faults: self.faults.clone(),
            config: plan.config_path.clone(),
            set: self.settings.clone(),
            no_log: true,
            quiet: true,
            ..Default::default()
        }
    }

    /// The `rmp run` command line that runs this case alone (shell-quoted).
    pub fn command_line(&self, plan: &Plan) -> String {
        let a = self.run_args(plan);
        let mut w: Vec<String> = vec!["rmp".into(), "run".into(), "--sim".into()];
        let mut opt = |k: &str, v: String| {
            w.push(k.into());
            w.push(v);
        };
        if let Some(c) = &a.config {
            opt("--config", c.display().to_string());
        }
        if let Some(m) = a.mode {
            opt("--mode", m.as_str().into());
        }
        if let Some(c) = &a.controller {
            opt("--controller", c.clone());
        }
        if let Some(t) = &a.trajectory {
            opt("--trajectory", t.clone());
        }
        if let Some(x) = &a.x0 {
            opt("--x0", x.clone());
        }
        if let Some(d) = a.duration {
            opt("--duration", format!("{d}"));
        }
        if let Some(s) = a.seed {
            opt("--seed", s.to_string());
        }
        if let Some(k) = a.noise {
            opt("--noise", format!("{k}"));
        }
        for s in &a.set {
            opt("--set", s.clone());
        }
        for f in &a.faults {
            opt("--fault", f.clone());
        }
        w.push("--no-log".into());
        w.iter()
            .map(|x| shell_quote(x))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// `s` as one POSIX shell word.
pub fn shell_quote(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-./=:@+,%".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(text: &str) -> Plan {
        Plan::new(Spec::parse(text).unwrap(), Path::new("spec.toml")).unwrap()
    }

    const SPEC: &str = r#"
seed = 7
controllers = ["lqr-regulator", "mpc-balance"]
mode = "tractor"
faults = ["impulse@2={j}"]
samples = 2
[grid]
j = { values = [10.0, 20.0, 30.0] }
"sim.sensor_delay_cycles" = { values = [0.0, 1.0] }
[random]
"sim.robot.pendulum.mass_kg" = { uniform = [0.8, 1.2], relative = true }
"#;

    #[test]
    fn cases_enumerate_grid_samples_and_controllers() {
        let p = plan(SPEC);
        assert_eq!(p.len(), 3 * 2 * 2 * 2);
        // axes in key order: j, sim.sensor_delay_cycles, then random
        let c = p.case(0);
        assert_eq!((c.scenario, c.controller.as_str()), (0, "lqr-regulator"));
        assert_eq!(c.faults, ["impulse@2=10"]);
        let c1 = p.case(1);
        assert_eq!(c1.controller, "mpc-balance");
        // same scenario: same robot and seed for both controllers
        assert_eq!((c1.seed, &c1.values), (c.seed, &c.values));
        // sample 1 of the first point: other draws and seed
        let c2 = p.case(2);
        assert_eq!(c2.values[..2], c.values[..2]);
        assert_ne!(c2.values[2], c.values[2]);
        assert_ne!(c2.seed, c.seed);
        // point 1: the delay axis (fastest) steps, as an integer setting
        let c4 = p.case(4);
        assert_eq!(c4.values[..2], [10.0, 1.0]);
        assert!(
            c4.settings
                .contains(&"sim.sensor_delay_cycles=1".to_string())
        );
        assert_eq!(p.case(8).faults, ["impulse@2=20"]);
        let m = c.values[2];
        let base = rmp_model::Parameters::default().pendulum.mass_kg;
        assert!((0.8 * base..1.2 * base).contains(&m), "{m}");
        assert_eq!(p.spec.impulse_axis(), Some(0));
    }

    #[test]
    fn a_case_is_a_function_of_its_index() {
        let p = plan(SPEC);
        let again = plan(SPEC);
        for i in [0, 5, 23] {
            assert_eq!(p.case(i), again.case(i));
        }
        let other = plan(&SPEC.replace("seed = 7", "seed = 8"));
        assert_ne!(p.case(0).seed, other.case(0).seed);
    }

    #[test]
    fn the_command_line_is_quoted() {
        let p = plan(SPEC);
        let line = p.case(0).command_line(&p);
        assert!(line.starts_with("rmp run --sim --mode tractor --controller lqr-regulator"));
        assert!(line.contains("--fault impulse@2=10"), "{line}");
        assert!(line.ends_with("--no-log"));
        assert_eq!(shell_quote("a b'c"), "'a b'\\''c'");
    }

    #[test]
    fn an_unknown_key_is_refused_at_the_first_case() {
        let e = Plan::new(
            Spec::parse("controllers = [\"lqr-regulator\"]\n[grid]\n\"sim.robot.nope\" = { values = [1.0] }")
                .unwrap(),
            Path::new("s.toml"),
        )
        .unwrap_err();
        assert!(e.contains("nope"), "{e}");
        let e = Plan::new(
            Spec::parse("controllers = [\"lqr-regulator\"]\n[grid]\n\"sim.robot.friction.viscous_nm_s_rad\" = { values = [1.5], relative = true }")
                .unwrap(),
            Path::new("s.toml"),
        )
        .unwrap_err();
        assert!(e.contains("value is 0"), "{e}");
        let e = Plan::new(
            Spec::parse(
                "controllers = [\"lqr-regulator\", \"oriolo-tracker\"]\nmode = \"tractor\"",
            )
            .unwrap(),
            Path::new("s.toml"),
        )
        .unwrap_err();
        assert!(e.contains("oriolo-tracker needs --mode balance"), "{e}");
    }
}
