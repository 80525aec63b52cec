//! `mpc-tracker`: trajectory tracking in self-balance mode by linear time-varying MPC on the
//! unicycle (4.2) linearised along the reference.
//!
//! # Error model
//! With the reference (x_d, y_d, θ_d, v_d, ω_d) of (3.1)–(3.3), the tracking error in the
//! reference frame e = [R(−θ_d)(p − p_d); θ − θ_d] obeys, to first order in e and in
//! ũ = (v − v_d, ω − ω_d),
//!
//! `ė_x = ω_d e_y + ṽ`, `ė_y = −ω_d e_x + v_d e_θ`, `ė_θ = ω̃`,
//!
//! discretised by forward Euler at the prediction step `dt_s` along the reference samples
//! t + k·dt (the matrices change every step and are overwritten in place in the solver).
//!
//! # The balancing robot's velocity response
//! In self-balance mode the RMP does not move at the commanded velocity at once: to speed up it
//! must first lean forward, so the wheels first roll back (non-minimum phase), and its forward
//! velocity follows the command with a lag of a few tenths of a second (fitted on the simulated
//! RMP: a delay of ≈ 0.35 s and a lag of ≈ 0.2 s; the yaw rate follows within one cycle). A
//! purely kinematic model ignores this; the MPC then keeps raising its command while the robot
//! lags, the body leans onto its support and the firmware drops to tractor mode. The model
//! therefore carries the robot's forward velocity as a fourth error state,
//! `w_k = v_k − v_d,k−1` (the robot's velocity over step k against the reference's), with a
//! first-order lag of time constant T (`velocity_lag_s`), discretised exactly
//! (a = e^(−dt/T)):
//!
//! `w_{k+1} = a·w_k + (1 − a)·ṽ_k + a·(v_d,k−1 − v_d,k)`, `e_x,k+1 = e_x,k + dt·(ω_d,k e_y,k + w_{k+1})`.
//!
//! T = 0 (a = 0) gives back the kinematic model exactly. w_0 is the measured forward velocity
//! minus v_d,0.
//!
//! # QP (horizon N)
//! minimise `½ Σ_{k=1}^{N} e_kᵀQ_k e_k + ½ Σ_{k=0}^{N−1} ũ_kᵀRũ_k` (Q_N = terminal_weight·Q)
//! subject to the error dynamics and, hard, `|v_d,k + ṽ_k| ≤ v_max`, `|ω_d,k + ω̃_k| ≤ ω_max`,
//! `|u_k − u_{k−1}| ≤ a_max·dt` per component (for k = 0 relative to the last command over one
//! control period). Holding the last command satisfies every constraint, so the QP is always
//! feasible. The first input is applied; the QP is solved again next cycle. The default
//! acceleration limits (1 m/s², 3 rad/s²) are what the balancing robot follows without
//! leaning onto its support; the platform's 5 m/s² is a limit of the command channel, not of
//! what the balance loop can follow.
//!
//! # Unconstrained shortcut
//! The QP's only inequalities are on the inputs (bounds and rates). Each step first solves the
//! problem without them exactly — a backward Riccati recursion on the affine time-varying error
//! model, then a forward pass — and, when that plan satisfies every inequality row, it is the
//! QP's optimum and clarabel is not called (`unconstrained_shortcut`, default on). While
//! tracking within the limits this is most steps; a start far off the path, or a reference near
//! the limits, goes to the solver.
//!
//! # Fallback
//! On any status other than `Solved` the last solved plan, shifted to the current time, is
//! used (clipped to the limits and the rate from the last command); the event is reported.

use clarabel::solver::{DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, non_negative, positive};
use crate::controller::{
    ControlFault, Controller, ControllerEvent, Signal, check_observation, wrap_angle,
};
use crate::mpc::{
    Entry, MpcStats, SparseBuilder, mpc_settings, quantised_time_limit, restart_solver_clock,
    status_name,
};
use crate::observation::{Observation, VelocityCommand};
use crate::safety::CommandLimits;
use crate::trajectory::{Trajectory, TrajectoryConfig};

/// Error states: [e_x, e_y, e_θ, w].
const NE: usize = 4;
const NU: usize = 2;
/// Longest horizon accepted.
pub const MAX_HORIZON: usize = 100;

