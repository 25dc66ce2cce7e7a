//! Random expressions: derivatives against finite differences, interval enclosures against
//! point evaluations, and the parser never panicking on arbitrary text.

use proptest::prelude::*;
use reachsynth::dynamics::{ExprModel, Model};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::Interval;

/// A random smooth expression in x, y (domains kept safe: log and sqrt of positive terms,
/// division by terms bounded away from zero).
fn random_expr(rng: &mut SplitMix64, depth: usize) -> String {
    if depth == 0 || rng.uniform() < 0.2 {
        return match rng.below(4) {
            0 => "x".into(),
            1 => "y".into(),
            2 => format!("{:.3}", rng.unit() * 3.0),
            _ => "p".into(),
        };
    }
    let a = random_expr(rng, depth - 1);
    let b = random_expr(rng, depth - 1);
    match rng.below(14) {
        0 => format!("({a} + {b})"),
        1 => format!("({a} - {b})"),
        2 => format!("({a} * {b})"),
        3 => format!("({a} / (2 + ({b})^2))"),
        4 => format!("({a})^{}", 2 + rng.below(3)),
        5 => format!("sin({a})"),
        6 => format!("cos({a})"),
        7 => format!("exp(0.3*({a}))"),
        8 => format!("log(1.5 + sin({a}))"),
        9 => format!("sqrt(1 + ({a})^2)"),
        10 => format!("atan({a})"),
        11 => format!("tanh({a})"),
        12 => format!("(1.2 + cos({a}))^1.5"),
        _ => format!("-({a})"),
    }
}

/// A random model; `None` when constant folding overflows (a correct rejection, checked here).
fn model_of(rng: &mut SplitMix64) -> Option<ExprModel> {
    let e1 = random_expr(rng, 4);
    let e2 = random_expr(rng, 4);
    let spec =
        serde_json::json!({"states": ["x", "y"], "parameters": {"p": 0.7}, "dynamics": [e1, e2]});
    match ExprModel::from_json(&spec.to_string()) {
        Ok(m) => Some(m),
        Err(e) => {
            assert!(e.to_string().contains("overflows"), "{spec}: {e}");
            None
        }
    }
}

