//! Conservative linearization (thesis sec. 2.7.2; spec §7.2, CORA `linReach` with
//! `alg = 'lin'`, `tensorOrder = 2`): per step, linearize at `z* = [x*; u*; w*]` with
//! `u*, w*` the input-set centres and `x* = c(R) + ½ r f(c(R), u*, w*)`, propagate the
//! linearized system one step, and bound the Lagrange remainder
//! `|lᵢ| ≤ ½ dzᵀ |∇²fᵢ([z_tot])| dz` with interval Hessians over the box of the
//! time-interval set, iterating the error with 10 % enlargement until it is contained.

use super::checkpoint;
use crate::monitor::Monitor;
use nalgebra::{DMatrix, DVector};

use super::ReachError;
use super::linear::{LinearStep, TaylorData};
use crate::dynamics::Model;
use crate::sets::{Interval, ReductionMethod, Zonotope};

/// Options of conservative linearization.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinOptions {
    pub time_step: f64,
    pub taylor_terms: usize,
    pub remainder: super::linear::Remainder,
    pub zonotope_order: usize,
    pub reduction: ReductionMethod,
    /// Enlargement factor of the applied error (CORA: 1.1).
    pub enlargement: f64,
    /// Most abstraction-error iterations per step.
    pub max_error_iterations: usize,
}

/// An input set given by centre and generators (`m × 0` generators for a point, `m = 0` allowed).
#[derive(Debug, Clone, PartialEq)]
pub struct InputSet {
    pub center: DVector<f64>,
    pub generators: DMatrix<f64>,
}

impl InputSet {
    pub fn none() -> Self {
        InputSet {
            center: DVector::zeros(0),
            generators: DMatrix::zeros(0, 0),
        }
    }
    pub fn from_zonotope(z: &Zonotope) -> Self {
        InputSet {
            center: z.center().clone(),
            generators: z.generators().clone(),
        }
    }
    pub fn dim(&self) -> usize {
        self.center.len()
    }
    /// Box radius `|G|1`.
    pub fn radius(&self) -> DVector<f64> {
        DVector::from_fn(self.dim(), |i, _| {
            self.generators.row(i).iter().map(|x| x.abs()).sum()
        })
    }
}

/// The linearized system of one step (shared by `lin` and `poly`).
pub(crate) struct Linearization {
    pub x_star: DVector<f64>,
    /// `[x*; u*; w*]`.
    pub z_star: Vec<f64>,
    /// `∂f/∂x` at `z*`.
    pub a: DMatrix<f64>,
    /// `f(z*)`.
    pub f_star: DVector<f64>,
    /// `⟨0, [B G_U, E G_W]⟩`: the zero-centred uncertain input of the linearized system.
    pub w_tilde: Zonotope,
}

/// Linearizes at CORA's point: `u*, w*` the input-set centres, `x* = c + ½ r f(c, u*, w*)`
/// (half-step prediction from the centre `c` of the current set).
pub(crate) fn linearize(
    model: &dyn Model,
    c: &DVector<f64>,
    u: &InputSet,
    w: &InputSet,
    r: f64,
    t: f64,
) -> Result<Linearization, ReachError> {
    let d = model.dims();
    let n = d.states;
    let eval_err = |source| ReachError::Eval { t, source };
    let mut fx = vec![0.0; n];
    model
        .f(
            c.as_slice(),
            u.center.as_slice(),
            w.center.as_slice(),
            &mut fx,
        )
        .map_err(eval_err)?;
    let x_star = c + DVector::from_column_slice(&fx) * (0.5 * r);
    let z_star: Vec<f64> = x_star
        .iter()
        .chain(u.center.iter())
        .chain(w.center.iter())
        .cloned()
        .collect();
    let jac = model.jacobian(&z_star).map_err(eval_err)?;
    model.f_z(&z_star, &mut fx).map_err(eval_err)?;
    let b = jac.columns(n, d.inputs).into_owned();
    let e = jac.columns(n + d.inputs, d.disturbances).into_owned();
    let w_tilde = Zonotope::new(
        DVector::zeros(n),
        crate::sets::linalg::hcat(&(&b * &u.generators), &(&e * &w.generators)),
    )?;
    Ok(Linearization {
        x_star,
        z_star,
        a: jac.columns(0, n).into_owned(),
        f_star: DVector::from_column_slice(&fx),
        w_tilde,
    })
}

/// `[z]`: the shifted state box widened to contain 0 (so every segment from `z*` stays
/// inside), times the input and disturbance boxes `±ur`, `±wr`.
pub(crate) fn shifted_box(
    hull: &crate::sets::IntervalBox,
    ur: &DVector<f64>,
    wr: &DVector<f64>,
) -> Vec<Interval> {
    (0..hull.dim())
        .map(|i| {
            Interval::new(hull.lower()[i].min(0.0), hull.upper()[i].max(0.0)).expect("finite hull")
        })
        .chain(
            ur.iter()
                .map(|&r| Interval::new(-r, r).expect("finite input")),
        )
        .chain(
            wr.iter()
                .map(|&r| Interval::new(-r, r).expect("finite disturbance")),
        )
        .collect()
}

