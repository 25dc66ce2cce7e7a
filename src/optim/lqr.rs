//! LQR: the continuous algebraic Riccati equation (thesis (2.25))
//! `AᵀX + XA − XBR⁻¹BᵀX + Q = 0`, `K = −R⁻¹BᵀX`, and the first and second derivatives of `K`
//! with respect to parameters of `A, B, Q, R` (thesis Lemma 6.1, App. A.3; feedback spec §2.2,
//! §2.3, per-parameter forms).
//!
//! CARE recipe (feedback spec §2.2): the stable invariant subspace of the Hamiltonian from the
//! matrix sign function (scaled Newton iteration, determinant scaling), a least-squares solve
//! for X, two Newton–Kleinman refinement steps, then validation: relative residual ≤ 1e-10,
//! X positive definite, A + BK Hurwitz. Lyapunov equations `A_clᵀY + YA_cl + C = 0` are solved
//! through the LU factors of the Kronecker sum for n ≤ 10 (reused for every right-hand side)
//! and by the sign-function iteration on `[[A_clᵀ, C], [0, −A_cl]]` above.

use nalgebra::{DMatrix, DVector};

/// Why no stabilizing LQR gain was returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LqrError {
    #[error("dimension mismatch: {0}")]
    Dimension(String),
    #[error("non-finite entries in {0}")]
    NonFinite(&'static str),
    #[error("R is not symmetric positive definite")]
    RNotPositiveDefinite,
    #[error("Q is not symmetric positive semidefinite")]
    QNotPositiveSemidefinite,
    /// rank[B, AB, …, A^{n−1}B] < n (thesis Cor. 2.1).
    #[error("(A, B) is not controllable: controllability rank {rank} < {n}")]
    NotControllable { rank: usize, n: usize },
    #[error(
        "matrix sign iteration did not converge in {0} iterations (eigenvalues on or near the imaginary axis: (A, B) not stabilizable or (Q, A) not detectable)"
    )]
    SignNotConverged(usize),
    #[error("singular matrix in {0}")]
    Singular(&'static str),
    #[error("CARE residual {0:.2e} above 1e-10 (relative)")]
    Residual(f64),
    #[error("the solution is not stabilizing: max Re λ(A+BK) = {0:.3e}")]
    NotStabilizing(f64),
}

/// A stabilizing CARE solution.
#[derive(Debug, Clone, PartialEq)]
pub struct Lqr {
    /// `K = −R⁻¹BᵀX` (u = K x).
    pub k: DMatrix<f64>,
    pub x: DMatrix<f64>,
    /// `A + BK`.
    pub a_cl: DMatrix<f64>,
    /// `‖AᵀX + XA − XBR⁻¹BᵀX + Q‖_F` divided by the sum of the terms' norms.
    pub residual: f64,
    pub sign_iterations: usize,
}

fn check_finite(name: &'static str, m: &DMatrix<f64>) -> Result<(), LqrError> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(LqrError::NonFinite(name))
    }
}

/// Dimension of the controllable subspace of `(A, B)`: an orthonormal basis of
/// `span[B, AB, …]` grown by Gram–Schmidt with re-orthogonalization (the staircase idea; far
/// better conditioned than the rank of the Krylov matrix). A new direction counts when its
/// component orthogonal to the basis exceeds `1e-10` times the norm of its image (`‖A‖·1` or
/// `‖B‖`).
pub fn controllability_rank(a: &DMatrix<f64>, b: &DMatrix<f64>) -> usize {
    let n = a.nrows();
    let mut basis: Vec<DVector<f64>> = Vec::new();
    let add = |basis: &mut Vec<DVector<f64>>, v: DVector<f64>, scale: f64| -> Option<usize> {
        let mut w = v;
        for _ in 0..2 {
            for q in basis.iter() {
                let c = q.dot(&w);
                w -= q * c;
            }
        }
        let nw = w.norm();
        if nw > 1e-10 * scale && basis.len() < n {
            basis.push(w / nw);
            Some(basis.len() - 1)
        } else {
            None
        }
    };
    let b_scale = b.norm().max(1e-300);
    let mut frontier: Vec<usize> = Vec::new();
    for j in 0..b.ncols() {
        if let Some(k) = add(&mut basis, b.column(j).into_owned(), b_scale) {
            frontier.push(k);
        }
    }
    let a_scale = a.norm().max(1e-300);
    while !frontier.is_empty() && basis.len() < n {
        let mut next = Vec::new();
        for &k in &frontier {
            let v = a * &basis[k];
            if let Some(idx) = add(&mut basis, v, a_scale) {
                next.push(idx);
            }
        }
        frontier = next;
    }
    basis.len()
}

