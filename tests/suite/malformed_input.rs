//! The malformed-input corpus (`tests/malformed/corpus.json`, format in its README) against a
//! real `reachsynth serve`: every request gets its documented status with the JSON error body
//! naming the expected field, and leaves the store as it was.
#![cfg(feature = "service")]

use std::time::Duration;

use serde_json::{Value, json};

use crate::support::server;
use server::{Server, example, temp_dir};

/// The bodies cases are derived from (`body_from.base`).
fn base(name: &str) -> Value {
    match name {
        "synthesis" => example("vanderpol_gsc.json"),
        "ipgsc" => example("vanderpol_ipgsc2.json"),
        "roc" => example("tanks2_roc.json"),
        "iproc" => example("tanks2_iproc.json"),
        "reach" => {
            let path = format!(
                "{}/examples/reach/vanderpol_lin.json",
                env!("CARGO_MANIFEST_DIR")
            );
            let mut p: Value =
                serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
            p["kind"] = json!("reach");
            p
        }
        other => panic!("unknown base {other}"),
    }
}

/// `set` replaces top-level members, except `options`, whose members it replaces one by one;
/// `remove` deletes top-level members.
fn apply_set(body: &mut Value, set: &Value) {
    for (k, v) in set.as_object().unwrap() {
        match (k.as_str(), body.get_mut(k.as_str())) {
            ("options", Some(Value::Object(options))) if v.is_object() => {
                for (ok, ov) in v.as_object().unwrap() {
                    options.insert(ok.clone(), ov.clone());
                }
            }
            _ => {
                body[k.as_str()] = v.clone();
            }
        }
    }
}

