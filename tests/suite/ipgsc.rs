//! iPGSC (thesis sec. 5.4): trust-region mechanics on a linear system (exact local model), the
//! Van der Pol benchmark against PGSC and the thesis, the original state constraints enforced
//! without adapted sets, progress and cancellation, and simulation checks of the documents.

use std::sync::Mutex;

use reachsynth::synth::hooks::{Cancel, Hooks, Progress, ProgressReport};
use reachsynth::synth::problem::{
    ControllerDocument, SynthesisProblem, synthesize, synthesize_with, verify,
};

fn example_problem(name: &str) -> SynthesisProblem {
    let path = format!(
        "{}/examples/problems/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The history invariants of Alg. 4 in a document: J never increases over accepted
/// iterations, every iteration starts from the last accepted J, γ stays in (0, 1], and the
/// reported cost is the last accepted one.
fn check_history(doc: &ControllerDocument) {
    assert_eq!(doc.metrics.trust_region.len(), doc.problem.steps);
    for step in &doc.metrics.trust_region {
        let mut cost = step.initial_cost;
        for it in &step.iterations {
            assert!(it.radius > 0.0 && it.radius <= 1.0, "{it:?}");
            assert!(it.next_radius > 0.0 && it.next_radius <= 1.0, "{it:?}");
            assert_eq!(it.cost_before, cost, "{it:?}");
            assert!((it.predicted_decrease - (it.cost_before - it.predicted_cost)).abs() < 1e-12);
            if it.accepted {
                let after = it.cost_after.unwrap();
                assert!(after < cost, "{it:?}");
                cost = after;
            }
        }
        assert_eq!(step.cost, cost);
    }
}

/// On a linear system with an affine template the parameterized set is exact, so the local
/// model equals the verified cost: the first step (from the GSC guess, which ignores X_f) is
/// accepted with the predicted cost, γ grows by c̄, and the loop then stops as stationary.
#[test]
fn linear_system_model_is_exact_and_the_radius_grows() {
    let p: SynthesisProblem = serde_json::from_str(
        r#"{
          "model": "double_integrator",
          "initial_set": {"type": "interval", "lower": [-0.1, -0.1], "upper": [0.1, 0.1]},
          "input_set": {"type": "interval", "lower": [-1], "upper": [1]},
          "final_set": {"type": "interval", "lower": [0.7, 0.15], "upper": [1.3, 0.45]},
          "target": [1.0, 0.0],
          "time_horizon": 2.0,
          "steps": 1,
          "substeps": 4,
          "algorithm": "ipgsc",
          "options": {"initial_guess": "gsc"}
        }"#,
    )
    .unwrap();
    let doc = synthesize(&p).unwrap();
    check_history(&doc);
    let tr = &doc.metrics.trust_region[0];
    let first = &tr.iterations[0];
    assert!(first.accepted, "{first:?}");
    let after = first.cost_after.unwrap();
    assert!(
        (first.predicted_cost - after).abs() < 1e-9 * (1.0 + after),
        "exact model: {first:?}"
    );
    let settings = doc.problem.options.trust_region;
    assert_eq!(first.radius, settings.initial_radius);
    // v(error ≈ 0) = c̄.
    let grown = (settings.initial_radius * settings.growth).min(1.0);
    assert!((first.next_radius - grown).abs() < 1e-9, "{first:?}");
    // The guess violated X_f (J includes σ times the violation); the result meets it.
    assert!(tr.initial_cost > 1.0 && tr.cost < 0.5, "{tr:?}");
    assert_eq!(tr.status.as_str(), "stationary");
    assert!(doc.checks.valid, "{:?}", doc.checks);
    assert!(doc.checks.final_set.as_ref().unwrap().satisfied);
}

/// Thesis sec. 5.4.6.2 (κ = 2, X_f enforced): csize no worse than the thesis' 0.67 and below
/// PGSC(κ = 2), X_f met, the history consistent, and 200 simulations inside the verified sets.
#[test]
fn van_der_pol_benchmark_beats_pgsc_and_is_verified() {
    let p = example_problem("vanderpol_ipgsc2");
    let doc = synthesize(&p).unwrap();
    check_history(&doc);
    assert!(doc.checks.valid, "{:?}", doc.checks);
    assert!(doc.checks.final_set.as_ref().unwrap().satisfied);
    let mut pgsc = example_problem("vanderpol_pgsc2");
    pgsc.final_set = p.final_set.clone();
    let pgsc_doc = synthesize(&pgsc).unwrap();
    assert!(
        doc.metrics.csize < pgsc_doc.metrics.csize && doc.metrics.csize <= 0.67,
        "iPGSC {} vs PGSC {}",
        doc.metrics.csize,
        pgsc_doc.metrics.csize
    );
    let report = verify(&doc, 200, 7).unwrap();
    assert!(report.violations.is_empty(), "{:?}", report.violations);
}

/// A state constraint that PGSC (no adapted sets) violates, x₂ ≥ −0.65 on Van der Pol, is met
/// by iPGSC with only the original X given, and simulations confirm it.
#[test]
fn state_constraints_are_enforced_without_adapted_sets() {
    let x: reachsynth::sets::Set =
        serde_json::from_str(r#"{"type": "hpolytope", "a": [[0, -1]], "b": [0.65]}"#).unwrap();
    let mut pgsc = example_problem("vanderpol_pgsc2");
    pgsc.state_constraints = Some(x.clone());
    let pgsc_doc = synthesize(&pgsc).unwrap();
    let pgsc_state = pgsc_doc.checks.state.as_ref().unwrap();
    assert!(
        !pgsc_state.satisfied && pgsc_state.margin < -0.05,
        "{pgsc_state:?}"
    );
    let mut p = example_problem("vanderpol_ipgsc2");
    p.state_constraints = Some(x);
    assert!(p.options.adapted_state_constraints.is_none());
    let doc = synthesize(&p).unwrap();
    check_history(&doc);
    let state = doc.checks.state.as_ref().unwrap();
    assert!(state.satisfied, "{:?}", doc.checks);
    assert!(doc.checks.valid);
    let report = verify(&doc, 200, 3).unwrap();
    assert!(report.violations.is_empty(), "{:?}", report.violations);
}

struct Recorder {
    reports: Mutex<Vec<ProgressReport>>,
    cancel_after: Option<(usize, Cancel)>,
}

impl Progress for Recorder {
    fn report(&self, r: &ProgressReport) {
        let mut reports = self.reports.lock().unwrap();
        reports.push(r.clone());
        if let Some((n, cancel)) = &self.cancel_after {
            let seen = reports.iter().filter(|r| r.phase == "trust_region").count();
            if seen >= *n {
                cancel.cancel();
            }
        }
    }
}

/// Every trust-region iteration is reported (with J, the decreases, γ, accepted) and equals
/// the document's history; cancelling after the first one stops the run.
#[test]
fn trust_region_progress_is_reported_and_cancellation_stops_the_run() {
    let p = example_problem("vanderpol_ipgsc2");
    let cancel = Cancel::new();
    let recorder = Recorder {
        reports: Mutex::new(Vec::new()),
        cancel_after: None,
    };
    let doc = synthesize_with(
        &p,
        Hooks {
            progress: &recorder,
            cancel: &cancel,
        },
    )
    .unwrap();
    let reports = recorder.reports.into_inner().unwrap();
    let reported: Vec<_> = reports
        .iter()
        .filter(|r| r.phase == "trust_region")
        .map(|r| r.trust_region.clone().unwrap())
        .collect();
    let kept: Vec<_> = doc
        .metrics
        .trust_region
        .iter()
        .flat_map(|s| s.iterations.clone())
        .collect();
    assert_eq!(reported, kept);
    assert!(!kept.is_empty());
    let cancel = Cancel::new();
    let recorder = Recorder {
        reports: Mutex::new(Vec::new()),
        cancel_after: Some((1, cancel.clone())),
    };
    let r = synthesize_with(
        &p,
        Hooks {
            progress: &recorder,
            cancel: &cancel,
        },
    );
    assert!(
        matches!(r, Err(reachsynth::synth::problem::SynthError::Cancelled)),
        "{r:?}"
    );
}

/// Bad trust-region settings are rejected with the field named.
#[test]
fn invalid_trust_region_settings_name_the_field() {
    let mut p = example_problem("vanderpol_ipgsc2");
    p.options.trust_region.shrink = 0.9;
    let e = reachsynth::synth::problem::prepare(&p).err().unwrap();
    assert!(
        e.to_string().starts_with("options.trust_region.shrink"),
        "{e}"
    );
    let mut p = example_problem("vanderpol_ipgsc2");
    p.options.sigma = Some(-1.0);
    let e = reachsynth::synth::problem::prepare(&p).err().unwrap();
    assert!(e.to_string().starts_with("options.sigma"), "{e}");
    let mut p = example_problem("vanderpol_ipgsc2");
    p.options.closed_loop = reachsynth::synth::ClosedLoopMethod::Lin;
    let e = reachsynth::synth::problem::prepare(&p).err().unwrap();
    assert!(e.to_string().starts_with("options.closed_loop"), "{e}");
}

/// Thesis sec. 5.4.6.1 (bicycle, κ = 1, X_f enforced): csize no worse than the thesis' 0.17,
/// X_f met, 200 simulations inside the verified sets. About 25 s in release; run with
/// `cargo test --release --test ipgsc -- --ignored` (`reachsynth bench synth` runs it too).
#[test]
#[ignore = "release only: ~25 s optimized, minutes in debug"]
fn bicycle_benchmark_is_verified() {
    let p = example_problem("bicycle_ipgsc1");
    let doc = synthesize(&p).unwrap();
    check_history(&doc);
    assert!(doc.checks.valid, "{:?}", doc.checks);
    assert!(doc.metrics.csize <= 0.17, "csize {}", doc.metrics.csize);
    let report = verify(&doc, 200, 11).unwrap();
    assert!(report.violations.is_empty(), "{:?}", report.violations);
}
