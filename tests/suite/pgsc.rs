//! PGSC: the parameterized reachable set against simulation, Prop. 5.1 (PGSC with κ = 1,
//! π = 1 is GSC), and end-to-end runs whose verified sets contain simulated trajectories.

use nalgebra::{DMatrix, DVector};
use reachsynth::dynamics::{
    ExprModel, IntegratorSettings, Model, ModelRef, ModelSpec, PiecewiseConstant, simulate,
};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::{HPolytope, IntervalBox, Zonotope};
use reachsynth::synth::template_for;
use reachsynth::synth::{ParamReachSetup, parameterized_reach};

fn builtin(name: &str) -> ModelSpec {
    ModelRef::Name(name.into()).spec().unwrap()
}

fn boxed(lo: &[f64], hi: &[f64]) -> IntervalBox {
    IntervalBox::new(
        DVector::from_column_slice(lo),
        DVector::from_column_slice(hi),
    )
    .unwrap()
}

/// `D(t, P)` evaluated at `(β, P)` against the simulated closed loop from `c + Gβ` under the
/// law with parameters `P`, along a reference with constant input `u_ref`. Returns the largest
/// error relative to the size of the set.
#[allow(clippy::too_many_arguments)]
fn parameterized_set_error(
    name: &str,
    x0: &Zonotope,
    u_box: &IntervalBox,
    u_ref: &[f64],
    kappa: usize,
    abstraction_order: usize,
    substeps: usize,
    tc: f64,
    reach_steps: usize,
    p_scale: f64,
) -> f64 {
    let spec = builtin(name);
    let model = ExprModel::from_spec(spec.clone()).unwrap();
    let ext = ExprModel::from_spec(spec.extended(0).unwrap()).unwrap();
    let d = model.dims();
    let (nx, nu) = (d.states, d.inputs);
    let u_set = HPolytope::from_box(u_box);
    let template = template_for(nx, kappa, &u_set).unwrap();
    let u = DVector::from_column_slice(u_ref);
    let mut states = vec![x0.center().clone()];
    for _ in 0..substeps {
        let tr = simulate(
            &model,
            states.last().unwrap().as_slice(),
            &PiecewiseConstant::constant(0.0, u_ref.to_vec()),
            &PiecewiseConstant::constant(0.0, vec![0.0; d.disturbances]),
            0.0,
            tc,
            &IntegratorSettings::default(),
        )
        .unwrap();
        states.push(DVector::from_column_slice(tr.final_state()));
    }
    let inputs = vec![u.clone(); substeps];
    let sets = parameterized_reach(&ParamReachSetup {
        model: &model,
        ext: &ext,
        nx,
        nu,
        parallelotope: x0,
        template: &template,
        reference_states: &states,
        reference_inputs: &inputs,
        substeps,
        substep_duration: tc,
        reach_steps,
        abstraction_order,
        degree: 2 * (kappa as u32 + 1),
        quad_degree: kappa as u32 + 1,
        error_order: 10,
        intervals: false,
        param_offset: None,
    })
    .unwrap();
    let end = sets.step_ends.last().unwrap();
    let size = end.interval_hull();
    let width = (size.upper() - size.lower()).amax();
    let a = template.len();
    let mut rng = SplitMix64::new(5);
    let mut worst = 0.0f64;
    for _ in 0..20 {
        let p: Vec<f64> = (0..sets.param_ids.len())
            .map(|_| p_scale * rng.unit())
            .collect();
        let beta: Vec<f64> = (0..nx).map(|_| rng.unit()).collect();
        let mut x: Vec<f64> = (x0.center() + x0.generators() * DVector::from_column_slice(&beta))
            .iter()
            .cloned()
            .collect();
        for j in 0..substeps {
            let pm = DMatrix::from_row_slice(nu, a, &p[j * nu * a..(j + 1) * nu * a]);
            let uj = template.law(&pm).eval(&beta);
            let tr = simulate(
                &model,
                &x,
                &PiecewiseConstant::constant(0.0, uj.iter().cloned().collect()),
                &PiecewiseConstant::constant(0.0, vec![0.0; d.disturbances]),
                0.0,
                tc,
                &IntegratorSettings::default(),
            )
            .unwrap();
            x = tr.final_state().to_vec();
        }
        let pred = sets.point(end, &beta, &p);
        let err = (pred - DVector::from_vec(x)).amax();
        worst = worst.max(err);
    }
    eprintln!("{name}: worst error {worst:.3e}, set width {width:.3e}");
    worst / width
}

