//! Controller synthesis (thesis ch. 5, 6).
//!
//! - [`core`]: what every algorithm shares (problem and setup, discretization, the LP (5.12),
//!   closed loops, the parameterized reachable set, the controller NLP, the trust region, the
//!   reference trajectory (5.2), templates); it imports no algorithm.
//! - One module per algorithm: [`gsc`] (Alg. 1), [`pgsc`] (Alg. 2), [`ipgsc`] (Alg. 3, 4),
//!   [`roc`] (Alg. 5) and [`iproc`] (Alg. 6), with [`feedback`] for the closed loop and
//!   controller that ROC and iPROC share. No algorithm imports another.
//! - [`records`]: the reports that go into documents and progress (a leaf module);
//!   [`hooks`]: progress and cancellation.
//! - [`problem`]: the problem format (JSON), its validation, the controller document, the
//!   online law and `verify`; [`certified`], [`mirror`]: served laws and mirrored primitives;
//!   [`bench`](mod@bench): the thesis' benchmark table.

pub mod bench;
pub mod certified;
pub mod core;
pub mod feedback;
pub mod gsc;
pub mod hooks;
pub mod ipgsc;
pub mod iproc;
pub mod mirror;
pub mod pgsc;
pub mod problem;
pub mod records;
pub mod roc;

pub use self::core::problem::{AlgorithmError, CommonOptions, ControlProblem};
pub use self::core::reference::{
    ReferenceError, ReferenceProblem, ReferenceTrajectory, reference_trajectory,
};
pub use hooks::{Cancel, Hooks, Progress, ProgressReport, Silent};
pub use problem::{
    ControllerDocument, SynthError, SynthesisProblem, synthesize, synthesize_with, verify,
};
