//! LQR balancing (thesis §3.3.1 and §7.1): `τ = −K z` (3.21) with `K` from the Riccati equation
//! for `J = ∫ zᵀQz + τᵀRτ` (3.22), turned into (v_c, ω_c) by (7.1)–(7.2).
//!
//! The gain is designed at construction from rmp-model's linearisation about upright rest
//! ([`rmp_model::Dynamics::linearize_upright`]) with the continuous solver
//! ([`crate::riccati::solve_care`], as the thesis) or, with `design = "discrete"`, the discrete
//! one on the zero-order-hold model at `dt_s` ([`crate::riccati::solve_dare`]). Defaults:
//! `Q = 100·I`, `R = I` — with the thesis' printed (no reaction) input map these reproduce the
//! x and θ columns of the printed K of §7.1.1 to four digits (docs/thesis-notes.md). The default
//! input map is rmp-model's default, [`InputMap::BodyReaction`] (motor torque reacts on the
//! body, as on the real RMP); `input_map = "thesis-printed"` gives the thesis' model. A fixed
//! `gain` may be given instead of a design.
//!
//! - [`LqrRegulator`] (`lqr-regulator`): regulates z to the setpoint (x_r, θ) with α = 0.
//! - [`LqrTracker`] (`lqr-tracker`): tracks a trajectory in the robot's own variables — the
//!   reference is x_r(t) = arc length s(t) = ∫v_d dt and θ_d(t) (unwrapped), with ẋ_r = v_d and
//!   θ̇ = ω_d; as in the thesis (§7.2) only relative variables are fed back, so the drawn path
//!   drifts in the world frame while x_r and θ follow.
//! - [`LqrIntegral`] (`lqr-integral`): the 7-state variant of §7.1.1 with `∫(x_r − x_set) dt`
//!   appended: z⁷ = [x, θ, α, ẋ, θ̇, α̇, ∫x]. The printed 7-state gain lists its columns as
//!   [x_r, ẋ_r, ∫x_r, θ, θ̇, α, α̇] but its values (∓ on the 2nd and 6th columns, the
//!   differential ones) only fit the order [x, θ, ∫x, α, ẋ, θ̇, α̇]; [`THESIS_INTEGRAL_GAIN`]
//!   is that matrix re-ordered to ours. Its k_i = −10⁻⁶ gives no integral action to speak of,
//!   so the default design weights the integral with `q_integral = 10`.
//!
//! Torques are saturated at the wheel's peak torque (rmp-model's
//! [`rmp_model::Limits::peak_wheel_torque_nm`], 90.7 N·m) before the conversion.

use nalgebra::{DMatrix, SMatrix};
use rmp_model::{Dynamics, InputMap, Parameters};
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, finite, non_negative, positive};
use crate::controller::{ControlFault, Controller, Signal, check_observation, wrap_angle};
use crate::observation::{Observation, VelocityCommand};
use crate::riccati::{solve_care, solve_dare};
use crate::safety::CommandLimits;
use crate::tractor::{ConversionMasses, TorqueToVelocity, tractor_state};
use crate::trajectory::{Trajectory, TrajectoryConfig};

/// Which Riccati equation designs the gain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LqrDesign {
    /// Continuous-time CARE on (A, B) — the thesis' design.
    #[default]
    Continuous,
    /// Discrete-time DARE on the ZOH model at `dt_s`.
    Discrete,
}

/// The printed 7-state gain of §7.1.1 re-ordered to z⁷ = [x, θ, α, ẋ, θ̇, α̇, ∫x] (see the
/// module docs). Rows: τ_l, τ_r.
pub const THESIS_INTEGRAL_GAIN: [[f64; 7]; 2] = [
    [-17.7679, -5.1, -126.37, -15.726, -5.2, -49.205, -0.000001],
    [-17.7679, 5.1, -126.37, -15.726, 5.2, -49.205, -0.000001],
];

