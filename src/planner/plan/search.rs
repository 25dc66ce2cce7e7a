//! A* over placed primitives (api/planner.md).
//!
//! A node is a primitive placed at a transform and a start time; its successors are the
//! primitive's successors in the stored graph, each placed so that its initial centre lies on
//! the node's moved final centre in every coordinate the invariance moves (the alignment the
//! graph's edge test used, so the moved final set lies in the successor's moved initial set).
//! A node is kept only if its occupancy is free of every obstacle at overlapping times and
//! inside the drivable area — tested lazily, when the node is taken from the open list to be
//! expanded (most generated nodes never are), and at once for nodes that reach the goal.
//!
//! Polygons are moved in plain f64 and tested with stricter margins than the checker's
//! ([`SEARCH_COLLISION_TOL`], the drivable area grown by half), so a plan the search accepts
//! passes the checker.
//!
//! * **Cost** `g`: the plan's duration. **Heuristic** `h = max(h_space, t_lo − t)`, both lower
//!   bounds of the remaining duration, so `h` is admissible: `t_lo − t` the time still to
//!   wait for the goal window, and `h_space` by [`HeuristicKind`]: the library's cost-to-go
//!   table at the Euclidean distance from the node's final centre to the goal's box over the
//!   goal coordinates the invariance moves ([`super::heuristic`]; the default), that distance
//!   over the library's largest speed `v_max` (the largest `‖c_f − c_0‖/T` of a primitive over
//!   those coordinates — a placed primitive moves the final centre by exactly that much), or
//!   0. A node the table marks as a dead end (no path of the graph covers the distance) is
//!   pruned.
//! * **Dominance** (optional): a node is skipped when a node of the same primitive in the same
//!   cell of the discretized transform (and start time, when obstacles move or the goal has a
//!   time window) was expanded at no larger cost.
//! * **Anytime**: the goal test runs when a node is generated; the cheapest plan found so far
//!   is kept, and the search stops when no open node can beat it (then it is optimal), or when
//!   the node or time budget is spent (then the best plan so far is returned, not proved
//!   optimal).

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};
use std::time::Instant;

use nalgebra::DVector;
use rstar::primitives::{GeomWithData, Rectangle};
use rstar::{AABB, RTree};
use serde::{Deserialize, Serialize};

use super::heuristic::CostToGo;
use super::{
    HeuristicKind, PlanProblem, PlanningLibrary, StepPlacement, Transform, moved, start_fits,
};
use crate::planner::area::bounding_box;
use crate::planner::obstacles::{COLLISION_TOL, polygons_collide_with, times_overlap};
use crate::planner::polygon::ConvexPolygon;
use crate::sets::SetError;

/// The search's collision tolerance: a thousand times the checker's, so that a placement
/// the search accepts with its f64-rotated polygons (module docs of
/// [`ConvexPolygon::rotated_approx`]) the checker, with its enclosing polygons, accepts too.
pub const SEARCH_COLLISION_TOL: f64 = 1000.0 * COLLISION_TOL;

/// Why no plan was returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum NoPlanReason {
    /// No primitive's moved initial set holds the start.
    StartNotCovered,
    /// Every reachable node was expanded (within `max_steps`) without reaching the goal.
    SearchExhausted,
    /// `limits.max_nodes` nodes were generated first.
    NodeBudgetSpent,
    /// `limits.time_budget_ms` ran out first.
    TimeBudgetSpent,
}

/// Why the search stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// No open node can beat the plan found: it is optimal (for the graph and the budgets).
    Optimal,
    StartNotCovered,
    SearchExhausted,
    NodeBudgetSpent,
    TimeBudgetSpent,
}

/// Counters of one search.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
pub struct SearchStats {
    pub expanded: usize,
    pub generated: usize,
    /// Nodes skipped by the dominance closed set.
    pub dominated: usize,
    /// Placed primitives refused for a collision with an obstacle (tested when expanded, or
    /// when generated for nodes that reach the goal).
    pub collisions: usize,
    /// Placed primitives refused for leaving the drivable area.
    pub outside_area: usize,
    /// Nodes that could not reach the goal within `max_steps` or the goal window, or that
    /// the cost-to-go table marks as dead ends.
    pub pruned: usize,
    /// Moved polygons tested against obstacles and the drivable area (coarse and fine).
    pub polygon_tests: usize,
    /// Plans found (each better than the previous).
    pub plans_found: usize,
    pub seconds: f64,
}

/// What the search returns: the best plan found, or none, and why it stopped.
#[derive(Debug, Clone)]
pub struct SearchOutcome {
    pub steps: Option<Vec<StepPlacement>>,
    pub cost: f64,
    pub stop: StopReason,
    pub stats: SearchStats,
}

