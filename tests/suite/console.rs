//! The web console in a real browser (headless Chromium through ChromeDriver) against a real
//! server holding jobs, a primitive, a reachability result, a library and a plan: every page
//! renders without script errors, the primitive's and the reachability result's plots have one
//! shape per time-interval set, a running iPROC job's progress and trust-region chart update
//! while it runs, the library graph has its nodes and edges, the plan's time slider changes the
//! emphasised occupancies and the drawn obstacles. With `REACHSYNTH_TEST_SCREENSHOTS=DIR` the pages
//! are also saved as PNG screenshots (docs/pictures.sh).
#![cfg(feature = "service")]

use std::time::Duration;

use serde_json::{Value, json};

use crate::support::browser::{self, Browser};
use crate::support::server::{Server, temp_dir};
use reachsynth::planner::library::{build_library, check_library};

fn vanderpol_job() -> Value {
    json!({
        "name": "vanderpol-small",
        "model": "vanderpol",
        "initial_set": {"type": "zonotope", "center": [1.4, 2.4], "generators": [[0.2, 0], [0, 0.2]]},
        "input_set": {"type": "interval", "lower": [-2], "upper": [2]},
        "target": [2.6, 0.6],
        "time_horizon": 0.5,
        "steps": 2,
        "substeps": 4,
        "algorithm": "gsc"
    })
}

fn screenshot(b: &Browser, name: &str) {
    if let Some(dir) = std::env::var_os("REACHSYNTH_TEST_SCREENSHOTS") {
        let path = std::path::Path::new(&dir).join(format!("{name}.png"));
        std::fs::write(&path, b.screenshot()).unwrap();
    }
}

