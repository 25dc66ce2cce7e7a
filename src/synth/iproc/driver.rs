//! The loop of Alg. 6: the initial guess, then per iteration a model step or a weight poll.

use super::error::IprocError;
use crate::optim::nlp::NlpSettings;
use crate::sets::Zonotope;
use crate::sets::conversions::MaxNormBound;
use crate::synth::core::controller_nlp::{parameters_from_gsc, template_for};
use crate::synth::core::problem::{AlgorithmError, ControlProblem, csize};
use crate::synth::core::trust_region::{TrustRegionSettings, tol};
use crate::synth::feedback::{FeedbackResult, FeedbackSystem, tracking_disturbance, weights_of};
use crate::synth::hooks::{Hooks, ProgressReport, no_hooks};
use crate::synth::records::{
    IprocHistory, IprocIteration, IterationOutcome, ModelErrors, Phase, PollProbe, PollRecord,
    StepBudgetRaise, TrustRegionStop,
};
use nalgebra::DMatrix;

use super::evaluation::{Context, Evaluation};
use super::model::{LocalModel, Minimized, minimize};
use super::secants::{Secants, update_joint_secants, update_secants, update_theta_secants};
use super::settings::{IprocOptions, IprocSettings};

/// The context of a run and its initial guess (sec. 6.3.8).
pub(super) struct Start<'a> {
    pub(super) ctx: Context<'a>,
    pub(super) p0: Vec<f64>,
    pub(super) reference: crate::synth::core::reference::ReferenceTrajectory,
    pub(super) lp_iterations: u32,
    pub(super) seconds_reference: f64,
    pub(super) seconds_lp: f64,
}

/// Initial guess (sec. 6.3.8): GSC (m_s = h = 1) under Ũ, mapped to the template.
pub(super) fn start<'a>(
    p: &'a ControlProblem,
    o: &'a IprocOptions,
    hooks: &Hooks,
) -> Result<Start<'a>, AlgorithmError> {
    let nx = p.initial_set.dim();
    let nu = p.input_set.dim();
    let crate::synth::feedback::FeedforwardGuess {
        setup,
        reference,
        x0,
        lp,
        seconds_reference,
        seconds_lp,
    } = crate::synth::feedback::feedforward_guess(
        p,
        &o.pgsc.gsc,
        &o.feedback.tightened_input_set,
        hooks,
    )?;
    let mc = p.substeps;
    let template =
        template_for(nx, o.pgsc.controller_order, &p.input_set).map_err(AlgorithmError::from)?;
    let mut p0 = Vec::with_capacity(mc * nu * template.len());
    for params in &lp.parameters[..mc] {
        let pm = parameters_from_gsc(&template, params).map_err(AlgorithmError::from)?;
        for q in 0..nu {
            p0.extend(pm.row(q).iter());
        }
    }
    let w_zonotope = Zonotope::new(setup.w.center.clone(), setup.w.generators.clone())
        .map_err(|e| AlgorithmError::Invalid(format!("disturbance_set: {e}")))?;
    let w_shape = if setup.w.generators.ncols() == 0 {
        DMatrix::zeros(setup.w.center.len(), setup.w.center.len())
    } else {
        w_zonotope
            .to_ellipsoid_outer(MaxNormBound::Auto)
            .map_err(|e| AlgorithmError::Invalid(format!("disturbance_set: {e}")))?
            .shape()
            .clone()
    };
    let ctx = Context {
        p,
        o,
        system: FeedbackSystem::new(&p.model)
            .map_err(|e| AlgorithmError::Invalid(e.to_string()))?,
        w: tracking_disturbance(&setup.w, &o.feedback.tracking_tolerance),
        setup,
        x0: x0.clone(),
        template,
        w_shape,
        tc: p.time_horizon / mc as f64,
        mc,
        md: o.settings.deviation_substeps,
        max_reach_steps: std::sync::atomic::AtomicUsize::new(o.feedback.max_reach_steps),
    };
    Ok(Start {
        ctx,
        p0,
        reference,
        lp_iterations: lp.iterations,
        seconds_reference,
        seconds_lp,
    })
}

