//! Outer approximations of sets projected onto one or two coordinates: what a plot draws.
//!
//! Every function here returns a superset of the exact projection (up to the stated
//! tolerances), so a drawn set never hides a reachable state:
//! * intervals and zonotopes: exact (a zonotope's projection is the zonotope of its projected
//!   generators, [`Zonotope::polygon`]);
//! * polynomial zonotopes: the union of the zonotope enclosures (thesis Prop. 4.4) of the
//!   pieces of `splits` rounds of splitting the dependent factor of the longest generator
//!   ([`PolyZonotope::split_dependent`]), never sampled points;
//! * ellipsoids: the polygon circumscribed by [`SUPPORT_DIRECTIONS`] tangent lines;
//! * H-polytopes: in two dimensions exactly (the constraints clip the plane); in more, the
//!   polygon of [`SUPPORT_DIRECTIONS`] support lines and the projected facet normals, each
//!   support value (an LP) raised by [`LP_TOLERANCE`].

use nalgebra::{DMatrix, DVector};

use crate::sets::{Ellipsoid, HPolytope, PolyZonotope, Set, SetError, Zonotope};

/// Directions of the support lines that bound an ellipsoid or a projected polytope: the
/// circumscribed 64-gon of a disc is `1/cos(π/64) − 1 ≈ 0.12 %` larger in radius.
pub const SUPPORT_DIRECTIONS: usize = 64;

/// Added to every LP support value `h` as `LP_TOLERANCE·(1 + |h|)`: the interior-point
/// solver's optimum can lie that far inside.
pub const LP_TOLERANCE: f64 = 1e-7;

/// Most pieces a polynomial zonotope is split into (`2^splits`, per set).
pub const MAX_SPLITS: usize = 10;

/// An axis-aligned rectangle `[x0, x1] × [y0, y1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub x: [f64; 2],
    pub y: [f64; 2],
}

impl Rect {
    pub fn polygon(&self) -> Vec<[f64; 2]> {
        vec![
            [self.x[0], self.y[0]],
            [self.x[1], self.y[0]],
            [self.x[1], self.y[1]],
            [self.x[0], self.y[1]],
        ]
    }
}

/// A union of convex polygons in the plane (vertices counter-clockwise; one vertex is a point,
/// two a segment).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Region {
    pub polygons: Vec<Vec<[f64; 2]>>,
}

impl Region {
    /// The bounding box of every vertex (`None` if the region is empty).
    pub fn bounds(&self) -> Option<Rect> {
        let mut it = self.polygons.iter().flatten();
        let first = it.next()?;
        let mut r = Rect {
            x: [first[0]; 2],
            y: [first[1]; 2],
        };
        for p in it {
            r.x = [r.x[0].min(p[0]), r.x[1].max(p[0])];
            r.y = [r.y[0].min(p[1]), r.y[1].max(p[1])];
        }
        Some(r)
    }

    /// Whether `p` lies in one of the polygons, with slack `tol` (absolute, in the plane's
    /// units; a point or segment polygon counts within `tol` of it).
    pub fn contains(&self, p: [f64; 2], tol: f64) -> bool {
        self.polygons
            .iter()
            .any(|poly| convex_contains(poly, p, tol))
    }
}

