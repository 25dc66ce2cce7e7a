//! Standard NLP test problems (Hock & Schittkowski 1981 and others) with exact derivatives,
//! shared by `tests/nlp_problems.rs` and `benches/optim.rs`.
#![allow(dead_code)]

use reachsynth::optim::nlp::{NlpProblem, Triplets};

type Vals = fn(&[f64]) -> Vec<f64>;
type Jac = fn(&[f64]) -> Triplets;
type Hess = fn(&[f64], f64, &[f64], &[f64]) -> Triplets;

/// A problem given by plain functions (dense derivative rows become triplets).
pub struct Problem {
    pub n: usize,
    pub mg: usize,
    pub mh: usize,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    pub f: fn(&[f64]) -> f64,
    pub grad: Vals,
    pub g: Vals,
    pub h: Vals,
    pub jg: Jac,
    pub jh: Jac,
    pub hess: Option<Hess>,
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

pub fn rows(rows: &[Vec<f64>]) -> Triplets {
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

pub fn none(_: &[f64]) -> Vec<f64> {
    Vec::new()
}
pub fn none_jac(_: &[f64]) -> Triplets {
    Vec::new()
}

pub const INF: f64 = f64::INFINITY;

pub fn hs71() -> Problem {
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

pub fn hs35() -> Problem {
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

pub fn hs100() -> Problem {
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
pub fn rosenbrock_disk() -> Problem {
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
pub fn hs44() -> Problem {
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
pub fn hs6() -> Problem {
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
pub fn hs4() -> Problem {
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