/// The request body of a case, as bytes.
fn body_of(case: &Value) -> Option<Vec<u8>> {
    if let Some(b) = case.get("body") {
        return Some(b.to_string().into_bytes());
    }
    if let Some(raw) = case.get("raw_body") {
        return Some(raw.as_str().unwrap().as_bytes().to_vec());
    }
    if let Some(hex) = case.get("raw_body_hex") {
        let hex = hex.as_str().unwrap();
        return Some(
            (0..hex.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
                .collect(),
        );
    }
    if let Some(r) = case.get("raw_body_repeat") {
        let unit = r[0].as_str().unwrap();
        return Some(unit.repeat(r[1].as_u64().unwrap() as usize).into_bytes());
    }
    if let Some(r) = case.get("body_repeat") {
        let items = vec![r[0].clone(); r[1].as_u64().unwrap() as usize];
        return Some(Value::Array(items).to_string().into_bytes());
    }
    let from = case.get("body_from")?;
    let mut body = base(from["base"].as_str().unwrap());
    if let Some(set) = from.get("set") {
        apply_set(&mut body, set);
    }
    if let Some(r) = from.get("repeat") {
        let (outer, inner) = (
            r["member"][0].as_str().unwrap(),
            r["member"][1].as_str().unwrap(),
        );
        let items = vec![r["element"].clone(); r["count"].as_u64().unwrap() as usize];
        body[outer][inner] = Value::Array(items);
    }
    for k in from
        .get("remove")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
    {
        body.as_object_mut().unwrap().remove(k.as_str().unwrap());
    }
    Some(body.to_string().into_bytes())
}

/// The request bytes of a case, with `{placeholders}` of its path filled in.
fn request_of(case: &Value, ids: &[(&str, String)]) -> Vec<u8> {
    if let Some(raw) = case.get("raw_request") {
        return raw.as_str().unwrap().as_bytes().to_vec();
    }
    let mut path = case["path"].as_str().unwrap().to_string();
    if let Some(r) = case.get("path_repeat") {
        path.push_str(
            &r[0]
                .as_str()
                .unwrap()
                .repeat(r[1].as_u64().unwrap() as usize),
        );
    }
    for (k, v) in ids {
        path = path.replace(&format!("{{{k}}}"), v);
    }
    let method = case["method"].as_str().unwrap();
    let body = body_of(case);
    let mut head = format!("{method} {path} HTTP/1.1\r\nHost: test\r\nConnection: close\r\n");
    let content_type = case
        .get("headers")
        .and_then(|h| h.get("Content-Type"))
        .and_then(Value::as_str)
        .unwrap_or("application/json");
    if let Some(b) = &body {
        head.push_str(&format!(
            "Content-Type: {content_type}\r\nContent-Length: {}\r\n",
            b.len()
        ));
    }
    for (name, value) in case
        .get("headers")
        .and_then(Value::as_object)
        .into_iter()
        .flatten()
    {
        if name != "Content-Type" {
            head.push_str(&format!("{name}: {}\r\n", value.as_str().unwrap()));
        }
    }
    head.push_str("\r\n");
    let mut out = head.into_bytes();
    if let Some(b) = body {
        out.extend(b);
    }
    out
}

/// What must not change: job and primitive counts by status, and the job list.
fn store_state(server: &Server) -> (Vec<String>, Value, Value) {
    let metrics = server.raw(b"GET /metrics HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n");
    let counts = metrics
        .unwrap()
        .body
        .lines()
        .filter(|l| l.starts_with("reachsynth_jobs{") || l.starts_with("reachsynth_primitives "))
        .map(str::to_string)
        .collect();
    let (_, jobs) = server.get("/v1/jobs?limit=500");
    let (_, primitives) = server.get("/v1/primitives?valid=any&limit=500");
    (counts, jobs, primitives)
}

#[test]
fn every_malformed_request_gets_its_documented_error_and_changes_nothing() {
    let path = format!("{}/tests/malformed/corpus.json", env!("CARGO_MANIFEST_DIR"));
    let corpus: Vec<Value> = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert!(corpus.len() >= 200, "{} cases", corpus.len());
    let dir = temp_dir("malformed");
    let server = Server::start(&dir, 1);
    // One finished job of each kind, for the routes that take ids.
    let (code, job) = server.post("/v1/jobs", &base("synthesis"));
    assert_eq!(code, 202, "{job}");
    let synth_job = job["id"].as_str().unwrap().to_string();
    let mut reach = base("reach");
    reach["options"]["time_step"] = json!(0.1);
    let (code, job) = server.post("/v1/jobs", &reach);
    assert_eq!(code, 202, "{job}");
    let reach_job = job["id"].as_str().unwrap().to_string();
    let done = |s: &str| s == "succeeded" || s == "failed";
    let synth = server.wait_for(&synth_job, done, Duration::from_secs(300));
    assert_eq!(synth["status"], "succeeded", "{synth}");
    let reach = server.wait_for(&reach_job, done, Duration::from_secs(300));
    assert_eq!(reach["status"], "succeeded", "{reach}");
    let ids = [
        ("synth_job", synth_job),
        ("reach_job", reach_job),
        (
            "primitive",
            synth["primitive_id"].as_str().unwrap().to_string(),
        ),
    ];
    let mut before = store_state(&server);
    let mut failures = Vec::new();
    for case in &corpus {
        let name = case["name"].as_str().unwrap();
        check_case(&server, case, name, &ids, &mut failures);
        let after = store_state(&server);
        if after != before {
            failures.push(format!("{name}: the store changed"));
            before = after;
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        corpus.len(),
        failures.join("\n")
    );
    let (code, health) = server.get("/healthz");
    assert_eq!(code, 200, "{health}");
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Sends one case and records what differs from its expectation.
fn check_case(
    server: &Server,
    case: &Value,
    name: &str,
    ids: &[(&str, String)],
    failures: &mut Vec<String>,
) {
    {
        let Some(answer) = server.raw(&request_of(case, ids)) else {
            failures.push(format!("{name}: no answer"));
            return;
        };
        let expected = case["status"].as_u64().unwrap() as u16;
        if answer.status != expected {
            failures.push(format!(
                "{name}: status {} (expected {expected}): {}",
                answer.status,
                answer.body.chars().take(200).collect::<String>()
            ));
            return;
        }
        if !answer.head.contains("content-type: application/json") {
            failures.push(format!("{name}: not JSON: {}", answer.head));
            return;
        }
        let body: Value = match serde_json::from_str(&answer.body) {
            Ok(v) => v,
            Err(e) => {
                failures.push(format!("{name}: body is not JSON ({e})"));
                return;
            }
        };
        if let Some(fields) = case.get("element_fields") {
            let got: Vec<Value> = body
                .as_array()
                .map(|a| a.iter().map(|e| e["error"]["field"].clone()).collect())
                .unwrap_or_default();
            if &Value::Array(got.clone()) != fields {
                failures.push(format!("{name}: element fields {got:?}, expected {fields}"));
            }
            return;
        }
        let message = &body["error"]["message"];
        if message.as_str().is_none_or(str::is_empty) {
            failures.push(format!("{name}: no message in {body}"));
        }
        if body["error"]["field"] != case["field"] {
            failures.push(format!(
                "{name}: field {} (expected {}): {message}",
                body["error"]["field"], case["field"]
            ));
        }
        if message
            .as_str()
            .is_some_and(|m| m.contains(" { ") || m.contains("Some("))
        {
            failures.push(format!("{name}: debug output in the message: {message}"));
        }
    }
}
