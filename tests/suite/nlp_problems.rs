//! The NLP solver on standard test problems with published optima (Hock & Schittkowski, "Test
//! Examples for Nonlinear Programming Codes", 1981), each to 1e-6 relative.

use crate::support::hs;

use hs::*;
use reachsynth::optim::nlp::{NlpError, NlpProblem, NlpSettings, solve};

fn check(name: &str, p: &Problem, z0: &[f64], f_star: f64, z_star: Option<&[f64]>) {
    for bfgs in [false, true] {
        let settings = NlpSettings {
            force_bfgs: bfgs,
            ..NlpSettings::default()
        };
        let s = solve(p, z0, &settings).unwrap_or_else(|e| panic!("{name} (bfgs {bfgs}): {e}"));
        let rel = (s.objective - f_star).abs() / f_star.abs().max(1.0);
        assert!(
            rel <= 1e-6,
            "{name} (bfgs {bfgs}): f = {} vs {f_star} (rel {rel:.2e}), {} iterations",
            s.objective,
            s.iterations
        );
        if let Some(zs) = z_star {
            for (a, b) in s.z.iter().zip(zs) {
                assert!(
                    (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                    "{name}: z = {:?}",
                    s.z
                );
            }
        }
        eprintln!(
            "{name} (bfgs {bfgs}): {} iterations, f = {:.12}, {:?}",
            s.iterations, s.objective, s.kkt
        );
        assert!(s.kkt.feasibility <= 1e-8, "{name}: {:?}", s.kkt);
        assert!(s.kkt.stationarity <= 1e-6, "{name}: {:?}", s.kkt);
        assert_eq!(s.used_bfgs, bfgs);
        let (lo, hi) = p.bounds();
        for i in 0..p.n {
            assert!(
                lo[i] <= s.z[i] && s.z[i] <= hi[i],
                "{name}: bound {i} violated"
            );
        }
        assert!(s.lambda.iter().all(|&l| l >= 0.0));
    }
}

#[test]
fn hs71_from_its_infeasible_start() {
    check(
        "HS71",
        &hs71(),
        &[1.0, 5.0, 5.0, 1.0],
        17.014017289,
        Some(&[1.0, 4.742999637, 3.821149984, 1.379408291]),
    );
}

#[test]
fn hs35_convex_qp_with_bounds() {
    check(
        "HS35",
        &hs35(),
        &[0.5, 0.5, 0.5],
        1.0 / 9.0,
        Some(&[4.0 / 3.0, 7.0 / 9.0, 4.0 / 9.0]),
    );
}

#[test]
fn hs100_nonlinear_inequalities() {
    check(
        "HS100",
        &hs100(),
        &[1.0, 2.0, 0.0, 4.0, 0.0, 1.0, 1.0],
        680.6300573,
        Some(&[
            2.330499, 1.951372, -0.4775414, 4.365726, -0.6244870, 1.038131, 1.594227,
        ]),
    );
}

#[test]
fn constrained_rosenbrock() {
    // Reference by bisection on the boundary angle (the constraint is active).
    check(
        "Rosenbrock on the unit disk",
        &rosenbrock_disk(),
        &[0.0, 0.0],
        0.04567480871950022,
        Some(&[0.7864151541684278, 0.6176983125233936]),
    );
}

#[test]
fn non_convex_qp() {
    check(
        "HS44",
        &hs44(),
        &[1.0, 1.0, 1.0, 1.0],
        -15.0,
        Some(&[0.0, 3.0, 0.0, 4.0]),
    );
}

#[test]
fn infeasible_start() {
    check("HS6", &hs6(), &[-1.2, 1.0], 0.0, Some(&[1.0, 1.0]));
}

#[test]
fn optimum_at_a_bound() {
    check("HS4", &hs4(), &[1.125, 0.125], 8.0 / 3.0, Some(&[1.0, 0.0]));
}

#[test]
fn inconsistent_constraints_are_reported_as_locally_infeasible() {
    // x² + y² + 1 = 0 has no real solution.
    let p = Problem {
        n: 2,
        mg: 0,
        mh: 1,
        lo: vec![-INF; 2],
        hi: vec![INF; 2],
        f: |x| x[0] + x[1],
        grad: |_| vec![1.0, 1.0],
        g: none,
        h: |x| vec![x[0] * x[0] + x[1] * x[1] + 1.0],
        jg: none_jac,
        jh: |x| rows(&[vec![2.0 * x[0], 2.0 * x[1]]]),
        hess: Some(|_, _, _, m| vec![(0, 0, 2.0 * m[0]), (1, 1, 2.0 * m[0])]),
    };
    match solve(&p, &[0.5, -0.3], &NlpSettings::default()) {
        Err(NlpError::LocallyInfeasible { violation, .. }) => assert!(violation >= 1.0 - 1e-6),
        other => panic!("expected LocallyInfeasible, got {other:?}"),
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    let p = hs35();
    assert!(matches!(
        solve(&p, &[0.0, 0.0], &NlpSettings::default()),
        Err(NlpError::InvalidProblem(_))
    ));
    assert!(matches!(
        solve(&p, &[f64::NAN, 0.0, 0.0], &NlpSettings::default()),
        Err(NlpError::InvalidProblem(_))
    ));
    let few = NlpSettings {
        max_iterations: 1,
        ..NlpSettings::default()
    };
    assert!(matches!(
        solve(&hs100(), &[1.0, 2.0, 0.0, 4.0, 0.0, 1.0, 1.0], &few),
        Err(NlpError::IterationLimit { iterations: 1, .. })
    ));
}

/// `min (z₀ − 1)² + (z₁ + 2)² + Σ_{i≥2} z_i` over `0 ≤ z_i ≤ 1` (i ≥ 2), with 50 000 variables of
/// which two have curvature: the solver must not build `n × n` matrices (an identity alone
/// would be 20 GB), and dense BFGS refuses this size with an error instead.
struct ManyLinearVariables {
    n: usize,
    exact_hessian: bool,
}

impl NlpProblem for ManyLinearVariables {
    fn num_vars(&self) -> usize {
        self.n
    }
    fn num_ineq(&self) -> usize {
        0
    }
    fn num_eq(&self) -> usize {
        0
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let mut lo = vec![0.0; self.n];
        let mut hi = vec![1.0; self.n];
        lo[0] = -10.0;
        lo[1] = -10.0;
        hi[0] = 10.0;
        hi[1] = 10.0;
        (lo, hi)
    }
    fn objective(&self, z: &[f64]) -> Result<f64, String> {
        Ok((z[0] - 1.0).powi(2) + (z[1] + 2.0).powi(2) + z[2..].iter().sum::<f64>())
    }
    fn gradient(&self, z: &[f64]) -> Result<Vec<f64>, String> {
        let mut g = vec![1.0; self.n];
        g[0] = 2.0 * (z[0] - 1.0);
        g[1] = 2.0 * (z[1] + 2.0);
        Ok(g)
    }
    fn constraints(&self, _z: &[f64]) -> Result<(Vec<f64>, Vec<f64>), String> {
        Ok((vec![], vec![]))
    }
    fn jacobians(
        &self,
        _z: &[f64],
    ) -> Result<
        (
            reachsynth::optim::nlp::Triplets,
            reachsynth::optim::nlp::Triplets,
        ),
        String,
    > {
        Ok((vec![], vec![]))
    }
    fn hessian(
        &self,
        _z: &[f64],
        sigma: f64,
        _lambda: &[f64],
        _mu: &[f64],
    ) -> Option<Result<reachsynth::optim::nlp::Triplets, String>> {
        self.exact_hessian
            .then(|| Ok(vec![(0, 0, 2.0 * sigma), (1, 1, 2.0 * sigma)]))
    }
}

#[test]
fn many_variables_without_curvature_need_no_dense_matrices() {
    let p = ManyLinearVariables {
        n: 50_000,
        exact_hessian: true,
    };
    let z0 = vec![0.5; p.n];
    let s = solve(&p, &z0, &NlpSettings::default()).expect("solves");
    assert!((s.z[0] - 1.0).abs() < 1e-8 && (s.z[1] + 2.0).abs() < 1e-8);
    assert!(s.z[2..].iter().all(|&v| v.abs() < 1e-8));
    assert!(s.objective.abs() < 1e-8, "{}", s.objective);
    let bfgs = ManyLinearVariables {
        n: 50_000,
        exact_hessian: false,
    };
    match solve(&bfgs, &z0, &NlpSettings::default()) {
        Err(NlpError::InvalidProblem(m)) => assert!(m.contains("BFGS"), "{m}"),
        other => panic!("dense BFGS on 50 000 variables: {other:?}"),
    }
}
