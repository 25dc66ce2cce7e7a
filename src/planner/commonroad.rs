//! CommonRoad scenarios (XML format 2020a) as planning requests (api/planner.md,
//! "CommonRoad scenarios"): lanelets become drivable-area polygons, static and dynamic
//! obstacles become [`Obstacle`]s, a planning problem gives the start state and the goal.
//!
//! Read: `lanelet` (`leftBound`, `rightBound` point lists), `staticObstacle` and
//! `dynamicObstacle` (`shape` of `rectangle`, `circle`, `polygon` — several shapes in one
//! `shape` are several obstacles; `initialState`; `trajectory` of `state`s), `planningProblem`
//! (`initialState`; the first `goalState`: the first shape of its `position`, `orientation`,
//! `velocity`, `time`). Times are time steps, multiplied by `timeStepSize`. Everything else
//! (traffic signs, intersections, tags, set-based predictions) is ignored. A malformed file
//! gets an error naming the element and its line.
//!
//! Soundness of the conversion: obstacle shapes are moved to their poses by a map that
//! contains the exact image ([`ConvexPolygon::moved`]); a goal shape is replaced by a polygon
//! inside it (a rectangle and a circle pulled in by `1e-9·(1 + |centre| + extent)`, far above
//! the rounding of their vertices; a circle by the inscribed 32-gon) — a smaller goal is never
//! unsound; a lanelet is split into
//! the quadrilaterals between consecutive bound points (triangles where a quadrilateral is not
//! convex), whose union is the lanelet.

use roxmltree::{Document, Node};

use super::obstacles::{Obstacle, Shape, TimedPose};
use super::plan::{Goal, Limits, PlanRequest, SearchSettings, Start};
use super::polygon::{ConvexPolygon, PolygonError};
use crate::sets::{HPolytope, Set};

/// Largest scenario text.
pub const MAX_SCENARIO_BYTES: usize = 64 << 20;
/// Most obstacles (static and dynamic) of one scenario.
pub const MAX_SCENARIO_OBSTACLES: usize = 10_000;
/// Most trajectory states of one obstacle, and most points of one lanelet bound.
pub const MAX_SCENARIO_STATES: usize = 100_000;

/// A malformed scenario: the element, its line (1-based; 0 for the document as a whole) and
/// the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: <{element}>: {message}")]
pub struct ScenarioError {
    pub element: String,
    pub line: u32,
    pub message: String,
}

/// A lanelet's bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct Lanelet {
    pub id: String,
    pub left: Vec<[f64; 2]>,
    pub right: Vec<[f64; 2]>,
}

/// The state of a planning problem's start.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioState {
    pub position: [f64; 2],
    pub orientation: f64,
    pub velocity: f64,
    pub time: f64,
}

/// A goal state: each member optional; intervals closed.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioGoal {
    pub position: Option<Shape>,
    pub orientation: Option<[f64; 2]>,
    pub velocity: Option<[f64; 2]>,
    pub time: Option<[f64; 2]>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PlanningProblem {
    pub id: String,
    pub initial: ScenarioState,
    pub goal: ScenarioGoal,
}

/// An obstacle of the scenario with its id and CommonRoad type.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioObstacle {
    pub id: String,
    pub kind: String,
    pub obstacle: Obstacle,
}

/// What a scenario holds for planning.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub benchmark_id: String,
    pub time_step: f64,
    pub lanelets: Vec<Lanelet>,
    pub obstacles: Vec<ScenarioObstacle>,
    pub problems: Vec<PlanningProblem>,
}

struct Reader<'a, 'i> {
    doc: &'a Document<'i>,
}

impl<'a, 'i> Reader<'a, 'i> {
    fn error(&self, node: Node, message: impl Into<String>) -> ScenarioError {
        ScenarioError {
            element: node.tag_name().name().to_string(),
            line: self.doc.text_pos_at(node.range().start).row,
            message: message.into(),
        }
    }

