//! `mpc-balance`: constrained linear MPC for tractor mode.
//!
//! # Model
//! The linear tractor model (rmp-model's linearisation, z = [x, θ, α, ẋ, θ̇, α̇], τ = [τ_l, τ_r])
//! augmented with the command integrators of (7.2), `v̇_c = (τ_l + τ_r)/(r m)` and
//! `ω̇_c = L(τ_r − τ_l)/(r I_z)`, so ξ = [z, v_c, ω_c] (8 states), discretised by zero-order
//! hold at `dt_s`. The command the RMP receives is then a state of the model, and limits on
//! the command and on its rate are constraints on states and inputs.
//!
//! # QP (horizon N)
//! minimise `½ Σ_{k=1}^{N−1} z_kᵀQz_k + ½ z_Nᵀ P z_N + ½ Σ_{k=0}^{N−1} τ_kᵀRτ_k + ρ₁ s + ½ρ₂ s²`
//! subject to `ξ_{k+1} = A_d ξ_k + B_d τ_k` and, hard,
//! `|τ_l|, |τ_r| ≤ τ_max` (peak wheel torque), `|τ_l + τ_r| ≤ a_max r m` and
//! `|τ_r − τ_l| ≤ α_max r I_z / L` (the rate limits of v_c, ω_c), `|v_c| ≤ v_max`, `|ω_c| ≤ ω_max`;
//! soft, `|α_k| ≤ α_soft + s`, `s ≥ 0` (one slack for the horizon). P solves the DARE of the
//! 6-state (A_d, B_d, Q, R), so with inactive constraints the MPC is the discrete LQR. v_c and
//! ω_c carry no weight: they integrate the same torques as ẋ, α̇ and θ̇, so one combination of
//! each is conserved and cannot be regulated (the augmented pair is not stabilisable). τ = 0
//! always satisfies the hard constraints (v_c, ω_c stay where they are), so the QP is always
//! feasible.
//!
//! # Condensed form
//! The model is time-invariant and only ξ_0 changes from step to step, so the states are
//! eliminated (`CondensedQp`): ξ_k is an affine function of ξ_0 and the inputs. The variables
//! are the cumulative inputs `w_k = Σ_{j<k} u_j` (k = 1..N) in the sum/difference basis
//! u = (τ_l + τ_r, τ_r − τ_l), the scaled pitch a_k = √ρ₂ α_k of each step (defined by one
//! equality row with k + 1 entries, so the soft limit `±a_k − ŝ ≤ √ρ₂ α_soft` is two 2-entry
//! rows), then the slack ŝ = √ρ₂ s: the rate rows touch two variables, the command rows one (v_c
//! and ω_c at step k are ξ_0's plus a multiple of w_k), and the Hessian is block diagonal
//! (fore/aft–pitch and yaw decouple in this basis). P and A are constant; per step only
//! `q = F ξ_0` and the ξ_0-dependent entries of `b` are written in place (`update_q`,
//! `update_b`, no allocation). 61 variables, 221 rows, 421 + 547 non-zeros at N = 20 (the
//! sparse form had 181 variables and 441 rows). With the √ρ₂ scaling and clarabel's
//! equilibration off a solve takes 7–8 interior-point iterations. A unit test checks the first
//! move against the sparse form's.
//!
//! # Two independent QPs
//! In the sum/difference basis fore/aft–pitch (σ, the pitches, the slack) and yaw (δ) share no
//! cost term and — unless the per-wheel torque rows are needed — no row, so
//! `CondensedQp::split` makes them two QPs (21 + 20 input variables) with a solver each; their
//! optima together are the whole QP's (unit-tested). A push fore/aft then needs the solver for
//! the fore/aft QP only. Each solver gets half the step's time limit; the `iterations` and
//! `solve_time_s` signals are the sums over the QPs solved; any QP not `Solved` means the
//! fallback for the step.
//!
//! # Unconstrained shortcut
//! With s = 0 and no constraints, the optimum is `w* = G ξ_0` (G constant, from a Cholesky
//! factor of the Hessian). When `w*` satisfies every row it is the QP's exact optimum (the KKT
//! conditions hold with zero multipliers, and ρ₁ ≥ 0 on `s ≥ 0`) and clarabel is not called; its
//! first move is the DARE LQR's. It is tried per QP: near balance every step takes it (≈1.5 µs
//! instead of ≈0.4 ms); `unconstrained_shortcut = false` sends every step through the solvers.
//!
//! # Fallback
//! Any status other than `Solved` (including `AlmostSolved` and `MaxTime`) uses the LQR
//! torque `−K z` (CARE, same Q, R) projected onto the hard input box instead; the event is
//! reported ([`ControllerEvent::MpcFallback`]) and counted ([`MpcBalance::stats`]). Either way
//! the torque goes through (7.2), whose integrals are clamped to the command limits, so the hard
//! limits hold on every step.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use nalgebra::{DMatrix, SMatrix};
use rmp_model::{InputMap, Parameters};
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, finite, non_negative, positive};
use crate::controller::{
    ControlFault, Controller, ControllerEvent, Signal, check_observation, wrap_angle,
};
use crate::mpc::{
    MpcStats, SparseBuilder, mpc_settings, quantised_time_limit, restart_solver_clock, status_name,
};
use crate::observation::{Observation, VelocityCommand};
use crate::riccati::solve_dare;
use crate::safety::CommandLimits;
use crate::tractor::lqr::{LqrDesign, design_gain, tractor_model, zoh};
use crate::tractor::{ConversionMasses, TorqueToVelocity, tractor_state};

const NX: usize = 8;
const NU: usize = 2;

/// Configuration of [`MpcBalance`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcBalanceConfig {
    /// Prediction horizon N (steps).
    pub horizon: usize,
    /// Prediction step (s); also the conversion's nominal period.
    pub dt_s: f64,
    /// diag(Q) on z = [x, θ, α, ẋ, θ̇, α̇] (default: the LQR's 100 each).
    pub q_diag: [f64; 6],
    /// diag(R) on [τ_l, τ_r].
    pub r_diag: [f64; 2],
    /// Which model the design uses.
    pub input_map: InputMap,
    /// Soft pitch limit α_soft (rad). Default 15°.
    pub pitch_soft_limit_rad: f64,
    /// ρ₁, linear penalty on the pitch slack (exact-penalty weight).
    pub slack_linear_weight: f64,
    /// ρ₂, quadratic penalty on the pitch slack.
    pub slack_quadratic_weight: f64,
    /// Upper bound on the solver time limit (s); the cycle budget lowers it.
    pub max_solve_time_s: f64,
    /// Solver iteration limit.
    pub max_iterations: u32,
    /// First try the QP's unconstrained optimum (a constant gain on ξ_0, no solver call) and
    /// use it when it satisfies every constraint — it is then the QP's exact optimum. Off: every
    /// step goes through clarabel.
    pub unconstrained_shortcut: bool,
    /// Setpoint for x_r (m).
    pub setpoint_x_m: f64,
    /// Setpoint for θ (rad).
    pub setpoint_theta_rad: f64,
    /// Command limits: hard constraints on v_c, ω_c and their rates.
    pub limits: CommandLimits,
}

impl Default for MpcBalanceConfig {
    fn default() -> Self {
        Self {
            horizon: 20,
            dt_s: 0.01,
            q_diag: [100.0; 6],
            r_diag: [1.0; 2],
            input_map: InputMap::default(),
            pitch_soft_limit_rad: 15f64.to_radians(),
            slack_linear_weight: 1e4,
            slack_quadratic_weight: 1e4,
            max_solve_time_s: 0.008,
            max_iterations: 50,
            unconstrained_shortcut: true,
            setpoint_x_m: 0.0,
            setpoint_theta_rad: 0.0,
            limits: CommandLimits::RMP100,
        }
    }
}