/// Runs iPROC.
pub fn iproc(
    p: &ControlProblem,
    o: &IprocOptions,
) -> Result<(FeedbackResult, IprocHistory), AlgorithmError> {
    no_hooks(|h| iproc_with(p, o, h))
}

/// [`iproc`] with progress (phase `"trust_region"`, one report per iteration with the
/// iteration record) and cancellation.
pub fn iproc_with(
    p: &ControlProblem,
    o: &IprocOptions,
    hooks: Hooks,
) -> Result<(FeedbackResult, IprocHistory), AlgorithmError> {
    if p.steps != 1 {
        return Err(AlgorithmError::Invalid(
            "ROC and iPROC have one feedback step (m_s = 1, thesis sec. 6.1)".into(),
        ));
    }
    let s = &o.settings;
    s.validate()
        .map_err(|(f, m)| AlgorithmError::Invalid(format!("iproc.{f}: {m}")))?;
    if o.pgsc.gsc.zeta != 0.0 {
        return Err(AlgorithmError::Invalid(
            "zeta: iPROC supports ζ = 0 only (the thesis' setting)".into(),
        ));
    }
    let nx = p.initial_set.dim();
    let Start {
        ctx,
        p0,
        reference,
        lp_iterations,
        seconds_reference,
        seconds_lp,
    } = start(p, o, &hooks)?;
    let x0 = ctx.x0.clone();
    let mut run = Run::new(&ctx, o, &hooks, &p0)?;
    let mut pending_stop = None;
    // Each reach-step budget gets `max_iterations` iterations: a raise extends the limit.
    let mut last_iteration = s.max_iterations;
    let mut iteration = 0;
    while iteration < last_iteration {
        iteration += 1;
        run.check_cancelled()?;
        let next = match pending_stop.take() {
            Some(status) => run.weight_poll(iteration, status)?,
            None => run.model_step(iteration)?,
        };
        match next {
            Next::Continue => {}
            Next::Poll(status) => pending_stop = Some(status),
            Next::Stop(status) => {
                if !run.raise_step_budget(iteration, status) {
                    run.history.status = status;
                    break;
                }
                last_iteration = iteration + s.max_iterations;
            }
        }
    }
    if let Some(status) = pending_stop {
        // The stop came on the last iteration: no poll.
        run.history.status = status;
    }
    let Run {
        bar,
        mut history,
        evaluations,
        threads,
        seconds_reach,
        ..
    } = run;
    history.cost = bar.cost;
    let (q, r) = weights_of(&bar.theta, nx);
    let result = FeedbackResult {
        reference,
        parallelotope: x0,
        parameters: ctx.parameter_matrices(&bar.p),
        template: ctx.template.clone(),
        q,
        r,
        gains: bar.gains,
        tracking_tolerance: o.feedback.tracking_tolerance.clone(),
        csize: csize(&bar.closed_loop.end, &p.target),
        closed_loop: bar.closed_loop,
        input_margin: bar.margins.0,
        state_margin: bar.margins.1,
        final_margin: bar.margins.2,
        cost: bar.cost,
        history: Vec::new(),
        evaluations,
        threads,
        lp_iterations,
        seconds_reference,
        seconds_lp,
        seconds_reach,
    };
    Ok((result, history))
}

/// What the loop of Alg. 6 does after a decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Next {
    /// Another iteration.
    Continue,
    /// A stop that first polls the weights ([`IprocSettings::poll_max_weights`]) at the next
    /// iteration: an improving probe goes on, none ends the loop with this status.
    Poll(TrustRegionStop),
    /// The loop ends with this status.
    Stop(TrustRegionStop),
}

