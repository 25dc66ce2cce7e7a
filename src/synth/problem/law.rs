//! The online law of a controller document, implemented once: the generator-space law
//! `u = c_Ū + G_Ū P^{(i,j)} β^E` with `β = G⁻¹(x_step − c)` (spec §11.3), and the feedback
//! law `u = u_ff(β) + K (x − x_ff)` of ROC and iPROC (6.1) with its online `x_ff`.

use crate::dynamics::{ExprModel, InputLaw, IntegratorSettings, PiecewiseConstant};
use crate::synth::core::result::{GeneratorSpaceLaw, LawError};
use nalgebra::DMatrix;

use super::build::tracking_integrators;
use super::document::ControllerDocument;

/// A controller document ready for online use: the model compiled once when the law needs
/// it (ROC, iPROC integrate `x_ff`).
pub struct OnlineLaw {
    pub doc: std::sync::Arc<ControllerDocument>,
    model: Option<ExprModel>,
}

impl OnlineLaw {
    pub fn new(doc: std::sync::Arc<ControllerDocument>) -> Result<OnlineLaw, LawError> {
        let model = match &doc.controller.continuous_feedback {
            Some(_) => Some(doc.problem.model.compile().map_err(LawError::Model)?),
            None => None,
        };
        Ok(OnlineLaw { doc, model })
    }

    /// See [`ControllerDocument::control`].
    pub fn control(&self, t: f64, x_step: &[f64], x: Option<&[f64]>) -> Result<Vec<f64>, LawError> {
        self.doc.control_with(self.model.as_ref(), t, x_step, x)
    }
}

/// The law of a ch. 6 controller along one run: `u(t, x) = u_ff^{(j)} + K^{(j)}(x − x_ff(t))`.
pub struct TrackingLaw {
    feedforward: Vec<Vec<f64>>,
    gains: Vec<DMatrix<f64>>,
    tc: f64,
    tracked: crate::dynamics::Trajectory,
}

impl TrackingLaw {
    fn substep(&self, t: f64) -> usize {
        ((t / self.tc).floor().max(0.0) as usize).min(self.gains.len() - 1)
    }
    /// `x_ff(t)`.
    pub fn tracked_state(&self, t: f64) -> Vec<f64> {
        self.tracked.at(t)
    }
}

impl InputLaw for TrackingLaw {
    fn dim(&self) -> usize {
        self.feedforward[0].len()
    }
    fn input(&self, t: f64, x: &[f64], out: &mut [f64]) {
        let j = self.substep(t);
        let xff = self.tracked.at(t);
        let k = &self.gains[j];
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.feedforward[j][i]
                + (0..x.len())
                    .map(|q| k[(i, q)] * (x[q] - xff[q]))
                    .sum::<f64>();
        }
    }
    fn breakpoints(&self) -> Vec<f64> {
        (1..self.gains.len()).map(|j| j as f64 * self.tc).collect()
    }
}

impl ControllerDocument {
    /// The online law (api/controller.md): `u` for time `t`, the state `x_step` measured at
    /// the start of the feedback step containing `t`, and (ROC, iPROC) the current state `x`.
    /// Piecewise-constant laws cost `O(n_x² + n_u n_x)`; ROC and iPROC also integrate `x_ff`
    /// over `[0, t]` (compile the model once with [`OnlineLaw`] for repeated calls).
    pub fn control(&self, t: f64, x_step: &[f64], x: Option<&[f64]>) -> Result<Vec<f64>, LawError> {
        match &self.controller.continuous_feedback {
            Some(_) => {
                let model = self.problem.model.compile().map_err(LawError::Model)?;
                self.control_with(Some(&model), t, x_step, x)
            }
            None => self.feedforward(t, x_step),
        }
    }

    fn control_with(
        &self,
        model: Option<&ExprModel>,
        t: f64,
        x_step: &[f64],
        x: Option<&[f64]>,
    ) -> Result<Vec<f64>, LawError> {
        // Validates t and x_step; the whole law for piecewise-constant controllers.
        let u_ff = self.feedforward(t, x_step)?;
        let (Some(_), Some(model)) = (&self.controller.continuous_feedback, model) else {
            return Ok(u_ff);
        };
        let x = x.ok_or(LawError::StateRequired)?;
        let n = x_step.len();
        if x.len() != n || x.iter().any(|v| !v.is_finite()) {
            return Err(LawError::State { field: "x", n });
        }
        let law = self.tracking_law(model, x_step, t.max(0.0))?;
        let mut u = u_ff;
        law.input(t, x, &mut u);
        Ok(u)
    }

