//! iPROC, iterative polynomial reachset optimal control (thesis sec. 6.3, Alg. 6; spec
//! feedback-synthesis §4): the feedforward parameters `P` of the template and the diagonal
//! LQR weights `(q, r)` are optimized together inside two trust regions, `γ` for `P`
//! (`P = P̄ + 2γM`, (5.45)) and `η` for the weights. Every iterate's cost `J` (6.37) comes
//! from a verified closed-loop reachable set on `[x; x_ff; u_ff]` ([`feedback_closed_loop`](crate::synth::feedback::feedback_closed_loop));
//! the local model `J̃` (6.50)–(6.52) is smooth: the feedforward part is iPGSC's anchored
//! parameterized set (5.44) of the undisturbed system, the deviation part the anchored,
//! χ-scaled ellipsoidal supports (6.43) of [`DeviationModel`](deviation_model::DeviationModel) (or, with `deviation_shape`
//! `zonotope`, the χ-scaled supports of its linear deviation zonotopes).
//!
//! Choices where the thesis is silent or where reachsynth differs (all in api/problem.md):
//! - **Weights in log space.** `q_i = 10^{θ_i}`, `r_i = 10^{θ_{n_x−1+i}}` (`q₁ = 1`), and the
//!   η-box is `|θ − θ̄| ≤ η·(log₁₀ hi − log₁₀ lo)`. This is an admissible smooth `h_Q` of
//!   (6.48); the linear box of the thesis' diagonal choice spans six decades in one step at
//!   η = 1 and cannot resolve weights below 1.
//! - **Linearization points.** The gains and the deviation model are linearized along the
//!   simulated centre trajectory of `x_ff` (β = 0, the law's input at β = 0), not along the
//!   enclosure centres of `R̃_xff`; the deviation shapes are frozen at `P̄` within an iteration
//!   (their `P`-dependence through `A(P), B(P)` is dropped: derivatives in θ only).
//! - **Secants.** Each deviation term gets `g·(P − P̄) + h·(θ − θ̄)`, `g`, `h` from Broyden's
//!   update on the verified runs (`deviation_secants`): `g` from the run at `(P̂, θ̄)`, `h` from
//!   the change between the runs at `ẑ` and `(P̂, θ̄)`; without a run at `(P̂, θ̄)`, both from
//!   the run at `ẑ` (`secants::update_joint_secants`). The dependence is in what only χ
//!   carries (the abstraction error of the feedforward spread, zonotope reductions), so it is
//!   measured rather than derived (docs/decisions/synthesis.md §16).
//! - **Weight phases** (`weight_phases`). A stop of the joint model hands over to weight-only
//!   steps (`P = P̄`, zonotope deviation model, [`Phase::Weights`](crate::synth::records::Phase::Weights)) and back, while the
//!   stopping phase accepted a step: the ellipsoid's θ-slopes can be far off (docs/decisions/synthesis.md §12) and
//!   the zonotope's joint steps fail on P-dependence no model term carries.
//! - **Constraint rows of the model.** Per `m_d`-substep and row of X, only the reach interval
//!   of `R̄` that is binding at `z̄` (largest `ρ_xff + ρ_Δx`) enters the model, with its own
//!   deviation anchor; so `J̃(z̄) = J(z̄)` holds exactly (tested).
//! - **Errors of Thm. 6.1.** `v` of (6.55) is iPGSC's piecewise-linear factor scaled by the
//!   predicted decrease (see [`crate::synth::core::trust_region`]); the second run at `(P̂, Q̄, R̄)` runs in
//!   parallel with the one at `ẑ` when two cores are available; if it is better than both `J̄`
//!   and `J(ẑ)` it is accepted instead (both are verified).
//! - `ζ = 0` only (the thesis' setting in all experiments): the input-norm term is not
//!   modelled.
//! - The initial guess is GSC's LP under `Ũ` (`input_tightening`, default 0.9 U, as ROC),
//!   mapped to the template (sec. 6.3.8), with `Q = I`, `R = I`.

pub mod deviation_model;
mod driver;
mod error;
mod evaluation;
mod model;
mod nlp;
mod secants;
pub mod settings;

pub use self::driver::{iproc, iproc_with};
pub use self::error::IprocError;
pub use self::settings::{DeviationShape, IprocOptions, IprocSettings, MAX_MODEL_GENERATORS};

