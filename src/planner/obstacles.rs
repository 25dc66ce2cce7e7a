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

/// A pose of a moving obstacle at a time (CommonRoad's state: position and orientation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimedPose {
    pub time: f64,
    pub position: [f64; 2],
    #[serde(default)]
    pub orientation: f64,
}

/// A polygon occupied over a closed time interval.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimedPolygon {
    pub t: [f64; 2],
    pub polygon: ConvexPolygon,
}

/// An obstacle: static, moving along sampled poses, or given by its occupancies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Obstacle {
    /// Always there.
    Static { shape: Shape },
    /// `shape` in the obstacle's frame (origin at the pose's position, x along its
    /// orientation) at the poses of `trajectory` (times strictly increasing). Between two
    /// samples the position is assumed to move on the segment between them and the
    /// orientation between the two values (CommonRoad's piecewise-linear reading); outside
    /// the sampled span the obstacle occupies nothing.
    Trajectory {
        shape: Shape,
        trajectory: Vec<TimedPose>,
    },
    /// Explicit (time interval, convex polygon) occupancies.
    Occupancies { occupancies: Vec<TimedPolygonSpec> },
}

/// A user-given occupancy of [`Obstacle::Occupancies`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimedPolygonSpec {
    pub t: [f64; 2],
    pub polygon: Vec<[f64; 2]>,
}

/// Most trajectory samples or occupancies of one obstacle.
pub const MAX_OBSTACLE_SAMPLES: usize = 100_000;

/// Why an obstacle was refused (the member named).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ObstacleError {
    pub field: String,
    pub message: String,
}

fn obstacle_error(field: impl Into<String>, message: impl ToString) -> ObstacleError {
    ObstacleError {
        field: field.into(),
        message: message.to_string(),
    }
}

impl Obstacle {
    /// The obstacle as timed convex polygons (a static one over `(−∞, ∞)`): for a trajectory,
    /// on each sample interval the shape swept over the orientation interval
    /// ([`super::occupancy::swept_body`]) at both end positions, and the hull of the two (the
    /// segment ⊕ the swept shape), padded like occupancies.
    pub fn timed_polygons(&self) -> Result<Vec<TimedPolygon>, ObstacleError> {
        match self {
            Obstacle::Static { shape } => Ok(vec![TimedPolygon {
                t: [f64::NEG_INFINITY, f64::INFINITY],
                polygon: shape
                    .enclosing_polygon()
                    .map_err(|e| obstacle_error("shape", e))?,
            }]),
            Obstacle::Trajectory { shape, trajectory } => {
                let local = shape
                    .enclosing_polygon()
                    .map_err(|e| obstacle_error("shape", e))?;
                if trajectory.is_empty() || trajectory.len() > MAX_OBSTACLE_SAMPLES {
                    return Err(obstacle_error(
                        "trajectory",
                        format!("needs 1 to {MAX_OBSTACLE_SAMPLES} poses"),
                    ));
                }
                for (i, p) in trajectory.iter().enumerate() {
                    if !(p.time.is_finite()
                        && p.position.iter().all(|v| v.is_finite())
                        && p.orientation.is_finite())
                    {
                        return Err(obstacle_error(format!("trajectory[{i}]"), "not finite"));
                    }
                    if i > 0 && p.time <= trajectory[i - 1].time {
                        return Err(obstacle_error(
                            format!("trajectory[{i}].time"),
                            "times must increase strictly",
                        ));
                    }
                }
                if trajectory.len() == 1 {
                    let p = trajectory[0];
                    return Ok(vec![TimedPolygon {
                        t: [p.time, p.time],
                        polygon: local.moved(p.orientation, p.position, [false, false]),
                    }]);
                }
                Ok(trajectory
                    .windows(2)
                    .map(|w| {
                        let (a, b) = (w[0], w[1]);
                        let heading = Interval::new(
                            a.orientation.min(b.orientation),
                            a.orientation.max(b.orientation),
                        )
                        .expect("ordered finite bounds");
                        let swept = super::occupancy::swept_body(&local, heading);
                        let mut pts = Vec::with_capacity(2 * swept.vertices().len());
                        for p in [a.position, b.position] {
                            for v in swept.vertices() {
                                pts.push([p[0] + v[0], p[1] + v[1]]);
                            }
                        }
                        let hull = ConvexPolygon::hull(&pts);
                        let pad = super::occupancy::PADDING * (1.0 + hull.max_abs());
                        TimedPolygon {
                            t: [a.time, b.time],
                            polygon: hull.padded(pad),
                        }
                    })
                    .collect())
            }
            Obstacle::Occupancies { occupancies } => {
                if occupancies.len() > MAX_OBSTACLE_SAMPLES {
                    return Err(obstacle_error(
                        "occupancies",
                        format!("more than {MAX_OBSTACLE_SAMPLES}"),
                    ));
                }
                occupancies
                    .iter()
                    .enumerate()
                    .map(|(i, o)| {
                        if o.t[0].partial_cmp(&o.t[1]).is_none_or(|c| c.is_gt()) {
                            return Err(obstacle_error(
                                format!("occupancies[{i}].t"),
                                "needs start ≤ end",
                            ));
                        }
                        Ok(TimedPolygon {
                            t: o.t,
                            polygon: ConvexPolygon::from_vertices(o.polygon.clone()).map_err(
                                |e| obstacle_error(format!("occupancies[{i}].polygon"), e),
                            )?,
                        })
                    })
                    .collect()
            }
        }
    }
}

