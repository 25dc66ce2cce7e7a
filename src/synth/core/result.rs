//! The generator-space controller that GSC, PGSC and iPGSC return, with its verified
//! closed-loop sets.

use crate::sets::{HPolytope, Zonotope};
use nalgebra::{DMatrix, DVector};

use crate::synth::core::closed_loop::{ClosedLoopStep, containment_margin};
use crate::synth::core::polynomial::Template;
use crate::synth::core::reference::ReferenceTrajectory;
use crate::synth::records::NlpReport;

/// Why the online law (spec §11.3, thesis (6.1)) gave no input: an argument out of range or
/// a document whose data does not fit together.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LawError {
    /// A state argument (`x_step`, `x`) of the wrong size or not finite.
    #[error("{field} needs {n} finite entries")]
    State { field: &'static str, n: usize },
    /// A ch. 6 law called without the current state.
    #[error("x: the current state is required by this controller (ROC, iPROC)")]
    StateRequired,
    /// A time outside the horizon.
    #[error("t = {t} outside [0, {horizon}]")]
    Time { t: f64, horizon: f64 },
    /// A feedback step the controller does not have.
    #[error("feedback step {0} out of range")]
    StepOutOfRange(usize),
    /// A feedback step without parameters for a substep.
    #[error("feedback step {step} has no parameters for substep {substep}")]
    MissingParameters { step: usize, substep: usize },
    /// Parameter rows or exponents of the wrong length.
    #[error("feedback step {step}: parameter rows need {monomials} entries and exponents {n}")]
    ParameterShape {
        step: usize,
        monomials: usize,
        n: usize,
    },
    /// An input scaling whose sizes do not fit the parameters.
    #[error("input_scaling does not match the parameters")]
    InputScaling,
    /// A parallelotope without an inverse.
    #[error("degenerate parallelotope")]
    DegenerateParallelotope,
    /// A law without continuous feedback asked for its tracking law.
    #[error("the controller has no continuous feedback")]
    NoContinuousFeedback,
    /// Gains or tolerances of the wrong size.
    #[error("continuous_feedback needs {substeps} gains of n_x = {n} columns and {n} tolerances")]
    FeedbackShape { substeps: usize, n: usize },
    /// The document's model does not compile.
    #[error("model: {0}")]
    Model(crate::dynamics::ModelError),
    /// The online integration of `x_ff` failed.
    #[error("x_ff: {0}")]
    Tracking(crate::dynamics::SimError),
    /// The online `x_ff`'s error estimate exceeds a tenth of the covered tolerance
    /// (api/controller.md).
    #[error(
        "x_ff: the integration error estimate {estimate:.2e} of state {state} at t = {t} exceeds a tenth of the covered tracking_tolerance {tolerance:.2e}"
    )]
    TrackingTolerance {
        estimate: f64,
        state: usize,
        t: f64,
        tolerance: f64,
    },
}

/// The synthesized controller with its verified closed-loop sets.
#[derive(Debug, Clone)]
pub struct GeneratorSpaceResult {
    pub reference: ReferenceTrajectory,
    /// Per feedback step: the parallelotope `R̄(i) = ⟨c, G⟩` whose factors the law uses.
    pub parallelotopes: Vec<Zonotope>,
    /// Per feedback step and substep: `P^{(i,j)} = [c_u, G_u]`.
    pub parameters: Vec<Vec<DMatrix<f64>>>,
    /// Verified closed loop, in global time.
    pub time_interval_sets: Vec<(f64, f64, Zonotope)>,
    /// `R(i t_s)`, i = 1 … m_s.
    pub step_end_sets: Vec<Zonotope>,
    /// Applied input sets per feedback step and substep.
    pub input_sets: Vec<Vec<Zonotope>>,
    /// Smallest input margin over all substeps (`d_U − ρ`; negative = violated).
    pub input_margin: f64,
    /// LP objective and largest slack per feedback step.
    pub lp_objectives: Vec<f64>,
    pub lp_max_slacks: Vec<f64>,
    /// csize of the final set (5.37).
    pub csize: f64,
    /// Wall time per phase: reference trajectory, LPs, closed-loop reachability (seconds).
    pub seconds_reference: f64,
    pub seconds_lp: f64,
    pub seconds_reach: f64,
    /// Clarabel iterations per LP and NLP iterations of the reference trajectory.
    pub lp_iterations: Vec<u32>,
    /// The law's monomials and input scaling: `u = c_Ū + G_Ū P^{(i,j)} β^E` (GSC: `E = [0, I]`,
    /// `Ū = ⟨0, I⟩`, so `P = [c_u, G_u]`).
    pub template: Template,
    /// PGSC: the controller NLP of every feedback step (empty for GSC).
    pub optimizations: Vec<NlpReport>,
    pub seconds_param_reach: f64,
    pub seconds_nlp: f64,
}

impl GeneratorSpaceResult {
    /// An empty result for the law `template`.
    pub(crate) fn new(reference: ReferenceTrajectory, template: Template) -> GeneratorSpaceResult {
        GeneratorSpaceResult {
            reference,
            parallelotopes: Vec::new(),
            parameters: Vec::new(),
            time_interval_sets: Vec::new(),
            step_end_sets: Vec::new(),
            input_sets: Vec::new(),
            input_margin: f64::INFINITY,
            lp_objectives: Vec::new(),
            lp_max_slacks: Vec::new(),
            csize: f64::NAN,
            seconds_reference: 0.0,
            seconds_lp: 0.0,
            seconds_reach: 0.0,
            lp_iterations: Vec::new(),
            template,
            optimizations: Vec::new(),
            seconds_param_reach: 0.0,
            seconds_nlp: 0.0,
        }
    }

