//! The controller NLP (thesis (5.30)–(5.32), in the reformulation (3.5)) built from
//! parameterized sets, its solution from an initial guess, the GSC initial guess mapped onto a
//! polynomial template (spec §5.6), and one PGSC step (Alg. 2, l. 10–11), which iPGSC also
//! runs. The max over substeps / time intervals in (5.31) shares one slack per constraint row.

use crate::optim::nlp::{self, NlpError, NlpProblem, NlpSettings, Triplets};
use crate::sets::{HPolytope, PolyZonotope, Zonotope};
use nalgebra::{DMatrix, DVector};

use crate::synth::core::generator_lp::{GscLp, solve_gsc_lp};
use crate::synth::core::param_reach::{ParamReachSetup, ParamSets, parameterized_reach};
use crate::synth::core::polynomial::{
    ParamZonotope, SparsePolys, Template, enclose_over_factors, template_exponents,
};
use crate::synth::core::problem::{AlgorithmError, CommonOptions, ControlProblem, Setup};
use crate::synth::core::result::GeneratorSpaceResult;
use crate::synth::hooks::{Hooks, ProgressReport};
use crate::synth::records::{NlpReport, NlpStatus};

/// Options of PGSC beyond those it shares with GSC.
#[derive(Debug, Clone, PartialEq)]
pub struct PgscOptions {
    /// Horizon, weights, ζ, σ, adapted sets, reference weights, closed-loop settings.
    pub gsc: CommonOptions,
    /// κ, degree of the template.
    pub controller_order: usize,
    /// π of the parameterized set: 1 (linearization, Prop. 5.1) or 2 (polynomialization).
    pub abstraction_order: usize,
    /// Reachability steps per substep of the parameterized set (m_r of (5.24)).
    pub param_reach_steps: usize,
    /// Highest total degree kept in `D`; `None`: `2(κ + 1)`.
    pub param_degree: Option<u32>,
    /// Reduction order of the set entering the quadratic term.
    pub param_error_order: usize,
    /// Settings of the controller NLP.
    pub nlp: NlpSettings,
}

impl Default for PgscOptions {
    fn default() -> Self {
        PgscOptions {
            gsc: CommonOptions::default(),
            controller_order: 1,
            abstraction_order: 2,
            param_reach_steps: 4,
            param_degree: None,
            param_error_order: 10,
            nlp: NlpSettings {
                tolerance: 1e-7,
                max_iterations: 200,
                progress_window: 5,
                progress_tolerance: 1e-2,
                qp: crate::optim::conic::ConicSettings {
                    tolerance: 1e-9,
                    ..crate::optim::conic::ConicSettings::default()
                },
                ..NlpSettings::default()
            },
        }
    }
}

/// The NLP (5.32) in the smooth form (3.5): variables `[P; t; s]` with `t_m ≥ |e_m(P)|`,
/// objective `Σ w_m t_m + σ Σ s + const`, constraint rows `q_c(P) + Σ_{m∈S_c} t_m ≤ s_c`.
pub struct ControllerNlp {
    np: usize,
    /// Bounds of the parameters (default `[−1, 1]`; iPGSC: the trust region).
    param_bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// Rows `0..nt`: the `e_m`; rows `nt..`: the `q_c`.
    polys: SparsePolys,
    abs_weights: Vec<f64>,
    constraints: Vec<(Vec<usize>, usize)>,
    n_slacks: usize,
    sigma: f64,
    offset: f64,
}

/// Builds [`ControllerNlp`] from parameterized zonotopes.
pub(crate) struct NlpBuilder {
    np: usize,
    abs_rows: Vec<Vec<(Vec<u32>, f64)>>,
    abs_weights: Vec<f64>,
    constraint_rows: Vec<Vec<(Vec<u32>, f64)>>,
    constraints: Vec<(Vec<usize>, usize)>,
    n_slacks: usize,
    offset: f64,
    /// Epigraph variables by their polynomial up to sign (bit patterns): `|e|` and `|−e|` share
    /// one, e.g. the rows `±e_i` of a box and the objective's `|G_ij|`.
    abs_index: std::collections::HashMap<Vec<(Vec<u32>, u64)>, usize>,
    /// See [`NlpBuilder::with_drop_tolerance`].
    drop_tolerance: f64,
}

