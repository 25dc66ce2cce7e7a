//! H-polytopes `⟨A, b⟩ = {x | Ax ≤ b}` (thesis Def. 2.21).

use nalgebra::{DMatrix, DVector};

use super::linalg::{normal_of, range_and_complement};
use super::{IntervalBox, SetError, SetResult, Zonotope, check_dim, check_finite};
use crate::optim::{ConicProblem, ConicSettings, OptimError};

/// Relative geometric tolerance of [`HPolytope::contains_point`]: a point may violate a
/// constraint by `POINT_TOL·(1 + ‖x‖∞)` in Euclidean distance to the hyperplane.
pub const POINT_TOL: f64 = 1e-9;
/// Most facets [`HPolytope::from_zonotope`] will enumerate.
pub const MAX_FACETS: usize = 200_000;

#[derive(Debug, Clone, PartialEq)]
pub struct HPolytope {
    a: DMatrix<f64>,
    b: DVector<f64>,
}

impl HPolytope {
    /// Checked constructor: `A` is `k×n` with `n ≥ 1`, `b` has `k` entries, all finite.
    /// Zero rows are allowed (`0 ≤ bᵢ` or an empty set).
    pub fn new(a: DMatrix<f64>, b: DVector<f64>) -> SetResult<Self> {
        if a.ncols() == 0 {
            return Err(SetError::Invalid(
                "an H-polytope needs dimension ≥ 1".into(),
            ));
        }
        check_dim("hpolytope b", a.nrows(), b.len())?;
        check_finite("a", a.iter())?;
        check_finite("b", b.iter())?;
        Ok(HPolytope { a, b })
    }

