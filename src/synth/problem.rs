//! The reach-avoid problem format and the controller document of `reachsynth synth`
//! (`api/problem.md`, `api/controller.md`).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::feedback::FeedbackOptions;
use super::gsc::{
    ClosedLoopMethod, GscError, GscOptions, GscProblem, GscResult, containment_margin, gsc_with,
};
use super::hooks::{Hooks, no_hooks};
use super::ipgsc::{InitialGuess, IpgscOptions, TrustRegionStep, ipgsc_with};
use super::iproc::{IprocHistory, IprocOptions, IprocSettings, iproc_with};
use super::pgsc::{PgscOptions, pgsc_with};
use super::roc::{
    FeedbackResult, RocOptions, WeightSearchIteration, WeightSearchSettings, roc_with,
};
use super::trust_region::{TrustRegionIteration, TrustRegionSettings};
use crate::dynamics::{ExprModel, InputLaw, IntegratorSettings, ModelRef, PiecewiseConstant};
use crate::reach::TimedSet;
use crate::sets::{HPolytope, Set, Zonotope};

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
/// exact penalty of iPGSC's cost (thesis Ex. 5.4, spec §9.6: on the bicycle, σ = 1000 makes
/// every centimetre of model error in X_f outweigh the objective, and csize is 0.18 in 21 s
/// against 0.13 in 18 s for σ = 100).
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
fn default_closed_loop() -> String {
    "poly".into()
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
    /// Closed-loop verification: "poly" (PZs on [x; u]) or "lin" (zonotopes on [x; u; β]).
    #[serde(default = "default_closed_loop")]
    pub closed_loop: String,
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

/// The trust-region loop of one feedback step: J of the initial guess and of the result, why
/// it stopped, and every iteration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrustRegionReport {
    pub initial_cost: f64,
    pub cost: f64,
    pub status: String,
    pub iterations: Vec<TrustRegionIteration>,
}

/// The controller NLP of one feedback step: (5.32) at the GSC initial guess and at the result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NlpReport {
    pub initial_objective: f64,
    pub objective: f64,
    pub max_slack: f64,
    pub iterations: usize,
    pub status: String,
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

fn field(field: &str, message: impl Into<String>) -> SynthError {
    SynthError::Field {
        field: field.into(),
        message: message.into(),
    }
}

pub(crate) fn as_polytope(name: &str, s: &Set) -> Result<HPolytope, SynthError> {
    match s {
        Set::Interval(b) => Ok(HPolytope::from_box(b)),
        Set::Zonotope(z) => HPolytope::from_zonotope(z).map_err(|e| field(name, e.to_string())),
        Set::HPolytope(h) => Ok(h.clone()),
        other => Err(field(
            name,
            format!(
                "must be an interval, zonotope or hpolytope, got {}",
                other.type_name()
            ),
        )),
    }
}

/// The declared invariance checked against the model's equations
/// ([`crate::dynamics::symmetry::check_invariance`], sampled over a box around the problem's
/// sets) and, for a mirror, the input and disturbance sets checked to be exactly symmetric
/// (a mirrored primitive is verified for the mirrored sets, which must be the same sets).
fn check_invariance(
    p: &SynthesisProblem,
    spec: &crate::dynamics::ModelSpec,
    inv: &crate::dynamics::Invariance,
    x0: &Zonotope,
    w: Option<&Zonotope>,
) -> Result<crate::dynamics::SymmetryReport, SynthError> {
    use crate::dynamics::symmetry::{SampleDomain, check_invariance};
    let nx = spec.states.len();
    let mut lower: Vec<f64> = x0.interval_hull().lower().iter().copied().collect();
    let mut upper: Vec<f64> = x0.interval_hull().upper().iter().copied().collect();
    let mut widen = |b: &crate::sets::IntervalBox| {
        for k in 0..nx.min(b.dim()) {
            lower[k] = lower[k].min(b.lower()[k]);
            upper[k] = upper[k].max(b.upper()[k]);
        }
    };
    if let Some(Ok(b)) = p.final_set.as_ref().map(|s| s.interval_hull()) {
        widen(&b);
    }
    if p.target.len() == nx {
        let t = DVector::from_column_slice(&p.target);
        if let Ok(b) = crate::sets::IntervalBox::new(t.clone(), t) {
            widen(&b);
        }
    }
    let mut ranges: Vec<(f64, f64)> = lower
        .iter()
        .zip(&upper)
        .map(|(&lo, &hi)| {
            let r = (hi - lo).max(1.0);
            (lo - r, hi + r)
        })
        .collect();
    let hull_ranges =
        |s: Option<Result<crate::sets::IntervalBox, crate::sets::SetError>>, n| match s {
            Some(Ok(b)) if b.dim() == n => (0..n)
                .map(|k| (b.lower()[k], b.upper()[k]))
                .collect::<Vec<_>>(),
            _ => vec![(-1.0, 1.0); n],
        };
    ranges.extend(hull_ranges(
        Some(p.input_set.interval_hull()),
        spec.inputs.len(),
    ));
    ranges.extend(hull_ranges(
        w.map(|w| Ok(w.interval_hull())),
        spec.disturbances.len(),
    ));
    let report = check_invariance(spec, inv, &SampleDomain { ranges })
        .map_err(|e| field(&e.field(), e.to_string()))?;
    if let Some(m) = &inv.mirror {
        mirror_symmetric("input_set", &p.input_set, &m.inputs)?;
        if let Some(s) = &p.disturbance_set {
            mirror_symmetric("disturbance_set", s, &m.disturbances)?;
        }
    }
    Ok(report)
}

/// `Ok` if flipping the signs of coordinates `flip` maps `set` exactly onto itself: an interval
/// with `lower = −upper` there, a zonotope with zero centre there whose mirrored generators are
/// its generators up to sign and order.
fn mirror_symmetric(name: &str, set: &Set, flip: &[usize]) -> Result<(), SynthError> {
    let refuse = |why: String| {
        field(
            name,
            format!("must be symmetric under invariance.mirror: {why}"),
        )
    };
    match set {
        Set::Interval(b) => {
            for &k in flip {
                if b.lower()[k] != -b.upper()[k] {
                    return Err(refuse(format!(
                        "[{}, {}] in coordinate {k} is not symmetric about 0",
                        b.lower()[k],
                        b.upper()[k]
                    )));
                }
            }
            Ok(())
        }
        Set::Zonotope(z) => {
            if let Some(&k) = flip.iter().find(|&&k| z.center()[k] != 0.0) {
                return Err(refuse(format!("centre coordinate {k} is not 0")));
            }
            let canonical = |g: Vec<f64>| {
                let first = g.iter().find(|v| **v != 0.0).copied().unwrap_or(0.0);
                let g: Vec<f64> = if first < 0.0 {
                    g.iter().map(|v| -v).collect()
                } else {
                    g
                };
                // `+ 0.0` folds −0 into +0.
                g.iter().map(|v| (v + 0.0).to_bits()).collect::<Vec<u64>>()
            };
            let mut original: Vec<Vec<u64>> = z
                .generators()
                .column_iter()
                .map(|c| canonical(c.iter().copied().collect()))
                .collect();
            let mut mirrored: Vec<Vec<u64>> = z
                .generators()
                .column_iter()
                .map(|c| {
                    canonical(
                        c.iter()
                            .enumerate()
                            .map(|(i, v)| if flip.contains(&i) { -v } else { *v })
                            .collect(),
                    )
                })
                .collect();
            original.sort();
            mirrored.sort();
            if original != mirrored {
                return Err(refuse(
                    "its mirrored generators are not its generators (up to sign and order)".into(),
                ));
            }
            Ok(())
        }
        other => Err(refuse(format!(
            "a mirror needs an interval or zonotope, got {}",
            other.type_name()
        ))),
    }
}

