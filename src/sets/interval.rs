//! Scalar interval arithmetic with outward rounding, and interval matrices.
//!
//! Every operation returns an interval that encloses the exact real result for all real
//! arguments in the operand intervals, *including* the floating-point rounding of the bound
//! computation: each bound is pushed outward by `f64::next_down`/`f64::next_up`.
//!
//! Rounding budget (stated tolerances):
//! * `+ - * /`, `sqrt`: IEEE 754 round-to-nearest is within ½ ulp, so one ulp outward suffices.
//! * `exp, ln, sin, cos, tan, atan, tanh, sinh, cosh, powf`: the platform libm (glibc on Linux,
//!   documented max error ≤ 2 ulp for these functions on x86-64) is widened by
//!   [`LIBM_ULPS`] = 4 ulps on each side.
//! * Integer powers are computed by repeated squaring of the bounds, each step rounded outward.
//!
//! Bounds may be infinite (`-inf` lower, `+inf` upper) so that unbounded results (division by
//! an interval containing zero) stay representable; the empty set is not an interval — set
//! operations that may produce it ([`Interval::intersection`]) return `Option`.

use std::fmt;
use std::ops::{Add, Div, Mul, Neg, Sub};

use nalgebra::{DMatrix, DVector};

/// Number of ulps by which results of libm functions are widened on each side.
pub const LIBM_ULPS: u32 = 4;

/// Errors of interval construction and of functions with a restricted domain.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntervalError {
    #[error("interval bound is NaN")]
    NaN,
    #[error("interval lower bound {lo} exceeds upper bound {hi}")]
    Inverted { lo: f64, hi: f64 },
    #[error("interval [{lo}, {hi}] is outside the domain of {function}")]
    Domain {
        function: &'static str,
        lo: f64,
        hi: f64,
    },
    #[error("division by an interval that contains zero")]
    DivisionByZero,
}

/// A closed real interval `[lo, hi]` with `lo ≤ hi`, `lo < +inf`, `hi > -inf`.
#[derive(Clone, Copy, PartialEq)]
pub struct Interval {
    lo: f64,
    hi: f64,
}

fn down(x: f64) -> f64 {
    if x == f64::INFINITY {
        // A finite-argument result that overflowed: MAX is a valid lower bound.
        f64::MAX
    } else {
        x.next_down()
    }
}

fn up(x: f64) -> f64 {
    if x == f64::NEG_INFINITY {
        f64::MIN
    } else {
        x.next_up()
    }
}

fn down_n(mut x: f64, n: u32) -> f64 {
    for _ in 0..n {
        x = down(x);
    }
    x
}

fn up_n(mut x: f64, n: u32) -> f64 {
    for _ in 0..n {
        x = up(x);
    }
    x
}

/// Endpoint product with the interval-arithmetic convention 0 · ∞ = 0.
fn mul_ep(a: f64, b: f64) -> f64 {
    if a == 0.0 || b == 0.0 { 0.0 } else { a * b }
}

/// Lower and upper bound of `a^n` for `a ≥ 0`, by repeated squaring with outward rounding.
fn pow_bounds_nonneg(a: f64, n: u32) -> (f64, f64) {
    let (mut lo_base, mut hi_base) = (a, a);
    let (mut lo, mut hi) = (1.0_f64, 1.0_f64);
    let mut k = n;
    while k > 0 {
        if k & 1 == 1 {
            lo = down(lo * lo_base).max(0.0);
            hi = up(hi * hi_base);
        }
        k >>= 1;
        if k > 0 {
            lo_base = down(lo_base * lo_base).max(0.0);
            hi_base = up(hi_base * hi_base);
        }
    }
    if n == 0 {
        return (1.0, 1.0);
    }
    (lo, hi)
}

impl Interval {
    /// The whole real line.
    pub const ENTIRE: Interval = Interval {
        lo: f64::NEG_INFINITY,
        hi: f64::INFINITY,
    };
    pub const ZERO: Interval = Interval { lo: 0.0, hi: 0.0 };
    pub const ONE: Interval = Interval { lo: 1.0, hi: 1.0 };
    /// The unit interval `[-1, 1]` over which set factors range.
    pub const UNIT: Interval = Interval { lo: -1.0, hi: 1.0 };

