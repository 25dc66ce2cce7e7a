//! Convex polygons in the plane: validation of user-given bodies, convex hulls of point
//! clouds, point containment, and rigid motions enclosed in outward-rounded arithmetic.

use serde::{Deserialize, Serialize};

use crate::sets::Interval;

/// Most vertices a user-given polygon may have.
pub const MAX_POLYGON_VERTICES: usize = 1000;

/// A convex polygon, vertices counter-clockwise without repetition (a point or a segment are
/// allowed as degenerate occupancies, never as bodies).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ConvexPolygon {
    vertices: Vec<[f64; 2]>,
}

/// Why a polygon was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolygonError {
    #[error("needs at least 3 vertices, got {0}")]
    TooFew(usize),
    #[error("more than {MAX_POLYGON_VERTICES} vertices")]
    TooMany,
    #[error("vertex {0} is not finite")]
    NotFinite(usize),
    #[error("vertex {0} repeats the previous vertex")]
    Repeated(usize),
    #[error(
        "not convex: the turn at vertex {0} goes the other way (vertices must go round once, counter-clockwise or clockwise)"
    )]
    NotConvex(usize),
    #[error("the vertices lie on one line (zero area)")]
    Flat,
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

impl ConvexPolygon {
    /// A user-given convex polygon (a vehicle body, an obstacle): at least 3 finite vertices
    /// going round once in either direction, every turn the same way (collinear vertices
    /// allowed), non-zero area. Stored counter-clockwise.
    pub fn from_vertices(vertices: Vec<[f64; 2]>) -> Result<ConvexPolygon, PolygonError> {
        let n = vertices.len();
        if n < 3 {
            return Err(PolygonError::TooFew(n));
        }
        if n > MAX_POLYGON_VERTICES {
            return Err(PolygonError::TooMany);
        }
        if let Some(i) = vertices
            .iter()
            .position(|v| !v[0].is_finite() || !v[1].is_finite())
        {
            return Err(PolygonError::NotFinite(i));
        }
        if let Some(i) = (0..n).find(|&i| vertices[i] == vertices[(i + n - 1) % n]) {
            return Err(PolygonError::Repeated(i));
        }
        let turns: Vec<f64> = (0..n)
            .map(|i| {
                cross(
                    vertices[(i + n - 1) % n],
                    vertices[i],
                    vertices[(i + 1) % n],
                )
            })
            .collect();
        let orientation = match turns.iter().find(|t| **t != 0.0) {
            Some(t) => t.signum(),
            None => return Err(PolygonError::Flat),
        };
        if let Some(i) = turns.iter().position(|t| t * orientation < 0.0) {
            return Err(PolygonError::NotConvex(i));
        }
        // Every turn the same way is convex only if the boundary goes round once: the edge
        // directions must turn through 2π in total, not a multiple.
        let mut total = 0.0;
        for i in 0..n {
            let (a, b, c) = (
                vertices[(i + n - 1) % n],
                vertices[i],
                vertices[(i + 1) % n],
            );
            let d1 = [b[0] - a[0], b[1] - a[1]];
            let d2 = [c[0] - b[0], c[1] - b[1]];
            total += (d1[0] * d2[1] - d1[1] * d2[0]).atan2(d1[0] * d2[0] + d1[1] * d2[1]);
        }
        if (total.abs() - 2.0 * std::f64::consts::PI).abs() > 1e-6 {
            return Err(PolygonError::NotConvex(0));
        }
        let mut vertices = vertices;
        if orientation < 0.0 {
            vertices.reverse();
        }
        Ok(ConvexPolygon { vertices })
    }