    /// Appends a verified feedback step starting at `t0` (global time); returns its end set.
    pub(crate) fn record_step(
        &mut self,
        t0: f64,
        input_set: &HPolytope,
        parallelotope: Zonotope,
        params: Vec<DMatrix<f64>>,
        cl: ClosedLoopStep,
    ) -> Zonotope {
        for (a, b, z) in cl.time_interval {
            self.time_interval_sets.push((t0 + a, t0 + b, z));
        }
        for u in &cl.inputs {
            self.input_margin = self.input_margin.min(containment_margin(u, input_set));
        }
        self.input_sets.push(cl.inputs);
        self.parallelotopes.push(parallelotope);
        self.parameters.push(params);
        self.step_end_sets.push(cl.end.clone());
        cl.end
    }

    /// The online law (spec §11.3) of feedback step `step` and substep `substep`: the
    /// [`GeneratorSpaceLaw`] of the parallelotope and parameters, as the controller document
    /// serves it.
    pub fn control(
        &self,
        step: usize,
        substep: usize,
        x_step: &DVector<f64>,
    ) -> Result<DVector<f64>, LawError> {
        let par = self
            .parallelotopes
            .get(step)
            .ok_or(LawError::StepOutOfRange(step))?;
        let params = self
            .parameters
            .get(step)
            .ok_or(LawError::StepOutOfRange(step))?;
        let rows = |m: &DMatrix<f64>| -> Vec<Vec<f64>> {
            m.row_iter().map(|r| r.iter().cloned().collect()).collect()
        };
        let inverse = par
            .generators()
            .clone()
            .try_inverse()
            .ok_or(LawError::DegenerateParallelotope)?;
        let center: Vec<f64> = par.center().iter().cloned().collect();
        let parameters: Vec<Vec<Vec<f64>>> = params.iter().map(rows).collect();
        let scaling_center: Vec<f64> = self.template.input_center.iter().cloned().collect();
        let scaling_generators = rows(&self.template.input_generators);
        let u = GeneratorSpaceLaw {
            center: &center,
            inverse_generators: &rows(&inverse),
            exponents: Some(&self.template.exponents),
            parameters: &parameters,
            input_scaling: Some((&scaling_center, &scaling_generators)),
        }
        .eval(step, substep, x_step.as_slice())?;
        Ok(DVector::from_vec(u))
    }
}

/// The generator-space law of one feedback step (spec §11.3), implemented once for the
/// controller document's online law and [`GeneratorSpaceResult::control`]: `β = G⁻¹(x_step −
/// c)`, then `u = c_Ū + G_Ū P β^E` with `P` the substep's parameters. `exponents: None` is
/// GSC's affine law `[1; β]`, `input_scaling: None` is `Ū = ⟨0, I⟩`. `O(n_x² + n_u a n_x)`.
pub struct GeneratorSpaceLaw<'a> {
    /// `c` of the parallelotope.
    pub center: &'a [f64],
    /// `G⁻¹`, row by row.
    pub inverse_generators: &'a [Vec<f64>],
    /// `E`, one exponent vector per monomial.
    pub exponents: Option<&'a [Vec<u32>]>,
    /// Per substep `P` (n_u rows of one entry per monomial).
    pub parameters: &'a [Vec<Vec<f64>>],
    /// `(c_Ū, G_Ū)`, `G_Ū` row by row.
    pub input_scaling: Option<(&'a [f64], &'a [Vec<f64>])>,
}

impl GeneratorSpaceLaw<'_> {
    /// `u` at `x_step` for substep `j`; `i` names the feedback step in errors. An error for a
    /// state of the wrong size or not finite, a missing substep, or parameters, exponents or
    /// scaling whose sizes do not fit.
    pub fn eval(&self, i: usize, j: usize, x_step: &[f64]) -> Result<Vec<f64>, LawError> {
        let n = self.center.len();
        if x_step.len() != n || x_step.iter().any(|v| !v.is_finite()) {
            return Err(LawError::State { field: "x_step", n });
        }
        let d: Vec<f64> = (0..n).map(|k| x_step[k] - self.center[k]).collect();
        let beta: Vec<f64> = self
            .inverse_generators
            .iter()
            .map(|row| row.iter().zip(&d).map(|(a, b)| a * b).sum())
            .collect();
        // Monomials β^{E_k}: O(a·n).
        let monomials: Vec<f64> = match self.exponents {
            Some(e) => e
                .iter()
                .map(|ek| {
                    ek.iter()
                        .zip(&beta)
                        .fold(1.0, |acc, (&p, &b)| acc * b.powi(p as i32))
                })
                .collect(),
            None => std::iter::once(1.0).chain(beta.iter().cloned()).collect(),
        };
        let params = self.parameters.get(j).ok_or(LawError::MissingParameters {
            step: i,
            substep: j,
        })?;
        if params.iter().any(|row| row.len() != monomials.len())
            || self
                .exponents
                .is_some_and(|e| e.iter().any(|ek| ek.len() != n))
        {
            return Err(LawError::ParameterShape {
                step: i,
                monomials: monomials.len(),
                n,
            });
        }
        let scaled: Vec<f64> = params
            .iter()
            .map(|row| row.iter().zip(&monomials).map(|(a, b)| a * b).sum())
            .collect();
        if let Some((center, generators)) = self.input_scaling
            && (generators.len() != center.len()
                || generators.iter().any(|row| row.len() != scaled.len()))
        {
            return Err(LawError::InputScaling);
        }
        Ok(match self.input_scaling {
            Some((center, generators)) => center
                .iter()
                .zip(generators)
                .map(|(c0, row)| c0 + row.iter().zip(&scaled).map(|(a, b)| a * b).sum::<f64>())
                .collect(),
            None => scaled,
        })
    }
}
