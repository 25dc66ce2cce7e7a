//! Set representations and their operations (thesis sec. 2.5–2.8, ch. 4).
//!
//! One concept per type: [`IntervalBox`], [`Zonotope`], [`PolyZonotope`], [`HPolytope`],
//! [`Ellipsoid`]; conversions between them live in [`conversions`], containment checks in
//! [`containment`], the JSON format in [`json`]. Nothing here knows about systems or time.
//!
//! Floating point: interval arithmetic ([`interval`]) is rounded outward and therefore rigorous.
//! Zonotope and polynomial-zonotope operations are exact in real arithmetic and evaluated in
//! f64 without directed rounding, like CORA; their relative error is of the order of machine
//! epsilon times the condition of the operation. Containment answers use the tolerances
//! stated at each check.

pub mod containment;
pub mod conversions;
pub mod ellipsoid;
pub mod hpolytope;
pub mod interval;
pub mod interval_box;
pub mod json;
pub mod linalg;
pub mod polyzonotope;
pub mod quadratic;
pub mod reduce;
pub mod sampling;
pub mod zonotope;

pub use containment::{Containment, FactorNormBound};
pub use ellipsoid::Ellipsoid;
pub use hpolytope::HPolytope;
pub use interval::{Interval, IntervalError, IntervalMatrix};
pub use interval_box::IntervalBox;
pub use json::{Set, json_member};
pub use polyzonotope::PolyZonotope;
pub use reduce::ReductionMethod;
pub use zonotope::Zonotope;

use crate::optim::OptimError;

/// Errors of set construction and set operations.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetError {
    #[error("dimension mismatch in {op}: expected {expected}, got {got}")]
    DimensionMismatch {
        op: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("{field} contains a non-finite number")]
    NonFinite { field: String },
    #[error("invalid set: {0}")]
    Invalid(String),
    #[error("{op} is too large: {detail}")]
    TooLarge { op: &'static str, detail: String },
    #[error("the set is empty")]
    Empty,
    #[error("the set is unbounded")]
    Unbounded,
    #[error("{op} needs a full-dimensional set: {detail}")]
    Degenerate { op: &'static str, detail: String },
    #[error("{0} needs the `sdp` cargo feature")]
    NeedsSdp(&'static str),
    #[error(transparent)]
    Interval(#[from] IntervalError),
    #[error("solver: {0}")]
    Optim(#[from] OptimError),
}

pub type SetResult<T> = Result<T, SetError>;

pub(crate) fn check_dim(op: &'static str, expected: usize, got: usize) -> SetResult<()> {
    if expected == got {
        Ok(())
    } else {
        Err(SetError::DimensionMismatch { op, expected, got })
    }
}

/// [`check_finite`] of contiguous storage (`DMatrix::as_slice`): the same test, but over a
/// slice it vectorizes (nalgebra's iterators are strided and do not). Reach sets check
/// thousands of generators per step: on the car this was 6 % of a closed loop.
pub(crate) fn check_finite_slice(field: &str, values: &[f64]) -> SetResult<()> {
    check_finite(field, values.iter())
}

pub(crate) fn check_finite<'a>(
    field: &str,
    values: impl IntoIterator<Item = &'a f64>,
) -> SetResult<()> {
    // No early exit: the branch-free exponent test over every entry vectorizes, and the
    // sets checked here are almost always finite.
    const EXPONENT: u64 = 0x7ff0_0000_0000_0000;
    let non_finite = values
        .into_iter()
        .fold(false, |bad, v| bad | (v.to_bits() & EXPONENT == EXPONENT));
    if !non_finite {
        Ok(())
    } else {
        Err(SetError::NonFinite {
            field: field.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_finite_rejects_exactly_nan_and_infinities() {
        let fine = [
            0.0,
            -0.0,
            1.5,
            -f64::MAX,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
        ];
        assert!(check_finite("x", fine.iter()).is_ok());
        for bad in [f64::NAN, -f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for at in 0..=fine.len() {
                let mut v = fine.to_vec();
                v.insert(at, bad);
                assert!(matches!(
                    check_finite("x", v.iter()),
                    Err(SetError::NonFinite { field }) if field == "x"
                ));
            }
        }
        assert!(check_finite("x", [].iter()).is_ok());
    }
}
