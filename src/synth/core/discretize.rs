//! Linearization and discretization along a reference (thesis (5.5)) and the parallelotope
//! enclosure of a feedback step (spec A-15).

use crate::dynamics::{EvalError, Model};
use crate::sets::Zonotope;
use nalgebra::{DMatrix, DVector};

/// Radius floor of the feedback steps' parallelotopes, relative to `max(1, |c_i|)`
/// ([`step_parallelotope`]).
pub const MIN_RELATIVE_RADIUS: f64 = 1e-6;

/// The parallelotope `X̄(i) = ⟨c, G⟩` whose factors `β = G⁻¹(x − c)` a feedback step's law
/// uses (spec A-15): Girard's axis-aligned box of `R̄(i)`, with radii below
/// [`MIN_RELATIVE_RADIUS`]` · max(1, |c_i|)` raised to it
/// ([`Zonotope::reduce_to_full_parallelotope`]). The thesis assumes a full-dimensional `R̄(i)`;
/// for a point, a flat set or an interval of zero width (one measured state, say) `G` would be
/// singular, so the step works on a thin box around it instead: a superset, so the verified
/// sets hold for the original, and identical to the thesis' parallelotope for every set whose
/// radii exceed the floor.
pub fn step_parallelotope(z: &Zonotope) -> Result<Zonotope, crate::sets::SetError> {
    z.reduce_to_full_parallelotope(MIN_RELATIVE_RADIUS)
}

/// `x⁺ = c_d + A_d x + B_d u` of one substep (thesis (5.5)).
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteAffine {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DVector<f64>,
}

/// Linearizes `f(·, ·, 0)` at `(x̄, ū)` and discretizes exactly over `t`:
/// `exp([[A, B, c], [0, 0, 0]] t)` (spec §4.4 \[ours\]).
pub fn linearize_discretize(
    model: &dyn Model,
    x_bar: &DVector<f64>,
    u_bar: &DVector<f64>,
    t: f64,
) -> Result<DiscreteAffine, EvalError> {
    let d = model.dims();
    let (n, m) = (d.states, d.inputs);
    let w = vec![0.0; d.disturbances];
    let mut f = vec![0.0; n];
    model.f(x_bar.as_slice(), u_bar.as_slice(), &w, &mut f)?;
    let z: Vec<f64> = x_bar
        .iter()
        .chain(u_bar.iter())
        .chain(w.iter())
        .cloned()
        .collect();
    let j = model.jacobian(&z)?;
    let a = j.columns(0, n).into_owned();
    let b = j.columns(n, m).into_owned();
    let c = DVector::from_vec(f) - &a * x_bar - &b * u_bar;
    let mut blk = DMatrix::zeros(n + m + 1, n + m + 1);
    blk.view_mut((0, 0), (n, n)).copy_from(&(&a * t));
    blk.view_mut((0, n), (n, m)).copy_from(&(&b * t));
    blk.view_mut((0, n + m), (n, 1)).copy_from(&(&c * t));
    let e = blk.exp();
    Ok(DiscreteAffine {
        a: e.view((0, 0), (n, n)).into_owned(),
        b: e.view((0, n), (n, m)).into_owned(),
        c: e.view((0, n + m), (n, 1)).column(0).into_owned(),
    })
}
