//! `rmp model lqr`: the LQR gain of the tractor model (thesis (3.21)–(3.22), chapter 7).
//!
//! `rmp model lqr --q 100,100,100,100,100,100 --r 1,1 [--dt 0.01] [--config robot.toml]
//! [--input-map body-reaction|thesis-printed] --json` prints `{"K": [[...], [...]], ...}`:
//! `τ = −K z` with z = [x, theta, alpha, x_dot, theta_dot, alpha_dot] and rows
//! [tau_left, tau_right], the order of `rmp model linearize`. Without `--dt` the continuous
//! Riccati equation (CARE) is solved, with `--dt` the discrete one (DARE) on the zero-order-hold
//! model. The solvers are rmp-control's ([`rmp_control::riccati`]).

use std::io::Write;
use std::process::ExitCode;

use rmp_control::riccati::{RiccatiError, solve_care, solve_dare};
use rmp_control::tractor::lqr::{tractor_model, zoh};
use rmp_model::nalgebra::{DMatrix, DVector};
use rmp_model::{INPUT_NAMES, STATE_NAMES};
use serde::Serialize;

use crate::cmd::model::{ModelError, ModelOptions};

/// Arguments of `rmp model lqr`.
#[derive(Debug, clap::Args)]
pub struct LqrArgs {
    /// Shared options (`--config`, `--input-map`, `--json`).
    #[command(flatten)]
    pub model: ModelOptions,
    /// diag(Q): six weights in state order [x, theta, alpha, x_dot, theta_dot, alpha_dot].
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "100,100,100,100,100,100",
        allow_negative_numbers = true
    )]
    pub q: Vec<f64>,
    /// diag(R): two weights in input order [tau_left, tau_right].
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1,1",
        allow_negative_numbers = true
    )]
    pub r: Vec<f64>,
    /// Design a discrete LQR (DARE) for this sample period, s; default: continuous (CARE).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub dt: Option<f64>,
}