    /// Checked constructor: rejects NaN, `lo > hi`, `lo = +inf` and `hi = -inf`.
    pub fn new(lo: f64, hi: f64) -> Result<Self, IntervalError> {
        if lo.is_nan() || hi.is_nan() {
            return Err(IntervalError::NaN);
        }
        if lo > hi || lo == f64::INFINITY || hi == f64::NEG_INFINITY {
            return Err(IntervalError::Inverted { lo, hi });
        }
        Ok(Interval { lo, hi })
    }

    /// The degenerate interval `[x, x]`. Total, never panics: NaN gives the entire line,
    /// `±∞` the unbounded interval `[MAX, ∞]` / `[−∞, MIN]` (the representable enclosures).
    pub fn point(x: f64) -> Self {
        if x.is_nan() {
            Interval::ENTIRE
        } else if x == f64::INFINITY {
            Interval {
                lo: f64::MAX,
                hi: x,
            }
        } else if x == f64::NEG_INFINITY {
            Interval {
                lo: x,
                hi: f64::MIN,
            }
        } else {
            Interval { lo: x, hi: x }
        }
    }

    /// `[m - r, m + r]` rounded outward, for `r ≥ 0`.
    pub fn from_mid_rad(m: f64, r: f64) -> Result<Self, IntervalError> {
        if r.is_nan() || r < 0.0 {
            return Err(IntervalError::Inverted {
                lo: m + r,
                hi: m - r,
            });
        }
        Interval::new(down(m - r), up(m + r))
    }

    /// Bounds from a known-correct pair; used internally after outward rounding.
    fn raw(lo: f64, hi: f64) -> Self {
        debug_assert!(
            lo.is_nan() || hi.is_nan() || lo <= hi,
            "raw interval [{lo}, {hi}] inverted"
        );
        let lo = if lo.is_nan() { f64::NEG_INFINITY } else { lo };
        let hi = if hi.is_nan() { f64::INFINITY } else { hi };
        Interval { lo, hi }
    }

    fn rounded(lo: f64, hi: f64) -> Self {
        Interval::raw(down(lo), up(hi))
    }

    fn rounded_libm(lo: f64, hi: f64) -> Self {
        Interval::raw(down_n(lo, LIBM_ULPS), up_n(hi, LIBM_ULPS))
    }

    pub fn lo(&self) -> f64 {
        self.lo
    }
    pub fn hi(&self) -> f64 {
        self.hi
    }
    pub fn is_point(&self) -> bool {
        self.lo == self.hi
    }
    pub fn is_bounded(&self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }

    /// Width `hi - lo`, rounded up.
    pub fn width(&self) -> f64 {
        up(self.hi - self.lo)
    }

    /// Radius `(hi - lo)/2`, rounded up so that `[mid - rad, mid + rad] ⊇ self`.
    pub fn radius(&self) -> f64 {
        let m = self.midpoint();
        up((self.hi - m).max(m - self.lo))
    }

    /// A midpoint inside the interval (exact midpoint up to rounding); 0 for the entire line.
    pub fn midpoint(&self) -> f64 {
        match (self.lo.is_finite(), self.hi.is_finite()) {
            (true, true) => {
                let m = 0.5 * self.lo + 0.5 * self.hi;
                m.clamp(self.lo, self.hi)
            }
            (false, false) => 0.0,
            (true, false) => self.lo.max(0.0),
            (false, true) => self.hi.min(0.0),
        }
    }

    /// Magnitude `max |x|` over the interval.
    pub fn mag(&self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }

