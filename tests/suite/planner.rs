//! Verified planning over a synthesized library (issue 31): the take-over of
//! `examples/automaton/`, plans that do not exist, the checker against corrupted plans and a
//! buggy search, random obstacle fields, dominance against plain A*, and the executed plan in
//! closed loop with random disturbances against the obstacle in independent geometry (`geo`).

use std::sync::OnceLock;

use crate::support::closed_loop;
use closed_loop::feedback_step;
use geo::Intersects;
use reachsynth::planner::library::{LibraryDocument, build_library, check_library};
use reachsynth::planner::plan::check::{DefectKind, check_plan};
use reachsynth::planner::plan::execute::PlanExecutor;
use reachsynth::planner::plan::search::{NoPlanReason, search};
use reachsynth::planner::plan::{
    PlanFailure, PlanRequest, PlanStatus, PlanningLibrary, parse_request, placements, prepare,
    solve, solve_with,
};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::Set;
use reachsynth::synth::certified::ControlRequest;
use serde_json::{Value, json};

fn library_document() -> &'static LibraryDocument {
    static DOC: OnceLock<LibraryDocument> = OnceLock::new();
    DOC.get_or_init(|| {
        let spec: Value = serde_json::from_str(include_str!(
            "../../examples/automaton/takeover_library.json"
        ))
        .unwrap();
        let lib = check_library(spec).unwrap();
        build_library(&lib, 2, &|_, _| {}).unwrap()
    })
}

fn library() -> PlanningLibrary {
    PlanningLibrary::from_document(library_document()).unwrap()
}

fn takeover_value() -> Value {
    serde_json::from_str(include_str!(
        "../../examples/automaton/takeover_request.json"
    ))
    .unwrap()
}

fn request(v: Value) -> PlanRequest {
    parse_request(v).unwrap()
}

/// The obstacle car of the example: 4.5 × 1.8 m, from x = 30 at 8 m/s in the right lane.
fn obstacle_at(t: f64) -> [f64; 2] {
    [30.0 + 8.0 * t, 0.0]
}

fn rectangle(c: [f64; 2], psi: f64, body: &[[f64; 2]]) -> geo::Polygon<f64> {
    let (s, k) = psi.sin_cos();
    let pts: Vec<(f64, f64)> = body
        .iter()
        .map(|b| (c[0] + k * b[0] - s * b[1], c[1] + s * b[0] + k * b[1]))
        .collect();
    geo::Polygon::new(geo::LineString::from(pts), vec![])
}

#[test]
fn the_takeover_is_found_verified_and_passes_the_slower_car() {
    let lib = library();
    assert_eq!(lib.primitives.len(), 20);
    let answer = solve(&lib, &request(takeover_value())).unwrap();
    assert_eq!(answer.status, PlanStatus::Found);
    let v = answer.verification.unwrap();
    assert!(v.verified && v.steps == answer.steps.len() && v.containments == v.steps - 1);
    // A take-over: out to the left lane, back to the right, ending ahead of the slower car.
    let ys: Vec<f64> = answer
        .steps
        .iter()
        .map(|s| match &s.final_set {
            Set::Zonotope(z) => z.center()[3],
            _ => unreachable!(),
        })
        .collect();
    assert!(
        ys.iter().any(|&y| y > 3.0),
        "never in the left lane: {ys:?}"
    );
    assert!(ys.last().unwrap().abs() < 1.0, "not back in the right lane");
    assert!(
        answer
            .steps
            .iter()
            .any(|s| s.mirror_of.is_some() && s.transform.mirror),
        "a left lane change is a mirror image"
    );
    let end = answer.end_time.unwrap();
    let last = match &answer.steps.last().unwrap().final_set {
        Set::Zonotope(z) => z.center().clone(),
        _ => unreachable!(),
    };
    assert!(last[2] > obstacle_at(end)[0] + 4.5, "ahead of the car");
    // Steps follow each other in time; occupancies are returned for drawing.
    for w in answer.steps.windows(2) {
        assert!((w[0].end_time - w[1].start_time).abs() < 1e-9);
    }
    assert!(answer.steps.iter().all(|s| !s.occupancy.is_empty()));
    // The answer's placements re-check.
    let problem = prepare(&request(takeover_value()), &lib).unwrap();
    let steps = placements(&lib, &answer).unwrap();
    check_plan(&lib, &problem, &steps).unwrap();
}

