//! Property test: for random intervals and random points inside them, the point image of every
//! operation lies in the interval image (outward rounding must never under-approximate).

use proptest::prelude::*;
use reachsynth::sets::Interval;

/// An interval with bounds in a moderate range plus a point inside (and its endpoints).
fn interval_and_point(range: f64) -> impl Strategy<Value = (Interval, f64)> {
    (-range..range, 0.0..range, 0.0..1.0f64).prop_map(|(lo, w, t)| {
        let iv = Interval::new(lo, lo + w).unwrap();
        let x = if t < 0.1 {
            iv.lo()
        } else if t > 0.9 {
            iv.hi()
        } else {
            iv.lo() + (iv.hi() - iv.lo()) * t
        };
        (iv, x.clamp(iv.lo(), iv.hi()))
    })
}

fn positive_interval_and_point() -> impl Strategy<Value = (Interval, f64)> {
    (1e-6..50.0f64, 0.0..50.0f64, 0.0..1.0f64).prop_map(|(lo, w, t)| {
        let iv = Interval::new(lo, lo + w).unwrap();
        (iv, (iv.lo() + w * t).clamp(iv.lo(), iv.hi()))
    })
}

/// Does the interval contain the *real* number `s + e` (an unevaluated sum)?
fn contains_exact(iv: Interval, s: f64, e: f64) -> bool {
    (iv.lo() < s || (iv.lo() == s && e >= 0.0)) && (iv.hi() > s || (iv.hi() == s && e <= 0.0))
}

/// Error-free transforms: `a + b = s + e`, `a · b = p + e` exactly (Knuth TwoSum, FMA TwoProd).
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}
fn two_prod(a: f64, b: f64) -> (f64, f64) {
    let p = a * b;
    (p, a.mul_add(b, -p))
}

fn contains(iv: Interval, v: f64) -> bool {
    !v.is_finite() && !iv.is_bounded() || iv.contains(v)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn binary_arithmetic((a, x) in interval_and_point(1e3), (b, y) in interval_and_point(1e3)) {
        prop_assert!(contains(a + b, x + y), "{a:?} + {b:?} ∌ {}", x + y);
        // The exact real results, not only their f64 roundings, must be enclosed.
        let (s, e) = two_sum(x, y);
        prop_assert!(contains_exact(a + b, s, e), "{a:?} + {b:?} ∌ {s} + {e}");
        let (s, e) = two_sum(x, -y);
        prop_assert!(contains_exact(a - b, s, e));
        let (p, e) = two_prod(x, y);
        prop_assert!(contains_exact(a * b, p, e), "{a:?} * {b:?} ∌ {p} + {e}");
        prop_assert!(contains(a - b, x - y));
        prop_assert!(contains(a * b, x * y), "{a:?} * {b:?} ∌ {}", x * y);
        if y != 0.0 {
            prop_assert!(contains(a / b, x / y), "{a:?} / {b:?} ∌ {}", x / y);
        }
        prop_assert!(contains(a.min(&b), x.min(y)));
        prop_assert!(contains(a.max(&b), x.max(y)));
        prop_assert!(a.hull(&b).contains(x) && a.hull(&b).contains(y));
        if let Some(i) = a.intersection(&b) {
            prop_assert!(i.is_subset(&a) && i.is_subset(&b));
        } else {
            prop_assert!(a.hi() < b.lo() || b.hi() < a.lo());
        }
        // Mixed scalar operands.
        prop_assert!(contains(a * y, x * y));
        prop_assert!(contains(x + b, x + y));
    }

    #[test]
    fn unary_functions((a, x) in interval_and_point(20.0)) {
        prop_assert!(contains(-a, -x));
        prop_assert!(contains(a.abs(), x.abs()));
        prop_assert!(contains(a.exp(), x.exp()), "exp {a:?} ∌ {}", x.exp());
        prop_assert!(contains(a.sin(), x.sin()), "sin {a:?} ∌ {}", x.sin());
        prop_assert!(contains(a.cos(), x.cos()), "cos {a:?} ∌ {}", x.cos());
        prop_assert!(contains(a.tan(), x.tan()), "tan {a:?} ∌ {}", x.tan());
        prop_assert!(contains(a.atan(), x.atan()));
        prop_assert!(contains(a.tanh(), x.tanh()));
        prop_assert!(contains(a.sinh(), x.sinh()));
        prop_assert!(contains(a.cosh(), x.cosh()));
        for n in [-3, -2, -1, 0, 1, 2, 3, 4, 5, 7] {
            let p = a.powi(n);
            let v = x.powi(n);
            prop_assert!(contains(p, v), "{a:?}^{n} = {p:?} ∌ {v}");
        }
        prop_assert!(contains(a.sqr(), x * x));
        prop_assert!(a.width() >= a.hi() - a.lo());
        prop_assert!(a.midpoint() >= a.lo() && a.midpoint() <= a.hi());
        let (m, r) = (a.midpoint(), a.radius());
        prop_assert!(m - r <= a.lo() && m + r >= a.hi());
    }

    #[test]
    fn functions_with_domains((a, x) in positive_interval_and_point()) {
        prop_assert!(contains(a.sqrt().unwrap(), x.sqrt()));
        prop_assert!(contains(a.ln().unwrap(), x.ln()), "ln {a:?} ∌ {}", x.ln());
        for y in [-2.5, -0.5, 0.3, 1.5, 3.7] {
            prop_assert!(contains(a.powf(y).unwrap(), x.powf(y)), "{a:?}^{y} ∌ {}", x.powf(y));
        }
    }

    #[test]
    fn large_trig_arguments((a, x) in interval_and_point(1e6)) {
        prop_assert!(contains(a.sin(), x.sin()));
        prop_assert!(contains(a.cos(), x.cos()));
        prop_assert!(contains(a.tan(), x.tan()));
    }

    #[test]
    fn narrow_intervals_near_extrema(k in -50i64..50, off in -1e-7..1e-7f64, w in 0.0..1e-7f64) {
        // Intervals straddling or just missing the critical points of sin/cos/tan.
        let c = std::f64::consts::FRAC_PI_2 + k as f64 * std::f64::consts::PI + off;
        let a = Interval::new(c, c + w).unwrap();
        for x in [a.lo(), a.hi(), 0.5 * (a.lo() + a.hi())] {
            prop_assert!(contains(a.sin(), x.sin()));
            prop_assert!(contains(a.cos(), x.cos()));
            prop_assert!(contains(a.tan(), x.tan()));
        }
    }
}

#[test]
fn domain_errors_are_reported() {
    let a = Interval::new(-1.0, 1.0).unwrap();
    assert!(a.sqrt().is_err());
    assert!(a.ln().is_err());
    assert!(a.powf(0.5).is_err());
    // Integer exponents given as reals accept negative bases.
    assert!(a.powf(2.0).unwrap().contains(1.0));
}
