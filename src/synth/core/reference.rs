//! Reference trajectory (thesis (5.2), sec. 5.2.1 and 5.3.1; spec §4.2): piecewise-constant
//! inputs on `N = ms·mc` intervals steering the centre of `X0` towards `xf`,
//!
//! ```text
//! min (x(tf) − xf)ᵀ Q (x(tf) − xf) + Σ_k u_kᵀ R u_k
//! s.t. ẋ = f(x, u_k, 0) on [k, k+1]·t_c,  x(0) = x0,  u_k ∈ U,  x(t) ∈ X,
//! ```
//!
//! by direct multiple shooting: variables `u_0 … u_{N−1}, x_1 … x_N`, defects
//! `x_{k+1} − φ(t_c; x_k, u_k) = 0`, `U` as variable bounds (a box) and/or linear inequalities
//! (an H-polytope), `X` at every node and at `checkpoints` interior points of every interval.
//! The flow and its sensitivities `∂φ/∂(x, u)` come from RK4 on the variational equations
//! with the substep count doubled until two successive results agree to `1e-10` relative
//! (step-doubling error control). The NLP is solved by [`crate::optim::nlp`] with BFGS (the
//! defects' second derivatives are not formed). The returned states are re-simulated from
//! `x0` with the accurate DOPRI5 integrator under the optimal inputs.

use crate::dynamics::{IntegratorSettings, Model, PiecewiseConstant, simulate};
use crate::optim::nlp::{self, NlpError, NlpProblem, NlpSettings, Triplets};
use crate::sets::HPolytope;
use nalgebra::{DMatrix, DVector};
use std::cell::RefCell;

/// The optimal-control problem.
#[derive(Debug, Clone)]
pub struct ReferenceProblem {
    pub x0: DVector<f64>,
    pub target: DVector<f64>,
    pub horizon: f64,
    /// Number of piecewise-constant input intervals (`ms·mc`).
    pub intervals: usize,
    /// Box bounds of `u` (lower, upper), if any.
    pub input_box: Option<(DVector<f64>, DVector<f64>)>,
    /// `C u ≤ d`, if any.
    pub input_polytope: Option<HPolytope>,
    /// `X` as `A x ≤ b`, if any.
    pub state_constraints: Option<HPolytope>,
    /// Interior check points of `X` per interval (besides the nodes).
    pub checkpoints: usize,
    pub q: DMatrix<f64>,
    pub r: DMatrix<f64>,
    /// Initial inputs (one per interval); default: the centre of the input box, else zero.
    pub initial_inputs: Option<Vec<DVector<f64>>>,
}

