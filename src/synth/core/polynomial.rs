//! Polynomial building blocks of PGSC (thesis sec. 5.3; spec §5.3, §8): controller-template
//! exponents, sparse polynomial maps with exact derivatives, and the zonotope enclosure of a
//! polynomial zonotope over its non-parameter factors, whose centre and generators are
//! polynomials in the parameters.

use crate::sets::PolyZonotope;
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;

/// Exponent vectors of all monomials of total degree ≤ κ in `n` variables, constant first, then
/// by degree, lexicographically descending within a degree (graded lexicographic, spec §5.3):
/// `a = C(κ + n, n)` of them (the thesis' count is the number of degree-κ monomials, spec A-5).
pub fn template_exponents(n: usize, kappa: usize) -> Vec<Vec<u32>> {
    let mut out = Vec::new();
    for degree in 0..=kappa as u32 {
        let mut current = vec![0u32; n];
        fill(&mut out, &mut current, 0, degree);
    }
    out
}

/// `a = C(κ + n, n)`, saturating at `usize::MAX`.
pub fn template_size(n: usize, kappa: usize) -> usize {
    let mut a: u128 = 1;
    for i in 1..=kappa as u128 {
        a = a * (n as u128 + i) / i;
        if a > usize::MAX as u128 {
            return usize::MAX;
        }
    }
    a as usize
}

/// Most template parameters `n_u · a · m_c · h` of one PGSC controller NLP.
pub const MAX_TEMPLATE_PARAMETERS: usize = 1000;

fn fill(out: &mut Vec<Vec<u32>>, current: &mut Vec<u32>, pos: usize, left: u32) {
    let n = current.len();
    if n == 0 {
        if left == 0 {
            out.push(Vec::new());
        }
        return;
    }
    if pos == n - 1 {
        current[pos] = left;
        out.push(current.clone());
        current[pos] = 0;
        return;
    }
    for e in (0..=left).rev() {
        current[pos] = e;
        fill(out, current, pos + 1, left - e);
    }
    current[pos] = 0;
}

/// `z^e = Π z_q^{e_q}`.
fn monomial(z: &[f64], e: &[u32]) -> f64 {
    z.iter()
        .zip(e)
        .filter(|(_, k)| **k > 0)
        .map(|(v, k)| v.powi(*k as i32))
        .product()
}

/// `∂ z^e / ∂ z_q` by decrementing the exponent (exact, also at `z_q = 0`; spec A-19).
fn monomial_derivative(z: &[f64], e: &[u32], q: usize) -> f64 {
    if e[q] == 0 {
        return 0.0;
    }
    let mut d = e.to_vec();
    d[q] -= 1;
    f64::from(e[q]) * monomial(z, &d)
}

fn monomial_second_derivative(z: &[f64], e: &[u32], q: usize, r: usize) -> f64 {
    if e[q] == 0 {
        return 0.0;
    }
    let mut d = e.to_vec();
    d[q] -= 1;
    f64::from(e[q]) * monomial_derivative(z, &d, r)
}

/// A polynomial map `z ∈ R^p ↦ Σ_k c_k z^{e_k} ∈ R^m` with exact derivatives.
#[derive(Debug, Clone, PartialEq)]
pub struct PolyMap {
    dim: usize,
    vars: usize,
    terms: BTreeMap<Vec<u32>, DVector<f64>>,
}

