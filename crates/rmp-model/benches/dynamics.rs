//! Benchmarks of the nonlinear model: one 1 ms RK4 step of the full model (target ≤ 300 ns
//! median).
//!
//! `dynamics_rk4_step` is wall-clock time (criterion's default). On a shared machine that number
//! includes time the thread spent preempted, so the same step is also measured in thread CPU time
//! (`cpu/…`, `CLOCK_THREAD_CPUTIME_ID`), which is what the target is about.

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rmp_model::{Dynamics, Input, Parameters, State};
use std::hint::black_box;

/// Thread CPU time in nanoseconds.
struct ThreadCpuTime;

fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant Linux supports.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "CLOCK_THREAD_CPUTIME_ID unavailable");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

struct NsFormatter;

impl ValueFormatter for NsFormatter {
    fn scale_values(&self, _typical: f64, _values: &mut [f64]) -> &'static str {
        "ns (cpu)"
    }
    fn scale_throughputs(
        &self,
        _typical: f64,
        _t: &Throughput,
        _values: &mut [f64],
    ) -> &'static str {
        "ns (cpu)"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

impl Measurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        thread_cpu_ns()
    }
    fn end(&self, i: u64) -> u64 {
        thread_cpu_ns().saturating_sub(i)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &NsFormatter
    }
}

fn friction_model() -> Dynamics {
    let mut p = Parameters::rmp100();
    p.friction.viscous_nm_s_rad = 0.2;
    p.friction.coulomb_nm = 0.5;
    Dynamics::new(p).expect("valid parameters")
}

fn bench_steps<M: Measurement + 'static>(c: &mut Criterion<M>, prefix: &str) {
    let state = State::new(0.1, 0.2, 0.3, 0.5, 0.4, -0.2);
    let tau = Input::new(5.0, -3.0);
    let model = Dynamics::rmp100();
    c.bench_function(&format!("{prefix}dynamics_rk4_step"), |b| {
        b.iter(|| model.rk4_step(black_box(&state), black_box(&tau), black_box(1e-3)))
    });
    let model = friction_model();
    c.bench_function(&format!("{prefix}dynamics_rk4_step_friction"), |b| {
        b.iter(|| model.rk4_step(black_box(&state), black_box(&tau), black_box(1e-3)))
    });
    let model = Dynamics::rmp100();
    c.bench_function(&format!("{prefix}dynamics_derivative"), |b| {
        b.iter(|| model.derivative(black_box(&state), black_box(&tau)))
    });
}

fn wall(c: &mut Criterion) {
    bench_steps(c, "");
}

fn cpu(c: &mut Criterion<ThreadCpuTime>) {
    bench_steps(c, "cpu/");
}

criterion_group!(wall_clock, wall);
criterion_group! {
    name = cpu_time;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = cpu
}
criterion_main!(wall_clock, cpu_time);
