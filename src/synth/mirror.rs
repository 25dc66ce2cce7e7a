//! Mirrored primitives: a controller document mapped by its problem's declared reflection
//! (`invariance.mirror`, checked against the model when the problem was prepared), so that a
//! left turn is derived from a stored right turn without new synthesis.
//!
//! With `S_x`, `S_u`, `S_w` the sign matrices of the mirror and `x′ = S_x x`, the mirrored law
//! is `u′(t, x′_step, x′) = S_u · u(t, S_x x′_step, S_x x′)`. Every part of the document is
//! mapped exactly (only signs change):
//! * feedback steps: centre `S_x c`, inverse generators `G⁻¹ S_x` (so `β′ = β`), parameters
//!   unchanged; input scaling `⟨S_u c_Ū, S_u G_Ū⟩`;
//! * ROC/iPROC gains `S_u K S_x`; `x_ff′ = S_x x_ff` follows from the symmetry of the
//!   dynamics (with `w = 0`); the tracking tolerance ε is unchanged (`|S e| = |e|`);
//! * every set (problem sets, time-point and time-interval sets and their hulls, the final
//!   set) reflected; sets over `[x; u]` reflected by `diag(S_x, S_u)`; the target `S_x x_f`.
//!
//! Since the dynamics are invariant under the mirror, the mirrored sets enclose the mirrored
//! closed loop exactly when the original sets enclose the original; `verify` re-checks it by
//! simulation like for any other document. The input and disturbance sets are symmetric (a
//! condition of declaring the mirror), so the mirrored primitive obeys the same U and W.

use super::problem::{ControllerDocument, Derivation, DerivationKind};
use crate::dynamics::Invariance;
use crate::reach::TimedSet;
use crate::sets::Set;

/// Why a document could not be mirrored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MirrorError {
    #[error("the problem declares no invariance.mirror")]
    NoMirror,
    #[error("the document is itself a mirror image; mirror its original instead")]
    AlreadyMirrored,
    #[error("{0}")]
    Document(String),
}

fn flips(signs: &[f64]) -> Vec<usize> {
    (0..signs.len()).filter(|&i| signs[i] < 0.0).collect()
}

