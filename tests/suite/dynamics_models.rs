//! Every built-in model: exact derivatives against central finite differences, interval
//! enclosures against sampled point evaluations, JSON files against built-ins.

use reachsynth::dynamics::{BUILTINS, ExprModel, Model, ModelRef, builtin_spec};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::Interval;

/// A point where every built-in is defined (positive tank levels, non-zero velocities, …).
fn random_point(model: &ExprModel, rng: &mut SplitMix64) -> Vec<f64> {
    model
        .variable_names()
        .iter()
        .map(|n| match n.as_str() {
            "v" => 15.0 + 10.0 * rng.uniform(),
            _ if n.starts_with('x')
                && model
                    .spec()
                    .name
                    .as_deref()
                    .is_some_and(|m| m.starts_with("tanks")) =>
            {
                5.0 + 10.0 * rng.uniform()
            }
            "sx" | "sy" if model.spec().name.as_deref() == Some("space_rendezvous") => {
                -100.0 + 50.0 * rng.unit()
            }
            _ => rng.unit(),
        })
        .collect()
}

fn all_models() -> Vec<ExprModel> {
    let mut out: Vec<ExprModel> = BUILTINS
        .iter()
        .map(|b| ExprModel::from_spec(builtin_spec(b, None).unwrap()).unwrap())
        .collect();
    out.push(ExprModel::from_spec(builtin_spec("tanks", Some(8)).unwrap()).unwrap());
    out
}

/// Central difference of `g` at `z` in coordinate `k` with a step relative to |z_k|.
fn central<F: Fn(&[f64]) -> Vec<f64>>(g: F, z: &[f64], k: usize) -> (Vec<f64>, f64) {
    let h = 1e-5 * (1.0 + z[k].abs());
    let mut zp = z.to_vec();
    let mut zm = z.to_vec();
    zp[k] += h;
    zm[k] -= h;
    let (a, b) = (g(&zp), g(&zm));
    (
        a.iter().zip(&b).map(|(x, y)| (x - y) / (2.0 * h)).collect(),
        h,
    )
}

fn close(a: f64, b: f64, scale: f64) -> bool {
    (a - b).abs() <= 1e-6 * (1.0 + scale)
}