impl PolyMap {
    pub fn zero(dim: usize, vars: usize) -> PolyMap {
        PolyMap {
            dim,
            vars,
            terms: BTreeMap::new(),
        }
    }
    pub fn constant(c: DVector<f64>, vars: usize) -> PolyMap {
        let mut p = PolyMap::zero(c.len(), vars);
        p.add_term(vec![0; vars], &c);
        p
    }
    pub fn dim(&self) -> usize {
        self.dim
    }
    pub fn vars(&self) -> usize {
        self.vars
    }
    pub fn num_terms(&self) -> usize {
        self.terms.len()
    }
    /// Adds `c z^e` (merging equal exponents).
    pub fn add_term(&mut self, e: Vec<u32>, c: &DVector<f64>) {
        assert_eq!(e.len(), self.vars, "exponent length");
        assert_eq!(c.len(), self.dim, "coefficient length");
        let entry = self
            .terms
            .entry(e)
            .or_insert_with(|| DVector::zeros(c.len()));
        *entry += c;
    }
    pub fn eval(&self, z: &[f64]) -> DVector<f64> {
        let mut out = DVector::zeros(self.dim);
        for (e, c) in &self.terms {
            out += c * monomial(z, e);
        }
        out
    }
    /// `∂f/∂z` (m × p).
    pub fn jacobian(&self, z: &[f64]) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(self.dim, self.vars);
        for (e, c) in &self.terms {
            for q in 0..self.vars {
                let d = monomial_derivative(z, e, q);
                if d != 0.0 {
                    let mut col = j.column_mut(q);
                    col += c * d;
                }
            }
        }
        j
    }
    /// The terms `(e, c)` in exponent order.
    pub fn terms(&self) -> impl Iterator<Item = (&Vec<u32>, &DVector<f64>)> {
        self.terms.iter()
    }
    /// `A f(z)`.
    pub fn linear_map(&self, a: &DMatrix<f64>) -> PolyMap {
        assert_eq!(a.ncols(), self.dim, "linear_map dimension");
        let mut out = PolyMap::zero(a.nrows(), self.vars);
        for (e, c) in &self.terms {
            out.add_term(e.clone(), &(a * c));
        }
        out
    }
    /// The scalar polynomial `wᵀ f(z)` as `(exponent, coefficient)` pairs, zero terms dropped.
    pub fn combined_terms(&self, w: &[f64]) -> Vec<(Vec<u32>, f64)> {
        assert_eq!(w.len(), self.dim, "combined_terms weights");
        self.terms
            .iter()
            .map(|(e, c)| (e.clone(), c.iter().zip(w).map(|(a, b)| a * b).sum::<f64>()))
            .filter(|(_, v)| *v != 0.0)
            .collect()
    }
    /// Hessian of `Σ_i w_i f_i(z)` (p × p).
    pub fn weighted_hessian(&self, z: &[f64], w: &[f64]) -> DMatrix<f64> {
        let mut h = DMatrix::zeros(self.vars, self.vars);
        for (e, c) in &self.terms {
            let s: f64 = c.iter().zip(w).map(|(a, b)| a * b).sum();
            if s == 0.0 {
                continue;
            }
            for q in 0..self.vars {
                if e[q] == 0 {
                    continue;
                }
                for r in 0..self.vars {
                    let d = monomial_second_derivative(z, e, q, r);
                    if d != 0.0 {
                        h[(q, r)] += s * d;
                    }
                }
            }
        }
        h
    }
}

/// One monomial `c · Π z_v^{e_v}` with its variables listed sparsely.
#[derive(Debug, Clone, PartialEq)]
struct SparseTerm {
    coefficient: f64,
    powers: Vec<(usize, u32)>,
}

impl SparseTerm {
    fn value(&self, z: &[f64]) -> f64 {
        self.powers
            .iter()
            .fold(self.coefficient, |acc, &(v, e)| acc * z[v].powi(e as i32))
    }
    /// `∂/∂z_{powers[q].0}`, by decrementing the exponent (exact at 0, spec A-19).
    fn derivative(&self, z: &[f64], q: usize) -> f64 {
        let mut acc = self.coefficient;
        for (k, &(v, e)) in self.powers.iter().enumerate() {
            if k == q {
                acc *= f64::from(e) * z[v].powi(e as i32 - 1);
            } else {
                acc *= z[v].powi(e as i32);
            }
        }
        acc
    }
    /// `∂²/∂z_{powers[q].0}∂z_{powers[r].0}`.
    fn second_derivative(&self, z: &[f64], q: usize, r: usize) -> f64 {
        let mut acc = self.coefficient;
        for (k, &(v, e)) in self.powers.iter().enumerate() {
            let e = e as i32;
            let factor = match (k == q, k == r) {
                (true, true) => f64::from(e * (e - 1)) * z[v].powi(e - 2),
                (true, false) | (false, true) => f64::from(e) * z[v].powi(e - 1),
                (false, false) => z[v].powi(e),
            };
            acc *= factor;
            if acc == 0.0 {
                return 0.0;
            }
        }
        acc
    }
}

/// A list of scalar polynomials in `vars` variables with sparse monomials: values, Jacobian
/// and weighted Hessians as triplets, for NLPs whose rows each depend on a few variables.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SparsePolys {
    vars: usize,
    rows: Vec<Vec<SparseTerm>>,
}

