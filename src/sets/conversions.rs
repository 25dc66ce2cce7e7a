//! Set conversions of thesis sec. 4.1 (spec §9): zonotope ↔ ellipsoid (outer and inner),
//! H-polytope → parallelotope (Prop. 4.3). Polynomial zonotope → zonotope (Prop. 4.4) is
//! [`PolyZonotope::to_zonotope`](super::PolyZonotope::to_zonotope).
//!
//! Zonotope norms (Defs. 4.1–4.2) of `⟨0, G⟩`, squared:
//! * maximum norm `⌈Z⌉² = max_{β ∈ {±1}ᵐ} ‖Gβ‖²`: exact by enumeration, upper bound by the SDP of
//!   Lemma 4.1 (feature `sdp`), or the closed-form spectral bound `m·σ_max(G)²`
//!   (`‖Gβ‖ ≤ σ_max ‖β‖₂ = σ_max √m`; for the whitened generators of Th. 4.1 this is Goffin's `m`);
//! * minimum norm `⌊Z⌋²` (squared radius of the largest inscribed ball): exact through the
//!   facets (Prop. 4.1), lower bound by the LP of Lemma 4.2.
//!
//! Solver results are made safe before use: an upper bound from the SDP is raised until its
//! certificate `diag(λ) − GᵀG ⪰ 0` verifies in f64, and LP/SDP values are padded by
//! [`BOUND_PAD`] relative in the conservative direction.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::linalg::{range_and_complement, sqrtm_psd, symmetrize};
use super::{Ellipsoid, HPolytope, SetError, SetResult, Zonotope};
use crate::optim::{ConicProblem, ConicSettings};
use crate::rng::SplitMix64;

/// Relative padding of solver-derived norm bounds (outer bounds up, inner bounds down).
pub const BOUND_PAD: f64 = 1e-9;
/// Most generators for exact max-norm enumeration (2^(m−1) sign vectors).
pub const MAX_EXACT_NORM_GENERATORS: usize = 24;
/// Generator count up to which `Auto` uses exact enumeration for the max norm.
pub const AUTO_EXACT_MAX_NORM: usize = 16;
/// Facet count up to which `Auto` uses the exact min norm.
pub const AUTO_EXACT_MIN_NORM_FACETS: u128 = 20_000;

/// How to bound the squared maximum norm from above.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaxNormBound {
    /// Exact for `m ≤ AUTO_EXACT_MAX_NORM`, else the SDP if built with `sdp`, else spectral.
    #[default]
    Auto,
    Exact,
    /// Lemma 4.1 (needs the `sdp` feature).
    Sdp,
    /// `m·σ_max(G)²`, closed form.
    Spectral,
}

/// How to bound the squared minimum norm from below.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MinNormBound {
    /// Exact when the facet count is small, else the LP.
    #[default]
    Auto,
    Exact,
    /// Lemma 4.2.
    Lp,
}

/// `⌈⟨0,G⟩⌉²` exactly, by Gray-code enumeration of `β ∈ {±1}ᵐ` modulo sign.
pub fn max_norm_sq_exact(g: &DMatrix<f64>) -> SetResult<f64> {
    let m = g.ncols();
    if m > MAX_EXACT_NORM_GENERATORS {
        return Err(SetError::TooLarge {
            op: "exact zonotope max norm",
            detail: format!("{m} generators > {MAX_EXACT_NORM_GENERATORS}"),
        });
    }
    if m == 0 {
        return Ok(0.0);
    }
    // β₀ = +1 fixed (the norm is symmetric); start with all +1.
    let mut v: DVector<f64> = g.column_sum();
    let mut signs = vec![1.0; m];
    let mut best = v.norm_squared();
    for k in 1u64..(1u64 << (m - 1)) {
        let j = k.trailing_zeros() as usize + 1; // flip generator j (1..m−1)
        signs[j] = -signs[j];
        v.axpy(2.0 * signs[j], &g.column(j), 1.0);
        best = best.max(v.norm_squared());
    }
    Ok(best)
}