    /// Mignitude `min |x|` over the interval.
    pub fn mig(&self) -> f64 {
        if self.contains(0.0) {
            0.0
        } else {
            self.lo.abs().min(self.hi.abs())
        }
    }

    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }

    pub fn contains_zero(&self) -> bool {
        self.contains(0.0)
    }

    /// `self ⊆ other`.
    pub fn is_subset(&self, other: &Interval) -> bool {
        other.lo <= self.lo && self.hi <= other.hi
    }

    /// Smallest interval containing both.
    pub fn hull(&self, other: &Interval) -> Interval {
        Interval::raw(self.lo.min(other.lo), self.hi.max(other.hi))
    }

    /// Intersection; `None` if empty.
    pub fn intersection(&self, other: &Interval) -> Option<Interval> {
        let lo = self.lo.max(other.lo);
        let hi = self.hi.min(other.hi);
        (lo <= hi).then(|| Interval::raw(lo, hi))
    }

    /// Element-wise minimum `{min(x, y)}`.
    pub fn min(&self, other: &Interval) -> Interval {
        Interval::raw(self.lo.min(other.lo), self.hi.min(other.hi))
    }

    /// Element-wise maximum `{max(x, y)}`.
    pub fn max(&self, other: &Interval) -> Interval {
        Interval::raw(self.lo.max(other.lo), self.hi.max(other.hi))
    }

    pub fn abs(&self) -> Interval {
        if self.lo >= 0.0 {
            *self
        } else if self.hi <= 0.0 {
            -*self
        } else {
            Interval::raw(0.0, self.mag())
        }
    }

    /// `x²`, tighter than `x * x` for intervals containing zero.
    pub fn sqr(&self) -> Interval {
        self.powi(2)
    }

    /// Integer power `x^n`. Negative `n` gives `1 / x^|n|` (entire line if `0 ∈ x`).
    pub fn powi(&self, n: i32) -> Interval {
        if n == 0 {
            return Interval::ONE;
        }
        if n < 0 {
            return Interval::ONE / self.powi(-n);
        }
        let n = n as u32;
        let (lo_a, hi_a) = (
            pow_bounds_nonneg(self.lo.abs(), n),
            pow_bounds_nonneg(self.hi.abs(), n),
        );
        if n % 2 == 1 {
            // Odd: monotone increasing.
            let lo = if self.lo >= 0.0 { lo_a.0 } else { -lo_a.1 };
            let hi = if self.hi >= 0.0 { hi_a.1 } else { -hi_a.0 };
            Interval::raw(lo, hi)
        } else if self.lo >= 0.0 {
            Interval::raw(lo_a.0, hi_a.1)
        } else if self.hi <= 0.0 {
            Interval::raw(hi_a.0, lo_a.1)
        } else {
            Interval::raw(0.0, lo_a.1.max(hi_a.1))
        }
    }

    /// Real power `x^y` for a real exponent `y`, defined for `x ≥ 0` (`x > 0` if `y < 0`).
    /// Integer-valued `y` is routed to [`Interval::powi`], which allows negative `x`.
    pub fn powf(&self, y: f64) -> Result<Interval, IntervalError> {
        if y.is_nan() {
            return Err(IntervalError::NaN);
        }
        if y == y.trunc() && y.abs() <= i32::MAX as f64 {
            return Ok(self.powi(y as i32));
        }
        let domain_ok = if y > 0.0 {
            self.lo >= 0.0
        } else {
            self.lo > 0.0
        };
        if !domain_ok {
            return Err(self.domain_error("powf"));
        }
        let (a, b) = (self.lo.powf(y), self.hi.powf(y));
        let (lo, hi) = if y > 0.0 { (a, b) } else { (b, a) };
        Ok(Interval::rounded_libm(lo, hi).clamp_below(0.0))
    }

    fn clamp_below(self, floor: f64) -> Interval {
        Interval::raw(self.lo.max(floor), self.hi.max(floor))
    }

    fn domain_error(&self, function: &'static str) -> IntervalError {
        IntervalError::Domain {
            function,
            lo: self.lo,
            hi: self.hi,
        }
    }

    /// Square root; domain `x ≥ 0` (an interval reaching below zero is an error, not clipped).
    pub fn sqrt(&self) -> Result<Interval, IntervalError> {
        if self.lo < 0.0 {
            return Err(self.domain_error("sqrt"));
        }
        Ok(Interval::rounded(self.lo.sqrt(), self.hi.sqrt()).clamp_below(0.0))
    }

    pub fn exp(&self) -> Interval {
        Interval::rounded_libm(self.lo.exp(), self.hi.exp()).clamp_below(0.0)
    }

    /// Natural logarithm; domain `x > 0`.
    pub fn ln(&self) -> Result<Interval, IntervalError> {
        if self.lo <= 0.0 {
            return Err(self.domain_error("ln"));
        }
        Ok(Interval::rounded_libm(self.lo.ln(), self.hi.ln()))
    }

    pub fn atan(&self) -> Interval {
        let bound = up(std::f64::consts::FRAC_PI_2);
        let r = Interval::rounded_libm(self.lo.atan(), self.hi.atan());
        Interval::raw(r.lo.max(-bound), r.hi.min(bound))
    }

    pub fn tanh(&self) -> Interval {
        let r = Interval::rounded_libm(self.lo.tanh(), self.hi.tanh());
        Interval::raw(r.lo.max(-1.0), r.hi.min(1.0))
    }

    pub fn sinh(&self) -> Interval {
        Interval::rounded_libm(self.lo.sinh(), self.hi.sinh())
    }

    pub fn cosh(&self) -> Interval {
        let a = self.abs();
        Interval::rounded_libm(a.lo.cosh(), a.hi.cosh()).clamp_below(1.0)
    }

    /// Does `[lo, hi]` (slightly widened, so the answer errs towards "yes") contain a point
    /// `offset + k·period` for an integer k?
    fn contains_periodic_point(&self, offset: f64, period: f64) -> bool {
        let a = (self.lo - offset) / period;
        let b = (self.hi - offset) / period;
        let slack = 1e-9 * (1.0 + a.abs().max(b.abs()));
        (a - slack).ceil() <= (b + slack).floor()
    }

    /// Arguments beyond this magnitude get the trivial range for periodic functions, because
    /// the reduction modulo 2π is no longer trustworthy in f64.
    const TRIG_ARG_LIMIT: f64 = 1e12;

    pub fn sin(&self) -> Interval {
        use std::f64::consts::{FRAC_PI_2, TAU};
        if !self.is_bounded() || self.width() >= TAU || self.mag() > Self::TRIG_ARG_LIMIT {
            return Interval::UNIT;
        }
        let (a, b) = (self.lo.sin(), self.hi.sin());
        let mut r = Interval::rounded_libm(a.min(b), a.max(b));
        if self.contains_periodic_point(FRAC_PI_2, TAU) {
            r.hi = 1.0;
        }
        if self.contains_periodic_point(-FRAC_PI_2, TAU) {
            r.lo = -1.0;
        }
        Interval::raw(r.lo.max(-1.0), r.hi.min(1.0))
    }

    pub fn cos(&self) -> Interval {
        use std::f64::consts::{PI, TAU};
        if !self.is_bounded() || self.width() >= TAU || self.mag() > Self::TRIG_ARG_LIMIT {
            return Interval::UNIT;
        }
        let (a, b) = (self.lo.cos(), self.hi.cos());
        let mut r = Interval::rounded_libm(a.min(b), a.max(b));
        if self.contains_periodic_point(0.0, TAU) {
            r.hi = 1.0;
        }
        if self.contains_periodic_point(PI, TAU) {
            r.lo = -1.0;
        }
        Interval::raw(r.lo.max(-1.0), r.hi.min(1.0))
    }

    /// Tangent; the entire line if the interval (conservatively widened) contains a pole.
    pub fn tan(&self) -> Interval {
        use std::f64::consts::{FRAC_PI_2, PI};
        if !self.is_bounded() || self.width() >= PI || self.mag() > Self::TRIG_ARG_LIMIT {
            return Interval::ENTIRE;
        }
        if self.contains_periodic_point(FRAC_PI_2, PI) {
            return Interval::ENTIRE;
        }
        Interval::rounded_libm(self.lo.tan(), self.hi.tan())
    }

    /// Division that reports a zero-containing divisor as an error instead of returning the
    /// entire line.
    pub fn checked_div(&self, rhs: Interval) -> Result<Interval, IntervalError> {
        if rhs.contains_zero() {
            Err(IntervalError::DivisionByZero)
        } else {
            Ok(*self / rhs)
        }
    }
}

