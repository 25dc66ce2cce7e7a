//! The evaluation context of a run: verified closed loops at `(P, θ)` with their cost (6.16)
//! and the parts the local model is built from, the weight poll, and the model's construction.

use std::sync::atomic::{AtomicUsize, Ordering};

use super::deviation_model::{DeviationModel, DeviationSubstep};
use super::error::IprocError;
use crate::dynamics::{IntegratorSettings, Model, PiecewiseConstant, simulate};
use crate::reach::lin::InputSet;
use crate::sets::{HPolytope, Zonotope};
use crate::synth::core::closed_loop::pz_rows;
use crate::synth::core::controller_nlp::NlpBuilder;
use crate::synth::core::param_reach::{ParamReachSetup, anchored, parameterized_reach};
use crate::synth::core::polynomial::{PolyMap, Template, enclose_over_factors};
use crate::synth::core::problem::{ControlProblem, Setup};
use crate::synth::feedback::{
    FeedbackError, FeedbackLoop, FeedbackLoopInput, FeedbackSystem, LinearPair,
    MAX_STEPS_PER_INTERVAL, box_norm, closed_loop_margins, feedback_closed_loop,
    feedforward_and_deviation, linearize_for_gains, lqr_gains, reach_steps_for_gains, weights_of,
};
use crate::synth::hooks::Cancel;
use crate::synth::records::Phase;
use nalgebra::{DMatrix, DVector};
use std::cell::RefCell;
use std::collections::BTreeMap;

use super::model::{LocalModel, ModelRow, ModelRows, raw_supports};
use super::nlp::{IprocNlp, STEP_BUDGET_SHARE, SmoothTerm, TermKey};
use super::secants::Secants;
use super::settings::{DeviationShape, IprocOptions, MAX_MODEL_GENERATORS};

/// The result of [`Context::weight_poll`].
pub(super) struct WeightPoll {
    pub(super) best: Option<Evaluation>,
    /// Per probe: θ and J (`None`: the closed loop failed).
    pub(super) probes: Vec<(Vec<f64>, Option<f64>)>,
}

/// Everything shared by the evaluations of a run.
pub(super) struct Context<'a> {
    pub(super) p: &'a ControlProblem,
    pub(super) o: &'a IprocOptions,
    pub(super) setup: Setup,
    pub(super) system: FeedbackSystem,
    pub(super) x0: Zonotope,
    pub(super) template: Template,
    /// W with the tracking error `e` appended.
    pub(super) w: InputSet,
    /// `W̄ = Ê(W)` (Th. 4.1).
    pub(super) w_shape: DMatrix<f64>,
    pub(super) tc: f64,
    pub(super) mc: usize,
    pub(super) md: usize,
    /// The reach-step budget per controller interval in force: `feedback.max_reach_steps`,
    /// raised by the driver up to `feedback.max_reach_steps_limit` while the iterate misses a
    /// constraint (read by the evaluations, which may run on other threads).
    pub(super) max_reach_steps: AtomicUsize,
}

impl Context<'_> {
    /// The reach-step budget in force.
    pub(super) fn reach_step_budget(&self) -> usize {
        self.max_reach_steps.load(Ordering::Relaxed)
    }

    /// Puts `steps` in force for the evaluations that follow.
    pub(super) fn set_reach_step_budget(&self, steps: usize) {
        self.max_reach_steps.store(steps, Ordering::Relaxed);
    }
}

/// One reach interval of a verified closed loop, split as (6.31).
pub(super) struct IntervalParts {
    pub(super) mid: f64,
    pub(super) interval: usize,
    pub(super) ff: Zonotope,
    pub(super) dev: Zonotope,
    /// `K^{(j)} Z_Δx ⊕ K^{(j)}·E_ε`.
    pub(super) dev_input: Zonotope,
}

/// The terms of J (6.37) of a verified closed loop.
pub(super) struct Parts {
    pub(super) intervals: Vec<IntervalParts>,
    pub(super) ff_end: Zonotope,
    pub(super) dev_end: Zonotope,
    /// `Ẑ(u_ff^{(j)})` per interval.
    pub(super) feedforward_inputs: Vec<Zonotope>,
}

