//! iPROC, iterative polynomial reachset optimal control (thesis sec. 6.3, Alg. 6; spec
//! feedback-synthesis §4): the feedforward parameters `P` of the template and the diagonal
//! LQR weights `(q, r)` are optimized together inside two trust regions, `γ` for `P`
//! (`P = P̄ + 2γM`, (5.45)) and `η` for the weights. Every iterate's cost `J` (6.37) comes
//! from a verified closed-loop reachable set on `[x; x_ff; u_ff]` ([`feedback_closed_loop`]);
//! the local model `J̃` (6.50)–(6.52) is smooth: the feedforward part is iPGSC's anchored
//! parameterized set (5.44) of the undisturbed system, the deviation part the anchored,
//! χ-scaled ellipsoidal supports (6.43) of [`DeviationModel`] (or, with `deviation_shape`
//! `zonotope`, the χ-scaled supports of its linear deviation zonotopes).
//!
//! Choices where the thesis is silent or where reachsynth differs (all in api/problem.md):
//! - **Weights in log space.** `q_i = 10^{θ_i}`, `r_i = 10^{θ_{n_x−1+i}}` (`q₁ = 1`), and the
//!   η-box is `|θ − θ̄| ≤ η·(log₁₀ hi − log₁₀ lo)`. This is an admissible smooth `h_Q` of
//!   (6.48); the linear box of the thesis' diagonal choice spans six decades in one step at
//!   η = 1 and cannot resolve weights below 1.
//! - **Linearization points.** The gains and the deviation model are linearized along the
//!   simulated centre trajectory of `x_ff` (β = 0, the law's input at β = 0), not along the
//!   enclosure centres of `R̃_xff`; the deviation shapes are frozen at `P̄` within an iteration
//!   (their `P`-dependence through `A(P), B(P)` is dropped: derivatives in θ only).
//! - **Secants.** Each deviation term gets `g·(P − P̄) + h·(θ − θ̄)`, `g`, `h` from Broyden's
//!   update on the verified runs (`deviation_secants`): `g` from the run at `(P̂, θ̄)`, `h` from
//!   the change between the runs at `ẑ` and `(P̂, θ̄)`; without a run at `(P̂, θ̄)`, both from
//!   the run at `ẑ` ([`update_joint_secants`]). On the car, re-linearizing the shapes
//!   along `x_ff(P̂)` moves the modelled input supports by < 1e-3 relative while the verified
//!   ones move 10–20 %: the dependence is in what only χ carries (the abstraction error of the
//!   feedforward spread, zonotope reductions), so it is measured rather than derived.
//! - **Weight phases** (`weight_phases`). A stop of the joint model hands over to weight-only
//!   steps (`P = P̄`, zonotope deviation model, [`Phase::Weights`]) and back, while the
//!   stopping phase accepted a step: the ellipsoid's θ-slopes can be far off (car: 40× in
//!   q₂) and the zonotope's joint steps fail on P-dependence no model term carries.
//! - **Constraint rows of the model.** Per `m_d`-substep and row of X, only the reach interval
//!   of `R̄` that is binding at `z̄` (largest `ρ_xff + ρ_Δx`) enters the model, with its own
//!   deviation anchor; so `J̃(z̄) = J(z̄)` holds exactly (tested).
//! - **Errors of Thm. 6.1.** `v` of (6.55) is iPGSC's piecewise-linear factor scaled by the
//!   predicted decrease (see [`super::trust_region`]); the second run at `(P̂, Q̄, R̄)` runs in
//!   parallel with the one at `ẑ` when two cores are available; if it is better than both `J̄`
//!   and `J(ẑ)` it is accepted instead (both are verified).
//! - `ζ = 0` only (the thesis' setting in all experiments): the input-norm term is not
//!   modelled.
//! - The initial guess is GSC's LP under `Ũ` (`input_tightening`, default 0.9 U, as ROC),
//!   mapped to the template (sec. 6.3.8), with `Q = I`, `R = I`.

pub mod deviation_model;

use crate::dynamics::{IntegratorSettings, Model, PiecewiseConstant, simulate};
use crate::optim::nlp::{self, NlpError, NlpProblem, Triplets};
use crate::reach::lin::InputSet;
use crate::sets::conversions::MaxNormBound;
use crate::sets::{HPolytope, Zonotope};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::collections::BTreeMap;

use crate::synth::core::closed_loop::pz_rows;
use crate::synth::core::controller_nlp::{
    ControllerNlp, NlpBuilder, PgscOptions, parameters_from_gsc, template_for,
};
use crate::synth::core::param_reach::{ParamReachSetup, anchored, parameterized_reach};
use crate::synth::core::polynomial::{PolyMap, Template, enclose_over_factors};
use crate::synth::core::problem::{AlgorithmError, ControlProblem, Setup, csize};
use crate::synth::core::trust_region::{TrustRegionSettings, tol};
use crate::synth::feedback::{
    FeedbackLoop, FeedbackOptions, FeedbackResult, FeedbackSystem, LinearPair,
    MAX_STEPS_PER_INTERVAL, box_norm, closed_loop_margins, feedback_closed_loop,
    feedforward_and_deviation, linearize_for_gains, lqr_gains, reach_steps_for_gains,
    tracking_disturbance, weights_of,
};
use crate::synth::hooks::{Cancel, Hooks, ProgressReport, no_hooks};
use crate::synth::iproc::deviation_model::{
    DeviationModel, DeviationSubstep, support_with_gradient,
};
use crate::synth::records::{
    IprocHistory, IprocIteration, IterationOutcome, ModelErrors, Phase, PollProbe, PollRecord,
    TrustRegionStop,
};

/// The sets of iPROC's deviation model ([`IprocSettings::deviation_shape`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviationShape {
    Ellipsoid,
    Zonotope,
}

/// Settings of Alg. 6 (defaults in api/problem.md, echoed in the document).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IprocSettings {
    /// Bounds of every `q_i` (`q₁ = 1`) and `r_i` (spec §4.2: `[1e-3, 1e3]`).
    pub q_bounds: [f64; 2],
    pub r_bounds: [f64; 2],
    /// l_max (spec §4.1: 20).
    pub max_iterations: usize,
    /// µ: stop after an accepted step with `tol(Ĵ, J̄) < µ` (thesis: 1e-2).
    pub tolerance: f64,
    /// m_d, linearization substeps of the deviation model per controller interval.
    pub deviation_substeps: usize,
    /// The sets whose support functions model the deviation terms: `ellipsoid` (thesis
    /// sec. 6.3.4, `√(lᵀ D l)`, the default) or `zonotope` (reachsynth: the linear deviation
    /// zonotopes, [`DeviationModel::zonotope_supports`]); both χ-scaled to the verified term
    /// at θ̄. Measured (api/problem.md): the space rendezvous 0.0824 → 0.0708 (ROC: 0.0730),
    /// tanks 2 and 8 unchanged, tanks 4 and 6 slightly worse, the car invalid (its first,
    /// six-decade weight step goes to another basin).
    pub deviation_shape: DeviationShape,
    /// γ and η of the first iteration (Alg. 6: 1 and 1, the default). On two to eight tanks
    /// the weight steps at η = 1 and 1/4 are rejected (model errors 10²–10³ times the cost);
    /// η = 1/16 saves those two iterations there, but on the car, whose initial guess violates
    /// X_f, it ends invalid at J = 313 (against 0.25 from η = 1).
    pub initial_gamma: f64,
    pub initial_eta: f64,
    /// `v` of (6.55)–(6.56): `v(0) = growth`, `v(model_tolerance·δ) = 1`, `v(e) = shrink` for
    /// `e ≥ model_tolerance_max·δ`, δ the predicted decrease (c̄ = 2, c̲ = 1/4, ψ = δ/10).
    pub growth: f64,
    pub shrink: f64,
    pub model_tolerance: f64,
    pub model_tolerance_max: f64,
    /// Thm. 6.1's separate errors for γ and η (one extra closed loop per iteration at
    /// `(P̂, Q̄, R̄)`); `false`: the simplification `e_Δ,γ = e_Δ,η = |J̃_Δx(ẑ) − J(ẑ)|`.
    pub separate_errors: bool,
    /// Secant (Broyden) estimates of the deviation terms' dependence on `P`, learned from the
    /// verified runs at `(P̂, Q̄, R̄)` and added to the model as `g·(P − P̄)` (zero at the
    /// anchor). The thesis' model has no `P`-dependence in the deviation part; see the module
    /// documentation. `false`: the thesis' model.
    pub deviation_secants: bool,
    /// The model's `|e(P)|` of smallest `P`-dependence are frozen at the anchor while their
    /// dependences sum to at most this share of the total, per objective set and constraint
    /// row (the model stays exact at the anchor; elsewhere it is off by at most this share of
    /// the total dependence). At n = 16 tanks 1e-8 keeps ≈ 1/3 of the objective's epigraph
    /// variables; 0 keeps them all.
    pub model_drop_tolerance: f64,
    /// The weight poll before a stop (reachsynth; the thesis stops): when the loop would end
    /// as "converged" or "stationary", verified closed loops at `(P̄, θ̄ ± h e_i)`, one per
    /// weight coordinate and sign (clamped to the bounds), `h = poll_step` decades, in rounds
    /// of `poll_round`. The lowest probe below J̄ becomes the iterate (outcome
    /// `accepted_poll`) and the loop goes on. Only
    /// when `n_x − 1 + n_u ≤ poll_max_weights`; 0 (the default) disables the poll. The probes
    /// do not update the secants: on the car, θ-secants from them ended at csize 0.1190
    /// (central differences) and 0.1129 (one-sided), against 0.1127 without; on four tanks
    /// they changed nothing.
    pub poll_max_weights: usize,
    pub poll_step: f64,
    /// Probes per round of the poll (reachsynth): the rounds run in order and the poll ends
    /// after the first round with a probe below `J̄` (its lowest is taken); 0: one round of
    /// every probe. A fixed size, not the thread count, so the result does not depend on the
    /// machine. Car (`poll_max_weights` 8): rounds of 2 reach csize 0.1014 in 35 closed loops,
    /// one round of all 0.1040 in 43, at twice the time.
    pub poll_round: usize,
    /// Alternating phases (reachsynth; the thesis stops): when the joint model stops
    /// ("converged" or "stationary"), the loop goes on with weight-only steps (`P` frozen at
    /// `P̄`, only η's box; the deviation terms on the zonotope model when its generators are
    /// within [`MAX_MODEL_GENERATORS`], else `deviation_shape`), then joint again, and so on,
    /// the secants restarted and the radii the phase ended with restored at every switch
    /// ([`PhaseRadii`]). Each phase ends by Alg. 6's rules; the loop ends
    /// when a phase ends without an accepted step (then the weight poll, if enabled). On the
    /// car the ellipsoid's θ-slopes are 40× off in q₂ and the joint model is stationary at
    /// csize 0.1321 while the weight-only zonotope model still finds decreases: 0.1090 (ROC
    /// 0.1116). `false`: Alg. 6's stop.
    pub weight_phases: bool,
    /// Threads for the two closed loops of an iteration (at most 2 are used) and for the
    /// probes of a weight poll (up to one per probe); 0 = the machine's cores.
    pub threads: usize,
}

impl Default for IprocSettings {
    fn default() -> Self {
        IprocSettings {
            q_bounds: [1e-3, 1e3],
            r_bounds: [1e-3, 1e3],
            max_iterations: 20,
            tolerance: 1e-2,
            deviation_substeps: 5,
            deviation_shape: DeviationShape::Ellipsoid,
            initial_gamma: 1.0,
            initial_eta: 1.0,
            growth: 2.0,
            shrink: 0.25,
            model_tolerance: 0.1,
            model_tolerance_max: 1.0,
            separate_errors: true,
            deviation_secants: true,
            model_drop_tolerance: 1e-8,
            poll_max_weights: 0,
            poll_step: 0.25,
            poll_round: 2,
            weight_phases: true,
            threads: 0,
        }
    }
}

