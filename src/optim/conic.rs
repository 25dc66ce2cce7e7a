//! A thin modelling layer over Clarabel for the LPs, SOCPs and SDPs of the set library.
//!
//! Clarabel solves `min ½xᵀPx + qᵀx  s.t.  Ax + s = b, s ∈ K`. This module keeps the problem
//! data (sparse rows grouped into cone blocks), the settings and the solve separate, in the
//! style of Clarabel itself; statuses are mapped to [`OptimError`] so callers never inspect
//! raw solver codes.
//!
//! Row conventions (each row is `(a, b)` with sparse `a`):
//! * equality block: `aᵀx = b`;
//! * inequality block: `aᵀx ≤ b`;
//! * second-order cone block of k rows: `s_i = b_i − a_iᵀx`, `s_0 ≥ ‖(s_1, …, s_{k-1})‖₂`;
//! * exponential cone (3 rows): `(s_0, s_1, s_2)` with `s_1·exp(s_0/s_1) ≤ s_2`;
//! * PSD block (feature `sdp`) of order k: the k(k+1)/2 rows are the upper triangle of a
//!   symmetric matrix S stacked column by column, off-diagonal entries scaled by √2, and S ⪰ 0.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

// Clarabel's PSD cone calls BLAS and LAPACK (`dsyevr`, `dpotrf`, `dgemm`, …) through the `blas`
// and `lapack` crates, which only declare the symbols; the system's OpenBLAS (Debian's
// `libopenblas-dev`, LAPACK included) defines them.
#[cfg(feature = "sdp")]
#[link(name = "openblas")]
unsafe extern "C" {}

/// A sparse row: `(variable index, coefficient)` pairs.
pub type SparseRow = Vec<(usize, f64)>;

/// Errors of problem assembly and of the solve.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptimError {
    #[error("problem is infeasible (certificate found: {certificate})")]
    Infeasible { certificate: bool },
    #[error("problem is unbounded (certificate found: {certificate})")]
    Unbounded { certificate: bool },
    #[error("solver stopped at the iteration limit ({iterations} iterations)")]
    IterationLimit { iterations: u32 },
    #[error("solver stopped at the time limit")]
    TimeLimit,
    #[error("numerical trouble in the solver: {0}")]
    Numerical(String),
    #[error("invalid problem data: {0}")]
    InvalidProblem(String),
    #[error("this problem needs the `sdp` cargo feature (a system BLAS/LAPACK for Clarabel)")]
    SdpUnavailable,
}

/// Solver settings. Defaults are tighter than Clarabel's (1e-8) because the set library
/// decides containment from LP optima.
#[derive(Debug, Clone, PartialEq)]
pub struct ConicSettings {
    /// Absolute and relative duality-gap and feasibility tolerance.
    pub tolerance: f64,
    pub max_iterations: u32,
    /// Seconds; `f64::INFINITY` for none.
    pub time_limit: f64,
    /// Accept Clarabel's "almost solved" (reduced accuracy) as a solution.
    pub accept_reduced_accuracy: bool,
}

impl Default for ConicSettings {
    fn default() -> Self {
        ConicSettings {
            tolerance: 1e-10,
            max_iterations: 200,
            time_limit: f64::INFINITY,
            accept_reduced_accuracy: true,
        }
    }
}

