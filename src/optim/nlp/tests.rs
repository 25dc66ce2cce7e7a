use super::*;
use std::cell::{Cell, RefCell};

/// Test-only fault injection: `(solve count, radius) ↦ fail this QP`.
type QpFault = Box<dyn Fn(usize, f64) -> bool>;

thread_local! {
    static QP_FAULT: RefCell<Option<QpFault>> = RefCell::new(None);
    static QP_SOLVES: Cell<usize> = const { Cell::new(0) };
}

pub(super) fn qp_fault(radius: f64) -> bool {
    let k = QP_SOLVES.with(|c| {
        let k = c.get();
        c.set(k + 1);
        k
    });
    QP_FAULT.with(|f| f.borrow().as_ref().is_some_and(|f| f(k, radius)))
}

fn with_qp_fault<T>(fault: impl Fn(usize, f64) -> bool + 'static, run: impl FnOnce() -> T) -> T {
    QP_SOLVES.with(|c| c.set(0));
    QP_FAULT.with(|f| *f.borrow_mut() = Some(Box::new(fault)));
    let out = run();
    QP_FAULT.with(|f| *f.borrow_mut() = None);
    out
}

/// `min (z₀ − 3)² + (z₁ + 1)²` s.t. `z₀ + z₁ ≤ 1`: optimum (2.5, −1.5), f* = 0.5.
struct SmallQp;

impl NlpProblem for SmallQp {
    fn num_vars(&self) -> usize {
        2
    }
    fn num_ineq(&self) -> usize {
        1
    }
    fn num_eq(&self) -> usize {
        0
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![f64::NEG_INFINITY; 2], vec![f64::INFINITY; 2])
    }
    fn objective(&self, z: &[f64]) -> Result<f64, String> {
        Ok((z[0] - 3.0).powi(2) + (z[1] + 1.0).powi(2))
    }
    fn gradient(&self, z: &[f64]) -> Result<Vec<f64>, String> {
        Ok(vec![2.0 * (z[0] - 3.0), 2.0 * (z[1] + 1.0)])
    }
    fn constraints(&self, z: &[f64]) -> Result<(Vec<f64>, Vec<f64>), String> {
        Ok((vec![z[0] + z[1] - 1.0], vec![]))
    }
    fn jacobians(&self, _z: &[f64]) -> Result<(Triplets, Triplets), String> {
        Ok((vec![(0, 0, 1.0), (0, 1, 1.0)], vec![]))
    }
    fn hessian(
        &self,
        _z: &[f64],
        sigma: f64,
        _lambda: &[f64],
        _mu: &[f64],
    ) -> Option<Result<Triplets, String>> {
        Some(Ok(vec![(0, 0, 2.0 * sigma), (1, 1, 2.0 * sigma)]))
    }
}

/// Errors reach people (job errors, CLI messages): residuals are numbers with names, not
/// Rust debug output.
#[test]
fn errors_print_kkt_residuals_in_words() {
    let kkt = KktResiduals {
        stationarity: 1.5e-3,
        feasibility: 2e-9,
        complementarity: 0.0,
    };
    let e = NlpError::IterationLimit {
        iterations: 200,
        z: vec![],
        kkt,
    };
    assert_eq!(
        e.to_string(),
        "iteration limit after 200 iterations (KKT residuals: stationarity 1.50e-3, \
         feasibility 2.00e-9, complementarity 0.00e0)"
    );
    let e = NlpError::Stalled {
        iterations: 3,
        z: vec![],
        kkt,
    };
    assert!(!e.to_string().contains('{'), "{e}");
}

#[test]
fn a_failed_qp_shrinks_the_radius_and_the_solve_recovers() {
    // Every QP with a radius above 0.3 fails: from the default radius 1 two failures
    // (1 → 0.25) and then the solve must still reach the optimum.
    let settings = NlpSettings::default();
    let sol = with_qp_fault(|_, r| r > 0.3, || solve(&SmallQp, &[10.0, 10.0], &settings))
        .expect("recovers after the failures");
    assert!(
        (sol.z[0] - 2.5).abs() < 1e-7 && (sol.z[1] + 1.5).abs() < 1e-7,
        "{:?}",
        sol.z
    );
    assert!((sol.objective - 0.5).abs() < 1e-7);
    // Without faults the same optimum.
    let clean = solve(&SmallQp, &[10.0, 10.0], &settings).unwrap();
    assert!((clean.z[0] - sol.z[0]).abs() < 1e-7 && (clean.z[1] - sol.z[1]).abs() < 1e-7);
}

#[test]
fn the_penalty_stays_when_the_trust_region_binds() {
    // From (100, 100) the linearized z₀ + z₁ ≤ 1 needs a step of 199 against a radius of 1:
    // the elastic variable stays active at every ν, so the old rule re-solved the first QP
    // at ν = 10, 100, …, 10¹⁰ (10 solves). Now: ν and 10ν, then the radius governs.
    let radii = std::rc::Rc::new(RefCell::new(Vec::new()));
    let seen = radii.clone();
    let sol = with_qp_fault(
        move |_, r| {
            seen.borrow_mut().push(r);
            false
        },
        || solve(&SmallQp, &[100.0, 100.0], &NlpSettings::default()),
    )
    .expect("converges");
    assert!(
        (sol.z[0] - 2.5).abs() < 1e-7 && (sol.z[1] + 1.5).abs() < 1e-7,
        "{:?}",
        sol.z
    );
    let first = radii.borrow().iter().filter(|&&r| r == 1.0).count();
    assert!(
        (2..=3).contains(&first),
        "{first} QP solves at the first radius"
    );
}

