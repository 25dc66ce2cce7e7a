//! Obstacles for planning over a library (issue #31 groundwork): shapes enclosed soundly by
//! convex polygons, and the collision predicates a plan checker needs — convex polygon
//! intersection by separating axes, and time-interval overlap where a touch counts.
//!
//! **Tolerance.** Two polygons are declared *disjoint* only when a separating axis shows a gap
//! larger than `COLLISION_TOL·(1 + s)`, `s` the largest absolute coordinate involved; anything
//! closer, a touch included, is a collision. The tolerance covers the f64 rounding of the
//! projections (a few ulps of `s` per product and sum), so rounding can only turn a near-miss
//! into a reported collision, never a collision into a miss.

use serde::{Deserialize, Serialize};

use super::polygon::{ConvexPolygon, PolygonError, push_corners};
use crate::sets::Interval;

/// Relative gap a separating axis must show for two polygons to count as disjoint.
pub const COLLISION_TOL: f64 = 1e-12;
/// Sides of the polygon circumscribing a circle.
pub const CIRCLE_SIDES: usize = 32;

/// An obstacle's shape (CommonRoad's: polygon, circle, rectangle with a pose).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Shape {
    /// A convex polygon, vertices in either orientation.
    Polygon {
        vertices: Vec<[f64; 2]>,
    },
    Circle {
        center: [f64; 2],
        radius: f64,
    },
    /// A `length` × `width` rectangle centred at `center`, its length along `orientation`.
    Rectangle {
        length: f64,
        width: f64,
        #[serde(default)]
        center: [f64; 2],
        #[serde(default)]
        orientation: f64,
    },
}

/// Why a shape was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeError {
    #[error("{0}")]
    Polygon(#[from] PolygonError),
    #[error("{0} must be finite and positive")]
    Size(&'static str),
    #[error("{0} must be finite")]
    NotFinite(&'static str),
}

impl Shape {
    /// A convex polygon containing the shape: polygons as given (checked convex), circles by
    /// the circumscribed regular polygon of [`CIRCLE_SIDES`] sides, rectangles by their
    /// rotated corners; circle and rectangle vertices in outward-rounded interval arithmetic
    /// (the hull of the corners of each vertex's enclosing box).
    pub fn enclosing_polygon(&self) -> Result<ConvexPolygon, ShapeError> {
        let finite2 = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite();
        match self {
            Shape::Polygon { vertices } => Ok(ConvexPolygon::from_vertices(vertices.clone())?),
            Shape::Circle { center, radius } => {
                if !finite2(center) {
                    return Err(ShapeError::NotFinite("center"));
                }
                if !(radius.is_finite() && *radius > 0.0) {
                    return Err(ShapeError::Size("radius"));
                }
                let k = CIRCLE_SIDES as f64;
                let pi = Interval::new(
                    std::f64::consts::PI.next_down(),
                    std::f64::consts::PI.next_up(),
                )
                .expect("ordered");
                // Vertices at radius r / cos(π/k) circumscribe the circle.
                let half = pi / Interval::point(k);
                let r = Interval::point(*radius) / half.cos();
                let mut pts = Vec::with_capacity(4 * CIRCLE_SIDES);
                for j in 0..CIRCLE_SIDES {
                    let theta = Interval::point(2.0 * j as f64) * half;
                    push_corners(
                        &mut pts,
                        Interval::point(center[0]) + r * theta.cos(),
                        Interval::point(center[1]) + r * theta.sin(),
                    );
                }
                Ok(ConvexPolygon::hull(&pts))
            }
            Shape::Rectangle {
                length,
                width,
                center,
                orientation,
            } => {
                if !(length.is_finite() && *length > 0.0) {
                    return Err(ShapeError::Size("length"));
                }
                if !(width.is_finite() && *width > 0.0) {
                    return Err(ShapeError::Size("width"));
                }
                if !finite2(center) || !orientation.is_finite() {
                    return Err(ShapeError::NotFinite("center and orientation"));
                }
                let (l, w) = (0.5 * length, 0.5 * width);
                let body = ConvexPolygon::from_vertices(vec![[-l, -w], [l, -w], [l, w], [-l, w]])?;
                Ok(body.moved(*orientation, *center, [false, false]))
            }
        }
    }
}

/// The projection interval `[min, max]` of a polygon onto the direction `n`.
fn project(p: &ConvexPolygon, n: [f64; 2]) -> (f64, f64) {
    p.vertices()
        .iter()
        .map(|v| v[0] * n[0] + v[1] * n[1])
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        })
}

