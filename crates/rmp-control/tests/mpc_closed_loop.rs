//! The tractor MPC against rmp-model's nonlinear dynamics: it balances, and its hard limits
//! (wheel torque, command, command rate) hold on every step — also from states where the LQR's
//! demand breaks them. The limits are checked on the solver's plan before the projection onto
//! the input box and before (7.2)'s clamping (both of which hold the applied output within the
//! limits whatever the plan says); the LQR gets the same projection and clamping when compared.

use nalgebra::Vector2;
use rmp_control::controller::{Controller, ControllerEvent};
use rmp_control::mpc::balance::{InputBox, MpcBalance, MpcBalanceConfig};
use rmp_control::observation::Observation;
use rmp_control::safety::CommandLimits;
use rmp_control::tractor::lqr::{LqrRegulator, LqrRegulatorConfig};
use rmp_control::tractor::{ConversionMasses, TorqueToVelocity};
use rmp_model::{Dynamics, Parameters, Pose, State};

const DT: f64 = 0.01;

fn observe(t: f64, z: &State) -> Observation {
    let mut obs = Observation::at_rest(t, Pose::new(0.0, 0.0, z[1]));
    obs.forward_displacement_m = z[0];
    obs.pitch_rad = z[2];
    obs.forward_velocity_m_s = z[3];
    obs.yaw_rate_rad_s = z[4];
    obs.pitch_rate_rad_s = z[5];
    obs
}

struct Checked {
    states: Vec<State>,
    fallbacks: u64,
    /// The plan's first move, before projection: worst excess over the box (N·m) and worst
    /// unclamped command and command rate, as fractions of their limits.
    plan_box_excess: f64,
    plan_v: f64,
    plan_rate: f64,
    worst_box_excess: f64,
    worst_v: f64,
    worst_w: f64,
    worst_dv: f64,
    worst_dw: f64,
}

/// Tests must not depend on the machine's load: the solver time limit is lifted (the time
/// limit itself is exercised by the report example and the budget tests).
fn no_time_limit() -> MpcBalanceConfig {
    MpcBalanceConfig {
        max_solve_time_s: 60.0,
        ..Default::default()
    }
}

fn run_mpc(cfg: MpcBalanceConfig, z0: State, seconds: f64) -> Checked {
    let p = Parameters::rmp100();
    let plant = Dynamics::rmp100();
    let mut mpc = MpcBalance::new(cfg, &p).unwrap();
    let bx = mpc.input_box();
    let lim = cfg.limits;
    let mut z = z0;
    let mut out = Checked {
        states: vec![z],
        fallbacks: 0,
        plan_box_excess: 0.0,
        plan_v: 0.0,
        plan_rate: 0.0,
        worst_box_excess: 0.0,
        worst_v: 0.0,
        worst_w: 0.0,
        worst_dv: 0.0,
        worst_dw: 0.0,
    };
    let masses = ConversionMasses::from_parameters(&p);
    let mut prev = None;
    for k in 0..(seconds / DT) as usize {
        let before = prev.map_or(
            rmp_control::VelocityCommand::new(
                z[3].clamp(-lim.max_v_m_s, lim.max_v_m_s),
                z[4].clamp(-lim.max_omega_rad_s, lim.max_omega_rad_s),
            ),
            |(v, w)| rmp_control::VelocityCommand::new(v, w),
        );
        let cmd = mpc.step(&observe(k as f64 * DT, &z)).unwrap();
        if let Some(ControllerEvent::MpcFallback { .. }) = mpc.take_event() {
            out.fallbacks += 1;
        }
        let demand = demand(&bx, &masses, &lim, before, mpc.planned_torque_nm());
        out.plan_box_excess = out.plan_box_excess.max(demand.box_excess_nm);
        out.plan_v = out.plan_v.max(demand.command);
        out.plan_rate = out.plan_rate.max(demand.rate);
        let tau = mpc.torque_nm();
        let excess = [
            tau[0].abs() - bx.torque_nm,
            tau[1].abs() - bx.torque_nm,
            (tau[0] + tau[1]).abs() - bx.sum_nm,
            (tau[1] - tau[0]).abs() - bx.diff_nm,
        ]
        .into_iter()
        .fold(f64::NEG_INFINITY, f64::max);
        out.worst_box_excess = out.worst_box_excess.max(excess);
        out.worst_v = out.worst_v.max(cmd.v_m_s.abs() / lim.max_v_m_s);
        out.worst_w = out.worst_w.max(cmd.omega_rad_s.abs() / lim.max_omega_rad_s);
        if let Some((v0, w0)) = prev {
            let (v0, w0): (f64, f64) = (v0, w0);
            out.worst_dv = out
                .worst_dv
                .max((cmd.v_m_s - v0).abs() / DT / lim.max_accel_m_s2);
            out.worst_dw = out
                .worst_dw
                .max((cmd.omega_rad_s - w0).abs() / DT / lim.max_yaw_accel_rad_s2);
        }
        prev = Some((cmd.v_m_s, cmd.omega_rad_s));
        z = plant.rk4_step(&z, &Vector2::new(tau[0], tau[1]), DT);
        out.states.push(z);
        if z[2].abs() > 1.2 {
            break; // fell over: the plant model ends here
        }
    }
    assert_eq!(out.fallbacks, mpc.stats().fallbacks);
    out
}