    /// The tracking law of a run from `x_step` (ROC, iPROC), with `x_ff` integrated up to
    /// `until` and checked against the coarse run (api/controller.md).
    pub fn tracking_law(
        &self,
        model: &ExprModel,
        x_step: &[f64],
        until: f64,
    ) -> Result<TrackingLaw, LawError> {
        let c = &self.controller;
        let fb = c
            .continuous_feedback
            .as_ref()
            .ok_or(LawError::NoContinuousFeedback)?;
        let n = x_step.len();
        if fb.gains.len() != c.substeps
            || fb.tracking_tolerance.len() != n
            || fb.gains.iter().any(|k| k.iter().any(|row| row.len() != n))
        {
            return Err(LawError::FeedbackShape {
                substeps: c.substeps,
                n,
            });
        }
        let tc = c.substep_duration;
        let feedforward = (0..c.substeps)
            .map(|j| self.feedforward((j as f64 + 0.5) * tc, x_step))
            .collect::<Result<Vec<_>, _>>()?;
        let gains: Vec<DMatrix<f64>> = fb
            .gains
            .iter()
            .map(|k| DMatrix::from_row_iterator(k.len(), n, k.iter().flatten().cloned()))
            .collect();
        let signal = PiecewiseConstant {
            times: (0..c.substeps).map(|j| j as f64 * tc).collect(),
            values: feedforward.clone(),
        };
        let nw = crate::dynamics::Model::dims(model).disturbances;
        let w = PiecewiseConstant::constant(0.0, vec![0.0; nw]);
        let until = until.min(tc * c.substeps as f64);
        let (fine, coarse) = tracking_integrators(&fb.tracking_tolerance);
        let run = |s: &IntegratorSettings| {
            crate::dynamics::simulate(model, x_step, &signal, &w, 0.0, until, s)
                .map_err(LawError::Tracking)
        };
        let tracked = run(&fine)?;
        let check = run(&coarse)?;
        for k in 0..=16 {
            let t = until * k as f64 / 16.0;
            let (a, b) = (tracked.at(t), check.at(t));
            for i in 0..n {
                if (a[i] - b[i]).abs() > 0.1 * fb.tracking_tolerance[i] {
                    return Err(LawError::TrackingTolerance {
                        estimate: (a[i] - b[i]).abs(),
                        state: i,
                        t,
                        tolerance: fb.tracking_tolerance[i],
                    });
                }
            }
        }
        Ok(TrackingLaw {
            feedforward,
            gains,
            tc,
            tracked,
        })
    }

    /// The feedforward part of the law: `u` for time `t` and the state `x_step` measured at
    /// the start of the feedback step containing `t`. `O(n_x² + n_u n_x)`.
    pub fn feedforward(&self, t: f64, x_step: &[f64]) -> Result<Vec<f64>, LawError> {
        let c = &self.controller;
        let tf = c.step_duration * c.steps as f64;
        let tol = 1e-9 * tf.max(1.0);
        if !t.is_finite() || t < -tol || t > tf + tol {
            return Err(LawError::Time { t, horizon: tf });
        }
        let i = ((t / c.step_duration).floor().max(0.0) as usize).min(c.steps - 1);
        let local = t - i as f64 * c.step_duration;
        let j = ((local / c.substep_duration).floor().max(0.0) as usize).min(c.substeps - 1);
        let step = &c.feedback_steps[i];
        GeneratorSpaceLaw {
            center: &step.center,
            inverse_generators: &step.inverse_generators,
            exponents: c.exponents.as_deref(),
            parameters: &step.parameters,
            input_scaling: c
                .input_scaling
                .as_ref()
                .map(|s| (s.center.as_slice(), s.generators.as_slice())),
        }
        .eval(i, j, x_step)
    }
}
