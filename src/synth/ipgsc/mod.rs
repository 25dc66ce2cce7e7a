//! Iterative polynomial generator-space control, iPGSC (thesis sec. 5.4, Alg. 3 and 4; spec
//! §6): per feedback step, the parameters of the PGSC template are improved by a trust-region
//! method whose cost `J` (5.42) is evaluated on the verified closed-loop reachable set over
//! the extended horizon, with the original state constraints `X` and final set `X_f` (no
//! adapted sets). The local model anchors the parameterized set `D` on the verified set of the
//! current iterate, `R̃(t, P) = R(t, P̄) ⊕ₑ D(t, P) ⊕ₑ (−D(t, P̄))` (5.44), with
//! `P = P̄ + 2γM` and `M ∈ [−1, 1]` as the PZ factors of `D` (5.45, spec A-13).
//!
//! Choices the thesis leaves open (options in api/problem.md):
//! * The initial guess (`initial_guess`) is GSC's LP mapped onto the template (spec §5.6), or
//!   PGSC's NLP started from it with the original X and X_f as constraint sets.
//! * `D` is linearized along the centre trajectory of the verified `R(t, P̄)` with the input of
//!   the law at `β = 0` (spec A-13 allows it; the model is then local to `P̄`).
//! * `R(t, P̄)` and `D` share the factors `β` of the step's parallelotope: the verified set's
//!   β are renamed to `D`'s, so the exact sum cancels `D(t, P̄)` term by term and `J̃(P̄) =
//!   J(P̄)` up to rounding.
//! * X is checked on the verified time-interval sets; in the model each time interval of `D`
//!   carries, per row of X, the verified interval set inside it with the largest support in
//!   that row (the binding one at `P̄`), which keeps the model's max over time equal to the
//!   true one at `P̄`.
//! * `X_f` is enforced only in the feedback step whose horizon reaches `t_f`.

use crate::reach::ReachError;
use crate::sets::{HPolytope, PolyZonotope, Zonotope};
use nalgebra::{DMatrix, DVector};

use crate::synth::core::closed_loop::{ClosedLoopPoly, StepLoop, closed_loop_poly};
use crate::synth::core::controller_nlp::{
    NlpData, NlpSets, PgscOptions, PgscStep, build_nlp, optimize, pgsc_step,
};
use crate::synth::core::param_reach::{ParamReachSetup, anchored, parameterized_reach};
use crate::synth::core::polynomial::{ParamZonotope, PolyMap, Template, enclose_over_factors};
use crate::synth::core::problem::{AlgorithmError, ControlProblem, Setup, csize};
use crate::synth::core::result::GeneratorSpaceResult;
use crate::synth::core::template_steps::TemplateRun;
use crate::synth::core::trust_region::{
    TrustRegionError, TrustRegionProblem, TrustRegionSettings, Verification, trust_region,
};
use crate::synth::hooks::{Hooks, ProgressReport, no_hooks};
use crate::synth::records::{NlpReport, TrustRegionIteration, TrustRegionReport};

/// Options of iPGSC.
#[derive(Debug, Clone, PartialEq)]
pub struct IpgscOptions {
    /// Template, parameterized set, NLP and closed-loop settings (as PGSC).
    pub pgsc: PgscOptions,
    pub trust_region: TrustRegionSettings,
    /// The original state constraints and final set (5.41).
    pub state_set: Option<HPolytope>,
    pub final_set: Option<HPolytope>,
    /// The parameters the trust region starts from.
    pub initial_guess: InitialGuess,
}

/// Initial guess of every feedback step (Alg. 3, l. 8: "e.g. GSC").
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InitialGuess {
    /// GSC's LP, mapped onto the template (spec §5.6).
    Gsc,
    /// PGSC's NLP started from GSC, with the original X and X_f as its constraint sets.
    Pgsc,
}

/// One feedback step's controller computation (Alg. 4) as a [`TrustRegionProblem`].
struct StepProblem<'a> {
    setup: &'a Setup,
    o: &'a IpgscOptions,
    template: &'a Template,
    rbar: &'a Zonotope,
    /// Substeps of the horizon, per feedback step.
    h: usize,
    substeps: usize,
    targets: &'a [DVector<f64>],
    weights: &'a [f64],
    input_set: &'a HPolytope,
    final_set: Option<&'a HPolytope>,
    degree: u32,
    hooks: Hooks<'a>,
    step: usize,
    steps: usize,
    seconds_reach: f64,
    seconds_param_reach: f64,
    seconds_nlp: f64,
    nlp_reports: Vec<NlpReport>,
}

