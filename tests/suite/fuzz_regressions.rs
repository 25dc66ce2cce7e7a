//! The inputs the fuzzers found (fuzz/regressions/<target>/, minimized) and a few seeds, run
//! through the same harness as the fuzz targets (fuzz/harness.rs): no panic, no server error,
//! no request over the time limit (10 s here: this build is unoptimized; the fuzzers hold
//! requests to one second).
#![cfg(feature = "service")]

use std::time::Duration;

#[path = "../../fuzz/harness.rs"]
mod harness;

fn inputs(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = format!("{}/fuzz/regressions/{target}", env!("CARGO_MANIFEST_DIR"));
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{dir}: {e}"))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .map(|p| (p.display().to_string(), std::fs::read(&p).unwrap()))
        .collect();
    out.sort();
    out
}

fn replay(target: &str, run: impl Fn(&[u8])) {
    let inputs = inputs(target);
    assert!(!inputs.is_empty(), "no inputs for {target}");
    for (name, data) in inputs {
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(&data)));
        assert!(result.is_ok(), "{name} broke an invariant of {target}");
    }
}

#[test]
fn expression_inputs() {
    replay("expression", harness::expression);
}

#[test]
fn model_inputs() {
    replay("model", harness::model);
}

#[test]
fn set_inputs() {
    replay("set", harness::set);
}

#[test]
fn problem_inputs() {
    replay("problem", harness::problem);
}

#[test]
fn request_inputs() {
    replay("requests", |d| {
        harness::requests_within(d, Duration::from_secs(10))
    });
}