impl MpcBalanceConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        if !(1..=200).contains(&self.horizon) {
            return Err(ConfigError::invalid(
                "horizon",
                format!("must be 1..=200 steps, got {}", self.horizon),
            ));
        }
        positive("dt_s", self.dt_s)?;
        positive("pitch_soft_limit_rad", self.pitch_soft_limit_rad)?;
        non_negative("slack_linear_weight", self.slack_linear_weight)?;
        positive("slack_quadratic_weight", self.slack_quadratic_weight)?;
        positive("max_solve_time_s", self.max_solve_time_s)?;
        if self.max_iterations == 0 {
            return Err(ConfigError::invalid("max_iterations", "must be > 0"));
        }
        finite("setpoint_x_m", self.setpoint_x_m)?;
        finite("setpoint_theta_rad", self.setpoint_theta_rad)?;
        self.limits.validate().map_err(|e| e.within("limits"))
    }
}

/// The hard input box: per-wheel torque, sum and difference bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputBox {
    /// |τ_l|, |τ_r| ≤ this (N·m).
    pub torque_nm: f64,
    /// |τ_l + τ_r| ≤ this (N·m): the v_c rate limit.
    pub sum_nm: f64,
    /// |τ_r − τ_l| ≤ this (N·m): the ω_c rate limit.
    pub diff_nm: f64,
}

impl InputBox {
    /// Project a torque pair into the box (per wheel, then sum and difference; each stage only
    /// shrinks magnitudes, so the result satisfies all three).
    pub fn project(&self, tau: [f64; 2]) -> [f64; 2] {
        let t = self.torque_nm;
        let (l, r) = (tau[0].clamp(-t, t), tau[1].clamp(-t, t));
        let sum = (l + r).clamp(-self.sum_nm, self.sum_nm);
        let diff = (r - l).clamp(-self.diff_nm, self.diff_nm);
        [0.5 * (sum - diff), 0.5 * (sum + diff)]
    }

    /// Whether `tau` satisfies the box up to `tol`.
    pub fn contains(&self, tau: [f64; 2], tol: f64) -> bool {
        tau[0].abs() <= self.torque_nm + tol
            && tau[1].abs() <= self.torque_nm + tol
            && (tau[0] + tau[1]).abs() <= self.sum_nm + tol
            && (tau[1] - tau[0]).abs() <= self.diff_nm + tol
    }
}

/// τ = S·u with u = (σ, δ) = (τ_l + τ_r, τ_r − τ_l): the input basis in which the fore/aft–pitch
/// and the yaw dynamics decouple (so the condensed Hessian is block diagonal).
const SUM_DIFF: [[f64; 2]; 2] = [[0.5, -0.5], [0.5, 0.5]];

/// The discretised model, costs and limits both QP formulations are built from.
#[derive(Debug, Clone)]
pub(crate) struct Design {
    /// A_d of ξ = [z, v_c, ω_c] (8×8).
    pub(crate) ad: DMatrix<f64>,
    /// B_d (8×2).
    pub(crate) bd: DMatrix<f64>,
    /// DARE solution of the 6-state model (terminal cost).
    pub(crate) terminal: DMatrix<f64>,
    /// The fallback gain (CARE).
    pub(crate) lqr_k: SMatrix<f64, 2, 6>,
    /// The hard input box.
    pub(crate) input_box: InputBox,
    /// The (7.2) constants.
    pub(crate) masses: ConversionMasses,
}

impl Design {
    pub(crate) fn new(cfg: &MpcBalanceConfig, params: &Parameters) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let (a6, b6) = tractor_model(params, cfg.input_map)?;
        let masses = ConversionMasses::from_parameters(params);
        masses.validate().map_err(|e| e.within("parameters"))?;
        let (ks, kd) = (
            masses.accel_per_torque_sum(),
            masses.yaw_accel_per_torque_diff(),
        );
        // Continuous augmented model.
        let mut a = DMatrix::<f64>::zeros(NX, NX);
        a.view_mut((0, 0), (6, 6)).copy_from(&a6);
        let mut b = DMatrix::<f64>::zeros(NX, NU);
        b.view_mut((0, 0), (6, 2)).copy_from(&b6);
        b[(6, 0)] = ks;
        b[(6, 1)] = ks;
        b[(7, 0)] = -kd;
        b[(7, 1)] = kd;
        let (ad, bd) = zoh(&a, &b, cfg.dt_s);
        // v_c, ω_c are not weighted: with (7.2) they integrate the same torques as ẋ, α̇ and θ̇,
        // so c₁v_c + c₂ẋ + c₃α̇ and ω_c − (k_d/b₂)θ̇ are conserved (uncontrollable modes at
        // λ = 0). The terminal cost is the DARE solution of the 6-state model.
        for (i, v) in cfg.q_diag.iter().enumerate() {
            non_negative(&format!("q_diag[{i}]"), *v)?;
        }
        for (i, v) in cfg.r_diag.iter().enumerate() {
            positive(&format!("r_diag[{i}]"), *v)?;
        }
        let q6 = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&cfg.q_diag));
        let r = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&cfg.r_diag));
        let ad6 = ad.view((0, 0), (6, 6)).into_owned();
        let bd6 = bd.view((0, 0), (6, NU)).into_owned();
        let terminal = solve_dare(&ad6, &bd6, &q6, &r)
            .map_err(|e| design_error(e.to_string()))?
            .x;
        let lqr = design_gain(
            &a6,
            &b6,
            &cfg.q_diag,
            &cfg.r_diag,
            LqrDesign::Continuous,
            cfg.dt_s,
        )?;
        let lqr_k = SMatrix::<f64, 2, 6>::from_fn(|i, j| lqr[(i, j)]);
        let input_box = InputBox {
            torque_nm: params.limits.peak_wheel_torque_nm(),
            sum_nm: cfg.limits.max_accel_m_s2 / ks,
            diff_nm: cfg.limits.max_yaw_accel_rad_s2 / kd,
        };
        Ok(Self {
            ad,
            bd,
            terminal,
            lqr_k,
            input_box,
            masses,
        })
    }

    /// Whether the per-wheel rows |τ_l|, |τ_r| ≤ τ_max are needed: they are left out when the
    /// sum and difference bounds already imply them (|τ| ≤ (sum + diff)/2), as with the
    /// default rate limits.
    pub(crate) fn wheel_rows(&self) -> bool {
        0.5 * (self.input_box.sum_nm + self.input_box.diff_nm) > self.input_box.torque_nm
    }

    /// The hard input rows `g·τ ≤ bound` on one τ_k.
    pub(crate) fn input_rows(&self) -> impl Iterator<Item = ([f64; 2], f64)> + '_ {
        let bx = self.input_box;
        let wheel = self.wheel_rows();
        [
            ([1.0, 0.0], bx.torque_nm),
            ([-1.0, 0.0], bx.torque_nm),
            ([0.0, 1.0], bx.torque_nm),
            ([0.0, -1.0], bx.torque_nm),
            ([1.0, 1.0], bx.sum_nm),
            ([-1.0, -1.0], bx.sum_nm),
            ([-1.0, 1.0], bx.diff_nm),
            ([1.0, -1.0], bx.diff_nm),
        ]
        .into_iter()
        .enumerate()
        .filter(move |(i, _)| wheel || *i >= 4)
        .map(|(_, row)| row)
    }
}

