//! Small dense linear-algebra helpers shared by the set operations.

use nalgebra::{DMatrix, DVector};

/// Relative rank tolerance: singular values below `RANK_TOL · σ_max` count as zero.
pub const RANK_TOL: f64 = 1e-10;

/// Symmetric part `(M + Mᵀ)/2`.
pub fn symmetrize(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// Symmetric square root `U diag(√max(λ,0)) Uᵀ` of a symmetric PSD matrix (thesis Th. 2.3 with
/// the missing `Uᵀ` restored; spec §1).
pub fn sqrtm_psd(q: &DMatrix<f64>) -> DMatrix<f64> {
    let e = symmetrize(q).symmetric_eigen();
    let d = e.eigenvalues.map(|l| l.max(0.0).sqrt());
    &e.eigenvectors * DMatrix::from_diagonal(&d) * e.eigenvectors.transpose()
}

/// Symmetric inverse square root of a symmetric positive definite matrix; `None` if it is
/// singular to working precision.
pub fn inv_sqrtm_pd(q: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let e = symmetrize(q).symmetric_eigen();
    let lmax = e.eigenvalues.iter().cloned().fold(0.0_f64, f64::max);
    if lmax <= 0.0 || e.eigenvalues.iter().any(|&l| l <= RANK_TOL * lmax) {
        return None;
    }
    let d = e.eigenvalues.map(|l| 1.0 / l.sqrt());
    Some(&e.eigenvectors * DMatrix::from_diagonal(&d) * e.eigenvectors.transpose())
}

/// Orthonormal bases of the range of `g` (n×r) and of its orthogonal complement (n×(n−r)).
///
/// The basis `U` is the eigenbasis of `GGᵀ`; the singular values are then recomputed as
/// `σᵢ = ‖uᵢᵀG‖₂`, which is accurate to `ε·σ_max` (the eigenvalues themselves only resolve
/// `σ` to `√ε·σ_max`), and the rank is decided by [`RANK_TOL`] on them. (nalgebra 0.35's SVD
/// was observed to return a factorisation with 10% reconstruction error on a rank-deficient
/// 4×4 matrix, so it is not used here.)
pub fn range_and_complement(g: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = g.nrows();
    if g.ncols() == 0 || g.iter().all(|&v| v == 0.0) {
        return (DMatrix::zeros(n, 0), DMatrix::identity(n, n));
    }
    let e = symmetrize(&(g * g.transpose())).symmetric_eigen();
    let u = e.eigenvectors;
    let ug = u.transpose() * g;
    let sv: Vec<f64> = (0..n).map(|i| ug.row(i).norm()).collect();
    let smax = sv.iter().cloned().fold(0.0_f64, f64::max);
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&a, &b| sv[b].total_cmp(&sv[a]));
    let rank = idx.iter().filter(|&&i| sv[i] > RANK_TOL * smax).count();
    let range = DMatrix::from_fn(n, rank, |i, j| u[(i, idx[j])]);
    let compl = DMatrix::from_fn(n, n - rank, |i, j| u[(i, idx[rank + j])]);
    (range, compl)
}

/// Numerical rank.
pub fn rank(g: &DMatrix<f64>) -> usize {
    range_and_complement(g).0.ncols()
}

/// A unit vector orthogonal to the `k = n−1` columns of `v` (n×(n−1)), or `None` if they are
/// linearly dependent. Computed from the complement of their range.
pub fn normal_of(v: &DMatrix<f64>) -> Option<DVector<f64>> {
    let (range, compl) = range_and_complement(v);
    if range.ncols() + 1 != v.nrows() || compl.ncols() != 1 {
        return None;
    }
    Some(compl.column(0).into_owned())
}

/// Thesis Def. 2.1: per entry the smaller of absolute and relative error, maximised.
pub fn tol(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    assert_eq!(a.shape(), b.shape(), "tol: shapes differ");
    a.iter()
        .zip(b.iter())
        .map(|(&x, &y)| {
            let abs = (x - y).abs();
            let m = x.abs().min(y.abs());
            if m == 0.0 { abs } else { abs.min(abs / m) }
        })
        .fold(0.0, f64::max)
}

