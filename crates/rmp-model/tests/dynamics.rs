//! Invariants of the nonlinear model (4.4): mass matrix, skew symmetry, energy, an independent
//! derivation from the unconstrained 6-coordinate Lagrangian, signs and symmetries.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use proptest::prelude::*;
use rmp_model::{Dynamics, Input, InputMap, Parameters, PlanarState, State};

fn asymmetric() -> Parameters {
    let mut p = Parameters::rmp100();
    p.right_wheel.mass_kg = 3.1;
    p.right_wheel.inertia_spin_kg_m2 = 0.07;
    p.right_wheel.inertia_diametral_kg_m2 = 0.035;
    p.pendulum.inertia_x_kg_m2 = 2.1;
    p
}

fn parameter_sets() -> Vec<Parameters> {
    let mut light = Parameters::rmp100();
    light.pendulum.mass_kg = 5.0;
    light.pendulum.com_distance_m = 0.6;
    light.pendulum.inertia_y_kg_m2 = 0.01;
    light.pendulum.inertia_z_kg_m2 = 0.0;
    vec![Parameters::rmp100(), asymmetric(), light]
}

#[test]
fn mass_matrix_is_symmetric_positive_definite_over_a_grid() {
    for p in parameter_sets() {
        let model = Dynamics::new(p).expect("valid");
        for i in 0..=720 {
            let alpha = -std::f64::consts::PI * 2.0 + i as f64 * std::f64::consts::PI / 180.0;
            let m = model.mass_matrix(alpha);
            assert!(
                (m - m.transpose()).norm() == 0.0,
                "M not symmetric at α={alpha}"
            );
            let eig = m.symmetric_eigen().eigenvalues;
            assert!(
                eig.min() > 1e-3,
                "M not positive definite at α={alpha}: {eig}"
            );
            assert!(m.cholesky().is_some());
        }
    }
}

#[test]
fn mdot_minus_two_c_is_skew_symmetric() {
    for p in parameter_sets() {
        let model = Dynamics::new(p).expect("valid");
        for &alpha in &[-2.5, -1.0, -0.3, 0.0, 0.2, 0.9, 1.6, 3.0] {
            for &(v, w, ad) in &[
                (0.0, 0.0, 1.0),
                (1.0, 0.5, -0.7),
                (-2.0, 2.5, 3.0),
                (0.3, -1.2, 0.0),
            ] {
                let qd = Vector3::new(v, w, ad);
                // Ṁ by central differences of M along the motion (M depends on α only).
                let h = 1e-6;
                let mdot = (model.mass_matrix(alpha + h * ad) - model.mass_matrix(alpha - h * ad))
                    / (2.0 * h);
                let n = mdot - 2.0 * model.coriolis_matrix(alpha, &qd);
                let sym = n + n.transpose();
                assert!(
                    sym.norm() < 1e-7,
                    "Ṁ−2C not skew at α={alpha}, q̇={qd}: {sym}"
                );
            }
        }
    }
}

/// Relative energy drift of an unforced, frictionless run.
fn max_energy_drift(model: &Dynamics, z0: State, seconds: f64, dt: f64) -> f64 {
    let e0 = model.energy_j(&z0);
    let mut z = z0;
    let mut worst: f64 = 0.0;
    let steps = (seconds / dt).round() as usize;
    for _ in 0..steps {
        z = model.rk4_step(&z, &Input::zeros(), dt);
        worst = worst.max(((model.energy_j(&z) - e0) / e0).abs());
    }
    worst
}

#[test]
fn energy_is_conserved_from_a_tilt() {
    let model = Dynamics::rmp100();
    let z0 = State::new(0.0, 0.0, 0.3, 0.0, 0.0, 0.0);
    let drift = max_energy_drift(&model, z0, 10.0, 1e-3);
    println!("relative energy drift over 10 s from 0.3 rad (RK4, 1 kHz): {drift:.3e}");
    assert!(drift <= 1e-6, "drift {drift}");
    // The body really fell (the test is not trivially satisfied by a state that stays put).
    let mut z = z0;
    for _ in 0..2000 {
        z = model.rk4_step(&z, &Input::zeros(), 1e-3);
    }
    assert!(z[2].abs() > 1.0, "pitch after 2 s: {}", z[2]);
}

