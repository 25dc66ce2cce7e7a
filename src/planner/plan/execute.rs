//! Executing a plan (api/planner.md, "Executing a plan"): the law of the active step evaluated
//! at a world-frame state.
//!
//! Step `k` is placed by `x_world = M x + d` and starts at `s_k`. For a request at world time
//! `t` with world states `x_step` (at the start of the current feedback step) and `x` (now):
//! 1. the active step is the last `k` with `s_k ≤ t` (the plan's end belongs to the last step);
//! 2. the states are moved into the primitive's frame, `x_frame = Mᵀ(x_world − d)` (`M` is
//!    orthogonal), and the time into its clock, `t − s_k`;
//! 3. the primitive's certified law answers in its frame — and refuses a state outside its
//!    verified sets, exactly as `/v1/primitives/{id}/control`;
//! 4. the input is the world input: translations and rotations of the invariance leave the
//!    inputs unchanged (`f(Mx + d, u, w) = M f(x, u, w)`), and a mirror image is a primitive
//!    of its own whose stored law already maps the input (`u = S_u·u_original(S_x x)`).

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::Transform;
use crate::dynamics::Invariance;
use crate::synth::certified::{CertifiedLaw, ControlAnswer, ControlError, ControlRequest};

/// One step of a plan as the executor needs it: its primitive's law and its placement.
#[derive(Clone)]
pub struct ExecutableStep {
    pub primitive: String,
    pub transform: Transform,
    pub start_time: f64,
    pub duration: f64,
    pub law: Arc<CertifiedLaw>,
}

/// The answer at a world-frame state.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
pub struct PlanControlAnswer {
    /// The active step of the plan (0-based) and its primitive (`step` is the primitive's
    /// feedback step, as in `/v1/primitives/{id}/control`).
    pub plan_step: usize,
    pub primitive: String,
    /// The time in the primitive's clock.
    pub local_time: f64,
    /// `x` (or `x_step` for piecewise-constant laws) in the primitive's frame.
    pub frame_state: Vec<f64>,
    #[serde(flatten)]
    pub control: ControlAnswer,
}

/// The step active at world time `t` (module docs), if `t` lies in the plan's span (with a
/// tolerance of `1e-9·max(1, |t|)`).
pub fn active_step(steps: &[(f64, f64)], t: f64) -> Option<usize> {
    let tol = 1e-9 * t.abs().max(1.0);
    let (first, last) = (steps.first()?, steps.last()?);
    if !t.is_finite() || t < first.0 - tol || t > last.0 + last.1 + tol {
        return None;
    }
    Some(steps.iter().rposition(|s| s.0 <= t + tol).unwrap_or(0))
}

/// `Mᵀ(x − d)`.
pub fn to_frame(m: &DMatrix<f64>, d: &DVector<f64>, x: &[f64]) -> Vec<f64> {
    let local = m.transpose() * (DVector::from_column_slice(x) - d);
    local.iter().copied().collect()
}

/// The input of the plan at a world-frame request (module docs).
pub fn control(
    inv: &Invariance,
    steps: &[ExecutableStep],
    r: &ControlRequest,
) -> Result<PlanControlAnswer, ControlError> {
    let spans: Vec<(f64, f64)> = steps.iter().map(|s| (s.start_time, s.duration)).collect();
    let k = active_step(&spans, r.t).ok_or_else(|| ControlError {
        field: Some("t".into()),
        message: match (spans.first(), spans.last()) {
            (Some(a), Some(b)) => format!(
                "t = {} lies outside the plan's span [{}, {}]",
                r.t,
                a.0,
                b.0 + b.1
            ),
            _ => "the plan has no step".into(),
        },
    })?;
    let s = &steps[k];
    let n = r.x_step.len();
    let (m, d) = s.transform.map(inv, n).map_err(|message| ControlError {
        field: None,
        message: format!("step {k}: {message}"),
    })?;
    // Checked before the move into the frame (which needs n entries); the law checks the
    // moved states against its verified sets.
    let finite_state = |name: &str, x: &[f64]| -> Result<(), ControlError> {
        if x.len() != d.len() || x.iter().any(|v| !v.is_finite()) {
            return Err(ControlError {
                field: Some(name.into()),
                message: format!("{name} needs {} finite entries", d.len()),
            });
        }
        Ok(())
    };
    finite_state("x_step", &r.x_step)?;
    if let Some(x) = &r.x {
        finite_state("x", x)?;
    }
    let local = ControlRequest {
        t: r.t - s.start_time,
        x_step: to_frame(&m, &d, &r.x_step),
        x: r.x.as_ref().map(|x| to_frame(&m, &d, x)),
    };
    let control = s.law.answer(&local)?;
    Ok(PlanControlAnswer {
        plan_step: k,
        primitive: s.primitive.clone(),
        local_time: local.t,
        frame_state: local.x.clone().unwrap_or(local.x_step.clone()),
        control,
    })
}

