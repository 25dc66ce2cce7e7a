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
pub use json::Set;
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

pub(crate) fn check_finite<'a>(
    field: &str,
    values: impl IntoIterator<Item = &'a f64>,
) -> SetResult<()> {
    if values.into_iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(SetError::NonFinite {
            field: field.to_string(),
        })
    }
}
