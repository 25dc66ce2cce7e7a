//! The controller document built from an algorithm's result.

use crate::dynamics::IntegratorSettings;
use crate::reach::TimedSet;
use crate::sets::{HPolytope, Set, Zonotope};
use crate::synth::core::closed_loop::containment_margin;
use crate::synth::core::result::GeneratorSpaceResult;
use crate::synth::feedback::FeedbackResult;
use nalgebra::DMatrix;

use super::document::{
    CONTROLLER_FORMAT, CONTROLLER_FORMAT_VERSION, Checks, ContinuousFeedback, ControllerData,
    ControllerDocument, FeedbackStep, InputScaling, Metrics,
};
use super::format::{SynthAlgorithm, SynthesisProblem, default_sigma};
use super::options::DEFAULT_INPUT_TIGHTENING;

fn timed(t: Vec<f64>, z: &Zonotope) -> TimedSet {
    TimedSet {
        t,
        set: Set::Zonotope(z.clone()),
        interval_hull: Set::Interval(z.interval_hull()),
    }
}

pub(crate) fn document(
    p: &SynthesisProblem,
    r: &GeneratorSpaceResult,
    u: &HPolytope,
    x_set: Option<&HPolytope>,
    xf_set: Option<&HPolytope>,
    start: std::time::Instant,
) -> ControllerDocument {
    let ts = p.time_horizon / p.steps as f64;
    let tc = ts / p.substeps as f64;
    let state = x_set.map(|x| {
        r.time_interval_sets
            .iter()
            .map(|(_, _, z)| containment_margin(z, x))
            .fold(f64::INFINITY, f64::min)
    });
    let final_z = r.step_end_sets.last().expect("steps ≥ 1");
    let checks = Checks::from_margins(
        r.input_margin,
        state,
        xf_set.map(|xf| containment_margin(final_z, xf)),
    );
    let rows = matrix_rows;
    let feedback_steps = r
        .parallelotopes
        .iter()
        .zip(&r.parameters)
        .enumerate()
        .map(|(i, (par, params))| FeedbackStep {
            t: [i as f64 * ts, (i + 1) as f64 * ts],
            center: par.center().iter().cloned().collect(),
            inverse_generators: rows(
                &par.generators()
                    .clone()
                    .try_inverse()
                    .unwrap_or_else(|| DMatrix::from_element(par.dim(), par.dim(), f64::NAN)),
            ),
            parameters: params.iter().map(rows).collect(),
        })
        .collect();
    let mut time_point_sets = vec![timed(vec![0.0], &r.parallelotopes[0])];
    time_point_sets.extend(
        r.step_end_sets
            .iter()
            .enumerate()
            .map(|(i, z)| timed(vec![(i + 1) as f64 * ts], z)),
    );
    let problem = echoed_problem(p, u.dim());
    ControllerDocument {
        format: CONTROLLER_FORMAT.into(),
        version: CONTROLLER_FORMAT_VERSION,
        reachsynth_version: env!("CARGO_PKG_VERSION").into(),
        problem,
        controller: ControllerData {
            kind: p.algorithm.name().into(),
            steps: p.steps,
            substeps: p.substeps,
            step_duration: ts,
            substep_duration: tc,
            exponents: Some(r.template.exponents.clone()),
            input_scaling: Some(InputScaling {
                center: r.template.input_center.iter().cloned().collect(),
                generators: rows(&r.template.input_generators),
            }),
            feedback_steps,
            continuous_feedback: None,
        },
        time_interval_sets: r
            .time_interval_sets
            .iter()
            .map(|(a, b, z)| timed(vec![*a, *b], z))
            .collect(),
        time_point_sets,
        final_set: Set::Zonotope(final_z.clone()),
        checks,
        metrics: Metrics {
            csize: r.csize,
            seconds_reference: r.seconds_reference,
            seconds_lp: r.seconds_lp,
            seconds_reach: r.seconds_reach,
            seconds_total: start.elapsed().as_secs_f64(),
            lp_iterations: r.lp_iterations.clone(),
            reference_nlp_iterations: r.reference.nlp_iterations,
            seconds_param_reach: (!r.optimizations.is_empty()).then_some(r.seconds_param_reach),
            seconds_nlp: (!r.optimizations.is_empty()).then_some(r.seconds_nlp),
            controller_nlp: r.optimizations.clone(),
            trust_region: Vec::new(),
            feedback_weights: Vec::new(),
            closed_loop_evaluations: None,
            threads: None,
            feedback_trust_region: None,
        },
        derivation: None,
    }
}

fn matrix_rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| m.row(i).iter().cloned().collect())
        .collect()
}

/// Echoes the defaults that depend on the problem.
fn echoed_problem(p: &SynthesisProblem, nu: usize) -> SynthesisProblem {
    let mut problem = p.clone();
    problem.options.sigma = Some(problem.options.sigma.unwrap_or(default_sigma(p.algorithm)));
    if problem.options.weights.is_none() {
        let h = problem.options.horizon;
        problem.options.weights =
            Some((0..h).map(|k| if k + 1 == h { 1.0 } else { 0.0 }).collect());
    }
    let nx = p.target.len();
    if problem.options.q_ref.is_none() {
        problem.options.q_ref = Some(vec![100.0; nx]);
    }
    if problem.options.r_ref.is_none() {
        problem.options.r_ref = Some(vec![0.01; nu]);
    }
    problem
}

