//! The closed loop of thesis ch. 6 shared by ROC and iPROC: a piecewise-constant feedforward
//! `u_ff(β)` plus a continuous LQR feedback on the deviation from the undisturbed feedforward
//! trajectory, `u(t) = u_ff^{(j)}(β) + K^{(j)} (x(t) − x_ff(t))` (6.1)–(6.2).
//!
//! Verified reachability runs on the extended state `[x; x_ff; u_ff]` (thesis sec. 6.3.2) with
//! polynomial zonotopes, so `x` and `x_ff` keep their common dependence on the initial factors
//! β and the deviation `x − x_ff` is only what the disturbance causes. The online `x_ff` is
//! integrated numerically; its error `e`, `|e_i| ≤ ε_i`, is a disturbance of the verified
//! model (`u = u_ff + K(x − x_ff − e)`), so any online integration within ε is covered
//! (api/controller.md; spec feedback-synthesis §6.2 option (iii)).

use crate::dynamics::{ExprModel, FeedbackNames, Model, ModelSpec};
use crate::optim::lqr::{LqrError, care, controllability_rank};
use crate::reach::ReachError;
use crate::reach::lin::InputSet;
use crate::reach::poly::{PolyOptions, reach_poly};
use crate::sets::{HPolytope, PolyZonotope, Zonotope};
use nalgebra::{DMatrix, DVector};

use crate::synth::core::closed_loop::{containment_margin, law_terms, replace_rows};
use crate::synth::core::generator_lp::{GscLp, solve_gsc_lp};
use crate::synth::core::polynomial::{PolyMap, Template};
use crate::synth::core::problem::{AlgorithmError, CommonOptions, ControlProblem, Setup};
use crate::synth::core::reference::ReferenceTrajectory;
use crate::synth::hooks::{Cancel, Hooks};

use crate::synth::records::WeightSearchIteration;

mod error;
pub use self::error::FeedbackError;

/// The options ROC and iPROC share (api/problem.md).
#[derive(Debug, Clone)]
pub struct FeedbackOptions {
    /// Ũ ⊆ U of the GSC feedforward (ROC) or of the initial guess (iPROC).
    pub tightened_input_set: HPolytope,
    /// The original X and X_f the closed loop must meet (U is the problem's).
    pub state_set: Option<HPolytope>,
    pub final_set: Option<HPolytope>,
    /// σ of the exact penalty in the cost.
    pub sigma: f64,
    /// Most reachability steps per controller interval (faster gains fail the run).
    pub max_reach_steps: usize,
    /// How far iPROC may raise `max_reach_steps` when its iterate still misses a constraint
    /// at a stop (×4 at a time): the default budget's 16-fold when the problem leaves
    /// `max_reach_steps_per_substep` open, else the problem's value (no raise).
    pub max_reach_steps_limit: usize,
    /// Bound ε of the online x_ff error (one per state).
    pub tracking_tolerance: DVector<f64>,
}

/// The extended closed-loop model `[x; x_ff; u_ff]` of a system, compiled per gain.
#[derive(Debug, Clone)]
pub struct FeedbackSystem {
    spec: ModelSpec,
    names: FeedbackNames,
    pub nx: usize,
    pub nu: usize,
    pub nw: usize,
}

impl FeedbackSystem {
    pub fn new(model: &ModelSpec) -> Result<FeedbackSystem, FeedbackError> {
        let (spec, names) = model
            .feedback_extended()
            .map_err(FeedbackError::Extension)?;
        Ok(FeedbackSystem {
            spec,
            names,
            nx: model.states.len(),
            nu: model.inputs.len(),
            nw: model.disturbances.len(),
        })
    }

    /// The extended model with the gain `K` (n_u × n_x).
    pub fn compile(&self, k: &DMatrix<f64>) -> Result<ExprModel, FeedbackError> {
        if k.shape() != (self.nu, self.nx) || k.iter().any(|v| !v.is_finite()) {
            return Err(FeedbackError::GainShape {
                nu: self.nu,
                nx: self.nx,
            });
        }
        let mut spec = self.spec.clone();
        for (i, row) in self.names.gains.iter().enumerate() {
            for (j, name) in row.iter().enumerate() {
                spec.parameters.insert(name.clone(), k[(i, j)]);
            }
        }
        ExprModel::from_spec(spec).map_err(FeedbackError::ClosedLoopModel)
    }
}

