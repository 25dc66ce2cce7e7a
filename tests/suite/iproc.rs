//! iPROC (thesis sec. 6.3, Alg. 6): the tank benchmark end to end (valid, below the thesis'
//! iPROC csize, 200 simulations inside the sets and U), the invariants of the trust-region
//! history, the gains of the document are exactly those of its verified set (the closed loop
//! recomputed from the document alone reproduces the final set), and option errors.

use nalgebra::{DMatrix, DVector};
use reachsynth::reach::lin::InputSet;
use reachsynth::synth::CommonOptions;
use reachsynth::synth::IterationOutcome;
use reachsynth::synth::Template;
use reachsynth::synth::feedback::{
    FeedbackLoopInput, FeedbackSystem, feedback_closed_loop, tracking_disturbance,
};
use reachsynth::synth::hooks::Cancel;
use reachsynth::synth::problem::{
    ControllerDocument, SynthError, SynthesisProblem, synthesize, verify,
};
use reachsynth::synth::records::Phase;

use crate::support::problems;
use problems::{example_problem, with_options};

/// Alg. 6's invariants on the document's history: J̄ never increases and changes only on
/// acceptance (to a verified cost below it); γ, η ∈ (0, 1] and carried from one iteration to
/// the next (at a phase change: the radii that phase ended with); a failed closed loop halves both; the result's cost is the last J̄; the loop stops
/// only by its rules. With `weight_phases`, the phase changes only at a stop, the weight
/// phase keeps γ and runs no second closed loop, and the loop ends in a phase without an
/// accepted step.
fn check_history(doc: &ControllerDocument) {
    let h = doc.metrics.feedback_trust_region.as_ref().unwrap();
    let mu = doc.problem.options.iproc.tolerance;
    assert!(!h.iterations.is_empty());
    let mut cost = h.initial_cost;
    let o = &doc.problem.options.iproc;
    let mut radii = (o.initial_gamma, o.initial_eta);
    let phases_on = o.weight_phases;
    // The radii each phase ended with, joint and weights.
    let mut ended: [Option<(f64, f64)>; 2] = [None, None];
    for (k, it) in h.iterations.iter().enumerate() {
        assert_eq!(it.iteration, k + 1);
        let weights = it.phase == Phase::Weights;
        assert!(phases_on || !weights, "{it:?}");
        let previous_phase = k
            .checked_sub(1)
            .map_or(Phase::Joint, |p| h.iterations[p].phase);
        if it.phase != previous_phase {
            // A phase ends where Alg. 6 would stop: a stationary model, an accepted step
            // below µ, or a rejected step predicted below µ·J̄.
            let prev = &h.iterations[k - 1];
            let at_stop = match prev.outcome {
                IterationOutcome::Stationary => true,
                IterationOutcome::Accepted => {
                    reachsynth::synth::tol(prev.cost_after.unwrap(), prev.cost_before) < mu
                }
                IterationOutcome::Rejected => {
                    prev.predicted_decrease.unwrap() < mu * prev.cost_before.abs()
                }
                _ => false,
            };
            assert!(at_stop, "phase change after {prev:?}");
            // The phase resumes with the radii it ended with (the weight phase: its η).
            let slot = |p: Phase| usize::from(p == Phase::Weights);
            ended[slot(previous_phase)] = Some(radii);
            match (it.phase, ended[slot(it.phase)]) {
                (Phase::Joint, Some(r)) => radii = r,
                (Phase::Weights, Some((_, e))) => radii.1 = e,
                (_, None) => {}
            }
        }
        if weights {
            // P̂ = P̄: γ is not in play and there is no run at (P̂, Q̄, R̄).
            assert_eq!(it.next_gamma, it.gamma, "{it:?}");
            assert!(it.cost_feedforward_only.is_none(), "{it:?}");
            if let Some(e) = &it.model_errors {
                assert!(e.deviation_gamma.is_none(), "{it:?}");
            }
        }
        assert_eq!(it.cost_before, cost, "{it:?}");
        assert_eq!((it.gamma, it.eta), radii, "{it:?}");
        for r in [it.gamma, it.eta, it.next_gamma, it.next_eta] {
            assert!(r > 0.0 && r <= 1.0, "{it:?}");
        }
        match it.outcome {
            IterationOutcome::ClosedLoopFailed => {
                let gamma = if weights { 1.0 } else { 0.5 };
                assert_eq!(it.next_gamma, gamma * it.gamma);
                assert_eq!(it.next_eta, 0.5 * it.eta);
                assert!(!it.accepted && it.cost_after.is_none());
            }
            IterationOutcome::Accepted => {
                let c = it.cost_after.unwrap();
                assert!(it.accepted && c < cost, "{it:?}");
                cost = c;
            }
            IterationOutcome::AcceptedFeedforwardOnly => {
                let c = it.cost_feedforward_only.unwrap();
                assert!(it.accepted && c < cost && c < it.cost_after.unwrap());
                cost = c;
            }
            IterationOutcome::Rejected => {
                assert!(!it.accepted);
                assert!(it.cost_after.unwrap() >= cost);
            }
            IterationOutcome::ModelFailed | IterationOutcome::Stationary => assert!(!it.accepted),
            IterationOutcome::AcceptedPoll | IterationOutcome::RejectedPoll => {
                // A poll follows a stop of the model, moves one weight by ±h (clamped) at the
                // anchor's P, keeps the radii, and is accepted exactly when a probe is below J̄.
                let prev = &h.iterations[k - 1];
                assert!(matches!(
                    prev.outcome,
                    IterationOutcome::Stationary
                        | IterationOutcome::Accepted
                        | IterationOutcome::Rejected
                ));
                assert_eq!((it.next_gamma, it.next_eta), (it.gamma, it.eta));
                let poll = it.poll.as_ref().unwrap();
                assert_eq!(poll.step, o.poll_step);
                assert_eq!(poll.costs.len(), poll.probes);
                assert_eq!(
                    poll.costs.iter().filter(|c| c.cost.is_none()).count(),
                    poll.failed
                );
                for c in &poll.costs {
                    assert!(
                        c.step.abs() >= o.poll_step / 8.0
                            && c.step.abs() <= o.poll_step * (1.0 + 1e-12)
                    );
                }
                let best = poll
                    .costs
                    .iter()
                    .filter_map(|c| c.cost)
                    .fold(f64::INFINITY, f64::min);
                assert_eq!(it.accepted, best < cost, "{it:?}");
                assert_eq!(it.accepted, it.outcome == IterationOutcome::AcceptedPoll);
                if it.accepted {
                    assert_eq!(it.cost_after, Some(best));
                    cost = best;
                }
            }
        }
        assert_eq!(
            it.poll.is_some(),
            matches!(
                it.outcome,
                IterationOutcome::AcceptedPoll | IterationOutcome::RejectedPoll
            )
        );
        if let Some(m) = it.model_cost_before {
            assert!(
                (m - it.cost_before).abs() <= 1e-9 * it.cost_before.abs(),
                "J̃(z̄) ≠ J(z̄): {it:?}"
            );
        }
        if let Some(p) = it.predicted_cost {
            assert!(
                p <= it.cost_before * (1.0 + 1e-12),
                "the model never predicts worse"
            );
        }
        radii = (it.next_gamma, it.next_eta);
    }
    assert_eq!(h.cost, cost);
    if phases_on && matches!(h.status.as_str(), "stationary" | "converged") {
        // The loop ends in a phase (after the first) that accepted nothing.
        let last_phase = h.iterations.last().unwrap().phase;
        let start = h
            .iterations
            .iter()
            .rposition(|it| it.phase != last_phase)
            .expect("the first joint phase always hands over")
            + 1;
        assert!(
            h.iterations[start..].iter().all(|it| !it.accepted),
            "the loop stopped in a phase with progress"
        );
    }
    // A stop waits for the weight poll; a poll without a better probe ends the loop.
    let polls = h
        .iterations
        .iter()
        .filter(|it| it.outcome == IterationOutcome::RejectedPoll)
        .count();
    assert!(polls <= 1);
    if polls == 1 {
        assert_eq!(
            h.iterations.last().unwrap().outcome,
            IterationOutcome::RejectedPoll
        );
    }
    let last = h
        .iterations
        .iter()
        .rev()
        .find(|it| it.outcome != IterationOutcome::RejectedPoll)
        .unwrap();
    match h.status.as_str() {
        "converged" => {
            assert_eq!(last.outcome, IterationOutcome::Accepted);
            // Def. 2.1: the smaller of the absolute and the relative change.
            assert!(reachsynth::synth::tol(cost, last.cost_before) < mu);
        }
        "iteration limit" => {
            assert_eq!(h.iterations.len(), doc.problem.options.iproc.max_iterations)
        }
        "stationary" | "radius" => {}
        other => panic!("status {other}"),
    }
    let fb = doc.controller.continuous_feedback.as_ref().unwrap();
    assert_eq!(fb.q[0], 1.0, "q₁ is fixed");
    let s = &doc.problem.options.iproc;
    for q in &fb.q {
        assert!(*q >= s.q_bounds[0] * (1.0 - 1e-12) && *q <= s.q_bounds[1] * (1.0 + 1e-12));
    }
}

