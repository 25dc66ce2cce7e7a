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
//! The zonotope variant ([`DeviationModel::zonotope_supports`], `deviation_shape` `zonotope`)
//! propagates the generators of the same linear deviation system instead of its ellipsoid:
//! `Z_{k+1} = Φ_k Z_k ⊕ Γ_k W`, supports `Σ_i |lᵀ g_i|` smoothed, with the same `∂K`.
//!
//! The linearization points stay fixed while the weights move (the thesis also moves them
//! with P through the centres of the feedforward set; here they are refreshed at every accepted
//! iterate instead).

use super::error::IprocError;
use crate::optim::lqr::{ParameterDerivatives, care, gain_derivatives};
use crate::reach::deviation::{discretize_shape, discretize_shape_derivatives};
use crate::sets::linalg::hcat;
use nalgebra::{DMatrix, DVector};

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
    /// The generators of `W` (for [`DeviationModel::zonotope_supports`]).
    pub w_generators: DMatrix<f64>,
    /// `δ̃`, the length of a substep.
    pub delta: f64,
}

/// `K^{(j)}` of every interval and `∂K^{(j)}/∂θ_a` (`[interval][θ_a]`, empty without
/// derivatives).
pub type Gains = (Vec<DMatrix<f64>>, Vec<Vec<DMatrix<f64>>>);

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
    ) -> Result<DeviationShapes, IprocError> {
        let (gains, dgains) = self.gains(q, r, with_derivatives)?;
        let (nx, p) = (q.len(), self.num_weights());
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
                .ok_or(IprocError::UnknownInterval {
                    substep: k,
                    interval: st.interval,
                })?;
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

    /// The LQR gains `K^{(j)}` of every interval for `Q = diag(q)`, `R = diag(r)` (`q[0]` must
    /// be 1) and, when requested, `∂K^{(j)}/∂θ_a` (`[interval][θ_a]`, else empty).
    pub fn gains(
        &self,
        q: &DVector<f64>,
        r: &DVector<f64>,
        with_derivatives: bool,
    ) -> Result<Gains, IprocError> {
        let (a0, b0) = self.gain_systems.first().ok_or(IprocError::NoIntervals)?;
        let (nx, nu) = (a0.nrows(), b0.ncols());
        if q.len() != nx || r.len() != nu {
            return Err(IprocError::WeightCount { nx, nu });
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
            let lqr = care(a, b, &qm, &rm).map_err(|source| IprocError::Lqr {
                interval: j,
                source,
            })?;
            if with_derivatives {
                let d = gain_derivatives(&lqr, b, &rm, &pd, false).map_err(|source| {
                    IprocError::GainDerivatives {
                        interval: j,
                        source,
                    }
                })?;
                dgains.push(d.dk);
            }
            gains.push(lqr.k);
        }
        Ok((gains, dgains))
    }

    /// The zonotope variant of the model (reachsynth, not the thesis): per query, the smoothed
    /// support `Σ_i √((lᵀg_i)² + s²)` of the linear deviation zonotope `Z_{k+1} = Φ_k Z_k ⊕ Γ_k W`
    /// (input queries: of `K Z_k`), `(Φ_k, Γ_k)` the exact discretization of
    /// `Δẋ = A_cl Δx + E w` over a substep (`w` constant on it), and its gradient in θ (not
    /// log θ) through `∂K` (Lemma 6.1) and the Fréchet derivative of
    /// `exp([[A_cl, E G_W], [0, 0]] δ)`. Where the ellipsoid `√(lᵀ D l)` rounds the box-shaped
    /// sets of interval disturbances, this keeps their shape (docs/decisions/synthesis.md §7). Queries are
    /// `(substep, input, l)`; `s` smooths `|·|`.
    pub fn zonotope_supports(
        &self,
        gains: &[DMatrix<f64>],
        d_gains: &[Vec<DMatrix<f64>>],
        queries: &[(usize, bool, DVector<f64>)],
        s: f64,
    ) -> Result<Vec<(f64, Vec<f64>)>, IprocError> {
        let nx = self.substeps.first().map_or(0, |st| st.a.nrows());
        // No derivatives when `d_gains` is empty.
        let p = d_gains.first().map_or(0, |d| d.len());
        let mut by_substep: Vec<Vec<usize>> = vec![Vec::new(); self.substeps.len()];
        for (i, (k, _, _)) in queries.iter().enumerate() {
            by_substep
                .get_mut(*k)
                .ok_or(IprocError::UnknownSubstep {
                    query: i,
                    substep: *k,
                })?
                .push(i);
        }
        let mut out = vec![(0.0, Vec::new()); queries.len()];
        let mut g = DMatrix::<f64>::zeros(nx, 0);
        let mut dg: Vec<DMatrix<f64>> = vec![DMatrix::zeros(nx, 0); p];
        let smooth = |y: f64| (y * y + s * s).sqrt();
        for (k, st) in self.substeps.iter().enumerate() {
            let gain = gains.get(st.interval).ok_or(IprocError::UnknownInterval {
                substep: k,
                interval: st.interval,
            })?;
            let ew = &st.e * &self.w_generators;
            let m = ew.ncols();
            let n = nx + m;
            let mut blk = DMatrix::zeros(n, n);
            blk.view_mut((0, 0), (nx, nx))
                .copy_from(&(&st.a + &st.b * gain));
            blk.view_mut((0, nx), (nx, m)).copy_from(&ew);
            let directions: Vec<DMatrix<f64>> = d_gains
                .get(st.interval)
                .into_iter()
                .flatten()
                .map(|dk| {
                    let mut d = DMatrix::zeros(n, n);
                    d.view_mut((0, 0), (nx, nx)).copy_from(&(&st.b * dk));
                    d
                })
                .collect();
            let (f, df) = crate::optim::expm::exp_frechet_many(&blk, &directions, self.delta);
            let phi = f.view((0, 0), (nx, nx));
            let gamma = f.view((0, nx), (nx, m));
            let next = hcat(&(phi * &g), &gamma.into_owned());
            dg = df
                .iter()
                .zip(&dg)
                .map(|(dfa, dga)| {
                    hcat(
                        &(dfa.view((0, 0), (nx, nx)) * &g + phi * dga),
                        &dfa.view((0, nx), (nx, m)).into_owned(),
                    )
                })
                .collect();
            g = next;
            for &i in &by_substep[k] {
                let (_, input, l) = &queries[i];
                // lᵀ Z (state) or lᵀ K Z (input) and its derivatives.
                let lt = if *input {
                    (l.transpose() * gain).transpose()
                } else {
                    l.clone()
                };
                let y = lt.transpose() * &g;
                let rho: f64 = y.iter().map(|&v| smooth(v)).sum();
                // ∂√(y² + s²)/∂y per generator.
                let slope: Vec<f64> = y.iter().map(|&v| v / smooth(v)).collect();
                let grad = (0..p)
                    .map(|a| {
                        let mut dy = lt.transpose() * &dg[a];
                        if *input {
                            dy += l.transpose() * &d_gains[st.interval][a] * &g;
                        }
                        slope.iter().zip(dy.iter()).map(|(&c, &dv)| c * dv).sum()
                    })
                    .collect();
                out[i] = (rho, grad);
            }
        }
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
            w_generators: DMatrix::from_row_slice(2, 3, &[0.4, 0.0, 0.1, 0.0, 0.2, -0.1]),
            delta: 0.2,
        }
    }

    /// `(q, r)` with free weight `a` (q₂ … q_{n_x}, r₁ …) moved by `+h` and by `−h`.
    fn perturbed(
        q: &DVector<f64>,
        r: &DVector<f64>,
        a: usize,
        h: f64,
    ) -> [(DVector<f64>, DVector<f64>); 2] {
        [h, -h].map(|step| {
            let (mut q, mut r) = (q.clone(), r.clone());
            if a < q.len() - 1 {
                q[a + 1] += step;
            } else {
                r[a + 1 - q.len()] += step;
            }
            (q, r)
        })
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
            let [(qp, rp), (qm, rm)] = perturbed(&q, &r, a, h);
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

    /// The zonotope supports of `Δẋ = −Δx + w`, `w ∈ [−0.5, 0.5]`, one interval, in closed
    /// form: after `k` substeps the generators are `φʲ γ` (`φ = e^{a δ}`,
    /// `γ = 0.5 (φ − 1)/a`, `a = −1 + b K`), the input's `K` times them.
    #[test]
    fn zonotope_supports_of_a_scalar_loop() {
        let m = DeviationModel {
            gain_systems: vec![(
                DMatrix::from_element(1, 1, -1.0),
                DMatrix::from_element(1, 1, 1.0),
            )],
            substeps: (0..4)
                .map(|_| DeviationSubstep {
                    interval: 0,
                    a: DMatrix::from_element(1, 1, -1.0),
                    b: DMatrix::from_element(1, 1, 1.0),
                    e: DMatrix::from_element(1, 1, 1.0),
                })
                .collect(),
            w_shape: DMatrix::from_element(1, 1, 0.25),
            w_generators: DMatrix::from_element(1, 1, 0.5),
            delta: 0.3,
        };
        let q = DVector::from_vec(vec![1.0]);
        let r = DVector::from_vec(vec![0.5]);
        let (gains, _) = m.gains(&q, &r, false).unwrap();
        // Scalar CARE −2p − 2p² + 1 = 0 … with b = 1, r = 1/2: p = (−1 + √3)/2, K = −p/r.
        let p = (-1.0 + 3f64.sqrt()) / 2.0;
        let k = gains[0][(0, 0)];
        assert!((k + 2.0 * p).abs() < 1e-9, "K = {k}");
        let a = -1.0 + k;
        let phi = (a * 0.3).exp();
        let gamma = 0.5 * (phi - 1.0) / a;
        let queries: Vec<_> = (0..4)
            .flat_map(|s| {
                [
                    (s, false, DVector::from_vec(vec![1.0])),
                    (s, true, DVector::from_vec(vec![-2.0])),
                ]
            })
            .collect();
        let got = m.zonotope_supports(&gains, &[], &queries, 0.0).unwrap();
        for (i, (s, input, _)) in queries.iter().enumerate() {
            let state: f64 = (0..=*s).map(|j| phi.powi(j as i32) * gamma.abs()).sum();
            let want = if *input { 2.0 * k.abs() * state } else { state };
            assert!(
                (got[i].0 - want).abs() < 1e-12,
                "query {i}: {} vs {want}",
                got[i].0
            );
            assert!(got[i].1.is_empty());
        }
    }

    /// The zonotope supports' θ-gradients against central differences, state and input
    /// queries at every substep.
    #[test]
    fn zonotope_support_gradients_match_finite_differences() {
        let m = random_model(11);
        let q = DVector::from_vec(vec![1.0, 2.5, 0.4]);
        let r = DVector::from_vec(vec![0.7, 1.8]);
        let mut rng = SplitMix64::new(4);
        let queries: Vec<_> = (0..6)
            .flat_map(|s| {
                let l = DVector::from_fn(3, |_, _| rng.uniform_in(-1.0, 1.0));
                let lu = DVector::from_fn(2, |_, _| rng.uniform_in(-1.0, 1.0));
                [(s, false, l), (s, true, lu)]
            })
            .collect();
        let eval = |q: &DVector<f64>, r: &DVector<f64>, d: bool| {
            let (g, dg) = m.gains(q, r, d).unwrap();
            m.zonotope_supports(&g, &dg, &queries, 1e-9).unwrap()
        };
        let at = eval(&q, &r, true);
        let plain = eval(&q, &r, false);
        let h = 1e-6;
        for a in 0..4 {
            let [(qp, rp), (qm, rm)] = perturbed(&q, &r, a, h);
            let (sp, sm) = (eval(&qp, &rp, false), eval(&qm, &rm, false));
            for i in 0..queries.len() {
                assert_eq!(at[i].0, plain[i].0);
                let fd = (sp[i].0 - sm[i].0) / (2.0 * h);
                let an = at[i].1[a];
                assert!(
                    (fd - an).abs() < 1e-5 * (1.0 + an.abs()),
                    "query {i} θ{a}: analytic {an}, differences {fd}"
                );
            }
        }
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