impl SparsePolys {
    pub fn new(vars: usize) -> SparsePolys {
        SparsePolys {
            vars,
            rows: Vec::new(),
        }
    }
    /// Appends the row `Σ c z^e` (dense exponents of length `vars`); returns its index.
    pub fn push_row(&mut self, terms: &[(Vec<u32>, f64)]) -> usize {
        let row = terms
            .iter()
            .filter(|(_, c)| *c != 0.0)
            .map(|(e, c)| {
                assert_eq!(e.len(), self.vars, "exponent length");
                SparseTerm {
                    coefficient: *c,
                    powers: e
                        .iter()
                        .enumerate()
                        .filter(|(_, p)| **p > 0)
                        .map(|(v, p)| (v, *p))
                        .collect(),
                }
            })
            .collect();
        self.rows.push(row);
        self.rows.len() - 1
    }
    pub fn eval(&self, z: &[f64]) -> Vec<f64> {
        self.rows
            .iter()
            .map(|row| row.iter().map(|t| t.value(z)).sum())
            .collect()
    }
    /// Entries `(row, var, ∂f_row/∂z_var)` (one per pair; zeros omitted).
    pub fn jacobian(&self, z: &[f64]) -> Vec<(usize, usize, f64)> {
        let mut out = Vec::new();
        let mut acc: BTreeMap<usize, f64> = BTreeMap::new();
        for (r, row) in self.rows.iter().enumerate() {
            acc.clear();
            for t in row {
                for (q, &(v, _)) in t.powers.iter().enumerate() {
                    *acc.entry(v).or_insert(0.0) += t.derivative(z, q);
                }
            }
            out.extend(
                acc.iter()
                    .filter(|(_, d)| **d != 0.0)
                    .map(|(&v, &d)| (r, v, d)),
            );
        }
        out
    }
    /// Upper triangle `(i ≤ j)` of `∇²(Σ_r w_r f_r)`.
    pub fn weighted_hessian(&self, z: &[f64], w: &[f64]) -> Vec<(usize, usize, f64)> {
        let mut acc: BTreeMap<(usize, usize), f64> = BTreeMap::new();
        for (row, &wr) in self.rows.iter().zip(w) {
            if wr == 0.0 {
                continue;
            }
            for t in row {
                let n = t.powers.len();
                for q in 0..n {
                    for r in q..n {
                        let (vq, eq) = t.powers[q];
                        let vr = t.powers[r].0;
                        if q == r && eq < 2 {
                            continue;
                        }
                        let d = t.second_derivative(z, q, r);
                        if d != 0.0 {
                            let key = if vq <= vr { (vq, vr) } else { (vr, vq) };
                            *acc.entry(key).or_insert(0.0) += wr * d;
                        }
                    }
                }
            }
        }
        acc.into_iter()
            .filter(|(_, v)| *v != 0.0)
            .map(|((i, j), v)| (i, j, v))
            .collect()
    }
}

/// `⟨c(z), [g₁(z), …]⟩`: a zonotope whose centre and generators are polynomials in the
/// parameters `z` (spec §8).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamZonotope {
    /// Ids of the parameter factors, in the order of `z`.
    pub param_ids: Vec<u64>,
    pub center: PolyMap,
    pub generators: Vec<PolyMap>,
}

impl ParamZonotope {
    /// Centre and generator matrix at `z` (the tests' check of the anchored model).
    #[cfg(test)]
    pub fn eval(&self, z: &[f64]) -> (DVector<f64>, DMatrix<f64>) {
        let c = self.center.eval(z);
        let mut g = DMatrix::zeros(c.len(), self.generators.len());
        for (k, p) in self.generators.iter().enumerate() {
            g.column_mut(k).copy_from(&p.eval(z));
        }
        (c, g)
    }
}