fn optional_polytope(name: &str, s: &Option<Set>) -> Result<Option<HPolytope>, SynthError> {
    s.as_ref().map(|s| as_polytope(name, s)).transpose()
}

fn as_zonotope(name: &str, s: &Set) -> Result<Zonotope, SynthError> {
    match s {
        Set::Interval(b) => Ok(b.to_zonotope()),
        Set::Zonotope(z) => Ok(z.clone()),
        other => Err(field(
            name,
            format!("must be an interval or zonotope, got {}", other.type_name()),
        )),
    }
}

fn timed(t: Vec<f64>, z: &Zonotope) -> TimedSet {
    TimedSet {
        t,
        set: Set::Zonotope(z.clone()),
        interval_hull: Set::Interval(z.interval_hull()),
    }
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
    let failed = |e: GscError| match e {
        GscError::Cancelled { .. } => SynthError::Cancelled,
        e => SynthError::Failed(e.to_string()),
    };
    let (r, history) = match &prepared.algorithm {
        Prepared::Gsc(go) => gsc_with(&prepared.problem, go, hooks).map(|r| (r, Vec::new())),
        Prepared::Pgsc(po) => pgsc_with(&prepared.problem, po, hooks).map(|r| (r, Vec::new())),
        Prepared::Ipgsc(io) => ipgsc_with(&prepared.problem, io, hooks),
        Prepared::Roc(ro) => {
            let r = roc_with(&prepared.problem, ro, hooks).map_err(failed)?;
            return Ok(feedback_document(p, &r, start));
        }
        Prepared::Iproc(io) => {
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
    doc.metrics.trust_region = history
        .into_iter()
        .map(|s: TrustRegionStep| TrustRegionReport {
            initial_cost: s.initial_cost,
            cost: s.cost,
            status: s.status,
            iterations: s.iterations,
        })
        .collect();
    Ok(doc)
}

/// A validated problem, ready to run.
pub struct PreparedProblem {
    pub problem: GscProblem,
    pub algorithm: Prepared,
    pub state_set: Option<HPolytope>,
    pub final_set: Option<HPolytope>,
}

/// The algorithm with its options.
pub enum Prepared {
    Gsc(GscOptions),
    Pgsc(PgscOptions),
    Ipgsc(Box<IpgscOptions>),
    Roc(Box<RocOptions>),
    Iproc(Box<IprocOptions>),
}

/// Checks every field of a problem (dimensions, sizes, options) without running anything;
/// errors name the field.
pub fn prepare(p: &SynthesisProblem) -> Result<PreparedProblem, SynthError> {
    let spec = p.model.spec().map_err(|e| field("model", e.to_string()))?;
    let nx = spec.states.len();
    let nu = spec.inputs.len();
    let x0 = as_zonotope("initial_set", &p.initial_set)?;
    if x0.dim() != nx {
        return Err(field(
            "initial_set",
            format!("dimension {} ≠ {nx} states", x0.dim()),
        ));
    }
    let u = as_polytope("input_set", &p.input_set)?;
    if u.dim() != nu {
        return Err(field(
            "input_set",
            format!("dimension {} ≠ {nu} inputs", u.dim()),
        ));
    }
    let w = match &p.disturbance_set {
        Some(s) => Some(as_zonotope("disturbance_set", s)?),
        None => None,
    };
    let x_set = optional_polytope("state_constraints", &p.state_constraints)?;
    let xf_set = optional_polytope("final_set", &p.final_set)?;
    for (name, h) in [("state_constraints", &x_set), ("final_set", &xf_set)] {
        if let Some(h) = h
            && h.dim() != nx
        {
            return Err(field(name, format!("dimension {} ≠ {nx} states", h.dim())));
        }
    }
    if let Some(inv) = &p.invariance {
        check_invariance(p, &spec, inv, &x0, w.as_ref())?;
    }
    if p.target.len() != nx || p.target.iter().any(|v| !v.is_finite()) {
        return Err(field("target", format!("needs {nx} finite entries")));
    }
    let (t_min, t_max) = crate::reach::TIME_HORIZON_RANGE;
    if !(p.time_horizon >= t_min && p.time_horizon <= t_max) {
        return Err(field(
            "time_horizon",
            format!("must be in [{t_min:e}, {t_max:e}] (model time units)"),
        ));
    }
    if p.steps == 0 || p.steps > 1000 {
        return Err(field("steps", "must be in 1..=1000"));
    }
    let feedback = matches!(p.algorithm, SynthAlgorithm::Roc | SynthAlgorithm::Iproc);
    if feedback && p.steps != 1 {
        return Err(field(
            "steps",
            "ROC and iPROC have one feedback step (m_s = 1, thesis sec. 6.1); use substeps for m_c",
        ));
    }
    if p.substeps == 0 || p.substeps > 1000 {
        return Err(field("substeps", "must be in 1..=1000"));
    }
    // The reference trajectory (5.2) has one shooting interval per substep, with n_x + n_u
    // variables each, solved with a dense BFGS Hessian.
    let intervals = p.steps * p.substeps;
    if intervals > MAX_SUBSTEPS {
        return Err(field(
            "substeps",
            format!("steps·substeps = {intervals}; at most {MAX_SUBSTEPS} substeps in all"),
        ));
    }
    let reference_variables = intervals * (nx + nu);
    if reference_variables > crate::optim::nlp::MAX_BFGS_VARS {
        return Err(field(
            "substeps",
            format!(
                "the reference trajectory would have steps·substeps·(n_x + n_u) = \
                 {reference_variables} variables; its solver takes at most {}: fewer steps or \
                 substeps",
                crate::optim::nlp::MAX_BFGS_VARS
            ),
        ));
    }
    let vector = |name: &str, v: &Option<Vec<f64>>, len: usize, positive: bool| {
        let Some(v) = v else { return Ok(()) };
        if v.len() < len {
            return Err(field(name, format!("needs {len} entries, got {}", v.len())));
        }
        match v
            .iter()
            .position(|x| !(x.is_finite() && (*x > 0.0 || !positive && *x >= 0.0)))
        {
            Some(i) if positive => Err(field(
                &format!("{name}[{i}]"),
                "must be positive and finite",
            )),
            Some(i) => Err(field(
                &format!("{name}[{i}]"),
                "must be non-negative and finite",
            )),
            None => Ok(()),
        }
    };
    vector("options.q_ref", &p.options.q_ref, nx, false)?;
    vector("options.r_ref", &p.options.r_ref, nu, true)?;
    for (name, v, len) in [
        ("options.q_ref", &p.options.q_ref, nx),
        ("options.r_ref", &p.options.r_ref, nu),
    ] {
        if v.as_ref().is_some_and(|v| v.len() != len) {
            return Err(field(name, format!("needs exactly {len} entries")));
        }
    }
    vector(
        "options.weights",
        &p.options.weights,
        p.options.horizon.min(p.steps),
        false,
    )?;
    if !p.options.zeta.is_finite() || p.options.zeta < 0.0 {
        return Err(field("options.zeta", "must be non-negative and finite"));
    }
    if let Some(w) = &w
        && w.dim() != spec.disturbances.len()
    {
        return Err(field(
            "disturbance_set",
            format!(
                "dimension {} ≠ {} disturbances",
                w.dim(),
                spec.disturbances.len()
            ),
        ));
    }
    let o = &p.options;
    match p.algorithm {
        SynthAlgorithm::Gsc if o.controller_order != 1 => {
            return Err(field(
                "options.controller_order",
                "GSC templates are affine (κ = 1)",
            ));
        }
        SynthAlgorithm::Pgsc | SynthAlgorithm::Ipgsc | SynthAlgorithm::Iproc
            if !(1..=8).contains(&o.controller_order) =>
        {
            return Err(field("options.controller_order", "must be in 1..=8"));
        }
        _ => {}
    }
    if p.algorithm == SynthAlgorithm::Ipgsc {
        o.trust_region
            .validate()
            .map_err(|(f, m)| field(&format!("options.trust_region.{f}"), m))?;
    }
    if matches!(
        p.algorithm,
        SynthAlgorithm::Pgsc | SynthAlgorithm::Ipgsc | SynthAlgorithm::Iproc
    ) {
        let count = crate::synth::polynomial::template_size(nx, o.controller_order)
            .saturating_mul(nu)
            .saturating_mul(p.substeps)
            .saturating_mul(o.horizon.min(p.steps));
        if count > crate::synth::polynomial::MAX_TEMPLATE_PARAMETERS {
            return Err(field(
                "options.controller_order",
                format!(
                    "{count} template parameters (n_u·C(κ+n_x, n_x)·substeps·horizon) exceed {}",
                    crate::synth::polynomial::MAX_TEMPLATE_PARAMETERS
                ),
            ));
        }
    }
    if o.sigma.is_some_and(|s| !(s > 0.0 && s.is_finite())) {
        return Err(field("options.sigma", "must be positive and finite"));
    }
    if !(1..=2).contains(&o.abstraction_order) {
        return Err(field("options.abstraction_order", "must be 1 or 2"));
    }
    if o.param_reach_steps == 0 || o.param_reach_steps > 1000 {
        return Err(field("options.param_reach_steps", "must be in 1..=1000"));
    }
    if o.param_error_order == 0 {
        return Err(field("options.param_error_order", "must be ≥ 1"));
    }
    if let Some(d) = o.param_degree
        && !(1..=16).contains(&d)
    {
        return Err(field("options.param_degree", "must be in 1..=16"));
    }
    if o.horizon == 0 {
        return Err(field("options.horizon", "must be ≥ 1"));
    }
    let closed_loop = match o.closed_loop.as_str() {
        "poly" => ClosedLoopMethod::Poly,
        "lin" => ClosedLoopMethod::Lin,
        other => {
            return Err(field(
                "options.closed_loop",
                format!("\"poly\" or \"lin\", got \"{other}\""),
            ));
        }
    };
    if !feedback
        && (o.tightened_input_set.is_some()
            || o.input_tightening.is_some()
            || o.tracking_tolerance.is_some()
            || o.max_reach_steps_per_substep.is_some())
    {
        return Err(field(
            "options",
            "tightened_input_set, input_tightening, tracking_tolerance and max_reach_steps_per_substep are ROC and iPROC options",
        ));
    }
    if p.algorithm != SynthAlgorithm::Roc && o.feedback_weights != WeightSearchSettings::default() {
        return Err(field(
            "options.feedback_weights",
            "is a ROC option (iPROC: options.iproc)",
        ));
    }
    if p.algorithm != SynthAlgorithm::Iproc && o.iproc != IprocSettings::default() {
        return Err(field("options.iproc", "is an iPROC option"));
    }
    if p.algorithm == SynthAlgorithm::Iproc {
        o.iproc
            .validate()
            .and_then(|()| {
                let w_generators = w.as_ref().map_or(0, |w| w.generators().ncols());
                o.iproc.validate_for(p.substeps, w_generators)
            })
            .map_err(|(f, m)| field(&format!("options.iproc.{f}"), m))?;
        if o.zeta != 0.0 {
            return Err(field(
                "options.zeta",
                "iPROC supports ζ = 0 only (the thesis' setting)",
            ));
        }
    }
    if closed_loop == ClosedLoopMethod::Lin && p.algorithm != SynthAlgorithm::Gsc {
        return Err(field(
            "options.closed_loop",
            "PGSC and iPGSC verify polynomial laws with polynomial zonotopes (\"poly\"); \"lin\" is for GSC only",
        ));
    }
    if o.reach_steps_per_substep == 0 || o.reach_steps_per_substep > 10_000 {
        return Err(field(
            "options.reach_steps_per_substep",
            "must be in 1..=10000",
        ));
    }
    for (name, value) in [
        ("options.taylor_terms", o.taylor_terms),
        ("options.zonotope_order", o.zonotope_order),
        ("options.error_order", o.error_order),
        ("options.intermediate_order", o.intermediate_order),
    ] {
        if value == 0 {
            return Err(field(name, "must be ≥ 1"));
        }
    }
    let adapted = |name: &str, s: &Option<Set>| -> Result<Option<HPolytope>, SynthError> {
        let h = optional_polytope(name, s)?;
        if let Some(h) = &h
            && h.dim() != nx
        {
            return Err(field(name, format!("dimension {} ≠ {nx}", h.dim())));
        }
        Ok(h)
    };
    let mut go = GscOptions {
        horizon: Some(o.horizon),
        weights: o.weights.clone(),
        zeta: o.zeta,
        sigma: o.sigma.unwrap_or(default_sigma(p.algorithm)),
        adapted_state_set: adapted(
            "options.adapted_state_constraints",
            &o.adapted_state_constraints,
        )?,
        adapted_final_set: adapted("options.adapted_final_set", &o.adapted_final_set)?,
        q_ref: o.q_ref.clone(),
        r_ref: o.r_ref.clone(),
        reach_steps_per_substep: o.reach_steps_per_substep,
        closed_loop,
        ..GscOptions::default()
    };
    go.reach.taylor_terms = o.taylor_terms;
    go.reach.zonotope_order = o.zonotope_order;
    go.poly.taylor_terms = o.taylor_terms;
    go.poly.zonotope_order = o.zonotope_order;
    go.poly.intermediate_order = o.intermediate_order;
    go.poly.error_order = o.error_order;
    let gp = GscProblem {
        model: spec,
        initial_set: x0,
        input_set: u.clone(),
        disturbance_set: w,
        target: DVector::from_column_slice(&p.target),
        time_horizon: p.time_horizon,
        steps: p.steps,
        substeps: p.substeps,
    };
    let pgsc_options = |go: GscOptions| PgscOptions {
        gsc: go,
        controller_order: o.controller_order,
        abstraction_order: o.abstraction_order,
        param_reach_steps: o.param_reach_steps,
        param_degree: o.param_degree,
        param_error_order: o.param_error_order,
        ..PgscOptions::default()
    };
    let algorithm = match p.algorithm {
        SynthAlgorithm::Gsc => Prepared::Gsc(go),
        SynthAlgorithm::Pgsc => Prepared::Pgsc(pgsc_options(go)),
        SynthAlgorithm::Ipgsc => Prepared::Ipgsc(Box::new(IpgscOptions {
            pgsc: pgsc_options(go),
            trust_region: o.trust_region,
            state_set: x_set.clone(),
            final_set: xf_set.clone(),
            initial_guess: o.initial_guess,
        })),
        SynthAlgorithm::Roc | SynthAlgorithm::Iproc => {
            if closed_loop == ClosedLoopMethod::Lin {
                return Err(field(
                    "options.closed_loop",
                    "ROC and iPROC verify the continuous feedback with polynomial zonotopes (\"poly\")",
                ));
            }
            o.feedback_weights
                .validate(nx, nu)
                .map_err(|(f, m)| field(&format!("options.feedback_weights.{f}"), m))?;
            let tightened = match (&o.tightened_input_set, o.input_tightening) {
                (Some(_), Some(_)) => {
                    return Err(field(
                        "options.input_tightening",
                        "give tightened_input_set or input_tightening, not both",
                    ));
                }
                (Some(s), None) => {
                    let h = as_polytope("options.tightened_input_set", s)?;
                    if h.dim() != nu {
                        return Err(field(
                            "options.tightened_input_set",
                            format!("dimension {} ≠ {nu} inputs", h.dim()),
                        ));
                    }
                    h
                }
                (None, f) => {
                    let f = f.unwrap_or(DEFAULT_INPUT_TIGHTENING);
                    if !(f > 0.0 && f <= 1.0) {
                        return Err(field("options.input_tightening", "must be in (0, 1]"));
                    }
                    shrink_about_center(&u, f).map_err(|e| field("input_set", e.to_string()))?
                }
            };
            let eps = tracking_tolerance(o, &gp.initial_set)?;
            let max_reach_steps = o
                .max_reach_steps_per_substep
                .unwrap_or(5 * o.reach_steps_per_substep);
            if max_reach_steps < o.reach_steps_per_substep
                || max_reach_steps > crate::synth::feedback::MAX_STEPS_PER_INTERVAL
            {
                return Err(field(
                    "options.max_reach_steps_per_substep",
                    format!(
                        "must be in reach_steps_per_substep..={}",
                        crate::synth::feedback::MAX_STEPS_PER_INTERVAL
                    ),
                ));
            }
            let feedback = FeedbackOptions {
                tightened_input_set: tightened,
                state_set: x_set.clone(),
                final_set: xf_set.clone(),
                sigma: o.sigma.unwrap_or(default_sigma(p.algorithm)),
                max_reach_steps,
                tracking_tolerance: eps,
            };
            if p.algorithm == SynthAlgorithm::Roc {
                Prepared::Roc(Box::new(RocOptions {
                    gsc: go,
                    feedback,
                    search: o.feedback_weights.clone(),
                }))
            } else {
                Prepared::Iproc(Box::new(IprocOptions {
                    pgsc: pgsc_options(go),
                    feedback,
                    settings: o.iproc.clone(),
                }))
            }
        }
    };
    Ok(PreparedProblem {
        problem: gp,
        algorithm,
        state_set: x_set,
        final_set: xf_set,
    })
}

/// Most substeps (steps · substeps) of a problem.
pub const MAX_SUBSTEPS: usize = 10_000;

/// Most integration steps of [`dry_run`]'s nominal simulation; a longer one is inconclusive
/// and accepted.
const DRY_RUN_SIMULATION_STEPS: usize = 100_000;

/// What the worker does first, without the optimization: builds the algorithm's set-up (model
/// compilation, the extended model of `lin` closed loops) and simulates the nominal trajectory
/// its reference-trajectory solver starts from (x(0) the centre of the initial set, u and w the
/// centres of their sets' boxes). A problem that fails here would fail in the worker; the
/// error names the field to change.
pub fn dry_run(prepared: &PreparedProblem) -> Result<(), SynthError> {
    let p = &prepared.problem;
    let (options, factors) = match &prepared.algorithm {
        Prepared::Gsc(go) => (
            go,
            match go.closed_loop {
                ClosedLoopMethod::Lin => p.initial_set.dim(),
                ClosedLoopMethod::Poly => 0,
            },
        ),
        Prepared::Pgsc(po) => (&po.gsc, 0),
        Prepared::Ipgsc(io) => (&io.pgsc.gsc, 0),
        Prepared::Roc(ro) => (&ro.gsc, 0),
        Prepared::Iproc(io) => (&io.pgsc.gsc, 0),
    };
    super::gsc::Setup::new(p, options, factors).map_err(|e| {
        let message = e.to_string();
        let message = message
            .strip_prefix("invalid problem: ")
            .unwrap_or(&message);
        match message.split_once(": ") {
            Some((name, rest)) if ["model", "input_set", "disturbance_set"].contains(&name) => {
                field(name, rest)
            }
            _ => field("body", message),
        }
    })?;
    let model = ExprModel::from_spec(p.model.clone()).map_err(|e| field("model", e.to_string()))?;
    let u = p
        .input_set
        .interval_hull()
        .map_err(|e| field("input_set", e.to_string()))?;
    let u0 = ((u.lower() + u.upper()) * 0.5).as_slice().to_vec();
    let w0 = p.disturbance_set.as_ref().map_or_else(
        || vec![0.0; p.model.disturbances.len()],
        |w| w.center().as_slice().to_vec(),
    );
    let settings = IntegratorSettings {
        max_steps: DRY_RUN_SIMULATION_STEPS,
        ..IntegratorSettings::default()
    };
    let run = crate::dynamics::simulate(
        &model,
        p.initial_set.center().as_slice(),
        &PiecewiseConstant::constant(0.0, u0),
        &PiecewiseConstant::constant(0.0, w0),
        0.0,
        p.time_horizon,
        &settings,
    );
    use crate::dynamics::SimError;
    match run {
        Ok(_) | Err(SimError::TooManySteps(_)) | Err(SimError::Invalid(_)) => Ok(()),
        Err(SimError::Eval { t, .. }) | Err(SimError::StepUnderflow { t }) => Err(field(
            "time_horizon",
            format!(
                "the nominal trajectory (from the centre of initial_set, u and w at the centres \
                 of their sets) leaves the domain of the dynamics at t = {t:.6e}, before the \
                 horizon; a shorter time_horizon or other sets are needed"
            ),
        )),
    }
}

/// ROC's default Ũ = 0.9 U (AROC's default tightening).
pub const DEFAULT_INPUT_TIGHTENING: f64 = 0.9;

/// `{c + f (u − c) : u ∈ U}` with `c` the centre of U's interval hull.
fn shrink_about_center(u: &HPolytope, f: f64) -> Result<HPolytope, crate::sets::SetError> {
    let hull = u.interval_hull()?;
    let c = (hull.lower() + hull.upper()) * 0.5;
    // A (c + f(u − c)) ≤ b  ⇔  A u' ≤ f b + (1 − f) A c for u' in the shrunk set.
    let b = u.b() * f + (u.a() * &c) * (1.0 - f);
    HPolytope::new(u.a().clone(), b)
}

/// ε of the online x_ff (the option or [`crate::synth::feedback::default_tracking_tolerance`]).
fn tracking_tolerance(o: &SynthOptions, x0: &Zonotope) -> Result<DVector<f64>, SynthError> {
    match &o.tracking_tolerance {
        Some(v) => {
            if v.len() != x0.dim() || v.iter().any(|e| !(*e > 0.0 && e.is_finite())) {
                return Err(field(
                    "options.tracking_tolerance",
                    format!("needs {} positive finite entries", x0.dim()),
                ));
            }
            Ok(DVector::from_column_slice(v))
        }
        None => Ok(crate::synth::feedback::default_tracking_tolerance(x0)),
    }
}

fn document(
    p: &SynthesisProblem,
    r: &GscResult,
    u: &HPolytope,
    x_set: Option<&HPolytope>,
    xf_set: Option<&HPolytope>,
    start: std::time::Instant,
) -> ControllerDocument {
    let ts = p.time_horizon / p.steps as f64;
    let tc = ts / p.substeps as f64;
    let state = x_set.map(|x| {
        r.time_interval_sets
            .iter()
            .map(|(_, _, z)| containment_margin(z, x))
            .fold(f64::INFINITY, f64::min)
    });
    let final_z = r.step_end_sets.last().expect("steps ≥ 1");
    let checks = Checks::from_margins(
        r.input_margin,
        state,
        xf_set.map(|xf| containment_margin(final_z, xf)),
    );
    let rows = matrix_rows;
    let feedback_steps = r
        .parallelotopes
        .iter()
        .zip(&r.parameters)
        .enumerate()
        .map(|(i, (par, params))| FeedbackStep {
            t: [i as f64 * ts, (i + 1) as f64 * ts],
            center: par.center().iter().cloned().collect(),
            inverse_generators: rows(
                &par.generators()
                    .clone()
                    .try_inverse()
                    .unwrap_or_else(|| DMatrix::from_element(par.dim(), par.dim(), f64::NAN)),
            ),
            parameters: params.iter().map(rows).collect(),
        })
        .collect();
    let mut time_point_sets = vec![timed(vec![0.0], &r.parallelotopes[0])];
    time_point_sets.extend(
        r.step_end_sets
            .iter()
            .enumerate()
            .map(|(i, z)| timed(vec![(i + 1) as f64 * ts], z)),
    );
    let problem = echoed_problem(p, u.dim());
    ControllerDocument {
        format: CONTROLLER_FORMAT.into(),
        version: CONTROLLER_FORMAT_VERSION,
        reachsynth_version: env!("CARGO_PKG_VERSION").into(),
        problem,
        controller: ControllerData {
            kind: p.algorithm.name().into(),
            steps: p.steps,
            substeps: p.substeps,
            step_duration: ts,
            substep_duration: tc,
            exponents: Some(r.template.exponents.clone()),
            input_scaling: Some(InputScaling {
                center: r.template.input_center.iter().cloned().collect(),
                generators: rows(&r.template.input_generators),
            }),
            feedback_steps,
            continuous_feedback: None,
        },
        time_interval_sets: r
            .time_interval_sets
            .iter()
            .map(|(a, b, z)| timed(vec![*a, *b], z))
            .collect(),
        time_point_sets,
        final_set: Set::Zonotope(final_z.clone()),
        checks,
        metrics: Metrics {
            csize: r.csize,
            seconds_reference: r.seconds_reference,
            seconds_lp: r.seconds_lp,
            seconds_reach: r.seconds_reach,
            seconds_total: start.elapsed().as_secs_f64(),
            lp_iterations: r.lp_iterations.clone(),
            reference_nlp_iterations: r.reference.nlp_iterations,
            seconds_param_reach: (!r.optimizations.is_empty()).then_some(r.seconds_param_reach),
            seconds_nlp: (!r.optimizations.is_empty()).then_some(r.seconds_nlp),
            controller_nlp: r
                .optimizations
                .iter()
                .map(|s| NlpReport {
                    initial_objective: s.initial_objective,
                    objective: s.objective,
                    max_slack: s.max_slack,
                    iterations: s.iterations,
                    status: s.status.clone(),
                })
                .collect(),
            trust_region: Vec::new(),
            feedback_weights: Vec::new(),
            closed_loop_evaluations: None,
            threads: None,
            feedback_trust_region: None,
        },
        derivation: None,
    }
}

fn matrix_rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| m.row(i).iter().cloned().collect())
        .collect()
}

