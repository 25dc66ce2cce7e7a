//! iPROC's smooth model of the deviation sets (thesis sec. 6.3.4 and 6.3.7; spec
//! feedback-synthesis §4.7, §4.10): the ellipsoidal shapes `D_Δx` of `Δẋ = A_cl Δx + E w`
//! under the LQR gains of the weights `(q, r)`, and their first derivatives with respect to
//! the free weights `θ = (q₂ … q_{n_x}, r₁ … r_{n_u})` (`q₁ = 1` is fixed).
//!
//! Per controller interval `j` the gain is `K^{(j)} = LQR(A^{(j)}, B^{(j)}, diag(q), diag(r))`;
//! per linearization substep `k` of that interval, `A_cl^{(k)} = A^{(k)} + B^{(k)} K^{(j)}` and
//! `D(t + δ) = Φ D Φᵀ + V` (6.39), `D_Δu = K D Kᵀ`. Derivatives: `∂K` from the CARE (Lemma 6.1,
//! App. A.3 via [`gain_derivatives`]), `∂A_cl = B ∂K`, `(∂Φ, ∂V)` by the Fréchet derivative of
//! the Van Loan exponential ([`discretize_shape_derivatives`], all weights at once), and the product rule for `D`.
//!
//! The linearization points stay fixed while the weights move (the thesis also moves them
//! with P through the centres of the feedforward set; here they are refreshed at every accepted
//! iterate instead).

use nalgebra::{DMatrix, DVector};

use crate::optim::lqr::{ParameterDerivatives, care, gain_derivatives};
use crate::reach::deviation::{discretize_shape, discretize_shape_derivatives};

/// One linearization substep: the interval whose gain it uses and its `(A, B, E)`.
#[derive(Debug, Clone)]
pub struct DeviationSubstep {
    pub interval: usize,
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub e: DMatrix<f64>,
}

/// The data of the model.
#[derive(Debug, Clone)]
pub struct DeviationModel {
    /// `(A^{(j)}, B^{(j)})` of every controller interval, for its gain.
    pub gain_systems: Vec<(DMatrix<f64>, DMatrix<f64>)>,
    pub substeps: Vec<DeviationSubstep>,
    /// `W̄`, the shape of the disturbance ellipsoid (Th. 4.1).
    pub w_shape: DMatrix<f64>,
    /// `δ̃`, the length of a substep.
    pub delta: f64,
}

/// Shapes at the end of every substep, with derivatives `[substep][θ_a]` when requested.
#[derive(Debug, Clone)]
pub struct DeviationShapes {
    pub gains: Vec<DMatrix<f64>>,
    pub state: Vec<DMatrix<f64>>,
    pub input: Vec<DMatrix<f64>>,
    pub d_state: Vec<Vec<DMatrix<f64>>>,
    pub d_input: Vec<Vec<DMatrix<f64>>>,
    /// `∂K^{(j)}/∂θ_a`, `[interval][θ_a]` (with derivatives only).
    pub d_gains: Vec<Vec<DMatrix<f64>>>,
}

impl DeviationModel {
    /// Number of free weights `n_x − 1 + n_u`.
    pub fn num_weights(&self) -> usize {
        let (a, b) = &self.gain_systems[0];
        a.nrows() - 1 + b.ncols()
    }

