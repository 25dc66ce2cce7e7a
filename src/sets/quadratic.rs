//! Sums of quadratic maps of zonotopes, reduced on the fly.
//!
//! The dynamic abstraction error of conservative polynomialization (thesis (2.47)) is
//! `½ sq(Z_δ, Z_Δ, H) ⊕ ½ sq(Z_Δ, Z_δ, H) ⊕ ½ sq(Z_Δ, H)`, reduced right away. With `m`
//! generators per factor the unreduced sum has ≈ `2.5 m²` generators in `n` dimensions
//! (n = 66, m = 660 for 32 tanks in the closed loop: ≈ 560 MB), while the reduced result has
//! `n · order`. [`reduced_sum_of_quad_maps`] computes the same result as
//! `⊕ quad_map(…)` followed by [`Zonotope::reduce`] without the intermediate matrix: one pass
//! over the generators for the centre and the reduction metric, a selection, and a second
//! pass that writes the kept generators and sums the removed ones into the box.

use nalgebra::{DMatrix, DVector};

use super::{ReductionMethod, SetError, SetResult, Zonotope, check_dim, check_finite};

/// One quadratic map of [`reduced_sum_of_quad_maps`].
#[derive(Debug, Clone, Copy)]
pub enum QuadTerm<'a> {
    /// [`Zonotope::quad_map`] of the set.
    Square(&'a Zonotope),
    /// [`Zonotope::quad_map_mixed`] of the first set with the second.
    Mixed(&'a Zonotope, &'a Zonotope),
}

/// The non-zero entries `(a, b, q_ab)` of each non-zero matrix, by output.
struct SparseForms {
    outputs: Vec<usize>,
    entries: Vec<Vec<(usize, usize, f64)>>,
}

impl SparseForms {
    fn new(q: &[DMatrix<f64>]) -> SparseForms {
        let mut outputs = Vec::new();
        let mut entries = Vec::new();
        for (k, qk) in q.iter().enumerate() {
            let mut e = Vec::new();
            for b in 0..qk.ncols() {
                for a in 0..qk.nrows() {
                    let v = qk[(a, b)];
                    if v != 0.0 {
                        e.push((a, b, v));
                    }
                }
            }
            if !e.is_empty() {
                outputs.push(k);
                entries.push(e);
            }
        }
        SparseForms { outputs, entries }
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

/// The generators of one term in the column order of [`Zonotope::quad_map`] /
/// [`Zonotope::quad_map_mixed`], evaluated into `out` (one value per entry of
/// `forms.outputs`), and the term's centre.
struct TermGenerators<'a> {
    term: QuadTerm<'a>,
    forms: &'a SparseForms,
}

impl TermGenerators<'_> {
    /// `lᵀ Q_k r` for every output.
    fn bilinear(&self, l: &[f64], r: &[f64], out: &mut [f64]) {
        for (o, e) in out.iter_mut().zip(&self.forms.entries) {
            *o = e.iter().map(|&(a, b, v)| v * l[a] * r[b]).sum();
        }
    }

    /// `lᵀ Q_k r + rᵀ Q_k l` for every output.
    fn symmetric(&self, l: &[f64], r: &[f64], out: &mut [f64]) {
        for (o, e) in out.iter_mut().zip(&self.forms.entries) {
            *o = e.iter().map(|&(a, b, v)| v * l[a] * r[b]).sum::<f64>()
                + e.iter().map(|&(a, b, v)| v * r[a] * l[b]).sum::<f64>();
        }
    }

    /// The centre per output (quad_map: `M₀₀ + ½ Σ_j M_jj`; mixed: `M₀₀`).
    fn center(&self, out: &mut [f64]) {
        let mut buf = vec![0.0; out.len()];
        match self.term {
            QuadTerm::Square(z) => {
                let c = extended_column(z, 0);
                self.bilinear(c, c, out);
                for j in 1..=z.num_generators() {
                    let g = extended_column(z, j);
                    self.bilinear(g, g, &mut buf);
                    for (o, v) in out.iter_mut().zip(&buf) {
                        *o += 0.5 * v;
                    }
                }
            }
            QuadTerm::Mixed(l, r) => {
                self.bilinear(extended_column(l, 0), extended_column(r, 0), out);
            }
        }
    }

    /// Calls `visit` with every generator, in column order.
    fn for_each(&self, buf: &mut [f64], visit: &mut impl FnMut(&[f64])) {
        match self.term {
            QuadTerm::Square(z) => {
                let ml = z.num_generators() + 1;
                for j in 1..ml {
                    let g = extended_column(z, j);
                    self.bilinear(g, g, buf);
                    for v in buf.iter_mut() {
                        *v *= 0.5;
                    }
                    visit(buf);
                }
                for j in 0..ml {
                    let gj = extended_column(z, j);
                    for k in (j + 1)..ml {
                        self.symmetric(gj, extended_column(z, k), buf);
                        visit(buf);
                    }
                }
            }
            QuadTerm::Mixed(l, r) => {
                for j in 0..=l.num_generators() {
                    let gl = extended_column(l, j);
                    for k in 0..=r.num_generators() {
                        if j == 0 && k == 0 {
                            continue;
                        }
                        self.bilinear(gl, extended_column(r, k), buf);
                        visit(buf);
                    }
                }
            }
        }
    }
}

