//! ROC, reachset optimal control (thesis sec. 6.2, Alg. 5): a GSC feedforward under the
//! tightened input set Ũ (and the adapted X̃, X̃_f), frozen; then the diagonal LQR weights
//! `Q = diag(q)`, `R = diag(r)` (`q₁ = 1`: `K(sQ, sR) = K(Q, R)`) chosen by a derivative-free
//! search whose every evaluation is a verified closed-loop reachability run (6.16).
//!
//! Where this differs from the thesis (each also in api/problem.md):
//! - **Tracked trajectory.** The feedback tracks the undisturbed nonlinear feedforward
//!   trajectory `x_ff` (the iPROC law (6.1)), not the linearized `x̃_ff = x_ref + Δx̃_ff` of
//!   (6.7): one closed-loop model and one online law for both algorithms, with the online
//!   integration error covered as a disturbance (see [`super::feedback`]).
//! - **Optimizer.** (6.16) is non-smooth (generator identities change with Q, R; sec. 6.2.7);
//!   the thesis uses a gradient method with parallel finite differences. Here: a compass
//!   search in `log₁₀` of the free weights, polling the `2(n_x − 1 + n_u)` neighbours in
//!   parallel (one thread per core; optionally opportunistic: the poll ends at the first
//!   round that improves), halving the step when no neighbour improves. Constraints
//!   enter as an exact penalty `σ Σ max(0, −margin)`; a failed reachability run costs `+∞`
//!   (as in AROC).
//! - **Start.** All weights 1 (AROC), not the upper bounds the thesis names (spec §3.5).
//! - **Reference.** One reference trajectory under Ũ serves the GSC LP and the linearization
//!   points of the gains `(½(x_ref^{(j)} + x_ref^{(j+1)}), u_ref^{(j)})` (sec. 6.2.1).

use crate::sets::Zonotope;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::synth::core::closed_loop::{affine_law, containment_margin};
use crate::synth::core::polynomial::{Template, template_exponents};
use crate::synth::core::problem::{AlgorithmError, CommonOptions, ControlProblem, Setup, csize};
use crate::synth::core::reference::ReferenceTrajectory;
use crate::synth::feedback::{
    FeedbackError, FeedbackLoop, FeedbackLoopInput, FeedbackOptions, FeedbackResult,
    FeedbackSystem, FeedforwardGuess, closed_loop_margins, feedback_closed_loop_monitored,
    feedforward_guess, linearize_for_gains, lqr_gains, poll_points, reach_steps_for_gains,
    tracking_disturbance, weights_of,
};
use crate::synth::hooks::{Cancel, Hooks, ProgressReport, no_hooks};
use crate::synth::records::WeightSearchIteration;

/// Settings of the weight search (defaults in api/problem.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WeightSearchSettings {
    /// Bounds of every `q_i` (`q₁ = 1` fixed) and `r_i` (default `[1e-3, 1e3]`, AROC's
    /// `bound = 1000`).
    pub q_bounds: [f64; 2],
    pub r_bounds: [f64; 2],
    /// Start: all weights 1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_initial: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub r_initial: Option<Vec<f64>>,
    /// First poll step in decades (default 1: factors of 10), and the step below which the
    /// search stops (default 1/8 decade: factors of 1.33).
    pub initial_step: f64,
    pub min_step: f64,
    /// Closed-loop evaluations at most (default 200).
    pub max_evaluations: usize,
    /// µ: a neighbour replaces the incumbent only when it lowers the cost by more than
    /// µ·cost (default 1e-2, the thesis' µ for iPROC); smaller gains halve the step instead.
    /// On four tanks this saves 3 of 10 polls for a cost 0.4 % higher.
    pub tolerance: f64,
    /// Threads for parallel polls; 0 = the machine's cores (default).
    pub threads: usize,
    /// Opportunistic polls (default false): the neighbours are evaluated in rounds of
    /// `threads`, the last accepted move first, and the poll stops after the first round with
    /// an acceptable neighbour (the best of that round is taken). `false`: every neighbour,
    /// the best taken. Fewer closed loops per poll and another path, better on some problems
    /// and worse on others, so it is opt-in (docs/decisions/synthesis.md §5).
    pub opportunistic: bool,
}