/// Errors of `rmp model lqr`.
#[derive(Debug, thiserror::Error)]
pub enum LqrError {
    /// A weight list has the wrong length or an invalid entry.
    #[error("{flag}: {reason}")]
    Weights {
        /// `--q` or `--r` (with the index, e.g. `--q[5]`).
        flag: String,
        /// What is wrong.
        reason: String,
    },
    /// `--dt` is not finite and positive.
    #[error("--dt {0}: must be finite and > 0")]
    Dt(f64),
    /// The model could not be built for these parameters.
    #[error("model: {0}")]
    Model(String),
    /// The Riccati equation has no stabilising solution for these weights.
    #[error("Riccati equation: {0}")]
    Riccati(#[from] RiccatiError),
}

/// The JSON document of `rmp model lqr --json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LqrReport {
    /// The gain, rows [tau_left, tau_right], columns in state order; τ = −K z.
    #[serde(rename = "K")]
    pub k: Vec<Vec<f64>>,
    /// State names (the columns).
    pub state: [&'static str; 6],
    /// Input names (the rows).
    pub input: [&'static str; 2],
    /// `continuous` or `discrete`.
    pub design: &'static str,
    /// Sample period of a discrete design, s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt_s: Option<f64>,
    /// Relative residual of the Riccati solution that was verified.
    pub relative_residual: f64,
}

fn check_weights(flag: &str, w: &[f64], n: usize, strictly: bool) -> Result<(), LqrError> {
    if w.len() != n {
        return Err(LqrError::Weights {
            flag: flag.to_string(),
            reason: format!("needs {n} comma-separated values, got {}", w.len()),
        });
    }
    for (i, v) in w.iter().enumerate() {
        let ok = v.is_finite() && if strictly { *v > 0.0 } else { *v >= 0.0 };
        if !ok {
            return Err(LqrError::Weights {
                flag: format!("{flag}[{i}]"),
                reason: format!(
                    "must be finite and {} 0, got {v}",
                    if strictly { ">" } else { ">=" }
                ),
            });
        }
    }
    Ok(())
}

/// Designs the gain for the given options.
pub fn lqr_report(args: &LqrArgs) -> Result<LqrReport, ModelError> {
    check_weights("--q", &args.q, 6, false)?;
    check_weights("--r", &args.r, 2, true)?;
    let params = args.model.parameters()?;
    let (a, b) = tractor_model(&params, args.model.input_map.into())
        .map_err(|e| LqrError::Model(e.to_string()))?;
    let q = DMatrix::from_diagonal(&DVector::from_column_slice(&args.q));
    let r = DMatrix::from_diagonal(&DVector::from_column_slice(&args.r));
    let (sol, design) = match args.dt {
        None => (
            solve_care(&a, &b, &q, &r).map_err(LqrError::from)?,
            "continuous",
        ),
        Some(dt) if dt.is_finite() && dt > 0.0 => {
            let (ad, bd) = zoh(&a, &b, dt);
            (
                solve_dare(&ad, &bd, &q, &r).map_err(LqrError::from)?,
                "discrete",
            )
        }
        Some(dt) => return Err(LqrError::Dt(dt).into()),
    };
    Ok(LqrReport {
        k: (0..2)
            .map(|i| (0..6).map(|j| sol.k[(i, j)]).collect())
            .collect(),
        state: STATE_NAMES,
        input: INPUT_NAMES,
        design,
        dt_s: args.dt,
        relative_residual: sol.relative_residual,
    })
}

/// Runs `rmp model lqr`, writing to `out`.
pub fn run(args: LqrArgs, out: &mut impl Write) -> Result<ExitCode, ModelError> {
    let report = lqr_report(&args)?;
    if args.model.json {
        serde_json::to_writer(&mut *out, &report).map_err(std::io::Error::from)?;
        writeln!(out)?;
    } else {
        writeln!(
            out,
            "LQR ({}), input map {:?}; tau = -K z, relative residual {:.1e}",
            report.design,
            rmp_model::InputMap::from(args.model.input_map),
            report.relative_residual
        )?;
        write!(out, "{:>10}", "")?;
        for s in STATE_NAMES {
            write!(out, " {s:>12}")?;
        }
        writeln!(out)?;
        for (name, row) in INPUT_NAMES.iter().zip(&report.k) {
            write!(out, "{name:>10}")?;
            for v in row {
                write!(out, " {v:>12.5}")?;
            }
            writeln!(out)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cmd::model::InputMapArg;

    fn args(q: &[f64], r: &[f64], dt: Option<f64>, map: InputMapArg) -> LqrArgs {
        LqrArgs {
            model: ModelOptions {
                config: None,
                input_map: map,
                json: true,
            },
            q: q.to_vec(),
            r: r.to_vec(),
            dt,
        }
    }

    #[test]
    fn json_has_k_with_the_thesis_columns() {
        let a = args(&[100.0; 6], &[1.0; 2], None, InputMapArg::ThesisPrinted);
        let mut buf = Vec::new();
        run(a, &mut buf).expect("runs");
        let v: serde_json::Value = serde_json::from_slice(&buf).expect("json");
        let k = v["K"].as_array().expect("K");
        assert_eq!(k.len(), 2);
        assert_eq!(k[0].as_array().map(Vec::len), Some(6));
        // The x and θ columns of the printed §7.1.1 gain: −7.0711, ∓7.0711.
        let k00 = k[0][0].as_f64().expect("number");
        let k01 = k[0][1].as_f64().expect("number");
        let k11 = k[1][1].as_f64().expect("number");
        assert!(
            (k00 + 7.0711).abs() < 1e-3
                && (k01 + 7.0711).abs() < 1e-3
                && (k11 - 7.0711).abs() < 1e-3
        );
        assert!(v["relative_residual"].as_f64().expect("residual") < 1e-8);
    }

    #[test]
    fn discrete_design_and_errors() {
        let r = lqr_report(&args(
            &[100.0; 6],
            &[1.0; 2],
            Some(0.01),
            InputMapArg::BodyReaction,
        ))
        .expect("discrete");
        assert_eq!(r.design, "discrete");
        let e = lqr_report(&args(
            &[100.0; 5],
            &[1.0; 2],
            None,
            InputMapArg::BodyReaction,
        ))
        .expect_err("short q");
        assert!(e.to_string().contains("--q"), "{e}");
        let e = lqr_report(&args(
            &[100.0; 6],
            &[1.0, 0.0],
            None,
            InputMapArg::BodyReaction,
        ))
        .expect_err("zero r");
        assert!(e.to_string().contains("--r[1]"), "{e}");
        let e = lqr_report(&args(
            &[100.0; 6],
            &[1.0; 2],
            Some(-1.0),
            InputMapArg::BodyReaction,
        ))
        .expect_err("bad dt");
        assert!(e.to_string().contains("--dt"), "{e}");
    }
}