/// The printed 6-state gain of §7.1.1 (rows τ_l, τ_r; z = [x, θ, α, ẋ, θ̇, α̇]) with the sign
/// of the ẋ column in row 2 corrected (a print error, docs/thesis-notes.md).
pub const THESIS_GAIN: [[f64; 6]; 2] = [
    [-7.0711, -7.0711, -175.501, -14.8468, -7.836, -41.4221],
    [-7.0711, 7.0711, -175.501, -14.8468, 7.836, -41.4221],
];

/// Continuous (A, B) of the tractor model for a robot and input map, as dynamic matrices.
pub fn tractor_model(
    params: &Parameters,
    input_map: InputMap,
) -> Result<(DMatrix<f64>, DMatrix<f64>), ConfigError> {
    let dynamics = Dynamics::new(*params).map_err(|e| ConfigError::Design {
        what: "tractor model".into(),
        message: e.to_string(),
    })?;
    let lin = dynamics.with_input_map(input_map).linearize_upright();
    let a = DMatrix::from_fn(6, 6, |i, j| lin.a[(i, j)]);
    let b = DMatrix::from_fn(6, 2, |i, j| lin.b[(i, j)]);
    Ok((a, b))
}

/// Zero-order-hold discretisation of (A, B) at `dt_s` (Van Loan: one matrix exponential).
pub fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, dt_s: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let m = b.ncols();
    let mut big = DMatrix::<f64>::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * dt_s));
    big.view_mut((0, n), (n, m)).copy_from(&(b * dt_s));
    let e = big.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

fn diag_checked(
    field: &str,
    d: &[f64],
    strictly_positive: bool,
) -> Result<DMatrix<f64>, ConfigError> {
    for (i, v) in d.iter().enumerate() {
        let f = format!("{field}[{i}]");
        if strictly_positive {
            positive(&f, *v)?;
        } else {
            non_negative(&f, *v)?;
        }
    }
    Ok(DMatrix::from_diagonal(
        &nalgebra::DVector::from_column_slice(d),
    ))
}

/// Design an LQR gain `K` (rows = inputs) for (A, B) with diagonal weights; errors name
/// `q_diag[i]` / `r_diag[i]` or report the Riccati failure.
pub fn design_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q_diag: &[f64],
    r_diag: &[f64],
    design: LqrDesign,
    dt_s: f64,
) -> Result<DMatrix<f64>, ConfigError> {
    if q_diag.len() != a.nrows() {
        return Err(ConfigError::invalid(
            "q_diag",
            format!("needs {} entries, got {}", a.nrows(), q_diag.len()),
        ));
    }
    if r_diag.len() != b.ncols() {
        return Err(ConfigError::invalid(
            "r_diag",
            format!("needs {} entries, got {}", b.ncols(), r_diag.len()),
        ));
    }
    let q = diag_checked("q_diag", q_diag, false)?;
    let r = diag_checked("r_diag", r_diag, true)?;
    let sol = match design {
        LqrDesign::Continuous => solve_care(a, b, &q, &r),
        LqrDesign::Discrete => {
            positive("dt_s", dt_s)?;
            let (ad, bd) = zoh(a, b, dt_s);
            solve_dare(&ad, &bd, &q, &r)
        }
    }
    .map_err(|e| ConfigError::Design {
        what: "LQR gain".into(),
        message: e.to_string(),
    })?;
    Ok(sol.k)
}

fn to_static<const N: usize>(k: &DMatrix<f64>) -> SMatrix<f64, 2, N> {
    SMatrix::<f64, 2, N>::from_fn(|i, j| k[(i, j)])
}

fn gain_from_rows<const N: usize>(rows: &[[f64; N]; 2]) -> Result<SMatrix<f64, 2, N>, ConfigError> {
    for (i, row) in rows.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            finite(&format!("gain[{i}][{j}]"), *v)?;
        }
    }
    Ok(SMatrix::<f64, 2, N>::from_fn(|i, j| rows[i][j]))
}

