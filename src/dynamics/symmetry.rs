//! Symmetries of the dynamics (thesis sec. 3.1: a motion primitive may be moved along the
//! symmetries of the system): translations of state coordinates, a heading that rotates a
//! position pair, and a reflection. Declared with a problem (`invariance`, api/problem.md) and
//! checked against the model's equations before anything runs.
//!
//! A map `T` of the state (with maps of input and disturbance) is a symmetry of `ẋ = f(x, u, w)`
//! when it maps solutions to solutions: `f(T x, S_u u, S_w w) = DT · f(x, u, w)`.
//! * **Translation** of `x_k`: invariance for every shift ⇔ `∂f/∂x_k ≡ 0`.
//! * **Rotation** `(x_a, x_p, x_q) ↦ (x_a + φ, R(φ)(x_p, x_q))` with `x_p, x_q` translation
//!   invariant: for every φ ⇔ `∂f_i/∂x_a ≡ 0` (i ∉ {p, q}), `∂f_p/∂x_a + f_q ≡ 0` and
//!   `∂f_q/∂x_a − f_p ≡ 0` (the pair `g(φ) = (f_p, f_q)(x_a + φ)` solves `g′ = J g`,
//!   `J = [0 −1; 1 0]`, so `g(φ) = R(φ) g(0)`; the converse by differentiating at φ = 0).
//! * **Mirror** `x ↦ S_x x`, `u ↦ S_u u`, `w ↦ S_w w` (sign flips): `f_i(S z) − s_i f_i(z) ≡ 0`.
//!
//! Each condition is a list of residual expressions that must vanish identically. A residual
//! is **proved** zero when it is structurally zero or its normal form is zero
//! ([`super::normal_form`]; caveat stated there). Otherwise it is evaluated in outward-rounded
//! interval arithmetic at sampled points: an enclosure that excludes 0 **disproves** the
//! symmetry (a rigorous counterexample, reported with the point); when every enclosure
//! contains 0 the residual is only **tested** (identities the normal form does not know, or
//! constants whose products round). A symmetry is accepted only as proved or tested, and the
//! report says which.

use std::fmt;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::expr::{ExprPool, NodeId};
use super::model::{Dims, ModelError, ModelSpec};
use super::normal_form::Normalizer;
use super::tape::Tape;
use crate::rng::SplitMix64;
use crate::sets::Interval;

/// A heading angle that rotates a position pair: the dynamics are invariant under
/// `(θ, p) ↦ (θ + φ, R(φ) p)`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rotation {
    /// Index of the heading angle (radians).
    pub angle: usize,
    /// Indices of the position pair `(x, y)` it rotates.
    pub position: [usize; 2],
}

/// A reflection: the listed state, input and disturbance coordinates change sign together
/// (kinematic car `[v, ψ, x, y]`: ψ and y, the steering rate and its disturbance).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mirror {
    #[serde(default)]
    pub states: Vec<usize>,
    #[serde(default)]
    pub inputs: Vec<usize>,
    #[serde(default)]
    pub disturbances: Vec<usize>,
}

/// Symmetries of the dynamics declared with a problem (api/problem.md): the listed state
/// coordinates can be shifted freely, optionally a heading rotates a position pair, and
/// optionally a reflection maps solutions to solutions.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Invariance {
    #[serde(default)]
    pub translation: Vec<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<Rotation>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror: Option<Mirror>,
}

/// The three kinds of symmetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SymmetryKind {
    Translation,
    Rotation,
    Mirror,
}

impl SymmetryKind {
    /// The member of `invariance` that declares it.
    pub fn member(self) -> &'static str {
        match self {
            SymmetryKind::Translation => "translation",
            SymmetryKind::Rotation => "rotation",
            SymmetryKind::Mirror => "mirror",
        }
    }
}

/// How a declared symmetry was established.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "evidence")]
pub enum Evidence {
    /// Every residual is identically zero (structurally or by its normal form).
    Proved,
    /// Some residual was not decided symbolically; its interval enclosure contained 0 at
    /// every one of `points` sampled points.
    Tested { points: usize },
}

