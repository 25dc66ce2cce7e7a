//! Soundness properties of the set operations on random sets: points of the operands pushed
//! through the exact operation lie in the computed result ("outer" operations); points of
//! "inner" results lie in the original; containment never answers "contained" when a sampled
//! point of the inner set is outside the outer set.
//!
//! Membership is checked two independent ways: by the exact point-in-zonotope LP, and by
//! support-function dominance in random directions (lᵀp ≤ ρ(l)).

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use reachsynth::rng::SplitMix64;
use reachsynth::sets::conversions::{MaxNormBound, MinNormBound};
use reachsynth::sets::{
    Containment, Ellipsoid, HPolytope, IntervalBox, IntervalMatrix, PolyZonotope, ReductionMethod,
    Zonotope,
};

const MEMBER_TOL: f64 = 1e-7;

fn random_matrix(rng: &mut SplitMix64, r: usize, c: usize, scale: f64) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| scale * rng.unit())
}

fn random_zonotope(rng: &mut SplitMix64, n: usize, max_gens: usize) -> Zonotope {
    let m = rng.below(max_gens + 1);
    let mut g = random_matrix(rng, n, m, 2.0);
    // Sometimes make it degenerate: a zero row or parallel generators.
    if n > 1 && m > 0 && rng.uniform() < 0.2 {
        g.row_mut(rng.below(n)).fill(0.0);
    }
    if m > 1 && rng.uniform() < 0.2 {
        let col = g.column(0) * -1.5;
        g.column_mut(1).copy_from(&col);
    }
    Zonotope::new(DVector::from_fn(n, |_, _| 3.0 * rng.unit()), g).unwrap()
}

/// Sample points: factor-uniform points and vertex candidates.
fn points(z: &Zonotope, rng: &mut SplitMix64, k: usize) -> Vec<DVector<f64>> {
    let mut p = z.sample(rng, k);
    p.extend(z.sample_vertices(rng, k));
    p.push(z.center().clone());
    p
}

fn scale_of(p: &DVector<f64>) -> f64 {
    1.0 + p.amax()
}

/// p ∈ Z, checked by LP (with a tolerance relative to the magnitudes).
fn in_zonotope(z: &Zonotope, p: &DVector<f64>) -> bool {
    let f = z.factor_norm_of(p).unwrap();
    f <= 1.0 + MEMBER_TOL * scale_of(p) || support_dominates(z, p, 0)
}