#[cfg(test)]
mod tests {
    use super::driver::*;
    use super::evaluation::*;
    use super::model::*;
    use super::secants::*;
    use super::settings::*;
    use crate::optim::nlp::{NlpProblem, Triplets};
    use crate::synth::core::problem::ControlProblem;
    use crate::synth::hooks::{Cancel, no_hooks};
    use crate::synth::problem::{AlgorithmOptions, SynthesisProblem, prepare};
    use crate::synth::records::{Phase, TrustRegionStop};
    use nalgebra::{DMatrix, DVector};

    /// Two tanks with X and X_f added (so every kind of model row is present).
    fn two_tanks() -> (ControlProblem, IprocOptions) {
        let text = include_str!("../../../examples/problems/tanks2_iproc.json");
        let mut v: serde_json::Value = serde_json::from_str(text).unwrap();
        v["state_constraints"] =
            serde_json::json!({"type": "interval", "lower": [7, 7], "upper": [13, 13]});
        v["final_set"] =
            serde_json::json!({"type": "interval", "lower": [9.6, 9.6], "upper": [10.4, 10.4]});
        let sp: SynthesisProblem = serde_json::from_value(v).unwrap();
        let prepared = prepare(&sp).unwrap();
        match prepared.algorithm {
            AlgorithmOptions::Iproc(o) => (prepared.problem, *o),
            _ => unreachable!("an iPROC problem"),
        }
    }

    /// At a stop whose iterate misses X_f the reach-step budget goes ×4 up to its limit, with
    /// the initial radii and a record of each raise; at the limit, or when the problem fixes
    /// `max_reach_steps_per_substep` (limit = budget), the loop stops instead.
    #[test]
    fn a_stop_that_misses_a_constraint_raises_the_step_budget() {
        let (p, mut o) = two_tanks();
        // X_f far smaller than anything the closed loop reaches: the final margin is negative.
        let tight = crate::sets::HPolytope::from_box(
            &crate::sets::IntervalBox::from_slices(&[9.999, 9.999], &[10.001, 10.001]).unwrap(),
        );
        o.feedback.final_set = Some(tight);
        assert_eq!(o.feedback.max_reach_steps, 100);
        assert_eq!(o.feedback.max_reach_steps_limit, 1600);
        o.settings.initial_gamma = 0.5;
        o.settings.initial_eta = 0.25;
        no_hooks(|h| {
            let st = start(&p, &o, &h).unwrap();
            let mut run = Run::new(&st.ctx, &o, &h, &st.p0).unwrap();
            assert!(run.bar.margins.2.unwrap() < 0.0, "{:?}", run.bar.margins);
            run.gamma = 1e-7;
            run.eta = 1e-7;
            assert!(run.raise_step_budget(4, TrustRegionStop::Radius));
            assert_eq!(st.ctx.reach_step_budget(), 400);
            assert_eq!((run.gamma, run.eta), (0.5, 0.25));
            assert!(run.raise_step_budget(9, TrustRegionStop::Stationary));
            assert_eq!(st.ctx.reach_step_budget(), 1600);
            assert!(!run.raise_step_budget(12, TrustRegionStop::Stationary));
            assert_eq!(st.ctx.reach_step_budget(), 1600);
            let raises = &run.history.step_budget_raises;
            assert_eq!(raises.len(), 2);
            assert_eq!(
                (raises[0].iteration, raises[0].from, raises[0].to),
                (4, 100, 400)
            );
            assert_eq!(raises[0].status, TrustRegionStop::Radius);
            assert_eq!(
                (raises[1].iteration, raises[1].from, raises[1].to),
                (9, 400, 1600)
            );
            assert_eq!(raises[1].cost, run.bar.cost);
        });
        // A fixed budget is never raised.
        o.feedback.max_reach_steps_limit = o.feedback.max_reach_steps;
        no_hooks(|h| {
            let st = start(&p, &o, &h).unwrap();
            let mut run = Run::new(&st.ctx, &o, &h, &st.p0).unwrap();
            assert!(!run.raise_step_budget(1, TrustRegionStop::Stationary));
            assert_eq!(st.ctx.reach_step_budget(), 100);
            assert!(run.history.step_budget_raises.is_empty());
        });
    }

