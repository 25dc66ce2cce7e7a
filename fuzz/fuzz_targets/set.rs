//! The set format (api/sets.md): any bytes as a set; a parsed set's interval hull too (what
//! `reachsynth set` and every problem do with it).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(set) = reachsynth::sets::Set::from_json(text) {
        let _ = set.interval_hull();
        let _ = set.dim();
    }
});
