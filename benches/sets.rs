//! Set-library benchmarks: `cargo bench --bench sets` (release profile).

use divan::{Bencher, black_box};
use nalgebra::{DMatrix, DVector};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::{PolyZonotope, ReductionMethod, Zonotope};

fn main() {
    divan::main();
}

fn random_zonotope(seed: u64, n: usize, m: usize) -> Zonotope {
    let mut rng = SplitMix64::new(seed);
    Zonotope::new(
        DVector::from_fn(n, |_, _| rng.unit()),
        DMatrix::from_fn(n, m, |_, _| rng.unit()),
    )
    .unwrap()
}

const METHODS: [ReductionMethod; 3] = [
    ReductionMethod::Girard,
    ReductionMethod::Pca,
    ReductionMethod::Combastel,
];

// A 100-D zonotope with 1,000 generators already has order 10, so "reduce it to order 10"
// is a no-op; the two benchmarks below reduce it to order 5, and 2,000 generators to order 10.
#[divan::bench(args = METHODS)]
fn reduce_100d_1000_generators_to_order_5(bencher: Bencher, method: ReductionMethod) {
    let z = random_zonotope(1, 100, 1000);
    bencher.bench(|| black_box(&z).reduce(method, 5).unwrap());
}

#[divan::bench(args = METHODS)]
fn reduce_100d_2000_generators_to_order_10(bencher: Bencher, method: ReductionMethod) {
    let z = random_zonotope(1, 100, 2000);
    bencher.bench(|| black_box(&z).reduce(method, 10).unwrap());
}

#[divan::bench]
fn polyzonotope_quad_map_10d(bencher: Bencher) {
    // 10-D PZ with 10 dependent factors, 20 dependent and 5 independent generators, 10 outputs.
    let mut rng = SplitMix64::new(2);
    let (n, h, q, p) = (10, 20, 5, 10);
    let pz = PolyZonotope::new(
        DVector::from_fn(n, |_, _| rng.unit()),
        DMatrix::from_fn(n, h, |_, _| rng.unit()),
        DMatrix::from_fn(n, q, |_, _| 0.1 * rng.unit()),
        DMatrix::from_fn(p, h, |_, _| rng.below(3) as u32),
        reachsynth::sets::polyzonotope::fresh_ids(p),
    )
    .unwrap();
    let mats: Vec<DMatrix<f64>> = (0..n)
        .map(|_| DMatrix::from_fn(n, n, |_, _| rng.unit()))
        .collect();
    bencher.bench(|| black_box(&pz).quad_map(&mats).unwrap());
}

#[divan::bench]
fn point_in_zonotope_lp_20d_100_generators(bencher: Bencher) {
    let z = random_zonotope(3, 20, 100);
    let mut rng = SplitMix64::new(4);
    let p = z.sample(&mut rng, 1).pop().unwrap();
    bencher.bench(|| black_box(&z).contains_point(&p).unwrap());
}

#[divan::bench]
fn zonotope_in_zonotope_lp_4d(bencher: Bencher) {
    let outer = random_zonotope(5, 4, 12);
    let inner = Zonotope::new(outer.center().clone(), outer.generators() * 0.5).unwrap();
    bencher.bench(|| black_box(&inner).is_subset_of_zonotope_lp(&outer).unwrap());
}
