//! Example problems of `examples/problems/` for the synthesis suites.

use reachsynth::synth::problem::SynthesisProblem;

/// `examples/problems/{name}.json`.
pub fn example_problem(name: &str) -> SynthesisProblem {
    let path = format!(
        "{}/examples/problems/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// `p` with the given `options` entries replaced.
pub fn with_options(mut p: SynthesisProblem, options: serde_json::Value) -> SynthesisProblem {
    let mut o = serde_json::to_value(&p.options).unwrap();
    for (k, v) in options.as_object().unwrap() {
        o[k] = v.clone();
    }
    p.options = serde_json::from_value(o).unwrap();
    p
}
