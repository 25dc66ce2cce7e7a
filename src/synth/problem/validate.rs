//! Validation of a problem (every error names its field by JSON path) and its translation into
//! an algorithm's problem and options; the dry run that checks a problem before it is queued.

use crate::dynamics::{ExprModel, IntegratorSettings, PiecewiseConstant};
use crate::sets::{HPolytope, Set, Zonotope};
use crate::synth::core::controller_nlp::PgscOptions;
use crate::synth::core::problem::{ClosedLoopMethod, CommonOptions, ControlProblem};
use crate::synth::feedback::FeedbackOptions;
use crate::synth::ipgsc::IpgscOptions;
use crate::synth::iproc::{IprocOptions, IprocSettings};
use crate::synth::roc::{RocOptions, WeightSearchSettings};
use nalgebra::DVector;

use super::SynthError;
use super::format::{SynthAlgorithm, SynthOptions, SynthesisProblem, default_sigma};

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
    pub algorithm: Prepared,
    pub state_set: Option<HPolytope>,
    pub final_set: Option<HPolytope>,
}

/// The algorithm with its options.
pub enum Prepared {
    Gsc(CommonOptions),
    Pgsc(PgscOptions),
    Ipgsc(Box<IpgscOptions>),
    Roc(Box<RocOptions>),
    Iproc(Box<IprocOptions>),
}