/// The edge normals of a polygon (a segment: its normal and its direction; a point: none).
fn axes(p: &ConvexPolygon) -> Vec<[f64; 2]> {
    let v = p.vertices();
    match v.len() {
        0 | 1 => Vec::new(),
        2 => {
            let d = [v[1][0] - v[0][0], v[1][1] - v[0][1]];
            vec![[-d[1], d[0]], d]
        }
        n => (0..n)
            .map(|i| {
                let (a, b) = (v[i], v[(i + 1) % n]);
                [b[1] - a[1], a[0] - b[0]]
            })
            .collect(),
    }
}

/// `true` unless a separating axis (an edge normal of either polygon, or for points the
/// coordinate axes) shows a gap larger than the tolerance (module docs): a touch is a
/// collision.
pub fn polygons_collide(a: &ConvexPolygon, b: &ConvexPolygon) -> bool {
    if a.vertices().is_empty() || b.vertices().is_empty() {
        return false;
    }
    let s = 1.0 + a.max_abs().max(b.max_abs());
    let mut candidates = axes(a);
    candidates.extend(axes(b));
    if candidates.is_empty() {
        candidates.extend([[1.0, 0.0], [0.0, 1.0]]);
    }
    for n in candidates {
        let len = n[0].hypot(n[1]);
        if len == 0.0 {
            continue;
        }
        let (alo, ahi) = project(a, n);
        let (blo, bhi) = project(b, n);
        let tol = COLLISION_TOL * s * len;
        if ahi + tol < blo || bhi + tol < alo {
            return false;
        }
    }
    // Two points or collinear segments with no proper axis: the axes above suffice for
    // polygons; for two points compare them directly.
    true
}