/// The disturbance set `[W; E]` of the extended model, `E = ⟨0, diag(ε)⟩`.
pub fn tracking_disturbance(w: &InputSet, eps: &DVector<f64>) -> InputSet {
    let (nw, mw) = (w.center.len(), w.generators.ncols());
    let nx = eps.len();
    let mut center = DVector::zeros(nw + nx);
    center.rows_mut(0, nw).copy_from(&w.center);
    let mut generators = DMatrix::zeros(nw + nx, mw + nx);
    generators
        .view_mut((0, 0), (nw, mw))
        .copy_from(&w.generators);
    for i in 0..nx {
        generators[(nw + i, mw + i)] = eps[i];
    }
    InputSet { center, generators }
}

/// Default bound ε of the online `x_ff` error: `10⁻⁶ · max(1, |c_i| + Σ_k |G_ik|)` of X(0),
/// six orders below the initial set's scale and far above DOPRI5's error at the tolerances
/// the online law uses (api/controller.md).
pub fn default_tracking_tolerance(x0: &Zonotope) -> DVector<f64> {
    DVector::from_iterator(
        x0.dim(),
        (0..x0.dim())
            .map(|i| 1e-6 * (x0.center()[i].abs() + x0.generators().row(i).abs().sum()).max(1.0)),
    )
}

/// `(A, B)` of one controller interval.
pub type LinearPair = (DMatrix<f64>, DMatrix<f64>);

/// `(A^{(j)}, B^{(j)}) = (∂f/∂x, ∂f/∂u)` at the linearization points `(x_lin^{(j)}, u_lin^{(j)})`,
/// `w = 0` (thesis (6.20)–(6.21)); errors when a pair is not controllable (Cor. 2.1).
pub fn linearize_for_gains(
    model: &dyn Model,
    points: &[(DVector<f64>, DVector<f64>)],
) -> Result<Vec<LinearPair>, FeedbackError> {
    let d = model.dims();
    points
        .iter()
        .enumerate()
        .map(|(j, (x, u))| {
            let mut z = x.iter().cloned().collect::<Vec<f64>>();
            z.extend(u.iter());
            z.extend(std::iter::repeat_n(0.0, d.disturbances));
            let jac = model
                .jacobians_xuw(&z)
                .map_err(|source| FeedbackError::Linearization {
                    interval: j,
                    source,
                })?;
            let rank = controllability_rank(&jac.x, &jac.u);
            if rank < d.states {
                return Err(FeedbackError::NotControllable {
                    interval: j,
                    error: LqrError::NotControllable { rank, n: d.states },
                });
            }
            Ok((jac.x, jac.u))
        })
        .collect()
}

/// LQR gains `K^{(j)} = LQR(A^{(j)}, B^{(j)}, diag(q), diag(r))` (6.23) of the linearizations
/// of [`linearize_for_gains`].
pub fn lqr_gains(
    systems: &[LinearPair],
    q: &DVector<f64>,
    r: &DVector<f64>,
) -> Result<Vec<DMatrix<f64>>, FeedbackError> {
    let qm = DMatrix::from_diagonal(q);
    let rm = DMatrix::from_diagonal(r);
    systems
        .iter()
        .enumerate()
        .map(|(j, (a, b))| {
            care(a, b, &qm, &rm)
                .map(|l| l.k)
                .map_err(|source| FeedbackError::Lqr {
                    interval: j,
                    source,
                })
        })
        .collect()
}

/// Most reachability steps of one controller interval any option may allow.
pub const MAX_STEPS_PER_INTERVAL: usize = 20_000;

/// Reachability steps per interval: at least `min_steps`, and enough that
/// `‖A + B K^{(j)}‖∞ · Δt ≤ 1` for the linearization of the interval; an error when that
/// takes more than `max_steps`. Fast feedback makes the abstraction-error iteration diverge
/// on longer steps; the cap is what bounds the gains of a search (the thesis' fixed step does
/// the same implicitly; docs/decisions/synthesis.md §4).
pub fn reach_steps_for_gains(
    systems: &[LinearPair],
    gains: &[DMatrix<f64>],
    tc: f64,
    min_steps: usize,
    max_steps: usize,
) -> Result<Vec<usize>, FeedbackError> {
    systems
        .iter()
        .zip(gains)
        .enumerate()
        .map(|(j, ((a, b), k))| {
            let a_cl = a + b * k;
            let norm = (0..a_cl.nrows())
                .map(|i| a_cl.row(i).abs().sum())
                .fold(0.0, f64::max);
            let steps = (tc * norm).ceil().max(min_steps as f64);
            if steps > max_steps.min(MAX_STEPS_PER_INTERVAL) as f64 {
                return Err(FeedbackError::ReachSteps {
                    interval: j,
                    norm,
                    steps,
                    max_steps,
                });
            }
            Ok(steps as usize)
        })
        .collect()
}

