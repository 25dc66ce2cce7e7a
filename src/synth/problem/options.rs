//! The problem's `options` object turned into the options of its algorithm: one tagged variant
//! per algorithm ([`AlgorithmOptions`]), each checked by its own function from the parts they
//! share (the options every algorithm reads, the polynomial template, the ch. 6 feedback).
//!
//! The format keeps one `options` object for every algorithm (`api/problem.md`): controller
//! documents echo it with every default written out, and documents stored by earlier versions
//! must read back unchanged. Which algorithm reads which option is the table
//! [`ALGORITHM_SPECIFIC_OPTIONS`]; an option of another algorithm is refused unless it holds its
//! default.

use crate::sets::{HPolytope, Set, Zonotope};
use crate::synth::core::controller_nlp::PgscOptions;
use crate::synth::core::problem::{ClosedLoopMethod, CommonOptions};
use crate::synth::feedback::FeedbackOptions;
use crate::synth::ipgsc::IpgscOptions;
use crate::synth::iproc::IprocOptions;
use crate::synth::roc::RocOptions;
use nalgebra::DVector;

use super::SynthError;
use super::format::{SynthAlgorithm, SynthOptions, SynthesisProblem, default_sigma};
use super::validate::{CheckedSets, as_polytope, field, optional_polytope};

use SynthAlgorithm::{Gsc, Ipgsc, Iproc, Pgsc, Roc};

/// The options of the problem's algorithm, checked: the tagged form of the `options` object.
pub enum AlgorithmOptions {
    Gsc(CommonOptions),
    Pgsc(PgscOptions),
    Ipgsc(Box<IpgscOptions>),
    Roc(Box<RocOptions>),
    Iproc(Box<IprocOptions>),
}

impl AlgorithmOptions {
    /// The options every algorithm reads.
    pub fn common(&self) -> &CommonOptions {
        match self {
            AlgorithmOptions::Gsc(go) => go,
            AlgorithmOptions::Pgsc(po) => &po.gsc,
            AlgorithmOptions::Ipgsc(io) => &io.pgsc.gsc,
            AlgorithmOptions::Roc(ro) => &ro.gsc,
            AlgorithmOptions::Iproc(io) => &io.pgsc.gsc,
        }
    }
}

/// The options only some algorithms read, with those algorithms (`api/problem.md`, Options).
/// Every option not listed here is read by all five.
pub const ALGORITHM_SPECIFIC_OPTIONS: [(&str, &[SynthAlgorithm]); 15] = [
    // GSC reads κ to refuse any value but 1 (its templates are affine).
    ("controller_order", &[Gsc, Pgsc, Ipgsc, Iproc]),
    ("abstraction_order", &[Pgsc, Ipgsc, Iproc]),
    ("param_reach_steps", &[Pgsc, Ipgsc, Iproc]),
    ("param_degree", &[Pgsc, Ipgsc, Iproc]),
    ("param_error_order", &[Pgsc, Ipgsc, Iproc]),
    ("trust_region", &[Ipgsc]),
    ("initial_guess", &[Ipgsc]),
    ("tightened_input_set", &[Roc, Iproc]),
    ("input_tightening", &[Roc, Iproc]),
    ("tracking_tolerance", &[Roc, Iproc]),
    ("max_reach_steps_per_substep", &[Roc, Iproc]),
    ("feedback_weights", &[Roc]),
    ("iproc", &[Iproc]),
    // Listed for completeness: every algorithm reads these two, iPROC only at ζ = 0.
    ("zeta", &[Gsc, Pgsc, Ipgsc, Roc, Iproc]),
    ("closed_loop", &[Gsc, Pgsc, Ipgsc, Roc, Iproc]),
];

/// The thesis' names of the algorithms, for messages.
fn display_name(a: SynthAlgorithm) -> &'static str {
    match a {
        Gsc => "GSC",
        Pgsc => "PGSC",
        Ipgsc => "iPGSC",
        Roc => "ROC",
        Iproc => "iPROC",
    }
}

/// "GSC", "ROC and iPROC", "PGSC, iPGSC and iPROC".
fn listed(algorithms: &[SynthAlgorithm]) -> String {
    let names: Vec<&str> = algorithms.iter().map(|a| display_name(*a)).collect();
    match names.split_last() {
        Some((last, [])) => last.to_string(),
        Some((last, rest)) => format!("{} and {last}", rest.join(", ")),
        None => String::new(),
    }
}

