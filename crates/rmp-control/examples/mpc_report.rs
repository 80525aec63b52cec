//! 60 s of `mpc-balance` (horizon 20) balancing rmp-model's nonlinear RMP-100 at 100 Hz, with a
//! shove every 10 s, under a 10 ms cycle budget. Reports the step time distribution and how
//! often the LQR fallback fired.
//!
//! `cargo run --release -p rmp-control --example mpc_report -- --json`

use std::time::Instant;

use nalgebra::Vector2;
use rmp_control::controller::Controller;
use rmp_control::mpc::balance::{MpcBalance, MpcBalanceConfig};
use rmp_control::observation::Observation;
use rmp_model::{Dynamics, Parameters, Pose, State};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let idx = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[idx]
}

fn main() {
    let json = std::env::args().any(|a| a == "--json");
    let dt = 0.01;
    let seconds = 60.0;
    let params = Parameters::rmp100();
    let plant = Dynamics::rmp100();
    let cfg = MpcBalanceConfig::default();
    let mut mpc = match MpcBalance::new(cfg, &params) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("mpc_report: {e}");
            std::process::exit(1);
        }
    };
    let mut z = State::from_column_slice(&[0.0, 0.0174, 0.0349, 0.0, 0.0, 0.0]);
    let steps = (seconds / dt) as usize;
    let mut step_us = Vec::with_capacity(steps);
    let mut solver_us = Vec::with_capacity(steps);
    let mut max_pitch: f64 = 0.0;
    let mut iterations = Vec::with_capacity(steps);
    let mut statuses = std::collections::BTreeMap::new();
    for k in 0..steps {
        let t = k as f64 * dt;
        if k > 0 && k % 1000 == 0 {
            // A shove: 0.6 rad/s of pitch rate and 0.5 m/s backwards.
            z[5] += 0.6;
            z[3] -= 0.5;
        }
        let mut obs = Observation::at_rest(t, Pose::new(0.0, 0.0, z[1]));
        obs.forward_displacement_m = z[0];
        obs.pitch_rad = z[2];
        obs.forward_velocity_m_s = z[3];
        obs.yaw_rate_rad_s = z[4];
        obs.pitch_rate_rad_s = z[5];
        let start = Instant::now();
        mpc.set_time_budget(dt - 0.001);
        let res = mpc.step(&obs);
        step_us.push(start.elapsed().as_secs_f64() * 1e6);
        if res.is_err() {
            eprintln!("mpc_report: controller fault at t = {t}: {res:?}");
            std::process::exit(1);
        }
        solver_us.push(mpc.stats().last_solve_time_s * 1e6);
        iterations.push(f64::from(mpc.stats().last_iterations));
        if let Some(rmp_control::ControllerEvent::MpcFallback { status, .. }) = mpc.take_event() {
            *statuses.entry(status).or_insert(0u64) += 1;
        }
        let tau = mpc.torque_nm();
        z = plant.rk4_step(&z, &Vector2::new(tau[0], tau[1]), dt);
        max_pitch = max_pitch.max(z[2].abs());
    }
    let stats = mpc.stats();
    let mut sorted = step_us.clone();
    sorted.sort_by(f64::total_cmp);
    let mut solver_sorted = solver_us.clone();
    solver_sorted.sort_by(f64::total_cmp);
    iterations.sort_by(f64::total_cmp);
    let iterations_median = percentile(&iterations, 0.5);
    let report = serde_json::json!({
        "controller": "mpc-balance",
        "horizon": cfg.horizon,
        "dt_s": dt,
        "duration_s": seconds,
        "steps": steps,
        "step_us": {
            "median": percentile(&sorted, 0.5),
            "p90": percentile(&sorted, 0.9),
            "p99": percentile(&sorted, 0.99),
            "max": sorted[sorted.len() - 1],
        },
        "solver_us": {
            "median": percentile(&solver_sorted, 0.5),
            "p99": percentile(&solver_sorted, 0.99),
        },
        "iterations_median": iterations_median,
        "fallbacks": stats.fallbacks,
        "fallback_statuses": statuses,
        "fallback_fraction": stats.fallbacks as f64 / steps as f64,
        "max_abs_pitch_rad": max_pitch,
        "final_state": z.as_slice(),
    });
    if json {
        println!("{report}");
    } else {
        println!(
            "mpc-balance N={}: step median {:.0} µs, p99 {:.0} µs, max {:.0} µs; fallbacks {} of {steps}; max |pitch| {:.2}°",
            cfg.horizon,
            percentile(&sorted, 0.5),
            percentile(&sorted, 0.99),
            sorted[sorted.len() - 1],
            stats.fallbacks,
            max_pitch.to_degrees()
        );
    }
}
