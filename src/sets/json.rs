//! The JSON set format, version 1 (documented in `api/sets.md`).
//!
//! Every set is an object with a `"type"` tag; vectors are arrays of numbers, a generator
//! matrix is an array of **columns** (one inner array per generator), constraint and shape
//! matrices are arrays of **rows**. An optional `"version": 1` may be given. Unknown fields,
//! inconsistent dimensions, non-finite numbers and sizes beyond [`Limits`] are rejected with a
//! message that names the field.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::{Ellipsoid, HPolytope, IntervalBox, PolyZonotope, SetError, SetResult, Zonotope};

/// The format version this module reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// Size caps for untrusted set data.
pub struct Limits;

impl Limits {
    pub const MAX_DIM: usize = 1_000;
    pub const MAX_GENERATORS: usize = 100_000;
    pub const MAX_CONSTRAINTS: usize = 100_000;
    pub const MAX_FACTORS: usize = 10_000;
    /// Total numbers in one set.
    pub const MAX_NUMBERS: usize = 4_000_000;
    /// Largest magnitude of a number, so that sums and products of set data cannot overflow.
    pub const MAX_ABS: f64 = 1e150;
}

/// Any set of the library, as it appears in JSON.
#[derive(Debug, Clone, PartialEq)]
pub enum Set {
    Interval(IntervalBox),
    Zonotope(Zonotope),
    PolyZonotope(PolyZonotope),
    HPolytope(HPolytope),
    Ellipsoid(Ellipsoid),
}

impl Set {
    pub fn dim(&self) -> usize {
        match self {
            Set::Interval(s) => s.dim(),
            Set::Zonotope(s) => s.dim(),
            Set::PolyZonotope(s) => s.dim(),
            Set::HPolytope(s) => s.dim(),
            Set::Ellipsoid(s) => s.dim(),
        }
    }

