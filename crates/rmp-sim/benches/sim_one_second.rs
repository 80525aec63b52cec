//! `sim_one_second`: one simulated second of the default RMP-100 in balance mode — 1000 RK4
//! steps of the plant, 1000 firmware steps, 100 status sets encoded to frames, 100 commands
//! decoded — the way the executor drives it in lockstep. Target ≤ 500 µs (≥ 2000× real time).

use criterion::{Criterion, criterion_group, criterion_main};
use rmp_can::{Command, ConfigCommand, ModeRequest, Platform};
use rmp_sim::{SimConfig, Simulator};
use std::hint::black_box;

fn sim_one_second(c: &mut Criterion) {
    let platform = Platform::rmp100();
    let mut config = SimConfig::default();
    config.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
    let base = Simulator::new(config, 1).expect("default config");
    let cmd = Command::new(0.5, 0.2).encode(&platform).to_raw();
    let balance = Command::new(0.0, 0.0)
        .with_config(ConfigCommand::OperationalMode(ModeRequest::Balance))
        .encode(&platform)
        .to_raw();
    c.bench_function("sim_one_second", |b| {
        b.iter_batched_ref(
            || {
                let mut s = base.clone();
                let _ = s.receive(&balance);
                s
            },
            |sim| {
                let start = sim.now_ns();
                let mut frames = 0usize;
                for k in 1..=100u64 {
                    let _ = sim.receive(black_box(&cmd));
                    let _ = sim.advance_to_ns(start + k * 10_000_000);
                    while let Some(tx) = sim.poll_transmit() {
                        frames += usize::from(tx.frame().is_some());
                    }
                }
                black_box(frames)
            },
            criterion::BatchSize::SmallInput,
        )
    });
}

/// Reference on the same machine and load: 1000 bare RK4 steps of rmp-model's dynamics, the
/// floor under `sim_one_second` (report the ratio, which the machine's load affects less).
fn rk4_reference(c: &mut Criterion) {
    let dynamics = rmp_model::Dynamics::rmp100();
    let tau = rmp_model::Input::new(1.0, 1.2);
    c.bench_function("rk4_1000_steps_reference", |b| {
        b.iter(|| {
            let mut z = rmp_model::State::zeros();
            z[2] = 0.01;
            for _ in 0..1000 {
                z = dynamics.rk4_step(black_box(&z), &tau, 0.001);
            }
            black_box(z)
        })
    });
}

criterion_group!(benches, sim_one_second, rk4_reference);
criterion_main!(benches);