/// The first pair `(i, j)` of a primitive's occupancy `i` and an obstacle polygon `j` that
/// overlap in time and collide in the plane, if any.
pub fn first_collision(
    occupancy: &[TimedPolygon],
    obstacle: &[TimedPolygon],
) -> Option<(usize, usize)> {
    for (i, o) in occupancy.iter().enumerate() {
        for (j, b) in obstacle.iter().enumerate() {
            if times_overlap(o.t, b.t) && polygons_collide(&o.polygon, &b.polygon) {
                return Some((i, j));
            }
        }
    }
    None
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

/// The edge normals of a polygon, each with a vertex of the edge (a segment: its normal and
/// its direction; a point: none).
fn axes(p: &ConvexPolygon) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + '_ {
    let v = p.vertices();
    let n = v.len();
    let segment = (n == 2).then(|| {
        let d = [v[1][0] - v[0][0], v[1][1] - v[0][1]];
        [([-d[1], d[0]], v[0]), (d, v[0])]
    });
    let edges = (n >= 3)
        .then_some(0..n)
        .into_iter()
        .flatten()
        .map(move |i| {
            let (a, b) = (v[i], v[(i + 1) % n]);
            ([b[1] - a[1], a[0] - b[0]], a)
        });
    segment.into_iter().flatten().chain(edges)
}

/// Whether the axis `n` separates `own` (whose edge gave `n`, `on` a vertex of that edge)
/// from `other` by more than `tol·s·‖n‖`. `on`'s projection lies in `own`'s, so unless it
/// already clears `other`'s projection by `tol·s·max(|n₀|, |n₁|)` (a lower bound of the
/// tolerance) the axis cannot separate and `own` is not projected at all: the answer is
/// that of the full test, computed from the same values.
fn separates(
    own: &ConvexPolygon,
    other: &ConvexPolygon,
    n: [f64; 2],
    on: [f64; 2],
    tol: f64,
    s: f64,
) -> bool {
    let len_lo = n[0].abs().max(n[1].abs());
    if len_lo == 0.0 {
        return false;
    }
    let (olo, ohi) = project(other, n);
    let e = on[0] * n[0] + on[1] * n[1];
    let t_lo = tol * s * len_lo;
    if !(e + t_lo < olo || ohi + t_lo < e) {
        return false;
    }
    let t = tol * s * n[0].hypot(n[1]);
    let (plo, phi) = project(own, n);
    phi + t < olo || ohi + t < plo
}

/// `true` unless a separating axis (an edge normal of either polygon, or for points the
/// coordinate axes) shows a gap larger than the tolerance (module docs): a touch is a
/// collision.
pub fn polygons_collide(a: &ConvexPolygon, b: &ConvexPolygon) -> bool {
    polygons_collide_with(a, b, COLLISION_TOL)
}