/// `reduce(⊕_t quad_map_t(Q), method, order)` (thesis (2.47) and Def. 2.17 / Girard), equal
/// to the materialized computation up to rounding. PCA needs all removed generators at once
/// and takes the materialized path, as does a form with at most one non-zero output (where
/// [`Zonotope::quad_map`] collapses its generators into one).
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
    let generators: Vec<TermGenerators> = terms
        .iter()
        .map(|&term| TermGenerators {
            term,
            forms: &forms,
        })
        .collect();
    let metric_of = |v: &[f64]| match method {
        ReductionMethod::Combastel => v.iter().map(|x| x * x).sum::<f64>(),
        _ => v.iter().map(|x| x.abs()).sum::<f64>() - v.iter().fold(0.0_f64, |m, x| m.max(x.abs())),
    };
    // Pass 1: the centre, and the metric of every non-zero generator (zero ones are dropped,
    // as by `reduce`).
    let mut center = DVector::zeros(n);
    let mut buf = vec![0.0; no];
    let mut metric: Vec<f64> = Vec::new();
    let mut is_nonzero: Vec<bool> = Vec::new();
    for g in &generators {
        g.center(&mut buf);
        for (&k, v) in forms.outputs.iter().zip(&buf) {
            center[k] += v;
        }
        g.for_each(&mut buf.clone(), &mut |v| {
            let nonzero = v.iter().any(|&x| x != 0.0);
            is_nonzero.push(nonzero);
            if nonzero {
                metric.push(metric_of(v));
            }
        });
    }
    check_finite("center", center.iter())?;
    let m = metric.len();
    // Which non-zero generators are removed (the `removed_count` smallest metrics, ties by
    // position: the partition of `reduce`).
    let mut is_removed = vec![false; m];
    let keep_count = if m <= n * order {
        m
    } else {
        let keep_count = n * (order - 1);
        let removed_count = m - keep_count;
        if removed_count == m {
            is_removed.fill(true);
        } else {
            let mut idx: Vec<usize> = (0..m).collect();
            idx.select_nth_unstable_by(removed_count, |&a, &b| {
                metric[a].total_cmp(&metric[b]).then(a.cmp(&b))
            });
            for &i in &idx[..removed_count] {
                is_removed[i] = true;
            }
        }
        keep_count
    };
    // Pass 2: kept generators in order, removed ones summed into the box.
    let mut kept = DMatrix::zeros(n, keep_count);
    let mut radius = DVector::zeros(n);
    let (mut position, mut nonzero_index, mut column) = (0usize, 0usize, 0usize);
    for g in &generators {
        g.for_each(&mut buf.clone(), &mut |v| {
            let nonzero = is_nonzero[position];
            position += 1;
            if !nonzero {
                return;
            }
            if is_removed[nonzero_index] {
                for (&k, x) in forms.outputs.iter().zip(v) {
                    radius[k] += x.abs();
                }
            } else {
                for (&k, x) in forms.outputs.iter().zip(v) {
                    kept[(k, column)] = *x;
                }
                column += 1;
            }
            nonzero_index += 1;
        });
    }
    check_finite("quadratic map generators", kept.iter())?;
    check_finite("reduced generators", radius.iter())?;
    let box_rows: Vec<usize> = (0..n).filter(|&i| radius[i] != 0.0).collect();
    let mut out = DMatrix::zeros(n, keep_count + box_rows.len());
    out.columns_mut(0, keep_count).copy_from(&kept);
    for (j, &i) in box_rows.iter().enumerate() {
        out[(i, keep_count + j)] = radius[i];
    }
    Ok(Zonotope::from_parts_unchecked(center, out))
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
            QuadTerm::Square(&a),
        ];
        for method in [ReductionMethod::Girard, ReductionMethod::Combastel] {
            // Reduced (4 · 3 kept of ≈ 110), and below the order (nothing removed).
            for order in [1, 4, 200] {
                let fused = reduced_sum_of_quad_maps(&terms, &q, method, order).unwrap();
                let reference = materialized(&terms, &q, method, order).unwrap();
                assert_close(&fused, &reference);
            }
        }
        // Output 2 has no form: its row is zero, in the box too.
        let z = reduced_sum_of_quad_maps(&terms, &q, ReductionMethod::Girard, 3).unwrap();
        assert_eq!(z.center()[2], 0.0);
        assert!(z.generators().row(2).iter().all(|&v| v == 0.0));
        assert_eq!(z.num_generators(), 4 * 2 + 3);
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
