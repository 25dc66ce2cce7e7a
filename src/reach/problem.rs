//! The reachability problem and result formats of `reachsynth reach` (`api/reach.md`).

use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::ReachError;
use super::lin::{InputSet, LinOptions, reach_lin};
use super::linear::{LinearOptions, propagate};
use super::poly::{PolyOptions, reach_poly};
use crate::dynamics::{Model, ModelRef};
use crate::sets::conversions::MinNormBound;
use crate::sets::{IntervalBox, PolyZonotope, ReductionMethod, Set, Zonotope};

/// Reachability algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algorithm {
    /// `linear` for models detected as affine, `lin` otherwise.
    #[default]
    Auto,
    Linear,
    Lin,
    Poly,
}

fn default_taylor_terms() -> usize {
    4
}
fn default_zonotope_order() -> usize {
    50
}
fn default_intermediate_order() -> usize {
    50
}
fn default_error_order() -> usize {
    15
}
fn default_tensor_order() -> usize {
    2
}
fn default_enlargement() -> f64 {
    1.1
}
fn default_max_error_iterations() -> usize {
    100
}

/// Options with their defaults (echoed in the result).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReachOptions {
    #[serde(default)]
    pub algorithm: Algorithm,
    /// Upper bound of the step length; the horizon is split into `ceil(horizon/time_step)`
    /// equal steps. Default: horizon / 100.
    #[serde(default)]
    pub time_step: Option<f64>,
    /// Taylor terms µ of (2.38); raised automatically until ε < 1.
    #[serde(default = "default_taylor_terms")]
    pub taylor_terms: usize,
    /// Order of the stored sets.
    #[serde(default = "default_zonotope_order")]
    pub zonotope_order: usize,
    /// Order of intermediate sets in polynomialization (unused by `linear` and `lin`).
    #[serde(default = "default_intermediate_order")]
    pub intermediate_order: usize,
    /// Order of the sets entering the abstraction error in polynomialization.
    #[serde(default = "default_error_order")]
    pub error_order: usize,
    /// 2 for `lin`, 3 for `poly` (CORA's tensorOrder).
    #[serde(default = "default_tensor_order")]
    pub tensor_order: usize,
    #[serde(default)]
    pub reduction: ReductionMethod,
    /// Bound of the exponential-series truncation: "elementwise" (default) or "thesis".
    #[serde(default)]
    pub remainder: super::linear::Remainder,
    /// Enlargement of the applied abstraction error per iteration.
    #[serde(default = "default_enlargement")]
    pub error_enlargement: f64,
    #[serde(default = "default_max_error_iterations")]
    pub max_error_iterations: usize,
}

impl Default for ReachOptions {
    fn default() -> Self {
        serde_json::from_str("{}").expect("defaults deserialize")
    }
}

/// A reachability problem.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReachProblem {
    pub model: ModelRef,
    pub initial_set: Set,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_set: Option<Set>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance_set: Option<Set>,
    pub time_horizon: f64,
    #[serde(default)]
    pub options: ReachOptions,
}

/// A set with its time (a point or an interval).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimedSet {
    pub t: Vec<f64>,
    pub set: Set,
    pub interval_hull: Set,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReachStats {
    pub algorithm: Algorithm,
    pub steps: usize,
    pub time_step: f64,
    pub seconds: f64,
    pub max_generators: usize,
}

/// The result of a reachability run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReachResult {
    pub time_interval_sets: Vec<TimedSet>,
    pub time_point_sets: Vec<TimedSet>,
    pub stats: ReachStats,
    pub options: ReachOptions,
}

/// Horizons of reachability and synthesis problems, in the model's time units: below, steps
/// underflow (`5e-324 / 8 = 0`); above, no dynamics of engineering interest stays finite and
/// the exponential series of a step cannot converge.
pub const TIME_HORIZON_RANGE: (f64, f64) = (1e-6, 1e6);

/// Most steps of one run.
pub const MAX_STEPS: usize = 1_000_000;

/// Outer zonotope of any set of the JSON format (boxes and zonotopes exactly; ellipsoids by
/// Th. 4.3 with 2n generators; H-polytopes by Prop. 4.3; PZs by Prop. 4.4).
pub fn outer_zonotope(field: &str, s: &Set) -> Result<Zonotope, ReachError> {
    let wrap = |e: crate::sets::SetError| ReachError::Field {
        field: field.into(),
        message: e.to_string(),
    };
    Ok(match s {
        Set::Interval(b) => b.to_zonotope(),
        Set::Zonotope(z) => z.clone(),
        Set::PolyZonotope(p) => p.to_zonotope(),
        Set::Ellipsoid(e) => e
            .to_zonotope_outer(2 * e.dim(), MinNormBound::Auto, 1)
            .map_err(wrap)?,
        Set::HPolytope(h) => h.to_parallelotope().map_err(wrap)?,
    })
}

