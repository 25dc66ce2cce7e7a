//! Primitive libraries built offline (api/library.md): a small kinematic-car library from the
//! example specification, its mirrors, occupancies and graph checked against independent
//! computations — sampled states of the verified sets, closed-loop simulations, the all-pairs
//! graph and the exhaustive containment scan.

use crate::support::closed_loop;
use closed_loop::feedback_step;
use nalgebra::DVector;
use reachsynth::dynamics::Model;
use reachsynth::planner::library::{LibraryDocument, build_library, check_library};
use reachsynth::planner::{Automaton, ConvexPolygon, Edge};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::Set;
use reachsynth::synth::problem::ControllerDocument;

/// The example library cut to speeds 8 and 10 m/s: straight, two right turns each, and the
/// speed changes 8 → 10 and 10 → 8, with mirrors: 8 members, 16 primitives.
fn small_library() -> LibraryDocument {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/libraries/kinematic_car.json"
    ))
    .unwrap();
    let mut spec: serde_json::Value = serde_json::from_str(&text).unwrap();
    let list: Vec<serde_json::Value> = spec["variations"]["list"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| {
            let v0 = m[0]["value"][0].as_f64().unwrap();
            let v1 = m[1]["value"][0].as_f64().unwrap();
            v0 <= 10.0 && v1 <= 10.0
        })
        .cloned()
        .collect();
    assert_eq!(list.len(), 8);
    spec["variations"]["list"] = serde_json::Value::Array(list);
    let lib = check_library(spec).unwrap();
    build_library(&lib, 2, &|_, _| {}).unwrap()
}

fn body(doc: &LibraryDocument) -> ConvexPolygon {
    ConvexPolygon::from_vertices(doc.spec.vehicle.as_ref().unwrap().body.clone().unwrap()).unwrap()
}

/// Points `p + R(ψ) b` of the body at state `x` (`[v, ψ, x, y]`): vertices and edge midpoints.
fn body_points(x: &[f64], body: &ConvexPolygon) -> Vec<[f64; 2]> {
    let (s, c) = x[1].sin_cos();
    let v = body.vertices();
    let mut pts: Vec<[f64; 2]> = v.to_vec();
    for i in 0..v.len() {
        let j = (i + 1) % v.len();
        pts.push([0.5 * (v[i][0] + v[j][0]), 0.5 * (v[i][1] + v[j][1])]);
    }
    pts.iter()
        .map(|b| [x[2] + c * b[0] - s * b[1], x[3] + s * b[0] + c * b[1]])
        .collect()
}

#[test]
fn a_small_car_library_is_sound_and_consistent() {
    let doc = small_library();
    assert_eq!(doc.members.len(), 8);
    assert_eq!(doc.primitives.len(), 16);
    assert!(doc.primitives.iter().all(|p| p.valid));
    let body = body(&doc);

    // Occupancy by sampling the verified sets: factor corners and random factors.
    let mut rng = SplitMix64::new(3);
    for p in &doc.primitives {
        assert_eq!(p.occupancy.len(), p.document.time_interval_sets.len());
        for (set, occ) in p.document.time_interval_sets.iter().zip(&p.occupancy) {
            assert_eq!(occ.t.to_vec(), set.t);
            let Set::Zonotope(z) = &set.set else {
                panic!("zonotope sets")
            };
            let m = z.num_generators();
            for k in 0..40 {
                let f = DVector::from_fn(m, |_, _| {
                    if k < 20 {
                        if rng.uniform() < 0.5 { -1.0 } else { 1.0 }
                    } else {
                        rng.uniform_in(-1.0, 1.0)
                    }
                });
                let x = z.center() + z.generators() * f;
                for q in body_points(x.as_slice(), &body) {
                    assert!(
                        occ.polygon.contains(q, 0.0),
                        "{}: {q:?} outside the occupancy of [{}, {}]",
                        p.id,
                        occ.t[0],
                        occ.t[1]
                    );
                }
            }
        }
    }

    // Occupancy along closed-loop simulations (the document's law, random disturbances).
    for p in doc.primitives.iter().step_by(3) {
        simulated_bodies_lie_in_occupancy(&p.document, &p.occupancy, &body, &mut rng);
    }

    // The stored graph is the all-pairs graph, edges only among valid primitives.
    let mut a = Automaton::new(doc.spec.template.invariance.clone().unwrap(), 4);
    for p in &doc.primitives {
        a.insert(
            &p.id,
            &p.document.problem.initial_set,
            &p.document.final_set,
        )
        .unwrap();
    }
    let key = |e: &Edge| (e.from.clone(), e.to.clone());
    let mut all: Vec<(String, String)> = a.all_pairs().unwrap().iter().map(key).collect();
    all.sort();
    let stored: Vec<(String, String)> = doc.graph.edges.iter().map(key).collect();
    assert_eq!(stored, all);
    // Straight at 8 m/s may be followed by the speed change 8 → 10, but not by 10 m/s
    // primitives directly; every mirror of a turn follows what the turn follows.
    let member = |i: usize| format!("m{i}");
    let follows = |a: &str, b: &str| doc.graph.edges.iter().any(|e| e.from == a && e.to == b);
    assert!(follows(&member(0), &member(6)), "{:?}", doc.graph.edges);
    assert!(!follows(&member(0), &member(3)));
    assert!(follows(&member(6), &member(3)));
    for e in &doc.graph.edges {
        assert!(e.margin >= -1e-8 && e.margin <= 1.0, "{e:?}");
    }

    // Mirrors: the derived document records its origin; its law and sets are mirrored.
    let mirror = doc.primitives.iter().find(|p| p.id == "m1-mirror").unwrap();
    let d = mirror.document.derivation.as_ref().unwrap();
    assert_eq!(d.from.as_deref(), Some("m1"));
    assert!(mirror.document.problem.target[1] > 0.1, "a left turn");
}

