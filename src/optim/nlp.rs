//! A smooth NLP solver: `min f(z)  s.t.  g(z) ≤ 0, h(z) = 0, lo ≤ z ≤ hi`.
//!
//! Trust-region Sℓ1QP (Fletcher's ℓ1 exact-penalty SQP). Each iteration solves, with Clarabel,
//! the elastic QP
//!
//! ```text
//! min  ∇fᵀd + ½ dᵀB d + ν (Σ tᵢ + Σ (pⱼ + qⱼ))
//! s.t. g + J_g d ≤ t,  h + J_h d = p − q,  t, p, q ≥ 0,
//!      max(lo − z, −Δ) ≤ d ≤ min(hi − z, Δ)
//! ```
//!
//! which is always feasible; its multipliers estimate the NLP's. Steps are accepted on the
//! ratio of actual to predicted decrease of the merit `φ = f + ν(‖g⁺‖₁ + ‖h‖₁)`, with one
//! second-order correction (against the Maratos effect) before a step is rejected. `B` is the
//! caller's exact Hessian of the Lagrangian, convexified by lifting its eigenvalues to at least
//! `settings.min_curvature · max(1, |λ|max)`, or a damped BFGS approximation (Powell) when the
//! problem supplies no Hessian. The penalty ν grows ×10 while some QP multiplier reaches it.
//!
//! Bounds are never violated by iterates (the start is projected into them). Termination is on
//! the scaled KKT residuals, reported in every result.
//!
//! `B` is held dense (n² entries): the synthesis NLPs have at most a few hundred variables.
//! Jacobians are sparse triplets.

use nalgebra::{DMatrix, DVector};

use super::conic::{ConicProblem, ConicSettings, OptimError};

/// Sparse matrix entries `(row, column, value)`; duplicates are summed.
pub type Triplets = Vec<(usize, usize, f64)>;

/// The problem, evaluated by the caller with exact first derivatives.
pub trait NlpProblem {
    fn num_vars(&self) -> usize;
    /// Number of inequality constraints `g(z) ≤ 0`.
    fn num_ineq(&self) -> usize;
    /// Number of equality constraints `h(z) = 0`.
    fn num_eq(&self) -> usize;
    /// Lower and upper bounds of `z` (infinite entries for none).
    fn bounds(&self) -> (Vec<f64>, Vec<f64>);
    fn objective(&self, z: &[f64]) -> Result<f64, String>;
    fn gradient(&self, z: &[f64]) -> Result<Vec<f64>, String>;
    /// `(g(z), h(z))`.
    fn constraints(&self, z: &[f64]) -> Result<(Vec<f64>, Vec<f64>), String>;
    /// `(J_g(z), J_h(z))` as triplets.
    fn jacobians(&self, z: &[f64]) -> Result<(Triplets, Triplets), String>;
    /// Positive definite start of the BFGS approximation, upper triangle as triplets (for
    /// example the objective's Hessian plus a small diagonal); `None` is the identity.
    fn bfgs_start(&self, _z: &[f64]) -> Option<Triplets> {
        None
    }
    /// Hessian of `σ f + λᵀg + μᵀh`, upper triangle (`i ≤ j`) as triplets; `None` selects BFGS.
    fn hessian(
        &self,
        _z: &[f64],
        _sigma: f64,
        _lambda: &[f64],
        _mu: &[f64],
    ) -> Option<Result<Triplets, String>> {
        None
    }
}

/// Settings (all recorded in the result).
#[derive(Debug, Clone, PartialEq)]
pub struct NlpSettings {
    /// KKT tolerance: stationarity relative to `max(1, ‖∇f‖∞)`, feasibility and complementarity
    /// absolute.
    pub tolerance: f64,
    pub max_iterations: usize,
    /// Initial trust-region radius (∞-norm).
    pub initial_radius: f64,
    pub max_radius: f64,
    /// Initial ℓ1 penalty ν.
    pub initial_penalty: f64,
    /// ν above which a problem whose linearization stays infeasible is declared infeasible.
    pub max_penalty: f64,
    /// Relative eigenvalue floor of the convexified Hessian.
    pub min_curvature: f64,
    /// Use BFGS even when the problem has a Hessian.
    pub force_bfgs: bool,
    /// Stop with [`NlpError::Stalled`] when the merit `f + ν‖viol‖₁` fell by less than
    /// `progress_tolerance · (1 + |merit|)` over the last `progress_window` iterations
    /// (0: off). For models that are approximations anyway, where the last digits of a slowly
    /// converging solve buy nothing.
    pub progress_window: usize,
    pub progress_tolerance: f64,
    /// Settings of the QP subproblems.
    pub qp: ConicSettings,
}

