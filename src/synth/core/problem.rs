//! The reach-avoid control problem every algorithm solves, its errors, the options all of them
//! share (reference trajectory, the LP (5.12), closed-loop verification), and the validated setup.

use crate::dynamics::{ExprModel, Model, ModelSpec};
use crate::optim::conic::{ConicSettings, OptimError};
use crate::optim::nlp::NlpSettings;
use crate::reach::ReachError;
use crate::reach::lin::{InputSet, LinOptions};
use crate::reach::poly::PolyOptions;
use crate::sets::{HPolytope, ReductionMethod, Zonotope};
use nalgebra::{DMatrix, DVector};

use crate::synth::core::discretize::{DiscreteAffine, linearize_discretize};
use crate::synth::core::reference::{
    ReferenceError, ReferenceProblem, ReferenceTrajectory, reference_trajectory,
};

/// Options of GSC with their defaults (spec §4, §9.3).
#[derive(Debug, Clone, PartialEq)]
pub struct CommonOptions {
    /// Extended horizon h in feedback steps (default 1, AROC's `extHorizon.active = false`;
    /// `h = m_s` with ϑ = e_h is the direct approximation of (5.1a), but plans through large
    /// intermediate sets that the nonlinear closed loop then cannot follow: docs/decisions/synthesis.md §1).
    pub horizon: Option<usize>,
    /// Weights ϑ of the h targets; default e_h.
    pub weights: Option<Vec<f64>>,
    /// ζ of (5.1a); the thesis uses 0.
    pub zeta: f64,
    /// Penalty on the slacks of Ũ, X̃, X̃f rows in the LP.
    pub sigma: f64,
    /// Adapted constraint sets X̃, X̃f used inside the LP (the thesis' user-tuned sets).
    pub adapted_state_set: Option<HPolytope>,
    pub adapted_final_set: Option<HPolytope>,
    /// Reference-trajectory weights (diagonals of Q_ref, R_ref).
    pub q_ref: Option<Vec<f64>>,
    pub r_ref: Option<Vec<f64>>,
    /// Reachability steps per substep in the closed-loop verification.
    pub reach_steps_per_substep: usize,
    /// Closed-loop verification: polynomial zonotopes on `[x; u]` (default; sec. 5.2.5.2) or
    /// zonotopes on `[x; u; β]` with conservative linearization (sec. 5.2.5.1), which is far
    /// more conservative on large sets (its Lagrange remainder scales with the set's size).
    pub closed_loop: ClosedLoopMethod,
    pub reach: LinOptions,
    pub poly: PolyOptions,
    pub lp: ConicSettings,
    pub nlp: NlpSettings,
}

impl Default for CommonOptions {
    fn default() -> Self {
        CommonOptions {
            horizon: None,
            weights: None,
            zeta: 0.0,
            sigma: 1e3,
            adapted_state_set: None,
            adapted_final_set: None,
            q_ref: None,
            r_ref: None,
            // AROC's default is 10 (docs/decisions/synthesis.md §2).
            reach_steps_per_substep: 20,
            closed_loop: ClosedLoopMethod::Poly,
            poly: PolyOptions {
                time_step: 0.0,
                taylor_terms: 20,
                remainder: crate::reach::linear::Remainder::Elementwise,
                zonotope_order: 30,
                intermediate_order: 20,
                error_order: 10,
                reduction: ReductionMethod::Girard,
                enlargement: 1.1,
                max_error_iterations: 100,
            },
            reach: LinOptions {
                time_step: 0.0,
                taylor_terms: 20,
                remainder: crate::reach::linear::Remainder::Elementwise,
                zonotope_order: 30,
                reduction: ReductionMethod::Girard,
                enlargement: 1.1,
                max_error_iterations: 100,
            },
            lp: ConicSettings::default(),
            nlp: NlpSettings::default(),
        }
    }
}