    fn child<'n>(&self, node: Node<'n, 'i>, name: &str) -> Result<Node<'n, 'i>, ScenarioError> {
        node.children()
            .find(|c| c.has_tag_name(name))
            .ok_or_else(|| self.error(node, format!("needs a <{name}> element")))
    }

    fn number(&self, node: Node) -> Result<f64, ScenarioError> {
        let text = node.text().unwrap_or("").trim();
        text.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| self.error(node, format!("`{text}` is not a finite number")))
    }

    fn number_of(&self, node: Node, name: &str) -> Result<f64, ScenarioError> {
        self.number(self.child(node, name)?)
    }

    /// `<exact>` or `<intervalStart>`/`<intervalEnd>` of an element.
    fn interval(&self, node: Node) -> Result<[f64; 2], ScenarioError> {
        if let Some(e) = node.children().find(|c| c.has_tag_name("exact")) {
            let v = self.number(e)?;
            return Ok([v, v]);
        }
        let a = self.number_of(node, "intervalStart")?;
        let b = self.number_of(node, "intervalEnd")?;
        if a > b {
            return Err(self.error(node, format!("intervalStart {a} > intervalEnd {b}")));
        }
        Ok([a, b])
    }

    fn exact(&self, node: Node, name: &str) -> Result<f64, ScenarioError> {
        let e = self.child(node, name)?;
        let [a, b] = self.interval(e)?;
        if a != b {
            return Err(self.error(e, "an exact value is needed here"));
        }
        Ok(a)
    }

    fn point(&self, node: Node) -> Result<[f64; 2], ScenarioError> {
        Ok([self.number_of(node, "x")?, self.number_of(node, "y")?])
    }

    fn points(&self, node: Node) -> Result<Vec<[f64; 2]>, ScenarioError> {
        let pts: Vec<Node> = node
            .children()
            .filter(|c| c.has_tag_name("point"))
            .collect();
        if pts.len() > MAX_SCENARIO_STATES {
            return Err(self.error(node, format!("more than {MAX_SCENARIO_STATES} points")));
        }
        pts.into_iter().map(|p| self.point(p)).collect()
    }

    /// The shapes of a `<shape>` (or goal `<position>`) element.
    fn shapes(&self, node: Node) -> Result<Vec<Shape>, ScenarioError> {
        let mut out = Vec::new();
        for c in node.children().filter(Node::is_element) {
            let shape = match c.tag_name().name() {
                "rectangle" => Shape::Rectangle {
                    length: self.number_of(c, "length")?,
                    width: self.number_of(c, "width")?,
                    center: match c.children().find(|n| n.has_tag_name("center")) {
                        Some(p) => self.point(p)?,
                        None => [0.0, 0.0],
                    },
                    orientation: match c.children().find(|n| n.has_tag_name("orientation")) {
                        Some(o) => self.number(o)?,
                        None => 0.0,
                    },
                },
                "circle" => Shape::Circle {
                    radius: self.number_of(c, "radius")?,
                    center: match c.children().find(|n| n.has_tag_name("center")) {
                        Some(p) => self.point(p)?,
                        None => [0.0, 0.0],
                    },
                },
                "polygon" => {
                    // CommonRoad closes the ring: the last point repeats the first.
                    let mut vertices = self.points(c)?;
                    if vertices.len() > 1 && vertices.first() == vertices.last() {
                        vertices.pop();
                    }
                    Shape::Polygon { vertices }
                }
                "lanelet" => {
                    return Err(self.error(
                        c,
                        "goal positions given by lanelets are not supported; give a shape",
                    ));
                }
                other => {
                    return Err(self.error(
                        c,
                        format!("unknown shape `{other}` (rectangle, circle or polygon)"),
                    ));
                }
            };
            // Validated here so the error names the element.
            shape
                .enclosing_polygon()
                .map_err(|e| self.error(c, e.to_string()))?;
            out.push(shape);
        }
        if out.is_empty() {
            return Err(self.error(node, "needs a rectangle, circle or polygon"));
        }
        Ok(out)
    }

    /// `(time, position, orientation)` of a state element.
    fn pose(&self, node: Node, dt: f64) -> Result<TimedPose, ScenarioError> {
        let position = self.child(node, "position")?;
        let point = self.child(position, "point")?;
        Ok(TimedPose {
            time: self.exact(node, "time")? * dt,
            position: self.point(point)?,
            orientation: self.exact(node, "orientation")?,
        })
    }
}

