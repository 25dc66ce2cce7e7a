//! Fuzz target: `harness::problem` (fuzz/harness.rs says what it checks).
#![no_main]

#[path = "../harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::problem(data));
