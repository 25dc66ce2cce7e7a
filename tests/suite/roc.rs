//! ROC (thesis sec. 6.2): the tank benchmark end to end (valid, better than the feedforward
//! alone and than the thesis, 200 simulations inside the sets), the weight search's history,
//! the closed loop without disturbance (the feedback then changes nothing), the online law
//! `u_ff + K(x − x_ff)`, and option errors.

use reachsynth::dynamics::{IntegratorSettings, Model, ModelRef, PiecewiseConstant, simulate};
use reachsynth::synth::problem::{
    ControllerDocument, SynthError, SynthesisProblem, synthesize, verify,
};

use crate::support::problems;
use problems::{example_problem, with_options};

/// The search's history: every poll starts from the incumbent, moves only on a decrease by
/// more than µ·cost, and the document's weights and cost are the last incumbent's.
fn check_history(doc: &ControllerDocument) {
    let h = &doc.metrics.feedback_weights;
    let mu = doc.problem.options.feedback_weights.tolerance;
    assert!(!h.is_empty());
    let mut cost = h[0].cost_before;
    for it in h {
        assert_eq!(it.cost_before, cost, "{it:?}");
        if it.accepted {
            let c = it.best_neighbour_cost.unwrap();
            assert!(cost.is_none_or(|b| c < b * (1.0 - mu)), "{it:?}");
            cost = Some(c);
        } else if let (Some(c), Some(b)) = (it.best_neighbour_cost, cost) {
            assert!(c >= b * (1.0 - mu) - 1e-9 * b.abs().max(1.0), "{it:?}");
        }
    }
    let fb = doc.controller.continuous_feedback.as_ref().unwrap();
    let last = h.last().unwrap();
    assert_eq!(fb.q, last.q);
    assert_eq!(fb.r, last.r);
    assert_eq!(fb.q[0], 1.0, "q₁ is fixed");
    // Without constraint violations the search's cost is csize.
    if doc.checks.valid {
        assert!((cost.unwrap() - doc.metrics.csize).abs() < 1e-12);
    }
}

/// Thesis Table 6.4, two tanks: ROC is valid, beats the feedforward alone (GSC on the same
/// problem) and the thesis' ROC csize 0.48, and 200 simulated runs stay in the sets and U.
#[test]
fn two_tanks_end_to_end() {
    let p = with_options(
        example_problem("tanks2_roc"),
        serde_json::json!({"reach_steps_per_substep": 10, "feedback_weights": {"min_step": 0.5}}),
    );
    let doc = synthesize(&p).unwrap();
    assert!(doc.checks.valid, "{:?}", doc.checks);
    check_history(&doc);
    assert_eq!(doc.controller.kind, "roc");
    assert_eq!(doc.problem.options.input_tightening, Some(0.9));
    let mut gsc = p.clone();
    gsc.algorithm = reachsynth::synth::problem::SynthAlgorithm::Gsc;
    gsc.options =
        serde_json::from_value(serde_json::json!({"reach_steps_per_substep": 10})).unwrap();
    let ff = synthesize(&gsc).unwrap();
    assert!(
        doc.metrics.csize < 0.5 * ff.metrics.csize,
        "ROC {} vs feedforward only {}",
        doc.metrics.csize,
        ff.metrics.csize
    );
    assert!(doc.metrics.csize < 0.48, "csize {}", doc.metrics.csize);
    let report = verify(&doc, 200, 7).unwrap();
    assert!(report.violations.is_empty(), "{:?}", report.violations);
    assert!(report.worst_set_norm <= 1.0 + 1e-7);
    assert!(report.worst_input_violation <= 0.0);
    assert_eq!(report.checked_inputs, 200 * (24 * 2 + 1));
}

/// Opportunistic polls (opt-in) keep the search's rules (µ-decrease, incumbent) and run fewer
/// closed loops per poll than full polls from the same start.
#[test]
fn opportunistic_polls_keep_the_rules_with_fewer_closed_loops() {
    let run = |opportunistic: bool| {
        let p = with_options(
            example_problem("tanks2_roc"),
            serde_json::json!({"reach_steps_per_substep": 10,
                               "feedback_weights": {"min_step": 0.5, "threads": 2,
                                                    "opportunistic": opportunistic}}),
        );
        synthesize(&p).unwrap()
    };
    let (full, opp) = (run(false), run(true));
    for doc in [&full, &opp] {
        assert!(doc.checks.valid, "{:?}", doc.checks);
        check_history(doc);
    }
    let per_poll = |doc: &ControllerDocument| {
        let h = &doc.metrics.feedback_weights;
        h.iter().map(|it| it.evaluations).sum::<usize>() as f64 / h.len() as f64
    };
    assert!(
        per_poll(&opp) < per_poll(&full),
        "{} vs {}",
        per_poll(&opp),
        per_poll(&full)
    );
    // The first poll of both starts at the same incumbent; an accepted opportunistic one
    // stops after its first improving round of two.
    let (f0, o0) = (
        &full.metrics.feedback_weights[0],
        &opp.metrics.feedback_weights[0],
    );
    assert_eq!(f0.cost_before, o0.cost_before);
    if o0.accepted {
        assert!(o0.evaluations <= f0.evaluations);
    }
}

