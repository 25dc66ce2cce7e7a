//! Occupancy sets of a motion primitive: for each time-interval reachable set `R` the region of
//! the plane the vehicle body may cover, `O ⊇ {p + R(ψ)·b : (p, ψ) ∈ proj(R), b ∈ B}` with `p`
//! the position coordinates, `ψ` the heading and `B` the body polygon in the body frame.
//!
//! Construction (sound, convex): `O = P ⊕ S` with
//! * `P` the exact polygon of the zonotope projection of `R` onto the position coordinates
//!   (polynomial zonotopes enclosed by a zonotope first, thesis Prop. 4.4);
//! * `S ⊇ {R(ψ) b : ψ ∈ [ψ_lo, ψ_hi], b ∈ B}`, the body swept over the heading interval of
//!   `R`'s interval hull: for every body vertex `v` the arc `R(ψ) v` is enclosed by its end
//!   points and, for pieces of the heading interval of half-width `h ≤ 0.05` rad, the
//!   intersection points of the tangents, `R(θ_j) v / cos h` — all in outward-rounded interval
//!   arithmetic, their box corners kept. The hull of the arcs contains every rotated body since
//!   `R(ψ)B = conv{R(ψ)v}`.
//!
//! Decoupling `p` from `ψ` over-approximates (it forgets that a heading goes with certain
//! positions); it never under-approximates. The f64 rounding of the zonotope polygon and of
//! the Minkowski sum is covered by padding the result by `ε = 1e-10·(1 + s)`, `s` the sum of
//! the absolute centre and generator entries and body radius (rounding of those sums is at most
//! `2·(generators + vertices)·2⁻⁵³·s`, far below ε for any set the service accepts).

use serde::{Deserialize, Serialize};

use super::polygon::{ConvexPolygon, PolygonError, push_corners};
use crate::dynamics::Invariance;
use crate::sets::{Interval, Set, SetError, SetResult, Zonotope};

/// Largest half-width of the heading pieces of the swept body (radians): the outer arc
/// polygon lies within `r(1/cos h − 1) ≈ 1.25e-3 r` of the arc.
pub const MAX_PIECE_HALF_WIDTH: f64 = 0.05;
/// Most heading pieces (a full turn or more uses this many over 2π).
pub const MAX_PIECES: usize = 64;
/// Relative padding of every occupancy polygon.
pub const PADDING: f64 = 1e-10;

/// Which state coordinates place the vehicle in the plane, and its body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    /// State indices of the position `(x, y)`.
    pub position: [usize; 2],
    /// State index of the heading ψ (radians); without it the body is not rotated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading: Option<usize>,
    /// The body as a convex polygon in the body frame (x forward, y left, the origin at the
    /// point the position coordinates describe); without it the occupancy is the position
    /// projection alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub body: Option<Vec<[f64; 2]>>,
}

/// Why a vehicle declaration was refused (the member named).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VehicleError {
    #[error("{field}: {message}")]
    Field { field: String, message: String },
}

impl Vehicle {
    /// Indices distinct and in range, the body a convex polygon.
    pub fn validate(&self, states: usize) -> Result<Option<ConvexPolygon>, VehicleError> {
        let bad = |field: &str, message: String| VehicleError::Field {
            field: field.into(),
            message,
        };
        let [x, y] = self.position;
        if x >= states || y >= states || x == y {
            return Err(bad(
                "position",
                format!("two distinct state indices in 0..{states}"),
            ));
        }
        if let Some(h) = self.heading
            && (h >= states || h == x || h == y)
        {
            return Err(bad(
                "heading",
                format!("a state index in 0..{states} other than the position's"),
            ));
        }
        self.body
            .as_ref()
            .map(|b| {
                ConvexPolygon::from_vertices(b.clone())
                    .map_err(|e: PolygonError| bad("body", e.to_string()))
            })
            .transpose()
    }
}

/// The occupancy of one time interval.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Occupancy {
    /// `[t_start, t_end]`.
    pub t: [f64; 2],
    pub polygon: ConvexPolygon,
}

