use super::*;

fn ex52() -> PolyZonotope {
    // Thesis Example 5.2: c = (1, −1), G = [[0, 2], [2, 1]], E = [[1, 2], [1, 4]].
    PolyZonotope::new(
        DVector::from_column_slice(&[1.0, -1.0]),
        DMatrix::from_row_slice(2, 2, &[0.0, 2.0, 2.0, 1.0]),
        DMatrix::zeros(2, 0),
        DMatrix::from_row_slice(2, 2, &[1, 2, 1, 4]),
        vec![1001, 1002],
    )
    .unwrap()
}

#[test]
fn prop_4_4_on_example_5_2() {
    let z = ex52().to_zonotope();
    assert_eq!(z.center().as_slice(), &[2.0, -0.5]);
    assert_eq!(
        z.generators(),
        &DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 2.0, 0.5])
    );
}

/// Both pieces of a split evaluate to the original's points: `α_r ≤ 0` in the first at
/// `α' = 2α_r + 1`, `α_r ≥ 0` in the second at `α' = 2α_r − 1`; the split factor gets a
/// fresh id.
#[test]
fn split_dependent_pieces_cover_the_set_exactly() {
    let pz = PolyZonotope::new(
        DVector::from_column_slice(&[1.0, -1.0]),
        DMatrix::from_row_slice(2, 4, &[0.0, 2.0, 0.5, -1.0, 2.0, 1.0, 0.3, 0.7]),
        DMatrix::from_row_slice(2, 1, &[0.1, 0.0]),
        DMatrix::from_row_slice(2, 4, &[1, 2, 3, 0, 1, 4, 0, 5]),
        vec![1101, 1102],
    )
    .unwrap();
    let mut rng = SplitMix64::new(7);
    for r in 0..2 {
        let (lo, hi) = pz.split_dependent(r).unwrap();
        for _ in 0..200 {
            let alpha = [rng.uniform_in(-1.0, 1.0), rng.uniform_in(-1.0, 1.0)];
            let xi = [rng.uniform_in(-1.0, 1.0)];
            let x = pz.evaluate(&alpha, &xi).unwrap();
            let (piece, a_new) = if alpha[r] <= 0.0 {
                (&lo, 2.0 * alpha[r] + 1.0)
            } else {
                (&hi, 2.0 * alpha[r] - 1.0)
            };
            let a: Vec<f64> = piece
                .ids()
                .iter()
                .map(|id| match pz.ids().iter().position(|o| o == id) {
                    Some(i) => alpha[i],
                    None => a_new,
                })
                .collect();
            let y = piece.evaluate(&a, &xi).unwrap();
            assert!((x - y).norm() < 1e-12, "r = {r}, α = {alpha:?}");
        }
        for piece in [&lo, &hi] {
            assert!(!piece.ids().contains(&pz.ids()[r]));
        }
    }
    assert_eq!(pz.longest_dependent_factor(), Some(1));
}

/// Renaming identifies factors: the exact sum of Ex. 5.2 with a renamed copy of itself
/// doubles it (shared factors), while without renaming it is the Minkowski-like sum.
#[test]
fn renamed_factors_are_shared_by_the_exact_sum() {
    let a = ex52();
    let b = a.rename_ids(&[1001, 1002], &[7, 8]).unwrap();
    assert_eq!(b.ids(), &[7, 8]);
    let same = a
        .exact_sum(&b.rename_ids(&[7, 8], &[1001, 1002]).unwrap())
        .unwrap();
    let doubled = a.linear_map(&(DMatrix::identity(2, 2) * 2.0)).unwrap();
    let x = same.evaluate(&[0.3, -0.7], &[]).unwrap();
    assert!((x - doubled.evaluate(&[0.3, -0.7], &[]).unwrap()).amax() < 1e-14);
    assert_eq!(a.exact_sum(&b).unwrap().ids().len(), 4);
    assert!(a.rename_ids(&[1001], &[1002]).is_err());
    assert!(a.rename_ids(&[1001], &[]).is_err());
}

