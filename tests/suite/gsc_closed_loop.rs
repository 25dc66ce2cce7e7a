//! GSC end to end on small problems: the verified closed-loop sets contain simulated
//! closed-loop trajectories (vertices and random initial states, extreme disturbances), and
//! every applied input lies in U.

use nalgebra::{DMatrix, DVector};
use reachsynth::dynamics::{
    IntegratorSettings, ModelRef, PiecewiseConstant, random_piecewise_constant, simulate,
};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::{HPolytope, IntervalBox, Set, Zonotope};
use reachsynth::synth::{
    ClosedLoopMethod, CommonOptions, ControlProblem, GeneratorSpaceResult, PgscOptions, gsc, pgsc,
};

fn builtin(name: &str) -> reachsynth::dynamics::ModelSpec {
    ModelRef::Name(name.into()).spec().unwrap()
}

/// The double integrator from the box ±0.1 to (1, 0) in 2 s, |u| ≤ 2, |w| ≤ 0.01.
fn double_integrator_problem() -> ControlProblem {
    ControlProblem {
        model: builtin("double_integrator"),
        initial_set: boxed(&[-0.1, -0.1], &[0.1, 0.1]).to_zonotope(),
        input_set: HPolytope::from_box(&boxed(&[-2.0], &[2.0])),
        disturbance_set: Some(boxed(&[-0.01, -0.01], &[0.01, 0.01]).to_zonotope()),
        target: DVector::from_vec(vec![1.0, 0.0]),
        time_horizon: 2.0,
        steps: 2,
        substeps: 4,
    }
}

fn boxed(lo: &[f64], hi: &[f64]) -> IntervalBox {
    IntervalBox::new(
        DVector::from_column_slice(lo),
        DVector::from_column_slice(hi),
    )
    .unwrap()
}

/// Simulates the closed loop from `runs` initial states and checks containment and inputs.
fn check_by_simulation(p: &ControlProblem, r: &GeneratorSpaceResult, runs: usize, seed: u64) {
    let model = ModelRef::Spec(p.model.clone()).compile().unwrap();
    let mut rng = SplitMix64::new(seed);
    let x0s = Set::Zonotope(p.initial_set.clone())
        .sample(&mut rng, runs, 0.4)
        .unwrap();
    let ts = p.time_horizon / p.steps as f64;
    let tc = ts / p.substeps as f64;
    let w_set = p.disturbance_set.clone().map(Set::Zonotope);
    for (run, x0) in x0s.iter().enumerate() {
        let mut x = x0.clone();
        for i in 0..p.steps {
            let t0 = i as f64 * ts;
            let us: Vec<DVector<f64>> = (0..p.substeps)
                .map(|j| r.control(i, j, &x).unwrap())
                .collect();
            for u in &us {
                assert!(
                    p.input_set.max_violation(u).unwrap() <= 1e-9,
                    "run {run}: u = {u} outside U"
                );
            }
            let signal = PiecewiseConstant {
                times: (0..p.substeps).map(|j| t0 + j as f64 * tc).collect(),
                values: us.iter().map(|u| u.iter().cloned().collect()).collect(),
            };
            let w = match &w_set {
                Some(s) => {
                    random_piecewise_constant(s, t0, t0 + ts, 1 + run % 4, 0.7, &mut rng).unwrap()
                }
                None => PiecewiseConstant::constant(t0, vec![0.0; p.model.disturbances.len()]),
            };
            let tr = simulate(
                &model,
                x.as_slice(),
                &signal,
                &w,
                t0,
                t0 + ts,
                &IntegratorSettings::default(),
            )
            .unwrap();
            for k in 0..=40 {
                let t = t0 + ts * k as f64 / 40.0;
                let xt = DVector::from_vec(tr.at(t));
                // Box hull always; the exact zonotope LP on every 8th sample.
                let exact = k % 8 == run % 8;
                let inside = r
                    .time_interval_sets
                    .iter()
                    .filter(|(a, b, _)| *a <= t + 1e-12 && t <= *b + 1e-12)
                    .any(|(_, _, z)| {
                        z.interval_hull().contains_point_tol(&xt, 1e-9)
                            && (!exact || z.factor_norm_of(&xt).unwrap() <= 1.0 + 1e-7)
                    });
                assert!(
                    inside,
                    "run {run}: x({t}) = {xt} outside the closed-loop set"
                );
            }
            x = DVector::from_column_slice(tr.final_state());
            assert!(
                r.step_end_sets[i].factor_norm_of(&x).unwrap() <= 1.0 + 1e-7,
                "run {run}: x({}) outside R",
                t0 + ts
            );
        }
    }
}

#[test]
fn double_integrator_with_disturbances() {
    let p = double_integrator_problem();
    let t = std::time::Instant::now();
    let r = gsc(&p, &CommonOptions::default()).unwrap();
    eprintln!(
        "double integrator: csize {:.4}, input margin {:.4}, {:?}",
        r.csize,
        r.input_margin,
        t.elapsed()
    );
    assert!(r.input_margin >= -1e-9, "input margin {}", r.input_margin);
    assert!(r.lp_max_slacks.iter().all(|s| *s < 1e-7));
    // The final set is pulled onto the target: much smaller than the start spread around it.
    let z_final = r.step_end_sets.last().unwrap();
    assert!(
        (z_final.center() - &p.target).amax() < 0.05,
        "{}",
        z_final.center()
    );
    assert!(r.csize < 0.4, "csize {}", r.csize);
    check_by_simulation(&p, &r, 60, 1);
}

