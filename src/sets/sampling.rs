//! Seeded sampling of points in sets, for soundness tests and verification by simulation.
//! Polynomial-zonotope sampling lives with the type ([`super::PolyZonotope::sample`]).

use nalgebra::DVector;

use super::linalg::sqrtm_psd;
use super::{Ellipsoid, IntervalBox, Zonotope};
use crate::rng::SplitMix64;

impl Zonotope {
    /// Points `c + Gν` with ν uniform in the factor box (not uniform in the set).
    pub fn sample(&self, rng: &mut SplitMix64, count: usize) -> Vec<DVector<f64>> {
        (0..count)
            .map(|_| {
                let nu = DVector::from_fn(self.num_generators(), |_, _| rng.unit());
                self.center() + self.generators() * nu
            })
            .collect()
    }

    /// Points `c + Gβ` at random sign vectors β ∈ {±1}ᵐ (every vertex is such a point).
    pub fn sample_vertices(&self, rng: &mut SplitMix64, count: usize) -> Vec<DVector<f64>> {
        (0..count)
            .map(|_| {
                let b = DVector::from_fn(self.num_generators(), |_, _| rng.sign());
                self.center() + self.generators() * b
            })
            .collect()
    }
}

impl IntervalBox {
    /// Uniform points in the box.
    pub fn sample(&self, rng: &mut SplitMix64, count: usize) -> Vec<DVector<f64>> {
        (0..count)
            .map(|_| {
                DVector::from_fn(self.dim(), |i, _| {
                    rng.uniform_in(self.lower()[i], self.upper()[i])
                })
            })
            .collect()
    }
}

impl Ellipsoid {
    /// Uniform points in the ellipsoid (uniform in the unit ball, mapped by `√Q`).
    pub fn sample(&self, rng: &mut SplitMix64, count: usize) -> Vec<DVector<f64>> {
        let root = sqrtm_psd(self.shape());
        let n = self.dim();
        (0..count)
            .map(|_| {
                let d = unit_direction(rng, n);
                let r = rng.uniform().powf(1.0 / n as f64);
                self.center() + &root * (d * r)
            })
            .collect()
    }

    /// Points on the boundary.
    pub fn sample_boundary(&self, rng: &mut SplitMix64, count: usize) -> Vec<DVector<f64>> {
        let root = sqrtm_psd(self.shape());
        (0..count)
            .map(|_| self.center() + &root * unit_direction(rng, self.dim()))
            .collect()
    }
}

/// A uniformly distributed unit vector (normalised Gaussian sample).
pub fn unit_direction(rng: &mut SplitMix64, n: usize) -> DVector<f64> {
    loop {
        let v = DVector::from_fn(n, |_, _| rng.normal());
        let nv = v.norm();
        if nv > 1e-12 {
            return v / nv;
        }
    }
}

impl super::Set {
    /// `count` points of the set; a share `extreme_share ∈ [0, 1]` of them are extreme points
    /// (vertices of boxes/zonotopes, factor corners of polynomial zonotopes, boundary points of
    /// ellipsoids, support points of H-polytopes in random directions), the rest interior
    /// samples. H-polytopes must be bounded; their interior samples come from rejection
    /// sampling in the bounding box (at most 1000 tries per point, then a support point).
    pub fn sample(
        &self,
        rng: &mut SplitMix64,
        count: usize,
        extreme_share: f64,
    ) -> super::SetResult<Vec<DVector<f64>>> {
        use super::Set;
        let share = extreme_share.clamp(0.0, 1.0);
        let n_extreme = ((count as f64) * share).round() as usize;
        let n_inner = count - n_extreme;
        Ok(match self {
            Set::Interval(b) => {
                let mut p = b.to_zonotope().sample_vertices(rng, n_extreme);
                p.extend(b.sample(rng, n_inner));
                p
            }
            Set::Zonotope(z) => {
                let mut p = z.sample_vertices(rng, n_extreme);
                p.extend(z.sample(rng, n_inner));
                p
            }
            Set::PolyZonotope(z) => {
                let mut p = z.sample_corners(rng, n_extreme);
                p.extend(z.sample(rng, n_inner));
                p
            }
            Set::Ellipsoid(e) => {
                let mut p = e.sample_boundary(rng, n_extreme);
                p.extend(e.sample(rng, n_inner));
                p
            }
            Set::HPolytope(h) => {
                let hull = h.interval_hull()?;
                let mut p = Vec::with_capacity(count);
                for _ in 0..n_extreme {
                    p.push(polytope_support_point(h, rng)?);
                }
                for _ in 0..n_inner {
                    let mut found = None;
                    for _ in 0..1000 {
                        let x = hull.sample(rng, 1).pop().expect("one sample");
                        if h.contains_point(&x)? {
                            found = Some(x);
                            break;
                        }
                    }
                    p.push(match found {
                        Some(x) => x,
                        None => polytope_support_point(h, rng)?,
                    });
                }
                p
            }
        })
    }
}

fn polytope_support_point(
    h: &super::HPolytope,
    rng: &mut SplitMix64,
) -> super::SetResult<DVector<f64>> {
    let l = unit_direction(rng, h.dim());
    match h.support_vector(&l)? {
        Some((_, x)) => Ok(x),
        None => Err(super::SetError::Unbounded),
    }
}
