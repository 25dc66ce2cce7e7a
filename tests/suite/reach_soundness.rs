//! Soundness of reachable sets by simulation: trajectories from vertices and interior points of
//! the initial set under random piecewise-constant inputs and disturbances (extreme values
//! included) must lie, at every sampled time, in the time-interval set covering that time.

use reachsynth::dynamics::{
    IntegratorSettings, Model, ModelRef, PiecewiseConstant, random_piecewise_constant, simulate,
};
use reachsynth::reach::{ReachProblem, ReachResult, reach};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::{FactorNormBound, Set, Zonotope};

fn load(name: &str) -> ReachProblem {
    let path = format!("{}/examples/reach/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap())
        .unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The set as a zonotope: itself, or the Prop. 4.4 enclosure of a polynomial zonotope (which
/// contains it, so containment in it is a necessary condition).
fn zonotope_of(s: &Set) -> Zonotope {
    match s {
        Set::Zonotope(z) => z.clone(),
        Set::PolyZonotope(p) => p.to_zonotope(),
        other => panic!("expected a zonotope, got {}", other.type_name()),
    }
}

/// Exact point-in-zonotope checks for one set, repeated over many samples: the two sufficient
/// tests of `FactorNormBound` first (minimum-norm factors, alternating projections), the exact
/// factor-norm LP only when neither shows the point inside. The answer is the LP's.
struct PointChecker {
    zonotope: Zonotope,
    bound: FactorNormBound,
}

impl PointChecker {
    fn new(s: &Set) -> PointChecker {
        let zonotope = zonotope_of(s);
        let bound = FactorNormBound::new(&zonotope);
        PointChecker { zonotope, bound }
    }

    /// The factor norm of `x` if it exceeds 1 (the point is outside), else `None`.
    fn outside(&self, x: &nalgebra::DVector<f64>) -> Option<f64> {
        if self.bound.upper(x).is_some_and(|u| u <= 1.0)
            || self.bound.shows_inside(&self.zonotope, x, 50)
        {
            return None;
        }
        let norm = self.zonotope.factor_norm_of(x).unwrap();
        (norm > 1.0 + 1e-6).then_some(norm)
    }
}

/// Simulates `runs` trajectories and checks containment. Returns the number of samples checked.
fn check_soundness(p: &ReachProblem, r: &ReachResult, runs: usize, seed: u64) -> usize {
    let mut checkers: Vec<Option<PointChecker>> =
        (0..r.time_interval_sets.len()).map(|_| None).collect();
    let last = PointChecker::new(&r.time_point_sets.last().unwrap().set);
    let model = p.model.compile().unwrap();
    let d = model.dims();
    let mut rng = SplitMix64::new(seed);
    let tf = p.time_horizon;
    let x0s = p.initial_set.sample(&mut rng, runs, 0.4).unwrap();
    let mut checked = 0;
    for (run, x0) in x0s.iter().enumerate() {
        let sig = |set: &Option<Set>, dim: usize, switches: usize, rng: &mut SplitMix64| match set {
            Some(s) => random_piecewise_constant(s, 0.0, tf, switches, 0.6, rng).unwrap(),
            None => PiecewiseConstant::constant(0.0, vec![0.0; dim]),
        };
        let u = sig(&p.input_set, d.inputs, 1 + run % 8, &mut rng);
        let w = sig(&p.disturbance_set, d.disturbances, 2 + run % 12, &mut rng);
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
        // A uniform grid plus the switching instants (where extremes are reached).
        let mut times: Vec<f64> = (0..=60).map(|k| tf * k as f64 / 60.0).collect();
        times.extend(u.times.iter().chain(w.times.iter()).cloned());
        let r_step = r.stats.time_step;
        for (si, &t) in times.iter().enumerate() {
            let x = nalgebra::DVector::from_vec(tr.at(t));
            let tol = 1e-7 * (1.0 + x.amax());
            // The time-interval sets covering t (two at a step boundary).
            let k = ((t / r_step).floor() as usize).min(r.time_interval_sets.len() - 1);
            let covering: Vec<usize> = [k.saturating_sub(1), k]
                .into_iter()
                .filter(|&j| {
                    let s = &r.time_interval_sets[j];
                    s.t[0] <= t + 1e-12 && t <= s.t[1] + 1e-12
                })
                .collect();
            assert!(!covering.is_empty(), "no set covers t = {t}");
            // The exact zonotope check on a few samples per run (LPs are the expensive part).
            let exact = si % 20 == run % 20;
            let inside_any = covering.iter().any(|&j| {
                let s = &r.time_interval_sets[j];
                let Set::Interval(h) = &s.interval_hull else {
                    unreachable!()
                };
                h.contains_point_tol(&x, tol)
                    && (!exact
                        || checkers[j]
                            .get_or_insert_with(|| PointChecker::new(&s.set))
                            .outside(&x)
                            .is_none())
            });
            assert!(
                inside_any,
                "run {run}: x({t}) = {x} outside the reachable set"
            );
            checked += 1;
        }
        // The final state against the last time-point set, exactly.
        let xf = nalgebra::DVector::from_column_slice(tr.final_state());
        if let Some(norm) = last.outside(&xf) {
            panic!("run {run}: final state outside R(t_f): factor norm {norm}");
        }
    }
    checked
}

#[test]
fn van_der_pol_lin_is_sound() {
    let p = load("vanderpol_lin.json");
    let r = reach(&p).unwrap();
    assert!(check_soundness(&p, &r, 500, 1) > 500 * 60);
}

#[test]
#[allow(clippy::excessive_precision)] // CORA's stored values, verbatim
fn cora_tank6_lin_is_sound_and_as_tight_as_cora() {
    let p = load("tank6_cora.json");
    let r = reach(&p).unwrap();
    assert_eq!(r.stats.steps, 100);
    check_soundness(&p, &r, 500, 2);
    // CORA's stored final time-interval hull (test_nonlinearSys_reach_01_tank): with the
    // entry-wise remainder the algorithm is CORA's, and the hull agrees to CORA's own 1e-8.
    let cora_lo = [
        2.2939632391424079,
        2.1709617663808629,
        2.0160379729752376,
        1.8476417858302909,
        1.6416504727689167,
        1.2970646473070846,
    ];
    let cora_hi = [
        3.8374801442502351,
        3.6739840853646228,
        3.4336439419532145,
        3.1915097908185457,
        3.0610590827137658,
        3.2471867050256562,
    ];
    let Set::Interval(h) = &r.time_interval_sets.last().unwrap().interval_hull else {
        unreachable!()
    };
    for i in 0..6 {
        let ratio = (h.upper()[i] - h.lower()[i]) / (cora_hi[i] - cora_lo[i]);
        assert!(ratio <= 1.0 + 1e-8, "dimension {i}: width ratio {ratio}");
        assert!(
            (h.lower()[i] - cora_lo[i]).abs() < 1e-8 && (h.upper()[i] - cora_hi[i]).abs() < 1e-8
        );
    }
}

#[test]
fn linear_5d_system_is_sound() {
    let p = load("linear5d.json");
    let r = reach(&p).unwrap();
    assert_eq!(r.stats.algorithm, reachsynth::reach::Algorithm::Linear);
    check_soundness(&p, &r, 500, 3);
}

#[test]
fn car_and_cart_with_inputs_and_disturbances_are_sound() {
    for (name, seed) in [("car_lin.json", 4), ("cart_lin.json", 5)] {
        let p = load(name);
        let r = reach(&p).unwrap();
        check_soundness(&p, &r, 500, seed);
    }
}

/// CORA's test_nonlinearSys_reach_02_linearEqualsNonlinear: one step of the 5-D system with
/// B = I; the final time-point hulls of "linear" and "lin" agree to 1e-8.
#[test]
fn linear_and_lin_agree_on_a_linear_system() {
    let text = r#"{
      "model": {"states": ["x1","x2","x3","x4","x5"], "inputs": ["u1","u2","u3","u4","u5"],
                "dynamics": ["-x1 - 4*x2 + u1", "4*x1 - x2 + u2", "-3*x3 + x4 + u3", "-x3 - 3*x4 + u4", "-2*x5 + u5"]},
      "initial_set": {"type": "zonotope", "center": [1,1,1,1,1],
                      "generators": [[0.1,0,0,0,0],[0,0.1,0,0,0],[0,0,0.1,0,0],[0,0,0,0.1,0],[0,0,0,0,0.1]]},
      "input_set": {"type": "zonotope", "center": [1,0,0,0.5,-0.5],
                    "generators": [[0.1,0,0,0,0],[0,0.25,0,0,0],[0,0,0.1,0,0],[0,0,0,0.25,0],[0,0,0,0,0.25]]},
      "time_horizon": 0.04,
      "options": {"algorithm": "linear", "time_step": 0.04, "taylor_terms": 8, "zonotope_order": 10}
    }"#;
    let mut p: ReachProblem = serde_json::from_str(text).unwrap();
    let lin_result = reach(&p).unwrap();
    p.options.algorithm = reachsynth::reach::Algorithm::Lin;
    let nl = reach(&p).unwrap();
    let hull = |r: &ReachResult| match &r.time_point_sets.last().unwrap().interval_hull {
        Set::Interval(h) => h.clone(),
        _ => unreachable!(),
    };
    p.options.algorithm = reachsynth::reach::Algorithm::Poly;
    let po = reach(&p).unwrap();
    let ha = hull(&lin_result);
    for hb in [hull(&nl), hull(&po)] {
        for i in 0..5 {
            let scale = 1.0 + ha.upper()[i].abs().max(ha.lower()[i].abs());
            assert!(
                (ha.lower()[i] - hb.lower()[i]).abs() <= 1e-8 * scale,
                "dim {i}: {ha:?} vs {hb:?}"
            );
            assert!(
                (ha.upper()[i] - hb.upper()[i]).abs() <= 1e-8 * scale,
                "dim {i}: {ha:?} vs {hb:?}"
            );
        }
    }
    check_soundness(&p, &nl, 100, 6);
}

#[test]
fn errors_name_the_field_or_step() {
    let mut p = load("vanderpol_lin.json");
    p.time_horizon = -1.0;
    assert!(reach(&p).unwrap_err().to_string().contains("time_horizon"));
    let mut p = load("vanderpol_lin.json");
    p.options.algorithm = reachsynth::reach::Algorithm::Linear;
    assert!(reach(&p).unwrap_err().to_string().contains("affine"));
    // A huge initial set makes the abstraction error explode.
    let mut p = load("vanderpol_lin.json");
    p.initial_set =
        Set::from_json(r#"{"type":"interval","lower":[-20,-20],"upper":[20,20]}"#).unwrap();
    p.options.time_step = Some(0.5);
    let e = reach(&p).unwrap_err().to_string();
    assert!(e.contains("diverged at t ="), "{e}");
    // A cancelled run stops before its first step; a monitor stopping at step 3 stops there.
    let p = load("vanderpol_lin.json");
    let cancel = reachsynth::monitor::Cancel::new();
    cancel.cancel();
    assert_eq!(
        reachsynth::reach::reach_monitored(&p, &cancel).unwrap_err(),
        reachsynth::reach::ReachError::Cancelled(0)
    );
    let mut seen = Vec::new();
    let stop_at_three = |s: reachsynth::monitor::Step| {
        seen.push((s.index, s.total));
        if s.index == 3 {
            reachsynth::monitor::Flow::Stop
        } else {
            reachsynth::monitor::Flow::Continue
        }
    };
    let e = reachsynth::reach::reach_monitored(&p, stop_at_three).unwrap_err();
    assert_eq!(e, reachsynth::reach::ReachError::Cancelled(3));
    let steps = reach(&p).unwrap().stats.steps;
    assert_eq!(seen, (0..=3).map(|k| (k, Some(steps))).collect::<Vec<_>>());
    let bad = r#"{"model":"vanderpol","initial_set":{"type":"interval","lower":[0],"upper":[1]},"time_horizon":1}"#;
    let p: ReachProblem = serde_json::from_str(bad).unwrap();
    assert!(reach(&p).unwrap_err().to_string().contains("initial_set"));
    assert!(serde_json::from_str::<ReachProblem>(r#"{"model":"vanderpol","time_horizon":1,"initial_set":{"type":"interval","lower":[0,0],"upper":[1,1]},"options":{"steps":3}}"#).is_err());
    let _ = ModelRef::Name("vanderpol".into());
}

#[test]
fn every_example_problem_and_the_api_example_run() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/reach");
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let path = e.unwrap().path();
        let p: ReachProblem =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let r = reach(&p).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(r.time_interval_sets.len(), r.stats.steps);
        assert_eq!(r.time_point_sets.len(), r.stats.steps + 1);
        // Results round-trip through JSON.
        let back: ReachResult = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back.stats.steps, r.stats.steps);
        n += 1;
    }
    assert!(n >= 5);
    let doc =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/api/reach.md")).unwrap();
    let start = doc.find("```json").unwrap() + 7;
    let end = start + doc[start..].find("```").unwrap();
    let p: ReachProblem = serde_json::from_str(&doc[start..end]).unwrap();
    assert_eq!(reach(&p).unwrap().stats.steps, 100);
}

#[test]
fn extended_state_closed_loop_is_sound() {
    // Van der Pol with u held constant per trajectory as an extra state (thesis sec. 5.2.5):
    // the initial set is X0 × U and the reachable set keeps the dependency on u.
    let spec = ModelRef::Name("vanderpol".into())
        .spec()
        .unwrap()
        .extended(0)
        .unwrap();
    let problem = serde_json::json!({
        "model": spec,
        "initial_set": {"type": "interval", "lower": [1.3, 2.3, -0.3], "upper": [1.5, 2.5, 0.3]},
        "disturbance_set": {"type": "interval", "lower": [-0.02], "upper": [0.02]},
        "time_horizon": 0.5,
        "options": {"algorithm": "lin", "time_step": 0.01, "zonotope_order": 20}
    });
    let p: ReachProblem = serde_json::from_value(problem).unwrap();
    let r = reach(&p).unwrap();
    check_soundness(&p, &r, 200, 7);
    // u stays in its initial interval (zero dynamics).
    let Set::Interval(h) = &r.time_point_sets.last().unwrap().interval_hull else {
        unreachable!()
    };
    assert!(
        h.lower()[2] >= -0.3 - 1e-9 && h.upper()[2] <= 0.3 + 1e-9,
        "{h:?}"
    );
}

/// Conservative polynomialization: the same soundness checks (500 trajectories each) on Van der
/// Pol, the car, the cart, the tank benchmark and the 5-D linear system; sets are polynomial zonotopes (checked through their zonotope enclosures,
/// which contain them).
#[test]
fn poly_is_sound() {
    for (name, runs) in [
        ("vanderpol_lin.json", 500),
        ("car_lin.json", 500),
        ("cart_lin.json", 500),
        ("tank6_cora.json", 500),
        ("linear5d.json", 500),
    ] {
        let mut p = load(name);
        p.options.algorithm = reachsynth::reach::Algorithm::Poly;
        let r = reach(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        check_soundness(&p, &r, runs, 11);
    }
}

/// CORA's test_nonlinearSys_reach_04_laubLoomis_polyZonotope (7-D, quadratic dynamics, PZ
/// initial set, timeStep 0.01, taylorTerms 20, zonotopeOrder 100, intermediateOrder 50,
/// errorOrder 15, 20 steps): sound by simulation, and the final time-interval hull no wider
/// than CORA's stored one in any dimension (measured ratios 0.9949–1.0000) and inside it.
#[test]
#[allow(clippy::excessive_precision)] // CORA's stored values, verbatim
fn cora_laub_loomis_poly_is_sound_and_as_tight_as_cora() {
    let p = load("laub_loomis_poly.json");
    let r = reach(&p).unwrap();
    assert_eq!(r.stats.steps, 20);
    // 250 runs: each exact check is an LP over 700 generators.
    check_soundness(&p, &r, 250, 21);
    let cora_lo = [
        1.014907148632731,
        0.800824936891000,
        0.926007014302413,
        1.609688394869659,
        0.493165360530853,
        -0.069670995159681,
        0.004173997644759,
    ];
    let cora_hi = [
        1.699421020453211,
        1.510058578698442,
        1.682651563264945,
        2.418233929718181,
        1.102350758408782,
        0.292485092031139,
        0.709958453161779,
    ];
    let Set::Interval(h) = &r.time_interval_sets.last().unwrap().interval_hull else {
        unreachable!()
    };
    for i in 0..7 {
        let ratio = (h.upper()[i] - h.lower()[i]) / (cora_hi[i] - cora_lo[i]);
        assert!(
            (0.98..=1.0 + 1e-6).contains(&ratio),
            "dimension {i}: width ratio {ratio}"
        );
        // Same location: reachsynth's hull lies inside CORA's.
        assert!(
            h.lower()[i] >= cora_lo[i] - 1e-9 && h.upper()[i] <= cora_hi[i] + 1e-9,
            "dimension {i}: [{}, {}] not inside CORA's hull",
            h.lower()[i],
            h.upper()[i]
        );
    }
    // Polynomialization keeps dependencies: its final time-point set is no wider than the
    // conservative linearization's with the same settings.
    let mut pl = p.clone();
    pl.options.algorithm = reachsynth::reach::Algorithm::Lin;
    pl.options.tensor_order = 2;
    let rl = reach(&pl).unwrap();
    let hull = |r: &ReachResult| match &r.time_point_sets.last().unwrap().interval_hull {
        Set::Interval(h) => h.clone(),
        _ => unreachable!(),
    };
    let (hp, hl) = (hull(&r), hull(&rl));
    for i in 0..7 {
        let (wp, wl) = (hp.upper()[i] - hp.lower()[i], hl.upper()[i] - hl.lower()[i]);
        assert!(
            wp <= wl * (1.0 + 1e-6),
            "dimension {i}: poly {wp} vs lin {wl}"
        );
    }
}
