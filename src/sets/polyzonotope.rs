//! Sparse polynomial zonotopes `⟨c, G, G_I, E, id⟩` (thesis Def. 2.23; Kochdumper & Althoff
//! 2021; spec §6.6):
//!
//! `{ c + Σₖ G(:,k) Πᵢ α_{id(i)}^{E(i,k)} + G_I ξ | α ∈ [−1,1]ᵖ, ξ ∈ [−1,1]^q }`.
//!
//! Dependent factors carry **global identifiers**, so dependencies survive across operations:
//! two sets that share an id share that factor. Operations that introduce new factors draw
//! fresh ids from a process-wide counter ([`fresh_ids`]); every constructor registers the ids
//! it is given so fresh ids never collide with them. Independent factors have no identity.

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::{DMatrix, DVector, DVectorView};

use super::linalg::{add_abs, blkdiag, from_columns, hcat, sandwich, select_columns};
use super::{
    ReductionMethod, SetError, SetResult, Zonotope, check_dim, check_finite, check_finite_slice,
};
use crate::rng::SplitMix64;

mod arith;
mod reduce;

/// Largest exponent accepted from untrusted data.
pub const MAX_EXPONENT: u32 = 64;

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// `k` identifiers never handed out before (in this process) and larger than every id any
/// constructed polynomial zonotope has used.
pub fn fresh_ids(k: usize) -> Vec<u64> {
    let first = NEXT_ID.fetch_add(k as u64, Ordering::Relaxed);
    (first..first + k as u64).collect()
}

