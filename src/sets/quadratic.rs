//! Sums of quadratic maps of zonotopes, reduced on the fly.
//!
//! The dynamic abstraction error of conservative polynomialization (thesis (2.47)) is
//! `½ sq(Z_δ, Z_Δ, H) ⊕ ½ sq(Z_Δ, Z_δ, H) ⊕ ½ sq(Z_Δ, H)`, reduced right away; the first two
//! terms are evaluated together with shared factors ([`QuadTerm::MixedSum`]). With `m`
//! generators per factor the unreduced sum has ≈ `1.5 m²` generators in `n` dimensions
//! (n = 66, m = 660 for 32 tanks in the closed loop: ≈ 340 MB), while the reduced result has
//! `n · order`. [`reduced_sum_of_quad_maps`] computes the same result as
//! `⊕ quad_map(…)` followed by [`Zonotope::reduce`] without the intermediate matrix: one pass
//! over the generators for the centre and the reduction metric, a selection, and a second
//! pass that writes the kept generators and sums the removed ones into the box.

use nalgebra::{DMatrix, DVector};

use super::{
    ReductionMethod, SetError, SetResult, Zonotope, check_dim, check_finite, check_finite_slice,
};

/// One quadratic map of [`reduced_sum_of_quad_maps`].
#[derive(Debug, Clone, Copy)]
pub enum QuadTerm<'a> {
    /// [`Zonotope::quad_map`] of the set.
    Square(&'a Zonotope),
    /// [`Zonotope::quad_map_mixed`] of the first set with the second.
    Mixed(&'a Zonotope, &'a Zonotope),
    /// `{lᵀQ_k r + rᵀQ_k l}` over both sets with shared factors: [`Zonotope::quad_map_mixed`]
    /// for `Q + Qᵀ` (square forms, both sets of their dimension). Its generators are the
    /// pairwise sums of `Mixed(l, r)`'s and `Mixed(r, l)`'s, so it is contained in their
    /// Minkowski sum, with half the generators (for symmetric forms: `Mixed(l, r)` doubled).
    MixedSum(&'a Zonotope, &'a Zonotope),
}

/// The non-zero entries `(a, b, q_ab)` of each non-zero matrix (CSR by output).
struct SparseForms {
    outputs: Vec<usize>,
    offsets: Vec<usize>,
    entries: Vec<(usize, usize, f64)>,
    /// Every matrix equals its transpose (Hessians): `lᵀQr + rᵀQl = 2 lᵀQr`.
    symmetric: bool,
}

impl SparseForms {
    fn new(q: &[DMatrix<f64>]) -> SparseForms {
        let mut outputs = Vec::new();
        let mut offsets = vec![0];
        let mut entries = Vec::new();
        let mut symmetric = true;
        for (k, qk) in q.iter().enumerate() {
            let before = entries.len();
            for b in 0..qk.ncols() {
                for a in 0..qk.nrows() {
                    let v = qk[(a, b)];
                    if v != 0.0 {
                        entries.push((a, b, v));
                        symmetric &= qk.is_square() && qk[(b, a)] == v;
                    }
                }
            }
            if entries.len() > before {
                outputs.push(k);
                offsets.push(entries.len());
            }
        }
        SparseForms {
            outputs,
            offsets,
            entries,
            symmetric,
        }
    }

    /// `lᵀ Q_k r` for every output.
    #[inline]
    fn bilinear(&self, l: &[f64], r: &[f64], out: &mut [f64]) {
        for (o, w) in out.iter_mut().zip(self.offsets.windows(2)) {
            let mut s = 0.0;
            for &(a, b, v) in &self.entries[w[0]..w[1]] {
                s += v * l[a] * r[b];
            }
            *o = s;
        }
    }

    /// `lᵀ Q_k r + rᵀ Q_k l` for every output.
    #[inline]
    fn symmetrized(&self, l: &[f64], r: &[f64], out: &mut [f64]) {
        if self.symmetric {
            self.bilinear(l, r, out);
            for o in out.iter_mut() {
                *o *= 2.0;
            }
            return;
        }
        for (o, w) in out.iter_mut().zip(self.offsets.windows(2)) {
            let mut s = 0.0;
            for &(a, b, v) in &self.entries[w[0]..w[1]] {
                s += v * (l[a] * r[b] + r[a] * l[b]);
            }
            *o = s;
        }
    }
}

