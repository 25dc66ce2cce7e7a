//! Polynomial generator-space control, PGSC (thesis sec. 5.3, Alg. 2; spec §5): per feedback
//! step a controller polynomial of degree κ in the normalized factors `β` of the current
//! parallelotope, `u = c_Ū + G_Ū Σ_k P_{(:,k)} β^{E_k}` with `P ∈ [−1, 1]^{n_u×a}` (5.19); the
//! parameterized reachable set `D(t, P)` by the dependency-preserving part of conservative
//! polynomialization along a reference recomputed at every step, with the entries of `P` as
//! PZ factors (5.22)–(5.25); the smooth NLP (5.32) in the reformulation (3.5), started from
//! GSC (spec §5.6); the verified closed loop by PZ reachability (sec. 5.3.5).
//!
//! Choices the thesis leaves open, all options (api/problem.md):
//! * `D` keeps only dependent terms of total degree ≤ `param_degree` in the factors (β, P and
//!   the λ of time-interval hulls); higher terms and all independent (error) parts are dropped.
//!   `D` only shapes the optimization; soundness comes from the closed-loop verification.
//! * The quadratic term of polynomialization is evaluated on `D` reduced to
//!   `param_error_order` (Girard) and split at the mid-step drift, as in [`crate::reach::poly`].
//! * `Ū` is the interval hull of `U` (spec §5.3 allows any parallelotope ⊇ U; for the boxes of
//!   the benchmarks `Ū = U`).
//! * The max over substeps / time intervals in (5.31) shares one slack per constraint row.

use nalgebra::{DMatrix, DVector};

use super::gsc::{
    FactorMonomial, GscError, GscLp, GscOptions, GscProblem, GscResult, Setup,
    closed_loop_step_poly, csize, pz_rows, replace_rows, solve_gsc_lp,
};
use super::hooks::{Hooks, ProgressReport, no_hooks};
use super::polynomial::{
    MAX_TEMPLATE_PARAMETERS, ParamZonotope, SparsePolys, Template, enclose_over_factors,
    template_exponents, template_size,
};
use crate::dynamics::{IntegratorSettings, Model, PiecewiseConstant, simulate};
use crate::optim::nlp::{self, NlpError, NlpProblem, NlpSettings, Triplets};
use crate::reach::ReachError;
use crate::sets::polyzonotope::fresh_ids;
use crate::sets::{HPolytope, PolyZonotope, Zonotope};