/// The state of a run of Alg. 6 between iterations: the iterate `z̄` with its verified closed
/// loop, the radii `(γ, η)`, the secant corrections, the phase, and the record.
pub(super) struct Run<'r, 'a> {
    ctx: &'r Context<'a>,
    settings: &'a IprocSettings,
    nlp: &'a NlpSettings,
    hooks: &'r Hooks<'r>,
    rule: TrustRegionSettings,
    threads: usize,
    poll_enabled: bool,
    nx: usize,
    pub(super) bar: Evaluation,
    pub(super) history: IprocHistory,
    pub(super) gamma: f64,
    pub(super) eta: f64,
    secants: Secants,
    phase: Phase,
    /// An accepted step since the phase began (the first joint phase always hands over).
    phase_progress: bool,
    /// At a stop with `weight_phases`: the other phase takes over when this one made
    /// progress, with the radii it ended with (the first weight phase with the joint phase's).
    phase_radii: PhaseRadii,
    evaluations: usize,
    seconds_reach: f64,
}

impl<'r, 'a> Run<'r, 'a> {
    /// The initial iterate: `p0` with Q = I, R = I (sec. 6.3.8); when that closed loop cannot
    /// be verified (typically: gains too fast for the reach-step budget), R grows by decades
    /// up to its bound.
    pub(super) fn new(
        ctx: &'r Context<'a>,
        o: &'a IprocOptions,
        hooks: &'r Hooks<'r>,
        p0: &[f64],
    ) -> Result<Run<'r, 'a>, AlgorithmError> {
        let s = &o.settings;
        let nx = ctx.p.initial_set.dim();
        let nu = ctx.p.input_set.dim();
        let reach_clock = std::time::Instant::now();
        hooks.report("closed_loop", 0, 1);
        let mut evaluations = 0;
        let mut first_failure = None;
        let mut initial = None;
        let r_top = s.r_bounds[1].log10();
        let mut shift = 0.0f64;
        while initial.is_none() && shift <= r_top {
            let theta0: Vec<f64> = (0..nx - 1 + nu)
                .map(|a| if a < nx - 1 { 0.0 } else { shift })
                .collect();
            evaluations += 1;
            match ctx.evaluate(p0, &theta0, hooks.cancel) {
                Ok(e) => initial = Some(e),
                Err(_) if hooks.cancel.is_cancelled() => {
                    return Err(AlgorithmError::Cancelled { step: 0 });
                }
                Err(e) => {
                    first_failure.get_or_insert(e);
                }
            }
            shift += 1.0;
        }
        let bar = initial.ok_or_else(|| {
            AlgorithmError::Invalid(format!(
                "the closed loop of the initial guess (GSC, Q = I, R = 10^k I for k = 0, 1, …) failed: {}",
                first_failure.map(|e| e.to_string()).unwrap_or_default()
            ))
        })?;
        let seconds_reach = reach_clock.elapsed().as_secs_f64();
        let history = IprocHistory {
            initial_r_shift: bar.theta[nx - 1],
            initial_cost: bar.cost,
            cost: bar.cost,
            status: TrustRegionStop::IterationLimit,
            iterations: Vec::new(),
            step_budget_raises: Vec::new(),
            seconds_param_reach: 0.0,
            seconds_nlp: 0.0,
        };
        Ok(Run {
            ctx,
            settings: s,
            nlp: &o.pgsc.nlp,
            hooks,
            rule: s.radius_rule(),
            threads: s.thread_count(),
            poll_enabled: s.poll_max_weights > 0 && nx - 1 + nu <= s.poll_max_weights,
            nx,
            bar,
            history,
            gamma: s.initial_gamma,
            eta: s.initial_eta,
            secants: Secants::default(),
            phase: Phase::Joint,
            phase_progress: true,
            phase_radii: PhaseRadii::default(),
            evaluations,
            seconds_reach,
        })
    }

    fn check_cancelled(&self) -> Result<(), AlgorithmError> {
        if self.hooks.cancel.is_cancelled() {
            return Err(AlgorithmError::Cancelled { step: 0 });
        }
        Ok(())
    }