/// Configuration of [`MpcTracker`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcTrackerConfig {
    /// Horizon N (steps).
    pub horizon: usize,
    /// Prediction step (s).
    pub dt_s: f64,
    /// Control period (s): the rate limit of the first input uses it.
    pub control_period_s: f64,
    /// diag(Q) on [e_x, e_y, e_θ].
    pub q_diag: [f64; 3],
    /// diag(R) on [ṽ, ω̃].
    pub r_diag: [f64; 2],
    /// Q_N = terminal_weight · Q.
    pub terminal_weight: f64,
    /// Time constant T of the robot's forward-velocity response to the command, s (0 = the
    /// kinematic unicycle: the robot moves at the commanded velocity at once).
    pub velocity_lag_s: f64,
    /// Weight on the velocity error state w (m/s)⁻² (0: only the pose errors are weighted).
    pub velocity_weight: f64,
    /// How fast the velocity estimate w_0 is corrected toward the measured forward velocity,
    /// 1/s. The estimate is the lag model driven by the commands sent; the measurement shows the
    /// wheels rolling back while the body leans, which the MPC must not chase.
    pub velocity_correction_per_s: f64,
    /// The reference path (default: the thesis' circle).
    pub trajectory: TrajectoryConfig,
    /// Upper bound on the solver time limit (s).
    pub max_solve_time_s: f64,
    /// Skip the solver when the unconstrained optimum (Riccati recursion) satisfies every
    /// inequality: it is then the QP's optimum.
    pub unconstrained_shortcut: bool,
    /// Solver iteration limit.
    pub max_iterations: u32,
    /// Command limits: hard constraints.
    pub limits: CommandLimits,
}

impl Default for MpcTrackerConfig {
    fn default() -> Self {
        Self {
            horizon: 20,
            dt_s: 0.1,
            control_period_s: 0.01,
            q_diag: [10.0, 10.0, 1.0],
            r_diag: [1.0, 1.0],
            terminal_weight: 10.0,
            velocity_lag_s: 0.4,
            velocity_weight: 0.0,
            velocity_correction_per_s: 0.5,
            trajectory: TrajectoryConfig::default(),
            max_solve_time_s: 0.008,
            unconstrained_shortcut: true,
            max_iterations: 50,
            limits: CommandLimits {
                max_accel_m_s2: 0.5,
                max_yaw_accel_rad_s2: 3.0,
                ..CommandLimits::RMP100
            },
        }
    }
}

impl MpcTrackerConfig {
    fn validate(&self) -> Result<Trajectory, ConfigError> {
        if !(1..=MAX_HORIZON).contains(&self.horizon) {
            return Err(ConfigError::invalid(
                "horizon",
                format!("must be 1..={MAX_HORIZON}, got {}", self.horizon),
            ));
        }
        positive("dt_s", self.dt_s)?;
        positive("control_period_s", self.control_period_s)?;
        for (i, v) in self.q_diag.iter().enumerate() {
            non_negative(&format!("q_diag[{i}]"), *v)?;
        }
        for (i, v) in self.r_diag.iter().enumerate() {
            positive(&format!("r_diag[{i}]"), *v)?;
        }
        positive("terminal_weight", self.terminal_weight)?;
        non_negative("velocity_lag_s", self.velocity_lag_s)?;
        non_negative("velocity_weight", self.velocity_weight)?;
        non_negative("velocity_correction_per_s", self.velocity_correction_per_s)?;
        positive("max_solve_time_s", self.max_solve_time_s)?;
        if self.max_iterations == 0 {
            return Err(ConfigError::invalid("max_iterations", "must be > 0"));
        }
        self.limits.validate().map_err(|e| e.within("limits"))?;
        let tr = Trajectory::new(&self.trajectory).map_err(|e| e.within("trajectory"))?;
        tr.check_limits(&self.limits)
            .map_err(|e| ConfigError::invalid("trajectory", e.to_string()))?;
        Ok(tr)
    }
}

/// The lag's discrete pole a = e^(−dt/T) (0 for T = 0: no lag).
fn velocity_lag_pole(dt_s: f64, lag_s: f64) -> f64 {
    if lag_s > 0.0 {
        (-dt_s / lag_s).exp()
    } else {
        0.0
    }
}

type Mat4 = SMatrix<f64, NE, NE>;
type Mat42 = SMatrix<f64, NE, NU>;
type Mat24 = SMatrix<f64, NU, NE>;
type Mat2 = SMatrix<f64, NU, NU>;
type Vec4 = SVector<f64, NE>;
type Vec2 = SVector<f64, NU>;

