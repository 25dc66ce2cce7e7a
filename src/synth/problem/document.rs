//! The controller document (`api/controller.md`): the law's data, the checks with margins,
//! the verified sets and the metrics of the run.

use crate::reach::TimedSet;
use crate::sets::Set;
use crate::synth::records::IprocHistory;
use crate::synth::records::WeightSearchIteration;
use crate::synth::records::{NlpReport, TrustRegionReport};
use serde::{Deserialize, Serialize};

use super::format::SynthesisProblem;

/// A check on the verified sets: `margin` > 0 inside by that much, < 0 violated by that much.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Check {
    pub satisfied: bool,
    pub margin: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checks {
    pub input: Check,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state: Option<Check>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_set: Option<Check>,
    /// All checks satisfied: only then is the controller valid.
    pub valid: bool,
}

impl Checks {
    /// Checks from margins (`≥ 0`: satisfied); `valid` is their conjunction.
    pub fn from_margins(input: f64, state: Option<f64>, final_set: Option<f64>) -> Checks {
        let check = |margin: f64| Check {
            satisfied: margin >= 0.0,
            margin,
        };
        let (input, state, final_set) = (check(input), state.map(check), final_set.map(check));
        let valid = input.satisfied
            && state.as_ref().is_none_or(|c| c.satisfied)
            && final_set.as_ref().is_none_or(|c| c.satisfied);
        Checks {
            input,
            state,
            final_set,
            valid,
        }
    }

    /// The failed checks as a sentence fragment: `"the final set is missed by 0.0776"`, joined
    /// by `"; "` (empty when all are satisfied). Margins are those of Prop. 4.6 (support
    /// function excess over the constraint, `< 0` when violated).
    pub fn failures(&self) -> String {
        let mut out = Vec::new();
        for (check, what) in [
            (Some(&self.input), "the input set U"),
            (self.state.as_ref(), "the state constraints X"),
            (self.final_set.as_ref(), "the final set"),
        ] {
            if let Some(c) = check
                && !c.satisfied
            {
                out.push(format!("{what} is missed by {:.6}", -c.margin));
            }
        }
        out.join("; ")
    }
}

/// One feedback step of a controller (spec §11.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeedbackStep {
    pub t: [f64; 2],
    /// Parallelotope `⟨c, G⟩` of the measured state: `β = G⁻¹(x_step − c)`.
    pub center: Vec<f64>,
    /// `G⁻¹`, row by row.
    pub inverse_generators: Vec<Vec<f64>>,
    /// Per substep `P` (n_u rows of `a` entries, one per monomial of `exponents`):
    /// `u = c_Ū + G_Ū P β^E`.
    pub parameters: Vec<Vec<Vec<f64>>>,
}

/// `Ū = ⟨c, G⟩`, the parallelotope that scales the template (spec §5.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputScaling {
    pub center: Vec<f64>,
    /// `G_Ū`, row by row.
    pub generators: Vec<Vec<f64>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerData {
    pub kind: String,
    pub steps: usize,
    pub substeps: usize,
    pub step_duration: f64,
    pub substep_duration: f64,
    /// `E`: the exponent vector (n_x entries) of every monomial `β^{E_k}`, constant first.
    /// Absent in documents written before PGSC: the affine `[0, e_1, …, e_n]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exponents: Option<Vec<Vec<u32>>>,
    /// Absent: `⟨0, I⟩`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_scaling: Option<InputScaling>,
    pub feedback_steps: Vec<FeedbackStep>,
    /// ROC, iPROC: the continuous feedback `K^{(j)}(x − x_ff)` added to the feedforward.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub continuous_feedback: Option<ContinuousFeedback>,
}

/// The continuous feedback of ROC and iPROC (thesis (6.1)): on substep `j`,
/// `u = u_ff^{(j)} + gains[j] (x − x_ff)`, with `x_ff` the undisturbed trajectory from
/// `x_step` under the feedforward (api/controller.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContinuousFeedback {
    /// `K^{(j)}` per substep, row by row (n_u rows of n_x entries).
    pub gains: Vec<Vec<Vec<f64>>>,
    /// The LQR weights `diag(Q)`, `diag(R)` the gains come from.
    pub q: Vec<f64>,
    pub r: Vec<f64>,
    /// ε: the verified sets cover any online `x_ff` within `|e_i| ≤ ε_i` of the exact one.
    pub tracking_tolerance: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub csize: f64,
    pub seconds_reference: f64,
    pub seconds_lp: f64,
    pub seconds_reach: f64,
    pub seconds_total: f64,
    pub lp_iterations: Vec<u32>,
    pub reference_nlp_iterations: usize,
    /// PGSC: parameterized reachable sets and controller NLPs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seconds_param_reach: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seconds_nlp: Option<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub controller_nlp: Vec<NlpReport>,
    /// iPGSC: the trust-region history of every feedback step (thesis Fig. 5.11).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trust_region: Vec<TrustRegionReport>,
    /// ROC: the search over the LQR weights, every poll; closed-loop runs and threads.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub feedback_weights: Vec<WeightSearchIteration>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closed_loop_evaluations: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub threads: Option<usize>,
    /// iPROC: the trust-region loop over (P, Q, R), every iteration (thesis Fig. 6.8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedback_trust_region: Option<IprocHistory>,
}

/// The controller document (`api/controller.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerDocument {
    pub format: String,
    pub version: u32,
    pub reachsynth_version: String,
    pub problem: SynthesisProblem,
    pub controller: ControllerData,
    pub time_interval_sets: Vec<TimedSet>,
    pub time_point_sets: Vec<TimedSet>,
    pub final_set: Set,
    pub checks: Checks,
    pub metrics: Metrics,
    /// Set when the document was derived from another one by a symmetry, not synthesized.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub derivation: Option<Derivation>,
}

/// How a controller document was derived from another (api/controller.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Derivation {
    pub transform: DerivationKind,
    /// The primitive id of the original, where it is stored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<String>,
}

/// The symmetry a derived document applies to its original.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DerivationKind {
    /// `invariance.mirror`: sets mapped by the reflection, the law composed with it.
    Mirror,
}

pub const CONTROLLER_FORMAT: &str = "reachsynth-controller";

pub const CONTROLLER_FORMAT_VERSION: u32 = 1;