type Static = GeomWithData<Rectangle<[f64; 2]>, u32>;
type Dynamic = GeomWithData<Rectangle<[f64; 3]>, u32>;

/// Bounding-box indexes of the obstacle polygons: static ones in the plane, moving ones in
/// plane × time.
struct ObstacleIndex {
    fixed: RTree<Static>,
    moving: RTree<Dynamic>,
}

impl ObstacleIndex {
    fn new(p: &PlanProblem) -> ObstacleIndex {
        let mut fixed = Vec::new();
        let mut moving = Vec::new();
        for (i, w) in p.obstacles.iter().enumerate() {
            let (lo, hi) = bounding_box(&w.polygon.polygon);
            let t = w.polygon.t;
            if t[0] == f64::NEG_INFINITY && t[1] == f64::INFINITY {
                fixed.push(GeomWithData::new(Rectangle::from_corners(lo, hi), i as u32));
            } else {
                moving.push(GeomWithData::new(
                    Rectangle::from_corners([lo[0], lo[1], t[0]], [hi[0], hi[1], t[1]]),
                    i as u32,
                ));
            }
        }
        ObstacleIndex {
            fixed: RTree::bulk_load(fixed),
            moving: RTree::bulk_load(moving),
        }
    }

    /// Indices of the obstacle polygons whose boxes meet `poly`'s box over `t`.
    fn candidates(&self, poly: &ConvexPolygon, t: [f64; 2], out: &mut Vec<u32>) {
        out.clear();
        let (lo, hi) = bounding_box(poly);
        out.extend(
            self.fixed
                .locate_in_envelope_intersecting(AABB::from_corners(lo, hi))
                .map(|e| e.data),
        );
        out.extend(
            self.moving
                .locate_in_envelope_intersecting(AABB::from_corners(
                    [lo[0], lo[1], t[0]],
                    [hi[0], hi[1], t[1]],
                ))
                .map(|e| e.data),
        );
    }
}

/// What a polygon test still has to decide (or, as an answer, what the polygon hit).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Pending {
    obstacles: bool,
    area: bool,
}

impl Pending {
    fn any(self) -> bool {
        self.obstacles || self.area
    }
}

/// The verdict on a placed primitive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Placed {
    Free,
    Collides,
    OutsideArea,
}

struct Node {
    primitive: u32,
    parent: u32,
    depth: u32,
    start: f64,
    transform: Transform,
    /// The plane part of the transform: rotation angle and shift of occupancy polygons.
    plane: (f64, [f64; 2]),
    /// The moved final centre.
    final_center: DVector<f64>,
}

const NO_PARENT: u32 = u32::MAX;

#[derive(PartialEq)]
struct Open {
    f: f64,
    g: f64,
    node: u32,
}

impl Eq for Open {}

impl Ord for Open {
    /// The smallest `f` first (ties: the larger `g`, then the older node).
    fn cmp(&self, other: &Open) -> Ordering {
        other
            .f
            .total_cmp(&self.f)
            .then(self.g.total_cmp(&other.g))
            .then(other.node.cmp(&self.node))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Open) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The search's state over one request.
struct Search<'a> {
    lib: &'a PlanningLibrary,
    problem: &'a PlanProblem,
    index: ObstacleIndex,
    /// Goal coordinates the invariance moves (positions in `goal.states`, state index).
    moved_goal: Vec<(usize, usize)>,
    cost_to_go: std::sync::Arc<CostToGo>,
    time_keyed: bool,
    nodes: Vec<Node>,
    open: BinaryHeap<Open>,
    closed: HashMap<(u32, Vec<i64>), f64>,
    best: Option<(u32, f64)>,
    stats: SearchStats,
    scratch: Vec<u32>,
}

/// Expanded nodes between two progress reports of [`search_reporting`].
const REPORT_EVERY: usize = 512;

/// Runs the search (module docs).
pub fn search(lib: &PlanningLibrary, problem: &PlanProblem) -> Result<SearchOutcome, SetError> {
    search_reporting(lib, problem, &crate::synth::hooks::Silent)
}

