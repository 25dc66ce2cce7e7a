//! Set containment (thesis sec. 4.2; spec §10).
//!
//! Answers are tri-state where the test is only sufficient. Stated tolerances:
//! * closed-form checks (support functions, Prop. 4.6) accept `ρ ≤ b + SUPPORT_TOL·scale`,
//!   `scale = 1 + |b| + |terms|`: the f64 evaluation error, nothing more;
//! * LP-based checks accept a factor norm `t ≤ 1 + LP_TOL`; Clarabel runs at 1e-10.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::linalg::{range_and_complement, symmetrize};
use super::{
    Ellipsoid, HPolytope, IntervalBox, PolyZonotope, SetError, SetResult, Zonotope, check_dim,
};
use crate::optim::{ConicProblem, ConicSettings, OptimError};
use crate::rng::SplitMix64;

/// Relative tolerance of closed-form support-function comparisons.
pub const SUPPORT_TOL: f64 = 1e-12;
/// Tolerance on the factor norm in LP-based checks.
pub const LP_TOL: f64 = 1e-8;
/// Most LPs the exact zonotope-in-zonotope check may solve by vertex enumeration.
pub const MAX_EXACT_VERTEX_LPS: usize = 1 << 14;

/// Result of a containment check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Containment {
    Contained,
    NotContained,
    /// The sufficient test failed and no counterexample was found.
    Unknown,
}

impl Containment {
    pub fn is_contained(self) -> bool {
        self == Containment::Contained
    }
}

/// Answer of [`Zonotope::containment_norm_lp`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ContainmentNorm {
    /// The LP optimum `s`.
    Norm(f64),
    /// The LP is infeasible (the inner set is not in the outer set's affine hull, or rounding).
    Infeasible,
    /// The outer set is a point: decided exactly.
    Exact(bool),
}

fn support_ok(rho: f64, b: f64, terms: f64) -> bool {
    rho <= b + SUPPORT_TOL * (1.0 + b.abs() + terms)
}

/// A cheap upper bound of the factor norm `min{‖ν‖∞ | c + Gν = p}` for repeated point queries
/// on one zonotope: the minimum-2-norm factors `ν = Gᵀ(GGᵀ)⁻¹(p − c)` reproduce `p` when `G`
/// has full row rank, so `‖ν‖∞` bounds the factor norm from above. Exact LPs are needed only
/// when the bound exceeds 1.
#[derive(Debug, Clone)]
pub struct FactorNormBound {
    center: DVector<f64>,
    /// `Gᵀ(GGᵀ)⁻¹`, `None` when `GGᵀ` is not positive definite.
    pseudo_inverse: Option<DMatrix<f64>>,
}

impl FactorNormBound {
    pub fn new(z: &Zonotope) -> FactorNormBound {
        let g = z.generators();
        let pseudo_inverse = (g * g.transpose())
            .cholesky()
            .map(|c| g.transpose() * c.inverse());
        FactorNormBound {
            center: z.center().clone(),
            pseudo_inverse,
        }
    }

    /// `‖Gᵀ(GGᵀ)⁻¹(p − c)‖∞ ≥` the factor norm of `p`, or `None` for flat zonotopes.
    pub fn upper(&self, p: &DVector<f64>) -> Option<f64> {
        let pi = self.pseudo_inverse.as_ref()?;
        if p.len() != self.center.len() {
            return None;
        }
        Some((pi * (p - &self.center)).amax())
    }

    /// `true` if alternating projections between `{ν | Gν = p − c}` and `[−0.99, 0.99]^m` reach a
    /// factor vector in the box within `iterations` (then `p ∈ Z`, up to a residual of
    /// `1e-12·scale` re-checked at the end); `false` means "not shown", not "outside".
    pub fn shows_inside(&self, z: &Zonotope, p: &DVector<f64>, iterations: usize) -> bool {
        let Some(pi) = self.pseudo_inverse.as_ref() else {
            return false;
        };
        if p.len() != self.center.len() {
            return false;
        }
        let g = z.generators();
        let d = p - &self.center;
        let scale = 1.0 + d.amax() + g.amax() * g.ncols() as f64;
        let mut nu = pi * &d;
        for _ in 0..iterations {
            if nu.amax() <= 1.0 {
                let residual = (g * &nu - &d).amax();
                return residual <= 1e-12 * scale;
            }
            // Projecting onto a slightly smaller box makes the iterates, which approach the
            // intersection from outside, enter [−1, 1]^m for points with factor norm < 0.99.
            nu.apply(|v| *v = v.clamp(-0.99, 0.99));
            nu += pi * (&d - g * &nu);
        }
        false
    }
}

