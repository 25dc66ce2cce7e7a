//! Reachability of linear systems `ẋ = A x + v`, `v ∈ V` (thesis sec. 2.7.1; spec §7.1):
//! Taylor data with the remainder of (2.38), the correction matrices F and F̃, the one-step
//! time-point and time-interval sets, and the propagation of §7.1.5.
//!
//! The matrix exponential `e^{Ar}` is nalgebra's Padé scaling-and-squaring (accurate to a few
//! ulps in practice); like CORA, its floating-point error is not enclosed. Everything derived
//! from the truncated Taylor series carries the rigorous remainder
//! `I_rem = [−1,1]·(‖A‖∞ r)^{µ+1}/(µ+1)! · 1/(1−ε)`, `ε = ‖A‖∞ r/(µ+2) < 1`.

use super::checkpoint;
use crate::monitor::Monitor;
use nalgebra::{DMatrix, DVector};

use super::ReachError;
use crate::sets::{IntervalMatrix, ReductionMethod, Zonotope};

/// How the truncation error of the exponential series is bounded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Remainder {
    /// Thesis (2.38): every entry `±(‖A‖∞ r)^{µ+1}/(µ+1)!/(1−ε)`.
    Thesis,
    /// Entry-wise (as CORA's `expmRemainder`): `Σ_{i>µ} (|A| r)^i / i!`, summed explicitly for
    /// 20 more terms plus the thesis bound of the tail after them. Tighter, and exactly zero in
    /// the rows/columns where A is zero (so e.g. constant extended states do not drift).
    #[default]
    Elementwise,
}

/// Most Taylor terms the automatic increase (to reach ε < 1) may use.
pub const MAX_TAYLOR_TERMS: usize = 60;

/// Terms `A^k r^{k+1}/(k+1)!` of the particular solution whose entry-wise sum is below this
/// fraction of the leading term `r·I` are not mapped generator by generator: they join the
/// remainder interval matrix (reachsynth, not the thesis). At 10⁻¹⁵ the enlargement is below
/// the rounding of the leading term, and for small `‖A‖r` most of the 20 default terms are
/// dropped (kinematic car closed loop: 9 of 21 kept), with as many fewer generators to reduce.
pub const PARTICULAR_TAIL_TOLERANCE: f64 = 1e-15;

/// Per-(A, r, µ) data of the Taylor expansion (CORA `linsys.taylor`).
#[derive(Debug, Clone)]
pub struct TaylorData {
    pub r: f64,
    /// Taylor terms actually used (raised from the requested value until ε < 1).
    pub terms: usize,
    pub exp_ar: DMatrix<f64>,
    /// `Σ_{k=0..µ} A^k r^{k+1}/(k+1)!` (the truncated `∫₀ʳ e^{Aτ}dτ`).
    pub input_sum: DMatrix<f64>,
    /// `A^k r^{k+1}/(k+1)!` for k = 0..µ (terms of the particular solution).
    pub input_terms: Vec<DMatrix<f64>>,
    /// How many of `input_terms` [`TaylorData::particular_zero_input`] maps generator by
    /// generator (see [`PARTICULAR_TAIL_TOLERANCE`]) …
    pub particular_terms: usize,
    /// … and the entry-wise `Σ_{k ≥ particular_terms} |A^k r^{k+1}/(k+1)!|` of the rest.
    pub particular_tail: DMatrix<f64>,
    /// Entry-wise radius of `I_rem` (all entries φ for the thesis remainder).
    pub remainder: DMatrix<f64>,
    /// Curvature correction F of the homogeneous solution.
    pub f: IntervalMatrix,
    /// Correction F̃ of the constant-input solution.
    pub f_tilde: IntervalMatrix,
}

