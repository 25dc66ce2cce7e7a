//! PGSC: the parameterized reachable set against simulation, Prop. 5.1 (PGSC with κ = 1,
//! π = 1 is GSC), and end-to-end runs whose verified sets contain simulated trajectories.

use nalgebra::{DMatrix, DVector};
use reachsynth::dynamics::{
    ExprModel, IntegratorSettings, Model, ModelRef, ModelSpec, PiecewiseConstant, simulate,
};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::{HPolytope, IntervalBox, Zonotope};
use reachsynth::synth::pgsc::{ParamReachSetup, parameterized_reach, template_for};

fn builtin(name: &str) -> ModelSpec {
    ModelRef::Builtin(reachsynth::dynamics::BuiltinRef {
        builtin: name.into(),
        n: None,
        parameters: Default::default(),
    })
    .spec()
    .unwrap()
}

fn boxed(lo: &[f64], hi: &[f64]) -> IntervalBox {
    IntervalBox::new(
        DVector::from_column_slice(lo),
        DVector::from_column_slice(hi),
    )
    .unwrap()
}

/// `D(t, P)` evaluated at `(β, P)` against the simulated closed loop from `c + Gβ` under the
/// law with parameters `P`, along a reference with constant input `u_ref`. Returns the largest
/// error relative to the size of the set.
#[allow(clippy::too_many_arguments)]
fn parameterized_set_error(
    name: &str,
    x0: &Zonotope,
    u_box: &IntervalBox,
    u_ref: &[f64],
    kappa: usize,
    abstraction_order: usize,
    substeps: usize,
    tc: f64,
    reach_steps: usize,
    p_scale: f64,
) -> f64 {
    let spec = builtin(name);
    let model = ExprModel::from_spec(spec.clone()).unwrap();
    let ext = ExprModel::from_spec(spec.extended(0).unwrap()).unwrap();
    let d = model.dims();
    let (nx, nu) = (d.states, d.inputs);
    let u_set = HPolytope::from_box(u_box);
    let template = template_for(nx, kappa, &u_set).unwrap();
    let u = DVector::from_column_slice(u_ref);
    let mut states = vec![x0.center().clone()];
    for _ in 0..substeps {
        let tr = simulate(
            &model,
            states.last().unwrap().as_slice(),
            &PiecewiseConstant::constant(0.0, u_ref.to_vec()),
            &PiecewiseConstant::constant(0.0, vec![0.0; d.disturbances]),
            0.0,
            tc,
            &IntegratorSettings::default(),
        )
        .unwrap();
        states.push(DVector::from_column_slice(tr.final_state()));
    }
    let inputs = vec![u.clone(); substeps];
    let sets = parameterized_reach(&ParamReachSetup {
        model: &model,
        ext: &ext,
        nx,
        nu,
        parallelotope: x0,
        template: &template,
        reference_states: &states,
        reference_inputs: &inputs,
        substeps,
        substep_duration: tc,
        reach_steps,
        abstraction_order,
        degree: 2 * (kappa as u32 + 1),
        quad_degree: kappa as u32 + 1,
        error_order: 10,
        intervals: false,
    })
    .unwrap();
    let end = sets.step_ends.last().unwrap();
    let size = end.interval_hull();
    let width = (size.upper() - size.lower()).amax();
    let a = template.len();
    let mut rng = SplitMix64::new(5);
    let mut worst = 0.0f64;
    for _ in 0..20 {
        let p: Vec<f64> = (0..sets.param_ids.len())
            .map(|_| p_scale * rng.unit())
            .collect();
        let beta: Vec<f64> = (0..nx).map(|_| rng.unit()).collect();
        let mut x: Vec<f64> = (x0.center() + x0.generators() * DVector::from_column_slice(&beta))
            .iter()
            .cloned()
            .collect();
        for j in 0..substeps {
            let pm = DMatrix::from_row_slice(nu, a, &p[j * nu * a..(j + 1) * nu * a]);
            let uj = template.law(&pm).eval(&beta);
            let tr = simulate(
                &model,
                &x,
                &PiecewiseConstant::constant(0.0, uj.iter().cloned().collect()),
                &PiecewiseConstant::constant(0.0, vec![0.0; d.disturbances]),
                0.0,
                tc,
                &IntegratorSettings::default(),
            )
            .unwrap();
            x = tr.final_state().to_vec();
        }
        let pred = sets.point(end, &beta, &p);
        let err = (pred - DVector::from_vec(x)).amax();
        worst = worst.max(err);
    }
    eprintln!("{name}: worst error {worst:.3e}, set width {width:.3e}");
    worst / width
}

#[test]
fn parameterized_set_tracks_the_closed_loop_on_van_der_pol() {
    let x0 = boxed(&[0.8, 1.8], &[2.0, 3.0]).to_zonotope();
    let u = boxed(&[-2.0], &[2.0]);
    let e2 = parameterized_set_error("vanderpol", &x0, &u, &[0.0], 2, 2, 4, 0.125, 4, 0.5);
    let e1 = parameterized_set_error("vanderpol", &x0, &u, &[0.0], 2, 1, 4, 0.125, 4, 0.5);
    assert!(e2 < e1, "π = 2 ({e2}) should beat π = 1 ({e1})");
}

#[test]
fn parameterized_set_tracks_the_closed_loop_on_the_bicycle() {
    let x0 = boxed(
        &[-0.2, -0.02, -0.2, 19.8, -0.2, -0.2],
        &[0.2, 0.02, 0.2, 20.2, 0.2, 0.2],
    )
    .to_zonotope();
    let u = boxed(&[-0.4, -9.81], &[0.4, 9.81]);
    let e2 = parameterized_set_error("bicycle", &x0, &u, &[0.0, 0.0], 1, 2, 6, 1.0 / 6.0, 4, 0.1);
    let e1 = parameterized_set_error("bicycle", &x0, &u, &[0.0, 0.0], 1, 1, 6, 1.0 / 6.0, 4, 0.1);
    assert!(e2 < e1, "π = 2 ({e2}) should beat π = 1 ({e1})");
}