impl IprocSettings {
    /// Errors name the field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, m: &str| Err((f.to_string(), m.to_string()));
        for (name, b) in [("q_bounds", self.q_bounds), ("r_bounds", self.r_bounds)] {
            if !(b[0] > 0.0 && b[0] < b[1] && b[1].is_finite()) {
                return bad(name, "need 0 < lower < upper < ∞");
            }
        }
        if !(self.q_bounds[0] <= 1.0 && 1.0 <= self.q_bounds[1]) {
            return bad("q_bounds", "must contain 1 (q₁ = 1 is fixed)");
        }
        if !(self.r_bounds[0] <= 1.0 && 1.0 <= self.r_bounds[1]) {
            return bad("r_bounds", "must contain 1 (the initial guess R = I)");
        }
        if self.max_iterations == 0 || self.max_iterations > 1000 {
            return bad("max_iterations", "must be in 1..=1000");
        }
        if !(0.0..1.0).contains(&self.tolerance) {
            return bad("tolerance", "must be in [0, 1)");
        }
        if self.deviation_substeps == 0 || self.deviation_substeps > 1000 {
            return bad("deviation_substeps", "must be in 1..=1000");
        }
        if !(0.0..=1e-2).contains(&self.model_drop_tolerance) {
            return bad("model_drop_tolerance", "must be in [0, 1e-2]");
        }
        if self.threads > 256 {
            return bad("threads", "at most 256");
        }
        if self.poll_max_weights > 64 {
            return bad("poll_max_weights", "at most 64 (2 closed loops per weight)");
        }
        if self.poll_round > 128 {
            return bad("poll_round", "at most 128 probes (0: all in one round)");
        }
        if !(self.poll_step > 0.0 && self.poll_step <= 6.0) {
            return bad("poll_step", "must be in (0, 6] decades");
        }
        for (name, v) in [
            ("initial_gamma", self.initial_gamma),
            ("initial_eta", self.initial_eta),
        ] {
            if !(v > 0.0 && v <= 1.0) {
                return bad(name, "must be in (0, 1]");
            }
        }
        self.radius_rule()
            .validate()
            .map_err(|(f, m)| (f.to_string(), m))
    }

    /// The radius factor `v` as iPGSC's (same conditions of Thm. 5.1 / 6.1).
    fn radius_rule(&self) -> TrustRegionSettings {
        TrustRegionSettings {
            growth: self.growth,
            shrink: self.shrink,
            model_tolerance: self.model_tolerance,
            model_tolerance_max: self.model_tolerance_max,
            ..TrustRegionSettings::default()
        }
    }

    /// `[log₁₀ lo, log₁₀ hi]` of weight coordinate `a` of θ = (q₂, …, q_{n_x}, r₁, …).
    fn log_bounds(&self, a: usize, nx: usize) -> [f64; 2] {
        let b = if a < nx - 1 {
            self.q_bounds
        } else {
            self.r_bounds
        };
        b.map(f64::log10)
    }

    /// The zonotope deviation model's generators, `substeps · m_d · generators of W`, are at
    /// most [`MAX_MODEL_GENERATORS`] (its cost grows with their square).
    pub fn validate_for(
        &self,
        substeps: usize,
        w_generators: usize,
    ) -> Result<(), (String, String)> {
        let n = substeps
            .saturating_mul(self.deviation_substeps)
            .saturating_mul(w_generators);
        if self.deviation_shape == DeviationShape::Zonotope && n > MAX_MODEL_GENERATORS {
            return Err((
                "deviation_shape".into(),
                format!(
                    "the zonotope model would have {n} generators (substeps · \
                     deviation_substeps · generators of W), more than {MAX_MODEL_GENERATORS}; \
                     use \"ellipsoid\" or fewer deviation_substeps"
                ),
            ));
        }
        Ok(())
    }

    /// Threads used for the closed loops of one iteration (1 or 2).
    pub fn thread_count(&self) -> usize {
        self.poll_thread_count().min(2)
    }

    /// Threads used for the probes of a weight poll.
    pub fn poll_thread_count(&self) -> usize {
        let n = if self.threads > 0 {
            self.threads
        } else {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        };
        n.max(1)
    }
}

/// Bound on the generators of the zonotope deviation model ([`IprocSettings::validate_for`]).
pub const MAX_MODEL_GENERATORS: usize = 2000;

/// Options of iPROC.
#[derive(Debug, Clone)]
pub struct IprocOptions {
    /// Template order κ, parameterized-set and NLP settings; GSC options of the initial guess
    /// and of the closed loop (σ of the LP, reach orders, reach steps per interval).
    pub pgsc: PgscOptions,
    /// Ũ of the initial guess, X, X_f, σ of J (6.37), the reach-step cap and ε.
    pub feedback: FeedbackOptions,
    pub settings: IprocSettings,
}

/// The result of [`Context::weight_poll`].
struct WeightPoll {
    best: Option<Evaluation>,
    /// Per probe: θ and J (`None`: the closed loop failed).
    probes: Vec<(Vec<f64>, Option<f64>)>,
}

/// Everything shared by the evaluations of a run.
struct Context<'a> {
    p: &'a ControlProblem,
    o: &'a IprocOptions,
    setup: Setup,
    system: FeedbackSystem,
    x0: Zonotope,
    template: Template,
    /// W with the tracking error `e` appended.
    w: InputSet,
    /// `W̄ = Ê(W)` (Th. 4.1).
    w_shape: DMatrix<f64>,
    tc: f64,
    mc: usize,
    md: usize,
}

/// One reach interval of a verified closed loop, split as (6.31).
struct IntervalParts {
    mid: f64,
    interval: usize,
    ff: Zonotope,
    dev: Zonotope,
    /// `K^{(j)} Z_Δx ⊕ K^{(j)}·E_ε`.
    dev_input: Zonotope,
}

/// The terms of J (6.37) of a verified closed loop.
struct Parts {
    intervals: Vec<IntervalParts>,
    ff_end: Zonotope,
    dev_end: Zonotope,
    /// `Ẑ(u_ff^{(j)})` per interval.
    feedforward_inputs: Vec<Zonotope>,
}

/// A verified iterate.
struct Evaluation {
    p: Vec<f64>,
    theta: Vec<f64>,
    /// `x_ff` at β = 0 at the `m_d`-substep boundaries, and the law's inputs at β = 0.
    nominal: Vec<DVector<f64>>,
    inputs: Vec<DVector<f64>>,
    systems: Vec<LinearPair>,
    gains: Vec<DMatrix<f64>>,
    closed_loop: FeedbackLoop,
    parts: Parts,
    cost: f64,
    margins: (f64, Option<f64>, Option<f64>),
}

/// `x_ff` at β = 0 at the `m_d`-substep boundaries and the law's inputs at β = 0.
struct CentreTrajectory {
    states: Vec<DVector<f64>>,
    inputs: Vec<DVector<f64>>,
}

/// `ρ(l, Z) = lᵀc + ‖lᵀG‖₁`.
fn support(z: &Zonotope, l: &DVector<f64>) -> f64 {
    l.dot(z.center()) + (l.transpose() * z.generators()).abs().sum()
}

fn row_of(hp: &HPolytope, r: usize) -> DVector<f64> {
    hp.a().row(r).transpose()
}