/// Verified closed-loop sets over the horizon.
#[derive(Debug, Clone)]
pub struct FeedbackLoop {
    /// `(t0, t1, X)`: time-interval sets of `x`.
    pub time_interval: Vec<(f64, f64, Zonotope)>,
    /// Applied inputs `u_ff + K(x − x_ff − e)` over every time interval.
    pub inputs: Vec<Zonotope>,
    /// `[x; x_ff]` over every time interval and at the end of every reach step (PZs in β).
    pub interval_states: Vec<PolyZonotope>,
    pub point_states: Vec<PolyZonotope>,
    /// Ids of the factors β (one per generator of the initial parallelotope).
    pub beta_ids: Vec<u64>,
    /// `x` at `t_f`.
    pub end: Zonotope,
}

fn rows_zonotope(pz: &PolyZonotope, first: usize, len: usize) -> Zonotope {
    let z = pz.to_zonotope();
    Zonotope::from_parts_unchecked(
        z.center().rows(first, len).into_owned(),
        z.generators().rows(first, len).into_owned(),
    )
}

/// What a verified closed loop of ch. 6 runs on ([`feedback_closed_loop`]): `models[j]` is
/// [`FeedbackSystem::compile`] with `gains[j]` and `laws[j]` the feedforward of interval `j`
/// (of length `tc`, `reach_steps[j]` steps), `w` the extended disturbance
/// ([`tracking_disturbance`] with the bound `eps`).
#[derive(Debug, Clone, Copy)]
pub struct FeedbackLoopInput<'a> {
    pub system: &'a FeedbackSystem,
    pub models: &'a [ExprModel],
    pub gains: &'a [DMatrix<f64>],
    pub x0: &'a Zonotope,
    pub laws: &'a [PolyMap],
    pub w: &'a InputSet,
    pub eps: &'a DVector<f64>,
    pub tc: f64,
    pub reach_steps: &'a [usize],
    pub opts: &'a PolyOptions,
}

/// Closed-loop reachability of (6.1) from the parallelotope `x0` (thesis sec. 6.3.2): the
/// initial set `[x0(β); x0(β); u_ff^{(0)}(β)]`; at every controller switch the `u_ff` rows are
/// replaced by the next law in the same factors β. `models[j]` is
/// [`FeedbackSystem::compile`] with `gains[j]`, `w` the extended disturbance
/// ([`tracking_disturbance`] with the bound `eps`), `reach_steps[j]` steps in interval `j`
/// (of length `tc`).
pub fn feedback_closed_loop(
    run: &FeedbackLoopInput,
    cancel: &Cancel,
) -> Result<FeedbackLoop, ReachError> {
    feedback_closed_loop_monitored(run, cancel, &mut |_| true)
        .map(|cl| cl.expect("the monitor never stops"))
}