impl Default for NlpSettings {
    fn default() -> Self {
        NlpSettings {
            tolerance: 1e-9,
            max_iterations: 500,
            initial_radius: 1.0,
            max_radius: 1e6,
            initial_penalty: 10.0,
            max_penalty: 1e10,
            min_curvature: 1e-8,
            force_bfgs: false,
            progress_window: 0,
            progress_tolerance: 0.0,
            qp: ConicSettings {
                tolerance: 1e-11,
                ..ConicSettings::default()
            },
        }
    }
}

/// First-order optimality residuals at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KktResiduals {
    /// ∞-norm of the projected Lagrangian gradient, divided by `max(1, ‖∇f‖∞)`.
    pub stationarity: f64,
    /// Largest constraint violation.
    pub feasibility: f64,
    /// Largest `|λᵢ gᵢ|`.
    pub complementarity: f64,
}

impl std::fmt::Display for KktResiduals {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "stationarity {:.2e}, feasibility {:.2e}, complementarity {:.2e}",
            self.stationarity, self.feasibility, self.complementarity
        )
    }
}

/// A (locally) optimal point.
#[derive(Debug, Clone, PartialEq)]
pub struct NlpSolution {
    pub z: Vec<f64>,
    pub objective: f64,
    /// Multipliers of `g ≤ 0` (≥ 0) and of `h = 0`.
    pub lambda: Vec<f64>,
    pub mu: Vec<f64>,
    pub iterations: usize,
    pub kkt: KktResiduals,
    /// Hessian used: exact (convexified) or BFGS.
    pub used_bfgs: bool,
    pub settings: NlpSettings,
}

/// Why a solve did not return an optimum. Each variant carries what a caller needs to act.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NlpError {
    #[error("invalid problem: {0}")]
    InvalidProblem(String),
    #[error("evaluation failed at iteration {iteration}: {message}")]
    Evaluation { iteration: usize, message: String },
    /// The penalty reached its limit with the linearized constraints still violated: a
    /// stationary point of the infeasibility (the constraints are locally inconsistent).
    #[error("locally infeasible: constraint violation {violation:.3e} at the last iterate")]
    LocallyInfeasible { violation: f64, z: Vec<f64> },
    /// The iteration limit, with the last iterate and its residuals.
    #[error("iteration limit after {iterations} iterations (KKT residuals: {kkt})")]
    IterationLimit {
        iterations: usize,
        z: Vec<f64>,
        kkt: KktResiduals,
    },
    /// The trust region collapsed before the KKT tolerance was met (typically inconsistent
    /// derivatives or a tolerance below the problem's noise).
    #[error("no progress: trust region below {radius:.1e} (KKT residuals: {kkt})")]
    NoProgress {
        radius: f64,
        z: Vec<f64>,
        kkt: KktResiduals,
    },
    /// The merit stopped improving (see [`NlpSettings::progress_window`]), with the last
    /// iterate and its residuals.
    #[error("stalled after {iterations} iterations (KKT residuals: {kkt})")]
    Stalled {
        iterations: usize,
        z: Vec<f64>,
        kkt: KktResiduals,
    },
    /// The monitor of [`solve_monitored`] asked to stop.
    #[error("interrupted at iteration {iterations}")]
    Interrupted { iterations: usize, z: Vec<f64> },
    /// The QP subproblem failed [`MAX_QP_FAILURES`] times in a row although the trust region
    /// shrank after each failure (the elastic QP is bounded and feasible by construction, so
    /// this is numerical: e.g. a penalty many decades above the objective's scale). Carries
    /// the last accepted iterate, whose merit is no worse than the start's.
    #[error("QP subproblem failed at iteration {iterations}: {error}")]
    Qp {
        iterations: usize,
        z: Vec<f64>,
        error: OptimError,
    },
}

struct Point {
    z: Vec<f64>,
    f: f64,
    grad: Vec<f64>,
    g: Vec<f64>,
    h: Vec<f64>,
    jg: Triplets,
    jh: Triplets,
}

struct Evaluator<'a> {
    p: &'a dyn NlpProblem,
    iteration: usize,
}