impl fmt::Debug for Interval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[{:e}, {:e}]", self.lo, self.hi)
    }
}

impl fmt::Display for Interval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[{}, {}]", self.lo, self.hi)
    }
}

impl From<f64> for Interval {
    fn from(x: f64) -> Self {
        Interval::point(x)
    }
}

impl Neg for Interval {
    type Output = Interval;
    fn neg(self) -> Interval {
        Interval::raw(-self.hi, -self.lo)
    }
}

impl Add for Interval {
    type Output = Interval;
    fn add(self, rhs: Interval) -> Interval {
        Interval::rounded(self.lo + rhs.lo, self.hi + rhs.hi)
    }
}

impl Sub for Interval {
    type Output = Interval;
    fn sub(self, rhs: Interval) -> Interval {
        Interval::rounded(self.lo - rhs.hi, self.hi - rhs.lo)
    }
}

impl Mul for Interval {
    type Output = Interval;
    fn mul(self, rhs: Interval) -> Interval {
        let p = [
            mul_ep(self.lo, rhs.lo),
            mul_ep(self.lo, rhs.hi),
            mul_ep(self.hi, rhs.lo),
            mul_ep(self.hi, rhs.hi),
        ];
        let lo = p.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let r = Interval::rounded(lo, hi);
        // Exact zero products stay exact.
        Interval::raw(
            if lo == 0.0 { 0.0 } else { r.lo },
            if hi == 0.0 { 0.0 } else { r.hi },
        )
    }
}

