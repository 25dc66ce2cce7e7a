//! Ellipsoids `⟨q, Q⟩ = {x | ∀l: lᵀx ≤ lᵀq + √(lᵀQl)}` with `Q ⪰ 0` (thesis Defs. 2.19–2.20;
//! degenerate shapes are allowed).

use nalgebra::{DMatrix, DVector};

use super::linalg::symmetrize;
use super::{IntervalBox, SetError, SetResult, check_dim, check_finite};

/// Relative tolerance for the symmetry and positive-semidefiniteness checks of `Q`.
pub const SHAPE_TOL: f64 = 1e-9;
/// Relative geometric tolerance of [`Ellipsoid::contains_point`].
pub const POINT_TOL: f64 = 1e-9;

#[derive(Debug, Clone, PartialEq)]
pub struct Ellipsoid {
    center: DVector<f64>,
    shape: DMatrix<f64>,
}

impl Ellipsoid {
    /// Checked constructor: square `Q` of the centre's dimension, finite, symmetric up to
    /// [`SHAPE_TOL`] (then symmetrised), eigenvalues ≥ `−SHAPE_TOL·λ_max` (then clipped).
    pub fn new(center: DVector<f64>, shape: DMatrix<f64>) -> SetResult<Self> {
        let n = center.len();
        if n == 0 {
            return Err(SetError::Invalid("an ellipsoid needs dimension ≥ 1".into()));
        }
        check_dim("ellipsoid shape (rows)", n, shape.nrows())?;
        check_dim("ellipsoid shape (columns)", n, shape.ncols())?;
        check_finite("center", center.iter())?;
        check_finite("shape", shape.iter())?;
        let scale = shape.amax().max(f64::MIN_POSITIVE);
        let asym = (&shape - shape.transpose()).amax();
        if asym > SHAPE_TOL * scale {
            return Err(SetError::Invalid(format!(
                "shape matrix is not symmetric (asymmetry {asym:e})"
            )));
        }
        let q = symmetrize(&shape);
        let e = q.clone().symmetric_eigen();
        let lmin = e.eigenvalues.min();
        if lmin < -SHAPE_TOL * scale {
            return Err(SetError::Invalid(format!(
                "shape matrix is not positive semidefinite (eigenvalue {lmin:e})"
            )));
        }
        let q = if lmin < 0.0 {
            let d = e.eigenvalues.map(|l| l.max(0.0));
            symmetrize(&(&e.eigenvectors * DMatrix::from_diagonal(&d) * e.eigenvectors.transpose()))
        } else {
            q
        };
        Ok(Ellipsoid { center, shape: q })
    }

    /// A ball of radius `r` around `c`.
    pub fn ball(c: DVector<f64>, r: f64) -> SetResult<Self> {
        let n = c.len();
        Ellipsoid::new(c, DMatrix::identity(n, n) * (r * r))
    }

    pub fn center(&self) -> &DVector<f64> {
        &self.center
    }
    pub fn shape(&self) -> &DMatrix<f64> {
        &self.shape
    }
    pub fn dim(&self) -> usize {
        self.center.len()
    }

    /// `A⟨q, Q⟩ = ⟨Aq, AQAᵀ⟩` (thesis (2.28)).
    pub fn linear_map(&self, a: &DMatrix<f64>) -> SetResult<Ellipsoid> {
        check_dim("linear_map", self.dim(), a.ncols())?;
        check_finite("matrix", a.iter())?;
        Ellipsoid::new(
            a * &self.center,
            symmetrize(&(a * &self.shape * a.transpose())),
        )
    }

    pub fn translate(&self, v: &DVector<f64>) -> SetResult<Ellipsoid> {
        check_dim("translate", self.dim(), v.len())?;
        Ok(Ellipsoid {
            center: &self.center + v,
            shape: self.shape.clone(),
        })
    }

    /// `ρ_E(l) = lᵀq + √(lᵀQl)` (thesis (2.29)).
    pub fn support_function(&self, l: &DVector<f64>) -> SetResult<f64> {
        check_dim("support_function", self.dim(), l.len())?;
        Ok(l.dot(&self.center) + (l.dot(&(&self.shape * l))).max(0.0).sqrt())
    }

    /// Maximiser of `lᵀx`: `q + Ql / √(lᵀQl)`.
    pub fn support_vector(&self, l: &DVector<f64>) -> SetResult<DVector<f64>> {
        check_dim("support_vector", self.dim(), l.len())?;
        let ql = &self.shape * l;
        let s = l.dot(&ql).max(0.0).sqrt();
        Ok(if s > 0.0 {
            &self.center + ql / s
        } else {
            self.center.clone()
        })
    }

    /// `x ∈ E`: in the eigenbasis of `Q`, `Σ yᵢ²/λᵢ ≤ 1 + tol` over the non-degenerate
    /// directions and `|yᵢ| ≤ tol·scale` over the degenerate ones.
    pub fn contains_point(&self, x: &DVector<f64>) -> SetResult<bool> {
        check_dim("contains_point", self.dim(), x.len())?;
        let e = self.shape.clone().symmetric_eigen();
        let lmax = e.eigenvalues.max().max(0.0);
        let y = e.eigenvectors.transpose() * (x - &self.center);
        let scale = 1.0 + self.center.amax() + lmax.sqrt();
        let mut q = 0.0;
        for i in 0..self.dim() {
            if e.eigenvalues[i] > 1e-12 * lmax && e.eigenvalues[i] > 0.0 {
                q += y[i] * y[i] / e.eigenvalues[i];
            } else if y[i].abs() > POINT_TOL * scale {
                return Ok(false);
            }
        }
        Ok(q <= 1.0 + POINT_TOL)
    }

