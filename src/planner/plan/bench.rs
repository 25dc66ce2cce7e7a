//! `reachsynth bench planner`: plan latency over libraries already loaded — the take-over of
//! `examples/automaton/` and a three-lane road with 100 static and 20 moving obstacles over a
//! synthesized library of at least 200 primitives — with and without the dominance closed set;
//! also the take-over with a late goal window, where many orders of steps reach the same poses.

use std::time::Instant;

use serde_json::{Value, json};

use super::{PlanRequest, PlanStatus, PlanningLibrary, parse_request, solve};
use crate::planner::library::{build_library, check_library};
use crate::rng::SplitMix64;
use crate::synth::hooks::{Progress, ProgressReport};

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// A library built from its specification: the planning library, its edge count, the build
/// time and the load time (the planning library with its cost-to-go table).
fn library(
    spec: Value,
    progress: &dyn Progress,
) -> Result<(PlanningLibrary, usize, f64, f64), String> {
    let lib = check_library(spec).map_err(|e| e.to_string())?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let start = Instant::now();
    let reporter = crate::planner::bench::members_reporter(progress, lib.members.len());
    let doc = build_library(&lib, threads, &reporter).map_err(|e| e.to_string())?;
    let seconds = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let planning = PlanningLibrary::from_document(&doc).map_err(|e| e.to_string())?;
    let load = start.elapsed().as_secs_f64();
    Ok((planning, doc.graph.edges.len(), seconds, load))
}

/// The dense library: the take-over template at speeds 8..16 m/s with straight runs, speed
/// changes by ±1 and ±2 m/s, lane changes (also with a speed change by ±1 m/s) and half lane
/// changes (to the right; mirrors give the left) and turns by 0.05, 0.1 and 0.15 rad: 100
/// members, 200 primitives.
fn dense_spec() -> Result<Value, String> {
    let mut spec: Value = serde_json::from_str(include_str!(
        "../../../examples/automaton/takeover_library.json"
    ))
    .map_err(|e| e.to_string())?;
    let mut list = Vec::new();
    for v in 8..=16 {
        let v = v as f64;
        let member = |v1: f64, psi: f64, x: f64, y: f64| {
            json!([
                {"of": "initial_center", "states": [0], "value": [v]},
                {"of": "target", "states": [0, 1, 2, 3], "value": [v1, psi, x, y]}
            ])
        };
        list.push(member(v, 0.0, 2.0 * v, 0.0));
        for dv in [-2.0, -1.0, 1.0, 2.0] {
            if (8.0..=16.0).contains(&(v + dv)) {
                list.push(member(v + dv, 0.0, 2.0 * v + dv, 0.0));
            }
        }
        list.push(member(v, 0.0, 1.98 * v, -3.5));
        list.push(member(v, 0.0, 1.99 * v, -1.75));
        for dv in [-1.0, 1.0] {
            if (8.0..=16.0).contains(&(v + dv)) {
                list.push(member(v + dv, 0.0, 1.98 * v + dv, -3.5));
            }
        }
        for psi in [0.05, 0.1, 0.15] {
            let r = v / (psi / 2.0);
            let (s, c) = psi.sin_cos();
            list.push(member(v, -psi, r * s, -r * (1.0 - c)));
        }
    }
    spec["name"] = json!("dense-car");
    spec["variations"] = json!({ "list": list });
    Ok(spec)
}

/// Three lanes of 3.5 m from x = −20 to 620; posts along both shoulders (outside the lanes),
/// debris in the lanes, and cars at 8–11 m/s; the goal beyond x = 240.
fn dense_request(rng: &mut SplitMix64) -> Value {
    let mut obstacles = Vec::new();
    for k in 0..80 {
        let x = 10.0 + 7.5 * k as f64;
        let y = if k % 2 == 0 { -2.3 } else { 9.3 };
        obstacles.push(json!({"type": "static", "shape":
            {"type": "rectangle", "length": 0.4, "width": 0.4, "center": [x, y]}}));
    }
    for k in 0..20 {
        let lane = k % 3;
        let x = 90.0 + 25.0 * k as f64 + rng.uniform_in(-3.0, 3.0);
        obstacles.push(json!({"type": "static", "shape":
            {"type": "circle", "center": [x, 3.5 * lane as f64 + rng.uniform_in(-0.5, 0.5)], "radius": 0.3}}));
    }
    for k in 0..20 {
        let lane = (k % 3) as f64;
        let x0 = 30.0 + 30.0 * k as f64;
        let v = rng.uniform_in(8.0, 11.0);
        let trajectory: Vec<Value> = (0..=60)
            .map(|i| {
                let t = 0.5 * i as f64;
                json!({"time": t, "position": [x0 + v * t, 3.5 * lane], "orientation": 0.0})
            })
            .collect();
        obstacles.push(json!({"type": "trajectory",
            "shape": {"type": "rectangle", "length": 4.5, "width": 1.8},
            "trajectory": trajectory}));
    }
    let lane = |y0: f64| json!({"type": "polygon", "vertices": [[-20.0, y0], [620.0, y0], [620.0, y0 + 3.5], [-20.0, y0 + 3.5]]});
    json!({
        "start": {"state": [12.0, 0.0, 0.0, 3.5]},
        "goal": {"states": [1, 2], "set": {"type": "interval", "lower": [-0.15, 240.0], "upper": [0.15, 620.0]}},
        "obstacles": obstacles,
        "drivable_area": [lane(-1.75), lane(1.75), lane(5.25)],
        "limits": {"max_steps": 40, "time_budget_ms": 20000, "max_nodes": 2000000}
    })
}

