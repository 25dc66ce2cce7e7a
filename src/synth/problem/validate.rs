//! Validation of a problem (every error names its field by JSON path) and its translation into
//! an algorithm's problem and options; the dry run that checks a problem before it is queued.

use crate::dynamics::{ExprModel, IntegratorSettings, PiecewiseConstant};
use crate::sets::{HPolytope, Set, Zonotope};
use crate::synth::core::problem::{ClosedLoopMethod, ControlProblem};
use nalgebra::DVector;

use super::SynthError;
use super::format::{SynthAlgorithm, SynthesisProblem};
use super::options::{AlgorithmOptions, algorithm_options};

pub(crate) fn field(field: &str, message: impl Into<String>) -> SynthError {
    SynthError::Field {
        field: field.into(),
        message: message.into(),
    }
}

pub(crate) fn as_polytope(name: &str, s: &Set) -> Result<HPolytope, SynthError> {
    match s {
        Set::Interval(b) => Ok(HPolytope::from_box(b)),
        Set::Zonotope(z) => HPolytope::from_zonotope(z).map_err(|e| field(name, e.to_string())),
        Set::HPolytope(h) => Ok(h.clone()),
        other => Err(field(
            name,
            format!(
                "must be an interval, zonotope or hpolytope, got {}",
                other.type_name()
            ),
        )),
    }
}

/// The declared invariance checked against the model's equations
/// ([`crate::dynamics::symmetry::check_invariance`], sampled over a box around the problem's
/// sets) and, for a mirror, the input and disturbance sets checked to be exactly symmetric
/// (a mirrored primitive is verified for the mirrored sets, which must be the same sets).
fn check_invariance(
    p: &SynthesisProblem,
    spec: &crate::dynamics::ModelSpec,
    inv: &crate::dynamics::Invariance,
    x0: &Zonotope,
    w: Option<&Zonotope>,
) -> Result<crate::dynamics::SymmetryReport, SynthError> {
    use crate::dynamics::symmetry::{SampleDomain, check_invariance};
    let nx = spec.states.len();
    let mut lower: Vec<f64> = x0.interval_hull().lower().iter().copied().collect();
    let mut upper: Vec<f64> = x0.interval_hull().upper().iter().copied().collect();
    let mut widen = |b: &crate::sets::IntervalBox| {
        for k in 0..nx.min(b.dim()) {
            lower[k] = lower[k].min(b.lower()[k]);
            upper[k] = upper[k].max(b.upper()[k]);
        }
    };
    if let Some(Ok(b)) = p.final_set.as_ref().map(|s| s.interval_hull()) {
        widen(&b);
    }
    if p.target.len() == nx {
        let t = DVector::from_column_slice(&p.target);
        if let Ok(b) = crate::sets::IntervalBox::new(t.clone(), t) {
            widen(&b);
        }
    }
    let mut ranges: Vec<(f64, f64)> = lower
        .iter()
        .zip(&upper)
        .map(|(&lo, &hi)| {
            let r = (hi - lo).max(1.0);
            (lo - r, hi + r)
        })
        .collect();
    let hull_ranges =
        |s: Option<Result<crate::sets::IntervalBox, crate::sets::SetError>>, n| match s {
            Some(Ok(b)) if b.dim() == n => (0..n)
                .map(|k| (b.lower()[k], b.upper()[k]))
                .collect::<Vec<_>>(),
            _ => vec![(-1.0, 1.0); n],
        };
    ranges.extend(hull_ranges(
        Some(p.input_set.interval_hull()),
        spec.inputs.len(),
    ));
    ranges.extend(hull_ranges(
        w.map(|w| Ok(w.interval_hull())),
        spec.disturbances.len(),
    ));
    let report = check_invariance(spec, inv, &SampleDomain { ranges })
        .map_err(|e| field(&e.field(), e.to_string()))?;
    if let Some(m) = &inv.mirror {
        mirror_symmetric("input_set", &p.input_set, &m.inputs)?;
        if let Some(s) = &p.disturbance_set {
            mirror_symmetric("disturbance_set", s, &m.disturbances)?;
        }
    }
    Ok(report)
}

