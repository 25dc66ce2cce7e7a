//! Matrix-exponential integrals for exact discretization (Van Loan 1978, "Computing integrals
//! involving the matrix exponential"). `e^{M}` is nalgebra's Padé scaling-and-squaring (its
//! rounding is not enclosed; these are used for optimization models, not for sound sets).

use nalgebra::DMatrix;

/// `(e^{At}, ∫₀ᵗ e^{As} ds B)` from `exp([[A, B], [0, 0]] t)`: the exact discretization of
/// `ẋ = Ax + Bu` with `u` constant over `[0, t]`.
pub fn discretize(a: &DMatrix<f64>, b: &DMatrix<f64>, t: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = b.shape();
    let mut blk = DMatrix::zeros(n + m, n + m);
    blk.view_mut((0, 0), (n, n)).copy_from(&(a * t));
    blk.view_mut((0, n), (n, m)).copy_from(&(b * t));
    let e = blk.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

/// `(e^{At}, L)` with `L = d/dε e^{(A+εE)t}|₀ = ∫₀ᵗ e^{A(t−s)} E e^{As} ds`, the top-right block
/// of `exp([[A, E], [0, A]] t)`.
pub fn exp_frechet(a: &DMatrix<f64>, e: &DMatrix<f64>, t: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let mut blk = DMatrix::zeros(2 * n, 2 * n);
    blk.view_mut((0, 0), (n, n)).copy_from(&(a * t));
    blk.view_mut((0, n), (n, n)).copy_from(&(e * t));
    blk.view_mut((n, n), (n, n)).copy_from(&(a * t));
    let x = blk.exp();
    (
        x.view((0, 0), (n, n)).into_owned(),
        x.view((0, n), (n, n)).into_owned(),
    )
}

/// Directional derivatives of `(Φ, Γ) = discretize(A, B, t)` in the direction `(dA, dB)`:
/// the Fréchet derivative of the block exponential in direction `[[dA, dB], [0, 0]]`.
pub fn discretize_derivative(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    da: &DMatrix<f64>,
    db: &DMatrix<f64>,
    t: f64,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = b.shape();
    let mut blk = DMatrix::zeros(n + m, n + m);
    blk.view_mut((0, 0), (n, n)).copy_from(a);
    blk.view_mut((0, n), (n, m)).copy_from(b);
    let mut dir = DMatrix::zeros(n + m, n + m);
    dir.view_mut((0, 0), (n, n)).copy_from(da);
    dir.view_mut((0, n), (n, m)).copy_from(db);
    let (_, l) = exp_frechet(&blk, &dir, t);
    (
        l.view((0, 0), (n, n)).into_owned(),
        l.view((0, n), (n, m)).into_owned(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(r: usize, c: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(r, c, v)
    }

    #[test]
    fn scalar_closed_forms() {
        let (phi, gamma) = discretize(&m(1, 1, &[-2.0]), &m(1, 1, &[3.0]), 0.7);
        assert!((phi[(0, 0)] - (-1.4f64).exp()).abs() < 1e-15);
        assert!((gamma[(0, 0)] - 3.0 * (1.0 - (-1.4f64).exp()) / 2.0).abs() < 1e-15);
        // A = 0: Γ = t B.
        let (_, g0) = discretize(&m(1, 1, &[0.0]), &m(1, 1, &[2.0]), 0.5);
        assert!((g0[(0, 0)] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn double_integrator_discretization() {
        // Φ = [[1, t], [0, 1]], Γ = [t²/2, t].
        let (phi, gamma) = discretize(&m(2, 2, &[0.0, 1.0, 0.0, 0.0]), &m(2, 1, &[0.0, 1.0]), 0.3);
        assert!((phi - m(2, 2, &[1.0, 0.3, 0.0, 1.0])).amax() < 1e-15);
        assert!((gamma - m(2, 1, &[0.045, 0.3])).amax() < 1e-15);
    }

    #[test]
    fn frechet_derivative_matches_commuting_case_and_differences() {
        // E = A commutes: L = t A e^{At}.
        let a = m(2, 2, &[-1.0, 2.0, 0.5, -3.0]);
        let t = 0.4;
        let (ea, l) = exp_frechet(&a, &a, t);
        assert!((&l - &a * &ea * t).amax() < 1e-13);
        // General direction against central differences.
        let e = m(2, 2, &[0.3, -1.0, 2.0, 0.1]);
        let h = 1e-6;
        let fd = (((&a + &e * h) * t).exp() - ((&a - &e * h) * t).exp()) / (2.0 * h);
        let (_, l) = exp_frechet(&a, &e, t);
        assert!((&l - fd).amax() < 1e-8);
        // The discretization derivative likewise.
        let b = m(2, 1, &[1.0, -0.5]);
        let db = m(2, 1, &[0.2, 0.7]);
        let (dphi, dgamma) = discretize_derivative(&a, &b, &e, &db, t);
        let (pp, gp) = discretize(&(&a + &e * h), &(&b + &db * h), t);
        let (pm, gm) = discretize(&(&a - &e * h), &(&b - &db * h), t);
        assert!((dphi - (pp - pm) / (2.0 * h)).amax() < 1e-8);
        assert!((dgamma - (gp - gm) / (2.0 * h)).amax() < 1e-8);
    }
}