#[test]
fn parameterized_set_tracks_the_closed_loop_on_van_der_pol() {
    let x0 = boxed(&[0.8, 1.8], &[2.0, 3.0]).to_zonotope();
    let u = boxed(&[-2.0], &[2.0]);
    let e2 = parameterized_set_error("vanderpol", &x0, &u, &[0.0], 2, 2, 4, 0.125, 4, 0.5);
    let e1 = parameterized_set_error("vanderpol", &x0, &u, &[0.0], 2, 1, 4, 0.125, 4, 0.5);
    assert!(e2 < e1, "π = 2 ({e2}) should beat π = 1 ({e1})");
}

#[test]
fn parameterized_set_tracks_the_closed_loop_on_the_bicycle() {
    let x0 = boxed(
        &[-0.2, -0.02, -0.2, 19.8, -0.2, -0.2],
        &[0.2, 0.02, 0.2, 20.2, 0.2, 0.2],
    )
    .to_zonotope();
    let u = boxed(&[-0.4, -9.81], &[0.4, 9.81]);
    let e2 = parameterized_set_error("bicycle", &x0, &u, &[0.0, 0.0], 1, 2, 6, 1.0 / 6.0, 4, 0.1);
    let e1 = parameterized_set_error("bicycle", &x0, &u, &[0.0, 0.0], 1, 1, 6, 1.0 / 6.0, 4, 0.1);
    assert!(e2 < e1, "π = 2 ({e2}) should beat π = 1 ({e1})");
}

use reachsynth::synth::problem::{SynthesisProblem, synthesize, verify};
use reachsynth::synth::{CommonOptions, ControlProblem, PgscOptions, gsc, pgsc};