/// A Lyapunov solver for `A_clᵀY + YA_cl + C = 0` with one `A_cl` and many `C`.
pub struct Lyapunov {
    a: DMatrix<f64>,
    lu: Option<nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>>,
}

/// Largest n solved through the n²×n² Kronecker sum.
pub const KRONECKER_MAX_N: usize = 10;

impl Lyapunov {
    pub fn new(a_cl: &DMatrix<f64>) -> Result<Lyapunov, LqrError> {
        let n = a_cl.nrows();
        let lu = if n <= KRONECKER_MAX_N {
            // vec(AᵀY + YA) = (I ⊗ Aᵀ + Aᵀ ⊗ I) vec(Y) (column-major vec).
            let eye = DMatrix::<f64>::identity(n, n);
            let at = a_cl.transpose();
            let m = eye.kronecker(&at) + at.kronecker(&eye);
            let lu = m.lu();
            if !lu.is_invertible() {
                return Err(LqrError::Singular("Lyapunov operator"));
            }
            Some(lu)
        } else {
            None
        };
        Ok(Lyapunov {
            a: a_cl.clone(),
            lu,
        })
    }

    pub fn solve(&self, c: &DMatrix<f64>) -> Result<DMatrix<f64>, LqrError> {
        let n = self.a.nrows();
        let y = match &self.lu {
            Some(lu) => {
                let rhs = DVector::from_iterator(n * n, c.iter().map(|v| -v));
                let v = lu
                    .solve(&rhs)
                    .ok_or(LqrError::Singular("Lyapunov operator"))?;
                DMatrix::from_column_slice(n, n, v.as_slice())
            }
            None => lyapunov_sign(&self.a, c)?,
        };
        Ok((&y + y.transpose()) * 0.5)
    }
}

/// `(M⁻¹, |det M|^{1/k})` for the k×k matrix `M` from one LU factorization: the inverse and
/// the determinant scaling of a Newton step of the matrix sign function (Byers).
fn inverse_and_det_scale(m: &DMatrix<f64>) -> Option<(DMatrix<f64>, f64)> {
    let lu = m.clone().lu();
    let logdet: f64 = lu.u().diagonal().iter().map(|v| v.abs().ln()).sum();
    let scale = (logdet / m.nrows() as f64).exp();
    if !scale.is_finite() || scale == 0.0 {
        return None;
    }
    Some((lu.try_inverse()?, scale))
}

