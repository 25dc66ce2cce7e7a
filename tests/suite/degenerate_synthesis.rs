//! Every algorithm accepts degenerate initial sets (a point given as an interval of zero width,
//! a zonotope without generators, a flat set) and degenerate disturbance sets, and its
//! controller is verified by closed-loop simulation; degenerate final sets give an honest
//! `valid: false`, never a panic.

use crate::support::problems;

use problems::example_problem;
use reachsynth::sets::{Set, Zonotope};
use reachsynth::synth::problem::{SynthesisProblem, synthesize, verify};
use serde_json::{Value, json};

/// `p` with `initial_set` replaced by the JSON set `set`.
fn with_initial_set(mut p: SynthesisProblem, set: Value) -> SynthesisProblem {
    p.initial_set = serde_json::from_value(set).unwrap();
    p
}

/// The three degenerate variants of an initial set centred at `c`: a point as a zero-width
/// interval, a zonotope without generators, and a flat set (one generator / one zero-width
/// axis).
fn degenerate_initial_sets(c: &[f64], flat_generator: &[f64]) -> Vec<(&'static str, Value)> {
    vec![
        (
            "point interval",
            json!({"type": "interval", "lower": c, "upper": c}),
        ),
        (
            "zonotope without generators",
            json!({"type": "zonotope", "center": c, "generators": []}),
        ),
        (
            "flat zonotope",
            json!({"type": "zonotope", "center": c, "generators": [flat_generator]}),
        ),
    ]
}

/// Synthesizes `p`, asserts that it is valid, that the first time-point set contains the
/// initial set's centre, that the law at the centre is inside U, and that 60 sampled closed
/// loops (vertices of the initial set included) stay in the verified sets.
fn assert_verified(label: &str, p: &SynthesisProblem, c: &[f64]) {
    let doc = synthesize(p).unwrap_or_else(|e| panic!("{label}: {e}"));
    assert!(doc.checks.valid, "{label}: {:?}", doc.checks);
    let first = &doc.time_point_sets[0].set;
    assert!(
        first
            .contains_point(&nalgebra::DVector::from_column_slice(c))
            .unwrap(),
        "{label}: the initial state is outside the first verified set"
    );
    let u = doc.control(0.0, c, Some(c)).unwrap();
    let u_set = match &p.input_set {
        Set::Interval(b) => b.clone(),
        other => other.interval_hull().unwrap(),
    };
    for (k, uk) in u.iter().enumerate() {
        assert!(
            uk.is_finite() && *uk >= u_set.lower()[k] - 1e-9 && *uk <= u_set.upper()[k] + 1e-9,
            "{label}: u = {u:?} outside U"
        );
    }
    let report = verify(&doc, 60, 5).unwrap();
    assert!(
        report.violations.is_empty(),
        "{label}: {:?}",
        report.violations
    );
    assert!(report.worst_set_norm <= 1.0 + 1e-6, "{label}: {report:?}");
}

#[test]
fn piecewise_constant_algorithms_accept_points_and_flat_initial_sets() {
    for name in ["vanderpol_gsc", "vanderpol_pgsc1", "vanderpol_ipgsc2"] {
        for (kind, set) in degenerate_initial_sets(&[1.4, 2.4], &[0.6, 0.6]) {
            let p = with_initial_set(example_problem(name), set);
            assert_verified(&format!("{name}, {kind}"), &p, &[1.4, 2.4]);
        }
    }
}

#[test]
fn feedback_algorithms_accept_points_and_flat_initial_sets() {
    for name in ["tanks2_roc", "tanks2_iproc"] {
        for (kind, set) in degenerate_initial_sets(&[10.0, 10.0], &[1.0, 0.0]) {
            let p = with_initial_set(example_problem(name), set);
            assert_verified(&format!("{name}, {kind}"), &p, &[10.0, 10.0]);
        }
        // A flat box: one axis of zero width.
        let p = with_initial_set(
            example_problem(name),
            json!({"type": "interval", "lower": [9.0, 10.0], "upper": [11.0, 10.0]}),
        );
        assert_verified(&format!("{name}, flat interval"), &p, &[10.0, 10.0]);
    }
}

#[test]
fn point_disturbances_and_point_final_sets() {
    for name in ["tanks2_roc", "tanks2_iproc"] {
        let mut p = example_problem(name);
        p.disturbance_set = Some(Set::Zonotope(
            Zonotope::point(nalgebra::DVector::zeros(1)).unwrap(),
        ));
        assert_verified(&format!("{name}, point disturbance"), &p, &[10.0, 10.0]);
    }
    // A point final set cannot contain a reachable set of positive width: valid is false and
    // the failed check carries a negative margin.
    for name in ["vanderpol_gsc", "vanderpol_ipgsc2", "tanks2_roc"] {
        let mut p = example_problem(name);
        let t = p.target.clone();
        p.final_set = Some(
            serde_json::from_value(json!({"type": "interval", "lower": t, "upper": t})).unwrap(),
        );
        let doc = synthesize(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(!doc.checks.valid, "{name}");
        let f = doc.checks.final_set.as_ref().unwrap();
        assert!(!f.satisfied && f.margin < 0.0, "{name}: {f:?}");
    }
}

/// The radius floor of a degenerate set's parallelotope, and that a full-dimensional set keeps
/// Girard's parallelotope exactly.
#[test]
fn full_parallelotopes_of_degenerate_sets() {
    use nalgebra::{DMatrix, DVector};
    use reachsynth::sets::ReductionMethod;
    use reachsynth::synth::{MIN_RELATIVE_RADIUS, step_parallelotope};
    let point = Zonotope::point(DVector::from_vec(vec![1.4, -0.5])).unwrap();
    let p = step_parallelotope(&point).unwrap();
    assert_eq!(
        p.generators(),
        &DMatrix::from_diagonal(&DVector::from_vec(vec![
            1.4 * MIN_RELATIVE_RADIUS,
            MIN_RELATIVE_RADIUS
        ]))
    );
    let flat = Zonotope::from_columns(&[0.0, 3.0], &[&[2.0, 0.0], &[-1.0, 0.0]]).unwrap();
    let p = step_parallelotope(&flat).unwrap();
    assert_eq!(p.generators()[(0, 0)], 3.0);
    assert_eq!(p.generators()[(1, 1)], 3.0 * MIN_RELATIVE_RADIUS);
    assert!(p.generators().clone().try_inverse().is_some());
    let full = Zonotope::from_columns(&[1.0, 2.0], &[&[0.5, 0.1], &[0.2, -0.3]]).unwrap();
    assert_eq!(
        step_parallelotope(&full).unwrap(),
        full.reduce_to_parallelotope(ReductionMethod::Girard)
            .unwrap()
    );
}
