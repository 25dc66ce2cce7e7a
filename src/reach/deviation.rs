//! Ellipsoidal deviation sets of a linear time-varying closed loop `Δẋ = A_cl Δx + E w`,
//! `w ∈ ⟨0, W̄⟩_E` (thesis sec. 6.3.4, (6.39); spec feedback-synthesis §4.7): the shape matrix
//! is propagated as `D(t + δ) = Φ D(t) Φᵀ + V` with `Φ = e^{A_cl δ}` and
//! `V = ∫₀^δ e^{A_cl s} E W̄ Eᵀ e^{A_clᵀ s} ds`.
//!
//! As the thesis says, summing shape matrices is not an outer approximation of the Minkowski
//! sum of the ellipsoids (twice the sum is, [28, Th. 4.2]); iPROC uses these shapes only inside
//! its local model, scaled at the current iterate to the verified zonotope sets.

use nalgebra::DMatrix;

/// `(Φ, V)` for one step of length `delta` (Van Loan 1978): with
/// `exp([[−A, S], [0, Aᵀ]] h) = [[F₁₁, F₁₂], [0, F₂₂]]`, `Φ(h) = F₂₂ᵀ` and `V(h) = F₂₂ᵀ F₁₂`,
/// on a substep `h = δ/2^k` with `‖A‖₁ h ≤ 1/2`, then doubled `k` times:
/// `Φ(2h) = Φ(h)²`, `V(2h) = Φ(h) V(h) Φ(h)ᵀ + V(h)`.
///
/// The doubling is not in the thesis. On one long step `V = F₂₂ᵀ F₁₂` multiplies
/// `F₁₂ ~ e^{‖A‖δ}` by `F₂₂ᵀ ~ e^{−‖A‖δ}` and loses about `e^{2‖A‖δ}·u` relative accuracy
/// (space rendezvous, `‖A_cl‖ δ ≈ 13`: 3·10⁻⁴ between two exponential routines); with
/// `‖A‖ h ≤ 1/2` both factors are O(1). `V` is symmetrized (the exact integral is symmetric;
/// rounding is not).
pub fn discretize_shape(
    a: &DMatrix<f64>,
    s: &DMatrix<f64>,
    delta: f64,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let k = doublings(a, delta);
    let h = delta / f64::powi(2.0, k as i32);
    let mut m = DMatrix::zeros(2 * n, 2 * n);
    m.view_mut((0, 0), (n, n)).copy_from(&(-a * h));
    m.view_mut((0, n), (n, n)).copy_from(&(s * h));
    m.view_mut((n, n), (n, n)).copy_from(&(a.transpose() * h));
    let f = m.exp();
    let mut phi: DMatrix<f64> = f.view((n, n), (n, n)).transpose();
    let v = &phi * f.view((0, n), (n, n));
    let mut v = (&v + v.transpose()) * 0.5;
    for _ in 0..k {
        (phi, v) = doubled(&phi, &v);
    }
    (phi, v)
}

/// `(Φ(2h), V(2h)) = (Φ², Φ V Φᵀ + V)`, `V` symmetrized.
fn doubled(phi: &DMatrix<f64>, v: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    let next = phi * v * phi.transpose() + v;
    (phi * phi, (&next + next.transpose()) * 0.5)
}

/// Smallest `k` with `‖A‖₁ δ / 2^k ≤ 1/2` (at most 60).
fn doublings(a: &DMatrix<f64>, delta: f64) -> u32 {
    let norm = (0..a.ncols())
        .map(|j| a.column(j).abs().sum())
        .fold(0.0f64, f64::max)
        * delta.abs();
    if !norm.is_finite() || norm <= 0.5 {
        return 0;
    }
    ((2.0 * norm).log2().ceil() as u32).min(60)
}