/// Division by an interval containing zero returns [`Interval::ENTIRE`]: a sound (if useless)
/// enclosure of every quotient. Use [`Interval::checked_div`] to get an error instead.
impl Div for Interval {
    type Output = Interval;
    fn div(self, rhs: Interval) -> Interval {
        if rhs.contains_zero() {
            return Interval::ENTIRE;
        }
        let q = |a: f64, b: f64| if a == 0.0 { 0.0 } else { a / b };
        let p = [
            q(self.lo, rhs.lo),
            q(self.lo, rhs.hi),
            q(self.hi, rhs.lo),
            q(self.hi, rhs.hi),
        ];
        let lo = p.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Interval::rounded(lo, hi)
    }
}

macro_rules! scalar_ops {
    ($($tr:ident $m:ident),*) => {$(
        impl $tr<f64> for Interval {
            type Output = Interval;
            fn $m(self, rhs: f64) -> Interval { self.$m(Interval::point(rhs)) }
        }
        impl $tr<Interval> for f64 {
            type Output = Interval;
            fn $m(self, rhs: Interval) -> Interval { Interval::point(self).$m(rhs) }
        }
    )*};
}
scalar_ops!(Add add, Sub sub, Mul mul, Div div);

/// A matrix of intervals `[inf, sup]` (entry-wise bounds).
#[derive(Debug, Clone, PartialEq)]
pub struct IntervalMatrix {
    inf: DMatrix<f64>,
    sup: DMatrix<f64>,
}

impl IntervalMatrix {
    /// Checked constructor from entry-wise bounds.
    pub fn new(inf: DMatrix<f64>, sup: DMatrix<f64>) -> Result<Self, IntervalError> {
        if inf.shape() != sup.shape() {
            return Err(IntervalError::Inverted {
                lo: inf.len() as f64,
                hi: sup.len() as f64,
            });
        }
        for (l, u) in inf.iter().zip(sup.iter()) {
            Interval::new(*l, *u)?;
        }
        Ok(IntervalMatrix { inf, sup })
    }

    /// `[m - r, m + r]` entry-wise, rounded outward; `r ≥ 0`.
    pub fn from_mid_rad(mid: &DMatrix<f64>, rad: &DMatrix<f64>) -> Result<Self, IntervalError> {
        let inf = mid.zip_map(rad, |m, r| down(m - r));
        let sup = mid.zip_map(rad, |m, r| up(m + r));
        IntervalMatrix::new(inf, sup)
    }

