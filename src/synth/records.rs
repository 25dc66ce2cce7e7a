//! The records that go into controller documents and progress reports: per-iteration and
//! per-run reports of the NLPs, trust-region loops and weight searches. A leaf module: it
//! imports nothing of synth, so progress reporting and documents depend on no algorithm.

use serde::{Deserialize, Serialize};

/// One iteration, as reported and kept in the controller document (thesis Fig. 5.11).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrustRegionIteration {
    /// 1-based.
    pub iteration: usize,
    /// J(P̄) before the iteration.
    pub cost_before: f64,
    /// J̃(P̂), the model's cost at its minimizer.
    pub predicted_cost: f64,
    /// J(P̂) on verified sets (`None`: not verified — failed or no predicted decrease).
    pub cost_after: Option<f64>,
    /// J(P̄) − J̃(P̂).
    pub predicted_decrease: f64,
    /// J(P̄) − J(P̂).
    pub actual_decrease: Option<f64>,
    /// γ of this iteration and after the update (5.50).
    pub radius: f64,
    pub next_radius: f64,
    pub accepted: bool,
    /// Why the candidate was not verified or failed, if so.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// The controller NLP of one feedback step: (5.32) at the GSC initial guess and at the
/// returned parameters (the better of the solver's last iterate and the initial guess).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NlpReport {
    pub initial_objective: f64,
    pub objective: f64,
    pub max_slack: f64,
    pub iterations: usize,
    pub status: NlpStatus,
}

/// Why the controller NLP's solver stopped. Serialized as the text documents carry:
/// `"converged"`, `"iteration limit"`, `"no progress"`, `"stalled"`, `"QP subproblem failed:
/// …"`, or the solver's error message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NlpStatus {
    Converged,
    IterationLimit,
    NoProgress,
    Stalled,
    /// A QP subproblem failed; its error.
    QpFailed(String),
    /// Any other solver error (the initial guess is kept); its message.
    Failed(String),
}

impl NlpStatus {
    const QP_FAILED: &'static str = "QP subproblem failed: ";
}

impl std::fmt::Display for NlpStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NlpStatus::Converged => f.write_str("converged"),
            NlpStatus::IterationLimit => f.write_str("iteration limit"),
            NlpStatus::NoProgress => f.write_str("no progress"),
            NlpStatus::Stalled => f.write_str("stalled"),
            NlpStatus::QpFailed(e) => write!(f, "{}{e}", Self::QP_FAILED),
            NlpStatus::Failed(m) => f.write_str(m),
        }
    }
}

impl Serialize for NlpStatus {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for NlpStatus {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        Ok(match text.as_str() {
            "converged" => NlpStatus::Converged,
            "iteration limit" => NlpStatus::IterationLimit,
            "no progress" => NlpStatus::NoProgress,
            "stalled" => NlpStatus::Stalled,
            _ => match text.strip_prefix(Self::QP_FAILED) {
                Some(e) => NlpStatus::QpFailed(e.to_string()),
                None => NlpStatus::Failed(text),
            },
        })
    }
}

/// The trust-region loop of one iPGSC feedback step: J of the initial guess and of the result,
/// why it stopped, and every iteration (kept in the controller document).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrustRegionReport {
    pub initial_cost: f64,
    pub cost: f64,
    pub status: TrustRegionStop,
    pub iterations: Vec<TrustRegionIteration>,
}

/// Why a trust-region loop (iPGSC's Alg. 4, iPROC's Alg. 6) stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TrustRegionStop {
    /// µ met after an accepted step.
    #[serde(rename = "converged")]
    Converged,
    /// The model predicts no decrease: its minimizer is the iterate, or (iPROC) it predicts
    /// less than µ·J̄ and is not accepted.
    #[serde(rename = "stationary")]
    Stationary,
    /// iPROC: both radii below 1e-6.
    #[serde(rename = "radius")]
    Radius,
    /// `l_max` iterations.
    #[serde(rename = "iteration limit")]
    IterationLimit,
}

impl TrustRegionStop {
    /// The name documents carry.
    pub fn as_str(self) -> &'static str {
        match self {
            TrustRegionStop::Converged => "converged",
            TrustRegionStop::Stationary => "stationary",
            TrustRegionStop::Radius => "radius",
            TrustRegionStop::IterationLimit => "iteration limit",
        }
    }
}

impl std::fmt::Display for TrustRegionStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One poll of the search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeightSearchIteration {
    /// 1-based.
    pub iteration: usize,
    /// Cost of the incumbent before the poll (`None`: no verified incumbent yet) and of the
    /// best neighbour (`None`: every neighbour failed).
    pub cost_before: Option<f64>,
    pub best_neighbour_cost: Option<f64>,
    /// Neighbours whose closed loop failed (cost +∞), with the first reason.
    pub failures: usize,
    /// Neighbours stopped at a controller switch because the penalty of the sets so far
    /// already reached the cost they had to beat.
    #[serde(default)]
    pub pruned: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// Poll step in decades.
    pub step: f64,
    pub accepted: bool,
    pub evaluations: usize,
    /// The incumbent after the poll.
    pub q: Vec<f64>,
    pub r: Vec<f64>,
}

