//! Linearisation about upright rest: analytic vs numerical Jacobian, eigenvalues, the chapter 7
//! closed forms, and the zero-order-hold discretisation.

use rmp_model::linear::{Matrix6, Matrix6x2};
use rmp_model::{Dynamics, Input, InputMap, LinearizeError, Parameters, State, ThesisCoefficients};

fn max_abs_diff<const R: usize, const C: usize>(
    a: &nalgebra::SMatrix<f64, R, C>,
    b: &nalgebra::SMatrix<f64, R, C>,
) -> f64 {
    (a - b).abs().max()
}

fn variants() -> Vec<Dynamics> {
    let mut asym = Parameters::rmp100();
    asym.right_wheel.mass_kg = 3.0;
    asym.right_wheel.inertia_spin_kg_m2 = 0.08;
    let mut fric = Parameters::rmp100();
    fric.friction.viscous_nm_s_rad = 0.3;
    fric.friction.coulomb_nm = 0.2;
    fric.friction.coulomb_smoothing_rad_s = 0.5;
    let mut out = Vec::new();
    for p in [Parameters::rmp100(), asym, fric] {
        for map in [InputMap::BodyReaction, InputMap::ThesisPrinted] {
            out.push(Dynamics::new(p).expect("valid").with_input_map(map));
        }
    }
    out
}

#[test]
fn analytic_matches_numerical_jacobian() {
    for model in variants() {
        let analytic = model.linearize_upright();
        for z in [State::zeros(), State::new(2.0, -1.0, 0.0, 0.0, 0.0, 0.0)] {
            let numeric = model
                .linearize_numeric(&z, &Input::zeros())
                .expect("finite");
            let da = max_abs_diff(&analytic.a, &numeric.a);
            let db = max_abs_diff(&analytic.b, &numeric.b);
            assert!(
                da < 1e-6 && db < 1e-6,
                "{:?}: |ΔA| {da:e}, |ΔB| {db:e}",
                model.input_map()
            );
        }
    }
}

#[test]
fn numerical_jacobian_rejects_non_finite_points() {
    let model = Dynamics::rmp100();
    let z = State::new(0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0);
    assert_eq!(
        model.linearize_numeric(&z, &Input::zeros()),
        Err(LinearizeError::NonFinite)
    );
}

#[test]
fn upright_is_unstable_with_the_pole_of_a2() {
    let p = Parameters::rmp100();
    let printed = ThesisCoefficients::printed(&p);
    for map in [InputMap::BodyReaction, InputMap::ThesisPrinted] {
        let ev = Dynamics::rmp100()
            .with_input_map(map)
            .linearize_upright()
            .eigenvalues();
        let pole = printed.a2.sqrt();
        println!("{map:?} eigenvalues: {ev:?}");
        assert!(
            (ev[0].re - pole).abs() < 1e-9 * pole && ev[0].im == 0.0,
            "{ev:?}"
        );
        assert!(
            (ev[5].re + pole).abs() < 1e-9 * pole && ev[5].im == 0.0,
            "{ev:?}"
        );
        for e in &ev[1..5] {
            assert!(
                e.norm() < 1e-6,
                "expected the four integrator poles at 0: {ev:?}"
            );
        }
        // Known answer for table 4.2 with g = 9.81: √a2 = 4.6146 rad/s.
        assert!((pole - 4.6146).abs() < 1e-4, "pole {pole}");
    }
}

