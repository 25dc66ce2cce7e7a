//! `reachsynth synth`: the controller document, failing checks, and field-naming errors.

use std::io::Write;
use std::process::{Command, Stdio};

fn synth(input: &str) -> (i32, String, String) {
    run(&["synth", "-"], input)
}

/// A small Van der Pol problem (Tab. 5.2 set-up with a shorter horizon and smaller X(0)).
fn problem(extra: &str) -> String {
    format!(
        r#"{{
  "model": "vanderpol",
  "initial_set": {{"type": "zonotope", "center": [1.4, 2.4], "generators": [[0.2, 0], [0, 0.2]]}},
  "input_set": {{"type": "interval", "lower": [-2], "upper": [2]}},
  "target": [2.6, 0.6],
  "time_horizon": 0.5,
  "steps": 2,
  "substeps": 4,
  "algorithm": "gsc"{extra}
}}"#
    )
}

#[test]
fn document_has_controller_sets_checks_and_metrics() {
    let (code, out, err) = synth(&problem(""));
    assert_eq!(code, 0, "{err}");
    let doc: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(doc["format"], "reachsynth-controller");
    assert_eq!(doc["version"], 1);
    assert_eq!(doc["checks"]["valid"], true);
    assert!(doc["checks"]["input"]["margin"].as_f64().unwrap() >= 0.0);
    // Defaults are echoed.
    assert_eq!(doc["problem"]["options"]["horizon"], 1);
    assert_eq!(doc["problem"]["options"]["closed_loop"], "poly");
    assert_eq!(
        doc["problem"]["options"]["weights"],
        serde_json::json!([1.0])
    );
    // Controller data: 2 feedback steps of 4 substeps, P is 1 × 3.
    let steps = doc["controller"]["feedback_steps"].as_array().unwrap();
    assert_eq!(steps.len(), 2);
    let par = steps[0]["parameters"].as_array().unwrap();
    assert_eq!(par.len(), 4);
    assert_eq!(par[0].as_array().unwrap().len(), 1);
    assert_eq!(par[0][0].as_array().unwrap().len(), 3);
    // The first feedback step's parallelotope is X(0): G⁻¹ = diag(5, 5).
    let inv = &steps[0]["inverse_generators"];
    assert!((inv[0][0].as_f64().unwrap() - 5.0).abs() < 1e-12);
    // Sets in the reach format; csize consistent with the final set.
    let ti = doc["time_interval_sets"].as_array().unwrap();
    assert_eq!(ti.len(), 2 * 4 * 20);
    assert_eq!(ti[0]["set"]["type"], "zonotope");
    assert_eq!(doc["time_point_sets"].as_array().unwrap().len(), 3);
    let fin = &doc["final_set"];
    let c: Vec<f64> = serde_json::from_value(fin["center"].clone()).unwrap();
    let g: Vec<Vec<f64>> = serde_json::from_value(fin["generators"].clone()).unwrap();
    let csize =
        (c[0] - 2.6).abs() + (c[1] - 0.6).abs() + g.iter().flatten().map(|v| v.abs()).sum::<f64>();
    assert!((doc["metrics"]["csize"].as_f64().unwrap() - csize).abs() < 1e-9);
}

#[test]
fn violated_final_set_is_reported_with_its_margin_and_a_nonzero_exit() {
    // X_f = target ± 0.01: far smaller than any verified final set.
    let (code, out, err) = synth(&problem(
        r#", "final_set": {"type": "interval", "lower": [2.59, 0.59], "upper": [2.61, 0.61]}"#,
    ));
    assert_ne!(code, 0);
    assert!(err.contains("failed its checks"), "{err}");
    let doc: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(doc["checks"]["valid"], false);
    assert_eq!(doc["checks"]["final_set"]["satisfied"], false);
    assert!(doc["checks"]["final_set"]["margin"].as_f64().unwrap() < 0.0);
}