impl Context<'_> {
    fn nx(&self) -> usize {
        self.setup.nx
    }
    fn nu(&self) -> usize {
        self.setup.nu
    }

    fn laws(&self, p: &[f64]) -> Vec<PolyMap> {
        let (nu, a) = (self.nu(), self.template.len());
        (0..self.mc)
            .map(|j| {
                let pm = DMatrix::from_row_slice(nu, a, &p[j * nu * a..(j + 1) * nu * a]);
                self.template.law(&pm)
            })
            .collect()
    }

    fn parameter_matrices(&self, p: &[f64]) -> Vec<DMatrix<f64>> {
        let (nu, a) = (self.nu(), self.template.len());
        (0..self.mc)
            .map(|j| DMatrix::from_row_slice(nu, a, &p[j * nu * a..(j + 1) * nu * a]))
            .collect()
    }

    /// `x_ff` of the centre (β = 0) at `k·t_c/m_d`, `k = 0..=m_c m_d`, and the inputs.
    fn nominal(&self, laws: &[PolyMap]) -> Result<CentreTrajectory, String> {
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
            .map_err(|e| format!("centre trajectory of interval {j}: {e}"))?;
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
    fn evaluate(&self, p: &[f64], theta: &[f64], cancel: &Cancel) -> Result<Evaluation, String> {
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
            self.o.feedback.max_reach_steps,
        )?;
        let models = gains
            .iter()
            .map(|k| self.system.compile(k))
            .collect::<Result<Vec<_>, _>>()?;
        let cl = feedback_closed_loop(
            &self.system,
            &models,
            &gains,
            &self.x0,
            &laws,
            &self.w,
            &self.o.feedback.tracking_tolerance,
            self.tc,
            &steps,
            &g.poly,
            cancel,
        )
        .map_err(|e| e.to_string())?;
        let parts = self.parts(&cl, &laws, &gains).map_err(|e| e.to_string())?;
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

    fn parts(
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
    fn cost(&self, parts: &Parts) -> f64 {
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
    fn term_actual(&self, key: TermKey, dir: &DVector<f64>, parts: &Parts) -> Option<f64> {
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
    fn term_actuals(&self, model: &IprocNlp, parts: &Parts) -> Vec<Option<f64>> {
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
    fn weight_poll(&self, bar: &Evaluation, threads: usize, cancel: &Cancel) -> WeightPoll {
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
    fn substep_of(&self, t: f64) -> usize {
        ((t / (self.tc / self.md as f64)) as usize).min(self.mc * self.md - 1)
    }

    /// The deviation model at `z̄`: gains at `bar`'s points, `m_c m_d` substeps along its
    /// centre trajectory.
    fn deviation_model(&self, bar: &Evaluation) -> Result<DeviationModel, String> {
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
                .map_err(|e| format!("deviation model, substep {k}: {e}"))?;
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
    fn shape_in(&self, phase: Phase) -> DeviationShape {
        let generators = self.mc * self.md * self.setup.w.generators.ncols();
        match phase {
            Phase::Weights if generators <= MAX_MODEL_GENERATORS => DeviationShape::Zonotope,
            _ => self.o.settings.deviation_shape,
        }
    }

    /// The trust-region subproblem (6.50) at `bar` with radii `γ`, `η`; in the weight phase
    /// `P = P̄` (`M = 0`).
    fn build_model(
        &self,
        bar: &Evaluation,
        gamma: f64,
        eta: f64,
        secants: &Secants,
        phase: Phase,
    ) -> Result<LocalModel, String> {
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
        .map_err(|e| format!("parameterized feedforward set: {e}"))?;
        let m_ids = &d.param_ids;
        let cl = &bar.closed_loop;
        let ff_rows = |pz| pz_rows(pz, nx, nx).map_err(|e| e.to_string());
        let anchor = |r, dz| {
            anchored(&ff_rows(r)?, &cl.beta_ids, dz, &d.beta_ids, m_ids).map_err(|e| e.to_string())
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
                * self.o.feedback.max_reach_steps.min(MAX_STEPS_PER_INTERVAL) as f64,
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
fn law_zonotope(law: &PolyMap, ids: &[u64]) -> Result<Zonotope, crate::reach::ReachError> {
    let (c, terms) = crate::synth::core::closed_loop::law_terms(law, ids);
    let point =
        crate::sets::PolyZonotope::from_zonotope(&Zonotope::point(DVector::zeros(c.len()))?);
    Ok(crate::synth::core::closed_loop::replace_rows(&point, 0, &c, &terms)?.to_zonotope())
}

/// `ρ̃(l, k, θ) = a + χ (ρ^{(E)}(l, k, θ) − ρ^{(E)}(l, k, θ̄))` (6.43) with `χ = a / ρ^{(E)}(l, k,
/// θ̄)` and the verified anchor `a = ρ^{(Z)}(l, ·, z̄)`.
#[derive(Debug, Clone)]
struct SmoothTerm {
    key: TermKey,
    substep: usize,
    dir: DVector<f64>,
    anchor: f64,
    chi: f64,
    rho_bar: f64,
}

/// What a deviation term bounds, the same across iterations (the key of its secant).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum TermKey {
    /// `ρ_Δx(±e_i, t_f)` of the objective (`negative`: −e_i).
    Objective { axis: usize, negative: bool },
    /// `ρ(l_r, K Z_Δx ⊕ K E_ε)` of U-row `row`, largest over the reach intervals of a substep.
    Input { substep: usize, row: usize },
    /// `ρ(l_r, Z_Δx)` of X-row `row` at the substep's binding reach interval.
    State { substep: usize, row: usize },
    /// `ρ(l_r, Z_Δx(t_f))` of X_f-row `row`.
    Final { row: usize },
}

impl TermKey {
    /// A term of `D_Δu` (the input shapes); the others are of `D_Δx`.
    fn is_input(self) -> bool {
        matches!(self, TermKey::Input { .. })
    }
}

/// Secant estimates of the deviation terms' slopes (see `IprocSettings::deviation_secants`).
#[derive(Debug, Clone, Default)]
struct Secants {
    /// `∂ρ/∂P`, from the runs at `(P̂, θ̄)`.
    p: BTreeMap<TermKey, DVector<f64>>,
    /// `∂(ρ − ρ̃)/∂θ`, what the χ-scaled ellipsoids miss, from the pair of runs `(P̂, θ̂)`,
    /// `(P̂, θ̄)`.
    theta: BTreeMap<TermKey, DVector<f64>>,
}

/// Broyden's update of the `P`-slopes from a verified run at `(P, θ)` (its terms `actual`,
/// [`Context::term_actuals`]) against the model anchored at `p_bar` (its shapes at θ, without
/// secants): the model becomes exact along the measured `ΔP` and is unchanged across it.
fn update_secants(
    secants: &mut Secants,
    model: &IprocNlp,
    p_bar: &[f64],
    (p, actual): (&[f64], &[Option<f64>]),
    theta: &[f64],
) -> Result<(), String> {
    let dp = DVector::from_iterator(p_bar.len(), p.iter().zip(p_bar).map(|(p, pb)| p - pb));
    let predicted = model.term_values(theta)?.values;
    for ((term, actual), predicted) in model.rows.terms.iter().zip(actual).zip(&predicted) {
        if let Some(actual) = actual {
            broyden(&mut secants.p, term.key, &dp, actual - predicted);
        }
    }
    Ok(())
}

/// Broyden's update of the `P`- and θ-slopes together from one verified run at `(P, θ)`
/// (when there is no run at `(P, θ̄)` to tell them apart): the model becomes exact at the run,
/// the correction split along `(ΔP, Δθ)` (least change), unchanged across it. With `Δθ = 0`
/// this is [`update_secants`]. (Giving the whole error to `P`, as before, made the next model
/// on four tanks predict J̃ = −290 for a verified 1.5 once the weights moved without a model
/// step.)
fn update_joint_secants(
    secants: &mut Secants,
    model: &IprocNlp,
    (p_bar, theta_bar): (&[f64], &[f64]),
    (p, theta, actual): (&[f64], &[f64], &[Option<f64>]),
) -> Result<(), String> {
    let dp = DVector::from_iterator(p_bar.len(), p.iter().zip(p_bar).map(|(p, pb)| p - pb));
    let dtheta =
        DVector::from_iterator(theta.len(), theta.iter().zip(theta_bar).map(|(a, b)| a - b));
    let norm2 = dp.norm_squared() + dtheta.norm_squared();
    if norm2 == 0.0 {
        return Ok(());
    }
    let predicted = model.term_values(theta)?.values;
    for ((term, actual), predicted) in model.rows.terms.iter().zip(actual).zip(&predicted) {
        if let Some(actual) = actual {
            let gp = secants
                .p
                .entry(term.key)
                .or_insert_with(|| DVector::zeros(dp.len()));
            let mut error = actual - predicted - gp.dot(&dp);
            let gt = secants
                .theta
                .entry(term.key)
                .or_insert_with(|| DVector::zeros(dtheta.len()));
            error -= gt.dot(&dtheta);
            gt.axpy(error / norm2, &dtheta, 1.0);
            secants
                .p
                .get_mut(&term.key)
                .expect("inserted above")
                .axpy(error / norm2, &dp, 1.0);
        }
    }
    Ok(())
}

/// Broyden's update of the θ-slopes from the verified terms of the runs at `(P̂, θ̂)` and
/// `(P̂, θ̄)`: their change against the shapes' change `ρ̃(θ̂) − ρ̃(θ̄)` (the `P`-parts cancel).
fn update_theta_secants(
    secants: &mut Secants,
    model: &IprocNlp,
    (at_hat, theta_hat): (&[Option<f64>], &[f64]),
    (at_extra, theta_bar): (&[Option<f64>], &[f64]),
) -> Result<(), String> {
    let dtheta = DVector::from_iterator(
        theta_hat.len(),
        theta_hat.iter().zip(theta_bar).map(|(a, b)| a - b),
    );
    let model_hat = model.term_values(theta_hat)?.values;
    let model_bar = model.term_values(theta_bar)?.values;
    for (t, term) in model.rows.terms.iter().enumerate() {
        if let (Some(a), Some(b)) = (at_hat[t], at_extra[t]) {
            let residual = (a - b) - (model_hat[t] - model_bar[t]);
            broyden(&mut secants.theta, term.key, &dtheta, residual);
        }
    }
    Ok(())
}

/// Broyden's rank-one update `g ← g + (measured − predicted − g·d) d / ‖d‖²` of the slope of
/// `key` (zero if new): exact along `d`, unchanged across it.
fn broyden(
    slopes: &mut BTreeMap<TermKey, DVector<f64>>,
    key: TermKey,
    d: &DVector<f64>,
    residual: f64,
) {
    let norm2 = d.norm_squared();
    if norm2 == 0.0 {
        return;
    }
    let g = slopes.entry(key).or_insert_with(|| DVector::zeros(d.len()));
    let error = residual - g.dot(d);
    g.axpy(error / norm2, d, 1.0);
}

/// [`raw_supports`]: per term `ρ(θ)` and its gradient in the weights `(q₂ … r_{n_u})` (not
/// log θ; empty without derivatives), the gains `K^{(j)}` and `∂K^{(j)}/∂θ_a` (empty without).
struct RawSupports {
    supports: Vec<(f64, Vec<f64>)>,
    gains: Vec<DMatrix<f64>>,
    d_gains: Vec<Vec<DMatrix<f64>>>,
}

/// The supports of the terms' model sets, ellipsoids or zonotopes (`shape`), at θ.
fn raw_supports(
    deviation: &DeviationModel,
    shape: DeviationShape,
    theta: &[f64],
    terms: &[SmoothTerm],
    regularization: f64,
    with_derivatives: bool,
) -> Result<RawSupports, String> {
    let nx = deviation.substeps.first().map_or(0, |s| s.a.nrows());
    let (q, r) = weights_of(theta, nx);
    match shape {
        DeviationShape::Ellipsoid => {
            let shapes = deviation.shapes(&q, &r, with_derivatives)?;
            let raw = terms
                .iter()
                .map(|t| {
                    let (d, dd) = if t.key.is_input() {
                        (&shapes.input, &shapes.d_input)
                    } else {
                        (&shapes.state, &shapes.d_state)
                    };
                    // No derivatives: `dd` is empty.
                    let dd = dd.get(t.substep).map_or(&[][..], Vec::as_slice);
                    support_with_gradient(&d[t.substep], dd, &t.dir, regularization)
                })
                .collect();
            Ok(RawSupports {
                supports: raw,
                gains: shapes.gains,
                d_gains: shapes.d_gains,
            })
        }
        DeviationShape::Zonotope => {
            let (gains, d_gains) = deviation.gains(&q, &r, with_derivatives)?;
            let queries: Vec<_> = terms
                .iter()
                .map(|t| (t.substep, t.key.is_input(), t.dir.clone()))
                .collect();
            // |·| smoothed on the scale of the ellipsoid's regularization.
            let raw =
                deviation.zonotope_supports(&gains, &d_gains, &queries, regularization.sqrt())?;
            Ok(RawSupports {
                supports: raw,
                gains,
                d_gains,
            })
        }
    }
}

/// A constraint row of the model: H-row `row` at `m_d`-substep `substep` of interval
/// `interval`, with its deviation term.
#[derive(Debug, Clone)]
struct ModelRow {
    interval: usize,
    substep: usize,
    row: usize,
    term: usize,
}

/// The deviation terms and where they enter the model.
#[derive(Debug, Clone, Default)]
struct ModelRows {
    terms: Vec<SmoothTerm>,
    /// `(ρ̃_Δx(e_i, t_f), ρ̃_Δx(−e_i, t_f))` of the objective.
    objective: Vec<(usize, usize)>,
    input: Vec<ModelRow>,
    state: Vec<ModelRow>,
    final_rows: Vec<ModelRow>,
}

/// Values and θ-gradients of every term.
#[derive(Debug, Clone)]
struct TermValues {
    values: Vec<f64>,
    gradients: Vec<Vec<f64>>,
}

/// The subproblem (6.50) as an NLP: variables `[M; t; s; θ; y]`. `[M; t; s]` and the
/// polynomial rows are [`ControllerNlp`]'s (feedforward, (5.44)); each constraint row gets
/// its deviation term added, and `y_i ≥ ρ̃_Δx(±e_i, t_f)` are the epigraphs of the objective.
struct IprocNlp {
    base: ControllerNlp,
    deviation: DeviationModel,
    shape: DeviationShape,
    rows: ModelRows,
    /// (constraint row of `base`, term).
    row_terms: Vec<(usize, usize)>,
    regularization: f64,
    theta_bounds: (Vec<f64>, Vec<f64>),
    /// Per term, its secant slopes in `M` (`2γ g`) and in θ (`h`, at `θ̄ = theta_anchor`).
    slopes: Vec<Option<DVector<f64>>>,
    theta_slopes: Vec<Option<DVector<f64>>>,
    theta_anchor: Vec<f64>,
    nx: usize,
    /// `t_c Σ_k |A_cl,ik(θ)| ≤ step_budget` for every interval and row `i`: the closed loop
    /// is only run with `⌈t_c ‖A + BK‖∞⌉ ≤ max_reach_steps_per_substep` steps
    /// ([`reach_steps_for_gains`]), so the model knows which weights cannot be verified.
    tc: f64,
    step_budget: f64,
    cache: RefCell<Option<(Vec<f64>, TermValues)>>,
    hessian_cache: RefCell<Option<std::rc::Rc<Vec<DMatrix<f64>>>>>,
}

/// The share of `max_reach_steps_per_substep` the model may plan for (the rest absorbs the
/// smoothing and the ceiling of the step rule).
const STEP_BUDGET_SHARE: f64 = 0.99;

/// `|x| ≈ √(x² + τ²)` in the step-budget rows. (A relative τ = 1e-3 of the mean entry let the
/// SQP slide along an active budget on the space rendezvous, stationarity 6e-4 → 4e-6 and
/// csize 0.0824 → 0.0815, but made one of four car variants end invalid; kept absolute.)
const BUDGET_SMOOTHING: f64 = 1e-9;

/// Step of the central differences of the θ-block of the Hessian (decades).
const HESSIAN_STEP: f64 = 1e-4;

impl IprocNlp {
    fn nb(&self) -> usize {
        self.base.num_vars()
    }
    fn n_theta(&self) -> usize {
        self.theta_bounds.0.len()
    }
    fn base_ineq(&self) -> usize {
        self.base.num_ineq()
    }
    /// Length of `M`.
    fn np(&self) -> usize {
        self.base.num_params()
    }
    fn budget_rows(&self) -> usize {
        self.deviation.gain_systems.len() * self.nx
    }

    /// The terms at θ, with gradients in θ (chain rule `∂/∂θ_a = ln 10 · w_a ∂/∂w_a`).
    fn term_values(&self, theta: &[f64]) -> Result<TermValues, String> {
        if let Some((t, v)) = self.cache.borrow().as_ref()
            && t.as_slice() == theta
        {
            return Ok(v.clone());
        }
        let (q, r) = weights_of(theta, self.nx);
        let RawSupports {
            supports: raw,
            gains,
            d_gains,
        } = raw_supports(
            &self.deviation,
            self.shape,
            theta,
            &self.rows.terms,
            self.regularization,
            true,
        )?;
        let w: Vec<f64> = q.iter().skip(1).chain(r.iter()).cloned().collect();
        let ln10 = std::f64::consts::LN_10;
        let mut values = Vec::with_capacity(self.rows.terms.len());
        let mut gradients = Vec::with_capacity(self.rows.terms.len());
        for (t, (rho, grad)) in self.rows.terms.iter().zip(raw) {
            values.push(t.anchor + t.chi * (rho - t.rho_bar));
            gradients.push(
                grad.iter()
                    .zip(&w)
                    .map(|(g, wa)| t.chi * g * wa * ln10)
                    .collect(),
            );
        }
        // The reach-step budget per interval and row of A_cl (see `step_budget`).
        for (j, (a, b)) in self.deviation.gain_systems.iter().enumerate() {
            let a_cl = a + b * &gains[j];
            let d_a_cl: Vec<DMatrix<f64>> = d_gains[j].iter().map(|dk| b * dk).collect();
            for i in 0..self.nx {
                let mut value = -self.step_budget;
                let mut grad = vec![0.0; w.len()];
                for k in 0..self.nx {
                    let x = a_cl[(i, k)];
                    let sabs = (x * x + BUDGET_SMOOTHING * BUDGET_SMOOTHING).sqrt();
                    value += self.tc * sabs;
                    for (ga, da) in grad.iter_mut().zip(&d_a_cl) {
                        *ga += self.tc * x / sabs * da[(i, k)];
                    }
                }
                values.push(value);
                gradients.push(grad.iter().zip(&w).map(|(g, wa)| g * wa * ln10).collect());
            }
        }
        let v = TermValues { values, gradients };
        *self.cache.borrow_mut() = Some((theta.to_vec(), v.clone()));
        Ok(v)
    }

    /// The deviation terms at `(M, θ)`: [`Self::term_values`] plus the secant parts.
    fn terms_at(&self, m: &[f64], theta: &[f64]) -> Result<TermValues, String> {
        let mut v = self.term_values(theta)?;
        for (t, slope) in self.slopes.iter().enumerate() {
            if let Some(g) = slope {
                v.values[t] += g.iter().zip(m).map(|(a, b)| a * b).sum::<f64>();
            }
        }
        for (t, slope) in self.theta_slopes.iter().enumerate() {
            if let Some(h) = slope {
                let d = theta.iter().zip(&self.theta_anchor).map(|(a, b)| a - b);
                v.values[t] += h.iter().zip(d).map(|(a, b)| a * b).sum::<f64>();
                for (g, hk) in v.gradients[t].iter_mut().zip(h.iter()) {
                    *g += hk;
                }
            }
        }
        Ok(v)
    }

    /// The smallest feasible `[M; t; s; θ; y]` at `(M, θ)`.
    fn lift(&self, m: &[f64], theta: &[f64]) -> Result<Vec<f64>, String> {
        let nb = self.nb();
        let np = m.len();
        let mut z = self.base.lift(m);
        let nt = self.base.num_abs_terms();
        for v in &mut z[np + nt..nb] {
            *v = 0.0;
        }
        let (g, _) = self.base.constraints(&z)?;
        let v = self.terms_at(m, theta)?;
        let mut g_rows: Vec<f64> = g[2 * nt..].to_vec();
        for &(row, t) in &self.row_terms {
            g_rows[row] += v.values[t];
        }
        for (c, g) in g_rows.iter().enumerate() {
            let slack = np + nt + self.base.constraint_slack(c);
            z[slack] = z[slack].max(*g);
        }
        z.extend_from_slice(theta);
        z.extend(
            self.rows
                .objective
                .iter()
                .map(|&(a, b)| v.values[a].max(v.values[b])),
        );
        Ok(z)
    }

    /// `J̃_TR` at `(M, θ)` with the smallest feasible auxiliaries (Prop. 6.1).
    fn penalized(&self, m: &[f64], theta: &[f64]) -> f64 {
        self.lift(m, theta)
            .and_then(|z| self.objective(&z))
            .unwrap_or(f64::INFINITY)
    }

    /// The θ-Hessians of every term (and budget row) by central differences of their analytic
    /// gradients, computed at the first θ asked for and then kept (frozen) for the rest of the
    /// solve: `2 n_θ` shape evaluations per NLP instead of per iteration. The gradients stay
    /// exact, so only the SQP's curvature model is approximate.
    fn term_hessians(&self, theta: &[f64]) -> Result<std::rc::Rc<Vec<DMatrix<f64>>>, String> {
        if let Some(h) = self.hessian_cache.borrow().as_ref() {
            return Ok(h.clone());
        }
        let nth = theta.len();
        let n = self.rows.terms.len() + self.budget_rows();
        let mut out = vec![DMatrix::zeros(nth, nth); n];
        for a in 0..nth {
            let mut plus = theta.to_vec();
            let mut minus = theta.to_vec();
            plus[a] += HESSIAN_STEP;
            minus[a] -= HESSIAN_STEP;
            let gp = self.term_values(&plus)?.gradients;
            let gm = self.term_values(&minus)?.gradients;
            for (t, h) in out.iter_mut().enumerate() {
                for b in 0..nth {
                    h[(b, a)] = (gp[t][b] - gm[t][b]) / (2.0 * HESSIAN_STEP);
                }
            }
        }
        // Restore the value cache at θ for the solver's next calls.
        let _ = self.term_values(theta);
        let h = std::rc::Rc::new(out);
        *self.hessian_cache.borrow_mut() = Some(h.clone());
        Ok(h)
    }
}

impl NlpProblem for IprocNlp {
    fn num_vars(&self) -> usize {
        self.nb() + self.n_theta() + self.rows.objective.len()
    }
    fn num_ineq(&self) -> usize {
        self.base_ineq() + 2 * self.rows.objective.len() + self.budget_rows()
    }
    fn num_eq(&self) -> usize {
        0
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let (mut lo, mut hi) = self.base.bounds();
        lo.extend_from_slice(&self.theta_bounds.0);
        hi.extend_from_slice(&self.theta_bounds.1);
        let ny = self.rows.objective.len();
        lo.extend(std::iter::repeat_n(f64::NEG_INFINITY, ny));
        hi.extend(std::iter::repeat_n(f64::INFINITY, ny));
        (lo, hi)
    }
    fn objective(&self, z: &[f64]) -> Result<f64, String> {
        let nb = self.nb();
        let y: f64 = z[nb + self.n_theta()..].iter().sum();
        Ok(self.base.objective(&z[..nb])? + y)
    }
    fn gradient(&self, z: &[f64]) -> Result<Vec<f64>, String> {
        let nb = self.nb();
        let mut g = self.base.gradient(&z[..nb])?;
        g.extend(std::iter::repeat_n(0.0, self.n_theta()));
        g.extend(std::iter::repeat_n(1.0, self.rows.objective.len()));
        Ok(g)
    }
    fn constraints(&self, z: &[f64]) -> Result<(Vec<f64>, Vec<f64>), String> {
        let (nb, nth) = (self.nb(), self.n_theta());
        let (mut g, _) = self.base.constraints(&z[..nb])?;
        let v = self.terms_at(&z[..self.np()], &z[nb..nb + nth])?;
        let offset = 2 * self.base.num_abs_terms();
        for &(row, t) in &self.row_terms {
            g[offset + row] += v.values[t];
        }
        for (i, &(a, b)) in self.rows.objective.iter().enumerate() {
            let y = z[nb + nth + i];
            g.push(v.values[a] - y);
            g.push(v.values[b] - y);
        }
        g.extend_from_slice(&v.values[self.rows.terms.len()..]);
        Ok((g, Vec::new()))
    }
    fn jacobians(&self, z: &[f64]) -> Result<(Triplets, Triplets), String> {
        let (nb, nth) = (self.nb(), self.n_theta());
        let (mut j, _) = self.base.jacobians(&z[..nb])?;
        let v = self.terms_at(&z[..self.np()], &z[nb..nb + nth])?;
        let offset = 2 * self.base.num_abs_terms();
        let slope = |j: &mut Triplets, row: usize, t: usize| {
            if let Some(g) = &self.slopes[t] {
                j.extend(g.iter().enumerate().map(|(k, d)| (row, k, *d)));
            }
        };
        for &(row, t) in &self.row_terms {
            for (a, d) in v.gradients[t].iter().enumerate() {
                j.push((offset + row, nb + a, *d));
            }
            slope(&mut j, offset + row, t);
        }
        let first = self.base_ineq();
        for (i, &(pa, pb)) in self.rows.objective.iter().enumerate() {
            for (k, t) in [pa, pb].into_iter().enumerate() {
                let row = first + 2 * i + k;
                for (a, d) in v.gradients[t].iter().enumerate() {
                    j.push((row, nb + a, *d));
                }
                slope(&mut j, row, t);
                j.push((row, nb + nth + i, -1.0));
            }
        }
        let first_budget = first + 2 * self.rows.objective.len();
        let n_terms = self.rows.terms.len();
        for (r, grad) in v.gradients[n_terms..].iter().enumerate() {
            for (a, d) in grad.iter().enumerate() {
                j.push((first_budget + r, nb + a, *d));
            }
        }
        Ok((j, Vec::new()))
    }
    fn hessian(
        &self,
        z: &[f64],
        sigma: f64,
        lambda: &[f64],
        mu: &[f64],
    ) -> Option<Result<Triplets, String>> {
        let (nb, nth) = (self.nb(), self.n_theta());
        let first = self.base_ineq();
        let mut h = match self.base.hessian(&z[..nb], sigma, &lambda[..first], mu)? {
            Ok(h) => h,
            Err(e) => return Some(Err(e)),
        };
        // θ-block: Σ λ_row ∇²ρ̃_row from the frozen per-term Hessians.
        let offset = 2 * self.base.num_abs_terms();
        let n_terms = self.rows.terms.len();
        let mut w = vec![0.0; n_terms + self.budget_rows()];
        for &(row, t) in &self.row_terms {
            w[t] += lambda[offset + row];
        }
        for (i, &(a, b)) in self.rows.objective.iter().enumerate() {
            w[a] += lambda[first + 2 * i];
            w[b] += lambda[first + 2 * i + 1];
        }
        let first_budget = first + 2 * self.rows.objective.len();
        w[n_terms..].copy_from_slice(&lambda[first_budget..first_budget + self.budget_rows()]);
        if w.iter().all(|v| *v == 0.0) {
            return Some(Ok(h));
        }
        let theta = z[nb..nb + nth].to_vec();
        let term_hessians = match self.term_hessians(&theta) {
            Ok(t) => t,
            Err(e) => return Some(Err(e)),
        };
        let mut block = DMatrix::zeros(nth, nth);
        for (wt, ht) in w.iter().zip(term_hessians.iter()) {
            if *wt != 0.0 {
                block += ht * *wt;
            }
        }
        for a in 0..nth {
            for b in a..nth {
                let v = 0.5 * (block[(a, b)] + block[(b, a)]);
                if v != 0.0 {
                    h.push((nb + a, nb + b, v));
                }
            }
        }
        Some(Ok(h))
    }
}

/// The subproblem of one iteration.
struct LocalModel {
    nlp: IprocNlp,
    /// 2γ.
    scale: f64,
    p_bar: Vec<f64>,
    theta_bar: Vec<f64>,
}

impl LocalModel {
    fn parameters(&self, m: &[f64]) -> Vec<f64> {
        self.p_bar
            .iter()
            .zip(m)
            .map(|(pb, m)| (pb + self.scale * m).clamp(-1.0, 1.0))
            .collect()
    }

    /// `J̃_Δx` (Thm. 6.1): the model with the feedforward parts replaced by the verified ones
    /// of `ff` (a run at the same P) and the deviation terms at θ.
    fn cost_with_verified_feedforward(
        &self,
        ctx: &Context,
        ff: &Parts,
        m: &[f64],
        theta: &[f64],
    ) -> Result<f64, String> {
        let v = self.nlp.terms_at(m, theta)?.values;
        let rows = &self.nlp.rows;
        let target = &ctx.p.target;
        let mut j = (ff.ff_end.center() - target).abs().sum()
            + ff.ff_end.generators().abs().sum()
            + rows
                .objective
                .iter()
                .map(|&(a, b)| v[a].max(v[b]))
                .sum::<f64>();
        let mut penalty = 0.0;
        let u = &ctx.p.input_set;
        let mut worst = vec![f64::NEG_INFINITY; u.num_constraints()];
        for m in &rows.input {
            let rho = support(&ff.feedforward_inputs[m.interval], &row_of(u, m.row)) + v[m.term];
            worst[m.row] = worst[m.row].max(rho);
        }
        penalty += hinge(&worst, u.b());
        if let Some(x) = &ctx.o.feedback.state_set {
            let mut ff_max = vec![vec![f64::NEG_INFINITY; x.num_constraints()]; ctx.mc * ctx.md];
            for s in &ff.intervals {
                let k = ctx.substep_of(s.mid);
                for (r, best) in ff_max[k].iter_mut().enumerate() {
                    *best = best.max(support(&s.ff, &row_of(x, r)));
                }
            }
            let mut worst = vec![f64::NEG_INFINITY; x.num_constraints()];
            for m in &rows.state {
                let f = ff_max[m.substep][m.row];
                if f.is_finite() {
                    worst[m.row] = worst[m.row].max(f + v[m.term]);
                }
            }
            penalty += hinge(&worst, x.b());
        }
        if let Some(xf) = &ctx.o.feedback.final_set {
            let mut worst = vec![f64::NEG_INFINITY; xf.num_constraints()];
            for m in &rows.final_rows {
                worst[m.row] = support(&ff.ff_end, &row_of(xf, m.row)) + v[m.term];
            }
            penalty += hinge(&worst, xf.b());
        }
        j += ctx.o.feedback.sigma * penalty;
        Ok(j)
    }
}

/// `Σ_r max(0, worst_r − b_r)` over the rows that have a value.
fn hinge(worst: &[f64], b: &DVector<f64>) -> f64 {
    worst
        .iter()
        .zip(b.iter())
        .filter(|(w, _)| w.is_finite())
        .map(|(w, b)| (w - b).max(0.0))
        .sum()
}

/// The model's minimizer ([`minimize`]): `P = P̄ + 2γm`, θ, J̃ there and at the anchor, and
/// how the NLP ended.
struct Minimized {
    m: Vec<f64>,
    theta: Vec<f64>,
    value: f64,
    start: f64,
    solver: String,
}

/// The model's minimizer, never worse than the start `(0, θ̄)` (the start itself when the
/// NLP found nothing better). `None` when cancelled.
fn minimize(model: &LocalModel, settings: &nlp::NlpSettings, cancel: &Cancel) -> Option<Minimized> {
    let np = model.p_bar.len();
    let nb = model.nlp.nb();
    let nth = model.nlp.n_theta();
    let zero = vec![0.0; np];
    let start = model.nlp.penalized(&zero, &model.theta_bar);
    let anchor = |solver: String| Minimized {
        m: zero.clone(),
        theta: model.theta_bar.clone(),
        value: start,
        start,
        solver,
    };
    let z0 = match model.nlp.lift(&zero, &model.theta_bar) {
        Ok(z) => z,
        Err(e) => return Some(anchor(format!("lift failed: {e}"))),
    };
    let mut monitor = |_: usize, _: f64| !cancel.is_cancelled();
    // The NLP's progress stop compares the merit's fall with `tol · (1 + |merit|)`; J̃ is often
    // ≪ 1 (space rendezvous 0.25), where that is 1 % of 1, not of J̃ (it stopped the first
    // model solve there after 9 iterations: verified csize 0.1623 against 0.1612 with the
    // scaled stop). Scaled here to `tol · |J̃(z̄)|`.
    let settings = nlp::NlpSettings {
        progress_tolerance: settings.progress_tolerance * start.abs() / (1.0 + start.abs()),
        ..settings.clone()
    };
    let (candidate, solver) = match nlp::solve_monitored(&model.nlp, &z0, &settings, &mut monitor) {
        Err(NlpError::Interrupted { .. }) => return None,
        Ok(sol) => (Some(sol.z), "converged".to_string()),
        Err(e) => {
            let solver = e.to_string();
            match e {
                NlpError::IterationLimit { z, .. }
                | NlpError::NoProgress { z, .. }
                | NlpError::Stalled { z, .. }
                | NlpError::Qp { z, .. } => (Some(z), solver),
                _ => (None, solver),
            }
        }
    };
    if let Some(z) = candidate {
        let (lo, hi) = model.nlp.bounds();
        let clamp = |k: usize| z[k].clamp(lo[k], hi[k]);
        let m: Vec<f64> = (0..np).map(clamp).collect();
        let theta: Vec<f64> = (nb..nb + nth).map(clamp).collect();
        let value = model.nlp.penalized(&m, &theta);
        if value < start {
            return Some(Minimized {
                m,
                theta,
                value,
                start,
                solver,
            });
        }
        return Some(anchor(format!("{solver}; J̃ not below J̃(z̄)")));
    }
    Some(anchor(solver))
}

/// The context of a run and its initial guess (sec. 6.3.8).
struct Start<'a> {
    ctx: Context<'a>,
    p0: Vec<f64>,
    reference: crate::synth::core::reference::ReferenceTrajectory,
    lp_iterations: u32,
    seconds_reference: f64,
    seconds_lp: f64,
}

/// Initial guess (sec. 6.3.8): GSC (m_s = h = 1) under Ũ, mapped to the template.
fn start<'a>(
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
        template_for(nx, o.pgsc.controller_order, &p.input_set).map_err(AlgorithmError::Invalid)?;
    let mut p0 = Vec::with_capacity(mc * nu * template.len());
    for params in &lp.parameters[..mc] {
        let pm = parameters_from_gsc(&template, params).map_err(AlgorithmError::Invalid)?;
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
        system: FeedbackSystem::new(&p.model).map_err(AlgorithmError::Invalid)?,
        w: tracking_disturbance(&setup.w, &o.feedback.tracking_tolerance),
        setup,
        x0: x0.clone(),
        template,
        w_shape,
        tc: p.time_horizon / mc as f64,
        mc,
        md: o.settings.deviation_substeps,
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
    let nu = p.input_set.dim();
    let Start {
        ctx,
        p0,
        reference,
        lp_iterations,
        seconds_reference,
        seconds_lp,
    } = start(p, o, &hooks)?;
    let x0 = ctx.x0.clone();
    let threads = s.thread_count();
    let cancelled = || AlgorithmError::Cancelled { step: 0 };
    let reach_clock = std::time::Instant::now();
    let mut seconds_reach = 0.0;
    hooks.report("closed_loop", 0, 1);
    // Q = I, R = I (sec. 6.3.8); when that closed loop cannot be verified (typically: gains
    // too fast for the reach-step budget), R grows by decades up to its bound.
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
        match ctx.evaluate(&p0, &theta0, hooks.cancel) {
            Ok(e) => initial = Some(e),
            Err(_) if hooks.cancel.is_cancelled() => return Err(cancelled()),
            Err(e) => {
                first_failure.get_or_insert(e);
            }
        }
        shift += 1.0;
    }
    let mut bar = initial.ok_or_else(|| {
        AlgorithmError::Invalid(format!(
            "the closed loop of the initial guess (GSC, Q = I, R = 10^k I for k = 0, 1, …) failed: {}",
            first_failure.unwrap_or_default()
        ))
    })?;
    seconds_reach += reach_clock.elapsed().as_secs_f64();
    let mut history = IprocHistory {
        initial_r_shift: bar.theta[nx - 1],
        initial_cost: bar.cost,
        cost: bar.cost,
        status: TrustRegionStop::IterationLimit,
        iterations: Vec::new(),
        seconds_param_reach: 0.0,
        seconds_nlp: 0.0,
    };
    let rule = s.radius_rule();
    let (mut gamma, mut eta) = (s.initial_gamma, s.initial_eta);
    let mut secants = Secants::default();
    let poll_enabled = s.poll_max_weights > 0 && nx - 1 + nu <= s.poll_max_weights;
    // A stop ("converged" or "stationary") waiting for the weight poll.
    let mut pending_stop: Option<TrustRegionStop> = None;
    let mut phase = Phase::Joint;
    // An accepted step since the phase began (the first joint phase always hands over).
    let mut phase_progress = true;
    // At a stop with `weight_phases`: the other phase takes over when this one made progress,
    // with the radii it ended with (the first weight phase with the joint phase's).
    let mut phase_radii = PhaseRadii::default();
    let mut switch_phase = |phase: &mut Phase,
                            progress: &mut bool,
                            secants: &mut Secants,
                            gamma: &mut f64,
                            eta: &mut f64| {
        if !s.weight_phases || !*progress {
            return false;
        }
        *phase = phase_radii.switch(*phase, gamma, eta);
        *progress = false;
        *secants = Secants::default();
        true
    };
    for iteration in 1..=s.max_iterations {
        if hooks.cancel.is_cancelled() {
            return Err(cancelled());
        }
        let (qh, rh) = weights_of(&bar.theta, nx);
        if let Some(status) = pending_stop.take() {
            hooks.report("closed_loop", 0, 1);
            let clock = std::time::Instant::now();
            let poll = ctx.weight_poll(&bar, s.poll_thread_count(), hooks.cancel);
            seconds_reach += clock.elapsed().as_secs_f64();
            if hooks.cancel.is_cancelled() {
                return Err(cancelled());
            }
            evaluations += poll.probes.len();
            let failed = poll.probes.iter().filter(|(_, a)| a.is_none()).count();
            let (q, r) = match &poll.best {
                Some(b) => weights_of(&b.theta, nx),
                None => (qh, rh),
            };
            let it = IprocIteration {
                iteration,
                cost_before: bar.cost,
                model_cost_before: None,
                predicted_cost: None,
                cost_after: poll.best.as_ref().map(|b| b.cost),
                cost_feedforward_only: None,
                predicted_decrease: None,
                actual_decrease: poll.best.as_ref().map(|b| bar.cost - b.cost),
                gamma,
                eta,
                next_gamma: gamma,
                next_eta: eta,
                model_errors: None,
                accepted: poll.best.is_some(),
                phase,
                outcome: if poll.best.is_some() {
                    IterationOutcome::AcceptedPoll
                } else {
                    IterationOutcome::RejectedPoll
                },
                q: q.iter().cloned().collect(),
                r: r.iter().cloned().collect(),
                poll: Some(PollRecord {
                    step: s.poll_step,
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
                note: None,
            };
            report_iteration(&hooks, &it, poll.best.as_ref().map_or(bar.cost, |b| b.cost));
            history.iterations.push(it);
            match poll.best {
                Some(b) => {
                    bar = b;
                    phase_progress = true;
                    continue;
                }
                None => {
                    history.status = status;
                    break;
                }
            }
        }
        let mut it = IprocIteration {
            iteration,
            cost_before: bar.cost,
            model_cost_before: None,
            predicted_cost: None,
            cost_after: None,
            cost_feedforward_only: None,
            predicted_decrease: None,
            actual_decrease: None,
            gamma,
            eta,
            next_gamma: gamma,
            next_eta: eta,
            model_errors: None,
            accepted: false,
            phase,
            outcome: IterationOutcome::Rejected,
            q: qh.iter().cloned().collect(),
            r: rh.iter().cloned().collect(),
            poll: None,
            note: None,
        };
        hooks.report("parameterized_set", 0, 1);
        let clock = std::time::Instant::now();
        let model = ctx.build_model(&bar, gamma, eta, &secants, phase);
        history.seconds_param_reach += clock.elapsed().as_secs_f64();
        let model = match model {
            Ok(m) => m,
            Err(e) => {
                // Alg. 6 leaves `reach_param_ff`'s γ rule open (spec §4.1): halve γ.
                gamma *= 0.5;
                it.next_gamma = gamma;
                it.note = Some(e);
                it.outcome = IterationOutcome::ModelFailed;
                report_iteration(&hooks, &it, bar.cost);
                history.iterations.push(it);
                if gamma < 1e-6 {
                    history.status = TrustRegionStop::Radius;
                    break;
                }
                continue;
            }
        };
        hooks.report("optimization", 0, 1);
        let clock = std::time::Instant::now();
        let Minimized {
            m: m_hat,
            theta: theta_hat,
            value: predicted,
            start,
            solver,
        } = minimize(&model, &o.pgsc.nlp, hooks.cancel).ok_or_else(cancelled)?;
        history.seconds_nlp += clock.elapsed().as_secs_f64();
        let p_hat = model.parameters(&m_hat);
        let (qh, rh) = weights_of(&theta_hat, nx);
        it.q = qh.iter().cloned().collect();
        it.r = rh.iter().cloned().collect();
        it.predicted_cost = Some(predicted);
        let delta = bar.cost - predicted;
        it.predicted_decrease = Some(delta);
        it.model_cost_before = Some(start);
        if p_hat == bar.p && theta_hat == bar.theta {
            it.note = Some(format!(
                "the model's minimizer is the current iterate (NLP: {solver})"
            ));
            it.outcome = IterationOutcome::Stationary;
            report_iteration(&hooks, &it, bar.cost);
            history.iterations.push(it);
            if switch_phase(
                &mut phase,
                &mut phase_progress,
                &mut secants,
                &mut gamma,
                &mut eta,
            ) {
                continue;
            }
            if poll_enabled {
                pending_stop = Some(TrustRegionStop::Stationary);
                continue;
            }
            history.status = TrustRegionStop::Stationary;
            break;
        }
        let stationary = delta < s.tolerance * bar.cost.abs();
        // In the weight phase P̂ = P̄: the run at (P̂, Q̄, R̄) would be z̄'s.
        let extra_needed =
            s.separate_errors && phase == Phase::Joint && theta_hat != bar.theta && !stationary;
        hooks.report("closed_loop", 0, 1);
        let clock = std::time::Instant::now();
        let (hat, extra) = if extra_needed && threads >= 2 {
            std::thread::scope(|sc| {
                let h = sc.spawn(|| ctx.evaluate(&p_hat, &theta_hat, hooks.cancel));
                let x = ctx.evaluate(&p_hat, &bar.theta, hooks.cancel);
                (h.join().expect("no panics in evaluate"), Some(x))
            })
        } else {
            let h = ctx.evaluate(&p_hat, &theta_hat, hooks.cancel);
            let x = extra_needed.then(|| ctx.evaluate(&p_hat, &bar.theta, hooks.cancel));
            (h, x)
        };
        seconds_reach += clock.elapsed().as_secs_f64();
        evaluations += 1 + usize::from(extra.is_some());
        if hooks.cancel.is_cancelled() {
            return Err(cancelled());
        }
        let hat = match hat {
            Ok(h) => h,
            Err(e) => {
                (gamma, eta) = next_radii(&rule, phase, gamma, eta, None);
                it.next_gamma = gamma;
                it.next_eta = eta;
                it.note = Some(format!("closed loop failed: {e}"));
                it.outcome = IterationOutcome::ClosedLoopFailed;
                report_iteration(&hooks, &it, bar.cost);
                history.iterations.push(it);
                if gamma < 1e-6 && eta < 1e-6 {
                    history.status = TrustRegionStop::Radius;
                    break;
                }
                continue;
            }
        };
        it.cost_after = Some(hat.cost);
        it.actual_decrease = Some(bar.cost - hat.cost);
        // Thm. 6.1's errors.
        let j_dx_hat = model
            .cost_with_verified_feedforward(&ctx, &hat.parts, &m_hat, &theta_hat)
            .unwrap_or(f64::INFINITY);
        let e_ff = (predicted - j_dx_hat).abs();
        let (e_dg, e_de) = match &extra {
            Some(Ok(x)) => {
                it.cost_feedforward_only = Some(x.cost);
                let j_dx_x = model
                    .cost_with_verified_feedforward(&ctx, &x.parts, &m_hat, &bar.theta)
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
            None if phase == Phase::Weights => (None, (j_dx_hat - hat.cost).abs()),
            None if theta_hat == bar.theta => (Some((j_dx_hat - hat.cost).abs()), 0.0),
            None => {
                let e = (j_dx_hat - hat.cost).abs();
                (Some(e), e)
            }
        };
        // Errors are measured against the smaller of the predicted decrease and the predicted
        // cost: a step out of a large penalty predicts a large decrease, and errors far above
        // the cost it predicts must still shrink the radii.
        let scale = delta
            .min(predicted.abs())
            .max(1e-12 * bar.cost.abs().max(1e-12));
        let e_gamma = e_ff.max(e_dg.unwrap_or(f64::INFINITY));
        (gamma, eta) = next_radii(&rule, phase, gamma, eta, Some((e_gamma, e_de, scale)));
        it.next_gamma = gamma;
        it.next_eta = eta;
        it.model_errors = Some(ModelErrors {
            feedforward: e_ff,
            deviation_gamma: e_dg,
            deviation_eta: e_de,
        });
        if s.deviation_secants {
            // P from the P-only run if there is one (at θ̄) and θ from the pair; else both
            // from ẑ's run.
            let at_hat = ctx.term_actuals(&model.nlp, &hat.parts);
            let updated = match &extra {
                Some(Ok(x)) => {
                    let at_extra = ctx.term_actuals(&model.nlp, &x.parts);
                    update_secants(
                        &mut secants,
                        &model.nlp,
                        &bar.p,
                        (&x.p, &at_extra),
                        &bar.theta,
                    )
                    .and_then(|_| {
                        update_theta_secants(
                            &mut secants,
                            &model.nlp,
                            (&at_hat, &theta_hat),
                            (&at_extra, &bar.theta),
                        )
                    })
                }
                _ => update_joint_secants(
                    &mut secants,
                    &model.nlp,
                    (&bar.p, &bar.theta),
                    (&hat.p, &theta_hat, &at_hat),
                ),
            };
            updated.map_err(AlgorithmError::Invalid)?;
        }
        // Accept the best verified candidate that lowers J.
        let mut candidate = hat;
        let mut outcome = IterationOutcome::Accepted;
        if let Some(Ok(x)) = extra
            && x.cost < candidate.cost
        {
            candidate = x;
            outcome = IterationOutcome::AcceptedFeedforwardOnly;
        }
        let before = bar.cost;
        let mut converged = false;
        if candidate.cost < bar.cost {
            phase_progress = true;
            it.accepted = true;
            it.outcome = outcome;
            // µ ends the loop only after an accepted model step (Alg. 6 l. 22): the second
            // run's small gains at the old weights say nothing about the weights' optimum.
            converged =
                outcome == IterationOutcome::Accepted && tol(candidate.cost, before) < s.tolerance;
            bar = candidate;
        }
        let it_accepted = it.accepted;
        report_iteration(&hooks, &it, bar.cost);
        history.iterations.push(it);
        // A step predicted below µ·J̄ ends the loop unless it was accepted: then µ decides
        // (a verified gain larger than predicted is worth another iteration).
        let stop = if converged {
            Some(TrustRegionStop::Converged)
        } else if stationary && !it_accepted {
            Some(TrustRegionStop::Stationary)
        } else {
            None
        };
        if stop.is_some()
            && switch_phase(
                &mut phase,
                &mut phase_progress,
                &mut secants,
                &mut gamma,
                &mut eta,
            )
        {
            continue;
        }
        if let Some(status) = stop {
            if poll_enabled {
                pending_stop = Some(status);
                continue;
            }
            history.status = status;
            break;
        }
        if gamma < 1e-6 && eta < 1e-6 {
            history.status = TrustRegionStop::Radius;
            break;
        }
    }
    if let Some(status) = pending_stop {
        // The stop came on the last iteration: no poll.
        history.status = status;
    }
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

/// The radii each phase ended with ([`IprocSettings::weight_phases`]). A phase resumes with
/// its own `(γ, η)`: they measure how far that phase's model was trusted, and the other
/// model's rejected steps say nothing about it (car: the joint phase's rejections left
/// η = 2.6e-4, at which the weight phase stopped at once, csize 0.1170; resumed at its own
/// η = 0.067, 0.1129). The first weight phase starts from the joint phase's radii.
#[derive(Debug, Default)]
struct PhaseRadii {
    joint: Option<(f64, f64)>,
    weights: Option<(f64, f64)>,
}

impl PhaseRadii {
    /// Leaves `phase` with radii `(γ, η)`: returns the other phase and sets its radii (the
    /// weight phase's γ is the joint phase's: `P` is frozen).
    fn switch(&mut self, phase: Phase, gamma: &mut f64, eta: &mut f64) -> Phase {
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
fn next_radii(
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

fn report_iteration(hooks: &Hooks, it: &IprocIteration, cost: f64) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::problem::{Prepared, SynthesisProblem, prepare};

    /// Two tanks with X and X_f added (so every kind of model row is present).
    fn two_tanks() -> (ControlProblem, IprocOptions) {
        let text = include_str!("../../../examples/problems/tanks2_iproc.json");
        let mut v: serde_json::Value = serde_json::from_str(text).unwrap();
        v["state_constraints"] =
            serde_json::json!({"type": "interval", "lower": [7, 7], "upper": [13, 13]});
        v["final_set"] =
            serde_json::json!({"type": "interval", "lower": [9.6, 9.6], "upper": [10.4, 10.4]});
        let sp: SynthesisProblem = serde_json::from_value(v).unwrap();
        let prepared = prepare(&sp).unwrap();
        match prepared.algorithm {
            Prepared::Iproc(o) => (prepared.problem, *o),
            _ => unreachable!("an iPROC problem"),
        }
    }

    /// The weight poll runs the clamped `θ̄ ± h e_i` at `P̄` (steps clamped below h/8 left
    /// out), each probe's J is the verified cost at its weights, the best is the lowest probe
    /// below J̄, and none of it depends on the thread count.
    #[test]
    fn weight_poll_probes_the_clamped_neighbours() {
        let (p, mut o) = two_tanks();
        o.settings.poll_step = 0.5;
        o.settings.poll_round = 0;
        let st = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let ctx = &st.ctx;
        let cancel = Cancel::new();
        // Slow gains (small q₂, large r₁). q₂ 0.04 decades above its lower bound: −h is
        // clamped to 0.04 < h/8, left out; r₁ 0.2 below its upper bound: +h is clamped to +0.2,
        // kept.
        let theta0 = vec![
            o.settings.q_bounds[0].log10() + 0.04,
            o.settings.r_bounds[1].log10() - 0.2,
        ];
        let bar = ctx.evaluate(&st.p0, &theta0, &cancel).unwrap();
        let one = ctx.weight_poll(&bar, 1, &cancel);
        let two = ctx.weight_poll(&bar, 2, &cancel);
        let expected = [
            vec![theta0[0] + 0.5, theta0[1]],
            vec![theta0[0], theta0[1] + 0.2],
            vec![theta0[0], theta0[1] - 0.5],
        ];
        assert_eq!(one.probes.len(), 3);
        for ((theta, cost), want) in one.probes.iter().zip(&expected) {
            for (a, b) in theta.iter().zip(want) {
                assert!((a - b).abs() < 1e-12, "{theta:?} vs {want:?}");
            }
            let direct = ctx.evaluate(&bar.p, theta, &cancel).ok().map(|e| e.cost);
            assert_eq!(*cost, direct);
        }
        assert_eq!(one.probes, two.probes);
        let lowest = one
            .probes
            .iter()
            .filter_map(|(_, c)| *c)
            .fold(f64::INFINITY, f64::min);
        match (&one.best, &two.best) {
            (Some(a), Some(b)) => {
                assert_eq!(a.cost, lowest);
                assert!(a.cost < bar.cost);
                assert_eq!((&a.theta, a.cost), (&b.theta, b.cost));
            }
            (None, None) => assert!(lowest >= bar.cost),
            _ => panic!("the thread count changed the poll"),
        }
    }

    /// In rounds of one probe the poll is the full poll up to its first probe below J̄, which
    /// it takes, the same on one and two threads.
    #[test]
    fn weight_poll_in_rounds_stops_at_the_first_round_below_the_cost() {
        let (p, mut o) = two_tanks();
        o.settings.poll_step = 0.5;
        o.settings.poll_round = 0;
        let mut o_rounds = o.clone();
        o_rounds.settings.poll_round = 1;
        let full_start = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let round_start = no_hooks(|h| start(&p, &o_rounds, &h)).unwrap();
        let cancel = Cancel::new();
        // At q₂ = r₁ = 10 the full poll's probes are: over the step cap, J 0.18, J 0.25, over
        // the cap (J̄ 0.15). With J̄ raised to 0.2 the first probe below it is the second.
        let theta0 = vec![1.0, 1.0];
        let mut bar = full_start
            .ctx
            .evaluate(&full_start.p0, &theta0, &cancel)
            .unwrap();
        bar.cost = 0.2;
        let full = full_start.ctx.weight_poll(&bar, 1, &cancel);
        let one = round_start.ctx.weight_poll(&bar, 1, &cancel);
        let two = round_start.ctx.weight_poll(&bar, 2, &cancel);
        assert_eq!(one.probes, two.probes);
        let first_below = full
            .probes
            .iter()
            .position(|(_, c)| c.is_some_and(|c| c < bar.cost));
        assert_eq!(first_below, Some(1), "{:?}", full.probes);
        // Rounds of one: the failed probe, then the second, taken.
        assert_eq!(one.probes, full.probes[..2]);
        let (a, b) = (one.best.unwrap(), two.best.unwrap());
        assert_eq!(Some(a.cost), full.probes[1].1);
        assert_eq!((&a.theta, a.cost), (&b.theta, b.cost));
        // The full poll takes the lowest below J̄ of all.
        assert_eq!(full.best.unwrap().cost, full.probes[1].1.unwrap());
    }

    /// Each phase resumes with the radii it ended with; the first weight phase starts from the
    /// joint phase's; the weight phase's γ is the joint phase's.
    #[test]
    fn phases_resume_with_their_own_radii() {
        let mut radii = PhaseRadii::default();
        // (phase left, its radii at the switch, the phase entered and its radii).
        let switches = [
            // First hand-over: nothing saved for the weight phase, the radii stay.
            (Phase::Joint, (0.3, 0.1), Phase::Weights, (0.3, 0.1)),
            // The weight phase grew η to 0.4 (γ kept): the joint phase's own radii.
            (Phase::Weights, (0.3, 0.4), Phase::Joint, (0.3, 0.1)),
            // Rejections in the joint phase shrank both; the weight phase resumes at η = 0.4.
            (Phase::Joint, (0.005, 0.001), Phase::Weights, (0.005, 0.4)),
            // And the joint phase at its shrunken radii.
            (Phase::Weights, (0.005, 0.2), Phase::Joint, (0.005, 0.001)),
        ];
        for (left, (mut gamma, mut eta), entered, resumed) in switches {
            assert_eq!(radii.switch(left, &mut gamma, &mut eta), entered);
            assert_eq!((gamma, eta), resumed, "entering {entered:?}");
        }
    }

    /// Thm. 6.1's update: a failed run halves both radii; exact errors grow them by c̄ (up to
    /// 1); errors from ψ̄ on shrink by c̲; the two radii follow their own errors.
    #[test]
    fn radius_update() {
        let rule = IprocSettings::default().radius_rule();
        assert_eq!(
            next_radii(&rule, Phase::Joint, 0.5, 0.25, None),
            (0.25, 0.125)
        );
        assert_eq!(
            next_radii(&rule, Phase::Joint, 0.5, 0.25, Some((0.0, 0.0, 1.0))),
            (1.0, 0.5)
        );
        assert_eq!(
            next_radii(&rule, Phase::Joint, 0.3, 0.8, Some((0.0, 0.0, 1.0))),
            (0.6, 1.0)
        );
        let (g, e) = next_radii(&rule, Phase::Joint, 0.5, 0.5, Some((1.0, 0.05, 1.0)));
        assert_eq!(g, 0.5 * 0.25);
        // v(ψ/2) = (c̄ + 1)/2 with ψ = 0.1·scale.
        assert!((e - 0.5 * 1.5).abs() < 1e-15);
        let (g, _) = next_radii(
            &rule,
            Phase::Joint,
            0.5,
            0.5,
            Some((f64::INFINITY, 0.0, 1.0)),
        );
        assert_eq!(g, 0.125);
    }

    /// Broyden's update makes the model's deviation terms exact at the measured run
    /// (`ρ̃(P̂, θ̄) = ρ(P̂, θ̄)` on verified sets) and leaves them unchanged across `ΔP`; the
    /// θ-update makes the model's change from θ̄ to θ̂ the verified one.
    #[test]
    fn secants_reproduce_the_measured_run_and_nothing_across_it() {
        let (p, o) = two_tanks();
        let st = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let ctx = &st.ctx;
        let theta = vec![0.1, 0.2];
        let cancel = Cancel::new();
        let bar = ctx.evaluate(&st.p0, &theta, &cancel).unwrap();
        let gamma = 0.25;
        let plain = ctx
            .build_model(&bar, gamma, 0.5, &Secants::default(), Phase::Joint)
            .unwrap();
        let np = bar.p.len();
        // A step of the feedforward parameters only (θ̄ kept), as the second run of Alg. 6.
        let mut rng = crate::rng::SplitMix64::new(11);
        let (run, m) = random_step_run(ctx, &bar, &plain, &mut rng, &theta);
        let mut secants = Secants::default();
        let at_run = ctx.term_actuals(&plain.nlp, &run.parts);
        update_secants(&mut secants, &plain.nlp, &bar.p, (&run.p, &at_run), &theta).unwrap();
        let learned = ctx
            .build_model(&bar, gamma, 0.5, &secants, Phase::Joint)
            .unwrap();
        let before = plain.nlp.terms_at(&m, &theta).unwrap().values;
        let after = learned.nlp.terms_at(&m, &theta).unwrap().values;
        let mut moved = 0;
        for (t, term) in learned.nlp.rows.terms.iter().enumerate() {
            let actual = ctx.term_actual(term.key, &term.dir, &run.parts).unwrap();
            assert!(
                (after[t] - actual).abs() <= 1e-9 * (1.0 + actual.abs()),
                "{:?}: model {} after the update, verified {actual}",
                term.key,
                after[t]
            );
            if (before[t] - actual).abs() > 1e-6 * (1.0 + actual.abs()) {
                moved += 1;
            }
        }
        // The run's deviation sets differ from z̄'s, so the plain model missed some of them.
        assert!(moved > 0);
        // Across ΔP the secant adds nothing.
        let dm = DVector::from_column_slice(&m);
        let mut across = DVector::from_fn(np, |_, _| rng.uniform_in(-0.3, 0.3));
        across -= &dm * (across.dot(&dm) / dm.norm_squared());
        let a: Vec<f64> = across.iter().cloned().collect();
        let before = plain.nlp.terms_at(&a, &theta).unwrap().values;
        let after = learned.nlp.terms_at(&a, &theta).unwrap().values;
        for (x, y) in before.iter().zip(&after) {
            assert!((x - y).abs() <= 1e-9 * (1.0 + x.abs()));
        }
        // The model still equals J at the anchor.
        let j0 = learned.nlp.penalized(&vec![0.0; np], &theta);
        assert!((j0 - bar.cost).abs() <= 1e-9 * bar.cost.abs().max(1.0));

        // θ: from the pair (P̂, θ̂), (P̂, θ̄) the model's change in θ at P̂ becomes the
        // verified one.
        let theta_hat = vec![-0.2, 0.5];
        let hat = ctx.evaluate(&run.p, &theta_hat, &cancel).unwrap();
        let at_hat = ctx.term_actuals(&learned.nlp, &hat.parts);
        update_theta_secants(
            &mut secants,
            &learned.nlp,
            (&at_hat, &theta_hat),
            (&at_run, &theta),
        )
        .unwrap();
        let both = ctx
            .build_model(&bar, gamma, 0.5, &secants, Phase::Joint)
            .unwrap();
        let at_hat = both.nlp.terms_at(&m, &theta_hat).unwrap().values;
        let at_bar = both.nlp.terms_at(&m, &theta).unwrap().values;
        let plain_change: Vec<f64> = {
            let a = plain.nlp.terms_at(&m, &theta_hat).unwrap().values;
            let b = plain.nlp.terms_at(&m, &theta).unwrap().values;
            a.iter().zip(&b).map(|(a, b)| a - b).collect()
        };
        let mut corrected = 0;
        for (t, term) in both.nlp.rows.terms.iter().enumerate() {
            let a = ctx.term_actual(term.key, &term.dir, &hat.parts).unwrap();
            let b = ctx.term_actual(term.key, &term.dir, &run.parts).unwrap();
            let model_change = at_hat[t] - at_bar[t];
            assert!(
                (model_change - (a - b)).abs() <= 1e-9 * (1.0 + (a - b).abs()),
                "{:?}: model change {model_change}, verified {}",
                term.key,
                a - b
            );
            if (plain_change[t] - (a - b)).abs() > 1e-6 * (1.0 + (a - b).abs()) {
                corrected += 1;
            }
        }
        assert!(
            corrected > 0,
            "the ellipsoids alone already matched every term"
        );
        // Both secants vanish at the anchor.
        let j0 = both.nlp.penalized(&vec![0.0; np], &theta);
        assert!((j0 - bar.cost).abs() <= 1e-9 * bar.cost.abs().max(1.0));
    }

    /// The verified run at a random feedforward step `|m_i| ≤ 0.05` of `plain` with weights
    /// `theta`, and the step as taken (`P` is clamped to [−1, 1]).
    fn random_step_run(
        ctx: &Context,
        bar: &Evaluation,
        plain: &LocalModel,
        rng: &mut crate::rng::SplitMix64,
        theta: &[f64],
    ) -> (Evaluation, Vec<f64>) {
        let m: Vec<f64> = (0..bar.p.len())
            .map(|_| rng.uniform_in(-0.05, 0.05))
            .collect();
        let run = ctx
            .evaluate(&plain.parameters(&m), theta, &Cancel::new())
            .unwrap();
        let taken = run
            .p
            .iter()
            .zip(&bar.p)
            .map(|(p, pb)| (p - pb) / plain.scale)
            .collect();
        (run, taken)
    }

    /// The joint update from one run at `(P̂, θ̂)` makes the model exact there, adds nothing
    /// across `(ΔP, Δθ)` nor at the anchor, and splits the correction by the step's parts.
    #[test]
    fn joint_secants_reproduce_the_run_and_nothing_across_it() {
        let (p, o) = two_tanks();
        let st = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let ctx = &st.ctx;
        let theta = vec![0.1, 0.2];
        let cancel = Cancel::new();
        let bar = ctx.evaluate(&st.p0, &theta, &cancel).unwrap();
        let (gamma, eta) = (0.25, 0.5);
        let plain = ctx
            .build_model(&bar, gamma, eta, &Secants::default(), Phase::Joint)
            .unwrap();
        let np = bar.p.len();
        let mut rng = crate::rng::SplitMix64::new(13);
        let theta_hat = vec![-0.1, 0.45];
        let (run, m) = random_step_run(ctx, &bar, &plain, &mut rng, &theta_hat);
        let mut secants = Secants::default();
        let at_run = ctx.term_actuals(&plain.nlp, &run.parts);
        update_joint_secants(
            &mut secants,
            &plain.nlp,
            (&bar.p, &theta),
            (&run.p, &theta_hat, &at_run),
        )
        .unwrap();
        let learned = ctx
            .build_model(&bar, gamma, eta, &secants, Phase::Joint)
            .unwrap();
        let before = plain.nlp.terms_at(&m, &theta_hat).unwrap().values;
        let after = learned.nlp.terms_at(&m, &theta_hat).unwrap().values;
        let dp = DVector::from_iterator(np, run.p.iter().zip(&bar.p).map(|(a, b)| a - b));
        let dt = DVector::from_iterator(2, theta_hat.iter().zip(&theta).map(|(a, b)| a - b));
        let mut moved = 0;
        for (t, term) in learned.nlp.rows.terms.iter().enumerate() {
            let actual = ctx.term_actual(term.key, &term.dir, &run.parts).unwrap();
            assert!(
                (after[t] - actual).abs() <= 1e-9 * (1.0 + actual.abs()),
                "{:?}: model {} after the update, verified {actual}",
                term.key,
                after[t]
            );
            if (before[t] - actual).abs() > 1e-6 * (1.0 + actual.abs()) {
                moved += 1;
                // The split: g_P ∥ ΔP, g_θ ∥ Δθ, with the same factor.
                let (gp, gt) = (&secants.p[&term.key], &secants.theta[&term.key]);
                let c = gt.dot(&dt) / dt.norm_squared();
                assert!((gp - &dp * c).amax() <= 1e-12 * (1.0 + gp.amax()));
                assert!((gt - &dt * c).amax() <= 1e-12 * (1.0 + gt.amax()));
            }
        }
        assert!(moved > 0);
        // Across the step (P moved across ΔP, θ across Δθ) nothing is added.
        let dm = DVector::from_column_slice(&m);
        let mut across = DVector::from_fn(np, |_, _| rng.uniform_in(-0.3, 0.3));
        across -= &dm * (across.dot(&dm) / dm.norm_squared());
        let a: Vec<f64> = across.iter().cloned().collect();
        let theta_across = vec![theta[0] + 0.05 * dt[1], theta[1] - 0.05 * dt[0]];
        let before = plain.nlp.terms_at(&a, &theta_across).unwrap().values;
        let after = learned.nlp.terms_at(&a, &theta_across).unwrap().values;
        for (x, y) in before.iter().zip(&after) {
            assert!((x - y).abs() <= 1e-9 * (1.0 + x.abs()));
        }
        let j0 = learned.nlp.penalized(&vec![0.0; np], &theta);
        assert!((j0 - bar.cost).abs() <= 1e-9 * bar.cost.abs().max(1.0));
    }

    fn dense(t: &Triplets, rows: usize, cols: usize) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(rows, cols);
        for &(i, j, v) in t {
            m[(i, j)] += v;
        }
        m
    }

    /// `J̃(z̄) = J(z̄)` (the model is anchored on the verified sets, sec. 6.3.4), and the
    /// model's constraint Jacobian — the CARE gain derivatives, the shape recursion and the
    /// chain rule into log-weights — and its θ-Hessian agree with central differences.
    #[test]
    fn model_equals_cost_at_the_anchor_and_derivatives_match_differences() {
        check_model(DeviationShape::Ellipsoid);
    }

    /// The same with the zonotope deviation model.
    #[test]
    fn zonotope_model_equals_cost_at_the_anchor_and_derivatives_match_differences() {
        check_model(DeviationShape::Zonotope);
    }

    /// The weight phase's model: `M` is fixed at 0 by its bounds, the deviation terms are the
    /// zonotope's (the example's shape is the ellipsoid), it is still exact at the anchor,
    /// and its minimizer keeps `P̄` and moves only the weights.
    #[test]
    fn weight_phase_model_freezes_p_on_the_zonotope_model() {
        let (p, o) = two_tanks();
        assert_eq!(o.settings.deviation_shape, DeviationShape::Ellipsoid);
        let st = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let ctx = &st.ctx;
        let bar = ctx.evaluate(&st.p0, &[0.1, 0.2], &Cancel::new()).unwrap();
        let joint = ctx
            .build_model(&bar, 0.5, 0.5, &Secants::default(), Phase::Joint)
            .unwrap();
        let model = ctx
            .build_model(&bar, 0.5, 0.5, &Secants::default(), Phase::Weights)
            .unwrap();
        assert_eq!(joint.nlp.shape, DeviationShape::Ellipsoid);
        assert_eq!(model.nlp.shape, DeviationShape::Zonotope);
        let np = model.p_bar.len();
        let (lo, hi) = model.nlp.bounds();
        let (jlo, jhi) = joint.nlp.bounds();
        assert!((0..np).all(|k| lo[k] == 0.0 && hi[k] == 0.0));
        assert!((0..np).any(|k| jlo[k] < 0.0 || jhi[k] > 0.0));
        // The η-box is the same in both phases.
        let nb = model.nlp.nb();
        let th = model.nlp.n_theta();
        assert_eq!(lo[nb..nb + th], jlo[nb..nb + th]);
        assert_eq!(hi[nb..nb + th], jhi[nb..nb + th]);
        let j0 = model.nlp.penalized(&vec![0.0; np], &bar.theta);
        assert!((j0 - bar.cost).abs() <= 1e-9 * bar.cost.abs().max(1.0));
        let min = minimize(&model, &o.pgsc.nlp, &Cancel::new()).unwrap();
        assert!(min.m.iter().all(|&m| m == 0.0));
        assert_eq!(model.parameters(&min.m), bar.p);
        assert!(min.value <= j0);
    }

    fn check_model(shape: DeviationShape) {
        let (p, mut o) = two_tanks();
        o.settings.deviation_shape = shape;
        let st = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let ctx = &st.ctx;
        let theta0 = vec![0.1, 0.2];
        let bar = ctx.evaluate(&st.p0, &theta0, &Cancel::new()).unwrap();
        // Secants on every term, so their M-columns are checked too.
        let plain = ctx
            .build_model(&bar, 0.5, 0.5, &Secants::default(), Phase::Joint)
            .unwrap();
        let np = plain.p_bar.len();
        let nth = bar.theta.len();
        let mut rng = crate::rng::SplitMix64::new(5);
        let mut secants = Secants::default();
        for t in &plain.nlp.rows.terms {
            let g = DVector::from_fn(np, |_, _| rng.uniform_in(-0.5, 0.5));
            let h = DVector::from_fn(nth, |_, _| rng.uniform_in(-0.5, 0.5));
            secants.p.insert(t.key, g);
            secants.theta.insert(t.key, h);
        }
        let model = ctx
            .build_model(&bar, 0.5, 0.5, &secants, Phase::Joint)
            .unwrap();
        let nlp = &model.nlp;
        let rows = &nlp.rows;
        assert!(!rows.input.is_empty() && !rows.state.is_empty() && !rows.final_rows.is_empty());
        let j0 = nlp.penalized(&vec![0.0; np], &bar.theta);
        assert!(
            (j0 - bar.cost).abs() <= 1e-9 * bar.cost.abs().max(1.0),
            "J̃(z̄) = {j0}, J(z̄) = {}",
            bar.cost
        );
        // The model with verified feedforward sets at z̄ itself is J up to the time grid of
        // the X rows (per m_d-substep the largest feedforward support plus the anchor).
        let j_dx = model
            .cost_with_verified_feedforward(ctx, &bar.parts, &vec![0.0; np], &bar.theta)
            .unwrap();
        assert!(j_dx >= bar.cost - 1e-9 * bar.cost.abs().max(1.0));

        // A point inside the bounds, away from z̄.
        let (lo, hi) = nlp.bounds();
        let n = nlp.num_vars();
        let nb = nlp.nb();
        let z: Vec<f64> = (0..n)
            .map(|k| {
                let (a, b) = (lo[k].max(-1.0), hi[k].min(1.0));
                if k >= nb && k < nb + nlp.n_theta() {
                    a + (b - a) * rng.uniform_in(0.3, 0.7)
                } else {
                    a + (b - a) * rng.uniform_in(0.0, 1.0)
                }
            })
            .collect();
        let m = nlp.num_ineq();
        let (jg, _) = nlp.jacobians(&z).unwrap();
        let analytic = dense(&jg, m, n);
        let h = 1e-6;
        for k in 0..n {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[k] += h;
            zm[k] -= h;
            let (gp, _) = nlp.constraints(&zp).unwrap();
            let (gm, _) = nlp.constraints(&zm).unwrap();
            for i in 0..m {
                let fd = (gp[i] - gm[i]) / (2.0 * h);
                let a = analytic[(i, k)];
                assert!(
                    (fd - a).abs() <= 1e-5 * (1.0 + a.abs()),
                    "∂g_{i}/∂z_{k}: analytic {a}, differences {fd}"
                );
            }
        }
        let g = nlp.gradient(&z).unwrap();
        for k in 0..n {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[k] += h;
            zm[k] -= h;
            let fd = (nlp.objective(&zp).unwrap() - nlp.objective(&zm).unwrap()) / (2.0 * h);
            assert!((fd - g[k]).abs() <= 1e-6 * (1.0 + g[k].abs()));
        }
        // The secant parts are linear: 2γ g·M + h·(θ − θ̄).
        let m_point = &z[..np];
        let theta_point = &z[nb..nb + nlp.n_theta()];
        let with = nlp.terms_at(m_point, theta_point).unwrap();
        let without = plain.nlp.terms_at(m_point, theta_point).unwrap();
        let d_theta =
            DVector::from_iterator(nth, theta_point.iter().zip(&bar.theta).map(|(a, b)| a - b));
        for (t, term) in rows.terms.iter().enumerate() {
            let expected = secants.p[&term.key].dot(&DVector::from_column_slice(m_point))
                * model.scale
                + secants.theta[&term.key].dot(&d_theta);
            let got = with.values[t] - without.values[t];
            assert!((got - expected).abs() <= 1e-12 * (1.0 + expected.abs()));
        }
        // The θ-block of the Lagrangian Hessian against differences of λᵀ∇g.
        let lambda: Vec<f64> = (0..m).map(|_| rng.uniform_in(0.0, 1.0)).collect();
        let hess = dense(&nlp.hessian(&z, 1.0, &lambda, &[]).unwrap().unwrap(), n, n);
        let grad_l = |z: &[f64]| -> Vec<f64> {
            let (j, _) = nlp.jacobians(z).unwrap();
            let mut out = vec![0.0; n];
            for (i, k, v) in j {
                out[k] += lambda[i] * v;
            }
            out
        };
        let hh = 1e-5;
        for a in nb..nb + nlp.n_theta() {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[a] += hh;
            zm[a] -= hh;
            let (gp, gm) = (grad_l(&zp), grad_l(&zm));
            for b in nb..nb + nlp.n_theta() {
                let fd = (gp[b] - gm[b]) / (2.0 * hh);
                let an = if a <= b { hess[(a, b)] } else { hess[(b, a)] };
                assert!(
                    (fd - an).abs() <= 1e-4 * (1.0 + an.abs()),
                    "H[{a},{b}]: {an} vs {fd}"
                );
            }
        }
    }
}
