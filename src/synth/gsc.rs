//! Generator-space control, GSC (thesis sec. 5.2, Alg. 1; spec §4): per feedback step, a
//! controller affine in the normalized factors `β` of the current parallelotope enclosure,
//! `ū(β, P) = P [1; β]`, chosen by the LP (5.12) on the linearized, discretized dynamics along
//! the reference trajectory over an extended horizon of `h` feedback steps, then verified by
//! closed-loop reachability of the extended state `[x; u; β]` (sec. 5.2.5.1) under `W`.
//!
//! Deviations (all [ours] in the spec): the LP's constraint rows for `Ũ`, `X̃`, `X̃f` are soft
//! with a penalty σ on non-negative slacks (the thesis LP is hard and can be infeasible), and
//! `R̄` is reduced to a parallelotope by Girard's method (spec A-15) so that `β = G⁻¹(x − c)`.

use nalgebra::{DMatrix, DVector};

use super::hooks::{Cancel, Hooks, no_hooks};
use super::pgsc::StepOptimization;
use super::polynomial::{PolyMap, Template, template_exponents};
use super::reference::{
    ReferenceError, ReferenceProblem, ReferenceTrajectory, reference_trajectory,
};
use crate::dynamics::{ExprModel, Model, ModelSpec};
use crate::optim::conic::{AffineExpr, ConicProblem, ConicSettings, OptimError};
use crate::optim::nlp::NlpSettings;
use crate::reach::ReachError;
use crate::reach::lin::{InputSet, LinOptions, reach_lin};
use crate::reach::poly::{PolyOptions, reach_poly};
use crate::sets::{HPolytope, PolyZonotope, ReductionMethod, Zonotope};

/// Radius floor of the feedback steps' parallelotopes, relative to `max(1, |c_i|)`
/// ([`step_parallelotope`]).
pub const MIN_RELATIVE_RADIUS: f64 = 1e-6;

/// The parallelotope `X̄(i) = ⟨c, G⟩` whose factors `β = G⁻¹(x − c)` a feedback step's law
/// uses (spec A-15): Girard's axis-aligned box of `R̄(i)`, with radii below
/// [`MIN_RELATIVE_RADIUS`]` · max(1, |c_i|)` raised to it
/// ([`Zonotope::reduce_to_full_parallelotope`]). The thesis assumes a full-dimensional `R̄(i)`;
/// for a point, a flat set or an interval of zero width (one measured state, say) `G` would be
/// singular, so the step works on a thin box around it instead: a superset, so the verified
/// sets hold for the original, and identical to the thesis' parallelotope for every set whose
/// radii exceed the floor.
pub fn step_parallelotope(z: &Zonotope) -> Result<Zonotope, crate::sets::SetError> {
    z.reduce_to_full_parallelotope(MIN_RELATIVE_RADIUS)
}

/// `x⁺ = c_d + A_d x + B_d u` of one substep (thesis (5.5)).
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteAffine {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DVector<f64>,
}

/// Linearizes `f(·, ·, 0)` at `(x̄, ū)` and discretizes exactly over `t`:
/// `exp([[A, B, c], [0, 0, 0]] t)` (spec §4.4 [ours]).
pub fn linearize_discretize(
    model: &dyn Model,
    x_bar: &DVector<f64>,
    u_bar: &DVector<f64>,
    t: f64,
) -> Result<DiscreteAffine, String> {
    let d = model.dims();
    let (n, m) = (d.states, d.inputs);
    let w = vec![0.0; d.disturbances];
    let mut f = vec![0.0; n];
    model
        .f(x_bar.as_slice(), u_bar.as_slice(), &w, &mut f)
        .map_err(|e| e.to_string())?;
    let z: Vec<f64> = x_bar
        .iter()
        .chain(u_bar.iter())
        .chain(w.iter())
        .cloned()
        .collect();
    let j = model.jacobian(&z).map_err(|e| e.to_string())?;
    let a = j.columns(0, n).into_owned();
    let b = j.columns(n, m).into_owned();
    let c = DVector::from_vec(f) - &a * x_bar - &b * u_bar;
    let mut blk = DMatrix::zeros(n + m + 1, n + m + 1);
    blk.view_mut((0, 0), (n, n)).copy_from(&(&a * t));
    blk.view_mut((0, n), (n, m)).copy_from(&(&b * t));
    blk.view_mut((0, n + m), (n, 1)).copy_from(&(&c * t));
    let e = blk.exp();
    Ok(DiscreteAffine {
        a: e.view((0, 0), (n, n)).into_owned(),
        b: e.view((0, n), (n, m)).into_owned(),
        c: e.view((0, n + m), (n, 1)).column(0).into_owned(),
    })
}

/// Data of the LP (5.12) for one feedback step.
#[derive(Debug, Clone)]
pub struct GscLp<'a> {
    /// Substep dynamics along the reference, `h·m_c` of them.
    pub steps: &'a [DiscreteAffine],
    pub substeps: usize,
    /// The current set `⟨c, G⟩` (G: n × l).
    pub center: &'a DVector<f64>,
    pub generators: &'a DMatrix<f64>,
    /// Targets at the end of each of the `h` feedback steps.
    pub targets: &'a [DVector<f64>],
    /// Weights ϑ_k of the targets.
    pub weights: &'a [f64],
    /// ζ (input weight).
    pub zeta: f64,
    pub input_set: &'a HPolytope,
    pub state_set: Option<&'a HPolytope>,
    pub final_set: Option<&'a HPolytope>,
    /// Penalty on the slacks of the constraint rows.
    pub sigma: f64,
    pub settings: &'a ConicSettings,
}

/// LP solution: `p_n = [c_u, G_u]` (n_u × (1 + l)) for every substep of the horizon, the
/// predicted sets `⟨c̃_n, G̃_n⟩`, and the largest slack (0 when every constraint row holds).
#[derive(Debug, Clone, PartialEq)]
pub struct GscLpSolution {
    pub parameters: Vec<DMatrix<f64>>,
    pub centers: Vec<DVector<f64>>,
    pub generators: Vec<DMatrix<f64>>,
    pub objective: f64,
    pub max_slack: f64,
    pub iterations: u32,
}