#[test]
fn no_plan_when_the_other_lane_is_blocked_too() {
    let lib = library();
    let mut v = takeover_value();
    // A second slow car beside the first, in the left lane.
    let mut other = v["obstacles"][0].clone();
    for p in other["trajectory"].as_array_mut().unwrap() {
        p["position"][1] = json!(3.5);
    }
    v["obstacles"].as_array_mut().unwrap().push(other);
    let answer = solve(&lib, &request(v)).unwrap();
    assert_eq!(answer.status, PlanStatus::NoPlan);
    assert_eq!(answer.reason, Some(NoPlanReason::SearchExhausted));
    assert!(answer.steps.is_empty() && answer.stats.expanded > 0);

    // A start no primitive covers (a speed of 30 m/s).
    let mut v = takeover_value();
    v["start"] = json!({"state": [30.0, 0.0, 0.0, 0.0]});
    let answer = solve(&lib, &request(v)).unwrap();
    assert_eq!(answer.reason, Some(NoPlanReason::StartNotCovered));

    // A node budget too small.
    let mut v = takeover_value();
    v["limits"]["max_nodes"] = json!(30);
    let answer = solve(&lib, &request(v)).unwrap();
    assert_eq!(answer.reason, Some(NoPlanReason::NodeBudgetSpent));
}

#[test]
fn a_corrupted_plan_is_rejected_and_a_buggy_search_never_answers() {
    let lib = library();
    let req = request(takeover_value());
    let answer = solve(&lib, &req).unwrap();
    let steps = placements(&lib, &answer).unwrap();
    // An obstacle moved into step 2's occupancy.
    let mut v = takeover_value();
    let s = &answer.steps[2];
    let o = &s.occupancy[s.occupancy.len() / 2];
    let c = o.polygon.vertices()[0];
    v["obstacles"].as_array_mut().unwrap().push(json!({"type": "occupancies", "occupancies": [
        {"t": o.t, "polygon": [[c[0] - 0.1, c[1] - 0.1], [c[0] + 0.1, c[1] - 0.1], [c[0] + 0.1, c[1] + 0.1]]}
    ]}));
    let problem = prepare(&request(v), &lib).unwrap();
    let d = check_plan(&lib, &problem, &steps).unwrap_err();
    assert_eq!((d.step, d.kind), (Some(2), DefectKind::Collision));

    // Broken chains, starts and goals are found too.
    let problem = prepare(&req, &lib).unwrap();
    let mut broken = steps.clone();
    broken[3].transform.translation[1] += 0.5;
    let d = check_plan(&lib, &problem, &broken).unwrap_err();
    assert_eq!((d.step, d.kind), (Some(3), DefectKind::NotChained));
    let mut late = steps.clone();
    late[1].start_time += 0.1;
    assert_eq!(
        check_plan(&lib, &problem, &late).unwrap_err().kind,
        DefectKind::NotContiguous
    );
    let short = steps[..steps.len() - 1].to_vec();
    assert_eq!(
        check_plan(&lib, &problem, &short).unwrap_err().kind,
        DefectKind::GoalMissed
    );
    let mut away = steps.clone();
    for s in &mut away {
        s.transform.translation[0] += 0.5;
    }
    assert_eq!(
        check_plan(&lib, &problem, &away).unwrap_err().kind,
        DefectKind::StartOutside
    );

    // A search that returns a shifted plan: the answer is a Rejected failure (a 500), never a
    // plan.
    let failure = solve_with(&lib, &req, |lib, problem| {
        let mut out = search(lib, problem)?;
        if let Some(steps) = &mut out.steps {
            steps[1].transform.translation[1] += 1.0;
        }
        Ok(out)
    })
    .unwrap_err();
    assert!(matches!(failure, PlanFailure::Rejected(_)), "{failure}");
}