    /// Reports an iteration and keeps it; `cost` is J of the iterate after it.
    fn record(&mut self, it: IprocIteration, cost: f64) {
        report_iteration(self.hooks, &it, cost);
        self.history.iterations.push(it);
    }

    /// The record of an iteration from `z̄` before anything is known of its candidate.
    fn new_iteration(&self, iteration: usize) -> IprocIteration {
        let (q, r) = weights_of(&self.bar.theta, self.nx);
        IprocIteration {
            iteration,
            cost_before: self.bar.cost,
            model_cost_before: None,
            predicted_cost: None,
            cost_after: None,
            cost_feedforward_only: None,
            predicted_decrease: None,
            actual_decrease: None,
            gamma: self.gamma,
            eta: self.eta,
            next_gamma: self.gamma,
            next_eta: self.eta,
            model_errors: None,
            accepted: false,
            phase: self.phase,
            outcome: IterationOutcome::Rejected,
            q: q.iter().cloned().collect(),
            r: r.iter().cloned().collect(),
            poll: None,
            note: None,
        }
    }

    /// The weight poll of a pending stop: verified closed loops at `(P̄, θ̄ ± h e_i)`; the best
    /// probe below J̄ becomes the iterate, else the loop stops with `status`.
    fn weight_poll(
        &mut self,
        iteration: usize,
        status: TrustRegionStop,
    ) -> Result<Next, AlgorithmError> {
        let (qh, rh) = weights_of(&self.bar.theta, self.nx);
        self.hooks.report("closed_loop", 0, 1);
        let clock = std::time::Instant::now();
        let poll = self.ctx.weight_poll(
            &self.bar,
            self.settings.poll_thread_count(),
            self.hooks.cancel,
        );
        self.seconds_reach += clock.elapsed().as_secs_f64();
        self.check_cancelled()?;
        self.evaluations += poll.probes.len();
        let failed = poll.probes.iter().filter(|(_, a)| a.is_none()).count();
        let (q, r) = match &poll.best {
            Some(b) => weights_of(&b.theta, self.nx),
            None => (qh, rh),
        };
        let bar = &self.bar;
        let it = IprocIteration {
            cost_after: poll.best.as_ref().map(|b| b.cost),
            actual_decrease: poll.best.as_ref().map(|b| bar.cost - b.cost),
            accepted: poll.best.is_some(),
            outcome: if poll.best.is_some() {
                IterationOutcome::AcceptedPoll
            } else {
                IterationOutcome::RejectedPoll
            },
            q: q.iter().cloned().collect(),
            r: r.iter().cloned().collect(),
            poll: Some(PollRecord {
                step: self.settings.poll_step,
                probes: poll.probes.len(),
                failed,
                costs: poll
                    .probes
                    .iter()
                    .map(|(theta, r)| {
                        let weight = (0..theta.len())
                            .find(|&a| theta[a] != bar.theta[a])
                            .unwrap_or(0);
                        PollProbe {
                            weight,
                            step: theta[weight] - bar.theta[weight],
                            cost: *r,
                        }
                    })
                    .collect(),
            }),
            ..self.new_iteration(iteration)
        };
        let cost_after = poll.best.as_ref().map_or(self.bar.cost, |b| b.cost);
        self.record(it, cost_after);
        Ok(match poll.best {
            Some(b) => {
                self.bar = b;
                self.phase_progress = true;
                Next::Continue
            }
            None => Next::Stop(status),
        })
    }