impl ConicSettings {
    fn to_clarabel(&self) -> DefaultSettings<f64> {
        let mut s = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(self.max_iterations)
            .time_limit(self.time_limit)
            .build()
            .expect("static Clarabel settings are valid");
        s.tol_gap_abs = self.tolerance;
        s.tol_gap_rel = self.tolerance;
        s.tol_feas = self.tolerance;
        s.tol_ktratio = 1e-7;
        s
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Cone {
    Zero,
    Nonnegative,
    SecondOrder,
    Exponential,
    #[cfg_attr(not(feature = "sdp"), allow(dead_code))]
    PsdTriangle(usize),
}

#[derive(Debug, Clone)]
struct Block {
    cone: Cone,
    rows: Vec<(SparseRow, f64)>,
}

/// Problem data: variables, a (possibly quadratic) objective and cone blocks.
#[derive(Debug, Clone)]
pub struct ConicProblem {
    num_vars: usize,
    linear_cost: Vec<f64>,
    /// Upper-triangular entries of P.
    quadratic_cost: Vec<(usize, usize, f64)>,
    /// Constant added to the reported objective (from affine cost expressions).
    objective_offset: f64,
    blocks: Vec<Block>,
}

/// A solution and how it was obtained.
#[derive(Debug, Clone)]
pub struct ConicSolution {
    pub x: Vec<f64>,
    /// Duals `z` in the dual cone, in the row order of the blocks.
    pub z: Vec<f64>,
    /// Objective value including the constant of affine cost terms.
    pub objective: f64,
    pub iterations: u32,
    pub solve_time: f64,
    /// Clarabel returned "almost solved" (reduced accuracy).
    pub reduced_accuracy: bool,
    /// The settings of the solve.
    pub settings: ConicSettings,
}

impl ConicProblem {
    pub fn new(num_vars: usize) -> Self {
        ConicProblem {
            num_vars,
            linear_cost: vec![0.0; num_vars],
            quadratic_cost: Vec::new(),
            objective_offset: 0.0,
            blocks: Vec::new(),
        }
    }

    pub fn num_vars(&self) -> usize {
        self.num_vars
    }

    /// Appends `k` new variables and returns the index of the first.
    pub fn add_vars(&mut self, k: usize) -> usize {
        let first = self.num_vars;
        self.num_vars += k;
        self.linear_cost.resize(self.num_vars, 0.0);
        first
    }

    /// Adds `coef · x_var` to the linear objective (minimised).
    pub fn add_cost(&mut self, var: usize, coef: f64) {
        self.linear_cost[var] += coef;
    }

    /// Adds `½ coef x_i x_j` (i ≤ j, P symmetric upper) to the objective.
    pub fn add_quadratic_cost(&mut self, i: usize, j: usize, coef: f64) {
        let (i, j) = if i <= j { (i, j) } else { (j, i) };
        self.quadratic_cost.push((i, j, coef));
    }

    fn push_rows(&mut self, cone: Cone, rows: Vec<(SparseRow, f64)>) {
        let mergeable = matches!(cone, Cone::Zero | Cone::Nonnegative);
        if let Some(last) = self.blocks.last_mut()
            && mergeable
            && last.cone == cone
        {
            last.rows.extend(rows);
            return;
        }
        self.blocks.push(Block { cone, rows });
    }

    /// `aᵀx = b`.
    pub fn add_eq(&mut self, a: SparseRow, b: f64) {
        self.push_rows(Cone::Zero, vec![(a, b)]);
    }

    /// `aᵀx ≤ b`.
    pub fn add_le(&mut self, a: SparseRow, b: f64) {
        self.push_rows(Cone::Nonnegative, vec![(a, b)]);
    }

    /// `lo ≤ x_var ≤ hi` (either bound may be infinite).
    pub fn add_bounds(&mut self, var: usize, lo: f64, hi: f64) {
        if hi.is_finite() {
            self.add_le(vec![(var, 1.0)], hi);
        }
        if lo.is_finite() {
            self.add_le(vec![(var, -1.0)], -lo);
        }
    }

    /// Second-order cone on `s_i = b_i − a_iᵀx`: `s_0 ≥ ‖s_{1..}‖₂`.
    pub fn add_soc(&mut self, rows: Vec<(SparseRow, f64)>) {
        self.push_rows(Cone::SecondOrder, rows);
    }

    /// Exponential cone on the three slacks `s_i = b_i − a_iᵀx`.
    pub fn add_exp_cone(&mut self, rows: [(SparseRow, f64); 3]) {
        self.push_rows(Cone::Exponential, rows.into());
    }

    /// PSD cone of order `k` on the svec'ed slacks (see the module docs for the layout).
    #[cfg(feature = "sdp")]
    pub fn add_psd(&mut self, k: usize, rows: Vec<(SparseRow, f64)>) -> Result<(), OptimError> {
        if rows.len() != k * (k + 1) / 2 {
            return Err(OptimError::InvalidProblem(format!(
                "PSD block of order {k} needs {} rows, got {}",
                k * (k + 1) / 2,
                rows.len()
            )));
        }
        self.push_rows(Cone::PsdTriangle(k), rows);
        Ok(())
    }

    pub fn solve(&self, settings: &ConicSettings) -> Result<ConicSolution, OptimError> {
        let n = self.num_vars;
        let (mut ri, mut ci, mut vals, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut cones = Vec::with_capacity(self.blocks.len());
        for block in &self.blocks {
            for (row, rhs) in &block.rows {
                let r = b.len();
                for &(j, v) in row {
                    if j >= n {
                        return Err(OptimError::InvalidProblem(format!(
                            "row {r} references variable {j} of {n}"
                        )));
                    }
                    if !v.is_finite() {
                        return Err(OptimError::InvalidProblem(format!(
                            "row {r} has a non-finite coefficient"
                        )));
                    }
                    ri.push(r);
                    ci.push(j);
                    vals.push(v);
                }
                if !rhs.is_finite() {
                    return Err(OptimError::InvalidProblem(format!(
                        "row {r} has a non-finite bound"
                    )));
                }
                b.push(*rhs);
            }
            let k = block.rows.len();
            cones.push(match block.cone {
                Cone::Zero => SupportedConeT::ZeroConeT(k),
                Cone::Nonnegative => SupportedConeT::NonnegativeConeT(k),
                Cone::SecondOrder => SupportedConeT::SecondOrderConeT(k),
                Cone::Exponential => SupportedConeT::ExponentialConeT(),
                #[cfg(feature = "sdp")]
                Cone::PsdTriangle(order) => SupportedConeT::PSDTriangleConeT(order),
                #[cfg(not(feature = "sdp"))]
                Cone::PsdTriangle(_) => return Err(OptimError::SdpUnavailable),
            });
        }
        let m = b.len();
        if self.linear_cost.iter().any(|c| !c.is_finite()) {
            return Err(OptimError::InvalidProblem("non-finite objective".into()));
        }
        let a = CscMatrix::new_from_triplets(m, n, ri, ci, vals);
        let (pi, pj, pv): (Vec<_>, Vec<_>, Vec<_>) = {
            let mut pi = Vec::new();
            let mut pj = Vec::new();
            let mut pv = Vec::new();
            for &(i, j, v) in &self.quadratic_cost {
                pi.push(i);
                pj.push(j);
                pv.push(v);
            }
            (pi, pj, pv)
        };
        let p = CscMatrix::new_from_triplets(n, n, pi, pj, pv);
        let mut solver = DefaultSolver::new(
            &p,
            &self.linear_cost,
            &a,
            &b,
            &cones,
            settings.to_clarabel(),
        )
        .map_err(|e| OptimError::InvalidProblem(e.to_string()))?;
        solver.solve();
        let sol = &solver.solution;
        let ok = |reduced| ConicSolution {
            x: sol.x.clone(),
            z: sol.z.clone(),
            objective: sol.obj_val + self.objective_offset,
            iterations: sol.iterations,
            solve_time: sol.solve_time,
            reduced_accuracy: reduced,
            settings: settings.clone(),
        };
        match sol.status {
            SolverStatus::Solved => Ok(ok(false)),
            SolverStatus::AlmostSolved if settings.accept_reduced_accuracy => Ok(ok(true)),
            SolverStatus::PrimalInfeasible => Err(OptimError::Infeasible { certificate: true }),
            SolverStatus::AlmostPrimalInfeasible => {
                Err(OptimError::Infeasible { certificate: false })
            }
            SolverStatus::DualInfeasible => Err(OptimError::Unbounded { certificate: true }),
            SolverStatus::AlmostDualInfeasible => Err(OptimError::Unbounded { certificate: false }),
            SolverStatus::MaxIterations => Err(OptimError::IterationLimit {
                iterations: sol.iterations,
            }),
            SolverStatus::MaxTime => Err(OptimError::TimeLimit),
            SolverStatus::NumericalError => Err(OptimError::Numerical(
                "the interior-point solver hit a numerical error".into(),
            )),
            SolverStatus::InsufficientProgress => Err(OptimError::Numerical(
                "the interior-point solver made insufficient progress".into(),
            )),
            other => Err(OptimError::Numerical(format!(
                "the interior-point solver stopped with status {other:?}"
            ))),
        }
    }
}

/// An affine expression `Σ aᵢ xᵢ + c` over the variables of a [`ConicProblem`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AffineExpr {
    pub terms: SparseRow,
    pub constant: f64,
}

impl AffineExpr {
    /// The variable `x_i`.
    pub fn var(i: usize) -> AffineExpr {
        AffineExpr {
            terms: vec![(i, 1.0)],
            constant: 0.0,
        }
    }
    pub fn constant(c: f64) -> AffineExpr {
        AffineExpr {
            terms: Vec::new(),
            constant: c,
        }
    }
    /// `Σ coefᵢ x_{varᵢ} + c`.
    pub fn linear(terms: SparseRow, constant: f64) -> AffineExpr {
        AffineExpr { terms, constant }
    }
    /// Adds `coef · x_i`.
    pub fn add_term(mut self, i: usize, coef: f64) -> AffineExpr {
        self.terms.push((i, coef));
        self
    }
    pub fn scaled(&self, s: f64) -> AffineExpr {
        AffineExpr {
            terms: self.terms.iter().map(|&(i, v)| (i, s * v)).collect(),
            constant: s * self.constant,
        }
    }
    pub fn plus(&self, other: &AffineExpr) -> AffineExpr {
        let mut terms = self.terms.clone();
        terms.extend_from_slice(&other.terms);
        AffineExpr {
            terms,
            constant: self.constant + other.constant,
        }
    }
    pub fn minus(&self, other: &AffineExpr) -> AffineExpr {
        self.plus(&other.scaled(-1.0))
    }
    /// Value at a point.
    pub fn value(&self, x: &[f64]) -> f64 {
        self.terms.iter().map(|&(i, v)| v * x[i]).sum::<f64>() + self.constant
    }
    /// Terms with equal variables merged and zero coefficients dropped.
    fn merged(&self) -> SparseRow {
        let mut t = self.terms.clone();
        t.sort_by_key(|&(i, _)| i);
        let mut out: SparseRow = Vec::with_capacity(t.len());
        for (i, v) in t {
            match out.last_mut() {
                Some(last) if last.0 == i => last.1 += v,
                _ => out.push((i, v)),
            }
        }
        out.retain(|&(_, v)| v != 0.0);
        out
    }
}

/// A contiguous block of variables (a vector variable).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VarBlock {
    pub first: usize,
    pub len: usize,
}

impl VarBlock {
    pub fn index(&self, k: usize) -> usize {
        assert!(k < self.len, "index {k} outside a block of {}", self.len);
        self.first + k
    }
    pub fn expr(&self, k: usize) -> AffineExpr {
        AffineExpr::var(self.index(k))
    }
    /// The block's values in a solution vector.
    pub fn values<'a>(&self, x: &'a [f64]) -> &'a [f64] {
        &x[self.first..self.first + self.len]
    }
}