impl Default for WeightSearchSettings {
    fn default() -> Self {
        WeightSearchSettings {
            q_bounds: [1e-3, 1e3],
            r_bounds: [1e-3, 1e3],
            q_initial: None,
            r_initial: None,
            initial_step: 1.0,
            min_step: 0.125,
            max_evaluations: 200,
            tolerance: 1e-2,
            threads: 0,
            opportunistic: false,
        }
    }
}

impl WeightSearchSettings {
    /// Errors name the field.
    pub fn validate(&self, nx: usize, nu: usize) -> Result<(), (String, String)> {
        let bad = |f: &str, m: &str| Err((f.to_string(), m.to_string()));
        for (name, b) in [("q_bounds", self.q_bounds), ("r_bounds", self.r_bounds)] {
            if !(b[0] > 0.0 && b[0] <= b[1] && b[1].is_finite()) {
                return bad(name, "need 0 < lower ≤ upper < ∞");
            }
        }
        if !(self.q_bounds[0] <= 1.0 && 1.0 <= self.q_bounds[1]) {
            return bad("q_bounds", "must contain 1 (q₁ = 1 is fixed)");
        }
        for (name, v, n, b) in [
            ("q_initial", &self.q_initial, nx, self.q_bounds),
            ("r_initial", &self.r_initial, nu, self.r_bounds),
        ] {
            if let Some(v) = v
                && (v.len() != n || v.iter().any(|x| !(*x >= b[0] && *x <= b[1])))
            {
                return bad(name, &format!("needs {n} entries within the bounds"));
            }
        }
        if let Some(q) = &self.q_initial
            && q.first() != Some(&1.0)
        {
            return bad(
                "q_initial",
                "q₁ must be 1 (the weights are scale-invariant)",
            );
        }
        if !(self.initial_step > 0.0
            && self.min_step > 0.0
            && self.min_step <= self.initial_step
            && self.initial_step.is_finite())
        {
            return bad("initial_step", "need 0 < min_step ≤ initial_step < ∞");
        }
        if self.max_evaluations == 0 || self.max_evaluations > 100_000 {
            return bad("max_evaluations", "must be in 1..=100000");
        }
        if !(0.0..1.0).contains(&self.tolerance) {
            return bad("tolerance", "must be in [0, 1)");
        }
        if self.threads > 256 {
            return bad("threads", "at most 256");
        }
        Ok(())
    }

    /// Threads actually used.
    pub fn thread_count(&self) -> usize {
        if self.threads > 0 {
            self.threads
        } else {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        }
    }
}

/// Options of ROC.
#[derive(Debug, Clone)]
pub struct RocOptions {
    /// GSC options of the feedforward (adapted sets X̃, X̃_f, σ of the LP, reach orders).
    pub gsc: CommonOptions,
    /// Ũ, X, X_f, σ, the reach-step cap and ε.
    pub feedback: FeedbackOptions,
    pub search: WeightSearchSettings,
}

/// Everything one evaluation of (6.16) needs, shared by the search threads.
struct Evaluator<'a> {
    system: FeedbackSystem,
    /// `(A^{(j)}, B^{(j)})` at the reference midpoints, fixed for the whole search.
    systems: Vec<crate::synth::feedback::LinearPair>,
    x0: Zonotope,
    laws: Vec<crate::synth::core::polynomial::PolyMap>,
    w: crate::reach::lin::InputSet,
    p: &'a ControlProblem,
    o: &'a RocOptions,
    tc: f64,
}

/// A verified evaluation: the cost and what it was computed on.
struct Evaluation {
    cost: f64,
    gains: Vec<DMatrix<f64>>,
    closed_loop: FeedbackLoop,
    margins: (f64, Option<f64>, Option<f64>),
}

impl<'a> Evaluator<'a> {
    /// The closed loop of the frozen feedforward `params` (one affine law per interval) from
    /// `x0`, with the gains linearized at the reference midpoints.
    fn new(
        p: &'a ControlProblem,
        o: &'a RocOptions,
        setup: &Setup,
        reference: &ReferenceTrajectory,
        x0: &Zonotope,
        params: &[DMatrix<f64>],
    ) -> Result<Self, AlgorithmError> {
        let points: Vec<_> = (0..p.substeps)
            .map(|j| {
                (
                    (&reference.states[j] + &reference.states[j + 1]) * 0.5,
                    reference.inputs[j].clone(),
                )
            })
            .collect();
        Ok(Evaluator {
            system: FeedbackSystem::new(&p.model)
                .map_err(|e| AlgorithmError::Invalid(e.to_string()))?,
            systems: linearize_for_gains(&setup.model, &points)
                .map_err(|e| AlgorithmError::Invalid(e.to_string()))?,
            x0: x0.clone(),
            laws: params.iter().map(affine_law).collect(),
            w: tracking_disturbance(&setup.w, &o.feedback.tracking_tolerance),
            p,
            o,
            tc: setup.tc,
        })
    }