/// `Err` naming the first option (in the order of [`ALGORITHM_SPECIFIC_OPTIONS`]) that the
/// algorithm does not read and that differs from its default.
fn refuse_foreign(algorithm: SynthAlgorithm, o: &SynthOptions) -> Result<(), SynthError> {
    let given = serde_json::to_value(o).map_err(|e| field("options", e.to_string()))?;
    let defaults = serde_json::to_value(SynthOptions::default())
        .map_err(|e| field("options", e.to_string()))?;
    for (name, readers) in ALGORITHM_SPECIFIC_OPTIONS {
        if !readers.contains(&algorithm) && given.get(name) != defaults.get(name) {
            let article = if readers.len() == 1 && display_name(readers[0]).starts_with('i') {
                "an"
            } else {
                "a"
            };
            return Err(field(
                &format!("options.{name}"),
                format!(
                    "is {article} {} option, not read by {} (leave it out)",
                    listed(readers),
                    display_name(algorithm)
                ),
            ));
        }
    }
    Ok(())
}

/// The checked options of `p`'s algorithm. `sets` are the problem's checked sets.
pub(crate) fn algorithm_options(
    p: &SynthesisProblem,
    sets: &CheckedSets,
) -> Result<AlgorithmOptions, SynthError> {
    let o = &p.options;
    refuse_foreign(p.algorithm, o)?;
    let common = common_options(p, sets)?;
    Ok(match p.algorithm {
        Gsc => {
            if o.controller_order != 1 {
                return Err(field(
                    "options.controller_order",
                    "GSC templates are affine (κ = 1)",
                ));
            }
            AlgorithmOptions::Gsc(common)
        }
        Pgsc => AlgorithmOptions::Pgsc(template_options(p, sets, common)?),
        Ipgsc => {
            let pgsc = template_options(p, sets, common)?;
            o.trust_region
                .validate()
                .map_err(|(f, m)| field(&format!("options.trust_region.{f}"), m))?;
            AlgorithmOptions::Ipgsc(Box::new(IpgscOptions {
                pgsc,
                trust_region: o.trust_region,
                state_set: sets.state_set.clone(),
                final_set: sets.final_set.clone(),
                initial_guess: o.initial_guess,
            }))
        }
        Roc => {
            let feedback = feedback_options(p, sets)?;
            o.feedback_weights
                .validate(sets.nx(), sets.nu())
                .map_err(|(f, m)| field(&format!("options.feedback_weights.{f}"), m))?;
            AlgorithmOptions::Roc(Box::new(RocOptions {
                gsc: common,
                feedback,
                search: o.feedback_weights.clone(),
            }))
        }
        Iproc => {
            let pgsc = template_options(p, sets, common)?;
            let feedback = feedback_options(p, sets)?;
            if o.zeta != 0.0 {
                return Err(field(
                    "options.zeta",
                    "iPROC supports ζ = 0 only (the thesis' setting)",
                ));
            }
            let w_generators = sets.w.as_ref().map_or(0, |w| w.generators().ncols());
            o.iproc
                .validate()
                .and_then(|()| o.iproc.validate_for(p.substeps, w_generators))
                .map_err(|(f, m)| field(&format!("options.iproc.{f}"), m))?;
            AlgorithmOptions::Iproc(Box::new(IprocOptions {
                pgsc,
                feedback,
                settings: o.iproc.clone(),
            }))
        }
    })
}

/// `Ok` if `v` is absent or has at least `len` entries, each finite and positive (or
/// non-negative when `positive` is false).
fn check_vector(
    name: &str,
    v: &Option<Vec<f64>>,
    len: usize,
    positive: bool,
) -> Result<(), SynthError> {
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
}

/// The options every algorithm reads: the cost (5.1a) (h, ϑ, ζ, σ, the adapted sets), the
/// reference trajectory's weights (5.2) and the closed loop's reachability settings.
fn common_options(p: &SynthesisProblem, sets: &CheckedSets) -> Result<CommonOptions, SynthError> {
    let o = &p.options;
    let (nx, nu) = (sets.nx(), sets.nu());
    check_vector("options.q_ref", &o.q_ref, nx, false)?;
    check_vector("options.r_ref", &o.r_ref, nu, true)?;
    for (name, v, len) in [
        ("options.q_ref", &o.q_ref, nx),
        ("options.r_ref", &o.r_ref, nu),
    ] {
        if v.as_ref().is_some_and(|v| v.len() != len) {
            return Err(field(name, format!("needs exactly {len} entries")));
        }
    }
    check_vector("options.weights", &o.weights, o.horizon.min(p.steps), false)?;
    if !o.zeta.is_finite() || o.zeta < 0.0 {
        return Err(field("options.zeta", "must be non-negative and finite"));
    }
    if o.sigma.is_some_and(|s| !(s > 0.0 && s.is_finite())) {
        return Err(field("options.sigma", "must be positive and finite"));
    }
    if o.horizon == 0 {
        return Err(field("options.horizon", "must be ≥ 1"));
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
        closed_loop: o.closed_loop,
        ..CommonOptions::default()
    };
    go.reach.taylor_terms = o.taylor_terms;
    go.reach.zonotope_order = o.zonotope_order;
    go.poly.taylor_terms = o.taylor_terms;
    go.poly.zonotope_order = o.zonotope_order;
    go.poly.intermediate_order = o.intermediate_order;
    go.poly.error_order = o.error_order;
    Ok(go)
}

