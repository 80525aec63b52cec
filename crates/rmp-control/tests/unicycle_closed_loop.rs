//! Closed loops of the self-balance mode controllers against an ideal unicycle (4.2) at 100 Hz,
//! through the safety filter. Bounds come from the thesis' figures (§6.1–6.2) and from
//! docs/thesis-notes.md's ideal simulations.

use core::f64::consts::PI;

use rmp_control::controller::{Controller, ControllerEvent};
use rmp_control::mpc::tracker::{MpcTracker, MpcTrackerConfig};
use rmp_control::observation::Observation;
use rmp_control::safety::{CommandLimits, SafetyFilter};
use rmp_control::unicycle::oriolo::{
    HeadingAlignmentConfig, OrioloRegulator, OrioloRegulatorConfig, OrioloTracker,
    OrioloTrackerConfig, RegulatorPhase,
};
use rmp_control::unicycle::tanner::{TannerRegulator, TannerRegulatorConfig};
use rmp_model::Pose;

const DT: f64 = 0.01;

struct Run {
    poses: Vec<(f64, Pose)>,
    signals: Vec<Vec<(&'static str, f64)>>,
    /// The controller's own (v_c, ω_c) each step, before the safety filter.
    raw: Vec<(f64, f64)>,
    /// Steps at which the controller reported a singularity-guard event.
    guard_events: Vec<usize>,
}

/// Ideal unicycle: the filtered command is held for one period and integrated exactly.
fn simulate(ctrl: &mut dyn Controller, start: Pose, seconds: f64) -> Run {
    let mut filter = SafetyFilter::new(CommandLimits::RMP100).unwrap();
    let mut pose = start;
    let (mut v, mut w) = (0.0, 0.0);
    let steps = (seconds / DT).round() as usize;
    let mut out = Run {
        poses: Vec::with_capacity(steps + 1),
        signals: Vec::with_capacity(steps + 1),
        raw: Vec::with_capacity(steps + 1),
        guard_events: Vec::new(),
    };
    for k in 0..=steps {
        let t = k as f64 * DT;
        let mut obs = Observation::at_rest(t, pose);
        obs.forward_velocity_m_s = v;
        obs.yaw_rate_rad_s = w;
        let cmd = ctrl.step(&obs).expect("controller fault");
        out.raw.push((cmd.v_m_s, cmd.omega_rad_s));
        if let Some(ControllerEvent::SingularityGuard { .. }) = ctrl.take_event() {
            out.guard_events.push(k);
        }
        let f = filter.apply(t, cmd);
        assert!(f.fault.is_none());
        out.poses.push((t, pose));
        out.signals.push(ctrl.signals().to_vec());
        v = f.command.v_m_s;
        w = f.command.omega_rad_s;
        pose = pose.advanced_along_arc(v * DT, w * DT);
    }
    out
}

fn at(run: &Run, t: f64) -> Pose {
    run.poses[(t / DT).round() as usize].1
}

fn signal(run: &Run, k: usize, name: &str) -> f64 {
    run.signals[k]
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, v)| *v)
        .unwrap()
}

fn wrapped(a: f64) -> f64 {
    rmp_model::wrap_angle_rad(a)
}

#[test]
fn oriolo_regulator_thesis_start_position_converges() {
    // Thesis' law alone (no alignment): position within 5 mm at 20 s (§6.1.1, figure 6.2).
    let mut ctrl = OrioloRegulator::new(OrioloRegulatorConfig {
        heading_alignment: HeadingAlignmentConfig {
            enabled: false,
            ..Default::default()
        },
        ..Default::default()
    })
    .unwrap();
    let run = simulate(&mut ctrl, Pose::new(-1.0, 1.0, 0.0), 40.0);
    let p20 = at(&run, 20.0);
    let d20 = p20.x_m.hypot(p20.y_m);
    println!(
        "oriolo (thesis law) |p|(20 s) = {d20:.2e} m, theta(20 s) = {:.3} rad",
        p20.theta_rad
    );
    assert!(d20 < 5e-3, "|p|(20 s) = {d20}");
    // The heading lags far behind (docs/thesis-notes.md: ≈ −0.49 rad at 20 s), the reason for the
    // alignment phase.
    assert!(wrapped(p20.theta_rad).abs() > 0.1);
}