impl Evaluator<'_> {
    fn err(&self, message: String) -> NlpError {
        NlpError::Evaluation {
            iteration: self.iteration,
            message,
        }
    }
    fn values(&self, z: &[f64]) -> Result<(f64, Vec<f64>, Vec<f64>), NlpError> {
        let f = self.p.objective(z).map_err(|e| self.err(e))?;
        let (g, h) = self.p.constraints(z).map_err(|e| self.err(e))?;
        if g.len() != self.p.num_ineq() || h.len() != self.p.num_eq() {
            return Err(NlpError::InvalidProblem(format!(
                "constraints returned {} + {} values, expected {} + {}",
                g.len(),
                h.len(),
                self.p.num_ineq(),
                self.p.num_eq()
            )));
        }
        if !f.is_finite() || g.iter().chain(&h).any(|v| !v.is_finite()) {
            return Err(self.err("non-finite objective or constraint value".into()));
        }
        Ok((f, g, h))
    }
    fn point(&self, z: Vec<f64>) -> Result<Point, NlpError> {
        let (f, g, h) = self.values(&z)?;
        let grad = self.p.gradient(&z).map_err(|e| self.err(e))?;
        let n = self.p.num_vars();
        if grad.len() != n || grad.iter().any(|v| !v.is_finite()) {
            return Err(self.err("gradient has the wrong length or non-finite entries".into()));
        }
        let (jg, jh) = self.p.jacobians(&z).map_err(|e| self.err(e))?;
        for (rows, jac) in [(g.len(), &jg), (h.len(), &jh)] {
            if jac
                .iter()
                .any(|&(i, j, v)| i >= rows || j >= n || !v.is_finite())
            {
                return Err(self.err("Jacobian entry out of range or non-finite".into()));
            }
        }
        Ok(Point {
            z,
            f,
            grad,
            g,
            h,
            jg,
            jh,
        })
    }
}

fn violation(g: &[f64], h: &[f64]) -> f64 {
    g.iter()
        .map(|v| v.max(0.0))
        .chain(h.iter().map(|v| v.abs()))
        .fold(0.0, f64::max)
}

fn l1_violation(g: &[f64], h: &[f64]) -> f64 {
    g.iter().map(|v| v.max(0.0)).sum::<f64>() + h.iter().map(|v| v.abs()).sum::<f64>()
}

/// `Jᵀ v` for triplets.
fn jt_times(j: &Triplets, v: &[f64], n: usize) -> Vec<f64> {
    let mut out = vec![0.0; n];
    for &(r, c, x) in j {
        out[c] += x * v[r];
    }
    out
}

/// `J d` for triplets.
fn j_times(j: &Triplets, d: &[f64], m: usize) -> Vec<f64> {
    let mut out = vec![0.0; m];
    for &(r, c, x) in j {
        out[r] += x * d[c];
    }
    out
}

/// Gradient of the Lagrangian `∇f + J_gᵀλ + J_hᵀμ`.
fn lagrangian_gradient(pt: &Point, lambda: &[f64], mu: &[f64]) -> Vec<f64> {
    let n = pt.z.len();
    let a = jt_times(&pt.jg, lambda, n);
    let b = jt_times(&pt.jh, mu, n);
    (0..n).map(|i| pt.grad[i] + a[i] + b[i]).collect()
}

fn kkt(pt: &Point, lambda: &[f64], mu: &[f64], lo: &[f64], hi: &[f64]) -> KktResiduals {
    let gl = lagrangian_gradient(pt, lambda, mu);
    let scale = pt.grad.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    let mut stat = 0.0f64;
    for i in 0..gl.len() {
        let tol = 1e-10 * (1.0 + pt.z[i].abs());
        let at_lo = pt.z[i] - lo[i] <= tol;
        let at_hi = hi[i] - pt.z[i] <= tol;
        // At a lower bound the bound multiplier absorbs a positive gradient, at an upper bound a
        // negative one.
        let r = match (at_lo, at_hi) {
            (true, true) => 0.0,
            (true, false) => (-gl[i]).max(0.0),
            (false, true) => gl[i].max(0.0),
            (false, false) => gl[i].abs(),
        };
        stat = stat.max(r);
    }
    let comp =
        pt.g.iter()
            .zip(lambda)
            .map(|(g, l)| (g * l).abs())
            .fold(0.0, f64::max);
    KktResiduals {
        stationarity: stat / scale,
        feasibility: violation(&pt.g, &pt.h),
        complementarity: comp,
    }
}

/// Dense BFGS matrices stay below 8 · 4000² B = 128 MB.
pub const MAX_BFGS_VARS: usize = 4000;
/// Consecutive QP failures after which a solve gives up with [`NlpError::Qp`].
pub const MAX_QP_FAILURES: usize = 3;