fn design_error(message: String) -> ConfigError {
    ConfigError::Design {
        what: "mpc-balance".into(),
        message,
    }
}

/// The condensed QP: the states are eliminated (ξ_k is an affine function of ξ_0 and the
/// inputs), so only the cost's linear term and the constraints' right-hand side depend on ξ_0,
/// both linearly; the matrices are constant.
///
/// Variables: the cumulative inputs `w_k = Σ_{j<k} u_j` (k = 1..N) in the sum/difference basis
/// u = (σ, δ), τ = S·u, the scaled pitches a_k, then the scaled pitch slack ŝ. In these
/// coordinates the input rows (τ_k = S(w_{k+1} − w_k)) touch two variables and the command rows
/// (v_c and ω_c at step k are ξ_0's plus B_c·S·w_k) one.
#[derive(Debug, Clone)]
pub(crate) struct CondensedQp {
    /// The first `n_eq` rows are equalities (the scaled pitch of each step), the others `≤`.
    pub(crate) n_eq: usize,
    /// Cost Hessian (upper triangle, CSC).
    pub(crate) p: CscMatrix<f64>,
    /// q = q_const + q_gain·ξ_0.
    pub(crate) q_const: Vec<f64>,
    pub(crate) q_gain: Vec<[f64; NX]>,
    /// Constraint matrix: `A y = b` (zero cone) on the first `n_eq` rows, `A y ≤ b`
    /// (nonnegative cone `b − A y ≥ 0`) on the others.
    pub(crate) a: CscMatrix<f64>,
    /// b = b_const, plus `gain·ξ_0` on the listed rows.
    pub(crate) b_const: Vec<f64>,
    pub(crate) b_gain: Vec<(usize, [f64; NX])>,
    /// Index of the slack variable (None in a part without it).
    pub(crate) slack: Option<usize>,
    /// The slack variable's unit (rad): s = slack_unit · x[slack].
    pub(crate) slack_unit: f64,
    /// Index of w_1 in the σ and δ blocks (u_0 = w_1; None in a part without that block).
    pub(crate) first: [Option<usize>; 2],
    /// w* = gain·ξ_0 minimises the cost with s = 0 and no constraints (None: the Hessian
    /// did not factor, no shortcut).
    pub(crate) unconstrained_gain: Option<Vec<[f64; NX]>>,
}