/// Builds and solves the LP (5.12) in the sparse form of spec §4.5 (auxiliary `c̃_n`, `G̃_n`,
/// epigraphs (2.15) for every `|·|`).
pub fn solve_gsc_lp(lp: &GscLp) -> Result<GscLpSolution, OptimError> {
    let n_steps = lp.steps.len();
    let (nx, l) = lp.generators.shape();
    let nu = lp.input_set.dim();
    let h = lp.targets.len();
    if n_steps != h * lp.substeps || lp.weights.len() != h || n_steps == 0 {
        return Err(OptimError::InvalidProblem(format!(
            "{n_steps} substeps for {h} targets of {} substeps each",
            lp.substeps
        )));
    }
    let mut p = ConicProblem::new(0);
    let params: Vec<_> = (0..n_steps).map(|_| p.add_matrix_var(nu, 1 + l)).collect();
    let cs: Vec<_> = (0..=n_steps).map(|_| p.add_var_block(nx)).collect();
    let gs: Vec<_> = (0..=n_steps).map(|_| p.add_matrix_var(nx, l)).collect();
    // Initial set.
    for i in 0..nx {
        p.constrain_eq(&cs[0].expr(i).plus(&AffineExpr::constant(-lp.center[i])));
        for j in 0..l {
            p.constrain_eq(
                &gs[0]
                    .expr(i, j)
                    .plus(&AffineExpr::constant(-lp.generators[(i, j)])),
            );
        }
    }
    // Dynamics (5.6).
    for (k, st) in lp.steps.iter().enumerate() {
        for i in 0..nx {
            let mut e = cs[k + 1].expr(i).plus(&AffineExpr::constant(-st.c[i]));
            for q in 0..nx {
                if st.a[(i, q)] != 0.0 {
                    e = e.add_term(cs[k].index(q), -st.a[(i, q)]);
                }
            }
            for q in 0..nu {
                if st.b[(i, q)] != 0.0 {
                    e = e.add_term(params[k].index(q, 0), -st.b[(i, q)]);
                }
            }
            p.constrain_eq(&e);
            for j in 0..l {
                let mut e = gs[k + 1].expr(i, j);
                for q in 0..nx {
                    if st.a[(i, q)] != 0.0 {
                        e = e.add_term(gs[k].index(q, j), -st.a[(i, q)]);
                    }
                }
                for q in 0..nu {
                    if st.b[(i, q)] != 0.0 {
                        e = e.add_term(params[k].index(q, 1 + j), -st.b[(i, q)]);
                    }
                }
                p.constrain_eq(&e);
            }
        }
    }
    // Objective (5.12a): Σ ϑ_k (‖c̃ − x_f‖₁ + ‖G̃‖₁ + ζ Σ_j ‖p_n‖₁).
    for k in 1..=h {
        let n = k * lp.substeps;
        let wk = lp.weights[k - 1];
        if wk == 0.0 {
            continue;
        }
        for i in 0..nx {
            let s = p.abs_epigraph(
                &cs[n]
                    .expr(i)
                    .plus(&AffineExpr::constant(-lp.targets[k - 1][i])),
            );
            p.add_cost(s, wk);
            for j in 0..l {
                let s = p.abs_epigraph(&gs[n].expr(i, j));
                p.add_cost(s, wk);
            }
        }
        if lp.zeta > 0.0 {
            for par in &params[(k - 1) * lp.substeps..k * lp.substeps] {
                for q in 0..nu {
                    for j in 0..=l {
                        let s = p.abs_epigraph(&par.expr(q, j));
                        p.add_cost(s, wk * lp.zeta);
                    }
                }
            }
        }
    }
    let mut slacks = Vec::new();
    // ρ(C, ⟨c, G⟩) = C c + |C G| 1 ≤ d with epigraphs, softened by a slack per row.
    let mut support_rows = |p: &mut ConicProblem,
                            hp: &HPolytope,
                            center: &dyn Fn(usize) -> AffineExpr,
                            generator: &dyn Fn(usize, usize) -> AffineExpr,
                            cols: usize,
                            dim: usize| {
        for r in 0..hp.num_constraints() {
            let mut row = AffineExpr::constant(-hp.b()[r]);
            for q in 0..dim {
                let a = hp.a()[(r, q)];
                if a != 0.0 {
                    row = row.plus(&center(q).scaled(a));
                }
            }
            for j in 0..cols {
                let mut cg = AffineExpr::constant(0.0);
                for q in 0..dim {
                    let a = hp.a()[(r, q)];
                    if a != 0.0 {
                        cg = cg.plus(&generator(q, j).scaled(a));
                    }
                }
                let t = p.abs_epigraph(&cg);
                row = row.add_term(t, 1.0);
            }
            let s = p.add_vars(1);
            p.add_bounds(s, 0.0, f64::INFINITY);
            p.add_cost(s, lp.sigma);
            slacks.push(s);
            p.constrain_le(&row.add_term(s, -1.0));
        }
    };
    for par in &params {
        support_rows(
            &mut p,
            lp.input_set,
            &|q| par.expr(q, 0),
            &|q, j| par.expr(q, 1 + j),
            l,
            nu,
        );
    }
    if let Some(xs) = lp.state_set {
        for k in 1..=n_steps {
            support_rows(
                &mut p,
                xs,
                &|q| cs[k].expr(q),
                &|q, j| gs[k].expr(q, j),
                l,
                nx,
            );
        }
    }
    if let Some(xf) = lp.final_set {
        support_rows(
            &mut p,
            xf,
            &|q| cs[n_steps].expr(q),
            &|q, j| gs[n_steps].expr(q, j),
            l,
            nx,
        );
    }
    let sol = p.solve(lp.settings)?;
    let x = &sol.x;
    let parameters = params
        .iter()
        .map(|m| DMatrix::from_fn(nu, 1 + l, |i, j| x[m.index(i, j)]))
        .collect();
    let centers = cs
        .iter()
        .map(|b| DVector::from_column_slice(b.values(x)))
        .collect();
    let generators = gs
        .iter()
        .map(|m| DMatrix::from_fn(nx, l, |i, j| x[m.index(i, j)]))
        .collect();
    let max_slack = slacks.iter().map(|&s| x[s]).fold(0.0, f64::max);
    Ok(GscLpSolution {
        parameters,
        centers,
        generators,
        objective: sol.objective,
        max_slack,
        iterations: sol.iterations,
    })
}

/// Rows `first..first+len` of a zonotope.
fn project(z: &Zonotope, first: usize, len: usize) -> Zonotope {
    Zonotope::from_parts_unchecked(
        z.center().rows(first, len).into_owned(),
        z.generators().rows(first, len).into_owned(),
    )
}