/// [`search`], telling `progress` every [`REPORT_EVERY`] expansions how far it got: phase
/// `search · N expanded`, the step in milliseconds of the time budget, the cost of the best plan
/// found so far. The reports do not change the search.
pub fn search_reporting(
    lib: &PlanningLibrary,
    problem: &PlanProblem,
    progress: &dyn crate::synth::hooks::Progress,
) -> Result<SearchOutcome, SetError> {
    let clock = Instant::now();
    let inv = &lib.invariance;
    let pair: Vec<usize> = inv
        .rotation
        .as_ref()
        .map_or(Vec::new(), |r| r.position.to_vec());
    let moved_goal: Vec<(usize, usize)> = problem
        .goal
        .states
        .iter()
        .enumerate()
        .filter(|(_, k)| inv.translation.contains(k) || pair.contains(k))
        .map(|(j, &k)| (j, k))
        .collect();
    // The norm of the heuristic: the moved goal coordinates, the whole rotated pair when one
    // of it is there.
    let mut coords: Vec<usize> = moved_goal
        .iter()
        .filter(|(_, k)| !pair.contains(k))
        .map(|&(_, k)| k)
        .collect();
    if moved_goal.iter().any(|(_, k)| pair.contains(k)) {
        coords.extend(&pair);
    }
    coords.sort_unstable();
    let cost_to_go = lib.cost_to_go(&coords);
    let mut s = Search {
        lib,
        problem,
        index: ObstacleIndex::new(problem),
        moved_goal,
        cost_to_go,
        time_keyed: problem.dynamic || problem.goal.time.is_some(),
        nodes: Vec::new(),
        open: BinaryHeap::new(),
        closed: HashMap::new(),
        best: None,
        stats: SearchStats::default(),
        scratch: Vec::new(),
    };
    let stop = s.run(&clock, progress)?;
    s.stats.seconds = clock.elapsed().as_secs_f64();
    let (steps, cost) = match s.best {
        Some((k, g)) => (Some(s.chain(k)), g),
        None => (None, f64::INFINITY),
    };
    Ok(SearchOutcome {
        steps,
        cost,
        stop,
        stats: s.stats,
    })
}

