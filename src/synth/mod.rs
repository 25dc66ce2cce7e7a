//! Controller synthesis (thesis ch. 5, 6). So far: the reference trajectory (5.2) shared by
//! GSC, PGSC, iPGSC and ROC.

pub mod gsc;
pub mod hooks;
pub mod pgsc;
pub mod polynomial;
pub mod problem;
pub mod reference;

pub use reference::{ReferenceError, ReferenceProblem, ReferenceTrajectory, reference_trajectory};
