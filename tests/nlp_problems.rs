//! The NLP solver on standard test problems with published optima (Hock & Schittkowski, "Test
//! Examples for Nonlinear Programming Codes", 1981), each to 1e-6 relative.

use reachsynth::optim::nlp::{NlpError, NlpProblem, NlpSettings, Triplets, solve};

type Vals = fn(&[f64]) -> Vec<f64>;
type Jac = fn(&[f64]) -> Triplets;
type Hess = fn(&[f64], f64, &[f64], &[f64]) -> Triplets;

/// A problem given by plain functions (dense derivative rows become triplets).
struct Problem {
    n: usize,
    mg: usize,
    mh: usize,
    lo: Vec<f64>,
    hi: Vec<f64>,
    f: fn(&[f64]) -> f64,
    grad: Vals,
    g: Vals,
    h: Vals,
    jg: Jac,
    jh: Jac,
    hess: Option<Hess>,
}

impl NlpProblem for Problem {
    fn num_vars(&self) -> usize {
        self.n
    }
    fn num_ineq(&self) -> usize {
        self.mg
    }
    fn num_eq(&self) -> usize {
        self.mh
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (self.lo.clone(), self.hi.clone())
    }
    fn objective(&self, z: &[f64]) -> Result<f64, String> {
        Ok((self.f)(z))
    }
    fn gradient(&self, z: &[f64]) -> Result<Vec<f64>, String> {
        Ok((self.grad)(z))
    }
    fn constraints(&self, z: &[f64]) -> Result<(Vec<f64>, Vec<f64>), String> {
        Ok(((self.g)(z), (self.h)(z)))
    }
    fn jacobians(&self, z: &[f64]) -> Result<(Triplets, Triplets), String> {
        Ok(((self.jg)(z), (self.jh)(z)))
    }
    fn hessian(
        &self,
        z: &[f64],
        sigma: f64,
        lambda: &[f64],
        mu: &[f64],
    ) -> Option<Result<Triplets, String>> {
        self.hess.map(|h| Ok(h(z, sigma, lambda, mu)))
    }
}

fn rows(rows: &[Vec<f64>]) -> Triplets {
    let mut t = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        for (j, &v) in r.iter().enumerate() {
            if v != 0.0 {
                t.push((i, j, v));
            }
        }
    }
    t
}

fn none(_: &[f64]) -> Vec<f64> {
    Vec::new()
}
fn none_jac(_: &[f64]) -> Triplets {
    Vec::new()
}

const INF: f64 = f64::INFINITY;

fn hs71() -> Problem {
    Problem {
        n: 4,
        mg: 1,
        mh: 1,
        lo: vec![1.0; 4],
        hi: vec![5.0; 4],
        f: |x| x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2],
        grad: |x| {
            vec![
                x[3] * (2.0 * x[0] + x[1] + x[2]),
                x[0] * x[3],
                x[0] * x[3] + 1.0,
                x[0] * (x[0] + x[1] + x[2]),
            ]
        },
        g: |x| vec![25.0 - x[0] * x[1] * x[2] * x[3]],
        h: |x| vec![x.iter().map(|v| v * v).sum::<f64>() - 40.0],
        jg: |x| {
            rows(&[vec![
                -x[1] * x[2] * x[3],
                -x[0] * x[2] * x[3],
                -x[0] * x[1] * x[3],
                -x[0] * x[1] * x[2],
            ]])
        },
        jh: |x| rows(&[x.iter().map(|v| 2.0 * v).collect()]),
        hess: Some(|x, s, l, m| {
            let l = l[0];
            let m = m[0];
            vec![
                (0, 0, s * 2.0 * x[3] + 2.0 * m),
                (0, 1, s * x[3] - l * x[2] * x[3]),
                (0, 2, s * x[3] - l * x[1] * x[3]),
                (0, 3, s * (2.0 * x[0] + x[1] + x[2]) - l * x[1] * x[2]),
                (1, 1, 2.0 * m),
                (1, 2, -l * x[0] * x[3]),
                (1, 3, s * x[0] - l * x[0] * x[2]),
                (2, 2, 2.0 * m),
                (2, 3, s * x[0] - l * x[0] * x[1]),
                (3, 3, 2.0 * m),
            ]
        }),
    }
}

