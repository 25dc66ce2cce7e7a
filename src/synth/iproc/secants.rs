//! Secant corrections of the local model's smooth terms (Broyden updates from verified runs).

use super::error::IprocError;
use nalgebra::DVector;
use std::collections::BTreeMap;

use super::nlp::{IprocNlp, TermKey};

/// Secant estimates of the deviation terms' slopes (see `IprocSettings::deviation_secants`).
#[derive(Debug, Clone, Default)]
pub(super) struct Secants {
    /// `∂ρ/∂P`, from the runs at `(P̂, θ̄)`.
    pub(super) p: BTreeMap<TermKey, DVector<f64>>,
    /// `∂(ρ − ρ̃)/∂θ`, what the χ-scaled ellipsoids miss, from the pair of runs `(P̂, θ̂)`,
    /// `(P̂, θ̄)`.
    pub(super) theta: BTreeMap<TermKey, DVector<f64>>,
}

/// Broyden's update of the `P`-slopes from a verified run at `(P, θ)` (its terms `actual`,
/// [`Context::term_actuals`]) against the model anchored at `p_bar` (its shapes at θ, without
/// secants): the model becomes exact along the measured `ΔP` and is unchanged across it.
pub(super) fn update_secants(
    secants: &mut Secants,
    model: &IprocNlp,
    p_bar: &[f64],
    (p, actual): (&[f64], &[Option<f64>]),
    theta: &[f64],
) -> Result<(), IprocError> {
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
pub(super) fn update_joint_secants(
    secants: &mut Secants,
    model: &IprocNlp,
    (p_bar, theta_bar): (&[f64], &[f64]),
    (p, theta, actual): (&[f64], &[f64], &[Option<f64>]),
) -> Result<(), IprocError> {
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
pub(super) fn update_theta_secants(
    secants: &mut Secants,
    model: &IprocNlp,
    (at_hat, theta_hat): (&[Option<f64>], &[f64]),
    (at_extra, theta_bar): (&[Option<f64>], &[f64]),
) -> Result<(), IprocError> {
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
pub(super) fn broyden(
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