/// `m·σ_max(G)²` ≥ `⌈⟨0,G⟩⌉²`.
pub fn max_norm_sq_spectral(g: &DMatrix<f64>) -> f64 {
    if g.ncols() == 0 {
        return 0.0;
    }
    let gram = symmetrize(&(g * g.transpose()));
    let lmax = gram.symmetric_eigen().eigenvalues.max().max(0.0);
    g.ncols() as f64 * lmax * (1.0 + BOUND_PAD)
}

/// Lemma 4.1: `min 1ᵀλ s.t. diag(λ) − GᵀG ⪰ 0` ≥ `⌈⟨0,G⟩⌉²`. The returned value is verified:
/// `λ` is raised by the most negative eigenvalue of `diag(λ) − GᵀG` (if any) before summing.
#[cfg(feature = "sdp")]
pub fn max_norm_sq_sdp(g: &DMatrix<f64>) -> SetResult<f64> {
    use crate::optim::conic::{svec_index, svec_scale};
    let m = g.ncols();
    if m == 0 {
        return Ok(0.0);
    }
    let gram = symmetrize(&(g.transpose() * g));
    let mut p = ConicProblem::new(m);
    for i in 0..m {
        p.add_cost(i, 1.0);
        p.add_le(vec![(i, -1.0)], 0.0);
    }
    let k = m * (m + 1) / 2;
    let mut rows: Vec<(Vec<(usize, f64)>, f64)> = vec![(Vec::new(), 0.0); k];
    for j in 0..m {
        for i in 0..=j {
            let r = svec_index(i, j);
            rows[r].1 = -svec_scale(i, j) * gram[(i, j)];
            if i == j {
                rows[r].0.push((i, -1.0));
            }
        }
    }
    p.add_psd(m, rows)?;
    let sol = p.solve(&ConicSettings::default())?;
    let mut lambda = DVector::from_vec(sol.x).map(|l| l.max(0.0));
    let slack = DMatrix::from_diagonal(&lambda) - &gram;
    let lmin = symmetrize(&slack).symmetric_eigen().eigenvalues.min();
    if lmin < 0.0 {
        lambda.add_scalar_mut(-lmin * (1.0 + 1e-6));
    }
    Ok(lambda.sum() * (1.0 + BOUND_PAD))
}

/// Upper bound of `⌈⟨0,G⟩⌉²` by the chosen method.
pub fn max_norm_sq_bound(g: &DMatrix<f64>, method: MaxNormBound) -> SetResult<f64> {
    match method {
        MaxNormBound::Exact => max_norm_sq_exact(g),
        MaxNormBound::Spectral => Ok(max_norm_sq_spectral(g)),
        #[cfg(feature = "sdp")]
        MaxNormBound::Sdp => max_norm_sq_sdp(g),
        #[cfg(not(feature = "sdp"))]
        MaxNormBound::Sdp => Err(SetError::NeedsSdp("the max-norm SDP of Lemma 4.1")),
        MaxNormBound::Auto => {
            if g.ncols() <= AUTO_EXACT_MAX_NORM {
                max_norm_sq_exact(g)
            } else if cfg!(feature = "sdp") {
                max_norm_sq_bound(g, MaxNormBound::Sdp)
            } else {
                Ok(max_norm_sq_spectral(g))
            }
        }
    }
}

/// Lemma 4.2: `ν̂ = max{ν | νIₙ = GB, B ∈ [−1,1]^{m×n}}` solved column by column (n LPs);
/// returns `ř = ν̂²/n ≤ ⌊⟨0,G⟩⌋²` (padded down). `G` must have full row rank.
pub fn min_norm_sq_lp(g: &DMatrix<f64>) -> SetResult<f64> {
    let (n, m) = g.shape();
    let mut nu_hat = f64::INFINITY;
    for i in 0..n {
        // Variables b (m), ν; maximise ν s.t. G b − ν eᵢ = 0, −1 ≤ b ≤ 1.
        let mut p = ConicProblem::new(m + 1);
        p.add_cost(m, -1.0);
        for r in 0..n {
            let mut row: Vec<(usize, f64)> = (0..m)
                .filter(|&j| g[(r, j)] != 0.0)
                .map(|j| (j, g[(r, j)]))
                .collect();
            if r == i {
                row.push((m, -1.0));
            }
            p.add_eq(row, 0.0);
        }
        for j in 0..m {
            p.add_bounds(j, -1.0, 1.0);
        }
        let sol = p.solve(&ConicSettings::default())?;
        nu_hat = nu_hat.min(sol.x[m]);
    }
    if nu_hat.is_nan() || nu_hat <= 0.0 {
        return Err(SetError::Degenerate {
            op: "min-norm LP (Lemma 4.2)",
            detail: "the generators do not span the space".into(),
        });
    }
    Ok(nu_hat * nu_hat / n as f64 * (1.0 - BOUND_PAD))
}