/// One step of the affine error model `e_{k+1} = A_k e_k + B ũ_k + c_k` in explicit form (the
/// QP's rows carry e_x,k+1's dependence on w_{k+1}; substituting w_{k+1} gives these).
fn step_model(dt: f64, lag: f64, v_d: f64, w_d: f64, c_w: f64) -> (Mat4, Mat42, Vec4) {
    #[rustfmt::skip]
    let a = Mat4::new(
        1.0,        dt * w_d, 0.0,      dt * lag,
        -dt * w_d,  1.0,      dt * v_d, 0.0,
        0.0,        0.0,      1.0,      0.0,
        0.0,        0.0,      0.0,      lag,
    );
    #[rustfmt::skip]
    let b = Mat42::new(
        dt * (1.0 - lag), 0.0,
        0.0,              0.0,
        0.0,              dt,
        1.0 - lag,        0.0,
    );
    let c = Vec4::new(dt * c_w, 0.0, 0.0, c_w);
    (a, b, c)
}

/// One step of the Riccati recursion: the explicit model and the optimal affine law
/// ũ_k = −K_k e_k − d_k.
#[derive(Debug, Clone, Copy, Default)]
struct RiccatiStep {
    a: Mat4,
    b: Mat42,
    c: Vec4,
    gain: Mat24,
    offset: Vec2,
}

/// Handles of the time-varying entries of −A_d,k in the constraint matrix.
#[derive(Debug, Clone, Copy)]
struct VaryingEntries {
    /// (row e_x, col e_y): −dt·ω_d
    xy: Entry,
    /// (row e_y, col e_x): +dt·ω_d
    yx: Entry,
    /// (row e_y, col e_θ): −dt·v_d
    ytheta: Entry,
}

/// Unicycle trajectory-tracking MPC. Factory name `mpc-tracker`.
pub struct MpcTracker {
    cfg: MpcTrackerConfig,
    trajectory: Trajectory,
    solver: DefaultSolver<f64>,
    a_nz: Vec<f64>,
    a_pos: Vec<usize>,
    varying: Vec<VaryingEntries>,
    b: Vec<f64>,
    bound_row: usize,
    rate_row: usize,
    u_offset: usize,
    plan: Vec<[f64; 2]>,
    /// Per step of the horizon: (v_d, ω_d, c_w) of the last data update.
    steps: Vec<[f64; 3]>,
    /// Riccati workspace per step: the model (A_k, B_k, c_k), the gain K_k and offset d_k.
    riccati: Vec<RiccatiStep>,
    /// diag(Q) on [e_x, e_y, e_θ, w] and diag(R), fixed at construction.
    q_err: Mat4,
    r_input: Mat2,
    relaxed: Vec<[f64; 2]>,
    shortcut_steps: u64,
    plan_time_s: Option<f64>,
    last_cmd: VelocityCommand,
    /// The lag model's estimate of the robot's forward velocity (m/s).
    velocity_estimate_m_s: f64,
    t0_s: Option<f64>,
    last_time_s: Option<f64>,
    budget_s: Option<f64>,
    time_limit_s: f64,
    stats: MpcStats,
    event: Option<ControllerEvent>,
    signals: [Signal; 12],
}

