//! The controller LP of generator-space control (thesis (5.12), sec. 5.2.4): GSC's law, and the
//! initial guess of PGSC, iPGSC, ROC and iPROC.
//!
//! Deviation \[ours\]: the constraint rows for `Ũ`, `X̃`, `X̃f` are soft with a penalty σ on
//! non-negative slacks (the thesis LP is hard and can be infeasible).

use crate::optim::conic::{AffineExpr, ConicProblem, ConicSettings, OptimError};
use crate::sets::HPolytope;
use nalgebra::{DMatrix, DVector};

use crate::synth::core::discretize::DiscreteAffine;

/// Data of the LP (5.12) for one feedback step.
#[derive(Debug, Clone)]
pub struct GscLp<'a> {
    /// Substep dynamics along the reference, `h·m_c` of them.
    pub steps: &'a [DiscreteAffine],
    pub substeps: usize,
    /// The current set `⟨c, G⟩` (G: n × l).
    pub center: &'a DVector<f64>,
    pub generators: &'a DMatrix<f64>,
    /// Targets at the end of each of the `h` feedback steps.
    pub targets: &'a [DVector<f64>],
    /// Weights ϑ_k of the targets.
    pub weights: &'a [f64],
    /// ζ (input weight).
    pub zeta: f64,
    pub input_set: &'a HPolytope,
    pub state_set: Option<&'a HPolytope>,
    pub final_set: Option<&'a HPolytope>,
    /// Penalty on the slacks of the constraint rows.
    pub sigma: f64,
    pub settings: &'a ConicSettings,
}

/// LP solution: `p_n = [c_u, G_u]` (n_u × (1 + l)) for every substep of the horizon, the
/// predicted sets `⟨c̃_n, G̃_n⟩`, and the largest slack (0 when every constraint row holds).
#[derive(Debug, Clone, PartialEq)]
pub struct GscLpSolution {
    pub parameters: Vec<DMatrix<f64>>,
    pub centers: Vec<DVector<f64>>,
    pub generators: Vec<DMatrix<f64>>,
    pub objective: f64,
    pub max_slack: f64,
    pub iterations: u32,
}

