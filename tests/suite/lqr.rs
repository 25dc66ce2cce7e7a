//! CARE / LQR gain and its parameter derivatives: closed forms, an independently computed
//! reference, invariances, and central finite differences.

use nalgebra::DMatrix;
use reachsynth::optim::lqr::{
    Lqr, LqrError, Lyapunov, ParameterDerivatives, care, controllability_rank, gain_derivatives,
};
use reachsynth::rng::SplitMix64;

fn m(r: usize, c: usize, v: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(r, c, v)
}

fn max_re(a: &DMatrix<f64>) -> f64 {
    a.complex_eigenvalues()
        .iter()
        .map(|c| c.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

fn random(rng: &mut SplitMix64, r: usize, c: usize) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| rng.unit())
}

fn spd(rng: &mut SplitMix64, n: usize, shift: f64) -> DMatrix<f64> {
    let l = random(rng, n, n);
    &l * l.transpose() + DMatrix::identity(n, n) * shift
}

#[test]
fn scalar_closed_form_of_example_6_1() {
    // A = B = 1: K(q, r) = −(1 + √(1 + q/r)) (thesis Ex. 6.1).
    let one = m(1, 1, &[1.0]);
    let k = |q: f64, r: f64| care(&one, &one, &m(1, 1, &[q]), &m(1, 1, &[r])).unwrap();
    assert!((k(1.0, 1.0).k[(0, 0)] + 2.414213562373095).abs() < 1e-12);
    assert!((k(10.0, 5.0).k[(0, 0)] + 2.732050807568877).abs() < 1e-12);
    let l = k(1.0, 1.0);
    let mut d = ParameterDerivatives::zeros(1, 1, 2);
    d.q[0] = m(1, 1, &[1.0]);
    d.r[1] = m(1, 1, &[1.0]);
    let g = gain_derivatives(&l, &one, &m(1, 1, &[1.0]), &d, true).unwrap();
    let s = 1.0 / (2.0 * 2f64.sqrt());
    assert!((g.dk[0][(0, 0)] + s).abs() < 1e-12, "{}", g.dk[0]);
    assert!((g.dk[1][(0, 0)] - s).abs() < 1e-12, "{}", g.dk[1]);
    // Second derivatives of K = −1 − √u, u = 1 + q/r, at (1, 1):
    // K_qq = ¼u^{−3/2} = 2^{−7/2}, K_qr = −K_qq + s, K_rr = K_qq − 2s with s = 1/(2√2).
    let kqq = 1.0 / (4.0 * 2f64.powf(1.5));
    assert!((g.d2k[0][0][(0, 0)] - kqq).abs() < 1e-12);
    assert!((g.d2k[0][1][(0, 0)] - (s - kqq)).abs() < 1e-12);
    assert!((g.d2k[1][1][(0, 0)] - (kqq - 2.0 * s)).abs() < 1e-12);
}

#[test]
fn double_integrator_closed_form() {
    // X12 = √(q1 r), X22 = √(r(q2 + 2X12)), X11 = X12 X22 / r, K = −[X12, X22]/r.
    let a = m(2, 2, &[0.0, 1.0, 0.0, 0.0]);
    let b = m(2, 1, &[0.0, 1.0]);
    for (q1, q2, r) in [(1.0, 1.0, 1.0), (4.0, 0.5, 0.1), (0.01, 3.0, 20.0)] {
        let l = care(&a, &b, &m(2, 2, &[q1, 0.0, 0.0, q2]), &m(1, 1, &[r])).unwrap();
        let x12 = (q1 * r).sqrt();
        let x22 = (r * (q2 + 2.0 * x12)).sqrt();
        let x11 = x12 * x22 / r;
        let want = m(2, 2, &[x11, x12, x12, x22]);
        assert!(
            (&l.x - &want).amax() < 1e-10 * want.amax(),
            "{} vs {want}",
            l.x
        );
        assert!((l.k[(0, 0)] + x12 / r).abs() < 1e-10 && (l.k[(0, 1)] + x22 / r).abs() < 1e-10);
        assert!(l.residual < 1e-12);
    }
}

#[test]
fn coupled_system_matches_an_independent_reference() {
    // Reference: Newton–Kleinman with Kronecker Lyapunov solves, iterated to convergence in a
    // separate pure-Python implementation (residual 6e-16).
    let a = m(3, 3, &[0.0, 1.0, 0.0, -2.0, -0.5, 1.0, 0.5, 0.0, 0.3]);
    let b = m(3, 2, &[0.0, 0.0, 1.0, 0.0, 0.0, 2.0]);
    let q = m(3, 3, &[2.0, 0.5, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 3.0]);
    let r = m(2, 2, &[1.0, 0.2, 0.2, 0.5]);
    let x_ref = m(
        3,
        3,
        &[
            1.951428720487597,
            0.4646580440061662,
            0.09514531635424213,
            0.4646580440061663,
            0.9232352696093103,
            0.2252803145482193,
            0.0951453163542422,
            0.22528031454821926,
            0.6845013505707301,
        ],
    );
    let k_ref = m(
        2,
        3,
        &[
            -0.4223280336117093,
            -0.8076206717073204,
            0.3503486585960488,
            -0.21165005197228512,
            -0.5780729895099488,
            -2.8781448657213407,
        ],
    );
    let l = care(&a, &b, &q, &r).unwrap();
    assert!((&l.x - &x_ref).amax() < 1e-12, "{}", l.x);
    assert!((&l.k - &k_ref).amax() < 1e-12, "{}", l.k);
}