/// The polynomial template (κ) and its parameterized reachable set D(t, P) (PGSC, iPGSC,
/// iPROC): κ in 1..=8 with at most [`MAX_TEMPLATE_PARAMETERS`] parameters per NLP, π in {1, 2};
/// the closed loop must be verified with polynomial zonotopes (the laws are polynomial).
///
/// [`MAX_TEMPLATE_PARAMETERS`]: crate::synth::core::polynomial::MAX_TEMPLATE_PARAMETERS
fn template_options(
    p: &SynthesisProblem,
    sets: &CheckedSets,
    common: CommonOptions,
) -> Result<PgscOptions, SynthError> {
    let o = &p.options;
    if !(1..=8).contains(&o.controller_order) {
        return Err(field("options.controller_order", "must be in 1..=8"));
    }
    let count = crate::synth::core::polynomial::template_size(sets.nx(), o.controller_order)
        .saturating_mul(sets.nu())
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
    if o.closed_loop == ClosedLoopMethod::Lin && matches!(p.algorithm, Pgsc | Ipgsc) {
        return Err(field(
            "options.closed_loop",
            "PGSC and iPGSC verify polynomial laws with polynomial zonotopes (\"poly\"); \"lin\" is for GSC only",
        ));
    }
    Ok(PgscOptions {
        gsc: common,
        controller_order: o.controller_order,
        abstraction_order: o.abstraction_order,
        param_reach_steps: o.param_reach_steps,
        param_degree: o.param_degree,
        param_error_order: o.param_error_order,
        ..PgscOptions::default()
    })
}

/// The options of ch. 6 (ROC, iPROC): Ũ of the feedforward (a set, or a factor about U's
/// centre), the reach-step budget of a gain's closed loop and ε of the online x_ff; the
/// continuous feedback is verified with polynomial zonotopes.
fn feedback_options(
    p: &SynthesisProblem,
    sets: &CheckedSets,
) -> Result<FeedbackOptions, SynthError> {
    let o = &p.options;
    let nu = sets.nu();
    if o.closed_loop == ClosedLoopMethod::Lin {
        return Err(field(
            "options.closed_loop",
            "ROC and iPROC verify the continuous feedback with polynomial zonotopes (\"poly\")",
        ));
    }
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
            shrink_about_center(&sets.u, f).map_err(|e| field("input_set", e.to_string()))?
        }
    };
    let tracking_tolerance = tracking_tolerance(o, &sets.x0)?;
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
    // After the range check: `max_reach_steps ≤ MAX_STEPS_PER_INTERVAL`, so the clamp's
    // bounds are ordered.
    let max_reach_steps_limit = match o.max_reach_steps_per_substep {
        Some(m) => m,
        None => (REACH_STEP_BUDGET_RAISE * max_reach_steps).clamp(
            max_reach_steps,
            crate::synth::feedback::MAX_STEPS_PER_INTERVAL,
        ),
    };
    Ok(FeedbackOptions {
        tightened_input_set: tightened,
        state_set: sets.state_set.clone(),
        final_set: sets.final_set.clone(),
        sigma: o.sigma.unwrap_or(default_sigma(p.algorithm)),
        max_reach_steps,
        max_reach_steps_limit,
        tracking_tolerance,
    })
}

/// The factor by which iPROC may raise the default reach-step budget (`5 ·
/// reach_steps_per_substep`, 100) of a problem that leaves `max_reach_steps_per_substep` open:
/// up to 1,600 steps per substep, which the space rendezvous' fast gains need.
pub const REACH_STEP_BUDGET_RAISE: usize = 16;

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

#[cfg(test)]
mod tests {
    use super::*;

    /// Van der Pol with one substep, the given algorithm and options.
    fn problem(algorithm: &str, options: serde_json::Value) -> SynthesisProblem {
        serde_json::from_value(serde_json::json!({
            "model": "vanderpol",
            "initial_set": {"type": "interval", "lower": [1.0, 2.0], "upper": [1.2, 2.2]},
            "input_set": {"type": "interval", "lower": [-1.0], "upper": [1.0]},
            "target": [1.1, 2.1], "time_horizon": 0.1, "steps": 1, "substeps": 1,
            "algorithm": algorithm, "options": options,
        }))
        .unwrap()
    }

    fn error_of(p: &SynthesisProblem) -> Option<String> {
        match super::super::prepare(p) {
            Ok(_) => None,
            Err(SynthError::Field { field, message }) => Some(format!("{field}: {message}")),
            Err(e) => panic!("not a field error: {e}"),
        }
    }

