//! The integrator against closed-form solutions, and the random simulation helpers.

use nalgebra::{DMatrix, DVector};
use reachsynth::dynamics::{
    ExprModel, IntegratorSettings, Model, ModelRef, PiecewiseConstant, random_piecewise_constant,
    simulate, uniform_grid,
};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::{Set, Zonotope};

fn none() -> PiecewiseConstant {
    PiecewiseConstant::constant(0.0, vec![])
}

/// x(t) = e^{At} x0 + ∫ e^{A(t−s)} B u ds for a constant u, via the augmented exponential.
fn lti_step(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    x0: &DVector<f64>,
    u: &DVector<f64>,
    t: f64,
) -> DVector<f64> {
    let n = a.nrows();
    let mut m = DMatrix::zeros(n + 1, n + 1);
    m.view_mut((0, 0), (n, n)).copy_from(&(a * t));
    m.view_mut((0, n), (n, 1)).copy_from(&(b * u * t));
    let e = m.exp();
    e.view((0, 0), (n, n)) * x0 + e.view((0, n), (n, 1)).column(0)
}

#[test]
fn linear_system_with_switching_input_matches_matrix_exponential() {
    // A damped oscillator with a piecewise-constant input that switches 5 times.
    let m = ExprModel::from_json(
        r#"{"states":["x1","x2"],"inputs":["u"],"dynamics":["x2","-4*x1 - 0.3*x2 + u"]}"#,
    )
    .unwrap();
    let lin = m.linear_form().unwrap();
    let times = uniform_grid(0.0, 3.0, 6);
    let values: Vec<Vec<f64>> = (0..6).map(|k| vec![(k as f64 - 2.5) * 0.7]).collect();
    let u = PiecewiseConstant {
        times: times.clone(),
        values: values.clone(),
    };
    let x0 = [0.3, -1.2];
    let tr = simulate(
        &m,
        &x0,
        &u,
        &none(),
        0.0,
        3.0,
        &IntegratorSettings::default(),
    )
    .unwrap();
    let mut x = DVector::from_column_slice(&x0);
    for k in 0..6 {
        x = lti_step(
            &lin.a,
            &lin.b,
            &x,
            &DVector::from_column_slice(&values[k]),
            0.5,
        );
        // Step points land exactly on the switching instants.
        assert!(
            tr.t.iter()
                .any(|&t| (t - times[k] - 0.5).abs() < 1e-12 || k == 5)
        );
        let xs = tr.at(times[k] + 0.5);
        assert!(
            (xs[0] - x[0]).abs() < 1e-9 && (xs[1] - x[1]).abs() < 1e-9,
            "piece {k}: {xs:?} vs {x}"
        );
    }
    let xf = tr.final_state();
    assert!((xf[0] - x[0]).abs() < 1e-9 && (xf[1] - x[1]).abs() < 1e-9);
}

#[test]
fn four_dimensional_lti_matches_matrix_exponential() {
    let mut rng = SplitMix64::new(8);
    let a = DMatrix::from_fn(4, 4, |i, j| if i == j { -0.5 } else { rng.unit() });
    let dyn_eq: Vec<String> = (0..4)
        .map(|i| {
            (0..4)
                .map(|j| format!("({})*x{}", a[(i, j)], j + 1))
                .collect::<Vec<_>>()
                .join(" + ")
        })
        .collect();
    let spec = serde_json::json!({"states": ["x1", "x2", "x3", "x4"], "dynamics": dyn_eq});
    let m = ExprModel::from_json(&spec.to_string()).unwrap();
    let x0 = DVector::from_column_slice(&[1.0, -2.0, 0.5, 3.0]);
    let tr = simulate(
        &m,
        x0.as_slice(),
        &none(),
        &none(),
        0.0,
        2.0,
        &IntegratorSettings::default(),
    )
    .unwrap();
    let exact = (a * 2.0).exp() * &x0;
    for i in 0..4 {
        assert!(
            (tr.final_state()[i] - exact[i]).abs() < 1e-9 * (1.0 + exact[i].abs()),
            "{i}"
        );
    }
}

