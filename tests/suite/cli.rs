//! The `reachsynth` binary: `set` validates a set file and reports errors with a non-zero exit.

use std::io::Write;
use std::process::{Command, Stdio};

fn run_set(input: &str) -> (i32, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_reachsynth"))
        .args(["set", "-"])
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
fn set_command_prints_type_dimension_and_hull() {
    let (code, out, _) =
        run_set(r#"{"type":"zonotope","center":[1,0],"generators":[[2,0],[-1,1],[3,2]]}"#);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["type"], "zonotope");
    assert_eq!(v["dim"], 2);
    assert_eq!(v["interval_hull"]["upper"], serde_json::json!([7.0, 3.0]));
    assert_eq!(v["interval_hull"]["lower"], serde_json::json!([-5.0, -3.0]));
}

#[test]
fn set_command_rejects_bad_input_with_the_field_named() {
    let (code, out, err) = run_set(r#"{"type":"zonotope","center":[1,0],"generators":[[2]]}"#);
    assert_eq!(code, 2);
    assert!(out.is_empty());
    assert!(err.contains("generators[0]"), "{err}");
    let (code, _, err) = run_set(r#"{"type":"hpolytope","a":[[1,0]],"b":[1]}"#);
    assert_eq!(code, 2, "an unbounded polytope has no box hull");
    assert!(err.contains("unbounded"), "{err}");
}

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_reachsynth"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[test]
fn model_and_simulate_commands() {
    let (code, out, _) = run(&["model", "--list"]);
    assert_eq!(code, 0);
    assert!(out.lines().any(|l| l == "vanderpol") && out.lines().any(|l| l == "tanks"));
    let (code, out, _) = run(&["model", "tanks", "--n", "3"]);
    assert_eq!(code, 0);
    let spec: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(spec["states"].as_array().unwrap().len(), 3);
    let (code, _, err) = run(&["model", "vanderpol", "--n", "3"]);
    assert_eq!(code, 2);
    assert!(err.contains("not a family"), "{err}");
    // CSV: header plus 5 rows at dt = 0.25, first row the initial state.
    let (code, out, _) = run(&[
        "simulate",
        "vanderpol",
        "--x0",
        "1.4,2.4",
        "--input",
        "0.5",
        "--t-final",
        "1",
        "--dt",
        "0.25",
    ]);
    assert_eq!(code, 0);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines[0], "t,x1,x2");
    assert_eq!(lines.len(), 6);
    assert_eq!(lines[1], "0,1.4,2.4");
    // JSON from a model file, negative initial values.
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/models/double_integrator.json"
    );
    let (code, out, err) = run(&[
        "simulate",
        file,
        "--x0",
        "-1,0",
        "--input",
        "2",
        "--t-final",
        "1",
        "--dt",
        "1",
        "--format",
        "json",
    ]);
    assert_eq!(code, 0, "{err}");
    let r: serde_json::Value = serde_json::from_str(&out).unwrap();
    // x1(1) = −1 + ½·2·1² = 0, x2(1) = 2.
    let x = r["x"][1].as_array().unwrap();
    assert!((x[0].as_f64().unwrap()).abs() < 1e-9 && (x[1].as_f64().unwrap() - 2.0).abs() < 1e-9);
    let (code, _, err) = run(&["simulate", "vanderpol", "--x0", "1", "--t-final", "1"]);
    assert_eq!(code, 2);
    assert!(err.contains("x0 has 1 entries"), "{err}");
}