#[test]
fn oriolo_regulator_with_alignment_reaches_the_posture() {
    for start in [
        Pose::new(-1.0, 1.0, 0.0),
        Pose::new(2.0, -1.5, 1.0),
        Pose::new(0.5, 2.0, -2.5),
        Pose::new(-3.0, -0.2, PI / 2.0),
    ] {
        let mut ctrl = OrioloRegulator::new(OrioloRegulatorConfig::default()).unwrap();
        let run = simulate(&mut ctrl, start, 60.0);
        let end = run.poses.last().unwrap().1;
        let d = end.x_m.hypot(end.y_m);
        let th = wrapped(end.theta_rad);
        println!(
            "oriolo+align from {start:?}: |p| = {d:.2e} m, theta = {th:.2e} rad, phase {:?}",
            ctrl.phase()
        );
        assert!(d < 0.01, "from {start:?}: |p| = {d}");
        assert!(th.abs() < 0.01, "from {start:?}: theta = {th}");
        assert_eq!(ctrl.phase(), RegulatorPhase::Hold);
    }
}

#[test]
fn oriolo_regulator_a2_sign_rule() {
    // x(0) ≥ 0 → reverse; x(0) < 0 → forward.
    for (x0, sign) in [(-1.0, 1.0), (1.0, -1.0), (0.0, -1.0)] {
        let mut ctrl = OrioloRegulator::new(OrioloRegulatorConfig::default()).unwrap();
        let cmd = ctrl
            .step(&Observation::at_rest(0.0, Pose::new(x0, 1.0, 0.0)))
            .unwrap();
        assert_eq!(cmd.v_m_s, sign * 0.062);
    }
}

#[test]
fn oriolo_regulator_singularity_guard_bounds_yaw_rate() {
    // A start facing away from the goal (A2 drives forward, away from it, first): ε is driven
    // down to zero with a large turning demand, so the guard engages (signal and event) where
    // the unguarded law u/ε would exceed the platform limit; while it is active the
    // controller's own yaw rate is at most what (3.8) gives with |ε| held at ε_min, and always
    // finite and within the platform limit.
    let cfg = OrioloRegulatorConfig::default();
    let eps_min = cfg.epsilon_min_m_s;
    let max_omega = CommandLimits::RMP100.max_omega_rad_s;
    let mut ctrl = OrioloRegulator::new(cfg).unwrap();
    let run = simulate(&mut ctrl, Pose::new(-1.0, 0.5, PI), 60.0);
    let mut guarded = 0;
    let mut unguarded_would_exceed = 0;
    let mut worst_ratio: f64 = 0.0;
    for (k, &(_, w)) in run.raw.iter().enumerate() {
        assert!(
            w.is_finite() && w.abs() <= max_omega + 1e-12,
            "step {k}: ω_c = {w}"
        );
        let eps = signal(&run, k, "epsilon_m_s");
        if signal(&run, k, "guard") > 0.0 {
            guarded += 1;
            assert!(eps.abs() < eps_min, "step {k}: guard active at |ε| = {eps}");
            let th = signal(&run, k, "theta_err_rad");
            let (s, c) = th.sin_cos();
            let num = signal(&run, k, "u2_m_s2") * c - signal(&run, k, "u1_m_s2") * s;
            let bound = (num.abs() / eps_min).min(max_omega);
            if num.abs() / eps.abs() > max_omega {
                unguarded_would_exceed += 1;
            }
            worst_ratio = worst_ratio.max(w.abs() / bound.max(1e-300));
            assert!(
                w.abs() <= bound * (1.0 + 1e-12),
                "step {k}: guarded ω_c = {w} beyond |u₂cosθ − u₁sinθ|/ε_min = {bound}"
            );
        }
    }
    let end = run.poses.last().unwrap().1;
    println!(
        "guard active in {guarded} steps ({unguarded_would_exceed} where u/ε would pass the limit), {} guard events (first at step {:?}); worst |ω_c| / guard bound {worst_ratio:.3}",
        run.guard_events.len(),
        run.guard_events.first()
    );
    assert!(guarded > 0, "the guard never engaged");
    assert!(
        unguarded_would_exceed > 0,
        "the unguarded law never exceeded the limit while the guard was active: the start does not test the guard"
    );
    assert!(!run.guard_events.is_empty(), "no SingularityGuard event");
    assert!(end.x_m.hypot(end.y_m) < 0.01);
}