    /// The gains and reach steps of `(q, r)`, or why they cannot be run (an uncontrollable
    /// pair, or more steps than the cap): the cheap part of [`Self::evaluate`].
    fn gains_and_steps(
        &self,
        q: &DVector<f64>,
        r: &DVector<f64>,
    ) -> Result<(Vec<DMatrix<f64>>, Vec<usize>), FeedbackError> {
        let gains = lqr_gains(&self.systems, q, r)?;
        let steps = reach_steps_for_gains(
            &self.systems,
            &gains,
            self.tc,
            self.o.gsc.reach_steps_per_substep,
            self.o.feedback.max_reach_steps,
        )?;
        Ok((gains, steps))
    }

    /// The verified cost of `(q, r)`; `Ok(None)` when the penalty of the sets of the first
    /// intervals alone reaches `bound` (the cost can only be higher: csize ≥ 0 and the
    /// margins over more sets only lower).
    fn evaluate(
        &self,
        q: &DVector<f64>,
        r: &DVector<f64>,
        bound: f64,
        cancel: &Cancel,
    ) -> Result<Option<Evaluation>, FeedbackError> {
        let (gains, steps) = self.gains_and_steps(q, r)?;
        let models = gains
            .iter()
            .map(|k| self.system.compile(k))
            .collect::<Result<Vec<_>, _>>()?;
        let (u, x) = (&self.p.input_set, self.o.feedback.state_set.as_ref());
        let sigma = self.o.feedback.sigma;
        let (mut seen, mut input, mut state) = (0, f64::INFINITY, f64::INFINITY);
        let mut below_bound = |cl: &FeedbackLoop| {
            for (z, (_, _, xz)) in cl.inputs[seen..].iter().zip(&cl.time_interval[seen..]) {
                input = input.min(containment_margin(z, u));
                if let Some(x) = x {
                    state = state.min(containment_margin(xz, x));
                }
            }
            seen = cl.inputs.len();
            sigma * ((-input).max(0.0) + (-state).max(0.0)) < bound
        };
        let Some(cl) = feedback_closed_loop_monitored(
            &FeedbackLoopInput {
                system: &self.system,
                models: &models,
                gains: &gains,
                x0: &self.x0,
                laws: &self.laws,
                w: &self.w,
                eps: &self.o.feedback.tracking_tolerance,
                tc: self.tc,
                reach_steps: &steps,
                opts: &self.o.gsc.poly,
            },
            cancel,
            &mut below_bound,
        )?
        else {
            return Ok(None);
        };
        let margins = closed_loop_margins(
            &cl,
            &self.p.input_set,
            self.o.feedback.state_set.as_ref(),
            self.o.feedback.final_set.as_ref(),
        );
        let penalty = [Some(margins.0), margins.1, margins.2]
            .into_iter()
            .flatten()
            .map(|m| (-m).max(0.0))
            .sum::<f64>();
        Ok(Some(Evaluation {
            cost: csize(&cl.end, &self.p.target) + sigma * penalty,
            gains,
            closed_loop: cl,
            margins,
        }))
    }
}

/// Runs ROC.
pub fn roc(p: &ControlProblem, o: &RocOptions) -> Result<FeedbackResult, AlgorithmError> {
    no_hooks(|h| roc_with(p, o, h))
}