/// Column `j` of `[c, G]`.
fn extended_column(z: &Zonotope, j: usize) -> &[f64] {
    if j == 0 {
        z.center().as_slice()
    } else {
        let n = z.dim();
        &z.generators().as_slice()[(j - 1) * n..j * n]
    }
}

impl QuadTerm<'_> {
    /// Generators in the column order of [`Zonotope::quad_map`] (`½M_jj` for `j ≥ 1`, then
    /// `M_jk + M_kj` for `j < k`) or [`Zonotope::quad_map_mixed`] (`M_jk`, row-major, without
    /// `(0, 0)`), `M = [c, G]ᵀ Q [c, G]`.
    fn count(&self) -> usize {
        match *self {
            QuadTerm::Square(z) => {
                let ml = z.num_generators() + 1;
                (ml - 1) + (ml - 1) * ml / 2
            }
            QuadTerm::Mixed(l, r) | QuadTerm::MixedSum(l, r) => {
                (l.num_generators() + 1) * (r.num_generators() + 1) - 1
            }
        }
    }

    /// The columns `(j, k)` of generator `p` (the inverse of the order of [`Self::count`]).
    fn columns(&self, p: usize) -> (usize, usize) {
        match *self {
            QuadTerm::Square(z) => {
                let ml = z.num_generators() + 1;
                if p < ml - 1 {
                    return (p + 1, p + 1);
                }
                let (mut q, mut j) = (p - (ml - 1), 0);
                while q >= ml - 1 - j {
                    q -= ml - 1 - j;
                    j += 1;
                }
                (j, j + 1 + q)
            }
            QuadTerm::Mixed(_, r) | QuadTerm::MixedSum(_, r) => {
                let mr = r.num_generators() + 1;
                ((p + 1) / mr, (p + 1) % mr)
            }
        }
    }

    /// Generator `(j, k)` into `out` (one value per output of `forms`).
    #[inline]
    fn generator(&self, forms: &SparseForms, j: usize, k: usize, out: &mut [f64]) {
        match *self {
            QuadTerm::Square(z) => {
                let (gj, gk) = (extended_column(z, j), extended_column(z, k));
                if j == k {
                    forms.bilinear(gj, gj, out);
                    for o in out.iter_mut() {
                        *o *= 0.5;
                    }
                } else {
                    forms.symmetrized(gj, gk, out);
                }
            }
            QuadTerm::Mixed(l, r) => {
                forms.bilinear(extended_column(l, j), extended_column(r, k), out);
            }
            QuadTerm::MixedSum(l, r) => {
                forms.symmetrized(extended_column(l, j), extended_column(r, k), out);
            }
        }
    }

    /// The centre per output (quad_map: `M₀₀ + ½ Σ_j M_jj`; mixed: `M₀₀`).
    fn center(&self, forms: &SparseForms, out: &mut [f64]) {
        match *self {
            QuadTerm::Square(z) => {
                let c = extended_column(z, 0);
                forms.bilinear(c, c, out);
                let mut buf = vec![0.0; out.len()];
                for j in 1..=z.num_generators() {
                    self.generator(forms, j, j, &mut buf);
                    for (o, v) in out.iter_mut().zip(&buf) {
                        *o += v;
                    }
                }
            }
            QuadTerm::Mixed(l, r) => {
                forms.bilinear(extended_column(l, 0), extended_column(r, 0), out);
            }
            QuadTerm::MixedSum(l, r) => {
                forms.symmetrized(extended_column(l, 0), extended_column(r, 0), out);
            }
        }
    }

    /// Calls `visit` with every generator, in the order of [`Self::count`].
    fn for_each(&self, forms: &SparseForms, buf: &mut [f64], mut visit: impl FnMut(&[f64])) {
        match *self {
            QuadTerm::Square(z) => {
                let ml = z.num_generators() + 1;
                for j in 1..ml {
                    self.generator(forms, j, j, buf);
                    visit(buf);
                }
                for j in 0..ml {
                    for k in (j + 1)..ml {
                        self.generator(forms, j, k, buf);
                        visit(buf);
                    }
                }
            }
            QuadTerm::Mixed(l, r) | QuadTerm::MixedSum(l, r) => {
                for j in 0..=l.num_generators() {
                    for k in 0..=r.num_generators() {
                        if j != 0 || k != 0 {
                            self.generator(forms, j, k, buf);
                            visit(buf);
                        }
                    }
                }
            }
        }
    }
}

