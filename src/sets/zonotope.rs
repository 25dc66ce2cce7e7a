//! Zonotopes `⟨c, G⟩ = {c + Gν | ν ∈ [−1,1]ᵐ}` (thesis Def. 2.22).

use nalgebra::{DMatrix, DVector};

use super::interval::IntervalMatrix;
use super::linalg::{
    abs_row_sums, abs_row_sums_continued, blkdiag, hcat, sandwich, select_columns,
};
use super::{IntervalBox, SetError, SetResult, check_dim, check_finite, check_finite_slice};

/// Most generators for which sign enumeration (2ᵐ points) is allowed.
pub const MAX_ENUMERATION_GENERATORS: usize = 24;

/// A zonotope with centre `c ∈ Rⁿ` and generator matrix `G ∈ R^{n×m}` (one generator per column).
#[derive(Debug, Clone, PartialEq)]
pub struct Zonotope {
    center: DVector<f64>,
    generators: DMatrix<f64>,
}

impl Zonotope {
    /// Checked constructor: `G` has `len(c)` rows, all entries finite, dimension ≥ 1.
    /// Zero generators (a point) are allowed.
    pub fn new(center: DVector<f64>, generators: DMatrix<f64>) -> SetResult<Self> {
        if center.is_empty() {
            return Err(SetError::Invalid("a zonotope needs dimension ≥ 1".into()));
        }
        check_dim(
            "zonotope generators (rows)",
            center.len(),
            generators.nrows(),
        )?;
        check_finite_slice("center", center.as_slice())?;
        check_finite_slice("generators", generators.as_slice())?;
        Ok(Zonotope { center, generators })
    }

    /// From a centre slice and generator columns.
    pub fn from_columns(center: &[f64], generators: &[&[f64]]) -> SetResult<Self> {
        let n = center.len();
        if let Some((k, g)) = generators.iter().enumerate().find(|(_, g)| g.len() != n) {
            return Err(SetError::Invalid(format!(
                "generator {k} has {} entries, expected {n}",
                g.len()
            )));
        }
        let g = DMatrix::from_fn(n, generators.len(), |i, j| generators[j][i]);
        Zonotope::new(DVector::from_column_slice(center), g)
    }

    /// From a centre and a generator matrix given row by row (as written in the thesis).
    pub fn from_rows(
        center: &[f64],
        rows: usize,
        cols: usize,
        g_row_major: &[f64],
    ) -> SetResult<Self> {
        if g_row_major.len() != rows * cols {
            return Err(SetError::Invalid(
                "generator data has the wrong length".into(),
            ));
        }
        Zonotope::new(
            DVector::from_column_slice(center),
            DMatrix::from_row_slice(rows, cols, g_row_major),
        )
    }

    /// The single point `c`.
    pub fn point(c: DVector<f64>) -> SetResult<Self> {
        let n = c.len();
        Zonotope::new(c, DMatrix::zeros(n, 0))
    }

    pub fn center(&self) -> &DVector<f64> {
        &self.center
    }
    pub fn generators(&self) -> &DMatrix<f64> {
        &self.generators
    }
    pub fn dim(&self) -> usize {
        self.center.len()
    }
    pub fn num_generators(&self) -> usize {
        self.generators.ncols()
    }
    /// Generator order `m / n`.
    pub fn order(&self) -> f64 {
        self.num_generators() as f64 / self.dim() as f64
    }

    pub(crate) fn from_parts_unchecked(center: DVector<f64>, generators: DMatrix<f64>) -> Self {
        debug_assert_eq!(center.len(), generators.nrows());
        Zonotope { center, generators }
    }

    /// `A⟨c, G⟩ = ⟨Ac, AG⟩` (thesis sec. 2.6.5); `A` may be rectangular.
    pub fn linear_map(&self, a: &DMatrix<f64>) -> SetResult<Zonotope> {
        check_dim("linear_map", self.dim(), a.ncols())?;
        check_finite("matrix", a.iter())?;
        Zonotope::new(a * &self.center, a * &self.generators)
    }