impl Zonotope {
    /// Exact point containment: `min ‖ν‖∞ s.t. Gν = p − c` (an LP) is at most `1 + LP_TOL`.
    /// Flat zonotopes are handled in the range of G; off the affine hull (beyond
    /// `1e-9·scale`) the answer is `false`.
    pub fn contains_point(&self, p: &DVector<f64>) -> SetResult<bool> {
        check_dim("contains_point", self.dim(), p.len())?;
        // Quick exit through the box hull (a necessary condition).
        let scale =
            1.0 + self.center().amax() + self.generators().amax() * self.num_generators() as f64;
        if !self.interval_hull().contains_point_tol(p, 1e-9 * scale) {
            return Ok(false);
        }
        Ok(self.factor_norm_of(p)? <= 1.0 + LP_TOL)
    }

    /// `min{‖ν‖∞ | c + Gν = p}` (`+∞` if `p` is off the affine hull).
    pub fn factor_norm_of(&self, p: &DVector<f64>) -> SetResult<f64> {
        check_dim("factor_norm_of", self.dim(), p.len())?;
        let z = self.delete_zero_generators();
        let d = p - z.center();
        let scale = 1.0 + z.center().amax() + z.generators().amax() * z.num_generators() as f64;
        let (range, compl) = range_and_complement(z.generators());
        if compl.ncols() > 0 && (compl.transpose() * &d).amax() > 1e-9 * scale {
            return Ok(f64::INFINITY);
        }
        let m = z.num_generators();
        if m == 0 {
            return Ok(0.0);
        }
        let gr = range.transpose() * z.generators();
        let dr = range.transpose() * &d;
        let mut lp = ConicProblem::new(m + 1);
        lp.add_cost(m, 1.0);
        for i in 0..gr.nrows() {
            let row: Vec<(usize, f64)> = (0..m)
                .filter(|&j| gr[(i, j)] != 0.0)
                .map(|j| (j, gr[(i, j)]))
                .collect();
            lp.add_eq(row, dr[i]);
        }
        for j in 0..m {
            lp.add_le(vec![(j, 1.0), (m, -1.0)], 0.0);
            lp.add_le(vec![(j, -1.0), (m, -1.0)], 0.0);
        }
        match lp.solve(&ConicSettings::default()) {
            Ok(s) => Ok(s.x[m].max(0.0)),
            Err(OptimError::Infeasible { .. }) => Ok(f64::INFINITY),
            Err(e) => Err(e.into()),
        }
    }

    /// Exact check `self ⊆ poly` (thesis Prop. 4.6): `Ac + |AG|1 ≤ b`.
    pub fn is_subset_of_hpolytope(&self, poly: &HPolytope) -> SetResult<bool> {
        check_dim("is_subset_of_hpolytope", self.dim(), poly.dim())?;
        let ac = poly.a() * self.center();
        let ag = (poly.a() * self.generators()).abs();
        Ok((0..poly.num_constraints()).all(|i| {
            let spread: f64 = ag.row(i).sum();
            support_ok(ac[i] + spread, poly.b()[i], ac[i].abs() + spread)
        }))
    }

    /// Sufficient check `self ⊆ outer` (thesis Prop. 4.5 with the row-sum norm, spec §10.1):
    /// `∃Γ, β: X = YΓ, ȳ − x̄ = Yβ, ‖[Γ, β]‖∞ ≤ 1`. Minimises the induced norm, so the
    /// margin is available. Before the LP, cheap necessary conditions (box hulls, support
    /// vectors of the inner set in a few directions) may prove `NotContained`.
    pub fn is_subset_of_zonotope_lp(&self, outer: &Zonotope) -> SetResult<Containment> {
        check_dim("is_subset_of_zonotope", self.dim(), outer.dim())?;
        if self.refuted_by_samples(outer)? {
            return Ok(Containment::NotContained);
        }
        match self.containment_norm_lp(outer)? {
            ContainmentNorm::Norm(s) if s <= 1.0 + LP_TOL => Ok(Containment::Contained),
            ContainmentNorm::Norm(_) | ContainmentNorm::Infeasible => Ok(Containment::Unknown),
            ContainmentNorm::Exact(contained) => Ok(if contained {
                Containment::Contained
            } else {
                Containment::NotContained
            }),
        }
    }