/// A verified iterate.
pub(super) struct Evaluation {
    pub(super) p: Vec<f64>,
    pub(super) theta: Vec<f64>,
    /// `x_ff` at β = 0 at the `m_d`-substep boundaries, and the law's inputs at β = 0.
    pub(super) nominal: Vec<DVector<f64>>,
    pub(super) inputs: Vec<DVector<f64>>,
    pub(super) systems: Vec<LinearPair>,
    pub(super) gains: Vec<DMatrix<f64>>,
    pub(super) closed_loop: FeedbackLoop,
    pub(super) parts: Parts,
    pub(super) cost: f64,
    pub(super) margins: (f64, Option<f64>, Option<f64>),
}

/// `x_ff` at β = 0 at the `m_d`-substep boundaries and the law's inputs at β = 0.
pub(super) struct CentreTrajectory {
    pub(super) states: Vec<DVector<f64>>,
    pub(super) inputs: Vec<DVector<f64>>,
}

/// `ρ(l, Z) = lᵀc + ‖lᵀG‖₁`.
pub(super) fn support(z: &Zonotope, l: &DVector<f64>) -> f64 {
    l.dot(z.center()) + (l.transpose() * z.generators()).abs().sum()
}

pub(super) fn row_of(hp: &HPolytope, r: usize) -> DVector<f64> {
    hp.a().row(r).transpose()
}