/// `Ok` if flipping the signs of coordinates `flip` maps `set` exactly onto itself: an interval
/// with `lower = −upper` there, a zonotope with zero centre there whose mirrored generators are
/// its generators up to sign and order.
fn mirror_symmetric(name: &str, set: &Set, flip: &[usize]) -> Result<(), SynthError> {
    let refuse = |why: String| {
        field(
            name,
            format!("must be symmetric under invariance.mirror: {why}"),
        )
    };
    match set {
        Set::Interval(b) => {
            for &k in flip {
                if b.lower()[k] != -b.upper()[k] {
                    return Err(refuse(format!(
                        "[{}, {}] in coordinate {k} is not symmetric about 0",
                        b.lower()[k],
                        b.upper()[k]
                    )));
                }
            }
            Ok(())
        }
        Set::Zonotope(z) => {
            if let Some(&k) = flip.iter().find(|&&k| z.center()[k] != 0.0) {
                return Err(refuse(format!("centre coordinate {k} is not 0")));
            }
            let canonical = |g: Vec<f64>| {
                let first = g.iter().find(|v| **v != 0.0).copied().unwrap_or(0.0);
                let g: Vec<f64> = if first < 0.0 {
                    g.iter().map(|v| -v).collect()
                } else {
                    g
                };
                // `+ 0.0` folds −0 into +0.
                g.iter().map(|v| (v + 0.0).to_bits()).collect::<Vec<u64>>()
            };
            let mut original: Vec<Vec<u64>> = z
                .generators()
                .column_iter()
                .map(|c| canonical(c.iter().copied().collect()))
                .collect();
            let mut mirrored: Vec<Vec<u64>> = z
                .generators()
                .column_iter()
                .map(|c| {
                    canonical(
                        c.iter()
                            .enumerate()
                            .map(|(i, v)| if flip.contains(&i) { -v } else { *v })
                            .collect(),
                    )
                })
                .collect();
            original.sort();
            mirrored.sort();
            if original != mirrored {
                return Err(refuse(
                    "its mirrored generators are not its generators (up to sign and order)".into(),
                ));
            }
            Ok(())
        }
        other => Err(refuse(format!(
            "a mirror needs an interval or zonotope, got {}",
            other.type_name()
        ))),
    }
}

pub(crate) fn optional_polytope(
    name: &str,
    s: &Option<Set>,
) -> Result<Option<HPolytope>, SynthError> {
    s.as_ref().map(|s| as_polytope(name, s)).transpose()
}

fn as_zonotope(name: &str, s: &Set) -> Result<Zonotope, SynthError> {
    match s {
        Set::Interval(b) => Ok(b.to_zonotope()),
        Set::Zonotope(z) => Ok(z.clone()),
        other => Err(field(
            name,
            format!("must be an interval or zonotope, got {}", other.type_name()),
        )),
    }
}

/// A validated problem, ready to run.
pub struct PreparedProblem {
    pub problem: ControlProblem,
    pub algorithm: AlgorithmOptions,
    pub state_set: Option<HPolytope>,
    pub final_set: Option<HPolytope>,
}

/// The problem's sets, checked against the model's dimensions.
pub(crate) struct CheckedSets {
    pub spec: crate::dynamics::ModelSpec,
    pub x0: Zonotope,
    pub u: HPolytope,
    pub w: Option<Zonotope>,
    pub state_set: Option<HPolytope>,
    pub final_set: Option<HPolytope>,
}

impl CheckedSets {
    pub fn nx(&self) -> usize {
        self.spec.states.len()
    }

    pub fn nu(&self) -> usize {
        self.spec.inputs.len()
    }
}

