//! Verified planning over a primitive library (api/planner.md): from a start state, a chain of
//! primitives placed by the symmetries of the dynamics that reaches a goal set, avoids every
//! obstacle and stays in the drivable area — found by an A* search ([`search`]) and proved by
//! a separate checker ([`check`]) before it is returned. [`execute`] evaluates the plan's law
//! at a world-frame state.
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
pub mod search;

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

/// Most steps of one plan.
pub const MAX_PLAN_STEPS: usize = 1000;
/// Most search nodes of one request.
pub const MAX_NODE_BUDGET: usize = 5_000_000;
/// Longest time budget of one request (milliseconds).
pub const MAX_TIME_BUDGET_MS: u64 = 120_000;
/// Most obstacles of one request.
pub const MAX_OBSTACLES: usize = 100_000;
/// Most timed obstacle polygons of one request (all obstacles together).
pub const MAX_OBSTACLE_POLYGONS: usize = 1_000_000;
/// Most drivable-area polygons.
pub const MAX_AREA_POLYGONS: usize = 100_000;

/// A planning request (api/planner.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRequest {
    /// The library to plan over (the service's library id; ignored offline, where the
    /// library is a file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub library: Option<String>,
    pub start: Start,
    /// The world time of the start (obstacle trajectories are in the same clock).
    #[serde(default)]
    pub start_time: f64,
    pub goal: Goal,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<Obstacle>,
    /// Polygons whose union every occupancy must lie inside; empty: the whole plane.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub drivable_area: Vec<Shape>,
    #[serde(default)]
    pub limits: Limits,
    #[serde(default)]
    pub search: SearchSettings,
}

/// Where the vehicle is: a state, or a set of states that must lie in the first primitive's
/// moved initial set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Start {
    State(Vec<f64>),
    Set(Set),
}

/// The goal: the last moved final set, projected onto `states`, must lie in `set`; its end
/// time in `time` when given.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Goal {
    pub states: Vec<usize>,
    pub set: Set,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<[f64; 2]>,
}

/// Budgets of one search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// Most primitives in a plan.
    pub max_steps: usize,
    /// Wall-clock budget of the search (milliseconds).
    pub time_budget_ms: u64,
    /// Most search nodes generated (bounds the memory).
    pub max_nodes: usize,
}

impl Default for Limits {
    fn default() -> Limits {
        Limits {
            max_steps: 50,
            time_budget_ms: 2000,
            max_nodes: 200_000,
        }
    }
}

/// How the search runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchSettings {
    /// Skip a node when one of the same primitive in the same pose cell (and time cell, with
    /// dynamic obstacles or a goal time window) was expanded at no larger cost.
    pub dominance: bool,
    /// Cell size of translated coordinates.
    pub position_resolution: f64,
    /// Cell size of the rotation angle (radians).
    pub heading_resolution: f64,
    /// Cell size of the start time (seconds).
    pub time_resolution: f64,
    /// The lower bound of the remaining duration that orders the search.
    pub heuristic: HeuristicKind,
}

/// Which admissible heuristic orders the search (api/planner.md); each is a lower bound of
/// the remaining duration, combined with the wait for the goal's time window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum HeuristicKind {
    /// The library's cost-to-go table over the graph, obstacles ignored ([`heuristic`]).
    #[default]
    CostToGo,
    /// The distance to the goal over the library's largest speed.
    Distance,
    /// Only the wait for the goal window (a uniform-cost search otherwise).
    None,
}

impl Default for SearchSettings {
    fn default() -> SearchSettings {
        SearchSettings {
            dominance: true,
            position_resolution: 0.5,
            heading_resolution: 0.05,
            time_resolution: 0.25,
            heuristic: HeuristicKind::CostToGo,
        }
    }
}

/// Why a request was refused (`field` its JSON path).
pub type PlanInputError = InputError;

