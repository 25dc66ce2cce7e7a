//! Generator-space control, GSC (thesis sec. 5.2, Alg. 1; spec §4): per feedback step, a
//! controller affine in the normalized factors `β` of the current parallelotope enclosure,
//! `ū(β, P) = P [1; β]`, chosen by the LP (5.12) on the linearized, discretized dynamics along
//! the reference trajectory over an extended horizon of `h` feedback steps, then verified by
//! closed-loop reachability of the extended state `[x; u; β]` (sec. 5.2.5.1) under `W`.
//!
//! Deviations (all \[ours\] in the spec): the LP's constraint rows for `Ũ`, `X̃`, `X̃f` are soft
//! with a penalty σ on non-negative slacks (the thesis LP is hard and can be infeasible), and
//! `R̄` is reduced to a parallelotope by Girard's method (spec A-15) so that `β = G⁻¹(x − c)`.

use nalgebra::{DMatrix, DVector};

use crate::synth::core::closed_loop::{
    StepLoop, affine_law, closed_loop_step, closed_loop_step_poly,
};
use crate::synth::core::discretize::step_parallelotope;
use crate::synth::core::generator_lp::{GscLp, solve_gsc_lp};
use crate::synth::core::polynomial::{Template, template_exponents};
use crate::synth::core::problem::{
    AlgorithmError, ClosedLoopMethod, CommonOptions, ControlProblem, Setup, csize,
};
use crate::synth::core::result::GeneratorSpaceResult;
use crate::synth::hooks::{Hooks, no_hooks};

/// Runs GSC (Alg. 1).
pub fn gsc(p: &ControlProblem, o: &CommonOptions) -> Result<GeneratorSpaceResult, AlgorithmError> {
    no_hooks(|h| gsc_with(p, o, h))
}

/// [`gsc`] with progress reports and cancellation (checked between feedback steps and
/// reachability steps).
pub fn gsc_with(
    p: &ControlProblem,
    o: &CommonOptions,
    hooks: Hooks,
) -> Result<GeneratorSpaceResult, AlgorithmError> {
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
    let mut out = GeneratorSpaceResult::new(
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
            return Err(AlgorithmError::Cancelled { step: i });
        }
        hooks.report("optimization", i, p.steps);
        rbar = step_parallelotope(&rbar).map_err(|e| AlgorithmError::Reach {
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
        .map_err(|source| AlgorithmError::Lp { step: i, source })?;
        let params: Vec<DMatrix<f64>> = lp.parameters[..p.substeps].to_vec();
        seconds_lp += clock.elapsed().as_secs_f64();
        hooks.report("closed_loop", i, p.steps);
        let clock = std::time::Instant::now();
        let step = StepLoop {
            ext,
            nx,
            nu,
            rbar: &rbar,
            w,
            tc,
            reach_steps: o.reach_steps_per_substep,
        };
        let cl = match o.closed_loop {
            ClosedLoopMethod::Lin => closed_loop_step(&step, &params, &o.reach, hooks.cancel),
            ClosedLoopMethod::Poly => closed_loop_step_poly(
                &step,
                &params.iter().map(affine_law).collect::<Vec<_>>(),
                &o.poly,
                hooks.cancel,
            ),
        }
        .map_err(|source| AlgorithmError::from_reach(i, source))?;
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
