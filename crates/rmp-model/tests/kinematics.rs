//! Kinematics (4.2)/(4.3) and odometry: straight line, spin, circle, counter wrap.

use proptest::prelude::*;
use rmp_model::{
    CounterOdometry, DiffDrive, Odometry, OdometryError, Pose, Twist, WheelRates, WheelSpeeds,
    WrappingCounter, wrap_angle_rad,
};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

const RMP: DiffDrive = DiffDrive::rmp100();

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn configuration_model_is_4_3() {
    let (r, l) = (0.2, 0.234);
    let pose = Pose::new(1.0, 2.0, 0.7);
    let t = Twist {
        v_m_s: 1.1,
        omega_rad_s: -0.6,
    };
    let c = RMP.configuration_rates(&pose, t, 0.3);
    // The matrix of (4.3) times [v, ω, α̇].
    let (s, co) = 0.7f64.sin_cos();
    let want = [
        co * 1.1,
        s * 1.1,
        -0.6,
        1.1 / r + l / r * 0.6,
        1.1 / r - l / r * 0.6,
        0.3,
    ];
    let got = [
        c.x_m_s,
        c.y_m_s,
        c.theta_rad_s,
        c.left_wheel_rad_s,
        c.right_wheel_rad_s,
        c.pitch_rad_s,
    ];
    for (g, w) in got.iter().zip(want) {
        assert!(close(*g, w, 1e-12), "{got:?} vs {want:?}");
    }
}

#[test]
fn turning_left_spins_the_right_wheel_faster() {
    let w = RMP.wheel_rates(Twist {
        v_m_s: 0.0,
        omega_rad_s: 1.0,
    });
    assert!(w.right_rad_s > 0.0 && w.left_rad_s < 0.0);
}

#[test]
fn drive_rejects_bad_geometry() {
    assert!(DiffDrive::new(0.0, 0.2).is_err());
    assert!(DiffDrive::new(0.2, -0.1).is_err());
    assert!(DiffDrive::new(f64::NAN, 0.2).is_err());
    assert!(DiffDrive::new(0.2, 0.234).is_ok());
}

proptest! {
    #[test]
    fn twist_wheel_round_trips(v in -3.0f64..3.0, w in -3.0f64..3.0, r in 0.05f64..1.0, l in 0.05f64..1.0) {
        let d = DiffDrive::new(r, l).expect("valid");
        let t = Twist { v_m_s: v, omega_rad_s: w };
        let back = d.twist_from_rates(d.wheel_rates(t));
        prop_assert!(close(back.v_m_s, v, 1e-12) && close(back.omega_rad_s, w, 1e-12));
        let back = d.twist_from_speeds(d.wheel_speeds(t));
        prop_assert!(close(back.v_m_s, v, 1e-12) && close(back.omega_rad_s, w, 1e-12));
        let rates = WheelRates { left_rad_s: v, right_rad_s: w };
        let again = d.wheel_rates(d.twist_from_rates(rates));
        prop_assert!(close(again.left_rad_s, v, 1e-12) && close(again.right_rad_s, w, 1e-12));
        let speeds = WheelSpeeds { left_m_s: v, right_m_s: w };
        let again = d.wheel_speeds(d.twist_from_speeds(speeds));
        prop_assert!(close(again.left_m_s, v, 1e-12) && close(again.right_m_s, w, 1e-12));
    }

    #[test]
    fn arc_integration_is_exact_under_subdivision(left in -2.0f64..2.0, right in -2.0f64..2.0, n in 1usize..200, th in -4.0f64..4.0) {
        // One step or n equal steps of a constant-curvature motion land on the same pose.
        let start = Pose::new(0.3, -0.2, th);
        let mut one = Odometry::new(RMP, start);
        one.update_increments(left, right).expect("finite");
        let mut many = Odometry::new(RMP, start);
        for _ in 0..n {
            many.update_increments(left / n as f64, right / n as f64).expect("finite");
        }
        let (a, b) = (one.pose(), many.pose());
        prop_assert!(a.distance_m(&b) < 1e-12 && close(a.theta_rad, b.theta_rad, 1e-12), "{:?} vs {:?}", a, b);
    }

    #[test]
    fn relative_pose_round_trips(x in -5.0f64..5.0, y in -5.0f64..5.0, t in -4.0f64..4.0, rx in -5.0f64..5.0, ry in -5.0f64..5.0, rt in -4.0f64..4.0) {
        let p = Pose::new(x, y, t);
        let r = Pose::new(rx, ry, rt);
        let rel = p.relative_to(&r);
        // Back to the world frame.
        let (s, c) = rt.sin_cos();
        prop_assert!(close(rx + c * rel.x_m - s * rel.y_m, x, 1e-12));
        prop_assert!(close(ry + s * rel.x_m + c * rel.y_m, y, 1e-12));
        prop_assert!(close(wrap_angle_rad(rel.theta_rad + rt - t), 0.0, 1e-12));
        prop_assert!(rel.theta_rad > -PI && rel.theta_rad <= PI);
    }
}