/// What a torque asks for before any projection or clamping: its excess over the input box
/// (N·m), and the command and command rate (7.2) would give from `before` without clamping, as
/// fractions of their limits.
struct Demand {
    box_excess_nm: f64,
    command: f64,
    rate: f64,
}

fn demand(
    bx: &InputBox,
    masses: &ConversionMasses,
    lim: &CommandLimits,
    before: rmp_control::VelocityCommand,
    tau: [f64; 2],
) -> Demand {
    let (sum, diff) = (tau[0] + tau[1], tau[1] - tau[0]);
    let box_excess_nm = [
        tau[0].abs() - bx.torque_nm,
        tau[1].abs() - bx.torque_nm,
        sum.abs() - bx.sum_nm,
        diff.abs() - bx.diff_nm,
    ]
    .into_iter()
    .fold(f64::NEG_INFINITY, f64::max);
    let dv = masses.accel_per_torque_sum() * sum;
    let dw = masses.yaw_accel_per_torque_diff() * diff;
    let v = before.v_m_s + DT * dv;
    let w = before.omega_rad_s + DT * dw;
    Demand {
        box_excess_nm,
        command: (v.abs() / lim.max_v_m_s).max(w.abs() / lim.max_omega_rad_s),
        rate: (dv.abs() / lim.max_accel_m_s2).max(dw.abs() / lim.max_yaw_accel_rad_s2),
    }
}

/// Tolerances of the plan against the limits: the interior-point solution sits within its
/// feasibility tolerance of the constraints (measured: 1.1e-6 N·m beyond a box side of tens of
/// N·m, command and rate within 1e-6 of their limits; the LQR's demand from the same starts
/// exceeds the box by 43–68 N·m and the rate limit 2.1–3.7×).
const PLAN_BOX_TOL_NM: f64 = 1e-5;
const PLAN_LIMIT_TOL: f64 = 1e-5;

fn assert_plan_within_limits(c: &Checked) {
    assert!(
        c.plan_box_excess <= PLAN_BOX_TOL_NM,
        "the plan's torque leaves the box by {:.3e} N·m",
        c.plan_box_excess
    );
    assert!(
        c.plan_v <= 1.0 + PLAN_LIMIT_TOL && c.plan_rate <= 1.0 + PLAN_LIMIT_TOL,
        "the plan asks for {:.6}× a command limit, {:.6}× a rate limit",
        c.plan_v,
        c.plan_rate
    );
}

