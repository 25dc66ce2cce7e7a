//! The smooth NLP of the local model: its terms and their derivatives.

use super::deviation_model::DeviationModel;
use super::error::IprocError;
use crate::optim::nlp::{NlpProblem, Triplets};
use crate::synth::core::controller_nlp::ControllerNlp;
use crate::synth::feedback::weights_of;
use nalgebra::{DMatrix, DVector};
use std::cell::RefCell;

use super::model::{ModelRows, RawSupports, TermValues, raw_supports};
use super::settings::DeviationShape;

/// `ρ̃(l, k, θ) = a + χ (ρ^{(E)}(l, k, θ) − ρ^{(E)}(l, k, θ̄))` (6.43) with `χ = a / ρ^{(E)}(l, k,
/// θ̄)` and the verified anchor `a = ρ^{(Z)}(l, ·, z̄)`.
#[derive(Debug, Clone)]
pub(super) struct SmoothTerm {
    pub(super) key: TermKey,
    pub(super) substep: usize,
    pub(super) dir: DVector<f64>,
    pub(super) anchor: f64,
    pub(super) chi: f64,
    pub(super) rho_bar: f64,
}

/// What a deviation term bounds, the same across iterations (the key of its secant).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(super) enum TermKey {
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
    pub(super) fn is_input(self) -> bool {
        matches!(self, TermKey::Input { .. })
    }
}

/// The subproblem (6.50) as an NLP: variables `[M; t; s; θ; y]`. `[M; t; s]` and the
/// polynomial rows are [`ControllerNlp`]'s (feedforward, (5.44)); each constraint row gets
/// its deviation term added, and `y_i ≥ ρ̃_Δx(±e_i, t_f)` are the epigraphs of the objective.
pub(super) struct IprocNlp {
    pub(super) base: ControllerNlp,
    pub(super) deviation: DeviationModel,
    pub(super) shape: DeviationShape,
    pub(super) rows: ModelRows,
    /// (constraint row of `base`, term).
    pub(super) row_terms: Vec<(usize, usize)>,
    pub(super) regularization: f64,
    pub(super) theta_bounds: (Vec<f64>, Vec<f64>),
    /// Per term, its secant slopes in `M` (`2γ g`) and in θ (`h`, at `θ̄ = theta_anchor`).
    pub(super) slopes: Vec<Option<DVector<f64>>>,
    pub(super) theta_slopes: Vec<Option<DVector<f64>>>,
    pub(super) theta_anchor: Vec<f64>,
    pub(super) nx: usize,
    /// `t_c Σ_k |A_cl,ik(θ)| ≤ step_budget` for every interval and row `i`: the closed loop
    /// is only run with `⌈t_c ‖A + BK‖∞⌉ ≤ max_reach_steps_per_substep` steps
    /// ([`reach_steps_for_gains`]), so the model knows which weights cannot be verified.
    pub(super) tc: f64,
    pub(super) step_budget: f64,
    pub(super) cache: RefCell<Option<(Vec<f64>, TermValues)>>,
    pub(super) hessian_cache: RefCell<Option<std::rc::Rc<Vec<DMatrix<f64>>>>>,
}

/// The share of `max_reach_steps_per_substep` the model may plan for (the rest absorbs the
/// smoothing and the ceiling of the step rule).
pub(super) const STEP_BUDGET_SHARE: f64 = 0.99;

/// `|x| ≈ √(x² + τ²)` in the step-budget rows, τ absolute (docs/decisions/synthesis.md §15).
pub(super) const BUDGET_SMOOTHING: f64 = 1e-9;

/// Step of the central differences of the θ-block of the Hessian (decades).
pub(super) const HESSIAN_STEP: f64 = 1e-4;

impl IprocNlp {
    pub(super) fn nb(&self) -> usize {
        self.base.num_vars()
    }
    pub(super) fn n_theta(&self) -> usize {
        self.theta_bounds.0.len()
    }
    pub(super) fn base_ineq(&self) -> usize {
        self.base.num_ineq()
    }
    /// Length of `M`.
    pub(super) fn np(&self) -> usize {
        self.base.num_params()
    }
    pub(super) fn budget_rows(&self) -> usize {
        self.deviation.gain_systems.len() * self.nx
    }

    /// The terms at θ, with gradients in θ (chain rule `∂/∂θ_a = ln 10 · w_a ∂/∂w_a`).
    pub(super) fn term_values(&self, theta: &[f64]) -> Result<TermValues, IprocError> {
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
    pub(super) fn terms_at(&self, m: &[f64], theta: &[f64]) -> Result<TermValues, IprocError> {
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
    pub(super) fn lift(&self, m: &[f64], theta: &[f64]) -> Result<Vec<f64>, IprocError> {
        let nb = self.nb();
        let np = m.len();
        let mut z = self.base.lift(m);
        let nt = self.base.num_abs_terms();
        for v in &mut z[np + nt..nb] {
            *v = 0.0;
        }
        let (g, _) = self.base.constraints(&z).map_err(IprocError::Nlp)?;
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
    pub(super) fn penalized(&self, m: &[f64], theta: &[f64]) -> f64 {
        self.lift(m, theta)
            .ok()
            .and_then(|z| self.objective(&z).ok())
            .unwrap_or(f64::INFINITY)
    }

    /// The θ-Hessians of every term (and budget row) by central differences of their analytic
    /// gradients, computed at the first θ asked for and then kept (frozen) for the rest of the
    /// solve: `2 n_θ` shape evaluations per NLP instead of per iteration. The gradients stay
    /// exact, so only the SQP's curvature model is approximate.
    pub(super) fn term_hessians(
        &self,
        theta: &[f64],
    ) -> Result<std::rc::Rc<Vec<DMatrix<f64>>>, IprocError> {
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
            Err(e) => return Some(Err(e.to_string())),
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