    /// The weight poll runs the clamped `θ̄ ± h e_i` at `P̄` (steps clamped below h/8 left
    /// out), each probe's J is the verified cost at its weights, the best is the lowest probe
    /// below J̄, and none of it depends on the thread count.
    #[test]
    fn weight_poll_probes_the_clamped_neighbours() {
        let (p, mut o) = two_tanks();
        o.settings.poll_step = 0.5;
        o.settings.poll_round = 0;
        let st = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let ctx = &st.ctx;
        let cancel = Cancel::new();
        // Slow gains (small q₂, large r₁). q₂ 0.04 decades above its lower bound: −h is
        // clamped to 0.04 < h/8, left out; r₁ 0.2 below its upper bound: +h is clamped to +0.2,
        // kept.
        let theta0 = vec![
            o.settings.q_bounds[0].log10() + 0.04,
            o.settings.r_bounds[1].log10() - 0.2,
        ];
        let bar = ctx.evaluate(&st.p0, &theta0, &cancel).unwrap();
        let one = ctx.weight_poll(&bar, 1, &cancel);
        let two = ctx.weight_poll(&bar, 2, &cancel);
        let expected = [
            vec![theta0[0] + 0.5, theta0[1]],
            vec![theta0[0], theta0[1] + 0.2],
            vec![theta0[0], theta0[1] - 0.5],
        ];
        assert_eq!(one.probes.len(), 3);
        for ((theta, cost), want) in one.probes.iter().zip(&expected) {
            for (a, b) in theta.iter().zip(want) {
                assert!((a - b).abs() < 1e-12, "{theta:?} vs {want:?}");
            }
            let direct = ctx.evaluate(&bar.p, theta, &cancel).ok().map(|e| e.cost);
            assert_eq!(*cost, direct);
        }
        assert_eq!(one.probes, two.probes);
        let lowest = one
            .probes
            .iter()
            .filter_map(|(_, c)| *c)
            .fold(f64::INFINITY, f64::min);
        match (&one.best, &two.best) {
            (Some(a), Some(b)) => {
                assert_eq!(a.cost, lowest);
                assert!(a.cost < bar.cost);
                assert_eq!((&a.theta, a.cost), (&b.theta, b.cost));
            }
            (None, None) => assert!(lowest >= bar.cost),
            _ => panic!("the thread count changed the poll"),
        }
    }

    /// In rounds of one probe the poll is the full poll up to its first probe below J̄, which
    /// it takes, the same on one and two threads.
    #[test]
    fn weight_poll_in_rounds_stops_at_the_first_round_below_the_cost() {
        let (p, mut o) = two_tanks();
        o.settings.poll_step = 0.5;
        o.settings.poll_round = 0;
        let mut o_rounds = o.clone();
        o_rounds.settings.poll_round = 1;
        let full_start = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let round_start = no_hooks(|h| start(&p, &o_rounds, &h)).unwrap();
        let cancel = Cancel::new();
        // At q₂ = r₁ = 10 the full poll's probes are: over the step cap, J 0.18, J 0.25, over
        // the cap (J̄ 0.15). With J̄ raised to 0.2 the first probe below it is the second.
        let theta0 = vec![1.0, 1.0];
        let mut bar = full_start
            .ctx
            .evaluate(&full_start.p0, &theta0, &cancel)
            .unwrap();
        bar.cost = 0.2;
        let full = full_start.ctx.weight_poll(&bar, 1, &cancel);
        let one = round_start.ctx.weight_poll(&bar, 1, &cancel);
        let two = round_start.ctx.weight_poll(&bar, 2, &cancel);
        assert_eq!(one.probes, two.probes);
        let first_below = full
            .probes
            .iter()
            .position(|(_, c)| c.is_some_and(|c| c < bar.cost));
        assert_eq!(first_below, Some(1), "{:?}", full.probes);
        // Rounds of one: the failed probe, then the second, taken.
        assert_eq!(one.probes, full.probes[..2]);
        let (a, b) = (one.best.unwrap(), two.best.unwrap());
        assert_eq!(Some(a.cost), full.probes[1].1);
        assert_eq!((&a.theta, a.cost), (&b.theta, b.cost));
        // The full poll takes the lowest below J̄ of all.
        assert_eq!(full.best.unwrap().cost, full.probes[1].1.unwrap());
    }