    #[test]
    fn each_option_is_refused_exactly_by_the_algorithms_that_do_not_read_it() {
        // A value other than the default for every algorithm-specific option.
        let non_default = serde_json::json!({
            "controller_order": 2, "abstraction_order": 1, "param_reach_steps": 2,
            "param_degree": 3, "param_error_order": 5,
            "trust_region": {"max_iterations": 3}, "initial_guess": "gsc",
            "tightened_input_set": {"type": "interval", "lower": [-0.5], "upper": [0.5]},
            "input_tightening": 0.5, "tracking_tolerance": [1e-3, 1e-3],
            "max_reach_steps_per_substep": 40,
            "feedback_weights": {"max_evaluations": 3}, "iproc": {"max_iterations": 3},
        });
        let algorithms = [Gsc, Pgsc, Ipgsc, Roc, Iproc];
        for (name, readers) in ALGORITHM_SPECIFIC_OPTIONS {
            let Some(value) = non_default.get(name) else {
                continue;
            };
            for a in algorithms {
                let p = problem(a.name(), serde_json::json!({ name: value }));
                let e = error_of(&p);
                let refused = e
                    .as_deref()
                    .is_some_and(|e| e.starts_with(&format!("options.{name}: is a")));
                assert_eq!(refused, !readers.contains(&a), "{name} for {a:?}: {e:?}");
                // Readers accept it (GSC reads κ only to refuse it: affine templates).
                if readers.contains(&a) && !(a == Gsc && name == "controller_order") {
                    assert_eq!(e, None, "{name} for {a:?}");
                }
            }
        }
        // An option at its default is not refused (documents echo every default).
        for a in algorithms {
            let defaults = serde_json::to_value(SynthOptions::default()).unwrap();
            assert_eq!(error_of(&problem(a.name(), defaults)), None, "{a:?}");
        }
    }

    /// The reach-step budget and its raise limit: the default 5 × reach_steps_per_substep
    /// with a 16-fold limit capped at MAX_STEPS_PER_INTERVAL; a given budget is its own
    /// limit; a default budget beyond the cap is a field error, not a panic.
    #[test]
    fn reach_step_budget_and_its_raise_limit() {
        let feedback =
            |options: serde_json::Value| match super::super::prepare(&problem("iproc", options))
                .unwrap()
                .algorithm
            {
                AlgorithmOptions::Iproc(o) => {
                    (o.feedback.max_reach_steps, o.feedback.max_reach_steps_limit)
                }
                _ => unreachable!("an iPROC problem"),
            };
        assert_eq!(feedback(serde_json::json!({})), (100, 1600));
        assert_eq!(
            feedback(serde_json::json!({"reach_steps_per_substep": 300})),
            (1500, 20_000)
        );
        assert_eq!(
            feedback(serde_json::json!({"max_reach_steps_per_substep": 800})),
            (800, 800)
        );
        let e = error_of(&problem(
            "iproc",
            serde_json::json!({"reach_steps_per_substep": 5000}),
        ));
        assert_eq!(
            e.as_deref(),
            Some("options.max_reach_steps_per_substep: must be in reach_steps_per_substep..=20000")
        );
    }

    #[test]
    fn refusals_name_the_readers() {
        let e = error_of(&problem(
            "gsc",
            serde_json::json!({"input_tightening": 0.5}),
        ));
        assert_eq!(
            e.as_deref(),
            Some(
                "options.input_tightening: is a ROC and iPROC option, not read by GSC (leave it out)"
            )
        );
        let e = error_of(&problem(
            "roc",
            serde_json::json!({"iproc": {"tolerance": 0.1}}),
        ));
        assert_eq!(
            e.as_deref(),
            Some("options.iproc: is an iPROC option, not read by ROC (leave it out)")
        );
        let e = error_of(&problem("gsc", serde_json::json!({"param_degree": 3})));
        assert_eq!(
            e.as_deref(),
            Some(
                "options.param_degree: is a PGSC, iPGSC and iPROC option, not read by GSC (leave it out)"
            )
        );
        let e = error_of(&problem(
            "pgsc",
            serde_json::json!({"initial_guess": "gsc"}),
        ));
        assert_eq!(
            e.as_deref(),
            Some("options.initial_guess: is an iPGSC option, not read by PGSC (leave it out)")
        );
    }

    #[test]
    fn the_closed_loop_method_lin_is_for_gsc_only() {
        assert_eq!(
            error_of(&problem("gsc", serde_json::json!({"closed_loop": "lin"}))),
            None
        );
        for a in ["pgsc", "ipgsc", "roc", "iproc"] {
            let e = error_of(&problem(a, serde_json::json!({"closed_loop": "lin"}))).unwrap();
            assert!(e.starts_with("options.closed_loop: "), "{a}: {e}");
        }
    }
}
