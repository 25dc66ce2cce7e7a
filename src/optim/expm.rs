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

/// Padé coefficients `b₀ … b₁₃` of the degree-13 approximant and its scaling threshold `θ₁₃`
/// (Higham 2005, Table 10.4; Al-Mohy & Higham 2009, Table 6.1).
const PADE13: [f64; 14] = [
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
];
const THETA13: f64 = 5.371920351148152;

/// `e^{At}` and the Fréchet derivatives `L(At, E_k t)` in every direction `E_k`, sharing the
/// scaling, the Padé powers and the LU factor between the directions: Al-Mohy & Higham (2009),
/// "Computing the Fréchet derivative of the matrix exponential", Alg. 6.4, always with the
/// degree-13 approximant. One extra direction costs about 13 + 2s products of `n × n`
/// matrices, where [`exp_frechet`] exponentiates a `2n × 2n` block for each (about 4–8 times
/// more). Falls back to the block formula if `‖At‖₁` is not finite or `q₁₃` is singular.
pub fn exp_frechet_many(
    a: &DMatrix<f64>,
    directions: &[DMatrix<f64>],
    t: f64,
) -> (DMatrix<f64>, Vec<DMatrix<f64>>) {
    let fallback = || {
        let exp = (a * t).exp();
        let ls = directions.iter().map(|e| exp_frechet(a, e, t).1).collect();
        (exp, ls)
    };
    let n = a.nrows();
    let norm = (a * t)
        .column_iter()
        .map(|c| c.abs().sum())
        .fold(0.0, f64::max);
    if !norm.is_finite() {
        return fallback();
    }
    let squarings = if norm > THETA13 {
        (norm / THETA13).log2().ceil().max(0.0) as i32
    } else {
        0
    };
    let scale = t / 2f64.powi(squarings);
    let b = &PADE13;
    let x = a * scale;
    let id = DMatrix::<f64>::identity(n, n);
    let x2 = &x * &x;
    let x4 = &x2 * &x2;
    let x6 = &x2 * &x4;
    let w1 = &x6 * b[13] + &x4 * b[11] + &x2 * b[9];
    let w2 = &x6 * b[7] + &x4 * b[5] + &x2 * b[3] + &id * b[1];
    let z1 = &x6 * b[12] + &x4 * b[10] + &x2 * b[8];
    let z2 = &x6 * b[6] + &x4 * b[4] + &x2 * b[2] + &id * b[0];
    let w = &x6 * &w1 + &w2;
    let u = &x * &w;
    let v = &x6 * &z1 + &z2;
    let q = (&v - &u).lu();
    let Some(r) = q.solve(&(&u + &v)) else {
        return fallback();
    };
    // R, R², R⁴, …: the squaring phase, shared by the directions.
    let mut powers = Vec::with_capacity(squarings as usize + 1);
    powers.push(r);
    for k in 0..squarings as usize {
        let next = &powers[k] * &powers[k];
        powers.push(next);
    }
    let mut out = Vec::with_capacity(directions.len());
    for e in directions {
        let e = e * scale;
        let m2 = &x * &e + &e * &x;
        let m4 = &x2 * &m2 + &m2 * &x2;
        let m6 = &x4 * &m2 + &m4 * &x2;
        let lw1 = &m6 * b[13] + &m4 * b[11] + &m2 * b[9];
        let lw2 = &m6 * b[7] + &m4 * b[5] + &m2 * b[3];
        let lz1 = &m6 * b[12] + &m4 * b[10] + &m2 * b[8];
        let lz2 = &m6 * b[6] + &m4 * b[4] + &m2 * b[2];
        let lw = &x6 * &lw1 + &m6 * &w1 + &lw2;
        let lu = &x * &lw + &e * &w;
        let lv = &x6 * &lz1 + &m6 * &z1 + &lz2;
        // q L = L_p − L_q r with p = V + U, q = V − U.
        let rhs = &lu + &lv + (&lu - &lv) * &powers[0];
        let Some(mut l) = q.solve(&rhs) else {
            return fallback();
        };
        for rk in &powers[..squarings as usize] {
            l = rk * &l + &l * rk;
        }
        out.push(l);
    }
    let exp = powers.pop().expect("R pushed");
    (exp, out)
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
    fn many_direction_frechet_matches_the_block_formula() {
        // Norms from 1e-3 to ~60 (0 to 4 squarings), a non-normal A, several directions.
        let base = m(3, 3, &[-1.0, 4.0, 0.2, 0.3, -2.5, 7.0, -0.1, 0.5, -0.7]);
        let dirs = vec![
            m(3, 3, &[0.3, -1.0, 2.0, 0.1, 0.0, 0.4, -0.2, 0.6, 1.1]),
            m(3, 3, &[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            base.clone(),
        ];
        for t in [1e-4, 0.05, 0.7, 3.0, 6.0] {
            let (exp, ls) = exp_frechet_many(&base, &dirs, t);
            let reference = (&base * t).exp();
            let scale = reference.amax().max(1.0);
            assert!((&exp - &reference).amax() < 1e-12 * scale, "t = {t}");
            for (e, l) in dirs.iter().zip(&ls) {
                let (_, block) = exp_frechet(&base, e, t);
                let lscale = block.amax().max(1.0);
                assert!((l - &block).amax() < 1e-11 * lscale, "t = {t}");
            }
        }
        // E = A commutes with A: L = t A e^{At}.
        let (exp, ls) = exp_frechet_many(&base, &dirs[2..], 0.7);
        let closed = &base * &exp * 0.7;
        assert!((&ls[0] - &closed).amax() < 1e-11 * closed.amax());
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