/// The solution: states at every switching time and the inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceTrajectory {
    /// `k·t_c`, k = 0 … N.
    pub times: Vec<f64>,
    /// States at `times` (re-simulated with DOPRI5).
    pub states: Vec<DVector<f64>>,
    pub inputs: Vec<DVector<f64>>,
    pub cost: f64,
    /// `‖x(tf) − xf‖₂`.
    pub final_error: f64,
    pub nlp_iterations: usize,
    /// Largest shooting defect at the NLP solution.
    pub max_defect: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    #[error("invalid reference problem: {0}")]
    Invalid(String),
    #[error("reference trajectory NLP: {0}")]
    Nlp(#[from] NlpError),
    /// The DOPRI5 simulation of the solution failed.
    #[error("simulation of the reference trajectory failed: {0}")]
    Simulation(#[from] crate::dynamics::SimError),
    /// The sensitivity flow of an interval failed.
    #[error("simulation of the reference trajectory failed: {0}")]
    Flow(#[from] FlowError),
}

/// Why the sensitivity flow of one interval failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlowError {
    /// `f` or its Jacobian could not be evaluated along the flow.
    #[error("{0}")]
    Evaluation(#[from] crate::dynamics::EvalError),
    /// The state became NaN or infinite.
    #[error("the flow left the domain of f (non-finite state)")]
    NonFinite,
    /// Halving the RK4 step did not converge to the tolerance of [`accurate_flow`].
    #[error("RK4 did not reach 1e-10 relative with {substeps} substeps")]
    NotConverged { substeps: usize },
}

/// Flow of one interval: end state, sensitivities, and check-point states with theirs.
struct IntervalFlow {
    x_end: DVector<f64>,
    /// `[∂φ/∂x, ∂φ/∂u]` (n × (n + m)).
    s_end: DMatrix<f64>,
    checks: Vec<(DVector<f64>, DMatrix<f64>)>,
}

/// RK4 on `ẋ = f(x, u)`, `Ṡ = J_x S + [0, J_u]`, `S(0) = [I, 0]`, with `steps` substeps;
/// states and sensitivities are recorded at `record` evenly spaced interior points.
fn rk4_flow(
    model: &dyn Model,
    x0: &DVector<f64>,
    u: &DVector<f64>,
    t: f64,
    steps: usize,
    record: usize,
) -> Result<IntervalFlow, FlowError> {
    let d = model.dims();
    let (n, m) = (d.states, d.inputs);
    let w = vec![0.0; d.disturbances];
    let rhs =
        |x: &DVector<f64>, s: &DMatrix<f64>| -> Result<(DVector<f64>, DMatrix<f64>), FlowError> {
            let mut fx = vec![0.0; n];
            model.f(x.as_slice(), u.as_slice(), &w, &mut fx)?;
            let z: Vec<f64> = x.iter().chain(u.iter()).chain(w.iter()).cloned().collect();
            let j = model.jacobian(&z)?;
            let jx = j.columns(0, n);
            let ju = j.columns(n, m);
            let mut ds = jx * s;
            let mut right = ds.columns_mut(n, m);
            right += ju;
            Ok((DVector::from_vec(fx), ds))
        };
    let h = t / steps as f64;
    let mut x = x0.clone();
    let mut s = DMatrix::zeros(n, n + m);
    s.view_mut((0, 0), (n, n))
        .copy_from(&DMatrix::<f64>::identity(n, n));
    let mut checks = Vec::with_capacity(record);
    let every = steps / (record + 1).max(1);
    for step in 1..=steps {
        let (k1, l1) = rhs(&x, &s)?;
        let (k2, l2) = rhs(&(&x + &k1 * (h / 2.0)), &(&s + &l1 * (h / 2.0)))?;
        let (k3, l3) = rhs(&(&x + &k2 * (h / 2.0)), &(&s + &l2 * (h / 2.0)))?;
        let (k4, l4) = rhs(&(&x + &k3 * h), &(&s + &l3 * h))?;
        x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        s += (l1 + l2 * 2.0 + l3 * 2.0 + l4) * (h / 6.0);
        if x.iter().any(|v| !v.is_finite()) {
            return Err(FlowError::NonFinite);
        }
        if record > 0 && step % every == 0 && checks.len() < record && step < steps {
            checks.push((x.clone(), s.clone()));
        }
    }
    Ok(IntervalFlow {
        x_end: x,
        s_end: s,
        checks,
    })
}

/// RK4 flow with the substep count doubled until the end state and sensitivities agree to
/// `1e-10` relative (at most 2¹⁴ substeps).
fn accurate_flow(
    model: &dyn Model,
    x0: &DVector<f64>,
    u: &DVector<f64>,
    t: f64,
    record: usize,
) -> Result<IntervalFlow, FlowError> {
    let base = 8 * (record + 1);
    let mut steps = base;
    let mut prev = rk4_flow(model, x0, u, t, steps, record)?;
    loop {
        steps *= 2;
        let next = rk4_flow(model, x0, u, t, steps, record)?;
        let dx = (&next.x_end - &prev.x_end).amax() / (1.0 + next.x_end.amax());
        let ds = (&next.s_end - &prev.s_end).amax() / (1.0 + next.s_end.amax());
        if dx.max(ds) <= 1e-10 {
            return Ok(next);
        }
        if steps >= base << 14 {
            return Err(FlowError::NotConverged { substeps: steps });
        }
        prev = next;
    }
}

struct Shooting<'a> {
    model: &'a dyn Model,
    p: &'a ReferenceProblem,
    n: usize,
    m: usize,
    tc: f64,
    /// Cached flows at the last evaluated `z`.
    cache: RefCell<Option<(Vec<f64>, Vec<IntervalFlow>)>>,
}

impl Shooting<'_> {
    fn num_u(&self) -> usize {
        self.p.intervals * self.m
    }
    fn u_at<'z>(&self, z: &'z [f64], k: usize) -> &'z [f64] {
        &z[k * self.m..(k + 1) * self.m]
    }
    fn x_index(&self, k: usize) -> usize {
        // x_k for k ≥ 1.
        self.num_u() + (k - 1) * self.n
    }
    fn x_at(&self, z: &[f64], k: usize) -> DVector<f64> {
        if k == 0 {
            self.p.x0.clone()
        } else {
            let i = self.x_index(k);
            DVector::from_column_slice(&z[i..i + self.n])
        }
    }
    /// The inequality (input set, X at the nodes and check points) and equality (shooting
    /// defects) constraint values at `z`.
    fn constraint_values(&self, z: &[f64]) -> Result<(Vec<f64>, Vec<f64>), FlowError> {
        self.flows(z)?;
        let cache = self.cache.borrow();
        let flows = &cache.as_ref().expect("computed above").1;
        let mut g = Vec::with_capacity(self.num_ineq());
        let mut h = Vec::with_capacity(self.num_eq());
        for (k, fl) in flows.iter().enumerate() {
            let defect = self.x_at(z, k + 1) - &fl.x_end;
            h.extend(defect.iter());
            if let Some(hp) = &self.p.input_polytope {
                let u = DVector::from_column_slice(self.u_at(z, k));
                g.extend((hp.a() * u - hp.b()).iter());
            }
            if let Some(hx) = &self.p.state_constraints {
                g.extend((hx.a() * self.x_at(z, k + 1) - hx.b()).iter());
                for (xc, _) in &fl.checks {
                    g.extend((hx.a() * xc - hx.b()).iter());
                }
            }
        }
        Ok((g, h))
    }
    fn flows(&self, z: &[f64]) -> Result<(), FlowError> {
        if let Some((zc, _)) = &*self.cache.borrow()
            && zc.as_slice() == z
        {
            return Ok(());
        }
        let mut flows = Vec::with_capacity(self.p.intervals);
        for k in 0..self.p.intervals {
            let u = DVector::from_column_slice(self.u_at(z, k));
            flows.push(accurate_flow(
                self.model,
                &self.x_at(z, k),
                &u,
                self.tc,
                if self.p.state_constraints.is_some() {
                    self.p.checkpoints
                } else {
                    0
                },
            )?);
        }
        *self.cache.borrow_mut() = Some((z.to_vec(), flows));
        Ok(())
    }
    fn input_rows(&self) -> usize {
        self.p
            .input_polytope
            .as_ref()
            .map_or(0, |h| h.num_constraints())
    }
    fn state_rows(&self) -> usize {
        self.p
            .state_constraints
            .as_ref()
            .map_or(0, |h| h.num_constraints())
    }
}

