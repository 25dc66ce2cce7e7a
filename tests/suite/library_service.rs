//! Libraries through the service (api/library.md, api/service.md) against a real
//! `reachsynth serve`: a small car library built by the workers, compared with the same
//! library built offline; its graph, occupancy, placements and `contains_state` answers
//! checked against independent computations; import, deletion and bad input.
#![cfg(feature = "service")]

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::support::server;
use reachsynth::planner::ConvexPolygon;
use reachsynth::planner::library::{build_library, check_library};
use server::{Server, temp_dir};

/// The example car library at 8 and 10 m/s (straight, right turns, speed changes), with
/// fewer reachability steps so that documents stay small: 8 members, 16 primitives.
fn spec() -> Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/libraries/kinematic_car.json"
    ))
    .unwrap();
    let mut spec: Value = serde_json::from_str(&text).unwrap();
    let list: Vec<Value> = spec["variations"]["list"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| {
            m[0]["value"][0].as_f64().unwrap() <= 10.0 && m[1]["value"][0].as_f64().unwrap() <= 10.0
        })
        .cloned()
        .collect();
    spec["variations"]["list"] = Value::Array(list);
    spec["template"]["options"] = json!({"reach_steps_per_substep": 4});
    spec["name"] = json!("car-small");
    spec
}

