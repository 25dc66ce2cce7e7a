//! A request checked against a library: the start and goal sets, the obstacles in the world
//! frame, and the transforms that place a primitive.

use super::*;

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

pub(super) fn err(field: impl Into<String>, message: impl Into<String>) -> InputError {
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
                crate::planner::area::AREA_TOL / 2.0,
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