#[test]
fn coefficients_match_the_chapter_7_closed_forms() {
    let p = Parameters::rmp100();
    // The closed forms, written out here independently of the crate.
    let (g, mp, lp, ipy, r, l) = (9.81, 53.6825, 0.1513, 3.5920, 0.2, 0.234);
    let (ml, mr, ily, iry, ilz, irz, ipz) = (2.35, 2.35, 0.055, 0.055, 0.0282, 0.0282, 1.8394);
    let h = mp + ml + mr + ily / (r * r) + iry / (r * r);
    let m33 = mp * lp * lp + ipy;
    let d = m33 * h - mp * mp * lp * lp;
    let a1_printed = g * mp * mp * lp * lp / d;
    let a2 = g * mp * lp * h / d;
    let b1_printed = m33 / (r * d);
    let b3_printed = mp * lp / (r * d);
    let b2 = l / (r * (ilz + irz + ipz + l * l * (ml + mr) + l * l * (ily + iry) / (r * r)));
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();

    // The thesis' own model (no motor reaction) reproduces the printed a2, b1, b3 and b2;
    // a1 comes out with the opposite sign of the print (see rmp_model::linear docs).
    let thesis = Dynamics::rmp100()
        .with_input_map(InputMap::ThesisPrinted)
        .linearize_upright();
    let c = thesis.coefficients();
    assert!(
        close(c.a1, -a1_printed),
        "a1 {} vs printed {}",
        c.a1,
        a1_printed
    );
    assert!(
        close(c.a2, a2) && close(c.b1, b1_printed) && close(c.b3, b3_printed) && close(c.b2, b2),
        "{c:?}"
    );
    let printed = ThesisCoefficients::printed(&p);
    assert!(
        close(printed.a1, a1_printed)
            && close(printed.b1, b1_printed)
            && close(printed.b3, b3_printed)
    );

    // The physical model (reaction on the body): b1, b3 of docs/thesis-notes.md.
    let phys = Dynamics::rmp100().linearize_upright().coefficients();
    assert!(close(phys.a1, -a1_printed) && close(phys.a2, a2) && close(phys.b2, b2));
    assert!(close(phys.b1, (m33 / r + mp * lp) / d), "b1 {}", phys.b1);
    assert!(close(phys.b3, (mp * lp / r + h) / d), "b3 {}", phys.b3);
    // Consistent sign pattern: A[3,2]·B[5,0] > 0.
    let lin = Dynamics::rmp100().linearize_upright();
    assert!(lin.a[(3, 2)] * lin.b[(5, 0)] > 0.0);
    // Known answers (4 significant digits).
    for (got, want) in [
        (phys.a1, -2.829),
        (phys.a2, 21.29),
        (phys.b1, 0.1409),
        (phys.b2, 0.5079),
        (phys.b3, 0.4448),
    ] {
        assert!(
            (got - want).abs() < 5e-4 * want.abs().max(1.0),
            "{got} vs {want}"
        );
    }
    println!("printed: {printed:?}\nthesis map: {c:?}\nbody reaction: {phys:?}");
}

/// Integrates the linear system `ż = A z + B u` with fine RK4 steps (independent of expm).
fn simulate_linear(a: &Matrix6, b: &Matrix6x2, z0: &State, u: &Input, t: f64, n: usize) -> State {
    let h = t / n as f64;
    let f = |z: &State| a * z + b * u;
    let mut z = *z0;
    for _ in 0..n {
        let k1 = f(&z);
        let k2 = f(&(z + k1 * (0.5 * h)));
        let k3 = f(&(z + k2 * (0.5 * h)));
        let k4 = f(&(z + k3 * h));
        z += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
    }
    z
}

#[test]
fn zoh_discretisation_matches_integration() {
    for model in variants() {
        let lin = model.linearize_upright();
        for dt in [0.001, 0.01, 0.1] {
            let d = lin.discretize_zoh(dt).expect("valid dt");
            assert_eq!(d.dt_s, dt);
            let z0 = State::new(0.1, -0.2, 0.05, 0.3, 0.1, -0.2);
            let u = Input::new(2.0, -1.5);
            let want = simulate_linear(&lin.a, &lin.b, &z0, &u, dt, 2000);
            let got = d.ad * z0 + d.bd * u;
            assert!((got - want).abs().max() < 1e-10, "dt {dt}: {got} vs {want}");
        }
    }
}

#[test]
fn zoh_rejects_bad_periods() {
    let lin = Dynamics::rmp100().linearize_upright();
    for dt in [0.0, -0.01, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            lin.discretize_zoh(dt),
            Err(LinearizeError::InvalidStep { .. })
        ));
    }
}

#[test]
fn linear_model_predicts_small_nonlinear_motion() {
    // Near upright the nonlinear RK4 and the discrete model agree to second order.
    let model = Dynamics::rmp100();
    let d = model
        .linearize_upright()
        .discretize_zoh(0.01)
        .expect("valid");
    let z0 = State::new(0.0, 0.0, 1e-3, 0.0, 1e-3, 0.0);
    let u = Input::new(0.1, 0.05);
    let mut z = z0;
    for _ in 0..10 {
        z = model.rk4_step(&z, &u, 1e-3);
    }
    let zl = d.ad * z0 + d.bd * u;
    assert!((z - zl).abs().max() < 1e-7, "{z} vs {zl}");
}

#[test]
fn taylor_exponential_matches_nalgebra() {
    // The no_std path of discretize_zoh against nalgebra's Padé exponential.
    for model in variants() {
        let lin = model.linearize_upright();
        for dt in [0.001, 0.01, 0.5, 3.0] {
            let m = lin.a * dt;
            let want = m.exp();
            let got = rmp_model::linear::expm_taylor(&m);
            let rel = (got - want).abs().max() / want.abs().max();
            assert!(rel < 1e-12, "dt {dt}: relative error {rel:e}");
        }
    }
    let z = rmp_model::linear::expm_taylor(&Matrix6::zeros());
    assert_eq!(z, Matrix6::identity());
}