/// Prop. 4.1: `⌊⟨0,G⟩⌋² = minᵢ bᵢ²/‖aᵢ‖²` over the facets (full-dimensional G).
pub fn min_norm_sq_exact(g: &DMatrix<f64>) -> SetResult<f64> {
    let z = Zonotope::new(DVector::zeros(g.nrows()), g.clone())?;
    let (_, compl) = range_and_complement(g);
    if compl.ncols() > 0 {
        return Ok(0.0);
    }
    let h = HPolytope::from_zonotope(&z)?;
    Ok((0..h.num_constraints())
        .map(|i| h.b()[i].powi(2) / h.a().row(i).norm_squared())
        .fold(f64::INFINITY, f64::min))
}

/// Lower bound of `⌊⟨0,G⟩⌋²` by the chosen method.
pub fn min_norm_sq_bound(g: &DMatrix<f64>, method: MinNormBound) -> SetResult<f64> {
    match method {
        MinNormBound::Exact => min_norm_sq_exact(g),
        MinNormBound::Lp => min_norm_sq_lp(g),
        MinNormBound::Auto => {
            let (n, m) = g.shape();
            if n >= 1 && facet_pairs(m, n) <= AUTO_EXACT_MIN_NORM_FACETS {
                min_norm_sq_exact(g)
            } else {
                min_norm_sq_lp(g)
            }
        }
    }
}

fn facet_pairs(m: usize, n: usize) -> u128 {
    let k = n.saturating_sub(1).min(m);
    (0..k).fold(1u128, |acc, i| {
        acc.saturating_mul((m - i) as u128) / (i + 1) as u128
    })
}

/// Works in the range of G (rank r): returns `(U, G_r = UᵀG)` with orthonormal `U` (n×r).
/// Full-rank generators keep the original frame (`U = I`): Lemma 4.2's cross-polytope is
/// axis-aligned, so its bound depends on the frame, and the thesis uses the given one.
fn reduce_to_range(z: &Zonotope) -> (DMatrix<f64>, DMatrix<f64>) {
    let z = z.delete_zero_generators();
    let (u, _) = range_and_complement(z.generators());
    if u.ncols() == z.dim() {
        return (DMatrix::identity(z.dim(), z.dim()), z.generators().clone());
    }
    let gr = u.transpose() * z.generators();
    (u, gr)
}

impl Zonotope {
    /// Enclosing ellipsoid (thesis Th. 4.1): `⟨c, r̂·GGᵀ⟩` with `r̂ ≥ ⌈(GGᵀ)^{−1/2}⟨0,G⟩⌉²`, or
    /// `⟨c, n·GGᵀ⟩` for a parallelotope. Flat zonotopes are converted in the range of G and
    /// give a degenerate ellipsoid.
    pub fn to_ellipsoid_outer(&self, method: MaxNormBound) -> SetResult<Ellipsoid> {
        self.scaled_gram_ellipsoid(
            "to_ellipsoid_outer",
            |r| r as f64,
            |tg| max_norm_sq_bound(tg, method),
        )
    }

    /// Inscribed ellipsoid (thesis Th. 4.2): `⟨c, ř·GGᵀ⟩` with `ř ≤ ⌊(GGᵀ)^{−1/2}⟨0,G⟩⌋²`, or
    /// `⟨c, GGᵀ⟩` for a parallelotope. For flat zonotopes the result lies in their affine hull.
    pub fn to_ellipsoid_inner(&self, method: MinNormBound) -> SetResult<Ellipsoid> {
        self.scaled_gram_ellipsoid(
            "to_ellipsoid_inner",
            |_| 1.0,
            |tg| min_norm_sq_bound(tg, method),
        )
    }