    /// `Z ⊕ {v}`.
    pub fn translate(&self, v: &DVector<f64>) -> SetResult<Zonotope> {
        check_dim("translate", self.dim(), v.len())?;
        Zonotope::new(&self.center + v, self.generators.clone())
    }

    /// [`translate`](Self::translate) consuming the zonotope: the same set, bit for bit,
    /// without copying the generator matrix.
    pub fn into_translated(self, v: &DVector<f64>) -> SetResult<Zonotope> {
        check_dim("translate", self.dim(), v.len())?;
        // The generators are finite already; only the centre sum can overflow.
        let center = &self.center + v;
        check_finite("center", center.iter())?;
        Ok(Zonotope::from_parts_unchecked(center, self.generators))
    }

    /// [`minkowski_sum`](Self::minkowski_sum) consuming the left operand: the same set, bit
    /// for bit, with `other`'s generators appended to this one's storage (no copy of it
    /// unless the allocation must move).
    pub fn into_minkowski_sum(self, other: &Zonotope) -> SetResult<Zonotope> {
        check_dim("minkowski_sum", self.dim(), other.dim())?;
        let center = &self.center + &other.center;
        check_finite("center", center.iter())?;
        let (n, m) = (self.dim(), self.num_generators() + other.num_generators());
        let mut data: Vec<f64> = self.generators.data.into();
        data.extend_from_slice(other.generators.as_slice());
        Ok(Zonotope::from_parts_unchecked(
            center,
            DMatrix::from_vec(n, m, data),
        ))
    }

    /// `⟨c, G⟩ ⊕ ⟨d, M⟩ = ⟨c + d, [G, M]⟩` (thesis sec. 2.6.5).
    pub fn minkowski_sum(&self, other: &Zonotope) -> SetResult<Zonotope> {
        check_dim("minkowski_sum", self.dim(), other.dim())?;
        // Both generator matrices are finite already; only the centre sum can overflow.
        let center = &self.center + &other.center;
        check_finite("center", center.iter())?;
        Ok(Zonotope::from_parts_unchecked(
            center,
            hcat(&self.generators, &other.generators),
        ))
    }

    /// `Z₁ × Z₂ = ⟨[c₁; c₂], blkdiag(G₁, G₂)⟩`.
    pub fn cartesian_product(&self, other: &Zonotope) -> Zonotope {
        let c = DVector::from_iterator(
            self.dim() + other.dim(),
            self.center.iter().chain(other.center.iter()).cloned(),
        );
        Zonotope::from_parts_unchecked(c, blkdiag(&self.generators, &other.generators))
    }

    /// Zonotope enclosing the convex hull of `Z₁ ∪ Z₂` (Girard's formula, CORA `enclose`):
    /// `⟨(c₁+c₂)/2, [(G₁+G₂)/2, (c₁−c₂)/2, (G₁−G₂)/2, G_rest]⟩`, where the extra generators of
    /// the zonotope with more of them are appended unchanged. With `λ = ±1`, `μ = ±ν` every
    /// point of either operand is reached, and the result is convex.
    pub fn enclose(&self, other: &Zonotope) -> SetResult<Zonotope> {
        check_dim("enclose", self.dim(), other.dim())?;
        let (a, b) = if self.num_generators() >= other.num_generators() {
            (self, other)
        } else {
            (other, self)
        };
        let k = b.num_generators();
        let ga = a.generators.columns(0, k);
        let gb = &b.generators;
        let plus = (ga + gb) * 0.5;
        let minus = (ga - gb) * 0.5;
        let diff = (&a.center - &b.center) * 0.5;
        // [plus, diff, minus, rest] in one allocation (column-major: the blocks' data in turn).
        let n = a.dim();
        let rest = &a.generators.as_slice()[k * n..];
        let mut data = Vec::with_capacity(plus.len() + n + minus.len() + rest.len());
        data.extend_from_slice(plus.as_slice());
        data.extend_from_slice(diff.as_slice());
        data.extend_from_slice(minus.as_slice());
        data.extend_from_slice(rest);
        let g = DMatrix::from_vec(n, data.len() / n, data);
        Ok(
            Zonotope::new(a.center.zip_map(&b.center, |x, y| 0.5 * x + 0.5 * y), g)?
                .without_zero_generators(),
        )
    }