impl StepProblem<'_> {
    fn n_sub(&self) -> usize {
        self.h * self.substeps
    }

    fn laws(&self, p: &[f64]) -> Vec<PolyMap> {
        let (nu, a) = (self.setup.nu, self.template.len());
        (0..self.n_sub())
            .map(|j| {
                let pm = DMatrix::from_row_slice(nu, a, &p[j * nu * a..(j + 1) * nu * a]);
                self.template.law(&pm)
            })
            .collect()
    }

    fn data(&self) -> NlpData<'_> {
        NlpData {
            targets: self.targets,
            weights: self.weights,
            zeta: self.o.pgsc.gsc.zeta,
            substeps: self.substeps,
            input_set: self.input_set,
            state_set: self.o.state_set.as_ref(),
            final_set: self.final_set,
            sigma: self.o.pgsc.gsc.sigma,
        }
    }

    /// J (5.42) of verified sets: the controller NLP with no parameters.
    fn cost(&self, cl: &ClosedLoopPoly) -> f64 {
        let fixed = |z: &PolyZonotope| enclose_over_factors(z, &[]);
        let ends = self.step_end_indices();
        let sets = NlpSets {
            step_ends: ends.iter().map(|&j| fixed(&cl.substep_ends[j])).collect(),
            inputs: cl.inputs.iter().map(fixed).collect(),
            intervals: match &self.o.state_set {
                Some(_) => cl.intervals.iter().map(|s| (fixed(s), None)).collect(),
                None => Vec::new(),
            },
            final_set: ends.last().map(|&j| fixed(&cl.substep_ends[j])),
        };
        build_nlp(0, &sets, &self.data(), None)
            .penalized_objective(&[])
            .0
    }

    /// Indices of the substeps ending a feedback step of the horizon.
    fn step_end_indices(&self) -> Vec<usize> {
        (1..=self.h).map(|k| k * self.substeps - 1).collect()
    }
}

/// The enclosure centre of a PZ (Prop. 4.4).
fn enclosure_center(z: &PolyZonotope) -> DVector<f64> {
    z.to_zonotope().center().clone()
}

