//! The generator-space controller that GSC, PGSC and iPGSC return, with its verified
//! closed-loop sets.

use crate::sets::{HPolytope, Zonotope};
use nalgebra::{DMatrix, DVector};

use crate::synth::core::closed_loop::{ClosedLoopStep, containment_margin};
use crate::synth::core::polynomial::Template;
use crate::synth::core::reference::ReferenceTrajectory;
use crate::synth::records::NlpReport;

/// The synthesized controller with its verified closed-loop sets.
#[derive(Debug, Clone)]
pub struct GeneratorSpaceResult {
    pub reference: ReferenceTrajectory,
    /// Per feedback step: the parallelotope `R̄(i) = ⟨c, G⟩` whose factors the law uses.
    pub parallelotopes: Vec<Zonotope>,
    /// Per feedback step and substep: `P^{(i,j)} = [c_u, G_u]`.
    pub parameters: Vec<Vec<DMatrix<f64>>>,
    /// Verified closed loop, in global time.
    pub time_interval_sets: Vec<(f64, f64, Zonotope)>,
    /// `R(i t_s)`, i = 1 … m_s.
    pub step_end_sets: Vec<Zonotope>,
    /// Applied input sets per feedback step and substep.
    pub input_sets: Vec<Vec<Zonotope>>,
    /// Smallest input margin over all substeps (`d_U − ρ`; negative = violated).
    pub input_margin: f64,
    /// LP objective and largest slack per feedback step.
    pub lp_objectives: Vec<f64>,
    pub lp_max_slacks: Vec<f64>,
    /// csize of the final set (5.37).
    pub csize: f64,
    /// Wall time per phase: reference trajectory, LPs, closed-loop reachability (seconds).
    pub seconds_reference: f64,
    pub seconds_lp: f64,
    pub seconds_reach: f64,
    /// Clarabel iterations per LP and NLP iterations of the reference trajectory.
    pub lp_iterations: Vec<u32>,
    /// The law's monomials and input scaling: `u = c_Ū + G_Ū P^{(i,j)} β^E` (GSC: `E = [0, I]`,
    /// `Ū = ⟨0, I⟩`, so `P = [c_u, G_u]`).
    pub template: Template,
    /// PGSC: the controller NLP of every feedback step (empty for GSC).
    pub optimizations: Vec<NlpReport>,
    pub seconds_param_reach: f64,
    pub seconds_nlp: f64,
}

impl GeneratorSpaceResult {
    /// An empty result for the law `template`.
    pub(crate) fn new(reference: ReferenceTrajectory, template: Template) -> GeneratorSpaceResult {
        GeneratorSpaceResult {
            reference,
            parallelotopes: Vec::new(),
            parameters: Vec::new(),
            time_interval_sets: Vec::new(),
            step_end_sets: Vec::new(),
            input_sets: Vec::new(),
            input_margin: f64::INFINITY,
            lp_objectives: Vec::new(),
            lp_max_slacks: Vec::new(),
            csize: f64::NAN,
            seconds_reference: 0.0,
            seconds_lp: 0.0,
            seconds_reach: 0.0,
            lp_iterations: Vec::new(),
            template,
            optimizations: Vec::new(),
            seconds_param_reach: 0.0,
            seconds_nlp: 0.0,
        }
    }

    /// Appends a verified feedback step starting at `t0` (global time); returns its end set.
    pub(crate) fn record_step(
        &mut self,
        t0: f64,
        input_set: &HPolytope,
        parallelotope: Zonotope,
        params: Vec<DMatrix<f64>>,
        cl: ClosedLoopStep,
    ) -> Zonotope {
        for (a, b, z) in cl.time_interval {
            self.time_interval_sets.push((t0 + a, t0 + b, z));
        }
        for u in &cl.inputs {
            self.input_margin = self.input_margin.min(containment_margin(u, input_set));
        }
        self.input_sets.push(cl.inputs);
        self.parallelotopes.push(parallelotope);
        self.parameters.push(params);
        self.step_end_sets.push(cl.end.clone());
        cl.end
    }

    /// The online law (spec §11.3): `β = G⁻¹(x_step − c)` for the parallelotope of feedback
    /// step `step`, then `u = c_Ū + G_Ū P^{(step, substep)} β^E`.
    pub fn control(
        &self,
        step: usize,
        substep: usize,
        x_step: &DVector<f64>,
    ) -> Result<DVector<f64>, String> {
        let par = self
            .parallelotopes
            .get(step)
            .ok_or_else(|| format!("feedback step {step} out of range"))?;
        let p = self
            .parameters
            .get(step)
            .and_then(|s| s.get(substep))
            .ok_or_else(|| format!("substep {substep} out of range"))?;
        if x_step.len() != par.dim() {
            return Err(format!("x_step needs {} entries", par.dim()));
        }
        let beta = par
            .generators()
            .clone()
            .lu()
            .solve(&(x_step - par.center()))
            .ok_or("degenerate parallelotope")?;
        Ok(self.template.law(p).eval(beta.as_slice()))
    }
}