/// Prop. 4.4 applied to the factors of `pz` that are **not** parameters (thesis sec. 5.3.4):
/// dependent generators are grouped by their exponent over the non-parameter factors; a group
/// with an all-even non-zero exponent contributes half of its polynomial coefficient to the
/// centre; independent generators are constant generators. At every parameter value `z` the
/// result is the Prop. 4.4 enclosure of the PZ with the parameters fixed to `z`.
pub fn enclose_over_factors(pz: &PolyZonotope, param_ids: &[u64]) -> ParamZonotope {
    let n = pz.dim();
    let p = param_ids.len();
    let ids = pz.ids();
    let pos_param: Vec<Option<usize>> = ids
        .iter()
        .map(|id| param_ids.iter().position(|x| x == id))
        .collect();
    let mut center = PolyMap::constant(pz.center().clone(), p);
    let mut groups: BTreeMap<Vec<u32>, PolyMap> = BTreeMap::new();
    let e = pz.exponents();
    let g = pz.dependent_generators();
    for k in 0..g.ncols() {
        let mut e_param = vec![0u32; p];
        let mut e_factor = Vec::with_capacity(ids.len());
        for (r, pp) in pos_param.iter().enumerate() {
            match pp {
                Some(q) => {
                    e_param[*q] += e[(r, k)];
                    e_factor.push(0);
                }
                None => e_factor.push(e[(r, k)]),
            }
        }
        let col = g.column(k).into_owned();
        if e_factor.iter().all(|&v| v == 0) {
            center.add_term(e_param, &col);
        } else if e_factor.iter().all(|&v| v % 2 == 0) {
            let half = &col * 0.5;
            center.add_term(e_param.clone(), &half);
            groups
                .entry(e_factor)
                .or_insert_with(|| PolyMap::zero(n, p))
                .add_term(e_param, &half);
        } else {
            groups
                .entry(e_factor)
                .or_insert_with(|| PolyMap::zero(n, p))
                .add_term(e_param, &col);
        }
    }
    let mut generators: Vec<PolyMap> = groups.into_values().collect();
    let gi = pz.independent_generators();
    for k in 0..gi.ncols() {
        generators.push(PolyMap::constant(gi.column(k).into_owned(), p));
    }
    ParamZonotope {
        param_ids: param_ids.to_vec(),
        center,
        generators,
    }
}

/// The template data shared by the law and the parameterized set.
#[derive(Debug, Clone, PartialEq)]
pub struct Template {
    /// `E`, one exponent vector per monomial (constant first).
    pub exponents: Vec<Vec<u32>>,
    /// `Ū = ⟨c_Ū, G_Ū⟩`.
    pub input_center: DVector<f64>,
    pub input_generators: DMatrix<f64>,
}