/// A matrix variable stored column by column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MatrixVar {
    pub first: usize,
    pub rows: usize,
    pub cols: usize,
}

impl MatrixVar {
    pub fn index(&self, i: usize, j: usize) -> usize {
        assert!(
            i < self.rows && j < self.cols,
            "entry ({i}, {j}) outside the matrix"
        );
        self.first + j * self.rows + i
    }
    pub fn expr(&self, i: usize, j: usize) -> AffineExpr {
        AffineExpr::var(self.index(i, j))
    }
}

impl ConicProblem {
    pub fn add_var_block(&mut self, len: usize) -> VarBlock {
        VarBlock {
            first: self.add_vars(len),
            len,
        }
    }
    pub fn add_matrix_var(&mut self, rows: usize, cols: usize) -> MatrixVar {
        MatrixVar {
            first: self.add_vars(rows * cols),
            rows,
            cols,
        }
    }
    /// Adds the affine expression to the (minimised) objective.
    pub fn add_expr_cost(&mut self, e: &AffineExpr) {
        for &(i, v) in &e.terms {
            self.add_cost(i, v);
        }
        self.objective_offset += e.constant;
    }
    /// `e = 0`.
    pub fn constrain_eq(&mut self, e: &AffineExpr) {
        self.add_eq(e.merged(), -e.constant);
    }
    /// `e ≤ 0`.
    pub fn constrain_le(&mut self, e: &AffineExpr) {
        self.add_le(e.merged(), -e.constant);
    }
    /// `‖(v₁, …, v_k)‖₂ ≤ t`.
    pub fn constrain_norm(&mut self, t: &AffineExpr, v: &[AffineExpr]) {
        // Slack s = b − a x with s_0 = t, s_i = v_i.
        let mut rows = Vec::with_capacity(v.len() + 1);
        for e in std::iter::once(t).chain(v.iter()) {
            let neg = e.merged().into_iter().map(|(i, c)| (i, -c)).collect();
            rows.push((neg, e.constant));
        }
        self.add_soc(rows);
    }
    /// A new variable `s` with `−s ≤ e ≤ s`, i.e. `s ≥ |e|` (thesis (2.15)); minimising `s`
    /// (or a positive multiple of it) makes `s = |e|`.
    pub fn abs_epigraph(&mut self, e: &AffineExpr) -> usize {
        let s = self.add_vars(1);
        self.constrain_le(&e.minus(&AffineExpr::var(s)));
        self.constrain_le(&e.scaled(-1.0).minus(&AffineExpr::var(s)));
        s
    }
    /// A new variable `s` with `eᵢ ≤ s` for all i, i.e. `s ≥ maxᵢ eᵢ` (thesis (2.19)).
    pub fn max_epigraph(&mut self, es: &[AffineExpr]) -> usize {
        let s = self.add_vars(1);
        for e in es {
            self.constrain_le(&e.minus(&AffineExpr::var(s)));
        }
        s
    }
}