impl Search<'_> {
    fn run(
        &mut self,
        clock: &Instant,
        progress: &dyn crate::synth::hooks::Progress,
    ) -> Result<StopReason, SetError> {
        let budget = std::time::Duration::from_millis(self.problem.limits.time_budget_ms);
        if self.roots()? == 0 {
            return Ok(StopReason::StartNotCovered);
        }
        while let Some(top) = self.open.pop() {
            if let Some((_, best)) = self.best
                && top.f >= best - 1e-12 * (1.0 + best.abs())
            {
                return Ok(StopReason::Optimal);
            }
            if self.stats.expanded.is_multiple_of(32) && clock.elapsed() > budget {
                return Ok(StopReason::TimeBudgetSpent);
            }
            let key = if self.problem.search.dominance {
                let key = self.key(top.node);
                if let Some(&g) = self.closed.get(&key)
                    && g <= top.g + 1e-12 * (1.0 + top.g.abs())
                {
                    self.stats.dominated += 1;
                    continue;
                }
                Some(key)
            } else {
                None
            };
            // Obstacles and the drivable area are tested when a node is expanded, not when
            // it is generated: most generated nodes are never expanded.
            if !self.free(top.node) {
                continue;
            }
            if let Some(key) = key {
                self.closed.insert(key, top.g);
            }
            self.stats.expanded += 1;
            if self.stats.expanded.is_multiple_of(REPORT_EVERY) {
                self.report(clock, progress);
            }
            if !self.expand(top.node)? {
                return Ok(StopReason::NodeBudgetSpent);
            }
        }
        Ok(if self.best.is_some() {
            StopReason::Optimal
        } else {
            StopReason::SearchExhausted
        })
    }

    fn report(&self, clock: &Instant, progress: &dyn crate::synth::hooks::Progress) {
        let budget = self.problem.limits.time_budget_ms as usize;
        let elapsed = clock.elapsed().as_millis() as usize;
        let mut r = crate::synth::hooks::ProgressReport::phase(
            &format!("search · {} expanded", self.stats.expanded),
            elapsed.min(budget),
            budget,
        );
        r.cost = self.best.map(|(_, g)| g);
        progress.report(&r);
    }

    /// Places every primitive holding the start; the number placed (collisions included).
    fn roots(&mut self) -> Result<usize, SetError> {
        let center = self.problem.start.center();
        let mut covered = 0;
        for k in 0..self.lib.primitives.len() as u32 {
            let p = self.lib.primitive(k);
            let (m, d) = self
                .lib
                .invariance
                .aligning_map(p.initial.center(), &center);
            if !start_fits(p, &self.problem.start, &m, &d)? {
                continue;
            }
            covered += 1;
            let transform = Transform::from_map(&self.lib.invariance, &d, p.mirror_of.is_some());
            if !self.add(k, NO_PARENT, 0, self.problem.start_time, transform, &m, &d)? {
                break;
            }
        }
        Ok(covered)
    }

    /// Generates the successors of a node; `false` when the node budget is spent.
    fn expand(&mut self, node: u32) -> Result<bool, SetError> {
        let (primitive, depth, end, center) = {
            let n = &self.nodes[node as usize];
            let p = self.lib.primitive(n.primitive);
            (
                n.primitive,
                n.depth,
                n.start + p.duration,
                n.final_center.clone(),
            )
        };
        if depth as usize + 1 >= self.problem.limits.max_steps {
            self.stats.pruned += 1;
            return Ok(true);
        }
        for &(q, _) in self.lib.successors(primitive) {
            let p = self.lib.primitive(q);
            let (m, d) = self
                .lib
                .invariance
                .aligning_map(p.initial.center(), &center);
            let transform = Transform::from_map(&self.lib.invariance, &d, p.mirror_of.is_some());
            if !self.add(q, node, depth + 1, end, transform, &m, &d)? {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// Checks a placed primitive and records it as a plan or an open node; `false` when the
    /// node budget is spent.
    #[allow(clippy::too_many_arguments)]
    fn add(
        &mut self,
        primitive: u32,
        parent: u32,
        depth: u32,
        start: f64,
        transform: Transform,
        m: &nalgebra::DMatrix<f64>,
        d: &DVector<f64>,
    ) -> Result<bool, SetError> {
        if self.nodes.len() >= self.problem.limits.max_nodes {
            return Ok(false);
        }
        self.stats.generated += 1;
        let p = self.lib.primitive(primitive);
        let end = start + p.duration;
        let g = end - self.problem.start_time;
        let final_center = m * p.final_set.center() + d;
        let plane = match &self.lib.vehicle {
            Some(vehicle) => transform.plane(&self.lib.invariance, vehicle, d),
            None => (0.0, [0.0, 0.0]),
        };
        let index = self.nodes.len() as u32;
        let reached = self.reaches_goal(primitive, m, d, &final_center, end)?;
        self.nodes.push(Node {
            primitive,
            parent,
            depth,
            start,
            transform,
            plane,
            final_center,
        });
        if reached {
            // Plans are rare: tested at once, so that they bound the search.
            if self.free(index) && self.best.is_none_or(|(_, b)| g < b) {
                self.best = Some((index, g));
                self.stats.plans_found += 1;
            }
            return Ok(true);
        }
        let h = self.heuristic(index, end);
        let beyond_window = self
            .problem
            .goal
            .time
            .is_some_and(|[_, t_hi]| end + h > t_hi + 1e-9 * (1.0 + t_hi.abs()));
        if h == f64::INFINITY || beyond_window {
            self.stats.pruned += 1;
            return Ok(true);
        }
        self.open.push(Open {
            f: g + h,
            g,
            node: index,
        });
        Ok(true)
    }

    /// Whether node `k`'s placed primitive is free of obstacles and inside the drivable area
    /// (counted in the stats when not).
    fn free(&mut self, k: u32) -> bool {
        match self.placed(k) {
            Placed::Free => true,
            Placed::Collides => {
                self.stats.collisions += 1;
                false
            }
            Placed::OutsideArea => {
                self.stats.outside_area += 1;
                false
            }
        }
    }

    /// The admissible heuristic of a node that is not a goal: the cost-to-go table at the
    /// distance of its final centre to the goal's box, and the wait for the goal window.
    fn heuristic(&self, k: u32, end: f64) -> f64 {
        let n = &self.nodes[k as usize];
        let hull = &self.problem.goal.hull;
        let sq: f64 = self
            .moved_goal
            .iter()
            .map(|&(j, i)| {
                let c = n.final_center[i];
                let e = (hull.lower()[j] - c).max(c - hull.upper()[j]).max(0.0);
                e * e
            })
            .sum();
        let space = match self.problem.search.heuristic {
            HeuristicKind::CostToGo => self.cost_to_go.after(n.primitive, sq.sqrt()),
            HeuristicKind::Distance if self.cost_to_go.v_max() > 0.0 => {
                sq.sqrt() / self.cost_to_go.v_max()
            }
            HeuristicKind::Distance | HeuristicKind::None => 0.0,
        };
        let wait = self
            .problem
            .goal
            .time
            .map_or(0.0, |t| (t[0] - end).max(0.0));
        space.max(wait)
    }

    fn reaches_goal(
        &self,
        primitive: u32,
        m: &nalgebra::DMatrix<f64>,
        d: &DVector<f64>,
        center: &DVector<f64>,
        end: f64,
    ) -> Result<bool, SetError> {
        let goal = &self.problem.goal;
        if let Some(t) = goal.time {
            let tol = 1e-9 * (1.0 + end.abs());
            if end < t[0] - tol || end > t[1] + tol {
                return Ok(false);
            }
        }
        let tol = 1e-9 * (1.0 + center.amax());
        for (j, &k) in goal.states.iter().enumerate() {
            if center[k] < goal.hull.lower()[j] - tol || center[k] > goal.hull.upper()[j] + tol {
                return Ok(false);
            }
        }
        let z = moved(&self.lib.primitive(primitive).final_set, m, d)?.project(&goal.states)?;
        goal.set.contains(&z)
    }

    /// Obstacles and drivable area for a placed primitive, coarse to fine: the hull of its
    /// whole occupancy, then the hulls of its groups, then the polygons of the groups whose
    /// hull was hit. Obstacles and area are tracked apart: a level that clears one leaves only
    /// the other to the finer levels. Only a polygon of the occupancy itself can refuse the
    /// primitive.
    fn placed(&mut self, k: u32) -> Placed {
        let lib = self.lib;
        let n = &self.nodes[k as usize];
        let (start, (phi, shift)) = (n.start, n.plane);
        let p = lib.primitive(n.primitive);
        let Some(hull) = &p.occupancy_hull else {
            return Placed::Free;
        };
        let (sin, cos) = phi.sin_cos();
        let rot = (cos, sin, shift);
        let mut scratch = std::mem::take(&mut self.scratch);
        let mut verdict = Placed::Free;
        let all = Pending {
            obstacles: !self.problem.obstacles.is_empty(),
            area: self.problem.search_area.is_some(),
        };
        let top = self.hit(&hull.polygon, hull.t, rot, start, all, &mut scratch);
        if top.any() {
            'groups: for (group, members) in &p.occupancy_groups {
                let pending = self.hit(&group.polygon, group.t, rot, start, top, &mut scratch);
                if !pending.any() {
                    continue;
                }
                for o in &p.occupancy[members.clone()] {
                    let hit = self.hit(&o.polygon, o.t, rot, start, pending, &mut scratch);
                    if hit.obstacles {
                        verdict = Placed::Collides;
                        break 'groups;
                    }
                    if hit.area {
                        verdict = Placed::OutsideArea;
                        break 'groups;
                    }
                }
            }
        }
        self.scratch = scratch;
        verdict
    }

    /// One polygon (in the primitive's frame and clock) moved and tested for what is
    /// `pending`: what it hits (an obstacle at an overlapping time; leaving the drivable area).
    fn hit(
        &mut self,
        local: &ConvexPolygon,
        t: [f64; 2],
        (cos, sin, shift): (f64, f64, [f64; 2]),
        start: f64,
        pending: Pending,
        scratch: &mut Vec<u32>,
    ) -> Pending {
        self.stats.polygon_tests += 1;
        let poly = local.rotated_approx(cos, sin, shift);
        let t = [t[0] + start, t[1] + start];
        let problem = self.problem;
        let obstacles = pending.obstacles && {
            self.index.candidates(&poly, t, scratch);
            scratch.iter().any(|&i| {
                let w = &problem.obstacles[i as usize].polygon;
                times_overlap(t, w.t)
                    && polygons_collide_with(&poly, &w.polygon, SEARCH_COLLISION_TOL)
            })
        };
        // After an obstacle hit the area stays pending (not tested here).
        let area = pending.area
            && (obstacles
                || problem
                    .search_area
                    .as_ref()
                    .is_some_and(|a| !a.contains(&poly)));
        Pending { obstacles, area }
    }

    /// The dominance key of a node: its primitive and the cells of its transform (and start
    /// time when time matters).
    fn key(&self, node: u32) -> (u32, Vec<i64>) {
        let n = &self.nodes[node as usize];
        let s = &self.problem.search;
        let cell = |v: f64, r: f64| (v / r).floor() as i64;
        let mut k: Vec<i64> = n
            .transform
            .translation
            .iter()
            .map(|&v| cell(v, s.position_resolution))
            .collect();
        if self.lib.invariance.rotation.is_some() {
            k.push(cell(n.transform.rotation, s.heading_resolution));
        }
        if self.time_keyed {
            k.push(cell(n.start, s.time_resolution));
        }
        (n.primitive, k)
    }

    /// The placements from the root to node `k`.
    fn chain(&self, mut k: u32) -> Vec<StepPlacement> {
        let mut out = Vec::new();
        while k != NO_PARENT {
            let n = &self.nodes[k as usize];
            out.push(StepPlacement {
                primitive: n.primitive,
                transform: n.transform.clone(),
                start_time: n.start,
            });
            k = n.parent;
        }
        out.reverse();
        out
    }
}