/// Dimensions of the extended model (`states` states, no inputs) and of the parameters.
fn check_closed_loop_data(
    ext: &dyn Model,
    states: usize,
    nx: usize,
    nu: usize,
    rbar: &Zonotope,
    params: &[DMatrix<f64>],
) -> Result<(), ReachError> {
    let l = rbar.num_generators();
    let d = ext.dims();
    if d.states != states || d.inputs != 0 || rbar.dim() != nx {
        return Err(ReachError::Invalid(format!(
            "extended model has {} states and {} inputs; expected {states} and 0",
            d.states, d.inputs
        )));
    }
    if params.is_empty() || params.iter().any(|p| p.shape() != (nu, 1 + l)) {
        return Err(ReachError::Invalid(format!(
            "parameters must be {nu}×{} per substep",
            1 + l
        )));
    }
    Ok(())
}

/// Appends the x-projections of one substep's time-interval sets, starting at `t0`.
fn push_time_interval(
    out: &mut ClosedLoopStep,
    t0: f64,
    dt: f64,
    sets: impl Iterator<Item = Zonotope>,
) {
    for (k, z) in sets.enumerate() {
        out.time_interval
            .push((t0 + k as f64 * dt, t0 + (k + 1) as f64 * dt, z));
    }
}

/// Verified closed-loop sets of one feedback step (thesis sec. 5.2.5.1).
#[derive(Debug, Clone)]
pub struct ClosedLoopStep {
    /// `(t0, t1, X)`: time-interval sets of `x`, times relative to the step start.
    pub time_interval: Vec<(f64, f64, Zonotope)>,
    /// The set of `x` at the end of the step.
    pub end: Zonotope,
    /// The set of inputs applied in every substep (the u-block of the extended set).
    pub inputs: Vec<Zonotope>,
}

/// Closed-loop reachability of one feedback step on the extended state `[x; u; β]`
/// (`ext` = [`crate::dynamics::ModelSpec::extended`] with `l` factors): the initial set
/// `[c + Gβ; p₀[1; β]; β]`; after each substep the u-block is replaced by
/// `c_u + G_u·(β-block)` of the next substep's parameters, which keeps the dependence on the
/// (possibly reduced) factors (5.13). Each substep of length `tc` is split into `reach_steps`
/// conservative-linearization steps under the disturbance set `w`.
#[allow(clippy::too_many_arguments)]
pub fn closed_loop_step(
    ext: &dyn Model,
    nx: usize,
    nu: usize,
    rbar: &Zonotope,
    params: &[DMatrix<f64>],
    w: &InputSet,
    tc: f64,
    reach_steps: usize,
    opts: &LinOptions,
    cancel: &Cancel,
) -> Result<ClosedLoopStep, ReachError> {
    let l = rbar.num_generators();
    check_closed_loop_data(ext, nx + nu + l, nx, nu, rbar, params)?;
    let n_ext = nx + nu + l;
    let u_block = |p: &DMatrix<f64>, c_beta: &DVector<f64>, g_beta: &DMatrix<f64>| {
        let gu = p.columns(1, l);
        (p.column(0) + gu * c_beta, gu * g_beta)
    };
    // Initial extended set.
    let (cu, gu) = u_block(&params[0], &DVector::zeros(l), &DMatrix::identity(l, l));
    let mut center = DVector::zeros(n_ext);
    center.rows_mut(0, nx).copy_from(rbar.center());
    center.rows_mut(nx, nu).copy_from(&cu);
    let mut gens = DMatrix::zeros(n_ext, l);
    gens.view_mut((0, 0), (nx, l)).copy_from(rbar.generators());
    gens.view_mut((nx, 0), (nu, l)).copy_from(&gu);
    gens.view_mut((nx + nu, 0), (l, l))
        .copy_from(&DMatrix::identity(l, l));
    let mut z = Zonotope::new(center, gens)?;
    let step_opts = LinOptions {
        time_step: tc / reach_steps as f64,
        ..*opts
    };
    let mut out = ClosedLoopStep {
        time_interval: Vec::new(),
        end: rbar.clone(),
        inputs: Vec::new(),
    };
    for (j, p) in params.iter().enumerate() {
        if j > 0 {
            // Replace the u-block: u = c_u + G_u β with β the β-block of the current set.
            let c_beta = z.center().rows(nx + nu, l).into_owned();
            let g_beta = z.generators().rows(nx + nu, l).into_owned();
            let (cu, gu) = u_block(p, &c_beta, &g_beta);
            let mut c = z.center().clone();
            c.rows_mut(nx, nu).copy_from(&cu);
            let mut g = z.generators().clone();
            g.rows_mut(nx, nu).copy_from(&gu);
            z = Zonotope::new(c, g)?;
        }
        out.inputs.push(project(&z, nx, nu));
        let (ti, tp) = reach_lin(
            ext,
            &z,
            &InputSet::none(),
            w,
            reach_steps,
            &step_opts,
            |k| {
                if cancel.is_cancelled() {
                    Err(ReachError::Cancelled(k))
                } else {
                    Ok(())
                }
            },
        )?;
        push_time_interval(
            &mut out,
            j as f64 * tc,
            step_opts.time_step,
            ti.iter().map(|s| project(s, 0, nx)),
        );
        z = tp.last().expect("reach_steps ≥ 1").clone();
    }
    out.end = project(&z, 0, nx);
    Ok(out)
}

/// A monomial over PZ factors: `(id, exponent)` pairs.
pub type FactorMonomial = Vec<(u64, u32)>;

/// Replaces the rows `first..first + c.len()` of `pz` by the polynomial
/// `c + Σ_k g_k · Π α_id^e` in the factors named by the terms, dropping every other
/// contribution to those rows (dependent and independent). Factors not yet in `pz` are added.
pub fn replace_rows(
    pz: &PolyZonotope,
    first: usize,
    c: &DVector<f64>,
    terms: &[(FactorMonomial, DVector<f64>)],
) -> Result<PolyZonotope, ReachError> {
    let m = c.len();
    let mut center = pz.center().clone();
    center.rows_mut(first, m).copy_from(c);
    let mut dep = pz.dependent_generators().clone();
    dep.rows_mut(first, m).fill(0.0);
    let mut ind = pz.independent_generators().clone();
    ind.rows_mut(first, m).fill(0.0);
    let mut ids = pz.ids().to_vec();
    for (mono, _) in terms {
        for (id, _) in mono {
            if !ids.contains(id) {
                ids.push(*id);
            }
        }
    }
    let h0 = dep.ncols();
    let mut exps = DMatrix::<u32>::zeros(ids.len(), h0 + terms.len());
    exps.view_mut((0, 0), (pz.ids().len(), h0))
        .copy_from(pz.exponents());
    let mut gens = DMatrix::zeros(pz.dim(), h0 + terms.len());
    gens.columns_mut(0, h0).copy_from(&dep);
    for (k, (mono, g)) in terms.iter().enumerate() {
        if g.len() != m {
            return Err(ReachError::Invalid("law term dimension".into()));
        }
        for (id, e) in mono {
            let row = ids.iter().position(|x| x == id).expect("inserted above");
            exps[(row, h0 + k)] += e;
        }
        gens.view_mut((first, h0 + k), (m, 1)).copy_from(g);
    }
    Ok(PolyZonotope::new(center, gens, ind, exps, ids)?.compact())
}