    /// One model step of Alg. 6: the local model at `z̄` within `(γ, η)`, its minimizer `ẑ`
    /// verified (with the feedforward-only run `(P̂, Q̄, R̄)` when the errors are separated),
    /// the radii updated by Thm. 6.1, and the best verified candidate below J̄ accepted.
    fn model_step(&mut self, iteration: usize) -> Result<Next, AlgorithmError> {
        let mut it = self.new_iteration(iteration);
        self.hooks.report("parameterized_set", 0, 1);
        let clock = std::time::Instant::now();
        let model =
            self.ctx
                .build_model(&self.bar, self.gamma, self.eta, &self.secants, self.phase);
        self.history.seconds_param_reach += clock.elapsed().as_secs_f64();
        let model = match model {
            Ok(m) => m,
            Err(e) => return Ok(self.model_failed(it, e.to_string())),
        };
        self.hooks.report("optimization", 0, 1);
        let clock = std::time::Instant::now();
        let Minimized {
            m: m_hat,
            theta: theta_hat,
            value: predicted,
            start,
            solver,
        } = minimize(&model, self.nlp, self.hooks.cancel)
            .ok_or(AlgorithmError::Cancelled { step: 0 })?;
        self.history.seconds_nlp += clock.elapsed().as_secs_f64();
        let p_hat = model.parameters(&m_hat);
        let (qh, rh) = weights_of(&theta_hat, self.nx);
        it.q = qh.iter().cloned().collect();
        it.r = rh.iter().cloned().collect();
        it.predicted_cost = Some(predicted);
        let delta = self.bar.cost - predicted;
        it.predicted_decrease = Some(delta);
        it.model_cost_before = Some(start);
        if p_hat == self.bar.p && theta_hat == self.bar.theta {
            it.note = Some(format!(
                "the model's minimizer is the current iterate (NLP: {solver})"
            ));
            it.outcome = IterationOutcome::Stationary;
            let cost = self.bar.cost;
            self.record(it, cost);
            return Ok(self.at_stop(TrustRegionStop::Stationary));
        }
        let stationary = delta < self.settings.tolerance * self.bar.cost.abs();
        // In the weight phase P̂ = P̄: the run at (P̂, Q̄, R̄) would be z̄'s.
        let extra_needed = self.settings.separate_errors
            && self.phase == Phase::Joint
            && theta_hat != self.bar.theta
            && !stationary;
        let (hat, extra) = self.verify_candidates(&p_hat, &theta_hat, extra_needed)?;
        let hat = match hat {
            Ok(h) => h,
            Err(e) => return Ok(self.closed_loop_failed(it, &e.to_string())),
        };
        it.cost_after = Some(hat.cost);
        it.actual_decrease = Some(self.bar.cost - hat.cost);
        let candidate = Candidate {
            model: &model,
            m: &m_hat,
            theta: &theta_hat,
            predicted,
            delta,
        };
        self.update_radii(&mut it, &candidate, &hat, &extra);
        if self.settings.deviation_secants {
            self.update_secants(&model, &theta_hat, &hat, &extra)?;
        }
        let converged = self.accept(&mut it, hat, extra);
        let accepted = it.accepted;
        let cost = self.bar.cost;
        self.record(it, cost);
        // A step predicted below µ·J̄ ends the loop unless it was accepted: then µ decides
        // (a verified gain larger than predicted is worth another iteration).
        Ok(if converged {
            self.at_stop(TrustRegionStop::Converged)
        } else if stationary && !accepted {
            self.at_stop(TrustRegionStop::Stationary)
        } else if self.gamma < 1e-6 && self.eta < 1e-6 {
            Next::Stop(TrustRegionStop::Radius)
        } else {
            Next::Continue
        })
    }

    /// The parameterized feedforward set could not be computed: Alg. 6 leaves
    /// `reach_param_ff`'s γ rule open (spec §4.1); γ is halved.
    fn model_failed(&mut self, mut it: IprocIteration, why: String) -> Next {
        self.gamma *= 0.5;
        it.next_gamma = self.gamma;
        it.note = Some(why);
        it.outcome = IterationOutcome::ModelFailed;
        let cost = self.bar.cost;
        self.record(it, cost);
        if self.gamma < 1e-6 {
            Next::Stop(TrustRegionStop::Radius)
        } else {
            Next::Continue
        }
    }