    /// The `"type"` tag.
    pub fn type_name(&self) -> &'static str {
        match self {
            Set::Interval(_) => "interval",
            Set::Zonotope(_) => "zonotope",
            Set::PolyZonotope(_) => "polyzonotope",
            Set::HPolytope(_) => "hpolytope",
            Set::Ellipsoid(_) => "ellipsoid",
        }
    }

    /// Tight box enclosure (`Unbounded` for unbounded H-polytopes, `Empty` for empty ones).
    pub fn interval_hull(&self) -> SetResult<IntervalBox> {
        match self {
            Set::Interval(s) => Ok(s.clone()),
            Set::Zonotope(s) => Ok(s.interval_hull()),
            Set::PolyZonotope(s) => Ok(s.interval_hull()),
            Set::HPolytope(s) => s.interval_hull(),
            Set::Ellipsoid(s) => Ok(s.interval_hull()),
        }
    }

    /// Point membership: exact for intervals, zonotopes (LP), H-polytopes and ellipsoids; for
    /// polynomial zonotopes through their zonotope enclosure (a necessary condition only).
    pub fn contains_point(&self, p: &DVector<f64>) -> SetResult<bool> {
        super::check_dim("contains_point", self.dim(), p.len())?;
        match self {
            Set::Interval(s) => Ok(s.contains_point(p)),
            Set::Zonotope(s) => s.contains_point(p),
            Set::PolyZonotope(s) => s.to_zonotope().contains_point(p),
            Set::HPolytope(s) => s.contains_point(p),
            Set::Ellipsoid(s) => s.contains_point(p),
        }
    }

    /// The projection onto the coordinates `dims` (intervals and zonotopes; other types are
    /// projected through their box hull).
    pub fn project(&self, dims: &[usize]) -> SetResult<Set> {
        if let Some(&d) = dims.iter().find(|&&d| d >= self.dim()) {
            return Err(SetError::Invalid(format!(
                "dimension {d} out of range (the set has {})",
                self.dim()
            )));
        }
        let pick =
            |v: &DVector<f64>| DVector::from_iterator(dims.len(), dims.iter().map(|&d| v[d]));
        match self {
            Set::Zonotope(z) => Ok(Set::Zonotope(z.project(dims)?)),
            other => {
                let b = other.interval_hull()?;
                Ok(Set::Interval(IntervalBox::new(
                    pick(b.lower()),
                    pick(b.upper()),
                )?))
            }
        }
    }

    /// `S + {v}`.
    pub fn translate(&self, v: &DVector<f64>) -> SetResult<Set> {
        super::check_dim("translate", self.dim(), v.len())?;
        Ok(match self {
            Set::Interval(b) => Set::Interval(b.translate(v)?),
            Set::Zonotope(z) => Set::Zonotope(z.translate(v)?),
            Set::PolyZonotope(z) => Set::PolyZonotope(z.translate(v)?),
            Set::HPolytope(h) => Set::HPolytope(h.translate(v)?),
            Set::Ellipsoid(e) => Set::Ellipsoid(e.translate(v)?),
        })
    }

    /// The image under the reflection that changes the sign of the coordinates `flip`
    /// (exact: only signs change).
    pub fn reflect(&self, flip: &[usize]) -> SetResult<Set> {
        let n = self.dim();
        if let Some(&k) = flip.iter().find(|&&k| k >= n) {
            return Err(SetError::Invalid(format!(
                "dimension {k} out of range (the set has {n})"
            )));
        }
        let signs = DVector::from_fn(n, |i, _| if flip.contains(&i) { -1.0 } else { 1.0 });
        let s = DMatrix::from_diagonal(&signs);
        Ok(match self {
            Set::Interval(b) => {
                let (mut lo, mut hi) = (b.lower().clone(), b.upper().clone());
                for &k in flip {
                    (lo[k], hi[k]) = (-b.upper()[k], -b.lower()[k]);
                }
                Set::Interval(IntervalBox::new(lo, hi)?)
            }
            Set::Zonotope(z) => Set::Zonotope(z.linear_map(&s)?),
            Set::PolyZonotope(z) => Set::PolyZonotope(z.linear_map(&s)?),
            Set::HPolytope(h) => Set::HPolytope(HPolytope::new(h.a() * &s, h.b().clone())?),
            Set::Ellipsoid(e) => Set::Ellipsoid(e.linear_map(&s)?),
        })
    }

    /// Parses and validates a set from JSON text.
    pub fn from_json(text: &str) -> Result<Set, serde_json::Error> {
        serde_json::from_str(text)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("sets serialize")
    }
}