/// Checks every field of a problem (dimensions, sizes, options) without running anything;
/// errors name the field.
pub fn prepare(p: &SynthesisProblem) -> Result<PreparedProblem, SynthError> {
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
    let x_set = optional_polytope("state_constraints", &p.state_constraints)?;
    let xf_set = optional_polytope("final_set", &p.final_set)?;
    for (name, h) in [("state_constraints", &x_set), ("final_set", &xf_set)] {
        if let Some(h) = h
            && h.dim() != nx
        {
            return Err(field(name, format!("dimension {} ≠ {nx} states", h.dim())));
        }
    }
    if let Some(inv) = &p.invariance {
        check_invariance(p, &spec, inv, &x0, w.as_ref())?;
    }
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
    let feedback = matches!(p.algorithm, SynthAlgorithm::Roc | SynthAlgorithm::Iproc);
    if feedback && p.steps != 1 {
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
    let vector = |name: &str, v: &Option<Vec<f64>>, len: usize, positive: bool| {
        let Some(v) = v else { return Ok(()) };
        if v.len() < len {
            return Err(field(name, format!("needs {len} entries, got {}", v.len())));
        }
        match v
            .iter()
            .position(|x| !(x.is_finite() && (*x > 0.0 || !positive && *x >= 0.0)))
        {
            Some(i) if positive => Err(field(
                &format!("{name}[{i}]"),
                "must be positive and finite",
            )),
            Some(i) => Err(field(
                &format!("{name}[{i}]"),
                "must be non-negative and finite",
            )),
            None => Ok(()),
        }
    };
    vector("options.q_ref", &p.options.q_ref, nx, false)?;
    vector("options.r_ref", &p.options.r_ref, nu, true)?;
    for (name, v, len) in [
        ("options.q_ref", &p.options.q_ref, nx),
        ("options.r_ref", &p.options.r_ref, nu),
    ] {
        if v.as_ref().is_some_and(|v| v.len() != len) {
            return Err(field(name, format!("needs exactly {len} entries")));
        }
    }
    vector(
        "options.weights",
        &p.options.weights,
        p.options.horizon.min(p.steps),
        false,
    )?;
    if !p.options.zeta.is_finite() || p.options.zeta < 0.0 {
        return Err(field("options.zeta", "must be non-negative and finite"));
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
    let o = &p.options;
    match p.algorithm {
        SynthAlgorithm::Gsc if o.controller_order != 1 => {
            return Err(field(
                "options.controller_order",
                "GSC templates are affine (κ = 1)",
            ));
        }
        SynthAlgorithm::Pgsc | SynthAlgorithm::Ipgsc | SynthAlgorithm::Iproc
            if !(1..=8).contains(&o.controller_order) =>
        {
            return Err(field("options.controller_order", "must be in 1..=8"));
        }
        _ => {}
    }
    if p.algorithm == SynthAlgorithm::Ipgsc {
        o.trust_region
            .validate()
            .map_err(|(f, m)| field(&format!("options.trust_region.{f}"), m))?;
    }
    if matches!(
        p.algorithm,
        SynthAlgorithm::Pgsc | SynthAlgorithm::Ipgsc | SynthAlgorithm::Iproc
    ) {
        let count = crate::synth::core::polynomial::template_size(nx, o.controller_order)
            .saturating_mul(nu)
            .saturating_mul(p.substeps)
            .saturating_mul(o.horizon.min(p.steps));
        if count > crate::synth::core::polynomial::MAX_TEMPLATE_PARAMETERS {
            return Err(field(
                "options.controller_order",
                format!(
                    "{count} template parameters (n_u·C(κ+n_x, n_x)·substeps·horizon) exceed {}",
                    crate::synth::core::polynomial::MAX_TEMPLATE_PARAMETERS
                ),
            ));
        }
    }
    if o.sigma.is_some_and(|s| !(s > 0.0 && s.is_finite())) {
        return Err(field("options.sigma", "must be positive and finite"));
    }
    if !(1..=2).contains(&o.abstraction_order) {
        return Err(field("options.abstraction_order", "must be 1 or 2"));
    }
    if o.param_reach_steps == 0 || o.param_reach_steps > 1000 {
        return Err(field("options.param_reach_steps", "must be in 1..=1000"));
    }
    if o.param_error_order == 0 {
        return Err(field("options.param_error_order", "must be ≥ 1"));
    }
    if let Some(d) = o.param_degree
        && !(1..=16).contains(&d)
    {
        return Err(field("options.param_degree", "must be in 1..=16"));
    }
    if o.horizon == 0 {
        return Err(field("options.horizon", "must be ≥ 1"));
    }
    let closed_loop = o.closed_loop;
    if !feedback
        && (o.tightened_input_set.is_some()
            || o.input_tightening.is_some()
            || o.tracking_tolerance.is_some()
            || o.max_reach_steps_per_substep.is_some())
    {
        return Err(field(
            "options",
            "tightened_input_set, input_tightening, tracking_tolerance and max_reach_steps_per_substep are ROC and iPROC options",
        ));
    }
    if p.algorithm != SynthAlgorithm::Roc && o.feedback_weights != WeightSearchSettings::default() {
        return Err(field(
            "options.feedback_weights",
            "is a ROC option (iPROC: options.iproc)",
        ));
    }
    if p.algorithm != SynthAlgorithm::Iproc && o.iproc != IprocSettings::default() {
        return Err(field("options.iproc", "is an iPROC option"));
    }
    if p.algorithm == SynthAlgorithm::Iproc {
        o.iproc
            .validate()
            .and_then(|()| {
                let w_generators = w.as_ref().map_or(0, |w| w.generators().ncols());
                o.iproc.validate_for(p.substeps, w_generators)
            })
            .map_err(|(f, m)| field(&format!("options.iproc.{f}"), m))?;
        if o.zeta != 0.0 {
            return Err(field(
                "options.zeta",
                "iPROC supports ζ = 0 only (the thesis' setting)",
            ));
        }
    }
    if closed_loop == ClosedLoopMethod::Lin && p.algorithm != SynthAlgorithm::Gsc {
        return Err(field(
            "options.closed_loop",
            "PGSC and iPGSC verify polynomial laws with polynomial zonotopes (\"poly\"); \"lin\" is for GSC only",
        ));
    }
    if o.reach_steps_per_substep == 0 || o.reach_steps_per_substep > 10_000 {
        return Err(field(
            "options.reach_steps_per_substep",
            "must be in 1..=10000",
        ));
    }
    for (name, value) in [
        ("options.taylor_terms", o.taylor_terms),
        ("options.zonotope_order", o.zonotope_order),
        ("options.error_order", o.error_order),
        ("options.intermediate_order", o.intermediate_order),
    ] {
        if value == 0 {
            return Err(field(name, "must be ≥ 1"));
        }
    }
    let adapted = |name: &str, s: &Option<Set>| -> Result<Option<HPolytope>, SynthError> {
        let h = optional_polytope(name, s)?;
        if let Some(h) = &h
            && h.dim() != nx
        {
            return Err(field(name, format!("dimension {} ≠ {nx}", h.dim())));
        }
        Ok(h)
    };
    let mut go = CommonOptions {
        horizon: Some(o.horizon),
        weights: o.weights.clone(),
        zeta: o.zeta,
        sigma: o.sigma.unwrap_or(default_sigma(p.algorithm)),
        adapted_state_set: adapted(
            "options.adapted_state_constraints",
            &o.adapted_state_constraints,
        )?,
        adapted_final_set: adapted("options.adapted_final_set", &o.adapted_final_set)?,
        q_ref: o.q_ref.clone(),
        r_ref: o.r_ref.clone(),
        reach_steps_per_substep: o.reach_steps_per_substep,
        closed_loop,
        ..CommonOptions::default()
    };
    go.reach.taylor_terms = o.taylor_terms;
    go.reach.zonotope_order = o.zonotope_order;
    go.poly.taylor_terms = o.taylor_terms;
    go.poly.zonotope_order = o.zonotope_order;
    go.poly.intermediate_order = o.intermediate_order;
    go.poly.error_order = o.error_order;
    let gp = ControlProblem {
        model: spec,
        initial_set: x0,
        input_set: u.clone(),
        disturbance_set: w,
        target: DVector::from_column_slice(&p.target),
        time_horizon: p.time_horizon,
        steps: p.steps,
        substeps: p.substeps,
    };
    let pgsc_options = |go: CommonOptions| PgscOptions {
        gsc: go,
        controller_order: o.controller_order,
        abstraction_order: o.abstraction_order,
        param_reach_steps: o.param_reach_steps,
        param_degree: o.param_degree,
        param_error_order: o.param_error_order,
        ..PgscOptions::default()
    };
    let algorithm = match p.algorithm {
        SynthAlgorithm::Gsc => Prepared::Gsc(go),
        SynthAlgorithm::Pgsc => Prepared::Pgsc(pgsc_options(go)),
        SynthAlgorithm::Ipgsc => Prepared::Ipgsc(Box::new(IpgscOptions {
            pgsc: pgsc_options(go),
            trust_region: o.trust_region,
            state_set: x_set.clone(),
            final_set: xf_set.clone(),
            initial_guess: o.initial_guess,
        })),
        SynthAlgorithm::Roc | SynthAlgorithm::Iproc => {
            if closed_loop == ClosedLoopMethod::Lin {
                return Err(field(
                    "options.closed_loop",
                    "ROC and iPROC verify the continuous feedback with polynomial zonotopes (\"poly\")",
                ));
            }
            o.feedback_weights
                .validate(nx, nu)
                .map_err(|(f, m)| field(&format!("options.feedback_weights.{f}"), m))?;
            let tightened = match (&o.tightened_input_set, o.input_tightening) {
                (Some(_), Some(_)) => {
                    return Err(field(
                        "options.input_tightening",
                        "give tightened_input_set or input_tightening, not both",
                    ));
                }
                (Some(s), None) => {
                    let h = as_polytope("options.tightened_input_set", s)?;
                    if h.dim() != nu {
                        return Err(field(
                            "options.tightened_input_set",
                            format!("dimension {} ≠ {nu} inputs", h.dim()),
                        ));
                    }
                    h
                }
                (None, f) => {
                    let f = f.unwrap_or(DEFAULT_INPUT_TIGHTENING);
                    if !(f > 0.0 && f <= 1.0) {
                        return Err(field("options.input_tightening", "must be in (0, 1]"));
                    }
                    shrink_about_center(&u, f).map_err(|e| field("input_set", e.to_string()))?
                }
            };
            let eps = tracking_tolerance(o, &gp.initial_set)?;
            let max_reach_steps = o
                .max_reach_steps_per_substep
                .unwrap_or(5 * o.reach_steps_per_substep);
            if max_reach_steps < o.reach_steps_per_substep
                || max_reach_steps > crate::synth::feedback::MAX_STEPS_PER_INTERVAL
            {
                return Err(field(
                    "options.max_reach_steps_per_substep",
                    format!(
                        "must be in reach_steps_per_substep..={}",
                        crate::synth::feedback::MAX_STEPS_PER_INTERVAL
                    ),
                ));
            }
            let feedback = FeedbackOptions {
                tightened_input_set: tightened,
                state_set: x_set.clone(),
                final_set: xf_set.clone(),
                sigma: o.sigma.unwrap_or(default_sigma(p.algorithm)),
                max_reach_steps,
                tracking_tolerance: eps,
            };
            if p.algorithm == SynthAlgorithm::Roc {
                Prepared::Roc(Box::new(RocOptions {
                    gsc: go,
                    feedback,
                    search: o.feedback_weights.clone(),
                }))
            } else {
                Prepared::Iproc(Box::new(IprocOptions {
                    pgsc: pgsc_options(go),
                    feedback,
                    settings: o.iproc.clone(),
                }))
            }
        }
    };
    Ok(PreparedProblem {
        problem: gp,
        algorithm,
        state_set: x_set,
        final_set: xf_set,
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
    let (options, factors) = match &prepared.algorithm {
        Prepared::Gsc(go) => (
            go,
            match go.closed_loop {
                ClosedLoopMethod::Lin => p.initial_set.dim(),
                ClosedLoopMethod::Poly => 0,
            },
        ),
        Prepared::Pgsc(po) => (&po.gsc, 0),
        Prepared::Ipgsc(io) => (&io.pgsc.gsc, 0),
        Prepared::Roc(ro) => (&ro.gsc, 0),
        Prepared::Iproc(io) => (&io.pgsc.gsc, 0),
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

/// ROC's default Ũ = 0.9 U (AROC's default tightening).
pub const DEFAULT_INPUT_TIGHTENING: f64 = 0.9;

/// `{c + f (u − c) : u ∈ U}` with `c` the centre of U's interval hull.
fn shrink_about_center(u: &HPolytope, f: f64) -> Result<HPolytope, crate::sets::SetError> {
    let hull = u.interval_hull()?;
    let c = (hull.lower() + hull.upper()) * 0.5;
    // A (c + f(u − c)) ≤ b  ⇔  A u' ≤ f b + (1 − f) A c for u' in the shrunk set.
    let b = u.b() * f + (u.a() * &c) * (1.0 - f);
    HPolytope::new(u.a().clone(), b)
}

/// ε of the online x_ff (the option or [`crate::synth::feedback::default_tracking_tolerance`]).
pub(crate) fn tracking_tolerance(
    o: &SynthOptions,
    x0: &Zonotope,
) -> Result<DVector<f64>, SynthError> {
    match &o.tracking_tolerance {
        Some(v) => {
            if v.len() != x0.dim() || v.iter().any(|e| !(*e > 0.0 && e.is_finite())) {
                return Err(field(
                    "options.tracking_tolerance",
                    format!("needs {} positive finite entries", x0.dim()),
                ));
            }
            Ok(DVector::from_column_slice(v))
        }
        None => Ok(crate::synth::feedback::default_tracking_tolerance(x0)),
    }
}