impl Evidence {
    fn and(self, other: Evidence) -> Evidence {
        match (self, other) {
            (Evidence::Proved, e) | (e, Evidence::Proved) => e,
            (Evidence::Tested { points: a }, Evidence::Tested { points: b }) => {
                Evidence::Tested { points: a.min(b) }
            }
        }
    }
}

/// What the check established for each declared symmetry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SymmetryReport {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation: Option<Evidence>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<Evidence>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror: Option<Evidence>,
}

/// Why a declared invariance was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SymmetryError {
    /// Indices out of range, repeated, or inconsistent.
    #[error("{0}")]
    Declaration(String),
    /// The dynamics lack the symmetry: equation `equation` breaks it.
    #[error("{}", violation_message(.kind, .equation, .state, .residual, .point, .enclosure))]
    Violated {
        kind: SymmetryKind,
        equation: usize,
        state: String,
        /// What must vanish, in words (`∂f/∂sy`, `f(S z) + f(z)`).
        residual: String,
        /// A point where the residual is provably non-zero (`name = value` pairs), if found.
        point: Option<Vec<(String, f64)>>,
        enclosure: Option<(f64, f64)>,
    },
    /// The equations could not be evaluated at any sampled point (domain errors everywhere).
    #[error(
        "{}: dynamics[{equation}] (d{state}/dt) could not be evaluated at any sampled point, so the symmetry cannot be checked",
        .kind.member()
    )]
    Untestable {
        kind: SymmetryKind,
        equation: usize,
        state: String,
    },
    #[error("{0}")]
    Model(#[from] ModelError),
}

fn violation_message(
    kind: &SymmetryKind,
    equation: &usize,
    state: &str,
    residual: &str,
    point: &Option<Vec<(String, f64)>>,
    enclosure: &Option<(f64, f64)>,
) -> String {
    let mut s = format!(
        "{}: the dynamics lack this symmetry: dynamics[{equation}] (d{state}/dt) breaks it, {residual} is not identically zero",
        kind.member()
    );
    if let (Some(p), Some((lo, hi))) = (point, enclosure) {
        let at: Vec<String> = p.iter().map(|(n, v)| format!("{n} = {v}")).collect();
        s.push_str(&format!(
            " (at {} it lies in [{lo:e}, {hi:e}])",
            at.join(", ")
        ));
    }
    s
}

impl SymmetryError {
    /// The member of `invariance` the error is about (`invariance.rotation`, …).
    pub fn field(&self) -> String {
        match self {
            SymmetryError::Violated { kind, .. } | SymmetryError::Untestable { kind, .. } => {
                format!("invariance.{}", kind.member())
            }
            SymmetryError::Declaration(_) | SymmetryError::Model(_) => "invariance".into(),
        }
    }
}

fn distinct_in_range(what: &str, idx: &[usize], n: usize) -> Result<(), SymmetryError> {
    let mut seen = vec![false; n];
    for &k in idx {
        if k >= n {
            return Err(SymmetryError::Declaration(format!(
                "{what} index {k} out of range (0..{n})"
            )));
        }
        if std::mem::replace(&mut seen[k], true) {
            return Err(SymmetryError::Declaration(format!(
                "{what} index {k} repeated"
            )));
        }
    }
    Ok(())
}

