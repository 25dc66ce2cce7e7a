//! Controller synthesis (thesis ch. 5, 6): the reference trajectory (5.2) shared by all
//! methods, GSC, PGSC, the trust-region loop and iPGSC, the problem and document formats.

pub mod bench;
pub mod certified;
pub mod deviation_model;
pub mod feedback;
pub mod gsc;
pub mod hooks;
pub mod ipgsc;
pub mod iproc;
pub mod mirror;
pub mod pgsc;
pub mod polynomial;
pub mod problem;
pub mod reference;
pub mod roc;
pub mod trust_region;

pub use reference::{ReferenceError, ReferenceProblem, ReferenceTrajectory, reference_trajectory};