/// One test of the abstraction-error loop: `Ok(true)` when the computed bound lies inside the
/// applied error box, `Err(Diverged)` on explosion (> 1e100) or too many iterations.
pub(crate) fn error_contained(
    bound: &DVector<f64>,
    applied: &DVector<f64>,
    iterations: usize,
    max_iterations: usize,
    t: f64,
    step: usize,
) -> Result<bool, ReachError> {
    if bound.iter().any(|v| !v.is_finite() || *v > 1e100) || iterations > max_iterations {
        return Err(ReachError::Diverged {
            t,
            step,
            iterations,
        });
    }
    Ok(bound.iter().zip(applied.iter()).all(|(b, a)| b <= a))
}

pub(crate) fn box_zonotope(r: &DVector<f64>) -> Result<Zonotope, ReachError> {
    let n = r.len();
    let cols: Vec<usize> = (0..n).filter(|&i| r[i] > 0.0).collect();
    let g = DMatrix::from_fn(n, cols.len(), |i, j| if i == cols[j] { r[i] } else { 0.0 });
    Ok(Zonotope::new(DVector::zeros(n), g)?)
}

/// Reachable sets over `steps` steps: (time-interval sets, time-point sets at step ends).
pub fn reach_lin(
    model: &dyn Model,
    x0: &Zonotope,
    u: &InputSet,
    w: &InputSet,
    steps: usize,
    opts: &LinOptions,
    mut monitor: impl Monitor,
) -> Result<(Vec<Zonotope>, Vec<Zonotope>), ReachError> {
    let d = model.dims();
    let n = d.states;
    if x0.dim() != n || u.dim() != d.inputs || w.dim() != d.disturbances {
        return Err(ReachError::Invalid(format!(
            "set dimensions (x0 {}, u {}, w {}) do not match the model ({}, {}, {})",
            x0.dim(),
            u.dim(),
            w.dim(),
            n,
            d.inputs,
            d.disturbances
        )));
    }
    let r = opts.time_step;
    let eval_err = |t: f64| move |source| ReachError::Eval { t, source };
    let (ur, wr) = (u.radius(), w.radius());
    let mut set = x0.clone();
    let mut prev_error = DVector::zeros(n);
    let mut ti = Vec::with_capacity(steps);
    let mut tp = Vec::with_capacity(steps);
    for k in 0..steps {
        checkpoint(&mut monitor, k, steps)?;
        let t = k as f64 * r;
        let Linearization {
            x_star,
            z_star,
            a,
            f_star,
            w_tilde,
        } = linearize(model, set.center(), u, w, r, t)?;
        let delta = set.into_translated(&-&x_star)?;
        let td = TaylorData::with_remainder(&a, r, opts.taylor_terms, opts.remainder)?;
        let (lin_ti, lin_tp) = LinearStep::new(&td, &delta, &f_star, &w_tilde)?.into_sets()?;
        // Abstraction-error loop.
        let mut applied = &prev_error * opts.enlargement;
        let mut iterations = 0;
        let true_error = loop {
            iterations += 1;
            let r_err = td.particular_zero_input(&box_zonotope(&applied)?)?;
            let hull = lin_ti.interval_hull_of_sum(&r_err)?;
            let dz = shifted_box(&hull, &ur, &wr);
            let z_tot: Vec<Interval> = dz.iter().zip(&z_star).map(|(iv, zs)| *iv + *zs).collect();
            let hess = model.hessians_interval(&z_tot).map_err(eval_err(t))?;
            let mag: Vec<f64> = dz.iter().map(|iv| iv.mag()).collect();
            let bound = DVector::from_fn(n, |i, _| {
                let h = hess[i].mag();
                let mut s = Interval::ZERO;
                for j in 0..mag.len() {
                    for l in 0..mag.len() {
                        if h[(j, l)] != 0.0 {
                            s = s + Interval::point(h[(j, l)]) * mag[j] * mag[l];
                        }
                    }
                }
                (s * 0.5).hi()
            });
            if error_contained(
                &bound,
                &applied,
                iterations,
                opts.max_error_iterations,
                t,
                k,
            )? {
                break bound;
            }
            // As CORA's linReach: the next guess is the enlarged current bound (not the maximum
            // with the previous guess), so components that were over-estimated shrink again.
            applied = &bound * opts.enlargement;
        };
        let r_err = td.particular_zero_input(&box_zonotope(&true_error)?)?;
        let back = |z: Zonotope| -> Result<Zonotope, ReachError> {
            Ok(z.into_minkowski_sum(&r_err)?
                .into_translated(&x_star)?
                .reduce(opts.reduction, opts.zonotope_order)?)
        };
        ti.push(back(lin_ti)?);
        let next = back(lin_tp)?;
        tp.push(next.clone());
        set = next;
        prev_error = true_error;
    }
    Ok((ti, tp))
}
