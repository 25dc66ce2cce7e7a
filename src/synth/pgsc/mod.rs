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

use crate::reach::ReachError;
use nalgebra::DMatrix;

use crate::synth::core::closed_loop::{StepLoop, closed_loop_step_poly};
use crate::synth::core::controller_nlp::{NlpData, PgscOptions, PgscStep, pgsc_step};
use crate::synth::core::polynomial::{MAX_TEMPLATE_PARAMETERS, template_size};
use crate::synth::core::problem::{AlgorithmError, ControlProblem, csize};
use crate::synth::core::result::GeneratorSpaceResult;
use crate::synth::core::template_steps::TemplateRun;
use crate::synth::hooks::{Hooks, no_hooks};

/// Runs PGSC (Alg. 2).
pub fn pgsc(p: &ControlProblem, o: &PgscOptions) -> Result<GeneratorSpaceResult, AlgorithmError> {
    no_hooks(|h| pgsc_with(p, o, h))
}

/// [`pgsc`] with progress reports and cancellation (checked between phases, NLP iterations
/// and reachability steps).
pub fn pgsc_with(
    p: &ControlProblem,
    o: &PgscOptions,
    hooks: Hooks,
) -> Result<GeneratorSpaceResult, AlgorithmError> {
    let g = &o.gsc;
    let bad = |s: &str| Err(AlgorithmError::Invalid(s.into()));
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
        return Err(AlgorithmError::Invalid(format!(
            "{count} template parameters (n_u·C(κ+n_x, n_x)·m_c·h) exceed {MAX_TEMPLATE_PARAMETERS}; lower controller_order, substeps or horizon"
        )));
    }
    let mut run = TemplateRun::start(p, o, hooks)?;
    let (nx, nu, tc, ts) = (run.setup.nx, run.setup.nu, run.setup.tc, run.setup.ts);
    let mut start = p.initial_set.clone();
    for i in 0..p.steps {
        let reach_err = |source: ReachError| AlgorithmError::from_reach(i, source);
        let st = run.begin_step(p, g, i, &start, hooks)?;
        // GSC initial guess (spec §5.6).
        let p0 = run.gsc_guess(p, g, i, &st, hooks)?;
        // Parameterized reachable set and the NLP.
        let (p_opt, report, secs_param, secs_nlp) = pgsc_step(
            &PgscStep {
                setup: &run.setup,
                options: o,
                template: &run.template,
                parallelotope: &st.rbar,
                reference_states: &run.reference.states[..st.h * p.substeps],
                reference_inputs: &run.reference.inputs[..st.h * p.substeps],
                degree: run.degree,
                data: NlpData {
                    targets: &st.targets,
                    weights: &st.weights,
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
        run.out.seconds_param_reach += secs_param;
        run.out.seconds_nlp += secs_nlp;
        run.out.optimizations.push(report);
        let a = run.template.len();
        let params: Vec<DMatrix<f64>> = (0..p.substeps)
            .map(|j| DMatrix::from_row_slice(nu, a, &p_opt[j * nu * a..(j + 1) * nu * a]))
            .collect();
        let laws: Vec<_> = params.iter().map(|pm| run.template.law(pm)).collect();
        hooks.report("closed_loop", i, p.steps);
        let clock = std::time::Instant::now();
        let step = StepLoop {
            ext: &run.setup.ext,
            nx,
            nu,
            rbar: &st.rbar,
            w: &run.setup.w,
            tc,
            reach_steps: g.reach_steps_per_substep,
        };
        let cl = closed_loop_step_poly(&step, &laws, &g.poly, hooks.cancel).map_err(reach_err)?;
        run.out.seconds_reach += clock.elapsed().as_secs_f64();
        start = run
            .out
            .record_step(i as f64 * ts, &p.input_set, st.rbar, params, cl);
    }
    let mut out = run.out;
    out.csize = csize(out.step_end_sets.last().expect("steps ≥ 1"), &p.target);
    Ok(out)
}
