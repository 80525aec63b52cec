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
//! soft, `|α_k| ≤ α_soft + s`, `s ≥ 0` (one slack for the horizon). P solves the DARE of the 6-state (A_d, B_d, Q, R),
//! so with inactive constraints the MPC is the discrete LQR. v_c and ω_c carry no weight: they
//! integrate the same torques as ẋ, α̇ and θ̇, so one combination of each is conserved and
//! cannot be regulated (the augmented pair is not stabilisable). τ = 0 always satisfies the hard
//! constraints (v_c, ω_c stay where they are), so the QP is always feasible.
//!
//! # Fallback
//! Any status other than `Solved` (including `AlmostSolved` and `MaxTime`) uses the LQR
//! torque `−K z` (CARE, same Q, R) projected onto the hard input box instead; the event is
//! reported ([`ControllerEvent::MpcFallback`]) and counted ([`MpcBalance::stats`]). Either way
//! the torque goes through (7.2), whose integrals are clamped to the command limits, so the hard
//! limits hold on every step.

use clarabel::solver::{DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT};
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

/// Tractor-mode MPC. Factory name `mpc-balance`.
pub struct MpcBalance {
    cfg: MpcBalanceConfig,
    solver: DefaultSolver<f64>,
    ad: SMatrix<f64, NX, NX>,
    b: Vec<f64>,
    u_offset: usize,
    s_offset: usize,
    lqr_k: SMatrix<f64, 2, 6>,
    input_box: InputBox,
    conv: TorqueToVelocity,
    budget_s: Option<f64>,
    time_limit_s: f64,
    last_time_s: Option<f64>,
    tau: [f64; 2],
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
        cfg.validate()?;
        let design_err = |message: String| ConfigError::Design {
            what: "mpc-balance".into(),
            message,
        };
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
        let mut qd = [0.0; NX];
        qd[..6].copy_from_slice(&cfg.q_diag);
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
        let terminal = solve_dare(&ad6, &bd6, &q6, &r).map_err(|e| design_err(e.to_string()))?;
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

        // Variables: ξ_1..ξ_N, τ_0..τ_{N−1}, s_1..s_N.
        let n = cfg.horizon;
        let x_off = |k: usize| (k - 1) * NX; // ξ_k, k = 1..N
        let u_offset = NX * n;
        let u_off = |k: usize| u_offset + k * NU; // τ_k, k = 0..N−1
        // One slack for the whole horizon: |α_k| ≤ α_soft + s for every k.
        let s_offset = u_offset + NU * n;
        let s_off = |_k: usize| s_offset;
        let nvar = s_offset + 1;