    /// The optimum `s = min ‖[Γ, β]‖∞` of Prop. 4.5's LP: `self ⊆ c_o + s·(outer − c_o)`
    /// whenever the LP is feasible (so `s ≤ 1` proves containment and `1 − s` is a margin
    /// by which `self` could grow about the outer centre). An outer set without generators
    /// is answered exactly.
    pub fn containment_norm_lp(&self, outer: &Zonotope) -> SetResult<ContainmentNorm> {
        check_dim("containment_norm_lp", self.dim(), outer.dim())?;
        let x = self.delete_zero_generators();
        let y = outer.delete_zero_generators();
        let (n, m, q) = (x.dim(), x.num_generators(), y.num_generators());
        if q == 0 {
            let same = (x.center() - y.center()).amax() <= 1e-12 * (1.0 + y.center().amax());
            return Ok(ContainmentNorm::Exact(m == 0 && same));
        }
        // Variables: Γ (q×m, column-major: Γ_ij at i + q j), β (q), T (q×m), t (q), s.
        let (g0, b0, t0, tt0) = (0, q * m, q * m + q, 2 * q * m + q);
        let s = 2 * q * m + 2 * q;
        let mut lp = ConicProblem::new(s + 1);
        lp.add_cost(s, 1.0);
        let yg = y.generators();
        for col in 0..m {
            for r in 0..n {
                let row: Vec<(usize, f64)> = (0..q)
                    .filter(|&i| yg[(r, i)] != 0.0)
                    .map(|i| (g0 + i + q * col, yg[(r, i)]))
                    .collect();
                lp.add_eq(row, x.generators()[(r, col)]);
            }
        }
        let shift = y.center() - x.center();
        for r in 0..n {
            let row: Vec<(usize, f64)> = (0..q)
                .filter(|&i| yg[(r, i)] != 0.0)
                .map(|i| (b0 + i, yg[(r, i)]))
                .collect();
            lp.add_eq(row, shift[r]);
        }
        for i in 0..q {
            for j in 0..m {
                let (gv, tv) = (g0 + i + q * j, t0 + i + q * j);
                lp.add_le(vec![(gv, 1.0), (tv, -1.0)], 0.0);
                lp.add_le(vec![(gv, -1.0), (tv, -1.0)], 0.0);
            }
            lp.add_le(vec![(b0 + i, 1.0), (tt0 + i, -1.0)], 0.0);
            lp.add_le(vec![(b0 + i, -1.0), (tt0 + i, -1.0)], 0.0);
            let mut row: Vec<(usize, f64)> = (0..m).map(|j| (t0 + i + q * j, 1.0)).collect();
            row.push((tt0 + i, 1.0));
            row.push((s, -1.0));
            lp.add_le(row, 0.0);
        }
        match lp.solve(&ConicSettings::default()) {
            Ok(sol) => Ok(ContainmentNorm::Norm(sol.x[s])),
            Err(OptimError::Infeasible { .. }) => Ok(ContainmentNorm::Infeasible),
            Err(e) => Err(e.into()),
        }
    }