    /// Outer approximation of the quadratic map `{x | xᵢ = zᵀQ⁽ⁱ⁾z, z ∈ Z}` (thesis Def. 2.14,
    /// [7, Lem. 1], CORA `quadMap`). With `Ẑ = [c, G]` and `M⁽ⁱ⁾ = ẐᵀQ⁽ⁱ⁾Ẑ`: centre
    /// `M₀₀ + ½ Σⱼ Mⱼⱼ`, squared generators `½ Mⱼⱼ` (as `νⱼ² ∈ [0, 1]`), mixed generators
    /// `Mⱼₖ + Mₖⱼ` for `j < k` (including the linear terms `j = 0`).
    pub fn quad_map(&self, q: &[DMatrix<f64>]) -> SetResult<Zonotope> {
        self.quad_map_impl(None, q)
    }

    /// Outer approximation of `{x | xᵢ = z₁ᵀQ⁽ⁱ⁾z₂, z₁ ∈ self, z₂ ∈ other}` with independent
    /// factors: every entry of `Ẑ₁ᵀQ⁽ⁱ⁾Ẑ₂` except (0,0) is a generator.
    pub fn quad_map_mixed(&self, other: &Zonotope, q: &[DMatrix<f64>]) -> SetResult<Zonotope> {
        self.quad_map_impl(Some(other), q)
    }

    fn quad_map_impl(&self, other: Option<&Zonotope>, q: &[DMatrix<f64>]) -> SetResult<Zonotope> {
        if q.is_empty() {
            return Err(SetError::Invalid(
                "quad_map needs at least one matrix".into(),
            ));
        }
        let rhs = other.unwrap_or(self);
        for qi in q {
            check_dim("quad_map (rows)", self.dim(), qi.nrows())?;
            check_dim("quad_map (columns)", rhs.dim(), qi.ncols())?;
            check_finite("quad_map matrix", qi.iter())?;
        }
        let zl = hcat(
            &DMatrix::from_column_slice(self.dim(), 1, self.center.as_slice()),
            &self.generators,
        );
        let zr = hcat(
            &DMatrix::from_column_slice(rhs.dim(), 1, rhs.center.as_slice()),
            &rhs.generators,
        );
        let (ml, mr) = (zl.ncols(), zr.ncols());
        let num_gens = if other.is_none() {
            (ml - 1) + (ml - 1) * ml / 2
        } else {
            ml * mr - 1
        };
        let nz: Vec<bool> = q.iter().map(|qi| qi.iter().any(|&v| v != 0.0)).collect();
        let mut c = DVector::zeros(q.len());
        let mut g = DMatrix::zeros(q.len(), num_gens);
        for (i, qi) in q.iter().enumerate() {
            if !nz[i] {
                continue;
            }
            let m = sandwich(&zl, qi, &zr);
            if other.is_none() {
                let mut col = 0;
                c[i] = m[(0, 0)];
                for j in 1..ml {
                    c[i] += 0.5 * m[(j, j)];
                    g[(i, col)] = 0.5 * m[(j, j)];
                    col += 1;
                }
                for j in 0..ml {
                    for k in (j + 1)..ml {
                        g[(i, col)] = m[(j, k)] + m[(k, j)];
                        col += 1;
                    }
                }
            } else {
                c[i] = m[(0, 0)];
                let mut col = 0;
                for j in 0..ml {
                    for k in 0..mr {
                        if j == 0 && k == 0 {
                            continue;
                        }
                        g[(i, col)] = m[(j, k)];
                        col += 1;
                    }
                }
            }
        }
        let z = Zonotope::new(c, g)?.without_zero_generators();
        // If only one output is non-zero, all generators act on the same coordinate: collapse
        // them into one (exact for a 1-D image, as in CORA).
        if nz.iter().filter(|&&b| b).count() <= 1 {
            return Ok(z.collapse_to_box_if_axis_aligned());
        }
        Ok(z)
    }

