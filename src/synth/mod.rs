//! Controller synthesis (thesis ch. 5, 6).
//!
//! - `core` (crate-private; its public parts re-exported here): what every algorithm shares (problem and setup, discretization, the LP (5.12),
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
pub(crate) mod core;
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

// What a library user needs, at `reachsynth::synth::…` (as `clarabel::solver` re-exports its
// solver's types): the problem format and document, the algorithms with their options and
// results, the records, progress and cancellation, and of the shared core (crate-private
// otherwise) the parameterized reachable set D(t, P) with its templates and the step
// parallelotope.
pub use self::core::controller_nlp::{PgscOptions, template_for};
pub use self::core::discretize::{MIN_RELATIVE_RADIUS, step_parallelotope};
pub use self::core::param_reach::{ParamReachSetup, ParamSets, parameterized_reach};
pub use self::core::polynomial::{PolyMap, Template};
pub use self::core::problem::{AlgorithmError, ClosedLoopMethod, CommonOptions, ControlProblem};
pub use self::core::reference::{
    ReferenceError, ReferenceProblem, ReferenceTrajectory, reference_trajectory,
};
pub use self::core::result::{GeneratorSpaceResult, LawError};
pub use self::core::trust_region::{TrustRegionSettings, tol};
pub use feedback::{FeedbackOptions, FeedbackResult};
pub use gsc::{gsc, gsc_with};
pub use hooks::{Cancel, Hooks, Progress, ProgressReport, Silent, TrustRegionHistory};
pub use ipgsc::{InitialGuess, IpgscOptions, ipgsc, ipgsc_with};
pub use iproc::{IprocOptions, IprocSettings, iproc, iproc_with};
pub use pgsc::{pgsc, pgsc_with};
pub use problem::{
    ControllerDocument, SynthAlgorithm, SynthError, SynthOptions, SynthesisProblem, VerifyReport,
    synthesize, synthesize_with, verify,
};
pub use records::{
    IprocHistory, IprocIteration, IterationOutcome, NlpReport, NlpStatus, TrustRegionIteration,
    TrustRegionReport, TrustRegionStop, WeightSearchIteration,
};
pub use roc::{RocOptions, WeightSearchSettings, roc, roc_with};
