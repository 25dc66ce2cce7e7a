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
mod tests {
    use super::*;

    fn ex52() -> PolyZonotope {
        // Thesis Example 5.2: c = (1, −1), G = [[0, 2], [2, 1]], E = [[1, 2], [1, 4]].
        PolyZonotope::new(
            DVector::from_column_slice(&[1.0, -1.0]),
            DMatrix::from_row_slice(2, 2, &[0.0, 2.0, 2.0, 1.0]),
            DMatrix::zeros(2, 0),
            DMatrix::from_row_slice(2, 2, &[1, 2, 1, 4]),
            vec![1001, 1002],
        )
        .unwrap()
    }

    #[test]
    fn prop_4_4_on_example_5_2() {
        let z = ex52().to_zonotope();
        assert_eq!(z.center().as_slice(), &[2.0, -0.5]);
        assert_eq!(
            z.generators(),
            &DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 2.0, 0.5])
        );
    }

    /// Both pieces of a split evaluate to the original's points: `α_r ≤ 0` in the first at
    /// `α' = 2α_r + 1`, `α_r ≥ 0` in the second at `α' = 2α_r − 1`; the split factor gets a
    /// fresh id.
    #[test]
    fn split_dependent_pieces_cover_the_set_exactly() {
        let pz = PolyZonotope::new(
            DVector::from_column_slice(&[1.0, -1.0]),
            DMatrix::from_row_slice(2, 4, &[0.0, 2.0, 0.5, -1.0, 2.0, 1.0, 0.3, 0.7]),
            DMatrix::from_row_slice(2, 1, &[0.1, 0.0]),
            DMatrix::from_row_slice(2, 4, &[1, 2, 3, 0, 1, 4, 0, 5]),
            vec![1101, 1102],
        )
        .unwrap();
        let mut rng = SplitMix64::new(7);
        for r in 0..2 {
            let (lo, hi) = pz.split_dependent(r).unwrap();
            for _ in 0..200 {
                let alpha = [rng.uniform_in(-1.0, 1.0), rng.uniform_in(-1.0, 1.0)];
                let xi = [rng.uniform_in(-1.0, 1.0)];
                let x = pz.evaluate(&alpha, &xi).unwrap();
                let (piece, a_new) = if alpha[r] <= 0.0 {
                    (&lo, 2.0 * alpha[r] + 1.0)
                } else {
                    (&hi, 2.0 * alpha[r] - 1.0)
                };
                let a: Vec<f64> = piece
                    .ids()
                    .iter()
                    .map(|id| match pz.ids().iter().position(|o| o == id) {
                        Some(i) => alpha[i],
                        None => a_new,
                    })
                    .collect();
                let y = piece.evaluate(&a, &xi).unwrap();
                assert!((x - y).norm() < 1e-12, "r = {r}, α = {alpha:?}");
            }
            for piece in [&lo, &hi] {
                assert!(!piece.ids().contains(&pz.ids()[r]));
            }
        }
        assert_eq!(pz.longest_dependent_factor(), Some(1));
    }

    /// Renaming identifies factors: the exact sum of Ex. 5.2 with a renamed copy of itself
    /// doubles it (shared factors), while without renaming it is the Minkowski-like sum.
    #[test]
    fn renamed_factors_are_shared_by_the_exact_sum() {
        let a = ex52();
        let b = a.rename_ids(&[1001, 1002], &[7, 8]).unwrap();
        assert_eq!(b.ids(), &[7, 8]);
        let same = a
            .exact_sum(&b.rename_ids(&[7, 8], &[1001, 1002]).unwrap())
            .unwrap();
        let doubled = a.linear_map(&(DMatrix::identity(2, 2) * 2.0)).unwrap();
        let x = same.evaluate(&[0.3, -0.7], &[]).unwrap();
        assert!((x - doubled.evaluate(&[0.3, -0.7], &[]).unwrap()).amax() < 1e-14);
        assert_eq!(a.exact_sum(&b).unwrap().ids().len(), 4);
        assert!(a.rename_ids(&[1001], &[1002]).is_err());
        assert!(a.rename_ids(&[1001], &[]).is_err());
    }

    #[test]
    fn example_2_6_subset_substitution() {
        // X0 = {β}, R = {[1 + 2β₁β₂, 2 + β₂²]}; resolving β₂ = 0.5 gives [1 + β₁, 2.25].
        let r = PolyZonotope::new(
            DVector::from_column_slice(&[1.0, 2.0]),
            DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 1.0]),
            DMatrix::zeros(2, 0),
            DMatrix::from_row_slice(2, 2, &[1, 0, 1, 2]),
            vec![2001, 2002],
        )
        .unwrap();
        let s = r.resolve(&[(2002, 0.5)]).unwrap();
        assert_eq!(s.center().as_slice(), &[1.0, 2.25]);
        assert_eq!(s.ids(), &[2001]);
        assert_eq!(s.dependent_generators().as_slice(), &[1.0, 0.0]);
        let p = r.evaluate(&[0.5, -1.0], &[]).unwrap();
        assert_eq!(p.as_slice(), &[0.0, 3.0]);
    }

    #[test]
    fn exact_sum_of_a_set_with_itself_doubles() {
        let a = ex52();
        let s = a.exact_sum(&a).unwrap();
        assert_eq!(s.num_dependent(), 2);
        assert_eq!(s.dependent_generators(), &(a.dependent_generators() * 2.0));
        // Minkowski sum keeps the factors apart.
        let m = a.minkowski_sum(&a).unwrap();
        assert_eq!(m.num_factors(), 4);
    }

    #[test]
    fn quad_map_is_exact_without_independent_part() {
        // s = α: s² = α² exactly (range [0, 1]), not [−1, 1].
        let z = Zonotope::from_columns(&[0.0], &[&[1.0]]).unwrap();
        let pz = PolyZonotope::from_zonotope(&z);
        let q = pz.quad_map(&[DMatrix::from_element(1, 1, 1.0)]).unwrap();
        assert_eq!(q.num_dependent(), 1);
        assert_eq!(q.exponents()[(0, 0)], 2);
        let h = q.interval_hull();
        assert_eq!((h.lower()[0], h.upper()[0]), (0.0, 1.0));
    }

    /// A random PZ with repeated, constant and even exponent columns, zero generators and an
    /// unused factor, so that `compact` has everything to do.
    fn messy(rng: &mut SplitMix64, n: usize, h: usize, q: usize) -> PolyZonotope {
        let p = 4;
        let mut e = DMatrix::<u32>::from_fn(p, h, |_, _| rng.below(3) as u32);
        e.row_mut(p - 1).fill(0);
        if h > 3 {
            e.column_mut(1).fill(0);
            let c0 = e.column(0).clone_owned();
            e.column_mut(2).copy_from(&c0);
            e.column_mut(3)
                .copy_from(&DVector::from_vec(vec![2, 0, 2, 0]));
        }
        let mut g = DMatrix::from_fn(n, h, |_, _| rng.uniform_in(-1.0, 1.0));
        let mut gi = DMatrix::from_fn(n, q, |_, _| rng.uniform_in(-1.0, 1.0) * rng.uniform());
        if h > 4 {
            g.column_mut(4).fill(0.0);
        }
        if q > 1 {
            gi.column_mut(1).fill(0.0);
        }
        let c = DVector::from_fn(n, |_, _| rng.normal());
        PolyZonotope::new(c, g, gi, e, fresh_ids(p)).unwrap()
    }

    /// The reduction as it was before the direct box of the removed columns: the removed
    /// generators as a PZ, its zonotope enclosure, its parallelotope.
    fn reduce_through_removed_set(
        pz: &PolyZonotope,
        method: ReductionMethod,
        order: usize,
    ) -> PolyZonotope {
        let pz = pz.compact();
        let n = pz.dim();
        let (h, q) = (pz.num_dependent(), pz.num_independent());
        if h + q <= n * order {
            return pz;
        }
        let keep_count = n * (order - 1);
        let mut len: Vec<(f64, usize)> = (0..h)
            .map(|k| {
                let even = pz.exponents.column(k).iter().all(|&e| e % 2 == 0);
                (
                    if even { 0.25 } else { 1.0 } * pz.dependent.column(k).norm_squared(),
                    k,
                )
            })
            .chain((0..q).map(|k| (pz.independent.column(k).norm_squared(), h + k)))
            .collect();
        len.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let kept: Vec<usize> = len[..keep_count].iter().map(|x| x.1).collect();
        let pick = |dep: bool, keep: bool| -> Vec<usize> {
            (0..h + q)
                .filter(|&i| (i < h) == dep && kept.contains(&i) == keep)
                .map(|i| if dep { i } else { i - h })
                .collect()
        };
        let (kd, ki, rd, ri) = (
            pick(true, true),
            pick(false, true),
            pick(true, false),
            pick(false, false),
        );
        let removed = PolyZonotope::from_parts(
            DVector::zeros(n),
            select_columns(&pz.dependent, &rd),
            select_columns(&pz.independent, &ri),
            select_columns_u32(&pz.exponents, &rd),
            pz.ids.clone(),
        );
        let boxed = removed
            .to_zonotope()
            .reduce_to_parallelotope(method)
            .unwrap();
        PolyZonotope::from_parts(
            &pz.center + boxed.center(),
            select_columns(&pz.dependent, &kd),
            hcat(&select_columns(&pz.independent, &ki), boxed.generators()),
            select_columns_u32(&pz.exponents, &kd),
            pz.ids.clone(),
        )
        .compact()
    }

    #[test]
    fn owned_and_direct_box_reductions_equal_the_reduction_through_the_removed_set() {
        let mut rng = SplitMix64::new(7);
        for (n, h, q, order) in [(3, 12, 40, 2), (2, 9, 3, 3), (4, 30, 200, 5), (3, 6, 0, 1)] {
            let pz = messy(&mut rng, n, h, q);
            assert!(!pz.is_compact());
            let c = pz.compact();
            assert!(c.is_compact());
            assert_eq!(c.clone().into_compact(), c);
            assert_eq!(pz.clone().into_compact(), c);
            assert_eq!(pz.zonotope_center(), pz.to_zonotope().center().clone());
            assert_eq!(c.zonotope_center(), c.to_zonotope().center().clone());
            for method in [
                ReductionMethod::Girard,
                ReductionMethod::Combastel,
                ReductionMethod::Pca,
            ] {
                let reference = reduce_through_removed_set(&pz, method, order);
                // Bit for bit: the same sums in the same order.
                assert_eq!(pz.reduce(method, order).unwrap(), reference, "{method:?}");
                assert_eq!(pz.clone().reduced(method, order).unwrap(), reference);
                assert_eq!(c.reduce(method, order).unwrap(), reference);
                assert!(reference.num_dependent() + reference.num_independent() <= n * order);
            }
        }
    }

    #[test]
    fn owned_minkowski_sum_and_degree_limit_equal_the_borrowed_ones() {
        let mut rng = SplitMix64::new(11);
        let pz = messy(&mut rng, 3, 10, 5);
        let z = Zonotope::from_columns(&[1.0, 2.0, 3.0], &[&[1.0, 0.0, 2.0], &[0.5, 0.5, 0.0]])
            .unwrap();
        assert_eq!(
            pz.clone().into_minkowski_sum_zonotope(&z).unwrap(),
            pz.minkowski_sum_zonotope(&z).unwrap()
        );
        for d in [1, 2, 3, 12] {
            assert_eq!(pz.clone().into_limited_degree(d), pz.limit_degree(d));
        }
    }

    #[test]
    fn reduced_sum_with_zonotopes_equals_the_materialized_sum_bit_for_bit() {
        let mut rng = SplitMix64::new(23);
        let n = 3;
        let zonotope = |rng: &mut SplitMix64, m: usize, zero_at: Option<usize>| {
            let mut g = DMatrix::from_fn(n, m, |_, _| rng.uniform_in(-1.0, 1.0) * rng.uniform());
            if let Some(k) = zero_at {
                g.column_mut(k).fill(0.0);
            }
            Zonotope::new(DVector::from_fn(n, |_, _| rng.normal()), g).unwrap()
        };
        let v = DVector::from_fn(n, |_, _| rng.normal());
        for (h, q, m1, m2) in [(10, 5, 40, 7), (10, 5, 1, 1), (2, 1, 3, 0), (0, 4, 60, 2)] {
            let messy_pz = messy(&mut rng, n, h, q);
            let z1 = zonotope(&mut rng, m1, Some(0));
            let z2 = zonotope(&mut rng, m2, None);
            // A compact operand (the fused path) and a non-compact one (the fallback).
            for pz in [messy_pz.compact(), messy_pz.clone()] {
                for method in [
                    ReductionMethod::Girard,
                    ReductionMethod::Combastel,
                    ReductionMethod::Pca,
                ] {
                    for order in [1, 2, 5, 100] {
                        let sum = z1.minkowski_sum(&z2).unwrap();
                        let expected = pz
                            .clone()
                            .into_minkowski_sum_zonotope(&sum)
                            .unwrap()
                            .translated(&v)
                            .unwrap()
                            .reduced(method, order)
                            .unwrap();
                        let fused = pz
                            .clone()
                            .into_reduced_sum_with_zonotopes(&[&z1, &z2], &v, method, order)
                            .unwrap();
                        assert_eq!(fused, expected, "h {h} q {q} m {m1} {method:?} {order}");
                        let single = pz
                            .clone()
                            .into_reduced_sum_with_zonotopes(&[&z1], &v, method, order)
                            .unwrap();
                        let expected_single = pz
                            .clone()
                            .into_minkowski_sum_zonotope(&z1)
                            .unwrap()
                            .translated(&v)
                            .unwrap()
                            .reduced(method, order)
                            .unwrap();
                        assert_eq!(single, expected_single);
                    }
                }
            }
        }
        let pz = messy(&mut rng, n, 4, 2);
        assert!(
            pz.into_reduced_sum_with_zonotopes(
                &[&zonotope(&mut rng, 2, None)],
                &v.rows(0, 2).into_owned(),
                ReductionMethod::Girard,
                2
            )
            .is_err()
        );
    }

    #[test]
    fn compact_merges_and_moves_constants() {
        let pz = PolyZonotope::new(
            DVector::from_column_slice(&[0.0]),
            DMatrix::from_row_slice(1, 3, &[1.0, 2.0, 5.0]),
            DMatrix::zeros(1, 0),
            DMatrix::from_row_slice(2, 3, &[1, 1, 0, 0, 0, 0]),
            vec![3001, 3002],
        )
        .unwrap()
        .compact();
        assert_eq!(pz.center()[0], 5.0);
        assert_eq!(pz.num_dependent(), 1);
        assert_eq!(pz.dependent_generators()[(0, 0)], 3.0);
        assert_eq!(pz.ids(), &[3001]);
    }

    #[test]
    fn fresh_ids_never_clash_with_registered_ones() {
        let _ = PolyZonotope::new(
            DVector::zeros(1),
            DMatrix::zeros(1, 0),
            DMatrix::zeros(1, 0),
            DMatrix::zeros(0, 0),
            vec![],
        )
        .unwrap();
        let big = PolyZonotope::new(
            DVector::zeros(1),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::zeros(1, 0),
            DMatrix::from_element(1, 1, 1u32),
            vec![u32::MAX as u64 * 4],
        )
        .unwrap();
        let f = fresh_ids(3);
        assert!(f.iter().all(|&id| id > big.ids()[0]));
    }
}