/// The model and the sets: each set of the kind its algorithm needs, of the model's dimension;
/// a declared invariance checked against the model.
fn checked_sets(p: &SynthesisProblem) -> Result<CheckedSets, SynthError> {
    let spec = p.model.spec().map_err(|e| field("model", e.to_string()))?;
    let nx = spec.states.len();
    let nu = spec.inputs.len();
    let x0 = as_zonotope("initial_set", &p.initial_set)?;
    if x0.dim() != nx {
        return Err(field(
            "initial_set",
            format!("dimension {} ≠ {nx} states", x0.dim()),
        ));
    }
    let u = as_polytope("input_set", &p.input_set)?;
    if u.dim() != nu {
        return Err(field(
            "input_set",
            format!("dimension {} ≠ {nu} inputs", u.dim()),
        ));
    }
    let w = match &p.disturbance_set {
        Some(s) => Some(as_zonotope("disturbance_set", s)?),
        None => None,
    };
    let state_set = optional_polytope("state_constraints", &p.state_constraints)?;
    let final_set = optional_polytope("final_set", &p.final_set)?;
    for (name, h) in [("state_constraints", &state_set), ("final_set", &final_set)] {
        if let Some(h) = h
            && h.dim() != nx
        {
            return Err(field(name, format!("dimension {} ≠ {nx} states", h.dim())));
        }
    }
    if let Some(inv) = &p.invariance {
        check_invariance(p, &spec, inv, &x0, w.as_ref())?;
    }
    if let Some(w) = &w
        && w.dim() != spec.disturbances.len()
    {
        return Err(field(
            "disturbance_set",
            format!(
                "dimension {} ≠ {} disturbances",
                w.dim(),
                spec.disturbances.len()
            ),
        ));
    }
    Ok(CheckedSets {
        spec,
        x0,
        u,
        w,
        state_set,
        final_set,
    })
}

/// The target, the horizon and the numbers of steps and substeps (with the size of the
/// reference trajectory's NLP they imply).
fn check_horizon(p: &SynthesisProblem, nx: usize, nu: usize) -> Result<(), SynthError> {
    if p.target.len() != nx || p.target.iter().any(|v| !v.is_finite()) {
        return Err(field("target", format!("needs {nx} finite entries")));
    }
    let (t_min, t_max) = crate::reach::TIME_HORIZON_RANGE;
    if !(p.time_horizon >= t_min && p.time_horizon <= t_max) {
        return Err(field(
            "time_horizon",
            format!("must be in [{t_min:e}, {t_max:e}] (model time units)"),
        ));
    }
    if p.steps == 0 || p.steps > 1000 {
        return Err(field("steps", "must be in 1..=1000"));
    }
    if matches!(p.algorithm, SynthAlgorithm::Roc | SynthAlgorithm::Iproc) && p.steps != 1 {
        return Err(field(
            "steps",
            "ROC and iPROC have one feedback step (m_s = 1, thesis sec. 6.1); use substeps for m_c",
        ));
    }
    if p.substeps == 0 || p.substeps > 1000 {
        return Err(field("substeps", "must be in 1..=1000"));
    }
    // The reference trajectory (5.2) has one shooting interval per substep, with n_x + n_u
    // variables each, solved with a dense BFGS Hessian.
    let intervals = p.steps * p.substeps;
    if intervals > MAX_SUBSTEPS {
        return Err(field(
            "substeps",
            format!("steps·substeps = {intervals}; at most {MAX_SUBSTEPS} substeps in all"),
        ));
    }
    let reference_variables = intervals * (nx + nu);
    if reference_variables > crate::optim::nlp::MAX_BFGS_VARS {
        return Err(field(
            "substeps",
            format!(
                "the reference trajectory would have steps·substeps·(n_x + n_u) = \
                 {reference_variables} variables; its solver takes at most {}: fewer steps or \
                 substeps",
                crate::optim::nlp::MAX_BFGS_VARS
            ),
        ));
    }
    Ok(())
}