impl Context<'_> {
    pub(super) fn nx(&self) -> usize {
        self.setup.nx
    }
    pub(super) fn nu(&self) -> usize {
        self.setup.nu
    }

    pub(super) fn laws(&self, p: &[f64]) -> Vec<PolyMap> {
        let (nu, a) = (self.nu(), self.template.len());
        (0..self.mc)
            .map(|j| {
                let pm = DMatrix::from_row_slice(nu, a, &p[j * nu * a..(j + 1) * nu * a]);
                self.template.law(&pm)
            })
            .collect()
    }

    pub(super) fn parameter_matrices(&self, p: &[f64]) -> Vec<DMatrix<f64>> {
        let (nu, a) = (self.nu(), self.template.len());
        (0..self.mc)
            .map(|j| DMatrix::from_row_slice(nu, a, &p[j * nu * a..(j + 1) * nu * a]))
            .collect()
    }

    /// `x_ff` of the centre (β = 0) at `k·t_c/m_d`, `k = 0..=m_c m_d`, and the inputs.
    pub(super) fn nominal(&self, laws: &[PolyMap]) -> Result<CentreTrajectory, IprocError> {
        let l = self.x0.num_generators();
        let nw = self.setup.model.dims().disturbances;
        let mut x = self.x0.center().clone();
        let mut states = vec![x.clone()];
        let mut inputs = Vec::with_capacity(self.mc);
        for (j, law) in laws.iter().enumerate() {
            let u = law.eval(&vec![0.0; l]);
            let traj = simulate(
                &self.setup.model,
                x.as_slice(),
                &PiecewiseConstant::constant(0.0, u.iter().cloned().collect()),
                &PiecewiseConstant::constant(0.0, vec![0.0; nw]),
                0.0,
                self.tc,
                &IntegratorSettings::default(),
            )
            .map_err(|source| IprocError::CentreTrajectory {
                interval: j,
                source,
            })?;
            for k in 1..=self.md {
                states.push(DVector::from_vec(
                    traj.at(k as f64 * self.tc / self.md as f64),
                ));
            }
            x = states.last().expect("one state per substep").clone();
            inputs.push(u);
        }
        Ok(CentreTrajectory { states, inputs })
    }

    /// The verified closed loop at `(P, θ)` and its cost J (6.37).
    pub(super) fn evaluate(
        &self,
        p: &[f64],
        theta: &[f64],
        cancel: &Cancel,
    ) -> Result<Evaluation, IprocError> {
        let (nx, mc, md) = (self.nx(), self.mc, self.md);
        let laws = self.laws(p);
        let CentreTrajectory {
            states: nominal,
            inputs,
        } = self.nominal(&laws)?;
        let points: Vec<_> = (0..mc)
            .map(|j| {
                (
                    (&nominal[j * md] + &nominal[(j + 1) * md]) * 0.5,
                    inputs[j].clone(),
                )
            })
            .collect();
        let systems = linearize_for_gains(&self.setup.model, &points)?;
        let (q, r) = weights_of(theta, nx);
        let gains = lqr_gains(&systems, &q, &r)?;
        let g = &self.o.pgsc.gsc;
        let steps = reach_steps_for_gains(
            &systems,
            &gains,
            self.tc,
            g.reach_steps_per_substep,
            self.reach_step_budget(),
        )?;
        let models = gains
            .iter()
            .map(|k| self.system.compile(k))
            .collect::<Result<Vec<_>, _>>()?;
        let cl = feedback_closed_loop(
            &FeedbackLoopInput {
                system: &self.system,
                models: &models,
                gains: &gains,
                x0: &self.x0,
                laws: &laws,
                w: &self.w,
                eps: &self.o.feedback.tracking_tolerance,
                tc: self.tc,
                reach_steps: &steps,
                opts: &g.poly,
            },
            cancel,
        )
        .map_err(FeedbackError::Reach)?;
        let parts = self.parts(&cl, &laws, &gains)?;
        let margins = closed_loop_margins(
            &cl,
            &self.p.input_set,
            self.o.feedback.state_set.as_ref(),
            self.o.feedback.final_set.as_ref(),
        );
        let cost = self.cost(&parts);
        Ok(Evaluation {
            p: p.to_vec(),
            theta: theta.to_vec(),
            nominal,
            inputs,
            systems,
            gains,
            closed_loop: cl,
            parts,
            cost,
            margins,
        })
    }

    pub(super) fn parts(
        &self,
        cl: &FeedbackLoop,
        laws: &[PolyMap],
        gains: &[DMatrix<f64>],
    ) -> Result<Parts, crate::reach::ReachError> {
        let nx = self.nx();
        let eps = DMatrix::from_diagonal(&self.o.feedback.tracking_tolerance);
        let mut intervals = Vec::with_capacity(cl.interval_states.len());
        for ((a, b, _), set) in cl.time_interval.iter().zip(&cl.interval_states) {
            let mid = 0.5 * (a + b);
            let j = ((mid / self.tc) as usize).min(self.mc - 1);
            let (ff, dev) = feedforward_and_deviation(set, nx)?;
            let k = &gains[j];
            let tracking = Zonotope::new(DVector::zeros(self.nu()), k * &eps)?;
            let dev_input = dev.linear_map(k)?.minkowski_sum(&tracking)?;
            intervals.push(IntervalParts {
                mid,
                interval: j,
                ff,
                dev,
                dev_input,
            });
        }
        let (ff_end, dev_end) =
            feedforward_and_deviation(cl.point_states.last().expect("≥ 1 step"), nx)?;
        let feedforward_inputs = laws
            .iter()
            .map(|law| law_zonotope(law, &cl.beta_ids))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Parts {
            intervals,
            ff_end,
            dev_end,
            feedforward_inputs,
        })
    }

    /// J (6.37) with ζ = 0: the feedforward end set's distance and size, the deviation's box
    /// norm, and σ times the violations of the separated supports (6.32)–(6.36).
    pub(super) fn cost(&self, parts: &Parts) -> f64 {
        let target = &self.p.target;
        let objective = (parts.ff_end.center() - target).abs().sum()
            + parts.ff_end.generators().abs().sum()
            + box_norm(&parts.dev_end);
        let u = &self.p.input_set;
        let mut penalty = 0.0;
        for r in 0..u.num_constraints() {
            let l = row_of(u, r);
            let worst = parts
                .intervals
                .iter()
                .map(|s| {
                    support(&parts.feedforward_inputs[s.interval], &l) + support(&s.dev_input, &l)
                })
                .fold(f64::NEG_INFINITY, f64::max);
            penalty += (worst - u.b()[r]).max(0.0);
        }
        if let Some(x) = &self.o.feedback.state_set {
            for r in 0..x.num_constraints() {
                let l = row_of(x, r);
                let worst = parts
                    .intervals
                    .iter()
                    .map(|s| support(&s.ff, &l) + support(&s.dev, &l))
                    .fold(f64::NEG_INFINITY, f64::max);
                penalty += (worst - x.b()[r]).max(0.0);
            }
        }
        if let Some(xf) = &self.o.feedback.final_set {
            for r in 0..xf.num_constraints() {
                let l = row_of(xf, r);
                let rho = support(&parts.ff_end, &l) + support(&parts.dev_end, &l);
                penalty += (rho - xf.b()[r]).max(0.0);
            }
        }
        objective + self.o.feedback.sigma * penalty
    }

    /// The value of the deviation term `key` (direction `dir`) in the verified `parts`, as the
    /// model's anchors are taken in [`Self::build_model`].
    pub(super) fn term_actual(
        &self,
        key: TermKey,
        dir: &DVector<f64>,
        parts: &Parts,
    ) -> Option<f64> {
        let in_substep = |k: usize| {
            parts
                .intervals
                .iter()
                .filter(move |s| self.substep_of(s.mid) == k)
        };
        match key {
            TermKey::Objective { .. } | TermKey::Final { .. } => Some(support(&parts.dev_end, dir)),
            TermKey::Input { substep, .. } => in_substep(substep)
                .map(|s| support(&s.dev_input, dir))
                .reduce(f64::max),
            TermKey::State { substep, .. } => in_substep(substep)
                .map(|s| {
                    (
                        support(&s.ff, dir) + support(&s.dev, dir),
                        support(&s.dev, dir),
                    )
                })
                .reduce(|a, b| if b.0 > a.0 { b } else { a })
                .map(|(_, dev)| dev),
        }
    }

    /// [`Self::term_actual`] of every term of `model` in the verified `parts`.
    pub(super) fn term_actuals(&self, model: &IprocNlp, parts: &Parts) -> Vec<Option<f64>> {
        model
            .rows
            .terms
            .iter()
            .map(|term| self.term_actual(term.key, &term.dir, parts))
            .collect()
    }

    /// The probes of a weight poll at `bar` ([`IprocSettings::poll_max_weights`]): the
    /// neighbours `θ̄ ± h e_i` (clamped to the bounds) with `P̄`, on `threads` threads. Returns
    /// the best verified probe below J̄ and, per probe, its θ and J (`None`: the closed loop
    /// failed).
    pub(super) fn weight_poll(
        &self,
        bar: &Evaluation,
        threads: usize,
        cancel: &Cancel,
    ) -> WeightPoll {
        let s = &self.o.settings;
        let nx = self.nx();
        let lo: Vec<f64> = (0..bar.theta.len())
            .map(|a| s.log_bounds(a, nx)[0])
            .collect();
        let hi: Vec<f64> = (0..bar.theta.len())
            .map(|a| s.log_bounds(a, nx)[1])
            .collect();
        // Steps the bounds clamp below h/8 are left out (at a bound they would probe the
        // iterate's own noise).
        let points: Vec<Vec<f64>> =
            crate::synth::feedback::poll_points(&bar.theta, s.poll_step, &lo, &hi, None)
                .into_iter()
                .filter(|y| {
                    let moved = y.iter().zip(&bar.theta).map(|(a, b)| (a - b).abs());
                    moved.fold(0.0, f64::max) >= s.poll_step / 8.0
                })
                .collect();
        let threads = threads.clamp(1, points.len().max(1));
        // Probe k of round `lo..hi` runs on thread k mod threads; each thread keeps only its
        // best evaluation.
        let run = |t: usize, lo: usize, hi: usize| {
            let mut best: Option<(usize, Evaluation)> = None;
            let mut probes = Vec::new();
            for (k, theta) in points.iter().enumerate() {
                if k % threads != t || k < lo || k >= hi {
                    continue;
                }
                match self.evaluate(&bar.p, theta, cancel) {
                    Ok(e) => {
                        probes.push((k, Some(e.cost)));
                        if e.cost < bar.cost && best.as_ref().is_none_or(|(_, b)| e.cost < b.cost) {
                            best = Some((k, e));
                        }
                    }
                    Err(_) => probes.push((k, None)),
                }
            }
            (best, probes)
        };
        // Rounds of `poll_round` probes (0: one round), each over the threads.
        let round = match s.poll_round {
            0 => points.len().max(1),
            n => n,
        };
        let mut results: Vec<_> = Vec::new();
        let mut lo = 0;
        while lo < points.len() {
            let hi = (lo + round).min(points.len());
            let round_results: Vec<_> = if threads == 1 {
                vec![run(0, lo, hi)]
            } else {
                std::thread::scope(|sc| {
                    let handles: Vec<_> = (0..threads)
                        .map(|t| sc.spawn(move || run(t, lo, hi)))
                        .collect();
                    handles
                        .into_iter()
                        .map(|h| h.join().expect("no panics in evaluate"))
                        .collect()
                })
            };
            let found = round_results.iter().any(|(b, _)| b.is_some());
            results.extend(round_results);
            lo = hi;
            if found || cancel.is_cancelled() {
                break;
            }
        }
        // The lowest cost, the first probe on ties, and the probes in order: the result does
        // not depend on the thread count.
        let mut best: Option<(usize, Evaluation)> = None;
        let mut probes: Vec<(usize, Option<f64>)> = Vec::new();
        for (b, p) in results {
            probes.extend(p);
            if let Some((k, b)) = b
                && best
                    .as_ref()
                    .is_none_or(|(j, x)| (b.cost, k) < (x.cost, *j))
            {
                best = Some((k, b));
            }
        }
        probes.sort_by_key(|(k, _)| *k);
        WeightPoll {
            best: best.map(|(_, e)| e),
            probes: probes
                .into_iter()
                .map(|(k, a)| (points[k].clone(), a))
                .collect(),
        }
    }

    /// `m_d`-substep of a time.
    pub(super) fn substep_of(&self, t: f64) -> usize {
        ((t / (self.tc / self.md as f64)) as usize).min(self.mc * self.md - 1)
    }

    /// The deviation model at `z̄`: gains at `bar`'s points, `m_c m_d` substeps along its
    /// centre trajectory.
    pub(super) fn deviation_model(&self, bar: &Evaluation) -> Result<DeviationModel, IprocError> {
        let (md, nw) = (self.md, self.setup.model.dims().disturbances);
        let mut substeps = Vec::with_capacity(self.mc * md);
        for k in 0..self.mc * md {
            let j = k / md;
            let x = (&bar.nominal[k] + &bar.nominal[k + 1]) * 0.5;
            let mut z: Vec<f64> = x.iter().cloned().collect();
            z.extend(bar.inputs[j].iter());
            z.extend(std::iter::repeat_n(0.0, nw));
            let jac = self
                .setup
                .model
                .jacobians_xuw(&z)
                .map_err(|source| IprocError::DeviationLinearization { substep: k, source })?;
            substeps.push(DeviationSubstep {
                interval: j,
                a: jac.x,
                b: jac.u,
                e: jac.w,
            });
        }
        Ok(DeviationModel {
            gain_systems: bar.systems.clone(),
            substeps,
            w_shape: self.w_shape.clone(),
            w_generators: self.setup.w.generators.clone(),
            delta: self.tc / md as f64,
        })
    }

    /// The deviation model's sets in `phase`: in the weight phase the zonotopes when their
    /// generators are within [`MAX_MODEL_GENERATORS`].
    pub(super) fn shape_in(&self, phase: Phase) -> DeviationShape {
        let generators = self.mc * self.md * self.setup.w.generators.ncols();
        match phase {
            Phase::Weights if generators <= MAX_MODEL_GENERATORS => DeviationShape::Zonotope,
            _ => self.o.settings.deviation_shape,
        }
    }

    /// The trust-region subproblem (6.50) at `bar` with radii `γ`, `η`; in the weight phase
    /// `P = P̄` (`M = 0`).
    pub(super) fn build_model(
        &self,
        bar: &Evaluation,
        gamma: f64,
        eta: f64,
        secants: &Secants,
        phase: Phase,
    ) -> Result<LocalModel, IprocError> {
        let (nx, mc, md) = (self.nx(), self.mc, self.md);
        let po = &self.o.pgsc;
        let degree = po
            .param_degree
            .unwrap_or(2 * (po.controller_order as u32 + 1));
        let scale = 2.0 * gamma;
        let reference_states: Vec<DVector<f64>> =
            (0..mc).map(|j| bar.nominal[j * md].clone()).collect();
        let d = parameterized_reach(&ParamReachSetup {
            model: &self.setup.model,
            ext: &self.setup.ext,
            nx,
            nu: self.nu(),
            parallelotope: &self.x0,
            template: &self.template,
            reference_states: &reference_states,
            reference_inputs: &bar.inputs,
            substeps: mc,
            substep_duration: self.tc,
            reach_steps: po.param_reach_steps,
            abstraction_order: po.abstraction_order,
            degree,
            quad_degree: degree.div_ceil(2),
            error_order: po.param_error_order,
            intervals: self.o.feedback.state_set.is_some(),
            param_offset: Some((&bar.p, scale)),
        })
        .map_err(IprocError::FeedforwardSet)?;
        let m_ids = &d.param_ids;
        let cl = &bar.closed_loop;
        let anchor = |r, dz| -> Result<_, IprocError> {
            Ok(anchored(
                &pz_rows(r, nx, nx)?,
                &cl.beta_ids,
                dz,
                &d.beta_ids,
                m_ids,
            )?)
        };
        let ff_end = anchor(cl.point_states.last().expect("≥ 1 step"), &d.step_ends[0])?;
        let deviation = self.deviation_model(bar)?;
        let regularization = 1e-12 * self.w_shape.trace().max(1.0);
        let mut rows = ModelRows::default();
        let mut slopes = Vec::new();
        let mut theta_slopes = Vec::new();
        // χ and ρ̄ are set once every term is known (`raw_supports` at θ̄).
        let mut add_term = |key: TermKey, substep: usize, dir: DVector<f64>, anchor: f64| {
            // ρ̃ += g·(P − P̄) + h·(θ − θ̄) = (2γ g)·M + h·(θ − θ̄).
            slopes.push(secants.p.get(&key).map(|g| g * scale));
            theta_slopes.push(secants.theta.get(&key).cloned());
            rows.terms.push(SmoothTerm {
                key,
                substep,
                dir,
                anchor,
                chi: f64::NAN,
                rho_bar: f64::NAN,
            });
            rows.terms.len() - 1
        };
        let last = mc * md - 1;
        let parts = &bar.parts;
        let np = m_ids.len();
        let mut b = NlpBuilder::new(np).with_drop_tolerance(self.o.settings.model_drop_tolerance);
        b.objective_set(&ff_end, &self.p.target, 1.0);
        let mut objective_terms = Vec::with_capacity(nx);
        for i in 0..nx {
            let e = DVector::from_fn(nx, |k, _| if k == i { 1.0 } else { 0.0 });
            let plus = add_term(
                TermKey::Objective {
                    axis: i,
                    negative: false,
                },
                last,
                e.clone(),
                support(&parts.dev_end, &e),
            );
            let minus = add_term(
                TermKey::Objective {
                    axis: i,
                    negative: true,
                },
                last,
                -&e,
                support(&parts.dev_end, &-&e),
            );
            objective_terms.push((plus, minus));
        }
        let mut row_terms: Vec<(usize, usize)> = Vec::new();
        // Reach intervals per m_d-substep.
        let mut by_substep: Vec<Vec<usize>> = vec![Vec::new(); mc * md];
        for (i, s) in parts.intervals.iter().enumerate() {
            by_substep[self.substep_of(s.mid)].push(i);
        }
        let u = &self.p.input_set;
        let first_u = b.slacks(u);
        let mut u_rows = Vec::new();
        for j in 0..mc {
            let uff = enclose_over_factors(&d.inputs[j], m_ids);
            for (k, members) in by_substep.iter().enumerate().skip(j * md).take(md) {
                if members.is_empty() {
                    continue;
                }
                let start = b.num_constraint_rows();
                b.constraint_set(&uff, u, first_u, None);
                for row in 0..u.num_constraints() {
                    let l = row_of(u, row);
                    let a = members
                        .iter()
                        .map(|&i| support(&parts.intervals[i].dev_input, &l))
                        .fold(f64::NEG_INFINITY, f64::max);
                    let t = add_term(TermKey::Input { substep: k, row }, k, l, a);
                    row_terms.push((start + row, t));
                    u_rows.push(ModelRow {
                        interval: j,
                        substep: k,
                        row,
                        term: t,
                    });
                }
            }
        }
        let mut x_rows = Vec::new();
        if let Some(x) = &self.o.feedback.state_set {
            let first_x = b.slacks(x);
            let n_d = d.intervals.len();
            let d_len = self.tc / po.param_reach_steps as f64;
            for (k, members) in by_substep.iter().enumerate() {
                if members.is_empty() {
                    continue;
                }
                // The binding reach interval of every row at z̄.
                let mut chosen: BTreeMap<usize, Vec<usize>> = Default::default();
                for row in 0..x.num_constraints() {
                    let l = row_of(x, row);
                    let best = members
                        .iter()
                        .map(|&i| {
                            let s = &parts.intervals[i];
                            (support(&s.ff, &l) + support(&s.dev, &l), i)
                        })
                        .max_by(|a, b| a.0.total_cmp(&b.0))
                        .expect("members is not empty")
                        .1;
                    chosen.entry(best).or_default().push(row);
                }
                for (i, rows_here) in chosen {
                    let s = &parts.intervals[i];
                    let kd = ((s.mid / d_len) as usize).min(n_d - 1);
                    let z = anchor(&cl.interval_states[i], &d.intervals[kd])?;
                    let start = b.num_constraint_rows();
                    b.constraint_set(&z, x, first_x, Some(&rows_here));
                    for (idx, &row) in rows_here.iter().enumerate() {
                        let l = row_of(x, row);
                        let a = support(&s.dev, &l);
                        let t = add_term(TermKey::State { substep: k, row }, k, l, a);
                        row_terms.push((start + idx, t));
                        x_rows.push(ModelRow {
                            interval: k / md,
                            substep: k,
                            row,
                            term: t,
                        });
                    }
                }
            }
        }
        let mut xf_rows = Vec::new();
        if let Some(xf) = &self.o.feedback.final_set {
            let first = b.slacks(xf);
            let start = b.num_constraint_rows();
            b.constraint_set(&ff_end, xf, first, None);
            for row in 0..xf.num_constraints() {
                let l = row_of(xf, row);
                let a = support(&parts.dev_end, &l);
                let t = add_term(TermKey::Final { row }, last, l, a);
                row_terms.push((start + row, t));
                xf_rows.push(ModelRow {
                    interval: mc - 1,
                    substep: last,
                    row,
                    term: t,
                });
            }
        }
        // P = P̄ + 2γM ∈ [−1, 1] ∩ P_γ(P̄).
        let lo: Vec<f64> = bar
            .p
            .iter()
            .map(|v| ((-1.0 - v) / scale).clamp(-1.0, 0.0))
            .collect();
        let hi: Vec<f64> = bar
            .p
            .iter()
            .map(|v| ((1.0 - v) / scale).clamp(0.0, 1.0))
            .collect();
        let (lo, hi) = match phase {
            Phase::Joint => (lo, hi),
            Phase::Weights => (vec![0.0; np], vec![0.0; np]),
        };
        let base = b.finish(self.o.feedback.sigma, Some((lo, hi)));
        // |θ − θ̄| ≤ η·(log₁₀ hi − log₁₀ lo) within the bounds.
        let s = &self.o.settings;
        let (theta_lo, theta_hi): (Vec<f64>, Vec<f64>) = bar
            .theta
            .iter()
            .enumerate()
            .map(|(a, &v)| {
                let [lo, hi] = s.log_bounds(a, nx);
                let w = eta * (hi - lo);
                ((v - w).max(lo), (v + w).min(hi))
            })
            .unzip();
        let shape = self.shape_in(phase);
        let raw = raw_supports(
            &deviation,
            shape,
            &bar.theta,
            &rows.terms,
            regularization,
            false,
        )?;
        for (t, (rho_bar, _)) in rows.terms.iter_mut().zip(raw.supports) {
            t.rho_bar = rho_bar;
            // A zonotope without generators (no W) has ρ̄ = 0: the term is its anchor.
            t.chi = if rho_bar > 0.0 {
                t.anchor / rho_bar
            } else {
                0.0
            };
        }
        rows.objective = objective_terms;
        rows.input = u_rows;
        rows.state = x_rows;
        rows.final_rows = xf_rows;
        let nlp = IprocNlp {
            base,
            deviation,
            shape,
            rows,
            row_terms,
            regularization,
            theta_bounds: (theta_lo, theta_hi),
            slopes,
            theta_slopes,
            theta_anchor: bar.theta.clone(),
            nx,
            tc: self.tc,
            step_budget: STEP_BUDGET_SHARE
                * self.reach_step_budget().min(MAX_STEPS_PER_INTERVAL) as f64,
            cache: RefCell::new(None),
            hessian_cache: RefCell::new(None),
        };
        Ok(LocalModel {
            nlp,
            scale,
            p_bar: bar.p.clone(),
            theta_bar: bar.theta.clone(),
        })
    }
}

/// `Ẑ` of a law's input set over the factors `ids` (Prop. 4.4).
pub(super) fn law_zonotope(
    law: &PolyMap,
    ids: &[u64],
) -> Result<Zonotope, crate::reach::ReachError> {
    let (c, terms) = crate::synth::core::closed_loop::law_terms(law, ids);
    let point =
        crate::sets::PolyZonotope::from_zonotope(&Zonotope::point(DVector::zeros(c.len()))?);
    Ok(crate::synth::core::closed_loop::replace_rows(&point, 0, &c, &terms)?.to_zonotope())
}