    /// `⟨c, s·GGᵀ⟩` computed in the range of G (rank r): `s = parallelotope(r)` when G has r
    /// generators there, else `s = norm_bound(Ē^{−1/2} G)` (Th. 4.1/4.2).
    fn scaled_gram_ellipsoid(
        &self,
        op: &'static str,
        parallelotope: impl FnOnce(usize) -> f64,
        norm_bound: impl FnOnce(&DMatrix<f64>) -> SetResult<f64>,
    ) -> SetResult<Ellipsoid> {
        let (u, gr) = reduce_to_range(self);
        let r = gr.nrows();
        if r == 0 {
            return Ellipsoid::new(
                self.center().clone(),
                DMatrix::zeros(self.dim(), self.dim()),
            );
        }
        let ebar = symmetrize(&(&gr * gr.transpose()));
        let scale = if gr.ncols() == r {
            parallelotope(r)
        } else {
            let t = super::linalg::inv_sqrtm_pd(&ebar).ok_or_else(|| SetError::Degenerate {
                op,
                detail: "GGᵀ is singular after rank reduction".into(),
            })?;
            norm_bound(&(&t * &gr))?
        };
        let q = &u * (ebar * scale) * u.transpose();
        Ellipsoid::new(self.center().clone(), symmetrize(&q))
    }
}

/// `m` unit vectors from a seeded Gaussian, flipped into one half-space, near-duplicates
/// rejected (thesis sec. 4.1.2, [83]); resampled until they span Rⁿ.
pub fn sphere_template(n: usize, m: usize, seed: u64) -> SetResult<DMatrix<f64>> {
    if m < n {
        return Err(SetError::Invalid(format!(
            "a template in R^{n} needs at least {n} generators, got {m}"
        )));
    }
    let mut rng = SplitMix64::new(seed);
    for _attempt in 0..100 {
        let mut cols: Vec<DVector<f64>> = Vec::with_capacity(m);
        let mut tries = 0;
        while cols.len() < m && tries < 100 * m {
            tries += 1;
            let mut v = super::sampling::unit_direction(&mut rng, n);
            if let Some(k) = (0..n).find(|&k| v[k] != 0.0)
                && v[k] < 0.0
            {
                v = -v;
            }
            if cols
                .iter()
                .all(|c: &DVector<f64>| c.dot(&v).abs() < 1.0 - 1e-6)
            {
                cols.push(v);
            }
        }
        if cols.len() == m {
            let s = DMatrix::from_columns(&cols);
            if super::linalg::rank(&s) == n {
                return Ok(s);
            }
        }
    }
    Err(SetError::Invalid(
        "could not sample a spanning template".into(),
    ))
}

impl Ellipsoid {
    /// Enclosing zonotope with `m ≥ n` generators (thesis Th. 4.3): `⟨c, √Q S/√ř⟩` with a
    /// seeded template S and `ř ≤ ⌊⟨0,S⟩⌋²`; `⟨c, √Q⟩` for `m = n` and in 1-D (where it is
    /// exact and no second direction exists).
    pub fn to_zonotope_outer(
        &self,
        m: usize,
        method: MinNormBound,
        seed: u64,
    ) -> SetResult<Zonotope> {
        let n = self.dim();
        let root = sqrtm_psd(self.shape());
        if m == n || n == 1 {
            return Zonotope::new(self.center().clone(), root);
        }
        let s = sphere_template(n, m, seed)?;
        let r = min_norm_sq_bound(&s, method)?;
        Zonotope::new(self.center().clone(), root * s / r.sqrt())
    }