/// The closed loop recomputed from the document alone (feedforward parameters, template,
/// gains, ε, the reach steps of its sets) reproduces its final set: the stored gains are the
/// ones the verified set was computed with.
fn recompute_final_set(doc: &ControllerDocument, w_half: &[f64]) {
    let p = &doc.problem;
    let spec = p.model.spec().unwrap();
    let system = FeedbackSystem::new(&spec).unwrap();
    let c = &doc.controller;
    let fb = c.continuous_feedback.as_ref().unwrap();
    let rows = |m: &Vec<Vec<f64>>| {
        DMatrix::from_row_iterator(m.len(), m[0].len(), m.iter().flatten().cloned())
    };
    let gains: Vec<DMatrix<f64>> = fb.gains.iter().map(rows).collect();
    let scaling = c.input_scaling.as_ref().unwrap();
    let template = Template {
        exponents: c.exponents.clone().unwrap(),
        input_center: DVector::from_vec(scaling.center.clone()),
        input_generators: rows(&scaling.generators),
    };
    let step = &c.feedback_steps[0];
    let laws: Vec<_> = step
        .parameters
        .iter()
        .map(|pm| template.law(&rows(pm)))
        .collect();
    let g = rows(&step.inverse_generators).try_inverse().unwrap();
    let x0 = reachsynth::sets::Zonotope::new(DVector::from_vec(step.center.clone()), g).unwrap();
    let tc = c.substep_duration;
    let steps: Vec<usize> = (0..c.substeps)
        .map(|j| {
            doc.time_interval_sets
                .iter()
                .filter(|s| ((0.5 * (s.t[0] + s.t[1]) / tc) as usize).min(c.substeps - 1) == j)
                .count()
        })
        .collect();
    let models: Vec<_> = gains.iter().map(|k| system.compile(k).unwrap()).collect();
    let eps = DVector::from_vec(fb.tracking_tolerance.clone());
    let w = InputSet {
        center: DVector::zeros(w_half.len()),
        generators: DMatrix::from_diagonal(&DVector::from_column_slice(w_half)),
    };
    let mut opts = CommonOptions::default().poly;
    opts.taylor_terms = p.options.taylor_terms;
    opts.zonotope_order = p.options.zonotope_order;
    opts.intermediate_order = p.options.intermediate_order;
    opts.error_order = p.options.error_order;
    let cl = feedback_closed_loop(
        &FeedbackLoopInput {
            system: &system,
            models: &models,
            gains: &gains,
            x0: &x0,
            laws: &laws,
            w: &tracking_disturbance(&w, &eps),
            eps: &eps,
            tc,
            reach_steps: &steps,
            opts: &opts,
        },
        &Cancel::new(),
    )
    .unwrap();
    let stored = match &doc.final_set {
        reachsynth::sets::Set::Zonotope(z) => z.clone(),
        other => panic!("final set {other:?}"),
    };
    assert!((cl.end.center() - stored.center()).amax() < 1e-9);
    assert_eq!(cl.end.generators().shape(), stored.generators().shape());
    assert!((cl.end.generators() - stored.generators()).amax() < 1e-9);
}

