//! Axis-aligned boxes `[x̲, x̄]` (thesis Def. 2.18).

use nalgebra::{DMatrix, DVector};

use super::interval::Interval;
use super::{SetError, SetResult, Zonotope, check_dim, check_finite};

/// Most dimensions for which [`IntervalBox::vertices`] enumerates the 2ⁿ vertices.
pub const MAX_VERTEX_DIM: usize = 20;

/// A box `{x | lower ≤ x ≤ upper}` with finite bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct IntervalBox {
    lower: DVector<f64>,
    upper: DVector<f64>,
}

impl IntervalBox {
    /// Checked constructor: same lengths, finite, `lower ≤ upper`, dimension ≥ 1.
    pub fn new(lower: DVector<f64>, upper: DVector<f64>) -> SetResult<Self> {
        check_dim("interval box", lower.len(), upper.len())?;
        if lower.is_empty() {
            return Err(SetError::Invalid(
                "an interval box needs dimension ≥ 1".into(),
            ));
        }
        check_finite("lower", lower.iter())?;
        check_finite("upper", upper.iter())?;
        if let Some(i) = (0..lower.len()).find(|&i| lower[i] > upper[i]) {
            return Err(SetError::Invalid(format!(
                "lower[{i}] = {} exceeds upper[{i}] = {}",
                lower[i], upper[i]
            )));
        }
        Ok(IntervalBox { lower, upper })
    }

    pub fn from_slices(lower: &[f64], upper: &[f64]) -> SetResult<Self> {
        IntervalBox::new(
            DVector::from_column_slice(lower),
            DVector::from_column_slice(upper),
        )
    }

    /// `[c − r, c + r]`.
    pub fn from_center_radius(c: &DVector<f64>, r: &DVector<f64>) -> SetResult<Self> {
        check_dim("interval box", c.len(), r.len())?;
        if r.iter().any(|&x| x < 0.0) {
            return Err(SetError::Invalid("radius must be non-negative".into()));
        }
        IntervalBox::new(c - r, c + r)
    }

    /// A box from scalar intervals (all bounded).
    pub fn from_intervals(iv: &[Interval]) -> SetResult<Self> {
        IntervalBox::new(
            DVector::from_iterator(iv.len(), iv.iter().map(|i| i.lo())),
            DVector::from_iterator(iv.len(), iv.iter().map(|i| i.hi())),
        )
    }

    pub fn point(p: &DVector<f64>) -> SetResult<Self> {
        IntervalBox::new(p.clone(), p.clone())
    }

    /// Box from computed bounds that may have overflowed: non-finite lower bounds become
    /// `f64::MIN`, upper bounds `f64::MAX` (reachable only for sets with entries near the f64
    /// range, which the JSON format rejects, see `Limits::MAX_ABS`).
    pub(crate) fn enclosing(mut lower: DVector<f64>, mut upper: DVector<f64>) -> Self {
        for x in lower.iter_mut() {
            if !x.is_finite() {
                *x = if *x == f64::INFINITY {
                    f64::MAX
                } else {
                    f64::MIN
                };
            }
        }
        for x in upper.iter_mut() {
            if !x.is_finite() {
                *x = if *x == f64::NEG_INFINITY {
                    f64::MIN
                } else {
                    f64::MAX
                };
            }
        }
        for i in 0..lower.len() {
            if lower[i] > upper[i] {
                std::mem::swap(&mut lower[i], &mut upper[i]);
            }
        }
        IntervalBox { lower, upper }
    }

    pub fn dim(&self) -> usize {
        self.lower.len()
    }
    pub fn lower(&self) -> &DVector<f64> {
        &self.lower
    }
    pub fn upper(&self) -> &DVector<f64> {
        &self.upper
    }
    /// `(x̲ + x̄)/2`, computed without overflow.
    pub fn center(&self) -> DVector<f64> {
        self.lower.zip_map(&self.upper, |l, u| 0.5 * l + 0.5 * u)
    }
    /// `(x̄ − x̲)/2`, computed without overflow.
    pub fn radius(&self) -> DVector<f64> {
        self.lower.zip_map(&self.upper, |l, u| 0.5 * u - 0.5 * l)
    }
    pub fn width(&self) -> DVector<f64> {
        &self.upper - &self.lower
    }

    /// The scalar interval of coordinate `i`.
    pub fn interval(&self, i: usize) -> Interval {
        Interval::new(self.lower[i], self.upper[i]).expect("box invariant")
    }

    pub fn intervals(&self) -> Vec<Interval> {
        (0..self.dim()).map(|i| self.interval(i)).collect()
    }

    pub fn contains_point(&self, p: &DVector<f64>) -> bool {
        p.len() == self.dim()
            && (0..self.dim()).all(|i| self.lower[i] <= p[i] && p[i] <= self.upper[i])
    }

    /// Point containment with an absolute slack `tol` per coordinate.
    pub fn contains_point_tol(&self, p: &DVector<f64>, tol: f64) -> bool {
        p.len() == self.dim()
            && (0..self.dim()).all(|i| self.lower[i] - tol <= p[i] && p[i] <= self.upper[i] + tol)
    }

    /// `self ⊆ other`.
    pub fn is_subset(&self, other: &IntervalBox) -> bool {
        self.dim() == other.dim()
            && (0..self.dim())
                .all(|i| other.lower[i] <= self.lower[i] && self.upper[i] <= other.upper[i])
    }