    /// Tight box `q ± √diag(Q)`.
    pub fn interval_hull(&self) -> IntervalBox {
        let r = DVector::from_fn(self.dim(), |i, _| self.shape[(i, i)].max(0.0).sqrt());
        IntervalBox::enclosing(&self.center - &r, &self.center + &r)
    }

    /// Outer approximation of `E₁ ⊕ E₂`: `⟨q₁+q₂, Q₁/α + Q₂/(1−α)⟩` for `α ∈ (0,1)`
    /// ([28, Th. 4.2], thesis ch. 6). `None` picks the trace-minimal
    /// `α = √tr Q₁ / (√tr Q₁ + √tr Q₂)`.
    pub fn minkowski_sum_outer(
        &self,
        other: &Ellipsoid,
        alpha: Option<f64>,
    ) -> SetResult<Ellipsoid> {
        check_dim("minkowski_sum_outer", self.dim(), other.dim())?;
        let (t1, t2) = (
            self.shape.trace().max(0.0).sqrt(),
            other.shape.trace().max(0.0).sqrt(),
        );
        if t1 == 0.0 || t2 == 0.0 {
            // One operand is a point: the sum is exact.
            return Ellipsoid::new(&self.center + &other.center, &self.shape + &other.shape);
        }
        let a = alpha.unwrap_or(t1 / (t1 + t2));
        if !(a > 0.0 && a < 1.0) {
            return Err(SetError::Invalid(format!(
                "alpha must be in (0, 1), got {a}"
            )));
        }
        Ellipsoid::new(
            &self.center + &other.center,
            &self.shape / a + &other.shape / (1.0 - a),
        )
    }

    /// `⟨q₁+q₂, Q₁+Q₂⟩`: what the thesis adds in ch. 6 (seed lines 13305–13345). **Not** an
    /// outer approximation of the Minkowski sum in general; named so it is never mistaken for one.
    pub fn minkowski_sum_shape_approx(&self, other: &Ellipsoid) -> SetResult<Ellipsoid> {
        check_dim("minkowski_sum_shape_approx", self.dim(), other.dim())?;
        Ellipsoid::new(&self.center + &other.center, &self.shape + &other.shape)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn example_2_3_semi_axes() {
        // Q = [[10,5],[5,7]]: semi-axes √((17 ± √109)/2) ≈ 3.704, 1.811.
        let e = Ellipsoid::new(
            DVector::zeros(2),
            DMatrix::from_row_slice(2, 2, &[10.0, 5.0, 5.0, 7.0]),
        )
        .unwrap();
        let eig = e.shape().clone().symmetric_eigen();
        let mut ax: Vec<f64> = eig.eigenvalues.iter().map(|l| l.sqrt()).collect();
        ax.sort_by(f64::total_cmp);
        assert!((ax[1] - ((17.0 + 109f64.sqrt()) / 2.0).sqrt()).abs() < 1e-12);
        assert!((ax[0] - 1.811).abs() < 1e-3);
        // ρ along e₁ = √10.
        let s = e
            .support_function(&DVector::from_column_slice(&[1.0, 0.0]))
            .unwrap();
        assert!((s - 10f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn degenerate_ellipsoid_containment() {
        let e = Ellipsoid::new(
            DVector::zeros(2),
            DMatrix::from_row_slice(2, 2, &[4.0, 0.0, 0.0, 0.0]),
        )
        .unwrap();
        assert!(
            e.contains_point(&DVector::from_column_slice(&[2.0, 0.0]))
                .unwrap()
        );
        assert!(
            !e.contains_point(&DVector::from_column_slice(&[2.01, 0.0]))
                .unwrap()
        );
        assert!(
            !e.contains_point(&DVector::from_column_slice(&[0.0, 1e-3]))
                .unwrap()
        );
    }

    #[test]
    fn checked_constructor() {
        assert!(
            Ellipsoid::new(
                DVector::zeros(2),
                DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 0.0, 1.0])
            )
            .is_err()
        );
        assert!(
            Ellipsoid::new(
                DVector::zeros(2),
                DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0])
            )
            .is_err()
        );
        assert!(Ellipsoid::new(DVector::zeros(2), DMatrix::identity(3, 3)).is_err());
    }

    #[test]
    fn outer_minkowski_sum_of_balls_is_exact() {
        // Two balls of radii 1 and 2: trace-optimal α gives the ball of radius 3.
        let a = Ellipsoid::ball(DVector::zeros(2), 1.0).unwrap();
        let b = Ellipsoid::ball(DVector::zeros(2), 2.0).unwrap();
        let s = a.minkowski_sum_outer(&b, None).unwrap();
        assert!((s.shape()[(0, 0)] - 9.0).abs() < 1e-12);
    }
}