/// Reads a scenario (module docs).
pub fn read_scenario(xml: &str) -> Result<Scenario, ScenarioError> {
    let whole = |message: String| ScenarioError {
        element: "commonRoad".into(),
        line: 0,
        message,
    };
    if xml.len() > MAX_SCENARIO_BYTES {
        return Err(whole(format!(
            "the scenario has more than {MAX_SCENARIO_BYTES} bytes"
        )));
    }
    let doc = Document::parse(xml).map_err(|e| ScenarioError {
        element: "commonRoad".into(),
        line: e.pos().row,
        message: format!("not well-formed XML: {e}"),
    })?;
    let r = Reader { doc: &doc };
    let root = doc.root_element();
    if !root.has_tag_name("commonRoad") {
        return Err(r.error(root, "the root element must be <commonRoad>"));
    }
    if let Some(v) = root.attribute("commonRoadVersion")
        && v != "2020a"
    {
        return Err(r.error(
            root,
            format!("commonRoadVersion `{v}`: the reader reads 2020a"),
        ));
    }
    let dt: f64 = root
        .attribute("timeStepSize")
        .and_then(|t| t.parse().ok())
        .filter(|t: &f64| t.is_finite() && *t > 0.0)
        .ok_or_else(|| r.error(root, "needs a positive timeStepSize attribute"))?;
    let mut scenario = Scenario {
        benchmark_id: root.attribute("benchmarkID").unwrap_or("").to_string(),
        time_step: dt,
        lanelets: Vec::new(),
        obstacles: Vec::new(),
        problems: Vec::new(),
    };
    let id_of = |n: Node| -> Result<String, ScenarioError> {
        n.attribute("id")
            .map(str::to_string)
            .ok_or_else(|| r.error(n, "needs an id attribute"))
    };
    for n in root.children().filter(Node::is_element) {
        match n.tag_name().name() {
            "lanelet" => {
                let left = r.points(r.child(n, "leftBound")?)?;
                let right = r.points(r.child(n, "rightBound")?)?;
                if left.len() < 2 || left.len() != right.len() {
                    return Err(
                        r.error(n, "its bounds need the same number (at least 2) of points")
                    );
                }
                scenario.lanelets.push(Lanelet {
                    id: id_of(n)?,
                    left,
                    right,
                });
            }
            kind @ ("staticObstacle" | "dynamicObstacle") => {
                let id = id_of(n)?;
                let type_name = r
                    .child(n, "type")
                    .map(|t| t.text().unwrap_or("").trim().to_string())?;
                let shapes = r.shapes(r.child(n, "shape")?)?;
                let initial = r.pose(r.child(n, "initialState")?, dt)?;
                let mut poses = vec![initial];
                if kind == "dynamicObstacle" {
                    if let Some(t) = n.children().find(|c| c.has_tag_name("trajectory")) {
                        let states: Vec<Node> =
                            t.children().filter(|c| c.has_tag_name("state")).collect();
                        if states.len() > MAX_SCENARIO_STATES {
                            return Err(
                                r.error(t, format!("more than {MAX_SCENARIO_STATES} states"))
                            );
                        }
                        for s in states {
                            let p = r.pose(s, dt)?;
                            if p.time <= poses.last().map_or(f64::NEG_INFINITY, |q| q.time) {
                                return Err(r.error(s, "time steps must increase"));
                            }
                            poses.push(p);
                        }
                    } else if n.children().any(|c| c.has_tag_name("occupancySet")) {
                        return Err(
                            r.error(n, "set-based predictions (occupancySet) are not supported")
                        );
                    }
                }
                for shape in shapes {
                    if scenario.obstacles.len() >= MAX_SCENARIO_OBSTACLES {
                        return Err(
                            r.error(n, format!("more than {MAX_SCENARIO_OBSTACLES} obstacles"))
                        );
                    }
                    let obstacle = if kind == "staticObstacle" {
                        let local = shape
                            .enclosing_polygon()
                            .map_err(|e| r.error(n, e.to_string()))?;
                        let p = initial;
                        Obstacle::Static {
                            shape: Shape::Polygon {
                                vertices: local
                                    .moved(p.orientation, p.position, [false, false])
                                    .vertices()
                                    .to_vec(),
                            },
                        }
                    } else {
                        Obstacle::Trajectory {
                            shape,
                            trajectory: poses.clone(),
                        }
                    };
                    scenario.obstacles.push(ScenarioObstacle {
                        id: id.clone(),
                        kind: type_name.clone(),
                        obstacle,
                    });
                }
            }
            "planningProblem" => {
                let id = id_of(n)?;
                let init = r.child(n, "initialState")?;
                let position = r.child(r.child(init, "position")?, "point")?;
                let initial = ScenarioState {
                    position: r.point(position)?,
                    orientation: r.exact(init, "orientation")?,
                    velocity: r.exact(init, "velocity")?,
                    time: r.exact(init, "time")? * dt,
                };
                let g = r.child(n, "goalState")?;
                let interval_of = |name: &str| -> Result<Option<[f64; 2]>, ScenarioError> {
                    g.children()
                        .find(|c| c.has_tag_name(name))
                        .map(|c| r.interval(c))
                        .transpose()
                };
                let goal = ScenarioGoal {
                    position: match g.children().find(|c| c.has_tag_name("position")) {
                        Some(p) => r.shapes(p)?.into_iter().next(),
                        None => None,
                    },
                    orientation: interval_of("orientation")?,
                    velocity: interval_of("velocity")?,
                    time: interval_of("time")?.map(|t| [t[0] * dt, t[1] * dt]),
                };
                scenario
                    .problems
                    .push(PlanningProblem { id, initial, goal });
            }
            _ => {}
        }
    }
    Ok(scenario)
}

