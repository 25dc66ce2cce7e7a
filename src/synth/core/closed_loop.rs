//! Verified closed loops of generator-space laws (thesis sec. 5.2.5): the extended state
//! `[x; u; β]` with conservative linearization (sec. 5.2.5.1) and `[x; u]` with polynomial
//! zonotopes (sec. 5.2.5.2), the law's monomials, and containment margins.

use crate::dynamics::Model;
use crate::reach::ReachError;
use crate::reach::lin::{InputSet, LinOptions, reach_lin};
use crate::reach::poly::{PolyOptions, reach_poly};
use crate::sets::{HPolytope, PolyZonotope, Zonotope};
use nalgebra::{DMatrix, DVector};

use crate::synth::core::polynomial::PolyMap;
use crate::synth::hooks::Cancel;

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

/// The closed loop of one feedback step that every generator-space law runs on: the
/// extended model `ext` ([`crate::dynamics::ModelSpec::extended`]) of `nx` states and `nu`
/// inputs, the step's parallelotope `rbar` whose factors β the law uses, the disturbance set
/// `w`, and substeps of length `tc`, each split into `reach_steps` reachability steps.
#[derive(Clone, Copy)]
pub struct StepLoop<'a> {
    pub ext: &'a dyn Model,
    pub nx: usize,
    pub nu: usize,
    pub rbar: &'a Zonotope,
    pub w: &'a InputSet,
    pub tc: f64,
    pub reach_steps: usize,
}

/// Closed-loop reachability of one feedback step on the extended state `[x; u; β]`
/// (`ext` = [`crate::dynamics::ModelSpec::extended`] with `l` factors): the initial set
/// `[c + Gβ; p₀[1; β]; β]`; after each substep the u-block is replaced by
/// `c_u + G_u·(β-block)` of the next substep's parameters, which keeps the dependence on the
/// (possibly reduced) factors (5.13). Each substep of length `tc` is split into `reach_steps`
/// conservative-linearization steps under the disturbance set `w`.
pub fn closed_loop_step(
    step: &StepLoop,
    params: &[DMatrix<f64>],
    opts: &LinOptions,
    cancel: &Cancel,
) -> Result<ClosedLoopStep, ReachError> {
    let StepLoop {
        ext,
        nx,
        nu,
        rbar,
        w,
        tc,
        reach_steps,
    } = *step;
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
            cancel,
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
pub fn closed_loop_step_poly(
    step: &StepLoop,
    laws: &[PolyMap],
    opts: &PolyOptions,
    cancel: &Cancel,
) -> Result<ClosedLoopStep, ReachError> {
    closed_loop_poly(step, laws, opts, cancel).map(|c| c.step)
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
pub fn closed_loop_poly(
    step: &StepLoop,
    laws: &[PolyMap],
    opts: &PolyOptions,
    cancel: &Cancel,
) -> Result<ClosedLoopPoly, ReachError> {
    let StepLoop {
        ext,
        nx,
        nu,
        rbar,
        w,
        tc,
        reach_steps,
    } = *step;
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
            cancel,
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
