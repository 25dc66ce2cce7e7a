//! Optimization-layer benchmarks: `cargo bench --bench optim` (release profile).

#[path = "../tests/suite/support/hs.rs"]
mod hs;

use divan::{Bencher, black_box};
use nalgebra::DMatrix;
use reachsynth::optim::lqr::{ParameterDerivatives, care, gain_derivatives};
use reachsynth::optim::nlp::{NlpSettings, solve};
use reachsynth::optim::{AffineExpr, ConicProblem, ConicSettings};
use reachsynth::rng::SplitMix64;

fn main() {
    divan::main();
}

/// An LP of the GSC shape (5.12): 1,000 controller parameters p and 1,000 epigraph variables s,
/// minimising Σ s with ±(M p + c) ≤ s (the |·| rule (2.15)) and input constraints
/// |N p + d| ≤ 1 (two rows each): 2,000 variables, 4,000 constraints, 8 non-zeros per row
/// among the parameters of one time step (10) and the next (GSC couples steps within the
/// horizon; fully random sparsity would make the KKT factor dense, which GSC's is not).
fn gsc_shaped_lp() -> ConicProblem {
    let mut rng = SplitMix64::new(5);
    let (np, rows) = (1000, 1000);
    let mut lp = ConicProblem::new(0);
    let p = lp.add_var_block(np);
    let s = lp.add_var_block(rows);
    let row = |rng: &mut SplitMix64| {
        let mut e = AffineExpr::constant(rng.unit());
        // Parameters of one time step and the one before (the horizon couples neighbours).
        let block = rng.below(np / 10);
        for _ in 0..8 {
            let k = (block * 10 + rng.below(20)).min(np - 1);
            e = e.add_term(p.index(k), rng.unit());
        }
        e
    };
    for i in 0..rows {
        let e = row(&mut rng);
        lp.constrain_le(&e.minus(&s.expr(i)));
        lp.constrain_le(&e.scaled(-1.0).minus(&s.expr(i)));
        lp.add_cost(s.index(i), 1.0);
    }
    for _ in 0..rows {
        let e = row(&mut rng);
        lp.constrain_le(&e.plus(&AffineExpr::constant(-1.0)));
        lp.constrain_le(&e.scaled(-1.0).plus(&AffineExpr::constant(-1.0)));
    }
    lp
}

#[divan::bench(sample_count = 10)]
fn lp_gsc_shape_2000_vars_4000_constraints(bencher: Bencher) {
    let lp = gsc_shaped_lp();
    let settings = ConicSettings {
        tolerance: 1e-8,
        ..ConicSettings::default()
    };
    bencher.bench(|| black_box(&lp).solve(&settings).unwrap());
}

#[divan::bench(args = [false, true])]
fn nlp_hs100(bencher: Bencher, bfgs: bool) {
    let p = hs::hs100();
    let settings = NlpSettings {
        force_bfgs: bfgs,
        ..NlpSettings::default()
    };
    let z0 = [1.0, 2.0, 0.0, 4.0, 0.0, 1.0, 1.0];
    bencher.bench(|| solve(black_box(&p), &z0, &settings).unwrap());
}

fn random_system(n: usize, m: usize) -> [DMatrix<f64>; 4] {
    let mut rng = SplitMix64::new(n as u64);
    let a = DMatrix::from_fn(n, n, |_, _| rng.unit());
    let b = DMatrix::from_fn(n, m, |_, _| rng.unit());
    let q = DMatrix::identity(n, n);
    let r = DMatrix::identity(m, m);
    [a, b, q, r]
}

#[divan::bench(args = [4, 8, 16, 32])]
fn care_n(bencher: Bencher, n: usize) {
    let [a, b, q, r] = random_system(n, n.div_ceil(2));
    bencher.bench(|| care(black_box(&a), &b, &q, &r).unwrap());
}

/// K-Jacobian and K-Hessian for n = 8 with 20 parameters (12 acting on A and B, 8 on Q, R).
#[divan::bench(args = [false, true])]
fn gain_derivatives_n8_20_params(bencher: Bencher, second_order: bool) {
    let (n, m, p) = (8, 2, 20);
    let [a, b, q, r] = random_system(n, m);
    let l = care(&a, &b, &q, &r).unwrap();
    let mut rng = SplitMix64::new(9);
    let mut d = ParameterDerivatives::zeros(n, m, p);
    for k in 0..12 {
        d.a[k] = DMatrix::from_fn(n, n, |_, _| rng.unit());
        d.b[k] = DMatrix::from_fn(n, m, |_, _| rng.unit());
    }
    for k in 0..6 {
        d.q[12 + k][(k, k)] = 1.0;
    }
    for k in 0..2 {
        d.r[18 + k][(k, k)] = 1.0;
    }
    bencher.bench(|| gain_derivatives(black_box(&l), &b, &r, &d, second_order).unwrap());
}
