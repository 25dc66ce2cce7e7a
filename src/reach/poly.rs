//! Conservative polynomialization, π = 2 (thesis sec. 2.7.3, (2.43)–(2.44); spec §7.3), on
//! polynomial zonotopes. Per step, with `z* = [x*; u*; w*]` as in [`super::lin`] and the point
//! Hessians `H = ∇²f(z*)`:
//!
//! * the **static** second-order term `V_stat = ½ sq(Rδ × {0}, H)` of the start set is an exact
//!   PZ quadratic map (dependencies on the initial factors kept) and enters as a set-valued
//!   *constant* input, so the time-interval set gets the chord enclosure and the F̃ correction
//!   (the thesis formulation; CORA instead adds its time-point solution to both sets);
//! * the **dynamic** part — cross terms with the change `Δ(t) = z(t) − z(0)` over the step,
//!   `½(δz₀ᵀHΔ + ΔᵀHδz₀ + ΔᵀHΔ)`, plus the third-order Lagrange remainder bounded with interval
//!   third derivatives over the box of the time-interval set — is a time-varying uncertain
//!   input, iterated with enlargement until its box is contained, exactly as in `lin`. The
//!   two cross terms are one [`QuadTerm::MixedSum`] (shared factors: the thesis' (2.47) sums
//!   them as independent sets, which is the same set before reduction with twice the
//!   generators; sharing halves the work and lets the reduction keep twice as much of it).
//!
//! `error_order` bounds the PZ entering the quadratic maps (for the dynamic error: counted in
//! the coordinates the Hessians touch, onto which its factors are projected),
//! `intermediate_order` the static error, `zonotope_order` the stored sets.

use super::checkpoint;
use crate::monitor::Monitor;
use nalgebra::{DMatrix, DVector};

use super::ReachError;
use super::lin::{InputSet, Linearization, box_zonotope, error_contained, linearize, shifted_box};
use super::linear::{Remainder, TaylorData};
use crate::dynamics::Model;
use crate::sets::quadratic::{QuadTerm, reduced_sum_of_quad_maps};
use crate::sets::{Interval, PolyZonotope, ReductionMethod, Zonotope};

/// Highest total degree of the start set entering the static quadratic map (its output has at
/// most twice this degree).
pub const MAX_STATIC_DEGREE: u32 = 6;

/// Options of conservative polynomialization.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolyOptions {
    pub time_step: f64,
    pub taylor_terms: usize,
    pub remainder: Remainder,
    pub zonotope_order: usize,
    pub intermediate_order: usize,
    pub error_order: usize,
    pub reduction: ReductionMethod,
    pub enlargement: f64,
    pub max_error_iterations: usize,
}

/// `Z × tail` (`Z` itself when the model has no inputs or disturbances).
#[cfg(test)]
fn extend(z: &Zonotope, tail: &Option<Zonotope>) -> Zonotope {
    match tail {
        Some(t) => z.cartesian_product(t),
        None => z.clone(),
    }
}

/// Coordinates with a non-zero entry in some (symmetric) Hessian, ascending.
fn active_coordinates(hessians: &[DMatrix<f64>]) -> Vec<usize> {
    let dim = hessians.first().map_or(0, |h| h.nrows());
    (0..dim)
        .filter(|&i| {
            hessians
                .iter()
                .any(|h| h.row(i).iter().chain(h.column(i).iter()).any(|&v| v != 0.0))
        })
        .collect()
}

/// The projection of `z` onto the coordinates `rows` (a 1-dimensional point at 0 when there
/// are none, never used then).
#[cfg(test)]
fn project(z: &Zonotope, rows: &[usize]) -> Zonotope {
    if rows.is_empty() {
        return Zonotope::from_parts_unchecked(DVector::zeros(1), DMatrix::zeros(1, 0));
    }
    Zonotope::from_parts_unchecked(
        z.center().select_rows(rows),
        z.generators().select_rows(rows),
    )
}