    /// The convex hull of points (Andrew's monotone chain); collinear points dropped. Exact
    /// orientation decisions are not needed for soundness: a point misjudged as inside lies
    /// within rounding of the hull's boundary, below the padding callers add.
    pub fn hull(points: &[[f64; 2]]) -> ConvexPolygon {
        let mut p: Vec<[f64; 2]> = points.to_vec();
        p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        p.dedup();
        if p.len() <= 2 {
            return ConvexPolygon { vertices: p };
        }
        let mut lower: Vec<[f64; 2]> = Vec::new();
        for &q in &p {
            while lower.len() >= 2
                && cross(lower[lower.len() - 2], lower[lower.len() - 1], q) <= 0.0
            {
                lower.pop();
            }
            lower.push(q);
        }
        let mut upper: Vec<[f64; 2]> = Vec::new();
        for &q in p.iter().rev() {
            while upper.len() >= 2
                && cross(upper[upper.len() - 2], upper[upper.len() - 1], q) <= 0.0
            {
                upper.pop();
            }
            upper.push(q);
        }
        lower.pop();
        upper.pop();
        lower.extend(upper);
        ConvexPolygon { vertices: lower }
    }

    pub fn vertices(&self) -> &[[f64; 2]] {
        &self.vertices
    }

    /// Largest absolute coordinate.
    pub fn max_abs(&self) -> f64 {
        self.vertices
            .iter()
            .map(|v| v[0].abs().max(v[1].abs()))
            .fold(0.0, f64::max)
    }