#[test]
fn odometry_straight_line() {
    let mut odo = Odometry::new(RMP, Pose::new(1.0, 1.0, FRAC_PI_2));
    for _ in 0..100 {
        odo.update_increments(0.01, 0.01).expect("finite");
    }
    let p = odo.pose();
    assert!(
        close(p.x_m, 1.0, 1e-12) && close(p.y_m, 2.0, 1e-12) && p.theta_rad == FRAC_PI_2,
        "{p:?}"
    );
    assert!(close(odo.distance_m(), 1.0, 1e-12));
}

#[test]
fn odometry_spin_in_place() {
    let mut odo = Odometry::new(RMP, Pose::ORIGIN);
    // One full turn: each wheel rolls 2π L in opposite directions.
    let d = TAU * 0.234 / 1000.0;
    for _ in 0..1000 {
        odo.update_increments(-d, d).expect("finite");
    }
    let p = odo.pose();
    assert!(p.x_m.abs() < 1e-15 && p.y_m.abs() < 1e-15, "{p:?}");
    assert!(
        close(p.theta_rad, TAU, 1e-12),
        "heading stays continuous: {}",
        p.theta_rad
    );
    assert!(close(p.heading_wrapped_rad(), 0.0, 1e-12));
}

#[test]
fn odometry_circle() {
    // Radius R = 1 m to the left: left wheel on R − L, right on R + L.
    let (radius, l) = (1.0, 0.234);
    let n = 1000;
    let mut odo = Odometry::new(RMP, Pose::ORIGIN);
    let dl = TAU * (radius - l) / n as f64;
    let dr = TAU * (radius + l) / n as f64;
    for k in 1..=n {
        odo.update_increments(dl, dr).expect("finite");
        if k == n / 2 {
            let p = odo.pose();
            assert!(
                close(p.x_m, 0.0, 1e-12)
                    && close(p.y_m, 2.0 * radius, 1e-12)
                    && close(p.theta_rad, PI, 1e-12),
                "{p:?}"
            );
        }
        if k == n / 4 {
            let p = odo.pose();
            assert!(
                close(p.x_m, radius, 1e-12) && close(p.y_m, radius, 1e-12),
                "{p:?}"
            );
        }
    }
    let p = odo.pose();
    assert!(
        p.x_m.abs() < 1e-12 && p.y_m.abs() < 1e-12 && close(p.theta_rad, TAU, 1e-12),
        "{p:?}"
    );
}

/// Raw counters of a run: a forward leg, a turn, an arc; `offset` shifts the counters' origin.
fn run_counts(offset: i32, counts_per_m: f64) -> Vec<(i32, i32)> {
    let mut out = Vec::new();
    let (mut l, mut r) = (0.0f64, 0.0f64);
    for k in 0..3000 {
        let (vl, vr) = match k {
            0..=999 => (1.0, 1.0),
            1000..=1999 => (-0.5, 0.5),
            _ => (0.8, 1.3),
        };
        l += vl * 0.01;
        r += vr * 0.01;
        let cl = (l * counts_per_m).round() as i64;
        let cr = (r * counts_per_m).round() as i64;
        out.push((
            (cl as i32).wrapping_add(offset),
            (cr as i32).wrapping_add(offset),
        ));
    }
    out
}