/// The drivable area of the lanelets: the quadrilaterals between consecutive bound points
/// (triangles where one is not convex; flat pieces dropped).
pub fn lanelet_polygons(lanelets: &[Lanelet]) -> Vec<ConvexPolygon> {
    let mut out = Vec::new();
    for l in lanelets {
        for i in 0..l.left.len() - 1 {
            let (a, b, c, d) = (l.right[i], l.right[i + 1], l.left[i + 1], l.left[i]);
            match ConvexPolygon::from_vertices(vec![a, b, c, d]) {
                Ok(p) => out.push(p),
                Err(_) => {
                    for t in [vec![a, b, c], vec![a, c, d]] {
                        if let Ok(p) = ConvexPolygon::from_vertices(t) {
                            out.push(p);
                        }
                    }
                }
            }
        }
    }
    out
}

/// Which states of the library's system the scenario's start and goal quantities are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateMap {
    pub position: [usize; 2],
    pub orientation: Option<usize>,
    pub velocity: Option<usize>,
}

/// Half-planes `(a, b)`, `a·p ≤ b`, of a convex polygon (counter-clockwise).
fn half_planes(p: &ConvexPolygon) -> Vec<([f64; 2], f64)> {
    let v = p.vertices();
    (0..v.len())
        .map(|i| {
            let (a, b) = (v[i], v[(i + 1) % v.len()]);
            let n = [b[1] - a[1], a[0] - b[0]];
            (n, n[0] * a[0] + n[1] * a[1])
        })
        .collect()
}