/// [`polygons_collide`] with the relative tolerance `tol` in place of [`COLLISION_TOL`].
pub fn polygons_collide_with(a: &ConvexPolygon, b: &ConvexPolygon, tol: f64) -> bool {
    if a.vertices().is_empty() || b.vertices().is_empty() {
        return false;
    }
    let s = 1.0 + a.max_abs().max(b.max_abs());
    let mut any = false;
    for (own, other) in [(a, b), (b, a)] {
        for (n, on) in axes(own) {
            any = true;
            if separates(own, other, n, on, tol, s) {
                return false;
            }
        }
    }
    if !any {
        // Two points: the coordinate axes.
        for n in [[1.0, 0.0], [0.0, 1.0]] {
            let (alo, ahi) = project(a, n);
            let (blo, bhi) = project(b, n);
            if ahi + tol * s < blo || bhi + tol * s < alo {
                return false;
            }
        }
    }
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

    #[test]
    fn a_moving_obstacle_is_covered_between_its_samples() {
        // A 4 × 2 rectangle driving and turning: every corner at interpolated poses lies in
        // the occupancy of its interval.
        let poses: Vec<TimedPose> = (0..6)
            .map(|k| TimedPose {
                time: 0.5 * k as f64,
                position: [5.0 * k as f64, 0.3 * (k * k) as f64],
                orientation: 0.1 * k as f64,
            })
            .collect();
        let obstacle = Obstacle::Trajectory {
            shape: Shape::Rectangle {
                length: 4.0,
                width: 2.0,
                center: [0.0, 0.0],
                orientation: 0.0,
            },
            trajectory: poses.clone(),
        };
        let occ = obstacle.timed_polygons().unwrap();
        assert_eq!(occ.len(), 5);
        let mut rng = SplitMix64::new(4);
        for (k, o) in occ.iter().enumerate() {
            let (a, b) = (poses[k], poses[k + 1]);
            for _ in 0..200 {
                let s = rng.uniform();
                let p = [
                    a.position[0] + s * (b.position[0] - a.position[0]),
                    a.position[1] + s * (b.position[1] - a.position[1]),
                ];
                let psi = a.orientation + s * (b.orientation - a.orientation);
                let (sn, cs) = psi.sin_cos();
                for c in [[2.0, 1.0], [-2.0, 1.0], [-2.0, -1.0], [2.0, -1.0]] {
                    let q = [p[0] + cs * c[0] - sn * c[1], p[1] + sn * c[0] + cs * c[1]];
                    assert!(o.polygon.contains(q, 0.0), "{q:?} at interval {k}");
                }
            }
        }
        // A static box at the obstacle's path collides during [0.5, 1.0], not later.
        let car = vec![TimedPolygon {
            t: [0.6, 0.7],
            polygon: square([7.5, 0.5], 0.5),
        }];
        assert_eq!(first_collision(&car, &occ), Some((0, 1)));
        let later = vec![TimedPolygon {
            t: [2.6, 2.7],
            polygon: square([7.5, 0.5], 0.5),
        }];
        assert_eq!(first_collision(&later, &occ), None);
        // Bad obstacles name the member.
        let bad = Obstacle::Trajectory {
            shape: Shape::Circle {
                center: [0.0, 0.0],
                radius: 1.0,
            },
            trajectory: vec![poses[1], poses[0]],
        };
        assert_eq!(
            bad.timed_polygons().unwrap_err().field,
            "trajectory[1].time"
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

    /// Every axis projected in full (the definition the pruned test must agree with).
    fn full_separating_axes(a: &ConvexPolygon, b: &ConvexPolygon, tol: f64) -> bool {
        if a.vertices().is_empty() || b.vertices().is_empty() {
            return false;
        }
        let s = 1.0 + a.max_abs().max(b.max_abs());
        let mut candidates: Vec<[f64; 2]> = axes(a).chain(axes(b)).map(|(n, _)| n).collect();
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
            let tol = tol * s * len;
            if ahi + tol < blo || bhi + tol < alo {
                return false;
            }
        }
        true
    }

    #[test]
    fn pruned_axes_give_the_full_tests_answer() {
        let mut rng = SplitMix64::new(91);
        let mut agree = [0usize; 2];
        for k in 0..20_000 {
            let mut poly = |n: usize, r: f64| {
                let c = [rng.uniform_in(-2.0, 2.0), rng.uniform_in(-2.0, 2.0)];
                let pts: Vec<[f64; 2]> = (0..n)
                    .map(|_| {
                        let t = rng.uniform_in(0.0, std::f64::consts::TAU);
                        [c[0] + r * t.cos(), c[1] + r * t.sin()]
                    })
                    .collect();
                ConvexPolygon::hull(&pts)
            };
            // Points, segments, small and many-sided polygons; near-touching pairs at the
            // tolerance's scale.
            let a = poly(1 + k % 40, 1.0);
            let mut b = poly(1 + (k / 40) % 6, 0.5);
            if k % 3 == 0 {
                let gap = [0.0, 1e-13, 1e-12, 3e-12, 1e-9][k % 5];
                let right = a.vertices().iter().map(|v| v[0]).fold(f64::MIN, f64::max);
                let left = b.vertices().iter().map(|v| v[0]).fold(f64::MAX, f64::min);
                let shifted: Vec<[f64; 2]> = b
                    .vertices()
                    .iter()
                    .map(|v| [v[0] - left + right + gap, v[1]])
                    .collect();
                b = ConvexPolygon::hull(&shifted);
            }
            for tol in [COLLISION_TOL, 1000.0 * COLLISION_TOL] {
                let full = full_separating_axes(&a, &b, tol);
                assert_eq!(
                    polygons_collide_with(&a, &b, tol),
                    full,
                    "{a:?} {b:?} {tol}"
                );
                assert_eq!(polygons_collide_with(&b, &a, tol), full);
                agree[full as usize] += 1;
            }
        }
        assert!(agree[0] > 5000 && agree[1] > 5000, "{agree:?}");
    }
}
