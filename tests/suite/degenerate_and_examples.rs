//! Degenerate sets (points, flat sets, 1-D) and the thesis' worked examples.

use nalgebra::{DMatrix, DVector};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::conversions::{MaxNormBound, MinNormBound};
use reachsynth::sets::{
    Containment, Ellipsoid, HPolytope, IntervalBox, PolyZonotope, ReductionMethod, Zonotope,
};

fn v(x: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(x)
}

#[test]
fn example_2_5_nonconvex_polyzonotope() {
    // ⟨0, [[1,2,1],[2,1,0]], 0, [[1,0,2],[0,1,0]]⟩ = {[1,2]β₁ + [2,1]β₂ + [1,0]β₁²}.
    let pz = PolyZonotope::new(
        DVector::zeros(2),
        DMatrix::from_row_slice(2, 3, &[1.0, 2.0, 1.0, 2.0, 1.0, 0.0]),
        DMatrix::zeros(2, 0),
        DMatrix::from_row_slice(2, 3, &[1, 0, 2, 0, 1, 0]),
        vec![9001, 9002],
    )
    .unwrap();
    // Prop. 4.4: centre (0.5, 0), generators [1,2], [2,1], [0.5,0] → box [−3, 4] × [−3, 3].
    let h = pz.interval_hull();
    assert_eq!(h.lower().as_slice(), &[-3.0, -3.0]);
    assert_eq!(h.upper().as_slice(), &[4.0, 3.0]);
    // The top corner is attained (β = (1, 1)); the true minimum of x₁ is −2.25 at β₁ = −½.
    assert_eq!(
        pz.evaluate(&[1.0, 1.0], &[]).unwrap().as_slice(),
        &[4.0, 3.0]
    );
    let mut rng = SplitMix64::new(3);
    let min_x1 = pz
        .sample(&mut rng, 20_000)
        .iter()
        .map(|p| p[0])
        .fold(f64::INFINITY, f64::min);
    assert!(
        (-2.25 - 1e-12..-2.2).contains(&min_x1),
        "sampled min {min_x1}"
    );
    // On the line x₂ = 2β₁ + β₂ = 0 we have β₂ = −2β₁, |β₁| ≤ ½, so x₁ = β₁² − 3β₁ ranges
    // over [−1.25, 1.75]: (1.75, 0) is in the set, (1.9, 0) is not, although the Prop. 4.4
    // enclosure contains it.
    let reachable_at_x2_zero = |x1: f64| {
        (0..=2000).any(|k| {
            let b1 = -0.5 + k as f64 / 2000.0;
            (b1 * b1 - 3.0 * b1 - x1).abs() < 2e-3
        })
    };
    assert!(reachable_at_x2_zero(1.75));
    assert!(!reachable_at_x2_zero(1.9));
}

#[test]
fn points_as_sets() {
    let p = Zonotope::point(v(&[1.0, 2.0])).unwrap();
    let q = Zonotope::point(v(&[1.0, 2.0])).unwrap();
    assert!(p.is_subset_of_zonotope_exact(&q).unwrap());
    assert_eq!(
        p.is_subset_of_zonotope_lp(&q).unwrap(),
        Containment::Contained
    );
    let r = Zonotope::point(v(&[1.0, 2.0 + 1e-6])).unwrap();
    assert!(!r.is_subset_of_zonotope_exact(&q).unwrap());
    assert_eq!(
        r.is_subset_of_zonotope_lp(&q).unwrap(),
        Containment::NotContained
    );
    // A point in a full set and vice versa.
    let big = Zonotope::from_columns(&[0.0, 0.0], &[&[2.0, 0.0], &[0.0, 3.0]]).unwrap();
    assert!(p.is_subset_of_zonotope_exact(&big).unwrap());
    assert!(!big.is_subset_of_zonotope_exact(&p).unwrap());
    assert_eq!(
        big.is_subset_of_zonotope_lp(&p).unwrap(),
        Containment::NotContained
    );
    // Conversions of a point are the point.
    let e = p.to_ellipsoid_outer(MaxNormBound::Auto).unwrap();
    assert_eq!(e.shape(), &DMatrix::zeros(2, 2));
    assert!(e.contains_point(&v(&[1.0, 2.0])).unwrap());
    assert!(!e.contains_point(&v(&[1.0, 2.1])).unwrap());
    let h = HPolytope::from_zonotope(&p).unwrap();
    assert!(h.contains_point(&v(&[1.0, 2.0])).unwrap());
    assert!(!h.contains_point(&v(&[1.0, 2.01])).unwrap());
    assert_eq!(p.reduce(ReductionMethod::Pca, 1).unwrap(), p);
    assert_eq!(p.polygon((0, 1)).unwrap(), vec![[1.0, 2.0]]);
}