fn inf_norm(a: &DMatrix<f64>) -> f64 {
    (0..a.nrows())
        .map(|i| a.row(i).iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

fn factorial(k: usize) -> f64 {
    (1..=k).map(|i| i as f64).product()
}

/// Interval matrix `Σᵢ [αᵢ, 0]·Mᵢ ⊕ [−ρ, ρ]` (αᵢ ≤ 0, ρ entry-wise) as entry-wise bounds.
fn correction(terms: &[(f64, DMatrix<f64>)], rho: &DMatrix<f64>, n: usize) -> IntervalMatrix {
    let mut lo = -rho.clone();
    let mut hi = rho.clone();
    debug_assert_eq!(rho.shape(), (n, n));
    for (alpha, m) in terms {
        lo += m.map(|v| alpha * v.max(0.0));
        hi += m.map(|v| alpha * v.min(0.0));
    }
    IntervalMatrix::new(lo, hi).expect("bounds ordered by construction")
}

impl TaylorData {
    /// Builds the Taylor data; raises µ until `ε = ‖A‖∞ r/(µ+2) < 1` (thesis seed lines
    /// 3139–3141 require it; the thesis leaves the choice to the user).
    pub fn new(a: &DMatrix<f64>, r: f64, taylor_terms: usize) -> Result<TaylorData, ReachError> {
        Self::with_remainder(a, r, taylor_terms, Remainder::Thesis)
    }

    /// As [`TaylorData::new`] with a choice of remainder bound.
    pub fn with_remainder(
        a: &DMatrix<f64>,
        r: f64,
        taylor_terms: usize,
        method: Remainder,
    ) -> Result<TaylorData, ReachError> {
        let n = a.nrows();
        if !(r > 0.0 && r.is_finite()) {
            return Err(ReachError::Invalid(format!(
                "time step must be positive, got {r}"
            )));
        }
        let norm = inf_norm(a);
        let mut mu = taylor_terms.max(1);
        while norm * r / (mu as f64 + 2.0) >= 1.0 {
            mu += 1;
            if mu > MAX_TAYLOR_TERMS {
                return Err(ReachError::Invalid(format!(
                    "‖A‖∞·r = {:.3e} needs more than {MAX_TAYLOR_TERMS} Taylor terms; reduce time_step",
                    norm * r
                )));
            }
        }
        let thesis_bound = |m: usize| {
            let eps = norm * r / (m as f64 + 2.0);
            (norm * r).powi(m as i32 + 1) / factorial(m + 1) / (1.0 - eps)
        };
        let remainder = match method {
            Remainder::Thesis => DMatrix::from_element(n, n, thesis_bound(mu)),
            Remainder::Elementwise => {
                // Σ_{i=µ+1}^{µ+20} (|A|r)^i/i! + thesis tail bound after µ+20 terms.
                let extra = 20;
                let ar = a.abs() * r;
                let mut term = DMatrix::identity(n, n);
                for i in 1..=mu {
                    term = &term * &ar / i as f64;
                }
                let mut sum = DMatrix::zeros(n, n);
                for i in mu + 1..=mu + extra {
                    term = &term * &ar / i as f64;
                    sum += &term;
                }
                let m = mu + extra;
                let tail = if norm * r / (m as f64 + 2.0) < 1.0 {
                    thesis_bound(m)
                } else {
                    f64::INFINITY
                };
                sum.add_scalar(tail).map(|v| v * (1.0 + 1e-12))
            }
        };
        let mut powers = vec![DMatrix::identity(n, n)];
        for k in 1..=mu + 1 {
            powers.push(&powers[k - 1] * a);
        }
        let input_terms: Vec<DMatrix<f64>> = (0..=mu)
            .map(|k| &powers[k] * (r.powi(k as i32 + 1) / factorial(k + 1)))
            .collect();
        let input_sum = input_terms.iter().fold(DMatrix::zeros(n, n), |s, t| s + t);
        // Smallest count whose entry-wise tail sum is within the tolerance of `r` (the
        // leading term r·I); the sum is inflated like the remainder against its rounding.
        let mut particular_terms = input_terms.len();
        let mut particular_tail = DMatrix::zeros(n, n);
        while particular_terms > 1 {
            let next = &particular_tail + input_terms[particular_terms - 1].abs();
            if next.max() * (1.0 + 1e-12) > PARTICULAR_TAIL_TOLERANCE * r {
                break;
            }
            particular_tail = next;
            particular_terms -= 1;
        }
        let particular_tail = particular_tail.map(|v| v * (1.0 + 1e-12));
        let alpha = |i: usize| {
            let fi = i as f64;
            (fi.powf(-fi / (fi - 1.0)) - fi.powf(-1.0 / (fi - 1.0))) * r.powi(i as i32)
                / factorial(i)
        };
        let f_terms: Vec<(f64, DMatrix<f64>)> =
            (2..=mu).map(|i| (alpha(i), powers[i].clone())).collect();
        let ft_terms: Vec<(f64, DMatrix<f64>)> = (2..=mu + 1)
            .map(|i| (alpha(i), powers[i - 1].clone()))
            .collect();
        Ok(TaylorData {
            r,
            terms: mu,
            exp_ar: (a * r).exp(),
            input_sum,
            input_terms,
            particular_terms,
            particular_tail,
            f: correction(&f_terms, &remainder, n),
            f_tilde: correction(&ft_terms, &(&remainder * r), n),
            remainder,
        })
    }

    /// `P̃(r)` of (2.38) for a set `W̃` containing the origin:
    /// `⊕_k (A^k r^{k+1}/(k+1)!) W̃ ⊕ I_rem·r·W̃`. Covers the whole interval `[0, r]`. The
    /// terms from `K = particular_terms` on enter the interval matrix with the remainder: with
    /// `R = Σ_{k≥K} |M_k|`, every point `Σ_{k≥K} M_k w_k` (`w_k ∈ W̃ = ⟨c, G⟩`) lies in the box
    /// of radius `R(|c| + |G|1)`, which is what the interval-matrix map of `[−R, R]` adds.
    pub fn particular_zero_input(&self, w: &Zonotope) -> Result<Zonotope, ReachError> {
        let n = self.exp_ar.nrows();
        let rho = &self.remainder * self.r + &self.particular_tail;
        let rem = IntervalMatrix::new(-rho.clone(), rho).map_err(crate::sets::SetError::from)?;
        // The midpoint of `rem` is 0: only the box columns are non-zero.
        let tail = w.interval_matrix_map(&rem)?.without_zero_generators();
        // One allocation for all blocks (summing one by one copies the growing matrix each time).
        let m = w.num_generators();
        let terms = &self.input_terms[..self.particular_terms];
        let total = m * terms.len() + tail.num_generators();
        let mut center = tail.center().clone();
        let mut gens = DMatrix::zeros(n, total);
        for (k, t) in terms.iter().enumerate() {
            center += t * w.center();
            // In place: the same product as `t * G` (nalgebra's `Mul` is this gemm).
            gens.columns_mut(k * m, m).gemm(1.0, t, w.generators(), 0.0);
        }
        gens.columns_mut(total - tail.num_generators(), tail.num_generators())
            .copy_from(tail.generators());
        Ok(Zonotope::new(center, gens)?)
    }

    /// `P_ṽ(r) = (Σ A^k r^{k+1}/(k+1)! + I_rem·r) ṽ` for a constant input `ṽ`, as a zonotope:
    /// the point `T ṽ` plus the box of radius `(I_rem r)|ṽ|`.
    pub fn particular_constant(&self, v: &DVector<f64>) -> Result<Zonotope, ReachError> {
        let c = &self.input_sum * v;
        let rad = &self.remainder * v.abs() * self.r;
        let n = c.len();
        let cols: Vec<usize> = (0..n).filter(|&i| rad[i] > 0.0).collect();
        let g = DMatrix::from_fn(
            n,
            cols.len(),
            |i, j| if i == cols[j] { rad[i] } else { 0.0 },
        );
        Ok(Zonotope::new(c, g)?)
    }
}

/// One step of the LTI recursion from `x0` with constant input `v_const` and zero-containing
/// uncertain input `w_tilde` (thesis sec. 2.7.1, spec §7.1.3–7.1.4).
#[derive(Debug, Clone)]
pub struct LinearStep {
    /// Homogeneous + constant-input time-point set `e^{Ar}X⁽⁰⁾ ⊕ P_ṽ(r)`.
    pub hom_tp: Zonotope,
    /// Homogeneous + constant-input time-interval set
    /// `convc(X⁽⁰⁾, hom_tp) ⊕ F X⁽⁰⁾ ⊕ F̃ ṽ`.
    pub hom_ti: Zonotope,
    /// `P_ṽ(r)`.
    pub p_const: Zonotope,
    /// `P̃(r)` of the uncertain input.
    pub p_uncertain: Zonotope,
}

impl LinearStep {
    pub fn new(
        td: &TaylorData,
        x0: &Zonotope,
        v_const: &DVector<f64>,
        w_tilde: &Zonotope,
    ) -> Result<LinearStep, ReachError> {
        let p_const = td.particular_constant(v_const)?;
        let hom_tp = x0.linear_map(&td.exp_ar)?.into_minkowski_sum(&p_const)?;
        let v_zono = Zonotope::point(v_const.clone())?;
        let hom_ti = x0
            .enclose(&hom_tp)?
            .into_minkowski_sum(&x0.interval_matrix_map(&td.f)?)?
            .into_minkowski_sum(&v_zono.interval_matrix_map(&td.f_tilde)?)?;
        let p_uncertain = td.particular_zero_input(w_tilde)?;
        Ok(LinearStep {
            hom_tp,
            hom_ti,
            p_const,
            p_uncertain,
        })
    }

    /// `R(r) = hom_tp ⊕ P̃(r)`.
    pub fn time_point(&self) -> Result<Zonotope, ReachError> {
        Ok(self.hom_tp.minkowski_sum(&self.p_uncertain)?)
    }

    /// `R([0, r]) = hom_ti ⊕ P̃(r)`.
    pub fn time_interval(&self) -> Result<Zonotope, ReachError> {
        Ok(self.hom_ti.minkowski_sum(&self.p_uncertain)?)
    }

    /// `(R([0, r]), R(r))`, as [`time_interval`](Self::time_interval) and
    /// [`time_point`](Self::time_point) give them, consuming the step (no copy of its sets).
    pub fn into_sets(self) -> Result<(Zonotope, Zonotope), ReachError> {
        Ok((
            self.hom_ti.into_minkowski_sum(&self.p_uncertain)?,
            self.hom_tp.into_minkowski_sum(&self.p_uncertain)?,
        ))
    }
}

/// Splits an input set `V` (zonotope) into its centre `ṽ` and the zero-centred `W̃ = V − ṽ`
/// (input splitting, spec §7.1.1).
pub fn split_input(v: &Zonotope) -> (DVector<f64>, Zonotope) {
    let n = v.dim();
    (
        v.center().clone(),
        Zonotope::new(DVector::zeros(n), v.generators().clone()).expect("finite input set"),
    )
}

/// Exact discretisation of `ẋ = A x + B u + c` over `t` for piecewise-constant `u`:
/// `x⁺ = A_d x + B_d u + c_d` with `[A_d, B_d, c_d]` from the augmented exponential
/// `exp([[A, B, c], [0, 0, 0]] t)` (spec §7.1.2/7.3.1; GSC (5.5)).
pub fn discretize(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DVector<f64>,
    t: f64,
) -> (DMatrix<f64>, DMatrix<f64>, DVector<f64>) {
    let (n, m) = (a.nrows(), b.ncols());
    let mut aug = DMatrix::zeros(n + m + 1, n + m + 1);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * t));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * t));
    aug.view_mut((0, n + m), (n, 1)).copy_from(&(c * t));
    let e = aug.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
        e.view((0, n + m), (n, 1)).column(0).into_owned(),
    )
}