/// Whether the polygon `poly` contains `p` within distance `tol`: inside by the crossing
/// rule, or within `tol` of an edge. Robust for the nearly degenerate edges of rounded
/// coordinates (no half-plane of a tiny edge decides), and for points and segments.
pub fn convex_contains(poly: &[[f64; 2]], p: [f64; 2], tol: f64) -> bool {
    let k = poly.len();
    if k == 0 {
        return false;
    }
    if k >= 3 {
        let mut inside = false;
        for i in 0..k {
            let (a, b) = (poly[i], poly[(i + 1) % k]);
            if (a[1] > p[1]) != (b[1] > p[1]) {
                let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                if p[0] < x {
                    inside = !inside;
                }
            }
        }
        if inside {
            return true;
        }
    }
    (0..k).any(|i| segment_distance(poly[i], poly[(i + 1) % k], p) <= tol)
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn segment_distance(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let l2 = d[0] * d[0] + d[1] * d[1];
    if l2 == 0.0 {
        return dist(a, p);
    }
    let t = (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0);
    dist([a[0] + t * d[0], a[1] + t * d[1]], p)
}

/// Checks a pair of plotted coordinates against a set's dimension.
pub fn check_dims(dims: (usize, usize), n: usize) -> Result<(), SetError> {
    if dims.0 == dims.1 {
        return Err(SetError::Invalid(format!(
            "the two plotted coordinates must differ (both are {})",
            dims.0
        )));
    }
    check_dim(dims.0, n)?;
    check_dim(dims.1, n)
}

/// Checks a plotted coordinate against a set's dimension.
pub fn check_dim(d: usize, n: usize) -> Result<(), SetError> {
    if d >= n {
        return Err(SetError::Invalid(format!(
            "coordinate {d} out of range: the set has {n} (0..{n})"
        )));
    }
    Ok(())
}

/// An outer approximation of the projection of `set` onto coordinates `dims` (see the module
/// docs for how each type is drawn). `clip`, if given, is intersected with unbounded
/// polytopes (and may be intersected with any region); without it an unbounded set is an
/// error.
pub fn outer_region(
    set: &Set,
    dims: (usize, usize),
    splits: usize,
    clip: Option<Rect>,
) -> Result<Region, SetError> {
    check_dims(dims, set.dim())?;
    let polygons = match set {
        Set::Interval(b) => {
            let r = Rect {
                x: [b.lower()[dims.0], b.upper()[dims.0]],
                y: [b.lower()[dims.1], b.upper()[dims.1]],
            };
            vec![dedup(r.polygon())]
        }
        Set::Zonotope(z) => vec![z.polygon(dims)?],
        Set::PolyZonotope(p) => polyzonotope_polygons(p, dims, splits)?,
        Set::Ellipsoid(e) => vec![ellipse_polygon(e, dims)?],
        Set::HPolytope(h) => vec![polytope_polygon(h, dims, clip)?],
    };
    Ok(Region { polygons })
}

/// An outer interval of the projection of `set` onto coordinate `d` (exact for intervals,
/// zonotopes and ellipsoids; polynomial zonotopes split as in [`outer_region`]; H-polytopes
/// by two LPs raised by [`LP_TOLERANCE`], infinite ends where the polytope is unbounded).
pub fn outer_interval(set: &Set, d: usize, splits: usize) -> Result<[f64; 2], SetError> {
    check_dim(d, set.dim())?;
    Ok(match set {
        Set::Interval(b) => [b.lower()[d], b.upper()[d]],
        Set::Zonotope(z) => zonotope_interval(z, d),
        Set::PolyZonotope(p) => {
            let row = DMatrix::from_fn(1, p.dim(), |_, j| if j == d { 1.0 } else { 0.0 });
            let mut lo = f64::INFINITY;
            let mut hi = f64::NEG_INFINITY;
            for piece in split_pieces(&p.linear_map(&row)?.compact(), splits)? {
                let [a, b] = zonotope_interval(&piece.to_zonotope(), 0);
                lo = lo.min(a);
                hi = hi.max(b);
            }
            [lo, hi]
        }
        Set::Ellipsoid(e) => {
            let r = e.shape()[(d, d)].max(0.0).sqrt();
            [e.center()[d] - r, e.center()[d] + r]
        }
        Set::HPolytope(h) => {
            let mut l = DVector::zeros(h.dim());
            l[d] = 1.0;
            let hi = raised(h.support_function(&l)?);
            l[d] = -1.0;
            let lo = -raised(h.support_function(&l)?);
            [lo, hi]
        }
    })
}

fn raised(h: f64) -> f64 {
    h + LP_TOLERANCE * (1.0 + h.abs())
}

fn zonotope_interval(z: &Zonotope, d: usize) -> [f64; 2] {
    let r: f64 = z.generators().row(d).iter().map(|g| g.abs()).sum();
    [z.center()[d] - r, z.center()[d] + r]
}

fn dedup(mut poly: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    poly.dedup();
    while poly.len() > 1 && poly.first() == poly.last() {
        poly.pop();
    }
    poly
}

/// The pieces of `splits` rounds of halving the longest dependent factor (fewer where a piece
/// has no dependent generators left).
fn split_pieces(p: &PolyZonotope, splits: usize) -> Result<Vec<PolyZonotope>, SetError> {
    if splits > MAX_SPLITS {
        return Err(SetError::TooLarge {
            op: "polynomial zonotope splitting",
            detail: format!("{splits} splits > {MAX_SPLITS}"),
        });
    }
    let mut pieces = vec![p.clone()];
    for _ in 0..splits {
        let mut next = Vec::with_capacity(2 * pieces.len());
        for piece in pieces {
            match piece.longest_dependent_factor() {
                Some(r) => {
                    let (a, b) = piece.split_dependent(r)?;
                    next.push(a);
                    next.push(b);
                }
                None => next.push(piece),
            }
        }
        pieces = next;
    }
    Ok(pieces)
}

fn polyzonotope_polygons(
    p: &PolyZonotope,
    dims: (usize, usize),
    splits: usize,
) -> Result<Vec<Vec<[f64; 2]>>, SetError> {
    // Projected first: the pieces then have two rows, and equal projected monomials merge.
    let rows = DMatrix::from_fn(
        2,
        p.dim(),
        |i, j| {
            if j == [dims.0, dims.1][i] { 1.0 } else { 0.0 }
        },
    );
    let plane = p.linear_map(&rows)?.compact();
    split_pieces(&plane, splits)?
        .iter()
        .map(|piece| piece.to_zonotope().polygon((0, 1)))
        .collect()
}

/// Unit directions at `SUPPORT_DIRECTIONS` equal angles, starting at angle 0.
fn uniform_directions() -> Vec<[f64; 2]> {
    (0..SUPPORT_DIRECTIONS)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / SUPPORT_DIRECTIONS as f64;
            [a.cos(), a.sin()]
        })
        .collect()
}