/// [`roc`] with progress (phase `"feedback_weights"`, one report per poll) and cancellation.
pub fn roc_with(
    p: &ControlProblem,
    o: &RocOptions,
    hooks: Hooks,
) -> Result<FeedbackResult, AlgorithmError> {
    if p.steps != 1 {
        return Err(AlgorithmError::Invalid(
            "ROC and iPROC have one feedback step (m_s = 1, thesis sec. 6.1)".into(),
        ));
    }
    let nx = p.initial_set.dim();
    let nu = p.input_set.dim();
    o.search
        .validate(nx, nu)
        .map_err(|(f, m)| AlgorithmError::Invalid(format!("search.{f}: {m}")))?;
    let FeedforwardGuess {
        setup,
        reference,
        x0,
        lp,
        seconds_reference,
        seconds_lp,
    } = feedforward_guess(p, &o.gsc, &o.feedback.tightened_input_set, &hooks)?;
    let params: Vec<DMatrix<f64>> = lp.parameters[..p.substeps].to_vec();
    let eval = Evaluator::new(p, o, &setup, &reference, &x0, &params)?;
    let clock = std::time::Instant::now();
    let threads = o.search.thread_count();
    let (best, q, r, history, evaluations) = compass_search(&eval, &o.search, threads, hooks)?;
    let seconds_reach = clock.elapsed().as_secs_f64();
    Ok(FeedbackResult {
        reference,
        parallelotope: x0,
        parameters: params,
        template: Template {
            exponents: template_exponents(nx, 1),
            input_center: DVector::zeros(nu),
            input_generators: DMatrix::identity(nu, nu),
        },
        q,
        r,
        gains: best.gains,
        tracking_tolerance: o.feedback.tracking_tolerance.clone(),
        csize: csize(&best.closed_loop.end, &p.target),
        closed_loop: best.closed_loop,
        input_margin: best.margins.0,
        state_margin: best.margins.1,
        final_margin: best.margins.2,
        cost: best.cost,
        history,
        evaluations,
        threads,
        lp_iterations: lp.iterations,
        seconds_reference,
        seconds_lp,
        seconds_reach,
    })
}

/// An evaluation's result: verified, pruned (`None`), or failed (why).
type Outcome = Result<Option<Evaluation>, FeedbackError>;

/// Evaluates `points` on `threads` threads (in order).
fn evaluate_all(
    eval: &Evaluator,
    points: &[Vec<f64>],
    bound: f64,
    threads: usize,
    cancel: &Cancel,
) -> Vec<Outcome> {
    let nx = eval.p.initial_set.dim();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let slots: Vec<std::sync::Mutex<Option<Outcome>>> =
        points.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..threads.min(points.len()).max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    if i >= points.len() {
                        break;
                    }
                    let (q, r) = weights_of(&points[i], nx);
                    let result = if cancel.is_cancelled() {
                        Err(FeedbackError::Cancelled)
                    } else {
                        eval.evaluate(&q, &r, bound, cancel)
                    };
                    *slots[i].lock().expect("no panics hold the lock") = Some(result);
                }
            });
        }
    });
    slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .expect("no panics")
                .expect("every slot evaluated")
        })
        .collect()
}

/// The coordinate and direction in which `y` differs from `x`.
fn move_of(x: &[f64], y: &[f64]) -> (usize, f64) {
    let i = (0..x.len())
        .find(|&i| x[i] != y[i])
        .expect("a neighbour differs in one coordinate");
    (i, (y[i] - x[i]).signum())
}

#[allow(clippy::type_complexity)]
fn compass_search(
    eval: &Evaluator,
    s: &WeightSearchSettings,
    threads: usize,
    hooks: Hooks,
) -> Result<
    (
        Evaluation,
        DVector<f64>,
        DVector<f64>,
        Vec<WeightSearchIteration>,
        usize,
    ),
    AlgorithmError,
