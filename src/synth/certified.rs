//! The online law served only inside its certificate: a control input is answered for a state
//! only when the state lies in the verified set of its time, and only when the input is finite
//! and inside `U`. Shared by `reachsynth control` and the service's `/control`.
//!
//! The certificate of a request `{t, x_step, x}`:
//! * `x_step`, the state measured at the start of feedback step `i = ⌊t/t_s⌋`, must lie in that
//!   step's parallelotope `X̄(i) = ⟨c, G⟩`, the set the closed loop of step `i` was verified from
//!   (sec. 5.2.5; ROC and iPROC have one step, `X̄(0)`). Its margin is `1 − ‖G⁻¹(x_step − c)‖∞`,
//!   exact (the document stores `G⁻¹`).
//! * `x`, the current state of a continuous law (ROC, iPROC), must lie in a verified
//!   time-interval set whose interval contains `t`. Its margin is `1 −` an upper bound of the
//!   factor norm (the minimum-2-norm factors, else the exact LP), so a reported margin is never
//!   larger than the true one.
//!
//! Tolerances: factor norms up to `1 + 1e-9` count as inside (the sets' own membership LPs accept
//! `1 + 1e-8`); `t` may exceed `[0, T]` by `1e-9·max(1, T)`; `u` may exceed a constraint of `U`
//! by `1e-9·(1 + |b_i|)` (rounding of the law's evaluation).

use std::sync::Arc;

use nalgebra::DVector;
use serde::Serialize;
use serde_json::Value;

use super::problem::validate::as_polytope;
use super::problem::{ControllerDocument, OnlineLaw};
use crate::sets::containment::FactorNormBound;
use crate::sets::{HPolytope, Set, Zonotope};

/// Factor norms up to `1 + FACTOR_TOL` are inside.
pub const FACTOR_TOL: f64 = 1e-9;

/// Most state entries of one request (no stored model has more states).
const MAX_STATE_LEN: usize = 100_000;

/// One request: the time, the state at the start of the current feedback step and, for
/// continuous laws, the current state.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
pub struct ControlRequest {
    pub t: f64,
    pub x_step: Vec<f64>,
    pub x: Option<Vec<f64>>,
}

/// Why a request gets no input; `field` is the request's member at fault (`t`, `x_step`, `x`),
/// or `None` when the stored controller itself is at fault.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
pub struct ControlError {
    pub field: Option<String>,
    pub message: String,
}

impl ControlError {
    fn at(field: &str, message: impl Into<String>) -> ControlError {
        ControlError {
            field: Some(field.to_string()),
            message: message.into(),
        }
    }
}

/// An answered request: the input and the margins of the certificate (`≥ 0`; `1` at the centre
/// of a set, `0` on its boundary, in factor units).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
pub struct ControlAnswer {
    pub u: Vec<f64>,
    /// The state lies in the verified set of its time (always `true` in an answer: a state
    /// outside gets an error instead).
    pub in_verified_set: bool,
    /// The smaller of the two margins.
    pub margin: f64,
    /// Feedback step `i` whose parallelotope holds `x_step`.
    pub step: usize,
    pub x_step_margin: f64,
    /// Continuous laws: the margin of `x` in the time-interval set of `t`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_margin: Option<f64>,
}

impl ControlRequest {
    /// Reads `{"t": number, "x_step": [numbers], "x": [numbers]?}`; an error names the member.
    pub fn from_json(v: &Value) -> Result<ControlRequest, ControlError> {
        let Value::Object(m) = v else {
            return Err(ControlError::at(
                "body",
                "a request is an object {\"t\", \"x_step\", \"x\"}",
            ));
        };
        if let Some(k) = m
            .keys()
            .find(|k| !matches!(k.as_str(), "t" | "x_step" | "x"))
        {
            return Err(ControlError::at(
                k,
                format!("unknown member `{k}`; a request has t, x_step and optionally x"),
            ));
        }
        let t = match m.get("t") {
            Some(Value::Number(n)) => n.as_f64().unwrap_or(f64::NAN),
            Some(_) => return Err(ControlError::at("t", "t must be a number")),
            None => return Err(ControlError::at("t", "t is required")),
        };
        let vector = |name: &str| -> Result<Option<Vec<f64>>, ControlError> {
            match m.get(name) {
                None | Some(Value::Null) => Ok(None),
                Some(Value::Array(a)) if a.len() <= MAX_STATE_LEN => a
                    .iter()
                    .map(Value::as_f64)
                    .collect::<Option<Vec<f64>>>()
                    .map(Some)
                    .ok_or_else(|| {
                        ControlError::at(name, format!("{name} must be an array of numbers"))
                    }),
                Some(_) => Err(ControlError::at(
                    name,
                    format!("{name} must be an array of at most {MAX_STATE_LEN} numbers"),
                )),
            }
        };
        let x_step =
            vector("x_step")?.ok_or_else(|| ControlError::at("x_step", "x_step is required"))?;
        let x = vector("x")?;
        Ok(ControlRequest { t, x_step, x })
    }
}