#[test]
fn energy_is_conserved_while_turning_and_rolling() {
    // Exercises the Coriolis and side-slip terms, and the asymmetric-wheel coupling m12.
    for (p, map) in [
        (Parameters::rmp100(), InputMap::BodyReaction),
        (asymmetric(), InputMap::BodyReaction),
        (asymmetric(), InputMap::ThesisPrinted),
    ] {
        let model = Dynamics::new(p).expect("valid").with_input_map(map);
        let z0 = State::new(0.0, 0.0, 0.3, 0.8, 1.5, -0.4);
        let drift = max_energy_drift(&model, z0, 10.0, 1e-3);
        println!("relative energy drift, turning: {drift:.3e}");
        assert!(drift <= 1e-6, "drift {drift}");
    }
}

#[test]
fn energy_changes_by_the_work_of_the_motors() {
    // dE/dt = τ · (motor rates): the input map is consistent with the kinetic energy.
    for map in [InputMap::BodyReaction, InputMap::ThesisPrinted] {
        let model = Dynamics::rmp100().with_input_map(map);
        let mut z = State::new(0.0, 0.0, 0.1, 0.2, -0.3, 0.1);
        let e0 = model.energy_j(&z);
        let dt = 1e-4;
        let mut work = 0.0;
        for k in 0..20_000 {
            let t = k as f64 * dt;
            let tau = Input::new(4.0 * (3.0 * t).sin(), -2.0 + 3.0 * t);
            // Simpson's rule on the power over the step (input held constant).
            let p0 = model.input_power_w(&z, &tau);
            let zm = model.rk4_step(&z, &tau, 0.5 * dt);
            let pm = model.input_power_w(&zm, &tau);
            let z1 = model.rk4_step(&z, &tau, dt);
            let p1 = model.input_power_w(&z1, &tau);
            work += dt / 6.0 * (p0 + 4.0 * pm + p1);
            z = z1;
        }
        let de = model.energy_j(&z) - e0;
        assert!(
            (de - work).abs() < 1e-6 * work.abs().max(1.0),
            "{map:?}: ΔE {de} vs work {work}"
        );
    }
}

#[test]
fn friction_only_dissipates() {
    let mut p = Parameters::rmp100();
    p.friction.viscous_nm_s_rad = 0.5;
    p.friction.coulomb_nm = 1.0;
    let model = Dynamics::new(p).expect("valid");
    let mut z = State::new(0.0, 0.0, 0.3, 1.0, 1.0, 0.0);
    let mut e = model.energy_j(&z);
    let e0 = e;
    for _ in 0..5000 {
        z = model.rk4_step(&z, &Input::zeros(), 1e-3);
        let e1 = model.energy_j(&z);
        assert!(e1 <= e + 1e-9, "energy rose with friction: {e} -> {e1}");
        e = e1;
    }
    assert!(e < e0 - 1.0, "friction dissipated only {} J", e0 - e);
    // Off by default.
    assert!(!Parameters::rmp100().friction.is_active());
}

#[test]
fn upright_rest_is_an_equilibrium() {
    let model = Dynamics::rmp100();
    let z = State::new(1.3, -0.7, 0.0, 0.0, 0.0, 0.0);
    assert_eq!(model.derivative(&z, &Input::zeros()), State::zeros());
}

#[test]
fn signs_follow_the_pitch_convention() {
    let model = Dynamics::rmp100();
    // Leaning forward (α > 0) and unforced: falls further forward, wheels roll back.
    let lean = model.accelerations(&State::new(0.0, 0.0, 0.1, 0.0, 0.0, 0.0), &Input::zeros());
    assert!(lean[2] > 0.0 && lean[0] < 0.0, "{lean}");
    // Forward torque from upright rest: the robot accelerates forward, the body pitches back
    // (reaction of the motors in the body).
    let push = model.accelerations(&State::zeros(), &Input::new(10.0, 10.0));
    assert!(push[0] > 0.0 && push[2] < 0.0 && push[1] == 0.0, "{push}");
    // More torque on the right wheel turns left (positive yaw).
    let turn = model.accelerations(&State::zeros(), &Input::new(-5.0, 5.0));
    assert!(
        turn[1] > 0.0 && turn[0].abs() < 1e-12 && turn[2].abs() < 1e-12,
        "{turn}"
    );
}