    /// The shapes for `Q = diag(q)`, `R = diag(r)` (`q[0]` must be 1).
    pub fn shapes(
        &self,
        q: &DVector<f64>,
        r: &DVector<f64>,
        with_derivatives: bool,
    ) -> Result<DeviationShapes, String> {
        let (a0, b0) = self
            .gain_systems
            .first()
            .ok_or("the model has no controller intervals")?;
        let (nx, nu) = (a0.nrows(), b0.ncols());
        if q.len() != nx || r.len() != nu {
            return Err(format!("q needs {nx} and r {nu} entries"));
        }
        let p = nx - 1 + nu;
        let qm = DMatrix::from_diagonal(q);
        let rm = DMatrix::from_diagonal(r);
        // ∂Q/∂q_{i+1} = e e ᵀ, ∂R/∂r_i = e eᵀ.
        let mut pd = ParameterDerivatives::zeros(nx, nu, p);
        for i in 1..nx {
            pd.q[i - 1][(i, i)] = 1.0;
        }
        for i in 0..nu {
            pd.r[nx - 1 + i][(i, i)] = 1.0;
        }
        let mut gains = Vec::with_capacity(self.gain_systems.len());
        let mut dgains = Vec::with_capacity(self.gain_systems.len());
        for (j, (a, b)) in self.gain_systems.iter().enumerate() {
            let lqr = care(a, b, &qm, &rm).map_err(|e| format!("LQR of interval {j}: {e}"))?;
            if with_derivatives {
                let d = gain_derivatives(&lqr, b, &rm, &pd, false)
                    .map_err(|e| format!("gain derivatives of interval {j}: {e}"))?;
                dgains.push(d.dk);
            }
            gains.push(lqr.k);
        }
        let mut d = DMatrix::<f64>::zeros(nx, nx);
        let mut dd: Vec<DMatrix<f64>> =
            vec![DMatrix::zeros(nx, nx); if with_derivatives { p } else { 0 }];
        let mut out = DeviationShapes {
            gains,
            state: Vec::with_capacity(self.substeps.len()),
            input: Vec::with_capacity(self.substeps.len()),
            d_state: Vec::new(),
            d_input: Vec::new(),
            d_gains: Vec::new(),
        };
        for (k, st) in self.substeps.iter().enumerate() {
            let gain = out
                .gains
                .get(st.interval)
                .ok_or_else(|| format!("substep {k} names interval {}", st.interval))?;
            let a_cl = &st.a + &st.b * gain;
            let s = &st.e * &self.w_shape * st.e.transpose();
            let (phi, v, step_derivatives) = if with_derivatives {
                let zero = DMatrix::zeros(nx, nx);
                let directions: Vec<_> = dgains[st.interval]
                    .iter()
                    .map(|dk| (&st.b * dk, zero.clone()))
                    .collect();
                discretize_shape_derivatives(&a_cl, &s, &directions, self.delta)
            } else {
                let (phi, v) = discretize_shape(&a_cl, &s, self.delta);
                (phi, v, Vec::new())
            };
            let next = &phi * &d * phi.transpose() + v;
            if with_derivatives {
                let mut next_d = Vec::with_capacity(p);
                for (dd_a, (dphi, dv)) in dd.iter().zip(step_derivatives) {
                    let t = &dphi * &d * phi.transpose();
                    let nd = &t + t.transpose() + &phi * dd_a * phi.transpose() + dv;
                    next_d.push((&nd + nd.transpose()) * 0.5);
                }
                dd = next_d;
                let du: Vec<DMatrix<f64>> = dd
                    .iter()
                    .enumerate()
                    .map(|(ia, dd_a)| {
                        let dk = &dgains[st.interval][ia];
                        let t = dk * &next * gain.transpose();
                        &t + t.transpose() + gain * dd_a * gain.transpose()
                    })
                    .collect();
                out.d_state.push(dd.clone());
                out.d_input.push(du);
            }
            d = (&next + next.transpose()) * 0.5;
            out.input.push(gain * &d * gain.transpose());
            out.state.push(d.clone());
        }
        out.d_gains = dgains;
        Ok(out)
    }
}