    /// Each phase resumes with the radii it ended with; the first weight phase starts from the
    /// joint phase's; the weight phase's γ is the joint phase's.
    #[test]
    fn phases_resume_with_their_own_radii() {
        let mut radii = PhaseRadii::default();
        // (phase left, its radii at the switch, the phase entered and its radii).
        let switches = [
            // First hand-over: nothing saved for the weight phase, the radii stay.
            (Phase::Joint, (0.3, 0.1), Phase::Weights, (0.3, 0.1)),
            // The weight phase grew η to 0.4 (γ kept): the joint phase's own radii.
            (Phase::Weights, (0.3, 0.4), Phase::Joint, (0.3, 0.1)),
            // Rejections in the joint phase shrank both; the weight phase resumes at η = 0.4.
            (Phase::Joint, (0.005, 0.001), Phase::Weights, (0.005, 0.4)),
            // And the joint phase at its shrunken radii.
            (Phase::Weights, (0.005, 0.2), Phase::Joint, (0.005, 0.001)),
        ];
        for (left, (mut gamma, mut eta), entered, resumed) in switches {
            assert_eq!(radii.switch(left, &mut gamma, &mut eta), entered);
            assert_eq!((gamma, eta), resumed, "entering {entered:?}");
        }
    }

    /// Thm. 6.1's update: a failed run halves both radii; exact errors grow them by c̄ (up to
    /// 1); errors from ψ̄ on shrink by c̲; the two radii follow their own errors.
    #[test]
    fn radius_update() {
        let rule = IprocSettings::default().radius_rule();
        assert_eq!(
            next_radii(&rule, Phase::Joint, 0.5, 0.25, None),
            (0.25, 0.125)
        );
        assert_eq!(
            next_radii(&rule, Phase::Joint, 0.5, 0.25, Some((0.0, 0.0, 1.0))),
            (1.0, 0.5)
        );
        assert_eq!(
            next_radii(&rule, Phase::Joint, 0.3, 0.8, Some((0.0, 0.0, 1.0))),
            (0.6, 1.0)
        );
        let (g, e) = next_radii(&rule, Phase::Joint, 0.5, 0.5, Some((1.0, 0.05, 1.0)));
        assert_eq!(g, 0.5 * 0.25);
        // v(ψ/2) = (c̄ + 1)/2 with ψ = 0.1·scale.
        assert!((e - 0.5 * 1.5).abs() < 1e-15);
        let (g, _) = next_radii(
            &rule,
            Phase::Joint,
            0.5,
            0.5,
            Some((f64::INFINITY, 0.0, 1.0)),
        );
        assert_eq!(g, 0.125);
    }