/// One primitive as the planner sees it (valid primitives only).
#[derive(Debug, Clone)]
pub struct PlannerPrimitive {
    pub id: String,
    pub initial: Zonotope,
    pub final_set: Zonotope,
    pub duration: f64,
    pub occupancy: Vec<Occupancy>,
    /// The hull of all occupancy polygons over the whole span (`None` without occupancy).
    pub occupancy_hull: Option<TimedPolygon>,
    /// Consecutive occupancy polygons in groups of [`OCCUPANCY_GROUP`]: each group's hull over
    /// its time span and the range of its members (the search tests coarse to fine).
    pub occupancy_groups: Vec<(TimedPolygon, std::ops::Range<usize>)>,
    /// The original when this primitive is a mirror image.
    pub mirror_of: Option<String>,
    pub document: std::sync::Arc<ControllerDocument>,
    initial_box: IntervalBox,
    initial_bound: FactorNormBound,
    /// Successors `(index, margin)`.
    successors: Vec<(u32, f64)>,
}

/// Occupancy polygons per group of [`PlannerPrimitive::occupancy_groups`].
pub const OCCUPANCY_GROUP: usize = 8;

/// An octagon containing occupancy polygons, over the hull of their times: the intersection
/// of the supporting half-planes in the 8 directions `kπ/4`, its vertices padded by
/// `1e-9·(1 + s)` (far above the rounding of the supports and the line intersections). Eight
/// vertices keep the search's coarse tests cheap.
fn hull_of(occupancy: &[Occupancy]) -> TimedPolygon {
    let pts: Vec<[f64; 2]> = occupancy
        .iter()
        .flat_map(|o| o.polygon.vertices().iter().copied())
        .collect();
    let t = occupancy
        .iter()
        .fold([f64::INFINITY, f64::NEG_INFINITY], |t, o| {
            [t[0].min(o.t[0]), t[1].max(o.t[1])]
        });
    TimedPolygon {
        t,
        polygon: octagon(&pts),
    }
}

