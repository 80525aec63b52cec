//! Controllers allocate nothing per step (the MPCs: at most the one allocation inside
//! clarabel's solve — its "solve" timer drops and re-creates a sub-timer map on every call):
//! a counting global allocator around `step`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use rmp_control::factory::{CONTROLLER_NAMES, build};
use rmp_control::{CommandLimits, Observation, SafetyFilter};
use rmp_model::{Parameters, Pose};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn obs(k: usize) -> Observation {
    let t = k as f64 * 0.01;
    let mut o = Observation::at_rest(t, Pose::new(-1.0 + 1e-3 * k as f64, 1.0, 0.1));
    o.forward_velocity_m_s = 0.1;
    o.pitch_rad = 0.01 * ((k % 50) as f64 / 25.0 - 1.0);
    o
}

#[test]
fn steps_do_not_allocate() {
    let params = Parameters::rmp100();
    let mut report = Vec::new();
    for name in CONTROLLER_NAMES {
        let toml = name.starts_with("mpc").then_some("max_solve_time_s = 60.0");
        let mut ctl = build(name, toml, &params).expect("builds");
        let mut filter = SafetyFilter::new(CommandLimits::RMP100).expect("limits");
        // Warm-up: lazily created solver internals (clarabel's timers) exist after this.
        for k in 0..5 {
            let c = ctl.step(&obs(k)).expect("step");
            filter.apply(k as f64 * 0.01, c);
        }
        let before = ALLOCS.load(Ordering::Relaxed);
        for k in 5..205 {
            let c = ctl.step(&obs(k)).expect("step");
            filter.apply(k as f64 * 0.01, c);
            let _ = ctl.signals();
            let _ = ctl.take_event();
        }
        let per_step = (ALLOCS.load(Ordering::Relaxed) - before) as f64 / 200.0;
        report.push((*name, per_step));
    }
    // mpc-balance with the solver on every step (shortcut off, as when a limit binds): exactly
    // the one allocation inside clarabel 0.11's `solve` per QP — two with the default limits
    // (fore/aft–pitch and yaw are solved separately) — none in this crate. (In this test, not a
    // separate one: the counter is global and tests run in parallel.)
    let toml = "max_solve_time_s = 60.0\nunconstrained_shortcut = false";
    let mut ctl = build("mpc-balance", Some(toml), &params).expect("builds");
    for k in 0..5 {
        ctl.step(&obs(k)).expect("step");
    }
    let before = ALLOCS.load(Ordering::Relaxed);
    for k in 5..205 {
        ctl.step(&obs(k)).expect("step");
        let _ = ctl.signals();
        let _ = ctl.take_event();
    }
    let solver_per_step = (ALLOCS.load(Ordering::Relaxed) - before) as f64 / 200.0;
    println!("allocations per step: {report:?}; mpc-balance, solver every step: {solver_per_step}");
    assert!(
        solver_per_step <= 2.0,
        "mpc-balance (solver every step) allocates {solver_per_step} times per step"
    );
    for (name, per_step) in report {
        if name == "mpc-balance" {
            // Near balance every step takes the unconstrained shortcut: no solver call.
            assert_eq!(per_step, 0.0, "{name} allocates {per_step} times per step");
        } else if name.starts_with("mpc") {
            // One small allocation per solve happens inside clarabel 0.11's `solve` (not in
            // this crate's code); it is constant, not growing.
            assert!(
                per_step <= 1.0,
                "{name} allocates {per_step} times per step"
            );
        } else {
            assert_eq!(per_step, 0.0, "{name} allocates {per_step} times per step");
        }
    }
}