/// The mirror image of `doc` (module docs), recording `from` as its origin.
pub fn mirrored_document(
    doc: &ControllerDocument,
    from: Option<String>,
) -> Result<ControllerDocument, MirrorError> {
    let inv: &Invariance = doc
        .problem
        .invariance
        .as_ref()
        .ok_or(MirrorError::NoMirror)?;
    let mirror = inv.mirror.as_ref().ok_or(MirrorError::NoMirror)?;
    if doc.derivation.is_some() {
        return Err(MirrorError::AlreadyMirrored);
    }
    let spec = doc
        .problem
        .model
        .spec()
        .map_err(|e| MirrorError::Document(format!("model: {e}")))?;
    let (nx, nu) = (spec.states.len(), spec.inputs.len());
    let bad = |m: String| MirrorError::Document(m);
    let sx: Vec<f64> = (0..nx)
        .map(|i| {
            if mirror.states.contains(&i) {
                -1.0
            } else {
                1.0
            }
        })
        .collect();
    let su: Vec<f64> = (0..nu)
        .map(|i| {
            if mirror.inputs.contains(&i) {
                -1.0
            } else {
                1.0
            }
        })
        .collect();
    let state_flip = flips(&sx);
    let extended_flip: Vec<usize> = state_flip
        .iter()
        .copied()
        .chain(flips(&su).into_iter().map(|i| i + nx))
        .collect();
    let reflect = |s: &Set| -> Result<Set, MirrorError> {
        let flip = match s.dim() {
            d if d == nx => &state_flip,
            d if d == nx + nu => &extended_flip,
            d => {
                return Err(bad(format!(
                    "a set of dimension {d} (n_x = {nx}, n_u = {nu})"
                )));
            }
        };
        s.reflect(flip).map_err(|e| bad(e.to_string()))
    };
    let reflect_timed = |t: &TimedSet| -> Result<TimedSet, MirrorError> {
        Ok(TimedSet {
            t: t.t.clone(),
            set: reflect(&t.set)?,
            interval_hull: reflect(&t.interval_hull)?,
        })
    };
    let mut out = doc.clone();
    // The problem.
    let p = &mut out.problem;
    p.initial_set = reflect(&doc.problem.initial_set)?;
    p.input_set = doc
        .problem
        .input_set
        .reflect(&flips(&su))
        .map_err(|e| bad(e.to_string()))?;
    if let Some(w) = &doc.problem.disturbance_set {
        p.disturbance_set = Some(
            w.reflect(&mirror.disturbances)
                .map_err(|e| bad(e.to_string()))?,
        );
    }
    if let Some(x) = &doc.problem.state_constraints {
        p.state_constraints = Some(reflect(x)?);
    }
    if let Some(f) = &doc.problem.final_set {
        p.final_set = Some(reflect(f)?);
    }
    if p.target.len() != nx {
        return Err(bad(format!("target of {} entries", p.target.len())));
    }
    for (t, s) in p.target.iter_mut().zip(&sx) {
        *t *= s;
    }
    // The law.
    let c = &mut out.controller;
    for step in &mut c.feedback_steps {
        if step.center.len() != nx || step.inverse_generators.iter().any(|r| r.len() != nx) {
            return Err(bad("a feedback step of the wrong dimension".into()));
        }
        for (v, s) in step.center.iter_mut().zip(&sx) {
            *v *= s;
        }
        for row in &mut step.inverse_generators {
            for (v, s) in row.iter_mut().zip(&sx) {
                *v *= s;
            }
        }
    }
    let scaling = c
        .input_scaling
        .get_or_insert_with(|| super::problem::InputScaling {
            center: vec![0.0; nu],
            generators: (0..nu)
                .map(|i| (0..nu).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
                .collect(),
        });
    if scaling.center.len() != nu || scaling.generators.len() != nu {
        return Err(bad("input_scaling of the wrong dimension".into()));
    }
    for (i, s) in su.iter().enumerate() {
        scaling.center[i] *= s;
        for v in &mut scaling.generators[i] {
            *v *= s;
        }
    }
    if let Some(fb) = &mut c.continuous_feedback {
        for k in &mut fb.gains {
            if k.len() != nu || k.iter().any(|r| r.len() != nx) {
                return Err(bad("a gain of the wrong dimension".into()));
            }
            for (i, row) in k.iter_mut().enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v *= su[i] * sx[j];
                }
            }
        }
    }
    // The verified sets.
    out.time_interval_sets = doc
        .time_interval_sets
        .iter()
        .map(reflect_timed)
        .collect::<Result<_, _>>()?;
    out.time_point_sets = doc
        .time_point_sets
        .iter()
        .map(reflect_timed)
        .collect::<Result<_, _>>()?;
    out.final_set = reflect(&doc.final_set)?;
    out.derivation = Some(Derivation {
        transform: DerivationKind::Mirror,
        from,
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::problem::{synthesize, verify};

    /// A right turn of the kinematic car by GSC, with the car's symmetries declared.
    fn right_turn(algorithm: &str, steps: usize) -> ControllerDocument {
        let p = serde_json::json!({
            "model": "kinematic_car",
            "initial_set": {"type": "interval", "lower": [9.8, -0.02, -0.2, -0.2],
                                                "upper": [10.2, 0.02, 0.2, 0.2]},
            "input_set": {"type": "interval", "lower": [-9.81, -0.8], "upper": [9.81, 0.8]},
            "disturbance_set": {"type": "interval", "lower": [-0.1, -0.01], "upper": [0.1, 0.01]},
            "target": [10.0, -0.3, 9.85, -1.49],
            "time_horizon": 1.0, "steps": steps, "substeps": 4,
            "algorithm": algorithm,
            "invariance": {"translation": [2, 3], "rotation": {"angle": 1, "position": [2, 3]},
                           "mirror": {"states": [1, 3], "inputs": [1], "disturbances": [1]}},
        });
        synthesize(&serde_json::from_value(p).unwrap()).unwrap()
    }

    fn check_mirror(doc: &ControllerDocument) {
        assert!(doc.checks.valid, "{:?}", doc.checks);
        let m = mirrored_document(doc, Some("p1".into())).unwrap();
        assert_eq!(m.derivation.as_ref().unwrap().from.as_deref(), Some("p1"));
        // Sets are the exact images: centres and generators with ψ and y negated.
        for (a, b) in doc.time_interval_sets.iter().zip(&m.time_interval_sets) {
            let (ha, hb) = (
                a.set.interval_hull().unwrap(),
                b.set.interval_hull().unwrap(),
            );
            for k in 0..4 {
                let (lo, hi) = if k == 1 || k == 3 {
                    (-ha.upper()[k], -ha.lower()[k])
                } else {
                    (ha.lower()[k], ha.upper()[k])
                };
                assert_eq!((hb.lower()[k], hb.upper()[k]), (lo, hi));
            }
        }
        assert_eq!(m.problem.target, vec![10.0, 0.3, 9.85, 1.49]);
        // The law composed with the reflection: u′(S x) = S_u u(x).
        let x = [10.1, 0.01, 0.1, -0.15];
        let sx = [10.1, -0.01, 0.1, 0.15];
        for t in [0.0, 0.3, 0.9] {
            let u = doc.control(t, &x, Some(&x)).unwrap();
            let um = m.control(t, &sx, Some(&sx)).unwrap();
            assert!(
                (um[0] - u[0]).abs() < 1e-9 && (um[1] + u[1]).abs() < 1e-9,
                "{u:?} {um:?}"
            );
        }
        // Verified by simulation against its own sets, like any document.
        let report = verify(&m, 40, 3).unwrap();
        assert!(
            report.violations.is_empty() && report.worst_set_norm <= 1.0 + 1e-6,
            "{report:?}"
        );
        assert_eq!(
            mirrored_document(&m, None).unwrap_err(),
            MirrorError::AlreadyMirrored
        );
    }

    #[test]
    fn a_mirrored_gsc_turn_is_verified() {
        check_mirror(&right_turn("gsc", 2));
    }

    #[test]
    fn a_mirrored_roc_turn_is_verified() {
        check_mirror(&right_turn("roc", 1));
    }
}