impl NlpBuilder {
    pub(crate) fn new(np: usize) -> Self {
        NlpBuilder {
            np,
            abs_rows: Vec::new(),
            abs_weights: Vec::new(),
            constraint_rows: Vec::new(),
            constraints: Vec::new(),
            n_slacks: 0,
            offset: 0.0,
            abs_index: Default::default(),
            drop_tolerance: 0.0,
        }
    }
    /// Within each objective set and each constraint row, the `|e(P)|` of smallest
    /// `P`-dependence are frozen at `P = 0` as long as their dependences sum to at most
    /// `tolerance` times the total ([`freeze_smallest`]). 0 (the default) keeps the model exact.
    pub(crate) fn with_drop_tolerance(mut self, tolerance: f64) -> Self {
        self.drop_tolerance = tolerance;
        self
    }
    fn abs(&mut self, terms: Vec<(Vec<u32>, f64)>, weight: f64) -> AbsTerm {
        if terms.iter().all(|(e, _)| is_constant_monomial(e)) {
            let v = terms.iter().map(|(_, c)| c).sum::<f64>().abs();
            self.offset += weight * v;
            return AbsTerm::Const(v);
        }
        let sign = terms
            .iter()
            .map(|(_, c)| *c)
            .find(|c| *c != 0.0)
            .map_or(1.0, f64::signum);
        let key: Vec<(Vec<u32>, u64)> = terms
            .iter()
            .map(|(e, c)| (e.clone(), (sign * c + 0.0).to_bits()))
            .collect();
        if let Some(&m) = self.abs_index.get(&key) {
            self.abs_weights[m] += weight;
            return AbsTerm::Var(m);
        }
        self.abs_rows.push(terms);
        self.abs_weights.push(weight);
        self.abs_index.insert(key, self.abs_rows.len() - 1);
        AbsTerm::Var(self.abs_rows.len() - 1)
    }
    /// `weight · ‖[c(P) − target; G(P)(:)]‖₁`.
    pub(crate) fn objective_set(&mut self, z: &ParamZonotope, target: &DVector<f64>, weight: f64) {
        if weight == 0.0 {
            return;
        }
        let n = target.len();
        let mut polys = Vec::with_capacity(n * (1 + z.generators.len()));
        for i in 0..n {
            let mut w = vec![0.0; n];
            w[i] = 1.0;
            let mut t = z.center.combined_terms(&w);
            t.push((vec![0; self.np], -target[i]));
            polys.push(t);
            polys.extend(z.generators.iter().map(|g| g.combined_terms(&w)));
        }
        freeze_smallest(&mut polys, self.drop_tolerance);
        for t in polys {
            self.abs(t, weight);
        }
    }
    /// A new group of slacks, one per row of `hp`.
    /// Constraint rows so far (the next row's index).
    pub(crate) fn num_constraint_rows(&self) -> usize {
        self.constraints.len()
    }
    pub(crate) fn slacks(&mut self, hp: &HPolytope) -> usize {
        self.n_slacks += hp.num_constraints();
        self.n_slacks - hp.num_constraints()
    }
    /// `ρ(C_r, Z(P)) − d_r ≤ s_{first + r}` for every row (5.31).
    pub(crate) fn constraint_set(
        &mut self,
        z: &ParamZonotope,
        hp: &HPolytope,
        first_slack: usize,
        rows: Option<&[usize]>,
    ) {
        let all: Vec<usize> = (0..hp.num_constraints()).collect();
        for &r in rows.unwrap_or(&all) {
            let cr: Vec<f64> = hp.a().row(r).iter().cloned().collect();
            let mut base = z.center.combined_terms(&cr);
            base.push((vec![0; self.np], -hp.b()[r]));
            let mut polys: Vec<_> = z.generators.iter().map(|g| g.combined_terms(&cr)).collect();
            freeze_smallest(&mut polys, self.drop_tolerance);
            let mut sum = Vec::new();
            for g in polys {
                match self.abs(g, 0.0) {
                    AbsTerm::Var(m) => sum.push(m),
                    AbsTerm::Const(v) => base.push((vec![0; self.np], v)),
                }
            }
            self.constraint_rows.push(base);
            self.constraints.push((sum, first_slack + r));
        }
    }
    pub(crate) fn finish(
        self,
        sigma: f64,
        param_bounds: Option<(Vec<f64>, Vec<f64>)>,
    ) -> ControllerNlp {
        let mut polys = SparsePolys::new(self.np);
        for r in self.abs_rows.iter().chain(&self.constraint_rows) {
            polys.push_row(r);
        }
        ControllerNlp {
            np: self.np,
            param_bounds,
            polys,
            abs_weights: self.abs_weights,
            constraints: self.constraints,
            n_slacks: self.n_slacks,
            sigma,
            offset: self.offset,
        }
    }
}