impl TrustRegionProblem for StepProblem<'_> {
    type Sets = ClosedLoopPoly;
    type Error = AlgorithmError;

    fn verify(&mut self, p: &[f64]) -> Result<Verification<ClosedLoopPoly>, AlgorithmError> {
        if self.hooks.cancel.is_cancelled() {
            return Err(AlgorithmError::Cancelled { step: self.step });
        }
        self.hooks.report("closed_loop", self.step, self.steps);
        let clock = std::time::Instant::now();
        let g = &self.o.pgsc.gsc;
        let step = StepLoop {
            ext: &self.setup.ext,
            nx: self.setup.nx,
            nu: self.setup.nu,
            rbar: self.rbar,
            w: &self.setup.w,
            tc: self.setup.tc,
            reach_steps: g.reach_steps_per_substep,
        };
        let result = closed_loop_poly(&step, &self.laws(p), &g.poly, self.hooks.cancel);
        self.seconds_reach += clock.elapsed().as_secs_f64();
        match result {
            Ok(cl) => Ok(Verification::Verified {
                cost: self.cost(&cl),
                sets: cl,
            }),
            Err(ReachError::Cancelled(_)) => Err(AlgorithmError::Cancelled { step: self.step }),
            Err(e) => Ok(Verification::Failed(e.to_string())),
        }
    }

    fn minimize_model(
        &mut self,
        p_bar: &[f64],
        cl: &ClosedLoopPoly,
        radius: f64,
    ) -> Result<(Vec<f64>, f64), AlgorithmError> {
        let reach_err = |source: ReachError| AlgorithmError::from_reach(self.step, source);
        let (nx, nu, a) = (self.setup.nx, self.setup.nu, self.template.len());
        let n_sub = self.n_sub();
        self.hooks
            .report("parameterized_set", self.step, self.steps);
        let clock = std::time::Instant::now();
        // Linearization along the verified centre trajectory with the law's input at β = 0.
        let mut states = vec![self.rbar.center().clone()];
        states.extend(cl.substep_ends[..n_sub - 1].iter().map(enclosure_center));
        let inputs: Vec<DVector<f64>> = (0..n_sub)
            .map(|j| {
                let p0 = DVector::from_fn(nu, |q, _| p_bar[(j * nu + q) * a]);
                &self.template.input_center + &self.template.input_generators * p0
            })
            .collect();
        let scale = 2.0 * radius;
        let po = &self.o.pgsc;
        let d = parameterized_reach(&ParamReachSetup {
            model: &self.setup.model,
            ext: &self.setup.ext,
            nx,
            nu,
            parallelotope: self.rbar,
            template: self.template,
            reference_states: &states,
            reference_inputs: &inputs,
            substeps: self.substeps,
            substep_duration: self.setup.tc,
            reach_steps: po.param_reach_steps,
            abstraction_order: po.abstraction_order,
            degree: self.degree,
            quad_degree: self.degree.div_ceil(2),
            error_order: po.param_error_order,
            intervals: self.o.state_set.is_some(),
            param_offset: Some((p_bar, scale)),
        })
        .map_err(reach_err)?;
        let m_ids = &d.param_ids;
        let anchor =
            |r: &PolyZonotope, dz: &PolyZonotope| anchored(r, &cl.beta_ids, dz, &d.beta_ids, m_ids);
        let ends = self.step_end_indices();
        let mut step_ends = Vec::with_capacity(ends.len());
        for (k, &j) in ends.iter().enumerate() {
            step_ends.push(anchor(&cl.substep_ends[j], &d.step_ends[k]).map_err(reach_err)?);
        }
        let mut intervals = Vec::new();
        if let Some(x) = &self.o.state_set {
            // Per row of X and interval of D: the verified interval inside it with the
            // largest support in that row.
            let n_d = d.intervals.len();
            let n_r = cl.intervals.len();
            let mut chosen: Vec<Vec<(f64, usize)>> =
                vec![vec![(f64::NEG_INFINITY, usize::MAX); x.num_constraints()]; n_d];
            for (q, (_, _, z)) in cl.step.time_interval.iter().enumerate() {
                let kd = (((q as f64 + 0.5) * n_d as f64 / n_r as f64) as usize).min(n_d - 1);
                for (row, best) in chosen[kd].iter_mut().enumerate() {
                    let c = x.a().row(row).transpose();
                    let rho = c.dot(z.center()) + (c.transpose() * z.generators()).abs().sum();
                    if rho > best.0 {
                        *best = (rho, q);
                    }
                }
            }
            for (kd, rows) in chosen.iter().enumerate() {
                let mut by_set: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
                for (row, &(_, q)) in rows.iter().enumerate() {
                    if q != usize::MAX {
                        by_set.entry(q).or_default().push(row);
                    }
                }
                for (q, rows) in by_set {
                    let z = anchor(&cl.intervals[q], &d.intervals[kd]).map_err(reach_err)?;
                    intervals.push((z, Some(rows)));
                }
            }
        }
        let inputs: Vec<ParamZonotope> = d
            .inputs
            .iter()
            .map(|u| enclose_over_factors(u, m_ids))
            .collect();
        let sets = NlpSets {
            final_set: step_ends.last().cloned(),
            step_ends,
            inputs,
            intervals,
        };
        // P = P̄ + 2γM ∈ [−1, 1] ∩ P_γ(P̄): M ∈ [max(−1, (−1 − P̄)/2γ), min(1, (1 − P̄)/2γ)].
        let lo: Vec<f64> = p_bar
            .iter()
            .map(|v| ((-1.0 - v) / scale).clamp(-1.0, 0.0))
            .collect();
        let hi: Vec<f64> = p_bar
            .iter()
            .map(|v| ((1.0 - v) / scale).clamp(0.0, 1.0))
            .collect();
        let nlp = build_nlp(m_ids.len(), &sets, &self.data(), Some((lo, hi)));
        self.seconds_param_reach += clock.elapsed().as_secs_f64();
        let clock = std::time::Instant::now();
        let zero = vec![0.0; m_ids.len()];
        let (m_hat, report) = optimize(
            &nlp,
            &zero,
            &self.o.pgsc.nlp,
            self.hooks,
            self.step,
            self.steps,
        )
        .ok_or(AlgorithmError::Cancelled { step: self.step })?;
        self.seconds_nlp += clock.elapsed().as_secs_f64();
        let predicted = report.objective;
        self.nlp_reports.push(report);
        let p_hat: Vec<f64> = p_bar
            .iter()
            .zip(&m_hat)
            .map(|(pb, m)| (pb + scale * m).clamp(-1.0, 1.0))
            .collect();
        Ok((p_hat, predicted))
    }
}