#[test]
fn dominance_expands_fewer_nodes_for_a_plan_of_the_same_cost() {
    // The take-over ending between 15 and 17 s, later than it could: many orders of speed
    // changes and lane changes reach the same poses, and the closed set expands each once.
    let lib = library();
    let mut late = takeover_value();
    late["goal"]["time"] = json!([15.0, 17.0]);
    let with = solve(&lib, &request(late.clone())).unwrap();
    assert_eq!(with.status, PlanStatus::Found);
    assert_eq!(with.duration, Some(16.0));
    let mut v = late;
    v["search"] = json!({"dominance": false});
    let without = solve(&lib, &request(v)).unwrap();
    assert_eq!(without.status, PlanStatus::Found);
    assert!(
        (with.duration.unwrap() - without.duration.unwrap()).abs() < 1e-9,
        "{:?} vs {:?}",
        with.duration,
        without.duration
    );
    assert!(
        with.stats.expanded < without.stats.expanded,
        "{} vs {}",
        with.stats.expanded,
        without.stats.expanded
    );
    assert!(with.stats.dominated > 0);
}

/// The cost-to-go table is admissible: without a closed set (where A* with an admissible
/// heuristic is optimal) it finds plans exactly as short as the plain distance bound and the
/// uniform-cost search, on random obstacle fields, and expands no more nodes.
#[test]
fn the_cost_to_go_heuristic_keeps_plans_optimal() {
    let lib = library();
    let mut rng = SplitMix64::new(57);
    let (mut found, mut fewer) = (0, 0);
    for case in 0..10 {
        let mut v = takeover_value();
        let obstacles: Vec<Value> = (0..case % 3)
            .map(|_| {
                let c = [rng.uniform_in(30.0, 120.0), rng.uniform_in(-1.0, 4.5)];
                json!({"type": "static", "shape": {"type": "circle", "center": c, "radius": 0.5}})
            })
            .collect();
        v["obstacles"].as_array_mut().unwrap().extend(obstacles);
        v["limits"] = json!({"max_steps": 8, "time_budget_ms": 60000, "max_nodes": 2000000});
        let run = |heuristic: &str| {
            let mut v = v.clone();
            v["search"] = json!({"dominance": false, "heuristic": heuristic});
            solve(&lib, &request(v)).unwrap()
        };
        let table = run("cost_to_go");
        let distance = run("distance");
        assert_eq!(table.status, distance.status, "case {case}");
        assert_eq!(table.duration, distance.duration, "case {case}");
        assert!(
            table.stats.expanded <= distance.stats.expanded,
            "case {case}"
        );
        if table.status == PlanStatus::Found {
            found += 1;
            fewer += usize::from(table.stats.expanded < distance.stats.expanded);
            if case < 2 {
                let uniform = run("none");
                assert_eq!(uniform.duration, table.duration, "case {case}");
            }
        }
    }
    assert!(
        found >= 5 && fewer >= found / 2,
        "{found} found, {fewer} with fewer expansions"
    );
}