/// `AᵀY + YA + C = 0` for Hurwitz `A` by the sign function of `[[Aᵀ, C], [0, −A]]`, whose
/// top-right block converges to `2Y` (Roberts 1971).
fn lyapunov_sign(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<DMatrix<f64>, LqrError> {
    let mut e = a.transpose();
    let mut cc = c.clone();
    for _ in 0..100 {
        let (e_inv, s) = inverse_and_det_scale(&e).ok_or(LqrError::Singular("Lyapunov sign"))?;
        let e_next = (&e / s + &e_inv * s) * 0.5;
        cc = (&cc / s + &e_inv * &cc * e_inv.transpose() * s) * 0.5;
        let diff = (&e_next - &e).abs().sum();
        e = e_next;
        if diff <= 1e-13 * e.abs().sum() {
            return Ok(cc * 0.5);
        }
    }
    Err(LqrError::SignNotConverged(100))
}

/// Solves the CARE for the stabilizing `X` and `K = −R⁻¹BᵀX`.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Lqr, LqrError> {
    let n = a.nrows();
    let m = b.ncols();
    if a.ncols() != n || b.nrows() != n || q.shape() != (n, n) || r.shape() != (m, m) || n == 0 {
        return Err(LqrError::Dimension(format!(
            "A {:?}, B {:?}, Q {:?}, R {:?}",
            a.shape(),
            b.shape(),
            q.shape(),
            r.shape()
        )));
    }
    for (name, mat) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        check_finite(name, mat)?;
    }
    let sym_tol = |mat: &DMatrix<f64>| 1e-12 * (1.0 + mat.abs().max());
    if (r - r.transpose()).abs().max() > sym_tol(r) {
        return Err(LqrError::RNotPositiveDefinite);
    }
    let r_chol = r.clone().cholesky().ok_or(LqrError::RNotPositiveDefinite)?;
    if (q - q.transpose()).abs().max() > sym_tol(q)
        || q.clone().symmetric_eigen().eigenvalues.min() < -1e-12 * (1.0 + q.abs().max())
    {
        return Err(LqrError::QNotPositiveSemidefinite);
    }
    let rank = controllability_rank(a, b);
    if rank < n {
        return Err(LqrError::NotControllable { rank, n });
    }
    // G = B R⁻¹ Bᵀ, Hamiltonian H = [[A, −G], [−Q, −Aᵀ]].
    let r_inv_bt = r_chol.solve(&b.transpose());
    let g = b * &r_inv_bt;
    let mut h = DMatrix::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-&g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let mut z = h;
    let mut iterations = 0;
    let mut converged = false;
    for it in 1..=100 {
        iterations = it;
        let (z_inv, c) = inverse_and_det_scale(&z).ok_or(LqrError::SignNotConverged(iterations))?;
        let next = (&z / c + &z_inv * c) * 0.5;
        let diff = (&next - &z).abs().sum();
        z = next;
        if diff <= 1e-12 * z.abs().sum() {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(LqrError::SignNotConverged(iterations));
    }
    // [W12; W22 + I] X = −[W11 + I; W21].
    let eye = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&z.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(z.view((n, n), (n, n)) + &eye));
    let mut rhs = DMatrix::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(z.view((0, 0), (n, n)) + &eye)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-z.view((n, 0), (n, n))));
    let normal = lhs.transpose() * &lhs;
    let x = normal
        .lu()
        .solve(&(lhs.transpose() * rhs))
        .ok_or(LqrError::Singular("stable-subspace least squares"))?;
    let mut x = (&x + x.transpose()) * 0.5;
    // Newton–Kleinman refinement.
    for _ in 0..2 {
        let k = -r_chol.solve(&(b.transpose() * &x));
        let a_k = a + b * &k;
        if max_real_eigenvalue(&a_k) >= 0.0 {
            break;
        }
        let c = q + k.transpose() * r * &k;
        x = Lyapunov::new(&a_k)?.solve(&c)?;
    }
    let k = -r_chol.solve(&(b.transpose() * &x));
    let a_cl = a + b * &k;
    let at_x = a.transpose() * &x;
    let xgx = &x * &g * &x;
    let res = &at_x + at_x.transpose() - &xgx + q;
    let denom = 2.0 * at_x.norm() + xgx.norm() + q.norm();
    let residual = res.norm() / denom.max(1e-300);
    if residual.is_nan() || residual > 1e-10 {
        return Err(LqrError::Residual(residual));
    }
    let lambda = max_real_eigenvalue(&a_cl);
    if lambda >= 0.0 {
        return Err(LqrError::NotStabilizing(lambda));
    }
    if x.clone().cholesky().is_none() {
        return Err(LqrError::NotStabilizing(lambda));
    }
    Ok(Lqr {
        k,
        x,
        a_cl,
        residual,
        sign_iterations: iterations,
    })
}

