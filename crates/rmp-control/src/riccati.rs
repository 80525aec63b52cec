//! Algebraic Riccati equation solvers on nalgebra (none exists in nalgebra itself).
//!
//! - [`solve_care`]: continuous-time `AᵀX + XA − XBR⁻¹BᵀX + Q = 0`, the equation below (3.21)
//!   (the thesis prints `− Q`; the standard sign, the one for which (3.22) is minimised, is `+ Q`).
//!   Method: the matrix sign function of the Hamiltonian `H = [A, −G; −Q, −Aᵀ]`
//!   (`G = BR⁻¹Bᵀ`) by the determinant-scaled Newton iteration, whose stable invariant subspace
//!   `[I; X]` gives `X` by a least-squares solve; then Newton–Kleinman steps (one Lyapunov solve
//!   each) polish the residual. No stabilising initial gain is needed.
//! - [`solve_dare`]: discrete-time `X = AᵀXA − AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q` by the structured
//!   doubling algorithm (SDA, Chu–Fan–Lin), quadratically convergent, followed by a Hewer
//!   (discrete Newton) polishing step.
//!
//! Both check their inputs (finite, square, `R ≻ 0`, `Q = Qᵀ ⪰ 0`), verify the result (symmetric,
//! positive semidefinite, closed loop stable) and report the relative residual. These are
//! design-time routines: they allocate (dynamic matrices) and are never called per control step.

use nalgebra::{DMatrix, DVector};