#[test]
fn the_console_shows_jobs_primitives_libraries_and_plans_in_chromium() {
    if !browser::available() {
        return;
    }
    let dir = temp_dir("console");
    let server = Server::start_with(&dir, 2, &[("REACHSYNTH_MAX_BODY_BYTES", "268435456")]);
    let minute = Duration::from_secs(60);

    // A finished synthesis job and its primitive.
    let (code, job) = server.post("/v1/jobs", &vanderpol_job());
    assert_eq!(code, 202, "{job}");
    let job_id = job["id"].as_str().unwrap().to_string();
    let done = server.wait_for(&job_id, |s| s == "succeeded", minute);
    let primitive = done["primitive_id"].as_str().unwrap().to_string();
    let (_, doc) = server.get(&format!("/v1/primitives/{primitive}"));
    let sets = doc["document"]["time_interval_sets"]
        .as_array()
        .unwrap()
        .len();

    // An iPGSC job: its page shows the trust-region history.
    let ipgsc: Value = serde_json::from_str(include_str!(
        "../../examples/problems/vanderpol_ipgsc2.json"
    ))
    .unwrap();
    let (code, job) = server.post("/v1/jobs", &ipgsc);
    assert_eq!(code, 202, "{job}");
    let ipgsc_id = job["id"].as_str().unwrap().to_string();
    let ipgsc_done = server.wait_for(&ipgsc_id, |s| s == "succeeded", minute);
    let (_, ipgsc_doc) = server.get(&format!(
        "/v1/primitives/{}",
        ipgsc_done["primitive_id"].as_str().unwrap()
    ));
    let tr = ipgsc_doc["document"]["metrics"]["trust_region"]
        .as_array()
        .unwrap()
        .clone();

    // A reachability job.
    let mut reach: Value =
        serde_json::from_str(include_str!("../../examples/reach/vanderpol_lin.json")).unwrap();
    reach["kind"] = json!("reach");
    let (code, job) = server.post("/v1/jobs", &reach);
    assert_eq!(code, 202, "{job}");
    let reach_id = job["id"].as_str().unwrap().to_string();
    server.wait_for(&reach_id, |s| s == "succeeded", minute);
    let (_, result) = server.get(&format!("/v1/jobs/{reach_id}/result"));
    let reach_sets = result["time_interval_sets"].as_array().unwrap().len();

    // The take-over library and a plan over it.
    let spec: Value = serde_json::from_str(include_str!(
        "../../examples/automaton/takeover_library.json"
    ))
    .unwrap();
    let offline = build_library(&check_library(spec).unwrap(), 2, &|_, _| {}).unwrap();
    let (code, lib) = server.post(
        "/v1/libraries/import",
        &serde_json::to_value(&offline).unwrap(),
    );
    assert_eq!(code, 201, "{lib}");
    let library = lib["id"].as_str().unwrap().to_string();
    let (_, graph) = server.get(&format!("/v1/libraries/{library}/graph"));
    let mut req: Value = serde_json::from_str(include_str!(
        "../../examples/automaton/takeover_request.json"
    ))
    .unwrap();
    req["library"] = json!(library);
    let (code, plan) = server.post("/v1/plan", &req);
    assert_eq!(code, 200, "{plan}");
    let plan_id = plan["id"].as_str().unwrap().to_string();
    let end = plan["answer"]["end_time"].as_f64().unwrap();

    // A long iPROC job that reports progress and trust-region iterations while the browser
    // watches.
    let mut slow: Value = serde_json::from_str(include_str!(
        "../../examples/problems/kinematic_car_iproc.json"
    ))
    .unwrap();
    slow["name"] = json!("car-iproc");
    let (code, running) = server.post("/v1/jobs", &slow);
    assert_eq!(code, 202, "{running}");
    let slow_id = running["id"].as_str().unwrap().to_string();
    server.wait_for(&slow_id, |s| s == "running", minute);

    let b = Browser::start();
    let base = format!("http://{}/", server.addr);
    let ready = "return document.body.dataset.ready !== undefined;";

    // The job list: both jobs, live.
    b.open(&format!("{base}#/jobs"));
    b.wait(ready, minute);
    b.wait(
        "return document.querySelectorAll('tr[data-job]').length >= 2;",
        minute,
    );
    let status = b.eval(
        "return document.querySelector(`tr[data-job='${arguments[0]}'] .status`).textContent;",
        json!([job_id]),
    );
    assert_eq!(status, "succeeded");
    screenshot(&b, "console_jobs");

    // The iPGSC job's page: one trust-region chart per feedback step, one marker per
    // verified candidate, green when accepted.
    b.open(&format!("{base}#/jobs/{ipgsc_id}"));
    b.wait(
        "return document.querySelectorAll('svg.trust-region').length > 0;",
        minute,
    );
    let charts = b.eval(
        "return [...document.querySelectorAll('svg.trust-region')].map(s => \
           [s.querySelectorAll('circle.accepted').length, s.querySelectorAll('circle.rejected').length]);",
        json!([]),
    );
    let expected: Vec<[usize; 2]> = tr
        .iter()
        .map(|step| {
            let its = step["iterations"].as_array().unwrap();
            let verified = |acc: bool| {
                its.iter()
                    .filter(|i| i["cost_after"].is_number() && i["accepted"] == acc)
                    .count()
            };
            [verified(true), verified(false)]
        })
        .collect();
    let shown: Vec<[usize; 2]> = serde_json::from_value(charts).unwrap();
    let with_iterations: Vec<[usize; 2]> = expected
        .iter()
        .zip(&tr)
        .filter(|(_, step)| !step["iterations"].as_array().unwrap().is_empty())
        .map(|(e, _)| *e)
        .collect();
    assert_eq!(shown, with_iterations);
    screenshot(&b, "console_trust_region");

    // The running job's page: its progress text changes while it runs.
    b.open(&format!("{base}#/jobs/{slow_id}"));
    let first = b.wait(
        "const p = document.querySelector('#job-progress .progress-text'); return p && p.textContent || null;",
        minute,
    );
    let later = b.wait(
        &format!(
            "const p = document.querySelector('#job-progress .progress-text'); \
             return p && p.textContent !== {first} ? p.textContent : null;"
        ),
        minute,
    );
    assert_ne!(first, later);
    // Its trust-region chart grows while it runs: markers for the verified candidates reported
    // so far, never more than the job's stored history holds.
    let live_markers = "const s = document.querySelector('#job-extra svg.trust-region'); \
         return s && s.textContent.includes('(running)') \
           ? s.querySelectorAll('circle.accepted, circle.rejected').length : null;";
    let one = b.wait(
        &format!("const n = (() => {{ {live_markers} }})(); return n >= 1 ? n : null;"),
        2 * minute,
    );
    let more = b.wait(
        &format!("const n = (() => {{ {live_markers} }})(); return n > {one} ? n : null;"),
        2 * minute,
    );
    let (_, j) = server.get(&format!("/v1/jobs/{slow_id}"));
    let stored = j["progress"]["trust_region_history"]["feedback"]
        .as_array()
        .map_or(0, |its| {
            its.iter().filter(|i| i["cost_after"].is_number()).count()
        });
    assert!(
        more.as_u64().unwrap() as usize <= stored,
        "{more} markers, {stored} verified iterations stored"
    );
    // The job list leaves the history out.
    let (_, list) = server.get("/v1/jobs");
    let listed = list["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["id"] == slow_id.as_str())
        .unwrap();
    assert!(listed["progress"].is_object(), "{listed}");
    assert!(
        listed["progress"].get("trust_region_history").is_none(),
        "{listed}"
    );
    screenshot(&b, "console_job");

    // The reachability job: its sets drawn, one path per time-interval set.
    b.open(&format!("{base}#/jobs/{reach_id}"));
    b.wait(
        "return document.querySelector('#reach-plot svg') !== null;",
        minute,
    );
    let paths = b.eval(
        "return document.querySelectorAll('#reach-plot [data-layer=\"time-interval-sets\"] path').length;",
        json!([]),
    );
    assert_eq!(paths, json!(reach_sets));
    // A window redraws with only its sets: [0.5, 0.52] meets 4 of them.
    b.eval(
        "document.getElementById('reach-view').value = 'over_time'; \
         document.getElementById('reach-from').value = '0.5'; \
         document.getElementById('reach-to').value = '0.52'; \
         document.getElementById('reach-plot').innerHTML = ''; \
         document.getElementById('reach-draw').click();",
        json!([]),
    );
    let paths = b.wait(
        "const s = document.querySelector('#reach-plot svg'); \
         return s ? s.querySelectorAll('[data-layer=\"time-interval-sets\"] path').length : null;",
        minute,
    );
    assert_eq!(paths, json!(4));
    screenshot(&b, "console_reach");

    // The primitive: checks with margins, one path per time-interval set, 10 sampled runs.
    b.open(&format!("{base}#/primitives/{primitive}"));
    b.wait(
        "return document.querySelector('#primitive-plot svg') !== null;",
        minute,
    );
    let paths = b.eval(
        "return document.querySelectorAll('#primitive-plot [data-layer=\"time-interval-sets\"] path').length;",
        json!([]),
    );
    assert_eq!(paths, json!(sets));
    let runs = b.eval(
        "return document.querySelectorAll('#primitive-plot [data-layer=\"samples\"] path').length;",
        json!([]),
    );
    assert_eq!(runs, json!(10));
    let margin = b.eval(
        "return document.querySelector('table.checks td.num').textContent;",
        json!([]),
    );
    assert!(!margin.as_str().unwrap().is_empty());
    // Another view redraws: x2 over time.
    b.eval(
        "document.getElementById('plot-view').value = 'over_time'; \
         document.getElementById('plot-x').value = '1'; \
         document.getElementById('primitive-plot').innerHTML = ''; \
         document.getElementById('plot-draw').click();",
        json!([]),
    );
    b.wait(
        "const s = document.querySelector('#primitive-plot svg'); return s && s.textContent.includes('time t');",
        minute,
    );
    screenshot(&b, "console_primitive");

    // The library: every node and edge of its graph.
    b.open(&format!("{base}#/libraries/{library}"));
    b.wait(
        "return document.querySelector('svg.graph') !== null;",
        minute,
    );
    let counts = b.eval(
        "return [document.querySelectorAll('svg.graph circle.node').length, \
                 document.querySelectorAll('svg.graph line.edge').length];",
        json!([]),
    );
    assert_eq!(
        counts,
        json!([
            graph["nodes"].as_array().unwrap().len(),
            graph["edges"].as_array().unwrap().len()
        ])
    );
    screenshot(&b, "console_library");

    // The plan: moving the slider changes which occupancies are emphasised and which obstacle
    // polygons are drawn; each emphasised or drawn one covers the slider's time.
    b.open(&format!("{base}#/plans/{plan_id}?t=2"));
    b.wait(
        "return document.querySelector('#plan-plot svg') !== null;",
        minute,
    );
    let at = |t: f64| -> (Vec<String>, Vec<String>) {
        let v = b.eval(
            "const s = document.getElementById('plan-slider'); s.value = String(arguments[0]); \
             s.dispatchEvent(new Event('input')); \
             const now = [...document.querySelectorAll('#plan-plot .now')].map(e => e.getAttribute('data-t')); \
             const obst = [...document.querySelectorAll('#plan-plot [data-layer=\"dynamic-obstacles\"] path')] \
               .filter(e => e.style.display !== 'none').map(e => e.getAttribute('data-t')); \
             return [now, obst, Number(s.value)];",
            json!([t]),
        );
        let t = v[2].as_f64().unwrap();
        let spans: [Vec<String>; 2] = [0, 1].map(|k| serde_json::from_value(v[k].clone()).unwrap());
        for span in spans.iter().flatten() {
            let s: Vec<f64> = span.split(' ').map(|x| x.parse().unwrap()).collect();
            assert!(s[0] <= t + 1e-9 && t <= s[1] + 1e-9, "{span} at t = {t}");
        }
        let [now, obstacles] = spans;
        (now, obstacles)
    };
    let (now_a, obst_a) = at(0.25 * end);
    let (now_b, obst_b) = at(0.75 * end);
    assert!(!now_a.is_empty() && !now_b.is_empty());
    assert!(!obst_a.is_empty() && !obst_b.is_empty());
    assert_ne!(now_a, now_b, "the slider did not move the occupancy");
    assert_ne!(obst_a, obst_b, "the slider did not move the obstacle");
    screenshot(&b, "console_plan");

    let errors = b.errors();
    assert!(errors.is_empty(), "script errors: {errors:?}");
    let (code, _) = server.request("DELETE", &format!("/v1/jobs/{slow_id}"), None);
    assert!(code == 200 || code == 202, "{code}");
}

/// `GET /` answers the console to a browser and the links to everyone else; the console's
/// files are public (they hold no data) even when tokens are required.
#[test]
fn the_console_is_served_to_browsers_and_its_files_need_no_token() {
    let dir = temp_dir("console-files");
    let server = Server::start_with(&dir, 0, &[("REACHSYNTH_AUTH", "tokens")]);
    let head = server.head("/", "Accept: text/html,application/xhtml+xml\r\n");
    assert!(head.starts_with("http/1.1 200"), "{head}");
    assert!(head.contains("content-type: text/html"), "{head}");
    assert!(head.contains("content-security-policy"), "{head}");
    let (code, links) = server.get("/");
    assert_eq!(code, 200);
    assert_eq!(links["service"], "reachsynth");
    for (path, kind) in [
        ("/console/app.js", "text/javascript"),
        ("/console/app.css", "text/css"),
    ] {
        let head = server.head(path, "");
        assert!(head.starts_with("http/1.1 200"), "{path}: {head}");
        assert!(head.contains(kind), "{path}: {head}");
    }
    // The data is not: the API still wants a token.
    assert_eq!(server.get("/v1/jobs").0, 401);
}
