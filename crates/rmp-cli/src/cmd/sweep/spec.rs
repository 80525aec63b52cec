//! The sweep spec: a TOML file naming the controllers, the run (mode, trajectory, duration,
//! faults), the grid axes and random draws over any configuration key, and the seed.
//!
//! ```toml
//! seed = 1
//! controllers = ["lqr-regulator", "mpc-balance"]
//! mode = "tractor"
//! duration_s = 6.0
//! faults = ["impulse@2={impulse_n_s}"]     # {name}: a grid or random axis without a dot
//! samples = 3                               # Monte-Carlo draws per grid point
//!
//! [grid]
//! impulse_n_s = { from = 10, to = 40, step = 2 }
//! "sim.sensor_delay_cycles" = { values = [0, 1, 2] }
//!
//! [random]
//! "sim.robot.pendulum.mass_kg" = { uniform = [0.8, 1.2], relative = true }
//! "sim.robot.pendulum.com_distance_m" = { normal = [0.48, 0.02] }
//! ```
//!
//! An axis whose name has a dot is a configuration key (as `rmp run --set KEY=VALUE`); one
//! without names a value that the fault templates use as `{name}`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rmp_runtime::supervisor::DriveMode;
use serde::{Deserialize, Serialize};

/// What `rmp sweep` reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    /// Seed of the whole sweep: every case's simulator seed and random draws derive from it
    /// and the case's scenario index.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The controllers, side by side: each meets the same scenarios.
    pub controllers: Vec<String>,
    /// Operational mode (default: the base configuration's).
    #[serde(default)]
    pub mode: Option<DriveMode>,
    /// Robot time of each case, s.
    #[serde(default = "default_duration")]
    pub duration_s: f64,
    /// A base configuration file (relative to the spec's folder), as `rmp run --config`.
    #[serde(default)]
    pub config: Option<PathBuf>,
    /// The reference of a tracking controller, as `rmp run --trajectory`.
    #[serde(default)]
    pub trajectory: Option<String>,
    /// Initial pose and pitch, as `rmp run --x0`.
    #[serde(default)]
    pub x0: Option<String>,
    /// Sensor noise, as `rmp run --noise`.
    #[serde(default)]
    pub noise: Option<f64>,
    /// Faults in rmp-sim's grammar, each case's; `{name}` is replaced by that axis' value.
    #[serde(default)]
    pub faults: Vec<String>,
    /// Random draws per grid point.
    #[serde(default = "default_samples")]
    pub samples: u32,
    /// The band around upright the settling time is measured to, rad.
    #[serde(default = "default_settle_band")]
    pub settle_band_rad: f64,
    /// The two axes of the heat maps (default: the first two grid axes).
    #[serde(default)]
    pub heatmap: Option<[String; 2]>,
    /// Grid axes, every combination of their values.
    #[serde(default)]
    pub grid: BTreeMap<String, GridAxis>,
    /// Random axes, drawn afresh for each scenario.
    #[serde(default)]
    pub random: BTreeMap<String, RandomAxis>,
}

fn default_seed() -> u64 {
    1
}
fn default_duration() -> f64 {
    10.0
}
fn default_samples() -> u32 {
    1
}
fn default_settle_band() -> f64 {
    0.035
}

/// A grid axis: `values = [...]`, or `from`, `to`, `step` (both ends included).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridAxis {
    /// The values.
    #[serde(default)]
    pub values: Option<Vec<f64>>,
    /// First value.
    #[serde(default)]
    pub from: Option<f64>,
    /// Last value (included when a whole number of steps away).
    #[serde(default)]
    pub to: Option<f64>,
    /// Step.
    #[serde(default)]
    pub step: Option<f64>,
    /// The values multiply the base configuration's value of the key.
    #[serde(default)]
    pub relative: bool,
}

/// A random axis: `uniform = [low, high]` or `normal = [mean, std_dev]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomAxis {
    /// Uniform on `[low, high)`.
    #[serde(default)]
    pub uniform: Option<[f64; 2]>,
    /// Normal with this mean and standard deviation.
    #[serde(default)]
    pub normal: Option<[f64; 2]>,
    /// The draws multiply the base configuration's value of the key.
    #[serde(default)]
    pub relative: bool,
}

