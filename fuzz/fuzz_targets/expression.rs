//! The expression language (api/models.md): one dynamics expression of a two-state model,
//! compiled with its derivatives. Invariant: an error or a model, never a panic, within the
//! time and memory libFuzzer allows (`-timeout`, `-rss_limit_mb`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(expr) = std::str::from_utf8(data) else {
        return;
    };
    let spec = serde_json::json!({
        "name": "fuzz",
        "states": ["x1", "x2"],
        "inputs": ["u"],
        "disturbances": ["w"],
        "parameters": {"mu": 1.0},
        "dynamics": ["x2", expr],
    });
    let _ = reachsynth::dynamics::ExprModel::from_json(&spec.to_string());
});
