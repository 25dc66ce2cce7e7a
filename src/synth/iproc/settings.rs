//! iPROC's settings and options with their documented defaults.

use crate::synth::core::controller_nlp::PgscOptions;
use crate::synth::core::trust_region::TrustRegionSettings;
use crate::synth::feedback::FeedbackOptions;
use serde::{Deserialize, Serialize};

/// The sets of iPROC's deviation model ([`IprocSettings::deviation_shape`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviationShape {
    Ellipsoid,
    Zonotope,
}

/// Settings of Alg. 6 (defaults in api/problem.md, echoed in the document).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IprocSettings {
    /// Bounds of every `q_i` (`q₁ = 1`) and `r_i` (spec §4.2: `[1e-3, 1e3]`).
    pub q_bounds: [f64; 2],
    pub r_bounds: [f64; 2],
    /// l_max (spec §4.1: 20).
    pub max_iterations: usize,
    /// µ: stop after an accepted step with `tol(Ĵ, J̄) < µ` (thesis: 1e-2).
    pub tolerance: f64,
    /// m_d, linearization substeps of the deviation model per controller interval.
    pub deviation_substeps: usize,
    /// The sets whose support functions model the deviation terms: `ellipsoid` (thesis
    /// sec. 6.3.4, `√(lᵀ D l)`, the default) or `zonotope` (reachsynth: the linear deviation
    /// zonotopes, [`DeviationModel::zonotope_supports`](super::deviation_model::DeviationModel::zonotope_supports)); both χ-scaled to the verified term
    /// at θ̄ (docs/decisions/synthesis.md §6).
    pub deviation_shape: DeviationShape,
    /// γ and η of the first iteration (Alg. 6: 1 and 1, the default; docs/decisions/synthesis.md §8).
    pub initial_gamma: f64,
    pub initial_eta: f64,
    /// `v` of (6.55)–(6.56): `v(0) = growth`, `v(model_tolerance·δ) = 1`, `v(e) = shrink` for
    /// `e ≥ model_tolerance_max·δ`, δ the predicted decrease (c̄ = 2, c̲ = 1/4, ψ = δ/10).
    pub growth: f64,
    pub shrink: f64,
    pub model_tolerance: f64,
    pub model_tolerance_max: f64,
    /// Thm. 6.1's separate errors for γ and η (one extra closed loop per iteration at
    /// `(P̂, Q̄, R̄)`); `false`: the simplification `e_Δ,γ = e_Δ,η = |J̃_Δx(ẑ) − J(ẑ)|`.
    pub separate_errors: bool,
    /// Secant (Broyden) estimates of the deviation terms' dependence on `P`, learned from the
    /// verified runs at `(P̂, Q̄, R̄)` and added to the model as `g·(P − P̄)` (zero at the
    /// anchor). The thesis' model has no `P`-dependence in the deviation part; see the module
    /// documentation. `false`: the thesis' model.
    pub deviation_secants: bool,
    /// The model's `|e(P)|` of smallest `P`-dependence are frozen at the anchor while their
    /// dependences sum to at most this share of the total, per objective set and constraint
    /// row (the model stays exact at the anchor; elsewhere it is off by at most this share of
    /// the total dependence; docs/decisions/synthesis.md §9). 0 keeps them all.
    pub model_drop_tolerance: f64,
    /// The weight poll before a stop (reachsynth; the thesis stops): when the loop would end
    /// as "converged" or "stationary", verified closed loops at `(P̄, θ̄ ± h e_i)`, one per
    /// weight coordinate and sign (clamped to the bounds), `h = poll_step` decades, in rounds
    /// of `poll_round`. The lowest probe below J̄ becomes the iterate (outcome
    /// `accepted_poll`) and the loop goes on. Only
    /// when `n_x − 1 + n_u ≤ poll_max_weights`; 0 (the default) disables the poll. The probes
    /// do not update the secants (docs/decisions/synthesis.md §10).
    pub poll_max_weights: usize,
    pub poll_step: f64,
    /// Probes per round of the poll (reachsynth): the rounds run in order and the poll ends
    /// after the first round with a probe below `J̄` (its lowest is taken); 0: one round of
    /// every probe. A fixed size, not the thread count, so the result does not depend on the
    /// machine (docs/decisions/synthesis.md §11).
    pub poll_round: usize,
    /// Alternating phases (reachsynth; the thesis stops): when the joint model stops
    /// ("converged" or "stationary"), the loop goes on with weight-only steps (`P` frozen at
    /// `P̄`, only η's box; the deviation terms on the zonotope model when its generators are
    /// within [`MAX_MODEL_GENERATORS`], else `deviation_shape`), then joint again, and so on,
    /// the secants restarted and the radii the phase ended with restored at every switch
    /// (`PhaseRadii`). Each phase ends by Alg. 6's rules; the loop ends
    /// when a phase ends without an accepted step (then the weight poll, if enabled). The
    /// ellipsoid's θ-slopes can be far off where the weight-only zonotope model still finds
    /// decreases (docs/decisions/synthesis.md §12). `false`: Alg. 6's stop.
    pub weight_phases: bool,
    /// Threads for the two closed loops of an iteration (at most 2 are used) and for the
    /// probes of a weight poll (up to one per probe); 0 = the machine's cores.
    pub threads: usize,
}