#[test]
fn random_systems_residual_stability_and_invariances() {
    let mut rng = SplitMix64::new(7);
    for (n, mm) in [(2, 1), (4, 2), (6, 3), (8, 2), (20, 4)] {
        let a = random(&mut rng, n, n) * 1.5;
        let b = random(&mut rng, n, mm);
        let q = spd(&mut rng, n, 0.1);
        let r = spd(&mut rng, mm, 0.5);
        let l = care(&a, &b, &q, &r).unwrap();
        assert!(l.residual < 1e-10, "n = {n}: residual {}", l.residual);
        assert!(max_re(&l.a_cl) < 0.0);
        assert!(l.x.clone().cholesky().is_some());
        // K(sQ, sR) = K(Q, R).
        let ls = care(&a, &b, &(&q * 7.5), &(&r * 7.5)).unwrap();
        assert!((&ls.k - &l.k).amax() < 1e-8 * (1.0 + l.k.amax()), "n = {n}");
        // Orthogonal change of coordinates: X' = TᵀXT, K' = KT.
        let t = random(&mut rng, n, n).qr().q();
        let lt = care(
            &(t.transpose() * &a * &t),
            &(t.transpose() * &b),
            &(t.transpose() * &q * &t),
            &r,
        )
        .unwrap();
        assert!(
            (&lt.k - &l.k * &t).amax() < 1e-8 * (1.0 + l.k.amax()),
            "n = {n}"
        );
    }
}

#[test]
fn lyapunov_solvers_agree() {
    // n = 10 goes through the Kronecker LU, n = 11 through the sign iteration: both solve
    // AᵀY + YA + C = 0 to a small residual.
    let mut rng = SplitMix64::new(3);
    for n in [3, 10, 11, 30] {
        let a = random(&mut rng, n, n) - DMatrix::identity(n, n) * (n as f64);
        let c = spd(&mut rng, n, 1.0);
        let y = Lyapunov::new(&a).unwrap().solve(&c).unwrap();
        let res = a.transpose() * &y + &y * &a + &c;
        assert!(
            res.amax() < 1e-10 * c.amax() * (1.0 + y.amax()),
            "n = {n}: {}",
            res.amax()
        );
    }
}

#[test]
fn failure_modes_are_typed() {
    let a = m(2, 2, &[1.0, 0.0, 0.0, 2.0]);
    let b = m(2, 1, &[1.0, 0.0]); // x2 unreachable
    let q = DMatrix::identity(2, 2);
    let r = m(1, 1, &[1.0]);
    assert_eq!(controllability_rank(&a, &b), 1);
    assert!(matches!(
        care(&a, &b, &q, &r),
        Err(LqrError::NotControllable { rank: 1, n: 2 })
    ));
    let b2 = m(2, 1, &[1.0, 1.0]);
    assert!(matches!(
        care(&a, &b2, &q, &m(1, 1, &[-1.0])),
        Err(LqrError::RNotPositiveDefinite)
    ));
    assert!(matches!(
        care(&a, &b2, &(-&q), &r),
        Err(LqrError::QNotPositiveSemidefinite)
    ));
    assert!(matches!(
        care(&a, &m(3, 1, &[1.0, 1.0, 1.0]), &q, &r),
        Err(LqrError::Dimension(_))
    ));
    let mut nan = a.clone();
    nan[(0, 0)] = f64::NAN;
    assert!(matches!(
        care(&nan, &b2, &q, &r),
        Err(LqrError::NonFinite("A"))
    ));
}

/// A, B quadratic in parameters z (with exact second derivatives), Q and R diagonal with the
/// last parameters as entries.
struct Family {
    a0: DMatrix<f64>,
    b0: DMatrix<f64>,
    a1: Vec<DMatrix<f64>>,
    b1: Vec<DMatrix<f64>>,
    a2: Vec<Vec<DMatrix<f64>>>,
    b2: Vec<Vec<DMatrix<f64>>>,
    n: usize,
    m: usize,
    /// Parameters 0..pa act on A and B; then n entries of Q, then m of R.
    pa: usize,
}