fn register_ids(ids: &[u64]) {
    if let Some(&m) = ids.iter().max() {
        NEXT_ID.fetch_max(m.saturating_add(1), Ordering::Relaxed);
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct PolyZonotope {
    center: DVector<f64>,
    dependent: DMatrix<f64>,
    independent: DMatrix<f64>,
    exponents: DMatrix<u32>,
    ids: Vec<u64>,
}

impl PolyZonotope {
    /// Checked constructor. `dependent` is n×h, `independent` n×q, `exponents` p×h with
    /// `p = ids.len()`, ids unique, exponents ≤ [`MAX_EXPONENT`], numbers finite.
    pub fn new(
        center: DVector<f64>,
        dependent: DMatrix<f64>,
        independent: DMatrix<f64>,
        exponents: DMatrix<u32>,
        ids: Vec<u64>,
    ) -> SetResult<Self> {
        let n = center.len();
        if n == 0 {
            return Err(SetError::Invalid(
                "a polynomial zonotope needs dimension ≥ 1".into(),
            ));
        }
        check_dim("polyzonotope generators (rows)", n, dependent.nrows())?;
        check_dim("polyzonotope independent (rows)", n, independent.nrows())?;
        check_dim(
            "polyzonotope exponents (columns)",
            dependent.ncols(),
            exponents.ncols(),
        )?;
        check_dim(
            "polyzonotope exponents (rows) vs ids",
            ids.len(),
            exponents.nrows(),
        )?;
        check_finite_slice("center", center.as_slice())?;
        check_finite_slice("generators", dependent.as_slice())?;
        check_finite_slice("independent", independent.as_slice())?;
        if let Some(e) = exponents.iter().find(|&&e| e > MAX_EXPONENT) {
            return Err(SetError::Invalid(format!(
                "exponent {e} exceeds the cap {MAX_EXPONENT}"
            )));
        }
        let mut sorted = ids.clone();
        sorted.sort_unstable();
        if sorted.windows(2).any(|w| w[0] == w[1]) {
            return Err(SetError::Invalid("factor ids must be unique".into()));
        }
        register_ids(&ids);
        Ok(PolyZonotope {
            center,
            dependent,
            independent,
            exponents,
            ids,
        })
    }

    fn from_parts(
        center: DVector<f64>,
        dependent: DMatrix<f64>,
        independent: DMatrix<f64>,
        exponents: DMatrix<u32>,
        ids: Vec<u64>,
    ) -> Self {
        debug_assert_eq!(dependent.ncols(), exponents.ncols());
        debug_assert_eq!(ids.len(), exponents.nrows());
        PolyZonotope {
            center,
            dependent,
            independent,
            exponents,
            ids,
        }
    }

    /// The zonotope `⟨c, G⟩` as a PZ: one fresh dependent factor per generator (identity `E`).
    pub fn from_zonotope(z: &Zonotope) -> PolyZonotope {
        let m = z.num_generators();
        PolyZonotope::from_parts(
            z.center().clone(),
            z.generators().clone(),
            DMatrix::zeros(z.dim(), 0),
            DMatrix::identity(m, m),
            fresh_ids(m),
        )
    }

    /// `⟨c, G⟩` with its generators as *independent* generators (no dependencies).
    pub fn from_zonotope_independent(z: &Zonotope) -> PolyZonotope {
        PolyZonotope::from_parts(
            z.center().clone(),
            DMatrix::zeros(z.dim(), 0),
            z.generators().clone(),
            DMatrix::zeros(0, 0),
            Vec::new(),
        )
    }

    pub fn center(&self) -> &DVector<f64> {
        &self.center
    }
    pub fn dependent_generators(&self) -> &DMatrix<f64> {
        &self.dependent
    }
    pub fn independent_generators(&self) -> &DMatrix<f64> {
        &self.independent
    }
    pub fn exponents(&self) -> &DMatrix<u32> {
        &self.exponents
    }
    pub fn ids(&self) -> &[u64] {
        &self.ids
    }
    pub fn dim(&self) -> usize {
        self.center.len()
    }
    pub fn num_dependent(&self) -> usize {
        self.dependent.ncols()
    }
    pub fn num_independent(&self) -> usize {
        self.independent.ncols()
    }
    pub fn num_factors(&self) -> usize {
        self.ids.len()
    }
    /// `(h + q) / n`.
    pub fn order(&self) -> f64 {
        (self.num_dependent() + self.num_independent()) as f64 / self.dim() as f64
    }
    /// Largest total degree of a monomial.
    pub fn degree(&self) -> u32 {
        self.exponents
            .column_iter()
            .map(|c| c.iter().sum::<u32>())
            .max()
            .unwrap_or(0)
    }

    /// Zonotope enclosure (thesis Prop. 4.4): monomials with only even exponents range over
    /// `[0, 1]`, the others over `[−1, 1]`:
    /// `⟨c + ½ΣG(:,I_even), [G(:,I_odd), ½G(:,I_even), G_I]⟩`. Runs [`Self::compact`] first.
    pub fn to_zonotope(&self) -> Zonotope {
        let compacted;
        let pz = if self.is_compact() {
            self
        } else {
            compacted = self.compact();
            &compacted
        };
        let mut center = pz.center.clone();
        // Column-major: the dependent columns (halved for even exponents), then the
        // independent ones, written once.
        let (n, h) = (pz.dim(), pz.num_dependent());
        let mut data = Vec::with_capacity(n * (h + pz.num_independent()));
        for k in 0..h {
            let g = pz.dependent.column(k);
            if pz.even_monomial(k) {
                center += g * 0.5;
                data.extend(g.iter().map(|v| v * 0.5));
            } else {
                data.extend(g.iter());
            }
        }
        data.extend_from_slice(pz.independent.as_slice());
        let g = DMatrix::from_vec(n, h + pz.num_independent(), data);
        Zonotope::from_parts_unchecked(center, g)
    }

    /// The centre of [`PolyZonotope::to_zonotope`], bit for bit, without building its
    /// generator matrix when the set is already compact.
    pub fn zonotope_center(&self) -> DVector<f64> {
        if !self.is_compact() {
            return self.to_zonotope().center().clone();
        }
        let mut center = self.center.clone();
        for k in 0..self.num_dependent() {
            if self.even_monomial(k) {
                center += self.dependent.column(k) * 0.5;
            }
        }
        center
    }

    /// Box enclosure through the zonotope enclosure (CORA's default `interval`).
    pub fn interval_hull(&self) -> super::IntervalBox {
        self.to_zonotope().interval_hull()
    }

    /// Upper bound of the support function via the zonotope enclosure (thesis sec. 2.6.6:
    /// the exact value is NP-hard).
    pub fn support_function_upper(&self, l: &DVector<f64>) -> SetResult<f64> {
        self.to_zonotope().support_function(l)
    }

    /// Whether dependent generator `k`'s monomial has only even exponents (it then ranges
    /// over `[0, 1]`, Prop. 4.4).
    fn even_monomial(&self, k: usize) -> bool {
        self.exponents.column(k).iter().all(|&e| e % 2 == 0)
    }

    /// Total degree of dependent generator `k`'s monomial.
    fn monomial_degree(&self, k: usize) -> u64 {
        self.exponents.column(k).iter().map(|&e| e as u64).sum()
    }

    /// The same set with the dependent factors `from[k]` renamed `to[k]` (others unchanged);
    /// the ids must stay distinct. Used to identify factors that two computations started
    /// from the same set under different names.
    pub fn rename_ids(&self, from: &[u64], to: &[u64]) -> SetResult<PolyZonotope> {
        if from.len() != to.len() {
            return Err(SetError::Invalid(format!(
                "rename_ids: {} old ids but {} new ones",
                from.len(),
                to.len()
            )));
        }
        let ids: Vec<u64> = self
            .ids
            .iter()
            .map(|id| match from.iter().position(|f| f == id) {
                Some(k) => to[k],
                None => *id,
            })
            .collect();
        let mut sorted = ids.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if sorted.len() != ids.len() {
            return Err(SetError::Invalid(
                "rename_ids: the new ids clash with existing ones".into(),
            ));
        }
        Ok(PolyZonotope::from_parts(
            self.center.clone(),
            self.dependent.clone(),
            self.independent.clone(),
            self.exponents.clone(),
            ids,
        ))
    }

    /// Substitutes values for some dependent factors (by id), keeping the others symbolic:
    /// the operation an online controller uses to resolve a stored law at the measured
    /// factors (thesis subset property, Prop. A.2 with constant substitutes).
    pub fn resolve(&self, values: &[(u64, f64)]) -> SetResult<PolyZonotope> {
        for &(id, v) in values {
            if !self.ids.contains(&id) {
                return Err(SetError::Invalid(format!(
                    "factor id {id} is not a factor of this set"
                )));
            }
            if !(v.is_finite() && v.abs() <= 1.0) {
                return Err(SetError::Invalid(format!(
                    "factor {id} value {v} outside [-1, 1]"
                )));
            }
        }
        let mut g = self.dependent.clone();
        let mut e = self.exponents.clone();
        for &(id, v) in values {
            let r = self
                .ids
                .iter()
                .position(|&x| x == id)
                .expect("checked above");
            for k in 0..g.ncols() {
                let p = e[(r, k)];
                if p > 0 {
                    let f = v.powi(p as i32);
                    g.column_mut(k).scale_mut(f);
                    e[(r, k)] = 0;
                }
            }
        }
        Ok(PolyZonotope::from_parts(
            self.center.clone(),
            g,
            self.independent.clone(),
            e,
            self.ids.clone(),
        )
        .into_compact())
    }

    /// Splits dependent factor `r` (a row of `E`) into its halves `α_r ∈ [−1, 0]` and
    /// `α_r ∈ [0, 1]`, substituting `α_r = (α' ∓ 1)/2` with a fresh factor `α'` (CORA
    /// `splitDepFactor`): a monomial `g α_r^e` becomes
    /// `g 2^{−e} Σ_{m=0}^{e} C(e, m) (±1)^{e−m} α'^m`. The two pieces are exact (their union is
    /// the set, up to floating-point rounding of the products, as in every operation of this
    /// type) and compact. `α'` gets a fresh id in each piece: a piece no longer shares `α_r`
    /// with other sets.
    pub fn split_dependent(&self, r: usize) -> SetResult<(PolyZonotope, PolyZonotope)> {
        if r >= self.ids.len() {
            return Err(SetError::Invalid(format!(
                "factor {r} out of range 0..{}",
                self.ids.len()
            )));
        }
        let piece = |sign: f64| {
            let (n, p) = (self.dim(), self.ids.len());
            let mut gens: Vec<f64> = Vec::new();
            let mut exps: Vec<u32> = Vec::new();
            for k in 0..self.num_dependent() {
                let g = self.dependent.column(k);
                let e = self.exponents[(r, k)];
                let scale = 0.5f64.powi(e as i32);
                let mut binomial = 1.0f64; // C(e, m), exact below 2^53 (e ≤ 56)
                for m in 0..=e {
                    let s = if (e - m) % 2 == 1 { sign } else { 1.0 };
                    let factor = scale * binomial * s;
                    gens.extend(g.iter().map(|v| v * factor));
                    exps.extend(self.exponents.column(k).iter().copied());
                    let last = exps.len() - p + r;
                    exps[last] = m;
                    binomial = binomial * f64::from(e - m) / f64::from(m + 1);
                }
            }
            let h = gens.len() / n;
            let mut ids = self.ids.clone();
            ids[r] = fresh_ids(1)[0];
            PolyZonotope::from_parts(
                self.center.clone(),
                DMatrix::from_vec(n, h, gens),
                self.independent.clone(),
                DMatrix::from_vec(p, h, exps),
                ids,
            )
            .into_compact()
        };
        Ok((piece(-1.0), piece(1.0)))
    }

    /// The dependent factor [`Self::split_dependent`] should split to shrink the set the most
    /// (CORA `splitLongestGen`): the one with the largest exponent in the longest dependent
    /// generator (2-norm). `None` without dependent generators.
    pub fn longest_dependent_factor(&self) -> Option<usize> {
        let k = (0..self.num_dependent()).max_by(|&a, &b| {
            self.dependent
                .column(a)
                .norm()
                .total_cmp(&self.dependent.column(b).norm())
        })?;
        (0..self.ids.len())
            .filter(|&r| self.exponents[(r, k)] > 0)
            .max_by_key(|&r| self.exponents[(r, k)])
    }

    /// The point for dependent factors `alpha` (in `ids` order) and independent factors `xi`.
    pub fn evaluate(&self, alpha: &[f64], xi: &[f64]) -> SetResult<DVector<f64>> {
        check_dim(
            "evaluate (dependent factors)",
            self.num_factors(),
            alpha.len(),
        )?;
        check_dim(
            "evaluate (independent factors)",
            self.num_independent(),
            xi.len(),
        )?;
        let mut x = self.center.clone();
        for k in 0..self.num_dependent() {
            let mono: f64 = (0..self.num_factors())
                .map(|r| alpha[r].powi(self.exponents[(r, k)] as i32))
                .product();
            x.axpy(mono, &self.dependent.column(k), 1.0);
        }
        x += &self.independent * DVector::from_column_slice(xi);
        Ok(x)
    }

    /// Points at uniformly random factors.
    pub fn sample(&self, rng: &mut SplitMix64, count: usize) -> Vec<DVector<f64>> {
        (0..count)
            .map(|_| {
                let a: Vec<f64> = (0..self.num_factors()).map(|_| rng.unit()).collect();
                let x: Vec<f64> = (0..self.num_independent()).map(|_| rng.unit()).collect();
                self.evaluate(&a, &x).expect("sizes match")
            })
            .collect()
    }

    /// Points at random corners of the factor box (`±1` for every factor).
    pub fn sample_corners(&self, rng: &mut SplitMix64, count: usize) -> Vec<DVector<f64>> {
        (0..count)
            .map(|_| {
                let a: Vec<f64> = (0..self.num_factors()).map(|_| rng.sign()).collect();
                let x: Vec<f64> = (0..self.num_independent()).map(|_| rng.sign()).collect();
                self.evaluate(&a, &x).expect("sizes match")
            })
            .collect()
    }
}

/// Merged id list and both exponent matrices expressed over it (CORA `mergeExpMatrix`):
/// `ids = ids_a ++ (ids_b \ ids_a)`.
pub(crate) fn merge_exponents(
    ids_a: &[u64],
    ea: &DMatrix<u32>,
    ids_b: &[u64],
    eb: &DMatrix<u32>,
) -> (Vec<u64>, DMatrix<u32>, DMatrix<u32>) {
    let mut ids = ids_a.to_vec();
    for id in ids_b {
        if !ids.contains(id) {
            ids.push(*id);
        }
    }
    let pos: HashMap<u64, usize> = ids.iter().enumerate().map(|(i, &id)| (id, i)).collect();
    let p = ids.len();
    let mut a = DMatrix::zeros(p, ea.ncols());
    a.view_mut((0, 0), (ea.nrows(), ea.ncols())).copy_from(ea);
    let mut b = DMatrix::zeros(p, eb.ncols());
    for (r, id) in ids_b.iter().enumerate() {
        let t = pos[id];
        for k in 0..eb.ncols() {
            b[(t, k)] = eb[(r, k)];
        }
    }
    (ids, a, b)
}

fn hcat_u32(a: &DMatrix<u32>, b: &DMatrix<u32>) -> DMatrix<u32> {
    let rows = a.nrows().max(b.nrows());
    let mut out = DMatrix::zeros(rows, a.ncols() + b.ncols());
    out.view_mut((0, 0), a.shape()).copy_from(a);
    out.view_mut((0, a.ncols()), b.shape()).copy_from(b);
    out
}

fn blkdiag_u32(a: &DMatrix<u32>, b: &DMatrix<u32>) -> DMatrix<u32> {
    let mut out = DMatrix::zeros(a.nrows() + b.nrows(), a.ncols() + b.ncols());
    out.view_mut((0, 0), a.shape()).copy_from(a);
    out.view_mut((a.nrows(), a.ncols()), b.shape()).copy_from(b);
    out
}

fn select_columns_u32(m: &DMatrix<u32>, idx: &[usize]) -> DMatrix<u32> {
    DMatrix::from_fn(m.nrows(), idx.len(), |i, j| m[(i, idx[j])])
}

fn vcat_vec(a: &DVector<f64>, b: &DVector<f64>) -> DVector<f64> {
    DVector::from_iterator(a.len() + b.len(), a.iter().chain(b.iter()).cloned())
}

/// Independent generators of the enclosure of two PZs (see [`PolyZonotope::enclose`]).
fn paired_independent(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let (long, short) = if a.ncols() >= b.ncols() {
        (a, b)
    } else {
        (b, a)
    };
    let k = short.ncols();
    let head = long.columns(0, k);
    let plus = (head + short) * 0.5;
    let minus = (head - short) * 0.5;
    let nonzero: Vec<usize> = (0..k).filter(|&j| minus.column(j).amax() > 0.0).collect();
    let minus = super::linalg::select_columns(&minus, &nonzero);
    let rest = long.columns(k, long.ncols() - k).into_owned();
    hcat(&hcat(&plus, &minus), &rest)
}

#[cfg(test)]
mod tests;