fn assert_hard_limits(c: &Checked) {
    assert!(
        c.worst_box_excess <= 1e-9,
        "torque box exceeded by {}",
        c.worst_box_excess
    );
    assert!(
        c.worst_v <= 1.0 + 1e-12 && c.worst_w <= 1.0 + 1e-12,
        "command {} {}",
        c.worst_v,
        c.worst_w
    );
    assert!(
        c.worst_dv <= 1.0 + 1e-9 && c.worst_dw <= 1.0 + 1e-9,
        "rate {} {}",
        c.worst_dv,
        c.worst_dw
    );
}

#[test]
fn mpc_balances_from_the_thesis_start() {
    let z0 = State::from_column_slice(&[0.0, 0.0174, 0.0349, 0.0, 0.0, 0.0]);
    let c = run_mpc(no_time_limit(), z0, 20.0);
    let end = c.states.last().unwrap();
    println!(
        "mpc 2°: end x {:.2e} θ {:.2e} α {:.2e}; fallbacks {}",
        end[0], end[1], end[2], c.fallbacks
    );
    assert_plan_within_limits(&c);
    assert_hard_limits(&c);
    assert_eq!(c.fallbacks, 0);
    assert!(end[0].abs() < 0.01 && end[1].abs() < 1e-3 && end[2].abs() < 1e-3);
}

/// The LQR under the MPC's own safeguards: its torque projected onto the same input box and
/// converted by (7.2) with the same clamped command limits. Returns the worst demand before the
/// projection (box excess N·m, command and rate as fractions of their limits) and the final
/// pitch (rad) of the clipped closed loop.
fn clipped_lqr(z0: State, seconds: f64) -> (Demand, f64) {
    let p = Parameters::rmp100();
    let plant = Dynamics::rmp100();
    let lqr = LqrRegulator::new(LqrRegulatorConfig::default(), &p).unwrap();
    let bx = MpcBalance::new(no_time_limit(), &p).unwrap().input_box();
    let masses = ConversionMasses::from_parameters(&p);
    let lim = CommandLimits::RMP100;
    let mut conv = TorqueToVelocity::new(masses, lim, DT);
    conv.set(rmp_control::VelocityCommand::new(z0[3], z0[4]));
    let mut z = z0;
    let mut worst = Demand {
        box_excess_nm: f64::NEG_INFINITY,
        command: 0.0,
        rate: 0.0,
    };
    for k in 0..(seconds / DT) as usize {
        let raw = lqr.torque_law(&observe(k as f64 * DT, &z));
        let d = demand(&bx, &masses, &lim, conv.command(), raw);
        worst.box_excess_nm = worst.box_excess_nm.max(d.box_excess_nm);
        worst.command = worst.command.max(d.command);
        worst.rate = worst.rate.max(d.rate);
        let tau = bx.project(raw);
        conv.step(tau, DT);
        z = plant.rk4_step(&z, &Vector2::new(tau[0], tau[1]), DT);
        if z[2].abs() > 1.2 {
            break;
        }
    }
    (worst, z[2])
}

#[test]
fn mpc_keeps_hard_limits_where_lqr_breaks_them() {
    for z0 in [
        // Leaning forward 12° and pitching forward while already driving at 2 m/s.
        [0.0, 0.0, 12f64.to_radians(), 2.0, 0.0, 0.8],
        // A hard shove backwards.
        [0.0, 0.0, -8f64.to_radians(), -1.5, 0.5, -1.5],
        // Far from the setpoint, facing away from the set heading and turning.
        [3.0, 2.5, 5f64.to_radians(), 0.0, 1.5, 0.0],
    ] {
        let z0 = State::from_column_slice(&z0);
        let (lqr, lqr_end_pitch) = clipped_lqr(z0, 3.0);
        println!(
            "from {:?}: the LQR (projected and clamped like the MPC) asks for {:.2}× a command limit, {:.2}× a rate limit, {:.1} N·m beyond the box; final α {lqr_end_pitch:.2e}",
            z0.as_slice(),
            lqr.command,
            lqr.rate,
            lqr.box_excess_nm
        );
        assert!(
            lqr.command > 1.0 + 1e-3 || lqr.rate > 1.0 + 1e-3 || lqr.box_excess_nm > 1e-3,
            "this start should make the LQR's demand break a limit"
        );
        for shortcut in [true, false] {
            let cfg = MpcBalanceConfig {
                unconstrained_shortcut: shortcut,
                ..no_time_limit()
            };
            let c = run_mpc(cfg, z0, 10.0);
            println!(
                "  mpc (shortcut {shortcut}): plan before projection: worst command/max {:.8}, rate/max {:.8}, box excess {:.1e} N·m; fallbacks {}, final α {:.2e}",
                c.plan_v,
                c.plan_rate,
                c.plan_box_excess,
                c.fallbacks,
                c.states.last().unwrap()[2]
            );
            assert_plan_within_limits(&c);
            assert_hard_limits(&c);
            assert_eq!(c.fallbacks, 0);
            assert!(c.states.last().unwrap()[2].abs() < 1e-2, "balanced");
        }
    }
}

