//! The CommonRoad reader against scenarios written by the `commonroad-io` package
//! (`examples/automaton/scenarios/make_scenarios.py`): the expected lanelets, obstacles and
//! planning problems, the conversion to a planning request, the take-over planned from its
//! scenario, and malformed files with the element and line named.

use reachsynth::planner::ConvexPolygon;
use reachsynth::planner::commonroad::{
    MAX_SCENARIO_OBSTACLES, ScenarioPlanRequest, ScenarioSource, StateMap, lanelet_polygons,
    read_scenario, request_from_scenario, scenario_request,
};
use reachsynth::planner::library::{build_library, check_library};
use reachsynth::planner::obstacles::{Obstacle, Shape};
use reachsynth::planner::plan::{Limits, PlanStatus, PlanningLibrary, SearchSettings, solve};
use reachsynth::sets::Set;

const SHAPES: &str = include_str!("../../examples/automaton/scenarios/shapes.xml");
const TAKEOVER: &str = include_str!("../../examples/automaton/scenarios/takeover.xml");

fn polygon_of(o: &Obstacle) -> ConvexPolygon {
    match o {
        Obstacle::Static {
            shape: Shape::Polygon { vertices },
        } => ConvexPolygon::from_vertices(vertices.clone()).unwrap(),
        other => panic!("not a static polygon: {other:?}"),
    }
}

