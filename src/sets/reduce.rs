//! Zonotope order reduction `Z↓o ⊇ Z` (thesis sec. 2.8; spec §8).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::linalg::{abs_row_sums, select_columns, symmetrize};
use super::{SetError, SetResult, Zonotope};

/// Reduction technique. All three box the generators they remove; they differ in which
/// generators are removed and in the frame of the box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReductionMethod {
    /// Girard (HSCC 2005; thesis Example 2.7): remove the generators with the smallest
    /// `‖g‖₁ − ‖g‖∞`, replace them by their axis-aligned box.
    #[default]
    Girard,
    /// Like Girard, but the removed generators are boxed in the frame of their principal
    /// components (CORA `priv_reducePCA`).
    Pca,
    /// Combastel (2003): remove the generators with the smallest 2-norm, axis-aligned box.
    Combastel,
}

impl Zonotope {
    /// Reduces to at most `n·order` generators (plus at most `n` box generators replace the
    /// removed ones: exactly `n·order` in total when the box is full). `order ≥ 1`.
    /// Tie-break: among equal metrics the lower index is removed first (as CORA's `mink`).
    pub fn reduce(&self, method: ReductionMethod, order: usize) -> SetResult<Zonotope> {
        if order == 0 {
            return Err(SetError::Invalid("reduction order must be ≥ 1".into()));
        }
        let n = self.dim();
        let g = self.generators();
        let col = |k: usize| &g.as_slice()[k * n..(k + 1) * n];
        let nonzero: Vec<usize> = (0..self.num_generators())
            .filter(|&k| col(k).iter().any(|&v| v != 0.0))
            .collect();
        let m = nonzero.len();
        if m <= n * order {
            return Ok(self.delete_zero_generators());
        }
        let keep_count = n * (order - 1);
        let metric: Vec<f64> = nonzero
            .iter()
            .map(|&k| match method {
                ReductionMethod::Girard | ReductionMethod::Pca => {
                    let c = col(k);
                    c.iter().map(|x| x.abs()).sum::<f64>()
                        - c.iter().fold(0.0_f64, |mx, x| mx.max(x.abs()))
                }
                ReductionMethod::Combastel => col(k).iter().map(|x| x * x).sum(),
            })
            .collect();
        let mut order_idx: Vec<usize> = (0..m).collect();
        let removed_count = m - keep_count;
        // A partition, not a sort: the comparator is a total order (ties by index), so the
        // removed set is exactly the first `removed_count` of the sorted order, in O(m).
        if removed_count < m {
            order_idx.select_nth_unstable_by(removed_count, |&a, &b| {
                metric[a].total_cmp(&metric[b]).then(a.cmp(&b))
            });
        }
        // Both lists in index order (a mark per column instead of two sorts).
        let mut is_removed = vec![false; m];
        for &i in &order_idx[..removed_count] {
            is_removed[i] = true;
        }
        let removed: Vec<usize> = (0..m)
            .filter(|&i| is_removed[i])
            .map(|i| nonzero[i])
            .collect();
        let kept: Vec<usize> = (0..m)
            .filter(|&i| !is_removed[i])
            .map(|i| nonzero[i])
            .collect();
        let g_box = match method {
            ReductionMethod::Girard | ReductionMethod::Combastel => {
                let mut r = vec![0.0; n];
                for &k in &removed {
                    super::linalg::add_abs(&mut r, col(k));
                }
                DMatrix::from_diagonal(&DVector::from_vec(r))
            }
            ReductionMethod::Pca => pca_box(&select_columns(g, &removed)),
        };
        let box_cols: Vec<usize> = (0..n)
            .filter(|&j| g_box.column(j).iter().any(|&v| v != 0.0))
            .collect();
        let mut out = DMatrix::zeros(n, kept.len() + box_cols.len());
        for (j, &k) in kept.iter().enumerate() {
            out.column_mut(j).copy_from_slice(col(k));
        }
        for (j, &k) in box_cols.iter().enumerate() {
            out.column_mut(kept.len() + j).copy_from(&g_box.column(k));
        }
        // Kept columns are the input's (finite); only the box sums can overflow.
        super::check_finite_slice("reduced generators", g_box.as_slice())?;
        Ok(Zonotope::from_parts_unchecked(self.center().clone(), out))
    }