/// [`feedback_closed_loop`] that shows the sets so far to `go_on` after every interval
/// (controller switch); `Ok(None)` when it returns false (`end` not computed).
pub fn feedback_closed_loop_monitored(
    run: &FeedbackLoopInput,
    cancel: &Cancel,
    go_on: &mut dyn FnMut(&FeedbackLoop) -> bool,
) -> Result<Option<FeedbackLoop>, ReachError> {
    let FeedbackLoopInput {
        system,
        models,
        gains,
        x0,
        laws,
        w,
        eps,
        tc,
        reach_steps,
        opts,
    } = *run;
    let (nx, nu) = (system.nx, system.nu);
    let l = x0.num_generators();
    let n_ext = 2 * nx + nu;
    if models.len() != laws.len()
        || gains.len() != laws.len()
        || reach_steps.len() != laws.len()
        || reach_steps.contains(&0)
        || laws.is_empty()
        || laws.iter().any(|p| p.dim() != nu || p.vars() != l)
        || x0.dim() != nx
        || eps.len() != nx
    {
        return Err(ReachError::Invalid(format!(
            "one model, gain and law ({l} factors → {nu} inputs) per interval; x0 and ε of dimension {nx}"
        )));
    }
    let mut center = DVector::zeros(n_ext);
    center.rows_mut(0, nx).copy_from(x0.center());
    center.rows_mut(nx, nx).copy_from(x0.center());
    let mut gens = DMatrix::zeros(n_ext, l);
    gens.view_mut((0, 0), (nx, l)).copy_from(x0.generators());
    gens.view_mut((nx, 0), (nx, l)).copy_from(x0.generators());
    let start = PolyZonotope::from_zonotope(&Zonotope::new(center, gens)?);
    let ids = start.ids().to_vec();
    let mut z = start;
    let mut out = FeedbackLoop {
        time_interval: Vec::new(),
        inputs: Vec::new(),
        interval_states: Vec::new(),
        point_states: Vec::new(),
        beta_ids: ids.clone(),
        end: x0.clone(),
    };
    let state_rows = |pz: &PolyZonotope| -> Result<PolyZonotope, ReachError> {
        crate::synth::core::closed_loop::pz_rows(pz, 0, 2 * nx)
    };
    for (j, ((law, model), k)) in laws.iter().zip(models).zip(gains).enumerate() {
        let steps = reach_steps[j];
        let dt = tc / steps as f64;
        let step_opts = PolyOptions {
            time_step: dt,
            ..*opts
        };
        let (c, terms) = law_terms(law, &ids);
        z = replace_rows(&z, 2 * nx, &c, &terms)?;
        let (ti, tp) = reach_poly(model, &z, &InputSet::none(), w, steps, &step_opts, cancel)?;
        // u = [K, −K, I] [x; x_ff; u_ff] − K e.
        let mut map = DMatrix::zeros(nu, n_ext);
        map.view_mut((0, 0), (nu, nx)).copy_from(k);
        map.view_mut((0, nx), (nu, nx)).copy_from(&(-k));
        for i in 0..nu {
            map[(i, 2 * nx + i)] = 1.0;
        }
        let tracking = Zonotope::new(DVector::zeros(nu), k * DMatrix::from_diagonal(eps))?;
        let t0 = j as f64 * tc;
        for (s, set) in ti.iter().enumerate() {
            out.time_interval.push((
                t0 + s as f64 * dt,
                t0 + (s + 1) as f64 * dt,
                rows_zonotope(set, 0, nx),
            ));
            out.inputs.push(
                set.linear_map(&map)?
                    .to_zonotope()
                    .minkowski_sum(&tracking)?,
            );
            out.interval_states.push(state_rows(set)?);
        }
        for set in &tp {
            out.point_states.push(state_rows(set)?);
        }
        z = tp.last().expect("steps ≥ 1").clone();
        if j + 1 < laws.len() && !go_on(&out) {
            return Ok(None);
        }
    }
    out.end = rows_zonotope(&z, 0, nx);
    Ok(Some(out))
}

/// `(Ẑ(R_xff), Ẑ(R ⊕ₑ −R_xff))`: the x_ff block and the deviation `x − x_ff` of a `[x; x_ff]`
/// PZ (thesis (6.31)), the deviation by the exact map `[I, −I]` before Prop. 4.4, so the
/// common dependence on β cancels.
pub fn feedforward_and_deviation(
    pz: &PolyZonotope,
    nx: usize,
) -> Result<(Zonotope, Zonotope), ReachError> {
    if pz.dim() != 2 * nx {
        return Err(ReachError::Invalid(format!(
            "[x; x_ff] has dimension {}, expected {}",
            pz.dim(),
            2 * nx
        )));
    }
    let mut diff = DMatrix::zeros(nx, 2 * nx);
    for i in 0..nx {
        diff[(i, i)] = 1.0;
        diff[(i, nx + i)] = -1.0;
    }
    let ff = crate::synth::core::closed_loop::pz_rows(pz, nx, nx)?.to_zonotope();
    Ok((ff, pz.linear_map(&diff)?.compact().to_zonotope()))
}