fn hs35() -> Problem {
    Problem {
        n: 3,
        mg: 1,
        mh: 0,
        lo: vec![0.0; 3],
        hi: vec![INF; 3],
        f: |x| {
            9.0 - 8.0 * x[0] - 6.0 * x[1] - 4.0 * x[2]
                + 2.0 * x[0] * x[0]
                + 2.0 * x[1] * x[1]
                + x[2] * x[2]
                + 2.0 * x[0] * x[1]
                + 2.0 * x[0] * x[2]
        },
        grad: |x| {
            vec![
                -8.0 + 4.0 * x[0] + 2.0 * x[1] + 2.0 * x[2],
                -6.0 + 4.0 * x[1] + 2.0 * x[0],
                -4.0 + 2.0 * x[2] + 2.0 * x[0],
            ]
        },
        g: |x| vec![x[0] + x[1] + 2.0 * x[2] - 3.0],
        h: none,
        jg: |_| rows(&[vec![1.0, 1.0, 2.0]]),
        jh: none_jac,
        hess: Some(|_, s, _, _| {
            vec![
                (0, 0, 4.0 * s),
                (0, 1, 2.0 * s),
                (0, 2, 2.0 * s),
                (1, 1, 4.0 * s),
                (2, 2, 2.0 * s),
            ]
        }),
    }
}

fn hs100() -> Problem {
    Problem {
        n: 7,
        mg: 4,
        mh: 0,
        lo: vec![-INF; 7],
        hi: vec![INF; 7],
        f: |x| {
            (x[0] - 10.0).powi(2)
                + 5.0 * (x[1] - 12.0).powi(2)
                + x[2].powi(4)
                + 3.0 * (x[3] - 11.0).powi(2)
                + 10.0 * x[4].powi(6)
                + 7.0 * x[5] * x[5]
                + x[6].powi(4)
                - 4.0 * x[5] * x[6]
                - 10.0 * x[5]
                - 8.0 * x[6]
        },
        grad: |x| {
            vec![
                2.0 * (x[0] - 10.0),
                10.0 * (x[1] - 12.0),
                4.0 * x[2].powi(3),
                6.0 * (x[3] - 11.0),
                60.0 * x[4].powi(5),
                14.0 * x[5] - 4.0 * x[6] - 10.0,
                4.0 * x[6].powi(3) - 4.0 * x[5] - 8.0,
            ]
        },
        g: |x| {
            vec![
                2.0 * x[0] * x[0] + 3.0 * x[1].powi(4) + x[2] + 4.0 * x[3] * x[3] + 5.0 * x[4]
                    - 127.0,
                7.0 * x[0] + 3.0 * x[1] + 10.0 * x[2] * x[2] + x[3] - x[4] - 282.0,
                23.0 * x[0] + x[1] * x[1] + 6.0 * x[5] * x[5] - 8.0 * x[6] - 196.0,
                4.0 * x[0] * x[0] + x[1] * x[1] - 3.0 * x[0] * x[1]
                    + 2.0 * x[2] * x[2]
                    + 5.0 * x[5]
                    - 11.0 * x[6],
            ]
        },
        h: none,
        jg: |x| {
            rows(&[
                vec![
                    4.0 * x[0],
                    12.0 * x[1].powi(3),
                    1.0,
                    8.0 * x[3],
                    5.0,
                    0.0,
                    0.0,
                ],
                vec![7.0, 3.0, 20.0 * x[2], 1.0, -1.0, 0.0, 0.0],
                vec![23.0, 2.0 * x[1], 0.0, 0.0, 0.0, 12.0 * x[5], -8.0],
                vec![
                    8.0 * x[0] - 3.0 * x[1],
                    2.0 * x[1] - 3.0 * x[0],
                    4.0 * x[2],
                    0.0,
                    0.0,
                    5.0,
                    -11.0,
                ],
            ])
        },
        jh: none_jac,
        hess: Some(|x, s, l, _| {
            vec![
                (0, 0, 2.0 * s + 4.0 * l[0] + 8.0 * l[3]),
                (0, 1, -3.0 * l[3]),
                (
                    1,
                    1,
                    10.0 * s + 36.0 * x[1] * x[1] * l[0] + 2.0 * l[2] + 2.0 * l[3],
                ),
                (2, 2, 12.0 * x[2] * x[2] * s + 20.0 * l[1] + 4.0 * l[3]),
                (3, 3, 6.0 * s + 8.0 * l[0]),
                (4, 4, 300.0 * x[4].powi(4) * s),
                (5, 5, 14.0 * s + 12.0 * l[2]),
                (5, 6, -4.0 * s),
                (6, 6, 12.0 * x[6] * x[6] * s),
            ]
        }),
    }
}

