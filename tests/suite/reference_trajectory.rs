//! Reference trajectories (thesis (5.2)) by multiple shooting.

use nalgebra::{DMatrix, DVector};
use reachsynth::dynamics::{IntegratorSettings, Model, ModelRef, PiecewiseConstant, simulate};
use reachsynth::optim::NlpSettings;
use reachsynth::sets::HPolytope;
use reachsynth::synth::{ReferenceProblem, reference_trajectory};

fn model(name: &str) -> Box<dyn Model> {
    let r: ModelRef = serde_json::from_str(&format!("\"{name}\"")).unwrap();
    Box::new(r.compile().unwrap())
}

fn v(x: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(x)
}

#[test]
fn kinematic_car_finds_the_nominal_turn() {
    // From (v, ψ, sx, sy) = (20, 0, 0, 0), the input (a, ω) = (0, 0.2) for 1 s ends at
    // (20, 0.2, 20 sin 0.2 / 0.2, 20 (1 − cos 0.2) / 0.2) = (20, 0.2, 19.8669, 1.9933).
    let m = model("kinematic_car");
    let target = v(&[
        20.0,
        0.2,
        20.0 * 0.2f64.sin() / 0.2,
        20.0 * (1.0 - 0.2f64.cos()) / 0.2,
    ]);
    let p = ReferenceProblem {
        x0: v(&[20.0, 0.0, 0.0, 0.0]),
        target: target.clone(),
        horizon: 1.0,
        intervals: 4,
        input_box: Some((v(&[-9.81, -0.4]), v(&[9.81, 0.4]))),
        input_polytope: None,
        state_constraints: None,
        checkpoints: 0,
        q: DMatrix::identity(4, 4) * 1e3,
        r: DMatrix::identity(2, 2) * 1e-3,
        initial_inputs: None,
    };
    let r = reference_trajectory(m.as_ref(), &p, &NlpSettings::default()).unwrap();
    eprintln!(
        "car: {} iterations, cost {:e}, final error {:e}, inputs {:?}",
        r.nlp_iterations,
        r.cost,
        r.final_error,
        r.inputs.iter().map(|u| (u[0], u[1])).collect::<Vec<_>>()
    );
    // The input weight costs a little accuracy (measured 8e-7).
    assert!(r.final_error < 1e-4, "final error {}", r.final_error);
    for u in &r.inputs {
        assert!(u[0].abs() < 1e-3 && (u[1] - 0.2).abs() < 1e-3, "u = {u}");
    }
    assert!(r.max_defect < 1e-8);
    assert_eq!(r.states.len(), 5);
    assert_eq!(r.times, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
}

#[test]
fn van_der_pol_reaches_the_thesis_target_within_the_input_bounds() {
    // Tab. 5.2: x0 = centre of X(0) = (1.4, 2.4), xf = (1.93, −0.47), tf = 1, U = [−2, 2],
    // ms·mc = 2·4 intervals.
    let m = model("vanderpol");
    let p = ReferenceProblem {
        x0: v(&[1.4, 2.4]),
        target: v(&[1.93, -0.47]),
        horizon: 1.0,
        intervals: 8,
        input_box: Some((v(&[-2.0]), v(&[2.0]))),
        input_polytope: None,
        state_constraints: None,
        checkpoints: 0,
        q: DMatrix::identity(2, 2) * 100.0,
        r: DMatrix::identity(1, 1) * 0.01,
        initial_inputs: None,
    };
    let r = reference_trajectory(m.as_ref(), &p, &NlpSettings::default()).unwrap();
    assert!(r.final_error < 0.02, "final error {}", r.final_error);
    for u in &r.inputs {
        assert!(u[0].abs() <= 2.0 + 1e-12, "u = {u}");
    }
    // The returned states are the DOPRI5 simulation under the returned inputs.
    let signal = PiecewiseConstant {
        times: r.times[..8].to_vec(),
        values: r.inputs.iter().map(|u| vec![u[0]]).collect(),
    };
    let tr = simulate(
        m.as_ref(),
        &[1.4, 2.4],
        &signal,
        &PiecewiseConstant::constant(0.0, vec![0.0]),
        0.0,
        1.0,
        &IntegratorSettings::default(),
    )
    .unwrap();
    assert!((v(tr.final_state()) - &r.states[8]).amax() < 1e-12);
}

#[test]
fn state_constraint_that_the_unconstrained_optimum_violates_holds_along_the_trajectory() {
    // Double integrator from rest at 0 to rest at 1 in 2 s with little input weight: the
    // unconstrained optimum peaks near |v| = 0.75; with X = {v ≤ 0.6} the constraint is active.
    let m = model("double_integrator");
    let d = m.dims();
    assert_eq!((d.states, d.inputs), (2, 1));
    let base = ReferenceProblem {
        x0: v(&[0.0, 0.0]),
        target: v(&[1.0, 0.0]),
        horizon: 2.0,
        intervals: 10,
        input_box: Some((v(&[-5.0]), v(&[5.0]))),
        input_polytope: None,
        state_constraints: None,
        checkpoints: 3,
        q: DMatrix::identity(2, 2) * 1e4,
        r: DMatrix::identity(1, 1) * 1e-2,
        initial_inputs: None,
    };
    let peak = |r: &reachsynth::synth::ReferenceTrajectory| {
        let signal = PiecewiseConstant {
            times: r.times[..10].to_vec(),
            values: r.inputs.iter().map(|u| vec![u[0]]).collect(),
        };
        let tr = simulate(
            m.as_ref(),
            &[0.0, 0.0],
            &signal,
            &PiecewiseConstant::constant(0.0, vec![0.0; d.disturbances]),
            0.0,
            2.0,
            &IntegratorSettings::default(),
        )
        .unwrap();
        (0..=400)
            .map(|k| tr.at(2.0 * k as f64 / 400.0)[1])
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let free = reference_trajectory(m.as_ref(), &base, &NlpSettings::default()).unwrap();
    assert!(peak(&free) > 0.7, "unconstrained peak {}", peak(&free));
    let constrained = ReferenceProblem {
        state_constraints: Some(HPolytope::from_rows(1, 2, &[0.0, 1.0], &[0.6]).unwrap()),
        ..base
    };
    let r = reference_trajectory(m.as_ref(), &constrained, &NlpSettings::default()).unwrap();
    // Velocity is piecewise linear in t, so its maximum is at a node: the check is exact.
    assert!(peak(&r) <= 0.6 + 1e-7, "constrained peak {}", peak(&r));
    assert!(r.final_error < 0.02, "final error {}", r.final_error);
}

#[test]
fn invalid_problems_are_rejected() {
    let m = model("vanderpol");
    let p = ReferenceProblem {
        x0: v(&[1.4]),
        target: v(&[1.93, -0.47]),
        horizon: 1.0,
        intervals: 8,
        input_box: None,
        input_polytope: None,
        state_constraints: None,
        checkpoints: 0,
        q: DMatrix::identity(2, 2),
        r: DMatrix::identity(1, 1),
        initial_inputs: None,
    };
    assert!(reference_trajectory(m.as_ref(), &p, &NlpSettings::default()).is_err());
    let p2 = ReferenceProblem {
        x0: v(&[1.4, 2.4]),
        intervals: 0,
        ..p
    };
    assert!(reference_trajectory(m.as_ref(), &p2, &NlpSettings::default()).is_err());
}
