//! Progress reports and cooperative cancellation of synthesis runs, shared by the CLI and the
//! service: the algorithms report after every phase and poll the token between feedback
//! steps, NLP iterations and reachability steps.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

/// A cancellation token; clones share the flag.
#[derive(Debug, Clone, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    pub fn new() -> Cancel {
        Cancel::default()
    }
    pub fn cancel(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// Where a run is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProgressReport {
    /// `"reference"`, `"initial_guess"`, `"parameterized_set"`, `"optimization"`,
    /// `"closed_loop"`, `"trust_region"` (iPGSC), `"reach"` (reachability jobs).
    pub phase: String,
    /// Feedback step `i` (0-based) of `steps`.
    pub step: usize,
    pub steps: usize,
    /// Solver iteration within the phase, and the current cost, when the phase has them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iteration: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cost: Option<f64>,
    /// iPGSC, phase `"trust_region"`: the iteration just finished (J before/after, predicted
    /// and actual decrease, radius γ, accepted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trust_region: Option<super::trust_region::TrustRegionIteration>,
    /// iPROC, phase `"trust_region"`: the iteration just finished (J, predicted and actual
    /// decrease, γ, η, the model errors of Thm. 6.1, accepted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedback_trust_region: Option<super::iproc::IprocIteration>,
}

impl ProgressReport {
    /// A report of `phase` at step `step` of `steps`, without solver details.
    pub fn phase(phase: &str, step: usize, steps: usize) -> ProgressReport {
        ProgressReport {
            phase: phase.into(),
            step,
            steps,
            iteration: None,
            cost: None,
            trust_region: None,
            feedback_trust_region: None,
        }
    }
}

/// Receives progress reports (from the worker thread running the synthesis).
pub trait Progress: Send + Sync {
    fn report(&self, report: &ProgressReport);
}

/// Ignores all reports.
pub struct Silent;

impl Progress for Silent {
    fn report(&self, _: &ProgressReport) {}
}

/// What an algorithm run gets besides its problem and options.
#[derive(Clone, Copy)]
pub struct Hooks<'a> {
    pub progress: &'a dyn Progress,
    pub cancel: &'a Cancel,
}

impl<'a> Hooks<'a> {
    pub fn report(&self, phase: &str, step: usize, steps: usize) {
        self.progress
            .report(&ProgressReport::phase(phase, step, steps));
    }
}

/// Hooks that report nothing and are never cancelled.
pub fn no_hooks<R>(f: impl FnOnce(Hooks) -> R) -> R {
    let cancel = Cancel::new();
    f(Hooks {
        progress: &Silent,
        cancel: &cancel,
    })
}