/// Without disturbance `x = x_ff`: the feedback never acts, so the closed loop's final set is
/// the feedforward's (GSC's verified set with the same LP, Ũ = U) up to reachability errors.
#[test]
fn without_disturbance_the_feedback_changes_nothing() {
    let mut p = with_options(
        example_problem("tanks2_roc"),
        serde_json::json!({"reach_steps_per_substep": 10, "input_tightening": 1.0,
                           "feedback_weights": {"max_evaluations": 1, "r_initial": [10.0]}}),
    );
    p.disturbance_set = None;
    let doc = synthesize(&p).unwrap();
    let mut gsc = p.clone();
    gsc.algorithm = reachsynth::synth::problem::SynthAlgorithm::Gsc;
    gsc.options =
        serde_json::from_value(serde_json::json!({"reach_steps_per_substep": 10})).unwrap();
    let ff = synthesize(&gsc).unwrap();
    let (a, b) = (doc.metrics.csize, ff.metrics.csize);
    // The feedback also damps the over-approximation error of x (not that of x_ff), so the
    // closed loop may be a little tighter than the feedforward's own set (0.0188 vs 0.0209).
    assert!(a <= 1.03 * b && a >= 0.8 * b, "ROC {a} vs GSC {b}");
    // Same feedforward parameters.
    let pa = &doc.controller.feedback_steps[0].parameters;
    let pb = &ff.controller.feedback_steps[0].parameters;
    for (x, y) in pa
        .iter()
        .flatten()
        .flatten()
        .zip(pb.iter().flatten().flatten())
    {
        assert!((x - y).abs() < 1e-9, "{x} vs {y}");
    }
}

/// `u(t, x) = u_ff^{(j)}(x_step) + K^{(j)}(x − x_ff(t))`, with x_ff from an independent
/// simulation of the undisturbed system under the feedforward.
#[test]
fn online_law_tracks_the_feedforward_trajectory() {
    let p = with_options(
        example_problem("tanks2_roc"),
        serde_json::json!({"reach_steps_per_substep": 10, "feedback_weights": {"max_evaluations": 1, "r_initial": [10.0]}}),
    );
    let doc = synthesize(&p).unwrap();
    let x_step = [9.4, 10.7];
    let tc = doc.controller.substep_duration;
    let u0 = doc.feedforward(0.5 * tc, &x_step).unwrap();
    let u1 = doc.feedforward(1.5 * tc, &x_step).unwrap();
    let model = serde_json::from_str::<ModelRef>(r#"{"builtin": "tanks", "n": 2}"#)
        .unwrap()
        .compile()
        .unwrap();
    let t = 1.3 * tc;
    let xff = simulate(
        &model,
        &x_step,
        &PiecewiseConstant {
            times: vec![0.0, tc],
            values: vec![u0.clone(), u1.clone()],
        },
        &PiecewiseConstant::constant(0.0, vec![0.0]),
        0.0,
        t,
        &IntegratorSettings {
            rtol: 1e-12,
            atol: 1e-14,
            ..Default::default()
        },
    )
    .unwrap()
    .final_state()
    .to_vec();
    assert_eq!(model.dims().states, 2);
    let u = doc.control(t, &x_step, Some(&xff)).unwrap();
    assert!((u[0] - u1[0]).abs() < 1e-7, "{u:?} vs {u1:?}");
    let k = &doc.controller.continuous_feedback.as_ref().unwrap().gains[1];
    let d = [0.03, -0.05];
    let x = [xff[0] + d[0], xff[1] + d[1]];
    let u = doc.control(t, &x_step, Some(&x)).unwrap();
    let want = u1[0] + k[0][0] * d[0] + k[0][1] * d[1];
    assert!((u[0] - want).abs() < 1e-7, "{} vs {want}", u[0]);
    // The gain is a stabilizing LQR gain: it feeds the level of tank 1 back negatively.
    assert!(k[0][0] < 0.0);
    let e = doc.control(t, &x_step, None).unwrap_err();
    assert_eq!(e, reachsynth::synth::LawError::StateRequired);
    assert!(e.to_string().starts_with("x:"), "{e}");
}

#[test]
fn roc_options_are_validated() {
    let field_of = |p: &SynthesisProblem| match synthesize(p) {
        Err(SynthError::Field { field, .. }) => field,
        other => panic!("{other:?}"),
    };
    let base = example_problem("tanks2_roc");
    let mut p = base.clone();
    p.steps = 2;
    assert_eq!(field_of(&p), "steps");
    let p = with_options(
        base.clone(),
        serde_json::json!({"input_tightening": 0.5,
            "tightened_input_set": {"type": "interval", "lower": [0.5], "upper": [1.5]}}),
    );
    assert_eq!(field_of(&p), "options.input_tightening");
    let p = with_options(base.clone(), serde_json::json!({"input_tightening": 1.5}));
    assert_eq!(field_of(&p), "options.input_tightening");
    let p = with_options(
        base.clone(),
        serde_json::json!({"feedback_weights": {"q_bounds": [2.0, 10.0]}}),
    );
    assert_eq!(field_of(&p), "options.feedback_weights.q_bounds");
    let p = with_options(
        base.clone(),
        serde_json::json!({"tracking_tolerance": [1e-6]}),
    );
    assert_eq!(field_of(&p), "options.tracking_tolerance");
    let mut p = with_options(base, serde_json::json!({"input_tightening": 0.5}));
    p.algorithm = reachsynth::synth::problem::SynthAlgorithm::Gsc;
    assert_eq!(field_of(&p), "options.input_tightening");
}