#[test]
fn the_shapes_scenario_reads_into_the_expected_obstacles() {
    let s = read_scenario(SHAPES).unwrap();
    assert_eq!(s.time_step, 0.1);
    assert_eq!(s.benchmark_id, "ZAM_Shapes-2");
    assert_eq!(s.lanelets.len(), 1);
    assert_eq!(
        s.lanelets[0].left,
        vec![[0.0, 2.0], [50.0, 2.0], [100.0, 2.0]]
    );
    assert_eq!(
        s.lanelets[0].right,
        vec![[0.0, -2.0], [50.0, -2.0], [100.0, -2.0]]
    );
    let ids: Vec<(&str, &str)> = s
        .obstacles
        .iter()
        .map(|o| (o.id.as_str(), o.kind.as_str()))
        .collect();
    assert_eq!(
        ids,
        [
            ("201", "parkedVehicle"),
            ("202", "constructionZone"),
            ("203", "roadBoundary"),
            ("204", "car")
        ]
    );
    // 201: a 4 × 2 rectangle at (20, 1) turned by 0.5 rad: its corners inside, tightly.
    let p = polygon_of(&s.obstacles[0].obstacle);
    let (sn, cs) = 0.5f64.sin_cos();
    for [a, b] in [[2.0, 1.0], [-2.0, 1.0], [-2.0, -1.0], [2.0, -1.0]] {
        let q = [20.0 + cs * a - sn * b, 1.0 + sn * a + cs * b];
        assert!(p.contains(q, 0.0), "{q:?}");
        assert!(
            p.vertices()
                .iter()
                .any(|v| (v[0] - q[0]).hypot(v[1] - q[1]) < 1e-9)
        );
    }
    assert!(!p.contains([20.0 + 2.01 * cs, 1.0 + 2.01 * sn], 0.0));
    // 202: a circle of radius 1.5 at (40, −1), enclosed by a polygon.
    let p = polygon_of(&s.obstacles[1].obstacle);
    for k in 0..100 {
        let a = k as f64 * 0.0628;
        assert!(p.contains([40.0 + 1.5 * a.cos(), -1.0 + 1.5 * a.sin()], 0.0));
    }
    assert!(!p.contains([41.6, -1.0], 0.0));
    // 203: the triangle (0, 0), (2, 0), (1, 1.5) placed at (60, 0.5).
    let p = polygon_of(&s.obstacles[2].obstacle);
    for q in [[60.0, 0.5], [62.0, 0.5], [61.0, 2.0]] {
        assert!(p.contains(q, 1e-9), "{q:?}");
    }
    assert!(!p.contains([61.0, 2.01], 0.0) && !p.contains([59.99, 0.5], 0.0));
    assert_eq!(p.vertices().len(), 3);
    // 204: the initial state and ten trajectory states, times in seconds.
    let Obstacle::Trajectory { shape, trajectory } = &s.obstacles[3].obstacle else {
        panic!("not a trajectory")
    };
    assert_eq!(
        shape,
        &Shape::Rectangle {
            length: 4.5,
            width: 1.8,
            center: [0.0, 0.0],
            orientation: 0.0
        }
    );
    assert_eq!(trajectory.len(), 11);
    for (k, p) in trajectory.iter().enumerate() {
        assert!((p.time - 0.1 * k as f64).abs() < 1e-12);
        assert!((p.position[0] - (10.0 + k as f64)).abs() < 1e-9);
        assert!((p.position[1] - 0.1 * k as f64).abs() < 1e-9);
        assert!((p.orientation - 0.05 * k as f64).abs() < 1e-9);
    }
    // The planning problem.
    assert_eq!(s.problems.len(), 1);
    let pp = &s.problems[0];
    assert_eq!(pp.id, "2000");
    assert_eq!(pp.initial.position, [0.0, 0.0]);
    assert_eq!((pp.initial.velocity, pp.initial.orientation), (10.0, 0.0));
    assert_eq!(pp.goal.velocity, Some([5.0, 15.0]));
    let t = pp.goal.time.unwrap();
    assert!((t[0] - 1.0).abs() < 1e-12 && (t[1] - 8.0).abs() < 1e-12);
    assert_eq!(
        pp.goal.position,
        Some(Shape::Rectangle {
            length: 10.0,
            width: 4.0,
            center: [90.0, 0.0],
            orientation: 0.3
        })
    );

    // As a request over a 4-state car (v, ψ, x, y): the goal polytope over (x, y, ψ?, v).
    let map = StateMap {
        position: [2, 3],
        orientation: Some(1),
        velocity: Some(0),
    };
    let req = scenario_request(
        &s,
        None,
        map,
        4,
        Limits::default(),
        SearchSettings::default(),
    )
    .unwrap();
    assert_eq!(
        req.start,
        reachsynth::planner::plan::Start::State(vec![10.0, 0.0, 0.0, 0.0])
    );
    assert_eq!(req.goal.states, vec![2, 3, 0]);
    let Set::HPolytope(h) = &req.goal.set else {
        panic!()
    };
    let inside = |p: [f64; 3]| {
        (0..h.num_constraints())
            .all(|i| (0..3).map(|j| h.a()[(i, j)] * p[j]).sum::<f64>() <= h.b()[i] + 1e-12)
    };
    assert!(inside([90.0, 0.0, 10.0]));
    assert!(inside([90.0 + 4.9 * 0.3f64.cos(), 4.9 * 0.3f64.sin(), 5.0]));
    assert!(!inside([90.0, 0.0, 15.5]));
    assert!(!inside([96.0, 0.0, 10.0]));
    assert_eq!(req.obstacles.len(), 4);
    assert_eq!(req.drivable_area.len(), 2);
    // Without a velocity state the start is incomplete.
    let e = scenario_request(
        &s,
        None,
        StateMap {
            velocity: None,
            ..map
        },
        4,
        Limits::default(),
        SearchSettings::default(),
    )
    .unwrap_err();
    assert_eq!(e.field, "scenario.states");
    let e = scenario_request(
        &s,
        Some("7"),
        map,
        4,
        Limits::default(),
        SearchSettings::default(),
    )
    .unwrap_err();
    assert_eq!(e.field, "scenario.planning_problem");
}

#[test]
fn lanelets_become_a_union_that_holds_a_lane_change() {
    let s = read_scenario(TAKEOVER).unwrap();
    assert_eq!(s.lanelets.len(), 2);
    let polys = lanelet_polygons(&s.lanelets);
    assert_eq!(polys.len(), 8);
    let area = reachsynth::planner::area::DrivableArea::new(&polys);
    let straddle =
        ConvexPolygon::from_vertices(vec![[10.0, -1.0], [30.0, -1.0], [30.0, 4.0], [10.0, 4.0]])
            .unwrap();
    assert!(area.contains(&straddle));
    let off =
        ConvexPolygon::from_vertices(vec![[10.0, 4.0], [30.0, 4.0], [30.0, 5.3], [10.0, 5.3]])
            .unwrap();
    assert!(!area.contains(&off));
    let Obstacle::Trajectory { trajectory, .. } = &s.obstacles[0].obstacle else {
        panic!()
    };
    assert_eq!(trajectory.len(), 201);
    assert!((trajectory[200].time - 20.0).abs() < 1e-9);
    assert!((trajectory[200].position[0] - 190.0).abs() < 1e-9);
}