    /// Thesis sec. 2.6.1: `[x̲ + l̲, x̄ + l̄]`.
    pub fn minkowski_sum(&self, other: &IntervalBox) -> SetResult<IntervalBox> {
        check_dim("minkowski_sum", self.dim(), other.dim())?;
        IntervalBox::new(&self.lower + &other.lower, &self.upper + &other.upper)
    }

    /// Tight box enclosure of `M·box`: `[Mm − |M|r, Mm + |M|r]` (thesis sec. 2.6.1).
    pub fn linear_map(&self, m: &DMatrix<f64>) -> SetResult<IntervalBox> {
        check_dim("linear_map", self.dim(), m.ncols())?;
        let c = m * self.center();
        let r = m.abs() * self.radius();
        IntervalBox::new(&c - &r, &c + &r)
    }

    pub fn translate(&self, v: &DVector<f64>) -> SetResult<IntervalBox> {
        check_dim("translate", self.dim(), v.len())?;
        IntervalBox::new(&self.lower + v, &self.upper + v)
    }

    /// Smallest box containing both.
    pub fn hull(&self, other: &IntervalBox) -> SetResult<IntervalBox> {
        check_dim("hull", self.dim(), other.dim())?;
        IntervalBox::new(self.lower.inf(&other.lower), self.upper.sup(&other.upper))
    }

    /// Intersection; `Ok(None)` if empty.
    pub fn intersection(&self, other: &IntervalBox) -> SetResult<Option<IntervalBox>> {
        check_dim("intersection", self.dim(), other.dim())?;
        let lo = self.lower.sup(&other.lower);
        let hi = self.upper.inf(&other.upper);
        if (0..lo.len()).any(|i| lo[i] > hi[i]) {
            return Ok(None);
        }
        IntervalBox::new(lo, hi).map(Some)
    }

    pub fn cartesian_product(&self, other: &IntervalBox) -> IntervalBox {
        let cat = |a: &DVector<f64>, b: &DVector<f64>| {
            DVector::from_iterator(a.len() + b.len(), a.iter().chain(b.iter()).cloned())
        };
        IntervalBox {
            lower: cat(&self.lower, &other.lower),
            upper: cat(&self.upper, &other.upper),
        }
    }

    /// Thesis sec. 2.6.1, with the sign condition on `l` (the seed prints `x`; spec §6.1).
    pub fn support_function(&self, l: &DVector<f64>) -> SetResult<f64> {
        check_dim("support_function", self.dim(), l.len())?;
        Ok((0..self.dim())
            .map(|k| {
                if l[k] >= 0.0 {
                    l[k] * self.upper[k]
                } else {
                    l[k] * self.lower[k]
                }
            })
            .sum())
    }

    /// The zonotope `⟨center, diag(radius)⟩` (zero-radius coordinates give no generator).
    pub fn to_zonotope(&self) -> Zonotope {
        let r = self.radius();
        let cols: Vec<usize> = (0..self.dim()).filter(|&i| r[i] > 0.0).collect();
        let g = DMatrix::from_fn(self.dim(), cols.len(), |i, j| {
            if i == cols[j] { r[i] } else { 0.0 }
        });
        Zonotope::new(self.center(), g).expect("box data are finite")
    }

    /// The 2ⁿ vertices (duplicates removed for flat coordinates), for `n ≤ MAX_VERTEX_DIM`.
    pub fn vertices(&self) -> SetResult<Vec<DVector<f64>>> {
        let n = self.dim();
        if n > MAX_VERTEX_DIM {
            return Err(SetError::TooLarge {
                op: "vertices",
                detail: format!("dimension {n} > {MAX_VERTEX_DIM}"),
            });
        }
        let free: Vec<usize> = (0..n).filter(|&i| self.lower[i] < self.upper[i]).collect();
        let mut out = Vec::with_capacity(1 << free.len());
        for mask in 0u64..(1u64 << free.len()) {
            let mut v = self.lower.clone();
            for (b, &i) in free.iter().enumerate() {
                if mask >> b & 1 == 1 {
                    v[i] = self.upper[i];
                }
            }
            out.push(v);
        }
        Ok(out)
    }

    /// Volume `Π (x̄ − x̲)`.
    pub fn volume(&self) -> f64 {
        self.width().iter().product()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basic_operations_by_hand() {
        let b = IntervalBox::from_slices(&[-1.0, 0.0], &[1.0, 2.0]).unwrap();
        let m = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, -1.0]);
        let img = b.linear_map(&m).unwrap();
        assert_eq!(img.lower().as_slice(), &[-1.0, -3.0]);
        assert_eq!(img.upper().as_slice(), &[3.0, 1.0]);
        let l = DVector::from_column_slice(&[1.0, -1.0]);
        assert_eq!(b.support_function(&l).unwrap(), 1.0);
        assert_eq!(b.vertices().unwrap().len(), 4);
        let flat = IntervalBox::from_slices(&[0.0, 1.0], &[0.0, 2.0]).unwrap();
        assert_eq!(flat.vertices().unwrap().len(), 2);
        assert_eq!(flat.to_zonotope().num_generators(), 1);
        assert!(IntervalBox::from_slices(&[1.0], &[0.0]).is_err());
        assert!(IntervalBox::from_slices(&[f64::NAN], &[0.0]).is_err());
        assert!(IntervalBox::from_slices(&[0.0, 1.0], &[0.0]).is_err());
    }
}