fn wait_library(server: &Server, id: &str) -> Value {
    let start = Instant::now();
    loop {
        let (code, lib) = server.get(&format!("/v1/libraries/{id}"));
        assert_eq!(code, 200, "{lib}");
        if lib["progress"].as_f64().unwrap() >= 1.0 {
            return lib;
        }
        assert!(start.elapsed() < Duration::from_secs(600), "{lib}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// An edge by its ends' (member index, is mirror) and its margin in millionths.
type EdgeKey = ((u64, bool), (u64, bool), i64);

/// (member index, is mirror) of every primitive id of a library answer.
fn member_of(lib: &Value) -> std::collections::HashMap<String, (u64, bool)> {
    let mut out = std::collections::HashMap::new();
    for m in lib["member_list"].as_array().unwrap() {
        for (k, p) in m["primitives"].as_array().unwrap().iter().enumerate() {
            out.insert(
                p.as_str().unwrap().to_string(),
                (m["index"].as_u64().unwrap(), k == 1),
            );
        }
    }
    out
}

#[test]
fn a_library_built_by_the_service_matches_the_offline_build() {
    let dir = temp_dir("library");
    let server = Server::start(&dir, 2);
    let (code, lib) = server.post("/v1/libraries", &spec());
    assert_eq!(code, 202, "{lib}");
    let id = lib["id"].as_str().unwrap().to_string();
    assert_eq!(lib["members"], 8);
    let lib = wait_library(&server, &id);
    assert_eq!(lib["counts"]["succeeded"], 8, "{lib}");
    assert_eq!(lib["primitives"], 16, "{lib}");
    let members = member_of(&lib);
    assert_eq!(members.len(), 16);

    // The graph equals the offline build's (other insertion order, same edges and margins).
    let offline = build_library(&check_library(spec()).unwrap(), 2, &|_, _| {}).unwrap();
    let offline_key = |id: &str| {
        let p = offline.primitives.iter().find(|p| p.id == id).unwrap();
        (p.member as u64, p.document.derivation.is_some())
    };
    let expected: BTreeSet<EdgeKey> = offline
        .graph
        .edges
        .iter()
        .map(|e| {
            (
                offline_key(&e.from),
                offline_key(&e.to),
                (e.margin * 1e6).round() as i64,
            )
        })
        .collect();
    let (code, graph) = server.get(&format!("/v1/libraries/{id}/graph"));
    assert_eq!(code, 200, "{graph}");
    let served: BTreeSet<EdgeKey> = graph["edges"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                members[e["from"].as_str().unwrap()],
                members[e["to"].as_str().unwrap()],
                (e["margin"].as_f64().unwrap() * 1e6).round() as i64,
            )
        })
        .collect();
    assert_eq!(served, expected);
    assert!(served.len() > 16);
    // `successors` reads the same edges.
    let first = graph["nodes"][0].as_str().unwrap();
    let (_, succ) = server.get(&format!("/v1/primitives/{first}/successors"));
    let n = graph["edges"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["from"] == first)
        .count();
    assert_eq!(succ["successors"].as_array().unwrap().len(), n);

    // Occupancy: served polygons are the offline ones; a pose moves them rigidly.
    let (p, (member, mirror)) = members.iter().find(|(_, m)| m.0 == 1 && !m.1).unwrap();
    let (code, occ) = server.get(&format!("/v1/primitives/{p}/occupancy"));
    assert_eq!(code, 200, "{occ}");
    let off = offline
        .primitives
        .iter()
        .find(|q| q.member as u64 == *member && q.document.derivation.is_some() == *mirror)
        .unwrap();
    let served: Vec<ConvexPolygon> = occ["occupancy"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| serde_json::from_value(o["polygon"].clone()).unwrap())
        .collect();
    assert_eq!(served.len(), off.occupancy.len());
    for (a, b) in served.iter().zip(&off.occupancy) {
        assert_eq!(a, &b.polygon);
    }
    let (code, moved) = server.get(&format!(
        "/v1/primitives/{p}/occupancy?from=0.5&to=0.6&pose=100,-50,1.5707963267948966"
    ));
    assert_eq!(code, 200, "{moved}");
    let window: Vec<&reachsynth::planner::Occupancy> = off
        .occupancy
        .iter()
        .filter(|o| o.t[1] >= 0.5 && o.t[0] <= 0.6)
        .collect();
    assert_eq!(moved["occupancy"].as_array().unwrap().len(), window.len());
    for (o, w) in moved["occupancy"].as_array().unwrap().iter().zip(&window) {
        let poly: ConvexPolygon = serde_json::from_value(o["polygon"].clone()).unwrap();
        for v in w.polygon.vertices() {
            // R(π/2)(x, y) + (100, −50) = (100 − y, −50 + x).
            let q = [100.0 - v[1], -50.0 + v[0]];
            assert!(poly.contains(q, 1e-9), "{q:?}");
        }
    }
    let (code, mirrored) = server.get(&format!("/v1/primitives/{p}/occupancy?mirror=true"));
    assert_eq!(code, 200, "{mirrored}");
    assert_ne!(mirrored["source"], json!(p));

    // contains_state through the index equals the exhaustive scan (valid=any takes the scan).
    let mut rng = reachsynth::rng::SplitMix64::new(9);
    let mut hits = 0;
    for _ in 0..40 {
        let x = [
            rng.uniform_in(7.4, 10.6),
            rng.uniform_in(-0.03, 0.03),
            rng.uniform_in(-0.25, 0.25),
            rng.uniform_in(-0.25, 0.25),
        ];
        let q = format!("{:.6},{:.6},{:.6},{:.6}", x[0], x[1], x[2], x[3]);
        let ids = |extra: &str| -> Vec<String> {
            let (code, v) = server.get(&format!(
                "/v1/primitives?contains_state={q}&limit=500{extra}"
            ));
            assert_eq!(code, 200, "{v}");
            v["primitives"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| p["id"].as_str().unwrap().to_string())
                .collect()
        };
        let indexed = ids("");
        assert_eq!(indexed, ids("&valid=any"), "state {q}");
        hits += indexed.len();
    }
    assert!(hits > 20, "{hits}");

    // Placements: a world state at 10 m/s anywhere, heading anywhere.
    let (code, pl) = server.get(&format!(
        "/v1/libraries/{id}/placements?state=10.1,2.0,300,-40"
    ));
    assert_eq!(code, 200, "{pl}");
    let placed: Vec<(u64, bool)> = pl["placements"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| members[p["primitive"].as_str().unwrap()])
        .collect();
    assert!(!placed.is_empty());
    for (m, _) in &placed {
        // Members 3, 4, 5 (10 m/s) and 7 (10 → 8) start at 10 m/s.
        assert!([3, 4, 5, 7].contains(m), "{placed:?}");
    }
    let off = pl["placements"][0]["placement"]["offset"]
        .as_array()
        .unwrap()
        .clone();
    assert!(
        (off[1].as_f64().unwrap() - 2.0).abs() < 1e-12,
        "heading turned onto the state's"
    );

    // Bad queries: 400/404/409 naming the parameter.
    let (code, e) = server.get(&format!("/v1/primitives/{p}/occupancy?pose=1,NaN,0"));
    assert_eq!(code, 400, "{e}");
    assert_eq!(e["error"]["field"], "pose");
    let (code, e) = server.get("/v1/libraries/l-unknown/graph");
    assert_eq!(code, 404, "{e}");
    let (code, e) = server.get(&format!("/v1/libraries/{id}/placements"));
    assert_eq!((code, e["error"]["field"].clone()), (400, json!("state")));

    // Deletion: primitives, graph and index entries go; the jobs stay.
    let (code, del) = server.request("DELETE", &format!("/v1/libraries/{id}"), None);
    assert_eq!(code, 200, "{del}");
    assert_eq!(del["deleted_primitives"].as_array().unwrap().len(), 16);
    assert_eq!(server.get(&format!("/v1/primitives/{p}")).0, 404);
    assert_eq!(server.get(&format!("/v1/libraries/{id}")).0, 404);
    let (_, v) = server.get("/v1/primitives?contains_state=10,0,0,0");
    assert_eq!(v["primitives"].as_array().unwrap().len(), 0, "{v}");
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn libraries_import_and_bad_specifications_store_nothing() {
    let dir = temp_dir("library-import");
    let server = Server::start_with(&dir, 1, &[("REACHSYNTH_MAX_BODY_BYTES", "67108864")]);
    let mut small = spec();
    small["variations"]["list"] = json!([
        small["variations"]["list"][0].clone(),
        small["variations"]["list"][3].clone()
    ]);
    let offline = build_library(&check_library(small.clone()).unwrap(), 2, &|_, _| {}).unwrap();
    let body = serde_json::to_value(&offline).unwrap();
    let (code, lib) = server.post("/v1/libraries/import", &body);
    assert_eq!(code, 201, "{lib}");
    assert_eq!(lib["source"], "imported");
    assert_eq!(lib["primitives"], 4);
    assert_eq!(lib["counts"]["succeeded"], 2);
    let id = lib["id"].as_str().unwrap();
    let (_, graph) = server.get(&format!("/v1/libraries/{id}/graph"));
    assert_eq!(
        graph["edges"].as_array().unwrap().len(),
        offline.graph.edges.len()
    );

    // A document whose primitive does not solve its member's problem is refused.
    let mut tampered = body.clone();
    tampered["primitives"][0]["document"]["problem"]["time_horizon"] = json!(2.0);
    let (code, e) = server.post("/v1/libraries/import", &tampered);
    assert_eq!(code, 422, "{e}");
    assert_eq!(e["error"]["field"], "primitives[0].document.problem");

    // Bad specifications: 422 naming the field, nothing stored.
    let cases: Vec<(Value, &str)> = vec![
        (
            {
                let mut v = small.clone();
                v["vehicle"]["body"] = json!([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]]);
                v
            },
            "vehicle.body",
        ),
        (
            {
                let mut v = small.clone();
                v["variations"]["grid"] = json!([
                    {"of": "initial_center", "states": [2], "values": (0..101).map(|i| vec![i as f64]).collect::<Vec<_>>()},
                    {"of": "initial_center", "states": [3], "values": (0..100).map(|i| vec![i as f64]).collect::<Vec<_>>()}
                ]);
                v
            },
            "variations",
        ),
        (
            {
                let mut v = small.clone();
                v["template"]["model"] = json!({"states": ["v", "psi", "sx", "sy"], "inputs": ["a", "omega"],
                "disturbances": ["w1", "w2"],
                "dynamics": ["a + w1", "omega + w2", "v*cos(psi)", "v*sin(psi) - 0.1*sy"]});
                v
            },
            "template.invariance.translation",
        ),
        (
            {
                let mut v = small.clone();
                v["variations"]["list"][0][0]["states"] = json!([9]);
                v
            },
            "variations.list[0][0].states[0]",
        ),
    ];
    for (body, field) in cases {
        let (code, e) = server.post("/v1/libraries", &body);
        assert_eq!(code, 422, "{e}");
        assert_eq!(e["error"]["field"], field, "{e}");
    }
    let (_, list) = server.get("/v1/libraries");
    assert_eq!(
        list["libraries"].as_array().unwrap().len(),
        1,
        "only the import: {list}"
    );
    let (_, jobs) = server.get("/v1/jobs?limit=500");
    assert_eq!(
        jobs["jobs"].as_array().unwrap().len(),
        2,
        "the import's member jobs only"
    );
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}
