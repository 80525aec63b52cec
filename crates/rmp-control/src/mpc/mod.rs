//! Constrained linear MPC on clarabel.
//!
//! - [`balance`] (`mpc-balance`): tractor mode, on the discretised linear tractor model with the
//!   command integrators of (7.2) as extra states: hard limits on v_c, ω_c, on their rate of
//!   change and on the wheel torques, a soft pitch limit (slack with an exact penalty), DARE
//!   terminal cost; LQR fallback on any solver status other than `Solved`.
//! - [`tracker`] (`mpc-tracker`): self-balance mode, trajectory tracking on the unicycle
//!   linearised along the reference (time-varying error model) plus the balancing robot's
//!   forward-velocity lag, hard limits on (v_c, ω_c) and their rate.
//!
//! Both keep one persistent [`clarabel::solver::DefaultSolver`] with presolve off, build its QP
//! once and each cycle overwrite only numeric data in place — the sparsity never changes.
//! `mpc-tracker` builds a sparse QP (states and inputs of the whole horizon as variables,
//! dynamics as equality rows; `update_b`, `update_A`); `mpc-balance`, whose model is
//! time-invariant, a condensed one (states eliminated; `update_q`, `update_b`). Both skip the
//! solver when the unconstrained optimum is feasible (it is then the QP's optimum): a fixed gain
//! for `mpc-balance`, a Riccati recursion along the reference for `mpc-tracker`. The solver's
//! time limit is the time left
//! in the cycle ([`crate::Controller::set_time_budget`]), capped by the config.

pub mod balance;
pub mod tracker;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, SolverStatus};

/// Triplets (row, col, value) assembled into a CSC matrix, remembering where each triplet
/// landed so its value can be overwritten later in the solver's data.
#[derive(Debug, Default, Clone)]
pub(crate) struct SparseBuilder {
    rows: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
}

/// A handle to one entry of a [`SparseBuilder`] matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Entry(usize);

impl SparseBuilder {
    /// Add an entry (structural even if `value` is zero). Duplicates are not allowed.
    pub(crate) fn push(&mut self, row: usize, col: usize, value: f64) -> Entry {
        self.rows.push(row);
        self.cols.push(col);
        self.vals.push(value);
        Entry(self.vals.len() - 1)
    }

    /// Build the matrix and the map from entry handle to position in `nzval`.
    pub(crate) fn build(&self, m: usize, n: usize) -> (CscMatrix<f64>, Vec<usize>) {
        let mut order: Vec<usize> = (0..self.vals.len()).collect();
        order.sort_by_key(|&i| (self.cols[i], self.rows[i]));
        let mut colptr = vec![0usize; n + 1];
        let mut rowval = Vec::with_capacity(order.len());
        let mut nzval = Vec::with_capacity(order.len());
        let mut pos = vec![0usize; order.len()];
        for (k, &i) in order.iter().enumerate() {
            colptr[self.cols[i] + 1] += 1;
            rowval.push(self.rows[i]);
            nzval.push(self.vals[i]);
            pos[i] = k;
        }
        for c in 0..n {
            colptr[c + 1] += colptr[c];
        }
        (CscMatrix::new(m, n, colptr, rowval, nzval), pos)
    }
}

/// Solver settings for the MPCs: quiet, presolve off (so in-place data updates are allowed),
/// no structural-zero dropping.
pub(crate) fn mpc_settings(max_iter: u32, time_limit_s: f64) -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        presolve_enable: false,
        input_sparse_dropzeros: false,
        max_iter,
        time_limit: time_limit_s,
        // 1e-6 is far below what a 10 ms actuation step resolves, and reaches `Solved` near the
        // origin where the objective is ~0 (at 1e-8 the solver often stops `AlmostSolved`).
        tol_gap_abs: 1e-6,
        tol_gap_rel: 1e-6,
        tol_feas: 1e-6,
        tol_ktratio: 1e-5,
        iterative_refinement_enable: false,
        ..DefaultSettings::default()
    }
}

/// Clarabel 0.11 checks its time limit against the sum of all its top-level timers, and two of
/// them never restart: "setup" (construction) and "post-process" (accumulates over every
/// solve). On a persistent solver the limit would then fire spuriously after a few thousand
/// solves. Zero them before each solve (no allocation: the timers exist after the first solve).
pub(crate) fn restart_solver_clock(solver: &mut clarabel::solver::DefaultSolver<f64>) {
    if let Some(t) = solver.timers.as_mut() {
        t.reset_timer("setup");
        t.reset_timer("post-process");
    }
}

/// Clarabel's status as a static name (for events and signals).
pub fn status_name(s: SolverStatus) -> &'static str {
    match s {
        SolverStatus::Unsolved => "unsolved",
        SolverStatus::Solved => "solved",
        SolverStatus::PrimalInfeasible => "primal-infeasible",
        SolverStatus::DualInfeasible => "dual-infeasible",
        SolverStatus::AlmostSolved => "almost-solved",
        SolverStatus::AlmostPrimalInfeasible => "almost-primal-infeasible",
        SolverStatus::AlmostDualInfeasible => "almost-dual-infeasible",
        SolverStatus::MaxIterations => "max-iterations",
        SolverStatus::MaxTime => "max-time",
        SolverStatus::NumericalError => "numerical-error",
        SolverStatus::InsufficientProgress => "insufficient-progress",
        SolverStatus::CallbackTerminated => "callback-terminated",
    }
}

/// Solver statistics an MPC keeps for reports.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MpcStats {
    /// Steps solved.
    pub solves: u64,
    /// Steps where the fallback was used.
    pub fallbacks: u64,
    /// Solve time of the last step (s, clarabel's own measurement).
    pub last_solve_time_s: f64,
    /// Iterations of the last step.
    pub last_iterations: u32,
}

/// The time limit handed to the solver: the budget minus a margin for the code around the
/// solve, capped at `max_s`, at least 100 µs; quantised to 50 µs so that a settings update
/// (which clones clarabel's settings and so allocates) is rare. An infinite budget (virtual
/// time) lifts the limit: the iteration cap alone bounds the solve.
pub(crate) fn quantised_time_limit(budget_s: Option<f64>, max_s: f64) -> f64 {
    let raw = match budget_s {
        Some(f64::INFINITY) => return f64::INFINITY,
        Some(b) if b.is_finite() => (0.9 * b).min(max_s),
        _ => max_s,
    };
    let q = 50e-6;
    ((raw / q).floor() * q).max(100e-6)
}

#[cfg(test)]
mod tests {
    use super::quantised_time_limit;

    #[test]
    fn time_limit_from_the_budget() {
        // No budget: the cap. A budget: 90 % of it, capped, quantised down to 50 µs, ≥ 100 µs.
        assert_eq!(quantised_time_limit(None, 0.008), 0.008);
        assert!((quantised_time_limit(Some(0.005), 0.008) - 0.0045).abs() < 1e-12);
        assert_eq!(quantised_time_limit(Some(0.5), 0.008), 0.008);
        assert!((quantised_time_limit(Some(1e-6), 0.008) - 100e-6).abs() < 1e-12);
        assert_eq!(quantised_time_limit(Some(f64::NAN), 0.008), 0.008);
        // Virtual time: no wall-clock limit at all.
        assert_eq!(
            quantised_time_limit(Some(f64::INFINITY), 0.008),
            f64::INFINITY
        );
    }
}