/// Skips points where the random expression overflows f64 (exp of large powers).
fn finite_at(m: &ExprModel, z: &[f64]) -> bool {
    let mut o = [0.0; 2];
    m.f_z(z, &mut o).is_ok() && m.jacobian(z).is_ok() && m.hessians(z).is_ok()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn derivatives_of_random_expressions(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let Some(m) = model_of(&mut rng) else { return Ok(()) };
        let z = [rng.unit(), rng.unit()];
        if !finite_at(&m, &z) {
            return Ok(());
        }
        let j = m.jacobian(&z).unwrap();
        let h = m.hessians(&z).unwrap();
        // Differences at steps of 1e-4 resolve only functions that are nearly linear on that
        // scale: a point where f, J or H moves by more than a tenth of its size within a step
        // (sin or cos of exp or of high powers oscillate faster than the step) is not compared.
        let mut fz = [0.0; 2];
        m.f_z(&z, &mut fz).unwrap();
        let size = |v: &mut dyn Iterator<Item = f64>| v.fold(0.0f64, |a, b| a.max(b.abs()));
        let (fs, js) = (size(&mut fz.iter().copied()), size(&mut j.iter().copied()));
        let hs = size(&mut h.iter().flat_map(|m| m.iter().copied()));
        if js * 1e-4 > 0.1 * (1.0 + fs) || hs * 1e-4 > 0.1 * (1.0 + js) {
            return Ok(());
        }
        let eval = |z: &[f64]| -> Vec<f64> {
            let mut o = [0.0; 2];
            m.f_z(z, &mut o).unwrap();
            o.to_vec()
        };
        let jac = |z: &[f64]| -> Vec<f64> { m.jacobian(z).unwrap().iter().cloned().collect() };
        for k in 0..2 {
            for (what, g, exact) in [
                ("J", &eval as &dyn Fn(&[f64]) -> Vec<f64>, (0..2).map(|i| j[(i, k)]).collect::<Vec<_>>()),
                ("H", &jac, (0..4).map(|e| h[e % 2][(e / 2, k)]).collect::<Vec<_>>()),
            ] {
                // Richardson-extrapolated central differences with their own error estimate.
                let d = |step: f64| {
                    let (mut zp, mut zm) = (z, z);
                    zp[k] += step;
                    zm[k] -= step;
                    let (gp, gm) = (g(&zp), g(&zm));
                    gp.iter().zip(&gm).map(|(a, b)| (a - b) / (2.0 * step)).collect::<Vec<_>>()
                };
                // Rounding in the differences: ε·|g| / step (large values, e.g. exp of exp,
                // cancel to 0).
                let magnitude = g(&z).iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let rounding = 8.0 * f64::EPSILON * magnitude / 5e-5;
                let (d1, d2, d3) = (d(1e-4), d(5e-5), d(2.5e-5));
                for e in 0..exact.len() {
                    if !(d1[e].is_finite() && d2[e].is_finite() && d3[e].is_finite()) {
                        continue;
                    }
                    // Differences resolve only a function that is smooth on the step's scale:
                    // their errors must shrink as the step halves (by 4 for central
                    // differences). Where they do not (sin of exp of large arguments
                    // oscillates faster than the step) two differences can agree by
                    // aliasing, and the point is not compared.
                    let floor = 1e-9 * (1.0 + d3[e].abs()) + 4.0 * rounding;
                    if (d2[e] - d3[e]).abs() > 0.5 * (d1[e] - d2[e]).abs() + floor {
                        continue;
                    }
                    let rich = (4.0 * d2[e] - d1[e]) / 3.0;
                    let uncertainty =
                        (d1[e] - d2[e]).abs() + 1e-6 * (1.0 + rich.abs()) + rounding;
                    prop_assert!(
                        (exact[e] - rich).abs() <= uncertainty,
                        "{what}[{e}] along z{k}: {} vs fd {rich} (±{uncertainty}): {:?} at {z:?}",
                        exact[e], m.spec().dynamics
                    );
                }
            }
        }
    }

    #[test]
    fn interval_enclosures_of_random_expressions(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let Some(m) = model_of(&mut rng) else { return Ok(()) };
        let c = [rng.unit(), rng.unit()];
        let r = [0.3 * rng.uniform(), 0.3 * rng.uniform()];
        let zbox = [Interval::from_mid_rad(c[0], r[0]).unwrap(), Interval::from_mid_rad(c[1], r[1]).unwrap()];
        let fi = m.f_interval(&zbox).unwrap();
        let ji = m.jacobian_interval(&zbox).unwrap();
        let hi = m.hessians_interval(&zbox).unwrap();
        for s in 0..30 {
            let z = if s < 4 {
                [if s & 1 == 0 { zbox[0].lo() } else { zbox[0].hi() }, if s & 2 == 0 { zbox[1].lo() } else { zbox[1].hi() }]
            } else {
                [rng.uniform_in(zbox[0].lo(), zbox[0].hi()), rng.uniform_in(zbox[1].lo(), zbox[1].hi())]
            };
            if !finite_at(&m, &z) {
                continue;
            }
            let mut f = [0.0; 2];
            m.f_z(&z, &mut f).unwrap();
            for i in 0..2 {
                prop_assert!(fi[i].contains(f[i]), "f{i} {} ∉ {:?}", f[i], fi[i]);
            }
            prop_assert!(ji.contains(&m.jacobian(&z).unwrap()));
            for (hp, hb) in m.hessians(&z).unwrap().iter().zip(&hi) {
                prop_assert!(hb.contains(hp));
            }
        }
    }

    #[test]
    fn parser_never_panics(text in "[ -~]{0,60}") {
        let spec = serde_json::json!({"states": ["x", "y"], "inputs": ["u"], "dynamics": [text.clone(), "x"]});
        let _ = ExprModel::from_json(&spec.to_string());
    }

    #[test]
    fn parser_never_panics_on_expression_like_text(parts in proptest::collection::vec(prop_oneof![
        Just("x"), Just("y"), Just("+"), Just("-"), Just("*"), Just("/"), Just("^"), Just("("), Just(")"),
        Just("sin"), Just("sqrt"), Just("2"), Just("0"), Just(".5"), Just("1e3"), Just("pi"), Just(","), Just("abs"),
    ], 0..30)) {
        let text = parts.join("");
        let spec = serde_json::json!({"states": ["x", "y"], "dynamics": [text, "y"]});
        if let Ok(m) = ExprModel::from_json(&spec.to_string()) {
            let mut o = [0.0; 2];
            let _ = m.f_z(&[0.3, -0.2], &mut o);
            let _ = m.hessians_interval(&[Interval::new(-1.0, 1.0).unwrap(), Interval::new(0.0, 2.0).unwrap()]);
        }
    }
}

#[test]
fn deep_definition_chains_are_rejected_not_overflowing() {
    let mut defs = vec!["a0 = x".to_string()];
    let nest = |s: &str| format!("{}{s}{}", "sin(".repeat(60), ")".repeat(60));
    for i in 1..25 {
        defs.push(format!("a{i} = {}", nest(&format!("a{}", i - 1))));
    }
    let spec = serde_json::json!({"states": ["x"], "definitions": defs, "dynamics": ["a24"]});
    let e = ExprModel::from_json(&spec.to_string())
        .unwrap_err()
        .to_string();
    assert!(e.contains("deeper than 1000"), "{e}");
}