impl CondensedQp {
    pub(crate) fn new(cfg: &MpcBalanceConfig, d: &Design) -> Self {
        let n = cfg.horizon;
        // Columns: w (σ block, δ block), the scaled pitch a_k = √ρ₂ α_k (k = 1..N), the slack.
        let nv = 3 * n + 1;
        let w = |k: usize, j: usize| j * n + (k - 1); // w_k, component j (σ, δ), k = 1..N
        let pitch = |k: usize| 2 * n + (k - 1);
        let slack = 3 * n;
        // Scaling (clarabel's equilibration is off, see `balance_settings`): the slack in units
        // of 1/√ρ₂ (its quadratic cost is then ½ŝ², like a torque's with R = 1) and the pitch rows
        // in the same units (slack coefficient −1). Same constraint set, 7–8 iterations a solve
        // instead of 8–50 (the unscaled slack stalls the solver at short horizons).
        let slack_unit = 1.0 / cfg.slack_quadratic_weight.sqrt();
        let pitch_scale = 1.0 / slack_unit;
        // τ_k = L_k y (rows 2k, 2k + 1).
        let mut l = DMatrix::<f64>::zeros(NU * n, nv);
        for k in 0..n {
            for i in 0..NU {
                for (j, s) in SUM_DIFF[i].iter().enumerate() {
                    l[(NU * k + i, w(k + 1, j))] += s;
                    if k > 0 {
                        l[(NU * k + i, w(k, j))] -= s;
                    }
                }
            }
        }
        // ξ_k = X_k y + O_k ξ_0.
        let mut xk = DMatrix::<f64>::zeros(NX, nv);
        let mut ok = DMatrix::<f64>::identity(NX, NX);
        let mut h = l.transpose()
            * DMatrix::from_fn(NU * n, NU * n, |i, j| {
                if i == j { cfg.r_diag[i % NU] } else { 0.0 }
            })
            * &l;
        h[(slack, slack)] += cfg.slack_quadratic_weight * slack_unit * slack_unit;
        let mut f = DMatrix::<f64>::zeros(nv, NX);
        let q6 = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&cfg.q_diag));
        let mut rows: Vec<(Vec<f64>, f64, Option<[f64; NX]>)> = Vec::new();
        let mut pitch_rows = Vec::new();
        // Input rows on every τ_k.
        for k in 0..n {
            let lk = l.rows(NU * k, NU);
            for (g, bound) in d.input_rows() {
                let coefs: Vec<f64> = (0..nv)
                    .map(|c| g[0] * lk[(0, c)] + g[1] * lk[(1, c)])
                    .collect();
                rows.push((coefs, bound, None));
            }
        }
        let mut state_rows = Vec::new();
        for k in 1..=n {
            xk = &d.ad * &xk + &d.bd * l.rows(NU * (k - 1), NU);
            ok = &d.ad * &ok;
            let weight = if k < n { &q6 } else { &d.terminal };
            let xz = xk.rows(0, 6);
            let oz = ok.rows(0, 6);
            h += xz.transpose() * weight * xz;
            f += xz.transpose() * weight * oz;
            // Command bounds (ξ indices 6, 7).
            for (idx, bound) in [(6, cfg.limits.max_v_m_s), (7, cfg.limits.max_omega_rad_s)] {
                for sign in [1.0, -1.0] {
                    let coefs: Vec<f64> = xk.row(idx).iter().map(|v| sign * v).collect();
                    let gain: [f64; NX] = core::array::from_fn(|j| -sign * ok[(idx, j)]);
                    state_rows.push((coefs, bound, Some(gain)));
                }
            }
            // The scaled pitch, an equality row `a_k − √ρ₂ X_k,α y = √ρ₂ O_k,α ξ_0` (one row
            // with k + 1 entries instead of two in the ± inequalities), and the soft limit
            // `±a_k − ŝ ≤ √ρ₂ α_soft`.
            let mut coefs: Vec<f64> = xk.row(2).iter().map(|v| -pitch_scale * v).collect();
            coefs[pitch(k)] = 1.0;
            let gain: [f64; NX] = core::array::from_fn(|j| pitch_scale * ok[(2, j)]);
            rows.insert(k - 1, (coefs, 0.0, Some(gain)));
            for sign in [1.0, -1.0] {
                let mut coefs = vec![0.0; nv];
                coefs[pitch(k)] = sign;
                coefs[slack] = -pitch_scale * slack_unit;
                pitch_rows.push((coefs, pitch_scale * cfg.pitch_soft_limit_rad, None));
            }
        }
        rows.extend(state_rows);
        rows.extend(pitch_rows);
        let mut s_row = vec![0.0; nv];
        s_row[slack] = -1.0;
        rows.push((s_row, 0.0, None));

        let mut pb = SparseBuilder::default();
        for j in 0..nv {
            for i in 0..=j {
                // Symmetrise against round-off in the products.
                let v = 0.5 * (h[(i, j)] + h[(j, i)]);
                if v != 0.0 {
                    pb.push(i, j, v);
                }
            }
        }
        let (p, _) = pb.build(nv, nv);
        let mut ab = SparseBuilder::default();
        let mut b_const = Vec::with_capacity(rows.len());
        let mut b_gain = Vec::new();
        for (r, (coefs, bound, gain)) in rows.iter().enumerate() {
            for (c, v) in coefs.iter().enumerate() {
                if *v != 0.0 {
                    ab.push(r, c, *v);
                }
            }
            b_const.push(*bound);
            if let Some(g) = gain {
                b_gain.push((r, *g));
            }
        }
        let (a, _) = ab.build(rows.len(), nv);
        // The unconstrained optimum: H_ww w = −F_w ξ_0 (R > 0 makes H_ww positive definite).
        let nw = 2 * n;
        let unconstrained_gain = h.view((0, 0), (nw, nw)).into_owned().cholesky().map(|c| {
            let g = -c.solve(&f.rows(0, nw).into_owned());
            (0..nw)
                .map(|i| core::array::from_fn(|j| g[(i, j)]))
                .collect()
        });
        let mut q_const = vec![0.0; nv];
        q_const[slack] = cfg.slack_linear_weight * slack_unit;
        let q_gain = (0..nv)
            .map(|i| core::array::from_fn(|j| f[(i, j)]))
            .collect();
        Self {
            n_eq: n,
            p,
            q_const,
            q_gain,
            a,
            b_const,
            b_gain,
            slack: Some(slack),
            slack_unit,
            first: [Some(w(1, 0)), Some(w(1, 1))],
            unconstrained_gain,
        }
    }

    /// Write q(ξ_0) and b(ξ_0) into `q`, `b` (no allocation).
    pub(crate) fn data_at(&self, xi0: &[f64; NX], q: &mut [f64], b: &mut [f64]) {
        for ((qi, c), g) in q.iter_mut().zip(&self.q_const).zip(&self.q_gain) {
            *qi = c + dot(g, xi0);
        }
        for (r, g) in &self.b_gain {
            b[*r] = self.b_const[*r] + dot(g, xi0);
        }
    }

    /// The unconstrained optimum w* (with s = 0, and the pitch a* its equality rows give) into
    /// `w` (3N entries) if it satisfies every inequality row (`ab`: scratch, one entry per row).
    /// It is then the QP's optimum: the KKT conditions hold with zero multipliers on every
    /// inequality but `s ≥ 0`, whose multiplier is ρ₁ ≥ 0 (the cost's slope in s at s = 0), and
    /// zero multipliers on the pitch equalities (a_k carries no cost).
    pub(crate) fn unconstrained_at(
        &self,
        xi0: &[f64; NX],
        b: &[f64],
        w: &mut [f64],
        ab: &mut [f64],
    ) -> bool {
        let Some(gain) = &self.unconstrained_gain else {
            return false;
        };
        let nw = gain.len();
        for (wi, g) in w.iter_mut().zip(gain) {
            *wi = dot(g, xi0);
        }
        ab.fill(0.0);
        for (c, wc) in w.iter().enumerate().take(nw) {
            for k in self.a.colptr[c]..self.a.colptr[c + 1] {
                ab[self.a.rowval[k]] += self.a.nzval[k] * wc;
            }
        }
        // The pitch columns: a_k from its equality row (coefficient 1), then its inequalities.
        for (c, wc) in w.iter_mut().enumerate().skip(nw) {
            let (start, end) = (self.a.colptr[c], self.a.colptr[c + 1]);
            let Some(eq) = (start..end).find(|&k| self.a.rowval[k] < self.n_eq) else {
                return false;
            };
            let r = self.a.rowval[eq];
            *wc = (b[r] - ab[r]) / self.a.nzval[eq];
            for k in start..end {
                if k != eq {
                    ab[self.a.rowval[k]] += self.a.nzval[k] * *wc;
                }
            }
        }
        ab.iter()
            .zip(b)
            .skip(self.n_eq)
            .all(|(lhs, rhs)| lhs <= rhs)
    }

    /// The pitch slack (rad) from a solution vector.
    pub(crate) fn slack_rad(&self, x: &[f64]) -> f64 {
        self.slack.map_or(0.0, |i| self.slack_unit * x[i])
    }

    /// The (σ, δ) components of u_0 this QP holds (0 for a block it does not).
    pub(crate) fn first_u(&self, x: &[f64]) -> [f64; 2] {
        self.first.map(|i| i.map_or(0.0, |i| x[i]))
    }

    /// τ_0 from a solution vector of the unsplit QP.
    #[cfg(test)]
    pub(crate) fn first_move(&self, x: &[f64]) -> [f64; 2] {
        torque_of(self.first_u(x))
    }

    /// Number of variables the shortcut's scratch holds (all but the slack).
    pub(crate) fn scratch_len(&self) -> usize {
        self.p.n - usize::from(self.slack.is_some())
    }

    /// Split into independent QPs when the variables fall into groups that share no cost term
    /// and no row — with the default limits, fore/aft–pitch (σ, the pitches, the slack) and yaw
    /// (δ): the model decouples in the sum/difference basis, and the per-wheel rows that would
    /// couple them are left out. Solving the groups separately gives the same optimum; a yaw
    /// group without active limits then takes the shortcut while the fore/aft group needs the
    /// solver. One group: `[self]`.
    pub(crate) fn split(&self) -> Vec<CondensedQp> {
        let n = self.p.n;
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        let union = |parent: &mut Vec<usize>, a: usize, b: usize| {
            let (ra, rb) = (root(parent, a), root(parent, b));
            if ra != rb {
                parent[ra.max(rb)] = ra.min(rb);
            }
        };
        for c in 0..n {
            for k in self.p.colptr[c]..self.p.colptr[c + 1] {
                union(&mut parent, self.p.rowval[k], c);
            }
        }
        let mut row_first = vec![None; self.a.m];
        for c in 0..n {
            for k in self.a.colptr[c]..self.a.colptr[c + 1] {
                let r = self.a.rowval[k];
                match row_first[r] {
                    None => row_first[r] = Some(c),
                    Some(c0) => union(&mut parent, c0, c),
                }
            }
        }
        let roots: Vec<usize> = (0..n).map(|c| root(&mut parent, c)).collect();
        let mut groups: Vec<usize> = roots.clone();
        groups.sort_unstable();
        groups.dedup();
        if groups.len() == 1 {
            return vec![self.clone()];
        }
        let nw = self.unconstrained_gain.as_ref().map_or(0, Vec::len);
        groups
            .iter()
            .map(|&g| {
                let cols: Vec<usize> = (0..n).filter(|&c| roots[c] == g).collect();
                let mut new_col = vec![None; n];
                for (i, &c) in cols.iter().enumerate() {
                    new_col[c] = Some(i);
                }
                let rows: Vec<usize> = (0..self.a.m)
                    .filter(|&r| row_first[r].is_some_and(|c| roots[c] == g))
                    .collect();
                let mut new_row = vec![None; self.a.m];
                for (i, &r) in rows.iter().enumerate() {
                    new_row[r] = Some(i);
                }
                let mut pb = SparseBuilder::default();
                let mut ab = SparseBuilder::default();
                for &c in &cols {
                    for k in self.p.colptr[c]..self.p.colptr[c + 1] {
                        if let (Some(i), Some(j)) = (new_col[self.p.rowval[k]], new_col[c]) {
                            pb.push(i, j, self.p.nzval[k]);
                        }
                    }
                    for k in self.a.colptr[c]..self.a.colptr[c + 1] {
                        if let (Some(i), Some(j)) = (new_row[self.a.rowval[k]], new_col[c]) {
                            ab.push(i, j, self.a.nzval[k]);
                        }
                    }
                }
                let b_gain = self
                    .b_gain
                    .iter()
                    .filter_map(|(r, gain)| new_row[*r].map(|i| (i, *gain)))
                    .collect();
                CondensedQp {
                    n_eq: rows.iter().filter(|&&r| r < self.n_eq).count(),
                    p: pb.build(cols.len(), cols.len()).0,
                    q_const: cols.iter().map(|&c| self.q_const[c]).collect(),
                    q_gain: cols.iter().map(|&c| self.q_gain[c]).collect(),
                    a: ab.build(rows.len(), cols.len()).0,
                    b_const: rows.iter().map(|&r| self.b_const[r]).collect(),
                    b_gain,
                    slack: self.slack.and_then(|c| new_col[c]),
                    slack_unit: self.slack_unit,
                    first: self.first.map(|f| f.and_then(|c| new_col[c])),
                    // The Hessian is block diagonal across groups: the group's rows of the
                    // full unconstrained gain are its own (its w columns come first, as in the
                    // full layout).
                    unconstrained_gain: self
                        .unconstrained_gain
                        .as_ref()
                        .map(|gain| cols.iter().filter(|&&c| c < nw).map(|&c| gain[c]).collect()),
                }
            })
            .collect()
    }
}