    /// If every generator has at most one non-zero coordinate and they all share it, merge them.
    fn collapse_to_box_if_axis_aligned(self) -> Zonotope {
        if self.num_generators() <= 1 {
            return self;
        }
        let r = abs_row_sums(&self.generators);
        let active: Vec<usize> = (0..self.dim()).filter(|&i| r[i] > 0.0).collect();
        if active.len() != 1 {
            return self;
        }
        let mut g = DMatrix::zeros(self.dim(), 1);
        g[(active[0], 0)] = r[active[0]];
        Zonotope::from_parts_unchecked(self.center, g)
    }

    /// Interval matrix times zonotope (Althoff's thesis; CORA `intervalMultiplication`):
    /// `M⟨c,G⟩ ⊆ ⟨M_c c, M_c G⟩ ⊕ ⟨0, diag(M_r(|c| + |G|1))⟩`.
    pub fn interval_matrix_map(&self, m: &IntervalMatrix) -> SetResult<Zonotope> {
        check_dim("interval_matrix_map", self.dim(), m.shape().1)?;
        let (mc, mr) = m.mid_rad();
        check_finite("interval matrix", mc.iter().chain(mr.iter()))?;
        let center = &mc * &self.center;
        let g = &mc * &self.generators;
        let spread = &mr * (self.center.abs() + abs_row_sums(&self.generators));
        let rows: Vec<usize> = (0..spread.len()).filter(|&i| spread[i] > 0.0).collect();
        let boxg = DMatrix::from_fn(spread.len(), rows.len(), |i, j| {
            if i == rows[j] { spread[i] } else { 0.0 }
        });
        Zonotope::new(center, hcat(&g, &boxg))
    }

    /// Tight box `[c − |G|1, c + |G|1]`.
    pub fn interval_hull(&self) -> IntervalBox {
        let r = abs_row_sums(&self.generators);
        IntervalBox::enclosing(&self.center - &r, &self.center + &r)
    }

    /// `self.minkowski_sum(other)?.interval_hull()`, bit for bit, without building the sum.
    pub fn interval_hull_of_sum(&self, other: &Zonotope) -> SetResult<IntervalBox> {
        check_dim("minkowski_sum", self.dim(), other.dim())?;
        let center = &self.center + &other.center;
        check_finite("center", center.iter())?;
        let r = abs_row_sums_continued(abs_row_sums(&self.generators), &other.generators);
        Ok(IntervalBox::enclosing(&center - &r, &center + &r))
    }

    /// `ρ_Z(l) = lᵀc + ‖Gᵀl‖₁` (thesis (2.30)).
    pub fn support_function(&self, l: &DVector<f64>) -> SetResult<f64> {
        check_dim("support_function", self.dim(), l.len())?;
        Ok(l.dot(&self.center) + (self.generators.transpose() * l).abs().sum())
    }

    /// A maximiser of `lᵀx` over Z: `c + G sign(Gᵀl)`.
    pub fn support_vector(&self, l: &DVector<f64>) -> SetResult<DVector<f64>> {
        check_dim("support_vector", self.dim(), l.len())?;
        let s = (self.generators.transpose() * l).map(|v| {
            if v > 0.0 {
                1.0
            } else if v < 0.0 {
                -1.0
            } else {
                0.0
            }
        });
        Ok(&self.center + &self.generators * s)
    }

    /// `ρ_Z(L)` for every row of `L`: `Lc + |LG|1`.
    pub fn support_function_rows(&self, l: &DMatrix<f64>) -> SetResult<DVector<f64>> {
        check_dim("support_function_rows", self.dim(), l.ncols())?;
        Ok(l * &self.center + abs_row_sums(&(l * &self.generators)))
    }

    /// Projection onto the given coordinates.
    pub fn project(&self, dims: &[usize]) -> SetResult<Zonotope> {
        if dims.is_empty() {
            return Err(SetError::Invalid(
                "project needs at least one dimension".into(),
            ));
        }
        if let Some(&d) = dims.iter().find(|&&d| d >= self.dim()) {
            return Err(SetError::Invalid(format!(
                "dimension {d} out of range 0..{}",
                self.dim()
            )));
        }
        let c = DVector::from_iterator(dims.len(), dims.iter().map(|&d| self.center[d]));
        let g = DMatrix::from_fn(dims.len(), self.num_generators(), |i, j| {
            self.generators[(dims[i], j)]
        });
        Ok(Zonotope::from_parts_unchecked(c, g))
    }