fn input_set(field: &str, s: &Option<Set>, dim: usize) -> Result<InputSet, ReachError> {
    match s {
        None => Ok(InputSet {
            center: DVector::zeros(dim),
            generators: DMatrix::zeros(dim, 0),
        }),
        Some(s) => {
            if s.dim() != dim {
                return Err(ReachError::Field {
                    field: field.into(),
                    message: format!("dimension {} but the model has {dim}", s.dim()),
                });
            }
            Ok(InputSet::from_zonotope(&outer_zonotope(field, s)?))
        }
    }
}

/// A validated reachability problem: what [`validate`] found out about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachPlan {
    /// The algorithm after resolving `auto`.
    pub algorithm: Algorithm,
    /// Number of equal steps covering the horizon.
    pub steps: usize,
    /// Their length `time_horizon / steps` (at most `options.time_step`).
    pub time_step: f64,
    pub states: usize,
}

/// Checks every field of a reachability problem without running it; errors name the field.
pub fn validate(problem: &ReachProblem) -> Result<ReachPlan, ReachError> {
    let model = problem.model.compile()?;
    plan(problem, &model)
}

fn plan(problem: &ReachProblem, model: &dyn Model) -> Result<ReachPlan, ReachError> {
    let d = model.dims();
    let o = problem.options;
    let field = |f: &str, m: String| ReachError::Field {
        field: f.into(),
        message: m,
    };
    let (t_min, t_max) = TIME_HORIZON_RANGE;
    if !(problem.time_horizon >= t_min && problem.time_horizon <= t_max) {
        return Err(field(
            "time_horizon",
            format!(
                "must be in [{t_min:e}, {t_max:e}] (model time units), got {}",
                problem.time_horizon
            ),
        ));
    }
    let dt = o.time_step.unwrap_or(problem.time_horizon / 100.0);
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(field(
            "options.time_step",
            format!("must be positive, got {dt}"),
        ));
    }
    let steps_f = (problem.time_horizon / dt - 1e-9).ceil().max(1.0);
    if steps_f > MAX_STEPS as f64 {
        return Err(field(
            "options.time_step",
            format!("time_horizon/time_step needs more than {MAX_STEPS} steps"),
        ));
    }
    let steps = steps_f as usize;
    if o.zonotope_order == 0 {
        return Err(field("options.zonotope_order", "must be ≥ 1".into()));
    }
    if o.taylor_terms == 0 {
        return Err(field("options.taylor_terms", "must be ≥ 1".into()));
    }
    if problem.initial_set.dim() != d.states {
        return Err(field(
            "initial_set",
            format!(
                "dimension {} but the model has {} states",
                problem.initial_set.dim(),
                d.states
            ),
        ));
    }
    for (name, set, dim) in [
        ("input_set", &problem.input_set, d.inputs),
        ("disturbance_set", &problem.disturbance_set, d.disturbances),
    ] {
        if let Some(s) = set
            && s.dim() != dim
        {
            return Err(field(
                name,
                format!("dimension {} but the model has {dim}", s.dim()),
            ));
        }
    }
    let algorithm = match o.algorithm {
        Algorithm::Auto if model.linear_form().is_some() => Algorithm::Linear,
        Algorithm::Auto => Algorithm::Lin,
        Algorithm::Linear if model.linear_form().is_none() => {
            return Err(field(
                "options.algorithm",
                "\"linear\" needs a model that is affine in x, u, w".into(),
            ));
        }
        a => a,
    };
    Ok(ReachPlan {
        algorithm,
        steps,
        time_step: problem.time_horizon / steps as f64,
        states: d.states,
    })
}

/// Runs a reachability problem.
pub fn reach(problem: &ReachProblem) -> Result<ReachResult, ReachError> {
    reach_monitored(problem, crate::monitor::Unmonitored)
}