/// Shared design settings of the LQR controllers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LqrRegulatorConfig {
    /// diag(Q) for z = [x, θ, α, ẋ, θ̇, α̇]. Default 100 each.
    pub q_diag: [f64; 6],
    /// diag(R) for [τ_l, τ_r]. Default 1 each.
    pub r_diag: [f64; 2],
    /// CARE (thesis) or DARE.
    pub design: LqrDesign,
    /// Control period (s): the DARE's sample time and the conversion's nominal step.
    pub dt_s: f64,
    /// Which model the design uses.
    pub input_map: InputMap,
    /// A fixed gain instead of a design (rows τ_l, τ_r), e.g. [`THESIS_GAIN`].
    pub gain: Option<[[f64; 6]; 2]>,
    /// Setpoint for x_r (m).
    pub setpoint_x_m: f64,
    /// Setpoint for θ (rad).
    pub setpoint_theta_rad: f64,
    /// Command limits (the conversion's integrals are kept within them).
    pub limits: CommandLimits,
}

impl Default for LqrRegulatorConfig {
    fn default() -> Self {
        Self {
            q_diag: [100.0; 6],
            r_diag: [1.0; 2],
            design: LqrDesign::Continuous,
            dt_s: 0.01,
            input_map: InputMap::default(),
            gain: None,
            setpoint_x_m: 0.0,
            setpoint_theta_rad: 0.0,
            limits: CommandLimits::RMP100,
        }
    }
}

impl LqrRegulatorConfig {
    /// Validate and design (or take) the gain for robot `params`.
    pub fn gain_for(&self, params: &Parameters) -> Result<SMatrix<f64, 2, 6>, ConfigError> {
        positive("dt_s", self.dt_s)?;
        finite("setpoint_x_m", self.setpoint_x_m)?;
        finite("setpoint_theta_rad", self.setpoint_theta_rad)?;
        self.limits.validate().map_err(|e| e.within("limits"))?;
        if let Some(rows) = &self.gain {
            return gain_from_rows(rows);
        }
        let (a, b) = tractor_model(params, self.input_map)?;
        let k = design_gain(&a, &b, &self.q_diag, &self.r_diag, self.design, self.dt_s)?;
        Ok(to_static(&k))
    }
}

/// The torque law with saturation and conversion shared by the three LQR controllers.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TorqueStage {
    conv: TorqueToVelocity,
    torque_limit_nm: f64,
    pub(crate) tau: [f64; 2],
}

impl TorqueStage {
    pub(crate) fn new(params: &Parameters, limits: CommandLimits, dt_s: f64) -> Self {
        Self {
            conv: TorqueToVelocity::new(ConversionMasses::from_parameters(params), limits, dt_s),
            torque_limit_nm: params.limits.peak_wheel_torque_nm(),
            tau: [0.0; 2],
        }
    }

    pub(crate) fn start(&mut self, obs: &Observation) {
        self.conv.set(VelocityCommand::new(
            obs.forward_velocity_m_s,
            obs.yaw_rate_rad_s,
        ));
    }

    /// Restarts the torque integrals (7.2) at `cmd` (bumpless hand-over from another law).
    pub(crate) fn restart_at(&mut self, cmd: VelocityCommand) {
        self.conv.set(cmd);
    }

    pub(crate) fn apply(
        &mut self,
        tau: [f64; 2],
        dt: f64,
    ) -> Result<VelocityCommand, ControlFault> {
        if !tau[0].is_finite() || !tau[1].is_finite() {
            return Err(ControlFault::NonFiniteOutput { signal: "tau" });
        }
        let lim = self.torque_limit_nm;
        self.tau = [tau[0].clamp(-lim, lim), tau[1].clamp(-lim, lim)];
        Ok(self.conv.step(self.tau, dt))
    }
}

