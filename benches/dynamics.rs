//! Dynamics benchmarks: `cargo bench --bench dynamics` (release profile).

use divan::{Bencher, black_box};
use reachsynth::dynamics::{
    ExprModel, IntegratorSettings, Model, ModelRef, PiecewiseConstant, random_piecewise_constant,
    simulate,
};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::{Interval, Set};

fn main() {
    divan::main();
}

fn model(name: &str) -> ExprModel {
    match name {
        "tanks8" => {
            ModelRef::Builtin(serde_json::from_str(r#"{"builtin":"tanks","n":8}"#).unwrap())
                .compile()
                .unwrap()
        }
        other => ModelRef::Name(other.into()).compile().unwrap(),
    }
}

/// A point inside every model's domain: velocities 20, tank levels 10.
fn point(m: &ExprModel) -> Vec<f64> {
    m.variable_names()
        .iter()
        .map(|n| {
            if n == "v" {
                20.0
            } else if n.starts_with('x') {
                10.0
            } else {
                0.1
            }
        })
        .collect()
}

const MODELS: [&str; 2] = ["bicycle", "tanks8"];

#[divan::bench(args = MODELS)]
fn f(bencher: Bencher, name: &str) {
    let m = model(name);
    let z = point(&m);
    let d = m.dims();
    let mut out = vec![0.0; d.states];
    bencher.bench_local(|| m.f_z(black_box(&z), &mut out).unwrap());
}

#[divan::bench(args = MODELS)]
fn jacobian(bencher: Bencher, name: &str) {
    let m = model(name);
    let z = point(&m);
    bencher.bench(|| m.jacobian(black_box(&z)).unwrap());
}

#[divan::bench(args = MODELS)]
fn hessians(bencher: Bencher, name: &str) {
    let m = model(name);
    let z = point(&m);
    bencher.bench(|| m.hessians(black_box(&z)).unwrap());
}

#[divan::bench(args = MODELS)]
fn hessians_interval(bencher: Bencher, name: &str) {
    let m = model(name);
    let zbox: Vec<Interval> = point(&m)
        .iter()
        .map(|&c| Interval::from_mid_rad(c, 0.05 * (1.0 + c.abs())).unwrap())
        .collect();
    bencher.bench(|| m.hessians_interval(black_box(&zbox)).unwrap());
}

#[divan::bench(args = MODELS)]
fn third_order_interval(bencher: Bencher, name: &str) {
    let m = model(name);
    let zbox: Vec<Interval> = point(&m)
        .iter()
        .map(|&c| Interval::from_mid_rad(c, 0.05 * (1.0 + c.abs())).unwrap())
        .collect();
    bencher.bench(|| m.third_order_interval(black_box(&zbox)).unwrap());
}

#[divan::bench(sample_count = 10)]
fn van_der_pol_1000_random_trajectories_1s(bencher: Bencher) {
    let m = model("vanderpol");
    let x0_set =
        Set::from_json(r#"{"type":"zonotope","center":[1.4,2.4],"generators":[[0.6,0],[0,0.6]]}"#)
            .unwrap();
    let u_set = Set::from_json(r#"{"type":"interval","lower":[-2],"upper":[2]}"#).unwrap();
    let w_set = Set::from_json(r#"{"type":"interval","lower":[-0.1],"upper":[0.1]}"#).unwrap();
    let mut rng = SplitMix64::new(1);
    let runs: Vec<(Vec<f64>, PiecewiseConstant, PiecewiseConstant)> = (0..1000)
        .map(|_| {
            let x0: Vec<f64> = x0_set.sample(&mut rng, 1, 0.3).unwrap()[0]
                .iter()
                .cloned()
                .collect();
            let u = random_piecewise_constant(&u_set, 0.0, 1.0, 7, 0.5, &mut rng).unwrap();
            let w = random_piecewise_constant(&w_set, 0.0, 1.0, 10, 0.5, &mut rng).unwrap();
            (x0, u, w)
        })
        .collect();
    let s = IntegratorSettings::default();
    bencher.bench(|| {
        for (x0, u, w) in &runs {
            black_box(simulate(&m, x0, u, w, 0.0, 1.0, &s).unwrap());
        }
    });
}

#[divan::bench(args = ["vanderpol", "bicycle", "robot_arm", "tanks8"])]
fn compile_model(bencher: Bencher, name: &str) {
    let spec = model(name).spec().clone();
    bencher.bench(|| ExprModel::from_spec(black_box(spec.clone())).unwrap());
}
