//! The reach-avoid problem format and the controller document of `reachsynth synth`
//! (`api/problem.md`, `api/controller.md`).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::gsc::{
    ClosedLoopMethod, GscError, GscOptions, GscProblem, GscResult, containment_margin, gsc_with,
};
use super::hooks::{Hooks, no_hooks};
use super::ipgsc::{InitialGuess, IpgscOptions, TrustRegionStep, ipgsc_with};
use super::pgsc::{PgscOptions, pgsc_with};
use super::trust_region::{TrustRegionIteration, TrustRegionSettings};
use crate::dynamics::ModelRef;
use crate::reach::TimedSet;
use crate::sets::{HPolytope, Set, Zonotope};

/// Controller synthesis algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SynthAlgorithm {
    Gsc,
    Pgsc,
    Ipgsc,
}

impl SynthAlgorithm {
    pub fn name(self) -> &'static str {
        match self {
            SynthAlgorithm::Gsc => "gsc",
            SynthAlgorithm::Pgsc => "pgsc",
            SynthAlgorithm::Ipgsc => "ipgsc",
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
    pub invariance: Option<crate::planner::Invariance>,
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

fn as_polytope(name: &str, s: &Set) -> Result<HPolytope, SynthError> {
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
    let (r, history) = match &prepared.algorithm {
        Prepared::Gsc(go) => gsc_with(&prepared.problem, go, hooks).map(|r| (r, Vec::new())),
        Prepared::Pgsc(po) => pgsc_with(&prepared.problem, po, hooks).map(|r| (r, Vec::new())),
        Prepared::Ipgsc(io) => ipgsc_with(&prepared.problem, io, hooks),
    }
    .map_err(|e| match e {
        GscError::Cancelled { .. } => SynthError::Cancelled,
        e => SynthError::Failed(e.to_string()),
    })?;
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
        inv.validate(nx).map_err(|e| field("invariance", e))?;
    }
    if p.target.len() != nx || p.target.iter().any(|v| !v.is_finite()) {
        return Err(field("target", format!("needs {nx} finite entries")));
    }
    if !(p.time_horizon > 0.0 && p.time_horizon.is_finite()) {
        return Err(field("time_horizon", "must be positive"));
    }
    if p.steps == 0 || p.steps > 1000 {
        return Err(field("steps", "must be in 1..=1000"));
    }
    if p.substeps == 0 || p.substeps > 1000 {
        return Err(field("substeps", "must be in 1..=1000"));
    }
    let o = &p.options;
    match p.algorithm {
        SynthAlgorithm::Gsc if o.controller_order != 1 => {
            return Err(field(
                "options.controller_order",
                "GSC templates are affine (κ = 1)",
            ));
        }
        SynthAlgorithm::Pgsc | SynthAlgorithm::Ipgsc if !(1..=8).contains(&o.controller_order) => {
            return Err(field("options.controller_order", "must be in 1..=8"));
        }
        _ => {}
    }
    if p.algorithm == SynthAlgorithm::Ipgsc {
        o.trust_region
            .validate()
            .map_err(|(f, m)| field(&format!("options.trust_region.{f}"), m))?;
    }
    if matches!(p.algorithm, SynthAlgorithm::Pgsc | SynthAlgorithm::Ipgsc) {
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
    if o.taylor_terms == 0
        || o.zonotope_order == 0
        || o.error_order == 0
        || o.intermediate_order == 0
    {
        return Err(field("options", "orders and taylor_terms must be ≥ 1"));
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
    };
    Ok(PreparedProblem {
        problem: gp,
        algorithm,
        state_set: x_set,
        final_set: xf_set,
    })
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
    let check = |margin: f64| Check {
        satisfied: margin >= 0.0,
        margin,
    };
    let input = check(r.input_margin);
    let state = x_set.map(|x| {
        check(
            r.time_interval_sets
                .iter()
                .map(|(_, _, z)| containment_margin(z, x))
                .fold(f64::INFINITY, f64::min),
        )
    });
    let final_z = r.step_end_sets.last().expect("steps ≥ 1");
    let final_check = xf_set.map(|xf| check(containment_margin(final_z, xf)));
    let valid = input.satisfied
        && state.as_ref().is_none_or(|c| c.satisfied)
        && final_check.as_ref().is_none_or(|c| c.satisfied);
    let rows = |m: &DMatrix<f64>| -> Vec<Vec<f64>> {
        (0..m.nrows())
            .map(|i| m.row(i).iter().cloned().collect())
            .collect()
    };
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
    let mut problem = p.clone();
    // Echo the defaults that depend on the problem.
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
        problem.options.r_ref = Some(vec![0.01; u.dim()]);
    }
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
        },
        time_interval_sets: r
            .time_interval_sets
            .iter()
            .map(|(a, b, z)| timed(vec![*a, *b], z))
            .collect(),
        time_point_sets,
        final_set: Set::Zonotope(final_z.clone()),
        checks: Checks {
            input,
            state,
            final_set: final_check,
            valid,
        },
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
        },
    }
}