    /// The closed loop at `ẑ` could not be verified: both radii are halved (Alg. 6 l. 13–17).
    fn closed_loop_failed(&mut self, mut it: IprocIteration, why: &str) -> Next {
        (self.gamma, self.eta) = next_radii(&self.rule, self.phase, self.gamma, self.eta, None);
        it.next_gamma = self.gamma;
        it.next_eta = self.eta;
        it.note = Some(format!("closed loop failed: {why}"));
        it.outcome = IterationOutcome::ClosedLoopFailed;
        let cost = self.bar.cost;
        self.record(it, cost);
        if self.gamma < 1e-6 && self.eta < 1e-6 {
            Next::Stop(TrustRegionStop::Radius)
        } else {
            Next::Continue
        }
    }

    /// At a stop whose iterate still misses a constraint (a margin below zero): the reach-step
    /// budget ×4, up to `feedback.max_reach_steps_limit`, with the initial radii, joint phase
    /// and no secants, so the model may plan the faster gains that the budget excluded (the
    /// iterate's closed loop is unchanged: its gains needed fewer steps). Returns whether the
    /// loop goes on (for another `max_iterations` iterations).
    pub(super) fn raise_step_budget(&mut self, iteration: usize, status: TrustRegionStop) -> bool {
        let (input, state, last) = self.bar.margins;
        let feasible =
            input >= 0.0 && state.is_none_or(|m| m >= 0.0) && last.is_none_or(|m| m >= 0.0);
        let from = self.ctx.reach_step_budget();
        let limit = self.ctx.o.feedback.max_reach_steps_limit;
        if feasible || from >= limit {
            return false;
        }
        let to = from.saturating_mul(4).min(limit);
        self.ctx.set_reach_step_budget(to);
        self.history.step_budget_raises.push(StepBudgetRaise {
            iteration,
            status,
            cost: self.bar.cost,
            from,
            to,
        });
        self.gamma = self.settings.initial_gamma;
        self.eta = self.settings.initial_eta;
        self.phase = Phase::Joint;
        self.phase_progress = true;
        self.phase_radii = PhaseRadii::default();
        self.secants = Secants::default();
        true
    }

    /// A stop (converged or stationary): with `weight_phases` the other phase takes over when
    /// this one made progress (with the radii it ended with); else a weight poll if enabled;
    /// else the loop ends.
    fn at_stop(&mut self, status: TrustRegionStop) -> Next {
        if self.settings.weight_phases && self.phase_progress {
            self.phase = self
                .phase_radii
                .switch(self.phase, &mut self.gamma, &mut self.eta);
            self.phase_progress = false;
            self.secants = Secants::default();
            Next::Continue
        } else if self.poll_enabled {
            Next::Poll(status)
        } else {
            Next::Stop(status)
        }
    }

    /// Verified closed loops at `ẑ` and, if `extra_needed`, at `(P̂, Q̄, R̄)` (side by side
    /// on two threads when there are two).
    #[allow(clippy::type_complexity)]
    fn verify_candidates(
        &mut self,
        p_hat: &[f64],
        theta_hat: &[f64],
        extra_needed: bool,
    ) -> Result<
        (
            Result<Evaluation, IprocError>,
            Option<Result<Evaluation, IprocError>>,
        ),
        AlgorithmError,
    > {
        let (ctx, cancel, bar_theta) = (self.ctx, self.hooks.cancel, &self.bar.theta);
        self.hooks.report("closed_loop", 0, 1);
        let clock = std::time::Instant::now();
        let (hat, extra) = if extra_needed && self.threads >= 2 {
            std::thread::scope(|sc| {
                let h = sc.spawn(|| ctx.evaluate(p_hat, theta_hat, cancel));
                let x = ctx.evaluate(p_hat, bar_theta, cancel);
                (h.join().expect("no panics in evaluate"), Some(x))
            })
        } else {
            let h = ctx.evaluate(p_hat, theta_hat, cancel);
            let x = extra_needed.then(|| ctx.evaluate(p_hat, bar_theta, cancel));
            (h, x)
        };
        self.seconds_reach += clock.elapsed().as_secs_f64();
        self.evaluations += 1 + usize::from(extra.is_some());
        self.check_cancelled()?;
        Ok((hat, extra))
    }