/// A distribution, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distribution {
    /// Uniform on `[low, high)`.
    Uniform(f64, f64),
    /// Normal (mean, standard deviation).
    Normal(f64, f64),
}

/// Why a spec cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct SpecError {
    /// The spec file.
    pub file: String,
    /// What is wrong, and where.
    pub message: String,
}

impl GridAxis {
    /// The axis' values, in order.
    pub fn points(&self, name: &str) -> Result<Vec<f64>, String> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        match (&self.values, self.from, self.to, self.step) {
            (Some(v), None, None, None) if !v.is_empty() && finite(v) => Ok(v.clone()),
            (None, Some(a), Some(b), Some(s)) if finite(&[a, b, s]) && s > 0.0 && b >= a => {
                let n = ((b - a) / s + 1e-9).floor() as usize + 1;
                if n > 1_000_000 {
                    return Err(format!("grid.{name}: {n} points is too many"));
                }
                Ok((0..n).map(|i| a + i as f64 * s).collect())
            }
            _ => Err(format!(
                "grid.{name}: give `values = [...]` (finite, not empty) or `from`, `to` >= from and `step` > 0"
            )),
        }
    }
}

impl RandomAxis {
    /// The distribution, checked.
    pub fn distribution(&self, name: &str) -> Result<Distribution, String> {
        match (self.uniform, self.normal) {
            (Some([a, b]), None) if a.is_finite() && b.is_finite() && b >= a => {
                Ok(Distribution::Uniform(a, b))
            }
            (None, Some([m, s])) if m.is_finite() && s.is_finite() && s >= 0.0 => {
                Ok(Distribution::Normal(m, s))
            }
            _ => Err(format!(
                "random.{name}: give `uniform = [low, high]` (low <= high) or `normal = [mean, std_dev]` (std_dev >= 0)"
            )),
        }
    }
}

impl Spec {
    /// Reads and checks a spec file.
    pub fn load(path: &Path) -> Result<(Spec, String), SpecError> {
        let err = |message: String| SpecError {
            file: path.display().to_string(),
            message,
        };
        let text = rmp_log::files::read_text(path, rmp_log::files::CONFIG)
            .map_err(|e| err(format!("cannot read: {e}")))?;
        let spec = Self::parse(&text).map_err(err)?;
        Ok((spec, text))
    }

    /// Parses and checks a spec's text.
    pub fn parse(text: &str) -> Result<Spec, String> {
        let spec: Spec = toml::from_str(text).map_err(|e| e.to_string())?;
        spec.check()?;
        Ok(spec)
    }

    /// The base configuration's path, relative to the spec file's folder.
    pub fn config_path(&self, spec_path: &Path) -> Option<PathBuf> {
        let c = self.config.as_ref()?;
        Some(match spec_path.parent() {
            Some(dir) if c.is_relative() && !dir.as_os_str().is_empty() => dir.join(c),
            _ => c.clone(),
        })
    }