/// Rosenbrock on the unit disk (MATLAB's fmincon example).
fn rosenbrock_disk() -> Problem {
    Problem {
        n: 2,
        mg: 1,
        mh: 0,
        lo: vec![-INF; 2],
        hi: vec![INF; 2],
        f: |x| (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2),
        grad: |x| {
            vec![
                -2.0 * (1.0 - x[0]) - 400.0 * x[0] * (x[1] - x[0] * x[0]),
                200.0 * (x[1] - x[0] * x[0]),
            ]
        },
        g: |x| vec![x[0] * x[0] + x[1] * x[1] - 1.0],
        h: none,
        jg: |x| rows(&[vec![2.0 * x[0], 2.0 * x[1]]]),
        jh: none_jac,
        hess: Some(|x, s, l, _| {
            vec![
                (
                    0,
                    0,
                    s * (2.0 - 400.0 * x[1] + 1200.0 * x[0] * x[0]) + 2.0 * l[0],
                ),
                (0, 1, -400.0 * x[0] * s),
                (1, 1, 200.0 * s + 2.0 * l[0]),
            ]
        }),
    }
}

/// HS44: an indefinite (bilinear) QP over a polytope.
fn hs44() -> Problem {
    Problem {
        n: 4,
        mg: 6,
        mh: 0,
        lo: vec![0.0; 4],
        hi: vec![INF; 4],
        f: |x| x[0] - x[1] - x[2] - x[0] * x[2] + x[0] * x[3] + x[1] * x[2] - x[1] * x[3],
        grad: |x| {
            vec![
                1.0 - x[2] + x[3],
                -1.0 + x[2] - x[3],
                -1.0 - x[0] + x[1],
                x[0] - x[1],
            ]
        },
        g: |x| {
            vec![
                x[0] + 2.0 * x[1] - 8.0,
                4.0 * x[0] + x[1] - 12.0,
                3.0 * x[0] + 4.0 * x[1] - 12.0,
                2.0 * x[2] + x[3] - 8.0,
                x[2] + 2.0 * x[3] - 8.0,
                x[2] + x[3] - 5.0,
            ]
        },
        h: none,
        jg: |_| {
            rows(&[
                vec![1.0, 2.0, 0.0, 0.0],
                vec![4.0, 1.0, 0.0, 0.0],
                vec![3.0, 4.0, 0.0, 0.0],
                vec![0.0, 0.0, 2.0, 1.0],
                vec![0.0, 0.0, 1.0, 2.0],
                vec![0.0, 0.0, 1.0, 1.0],
            ])
        },
        jh: none_jac,
        hess: Some(|_, s, _, _| vec![(0, 2, -s), (0, 3, s), (1, 2, s), (1, 3, -s)]),
    }
}

/// HS6: the start violates the equality constraint badly.
fn hs6() -> Problem {
    Problem {
        n: 2,
        mg: 0,
        mh: 1,
        lo: vec![-INF; 2],
        hi: vec![INF; 2],
        f: |x| (1.0 - x[0]).powi(2),
        grad: |x| vec![-2.0 * (1.0 - x[0]), 0.0],
        g: none,
        h: |x| vec![10.0 * (x[1] - x[0] * x[0])],
        jg: none_jac,
        jh: |x| rows(&[vec![-20.0 * x[0], 10.0]]),
        hess: Some(|_, s, _, m| vec![(0, 0, 2.0 * s - 20.0 * m[0])]),
    }
}

/// HS4: the optimum is at the bounds (1, 0).
fn hs4() -> Problem {
    Problem {
        n: 2,
        mg: 0,
        mh: 0,
        lo: vec![1.0, 0.0],
        hi: vec![INF, INF],
        f: |x| (x[0] + 1.0).powi(3) / 3.0 + x[1],
        grad: |x| vec![(x[0] + 1.0).powi(2), 1.0],
        g: none,
        h: none,
        jg: none_jac,
        jh: none_jac,
        hess: Some(|x, s, _, _| vec![(0, 0, 2.0 * (x[0] + 1.0) * s)]),
    }
}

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