/// τ = S·u.
fn torque_of(u: [f64; 2]) -> [f64; 2] {
    [
        SUM_DIFF[0][0] * u[0] + SUM_DIFF[0][1] * u[1],
        SUM_DIFF[1][0] * u[0] + SUM_DIFF[1][1] * u[1],
    ]
}

/// One QP of the MPC with its persistent solver and its per-step data.
struct Part {
    qp: CondensedQp,
    solver: DefaultSolver<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    /// Scratch for the unconstrained optimum and its constraint rows.
    w: Vec<f64>,
    ab: Vec<f64>,
    time_limit_s: f64,
}

impl Part {
    fn new(qp: CondensedQp, max_iterations: u32, time_limit_s: f64) -> Result<Self, ConfigError> {
        let cones = [
            ZeroConeT(qp.n_eq),
            NonnegativeConeT(qp.b_const.len() - qp.n_eq),
        ];
        let settings = balance_settings(max_iterations, time_limit_s);
        let solver = DefaultSolver::new(&qp.p, &qp.q_const, &qp.a, &qp.b_const, &cones, settings)
            .map_err(|e| design_error(e.to_string()))?;
        if !solver.is_data_update_allowed() {
            return Err(design_error(
                "solver does not allow in-place data updates".into(),
            ));
        }
        Ok(Self {
            q: qp.q_const.clone(),
            b: qp.b_const.clone(),
            w: vec![0.0; qp.scratch_len()],
            ab: vec![0.0; qp.b_const.len()],
            qp,
            solver,
            time_limit_s,
        })
    }

    fn set_time_limit(&mut self, want: f64) {
        if want != self.time_limit_s {
            // Clarabel's settings are updated by value (a clone: allocates), hence the
            // quantisation that keeps this rare.
            let mut s = self.solver.settings().clone();
            s.time_limit = want;
            if self.solver.update_settings(s).is_ok() {
                self.time_limit_s = want;
            }
        }
    }

    /// Load ξ_0's data and try the shortcut: `true` if it was taken (the plan is in `w`).
    fn load(&mut self, xi0: &[f64; NX], shortcut: bool) -> bool {
        self.qp.data_at(xi0, &mut self.q, &mut self.b);
        shortcut
            && self
                .qp
                .unconstrained_at(xi0, &self.b, &mut self.w, &mut self.ab)
    }

    /// Solve the loaded QP: false if the data could not be handed to the solver.
    fn solve(&mut self) -> bool {
        if self.solver.update_q(&self.q).is_err() || self.solver.update_b(&self.b).is_err() {
            return false;
        }
        restart_solver_clock(&mut self.solver);
        self.solver.solve();
        true
    }
}

/// [`mpc_settings`] without equilibration: the condensed QP is in natural units (N·m, m/s,
/// rad) and clarabel's Ruiz scaling of it costs 13–15 interior-point iterations a solve where the
/// unscaled problem takes 8.
fn balance_settings(max_iter: u32, time_limit_s: f64) -> DefaultSettings<f64> {
    DefaultSettings {
        equilibrate_enable: false,
        ..mpc_settings(max_iter, time_limit_s)
    }
}

/// Each of `parts` QPs gets an equal share of the step's solver time limit (at least 100 µs,
/// quantised like the limit, so that it rarely changes).
fn time_limit_share(limit_s: f64, parts: usize) -> f64 {
    let q = 50e-6;
    ((limit_s / parts.max(1) as f64 / q).floor() * q).max(100e-6)
}

fn dot(a: &[f64; NX], b: &[f64; NX]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Tractor-mode MPC. Factory name `mpc-balance`.
pub struct MpcBalance {
    cfg: MpcBalanceConfig,
    /// The independent QPs (fore/aft–pitch and yaw with the default limits, else one).
    parts: Vec<Part>,
    unconstrained_steps: u64,
    lqr_k: SMatrix<f64, 2, 6>,
    input_box: InputBox,
    conv: TorqueToVelocity,
    budget_s: Option<f64>,
    time_limit_s: f64,
    last_time_s: Option<f64>,
    tau: [f64; 2],
    planned_tau: [f64; 2],
    stats: MpcStats,
    event: Option<ControllerEvent>,
    signals: [Signal; 10],
}

impl core::fmt::Debug for MpcBalance {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("MpcBalance")
            .field("cfg", &self.cfg)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl MpcBalance {
    /// Build the QP and the solver for robot `params`.
    pub fn new(cfg: MpcBalanceConfig, params: &Parameters) -> Result<Self, ConfigError> {
        let design = Design::new(&cfg, params)?;
        let qp = CondensedQp::new(&cfg, &design);
        let time_limit_s = quantised_time_limit(None, cfg.max_solve_time_s);
        let qps = qp.split();
        let share = time_limit_share(time_limit_s, qps.len());
        let parts = qps
            .into_iter()
            .map(|qp| Part::new(qp, cfg.max_iterations, share))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            parts,
            unconstrained_steps: 0,
            lqr_k: design.lqr_k,
            input_box: design.input_box,
            conv: TorqueToVelocity::new(design.masses, cfg.limits, cfg.dt_s),
            cfg,
            budget_s: None,
            time_limit_s,
            last_time_s: None,
            tau: [0.0; 2],
            planned_tau: [0.0; 2],
            stats: MpcStats::default(),
            event: None,
            signals: [
                ("tau_left_nm", 0.0),
                ("tau_right_nm", 0.0),
                ("v_c_m_s", 0.0),
                ("omega_c_rad_s", 0.0),
                ("fallback", 0.0),
                ("fallbacks", 0.0),
                ("solve_time_s", 0.0),
                ("iterations", 0.0),
                ("pitch_slack_rad", 0.0),
                ("time_limit_s", 0.0),
            ],
        })
    }

    /// Solver statistics (solves, fallbacks, last solve time).
    pub fn stats(&self) -> MpcStats {
        self.stats
    }

    /// Steps whose unconstrained optimum satisfied every constraint (no solver call; counted
    /// in [`MpcStats::solves`] too).
    pub fn unconstrained_steps(&self) -> u64 {
        self.unconstrained_steps
    }

    /// The hard input box the QP enforces.
    pub fn input_box(&self) -> InputBox {
        self.input_box
    }

    /// The (applied) wheel torques of the last step (N·m).
    pub fn torque_nm(&self) -> [f64; 2] {
        self.tau
    }

    /// The wheel torques of the last step before the projection onto the input box (N·m): the
    /// QP plan's first move, or on a fallback the LQR's `−K z`. Tests check the plan itself
    /// against the limits — the applied torque is inside the box by construction.
    pub fn planned_torque_nm(&self) -> [f64; 2] {
        self.planned_tau
    }

    /// The fallback LQR gain.
    pub fn lqr_gain(&self) -> &SMatrix<f64, 2, 6> {
        &self.lqr_k
    }

    fn apply_time_limit(&mut self) {
        let want = quantised_time_limit(self.budget_s, self.cfg.max_solve_time_s);
        self.time_limit_s = want;
        let share = time_limit_share(want, self.parts.len());
        for part in &mut self.parts {
            part.set_time_limit(share);
        }
    }
}

