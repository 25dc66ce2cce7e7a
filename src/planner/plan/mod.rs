//! Verified planning over a primitive library (api/planner.md): from a start state, a chain of
//! primitives placed by the symmetries of the dynamics that reaches a goal set, avoids every
//! obstacle and stays in the drivable area — found by an A* search ([`search`]) and proved by
//! a separate checker ([`check`]) before it is returned. [`execute`] evaluates the plan's law
//! at a world-frame state. The request is in `request`, the library the search reads in
//! `planning_library`, the request checked against it (start, goal, world-frame obstacles,
//! placements) in `problem`; this module runs them.
//!
//! A primitive is *placed* by a transform `x ↦ M x + d` of the invariance (a rotation by φ of
//! the position pair with the heading shifted by φ, and shifts of the translated coordinates):
//! its moved initial set is `M·X₀ + d`, its moved final set `M·X_f + d`, its occupancy the
//! frame's polygons rotated by φ and shifted, its times shifted by the step's start time (the
//! dynamics are time-invariant). Mirror images are primitives of their own in a library (the
//! `derivation` of their document), so a step's `mirror` only reports which one it is.

pub mod bench;
pub mod check;
pub mod execute;
pub mod heuristic;
mod request;
pub mod search;
pub use self::request::{
    Goal, HeuristicKind, Limits, MAX_AREA_POLYGONS, MAX_NODE_BUDGET, MAX_OBSTACLE_POLYGONS,
    MAX_OBSTACLES, MAX_PLAN_STEPS, MAX_TIME_BUDGET_MS, PlanInputError, PlanRequest, SearchSettings,
    Start,
};
mod planning_library;
pub use self::planning_library::{
    COST_TO_GO_TABLES, LibraryError, OCCUPANCY_GROUP, PlannerPrimitive, PlanningLibrary,
    PrimitiveInput,
};
mod problem;
pub use self::problem::{
    GoalSet, PlanProblem, PreparedGoal, StartSet, StepPlacement, Transform, WorldPolygon,
    in_initial, moved, parse_request, prepare, start_fits, world_occupancy,
};

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use self::heuristic::CostToGo;
use super::area::DrivableArea;
use super::automaton::Edge;
use super::library::LibraryDocument;
use super::obstacles::{Obstacle, Shape, TimedPolygon};
use super::occupancy::{Occupancy, Vehicle};
use super::polygon::ConvexPolygon;
use crate::dynamics::Invariance;
use crate::input::{InputError, from_value};
use crate::sets::containment::FactorNormBound;
use crate::sets::{HPolytope, IntervalBox, Set, SetError, Zonotope};
use crate::synth::problem::{ControllerDocument, DerivationKind};

/// Whether a plan was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum PlanStatus {
    Found,
    NoPlan,
}

/// One step of a returned plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanStep {
    pub primitive: String,
    /// The original primitive when this one is its mirror image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror_of: Option<String>,
    pub transform: Transform,
    pub start_time: f64,
    pub end_time: f64,
    /// The moved initial and final sets (world frame).
    pub initial_set: Set,
    pub final_set: Set,
    /// The moved, time-shifted occupancy (empty without a vehicle).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub occupancy: Vec<Occupancy>,
}

/// The answer to a planning request (api/planner.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanAnswer {
    pub status: PlanStatus,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<search::NoPlanReason>,
    /// Why the search stopped (`optimal`: no open node could beat the plan).
    pub stop: search::StopReason,
    pub library: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_time: Option<f64>,
    pub steps: Vec<PlanStep>,
    pub stats: search::SearchStats,
    /// The checker's report (a returned plan is always verified).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verification: Option<check::Verification>,
}

/// Why a request got no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanFailure {
    /// The request is malformed or does not fit the library (a 422 naming the field).
    #[error("{0}")]
    Input(#[from] InputError),
    /// A set operation of the search failed.
    #[error("search: {0}")]
    Search(SetError),
    /// The search produced a plan its checker rejects: a bug, never an answer.
    #[error("the plan checker rejected the search's plan: {0}")]
    Rejected(check::PlanDefect),
}