/// Symmetric dense matrix from upper-triangle triplets.
fn dense_symmetric(n: usize, t: &Triplets) -> Result<DMatrix<f64>, String> {
    let mut m = DMatrix::zeros(n, n);
    for &(i, j, v) in t {
        if i >= n || j >= n || !v.is_finite() {
            return Err("Hessian entry out of range or non-finite".into());
        }
        let (i, j) = if i <= j { (i, j) } else { (j, i) };
        m[(i, j)] += v;
        if i != j {
            m[(j, i)] += v;
        }
    }
    Ok(m)
}

/// The QP's curvature `B`: a dense symmetric block on the `active` variables and `floor` on
/// the diagonal of every other variable (uncoupled, no curvature of their own). Problems whose
/// curvature touches few of many variables (epigraph and slack variables) never build an
/// `n × n` matrix.
#[derive(Debug, Clone, PartialEq)]
struct Curvature {
    n: usize,
    active: Vec<usize>,
    block: DMatrix<f64>,
    floor: f64,
}

impl Curvature {
    /// A dense `B` (BFGS): every variable active.
    fn dense(b: &DMatrix<f64>) -> Self {
        Curvature {
            n: b.nrows(),
            active: (0..b.nrows()).collect(),
            block: b.clone(),
            floor: 0.0,
        }
    }

    /// The variables outside the block (floor on the diagonal).
    fn inactive(&self) -> impl Iterator<Item = usize> + '_ {
        let mut is_active = vec![false; self.n];
        for &i in &self.active {
            is_active[i] = true;
        }
        (0..self.n).filter(move |&i| !is_active[i])
    }

    /// `dᵀ B d`.
    fn quadratic_form(&self, d: &[f64]) -> f64 {
        let da = DVector::from_iterator(self.active.len(), self.active.iter().map(|&i| d[i]));
        let inactive: f64 = self.inactive().map(|i| d[i] * d[i]).sum();
        (da.transpose() * &self.block * &da)[0] + self.floor * inactive
    }

    /// The upper triangle `(i, j, B_ij)`, `i ≤ j`, of the non-zero entries.
    fn upper_triangle(&self) -> Triplets {
        let mut out = Vec::new();
        for (a, &i) in self.active.iter().enumerate() {
            for (c, &j) in self.active.iter().enumerate() {
                let v = self.block[(a, c)];
                if i <= j && v != 0.0 {
                    out.push((i, j, v));
                }
            }
        }
        if self.floor != 0.0 {
            out.extend(self.inactive().map(|i| (i, i, self.floor)));
        }
        out
    }

    #[cfg(test)]
    fn to_dense(&self) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(self.n, self.n);
        for (i, j, v) in self.upper_triangle() {
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
        m
    }
}

/// The symmetric `B` of Hessian triplets (entries summed, `(i, j)` and `(j, i)` alike) with
/// its eigenvalues lifted to at least `floor · max(1, |λ|max)`. Only the variables with a
/// non-zero row are decomposed (the others are uncoupled with eigenvalue 0 and get the floor on
/// the diagonal).
fn convexify(n: usize, t: &Triplets, floor: f64) -> Result<Curvature, String> {
    let mut touched = vec![false; n];
    for &(i, j, v) in t {
        if i >= n || j >= n || !v.is_finite() {
            return Err("Hessian entry out of range or non-finite".into());
        }
        touched[i] = true;
        touched[j] = true;
    }
    let candidates: Vec<usize> = (0..n).filter(|&i| touched[i]).collect();
    let mut local = vec![usize::MAX; n];
    for (a, &i) in candidates.iter().enumerate() {
        local[i] = a;
    }
    // As `dense_symmetric`: an off-diagonal triplet counts for (i, j) and (j, i).
    let mut sym = DMatrix::zeros(candidates.len(), candidates.len());
    for &(i, j, v) in t {
        let (a, c) = (local[i], local[j]);
        sym[(a, c)] += v;
        if a != c {
            sym[(c, a)] += v;
        }
    }
    let keep: Vec<usize> = (0..candidates.len())
        .filter(|&a| sym.row(a).iter().any(|&v| v != 0.0))
        .collect();
    let active: Vec<usize> = keep.iter().map(|&a| candidates[a]).collect();
    let sub = DMatrix::from_fn(keep.len(), keep.len(), |a, c| sym[(keep[a], keep[c])]);
    if active.is_empty() {
        return Ok(Curvature {
            n,
            active,
            block: sub,
            floor,
        });
    }
    let eig = sub.clone().symmetric_eigen();
    let scale = eig.eigenvalues.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    let lo = floor * scale;
    if eig.eigenvalues.iter().all(|&v| v >= lo) {
        return Ok(Curvature {
            n,
            active,
            block: sub,
            floor: lo,
        });
    }
    let d = DMatrix::from_diagonal(&eig.eigenvalues.map(|v| v.max(lo)));
    let q = &eig.eigenvectors;
    let lifted = q * d * q.transpose();
    Ok(Curvature {
        n,
        active,
        block: (&lifted + lifted.transpose()) * 0.5,
        floor: lo,
    })
}