/// The terms of a law `u(β)` (a [`PolyMap`] in the factors `ids`) for [`replace_rows`]:
/// `(constant, [(monomial, coefficient)])`.
pub fn law_terms(
    law: &PolyMap,
    ids: &[u64],
) -> (DVector<f64>, Vec<(FactorMonomial, DVector<f64>)>) {
    let mut constant = DVector::zeros(law.dim());
    let mut terms = Vec::new();
    for (e, g) in law.terms() {
        let mono: FactorMonomial = e
            .iter()
            .zip(ids)
            .filter(|(p, _)| **p > 0)
            .map(|(p, id)| (*id, *p))
            .collect();
        if mono.is_empty() {
            constant += g;
        } else {
            terms.push((mono, g.clone()));
        }
    }
    (constant, terms)
}

/// The affine law `c_u + G_u β` of `P = [c_u, G_u]` as a polynomial map in `β`.
pub fn affine_law(p: &DMatrix<f64>) -> PolyMap {
    let l = p.ncols() - 1;
    let mut law = PolyMap::constant(p.column(0).into_owned(), l);
    for k in 0..l {
        let mut e = vec![0; l];
        e[k] = 1;
        law.add_term(e, &p.column(1 + k).into_owned());
    }
    law
}

/// Closed-loop reachability of one feedback step with polynomial zonotopes on the extended
/// state `[x; u]` (thesis sec. 5.2.5.2; `ext` = [`crate::dynamics::ModelSpec::extended`]
/// with 0 factors): the initial factors β are PZ factors, so the u-block of every substep is
/// exactly `c_u + G_u β` and the dependence of x on β survives conservative polynomialization.
#[allow(clippy::too_many_arguments)]
pub fn closed_loop_step_poly(
    ext: &dyn Model,
    nx: usize,
    nu: usize,
    rbar: &Zonotope,
    laws: &[PolyMap],
    w: &InputSet,
    tc: f64,
    reach_steps: usize,
    opts: &PolyOptions,
    cancel: &Cancel,
) -> Result<ClosedLoopStep, ReachError> {
    closed_loop_poly(ext, nx, nu, rbar, laws, w, tc, reach_steps, opts, cancel).map(|c| c.step)
}

/// [`closed_loop_step_poly`] with the polynomial zonotopes it computed (x-parts), which keep
/// the dependence on the factors β of `rbar`: what iPGSC anchors its local model on (5.44).
#[derive(Debug, Clone)]
pub struct ClosedLoopPoly {
    pub step: ClosedLoopStep,
    /// Ids of the factors β (one per generator of `rbar`, in order).
    pub beta_ids: Vec<u64>,
    /// `R` at the end of every substep.
    pub substep_ends: Vec<PolyZonotope>,
    /// Time-interval sets, `reach_steps` per substep (times as in `step.time_interval`).
    pub intervals: Vec<PolyZonotope>,
    /// The applied inputs of every substep (PZs in β).
    pub inputs: Vec<PolyZonotope>,
}

/// See [`ClosedLoopPoly`]; any number of substeps (one law each), e.g. an extended horizon.
#[allow(clippy::too_many_arguments)]
pub fn closed_loop_poly(
    ext: &dyn Model,
    nx: usize,
    nu: usize,
    rbar: &Zonotope,
    laws: &[PolyMap],
    w: &InputSet,
    tc: f64,
    reach_steps: usize,
    opts: &PolyOptions,
    cancel: &Cancel,
) -> Result<ClosedLoopPoly, ReachError> {
    let l = rbar.num_generators();
    let d = ext.dims();
    if d.states != nx + nu || d.inputs != 0 || rbar.dim() != nx {
        return Err(ReachError::Invalid(format!(
            "extended model has {} states and {} inputs; expected {} and 0",
            d.states,
            d.inputs,
            nx + nu
        )));
    }
    if laws.is_empty() || laws.iter().any(|p| p.dim() != nu || p.vars() != l) {
        return Err(ReachError::Invalid(format!(
            "laws must map {l} factors to {nu} inputs, one per substep"
        )));
    }
    // [x; u] = [c; c_u] + [G; G_u] β with one dependent factor per generator.
    let mut center = DVector::zeros(nx + nu);
    center.rows_mut(0, nx).copy_from(rbar.center());
    let mut gens = DMatrix::zeros(nx + nu, l);
    gens.view_mut((0, 0), (nx, l)).copy_from(rbar.generators());
    let start = PolyZonotope::from_zonotope(&Zonotope::new(center, gens)?);
    let ids = start.ids().to_vec();
    let mut z = start;
    let step_opts = PolyOptions {
        time_step: tc / reach_steps as f64,
        ..*opts
    };
    let mut out = ClosedLoopStep {
        time_interval: Vec::new(),
        end: rbar.clone(),
        inputs: Vec::new(),
    };
    let mut sets = ClosedLoopPoly {
        step: out.clone(),
        beta_ids: ids.clone(),
        substep_ends: Vec::new(),
        intervals: Vec::new(),
        inputs: Vec::new(),
    };
    for (j, law) in laws.iter().enumerate() {
        let (c, terms) = law_terms(law, &ids);
        z = replace_rows(&z, nx, &c, &terms)?;
        // U is checked on the Prop. 4.4 enclosure of the law over β ∈ [−1, 1]^l.
        let u_pz = replace_rows(
            &PolyZonotope::from_zonotope(&Zonotope::point(DVector::zeros(nu))?),
            0,
            &c,
            &terms,
        )?;
        out.inputs.push(u_pz.to_zonotope());
        sets.inputs.push(u_pz);
        let (ti, tp) = reach_poly(
            ext,
            &z,
            &InputSet::none(),
            w,
            reach_steps,
            &step_opts,
            |k| {
                if cancel.is_cancelled() {
                    Err(ReachError::Cancelled(k))
                } else {
                    Ok(())
                }
            },
        )?;
        push_time_interval(
            &mut out,
            j as f64 * tc,
            step_opts.time_step,
            ti.iter().map(|s| project(&s.to_zonotope(), 0, nx)),
        );
        for s in &ti {
            sets.intervals.push(pz_rows(s, 0, nx)?);
        }
        z = tp.last().expect("reach_steps ≥ 1").clone();
        sets.substep_ends.push(pz_rows(&z, 0, nx)?);
    }
    out.end = project(&z.to_zonotope(), 0, nx);
    sets.step = out;
    Ok(sets)
}

