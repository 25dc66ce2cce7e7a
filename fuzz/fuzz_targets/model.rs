//! The model format (api/models.md) as a client sends it: any bytes as a model document.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(model) = reachsynth::dynamics::ExprModel::from_json(text) {
        let _ = model.tape_stats();
    }
});