/// Echoes the defaults that depend on the problem.
fn echoed_problem(p: &SynthesisProblem, nu: usize) -> SynthesisProblem {
    let mut problem = p.clone();
    problem.options.sigma = Some(problem.options.sigma.unwrap_or(default_sigma(p.algorithm)));
    if problem.options.weights.is_none() {
        let h = problem.options.horizon;
        problem.options.weights =
            Some((0..h).map(|k| if k + 1 == h { 1.0 } else { 0.0 }).collect());
    }
    let nx = p.target.len();
    if problem.options.q_ref.is_none() {
        problem.options.q_ref = Some(vec![100.0; nx]);
    }
    if problem.options.r_ref.is_none() {
        problem.options.r_ref = Some(vec![0.01; nu]);
    }
    problem
}

/// The document of a ch. 6 controller (ROC, iPROC): one feedback step whose substeps carry the
/// feedforward parameters, plus the continuous feedback.
fn feedback_document(
    p: &SynthesisProblem,
    r: &FeedbackResult,
    start: std::time::Instant,
) -> ControllerDocument {
    let tf = p.time_horizon;
    let tc = tf / p.substeps as f64;
    let checks = Checks::from_margins(r.input_margin, r.state_margin, r.final_margin);
    let par = &r.parallelotope;
    let mut problem = echoed_problem(p, r.r.len());
    if problem.options.tightened_input_set.is_none() {
        problem.options.input_tightening = Some(
            problem
                .options
                .input_tightening
                .unwrap_or(DEFAULT_INPUT_TIGHTENING),
        );
    }
    problem.options.tracking_tolerance = Some(r.tracking_tolerance.iter().cloned().collect());
    {
        problem.options.max_reach_steps_per_substep = Some(
            problem
                .options
                .max_reach_steps_per_substep
                .unwrap_or(5 * problem.options.reach_steps_per_substep),
        );
    }
    if problem.algorithm == SynthAlgorithm::Roc && problem.options.feedback_weights.threads == 0 {
        problem.options.feedback_weights.threads = r.threads;
    }
    if problem.algorithm == SynthAlgorithm::Iproc && problem.options.iproc.threads == 0 {
        problem.options.iproc.threads = r.threads;
    }
    ControllerDocument {
        format: CONTROLLER_FORMAT.into(),
        version: CONTROLLER_FORMAT_VERSION,
        reachsynth_version: env!("CARGO_PKG_VERSION").into(),
        problem,
        controller: ControllerData {
            kind: p.algorithm.name().into(),
            steps: 1,
            substeps: p.substeps,
            step_duration: tf,
            substep_duration: tc,
            exponents: Some(r.template.exponents.clone()),
            input_scaling: Some(InputScaling {
                center: r.template.input_center.iter().cloned().collect(),
                generators: matrix_rows(&r.template.input_generators),
            }),
            feedback_steps: vec![FeedbackStep {
                t: [0.0, tf],
                center: par.center().iter().cloned().collect(),
                inverse_generators: matrix_rows(
                    &par.generators()
                        .clone()
                        .try_inverse()
                        .unwrap_or_else(|| DMatrix::from_element(par.dim(), par.dim(), f64::NAN)),
                ),
                parameters: r.parameters.iter().map(matrix_rows).collect(),
            }],
            continuous_feedback: Some(ContinuousFeedback {
                gains: r.gains.iter().map(matrix_rows).collect(),
                q: r.q.iter().cloned().collect(),
                r: r.r.iter().cloned().collect(),
                tracking_tolerance: r.tracking_tolerance.iter().cloned().collect(),
            }),
        },
        time_interval_sets: r
            .closed_loop
            .time_interval
            .iter()
            .map(|(a, b, z)| timed(vec![*a, *b], z))
            .collect(),
        time_point_sets: vec![timed(vec![0.0], par), timed(vec![tf], &r.closed_loop.end)],
        final_set: Set::Zonotope(r.closed_loop.end.clone()),
        checks,
        metrics: Metrics {
            csize: r.csize,
            seconds_reference: r.seconds_reference,
            seconds_lp: r.seconds_lp,
            seconds_reach: r.seconds_reach,
            seconds_total: start.elapsed().as_secs_f64(),
            lp_iterations: vec![r.lp_iterations],
            reference_nlp_iterations: r.reference.nlp_iterations,
            seconds_param_reach: None,
            seconds_nlp: None,
            controller_nlp: Vec::new(),
            trust_region: Vec::new(),
            feedback_weights: r.history.clone(),
            closed_loop_evaluations: Some(r.evaluations),
            threads: Some(r.threads),
            feedback_trust_region: None,
        },
        derivation: None,
    }
}

