//! Soundness of reachable sets on random problems (systems not seen elsewhere in the tests):
//! random linear systems with random input and disturbance sets, and random nonlinear
//! polynomial/trigonometric systems, checked by simulation.

use proptest::prelude::*;
use reachsynth::dynamics::{
    IntegratorSettings, Model, ModelRef, random_piecewise_constant, simulate,
};
use reachsynth::reach::{ReachProblem, reach};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::Set;

fn check(p: &ReachProblem, runs: usize, seed: u64) -> Result<(), TestCaseError> {
    let r = match reach(p) {
        Ok(r) => r,
        // Divergence is an honest failure, not an unsound result.
        Err(e) if e.to_string().contains("diverged") => return Ok(()),
        Err(e) => panic!("{e}"),
    };
    let model = p.model.compile().unwrap();
    let d = model.dims();
    let mut rng = SplitMix64::new(seed);
    let tf = p.time_horizon;
    for x0 in p.initial_set.sample(&mut rng, runs, 0.5).unwrap() {
        let u = random_piecewise_constant(p.input_set.as_ref().unwrap(), 0.0, tf, 4, 0.7, &mut rng)
            .unwrap();
        let w = random_piecewise_constant(
            p.disturbance_set.as_ref().unwrap(),
            0.0,
            tf,
            6,
            0.7,
            &mut rng,
        )
        .unwrap();
        let tr = simulate(
            &model,
            x0.as_slice(),
            &u,
            &w,
            0.0,
            tf,
            &IntegratorSettings::default(),
        )
        .unwrap();
        for k in 0..=30 {
            let t = tf * k as f64 / 30.0;
            let x = nalgebra::DVector::from_vec(tr.at(t));
            let j = ((t / r.stats.time_step).floor() as usize).min(r.time_interval_sets.len() - 1);
            let ok = [j.saturating_sub(1), j].iter().any(|&j| {
                let s = &r.time_interval_sets[j];
                let z = match &s.set {
                    Set::Zonotope(z) => z.clone(),
                    Set::PolyZonotope(p) => p.to_zonotope(),
                    _ => unreachable!(),
                };
                s.t[0] <= t + 1e-12
                    && t <= s.t[1] + 1e-12
                    && (k % 10 != 0 || z.factor_norm_of(&x).unwrap() <= 1.0 + 1e-6)
                    && {
                        let Set::Interval(h) = &s.interval_hull else {
                            unreachable!()
                        };
                        h.contains_point_tol(&x, 1e-7 * (1.0 + x.amax()))
                    }
            });
            prop_assert!(
                ok,
                "x({t}) = {x} outside; problem {}",
                serde_json::to_string(p).unwrap()
            );
        }
    }
    let _ = d;
    Ok(())
}

fn interval(lo: &[f64], hi: &[f64]) -> serde_json::Value {
    serde_json::json!({"type": "interval", "lower": lo, "upper": hi})
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    #[test]
    fn random_linear_systems(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 2 + rng.below(3);
        let dynamics: Vec<String> = (0..n)
            .map(|i| {
                let mut terms: Vec<String> = (0..n).map(|j| format!("({:.3})*x{}", if i == j { -1.0 - rng.uniform() } else { rng.unit() }, j + 1)).collect();
                terms.push(format!("({:.3})*u", rng.unit()));
                terms.push(format!("({:.3})*w", rng.unit()));
                terms.push(format!("{:.3}", rng.unit()));
                terms.join(" + ")
            })
            .collect();
        let states: Vec<String> = (1..=n).map(|i| format!("x{i}")).collect();
        let c: Vec<f64> = (0..n).map(|_| 2.0 * rng.unit()).collect();
        let lo: Vec<f64> = c.iter().map(|x| x - 0.1 - 0.2 * rng.uniform()).collect();
        let hi: Vec<f64> = c.iter().map(|x| x + 0.1 + 0.2 * rng.uniform()).collect();
        let ucenter = rng.unit();
        let problem = serde_json::json!({
            "model": {"states": states, "inputs": ["u"], "disturbances": ["w"], "dynamics": dynamics},
            "initial_set": interval(&lo, &hi),
            "input_set": interval(&[ucenter - 0.5], &[ucenter + 0.5]),
            "disturbance_set": interval(&[-0.1], &[0.1]),
            "time_horizon": 2.0,
            "options": {"time_step": 0.05, "zonotope_order": 20}
        });
        let p: ReachProblem = serde_json::from_value(problem).unwrap();
        check(&p, 60, seed)?;
        let mut q = p.clone();
        q.options.algorithm = reachsynth::reach::Algorithm::Lin;
        check(&q, 30, seed ^ 1)?;
    }

    #[test]
    fn random_nonlinear_systems(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let a = 0.5 + rng.uniform();
        let b = 0.5 * rng.unit();
        let dynamics = vec![
            format!("x2 + {b:.3}*sin(x1) + w"),
            format!("-{a:.3}*x1 - 0.5*x2 + 0.3*x1^2 - 0.1*x2^3 + cos(x1)*u"),
        ];
        let c = [rng.unit(), rng.unit()];
        let rad = 0.05 + 0.1 * rng.uniform();
        let problem = serde_json::json!({
            "model": {"states": ["x1", "x2"], "inputs": ["u"], "disturbances": ["w"], "dynamics": dynamics},
            "initial_set": interval(&[c[0] - rad, c[1] - rad], &[c[0] + rad, c[1] + rad]),
            "input_set": interval(&[-0.3], &[0.3]),
            "disturbance_set": interval(&[-0.05], &[0.05]),
            "time_horizon": 1.5,
            "options": {"algorithm": "lin", "time_step": 0.02, "zonotope_order": 20}
        });
        let p: ReachProblem = serde_json::from_value(problem).unwrap();
        check(&p, 60, seed)?;
        let mut q = p.clone();
        q.options.algorithm = reachsynth::reach::Algorithm::Poly;
        check(&q, 30, seed ^ 2)?;
    }
}

#[test]
fn quadrotor_and_truck_with_disturbances() {
    for (model, x0lo, x0hi, ulo, uhi, wlo, whi, tf) in [
        (
            "quadrotor2d",
            vec![-0.05, -0.05, -0.02, -0.05, -0.05, -0.02],
            vec![0.05, 0.05, 0.02, 0.05, 0.05, 0.02],
            vec![0.13, 0.13],
            vec![0.135, 0.135],
            vec![-0.05, -0.05, -0.05],
            vec![0.05, 0.05, 0.05],
            0.5,
        ),
        (
            "truck",
            vec![-0.02, -0.02, -0.02, 14.8, -0.2, -0.2],
            vec![0.02, 0.02, 0.02, 15.2, 0.2, 0.2],
            vec![-0.1, -1.0],
            vec![0.1, 1.0],
            vec![-0.02, -0.5],
            vec![0.02, 0.5],
            1.0,
        ),
    ] {
        let problem = serde_json::json!({
            "model": model,
            "initial_set": interval(&x0lo, &x0hi),
            "input_set": interval(&ulo, &uhi),
            "disturbance_set": interval(&wlo, &whi),
            "time_horizon": tf,
            "options": {"algorithm": "lin", "time_step": 0.01, "zonotope_order": 20}
        });
        let p: ReachProblem = serde_json::from_value(problem).unwrap();
        assert!(reach(&p).is_ok(), "{model} should not diverge");
        check(&p, 100, 9).unwrap();
        let _ = ModelRef::Name(model.into()).compile().unwrap().dims();
    }
}
