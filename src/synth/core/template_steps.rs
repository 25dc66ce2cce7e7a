//! What PGSC and iPGSC share around their controller NLP: the start of a run (the setup, the
//! polynomial template (5.19), the first reference trajectory (5.2)) and the start of each
//! feedback step (Alg. 2 l. 3–5, Alg. 3 l. 3–6): the parallelotope X̄(i) of the step's start
//! set, the reference recomputed from its centre, and the horizon's targets and weights.

use nalgebra::DVector;

use crate::reach::ReachError;
use crate::sets::Zonotope;
use crate::synth::core::controller_nlp::{GuessPoint, PgscOptions, gsc_guess, template_for};
use crate::synth::core::discretize::step_parallelotope;
use crate::synth::core::polynomial::Template;
use crate::synth::core::problem::{AlgorithmError, CommonOptions, ControlProblem, Setup};
use crate::synth::core::reference::ReferenceTrajectory;
use crate::synth::core::result::GeneratorSpaceResult;
use crate::synth::hooks::Hooks;

/// A run of PGSC or iPGSC before its first feedback step.
pub(crate) struct TemplateRun {
    pub setup: Setup,
    pub template: Template,
    /// Highest total degree kept in D(t, P) (`param_degree`, default 2(κ + 1)).
    pub degree: u32,
    /// The result being built, with the first reference and its time.
    pub out: GeneratorSpaceResult,
    /// The reference over the remaining horizon (recomputed at every step).
    pub reference: ReferenceTrajectory,
}

impl TemplateRun {
    /// The setup, the template of degree κ over Ū, and the reference from the centre of X(0)
    /// over the whole horizon.
    pub fn start(
        p: &ControlProblem,
        o: &PgscOptions,
        hooks: Hooks,
    ) -> Result<TemplateRun, AlgorithmError> {
        let g = &o.gsc;
        let clock = std::time::Instant::now();
        let setup = Setup::new(p, g, 0)?;
        let template = template_for(setup.nx, o.controller_order, &p.input_set)?;
        let degree = o
            .param_degree
            .unwrap_or(2 * (o.controller_order as u32 + 1));
        hooks.report("reference", 0, p.steps);
        let first_reference = setup.reference(p, g, p.initial_set.center(), setup.n_total, None)?;
        let mut out = GeneratorSpaceResult::new(first_reference.clone(), template.clone());
        out.seconds_reference = clock.elapsed().as_secs_f64();
        Ok(TemplateRun {
            setup,
            template,
            degree,
            out,
            reference: first_reference,
        })
    }

    /// The start of feedback step `i` from its start set `start` (X(0), or the previous step's
    /// end): `Cancelled` if cancelled; X̄(i); for `i > 0` the reference recomputed from the
    /// centre of X̄(i) over the remaining substeps, warm-started with the rest of the previous
    /// one (spec §5.2); the targets and weights of the `h` steps of the extended horizon.
    pub fn begin_step(
        &mut self,
        p: &ControlProblem,
        g: &CommonOptions,
        i: usize,
        start: &Zonotope,
        hooks: Hooks,
    ) -> Result<StepTargets, AlgorithmError> {
        if hooks.cancel.is_cancelled() {
            return Err(AlgorithmError::Cancelled { step: i });
        }
        let rbar = step_parallelotope(start)
            .map_err(|e| AlgorithmError::from_reach(i, ReachError::from(e)))?;
        let remaining = (p.steps - i) * p.substeps;
        if i > 0 {
            let clock = std::time::Instant::now();
            let warm = self.reference.inputs[p.substeps..].to_vec();
            self.reference = self
                .setup
                .reference(p, g, rbar.center(), remaining, Some(warm))?;
            self.out.seconds_reference += clock.elapsed().as_secs_f64();
        }
        let h = g.horizon.unwrap_or(1).min(p.steps - i).max(1);
        let weights = Setup::weights(g, h)?;
        let targets: Vec<DVector<f64>> = (1..=h)
            .map(|k| self.reference.states[k * p.substeps].clone())
            .collect();
        Ok(StepTargets {
            rbar,
            h,
            weights,
            targets,
        })
    }

    /// The GSC initial guess of step `i` (spec §5.6): the LP (5.12) over the template,
    /// reported as the phase `initial_guess`.
    pub fn gsc_guess(
        &mut self,
        p: &ControlProblem,
        g: &CommonOptions,
        i: usize,
        st: &StepTargets,
        hooks: Hooks,
    ) -> Result<Vec<f64>, AlgorithmError> {
        hooks.report("initial_guess", i, p.steps);
        gsc_guess(
            &GuessPoint {
                setup: &self.setup,
                problem: p,
                options: g,
                template: &self.template,
                rbar: &st.rbar,
                reference: &self.reference,
                targets: &st.targets,
                weights: &st.weights,
            },
            &mut self.out,
            i,
        )
    }
}

/// Feedback step `i` as it starts.
pub(crate) struct StepTargets {
    /// X̄(i), the parallelotope whose factors β the law uses.
    pub rbar: Zonotope,
    /// Feedback steps of the extended horizon from this one.
    pub h: usize,
    /// ϑ of those steps.
    pub weights: Vec<f64>,
    /// The reference's states at their ends.
    pub targets: Vec<DVector<f64>>,
}
