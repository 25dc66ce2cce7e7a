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
