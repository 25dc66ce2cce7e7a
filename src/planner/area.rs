//! The drivable area: a union of convex polygons (e.g. lanes) that every occupancy of a plan
//! must lie inside. A lane change straddles two lanes, so containment in the *union* is needed,
//! not in one polygon.
//!
//! **Test.** `P ⊆ ⋃ Qᵢ` is decided by subtraction: start from the pieces `{P}`, and for every
//! `Qᵢ` whose bounding box meets `P`'s, replace each piece by its convex parts outside `Qᵢ`
//! (clipped by the half-planes of `Qᵢ`'s edges, Sutherland–Hodgman). `P` is inside when no
//! piece of positive area remains. A piece count beyond [`MAX_PIECES`] answers "not inside"
//! (never a false "inside").
//!
//! **Tolerance.** Each `Qᵢ` is grown by `AREA_TOL·(1 + s)` (`s` its largest absolute
//! coordinate) before the test, so two lanes sharing an edge overlap and no sliver of rounding
//! width survives between them; the answer is "inside the union grown by that much". Rounding
//! in the clipping (a few ulps of `s`) is far below the growth, so a polygon that leaves the
//! grown union by more than rounding is never reported inside.

use rstar::primitives::{GeomWithData, Rectangle};
use rstar::{AABB, RTree};

use super::polygon::ConvexPolygon;

/// Relative growth of every drivable-area polygon.
pub const AREA_TOL: f64 = 1e-9;
/// Most pieces the subtraction keeps before answering "not inside".
pub const MAX_PIECES: usize = 4096;

type Indexed = GeomWithData<Rectangle<[f64; 2]>, usize>;

/// A union of convex polygons with a bounding-box index.
pub struct DrivableArea {
    grown: Vec<ConvexPolygon>,
    tree: RTree<Indexed>,
}

/// The bounding box `([xmin, ymin], [xmax, ymax])` of a polygon.
pub fn bounding_box(p: &ConvexPolygon) -> ([f64; 2], [f64; 2]) {
    p.vertices().iter().fold(
        ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
        |(lo, hi), v| {
            (
                [lo[0].min(v[0]), lo[1].min(v[1])],
                [hi[0].max(v[0]), hi[1].max(v[1])],
            )
        },
    )
}

impl DrivableArea {
    /// The union of `polygons` (each grown by the tolerance, module docs).
    pub fn new(polygons: &[ConvexPolygon]) -> DrivableArea {
        DrivableArea::with_tolerance(polygons, AREA_TOL)
    }

    /// The union of `polygons`, each grown by `tol·(1 + s)` instead of [`AREA_TOL`].
    pub fn with_tolerance(polygons: &[ConvexPolygon], tol: f64) -> DrivableArea {
        let grown: Vec<ConvexPolygon> = polygons
            .iter()
            .map(|p| p.padded(tol * (1.0 + p.max_abs())))
            .collect();
        let tree = RTree::bulk_load(
            grown
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    let (lo, hi) = bounding_box(p);
                    GeomWithData::new(Rectangle::from_corners(lo, hi), i)
                })
                .collect(),
        );
        DrivableArea { grown, tree }
    }

    /// The grown polygons, in the order given.
    pub fn polygons(&self) -> &[ConvexPolygon] {
        &self.grown
    }

    /// `true` if `p` lies in the (grown) union (module docs).
    pub fn contains(&self, p: &ConvexPolygon) -> bool {
        if p.vertices().is_empty() {
            return true;
        }
        let (lo, hi) = bounding_box(p);
        let mut candidates: Vec<usize> = self
            .tree
            .locate_in_envelope_intersecting(AABB::from_corners(lo, hi))
            .map(|e| e.data)
            .collect();
        candidates.sort_unstable();
        // One polygon holding every vertex holds the convex polygon.
        if candidates
            .iter()
            .any(|&i| p.vertices().iter().all(|&v| self.grown[i].contains(v, 0.0)))
        {
            return true;
        }
        let mut pieces: Vec<Vec<[f64; 2]>> = vec![p.vertices().to_vec()];
        for &i in &candidates {
            let q = self.grown[i].vertices();
            let mut next = Vec::new();
            for piece in &pieces {
                subtract(piece, q, &mut next);
                if next.len() > MAX_PIECES {
                    return false;
                }
            }
            pieces = next;
            if pieces.is_empty() {
                return true;
            }
        }
        pieces.is_empty()
    }
}

/// The half-plane `{x : n·x ≤ c}`.
#[derive(Clone, Copy)]
struct HalfPlane {
    n: [f64; 2],
    c: f64,
}

impl HalfPlane {
    fn value(&self, x: [f64; 2]) -> f64 {
        self.n[0] * x[0] + self.n[1] * x[1] - self.c
    }
    fn flipped(self) -> HalfPlane {
        HalfPlane {
            n: [-self.n[0], -self.n[1]],
            c: -self.c,
        }
    }
}