/// `reduce(⊕_t quad_map_t(Q), method, order)` (thesis (2.47) and Def. 2.17 / Girard), equal
/// to the materialized computation up to rounding. Pass 1 computes the centre, the reduction
/// metric of every generator and the per-coordinate sums `Σ|g|` of all of them; pass 2
/// recomputes only the kept generators, and the box of the removed ones is the total minus
/// the kept sums, enlarged by a bound on the rounding of both sums (`2(m + 1)u` times the
/// total, `u` the unit roundoff) so that it never falls below the directly summed box. PCA
/// needs all removed generators at once and takes the materialized path, as does a form
/// with at most one non-zero output (where [`Zonotope::quad_map`] collapses its generators
/// into one).
pub fn reduced_sum_of_quad_maps(
    terms: &[QuadTerm],
    q: &[DMatrix<f64>],
    method: ReductionMethod,
    order: usize,
) -> SetResult<Zonotope> {
    if terms.is_empty() || q.is_empty() {
        return Err(SetError::Invalid(
            "a sum of quadratic maps needs a term and a matrix".into(),
        ));
    }
    if order == 0 {
        return Err(SetError::Invalid("reduction order must be ≥ 1".into()));
    }
    for t in terms {
        let (l, r) = match *t {
            QuadTerm::Square(z) => (z, z),
            QuadTerm::Mixed(l, r) => (l, r),
            QuadTerm::MixedSum(l, r) => {
                check_dim("quad_map (both sets)", l.dim(), r.dim())?;
                (l, r)
            }
        };
        for qi in q {
            check_dim("quad_map (rows)", l.dim(), qi.nrows())?;
            check_dim("quad_map (columns)", r.dim(), qi.ncols())?;
        }
    }
    for qi in q {
        check_finite("quad_map matrix", qi.iter())?;
    }
    let forms = SparseForms::new(q);
    if method == ReductionMethod::Pca || forms.outputs.len() <= 1 {
        return materialized(terms, q, method, order);
    }
    let n = q.len();
    let no = forms.outputs.len();
    let metric_of = |v: &[f64]| match method {
        ReductionMethod::Combastel => v.iter().map(|x| x * x).sum::<f64>(),
        _ => v.iter().map(|x| x.abs()).sum::<f64>() - v.iter().fold(0.0_f64, |m, x| m.max(x.abs())),
    };
    // Pass 1. Zero generators are dropped, as by `reduce`; `position` is the generator's
    // index in the concatenation of the terms.
    let mut center = vec![0.0; no];
    let mut total = vec![0.0; no];
    // Non-zero entries per output, of all generators and (pass 2) of the kept ones: a box
    // entry only where a removed generator has one.
    let mut nonzeros = vec![0usize; no];
    let mut buf = vec![0.0; no];
    let mut metric: Vec<f64> = Vec::new();
    let mut position: Vec<usize> = Vec::new();
    // Where each term's generators start in the concatenation.
    let starts: Vec<usize> = terms
        .iter()
        .scan(0, |s, t| {
            let start = *s;
            *s += t.count();
            Some(start)
        })
        .collect();
    for (t, &first) in terms.iter().zip(&starts) {
        t.center(&forms, &mut buf);
        for (c, v) in center.iter_mut().zip(&buf) {
            *c += v;
        }
        let mut p = first;
        t.for_each(&forms, &mut buf, |v| {
            if v.iter().any(|&x| x != 0.0) {
                metric.push(metric_of(v));
                position.push(p);
                for ((s, c), x) in total.iter_mut().zip(nonzeros.iter_mut()).zip(v) {
                    *s += x.abs();
                    *c += usize::from(*x != 0.0);
                }
            }
            p += 1;
        });
    }
    let m = metric.len();
    // The kept generators: all when there are at most n·order, else the n(order − 1) largest
    // metrics (ties by position: the partition of `reduce`).
    let kept: Vec<usize> = if m <= n * order {
        (0..m).collect()
    } else {
        let removed_count = m - n * (order - 1);
        let mut idx: Vec<usize> = (0..m).collect();
        if removed_count < m {
            idx.select_nth_unstable_by(removed_count, |&a, &b| {
                metric[a].total_cmp(&metric[b]).then(a.cmp(&b))
            });
        }
        let mut kept = idx.split_off(removed_count);
        kept.sort_unstable();
        kept
    };
    // Pass 2.
    let mut kept_sum = vec![0.0; no];
    let mut kept_nonzeros = vec![0usize; no];
    let box_needed = kept.len() < m;
    let mut out_kept = DMatrix::zeros(n, kept.len());
    for (col, &i) in kept.iter().enumerate() {
        let p = position[i];
        let t = starts.partition_point(|&s| s <= p) - 1;
        let (j, k) = terms[t].columns(p - starts[t]);
        terms[t].generator(&forms, j, k, &mut buf);
        for (o, (&row, x)) in forms.outputs.iter().zip(&buf).enumerate() {
            out_kept[(row, col)] = *x;
            kept_sum[o] += x.abs();
            kept_nonzeros[o] += usize::from(*x != 0.0);
        }
    }
    let u = f64::EPSILON / 2.0;
    let mut radius = DVector::zeros(n);
    if box_needed {
        for (o, &row) in forms.outputs.iter().enumerate() {
            if nonzeros[o] > kept_nonzeros[o] {
                radius[row] =
                    (total[o] - kept_sum[o]).max(0.0) + 2.0 * (m as f64 + 1.0) * u * total[o];
            }
        }
    }
    let mut c = DVector::zeros(n);
    for (&row, v) in forms.outputs.iter().zip(&center) {
        c[row] = *v;
    }
    check_finite_slice("center", c.as_slice())?;
    check_finite_slice("quadratic map generators", out_kept.as_slice())?;
    check_finite_slice("reduced generators", radius.as_slice())?;
    let box_rows: Vec<usize> = (0..n).filter(|&i| radius[i] != 0.0).collect();
    let mut out = DMatrix::zeros(n, kept.len() + box_rows.len());
    out.columns_mut(0, kept.len()).copy_from(&out_kept);
    for (j, &i) in box_rows.iter().enumerate() {
        out[(i, kept.len() + j)] = radius[i];
    }
    Ok(Zonotope::from_parts_unchecked(c, out))
}