/// The position/heading part of a set as a zonotope over `(x, y[, ψ])`.
fn planar_zonotope(set: &Set, vehicle: &Vehicle) -> SetResult<Zonotope> {
    let mut rows = vec![vehicle.position[0], vehicle.position[1]];
    rows.extend(vehicle.heading);
    if let Some(&k) = rows.iter().find(|&&k| k >= set.dim()) {
        return Err(SetError::Invalid(format!(
            "state index {k} out of range for a set of dimension {}",
            set.dim()
        )));
    }
    match set {
        Set::Zonotope(z) => z.project(&rows),
        Set::Interval(b) => b.to_zonotope().project(&rows),
        Set::PolyZonotope(pz) => {
            let n = pz.dim();
            let a = nalgebra::DMatrix::from_fn(
                rows.len(),
                n,
                |i, j| {
                    if rows[i] == j { 1.0 } else { 0.0 }
                },
            );
            Ok(pz.linear_map(&a)?.to_zonotope())
        }
        other => other.interval_hull()?.to_zonotope().project(&rows),
    }
}

/// A convex polygon containing `{R(ψ) b : ψ ∈ heading, b ∈ body}` (module docs).
pub fn swept_body(body: &ConvexPolygon, heading: Interval) -> ConvexPolygon {
    let width = heading.hi() - heading.lo();
    // A non-finite width (an unbounded heading) counts as a full turn.
    let full_turn = width >= 2.0 * std::f64::consts::PI || !width.is_finite();
    let pieces = if full_turn {
        MAX_PIECES
    } else {
        ((width / (2.0 * MAX_PIECE_HALF_WIDTH)).ceil() as usize).clamp(1, MAX_PIECES)
    };
    let span = if full_turn {
        2.0 * std::f64::consts::PI
    } else {
        width
    };
    // Pieces overlap slightly so that rounding of their centres cannot leave a gap.
    let half = 0.5 * span / pieces as f64 * (1.0 + 1e-9) + 1e-15;
    let secant = Interval::ONE / Interval::point(half).cos();
    let mut pts = Vec::new();
    for v in body.vertices() {
        let (vx, vy) = (Interval::point(v[0]), Interval::point(v[1]));
        let mut rotated = |theta: Interval, scale: Interval| {
            let (c, s) = (theta.cos(), theta.sin());
            push_corners(
                &mut pts,
                (c * vx - s * vy) * scale,
                (s * vx + c * vy) * scale,
            );
        };
        if !full_turn {
            rotated(Interval::point(heading.lo()), Interval::ONE);
            rotated(Interval::point(heading.hi()), Interval::ONE);
        }
        let base = if full_turn { 0.0 } else { heading.lo() };
        for j in 0..pieces {
            let theta = base + (j as f64 + 0.5) * (span / pieces as f64);
            rotated(Interval::point(theta), secant);
        }
    }
    ConvexPolygon::hull(&pts)
}

/// The occupancy polygon of one reachable set (module docs).
pub fn occupancy_polygon(
    set: &Set,
    vehicle: &Vehicle,
    body: Option<&ConvexPolygon>,
) -> SetResult<ConvexPolygon> {
    let z = planar_zonotope(set, vehicle)?;
    let scale = 1.0
        + z.center().iter().map(|v| v.abs()).sum::<f64>()
        + z.generators().iter().map(|v| v.abs()).sum::<f64>()
        + body.map_or(0.0, |b| 2.0 * b.max_abs());
    let position = ConvexPolygon::hull(&z.polygon((0, 1))?);
    let Some(body) = body else {
        return Ok(position.padded(PADDING * scale));
    };
    let swept = match vehicle.heading {
        Some(_) => {
            let hull = z.interval_hull();
            let psi = Interval::new(hull.lower()[2], hull.upper()[2])
                .map_err(|e| SetError::Invalid(format!("heading interval: {e}")))?;
            swept_body(body, psi)
        }
        None => body.clone(),
    };
    let mut sums = Vec::with_capacity(position.vertices().len() * swept.vertices().len());
    for p in position.vertices() {
        for s in swept.vertices() {
            sums.push([p[0] + s[0], p[1] + s[1]]);
        }
    }
    Ok(ConvexPolygon::hull(&sums).padded(PADDING * scale))
}

/// The occupancy of every time-interval set `(t, set)` of a primitive.
pub fn occupancies<'a>(
    sets: impl IntoIterator<Item = (&'a [f64], &'a Set)>,
    vehicle: &Vehicle,
    body: Option<&ConvexPolygon>,
) -> SetResult<Vec<Occupancy>> {
    sets.into_iter()
        .map(|(t, set)| {
            let t = match t {
                [a, b] => [*a, *b],
                [a] => [*a, *a],
                _ => {
                    return Err(SetError::Invalid(
                        "a time interval needs [start, end]".into(),
                    ));
                }
            };
            Ok(Occupancy {
                t,
                polygon: occupancy_polygon(set, vehicle, body)?,
            })
        })
        .collect()
}