/// Integrator settings of the online `x_ff` (api/controller.md): the answer comes from the
/// fine run; the coarse run (100× looser) must agree within ε/10 in every entry, so the error
/// of the fine run is, by the usual asymptotics of DOPRI5, far inside the covered ε.
fn tracking_integrators(eps: &[f64]) -> (IntegratorSettings, IntegratorSettings) {
    let atol = eps.iter().cloned().fold(f64::INFINITY, f64::min) * 1e-3;
    let fine = IntegratorSettings {
        rtol: 1e-11,
        atol: atol * 1e-2,
        ..IntegratorSettings::default()
    };
    let coarse = IntegratorSettings {
        rtol: 1e-9,
        atol,
        ..IntegratorSettings::default()
    };
    (fine, coarse)
}

/// A controller document ready for online use: the model compiled once when the law needs
/// it (ROC, iPROC integrate `x_ff`).
pub struct OnlineLaw {
    pub doc: std::sync::Arc<ControllerDocument>,
    model: Option<ExprModel>,
}

impl OnlineLaw {
    pub fn new(doc: std::sync::Arc<ControllerDocument>) -> Result<OnlineLaw, String> {
        let model = match &doc.controller.continuous_feedback {
            Some(_) => Some(
                doc.problem
                    .model
                    .compile()
                    .map_err(|e| format!("model: {e}"))?,
            ),
            None => None,
        };
        Ok(OnlineLaw { doc, model })
    }