/// Random fields of static and moving obstacles: whatever the search returns passes its
/// checker (`solve` never fails with `Rejected`), and every returned plan's occupancies are
/// disjoint from every obstacle by an independent test (`geo`) at sampled times.
#[test]
fn plans_over_random_obstacle_fields_always_pass_the_checker() {
    let lib = library();
    let mut rng = SplitMix64::new(31);
    let mut found = 0;
    for case in 0..24 {
        let mut v = takeover_value();
        let mut obstacles = Vec::new();
        for _ in 0..(rng.next_u64() % 8) {
            let c = [rng.uniform_in(20.0, 160.0), rng.uniform_in(-1.5, 5.0)];
            obstacles.push(json!({"type": "static", "shape": {"type": "circle", "center": c, "radius": rng.uniform_in(0.2, 1.0)}}));
        }
        for _ in 0..(rng.next_u64() % 3) {
            let (x0, y, speed) = (
                rng.uniform_in(20.0, 80.0),
                [0.0, 3.5][rng.next_u64() as usize % 2],
                rng.uniform_in(5.0, 12.0),
            );
            let traj: Vec<Value> = (0..=30)
                .map(|k| {
                    let t = 0.5 * k as f64;
                    json!({"time": t, "position": [x0 + speed * t, y], "orientation": 0.0})
                })
                .collect();
            obstacles.push(json!({"type": "trajectory", "shape": {"type": "rectangle", "length": 4.5, "width": 1.8}, "trajectory": traj}));
        }
        v["obstacles"] = Value::Array(obstacles);
        v["limits"] = json!({"max_steps": 12, "time_budget_ms": 3000, "max_nodes": 20000});
        let req = request(v);
        let answer = match solve(&lib, &req) {
            Ok(a) => a,
            Err(e) => panic!("case {case}: {e}"),
        };
        if answer.status != PlanStatus::Found {
            continue;
        }
        found += 1;
        let problem = prepare(&req, &lib).unwrap();
        for s in &answer.steps {
            for o in &s.occupancy {
                let poly = geo::Polygon::new(
                    geo::LineString::from(
                        o.polygon
                            .vertices()
                            .iter()
                            .map(|v| (v[0], v[1]))
                            .collect::<Vec<_>>(),
                    ),
                    vec![],
                );
                for w in &problem.obstacles {
                    if w.polygon.t[0] <= o.t[1] && o.t[0] <= w.polygon.t[1] {
                        let other = geo::Polygon::new(
                            geo::LineString::from(
                                w.polygon
                                    .polygon
                                    .vertices()
                                    .iter()
                                    .map(|v| (v[0], v[1]))
                                    .collect::<Vec<_>>(),
                            ),
                            vec![],
                        );
                        assert!(!poly.intersects(&other), "case {case}: a collision");
                    }
                }
            }
        }
    }
    assert!(found >= 8, "only {found} of 24 fields had a plan");
}