/// Why a document cannot be served.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CertifiedLawError {
    #[error("the controller failed its checks (valid: false); it is not served")]
    NotValid,
    #[error("the controller document is unusable: {0}")]
    Document(String),
}

/// A valid controller document ready to answer requests inside its certificate.
pub struct CertifiedLaw {
    law: OnlineLaw,
    input_set: HPolytope,
    /// `(t0, t1, Z, bound)` of every verified time-interval set (continuous laws only).
    intervals: Vec<(f64, f64, Zonotope, FactorNormBound)>,
}

impl CertifiedLaw {
    /// Refuses documents whose checks failed.
    pub fn new(doc: Arc<ControllerDocument>) -> Result<CertifiedLaw, CertifiedLawError> {
        if !doc.checks.valid {
            return Err(CertifiedLawError::NotValid);
        }
        let input_set = as_polytope("input_set", &doc.problem.input_set)
            .map_err(|e| CertifiedLawError::Document(e.to_string()))?;
        let c = &doc.controller;
        if c.steps == 0
            || c.feedback_steps.len() != c.steps
            || !(c.step_duration > 0.0 && c.step_duration.is_finite())
        {
            return Err(CertifiedLawError::Document(
                "its feedback steps do not match steps × step_duration".into(),
            ));
        }
        let n = c.feedback_steps[0].center.len();
        for (i, s) in c.feedback_steps.iter().enumerate() {
            let square = s.inverse_generators.len() == n
                && s.inverse_generators
                    .iter()
                    .all(|row| row.len() == n && row.iter().all(|v| v.is_finite()));
            if s.center.len() != n || !square {
                return Err(CertifiedLawError::Document(format!(
                    "feedback step {i} has no invertible parallelotope"
                )));
            }
        }
        let intervals = if c.continuous_feedback.is_some() {
            doc.time_interval_sets
                .iter()
                .map(|s| match &s.set {
                    Set::Zonotope(z) if z.dim() == n && !s.t.is_empty() => Ok((
                        s.t[0],
                        *s.t.last().unwrap_or(&s.t[0]),
                        z.clone(),
                        FactorNormBound::new(z),
                    )),
                    other => Err(CertifiedLawError::Document(format!(
                        "a time-interval set of type {} and dimension {} (expected a zonotope of dimension {n})",
                        other.type_name(),
                        other.dim()
                    ))),
                })
                .collect::<Result<Vec<_>, _>>()?
        } else {
            Vec::new()
        };
        let law = OnlineLaw::new(doc).map_err(|e| CertifiedLawError::Document(e.to_string()))?;
        Ok(CertifiedLaw {
            law,
            input_set,
            intervals,
        })
    }

    pub fn document(&self) -> &ControllerDocument {
        &self.law.doc
    }

