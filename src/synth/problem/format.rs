//! The reach-avoid problem as users write it (`api/problem.md`): the algorithm, the sets and
//! the options with their defaults.

use crate::dynamics::ModelRef;
use crate::sets::Set;
use crate::synth::core::trust_region::TrustRegionSettings;
use crate::synth::ipgsc::InitialGuess;
use crate::synth::iproc::IprocSettings;
use crate::synth::roc::WeightSearchSettings;
use serde::{Deserialize, Serialize};

use crate::synth::core::problem::ClosedLoopMethod;

/// Controller synthesis algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SynthAlgorithm {
    Gsc,
    Pgsc,
    Ipgsc,
    Roc,
    Iproc,
}

impl SynthAlgorithm {
    pub fn name(self) -> &'static str {
        match self {
            SynthAlgorithm::Gsc => "gsc",
            SynthAlgorithm::Pgsc => "pgsc",
            SynthAlgorithm::Ipgsc => "ipgsc",
            SynthAlgorithm::Roc => "roc",
            SynthAlgorithm::Iproc => "iproc",
        }
    }
}

fn default_one() -> usize {
    1
}

/// σ when the options give none: 1000 for the LP / NLP slacks of GSC and PGSC; 100 for the
/// exact penalty of iPGSC's cost, where a larger σ makes small model errors in X_f outweigh
/// the objective (thesis Ex. 5.4, spec §9.6; docs/decisions/synthesis.md §3).
pub fn default_sigma(algorithm: SynthAlgorithm) -> f64 {
    match algorithm {
        SynthAlgorithm::Ipgsc => 100.0,
        _ => 1000.0,
    }
}

fn default_reach_steps() -> usize {
    20
}

fn default_taylor() -> usize {
    20
}

fn default_order() -> usize {
    30
}

fn default_intermediate() -> usize {
    20
}

fn default_error_order() -> usize {
    10
}

fn default_two() -> usize {
    2
}

fn default_param_reach_steps() -> usize {
    4
}

/// Options (every default written here and echoed in the document).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynthOptions {
    /// κ, the polynomial degree of the controller template (GSC: 1).
    #[serde(default = "default_one")]
    pub controller_order: usize,
    /// h, feedback steps of the extended horizon.
    #[serde(default = "default_one")]
    pub horizon: usize,
    /// ϑ, one weight per horizon step (default: 0 … 0, 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights: Option<Vec<f64>>,
    /// ζ, weight of the input norm in (5.1a).
    #[serde(default)]
    pub zeta: f64,
    /// σ, penalty on the slacks of the LP's constraint rows.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
    /// X̃, X̃f: the adapted constraint sets the GSC LP uses (H-polytopes or boxes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adapted_state_constraints: Option<Set>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adapted_final_set: Option<Set>,
    /// Diagonals of Q_ref and R_ref (defaults 100·1 and 0.01·1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_ref: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub r_ref: Option<Vec<f64>>,
    /// Closed-loop verification: `"poly"` (PZs on [x; u], the default) or `"lin"` (zonotopes
    /// on [x; u; β]).
    #[serde(default)]
    pub closed_loop: ClosedLoopMethod,
    #[serde(default = "default_reach_steps")]
    pub reach_steps_per_substep: usize,
    #[serde(default = "default_taylor")]
    pub taylor_terms: usize,
    #[serde(default = "default_order")]
    pub zonotope_order: usize,
    #[serde(default = "default_intermediate")]
    pub intermediate_order: usize,
    #[serde(default = "default_error_order")]
    pub error_order: usize,
    /// PGSC: π of the parameterized reachable set (1 linearization, 2 polynomialization).
    #[serde(default = "default_two")]
    pub abstraction_order: usize,
    /// PGSC: reachability steps per substep of the parameterized reachable set.
    #[serde(default = "default_param_reach_steps")]
    pub param_reach_steps: usize,
    /// PGSC: highest total degree kept in the parameterized set (default 2(κ + 1)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub param_degree: Option<u32>,
    /// PGSC: reduction order of the set entering the quadratic term of the parameterized set.
    #[serde(default = "default_error_order")]
    pub param_error_order: usize,
    /// iPGSC: the trust-region loop (Alg. 4); every setting has a default (api/problem.md).
    #[serde(default)]
    pub trust_region: TrustRegionSettings,
    /// iPGSC: where the trust region starts in every feedback step.
    #[serde(default = "default_initial_guess")]
    pub initial_guess: InitialGuess,
    /// ROC (iPROC: its initial guess): Ũ ⊆ U for the feedforward, given as a set, or as a factor that shrinks U about the
    /// centre of its interval hull (default 0.9, AROC's default; only one of the two).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tightened_input_set: Option<Set>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_tightening: Option<f64>,
    /// ROC: the search over the LQR weights (6.16).
    #[serde(default)]
    pub feedback_weights: WeightSearchSettings,
    /// iPROC: the trust-region loop of Alg. 6 (weight bounds, l_max, µ, m_d, radius rule);
    /// every setting has a default (api/problem.md).
    #[serde(default)]
    pub iproc: IprocSettings,
    /// ROC, iPROC: most reachability steps per substep; gains whose closed loop needs more
    /// (`‖A + BK‖∞ Δt ≤ 1`) count as failed (default 5 × reach_steps_per_substep).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_reach_steps_per_substep: Option<usize>,
    /// ROC, iPROC: bound ε of the online x_ff error per state, covered by the verified sets
    /// (default 10⁻⁶·max(1, |c_i| + Σ|G_ik|) of X(0); api/controller.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking_tolerance: Option<Vec<f64>>,
}

fn default_initial_guess() -> InitialGuess {
    InitialGuess::Pgsc
}

impl Default for SynthOptions {
    fn default() -> Self {
        serde_json::from_str("{}").expect("defaults deserialize")
    }
}

/// A reach-avoid problem (`api/problem.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynthesisProblem {
    pub model: ModelRef,
    pub initial_set: Set,
    pub input_set: Set,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance_set: Option<Set>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_constraints: Option<Set>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_set: Option<Set>,
    pub target: Vec<f64>,
    pub time_horizon: f64,
    pub steps: usize,
    pub substeps: usize,
    pub algorithm: SynthAlgorithm,
    #[serde(default)]
    pub options: SynthOptions,
    /// Symmetries of the dynamics, for chaining primitives (api/problem.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub invariance: Option<crate::dynamics::Invariance>,
}