/// The executed take-over: from random starts in the first moved initial set, with random
/// disturbances in W, the law evaluated through the plan executor at world-frame states
/// keeps the car inside every step's moved reachable sets, and its body (exact rectangle)
/// never touches the slower car (exact rectangle at its interpolated pose).
#[test]
fn the_executed_takeover_stays_in_its_sets_and_never_touches_the_car() {
    let doc = library_document();
    let lib = library();
    let answer = solve(&lib, &request(takeover_value())).unwrap();
    let exec = PlanExecutor::from_answer(&lib, &answer).unwrap();
    let body: Vec<[f64; 2]> = doc.spec.vehicle.as_ref().unwrap().body.clone().unwrap();
    let car = [[-2.25, -0.9], [2.25, -0.9], [2.25, 0.9], [-2.25, 0.9]];
    let first = &lib.primitive(lib.index_of(&answer.steps[0].primitive).unwrap());
    let model = first.document.problem.model.compile().unwrap();
    let w_set = first.document.problem.disturbance_set.clone().unwrap();
    let mut rng = SplitMix64::new(8);
    let Set::Zonotope(z0) = &answer.steps[0].initial_set else {
        unreachable!()
    };
    // Starts: the request's start state and random states of the first moved initial set.
    let mut starts = vec![vec![12.0, 0.0, 0.0, 0.0]];
    for x in Set::Zonotope(z0.clone()).sample(&mut rng, 5, 0.5).unwrap() {
        starts.push(x.iter().copied().collect());
    }
    for x0 in starts {
        let mut x = x0.clone();
        for (k, step) in answer.steps.iter().enumerate() {
            let p = lib.primitive(lib.index_of(&step.primitive).unwrap());
            let c = &p.document.controller;
            let (m, d) = step.transform.map(&lib.invariance, 4).unwrap();
            for i in 0..c.steps {
                let t0 = step.start_time + i as f64 * c.step_duration;
                let t1 = t0 + c.step_duration;
                let tr = feedback_step(
                    &model,
                    c,
                    &w_set,
                    &x,
                    t0,
                    |t| {
                        let r = ControlRequest {
                            t,
                            x_step: x.clone(),
                            x: None,
                        };
                        let a = exec.control(&r).unwrap_or_else(|e| {
                            panic!("step {k}, feedback step {i}: {}", e.message)
                        });
                        assert_eq!(a.plan_step, k);
                        a.control.u
                    },
                    &mut rng,
                );
                for q in 0..=10 {
                    let t = t0 + (t1 - t0) * q as f64 / 10.0;
                    let xt = tr.at(t);
                    // Inside a moved time-interval set of its time.
                    let local = t - step.start_time;
                    let inside = p.document.time_interval_sets.iter().any(|s| {
                        let (a, b) = (s.t[0], *s.t.last().unwrap());
                        if local < a - 1e-9 || local > b + 1e-9 {
                            return false;
                        }
                        let Set::Zonotope(z) = &s.set else {
                            return false;
                        };
                        let moved = z.linear_map(&m).unwrap().translate(&d).unwrap();
                        moved
                            .contains_point(&nalgebra::DVector::from_column_slice(&xt))
                            .unwrap()
                    });
                    assert!(inside, "step {k}: state {xt:?} at t = {t} outside its sets");
                    let ego = rectangle([xt[2], xt[3]], xt[1], &body);
                    let other = rectangle(obstacle_at(t), 0.0, &car);
                    assert!(!ego.intersects(&other), "touches the car at t = {t}");
                }
                x = tr.final_state().to_vec();
            }
        }
    }
    // A request outside the plan's span or outside the verified sets gets no input.
    let e = exec
        .control(&ControlRequest {
            t: 100.0,
            x_step: vec![12.0, 0.0, 0.0, 0.0],
            x: None,
        })
        .unwrap_err();
    assert_eq!(e.field.as_deref(), Some("t"));
    let e = exec
        .control(&ControlRequest {
            t: 0.1,
            x_step: vec![12.0, 0.0, 0.0, 5.0],
            x: None,
        })
        .unwrap_err();
    assert_eq!(e.field.as_deref(), Some("x_step"));
}

#[test]
fn bad_requests_name_the_field() {
    let lib = library();
    let cases = [
        (json!({"start": {"state": [1.0]}}), "start.state"),
        (
            json!({"goal": {"states": [9], "set": {"type": "interval", "lower": [0.0], "upper": [1.0]}}}),
            "goal.states[0]",
        ),
        (
            json!({"goal": {"states": [2, 3], "set": {"type": "interval", "lower": [0.0], "upper": [1.0]}}}),
            "goal.set",
        ),
        (json!({"limits": {"max_nodes": 0}}), "limits.max_nodes"),
        (json!({"limits": {"max_steps": 100000}}), "limits.max_steps"),
        (
            json!({"search": {"position_resolution": -1.0}}),
            "search.position_resolution",
        ),
        (
            json!({"obstacles": [{"type": "static", "shape": {"type": "circle", "center": [0.0, 0.0], "radius": -1.0}}]}),
            "obstacles[0].shape",
        ),
        (
            json!({"obstacles": [{"type": "trajectory", "shape": {"type": "circle", "center": [0.0, 0.0], "radius": 1.0}, "trajectory": [{"time": 1.0, "position": [0.0, 0.0]}, {"time": 0.5, "position": [0.0, 0.0]}]}]}),
            "obstacles[0].trajectory[1].time",
        ),
        (
            json!({"drivable_area": [{"type": "circle", "center": [0.0, 0.0], "radius": 1.0}]}),
            "drivable_area[0]",
        ),
    ];
    for (patch, field) in cases {
        let mut v = takeover_value();
        for (k, x) in patch.as_object().unwrap() {
            if let (Some(a), Some(b)) = (v[k].as_object_mut(), x.as_object()) {
                for (kk, xx) in b {
                    a.insert(kk.clone(), xx.clone());
                }
            } else {
                v[k] = x.clone();
            }
        }
        let e = match parse_request(v) {
            Err(e) => e,
            Ok(req) => match solve(&lib, &req) {
                Err(PlanFailure::Input(e)) => e,
                other => panic!("{field}: {other:?}"),
            },
        };
        assert_eq!(e.field, field, "{}", e.message);
    }
    // Unknown members are refused by name.
    let mut v = takeover_value();
    v["colour"] = json!("red");
    assert_eq!(parse_request(v).unwrap_err().field, "colour");
}