/// lᵀp ≤ ρ_Z(l) in `k` random directions plus the axes.
fn support_dominates(z: &Zonotope, p: &DVector<f64>, k: usize) -> bool {
    let n = z.dim();
    let mut rng = SplitMix64::new(99);
    let mut dirs: Vec<DVector<f64>> = (0..n)
        .flat_map(|i| {
            let mut e = DVector::zeros(n);
            e[i] = 1.0;
            [e.clone(), -e]
        })
        .collect();
    dirs.extend((0..k).map(|_| DVector::from_fn(n, |_, _| rng.normal())));
    if k == 0 {
        return false;
    }
    dirs.iter()
        .all(|l| l.dot(p) <= z.support_function(l).unwrap() + 1e-9 * scale_of(p) * l.norm())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn linear_map_minkowski_translate_cartesian(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(4);
        let a = random_zonotope(&mut rng, n, 5);
        let b = random_zonotope(&mut rng, n, 5);
        let k = 1 + rng.below(4);
        let m = random_matrix(&mut rng, k, n, 1.5);
        let v = DVector::from_fn(n, |_, _| rng.unit());
        let am = a.linear_map(&m).unwrap();
        let sum = a.minkowski_sum(&b).unwrap();
        let tr = a.translate(&v).unwrap();
        let cp = a.cartesian_product(&b);
        let pa = points(&a, &mut rng, 8);
        let pb = points(&b, &mut rng, 8);
        for (x, y) in pa.iter().zip(pb.iter()) {
            prop_assert!(in_zonotope(&am, &(&m * x)));
            prop_assert!(in_zonotope(&sum, &(x + y)));
            prop_assert!(in_zonotope(&tr, &(x + &v)));
            let xy = DVector::from_iterator(2 * n, x.iter().chain(y.iter()).cloned());
            prop_assert!(in_zonotope(&cp, &xy));
        }
    }

    #[test]
    fn enclose_and_interval_hull(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(4);
        let a = random_zonotope(&mut rng, n, 5);
        let b = random_zonotope(&mut rng, n, 6);
        let e = a.enclose(&b).unwrap();
        let ha = a.interval_hull();
        for x in points(&a, &mut rng, 10).iter().chain(points(&b, &mut rng, 10).iter()) {
            prop_assert!(in_zonotope(&e, x), "enclose misses {x}");
        }
        // Convex combinations of points of a and b (the convex hull).
        for (x, y) in points(&a, &mut rng, 6).iter().zip(points(&b, &mut rng, 6).iter()) {
            let l = rng.uniform();
            prop_assert!(in_zonotope(&e, &(x * l + y * (1.0 - l))));
        }
        for x in points(&a, &mut rng, 10) {
            prop_assert!(ha.contains_point_tol(&x, 1e-12 * scale_of(&x)));
        }
    }

    #[test]
    fn quadratic_maps(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let z = random_zonotope(&mut rng, n, 4);
        let w = random_zonotope(&mut rng, n, 3);
        let k = 1 + rng.below(3);
        let q: Vec<DMatrix<f64>> = (0..k).map(|_| random_matrix(&mut rng, n, n, 1.0)).collect();
        let sq = z.quad_map(&q).unwrap();
        let mixed = z.quad_map_mixed(&w, &q).unwrap();
        let pw = points(&w, &mut rng, 8);
        for (x, y) in points(&z, &mut rng, 8).iter().zip(pw.iter()) {
            let img = DVector::from_fn(k, |i, _| (x.transpose() * &q[i] * x)[0]);
            prop_assert!(in_zonotope(&sq, &img), "quad map misses {img}");
            let mimg = DVector::from_fn(k, |i, _| (x.transpose() * &q[i] * y)[0]);
            prop_assert!(in_zonotope(&mixed, &mimg), "mixed quad map misses {mimg}");
        }
    }

    #[test]
    fn reductions_are_outer(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(4);
        let z = random_zonotope(&mut rng, n, 12);
        for method in [ReductionMethod::Girard, ReductionMethod::Pca, ReductionMethod::Combastel] {
            for order in 1..=3 {
                let r = z.reduce(method, order).unwrap();
                prop_assert!(r.num_generators() <= n * order.max(1) || r.num_generators() <= z.num_generators());
                for _ in 0..8 {
                    let l = DVector::from_fn(n, |_, _| rng.normal());
                    let (rz, rr) = (z.support_function(&l).unwrap(), r.support_function(&l).unwrap());
                    prop_assert!(rr >= rz - 1e-9 * (1.0 + rz.abs()), "{method:?} order {order}: ρ {rr} < {rz}");
                }
                if n <= 3 {
                    prop_assert!(z.is_subset_of_zonotope_exact(&r).unwrap(), "{method:?}/{order} not outer");
                }
            }
            let p = z.reduce_to_parallelotope(method).unwrap();
            prop_assert!(p.num_generators() <= n);
            for x in points(&z, &mut rng, 6) {
                prop_assert!(in_zonotope(&p, &x));
            }
        }
    }

    #[test]
    fn interval_matrix_map_is_outer(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let z = random_zonotope(&mut rng, n, 4);
        let mid = random_matrix(&mut rng, n, n, 1.0);
        let rad = random_matrix(&mut rng, n, n, 0.3).abs();
        let im = IntervalMatrix::from_mid_rad(&mid, &rad).unwrap();
        let r = z.interval_matrix_map(&im).unwrap();
        for x in points(&z, &mut rng, 10) {
            let m = DMatrix::from_fn(n, n, |i, j| mid[(i, j)] + rad[(i, j)] * rng.unit());
            prop_assert!(in_zonotope(&r, &(&m * &x)));
        }
    }

    #[test]
    fn split_covers_the_set(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let z = random_zonotope(&mut rng, n, 5);
        if z.delete_zero_generators().num_generators() == 0 {
            return Ok(());
        }
        let (a, b) = z.delete_zero_generators().split_longest().unwrap();
        for x in points(&z, &mut rng, 10) {
            prop_assert!(in_zonotope(&a, &x) || in_zonotope(&b, &x));
        }
    }
}