impl Template {
    /// `u(β) = c_Ū + G_Ū Σ_k P_{(:,k)} β^{E_k}` as a polynomial map in `β` (5.19).
    pub fn law(&self, p: &DMatrix<f64>) -> PolyMap {
        let nx = self.exponents[0].len();
        let mut law = PolyMap::constant(self.input_center.clone(), nx);
        let scaled = &self.input_generators * p;
        for (k, e) in self.exponents.iter().enumerate() {
            law.add_term(e.clone(), &scaled.column(k).into_owned());
        }
        law
    }
    pub fn len(&self) -> usize {
        self.exponents.len()
    }
    pub fn is_empty(&self) -> bool {
        self.exponents.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;
    use crate::sets::polyzonotope::fresh_ids;

    fn binomial(n: usize, k: usize) -> usize {
        (1..=k).fold(1, |acc, i| acc * (n + 1 - i) / i)
    }

    #[test]
    fn template_sizes_and_order() {
        assert_eq!(
            template_exponents(2, 1),
            vec![vec![0, 0], vec![1, 0], vec![0, 1]]
        );
        assert_eq!(
            template_exponents(2, 2),
            vec![
                vec![0, 0],
                vec![1, 0],
                vec![0, 1],
                vec![2, 0],
                vec![1, 1],
                vec![0, 2]
            ]
        );
        // a = C(κ + n, n): bicycle κ = 1 → 7, Van der Pol κ = 2 → 6 (spec A-5).
        for (n, k) in [(6, 1), (2, 2), (3, 3), (4, 2)] {
            let e = template_exponents(n, k);
            assert_eq!(e.len(), binomial(k + n, n));
            assert_eq!(template_size(n, k), e.len());
            let mut sorted = e.clone();
            sorted.sort();
            sorted.dedup();
            assert_eq!(sorted.len(), e.len(), "distinct");
            assert!(e.iter().all(|v| v.iter().sum::<u32>() <= k as u32));
        }
        assert_eq!(template_exponents(6, 1).len(), 7);
    }

    fn random_polymap(rng: &mut SplitMix64, dim: usize, vars: usize) -> PolyMap {
        let mut p = PolyMap::zero(dim, vars);
        for _ in 0..6 {
            let e: Vec<u32> = (0..vars).map(|_| rng.below(4) as u32).collect();
            p.add_term(e, &DVector::from_fn(dim, |_, _| rng.unit()));
        }
        p
    }

    #[test]
    fn polymap_derivatives_match_central_differences() {
        let mut rng = SplitMix64::new(4);
        for _ in 0..20 {
            let (m, p) = (3, 4);
            let f = random_polymap(&mut rng, m, p);
            // Include zero coordinates (exact derivatives there, spec A-19).
            let mut z: Vec<f64> = (0..p).map(|_| rng.unit()).collect();
            z[0] = 0.0;
            let h = 1e-6;
            let j = f.jacobian(&z);
            let w: Vec<f64> = (0..m).map(|_| rng.unit()).collect();
            let hs = f.weighted_hessian(&z, &w);
            for q in 0..p {
                let mut zp = z.clone();
                let mut zm = z.clone();
                zp[q] += h;
                zm[q] -= h;
                let fd = (f.eval(&zp) - f.eval(&zm)) / (2.0 * h);
                assert!((&fd - j.column(q)).amax() < 1e-7 * (1.0 + fd.amax()));
                let gp = f.jacobian(&zp).transpose() * DVector::from_column_slice(&w);
                let gm = f.jacobian(&zm).transpose() * DVector::from_column_slice(&w);
                let fd2 = (gp - gm) / (2.0 * h);
                assert!((&fd2 - hs.column(q)).amax() < 1e-6 * (1.0 + fd2.amax()));
            }
            assert!((&hs - hs.transpose()).amax() < 1e-12);
        }
    }

    /// Sparse rows agree with the dense maps: values, Jacobian, weighted Hessian.
    #[test]
    fn sparse_polys_agree_with_polymap() {
        let mut rng = SplitMix64::new(17);
        for _ in 0..20 {
            let (m, p) = (3, 5);
            let f = random_polymap(&mut rng, m, p);
            let mut sp = SparsePolys::new(p);
            for i in 0..m {
                let mut w = vec![0.0; m];
                w[i] = 1.0;
                sp.push_row(&f.combined_terms(&w));
            }
            let mut z: Vec<f64> = (0..p).map(|_| rng.unit()).collect();
            z[1] = 0.0;
            let v = sp.eval(&z);
            let want = f.eval(&z);
            for i in 0..m {
                assert!((v[i] - want[i]).abs() < 1e-12);
            }
            let mut j = DMatrix::zeros(m, p);
            for (r, c, x) in sp.jacobian(&z) {
                j[(r, c)] += x;
            }
            assert!((j - f.jacobian(&z)).amax() < 1e-12);
            let w: Vec<f64> = (0..m).map(|_| rng.unit()).collect();
            let mut h = DMatrix::zeros(p, p);
            for (a, b, x) in sp.weighted_hessian(&z, &w) {
                assert!(a <= b);
                h[(a, b)] += x;
                if a != b {
                    h[(b, a)] += x;
                }
            }
            assert!((h - f.weighted_hessian(&z, &w)).amax() < 1e-11);
        }
    }

    /// At fixed parameters the polynomial enclosure equals Prop. 4.4 of the resolved PZ.
    #[test]
    fn enclosure_over_factors_agrees_with_resolving_then_enclosing() {
        let mut rng = SplitMix64::new(9);
        for _ in 0..30 {
            let n = 2;
            let ids = fresh_ids(4); // two factors, two parameters
            let h = 6;
            let e = DMatrix::from_fn(4, h, |_, _| rng.below(3) as u32);
            let pz = PolyZonotope::new(
                DVector::from_fn(n, |_, _| rng.unit()),
                DMatrix::from_fn(n, h, |_, _| rng.unit()),
                DMatrix::from_fn(n, 1, |_, _| rng.unit()),
                e,
                ids.clone(),
            )
            .unwrap();
            let params = [ids[2], ids[3]];
            let pzo = enclose_over_factors(&pz, &params);
            let z = [rng.unit(), rng.unit()];
            let (c, g) = pzo.eval(&z);
            let want = pz
                .resolve(&[(params[0], z[0]), (params[1], z[1])])
                .unwrap()
                .to_zonotope();
            // Same zonotope: same support function in every direction.
            let got = crate::sets::Zonotope::new(c, g).unwrap();
            for _ in 0..8 {
                let l = DVector::from_fn(n, |_, _| rng.unit());
                let a = got.support_function(&l).unwrap();
                let b = want.support_function(&l).unwrap();
                assert!((a - b).abs() < 1e-10 * (1.0 + a.abs()), "{a} vs {b}");
            }
        }
    }
}