/// Row-wise `|M|·1` (accumulated column by column, in storage order).
pub fn abs_row_sums(m: &DMatrix<f64>) -> DVector<f64> {
    abs_row_sums_continued(DVector::zeros(m.nrows()), m)
}

/// [`abs_row_sums`] of `[A, B]` from `abs_row_sums(A)` = `acc`, bit for bit (the same sums in
/// the same order), without building `[A, B]`.
pub fn abs_row_sums_continued(mut acc: DVector<f64>, b: &DMatrix<f64>) -> DVector<f64> {
    let n = b.nrows();
    debug_assert_eq!(acc.len(), n);
    if n > 0 {
        for c in b.as_slice().chunks_exact(n) {
            add_abs(acc.as_mut_slice(), c);
        }
    }
    acc
}

/// `acc += |col|` entry by entry. Generator loops run over slices (`as_slice()` chunks):
/// nalgebra's strided iterators do not vectorize.
pub fn add_abs(acc: &mut [f64], col: &[f64]) {
    for (a, x) in acc.iter_mut().zip(col) {
        *a += x.abs();
    }
}

/// The matrix whose columns are `cols` (each of `n` entries), in order.
pub fn from_columns<'c>(n: usize, cols: impl IntoIterator<Item = &'c [f64]>) -> DMatrix<f64> {
    let mut data = Vec::new();
    for c in cols {
        debug_assert_eq!(c.len(), n);
        data.extend_from_slice(c);
    }
    let count = data.len().checked_div(n).unwrap_or(0);
    DMatrix::from_vec(n, count, data)
}

/// Select columns by index.
pub fn select_columns(m: &DMatrix<f64>, idx: &[usize]) -> DMatrix<f64> {
    // Column-major storage: each column is one contiguous copy (no zero fill first).
    let n = m.nrows();
    let data = m.as_slice();
    let mut out = Vec::with_capacity(n * idx.len());
    for &k in idx {
        out.extend_from_slice(&data[k * n..(k + 1) * n]);
    }
    DMatrix::from_vec(n, idx.len(), out)
}