#[test]
fn mirror_symmetry() {
    // Swapping the wheels and reversing the yaw gives the mirrored motion (identical wheels).
    let model = Dynamics::rmp100();
    let z = State::new(0.0, 0.4, 0.2, 0.5, 0.9, -0.3);
    let zm = State::new(0.0, -0.4, 0.2, 0.5, -0.9, -0.3);
    let a = model.accelerations(&z, &Input::new(3.0, -1.0));
    let b = model.accelerations(&zm, &Input::new(-1.0, 3.0));
    assert!(
        (a[0] - b[0]).abs() < 1e-12 && (a[1] + b[1]).abs() < 1e-12 && (a[2] - b[2]).abs() < 1e-12
    );
}

#[test]
fn turning_while_leaning_has_the_centripetal_term() {
    // A body leaning forward while spinning on the spot is pushed outward: the forward equation's
    // −m_p l_p sin α θ̇² (missing in the printed (4.4)) makes ẍ larger than without spin.
    let model = Dynamics::rmp100();
    let still = model.accelerations(&State::new(0.0, 0.0, 0.2, 0.0, 0.0, 0.0), &Input::zeros());
    let spin = model.accelerations(&State::new(0.0, 0.0, 0.2, 0.0, 2.0, 0.0), &Input::zeros());
    assert!(spin[0] > still[0] + 0.1, "still {still}, spinning {spin}");
}

#[test]
fn planar_pose_follows_the_heading() {
    let model = Dynamics::rmp100();
    // Spin in place, upright: the axle midpoint stays where it is.
    let mut s = PlanarState {
        state: State::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        x_m: 1.0,
        y_m: 2.0,
    };
    for _ in 0..1000 {
        s = model.rk4_step_planar(&s, &Input::new(-2.0, 2.0), 1e-3);
    }
    assert!(s.state[1] > 0.1);
    assert!((s.x_m - 1.0).abs() < 1e-12 && (s.y_m - 2.0).abs() < 1e-12);
    // Coasting straight at heading π/2 moves along +y by exactly the forward displacement.
    let mut s = PlanarState {
        state: State::new(0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.7, 0.0, 0.0),
        x_m: 0.0,
        y_m: 0.0,
    };
    for _ in 0..1000 {
        s = model.rk4_step_planar(&s, &Input::zeros(), 1e-3);
    }
    assert!(
        (s.y_m - s.state[0]).abs() < 1e-12 && s.x_m.abs() < 1e-12 && (s.y_m - 0.7).abs() < 1e-12
    );
    let pose = s.pose();
    assert_eq!(pose.theta_rad, std::f64::consts::FRAC_PI_2);
}

#[test]
fn non_finite_input_does_not_panic() {
    let model = Dynamics::rmp100();
    let z = model.rk4_step(&State::zeros(), &Input::new(f64::NAN, 1.0), 1e-3);
    assert!(z.iter().any(|v| v.is_nan()));
}

// ---------------------------------------------------------------------------------------------
// Independent derivation: unconstrained Lagrangian in ρ = [X, Y, θ, α, φ_l, φ_r], numerically
// differentiated, projected onto the admissible velocities ρ̇ = S(ρ) q̇ (rolling, no side slip).

type M6 = SMatrix<f64, 6, 6>;
type V6 = SVector<f64, 6>;