impl Invariance {
    /// Indices in range and distinct; the rotated pair must be translation-invariant too (a
    /// rotation about the origin alone would move the set), the angle must not be.
    pub fn validate(&self, dims: Dims) -> Result<(), SymmetryError> {
        let n = dims.states;
        distinct_in_range("translation", &self.translation, n)?;
        if let Some(r) = &self.rotation {
            let [p, q] = r.position;
            if r.angle >= n || p >= n || q >= n || p == q || r.angle == p || r.angle == q {
                return Err(SymmetryError::Declaration(
                    "rotation: angle and position need three distinct indices in range".into(),
                ));
            }
            if !(self.translation.contains(&p) && self.translation.contains(&q)) {
                return Err(SymmetryError::Declaration(
                    "rotation: the position pair must also be in translation".into(),
                ));
            }
        }
        if let Some(m) = &self.mirror {
            distinct_in_range("mirror.states", &m.states, n)?;
            distinct_in_range("mirror.inputs", &m.inputs, dims.inputs)?;
            distinct_in_range("mirror.disturbances", &m.disturbances, dims.disturbances)?;
            if m.states.is_empty() {
                return Err(SymmetryError::Declaration(
                    "mirror: at least one state changes sign".into(),
                ));
            }
        }
        Ok(())
    }

    /// The affine map `x ↦ M x + d` of the symmetry that moves `from` onto `to`: the heading
    /// of `from` turned to that of `to`, the translation-invariant coordinates shifted.
    pub fn aligning_map(
        &self,
        from: &DVector<f64>,
        to: &DVector<f64>,
    ) -> (DMatrix<f64>, DVector<f64>) {
        let phi = self
            .rotation
            .as_ref()
            .map_or(0.0, |r| to[r.angle] - from[r.angle]);
        let (m, _) = self.pose_map(from.len(), phi, [0.0, 0.0]);
        let mut d = DVector::zeros(from.len());
        let moved = &m * from;
        for &k in &self.translation {
            d[k] = to[k] - moved[k];
        }
        if let Some(r) = &self.rotation {
            d[r.angle] = phi;
        }
        (m, d)
    }

    /// The map `x ↦ M x + d` of a rotation by `phi` (about the origin of the position pair)
    /// followed by a shift of the position pair by `shift`: the placement of a primitive at
    /// the pose `(shift, phi)`. Without a rotation, `phi` must be 0 and `shift` is ignored.
    pub fn pose_map(&self, n: usize, phi: f64, shift: [f64; 2]) -> (DMatrix<f64>, DVector<f64>) {
        let mut m = DMatrix::identity(n, n);
        let mut d = DVector::zeros(n);
        if let Some(r) = &self.rotation {
            let (s, c) = phi.sin_cos();
            let [p, q] = r.position;
            m[(p, p)] = c;
            m[(p, q)] = -s;
            m[(q, p)] = s;
            m[(q, q)] = c;
            d[p] = shift[0];
            d[q] = shift[1];
            d[r.angle] = phi;
        }
        (m, d)
    }

    /// The sign vectors `(s_x, s_u, s_w)` of the mirror, if declared.
    pub fn mirror_signs(&self, dims: Dims) -> Option<[DVector<f64>; 3]> {
        let m = self.mirror.as_ref()?;
        let signs = |n: usize, flip: &[usize]| {
            DVector::from_fn(n, |i, _| if flip.contains(&i) { -1.0 } else { 1.0 })
        };
        Some([
            signs(dims.states, &m.states),
            signs(dims.inputs, &m.inputs),
            signs(dims.disturbances, &m.disturbances),
        ])
    }
}

/// Sampling ranges of `z = [x; u; w]` for the interval test: one interval per variable.
/// Points are drawn uniformly from it; coordinates a symmetry moves (translated, rotated)
/// are drawn from wide ranges as well, since a moved primitive may sit anywhere.
#[derive(Debug, Clone)]
pub struct SampleDomain {
    pub ranges: Vec<(f64, f64)>,
}

impl SampleDomain {
    /// `[−10, 10]` for every variable.
    pub fn generic(dims: Dims) -> SampleDomain {
        SampleDomain {
            ranges: vec![(-10.0, 10.0); dims.nz()],
        }
    }
}

/// Number of sampled points per residual list.
pub const SAMPLE_POINTS: usize = 256;

