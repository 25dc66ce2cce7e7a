//! `verify`: the closed loop of a controller document simulated from sampled initial states
//! (vertices included) and checked against its verified sets and constraints.

use crate::dynamics::InputLaw;
use crate::sets::{HPolytope, Set, Zonotope};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::SynthError;
use super::document::ControllerDocument;
use super::validate::{as_polytope, optional_polytope};
use crate::dynamics::{ModelError, SimError};
use crate::sets::SetError;
use crate::synth::LawError;

/// Why [`closed_loop_samples`] or [`verify`] could not run (a violation found is no error: it
/// is in the [`VerifyReport`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SampleError {
    /// The document's model does not compile.
    #[error("model: {0}")]
    Model(#[from] ModelError),
    /// A set of the document's problem cannot be used (`input_set: …`).
    #[error("{0}")]
    Problem(#[from] SynthError),
    /// Sampling X(0) or W, a membership or a constraint evaluation failed.
    #[error("{0}")]
    Set(#[from] SetError),
    /// The document's online law failed at a sampled state.
    #[error("{0}")]
    Law(#[from] LawError),
    /// The closed loop's simulation failed.
    #[error("{0}")]
    Simulation(#[from] SimError),
    /// A time-interval set that is not a zonotope (the documents hold zonotopes).
    #[error("time-interval set of type {0}")]
    TimeIntervalSet(&'static str),
}

/// Outcome of [`verify`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerifyReport {
    pub samples: usize,
    pub checked_states: usize,
    pub checked_inputs: usize,
    /// Largest factor norm of a sampled state in the zonotope covering its time (≤ 1 inside;
    /// an upper bound from the minimum-2-norm factors where that bound is already ≤ 1).
    pub worst_set_norm: f64,
    /// Largest input-constraint violation (≤ 0 inside).
    pub worst_input_violation: f64,
    /// Largest state-constraint / final-set violation (≤ 0 inside), if those sets are given.
    pub worst_state_violation: Option<f64>,
    pub worst_final_violation: Option<f64>,
    /// The first violations found (at most 20), human-readable.
    pub violations: Vec<String>,
}

/// One sampled state of [`verify`] against the time-interval sets covering `t` and X.
#[allow(clippy::type_complexity)]
fn check_sampled_state(
    report: &mut VerifyReport,
    sets: &[(
        f64,
        f64,
        Zonotope,
        crate::sets::IntervalBox,
        crate::sets::containment::FactorNormBound,
    )],
    x_set: Option<&HPolytope>,
    run: usize,
    t: f64,
    xt: &DVector<f64>,
) -> Result<(), SampleError> {
    let note = |r: &mut VerifyReport, msg: String| {
        if r.violations.len() < 20 {
            r.violations.push(msg);
        }
    };
    let mut best = f64::INFINITY;
    for (a, b, z, hull, bound) in sets {
        if *a <= t + 1e-12 && t <= *b + 1e-12 {
            // Box hull (necessary), minimum-2-norm factors (sufficient), LP (exact).
            let norm = if !hull.contains_point_tol(xt, 1e-9) {
                f64::INFINITY
            } else if let Some(u) = bound.upper(xt).filter(|u| *u <= 1.0) {
                u
            } else if bound.shows_inside(z, xt, 30) {
                1.0
            } else {
                z.factor_norm_of(xt)?
            };
            best = best.min(norm);
            if best <= 1.0 {
                break;
            }
        }
    }
    report.checked_states += 1;
    if best > report.worst_set_norm {
        report.worst_set_norm = best;
    }
    if best > 1.0 + 1e-7 {
        note(
            report,
            format!(
                "sample {run}: x({t}) = {:?} outside the verified set",
                xt.as_slice()
            ),
        );
    }
    if let (Some(xs), Some(w)) = (x_set, report.worst_state_violation.as_mut()) {
        let v = xs.max_violation(xt)?;
        *w = w.max(v);
        if v > 1e-9 {
            note(
                report,
                format!("sample {run}: x({t}) violates X by {v:.3e}"),
            );
        }
    }
    Ok(())
}

/// What [`closed_loop_samples`] reports, in the order it happens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SampleEvent<'a> {
    /// Run `run` is at state `x` at time `t` (24 reports per step or per substep with a
    /// continuous feedback, both ends included).
    State {
        run: usize,
        t: f64,
        x: &'a DVector<f64>,
    },
    /// Run `run` applies input `u` at time `t` (once per substep, or at every state report
    /// with a continuous feedback).
    Input { run: usize, t: f64, u: &'a [f64] },
    /// Run `run` ends at `x` (time t_f).
    Final { run: usize, x: &'a [f64] },
}

/// Closed-loop random simulation of a controller document with DOPRI5: `samples` initial
/// states from X(0) (vertices among them), piecewise-constant disturbances from W with
/// extreme values, the online law of the document (api/controller.md). `visit` sees every
/// state, input and final state; an error it returns stops the simulation and is returned (the
/// simulation's own errors become the visitor's error type through `From<SampleError>`).
pub fn closed_loop_samples<E: From<SampleError>>(
    doc: &ControllerDocument,
    samples: usize,
    seed: u64,
    mut visit: impl FnMut(SampleEvent<'_>) -> Result<(), E>,
) -> Result<(), E> {
    use crate::dynamics::{
        IntegratorSettings, PiecewiseConstant, random_piecewise_constant, simulate,
    };
    let p = &doc.problem;
    let model = p.model.compile().map_err(SampleError::from)?;
    let dims = crate::dynamics::Model::dims(&model);
    let mut rng = crate::rng::SplitMix64::new(seed);
    let x0s = p
        .initial_set
        .sample(&mut rng, samples, 0.4)
        .map_err(SampleError::from)?;
    let c = &doc.controller;
    let tracking_model = doc.controller.continuous_feedback.as_ref().map(|_| &model);
    for (run, x0) in x0s.iter().enumerate() {
        let mut x = x0.iter().cloned().collect::<Vec<f64>>();
        if let Some(model) = tracking_model {
            // ROC, iPROC: the continuous law along the run, x_ff integrated as online.
            let tf = c.step_duration;
            let law = doc.tracking_law(model, &x, tf).map_err(SampleError::from)?;
            let w = match &p.disturbance_set {
                Some(s) => {
                    random_piecewise_constant(s, 0.0, tf, (1 + run % 6) * c.substeps, 0.7, &mut rng)
                        .map_err(SampleError::from)?
                }
                None => PiecewiseConstant::constant(0.0, vec![0.0; dims.disturbances]),
            };
            let tr = simulate(model, &x, &law, &w, 0.0, tf, &IntegratorSettings::default())
                .map_err(SampleError::from)?;
            let checks = 24 * c.substeps;
            let mut u = vec![0.0; dims.inputs];
            for k in 0..=checks {
                let t = tf * k as f64 / checks as f64;
                let xt = DVector::from_vec(tr.at(t));
                visit(SampleEvent::State { run, t, x: &xt })?;
                law.input(t.min(tf.next_down()), xt.as_slice(), &mut u);
                visit(SampleEvent::Input { run, t, u: &u })?;
            }
            x = tr.final_state().to_vec();
        } else {
            for i in 0..c.steps {
                let t0 = i as f64 * c.step_duration;
                let t1 = t0 + c.step_duration;
                let mut values = Vec::with_capacity(c.substeps);
                for j in 0..c.substeps {
                    let t = t0 + (j as f64 + 0.5) * c.substep_duration;
                    let u = doc.feedforward(t, &x).map_err(SampleError::from)?;
                    visit(SampleEvent::Input { run, t, u: &u })?;
                    values.push(u);
                }
                let signal = PiecewiseConstant {
                    times: (0..c.substeps)
                        .map(|j| t0 + j as f64 * c.substep_duration)
                        .collect(),
                    values,
                };
                let w = match &p.disturbance_set {
                    Some(s) => random_piecewise_constant(s, t0, t1, 1 + run % 6, 0.7, &mut rng)
                        .map_err(SampleError::from)?,
                    None => PiecewiseConstant::constant(t0, vec![0.0; dims.disturbances]),
                };
                let tr = simulate(
                    &model,
                    &x,
                    &signal,
                    &w,
                    t0,
                    t1,
                    &IntegratorSettings::default(),
                )
                .map_err(SampleError::from)?;
                for k in 0..=24 {
                    let t = t0 + c.step_duration * k as f64 / 24.0;
                    let xt = DVector::from_vec(tr.at(t));
                    visit(SampleEvent::State { run, t, x: &xt })?;
                }
                x = tr.final_state().to_vec();
            }
        }
        visit(SampleEvent::Final { run, x: &x })?;
    }
    Ok(())
}

/// Checks a controller document by [`closed_loop_samples`]: every sampled state against the
/// time-interval set covering its time (exact zonotope membership) and X, every input against
/// U, every final state against X_f.
pub fn verify(
    doc: &ControllerDocument,
    samples: usize,
    seed: u64,
) -> Result<VerifyReport, SampleError> {
    let p = &doc.problem;
    let u_set = as_polytope("input_set", &p.input_set)?;
    let x_set = optional_polytope("state_constraints", &p.state_constraints)?;
    let xf_set = optional_polytope("final_set", &p.final_set)?;
    // Box hulls computed once: the cheap pre-check before each membership LP.
    #[allow(clippy::type_complexity)]
    let sets: Vec<(
        f64,
        f64,
        Zonotope,
        crate::sets::IntervalBox,
        crate::sets::containment::FactorNormBound,
    )> = doc
        .time_interval_sets
        .iter()
        .map(|s| match &s.set {
            Set::Zonotope(z) => Ok((
                s.t[0],
                s.t[1],
                z.clone(),
                z.interval_hull(),
                crate::sets::containment::FactorNormBound::new(z),
            )),
            other => Err(SampleError::TimeIntervalSet(other.type_name())),
        })
        .collect::<Result<_, _>>()?;
    let mut report = VerifyReport {
        samples,
        checked_states: 0,
        checked_inputs: 0,
        worst_set_norm: 0.0,
        worst_input_violation: f64::NEG_INFINITY,
        worst_state_violation: x_set.as_ref().map(|_| f64::NEG_INFINITY),
        worst_final_violation: xf_set.as_ref().map(|_| f64::NEG_INFINITY),
        violations: Vec::new(),
    };
    let note = |r: &mut VerifyReport, msg: String| {
        if r.violations.len() < 20 {
            r.violations.push(msg);
        }
    };
    closed_loop_samples(doc, samples, seed, |event| {
        match event {
            SampleEvent::State { run, t, x } => {
                check_sampled_state(&mut report, &sets, x_set.as_ref(), run, t, x)?
            }
            SampleEvent::Input { run, t, u } => {
                let viol = u_set.max_violation(&DVector::from_column_slice(u))?;
                report.worst_input_violation = report.worst_input_violation.max(viol);
                report.checked_inputs += 1;
                if viol > 1e-9 {
                    note(
                        &mut report,
                        format!("sample {run}: u = {u:?} at t = {t} violates U by {viol:.3e}"),
                    );
                }
            }
            SampleEvent::Final { run, x } => {
                if let (Some(xf), Some(w)) = (&xf_set, report.worst_final_violation.as_mut()) {
                    let v = xf.max_violation(&DVector::from_column_slice(x))?;
                    *w = w.max(v);
                    if v > 1e-9 {
                        note(
                            &mut report,
                            format!("sample {run}: x(t_f) violates X_f by {v:.3e}"),
                        );
                    }
                }
            }
        }
        Ok::<(), SampleError>(())
    })?;
    Ok(report)
}