struct QpStep {
    d: Vec<f64>,
    lambda: Vec<f64>,
    mu: Vec<f64>,
    /// Model value m(d) − m(0) of the penalty QP (≤ 0).
    model_change: f64,
}

/// Solves the elastic QP; `g0`, `h0` are the constraint constants (the values at z, or the
/// second-order-corrected ones).
#[allow(clippy::too_many_arguments)]
fn solve_qp(
    pt: &Point,
    g0: &[f64],
    h0: &[f64],
    b: &Curvature,
    nu: f64,
    radius: f64,
    lo: &[f64],
    hi: &[f64],
    settings: &ConicSettings,
) -> Result<QpStep, OptimError> {
    #[cfg(test)]
    if tests::qp_fault(radius) {
        return Err(OptimError::Unbounded { certificate: true });
    }
    let n = pt.z.len();
    let (mg, mh) = (g0.len(), h0.len());
    let mut qp = ConicProblem::new(n);
    let t0 = qp.add_vars(mg);
    let p0 = qp.add_vars(mh);
    let q0 = qp.add_vars(mh);
    for i in 0..n {
        qp.add_cost(i, pt.grad[i]);
    }
    for (i, j, v) in b.upper_triangle() {
        qp.add_quadratic_cost(i, j, v);
    }
    for k in 0..mg {
        qp.add_cost(t0 + k, nu);
    }
    for k in 0..mh {
        qp.add_cost(p0 + k, nu);
        qp.add_cost(q0 + k, nu);
    }
    // Equalities first (one Zero block), then inequalities (one Nonnegative block).
    let mut eq_rows: Vec<Vec<(usize, f64)>> = vec![Vec::new(); mh];
    for &(r, c, v) in &pt.jh {
        eq_rows[r].push((c, v));
    }
    for (k, mut row) in eq_rows.into_iter().enumerate() {
        row.push((p0 + k, -1.0));
        row.push((q0 + k, 1.0));
        qp.add_eq(row, -h0[k]);
    }
    let mut in_rows: Vec<Vec<(usize, f64)>> = vec![Vec::new(); mg];
    for &(r, c, v) in &pt.jg {
        in_rows[r].push((c, v));
    }
    for (k, mut row) in in_rows.into_iter().enumerate() {
        row.push((t0 + k, -1.0));
        qp.add_le(row, -g0[k]);
    }
    for k in 0..mg {
        qp.add_le(vec![(t0 + k, -1.0)], 0.0);
    }
    for k in 0..mh {
        qp.add_le(vec![(p0 + k, -1.0)], 0.0);
        qp.add_le(vec![(q0 + k, -1.0)], 0.0);
    }
    for i in 0..n {
        let l = (lo[i] - pt.z[i]).max(-radius);
        let u = (hi[i] - pt.z[i]).min(radius);
        qp.add_bounds(i, l.min(0.0), u.max(0.0));
    }
    let sol = qp.solve(settings)?;
    let d: Vec<f64> = sol.x[..n].to_vec();
    // Duals: equality rows come first, then the linearized inequality rows.
    let mu: Vec<f64> = sol.z[..mh].to_vec();
    let lambda: Vec<f64> = sol.z[mh..mh + mg].iter().map(|v| v.max(0.0)).collect();
    let model = penalty_model(pt, g0, h0, b, nu, &d);
    let base = nu * l1_violation(g0, h0);
    Ok(QpStep {
        d,
        lambda,
        mu,
        model_change: model - base,
    })
}

/// `‖(g0 + J_g d)⁺‖₁ + ‖h0 + J_h d‖₁`: the ℓ1 violation of the linearized constraints.
fn linearized_violation(pt: &Point, g0: &[f64], h0: &[f64], d: &[f64]) -> f64 {
    let jg = j_times(&pt.jg, d, g0.len());
    let jh = j_times(&pt.jh, d, h0.len());
    let gl: Vec<f64> = g0.iter().zip(&jg).map(|(a, b)| a + b).collect();
    let hl: Vec<f64> = h0.iter().zip(&jh).map(|(a, b)| a + b).collect();
    l1_violation(&gl, &hl)
}