fn full_mass_matrix(p: &Parameters, rho: &V6) -> M6 {
    let (th, al) = (rho[2], rho[3]);
    let (st, ct) = th.sin_cos();
    let (sa, ca) = al.sin_cos();
    let lp = p.pendulum.com_distance_m;
    let l = p.half_track_m;
    let mut m = M6::zeros();
    let mut add_point = |mass: f64, jv: SMatrix<f64, 3, 6>| m += jv.transpose() * jv * mass;
    // Pendulum centre of mass (X + l_p cθ sα, Y + l_p sθ sα, l_p cα).
    let mut jp = SMatrix::<f64, 3, 6>::zeros();
    jp[(0, 0)] = 1.0;
    jp[(1, 1)] = 1.0;
    jp[(0, 2)] = -lp * st * sa;
    jp[(1, 2)] = lp * ct * sa;
    jp[(0, 3)] = lp * ct * ca;
    jp[(1, 3)] = lp * st * ca;
    jp[(2, 3)] = -lp * sa;
    add_point(p.pendulum.mass_kg, jp);
    // Left wheel centre (X − L sθ, Y + L cθ, 0), right wheel centre (X + L sθ, Y − L cθ, 0).
    for (mass, sign) in [(p.left_wheel.mass_kg, 1.0), (p.right_wheel.mass_kg, -1.0)] {
        let mut jw = SMatrix::<f64, 3, 6>::zeros();
        jw[(0, 0)] = 1.0;
        jw[(1, 1)] = 1.0;
        jw[(0, 2)] = -sign * l * ct;
        jw[(1, 2)] = -sign * l * st;
        add_point(mass, jw);
    }
    // Pendulum rotation: body-frame angular velocity (−sα θ̇, α̇, cα θ̇).
    let mut jo = SMatrix::<f64, 3, 6>::zeros();
    jo[(0, 2)] = -sa;
    jo[(1, 3)] = 1.0;
    jo[(2, 2)] = ca;
    let ip = SMatrix::<f64, 3, 3>::from_diagonal(&Vector3::new(
        p.pendulum.inertia_x_kg_m2,
        p.pendulum.inertia_y_kg_m2,
        p.pendulum.inertia_z_kg_m2,
    ));
    m += jo.transpose() * ip * jo;
    // Wheels: spin φ̇ about the axle and yaw θ̇ about a diameter.
    m[(4, 4)] += p.left_wheel.inertia_spin_kg_m2;
    m[(5, 5)] += p.right_wheel.inertia_spin_kg_m2;
    m[(2, 2)] += p.left_wheel.inertia_diametral_kg_m2 + p.right_wheel.inertia_diametral_kg_m2;
    m
}

fn reference_accelerations(p: &Parameters, z: &State, tau: &Input, map: InputMap) -> Vector3<f64> {
    let (th, al) = (z[1], z[2]);
    let qd = Vector3::new(z[3], z[4], z[5]);
    let (r, l) = (p.wheel_radius_m, p.half_track_m);
    let (st, ct) = th.sin_cos();
    let s = SMatrix::<f64, 6, 3>::from_row_slice(&[
        ct,
        0.0,
        0.0, //
        st,
        0.0,
        0.0, //
        0.0,
        1.0,
        0.0, //
        0.0,
        0.0,
        1.0, //
        1.0 / r,
        -l / r,
        0.0, //
        1.0 / r,
        l / r,
        0.0,
    ]);
    let mut sdot = SMatrix::<f64, 6, 3>::zeros();
    sdot[(0, 0)] = -st * qd[1];
    sdot[(1, 0)] = ct * qd[1];
    let rho = V6::new(0.0, 0.0, th, al, 0.0, 0.0);
    let rhod = s * qd;
    // ∂M/∂ρ_k by central differences (M depends on θ and α only).
    let h = 1e-6;
    let dm = |k: usize| {
        let mut a = rho;
        let mut b = rho;
        a[k] += h;
        b[k] -= h;
        (full_mass_matrix(p, &a) - full_mass_matrix(p, &b)) / (2.0 * h)
    };
    let (dm_th, dm_al) = (dm(2), dm(3));
    let mdot = dm_th * rhod[2] + dm_al * rhod[3];
    let mut grad = V6::zeros();
    grad[2] = 0.5 * rhod.dot(&(dm_th * rhod));
    grad[3] = 0.5 * rhod.dot(&(dm_al * rhod));
    let coriolis = mdot * rhod - grad;
    let mut gvec = V6::zeros();
    gvec[3] = -p.pendulum.mass_kg * p.gravity_m_s2 * p.pendulum.com_distance_m * al.sin();
    let react = match map {
        InputMap::BodyReaction => -(tau[0] + tau[1]),
        InputMap::ThesisPrinted => 0.0,
    };
    let e_tau = V6::new(0.0, 0.0, 0.0, react, tau[0], tau[1]);
    let m = full_mass_matrix(p, &rho);
    let mr: Matrix3<f64> = s.transpose() * m * s;
    let rhs = s.transpose() * (e_tau - m * sdot * qd - coriolis - gvec);
    mr.lu().solve(&rhs).expect("reduced mass matrix invertible")
}