    /// Vertices of the 2-D projection onto `(dims.0, dims.1)` in counter-clockwise order
    /// (for plots). A point gives one vertex, a segment two.
    pub fn polygon(&self, dims: (usize, usize)) -> SetResult<Vec<[f64; 2]>> {
        let z = self.project(&[dims.0, dims.1])?.delete_zero_generators();
        let c = [z.center[0], z.center[1]];
        if z.num_generators() == 0 {
            return Ok(vec![c]);
        }
        // Orient every generator into the upper half-plane, sort by angle.
        let mut gens: Vec<[f64; 2]> = z
            .generators
            .column_iter()
            .map(|g| {
                let (x, y) = (g[0], g[1]);
                if y < 0.0 || (y == 0.0 && x < 0.0) {
                    [-x, -y]
                } else {
                    [x, y]
                }
            })
            .collect();
        gens.sort_by(|a, b| a[1].atan2(a[0]).total_cmp(&b[1].atan2(b[0])));
        // Lowest point: c − Σ g (all oriented upwards); walk the edges 2g in angle order.
        let sum = gens
            .iter()
            .fold([0.0, 0.0], |s, g| [s[0] + g[0], s[1] + g[1]]);
        let mut p = [c[0] - sum[0], c[1] - sum[1]];
        let mut out = vec![p];
        for g in gens
            .iter()
            .chain(gens.iter())
            .take(2 * gens.len())
            .enumerate()
        {
            let (k, g) = g;
            let s = if k < gens.len() { 2.0 } else { -2.0 };
            p = [p[0] + s * g[0], p[1] + s * g[1]];
            out.push(p);
        }
        out.pop(); // back at the start
        // Merge collinear consecutive edges produced by parallel generators.
        dedup_collinear(&mut out);
        Ok(out)
    }

    /// Removes all-zero generators.
    pub fn delete_zero_generators(&self) -> Zonotope {
        let keep = self.nonzero_generators();
        if keep.len() == self.num_generators() {
            return self.clone();
        }
        Zonotope::from_parts_unchecked(self.center.clone(), select_columns(&self.generators, &keep))
    }

    /// [`Zonotope::delete_zero_generators`] of an owned zonotope: nothing is copied when no
    /// generator is zero.
    pub fn without_zero_generators(self) -> Zonotope {
        let keep = self.nonzero_generators();
        if keep.len() == self.num_generators() {
            return self;
        }
        let generators = select_columns(&self.generators, &keep);
        Zonotope::from_parts_unchecked(self.center, generators)
    }

    /// Indices of the generators with a non-zero entry.
    fn nonzero_generators(&self) -> Vec<usize> {
        self.generators
            .as_slice()
            .chunks_exact(self.dim())
            .enumerate()
            .filter(|(_, c)| c.iter().any(|&v| v != 0.0))
            .map(|(j, _)| j)
            .collect()
    }

