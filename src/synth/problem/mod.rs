//! The reach-avoid problem format and the controller document of `reachsynth synth`
//! (`api/problem.md`, `api/controller.md`).
//!
//! [`format`](mod@format): the problem as written; [`validate`]: its validation into an algorithm's problem,
//! with [`options`] the options of its algorithm;
//! [`build`]: the document from a result; [`document`]: the document; [`law`]: the online law;
//! [`sampled`]: sampled checks of a document.

use crate::synth::core::problem::AlgorithmError;
use crate::synth::gsc::gsc_with;
use crate::synth::hooks::{Hooks, no_hooks};
use crate::synth::ipgsc::ipgsc_with;
use crate::synth::iproc::iproc_with;
use crate::synth::pgsc::pgsc_with;
use crate::synth::roc::roc_with;

use self::build::{document, feedback_document};

pub mod build;
pub mod document;
pub mod format;
pub mod law;
pub mod options;
pub mod sampled;
pub mod validate;

pub use self::document::{
    CONTROLLER_FORMAT, CONTROLLER_FORMAT_VERSION, Check, Checks, ContinuousFeedback,
    ControllerData, ControllerDocument, Derivation, DerivationKind, FeedbackStep, InputScaling,
    Metrics,
};
pub use self::format::{SynthAlgorithm, SynthOptions, SynthesisProblem, default_sigma};
pub use self::law::{OnlineLaw, TrackingLaw};
pub use self::options::{ALGORITHM_SPECIFIC_OPTIONS, AlgorithmOptions, DEFAULT_INPUT_TIGHTENING};
pub use self::sampled::{SampleError, SampleEvent, VerifyReport, closed_loop_samples, verify};
pub use self::validate::{MAX_SUBSTEPS, PreparedProblem, dry_run, prepare};
pub use crate::synth::records::{NlpReport, TrustRegionReport};

/// Synthesis failures (problem errors name the field).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SynthError {
    #[error("{field}: {message}")]
    Field { field: String, message: String },
    #[error("{0}")]
    Failed(String),
    #[error("cancelled")]
    Cancelled,
}

/// Runs a synthesis problem and builds its document. Checks are evaluated on the verified sets;
/// a controller that fails one is returned with `checks.valid = false`.
pub fn synthesize(p: &SynthesisProblem) -> Result<ControllerDocument, SynthError> {
    no_hooks(|h| synthesize_with(p, h))
}