/// Plans a request over a library: search, check, answer.
pub fn solve(lib: &PlanningLibrary, req: &PlanRequest) -> Result<PlanAnswer, PlanFailure> {
    solve_with(lib, req, search::search)
}

/// [`solve`], telling `progress` of the search ([`search::search_reporting`]) and of the check.
pub fn solve_reporting(
    lib: &PlanningLibrary,
    req: &PlanRequest,
    progress: &dyn crate::synth::hooks::Progress,
) -> Result<PlanAnswer, PlanFailure> {
    solve_with(lib, req, |lib, problem| {
        let outcome = search::search_reporting(lib, problem, progress)?;
        if let Some(steps) = &outcome.steps {
            progress.report(&crate::synth::hooks::ProgressReport::phase(
                &format!(
                    "checking the plan of {} steps ({} expanded)",
                    steps.len(),
                    outcome.stats.expanded
                ),
                1,
                1,
            ));
        }
        Ok(outcome)
    })
}

/// [`solve`] with the search given: whatever it returns is checked before it is answered.
pub fn solve_with(
    lib: &PlanningLibrary,
    req: &PlanRequest,
    run: impl FnOnce(&PlanningLibrary, &PlanProblem) -> Result<search::SearchOutcome, SetError>,
) -> Result<PlanAnswer, PlanFailure> {
    let problem = prepare(req, lib)?;
    let outcome = run(lib, &problem).map_err(PlanFailure::Search)?;
    let no_plan = |reason| PlanAnswer {
        status: PlanStatus::NoPlan,
        reason: Some(reason),
        stop: outcome.stop,
        library: lib.name.clone(),
        duration: None,
        end_time: None,
        steps: Vec::new(),
        stats: outcome.stats,
        verification: None,
    };
    let Some(steps) = &outcome.steps else {
        use search::{NoPlanReason as R, StopReason as S};
        return Ok(no_plan(match outcome.stop {
            S::StartNotCovered => R::StartNotCovered,
            S::NodeBudgetSpent => R::NodeBudgetSpent,
            S::TimeBudgetSpent => R::TimeBudgetSpent,
            S::SearchExhausted | S::Optimal => R::SearchExhausted,
        }));
    };
    let (verification, mut occupancies) =
        check::check_plan_occupancy(lib, &problem, steps).map_err(PlanFailure::Rejected)?;
    let mut out = Vec::with_capacity(steps.len());
    for (k, s) in steps.iter().enumerate() {
        let p = lib.primitive(s.primitive);
        let (m, d) = s.transform.map(&lib.invariance, lib.dim).map_err(|e| {
            PlanFailure::Search(SetError::Invalid(format!("transform of {}: {e}", p.id)))
        })?;
        out.push(PlanStep {
            primitive: p.id.clone(),
            mirror_of: p.mirror_of.clone(),
            transform: s.transform.clone(),
            start_time: s.start_time,
            end_time: s.start_time + p.duration,
            initial_set: Set::Zonotope(moved(&p.initial, &m, &d).map_err(PlanFailure::Search)?),
            final_set: Set::Zonotope(moved(&p.final_set, &m, &d).map_err(PlanFailure::Search)?),
            occupancy: std::mem::take(&mut occupancies[k]),
        });
    }
    let end_time = out.last().map(|s| s.end_time);
    Ok(PlanAnswer {
        status: PlanStatus::Found,
        reason: None,
        stop: outcome.stop,
        library: lib.name.clone(),
        duration: end_time.map(|e| e - req.start_time),
        end_time,
        steps: out,
        stats: outcome.stats,
        verification: Some(verification),
    })
}

/// The placements of an answer's steps (to re-check or execute a stored plan).
pub fn placements(
    lib: &PlanningLibrary,
    answer: &PlanAnswer,
) -> Result<Vec<StepPlacement>, String> {
    answer
        .steps
        .iter()
        .map(|s| {
            Ok(StepPlacement {
                primitive: lib
                    .index_of(&s.primitive)
                    .ok_or_else(|| format!("primitive {} is not in the library", s.primitive))?,
                transform: s.transform.clone(),
                start_time: s.start_time,
            })
        })
        .collect()
}