/// `Lᵀ Q R` using only the rows and columns of `Q` that hold non-zeros (the Hessians of
/// dynamics are mostly sparse: each component depends on few states).
pub fn sandwich(l: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> DMatrix<f64> {
    let rows: Vec<usize> = (0..q.nrows())
        .filter(|&i| q.row(i).iter().any(|&v| v != 0.0))
        .collect();
    let cols: Vec<usize> = (0..q.ncols())
        .filter(|&j| q.column(j).iter().any(|&v| v != 0.0))
        .collect();
    if rows.len() == q.nrows() && cols.len() == q.ncols() {
        return l.transpose() * (q * r);
    }
    let q_sub = DMatrix::from_fn(rows.len(), cols.len(), |a, b| q[(rows[a], cols[b])]);
    l.select_rows(&rows).transpose() * (q_sub * r.select_rows(&cols))
}

/// Horizontal concatenation `[a, b]` (same number of rows).
pub fn hcat(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    assert_eq!(a.nrows(), b.nrows(), "hcat: row counts differ");
    // Column-major storage: `[a, b]` is `a`'s data followed by `b`'s.
    let mut out = Vec::with_capacity(a.len() + b.len());
    out.extend_from_slice(a.as_slice());
    out.extend_from_slice(b.as_slice());
    DMatrix::from_vec(a.nrows(), a.ncols() + b.ncols(), out)
}

/// Block-diagonal `[[a, 0], [0, b]]`.
pub fn blkdiag(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let mut out = DMatrix::zeros(a.nrows() + b.nrows(), a.ncols() + b.ncols());
    out.view_mut((0, 0), a.shape()).copy_from(a);
    out.view_mut((a.nrows(), a.ncols()), b.shape()).copy_from(b);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn column_selection_and_concatenation_by_entry() {
        let a = DMatrix::from_fn(3, 4, |i, j| (10 * i + j) as f64);
        let b = DMatrix::from_fn(3, 2, |i, j| -((10 * i + j) as f64) - 1.0);
        let s = select_columns(&a, &[3, 0, 3]);
        assert_eq!(s.shape(), (3, 3));
        for i in 0..3 {
            assert_eq!(
                [s[(i, 0)], s[(i, 1)], s[(i, 2)]],
                [a[(i, 3)], a[(i, 0)], a[(i, 3)]]
            );
        }
        assert_eq!(select_columns(&a, &[]).shape(), (3, 0));
        let c = hcat(&a, &b);
        assert_eq!(c.shape(), (3, 6));
        for i in 0..3 {
            for j in 0..6 {
                let want = if j < 4 { a[(i, j)] } else { b[(i, j - 4)] };
                assert_eq!(c[(i, j)], want);
            }
        }
        assert_eq!(
            hcat(&DMatrix::zeros(0, 2), &DMatrix::zeros(0, 1)).shape(),
            (0, 3)
        );
    }

    #[test]
    fn sandwich_equals_the_dense_product() {
        let l = DMatrix::from_fn(4, 3, |i, j| (i as f64 + 1.0) * 0.5 - j as f64);
        let r = DMatrix::from_fn(4, 5, |i, j| (i * j) as f64 * 0.25 - 1.0);
        // Non-zeros in rows {0, 2} and columns {1, 3} only; then dense; then zero.
        let mut q = DMatrix::zeros(4, 4);
        q[(0, 1)] = 2.0;
        q[(2, 3)] = -1.5;
        q[(2, 1)] = 0.75;
        for q in [
            q,
            DMatrix::from_fn(4, 4, |i, j| (i + 2 * j) as f64 - 3.5),
            DMatrix::zeros(4, 4),
        ] {
            let dense = l.transpose() * (&q * &r);
            assert_eq!(sandwich(&l, &q, &r).shape(), (3, 5));
            assert!((sandwich(&l, &q, &r) - dense).amax() < 1e-14);
        }
    }

    #[test]
    fn sqrtm_squares_back() {
        let q = DMatrix::from_row_slice(2, 2, &[10.0, 5.0, 5.0, 7.0]);
        let r = sqrtm_psd(&q);
        assert!(tol(&(&r * &r), &q) < 1e-12);
        let ri = inv_sqrtm_pd(&q).unwrap();
        assert!(tol(&(&ri * &q * &ri), &DMatrix::identity(2, 2)) < 1e-12);
        assert!(inv_sqrtm_pd(&DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0])).is_none());
    }

    #[test]
    fn range_of_a_rank_deficient_matrix_is_accurate() {
        // Two parallel columns: rank 3 in R⁴ (the case where nalgebra's SVD failed).
        let g = DMatrix::from_row_slice(
            4,
            4,
            &[
                1.159042186717707,
                -1.7385632800765605,
                1.7969293338438503,
                0.7026218740379018,
                0.49440679093386164,
                -0.7416101864007925,
                0.9525408236963306,
                -1.066357797374598,
                -1.5077583949638425,
                2.261637592445764,
                -0.7657907752308577,
                1.4142567219078894,
                1.601644151493495,
                -2.402466227240242,
                -0.9893980545639538,
                -1.5090340474334103,
            ],
        );
        let (range, compl) = range_and_complement(&g);
        assert_eq!((range.ncols(), compl.ncols()), (3, 1));
        assert!((compl.transpose() * &g).amax() < 1e-14);
        assert!((range.transpose() * &compl).amax() < 1e-14);
    }

    #[test]
    fn rank_and_normal() {
        let g = DMatrix::from_row_slice(3, 2, &[1.0, 2.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(rank(&g), 1);
        let v = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        let nrm = normal_of(&v).unwrap();
        assert!((nrm[2].abs() - 1.0).abs() < 1e-12);
        assert!(normal_of(&g).is_none());
    }
}