impl ControllerNlp {
    fn nt(&self) -> usize {
        self.abs_weights.len()
    }
    /// Number of parameters `M` (the first variables).
    pub(crate) fn num_params(&self) -> usize {
        self.np
    }
    /// Number of epigraph variables `t` (the inequality rows `2m, 2m + 1` bound `|e_m|`).
    pub(crate) fn num_abs_terms(&self) -> usize {
        self.nt()
    }
    /// The slack (index within `s`) of constraint row `c` (inequality row `2·nt + c`).
    pub(crate) fn constraint_slack(&self, c: usize) -> usize {
        self.constraints[c].1
    }
    /// The full variable vector at `p` with the smallest feasible `t` and `s`.
    pub fn lift(&self, p: &[f64]) -> Vec<f64> {
        let nt = self.nt();
        let v = self.polys.eval(p);
        let mut z: Vec<f64> = p.to_vec();
        z.extend(v[..nt].iter().map(|x| x.abs()));
        let mut s = vec![0.0f64; self.n_slacks];
        for (c, (sum, slack)) in self.constraints.iter().enumerate() {
            let g = v[nt + c] + sum.iter().map(|&m| v[m].abs()).sum::<f64>();
            s[*slack] = s[*slack].max(g);
        }
        z.extend(s);
        z
    }
    /// (5.32) at `p` with the smallest feasible `t`, `s`: `(J̃(P) + σ‖s‖₁, ‖s‖∞)`.
    pub fn penalized_objective(&self, p: &[f64]) -> (f64, f64) {
        let z = self.lift(p);
        let s = &z[self.np + self.nt()..];
        (
            self.objective(&z).unwrap_or(f64::INFINITY),
            s.iter().fold(0.0f64, |m, v| m.max(*v)),
        )
    }
}