impl NlpProblem for Shooting<'_> {
    fn num_vars(&self) -> usize {
        self.num_u() + self.p.intervals * self.n
    }
    fn num_ineq(&self) -> usize {
        let cps = if self.p.state_constraints.is_some() {
            self.p.checkpoints
        } else {
            0
        };
        self.p.intervals * (self.input_rows() + self.state_rows() * (1 + cps))
    }
    fn num_eq(&self) -> usize {
        self.p.intervals * self.n
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let nv = self.num_vars();
        let mut lo = vec![f64::NEG_INFINITY; nv];
        let mut hi = vec![f64::INFINITY; nv];
        if let Some((l, h)) = &self.p.input_box {
            for k in 0..self.p.intervals {
                for j in 0..self.m {
                    lo[k * self.m + j] = l[j];
                    hi[k * self.m + j] = h[j];
                }
            }
        }
        (lo, hi)
    }
    /// The objective's Hessian (2Q on x_N, 2R on every u_k; exact for the cost, and the whole
    /// Lagrangian Hessian for linear dynamics) plus a floor of `1e-6·max(‖Q‖, ‖R‖)` on the
    /// diagonal.
    fn bfgs_start(&self, _z: &[f64]) -> Option<Triplets> {
        let scale = self.p.q.amax().max(self.p.r.amax()).max(1e-12);
        let floor = 1e-6 * scale;
        let mut t = Vec::new();
        for i in 0..self.num_vars() {
            t.push((i, i, floor));
        }
        for k in 0..self.p.intervals {
            for i in 0..self.m {
                for j in i..self.m {
                    let v = self.p.r[(i, j)] + self.p.r[(j, i)];
                    t.push((k * self.m + i, k * self.m + j, v));
                }
            }
        }
        let xi = self.x_index(self.p.intervals);
        for i in 0..self.n {
            for j in i..self.n {
                t.push((xi + i, xi + j, self.p.q[(i, j)] + self.p.q[(j, i)]));
            }
        }
        Some(t)
    }
    fn objective(&self, z: &[f64]) -> Result<f64, String> {
        let e = self.x_at(z, self.p.intervals) - &self.p.target;
        let mut c = (e.transpose() * &self.p.q * &e)[0];
        for k in 0..self.p.intervals {
            let u = DVector::from_column_slice(self.u_at(z, k));
            c += (u.transpose() * &self.p.r * &u)[0];
        }
        Ok(c)
    }
    fn gradient(&self, z: &[f64]) -> Result<Vec<f64>, String> {
        let mut g = vec![0.0; self.num_vars()];
        let qs = &self.p.q + self.p.q.transpose();
        let rs = &self.p.r + self.p.r.transpose();
        for k in 0..self.p.intervals {
            let u = DVector::from_column_slice(self.u_at(z, k));
            let gu = &rs * u;
            g[k * self.m..(k + 1) * self.m].copy_from_slice(gu.as_slice());
        }
        let e = self.x_at(z, self.p.intervals) - &self.p.target;
        let gx = qs * e;
        let i = self.x_index(self.p.intervals);
        g[i..i + self.n].copy_from_slice(gx.as_slice());
        Ok(g)
    }
    fn constraints(&self, z: &[f64]) -> Result<(Vec<f64>, Vec<f64>), String> {
        self.constraint_values(z).map_err(|e| e.to_string())
    }
    fn jacobians(&self, z: &[f64]) -> Result<(Triplets, Triplets), String> {
        self.flows(z).map_err(|e| e.to_string())?;
        let cache = self.cache.borrow();
        let flows = &cache.as_ref().expect("computed above").1;
        let (n, m) = (self.n, self.m);
        let mut jg = Vec::new();
        let mut jh = Vec::new();
        let mut grow = 0;
        for (k, fl) in flows.iter().enumerate() {
            let row0 = k * n;
            // x_{k+1} − φ(x_k, u_k).
            let xi = self.x_index(k + 1);
            for i in 0..n {
                jh.push((row0 + i, xi + i, 1.0));
                for j in 0..m {
                    jh.push((row0 + i, k * m + j, -fl.s_end[(i, n + j)]));
                }
                if k > 0 {
                    let xprev = self.x_index(k);
                    for j in 0..n {
                        jh.push((row0 + i, xprev + j, -fl.s_end[(i, j)]));
                    }
                }
            }
            if let Some(hp) = &self.p.input_polytope {
                for r in 0..hp.num_constraints() {
                    for j in 0..m {
                        jg.push((grow + r, k * m + j, hp.a()[(r, j)]));
                    }
                }
                grow += hp.num_constraints();
            }
            if let Some(hx) = &self.p.state_constraints {
                let rows = hx.num_constraints();
                for r in 0..rows {
                    for j in 0..n {
                        jg.push((grow + r, xi + j, hx.a()[(r, j)]));
                    }
                }
                grow += rows;
                for (_, sc) in &fl.checks {
                    // A φ(τ; x_k, u_k): A [∂φ/∂x, ∂φ/∂u].
                    let asx = hx.a() * sc;
                    for r in 0..rows {
                        for j in 0..m {
                            jg.push((grow + r, k * m + j, asx[(r, n + j)]));
                        }
                        if k > 0 {
                            let xprev = self.x_index(k);
                            for j in 0..n {
                                jg.push((grow + r, xprev + j, asx[(r, j)]));
                            }
                        }
                    }
                    grow += rows;
                }
            }
        }
        jg.retain(|t| t.2 != 0.0);
        jh.retain(|t| t.2 != 0.0);
        Ok((jg, jh))
    }
}