/// `ρ = √(lᵀ D l + ε)` (6.40) and `∂ρ/∂θ_a = lᵀ ∂D l / (2ρ)` (6.62).
pub fn support_with_gradient(
    d: &DMatrix<f64>,
    dd: &[DMatrix<f64>],
    l: &DVector<f64>,
    epsilon: f64,
) -> (f64, Vec<f64>) {
    let rho = ((l.transpose() * d * l)[0].max(0.0) + epsilon).sqrt();
    let grad = dd
        .iter()
        .map(|da| (l.transpose() * da * l)[0] / (2.0 * rho))
        .collect();
    (rho, grad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn random_model(seed: u64) -> DeviationModel {
        let mut rng = SplitMix64::new(seed);
        let mut r = |n: usize, m: usize| DMatrix::from_fn(n, m, |_, _| rng.uniform_in(-1.0, 1.0));
        let (nx, nu, nw) = (3, 2, 2);
        let gain_systems: Vec<_> = (0..2).map(|_| (r(nx, nx), r(nx, nu))).collect();
        let substeps = (0..6)
            .map(|k| {
                let (a, b) = &gain_systems[k / 3];
                DeviationSubstep {
                    interval: k / 3,
                    a: a + r(nx, nx) * 0.1,
                    b: b + r(nx, nu) * 0.1,
                    e: r(nx, nw),
                }
            })
            .collect();
        DeviationModel {
            gain_systems,
            substeps,
            w_shape: DMatrix::from_diagonal(&DVector::from_vec(vec![0.3, 0.05])),
            delta: 0.2,
        }
    }

    /// Every derivative of the state and input shapes (and so of their support functions)
    /// against central differences in each free weight.
    #[test]
    fn shape_derivatives_match_finite_differences() {
        let m = random_model(11);
        let q = DVector::from_vec(vec![1.0, 2.5, 0.4]);
        let r = DVector::from_vec(vec![0.7, 1.8]);
        let s = m.shapes(&q, &r, true).unwrap();
        assert_eq!(m.num_weights(), 4);
        let h = 1e-6;
        for a in 0..4 {
            let (mut qp, mut rp, mut qm, mut rm) = (q.clone(), r.clone(), q.clone(), r.clone());
            if a < 2 {
                qp[a + 1] += h;
                qm[a + 1] -= h;
            } else {
                rp[a - 2] += h;
                rm[a - 2] -= h;
            }
            let sp = m.shapes(&qp, &rp, false).unwrap();
            let sm = m.shapes(&qm, &rm, false).unwrap();
            for k in 0..6 {
                let fd = (&sp.state[k] - &sm.state[k]) / (2.0 * h);
                let err = (&s.d_state[k][a] - &fd).amax();
                assert!(err < 1e-6 * (1.0 + fd.amax()), "state {k} θ{a}: {err}");
                let fd = (&sp.input[k] - &sm.input[k]) / (2.0 * h);
                let err = (&s.d_input[k][a] - &fd).amax();
                assert!(err < 1e-6 * (1.0 + fd.amax()), "input {k} θ{a}: {err}");
            }
        }
        let l = DVector::from_vec(vec![0.3, -1.0, 0.5]);
        let (rho, grad) = support_with_gradient(&s.state[5], &s.d_state[5], &l, 1e-12);
        let (rp, _) = support_with_gradient(
            &m.shapes(&q, &DVector::from_vec(vec![0.7, 1.8 + h]), false)
                .unwrap()
                .state[5],
            &[],
            &l,
            1e-12,
        );
        assert!(((rp - rho) / h - grad[3]).abs() < 1e-4 * (1.0 + grad[3].abs()));
    }

    /// With the gains held, the shapes are [`crate::reach::deviation::propagate_shapes`] of the
    /// closed loops; larger R (weaker feedback) gives a larger deviation set.
    #[test]
    fn shapes_are_the_closed_loop_propagation() {
        let m = random_model(3);
        let q = DVector::from_vec(vec![1.0, 1.0, 1.0]);
        let r = DVector::from_vec(vec![1.0, 1.0]);
        let s = m.shapes(&q, &r, false).unwrap();
        let steps: Vec<_> = m
            .substeps
            .iter()
            .map(|st| (&st.a + &st.b * &s.gains[st.interval], st.e.clone()))
            .collect();
        let want = crate::reach::deviation::propagate_shapes(
            &DMatrix::zeros(3, 3),
            &steps,
            &m.w_shape,
            m.delta,
        );
        for k in 0..6 {
            assert!((&s.state[k] - &want[k + 1]).amax() < 1e-12);
        }
        let weak = m
            .shapes(&q, &DVector::from_vec(vec![100.0, 100.0]), false)
            .unwrap();
        assert!(weak.state[5].trace() > s.state[5].trace());
    }
}
