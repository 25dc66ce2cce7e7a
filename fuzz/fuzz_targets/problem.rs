//! The body of `POST /v1/jobs` (api/problem.md, api/reach.md): the complete check the server
//! runs before it stores a job, the dry run included.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = reachsynth::service::submission::parse_submission(data);
});