/// Checks every declared symmetry against the model's equations (module docs): `Ok` with the
/// evidence of each, or the first broken equation.
pub fn check_invariance(
    spec: &ModelSpec,
    inv: &Invariance,
    domain: &SampleDomain,
) -> Result<SymmetryReport, SymmetryError> {
    let mut eq = spec.equations()?;
    inv.validate(eq.dims)?;
    let nx = eq.dims.states;
    let nz = eq.dims.nz();
    if domain.ranges.len() != nz {
        return Err(SymmetryError::Declaration(format!(
            "sample domain of {} variables for {nz}",
            domain.ranges.len()
        )));
    }
    let mut ranges = domain.ranges.clone();
    for &k in &inv.translation {
        ranges[k] = (ranges[k].0.min(-1e3), ranges[k].1.max(1e3));
    }
    if let Some(r) = &inv.rotation {
        ranges[r.angle] = (
            ranges[r.angle].0.min(-2.0 * std::f64::consts::PI),
            ranges[r.angle].1.max(2.0 * std::f64::consts::PI),
        );
    }
    let checker = |kind, residuals: Vec<(usize, String, NodeId)>, pool: &ExprPool| {
        decide(kind, residuals, pool, &eq.names, &spec.states, &ranges)
    };
    let mut report = SymmetryReport {
        translation: None,
        rotation: None,
        mirror: None,
    };
    if !inv.translation.is_empty() {
        let mut residuals = Vec::new();
        for &k in &inv.translation {
            for i in 0..nx {
                let d = eq.pool.derivative(eq.f[i], k as u32);
                residuals.push((i, format!("∂f/∂{}", eq.names[k]), d));
            }
        }
        report.translation = Some(checker(SymmetryKind::Translation, residuals, &eq.pool)?);
    }
    if let Some(r) = &inv.rotation {
        let [p, q] = r.position;
        let a = r.angle as u32;
        let angle = &eq.names[r.angle];
        let mut residuals = Vec::new();
        for i in 0..nx {
            let d = eq.pool.derivative(eq.f[i], a);
            let (node, text) = if i == p {
                (
                    eq.pool.add(d, eq.f[q]),
                    format!("∂f_{}/∂{angle} + f_{}", eq.names[p], eq.names[q]),
                )
            } else if i == q {
                (
                    eq.pool.sub(d, eq.f[p]),
                    format!("∂f_{}/∂{angle} − f_{}", eq.names[q], eq.names[p]),
                )
            } else {
                (d, format!("∂f/∂{angle}"))
            };
            residuals.push((i, text, node));
        }
        report.rotation = Some(checker(SymmetryKind::Rotation, residuals, &eq.pool)?);
    }
    if let Some([sx, su, sw]) = inv.mirror_signs(eq.dims) {
        let signs: Vec<f64> = sx
            .iter()
            .chain(su.iter())
            .chain(sw.iter())
            .copied()
            .collect();
        let flip = |pool: &mut ExprPool, k: u32| {
            (signs[k as usize] < 0.0).then(|| {
                let v = pool.var(k);
                pool.neg(v)
            })
        };
        let mut residuals = Vec::new();
        for i in 0..nx {
            let mirrored = eq.pool.substitute(eq.f[i], &flip);
            let (node, text) = if sx[i] < 0.0 {
                (eq.pool.add(mirrored, eq.f[i]), "f(S z) + f(z)")
            } else {
                (eq.pool.sub(mirrored, eq.f[i]), "f(S z) − f(z)")
            };
            residuals.push((i, text.to_string(), node));
        }
        report.mirror = Some(checker(SymmetryKind::Mirror, residuals, &eq.pool)?);
    }
    Ok(report)
}