/// Thesis Table 6.4, two tanks (with weight phases and the weight poll before the stop): iPROC
/// is valid and below the thesis' iPROC csize 0.17, its history obeys Alg. 6, the gains are
/// those of the verified set, and 200 simulated runs stay in the sets and U.
#[test]
fn two_tanks_end_to_end() {
    let p = with_options(
        example_problem("tanks2_iproc"),
        serde_json::json!({"iproc": {"poll_max_weights": 8}}),
    );
    let doc = synthesize(&p).unwrap();
    assert_eq!(doc.controller.kind, "iproc");
    assert!(doc.checks.valid, "{:?}", doc.checks);
    check_history(&doc);
    let polls = &doc
        .metrics
        .feedback_trust_region
        .as_ref()
        .unwrap()
        .iterations;
    assert!(
        polls.iter().any(|it| it.poll.is_some()),
        "no poll before the stop"
    );
    assert!(
        polls.iter().any(|it| it.phase == Phase::Weights),
        "no weight phase after the joint stop"
    );
    assert!(doc.metrics.csize < 0.17, "csize {}", doc.metrics.csize);
    let h = doc.metrics.feedback_trust_region.as_ref().unwrap();
    assert!(h.cost < h.initial_cost);
    // Defaults are echoed.
    let o = &doc.problem.options;
    assert_eq!(o.input_tightening, Some(0.9));
    assert_eq!(o.iproc.deviation_substeps, 5);
    assert!(o.iproc.threads >= 1);
    recompute_final_set(&doc, &[0.02]);
    let report = verify(&doc, 200, 11).unwrap();
    assert!(report.violations.is_empty(), "{:?}", report.violations);
    assert!(report.worst_set_norm <= 1.0 + 1e-7);
    assert!(report.worst_input_violation <= 0.0);
}

