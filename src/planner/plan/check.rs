//! The plan checker: proves a plan from its placements alone, separately from the search (no
//! stored edge, no search structure, no shortcut through occupancy hulls; obstacle polygons
//! are found through a bounding-box R-tree it builds itself, which yields exactly the pairs
//! whose boxes are within the collision tolerance). A plan is valid when
//! 1. every step names a primitive of the library and a transform of its invariance, and the
//!    steps follow each other in time (`start_{k+1} = start_k + T_k`);
//! 2. the start lies in the first moved initial set (a point: the exact membership LP; a set:
//!    the exact zonotope containment);
//! 3. each moved final set lies in the next moved initial set (the exact zonotope containment,
//!    tolerance `1e-9·scale` per facet as everywhere in the set library);
//! 4. every occupancy polygon of every step, moved and time-shifted, is disjoint from every
//!    obstacle polygon whose time interval overlaps it (a touch is a collision) and lies in the
//!    drivable area;
//! 5. the last moved final set, projected onto the goal coordinates, lies in the goal set, and
//!    the plan ends in the goal's time window.

use nalgebra::DVector;
use rstar::primitives::{GeomWithData, Rectangle};
use rstar::{AABB, RTree};
use serde::{Deserialize, Serialize};

use super::{PlanProblem, PlanningLibrary, StartSet, StepPlacement, moved, world_occupancy};
use crate::planner::Occupancy;
use crate::planner::area::bounding_box;
use crate::planner::obstacles::{polygons_collide, times_overlap};

/// What a rejected plan got wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DefectKind {
    Empty,
    TooManySteps,
    UnknownPrimitive,
    BadTransform,
    NotContiguous,
    StartOutside,
    NotChained,
    Collision,
    OutsideDrivableArea,
    GoalMissed,
    GoalTimeMissed,
    /// A set operation failed (numerical trouble): the plan is not proved.
    Unproved,
}

/// A rejected plan: the step (0-based) and the reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[error("step {step:?}: {kind:?}: {message}")]
pub struct PlanDefect {
    pub step: Option<usize>,
    pub kind: DefectKind,
    pub message: String,
}

/// What the checker proved.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
pub struct Verification {
    pub verified: bool,
    pub steps: usize,
    /// Final-in-next-initial containments proved.
    pub containments: usize,
    pub occupancy_polygons: usize,
    /// Polygon pairs tested by separating axes.
    pub obstacle_tests: usize,
    pub seconds: f64,
}

fn defect(step: Option<usize>, kind: DefectKind, message: impl Into<String>) -> PlanDefect {
    PlanDefect {
        step,
        kind,
        message: message.into(),
    }
}

/// Checks a plan (module docs).
pub fn check_plan(
    lib: &PlanningLibrary,
    problem: &PlanProblem,
    steps: &[StepPlacement],
) -> Result<Verification, PlanDefect> {
    check_plan_occupancy(lib, problem, steps).map(|(v, _)| v)
}