impl core::fmt::Debug for MpcTracker {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("MpcTracker")
            .field("cfg", &self.cfg)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl MpcTracker {
    /// Build the QP and the solver; the trajectory is checked against the limits.
    pub fn new(cfg: MpcTrackerConfig) -> Result<Self, ConfigError> {
        let trajectory = cfg.validate()?;
        let n = cfg.horizon;
        let dt = cfg.dt_s;
        let e_off = |k: usize| (k - 1) * NE; // e_k, k = 1..N
        let u_offset = NE * n;
        let u_off = |k: usize| u_offset + k * NU; // ũ_k, k = 0..N−1
        let nvar = u_offset + NU * n;

        let q_e = [
            cfg.q_diag[0],
            cfg.q_diag[1],
            cfg.q_diag[2],
            cfg.velocity_weight,
        ];
        let mut p = SparseBuilder::default();
        for k in 1..=n {
            let w = if k == n { cfg.terminal_weight } else { 1.0 };
            for (i, qi) in q_e.iter().enumerate() {
                p.push(e_off(k) + i, e_off(k) + i, w * qi);
            }
        }
        for k in 0..n {
            for i in 0..NU {
                p.push(u_off(k) + i, u_off(k) + i, cfg.r_diag[i]);
            }
        }
        let (p_mat, _) = p.build(nvar, nvar);
        let q = vec![0.0; nvar];

        let lag = velocity_lag_pole(dt, cfg.velocity_lag_s);
        let mut a = SparseBuilder::default();
        let mut b = Vec::new();
        let mut varying = Vec::with_capacity(n);
        let mut row = 0;
        // Rows of step k: e_{k+1} − A_k e_k − B ũ_k = c_k, in the order e_x, e_y, e_θ, w.
        for k in 0..n {
            for i in 0..NE {
                a.push(row + i, e_off(k + 1) + i, 1.0);
            }
            // e_x,k+1 is driven by the velocity over the step, w_{k+1}.
            a.push(row, e_off(k + 1) + 3, -dt);
            if k > 0 {
                for i in 0..3 {
                    a.push(row + i, e_off(k) + i, -1.0);
                }
                a.push(row + 3, e_off(k) + 3, -lag);
                varying.push(VaryingEntries {
                    xy: a.push(row, e_off(k) + 1, 0.0),
                    yx: a.push(row + 1, e_off(k), 0.0),
                    ytheta: a.push(row + 1, e_off(k) + 2, 0.0),
                });
            }
            a.push(row + 2, u_off(k) + 1, -dt);
            a.push(row + 3, u_off(k), -(1.0 - lag));
            b.extend_from_slice(&[0.0; NE]);
            row += NE;
        }
        let n_eq = row;
        let bound_row = row;
        for k in 0..n {
            for i in 0..NU {
                a.push(row, u_off(k) + i, 1.0);
                a.push(row + 1, u_off(k) + i, -1.0);
                b.extend_from_slice(&[0.0, 0.0]);
                row += 2;
            }
        }
        let rate_row = row;
        for k in 0..n {
            for i in 0..NU {
                a.push(row, u_off(k) + i, 1.0);
                a.push(row + 1, u_off(k) + i, -1.0);
                if k > 0 {
                    a.push(row, u_off(k - 1) + i, -1.0);
                    a.push(row + 1, u_off(k - 1) + i, 1.0);
                }
                b.extend_from_slice(&[0.0, 0.0]);
                row += 2;
            }
        }
        let (a_mat, a_pos) = a.build(row, nvar);
        let a_nz = a_mat.nzval.clone();
        let cones = [ZeroConeT(n_eq), NonnegativeConeT(row - n_eq)];
        let time_limit_s = quantised_time_limit(None, cfg.max_solve_time_s);
        // The numeric data (reference-dependent A and b) are written before every solve.
        let solver = DefaultSolver::new(
            &p_mat,
            &q,
            &a_mat,
            &b,
            &cones,
            mpc_settings(cfg.max_iterations, time_limit_s),
        )
        .map_err(|e| ConfigError::Design {
            what: "mpc-tracker".into(),
            message: e.to_string(),
        })?;
        Ok(Self {
            plan: vec![[0.0; 2]; n],
            steps: vec![[0.0; 3]; n],
            riccati: vec![RiccatiStep::default(); n],
            q_err: Mat4::from_diagonal(&Vec4::new(
                cfg.q_diag[0],
                cfg.q_diag[1],
                cfg.q_diag[2],
                cfg.velocity_weight,
            )),
            r_input: Mat2::from_diagonal(&Vec2::new(cfg.r_diag[0], cfg.r_diag[1])),
            relaxed: vec![[0.0; 2]; n],
            shortcut_steps: 0,
            cfg,
            trajectory,
            solver,
            a_nz,
            a_pos,
            varying,
            b,
            bound_row,
            rate_row,
            u_offset,
            plan_time_s: None,
            last_cmd: VelocityCommand::ZERO,
            velocity_estimate_m_s: 0.0,
            t0_s: None,
            last_time_s: None,
            budget_s: None,
            time_limit_s,
            stats: MpcStats::default(),
            event: None,
            signals: [
                ("x_d_m", 0.0),
                ("y_d_m", 0.0),
                ("theta_d_rad", 0.0),
                ("v_d_m_s", 0.0),
                ("omega_d_rad_s", 0.0),
                ("e_x_m", 0.0),
                ("e_y_m", 0.0),
                ("e_theta_rad", 0.0),
                ("velocity_error_m_s", 0.0),
                ("fallback", 0.0),
                ("fallbacks", 0.0),
                ("solve_time_s", 0.0),
            ],
        })
    }

    /// Solver statistics.
    pub fn stats(&self) -> MpcStats {
        self.stats
    }

    /// The reference trajectory.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// Steps whose plan came from the unconstrained shortcut (no solver call).
    pub fn unconstrained_steps(&self) -> u64 {
        self.shortcut_steps
    }

    /// The QP without its inequalities, solved exactly into `self.relaxed`: backward Riccati
    /// recursion of the affine model (value `eᵀP e + 2pᵀe`), then the forward pass from `e0`.
    /// `false` if a step's Hessian is singular or a number is not finite.
    fn relaxed_plan(&mut self, e0: &Vec4, lag: f64) -> bool {
        let n = self.cfg.horizon;
        let dt = self.cfg.dt_s;
        let (q, r) = (self.q_err, self.r_input);
        // V_N(e) = eᵀ Q_N e.
        let mut p_mat = q * self.cfg.terminal_weight;
        let mut p_vec = Vec4::zeros();
        for k in (0..n).rev() {
            let [vk, wk, c_w] = self.steps[k];
            let (a, b, c) = step_model(dt, lag, vk, wk, c_w);
            let g = p_mat * c + p_vec;
            let bt_s = b.transpose() * p_mat;
            let h = r + bt_s * b;
            let Some(h_inv) = h.try_inverse() else {
                return false;
            };
            let gain = h_inv * bt_s * a;
            let offset = h_inv * (b.transpose() * g);
            self.riccati[k] = RiccatiStep {
                a,
                b,
                c,
                gain,
                offset,
            };
            let closed = a - b * gain;
            // V_k = Q_k + the optimal cost-to-go (Q_0 is not part of the QP: e_0 is given).
            let qk = if k > 0 { q } else { Mat4::zeros() };
            p_mat = qk + a.transpose() * p_mat * closed;
            p_mat = 0.5 * (p_mat + p_mat.transpose());
            p_vec = closed.transpose() * g;
        }
        let mut e = *e0;
        for (step, planned) in self.riccati.iter().zip(self.relaxed.iter_mut()) {
            let u = -(step.gain * e) - step.offset;
            if !(u[0].is_finite() && u[1].is_finite()) {
                return false;
            }
            *planned = [u[0], u[1]];
            e = step.a * e + step.b * u + step.c;
        }
        true
    }

    /// Whether `self.relaxed` satisfies every inequality row of the QP (bounds and rates, with
    /// the right-hand sides of this step's data update).
    fn relaxed_feasible(&self) -> bool {
        let n = self.cfg.horizon;
        (0..n).all(|k| {
            (0..NU).all(|i| {
                let u = self.relaxed[k][i];
                let br = self.bound_row + 4 * k + 2 * i;
                let rr = self.rate_row + 4 * k + 2 * i;
                let du = if k > 0 { u - self.relaxed[k - 1][i] } else { u };
                u <= self.b[br] && -u <= self.b[br + 1] && du <= self.b[rr] && -du <= self.b[rr + 1]
            })
        })
    }

    fn set_a(&mut self, e: Entry, v: f64) {
        self.a_nz[self.a_pos[e.0]] = v;
    }

    fn clip(&self, u: [f64; 2], dt_c: f64) -> [f64; 2] {
        let l = self.cfg.limits;
        let dv = l.max_accel_m_s2 * dt_c;
        let dw = l.max_yaw_accel_rad_s2 * dt_c;
        [
            u[0].clamp(self.last_cmd.v_m_s - dv, self.last_cmd.v_m_s + dv)
                .clamp(-l.max_v_m_s, l.max_v_m_s),
            u[1].clamp(
                self.last_cmd.omega_rad_s - dw,
                self.last_cmd.omega_rad_s + dw,
            )
            .clamp(-l.max_omega_rad_s, l.max_omega_rad_s),
        ]
    }
}

impl Controller for MpcTracker {
    fn name(&self) -> &'static str {
        "mpc-tracker"
    }