impl ControllerDocument {
    /// The online law (api/controller.md): `u` for time `t` and the state `x_step` measured at
    /// the start of the feedback step containing `t`. `O(n_x² + n_u n_x)`.
    pub fn control(&self, t: f64, x_step: &[f64]) -> Result<Vec<f64>, String> {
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

/// Closed-loop random simulation of a controller document with DOPRI5: `samples` initial states
/// from X(0) (vertices among them), piecewise-constant disturbances from W with extreme values,
/// every sample checked against the time-interval set covering its time (exact zonotope
/// membership), U, X and X_f.
pub fn verify(doc: &ControllerDocument, samples: usize, seed: u64) -> Result<VerifyReport, String> {
    use crate::dynamics::{
        IntegratorSettings, PiecewiseConstant, random_piecewise_constant, simulate,
    };
    let p = &doc.problem;
    let model = p.model.compile().map_err(|e| format!("model: {e}"))?;
    let dims = crate::dynamics::Model::dims(&model);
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
    let mut rng = crate::rng::SplitMix64::new(seed);
    let x0s = p
        .initial_set
        .sample(&mut rng, samples, 0.4)
        .map_err(|e| e.to_string())?;
    let c = &doc.controller;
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
    for (run, x0) in x0s.iter().enumerate() {
        let mut x = x0.iter().cloned().collect::<Vec<f64>>();
        for i in 0..c.steps {
            let t0 = i as f64 * c.step_duration;
            let t1 = t0 + c.step_duration;
            let mut values = Vec::with_capacity(c.substeps);
            for j in 0..c.substeps {
                let t = t0 + (j as f64 + 0.5) * c.substep_duration;
                let u = doc.control(t, &x)?;
                let viol = u_set
                    .max_violation(&DVector::from_column_slice(&u))
                    .map_err(|e| e.to_string())?;
                report.worst_input_violation = report.worst_input_violation.max(viol);
                report.checked_inputs += 1;
                if viol > 1e-9 {
                    note(
                        &mut report,
                        format!("sample {run}: u = {u:?} at t = {t} violates U by {viol:.3e}"),
                    );
                }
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
                let mut best = f64::INFINITY;
                for (a, b, z, hull, bound) in &sets {
                    if *a <= t + 1e-12 && t <= *b + 1e-12 {
                        // Box hull (necessary), minimum-2-norm factors (sufficient), LP (exact).
                        let norm = if !hull.contains_point_tol(&xt, 1e-9) {
                            f64::INFINITY
                        } else if let Some(u) = bound.upper(&xt).filter(|u| *u <= 1.0) {
                            u
                        } else if bound.shows_inside(z, &xt, 30) {
                            1.0
                        } else {
                            z.factor_norm_of(&xt).map_err(|e| e.to_string())?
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
                        &mut report,
                        format!(
                            "sample {run}: x({t}) = {:?} outside the verified set",
                            xt.as_slice()
                        ),
                    );
                }
                if let (Some(xs), Some(w)) = (&x_set, report.worst_state_violation.as_mut()) {
                    let v = xs.max_violation(&xt).map_err(|e| e.to_string())?;
                    *w = w.max(v);
                    if v > 1e-9 {
                        note(
                            &mut report,
                            format!("sample {run}: x({t}) violates X by {v:.3e}"),
                        );
                    }
                }
            }
            x = tr.final_state().to_vec();
        }
        if let (Some(xf), Some(w)) = (&xf_set, report.worst_final_violation.as_mut()) {
            let v = xf
                .max_violation(&DVector::from_column_slice(&x))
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
    Ok(report)
}