/// Decides one list of residuals `(equation, description, node)`: each must be proved zero
/// or pass the interval test at [`SAMPLE_POINTS`] points.
fn decide(
    kind: SymmetryKind,
    residuals: Vec<(usize, String, NodeId)>,
    pool: &ExprPool,
    names: &[String],
    states: &[String],
    ranges: &[(f64, f64)],
) -> Result<Evidence, SymmetryError> {
    let mut normalizer = Normalizer::new(pool);
    let undecided: Vec<&(usize, String, NodeId)> = residuals
        .iter()
        .filter(|(_, _, r)| pool.as_const(*r) != Some(0.0))
        .filter(|(_, _, r)| normalizer.is_identically_zero(*r) != Some(true))
        .collect();
    if undecided.is_empty() {
        return Ok(Evidence::Proved);
    }
    let mut evidence = Evidence::Proved;
    for (equation, text, node) in undecided {
        let tape = Tape::compile(pool, &[*node]);
        let mut work = tape.workspace::<Interval>();
        let mut out = [Interval::ZERO];
        let mut rng = SplitMix64::new(0x5ca1_ab1e ^ (*equation as u64));
        let mut evaluated = 0;
        for sample in 0..SAMPLE_POINTS {
            let z: Vec<f64> = ranges
                .iter()
                .map(|&(lo, hi)| {
                    if sample == 0 {
                        0.5 * (lo + hi)
                    } else {
                        rng.uniform_in(lo, hi)
                    }
                })
                .collect();
            let zi: Vec<Interval> = z.iter().map(|&v| Interval::point(v)).collect();
            if tape.eval(&zi, &mut work, &mut out).is_err() {
                continue;
            }
            let r = out[0];
            if r.lo().is_nan() || r.hi().is_nan() {
                continue;
            }
            evaluated += 1;
            if !r.contains_zero() {
                return Err(SymmetryError::Violated {
                    kind,
                    equation: *equation,
                    state: states[*equation].clone(),
                    residual: text.clone(),
                    point: Some(names.iter().cloned().zip(z).collect()),
                    enclosure: Some((r.lo(), r.hi())),
                });
            }
        }
        if evaluated == 0 {
            return Err(SymmetryError::Untestable {
                kind,
                equation: *equation,
                state: states[*equation].clone(),
            });
        }
        evidence = evidence.and(Evidence::Tested { points: evaluated });
    }
    Ok(evidence)
}