    fn step(&mut self, obs: &Observation) -> Result<VelocityCommand, ControlFault> {
        check_observation(obs, self.last_time_s)?;
        let first = self.last_time_s.is_none();
        if first {
            self.velocity_estimate_m_s = obs.forward_velocity_m_s;
            self.last_cmd = VelocityCommand::new(obs.forward_velocity_m_s, obs.yaw_rate_rad_s);
            self.plan_time_s = None;
        }
        self.last_time_s = Some(obs.time_s);
        self.event = None;
        let t0 = *self.t0_s.get_or_insert(obs.time_s);
        let t = obs.time_s - t0;
        let n = self.cfg.horizon;
        let dt = self.cfg.dt_s;
        let lim = self.cfg.limits;
        let dt_c = self.cfg.control_period_s;

        let r0 = self.trajectory.sample(t);
        let (s, c) = r0.theta_rad.sin_cos();
        let dx = obs.pose.x_m - r0.x_m;
        let dy = obs.pose.y_m - r0.y_m;
        let e0 = [
            c * dx + s * dy,
            -s * dx + c * dy,
            wrap_angle(obs.pose.theta_rad - r0.theta_rad),
        ];
        // The robot's velocity against the reference's (the lag state w_0).
        if !first {
            // Slow correction toward the measurement (it shows the lean transient, which the
            // lag model leaves out on purpose).
            let g = (self.cfg.velocity_correction_per_s * self.cfg.control_period_s).min(1.0);
            self.velocity_estimate_m_s +=
                g * (obs.forward_velocity_m_s - self.velocity_estimate_m_s);
        }
        let w0 = self.velocity_estimate_m_s - r0.v_m_s;
        let lag = velocity_lag_pole(dt, self.cfg.velocity_lag_s);
        // b: dynamics (first block), bounds, rates; A: the time-varying −A_d,k.
        let mut ud_prev = [r0.v_m_s, r0.omega_rad_s];
        for k in 0..n {
            let rk = if k == 0 {
                r0
            } else {
                self.trajectory.sample(t + k as f64 * dt)
            };
            let (vk, wk) = (rk.v_m_s, rk.omega_rad_s);
            if k == 0 {
                self.b[0] = e0[0] + dt * wk * e0[1];
                self.b[1] = -dt * wk * e0[0] + e0[1] + dt * vk * e0[2];
                self.b[2] = e0[2];
                self.b[3] = lag * w0;
                self.steps[0] = [vk, wk, 0.0];
            } else {
                let ve = self.varying[k - 1];
                self.set_a(ve.xy, -dt * wk);
                self.set_a(ve.yx, dt * wk);
                self.set_a(ve.ytheta, -dt * vk);
                // The reference's own change of speed between steps.
                let c_w = lag * (ud_prev[0] - vk);
                self.b[NE * k + 3] = c_w;
                self.steps[k] = [vk, wk, c_w];
            }
            let ud = [vk, wk];
            let maxes = [lim.max_v_m_s, lim.max_omega_rad_s];
            let rates = [lim.max_accel_m_s2, lim.max_yaw_accel_rad_s2];
            let prev_cmd = [self.last_cmd.v_m_s, self.last_cmd.omega_rad_s];
            for i in 0..NU {
                let br = self.bound_row + 4 * k + 2 * i;
                self.b[br] = maxes[i] - ud[i];
                self.b[br + 1] = maxes[i] + ud[i];
                let rr = self.rate_row + 4 * k + 2 * i;
                if k == 0 {
                    self.b[rr] = rates[i] * dt_c + prev_cmd[i] - ud[i];
                    self.b[rr + 1] = rates[i] * dt_c - prev_cmd[i] + ud[i];
                } else {
                    self.b[rr] = rates[i] * dt - (ud[i] - ud_prev[i]);
                    self.b[rr + 1] = rates[i] * dt + (ud[i] - ud_prev[i]);
                }
            }
            ud_prev = ud;
        }
        let e0v = Vec4::new(e0[0], e0[1], e0[2], w0);
        let shortcut = self.cfg.unconstrained_shortcut
            && self.relaxed_plan(&e0v, lag)
            && self.relaxed_feasible();
        let (status, solve_time) = if shortcut {
            self.shortcut_steps += 1;
            self.stats.last_iterations = 0;
            (SolverStatus::Solved, 0.0)
        } else {
            if self.solver.update_A(&self.a_nz).is_err() || self.solver.update_b(&self.b).is_err() {
                return Err(ControlFault::NonFiniteOutput { signal: "mpc data" });
            }
            let want = quantised_time_limit(self.budget_s, self.cfg.max_solve_time_s);
            if want != self.time_limit_s {
                let mut st = self.solver.settings().clone();
                st.time_limit = want;
                if self.solver.update_settings(st).is_ok() {
                    self.time_limit_s = want;
                }
            }
            restart_solver_clock(&mut self.solver);
            self.solver.solve();
            self.stats.last_iterations = self.solver.solution.iterations;
            let x = &self.solver.solution.x;
            for (k, r) in self.relaxed.iter_mut().enumerate() {
                *r = [x[self.u_offset + NU * k], x[self.u_offset + NU * k + 1]];
            }
            (self.solver.solution.status, self.solver.solution.solve_time)
        };
        self.stats.solves += 1;
        self.stats.last_solve_time_s = solve_time;
        let first = self.relaxed[0];
        let solved = status == SolverStatus::Solved && first.iter().all(|v| v.is_finite());
        let u = if solved {
            // Store the plan as absolute commands for a shifted fallback.
            for k in 0..n {
                let [vk, wk, _] = self.steps[k];
                self.plan[k] = [vk + self.relaxed[k][0], wk + self.relaxed[k][1]];
            }
            self.plan_time_s = Some(t);
            self.clip([r0.v_m_s + first[0], r0.omega_rad_s + first[1]], dt_c)
        } else {
            self.stats.fallbacks += 1;
            self.event = Some(ControllerEvent::MpcFallback {
                time_s: obs.time_s,
                status: status_name(status),
                solve_time_s: solve_time,
            });
            let held = [self.last_cmd.v_m_s, self.last_cmd.omega_rad_s];
            let shifted = match self.plan_time_s {
                Some(tp) => {
                    let j = ((t - tp) / dt).floor().max(0.0) as usize;
                    if j < n { self.plan[j] } else { held }
                }
                None => [r0.v_m_s, r0.omega_rad_s],
            };
            self.clip(shifted, dt_c)
        };
        let cmd = VelocityCommand::new(u[0], u[1]);
        if !cmd.v_m_s.is_finite() || !cmd.omega_rad_s.is_finite() {
            return Err(ControlFault::NonFiniteOutput { signal: "u" });
        }
        self.last_cmd = cmd;
        // The lag model's velocity one control period on, driven by this command.
        let ac = velocity_lag_pole(dt_c, self.cfg.velocity_lag_s);
        self.velocity_estimate_m_s = ac * self.velocity_estimate_m_s + (1.0 - ac) * cmd.v_m_s;
        let vals = [
            r0.x_m,
            r0.y_m,
            r0.theta_rad,
            r0.v_m_s,
            r0.omega_rad_s,
            e0[0],
            e0[1],
            e0[2],
            w0,
            f64::from(u8::from(!solved)),
            self.stats.fallbacks as f64,
            solve_time,
        ];
        for (sg, v) in self.signals.iter_mut().zip(vals) {
            sg.1 = v;
        }
        Ok(cmd)
    }