#[test]
fn the_takeover_scenario_is_planned() {
    let spec: serde_json::Value = serde_json::from_str(include_str!(
        "../../examples/automaton/takeover_library.json"
    ))
    .unwrap();
    let doc = build_library(&check_library(spec).unwrap(), 2, &|_, _| {}).unwrap();
    let lib = PlanningLibrary::from_document(&doc).unwrap();
    let req = ScenarioPlanRequest {
        library: None,
        scenario: ScenarioSource {
            xml: TAKEOVER.to_string(),
            planning_problem: None,
            velocity_state: Some(0),
            orientation_state: None,
        },
        limits: Limits::default(),
        search: SearchSettings::default(),
    };
    let plan_req = request_from_scenario(&req, &lib).unwrap();
    let answer = solve(&lib, &plan_req).unwrap();
    assert_eq!(answer.status, PlanStatus::Found);
    assert!(answer.verification.unwrap().verified);
    assert!(
        answer.steps.iter().any(|s| s.transform.mirror),
        "a left lane change"
    );
}

fn error_of(xml: &str) -> (String, u32, String) {
    let e = read_scenario(xml).unwrap_err();
    (e.element, e.line, e.message)
}

#[test]
fn malformed_scenarios_name_the_element_and_line() {
    // Not XML: the parser's position.
    let (el, line, msg) =
        error_of("<commonRoad timeStepSize=\"0.1\">\n<lanelet id=\"1\">\n</commonRoad>");
    assert_eq!((el.as_str(), line), ("commonRoad", 3), "{msg}");
    assert!(msg.contains("not well-formed"));
    // An unknown shape.
    let bad = SHAPES
        .replacen("<circle>", "<ellipse>", 1)
        .replacen("</circle>", "</ellipse>", 1);
    let (el, line, msg) = error_of(&bad);
    assert_eq!(el, "ellipse");
    let expected = bad[..bad.find("<ellipse>").unwrap()].lines().count() as u32;
    assert_eq!(line, expected);
    assert!(msg.contains("unknown shape"), "{msg}");
    // A number that is not one.
    let bad = SHAPES.replacen("<length>4.0</length>", "<length>four</length>", 1);
    let (el, _, msg) = error_of(&bad);
    assert_eq!(el, "length");
    assert!(msg.contains("`four`"), "{msg}");
    // A negative size.
    let bad = SHAPES.replacen("<radius>1.5</radius>", "<radius>-1.5</radius>", 1);
    let (el, _, msg) = error_of(&bad);
    assert_eq!(el, "circle", "{msg}");
    // A missing element.
    let bad = SHAPES
        .replacen("<rightBound>", "<rightBoundary>", 1)
        .replacen("</rightBound>", "</rightBoundary>", 1);
    let (el, _, msg) = error_of(&bad);
    assert_eq!(el, "lanelet");
    assert!(msg.contains("<rightBound>"), "{msg}");
    // Version and time step.
    let bad = SHAPES.replacen(
        "commonRoadVersion=\"2020a\"",
        "commonRoadVersion=\"2018b\"",
        1,
    );
    assert!(error_of(&bad).2.contains("2018b"));
    let bad = SHAPES.replacen("timeStepSize=\"0.1\"", "timeStepSize=\"0\"", 1);
    assert!(error_of(&bad).2.contains("timeStepSize"));
    // Times that go backwards.
    let bad = TAKEOVER.replacen("<exact>2</exact>", "<exact>1</exact>", 1);
    assert!(error_of(&bad).2.contains("increase"));
}

#[test]
fn a_hundred_thousand_obstacles_are_refused_by_a_bound() {
    let one = r#"<staticObstacle id="ID"><type>unknown</type><shape><circle><radius>0.5</radius></circle></shape><initialState><position><point><x>1</x><y>2</y></point></position><orientation><exact>0</exact></orientation><time><exact>0</exact></time></initialState></staticObstacle>"#;
    let mut xml = String::from(r#"<commonRoad timeStepSize="0.1" commonRoadVersion="2020a">"#);
    for k in 0..100_000 {
        xml.push('\n');
        xml.push_str(&one.replace("ID", &k.to_string()));
    }
    xml.push_str("\n</commonRoad>");
    let e = read_scenario(&xml).unwrap_err();
    assert_eq!(e.element, "staticObstacle");
    assert_eq!(e.line, MAX_SCENARIO_OBSTACLES as u32 + 2);
    assert!(e.message.contains(&MAX_SCENARIO_OBSTACLES.to_string()));
}