/// LQR regulator (3.21) for tractor mode. Factory name `lqr-regulator`.
#[derive(Debug, Clone)]
pub struct LqrRegulator {
    cfg: LqrRegulatorConfig,
    k: SMatrix<f64, 2, 6>,
    stage: TorqueStage,
    last_time_s: Option<f64>,
    signals: [Signal; 8],
}

impl LqrRegulator {
    /// Design the regulator for robot `params`.
    pub fn new(cfg: LqrRegulatorConfig, params: &Parameters) -> Result<Self, ConfigError> {
        let k = cfg.gain_for(params)?;
        Ok(Self {
            stage: TorqueStage::new(params, cfg.limits, cfg.dt_s),
            cfg,
            k,
            last_time_s: None,
            signals: [
                ("tau_left_nm", 0.0),
                ("tau_right_nm", 0.0),
                ("x_err_m", 0.0),
                ("theta_err_rad", 0.0),
                ("pitch_rad", 0.0),
                ("v_c_m_s", 0.0),
                ("omega_c_rad_s", 0.0),
                ("torque_saturated", 0.0),
            ],
        })
    }

    /// The gain in use (rows τ_l, τ_r; columns z).
    pub fn gain(&self) -> &SMatrix<f64, 2, 6> {
        &self.k
    }

    /// The (saturated) wheel torques of the last step, [τ_l, τ_r] (N·m).
    pub fn torque_nm(&self) -> [f64; 2] {
        self.stage.tau
    }

    /// Moves the position set-point x_r (m), e.g. to where a push left the robot.
    pub fn set_setpoint_x_m(&mut self, x_m: f64) {
        self.cfg.setpoint_x_m = x_m;
    }

    /// Restarts the (7.2) integrals at `cmd` (bumpless hand-over from another law).
    pub(crate) fn restart_at(&mut self, cmd: VelocityCommand) {
        self.stage.restart_at(cmd);
    }

    /// The torque law alone: τ = −K(z − z_set), unsaturated.
    pub fn torque_law(&self, obs: &Observation) -> [f64; 2] {
        let mut z = tractor_state(obs);
        z[0] -= self.cfg.setpoint_x_m;
        z[1] = wrap_angle(z[1] - self.cfg.setpoint_theta_rad);
        let zv = SMatrix::<f64, 6, 1>::from_column_slice(&z);
        let tau = -(self.k * zv);
        [tau[0], tau[1]]
    }
}

impl Controller for LqrRegulator {
    fn name(&self) -> &'static str {
        "lqr-regulator"
    }

    fn step(&mut self, obs: &Observation) -> Result<VelocityCommand, ControlFault> {
        let dt = check_observation(obs, self.last_time_s)?;
        if self.last_time_s.is_none() {
            self.stage.start(obs);
        }
        self.last_time_s = Some(obs.time_s);
        let tau = self.torque_law(obs);
        let cmd = self.stage.apply(tau, dt)?;
        let sat = self.stage.tau != tau;
        let vals = [
            self.stage.tau[0],
            self.stage.tau[1],
            obs.forward_displacement_m - self.cfg.setpoint_x_m,
            wrap_angle(obs.pose.theta_rad - self.cfg.setpoint_theta_rad),
            obs.pitch_rad,
            cmd.v_m_s,
            cmd.omega_rad_s,
            f64::from(u8::from(sat)),
        ];
        for (s, v) in self.signals.iter_mut().zip(vals) {
            s.1 = v;
        }
        Ok(cmd)
    }

    fn reset(&mut self) {
        self.last_time_s = None;
        self.stage.tau = [0.0; 2];
    }

    fn signals(&self) -> &[Signal] {
        &self.signals
    }
}

/// Configuration of [`LqrTracker`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LqrTrackerConfig {
    /// diag(Q) for z. Default 100 each.
    pub q_diag: [f64; 6],
    /// diag(R). Default 1 each.
    pub r_diag: [f64; 2],
    /// CARE or DARE.
    pub design: LqrDesign,
    /// Control period (s).
    pub dt_s: f64,
    /// Which model the design uses.
    pub input_map: InputMap,
    /// A fixed gain instead of a design.
    pub gain: Option<[[f64; 6]; 2]>,
    /// The reference (default: the thesis' circle).
    pub trajectory: TrajectoryConfig,
    /// Command limits (the trajectory is checked against them).
    pub limits: CommandLimits,
}