/// Solves the reference-trajectory problem.
pub fn reference_trajectory(
    model: &dyn Model,
    p: &ReferenceProblem,
    settings: &NlpSettings,
) -> Result<ReferenceTrajectory, ReferenceError> {
    let d = model.dims();
    let (n, m) = (d.states, d.inputs);
    let bad = |s: String| Err(ReferenceError::Invalid(s));
    if p.x0.len() != n || p.target.len() != n {
        return bad(format!("x0 and target need {n} entries"));
    }
    if p.q.shape() != (n, n) || p.r.shape() != (m, m) {
        return bad(format!("Q must be {n}×{n} and R {m}×{m}"));
    }
    if p.intervals == 0 || p.intervals > 10_000 {
        return bad("intervals must be in 1..=10000".into());
    }
    if !(p.horizon > 0.0 && p.horizon.is_finite()) {
        return bad("horizon must be positive".into());
    }
    if p.checkpoints > 64 {
        return bad("at most 64 check points per interval".into());
    }
    if let Some((l, h)) = &p.input_box
        && (l.len() != m
            || h.len() != m
            || (0..m).any(|j| l[j].is_nan() || h[j].is_nan() || l[j] > h[j]))
    {
        return bad(format!("input box needs {m} entries with lower ≤ upper"));
    }
    if p.input_polytope.as_ref().is_some_and(|h| h.dim() != m) {
        return bad(format!("input polytope must be {m}-dimensional"));
    }
    if p.state_constraints.as_ref().is_some_and(|h| h.dim() != n) {
        return bad(format!("state constraints must be {n}-dimensional"));
    }
    let tc = p.horizon / p.intervals as f64;
    let shooting = Shooting {
        model,
        p,
        n,
        m,
        tc,
        cache: RefCell::new(None),
    };
    // Initial guess: inputs, then states by forward simulation.
    let u_init: Vec<DVector<f64>> = match &p.initial_inputs {
        Some(us) if us.len() == p.intervals && us.iter().all(|u| u.len() == m) => us.clone(),
        Some(_) => {
            return bad(format!(
                "initial_inputs needs {} vectors of {m}",
                p.intervals
            ));
        }
        None => {
            let c = p
                .input_box
                .as_ref()
                .map_or(DVector::zeros(m), |(l, h)| (l + h) * 0.5);
            vec![c; p.intervals]
        }
    };
    let mut z0: Vec<f64> = u_init.iter().flat_map(|u| u.iter().cloned()).collect();
    let mut x = p.x0.clone();
    for u in &u_init {
        let fl = accurate_flow(model, &x, u, tc, 0)?;
        x = fl.x_end;
        z0.extend(x.iter());
    }
    let nlp_settings = NlpSettings {
        force_bfgs: true,
        ..settings.clone()
    };
    let sol = nlp::solve(&shooting, &z0, &nlp_settings)?;
    let inputs: Vec<DVector<f64>> = (0..p.intervals)
        .map(|k| DVector::from_column_slice(shooting.u_at(&sol.z, k)))
        .collect();
    let (_, h) = shooting.constraint_values(&sol.z)?;
    let max_defect = h.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    // Re-simulate with DOPRI5.
    let times: Vec<f64> = (0..=p.intervals).map(|k| k as f64 * tc).collect();
    let signal = PiecewiseConstant {
        times: times[..p.intervals].to_vec(),
        values: inputs.iter().map(|u| u.iter().cloned().collect()).collect(),
    };
    let w = PiecewiseConstant::constant(0.0, vec![0.0; d.disturbances]);
    let tr = simulate(
        model,
        p.x0.as_slice(),
        &signal,
        &w,
        0.0,
        p.horizon,
        &IntegratorSettings::default(),
    )
    .map_err(ReferenceError::Simulation)?;
    let states: Vec<DVector<f64>> = times.iter().map(|&t| DVector::from_vec(tr.at(t))).collect();
    let final_error = (states[p.intervals].clone() - &p.target).norm();
    Ok(ReferenceTrajectory {
        times,
        states,
        inputs,
        cost: sol.objective,
        final_error,
        nlp_iterations: sol.iterations,
        max_defect,
    })
}