/// `true` if the closed time intervals `[a0, a1]` and `[b0, b1]` share a point (a touch in
/// time counts as overlap).
pub fn times_overlap(a: [f64; 2], b: [f64; 2]) -> bool {
    a[0] <= b[1] && b[0] <= a[1]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn square(c: [f64; 2], h: f64) -> ConvexPolygon {
        ConvexPolygon::from_vertices(vec![
            [c[0] - h, c[1] - h],
            [c[0] + h, c[1] - h],
            [c[0] + h, c[1] + h],
            [c[0] - h, c[1] + h],
        ])
        .unwrap()
    }

    #[test]
    fn touching_counts_as_collision_and_gaps_do_not() {
        let a = square([0.0, 0.0], 1.0);
        assert!(polygons_collide(&a, &square([2.0, 0.0], 1.0)), "edge touch");
        assert!(
            polygons_collide(&a, &square([2.0, 2.0], 1.0)),
            "corner touch"
        );
        assert!(!polygons_collide(&a, &square([2.0 + 1e-9, 0.0], 1.0)));
        assert!(polygons_collide(&a, &square([0.5, 0.5], 0.1)), "contained");
        // A diamond whose corner pokes between two squares' edges.
        let diamond =
            ConvexPolygon::from_vertices(vec![[1.5, 0.0], [2.5, 1.0], [1.5, 2.0], [0.5, 1.0]])
                .unwrap();
        assert!(polygons_collide(&a, &diamond));
        assert!(times_overlap([0.0, 1.0], [1.0, 2.0]));
        assert!(!times_overlap([0.0, 1.0], [1.0 + 1e-12, 2.0]));
    }

    #[test]
    fn shapes_are_enclosed() {
        let c = Shape::Circle {
            center: [3.0, -1.0],
            radius: 2.0,
        }
        .enclosing_polygon()
        .unwrap();
        let mut rng = SplitMix64::new(2);
        for _ in 0..2000 {
            let t = rng.uniform_in(0.0, std::f64::consts::TAU);
            let p = [3.0 + 2.0 * t.cos(), -1.0 + 2.0 * t.sin()];
            assert!(c.contains(p, 0.0), "{p:?}");
        }
        // Within 2(1/cos(π/32) − 1) ≈ 0.0097 of the circle.
        assert!(!c.contains([3.0 + 2.02, -1.0], 0.0));
        let r = Shape::Rectangle {
            length: 4.0,
            width: 2.0,
            center: [10.0, 5.0],
            orientation: std::f64::consts::FRAC_PI_2,
        }
        .enclosing_polygon()
        .unwrap();
        for p in [[11.0, 7.0], [9.0, 3.0], [11.0, 3.0], [9.0, 7.0]] {
            assert!(r.contains(p, 0.0), "{p:?}");
        }
        assert!(!r.contains([12.0, 5.0], 1e-9));
        assert!(
            Shape::Circle {
                center: [0.0, 0.0],
                radius: -1.0
            }
            .enclosing_polygon()
            .is_err()
        );
    }

    /// The separating-axis test against the `geo` crate's intersection predicate on random
    /// convex polygon pairs; pairs `geo` calls disjoint with a clear gap must be disjoint here,
    /// and intersecting ones (touching included) must collide.
    #[test]
    fn collisions_agree_with_geo() {
        use geo::{Intersects, LineString, Polygon};
        let mut rng = SplitMix64::new(77);
        let random_polygon = |rng: &mut SplitMix64| {
            let c = [rng.uniform_in(-3.0, 3.0), rng.uniform_in(-3.0, 3.0)];
            let pts: Vec<[f64; 2]> = (0..3 + rng.next_u64() as usize % 6)
                .map(|_| {
                    let (t, r) = (
                        rng.uniform_in(0.0, std::f64::consts::TAU),
                        rng.uniform_in(0.2, 2.0),
                    );
                    [c[0] + r * t.cos(), c[1] + r * t.sin()]
                })
                .collect();
            ConvexPolygon::hull(&pts)
        };
        let to_geo = |p: &ConvexPolygon| {
            let mut ring: Vec<(f64, f64)> = p.vertices().iter().map(|v| (v[0], v[1])).collect();
            ring.push(ring[0]);
            Polygon::new(LineString::from(ring), vec![])
        };
        let (mut hits, mut misses, mut false_alarms) = (0, 0, 0);
        for k in 0..4000 {
            let a = random_polygon(&mut rng);
            let mut b = random_polygon(&mut rng);
            if a.vertices().len() < 3 || b.vertices().len() < 3 {
                continue;
            }
            if k % 10 == 0 {
                // A touching pair: b shifted so that its leftmost vertex lands on a's
                // rightmost one (they share that point, nothing more).
                let right = *a
                    .vertices()
                    .iter()
                    .max_by(|p, q| p[0].total_cmp(&q[0]))
                    .unwrap();
                let left = *b
                    .vertices()
                    .iter()
                    .min_by(|p, q| p[0].total_cmp(&q[0]))
                    .unwrap();
                let shifted: Vec<[f64; 2]> = b
                    .vertices()
                    .iter()
                    .map(|v| [v[0] - left[0] + right[0], v[1] - left[1] + right[1]])
                    .collect();
                b = ConvexPolygon::hull(&shifted);
                assert!(polygons_collide(&a, &b), "a touch is a collision");
            }
            let ours = polygons_collide(&a, &b);
            let theirs = to_geo(&a).intersects(&to_geo(&b));
            if theirs {
                assert!(ours, "geo intersects, SAT says disjoint: {a:?} {b:?}");
                hits += 1;
            } else if !ours {
                misses += 1;
            } else {
                false_alarms += 1;
            }
        }
        assert!(hits > 500 && misses > 500, "{hits} {misses}");
        // Collisions reported where geo sees none: only within the tolerance, never here.
        assert_eq!(false_alarms, 0);
    }
}
