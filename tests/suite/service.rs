//! `reachsynth serve` against a real process on an ephemeral port with a temporary database:
//! round trip, cancellation, restart recovery after `kill -9`, bad input.
#![cfg(feature = "service")]

use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::support::server;
use server::{Server, example, temp_dir};

#[test]
fn round_trip_submit_poll_fetch_control_sets() {
    let dir = temp_dir("roundtrip");
    let server = Server::start(&dir, 1);
    assert_eq!(server.get("/healthz").0, 200);
    let mut problem = example("vanderpol_pgsc1.json");
    problem["name"] = json!("vdp");
    problem["tags"] = json!(["demo", "vdp"]);
    let (code, job) = server.post("/v1/jobs", &problem);
    assert_eq!(code, 202, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    assert_eq!(job["status"], "queued");
    let job = server.wait_for(
        &id,
        |s| s == "succeeded" || s == "failed",
        Duration::from_secs(120),
    );
    assert_eq!(job["status"], "succeeded", "{job}");
    // Finished: the progress says so, with every step done.
    assert_eq!(job["progress"]["phase"], "done", "{job}");
    assert_eq!(job["progress"]["step"], job["progress"]["steps"], "{job}");
    assert!(job["progress"]["steps"].as_u64().unwrap() >= 1, "{job}");
    // The submitted problem comes back without the job's own keys.
    let mut submitted = problem.clone();
    for k in ["name", "tags"] {
        submitted.as_object_mut().unwrap().remove(k);
    }
    assert_eq!(job["problem"], submitted, "{job}");
    let pid = job["primitive_id"].as_str().unwrap();
    let (code, prim) = server.get(&format!("/v1/primitives/{pid}"));
    assert_eq!(code, 200);
    assert_eq!(prim["model"], "vanderpol");
    assert_eq!(prim["algorithm"], "pgsc");
    assert_eq!(prim["name"], "vdp");
    assert!(prim["valid"].as_bool().unwrap());
    let doc: reachsynth::synth::problem::ControllerDocument =
        serde_json::from_value(prim["document"].clone()).unwrap();
    assert!(!doc.time_interval_sets.is_empty());
    assert!((doc.metrics.csize - prim["csize"].as_f64().unwrap()).abs() < 1e-12);
    // The planner's first query: primitives whose initial set contains a state.
    let (_, list) = server.get("/v1/primitives?contains_state=1.4,2.4&tag=vdp");
    assert_eq!(list["primitives"].as_array().unwrap().len(), 1);
    let (_, list) = server.get("/v1/primitives?contains_state=5,5");
    assert!(list["primitives"].as_array().unwrap().is_empty());
    // Batch control equals the library law.
    let (code, answers) = server.post(
        &format!("/v1/primitives/{pid}/control"),
        &json!([{"t": 0.3, "x_step": [1.5, 2.2]}, {"t": 7.0, "x_step": [1.5, 2.2]}]),
    );
    assert_eq!(code, 200);
    let u = doc.control(0.3, &[1.5, 2.2], None).unwrap();
    assert!((answers[0]["u"][0].as_f64().unwrap() - u[0]).abs() < 1e-12);
    // The certificate: x_step in feedback step 0's parallelotope ⟨(1.4, 2.4), 0.6·I⟩, so the
    // margin is 1 − ‖(0.1, −0.2)/0.6‖∞ = 2/3.
    assert_eq!(answers[0]["in_verified_set"], true);
    assert_eq!(answers[0]["step"], 0);
    assert!(
        (answers[0]["margin"].as_f64().unwrap() - 2.0 / 3.0).abs() < 1e-9,
        "{answers}"
    );
    assert_eq!(answers[1]["error"]["field"], "t", "{answers}");
    assert!(answers[1].get("u").is_none());
    // Outside the certificate: an error naming the field, never an input (U = [−2, 2]). The
    // last is a state in X̄(0) but not in the verified set of step 1, where t = 0.9 lies.
    for (request, field) in [
        (json!({"t": 0.1, "x_step": [100.0, 100.0]}), "x_step"),
        (json!({"t": 0.1, "x_step": [1e308, 2.4]}), "x_step"),
        (json!({"t": 0.1, "x_step": [1.4]}), "x_step"),
        (json!({"t": -0.5, "x_step": [1.4, 2.4]}), "t"),
        (json!({"t": "0.1", "x_step": [1.4, 2.4]}), "t"),
        (json!({"t": 0.1, "x_step": [1.4, 2.4], "y": 1}), "y"),
        (json!({"t": 0.9, "x_step": [1.4, 2.4]}), "x_step"),
    ] {
        let (code, e) = server.post(&format!("/v1/primitives/{pid}/control"), &request);
        assert_eq!(code, 422, "{request}: {e}");
        assert_eq!(e["error"]["field"], field, "{request}: {e}");
        let (code, batch) =
            server.post(&format!("/v1/primitives/{pid}/control"), &json!([request]));
        assert_eq!(code, 200);
        assert_eq!(batch[0]["error"]["field"], field, "{request}: {batch}");
    }
    // Reachable sets in a window, projected.
    let (code, sets) = server.get(&format!(
        "/v1/primitives/{pid}/reachable-sets?from=0.2&to=0.3&dims=1"
    ));
    assert_eq!(code, 200);
    let sets = sets["time_interval_sets"].as_array().unwrap();
    assert!(!sets.is_empty());
    for s in sets {
        let t = s["t"].as_array().unwrap();
        assert!(t[1].as_f64().unwrap() >= 0.2 - 1e-12 && t[0].as_f64().unwrap() <= 0.3 + 1e-12);
        assert_eq!(s["set"]["center"].as_array().unwrap().len(), 1);
    }
    let (code, err) = server.get(&format!("/v1/primitives/{pid}/reachable-sets?dims=7"));
    assert_eq!(code, 400);
    assert_eq!(err["error"]["field"], "dims");
    let (code, metrics) = server.get("/metrics");
    assert_eq!(code, 200);
    let metrics = metrics.as_str().unwrap();
    assert!(metrics.contains("reachsynth_jobs{status=\"succeeded\"} 1"));
    assert!(
        metrics.contains("reachsynth_job_duration_seconds_count{status=\"succeeded\"} 1"),
        "{metrics}"
    );
    assert!(metrics.contains(
        "reachsynth_request_duration_seconds_count{route=\"/v1/primitives/{id}/control\",method=\"POST\"} 1"
    ));
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

fn reach_example(name: &str) -> Value {
    let path = format!("{}/examples/reach/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// A `"kind": "reach"` job: its stored result equals the library's run of the same problem,
/// windows and projections select and project its sets, and a long one can be cancelled with
/// progress reported while it runs.
#[test]
fn reach_jobs_round_trip_and_cancel() {
    let dir = temp_dir("reach");
    let server = Server::start(&dir, 1);
    let problem = reach_example("vanderpol_lin.json");
    let mut body = problem.clone();
    body["kind"] = json!("reach");
    body["name"] = json!("vdp reach");
    let (code, job) = server.post("/v1/jobs", &body);
    assert_eq!(code, 202, "{job}");
    assert_eq!(job["kind"], "reach");
    let id = job["id"].as_str().unwrap().to_string();
    let job = server.wait_for(
        &id,
        |s| s == "succeeded" || s == "failed",
        Duration::from_secs(60),
    );
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["progress"]["phase"], "done", "{job}");
    assert_eq!(job["progress"]["step"], job["progress"]["steps"], "{job}");
    assert_eq!(job["links"]["result"], format!("/v1/jobs/{id}/result"));
    assert!(job["primitive_id"].is_null());
    let (code, result) = server.get(&format!("/v1/jobs/{id}/result"));
    assert_eq!(code, 200, "{result}");
    let p: reachsynth::reach::ReachProblem = serde_json::from_value(problem).unwrap();
    let local = reachsynth::reach::reach(&p).unwrap();
    assert_eq!(result["stats"]["steps"], 100);
    assert_eq!(
        result["options"],
        serde_json::to_value(local.options).unwrap()
    );
    let served: Vec<reachsynth::reach::TimedSet> =
        serde_json::from_value(result["time_interval_sets"].clone()).unwrap();
    assert_eq!(served, local.time_interval_sets);
    let served: Vec<reachsynth::reach::TimedSet> =
        serde_json::from_value(result["time_point_sets"].clone()).unwrap();
    assert_eq!(served, local.time_point_sets);
    // A window [0.5, 0.52] meets the interval sets 49..=52 and the point sets at 0.5, 0.51, 0.52.
    let (code, w) = server.get(&format!("/v1/jobs/{id}/result?from=0.5&to=0.52&dims=1"));
    assert_eq!(code, 200, "{w}");
    let ti = w["time_interval_sets"].as_array().unwrap();
    assert_eq!(ti.len(), 4, "{w}");
    assert_eq!(w["time_point_sets"].as_array().unwrap().len(), 3, "{w}");
    let hull = local.time_interval_sets[50].interval_hull.clone();
    let reachsynth::sets::Set::Interval(hull) = hull else {
        panic!("box hulls")
    };
    assert_eq!(ti[1]["set"]["center"].as_array().unwrap().len(), 1);
    assert!((ti[1]["interval_hull"]["lower"][0].as_f64().unwrap() - hull.lower()[1]).abs() < 1e-9);
    assert!((ti[1]["interval_hull"]["upper"][0].as_f64().unwrap() - hull.upper()[1]).abs() < 1e-9);
    // Request ids: the client's is echoed, otherwise a fresh one is made.
    let head = server.head("/healthz", "X-Request-Id: trace-42\r\n");
    assert!(head.contains("x-request-id: trace-42"), "{head}");
    let head = server.head("/healthz", "");
    assert!(head.contains("x-request-id: r-"), "{head}");
    let (code, e) = server.get(&format!("/v1/jobs/{id}/result?dims=2"));
    assert_eq!(code, 400);
    assert_eq!(e["error"]["field"], "dims");
    // The result's plot: one shape per time-interval set of the window, and clear refusals.
    let plot = |query: &str| {
        let a = server
            .raw(
                format!(
                    "GET /v1/jobs/{id}/result/plot?{query} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
                )
                .as_bytes(),
            )
            .unwrap();
        (a.status, a.head, a.body)
    };
    let interval_paths = |svg: &str| {
        let layer = svg
            .split("data-layer=\"time-interval-sets\"")
            .nth(1)
            .expect("a time-interval layer");
        layer.split("</g>").next().unwrap().matches("<path").count()
    };
    let (code, head, svg) = plot("dims=0,1");
    assert_eq!(code, 200, "{svg}");
    assert!(head.contains("content-type: image/svg+xml"), "{head}");
    assert_eq!(interval_paths(&svg), 100);
    let (code, _, svg) = plot("over_time=1&from=0.5&to=0.52");
    assert_eq!(code, 200, "{svg}");
    assert_eq!(interval_paths(&svg), 4);
    for (query, status, field) in [
        ("dims=0,2", 400, "dims"),
        ("dims=0,1&over_time=0", 400, "dims"),
        ("input=0", 400, "input"),
        ("dims=0,1&from=x", 400, "from"),
        ("from=5&to=6", 422, ""),
    ] {
        let (code, _, body) = plot(query);
        assert_eq!(code, status, "{query}: {body}");
        let e: Value = serde_json::from_str(&body).unwrap();
        if !field.is_empty() {
            assert_eq!(e["error"]["field"], field, "{query}: {e}");
        }
    }
    // An unknown job is 404 whatever the query says.
    let (code, e) = server.get("/v1/jobs/j-none/result/plot?dims=0,0&over_time=0");
    assert_eq!(code, 404, "{e}");
    // A long run (10⁵ steps): progress while running, then cancelled; no result.
    let mut long = body.clone();
    long["options"]["time_step"] = json!(1e-5);
    // Order 2: the result's estimated size stays under the per-job cap.
    long["options"]["zonotope_order"] = json!(2);
    let (code, job) = server.post("/v1/jobs", &long);
    assert_eq!(code, 202, "{job}");
    let long_id = job["id"].as_str().unwrap().to_string();
    let start = Instant::now();
    let job = loop {
        let (_, j) = server.get(&format!("/v1/jobs/{long_id}"));
        if j["progress"]["phase"] == "reach" && j["progress"]["step"].as_u64().unwrap() > 0 {
            break j;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no progress: {j}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(job["progress"]["steps"], 100_000, "{job}");
    let (code, j) = server.request("DELETE", &format!("/v1/jobs/{long_id}"), None);
    assert_eq!(code, 202, "{j}");
    assert_eq!(j["status"], "cancelling", "{j}");
    let j = server.wait_for(
        &long_id,
        |s| s != "running" && s != "cancelling",
        Duration::from_secs(30),
    );
    assert_eq!(j["status"], "cancelled", "{j}");
    // Ended: a second DELETE is a conflict.
    let (code, e) = server.request("DELETE", &format!("/v1/jobs/{long_id}"), None);
    assert_eq!(code, 409, "{e}");
    assert!(
        e["error"]["message"]
            .as_str()
            .unwrap()
            .contains("cancelled"),
        "{e}"
    );
    let (code, e) = server.get(&format!("/v1/jobs/{long_id}/result"));
    assert_eq!(code, 409, "{e}");
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// An iPGSC job runs through the service; its primitive keeps the trust-region history.
#[test]
fn ipgsc_jobs_store_their_trust_region_history() {
    let dir = temp_dir("ipgsc");
    let server = Server::start(&dir, 1);
    let (code, job) = server.post("/v1/jobs", &example("vanderpol_ipgsc2.json"));
    assert_eq!(code, 202, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let job = server.wait_for(
        &id,
        |s| s == "succeeded" || s == "failed",
        Duration::from_secs(120),
    );
    assert_eq!(job["status"], "succeeded", "{job}");
    let (_, prim) = server.get(&format!(
        "/v1/primitives/{}",
        job["primitive_id"].as_str().unwrap()
    ));
    assert_eq!(prim["algorithm"], "ipgsc");
    assert!(prim["valid"].as_bool().unwrap());
    let history = prim["document"]["metrics"]["trust_region"]
        .as_array()
        .unwrap();
    assert_eq!(history.len(), 2);
    assert!(!history[0]["iterations"].as_array().unwrap().is_empty());
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A ROC job runs through the service; its primitive answers `control` with the continuous
/// law (u_ff + K(x − x_ff), so a deviation from x_ff moves u by K times it) and keeps the
/// weight search's history.
#[test]
fn roc_jobs_serve_the_continuous_law() {
    let doc = continuous_law_job(
        "roc",
        json!({"reach_steps_per_substep": 10,
               "feedback_weights": {"max_evaluations": 3, "r_initial": [10.0]}}),
    );
    assert!(
        !doc["metrics"]["feedback_weights"]
            .as_array()
            .unwrap()
            .is_empty()
    );
}

#[test]
fn iproc_jobs_serve_the_continuous_law() {
    let doc = continuous_law_job(
        "iproc",
        json!({"reach_steps_per_substep": 10, "iproc": {"max_iterations": 2}}),
    );
    let h = &doc["metrics"]["feedback_trust_region"];
    let iterations = h["iterations"].as_array().unwrap();
    assert!(!iterations.is_empty() && iterations.len() <= 2, "{h}");
    for key in [
        "cost_before",
        "gamma",
        "eta",
        "next_gamma",
        "next_eta",
        "outcome",
    ] {
        assert!(!iterations[0][key].is_null(), "{key}: {h}");
    }
    // The template's Ū scaling is in the document.
    assert_eq!(doc["controller"]["input_scaling"]["center"], json!([1.0]));
}

/// A two-tanks job of a continuous-feedback algorithm through the service: it succeeds, is
/// stored valid, and `control` answers `u_ff + K(x − x_ff)` (a deviation moves u by K·d) and
/// names `x` when it is missing. Returns the stored document.
fn continuous_law_job(algorithm: &str, options: Value) -> Value {
    let dir = temp_dir(algorithm);
    let server = Server::start(&dir, 1);
    let mut p = example(&format!("tanks2_{algorithm}.json"));
    p["options"] = options;
    let (code, job) = server.post("/v1/jobs", &p);
    assert_eq!(code, 202, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let job = server.wait_for(
        &id,
        |s| s == "succeeded" || s == "failed",
        Duration::from_secs(120),
    );
    assert_eq!(job["status"], "succeeded", "{job}");
    let prim_id = job["primitive_id"].as_str().unwrap().to_string();
    let (_, prim) = server.get(&format!("/v1/primitives/{prim_id}"));
    assert_eq!(prim["algorithm"], algorithm);
    assert!(prim["valid"].as_bool().unwrap());
    let doc = prim["document"].clone();
    let k = doc["controller"]["continuous_feedback"]["gains"][1][0].clone();
    let (k1, k2) = (k[0].as_f64().unwrap(), k[1].as_f64().unwrap());
    let x_step = json!([9.5, 10.5]);
    let (code, answers) = server.post(
        &format!("/v1/primitives/{prim_id}/control"),
        &json!([
            {"t": 80.0, "x_step": x_step, "x": [10.0, 10.0]},
            // A state near x_ff inside the verified set of t = 80 (factor norm ≈ 0.3).
            {"t": 80.0, "x_step": x_step, "x": [10.02, 9.96]},
            {"t": 80.0, "x_step": x_step}
        ]),
    );
    assert_eq!(code, 200, "{answers}");
    let u0 = answers[0]["u"][0].as_f64().unwrap();
    let u1 = answers[1]["u"][0]
        .as_f64()
        .unwrap_or_else(|| panic!("{answers}"));
    let want = u0 + k1 * 0.02 + k2 * -0.04;
    assert!((u1 - want).abs() < 1e-9, "{u1} vs {want}");
    assert_eq!(answers[2]["error"]["field"], "x", "{answers}");
    assert_eq!(answers[0]["in_verified_set"], true, "{answers}");
    assert!(answers[0]["x_margin"].as_f64().unwrap() >= 0.0, "{answers}");
    // A current state outside the verified set of its time gets no input: (10.1, 9.8) lies
    // at factor norm ≈ 1.5 of the set at t = 80.
    let (code, e) = server.post(
        &format!("/v1/primitives/{prim_id}/control"),
        &json!({"t": 80.0, "x_step": x_step, "x": [10.1, 9.8]}),
    );
    assert_eq!(code, 422, "{e}");
    assert_eq!(e["error"]["field"], "x", "{e}");
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
    doc
}

#[test]
fn bad_input_gets_field_naming_errors_and_stores_nothing() {
    let dir = temp_dir("bad");
    let server = Server::start(&dir, 1);
    let good = example("vanderpol_gsc.json");
    let (code, e) = server.request("POST", "/v1/jobs", Some("{not json"));
    assert_eq!(code, 400);
    assert_eq!(e["error"]["field"], "body");
    let cases: Vec<(Value, &str)> = vec![
        (
            {
                let mut p = good.clone();
                p["bogus"] = json!(1);
                p
            },
            "bogus",
        ),
        (
            {
                let mut p = good.clone();
                p["target"] = json!([1.0]);
                p
            },
            "target",
        ),
        (
            {
                let mut p = good.clone();
                p["steps"] = json!(5000);
                p
            },
            "steps",
        ),
        (
            {
                let mut p = good.clone();
                p["options"] = json!({"horizon": 0});
                p
            },
            "options.horizon",
        ),
        (
            {
                let mut p = good.clone();
                p["priority"] = json!("high");
                p
            },
            "priority",
        ),
        (
            {
                let mut p = good.clone();
                p["tags"] = json!([1, 2]);
                p
            },
            "tags",
        ),
        (
            {
                let mut p = good.clone();
                p.as_object_mut().unwrap().remove("input_set");
                p
            },
            "input_set",
        ),
        (json!([1, 2]), "body"),
        (
            {
                let mut p = good.clone();
                p["kind"] = json!("simulate");
                p
            },
            "kind",
        ),
    ];
    let reach = {
        let mut p = reach_example("vanderpol_lin.json");
        p["kind"] = json!("reach");
        p
    };
    let reach_cases: Vec<(Value, &str)> = vec![
        (
            json!({"kind": "reach", "model": "vanderpol"}),
            "initial_set",
        ),
        (
            {
                let mut p = reach.clone();
                p["initial_set"] = json!({"type": "interval", "lower": [0], "upper": [1]});
                p
            },
            "initial_set",
        ),
        (
            {
                let mut p = reach.clone();
                p["options"]["time_step"] = json!(1e-7);
                p
            },
            "options.time_step",
        ),
        (
            {
                let mut p = reach.clone();
                p["options"]["zonotope_order"] = json!(0);
                p
            },
            "options.zonotope_order",
        ),
        (
            {
                let mut p = reach.clone();
                p["options"]["steps"] = json!(3);
                p
            },
            "options.steps",
        ),
        (
            {
                let mut p = reach.clone();
                p["time_horizon"] = json!(-1.0);
                p
            },
            "time_horizon",
        ),
        (
            {
                let mut p = reach.clone();
                p["model"] = json!("no_such_model");
                p
            },
            "model",
        ),
    ];
    let cases: Vec<(Value, &str)> = cases.into_iter().chain(reach_cases).collect();
    for (body, field) in cases {
        let (code, e) = server.post("/v1/jobs", &body);
        assert!((400..500).contains(&code), "{field}: {code} {e}");
        assert_eq!(e["error"]["field"], field, "{e}");
    }
    let huge = format!("{{\"pad\": \"{}\"}}", "x".repeat(5 << 20));
    // 413, or the connection closed by the server before the body was sent.
    match server.try_request("POST", "/v1/jobs", Some(&huge)) {
        Ok((code, _)) => assert_eq!(code, 413),
        Err(e) => assert!(
            matches!(
                e.kind(),
                std::io::ErrorKind::BrokenPipe | std::io::ErrorKind::ConnectionReset
            ),
            "{e}"
        ),
    }
    let (code, e) = server.get("/v1/jobs?status=bogus");
    assert_eq!(code, 400);
    assert_eq!(e["error"]["field"], "status");
    assert_eq!(server.get("/v1/jobs/j-nothing").0, 404);
    let (_, jobs) = server.get("/v1/jobs");
    assert!(jobs["jobs"].as_array().unwrap().is_empty(), "{jobs}");
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cancelling_queued_and_running_jobs() {
    let dir = temp_dir("cancel");
    let server = Server::start(&dir, 1);
    let long = example("bicycle_pgsc1.json");
    let (_, first) = server.post("/v1/jobs", &long);
    let first = first["id"].as_str().unwrap().to_string();
    server.wait_for(&first, |s| s == "running", Duration::from_secs(30));
    let (_, second) = server.post("/v1/jobs", &long);
    let second = second["id"].as_str().unwrap().to_string();
    // Queued behind the running one (one worker): cancelled before it starts.
    let (code, j) = server.request("DELETE", &format!("/v1/jobs/{second}"), None);
    assert_eq!(code, 200);
    assert_eq!(j["status"], "cancelled");
    // The running one stops at its next check point.
    let (code, j) = server.request("DELETE", &format!("/v1/jobs/{first}"), None);
    assert_eq!(code, 202, "{j}");
    assert_eq!(j["status"], "cancelling", "{j}");
    let j = server.wait_for(
        &first,
        |s| s != "running" && s != "cancelling",
        Duration::from_secs(60),
    );
    assert_eq!(j["status"], "cancelled", "{j}");
    assert!(j["primitive_id"].is_null());
    let j = server.get(&format!("/v1/jobs/{second}")).1;
    assert_eq!(j["status"], "cancelled");
    assert!(j["started_at"].is_null(), "{j}");
    // The job keeps the problem it was submitted with.
    assert_eq!(j["problem"], long, "{j}");
    let (code, e) = server.request("DELETE", &format!("/v1/jobs/{second}"), None);
    assert_eq!(code, 409, "{e}");
    let (_, prims) = server.get("/v1/primitives");
    assert!(prims["primitives"].as_array().unwrap().is_empty());
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_job_survives_kill_9_of_the_service() {
    let dir = temp_dir("restart");
    let mut server = Server::start(&dir, 1);
    let (_, job) = server.post("/v1/jobs", &example("bicycle_pgsc1.json"));
    let id = job["id"].as_str().unwrap().to_string();
    server.wait_for(&id, |s| s == "running", Duration::from_secs(30));
    server.child.kill().unwrap(); // SIGKILL
    server.child.wait().unwrap();
    drop(server);
    let server = Server::start(&dir, 1);
    let job = server.wait_for(
        &id,
        |s| s == "succeeded" || s == "failed",
        Duration::from_secs(300),
    );
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["attempts"], 2);
    let (code, _) = server.get(&format!(
        "/v1/primitives/{}",
        job["primitive_id"].as_str().unwrap()
    ));
    assert_eq!(code, 200);
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Three kinematic-car primitives (straight, left, right at 10 m/s) chain in every order under
/// the declared translation/rotation invariance; a 5 m/s primitive (speed is not a symmetry)
/// follows none of them and only itself.
#[test]
fn successors_of_car_primitives_follow_the_invariance() {
    let dir = temp_dir("successors");
    let server = Server::start(&dir, 1);
    let car = |v: f64, turn: f64, name: &str| {
        let (x, y) = if turn == 0.0 {
            (v, 0.0)
        } else {
            (v * turn.sin() / turn, v * (1.0 - turn.cos()) / turn)
        };
        json!({
            "model": "kinematic_car",
            "initial_set": {"type": "interval", "lower": [v - 0.4, -0.08, -0.5, -0.5],
                                                "upper": [v + 0.4, 0.08, 0.5, 0.5]},
            "input_set": {"type": "interval", "lower": [-9.81, -0.8], "upper": [9.81, 0.8]},
            "target": [v, turn, x, y],
            "time_horizon": 1.0, "steps": 2, "substeps": 4,
            "algorithm": "gsc",
            "invariance": {"translation": [2, 3], "rotation": {"angle": 1, "position": [2, 3]}},
            "name": name,
        })
    };
    let mut ids = Vec::new();
    for (v, turn, name) in [
        (10.0, 0.0, "straight"),
        (10.0, 0.3, "left"),
        (10.0, -0.3, "right"),
        (5.0, 0.0, "slow"),
    ] {
        let (code, job) = server.post("/v1/jobs", &car(v, turn, name));
        assert_eq!(code, 202, "{job}");
        ids.push(job["id"].as_str().unwrap().to_string());
    }
    let mut prims = Vec::new();
    for id in &ids {
        let job = server.wait_for(
            id,
            |s| s == "succeeded" || s == "failed",
            Duration::from_secs(300),
        );
        assert_eq!(job["status"], "succeeded", "{job}");
        prims.push(job["primitive_id"].as_str().unwrap().to_string());
    }
    let successors = |p: &str| -> Vec<String> {
        let (code, v) = server.get(&format!("/v1/primitives/{p}/successors"));
        assert_eq!(code, 200, "{v}");
        let mut ids: Vec<String> = v["successors"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["id"].as_str().unwrap().to_string())
            .collect();
        ids.sort();
        ids
    };
    let mut fast: Vec<String> = prims[..3].to_vec();
    fast.sort();
    for p in &prims[..3] {
        assert_eq!(successors(p), fast, "successors of {p}");
        // Cached answer is the same.
        assert_eq!(successors(p), fast);
    }
    assert_eq!(successors(&prims[3]), vec![prims[3].clone()]);
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The committed `api/openapi.json` is the generated document, the server serves it, and every
/// documented route is routed (no fallback 404, no 405).
#[test]
fn openapi_document_is_current_and_lists_the_served_routes() {
    let generated = reachsynth::service::api::openapi()
        .to_pretty_json()
        .unwrap();
    let committed =
        std::fs::read_to_string(format!("{}/api/openapi.json", env!("CARGO_MANIFEST_DIR")))
            .unwrap();
    // Not assert_eq!: the documents are long, the first differing line says enough.
    let first_difference = committed
        .lines()
        .zip(generated.lines())
        .position(|(a, b)| a != b);
    assert!(
        committed.trim_end() == generated.trim_end(),
        "api/openapi.json is stale at line {first_difference:?}: run `reachsynth openapi > api/openapi.json`"
    );
    let dir = temp_dir("openapi");
    let server = Server::start(&dir, 1);
    let (code, served) = server.get("/v1/openapi.json");
    assert_eq!(code, 200);
    let doc: Value = serde_json::from_str(&generated).unwrap();
    assert_eq!(served, doc);
    let paths = doc["paths"].as_object().unwrap();
    assert!(paths.len() >= 9);
    for (path, ops) in paths {
        for method in ops.as_object().unwrap().keys() {
            let concrete = path.replace("{id}", "x-unknown");
            let body = (method == "post").then_some("{}");
            let (code, answer) = server.request(&method.to_uppercase(), &concrete, body);
            assert_ne!(code, 405, "{method} {path}");
            let fallback = answer["error"]["message"]
                .as_str()
                .is_some_and(|m| m.contains("no such route"));
            assert!(!fallback, "{method} {path} is documented but not routed");
        }
    }
    let (code, answer) = server.get("/v1/nothing-here");
    assert_eq!(code, 404);
    assert!(
        answer["error"]["message"]
            .as_str()
            .unwrap()
            .contains("no such route")
    );
    let (code, _) = server.get("/docs/");
    assert_eq!(code, 200);
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A job over the wall-time limit is stopped and fails saying so.
#[test]
fn the_wall_time_limit_stops_a_job() {
    let dir = temp_dir("limit");
    let server = Server::start_with(&dir, 1, &[("REACHSYNTH_JOB_TIME_LIMIT_SECONDS", "0.3")]);
    let (_, job) = server.post("/v1/jobs", &example("bicycle_pgsc1.json"));
    let id = job["id"].as_str().unwrap().to_string();
    let job = server.wait_for(
        &id,
        |s| s != "queued" && s != "running",
        Duration::from_secs(60),
    );
    assert_eq!(job["status"], "failed", "{job}");
    assert!(
        job["error"].as_str().unwrap().contains("wall-time limit"),
        "{job}"
    );
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 29's first repro: a point initial set (one measured state) used to panic the worker
/// and stall the queue. Now it succeeds, the primitive is valid, the law answers at that state
/// and the next job runs; `/healthz` reports the worker alive.
#[test]
fn a_point_initial_set_is_an_ordinary_job() {
    let dir = temp_dir("point");
    let server = Server::start(&dir, 1);
    let mut point = example("vanderpol_gsc.json");
    point["initial_set"] = json!({"type": "interval", "lower": [1.4, 2.4], "upper": [1.4, 2.4]});
    let mut flat = example("vanderpol_gsc.json");
    flat["initial_set"] =
        json!({"type": "zonotope", "center": [1.4, 2.4], "generators": [[0.6, 0.0]]});
    let ids: Vec<String> = [point, flat]
        .iter()
        .map(|p| {
            let (code, job) = server.post("/v1/jobs", p);
            assert_eq!(code, 202, "{job}");
            job["id"].as_str().unwrap().to_string()
        })
        .collect();
    for id in &ids {
        let job = server.wait_for(
            id,
            |s| s != "queued" && s != "running",
            Duration::from_secs(120),
        );
        assert_eq!(job["status"], "succeeded", "{job}");
        assert_eq!(job["attempts"], 1);
    }
    let (_, job) = server.get(&format!("/v1/jobs/{}", ids[0]));
    let pid = job["primitive_id"].as_str().unwrap();
    let (code, a) = server.post(
        &format!("/v1/primitives/{pid}/control"),
        &json!({"t": 0.0, "x_step": [1.4, 2.4]}),
    );
    assert_eq!(code, 200, "{a}");
    let u = a["u"][0].as_f64().unwrap();
    assert!((-2.0..=2.0).contains(&u), "{a}");
    assert!((a["margin"].as_f64().unwrap() - 1.0).abs() < 1e-9, "{a}");
    let (_, list) = server.get("/v1/primitives?contains_state=1.4,2.4");
    assert_eq!(list["primitives"].as_array().unwrap().len(), 2, "{list}");
    let (code, h) = server.get("/healthz");
    assert_eq!(code, 200);
    assert_eq!(h["status"], "ok");
    assert_eq!(
        (
            h["workers"].as_u64(),
            h["alive"].as_u64(),
            h["busy"].as_u64()
        ),
        (Some(1), Some(1), Some(0)),
        "{h}"
    );
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A controller that misses its final set is never a primitive: the job fails with the checks
/// and their margins, nothing is listed or served; listing filters and their 400s.
#[test]
fn unverified_controllers_are_never_served() {
    let dir = temp_dir("invalid");
    let server = Server::start(&dir, 1);
    let mut p = example("vanderpol_gsc.json");
    let t = p["target"].clone();
    p["final_set"] = json!({"type": "interval", "lower": t, "upper": t});
    let (_, job) = server.post("/v1/jobs", &p);
    let id = job["id"].as_str().unwrap().to_string();
    let job = server.wait_for(
        &id,
        |s| s != "queued" && s != "running",
        Duration::from_secs(120),
    );
    assert_eq!(job["status"], "failed", "{job}");
    assert!(job["primitive_id"].is_null());
    let error = job["error"].as_str().unwrap();
    assert!(
        error.contains("failed its checks") && error.contains("final set is missed by"),
        "{error}"
    );
    assert_eq!(job["checks"]["valid"], false, "{job}");
    assert!(
        job["checks"]["final_set"]["margin"].as_f64().unwrap() < 0.0,
        "{job}"
    );
    for q in ["", "?valid=false", "?valid=any", "?contains_state=1.4,2.4"] {
        let (code, list) = server.get(&format!("/v1/primitives{q}"));
        assert_eq!(code, 200);
        assert!(
            list["primitives"].as_array().unwrap().is_empty(),
            "{q}: {list}"
        );
    }
    // A valid one, then the filters.
    let (_, job) = server.post("/v1/jobs", &example("vanderpol_gsc.json"));
    let id = job["id"].as_str().unwrap().to_string();
    let job = server.wait_for(
        &id,
        |s| s != "queued" && s != "running",
        Duration::from_secs(120),
    );
    assert_eq!(job["status"], "succeeded", "{job}");
    let count = |q: &str| {
        let (code, list) = server.get(&format!("/v1/primitives?{q}"));
        assert_eq!(code, 200, "{q}: {list}");
        list["primitives"].as_array().unwrap().len()
    };
    assert_eq!(count("algorithm=gsc"), 1);
    assert_eq!(count("algorithm=pgsc"), 0);
    assert_eq!(count("csize_min=1.0&csize_max=1.3"), 1); // csize 1.2063
    assert_eq!(count("csize_max=1.0"), 0);
    assert_eq!(count("created_after=2000-01-01"), 1);
    assert_eq!(count("created_before=2000-01-01T00:00:00Z"), 0);
    assert_eq!(count("valid=false"), 0);
    for (q, field) in [
        ("bogus=1", "bogus"),
        ("valid=maybe", "valid"),
        ("algorithm=bogus", "algorithm"),
        ("model=bogus", "model"),
        ("csize_min=abc", "csize_min"),
        ("created_after=yesterday", "created_after"),
        ("contains_state=1,x", "contains_state"),
        ("limit=0", "limit"),
    ] {
        let (code, e) = server.get(&format!("/v1/primitives?{q}"));
        assert_eq!(code, 400, "{q}: {e}");
        assert_eq!(e["error"]["field"], field, "{q}: {e}");
    }
    // An empty range is an empty answer, not an error.
    let (code, empty) = server.get("/v1/primitives?csize_min=2&csize_max=1&valid=any");
    assert_eq!(code, 200, "{empty}");
    assert!(
        empty["primitives"].as_array().unwrap().is_empty(),
        "{empty}"
    );
    let (code, e) = server.get("/v1/jobs?stat=queued");
    assert_eq!(
        (code, e["error"]["field"].as_str()),
        (400, Some("stat")),
        "{e}"
    );
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

fn refuses_restore_while_in_use(dir: &std::path::Path) {
    let backup = dir.with_extension("backup.db");
    let _ = std::fs::remove_file(&backup);
    let out = Command::new(env!("CARGO_BIN_EXE_reachsynth"))
        .arg("backup")
        .arg(&backup)
        .arg("--data-dir")
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new(env!("CARGO_BIN_EXE_reachsynth"))
        .arg("restore")
        .arg(&backup)
        .arg("--data-dir")
        .arg(dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&dir.display().to_string()) && stderr.contains("in use"),
        "{stderr}"
    );
    let _ = std::fs::remove_file(&backup);
}

/// A data directory in use cannot be restored over; a graceful stop (SIGTERM) hands the
/// running job back without counting the attempt, and the restarted service runs it with its
/// first `started_at`.
#[test]
fn a_used_data_directory_is_not_restored_over_and_graceful_restarts_keep_attempts() {
    let dir = temp_dir("owner");
    let mut server = Server::start(&dir, 1);
    // `restore` into the directory of a running service refuses, naming it (SQLite only:
    // backup and restore copy the SQLite file).
    if !crate::support::server::postgres_mode() {
        refuses_restore_while_in_use(&dir);
    }
    // A long reachability run (10⁵ steps), stopped gracefully three times while it runs.
    let mut long = reach_example("vanderpol_lin.json");
    long["kind"] = json!("reach");
    long["options"]["time_step"] = json!(1e-5);
    long["options"]["zonotope_order"] = json!(2);
    let (_, job) = server.post("/v1/jobs", &long);
    let id = job["id"].as_str().unwrap().to_string();
    let running = server.wait_for(&id, |s| s == "running", Duration::from_secs(30));
    let started_at = running["started_at"].clone();
    assert!(started_at.is_string(), "{running}");
    for _ in 0..3 {
        let pid = server.child.id().to_string();
        assert!(
            Command::new("kill")
                .args(["-TERM", &pid])
                .status()
                .unwrap()
                .success()
        );
        assert!(server.child.wait().unwrap().success());
        drop(server);
        server = Server::start(&dir, 1);
        let job = server.wait_for(&id, |s| s == "running", Duration::from_secs(30));
        assert_eq!(job["attempts"], 1, "{job}");
        assert_eq!(job["started_at"], started_at, "{job}");
    }
    let (code, _) = server.request("DELETE", &format!("/v1/jobs/{id}"), None);
    assert_eq!(code, 202);
    let job = server.wait_for(
        &id,
        |s| s != "running" && s != "cancelling",
        Duration::from_secs(30),
    );
    assert_eq!(job["status"], "cancelled", "{job}");
    assert_eq!(job["attempts"], 1, "{job}");
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `reachsynth backup` copies the database of a running service; `reachsynth restore` puts it
/// in place elsewhere (keeping what was there), and a service started on it serves the same
/// jobs and primitives. A database deleted under its write-ahead log is refused by name.
#[test]
fn backup_of_a_running_service_restores_into_a_working_one() {
    let dir = temp_dir("backup");
    if let Some(url) = crate::support::server::database_url_for(&dir) {
        // Backups copy the SQLite file; a PostgreSQL store is refused with the tool to use.
        let out = Command::new(env!("CARGO_BIN_EXE_reachsynth"))
            .arg("backup")
            .arg(dir.with_extension("db"))
            .env("REACHSYNTH_DATABASE_URL", &url)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains("pg_dump"),
            "{stderr}"
        );
        return;
    }
    let server = Server::start(&dir, 1);
    let (_, job) = server.post("/v1/jobs", &example("vanderpol_gsc.json"));
    let id = job["id"].as_str().unwrap().to_string();
    let job = server.wait_for(
        &id,
        |s| s == "succeeded" || s == "failed",
        Duration::from_secs(120),
    );
    assert_eq!(job["status"], "succeeded", "{job}");
    let pid = job["primitive_id"].as_str().unwrap().to_string();
    let (_, original) = server.get(&format!("/v1/primitives/{pid}"));
    let backup = dir.with_extension("backup.db");
    let _ = std::fs::remove_file(&backup);
    let run = |args: &[&std::ffi::OsStr]| {
        let out = Command::new(env!("CARGO_BIN_EXE_reachsynth"))
            .args(args)
            .output()
            .unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stdout).to_string(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    let (ok, out, err) = run(&[
        "backup".as_ref(),
        backup.as_os_str(),
        "--data-dir".as_ref(),
        dir.as_os_str(),
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("1 jobs, 1 primitives") && out.contains("integrity ok"),
        "{out}"
    );
    // A second backup to the same file is refused, naming it.
    let (ok, _, err) = run(&[
        "backup".as_ref(),
        backup.as_os_str(),
        "--data-dir".as_ref(),
        dir.as_os_str(),
    ]);
    assert!(!ok && err.contains(&backup.display().to_string()), "{err}");
    // Restoring into the running service's directory is refused (it owns the directory).
    let (ok, _, err) = run(&[
        "restore".as_ref(),
        backup.as_os_str(),
        "--data-dir".as_ref(),
        dir.as_os_str(),
    ]);
    assert!(!ok && err.contains("in use"), "{err}");
    drop(server);
    // Into a directory with another database: that one is kept beside it.
    let target = temp_dir("restored");
    let other = Server::start(&target, 1);
    drop(other);
    let (ok, out, err) = run(&[
        "restore".as_ref(),
        backup.as_os_str(),
        "--data-dir".as_ref(),
        target.as_os_str(),
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("1 jobs, 1 primitives"), "{out}");
    let kept = std::fs::read_dir(&target)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("reachsynth.db.before-restore-")
        })
        .count();
    assert!(kept >= 1, "the replaced database was not kept");
    let restored = Server::start(&target, 1);
    let (code, prim) = restored.get(&format!("/v1/primitives/{pid}"));
    assert_eq!(code, 200, "{prim}");
    assert_eq!(prim, original);
    let (_, j) = restored.get(&format!("/v1/jobs/{id}"));
    assert_eq!(j["status"], "succeeded");
    drop(restored);
    // A database deleted while its write-ahead log lives on is not silently replaced by an
    // empty one.
    let db = target.join("reachsynth.db");
    std::fs::write(target.join("reachsynth.db-wal"), b"unsaved changes").unwrap();
    std::fs::remove_file(&db).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_reachsynth"))
        .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
        .arg(&target)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("write-ahead log") && stderr.contains(&db.display().to_string()),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&target);
    let _ = std::fs::remove_file(&backup);
}

/// `Idempotency-Key` makes a repeated submission return the first job; DELETE removes
/// primitives, reachability results and ended jobs with what they produced.
#[test]
fn idempotent_submissions_and_deletion() {
    let dir = temp_dir("delete");
    let server = Server::start(&dir, 1);
    let submit = |body: &Value, key: &str| -> (u16, Value, String) {
        let text = body.to_string();
        let answer = server
            .raw(
                format!(
                    "POST /v1/jobs HTTP/1.1\r\nHost: t\r\nContent-Type: application/json\r\n\
                     Idempotency-Key: {key}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{text}",
                    text.len()
                )
                .as_bytes(),
            )
            .unwrap();
        (
            answer.status,
            serde_json::from_str(&answer.body).unwrap(),
            answer.head,
        )
    };
    let problem = example("vanderpol_gsc.json");
    let (code, first, head) = submit(&problem, "order-42");
    assert_eq!(code, 202, "{first}");
    let id = first["id"].as_str().unwrap().to_string();
    assert!(head.contains(&format!("location: /v1/jobs/{id}")), "{head}");
    // The same request again: the first job, not a second one.
    let (code, again, _) = submit(&problem, "order-42");
    assert_eq!(code, 200, "{again}");
    assert_eq!(again["id"], id.as_str());
    // The same key with another request is refused; a new key is a new job.
    let mut other = problem.clone();
    other["time_horizon"] = json!(0.9);
    let (code, e, _) = submit(&other, "order-42");
    assert_eq!(code, 422, "{e}");
    assert_eq!(e["error"]["field"], "Idempotency-Key");
    assert!(e["error"]["message"].as_str().unwrap().contains(&id), "{e}");
    let (code, e, _) = submit(&problem, "a key with spaces");
    assert_eq!(code, 400, "{e}");
    assert_eq!(e["error"]["field"], "Idempotency-Key");
    let (_, jobs) = server.get("/v1/jobs");
    assert_eq!(jobs["jobs"].as_array().unwrap().len(), 1, "{jobs}");
    let job = server.wait_for(
        &id,
        |s| s == "succeeded" || s == "failed",
        Duration::from_secs(120),
    );
    let pid = job["primitive_id"].as_str().unwrap().to_string();
    let x0 = "contains_state=1.4,2.4";
    let (_, found) = server.get(&format!("/v1/primitives?{x0}"));
    assert_eq!(found["primitives"][0]["id"], pid.as_str(), "{found}");
    // Deleting the primitive: gone from every route, its job stays.
    let (code, d) = server.request("DELETE", &format!("/v1/primitives/{pid}"), None);
    assert_eq!(code, 200, "{d}");
    assert_eq!(d["deleted"]["primitive"], pid.as_str());
    assert!(d["deleted"]["reachable_sets"].as_u64().unwrap() > 0, "{d}");
    for path in [
        format!("/v1/primitives/{pid}"),
        format!("/v1/primitives/{pid}/reachable-sets"),
        format!("/v1/primitives/{pid}/successors"),
    ] {
        assert_eq!(server.get(&path).0, 404, "{path}");
    }
    let (code, _) = server.post(
        &format!("/v1/primitives/{pid}/control"),
        &json!({"t": 0, "x_step": [1.4, 2.4]}),
    );
    assert_eq!(code, 404);
    let (_, found) = server.get(&format!("/v1/primitives?{x0}"));
    assert!(
        found["primitives"].as_array().unwrap().is_empty(),
        "{found}"
    );
    assert_eq!(
        server
            .request("DELETE", &format!("/v1/primitives/{pid}"), None)
            .0,
        404
    );
    assert_eq!(server.get(&format!("/v1/jobs/{id}")).0, 200);
    // A reachability job: its result is deleted, then the job itself.
    let mut reach = reach_example("vanderpol_lin.json");
    reach["kind"] = json!("reach");
    let (_, rjob) = server.post("/v1/jobs", &reach);
    let rid = rjob["id"].as_str().unwrap().to_string();
    server.wait_for(&rid, |s| s == "succeeded", Duration::from_secs(60));
    assert_eq!(server.get(&format!("/v1/jobs/{rid}/result")).0, 200);
    let (code, d) = server.request("DELETE", &format!("/v1/jobs/{rid}/result"), None);
    assert_eq!(code, 200, "{d}");
    assert_eq!(server.get(&format!("/v1/jobs/{rid}/result")).0, 409);
    assert_eq!(
        server
            .request("DELETE", &format!("/v1/jobs/{rid}/result"), None)
            .0,
        404
    );
    let (code, e) = server.request("DELETE", &format!("/v1/jobs/{rid}?purge=maybe"), None);
    assert_eq!((code, e["error"]["field"].clone()), (400, json!("purge")));
    for job in [&rid, &id] {
        let (code, d) = server.request("DELETE", &format!("/v1/jobs/{job}?purge=true"), None);
        assert_eq!(code, 200, "{d}");
        assert_eq!(d["deleted"]["job"], job.as_str());
        assert_eq!(server.get(&format!("/v1/jobs/{job}")).0, 404);
    }
    let (_, jobs) = server.get("/v1/jobs");
    assert!(jobs["jobs"].as_array().unwrap().is_empty(), "{jobs}");
    let (_, metrics) = server.request("GET", "/metrics", None);
    let metrics = metrics.as_str().unwrap().to_string();
    assert!(metrics.contains("reachsynth_primitives 0"), "{metrics}");
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Peak and resident memory of the service (Linux `/proc`), in MiB.
#[cfg(target_os = "linux")]
fn memory_mib(pid: u32) -> (f64, f64) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let field = |name: &str| -> f64 {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
            .unwrap()
            / 1024.0
    };
    (field("VmHWM:"), field("VmRSS:"))
}

/// A 100,000-step reachability job whose result fits the cap runs in bounded memory, gives
/// its memory back when it ends, and its 200,001 sets download as a stream (three downloads
/// at once) without the service building them in memory. The run of the same size at
/// the default order peaked at 3.7 GB and kept it; that one is now refused at submission.
#[cfg(target_os = "linux")]
#[test]
fn a_long_reach_job_runs_and_downloads_in_bounded_memory() {
    let dir = temp_dir("memory");
    let server = Server::start(&dir, 1);
    let pid = server.child.id();
    let mut long = reach_example("vanderpol_lin.json");
    long["kind"] = json!("reach");
    long["options"]["time_step"] = json!(1e-5);
    let (code, e) = server.post("/v1/jobs", &long);
    assert_eq!(
        (code, e["error"]["field"].clone()),
        (422, json!("options.time_step")),
        "{e}"
    );
    long["options"]["zonotope_order"] = json!(2);
    let (code, job) = server.post("/v1/jobs", &long);
    assert_eq!(code, 202, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let job = server.wait_for(
        &id,
        |s| s == "succeeded" || s == "failed",
        Duration::from_secs(600),
    );
    assert_eq!(job["status"], "succeeded", "{job}");
    let (peak, resident) = memory_mib(pid);
    assert!(peak < 1024.0, "peak {peak:.0} MiB");
    assert!(resident < 400.0, "resident after the job {resident:.0} MiB");
    let downloads: Vec<_> = (0..3)
        .map(|_| {
            let addr = server.addr.clone();
            let id = id.clone();
            std::thread::spawn(move || {
                use std::io::{Read, Write};
                let mut s = std::net::TcpStream::connect(&addr).unwrap();
                write!(
                    s,
                    "GET /v1/jobs/{id}/result HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n"
                )
                .unwrap();
                let mut bytes = Vec::new();
                s.read_to_end(&mut bytes).unwrap();
                bytes.len()
            })
        })
        .collect();
    let sizes: Vec<usize> = downloads.into_iter().map(|d| d.join().unwrap()).collect();
    assert!(sizes.iter().all(|&n| n > 50 << 20), "{sizes:?}");
    let (_, resident) = memory_mib(pid);
    assert!(
        resident < 400.0,
        "resident after three downloads of {} MiB: {resident:.0} MiB",
        sizes[0] >> 20
    );
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}