impl Controller for MpcBalance {
    fn name(&self) -> &'static str {
        "mpc-balance"
    }

    fn step(&mut self, obs: &Observation) -> Result<VelocityCommand, ControlFault> {
        let dt = check_observation(obs, self.last_time_s)?;
        if self.last_time_s.is_none() {
            self.conv.set(VelocityCommand::new(
                obs.forward_velocity_m_s,
                obs.yaw_rate_rad_s,
            ));
        }
        self.last_time_s = Some(obs.time_s);
        self.event = None;
        let mut z = tractor_state(obs);
        z[0] -= self.cfg.setpoint_x_m;
        z[1] = wrap_angle(z[1] - self.cfg.setpoint_theta_rad);
        let cmd_now = self.conv.command();
        let xi0 = [
            z[0],
            z[1],
            z[2],
            z[3],
            z[4],
            z[5],
            cmd_now.v_m_s,
            cmd_now.omega_rad_s,
        ];
        self.stats.solves += 1;
        self.apply_time_limit();
        let shortcut = self.cfg.unconstrained_shortcut;
        let mut status = SolverStatus::Solved;
        let (mut solve_time, mut iterations) = (0.0, 0);
        let (mut u, mut planned_slack) = ([0.0; 2], 0.0);
        let mut solver_called = false;
        for part in &mut self.parts {
            let (pu, slack) = if part.load(&xi0, shortcut) {
                (part.qp.first_u(&part.w), 0.0)
            } else {
                solver_called = true;
                if !part.solve() {
                    return Err(ControlFault::NonFiniteOutput { signal: "mpc data" });
                }
                let sol = &part.solver.solution;
                solve_time += sol.solve_time;
                iterations += sol.iterations;
                if status == SolverStatus::Solved {
                    status = sol.status;
                }
                (part.qp.first_u(&sol.x), part.qp.slack_rad(&sol.x))
            };
            u[0] += pu[0];
            u[1] += pu[1];
            planned_slack += slack;
        }
        if !solver_called {
            self.unconstrained_steps += 1;
        }
        self.stats.last_iterations = iterations;
        let planned = torque_of(u);
        self.stats.last_solve_time_s = solve_time;
        let fallback = status != SolverStatus::Solved || !planned.iter().all(|v| v.is_finite());
        let tau = if fallback {
            self.stats.fallbacks += 1;
            self.event = Some(ControllerEvent::MpcFallback {
                time_s: obs.time_s,
                status: status_name(status),
                solve_time_s: solve_time,
            });
            let zv = SMatrix::<f64, 6, 1>::from_column_slice(&z);
            let t = -(self.lqr_k * zv);
            self.planned_tau = [t[0], t[1]];
            self.input_box.project([t[0], t[1]])
        } else {
            // Interior-point solutions sit within tolerance of the box: project the last ulp.
            self.planned_tau = planned;
            self.input_box.project(planned)
        };
        if !tau[0].is_finite() || !tau[1].is_finite() {
            return Err(ControlFault::NonFiniteOutput { signal: "tau" });
        }
        let slack = if fallback { 0.0 } else { planned_slack };
        self.tau = tau;
        let cmd = self.conv.step(tau, dt);
        let vals = [
            tau[0],
            tau[1],
            cmd.v_m_s,
            cmd.omega_rad_s,
            f64::from(u8::from(fallback)),
            self.stats.fallbacks as f64,
            solve_time,
            f64::from(self.stats.last_iterations),
            slack,
            self.time_limit_s,
        ];
        for (s, v) in self.signals.iter_mut().zip(vals) {
            s.1 = v;
        }
        Ok(cmd)
    }

    fn reset(&mut self) {
        self.last_time_s = None;
        self.tau = [0.0; 2];
        self.planned_tau = [0.0; 2];
        self.event = None;
    }

    fn signals(&self) -> &[Signal] {
        &self.signals
    }

    fn set_time_budget(&mut self, budget_s: f64) {
        self.budget_s = Some(budget_s);
    }

    fn take_event(&mut self) -> Option<ControllerEvent> {
        self.event.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sparse QP this MPC used before the condensation (states and inputs of the whole
    /// horizon as variables, dynamics as equality rows), solved once from `xi0`: the reference
    /// for the condensed form. Returns (τ_0, slack).
    fn sparse_reference(cfg: &MpcBalanceConfig, d: &Design, xi0: &[f64; NX]) -> ([f64; 2], f64) {
        let n = cfg.horizon;
        let x_off = |k: usize| (k - 1) * NX;
        let u_offset = NX * n;
        let u_off = |k: usize| u_offset + k * NU;
        let s_offset = u_offset + NU * n;
        let nvar = s_offset + 1;
        let mut p = SparseBuilder::default();
        for k in 1..n {
            for (i, qi) in cfg.q_diag.iter().enumerate() {
                p.push(x_off(k) + i, x_off(k) + i, *qi);
            }
        }
        for j in 0..6 {
            for i in 0..=j {
                p.push(x_off(n) + i, x_off(n) + j, d.terminal[(i, j)]);
            }
        }
        for k in 0..n {
            for i in 0..NU {
                p.push(u_off(k) + i, u_off(k) + i, cfg.r_diag[i]);
            }
        }
        p.push(s_offset, s_offset, cfg.slack_quadratic_weight);
        let (p_mat, _) = p.build(nvar, nvar);
        let mut qvec = vec![0.0; nvar];
        qvec[s_offset] = cfg.slack_linear_weight;
        let mut a = SparseBuilder::default();
        let mut b = Vec::new();
        let mut row = 0;
        let x0 = nalgebra::DVector::from_column_slice(xi0);
        let rhs0 = &d.ad * x0;
        for k in 0..n {
            for i in 0..NX {
                a.push(row + i, x_off(k + 1) + i, 1.0);
                if k > 0 {
                    for j in 0..NX {
                        if d.ad[(i, j)] != 0.0 {
                            a.push(row + i, x_off(k) + j, -d.ad[(i, j)]);
                        }
                    }
                }
                for j in 0..NU {
                    if d.bd[(i, j)] != 0.0 {
                        a.push(row + i, u_off(k) + j, -d.bd[(i, j)]);
                    }
                }
                b.push(if k == 0 { rhs0[i] } else { 0.0 });
            }
            row += NX;
        }
        let n_eq = row;
        for k in 0..n {
            for (g, bound) in d.input_rows() {
                for (j, gj) in g.iter().enumerate() {
                    if *gj != 0.0 {
                        a.push(row, u_off(k) + j, *gj);
                    }
                }
                b.push(bound);
                row += 1;
            }
        }
        for k in 1..=n {
            for (idx, bound) in [(6, cfg.limits.max_v_m_s), (7, cfg.limits.max_omega_rad_s)] {
                for sign in [1.0, -1.0] {
                    a.push(row, x_off(k) + idx, sign);
                    b.push(bound);
                    row += 1;
                }
            }
            for sign in [1.0, -1.0] {
                a.push(row, x_off(k) + 2, sign);
                a.push(row, s_offset, -1.0);
                b.push(cfg.pitch_soft_limit_rad);
                row += 1;
            }
        }
        a.push(row, s_offset, -1.0);
        b.push(0.0);
        row += 1;
        let (a_mat, _) = a.build(row, nvar);
        let cones = [ZeroConeT(n_eq), NonnegativeConeT(row - n_eq)];
        let settings = DefaultSettings {
            tol_gap_abs: 1e-10,
            tol_gap_rel: 1e-10,
            tol_feas: 1e-10,
            tol_ktratio: 1e-8,
            ..mpc_settings(200, 60.0)
        };
        let mut solver =
            DefaultSolver::new(&p_mat, &qvec, &a_mat, &b, &cones, settings).expect("reference");
        solver.solve();
        assert!(
            matches!(
                solver.solution.status,
                SolverStatus::Solved | SolverStatus::AlmostSolved
            ),
            "reference status {:?}",
            solver.solution.status
        );
        let x = &solver.solution.x;
        ([x[u_off(0)], x[u_off(0) + 1]], x[s_offset])
    }

    fn starts() -> Vec<[f64; NX]> {
        let deg = 1f64.to_radians();
        vec![
            // Near the origin: no constraint active.
            [0.01, 0.005, 0.5 * deg, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0174, 2.0 * deg, 0.0, 0.0, 0.0, 0.0, 0.0],
            // Rate limits active.
            [0.0, 0.0, 12.0 * deg, 2.0, 0.0, 0.8, 2.0, 0.0],
            // Speed limit and soft pitch active.
            [0.0, 0.0, 18.0 * deg, 2.6, 0.0, 1.5, 2.7, 0.0],
            [0.0, 0.0, -8.0 * deg, -1.5, 0.5, -1.5, -1.5, 0.5],
            // Yaw far from the setpoint, turning at the limit.
            [3.0, 2.5, 5.0 * deg, 0.0, 1.5, 0.0, 0.0, 2.4],
        ]
    }

    /// Two first moves (wheel torques) agree to 1e-4 relative: both QPs are solved to
    /// tolerance (1e-6 here, 1e-10 the sparse reference).
    fn assert_same_move(got: [f64; 2], want: [f64; 2], ctx: &str) {
        for i in 0..2 {
            assert!(
                (got[i] - want[i]).abs() <= 1e-4 * (1.0 + want[i].abs()),
                "{ctx}: τ_0 {got:?} vs {want:?}"
            );
        }
    }

    /// Two soft-pitch slacks agree to 1e-5 rad.
    fn assert_same_slack(got: f64, want: f64, ctx: &str) {
        assert!((got - want).abs() <= 1e-5, "{ctx}: slack {got} vs {want}");
    }

    /// The default design at `horizon`, with a solver time limit no test reaches (a loaded
    /// machine must not turn a known-answer test into a max-time fallback).
    fn kat_design(horizon: usize) -> (MpcBalanceConfig, Design) {
        let cfg = MpcBalanceConfig {
            horizon,
            max_solve_time_s: 60.0,
            ..Default::default()
        };
        let d = Design::new(&cfg, &Parameters::rmp100()).unwrap();
        (cfg, d)
    }

    /// Known answer: the condensed QP gives the sparse QP's first move (and slack).
    #[test]
    fn condensed_first_move_matches_the_sparse_qp() {
        for horizon in [1, 5, 20] {
            let (cfg, d) = kat_design(horizon);
            let mut mpc = Part::new(CondensedQp::new(&cfg, &d), 50, 60.0).unwrap();
            for xi0 in starts() {
                let (want, want_slack) = sparse_reference(&cfg, &d, &xi0);
                mpc.qp.data_at(&xi0, &mut mpc.q, &mut mpc.b);
                mpc.solver.update_q(&mpc.q).unwrap();
                mpc.solver.update_b(&mpc.b).unwrap();
                mpc.solver.solve();
                assert_eq!(mpc.solver.solution.status, SolverStatus::Solved);
                let got = mpc.qp.first_move(&mpc.solver.solution.x);
                let slack = mpc.qp.slack_rad(&mpc.solver.solution.x);
                println!(
                    "N {horizon} ξ0 {xi0:?}: sparse {want:?} s {want_slack:.3e}, condensed {got:?} s {slack:.3e}"
                );
                let ctx = format!("N {horizon}, ξ0 {xi0:?}: condensed vs sparse");
                assert_same_move(got, want, &ctx);
                assert_same_slack(slack, want_slack, &ctx);
            }
        }
    }

    /// The controller end to end (split QPs, shortcut, projection): its first torque from an
    /// observation equals the sparse QP's first move, at every horizon.
    #[test]
    fn controller_first_torque_matches_the_sparse_qp() {
        for horizon in [1, 5, 20] {
            let (cfg, d) = kat_design(horizon);
            // The first step starts the command integrators at the measured velocities.
            for xi0 in starts()
                .into_iter()
                .filter(|x| x[6] == x[3] && x[7] == x[4])
            {
                let (want, _) = sparse_reference(&cfg, &d, &xi0);
                let mut mpc = MpcBalance::new(cfg, &Parameters::rmp100()).unwrap();
                let mut obs = Observation::at_rest(0.0, rmp_model::Pose::new(0.0, 0.0, xi0[1]));
                obs.forward_displacement_m = xi0[0];
                obs.pitch_rad = xi0[2];
                obs.forward_velocity_m_s = xi0[3];
                obs.yaw_rate_rad_s = xi0[4];
                obs.pitch_rate_rad_s = xi0[5];
                mpc.step(&obs).unwrap();
                assert!(mpc.take_event().is_none(), "no fallback");
                let got = mpc.torque_nm();
                assert_same_move(got, want, &format!("N {horizon}, ξ0 {xi0:?}: τ vs sparse"));
            }
        }
    }

    /// The plan is the move before the projection onto the input box, and it can leave the
    /// box where the applied torque cannot: with the solver stopped after one iteration the
    /// step falls back to the LQR, whose −K z from 18° of pitch at 2.6 m/s is far outside the
    /// box. A plan read after the projection (the applied torque) fails this test.
    #[test]
    fn the_plan_can_leave_the_input_box_and_the_applied_torque_is_its_projection() {
        let cfg = MpcBalanceConfig {
            max_iterations: 1,
            unconstrained_shortcut: false,
            ..Default::default()
        };
        let mut mpc = MpcBalance::new(cfg, &Parameters::rmp100()).unwrap();
        let mut obs = Observation::at_rest(0.0, rmp_model::Pose::new(0.0, 0.0, 0.0));
        obs.pitch_rad = 18f64.to_radians();
        obs.forward_velocity_m_s = 2.6;
        obs.pitch_rate_rad_s = 1.5;
        mpc.step(&obs).unwrap();
        assert!(
            matches!(mpc.take_event(), Some(ControllerEvent::MpcFallback { .. })),
            "one iteration cannot solve the QP: the LQR fallback"
        );
        let (plan, applied) = (mpc.planned_torque_nm(), mpc.torque_nm());
        let bx = mpc.input_box;
        assert!(
            !bx.contains(plan, 1e-9),
            "the plan {plan:?} leaves the box {bx:?}"
        );
        assert!(bx.contains(applied, 1e-9), "applied {applied:?}");
        assert_eq!(applied, bx.project(plan));
        assert_ne!(plan, applied);
    }

    /// Known answer: with no constraint active the MPC is the DARE LQR (its terminal cost is the
    /// DARE solution), τ_0 = −K_dare z.
    #[test]
    fn unconstrained_first_move_is_the_dare_lqr() {
        let (cfg, d) = kat_design(MpcBalanceConfig::default().horizon);
        let q6 = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&cfg.q_diag));
        let r = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&cfg.r_diag));
        let dare = solve_dare(
            &d.ad.view((0, 0), (6, 6)).into_owned(),
            &d.bd.view((0, 0), (6, 2)).into_owned(),
            &q6,
            &r,
        )
        .unwrap();
        let mut mpc = Part::new(CondensedQp::new(&cfg, &d), 50, 60.0).unwrap();
        for xi0 in [
            [0.01, 0.005, 0.002, 0.0, 0.0, 0.0, 0.0, 0.0],
            [-0.02, 0.0, -0.004, 0.01, 0.02, 0.0, 0.01, 0.02],
            [0.0, 0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0],
        ] {
            let z = nalgebra::DVector::from_column_slice(&xi0[..6]);
            let lqr = -(&dare.k * z);
            mpc.qp.data_at(&xi0, &mut mpc.q, &mut mpc.b);
            mpc.solver.update_q(&mpc.q).unwrap();
            mpc.solver.update_b(&mpc.b).unwrap();
            mpc.solver.solve();
            assert_eq!(mpc.solver.solution.status, SolverStatus::Solved);
            let got = mpc.qp.first_move(&mpc.solver.solution.x);
            println!("ξ0 {xi0:?}: mpc {got:?}, dare lqr {:?}", lqr.as_slice());
            // The shortcut's closed form is the DARE LQR to round-off.
            let (mut w, mut ab) = (mpc.w.clone(), mpc.ab.clone());
            assert!(mpc.qp.unconstrained_at(&xi0, &mpc.b, &mut w, &mut ab));
            let exact = mpc.qp.first_move(&w);
            for i in 0..2 {
                assert!(
                    (exact[i] - lqr[i]).abs() <= 1e-9 * (1.0 + lqr[i].abs()),
                    "shortcut τ_0 {exact:?} vs −K_dare z {:?}",
                    lqr.as_slice()
                );
            }
            for i in 0..2 {
                assert!(
                    (got[i] - lqr[i]).abs() <= 1e-3 * (1.0 + lqr[i].abs()),
                    "τ_0 {got:?} vs −K_dare z {:?}",
                    lqr.as_slice()
                );
            }
        }
    }

    /// The shortcut is taken exactly when no constraint is active, and then agrees with
    /// clarabel's solution of the same QP.
    #[test]
    fn unconstrained_shortcut_agrees_with_the_solver() {
        let (cfg, d) = kat_design(MpcBalanceConfig::default().horizon);
        let mut mpc = Part::new(CondensedQp::new(&cfg, &d), 50, 60.0).unwrap();
        let (mut w, mut ab) = (mpc.w.clone(), mpc.ab.clone());
        let mut taken = 0;
        for (i, xi0) in starts().into_iter().enumerate() {
            mpc.qp.data_at(&xi0, &mut mpc.q, &mut mpc.b);
            let shortcut = mpc.qp.unconstrained_at(&xi0, &mpc.b, &mut w, &mut ab);
            mpc.solver.update_q(&mpc.q).unwrap();
            mpc.solver.update_b(&mpc.b).unwrap();
            mpc.solver.solve();
            assert_eq!(mpc.solver.solution.status, SolverStatus::Solved);
            let x = &mpc.solver.solution.x;
            // The first two starts are near the origin, the others saturate a limit.
            assert_eq!(shortcut, i < 2, "start {i}: shortcut {shortcut}");
            if shortcut {
                taken += 1;
                let (a, b) = (mpc.qp.first_move(&w), mpc.qp.first_move(x));
                for k in 0..2 {
                    assert!(
                        (a[k] - b[k]).abs() <= 1e-5 * (1.0 + b[k].abs()),
                        "{a:?} vs {b:?}"
                    );
                }
                for (wi, xi) in w.iter().zip(x.iter()) {
                    assert!(
                        (wi - xi).abs() <= 1e-4 * (1.0 + xi.abs()),
                        "plan {wi} vs {xi}"
                    );
                }
                assert!(mpc.qp.slack_rad(x).abs() < 1e-8);
            }
        }
        assert_eq!(taken, 2);
    }

    /// With the default limits the QP splits into fore/aft–pitch and yaw; solved separately
    /// (each with its shortcut) the parts give the unsplit QP's first move and slack. With the
    /// per-wheel rows (which couple the two) it stays one QP.
    #[test]
    fn split_qp_gives_the_unsplit_optimum() {
        let (cfg, d) = kat_design(MpcBalanceConfig::default().horizon);
        let full_qp = CondensedQp::new(&cfg, &d);
        let parts = full_qp.split();
        assert_eq!(parts.len(), 2);
        assert_eq!(parts[0].p.n + parts[1].p.n, full_qp.p.n);
        assert_eq!(parts[0].a.m + parts[1].a.m, full_qp.a.m);
        assert!(parts[0].slack.is_some() && parts[1].slack.is_none());
        let mut full = Part::new(full_qp, 50, 60.0).unwrap();
        let mut parts: Vec<Part> = parts
            .into_iter()
            .map(|qp| Part::new(qp, 50, 60.0).unwrap())
            .collect();
        for xi0 in starts() {
            assert!(!full.load(&xi0, false) && full.solve());
            assert_eq!(full.solver.solution.status, SolverStatus::Solved);
            let want = full.qp.first_move(&full.solver.solution.x);
            let want_slack = full.qp.slack_rad(&full.solver.solution.x);
            for shortcut in [false, true] {
                let (mut u, mut slack) = ([0.0; 2], 0.0);
                for part in &mut parts {
                    if part.load(&xi0, shortcut) {
                        let pu = part.qp.first_u(&part.w);
                        u = [u[0] + pu[0], u[1] + pu[1]];
                    } else {
                        assert!(part.solve());
                        assert_eq!(part.solver.solution.status, SolverStatus::Solved);
                        let pu = part.qp.first_u(&part.solver.solution.x);
                        u = [u[0] + pu[0], u[1] + pu[1]];
                        slack += part.qp.slack_rad(&part.solver.solution.x);
                    }
                }
                let got = torque_of(u);
                let ctx = format!("ξ0 {xi0:?} shortcut {shortcut}: parts vs whole");
                assert_same_move(got, want, &ctx);
                assert_same_slack(slack, want_slack, &ctx);
            }
        }
        // Acceleration limits so loose that the wheel torque binds first: per-wheel rows.
        let coupled = MpcBalanceConfig {
            limits: CommandLimits {
                max_accel_m_s2: 20.0,
                max_yaw_accel_rad_s2: 40.0,
                ..CommandLimits::RMP100
            },
            ..cfg
        };
        let d = Design::new(&coupled, &Parameters::rmp100()).unwrap();
        assert!(d.wheel_rows());
        assert_eq!(CondensedQp::new(&coupled, &d).split().len(), 1);
    }

    #[test]
    fn condensed_qp_is_small_and_block_sparse() {
        let params = Parameters::rmp100();
        let cfg = MpcBalanceConfig::default();
        let d = Design::new(&cfg, &params).unwrap();
        let qp = CondensedQp::new(&cfg, &d);
        println!(
            "condensed: {} variables, {} rows, P nnz {}, A nnz {}",
            qp.p.n,
            qp.a.m,
            qp.p.nzval.len(),
            qp.a.nzval.len()
        );
        assert_eq!(qp.p.n, 61);
        assert_eq!(qp.n_eq, 20);
        // Fore/aft and yaw decouple: two dense 20×20 upper triangles plus the slack.
        assert_eq!(qp.p.nzval.len(), 2 * 210 + 1);
    }
}