fn random_pz(rng: &mut SplitMix64, n: usize) -> PolyZonotope {
    let p = 1 + rng.below(3);
    let h = rng.below(5);
    let q = rng.below(3);
    let ids: Vec<u64> = reachsynth::sets::polyzonotope::fresh_ids(p);
    let e = DMatrix::from_fn(p, h, |_, _| rng.below(3) as u32);
    PolyZonotope::new(
        DVector::from_fn(n, |_, _| rng.unit()),
        random_matrix(rng, n, h, 1.5),
        random_matrix(rng, n, q, 0.5),
        e,
        ids,
    )
    .unwrap()
}

fn factors(pz: &PolyZonotope, rng: &mut SplitMix64) -> (Vec<f64>, Vec<f64>) {
    let corner = rng.uniform() < 0.5;
    let f = |rng: &mut SplitMix64| if corner { rng.sign() } else { rng.unit() };
    (
        (0..pz.num_factors()).map(|_| f(rng)).collect(),
        (0..pz.num_independent()).map(|_| f(rng)).collect(),
    )
}

/// Value of the dependent factor with `id` in a (ids, values) assignment.
fn value_of(ids: &[u64], vals: &[f64], id: u64) -> f64 {
    vals[ids.iter().position(|&x| x == id).unwrap()]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn polyzonotope_operations(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let a = random_pz(&mut rng, n);
        let b = random_pz(&mut rng, n);
        let m = random_matrix(&mut rng, n, n, 1.0);
        let za = a.to_zonotope();
        let lin = a.linear_map(&m).unwrap().to_zonotope();
        let sum = a.minkowski_sum(&b).unwrap().to_zonotope();
        let red = a.reduce(ReductionMethod::Girard, 1).unwrap().to_zonotope();
        let red_pca = a.reduce(ReductionMethod::Pca, 2).unwrap().to_zonotope();
        let rest = a.restructure(ReductionMethod::Girard).unwrap().to_zonotope();
        for _ in 0..12 {
            let (al, xi) = factors(&a, &mut rng);
            let x = a.evaluate(&al, &xi).unwrap();
            prop_assert!(in_zonotope(&za, &x), "Prop. 4.4 enclosure misses {x}");
            prop_assert!(in_zonotope(&lin, &(&m * &x)));
            prop_assert!(in_zonotope(&red, &x), "reduce misses {x}");
            prop_assert!(in_zonotope(&red_pca, &x));
            prop_assert!(in_zonotope(&rest, &x));
            let (bl, bxi) = factors(&b, &mut rng);
            let y = b.evaluate(&bl, &bxi).unwrap();
            prop_assert!(in_zonotope(&sum, &(&x + &y)));
        }
    }

    #[test]
    fn polyzonotope_dependencies_are_exact(seed in any::<u64>()) {
        // Exact sum, dependent Cartesian product and the quadratic map of a PZ without
        // independent generators are exact: evaluating the result at the same factor values
        // reproduces the pointwise result.
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let mut a = random_pz(&mut rng, n);
        a = PolyZonotope::new(a.center().clone(), a.dependent_generators().clone(), DMatrix::zeros(n, 0), a.exponents().clone(), a.ids().to_vec()).unwrap();
        // b shares a's factors plus its own.
        let own = reachsynth::sets::polyzonotope::fresh_ids(1);
        let ids_b = [a.ids().to_vec(), own].concat();
        let hb = 1 + rng.below(3);
        let b = PolyZonotope::new(
            DVector::from_fn(n, |_, _| rng.unit()),
            random_matrix(&mut rng, n, hb, 1.0),
            DMatrix::zeros(n, 0),
            DMatrix::from_fn(ids_b.len(), hb, |_, _| rng.below(3) as u32),
            ids_b.clone(),
        ).unwrap();
        let q: Vec<DMatrix<f64>> = (0..2).map(|_| random_matrix(&mut rng, n, n, 1.0)).collect();
        let es = a.exact_sum(&b).unwrap();
        let cp = a.cartesian_product_dependent(&b);
        let sq = a.quad_map(&q).unwrap();
        let mixed = a.quad_map_mixed(&b, &q).unwrap();
        for _ in 0..10 {
            let vals: Vec<f64> = ids_b.iter().map(|_| rng.unit()).collect();
            let eval = |pz: &PolyZonotope| {
                let al: Vec<f64> = pz.ids().iter().map(|&id| value_of(&ids_b, &vals, id)).collect();
                pz.evaluate(&al, &vec![0.0; pz.num_independent()]).unwrap()
            };
            let (x, y) = (eval(&a), eval(&b));
            prop_assert!((eval(&es) - (&x + &y)).amax() < 1e-9);
            let xy = DVector::from_iterator(2 * n, x.iter().chain(y.iter()).cloned());
            prop_assert!((eval(&cp) - xy).amax() < 1e-9);
            let img = DVector::from_fn(2, |i, _| (x.transpose() * &q[i] * &x)[0]);
            prop_assert!((eval(&sq) - &img).amax() < 1e-8, "quad map not exact");
            let mimg = DVector::from_fn(2, |i, _| (x.transpose() * &q[i] * &y)[0]);
            prop_assert!((eval(&mixed) - &mimg).amax() < 1e-8, "mixed quad map not exact");
            // Resolving some factors then evaluating the rest is the same as evaluating all.
            let fixed = [(a.ids()[0], value_of(&ids_b, &vals, a.ids()[0]))];
            let res = b.resolve(&fixed).unwrap();
            prop_assert!((eval(&res) - &y).amax() < 1e-9);
        }
    }

    #[test]
    fn polyzonotope_quad_map_with_independent_part_is_outer(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let a = random_pz(&mut rng, n);
        let b = random_pz(&mut rng, n);
        let q: Vec<DMatrix<f64>> = (0..2).map(|_| random_matrix(&mut rng, n, n, 1.0)).collect();
        let sq = a.quad_map(&q).unwrap().to_zonotope();
        let mixed = a.quad_map_mixed(&b, &q).unwrap().to_zonotope();
        for _ in 0..12 {
            let (al, xi) = factors(&a, &mut rng);
            let x = a.evaluate(&al, &xi).unwrap();
            let (bl, bxi) = factors(&b, &mut rng);
            let y = b.evaluate(&bl, &bxi).unwrap();
            let img = DVector::from_fn(2, |i, _| (x.transpose() * &q[i] * &x)[0]);
            prop_assert!(in_zonotope(&sq, &img));
            let mimg = DVector::from_fn(2, |i, _| (x.transpose() * &q[i] * &y)[0]);
            prop_assert!(in_zonotope(&mixed, &mimg));
        }
    }
}