> {
    let nx = eval.p.initial_set.dim();
    let nu = eval.p.input_set.dim();
    let lo: Vec<f64> = (1..nx)
        .map(|_| s.q_bounds[0].log10())
        .chain((0..nu).map(|_| s.r_bounds[0].log10()))
        .collect();
    let hi: Vec<f64> = (1..nx)
        .map(|_| s.q_bounds[1].log10())
        .chain((0..nu).map(|_| s.r_bounds[1].log10()))
        .collect();
    let mut x: Vec<f64> = s
        .q_initial
        .as_ref()
        .map(|q| q[1..].iter().map(|v| v.log10()).collect())
        .unwrap_or_else(|| vec![0.0; nx - 1])
        .into_iter()
        .chain(
            s.r_initial
                .as_ref()
                .map(|r| r.iter().map(|v| v.log10()).collect())
                .unwrap_or_else(|| vec![0.0; nu]),
        )
        .collect();
    for i in 0..x.len() {
        x[i] = x[i].clamp(lo[i], hi[i]);
    }
    hooks.report("closed_loop", 0, 1);
    let mut evaluations = 1;
    let mut best = evaluate_all(
        eval,
        std::slice::from_ref(&x),
        f64::INFINITY,
        1,
        hooks.cancel,
    )
    .pop()
    .expect("one point")
    .map(|e| e.expect("no bound"));
    if hooks.cancel.is_cancelled() {
        return Err(AlgorithmError::Cancelled { step: 0 });
    }
    let mut history = Vec::new();
    let mut step = s.initial_step;
    // The last accepted move `(coordinate, sign)`: polled first, its reverse last.
    let mut last_move: Option<(usize, f64)> = None;
    while step >= s.min_step && evaluations < s.max_evaluations {
        let polls = poll_points(&x, step, &lo, &hi, last_move);
        if polls.is_empty() {
            break;
        }
        // Neighbours whose gains cannot be run fail without a closed loop.
        let (mut failures, mut note) = (0, None);
        let polls: Vec<Vec<f64>> = polls
            .into_iter()
            .filter(|y| {
                let (q, r) = weights_of(y, nx);
                match eval.gains_and_steps(&q, &r) {
                    Ok(_) => true,
                    Err(e) => {
                        failures += 1;
                        note.get_or_insert(e);
                        false
                    }
                }
            })
            .collect();
        let cost_before = best.as_ref().map_or(f64::INFINITY, |e| e.cost);
        // Accept a decrease by more than µ·cost (and beyond round-off).
        let margin = (s.tolerance * cost_before.abs()).max(1e-9 * cost_before.abs().max(1.0));
        let improves =
            |c: f64| c < cost_before - margin || (!cost_before.is_finite() && c.is_finite());
        // Neighbours at or above this cost cannot be accepted: their closed loops may stop early.
        let bound = if cost_before.is_finite() {
            cost_before - margin
        } else {
            f64::INFINITY
        };
        let batch = if s.opportunistic {
            threads.max(1)
        } else {
            polls.len()
        };
        let (mut polled, mut pruned) = (0, 0);
        let mut neighbour: Option<(usize, Evaluation)> = None;
        while polled < polls.len() && evaluations < s.max_evaluations {
            let end = (polled + batch)
                .min(polls.len())
                .min(polled + s.max_evaluations - evaluations);
            let results = evaluate_all(eval, &polls[polled..end], bound, threads, hooks.cancel);
            if hooks.cancel.is_cancelled() {
                return Err(AlgorithmError::Cancelled { step: 0 });
            }
            evaluations += end - polled;
            for (k, r) in results.into_iter().enumerate() {
                match r {
                    Err(e) => {
                        failures += 1;
                        note.get_or_insert(e);
                    }
                    Ok(None) => pruned += 1,
                    Ok(Some(e)) => {
                        if neighbour.as_ref().is_none_or(|(_, b)| e.cost < b.cost) {
                            neighbour = Some((polled + k, e));
                        }
                    }
                }
            }
            polled = end;
            if neighbour.as_ref().is_some_and(|(_, e)| improves(e.cost)) {
                break;
            }
        }
        let (k, neighbour) = neighbour.map_or((usize::MAX, None), |(k, e)| (k, Some(e)));
        let best_neighbour_cost = neighbour.as_ref().map(|e| e.cost);
        let accepted = best_neighbour_cost.is_some_and(improves);
        if accepted {
            last_move = Some(move_of(&x, &polls[k]));
            x = polls[k].clone();
            best = Ok(neighbour.expect("accepted"));
        } else {
            step *= 0.5;
        }
        let (q, r) = weights_of(&x, nx);
        let it = WeightSearchIteration {
            iteration: history.len() + 1,
            cost_before: cost_before.is_finite().then_some(cost_before),
            best_neighbour_cost,
            failures,
            pruned,
            note: note.map(|e: FeedbackError| e.to_string()),
            step: if accepted { step } else { step * 2.0 },
            accepted,
            evaluations: polled,
            q: q.iter().cloned().collect(),
            r: r.iter().cloned().collect(),
        };
        hooks.progress.report(&ProgressReport {
            phase: "feedback_weights".into(),
            step: 0,
            steps: 1,
            iteration: Some(it.iteration),
            cost: best.as_ref().ok().map(|e| e.cost),
            trust_region: None,
            feedback_trust_region: None,
        });
        history.push(it);
    }
    let best = best.map_err(|e| {
        AlgorithmError::Invalid(format!(
            "no weights in the bounds gave a verified closed loop: {e}"
        ))
    })?;
    let (q, r) = weights_of(&x, nx);
    Ok((best, q, r, history, evaluations))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::problem::{AlgorithmOptions, SynthesisProblem, prepare};

    /// The two-tank ROC example with `options` merged in.
    fn two_tanks(options: serde_json::Value) -> (ControlProblem, RocOptions) {
        let text = include_str!("../../../examples/problems/tanks2_roc.json");
        let mut v: serde_json::Value = serde_json::from_str(text).unwrap();
        for (k, x) in options.as_object().unwrap() {
            v["options"][k] = x.clone();
        }
        let sp: SynthesisProblem = serde_json::from_value(v).unwrap();
        let prepared = prepare(&sp).unwrap();
        match prepared.algorithm {
            AlgorithmOptions::Roc(o) => (prepared.problem, *o),
            _ => unreachable!("a ROC problem"),
        }
    }

    /// Neighbours coordinate by coordinate (`+` first), clamped ones equal to the incumbent
    /// left out; the last accepted move first and its reverse last.
    #[test]
    fn polls_start_with_the_last_move_and_end_with_its_reverse() {
        let (lo, hi) = ([-3.0; 3], [3.0; 3]);
        let x = [0.0, 2.5, 0.0];
        let plain = poll_points(&x, 1.0, &lo, &hi, None);
        let expected = [
            [1.0, 2.5, 0.0],
            [-1.0, 2.5, 0.0],
            [0.0, 3.0, 0.0],
            [0.0, 1.5, 0.0],
            [0.0, 2.5, 1.0],
            [0.0, 2.5, -1.0],
        ];
        assert_eq!(plain, expected.map(|y| y.to_vec()).to_vec());
        let ordered = poll_points(&x, 1.0, &lo, &hi, Some((2, -1.0)));
        assert_eq!(ordered.len(), 6);
        assert_eq!(ordered[0], vec![0.0, 2.5, -1.0]);
        assert_eq!(ordered[5], vec![0.0, 2.5, 1.0]);
        assert_eq!(ordered[1..5], plain[..4]);
        for y in &ordered {
            let (i, sign) = move_of(&x, y);
            assert_eq!(y[i], (x[i] + sign).min(3.0));
        }
        // At the bound the clamped move is no neighbour.
        let at_bound = poll_points(&[0.0, 3.0, 0.0], 1.0, &lo, &hi, Some((1, 1.0)));
        assert_eq!(at_bound.len(), 5);
        assert_eq!(at_bound[4], vec![0.0, 2.0, 0.0]);
    }

    /// Pruning stops a closed loop only when the penalty of its first intervals reaches the
    /// bound, which the full cost then reaches too; a bound above that penalty changes
    /// nothing.
    #[test]
    fn a_pruned_evaluation_could_not_have_been_accepted() {
        // Ũ = U leaves the feedback no input capacity where the feedforward is saturated.
        let (p, o) = two_tanks(
            serde_json::json!({"max_reach_steps_per_substep": 400, "input_tightening": 1.0}),
        );
        let ff = no_hooks(|h| feedforward_guess(&p, &o.gsc, &o.feedback.tightened_input_set, &h))
            .unwrap();
        let params = ff.lp.parameters[..p.substeps].to_vec();
        let eval = Evaluator::new(&p, &o, &ff.setup, &ff.reference, &ff.x0, &params).unwrap();
        let cancel = Cancel::new();
        let (q, r) = (
            DVector::from_vec(vec![1.0, 1.0]),
            DVector::from_vec(vec![1.0]),
        );
        let full = eval
            .evaluate(&q, &r, f64::INFINITY, &cancel)
            .unwrap()
            .unwrap();
        let (_, steps) = eval.gains_and_steps(&q, &r).unwrap();
        let first = full.closed_loop.inputs[..steps[0]]
            .iter()
            .map(|z| containment_margin(z, &p.input_set))
            .fold(f64::INFINITY, f64::min);
        let early = o.feedback.sigma * (-first).max(0.0);
        let csize_end = csize(&full.closed_loop.end, &p.target);
        assert!(early > 0.0, "the first interval violates U ({first})");
        assert!(full.cost >= csize_end + early);
        assert!(eval.evaluate(&q, &r, early, &cancel).unwrap().is_none());
        let kept = eval
            .evaluate(&q, &r, early * (1.0 + 1e-9), &cancel)
            .unwrap()
            .unwrap();
        assert_eq!(kept.cost, full.cost);
        assert_eq!(kept.margins, full.margins);
    }
}