impl fmt::Display for Evidence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Evidence::Proved => write!(f, "proved"),
            Evidence::Tested { points } => write!(f, "tested at {points} points"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::builtin_spec;

    fn car() -> Invariance {
        // [v, ψ, x, y]; inputs [a, ω]; disturbances [w1, w2].
        Invariance {
            translation: vec![2, 3],
            rotation: Some(Rotation {
                angle: 1,
                position: [2, 3],
            }),
            mirror: Some(Mirror {
                states: vec![1, 3],
                inputs: vec![1],
                disturbances: vec![1],
            }),
        }
    }

    fn car_spec() -> ModelSpec {
        builtin_spec("kinematic_car", None).unwrap()
    }

    fn check(spec: &ModelSpec, inv: &Invariance) -> Result<SymmetryReport, SymmetryError> {
        let dims = spec.equations().unwrap().dims;
        check_invariance(spec, inv, &SampleDomain::generic(dims))
    }

    #[test]
    fn the_car_has_its_three_symmetries_proved() {
        let r = check(&car_spec(), &car()).unwrap();
        assert_eq!(r.translation, Some(Evidence::Proved));
        assert_eq!(r.rotation, Some(Evidence::Proved));
        assert_eq!(r.mirror, Some(Evidence::Proved));
    }

    #[test]
    fn a_drag_term_in_y_breaks_translation_in_y() {
        let mut spec = car_spec();
        spec.dynamics[3] = "v*sin(psi) - 0.1*sy".into();
        let e = check(&spec, &car()).unwrap_err();
        match &e {
            SymmetryError::Violated {
                kind,
                equation,
                enclosure,
                ..
            } => {
                assert_eq!(*kind, SymmetryKind::Translation);
                assert_eq!(*equation, 3);
                let (lo, hi) = enclosure.unwrap();
                // ∂f_sy/∂sy = −0.1 exactly.
                assert!(lo <= -0.1 && (-0.1..0.0).contains(&hi));
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(e.field(), "invariance.translation");
        assert!(e.to_string().contains("dynamics[3]"), "{e}");
    }

    #[test]
    fn a_steering_bias_breaks_the_mirror_only() {
        let mut spec = car_spec();
        spec.dynamics[1] = "omega + 0.05 + w2".into();
        let e = check(&spec, &car()).unwrap_err();
        assert!(matches!(
            e,
            SymmetryError::Violated {
                kind: SymmetryKind::Mirror,
                equation: 1,
                ..
            }
        ));
        assert_eq!(e.field(), "invariance.mirror");
        // Without the mirror the same model is accepted.
        let mut inv = car();
        inv.mirror = None;
        assert!(check(&spec, &inv).is_ok());
        // Steering entering as ω³ is odd: still symmetric; ω² is not.
        spec.dynamics[1] = "omega^3 + w2".into();
        assert_eq!(check(&spec, &car()).unwrap().mirror, Some(Evidence::Proved));
        spec.dynamics[1] = "omega^2 + w2".into();
        assert!(check(&spec, &car()).is_err());
    }

    #[test]
    fn a_wrong_rotation_pair_is_refused() {
        // Swapping the pair turns the rotation the other way: ∂f_y/∂ψ + f_x = 2 v cos ψ ≠ 0.
        let mut inv = car();
        inv.rotation = Some(Rotation {
            angle: 1,
            position: [3, 2],
        });
        let e = check(&car_spec(), &inv).unwrap_err();
        assert!(matches!(
            e,
            SymmetryError::Violated {
                kind: SymmetryKind::Rotation,
                ..
            }
        ));
        // Mirroring x instead of y with ψ is not a symmetry either.
        let mut inv = car();
        inv.mirror = Some(Mirror {
            states: vec![1, 2],
            inputs: vec![1],
            disturbances: vec![1],
        });
        assert!(check(&car_spec(), &inv).is_err());
    }

    #[test]
    fn identities_the_normal_form_misses_are_tested_not_proved() {
        // f_x = v cos ψ (sin²ψ + cos²ψ): the rotation residual v sin ψ (1 − sin²ψ − cos²ψ)
        // vanishes only by an identity the form lacks.
        let mut spec = car_spec();
        spec.dynamics[2] = "v*cos(psi)*(sin(psi)^2 + cos(psi)^2)".into();
        let r = check(&spec, &car()).unwrap();
        assert_eq!(
            r.rotation,
            Some(Evidence::Tested {
                points: SAMPLE_POINTS
            }),
            "{r:?}"
        );
        assert_eq!(r.translation, Some(Evidence::Proved));
    }

    #[test]
    fn declarations_are_validated() {
        let dims = Dims {
            states: 4,
            inputs: 2,
            disturbances: 2,
        };
        assert!(car().validate(dims).is_ok());
        let mut bad = car();
        bad.translation = vec![2];
        assert!(
            bad.validate(dims)
                .unwrap_err()
                .to_string()
                .contains("translation")
        );
        bad.translation = vec![2, 2, 3];
        assert!(
            bad.validate(dims)
                .unwrap_err()
                .to_string()
                .contains("repeated")
        );
        let mut bad = car();
        bad.mirror.as_mut().unwrap().inputs = vec![2];
        assert!(
            bad.validate(dims)
                .unwrap_err()
                .to_string()
                .contains("mirror.inputs")
        );
    }

    #[test]
    fn aligning_and_pose_maps_agree() {
        let inv = car();
        let from = DVector::from_vec(vec![10.0, 0.2, 1.0, 2.0]);
        let to = DVector::from_vec(vec![10.0, 1.0, -5.0, 7.0]);
        let (m, d) = inv.aligning_map(&from, &to);
        assert!(((&m * &from + &d) - &to).amax() < 1e-12);
        assert_eq!((m[(0, 0)], d[0]), (1.0, 0.0));
        let (pm, pd) = inv.pose_map(4, 0.8, [3.0, -1.0]);
        let origin = DVector::from_vec(vec![5.0, 0.0, 0.0, 0.0]);
        let placed = &pm * &origin + &pd;
        assert_eq!(placed.as_slice(), &[5.0, 0.8, 3.0, -1.0]);
    }
}