        // Cost (upper triangle).
        let mut p = SparseBuilder::default();
        for k in 1..n {
            for (i, qi) in qd.iter().enumerate().take(6) {
                p.push(x_off(k) + i, x_off(k) + i, *qi);
            }
        }
        for j in 0..6 {
            for i in 0..=j {
                p.push(x_off(n) + i, x_off(n) + j, terminal.x[(i, j)]);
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

        // Constraints.
        let mut acon = SparseBuilder::default();
        let mut bvec = Vec::new();
        let mut row = 0;
        // Dynamics: ξ_{k+1} − A_d ξ_k − B_d τ_k = 0 (k = 0: right side A_d ξ_0).
        for k in 0..n {
            for i in 0..NX {
                acon.push(row + i, x_off(k + 1) + i, 1.0);
                if k > 0 {
                    for j in 0..NX {
                        if ad[(i, j)] != 0.0 {
                            acon.push(row + i, x_off(k) + j, -ad[(i, j)]);
                        }
                    }
                }
                for j in 0..NU {
                    if bd[(i, j)] != 0.0 {
                        acon.push(row + i, u_off(k) + j, -bd[(i, j)]);
                    }
                }
                bvec.push(0.0);
            }
            row += NX;
        }
        let n_eq = row;
        // Input box on every τ_k. The per-wheel rows are left out when the sum and difference
        // bounds already imply them (|τ| ≤ (sum + diff)/2), as with the default rate limits.
        let wheel_rows = 0.5 * (input_box.sum_nm + input_box.diff_nm) > input_box.torque_nm;
        for k in 0..n {
            let (l, r_) = (u_off(k), u_off(k) + 1);
            for (i, (coefs, bound)) in [
                ([1.0, 0.0], input_box.torque_nm),
                ([-1.0, 0.0], input_box.torque_nm),
                ([0.0, 1.0], input_box.torque_nm),
                ([0.0, -1.0], input_box.torque_nm),
                ([1.0, 1.0], input_box.sum_nm),
                ([-1.0, -1.0], input_box.sum_nm),
                ([-1.0, 1.0], input_box.diff_nm),
                ([1.0, -1.0], input_box.diff_nm),
            ]
            .into_iter()
            .enumerate()
            {
                if i < 4 && !wheel_rows {
                    continue;
                }
                if coefs[0] != 0.0 {
                    acon.push(row, l, coefs[0]);
                }
                if coefs[1] != 0.0 {
                    acon.push(row, r_, coefs[1]);
                }
                bvec.push(bound);
                row += 1;
            }
        }
        // Command bounds and soft pitch on every ξ_k.
        for k in 1..=n {
            for (idx, bound) in [(6, cfg.limits.max_v_m_s), (7, cfg.limits.max_omega_rad_s)] {
                acon.push(row, x_off(k) + idx, 1.0);
                bvec.push(bound);
                row += 1;
                acon.push(row, x_off(k) + idx, -1.0);
                bvec.push(bound);
                row += 1;
            }
            acon.push(row, x_off(k) + 2, 1.0);
            acon.push(row, s_off(k), -1.0);
            bvec.push(cfg.pitch_soft_limit_rad);
            row += 1;
            acon.push(row, x_off(k) + 2, -1.0);
            acon.push(row, s_off(k), -1.0);
            bvec.push(cfg.pitch_soft_limit_rad);
            row += 1;
        }
        acon.push(row, s_offset, -1.0);
        bvec.push(0.0);
        row += 1;
        let n_ineq = row - n_eq;
        let (a_mat, _) = acon.build(row, nvar);
        let cones = [ZeroConeT(n_eq), NonnegativeConeT(n_ineq)];
        let time_limit_s = quantised_time_limit(None, cfg.max_solve_time_s);
        let settings = mpc_settings(cfg.max_iterations, time_limit_s);
        let solver = DefaultSolver::new(&p_mat, &qvec, &a_mat, &bvec, &cones, settings)
            .map_err(|e| design_err(e.to_string()))?;
        if !solver.is_data_update_allowed() {
            return Err(design_err(
                "solver does not allow in-place data updates".into(),
            ));
        }
        Ok(Self {
            ad: SMatrix::<f64, NX, NX>::from_fn(|i, j| ad[(i, j)]),
            b: bvec,
            u_offset,
            s_offset,
            lqr_k,
            input_box,
            conv: TorqueToVelocity::new(masses, cfg.limits, cfg.dt_s),
            cfg,
            solver,
            budget_s: None,
            time_limit_s,
            last_time_s: None,
            tau: [0.0; 2],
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

    /// The hard input box the QP enforces.
    pub fn input_box(&self) -> InputBox {
        self.input_box
    }

    /// The (applied) wheel torques of the last step (N·m).
    pub fn torque_nm(&self) -> [f64; 2] {
        self.tau
    }

    /// The fallback LQR gain.
    pub fn lqr_gain(&self) -> &SMatrix<f64, 2, 6> {
        &self.lqr_k
    }

    fn apply_time_limit(&mut self) {
        let want = quantised_time_limit(self.budget_s, self.cfg.max_solve_time_s);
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
        let xi0 = SMatrix::<f64, NX, 1>::from_column_slice(&[
            z[0],
            z[1],
            z[2],
            z[3],
            z[4],
            z[5],
            cmd_now.v_m_s,
            cmd_now.omega_rad_s,
        ]);
        let rhs = self.ad * xi0;
        self.b[..NX].copy_from_slice(rhs.as_slice());
        if self.solver.update_b(&self.b).is_err() {
            return Err(ControlFault::NonFiniteOutput { signal: "mpc data" });
        }
        self.apply_time_limit();
        restart_solver_clock(&mut self.solver);
        self.solver.solve();
        let status = self.solver.solution.status;
        let solve_time = self.solver.solution.solve_time;
        self.stats.solves += 1;
        self.stats.last_solve_time_s = solve_time;
        self.stats.last_iterations = self.solver.solution.iterations;
        let x = &self.solver.solution.x;
        let planned = [x[self.u_offset], x[self.u_offset + 1]];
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
            self.input_box.project([t[0], t[1]])
        } else {
            // Interior-point solutions sit within tolerance of the box: project the last ulp.
            self.input_box.project(planned)
        };
        if !tau[0].is_finite() || !tau[1].is_finite() {
            return Err(ControlFault::NonFiniteOutput { signal: "tau" });
        }
        let slack = if fallback { 0.0 } else { x[self.s_offset] };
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
