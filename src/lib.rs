//! reachsynth: set-based reachability and synthesis of formally verified controllers for
//! reach-avoid problems (after Schuermann's thesis, AROC and CORA).
//!
//! Layers, each depending only on those below it:
//! * [`sets`] — interval arithmetic and the set representations of thesis sec. 2.6 and ch. 4;
//! * [`optim`] — the conic solver layer over Clarabel (a leaf: it knows no sets);
//! * [`dynamics`], [`reach`] — models, simulation and reachability (ch. 2, 4);
//! * [`input`] — strict JSON reading of untrusted documents (errors name the JSON path);
//! * [`monitor`] — progress and cancellation of long computations (a leaf every layer uses);
//! * [`synth`] — the synthesis algorithms (ch. 5, 6) over their shared core, the problem
//!   format and the controller document;
//! * [`planner`] — libraries of primitives, occupancy, planning (sec. 3.1);
//! * [`plot`] — pictures of sets, controllers and plans (SVG, PNG);
//! * `service` — the HTTP API, the store and the worker pool;
//! * [`cli`] — the command line: arguments, one module per command, progress display;
//! * [`rng`] — seeded sampling.

#![doc = include_str!("../README.md")]

pub mod cli;
pub mod dynamics;
pub mod input;
pub mod monitor;
pub mod optim;
pub mod planner;
pub mod plot;
pub mod reach;
pub mod rng;
#[cfg(feature = "service")]
pub mod service;
pub mod sets;
pub mod synth;