/// The projected ellipse `{c + Q^{1/2}v : |v| ≤ 1}` (2×2 block of `Q`) bounded by its tangent
/// lines `lᵀy ≤ lᵀc + √(lᵀQl)`.
fn ellipse_polygon(e: &Ellipsoid, dims: (usize, usize)) -> Result<Vec<[f64; 2]>, SetError> {
    let c = [e.center()[dims.0], e.center()[dims.1]];
    let q = e.shape();
    let (a, b, d) = (
        q[(dims.0, dims.0)],
        q[(dims.0, dims.1)],
        q[(dims.1, dims.1)],
    );
    let radius = [a.max(0.0).sqrt(), d.max(0.0).sqrt()];
    let lines: Vec<([f64; 2], f64)> = uniform_directions()
        .into_iter()
        .map(|l| {
            let s = (l[0] * l[0] * a + 2.0 * l[0] * l[1] * b + l[1] * l[1] * d)
                .max(0.0)
                .sqrt();
            (l, l[0] * c[0] + l[1] * c[1] + s)
        })
        .collect();
    // Start from the bounding box (itself an outer set) and cut.
    let start = Rect {
        x: [c[0] - radius[0], c[0] + radius[0]],
        y: [c[1] - radius[1], c[1] + radius[1]],
    };
    Ok(clip_by_lines(dedup(start.polygon()), &lines))
}

/// The projection of `{x | Ax ≤ b}` onto `dims`: in two dimensions the constraints themselves
/// cut the plane; in more, support lines in the uniform directions and in the projected
/// facet normals.
fn polytope_polygon(
    h: &HPolytope,
    dims: (usize, usize),
    clip: Option<Rect>,
) -> Result<Vec<[f64; 2]>, SetError> {
    let lines: Vec<([f64; 2], f64)> = if h.dim() == 2 {
        let (i, j) = dims;
        (0..h.num_constraints())
            .map(|r| ([h.a()[(r, i)], h.a()[(r, j)]], h.b()[r]))
            .collect()
    } else {
        let mut directions = uniform_directions();
        for r in 0..h.num_constraints() {
            let v = [h.a()[(r, dims.0)], h.a()[(r, dims.1)]];
            let norm = v[0].hypot(v[1]);
            if norm > 0.0 {
                directions.push([v[0] / norm, v[1] / norm]);
            }
        }
        let mut lines = Vec::with_capacity(directions.len());
        for l in directions {
            let mut full = DVector::zeros(h.dim());
            full[dims.0] = l[0];
            full[dims.1] = l[1];
            let s = h.support_function(&full)?;
            if s.is_finite() {
                lines.push((l, raised(s)));
            }
        }
        lines
    };
    let bounds = |sign: f64, k: usize| -> Result<f64, SetError> {
        let mut full = DVector::zeros(h.dim());
        full[[dims.0, dims.1][k]] = sign;
        let s = h.support_function(&full)?;
        Ok(if s.is_finite() {
            raised(s)
        } else {
            f64::INFINITY
        })
    };
    let (x1, x0) = (bounds(1.0, 0)?, -bounds(-1.0, 0)?);
    let (y1, y0) = (bounds(1.0, 1)?, -bounds(-1.0, 1)?);
    let start = match clip {
        Some(c) => Rect {
            x: [x0.max(c.x[0]), x1.min(c.x[1])],
            y: [y0.max(c.y[0]), y1.min(c.y[1])],
        },
        None if [x0, x1, y0, y1].iter().all(|v| v.is_finite()) => Rect {
            x: [x0, x1],
            y: [y0, y1],
        },
        None => return Err(SetError::Unbounded),
    };
    if start.x[0] > start.x[1] || start.y[0] > start.y[1] {
        return Ok(Vec::new());
    }
    Ok(clip_by_lines(dedup(start.polygon()), &lines))
}