/// Builds and solves the LP (5.12) in the sparse form of spec §4.5 (auxiliary `c̃_n`, `G̃_n`,
/// epigraphs (2.15) for every `|·|`).
pub fn solve_gsc_lp(lp: &GscLp) -> Result<GscLpSolution, OptimError> {
    let n_steps = lp.steps.len();
    let (nx, l) = lp.generators.shape();
    let nu = lp.input_set.dim();
    let h = lp.targets.len();
    if n_steps != h * lp.substeps || lp.weights.len() != h || n_steps == 0 {
        return Err(OptimError::InvalidProblem(format!(
            "{n_steps} substeps for {h} targets of {} substeps each",
            lp.substeps
        )));
    }
    let mut p = ConicProblem::new(0);
    let params: Vec<_> = (0..n_steps).map(|_| p.add_matrix_var(nu, 1 + l)).collect();
    let cs: Vec<_> = (0..=n_steps).map(|_| p.add_var_block(nx)).collect();
    let gs: Vec<_> = (0..=n_steps).map(|_| p.add_matrix_var(nx, l)).collect();
    // Initial set.
    for i in 0..nx {
        p.constrain_eq(&cs[0].expr(i).plus(&AffineExpr::constant(-lp.center[i])));
        for j in 0..l {
            p.constrain_eq(
                &gs[0]
                    .expr(i, j)
                    .plus(&AffineExpr::constant(-lp.generators[(i, j)])),
            );
        }
    }
    // Dynamics (5.6).
    for (k, st) in lp.steps.iter().enumerate() {
        for i in 0..nx {
            let mut e = cs[k + 1].expr(i).plus(&AffineExpr::constant(-st.c[i]));
            for q in 0..nx {
                if st.a[(i, q)] != 0.0 {
                    e = e.add_term(cs[k].index(q), -st.a[(i, q)]);
                }
            }
            for q in 0..nu {
                if st.b[(i, q)] != 0.0 {
                    e = e.add_term(params[k].index(q, 0), -st.b[(i, q)]);
                }
            }
            p.constrain_eq(&e);
            for j in 0..l {
                let mut e = gs[k + 1].expr(i, j);
                for q in 0..nx {
                    if st.a[(i, q)] != 0.0 {
                        e = e.add_term(gs[k].index(q, j), -st.a[(i, q)]);
                    }
                }
                for q in 0..nu {
                    if st.b[(i, q)] != 0.0 {
                        e = e.add_term(params[k].index(q, 1 + j), -st.b[(i, q)]);
                    }
                }
                p.constrain_eq(&e);
            }
        }
    }
    // Objective (5.12a): Σ ϑ_k (‖c̃ − x_f‖₁ + ‖G̃‖₁ + ζ Σ_j ‖p_n‖₁).
    for k in 1..=h {
        let n = k * lp.substeps;
        let wk = lp.weights[k - 1];
        if wk == 0.0 {
            continue;
        }
        for i in 0..nx {
            let s = p.abs_epigraph(
                &cs[n]
                    .expr(i)
                    .plus(&AffineExpr::constant(-lp.targets[k - 1][i])),
            );
            p.add_cost(s, wk);
            for j in 0..l {
                let s = p.abs_epigraph(&gs[n].expr(i, j));
                p.add_cost(s, wk);
            }
        }
        if lp.zeta > 0.0 {
            for par in &params[(k - 1) * lp.substeps..k * lp.substeps] {
                for q in 0..nu {
                    for j in 0..=l {
                        let s = p.abs_epigraph(&par.expr(q, j));
                        p.add_cost(s, wk * lp.zeta);
                    }
                }
            }
        }
    }
    let mut slacks = Vec::new();
    // ρ(C, ⟨c, G⟩) = C c + |C G| 1 ≤ d with epigraphs, softened by a slack per row.
    let mut support_rows = |p: &mut ConicProblem,
                            hp: &HPolytope,
                            center: &dyn Fn(usize) -> AffineExpr,
                            generator: &dyn Fn(usize, usize) -> AffineExpr,
                            cols: usize,
                            dim: usize| {
        for r in 0..hp.num_constraints() {
            let mut row = AffineExpr::constant(-hp.b()[r]);
            for q in 0..dim {
                let a = hp.a()[(r, q)];
                if a != 0.0 {
                    row = row.plus(&center(q).scaled(a));
                }
            }
            for j in 0..cols {
                let mut cg = AffineExpr::constant(0.0);
                for q in 0..dim {
                    let a = hp.a()[(r, q)];
                    if a != 0.0 {
                        cg = cg.plus(&generator(q, j).scaled(a));
                    }
                }
                let t = p.abs_epigraph(&cg);
                row = row.add_term(t, 1.0);
            }
            let s = p.add_vars(1);
            p.add_bounds(s, 0.0, f64::INFINITY);
            p.add_cost(s, lp.sigma);
            slacks.push(s);
            p.constrain_le(&row.add_term(s, -1.0));
        }
    };
    for par in &params {
        support_rows(
            &mut p,
            lp.input_set,
            &|q| par.expr(q, 0),
            &|q, j| par.expr(q, 1 + j),
            l,
            nu,
        );
    }
    if let Some(xs) = lp.state_set {
        for k in 1..=n_steps {
            support_rows(
                &mut p,
                xs,
                &|q| cs[k].expr(q),
                &|q, j| gs[k].expr(q, j),
                l,
                nx,
            );
        }
    }
    if let Some(xf) = lp.final_set {
        support_rows(
            &mut p,
            xf,
            &|q| cs[n_steps].expr(q),
            &|q, j| gs[n_steps].expr(q, j),
            l,
            nx,
        );
    }
    let sol = p.solve(lp.settings)?;
    let x = &sol.x;
    let parameters = params
        .iter()
        .map(|m| DMatrix::from_fn(nu, 1 + l, |i, j| x[m.index(i, j)]))
        .collect();
    let centers = cs
        .iter()
        .map(|b| DVector::from_column_slice(b.values(x)))
        .collect();
    let generators = gs
        .iter()
        .map(|m| DMatrix::from_fn(nx, l, |i, j| x[m.index(i, j)]))
        .collect();
    let max_slack = slacks.iter().map(|&s| x[s]).fold(0.0, f64::max);
    Ok(GscLpSolution {
        parameters,
        centers,
        generators,
        objective: sol.objective,
        max_slack,
        iterations: sol.iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::Model;
    use crate::dynamics::ModelRef;
    use crate::optim::conic::ConicSettings;
    use crate::sets::HPolytope;
    use crate::sets::IntervalBox;
    use crate::synth::core::discretize::{DiscreteAffine, linearize_discretize};

    fn double_integrator() -> Box<dyn Model> {
        let r: ModelRef = serde_json::from_str("\"double_integrator\"").unwrap();
        Box::new(r.compile().unwrap())
    }

    #[test]
    fn linear_model_discretizes_exactly() {
        let m = double_integrator();
        let t = 0.3;
        let d = linearize_discretize(
            m.as_ref(),
            &DVector::from_vec(vec![0.4, -1.0]),
            &DVector::from_vec(vec![0.7]),
            t,
        )
        .unwrap();
        assert!((d.a - DMatrix::from_row_slice(2, 2, &[1.0, t, 0.0, 1.0])).amax() < 1e-15);
        assert!((d.b - DMatrix::from_row_slice(2, 1, &[t * t / 2.0, t])).amax() < 1e-15);
        assert!(d.c.amax() < 1e-15);
    }

    /// On a linear system the parameterized set of (5.6) is exact: applying the LP's law from
    /// any initial state lands on c̃ + G̃β; the input bounds hold for every β; the final set is
    /// pulled to the target.
    #[test]
    fn lp_on_the_double_integrator_is_exact_and_respects_the_input_bound() {
        let m = double_integrator();
        let (mc, tf) = (4, 2.0);
        let tc = tf / mc as f64;
        let steps: Vec<DiscreteAffine> = (0..mc)
            .map(|_| {
                linearize_discretize(m.as_ref(), &DVector::zeros(2), &DVector::zeros(1), tc)
                    .unwrap()
            })
            .collect();
        let c0 = DVector::from_vec(vec![0.0, 0.0]);
        let g0 = DMatrix::from_row_slice(2, 2, &[0.1, 0.0, 0.0, 0.1]);
        let target = [DVector::from_vec(vec![1.0, 0.0])];
        let u_set = HPolytope::from_box(
            &IntervalBox::new(DVector::from_vec(vec![-2.0]), DVector::from_vec(vec![2.0])).unwrap(),
        );
        let settings = ConicSettings::default();
        let sol = solve_gsc_lp(&GscLp {
            steps: &steps,
            substeps: mc,
            center: &c0,
            generators: &g0,
            targets: &target,
            weights: &[1.0],
            zeta: 0.0,
            input_set: &u_set,
            state_set: None,
            final_set: None,
            sigma: 1e3,
            settings: &settings,
        })
        .unwrap();
        assert!(sol.max_slack < 1e-8);
        for p in &sol.parameters {
            let bound = p[(0, 0)].abs() + p[(0, 1)].abs() + p[(0, 2)].abs();
            assert!(bound <= 2.0 + 1e-7, "input capacity {bound}");
        }
        // The centre reaches the target (double integrator: controllable in 4 substeps).
        assert!((&sol.centers[mc] - &target[0]).amax() < 1e-6);
        // Exactness of the parameterized set: propagate corners with the law.
        for beta in [[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-0.3, 0.6]] {
            let b = DVector::from_vec(beta.to_vec());
            let mut x = &c0 + &g0 * &b;
            for (k, st) in steps.iter().enumerate() {
                let p = &sol.parameters[k];
                let u = p.column(0) + p.columns(1, 2) * &b;
                x = &st.c + &st.a * x + &st.b * u;
                let pred = &sol.centers[k + 1] + &sol.generators[k + 1] * &b;
                assert!((&x - pred).amax() < 1e-9);
            }
        }
        // Objective = ‖c̃ − x_f‖₁ + ‖G̃‖₁ at the end.
        let want = (&sol.centers[mc] - &target[0]).abs().sum() + sol.generators[mc].abs().sum();
        assert!((sol.objective - want).abs() < 1e-6 * (1.0 + want));
    }

    /// A final set too small to reach is reported through the slack, not an infeasible LP.
    #[test]
    fn unreachable_final_set_shows_as_slack() {
        let m = double_integrator();
        let tc = 0.25;
        let steps: Vec<DiscreteAffine> = (0..2)
            .map(|_| {
                linearize_discretize(m.as_ref(), &DVector::zeros(2), &DVector::zeros(1), tc)
                    .unwrap()
            })
            .collect();
        let c0 = DVector::from_vec(vec![0.0, 0.0]);
        let g0 = DMatrix::from_row_slice(2, 2, &[0.1, 0.0, 0.0, 0.1]);
        let target = [DVector::from_vec(vec![5.0, 0.0])];
        let u_set = HPolytope::from_box(
            &IntervalBox::new(DVector::from_vec(vec![-1.0]), DVector::from_vec(vec![1.0])).unwrap(),
        );
        // X̃f: x1 ≥ 4.9, out of reach in 0.5 s with |u| ≤ 1.
        let xf = HPolytope::from_rows(1, 2, &[-1.0, 0.0], &[-4.9]).unwrap();
        let settings = ConicSettings::default();
        let sol = solve_gsc_lp(&GscLp {
            steps: &steps,
            substeps: 2,
            center: &c0,
            generators: &g0,
            targets: &target,
            weights: &[1.0],
            zeta: 0.0,
            input_set: &u_set,
            state_set: None,
            final_set: Some(&xf),
            sigma: 1e3,
            settings: &settings,
        })
        .unwrap();
        // The best reachable x1 with |u| ≤ 1 from 0 (plus the 0.1 spread) is 0.125; the slack
        // measures the violation of x1 ≥ 4.9 by the worst corner.
        assert!(sol.max_slack > 4.0, "slack {}", sol.max_slack);
    }
}