/// Rows `first..first+len` of a PZ.
pub(crate) fn pz_rows(
    pz: &PolyZonotope,
    first: usize,
    len: usize,
) -> Result<PolyZonotope, ReachError> {
    Ok(PolyZonotope::new(
        pz.center().rows(first, len).into_owned(),
        pz.dependent_generators().rows(first, len).into_owned(),
        pz.independent_generators().rows(first, len).into_owned(),
        pz.exponents().clone(),
        pz.ids().to_vec(),
    )?
    .compact())
}

/// `min_r (d_r − ρ_Z(C_r))`: how far the zonotope lies inside the H-polytope (negative: by how
/// much it violates it). Exact (Prop. 4.6).
pub fn containment_margin(z: &Zonotope, hp: &HPolytope) -> f64 {
    let mut margin = f64::INFINITY;
    for r in 0..hp.num_constraints() {
        let a = hp.a().row(r);
        let rho = (a * z.center())[0] + (a * z.generators()).abs().sum();
        margin = margin.min(hp.b()[r] - rho);
    }
    margin
}

/// Options of GSC with their defaults (spec §4, §9.3).
#[derive(Debug, Clone, PartialEq)]
pub struct GscOptions {
    /// Extended horizon h in feedback steps (default 1, AROC's `extHorizon.active = false`;
    /// `h = m_s` with ϑ = e_h is the direct approximation of (5.1a), but plans through large
    /// intermediate sets that the nonlinear closed loop then cannot follow: on the thesis' Van
    /// der Pol benchmark h = 2 gives csize 2.88 against 1.52 for h = 1).
    pub horizon: Option<usize>,
    /// Weights ϑ of the h targets; default e_h.
    pub weights: Option<Vec<f64>>,
    /// ζ of (5.1a); the thesis uses 0.
    pub zeta: f64,
    /// Penalty on the slacks of Ũ, X̃, X̃f rows in the LP.
    pub sigma: f64,
    /// Adapted constraint sets X̃, X̃f used inside the LP (the thesis' user-tuned sets).
    pub adapted_state_set: Option<HPolytope>,
    pub adapted_final_set: Option<HPolytope>,
    /// Reference-trajectory weights (diagonals of Q_ref, R_ref).
    pub q_ref: Option<Vec<f64>>,
    pub r_ref: Option<Vec<f64>>,
    /// Reachability steps per substep in the closed-loop verification.
    pub reach_steps_per_substep: usize,
    /// Closed-loop verification: polynomial zonotopes on `[x; u]` (default; sec. 5.2.5.2) or
    /// zonotopes on `[x; u; β]` with conservative linearization (sec. 5.2.5.1), which is far
    /// more conservative on large sets (its Lagrange remainder scales with the set's size).
    pub closed_loop: ClosedLoopMethod,
    pub reach: LinOptions,
    pub poly: PolyOptions,
    pub lp: ConicSettings,
    pub nlp: NlpSettings,
}

impl Default for GscOptions {
    fn default() -> Self {
        GscOptions {
            horizon: None,
            weights: None,
            zeta: 0.0,
            sigma: 1e3,
            adapted_state_set: None,
            adapted_final_set: None,
            q_ref: None,
            r_ref: None,
            // AROC's default is 10; 20 halves the Van der Pol csize gap (1.52 → 1.21).
            reach_steps_per_substep: 20,
            closed_loop: ClosedLoopMethod::Poly,
            poly: PolyOptions {
                time_step: 0.0,
                taylor_terms: 20,
                remainder: crate::reach::linear::Remainder::Elementwise,
                zonotope_order: 30,
                intermediate_order: 20,
                error_order: 10,
                reduction: ReductionMethod::Girard,
                enlargement: 1.1,
                max_error_iterations: 100,
            },
            reach: LinOptions {
                time_step: 0.0,
                taylor_terms: 20,
                remainder: crate::reach::linear::Remainder::Elementwise,
                zonotope_order: 30,
                reduction: ReductionMethod::Girard,
                enlargement: 1.1,
                max_error_iterations: 100,
            },
            lp: ConicSettings::default(),
            nlp: NlpSettings::default(),
        }
    }
}

/// How the closed loop is verified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClosedLoopMethod {
    Lin,
    Poly,
}

/// A reach-avoid problem for GSC.
#[derive(Debug, Clone)]
pub struct GscProblem {
    pub model: ModelSpec,
    pub initial_set: Zonotope,
    pub input_set: HPolytope,
    pub disturbance_set: Option<Zonotope>,
    pub target: DVector<f64>,
    pub time_horizon: f64,
    /// m_s, feedback steps.
    pub steps: usize,
    /// m_c, piecewise-constant inputs per step.
    pub substeps: usize,
}

/// The synthesized controller with its verified closed-loop sets.
#[derive(Debug, Clone)]
pub struct GscResult {
    pub reference: ReferenceTrajectory,
    /// Per feedback step: the parallelotope `R̄(i) = ⟨c, G⟩` whose factors the law uses.
    pub parallelotopes: Vec<Zonotope>,
    /// Per feedback step and substep: `P^{(i,j)} = [c_u, G_u]`.
    pub parameters: Vec<Vec<DMatrix<f64>>>,
    /// Verified closed loop, in global time.
    pub time_interval_sets: Vec<(f64, f64, Zonotope)>,
    /// `R(i t_s)`, i = 1 … m_s.
    pub step_end_sets: Vec<Zonotope>,
    /// Applied input sets per feedback step and substep.
    pub input_sets: Vec<Vec<Zonotope>>,
    /// Smallest input margin over all substeps (`d_U − ρ`; negative = violated).
    pub input_margin: f64,
    /// LP objective and largest slack per feedback step.
    pub lp_objectives: Vec<f64>,
    pub lp_max_slacks: Vec<f64>,
    /// csize of the final set (5.37).
    pub csize: f64,
    /// Wall time per phase: reference trajectory, LPs, closed-loop reachability (seconds).
    pub seconds_reference: f64,
    pub seconds_lp: f64,
    pub seconds_reach: f64,
    /// Clarabel iterations per LP and NLP iterations of the reference trajectory.
    pub lp_iterations: Vec<u32>,
    /// The law's monomials and input scaling: `u = c_Ū + G_Ū P^{(i,j)} β^E` (GSC: `E = [0, I]`,
    /// `Ū = ⟨0, I⟩`, so `P = [c_u, G_u]`).
    pub template: Template,
    /// PGSC: the controller NLP of every feedback step (empty for GSC).
    pub optimizations: Vec<StepOptimization>,
    pub seconds_param_reach: f64,
    pub seconds_nlp: f64,
}