#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
enum RawSet {
    Interval(RawInterval),
    Zonotope(RawZonotope),
    #[serde(rename = "polyzonotope")]
    PolyZonotope(RawPolyZonotope),
    #[serde(rename = "hpolytope")]
    HPolytope(RawHPolytope),
    Ellipsoid(RawEllipsoid),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInterval {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    version: Option<u32>,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawZonotope {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    version: Option<u32>,
    center: Vec<f64>,
    #[serde(default)]
    generators: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPolyZonotope {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    version: Option<u32>,
    center: Vec<f64>,
    #[serde(default)]
    generators: Vec<Vec<f64>>,
    #[serde(default)]
    independent: Vec<Vec<f64>>,
    #[serde(default)]
    exponents: Vec<Vec<u32>>,
    #[serde(default)]
    ids: Vec<u64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHPolytope {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    version: Option<u32>,
    /// Needed only when `a` has no rows (the whole space).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    dim: Option<usize>,
    a: Vec<Vec<f64>>,
    b: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEllipsoid {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    version: Option<u32>,
    center: Vec<f64>,
    shape: Vec<Vec<f64>>,
}

/// The set types of the format, as tagged in `"type"`.
const TYPE_NAMES: [&str; 5] = [
    "interval",
    "zonotope",
    "polyzonotope",
    "hpolytope",
    "ellipsoid",
];

/// The member of a set that a validation message of this module is about (`generators`,
/// `lower[2]`, `version`), if the message is one: they read `<type>: <member> …`.
pub fn json_member(message: &str) -> Option<&str> {
    let message = message.strip_prefix("invalid set: ").unwrap_or(message);
    let (ty, rest) = message.split_once(": ")?;
    if !TYPE_NAMES.contains(&ty) {
        return None;
    }
    let end = rest
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '[' || c == ']'))
        .unwrap_or(rest.len());
    (end > 0).then(|| &rest[..end])
}

fn err(ty: &str, msg: impl std::fmt::Display) -> SetError {
    SetError::Invalid(format!("{ty}: {msg}"))
}

fn check_version(ty: &str, v: Option<u32>) -> SetResult<()> {
    match v {
        None | Some(FORMAT_VERSION) => Ok(()),
        Some(v) => Err(err(
            ty,
            format!("version {v} is not supported (expected {FORMAT_VERSION})"),
        )),
    }
}

fn check_vector(ty: &str, field: &str, v: &[f64]) -> SetResult<()> {
    if v.len() > Limits::MAX_DIM {
        return Err(err(
            ty,
            format!(
                "{field} has {} entries, more than the cap {}",
                v.len(),
                Limits::MAX_DIM
            ),
        ));
    }
    check_numbers(ty, field, v)
}

/// Every number finite and within [`Limits::MAX_ABS`]; the error names `field[i]`.
fn check_numbers(ty: &str, field: &str, v: &[f64]) -> SetResult<()> {
    match v
        .iter()
        .position(|x| !x.is_finite() || x.abs() > Limits::MAX_ABS)
    {
        Some(i) => Err(err(
            ty,
            format!(
                "{field}[{i}] is not finite or exceeds the magnitude cap {:e}",
                Limits::MAX_ABS
            ),
        )),
        None => Ok(()),
    }
}

/// Checks that every inner array has `len` finite entries and the count is within `cap`.
fn check_arrays(
    ty: &str,
    field: &str,
    arrays: &[Vec<f64>],
    len: usize,
    cap: usize,
) -> SetResult<()> {
    if arrays.len() > cap {
        return Err(err(
            ty,
            format!(
                "{field} has {} entries, more than the cap {cap}",
                arrays.len()
            ),
        ));
    }
    if arrays.len().saturating_mul(len) > Limits::MAX_NUMBERS {
        return Err(err(
            ty,
            format!("{field} holds more than {} numbers", Limits::MAX_NUMBERS),
        ));
    }
    for (k, a) in arrays.iter().enumerate() {
        if a.len() != len {
            return Err(err(
                ty,
                format!("{field}[{k}] has {} entries, expected {len}", a.len()),
            ));
        }
        // The field name is formatted only for an error.
        if a.iter()
            .any(|x| !x.is_finite() || x.abs() > Limits::MAX_ABS)
        {
            check_numbers(ty, &format!("{field}[{k}]"), a)?;
        }
    }
    Ok(())
}

fn columns_to_matrix(n: usize, cols: &[Vec<f64>]) -> DMatrix<f64> {
    DMatrix::from_fn(n, cols.len(), |i, j| cols[j][i])
}

fn rows_to_matrix(n: usize, rows: &[Vec<f64>]) -> DMatrix<f64> {
    DMatrix::from_fn(rows.len(), n, |i, j| rows[i][j])
}

fn in_field(ty: &str, field: &str, e: SetError) -> SetError {
    match e {
        SetError::Invalid(msg) if msg.starts_with(ty) => SetError::Invalid(msg),
        other => err(ty, format!("{field}: {other}")),
    }
}

impl TryFrom<RawSet> for Set {
    type Error = SetError;

    fn try_from(raw: RawSet) -> SetResult<Set> {
        match raw {
            RawSet::Interval(r) => {
                let ty = "interval";
                check_version(ty, r.version)?;
                check_vector(ty, "lower", &r.lower)?;
                check_vector(ty, "upper", &r.upper)?;
                if r.lower.len() != r.upper.len() {
                    return Err(err(
                        ty,
                        format!(
                            "lower has {} entries but upper has {}",
                            r.lower.len(),
                            r.upper.len()
                        ),
                    ));
                }
                if let Some(i) = (0..r.lower.len()).find(|&i| r.lower[i] > r.upper[i]) {
                    return Err(err(
                        ty,
                        format!(
                            "upper[{i}] is below lower[{i}] ({} < {})",
                            r.upper[i], r.lower[i]
                        ),
                    ));
                }
                IntervalBox::from_slices(&r.lower, &r.upper)
                    .map(Set::Interval)
                    .map_err(|e| in_field(ty, "lower", e))
            }
            RawSet::Zonotope(r) => {
                let ty = "zonotope";
                check_version(ty, r.version)?;
                check_vector(ty, "center", &r.center)?;
                let n = r.center.len();
                check_arrays(ty, "generators", &r.generators, n, Limits::MAX_GENERATORS)?;
                Zonotope::new(
                    DVector::from_vec(r.center),
                    columns_to_matrix(n, &r.generators),
                )
                .map(Set::Zonotope)
                .map_err(|e| in_field(ty, "center", e))
            }
            RawSet::PolyZonotope(r) => {
                let ty = "polyzonotope";
                check_version(ty, r.version)?;
                check_vector(ty, "center", &r.center)?;
                let n = r.center.len();
                check_arrays(ty, "generators", &r.generators, n, Limits::MAX_GENERATORS)?;
                check_arrays(ty, "independent", &r.independent, n, Limits::MAX_GENERATORS)?;
                if r.ids.len() > Limits::MAX_FACTORS {
                    return Err(err(
                        ty,
                        format!(
                            "ids has {} entries, more than the cap {}",
                            r.ids.len(),
                            Limits::MAX_FACTORS
                        ),
                    ));
                }
                if r.exponents.len() != r.generators.len() {
                    return Err(err(
                        ty,
                        format!(
                            "exponents has {} entries but generators has {} (one exponent vector per generator)",
                            r.exponents.len(),
                            r.generators.len()
                        ),
                    ));
                }
                let p = r.ids.len();
                if r.generators.len().saturating_mul(p) > Limits::MAX_NUMBERS {
                    return Err(err(
                        ty,
                        format!("exponents hold more than {} numbers", Limits::MAX_NUMBERS),
                    ));
                }
                for (k, e) in r.exponents.iter().enumerate() {
                    if e.len() != p {
                        return Err(err(
                            ty,
                            format!(
                                "exponents[{k}] has {} entries, expected {p} (one per id)",
                                e.len()
                            ),
                        ));
                    }
                }
                let e = DMatrix::from_fn(p, r.exponents.len(), |i, j| r.exponents[j][i]);
                PolyZonotope::new(
                    DVector::from_vec(r.center),
                    columns_to_matrix(n, &r.generators),
                    columns_to_matrix(n, &r.independent),
                    e,
                    r.ids,
                )
                .map(Set::PolyZonotope)
                .map_err(|e| in_field(ty, "exponents/ids", e))
            }
            RawSet::HPolytope(r) => {
                let ty = "hpolytope";
                check_version(ty, r.version)?;
                let n = match (r.a.first(), r.dim) {
                    (Some(row), Some(d)) if row.len() != d => {
                        return Err(err(
                            ty,
                            format!("dim is {d} but a[0] has {} entries", row.len()),
                        ));
                    }
                    (Some(row), _) => row.len(),
                    (None, Some(d)) => d,
                    (None, None) => {
                        return Err(err(ty, "a has no rows; give dim for the whole space"));
                    }
                };
                if n == 0 || n > Limits::MAX_DIM {
                    return Err(err(
                        ty,
                        format!("dimension {n} outside 1..={}", Limits::MAX_DIM),
                    ));
                }
                check_arrays(ty, "a", &r.a, n, Limits::MAX_CONSTRAINTS)?;
                if r.b.len() != r.a.len() {
                    return Err(err(
                        ty,
                        format!("b has {} entries but a has {} rows", r.b.len(), r.a.len()),
                    ));
                }
                check_numbers(ty, "b", &r.b)?;
                HPolytope::new(rows_to_matrix(n, &r.a), DVector::from_vec(r.b))
                    .map(Set::HPolytope)
                    .map_err(|e| in_field(ty, "a", e))
            }
            RawSet::Ellipsoid(r) => {
                let ty = "ellipsoid";
                check_version(ty, r.version)?;
                check_vector(ty, "center", &r.center)?;
                let n = r.center.len();
                if r.shape.len() != n {
                    return Err(err(
                        ty,
                        format!("shape has {} rows, expected {n}", r.shape.len()),
                    ));
                }
                check_arrays(ty, "shape", &r.shape, n, Limits::MAX_DIM)?;
                Ellipsoid::new(DVector::from_vec(r.center), rows_to_matrix(n, &r.shape))
                    .map(Set::Ellipsoid)
                    .map_err(|e| in_field(ty, "shape", e))
            }
        }
    }
}

/// A set borrowed for writing: the format's objects are written straight from the sets'
/// matrices, with the fields in the order `RawSet` reads them (`"type"` first) and no
/// `"version"`, so writing a large result copies no matrix.
#[derive(Clone, Copy)]
enum SetView<'a> {
    Interval(&'a IntervalBox),
    Zonotope(&'a Zonotope),
    PolyZonotope(&'a PolyZonotope),
    HPolytope(&'a HPolytope),
    Ellipsoid(&'a Ellipsoid),
}

impl<'a> From<&'a Set> for SetView<'a> {
    fn from(s: &'a Set) -> SetView<'a> {
        match s {
            Set::Interval(b) => SetView::Interval(b),
            Set::Zonotope(z) => SetView::Zonotope(z),
            Set::PolyZonotope(p) => SetView::PolyZonotope(p),
            Set::HPolytope(h) => SetView::HPolytope(h),
            Set::Ellipsoid(e) => SetView::Ellipsoid(e),
        }
    }
}

/// A matrix written as an array of its columns (generator matrices, exponent matrices).
struct Columns<'a, T>(&'a DMatrix<T>);

impl<T: Serialize + nalgebra::Scalar> Serialize for Columns<'_, T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let rows = self.0.nrows();
        let data = self.0.as_slice();
        s.collect_seq((0..self.0.ncols()).map(|j| &data[j * rows..(j + 1) * rows]))
    }
}

/// A matrix written as an array of its rows (constraint and shape matrices).
struct Rows<'a>(&'a DMatrix<f64>);

/// One row of a matrix: `Row(m, i)` is row `i` of `m`.
struct Row<'a>(&'a DMatrix<f64>, usize);

impl Serialize for Rows<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq((0..self.0.nrows()).map(|i| Row(self.0, i)))
    }
}

