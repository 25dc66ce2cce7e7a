//! One feedback step of a sampled closed loop, as `verify` runs it: the law's inputs at the
//! substeps' midpoints held piecewise constant, a random disturbance from W (3 switches, 70% of
//! the pieces at vertices), integrated with the default (accurate) integrator.

use reachsynth::dynamics::{
    IntegratorSettings, Model, PiecewiseConstant, Trajectory, random_piecewise_constant, simulate,
};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::Set;
use reachsynth::synth::problem::ControllerData;

/// The trajectory over `[t0, t0 + step_duration]` from `x`, the input on substep `j` being
/// `input(t0 + (j + ½)·substep_duration)`.
pub fn feedback_step(
    model: &dyn Model,
    controller: &ControllerData,
    disturbance: &Set,
    x: &[f64],
    t0: f64,
    mut input: impl FnMut(f64) -> Vec<f64>,
    rng: &mut SplitMix64,
) -> Trajectory {
    let c = controller;
    let t1 = t0 + c.step_duration;
    let values: Vec<Vec<f64>> = (0..c.substeps)
        .map(|j| input(t0 + (j as f64 + 0.5) * c.substep_duration))
        .collect();
    let signal = PiecewiseConstant {
        times: (0..c.substeps)
            .map(|j| t0 + j as f64 * c.substep_duration)
            .collect(),
        values,
    };
    let w = random_piecewise_constant(disturbance, t0, t1, 3, 0.7, rng).unwrap();
    simulate(
        model,
        x,
        &signal,
        &w,
        t0,
        t1,
        &IntegratorSettings::default(),
    )
    .unwrap()
}