impl GscResult {
    /// An empty result for the law `template`.
    pub(crate) fn new(reference: ReferenceTrajectory, template: Template) -> GscResult {
        GscResult {
            reference,
            parallelotopes: Vec::new(),
            parameters: Vec::new(),
            time_interval_sets: Vec::new(),
            step_end_sets: Vec::new(),
            input_sets: Vec::new(),
            input_margin: f64::INFINITY,
            lp_objectives: Vec::new(),
            lp_max_slacks: Vec::new(),
            csize: f64::NAN,
            seconds_reference: 0.0,
            seconds_lp: 0.0,
            seconds_reach: 0.0,
            lp_iterations: Vec::new(),
            template,
            optimizations: Vec::new(),
            seconds_param_reach: 0.0,
            seconds_nlp: 0.0,
        }
    }

    /// Appends a verified feedback step starting at `t0` (global time); returns its end set.
    pub(crate) fn record_step(
        &mut self,
        t0: f64,
        input_set: &HPolytope,
        parallelotope: Zonotope,
        params: Vec<DMatrix<f64>>,
        cl: ClosedLoopStep,
    ) -> Zonotope {
        for (a, b, z) in cl.time_interval {
            self.time_interval_sets.push((t0 + a, t0 + b, z));
        }
        for u in &cl.inputs {
            self.input_margin = self.input_margin.min(containment_margin(u, input_set));
        }
        self.input_sets.push(cl.inputs);
        self.parallelotopes.push(parallelotope);
        self.parameters.push(params);
        self.step_end_sets.push(cl.end.clone());
        cl.end
    }