impl Family {
    fn new(rng: &mut SplitMix64, n: usize, m: usize, pa: usize) -> Family {
        let a1: Vec<_> = (0..pa).map(|_| random(rng, n, n) * 0.3).collect();
        let b1: Vec<_> = (0..pa).map(|_| random(rng, n, m) * 0.3).collect();
        let mut a2 = vec![vec![DMatrix::zeros(n, n); pa]; pa];
        let mut b2 = vec![vec![DMatrix::zeros(n, m); pa]; pa];
        for i in 0..pa {
            for j in i..pa {
                let sa = random(rng, n, n) * 0.2;
                let sb = random(rng, n, m) * 0.2;
                a2[i][j] = sa.clone();
                a2[j][i] = sa;
                b2[i][j] = sb.clone();
                b2[j][i] = sb;
            }
        }
        Family {
            a0: random(rng, n, n),
            b0: random(rng, n, m) + DMatrix::from_element(n, m, 0.3),
            a1,
            b1,
            a2,
            b2,
            n,
            m,
            pa,
        }
    }
    fn params(&self) -> usize {
        self.pa + self.n + self.m
    }
    fn eval(&self, z: &[f64]) -> Lqr {
        let (a, b) = self.ab(z);
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(
            &z[self.pa..self.pa + self.n],
        ));
        let r = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(
            &z[self.pa + self.n..],
        ));
        care(&a, &b, &q, &r).unwrap()
    }
    fn ab(&self, z: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
        let mut a = self.a0.clone();
        let mut b = self.b0.clone();
        for i in 0..self.pa {
            a += &self.a1[i] * z[i];
            b += &self.b1[i] * z[i];
            for j in 0..self.pa {
                a += &self.a2[i][j] * (0.5 * z[i] * z[j]);
                b += &self.b2[i][j] * (0.5 * z[i] * z[j]);
            }
        }
        (a, b)
    }
    fn derivatives(&self, z: &[f64]) -> ParameterDerivatives {
        let p = self.params();
        let mut d = ParameterDerivatives::zeros(self.n, self.m, p);
        for i in 0..self.pa {
            let mut da = self.a1[i].clone();
            let mut db = self.b1[i].clone();
            for (j, zj) in z.iter().enumerate().take(self.pa) {
                da += &self.a2[i][j] * *zj;
                db += &self.b2[i][j] * *zj;
            }
            d.a[i] = da;
            d.b[i] = db;
        }
        for k in 0..self.n {
            d.q[self.pa + k][(k, k)] = 1.0;
        }
        for k in 0..self.m {
            d.r[self.pa + self.n + k][(k, k)] = 1.0;
        }
        let pad = |v: &Vec<Vec<DMatrix<f64>>>, r: usize, c: usize| {
            (0..p)
                .map(|i| {
                    (0..p)
                        .map(|j| {
                            if i < self.pa && j < self.pa {
                                v[i][j].clone()
                            } else {
                                DMatrix::zeros(r, c)
                            }
                        })
                        .collect()
                })
                .collect()
        };
        d.a2 = pad(&self.a2, self.n, self.n);
        d.b2 = pad(&self.b2, self.n, self.m);
        d
    }
}

#[test]
fn gain_derivatives_match_central_differences() {
    let mut rng = SplitMix64::new(11);
    for (n, m, pa) in [(2, 1, 2), (3, 2, 3), (5, 2, 2)] {
        let fam = Family::new(&mut rng, n, m, pa);
        let p = fam.params();
        let mut z: Vec<f64> = (0..pa).map(|_| 0.5 * rng.unit()).collect();
        z.extend((0..n).map(|_| 1.0 + rng.uniform()));
        z.extend((0..m).map(|_| 0.5 + rng.uniform()));
        let l = fam.eval(&z);
        let (_, b) = fam.ab(&z);
        let r = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&z[pa + n..]));
        let g = gain_derivatives(&l, &b, &r, &fam.derivatives(&z), true).unwrap();
        let h = 1e-5;
        for a in 0..p {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[a] += h;
            zm[a] -= h;
            let fd = (fam.eval(&zp).k - fam.eval(&zm).k) / (2.0 * h);
            let err = (&fd - &g.dk[a]).amax() / (1.0 + g.dk[a].amax());
            assert!(err < 1e-6, "n {n}: dK/dz{a} off by {err:.2e}");
            // Second order: central differences of the analytic first derivatives.
            let (_, bp) = fam.ab(&zp);
            let (_, bm) = fam.ab(&zm);
            let rp = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&zp[pa + n..]));
            let rm = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&zm[pa + n..]));
            let gp =
                gain_derivatives(&fam.eval(&zp), &bp, &rp, &fam.derivatives(&zp), false).unwrap();
            let gm =
                gain_derivatives(&fam.eval(&zm), &bm, &rm, &fam.derivatives(&zm), false).unwrap();
            for c in 0..p {
                let fd2 = (&gp.dk[c] - &gm.dk[c]) / (2.0 * h);
                let err = (&fd2 - &g.d2k[a][c]).amax() / (1.0 + g.d2k[a][c].amax());
                assert!(err < 1e-4, "n {n}: d2K/dz{a}dz{c} off by {err:.2e}");
                assert!((&g.d2k[a][c] - &g.d2k[c][a]).amax() < 1e-12);
            }
        }
    }
}