impl Serialize for Row<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq((0..self.0.ncols()).map(|j| self.0[(self.1, j)]))
    }
}

impl Serialize for SetView<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        match *self {
            SetView::Interval(b) => {
                let mut o = s.serialize_struct("RawInterval", 3)?;
                o.serialize_field("type", "interval")?;
                o.serialize_field("lower", b.lower().as_slice())?;
                o.serialize_field("upper", b.upper().as_slice())?;
                o.end()
            }
            SetView::Zonotope(z) => {
                let mut o = s.serialize_struct("RawZonotope", 3)?;
                o.serialize_field("type", "zonotope")?;
                o.serialize_field("center", z.center().as_slice())?;
                o.serialize_field("generators", &Columns(z.generators()))?;
                o.end()
            }
            SetView::PolyZonotope(p) => {
                let mut o = s.serialize_struct("RawPolyZonotope", 6)?;
                o.serialize_field("type", "polyzonotope")?;
                o.serialize_field("center", p.center().as_slice())?;
                o.serialize_field("generators", &Columns(p.dependent_generators()))?;
                o.serialize_field("independent", &Columns(p.independent_generators()))?;
                o.serialize_field("exponents", &Columns(p.exponents()))?;
                o.serialize_field("ids", p.ids())?;
                o.end()
            }
            SetView::HPolytope(h) => {
                let whole_space = h.num_constraints() == 0;
                let mut o = s.serialize_struct("RawHPolytope", 3 + usize::from(whole_space))?;
                o.serialize_field("type", "hpolytope")?;
                if whole_space {
                    o.serialize_field("dim", &h.dim())?;
                } else {
                    o.skip_field("dim")?;
                }
                o.serialize_field("a", &Rows(h.a()))?;
                o.serialize_field("b", h.b().as_slice())?;
                o.end()
            }
            SetView::Ellipsoid(e) => {
                let mut o = s.serialize_struct("RawEllipsoid", 3)?;
                o.serialize_field("type", "ellipsoid")?;
                o.serialize_field("center", e.center().as_slice())?;
                o.serialize_field("shape", &Rows(e.shape()))?;
                o.end()
            }
        }
    }
}