/// `reduce(⊕_t quad_map_t(Q))` through the full generator matrix.
fn materialized(
    terms: &[QuadTerm],
    q: &[DMatrix<f64>],
    method: ReductionMethod,
    order: usize,
) -> SetResult<Zonotope> {
    let mut sum: Option<Zonotope> = None;
    for t in terms {
        let z = match *t {
            QuadTerm::Square(z) => z.quad_map(q)?,
            QuadTerm::Mixed(l, r) => l.quad_map_mixed(r, q)?,
            QuadTerm::MixedSum(l, r) => {
                let sym: Vec<DMatrix<f64>> = q.iter().map(|qi| qi + qi.transpose()).collect();
                l.quad_map_mixed(r, &sym)?
            }
        };
        sum = Some(match sum {
            None => z,
            Some(s) => s.minkowski_sum(&z)?,
        });
    }
    sum.expect("terms is not empty").reduce(method, order)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zonotope(n: usize, m: usize, seed: u64) -> Zonotope {
        let mut state = seed;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let c = DVector::from_fn(n, |_, _| next());
        let g = DMatrix::from_fn(n, m, |_, _| next());
        Zonotope::new(c, g).unwrap()
    }

    fn assert_close(a: &Zonotope, b: &Zonotope) {
        assert_eq!(a.generators().shape(), b.generators().shape());
        let scale = 1.0 + b.generators().amax() + b.center().amax();
        assert!((a.center() - b.center()).amax() <= 1e-13 * scale);
        assert!((a.generators() - b.generators()).amax() <= 1e-13 * scale);
    }

    #[test]
    fn fused_reduction_equals_the_materialized_sum() {
        let (a, b) = (zonotope(4, 7, 1), zonotope(4, 5, 2));
        // Sparse (diagonal entries, as the tanks' Hessians), non-symmetric, and zero forms.
        let mut q = vec![DMatrix::zeros(4, 4); 4];
        q[0][(0, 0)] = 0.5;
        q[0][(1, 1)] = -0.25;
        q[1] = DMatrix::from_fn(4, 4, |i, j| (i as f64) - 0.5 * j as f64);
        q[3][(2, 3)] = 1.5;
        q[3][(3, 2)] = 1.5;
        let terms = [
            QuadTerm::Mixed(&a, &b),
            QuadTerm::Mixed(&b, &a),
            QuadTerm::Square(&b),
            QuadTerm::MixedSum(&a, &b),
            QuadTerm::Square(&a),
        ];
        // Symmetric forms only (Hessians) take the 2·lᵀQr shortcut.
        let mut q_sym = q.clone();
        q_sym[1] = &q[1] + q[1].transpose();
        for forms in [&q, &q_sym] {
            for method in [ReductionMethod::Girard, ReductionMethod::Combastel] {
                // Reduced (4 · 3 kept of ≈ 110), and below the order (nothing removed).
                for order in [1, 4, 200] {
                    let fused = reduced_sum_of_quad_maps(&terms, forms, method, order).unwrap();
                    let reference = materialized(&terms, forms, method, order).unwrap();
                    assert_close(&fused, &reference);
                }
            }
        }
        // Output 2 has no form: its row is zero, in the box too.
        let z = reduced_sum_of_quad_maps(&terms, &q, ReductionMethod::Girard, 3).unwrap();
        assert_eq!(z.center()[2], 0.0);
        assert!(z.generators().row(2).iter().all(|&v| v == 0.0));
        assert_eq!(z.num_generators(), 4 * 2 + 3);
    }

    #[test]
    fn mixed_sum_shares_the_factors_of_both_mixed_maps() {
        let (a, b) = (zonotope(3, 4, 5), zonotope(3, 6, 6));
        let mut q = vec![DMatrix::from_fn(3, 3, |i, j| (i * 3 + j) as f64 * 0.1 - 0.3); 2];
        q[1] = &q[1] + q[1].transpose();
        let sum = reduced_sum_of_quad_maps(
            &[QuadTerm::MixedSum(&a, &b)],
            &q,
            ReductionMethod::Girard,
            100,
        )
        .unwrap();
        let pair = reduced_sum_of_quad_maps(
            &[QuadTerm::Mixed(&a, &b), QuadTerm::Mixed(&b, &a)],
            &q,
            ReductionMethod::Girard,
            100,
        )
        .unwrap();
        // Unreduced: 5·7 − 1 generators against twice as many.
        assert_eq!(sum.num_generators(), 34);
        assert_eq!(pair.num_generators(), 68);
        let mut state = 17u64;
        let mut unit = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for _ in 0..200 {
            // Every value lᵀQr + rᵀQl is inside, and the set is inside the independent pair's.
            let x = a.center() + a.generators() * DVector::from_fn(4, |_, _| unit().signum());
            let y = b.center() + b.generators() * DVector::from_fn(6, |_, _| unit());
            let v = DVector::from_fn(2, |k, _| {
                (x.transpose() * &q[k] * &y)[0] + (y.transpose() * &q[k] * &x)[0]
            });
            let d = DVector::from_fn(2, |_, _| unit());
            let (rs, rp) = (
                sum.support_function(&d).unwrap(),
                pair.support_function(&d).unwrap(),
            );
            assert!(d.dot(&v) <= rs + 1e-12, "{} > {rs}", d.dot(&v));
            assert!(rs <= rp + 1e-12);
        }
        // Forms of the wrong shape, sets of different dimensions: errors.
        let c = zonotope(2, 2, 9);
        assert!(
            reduced_sum_of_quad_maps(
                &[QuadTerm::MixedSum(&a, &c)],
                &q,
                ReductionMethod::Girard,
                2
            )
            .is_err()
        );
    }

    #[test]
    fn fallbacks_and_errors() {
        let a = zonotope(3, 4, 3);
        // One non-zero output: quad_map's 1-D collapse, through the materialized path.
        let mut q = vec![DMatrix::zeros(3, 3); 3];
        q[1][(0, 2)] = 1.0;
        let terms = [QuadTerm::Square(&a)];
        let one = reduced_sum_of_quad_maps(&terms, &q, ReductionMethod::Girard, 2).unwrap();
        assert_close(&one, &a.quad_map(&q).unwrap());
        let pca = reduced_sum_of_quad_maps(&terms, &q, ReductionMethod::Pca, 1).unwrap();
        assert_close(
            &pca,
            &materialized(&terms, &q, ReductionMethod::Pca, 1).unwrap(),
        );
        assert!(reduced_sum_of_quad_maps(&terms, &q, ReductionMethod::Girard, 0).is_err());
        assert!(reduced_sum_of_quad_maps(&[], &q, ReductionMethod::Girard, 1).is_err());
        let wrong = vec![DMatrix::zeros(2, 2)];
        assert!(reduced_sum_of_quad_maps(&terms, &wrong, ReductionMethod::Girard, 1).is_err());
    }
}
