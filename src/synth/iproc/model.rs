//! The local model `J̃(P, θ)` of an iteration (thesis sec. 6.3.4–6.3.7): its rows, the raw
//! supports it is built from, and its minimization.

use super::deviation_model::{DeviationModel, support_with_gradient};
use super::error::IprocError;
use crate::optim::nlp::{self, NlpError, NlpProblem};
use crate::synth::feedback::weights_of;
use crate::synth::hooks::Cancel;
use nalgebra::{DMatrix, DVector};

use super::evaluation::{Context, Parts, row_of, support};
use super::nlp::{IprocNlp, SmoothTerm};
use super::settings::DeviationShape;

/// [`raw_supports`]: per term `ρ(θ)` and its gradient in the weights `(q₂ … r_{n_u})` (not
/// log θ; empty without derivatives), the gains `K^{(j)}` and `∂K^{(j)}/∂θ_a` (empty without).
pub(super) struct RawSupports {
    pub(super) supports: Vec<(f64, Vec<f64>)>,
    pub(super) gains: Vec<DMatrix<f64>>,
    pub(super) d_gains: Vec<Vec<DMatrix<f64>>>,
}

/// The supports of the terms' model sets, ellipsoids or zonotopes (`shape`), at θ.
pub(super) fn raw_supports(
    deviation: &DeviationModel,
    shape: DeviationShape,
    theta: &[f64],
    terms: &[SmoothTerm],
    regularization: f64,
    with_derivatives: bool,
) -> Result<RawSupports, IprocError> {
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
pub(super) struct ModelRow {
    pub(super) interval: usize,
    pub(super) substep: usize,
    pub(super) row: usize,
    pub(super) term: usize,
}

/// The deviation terms and where they enter the model.
#[derive(Debug, Clone, Default)]
pub(super) struct ModelRows {
    pub(super) terms: Vec<SmoothTerm>,
    /// `(ρ̃_Δx(e_i, t_f), ρ̃_Δx(−e_i, t_f))` of the objective.
    pub(super) objective: Vec<(usize, usize)>,
    pub(super) input: Vec<ModelRow>,
    pub(super) state: Vec<ModelRow>,
    pub(super) final_rows: Vec<ModelRow>,
}

/// Values and θ-gradients of every term.
#[derive(Debug, Clone)]
pub(super) struct TermValues {
    pub(super) values: Vec<f64>,
    pub(super) gradients: Vec<Vec<f64>>,
}

/// The subproblem of one iteration.
pub(super) struct LocalModel {
    pub(super) nlp: IprocNlp,
    /// 2γ.
    pub(super) scale: f64,
    pub(super) p_bar: Vec<f64>,
    pub(super) theta_bar: Vec<f64>,
}

impl LocalModel {
    pub(super) fn parameters(&self, m: &[f64]) -> Vec<f64> {
        self.p_bar
            .iter()
            .zip(m)
            .map(|(pb, m)| (pb + self.scale * m).clamp(-1.0, 1.0))
            .collect()
    }

    /// `J̃_Δx` (Thm. 6.1): the model with the feedforward parts replaced by the verified ones
    /// of `ff` (a run at the same P) and the deviation terms at θ.
    pub(super) fn cost_with_verified_feedforward(
        &self,
        ctx: &Context,
        ff: &Parts,
        m: &[f64],
        theta: &[f64],
    ) -> Result<f64, IprocError> {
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
pub(super) fn hinge(worst: &[f64], b: &DVector<f64>) -> f64 {
    worst
        .iter()
        .zip(b.iter())
        .filter(|(w, _)| w.is_finite())
        .map(|(w, b)| (w - b).max(0.0))
        .sum()
}

/// The model's minimizer ([`minimize`]): `P = P̄ + 2γm`, θ, J̃ there and at the anchor, and
/// how the NLP ended.
pub(super) struct Minimized {
    pub(super) m: Vec<f64>,
    pub(super) theta: Vec<f64>,
    pub(super) value: f64,
    pub(super) start: f64,
    pub(super) solver: String,
}

/// The model's minimizer, never worse than the start `(0, θ̄)` (the start itself when the
/// NLP found nothing better). `None` when cancelled.
pub(super) fn minimize(
    model: &LocalModel,
    settings: &nlp::NlpSettings,
    cancel: &Cancel,
) -> Option<Minimized> {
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
    let mut monitor = cancel;
    // The NLP's progress stop compares the merit's fall with `tol · (1 + |merit|)`; for
    // J̃ ≪ 1 that is relative to 1, not to J̃. Scaled here to `tol · |J̃(z̄)|` (docs/decisions/synthesis.md §14).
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