#[test]
fn van_der_pol_limit_cycle_period() {
    // μ = 1: period of the limit cycle T = 6.663286859... (classical value).
    let m = ModelRef::Name("vanderpol".into()).compile().unwrap();
    let u = PiecewiseConstant::constant(0.0, vec![0.0]);
    let w = PiecewiseConstant::constant(0.0, vec![0.0]);
    let tr = simulate(
        &m,
        &[2.0, 0.0],
        &u,
        &w,
        0.0,
        60.0,
        &IntegratorSettings::default(),
    )
    .unwrap();
    // Upward zero crossings of x2 after the transient, located with the dense output.
    let mut crossings = Vec::new();
    let mut t = 20.0;
    let dt = 1e-3;
    let mut prev = tr.at(t)[1];
    while t < 60.0 - dt {
        let next = tr.at(t + dt)[1];
        if prev < 0.0 && next >= 0.0 {
            let (mut lo, mut hi) = (t, t + dt);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if tr.at(mid)[1] < 0.0 {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            crossings.push(0.5 * (lo + hi));
        }
        prev = next;
        t += dt;
    }
    assert!(crossings.len() >= 4);
    for w in crossings.windows(2) {
        assert!(
            (w[1] - w[0] - 6.663286859).abs() < 1e-6,
            "period {}",
            w[1] - w[0]
        );
    }
}

#[test]
fn pendulum_energy_is_conserved() {
    let m = ExprModel::from_json(
        r#"{"states":["q","p"],"parameters":{"g":9.81},"dynamics":["p","-g*sin(q)"]}"#,
    )
    .unwrap();
    let tr = simulate(
        &m,
        &[2.5, 0.0],
        &none(),
        &none(),
        0.0,
        30.0,
        &IntegratorSettings::default(),
    )
    .unwrap();
    let energy = |x: &[f64]| 0.5 * x[1] * x[1] - 9.81 * x[0].cos();
    let e0 = energy(&[2.5, 0.0]);
    for x in &tr.x {
        assert!(
            (energy(x) - e0).abs() < 1e-7,
            "energy drift {}",
            energy(x) - e0
        );
    }
}

#[test]
fn random_signals_and_initial_states() {
    let mut rng = SplitMix64::new(4);
    let w_set = Set::from_json(r#"{"type":"interval","lower":[-0.1],"upper":[0.1]}"#).unwrap();
    let sig = random_piecewise_constant(&w_set, 0.0, 1.0, 10, 0.5, &mut rng).unwrap();
    sig.validate("w", 1).unwrap();
    assert_eq!(sig.times.len(), 11);
    assert!(sig.values.iter().all(|v| v[0].abs() <= 0.1));
    assert!(
        sig.values.iter().filter(|v| v[0].abs() == 0.1).count() >= 4,
        "extreme values included"
    );
    let x0 = Set::Zonotope(Zonotope::from_rows(&[1.4, 2.4], 2, 2, &[0.6, 0.0, 0.0, 0.6]).unwrap());
    let pts = x0.sample(&mut rng, 100, 0.3).unwrap();
    assert_eq!(pts.len(), 100);
    let corners = pts
        .iter()
        .filter(|p| (p[0] - 1.4).abs() > 0.5999 && (p[1] - 2.4).abs() > 0.5999)
        .count();
    assert!(corners >= 30, "vertex share: {corners}");
    // Van der Pol from those states under random disturbances stays finite and is reproducible.
    let m = ModelRef::Name("vanderpol".into()).compile().unwrap();
    let u = PiecewiseConstant::constant(0.0, vec![0.5]);
    let a = simulate(
        &m,
        pts[0].as_slice(),
        &u,
        &sig,
        0.0,
        1.0,
        &IntegratorSettings::default(),
    )
    .unwrap();
    let b = simulate(
        &m,
        pts[0].as_slice(),
        &u,
        &sig,
        0.0,
        1.0,
        &IntegratorSettings::default(),
    )
    .unwrap();
    assert_eq!(a.final_state(), b.final_state());
    let _ = m.dims();
}

#[test]
fn invalid_requests_are_errors_not_panics() {
    let m = ModelRef::Name("vanderpol".into()).compile().unwrap();
    let u = PiecewiseConstant::constant(0.0, vec![0.0]);
    let w = PiecewiseConstant::constant(0.0, vec![0.0]);
    let s = IntegratorSettings::default();
    assert!(simulate(&m, &[1.0], &u, &w, 0.0, 1.0, &s).is_err());
    assert!(simulate(&m, &[1.0, f64::NAN], &u, &w, 0.0, 1.0, &s).is_err());
    assert!(simulate(&m, &[1.0, 0.0], &u, &w, 1.0, 0.0, &s).is_err());
    let bad_w = PiecewiseConstant {
        times: vec![0.0, 0.0],
        values: vec![vec![0.0], vec![1.0]],
    };
    assert!(simulate(&m, &[1.0, 0.0], &u, &bad_w, 0.0, 1.0, &s).is_err());
    // A model leaving its domain reports where.
    let tank = ModelRef::Name("tanks".into()).compile().unwrap();
    let e = simulate(
        &tank,
        &[0.01, 0.0],
        &PiecewiseConstant::constant(0.0, vec![0.0]),
        &w,
        0.0,
        100.0,
        &s,
    )
    .unwrap_err();
    assert!(e.to_string().contains("sqrt"), "{e}");
}

/// A model supplied directly in Rust through the `Model` trait runs through the same simulator.
struct RustVanDerPol;

impl Model for RustVanDerPol {
    fn dims(&self) -> reachsynth::dynamics::Dims {
        reachsynth::dynamics::Dims {
            states: 2,
            inputs: 1,
            disturbances: 1,
        }
    }
    fn f(
        &self,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut [f64],
    ) -> Result<(), reachsynth::dynamics::EvalError> {
        out[0] = x[1];
        out[1] = (1.0 - x[0] * x[0]) * x[1] - x[0] + u[0] + w[0];
        Ok(())
    }
    fn jacobian(&self, z: &[f64]) -> Result<DMatrix<f64>, reachsynth::dynamics::EvalError> {
        Ok(DMatrix::from_row_slice(
            2,
            4,
            &[
                0.0,
                1.0,
                0.0,
                0.0,
                -2.0 * z[0] * z[1] - 1.0,
                1.0 - z[0] * z[0],
                1.0,
                1.0,
            ],
        ))
    }
    fn hessians(&self, _z: &[f64]) -> Result<Vec<DMatrix<f64>>, reachsynth::dynamics::EvalError> {
        unimplemented!("not needed by the simulator")
    }
    fn third_order(
        &self,
        _z: &[f64],
    ) -> Result<Vec<reachsynth::dynamics::ThirdOrder<f64>>, reachsynth::dynamics::EvalError> {
        unimplemented!("not needed by the simulator")
    }
    fn f_interval(
        &self,
        _z: &[reachsynth::sets::Interval],
    ) -> Result<Vec<reachsynth::sets::Interval>, reachsynth::dynamics::EvalError> {
        unimplemented!("not needed by the simulator")
    }
    fn jacobian_interval(
        &self,
        _z: &[reachsynth::sets::Interval],
    ) -> Result<reachsynth::sets::IntervalMatrix, reachsynth::dynamics::EvalError> {
        unimplemented!("not needed by the simulator")
    }
    fn hessians_interval(
        &self,
        _z: &[reachsynth::sets::Interval],
    ) -> Result<Vec<reachsynth::sets::IntervalMatrix>, reachsynth::dynamics::EvalError> {
        unimplemented!("not needed by the simulator")
    }
    fn third_order_interval(
        &self,
        _z: &[reachsynth::sets::Interval],
    ) -> Result<
        Vec<reachsynth::dynamics::ThirdOrder<reachsynth::sets::Interval>>,
        reachsynth::dynamics::EvalError,
    > {
        unimplemented!("not needed by the simulator")
    }
}

#[test]
fn rust_models_and_expression_models_agree() {
    let expr = ModelRef::Name("vanderpol".into()).compile().unwrap();
    let u = PiecewiseConstant {
        times: vec![0.0, 0.5],
        values: vec![vec![1.0], vec![-1.0]],
    };
    let w = PiecewiseConstant::constant(0.0, vec![0.05]);
    let s = IntegratorSettings::default();
    let a = simulate(&expr, &[1.4, 2.4], &u, &w, 0.0, 1.0, &s).unwrap();
    let b = simulate(&RustVanDerPol, &[1.4, 2.4], &u, &w, 0.0, 1.0, &s).unwrap();
    assert_eq!(a.t, b.t);
    for (p, q) in a.final_state().iter().zip(b.final_state()) {
        assert!((p - q).abs() < 1e-14);
    }
    let z = [0.3, -0.7, 0.2, 0.1];
    assert!((expr.jacobian(&z).unwrap() - RustVanDerPol.jacobian(&z).unwrap()).amax() < 1e-15);
}
