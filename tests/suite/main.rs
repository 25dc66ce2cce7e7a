//! The integration tests, one binary: each module was a test crate of its own (api docs name
//! them by file). Linking the whole stack once instead of once per file keeps CI short.

mod support;

mod access;
mod cli;
mod cluster;
mod commonroad;
mod console;
mod degenerate_and_examples;
mod degenerate_synthesis;
mod dynamics_models;
mod expression_properties;
mod fuzz_regressions;
mod gsc_closed_loop;
mod interval_soundness;
mod ipgsc;
mod iproc;
mod json_format;
mod library;
mod library_service;
mod lqr;
mod malformed_input;
mod nlp_problems;
mod pgsc;
mod plan_service;
mod planner;
mod plot;
mod reach_random;
mod reach_soundness;
mod reference_trajectory;
mod roc;
mod service;
mod set_soundness;
mod simulation;
mod synth_cli;
