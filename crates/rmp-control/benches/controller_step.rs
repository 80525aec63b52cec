//! `controller_step/<name>`: one control step of every controller, on a moving observation.
//!
//! Run: `cargo bench -p rmp-control --bench controller_step -- --warm-up-time 1 --measurement-time 3`.
//! `controller_step/mpc-balance-solver` is `mpc-balance` with `unconstrained_shortcut = false`
//! (an interior-point solve on every step). `controller_step/mpc-tracker` is measured far off
//! its path (the limits bind: a solver step); `mpc-tracker-on-path` on it (the unconstrained
//! shortcut).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rmp_control::factory::{CONTROLLER_NAMES, build};
use rmp_control::observation::Observation;
use rmp_model::{Parameters, Pose};

/// 10 s of tractor-mode observations of the nonlinear model balanced by the LQR from the thesis'
/// start (α = 2°, θ = 1°) with a shove at 5 s: realistic inputs for the tractor controllers.
fn tractor_observations(params: &Parameters) -> Vec<Observation> {
    use rmp_control::controller::Controller;
    let plant = rmp_model::Dynamics::rmp100();
    let mut lqr = rmp_control::tractor::lqr::LqrRegulator::new(Default::default(), params)
        .expect("default LQR");
    let mut z = rmp_model::State::from_column_slice(&[0.0, 0.0174, 0.0349, 0.0, 0.0, 0.0]);
    let mut out = Vec::with_capacity(1000);
    for k in 0..1000 {
        if k == 500 {
            z[5] += 0.5;
        }
        let mut obs = Observation::at_rest(k as f64 * 0.01, Pose::new(0.0, 0.0, z[1]));
        obs.forward_displacement_m = z[0];
        obs.pitch_rad = z[2];
        obs.forward_velocity_m_s = z[3];
        obs.yaw_rate_rad_s = z[4];
        obs.pitch_rate_rad_s = z[5];
        let _ = lqr.step(&obs);
        let tau = lqr.torque_nm();
        z = plant.rk4_step(&z, &nalgebra::Vector2::new(tau[0], tau[1]), 0.01);
        out.push(obs);
    }
    out
}

fn bench_steps(c: &mut Criterion) {
    let params = Parameters::rmp100();
    let tractor = tractor_observations(&params);
    let mut group = c.benchmark_group("controller_step");
    for name in CONTROLLER_NAMES {
        let mut ctrl = build(name, None, &params).expect("default config builds");
        let mut k: u64 = 0;
        group.bench_function(*name, |b| {
            b.iter(|| {
                k += 1;
                let t = k as f64 * 0.01;
                if name.starts_with("lqr") || *name == "mpc-balance" {
                    if (k as usize).is_multiple_of(tractor.len()) {
                        // The recording restarts: so does the controller (its command
                        // integrators would otherwise drift, since the replayed plant does not
                        // respond to them).
                        ctrl.reset();
                    }
                    let mut obs = tractor[(k as usize) % tractor.len()];
                    obs.time_s = t;
                    return black_box(ctrl.step(black_box(&obs)).ok());
                }
                // A slowly moving, slightly tilted robot: every branch of the laws stays live.
                let mut obs =
                    Observation::at_rest(t, Pose::new(-1.0 + 1e-4 * (k % 10_000) as f64, 1.0, 0.1));
                obs.forward_velocity_m_s = 0.1;
                obs.pitch_rad = 0.01 * ((k % 200) as f64 / 100.0 - 1.0);
                obs.forward_displacement_m = 0.01 * ((k % 100) as f64 / 50.0 - 1.0);
                black_box(ctrl.step(black_box(&obs)).ok())
            })
        });
    }
    // mpc-balance with clarabel on every step (the default takes the unconstrained optimum
    // whenever it satisfies every constraint, as on most of these observations): the cost of a
    // step where a limit binds.
    let mut mpc = build(
        "mpc-balance",
        Some("unconstrained_shortcut = false"),
        &params,
    )
    .expect("mpc-balance without the shortcut builds");
    let mut k: u64 = 0;
    group.bench_function("mpc-balance-solver", |b| {
        b.iter(|| {
            k += 1;
            if (k as usize).is_multiple_of(tractor.len()) {
                mpc.reset();
            }
            let mut obs = tractor[(k as usize) % tractor.len()];
            obs.time_s = k as f64 * 0.01;
            black_box(mpc.step(black_box(&obs)).ok())
        })
    });
    // mpc-tracker on its path (the observation follows the reference, a millimetre off): the
    // limits do not bind, so the step is the Riccati recursion without a solver call. The
    // `mpc-tracker` case above, far off the path, is a solver step.
    let mut tracker = build("mpc-tracker", None, &params).expect("mpc-tracker builds");
    let reference = rmp_control::trajectory::Trajectory::new(
        &rmp_control::trajectory::TrajectoryConfig::default(),
    )
    .expect("default trajectory");
    let mut k: u64 = 0;
    group.bench_function("mpc-tracker-on-path", |b| {
        b.iter(|| {
            k += 1;
            if (k as usize).is_multiple_of(5000) {
                tracker.reset();
            }
            let t = (k % 5000) as f64 * 0.01;
            let r = reference.sample(t);
            let mut obs = Observation::at_rest(t, Pose::new(r.x_m + 1e-3, r.y_m, r.theta_rad));
            obs.forward_velocity_m_s = r.v_m_s;
            obs.yaw_rate_rad_s = r.omega_rad_s;
            black_box(tracker.step(black_box(&obs)).ok())
        })
    });
    group.finish();
}

criterion_group!(benches, bench_steps);
criterion_main!(benches);