/// Why a goal shape gives no polygon to plan into.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GoalError {
    /// The circle or rectangle is no larger than the inset.
    #[error("the goal {0} is too small")]
    TooSmall(&'static str),
    /// The vertices do not form a convex polygon.
    #[error("{0}")]
    Polygon(#[from] PolygonError),
}

/// A convex polygon inside a goal shape: polygons as given, rectangles by their corners and circles by an
/// inscribed 32-gon, both pulled in by `1e-9·(1 + |centre| + extent)` (module docs).
fn goal_polygon(shape: &Shape) -> Result<ConvexPolygon, GoalError> {
    // Inside the shape: pulled in by far more than the rounding of the vertices (a few ulps
    // of the centre and the extent), so a plan ending in the polygon ends in the shape.
    let inset = |center: &[f64; 2], extent: f64| {
        1e-9 * (1.0 + center[0].abs().max(center[1].abs()) + extent)
    };
    match shape {
        Shape::Circle { center, radius } => {
            // The inscribed 32-gon of the pulled-in circle.
            let r = radius - inset(center, *radius);
            if r <= 0.0 {
                return Err(GoalError::TooSmall("circle"));
            }
            let pts: Vec<[f64; 2]> = (0..32)
                .map(|k| {
                    let a = 2.0 * std::f64::consts::PI * k as f64 / 32.0;
                    [center[0] + r * a.cos(), center[1] + r * a.sin()]
                })
                .collect();
            Ok(ConvexPolygon::from_vertices(pts)?)
        }
        Shape::Rectangle {
            length,
            width,
            center,
            orientation,
        } => {
            let e = inset(center, length.max(*width));
            let (hl, hw) = (length / 2.0 - e, width / 2.0 - e);
            if hl <= 0.0 || hw <= 0.0 {
                return Err(GoalError::TooSmall("rectangle"));
            }
            let (s, c) = orientation.sin_cos();
            let pts: Vec<[f64; 2]> = [[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]]
                .iter()
                .map(|p| {
                    [
                        center[0] + c * p[0] - s * p[1],
                        center[1] + s * p[0] + c * p[1],
                    ]
                })
                .collect();
            Ok(ConvexPolygon::from_vertices(pts)?)
        }
        Shape::Polygon { vertices } => Ok(ConvexPolygon::from_vertices(vertices.clone())?),
    }
}

/// The planning request of a scenario's planning problem (`problem`: its id, or the first).
pub fn scenario_request(
    s: &Scenario,
    problem: Option<&str>,
    states: StateMap,
    n: usize,
    limits: Limits,
    search: SearchSettings,
) -> Result<PlanRequest, crate::input::InputError> {
    use crate::input::InputError;
    let p = match problem {
        Some(id) => s.problems.iter().find(|p| p.id == id).ok_or_else(|| {
            InputError::new(
                "scenario.planning_problem",
                format!("no planning problem {id}"),
            )
        })?,
        None => s.problems.first().ok_or_else(|| {
            InputError::new("scenario.xml", "the scenario has no planning problem")
        })?,
    };
    let mut mapped = vec![None; n];
    let mut put = |k: usize, v: f64, what: &str| -> Result<(), InputError> {
        if k >= n {
            return Err(InputError::new(
                "scenario.states",
                format!("{what}: state {k} does not exist (the system has {n} states)"),
            ));
        }
        mapped[k] = Some(v);
        Ok(())
    };
    put(states.position[0], p.initial.position[0], "x")?;
    put(states.position[1], p.initial.position[1], "y")?;
    if let Some(k) = states.orientation {
        put(k, p.initial.orientation, "orientation")?;
    }
    if let Some(k) = states.velocity {
        put(k, p.initial.velocity, "velocity")?;
    }
    let start: Vec<f64> = mapped
        .iter()
        .enumerate()
        .map(|(k, v)| {
            v.ok_or_else(|| {
                InputError::new(
                    "scenario.states",
                    format!(
                        "state {k} is not given by the scenario (map velocity and orientation)"
                    ),
                )
            })
        })
        .collect::<Result<_, _>>()?;
    // The goal: position polygon × orientation × velocity intervals, as one polytope.
    let g = &p.goal;
    let mut goal_states = Vec::new();
    let mut rows: Vec<(Vec<f64>, f64)> = Vec::new();
    if let Some(shape) = &g.position {
        let poly =
            goal_polygon(shape).map_err(|e| InputError::new("scenario.xml", e.to_string()))?;
        goal_states.extend(states.position);
        for (a, b) in half_planes(&poly) {
            rows.push((vec![a[0], a[1]], b));
        }
    }
    for (k, iv) in [
        (states.orientation, g.orientation),
        (states.velocity, g.velocity),
    ] {
        if let (Some(k), Some([lo, hi])) = (k, iv) {
            let j = goal_states.len();
            goal_states.push(k);
            for row in &mut rows {
                row.0.push(0.0);
            }
            let mut up = vec![0.0; j + 1];
            up[j] = 1.0;
            let mut down = vec![0.0; j + 1];
            down[j] = -1.0;
            rows.push((up, hi));
            rows.push((down, -lo));
        }
    }
    if goal_states.is_empty() {
        return Err(InputError::new(
            "scenario.xml",
            "the goal state has no position, orientation or velocity the library can reach",
        ));
    }
    let m = goal_states.len();
    for row in &mut rows {
        row.0.resize(m, 0.0);
    }
    let a: Vec<f64> = rows.iter().flat_map(|r| r.0.clone()).collect();
    let b: Vec<f64> = rows.iter().map(|r| r.1).collect();
    let goal_set = HPolytope::from_rows(rows.len(), m, &a, &b)
        .map_err(|e| InputError::new("scenario.xml", format!("goal: {e}")))?;
    let drivable_area = lanelet_polygons(&s.lanelets)
        .into_iter()
        .map(|q| Shape::Polygon {
            vertices: q.vertices().to_vec(),
        })
        .collect();
    Ok(PlanRequest {
        library: None,
        start: Start::State(start),
        start_time: p.initial.time,
        goal: Goal {
            states: goal_states,
            set: Set::HPolytope(goal_set),
            time: g.time,
        },
        obstacles: s.obstacles.iter().map(|o| o.obstacle.clone()).collect(),
        drivable_area,
        limits,
        search,
    })
}

/// Where the scenario comes from in a planning request, and how its quantities map to states.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSource {
    /// The scenario file's text (CommonRoad XML 2020a).
    pub xml: String,
    /// The planning problem's id (default: the first).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planning_problem: Option<String>,
    /// The state that is the velocity (needed when the system has a velocity state).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_state: Option<usize>,
    /// The state that is the orientation (default: the library vehicle's heading).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation_state: Option<usize>,
}