#[test]
fn the_cli_plans_and_executes_offline() {
    let dir = std::env::temp_dir().join(format!("reachsynth-plan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let lib_path = dir.join("library.json");
    std::fs::write(
        &lib_path,
        serde_json::to_string(library_document()).unwrap(),
    )
    .unwrap();
    let plan_path = dir.join("plan.json");
    let bin = env!("CARGO_BIN_EXE_reachsynth");
    let out = std::process::Command::new(bin)
        .args([
            "plan",
            "examples/automaton/takeover_request.json",
            "--library",
        ])
        .arg(&lib_path)
        .arg("--out")
        .arg(&plan_path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("verified plan of"));
    let answer: Value =
        serde_json::from_str(&std::fs::read_to_string(&plan_path).unwrap()).unwrap();
    assert_eq!(answer["status"], "found");
    // Execution: one answer per line, an error for a time outside the plan.
    let mut child = std::process::Command::new(bin)
        .args(["plan-control"])
        .arg(&plan_path)
        .arg("--library")
        .arg(&lib_path)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(
            b"{\"t\": 0.1, \"x_step\": [12, 0, 0, 0]}\n{\"t\": 99, \"x_step\": [12, 0, 0, 0]}\n",
        )
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let lines: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["plan_step"], 0);
    assert_eq!(lines[0]["u"].as_array().unwrap().len(), 2);
    assert_eq!(lines[1]["error"]["field"], "t");
    // No plan: a non-zero exit with the reason.
    let mut v = takeover_value();
    v["start"] = json!({"state": [30.0, 0.0, 0.0, 0.0]});
    let req_path = dir.join("request.json");
    std::fs::write(&req_path, v.to_string()).unwrap();
    let out = std::process::Command::new(bin)
        .arg("plan")
        .arg(&req_path)
        .arg("--library")
        .arg(&lib_path)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("StartNotCovered"));
    std::fs::remove_dir_all(&dir).ok();
}