impl Default for LqrTrackerConfig {
    fn default() -> Self {
        let r = LqrRegulatorConfig::default();
        Self {
            q_diag: r.q_diag,
            r_diag: r.r_diag,
            design: r.design,
            dt_s: r.dt_s,
            input_map: r.input_map,
            gain: None,
            trajectory: TrajectoryConfig::default(),
            limits: CommandLimits::RMP100,
        }
    }
}

/// LQR trajectory tracker in the robot's own variables (x_r, θ). Factory name `lqr-tracker`.
#[derive(Debug, Clone)]
pub struct LqrTracker {
    k: SMatrix<f64, 2, 6>,
    trajectory: Trajectory,
    stage: TorqueStage,
    t0_s: Option<f64>,
    last_time_s: Option<f64>,
    s_ref_m: f64,
    theta_ref_rad: f64,
    last_v_d: f64,
    last_theta_d: f64,
    x0_m: f64,
    theta0_rad: f64,
    signals: [Signal; 8],
}

impl LqrTracker {
    /// Design the tracker for robot `params`; the trajectory is checked against the limits.
    pub fn new(cfg: LqrTrackerConfig, params: &Parameters) -> Result<Self, ConfigError> {
        let reg = LqrRegulatorConfig {
            q_diag: cfg.q_diag,
            r_diag: cfg.r_diag,
            design: cfg.design,
            dt_s: cfg.dt_s,
            input_map: cfg.input_map,
            gain: cfg.gain,
            limits: cfg.limits,
            ..Default::default()
        };
        let k = reg.gain_for(params)?;
        let trajectory = Trajectory::new(&cfg.trajectory).map_err(|e| e.within("trajectory"))?;
        trajectory
            .check_limits(&cfg.limits)
            .map_err(|e| ConfigError::invalid("trajectory", e.to_string()))?;
        Ok(Self {
            k,
            trajectory,
            stage: TorqueStage::new(params, cfg.limits, cfg.dt_s),
            t0_s: None,
            last_time_s: None,
            s_ref_m: 0.0,
            theta_ref_rad: 0.0,
            last_v_d: 0.0,
            last_theta_d: 0.0,
            x0_m: 0.0,
            theta0_rad: 0.0,
            signals: [
                ("tau_left_nm", 0.0),
                ("tau_right_nm", 0.0),
                ("x_ref_m", 0.0),
                ("theta_ref_rad", 0.0),
                ("v_d_m_s", 0.0),
                ("omega_d_rad_s", 0.0),
                ("x_err_m", 0.0),
                ("theta_err_rad", 0.0),
            ],
        })
    }

    /// The (saturated) wheel torques of the last step (N·m).
    pub fn torque_nm(&self) -> [f64; 2] {
        self.stage.tau
    }
}