impl NlpProblem for ControllerNlp {
    fn num_vars(&self) -> usize {
        self.np + self.nt() + self.n_slacks
    }
    fn num_ineq(&self) -> usize {
        2 * self.nt() + self.constraints.len()
    }
    fn num_eq(&self) -> usize {
        0
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.num_vars();
        let mut lo = vec![0.0; n];
        let mut hi = vec![f64::INFINITY; n];
        match &self.param_bounds {
            Some((l, h)) => {
                lo[..self.np].copy_from_slice(l);
                hi[..self.np].copy_from_slice(h);
            }
            None => {
                lo[..self.np].fill(-1.0);
                hi[..self.np].fill(1.0);
            }
        }
        (lo, hi)
    }
    fn objective(&self, z: &[f64]) -> Result<f64, String> {
        let nt = self.nt();
        let t: f64 = self
            .abs_weights
            .iter()
            .zip(&z[self.np..self.np + nt])
            .map(|(w, t)| w * t)
            .sum();
        let s: f64 = z[self.np + nt..].iter().sum();
        Ok(self.offset + t + self.sigma * s)
    }
    fn gradient(&self, _z: &[f64]) -> Result<Vec<f64>, String> {
        let mut g = vec![0.0; self.num_vars()];
        let nt = self.nt();
        g[self.np..self.np + nt].copy_from_slice(&self.abs_weights);
        for v in &mut g[self.np + nt..] {
            *v = self.sigma;
        }
        Ok(g)
    }
    fn constraints(&self, z: &[f64]) -> Result<(Vec<f64>, Vec<f64>), String> {
        let (np, nt) = (self.np, self.nt());
        let v = self.polys.eval(&z[..np]);
        let mut g = Vec::with_capacity(self.num_ineq());
        for m in 0..nt {
            g.push(v[m] - z[np + m]);
            g.push(-v[m] - z[np + m]);
        }
        for (c, (sum, slack)) in self.constraints.iter().enumerate() {
            g.push(v[nt + c] + sum.iter().map(|&m| z[np + m]).sum::<f64>() - z[np + nt + slack]);
        }
        Ok((g, Vec::new()))
    }
    fn jacobians(&self, z: &[f64]) -> Result<(Triplets, Triplets), String> {
        let (np, nt) = (self.np, self.nt());
        let mut j = Vec::new();
        for (row, var, d) in self.polys.jacobian(&z[..np]) {
            if row < nt {
                j.push((2 * row, var, d));
                j.push((2 * row + 1, var, -d));
            } else {
                j.push((2 * nt + row - nt, var, d));
            }
        }
        for m in 0..nt {
            j.push((2 * m, np + m, -1.0));
            j.push((2 * m + 1, np + m, -1.0));
        }
        for (c, (sum, slack)) in self.constraints.iter().enumerate() {
            for &m in sum {
                j.push((2 * nt + c, np + m, 1.0));
            }
            j.push((2 * nt + c, np + nt + slack, -1.0));
        }
        Ok((j, Vec::new()))
    }
    fn hessian(
        &self,
        z: &[f64],
        _sigma: f64,
        lambda: &[f64],
        _mu: &[f64],
    ) -> Option<Result<Triplets, String>> {
        let nt = self.nt();
        let mut w: Vec<f64> = (0..nt).map(|m| lambda[2 * m] - lambda[2 * m + 1]).collect();
        w.extend_from_slice(&lambda[2 * nt..]);
        Some(Ok(self.polys.weighted_hessian(&z[..self.np], &w)))
    }
}

/// Why a control template cannot be built from the input set.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TemplateError {
    /// The interval hull of U could not be computed (unbounded or empty U).
    #[error("input_set: {0}")]
    InputHull(crate::sets::SetError),
    /// U is flat in some input: the scaling `G_Ū` would be singular.
    #[error("input_set must have a non-empty interior in every input")]
    FlatInput,
    /// `G_Ū` is not invertible.
    #[error("the input scaling Ū is degenerate")]
    DegenerateScaling,
}

/// GSC's affine law `[c_u, G_u]` as template parameters (spec §5.6): constant and linear
/// columns scaled by `G_Ū⁻¹`, higher monomials 0, clipped to `[−1, 1]`.
pub fn parameters_from_gsc(
    template: &Template,
    gsc: &DMatrix<f64>,
) -> Result<DMatrix<f64>, TemplateError> {
    let nu = gsc.nrows();
    let nx = gsc.ncols() - 1;
    let inv = template
        .input_generators
        .clone()
        .try_inverse()
        .ok_or(TemplateError::DegenerateScaling)?;
    let mut p = DMatrix::zeros(nu, template.len());
    for (k, e) in template.exponents.iter().enumerate() {
        let col = if e.iter().all(|&v| v == 0) {
            &inv * (gsc.column(0) - &template.input_center)
        } else if let Some(q) = (0..nx).find(|&q| (0..nx).all(|r| e[r] == u32::from(r == q))) {
            &inv * gsc.column(1 + q)
        } else {
            continue;
        };
        p.column_mut(k).copy_from(&col);
    }
    Ok(p.map(|v| v.clamp(-1.0, 1.0)))
}