/// The take-over drawn by `reachsynth plot`: one path per step occupancy, the moving car where
/// it is at the chosen time (its true position inside the drawn polygon), the occupancy
/// covering that time emphasised, and the drivable area and goal drawn.
#[test]
fn the_takeover_plan_is_drawn_with_its_occupancies_and_the_moving_car() {
    use reachsynth::plot::{self, PlotDocument, PlotSettings, Shape};
    let lib = library();
    let answer = solve(&lib, &request(takeover_value())).unwrap();
    let text = serde_json::to_string(&answer).unwrap();
    let req = serde_json::to_string(&takeover_value()).unwrap();
    let spec = include_str!("../../examples/automaton/takeover_library.json");
    let doc = PlotDocument::plan_from_json(&text, &req, Some(spec)).unwrap();
    let occupancies: usize = answer.steps.iter().map(|s| s.occupancy.len()).sum();
    let fig = plot::figure(&doc, &PlotSettings::default()).unwrap();
    let layer = |f: &plot::Figure, id: &str| f.layers.iter().find(|l| l.id == id).cloned();
    assert_eq!(layer(&fig, "occupancy").unwrap().items.len(), occupancies);
    assert!(layer(&fig, "drivable-area").is_some());
    assert!(layer(&fig, "goal").is_some());
    assert_eq!(
        layer(&fig, "step-final-sets").unwrap().items.len(),
        answer.steps.len()
    );
    // Without the library the position is unknown: no goal (it constrains three states).
    let bare = PlotDocument::plan_from_json(&text, &req, None).unwrap();
    let f = plot::figure(&bare, &PlotSettings::default()).unwrap();
    assert!(layer(&f, "goal").is_none() && layer(&f, "step-final-sets").is_none());
    let svg = fig.to_svg();
    assert_eq!(
        svg.matches("data-step=").count(),
        occupancies + answer.steps.len(),
        "one path per occupancy and per step's final set"
    );
    let t = 0.5 * (answer.steps[0].start_time + answer.end_time.unwrap());
    let settings = PlotSettings {
        time: Some(t),
        ..PlotSettings::default()
    };
    let fig = plot::figure(&doc, &settings).unwrap();
    let moving = layer(&fig, "dynamic-obstacles").unwrap();
    assert!(!moving.items.is_empty());
    let car = obstacle_at(t);
    assert!(
        moving.items.iter().any(|it| match &it.shape {
            Shape::Region(r) => r.contains(car, 1e-9),
            _ => false,
        }),
        "the car's centre at t = {t} is in no drawn obstacle polygon"
    );
    let now = layer(&fig, "occupancy-now").unwrap();
    assert!(!now.items.is_empty());
    for it in &now.items {
        let span: Vec<f64> = it
            .data
            .iter()
            .find(|(k, _)| *k == "t")
            .unwrap()
            .1
            .split(' ')
            .map(|v| v.parse().unwrap())
            .collect();
        assert!(span[0] <= t && t <= span[1]);
    }
    assert_eq!(
        now.items.len() + layer(&fig, "occupancy").unwrap().items.len(),
        occupancies
    );
    // A stored plan (`GET /v1/plans/{id}`) carries its request.
    let stored = json!({"id": "pl-1", "answer": answer, "request": takeover_value()});
    let from_store = PlotDocument::from_json(&stored.to_string()).unwrap();
    assert_eq!(
        plot::figure(&from_store, &PlotSettings::default())
            .unwrap()
            .layers
            .iter()
            .find(|l| l.id == "occupancy")
            .unwrap()
            .items
            .len(),
        occupancies
    );
    // A plan without its request, or with a view it has not, is refused by name.
    let e = PlotDocument::from_json(&text).unwrap_err().to_string();
    assert!(e.contains("--request"), "{e}");
    let e = plot::figure(
        &doc,
        &PlotSettings {
            view: plot::View::OverTime { dim: 0 },
            ..PlotSettings::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("world plane"), "{e}");
}

/// A library document drawn on the position plane: every valid primitive's time-interval sets
/// (one path each) and its initial and final sets; each drawn final set holds its centre.
#[test]
fn a_library_is_drawn_primitive_by_primitive() {
    use reachsynth::plot::{self, PlotDocument, PlotSettings, Shape, View};
    let lib = library_document();
    let doc = PlotDocument::from_json(&serde_json::to_string(lib).unwrap()).unwrap();
    let settings = PlotSettings {
        view: View::Plane { dims: (2, 3) },
        ..PlotSettings::default()
    };
    let fig = plot::figure(&doc, &settings).unwrap();
    let valid: Vec<_> = lib.primitives.iter().filter(|p| p.valid).collect();
    let count = |id: &str| fig.layers.iter().find(|l| l.id == id).unwrap().items.len();
    assert_eq!(
        count("time-interval-sets"),
        valid
            .iter()
            .map(|p| p.document.time_interval_sets.len())
            .sum::<usize>()
    );
    assert_eq!(count("final-sets"), valid.len());
    let finals = &fig
        .layers
        .iter()
        .find(|l| l.id == "final-sets")
        .unwrap()
        .items;
    for (item, p) in finals.iter().zip(&valid) {
        let Set::Zonotope(z) = &p.document.final_set else {
            panic!("not a zonotope")
        };
        let Shape::Region(r) = &item.shape else {
            panic!()
        };
        assert!(r.contains([z.center()[2], z.center()[3]], 1e-9));
    }
    assert_eq!(fig.x_label, "sx");
    let e = plot::figure(
        &doc,
        &PlotSettings {
            view: View::Inputs { input: 0 },
            ..PlotSettings::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("inputs"), "{e}");
}
