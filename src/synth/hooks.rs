//! Progress reports and cooperative cancellation of synthesis runs, shared by the CLI and the
//! service: the algorithms report after every phase and poll the token between feedback
//! steps, NLP iterations and reachability steps. The token is [`crate::monitor::Cancel`], the
//! monitor the reachability loops and the NLP solver take.

use serde::{Deserialize, Serialize};

pub use crate::monitor::Cancel;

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
    pub trust_region: Option<crate::synth::records::TrustRegionIteration>,
    /// iPROC, phase `"trust_region"`: the iteration just finished (J, predicted and actual
    /// decrease, γ, η, the model errors of Thm. 6.1, accepted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedback_trust_region: Option<crate::synth::records::IprocIteration>,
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
    /// A line worth keeping (a finished benchmark case or library member); ignored unless the
    /// receiver shows lines (the CLI does).
    fn note(&self, _line: &str) {}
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

/// The iterations of an iPGSC feedback step's trust-region run reported so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepIterations {
    /// The feedback step (0-based, [`ProgressReport::step`]).
    pub step: usize,
    pub iterations: Vec<crate::synth::records::TrustRegionIteration>,
}

/// The trust-region iterations a run has reported so far, for a live chart of a running job
/// (thesis Figs. 5.11 and 6.8 while they are drawn): every report carrying an iteration is
/// [recorded](TrustRegionHistory::record), at most [`TrustRegionHistory::MAX_ITERATIONS`] of
/// them (the oldest are dropped first and counted). The finished controller document holds the
/// complete history.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrustRegionHistory {
    /// iPGSC: per feedback step, in the order the steps ran.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub steps: Vec<StepIterations>,
    /// iPROC: the iterations of Alg. 6.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub feedback: Vec<crate::synth::records::IprocIteration>,
    /// Iterations dropped to stay within the bound.
    #[serde(default)]
    pub dropped: usize,
}

impl TrustRegionHistory {
    /// The most iterations kept (a stored progress report stays below about 0.5 MB).
    pub const MAX_ITERATIONS: usize = 400;

    /// Adds the iteration `r` carries, if any; `true` if it carried one.
    pub fn record(&mut self, r: &ProgressReport) -> bool {
        let mut added = false;
        if let Some(it) = &r.trust_region {
            match self.steps.last_mut() {
                Some(s) if s.step == r.step => s.iterations.push(it.clone()),
                _ => self.steps.push(StepIterations {
                    step: r.step,
                    iterations: vec![it.clone()],
                }),
            }
            added = true;
        }
        if let Some(it) = &r.feedback_trust_region {
            self.feedback.push(it.clone());
            added = true;
        }
        while self.len() > Self::MAX_ITERATIONS {
            if !self.steps.is_empty() {
                self.steps[0].iterations.remove(0);
                if self.steps[0].iterations.is_empty() {
                    self.steps.remove(0);
                }
            } else {
                self.feedback.remove(0);
            }
            self.dropped += 1;
        }
        added
    }

    /// The number of iterations kept.
    pub fn len(&self) -> usize {
        self.feedback.len() + self.steps.iter().map(|s| s.iterations.len()).sum::<usize>()
    }

    /// No iteration kept.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::records::TrustRegionIteration;

    fn iteration(k: usize) -> TrustRegionIteration {
        TrustRegionIteration {
            iteration: k,
            cost_before: 1.0 / k as f64,
            predicted_cost: 0.5 / k as f64,
            cost_after: Some(0.9 / k as f64),
            predicted_decrease: 0.5 / k as f64,
            actual_decrease: Some(0.1 / k as f64),
            radius: 0.1,
            next_radius: 0.2,
            accepted: k.is_multiple_of(2),
            note: None,
        }
    }

    fn report(step: usize, k: usize) -> ProgressReport {
        let mut r = ProgressReport::phase("trust_region", step, 3);
        r.iteration = Some(k);
        r.trust_region = Some(iteration(k));
        r
    }

    #[test]
    fn history_groups_ipgsc_iterations_by_feedback_step_in_order() {
        let mut h = TrustRegionHistory::default();
        assert!(!h.record(&ProgressReport::phase("reference", 0, 3)));
        for (step, k) in [(0, 1), (0, 2), (1, 1), (1, 2), (1, 3), (2, 1)] {
            assert!(h.record(&report(step, k)));
        }
        let shape: Vec<(usize, Vec<usize>)> = h
            .steps
            .iter()
            .map(|s| (s.step, s.iterations.iter().map(|i| i.iteration).collect()))
            .collect();
        assert_eq!(
            shape,
            vec![(0, vec![1, 2]), (1, vec![1, 2, 3]), (2, vec![1])]
        );
        assert_eq!((h.len(), h.dropped), (6, 0));
        assert!(h.feedback.is_empty());
    }

    #[test]
    fn history_keeps_the_latest_iterations_within_its_bound() {
        let mut h = TrustRegionHistory::default();
        let n = TrustRegionHistory::MAX_ITERATIONS;
        // Step 0 gets 10 iterations, step 1 the rest and 5 more than fit.
        for k in 1..=10 {
            h.record(&report(0, k));
        }
        for k in 1..=(n - 10 + 5) {
            h.record(&report(1, k));
        }
        assert_eq!(h.len(), n);
        assert_eq!(h.dropped, 5);
        assert_eq!(h.steps[0].step, 0);
        let first: Vec<usize> = h.steps[0].iterations.iter().map(|i| i.iteration).collect();
        assert_eq!(first, vec![6, 7, 8, 9, 10]);
        assert_eq!(h.steps[1].iterations.len(), n - 5);
        assert_eq!(
            h.steps[1].iterations.last().map(|i| i.iteration),
            Some(n - 5)
        );
    }
}