/// Cuts the convex polygon `poly` (counter-clockwise) by the half-planes `lᵀy ≤ h`
/// (Sutherland–Hodgman, one half-plane at a time).
pub fn clip_by_lines(mut poly: Vec<[f64; 2]>, lines: &[([f64; 2], f64)]) -> Vec<[f64; 2]> {
    for &(l, h) in lines {
        if poly.is_empty() {
            break;
        }
        let side = |p: [f64; 2]| l[0] * p[0] + l[1] * p[1] - h;
        let k = poly.len();
        let mut out = Vec::with_capacity(k + 1);
        for i in 0..k {
            let (a, b) = (poly[i], poly[(i + 1) % k]);
            let (sa, sb) = (side(a), side(b));
            if sa <= 0.0 {
                out.push(a);
            }
            if (sa < 0.0 && sb > 0.0) || (sa > 0.0 && sb < 0.0) {
                let t = sa / (sa - sb);
                out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
            }
        }
        poly = dedup(out);
    }
    poly
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sets::IntervalBox;

    fn v(x: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(x)
    }

    #[test]
    fn a_box_is_its_rectangle_and_its_interval() {
        let b = Set::Interval(IntervalBox::new(v(&[0.0, 1.0, 2.0]), v(&[1.0, 3.0, 2.5])).unwrap());
        let r = outer_region(&b, (2, 0), 0, None).unwrap();
        assert_eq!(
            r.polygons,
            vec![vec![[2.0, 0.0], [2.5, 0.0], [2.5, 1.0], [2.0, 1.0]]]
        );
        assert_eq!(outer_interval(&b, 1, 0).unwrap(), [1.0, 3.0]);
    }

    #[test]
    fn a_unit_disc_is_inside_its_64_gon_and_the_64_gon_is_tight() {
        let e = Set::Ellipsoid(Ellipsoid::ball(v(&[1.0, -1.0, 0.0]), 2.0).unwrap());
        let r = outer_region(&e, (0, 1), 0, None).unwrap();
        let poly = &r.polygons[0];
        assert_eq!(poly.len(), SUPPORT_DIRECTIONS);
        let limit = 2.0 / (std::f64::consts::PI / SUPPORT_DIRECTIONS as f64).cos();
        for k in 0..720 {
            let a = std::f64::consts::TAU * k as f64 / 720.0;
            let p = [1.0 + 2.0 * a.cos(), -1.0 + 2.0 * a.sin()];
            assert!(r.contains(p, 1e-12), "{p:?}");
        }
        for p in poly {
            let d = (p[0] - 1.0).hypot(p[1] + 1.0);
            assert!(d <= limit + 1e-12 && d >= 2.0 - 1e-12, "{d}");
        }
        assert_eq!(outer_interval(&e, 2, 0).unwrap(), [-2.0, 2.0]);
    }

    #[test]
    fn a_2d_polytope_is_drawn_exactly_and_a_3d_one_from_above() {
        // The triangle x ≥ 0, y ≥ 0, x + y ≤ 1.
        let t = HPolytope::from_rows(3, 2, &[-1.0, 0.0, 0.0, -1.0, 1.0, 1.0], &[0.0, 0.0, 1.0])
            .unwrap();
        let r = outer_region(&Set::HPolytope(t), (0, 1), 0, None).unwrap();
        let mut poly = r.polygons[0].clone();
        poly.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(poly.len(), 3);
        for (p, q) in poly.iter().zip([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]) {
            assert!(dist(*p, q) < 1e-12, "{poly:?}");
        }
        // The cube [0,1]^3 cut by x + y + z ≤ 1.5, seen on (x, y): the square minus the corner
        // beyond x + y ≤ 1.5 (z ≥ 0).
        let cube = HPolytope::from_rows(
            7,
            3,
            &[
                1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0,
                0.0, -1.0, 1.0, 1.0, 1.0,
            ],
            &[1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.5],
        )
        .unwrap();
        let r = outer_region(&Set::HPolytope(cube), (0, 1), 0, None).unwrap();
        assert!(r.contains([1.0, 0.5], 1e-9) && r.contains([0.5, 1.0], 1e-9));
        assert!(r.contains([0.0, 0.0], 1e-9) && r.contains([0.75, 0.75], 1e-6));
        assert!(!r.contains([0.9, 0.9], 1e-3));
    }

    #[test]
    fn an_unbounded_polytope_needs_a_clip_rectangle() {
        // x ≤ 1 only.
        let h = HPolytope::from_rows(1, 2, &[1.0, 0.0], &[1.0]).unwrap();
        let s = Set::HPolytope(h);
        assert!(matches!(
            outer_region(&s, (0, 1), 0, None),
            Err(SetError::Unbounded)
        ));
        let clip = Rect {
            x: [-2.0, 2.0],
            y: [-1.0, 1.0],
        };
        let r = outer_region(&s, (0, 1), 0, Some(clip)).unwrap();
        assert_eq!(
            r.bounds(),
            Some(Rect {
                x: [-2.0, 1.0],
                y: [-1.0, 1.0]
            })
        );
        assert_eq!(outer_interval(&s, 0, 0).unwrap()[0], f64::NEG_INFINITY);
    }

    /// Thesis Example 5.2's polynomial zonotope (with a third row and an independent
    /// generator): every sampled point lies in the union of the split pieces' polygons, and
    /// splitting shrinks the drawn area.
    #[test]
    fn polynomial_zonotope_pieces_contain_its_points() {
        let pz = PolyZonotope::new(
            v(&[1.0, -1.0, 0.5]),
            DMatrix::from_row_slice(3, 2, &[0.0, 2.0, 2.0, 1.0, 1.0, 1.0]),
            DMatrix::from_row_slice(3, 1, &[0.05, 0.0, 0.0]),
            DMatrix::from_row_slice(2, 2, &[1, 2, 1, 4]),
            vec![2001, 2002],
        )
        .unwrap();
        let set = Set::PolyZonotope(pz.clone());
        let coarse = outer_region(&set, (0, 1), 0, None).unwrap();
        let fine = outer_region(&set, (0, 1), 4, None).unwrap();
        assert_eq!(coarse.polygons.len(), 1);
        assert_eq!(fine.polygons.len(), 16);
        // The union of the pieces covers less of the plane than the one enclosure (the pieces'
        // enclosures need not lie inside it): counted on a grid over its box.
        let b = coarse.bounds().unwrap();
        let grid = |r: &Region| {
            (0..=100)
                .flat_map(|i| (0..=100).map(move |j| (i, j)))
                .filter(|&(i, j)| {
                    let p = [
                        b.x[0] + (b.x[1] - b.x[0]) * i as f64 / 100.0,
                        b.y[0] + (b.y[1] - b.y[0]) * j as f64 / 100.0,
                    ];
                    r.contains(p, 0.0)
                })
                .count()
        };
        let (n_fine, n_coarse) = (grid(&fine), grid(&coarse));
        assert!(n_fine * 10 < n_coarse * 8, "{n_fine} vs {n_coarse}");
        let mut rng = crate::rng::SplitMix64::new(3);
        for x in pz.sample_corners(&mut rng, 400) {
            assert!(fine.contains([x[0], x[1]], 1e-9), "{x:?}");
            let [lo, hi] = outer_interval(&set, 2, 3).unwrap();
            assert!(lo - 1e-12 <= x[2] && x[2] <= hi + 1e-12);
        }
        assert!(matches!(
            outer_region(&set, (0, 1), MAX_SPLITS + 1, None),
            Err(SetError::TooLarge { .. })
        ));
    }

    #[test]
    fn bad_coordinates_are_refused() {
        let b = Set::Interval(IntervalBox::new(v(&[0.0, 1.0]), v(&[1.0, 3.0])).unwrap());
        for dims in [(0, 0), (0, 2), (5, 1)] {
            let e = outer_region(&b, dims, 0, None).unwrap_err().to_string();
            assert!(e.contains("coordinate") || e.contains("differ"), "{e}");
        }
        assert!(outer_interval(&b, 2, 0).is_err());
    }
}