#[test]
fn tanner_regulator_reaches_the_origin_slowly() {
    let mut ctrl = TannerRegulator::new(TannerRegulatorConfig {
        heading_alignment: HeadingAlignmentConfig {
            enabled: false,
            ..Default::default()
        },
        ..Default::default()
    })
    .unwrap();
    let run = simulate(&mut ctrl, Pose::new(-1.0, 1.0, 0.0), 150.0);
    let d = |t: f64| {
        let p = at(&run, t);
        p.x_m.hypot(p.y_m)
    };
    println!(
        "tanner |p|: 20 s {:.3}, 40 s {:.3}, 100 s {:.3}, 150 s {:.3}; theta(150) = {:.3}",
        d(20.0),
        d(40.0),
        d(100.0),
        d(150.0),
        wrapped(at(&run, 150.0).theta_rad)
    );
    // docs/thesis-notes.md (ideal unicycle, kinematic law): 0.30 m at 20 s, 0.10 m at 150 s.
    assert!(d(20.0) < 0.40);
    assert!(d(150.0) < 0.12);
    assert!(d(150.0) < d(40.0) && d(40.0) < d(20.0) && d(20.0) < 2f64.sqrt());
    assert!(wrapped(at(&run, 150.0).theta_rad).abs() < 0.1);
}

#[test]
fn tanner_regulator_with_alignment_reaches_the_posture() {
    for start in [
        Pose::new(-1.0, 1.0, 0.0),
        Pose::new(1.5, 0.5, 2.0),
        Pose::new(-0.5, -2.0, -1.0),
    ] {
        let mut ctrl = TannerRegulator::new(TannerRegulatorConfig::default()).unwrap();
        let run = simulate(&mut ctrl, start, 100.0);
        let end = run.poses.last().unwrap().1;
        let d = end.x_m.hypot(end.y_m);
        println!(
            "tanner+align from {start:?}: |p| = {d:.2e} m, θ = {:.2e} rad",
            wrapped(end.theta_rad)
        );
        assert!(
            d < 0.02 && wrapped(end.theta_rad).abs() < 0.01,
            "from {start:?}"
        );
        assert_eq!(ctrl.phase(), RegulatorPhase::Hold);
    }
}