/// `poly ∩ h` for a convex polygon (Sutherland–Hodgman against one half-plane).
fn clip(poly: &[[f64; 2]], h: HalfPlane) -> Vec<[f64; 2]> {
    let n = poly.len();
    let mut out = Vec::with_capacity(n + 1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let (va, vb) = (h.value(a), h.value(b));
        if va <= 0.0 {
            out.push(a);
        }
        if (va < 0.0 && vb > 0.0) || (va > 0.0 && vb < 0.0) {
            let t = va / (va - vb);
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
    out
}

/// Twice the signed area.
fn double_area(p: &[[f64; 2]]) -> f64 {
    let n = p.len();
    (0..n)
        .map(|i| {
            let (a, b) = (p[i], p[(i + 1) % n]);
            a[0] * b[1] - a[1] * b[0]
        })
        .sum()
}

fn has_area(p: &[[f64; 2]]) -> bool {
    p.len() >= 3 && double_area(p) > 0.0
}

/// Pushes the convex parts of `piece \ q` (`q` counter-clockwise) onto `out`.
fn subtract(piece: &[[f64; 2]], q: &[[f64; 2]], out: &mut Vec<Vec<[f64; 2]>>) {
    let m = q.len();
    if m < 3 {
        out.push(piece.to_vec());
        return;
    }
    let mut rest = piece.to_vec();
    for i in 0..m {
        let (a, b) = (q[i], q[(i + 1) % m]);
        // Inside q is left of a → b: (b − a) × (x − a) ≥ 0, i.e. n·x ≤ n·a with n the
        // right-hand normal.
        let n = [b[1] - a[1], a[0] - b[0]];
        let inside = HalfPlane {
            n,
            c: n[0] * a[0] + n[1] * a[1],
        };
        let outside = clip(&rest, inside.flipped());
        if has_area(&outside) {
            out.push(outside);
        }
        rest = clip(&rest, inside);
        if !has_area(&rest) {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> ConvexPolygon {
        ConvexPolygon::from_vertices(vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]).unwrap()
    }

    #[test]
    fn lane_changes_straddle_two_lanes() {
        // Two lanes sharing the edge y = 0.
        let area = DrivableArea::new(&[rect(0.0, -3.5, 100.0, 0.0), rect(0.0, 0.0, 100.0, 3.5)]);
        // Straddling the shared edge: inside the union, in neither lane alone.
        assert!(area.contains(&rect(10.0, -1.0, 15.0, 1.0)));
        // Touching the outer boundary from inside is inside.
        assert!(area.contains(&rect(10.0, -3.5, 15.0, 3.5)));
        // Leaving the road by 1e-6 is not.
        assert!(!area.contains(&rect(10.0, -1.0, 15.0, 3.5 + 1e-6)));
        assert!(!area.contains(&rect(99.0, -1.0, 100.0 + 1e-6, 1.0)));
        // A gap between two lane pieces is found.
        let gap = DrivableArea::new(&[rect(0.0, 0.0, 10.0, 3.5), rect(10.001, 0.0, 20.0, 3.5)]);
        assert!(!gap.contains(&rect(9.0, 1.0, 11.0, 2.0)));
        assert!(gap.contains(&rect(10.002, 1.0, 11.0, 2.0)));
        // Nothing: not inside.
        assert!(!DrivableArea::new(&[]).contains(&rect(0.0, 0.0, 1.0, 1.0)));
    }

    /// Against an independent oracle: random convex polygons over unions of random convex
    /// polygons, the area left outside by `geo`'s boolean operations.
    #[test]
    fn agrees_with_point_sampling() {
        let mut rng = SplitMix64::new(3);
        let mut inside = 0;
        for _ in 0..300 {
            let mut parts = Vec::new();
            for _ in 0..(1 + rng.next_u64() % 4) {
                let (x, y) = (rng.uniform_in(-2.0, 2.0), rng.uniform_in(-2.0, 2.0));
                let pts: Vec<[f64; 2]> = (0..(3 + rng.next_u64() % 4))
                    .map(|_| [x + rng.uniform_in(-2.0, 2.0), y + rng.uniform_in(-2.0, 2.0)])
                    .collect();
                let h = ConvexPolygon::hull(&pts);
                if h.vertices().len() >= 3 {
                    parts.push(h);
                }
            }
            let area = DrivableArea::new(&parts);
            let (x, y) = (rng.uniform_in(-1.0, 1.0), rng.uniform_in(-1.0, 1.0));
            let r = rng.uniform_in(0.05, 1.0);
            let pts: Vec<[f64; 2]> = (0..5)
                .map(|_| [x + rng.uniform_in(-r, r), y + rng.uniform_in(-r, r)])
                .collect();
            let p = ConvexPolygon::hull(&pts);
            if p.vertices().len() < 3 {
                continue;
            }
            let claimed = area.contains(&p);
            // The oracle: the area of P minus the union, by geo's boolean operations.
            use geo::{Area, BooleanOps};
            let to_geo = |q: &ConvexPolygon| {
                geo::MultiPolygon::new(vec![geo::Polygon::new(
                    geo::LineString::from(
                        q.vertices()
                            .iter()
                            .map(|v| (v[0], v[1]))
                            .collect::<Vec<_>>(),
                    ),
                    vec![],
                )])
            };
            let mut rest = to_geo(&p);
            for q in &parts {
                rest = rest.difference(&to_geo(q));
            }
            let outside_area = rest.unsigned_area();
            if claimed {
                inside += 1;
                assert!(
                    outside_area < 1e-9,
                    "claimed inside, {outside_area} outside"
                );
            } else {
                assert!(outside_area > 0.0, "claimed outside, nothing outside");
            }
        }
        assert!(inside > 20, "{inside}");
    }
}