/// A stored plan ready to answer control requests: each step's certified law and placement.
pub struct PlanExecutor {
    invariance: Invariance,
    steps: Vec<ExecutableStep>,
}

/// Why an answer's plan cannot be executed over a planning library.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExecutorError {
    /// The answer found no plan.
    #[error("the answer holds no plan")]
    NoPlan,
    /// A step names a primitive the library does not hold.
    #[error("primitive {0} is not in the library")]
    UnknownPrimitive(String),
    /// A step's primitive has no certified law (it is not valid).
    #[error("primitive {primitive}: {source}")]
    Law {
        primitive: String,
        source: crate::synth::certified::CertifiedLawError,
    },
}

impl PlanExecutor {
    /// From the steps of a plan, in order.
    pub fn new(invariance: Invariance, steps: Vec<ExecutableStep>) -> PlanExecutor {
        PlanExecutor { invariance, steps }
    }

    /// The executor of an answer's plan over a planning library (laws of its primitives).
    pub fn from_answer(
        lib: &super::PlanningLibrary,
        answer: &super::PlanAnswer,
    ) -> Result<PlanExecutor, ExecutorError> {
        if answer.status != super::PlanStatus::Found {
            return Err(ExecutorError::NoPlan);
        }
        let steps = answer
            .steps
            .iter()
            .map(|s| {
                let k = lib
                    .index_of(&s.primitive)
                    .ok_or_else(|| ExecutorError::UnknownPrimitive(s.primitive.clone()))?;
                let p = lib.primitive(k);
                let law = CertifiedLaw::new(Arc::clone(&p.document)).map_err(|source| {
                    ExecutorError::Law {
                        primitive: s.primitive.clone(),
                        source,
                    }
                })?;
                Ok(ExecutableStep {
                    primitive: s.primitive.clone(),
                    transform: s.transform.clone(),
                    start_time: s.start_time,
                    duration: p.duration,
                    law: Arc::new(law),
                })
            })
            .collect::<Result<Vec<_>, ExecutorError>>()?;
        Ok(PlanExecutor::new(lib.invariance.clone(), steps))
    }

    /// [`control`] over the plan's steps.
    pub fn control(&self, r: &ControlRequest) -> Result<PlanControlAnswer, ControlError> {
        control(&self.invariance, &self.steps, r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn active_steps_by_hand() {
        let steps = [(10.0, 1.0), (11.0, 2.0), (13.0, 1.0)];
        assert_eq!(active_step(&steps, 9.0), None);
        assert_eq!(active_step(&steps, 10.0), Some(0));
        assert_eq!(active_step(&steps, 10.99), Some(0));
        // A switching time belongs to the step that starts there.
        assert_eq!(active_step(&steps, 11.0), Some(1));
        assert_eq!(active_step(&steps, 13.5), Some(2));
        // The end belongs to the last step.
        assert_eq!(active_step(&steps, 14.0), Some(2));
        assert_eq!(active_step(&steps, 14.1), None);
        assert_eq!(active_step(&steps, f64::NAN), None);
        assert_eq!(active_step(&[], 0.0), None);
    }
}