    /// See [`ControllerDocument::control`].
    pub fn control(&self, t: f64, x_step: &[f64], x: Option<&[f64]>) -> Result<Vec<f64>, String> {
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
    pub fn control(&self, t: f64, x_step: &[f64], x: Option<&[f64]>) -> Result<Vec<f64>, String> {
        match &self.controller.continuous_feedback {
            Some(_) => {
                let model = self
                    .problem
                    .model
                    .compile()
                    .map_err(|e| format!("model: {e}"))?;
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
    ) -> Result<Vec<f64>, String> {
        // Validates t and x_step; the whole law for piecewise-constant controllers.
        let u_ff = self.feedforward(t, x_step)?;
        let (Some(_), Some(model)) = (&self.controller.continuous_feedback, model) else {
            return Ok(u_ff);
        };
        let x = x.ok_or("x: the current state is required by this controller (ROC, iPROC)")?;
        let n = x_step.len();
        if x.len() != n || x.iter().any(|v| !v.is_finite()) {
            return Err(format!("x needs {n} finite entries"));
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
    ) -> Result<TrackingLaw, String> {
        let c = &self.controller;
        let fb = c
            .continuous_feedback
            .as_ref()
            .ok_or("the controller has no continuous feedback")?;
        let n = x_step.len();
        if fb.gains.len() != c.substeps
            || fb.tracking_tolerance.len() != n
            || fb.gains.iter().any(|k| k.iter().any(|row| row.len() != n))
        {
            return Err(format!(
                "continuous_feedback needs {} gains of n_x = {n} columns and {n} tolerances",
                c.substeps
            ));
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
                .map_err(|e| format!("x_ff: {e}"))
        };
        let tracked = run(&fine)?;
        let check = run(&coarse)?;
        for k in 0..=16 {
            let t = until * k as f64 / 16.0;
            let (a, b) = (tracked.at(t), check.at(t));
            for i in 0..n {
                if (a[i] - b[i]).abs() > 0.1 * fb.tracking_tolerance[i] {
                    return Err(format!(
                        "x_ff: the integration error estimate {:.2e} of state {i} at t = {t} exceeds a tenth of the covered tracking_tolerance {:.2e}",
                        (a[i] - b[i]).abs(),
                        fb.tracking_tolerance[i]
                    ));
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
    pub fn feedforward(&self, t: f64, x_step: &[f64]) -> Result<Vec<f64>, String> {
        let c = &self.controller;
        let tf = c.step_duration * c.steps as f64;
        let tol = 1e-9 * tf.max(1.0);
        if !t.is_finite() || t < -tol || t > tf + tol {
            return Err(format!("t = {t} outside [0, {tf}]"));
        }
        let i = ((t / c.step_duration).floor().max(0.0) as usize).min(c.steps - 1);
        let local = t - i as f64 * c.step_duration;
        let j = ((local / c.substep_duration).floor().max(0.0) as usize).min(c.substeps - 1);
        let step = &c.feedback_steps[i];
        let n = step.center.len();
        if x_step.len() != n || x_step.iter().any(|v| !v.is_finite()) {
            return Err(format!("x_step needs {n} finite entries"));
        }
        let d: Vec<f64> = (0..n).map(|k| x_step[k] - step.center[k]).collect();
        let beta: Vec<f64> = step
            .inverse_generators
            .iter()
            .map(|row| row.iter().zip(&d).map(|(a, b)| a * b).sum())
            .collect();
        // Monomials β^{E_k}: O(a·n).
        let monomials: Vec<f64> = match &c.exponents {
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
        let params = step
            .parameters
            .get(j)
            .ok_or_else(|| format!("feedback step {i} has no parameters for substep {j}"))?;
        if params.iter().any(|row| row.len() != monomials.len())
            || c.exponents
                .as_ref()
                .is_some_and(|e| e.iter().any(|ek| ek.len() != n))
        {
            return Err(format!(
                "feedback step {i}: parameter rows need {} entries and exponents {n}",
                monomials.len()
            ));
        }
        let scaled: Vec<f64> = params
            .iter()
            .map(|row| row.iter().zip(&monomials).map(|(a, b)| a * b).sum())
            .collect();
        if let Some(s) = &c.input_scaling
            && (s.generators.len() != s.center.len()
                || s.generators.iter().any(|row| row.len() != scaled.len()))
        {
            return Err("input_scaling does not match the parameters".into());
        }
        Ok(match &c.input_scaling {
            Some(s) => s
                .center
                .iter()
                .zip(&s.generators)
                .map(|(c0, row)| c0 + row.iter().zip(&scaled).map(|(a, b)| a * b).sum::<f64>())
                .collect(),
            None => scaled,
        })
    }
}

/// Outcome of [`verify`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerifyReport {
    pub samples: usize,
    pub checked_states: usize,
    pub checked_inputs: usize,
    /// Largest factor norm of a sampled state in the zonotope covering its time (≤ 1 inside;
    /// an upper bound from the minimum-2-norm factors where that bound is already ≤ 1).
    pub worst_set_norm: f64,
    /// Largest input-constraint violation (≤ 0 inside).
    pub worst_input_violation: f64,
    /// Largest state-constraint / final-set violation (≤ 0 inside), if those sets are given.
    pub worst_state_violation: Option<f64>,
    pub worst_final_violation: Option<f64>,
    /// The first violations found (at most 20), human-readable.
    pub violations: Vec<String>,
}

/// One sampled state of [`verify`] against the time-interval sets covering `t` and X.
#[allow(clippy::type_complexity)]
fn check_sampled_state(
    report: &mut VerifyReport,
    sets: &[(
        f64,
        f64,
        Zonotope,
        crate::sets::IntervalBox,
        crate::sets::containment::FactorNormBound,
    )],
    x_set: Option<&HPolytope>,
    run: usize,
    t: f64,
    xt: &DVector<f64>,
) -> Result<(), String> {
    let note = |r: &mut VerifyReport, msg: String| {
        if r.violations.len() < 20 {
            r.violations.push(msg);
        }
    };
    let mut best = f64::INFINITY;
    for (a, b, z, hull, bound) in sets {
        if *a <= t + 1e-12 && t <= *b + 1e-12 {
            // Box hull (necessary), minimum-2-norm factors (sufficient), LP (exact).
            let norm = if !hull.contains_point_tol(xt, 1e-9) {
                f64::INFINITY
            } else if let Some(u) = bound.upper(xt).filter(|u| *u <= 1.0) {
                u
            } else if bound.shows_inside(z, xt, 30) {
                1.0
            } else {
                z.factor_norm_of(xt).map_err(|e| e.to_string())?
            };
            best = best.min(norm);
            if best <= 1.0 {
                break;
            }
        }
    }
    report.checked_states += 1;
    if best > report.worst_set_norm {
        report.worst_set_norm = best;
    }
    if best > 1.0 + 1e-7 {
        note(
            report,
            format!(
                "sample {run}: x({t}) = {:?} outside the verified set",
                xt.as_slice()
            ),
        );
    }
    if let (Some(xs), Some(w)) = (x_set, report.worst_state_violation.as_mut()) {
        let v = xs.max_violation(xt).map_err(|e| e.to_string())?;
        *w = w.max(v);
        if v > 1e-9 {
            note(
                report,
                format!("sample {run}: x({t}) violates X by {v:.3e}"),
            );
        }
    }
    Ok(())
}

/// What [`closed_loop_samples`] reports, in the order it happens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SampleEvent<'a> {
    /// Run `run` is at state `x` at time `t` (24 reports per step or per substep with a
    /// continuous feedback, both ends included).
    State {
        run: usize,
        t: f64,
        x: &'a DVector<f64>,
    },
    /// Run `run` applies input `u` at time `t` (once per substep, or at every state report
    /// with a continuous feedback).
    Input { run: usize, t: f64, u: &'a [f64] },
    /// Run `run` ends at `x` (time t_f).
    Final { run: usize, x: &'a [f64] },
}

/// Closed-loop random simulation of a controller document with DOPRI5: `samples` initial
/// states from X(0) (vertices among them), piecewise-constant disturbances from W with
/// extreme values, the online law of the document (api/controller.md). `visit` sees every
/// state, input and final state; an error it returns stops the simulation.
pub fn closed_loop_samples(
    doc: &ControllerDocument,
    samples: usize,
    seed: u64,
    mut visit: impl FnMut(SampleEvent<'_>) -> Result<(), String>,
) -> Result<(), String> {
    use crate::dynamics::{
        IntegratorSettings, PiecewiseConstant, random_piecewise_constant, simulate,
    };
    let p = &doc.problem;
    let model = p.model.compile().map_err(|e| format!("model: {e}"))?;
    let dims = crate::dynamics::Model::dims(&model);
    let mut rng = crate::rng::SplitMix64::new(seed);
    let x0s = p
        .initial_set
        .sample(&mut rng, samples, 0.4)
        .map_err(|e| e.to_string())?;
    let c = &doc.controller;
    let tracking_model = doc.controller.continuous_feedback.as_ref().map(|_| &model);
    for (run, x0) in x0s.iter().enumerate() {
        let mut x = x0.iter().cloned().collect::<Vec<f64>>();
        if let Some(model) = tracking_model {
            // ROC, iPROC: the continuous law along the run, x_ff integrated as online.
            let tf = c.step_duration;
            let law = doc.tracking_law(model, &x, tf)?;
            let w = match &p.disturbance_set {
                Some(s) => {
                    random_piecewise_constant(s, 0.0, tf, (1 + run % 6) * c.substeps, 0.7, &mut rng)
                        .map_err(|e| e.to_string())?
                }
                None => PiecewiseConstant::constant(0.0, vec![0.0; dims.disturbances]),
            };
            let tr = simulate(model, &x, &law, &w, 0.0, tf, &IntegratorSettings::default())
                .map_err(|e| e.to_string())?;
            let checks = 24 * c.substeps;
            let mut u = vec![0.0; dims.inputs];
            for k in 0..=checks {
                let t = tf * k as f64 / checks as f64;
                let xt = DVector::from_vec(tr.at(t));
                visit(SampleEvent::State { run, t, x: &xt })?;
                law.input(t.min(tf.next_down()), xt.as_slice(), &mut u);
                visit(SampleEvent::Input { run, t, u: &u })?;
            }
            x = tr.final_state().to_vec();
        } else {
            for i in 0..c.steps {
                let t0 = i as f64 * c.step_duration;
                let t1 = t0 + c.step_duration;
                let mut values = Vec::with_capacity(c.substeps);
                for j in 0..c.substeps {
                    let t = t0 + (j as f64 + 0.5) * c.substep_duration;
                    let u = doc.feedforward(t, &x)?;
                    visit(SampleEvent::Input { run, t, u: &u })?;
                    values.push(u);
                }
                let signal = PiecewiseConstant {
                    times: (0..c.substeps)
                        .map(|j| t0 + j as f64 * c.substep_duration)
                        .collect(),
                    values,
                };
                let w = match &p.disturbance_set {
                    Some(s) => random_piecewise_constant(s, t0, t1, 1 + run % 6, 0.7, &mut rng)
                        .map_err(|e| e.to_string())?,
                    None => PiecewiseConstant::constant(t0, vec![0.0; dims.disturbances]),
                };
                let tr = simulate(
                    &model,
                    &x,
                    &signal,
                    &w,
                    t0,
                    t1,
                    &IntegratorSettings::default(),
                )
                .map_err(|e| e.to_string())?;
                for k in 0..=24 {
                    let t = t0 + c.step_duration * k as f64 / 24.0;
                    let xt = DVector::from_vec(tr.at(t));
                    visit(SampleEvent::State { run, t, x: &xt })?;
                }
                x = tr.final_state().to_vec();
            }
        }
        visit(SampleEvent::Final { run, x: &x })?;
    }
    Ok(())
}

/// Checks a controller document by [`closed_loop_samples`]: every sampled state against the
/// time-interval set covering its time (exact zonotope membership) and X, every input against
/// U, every final state against X_f.
pub fn verify(doc: &ControllerDocument, samples: usize, seed: u64) -> Result<VerifyReport, String> {
    let p = &doc.problem;
    let u_set = as_polytope("input_set", &p.input_set).map_err(|e| e.to_string())?;
    let x_set =
        optional_polytope("state_constraints", &p.state_constraints).map_err(|e| e.to_string())?;
    let xf_set = optional_polytope("final_set", &p.final_set).map_err(|e| e.to_string())?;
    // Box hulls computed once: the cheap pre-check before each membership LP.
    #[allow(clippy::type_complexity)]
    let sets: Vec<(
        f64,
        f64,
        Zonotope,
        crate::sets::IntervalBox,
        crate::sets::containment::FactorNormBound,
    )> = doc
        .time_interval_sets
        .iter()
        .map(|s| match &s.set {
            Set::Zonotope(z) => Ok((
                s.t[0],
                s.t[1],
                z.clone(),
                z.interval_hull(),
                crate::sets::containment::FactorNormBound::new(z),
            )),
            other => Err(format!("time-interval set of type {}", other.type_name())),
        })
        .collect::<Result<_, _>>()?;
    let mut report = VerifyReport {
        samples,
        checked_states: 0,
        checked_inputs: 0,
        worst_set_norm: 0.0,
        worst_input_violation: f64::NEG_INFINITY,
        worst_state_violation: x_set.as_ref().map(|_| f64::NEG_INFINITY),
        worst_final_violation: xf_set.as_ref().map(|_| f64::NEG_INFINITY),
        violations: Vec::new(),
    };
    let note = |r: &mut VerifyReport, msg: String| {
        if r.violations.len() < 20 {
            r.violations.push(msg);
        }
    };
    closed_loop_samples(doc, samples, seed, |event| {
        match event {
            SampleEvent::State { run, t, x } => {
                check_sampled_state(&mut report, &sets, x_set.as_ref(), run, t, x)?
            }
            SampleEvent::Input { run, t, u } => {
                let viol = u_set
                    .max_violation(&DVector::from_column_slice(u))
                    .map_err(|e| e.to_string())?;
                report.worst_input_violation = report.worst_input_violation.max(viol);
                report.checked_inputs += 1;
                if viol > 1e-9 {
                    note(
                        &mut report,
                        format!("sample {run}: u = {u:?} at t = {t} violates U by {viol:.3e}"),
                    );
                }
            }
            SampleEvent::Final { run, x } => {
                if let (Some(xf), Some(w)) = (&xf_set, report.worst_final_violation.as_mut()) {
                    let v = xf
                        .max_violation(&DVector::from_column_slice(x))
                        .map_err(|e| e.to_string())?;
                    *w = w.max(v);
                    if v > 1e-9 {
                        note(
                            &mut report,
                            format!("sample {run}: x(t_f) violates X_f by {v:.3e}"),
                        );
                    }
                }
            }
        }
        Ok(())
    })?;
    Ok(report)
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