struct Row {
    name: String,
    p50: f64,
    p99: f64,
    search: f64,
    check: f64,
    expanded: usize,
    generated: usize,
    steps: usize,
    duration: f64,
}

fn measure(
    name: &str,
    lib: &PlanningLibrary,
    req: &PlanRequest,
    runs: usize,
) -> Result<Row, String> {
    let mut times = Vec::with_capacity(runs);
    let mut search = Vec::with_capacity(runs);
    let mut check = Vec::with_capacity(runs);
    let mut last = None;
    for _ in 0..runs {
        let t = Instant::now();
        let answer = solve(lib, req).map_err(|e| format!("{name}: {e}"))?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        search.push(answer.stats.seconds * 1e3);
        check.push(
            answer
                .verification
                .as_ref()
                .map_or(0.0, |v| v.seconds * 1e3),
        );
        last = Some(answer);
    }
    for v in [&mut times, &mut search, &mut check] {
        v.sort_by(f64::total_cmp);
    }
    let a = last.ok_or("no run")?;
    Ok(Row {
        name: name.into(),
        p50: percentile(&times, 0.5),
        p99: percentile(&times, 0.99),
        search: percentile(&search, 0.5),
        check: percentile(&check, 0.5),
        expanded: a.stats.expanded,
        generated: a.stats.generated,
        steps: if a.status == PlanStatus::Found {
            a.steps.len()
        } else {
            0
        },
        duration: a.duration.unwrap_or(f64::NAN),
    })
}

/// Runs the benchmark and returns the table.
pub fn run(progress: &dyn Progress) -> Result<String, String> {
    let takeover_spec: Value = serde_json::from_str(include_str!(
        "../../../examples/automaton/takeover_library.json"
    ))
    .map_err(|e| e.to_string())?;
    let (takeover, takeover_edges, takeover_build, takeover_load) =
        library(takeover_spec, progress)?;
    let (dense, dense_edges, dense_build, dense_load) = library(dense_spec()?, progress)?;
    let mut out = format!(
        "libraries: take-over {} primitives, {takeover_edges} edges (built in {takeover_build:.1} s, \
         loaded for planning in {:.1} ms); dense {} primitives, {dense_edges} edges (built in \
         {dense_build:.1} s, loaded in {:.1} ms)\n\n\
         | case | closed set | p50 ms | p99 ms | search p50 ms | check p50 ms | expanded | generated | steps | plan s |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
        takeover.primitives.len(),
        takeover_load * 1e3,
        dense.primitives.len(),
        dense_load * 1e3,
    );
    let takeover_req: Value = serde_json::from_str(include_str!(
        "../../../examples/automaton/takeover_request.json"
    ))
    .map_err(|e| e.to_string())?;
    let mut rng = SplitMix64::new(2026);
    let dense_req = dense_request(&mut rng);
    let mut late_req = takeover_req.clone();
    late_req["goal"]["time"] = json!([15.0, 17.0]);
    let cases = [
        ("take-over", &takeover, takeover_req, 50),
        ("take-over ending in [15, 17] s", &takeover, late_req, 20),
        ("3 lanes, 100 static + 20 moving", &dense, dense_req, 20),
    ];
    let total = 2 * cases.len();
    for (k, (name, lib, value, runs)) in cases.into_iter().enumerate() {
        for (j, dominance) in [true, false].into_iter().enumerate() {
            progress.report(&ProgressReport::phase(
                &format!(
                    "{name}, {}",
                    if dominance {
                        "dominance"
                    } else {
                        "no closed set"
                    }
                ),
                2 * k + j,
                total,
            ));
            let mut v = value.clone();
            v["search"] = json!({ "dominance": dominance });
            let req = parse_request(v).map_err(|e| e.to_string())?;
            let runs = if dominance { runs } else { runs.min(5) };
            let r = measure(name, lib, &req, runs)?;
            out.push_str(&format!(
                "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {} | {:.1} |\n",
                r.name,
                if dominance { "dominance" } else { "none" },
                r.p50,
                r.p99,
                r.search,
                r.check,
                r.expanded,
                r.generated,
                r.steps,
                r.duration
            ));
        }
    }
    Ok(out)
}
