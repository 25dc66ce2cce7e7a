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
