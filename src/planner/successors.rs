//! Successor test of a maneuver automaton: primitive B may follow A when B's initial set, moved
//! along the symmetries of the dynamics so that its centre meets the centre of A's final set,
//! contains A's final set (thesis sec. 4.2 containment).

pub use crate::dynamics::symmetry::{Invariance, Mirror, Rotation};
use crate::sets::containment::Containment;
use crate::sets::{SetError, SetResult, Zonotope};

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
    use nalgebra::{DMatrix, DVector};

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
            mirror: None,
        }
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
            mirror: None,
        };
        assert!(!may_follow(&final_a, &initial_b, &translation_only).unwrap());
        // A different speed is not a symmetry.
        let fast = boxed(
            &[12.0, std::f64::consts::FRAC_PI_2, 3.0, 4.0],
            &[0.2, 0.05, 0.05, 0.8],
        );
        assert!(!may_follow(&fast, &initial_b, &inv).unwrap());
    }
}
