//! `rmp sweep`'s throughput, cases per second, on 1 and 2 worker threads: the issue asks for
//! ≥ 1.8× on this machine's two cores. 24 cases of 3 s (lqr-regulator, pushes of 10..32 N·s
//! at 1 s, tractor mode), run through the same code as `rmp sweep` (`run_cases`).
//!
//! `cargo bench -p rmp-cli --bench sweep_throughput`; the ratio is the two groups' throughput.
//! The two groups run minutes apart, so on a VM whose cores change speed the ratio wanders
//! (1.69 and 2.2 within minutes): `rmp bench sweep` alternates the two and gives the median
//! ratio beside the machine's own ceiling.

use std::path::Path;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rmp_cli::cmd::sweep::{RunSettings, cases::Plan, run_cases, spec::Spec};

const SPEC: &str = r#"
controllers = ["lqr-regulator"]
mode = "tractor"
duration_s = 3.0
faults = ["impulse@1={j}"]
[grid]
j = { from = 10.0, to = 32.0, step = 1.0 }
"sim.robot.pendulum.mass_kg" = { values = [1.0], relative = true }
"#;

fn bench(c: &mut Criterion) {
    let spec = Spec::parse(SPEC).expect("the bench's spec");
    let plan = Plan::new(spec, Path::new("bench.toml")).expect("the bench's plan");
    let cases: Vec<u64> = (0..plan.len()).collect();
    let mut g = c.benchmark_group("sweep");
    g.throughput(Throughput::Elements(cases.len() as u64));
    g.sample_size(10);
    for threads in [1, 2] {
        let settings = RunSettings {
            threads: Some(threads),
            ..Default::default()
        };
        g.bench_function(format!("threads_{threads}"), |b| {
            b.iter(|| run_cases(&plan, &cases, &settings).expect("the sweep runs"))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
