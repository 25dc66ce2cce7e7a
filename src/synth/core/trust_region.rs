//! The trust-region loop of iPGSC (thesis Alg. 4, spec §6.1, §6.5), independent of what the
//! parameters control: the true cost `J` comes from verified reachable sets, the local model
//! `J̃` from a parameterized set anchored at the current iterate, and the loop accepts only
//! decreases of `J` while the radius `γ` follows (5.50).
//!
//! Choices the thesis leaves open (all in [`TrustRegionSettings`], echoed in results):
//! * `v` of (5.50) is piecewise linear: `v(0) = c̄`, `v(ψ) = 1`, `v(r) = c̲` for `r ≥ ψ̄`, with
//!   `ψ = model_tolerance · δ` and `ψ̄ = model_tolerance_max · δ` for the predicted decrease
//!   `δ = J̄ − J̃(P̂)` of the iteration. The thesis fixes no scale; spec §6.5 proposes
//!   `ψ = µ·max(1, |J̄|)`. Measured against the cost, a model error that is small for `J` but
//!   larger than the step's predicted gain keeps γ, so a rejected step is repeated unchanged
//!   until `l_max` (seen on Van der Pol). Against `δ` a rejection always means `r ≥ δ`
//!   (`J(P̂) ≥ J̄`), so with `model_tolerance_max ≤ 1` γ shrinks by c̲ after every rejection,
//!   as in classical trust-region methods, and grows only when the model predicted the step
//!   well.
//! * A candidate whose verification fails (e.g. the abstraction error diverges) is rejected
//!   and `γ ← c̲ γ` (as iPROC halves its radii on failed reachability, sec. 6.3).
//! * A model minimizer that predicts no decrease (below `µ·max(1, |J̄|)`) is not verified and
//!   the loop stops ("stationary"): `P̄` minimizes the model, which equals `J` at `P̄`, on the
//!   trust region. (Growing γ instead, as an exact model would, cycles on Ex. 5.4 between a
//!   stationary small region and a rejected large one until `l_max`.)

use serde::{Deserialize, Serialize};

use crate::synth::records::{TrustRegionIteration, TrustRegionStop};

/// Settings of Alg. 4 (defaults: spec §9.6 where it proposes one, else as documented).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrustRegionSettings {
    /// µ: stop after an accepted step with `tol(Ĵ, J̄) ≤ µ` (Def. 2.1).
    pub tolerance: f64,
    /// l_max: most trust-region iterations per feedback step.
    pub max_iterations: usize,
    /// γ at the first iteration (Alg. 4: 1; Ex. 5.4: 1/4, our default: from the PGSC guess a
    /// full-box step is rejected on the bicycle, so γ = 1 costs an iteration).
    pub initial_radius: f64,
    /// c̄ = v(0) > 1: growth of γ after an exact model.
    pub growth: f64,
    /// c̲ < 1/c̄: shrink of γ after a poor model or a failed verification.
    pub shrink: f64,
    /// ψ / δ (δ: the predicted decrease): model errors up to this keep γ (below it γ grows).
    pub model_tolerance: f64,
    /// ψ̄ / δ: model errors from this on shrink γ by c̲ (≤ 1: every rejection shrinks γ).
    pub model_tolerance_max: f64,
}

impl Default for TrustRegionSettings {
    fn default() -> Self {
        TrustRegionSettings {
            tolerance: 1e-3,
            max_iterations: 10,
            initial_radius: 0.25,
            growth: 2.0,
            shrink: 0.25,
            model_tolerance: 0.1,
            model_tolerance_max: 1.0,
        }
    }
}

