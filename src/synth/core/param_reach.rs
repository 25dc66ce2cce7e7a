//! The parameterized reachable set `D(t, P)` (thesis (5.22)–(5.25)): the dependency-preserving
//! part of conservative polynomialization along a reference, with the controller parameters as
//! PZ factors; and the anchored model set `R̃ = R ⊕ₑ D(M) ⊕ₑ (−D(0))` (5.44) of iPGSC and iPROC.
//!
//! `D` keeps only dependent terms of total degree ≤ `param_degree` in the factors (β, P and the
//! λ of time-interval hulls); higher terms and all independent (error) parts are dropped. `D`
//! only shapes the optimization; soundness comes from the closed-loop verification. The
//! quadratic term of polynomialization is evaluated on `D` reduced to `param_error_order`
//! (Girard) and split at the mid-step drift, as in [`crate::reach::poly`].

use crate::dynamics::{IntegratorSettings, Model, PiecewiseConstant, simulate};
use crate::reach::ReachError;
use crate::sets::polyzonotope::fresh_ids;
use crate::sets::{PolyZonotope, Zonotope};
use nalgebra::{DMatrix, DVector};

use crate::synth::core::closed_loop::{FactorMonomial, pz_rows, replace_rows};
use crate::synth::core::polynomial::{ParamZonotope, Template, enclose_over_factors};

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

/// `R̃ = R ⊕ₑ D(M) ⊕ₑ (−D(0))` (5.44) enclosed over the factors `M` (Prop. 4.4).
pub(crate) fn anchored(
    r: &PolyZonotope,
    r_beta: &[u64],
    d: &PolyZonotope,
    d_beta: &[u64],
    m_ids: &[u64],
) -> Result<ParamZonotope, ReachError> {
    let renamed = r.rename_ids(r_beta, d_beta)?;
    let zero: Vec<(u64, f64)> = m_ids
        .iter()
        .filter(|id| d.ids().contains(id))
        .map(|&id| (id, 0.0))
        .collect();
    let d0 = d.resolve(&zero)?;
    let minus = -DMatrix::<f64>::identity(d.dim(), d.dim());
    let tilde = renamed.exact_sum(&d.exact_sum(&d0.linear_map(&minus)?)?)?;
    Ok(enclose_over_factors(&tilde, m_ids))
}