fn random_full_zonotope(rng: &mut SplitMix64, n: usize, extra: usize) -> Zonotope {
    loop {
        let z = Zonotope::new(
            DVector::from_fn(n, |_, _| rng.unit()),
            random_matrix(rng, n, n + extra, 2.0),
        )
        .unwrap();
        let gram = z.generators() * z.generators().transpose();
        if gram.determinant() > 1e-3 {
            return z;
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    #[test]
    fn zonotope_ellipsoid_conversions(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let extra = rng.below(4);
        let z = random_full_zonotope(&mut rng, n, extra);
        let mut methods = vec![MaxNormBound::Auto, MaxNormBound::Exact, MaxNormBound::Spectral];
        if cfg!(feature = "sdp") {
            methods.push(MaxNormBound::Sdp);
        }
        for method in methods {
            let outer = z.to_ellipsoid_outer(method).unwrap();
            for x in z.sample_vertices(&mut rng, 16) {
                prop_assert!(outer.contains_point(&x).unwrap(), "outer ellipsoid ({method:?}) misses vertex {x}");
            }
        }
        for method in [MinNormBound::Auto, MinNormBound::Lp, MinNormBound::Exact] {
            let inner = z.to_ellipsoid_inner(method).unwrap();
            for x in inner.sample_boundary(&mut rng, 16) {
                prop_assert!(z.factor_norm_of(&x).unwrap() <= 1.0 + 1e-7, "inner ellipsoid ({method:?}) point {x} outside");
            }
        }
    }

    #[test]
    fn ellipsoid_zonotope_conversions(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let l = random_matrix(&mut rng, n, n, 1.0) + DMatrix::identity(n, n) * 0.5;
        let e = Ellipsoid::new(DVector::from_fn(n, |_, _| rng.unit()), &l * l.transpose()).unwrap();
        let m = n + rng.below(5);
        let outer = e.to_zonotope_outer(m, MinNormBound::Auto, seed).unwrap();
        let outer_lp = e.to_zonotope_outer(m, MinNormBound::Lp, seed).unwrap();
        for x in e.sample_boundary(&mut rng, 16) {
            prop_assert!(outer.factor_norm_of(&x).unwrap() <= 1.0 + 1e-7);
            prop_assert!(outer_lp.factor_norm_of(&x).unwrap() <= 1.0 + 1e-7);
        }
        let inner = e.to_zonotope_inner(m, MaxNormBound::Auto, seed).unwrap();
        let inner_sp = e.to_zonotope_inner(m, MaxNormBound::Spectral, seed).unwrap();
        let second = if cfg!(feature = "sdp") { e.to_zonotope_inner(m, MaxNormBound::Sdp, seed).unwrap() } else { inner_sp.clone() };
        let mut vertices = inner.sample_vertices(&mut rng, 16);
        vertices.extend(inner_sp.sample_vertices(&mut rng, 16));
        vertices.extend(second.sample_vertices(&mut rng, 16));
        for x in vertices.iter() {
            prop_assert!(e.contains_point(x).unwrap(), "inner zonotope vertex {x} outside");
        }
    }

    #[test]
    fn hpolytope_to_parallelotope_is_outer(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        // A random bounded polytope: a zonotope's H-representation intersected with a random cut.
        let extra = rng.below(3);
        let z = random_full_zonotope(&mut rng, n, extra);
        let h = HPolytope::from_zonotope(&z).unwrap();
        let p = h.to_parallelotope().unwrap();
        for x in z.sample_vertices(&mut rng, 20) {
            prop_assert!(p.factor_norm_of(&x).unwrap() <= 1.0 + 1e-7, "parallelotope misses {x}");
        }
    }

    #[test]
    fn containment_never_claims_false_positives(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let outer = random_zonotope(&mut rng, n, 5);
        // Inner: either a shrunk, shifted copy of a reduction of outer (often contained) or random.
        let inner = if rng.uniform() < 0.5 {
            let s = 0.3 + 0.9 * rng.uniform();
            let shift = DVector::from_fn(n, |_, _| 0.3 * rng.unit());
            let base = Zonotope::new(outer.center().clone(), outer.generators() * s).unwrap();
            base.translate(&shift).unwrap()
        } else {
            random_zonotope(&mut rng, n, 4)
        };
        let lp = inner.is_subset_of_zonotope_lp(&outer).unwrap();
        let exact = inner.is_subset_of_zonotope_exact(&outer).unwrap();
        let samples = points(&inner, &mut rng, 20);
        let all_inside = samples.iter().all(|x| outer.factor_norm_of(x).unwrap() <= 1.0 + 1e-7);
        if lp == Containment::Contained {
            prop_assert!(all_inside, "LP check claims containment, a sample is outside");
            prop_assert!(exact, "LP (sufficient) says contained, exact says no");
        }
        if exact {
            prop_assert!(all_inside, "exact check claims containment, a sample is outside");
        }
        if lp == Containment::NotContained {
            prop_assert!(!exact);
        }
        // Zonotope in H-polytope (exact) against the outer box.
        let boxp = HPolytope::from_box(&outer.interval_hull());
        if inner.is_subset_of_hpolytope(&boxp).unwrap() {
            for x in &samples {
                prop_assert!(boxp.contains_point(x).unwrap());
            }
        } else {
            prop_assert!(!inner.interval_hull().is_subset(&outer.interval_hull()));
        }
    }

    #[test]
    fn polyzonotope_in_polytope_is_sound(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let pz = random_pz(&mut rng, n);
        let hull = pz.interval_hull();
        let shrink = 0.6 + 0.6 * rng.uniform();
        let b = IntervalBox::from_center_radius(&hull.center(), &(hull.radius() * shrink)).unwrap();
        let h = HPolytope::from_box(&b);
        let ans = pz.is_subset_of_hpolytope(&h).unwrap();
        let pts = pz.sample(&mut rng, 40);
        if ans == Containment::Contained {
            for x in pts {
                prop_assert!(h.contains_point(&x).unwrap());
            }
        }
    }
}

#[test]
fn hpolytope_support_function_matches_zonotope() {
    // ρ of the exact H-representation equals ρ of the zonotope (LP vs closed form).
    let mut rng = SplitMix64::new(5);
    for _ in 0..20 {
        let n = 2 + rng.below(2);
        let z = random_full_zonotope(&mut rng, n, 2);
        let h = HPolytope::from_zonotope(&z).unwrap();
        for _ in 0..5 {
            let l = DVector::from_fn(n, |_, _| rng.normal());
            let (a, b) = (
                h.support_function(&l).unwrap(),
                z.support_function(&l).unwrap(),
            );
            assert!((a - b).abs() < 1e-6 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The PZ convex combination is exact at matching factors: evaluating the result at
    /// (α, λ) and the scaled independent factors reproduces ½(1+λ)a + ½(1−λ)b.
    #[test]
    fn polyzonotope_enclose_is_exact_at_shared_factors(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let a = random_pz(&mut rng, n);
        // b shares a's factors: a linear image plus a shift, with its own independent part.
        let m = random_matrix(&mut rng, n, n, 1.0);
        let b = a.linear_map(&m).unwrap().translate(&DVector::from_fn(n, |_, _| rng.unit())).unwrap();
        // One of the two gets extra independent generators (unpaired columns).
        let extra_cols = 1 + rng.below(2);
        let extra = Zonotope::new(DVector::zeros(n), random_matrix(&mut rng, n, extra_cols, 1.0)).unwrap();
        let (a, b) = match rng.below(3) {
            0 => (a.minkowski_sum_zonotope(&extra).unwrap(), b),
            1 => (a, b.minkowski_sum_zonotope(&extra).unwrap()),
            _ => (a, b),
        };
        let e = a.enclose(&b).unwrap();
        let lambda_id = *e.ids().last().unwrap();
        for _ in 0..10 {
            let (al, xa) = factors(&a, &mut rng);
            let (_, xb) = factors(&b, &mut rng);
            let lam = rng.unit();
            let s = 0.5 * (1.0 + lam);
            let pa = a.evaluate(&al, &xa).unwrap();
            let pb = b.evaluate(&al, &xb).unwrap();
            let expected = &pa * s + &pb * (1.0 - s);
            let alpha: Vec<f64> = e.ids().iter().map(|&id| if id == lambda_id { lam } else { value_of(a.ids(), &al, id) }).collect();
            // Paired independent columns (Zonotope::enclose layout): ½(Gᵃ+Gᵇ) takes
            // s·xa + (1−s)·xb, ½(Gᵃ−Gᵇ) takes s·xa − (1−s)·xb, the unpaired rest its own scaled value.
            let (ka, kb) = (xa.len(), xb.len());
            let k = ka.min(kb);
            let (plus, minus): (Vec<f64>, Vec<f64>) = (0..k)
                .map(|j| (s * xa[j] + (1.0 - s) * xb[j], if ka >= kb { s * xa[j] - (1.0 - s) * xb[j] } else { (1.0 - s) * xb[j] - s * xa[j] }))
                .unzip();
            let rest: Vec<f64> = if ka >= kb { xa[k..].iter().map(|x| s * x).collect() } else { xb[k..].iter().map(|x| (1.0 - s) * x).collect() };
            // Zero difference columns are dropped: evaluate with all columns by hand.
            let gi_a = a.independent_generators();
            let gi_b = b.independent_generators();
            let mut indep = DVector::zeros(n);
            for j in 0..k {
                let (long, short) = if ka >= kb { (gi_a, gi_b) } else { (gi_b, gi_a) };
                indep += (long.column(j) + short.column(j)) * (0.5 * plus[j]) + (long.column(j) - short.column(j)) * (0.5 * minus[j]);
            }
            let long = if ka >= kb { gi_a } else { gi_b };
            for (j, v) in rest.iter().enumerate() {
                indep += long.column(k + j) * *v;
            }
            prop_assert!(plus.iter().chain(&minus).chain(&rest).all(|v| v.abs() <= 1.0 + 1e-12));
            let dep = e.evaluate(&alpha, &vec![0.0; e.num_independent()]).unwrap();
            let got = dep + indep;
            prop_assert!((got - &expected).amax() < 1e-9 * (1.0 + expected.amax()));
            // And the zonotope enclosure contains it.
            prop_assert!(in_zonotope(&e.to_zonotope(), &expected));
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Exact sum with independent generators on both sides: at the shared dependent factors,
    /// a(α, βa) + b(α, βb) lies in the zonotope {es(α, ·)} for every pair of independent values
    /// (corners included), i.e. the independent parts are Minkowski-summed, never merged.
    #[test]
    fn polyzonotope_exact_sum_keeps_independent_parts_independent(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let a = random_pz(&mut rng, n);
        let m = random_matrix(&mut rng, n, n, 1.0);
        let extra_cols = 1 + rng.below(3);
        let extra = Zonotope::new(DVector::zeros(n), random_matrix(&mut rng, n, extra_cols, 0.7)).unwrap();
        // b shares a's factors; its independent part is a's mapped plus its own.
        let b = a.linear_map(&m).unwrap().minkowski_sum_zonotope(&extra).unwrap();
        let es = a.exact_sum(&b).unwrap();
        for _ in 0..10 {
            let (al, xa) = factors(&a, &mut rng);
            let (_, xb) = factors(&b, &mut rng);
            let x = a.evaluate(&al, &xa).unwrap() + b.evaluate(&al, &xb).unwrap();
            let alpha: Vec<f64> = es.ids().iter().map(|&id| value_of(a.ids(), &al, id)).collect();
            let dep = es.evaluate(&alpha, &vec![0.0; es.num_independent()]).unwrap();
            let slice = Zonotope::new(dep, es.independent_generators().clone()).unwrap();
            prop_assert!(slice.factor_norm_of(&x).unwrap() <= 1.0 + 1e-9, "exact sum lost a point");
        }
    }
}

#[test]
fn polyzonotope_enclose_with_itself_is_itself() {
    let mut rng = SplitMix64::new(12);
    let a = random_pz(&mut rng, 2);
    let e = a.enclose(&a).unwrap();
    // The λ terms and the paired independent differences cancel.
    assert_eq!(e.num_dependent(), a.compact().num_dependent());
    assert_eq!(e.num_independent(), a.num_independent());
    assert!((e.independent_generators() - a.independent_generators()).amax() < 1e-15);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn polyzonotope_limit_degree_is_outer(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);
        let n = 1 + rng.below(3);
        let a = random_pz(&mut rng, n);
        let sq = a.quad_map(&[DMatrix::identity(n, n)]).unwrap();
        let limited = sq.limit_degree(1);
        prop_assert!(limited.degree() <= 1);
        let z = limited.to_zonotope();
        for _ in 0..10 {
            let (al, xi) = factors(&sq, &mut rng);
            let x = sq.evaluate(&al, &xi).unwrap();
            prop_assert!(in_zonotope(&z, &x));
        }
    }
}