    /// Broyden's update makes the model's deviation terms exact at the measured run
    /// (`ρ̃(P̂, θ̄) = ρ(P̂, θ̄)` on verified sets) and leaves them unchanged across `ΔP`; the
    /// θ-update makes the model's change from θ̄ to θ̂ the verified one.
    #[test]
    fn secants_reproduce_the_measured_run_and_nothing_across_it() {
        let (p, o) = two_tanks();
        let st = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let ctx = &st.ctx;
        let theta = vec![0.1, 0.2];
        let cancel = Cancel::new();
        let bar = ctx.evaluate(&st.p0, &theta, &cancel).unwrap();
        let gamma = 0.25;
        let plain = ctx
            .build_model(&bar, gamma, 0.5, &Secants::default(), Phase::Joint)
            .unwrap();
        let np = bar.p.len();
        // A step of the feedforward parameters only (θ̄ kept), as the second run of Alg. 6.
        let mut rng = crate::rng::SplitMix64::new(11);
        let (run, m) = random_step_run(ctx, &bar, &plain, &mut rng, &theta);
        let mut secants = Secants::default();
        let at_run = ctx.term_actuals(&plain.nlp, &run.parts);
        update_secants(&mut secants, &plain.nlp, &bar.p, (&run.p, &at_run), &theta).unwrap();
        let learned = ctx
            .build_model(&bar, gamma, 0.5, &secants, Phase::Joint)
            .unwrap();
        let before = plain.nlp.terms_at(&m, &theta).unwrap().values;
        let after = learned.nlp.terms_at(&m, &theta).unwrap().values;
        let mut moved = 0;
        for (t, term) in learned.nlp.rows.terms.iter().enumerate() {
            let actual = ctx.term_actual(term.key, &term.dir, &run.parts).unwrap();
            assert!(
                (after[t] - actual).abs() <= 1e-9 * (1.0 + actual.abs()),
                "{:?}: model {} after the update, verified {actual}",
                term.key,
                after[t]
            );
            if (before[t] - actual).abs() > 1e-6 * (1.0 + actual.abs()) {
                moved += 1;
            }
        }
        // The run's deviation sets differ from z̄'s, so the plain model missed some of them.
        assert!(moved > 0);
        // Across ΔP the secant adds nothing.
        let dm = DVector::from_column_slice(&m);
        let mut across = DVector::from_fn(np, |_, _| rng.uniform_in(-0.3, 0.3));
        across -= &dm * (across.dot(&dm) / dm.norm_squared());
        let a: Vec<f64> = across.iter().cloned().collect();
        let before = plain.nlp.terms_at(&a, &theta).unwrap().values;
        let after = learned.nlp.terms_at(&a, &theta).unwrap().values;
        for (x, y) in before.iter().zip(&after) {
            assert!((x - y).abs() <= 1e-9 * (1.0 + x.abs()));
        }
        // The model still equals J at the anchor.
        let j0 = learned.nlp.penalized(&vec![0.0; np], &theta);
        assert!((j0 - bar.cost).abs() <= 1e-9 * bar.cost.abs().max(1.0));

        // θ: from the pair (P̂, θ̂), (P̂, θ̄) the model's change in θ at P̂ becomes the
        // verified one.
        let theta_hat = vec![-0.2, 0.5];
        let hat = ctx.evaluate(&run.p, &theta_hat, &cancel).unwrap();
        let at_hat = ctx.term_actuals(&learned.nlp, &hat.parts);
        update_theta_secants(
            &mut secants,
            &learned.nlp,
            (&at_hat, &theta_hat),
            (&at_run, &theta),
        )
        .unwrap();
        let both = ctx
            .build_model(&bar, gamma, 0.5, &secants, Phase::Joint)
            .unwrap();
        let at_hat = both.nlp.terms_at(&m, &theta_hat).unwrap().values;
        let at_bar = both.nlp.terms_at(&m, &theta).unwrap().values;
        let plain_change: Vec<f64> = {
            let a = plain.nlp.terms_at(&m, &theta_hat).unwrap().values;
            let b = plain.nlp.terms_at(&m, &theta).unwrap().values;
            a.iter().zip(&b).map(|(a, b)| a - b).collect()
        };
        let mut corrected = 0;
        for (t, term) in both.nlp.rows.terms.iter().enumerate() {
            let a = ctx.term_actual(term.key, &term.dir, &hat.parts).unwrap();
            let b = ctx.term_actual(term.key, &term.dir, &run.parts).unwrap();
            let model_change = at_hat[t] - at_bar[t];
            assert!(
                (model_change - (a - b)).abs() <= 1e-9 * (1.0 + (a - b).abs()),
                "{:?}: model change {model_change}, verified {}",
                term.key,
                a - b
            );
            if (plain_change[t] - (a - b)).abs() > 1e-6 * (1.0 + (a - b).abs()) {
                corrected += 1;
            }
        }
        assert!(
            corrected > 0,
            "the ellipsoids alone already matched every term"
        );
        // Both secants vanish at the anchor.
        let j0 = both.nlp.penalized(&vec![0.0; np], &theta);
        assert!((j0 - bar.cost).abs() <= 1e-9 * bar.cost.abs().max(1.0));
    }

    /// The verified run at a random feedforward step `|m_i| ≤ 0.05` of `plain` with weights
    /// `theta`, and the step as taken (`P` is clamped to [−1, 1]).
    fn random_step_run(
        ctx: &Context,
        bar: &Evaluation,
        plain: &LocalModel,
        rng: &mut crate::rng::SplitMix64,
        theta: &[f64],
    ) -> (Evaluation, Vec<f64>) {
        let m: Vec<f64> = (0..bar.p.len())
            .map(|_| rng.uniform_in(-0.05, 0.05))
            .collect();
        let run = ctx
            .evaluate(&plain.parameters(&m), theta, &Cancel::new())
            .unwrap();
        let taken = run
            .p
            .iter()
            .zip(&bar.p)
            .map(|(p, pb)| (p - pb) / plain.scale)
            .collect();
        (run, taken)
    }