    fn reset(&mut self) {
        self.t0_s = None;
        self.last_time_s = None;
        self.plan_time_s = None;
        self.last_cmd = VelocityCommand::ZERO;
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
    use rmp_model::Pose;

    fn at_rest(t: f64) -> Observation {
        Observation::at_rest(t, Pose::new(0.0, 0.0, 0.0))
    }

    #[test]
    fn bad_lag_settings_name_their_field() {
        for (cfg, field) in [
            (
                MpcTrackerConfig {
                    velocity_lag_s: -0.1,
                    ..Default::default()
                },
                "velocity_lag_s",
            ),
            (
                MpcTrackerConfig {
                    velocity_correction_per_s: f64::NAN,
                    ..Default::default()
                },
                "velocity_correction_per_s",
            ),
        ] {
            let err = MpcTracker::new(cfg).expect_err("invalid").to_string();
            assert!(err.contains(field), "{err}");
        }
    }

    #[test]
    fn velocity_estimate_follows_the_lag_model_of_the_commands() {
        // A robot that does not move (the measurement stays 0) with no correction: the
        // estimate is the lag model driven by the commands sent, so after one command u it is
        // (1 − e^(−dt_c/T))·u.
        let cfg = MpcTrackerConfig {
            velocity_correction_per_s: 0.0,
            max_solve_time_s: 60.0,
            ..Default::default()
        };
        let lag = cfg.velocity_lag_s;
        let dt_c = cfg.control_period_s;
        let mut mpc = MpcTracker::new(cfg).expect("builds");
        let u = mpc.step(&at_rest(0.0)).expect("step").v_m_s;
        assert!(u > 0.0, "the circle starts forward: {u}");
        let expected = (1.0 - (-dt_c / lag).exp()) * u;
        assert!((mpc.velocity_estimate_m_s - expected).abs() < 1e-15);
        let v_d = mpc.trajectory().sample(0.01).v_m_s;
        mpc.step(&at_rest(0.01)).expect("step");
        let w0 = mpc
            .signals()
            .iter()
            .find(|(n, _)| *n == "velocity_error_m_s")
            .map(|(_, v)| *v)
            .expect("signal");
        assert!((w0 - (expected - v_d)).abs() < 1e-12, "{w0}");
    }

    /// Drives a kinematic unicycle with a first-order velocity lag (like the balancing robot)
    /// for `steps` cycles from `start`, returning the commands.
    fn drive(
        cfg: MpcTrackerConfig,
        start: Pose,
        steps: usize,
    ) -> (Vec<VelocityCommand>, MpcTracker) {
        let mut mpc = MpcTracker::new(cfg).expect("builds");
        let mut pose = start;
        let mut v = 0.0;
        let mut out = Vec::with_capacity(steps);
        for k in 0..steps {
            let mut obs = Observation::at_rest(k as f64 * 0.01, pose);
            obs.forward_velocity_m_s = v;
            let cmd = mpc.step(&obs).expect("step");
            v += (cmd.v_m_s - v) * (1.0 - (-0.01f64 / 0.4).exp());
            pose = pose.advanced_along_arc(v * 0.01, cmd.omega_rad_s * 0.01);
            out.push(cmd);
        }
        (out, mpc)
    }

    #[test]
    fn unconstrained_shortcut_agrees_with_the_solver() {
        // Same closed loop with and without the shortcut: the commands agree to the solver's
        // tolerance, the shortcut is taken on most steps once the limits no longer bind, and
        // never while they do (the start from 0.5 m off the path saturates the rate limit).
        let cfg = |shortcut: bool| MpcTrackerConfig {
            unconstrained_shortcut: shortcut,
            max_solve_time_s: 60.0,
            ..Default::default()
        };
        let start = Pose::new(-0.5, 0.3, 0.5);
        let (with, fast) = drive(cfg(true), start, 2000);
        let (without, slow) = drive(cfg(false), start, 2000);
        let worst = with
            .iter()
            .zip(&without)
            .map(|(a, b)| {
                (a.v_m_s - b.v_m_s)
                    .abs()
                    .max((a.omega_rad_s - b.omega_rad_s).abs())
            })
            .fold(0.0, f64::max);
        println!(
            "shortcut on {} of 2000 steps; worst command difference {worst:.2e}",
            fast.unconstrained_steps()
        );
        // Clarabel stops at an absolute gap of 1e-6: near the path the objective is ~1e-8, so
        // its plan is accurate to ~1e-4 m/s there; the recursion is exact.
        assert!(worst < 1e-3, "{worst}");
        assert_eq!(slow.unconstrained_steps(), 0);
        assert!(
            fast.unconstrained_steps() > 1500,
            "{}",
            fast.unconstrained_steps()
        );
        assert!(
            fast.unconstrained_steps() < 2000,
            "the start must need the solver"
        );
        assert_eq!(fast.stats().fallbacks, 0);
    }

    #[test]
    fn relaxed_plan_is_the_qp_optimum_when_no_limit_binds() {
        // On the path with the robot at the reference speed nothing binds: the Riccati plan and
        // clarabel's solution of the same QP agree over the whole horizon.
        // Generous rate limits keep every row inactive for a 2 cm start error, so clarabel's
        // answer (to its tolerance) is the exact optimum the recursion computes.
        let cfg = MpcTrackerConfig {
            unconstrained_shortcut: false,
            max_solve_time_s: 60.0,
            limits: CommandLimits {
                max_accel_m_s2: 50.0,
                max_yaw_accel_rad_s2: 100.0,
                ..CommandLimits::RMP100
            },
            ..Default::default()
        };
        let mut mpc = MpcTracker::new(cfg).expect("builds");
        let r = mpc.trajectory().sample(0.0);
        let mut obs = Observation::at_rest(0.0, Pose::new(0.02, -0.01, 0.01));
        obs.forward_velocity_m_s = r.v_m_s;
        obs.yaw_rate_rad_s = r.omega_rad_s;
        mpc.step(&obs).expect("step");
        let solver_plan = mpc.relaxed.clone();
        let lag = velocity_lag_pole(mpc.cfg.dt_s, mpc.cfg.velocity_lag_s);
        // The model state of that step: e_0 and w_0 from the signals.
        let sig = |n: &str| {
            mpc.signals()
                .iter()
                .find(|(k, _)| *k == n)
                .map(|(_, v)| *v)
                .unwrap()
        };
        let e0 = Vec4::new(
            sig("e_x_m"),
            sig("e_y_m"),
            sig("e_theta_rad"),
            sig("velocity_error_m_s"),
        );
        assert!(mpc.relaxed_plan(&e0, lag));
        assert!(mpc.relaxed_feasible(), "{:?}", &mpc.relaxed[..3]);
        for (k, (a, b)) in mpc.relaxed.iter().zip(&solver_plan).enumerate() {
            assert!(
                (a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6,
                "step {k}: Riccati {a:?} vs clarabel {b:?}"
            );
        }
    }
}