/// [`check_plan`], also returning the world occupancy of every step it proved.
pub fn check_plan_occupancy(
    lib: &PlanningLibrary,
    problem: &PlanProblem,
    steps: &[StepPlacement],
) -> Result<(Verification, Vec<Vec<Occupancy>>), PlanDefect> {
    let clock = std::time::Instant::now();
    let unproved = |k: usize| {
        move |e: crate::sets::SetError| defect(Some(k), DefectKind::Unproved, e.to_string())
    };
    if steps.is_empty() {
        return Err(defect(
            None,
            DefectKind::Empty,
            "a plan has at least one step",
        ));
    }
    if steps.len() > problem.limits.max_steps {
        return Err(defect(
            None,
            DefectKind::TooManySteps,
            format!(
                "{} steps, limits.max_steps {}",
                steps.len(),
                problem.limits.max_steps
            ),
        ));
    }
    let mut report = Verification {
        verified: false,
        steps: steps.len(),
        containments: 0,
        occupancy_polygons: 0,
        obstacle_tests: 0,
        seconds: 0.0,
    };
    let index = RTree::bulk_load(
        problem
            .obstacles
            .iter()
            .enumerate()
            .map(|(i, w)| {
                let (lo, hi) = bounding_box(&w.polygon.polygon);
                GeomWithData::new(Rectangle::from_corners(lo, hi), i)
            })
            .collect(),
    );
    let mut candidates: Vec<usize> = Vec::new();
    let mut occupancies = Vec::with_capacity(steps.len());
    let mut previous_final = None;
    let mut expected_start = problem.start_time;
    for (k, s) in steps.iter().enumerate() {
        let p = lib
            .primitives
            .get(s.primitive as usize)
            .ok_or_else(|| defect(Some(k), DefectKind::UnknownPrimitive, "no such primitive"))?;
        if s.transform.mirror != p.mirror_of.is_some() {
            return Err(defect(
                Some(k),
                DefectKind::BadTransform,
                "the transform's mirror flag does not match the primitive",
            ));
        }
        let (m, d) = s
            .transform
            .map(&lib.invariance, lib.dim)
            .map_err(|e| defect(Some(k), DefectKind::BadTransform, e))?;
        let tol = 1e-9 * (1.0 + expected_start.abs());
        if (s.start_time - expected_start).abs() > tol {
            return Err(defect(
                Some(k),
                DefectKind::NotContiguous,
                format!("starts at {}, expected {expected_start}", s.start_time),
            ));
        }
        let initial = moved(&p.initial, &m, &d).map_err(unproved(k))?;
        match previous_final.take() {
            None => {
                let inside = match &problem.start {
                    StartSet::State(x) => initial.contains_point(x),
                    StartSet::Set(z) => z.is_subset_of_zonotope_exact(&initial),
                }
                .map_err(unproved(k))?;
                if !inside {
                    return Err(defect(
                        Some(k),
                        DefectKind::StartOutside,
                        "the start does not lie in the first moved initial set",
                    ));
                }
            }
            Some(f) => {
                let inside = crate::sets::Zonotope::is_subset_of_zonotope_exact(&f, &initial)
                    .map_err(unproved(k))?;
                if !inside {
                    return Err(defect(
                        Some(k),
                        DefectKind::NotChained,
                        format!(
                            "the moved final set of step {} does not lie in this step's moved initial set",
                            k - 1
                        ),
                    ));
                }
                report.containments += 1;
            }
        }
        let world = world_occupancy(lib, p, &s.transform, &d, s.start_time);
        for o in &world {
            report.occupancy_polygons += 1;
            let (lo, hi) = bounding_box(&o.polygon);
            // Boxes apart by more than the collision tolerance cannot collide.
            let gap = 1e-9
                * (1.0
                    + lo[0]
                        .abs()
                        .max(hi[0].abs())
                        .max(lo[1].abs())
                        .max(hi[1].abs()));
            candidates.clear();
            candidates.extend(
                index
                    .locate_in_envelope_intersecting(AABB::from_corners(
                        [lo[0] - gap, lo[1] - gap],
                        [hi[0] + gap, hi[1] + gap],
                    ))
                    .map(|e| e.data),
            );
            // In the obstacles' order, so that the defect names the first one hit.
            candidates.sort_unstable();
            for &i in &candidates {
                let w = &problem.obstacles[i];
                if !times_overlap(o.t, w.polygon.t) {
                    continue;
                }
                report.obstacle_tests += 1;
                if polygons_collide(&o.polygon, &w.polygon.polygon) {
                    return Err(defect(
                        Some(k),
                        DefectKind::Collision,
                        format!(
                            "the occupancy over [{}, {}] touches obstacle {} (its polygon over [{}, {}])",
                            o.t[0], o.t[1], w.obstacle, w.polygon.t[0], w.polygon.t[1]
                        ),
                    ));
                }
            }
            if let Some(area) = &problem.area
                && !area.contains(&o.polygon)
            {
                return Err(defect(
                    Some(k),
                    DefectKind::OutsideDrivableArea,
                    format!(
                        "the occupancy over [{}, {}] leaves the drivable area",
                        o.t[0], o.t[1]
                    ),
                ));
            }
        }
        occupancies.push(world);
        previous_final = Some(moved(&p.final_set, &m, &d).map_err(unproved(k))?);
        expected_start = s.start_time + p.duration;
    }
    let last = steps.len() - 1;
    let f = previous_final.expect("at least one step");
    let goal = &problem.goal;
    if let Some(t) = goal.time {
        let tol = 1e-9 * (1.0 + expected_start.abs());
        if expected_start < t[0] - tol || expected_start > t[1] + tol {
            return Err(defect(
                Some(last),
                DefectKind::GoalTimeMissed,
                format!(
                    "the plan ends at {expected_start}, outside [{}, {}]",
                    t[0], t[1]
                ),
            ));
        }
    }
    let projected = f.project(&goal.states).map_err(unproved(last))?;
    if !goal.set.contains(&projected).map_err(unproved(last))? {
        return Err(defect(
            Some(last),
            DefectKind::GoalMissed,
            "the last moved final set does not lie in the goal set",
        ));
    }
    report.verified = true;
    report.seconds = clock.elapsed().as_secs_f64();
    Ok((report, occupancies))
}

/// The end state's centre of a plan (for tests and reports).
pub fn final_center(lib: &PlanningLibrary, steps: &[StepPlacement]) -> Option<DVector<f64>> {
    let s = steps.last()?;
    let p = lib.primitives.get(s.primitive as usize)?;
    let (m, d) = s.transform.map(&lib.invariance, lib.dim).ok()?;
    Some(m * p.final_set.center() + d)
}