/// A planning request given by a scenario (api/planner.md).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioPlanRequest {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub library: Option<String>,
    pub scenario: ScenarioSource,
    #[serde(default)]
    pub limits: Limits,
    #[serde(default)]
    pub search: SearchSettings,
}

/// The planning request of a scenario request over a library: the scenario read, the start
/// and goal mapped onto the library's states (position and heading from its vehicle).
pub fn request_from_scenario(
    req: &ScenarioPlanRequest,
    lib: &super::plan::PlanningLibrary,
) -> Result<PlanRequest, crate::input::InputError> {
    use crate::input::InputError;
    let scenario = read_scenario(&req.scenario.xml)
        .map_err(|e| InputError::new("scenario.xml", e.to_string()))?;
    let vehicle = lib.vehicle.as_ref().ok_or_else(|| {
        InputError::new(
            "scenario",
            "the library declares no vehicle: its position states are unknown",
        )
    })?;
    let states = StateMap {
        position: vehicle.position,
        orientation: req.scenario.orientation_state.or(vehicle.heading),
        velocity: req.scenario.velocity_state,
    };
    let mut out = scenario_request(
        &scenario,
        req.scenario.planning_problem.as_deref(),
        states,
        lib.dim,
        req.limits,
        req.search,
    )?;
    out.library = req.library.clone();
    Ok(out)
}