impl TrustRegionSettings {
    /// Checks the conditions of Thm. 5.1; the error names the offending setting.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let bad = |f: &'static str, m: &str| Err((f, m.to_string()));
        if !(self.tolerance >= 0.0 && self.tolerance.is_finite()) {
            return bad("tolerance", "must be ≥ 0");
        }
        if self.max_iterations == 0 || self.max_iterations > 1000 {
            return bad("max_iterations", "must be in 1..=1000");
        }
        if !(self.initial_radius > 0.0 && self.initial_radius <= 1.0) {
            return bad("initial_radius", "must be in (0, 1]");
        }
        if !(self.growth > 1.0 && self.growth.is_finite()) {
            return bad("growth", "must be > 1 (c̄ of Thm. 5.1)");
        }
        if !(self.shrink > 0.0 && self.shrink * self.growth < 1.0) {
            return bad("shrink", "must be in (0, 1/growth) (c̲ < 1/c̄ of Thm. 5.1)");
        }
        if !(self.model_tolerance > 0.0 && self.model_tolerance < self.model_tolerance_max) {
            return bad("model_tolerance", "must be > 0 and < model_tolerance_max");
        }
        if self.model_tolerance_max > 1.0 {
            return bad(
                "model_tolerance_max",
                "must be ≤ 1 (else a rejected step can leave γ unchanged)",
            );
        }
        Ok(())
    }

    /// `v(r)` of (5.50) for the model error `r` of a step with predicted decrease `δ > 0`.
    pub fn radius_factor(&self, model_error: f64, predicted_decrease: f64) -> f64 {
        let scale = predicted_decrease.max(f64::MIN_POSITIVE);
        let (psi, psi_bar) = (
            self.model_tolerance * scale,
            self.model_tolerance_max * scale,
        );
        if !model_error.is_finite() || model_error >= psi_bar {
            self.shrink
        } else if model_error <= psi {
            self.growth + (1.0 - self.growth) * model_error / psi
        } else {
            1.0 + (self.shrink - 1.0) * (model_error - psi) / (psi_bar - psi)
        }
    }
}

/// `tol(a, b)` of Def. 2.1 for scalars: the smaller of the absolute and the relative difference.
pub fn tol(a: f64, b: f64) -> f64 {
    let d = (a - b).abs();
    if d == 0.0 {
        return 0.0;
    }
    let m = a.abs().min(b.abs());
    if m == 0.0 { d } else { d.min(d / m) }
}

/// A candidate's verification.
pub enum Verification<S> {
    /// `J` on verified sets, and the sets.
    Verified { cost: f64, sets: S },
    /// The verification failed (the candidate is rejected); why.
    Failed(String),
}

/// What Alg. 4 needs from a controller computation.
pub trait TrustRegionProblem {
    /// The verified reachable sets at an iterate (anchor of the next model).
    type Sets;
    /// Fatal errors (cancellation, invalid data): they end the loop.
    type Error;
    /// `J(P)` on verified sets (5.42).
    fn verify(&mut self, p: &[f64]) -> Result<Verification<Self::Sets>, Self::Error>;
    /// The minimizer `P̂` of the local model (5.47) in `P_γ(P̄) ∩ [−1, 1]` and its model cost
    /// `J̃(P̂)` (5.49); the model is anchored at `sets` = the verified sets of `P̄`, so
    /// `J̃(P̄) = J(P̄)`.
    fn minimize_model(
        &mut self,
        p_bar: &[f64],
        sets: &Self::Sets,
        radius: f64,
    ) -> Result<(Vec<f64>, f64), Self::Error>;
}

/// Result of [`trust_region`].
pub struct TrustRegionOutcome<S> {
    pub parameters: Vec<f64>,
    /// J of `parameters`, computed on `sets`.
    pub cost: f64,
    pub sets: S,
    /// J of the initial guess.
    pub initial_cost: f64,
    pub history: Vec<TrustRegionIteration>,
    /// Converged (µ met after an accepted step), stationary (the model predicts no decrease)
    /// or the iteration limit.
    pub status: TrustRegionStop,
}

/// Why the loop could not start.
pub enum TrustRegionError<E> {
    Problem(E),
    /// The initial guess could not be verified.
    InitialGuess(String),
}

