//! Why one iPROC evaluation or model failed. The driver records the message in the
//! iteration's note and goes on (a failed evaluation rejects the step); only the first
//! closed loop's failure ends the run.

use crate::dynamics::{EvalError, SimError};
use crate::optim::lqr::LqrError;
use crate::reach::ReachError;
use crate::synth::feedback::FeedbackError;

/// A failure of an iPROC evaluation, of its deviation model or of its trust-region model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IprocError {
    /// The closed loop of the gains (shared with ROC).
    #[error(transparent)]
    Feedback(#[from] FeedbackError),
    /// The undisturbed feedforward trajectory of the centre (β = 0) could not be simulated.
    #[error("centre trajectory of interval {interval}: {source}")]
    CentreTrajectory { interval: usize, source: SimError },
    /// The Jacobians of a deviation-model substep failed.
    #[error("deviation model, substep {substep}: {source}")]
    DeviationLinearization { substep: usize, source: EvalError },
    /// The parameterized feedforward set D(t, P) of the model (5.24).
    #[error("parameterized feedforward set: {0}")]
    FeedforwardSet(ReachError),
    /// A set operation of the model (rows of a polynomial zonotope, anchoring (5.44)).
    #[error(transparent)]
    Reach(#[from] ReachError),
    /// Weights of the wrong length.
    #[error("q needs {nx} and r {nu} entries")]
    WeightCount { nx: usize, nu: usize },
    /// A deviation model without controller intervals.
    #[error("the model has no controller intervals")]
    NoIntervals,
    /// A substep naming a controller interval the model does not have.
    #[error("substep {substep} names interval {interval}")]
    UnknownInterval { substep: usize, interval: usize },
    /// A support query naming a substep the model does not have.
    #[error("query {query} names substep {substep}")]
    UnknownSubstep { query: usize, substep: usize },
    /// The Riccati equation of an interval of the deviation model.
    #[error("LQR of interval {interval}: {source}")]
    Lqr { interval: usize, source: LqrError },
    /// The derivatives of an interval's gain with respect to the weights (App. A.3).
    #[error("gain derivatives of interval {interval}: {source}")]
    GainDerivatives { interval: usize, source: LqrError },
    /// An evaluation of the controller NLP (its interface, [`crate::optim::nlp::NlpProblem`],
    /// reports failures as text).
    #[error("{0}")]
    Nlp(String),
}

impl From<IprocError> for String {
    /// The message, for the NLP interface ([`crate::optim::nlp::NlpProblem`]).
    fn from(e: IprocError) -> String {
        e.to_string()
    }
}
