//! Reachability analysis (thesis sec. 2.7): outer approximations of the reachable sets of linear
//! systems ([`linear`]) and of nonlinear systems by conservative linearization ([`lin`]) and
//! conservative polynomialization with polynomial zonotopes ([`poly`]); the exact
//! discretization of linear deviation shapes ([`deviation`]); the problem/result format of
//! `reachsynth reach` (`api/reach.md`, [`problem`]) and its fast writer
//! ([`ReachResult::write_json`]).

pub mod deviation;
pub mod lin;
pub mod linear;
mod output;
pub mod poly;
pub mod problem;

use crate::dynamics::{EvalError, ModelError};
use crate::sets::SetError;

pub use problem::{
    Algorithm, ReachOptions, ReachPlan, ReachProblem, ReachResult, TIME_HORIZON_RANGE, TimedSet,
    reach, reach_monitored, validate,
};

/// Errors of a reachability run; every message says which field or which step failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReachError {
    #[error("{0}")]
    Invalid(String),
    /// A field of the problem is wrong (`field` is its JSON path).
    #[error("{field}: {message}")]
    Field { field: String, message: String },
    #[error("model: {0}")]
    Model(#[from] ModelError),
    #[error("set operation: {0}")]
    Set(#[from] SetError),
    #[error("evaluation at t = {t}: {source}")]
    Eval { t: f64, source: EvalError },
    #[error(
        "abstraction error diverged at t = {t} (step {step}) after {iterations} iterations; reduce time_step or the initial set"
    )]
    Diverged {
        t: f64,
        step: usize,
        iterations: usize,
    },
    #[error("cancelled at step {0}")]
    Cancelled(usize),
}

/// Reports step `k` of `steps` to `monitor`; [`ReachError::Cancelled`] when it stops the run.
pub(crate) fn checkpoint(
    monitor: &mut impl crate::monitor::Monitor,
    k: usize,
    steps: usize,
) -> Result<(), ReachError> {
    match monitor.step(crate::monitor::Step::of(k, steps)) {
        crate::monitor::Flow::Continue => Ok(()),
        crate::monitor::Flow::Stop => Err(ReachError::Cancelled(k)),
    }
}