/// `∇fᵀd + ½dᵀBd + ν(‖(g0 + J_g d)⁺‖₁ + ‖h0 + J_h d‖₁)`.
fn penalty_model(pt: &Point, g0: &[f64], h0: &[f64], b: &Curvature, nu: f64, d: &[f64]) -> f64 {
    let lin: f64 = pt.grad.iter().zip(d).map(|(g, x)| g * x).sum();
    let quad = 0.5 * b.quadratic_form(d);
    lin + quad + nu * linearized_violation(pt, g0, h0, d)
}

/// Solves the problem from `z0`.
pub fn solve(
    problem: &dyn NlpProblem,
    z0: &[f64],
    settings: &NlpSettings,
) -> Result<NlpSolution, NlpError> {
    solve_monitored(problem, z0, settings, &mut crate::monitor::Unmonitored)
}

/// [`solve`], reporting every iteration to `monitor` at its start (the step's index is the
/// iteration, its total the iteration limit, its value the merit); a
/// [`crate::monitor::Flow::Stop`] ends the solve with [`NlpError::Interrupted`] (cancellation,
/// progress reports).
pub fn solve_monitored(
    problem: &dyn NlpProblem,
    z0: &[f64],
    settings: &NlpSettings,
    monitor: &mut dyn crate::monitor::Monitor,
) -> Result<NlpSolution, NlpError> {
    let n = problem.num_vars();
    let (lo, hi) = problem.bounds();
    if z0.len() != n || lo.len() != n || hi.len() != n {
        return Err(NlpError::InvalidProblem(format!(
            "{n} variables but start {} and bounds {}/{}",
            z0.len(),
            lo.len(),
            hi.len()
        )));
    }
    if (0..n).any(|i| lo[i].is_nan() || hi[i].is_nan() || lo[i] > hi[i]) {
        return Err(NlpError::InvalidProblem(
            "bounds are NaN or lower > upper".into(),
        ));
    }
    if z0.iter().any(|v| !v.is_finite()) {
        return Err(NlpError::InvalidProblem("non-finite start".into()));
    }
    let mut ev = Evaluator {
        p: problem,
        iteration: 0,
    };
    let z: Vec<f64> = (0..n).map(|i| z0[i].clamp(lo[i], hi[i])).collect();
    let mut pt = ev.point(z)?;
    let (mg, mh) = (problem.num_ineq(), problem.num_eq());
    let mut lambda = vec![0.0; mg];
    let mut mu = vec![0.0; mh];
    let use_bfgs = settings.force_bfgs || problem.hessian(&pt.z, 1.0, &lambda, &mu).is_none();
    // The dense BFGS matrix only when it is used (an n × n identity for a problem with exact
    // Hessians and 10⁵ variables would be 80 GB); its size is bounded.
    let mut bfgs = if use_bfgs {
        if n > MAX_BFGS_VARS {
            return Err(NlpError::InvalidProblem(format!(
                "{n} variables: dense BFGS is limited to {MAX_BFGS_VARS}"
            )));
        }
        match problem.bfgs_start(&pt.z) {
            Some(t) => {
                let b0 = dense_symmetric(n, &t).map_err(|e| ev.err(e))?;
                if b0.clone().cholesky().is_none() {
                    return Err(NlpError::InvalidProblem(
                        "bfgs_start is not positive definite".into(),
                    ));
                }
                b0
            }
            None => DMatrix::<f64>::identity(n, n),
        }
    } else {
        DMatrix::zeros(0, 0)
    };
    let mut radius = settings.initial_radius;
    let mut nu = settings.initial_penalty;
    let mut qp_failures = 0usize;
    let mut last_kkt = kkt(&pt, &lambda, &mu, &lo, &hi);
    let mut best_at_point: Option<(KktResiduals, Vec<f64>, Vec<f64>)> = None;
    let mut merits: Vec<f64> = Vec::new();
    for iteration in 0..settings.max_iterations {
        ev.iteration = iteration;
        let b = if use_bfgs {
            Curvature::dense(&bfgs)
        } else {
            let t = problem
                .hessian(&pt.z, 1.0, &lambda, &mu)
                .expect("hessian availability does not change")
                .map_err(|e| ev.err(e))?;
            convexify(n, &t, settings.min_curvature).map_err(|e| ev.err(e))?
        };
        // QP with penalty update: raise ν while a multiplier sits at it (elastic constraint
        // active although the linearization may be satisfiable).
        // The penalty is not raised when the trust region, not the penalty, keeps the
        // linearized constraints violated (both steps at the radius and < 10 % less
        // linearized violation at 10ν): raising it then only worsens the QP's scaling (the
        // space-rendezvous model NLP went from ν = 10⁴ to 10⁹ in one iteration at radius
        // 3·10⁻⁵ and Clarabel reported the bounded QP unbounded).
        let at_radius = |d: &[f64]| d.iter().fold(0.0f64, |m, v| m.max(v.abs())) >= 0.99 * radius;
        let qp = match solve_qp(&pt, &pt.g, &pt.h, &b, nu, radius, &lo, &hi, &settings.qp) {
            Err(e) => Err(e),
            Ok(mut s) => loop {
                let mult = s
                    .lambda
                    .iter()
                    .chain(s.mu.iter())
                    .fold(0.0f64, |m, v| m.max(v.abs()));
                if mult < 0.99 * nu || nu >= settings.max_penalty {
                    break Ok(s);
                }
                let nu_up = (nu * 10.0).min(settings.max_penalty);
                let Ok(s_up) =
                    solve_qp(&pt, &pt.g, &pt.h, &b, nu_up, radius, &lo, &hi, &settings.qp)
                else {
                    break Ok(s);
                };
                if at_radius(&s.d)
                    && at_radius(&s_up.d)
                    && linearized_violation(&pt, &pt.g, &pt.h, &s_up.d)
                        > 0.9 * linearized_violation(&pt, &pt.g, &pt.h, &s.d)
                {
                    break Ok(s);
                }
                nu = nu_up;
                s = s_up;
            },
        };
        // A failed QP is a rejected step: the iterate stays and the radius shrinks (a smaller
        // box is better conditioned).
        let step = match qp {
            Ok(s) => {
                qp_failures = 0;
                s
            }
            Err(error) => {
                qp_failures += 1;
                if qp_failures >= MAX_QP_FAILURES {
                    return Err(NlpError::Qp {
                        iterations: iteration,
                        z: pt.z,
                        error,
                    });
                }
                radius *= 0.25;
                continue;
            }
        };
        // Convergence check at the current point with the new multiplier estimates.
        // Multiplier estimates from a QP whose trust region binds are poor; keep the best
        // estimate seen at this point.
        let k_new = kkt(&pt, &step.lambda, &step.mu, &lo, &hi);
        let merit_kkt = |k: &KktResiduals| k.stationarity.max(k.complementarity);
        let better =
            best_at_point
                .as_ref()
                .is_none_or(|(k, _, _): &(KktResiduals, Vec<f64>, Vec<f64>)| {
                    merit_kkt(&k_new) < merit_kkt(k)
                });
        if better {
            best_at_point = Some((k_new, step.lambda.clone(), step.mu.clone()));
        }
        let (k_now, best_lambda, best_mu) = best_at_point.clone().expect("set above");
        last_kkt = k_now;
        let dnorm = step.d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let viol = l1_violation(&pt.g, &pt.h);
        let pred = -step.model_change;
        let phi_scale = 1.0 + pt.f.abs() + nu * viol;
        let feasible = k_now.feasibility <= settings.tolerance;
        let converged = feasible
            && k_now.stationarity <= settings.tolerance
            && k_now.complementarity <= settings.tolerance;
        let null_step =
            feasible && dnorm <= 1e-15 * (1.0 + pt.z.iter().fold(0.0f64, |m, v| m.max(v.abs())));
        // The QP predicts no decrease above rounding: the point is as stationary as the
        // arithmetic allows (residuals reported as measured).
        let stalled = feasible
            && pred <= 100.0 * f64::EPSILON * phi_scale
            && k_now.stationarity <= 1e3 * settings.tolerance
            && k_now.complementarity <= 1e3 * settings.tolerance;
        if converged || null_step || stalled {
            return Ok(NlpSolution {
                objective: pt.f,
                z: pt.z,
                lambda: best_lambda,
                mu: best_mu,
                iterations: iteration,
                kkt: k_now,
                used_bfgs: use_bfgs,
                settings: settings.clone(),
            });
        }
        if nu >= settings.max_penalty && viol > settings.tolerance {
            // Linearized constraints cannot be satisfied even at the largest penalty.
            if linearized_violation(&pt, &pt.g, &pt.h, &step.d) >= 0.999 * viol {
                return Err(NlpError::LocallyInfeasible {
                    violation: violation(&pt.g, &pt.h),
                    z: pt.z,
                });
            }
        }
        let phi = pt.f + nu * viol;
        let report = crate::monitor::Step {
            index: iteration,
            total: Some(settings.max_iterations),
            value: Some(phi),
        };
        if monitor.step(report) == crate::monitor::Flow::Stop {
            return Err(NlpError::Interrupted {
                iterations: iteration,
                z: pt.z,
            });
        }
        merits.push(phi);
        let w = settings.progress_window;
        if w > 0
            && merits.len() > w
            && merits[merits.len() - 1 - w] - phi <= settings.progress_tolerance * (1.0 + phi.abs())
        {
            return Err(NlpError::Stalled {
                iterations: iteration,
                z: pt.z,
                kkt: k_now,
            });
        }
        let trial_z: Vec<f64> = (0..n)
            .map(|i| (pt.z[i] + step.d[i]).clamp(lo[i], hi[i]))
            .collect();
        // A trial point where the problem cannot be evaluated (e.g. outside the domain of a
        // square root) is a rejected step: the radius shrinks, the iterate stays.
        let trial = ev.values(&trial_z).ok();
        let mut rho = match &trial {
            Some((ft, gt, ht)) if pred > 0.0 => (phi - (ft + nu * l1_violation(gt, ht))) / pred,
            _ => -1.0,
        };
        let mut accepted_z = trial_z;
        let mut accepted_d = step.d.clone();
        if let Some((_, gt, ht)) = trial.as_ref().filter(|_| rho < 0.1 && pred > 0.0) {
            // Second-order correction: constants g(z+d) − J d, same model.
            let jg = j_times(&pt.jg, &step.d, mg);
            let jh = j_times(&pt.jh, &step.d, mh);
            let g_soc: Vec<f64> = gt.iter().zip(&jg).map(|(a, b)| a - b).collect();
            let h_soc: Vec<f64> = ht.iter().zip(&jh).map(|(a, b)| a - b).collect();
            if let Ok(soc) = solve_qp(&pt, &g_soc, &h_soc, &b, nu, radius, &lo, &hi, &settings.qp) {
                let z2: Vec<f64> = (0..n)
                    .map(|i| (pt.z[i] + soc.d[i]).clamp(lo[i], hi[i]))
                    .collect();
                let rho2 = ev.values(&z2).map_or(f64::NEG_INFINITY, |(f2, g2, h2)| {
                    (phi - (f2 + nu * l1_violation(&g2, &h2))) / pred
                });
                if rho2 > rho {
                    rho = rho2;
                    accepted_z = z2;
                    accepted_d = soc.d;
                }
            }
        }
        let dnorm_acc = accepted_d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if rho >= 1e-4 {
            let old_grad_l = lagrangian_gradient(&pt, &step.lambda, &step.mu);
            let new_pt = ev.point(accepted_z)?;
            if use_bfgs {
                let new_grad_l = lagrangian_gradient(&new_pt, &step.lambda, &step.mu);
                let s = DVector::from_iterator(n, (0..n).map(|i| new_pt.z[i] - pt.z[i]));
                let y = DVector::from_iterator(n, (0..n).map(|i| new_grad_l[i] - old_grad_l[i]));
                damped_bfgs_update(&mut bfgs, &s, &y);
            }
            pt = new_pt;
            best_at_point = None;
            lambda = step.lambda;
            mu = step.mu;
            if rho > 0.75 && dnorm_acc >= 0.9 * radius {
                radius = (2.0 * radius).min(settings.max_radius);
            } else if rho < 0.25 {
                radius = 0.5 * dnorm_acc.max(1e-3 * radius);
            }
        } else {
            radius = 0.25 * dnorm.min(radius);
            lambda = step.lambda;
            mu = step.mu;
        }
        let zscale = 1.0 + pt.z.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if radius < 1e-14 * zscale {
            let k = best_at_point
                .as_ref()
                .map_or_else(|| kkt(&pt, &lambda, &mu, &lo, &hi), |b| b.0);
            return Err(NlpError::NoProgress {
                radius,
                z: pt.z,
                kkt: k,
            });
        }
    }
    Err(NlpError::IterationLimit {
        iterations: settings.max_iterations,
        z: pt.z,
        kkt: last_kkt,
    })
}

/// Powell-damped BFGS update keeping `B` positive definite.
fn damped_bfgs_update(b: &mut DMatrix<f64>, s: &DVector<f64>, y: &DVector<f64>) {
    let bs = &*b * s;
    let sbs = s.dot(&bs);
    if sbs <= 1e-300 {
        return;
    }
    let sy = s.dot(y);
    let theta = if sy >= 0.2 * sbs {
        1.0
    } else {
        0.8 * sbs / (sbs - sy)
    };
    let r = y * theta + &bs * (1.0 - theta);
    let sr = s.dot(&r);
    if sr <= 1e-300 {
        return;
    }
    *b -= &bs * bs.transpose() / sbs;
    *b += &r * r.transpose() / sr;
}

#[cfg(test)]
mod tests;