    /// The online law (spec §11.3): `β = G⁻¹(x_step − c)` for the parallelotope of feedback
    /// step `step`, then `u = c_Ū + G_Ū P^{(step, substep)} β^E`.
    pub fn control(
        &self,
        step: usize,
        substep: usize,
        x_step: &DVector<f64>,
    ) -> Result<DVector<f64>, String> {
        let par = self
            .parallelotopes
            .get(step)
            .ok_or_else(|| format!("feedback step {step} out of range"))?;
        let p = self
            .parameters
            .get(step)
            .and_then(|s| s.get(substep))
            .ok_or_else(|| format!("substep {substep} out of range"))?;
        if x_step.len() != par.dim() {
            return Err(format!("x_step needs {} entries", par.dim()));
        }
        let beta = par
            .generators()
            .clone()
            .lu()
            .solve(&(x_step - par.center()))
            .ok_or("degenerate parallelotope")?;
        Ok(self.template.law(p).eval(beta.as_slice()))
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GscError {
    #[error("invalid problem: {0}")]
    Invalid(String),
    #[error("reference trajectory: {0}")]
    Reference(#[from] ReferenceError),
    #[error("controller LP of feedback step {step}: {source}")]
    Lp { step: usize, source: OptimError },
    #[error("closed-loop reachability of feedback step {step}: {source}")]
    Reach { step: usize, source: ReachError },
    #[error("cancelled in feedback step {step}")]
    Cancelled { step: usize },
}

impl GscError {
    /// `Reach(Cancelled)` is a cancellation too.
    pub(crate) fn from_reach(step: usize, source: ReachError) -> GscError {
        match source {
            ReachError::Cancelled(_) => GscError::Cancelled { step },
            source => GscError::Reach { step, source },
        }
    }
}

/// csize (5.37): `‖c − x_f‖₁ + Σ|G_ij|`.
pub fn csize(z: &Zonotope, target: &DVector<f64>) -> f64 {
    (z.center() - target).abs().sum() + z.generators().abs().sum()
}

/// Validated problem data shared by GSC and PGSC.
pub(crate) struct Setup {
    pub model: ExprModel,
    /// [`ModelSpec::extended`] with the requested number of factors.
    pub ext: ExprModel,
    pub nx: usize,
    pub nu: usize,
    pub w: InputSet,
    /// `t_c`, `t_s`, `m_s·m_c`.
    pub tc: f64,
    pub ts: f64,
    pub n_total: usize,
    input_box: (DVector<f64>, DVector<f64>),
    q_ref: DMatrix<f64>,
    r_ref: DMatrix<f64>,
}

impl Setup {
    pub fn new(p: &GscProblem, o: &GscOptions, factors: usize) -> Result<Setup, GscError> {
        let model = ExprModel::from_spec(p.model.clone())
            .map_err(|e| GscError::Invalid(format!("model: {e}")))?;
        let d = model.dims();
        let (nx, nu) = (d.states, d.inputs);
        let bad = |s: String| Err(GscError::Invalid(s));
        if p.initial_set.dim() != nx || p.target.len() != nx {
            return bad(format!("initial_set and target need dimension {nx}"));
        }
        if p.input_set.dim() != nu {
            return bad(format!("input_set needs dimension {nu}"));
        }
        if p.steps == 0 || p.substeps == 0 || p.steps * p.substeps > 10_000 {
            return bad("steps and substeps must be ≥ 1 (at most 10000 substeps)".into());
        }
        if !(p.time_horizon > 0.0 && p.time_horizon.is_finite()) {
            return bad("time_horizon must be positive".into());
        }
        if o.reach_steps_per_substep == 0 {
            return bad("reach_steps_per_substep must be ≥ 1".into());
        }
        let w = match &p.disturbance_set {
            Some(z) if z.dim() == d.disturbances => InputSet::from_zonotope(z),
            Some(z) => {
                return bad(format!(
                    "disturbance_set has dimension {} ≠ {}",
                    z.dim(),
                    d.disturbances
                ));
            }
            None => InputSet {
                center: DVector::zeros(d.disturbances),
                generators: DMatrix::zeros(d.disturbances, 0),
            },
        };
        let n_total = p.steps * p.substeps;
        let tc = p.time_horizon / n_total as f64;
        let input_box = p
            .input_set
            .interval_hull()
            .map_err(|e| GscError::Invalid(format!("input_set: {e}")))?;
        let diag =
            |v: &Option<Vec<f64>>, n: usize, default: f64| -> Result<DMatrix<f64>, GscError> {
                match v {
                    Some(v) if v.len() == n => {
                        Ok(DMatrix::from_diagonal(&DVector::from_column_slice(v)))
                    }
                    Some(_) => Err(GscError::Invalid(format!(
                        "reference weights need {n} entries"
                    ))),
                    None => Ok(DMatrix::identity(n, n) * default),
                }
            };
        let ext = ExprModel::from_spec(
            p.model
                .extended(factors)
                .map_err(|e| GscError::Invalid(format!("model: {e}")))?,
        )
        .map_err(|e| GscError::Invalid(format!("model: {e}")))?;
        Ok(Setup {
            model,
            ext,
            nx,
            nu,
            w,
            tc,
            ts: tc * p.substeps as f64,
            n_total,
            input_box: (input_box.lower().clone(), input_box.upper().clone()),
            q_ref: diag(&o.q_ref, nx, 100.0)?,
            r_ref: diag(&o.r_ref, nu, 0.01)?,
        })
    }

    /// The reference trajectory (5.2) from `x0` over the last `intervals` substeps.
    pub fn reference(
        &self,
        p: &GscProblem,
        o: &GscOptions,
        x0: &DVector<f64>,
        intervals: usize,
        initial_inputs: Option<Vec<DVector<f64>>>,
    ) -> Result<ReferenceTrajectory, GscError> {
        Ok(reference_trajectory(
            &self.model,
            &ReferenceProblem {
                x0: x0.clone(),
                target: p.target.clone(),
                horizon: self.tc * intervals as f64,
                intervals,
                input_box: Some(self.input_box.clone()),
                input_polytope: Some(p.input_set.clone()),
                state_constraints: None,
                checkpoints: 0,
                q: self.q_ref.clone(),
                r: self.r_ref.clone(),
                initial_inputs,
            },
            &o.nlp,
        )?)
    }

    /// Linearized, discretized dynamics (5.5) of the substeps of a reference.
    pub fn linearize(
        &self,
        reference: &ReferenceTrajectory,
        count: usize,
    ) -> Result<Vec<DiscreteAffine>, GscError> {
        (0..count)
            .map(|k| {
                let xb = (&reference.states[k] + &reference.states[k + 1]) * 0.5;
                linearize_discretize(&self.model, &xb, &reference.inputs[k], self.tc)
            })
            .collect::<Result<_, _>>()
            .map_err(GscError::Invalid)
    }

    /// ϑ for a horizon of `h` steps.
    pub fn weights(o: &GscOptions, h: usize) -> Result<Vec<f64>, GscError> {
        match &o.weights {
            Some(wv) if wv.len() >= h => Ok(wv[..h].to_vec()),
            Some(_) => Err(GscError::Invalid(format!(
                "options.weights needs at least {h} entries"
            ))),
            None => Ok((0..h).map(|k| if k + 1 == h { 1.0 } else { 0.0 }).collect()),
        }
    }
}

/// Runs GSC (Alg. 1).
pub fn gsc(p: &GscProblem, o: &GscOptions) -> Result<GscResult, GscError> {
    no_hooks(|h| gsc_with(p, o, h))
}

/// [`gsc`] with progress reports and cancellation (checked between feedback steps and
/// reachability steps).
pub fn gsc_with(p: &GscProblem, o: &GscOptions, hooks: Hooks) -> Result<GscResult, GscError> {
    let factors = match o.closed_loop {
        ClosedLoopMethod::Lin => p.initial_set.dim(),
        ClosedLoopMethod::Poly => 0,
    };
    let clock = std::time::Instant::now();
    let setup = Setup::new(p, o, factors)?;
    let (nx, nu, tc, ts, n_total) = (setup.nx, setup.nu, setup.tc, setup.ts, setup.n_total);
    let (ext, w) = (&setup.ext, &setup.w);
    hooks.report("reference", 0, p.steps);
    let reference = setup.reference(p, o, p.initial_set.center(), n_total, None)?;
    let lin = setup.linearize(&reference, n_total)?;
    let seconds_reference = clock.elapsed().as_secs_f64();
    let (mut seconds_lp, mut seconds_reach) = (0.0, 0.0);
    let mut rbar = p.initial_set.clone();
    let mut out = GscResult::new(
        reference,
        Template {
            exponents: template_exponents(nx, 1),
            input_center: DVector::zeros(nu),
            input_generators: DMatrix::identity(nu, nu),
        },
    );
    out.seconds_reference = seconds_reference;
    for i in 0..p.steps {
        if hooks.cancel.is_cancelled() {
            return Err(GscError::Cancelled { step: i });
        }
        hooks.report("optimization", i, p.steps);
        rbar = step_parallelotope(&rbar).map_err(|e| GscError::Reach {
            step: i,
            source: e.into(),
        })?;
        let h = o.horizon.unwrap_or(1).min(p.steps - i).max(1);
        let weights = Setup::weights(o, h)?;
        let targets: Vec<DVector<f64>> = (1..=h)
            .map(|k| out.reference.states[(i + k) * p.substeps].clone())
            .collect();
        let clock = std::time::Instant::now();
        let lp = solve_gsc_lp(&GscLp {
            steps: &lin[i * p.substeps..(i + h) * p.substeps],
            substeps: p.substeps,
            center: rbar.center(),
            generators: rbar.generators(),
            targets: &targets,
            weights: &weights,
            zeta: o.zeta,
            input_set: &p.input_set,
            state_set: o.adapted_state_set.as_ref(),
            final_set: o.adapted_final_set.as_ref(),
            sigma: o.sigma,
            settings: &o.lp,
        })
        .map_err(|source| GscError::Lp { step: i, source })?;
        let params: Vec<DMatrix<f64>> = lp.parameters[..p.substeps].to_vec();
        seconds_lp += clock.elapsed().as_secs_f64();
        hooks.report("closed_loop", i, p.steps);
        let clock = std::time::Instant::now();
        let cl = match o.closed_loop {
            ClosedLoopMethod::Lin => closed_loop_step(
                ext,
                nx,
                nu,
                &rbar,
                &params,
                w,
                tc,
                o.reach_steps_per_substep,
                &o.reach,
                hooks.cancel,
            ),
            ClosedLoopMethod::Poly => closed_loop_step_poly(
                ext,
                nx,
                nu,
                &rbar,
                &params.iter().map(affine_law).collect::<Vec<_>>(),
                w,
                tc,
                o.reach_steps_per_substep,
                &o.poly,
                hooks.cancel,
            ),
        }
        .map_err(|source| GscError::from_reach(i, source))?;
        seconds_reach += clock.elapsed().as_secs_f64();
        out.lp_iterations.push(lp.iterations);
        out.lp_objectives.push(lp.objective);
        out.lp_max_slacks.push(lp.max_slack);
        rbar = out.record_step(i as f64 * ts, &p.input_set, rbar, params, cl);
    }
    out.seconds_lp = seconds_lp;
    out.seconds_reach = seconds_reach;
    out.csize = csize(out.step_end_sets.last().expect("steps ≥ 1"), &p.target);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::ModelRef;
    use crate::sets::IntervalBox;

    fn double_integrator() -> Box<dyn Model> {
        let r: ModelRef = serde_json::from_str("\"double_integrator\"").unwrap();
        Box::new(r.compile().unwrap())
    }

    #[test]
    fn linear_model_discretizes_exactly() {
        let m = double_integrator();
        let t = 0.3;
        let d = linearize_discretize(
            m.as_ref(),
            &DVector::from_vec(vec![0.4, -1.0]),
            &DVector::from_vec(vec![0.7]),
            t,
        )
        .unwrap();
        assert!((d.a - DMatrix::from_row_slice(2, 2, &[1.0, t, 0.0, 1.0])).amax() < 1e-15);
        assert!((d.b - DMatrix::from_row_slice(2, 1, &[t * t / 2.0, t])).amax() < 1e-15);
        assert!(d.c.amax() < 1e-15);
    }

    /// On a linear system the parameterized set of (5.6) is exact: applying the LP's law from
    /// any initial state lands on c̃ + G̃β; the input bounds hold for every β; the final set is
    /// pulled to the target.
    #[test]
    fn lp_on_the_double_integrator_is_exact_and_respects_the_input_bound() {
        let m = double_integrator();
        let (mc, tf) = (4, 2.0);
        let tc = tf / mc as f64;
        let steps: Vec<DiscreteAffine> = (0..mc)
            .map(|_| {
                linearize_discretize(m.as_ref(), &DVector::zeros(2), &DVector::zeros(1), tc)
                    .unwrap()
            })
            .collect();
        let c0 = DVector::from_vec(vec![0.0, 0.0]);
        let g0 = DMatrix::from_row_slice(2, 2, &[0.1, 0.0, 0.0, 0.1]);
        let target = [DVector::from_vec(vec![1.0, 0.0])];
        let u_set = HPolytope::from_box(
            &IntervalBox::new(DVector::from_vec(vec![-2.0]), DVector::from_vec(vec![2.0])).unwrap(),
        );
        let settings = ConicSettings::default();
        let sol = solve_gsc_lp(&GscLp {
            steps: &steps,
            substeps: mc,
            center: &c0,
            generators: &g0,
            targets: &target,
            weights: &[1.0],
            zeta: 0.0,
            input_set: &u_set,
            state_set: None,
            final_set: None,
            sigma: 1e3,
            settings: &settings,
        })
        .unwrap();
        assert!(sol.max_slack < 1e-8);
        for p in &sol.parameters {
            let bound = p[(0, 0)].abs() + p[(0, 1)].abs() + p[(0, 2)].abs();
            assert!(bound <= 2.0 + 1e-7, "input capacity {bound}");
        }
        // The centre reaches the target (double integrator: controllable in 4 substeps).
        assert!((&sol.centers[mc] - &target[0]).amax() < 1e-6);
        // Exactness of the parameterized set: propagate corners with the law.
        for beta in [[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-0.3, 0.6]] {
            let b = DVector::from_vec(beta.to_vec());
            let mut x = &c0 + &g0 * &b;
            for (k, st) in steps.iter().enumerate() {
                let p = &sol.parameters[k];
                let u = p.column(0) + p.columns(1, 2) * &b;
                x = &st.c + &st.a * x + &st.b * u;
                let pred = &sol.centers[k + 1] + &sol.generators[k + 1] * &b;
                assert!((&x - pred).amax() < 1e-9);
            }
        }
        // Objective = ‖c̃ − x_f‖₁ + ‖G̃‖₁ at the end.
        let want = (&sol.centers[mc] - &target[0]).abs().sum() + sol.generators[mc].abs().sum();
        assert!((sol.objective - want).abs() < 1e-6 * (1.0 + want));
    }

    /// A final set too small to reach is reported through the slack, not an infeasible LP.
    #[test]
    fn unreachable_final_set_shows_as_slack() {
        let m = double_integrator();
        let tc = 0.25;
        let steps: Vec<DiscreteAffine> = (0..2)
            .map(|_| {
                linearize_discretize(m.as_ref(), &DVector::zeros(2), &DVector::zeros(1), tc)
                    .unwrap()
            })
            .collect();
        let c0 = DVector::from_vec(vec![0.0, 0.0]);
        let g0 = DMatrix::from_row_slice(2, 2, &[0.1, 0.0, 0.0, 0.1]);
        let target = [DVector::from_vec(vec![5.0, 0.0])];
        let u_set = HPolytope::from_box(
            &IntervalBox::new(DVector::from_vec(vec![-1.0]), DVector::from_vec(vec![1.0])).unwrap(),
        );
        // X̃f: x1 ≥ 4.9, out of reach in 0.5 s with |u| ≤ 1.
        let xf = HPolytope::from_rows(1, 2, &[-1.0, 0.0], &[-4.9]).unwrap();
        let settings = ConicSettings::default();
        let sol = solve_gsc_lp(&GscLp {
            steps: &steps,
            substeps: 2,
            center: &c0,
            generators: &g0,
            targets: &target,
            weights: &[1.0],
            zeta: 0.0,
            input_set: &u_set,
            state_set: None,
            final_set: Some(&xf),
            sigma: 1e3,
            settings: &settings,
        })
        .unwrap();
        // The best reachable x1 with |u| ≤ 1 from 0 (plus the 0.1 spread) is 0.125; the slack
        // measures the violation of x1 ≥ 4.9 by the worst corner.
        assert!(sol.max_slack > 4.0, "slack {}", sol.max_slack);
    }
}