#[test]
fn derivatives_match_central_finite_differences() {
    let mut rng = SplitMix64::new(1);
    for m in all_models() {
        let d = m.dims();
        let nz = d.nz();
        for _ in 0..5 {
            let z = random_point(&m, &mut rng);
            let f = |z: &[f64]| {
                let mut out = vec![0.0; d.states];
                m.f_z(z, &mut out).unwrap();
                out
            };
            let j = m.jacobian(&z).unwrap();
            let h = m.hessians(&z).unwrap();
            let t = m.third_order(&z).unwrap();
            for k in 0..nz {
                let (fd, _) = central(f, &z, k);
                for i in 0..d.states {
                    let scale = j.column(k).amax() + fd[i].abs();
                    assert!(
                        close(j[(i, k)], fd[i], scale),
                        "{:?} ∂f{i}/∂z{k}: {} vs fd {}",
                        m.spec().name,
                        j[(i, k)],
                        fd[i]
                    );
                }
                let jac_col = |z: &[f64]| {
                    let j = m.jacobian(z).unwrap();
                    (0..d.states * nz)
                        .map(|e| j[(e % d.states, e / d.states)])
                        .collect::<Vec<_>>()
                };
                let (fdj, _) = central(jac_col, &z, k);
                for i in 0..d.states {
                    for l in 0..nz {
                        let fd = fdj[i + d.states * l];
                        let scale = h[i].amax() + fd.abs();
                        assert!(
                            close(h[i][(l, k)], fd, scale),
                            "{:?} H{i}[{l},{k}]: {} vs fd {fd}",
                            m.spec().name,
                            h[i][(l, k)]
                        );
                    }
                }
                // Third order: d/dz_k of the Hessian, compared on the stored entries j ≤ k' ≤ l.
                let hes_flat = |z: &[f64]| {
                    let h = m.hessians(z).unwrap();
                    h.iter()
                        .flat_map(|hi| hi.iter().cloned().collect::<Vec<_>>())
                        .collect::<Vec<_>>()
                };
                let (fdh, _) = central(hes_flat, &z, k);
                for (i, ti) in t.iter().enumerate() {
                    for &(a, b, c, val) in &ti.entries {
                        // T_i[a][b][c] = ∂H_i[a][b]/∂z_c; symmetric, so check whenever k is one index.
                        let (p, q) = if c == k {
                            (a, b)
                        } else if b == k {
                            (a, c)
                        } else if a == k {
                            (b, c)
                        } else {
                            continue;
                        };
                        let fd = fdh[i * nz * nz + p + nz * q];
                        let scale = val.abs() + fd.abs() + h[i].amax();
                        assert!(
                            (val - fd).abs() <= 1e-4 * (1.0 + scale),
                            "{:?} T{i}[{a},{b},{c}]: {val} vs fd {fd}",
                            m.spec().name
                        );
                    }
                    // Every non-zero finite-difference entry must be represented.
                    for p in 0..nz {
                        for q in 0..nz {
                            let fd = fdh[i * nz * nz + p + nz * q];
                            if fd.abs() > 1e-3 * (1.0 + h[i].amax()) {
                                let mut idx = [p, q, k];
                                idx.sort();
                                assert!(
                                    ti.entries
                                        .iter()
                                        .any(|e| (e.0, e.1, e.2) == (idx[0], idx[1], idx[2])),
                                    "{:?}: missing third-order entry {idx:?} (fd {fd})",
                                    m.spec().name
                                );
                            }
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn interval_evaluation_encloses_sampled_points() {
    let mut rng = SplitMix64::new(2);
    for m in all_models() {
        let d = m.dims();
        for _ in 0..5 {
            let c = random_point(&m, &mut rng);
            let r: Vec<f64> = c
                .iter()
                .map(|x| 0.05 * (1.0 + 0.1 * x.abs()) * rng.uniform())
                .collect();
            let zbox: Vec<Interval> = c
                .iter()
                .zip(&r)
                .map(|(c, r)| Interval::from_mid_rad(*c, *r).unwrap())
                .collect();
            let fi = m.f_interval(&zbox).unwrap();
            let ji = m.jacobian_interval(&zbox).unwrap();
            let hi = m.hessians_interval(&zbox).unwrap();
            let ti = m.third_order_interval(&zbox).unwrap();
            for s in 0..40 {
                let z: Vec<f64> = zbox
                    .iter()
                    .map(|iv| {
                        if s < 4 {
                            if rng.sign() > 0.0 { iv.hi() } else { iv.lo() }
                        } else {
                            rng.uniform_in(iv.lo(), iv.hi())
                        }
                    })
                    .collect();
                let mut f = vec![0.0; d.states];
                m.f_z(&z, &mut f).unwrap();
                for i in 0..d.states {
                    assert!(
                        fi[i].contains(f[i]),
                        "{:?}: f{i} = {} ∉ {:?}",
                        m.spec().name,
                        f[i],
                        fi[i]
                    );
                }
                let j = m.jacobian(&z).unwrap();
                assert!(
                    ji.contains(&j),
                    "{:?}: Jacobian not enclosed",
                    m.spec().name
                );
                for (hp, hiv) in m.hessians(&z).unwrap().iter().zip(&hi) {
                    assert!(
                        hiv.contains(hp),
                        "{:?}: Hessian not enclosed",
                        m.spec().name
                    );
                }
                for (tp, tiv) in m.third_order(&z).unwrap().iter().zip(&ti) {
                    assert_eq!(tp.entries.len(), tiv.entries.len());
                    for (a, b) in tp.entries.iter().zip(&tiv.entries) {
                        assert!(
                            b.3.contains(a.3),
                            "{:?}: third-order entry not enclosed",
                            m.spec().name
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn json_files_match_builtins() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/models");
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(files.len() >= BUILTINS.len(), "one JSON file per built-in");
    let mut rng = SplitMix64::new(3);
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let from_file =
            ExprModel::from_json(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let name = from_file.spec().name.clone().unwrap();
        let builtin = if let Some(n) = name.strip_prefix("tanks") {
            ModelRef::Builtin(
                serde_json::from_str(&format!(r#"{{"builtin":"tanks","n":{n}}}"#)).unwrap(),
            )
            .compile()
            .unwrap()
        } else {
            ModelRef::Name(name.clone()).compile().unwrap()
        };
        assert_eq!(
            from_file.spec(),
            builtin.spec(),
            "{name}: file and built-in specs differ"
        );
        for _ in 0..5 {
            let z = random_point(&builtin, &mut rng);
            let (mut a, mut b) = (
                vec![0.0; builtin.dims().states],
                vec![0.0; builtin.dims().states],
            );
            from_file.f_z(&z, &mut a).unwrap();
            builtin.f_z(&z, &mut b).unwrap();
            assert_eq!(a, b, "{name}");
            assert_eq!(
                from_file.hessians(&z).unwrap(),
                builtin.hessians(&z).unwrap()
            );
        }
    }
}

#[test]
fn linear_models_are_detected() {
    let di = ModelRef::Name("double_integrator".into())
        .compile()
        .unwrap();
    let lin = di.linear_form().expect("double integrator is linear");
    assert_eq!(lin.a.as_slice(), &[0.0, 0.0, 1.0, 0.0]); // column-major [[0,1],[0,0]]
    assert_eq!(lin.b.as_slice(), &[0.0, 1.0]);
    assert_eq!(lin.e.as_slice(), &[1.0, 0.0, 0.0, 1.0]);
    assert_eq!(lin.c.as_slice(), &[0.0, 0.0]);
    assert!(
        ModelRef::Name("platoon".into())
            .compile()
            .unwrap()
            .linear_form()
            .is_some()
    );
    assert!(
        ModelRef::Name("vanderpol".into())
            .compile()
            .unwrap()
            .linear_form()
            .is_none()
    );
    let affine = ExprModel::from_json(
        r#"{"states":["x"],"inputs":["u"],"parameters":{"a":-2},"dynamics":["a*x + 3*u + 1.5"]}"#,
    )
    .unwrap();
    let l = affine.linear_form().unwrap();
    assert_eq!((l.a[(0, 0)], l.b[(0, 0)], l.c[0]), (-2.0, 3.0, 1.5));
}

#[test]
fn equilibria_and_hand_values() {
    // Tanks: x = 10·1, u = k√(2g·10) is an equilibrium (thesis sec. 6.3.10.3).
    let t = ModelRef::Builtin(serde_json::from_str(r#"{"builtin":"tanks","n":4}"#).unwrap())
        .compile()
        .unwrap();
    let u = 0.015 * (2.0f64 * 9.81 * 10.0).sqrt();
    let mut out = vec![0.0; 4];
    t.f(&[10.0; 4], &[u], &[0.0], &mut out).unwrap();
    assert!(out.iter().all(|v| v.abs() < 1e-15), "{out:?}");
    // Space rendezvous: n = √(c/r³) = 4.37535e-3 per minute.
    let s = ModelRef::Name("space_rendezvous".into()).compile().unwrap();
    let j = s.jacobian(&[0.0; 8]).unwrap();
    assert!(
        (j[(2, 3)] / 2.0 - 4.37535e-3).abs() < 1e-8,
        "2n = {}",
        j[(2, 3)]
    );
    // Thrust in N → kg·m/min² over 500 kg; w an acceleration by default, on the thrust with
    // disturbance_scale = 3600/500.
    assert!((j[(2, 4)] - 7.2).abs() < 1e-12 && (j[(3, 5)] - 7.2).abs() < 1e-12);
    assert_eq!(
        (j[(2, 6)], j[(3, 7)], j[(2, 7)], j[(3, 6)]),
        (1.0, 1.0, 0.0, 0.0)
    );
    let on_thrust = ModelRef::Builtin(
        serde_json::from_str(
            r#"{"builtin":"space_rendezvous","parameters":{"disturbance_scale":7.2}}"#,
        )
        .unwrap(),
    )
    .compile()
    .unwrap();
    let jt = on_thrust.jacobian(&[0.0; 8]).unwrap();
    assert!((jt[(2, 6)] - 7.2).abs() < 1e-12 && (jt[(3, 7)] - 7.2).abs() < 1e-12);
    // Van der Pol at (1, 2) with u = 0.5, w = 0: ẋ2 = (1 − 1)·2 − 1 + 0.5.
    let v = ModelRef::Name("vanderpol".into()).compile().unwrap();
    let mut o = vec![0.0; 2];
    v.f(&[1.0, 2.0], &[0.5], &[0.0], &mut o).unwrap();
    assert_eq!(o, vec![2.0, -0.5]);
}

/// Every ```json block of api/models.md is a valid model or simulation request.
#[test]
fn every_example_in_api_models_md_is_valid() {
    let doc =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/api/models.md")).unwrap();
    let mut blocks = Vec::new();
    let mut cur: Option<String> = None;
    for line in doc.lines() {
        match (&mut cur, line.trim_start()) {
            (None, l) if l.starts_with("```json") => cur = Some(String::new()),
            (Some(_), l) if l.starts_with("```") => blocks.push(cur.take().unwrap()),
            (Some(b), _) => {
                b.push_str(line);
                b.push('\n');
            }
            _ => {}
        }
    }
    assert!(blocks.len() >= 2);
    for b in blocks {
        if b.contains("\"x0\"") {
            let req: reachsynth::dynamics::SimulationRequest = serde_json::from_str(&b).unwrap();
            let r = req.run().unwrap();
            assert_eq!(r.t.len(), 11);
        } else {
            ExprModel::from_json(&b).unwrap();
        }
    }
}

#[test]
fn model_errors_name_equation_and_position() {
    let cases: &[(&str, &str)] = &[
        (
            r#"{"states":["x"],"dynamics":["x + y"]}"#,
            "dynamics[0] at character 4: unknown name `y`",
        ),
        (
            r#"{"states":["x","v"],"dynamics":["v","-x +"]}"#,
            "dynamics[1] at character 4",
        ),
        (
            r#"{"states":["x","x"],"dynamics":["x","x"]}"#,
            "states[1]: duplicate name `x`",
        ),
        (
            r#"{"states":["x"],"inputs":["x"],"dynamics":["x"]}"#,
            "inputs[0]: duplicate name `x`",
        ),
        (
            r#"{"states":["x"],"parameters":{"x":1},"dynamics":["x"]}"#,
            "parameters.x: duplicate",
        ),
        (
            r#"{"states":["x","y"],"dynamics":["x"]}"#,
            "dynamics: 1 equations for 2 states",
        ),
        (r#"{"states":[],"dynamics":[]}"#, "states: at least one"),
        (r#"{"states":["pi"],"dynamics":["1"]}"#, "reserved"),
        (r#"{"states":["sin"],"dynamics":["1"]}"#, "reserved"),
        (r#"{"states":["2x"],"dynamics":["1"]}"#, "not a valid name"),
        (
            r#"{"states":["x"],"dynamics":["x / 0"]}"#,
            "division by the constant zero",
        ),
        (r#"{"states":["x"],"dynamics":["log(0)"]}"#, "undefined"),
        (
            r#"{"states":["x"],"dynamics":["x"],"extra":1}"#,
            "unknown field `extra`",
        ),
        (
            r#"{"states":["x"],"definitions":["a == x"],"dynamics":["a"]}"#,
            "definitions[0] at character",
        ),
        (
            r#"{"states":["x"],"definitions":["x = 1"],"dynamics":["x"]}"#,
            "definitions[0]: duplicate",
        ),
        (
            r#"{"states":["x"],"definitions":["nothing"],"dynamics":["x"]}"#,
            "name = expression",
        ),
        (
            r#"{"states":["x"],"dynamics":["1e400"]}"#,
            "dynamics[0] at character 0",
        ),
    ];
    for (text, needle) in cases {
        let e = ExprModel::from_json(text).unwrap_err().to_string();
        assert!(
            e.contains(needle),
            "{text}: {e:?} does not contain {needle:?}"
        );
    }
    let many: Vec<String> = (0..101).map(|i| format!("x{i}")).collect();
    let spec = serde_json::json!({"states": many, "dynamics": many});
    assert!(
        ExprModel::from_json(&spec.to_string())
            .unwrap_err()
            .to_string()
            .contains("cap")
    );
    let long = "x+".repeat(6000) + "x";
    let spec = serde_json::json!({"states": ["x"], "dynamics": [long]});
    assert!(
        ExprModel::from_json(&spec.to_string())
            .unwrap_err()
            .to_string()
            .contains("longer")
    );
    // Built-in references.
    let bad: reachsynth::dynamics::ModelRef =
        serde_json::from_str(r#"{"builtin":"tanks","n":0}"#).unwrap();
    assert!(bad.compile().unwrap_err().to_string().contains("1 ≤ n"));
    let bad: reachsynth::dynamics::ModelRef =
        serde_json::from_str(r#"{"builtin":"vanderpol","parameters":{"nu":1}}"#).unwrap();
    assert!(
        bad.compile()
            .unwrap_err()
            .to_string()
            .contains("no parameter `nu`")
    );
    assert!(
        ModelRef::Name("nope".into())
            .compile()
            .unwrap_err()
            .to_string()
            .contains("unknown built-in")
    );
    assert!(
        serde_json::from_str::<reachsynth::dynamics::ModelRef>(r#"{"builtin":"vanderpol","x":1}"#)
            .is_err()
    );
    let over: ModelRef =
        serde_json::from_str(r#"{"builtin":"vanderpol","parameters":{"mu":2}}"#).unwrap();
    let m = over.compile().unwrap();
    let mut o = [0.0; 2];
    m.f(&[0.5, 1.0], &[0.0], &[0.0], &mut o).unwrap();
    assert_eq!(o[1], 2.0 * (1.0 - 0.25) - 0.5);
}

#[test]
fn abs_kink_gives_unbounded_second_derivative_enclosure() {
    let m = ExprModel::from_json(r#"{"states":["x"],"dynamics":["abs(x)"]}"#).unwrap();
    let h = m.hessians(&[0.3]).unwrap();
    assert_eq!(h[0][(0, 0)], 0.0);
    let across = m
        .hessians_interval(&[Interval::new(-0.1, 0.1).unwrap()])
        .unwrap();
    assert!(!across[0].get(0, 0).is_bounded());
    let away = m
        .hessians_interval(&[Interval::new(0.1, 0.2).unwrap()])
        .unwrap();
    assert_eq!(away[0].get(0, 0), Interval::ZERO);
    let j = m
        .jacobian_interval(&[Interval::new(-0.1, 0.1).unwrap()])
        .unwrap();
    assert_eq!(j.get(0, 0), Interval::UNIT);
}

#[test]
fn extended_state_models_for_closed_loops() {
    // [x; u; β] with zero derivatives for u and β; f and derivatives of the original embed.
    let base = ModelRef::Name("vanderpol".into()).compile().unwrap();
    let ext = ExprModel::from_spec(base.spec().extended(2).unwrap()).unwrap();
    let d = ext.dims();
    assert_eq!((d.states, d.inputs, d.disturbances), (5, 0, 1));
    assert_eq!(
        &ext.spec().states[2..],
        &["u".to_string(), "beta1".into(), "beta2".into()]
    );
    let z_ext = [1.2, -0.3, 0.7, 0.1, -0.4, 0.05];
    let z = [1.2, -0.3, 0.7, 0.05];
    let mut f_ext = vec![0.0; 5];
    let mut f = vec![0.0; 2];
    ext.f_z(&z_ext, &mut f_ext).unwrap();
    base.f_z(&z, &mut f).unwrap();
    assert_eq!(&f_ext[..2], &f[..]);
    assert_eq!(&f_ext[2..], &[0.0, 0.0, 0.0]);
    let (je, jb) = (ext.jacobian(&z_ext).unwrap(), base.jacobian(&z).unwrap());
    // ∂f/∂u of the base is ∂f/∂(state 3) of the extended model.
    assert_eq!(je[(1, 2)], jb[(1, 2)]);
    assert!(je.rows(2, 3).iter().all(|&v| v == 0.0));
    let clash =
        ExprModel::from_json(r#"{"states":["beta1"],"inputs":["u"],"dynamics":["u"]}"#).unwrap();
    assert!(clash.spec().extended(1).is_err());
}