    /// The joint update from one run at `(P̂, θ̂)` makes the model exact there, adds nothing
    /// across `(ΔP, Δθ)` nor at the anchor, and splits the correction by the step's parts.
    #[test]
    fn joint_secants_reproduce_the_run_and_nothing_across_it() {
        let (p, o) = two_tanks();
        let st = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let ctx = &st.ctx;
        let theta = vec![0.1, 0.2];
        let cancel = Cancel::new();
        let bar = ctx.evaluate(&st.p0, &theta, &cancel).unwrap();
        let (gamma, eta) = (0.25, 0.5);
        let plain = ctx
            .build_model(&bar, gamma, eta, &Secants::default(), Phase::Joint)
            .unwrap();
        let np = bar.p.len();
        let mut rng = crate::rng::SplitMix64::new(13);
        let theta_hat = vec![-0.1, 0.45];
        let (run, m) = random_step_run(ctx, &bar, &plain, &mut rng, &theta_hat);
        let mut secants = Secants::default();
        let at_run = ctx.term_actuals(&plain.nlp, &run.parts);
        update_joint_secants(
            &mut secants,
            &plain.nlp,
            (&bar.p, &theta),
            (&run.p, &theta_hat, &at_run),
        )
        .unwrap();
        let learned = ctx
            .build_model(&bar, gamma, eta, &secants, Phase::Joint)
            .unwrap();
        let before = plain.nlp.terms_at(&m, &theta_hat).unwrap().values;
        let after = learned.nlp.terms_at(&m, &theta_hat).unwrap().values;
        let dp = DVector::from_iterator(np, run.p.iter().zip(&bar.p).map(|(a, b)| a - b));
        let dt = DVector::from_iterator(2, theta_hat.iter().zip(&theta).map(|(a, b)| a - b));
        let mut moved = 0;
        for (t, term) in learned.nlp.rows.terms.iter().enumerate() {
            let actual = ctx.term_actual(term.key, &term.dir, &run.parts).unwrap();
            assert!(
                (after[t] - actual).abs() <= 1e-9 * (1.0 + actual.abs()),
                "{:?}: model {} after the update, verified {actual}",
                term.key,
                after[t]
            );
            if (before[t] - actual).abs() > 1e-6 * (1.0 + actual.abs()) {
                moved += 1;
                // The split: g_P ∥ ΔP, g_θ ∥ Δθ, with the same factor.
                let (gp, gt) = (&secants.p[&term.key], &secants.theta[&term.key]);
                let c = gt.dot(&dt) / dt.norm_squared();
                assert!((gp - &dp * c).amax() <= 1e-12 * (1.0 + gp.amax()));
                assert!((gt - &dt * c).amax() <= 1e-12 * (1.0 + gt.amax()));
            }
        }
        assert!(moved > 0);
        // Across the step (P moved across ΔP, θ across Δθ) nothing is added.
        let dm = DVector::from_column_slice(&m);
        let mut across = DVector::from_fn(np, |_, _| rng.uniform_in(-0.3, 0.3));
        across -= &dm * (across.dot(&dm) / dm.norm_squared());
        let a: Vec<f64> = across.iter().cloned().collect();
        let theta_across = vec![theta[0] + 0.05 * dt[1], theta[1] - 0.05 * dt[0]];
        let before = plain.nlp.terms_at(&a, &theta_across).unwrap().values;
        let after = learned.nlp.terms_at(&a, &theta_across).unwrap().values;
        for (x, y) in before.iter().zip(&after) {
            assert!((x - y).abs() <= 1e-9 * (1.0 + x.abs()));
        }
        let j0 = learned.nlp.penalized(&vec![0.0; np], &theta);
        assert!((j0 - bar.cost).abs() <= 1e-9 * bar.cost.abs().max(1.0));
    }