/// Alg. 4 from `p0`: `on_iteration` sees every iteration after its radius update.
pub fn trust_region<P: TrustRegionProblem>(
    problem: &mut P,
    p0: Vec<f64>,
    settings: &TrustRegionSettings,
    on_iteration: &mut dyn FnMut(&TrustRegionIteration),
) -> Result<TrustRegionOutcome<P::Sets>, TrustRegionError<P::Error>> {
    let (mut cost, mut sets) = match problem.verify(&p0).map_err(TrustRegionError::Problem)? {
        Verification::Verified { cost, sets } => (cost, sets),
        Verification::Failed(why) => return Err(TrustRegionError::InitialGuess(why)),
    };
    let initial_cost = cost;
    let mut p_bar = p0;
    let mut gamma = settings.initial_radius;
    let mut history = Vec::new();
    let mut status = TrustRegionStop::IterationLimit;
    for iteration in 1..=settings.max_iterations {
        let (p_hat, predicted) = problem
            .minimize_model(&p_bar, &sets, gamma)
            .map_err(TrustRegionError::Problem)?;
        let predicted_decrease = cost - predicted;
        let mut record = TrustRegionIteration {
            iteration,
            cost_before: cost,
            predicted_cost: predicted,
            cost_after: None,
            predicted_decrease,
            actual_decrease: None,
            radius: gamma,
            next_radius: gamma,
            accepted: false,
            note: None,
        };
        let threshold = settings.tolerance * cost.abs().max(1.0);
        if predicted_decrease <= threshold {
            record.note = Some("no predicted decrease".into());
            on_iteration(&record);
            history.push(record);
            status = TrustRegionStop::Stationary;
            break;
        }
        match problem.verify(&p_hat).map_err(TrustRegionError::Problem)? {
            Verification::Failed(why) => {
                gamma *= settings.shrink;
                record.next_radius = gamma;
                record.note = Some(format!("verification failed: {why}"));
                on_iteration(&record);
                history.push(record);
            }
            Verification::Verified {
                cost: new_cost,
                sets: new_sets,
            } => {
                let error = (predicted - new_cost).abs();
                gamma = (settings.radius_factor(error, predicted_decrease) * gamma).min(1.0);
                record.cost_after = Some(new_cost);
                record.actual_decrease = Some(cost - new_cost);
                record.next_radius = gamma;
                let accepted = new_cost < cost;
                record.accepted = accepted;
                on_iteration(&record);
                history.push(record);
                if accepted {
                    let nu = tol(new_cost, cost);
                    cost = new_cost;
                    sets = new_sets;
                    p_bar = p_hat;
                    if nu <= settings.tolerance {
                        status = TrustRegionStop::Converged;
                        break;
                    }
                }
            }
        }
    }
    Ok(TrustRegionOutcome {
        parameters: p_bar,
        cost,
        sets,
        initial_cost,
        history,
        status,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Thesis Ex. 5.4: `R(t_f, P) = {−1 + 2p₁² + 4p₀³ + (3 + 10p₀p₁³)β + (2 − 2p₁)β²}`, law
    /// `ū = p₀ + p₁β` in `U = [−1, 1]`, `x_f = 0`, σ = 100. The exact set is the oracle of
    /// `verify`; the model is the quadratic Taylor expansion of the coefficients at `P̄`
    /// (as the thesis' first iteration), minimized by grid search over the trust region.
    struct Example54 {
        verifications: usize,
    }

    /// Coefficients `[c₀, c₁, c₂]` of `R` (β⁰, β¹, β²) with gradients and Hessians.
    fn coefficients(p: &[f64]) -> [(f64, [f64; 2], [[f64; 2]; 2]); 3] {
        let (p0, p1) = (p[0], p[1]);
        [
            (
                -1.0 + 2.0 * p1 * p1 + 4.0 * p0.powi(3),
                [12.0 * p0 * p0, 4.0 * p1],
                [[24.0 * p0, 0.0], [0.0, 4.0]],
            ),
            (
                3.0 + 10.0 * p0 * p1.powi(3),
                [10.0 * p1.powi(3), 30.0 * p0 * p1 * p1],
                [[0.0, 30.0 * p1 * p1], [30.0 * p1 * p1, 60.0 * p0 * p1]],
            ),
            (2.0 - 2.0 * p1, [0.0, -2.0], [[0.0; 2]; 2]),
        ]
    }

    /// J from coefficients (Prop. 4.4: the even β² term moves half into the centre).
    fn cost_of(c: [f64; 3], p: &[f64]) -> f64 {
        let center = c[0] + 0.5 * c[2];
        center.abs()
            + c[1].abs()
            + (0.5 * c[2]).abs()
            + 100.0 * (p[0].abs() + p[1].abs() - 1.0).max(0.0)
    }

    fn exact_cost(p: &[f64]) -> f64 {
        let k = coefficients(p);
        cost_of([k[0].0, k[1].0, k[2].0], p)
    }

    impl TrustRegionProblem for Example54 {
        type Sets = f64;
        type Error = ();
        fn verify(&mut self, p: &[f64]) -> Result<Verification<f64>, ()> {
            self.verifications += 1;
            let cost = exact_cost(p);
            Ok(Verification::Verified { cost, sets: cost })
        }
        fn minimize_model(
            &mut self,
            p_bar: &[f64],
            anchor: &f64,
            radius: f64,
        ) -> Result<(Vec<f64>, f64), ()> {
            let k = coefficients(p_bar);
            let model = |p: &[f64]| {
                let d = [p[0] - p_bar[0], p[1] - p_bar[1]];
                let c = k.map(|(v, g, h)| {
                    v + g[0] * d[0]
                        + g[1] * d[1]
                        + 0.5
                            * (h[0][0] * d[0] * d[0]
                                + 2.0 * h[0][1] * d[0] * d[1]
                                + h[1][1] * d[1] * d[1])
                });
                cost_of(c, p)
            };
            assert!((model(p_bar) - anchor).abs() < 1e-12, "J̃(P̄) = J(P̄)");
            let lo: Vec<f64> = p_bar.iter().map(|v| (v - 2.0 * radius).max(-1.0)).collect();
            let hi: Vec<f64> = p_bar.iter().map(|v| (v + 2.0 * radius).min(1.0)).collect();
            let mut best = (p_bar.to_vec(), model(p_bar));
            let n = 200;
            for a in 0..=n {
                for b in 0..=n {
                    let p = [
                        lo[0] + (hi[0] - lo[0]) * a as f64 / n as f64,
                        lo[1] + (hi[1] - lo[1]) * b as f64 / n as f64,
                    ];
                    let v = model(&p);
                    if v < best.1 {
                        best = (p.to_vec(), v);
                    }
                }
            }
            Ok(best)
        }
    }

    #[test]
    fn example_5_4_trust_region_converges_to_the_minimum() {
        // Brute-force minimum of J over [−1, 1]².
        let n = 800;
        let mut best = f64::INFINITY;
        for a in 0..=n {
            for b in 0..=n {
                let p = [
                    -1.0 + 2.0 * a as f64 / n as f64,
                    -1.0 + 2.0 * b as f64 / n as f64,
                ];
                best = best.min(exact_cost(&p));
            }
        }
        let settings = TrustRegionSettings {
            initial_radius: 0.25,
            max_iterations: 30,
            tolerance: 1e-6,
            ..TrustRegionSettings::default()
        };
        let mut problem = Example54 { verifications: 0 };
        let mut seen = Vec::new();
        let out = match trust_region(&mut problem, vec![0.0, 0.0], &settings, &mut |it| {
            seen.push(it.clone())
        }) {
            Ok(o) => o,
            Err(_) => panic!("the example cannot fail"),
        };
        assert_eq!(seen, out.history);
        assert_eq!(out.initial_cost, 4.0); // |−1 + 2/2| + |3| + |2/2|
        // The thesis' first iteration: accepted, but the model is poor, so γ shrinks.
        let first = &out.history[0];
        assert!(first.accepted, "{first:?}");
        assert!(first.next_radius < first.radius, "{first:?}");
        // J never increases over accepted iterations; γ stays in (0, 1].
        let mut cost = out.initial_cost;
        for it in &out.history {
            assert!(it.radius > 0.0 && it.radius <= 1.0 && it.next_radius <= 1.0);
            assert_eq!(it.cost_before, cost);
            if it.accepted {
                assert!(it.cost_after.unwrap() < cost);
                cost = it.cost_after.unwrap();
            }
        }
        // The returned parameters are the ones whose verified cost is reported.
        assert_eq!(out.cost, cost);
        assert_eq!(out.sets, exact_cost(&out.parameters));
        assert!(
            out.cost <= best + 1e-3,
            "{} vs brute force {best}",
            out.cost
        );
        assert!(
            matches!(
                out.status,
                TrustRegionStop::Converged | TrustRegionStop::Stationary
            ),
            "{} {:#?}",
            out.status,
            out.history
        );
    }

    #[test]
    fn tol_is_the_smaller_of_absolute_and_relative_difference() {
        assert_eq!(tol(1.0, 1.0), 0.0);
        assert!((tol(100.0, 101.0) - 0.01).abs() < 1e-15);
        assert!((tol(0.001, 0.002) - 0.001).abs() < 1e-15);
        assert_eq!(tol(0.0, 0.5), 0.5);
    }

    #[test]
    fn radius_factor_is_monotone_with_the_thesis_end_values() {
        let s = TrustRegionSettings::default();
        assert_eq!(s.radius_factor(0.0, 1.0), s.growth);
        assert!((s.radius_factor(s.model_tolerance, 1.0) - 1.0).abs() < 1e-12);
        assert_eq!(s.radius_factor(s.model_tolerance_max, 1.0), s.shrink);
        assert_eq!(s.radius_factor(1e9, 1.0), s.shrink);
        assert_eq!(s.radius_factor(f64::NAN, 1.0), s.shrink);
        // Scaled by the predicted decrease.
        assert!((s.radius_factor(0.1 * s.model_tolerance, 0.1) - 1.0).abs() < 1e-12);
        let mut last = f64::INFINITY;
        for k in 0..=200 {
            let v = s.radius_factor(k as f64 * 1e-2, 1.0);
            assert!(v <= last + 1e-15);
            last = v;
        }
        assert!(s.validate().is_ok());
        let bad = TrustRegionSettings { shrink: 0.6, ..s };
        assert_eq!(bad.validate().unwrap_err().0, "shrink");
    }
}