#[test]
fn persistent_qp_failures_return_the_last_accepted_iterate() {
    let settings = NlpSettings::default();
    let start = [10.0, 10.0];
    // All QPs fail: the start comes back, after MAX_QP_FAILURES attempts.
    let err = with_qp_fault(|_, _| true, || solve(&SmallQp, &start, &settings)).unwrap_err();
    match err {
        NlpError::Qp { iterations, z, .. } => {
            assert_eq!(z, start.to_vec());
            assert_eq!(iterations, MAX_QP_FAILURES - 1);
        }
        e => panic!("expected a QP error, got {e:?}"),
    }
    // Failures from the fourth QP on (the first steps are solved): the iterate
    // returned is past the start and its merit below the start's.
    let err = with_qp_fault(|k, _| k >= 3, || solve(&SmallQp, &start, &settings)).unwrap_err();
    let NlpError::Qp { z, .. } = err else {
        panic!("expected a QP error, got {err:?}");
    };
    assert_ne!(z, start.to_vec());
    let merit = |z: &[f64]| SmallQp.objective(z).unwrap() + 10.0 * (z[0] + z[1] - 1.0).max(0.0);
    assert!(merit(&z) < merit(&start), "{z:?}");
}

/// `convexify` of a dense symmetric matrix through its upper-triangle triplets.
fn convexify_dense(b: &DMatrix<f64>, floor: f64) -> DMatrix<f64> {
    let n = b.nrows();
    let t: Triplets = (0..n)
        .flat_map(|i| (i..n).map(move |j| (i, j)))
        .filter(|&(i, j)| b[(i, j)] != 0.0)
        .map(|(i, j)| (i, j, b[(i, j)]))
        .collect();
    convexify(n, &t, floor).expect("valid triplets").to_dense()
}

#[test]
fn curvature_agrees_with_the_dense_matrix_of_its_triplets() {
    // Duplicates summed, (i, j) and (j, i) both counted, untouched variables get the floor.
    let t: Triplets = vec![
        (0, 0, 2.0),
        (3, 0, 0.5),
        (0, 3, 0.25),
        (3, 3, 1.0),
        (3, 3, 1.5),
        (1, 1, 0.0),
    ];
    let c = convexify(5, &t, 1e-3).unwrap();
    assert_eq!(c.active, vec![0, 3]);
    let dense = dense_symmetric(5, &t).unwrap();
    let mut expected = dense.clone();
    let top = dense.clone().symmetric_eigen().eigenvalues.amax();
    for i in [1, 2, 4] {
        expected[(i, i)] = 1e-3 * top;
    }
    assert!((c.to_dense() - &expected).amax() < 1e-15);
    let d = [0.3, -1.0, 2.0, 0.7, -0.4];
    let dv = DVector::from_column_slice(&d);
    let quad = (dv.transpose() * &expected * &dv)[0];
    assert!((c.quadratic_form(&d) - quad).abs() < 1e-14);
    assert!(convexify(5, &vec![(5, 0, 1.0)], 1e-3).is_err());
    assert!(convexify(5, &vec![(0, 0, f64::NAN)], 1e-3).is_err());
}

#[test]
fn convexify_lifts_negative_eigenvalues_only() {
    let convexify = convexify_dense;
    let b = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -2.0]);
    let c = convexify(&b, 1e-3);
    let e = c.symmetric_eigen().eigenvalues;
    let mut v: Vec<f64> = e.iter().cloned().collect();
    v.sort_by(f64::total_cmp);
    assert!((v[0] - 2e-3).abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12);
    let pd = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 2.0]);
    assert_eq!(convexify(&pd, 1e-3), pd);
    // An uncoupled zero row gets the floor; the coupled block is lifted as a whole.
    let z = DMatrix::from_row_slice(3, 3, &[-1.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.5, 0.0, 2.0]);
    let c = convexify(&z, 1e-3);
    let mut v: Vec<f64> = c
        .clone()
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .cloned()
        .collect();
    v.sort_by(f64::total_cmp);
    let top = 0.5 + (1.5f64.powi(2) + 0.25).sqrt();
    assert!((v[2] - top).abs() < 1e-12, "{v:?}");
    assert!((v[0] - 1e-3 * top).abs() < 1e-12 && (v[1] - 1e-3 * top).abs() < 1e-12);
    assert_eq!(c[(1, 0)], 0.0);
}

#[test]
fn damped_bfgs_satisfies_the_secant_condition_when_curvature_is_positive() {
    let mut b = DMatrix::<f64>::identity(2, 2);
    let s = DVector::from_vec(vec![1.0, 0.5]);
    let y = DVector::from_vec(vec![2.0, 0.3]);
    damped_bfgs_update(&mut b, &s, &y);
    assert!((&b * &s - &y).amax() < 1e-12);
    assert!(b.clone().cholesky().is_some());
}