/// Why a Riccati equation could not be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RiccatiError {
    /// Matrix dimensions do not agree.
    #[error("dimension mismatch: {0}")]
    Dimension(String),
    /// An input contains NaN or an infinity.
    #[error("matrix {0} contains a non-finite entry")]
    NonFinite(&'static str),
    /// `R` is not symmetric positive definite.
    #[error("R is not symmetric positive definite")]
    RNotPositiveDefinite,
    /// `Q` is not symmetric positive semidefinite.
    #[error("Q is not symmetric positive semidefinite")]
    QNotPositiveSemidefinite,
    /// An iteration met a singular matrix (e.g. eigenvalues on the imaginary axis / unit circle).
    #[error("singular matrix in {0} (is (A, B) stabilisable and (A, Q) detectable?)")]
    Singular(&'static str),
    /// The iteration did not converge.
    #[error("{0} did not converge in {1} iterations")]
    NoConvergence(&'static str, usize),
    /// The solution does not stabilise the closed loop or has too large a residual.
    #[error("solution rejected: {0}")]
    Rejected(String),
}

/// A solved Riccati equation: the stabilising solution `X`, the optimal gain `K`
/// (`u = −Kx`) and the relative residual that was verified.
#[derive(Debug, Clone, PartialEq)]
pub struct RiccatiSolution {
    /// Stabilising solution (symmetric, positive semidefinite).
    pub x: DMatrix<f64>,
    /// Optimal state-feedback gain: `R⁻¹BᵀX` (continuous) or `(R + BᵀXB)⁻¹BᵀXA` (discrete).
    pub k: DMatrix<f64>,
    /// `‖residual‖_F / (‖Q‖_F + terms)`: a scale-free measure of how well `X` solves the equation.
    pub relative_residual: f64,
    /// Iterations used by the main method.
    pub iterations: usize,
}

/// Accept a solution only below this relative residual.
pub const MAX_RELATIVE_RESIDUAL: f64 = 1e-8;

fn check_inputs(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(), RiccatiError> {
    let n = a.nrows();
    if n == 0 || a.ncols() != n {
        return Err(RiccatiError::Dimension(format!(
            "A is {}x{}, expected square and non-empty",
            a.nrows(),
            a.ncols()
        )));
    }
    if b.nrows() != n || b.ncols() == 0 {
        return Err(RiccatiError::Dimension(format!(
            "B is {}x{}, expected {n}xm with m > 0",
            b.nrows(),
            b.ncols()
        )));
    }
    let m = b.ncols();
    if q.nrows() != n || q.ncols() != n {
        return Err(RiccatiError::Dimension(format!(
            "Q is {}x{}, expected {n}x{n}",
            q.nrows(),
            q.ncols()
        )));
    }
    if r.nrows() != m || r.ncols() != m {
        return Err(RiccatiError::Dimension(format!(
            "R is {}x{}, expected {m}x{m}",
            r.nrows(),
            r.ncols()
        )));
    }
    for (name, mat) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        if mat.iter().any(|v| !v.is_finite()) {
            return Err(RiccatiError::NonFinite(name));
        }
    }
    let sym_tol = |m: &DMatrix<f64>| 1e-10 * (1.0 + m.amax());
    if (r - r.transpose()).amax() > sym_tol(r) || r.clone().cholesky().is_none() {
        return Err(RiccatiError::RNotPositiveDefinite);
    }
    if (q - q.transpose()).amax() > sym_tol(q) {
        return Err(RiccatiError::QNotPositiveSemidefinite);
    }
    let qs = symmetrize(q);
    let min_eig = qs.symmetric_eigenvalues().min();
    if min_eig < -1e-10 * (1.0 + q.amax()) {
        return Err(RiccatiError::QNotPositiveSemidefinite);
    }
    Ok(())
}

fn symmetrize(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

fn inverse(m: &DMatrix<f64>, what: &'static str) -> Result<DMatrix<f64>, RiccatiError> {
    let inv = m
        .clone()
        .lu()
        .try_inverse()
        .ok_or(RiccatiError::Singular(what))?;
    if inv.iter().any(|v| !v.is_finite()) {
        return Err(RiccatiError::Singular(what));
    }
    Ok(inv)
}

/// Solve `AᵀX + XA = −C` for `X` (continuous Lyapunov equation) by the Kronecker form.
/// Small systems only (n ≤ ~12): the linear system has n² unknowns.
pub fn solve_lyapunov(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<DMatrix<f64>, RiccatiError> {
    let n = a.nrows();
    if a.ncols() != n || c.nrows() != n || c.ncols() != n {
        return Err(RiccatiError::Dimension(
            "Lyapunov: A and C must be n x n".into(),
        ));
    }
    let nn = n * n;
    // vec(AᵀX + XA) = (I ⊗ Aᵀ + Aᵀ ⊗ I) vec(X), column-major vec.
    let mut m = DMatrix::<f64>::zeros(nn, nn);
    for j in 0..n {
        for i in 0..n {
            let row = j * n + i; // entry (i, j) of the result
            // (AᵀX)_{ij} = Σ_k A_{ki} X_{kj}
            for k in 0..n {
                m[(row, j * n + k)] += a[(k, i)];
            }
            // (XA)_{ij} = Σ_k X_{ik} A_{kj}
            for k in 0..n {
                m[(row, k * n + i)] += a[(k, j)];
            }
        }
    }
    let rhs = DVector::from_iterator(nn, c.iter().map(|v| -v));
    let sol = m
        .lu()
        .solve(&rhs)
        .ok_or(RiccatiError::Singular("Lyapunov equation"))?;
    let x = DMatrix::from_column_slice(n, n, sol.as_slice());
    Ok(symmetrize(&x))
}

/// Residual of the continuous ARE, relative to the size of its terms.
pub fn care_relative_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> f64 {
    let Some(r_inv) = r.clone().try_inverse() else {
        return f64::INFINITY;
    };
    let g = b * r_inv * b.transpose();
    let res = a.transpose() * x + x * a - x * &g * x + q;
    let scale = q.norm() + 2.0 * a.norm() * x.norm() + x.norm() * x.norm() * g.norm();
    res.norm() / scale.max(f64::MIN_POSITIVE)
}

/// Residual of the discrete ARE, relative to the size of its terms.
pub fn dare_relative_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> f64 {
    let s = r + b.transpose() * x * b;
    let Some(s_inv) = s.try_inverse() else {
        return f64::INFINITY;
    };
    let atxb = a.transpose() * x * b;
    let res = a.transpose() * x * a - &atxb * s_inv * atxb.transpose() + q - x;
    let scale = x.norm() + q.norm() + a.norm() * a.norm() * x.norm();
    res.norm() / scale.max(f64::MIN_POSITIVE)
}

fn spectral_abscissa(m: &DMatrix<f64>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// Solve the continuous-time algebraic Riccati equation `AᵀX + XA − XBR⁻¹BᵀX + Q = 0`
/// for its stabilising solution and the LQR gain `K = R⁻¹BᵀX` (thesis §3.3.1, (3.21)–(3.22)).
pub fn solve_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<RiccatiSolution, RiccatiError> {
    check_inputs(a, b, q, r)?;
    let n = a.nrows();
    let q = symmetrize(q);
    let r = symmetrize(r);
    let r_inv = inverse(&r, "R")?;
    let g = symmetrize(&(b * &r_inv * b.transpose()));

    // Hamiltonian.
    let mut z = DMatrix::<f64>::zeros(2 * n, 2 * n);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(&(-&g));
    z.view_mut((n, 0), (n, n)).copy_from(&(-&q));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));

    // Matrix sign function by the determinant-scaled Newton iteration.
    const MAX_ITER: usize = 100;
    let mut iterations = 0;
    let mut converged = false;
    for it in 0..MAX_ITER {
        iterations = it + 1;
        let lu = z.clone().lu();
        let det = lu.determinant();
        if !det.is_finite() || det == 0.0 {
            return Err(RiccatiError::Singular("sign-function iteration"));
        }
        let inv = lu
            .try_inverse()
            .ok_or(RiccatiError::Singular("sign-function iteration"))?;
        let c = det.abs().powf(1.0 / (2 * n) as f64);
        let z_next = (&z / c + inv * c) * 0.5;
        let delta = (&z_next - &z).norm();
        let size = z_next.norm();
        z = z_next;
        if z.iter().any(|v| !v.is_finite()) {
            return Err(RiccatiError::Singular("sign-function iteration"));
        }
        if delta <= 1e-13 * size {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(RiccatiError::NoConvergence(
            "matrix sign function",
            MAX_ITER,
        ));
    }
    // [S12; S22 + I] X = −[S11 + I; S21]
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&z.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(z.view((n, n), (n, n)) + DMatrix::<f64>::identity(n, n)));
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(z.view((0, 0), (n, n)) + DMatrix::<f64>::identity(n, n))));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-z.view((n, 0), (n, n))));
    let x = lhs
        .svd(true, true)
        .solve(&rhs, 1e-14)
        .map_err(|_| RiccatiError::Singular("sign-function subspace solve"))?;
    let mut x = symmetrize(&x);

    // Newton–Kleinman polishing.
    for _ in 0..3 {
        let k = &r_inv * b.transpose() * &x;
        let acl = a - b * &k;
        if spectral_abscissa(&acl) >= 0.0 {
            break;
        }
        let c = &q + k.transpose() * &r * &k;
        let x_new = solve_lyapunov(&acl, &c)?;
        let improved = care_relative_residual(a, b, &q, &r, &x_new)
            <= care_relative_residual(a, b, &q, &r, &x);
        if improved {
            x = x_new;
        } else {
            break;
        }
    }

    let k = &r_inv * b.transpose() * &x;
    let relative_residual = care_relative_residual(a, b, &q, &r, &x);
    if relative_residual.is_nan() || relative_residual > MAX_RELATIVE_RESIDUAL {
        return Err(RiccatiError::Rejected(format!(
            "relative residual {relative_residual:e} above {MAX_RELATIVE_RESIDUAL:e}"
        )));
    }
    let abscissa = spectral_abscissa(&(a - b * &k));
    if abscissa.is_nan() || abscissa >= 0.0 {
        return Err(RiccatiError::Rejected(format!(
            "closed loop A - BK not stable (max Re λ = {abscissa:e})"
        )));
    }
    let min_eig = x.symmetric_eigenvalues().min();
    if min_eig < -1e-8 * (1.0 + x.amax()) {
        return Err(RiccatiError::Rejected(format!(
            "X not positive semidefinite (min eigenvalue {min_eig:e})"
        )));
    }
    Ok(RiccatiSolution {
        x,
        k,
        relative_residual,
        iterations,
    })
}