impl Controller for LqrTracker {
    fn name(&self) -> &'static str {
        "lqr-tracker"
    }

    fn step(&mut self, obs: &Observation) -> Result<VelocityCommand, ControlFault> {
        let dt = check_observation(obs, self.last_time_s)?;
        let t0 = *self.t0_s.get_or_insert(obs.time_s);
        let r = self.trajectory.sample(obs.time_s - t0);
        if self.last_time_s.is_none() {
            self.stage.start(obs);
            // The reference starts where the robot is: x_r and θ are relative variables.
            self.x0_m = obs.forward_displacement_m;
            self.theta0_rad = obs.pose.theta_rad;
            self.s_ref_m = 0.0;
            self.theta_ref_rad = 0.0;
        } else {
            self.s_ref_m += 0.5 * (self.last_v_d + r.v_m_s) * dt;
            self.theta_ref_rad += wrap_angle(r.theta_rad - self.last_theta_d);
        }
        self.last_time_s = Some(obs.time_s);
        self.last_v_d = r.v_m_s;
        self.last_theta_d = r.theta_rad;
        let z = tractor_state(obs);
        let x_ref = self.x0_m + self.s_ref_m;
        let th_ref = self.theta0_rad + self.theta_ref_rad;
        let err = SMatrix::<f64, 6, 1>::from_column_slice(&[
            z[0] - x_ref,
            wrap_angle(z[1] - th_ref),
            z[2],
            z[3] - r.v_m_s,
            z[4] - r.omega_rad_s,
            z[5],
        ]);
        let tau = -(self.k * err);
        let cmd = self.stage.apply([tau[0], tau[1]], dt)?;
        let vals = [
            self.stage.tau[0],
            self.stage.tau[1],
            x_ref,
            th_ref,
            r.v_m_s,
            r.omega_rad_s,
            err[0],
            err[1],
        ];
        for (s, v) in self.signals.iter_mut().zip(vals) {
            s.1 = v;
        }
        Ok(cmd)
    }

    fn reset(&mut self) {
        self.t0_s = None;
        self.last_time_s = None;
        self.stage.tau = [0.0; 2];
    }

    fn signals(&self) -> &[Signal] {
        &self.signals
    }
}

/// Configuration of [`LqrIntegral`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LqrIntegralConfig {
    /// diag(Q) for z⁷ = [x, θ, α, ẋ, θ̇, α̇, ∫x]. Default 100 each and 10 on ∫x.
    pub q_diag: [f64; 7],
    /// diag(R). Default 1 each.
    pub r_diag: [f64; 2],
    /// CARE or DARE.
    pub design: LqrDesign,
    /// Control period (s).
    pub dt_s: f64,
    /// Which model the design uses.
    pub input_map: InputMap,
    /// A fixed 7-column gain instead of a design, e.g. [`THESIS_INTEGRAL_GAIN`].
    pub gain: Option<[[f64; 7]; 2]>,
    /// Setpoint for x_r (m).
    pub setpoint_x_m: f64,
    /// Setpoint for θ (rad).
    pub setpoint_theta_rad: f64,
    /// |∫(x − x_set) dt| is kept below this (m·s): anti-windup.
    pub integral_limit_m_s: f64,
    /// Command limits.
    pub limits: CommandLimits,
}

impl Default for LqrIntegralConfig {
    fn default() -> Self {
        Self {
            q_diag: [100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 10.0],
            r_diag: [1.0; 2],
            design: LqrDesign::Continuous,
            dt_s: 0.01,
            input_map: InputMap::default(),
            gain: None,
            setpoint_x_m: 0.0,
            setpoint_theta_rad: 0.0,
            integral_limit_m_s: 2.0,
            limits: CommandLimits::RMP100,
        }
    }
}

impl LqrIntegralConfig {
    /// Validate and design (or take) the 7-state gain.
    pub fn gain_for(&self, params: &Parameters) -> Result<SMatrix<f64, 2, 7>, ConfigError> {
        positive("dt_s", self.dt_s)?;
        positive("integral_limit_m_s", self.integral_limit_m_s)?;
        finite("setpoint_x_m", self.setpoint_x_m)?;
        finite("setpoint_theta_rad", self.setpoint_theta_rad)?;
        self.limits.validate().map_err(|e| e.within("limits"))?;
        if let Some(rows) = &self.gain {
            return gain_from_rows(rows);
        }
        let (a6, b6) = tractor_model(params, self.input_map)?;
        let mut a = DMatrix::<f64>::zeros(7, 7);
        a.view_mut((0, 0), (6, 6)).copy_from(&a6);
        a[(6, 0)] = 1.0; // d/dt ∫x = x
        let mut b = DMatrix::<f64>::zeros(7, 2);
        b.view_mut((0, 0), (6, 2)).copy_from(&b6);
        let k = design_gain(&a, &b, &self.q_diag, &self.r_diag, self.design, self.dt_s)?;
        Ok(to_static(&k))
    }
}