/// The template of order κ with `Ū` = the interval hull of `U` (spec §5.3).
pub fn template_for(
    nx: usize,
    kappa: usize,
    input_set: &HPolytope,
) -> Result<Template, TemplateError> {
    let hull = input_set
        .interval_hull()
        .map_err(TemplateError::InputHull)?;
    let c = (hull.lower() + hull.upper()) * 0.5;
    let r = (hull.upper() - hull.lower()) * 0.5;
    if r.iter().any(|v| v.is_nan() || *v <= 0.0) {
        return Err(TemplateError::FlatInput);
    }
    Ok(Template {
        exponents: template_exponents(nx, kappa),
        input_center: c,
        input_generators: DMatrix::from_diagonal(&r),
    })
}

/// Solves the controller NLP from `p0`; never worse in (5.32) than `p0`. `None` when
/// cancelled.
pub(crate) fn optimize(
    nlp_problem: &ControllerNlp,
    p0: &[f64],
    settings: &NlpSettings,
    hooks: Hooks,
    step: usize,
    steps: usize,
) -> Option<(Vec<f64>, NlpReport)> {
    let (j0, _) = nlp_problem.penalized_objective(p0);
    let z0 = nlp_problem.lift(p0);
    let np = nlp_problem.np;
    let mut monitor = |at: crate::monitor::Step| {
        hooks.progress.report(&ProgressReport {
            phase: "optimization".into(),
            step,
            steps,
            iteration: Some(at.index),
            cost: at.value,
            trust_region: None,
            feedback_trust_region: None,
        });
        hooks.cancel.flow()
    };
    let (candidate, iterations, status) =
        match nlp::solve_monitored(nlp_problem, &z0, settings, &mut monitor) {
            Err(NlpError::Interrupted { .. }) => return None,
            Ok(sol) => (sol.z[..np].to_vec(), sol.iterations, NlpStatus::Converged),
            Err(NlpError::IterationLimit { iterations, z, .. }) => {
                (z[..np].to_vec(), iterations, NlpStatus::IterationLimit)
            }
            Err(NlpError::NoProgress { z, .. }) => (z[..np].to_vec(), 0, NlpStatus::NoProgress),
            Err(NlpError::Stalled { iterations, z, .. }) => {
                (z[..np].to_vec(), iterations, NlpStatus::Stalled)
            }
            Err(NlpError::Qp {
                iterations,
                z,
                error,
            }) => (
                z[..np].to_vec(),
                iterations,
                NlpStatus::QpFailed(error.to_string()),
            ),
            Err(e) => (p0.to_vec(), 0, NlpStatus::Failed(e.to_string())),
        };
    let (lo, hi) = nlp_problem.bounds();
    let candidate: Vec<f64> = candidate
        .iter()
        .enumerate()
        .map(|(k, v)| v.clamp(lo[k], hi[k]))
        .collect();
    let (j1, s1) = nlp_problem.penalized_objective(&candidate);
    let (p, objective, max_slack) = if j1 <= j0 {
        (candidate, j1, s1)
    } else {
        let (_, s0) = nlp_problem.penalized_objective(p0);
        (p0.to_vec(), j0, s0)
    };
    Some((
        p,
        NlpReport {
            initial_objective: j0,
            objective,
            max_slack,
            iterations,
            status,
        },
    ))
}

/// The sets a controller NLP is built from: zonotopes whose centre and generators are
/// polynomials in the parameters (Prop. 4.4 over all other factors).
pub(crate) struct NlpSets {
    /// The set at the end of every feedback step of the horizon.
    pub step_ends: Vec<ParamZonotope>,
    /// The applied input set of every substep.
    pub inputs: Vec<ParamZonotope>,
    /// Time-interval sets checked against X, each with the rows of X it is checked against
    /// (`None`: all rows).
    pub intervals: Vec<(ParamZonotope, Option<Vec<usize>>)>,
    /// The set checked against X_f.
    pub final_set: Option<ParamZonotope>,
}