/// How the closed loop is verified (`closed_loop` of api/problem.md).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClosedLoopMethod {
    /// Zonotopes on `[x; u; β]` with conservative linearization (sec. 5.2.5.1).
    Lin,
    /// Polynomial zonotopes on `[x; u]` with β as PZ factors (sec. 5.2.5.2).
    #[default]
    Poly,
}

/// A reach-avoid problem for GSC.
#[derive(Debug, Clone)]
pub struct ControlProblem {
    pub model: ModelSpec,
    pub initial_set: Zonotope,
    pub input_set: HPolytope,
    pub disturbance_set: Option<Zonotope>,
    pub target: DVector<f64>,
    pub time_horizon: f64,
    /// m_s, feedback steps.
    pub steps: usize,
    /// m_c, piecewise-constant inputs per step.
    pub substeps: usize,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AlgorithmError {
    #[error("invalid problem: {0}")]
    Invalid(String),
    /// The model could not be evaluated (at a reference point, for a linearization).
    #[error("invalid problem: {0}")]
    Evaluation(#[from] crate::dynamics::EvalError),
    /// The input set gives no control template.
    #[error("invalid problem: {0}")]
    Template(#[from] crate::synth::core::controller_nlp::TemplateError),
    #[error("reference trajectory: {0}")]
    Reference(#[from] ReferenceError),
    #[error("controller LP of feedback step {step}: {source}")]
    Lp { step: usize, source: OptimError },
    #[error("closed-loop reachability of feedback step {step}: {source}")]
    Reach { step: usize, source: ReachError },
    #[error("cancelled in feedback step {step}")]
    Cancelled { step: usize },
}

impl AlgorithmError {
    /// `Reach(Cancelled)` is a cancellation too.
    pub(crate) fn from_reach(step: usize, source: ReachError) -> AlgorithmError {
        match source {
            ReachError::Cancelled(_) => AlgorithmError::Cancelled { step },
            source => AlgorithmError::Reach { step, source },
        }
    }
}

/// csize (5.37): `‖c − x_f‖₁ + Σ|G_ij|`.
pub fn csize(z: &Zonotope, target: &DVector<f64>) -> f64 {
    (z.center() - target).abs().sum() + z.generators().abs().sum()
}

/// Validated problem data shared by GSC and PGSC.
pub(crate) struct Setup {
    pub model: ExprModel,
    /// [`ModelSpec::extended`] with the requested number of factors.
    pub ext: ExprModel,
    pub nx: usize,
    pub nu: usize,
    pub w: InputSet,
    /// `t_c`, `t_s`, `m_s·m_c`.
    pub tc: f64,
    pub ts: f64,
    pub n_total: usize,
    input_box: (DVector<f64>, DVector<f64>),
    q_ref: DMatrix<f64>,
    r_ref: DMatrix<f64>,
}

impl Setup {
    pub fn new(
        p: &ControlProblem,
        o: &CommonOptions,
        factors: usize,
    ) -> Result<Setup, AlgorithmError> {
        let model = ExprModel::from_spec(p.model.clone())
            .map_err(|e| AlgorithmError::Invalid(format!("model: {e}")))?;
        let d = model.dims();
        let (nx, nu) = (d.states, d.inputs);
        let bad = |s: String| Err(AlgorithmError::Invalid(s));
        if p.initial_set.dim() != nx || p.target.len() != nx {
            return bad(format!("initial_set and target need dimension {nx}"));
        }
        if p.input_set.dim() != nu {
            return bad(format!("input_set needs dimension {nu}"));
        }
        if p.steps == 0 || p.substeps == 0 || p.steps * p.substeps > 10_000 {
            return bad("steps and substeps must be ≥ 1 (at most 10000 substeps)".into());
        }
        if !(p.time_horizon > 0.0 && p.time_horizon.is_finite()) {
            return bad("time_horizon must be positive".into());
        }
        if o.reach_steps_per_substep == 0 {
            return bad("reach_steps_per_substep must be ≥ 1".into());
        }
        let w = match &p.disturbance_set {
            Some(z) if z.dim() == d.disturbances => InputSet::from_zonotope(z),
            Some(z) => {
                return bad(format!(
                    "disturbance_set has dimension {} ≠ {}",
                    z.dim(),
                    d.disturbances
                ));
            }
            None => InputSet {
                center: DVector::zeros(d.disturbances),
                generators: DMatrix::zeros(d.disturbances, 0),
            },
        };
        let n_total = p.steps * p.substeps;
        let tc = p.time_horizon / n_total as f64;
        let input_box = p
            .input_set
            .interval_hull()
            .map_err(|e| AlgorithmError::Invalid(format!("input_set: {e}")))?;
        let diag = |v: &Option<Vec<f64>>,
                    n: usize,
                    default: f64|
         -> Result<DMatrix<f64>, AlgorithmError> {
            match v {
                Some(v) if v.len() == n => {
                    Ok(DMatrix::from_diagonal(&DVector::from_column_slice(v)))
                }
                Some(_) => Err(AlgorithmError::Invalid(format!(
                    "reference weights need {n} entries"
                ))),
                None => Ok(DMatrix::identity(n, n) * default),
            }
        };
        let ext = ExprModel::from_spec(
            p.model
                .extended(factors)
                .map_err(|e| AlgorithmError::Invalid(format!("model: {e}")))?,
        )
        .map_err(|e| AlgorithmError::Invalid(format!("model: {e}")))?;
        Ok(Setup {
            model,
            ext,
            nx,
            nu,
            w,
            tc,
            ts: tc * p.substeps as f64,
            n_total,
            input_box: (input_box.lower().clone(), input_box.upper().clone()),
            q_ref: diag(&o.q_ref, nx, 100.0)?,
            r_ref: diag(&o.r_ref, nu, 0.01)?,
        })
    }

    /// The reference trajectory (5.2) from `x0` over the last `intervals` substeps.
    pub fn reference(
        &self,
        p: &ControlProblem,
        o: &CommonOptions,
        x0: &DVector<f64>,
        intervals: usize,
        initial_inputs: Option<Vec<DVector<f64>>>,
    ) -> Result<ReferenceTrajectory, AlgorithmError> {
        Ok(reference_trajectory(
            &self.model,
            &ReferenceProblem {
                x0: x0.clone(),
                target: p.target.clone(),
                horizon: self.tc * intervals as f64,
                intervals,
                input_box: Some(self.input_box.clone()),
                input_polytope: Some(p.input_set.clone()),
                state_constraints: None,
                checkpoints: 0,
                q: self.q_ref.clone(),
                r: self.r_ref.clone(),
                initial_inputs,
            },
            &o.nlp,
        )?)
    }

    /// Linearized, discretized dynamics (5.5) of the substeps of a reference.
    pub fn linearize(
        &self,
        reference: &ReferenceTrajectory,
        count: usize,
    ) -> Result<Vec<DiscreteAffine>, AlgorithmError> {
        (0..count)
            .map(|k| {
                let xb = (&reference.states[k] + &reference.states[k + 1]) * 0.5;
                linearize_discretize(&self.model, &xb, &reference.inputs[k], self.tc)
            })
            .collect::<Result<_, _>>()
            .map_err(AlgorithmError::Evaluation)
    }

    /// ϑ for a horizon of `h` steps.
    pub fn weights(o: &CommonOptions, h: usize) -> Result<Vec<f64>, AlgorithmError> {
        match &o.weights {
            Some(wv) if wv.len() >= h => Ok(wv[..h].to_vec()),
            Some(_) => Err(AlgorithmError::Invalid(format!(
                "options.weights needs at least {h} entries"
            ))),
            None => Ok((0..h).map(|k| if k + 1 == h { 1.0 } else { 0.0 }).collect()),
        }
    }
}