/// Runs iPGSC (Alg. 3).
pub fn ipgsc(
    p: &ControlProblem,
    o: &IpgscOptions,
) -> Result<(GeneratorSpaceResult, Vec<TrustRegionReport>), AlgorithmError> {
    no_hooks(|h| ipgsc_with(p, o, h))
}

/// [`ipgsc`] with progress reports (one `"trust_region"` report per iteration) and
/// cancellation (between iterations and inside every reachability run and NLP).
pub fn ipgsc_with(
    p: &ControlProblem,
    o: &IpgscOptions,
    hooks: Hooks,
) -> Result<(GeneratorSpaceResult, Vec<TrustRegionReport>), AlgorithmError> {
    let po = &o.pgsc;
    let g = &po.gsc;
    o.trust_region
        .validate()
        .map_err(|(f, m)| AlgorithmError::Invalid(format!("trust_region.{f}: {m}")))?;
    let mut run = TemplateRun::start(p, po, hooks)?;
    let (nu, ts) = (run.setup.nu, run.setup.ts);
    let mut history = Vec::with_capacity(p.steps);
    let mut start = p.initial_set.clone();
    for i in 0..p.steps {
        let st = run.begin_step(p, g, i, &start, hooks)?;
        // GSC initial guess (spec §5.6), with the adapted sets if any were given.
        let mut p0 = run.gsc_guess(p, g, i, &st, hooks)?;
        let final_set = if i + st.h == p.steps {
            o.final_set.as_ref()
        } else {
            None
        };
        if o.initial_guess == InitialGuess::Pgsc {
            let (pp, report, secs_param, secs_nlp) = pgsc_step(
                &PgscStep {
                    setup: &run.setup,
                    options: po,
                    template: &run.template,
                    parallelotope: &st.rbar,
                    reference_states: &run.reference.states[..st.h * p.substeps],
                    reference_inputs: &run.reference.inputs[..st.h * p.substeps],
                    degree: run.degree,
                    data: NlpData {
                        targets: &st.targets,
                        weights: &st.weights,
                        zeta: g.zeta,
                        substeps: p.substeps,
                        input_set: &p.input_set,
                        state_set: o.state_set.as_ref(),
                        final_set,
                        sigma: g.sigma,
                    },
                },
                &p0,
                hooks,
                i,
                p.steps,
            )?;
            run.out.seconds_param_reach += secs_param;
            run.out.seconds_nlp += secs_nlp;
            run.out.optimizations.push(report);
            p0 = pp;
        }
        let mut problem = StepProblem {
            setup: &run.setup,
            o,
            template: &run.template,
            rbar: &st.rbar,
            h: st.h,
            substeps: p.substeps,
            targets: &st.targets,
            weights: &st.weights,
            input_set: &p.input_set,
            final_set,
            degree: run.degree,
            hooks,
            step: i,
            steps: p.steps,
            seconds_reach: 0.0,
            seconds_param_reach: 0.0,
            seconds_nlp: 0.0,
            nlp_reports: Vec::new(),
        };
        let mut report = |it: &TrustRegionIteration| {
            hooks.progress.report(&ProgressReport {
                phase: "trust_region".into(),
                step: i,
                steps: p.steps,
                iteration: Some(it.iteration),
                cost: Some(it.cost_after.unwrap_or(it.cost_before)),
                trust_region: Some(it.clone()),
                feedback_trust_region: None,
            });
        };
        let outcome = trust_region(&mut problem, p0, &o.trust_region, &mut report);
        run.out.seconds_reach += problem.seconds_reach;
        run.out.seconds_param_reach += problem.seconds_param_reach;
        run.out.seconds_nlp += problem.seconds_nlp;
        run.out.optimizations.append(&mut problem.nlp_reports);
        let outcome = outcome.map_err(|e| match e {
            TrustRegionError::Problem(e) => e,
            TrustRegionError::InitialGuess(why) => AlgorithmError::Reach {
                step: i,
                source: ReachError::Invalid(format!(
                    "the closed loop of the initial guess failed: {why}"
                )),
            },
        })?;
        history.push(TrustRegionReport {
            initial_cost: outcome.initial_cost,
            cost: outcome.cost,
            status: outcome.status,
            iterations: outcome.history.clone(),
        });
        // The first feedback step of the verified horizon is the step's closed loop.
        let a = run.template.len();
        let params: Vec<DMatrix<f64>> = (0..p.substeps)
            .map(|j| {
                DMatrix::from_row_slice(nu, a, &outcome.parameters[j * nu * a..(j + 1) * nu * a])
            })
            .collect();
        let cl = first_step(&outcome.sets, p.substeps, g.reach_steps_per_substep);
        start = run
            .out
            .record_step(i as f64 * ts, &p.input_set, st.rbar, params, cl);
    }
    let mut out = run.out;
    out.csize = csize(out.step_end_sets.last().expect("steps ≥ 1"), &p.target);
    Ok((out, history))
}

