//! Successor test of a maneuver automaton: primitive B may follow A when B's initial set, moved
//! along the symmetries of the dynamics so that its centre meets the centre of A's final set,
//! contains A's final set (thesis sec. 4.2 containment).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::sets::containment::Containment;
use crate::sets::{SetError, SetResult, Zonotope};

/// A heading angle that rotates a position pair: the dynamics are invariant under
/// `(θ, p) ↦ (θ + φ, R(φ) p)`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rotation {
    /// Index of the heading angle (radians).
    pub angle: usize,
    /// Indices of the position pair `(x, y)` it rotates.
    pub position: [usize; 2],
}

/// Symmetries of the dynamics declared with a problem (api/problem.md): the listed state
/// coordinates can be shifted freely, and optionally a heading rotates a position pair.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Invariance {
    #[serde(default)]
    pub translation: Vec<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<Rotation>,
}

impl Invariance {
    /// Indices in range and distinct; the rotated pair must be translation-invariant too (a
    /// rotation about the origin alone would move the set), the angle must not be.
    pub fn validate(&self, n: usize) -> Result<(), String> {
        let mut seen = vec![false; n];
        for &k in &self.translation {
            if k >= n {
                return Err(format!("translation index {k} out of range (n = {n})"));
            }
            if std::mem::replace(&mut seen[k], true) {
                return Err(format!("translation index {k} repeated"));
            }
        }
        if let Some(r) = &self.rotation {
            let [p, q] = r.position;
            if r.angle >= n || p >= n || q >= n || p == q || r.angle == p || r.angle == q {
                return Err(
                    "rotation: angle and position need three distinct indices in range".into(),
                );
            }
            if !(self.translation.contains(&p) && self.translation.contains(&q)) {
                return Err("rotation: the position pair must also be in translation".into());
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
        let n = from.len();
        let mut m = DMatrix::identity(n, n);
        if let Some(r) = &self.rotation {
            let phi = to[r.angle] - from[r.angle];
            let (s, c) = phi.sin_cos();
            let [p, q] = r.position;
            m[(p, p)] = c;
            m[(p, q)] = -s;
            m[(q, p)] = s;
            m[(q, q)] = c;
        }
        let mut d = DVector::zeros(n);
        let moved = &m * from;
        for &k in &self.translation {
            d[k] = to[k] - moved[k];
        }
        if let Some(r) = &self.rotation {
            d[r.angle] = to[r.angle] - from[r.angle];
        }
        (m, d)
    }
}

/// `true` if B (initial set `initial_b`) may follow A (final set `final_a`): the symmetry
/// aligning the centres maps `initial_b` onto a superset of `final_a`. Sufficient (Prop. 4.5
/// LP, then the exact vertex test when that is small enough); other alignments are not tried.
pub fn may_follow(final_a: &Zonotope, initial_b: &Zonotope, inv: &Invariance) -> SetResult<bool> {
    if final_a.dim() != initial_b.dim() {
        return Err(SetError::Invalid(
            "primitives of different state dimension".into(),
        ));
    }
    let (m, d) = inv.aligning_map(initial_b.center(), final_a.center());
    let moved = initial_b.linear_map(&m)?.translate(&d)?;
    Ok(match final_a.is_subset_of_zonotope_lp(&moved)? {
        Containment::Contained => true,
        Containment::NotContained => false,
        Containment::Unknown => final_a.is_subset_of_zonotope_exact(&moved).unwrap_or(false),
    })
}

/// The candidates (id, initial set) that may follow a primitive with final set `final_a`.
/// Candidates of another dimension or with sets that are neither intervals nor zonotopes are
/// skipped.
pub fn successors<'a>(
    final_a: &Zonotope,
    inv: &Invariance,
    candidates: impl IntoIterator<Item = (&'a str, &'a crate::sets::Set)>,
) -> Vec<String> {
    use crate::sets::Set;
    candidates
        .into_iter()
        .filter_map(|(id, set)| {
            let z = match set {
                Set::Interval(b) => b.to_zonotope(),
                Set::Zonotope(z) => z.clone(),
                _ => return None,
            };
            (z.dim() == final_a.dim() && may_follow(final_a, &z, inv).unwrap_or(false))
                .then(|| id.to_string())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(c: &[f64], r: &[f64]) -> Zonotope {
        Zonotope::new(
            DVector::from_column_slice(c),
            DMatrix::from_diagonal(&DVector::from_column_slice(r)),
        )
        .unwrap()
    }

    fn car() -> Invariance {
        // [v, ψ, x, y]
        Invariance {
            translation: vec![2, 3],
            rotation: Some(Rotation {
                angle: 1,
                position: [2, 3],
            }),
        }
    }

    #[test]
    fn aligning_map_moves_centres_onto_each_other() {
        let inv = car();
        let from = DVector::from_vec(vec![10.0, 0.2, 1.0, 2.0]);
        let to = DVector::from_vec(vec![10.0, 1.0, -5.0, 7.0]);
        let (m, d) = inv.aligning_map(&from, &to);
        let moved = &m * &from + &d;
        assert!((moved - &to).amax() < 1e-12);
        // v is not invariant: left alone.
        assert_eq!(m[(0, 0)], 1.0);
        assert_eq!(d[0], 0.0);
    }

    #[test]
    fn successor_needs_containment_after_rotation() {
        let inv = car();
        // B starts heading 0 with a long, thin position box along x.
        let initial_b = boxed(&[10.0, 0.0, 0.0, 0.0], &[0.5, 0.1, 1.0, 0.1]);
        // A ends heading π/2 at (3, 4) with a set that is long along y: only the rotated B
        // contains it.
        let final_a = boxed(
            &[10.0, std::f64::consts::FRAC_PI_2, 3.0, 4.0],
            &[0.2, 0.05, 0.05, 0.8],
        );
        assert!(may_follow(&final_a, &initial_b, &inv).unwrap());
        // Without the rotation, the thin-in-y box cannot contain it.
        let translation_only = Invariance {
            translation: vec![1, 2, 3],
            rotation: None,
        };
        assert!(!may_follow(&final_a, &initial_b, &translation_only).unwrap());
        // A different speed is not a symmetry.
        let fast = boxed(
            &[12.0, std::f64::consts::FRAC_PI_2, 3.0, 4.0],
            &[0.2, 0.05, 0.05, 0.8],
        );
        assert!(!may_follow(&fast, &initial_b, &inv).unwrap());
    }

    #[test]
    fn invariance_validation_names_the_problem() {
        assert!(car().validate(4).is_ok());
        assert!(car().validate(3).is_err());
        let bad = Invariance {
            translation: vec![2],
            rotation: car().rotation,
        };
        assert!(bad.validate(4).unwrap_err().contains("translation"));
        let dup = Invariance {
            translation: vec![2, 2],
            rotation: None,
        };
        assert!(dup.validate(4).unwrap_err().contains("repeated"));
    }
}