impl Serialize for Set {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        SetView::from(self).serialize(s)
    }
}

impl<'de> Deserialize<'de> for Set {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Set, D::Error> {
        let raw = RawSet::deserialize(d)?;
        Set::try_from(raw).map_err(serde::de::Error::custom)
    }
}

macro_rules! set_conversions {
    ($($variant:ident($ty:ty) $name:literal),*) => {$(
        impl From<$ty> for Set {
            fn from(s: $ty) -> Set { Set::$variant(s) }
        }
        impl Serialize for $ty {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                SetView::$variant(self).serialize(s)
            }
        }
        impl<'de> Deserialize<'de> for $ty {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<$ty, D::Error> {
                match Set::deserialize(d)? {
                    Set::$variant(s) => Ok(s),
                    other => Err(serde::de::Error::custom(format!(
                        "expected a set of type \"{}\", got \"{}\"",
                        $name, other.type_name()
                    ))),
                }
            }
        }
    )*};
}

set_conversions!(
    Interval(IntervalBox) "interval",
    Zonotope(Zonotope) "zonotope",
    PolyZonotope(PolyZonotope) "polyzonotope",
    HPolytope(HPolytope) "hpolytope",
    Ellipsoid(Ellipsoid) "ellipsoid"
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zonotope_round_trip_and_column_convention() {
        let text = r#"{"type":"zonotope","center":[1,2],"generators":[[1,0],[0.5,0.5],[0,2]]}"#;
        let s = Set::from_json(text).unwrap();
        let Set::Zonotope(z) = &s else {
            panic!("wrong type")
        };
        assert_eq!(z.num_generators(), 3);
        assert_eq!(z.generators()[(1, 2)], 2.0);
        let back = Set::from_json(&s.to_json()).unwrap();
        assert_eq!(back, s);
    }

    /// The text written for every set type, by hand: field order (`"type"` first), matrices
    /// as columns (generators, exponents) or rows (`a`, `shape`), `dim` only for the whole
    /// space, no `"version"`; and the typed sets write what their `Set` writes.
    #[test]
    fn written_text_of_every_type() {
        let cases = [
            (
                r#"{"type":"interval","lower":[-1.0,0.5],"upper":[2.0,0.75]}"#,
                r#"{"type":"interval","lower":[-1,0.5],"upper":[2,0.75]}"#,
            ),
            (
                r#"{"type":"zonotope","center":[1.0,2.0],"generators":[[1.0,0.0],[0.5,-0.25],[0.0,2.0]]}"#,
                r#"{"type":"zonotope","center":[1,2],"generators":[[1,0],[0.5,-0.25],[0,2]]}"#,
            ),
            (
                r#"{"type":"zonotope","center":[3.0],"generators":[]}"#,
                r#"{"type":"zonotope","center":[3]}"#,
            ),
            (
                r#"{"type":"polyzonotope","center":[0.0,1.0],"generators":[[1.0,0.0],[0.0,0.5]],"independent":[[0.1,0.2]],"exponents":[[1,0],[2,1]],"ids":[4,7]}"#,
                r#"{"type":"polyzonotope","center":[0,1],"generators":[[1,0],[0,0.5]],"independent":[[0.1,0.2]],"exponents":[[1,0],[2,1]],"ids":[4,7],"version":1}"#,
            ),
            (
                r#"{"type":"hpolytope","a":[[1.0,2.0],[-1.0,0.0],[0.0,-3.0]],"b":[4.0,0.0,1.5]}"#,
                r#"{"type":"hpolytope","a":[[1,2],[-1,0],[0,-3]],"b":[4,0,1.5]}"#,
            ),
            (
                r#"{"type":"hpolytope","dim":3,"a":[],"b":[]}"#,
                r#"{"type":"hpolytope","dim":3,"a":[],"b":[]}"#,
            ),
            (
                r#"{"type":"ellipsoid","center":[1.0,-1.0],"shape":[[4.0,1.0],[1.0,2.0]]}"#,
                r#"{"type":"ellipsoid","center":[1,-1],"shape":[[4,1],[1,2]]}"#,
            ),
        ];
        for (written, read) in cases {
            let s = Set::from_json(read).unwrap();
            assert_eq!(s.to_json(), written, "{read}");
            let typed = match &s {
                Set::Interval(b) => serde_json::to_string(b),
                Set::Zonotope(z) => serde_json::to_string(z),
                Set::PolyZonotope(p) => serde_json::to_string(p),
                Set::HPolytope(h) => serde_json::to_string(h),
                Set::Ellipsoid(e) => serde_json::to_string(e),
            };
            assert_eq!(typed.unwrap(), written);
        }
        // Non-symmetric row/column order is kept: a(0, 1) = 2 is the first row's second entry.
        let Set::HPolytope(h) = Set::from_json(cases[4].1).unwrap() else {
            panic!("wrong type")
        };
        assert_eq!(h.a()[(0, 1)], 2.0);
        assert_eq!(h.a()[(2, 1)], -3.0);
    }

    #[test]
    fn errors_name_the_field() {
        let cases = [
            (
                r#"{"type":"zonotope","center":[1,2],"generators":[[1,0],[1]]}"#,
                "generators[1]",
            ),
            (r#"{"type":"zonotope","center":[1,2],"gens":[]}"#, "gens"),
            (r#"{"type":"interval","lower":[0,0],"upper":[1]}"#, "upper"),
            (r#"{"type":"interval","lower":[2],"upper":[1]}"#, "lower[0]"),
            (r#"{"type":"hpolytope","a":[[1,0]],"b":[1,2]}"#, "b has 2"),
            (
                r#"{"type":"ellipsoid","center":[0,0],"shape":[[1,0],[0,-1]]}"#,
                "positive semidefinite",
            ),
            (
                r#"{"type":"polyzonotope","center":[0],"generators":[[1]],"exponents":[[1,1]],"ids":[1]}"#,
                "exponents[0]",
            ),
            (
                r#"{"type":"polyzonotope","center":[0],"generators":[[1],[2]],"exponents":[[1,0],[0,1]],"ids":[1,1]}"#,
                "unique",
            ),
            (r#"{"type":"zonotope","version":2,"center":[0]}"#, "version"),
            (r#"{"type":"circle","center":[0]}"#, "circle"),
        ];
        for (text, needle) in cases {
            let e = Set::from_json(text).unwrap_err().to_string();
            assert!(
                e.contains(needle),
                "{text}: error {e:?} does not mention {needle:?}"
            );
        }
    }
}