#[test]
fn example_2_6_subset_substitution() {
    // X0 = {β}, R = {[1 + 2β₁β₂, 2 + β₂²]}; resolving β₂ = 0.5 gives [1 + β₁, 2.25].
    let r = PolyZonotope::new(
        DVector::from_column_slice(&[1.0, 2.0]),
        DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 1.0]),
        DMatrix::zeros(2, 0),
        DMatrix::from_row_slice(2, 2, &[1, 0, 1, 2]),
        vec![2001, 2002],
    )
    .unwrap();
    let s = r.resolve(&[(2002, 0.5)]).unwrap();
    assert_eq!(s.center().as_slice(), &[1.0, 2.25]);
    assert_eq!(s.ids(), &[2001]);
    assert_eq!(s.dependent_generators().as_slice(), &[1.0, 0.0]);
    let p = r.evaluate(&[0.5, -1.0], &[]).unwrap();
    assert_eq!(p.as_slice(), &[0.0, 3.0]);
}

#[test]
fn exact_sum_of_a_set_with_itself_doubles() {
    let a = ex52();
    let s = a.exact_sum(&a).unwrap();
    assert_eq!(s.num_dependent(), 2);
    assert_eq!(s.dependent_generators(), &(a.dependent_generators() * 2.0));
    // Minkowski sum keeps the factors apart.
    let m = a.minkowski_sum(&a).unwrap();
    assert_eq!(m.num_factors(), 4);
}

#[test]
fn quad_map_is_exact_without_independent_part() {
    // s = α: s² = α² exactly (range [0, 1]), not [−1, 1].
    let z = Zonotope::from_columns(&[0.0], &[&[1.0]]).unwrap();
    let pz = PolyZonotope::from_zonotope(&z);
    let q = pz.quad_map(&[DMatrix::from_element(1, 1, 1.0)]).unwrap();
    assert_eq!(q.num_dependent(), 1);
    assert_eq!(q.exponents()[(0, 0)], 2);
    let h = q.interval_hull();
    assert_eq!((h.lower()[0], h.upper()[0]), (0.0, 1.0));
}

/// A random PZ with repeated, constant and even exponent columns, zero generators and an
/// unused factor, so that `compact` has everything to do.
fn messy(rng: &mut SplitMix64, n: usize, h: usize, q: usize) -> PolyZonotope {
    let p = 4;
    let mut e = DMatrix::<u32>::from_fn(p, h, |_, _| rng.below(3) as u32);
    e.row_mut(p - 1).fill(0);
    if h > 3 {
        e.column_mut(1).fill(0);
        let c0 = e.column(0).clone_owned();
        e.column_mut(2).copy_from(&c0);
        e.column_mut(3)
            .copy_from(&DVector::from_vec(vec![2, 0, 2, 0]));
    }
    let mut g = DMatrix::from_fn(n, h, |_, _| rng.uniform_in(-1.0, 1.0));
    let mut gi = DMatrix::from_fn(n, q, |_, _| rng.uniform_in(-1.0, 1.0) * rng.uniform());
    if h > 4 {
        g.column_mut(4).fill(0.0);
    }
    if q > 1 {
        gi.column_mut(1).fill(0.0);
    }
    let c = DVector::from_fn(n, |_, _| rng.normal());
    PolyZonotope::new(c, g, gi, e, fresh_ids(p)).unwrap()
}