/// `project(&extend(&z.translate(shift)?, tail), rows)`, bit for bit, without building the
/// translated and extended sets (`z` has hundreds to thousands of generators, `rows` few).
fn project_extended(
    z: &Zonotope,
    shift: Option<&DVector<f64>>,
    tail: &Option<Zonotope>,
    rows: &[usize],
) -> Result<Zonotope, ReachError> {
    let n = z.dim();
    let center = match shift {
        Some(v) => {
            if v.len() != n {
                return Err(ReachError::Invalid(format!(
                    "project_extended: a shift of dimension {} for a set of dimension {n}",
                    v.len()
                )));
            }
            let c = z.center() + v;
            crate::sets::check_finite_slice("center", c.as_slice())?;
            c
        }
        None => z.center().clone(),
    };
    if rows.is_empty() {
        return Ok(Zonotope::from_parts_unchecked(
            DVector::zeros(1),
            DMatrix::zeros(1, 0),
        ));
    }
    let mz = z.num_generators();
    let mt = tail.as_ref().map_or(0, |t| t.num_generators());
    let mut c = DVector::zeros(rows.len());
    let mut g = DMatrix::zeros(rows.len(), mz + mt);
    for (r, &i) in rows.iter().enumerate() {
        if i < n {
            c[r] = center[i];
            for k in 0..mz {
                g[(r, k)] = z.generators()[(i, k)];
            }
        } else {
            let t = tail.as_ref().ok_or_else(|| {
                ReachError::Invalid(format!(
                    "project_extended: row {i} beyond a set of dimension {n} without a tail"
                ))
            })?;
            c[r] = t.center()[i - n];
            for k in 0..mt {
                g[(r, mz + k)] = t.generators()[(i - n, k)];
            }
        }
    }
    Ok(Zonotope::from_parts_unchecked(c, g))
}