/// Problem data of a controller NLP beyond its sets.
pub(crate) struct NlpData<'a> {
    pub targets: &'a [DVector<f64>],
    pub weights: &'a [f64],
    pub zeta: f64,
    pub substeps: usize,
    pub input_set: &'a HPolytope,
    pub state_set: Option<&'a HPolytope>,
    pub final_set: Option<&'a HPolytope>,
    pub sigma: f64,
}

/// (5.30)–(5.32) from parameterized zonotopes in `np` parameters; `bounds` default to
/// `[−1, 1]`. With `np = 0` it is the cost (5.42) of fixed sets: [`ControllerNlp::
/// penalized_objective`] at `&[]`.
pub(crate) fn build_nlp(
    np: usize,
    sets: &NlpSets,
    d: &NlpData,
    bounds: Option<(Vec<f64>, Vec<f64>)>,
) -> ControllerNlp {
    let mut b = NlpBuilder::new(np);
    for (k, end) in sets.step_ends.iter().enumerate() {
        b.objective_set(end, &d.targets[k], d.weights[k]);
        if d.zeta > 0.0 {
            for u in &sets.inputs[k * d.substeps..(k + 1) * d.substeps] {
                let zero = DVector::zeros(d.input_set.dim());
                b.objective_set(u, &zero, d.zeta * d.weights[k]);
            }
        }
    }
    let first = b.slacks(d.input_set);
    for u in &sets.inputs {
        b.constraint_set(u, d.input_set, first, None);
    }
    if let Some(x) = d.state_set {
        let first = b.slacks(x);
        for (s, rows) in &sets.intervals {
            b.constraint_set(s, x, first, rows.as_deref());
        }
    }
    if let (Some(xf), Some(end)) = (d.final_set, &sets.final_set) {
        let first = b.slacks(xf);
        b.constraint_set(end, xf, first, None);
    }
    b.finish(d.sigma, bounds)
}

/// The NLP of one feedback step from its parameterized sets (5.30)–(5.32).
fn controller_nlp(sets: &ParamSets, d: &NlpData) -> ControllerNlp {
    let ids = &sets.param_ids;
    let enclose = |z: &PolyZonotope| enclose_over_factors(z, ids);
    let nlp_sets = NlpSets {
        step_ends: sets.step_ends.iter().map(enclose).collect(),
        inputs: sets.inputs.iter().map(enclose).collect(),
        intervals: sets.intervals.iter().map(|s| (enclose(s), None)).collect(),
        final_set: sets.step_ends.last().map(enclose),
    };
    build_nlp(ids.len(), &nlp_sets, d, None)
}

/// Where a feedback step's GSC initial guess is taken ([`gsc_guess`]): the step's
/// parallelotope `rbar`, the reference over its horizon with the targets and weights ϑ of
/// that horizon, and the template the law is mapped onto.
#[derive(Clone, Copy)]
pub(crate) struct GuessPoint<'a> {
    pub setup: &'a Setup,
    pub problem: &'a ControlProblem,
    pub options: &'a CommonOptions,
    pub template: &'a Template,
    pub rbar: &'a Zonotope,
    pub reference: &'a crate::synth::ReferenceTrajectory,
    pub targets: &'a [DVector<f64>],
    pub weights: &'a [f64],
}