#[test]
fn malformed_problems_name_the_field() {
    for (extra, needle) in [
        (r#", "bogus": 1"#, "bogus"),
        (r#", "options": {"horizon": 0}"#, "options.horizon"),
        (
            r#", "options": {"closed_loop": "magic"}"#,
            "options.closed_loop",
        ),
        (
            r#", "options": {"controller_order": 2}"#,
            "options.controller_order",
        ),
        (
            r#", "options": {"abstraction_order": 3}"#,
            "options.abstraction_order",
        ),
        (
            r#", "options": {"param_reach_steps": 0}"#,
            "options.param_reach_steps",
        ),
        (
            r#", "state_constraints": {"type": "interval", "lower": [0], "upper": [1]}"#,
            "state_constraints",
        ),
    ] {
        let (code, _, err) = synth(&problem(extra));
        assert_ne!(code, 0, "{extra}");
        assert!(err.contains(needle), "{extra}: {err}");
    }
    let bad_target = problem("").replace("[2.6, 0.6]", "[2.6]");
    let (code, _, err) = synth(&bad_target);
    assert_ne!(code, 0);
    assert!(err.contains("target"), "{err}");
}

#[test]
fn a_job_body_is_a_problem() {
    // The body of `POST /v1/jobs` replays offline: the job's keys are ignored.
    let body =
        problem(r#", "name": "vdp", "tags": ["a", "b"], "priority": 7, "kind": "synthesis""#);
    let (code, out, err) = synth(&body);
    assert_eq!(code, 0, "{err}");
    let doc: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(doc["checks"]["valid"], true);
    assert!(doc["problem"].get("name").is_none());
    // A reachability job is not a synthesis problem: the error says which command runs it.
    let (code, _, err) = synth(&problem(r#", "kind": "reach""#));
    assert_ne!(code, 0);
    assert!(
        err.contains("kind") && err.contains("reachsynth reach"),
        "{err}"
    );
    // Duplicate keys are refused rather than resolved silently.
    let (code, _, err) = synth(&problem(r#", "steps": 3"#));
    assert_ne!(code, 0);
    assert!(err.contains("steps appears twice"), "{err}");
}

#[test]
fn the_documented_example_problem_parses() {
    let md =
        std::fs::read_to_string(format!("{}/api/problem.md", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let start = md.find("```json").unwrap() + 7;
    let end = start + md[start..].find("```").unwrap();
    let p: reachsynth::synth::problem::SynthesisProblem =
        serde_json::from_str(&md[start..end]).unwrap();
    assert_eq!(p.steps, 2);
    let dir = format!("{}/examples/problems", env!("CARGO_MANIFEST_DIR"));
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let _: reachsynth::synth::problem::SynthesisProblem =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap())
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        count += 1;
    }
    assert!(count >= 5, "{count} example problems");
}

fn run(args: &[&str], input: &str) -> (i32, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_reachsynth"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (
        out.status.code().unwrap(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[test]
fn control_streams_answers_and_verify_finds_no_violation() {
    let dir = std::env::temp_dir().join(format!("reachsynth-synth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let doc_path = dir.join("vdp.json");
    let (code, out, err) = synth(&problem(""));
    assert_eq!(code, 0, "{err}");
    std::fs::write(&doc_path, &out).unwrap();
    let doc: serde_json::Value = serde_json::from_str(&out).unwrap();
    // The law by hand for t in substep 1 of step 0 at x_step = c + G·(0.5, −0.25).
    let step = &doc["controller"]["feedback_steps"][0];
    let c: Vec<f64> = serde_json::from_value(step["center"].clone()).unwrap();
    let x_step = [c[0] + 0.2 * 0.5, c[1] - 0.2 * 0.25];
    let p: Vec<f64> = serde_json::from_value(step["parameters"][1][0].clone()).unwrap();
    let want = p[0] + p[1] * 0.5 - p[2] * 0.25;
    let request = format!(
        "{{\"t\": 0.07, \"x_step\": [{}, {}], \"x\": [0, 0]}}\n[{{\"t\": -3, \"x_step\": [0, 0]}}]\n{{\"t\": 0.1}}\n{{\"t\": 0.1, \"x_step\": [100, 100]}}\n",
        x_step[0], x_step[1]
    );
    let (code, out, err) = run(&["control", doc_path.to_str().unwrap()], &request);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4);
    assert!(
        (lines[0]["u"][0].as_f64().unwrap() - want).abs() < 1e-12,
        "{}",
        lines[0]
    );
    // β = (0.5, −0.25): margin 1 − ‖β‖∞ = 0.5.
    assert!(
        (lines[0]["margin"].as_f64().unwrap() - 0.5).abs() < 1e-9,
        "{}",
        lines[0]
    );
    assert_eq!(lines[0]["in_verified_set"], true);
    assert_eq!(lines[1][0]["error"]["field"], "t", "{}", lines[1]);
    assert_eq!(lines[2]["error"]["field"], "x_step", "{}", lines[2]);
    // Far outside X̄(0): no input (it used to answer thousands with U = [−2, 2]).
    assert_eq!(lines[3]["error"]["field"], "x_step", "{}", lines[3]);
    assert!(lines[3].get("u").is_none());
    // A document whose checks failed is not served.
    let mut invalid = doc.clone();
    invalid["checks"]["valid"] = serde_json::json!(false);
    let invalid_path = dir.join("invalid.json");
    std::fs::write(&invalid_path, invalid.to_string()).unwrap();
    let (code, _, err) = run(&["control", invalid_path.to_str().unwrap()], "");
    assert_ne!(code, 0);
    assert!(err.contains("failed its checks"), "{err}");
    // Closed-loop simulation against the verified sets.
    let (code, out, err) = run(
        &["verify", doc_path.to_str().unwrap(), "--samples", "200"],
        "",
    );
    assert_eq!(code, 0, "{out}\n{err}");
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(report["samples"], 200);
    assert!(report["worst_set_norm"].as_f64().unwrap() <= 1.0 + 1e-7);
    assert!(report["violations"].as_array().unwrap().is_empty());
    std::fs::remove_dir_all(&dir).ok();
}

/// `--progress json`: one JSON object per report on stderr, in order, from the same reports
/// the service stores (phases of the algorithm, feedback steps of `steps`); `--quiet`: nothing
/// on stderr; the document on stdout is the same either way.
#[test]
fn progress_is_reported_as_json_lines_or_not_at_all() {
    let (code, out, err) = run(&["synth", "-", "--progress", "json"], &problem(""));
    assert_eq!(code, 0, "{err}");
    let reports: Vec<serde_json::Value> = err
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect();
    assert!(reports.len() >= 3, "{err}");
    let mut last = 0.0;
    for r in &reports {
        assert_eq!(r["task"], "synth");
        assert_eq!(r["steps"], 2, "{r}");
        assert!(r["step"].as_u64().unwrap() <= 2);
        let t = r["elapsed_seconds"].as_f64().unwrap();
        assert!(t >= last);
        last = t;
        assert!(r["phase"].is_string());
    }
    assert!(reports.iter().any(|r| r["phase"] == "reference"), "{err}");
    let (code, quiet_out, quiet_err) = run(&["synth", "-", "--quiet"], &problem(""));
    assert_eq!(code, 0);
    assert_eq!(quiet_err, "");
    let strip = |s: &str| {
        let mut v: serde_json::Value = serde_json::from_str(s).unwrap();
        v["metrics"] = serde_json::Value::Null;
        v
    };
    assert_eq!(strip(&out), strip(&quiet_out));
    // Reachability reports its steps.
    let reach = include_str!("../../examples/reach/vanderpol_lin.json");
    let (code, _, err) = run(&["reach", "-", "--progress", "json"], reach);
    assert_eq!(code, 0, "{err}");
    let last: serde_json::Value = serde_json::from_str(err.lines().last().unwrap()).unwrap();
    assert_eq!(last["phase"], "reach");
    assert_eq!(last["task"], "reach");
    assert!(last["steps"].as_u64().unwrap() > 0);
}