#[test]
fn matches_the_constrained_six_coordinate_lagrangian_at_known_states() {
    for p in parameter_sets() {
        for map in [InputMap::BodyReaction, InputMap::ThesisPrinted] {
            let model = Dynamics::new(p).expect("valid").with_input_map(map);
            for z in [
                State::new(0.0, 0.0, 0.3, 0.0, 0.0, 0.0),
                State::new(1.0, 0.7, -0.4, 1.2, 2.0, -1.5),
                State::new(0.0, -2.0, 1.3, -0.6, -1.1, 2.2),
            ] {
                let tau = Input::new(7.0, -3.0);
                let got = model.accelerations(&z, &tau);
                let want = reference_accelerations(&p, &z, &tau, map);
                assert!(
                    (got - want).norm() < 1e-6 * (1.0 + want.norm()),
                    "{map:?} at {z}: {got} vs {want}"
                );
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn matches_the_constrained_lagrangian_everywhere(
        theta in -4.0f64..4.0, alpha in -3.0f64..3.0,
        v in -3.0f64..3.0, w in -3.0f64..3.0, ad in -4.0f64..4.0,
        tl in -90.0f64..90.0, tr in -90.0f64..90.0,
        asym in proptest::bool::ANY,
    ) {
        let p = if asym { asymmetric() } else { Parameters::rmp100() };
        let model = Dynamics::new(p).expect("valid");
        let z = State::new(0.0, theta, alpha, v, w, ad);
        let tau = Input::new(tl, tr);
        let got = model.accelerations(&z, &tau);
        let want = reference_accelerations(&p, &z, &tau, InputMap::BodyReaction);
        prop_assert!((got - want).norm() < 1e-6 * (1.0 + want.norm()), "{} vs {}", got, want);
    }

    #[test]
    fn mass_matrix_spd_for_random_valid_parameters(
        mp in 1.0f64..100.0, lp in -0.5f64..1.0, ipx in 0.0f64..5.0, ipy in 0.0f64..5.0, ipz in 0.0f64..5.0,
        mw in 0.0f64..5.0, iwy in 0.0f64..0.2, iwz in 0.0f64..0.2, alpha in -3.2f64..3.2,
    ) {
        let mut p = Parameters::rmp100();
        p.pendulum.mass_kg = mp;
        p.pendulum.com_distance_m = lp;
        p.pendulum.inertia_x_kg_m2 = ipx;
        p.pendulum.inertia_y_kg_m2 = ipy;
        p.pendulum.inertia_z_kg_m2 = ipz;
        p.left_wheel.mass_kg = mw;
        p.left_wheel.inertia_spin_kg_m2 = iwy;
        p.left_wheel.inertia_diametral_kg_m2 = iwz;
        // Validation accepts exactly the sets whose M is SPD at every pitch; then M(α) is SPD.
        if let Ok(model) = Dynamics::new(p) {
            let m = model.mass_matrix(alpha);
            prop_assert!(m.cholesky().is_some(), "accepted parameters but M({}) not SPD: {}", alpha, m);
        }
    }

    #[test]
    fn energy_conserved_from_random_states(
        alpha in -1.5f64..1.5, v in -2.0f64..2.0, w in -2.5f64..2.5, ad in -2.0f64..2.0,
    ) {
        let model = Dynamics::rmp100();
        let z0 = State::new(0.0, 0.0, alpha, v, w, ad);
        let drift = max_energy_drift(&model, z0, 1.0, 1e-3);
        prop_assert!(drift < 1e-7, "drift {}", drift);
    }
}

#[test]
fn external_forces_and_mass_solve() {
    let model = Dynamics::new(asymmetric()).expect("valid");
    let z = State::new(0.0, 0.3, 0.4, 0.5, -0.6, 0.7);
    let tau = Input::new(2.0, 1.0);
    let q_ext = Vector3::new(3.0, -1.0, 5.0);
    // The external force adds M⁻¹ q_ext to the accelerations.
    let base = model.accelerations(&z, &tau);
    let with = model.accelerations_with_external(&z, &tau, &q_ext);
    let m = model.mass_matrix(z[2]);
    assert!((m * (with - base) - q_ext).norm() < 1e-10);
    let x = model.solve_mass_matrix(z[2], &q_ext);
    assert!((m * x - q_ext).norm() < 1e-10);
    let d = model.derivative_with_external(&z, &tau, &q_ext);
    assert_eq!(d.fixed_rows::<3>(3).into_owned(), with);
    assert_eq!(
        d.fixed_rows::<3>(0).into_owned(),
        Vector3::new(0.5, -0.6, 0.7)
    );
}