/// Checks every field of a problem (dimensions, sizes, options) without running anything;
/// errors name the field. The sets and the horizon first, then the options of the problem's
/// algorithm ([`algorithm_options`]).
pub fn prepare(p: &SynthesisProblem) -> Result<PreparedProblem, SynthError> {
    let sets = checked_sets(p)?;
    check_horizon(p, sets.nx(), sets.nu())?;
    let algorithm = algorithm_options(p, &sets)?;
    let CheckedSets {
        spec,
        x0,
        u,
        w,
        state_set,
        final_set,
    } = sets;
    let problem = ControlProblem {
        model: spec,
        initial_set: x0,
        input_set: u,
        disturbance_set: w,
        target: DVector::from_column_slice(&p.target),
        time_horizon: p.time_horizon,
        steps: p.steps,
        substeps: p.substeps,
    };
    Ok(PreparedProblem {
        problem,
        algorithm,
        state_set,
        final_set,
    })
}

/// Most substeps (steps · substeps) of a problem.
pub const MAX_SUBSTEPS: usize = 10_000;

/// Most integration steps of [`dry_run`]'s nominal simulation; a longer one is inconclusive
/// and accepted.
const DRY_RUN_SIMULATION_STEPS: usize = 100_000;

/// What the worker does first, without the optimization: builds the algorithm's set-up (model
/// compilation, the extended model of `lin` closed loops) and simulates the nominal trajectory
/// its reference-trajectory solver starts from (x(0) the centre of the initial set, u and w the
/// centres of their sets' boxes). A problem that fails here would fail in the worker; the
/// error names the field to change.
pub fn dry_run(prepared: &PreparedProblem) -> Result<(), SynthError> {
    let p = &prepared.problem;
    let options = prepared.algorithm.common();
    // GSC's `lin` closed loop extends the model by the n_x factors β.
    let factors = match (&prepared.algorithm, options.closed_loop) {
        (AlgorithmOptions::Gsc(_), ClosedLoopMethod::Lin) => p.initial_set.dim(),
        _ => 0,
    };
    crate::synth::core::problem::Setup::new(p, options, factors).map_err(|e| {
        let message = e.to_string();
        let message = message
            .strip_prefix("invalid problem: ")
            .unwrap_or(&message);
        match message.split_once(": ") {
            Some((name, rest)) if ["model", "input_set", "disturbance_set"].contains(&name) => {
                field(name, rest)
            }
            _ => field("body", message),
        }
    })?;
    let model = ExprModel::from_spec(p.model.clone()).map_err(|e| field("model", e.to_string()))?;
    let u = p
        .input_set
        .interval_hull()
        .map_err(|e| field("input_set", e.to_string()))?;
    let u0 = ((u.lower() + u.upper()) * 0.5).as_slice().to_vec();
    let w0 = p.disturbance_set.as_ref().map_or_else(
        || vec![0.0; p.model.disturbances.len()],
        |w| w.center().as_slice().to_vec(),
    );
    let settings = IntegratorSettings {
        max_steps: DRY_RUN_SIMULATION_STEPS,
        ..IntegratorSettings::default()
    };
    let run = crate::dynamics::simulate(
        &model,
        p.initial_set.center().as_slice(),
        &PiecewiseConstant::constant(0.0, u0),
        &PiecewiseConstant::constant(0.0, w0),
        0.0,
        p.time_horizon,
        &settings,
    );
    use crate::dynamics::SimError;
    match run {
        Ok(_) | Err(SimError::TooManySteps(_)) | Err(SimError::Invalid(_)) => Ok(()),
        Err(SimError::Eval { t, .. }) | Err(SimError::StepUnderflow { t }) => Err(field(
            "time_horizon",
            format!(
                "the nominal trajectory (from the centre of initial_set, u and w at the centres \
                 of their sets) leaves the domain of the dynamics at t = {t:.6e}, before the \
                 horizon; a shorter time_horizon or other sets are needed"
            ),
        )),
    }
}