/// Which variables an iteration moves (`IprocSettings::weight_phases`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// `P` and the weights together (Alg. 6).
    #[default]
    Joint,
    /// The weights only, `P` frozen at `P̄`, on the zonotope deviation model.
    Weights,
}

/// The three model errors of Thm. 6.1 (6.57)–(6.59).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelErrors {
    /// `e_ff,γ = |J̃(ẑ) − J̃_Δx(ẑ)|`.
    pub feedforward: f64,
    /// `e_Δ,γ = |J̃_Δx(P̂, Q̄, R̄) − J(P̂, Q̄, R̄)|` (`None`: not computed; +∞ in the rule).
    pub deviation_gamma: Option<f64>,
    /// `e_Δ,η`.
    pub deviation_eta: f64,
}

/// One iteration of Alg. 6, as reported and kept in the controller document (thesis Fig. 6.8).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IprocIteration {
    /// 1-based.
    pub iteration: usize,
    /// J(z̄) before the iteration.
    pub cost_before: f64,
    /// J̃(z̄), the model at the current iterate (= J(z̄) by construction, sec. 6.3.4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_cost_before: Option<f64>,
    /// J̃(ẑ), the model's cost at its minimizer (`None`: the model could not be built).
    pub predicted_cost: Option<f64>,
    /// J(ẑ) on verified sets (`None`: the run failed).
    pub cost_after: Option<f64>,
    /// J(P̂, Q̄, R̄) of the second run, if made.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost_feedforward_only: Option<f64>,
    /// J̄ − J̃(ẑ) and J̄ − J(ẑ).
    pub predicted_decrease: Option<f64>,
    pub actual_decrease: Option<f64>,
    /// γ and η of this iteration and after the update.
    pub gamma: f64,
    pub eta: f64,
    pub next_gamma: f64,
    pub next_eta: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_errors: Option<ModelErrors>,
    pub accepted: bool,
    pub outcome: IterationOutcome,
    /// The variables the iteration moved (absent in documents before 2026-12-17: joint).
    #[serde(default)]
    pub phase: Phase,
    /// The weights of the candidate ẑ.
    pub q: Vec<f64>,
    pub r: Vec<f64>,
    /// A weight poll's step in decades and its closed loops (run, failed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poll: Option<PollRecord>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// What a weight poll ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PollRecord {
    /// `h` in decades.
    pub step: f64,
    /// Closed loops run and failed.
    pub probes: usize,
    pub failed: usize,
    /// Per probe: the weight coordinate moved (0-based in `(q₂, …, q_n, r₁, …)`), its
    /// signed step in decades (clamped to the bounds), and J (`None`: failed).
    pub costs: Vec<PollProbe>,
}

/// One probe of a weight poll.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PollProbe {
    pub weight: usize,
    pub step: f64,
    pub cost: Option<f64>,
}

/// What became of an iteration's candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IterationOutcome {
    /// `J(ẑ) < J̄`: ẑ is the new iterate.
    Accepted,
    /// The second run `(P̂, Q̄, R̄)` was below both `J̄` and `J(ẑ)` and is the new iterate.
    AcceptedFeedforwardOnly,
    /// `J(ẑ) ≥ J̄`; the radii follow Thm. 6.1.
    Rejected,
    /// The closed loop at ẑ could not be verified: γ and η are halved (Alg. 6 l. 13–17).
    ClosedLoopFailed,
    /// The parameterized feedforward set could not be computed: γ is halved.
    ModelFailed,
    /// The model's minimizer is z̄ itself; the loop stops (after the weight poll, if any).
    Stationary,
    /// A weight poll (`IprocSettings::poll_max_weights`): its best probe `cost_after` is
    /// below J̄ and is the new iterate.
    AcceptedPoll,
    /// A weight poll without a probe below J̄: the loop stops.
    RejectedPoll,
}

/// The trust-region record of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IprocHistory {
    /// `log₁₀ r` of the initial guess (0: R = I; more when that closed loop failed).
    pub initial_r_shift: f64,
    /// J of the initial guess and of the result.
    pub initial_cost: f64,
    pub cost: f64,
    pub status: TrustRegionStop,
    pub iterations: Vec<IprocIteration>,
    /// The reach-step budget raises at stops whose iterate still missed a constraint (none
    /// when the problem sets `max_reach_steps_per_substep`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub step_budget_raises: Vec<StepBudgetRaise>,
    pub seconds_param_reach: f64,
    pub seconds_nlp: f64,
}

/// A raise of iPROC's reach-step budget: at the stop after `iteration` (with `status`), the
/// iterate's J was `cost` (a constraint missed), and the budget per controller interval went
/// from `from` to `to`, the radii back to their initial values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepBudgetRaise {
    pub iteration: usize,
    pub status: TrustRegionStop,
    pub cost: f64,
    pub from: usize,
    pub to: usize,
}