    fn dense(t: &Triplets, rows: usize, cols: usize) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(rows, cols);
        for &(i, j, v) in t {
            m[(i, j)] += v;
        }
        m
    }

    /// `J̃(z̄) = J(z̄)` (the model is anchored on the verified sets, sec. 6.3.4), and the
    /// model's constraint Jacobian — the CARE gain derivatives, the shape recursion and the
    /// chain rule into log-weights — and its θ-Hessian agree with central differences.
    #[test]
    fn model_equals_cost_at_the_anchor_and_derivatives_match_differences() {
        check_model(DeviationShape::Ellipsoid);
    }

    /// The same with the zonotope deviation model.
    #[test]
    fn zonotope_model_equals_cost_at_the_anchor_and_derivatives_match_differences() {
        check_model(DeviationShape::Zonotope);
    }

    /// The weight phase's model: `M` is fixed at 0 by its bounds, the deviation terms are the
    /// zonotope's (the example's shape is the ellipsoid), it is still exact at the anchor,
    /// and its minimizer keeps `P̄` and moves only the weights.
    #[test]
    fn weight_phase_model_freezes_p_on_the_zonotope_model() {
        let (p, o) = two_tanks();
        assert_eq!(o.settings.deviation_shape, DeviationShape::Ellipsoid);
        let st = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let ctx = &st.ctx;
        let bar = ctx.evaluate(&st.p0, &[0.1, 0.2], &Cancel::new()).unwrap();
        let joint = ctx
            .build_model(&bar, 0.5, 0.5, &Secants::default(), Phase::Joint)
            .unwrap();
        let model = ctx
            .build_model(&bar, 0.5, 0.5, &Secants::default(), Phase::Weights)
            .unwrap();
        assert_eq!(joint.nlp.shape, DeviationShape::Ellipsoid);
        assert_eq!(model.nlp.shape, DeviationShape::Zonotope);
        let np = model.p_bar.len();
        let (lo, hi) = model.nlp.bounds();
        let (jlo, jhi) = joint.nlp.bounds();
        assert!((0..np).all(|k| lo[k] == 0.0 && hi[k] == 0.0));
        assert!((0..np).any(|k| jlo[k] < 0.0 || jhi[k] > 0.0));
        // The η-box is the same in both phases.
        let nb = model.nlp.nb();
        let th = model.nlp.n_theta();
        assert_eq!(lo[nb..nb + th], jlo[nb..nb + th]);
        assert_eq!(hi[nb..nb + th], jhi[nb..nb + th]);
        let j0 = model.nlp.penalized(&vec![0.0; np], &bar.theta);
        assert!((j0 - bar.cost).abs() <= 1e-9 * bar.cost.abs().max(1.0));
        let min = minimize(&model, &o.pgsc.nlp, &Cancel::new()).unwrap();
        assert!(min.m.iter().all(|&m| m == 0.0));
        assert_eq!(model.parameters(&min.m), bar.p);
        assert!(min.value <= j0);
    }

    fn check_model(shape: DeviationShape) {
        let (p, mut o) = two_tanks();
        o.settings.deviation_shape = shape;
        let st = no_hooks(|h| start(&p, &o, &h)).unwrap();
        let ctx = &st.ctx;
        let theta0 = vec![0.1, 0.2];
        let bar = ctx.evaluate(&st.p0, &theta0, &Cancel::new()).unwrap();
        // Secants on every term, so their M-columns are checked too.
        let plain = ctx
            .build_model(&bar, 0.5, 0.5, &Secants::default(), Phase::Joint)
            .unwrap();
        let np = plain.p_bar.len();
        let nth = bar.theta.len();
        let mut rng = crate::rng::SplitMix64::new(5);
        let mut secants = Secants::default();
        for t in &plain.nlp.rows.terms {
            let g = DVector::from_fn(np, |_, _| rng.uniform_in(-0.5, 0.5));
            let h = DVector::from_fn(nth, |_, _| rng.uniform_in(-0.5, 0.5));
            secants.p.insert(t.key, g);
            secants.theta.insert(t.key, h);
        }
        let model = ctx
            .build_model(&bar, 0.5, 0.5, &secants, Phase::Joint)
            .unwrap();
        let nlp = &model.nlp;
        let rows = &nlp.rows;
        assert!(!rows.input.is_empty() && !rows.state.is_empty() && !rows.final_rows.is_empty());
        let j0 = nlp.penalized(&vec![0.0; np], &bar.theta);
        assert!(
            (j0 - bar.cost).abs() <= 1e-9 * bar.cost.abs().max(1.0),
            "J̃(z̄) = {j0}, J(z̄) = {}",
            bar.cost
        );
        // The model with verified feedforward sets at z̄ itself is J up to the time grid of
        // the X rows (per m_d-substep the largest feedforward support plus the anchor).
        let j_dx = model
            .cost_with_verified_feedforward(ctx, &bar.parts, &vec![0.0; np], &bar.theta)
            .unwrap();
        assert!(j_dx >= bar.cost - 1e-9 * bar.cost.abs().max(1.0));

        // A point inside the bounds, away from z̄.
        let (lo, hi) = nlp.bounds();
        let n = nlp.num_vars();
        let nb = nlp.nb();
        let z: Vec<f64> = (0..n)
            .map(|k| {
                let (a, b) = (lo[k].max(-1.0), hi[k].min(1.0));
                if k >= nb && k < nb + nlp.n_theta() {
                    a + (b - a) * rng.uniform_in(0.3, 0.7)
                } else {
                    a + (b - a) * rng.uniform_in(0.0, 1.0)
                }
            })
            .collect();
        let m = nlp.num_ineq();
        let (jg, _) = nlp.jacobians(&z).unwrap();
        let analytic = dense(&jg, m, n);
        let h = 1e-6;
        for k in 0..n {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[k] += h;
            zm[k] -= h;
            let (gp, _) = nlp.constraints(&zp).unwrap();
            let (gm, _) = nlp.constraints(&zm).unwrap();
            for i in 0..m {
                let fd = (gp[i] - gm[i]) / (2.0 * h);
                let a = analytic[(i, k)];
                assert!(
                    (fd - a).abs() <= 1e-5 * (1.0 + a.abs()),
                    "∂g_{i}/∂z_{k}: analytic {a}, differences {fd}"
                );
            }
        }
        let g = nlp.gradient(&z).unwrap();
        for k in 0..n {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[k] += h;
            zm[k] -= h;
            let fd = (nlp.objective(&zp).unwrap() - nlp.objective(&zm).unwrap()) / (2.0 * h);
            assert!((fd - g[k]).abs() <= 1e-6 * (1.0 + g[k].abs()));
        }
        // The secant parts are linear: 2γ g·M + h·(θ − θ̄).
        let m_point = &z[..np];
        let theta_point = &z[nb..nb + nlp.n_theta()];
        let with = nlp.terms_at(m_point, theta_point).unwrap();
        let without = plain.nlp.terms_at(m_point, theta_point).unwrap();
        let d_theta =
            DVector::from_iterator(nth, theta_point.iter().zip(&bar.theta).map(|(a, b)| a - b));
        for (t, term) in rows.terms.iter().enumerate() {
            let expected = secants.p[&term.key].dot(&DVector::from_column_slice(m_point))
                * model.scale
                + secants.theta[&term.key].dot(&d_theta);
            let got = with.values[t] - without.values[t];
            assert!((got - expected).abs() <= 1e-12 * (1.0 + expected.abs()));
        }
        // The θ-block of the Lagrangian Hessian against differences of λᵀ∇g.
        let lambda: Vec<f64> = (0..m).map(|_| rng.uniform_in(0.0, 1.0)).collect();
        let hess = dense(&nlp.hessian(&z, 1.0, &lambda, &[]).unwrap().unwrap(), n, n);
        let grad_l = |z: &[f64]| -> Vec<f64> {
            let (j, _) = nlp.jacobians(z).unwrap();
            let mut out = vec![0.0; n];
            for (i, k, v) in j {
                out[k] += lambda[i] * v;
            }
            out
        };
        let hh = 1e-5;
        for a in nb..nb + nlp.n_theta() {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[a] += hh;
            zm[a] -= hh;
            let (gp, gm) = (grad_l(&zp), grad_l(&zm));
            for b in nb..nb + nlp.n_theta() {
                let fd = (gp[b] - gm[b]) / (2.0 * hh);
                let an = if a <= b { hess[(a, b)] } else { hess[(b, a)] };
                assert!(
                    (fd - an).abs() <= 1e-4 * (1.0 + an.abs()),
                    "H[{a},{b}]: {an} vs {fd}"
                );
            }
        }
    }
}