/// The octagon of [`hull_of`] around points.
fn octagon(pts: &[[f64; 2]]) -> ConvexPolygon {
    let s = pts
        .iter()
        .map(|p| p[0].abs().max(p[1].abs()))
        .fold(0.0, f64::max);
    let dirs: Vec<[f64; 2]> = (0..8)
        .map(|k| {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            [a.cos(), a.sin()]
        })
        .collect();
    let h: Vec<f64> = dirs
        .iter()
        .map(|u| {
            pts.iter()
                .map(|p| u[0] * p[0] + u[1] * p[1])
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    let corners: Vec<[f64; 2]> = (0..8)
        .map(|k| {
            let (a, b) = (dirs[k], dirs[(k + 1) % 8]);
            let det = a[0] * b[1] - a[1] * b[0];
            let (ha, hb) = (h[k], h[(k + 1) % 8]);
            [(ha * b[1] - hb * a[1]) / det, (a[0] * hb - b[0] * ha) / det]
        })
        .collect();
    ConvexPolygon::hull(&corners).padded(1e-9 * (1.0 + s))
}

/// Why a library cannot be planned over.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LibraryError {
    #[error("the library has no valid primitive")]
    Empty,
    #[error("primitive {id}: {message}")]
    Primitive { id: String, message: String },
    #[error("the primitives do not share one invariance and dimension")]
    Mixed,
    #[error("vehicle: {0}")]
    Vehicle(String),
}

/// The valid primitives of one library with their graph, ready for planning.
#[derive(Debug, Clone)]
pub struct PlanningLibrary {
    pub name: String,
    pub invariance: Invariance,
    pub vehicle: Option<Vehicle>,
    pub dim: usize,
    pub primitives: Vec<PlannerPrimitive>,
    by_id: HashMap<String, u32>,
    /// Cost-to-go tables by the goal coordinates they measure (at most
    /// [`COST_TO_GO_TABLES`], the first one made for the rotated position pair).
    cost_to_go: Arc<Mutex<Vec<CostToGoEntry>>>,
}

/// A cost-to-go table and the sorted state coordinates it measures.
type CostToGoEntry = (Vec<usize>, Arc<CostToGo>);

/// Most cost-to-go tables kept per library (one per choice of goal coordinates).
pub const COST_TO_GO_TABLES: usize = 8;

fn zonotope_of(id: &str, what: &str, s: &Set) -> Result<Zonotope, LibraryError> {
    match s {
        Set::Zonotope(z) => Ok(z.clone()),
        Set::Interval(b) => Ok(b.to_zonotope()),
        other => Err(LibraryError::Primitive {
            id: id.into(),
            message: format!("{what} is a {}, not a zonotope", other.type_name()),
        }),
    }
}

/// One primitive handed to [`PlanningLibrary::new`].
pub struct PrimitiveInput {
    pub id: String,
    pub document: std::sync::Arc<ControllerDocument>,
    pub occupancy: Vec<Occupancy>,
    pub mirror_of: Option<String>,
}

impl PlanningLibrary {
    /// The valid primitives of a library document and its graph.
    pub fn from_document(doc: &LibraryDocument) -> Result<PlanningLibrary, LibraryError> {
        let inputs = doc
            .primitives
            .iter()
            .filter(|p| p.valid && p.document.checks.valid)
            .map(|p| PrimitiveInput {
                id: p.id.clone(),
                document: std::sync::Arc::new(p.document.clone()),
                occupancy: p.occupancy.clone(),
                mirror_of: match &p.document.derivation {
                    Some(d) if d.transform == DerivationKind::Mirror => d.from.clone(),
                    _ => None,
                },
            })
            .collect();
        PlanningLibrary::new(
            &doc.spec.name,
            doc.spec.vehicle.clone(),
            inputs,
            &doc.graph.edges,
        )
    }

    /// A planning library from valid primitives and the edges among them (edges naming
    /// other primitives are ignored). Primitives whose checks failed are refused.
    pub fn new(
        name: &str,
        vehicle: Option<Vehicle>,
        inputs: Vec<PrimitiveInput>,
        edges: &[Edge],
    ) -> Result<PlanningLibrary, LibraryError> {
        let first = inputs.first().ok_or(LibraryError::Empty)?;
        let invariance = first
            .document
            .problem
            .invariance
            .clone()
            .unwrap_or_default();
        let dim = first.document.problem.target.len();
        let mut primitives = Vec::with_capacity(inputs.len());
        let mut by_id = HashMap::new();
        for p in inputs {
            if !p.document.checks.valid {
                return Err(LibraryError::Primitive {
                    id: p.id,
                    message: "it failed its checks".into(),
                });
            }
            let inv = p.document.problem.invariance.clone().unwrap_or_default();
            if inv != invariance || p.document.problem.target.len() != dim {
                return Err(LibraryError::Mixed);
            }
            let initial = zonotope_of(&p.id, "initial_set", &p.document.problem.initial_set)?;
            let final_set = zonotope_of(&p.id, "final_set", &p.document.final_set)?;
            let duration = p.document.problem.time_horizon;
            let occupancy_hull = (!p.occupancy.is_empty()).then(|| hull_of(&p.occupancy));
            let occupancy_groups = (0..p.occupancy.len())
                .step_by(OCCUPANCY_GROUP)
                .map(|a| {
                    let r = a..(a + OCCUPANCY_GROUP).min(p.occupancy.len());
                    (hull_of(&p.occupancy[r.clone()]), r)
                })
                .collect();
            by_id.insert(p.id.clone(), primitives.len() as u32);
            primitives.push(PlannerPrimitive {
                initial_box: initial.interval_hull(),
                initial_bound: FactorNormBound::new(&initial),
                id: p.id,
                initial,
                final_set,
                duration,
                occupancy: p.occupancy,
                occupancy_hull,
                occupancy_groups,
                mirror_of: p.mirror_of,
                document: p.document,
                successors: Vec::new(),
            });
        }
        for e in edges {
            if let (Some(&a), Some(&b)) = (by_id.get(&e.from), by_id.get(&e.to)) {
                primitives[a as usize].successors.push((b, e.margin));
            }
        }
        for p in &mut primitives {
            p.successors.sort_by_key(|s| s.0);
            p.successors.dedup_by_key(|s| s.0);
        }
        if let Some(v) = &vehicle {
            let ok = match &invariance.rotation {
                Some(r) => {
                    v.position == r.position && v.heading.is_none_or(|h| h == r.angle)
                        || primitives.iter().all(|p| p.occupancy.is_empty())
                }
                None => true,
            };
            if !ok {
                return Err(LibraryError::Vehicle(
                    "with a rotation invariance the vehicle's position must be its position pair and its heading its angle".into(),
                ));
            }
        }
        let lib = PlanningLibrary {
            name: name.to_string(),
            invariance,
            vehicle,
            dim,
            primitives,
            by_id,
            cost_to_go: Arc::default(),
        };
        // Goals over positions are the common case: their table is made with the library.
        if let Some(r) = &lib.invariance.rotation {
            let mut pair = r.position.to_vec();
            pair.sort_unstable();
            lib.cost_to_go(&pair);
        }
        Ok(lib)
    }

    /// The cost-to-go table over the sorted state coordinates `coords` ([`heuristic`]),
    /// made on first use and kept (the oldest dropped beyond [`COST_TO_GO_TABLES`]).
    pub fn cost_to_go(&self, coords: &[usize]) -> Arc<CostToGo> {
        let mut tables = self
            .cost_to_go
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some((_, t)) = tables.iter().find(|(c, _)| c == coords) {
            return t.clone();
        }
        let table = Arc::new(CostToGo::new(self, coords));
        if tables.len() >= COST_TO_GO_TABLES {
            tables.remove(1);
        }
        tables.push((coords.to_vec(), table.clone()));
        table
    }

    pub fn index_of(&self, id: &str) -> Option<u32> {
        self.by_id.get(id).copied()
    }

    pub fn primitive(&self, k: u32) -> &PlannerPrimitive {
        &self.primitives[k as usize]
    }

    /// The successors `(index, margin)` of primitive `k` in the stored graph.
    pub fn successors(&self, k: u32) -> &[(u32, f64)] {
        &self.primitives[k as usize].successors
    }

    /// Whether the library has occupancies (a vehicle).
    pub fn has_occupancy(&self) -> bool {
        self.primitives.iter().any(|p| !p.occupancy.is_empty())
    }
}

/// The symmetry transform placing a primitive: `x ↦ M x + d` with `M` the rotation by
/// `rotation` of the invariance's position pair (identity without one), `d` the `translation`
/// of each translated coordinate (in `invariance.translation` order) and `rotation` added to
/// the heading. `mirror` says the primitive is the mirror image of `mirror_of`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
pub struct Transform {
    pub rotation: f64,
    pub translation: Vec<f64>,
    pub mirror: bool,
}

impl Transform {
    /// The transform of the map `(M, d)` of [`Invariance::aligning_map`].
    pub fn from_map(inv: &Invariance, d: &DVector<f64>, mirror: bool) -> Transform {
        Transform {
            rotation: inv.rotation.as_ref().map_or(0.0, |r| d[r.angle]),
            translation: inv.translation.iter().map(|&k| d[k]).collect(),
            mirror,
        }
    }

    /// `(M, d)` of an `n`-state system; an error when the transform does not fit the
    /// invariance.
    pub fn map(&self, inv: &Invariance, n: usize) -> Result<(DMatrix<f64>, DVector<f64>), String> {
        if self.translation.len() != inv.translation.len() {
            return Err(format!(
                "translation has {} entries; the invariance translates {} coordinates",
                self.translation.len(),
                inv.translation.len()
            ));
        }
        if !self.rotation.is_finite() || self.translation.iter().any(|v| !v.is_finite()) {
            return Err("the transform is not finite".into());
        }
        if inv.rotation.is_none() && self.rotation != 0.0 {
            return Err("a rotation, but the invariance has none".into());
        }
        let (m, _) = inv.pose_map(n, self.rotation, [0.0, 0.0]);
        let mut d = DVector::zeros(n);
        for (&k, &v) in inv.translation.iter().zip(&self.translation) {
            d[k] = v;
        }
        if let Some(r) = &inv.rotation {
            d[r.angle] = self.rotation;
        }
        Ok((m, d))
    }

    /// The plane part of the transform for a vehicle: `(φ, shift)` moving occupancy polygons.
    pub fn plane(&self, inv: &Invariance, vehicle: &Vehicle, d: &DVector<f64>) -> (f64, [f64; 2]) {
        let phi = if inv.rotation.is_some() {
            self.rotation
        } else {
            0.0
        };
        (phi, [d[vehicle.position[0]], d[vehicle.position[1]]])
    }
}

/// A placed primitive: the search's output and the checker's input.
#[derive(Debug, Clone, PartialEq)]
pub struct StepPlacement {
    pub primitive: u32,
    pub transform: Transform,
    pub start_time: f64,
}

/// The timed obstacle polygons of a request, with their origin.
#[derive(Debug, Clone)]
pub struct WorldPolygon {
    pub obstacle: usize,
    pub polygon: TimedPolygon,
}

/// The goal, checked.
#[derive(Debug, Clone)]
pub struct PreparedGoal {
    pub states: Vec<usize>,
    pub set: GoalSet,
    pub hull: IntervalBox,
    pub time: Option<[f64; 2]>,
}

/// A goal set in a form whose containment test is exact for zonotopes.
#[derive(Debug, Clone)]
pub enum GoalSet {
    Box(IntervalBox),
    Polytope(HPolytope),
    Zonotope(Zonotope),
}

impl GoalSet {
    /// `z ⊆ goal` (exact: the interval hull for boxes, support functions for polytopes, the
    /// exact zonotope test).
    pub fn contains(&self, z: &Zonotope) -> Result<bool, SetError> {
        match self {
            GoalSet::Box(b) => Ok(z.interval_hull().is_subset(b)),
            GoalSet::Polytope(h) => z.is_subset_of_hpolytope(h),
            GoalSet::Zonotope(o) => z.is_subset_of_zonotope_exact(o),
        }
    }
}

/// A request checked against a library: everything the search and the checker read.
pub struct PlanProblem {
    pub start: StartSet,
    pub start_time: f64,
    pub goal: PreparedGoal,
    pub obstacles: Vec<WorldPolygon>,
    pub area: Option<DrivableArea>,
    /// The area as the search tests it: grown by half the checker's tolerance, so that what
    /// the search accepts (with its f64-rotated polygons) the checker accepts too.
    pub search_area: Option<DrivableArea>,
    pub limits: Limits,
    pub search: SearchSettings,
    /// Whether any obstacle moves (then time matters to dominance).
    pub dynamic: bool,
}

/// The start, checked.
#[derive(Debug, Clone)]
pub enum StartSet {
    State(DVector<f64>),
    Set(Zonotope),
}

impl StartSet {
    pub fn center(&self) -> DVector<f64> {
        match self {
            StartSet::State(x) => x.clone(),
            StartSet::Set(z) => z.center().clone(),
        }
    }
}

fn err(field: impl Into<String>, message: impl Into<String>) -> InputError {
    InputError::new(field, message)
}

/// Reads a request (`field` paths name the member at fault).
pub fn parse_request(value: Value) -> Result<PlanRequest, InputError> {
    from_value(value, "")
}

/// Checks a request against a library: dimensions, finiteness, bounded sizes, shapes.
pub fn prepare(req: &PlanRequest, lib: &PlanningLibrary) -> Result<PlanProblem, InputError> {
    let n = lib.dim;
    let start = match &req.start {
        Start::State(x) => {
            if x.len() != n {
                return Err(err(
                    "start.state",
                    format!(
                        "has {} entries; the library's system has {n} states",
                        x.len()
                    ),
                ));
            }
            if let Some(k) = x.iter().position(|v| !v.is_finite()) {
                return Err(err(format!("start.state[{k}]"), "not finite"));
            }
            StartSet::State(DVector::from_column_slice(x))
        }
        Start::Set(s) => {
            if s.dim() != n {
                return Err(err(
                    "start.set",
                    format!("has dimension {}; the system has {n} states", s.dim()),
                ));
            }
            match s {
                Set::Interval(b) => StartSet::Set(b.to_zonotope()),
                Set::Zonotope(z) => StartSet::Set(z.clone()),
                other => {
                    return Err(err(
                        "start.set",
                        format!(
                            "an interval or zonotope is needed, got {}",
                            other.type_name()
                        ),
                    ));
                }
            }
        }
    };
    if !req.start_time.is_finite() {
        return Err(err("start_time", "not finite"));
    }
    let g = &req.goal;
    if g.states.is_empty() || g.states.len() > n {
        return Err(err("goal.states", format!("needs 1 to {n} state indices")));
    }
    for (i, &k) in g.states.iter().enumerate() {
        if k >= n {
            return Err(err(
                format!("goal.states[{i}]"),
                format!("{k} is not a state index (the system has {n} states)"),
            ));
        }
        if g.states[..i].contains(&k) {
            return Err(err(format!("goal.states[{i}]"), format!("{k} repeated")));
        }
    }
    if g.set.dim() != g.states.len() {
        return Err(err(
            "goal.set",
            format!(
                "has dimension {}; goal.states names {}",
                g.set.dim(),
                g.states.len()
            ),
        ));
    }
    let set = match &g.set {
        Set::Interval(b) => GoalSet::Box(b.clone()),
        Set::HPolytope(h) => GoalSet::Polytope(h.clone()),
        Set::Zonotope(z) => GoalSet::Zonotope(z.clone()),
        other => {
            return Err(err(
                "goal.set",
                format!(
                    "an interval, polytope or zonotope is needed, got {}",
                    other.type_name()
                ),
            ));
        }
    };
    let hull = g
        .set
        .interval_hull()
        .map_err(|e| err("goal.set", e.to_string()))?;
    if let Some(t) = g.time
        && !(t[0].is_finite() && t[1].is_finite() && t[0] <= t[1])
    {
        return Err(err(
            "goal.time",
            "needs finite [start, end] with start ≤ end",
        ));
    }
    if req.obstacles.len() > MAX_OBSTACLES {
        return Err(err(
            "obstacles",
            format!("at most {MAX_OBSTACLES} obstacles"),
        ));
    }
    let mut obstacles = Vec::new();
    let mut dynamic = false;
    for (i, o) in req.obstacles.iter().enumerate() {
        let polys = o
            .timed_polygons()
            .map_err(|e| err(format!("obstacles[{i}].{}", e.field), e.message))?;
        dynamic |= !matches!(o, Obstacle::Static { .. });
        if obstacles.len() + polys.len() > MAX_OBSTACLE_POLYGONS {
            return Err(err(
                format!("obstacles[{i}]"),
                format!("the obstacles have more than {MAX_OBSTACLE_POLYGONS} timed polygons"),
            ));
        }
        obstacles.extend(polys.into_iter().map(|polygon| WorldPolygon {
            obstacle: i,
            polygon,
        }));
    }
    if (!req.obstacles.is_empty() || !req.drivable_area.is_empty()) && !lib.has_occupancy() {
        return Err(err(
            if req.obstacles.is_empty() {
                "drivable_area"
            } else {
                "obstacles"
            },
            "the library has no occupancy (its specification declares no vehicle)",
        ));
    }
    if req.drivable_area.len() > MAX_AREA_POLYGONS {
        return Err(err(
            "drivable_area",
            format!("at most {MAX_AREA_POLYGONS} polygons"),
        ));
    }
    let (area, search_area) = if req.drivable_area.is_empty() {
        (None, None)
    } else {
        let polys = req
            .drivable_area
            .iter()
            .enumerate()
            .map(|(i, s)| {
                s.enclosing_polygon()
                    .map_err(|e| err(format!("drivable_area[{i}]"), e.to_string()))
                    .and_then(|p| match s {
                        // A circle's enclosing polygon would enlarge the area: refuse it.
                        Shape::Circle { .. } => Err(err(
                            format!("drivable_area[{i}]"),
                            "circles cannot be enclosed from inside; give a polygon",
                        )),
                        _ => Ok(p),
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        (
            Some(DrivableArea::new(&polys)),
            Some(DrivableArea::with_tolerance(
                &polys,
                super::area::AREA_TOL / 2.0,
            )),
        )
    };
    let l = req.limits;
    if l.max_steps == 0 || l.max_steps > MAX_PLAN_STEPS {
        return Err(err(
            "limits.max_steps",
            format!("must be in 1..={MAX_PLAN_STEPS}"),
        ));
    }
    if l.max_nodes == 0 || l.max_nodes > MAX_NODE_BUDGET {
        return Err(err(
            "limits.max_nodes",
            format!("must be in 1..={MAX_NODE_BUDGET}"),
        ));
    }
    if l.time_budget_ms == 0 || l.time_budget_ms > MAX_TIME_BUDGET_MS {
        return Err(err(
            "limits.time_budget_ms",
            format!("must be in 1..={MAX_TIME_BUDGET_MS}"),
        ));
    }
    let s = req.search;
    for (name, v) in [
        ("search.position_resolution", s.position_resolution),
        ("search.heading_resolution", s.heading_resolution),
        ("search.time_resolution", s.time_resolution),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(err(name, "must be finite and positive"));
        }
    }
    Ok(PlanProblem {
        start,
        start_time: req.start_time,
        goal: PreparedGoal {
            states: g.states.clone(),
            set,
            hull,
            time: g.time,
        },
        obstacles,
        area,
        search_area,
        limits: l,
        search: s,
        dynamic,
    })
}

/// The moved set `M·Z + d`.
pub fn moved(z: &Zonotope, m: &DMatrix<f64>, d: &DVector<f64>) -> Result<Zonotope, SetError> {
    z.linear_map(m)?.translate(d)
}

/// A primitive's occupancy polygons in the world: moved by the transform's plane part, times
/// shifted by `start_time`.
pub fn world_occupancy(
    lib: &PlanningLibrary,
    p: &PlannerPrimitive,
    t: &Transform,
    d: &DVector<f64>,
    start_time: f64,
) -> Vec<Occupancy> {
    let Some(vehicle) = &lib.vehicle else {
        return Vec::new();
    };
    let (phi, shift) = t.plane(&lib.invariance, vehicle, d);
    let (c, s) = (
        crate::sets::Interval::point(phi).cos(),
        crate::sets::Interval::point(phi).sin(),
    );
    p.occupancy
        .iter()
        .map(|o| Occupancy {
            t: [o.t[0] + start_time, o.t[1] + start_time],
            polygon: o.polygon.moved_by(c, s, shift, [false, false]),
        })
        .collect()
}

/// `x ∈ Z` for a primitive's initial set in its frame (box, factor-norm bound, exact LP).
pub fn in_initial(p: &PlannerPrimitive, x: &DVector<f64>) -> Result<bool, SetError> {
    let scale = 1.0 + p.initial.center().amax() + p.initial_box.radius().amax();
    if !p.initial_box.contains_point_tol(x, 1e-9 * scale) {
        return Ok(false);
    }
    if p.initial_bound.upper(x).is_some_and(|u| u <= 1.0) {
        return Ok(true);
    }
    p.initial.contains_point(x)
}

/// Whether the placed primitive's moved initial set holds the start (a point, or the whole
/// start set, exactly).
pub fn start_fits(
    p: &PlannerPrimitive,
    start: &StartSet,
    m: &DMatrix<f64>,
    d: &DVector<f64>,
) -> Result<bool, SetError> {
    match start {
        StartSet::State(x) => in_initial(p, &(m.transpose() * (x - d))),
        StartSet::Set(z) => {
            let local = z.translate(&(-d))?.linear_map(&m.transpose())?;
            let hull = local.interval_hull();
            let scale = 1.0 + p.initial.center().amax() + p.initial_box.radius().amax();
            let tol = 1e-9 * scale;
            let (lo, hi) = (p.initial_box.lower(), p.initial_box.upper());
            if (0..lo.len()).any(|k| hull.lower()[k] < lo[k] - tol || hull.upper()[k] > hi[k] + tol)
            {
                return Ok(false);
            }
            local.is_subset_of_zonotope_exact(&p.initial)
        }
    }
}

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