/// A pose of a primitive in the world: rotated by `heading` about the frame origin, then
/// shifted by `position`, optionally mirrored first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position: [f64; 2],
    pub heading: f64,
    pub mirror: bool,
}

/// Which plane axes the invariance's mirror flips (the position coordinates among its states).
pub fn mirrored_axes(inv: &Invariance, vehicle: &Vehicle) -> Option<[bool; 2]> {
    let m = inv.mirror.as_ref()?;
    Some([
        m.states.contains(&vehicle.position[0]),
        m.states.contains(&vehicle.position[1]),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    use crate::rng::SplitMix64;

    fn car_body() -> ConvexPolygon {
        ConvexPolygon::from_vertices(vec![[-1.0, -0.9], [3.5, -0.9], [3.5, 0.9], [-1.0, 0.9]])
            .unwrap()
    }

    /// Every point `p + R(ψ) b` for (p, ψ) from the set (factor corners and random factors) and
    /// b from the body (vertices and random convex combinations) lies in the polygon.
    fn assert_covers(set: &Set, vehicle: &Vehicle, body: &ConvexPolygon, samples: usize) {
        let poly = occupancy_polygon(set, vehicle, Some(body)).unwrap();
        let mut rng = SplitMix64::new(7);
        let states: Vec<DVector<f64>> = match set {
            Set::Zonotope(z) => {
                let mut s: Vec<DVector<f64>> = z.vertex_candidates().unwrap_or_default();
                for _ in 0..samples {
                    let f = DVector::from_fn(z.num_generators(), |_, _| rng.uniform_in(-1.0, 1.0));
                    s.push(z.center() + z.generators() * f);
                }
                s
            }
            Set::PolyZonotope(pz) => {
                let mut s = pz.sample_corners(&mut rng, samples);
                s.extend(pz.sample(&mut rng, samples));
                s
            }
            _ => unreachable!(),
        };
        let vs = body.vertices();
        for x in &states {
            let (px, py) = (x[vehicle.position[0]], x[vehicle.position[1]]);
            let psi = vehicle.heading.map_or(0.0, |h| x[h]);
            let (s, c) = psi.sin_cos();
            let mut bodies: Vec<[f64; 2]> = vs.to_vec();
            for _ in 0..4 {
                let (i, j) = (
                    rng.next_u64() as usize % vs.len(),
                    rng.next_u64() as usize % vs.len(),
                );
                let t = rng.uniform();
                bodies.push([
                    t * vs[i][0] + (1.0 - t) * vs[j][0],
                    t * vs[i][1] + (1.0 - t) * vs[j][1],
                ]);
            }
            for b in bodies {
                let q = [px + c * b[0] - s * b[1], py + s * b[0] + c * b[1]];
                assert!(poly.contains(q, 0.0), "{q:?} outside for state {x}");
            }
        }
    }

    #[test]
    fn car_occupancy_covers_sampled_bodies() {
        // [v, ψ, x, y] with a wide heading range (one time interval of a turn).
        let z = Zonotope::new(
            DVector::from_vec(vec![10.0, 0.6, 5.0, 2.0]),
            DMatrix::from_row_slice(
                4,
                5,
                &[
                    0.3, 0.0, 0.0, 0.0, 0.1, //
                    0.0, 0.25, 0.0, 0.05, 0.0, //
                    0.0, 0.0, 0.8, 0.2, 0.1, //
                    0.0, 0.1, 0.3, 0.4, 0.0,
                ],
            ),
        )
        .unwrap();
        let vehicle = Vehicle {
            position: [2, 3],
            heading: Some(1),
            body: None,
        };
        assert_covers(&Set::Zonotope(z.clone()), &vehicle, &car_body(), 2000);
        // A triangle body (another vehicle shape) and a full turn of heading.
        let tri = ConvexPolygon::from_vertices(vec![[0.0, -0.5], [2.0, 0.0], [0.0, 0.5]]).unwrap();
        assert_covers(&Set::Zonotope(z.clone()), &vehicle, &tri, 2000);
        let spin = Zonotope::new(
            DVector::from_vec(vec![1.0, 0.0, 0.0, 0.0]),
            DMatrix::from_row_slice(4, 2, &[0.0, 0.0, 4.0, 0.0, 0.1, 0.0, 0.0, 0.1]),
        )
        .unwrap();
        assert_covers(&Set::Zonotope(spin), &vehicle, &tri, 2000);
    }

    #[test]
    fn polynomial_zonotope_occupancy_covers_samples() {
        use crate::sets::PolyZonotope;
        let pz = PolyZonotope::new(
            DVector::from_vec(vec![10.0, 0.3, 1.0, 1.0]),
            DMatrix::from_row_slice(
                4,
                3,
                &[
                    0.2, 0.0, 0.0, //
                    0.0, 0.1, 0.05, //
                    0.5, 0.0, 0.3, //
                    0.0, 0.4, 0.3,
                ],
            ),
            DMatrix::from_row_slice(4, 1, &[0.0, 0.01, 0.05, 0.05]),
            DMatrix::from_row_slice(2, 3, &[1, 0, 1, 0, 1, 1]),
            vec![1, 2],
        )
        .unwrap();
        let vehicle = Vehicle {
            position: [2, 3],
            heading: Some(1),
            body: None,
        };
        assert_covers(&Set::PolyZonotope(pz), &vehicle, &car_body(), 2000);
    }

    #[test]
    fn without_heading_or_body_by_hand() {
        // A box [4, 6] × [1, 3]; no heading, unit-square body: the box grown by the square.
        let z = Zonotope::new(
            DVector::from_vec(vec![5.0, 2.0]),
            DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 1.0]),
        )
        .unwrap();
        let vehicle = Vehicle {
            position: [0, 1],
            heading: None,
            body: None,
        };
        let plain = occupancy_polygon(&Set::Zonotope(z.clone()), &vehicle, None).unwrap();
        assert_eq!(plain.vertices().len(), 4);
        assert!((plain.vertices()[0][0] - 4.0).abs() < 1e-8 && plain.vertices()[0][0] < 4.0);
        let sq = ConvexPolygon::from_vertices(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
            .unwrap();
        let grown = occupancy_polygon(&Set::Zonotope(z), &vehicle, Some(&sq)).unwrap();
        for corner in [[4.0, 1.0], [7.0, 1.0], [7.0, 4.0], [4.0, 4.0]] {
            assert!(grown.contains(corner, 0.0));
        }
        assert!(!grown.contains([7.0 + 1e-6, 2.0], 0.0));
    }

    #[test]
    fn swept_body_is_tight_for_small_heading_ranges() {
        // A point body at (2, 0) swept over [0, 0.1]: within 2(1/cos 0.05 − 1) ≈ 2.5e-3 of the arc.
        let body =
            ConvexPolygon::from_vertices(vec![[2.0, 0.0], [2.0, 1e-3], [1.999, 0.0]]).unwrap();
        let s = swept_body(&body, Interval::new(0.0, 0.1).unwrap());
        let max_r = s
            .vertices()
            .iter()
            .map(|v| (v[0] * v[0] + v[1] * v[1]).sqrt())
            .fold(0.0, f64::max);
        assert!(max_r < 2.0 / 0.05f64.cos() + 1e-3, "{max_r}");
        assert!(s.contains([2.0 * 0.05f64.cos(), 2.0 * 0.05f64.sin()], 0.0));
    }

    #[test]
    fn vehicles_are_validated() {
        let ok = Vehicle {
            position: [2, 3],
            heading: Some(1),
            body: Some(vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),
        };
        assert!(ok.validate(4).unwrap().is_some());
        let mut bad = ok.clone();
        bad.heading = Some(2);
        assert!(
            bad.validate(4)
                .unwrap_err()
                .to_string()
                .starts_with("heading")
        );
        let mut bad = ok.clone();
        bad.body = Some(vec![
            [0.0, 0.0],
            [2.0, 0.0],
            [1.0, 0.5],
            [2.0, 2.0],
            [0.0, 2.0],
        ]);
        assert!(
            bad.validate(4)
                .unwrap_err()
                .to_string()
                .starts_with("body: not convex")
        );
        let mut bad = ok;
        bad.position = [3, 4];
        assert!(bad.validate(4).is_err());
    }
}