impl Default for IprocSettings {
    fn default() -> Self {
        IprocSettings {
            q_bounds: [1e-3, 1e3],
            r_bounds: [1e-3, 1e3],
            max_iterations: 20,
            tolerance: 1e-2,
            deviation_substeps: 5,
            deviation_shape: DeviationShape::Ellipsoid,
            initial_gamma: 1.0,
            initial_eta: 1.0,
            growth: 2.0,
            shrink: 0.25,
            model_tolerance: 0.1,
            model_tolerance_max: 1.0,
            separate_errors: true,
            deviation_secants: true,
            model_drop_tolerance: 1e-8,
            poll_max_weights: 0,
            poll_step: 0.25,
            poll_round: 2,
            weight_phases: true,
            threads: 0,
        }
    }
}

impl IprocSettings {
    /// Errors name the field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, m: &str| Err((f.to_string(), m.to_string()));
        for (name, b) in [("q_bounds", self.q_bounds), ("r_bounds", self.r_bounds)] {
            if !(b[0] > 0.0 && b[0] < b[1] && b[1].is_finite()) {
                return bad(name, "need 0 < lower < upper < ∞");
            }
        }
        if !(self.q_bounds[0] <= 1.0 && 1.0 <= self.q_bounds[1]) {
            return bad("q_bounds", "must contain 1 (q₁ = 1 is fixed)");
        }
        if !(self.r_bounds[0] <= 1.0 && 1.0 <= self.r_bounds[1]) {
            return bad("r_bounds", "must contain 1 (the initial guess R = I)");
        }
        if self.max_iterations == 0 || self.max_iterations > 1000 {
            return bad("max_iterations", "must be in 1..=1000");
        }
        if !(0.0..1.0).contains(&self.tolerance) {
            return bad("tolerance", "must be in [0, 1)");
        }
        if self.deviation_substeps == 0 || self.deviation_substeps > 1000 {
            return bad("deviation_substeps", "must be in 1..=1000");
        }
        if !(0.0..=1e-2).contains(&self.model_drop_tolerance) {
            return bad("model_drop_tolerance", "must be in [0, 1e-2]");
        }
        if self.threads > 256 {
            return bad("threads", "at most 256");
        }
        if self.poll_max_weights > 64 {
            return bad("poll_max_weights", "at most 64 (2 closed loops per weight)");
        }
        if self.poll_round > 128 {
            return bad("poll_round", "at most 128 probes (0: all in one round)");
        }
        if !(self.poll_step > 0.0 && self.poll_step <= 6.0) {
            return bad("poll_step", "must be in (0, 6] decades");
        }
        for (name, v) in [
            ("initial_gamma", self.initial_gamma),
            ("initial_eta", self.initial_eta),
        ] {
            if !(v > 0.0 && v <= 1.0) {
                return bad(name, "must be in (0, 1]");
            }
        }
        self.radius_rule()
            .validate()
            .map_err(|(f, m)| (f.to_string(), m))
    }

    /// The radius factor `v` as iPGSC's (same conditions of Thm. 5.1 / 6.1).
    pub(super) fn radius_rule(&self) -> TrustRegionSettings {
        TrustRegionSettings {
            growth: self.growth,
            shrink: self.shrink,
            model_tolerance: self.model_tolerance,
            model_tolerance_max: self.model_tolerance_max,
            ..TrustRegionSettings::default()
        }
    }

    /// `[log₁₀ lo, log₁₀ hi]` of weight coordinate `a` of θ = (q₂, …, q_{n_x}, r₁, …).
    pub(super) fn log_bounds(&self, a: usize, nx: usize) -> [f64; 2] {
        let b = if a < nx - 1 {
            self.q_bounds
        } else {
            self.r_bounds
        };
        b.map(f64::log10)
    }

    /// The zonotope deviation model's generators, `substeps · m_d · generators of W`, are at
    /// most [`MAX_MODEL_GENERATORS`] (its cost grows with their square).
    pub fn validate_for(
        &self,
        substeps: usize,
        w_generators: usize,
    ) -> Result<(), (String, String)> {
        let n = substeps
            .saturating_mul(self.deviation_substeps)
            .saturating_mul(w_generators);
        if self.deviation_shape == DeviationShape::Zonotope && n > MAX_MODEL_GENERATORS {
            return Err((
                "deviation_shape".into(),
                format!(
                    "the zonotope model would have {n} generators (substeps · \
                     deviation_substeps · generators of W), more than {MAX_MODEL_GENERATORS}; \
                     use \"ellipsoid\" or fewer deviation_substeps"
                ),
            ));
        }
        Ok(())
    }

    /// Threads used for the closed loops of one iteration (1 or 2).
    pub fn thread_count(&self) -> usize {
        self.poll_thread_count().min(2)
    }

    /// Threads used for the probes of a weight poll.
    pub fn poll_thread_count(&self) -> usize {
        let n = if self.threads > 0 {
            self.threads
        } else {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        };
        n.max(1)
    }
}

/// Bound on the generators of the zonotope deviation model ([`IprocSettings::validate_for`]).
pub const MAX_MODEL_GENERATORS: usize = 2000;

/// Options of iPROC.
#[derive(Debug, Clone)]
pub struct IprocOptions {
    /// Template order κ, parameterized-set and NLP settings; GSC options of the initial guess
    /// and of the closed loop (σ of the LP, reach orders, reach steps per interval).
    pub pgsc: PgscOptions,
    /// Ũ of the initial guess, X, X_f, σ of J (6.37), the reach-step cap and ε.
    pub feedback: FeedbackOptions,
    pub settings: IprocSettings,
}
