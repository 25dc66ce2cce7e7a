//! A plan request as users write it (api/planner.md): the start, the goal, the obstacles and
//! the drivable area, the search settings and their limits.

use super::*;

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