/// Solve the discrete-time algebraic Riccati equation
/// `X = AᵀXA − AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q` for its stabilising solution and the discrete LQR gain
/// `K = (R + BᵀXB)⁻¹BᵀXA` (`u_k = −K x_k`).
pub fn solve_dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<RiccatiSolution, RiccatiError> {
    check_inputs(a, b, q, r)?;
    let n = a.nrows();
    let q = symmetrize(q);
    let r = symmetrize(r);
    let r_inv = inverse(&r, "R")?;
    let eye = DMatrix::<f64>::identity(n, n);

    let mut ak = a.clone();
    let mut gk = symmetrize(&(b * &r_inv * b.transpose()));
    let mut hk = q.clone();
    const MAX_ITER: usize = 60;
    let mut iterations = 0;
    let mut converged = false;
    for it in 0..MAX_ITER {
        iterations = it + 1;
        let w = &eye + &gk * &hk;
        let w_lu = w.lu();
        // W⁻¹A_k and W⁻¹G_k
        let w_inv_a = w_lu
            .solve(&ak)
            .ok_or(RiccatiError::Singular("doubling iteration"))?;
        let w_inv_g = w_lu
            .solve(&gk)
            .ok_or(RiccatiError::Singular("doubling iteration"))?;
        let a_next = &ak * &w_inv_a;
        let g_next = symmetrize(&(&gk + &ak * &w_inv_g * ak.transpose()));
        // H_{k+1} = H_k + A_kᵀ H_k (I + G_k H_k)⁻¹ A_k
        let h_next = symmetrize(&(&hk + ak.transpose() * &hk * &w_inv_a));
        let delta = (&h_next - &hk).norm();
        let size = h_next.norm();
        ak = a_next;
        gk = g_next;
        hk = h_next;
        if hk.iter().any(|v| !v.is_finite()) {
            return Err(RiccatiError::Singular("doubling iteration"));
        }
        if delta <= 1e-13 * size.max(1.0) {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(RiccatiError::NoConvergence("structured doubling", MAX_ITER));
    }
    let mut x = hk;

    // Hewer (discrete Newton) polishing: X = Aclᵀ X Acl + Q + KᵀRK by a Stein solve.
    for _ in 0..2 {
        let s = &r + b.transpose() * &x * b;
        let Some(s_inv) = s.try_inverse() else { break };
        let k = s_inv * b.transpose() * &x * a;
        let acl = a - b * &k;
        if spectral_radius(&acl) >= 1.0 {
            break;
        }
        let c = &q + k.transpose() * &r * &k;
        let Ok(x_new) = solve_stein(&acl, &c) else {
            break;
        };
        if dare_relative_residual(a, b, &q, &r, &x_new) <= dare_relative_residual(a, b, &q, &r, &x)
        {
            x = x_new;
        } else {
            break;
        }
    }

    let s = &r + b.transpose() * &x * b;
    let s_inv = inverse(&s, "R + BᵀXB")?;
    let k = s_inv * b.transpose() * &x * a;
    let relative_residual = dare_relative_residual(a, b, &q, &r, &x);
    if relative_residual.is_nan() || relative_residual > MAX_RELATIVE_RESIDUAL {
        return Err(RiccatiError::Rejected(format!(
            "relative residual {relative_residual:e} above {MAX_RELATIVE_RESIDUAL:e}"
        )));
    }
    let rho = spectral_radius(&(a - b * &k));
    if rho.is_nan() || rho >= 1.0 {
        return Err(RiccatiError::Rejected(format!(
            "closed loop A - BK not Schur stable (spectral radius {rho})"
        )));
    }
    let min_eig = x.symmetric_eigenvalues().min();
    if min_eig < -1e-8 * (1.0 + x.amax()) {
        return Err(RiccatiError::Rejected(format!(
            "X not positive semidefinite (min eigenvalue {min_eig:e})"
        )));
    }
    Ok(RiccatiSolution {
        x,
        k,
        relative_residual,
        iterations,
    })
}

/// Solve the Stein (discrete Lyapunov) equation `X = AᵀXA + C` by the Kronecker form.
pub fn solve_stein(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<DMatrix<f64>, RiccatiError> {
    let n = a.nrows();
    if a.ncols() != n || c.nrows() != n || c.ncols() != n {
        return Err(RiccatiError::Dimension(
            "Stein: A and C must be n x n".into(),
        ));
    }
    let nn = n * n;
    // vec(AᵀXA) = (Aᵀ ⊗ Aᵀ) vec(X); solve (I − Aᵀ⊗Aᵀ) vec X = vec C.
    let mut m = DMatrix::<f64>::identity(nn, nn);
    for j in 0..n {
        for i in 0..n {
            let row = j * n + i;
            // (AᵀXA)_{ij} = Σ_{k,l} A_{ki} X_{kl} A_{lj}
            for l in 0..n {
                for k in 0..n {
                    m[(row, l * n + k)] -= a[(k, i)] * a[(l, j)];
                }
            }
        }
    }
    let rhs = DVector::from_column_slice(c.as_slice());
    let sol = m
        .lu()
        .solve(&rhs)
        .ok_or(RiccatiError::Singular("Stein equation"))?;
    Ok(symmetrize(&DMatrix::from_column_slice(
        n,
        n,
        sol.as_slice(),
    )))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn care_scalar_known_answer() {
        // 2aX − b²X²/r + q = 0 → X = r(a + sqrt(a² + b²q/r))/b²
        for &(a, b, q, r) in &[
            (1.0, 1.0, 1.0, 1.0),
            (-2.0, 0.5, 3.0, 0.1),
            (0.0, 2.0, 5.0, 7.0),
        ] {
            let sol = solve_care(
                &DMatrix::from_element(1, 1, a),
                &DMatrix::from_element(1, 1, b),
                &DMatrix::from_element(1, 1, q),
                &DMatrix::from_element(1, 1, r),
            )
            .unwrap();
            let expected: f64 = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
            assert_relative_eq!(sol.x[(0, 0)], expected, max_relative = 1e-10);
            assert!(sol.relative_residual < 1e-12);
        }
    }

    #[test]
    fn care_double_integrator_known_answer() {
        // Classic: A = [0 1; 0 0], B = [0; 1], Q = I, R = 1 → X = [√3 1; 1 √3], K = [1 √3].
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let r = DMatrix::identity(1, 1);
        let sol = solve_care(&a, &b, &q, &r).unwrap();
        let s3 = 3f64.sqrt();
        assert_relative_eq!(sol.x[(0, 0)], s3, epsilon = 1e-10);
        assert_relative_eq!(sol.x[(0, 1)], 1.0, epsilon = 1e-10);
        assert_relative_eq!(sol.x[(1, 1)], s3, epsilon = 1e-10);
        assert_relative_eq!(sol.k[(0, 0)], 1.0, epsilon = 1e-10);
        assert_relative_eq!(sol.k[(0, 1)], s3, epsilon = 1e-10);
    }

    #[test]
    fn dare_scalar_known_answer() {
        // x = a²x − a²b²x²/(r + b²x) + q  ⇔  b²x² + (r − a²r − qb²)x − qr = 0
        for &(a, b, q, r) in &[
            (1.2, 1.0, 1.0, 1.0),
            (0.5, 2.0, 3.0, 0.1),
            (1.0, 0.1, 2.0, 1.0),
        ] {
            let sol = solve_dare(
                &DMatrix::from_element(1, 1, a),
                &DMatrix::from_element(1, 1, b),
                &DMatrix::from_element(1, 1, q),
                &DMatrix::from_element(1, 1, r),
            )
            .unwrap();
            let qa = b * b;
            let qb = r - a * a * r - q * b * b;
            let qc = -q * r;
            let expected = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
            assert_relative_eq!(sol.x[(0, 0)], expected, max_relative = 1e-10);
        }
    }

    #[test]
    fn dare_approaches_care_for_small_steps() {
        // Euler discretisation with Q·dt, R·dt: X_d → X_c as dt → 0.
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 2.0, -0.1]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::from_row_slice(2, 2, &[10.0, 0.0, 0.0, 1.0]);
        let r = DMatrix::identity(1, 1);
        let xc = solve_care(&a, &b, &q, &r).unwrap().x;
        let dt = 1e-4;
        let ad = DMatrix::identity(2, 2) + &a * dt;
        let bd = &b * dt;
        let xd = solve_dare(&ad, &bd, &(&q * dt), &(&r * dt)).unwrap().x;
        assert!((&xd - &xc).norm() / xc.norm() < 1e-3);
    }

    #[test]
    fn rejects_bad_inputs() {
        let a = DMatrix::identity(2, 2);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let r = DMatrix::from_element(1, 1, -1.0);
        assert_eq!(
            solve_care(&a, &b, &q, &r),
            Err(RiccatiError::RNotPositiveDefinite)
        );
        let mut qn = q.clone();
        qn[(0, 0)] = f64::NAN;
        assert_eq!(
            solve_dare(&a, &b, &qn, &DMatrix::identity(1, 1)),
            Err(RiccatiError::NonFinite("Q"))
        );
        // Unstabilisable: first mode unstable and unactuated.
        let res = solve_care(&a, &b, &q, &DMatrix::identity(1, 1));
        assert!(res.is_err(), "{res:?}");
        let res = solve_dare(&(a * 1.5), &b, &q, &DMatrix::identity(1, 1));
        assert!(res.is_err(), "{res:?}");
    }

    #[test]
    fn lyapunov_and_stein_residuals() {
        let a = DMatrix::from_row_slice(3, 3, &[-1.0, 2.0, 0.0, 0.0, -3.0, 1.0, 0.5, 0.0, -2.0]);
        let c = DMatrix::from_row_slice(3, 3, &[2.0, 0.1, 0.0, 0.1, 1.0, 0.2, 0.0, 0.2, 3.0]);
        let x = solve_lyapunov(&a, &c).unwrap();
        assert!((a.transpose() * &x + &x * &a + &c).norm() < 1e-12);
        let ad = &a * 0.2;
        let x = solve_stein(&ad, &c).unwrap();
        assert!((ad.transpose() * &x * &ad + &c - &x).norm() < 1e-12);
    }

    mod prop {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(64))]
            /// Random stabilisable systems (B full column rank, controllable almost surely):
            /// both solvers meet the residual bound and stabilise the loop.
            #[test]
            fn random_systems_solve(entries in proptest::collection::vec(-2.0f64..2.0, 4 * 4 + 4 * 2)) {
                let a = DMatrix::from_row_slice(4, 4, &entries[..16]);
                let b = DMatrix::from_row_slice(4, 2, &entries[16..]);
                let q = DMatrix::identity(4, 4);
                let r = DMatrix::identity(2, 2);
                // Skip nearly uncontrollable draws.
                let mut ctrb = DMatrix::<f64>::zeros(4, 8);
                let mut blk = b.clone();
                for i in 0..4 {
                    ctrb.view_mut((0, 2 * i), (4, 2)).copy_from(&blk);
                    blk = &a * blk;
                }
                let sv = ctrb.singular_values();
                prop_assume!(sv.min() > 1e-2 * sv.max());
                let c = solve_care(&a, &b, &q, &r).unwrap();
                prop_assert!(c.relative_residual < 1e-9);
                let ad = DMatrix::identity(4, 4) + &a * 0.1;
                let bd = &b * 0.1;
                let d = solve_dare(&ad, &bd, &q, &r).unwrap();
                prop_assert!(d.relative_residual < 1e-9);
            }
        }
    }
}