/// The reduction as it was before the direct box of the removed columns: the removed
/// generators as a PZ, its zonotope enclosure, its parallelotope.
fn reduce_through_removed_set(
    pz: &PolyZonotope,
    method: ReductionMethod,
    order: usize,
) -> PolyZonotope {
    let pz = pz.compact();
    let n = pz.dim();
    let (h, q) = (pz.num_dependent(), pz.num_independent());
    if h + q <= n * order {
        return pz;
    }
    let keep_count = n * (order - 1);
    let mut len: Vec<(f64, usize)> = (0..h)
        .map(|k| {
            let even = pz.exponents.column(k).iter().all(|&e| e % 2 == 0);
            (
                if even { 0.25 } else { 1.0 } * pz.dependent.column(k).norm_squared(),
                k,
            )
        })
        .chain((0..q).map(|k| (pz.independent.column(k).norm_squared(), h + k)))
        .collect();
    len.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let kept: Vec<usize> = len[..keep_count].iter().map(|x| x.1).collect();
    let pick = |dep: bool, keep: bool| -> Vec<usize> {
        (0..h + q)
            .filter(|&i| (i < h) == dep && kept.contains(&i) == keep)
            .map(|i| if dep { i } else { i - h })
            .collect()
    };
    let (kd, ki, rd, ri) = (
        pick(true, true),
        pick(false, true),
        pick(true, false),
        pick(false, false),
    );
    let removed = PolyZonotope::from_parts(
        DVector::zeros(n),
        select_columns(&pz.dependent, &rd),
        select_columns(&pz.independent, &ri),
        select_columns_u32(&pz.exponents, &rd),
        pz.ids.clone(),
    );
    let boxed = removed
        .to_zonotope()
        .reduce_to_parallelotope(method)
        .unwrap();
    PolyZonotope::from_parts(
        &pz.center + boxed.center(),
        select_columns(&pz.dependent, &kd),
        hcat(&select_columns(&pz.independent, &ki), boxed.generators()),
        select_columns_u32(&pz.exponents, &kd),
        pz.ids.clone(),
    )
    .compact()
}

#[test]
fn owned_and_direct_box_reductions_equal_the_reduction_through_the_removed_set() {
    let mut rng = SplitMix64::new(7);
    for (n, h, q, order) in [(3, 12, 40, 2), (2, 9, 3, 3), (4, 30, 200, 5), (3, 6, 0, 1)] {
        let pz = messy(&mut rng, n, h, q);
        assert!(!pz.is_compact());
        let c = pz.compact();
        assert!(c.is_compact());
        assert_eq!(c.clone().into_compact(), c);
        assert_eq!(pz.clone().into_compact(), c);
        assert_eq!(pz.zonotope_center(), pz.to_zonotope().center().clone());
        assert_eq!(c.zonotope_center(), c.to_zonotope().center().clone());
        for method in [
            ReductionMethod::Girard,
            ReductionMethod::Combastel,
            ReductionMethod::Pca,
        ] {
            let reference = reduce_through_removed_set(&pz, method, order);
            // Bit for bit: the same sums in the same order.
            assert_eq!(pz.reduce(method, order).unwrap(), reference, "{method:?}");
            assert_eq!(pz.clone().reduced(method, order).unwrap(), reference);
            assert_eq!(c.reduce(method, order).unwrap(), reference);
            assert!(reference.num_dependent() + reference.num_independent() <= n * order);
        }
    }
}

#[test]
fn owned_minkowski_sum_and_degree_limit_equal_the_borrowed_ones() {
    let mut rng = SplitMix64::new(11);
    let pz = messy(&mut rng, 3, 10, 5);
    let z =
        Zonotope::from_columns(&[1.0, 2.0, 3.0], &[&[1.0, 0.0, 2.0], &[0.5, 0.5, 0.0]]).unwrap();
    assert_eq!(
        pz.clone().into_minkowski_sum_zonotope(&z).unwrap(),
        pz.minkowski_sum_zonotope(&z).unwrap()
    );
    for d in [1, 2, 3, 12] {
        assert_eq!(pz.clone().into_limited_degree(d), pz.limit_degree(d));
    }
}