/// `Σ_i (|c_i| + ‖G_(i,:)‖₁) = 1ᵀ max(ρ(−I), ρ(I))` of a zonotope (thesis (6.37); an upper bound
/// of `max ‖Δx‖₁`, spec §4.5).
pub fn box_norm(z: &Zonotope) -> f64 {
    z.center().abs().sum() + z.generators().abs().sum()
}

/// The neighbours of `x` at `step` (clamped to `[lo, hi]`, duplicates and `x` itself left
/// out), coordinate by coordinate, `+` before `−`; the last accepted move first and its
/// reverse (back towards the previous incumbent) last.
pub(super) fn poll_points(
    x: &[f64],
    step: f64,
    lo: &[f64],
    hi: &[f64],
    last_move: Option<(usize, f64)>,
) -> Vec<Vec<f64>> {
    let mut moves: Vec<(usize, f64)> = (0..x.len()).flat_map(|i| [(i, 1.0), (i, -1.0)]).collect();
    if let Some((i, sign)) = last_move {
        moves.retain(|&m| m != (i, sign) && m != (i, -sign));
        moves.insert(0, (i, sign));
        moves.push((i, -sign));
    }
    let mut polls: Vec<Vec<f64>> = Vec::new();
    for (i, sign) in moves {
        let mut y = x.to_vec();
        y[i] = (y[i] + sign * step).clamp(lo[i], hi[i]);
        if y[i] != x[i] && !polls.contains(&y) {
            polls.push(y);
        }
    }
    polls
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A double integrator under LQR feedback with zero feedforward: the deviation at t_f
    /// encloses the exact disturbance reachable set (support function by quadrature of
    /// `∫ Σ_k |lᵀ e^{A_cl s} e_k| w_k ds`) and is within 15 % of it; x_ff is the undisturbed
    /// image of X(0) (its centre stays at the origin).
    #[test]
    fn deviation_set_of_a_linear_loop_encloses_the_exact_one() {
        let spec = crate::dynamics::builtin_spec("double_integrator", None).unwrap();
        let sys = FeedbackSystem::new(&spec).unwrap();
        let base = ExprModel::from_spec(spec).unwrap();
        let x0 = Zonotope::new(
            DVector::zeros(2),
            DMatrix::from_diagonal(&DVector::from_vec(vec![0.1, 0.1])),
        )
        .unwrap();
        let points = vec![(DVector::zeros(2), DVector::zeros(1))];
        let q = DVector::from_vec(vec![1.0, 1.0]);
        let r = DVector::from_vec(vec![1.0]);
        let gains = lqr_gains(&linearize_for_gains(&base, &points).unwrap(), &q, &r).unwrap();
        let model = sys.compile(&gains[0]).unwrap();
        let w_half = [0.05, 0.2];
        let w = InputSet {
            center: DVector::zeros(2),
            generators: DMatrix::from_diagonal(&DVector::from_vec(w_half.to_vec())),
        };
        let eps = DVector::from_vec(vec![1e-9, 1e-9]);
        let tf = 2.0;
        let opts = crate::synth::CommonOptions::default().poly;
        let cl = feedback_closed_loop(
            &FeedbackLoopInput {
                system: &sys,
                models: &[model],
                gains: &gains,
                x0: &x0,
                laws: &[crate::synth::core::closed_loop::affine_law(
                    &DMatrix::zeros(1, 3),
                )],
                w: &tracking_disturbance(&w, &eps),
                eps: &eps,
                tc: tf,
                reach_steps: &[40],
                opts: &opts,
            },
            &Cancel::new(),
        )
        .unwrap();
        let (ff, dev) = feedforward_and_deviation(cl.point_states.last().unwrap(), 2).unwrap();
        assert!(ff.center().amax() < 1e-9);
        let a_cl = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0])
            + DMatrix::from_row_slice(2, 1, &[0.0, 1.0]) * &gains[0];
        let steps = 4000;
        for l in [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, -2.0]] {
            let l = DVector::from_vec(l.to_vec());
            let mut exact = 0.0;
            for k in 0..steps {
                let s = (k as f64 + 0.5) * tf / steps as f64;
                let row = l.transpose() * (&a_cl * s).exp();
                exact += (row[0].abs() * w_half[0] + row[1].abs() * w_half[1]) * tf / steps as f64;
            }
            let rho = dev.support_function(&l).unwrap();
            assert!(rho >= exact * (1.0 - 1e-6), "{l}: {rho} < exact {exact}");
            assert!(rho <= exact * 1.15, "{l}: {rho} vs exact {exact}");
        }
        assert!(box_norm(&dev) >= dev.interval_hull().upper().abs().sum() - 1e-12);
    }

    /// The extended model's right-hand side is `[f(x, u_ff + K(x − x_ff − e), w);
    /// f(x_ff, u_ff, 0); 0]`, checked on the space-rendezvous model (definitions, parameters).
    #[test]
    fn extended_model_evaluates_the_closed_loop() {
        let spec = crate::dynamics::builtin_spec("space_rendezvous", None).unwrap();
        let base = ExprModel::from_spec(spec.clone()).unwrap();
        let sys = FeedbackSystem::new(&spec).unwrap();
        let k = DMatrix::from_row_slice(2, 4, &[-0.3, 0.1, -2.0, 0.5, 0.2, -0.4, 0.3, -1.5]);
        let ext = sys.compile(&k).unwrap();
        let d = ext.dims();
        assert_eq!((d.states, d.inputs, d.disturbances), (10, 0, 6));
        let x = [-95.0, -30.0, 0.3, -0.2];
        let xff = [-94.0, -29.5, 0.1, 0.05];
        let uff = [1.2, -0.7];
        let w = [0.05, -0.08];
        let e = [1e-3, -2e-3, 4e-4, 0.0];
        let z: Vec<f64> = x.iter().chain(&xff).chain(&uff).cloned().collect();
        let we: Vec<f64> = w.iter().chain(&e).cloned().collect();
        let mut out = vec![0.0; 10];
        ext.f(&z, &[], &we, &mut out).unwrap();
        let dx = DVector::from_fn(4, |i, _| x[i] - xff[i] - e[i]);
        let u = DVector::from_column_slice(&uff) + &k * dx;
        let mut fx = vec![0.0; 4];
        base.f(&x, u.as_slice(), &w, &mut fx).unwrap();
        let mut fff = vec![0.0; 4];
        base.f(&xff, &uff, &[0.0, 0.0], &mut fff).unwrap();
        for i in 0..4 {
            assert!(
                (out[i] - fx[i]).abs() <= 1e-12 * (1.0 + fx[i].abs()),
                "x {i}"
            );
            assert!(
                (out[4 + i] - fff[i]).abs() <= 1e-12 * (1.0 + fff[i].abs()),
                "ff {i}"
            );
        }
        assert_eq!(&out[8..], &[0.0, 0.0]);
    }

    /// Names that would clash with the generated prefixes get a longer prefix.
    #[test]
    fn generated_names_avoid_existing_ones() {
        let spec: ModelSpec = serde_json::from_value(serde_json::json!({
            "states": ["ff_x", "x"], "inputs": ["gain_1"], "disturbances": ["err_1"],
            "dynamics": ["x", "gain_1 + err_1 - ff_x"]
        }))
        .unwrap();
        let sys = FeedbackSystem::new(&spec).unwrap();
        let m = sys
            .compile(&DMatrix::from_row_slice(1, 2, &[-1.0, -2.0]))
            .unwrap();
        let mut out = vec![0.0; 5];
        // x = (1, 2), x_ff = (0.5, 1), u_ff = 0.25, w = 0.1, e = 0.
        m.f(&[1.0, 2.0, 0.5, 1.0, 0.25], &[], &[0.1, 0.0, 0.0], &mut out)
            .unwrap();
        let u = 0.25 - 1.0 * 0.5 - 2.0 * 1.0;
        assert!((out[1] - (u + 0.1 - 1.0)).abs() < 1e-14);
        assert!((out[3] - (0.25 - 0.5)).abs() < 1e-14);
    }
}

