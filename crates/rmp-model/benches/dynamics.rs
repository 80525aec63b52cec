//! Benchmarks of the nonlinear model: one 1 ms RK4 step (target ≤ 300 ns median).

use criterion::{Criterion, criterion_group, criterion_main};
use rmp_model::{Dynamics, Input, State};
use std::hint::black_box;

fn dynamics_rk4_step(c: &mut Criterion) {
    let model = Dynamics::rmp100();
    let state = State::new(0.1, 0.2, 0.3, 0.5, 0.4, -0.2);
    let tau = Input::new(5.0, -3.0);
    c.bench_function("dynamics_rk4_step", |b| {
        b.iter(|| model.rk4_step(black_box(&state), black_box(&tau), black_box(1e-3)))
    });
}

fn dynamics_rk4_step_friction(c: &mut Criterion) {
    let mut p = rmp_model::Parameters::rmp100();
    p.friction.viscous_nm_s_rad = 0.2;
    p.friction.coulomb_nm = 0.5;
    let model = Dynamics::new(p).expect("valid parameters");
    let state = State::new(0.1, 0.2, 0.3, 0.5, 0.4, -0.2);
    let tau = Input::new(5.0, -3.0);
    c.bench_function("dynamics_rk4_step_friction", |b| {
        b.iter(|| model.rk4_step(black_box(&state), black_box(&tau), black_box(1e-3)))
    });
}

criterion_group!(benches, dynamics_rk4_step, dynamics_rk4_step_friction);
criterion_main!(benches);