#[test]
fn van_der_pol_small_horizon() {
    let model = builtin("vanderpol");
    // Thesis Tab. 5.2 set-up, shortened to t_f = 0.5 with a smaller X(0) for CI.
    let p = ControlProblem {
        model,
        initial_set: Zonotope::new(
            DVector::from_vec(vec![1.4, 2.4]),
            DMatrix::from_row_slice(2, 2, &[0.2, 0.0, 0.0, 0.2]),
        )
        .unwrap(),
        input_set: HPolytope::from_box(&boxed(&[-2.0], &[2.0])),
        disturbance_set: None,
        target: DVector::from_vec(vec![2.6, 0.6]),
        time_horizon: 0.5,
        steps: 2,
        substeps: 4,
    };
    let t = std::time::Instant::now();
    let r = gsc(&p, &CommonOptions::default()).unwrap();
    eprintln!(
        "van der Pol: csize {:.4}, input margin {:.4}, {:?}",
        r.csize,
        r.input_margin,
        t.elapsed()
    );
    assert!(r.input_margin >= -1e-9, "input margin {}", r.input_margin);
    check_by_simulation(&p, &r, 40, 2);
}

#[test]
fn double_integrator_with_the_zonotope_closed_loop() {
    let p = double_integrator_problem();
    let o = CommonOptions {
        closed_loop: ClosedLoopMethod::Lin,
        reach_steps_per_substep: 4,
        ..CommonOptions::default()
    };
    let r = gsc(&p, &o).unwrap();
    assert!(r.input_margin >= -1e-9);
    check_by_simulation(&p, &r, 40, 3);
}

/// Thesis Tab. 5.2 (GSC row): csize 1.22 in 15.50 s with MATLAB; W = {0} (spec A-22).
#[test]
fn van_der_pol_thesis_benchmark() {
    let model = builtin("vanderpol");
    let p = ControlProblem {
        model,
        initial_set: Zonotope::new(
            DVector::from_vec(vec![1.4, 2.4]),
            DMatrix::from_row_slice(2, 2, &[0.6, 0.0, 0.0, 0.6]),
        )
        .unwrap(),
        input_set: HPolytope::from_box(&boxed(&[-2.0], &[2.0])),
        disturbance_set: None,
        target: DVector::from_vec(vec![1.93, -0.47]),
        time_horizon: 1.0,
        steps: 2,
        substeps: 4,
    };
    let t = std::time::Instant::now();
    let r = gsc(&p, &CommonOptions::default()).unwrap();
    eprintln!(
        "van der Pol (thesis): csize {:.4}, {:?}",
        r.csize,
        t.elapsed()
    );
    assert!(r.csize <= 1.22, "csize {} above the thesis' 1.22", r.csize);
    assert!(r.input_margin >= -1e-9);
    check_by_simulation(&p, &r, 50, 4);
}

/// Thesis Tab. 5.1 (GSC row): csize 0.92 in 27.5 s with MATLAB; CommonRoad-form single-track
/// model (spec A-20), W = {0}.
#[test]
fn bicycle_thesis_benchmark() {
    let p = bicycle_problem();
    let t = std::time::Instant::now();
    let r = gsc(&p, &CommonOptions::default()).unwrap();
    eprintln!("bicycle (thesis): csize {:.4}, {:?}", r.csize, t.elapsed());
    assert!(r.csize <= 0.92, "csize {} above the thesis' 0.92", r.csize);
    assert!(r.input_margin >= -1e-9);
    check_by_simulation(&p, &r, 30, 5);
}

/// Thesis Tab. 5.1 (PGSC row, κ = 1): csize 0.65.
#[test]
fn bicycle_thesis_benchmark_pgsc() {
    let p = bicycle_problem();
    let r = pgsc(&p, &PgscOptions::default()).unwrap();
    eprintln!("bicycle PGSC: csize {:.4}", r.csize);
    assert!(r.csize <= 0.65, "csize {} above the thesis' 0.65", r.csize);
    assert!(r.input_margin >= -1e-9);
    check_by_simulation(&p, &r, 30, 6);
}

fn bicycle_problem() -> ControlProblem {
    let model = builtin("bicycle");
    ControlProblem {
        model,
        initial_set: Zonotope::new(
            DVector::from_vec(vec![0.0, 0.0, 0.0, 20.0, 0.0, 0.0]),
            DMatrix::from_diagonal(&DVector::from_vec(vec![0.2, 0.02, 0.2, 0.2, 0.2, 0.2])),
        )
        .unwrap(),
        input_set: HPolytope::from_box(&boxed(&[-0.4, -9.81], &[0.4, 9.81])),
        disturbance_set: None,
        target: DVector::from_vec(vec![0.0, 0.0, 0.0, 20.0, 20.0, 0.0]),
        time_horizon: 1.0,
        steps: 1,
        substeps: 6,
    }
}