/// A controller of ch. 6 (ROC or iPROC) with its verified closed loop.
#[derive(Debug, Clone)]
pub struct FeedbackResult {
    pub reference: ReferenceTrajectory,
    /// `X̄(0)`, the parallelotope whose factors the feedforward uses.
    pub parallelotope: Zonotope,
    /// Per interval `P^{(j)}` of `template`.
    pub parameters: Vec<DMatrix<f64>>,
    pub template: Template,
    pub q: DVector<f64>,
    pub r: DVector<f64>,
    /// `K^{(j)}`, exactly the gains of the verified sets.
    pub gains: Vec<DMatrix<f64>>,
    pub tracking_tolerance: DVector<f64>,
    pub closed_loop: FeedbackLoop,
    pub input_margin: f64,
    pub state_margin: Option<f64>,
    pub final_margin: Option<f64>,
    pub csize: f64,
    /// The search's cost (csize + penalty) of the result.
    pub cost: f64,
    pub history: Vec<WeightSearchIteration>,
    pub evaluations: usize,
    pub threads: usize,
    pub lp_iterations: u32,
    pub seconds_reference: f64,
    pub seconds_lp: f64,
    pub seconds_reach: f64,
}

/// `(input, state, final)` margins of a verified closed loop (Prop. 4.6; negative: violated).
pub fn closed_loop_margins(
    cl: &FeedbackLoop,
    u: &HPolytope,
    x: Option<&HPolytope>,
    xf: Option<&HPolytope>,
) -> (f64, Option<f64>, Option<f64>) {
    let input = cl
        .inputs
        .iter()
        .map(|z| containment_margin(z, u))
        .fold(f64::INFINITY, f64::min);
    let state = x.map(|x| {
        cl.time_interval
            .iter()
            .map(|(_, _, z)| containment_margin(z, x))
            .fold(f64::INFINITY, f64::min)
    });
    (input, state, xf.map(|xf| containment_margin(&cl.end, xf)))
}