    pub fn from_rows(rows: usize, cols: usize, a_row_major: &[f64], b: &[f64]) -> SetResult<Self> {
        if a_row_major.len() != rows * cols {
            return Err(SetError::Invalid(
                "constraint data has the wrong length".into(),
            ));
        }
        HPolytope::new(
            DMatrix::from_row_slice(rows, cols, a_row_major),
            DVector::from_column_slice(b),
        )
    }

    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }
    pub fn b(&self) -> &DVector<f64> {
        &self.b
    }
    pub fn dim(&self) -> usize {
        self.a.ncols()
    }
    pub fn num_constraints(&self) -> usize {
        self.a.nrows()
    }

    /// `{x | ±eᵢᵀx ≤ …}` for a box (2n rows, upper bounds first).
    pub fn from_box(b: &IntervalBox) -> HPolytope {
        let n = b.dim();
        let mut a = DMatrix::zeros(2 * n, n);
        let mut rhs = DVector::zeros(2 * n);
        for i in 0..n {
            a[(i, i)] = 1.0;
            rhs[i] = b.upper()[i];
            a[(n + i, i)] = -1.0;
            rhs[n + i] = -b.lower()[i];
        }
        HPolytope { a, b: rhs }
    }

    /// Exact H-representation of a zonotope. Full-dimensional directions: one facet pair per
    /// linearly independent (r−1)-subset of generators in the r-dimensional range of G, with
    /// `b = aᵀc + ‖Gᵀa‖₁`; flat directions: equality pairs `±nᵀx ≤ ±nᵀc`. Parallel generators
    /// are merged first. Fails with `TooLarge` beyond [`MAX_FACETS`] facets.
    pub fn from_zonotope(z: &Zonotope) -> SetResult<HPolytope> {
        let z = z.delete_aligned_generators(1e-12);
        let n = z.dim();
        let g = z.generators();
        let (range, compl) = range_and_complement(g);
        let r = range.ncols();
        let mut rows: Vec<DVector<f64>> = Vec::new();
        if r == 1 {
            rows.push(range.column(0).into_owned());
        } else if r >= 2 {
            let gr = range.transpose() * g; // r×m, full row rank
            let m = gr.ncols();
            let count = binomial(m, r - 1);
            if count > MAX_FACETS as u128 {
                return Err(SetError::TooLarge {
                    op: "zonotope H-representation",
                    detail: format!("C({m}, {}) facet candidates > {MAX_FACETS}", r - 1),
                });
            }
            let mut comb: Vec<usize> = (0..r - 1).collect();
            loop {
                let sub = DMatrix::from_fn(r, r - 1, |i, j| gr[(i, comb[j])]);
                if let Some(nr) = normal_of(&sub) {
                    rows.push(&range * nr);
                }
                if !next_combination(&mut comb, m) {
                    break;
                }
            }
        }
        let mut a_rows: Vec<DVector<f64>> = Vec::new();
        for v in rows {
            let v = &v / v.norm();
            if a_rows
                .iter()
                .any(|w| (w - &v).amax() < 1e-12 || (w + &v).amax() < 1e-12)
            {
                continue;
            }
            a_rows.push(-&v);
            a_rows.push(v);
        }
        for k in 0..compl.ncols() {
            let v = compl.column(k).into_owned();
            a_rows.push(-&v);
            a_rows.push(v);
        }
        let a = DMatrix::from_fn(a_rows.len(), n, |i, j| a_rows[i][j]);
        let b = z.support_function_rows(&a)?;
        HPolytope::new(a, b)
    }

    /// `x ∈ P` with the geometric tolerance [`POINT_TOL`].
    pub fn contains_point(&self, x: &DVector<f64>) -> SetResult<bool> {
        check_dim("contains_point", self.dim(), x.len())?;
        let slack = POINT_TOL * (1.0 + x.amax());
        Ok((0..self.num_constraints()).all(|i| {
            let row = self.a.row(i);
            let v = row.dot(&x.transpose()) - self.b[i];
            v <= slack * row.norm().max(f64::MIN_POSITIVE) || v <= 0.0
        }))
    }

    /// `max_i (aᵢᵀx − bᵢ)/‖aᵢ‖`: signed distance-like violation (≤ 0 inside).
    pub fn max_violation(&self, x: &DVector<f64>) -> SetResult<f64> {
        check_dim("max_violation", self.dim(), x.len())?;
        Ok((0..self.num_constraints())
            .map(|i| {
                let row = self.a.row(i);
                let nr = row.norm();
                let v = row.dot(&x.transpose()) - self.b[i];
                if nr > 0.0 {
                    v / nr
                } else if v > 0.0 {
                    f64::INFINITY
                } else {
                    0.0
                }
            })
            .fold(f64::NEG_INFINITY, f64::max))
    }

    /// `ρ_P(l) = max{lᵀx | Ax ≤ b}` by LP. `+∞` if unbounded in `l`; `Err(Empty)` if `P = ∅`.
    pub fn support_function(&self, l: &DVector<f64>) -> SetResult<f64> {
        Ok(self.support_vector(l)?.map_or(f64::INFINITY, |(v, _)| v))
    }

    /// `(ρ_P(l), maximiser)`, or `None` if unbounded in direction `l`.
    pub fn support_vector(&self, l: &DVector<f64>) -> SetResult<Option<(f64, DVector<f64>)>> {
        check_dim("support_function", self.dim(), l.len())?;
        check_finite("direction", l.iter())?;
        let mut p = ConicProblem::new(self.dim());
        for j in 0..self.dim() {
            p.add_cost(j, -l[j]);
        }
        self.add_constraints(&mut p, 0);
        match p.solve(&ConicSettings::default()) {
            Ok(s) => {
                let x = DVector::from_vec(s.x);
                Ok(Some((l.dot(&x), x)))
            }
            Err(OptimError::Unbounded { .. }) => {
                if self.is_empty()? {
                    Err(SetError::Empty)
                } else {
                    Ok(None)
                }
            }
            Err(OptimError::Infeasible { .. }) => Err(SetError::Empty),
            Err(e) => Err(e.into()),
        }
    }

    /// Adds `A x_{offset..offset+n} ≤ b` to a conic problem.
    pub(crate) fn add_constraints(&self, p: &mut ConicProblem, offset: usize) {
        for i in 0..self.num_constraints() {
            let row: Vec<(usize, f64)> = (0..self.dim())
                .filter(|&j| self.a[(i, j)] != 0.0)
                .map(|j| (offset + j, self.a[(i, j)]))
                .collect();
            p.add_le(row, self.b[i]);
        }
    }

    /// Is `{x | Ax ≤ b}` empty? (LP feasibility.)
    pub fn is_empty(&self) -> SetResult<bool> {
        let mut p = ConicProblem::new(self.dim());
        self.add_constraints(&mut p, 0);
        match p.solve(&ConicSettings::default()) {
            Ok(_) => Ok(false),
            Err(OptimError::Infeasible { .. }) => Ok(true),
            Err(e) => Err(e.into()),
        }
    }

    /// Tight bounding box by 2n LPs; `Err(Unbounded)` if the polytope is unbounded. Exact
    /// (no LP) when every row bounds a single coordinate, as for boxes.
    pub fn interval_hull(&self) -> SetResult<IntervalBox> {
        let n = self.dim();
        if let Some(b) = self.axis_aligned_bounds() {
            return b;
        }
        let mut lo = DVector::zeros(n);
        let mut hi = DVector::zeros(n);
        for i in 0..n {
            let mut e = DVector::zeros(n);
            e[i] = 1.0;
            hi[i] = self.support_function(&e)?;
            e[i] = -1.0;
            lo[i] = -self.support_function(&e)?;
            if !hi[i].is_finite() || !lo[i].is_finite() {
                return Err(SetError::Unbounded);
            }
        }
        // LP optima are accurate to the solver tolerance; widen so the box stays outer.
        let pad = DVector::from_fn(n, |i, _| 1e-9 * (1.0 + lo[i].abs().max(hi[i].abs())));
        IntervalBox::new(&lo - &pad, &hi + &pad)
    }

    /// The box when every row reads `a x_j ≤ b` and every coordinate is bounded both ways.
    fn axis_aligned_bounds(&self) -> Option<SetResult<IntervalBox>> {
        let n = self.dim();
        let mut lo = DVector::from_element(n, f64::NEG_INFINITY);
        let mut hi = DVector::from_element(n, f64::INFINITY);
        for r in 0..self.num_constraints() {
            let row = self.a.row(r);
            let mut nz = (0..n).filter(|&j| row[j] != 0.0);
            let (j, none) = (nz.next(), nz.next());
            match (j, none) {
                (Some(j), None) => {
                    let v = self.b[r] / row[j];
                    if row[j] > 0.0 {
                        hi[j] = hi[j].min(v);
                    } else {
                        lo[j] = lo[j].max(v);
                    }
                }
                _ => return None,
            }
        }
        if lo.iter().chain(hi.iter()).all(|v| v.is_finite()) {
            Some(IntervalBox::new(lo, hi))
        } else {
            None
        }
    }

    /// `P ∩ Q` (constraints stacked; exact).
    pub fn intersection(&self, other: &HPolytope) -> SetResult<HPolytope> {
        check_dim("intersection", self.dim(), other.dim())?;
        let k = self.num_constraints();
        let mut a = DMatrix::zeros(k + other.num_constraints(), self.dim());
        a.rows_mut(0, k).copy_from(&self.a);
        a.rows_mut(k, other.num_constraints()).copy_from(&other.a);
        let b = DVector::from_iterator(a.nrows(), self.b.iter().chain(other.b.iter()).cloned());
        HPolytope::new(a, b)
    }

    /// `P ⊕ {v} = ⟨A, b + Av⟩`.
    pub fn translate(&self, v: &DVector<f64>) -> SetResult<HPolytope> {
        check_dim("translate", self.dim(), v.len())?;
        HPolytope::new(self.a.clone(), &self.b + &self.a * v)
    }

    /// Image under an invertible square map: `MP = ⟨AM⁻¹, b⟩` (exact).
    pub fn linear_map_invertible(&self, m: &DMatrix<f64>) -> SetResult<HPolytope> {
        check_dim("linear_map_invertible", self.dim(), m.ncols())?;
        check_dim("linear_map_invertible", m.nrows(), m.ncols())?;
        let inv = m
            .clone()
            .try_inverse()
            .ok_or_else(|| SetError::Degenerate {
                op: "linear_map_invertible",
                detail: "the matrix is singular".into(),
            })?;
        HPolytope::new(&self.a * inv, self.b.clone())
    }
}