/// Reachable sets over `steps` steps: (time-interval sets, time-point sets), as zonotope
/// enclosures of the internal PZs (the PZs themselves are returned too).
#[allow(clippy::type_complexity)]
pub fn reach_poly(
    model: &dyn Model,
    x0: &PolyZonotope,
    u: &InputSet,
    w: &InputSet,
    steps: usize,
    opts: &PolyOptions,
    mut monitor: impl Monitor,
) -> Result<(Vec<PolyZonotope>, Vec<PolyZonotope>), ReachError> {
    let d = model.dims();
    let n = d.states;
    let nzu = d.inputs + d.disturbances;
    if x0.dim() != n || u.dim() != d.inputs || w.dim() != d.disturbances {
        return Err(ReachError::Invalid(
            "set dimensions do not match the model".into(),
        ));
    }
    let r = opts.time_step;
    let eval_err = |t: f64| move |source| ReachError::Eval { t, source };
    let (ur, wr) = (u.radius(), w.radius());
    let (uw_box, zero_uw) = if nzu > 0 {
        let rad = DVector::from_iterator(nzu, ur.iter().chain(wr.iter()).cloned());
        (
            Some(box_zonotope(&rad)?),
            Some(Zonotope::point(DVector::zeros(nzu))?),
        )
    } else {
        (None, None)
    };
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
        } = linearize(model, &set.zonotope_center(), u, w, r, t)?;
        let hess = model.hessians(&z_star).map_err(eval_err(t))?;
        let td = TaylorData::with_remainder(&a, r, opts.taylor_terms, opts.remainder)?;
        // `set` is replaced at the end of the step: moved, not copied.
        let delta = set.translated(&-&x_star)?;
        // Expansion offset m: the second-order term ½δ(t)ᵀHδ(t) is split at δ₀ + m into a
        // static part ½(δ₀+m)ᵀH(δ₀+m) and a dynamic part in Δ(t) − m. Any m is sound; the
        // thesis takes m = 0. With m ≈ the mid-step drift ½((e^{Ar}−I)c + T f*) the change
        // Δ(t) − m is centred, which halves the cross term δᵀH(Δ−m) for drifting sets.
        let eye = DMatrix::<f64>::identity(n, n);
        let offset = ((&td.exp_ar - &eye) * delta.center() + &td.input_sum * &f_star) * 0.5;
        // Bounded degree keeps the static error's quadratic map from doubling the degree every
        // step (and the exponents from overflowing); the enclosure is an outer approximation.
        let delta_red = delta
            .translate(&offset)?
            .into_limited_degree(MAX_STATIC_DEGREE)
            .reduced(opts.reduction, opts.error_order)?;
        // Static error ½ sq(Rδ × {0}, H) as a PZ (same factors as Rδ), plus f* as constant input.
        let delta_ext = match &zero_uw {
            Some(z) => {
                delta_red.cartesian_product_dependent(&PolyZonotope::from_zonotope_independent(z))
            }
            None => delta_red.clone(),
        };
        let half: Vec<DMatrix<f64>> = hess.iter().map(|h| h * 0.5).collect();
        let v_stat = delta_ext
            .quad_map(&half)?
            .reduced(opts.reduction, opts.intermediate_order)?;
        let v_const = v_stat.translated(&f_star)?;
        // Linear step with the set-valued constant input v_const (thesis (2.44)).
        let v_zono = v_const.to_zonotope();
        let v_hull = v_zono.interval_hull();
        let v_mag = DVector::from_fn(n, |i, _| {
            v_hull.lower()[i].abs().max(v_hull.upper()[i].abs())
        });
        let p_const = v_const
            .linear_map(&td.input_sum)?
            .minkowski_sum_zonotope(&box_zonotope(&(&td.remainder * v_mag * r))?)?;
        let hom_tp = delta.linear_map(&td.exp_ar)?.exact_sum(&p_const)?;
        // Zonotope enclosure of the start set, used twice below.
        let delta_zono = delta.to_zonotope();
        let curvature = delta_zono
            .interval_matrix_map(&td.f)?
            .minkowski_sum(&v_zono.interval_matrix_map(&td.f_tilde)?)?;
        let hom_ti = delta.enclose(&hom_tp)?.minkowski_sum_zonotope(&curvature)?;
        let p_unc = td.particular_zero_input(&w_tilde)?;
        // Set of state changes over the step (for the dynamic error): conv{0, e^{Ar}Rδ − Rδ + P} ⊕ corrections.
        let change_tp = delta
            .linear_map(&(&td.exp_ar - &eye))?
            .exact_sum(&p_const)?
            .to_zonotope();
        let zero = Zonotope::point(DVector::zeros(n))?;
        let change = zero
            .enclose(&change_tp)?
            .minkowski_sum(&curvature)?
            .minkowski_sum(&p_unc)?;
        // Dynamic error loop. The quadratic forms read only the coordinates some Hessian
        // entry touches: the factors enter as their projections there, reduced in that
        // subspace (reachsynth, not the thesis: the same quadratic-map values with
        // `error_order·|S|` instead of `error_order·(n + n_u + n_w)` generators per factor).
        let active = active_coordinates(&half);
        let half_active: Vec<DMatrix<f64>> = half
            .iter()
            .map(|h| h.select_rows(&active).select_columns(&active))
            .collect();
        let z_delta = project_extended(&delta_red.to_zonotope(), None, &zero_uw, &active)?
            .reduce(opts.reduction, opts.error_order)?;
        let neg_offset = -&offset;
        let mut applied = &prev_error * opts.enlargement;
        let mut iterations = 0;
        let true_error = loop {
            iterations += 1;
            let r_err = td.particular_zero_input(&box_zonotope(&applied)?)?;
            let change_total = change.minkowski_sum(&r_err)?;
            let z_change = project_extended(&change_total, Some(&neg_offset), &uw_box, &active)?
                .reduce(opts.reduction, opts.error_order)?;
            let dyn2 = if active.is_empty() {
                Zonotope::point(DVector::zeros(n))?
            } else {
                reduced_sum_of_quad_maps(
                    &[
                        QuadTerm::MixedSum(&z_delta, &z_change),
                        QuadTerm::Square(&z_change),
                    ],
                    &half_active,
                    opts.reduction,
                    opts.intermediate_order,
                )?
            };
            // Third-order Lagrange remainder over the box of the time-interval set.
            let hull = delta_zono.interval_hull_of_sum(&change_total)?;
            let dz = shifted_box(&hull, &ur, &wr);
            let z_tot: Vec<Interval> = dz.iter().zip(&z_star).map(|(iv, zs)| *iv + *zs).collect();
            let third = model.third_order_interval(&z_tot).map_err(eval_err(t))?;
            let mag: Vec<f64> = dz.iter().map(|iv| iv.mag()).collect();
            let third_bound = DVector::from_fn(n, |i, _| {
                let mut s = Interval::ZERO;
                for &(j, kk, l, val) in &third[i].entries {
                    let mult = if j == kk && kk == l {
                        1.0
                    } else if j == kk || kk == l {
                        3.0
                    } else {
                        6.0
                    };
                    s = s + Interval::point(mult * val.mag()) * mag[j] * mag[kk] * mag[l];
                }
                (s / 6.0).hi()
            });
            // The dynamic error stays a zonotope (CORA's VerrorDyn) for the propagation; only
            // the acceptance test uses its box.
            let dyn_error = dyn2.minkowski_sum(&box_zonotope(&third_bound)?)?;
            let h2 = dyn_error.interval_hull();
            let bound = DVector::from_fn(n, |i, _| h2.lower()[i].abs().max(h2.upper()[i].abs()));
            if error_contained(
                &bound,
                &applied,
                iterations,
                opts.max_error_iterations,
                t,
                k,
            )? {
                break (bound, dyn_error);
            }
            applied = &bound * opts.enlargement;
        };
        let (true_error, dyn_error) = true_error;
        // Time point: for any convex D, ∫₀^r e^{A(r−s)} d(s) ds ∈ P̃(r) D. Time interval: P̃(r) D
        // covers every t ≤ r only when 0 ∈ D (pad d with 0 on [0, r − t]); with the offset m the
        // exact dynamic error vanishes at Δ = m, which need not lie in the change set, so the
        // interval uses D' = ⟨c, [G, c]⟩ ⊇ D ∪ {0}.
        let c_dyn = dyn_error.center().clone();
        let dyn_error_ti = Zonotope::new(
            c_dyn.clone(),
            crate::sets::linalg::hcat(
                dyn_error.generators(),
                &DMatrix::from_column_slice(n, 1, c_dyn.as_slice()),
            ),
        )?
        .without_zero_generators();
        let r_err_tp = td.particular_zero_input(&dyn_error)?;
        let r_err_ti = td.particular_zero_input(&dyn_error_ti)?;
        // (hom ⊕ r_err ⊕ p_unc) + x*, reduced without building the sum.
        let finish = |p: PolyZonotope, r_err: &Zonotope| -> Result<PolyZonotope, ReachError> {
            Ok(p.into_reduced_sum_with_zonotopes(
                &[r_err, &p_unc],
                &x_star,
                opts.reduction,
                opts.zonotope_order,
            )?)
        };
        ti.push(finish(hom_ti, &r_err_ti)?);
        let next = finish(hom_tp, &r_err_tp)?;
        tp.push(next.clone());
        set = next;
        prev_error = true_error;
    }
    Ok((ti, tp))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `⟨c, G⟩` with `n` rows and `m` generators, entries from `next` (centre first).
    fn zonotope_of(next: &mut impl FnMut() -> f64, n: usize, m: usize) -> Zonotope {
        Zonotope::new(
            DVector::from_fn(n, |_, _| next()),
            DMatrix::from_fn(n, m, |_, _| next()),
        )
        .unwrap()
    }

    #[test]
    fn projecting_the_extended_set_directly_equals_the_built_sets_bit_for_bit() {
        let mut x = 0.61_f64;
        let mut next = || {
            x = (x * 5.93 + 0.29).fract();
            x - 0.5
        };
        let z = zonotope_of(&mut next, 4, 9);
        let tail = Some(zonotope_of(&mut next, 2, 2));
        let shift = DVector::from_fn(4, |_, _| next());
        for rows in [vec![], vec![1], vec![0, 2, 3], vec![1, 4, 5], vec![5]] {
            let built = project(&extend(&z.translate(&shift).unwrap(), &tail), &rows);
            let direct = project_extended(&z, Some(&shift), &tail, &rows).unwrap();
            assert_eq!(direct, built, "rows {rows:?}");
            let built = project(&extend(&z, &tail), &rows);
            assert_eq!(project_extended(&z, None, &tail, &rows).unwrap(), built);
        }
        assert!(project_extended(&z, None, &None, &[4]).is_err());
        assert!(project_extended(&z, Some(&DVector::zeros(3)), &tail, &[0]).is_err());
    }

    #[test]
    fn quadratic_maps_of_the_projection_onto_the_active_coordinates_are_the_same() {
        // Forms touching coordinates 1 and 3 of 5 (symmetric, as Hessians).
        let mut h = vec![DMatrix::zeros(5, 5); 3];
        h[0][(1, 1)] = 0.7;
        h[0][(1, 3)] = -0.2;
        h[0][(3, 1)] = -0.2;
        h[2][(3, 3)] = 1.5;
        let active = active_coordinates(&h);
        assert_eq!(active, vec![1, 3]);
        let sub: Vec<DMatrix<f64>> = h
            .iter()
            .map(|m| m.select_rows(&active).select_columns(&active))
            .collect();
        let mut x = 0.3_f64;
        let mut next = || {
            x = (x * 7.31 + 0.17).fract();
            x - 0.5
        };
        let a = zonotope_of(&mut next, 5, 6);
        let b = zonotope_of(&mut next, 5, 4);
        let terms = |l: &Zonotope, r: &Zonotope, q: &[DMatrix<f64>]| {
            reduced_sum_of_quad_maps(
                &[QuadTerm::MixedSum(l, r), QuadTerm::Square(r)],
                q,
                ReductionMethod::Girard,
                1000,
            )
            .unwrap()
        };
        let full = terms(&a, &b, &h);
        let (pa, pb) = (project(&a, &active), project(&b, &active));
        assert_eq!(pa.dim(), 2);
        let projected = terms(&pa, &pb, &sub);
        assert_eq!(projected.center(), full.center());
        assert_eq!(projected.generators(), full.generators());
        // No active coordinate: nothing to project (the caller skips the map).
        assert!(active_coordinates(&[DMatrix::zeros(3, 3)]).is_empty());
    }
}