    /// Thm. 6.1's model errors of a verified candidate and the radii they give (6.55)–(6.56).
    fn update_radii(
        &mut self,
        it: &mut IprocIteration,
        c: &Candidate,
        hat: &Evaluation,
        extra: &Option<Result<Evaluation, IprocError>>,
    ) {
        let j_dx_hat = c
            .model
            .cost_with_verified_feedforward(self.ctx, &hat.parts, c.m, c.theta)
            .unwrap_or(f64::INFINITY);
        let e_ff = (c.predicted - j_dx_hat).abs();
        let (e_dg, e_de) = match extra {
            Some(Ok(x)) => {
                it.cost_feedforward_only = Some(x.cost);
                let j_dx_x = c
                    .model
                    .cost_with_verified_feedforward(self.ctx, &x.parts, c.m, &self.bar.theta)
                    .unwrap_or(f64::INFINITY);
                (
                    Some((j_dx_x - x.cost).abs()),
                    (j_dx_hat - j_dx_x - (hat.cost - x.cost)).abs(),
                )
            }
            Some(Err(e)) => {
                it.note = Some(format!("the run at (P̂, Q̄, R̄) failed: {e}"));
                (None, (j_dx_hat - hat.cost).abs())
            }
            None if self.phase == Phase::Weights => (None, (j_dx_hat - hat.cost).abs()),
            None if c.theta == self.bar.theta.as_slice() => {
                (Some((j_dx_hat - hat.cost).abs()), 0.0)
            }
            None => {
                let e = (j_dx_hat - hat.cost).abs();
                (Some(e), e)
            }
        };
        // Errors are measured against the smaller of the predicted decrease and the predicted
        // cost: a step out of a large penalty predicts a large decrease, and errors far above
        // the cost it predicts must still shrink the radii.
        let scale = c
            .delta
            .min(c.predicted.abs())
            .max(1e-12 * self.bar.cost.abs().max(1e-12));
        let e_gamma = e_ff.max(e_dg.unwrap_or(f64::INFINITY));
        (self.gamma, self.eta) = next_radii(
            &self.rule,
            self.phase,
            self.gamma,
            self.eta,
            Some((e_gamma, e_de, scale)),
        );
        it.next_gamma = self.gamma;
        it.next_eta = self.eta;
        it.model_errors = Some(ModelErrors {
            feedforward: e_ff,
            deviation_gamma: e_dg,
            deviation_eta: e_de,
        });
    }

    /// The secant corrections from the verified runs: P from the P-only run if there is one
    /// (at θ̄) and θ from the pair; else both from ẑ's run.
    fn update_secants(
        &mut self,
        model: &LocalModel,
        theta_hat: &[f64],
        hat: &Evaluation,
        extra: &Option<Result<Evaluation, IprocError>>,
    ) -> Result<(), AlgorithmError> {
        let at_hat = self.ctx.term_actuals(&model.nlp, &hat.parts);
        let bar = &self.bar;
        let updated = match extra {
            Some(Ok(x)) => {
                let at_extra = self.ctx.term_actuals(&model.nlp, &x.parts);
                update_secants(
                    &mut self.secants,
                    &model.nlp,
                    &bar.p,
                    (&x.p, &at_extra),
                    &bar.theta,
                )
                .and_then(|_| {
                    update_theta_secants(
                        &mut self.secants,
                        &model.nlp,
                        (&at_hat, theta_hat),
                        (&at_extra, &bar.theta),
                    )
                })
            }
            _ => update_joint_secants(
                &mut self.secants,
                &model.nlp,
                (&bar.p, &bar.theta),
                (&hat.p, theta_hat, &at_hat),
            ),
        };
        updated.map_err(|e| AlgorithmError::Invalid(e.to_string()))
    }