/// A problem file of `examples/problems/`.
fn example_problem(name: &str) -> SynthesisProblem {
    let path = format!(
        "{}/examples/problems/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn van_der_pol(steps: usize) -> ControlProblem {
    ControlProblem {
        model: builtin("vanderpol"),
        initial_set: boxed(&[0.8, 1.8], &[2.0, 3.0]).to_zonotope(),
        input_set: HPolytope::from_box(&boxed(&[-2.0], &[2.0])),
        disturbance_set: None,
        target: DVector::from_vec(vec![1.93, -0.47]),
        time_horizon: steps as f64 * 0.5,
        steps,
        substeps: 4,
    }
}

/// Prop. 5.1: with κ = 1, π = 1, one reachability step per substep, no reduction, a
/// parallelotope X(0) and only input constraints, the PGSC NLP is the GSC LP: its value at the
/// GSC solution is the LP optimum, and it finds nothing better.
#[test]
fn pgsc_with_linear_abstraction_and_template_is_gsc() {
    let p = van_der_pol(1);
    let g = gsc(&p, &CommonOptions::default()).unwrap();
    let o = PgscOptions {
        controller_order: 1,
        abstraction_order: 1,
        param_reach_steps: 1,
        ..PgscOptions::default()
    };
    let r = pgsc(&p, &o).unwrap();
    let lp = g.lp_objectives[0];
    let nlp = &r.optimizations[0];
    assert!(
        (nlp.initial_objective - lp).abs() < 1e-6 * (1.0 + lp),
        "NLP at the GSC solution {} vs LP optimum {lp}",
        nlp.initial_objective
    );
    assert!(
        (nlp.objective - lp).abs() < 1e-5 * (1.0 + lp),
        "NLP optimum {} vs LP optimum {lp}",
        nlp.objective
    );
    // The law is u = c_Ū + G_Ū P [1; β] with Ū = U = [−2, 2] (the optimum of an LP need not
    // be unique, so the parameters themselves are not compared with GSC's).
    let pp = &r.parameters[0];
    let beta = DVector::from_vec(vec![0.3, -0.7]);
    let x = r.parallelotopes[0].center() + r.parallelotopes[0].generators() * &beta;
    for (j, pj) in pp.iter().enumerate() {
        let up = r.control(0, j, &x).unwrap();
        let by_hand = 2.0 * (pj[(0, 0)] + pj[(0, 1)] * 0.3 - pj[(0, 2)] * 0.7);
        assert!((up[0] - by_hand).abs() < 1e-12, "{} vs {by_hand}", up[0]);
    }
}

/// The thesis' Van der Pol benchmark (Tab. 5.2) with κ = 2 end to end: verified, simulated
/// trajectories inside the verified sets, inputs in U, and the law of the document (evaluated
/// here by hand from its exponents, parameters and scaling) is the one the synthesis used.
#[test]
fn quadratic_pgsc_on_van_der_pol_is_verified_by_simulation() {
    let problem = example_problem("vanderpol_pgsc2");
    let doc = synthesize(&problem).unwrap();
    assert!(doc.checks.valid);
    assert_eq!(doc.controller.kind, "pgsc");
    let e = doc.controller.exponents.clone().unwrap();
    assert_eq!(
        e,
        vec![
            vec![0, 0],
            vec![1, 0],
            vec![0, 1],
            vec![2, 0],
            vec![1, 1],
            vec![0, 2]
        ]
    );
    let scaling = doc.controller.input_scaling.clone().unwrap();
    assert_eq!(scaling.center, vec![0.0]);
    assert_eq!(scaling.generators, vec![vec![2.0]]);
    let step = &doc.controller.feedback_steps[1];
    let (b1, b2) = (0.4, -0.9);
    let g_inv = &step.inverse_generators;
    // x_step = c + G β with G = (G⁻¹)⁻¹.
    let gi = DMatrix::from_row_slice(2, 2, &[g_inv[0][0], g_inv[0][1], g_inv[1][0], g_inv[1][1]]);
    let x = DVector::from_column_slice(&step.center)
        + gi.try_inverse().unwrap() * DVector::from_vec(vec![b1, b2]);
    let p = &step.parameters[2][0];
    let by_hand =
        2.0 * (p[0] + p[1] * b1 + p[2] * b2 + p[3] * b1 * b1 + p[4] * b1 * b2 + p[5] * b2 * b2);
    let u = doc.control(0.5 + 2.5 * 0.125, x.as_slice(), None).unwrap();
    assert!((u[0] - by_hand).abs() < 1e-10, "{} vs {by_hand}", u[0]);
    let report = verify(&doc, 200, 7).unwrap();
    assert!(report.violations.is_empty(), "{:?}", report.violations);
    assert!(report.worst_set_norm <= 1.0 + 1e-7);
    // Expected ordering of the thesis (Tab. 5.2): GSC > PGSC(κ = 1) > PGSC(κ = 2).
    let mut p1 = problem.clone();
    p1.options.controller_order = 1;
    let d1 = synthesize(&p1).unwrap();
    let mut p0 = problem.clone();
    p0.algorithm = reachsynth::synth::problem::SynthAlgorithm::Gsc;
    p0.options.controller_order = 1;
    let d0 = synthesize(&p0).unwrap();
    let (c0, c1, c2) = (d0.metrics.csize, d1.metrics.csize, doc.metrics.csize);
    assert!(c0 > c1 && c1 > c2, "csize GSC {c0}, PGSC1 {c1}, PGSC2 {c2}");
    // Thesis Tab. 5.2: PGSC κ = 1 1.09, κ = 2 0.79.
    assert!(c1 <= 1.09 && c2 <= 0.79, "csize PGSC1 {c1}, PGSC2 {c2}");
    let report = verify(&d1, 200, 8).unwrap();
    assert!(report.violations.is_empty(), "{:?}", report.violations);
}

/// Thesis Tab. 5.1 (bicycle, PGSC κ = 1: csize 0.65) through the problem file: valid, and 200
/// closed-loop simulations stay in the verified sets.
#[test]
fn bicycle_pgsc_document_is_verified_by_200_simulations() {
    let problem = example_problem("bicycle_pgsc1");
    let doc = synthesize(&problem).unwrap();
    assert!(doc.checks.valid);
    assert!(doc.metrics.csize <= 0.65, "csize {}", doc.metrics.csize);
    let report = verify(&doc, 200, 9).unwrap();
    assert!(report.violations.is_empty(), "{:?}", report.violations);
    assert!(report.worst_set_norm <= 1.0 + 1e-7);
}

/// An unreachable final set gives a document that says so, with the violation as margin.
#[test]
fn pgsc_reports_an_unmet_final_set() {
    let mut problem = example_problem("vanderpol_pgsc1");
    problem.final_set = Some(reachsynth::sets::Set::Interval(boxed(
        &[1.92, -0.48],
        &[1.94, -0.46],
    )));
    let doc = synthesize(&problem).unwrap();
    assert!(!doc.checks.valid);
    let f = doc.checks.final_set.unwrap();
    assert!(!f.satisfied && f.margin < -0.1, "{f:?}");
}

/// Adapted state constraints enter the NLP over time intervals; the verified sets are checked
/// against X.
#[test]
fn pgsc_with_adapted_state_constraints_keeps_the_verified_set_inside() {
    let mut problem = example_problem("vanderpol_pgsc1");
    // Without constraints the verified x₂ reaches above 3.2 early on (x₂(0) ≤ 3 and rising).
    let free = synthesize(&problem).unwrap();
    let top = free
        .time_interval_sets
        .iter()
        .map(|s| match &s.interval_hull {
            reachsynth::sets::Set::Interval(b) => b.upper()[1],
            _ => unreachable!(),
        })
        .fold(f64::NEG_INFINITY, f64::max);
    let limit = 3.0 + 0.75 * (top - 3.0);
    let x = reachsynth::sets::Set::Interval(boxed(&[-10.0, -10.0], &[10.0, limit]));
    let tight = reachsynth::sets::Set::Interval(boxed(&[-10.0, -10.0], &[10.0, limit - 0.03]));
    problem.state_constraints = Some(x);
    problem.options.adapted_state_constraints = Some(tight);
    let doc = synthesize(&problem).unwrap();
    let s = doc.checks.state.unwrap();
    assert!(top > 3.0, "unconstrained top {top}");
    assert!(
        s.satisfied,
        "state margin {} (limit {limit}), NLP {:?}",
        s.margin, doc.metrics.controller_nlp
    );
}

/// Untrusted template sizes are bounded: the error names the option.
#[test]
fn oversized_templates_are_rejected_naming_the_option() {
    let mut problem = example_problem("bicycle_pgsc1");
    problem.options.controller_order = 6; // a = C(12, 6) = 924, ×2 inputs ×6 substeps
    match synthesize(&problem) {
        Err(reachsynth::synth::problem::SynthError::Field { field, message }) => {
            assert_eq!(field, "options.controller_order");
            assert!(message.contains("11088"), "{message}");
        }
        other => panic!("{other:?}"),
    }
}

/// Progress is reported phase by phase, and a cancellation during the NLP stops the run.
#[test]
fn progress_is_reported_and_cancellation_stops_the_run() {
    use reachsynth::synth::hooks::{Cancel, Hooks, Progress, ProgressReport};
    use std::sync::Mutex;
    struct Recorder {
        seen: Mutex<Vec<ProgressReport>>,
        cancel: Cancel,
        cancel_in_step: Option<usize>,
    }
    impl Progress for Recorder {
        fn report(&self, r: &ProgressReport) {
            if Some(r.step) == self.cancel_in_step && r.iteration == Some(1) {
                self.cancel.cancel();
            }
            self.seen.lock().unwrap().push(r.clone());
        }
    }
    let problem = example_problem("vanderpol_pgsc1");
    for cancel_in_step in [None, Some(1)] {
        let rec = Recorder {
            seen: Mutex::new(Vec::new()),
            cancel: Cancel::new(),
            cancel_in_step,
        };
        let out = reachsynth::synth::problem::synthesize_with(
            &problem,
            Hooks {
                progress: &rec,
                cancel: &rec.cancel,
            },
        );
        let seen = rec.seen.lock().unwrap();
        let phases: Vec<(&str, usize)> = seen
            .iter()
            .filter(|r| r.iteration.is_none())
            .map(|r| (r.phase.as_str(), r.step))
            .collect();
        match cancel_in_step {
            None => {
                assert!(out.is_ok());
                assert_eq!(
                    phases,
                    vec![
                        ("reference", 0),
                        ("initial_guess", 0),
                        ("parameterized_set", 0),
                        ("closed_loop", 0),
                        ("initial_guess", 1),
                        ("parameterized_set", 1),
                        ("closed_loop", 1)
                    ]
                );
                assert!(seen.iter().any(|r| r.phase == "optimization"
                    && r.cost.is_some_and(|c| c.is_finite())));
            }
            Some(_) => {
                assert!(
                    matches!(out, Err(reachsynth::synth::problem::SynthError::Cancelled)),
                    "{out:?}"
                );
                assert!(!phases.contains(&("closed_loop", 1)));
            }
        }
    }
}
