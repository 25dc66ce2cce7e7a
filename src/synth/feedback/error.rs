//! Why a closed loop of ch. 6 (ROC, iPROC) could not be built or verified for one pair of
//! weights. The messages are what documents and progress reports record.

use crate::dynamics::{EvalError, ModelError};
use crate::optim::lqr::LqrError;
use crate::reach::ReachError;

/// A failure of one gain's closed loop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeedbackError {
    /// The model cannot be extended to `[x; x_ff; u_ff]` (thesis sec. 6.3.2).
    #[error("{0}")]
    Extension(ModelError),
    /// A gain that is not a finite n_u × n_x matrix.
    #[error("gain must be a finite {nu}×{nx} matrix")]
    GainShape { nu: usize, nx: usize },
    /// The extended model with the gain does not compile.
    #[error("closed-loop model: {0}")]
    ClosedLoopModel(ModelError),
    /// The Jacobians at an interval's linearization point (6.20)–(6.21) failed.
    #[error("linearization of interval {interval}: {source}")]
    Linearization { interval: usize, source: EvalError },
    /// An interval's linearization is not controllable (Cor. 2.1).
    #[error("interval {interval}: {error}")]
    NotControllable { interval: usize, error: LqrError },
    /// The Riccati equation of an interval (6.23) has no stabilizing solution.
    #[error("LQR of interval {interval}: {source}")]
    Lqr { interval: usize, source: LqrError },
    /// The gain is too fast for the reach-step budget (`‖A + BK‖∞ Δt ≤ 1`).
    #[error(
        "interval {interval}: the gain makes ‖A + BK‖∞ = {norm:.3e}; {steps} reachability steps would be needed, more than max_reach_steps_per_substep = {max_steps}"
    )]
    ReachSteps {
        interval: usize,
        norm: f64,
        steps: f64,
        max_steps: usize,
    },
    /// The verified reachability of the closed loop failed.
    #[error(transparent)]
    Reach(#[from] ReachError),
    /// The run was cancelled before this evaluation started.
    #[error("cancelled")]
    Cancelled,
}