    /// Accepts the best verified candidate that lowers J; `true` if the loop converged: µ ends
    /// it only after an accepted model step (Alg. 6 l. 22), since the second run's small gains
    /// at the old weights say nothing about the weights' optimum.
    fn accept(
        &mut self,
        it: &mut IprocIteration,
        hat: Evaluation,
        extra: Option<Result<Evaluation, IprocError>>,
    ) -> bool {
        let mut candidate = hat;
        let mut outcome = IterationOutcome::Accepted;
        if let Some(Ok(x)) = extra
            && x.cost < candidate.cost
        {
            candidate = x;
            outcome = IterationOutcome::AcceptedFeedforwardOnly;
        }
        let before = self.bar.cost;
        let mut converged = false;
        if candidate.cost < self.bar.cost {
            self.phase_progress = true;
            it.accepted = true;
            it.outcome = outcome;
            converged = outcome == IterationOutcome::Accepted
                && tol(candidate.cost, before) < self.settings.tolerance;
            self.bar = candidate;
        }
        converged
    }
}

/// The model's minimizer `ẑ = (m̂, θ̂)` of an iteration with what the model predicts.
struct Candidate<'m> {
    model: &'m LocalModel,
    m: &'m [f64],
    theta: &'m [f64],
    /// J̃(ẑ).
    predicted: f64,
    /// J̄ − J̃(ẑ).
    delta: f64,
}

/// The radii each phase ended with ([`IprocSettings::weight_phases`]). A phase resumes with
/// its own `(γ, η)`: they measure how far that phase's model was trusted, and the other
/// model's rejected steps say nothing about it (docs/decisions/synthesis.md §13). The first weight phase starts from
/// the joint phase's radii.
#[derive(Debug, Default)]
pub(super) struct PhaseRadii {
    pub(super) joint: Option<(f64, f64)>,
    pub(super) weights: Option<(f64, f64)>,
}

impl PhaseRadii {
    /// Leaves `phase` with radii `(γ, η)`: returns the other phase and sets its radii (the
    /// weight phase's γ is the joint phase's: `P` is frozen).
    pub(super) fn switch(&mut self, phase: Phase, gamma: &mut f64, eta: &mut f64) -> Phase {
        let (left, next) = match phase {
            Phase::Joint => (&mut self.joint, Phase::Weights),
            Phase::Weights => (&mut self.weights, Phase::Joint),
        };
        *left = Some((*gamma, *eta));
        match (next, self.joint, self.weights) {
            (Phase::Joint, Some((g, e)), _) => (*gamma, *eta) = (g, e),
            // γ is not used there (and kept, as in `next_radii`).
            (Phase::Weights, _, Some((_, e))) => *eta = e,
            _ => {}
        }
        next
    }
}

/// `(γ, η)` after an iteration: halved both when the closed loop failed (`None`, Alg. 6
/// l. 13–17), else `γ ← min(1, v(max(e_ff,γ, e_Δ,γ)) γ)`, `η ← min(1, v(e_Δ,η) η)` (6.55)–(6.56)
/// for `Some((e_γ, e_η, scale))`. In the weight phase `P̂ = P̄`: γ is kept.
pub(super) fn next_radii(
    rule: &TrustRegionSettings,
    phase: Phase,
    gamma: f64,
    eta: f64,
    errors: Option<(f64, f64, f64)>,
) -> (f64, f64) {
    let (g, e) = match errors {
        None => (0.5 * gamma, 0.5 * eta),
        Some((e_gamma, e_eta, scale)) => (
            (rule.radius_factor(e_gamma, scale) * gamma).min(1.0),
            (rule.radius_factor(e_eta, scale) * eta).min(1.0),
        ),
    };
    match phase {
        Phase::Joint => (g, e),
        Phase::Weights => (gamma, e),
    }
}

pub(super) fn report_iteration(hooks: &Hooks, it: &IprocIteration, cost: f64) {
    hooks.progress.report(&ProgressReport {
        phase: "trust_region".into(),
        step: 0,
        steps: 1,
        iteration: Some(it.iteration),
        cost: Some(cost),
        trust_region: None,
        feedback_trust_region: Some(it.clone()),
    });
}