/// The GSC feedforward of ROC and of iPROC's initial guess.
pub(crate) struct FeedforwardGuess {
    pub setup: Setup,
    /// The reference under Ũ.
    pub reference: ReferenceTrajectory,
    /// `X̄(0)`, X(0)'s parallelotope enclosure.
    pub x0: Zonotope,
    pub lp: crate::synth::core::generator_lp::GscLpSolution,
    pub seconds_reference: f64,
    pub seconds_lp: f64,
}

/// The reference trajectory under `input_set` (Ũ) and the GSC LP (5.12) with m_s = h = 1
/// along it, with Ũ and the adapted X̃, X̃_f of `g`.
pub(crate) fn feedforward_guess(
    p: &ControlProblem,
    g: &CommonOptions,
    input_set: &HPolytope,
    hooks: &Hooks,
) -> Result<FeedforwardGuess, AlgorithmError> {
    let clock = std::time::Instant::now();
    let ff = ControlProblem {
        input_set: input_set.clone(),
        ..p.clone()
    };
    let setup = Setup::new(&ff, g, 0)?;
    let mc = p.substeps;
    hooks.report("reference", 0, 1);
    let reference = setup.reference(&ff, g, p.initial_set.center(), mc, None)?;
    let lin = setup.linearize(&reference, mc)?;
    let seconds_reference = clock.elapsed().as_secs_f64();
    let clock = std::time::Instant::now();
    let x0 = crate::synth::core::discretize::step_parallelotope(&p.initial_set)
        .map_err(|e| AlgorithmError::Invalid(format!("initial_set: {e}")))?;
    hooks.report("initial_guess", 0, 1);
    let lp = solve_gsc_lp(&GscLp {
        steps: &lin,
        substeps: mc,
        center: x0.center(),
        generators: x0.generators(),
        targets: &[reference.states[mc].clone()],
        weights: &[1.0],
        zeta: g.zeta,
        input_set,
        state_set: g.adapted_state_set.as_ref(),
        final_set: g.adapted_final_set.as_ref(),
        sigma: g.sigma,
        settings: &g.lp,
    })
    .map_err(|source| AlgorithmError::Lp { step: 0, source })?;
    Ok(FeedforwardGuess {
        setup,
        reference,
        x0,
        lp,
        seconds_reference,
        seconds_lp: clock.elapsed().as_secs_f64(),
    })
}

/// `(q, r)` of a point in log space (`q₁ = 1` first), shared with iPROC.
pub(crate) fn weights_of(x: &[f64], nx: usize) -> (DVector<f64>, DVector<f64>) {
    let q = DVector::from_iterator(
        nx,
        std::iter::once(1.0).chain(x[..nx - 1].iter().map(|v| 10f64.powf(*v))),
    );
    let r = DVector::from_iterator(x.len() + 1 - nx, x[nx - 1..].iter().map(|v| 10f64.powf(*v)));
    (q, r)
}