#[test]
fn odometry_counter_wrap_mid_run() {
    let k = 40_000.0;
    let mut plain = CounterOdometry::new(Odometry::new(RMP, Pose::ORIGIN), k, k).expect("valid");
    let mut wrapped = CounterOdometry::new(Odometry::new(RMP, Pose::ORIGIN), k, k).expect("valid");
    // The wrapped run starts 500 000 counts (12.5 m) below i32::MAX: the counters pass
    // i32::MAX → i32::MIN during the forward leg.
    let offset = i32::MAX - 500_000;
    let a = run_counts(0, k);
    let b = run_counts(offset, k);
    assert!(
        b.windows(2).any(|w| w[1].0 < w[0].0 && w[0].0 > 0),
        "the run must wrap"
    );
    for (x, y) in a.iter().zip(&b) {
        plain.update(x.0, x.1).expect("plausible");
        wrapped.update(y.0, y.1).expect("plausible");
    }
    let (p, q) = (plain.pose(), wrapped.pose());
    assert_eq!(p, q, "wrap changed the pose");
    // And the pose is where the increments say: not trivially zero.
    assert!(p.distance_m(&Pose::ORIGIN) > 5.0, "{p:?}");
}

#[test]
fn odometry_totals_with_wrap_period() {
    let period = 2f64.powi(32) / 40_000.0;
    let mut odo = Odometry::new(RMP, Pose::ORIGIN)
        .with_wrap_period_m(period)
        .expect("valid");
    let start = 0.5 * period - 0.05;
    odo.update_totals(start, start).expect("baseline");
    // +0.1 m crosses the wrap from +period/2 to −period/2.
    odo.update_totals(start + 0.1 - period, start + 0.1 - period)
        .expect("wrapped step");
    assert!(close(odo.pose().x_m, 0.1, 1e-9), "{:?}", odo.pose());
    // After an integrator reset the totals restart at zero: rebase, no jump.
    odo.rebase();
    odo.update_totals(0.0, 0.0).expect("baseline");
    odo.update_totals(0.2, 0.2).expect("step");
    assert!(close(odo.pose().x_m, 0.3, 1e-9));
}

#[test]
fn odometry_refuses_implausible_and_non_finite_steps() {
    let mut odo = Odometry::new(RMP, Pose::ORIGIN)
        .with_max_step_m(0.3)
        .expect("valid");
    assert!(matches!(
        odo.update_increments(f64::NAN, 0.0),
        Err(OdometryError::NonFinite { .. })
    ));
    assert!(matches!(
        odo.update_increments(0.0, 1.0),
        Err(OdometryError::ImplausibleStep { .. })
    ));
    assert_eq!(odo.pose(), Pose::ORIGIN, "pose unchanged after refusals");
    assert!(
        Odometry::new(RMP, Pose::ORIGIN)
            .with_max_step_m(0.0)
            .is_err()
    );

    // Counter odometry: a jump (missed reset) is refused and not swallowed; rebase recovers.
    let inner = Odometry::new(RMP, Pose::ORIGIN)
        .with_max_step_m(0.3)
        .expect("valid");
    let mut c = CounterOdometry::new(inner, 40_000.0, 40_000.0).expect("valid");
    c.update(1_000, 1_000).expect("baseline");
    c.update(5_000, 5_000).expect("0.1 m");
    assert!(c.update(5_000_000, 5_000_000).is_err());
    assert!(
        c.update(5_000_000, 5_000_000).is_err(),
        "still refused against the old baseline"
    );
    c.rebase();
    c.update(5_000_000, 5_000_000).expect("new baseline");
    c.update(5_004_000, 5_004_000).expect("0.1 m");
    assert!(close(c.pose().x_m, 0.2, 1e-12), "{:?}", c.pose());
    assert!(CounterOdometry::new(Odometry::new(RMP, Pose::ORIGIN), 0.0, 1.0).is_err());
}

#[test]
fn wrapping_counter_steps() {
    let mut w = WrappingCounter::new();
    assert_eq!(w.step(i32::MAX - 1), 0);
    assert_eq!(w.step(i32::MIN + 1), 3);
    assert_eq!(w.step(i32::MAX), -2);
    assert_eq!(w.last(), Some(i32::MAX));
}

#[test]
fn pose_model_4_2() {
    let p = Pose::new(0.0, 0.0, FRAC_PI_2);
    let r = p.rate(2.0, 0.5);
    assert!(close(r.x_m_s, 0.0, 1e-15) && close(r.y_m_s, 2.0, 1e-15) && r.theta_rad_s == 0.5);
    assert!(close(
        Pose::ORIGIN.bearing_to_rad(&Pose::new(0.0, 1.0, 0.0)),
        FRAC_PI_2,
        1e-15
    ));
    assert!(close(wrap_angle_rad(3.0 * PI), PI, 1e-12) && close(wrap_angle_rad(-PI), PI, 1e-12));
}