    /// Inscribed zonotope with `m ≥ n` generators (thesis Th. 4.4): `⟨c, √Q S/√r̂⟩` with
    /// `r̂ ≥ ⌈⟨0,S⟩⌉²`; `⟨c, √Q/√n⟩` for `m = n` and in 1-D (exact there).
    pub fn to_zonotope_inner(
        &self,
        m: usize,
        method: MaxNormBound,
        seed: u64,
    ) -> SetResult<Zonotope> {
        let n = self.dim();
        let root = sqrtm_psd(self.shape());
        if m == n || n == 1 {
            return Zonotope::new(self.center().clone(), root / (n as f64).sqrt());
        }
        let s = sphere_template(n, m, seed)?;
        let r = max_norm_sq_bound(&s, method)?;
        Zonotope::new(self.center().clone(), root * s / r.sqrt())
    }
}

impl HPolytope {
    /// Maximum-volume inscribed ellipsoid `{Bu + d | ‖u‖ ≤ 1}` ([14, Sec. 8.4.2]):
    /// `max log det B s.t. ‖B aᵢ‖ + aᵢᵀd ≤ bᵢ`, with log det through a triangular factor and
    /// exponential cones. Returns `(B, d)`, i.e. the ellipsoid `⟨d, B²⟩`. Feature `sdp`.
    #[cfg(feature = "sdp")]
    pub fn max_volume_inscribed_ellipsoid(&self) -> SetResult<(DMatrix<f64>, DVector<f64>)> {
        use crate::optim::conic::{svec_index, svec_scale};
        let n = self.dim();
        let nb = n * (n + 1) / 2;
        let mut p = ConicProblem::new(0);
        let b0 = p.add_vars(nb); // B (symmetric, svec order)
        let d0 = p.add_vars(n);
        let l0 = p.add_vars(nb); // L lower triangular: L_ij (i ≥ j) at svec_index(j, i)
        let t0 = p.add_vars(n);
        let bvar = |i: usize, j: usize| b0 + svec_index(i, j);
        let lvar = |i: usize, j: usize| l0 + svec_index(j, i);
        for i in 0..n {
            p.add_cost(t0 + i, -1.0);
        }
        for i in 0..self.num_constraints() {
            let a = self.a().row(i);
            let mut rows = Vec::with_capacity(n + 1);
            rows.push((
                (0..n).map(|j| (d0 + j, a[j])).collect::<Vec<_>>(),
                self.b()[i],
            ));
            for k in 0..n {
                rows.push(((0..n).map(|j| (bvar(k, j), -a[j])).collect(), 0.0));
            }
            p.add_soc(rows);
        }
        let k = 2 * n;
        let mut rows: Vec<(Vec<(usize, f64)>, f64)> = vec![(Vec::new(), 0.0); k * (k + 1) / 2];
        for c in 0..k {
            for r in 0..=c {
                let idx = svec_index(r, c);
                let s = svec_scale(r, c);
                if c < n {
                    rows[idx].0.push((bvar(r, c), -s));
                } else if r < n {
                    let cc = c - n;
                    if r >= cc {
                        rows[idx].0.push((lvar(r, cc), -s));
                    }
                } else if r == c {
                    rows[idx].0.push((lvar(r - n, r - n), -1.0));
                }
            }
        }
        p.add_psd(k, rows)?;
        for i in 0..n {
            p.add_exp_cone([
                (vec![(t0 + i, -1.0)], 0.0),
                (vec![], 1.0),
                (vec![(lvar(i, i), -1.0)], 0.0),
            ]);
        }
        let sol = p.solve(&ConicSettings::default()).map_err(|e| match e {
            crate::optim::OptimError::Unbounded { .. } => SetError::Unbounded,
            crate::optim::OptimError::Infeasible { .. } => SetError::Empty,
            e => e.into(),
        })?;
        let b = DMatrix::from_fn(n, n, |i, j| sol.x[bvar(i, j)]);
        let d = DVector::from_fn(n, |i, _| sol.x[d0 + i]);
        Ok((symmetrize(&b), d))
    }