/// Index of the svec row for entry (i, j), i ≤ j, of a k×k symmetric matrix
/// (upper triangle, column by column).
pub fn svec_index(i: usize, j: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    j * (j + 1) / 2 + i
}

/// svec scaling of entry (i, j): 1 on the diagonal, √2 off it.
pub fn svec_scale(i: usize, j: usize) -> f64 {
    if i == j {
        1.0
    } else {
        std::f64::consts::SQRT_2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_lp_matches_hand_solution() {
        // max x + y s.t. x + 2y ≤ 4, 3x + y ≤ 6, x, y ≥ 0  → x = 8/5, y = 6/5, value 14/5.
        let mut p = ConicProblem::new(2);
        p.add_cost(0, -1.0);
        p.add_cost(1, -1.0);
        p.add_le(vec![(0, 1.0), (1, 2.0)], 4.0);
        p.add_le(vec![(0, 3.0), (1, 1.0)], 6.0);
        p.add_bounds(0, 0.0, f64::INFINITY);
        p.add_bounds(1, 0.0, f64::INFINITY);
        let s = p.solve(&ConicSettings::default()).unwrap();
        assert!((s.objective + 2.8).abs() < 1e-8);
        assert!((s.x[0] - 1.6).abs() < 1e-7 && (s.x[1] - 1.2).abs() < 1e-7);
    }

    #[test]
    fn statuses_are_typed() {
        let mut p = ConicProblem::new(1);
        p.add_le(vec![(0, 1.0)], -1.0);
        p.add_le(vec![(0, -1.0)], -1.0); // x ≤ -1 and x ≥ 1
        assert!(matches!(
            p.solve(&ConicSettings::default()),
            Err(OptimError::Infeasible { .. })
        ));
        let mut u = ConicProblem::new(1);
        u.add_cost(0, -1.0);
        u.add_le(vec![(0, -1.0)], 0.0);
        assert!(matches!(
            u.solve(&ConicSettings::default()),
            Err(OptimError::Unbounded { .. })
        ));
        let mut bad = ConicProblem::new(1);
        bad.add_le(vec![(3, 1.0)], 0.0);
        assert!(matches!(
            bad.solve(&ConicSettings::default()),
            Err(OptimError::InvalidProblem(_))
        ));
    }

    #[test]
    fn second_order_cone_distance_to_a_line() {
        // min t s.t. ‖(x, y) − (1, 1)‖ ≤ t, x + y = 0 → √2.
        let mut p = ConicProblem::new(3);
        p.add_cost(2, 1.0);
        p.add_eq(vec![(0, 1.0), (1, 1.0)], 0.0);
        p.add_soc(vec![
            (vec![(2, -1.0)], 0.0),
            (vec![(0, -1.0)], -1.0),
            (vec![(1, -1.0)], -1.0),
        ]);
        let s = p.solve(&ConicSettings::default()).unwrap();
        assert!((s.objective - 2f64.sqrt()).abs() < 1e-7);
    }

    #[test]
    fn l1_fit_by_abs_epigraphs_is_the_median() {
        // min Σ |x − aᵢ| over x: any median; with an odd count the middle value, cost known.
        let data = [3.0, -1.0, 7.0, 2.0, 10.0];
        let mut p = ConicProblem::new(0);
        let x = p.add_var_block(1);
        for a in data {
            let s = p.abs_epigraph(&x.expr(0).plus(&AffineExpr::constant(-a)));
            p.add_cost(s, 1.0);
        }
        let sol = p.solve(&ConicSettings::default()).unwrap();
        assert!((x.values(&sol.x)[0] - 3.0).abs() < 1e-7);
        let cost: f64 = data.iter().map(|a| (3.0 - a).abs()).sum();
        assert!((sol.objective - cost).abs() < 1e-7);
        assert_eq!(sol.settings, ConicSettings::default());
    }

    #[test]
    fn chebyshev_center_by_max_epigraph() {
        // min over x of max |x − aᵢ| = half the range, at the midpoint.
        let data = [1.0, 4.0, -2.0];
        let mut p = ConicProblem::new(1);
        let mut es = Vec::new();
        for a in data {
            es.push(AffineExpr::linear(vec![(0, 1.0)], -a));
            es.push(AffineExpr::linear(vec![(0, -1.0)], a));
        }
        let s = p.max_epigraph(&es);
        p.add_expr_cost(&AffineExpr::var(s).plus(&AffineExpr::constant(10.0)));
        let sol = p.solve(&ConicSettings::default()).unwrap();
        assert!((sol.x[0] - 1.0).abs() < 1e-7);
        assert!((sol.objective - 13.0).abs() < 1e-7, "offset included");
    }

    #[test]
    fn matrix_variables_and_norm_constraints() {
        // min t s.t. ‖M − C‖_F ≤ t with M's trace fixed to 0: projection onto trace-zero matrices.
        let c = [1.0, 2.0, 3.0, 5.0]; // column-major 2×2: [[1, 3], [2, 5]]
        let mut p = ConicProblem::new(0);
        let m = p.add_matrix_var(2, 2);
        let t = p.add_var_block(1);
        let diffs: Vec<AffineExpr> = (0..2)
            .flat_map(|j| (0..2).map(move |i| (i, j)))
            .map(|(i, j)| m.expr(i, j).plus(&AffineExpr::constant(-c[j * 2 + i])))
            .collect();
        p.constrain_norm(&t.expr(0), &diffs);
        p.constrain_eq(&m.expr(0, 0).plus(&m.expr(1, 1)));
        p.add_cost(t.index(0), 1.0);
        let sol = p.solve(&ConicSettings::default()).unwrap();
        // Distance of C to the trace-zero subspace: |tr C| / √2 = 6/√2.
        assert!((sol.objective - 6.0 / 2f64.sqrt()).abs() < 1e-7);
        assert!((sol.x[m.index(0, 0)] - (1.0 - 3.0)).abs() < 1e-6);
        assert!((sol.x[m.index(1, 1)] - (5.0 - 3.0)).abs() < 1e-6);
        assert!((sol.x[m.index(1, 0)] - 2.0).abs() < 1e-6);
    }

    #[test]
    fn affine_expressions_merge_terms() {
        let e = AffineExpr::var(2)
            .add_term(0, 1.5)
            .plus(&AffineExpr::var(2).scaled(-1.0))
            .plus(&AffineExpr::constant(4.0));
        assert_eq!(e.merged(), vec![(0, 1.5)]);
        assert!((e.value(&[2.0, 0.0, 9.0]) - 7.0).abs() < 1e-15);
    }

    #[test]
    fn svec_layout() {
        assert_eq!(svec_index(0, 0), 0);
        assert_eq!(svec_index(0, 1), 1);
        assert_eq!(svec_index(1, 1), 2);
        assert_eq!(svec_index(2, 0), 3);
        assert_eq!(svec_index(2, 2), 5);
    }
}