/// Runs a reachability problem, reporting each step `k` of `steps` to `monitor` before it is
/// computed; a [`crate::monitor::Flow::Stop`] ends the run with [`ReachError::Cancelled`].
pub fn reach_monitored(
    problem: &ReachProblem,
    mut monitor: impl crate::monitor::Monitor,
) -> Result<ReachResult, ReachError> {
    let start = Instant::now();
    let model = problem.model.compile()?;
    let d = model.dims();
    let o = problem.options;
    let ReachPlan {
        algorithm,
        steps,
        time_step: r,
        ..
    } = plan(problem, &model)?;
    let x0 = outer_zonotope("initial_set", &problem.initial_set)?;
    let u = input_set("input_set", &problem.input_set, d.inputs)?;
    let w = input_set("disturbance_set", &problem.disturbance_set, d.disturbances)?;
    let progress = |s: crate::monitor::Step| monitor.step(s);
    let (ti, tp) = match algorithm {
        Algorithm::Linear => {
            let lf = model
                .linear_form()
                .expect("plan() checked that the model is affine");
            // V = B U ⊕ E W ⊕ {c}.
            let center = &lf.b * &u.center + &lf.e * &w.center + &lf.c;
            let gens =
                crate::sets::linalg::hcat(&(&lf.b * &u.generators), &(&lf.e * &w.generators));
            let v = Zonotope::new(center, gens)?;
            let opts = LinearOptions {
                time_step: r,
                taylor_terms: o.taylor_terms,
                remainder: o.remainder,
                zonotope_order: o.zonotope_order,
                reduction: o.reduction,
            };
            let (ti, tp, _) = propagate(&lf.a, &v, &x0, steps, &opts, progress)?;
            (ti, tp)
        }
        Algorithm::Lin => {
            let opts = LinOptions {
                time_step: r,
                taylor_terms: o.taylor_terms,
                remainder: o.remainder,
                zonotope_order: o.zonotope_order,
                reduction: o.reduction,
                enlargement: o.error_enlargement,
                max_error_iterations: o.max_error_iterations,
            };
            reach_lin(&model, &x0, &u, &w, steps, &opts, progress)?
        }
        Algorithm::Poly => {
            let opts = PolyOptions {
                time_step: r,
                taylor_terms: o.taylor_terms,
                remainder: o.remainder,
                zonotope_order: o.zonotope_order,
                intermediate_order: o.intermediate_order,
                error_order: o.error_order,
                reduction: o.reduction,
                enlargement: o.error_enlargement,
                max_error_iterations: o.max_error_iterations,
            };
            let x0_pz = match &problem.initial_set {
                Set::PolyZonotope(p) => p.clone(),
                _ => PolyZonotope::from_zonotope(&x0),
            };
            let (ti, tp) = reach_poly(&model, &x0_pz, &u, &w, steps, &opts, progress)?;
            return Ok(finish(
                algorithm,
                steps,
                r,
                start,
                o,
                &Set::PolyZonotope(x0_pz),
                ti.into_iter().map(Set::PolyZonotope).collect(),
                tp.into_iter().map(Set::PolyZonotope).collect(),
            ));
        }
        Algorithm::Auto => unreachable!("resolved above"),
    };
    Ok(finish(
        algorithm,
        steps,
        r,
        start,
        o,
        &Set::Zonotope(x0),
        ti.into_iter().map(Set::Zonotope).collect(),
        tp.into_iter().map(Set::Zonotope).collect(),
    ))
}

fn generators(s: &Set) -> usize {
    match s {
        Set::Zonotope(z) => z.num_generators(),
        Set::PolyZonotope(p) => p.num_dependent() + p.num_independent(),
        _ => 0,
    }
}

#[allow(clippy::too_many_arguments)]
fn finish(
    algorithm: Algorithm,
    steps: usize,
    r: f64,
    start: Instant,
    o: ReachOptions,
    x0: &Set,
    ti: Vec<Set>,
    tp: Vec<Set>,
) -> ReachResult {
    let timed = |t: Vec<f64>, s: Set| TimedSet {
        t,
        interval_hull: Set::Interval(s.interval_hull().expect("zonotopes and PZs have box hulls")),
        set: s,
    };
    let max_generators = ti
        .iter()
        .chain(tp.iter())
        .map(generators)
        .max()
        .unwrap_or(0);
    let mut time_point_sets = vec![timed(vec![0.0], x0.clone())];
    time_point_sets.extend(
        tp.into_iter()
            .enumerate()
            .map(|(k, s)| timed(vec![(k + 1) as f64 * r], s)),
    );
    ReachResult {
        time_interval_sets: ti
            .into_iter()
            .enumerate()
            .map(|(k, s)| timed(vec![k as f64 * r, (k + 1) as f64 * r], s))
            .collect(),
        time_point_sets,
        stats: ReachStats {
            algorithm,
            steps,
            time_step: r,
            seconds: start.elapsed().as_secs_f64(),
            max_generators,
        },
        options: o,
    }
}

impl ReachResult {
    /// Box hull of the time-interval set covering `t` (`None` outside the horizon).
    pub fn hull_at(&self, t: f64) -> Option<IntervalBox> {
        self.time_interval_sets
            .iter()
            .find(|s| s.t[0] <= t && t <= s.t[1])
            .and_then(|s| match &s.interval_hull {
                Set::Interval(b) => Some(b.clone()),
                _ => None,
            })
    }
}