/// The document of a ch. 6 controller (ROC, iPROC): one feedback step whose substeps carry the
/// feedforward parameters, plus the continuous feedback.
pub(crate) fn feedback_document(
    p: &SynthesisProblem,
    r: &FeedbackResult,
    start: std::time::Instant,
) -> ControllerDocument {
    let tf = p.time_horizon;
    let tc = tf / p.substeps as f64;
    let checks = Checks::from_margins(r.input_margin, r.state_margin, r.final_margin);
    let par = &r.parallelotope;
    let mut problem = echoed_problem(p, r.r.len());
    if problem.options.tightened_input_set.is_none() {
        problem.options.input_tightening = Some(
            problem
                .options
                .input_tightening
                .unwrap_or(DEFAULT_INPUT_TIGHTENING),
        );
    }
    problem.options.tracking_tolerance = Some(r.tracking_tolerance.iter().cloned().collect());
    {
        problem.options.max_reach_steps_per_substep = Some(
            problem
                .options
                .max_reach_steps_per_substep
                .unwrap_or(5 * problem.options.reach_steps_per_substep),
        );
    }
    if problem.algorithm == SynthAlgorithm::Roc && problem.options.feedback_weights.threads == 0 {
        problem.options.feedback_weights.threads = r.threads;
    }
    if problem.algorithm == SynthAlgorithm::Iproc && problem.options.iproc.threads == 0 {
        problem.options.iproc.threads = r.threads;
    }
    ControllerDocument {
        format: CONTROLLER_FORMAT.into(),
        version: CONTROLLER_FORMAT_VERSION,
        reachsynth_version: env!("CARGO_PKG_VERSION").into(),
        problem,
        controller: ControllerData {
            kind: p.algorithm.name().into(),
            steps: 1,
            substeps: p.substeps,
            step_duration: tf,
            substep_duration: tc,
            exponents: Some(r.template.exponents.clone()),
            input_scaling: Some(InputScaling {
                center: r.template.input_center.iter().cloned().collect(),
                generators: matrix_rows(&r.template.input_generators),
            }),
            feedback_steps: vec![FeedbackStep {
                t: [0.0, tf],
                center: par.center().iter().cloned().collect(),
                inverse_generators: matrix_rows(
                    &par.generators()
                        .clone()
                        .try_inverse()
                        .unwrap_or_else(|| DMatrix::from_element(par.dim(), par.dim(), f64::NAN)),
                ),
                parameters: r.parameters.iter().map(matrix_rows).collect(),
            }],
            continuous_feedback: Some(ContinuousFeedback {
                gains: r.gains.iter().map(matrix_rows).collect(),
                q: r.q.iter().cloned().collect(),
                r: r.r.iter().cloned().collect(),
                tracking_tolerance: r.tracking_tolerance.iter().cloned().collect(),
            }),
        },
        time_interval_sets: r
            .closed_loop
            .time_interval
            .iter()
            .map(|(a, b, z)| timed(vec![*a, *b], z))
            .collect(),
        time_point_sets: vec![timed(vec![0.0], par), timed(vec![tf], &r.closed_loop.end)],
        final_set: Set::Zonotope(r.closed_loop.end.clone()),
        checks,
        metrics: Metrics {
            csize: r.csize,
            seconds_reference: r.seconds_reference,
            seconds_lp: r.seconds_lp,
            seconds_reach: r.seconds_reach,
            seconds_total: start.elapsed().as_secs_f64(),
            lp_iterations: vec![r.lp_iterations],
            reference_nlp_iterations: r.reference.nlp_iterations,
            seconds_param_reach: None,
            seconds_nlp: None,
            controller_nlp: Vec::new(),
            trust_region: Vec::new(),
            feedback_weights: r.history.clone(),
            closed_loop_evaluations: Some(r.evaluations),
            threads: Some(r.threads),
            feedback_trust_region: None,
        },
        derivation: None,
    }
}

/// Integrator settings of the online `x_ff` (api/controller.md): the answer comes from the
/// fine run; the coarse run (100× looser) must agree within ε/10 in every entry, so the error
/// of the fine run is, by the usual asymptotics of DOPRI5, far inside the covered ε.
pub(crate) fn tracking_integrators(eps: &[f64]) -> (IntegratorSettings, IntegratorSettings) {
    let atol = eps.iter().cloned().fold(f64::INFINITY, f64::min) * 1e-3;
    let fine = IntegratorSettings {
        rtol: 1e-11,
        atol: atol * 1e-2,
        ..IntegratorSettings::default()
    };
    let coarse = IntegratorSettings {
        rtol: 1e-9,
        atol,
        ..IntegratorSettings::default()
    };
    (fine, coarse)
}