    /// A point matrix.
    pub fn point(m: &DMatrix<f64>) -> Self {
        IntervalMatrix {
            inf: m.clone(),
            sup: m.clone(),
        }
    }

    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> Interval) -> Self {
        let mut inf = DMatrix::zeros(rows, cols);
        let mut sup = DMatrix::zeros(rows, cols);
        for j in 0..cols {
            for i in 0..rows {
                let v = f(i, j);
                inf[(i, j)] = v.lo;
                sup[(i, j)] = v.hi;
            }
        }
        IntervalMatrix { inf, sup }
    }

    pub fn shape(&self) -> (usize, usize) {
        self.inf.shape()
    }
    pub fn inf(&self) -> &DMatrix<f64> {
        &self.inf
    }
    pub fn sup(&self) -> &DMatrix<f64> {
        &self.sup
    }
    pub fn get(&self, i: usize, j: usize) -> Interval {
        Interval::raw(self.inf[(i, j)], self.sup[(i, j)])
    }

    /// Mid-radius form `(M_c, M_r)` with `[M_c − M_r, M_c + M_r] ⊇ self` (radius rounded up).
    pub fn mid_rad(&self) -> (DMatrix<f64>, DMatrix<f64>) {
        let mut mid = DMatrix::zeros(self.inf.nrows(), self.inf.ncols());
        let mut rad = DMatrix::zeros(self.inf.nrows(), self.inf.ncols());
        for k in 0..self.inf.len() {
            let v = Interval::raw(self.inf[k], self.sup[k]);
            mid[k] = v.midpoint();
            rad[k] = v.radius();
        }
        (mid, rad)
    }

    /// Interval product `self · rhs` with outward rounding.
    pub fn mul(&self, rhs: &IntervalMatrix) -> Option<IntervalMatrix> {
        let (n, k) = self.shape();
        let (k2, m) = rhs.shape();
        if k != k2 {
            return None;
        }
        Some(IntervalMatrix::from_fn(n, m, |i, j| {
            (0..k).fold(Interval::ZERO, |acc, l| {
                acc + self.get(i, l) * rhs.get(l, j)
            })
        }))
    }

    /// Interval matrix times interval vector.
    pub fn mul_vec(&self, x: &[Interval]) -> Option<Vec<Interval>> {
        let (n, k) = self.shape();
        if k != x.len() {
            return None;
        }
        Some(
            (0..n)
                .map(|i| (0..k).fold(Interval::ZERO, |acc, l| acc + self.get(i, l) * x[l]))
                .collect(),
        )
    }

    /// Entry-wise sum.
    pub fn add(&self, rhs: &IntervalMatrix) -> Option<IntervalMatrix> {
        if self.shape() != rhs.shape() {
            return None;
        }
        let (n, m) = self.shape();
        Some(IntervalMatrix::from_fn(n, m, |i, j| {
            self.get(i, j) + rhs.get(i, j)
        }))
    }

    /// Entry-wise magnitude `max |M_ij|`.
    pub fn mag(&self) -> DMatrix<f64> {
        self.inf.zip_map(&self.sup, |l, u| l.abs().max(u.abs()))
    }

    /// Does every real matrix `M` with `M ∈ self` hold? Entry-wise containment of a point matrix.
    pub fn contains(&self, m: &DMatrix<f64>) -> bool {
        m.shape() == self.shape()
            && m.iter()
                .zip(self.inf.iter().zip(self.sup.iter()))
                .all(|(x, (l, u))| *l <= *x && *x <= *u)
    }
}