#[test]
fn tanner_lyapunov_function_decreases() {
    // V = λ·½r² + ½ṽ² + ½ω̃². The backstepping makes W = ½ṽ² + ½ω̃² decay (V̇ = λV̇_k − K_v ṽ² −
    // K_ω ω̃²). Checked wherever the continuous-time argument applies to the 100 Hz loop: between
    // switches of the discontinuous law and away from the goal, where the field direction turns
    // faster than a 10 ms step resolves (θ̇_f ∝ v/r).
    for coupling in [0.0, 0.02] {
        for start in [
            Pose::new(-1.0, 1.0, 0.0),
            Pose::new(1.5, 0.5, 2.0),
            Pose::new(-0.5, -2.0, -1.0),
        ] {
            let cfg = TannerRegulatorConfig {
                coupling,
                heading_alignment: HeadingAlignmentConfig {
                    enabled: false,
                    ..Default::default()
                },
                ..Default::default()
            };
            let mut ctrl = TannerRegulator::new(cfg).unwrap();
            let run = simulate(&mut ctrl, start, 100.0);
            let mut increases = 0usize;
            let mut checked = 0usize;
            let w_of = |k: usize| {
                let r = signal(&run, k, "distance_m");
                signal(&run, k, "lyapunov") - 0.5 * coupling * r * r
            };
            for k in 3..run.signals.len() {
                if signal(&run, k - 1, "switches") != signal(&run, k, "switches")
                    || signal(&run, k, "distance_m") < 0.1
                {
                    continue;
                }
                checked += 1;
                // Dissipation: ΔV ≤ λ·⟨p, h⟩·v_d·dt (the kinematic law's own change of λV_k),
                // up to the O(dt²) of a 10 ms forward-Euler step.
                let dv = signal(&run, k, "lyapunov") - signal(&run, k - 1, "lyapunov");
                let law = coupling
                    * signal(&run, k - 1, "p_dot_h_m")
                    * signal(&run, k - 1, "v_d_m_s")
                    * DT;
                let slack = 1e-12 + 1e-3 * law.abs() + 1e-3 * DT * w_of(k - 1);
                let violated = if coupling == 0.0 {
                    w_of(k) > w_of(k - 1) + 1e-12
                } else {
                    dv > law + slack
                };
                if violated {
                    increases += 1;
                }
            }
            let v_start = signal(&run, 1, "lyapunov");
            let v_end = signal(&run, run.signals.len() - 1, "lyapunov");
            println!(
                "tanner λ={coupling} from {start:?}: W increased in {increases} of {checked} steps; V {v_start:.3e} → {v_end:.3e}; switches {}",
                ctrl.switches()
            );
            assert!(checked > 500);
            if coupling == 0.0 {
                assert!(
                    increases == 0,
                    "W increased in {increases} of {checked} steps"
                );
            } else {
                // A few steps right after a switch or at the yaw-rate limit break the
                // continuous-time equality.
                assert!(
                    increases * 100 <= checked,
                    "dissipation violated in {increases} of {checked} steps"
                );
            }
            assert!(v_end < 0.2 * v_start, "V: {v_start} → {v_end}");
        }
    }
}

#[test]
fn oriolo_tracker_locks_onto_the_circle() {
    let mut ctrl = OrioloTracker::new(OrioloTrackerConfig::default()).unwrap();
    let run = simulate(&mut ctrl, Pose::new(0.0, 0.0, 0.0), 60.0);
    let rms = |from: f64, to: f64| {
        let (a, b) = ((from / DT) as usize, (to / DT) as usize);
        let mut s = 0.0;
        for k in a..b {
            let ex = signal(&run, k, "x_err_m");
            let ey = signal(&run, k, "y_err_m");
            s += ex * ex + ey * ey;
        }
        (s / (b - a) as f64).sqrt()
    };
    let (p1, p2, p3) = (rms(0.0, 15.0), rms(15.0, 30.0), rms(30.0, 60.0));
    println!("oriolo tracker RMS error: period 1 {p1:.3} m, period 2 {p2:.4} m, after {p3:.5} m");
    // docs/thesis-notes.md: 0.20 m, 4 mm, < 1 mm. Thesis figure 6.15: error up to 0.4 m, ~0 after 15 s.
    assert!(p1 < 0.3);
    assert!(p2 < 0.01);
    assert!(p3 < 1e-3);
}

#[test]
fn oriolo_tracker_from_other_starts() {
    for start in [Pose::new(-0.5, 0.5, PI / 2.0), Pose::new(0.3, -0.4, -1.0)] {
        let mut ctrl = OrioloTracker::new(OrioloTrackerConfig::default()).unwrap();
        let run = simulate(&mut ctrl, start, 60.0);
        let k = run.signals.len() - 1;
        let e = signal(&run, k, "x_err_m").hypot(signal(&run, k, "y_err_m"));
        println!("oriolo tracker from {start:?}: final error {e:.2e} m");
        assert!(e < 5e-3, "from {start:?}: {e}");
    }
}

#[test]
fn controllers_are_deterministic() {
    let mk = || -> Vec<Box<dyn Controller>> {
        vec![
            Box::new(OrioloRegulator::new(OrioloRegulatorConfig::default()).unwrap()),
            Box::new(TannerRegulator::new(TannerRegulatorConfig::default()).unwrap()),
            Box::new(OrioloTracker::new(OrioloTrackerConfig::default()).unwrap()),
        ]
    };
    for (mut a, mut b) in mk().into_iter().zip(mk()) {
        let ra = simulate(a.as_mut(), Pose::new(-1.0, 1.0, 0.3), 10.0);
        let rb = simulate(b.as_mut(), Pose::new(-1.0, 1.0, 0.3), 10.0);
        for (pa, pb) in ra.poses.iter().zip(&rb.poses) {
            assert_eq!(pa.1.x_m.to_bits(), pb.1.x_m.to_bits());
            assert_eq!(pa.1.theta_rad.to_bits(), pb.1.theta_rad.to_bits());
        }
        // reset() starts a new identical run.
        a.reset();
        let rc = simulate(a.as_mut(), Pose::new(-1.0, 1.0, 0.3), 10.0);
        assert_eq!(ra.poses.last().unwrap().1, rc.poses.last().unwrap().1);
    }
}