    fn check(&self) -> Result<(), String> {
        if self.controllers.is_empty() {
            return Err("controllers: name at least one".into());
        }
        for c in &self.controllers {
            if !rmp_control::registry::NAMES.contains(&c.as_str()) {
                return Err(format!(
                    "controllers: unknown controller '{c}' (known: {})",
                    rmp_control::registry::NAMES.join(", ")
                ));
            }
        }
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return Err(format!("duration_s: must be > 0, got {}", self.duration_s));
        }
        if self.samples == 0 {
            return Err("samples: must be >= 1".into());
        }
        if !(self.settle_band_rad.is_finite() && self.settle_band_rad > 0.0) {
            return Err("settle_band_rad: must be > 0".into());
        }
        for (k, a) in &self.grid {
            check_key(k)?;
            a.points(k)?;
            if self.random.contains_key(k) {
                return Err(format!("{k}: both a grid and a random axis"));
            }
        }
        for (k, a) in &self.random {
            check_key(k)?;
            a.distribution(k)?;
        }
        for name in self.axis_names() {
            let is_var = !name.contains('.');
            if is_var
                && !self
                    .faults
                    .iter()
                    .any(|f| f.contains(&format!("{{{name}}}")))
            {
                return Err(format!(
                    "axis '{name}' is neither a configuration key (dotted) nor used by a fault as {{{name}}}"
                ));
            }
        }
        if let Some([a, b]) = &self.heatmap
            && (!self.grid.contains_key(a) || !self.grid.contains_key(b) || a == b)
        {
            return Err(format!(
                "heatmap: [\"{a}\", \"{b}\"] must be two different grid axes"
            ));
        }
        Ok(())
    }

    /// Every axis name, grid first (in key order), then random.
    pub fn axis_names(&self) -> Vec<&str> {
        self.grid
            .keys()
            .chain(self.random.keys())
            .map(String::as_str)
            .collect()
    }

    /// The axis (index in [`Spec::axis_names`]) whose value is the size of an `impulse` fault,
    /// if one is: the push-recovery summary's axis.
    pub fn impulse_axis(&self) -> Option<usize> {
        self.axis_names().iter().position(|name| {
            !name.contains('.')
                && self.faults.iter().any(|f| {
                    f.split([',', ';']).any(|one| {
                        let one = one.trim();
                        one.starts_with("impulse@") && one.ends_with(&format!("={{{name}}}"))
                    })
                })
        })
    }

    /// The heat map's axes, if the sweep has two grid axes.
    pub fn heatmap_axes(&self) -> Option<[String; 2]> {
        if let Some(h) = &self.heatmap {
            return Some(h.clone());
        }
        let mut k = self.grid.keys();
        Some([k.next()?.clone(), k.next()?.clone()])
    }
}

/// The keys a sweep sets itself, and names that are not keys.
fn check_key(k: &str) -> Result<(), String> {
    const OWN: [&str; 5] = [
        "run.controller",
        "run.mode",
        "run.seed",
        "run.duration_s",
        "sim.faults",
    ];
    if OWN.contains(&k) {
        return Err(format!(
            "{k}: set by the sweep itself (controllers, mode, seed, duration_s, faults)"
        ));
    }
    if k.is_empty() || k.split('.').any(str::is_empty) || k.contains(['{', '}', '=', ' ']) {
        return Err(format!("'{k}': not a usable axis name"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: &str = r#"
controllers = ["lqr-regulator"]
faults = ["impulse@2={j}"]
[grid]
j = { from = 10, to = 12, step = 1 }
"sim.robot.pendulum.mass_kg" = { values = [50.0, 60.0] }
[random]
"sim.robot.pendulum.com_distance_m" = { normal = [0.48, 0.01] }
"#;

    #[test]
    fn a_spec_reads_with_its_defaults() {
        let s = Spec::parse(OK).unwrap();
        assert_eq!(s.seed, 1);
        assert_eq!(s.samples, 1);
        assert_eq!(s.grid["j"].points("j").unwrap(), [10.0, 11.0, 12.0]);
        assert_eq!(
            s.heatmap_axes(),
            Some(["j".to_string(), "sim.robot.pendulum.mass_kg".to_string()])
        );
    }

    #[test]
    fn bad_specs_say_what() {
        let bad = |t: &str, want: &str| {
            let e = Spec::parse(t).unwrap_err();
            assert!(e.contains(want), "{e}");
        };
        bad("controllers = []", "at least one");
        bad("controllers = [\"nope\"]", "unknown controller 'nope'");
        bad(
            "controllers = [\"lqr-regulator\"]\n[grid]\nj = { values = [1.0] }",
            "neither a configuration key",
        );
        bad(
            "controllers = [\"lqr-regulator\"]\n[grid]\n\"run.seed\" = { values = [1.0] }",
            "set by the sweep",
        );
        bad(
            "controllers = [\"lqr-regulator\"]\n[random]\n\"a.b\" = { uniform = [2.0, 1.0] }",
            "low <= high",
        );
        bad(
            "controllers = [\"lqr-regulator\"]\n[grid]\n\"a.b\" = { from = 1.0, to = 2.0 }",
            "grid.a.b",
        );
    }
}