#[test]
fn fallback_is_reported_and_still_within_limits() {
    // One interior-point iteration never reaches `Solved`: every step falls back to the LQR.
    let cfg = MpcBalanceConfig {
        max_iterations: 1,
        unconstrained_shortcut: false,
        ..no_time_limit()
    };
    let z0 = State::from_column_slice(&[0.0, 0.0, 12f64.to_radians(), 2.0, 0.0, 0.8]);
    let c = run_mpc(cfg, z0, 2.0);
    assert!(c.fallbacks as usize >= c.states.len() - 2);
    assert_hard_limits(&c);
}

#[test]
fn mpc_is_deterministic() {
    let z0 = State::from_column_slice(&[0.1, 0.2, 0.05, 0.0, 0.0, 0.0]);
    let a = run_mpc(no_time_limit(), z0, 3.0);
    let b = run_mpc(no_time_limit(), z0, 3.0);
    for (sa, sb) in a.states.iter().zip(&b.states) {
        for i in 0..6 {
            assert_eq!(sa[i].to_bits(), sb[i].to_bits());
        }
    }
}

/// The unconstrained shortcut is the QP's exact optimum where it is taken: closed loops with and
/// without it stay together (to the solver's tolerance), through saturated and free phases.
#[test]
fn shortcut_and_solver_give_the_same_closed_loop() {
    let z0 = State::from_column_slice(&[0.0, 0.0, 12f64.to_radians(), 2.0, 0.0, 0.8]);
    let with = run_mpc(no_time_limit(), z0, 5.0);
    let without = run_mpc(
        MpcBalanceConfig {
            unconstrained_shortcut: false,
            ..no_time_limit()
        },
        z0,
        5.0,
    );
    assert_eq!(with.states.len(), without.states.len());
    let worst = with
        .states
        .iter()
        .zip(&without.states)
        .map(|(a, b)| (a - b).amax())
        .fold(0.0, f64::max);
    println!("largest state difference with/without the shortcut over 5 s: {worst:.2e}");
    assert!(worst < 1e-4, "{worst}");
}

/// The shortcut is taken once the robot is back near balance, and skipped while a limit binds.
#[test]
fn shortcut_is_taken_near_balance_only() {
    let p = Parameters::rmp100();
    let plant = Dynamics::rmp100();
    let mut mpc = MpcBalance::new(no_time_limit(), &p).unwrap();
    let mut z = State::from_column_slice(&[0.0, 0.0, 12f64.to_radians(), 2.0, 0.0, 0.8]);
    let mut first_steps = 0;
    for k in 0..500 {
        mpc.step(&observe(k as f64 * DT, &z)).unwrap();
        if k == 9 {
            first_steps = mpc.unconstrained_steps();
        }
        let tau = mpc.torque_nm();
        z = plant.rk4_step(&z, &Vector2::new(tau[0], tau[1]), DT);
    }
    // Leaning 12° forward at 2 m/s saturates the acceleration limit at first.
    assert_eq!(first_steps, 0);
    assert!(
        mpc.unconstrained_steps() > 300,
        "{}",
        mpc.unconstrained_steps()
    );
    assert_eq!(mpc.stats().solves, 500);
}