fn no_time_limit() -> MpcTrackerConfig {
    MpcTrackerConfig {
        max_solve_time_s: 60.0,
        ..Default::default()
    }
}

#[test]
fn mpc_tracker_locks_onto_the_circle_within_limits() {
    for start in [
        Pose::new(0.0, 0.0, 0.0),
        Pose::new(-0.5, 0.5, PI / 2.0),
        Pose::new(0.5, -0.3, -2.0),
    ] {
        let mut ctrl = MpcTracker::new(no_time_limit()).unwrap();
        let run = simulate(&mut ctrl, start, 30.0);
        let err = |k: usize| signal(&run, k, "e_x_m").hypot(signal(&run, k, "e_y_m"));
        let worst_after_15 = (1500..run.signals.len()).map(err).fold(0.0, f64::max);
        println!(
            "mpc tracker from {start:?}: worst position error after one period {worst_after_15:.2e} m, fallbacks {}",
            ctrl.stats().fallbacks
        );
        assert!(worst_after_15 < 0.01, "from {start:?}: {worst_after_15}");
        assert_eq!(ctrl.stats().fallbacks, 0);
    }
}

#[test]
fn mpc_tracker_respects_command_and_rate_limits() {
    // A fast figure-eight near the limits, started far off: the MPC's own output (before the
    // safety filter) must stay within the hard limits.
    let cfg = MpcTrackerConfig {
        trajectory: rmp_control::trajectory::TrajectoryConfig::FigureEight {
            amplitude_m: 2.0,
            period_s: 12.0,
            duration_s: 30.0,
        },
        // The plant here is the kinematic unicycle (it moves at the command at once): no
        // velocity lag, and the platform's own limits rather than the balancing defaults.
        velocity_lag_s: 0.0,
        limits: CommandLimits::RMP100,
        ..no_time_limit()
    };
    let mut ctrl = MpcTracker::new(cfg).unwrap();
    let lim = CommandLimits::RMP100;
    let mut pose = Pose::new(1.0, -1.0, 2.0);
    let mut prev = rmp_control::VelocityCommand::ZERO;
    for k in 0..3000 {
        let t = k as f64 * DT;
        let mut obs = Observation::at_rest(t, pose);
        obs.forward_velocity_m_s = prev.v_m_s;
        obs.yaw_rate_rad_s = prev.omega_rad_s;
        let cmd = ctrl.step(&obs).unwrap();
        assert!(
            cmd.v_m_s.abs() <= lim.max_v_m_s + 1e-9
                && cmd.omega_rad_s.abs() <= lim.max_omega_rad_s + 1e-9
        );
        assert!((cmd.v_m_s - prev.v_m_s).abs() <= lim.max_accel_m_s2 * DT + 1e-9);
        assert!((cmd.omega_rad_s - prev.omega_rad_s).abs() <= lim.max_yaw_accel_rad_s2 * DT + 1e-9);
        prev = cmd;
        pose = pose.advanced_along_arc(cmd.v_m_s * DT, cmd.omega_rad_s * DT);
    }
    let e = signal_now(&ctrl);
    println!(
        "mpc tracker figure-eight: final error {e:.2e} m, fallbacks {}",
        ctrl.stats().fallbacks
    );
    assert!(e < 0.05);
}

fn signal_now(ctrl: &MpcTracker) -> f64 {
    let s = ctrl.signals();
    let get = |n: &str| s.iter().find(|(k, _)| *k == n).map(|(_, v)| *v).unwrap();
    get("e_x_m").hypot(get("e_y_m"))
}