    /// Cheap necessary conditions: does a support vector of `self` (in the axis directions and a
    /// few seeded random ones) lie outside `outer`?
    fn refuted_by_samples(&self, outer: &Zonotope) -> SetResult<bool> {
        let (hi, ho) = (self.interval_hull(), outer.interval_hull());
        let scale = 1.0 + ho.upper().amax().max(ho.lower().amax());
        for i in 0..self.dim() {
            if hi.upper()[i] > ho.upper()[i] + 1e-9 * scale
                || hi.lower()[i] < ho.lower()[i] - 1e-9 * scale
            {
                return Ok(true);
            }
        }
        let mut rng = SplitMix64::new(0x5eed);
        for _ in 0..4 {
            let l = DVector::from_fn(self.dim(), |_, _| rng.normal());
            if !outer.contains_point(&self.support_vector(&l)?)? {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Exact check `self ⊆ outer`: through the facets of `outer` when its H-representation is
    /// small, otherwise by testing the `2ᵐ` vertex candidates of `self` with point LPs.
    /// `TooLarge` when neither fits the caps.
    pub fn is_subset_of_zonotope_exact(&self, outer: &Zonotope) -> SetResult<bool> {
        check_dim("is_subset_of_zonotope_exact", self.dim(), outer.dim())?;
        match HPolytope::from_zonotope(outer) {
            Ok(h) => return self.is_subset_of_hpolytope_geometric(&h),
            Err(SetError::TooLarge { .. }) => {}
            Err(e) => return Err(e),
        }
        let inner = self.delete_aligned_generators(0.0);
        if inner.num_generators() > 14 || (1usize << inner.num_generators()) > MAX_EXACT_VERTEX_LPS
        {
            return Err(SetError::TooLarge {
                op: "exact zonotope containment",
                detail: "outer facets and inner vertices both exceed their caps".into(),
            });
        }
        for v in inner.vertex_candidates()? {
            if !outer.contains_point(&v)? {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// `self ⊆ H` where `H` came from an exact H-representation (with equality pairs for flat
    /// sets): uses the relative geometric tolerance of point containment.
    fn is_subset_of_hpolytope_geometric(&self, h: &HPolytope) -> SetResult<bool> {
        let rho = self.support_function_rows(h.a())?;
        let scale =
            1.0 + self.center().amax() + self.interval_hull().radius().amax() + h.b().amax();
        Ok((0..h.num_constraints()).all(|i| rho[i] <= h.b()[i] + 1e-9 * scale))
    }
}

impl IntervalBox {
    /// Exact `self ⊆ P` via vertices' support: `ρ_box(aᵢ) ≤ bᵢ`.
    pub fn is_subset_of_hpolytope(&self, poly: &HPolytope) -> SetResult<bool> {
        self.to_zonotope().is_subset_of_hpolytope(poly)
    }
}

impl Ellipsoid {
    /// Exact `self ⊆ P`: `ρ_E(aᵢ) ≤ bᵢ` for every row.
    pub fn is_subset_of_hpolytope(&self, poly: &HPolytope) -> SetResult<bool> {
        check_dim("is_subset_of_hpolytope", self.dim(), poly.dim())?;
        Ok((0..poly.num_constraints()).all(|i| {
            let a = poly.a().row(i).transpose();
            let lin = a.dot(self.center());
            let spread = a.dot(&(self.shape() * &a)).max(0.0).sqrt();
            support_ok(lin + spread, poly.b()[i], lin.abs() + spread)
        }))
    }

    /// Exact `self ⊆ other` for ellipsoids with `other` non-degenerate: after mapping `other`
    /// to the unit ball (`y = L⁻¹(x − q₂)`, `Q₂ = LLᵀ`), containment of `⟨q, Q⟩` in the ball is
    /// `max_{‖u‖≤1} ‖q + Su‖ ≤ 1` (S = √Q), decided by bisection-free S-lemma bound:
    /// sufficient and necessary via the SDP-free scalar search over `λ_max`.
    pub fn is_subset_of_ellipsoid(&self, other: &Ellipsoid) -> SetResult<bool> {
        check_dim("is_subset_of_ellipsoid", self.dim(), other.dim())?;
        let chol = other
            .shape()
            .clone()
            .cholesky()
            .ok_or_else(|| SetError::Degenerate {
                op: "is_subset_of_ellipsoid",
                detail: "the outer ellipsoid must be non-degenerate".into(),
            })?;
        let linv = chol.l().try_inverse().ok_or_else(|| SetError::Degenerate {
            op: "is_subset_of_ellipsoid",
            detail: "singular outer shape".into(),
        })?;
        let q = &linv * (self.center() - other.center());
        let s = symmetrize(&(&linv * self.shape() * linv.transpose()));
        Ok(max_norm_over_ellipsoid(&q, &s) <= 1.0 + 1e-9)
    }
}

/// `max{‖q + v‖₂ | vᵀS⁺v ≤ 1, v ∈ range S}` for PSD `S`: the farthest point of `⟨q, S⟩` from 0.
/// Solved exactly through the secular equation of the trust-region problem
/// `max ‖q + S^{1/2}u‖² s.t. ‖u‖ ≤ 1` in the eigenbasis of `S`.
fn max_norm_over_ellipsoid(q: &DVector<f64>, s: &DMatrix<f64>) -> f64 {
    let e = s.clone().symmetric_eigen();
    let lam: Vec<f64> = e.eigenvalues.iter().map(|l| l.max(0.0)).collect();
    let w = e.eigenvectors.transpose() * q; // q in the eigenbasis
    // maximise Σ (wᵢ + √λᵢ uᵢ)² over ‖u‖ ≤ 1. Stationarity: uᵢ = √λᵢ wᵢ / (μ − λᵢ), μ ≥ λ_max.
    let lmax = lam.iter().cloned().fold(0.0, f64::max);
    if lmax == 0.0 {
        return q.norm();
    }
    let norm_u = |mu: f64| -> f64 {
        lam.iter()
            .zip(w.iter())
            .map(|(l, wi)| l * wi * wi / ((mu - l) * (mu - l)))
            .sum::<f64>()
            .sqrt()
    };
    let value = |mu: f64| -> f64 {
        lam.iter()
            .zip(w.iter())
            .map(|(l, wi)| {
                let u = l.sqrt() * wi / (mu - l);
                (wi + l.sqrt() * u).powi(2)
            })
            .sum::<f64>()
    };
    // Bisection on μ > λ_max for ‖u(μ)‖ = 1 (monotone decreasing in μ).
    let mut lo = lmax * (1.0 + 1e-15) + 1e-300;
    let mut hi = lmax + (lmax.sqrt() * q.norm() + lmax).max(1e-300) * 2.0 + 1.0;
    while norm_u(hi) > 1.0 {
        hi *= 2.0;
    }
    let mut best = value(hi);
    if norm_u(lo) > 1.0 {
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if norm_u(mid) > 1.0 {
                lo = mid
            } else {
                hi = mid
            }
        }
        best = best.max(value(hi));
    }
    // Hard case (w ⟂ top eigenspace): the maximiser adds a component along the top eigenvector.
    let top: Vec<usize> = (0..lam.len())
        .filter(|&i| lam[i] >= lmax * (1.0 - 1e-12))
        .collect();
    let others_u2: f64 = (0..lam.len())
        .filter(|i| !top.contains(i))
        .map(|i| lam[i] * w[i] * w[i] / ((lmax - lam[i]) * (lmax - lam[i])))
        .sum();
    if others_u2 <= 1.0 {
        let rest: f64 = (0..lam.len())
            .map(|i| {
                if top.contains(&i) {
                    w[i] * w[i]
                } else {
                    (w[i] + lam[i].sqrt() * lam[i].sqrt() * w[i] / (lmax - lam[i])).powi(2)
                }
            })
            .sum();
        let tw: f64 = top.iter().map(|&i| w[i] * w[i]).sum::<f64>().sqrt();
        let extra = (1.0 - others_u2).max(0.0).sqrt() * lmax.sqrt();
        best = best.max(rest - tw * tw + (tw + extra).powi(2));
    }
    best.max(0.0).sqrt()
}

impl PolyZonotope {
    /// Sufficient check `self ⊆ P` through the zonotope enclosure (Prop. 4.4 + Prop. 4.6);
    /// `NotContained` if a point of the PZ at a factor corner violates `P`.
    pub fn is_subset_of_hpolytope(&self, poly: &HPolytope) -> SetResult<Containment> {
        check_dim("is_subset_of_hpolytope", self.dim(), poly.dim())?;
        if self.to_zonotope().is_subset_of_hpolytope(poly)? {
            return Ok(Containment::Contained);
        }
        let mut rng = SplitMix64::new(0xc0ffee);
        for p in self.sample_corners(&mut rng, 64) {
            if poly.max_violation(&p)? > 1e-9 * (1.0 + p.amax()) {
                return Ok(Containment::NotContained);
            }
        }
        Ok(Containment::Unknown)
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn factor_norm_bound_is_an_upper_bound_and_exact_for_parallelotopes() {
        let mut rng = SplitMix64::new(31);
        for _ in 0..50 {
            let z = Zonotope::new(
                DVector::from_fn(2, |_, _| rng.unit()),
                DMatrix::from_fn(2, 5, |_, _| rng.unit()),
            )
            .unwrap();
            let b = FactorNormBound::new(&z);
            let p = DVector::from_fn(2, |_, _| 2.0 * rng.unit());
            let exact = z.factor_norm_of(&p).unwrap();
            let upper = b.upper(&p).unwrap();
            assert!(upper >= exact - 1e-7, "{upper} < {exact}");
            // Alternating projections only ever claim points that are inside.
            if b.shows_inside(&z, &p, 30) {
                assert!(exact <= 1.0 + 1e-7, "claimed inside with norm {exact}");
            }
        }
        // …and find interior points the minimum-norm factors miss.
        let z = Zonotope::new(
            DVector::zeros(2),
            DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 1.0, 0.0, 1.0, 1.0]),
        )
        .unwrap();
        let p = DVector::from_vec(vec![1.9, 1.9]);
        let b = FactorNormBound::new(&z);
        assert!(b.upper(&p).unwrap() > 1.0);
        assert!(z.factor_norm_of(&p).unwrap() < 1.0);
        assert!(b.shows_inside(&z, &p, 30));
        // A parallelotope: ν is unique, so the bound is the norm.
        let par = Zonotope::new(
            DVector::from_vec(vec![1.0, -1.0]),
            DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 0.0, 1.0]),
        )
        .unwrap();
        let p = DVector::from_vec(vec![1.0 + 2.0 * 0.3 + 0.5, -1.0 + 0.5]);
        let b = FactorNormBound::new(&par).upper(&p).unwrap();
        assert!((b - 0.5).abs() < 1e-12, "{b}");
        let flat = Zonotope::new(
            DVector::zeros(2),
            DMatrix::from_row_slice(2, 1, &[1.0, 1.0]),
        )
        .unwrap();
        assert!(FactorNormBound::new(&flat).upper(&p).is_none());
    }
    use super::*;

    fn t3() -> Zonotope {
        Zonotope::from_rows(&[1.0, 0.0], 2, 3, &[2.0, -1.0, 3.0, 0.0, 1.0, 2.0]).unwrap()
    }

    #[test]
    fn t5_zonotope_in_polytope_is_boundary_tight() {
        let z = t3();
        let h = HPolytope::from_rows(
            4,
            2,
            &[1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0],
            &[7.0, 5.0, 3.0, 3.0],
        )
        .unwrap();
        assert!(z.is_subset_of_hpolytope(&h).unwrap());
        let tight = HPolytope::from_rows(
            4,
            2,
            &[1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0],
            &[7.0 - 1e-9, 5.0, 3.0, 3.0],
        )
        .unwrap();
        assert!(!z.is_subset_of_hpolytope(&tight).unwrap());
    }

    #[test]
    fn point_containment_by_lp() {
        let z = t3();
        assert!(
            z.contains_point(&DVector::from_column_slice(&[7.0, 1.0]))
                .unwrap()
        ); // vertex β = (1,−1,1)
        assert!(
            !z.contains_point(&DVector::from_column_slice(&[7.0, 1.1]))
                .unwrap()
        );
        assert!(
            !z.contains_point(&DVector::from_column_slice(&[7.0, 3.0]))
                .unwrap()
        );
        assert!(
            (z.factor_norm_of(&DVector::from_column_slice(&[1.0, 0.0]))
                .unwrap())
            .abs()
                < 1e-8
        );
        // Flat zonotope: segment from (0,0) to (2,2).
        let seg = Zonotope::from_columns(&[1.0, 1.0], &[&[1.0, 1.0]]).unwrap();
        assert!(
            seg.contains_point(&DVector::from_column_slice(&[0.5, 0.5]))
                .unwrap()
        );
        assert!(
            !seg.contains_point(&DVector::from_column_slice(&[0.5, 0.6]))
                .unwrap()
        );
        let pt = Zonotope::point(DVector::from_column_slice(&[1.0, 2.0])).unwrap();
        assert!(
            pt.contains_point(&DVector::from_column_slice(&[1.0, 2.0]))
                .unwrap()
        );
        assert!(
            !pt.contains_point(&DVector::from_column_slice(&[1.0, 2.001]))
                .unwrap()
        );
    }

    #[test]
    fn prop_4_5_counterexample_to_the_printed_norm_is_rejected() {
        // spec §10.1: X = ⟨0, [[1,1],[0,0]]⟩ (segment x₁ ∈ [−2, 2]) is not in Y = ⟨0, I₂⟩.
        let y = Zonotope::from_columns(&[0.0, 0.0], &[&[1.0, 0.0], &[0.0, 1.0]]).unwrap();
        let x = Zonotope::from_columns(&[0.0, 0.0], &[&[1.0, 0.0], &[1.0, 0.0]]).unwrap();
        assert_eq!(
            x.is_subset_of_zonotope_lp(&y).unwrap(),
            Containment::NotContained
        );
        assert!(!x.is_subset_of_zonotope_exact(&y).unwrap());
        // Half of it is inside.
        let half = Zonotope::from_columns(&[0.0, 0.0], &[&[0.5, 0.0], &[0.5, 0.0]]).unwrap();
        assert_eq!(
            half.is_subset_of_zonotope_lp(&y).unwrap(),
            Containment::Contained
        );
        assert!(half.is_subset_of_zonotope_exact(&y).unwrap());
    }

    #[test]
    fn degenerate_containment_is_correct() {
        // A point on a segment, a point next to it, a segment in a flat outer set.
        let seg = Zonotope::from_columns(&[0.0, 0.0], &[&[1.0, 1.0]]).unwrap();
        let on = Zonotope::point(DVector::from_column_slice(&[0.5, 0.5])).unwrap();
        let off = Zonotope::point(DVector::from_column_slice(&[0.5, 0.4])).unwrap();
        assert!(on.is_subset_of_zonotope_exact(&seg).unwrap());
        assert_eq!(
            on.is_subset_of_zonotope_lp(&seg).unwrap(),
            Containment::Contained
        );
        assert!(!off.is_subset_of_zonotope_exact(&seg).unwrap());
        assert_eq!(
            off.is_subset_of_zonotope_lp(&seg).unwrap(),
            Containment::NotContained
        );
        let sub = Zonotope::from_columns(&[0.25, 0.25], &[&[0.5, 0.5]]).unwrap();
        assert!(sub.is_subset_of_zonotope_exact(&seg).unwrap());
        // 1-D.
        let a = Zonotope::from_columns(&[0.0], &[&[1.0], &[2.0]]).unwrap();
        let b = Zonotope::from_columns(&[0.5], &[&[2.5]]).unwrap();
        assert!(b.is_subset_of_zonotope_exact(&a).unwrap());
        assert_eq!(
            b.is_subset_of_zonotope_lp(&a).unwrap(),
            Containment::Contained
        );
        let c = Zonotope::from_columns(&[0.6], &[&[2.5]]).unwrap();
        assert!(!c.is_subset_of_zonotope_exact(&a).unwrap());
    }

    #[test]
    fn ellipsoid_in_ellipsoid() {
        let big = Ellipsoid::ball(DVector::zeros(2), 2.0).unwrap();
        let small = Ellipsoid::ball(DVector::from_column_slice(&[0.9, 0.0]), 1.1).unwrap();
        assert!(small.is_subset_of_ellipsoid(&big).unwrap());
        let out = Ellipsoid::ball(DVector::from_column_slice(&[1.0, 0.0]), 1.1).unwrap();
        assert!(!out.is_subset_of_ellipsoid(&big).unwrap());
        // Degenerate inner: segment of half-length 2 along x at the centre touches the boundary.
        let seg = Ellipsoid::new(
            DVector::zeros(2),
            DMatrix::from_row_slice(2, 2, &[4.0, 0.0, 0.0, 0.0]),
        )
        .unwrap();
        assert!(seg.is_subset_of_ellipsoid(&big).unwrap());
        let seg2 = Ellipsoid::new(
            DVector::from_column_slice(&[0.0, 0.1]),
            DMatrix::from_row_slice(2, 2, &[4.0, 0.0, 0.0, 0.0]),
        )
        .unwrap();
        assert!(!seg2.is_subset_of_ellipsoid(&big).unwrap());
    }
}
