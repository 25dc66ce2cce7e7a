//! Planning through the service (api/planner.md) against a real `reachsynth serve`: the
//! take-over library imported, `POST /v1/plan` against the offline planner, stored plans,
//! execution in the world frame, and bad requests.
#![cfg(feature = "service")]

use serde_json::{Value, json};

use crate::support::server;
use reachsynth::planner::library::{build_library, check_library};
use reachsynth::planner::plan::{PlanStatus, PlanningLibrary, parse_request, solve};
use server::{Server, temp_dir};

fn takeover_request() -> Value {
    serde_json::from_str(include_str!(
        "../../examples/automaton/takeover_request.json"
    ))
    .unwrap()
}

#[test]
fn plans_through_the_service_match_the_offline_planner() {
    let spec: Value = serde_json::from_str(include_str!(
        "../../examples/automaton/takeover_library.json"
    ))
    .unwrap();
    let offline = build_library(&check_library(spec).unwrap(), 2, &|_, _| {}).unwrap();
    let dir = temp_dir("plan-service");
    let server = Server::start_with(&dir, 1, &[("REACHSYNTH_MAX_BODY_BYTES", "268435456")]);
    let (code, lib) = server.post(
        "/v1/libraries/import",
        &serde_json::to_value(&offline).unwrap(),
    );
    assert_eq!(code, 201, "{lib}");
    let library = lib["id"].as_str().unwrap().to_string();

    // The offline answer over the same document.
    let planning = PlanningLibrary::from_document(&offline).unwrap();
    let expected = solve(&planning, &parse_request(takeover_request()).unwrap()).unwrap();
    assert_eq!(expected.status, PlanStatus::Found);

    let mut req = takeover_request();
    req["library"] = json!(library);
    let (code, plan) = server.post("/v1/plan", &req);
    assert_eq!(code, 200, "{plan}");
    let answer = &plan["answer"];
    assert_eq!(answer["status"], "found");
    assert_eq!(answer["verification"]["verified"], true);
    assert_eq!(
        answer["steps"].as_array().unwrap().len(),
        expected.steps.len()
    );
    assert!((answer["duration"].as_f64().unwrap() - expected.duration.unwrap()).abs() < 1e-9);
    // The same placements (primitive ids differ: the import gives new ones).
    for (a, b) in answer["steps"]
        .as_array()
        .unwrap()
        .iter()
        .zip(&expected.steps)
    {
        let t: Vec<f64> = a["transform"]["translation"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        for (x, y) in t.iter().zip(&b.transform.translation) {
            assert!(
                (x - y).abs() < 1e-9,
                "{t:?} vs {:?}",
                b.transform.translation
            );
        }
        assert_eq!(a["transform"]["mirror"], b.transform.mirror);
    }

    // Stored with its request.
    let id = plan["id"].as_str().unwrap().to_string();
    let (code, stored) = server.get(&format!("/v1/plans/{id}"));
    assert_eq!(code, 200, "{stored}");
    assert_eq!(stored["request"]["library"], json!(library));
    assert_eq!(stored["answer"]["steps"], answer["steps"]);
    assert_eq!(stored["status"], "found");

    // Execution at the start state, and refusals by field.
    let (code, u) = server.post(
        &format!("/v1/plans/{id}/control"),
        &json!({"t": 0.1, "x_step": [12.0, 0.0, 0.0, 0.0]}),
    );
    assert_eq!(code, 200, "{u}");
    assert_eq!(u["plan_step"], 0);
    assert_eq!(u["in_verified_set"], true);
    let (code, e) = server.post(
        &format!("/v1/plans/{id}/control"),
        &json!({"t": 0.1, "x_step": [12.0, 0.0, 0.0, 9.0]}),
    );
    assert_eq!((code, e["error"]["field"].as_str()), (422, Some("x_step")));
    // Mid-plan, in the world frame: the start of step 2 at its moved initial centre.
    let s2 = &answer["steps"][2];
    let c: Vec<f64> = s2["initial_set"]["center"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let (code, batch) = server.post(
        &format!("/v1/plans/{id}/control"),
        &json!([{"t": s2["start_time"], "x_step": c}, {"t": -5.0, "x_step": c}]),
    );
    assert_eq!(code, 200, "{batch}");
    assert_eq!(batch[0]["plan_step"], 2);
    assert!(batch[0]["margin"].as_f64().unwrap() > 0.5, "{batch}");
    assert_eq!(batch[1]["error"]["field"], "t");

    // No plan: answered and stored with the reason.
    let mut blocked = req.clone();
    blocked["start"] = json!({"state": [30.0, 0.0, 0.0, 0.0]});
    let (code, none) = server.post("/v1/plan", &blocked);
    assert_eq!(code, 200, "{none}");
    assert_eq!(none["answer"]["status"], "no_plan");
    assert_eq!(none["answer"]["reason"], "start_not_covered");
    let nid = none["id"].as_str().unwrap();
    let (code, e) = server.post(
        &format!("/v1/plans/{nid}/control"),
        &json!({"t": 0.1, "x_step": [12.0, 0.0, 0.0, 0.0]}),
    );
    assert_eq!(code, 409, "{e}");

    // Bad requests.
    let (code, e) = server.post("/v1/plan", &takeover_request());
    assert_eq!((code, e["error"]["field"].as_str()), (422, Some("library")));
    let mut unknown = req.clone();
    unknown["library"] = json!("l-nope");
    assert_eq!(server.post("/v1/plan", &unknown).0, 404);
    let mut bad = req.clone();
    bad["goal"]["states"] = json!([7]);
    let (code, e) = server.post("/v1/plan", &bad);
    assert_eq!(
        (code, e["error"]["field"].as_str()),
        (422, Some("goal.states[0]"))
    );
    assert_eq!(server.get("/v1/plans/p-nope").0, 404);

    // A CommonRoad scenario as a string: the same take-over.
    let (code, cr) = server.post(
        "/v1/plan",
        &json!({"library": library, "scenario": {
            "xml": include_str!("../../examples/automaton/scenarios/takeover.xml"),
            "velocity_state": 0}}),
    );
    assert_eq!(code, 200, "{cr}");
    assert_eq!(cr["answer"]["status"], "found");
    assert_eq!(cr["answer"]["verification"]["verified"], true);
    let (code, e) = server.post(
        "/v1/plan",
        &json!({"library": library, "scenario": {"xml": "<commonRoad>", "velocity_state": 0}}),
    );
    assert_eq!(
        (code, e["error"]["field"].as_str()),
        (422, Some("scenario.xml"))
    );
    assert!(
        e["error"]["message"].as_str().unwrap().contains("line"),
        "{e}"
    );

    // The library deleted: stored plans stay readable, but are no longer executed.
    assert_eq!(
        server
            .request("DELETE", &format!("/v1/libraries/{library}"), None)
            .0,
        200
    );
    assert_eq!(server.get(&format!("/v1/plans/{id}")).0, 200);
    let (code, e) = server.post(
        &format!("/v1/plans/{id}/control"),
        &json!({"t": 0.1, "x_step": [12.0, 0.0, 0.0, 0.0]}),
    );
    assert_eq!(code, 409, "{e}");
}