/// Options of the linear propagation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearOptions {
    pub time_step: f64,
    pub taylor_terms: usize,
    pub remainder: Remainder,
    pub zonotope_order: usize,
    pub reduction: ReductionMethod,
}

/// Reachable sets of `ẋ = A x + v`, `v ∈ V` over `steps` steps of length `time_step`
/// (spec §7.1.5): returns (time-interval sets, time-point sets at the step ends).
pub fn propagate(
    a: &DMatrix<f64>,
    v: &Zonotope,
    x0: &Zonotope,
    steps: usize,
    opts: &LinearOptions,
    mut monitor: impl Monitor,
) -> Result<(Vec<Zonotope>, Vec<Zonotope>, usize), ReachError> {
    let td = TaylorData::with_remainder(a, opts.time_step, opts.taylor_terms, opts.remainder)?;
    let (v_const, w_tilde) = split_input(v);
    let first = LinearStep::new(&td, x0, &v_const, &w_tilde)?;
    let mut hom_ti = first.hom_ti.clone();
    let mut hom_tp = first.hom_tp.clone();
    let mut p_aux = first.p_uncertain.clone();
    let mut p_sum = first.p_uncertain.clone();
    let mut ti = Vec::with_capacity(steps);
    let mut tp = Vec::with_capacity(steps);
    for k in 0..steps {
        checkpoint(&mut monitor, k, steps)?;
        if k > 0 {
            hom_ti = hom_ti
                .linear_map(&td.exp_ar)?
                .minkowski_sum(&first.p_const)?;
            hom_tp = hom_tp
                .linear_map(&td.exp_ar)?
                .minkowski_sum(&first.p_const)?;
            p_aux = p_aux.linear_map(&td.exp_ar)?;
            p_sum = p_sum.minkowski_sum(&p_aux)?;
            hom_ti = hom_ti.reduce(opts.reduction, opts.zonotope_order)?;
            hom_tp = hom_tp.reduce(opts.reduction, opts.zonotope_order)?;
            p_sum = p_sum.reduce(opts.reduction, opts.zonotope_order)?;
            p_aux = p_aux.reduce(opts.reduction, opts.zonotope_order)?;
        }
        ti.push(
            hom_ti
                .minkowski_sum(&p_sum)?
                .reduce(opts.reduction, opts.zonotope_order)?,
        );
        tp.push(
            hom_tp
                .minkowski_sum(&p_sum)?
                .reduce(opts.reduction, opts.zonotope_order)?,
        );
    }
    Ok((ti, tp, td.terms))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// spec §15 T6: A = −1, r = 0.1, µ = 4, X⁽⁰⁾ = ⟨1, 0.1⟩, W = ⟨0.05, 0.1⟩.
    #[test]
    fn t6_scalar_step_matches_reference_numbers() {
        let a = DMatrix::from_element(1, 1, -1.0);
        let td = TaylorData::new(&a, 0.1, 4).unwrap();
        assert_eq!(td.terms, 4);
        assert!((td.exp_ar[(0, 0)] - 0.904837418).abs() < 1e-9);
        assert!((td.remainder[(0, 0)] - 8.474576e-8).abs() < 1e-13);
        // The entry-wise remainder is the tail Σ_{i≥5} 0.1^i/i! of the series here, summed
        // explicitly (e^{0.1} minus the partial sum would lose 9 digits to cancellation).
        let te = TaylorData::with_remainder(&a, 0.1, 4, Remainder::Elementwise).unwrap();
        let tail: f64 = (5..30)
            .map(|i| 0.1f64.powi(i) / (1..=i).map(f64::from).product::<f64>())
            .sum();
        assert!(
            te.remainder[(0, 0)] >= tail && te.remainder[(0, 0)] < tail * (1.0 + 1e-9),
            "{} vs {tail}",
            te.remainder[(0, 0)]
        );
        // F's lower bound by hand: α₂ + α₄ − φ = −1.25e-3 − 1.9686e-6 − 8.47e-8 = −1.2520533e-3
        // (the spec prints −1.252052e-3, 1.4e-9 away; its other T6 numbers match to 1e-9).
        assert!(
            (td.f.inf()[(0, 0)] + 1.2520533e-3).abs() < 1e-9
                && (td.f.sup()[(0, 0)] - 6.42348e-5).abs() < 1e-9
        );
        // F̃ upper by hand: −α₂ − α₄ + φr = 1.25e-3 + 1.96863e-6 + 8.5e-9 = 1.2519771e-3 (spec: 1.251980e-3).
        assert!(
            (td.f_tilde.inf()[(0, 0)] + 6.42031e-5).abs() < 1e-9
                && (td.f_tilde.sup()[(0, 0)] - 1.2519771e-3).abs() < 1e-9
        );
        let x0 = Zonotope::from_columns(&[1.0], &[&[0.1]]).unwrap();
        let w = Zonotope::from_columns(&[0.05], &[&[0.1]]).unwrap();
        let (v, wt) = split_input(&w);
        let step = LinearStep::new(&td, &x0, &v, &wt).unwrap();
        let p = step.p_uncertain.interval_hull();
        assert!(
            (p.upper()[0] - 0.010517093).abs() < 1e-8,
            "P̃ radius {}",
            p.upper()[0]
        );
        let pc = step.p_const.interval_hull();
        assert!((pc.center()[0] - 0.004758129).abs() < 1e-9 && pc.radius()[0] < 5e-10);
        let tp = step.time_point().unwrap().interval_hull();
        assert!(
            (tp.lower()[0] - 0.808595).abs() < 1e-6 && (tp.upper()[0] - 1.010596).abs() < 1e-6,
            "{tp:?}"
        );
        let ti = step.time_interval().unwrap().interval_hull();
        assert!(
            (ti.lower()[0] - 0.797698).abs() < 1e-6 && (ti.upper()[0] - 1.110769).abs() < 1e-6,
            "{ti:?}"
        );
    }

    /// `P̃(r)` with every Taylor term mapped generator by generator, as (2.38) writes it.
    fn particular_all_terms(td: &TaylorData, w: &Zonotope) -> Zonotope {
        let rho = &td.remainder * td.r;
        let rem = IntervalMatrix::new(-rho.clone(), rho).unwrap();
        td.input_terms
            .iter()
            .fold(w.interval_matrix_map(&rem).unwrap(), |acc, t| {
                acc.minkowski_sum(&w.linear_map(t).unwrap()).unwrap()
            })
    }

    #[test]
    fn particular_solution_tail_joins_the_remainder_without_loss() {
        let a = DMatrix::from_row_slice(3, 3, &[-2.0, 1.0, 0.0, -1.0, -3.0, 0.5, 0.0, 0.2, -0.7]);
        let w = Zonotope::from_columns(
            &[0.1, -0.2, 0.05],
            &[&[0.3, 0.0, 0.1], &[0.0, 0.2, -0.1], &[0.05, 0.05, 0.05]],
        )
        .unwrap();
        let mut rng = crate::rng::SplitMix64::new(3);
        for (r, kept_at_most) in [(0.01, 10), (0.1, 14), (1.0, 21)] {
            let td = TaylorData::with_remainder(&a, r, 20, Remainder::Elementwise).unwrap();
            assert_eq!(td.input_terms.len(), 21);
            assert!(
                td.particular_terms <= kept_at_most,
                "r = {r}: {}",
                td.particular_terms
            );
            // The dropped terms are below the tolerance of the leading term r·I …
            let dropped = td.input_terms[td.particular_terms..]
                .iter()
                .fold(DMatrix::zeros(3, 3), |s, t| s + t.abs());
            assert!(dropped.max() <= PARTICULAR_TAIL_TOLERANCE * r);
            assert!(
                td.particular_tail
                    .iter()
                    .zip(dropped.iter())
                    .all(|(t, d)| t >= d)
            );
            // … so the support function is the full sum's up to that tolerance, never below.
            let short = td.particular_zero_input(&w).unwrap();
            let full = particular_all_terms(&td, &w);
            assert!(short.num_generators() < full.num_generators() || r == 1.0);
            for _ in 0..50 {
                let l = DVector::from_fn(3, |_, _| rng.normal());
                let (s, f) = (
                    short.support_function(&l).unwrap(),
                    full.support_function(&l).unwrap(),
                );
                assert!(s >= f - 1e-15 * r, "r = {r}: {s} < {f}");
                assert!(s <= f + 1e-13 * r * l.norm(), "r = {r}: {s} ≫ {f}");
            }
        }
    }

    #[test]
    fn taylor_terms_are_raised_until_the_remainder_converges() {
        let a = DMatrix::from_element(1, 1, -50.0);
        let td = TaylorData::new(&a, 0.1, 2).unwrap();
        assert!(50.0 * 0.1 / (td.terms as f64 + 2.0) < 1.0);
        assert!(TaylorData::new(&DMatrix::from_element(1, 1, -1e4), 1.0, 4).is_err());
    }

    #[test]
    fn discretization_of_a_double_integrator() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let c = DVector::from_column_slice(&[0.0, -1.0]);
        let (ad, bd, cd) = discretize(&a, &b, &c, 2.0);
        assert!((ad - DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 0.0, 1.0])).amax() < 1e-14);
        assert!((bd - DMatrix::from_row_slice(2, 1, &[2.0, 2.0])).amax() < 1e-14);
        assert!((cd - DVector::from_column_slice(&[-2.0, -2.0])).amax() < 1e-14);
    }
}
