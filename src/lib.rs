//! reachsynth: set-based reachability and synthesis of formally verified controllers for
//! reach-avoid problems (after Schuermann's thesis, AROC and CORA).
//!
//! Layers, each depending only on those below it:
//! * [`sets`] — interval arithmetic and the set representations of thesis sec. 2.6 and ch. 4;
//! * [`optim`] — the conic solver layer over Clarabel (a leaf: it knows no sets).

#![doc = include_str!("../README.md")]

pub mod dynamics;
pub mod input;
pub mod optim;
pub mod planner;
pub mod reach;
pub mod rng;
#[cfg(feature = "service")]
pub mod service;
pub mod sets;
pub mod synth;