fn max_real_eigenvalue(a: &DMatrix<f64>) -> f64 {
    a.complex_eigenvalues()
        .iter()
        .map(|c| c.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Derivatives of `A, B, Q, R` with respect to parameters `z_1 … z_p`.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterDerivatives {
    /// `∂A/∂z_a`, `∂B/∂z_a`, `∂Q/∂z_a`, `∂R/∂z_a`, one entry per parameter.
    pub a: Vec<DMatrix<f64>>,
    pub b: Vec<DMatrix<f64>>,
    pub q: Vec<DMatrix<f64>>,
    pub r: Vec<DMatrix<f64>>,
    /// Second derivatives `[a][b]` of `A` and `B` (empty = zero); `Q`, `R` enter affinely in
    /// the synthesis algorithms, their second derivatives likewise (empty = zero).
    pub a2: Vec<Vec<DMatrix<f64>>>,
    pub b2: Vec<Vec<DMatrix<f64>>>,
    pub q2: Vec<Vec<DMatrix<f64>>>,
    pub r2: Vec<Vec<DMatrix<f64>>>,
}

impl ParameterDerivatives {
    /// `p` parameters with all first derivatives zero (fill in the ones that matter).
    pub fn zeros(n: usize, m: usize, p: usize) -> ParameterDerivatives {
        ParameterDerivatives {
            a: vec![DMatrix::zeros(n, n); p],
            b: vec![DMatrix::zeros(n, m); p],
            q: vec![DMatrix::zeros(n, n); p],
            r: vec![DMatrix::zeros(m, m); p],
            a2: Vec::new(),
            b2: Vec::new(),
            q2: Vec::new(),
            r2: Vec::new(),
        }
    }
    fn count(&self) -> usize {
        self.a.len()
    }
}

/// `∂K/∂z_a` (and `∂X/∂z_a`), and with `second_order` the Hessians `∂²K/∂z_a∂z_b`.
#[derive(Debug, Clone, PartialEq)]
pub struct GainDerivatives {
    pub dk: Vec<DMatrix<f64>>,
    pub dx: Vec<DMatrix<f64>>,
    /// `d2k[a][b]` (symmetric in a, b); empty unless requested.
    pub d2k: Vec<Vec<DMatrix<f64>>>,
}

fn second(v: &[Vec<DMatrix<f64>>], a: usize, b: usize) -> Option<&DMatrix<f64>> {
    v.get(a).and_then(|row| row.get(b))
}

/// Derivatives of the gain at a CARE solution (feedback spec §2.3, per-parameter forms of
/// Prop. A.3 and A.4).
pub fn gain_derivatives(
    lqr: &Lqr,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    d: &ParameterDerivatives,
    second_order: bool,
) -> Result<GainDerivatives, LqrError> {
    let p = d.count();
    let (n, m) = b.shape();
    if d.b.len() != p || d.q.len() != p || d.r.len() != p {
        return Err(LqrError::Dimension(
            "parameter derivative lists differ in length".into(),
        ));
    }
    for a in 0..p {
        if d.a[a].shape() != (n, n)
            || d.b[a].shape() != (n, m)
            || d.q[a].shape() != (n, n)
            || d.r[a].shape() != (m, m)
        {
            return Err(LqrError::Dimension(format!(
                "derivatives of parameter {a} have wrong shapes"
            )));
        }
    }
    let r_chol = r.clone().cholesky().ok_or(LqrError::RNotPositiveDefinite)?;
    let (x, k) = (&lqr.x, &lqr.k);
    let lyap = Lyapunov::new(&lqr.a_cl)?;
    let mut dx = Vec::with_capacity(p);
    let mut dk = Vec::with_capacity(p);
    for a in 0..p {
        let (aa, ba, qa, ra) = (&d.a[a], &d.b[a], &d.q[a], &d.r[a]);
        let xba_k = x * ba * k;
        let n_a =
            aa.transpose() * x + x * aa + &xba_k + xba_k.transpose() + k.transpose() * ra * k + qa;
        let x_a = lyap.solve(&n_a)?;
        let k_a = -r_chol.solve(&(ra * k + ba.transpose() * x + b.transpose() * &x_a));
        dx.push(x_a);
        dk.push(k_a);
    }
    let mut d2k = Vec::new();
    if second_order {
        let zero_nn = DMatrix::<f64>::zeros(n, n);
        let zero_nm = DMatrix::<f64>::zeros(n, m);
        let zero_mm = DMatrix::<f64>::zeros(m, m);
        d2k = vec![vec![DMatrix::zeros(m, n); p]; p];
        for ia in 0..p {
            for ib in ia..p {
                let (aa, ba, ra) = (&d.a[ia], &d.b[ia], &d.r[ia]);
                let (ab, bb, rb) = (&d.a[ib], &d.b[ib], &d.r[ib]);
                let (xa, xb) = (&dx[ia], &dx[ib]);
                let (ka, kb) = (&dk[ia], &dk[ib]);
                let aab = second(&d.a2, ia, ib).unwrap_or(&zero_nn);
                let bab = second(&d.b2, ia, ib).unwrap_or(&zero_nm);
                let qab = second(&d.q2, ia, ib).unwrap_or(&zero_nn);
                let rab = second(&d.r2, ia, ib).unwrap_or(&zero_mm);
                let acl_b = ab + bb * k + b * kb;
                let sym = |mm: DMatrix<f64>| &mm + mm.transpose();
                // ∂_b of (A_clᵀX_a + X_aA_cl + N_a) = 0.
                let c_ab = acl_b.transpose() * xa
                    + xa * &acl_b
                    + sym(x * aab)
                    + sym(xb * aa)
                    + sym(xb * ba * k)
                    + sym(x * bab * k)
                    + sym(x * ba * kb)
                    + sym(kb.transpose() * ra * k)
                    + k.transpose() * rab * k
                    + qab;
                let x_ab = lyap.solve(&c_ab)?;
                let k_ab = -r_chol.solve(
                    &(rab * k
                        + ra * kb
                        + rb * ka
                        + bab.transpose() * x
                        + ba.transpose() * xb
                        + bb.transpose() * xa
                        + b.transpose() * &x_ab),
                );
                d2k[ia][ib] = k_ab.clone();
                d2k[ib][ia] = k_ab;
            }
        }
    }
    Ok(GainDerivatives { dk, dx, d2k })
}