/// The first `substeps` substeps of a verified horizon (the closed loop of the step itself:
/// reachability is causal, so these sets equal a run over the step alone).
fn first_step(
    cl: &ClosedLoopPoly,
    substeps: usize,
    reach_steps: usize,
) -> crate::synth::core::closed_loop::ClosedLoopStep {
    let mut step = cl.step.clone();
    step.time_interval.truncate(substeps * reach_steps);
    step.inputs.truncate(substeps);
    let end = cl.substep_ends[substeps - 1].to_zonotope();
    step.end = end;
    step
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The anchored model at `M = 0` is the verified set, and it moves with `D`.
    #[test]
    fn anchored_model_equals_the_anchor_at_zero() {
        let ids_r = [11u64, 12];
        let ids_d = [21u64, 22];
        let m = [31u64];
        // R = [1 + β₁ + 0.5 β₁β₂; 2 + β₂²] + independent 0.1.
        let r = PolyZonotope::new(
            DVector::from_column_slice(&[1.0, 2.0]),
            DMatrix::from_row_slice(2, 3, &[1.0, 0.5, 0.0, 0.0, 0.0, 1.0]),
            DMatrix::from_row_slice(2, 1, &[0.1, 0.0]),
            DMatrix::from_row_slice(2, 3, &[1, 1, 0, 0, 1, 2]),
            ids_r.to_vec(),
        )
        .unwrap();
        // D = [0.9 + β₁ + M β₁; 2 + 0.3 M + M β₂].
        let d = PolyZonotope::new(
            DVector::from_column_slice(&[0.9, 2.0]),
            DMatrix::from_row_slice(2, 4, &[1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.3, 1.0]),
            DMatrix::zeros(2, 0),
            DMatrix::from_row_slice(3, 4, &[1, 1, 0, 0, 0, 0, 0, 1, 0, 1, 1, 1]),
            vec![21, 22, 31],
        )
        .unwrap();
        let z = anchored(&r, &ids_r, &d, &ids_d, &m).unwrap();
        let (c0, g0) = z.eval(&[0.0]);
        let rz = r.to_zonotope();
        assert!((c0 - rz.center()).amax() < 1e-15);
        let sum = |g: &DMatrix<f64>| g.abs().sum();
        assert!((sum(&g0) - sum(rz.generators())).abs() < 1e-15);
        // At M = 0.5 the β₁ generator grows by 0.5 and the centre by 0.15 in x₂.
        let (c, g) = z.eval(&[0.5]);
        assert!((c[1] - rz.center()[1] - 0.15).abs() < 1e-15);
        assert!((sum(&g) - sum(rz.generators()) - 1.0).abs() < 1e-12);
    }
}