/// Directional derivatives `(dΦ, dV)` of [`discretize_shape`] in the direction `(dA, dS)`:
/// the Fréchet derivative of the Van Loan block exponential in the direction
/// `[[−dA, dS], [0, dAᵀ]]` (then `dΦ = dF₂₂ᵀ`, `dV = dF₂₂ᵀ F₁₂ + F₂₂ᵀ dF₁₂`), thesis (6.66)–(6.68)
/// without quadrature.
pub fn discretize_shape_derivative(
    a: &DMatrix<f64>,
    s: &DMatrix<f64>,
    da: &DMatrix<f64>,
    ds: &DMatrix<f64>,
    delta: f64,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let (_, _, mut d) = discretize_shape_derivatives(a, s, &[(da.clone(), ds.clone())], delta);
    d.pop().expect("one direction")
}

/// `(Φ, V)` of [`discretize_shape`] and its directional derivatives in every direction
/// `(dA_k, dS_k)`, with one shared Padé evaluation of the Van Loan block
/// ([`crate::optim::expm::exp_frechet_many`]).
#[allow(clippy::type_complexity)]
pub fn discretize_shape_derivatives(
    a: &DMatrix<f64>,
    s: &DMatrix<f64>,
    directions: &[(DMatrix<f64>, DMatrix<f64>)],
    delta: f64,
) -> (
    DMatrix<f64>,
    DMatrix<f64>,
    Vec<(DMatrix<f64>, DMatrix<f64>)>,
) {
    let n = a.nrows();
    let k = doublings(a, delta);
    let h = delta / f64::powi(2.0, k as i32);
    let block = |a: &DMatrix<f64>, s: &DMatrix<f64>| {
        let mut m = DMatrix::zeros(2 * n, 2 * n);
        m.view_mut((0, 0), (n, n)).copy_from(&(-a));
        m.view_mut((0, n), (n, n)).copy_from(s);
        m.view_mut((n, n), (n, n)).copy_from(&a.transpose());
        m
    };
    let blocks: Vec<DMatrix<f64>> = directions.iter().map(|(da, ds)| block(da, ds)).collect();
    let (f, dfs) = crate::optim::expm::exp_frechet_many(&block(a, s), &blocks, h);
    let mut phi: DMatrix<f64> = f.view((n, n), (n, n)).transpose();
    let f12 = f.view((0, n), (n, n));
    let v = &phi * f12;
    let mut v = (&v + v.transpose()) * 0.5;
    let mut derivatives: Vec<(DMatrix<f64>, DMatrix<f64>)> = dfs
        .iter()
        .map(|df| {
            let df22t = df.view((n, n), (n, n)).transpose();
            let dv = &df22t * f12 + &phi * df.view((0, n), (n, n));
            (df22t, (&dv + dv.transpose()) * 0.5)
        })
        .collect();
    // Doubling as in [`discretize_shape`], differentiated: dΦ(2h) = dΦ Φ + Φ dΦ,
    // dV(2h) = dΦ V Φᵀ + Φ dV Φᵀ + Φ V dΦᵀ + dV.
    for _ in 0..k {
        for (dphi, dv) in derivatives.iter_mut() {
            let t = &*dphi * &v * phi.transpose();
            let next_dv = &t + t.transpose() + &phi * &*dv * phi.transpose() + &*dv;
            let next_dphi = &*dphi * &phi + &phi * &*dphi;
            *dv = (&next_dv + next_dv.transpose()) * 0.5;
            *dphi = next_dphi;
        }
        (phi, v) = doubled(&phi, &v);
    }
    (phi, v, derivatives)
}

/// The shape matrices `D(kδ)`, `k = 0 … steps.len()`, from `D(0) = d0` under the closed loops
/// `(A_cl, E)` of the steps and the disturbance shape `W̄` (6.39).
pub fn propagate_shapes(
    d0: &DMatrix<f64>,
    steps: &[(DMatrix<f64>, DMatrix<f64>)],
    w_shape: &DMatrix<f64>,
    delta: f64,
) -> Vec<DMatrix<f64>> {
    let mut out = Vec::with_capacity(steps.len() + 1);
    out.push(d0.clone());
    for (a, e) in steps {
        let s = e * w_shape * e.transpose();
        let (phi, v) = discretize_shape(a, &s, delta);
        let last = out.last().expect("d0 pushed");
        let next = &phi * last * phi.transpose() + v;
        out.push((&next + next.transpose()) * 0.5);
    }
    out
}