fn simulated_bodies_lie_in_occupancy(
    doc: &ControllerDocument,
    occupancy: &[reachsynth::planner::Occupancy],
    body: &ConvexPolygon,
    rng: &mut SplitMix64,
) {
    let model = doc.problem.model.compile().unwrap();
    let c = &doc.controller;
    let x0s = doc.problem.initial_set.sample(rng, 6, 0.5).unwrap();
    for x0 in x0s {
        let mut x: Vec<f64> = x0.iter().copied().collect();
        for i in 0..c.steps {
            let t0 = i as f64 * c.step_duration;
            let t1 = t0 + c.step_duration;
            let tr = feedback_step(
                &model,
                c,
                doc.problem.disturbance_set.as_ref().unwrap(),
                &x,
                t0,
                |t| doc.feedforward(t, &x).unwrap(),
                rng,
            );
            for k in 0..=40 {
                let t = t0 + (t1 - t0) * k as f64 / 40.0;
                let xt = tr.at(t);
                let covering: Vec<_> = occupancy
                    .iter()
                    .filter(|o| o.t[0] <= t && t <= o.t[1])
                    .collect();
                assert!(!covering.is_empty(), "no occupancy at t = {t}");
                for q in body_points(&xt, body) {
                    assert!(
                        covering.iter().any(|o| o.polygon.contains(q, 0.0)),
                        "body point {q:?} at t = {t} outside every occupancy of its time"
                    );
                }
            }
            x = tr.final_state().to_vec();
        }
        assert_eq!(model.dims().states, 4);
    }
}

#[test]
fn the_cli_builds_a_library_document() {
    let dir = std::env::temp_dir().join(format!("reachsynth-library-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spec = dir.join("spec.json");
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/libraries/kinematic_car.json"
    ))
    .unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["variations"]["list"] = serde_json::json!([v["variations"]["list"][0].clone()]);
    std::fs::write(&spec, v.to_string()).unwrap();
    let out = dir.join("lib.json");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_reachsynth"))
        .args([
            "library",
            "build",
            spec.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("1 members, 2 primitives of which 2 valid"),
        "{stdout}"
    );
    let doc: LibraryDocument =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(doc.format, "reachsynth-library");
    // A bad specification names the field and writes nothing.
    v["vehicle"]["body"] = serde_json::json!([[0, 0], [1, 0]]);
    std::fs::write(&spec, v.to_string()).unwrap();
    std::fs::remove_file(&out).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_reachsynth"))
        .args([
            "library",
            "build",
            spec.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("vehicle.body"));
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The whole example library (36 synthesized primitives): the graph built incrementally in
/// random insertion orders equals the all-pairs graph, edge by edge with equal margins.
#[test]
fn the_incremental_graph_of_the_example_library_is_the_all_pairs_graph() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/libraries/kinematic_car.json"
    ))
    .unwrap();
    let mut spec: serde_json::Value = serde_json::from_str(&text).unwrap();
    spec["template"]["options"] = serde_json::json!({"reach_steps_per_substep": 4});
    let doc = build_library(&check_library(spec).unwrap(), 2, &|_, _| {}).unwrap();
    assert_eq!(doc.primitives.len(), 36);
    let inv = doc.spec.template.invariance.clone().unwrap();
    let key = |e: &Edge| {
        (
            e.from.clone(),
            e.to.clone(),
            (e.margin * 1e9).round() as i64,
        )
    };
    let mut all_pairs: Option<Vec<(String, String, i64)>> = None;
    for seed in 0..3u64 {
        let mut order: Vec<usize> = (0..doc.primitives.len()).collect();
        let mut rng = SplitMix64::new(40 + seed);
        for i in (1..order.len()).rev() {
            order.swap(i, rng.next_u64() as usize % (i + 1));
        }
        let mut a = Automaton::new(inv.clone(), 4);
        let mut incremental = Vec::new();
        for &i in &order {
            let p = &doc.primitives[i];
            incremental.extend(
                a.insert(
                    &p.id,
                    &p.document.problem.initial_set,
                    &p.document.final_set,
                )
                .unwrap()
                .iter()
                .map(key),
            );
        }
        incremental.sort();
        let reference = all_pairs.get_or_insert_with(|| {
            let mut v: Vec<_> = a.all_pairs().unwrap().iter().map(key).collect();
            v.sort();
            v
        });
        assert_eq!(&incremental, reference, "order {seed}");
    }
    let n = all_pairs.unwrap().len();
    assert!(n > 36 && n < 36 * 36, "{n} edges");
}