#[test]
fn reduced_sum_with_zonotopes_equals_the_materialized_sum_bit_for_bit() {
    let mut rng = SplitMix64::new(23);
    let n = 3;
    let zonotope = |rng: &mut SplitMix64, m: usize, zero_at: Option<usize>| {
        let mut g = DMatrix::from_fn(n, m, |_, _| rng.uniform_in(-1.0, 1.0) * rng.uniform());
        if let Some(k) = zero_at {
            g.column_mut(k).fill(0.0);
        }
        Zonotope::new(DVector::from_fn(n, |_, _| rng.normal()), g).unwrap()
    };
    let v = DVector::from_fn(n, |_, _| rng.normal());
    for (h, q, m1, m2) in [(10, 5, 40, 7), (10, 5, 1, 1), (2, 1, 3, 0), (0, 4, 60, 2)] {
        let messy_pz = messy(&mut rng, n, h, q);
        let z1 = zonotope(&mut rng, m1, Some(0));
        let z2 = zonotope(&mut rng, m2, None);
        // A compact operand (the fused path) and a non-compact one (the fallback).
        for pz in [messy_pz.compact(), messy_pz.clone()] {
            for method in [
                ReductionMethod::Girard,
                ReductionMethod::Combastel,
                ReductionMethod::Pca,
            ] {
                for order in [1, 2, 5, 100] {
                    let sum = z1.minkowski_sum(&z2).unwrap();
                    let expected = pz
                        .clone()
                        .into_minkowski_sum_zonotope(&sum)
                        .unwrap()
                        .translated(&v)
                        .unwrap()
                        .reduced(method, order)
                        .unwrap();
                    let fused = pz
                        .clone()
                        .into_reduced_sum_with_zonotopes(&[&z1, &z2], &v, method, order)
                        .unwrap();
                    assert_eq!(fused, expected, "h {h} q {q} m {m1} {method:?} {order}");
                    let single = pz
                        .clone()
                        .into_reduced_sum_with_zonotopes(&[&z1], &v, method, order)
                        .unwrap();
                    let expected_single = pz
                        .clone()
                        .into_minkowski_sum_zonotope(&z1)
                        .unwrap()
                        .translated(&v)
                        .unwrap()
                        .reduced(method, order)
                        .unwrap();
                    assert_eq!(single, expected_single);
                }
            }
        }
    }
    let pz = messy(&mut rng, n, 4, 2);
    assert!(
        pz.into_reduced_sum_with_zonotopes(
            &[&zonotope(&mut rng, 2, None)],
            &v.rows(0, 2).into_owned(),
            ReductionMethod::Girard,
            2
        )
        .is_err()
    );
}

#[test]
fn compact_merges_and_moves_constants() {
    let pz = PolyZonotope::new(
        DVector::from_column_slice(&[0.0]),
        DMatrix::from_row_slice(1, 3, &[1.0, 2.0, 5.0]),
        DMatrix::zeros(1, 0),
        DMatrix::from_row_slice(2, 3, &[1, 1, 0, 0, 0, 0]),
        vec![3001, 3002],
    )
    .unwrap()
    .compact();
    assert_eq!(pz.center()[0], 5.0);
    assert_eq!(pz.num_dependent(), 1);
    assert_eq!(pz.dependent_generators()[(0, 0)], 3.0);
    assert_eq!(pz.ids(), &[3001]);
}

#[test]
fn fresh_ids_never_clash_with_registered_ones() {
    let _ = PolyZonotope::new(
        DVector::zeros(1),
        DMatrix::zeros(1, 0),
        DMatrix::zeros(1, 0),
        DMatrix::zeros(0, 0),
        vec![],
    )
    .unwrap();
    let big = PolyZonotope::new(
        DVector::zeros(1),
        DMatrix::from_element(1, 1, 1.0),
        DMatrix::zeros(1, 0),
        DMatrix::from_element(1, 1, 1u32),
        vec![u32::MAX as u64 * 4],
    )
    .unwrap();
    let f = fresh_ids(3);
    assert!(f.iter().all(|&id| id > big.ids()[0]));
}