    /// `true` if `p` lies in the polygon or within `tol` of it (closed).
    pub fn contains(&self, p: [f64; 2], tol: f64) -> bool {
        let v = &self.vertices;
        match v.len() {
            0 => false,
            1 => (p[0] - v[0][0]).abs() <= tol && (p[1] - v[0][1]).abs() <= tol,
            _ => {
                let n = v.len();
                (0..n).all(|i| {
                    let (a, b) = (v[i], v[(i + 1) % n]);
                    if tol == 0.0 {
                        // Without a tolerance the edge length does not matter (−0·len = −0).
                        cross(a, b, p) >= 0.0
                    } else {
                        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
                        cross(a, b, p) >= -tol * len
                    }
                }) && (n > 2 || {
                    // A segment: also within its extent.
                    let (a, b) = (v[0], v[1]);
                    let t = ((p[0] - a[0]) * (b[0] - a[0]) + (p[1] - a[1]) * (b[1] - a[1]))
                        / ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2));
                    let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
                    t >= -tol / len && t <= 1.0 + tol / len && cross(a, b, p) <= tol * len
                })
            }
        }
    }

    /// A superset of `P ⊕ [−ε, ε]²`: every vertex replaced by the four corners of its
    /// ε-box, then the hull.
    pub fn padded(&self, eps: f64) -> ConvexPolygon {
        let pts: Vec<[f64; 2]> = self
            .vertices
            .iter()
            .flat_map(|v| {
                [
                    [v[0] - eps, v[1] - eps],
                    [v[0] + eps, v[1] - eps],
                    [v[0] + eps, v[1] + eps],
                    [v[0] - eps, v[1] + eps],
                ]
            })
            .collect();
        ConvexPolygon::hull(&pts)
    }

    /// A superset of the image under `p ↦ R(φ)·F·p + d` (`F` = reflection of the listed
    /// axes, before the rotation), with `cos φ` and `sin φ` enclosed in outward-rounded
    /// interval arithmetic ([`ConvexPolygon::moved_by`]).
    pub fn moved(&self, phi: f64, shift: [f64; 2], flip: [bool; 2]) -> ConvexPolygon {
        let (c, s) = (Interval::point(phi).cos(), Interval::point(phi).sin());
        self.moved_by(c, s, shift, flip)
    }

    /// [`ConvexPolygon::moved`] with enclosures `c ∋ cos φ`, `s ∋ sin φ` computed once for
    /// many polygons. Linear in the vertices: each vertex `p` is mapped in plain f64 with the
    /// enclosures' midpoints, `m = fl(R̂·F·p + d)`, which lies within
    /// `e = w·(|p₀| + |p₁|) + 2ε_mach·(|p₀| + |p₁| + |d|_∞)` per axis of the exact image
    /// (`w` the larger width of `c` and `s`; the rounding of two products and two sums is
    /// below `γ₃ < 2ε_mach` of the magnitudes, `|ĉ|, |ŝ| ≤ 1`). The points `mᵢ` keep the
    /// polygon's order; scaling them about their centroid `g` by `1 + ε` with `ε·h ≥ ρ` (`h`
    /// the least distance from `g` to an edge line, `ρ = 2·max e` bounding `√2·e` plus 16
    /// ulps of the scale for the rounding of the centroid, the distances and the scaling)
    /// moves every edge out by at least `ρ`, so the result contains `conv{mᵢ} ⊕ B(ρ)` and
    /// with it the exact image. Degenerate polygons (`h = 0`) take the hull of the corners
    /// of the vertices' image boxes in outward-rounded interval arithmetic.
    pub fn moved_by(
        &self,
        c: Interval,
        s: Interval,
        shift: [f64; 2],
        flip: [bool; 2],
    ) -> ConvexPolygon {
        let n = self.vertices.len();
        if n < 3 {
            return self.moved_by_boxes(c, s, shift, flip);
        }
        let (cm, sm) = (0.5 * (c.lo() + c.hi()), 0.5 * (s.lo() + s.hi()));
        let w = (c.hi() - c.lo()).max(s.hi() - s.lo());
        let d_abs = shift[0].abs().max(shift[1].abs());
        let mut e: f64 = 0.0;
        let mut mids = Vec::with_capacity(n);
        let mut g = [0.0, 0.0];
        for v in &self.vertices {
            let x = if flip[0] { -v[0] } else { v[0] };
            let y = if flip[1] { -v[1] } else { v[1] };
            let m = [cm * x - sm * y + shift[0], sm * x + cm * y + shift[1]];
            let size = x.abs() + y.abs();
            e = e.max(w * size + 2.0 * f64::EPSILON * (size + d_abs));
            g = [g[0] + m[0] / n as f64, g[1] + m[1] / n as f64];
            mids.push(m);
        }
        let mut h = f64::INFINITY;
        for i in 0..n {
            let (a, b) = (mids[i], mids[(i + 1) % n]);
            let len = ((b[0] - a[0]) * (b[0] - a[0]) + (b[1] - a[1]) * (b[1] - a[1])).sqrt();
            let d = cross(a, b, g) / len;
            // A reflex turn (rounding) or a zero-length edge: not decided here.
            if !(d.is_finite()) || d <= 0.0 {
                h = 0.0;
                break;
            }
            h = h.min(d);
        }
        let scale = mids
            .iter()
            .map(|m| m[0].abs().max(m[1].abs()))
            .fold(g[0].abs().max(g[1].abs()), f64::max);
        let rho = 2.0 * e * (1.0 + 4.0 * f64::EPSILON) + 16.0 * f64::EPSILON * (1.0 + scale);
        let eps = 2.0 * rho / h;
        if !(h > 0.0 && eps.is_finite() && eps < 1.0) {
            return self.moved_by_boxes(c, s, shift, flip);
        }
        ConvexPolygon {
            vertices: mids
                .iter()
                .map(|m| {
                    [
                        g[0] + (1.0 + eps) * (m[0] - g[0]),
                        g[1] + (1.0 + eps) * (m[1] - g[1]),
                    ]
                })
                .collect(),
        }
    }

    /// The hull of the corners of the vertices' image boxes in outward-rounded interval
    /// arithmetic (a superset of the exact image; sorting makes it `n log n`).
    fn moved_by_boxes(
        &self,
        c: Interval,
        s: Interval,
        shift: [f64; 2],
        flip: [bool; 2],
    ) -> ConvexPolygon {
        let mut pts = Vec::with_capacity(4 * self.vertices.len());
        for v in &self.vertices {
            let x = Interval::point(if flip[0] { -v[0] } else { v[0] });
            let y = Interval::point(if flip[1] { -v[1] } else { v[1] });
            let px = c * x - s * y + Interval::point(shift[0]);
            let py = s * x + c * y + Interval::point(shift[1]);
            push_corners(&mut pts, px, py);
        }
        ConvexPolygon::hull(&pts)
    }
}