/// LQR with integral action on x_r (§7.1.1). Factory name `lqr-integral`.
#[derive(Debug, Clone)]
pub struct LqrIntegral {
    cfg: LqrIntegralConfig,
    k: SMatrix<f64, 2, 7>,
    stage: TorqueStage,
    integral_m_s: f64,
    last_x_err: f64,
    last_time_s: Option<f64>,
    signals: [Signal; 7],
}

impl LqrIntegral {
    /// Design the controller for robot `params`.
    pub fn new(cfg: LqrIntegralConfig, params: &Parameters) -> Result<Self, ConfigError> {
        let k = cfg.gain_for(params)?;
        Ok(Self {
            stage: TorqueStage::new(params, cfg.limits, cfg.dt_s),
            cfg,
            k,
            integral_m_s: 0.0,
            last_x_err: 0.0,
            last_time_s: None,
            signals: [
                ("tau_left_nm", 0.0),
                ("tau_right_nm", 0.0),
                ("x_err_m", 0.0),
                ("theta_err_rad", 0.0),
                ("x_integral_m_s", 0.0),
                ("v_c_m_s", 0.0),
                ("omega_c_rad_s", 0.0),
            ],
        })
    }

    /// The gain in use (rows τ_l, τ_r; columns z⁷).
    pub fn gain(&self) -> &SMatrix<f64, 2, 7> {
        &self.k
    }

    /// The (saturated) wheel torques of the last step (N·m).
    pub fn torque_nm(&self) -> [f64; 2] {
        self.stage.tau
    }
}