/// Options of PGSC beyond those it shares with GSC.
#[derive(Debug, Clone, PartialEq)]
pub struct PgscOptions {
    /// Horizon, weights, ζ, σ, adapted sets, reference weights, closed-loop settings.
    pub gsc: GscOptions,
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
            gsc: GscOptions::default(),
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

/// The parameterized sets of one feedback step over its horizon (spec §5.4).
#[derive(Debug, Clone)]
pub struct ParamSets {
    /// Factor ids of `β` (the parallelotope's generators) and of the entries of `P`.
    pub beta_ids: Vec<u64>,
    pub param_ids: Vec<u64>,
    /// x-part of `D` at the end of each feedback step of the horizon.
    pub step_ends: Vec<PolyZonotope>,
    /// x-part of the time-interval hulls (only when requested).
    pub intervals: Vec<PolyZonotope>,
    /// The template's input set of every substep (a PZ in β and P).
    pub inputs: Vec<PolyZonotope>,
}

impl ParamSets {
    /// The point of `pz` (one of the sets) at factors `β` and parameters `p` (other factors 0).
    pub fn point(&self, pz: &PolyZonotope, beta: &[f64], p: &[f64]) -> DVector<f64> {
        let alpha: Vec<f64> = pz
            .ids()
            .iter()
            .map(|id| {
                if let Some(k) = self.beta_ids.iter().position(|x| x == id) {
                    beta[k]
                } else if let Some(k) = self.param_ids.iter().position(|x| x == id) {
                    p[k]
                } else {
                    0.0
                }
            })
            .collect();
        pz.evaluate(&alpha, &vec![0.0; pz.num_independent()])
            .expect("dimensions of the set's own factors")
    }
}

/// Inputs of [`parameterized_reach`].
pub struct ParamReachSetup<'a> {
    /// The plant `f(x, u, w)` (the reference flow is simulated on it).
    pub model: &'a dyn Model,
    /// `[x; u]` with `f_ext = [f(x, u, w); 0]` ([`crate::dynamics::ModelSpec::extended`]`(0)`).
    pub ext: &'a dyn Model,
    pub nx: usize,
    pub nu: usize,
    /// `X̄ = ⟨c, G⟩`, a parallelotope.
    pub parallelotope: &'a Zonotope,
    pub template: &'a Template,
    /// Reference state at the start of every substep of the horizon and its input.
    pub reference_states: &'a [DVector<f64>],
    pub reference_inputs: &'a [DVector<f64>],
    pub substeps: usize,
    pub substep_duration: f64,
    pub reach_steps: usize,
    pub abstraction_order: usize,
    pub degree: u32,
    /// Highest total degree of the set entering the quadratic term.
    pub quad_degree: u32,
    /// The quadratic term sees the `error_order · (n_x + n_u)` largest terms of that set.
    pub error_order: usize,
    pub intervals: bool,
    /// iPGSC (5.45): `P = P̄ + scale·M` with the factors `M ∈ [−1, 1]` in place of `P`
    /// (`param_ids` then name the entries of `M`); `None`: the factors are the entries of `P`.
    pub param_offset: Option<(&'a [f64], f64)>,
}

/// Dependent terms of total degree ≤ `degree` (the polynomial part `D` of (5.23)).
fn polynomial_part(pz: &PolyZonotope, degree: u32) -> Result<PolyZonotope, ReachError> {
    let e = pz.exponents();
    let keep: Vec<usize> = (0..pz.num_dependent())
        .filter(|&k| e.column(k).iter().map(|&v| u64::from(v)).sum::<u64>() <= u64::from(degree))
        .collect();
    dependent_columns(pz, &keep)
}

/// The PZ made of the centre and the dependent generators `keep` of `pz` (no independent part).
fn dependent_columns(pz: &PolyZonotope, keep: &[usize]) -> Result<PolyZonotope, ReachError> {
    let (g, e) = (pz.dependent_generators(), pz.exponents());
    Ok(PolyZonotope::new(
        pz.center().clone(),
        DMatrix::from_fn(pz.dim(), keep.len(), |i, j| g[(i, keep[j])]),
        DMatrix::zeros(pz.dim(), 0),
        DMatrix::from_fn(e.nrows(), keep.len(), |i, j| e[(i, keep[j])]),
        pz.ids().to_vec(),
    )?
    .compact())
}

/// The `count` dependent terms of largest 2-norm (the rest dropped, not enclosed: an
/// enclosure would shift the centre of the quadratic term by the dropped terms' even parts,
/// a bias of the point values `D(β, P)` the NLP optimizes).
fn largest_terms(pz: &PolyZonotope, count: usize) -> Result<PolyZonotope, ReachError> {
    let h = pz.num_dependent();
    if h <= count {
        return Ok(pz.clone());
    }
    let g = pz.dependent_generators();
    let mut order: Vec<(f64, usize)> = (0..h).map(|k| (g.column(k).norm(), k)).collect();
    order.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut keep: Vec<usize> = order[..count].iter().map(|&(_, k)| k).collect();
    keep.sort_unstable();
    dependent_columns(pz, &keep)
}

/// One step of length `r` of the dependency-preserving abstraction at `z̄ = [x̄; ū]`:
/// `D⁺ = z̄ + e^{Ar}(D − z̄) + T(f̄ + ½ sq(D − z̄ + m, H))` with `T = ∫₀^r e^{Aτ}dτ` and the
/// mid-step drift `m` (thesis (2.43)–(2.44) without error terms).
fn abstraction_step(
    s: &ParamReachSetup,
    d: &PolyZonotope,
    z_bar: &DVector<f64>,
    r: f64,
) -> Result<PolyZonotope, ReachError> {
    let n = z_bar.len();
    let nw = s.ext.dims().disturbances;
    let mut z_full: Vec<f64> = z_bar.iter().cloned().collect();
    z_full.extend(std::iter::repeat_n(0.0, nw));
    let eval = |source| ReachError::Eval { t: 0.0, source };
    let jac = s.ext.jacobian(&z_full).map_err(eval)?;
    let a = jac.columns(0, n).into_owned();
    let mut f = vec![0.0; n];
    s.ext
        .f(z_bar.as_slice(), &[], &vec![0.0; nw], &mut f)
        .map_err(eval)?;
    let f_bar = DVector::from_vec(f);
    // [[A r, I r], [0, 0]] ↦ e^{Ar} and T.
    let mut blk = DMatrix::zeros(2 * n, 2 * n);
    blk.view_mut((0, 0), (n, n)).copy_from(&(&a * r));
    blk.view_mut((0, n), (n, n))
        .copy_from(&(DMatrix::identity(n, n) * r));
    let e = blk.exp();
    let exp_ar = e.view((0, 0), (n, n)).into_owned();
    let t_int = e.view((0, n), (n, n)).into_owned();
    let delta = d.translate(&-z_bar)?;
    let mut next = delta
        .linear_map(&exp_ar)?
        .translate(&(z_bar + &t_int * &f_bar))?;
    if s.abstraction_order >= 2 {
        let hess = s.ext.hessians(&z_full).map_err(eval)?;
        let half: Vec<DMatrix<f64>> = hess.iter().map(|h| h.view((0, 0), (n, n)) * 0.5).collect();
        let eye = DMatrix::<f64>::identity(n, n);
        let offset = ((&exp_ar - &eye) * delta.center() + &t_int * &f_bar) * 0.5;
        let mid = largest_terms(
            &polynomial_part(&delta.translate(&offset)?, s.quad_degree)?,
            s.error_order * n,
        )?;
        let quad = polynomial_part(&mid.quad_map(&half)?, s.degree)?;
        next = next.exact_sum(&quad.linear_map(&t_int)?)?;
    }
    polynomial_part(&next, s.degree)
}

/// The parameterized reachable set `D(t, P)` of one feedback step over its horizon: the
/// template of substep `j` has its own parameter factors `P^{(j)}` (ids in `param_ids`,
/// substep-major, then input row, then monomial).
pub fn parameterized_reach(s: &ParamReachSetup) -> Result<ParamSets, ReachError> {
    let (nx, nu) = (s.nx, s.nu);
    let a = s.template.len();
    let n_sub = s.reference_inputs.len();
    if s.reference_states.len() < n_sub || n_sub == 0 || s.reach_steps == 0 {
        return Err(ReachError::Invalid("reference of the horizon".into()));
    }
    if s.param_offset
        .is_some_and(|(p_bar, _)| p_bar.len() != n_sub * nu * a)
    {
        return Err(ReachError::Invalid("parameter offset size".into()));
    }
    let par = s.parallelotope;
    let mut center = DVector::zeros(nx + nu);
    center.rows_mut(0, nx).copy_from(par.center());
    let mut gens = DMatrix::zeros(nx + nu, par.num_generators());
    gens.view_mut((0, 0), (nx, par.num_generators()))
        .copy_from(par.generators());
    let mut d = PolyZonotope::from_zonotope(&Zonotope::new(center, gens)?);
    let beta_ids = d.ids().to_vec();
    let param_ids = fresh_ids(n_sub * nu * a);
    let r = s.substep_duration / s.reach_steps as f64;
    let mut out = ParamSets {
        beta_ids: beta_ids.clone(),
        param_ids: param_ids.clone(),
        step_ends: Vec::new(),
        intervals: Vec::new(),
        inputs: Vec::new(),
    };
    let point_u = PolyZonotope::from_zonotope(&Zonotope::point(DVector::zeros(nu))?);
    for j in 0..n_sub {
        // Template terms G_Ū(:, q) · P_{q,k} β^{E_k}.
        let mut terms: Vec<(FactorMonomial, DVector<f64>)> = Vec::with_capacity(nu * a);
        for q in 0..nu {
            for (k, e) in s.template.exponents.iter().enumerate() {
                let beta_mono: FactorMonomial = e
                    .iter()
                    .zip(&beta_ids)
                    .filter(|(p, _)| **p > 0)
                    .map(|(p, id)| (*id, *p))
                    .collect();
                let index = (j * nu + q) * a + k;
                let mut mono = beta_mono.clone();
                mono.push((param_ids[index], 1));
                let col = s.template.input_generators.column(q).into_owned();
                match s.param_offset {
                    None => terms.push((mono, col)),
                    Some((p_bar, scale)) => {
                        terms.push((beta_mono, &col * p_bar[index]));
                        terms.push((mono, col * scale));
                    }
                }
            }
        }
        d = replace_rows(&d, nx, &s.template.input_center, &terms)?;
        out.inputs
            .push(replace_rows(&point_u, 0, &s.template.input_center, &terms)?);
        // Linearization points along the reference of this substep (5.24, 5.25).
        let u_ref = &s.reference_inputs[j];
        let xi = simulate(
            s.model,
            s.reference_states[j].as_slice(),
            &PiecewiseConstant::constant(0.0, u_ref.iter().cloned().collect()),
            &PiecewiseConstant::constant(0.0, vec![0.0; s.ext.dims().disturbances]),
            0.0,
            s.substep_duration,
            &IntegratorSettings::default(),
        )
        .map_err(|e| ReachError::Invalid(format!("reference simulation: {e}")))?;
        for k in 0..s.reach_steps {
            let xa = DVector::from_vec(xi.at(k as f64 * r));
            let xb = DVector::from_vec(xi.at((k + 1) as f64 * r));
            let mut z_bar = DVector::zeros(nx + nu);
            z_bar.rows_mut(0, nx).copy_from(&((xa + xb) * 0.5));
            z_bar.rows_mut(nx, nu).copy_from(u_ref);
            let next = abstraction_step(s, &d, &z_bar, r)?;
            if s.intervals {
                out.intervals.push(polynomial_part(
                    &pz_rows(&d, 0, nx)?.enclose(&pz_rows(&next, 0, nx)?)?,
                    s.degree + 1,
                )?);
            }
            d = next;
        }
        if (j + 1) % s.substeps == 0 {
            out.step_ends.push(pz_rows(&d, 0, nx)?);
        }
    }
    Ok(out)
}

/// `|e(P)|` in (5.30)/(5.31): an epigraph variable, or a constant when `e` does not depend on
/// `P`.
enum AbsTerm {
    Var(usize),
    Const(f64),
}

/// Replaces the polynomials `e` of smallest mass `‖e − e(0)‖ = Σ_{α ≠ 0} |c_α|` by their
/// constant parts `e(0)`, smallest first, while the replaced masses sum to at most
/// `tolerance` times the total. On `P ∈ [−1, 1]^{n_p}` (every monomial in `[−1, 1]`) each
/// `|e(P)|` then moves by at most its mass: the model is exact at `P = 0` (the anchor of
/// iPGSC / iPROC) and off by at most `tolerance` times the total elsewhere. Each frozen `e`
/// saves an epigraph variable and two rows of the NLP.
fn freeze_smallest(polys: &mut [Vec<(Vec<u32>, f64)>], tolerance: f64) {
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

/// GSC's affine law `[c_u, G_u]` as template parameters (spec §5.6): constant and linear
/// columns scaled by `G_Ū⁻¹`, higher monomials 0, clipped to `[−1, 1]`.
pub fn parameters_from_gsc(
    template: &Template,
    gsc: &DMatrix<f64>,
) -> Result<DMatrix<f64>, String> {
    let nu = gsc.nrows();
    let nx = gsc.ncols() - 1;
    let inv = template
        .input_generators
        .clone()
        .try_inverse()
        .ok_or("the input scaling Ū is degenerate")?;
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
pub fn template_for(nx: usize, kappa: usize, input_set: &HPolytope) -> Result<Template, String> {
    let hull = input_set
        .interval_hull()
        .map_err(|e| format!("input_set: {e}"))?;
    let c = (hull.lower() + hull.upper()) * 0.5;
    let r = (hull.upper() - hull.lower()) * 0.5;
    if r.iter().any(|v| v.is_nan() || *v <= 0.0) {
        return Err("input_set must have a non-empty interior in every input".into());
    }
    Ok(Template {
        exponents: template_exponents(nx, kappa),
        input_center: c,
        input_generators: DMatrix::from_diagonal(&r),
    })
}

/// Outcome of the controller NLP of one feedback step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOptimization {
    /// (5.32) at the GSC initial guess and at the returned parameters.
    pub initial_objective: f64,
    pub objective: f64,
    pub max_slack: f64,
    pub iterations: usize,
    /// "converged", or why the solver stopped (the better of its last iterate and the initial
    /// guess is used).
    pub status: String,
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
) -> Option<(Vec<f64>, StepOptimization)> {
    let (j0, _) = nlp_problem.penalized_objective(p0);
    let z0 = nlp_problem.lift(p0);
    let np = nlp_problem.np;
    let mut monitor = |iteration: usize, merit: f64| {
        hooks.progress.report(&ProgressReport {
            phase: "optimization".into(),
            step,
            steps,
            iteration: Some(iteration),
            cost: Some(merit),
            trust_region: None,
            feedback_trust_region: None,
        });
        !hooks.cancel.is_cancelled()
    };
    let (candidate, iterations, status) =
        match nlp::solve_monitored(nlp_problem, &z0, settings, &mut monitor) {
            Err(NlpError::Interrupted { .. }) => return None,
            Ok(sol) => (
                sol.z[..np].to_vec(),
                sol.iterations,
                "converged".to_string(),
            ),
            Err(NlpError::IterationLimit { iterations, z, .. }) => {
                (z[..np].to_vec(), iterations, "iteration limit".to_string())
            }
            Err(NlpError::NoProgress { z, .. }) => (z[..np].to_vec(), 0, "no progress".to_string()),
            Err(NlpError::Stalled { iterations, z, .. }) => {
                (z[..np].to_vec(), iterations, "stalled".to_string())
            }
            Err(NlpError::Qp {
                iterations,
                z,
                error,
            }) => (
                z[..np].to_vec(),
                iterations,
                format!("QP subproblem failed: {error}"),
            ),
            Err(e) => (p0.to_vec(), 0, e.to_string()),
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
        StepOptimization {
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

/// The GSC LP of feedback step `step` along `reference` (with the adapted sets, if any),
/// recorded in `out`, and its law as template parameters (spec §5.6): substep-major, then input
/// row, then monomial (the order of the parameter ids).
#[allow(clippy::too_many_arguments)]
pub(crate) fn gsc_guess(
    setup: &Setup,
    p: &GscProblem,
    g: &GscOptions,
    template: &Template,
    rbar: &Zonotope,
    reference: &crate::synth::ReferenceTrajectory,
    targets: &[DVector<f64>],
    weights: &[f64],
    out: &mut GscResult,
    step: usize,
) -> Result<Vec<f64>, GscError> {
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
    .map_err(|source| GscError::Lp { step, source })?;
    out.seconds_lp += clock.elapsed().as_secs_f64();
    out.lp_iterations.push(lp.iterations);
    out.lp_objectives.push(lp.objective);
    out.lp_max_slacks.push(lp.max_slack);
    let mut p0 = Vec::new();
    for gp in &lp.parameters {
        let pm = parameters_from_gsc(template, gp).map_err(GscError::Invalid)?;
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
) -> Result<(Vec<f64>, StepOptimization, f64, f64), GscError> {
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
    .map_err(|e| GscError::from_reach(step, e))?;
    let nlp_problem = controller_nlp(&sets, &s.data);
    let secs_param = clock.elapsed().as_secs_f64();
    let clock = std::time::Instant::now();
    let (p, report) = optimize(&nlp_problem, p0, &o.nlp, hooks, step, steps)
        .ok_or(GscError::Cancelled { step })?;
    Ok((p, report, secs_param, clock.elapsed().as_secs_f64()))
}

/// Runs PGSC (Alg. 2).
pub fn pgsc(p: &GscProblem, o: &PgscOptions) -> Result<GscResult, GscError> {
    no_hooks(|h| pgsc_with(p, o, h))
}

/// [`pgsc`] with progress reports and cancellation (checked between phases, NLP iterations
/// and reachability steps).
pub fn pgsc_with(p: &GscProblem, o: &PgscOptions, hooks: Hooks) -> Result<GscResult, GscError> {
    let g = &o.gsc;
    let bad = |s: &str| Err(GscError::Invalid(s.into()));
    if o.controller_order == 0 || o.controller_order > 8 {
        return bad("controller_order must be in 1..=8");
    }
    if !(1..=2).contains(&o.abstraction_order) {
        return bad("abstraction_order must be 1 or 2");
    }
    if o.param_reach_steps == 0 || o.param_reach_steps > 1000 {
        return bad("param_reach_steps must be in 1..=1000");
    }
    let (nx0, nu0) = (p.initial_set.dim(), p.input_set.dim());
    let h0 = g.horizon.unwrap_or(1).min(p.steps).max(1);
    let count = template_size(nx0, o.controller_order)
        .saturating_mul(nu0)
        .saturating_mul(p.substeps)
        .saturating_mul(h0);
    if count > MAX_TEMPLATE_PARAMETERS {
        return Err(GscError::Invalid(format!(
            "{count} template parameters (n_u·C(κ+n_x, n_x)·m_c·h) exceed {MAX_TEMPLATE_PARAMETERS}; lower controller_order, substeps or horizon"
        )));
    }
    let clock = std::time::Instant::now();
    let setup = Setup::new(p, g, 0)?;
    let (nx, nu, tc, ts, n_total) = (setup.nx, setup.nu, setup.tc, setup.ts, setup.n_total);
    let template = template_for(nx, o.controller_order, &p.input_set).map_err(GscError::Invalid)?;
    let degree = o
        .param_degree
        .unwrap_or(2 * (o.controller_order as u32 + 1));
    hooks.report("reference", 0, p.steps);
    let first_reference = setup.reference(p, g, p.initial_set.center(), n_total, None)?;
    let mut out = GscResult::new(first_reference.clone(), template.clone());
    out.seconds_reference = clock.elapsed().as_secs_f64();
    let mut reference = first_reference;
    let mut rbar = p.initial_set.clone();
    for i in 0..p.steps {
        let reach_err = |source: ReachError| GscError::from_reach(i, source);
        if hooks.cancel.is_cancelled() {
            return Err(GscError::Cancelled { step: i });
        }
        rbar = super::gsc::step_parallelotope(&rbar).map_err(|e| reach_err(e.into()))?;
        let remaining = (p.steps - i) * p.substeps;
        if i > 0 {
            // Recompute the reference from the centre of X̄(i) (spec §5.2), warm-started with
            // the rest of the previous one.
            let clock = std::time::Instant::now();
            let warm = reference.inputs[p.substeps..].to_vec();
            reference = setup.reference(p, g, rbar.center(), remaining, Some(warm))?;
            out.seconds_reference += clock.elapsed().as_secs_f64();
        }
        let h = g.horizon.unwrap_or(1).min(p.steps - i).max(1);
        let weights = Setup::weights(g, h)?;
        let targets: Vec<DVector<f64>> = (1..=h)
            .map(|k| reference.states[k * p.substeps].clone())
            .collect();
        // GSC initial guess (spec §5.6).
        hooks.report("initial_guess", i, p.steps);
        let p0 = gsc_guess(
            &setup, p, g, &template, &rbar, &reference, &targets, &weights, &mut out, i,
        )?;
        // Parameterized reachable set and the NLP.
        let (p_opt, report, secs_param, secs_nlp) = pgsc_step(
            &PgscStep {
                setup: &setup,
                options: o,
                template: &template,
                parallelotope: &rbar,
                reference_states: &reference.states[..h * p.substeps],
                reference_inputs: &reference.inputs[..h * p.substeps],
                degree,
                data: NlpData {
                    targets: &targets,
                    weights: &weights,
                    zeta: g.zeta,
                    substeps: p.substeps,
                    input_set: &p.input_set,
                    state_set: g.adapted_state_set.as_ref(),
                    final_set: g.adapted_final_set.as_ref(),
                    sigma: g.sigma,
                },
            },
            &p0,
            hooks,
            i,
            p.steps,
        )?;
        out.seconds_param_reach += secs_param;
        out.seconds_nlp += secs_nlp;
        out.optimizations.push(report);
        let a = template.len();
        let params: Vec<DMatrix<f64>> = (0..p.substeps)
            .map(|j| DMatrix::from_row_slice(nu, a, &p_opt[j * nu * a..(j + 1) * nu * a]))
            .collect();
        let laws: Vec<_> = params.iter().map(|pm| template.law(pm)).collect();
        hooks.report("closed_loop", i, p.steps);
        let clock = std::time::Instant::now();
        let cl = closed_loop_step_poly(
            &setup.ext,
            nx,
            nu,
            &rbar,
            &laws,
            &setup.w,
            tc,
            g.reach_steps_per_substep,
            &g.poly,
            hooks.cancel,
        )
        .map_err(reach_err)?;
        out.seconds_reach += clock.elapsed().as_secs_f64();
        rbar = out.record_step(i as f64 * ts, &p.input_set, rbar, params, cl);
    }
    out.csize = csize(out.step_end_sets.last().expect("steps ≥ 1"), &p.target);
    Ok(out)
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