impl ConvexPolygon {
    /// The vertices mapped by `p ↦ R p + shift` (`R` the rotation with `cos`, `sin`) in plain
    /// f64: each vertex within `4·2⁻⁵³·(2|p| + |shift|)` of its exact image, the order kept.
    /// Not a superset — for filters whose acceptances are re-checked with stricter margins
    /// (the planner's search; its checker uses [`ConvexPolygon::moved`]).
    pub fn rotated_approx(&self, cos: f64, sin: f64, shift: [f64; 2]) -> ConvexPolygon {
        ConvexPolygon {
            vertices: self
                .vertices
                .iter()
                .map(|v| {
                    [
                        cos * v[0] - sin * v[1] + shift[0],
                        sin * v[0] + cos * v[1] + shift[1],
                    ]
                })
                .collect(),
        }
    }
}

/// The four corners of the box `x × y`.
pub(crate) fn push_corners(pts: &mut Vec<[f64; 2]>, x: Interval, y: Interval) {
    pts.push([x.lo(), y.lo()]);
    pts.push([x.hi(), y.lo()]);
    pts.push([x.hi(), y.hi()]);
    pts.push([x.lo(), y.hi()]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// `moved_by` contains the image of every vertex under every rotation `(C, S)` of the
    /// enclosures (their corners and midpoints, mapped in f64 — far below the margins when
    /// the enclosures are wide, a few ulps inside them when they are points), for polygons
    /// of 3 to 80 vertices far from the origin, flips and shifts; and it is tight: within
    /// the images' bounding box grown by the enclosures' effect and 1e-9 of the scale.
    #[test]
    fn moved_polygons_contain_every_image_and_stay_tight() {
        let mut rng = SplitMix64::new(404);
        for k in 0..3000 {
            let n = 3 + k % 78;
            let center = [rng.uniform_in(-1e3, 1e3), rng.uniform_in(-1e3, 1e3)];
            let r = rng.uniform_in(0.05, 5.0);
            let pts: Vec<[f64; 2]> = (0..n)
                .map(|i| {
                    let t =
                        std::f64::consts::TAU * (i as f64 + rng.uniform_in(0.0, 0.5)) / n as f64;
                    [center[0] + r * t.cos(), center[1] + r * t.sin()]
                })
                .collect();
            let poly = ConvexPolygon::hull(&pts);
            let phi = rng.uniform_in(-4.0, 4.0);
            let w = [0.0, 1e-12, 1e-6][k % 3];
            let (c, s) = if w == 0.0 {
                (Interval::point(phi).cos(), Interval::point(phi).sin())
            } else {
                (
                    Interval::new(phi.cos() - w, phi.cos() + 0.5 * w).unwrap(),
                    Interval::new(phi.sin() - 0.5 * w, phi.sin() + w).unwrap(),
                )
            };
            let shift = [rng.uniform_in(-1e3, 1e3), rng.uniform_in(-1e3, 1e3)];
            let flip = [k % 5 == 0, k % 7 == 0];
            let moved = poly.moved_by(c, s, shift, flip);
            let mut images = Vec::new();
            for v in poly.vertices() {
                let x = if flip[0] { -v[0] } else { v[0] };
                let y = if flip[1] { -v[1] } else { v[1] };
                for cc in [c.lo(), c.hi(), 0.5 * (c.lo() + c.hi())] {
                    for ss in [s.lo(), s.hi(), 0.5 * (s.lo() + s.hi())] {
                        let p = [cc * x - ss * y + shift[0], ss * x + cc * y + shift[1]];
                        assert!(moved.contains(p, 0.0), "case {k}: {p:?} outside");
                        images.push(p);
                    }
                }
            }
            let (lo, hi) = images.iter().fold(
                ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
                |(lo, hi), p| {
                    (
                        [lo[0].min(p[0]), lo[1].min(p[1])],
                        [hi[0].max(p[0]), hi[1].max(p[1])],
                    )
                },
            );
            let slack =
                1e-9 * (1.0 + moved.max_abs()) + 20.0 * w * (r + center[0].abs() + center[1].abs());
            for v in moved.vertices() {
                assert!(
                    v[0] >= lo[0] - slack
                        && v[0] <= hi[0] + slack
                        && v[1] >= lo[1] - slack
                        && v[1] <= hi[1] + slack,
                    "case {k}: {v:?} far outside the images"
                );
            }
        }
    }

    #[test]
    fn bodies_must_be_convex_polygons() {
        let square = vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let p = ConvexPolygon::from_vertices(square.clone()).unwrap();
        assert_eq!(p.vertices(), &square[..]);
        // Clockwise input is stored counter-clockwise.
        let mut cw = square.clone();
        cw.reverse();
        assert_eq!(
            ConvexPolygon::from_vertices(cw).unwrap().vertices(),
            &square[..]
        );
        assert_eq!(
            ConvexPolygon::from_vertices(vec![[0.0, 0.0], [1.0, 0.0]]),
            Err(PolygonError::TooFew(2))
        );
        let dent = vec![[0.0, 0.0], [2.0, 0.0], [1.0, 0.5], [2.0, 2.0], [0.0, 2.0]];
        assert!(matches!(
            ConvexPolygon::from_vertices(dent),
            Err(PolygonError::NotConvex(_))
        ));
        // A pentagram turns the same way at every vertex but goes round twice.
        let star: Vec<[f64; 2]> = (0..5)
            .map(|k| {
                let a = 2.0 * std::f64::consts::PI * (2 * k) as f64 / 5.0;
                [a.cos(), a.sin()]
            })
            .collect();
        assert!(matches!(
            ConvexPolygon::from_vertices(star),
            Err(PolygonError::NotConvex(_))
        ));
        assert_eq!(
            ConvexPolygon::from_vertices(vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]),
            Err(PolygonError::Flat)
        );
        assert_eq!(
            ConvexPolygon::from_vertices(vec![[0.0, 0.0], [1.0, f64::NAN], [2.0, 2.0]]),
            Err(PolygonError::NotFinite(1))
        );
    }

    #[test]
    fn hull_and_containment_by_hand() {
        let pts = [
            [0.0, 0.0],
            [2.0, 0.0],
            [1.0, 1.0],
            [2.0, 2.0],
            [0.0, 2.0],
            [1.0, 0.0],
        ];
        let h = ConvexPolygon::hull(&pts);
        assert_eq!(
            h.vertices(),
            &[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]
        );
        assert!(h.contains([1.0, 1.0], 0.0));
        assert!(h.contains([2.0, 1.0], 0.0));
        assert!(!h.contains([2.0 + 1e-9, 1.0], 0.0));
        assert!(h.contains([2.0 + 1e-9, 1.0], 1e-8));
        let moved = h.moved(std::f64::consts::FRAC_PI_2, [10.0, 0.0], [false, false]);
        // (2, 0) ↦ (10, 2); (2, 2) ↦ (8, 2).
        assert!(moved.contains([10.0, 2.0], 0.0) && moved.contains([8.0, 2.0], 0.0));
        assert!(!moved.contains([10.5, 1.0], 0.0));
        let mirrored = h.moved(0.0, [0.0, 0.0], [false, true]);
        assert!(mirrored.contains([1.0, -1.9], 0.0) && !mirrored.contains([1.0, 1.0], 0.0));
    }
}