    /// Merges parallel generators (`|cos ∠(gᵢ, gⱼ)| ≥ 1 − tol`) into one: `g + sign(gᵀh) h`.
    /// Exact for exactly parallel generators; for nearly parallel ones the merged generator is
    /// enlarged by the rejection of `h` from `g` (added as a box), so the result stays an
    /// outer approximation.
    pub fn delete_aligned_generators(&self, tol: f64) -> Zonotope {
        let z = self.delete_zero_generators();
        let m = z.num_generators();
        let norms: Vec<f64> = z.generators.column_iter().map(|g| g.norm()).collect();
        let mut used = vec![false; m];
        let mut merged: Vec<DVector<f64>> = Vec::new();
        let mut slack = DVector::zeros(z.dim());
        for i in 0..m {
            if used[i] {
                continue;
            }
            used[i] = true;
            let gi = z.generators.column(i).into_owned();
            let unit = &gi / norms[i];
            let mut acc = gi.clone();
            for j in (i + 1)..m {
                if used[j] {
                    continue;
                }
                let gj = z.generators.column(j);
                let cos = unit.dot(&gj) / norms[j];
                if cos.abs() >= 1.0 - tol {
                    used[j] = true;
                    let along = unit.dot(&gj);
                    // gj = along·unit + rejection; the rejection is boxed.
                    let rejection = gj - &unit * along;
                    // Below a few ulps the rejection is rounding noise of `along`, not geometry.
                    if rejection.norm() > 4.0 * f64::EPSILON * norms[j] {
                        slack += rejection.abs();
                    }
                    acc += &unit * along.abs();
                }
            }
            merged.push(acc);
        }
        let g = if merged.is_empty() {
            DMatrix::zeros(z.dim(), 0)
        } else {
            DMatrix::from_columns(&merged)
        };
        let rows: Vec<usize> = (0..z.dim()).filter(|&i| slack[i] > 0.0).collect();
        let boxg = DMatrix::from_fn(z.dim(), rows.len(), |i, j| {
            if i == rows[j] { slack[i] } else { 0.0 }
        });
        Zonotope::from_parts_unchecked(z.center, hcat(&g, &boxg))
    }

    /// Exact split along generator `j`: `Z = Z₁ ∪ Z₂` with `Zₖ = ⟨c ∓ gⱼ/2, [G₋ⱼ, gⱼ/2]⟩`.
    pub fn split(&self, j: usize) -> SetResult<(Zonotope, Zonotope)> {
        if j >= self.num_generators() {
            return Err(SetError::Invalid(format!(
                "generator {j} out of range 0..{}",
                self.num_generators()
            )));
        }
        let half = self.generators.column(j) * 0.5;
        let mut g = self.generators.clone();
        g.column_mut(j).copy_from(&half);
        Ok((
            Zonotope::from_parts_unchecked(&self.center - &half, g.clone()),
            Zonotope::from_parts_unchecked(&self.center + &half, g),
        ))
    }

    /// Exact split along the longest generator (2-norm).
    pub fn split_longest(&self) -> SetResult<(Zonotope, Zonotope)> {
        let j = (0..self.num_generators())
            .max_by(|&a, &b| {
                self.generators
                    .column(a)
                    .norm()
                    .total_cmp(&self.generators.column(b).norm())
            })
            .ok_or_else(|| SetError::Invalid("a point cannot be split".into()))?;
        self.split(j)
    }

    /// All `c + Gβ`, `β ∈ {±1}ᵐ` (a superset of the vertices), for `m ≤ MAX_ENUMERATION_GENERATORS`.
    pub fn vertex_candidates(&self) -> SetResult<Vec<DVector<f64>>> {
        let z = self.delete_zero_generators();
        let m = z.num_generators();
        if m > MAX_ENUMERATION_GENERATORS {
            return Err(SetError::TooLarge {
                op: "vertex enumeration",
                detail: format!("{m} generators > {MAX_ENUMERATION_GENERATORS}"),
            });
        }
        let mut out = Vec::with_capacity(1 << m);
        for mask in 0u64..(1u64 << m) {
            let mut p = z.center.clone();
            for j in 0..m {
                let s = if mask >> j & 1 == 1 { 1.0 } else { -1.0 };
                p.axpy(s, &z.generators.column(j), 1.0);
            }
            out.push(p);
        }
        Ok(out)
    }

    /// The point `c + Gν` for factor values `ν`.
    pub fn point_at(&self, nu: &DVector<f64>) -> SetResult<DVector<f64>> {
        check_dim("point_at", self.num_generators(), nu.len())?;
        Ok(&self.center + &self.generators * nu)
    }
}