/// Support function `√(lᵀ D l + ε)` of the shape `D` (6.40), smooth for `ε > 0`.
pub fn shape_support(d: &DMatrix<f64>, l: &[f64], epsilon: f64) -> f64 {
    let l = nalgebra::DVector::from_column_slice(l);
    ((l.transpose() * d * &l)[0].max(0.0) + epsilon).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// The derivative of (Φ, V) against central differences on a random stable 3×3 system.
    #[test]
    fn shape_derivative_matches_finite_differences() {
        let mut rng = SplitMix64::new(5);
        let mut r = |n: usize, m: usize| DMatrix::from_fn(n, m, |_, _| rng.uniform_in(-1.0, 1.0));
        let a = r(3, 3) - DMatrix::identity(3, 3) * 2.0;
        let g = r(3, 2);
        let s = &g * g.transpose();
        let da = r(3, 3);
        let dg = r(3, 2);
        let ds = &dg * g.transpose() + &g * dg.transpose();
        let delta = 0.4;
        let (dphi, dv) = discretize_shape_derivative(&a, &s, &da, &ds, delta);
        let h = 1e-6;
        let (pp, vp) = discretize_shape(&(&a + &da * h), &(&s + &ds * h), delta);
        let (pm, vm) = discretize_shape(&(&a - &da * h), &(&s - &ds * h), delta);
        let fd_phi = (pp - pm) / (2.0 * h);
        let fd_v = (vp - vm) / (2.0 * h);
        assert!(
            (&dphi - &fd_phi).amax() < 1e-7 * (1.0 + fd_phi.amax()),
            "{dphi} {fd_phi}"
        );
        assert!(
            (&dv - &fd_v).amax() < 1e-7 * (1.0 + fd_v.amax()),
            "{dv} {fd_v}"
        );
    }

    /// Long steps of a fast loop (`|a| δ` up to 60): the doubled Van Loan step keeps `V` exact
    /// to rounding (a single step of the block loses ~e^{2|a|δ}·u), and the value and
    /// derivative routines agree.
    #[test]
    fn long_steps_of_fast_loops_stay_accurate() {
        for (a, delta) in [(-20.0, 2.0), (-5.0, 12.0), (-0.3, 40.0), (-60.0, 1.0)] {
            let s = 0.7;
            let (phi, v) = discretize_shape(
                &DMatrix::from_element(1, 1, a),
                &DMatrix::from_element(1, 1, s),
                delta,
            );
            let exact = s * ((2.0 * a * delta).exp() - 1.0) / (2.0 * a);
            assert!(
                (v[(0, 0)] - exact).abs() <= 1e-13 * exact,
                "a {a} δ {delta}: {v} vs {exact}"
            );
            let phi_exact = (a * delta).exp();
            assert!(
                (phi[(0, 0)] - phi_exact).abs() <= 1e-12 * phi_exact + 1e-300,
                "{phi}"
            );
        }
        let mut rng = SplitMix64::new(9);
        let mut r = |n: usize, m: usize| DMatrix::from_fn(n, m, |_, _| rng.uniform_in(-1.0, 1.0));
        let a = r(3, 3) * 6.0 - DMatrix::identity(3, 3) * 15.0;
        let g = r(3, 2);
        let s = &g * g.transpose();
        let delta = 3.0;
        let (phi, v) = discretize_shape(&a, &s, delta);
        let (phi2, v2, d) =
            discretize_shape_derivatives(&a, &s, &[(r(3, 3), r(3, 3) * 0.0)], delta);
        assert!((&phi - &phi2).amax() <= 1e-14 && (&v - &v2).amax() <= 1e-14 * v.amax());
        // Lyapunov identity of the integral: A V + V Aᵀ = Φ S Φᵀ − S.
        let lhs = &a * &v + &v * a.transpose();
        let rhs = &phi * &s * phi.transpose() - &s;
        assert!((&lhs - &rhs).amax() <= 1e-12 * s.amax(), "{lhs} {rhs}");
        assert_eq!(d.len(), 1);
    }

    #[test]
    fn scalar_step_matches_the_closed_form() {
        // V = ∫₀^δ e^{2as} s ds = s (e^{2aδ} − 1) / (2a).
        let (a, s, delta) = (-1.7, 0.3, 0.25);
        let (phi, v) = discretize_shape(
            &DMatrix::from_element(1, 1, a),
            &DMatrix::from_element(1, 1, s),
            delta,
        );
        assert!((phi[(0, 0)] - (a * delta).exp()).abs() < 1e-15);
        let exact = s * ((2.0 * a * delta).exp() - 1.0) / (2.0 * a);
        assert!(
            (v[(0, 0)] - exact).abs() < 1e-15 * exact.abs().max(1.0),
            "{}",
            v[(0, 0)]
        );
    }

    /// Random Hurwitz systems: the Lyapunov identity `A V + V Aᵀ = Φ S Φᵀ − S`, symmetry and
    /// positive semidefiniteness of V, and agreement with a fine RK4 quadrature of the integral.
    #[test]
    fn random_steps_satisfy_the_lyapunov_identity_and_the_integral() {
        let mut rng = SplitMix64::new(5);
        for n in [1usize, 2, 3, 5] {
            let mut a = DMatrix::from_fn(n, n, |_, _| rng.uniform_in(-1.0, 1.0));
            // Shift the spectrum left: A − (‖A‖ + 0.5) I is Hurwitz.
            let shift = a.norm() + 0.5;
            for i in 0..n {
                a[(i, i)] -= shift;
            }
            let e = DMatrix::from_fn(n, n, |_, _| rng.uniform_in(-0.5, 0.5));
            let s = &e * e.transpose();
            let delta = 0.2;
            let (phi, v) = discretize_shape(&a, &s, delta);
            let lhs = &a * &v + &v * a.transpose();
            let rhs = &phi * &s * phi.transpose() - &s;
            assert!((lhs - rhs).amax() < 1e-12, "n = {n}");
            assert!((&v - v.transpose()).amax() == 0.0);
            assert!(v.clone().symmetric_eigenvalues().min() > -1e-14);
            // Composite Simpson on e^{As} S e^{Aᵀs}.
            let k = 400;
            let h = delta / k as f64;
            let mut quad = DMatrix::zeros(n, n);
            for j in 0..=k {
                let ea = (&a * (j as f64 * h)).exp();
                let w = if j == 0 || j == k {
                    1.0
                } else if j % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                quad += &ea * &s * ea.transpose() * (w * h / 3.0);
            }
            assert!((&quad - &v).amax() < 1e-10 * (1.0 + v.amax()), "n = {n}");
        }
    }

    #[test]
    fn propagation_composes_steps() {
        // Two steps of δ with the same system equal one step of 2δ.
        let a = DMatrix::from_row_slice(2, 2, &[-1.0, 0.4, -0.2, -2.0]);
        let e = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let w = DMatrix::from_element(1, 1, 0.09);
        let d0 = DMatrix::from_row_slice(2, 2, &[0.01, 0.0, 0.0, 0.02]);
        let two = propagate_shapes(
            &d0,
            &[(a.clone(), e.clone()), (a.clone(), e.clone())],
            &w,
            0.1,
        );
        let one = propagate_shapes(&d0, &[(a, e)], &w, 0.2);
        assert_eq!(two.len(), 3);
        assert!((&two[2] - &one[1]).amax() < 1e-14);
        assert!((shape_support(&one[1], &[1.0, 0.0], 0.0) - one[1][(0, 0)].sqrt()).abs() < 1e-15);
        assert!(shape_support(&DMatrix::zeros(2, 2), &[1.0, 0.0], 1e-12) > 0.0);
    }
}