    /// Parallelotope enclosure `Z↓1` (n generators): the axis-aligned box for Girard and
    /// Combastel, the principal-axes box for PCA.
    pub fn reduce_to_parallelotope(&self, method: ReductionMethod) -> SetResult<Zonotope> {
        let z = self.delete_zero_generators();
        let g_box = match method {
            ReductionMethod::Girard | ReductionMethod::Combastel => axis_box(z.generators()),
            ReductionMethod::Pca => pca_box(z.generators()),
        };
        Ok(Zonotope::new(z.center().clone(), g_box)?.without_zero_generators())
    }

    /// A parallelotope enclosure with exactly `n` linearly independent generators, so that its
    /// factors `β = G⁻¹(x − c)` exist (the thesis' controllers, (5.5) and (6.5), need `G⁻¹`):
    /// the axis-aligned box `diag(r)` of Girard's [`Zonotope::reduce_to_parallelotope`] with
    /// every radius raised to at least `min_relative_radius · max(1, |c_i|)`.
    ///
    /// For a full-dimensional set whose radii all exceed the floor this is exactly the Girard
    /// parallelotope (the same matrix, columns in axis order). For a point, a flat zonotope or
    /// an interval of zero width it is a thin box around the set: a superset, so whatever is
    /// verified for it holds for the set. `min_relative_radius` must be positive and finite.
    pub fn reduce_to_full_parallelotope(&self, min_relative_radius: f64) -> SetResult<Zonotope> {
        if !(min_relative_radius > 0.0 && min_relative_radius.is_finite()) {
            return Err(SetError::Invalid(
                "the relative radius floor must be positive and finite".into(),
            ));
        }
        let mut r = abs_row_sums(self.generators());
        for (i, ri) in r.iter_mut().enumerate() {
            let floor = min_relative_radius * self.center()[i].abs().max(1.0);
            if *ri < floor {
                *ri = floor;
            }
        }
        Zonotope::new(self.center().clone(), DMatrix::from_diagonal(&r))
    }
}

/// `diag(|G|1)`.
fn axis_box(g: &DMatrix<f64>) -> DMatrix<f64> {
    DMatrix::from_diagonal(&abs_row_sums(g))
}

/// `U diag(|UᵀG|1)` with `U` the principal axes of `[G, −G]` (eigenvectors of `GGᵀ`).
fn pca_box(g: &DMatrix<f64>) -> DMatrix<f64> {
    let n = g.nrows();
    if g.ncols() == 0 {
        return DMatrix::zeros(n, 0);
    }
    let e = symmetrize(&(g * g.transpose())).symmetric_eigen();
    let u = e.eigenvectors;
    let r: DVector<f64> = abs_row_sums(&(u.transpose() * g));
    u * DMatrix::from_diagonal(&r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn girard_matches_thesis_example_2_7() {
        // spec §8.2: c = (−1, 1), G = [[−6,−2,2,0,3,−1],[3,4,0,−2,0,−2]], order 2.
        let z = Zonotope::from_rows(
            &[-1.0, 1.0],
            2,
            6,
            &[
                -6.0, -2.0, 2.0, 0.0, 3.0, -1.0, 3.0, 4.0, 0.0, -2.0, 0.0, -2.0,
            ],
        )
        .unwrap();
        let r = z.reduce(ReductionMethod::Girard, 2).unwrap();
        let expected = DMatrix::from_row_slice(2, 4, &[-6.0, -2.0, 6.0, 0.0, 3.0, 4.0, 0.0, 4.0]);
        assert_eq!(r.generators(), &expected);
        assert_eq!(r.center().as_slice(), &[-1.0, 1.0]);
    }

    #[test]
    fn no_reduction_below_the_order() {
        let z =
            Zonotope::from_columns(&[0.0, 0.0], &[&[1.0, 0.0], &[0.0, 1.0], &[1.0, 1.0]]).unwrap();
        assert_eq!(z.reduce(ReductionMethod::Pca, 2).unwrap(), z);
        assert!(z.reduce(ReductionMethod::Girard, 0).is_err());
    }

    #[test]
    fn pca_parallelotope_of_a_rotated_box_is_tight() {
        // A rotated rectangle is its own PCA parallelotope; Girard gives the larger axis box.
        let (c, s) = (0.6_f64, 0.8_f64);
        let z = Zonotope::from_columns(&[0.0, 0.0], &[&[3.0 * c, 3.0 * s], &[-s, c]]).unwrap();
        let p = z.reduce_to_parallelotope(ReductionMethod::Pca).unwrap();
        let vol = |z: &Zonotope| z.generators().determinant().abs();
        assert!((vol(&p) - vol(&z)).abs() < 1e-9);
        let b = z.reduce_to_parallelotope(ReductionMethod::Girard).unwrap();
        assert!(vol(&b) > vol(&z) + 1.0);
    }
}