impl Controller for LqrIntegral {
    fn name(&self) -> &'static str {
        "lqr-integral"
    }

    fn step(&mut self, obs: &Observation) -> Result<VelocityCommand, ControlFault> {
        let dt = check_observation(obs, self.last_time_s)?;
        let z = tractor_state(obs);
        let x_err = z[0] - self.cfg.setpoint_x_m;
        if self.last_time_s.is_none() {
            self.stage.start(obs);
            self.integral_m_s = 0.0;
        } else {
            let lim = self.cfg.integral_limit_m_s;
            self.integral_m_s =
                (self.integral_m_s + 0.5 * (self.last_x_err + x_err) * dt).clamp(-lim, lim);
        }
        self.last_time_s = Some(obs.time_s);
        self.last_x_err = x_err;
        let th_err = wrap_angle(z[1] - self.cfg.setpoint_theta_rad);
        let zv = SMatrix::<f64, 7, 1>::from_column_slice(&[
            x_err,
            th_err,
            z[2],
            z[3],
            z[4],
            z[5],
            self.integral_m_s,
        ]);
        let tau = -(self.k * zv);
        let cmd = self.stage.apply([tau[0], tau[1]], dt)?;
        let vals = [
            self.stage.tau[0],
            self.stage.tau[1],
            x_err,
            th_err,
            self.integral_m_s,
            cmd.v_m_s,
            cmd.omega_rad_s,
        ];
        for (s, v) in self.signals.iter_mut().zip(vals) {
            s.1 = v;
        }
        Ok(cmd)
    }

    fn reset(&mut self) {
        self.last_time_s = None;
        self.integral_m_s = 0.0;
        self.last_x_err = 0.0;
        self.stage.tau = [0.0; 2];
    }

    fn signals(&self) -> &[Signal] {
        &self.signals
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Row 0 (τ_l) must equal `row0`; row 1 (τ_r) the same with the θ, θ̇ columns negated.
    fn assert_gain(k: &DMatrix<f64>, row0: [f64; 6], rel: f64) {
        for j in 0..6 {
            let flip = if j == 1 || j == 4 { -1.0 } else { 1.0 };
            for (i, e) in [(0, row0[j]), (1, flip * row0[j])] {
                let tol = rel * e.abs();
                assert!(
                    (k[(i, j)] - e).abs() <= tol,
                    "K[{i}][{j}] = {} vs {e}",
                    k[(i, j)]
                );
            }
        }
    }

    #[test]
    fn printed_coefficients_give_the_notes_gain() {
        // Known answer (docs/thesis-notes.md): chapter 7's printed A, B (a1 > 0, no reaction),
        // Q = 100·I, R = I → rows [−7.07, ∓7.07, −198.2, −13.3, ∓8.0, −41.9].
        let c = rmp_model::ThesisCoefficients::printed(&Parameters::rmp100());
        let mut a = DMatrix::<f64>::zeros(6, 6);
        a[(0, 3)] = 1.0;
        a[(1, 4)] = 1.0;
        a[(2, 5)] = 1.0;
        a[(3, 2)] = c.a1;
        a[(5, 2)] = c.a2;
        let b = DMatrix::from_row_slice(
            6,
            2,
            &[
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, c.b1, c.b1, -c.b2, c.b2, -c.b3, -c.b3,
            ],
        );
        let k = design_gain(&a, &b, &[100.0; 6], &[1.0; 2], LqrDesign::Continuous, 0.01).unwrap();
        // Row 1 (τ_l) carries −θ, −θ̇ signs as printed: [−7.07, −7.07, …, −8.0, …].
        assert_gain(
            &k,
            [-7.0711, -7.0711, -198.19, -13.280, -7.9952, -41.945],
            1e-3,
        );
    }

    #[test]
    fn thesis_model_reproduces_printed_gain() {
        // With the model's consistent a1 < 0 and the thesis' (no reaction) input map, the
        // design lands close to the gain printed in §7.1.1 — closer than with the printed a1:
        // [−7.07, ∓7.07, −179.8, −14.93, ∓8.00, −41.37] vs printed
        // [−7.07, ∓7.07, −175.5, −14.85, ∓7.84, −41.42].
        let cfg = LqrRegulatorConfig {
            input_map: InputMap::ThesisPrinted,
            ..Default::default()
        };
        let k = cfg.gain_for(&Parameters::rmp100()).unwrap();
        let kd = DMatrix::from_fn(2, 6, |i, j| k[(i, j)]);
        assert_gain(
            &kd,
            [-7.0711, -7.0711, -179.82, -14.926, -7.9952, -41.368],
            1e-3,
        );
        for j in [0usize, 2, 3, 5] {
            let rel = (k[(0, j)] - THESIS_GAIN[0][j]).abs() / THESIS_GAIN[0][j].abs();
            assert!(
                rel < 0.025,
                "column {j}: {} vs printed {}",
                k[(0, j)],
                THESIS_GAIN[0][j]
            );
        }
    }

    #[test]
    fn discrete_design_is_close_to_continuous() {
        let p = Parameters::rmp100();
        let kc = LqrRegulatorConfig::default().gain_for(&p).unwrap();
        let kd = LqrRegulatorConfig {
            design: LqrDesign::Discrete,
            ..Default::default()
        }
        .gain_for(&p)
        .unwrap();
        // At 100 Hz the discrete gain differs from the continuous one by a few percent.
        let rel = (kc - kd).norm() / kc.norm();
        assert!(rel < 0.1, "relative difference {rel}");
    }

    #[test]
    fn bad_weights_are_named() {
        let p = Parameters::rmp100();
        let mut cfg = LqrRegulatorConfig::default();
        cfg.r_diag[1] = 0.0;
        let err = cfg.gain_for(&p).unwrap_err();
        assert!(err.to_string().contains("r_diag[1]"), "{err}");
        let mut cfg = LqrIntegralConfig::default();
        cfg.q_diag[6] = f64::NAN;
        let err = cfg.gain_for(&p).unwrap_err();
        assert!(err.to_string().contains("q_diag[6]"), "{err}");
    }
}