/// [`synthesize`] with progress reports and cancellation ([`SynthError::Cancelled`]).
pub fn synthesize_with(
    p: &SynthesisProblem,
    hooks: Hooks,
) -> Result<ControllerDocument, SynthError> {
    let start = std::time::Instant::now();
    let prepared = prepare(p)?;
    let failed = |e: AlgorithmError| match e {
        AlgorithmError::Cancelled { .. } => SynthError::Cancelled,
        e => SynthError::Failed(e.to_string()),
    };
    let (r, history) = match &prepared.algorithm {
        AlgorithmOptions::Gsc(go) => {
            gsc_with(&prepared.problem, go, hooks).map(|r| (r, Vec::new()))
        }
        AlgorithmOptions::Pgsc(po) => {
            pgsc_with(&prepared.problem, po, hooks).map(|r| (r, Vec::new()))
        }
        AlgorithmOptions::Ipgsc(io) => ipgsc_with(&prepared.problem, io, hooks),
        AlgorithmOptions::Roc(ro) => {
            let r = roc_with(&prepared.problem, ro, hooks).map_err(failed)?;
            return Ok(feedback_document(p, &r, start));
        }
        AlgorithmOptions::Iproc(io) => {
            let (r, history) = iproc_with(&prepared.problem, io, hooks).map_err(failed)?;
            let mut doc = feedback_document(p, &r, start);
            doc.metrics.seconds_param_reach = Some(history.seconds_param_reach);
            doc.metrics.seconds_nlp = Some(history.seconds_nlp);
            doc.metrics.feedback_trust_region = Some(history);
            return Ok(doc);
        }
    }
    .map_err(failed)?;
    let mut doc = document(
        p,
        &r,
        &prepared.problem.input_set,
        prepared.state_set.as_ref(),
        prepared.final_set.as_ref(),
        start,
    );
    doc.metrics.trust_region = history;
    Ok(doc)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The GSC car problem of the successor test with the car's symmetries declared.
    fn car_problem(model: serde_json::Value) -> serde_json::Value {
        serde_json::json!({
            "model": model,
            "initial_set": {"type": "interval", "lower": [9.6, -0.08, -0.5, -0.5],
                                                "upper": [10.4, 0.08, 0.5, 0.5]},
            "input_set": {"type": "interval", "lower": [-9.81, -0.8], "upper": [9.81, 0.8]},
            "disturbance_set": {"type": "zonotope", "center": [0.5, 0.0],
                                "generators": [[0.1, 0.0], [0.05, 0.01], [0.0, 0.02], [0.05, -0.01]]},
            "target": [10.0, 0.3, 9.85, 1.49],
            "time_horizon": 1.0, "steps": 2, "substeps": 4,
            "algorithm": "gsc",
            "invariance": {"translation": [2, 3], "rotation": {"angle": 1, "position": [2, 3]},
                           "mirror": {"states": [1, 3], "inputs": [1], "disturbances": [1]}},
        })
    }

    fn prepared(v: serde_json::Value) -> Result<PreparedProblem, SynthError> {
        prepare(&serde_json::from_value(v).unwrap())
    }

    fn field_of(r: Result<PreparedProblem, SynthError>) -> String {
        match r {
            Err(SynthError::Field { field, message }) => format!("{field}: {message}"),
            Err(e) => panic!("not a field error: {e}"),
            Ok(_) => panic!("accepted"),
        }
    }

    #[test]
    fn declared_symmetries_are_checked_against_the_model() {
        if let Err(e) = prepared(car_problem("kinematic_car".into())) {
            panic!("{e}");
        }
        let mut spec =
            serde_json::to_value(crate::dynamics::builtin_spec("kinematic_car", None).unwrap())
                .unwrap();
        spec["dynamics"][3] = "v*sin(psi) - 0.2*sy".into();
        let e = field_of(prepared(car_problem(spec.clone())));
        assert!(e.starts_with("invariance.translation: "), "{e}");
        assert!(e.contains("dynamics[3]"), "{e}");
        spec["dynamics"][3] = "v*sin(psi)".into();
        spec["dynamics"][1] = "omega + 0.1*omega^2 + w2".into();
        let e = field_of(prepared(car_problem(spec)));
        assert!(e.starts_with("invariance.mirror: "), "{e}");
        assert!(e.contains("dynamics[1]"), "{e}");
    }

    #[test]
    fn a_mirror_needs_symmetric_input_and_disturbance_sets() {
        let mut p = car_problem("kinematic_car".into());
        p["input_set"]["lower"][1] = (-0.7).into();
        let e = field_of(prepared(p));
        assert!(e.starts_with("input_set: must be symmetric"), "{e}");
        let mut p = car_problem("kinematic_car".into());
        p["disturbance_set"]["center"][1] = 0.01.into();
        assert!(field_of(prepared(p)).starts_with("disturbance_set: "));
        // A zonotope whose mirrored generators are not its own (up to sign): refused.
        let mut p = car_problem("kinematic_car".into());
        p["disturbance_set"]["generators"] = serde_json::json!([[0.1, 0.0], [0.05, 0.01]]);
        assert!(field_of(prepared(p)).starts_with("disturbance_set: "));
        // The acceleration (not mirrored) may be asymmetric.
        let mut p = car_problem("kinematic_car".into());
        p["input_set"]["lower"][0] = (-5.0).into();
        assert!(prepared(p).is_ok());
    }
}