    /// The input for `r`, or why there is none: `t` outside `[0, T]`, a state of the wrong
    /// length or with a non-finite entry, `x_step` outside its step's parallelotope, `x` outside
    /// the time-interval sets of `t` (continuous laws), or an input outside `U`.
    pub fn answer(&self, r: &ControlRequest) -> Result<ControlAnswer, ControlError> {
        let c = &self.law.doc.controller;
        let horizon = c.step_duration * c.steps as f64;
        let t_tol = 1e-9 * horizon.max(1.0);
        if !(r.t.is_finite() && r.t >= -t_tol && r.t <= horizon + t_tol) {
            return Err(ControlError::at(
                "t",
                format!(
                    "t = {} lies outside the verified horizon [0, {horizon}]",
                    r.t
                ),
            ));
        }
        let n = c.feedback_steps[0].center.len();
        let check_state = |name: &str, x: &[f64]| -> Result<(), ControlError> {
            if x.len() != n {
                return Err(ControlError::at(
                    name,
                    format!("{name} has {} entries; the system has {n} states", x.len()),
                ));
            }
            if let Some(k) = x.iter().position(|v| !v.is_finite()) {
                return Err(ControlError::at(name, format!("{name}[{k}] is not finite")));
            }
            Ok(())
        };
        check_state("x_step", &r.x_step)?;
        let step = ((r.t / c.step_duration).floor().max(0.0) as usize).min(c.steps - 1);
        let fs = &c.feedback_steps[step];
        let factor = fs
            .inverse_generators
            .iter()
            .map(|row| {
                row.iter()
                    .zip(r.x_step.iter().zip(&fs.center))
                    .map(|(a, (x, c))| a * (x - c))
                    .sum::<f64>()
                    .abs()
            })
            // A NaN (∞ − ∞ for huge states) is outside, not skipped as `f64::max` would.
            .map(|b| if b.is_nan() { f64::INFINITY } else { b })
            .fold(0.0, f64::max);
        if factor > 1.0 + FACTOR_TOL {
            return Err(ControlError::at(
                "x_step",
                format!(
                    "x_step lies outside the verified set of feedback step {step} (its parallelotope at t = {}): factor norm {factor:.6} > 1, margin {:.6}",
                    fs.t[0],
                    1.0 - factor
                ),
            ));
        }
        let x_step_margin = 1.0 - factor;
        let x_margin = if c.continuous_feedback.is_some() {
            let x = r.x.as_deref().ok_or_else(|| {
                ControlError::at(
                    "x",
                    "x, the current state, is required by this controller (ROC, iPROC)",
                )
            })?;
            check_state("x", x)?;
            Some(self.interval_margin(r.t, x)?)
        } else {
            None
        };
        let u = self
            .law
            .control(r.t, &r.x_step, r.x.as_deref())
            .map_err(|message| ControlError {
                field: None,
                message: message.to_string(),
            })?;
        let u_field = if x_margin.is_some() { "x" } else { "x_step" };
        if let Some(k) = u.iter().position(|v| !v.is_finite()) {
            return Err(ControlError::at(
                u_field,
                format!("the law's input u[{k}] is not finite for this state"),
            ));
        }
        let a = self.input_set.a();
        let b = self.input_set.b();
        let uv = DVector::from_column_slice(&u);
        for i in 0..a.nrows() {
            let excess = a.row(i).dot(&uv.transpose()) - b[i];
            if excess > 1e-9 * (1.0 + b[i].abs()) {
                return Err(ControlError::at(
                    u_field,
                    format!(
                        "the law's input {u:?} lies outside U (constraint {i} exceeded by {excess:.3e})"
                    ),
                ));
            }
        }
        let margin = x_margin.map_or(x_step_margin, |m| m.min(x_step_margin));
        Ok(ControlAnswer {
            u,
            in_verified_set: true,
            margin,
            step,
            x_step_margin,
            x_margin,
        })
    }

    /// The best margin of `x` over the time-interval sets whose interval contains `t`.
    fn interval_margin(&self, t: f64, x: &[f64]) -> Result<f64, ControlError> {
        let x = DVector::from_column_slice(x);
        let tol = 1e-9 * t.abs().max(1.0);
        let mut best: Option<f64> = None;
        for (t0, t1, z, bound) in &self.intervals {
            if t < t0 - tol || t > t1 + tol {
                continue;
            }
            let norm = match bound.upper(&x) {
                Some(u) if u <= 1.0 => u,
                _ => z.factor_norm_of(&x).unwrap_or(f64::INFINITY),
            };
            let norm = if norm.is_nan() { f64::INFINITY } else { norm };
            best = Some(best.map_or(1.0 - norm, |b: f64| b.max(1.0 - norm)));
        }
        match best {
            Some(m) if m >= -FACTOR_TOL => Ok(m),
            Some(m) => Err(ControlError::at(
                "x",
                format!("x lies outside the verified time-interval set of t = {t}: margin {m:.6}"),
            )),
            None => Err(ControlError::at(
                "t",
                format!("no verified time-interval set covers t = {t}"),
            )),
        }
    }
}