/// Interval enclosure of `M x` for a real matrix and a real vector, with outward rounding
/// (used where a linear image of a point must be bounded rigorously).
pub fn enclose_mat_vec(m: &DMatrix<f64>, x: &DVector<f64>) -> Vec<Interval> {
    (0..m.nrows())
        .map(|i| {
            (0..m.ncols()).fold(Interval::ZERO, |acc, j| {
                acc + Interval::point(m[(i, j)]) * x[j]
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn construction_is_checked() {
        assert!(Interval::new(1.0, 0.0).is_err());
        assert!(Interval::new(f64::NAN, 0.0).is_err());
        assert!(Interval::new(f64::INFINITY, f64::INFINITY).is_err());
        assert!(Interval::new(f64::NEG_INFINITY, f64::INFINITY).is_ok());
    }

    #[test]
    fn addition_is_rounded_outward() {
        // 0.1 + 0.2 is not exactly representable; the enclosure must straddle the real sum.
        let s = Interval::point(0.1) + Interval::point(0.2);
        assert!(s.lo() < 0.30000000000000004 && s.hi() >= 0.30000000000000004);
        assert!(s.lo() <= 0.3 && s.width() < 1e-15);
    }

    #[test]
    fn hand_computed_products_and_quotients() {
        let a = Interval::new(-1.0, 2.0).unwrap();
        let b = Interval::new(3.0, 4.0).unwrap();
        let p = a * b;
        assert!(p.lo() <= -4.0 && p.lo() > -4.0 - 1e-14);
        assert!(p.hi() >= 8.0 && p.hi() < 8.0 + 1e-14);
        let q = b / Interval::new(2.0, 4.0).unwrap();
        assert!(q.contains(0.75) && q.contains(2.0) && q.width() < 1.25 + 1e-14);
        assert_eq!(b / a, Interval::ENTIRE);
        assert_eq!(b.checked_div(a), Err(IntervalError::DivisionByZero));
    }

    #[test]
    fn even_power_of_zero_straddling_interval_starts_at_zero() {
        let x = Interval::new(-2.0, 1.0).unwrap();
        let s = x.powi(2);
        assert_eq!(s.lo(), 0.0);
        assert!(s.hi() >= 4.0 && s.hi() < 4.0 + 1e-14);
        let c = x.powi(3);
        assert!(c.lo() <= -8.0 && c.hi() >= 1.0);
        let inv = Interval::new(2.0, 4.0).unwrap().powi(-1);
        assert!(inv.contains(0.25) && inv.contains(0.5));
    }

    #[test]
    fn trig_extrema_are_included() {
        let x = Interval::new(1.0, 2.0).unwrap(); // contains pi/2
        assert_eq!(x.sin().hi(), 1.0);
        let y = Interval::new(3.0, 3.5).unwrap(); // contains pi
        assert_eq!(y.cos().lo(), -1.0);
        assert_eq!(Interval::new(1.0, 2.0).unwrap().tan(), Interval::ENTIRE);
        let t = Interval::new(-0.5, 0.5).unwrap().tan();
        assert!(t.contains(0.5f64.tan()) && t.contains(-0.5f64.tan()));
    }

    #[test]
    fn domains_are_checked() {
        assert!(Interval::new(-1.0, 4.0).unwrap().sqrt().is_err());
        assert!(Interval::new(0.0, 4.0).unwrap().ln().is_err());
        let r = Interval::new(0.0, 4.0).unwrap().sqrt().unwrap();
        assert_eq!(r.lo(), 0.0);
        assert!(r.hi() >= 2.0);
    }

    #[test]
    fn interval_matrix_product_encloses_point_products() {
        let a = IntervalMatrix::from_mid_rad(
            &DMatrix::from_row_slice(2, 2, &[1.0, 2.0, -1.0, 0.5]),
            &DMatrix::from_element(2, 2, 0.1),
        )
        .unwrap();
        let b = IntervalMatrix::point(&DMatrix::from_row_slice(2, 1, &[3.0, -2.0]));
        let p = a.mul(&b).unwrap();
        let m = DMatrix::from_row_slice(2, 2, &[1.1, 1.9, -0.9, 0.6]);
        let exact = &m * DMatrix::from_row_slice(2, 1, &[3.0, -2.0]);
        assert!(p.contains(&exact));
        // Width: 0.1*(3+2) = 0.5 on each side.
        let (_, rad) = p.mid_rad();
        assert!((rad[(0, 0)] - 0.5).abs() < 1e-12);
    }
}