/// The GSC LP of feedback step `step` along `reference` (with the adapted sets, if any),
/// recorded in `out`, and its law as template parameters (spec §5.6): substep-major, then input
/// row, then monomial (the order of the parameter ids).
pub(crate) fn gsc_guess(
    at: &GuessPoint,
    out: &mut GeneratorSpaceResult,
    step: usize,
) -> Result<Vec<f64>, AlgorithmError> {
    let GuessPoint {
        setup,
        problem: p,
        options: g,
        template,
        rbar,
        reference,
        targets,
        weights,
    } = *at;
    let clock = std::time::Instant::now();
    let lin = setup.linearize(reference, targets.len() * p.substeps)?;
    let lp = solve_gsc_lp(&GscLp {
        steps: &lin,
        substeps: p.substeps,
        center: rbar.center(),
        generators: rbar.generators(),
        targets,
        weights,
        zeta: g.zeta,
        input_set: &p.input_set,
        state_set: g.adapted_state_set.as_ref(),
        final_set: g.adapted_final_set.as_ref(),
        sigma: g.sigma,
        settings: &g.lp,
    })
    .map_err(|source| AlgorithmError::Lp { step, source })?;
    out.seconds_lp += clock.elapsed().as_secs_f64();
    out.lp_iterations.push(lp.iterations);
    out.lp_objectives.push(lp.objective);
    out.lp_max_slacks.push(lp.max_slack);
    let mut p0 = Vec::new();
    for gp in &lp.parameters {
        let pm = parameters_from_gsc(template, gp)?;
        for q in 0..pm.nrows() {
            p0.extend(pm.row(q).iter().cloned());
        }
    }
    Ok(p0)
}

/// One feedback step's PGSC controller computation (Alg. 2, l. 10–11).
pub(crate) struct PgscStep<'a> {
    pub setup: &'a Setup,
    pub options: &'a PgscOptions,
    pub template: &'a Template,
    pub parallelotope: &'a Zonotope,
    /// The reference over the horizon's substeps.
    pub reference_states: &'a [DVector<f64>],
    pub reference_inputs: &'a [DVector<f64>],
    pub degree: u32,
    /// Targets, weights and the sets the NLP enforces.
    pub data: NlpData<'a>,
}

/// `D(t, P)` along the reference and the NLP (5.32) solved from `p0`: the parameters, the
/// solver report, and the seconds spent on the set and on the NLP.
pub(crate) fn pgsc_step(
    s: &PgscStep,
    p0: &[f64],
    hooks: Hooks,
    step: usize,
    steps: usize,
) -> Result<(Vec<f64>, NlpReport, f64, f64), AlgorithmError> {
    let o = s.options;
    hooks.report("parameterized_set", step, steps);
    let clock = std::time::Instant::now();
    let sets = parameterized_reach(&ParamReachSetup {
        model: &s.setup.model,
        ext: &s.setup.ext,
        nx: s.setup.nx,
        nu: s.setup.nu,
        parallelotope: s.parallelotope,
        template: s.template,
        reference_states: s.reference_states,
        reference_inputs: s.reference_inputs,
        substeps: s.data.substeps,
        substep_duration: s.setup.tc,
        reach_steps: o.param_reach_steps,
        abstraction_order: o.abstraction_order,
        degree: s.degree,
        quad_degree: s.degree.div_ceil(2),
        error_order: o.param_error_order,
        intervals: s.data.state_set.is_some(),
        param_offset: None,
    })
    .map_err(|e| AlgorithmError::from_reach(step, e))?;
    let nlp_problem = controller_nlp(&sets, &s.data);
    let secs_param = clock.elapsed().as_secs_f64();
    let clock = std::time::Instant::now();
    let (p, report) = optimize(&nlp_problem, p0, &o.nlp, hooks, step, steps)
        .ok_or(AlgorithmError::Cancelled { step })?;
    Ok((p, report, secs_param, clock.elapsed().as_secs_f64()))
}