fn binomial(n: usize, k: usize) -> u128 {
    if k > n {
        return 0;
    }
    let k = k.min(n - k);
    (0..k).fold(1u128, |acc, i| acc * (n - i) as u128 / (i + 1) as u128)
}

/// Advances `comb` (strictly increasing indices < n) to the next k-combination.
fn next_combination(comb: &mut [usize], n: usize) -> bool {
    let k = comb.len();
    if k == 0 {
        return false;
    }
    let mut i = k;
    while i > 0 {
        i -= 1;
        if comb[i] < n - k + i {
            comb[i] += 1;
            for j in i + 1..k {
                comb[j] = comb[j - 1] + 1;
            }
            return true;
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn support_function_of_triangle() {
        // x ≥ 0, y ≥ 0, x + y ≤ 1.
        let p = HPolytope::from_rows(3, 2, &[-1.0, 0.0, 0.0, -1.0, 1.0, 1.0], &[0.0, 0.0, 1.0])
            .unwrap();
        let s = p
            .support_function(&DVector::from_column_slice(&[2.0, 1.0]))
            .unwrap();
        assert!((s - 2.0).abs() < 1e-8);
        let h = p.interval_hull().unwrap();
        assert!((h.upper()[0] - 1.0).abs() < 1e-7 && h.lower()[1] <= 0.0);
        let half = HPolytope::from_rows(1, 2, &[1.0, 0.0], &[0.0]).unwrap();
        assert_eq!(
            half.support_function(&DVector::from_column_slice(&[0.0, 1.0]))
                .unwrap(),
            f64::INFINITY
        );
        let empty = HPolytope::from_rows(2, 1, &[1.0, -1.0], &[-1.0, -1.0]).unwrap();
        assert!(empty.is_empty().unwrap());
        assert_eq!(
            empty.support_function(&DVector::from_column_slice(&[1.0])),
            Err(SetError::Empty)
        );
    }

    #[test]
    fn zonotope_h_representation_of_example_2_4() {
        let z = Zonotope::from_rows(&[0.0, 0.0], 2, 3, &[1.0, 3.0, 1.0, 2.0, 0.0, 1.0]).unwrap();
        let h = HPolytope::from_zonotope(&z).unwrap();
        assert_eq!(h.num_constraints(), 6);
        for v in z.vertex_candidates().unwrap() {
            assert!(h.contains_point(&v).unwrap());
        }
        assert!(
            !h.contains_point(&DVector::from_column_slice(&[5.0, 3.1]))
                .unwrap()
        );
    }

    #[test]
    fn flat_zonotope_h_representation() {
        // A segment in 3-D: 2 facet rows along the segment, 4 equality rows.
        let z = Zonotope::from_columns(&[1.0, 0.0, 0.0], &[&[1.0, 1.0, 0.0]]).unwrap();
        let h = HPolytope::from_zonotope(&z).unwrap();
        assert_eq!(h.num_constraints(), 6);
        assert!(
            h.contains_point(&DVector::from_column_slice(&[2.0, 1.0, 0.0]))
                .unwrap()
        );
        assert!(
            !h.contains_point(&DVector::from_column_slice(&[2.0, 1.0, 1e-6]))
                .unwrap()
        );
        assert!(
            !h.contains_point(&DVector::from_column_slice(&[2.1, 1.1, 0.0]))
                .unwrap()
        );
    }

    #[test]
    fn combinations_enumerate_all() {
        let mut c = vec![0, 1];
        let mut k = 1;
        while next_combination(&mut c, 5) {
            k += 1;
        }
        assert_eq!(k, 10);
        assert_eq!(binomial(5, 2), 10);
    }
}