    /// Enclosing parallelotope (thesis Prop. 4.3, with the centre and radius of the box in the
    /// normalised frame un-swapped, spec §9.5): normalise by the MVIE `⟨d, LLᵀ⟩` (feature `sdp`;
    /// without it the frame is the identity and the result is the bounding box), bound the
    /// normalised polytope by 2n LPs, map back. The polytope must be bounded and non-empty.
    pub fn to_parallelotope(&self) -> SetResult<Zonotope> {
        let n = self.dim();
        #[cfg(feature = "sdp")]
        let (frame, shift) = {
            let (b, d) = self.max_volume_inscribed_ellipsoid()?;
            if super::linalg::rank(&b) < n {
                (DMatrix::identity(n, n), DVector::zeros(n))
            } else {
                // Frame L = U diag(μ) from B = U diag(μ) Uᵀ (LLᵀ = B² = Q). The thesis writes
                // Q^{1/2} (= B, symmetric); any factor is valid for Prop. 4.3, but only the
                // eigenvector factor aligns the normalised polytope with the box axes (for a
                // rotated rectangle: exact with L, twice the area with B).
                let e = b.symmetric_eigen();
                (&e.eigenvectors * DMatrix::from_diagonal(&e.eigenvalues), d)
            }
        };
        #[cfg(not(feature = "sdp"))]
        let (frame, shift) = (DMatrix::<f64>::identity(n, n), DVector::<f64>::zeros(n));
        // M̃ = B⁻¹(M − d) = ⟨A B, b − A d⟩.
        let normalised = HPolytope::new(self.a() * &frame, self.b() - self.a() * &shift)?;
        let hull = normalised.interval_hull()?; // padded outward by its own tolerance
        let c_tilde = hull.center();
        let r_tilde = hull.radius();
        Zonotope::new(
            &frame * c_tilde + shift,
            frame * DMatrix::from_diagonal(&r_tilde),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t3() -> Zonotope {
        Zonotope::from_rows(&[1.0, 0.0], 2, 3, &[2.0, -1.0, 3.0, 0.0, 1.0, 2.0]).unwrap()
    }

    fn whitened(z: &Zonotope) -> DMatrix<f64> {
        let e = z.generators() * z.generators().transpose();
        super::super::linalg::inv_sqrtm_pd(&e).unwrap() * z.generators()
    }

    #[test]
    fn t3_norms() {
        let z = t3();
        let tg = whitened(&z);
        assert!((max_norm_sq_exact(&tg).unwrap() - 2.977778).abs() < 1e-6);
        assert!((max_norm_sq_exact(z.generators()).unwrap() - 37.0).abs() < 1e-12);
        // Projector property: spectral bound on the whitened generators is m = 3.
        assert!((max_norm_sq_spectral(&tg) - 3.0).abs() < 1e-8);
        assert!((min_norm_sq_lp(&tg).unwrap() - 1.064135).abs() < 1e-6);
        assert!((min_norm_sq_exact(&tg).unwrap() - 1.689655).abs() < 1e-6);
        assert!((min_norm_sq_lp(z.generators()).unwrap() - 4.5).abs() < 1e-7);
        assert!((min_norm_sq_exact(z.generators()).unwrap() - 6.230769).abs() < 1e-6);
    }

    #[cfg(feature = "sdp")]
    #[test]
    fn t3_t7_sdp_bound() {
        let z = t3();
        assert!((max_norm_sq_sdp(&whitened(&z)).unwrap() - 3.0).abs() < 1e-6);
        assert!((max_norm_sq_sdp(z.generators()).unwrap() - 37.0).abs() < 1e-6);
    }

    /// Soundness of the SDP-based conversions on seeded random sets (the `sdp` CI stage runs
    /// only the unit tests): the Lemma 4.1 outer ellipsoid contains sampled vertices (also
    /// through `Auto` above [`AUTO_EXACT_MAX_NORM`] generators), the inner zonotope of an
    /// ellipsoid has its sampled vertices inside, and the MVIE-framed parallelotope of an
    /// H-polytope (Prop. 4.3) contains the polytope's vertices.
    #[cfg(feature = "sdp")]
    #[test]
    fn sdp_conversions_are_sound_on_random_sets() {
        let mut rng = SplitMix64::new(20261216);
        for case in 0..24 {
            let n = 1 + case % 3;
            let m = if case % 6 == 5 {
                AUTO_EXACT_MAX_NORM + 2
            } else {
                n + rng.below(5)
            };
            let g = DMatrix::from_fn(n, m, |_, _| 2.0 * rng.unit());
            let z = Zonotope::new(DVector::from_fn(n, |_, _| rng.unit()), g).unwrap();
            if (z.generators() * z.generators().transpose()).determinant() < 1e-3 {
                continue;
            }
            let e = z.to_ellipsoid_outer(MaxNormBound::Sdp).unwrap();
            let auto = z.to_ellipsoid_outer(MaxNormBound::Auto).unwrap();
            for (method, outer) in [(MaxNormBound::Sdp, &e), (MaxNormBound::Auto, &auto)] {
                for x in z.sample_vertices(&mut rng, 16) {
                    assert!(outer.contains_point(&x).unwrap(), "{method:?} misses {x}");
                }
            }
            let inner = e
                .to_zonotope_inner(n + 2, MaxNormBound::Sdp, case as u64)
                .unwrap();
            for x in inner.sample_vertices(&mut rng, 16) {
                assert!(
                    e.contains_point(&x).unwrap(),
                    "inner zonotope vertex {x} outside"
                );
            }
            let p = HPolytope::from_zonotope(&z)
                .unwrap()
                .to_parallelotope()
                .unwrap();
            for x in z.sample_vertices(&mut rng, 16) {
                assert!(
                    p.factor_norm_of(&x).unwrap() <= 1.0 + 1e-7,
                    "parallelotope misses {x}"
                );
            }
        }
    }

    #[test]
    fn t3_ellipsoids() {
        let z = t3();
        let outer = z.to_ellipsoid_outer(MaxNormBound::Spectral).unwrap();
        let expected = DMatrix::from_row_slice(2, 2, &[42.0, 15.0, 15.0, 15.0]);
        assert!(super::super::linalg::tol(outer.shape(), &expected) < 1e-6);
        let inner = z.to_ellipsoid_inner(MinNormBound::Lp).unwrap();
        let expected = DMatrix::from_row_slice(2, 2, &[14.897894, 5.320676, 5.320676, 5.320676]);
        assert!(super::super::linalg::tol(inner.shape(), &expected) < 1e-6);
        let exact_inner = z.to_ellipsoid_inner(MinNormBound::Exact).unwrap();
        assert!((exact_inner.shape()[(1, 1)] - 1.689655 * 5.0).abs() < 1e-5);
    }

    #[test]
    fn t4_ball_to_square() {
        let e = Ellipsoid::ball(DVector::zeros(2), 3.3).unwrap();
        let outer = e.to_zonotope_outer(2, MinNormBound::Auto, 1).unwrap();
        assert!((outer.generators() - DMatrix::identity(2, 2) * 3.3).amax() < 1e-12);
        let inner = e.to_zonotope_inner(2, MaxNormBound::Auto, 1).unwrap();
        assert!((inner.generators()[(0, 0)] - 2.333452).abs() < 1e-6);
    }

    #[test]
    fn h_to_parallelotope_box_fallback_or_mvie() {
        // The rectangle |u| ≤ 2, |v| ≤ 0.5 in the frame rotated by 45°. Its MVIE has the same
        // axes, so Prop. 4.3 recovers the rectangle exactly (area 4); without the `sdp`
        // feature the frame is the identity and the result is the bounding box (area 12.5).
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let h = HPolytope::from_rows(4, 2, &[s, s, -s, -s, -s, s, s, -s], &[2.0, 2.0, 0.5, 0.5])
            .unwrap();
        let p = h.to_parallelotope().unwrap();
        assert_eq!(p.num_generators(), 2);
        for (u, v) in [(2.0, 0.5), (2.0, -0.5), (-2.0, 0.5), (-2.0, -0.5)] {
            let x = DVector::from_column_slice(&[s * (u - v), s * (u + v)]);
            assert!(p.contains_point(&x).unwrap(), "vertex {x} missed");
        }
        let area = p.generators().determinant().abs() * 4.0;
        if cfg!(feature = "sdp") {
            assert!(
                (area - 4.0).abs() < 1e-4,
                "MVIE frame recovers the rectangle, area {area}"
            );
        } else {
            assert!((area - 12.5).abs() < 1e-6, "box fallback, area {area}");
        }
    }
}