#[test]
fn flat_sets_convert_and_contain_correctly() {
    // A 2-D disc-like zonotope lying in the plane x₃ = 1 of R³.
    let flat = Zonotope::from_columns(
        &[0.0, 0.0, 1.0],
        &[&[1.0, 0.0, 0.0], &[0.0, 1.0, 0.0], &[1.0, 1.0, 0.0]],
    )
    .unwrap();
    let outer = flat.to_ellipsoid_outer(MaxNormBound::Auto).unwrap();
    let inner = flat.to_ellipsoid_inner(MinNormBound::Auto).unwrap();
    let mut rng = SplitMix64::new(4);
    for x in flat.sample_vertices(&mut rng, 32) {
        assert!(outer.contains_point(&x).unwrap(), "outer misses vertex {x}");
    }
    for x in inner.sample_boundary(&mut rng, 32) {
        assert!(flat.contains_point(&x).unwrap(), "inner point {x} outside");
        assert!((x[2] - 1.0).abs() < 1e-12);
    }
    assert!(!outer.contains_point(&v(&[0.0, 0.0, 1.001])).unwrap());
    // Containment of a flat set in a full one and of a full one in a flat one.
    let cube = IntervalBox::from_slices(&[-2.0, -2.0, 0.0], &[2.0, 2.0, 2.0])
        .unwrap()
        .to_zonotope();
    assert!(flat.is_subset_of_zonotope_exact(&cube).unwrap());
    assert_eq!(
        flat.is_subset_of_zonotope_lp(&cube).unwrap(),
        Containment::Contained
    );
    assert!(!cube.is_subset_of_zonotope_exact(&flat).unwrap());
    assert_eq!(
        cube.is_subset_of_zonotope_lp(&flat).unwrap(),
        Containment::NotContained
    );
    // A slightly tilted copy is not in the flat set.
    let tilted = Zonotope::from_columns(&[0.0, 0.0, 1.0], &[&[0.5, 0.0, 1e-6]]).unwrap();
    assert!(!tilted.is_subset_of_zonotope_exact(&flat).unwrap());
    let inside = Zonotope::from_columns(&[0.0, 0.0, 1.0], &[&[0.5, 0.0, 0.0]]).unwrap();
    assert!(inside.is_subset_of_zonotope_exact(&flat).unwrap());
    // Flat zonotope in an H-polytope with an equality-like slab.
    let slab = HPolytope::from_rows(2, 3, &[0.0, 0.0, 1.0, 0.0, 0.0, -1.0], &[1.0, -1.0]).unwrap();
    assert!(flat.is_subset_of_hpolytope(&slab).unwrap());
    assert!(!cube.is_subset_of_hpolytope(&slab).unwrap());
}

#[test]
fn one_dimensional_sets() {
    let a = Zonotope::from_columns(&[1.0], &[&[0.5], &[-0.25], &[1.0]]).unwrap(); // [−0.75, 2.75]
    let h = a.interval_hull();
    assert_eq!((h.lower()[0], h.upper()[0]), (-0.75, 2.75));
    let r = a.reduce(ReductionMethod::Girard, 1).unwrap();
    assert_eq!(r.num_generators(), 1);
    assert_eq!(r.generators()[(0, 0)], 1.75);
    let e = a.to_ellipsoid_outer(MaxNormBound::Exact).unwrap();
    // In 1-D the exact max-norm bound makes the outer ellipsoid the interval itself.
    assert!((e.shape()[(0, 0)] - 1.75f64.powi(2)).abs() < 1e-12);
    let inner = a.to_ellipsoid_inner(MinNormBound::Exact).unwrap();
    assert!((inner.shape()[(0, 0)] - 1.75f64.powi(2)).abs() < 1e-9);
    let hp = HPolytope::from_zonotope(&a).unwrap();
    assert_eq!(hp.num_constraints(), 2);
    let ball = Ellipsoid::ball(v(&[0.0]), 2.0).unwrap();
    let z = ball.to_zonotope_outer(5, MinNormBound::Auto, 1).unwrap();
    assert_eq!(z.interval_hull().upper()[0], 2.0);
    assert!(a.contains_point(&v(&[2.75])).unwrap());
    assert!(!a.contains_point(&v(&[2.76])).unwrap());
    let p = HPolytope::from_rows(2, 1, &[1.0, -1.0], &[3.0, 1.0])
        .unwrap()
        .to_parallelotope()
        .unwrap();
    let ph = p.interval_hull();
    assert!((ph.lower()[0] + 1.0).abs() < 1e-7 && (ph.upper()[0] - 3.0).abs() < 1e-7);
}

#[test]
fn quad_map_of_a_flat_zonotope_and_zero_matrices() {
    let seg = Zonotope::from_columns(&[0.0, 0.0], &[&[1.0, 1.0]]).unwrap();
    // x₁·x₂ on the diagonal segment = t² ∈ [0, 1]; zero matrix gives the point 0.
    let q = [
        DMatrix::from_row_slice(2, 2, &[0.0, 0.5, 0.5, 0.0]),
        DMatrix::zeros(2, 2),
    ];
    let r = seg.quad_map(&q).unwrap();
    let h = r.interval_hull();
    assert_eq!(h.lower().as_slice(), &[0.0, 0.0]);
    assert_eq!(h.upper().as_slice(), &[1.0, 0.0]);
}