/// Bad options name their fields.
#[test]
fn iproc_options_are_validated() {
    let field_of = |p: &SynthesisProblem| match synthesize(p) {
        Err(SynthError::Field { field, .. }) => field,
        other => panic!("expected a field error, got {:?}", other.map(|d| d.checks)),
    };
    let base = example_problem("tanks2_iproc");
    let cases = [
        (
            serde_json::json!({"iproc": {"max_iterations": 0}}),
            "options.iproc.max_iterations",
        ),
        (
            serde_json::json!({"iproc": {"q_bounds": [2.0, 10.0]}}),
            "options.iproc.q_bounds",
        ),
        (
            serde_json::json!({"iproc": {"shrink": 0.6}}),
            "options.iproc.shrink",
        ),
        (
            serde_json::json!({"iproc": {"poll_step": 0.0}}),
            "options.iproc.poll_step",
        ),
        (
            serde_json::json!({"iproc": {"poll_max_weights": 65}}),
            "options.iproc.poll_max_weights",
        ),
        (
            serde_json::json!({"feedback_weights": {"max_evaluations": 3}}),
            "options.feedback_weights",
        ),
        (serde_json::json!({"zeta": 0.1}), "options.zeta"),
        (
            serde_json::json!({"closed_loop": "lin"}),
            "options.closed_loop",
        ),
    ];
    for (options, field) in cases {
        assert_eq!(field_of(&with_options(base.clone(), options)), field);
    }
    // The zonotope deviation model is bounded: 3 substeps · 1000 · 1 generator of W > 2000.
    let mut fine = with_options(
        base.clone(),
        serde_json::json!({"iproc": {"deviation_shape": "zonotope", "deviation_substeps": 1000}}),
    );
    fine.substeps = 3;
    assert_eq!(field_of(&fine), "options.iproc.deviation_shape");
    let mut two_steps = base.clone();
    two_steps.steps = 2;
    assert_eq!(field_of(&two_steps), "steps");
    let mut roc = with_options(base, serde_json::json!({"iproc": {"max_iterations": 3}}));
    roc.algorithm = reachsynth::synth::problem::SynthAlgorithm::Roc;
    assert_eq!(field_of(&roc), "options.iproc");
}

/// Thesis Table 6.1, space rendezvous (w an acceleration, api/models.md): iPROC is valid and
/// below the thesis' iPROC csize 0.15 (ours 0.071 with 800 reach steps per substep and the
/// zonotope deviation model, 0.082 with the ellipsoid), its history obeys Alg. 6, and 200
/// simulated runs stay in the sets and U. About 5 min in release on a 2-core 2.6 GHz machine
/// (synthesis 4.7 min); run with
/// `cargo test --release --test iproc -- --ignored` (`reachsynth bench synth` runs it too).
#[test]
#[ignore = "release only: ~5 min optimized, far longer in debug"]
fn space_rendezvous_benchmark_is_verified() {
    benchmark_is_verified("space_rendezvous_iproc", 0.15, 11);
}

/// An example's iPROC result: valid, its history obeying Alg. 6, csize below `thesis_csize`,
/// and `verify` with 200 samples (seed `seed`) finding no violation.
fn benchmark_is_verified(example: &str, thesis_csize: f64, seed: u64) -> ControllerDocument {
    let doc = synthesize(&example_problem(example)).unwrap();
    assert!(doc.checks.valid, "{:?}", doc.checks);
    check_history(&doc);
    assert!(
        doc.metrics.csize < thesis_csize,
        "csize {}",
        doc.metrics.csize
    );
    let report = verify(&doc, 200, seed).unwrap();
    assert!(report.violations.is_empty(), "{:?}", report.violations);
    assert!(report.worst_input_violation <= 0.0);
    doc
}

/// Thesis Table 6.2, kinematic car: iPROC is valid and below the thesis' iPROC csize 0.13
/// (ours 0.1014 with the example's weight poll), its history obeys Alg. 6 (the car's phases
/// resume and its polls run in rounds, so this checks the restored radii and the polls), and
/// 200 simulated runs stay in the sets and U. About 4 min in release; run with
/// `cargo test --release --test iproc -- --ignored`.
#[test]
#[ignore = "release only: ~4 min optimized, far longer in debug"]
fn kinematic_car_benchmark_is_verified() {
    let doc = benchmark_is_verified("kinematic_car_iproc", 0.13, 12);
    let h = doc.metrics.feedback_trust_region.as_ref().unwrap();
    assert!(h.iterations.iter().any(|it| it.phase == Phase::Weights));
    assert!(h.iterations.iter().any(|it| it.poll.is_some()));
}