fn dedup_collinear(pts: &mut Vec<[f64; 2]>) {
    if pts.len() < 3 {
        pts.dedup_by(|a, b| a == b);
        return;
    }
    let scale = pts
        .iter()
        .fold(0.0_f64, |s, p| s.max(p[0].abs()).max(p[1].abs()))
        .max(1.0);
    let mut changed = true;
    while changed && pts.len() > 2 {
        changed = false;
        let n = pts.len();
        for k in 0..n {
            let (a, b, c) = (pts[(k + n - 1) % n], pts[k], pts[(k + 1) % n]);
            let cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
            if cross.abs() <= 1e-14 * scale * scale {
                pts.remove(k);
                changed = true;
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ex24() -> Zonotope {
        // Thesis Example 2.4: ⟨0, [[1,3,1],[2,0,1]]⟩.
        Zonotope::from_rows(&[0.0, 0.0], 2, 3, &[1.0, 3.0, 1.0, 2.0, 0.0, 1.0]).unwrap()
    }

    #[test]
    fn checked_constructor() {
        assert!(Zonotope::from_rows(&[0.0, 0.0], 3, 1, &[1.0, 2.0, 3.0]).is_err());
        assert!(Zonotope::from_rows(&[f64::NAN, 0.0], 2, 1, &[1.0, 2.0]).is_err());
        assert!(Zonotope::from_columns(&[], &[]).is_err());
        assert!(Zonotope::from_columns(&[0.0, 0.0], &[&[1.0]]).is_err());
    }

    /// The consuming forms give the borrowed forms' sets bit for bit, on the thesis' Ex. 2.4
    /// and a zonotope without generators; their errors are the same.
    #[test]
    fn consuming_sum_and_translation_equal_the_borrowed_ones() {
        let a = ex24();
        let b = Zonotope::from_rows(&[1.5, -0.25], 2, 2, &[0.5, 0.0, -1.0, 2.0]).unwrap();
        let point = Zonotope::new(DVector::from_vec(vec![3.0, 4.0]), DMatrix::zeros(2, 0)).unwrap();
        for (x, y) in [
            (&a, &b),
            (&b, &a),
            (&point, &a),
            (&a, &point),
            (&point, &point),
        ] {
            let sum = x.clone().into_minkowski_sum(y).unwrap();
            assert_eq!(sum, x.minkowski_sum(y).unwrap());
            assert_eq!(
                sum.num_generators(),
                x.num_generators() + y.num_generators()
            );
        }
        let v = DVector::from_vec(vec![0.1, -7.0]);
        assert_eq!(
            a.clone().into_translated(&v).unwrap(),
            a.translate(&v).unwrap()
        );
        assert_eq!(a.clone().into_translated(&v).unwrap().center()[1], -7.0);
        let wrong = DVector::from_vec(vec![1.0]);
        assert!(a.clone().into_translated(&wrong).is_err());
        let three = Zonotope::from_rows(&[0.0; 3], 3, 1, &[1.0, 2.0, 3.0]).unwrap();
        assert!(a.clone().into_minkowski_sum(&three).is_err());
        let huge = DVector::from_vec(vec![f64::MAX, 0.0]);
        let far = Zonotope::new(huge.clone(), DMatrix::zeros(2, 0)).unwrap();
        assert!(far.clone().into_translated(&huge).is_err());
        assert!(far.clone().into_minkowski_sum(&far).is_err());
    }

    #[test]
    fn hull_of_a_sum_equals_the_hull_of_the_built_sum_bit_for_bit() {
        let mut x = 0.37_f64;
        let mut next = || {
            x = (x * 9.17 + 0.31).fract();
            (x - 0.5) * 10f64.powi((x * 7.0) as i32 - 3)
        };
        for (m1, m2) in [(5, 300), (0, 4), (7, 0), (40, 41)] {
            let a = Zonotope::new(
                DVector::from_fn(6, |_, _| next()),
                DMatrix::from_fn(6, m1, |_, _| next()),
            )
            .unwrap();
            let b = Zonotope::new(
                DVector::from_fn(6, |_, _| next()),
                DMatrix::from_fn(6, m2, |_, _| next()),
            )
            .unwrap();
            assert_eq!(
                a.interval_hull_of_sum(&b).unwrap(),
                a.minkowski_sum(&b).unwrap().interval_hull()
            );
        }
        assert!(
            ex24()
                .interval_hull_of_sum(&Zonotope::point(DVector::zeros(3)).unwrap())
                .is_err()
        );
    }

    #[test]
    fn support_function_and_hull_of_example_2_4() {
        let z = ex24();
        let h = z.interval_hull();
        assert_eq!(h.upper().as_slice(), &[5.0, 3.0]);
        let l = DVector::from_column_slice(&[1.0, 1.0]);
        assert_eq!(z.support_function(&l).unwrap(), 3.0 + 3.0 + 2.0);
        let v = z.support_vector(&l).unwrap();
        assert_eq!(v.as_slice(), &[5.0, 3.0]);
    }

    #[test]
    fn polygon_of_example_2_4_has_six_vertices() {
        let p = ex24().polygon((0, 1)).unwrap();
        assert_eq!(p.len(), 6);
        // Counter-clockwise: positive signed area = zonotope area Σ_{j<k} 4|det(gj, gk)|.
        let area: f64 = (0..p.len())
            .map(|k| {
                let (a, b) = (p[k], p[(k + 1) % p.len()]);
                a[0] * b[1] - a[1] * b[0]
            })
            .sum::<f64>()
            * 0.5;
        let expected = 4.0
            * ((1.0f64 * 0.0 - 3.0 * 2.0).abs()
                + (1.0f64 * 1.0 - 1.0 * 2.0).abs()
                + (3.0f64 * 1.0 - 1.0 * 0.0).abs());
        assert!((area - expected).abs() < 1e-12, "area {area} vs {expected}");
    }

    #[test]
    fn enclose_contains_both_operands() {
        let a = ex24();
        let b = Zonotope::from_columns(&[4.0, 1.0], &[&[0.5, 0.0]]).unwrap();
        let e = a.enclose(&b).unwrap();
        for l in [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.3], [0.2, -1.0]] {
            let l = DVector::from_column_slice(&l);
            let s = e.support_function(&l).unwrap();
            assert!(s >= a.support_function(&l).unwrap() - 1e-12);
            assert!(s >= b.support_function(&l).unwrap() - 1e-12);
        }
    }

    #[test]
    fn quad_map_of_a_segment_is_exact_range() {
        // z = 1 + ν, x = z² ∈ [0, 4]: centre 1 + ½, squared gen ½, linear gen 2 → [-1, 4].
        let z = Zonotope::from_columns(&[1.0], &[&[1.0]]).unwrap();
        let q = z.quad_map(&[DMatrix::from_element(1, 1, 1.0)]).unwrap();
        let h = q.interval_hull();
        assert!((h.lower()[0] + 1.0).abs() < 1e-12 && (h.upper()[0] - 4.0).abs() < 1e-12);
    }

    #[test]
    fn delete_aligned_merges_parallel_generators() {
        let z = Zonotope::from_columns(&[0.0, 0.0], &[&[1.0, 1.0], &[-2.0, -2.0], &[1.0, 0.0]])
            .unwrap();
        let r = z.delete_aligned_generators(1e-12);
        assert_eq!(r.num_generators(), 2);
        assert!(
            (r.support_function(&DVector::from_column_slice(&[1.0, 1.0]))
                .unwrap()
                - 7.0)
                .abs()
                < 1e-12
        );
    }

    #[test]
    fn split_is_exact_union() {
        let z = ex24();
        let (a, b) = z.split(1).unwrap();
        let l = DVector::from_column_slice(&[1.0, 0.0]);
        let s = a
            .support_function(&l)
            .unwrap()
            .max(b.support_function(&l).unwrap());
        assert_eq!(s, z.support_function(&l).unwrap());
    }

    #[test]
    fn interval_matrix_map_of_hand_example() {
        // [0.9, 1.1] · ⟨2, [1]⟩ ⊆ ⟨2, [1]⟩ ⊕ ⟨0, 0.1·3⟩ → [0.7, 3.3].
        let z = Zonotope::from_columns(&[2.0], &[&[1.0]]).unwrap();
        let m = IntervalMatrix::from_mid_rad(
            &DMatrix::from_element(1, 1, 1.0),
            &DMatrix::from_element(1, 1, 0.1),
        )
        .unwrap();
        let r = z.interval_matrix_map(&m).unwrap().interval_hull();
        assert!((r.lower()[0] - 0.7).abs() < 1e-12 && (r.upper()[0] - 3.3).abs() < 1e-12);
    }
}
