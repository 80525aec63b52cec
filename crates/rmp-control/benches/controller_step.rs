//! `controller_step/<name>`: one control step of every controller, on a moving observation.
//!
//! Run: `cargo bench -p rmp-control --bench controller_step -- --warm-up-time 1 --measurement-time 3`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rmp_control::factory::{CONTROLLER_NAMES, build};
use rmp_control::observation::Observation;
use rmp_model::{Parameters, Pose};

fn bench_steps(c: &mut Criterion) {
    let params = Parameters::rmp100();
    let mut group = c.benchmark_group("controller_step");
    for name in CONTROLLER_NAMES {
        let mut ctrl = build(name, None, &params).expect("default config builds");
        let mut k: u64 = 0;
        group.bench_function(*name, |b| {
            b.iter(|| {
                k += 1;
                let t = k as f64 * 0.01;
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
    group.finish();
}

criterion_group!(benches, bench_steps);
criterion_main!(benches);
