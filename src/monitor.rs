//! Progress and cancellation of long computations, one convention for every layer: a
//! computation reports each [`Step`] to a [`Monitor`], which answers whether it goes on
//! ([`Flow`]); a [`Cancel`] flag, shared between threads, is the monitor that stops once
//! cancelled. Reachability (`reach`) reports its time steps, the NLP solver (`optim::nlp`) its
//! iterations with the merit; synthesis (`synth::hooks`) adds its own reports (phases, trust
//! regions) and passes a [`Cancel`] down to both.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Where a computation is: before step `index` (0-based) of `total` (when known), with the
/// current value of its objective when it has one (the NLP solver's merit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub index: usize,
    pub total: Option<usize>,
    pub value: Option<f64>,
}

impl Step {
    /// Step `index` of `total`, without a value.
    pub fn of(index: usize, total: usize) -> Step {
        Step {
            index,
            total: Some(total),
            value: None,
        }
    }
}

/// Whether a computation goes on after reporting a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    /// End the computation with its layer's "cancelled" or "interrupted" error.
    Stop,
}

/// Told of every step of a computation; [`Flow::Stop`] ends it.
pub trait Monitor {
    fn step(&mut self, step: Step) -> Flow;
}

impl<F: FnMut(Step) -> Flow> Monitor for F {
    fn step(&mut self, step: Step) -> Flow {
        self(step)
    }
}

/// The monitor that never stops a computation.
#[derive(Debug, Clone, Copy, Default)]
pub struct Unmonitored;

impl Monitor for Unmonitored {
    fn step(&mut self, _: Step) -> Flow {
        Flow::Continue
    }
}

/// A cancellation flag shared between threads (clones share it); as a [`Monitor`] it stops
/// the computation at its next step once cancelled.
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

    /// [`Flow::Stop`] once cancelled.
    pub fn flow(&self) -> Flow {
        if self.is_cancelled() {
            Flow::Stop
        } else {
            Flow::Continue
        }
    }
}

impl Monitor for &Cancel {
    fn step(&mut self, _: Step) -> Flow {
        self.flow()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cancel_stops_every_clone_at_the_next_step() {
        let cancel = Cancel::new();
        let shared = cancel.clone();
        let mut monitor = &shared;
        assert_eq!(monitor.step(Step::of(0, 3)), Flow::Continue);
        cancel.cancel();
        assert_eq!(monitor.step(Step::of(1, 3)), Flow::Stop);
        assert!(shared.is_cancelled());
    }

    #[test]
    fn closures_are_monitors() {
        let mut seen = Vec::new();
        let mut stop_at_two = |s: Step| {
            seen.push(s.index);
            if s.index == 2 {
                Flow::Stop
            } else {
                Flow::Continue
            }
        };
        let flows: Vec<Flow> = (0..3).map(|k| stop_at_two.step(Step::of(k, 3))).collect();
        assert_eq!(flows, [Flow::Continue, Flow::Continue, Flow::Stop]);
        assert_eq!(seen, [0, 1, 2]);
        assert_eq!(Unmonitored.step(Step::of(0, 1)), Flow::Continue);
    }
}