/// Replaces the polynomials `e` of smallest mass `‖e − e(0)‖ = Σ_{α ≠ 0} |c_α|` by their
/// constant parts `e(0)`, smallest first, while the replaced masses sum to at most
/// `tolerance` times the total. On `P ∈ [−1, 1]^{n_p}` (every monomial in `[−1, 1]`) each
/// `|e(P)|` then moves by at most its mass: the model is exact at `P = 0` (the anchor of
/// iPGSC / iPROC) and off by at most `tolerance` times the total elsewhere. Each frozen `e`
/// saves an epigraph variable and two rows of the NLP.
pub(crate) fn freeze_smallest(polys: &mut [Vec<(Vec<u32>, f64)>], tolerance: f64) {
    if tolerance <= 0.0 {
        return;
    }
    let mass: Vec<f64> = polys
        .iter()
        .map(|t| {
            t.iter()
                .filter(|(e, _)| !is_constant_monomial(e))
                .map(|(_, c)| c.abs())
                .sum()
        })
        .collect();
    let budget = tolerance * mass.iter().sum::<f64>();
    let mut order: Vec<usize> = (0..polys.len()).filter(|&k| mass[k] > 0.0).collect();
    order.sort_by(|&a, &b| mass[a].total_cmp(&mass[b]));
    let mut dropped = 0.0;
    for k in order {
        dropped += mass[k];
        if dropped > budget {
            break;
        }
        polys[k].retain(|(e, _)| is_constant_monomial(e));
    }
}

/// The exponent vector of the constant monomial.
fn is_constant_monomial(e: &[u32]) -> bool {
    e.iter().all(|&v| v == 0)
}

/// `|e(P)|` in (5.30)/(5.31): an epigraph variable, or a constant when `e` does not depend on
/// `P`.
enum AbsTerm {
    Var(usize),
    Const(f64),
}

#[cfg(test)]
mod tests {
    use super::freeze_smallest;

    type Poly = Vec<(Vec<u32>, f64)>;

    fn eval(t: &Poly, p: &[f64]) -> f64 {
        t.iter()
            .map(|(e, c)| {
                c * e
                    .iter()
                    .zip(p)
                    .map(|(k, v)| v.powi(*k as i32))
                    .product::<f64>()
            })
            .sum()
    }

    #[test]
    fn freezing_keeps_the_anchor_and_bounds_the_model_change() {
        // Masses 0.5, 1e-9, 2e-9, 1 (total 1.5 + 3e-9); a budget of 1e-8 freezes the two
        // small ones, smallest first, and keeps the constant of the third.
        let polys: Vec<Poly> = vec![
            vec![(vec![0, 0], 1.0), (vec![1, 0], 0.5)],
            vec![(vec![0, 1], -1e-9)],
            vec![(vec![0, 0], 2.0), (vec![2, 0], 1e-9), (vec![1, 1], -1e-9)],
            vec![(vec![1, 2], 1.0)],
        ];
        let tolerance = 1e-8 / 1.5;
        let mut frozen = polys.clone();
        freeze_smallest(&mut frozen, tolerance);
        assert_eq!(frozen[0], polys[0]);
        assert!(frozen[1].is_empty());
        assert_eq!(frozen[2], vec![(vec![0, 0], 2.0)]);
        assert_eq!(frozen[3], polys[3]);
        // A budget below the smallest mass freezes nothing; 0 is off.
        let mut none = polys.clone();
        freeze_smallest(&mut none, 0.5e-9 / 1.5);
        assert_eq!(none, polys);
        freeze_smallest(&mut none, 0.0);
        assert_eq!(none, polys);
        // Exact at P = 0; on the box the sum of |e(P)| moves by at most tolerance·total.
        let total = 1.5 + 3e-9;
        let sum_abs = |ps: &[Poly], p: &[f64]| ps.iter().map(|t| eval(t, p).abs()).sum::<f64>();
        assert_eq!(sum_abs(&frozen, &[0.0, 0.0]), sum_abs(&polys, &[0.0, 0.0]));
        let mut worst = 0.0f64;
        for a in -10..=10 {
            for b in -10..=10 {
                let p = [a as f64 / 10.0, b as f64 / 10.0];
                worst = worst.max((sum_abs(&frozen, &p) - sum_abs(&polys, &p)).abs());
            }
        }
        assert!(worst <= tolerance * total, "{worst}");
        // At P = (1, −1) the frozen terms' full mass is lost: the bound is attained.
        assert!(worst > 0.9 * 3e-9, "{worst}");
    }
}
