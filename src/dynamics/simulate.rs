//! Accurate simulation for verification: adaptive Dormand–Prince 5(4) with the DOPRI5
//! continuous extension (dense output of order 4), restarted at every switching instant of
//! piecewise-constant inputs and disturbances so that no step straddles a discontinuity.
//!
//! Tolerances: a step is accepted when the weighted RMS of the embedded error estimate,
//! `‖err_i / (atol + rtol·max(|x_i|, |x_i'|))‖_rms ≤ 1`. Defaults `rtol = 1e-10`,
//! `atol = 1e-12`; the global error then typically stays within ~1e-9 relative on the
//! benchmark horizons (tested against matrix-exponential solutions).

use serde::{Deserialize, Serialize};

use super::model::{EvalError, Model};

/// Integrator settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IntegratorSettings {
    pub rtol: f64,
    pub atol: f64,
    /// Most accepted plus rejected steps over the whole horizon.
    pub max_steps: usize,
    /// Largest step (0 = unlimited).
    pub max_step: f64,
}

impl Default for IntegratorSettings {
    fn default() -> Self {
        IntegratorSettings {
            rtol: 1e-10,
            atol: 1e-12,
            max_steps: 2_000_000,
            max_step: 0.0,
        }
    }
}

/// Simulation failures.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("{0}")]
    Invalid(String),
    #[error("evaluation failed at t = {t}: {source}")]
    Eval { t: f64, source: EvalError },
    #[error("step size underflow at t = {t} (stiff or singular dynamics?)")]
    StepUnderflow { t: f64 },
    #[error("more than {0} integration steps")]
    TooManySteps(usize),
}

/// A piecewise-constant signal: `values[k]` on `[times[k], times[k+1])`, the last value
/// until the end. `times` is strictly increasing and starts at the simulation start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PiecewiseConstant {
    pub times: Vec<f64>,
    pub values: Vec<Vec<f64>>,
}

impl PiecewiseConstant {
    /// A constant signal from `t0` on.
    pub fn constant(t0: f64, value: Vec<f64>) -> Self {
        PiecewiseConstant {
            times: vec![t0],
            values: vec![value],
        }
    }

    /// Checks lengths, monotone finite times, finite values of dimension `dim`.
    pub fn validate(&self, what: &str, dim: usize) -> Result<(), SimError> {
        let bad = |m: String| Err(SimError::Invalid(format!("{what}: {m}")));
        if self.times.is_empty() || self.times.len() != self.values.len() {
            return bad(format!(
                "{} times for {} values (need one time per value, ≥ 1)",
                self.times.len(),
                self.values.len()
            ));
        }
        if self.times.iter().any(|t| !t.is_finite()) || self.times.windows(2).any(|w| w[1] <= w[0])
        {
            return bad("times must be finite and strictly increasing".into());
        }
        for (k, v) in self.values.iter().enumerate() {
            if v.len() != dim {
                return bad(format!(
                    "values[{k}] has {} entries, expected {dim}",
                    v.len()
                ));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return bad(format!("values[{k}] is not finite"));
            }
        }
        Ok(())
    }

    /// Value at `t` (right-continuous).
    pub fn at(&self, t: f64) -> &[f64] {
        let k = self.times.partition_point(|&s| s <= t).saturating_sub(1);
        &self.values[k]
    }
}

/// An input law `u(t, x)` with the instants where it may jump.
pub trait InputLaw {
    fn dim(&self) -> usize;
    fn input(&self, t: f64, x: &[f64], out: &mut [f64]);
    /// Instants in the horizon where the law is discontinuous in time.
    fn breakpoints(&self) -> Vec<f64>;
}

impl InputLaw for PiecewiseConstant {
    fn dim(&self) -> usize {
        self.values.first().map_or(0, |v| v.len())
    }
    fn input(&self, t: f64, _x: &[f64], out: &mut [f64]) {
        out.copy_from_slice(self.at(t));
    }
    fn breakpoints(&self) -> Vec<f64> {
        self.times.clone()
    }
}

/// One accepted step with its dense-output coefficients.
#[derive(Debug, Clone)]
struct Segment {
    t0: f64,
    h: f64,
    /// DOPRI5 continuous extension: y(t0 + θh) = r1 + θ(r2 + (1−θ)(r3 + θ(r4 + (1−θ) r5))).
    r: [Vec<f64>; 5],
}

/// A simulated trajectory: the accepted step points and dense output in between.
#[derive(Debug, Clone)]
pub struct Trajectory {
    pub t: Vec<f64>,
    pub x: Vec<Vec<f64>>,
    segments: Vec<Segment>,
    pub rejected_steps: usize,
}

impl Trajectory {
    pub fn final_state(&self) -> &[f64] {
        self.x.last().expect("a trajectory has its initial point")
    }

    /// State at any `t` within the horizon (dense output, order 4). Clamped to the horizon.
    pub fn at(&self, t: f64) -> Vec<f64> {
        if self.segments.is_empty() || t <= self.t[0] {
            return self.x[0].clone();
        }
        let k = self
            .segments
            .partition_point(|s| s.t0 + s.h < t)
            .min(self.segments.len() - 1);
        let s = &self.segments[k];
        let th = ((t - s.t0) / s.h).clamp(0.0, 1.0);
        let th1 = 1.0 - th;
        (0..s.r[0].len())
            .map(|i| {
                s.r[0][i]
                    + th * (s.r[1][i] + th1 * (s.r[2][i] + th * (s.r[3][i] + th1 * s.r[4][i])))
            })
            .collect()
    }

    /// States at the given times.
    pub fn sample(&self, times: &[f64]) -> Vec<Vec<f64>> {
        times.iter().map(|&t| self.at(t)).collect()
    }
}

// Dormand–Prince 5(4) tableau.
const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];
const D: [f64; 7] = [
    -12715105075.0 / 11282082432.0,
    0.0,
    87487479700.0 / 32700410799.0,
    -10690763975.0 / 1880347072.0,
    701980252875.0 / 199316789632.0,
    -1453857185.0 / 822651844.0,
    69997945.0 / 29380423.0,
];

/// Simulates `ẋ = f(x, u(t, x), w(t))` from `x0` at `t0` to `t_final`.
pub fn simulate(
    model: &dyn Model,
    x0: &[f64],
    input: &dyn InputLaw,
    disturbance: &PiecewiseConstant,
    t0: f64,
    t_final: f64,
    settings: &IntegratorSettings,
) -> Result<Trajectory, SimError> {
    let d = model.dims();
    if x0.len() != d.states {
        return Err(SimError::Invalid(format!(
            "x0 has {} entries, the model has {} states",
            x0.len(),
            d.states
        )));
    }
    if x0.iter().any(|v| !v.is_finite()) {
        return Err(SimError::Invalid("x0 is not finite".into()));
    }
    if input.dim() != d.inputs {
        return Err(SimError::Invalid(format!(
            "input has {} entries, the model has {} inputs",
            input.dim(),
            d.inputs
        )));
    }
    disturbance.validate("disturbance", d.disturbances)?;
    if !(t0.is_finite() && t_final.is_finite() && t_final >= t0) {
        return Err(SimError::Invalid(format!(
            "need finite t0 ≤ t_final, got [{t0}, {t_final}]"
        )));
    }
    if !(settings.rtol > 0.0 && settings.atol > 0.0) {
        return Err(SimError::Invalid("rtol and atol must be positive".into()));
    }
    // Segment boundaries: every switching instant inside (t0, t_final).
    let mut cuts: Vec<f64> = input
        .breakpoints()
        .into_iter()
        .chain(disturbance.times.iter().cloned())
        .filter(|&t| t > t0 && t < t_final)
        .collect();
    cuts.sort_by(f64::total_cmp);
    cuts.dedup();
    cuts.push(t_final);

    let n = d.states;
    let mut traj = Trajectory {
        t: vec![t0],
        x: vec![x0.to_vec()],
        segments: Vec::new(),
        rejected_steps: 0,
    };
    let mut x = x0.to_vec();
    let mut t = t0;
    let mut u = vec![0.0; d.inputs];
    let mut k: Vec<Vec<f64>> = vec![vec![0.0; n]; 7];
    let mut xs = vec![0.0; n];
    let mut x_new = vec![0.0; n];
    let mut steps = 0usize;
    let mut h = 0.0;
    for &t_end in &cuts {
        if t_end <= t {
            continue;
        }
        // Input and disturbance are constant in time on (t, t_end) except through x.
        let w = disturbance.at(t).to_vec();
        // Stages at the segment end use the left limit of the law (its value on this segment).
        let t_left = t_end.next_down();
        let rhs = |tt: f64, xx: &[f64], out: &mut [f64], u: &mut [f64]| -> Result<(), SimError> {
            input.input(tt.min(t_left), xx, u);
            model
                .f(xx, u, &w, out)
                .map_err(|source| SimError::Eval { t: tt, source })
        };
        rhs(t, &x, &mut k[0], &mut u)?;
        if h <= 0.0 || h > t_end - t {
            h = initial_step(&x, &k[0], t_end - t, settings);
        }
        while t < t_end {
            steps += 1;
            if steps > settings.max_steps {
                return Err(SimError::TooManySteps(settings.max_steps));
            }
            let last = t + h >= t_end - 1e-12 * (t_end - t0).abs().max(1.0);
            let hh = if last { t_end - t } else { h };
            let mut stage_error = None;
            for s in 1..7 {
                for i in 0..n {
                    let mut acc = x[i];
                    for (j, kj) in k.iter().enumerate().take(s) {
                        acc += hh * A[s][j] * kj[i];
                    }
                    xs[i] = acc;
                }
                if let Err(e) = rhs(t + C[s] * hh, &xs, &mut k[s], &mut u) {
                    stage_error = Some(e);
                    break;
                }
                if s == 6 {
                    x_new.copy_from_slice(&xs);
                }
            }
            // A stage outside the model's domain (an overshooting trial step, e.g. a level
            // below 0 under a square root) rejects the step; only an error at an accepted
            // state ends the simulation.
            if let Some(e) = stage_error {
                traj.rejected_steps += 1;
                h = hh * 0.2;
                if h < 1e-14 * t.abs().max(1.0) {
                    return Err(e);
                }
                continue;
            }
            // Error estimate with k7 = f(x_new) (FSAL).
            let mut err = 0.0;
            for i in 0..n {
                let e: f64 = (0..7).map(|j| E[j] * k[j][i]).sum::<f64>() * hh;
                let sc = settings.atol + settings.rtol * x[i].abs().max(x_new[i].abs());
                err += (e / sc).powi(2);
            }
            let err = (err / n as f64).sqrt();
            if !err.is_finite() {
                traj.rejected_steps += 1;
                h = hh * 0.2;
                if h < 1e-14 * t.abs().max(1.0) {
                    return Err(SimError::StepUnderflow { t });
                }
                continue;
            }
            let factor = if err == 0.0 {
                5.0
            } else {
                (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
            };
            if err <= 1.0 {
                let ydiff: Vec<f64> = (0..n).map(|i| x_new[i] - x[i]).collect();
                let bspl: Vec<f64> = (0..n).map(|i| hh * k[0][i] - ydiff[i]).collect();
                let r4: Vec<f64> = (0..n).map(|i| ydiff[i] - hh * k[6][i] - bspl[i]).collect();
                let r5: Vec<f64> = (0..n)
                    .map(|i| hh * (0..7).map(|j| D[j] * k[j][i]).sum::<f64>())
                    .collect();
                traj.segments.push(Segment {
                    t0: t,
                    h: hh,
                    r: [x.clone(), ydiff, bspl, r4, r5],
                });
                t = if last { t_end } else { t + hh };
                x.copy_from_slice(&x_new);
                let k6 = k[6].clone();
                k[0].copy_from_slice(&k6);
                traj.t.push(t);
                traj.x.push(x.clone());
                h = hh * factor;
                if settings.max_step > 0.0 {
                    h = h.min(settings.max_step);
                }
            } else {
                traj.rejected_steps += 1;
                h = hh * factor.min(1.0);
                if h < 1e-14 * t.abs().max(1.0) {
                    return Err(SimError::StepUnderflow { t });
                }
            }
        }
    }
    Ok(traj)
}

/// A random piecewise-constant signal on `[t0, t_final]` with `switches` switching instants
/// (uniformly random, sorted), values drawn from `set` with a share `extreme_share` of extreme
/// values (see [`crate::sets::Set::sample`]). `switches = 0` gives a constant signal.
pub fn random_piecewise_constant(
    set: &crate::sets::Set,
    t0: f64,
    t_final: f64,
    switches: usize,
    extreme_share: f64,
    rng: &mut crate::rng::SplitMix64,
) -> Result<PiecewiseConstant, SimError> {
    let mut times: Vec<f64> = (0..switches).map(|_| rng.uniform_in(t0, t_final)).collect();
    times.push(t0);
    times.sort_by(f64::total_cmp);
    times.dedup();
    let values = set
        .sample(rng, times.len(), extreme_share)
        .map_err(|e| SimError::Invalid(format!("sampling the signal set: {e}")))?
        .into_iter()
        .map(|v| v.iter().cloned().collect())
        .collect();
    Ok(PiecewiseConstant { times, values })
}

/// Switching instants on a uniform grid: `count` pieces of equal length on `[t0, t_final]`
/// (the piecewise-constant inputs of the synthesis algorithms).
pub fn uniform_grid(t0: f64, t_final: f64, count: usize) -> Vec<f64> {
    (0..count.max(1))
        .map(|k| t0 + (t_final - t0) * k as f64 / count.max(1) as f64)
        .collect()
}

/// A signal in a simulation request: a constant vector or a piecewise-constant signal.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Signal {
    Constant(Vec<f64>),
    Piecewise(PiecewiseConstant),
}

impl<'de> Deserialize<'de> for Signal {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Signal, D::Error> {
        use serde::de::Error;
        let v = serde_json::Value::deserialize(d)?;
        if v.is_array() {
            serde_json::from_value(v)
                .map(Signal::Constant)
                .map_err(D::Error::custom)
        } else {
            serde_json::from_value(v)
                .map(Signal::Piecewise)
                .map_err(D::Error::custom)
        }
    }
}

impl Signal {
    fn into_piecewise(self, t0: f64) -> PiecewiseConstant {
        match self {
            Signal::Constant(v) => PiecewiseConstant::constant(t0, v),
            Signal::Piecewise(p) => p,
        }
    }
}

/// A simulation request (the `reachsynth simulate --request` file, `api/models.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationRequest {
    pub model: super::library::ModelRef,
    pub x0: Vec<f64>,
    #[serde(default)]
    pub t0: f64,
    pub t_final: f64,
    /// Omitted: zero (or no) inputs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<Signal>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance: Option<Signal>,
    /// Output spacing; omitted: every integrator step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    #[serde(default)]
    pub integrator: IntegratorSettings,
}

/// Most output samples of one request.
pub const MAX_OUTPUT_SAMPLES: usize = 1_000_000;

/// The result of a simulation request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulationResult {
    pub states: Vec<String>,
    pub t: Vec<f64>,
    pub x: Vec<Vec<f64>>,
    pub steps: usize,
    pub rejected_steps: usize,
}

impl SimulationRequest {
    /// Compiles the model and simulates.
    pub fn run(self) -> Result<SimulationResult, SimError> {
        let model = self
            .model
            .compile()
            .map_err(|e| SimError::Invalid(format!("model: {e}")))?;
        let d = model.dims();
        let zero = |n: usize| Signal::Constant(vec![0.0; n]);
        let u = self
            .input
            .unwrap_or_else(|| zero(d.inputs))
            .into_piecewise(self.t0);
        let w = self
            .disturbance
            .unwrap_or_else(|| zero(d.disturbances))
            .into_piecewise(self.t0);
        u.validate("input", d.inputs)?;
        if let Some(dt) = self.dt
            && !(dt > 0.0 && ((self.t_final - self.t0) / dt) < MAX_OUTPUT_SAMPLES as f64)
        {
            return Err(SimError::Invalid(format!(
                "dt must be positive with at most {MAX_OUTPUT_SAMPLES} samples"
            )));
        }
        let tr = simulate(
            &model,
            &self.x0,
            &u,
            &w,
            self.t0,
            self.t_final,
            &self.integrator,
        )?;
        let (t, x) = match self.dt {
            None => (tr.t.clone(), tr.x.clone()),
            Some(dt) => {
                let k = ((self.t_final - self.t0) / dt).floor() as usize;
                let mut t: Vec<f64> = (0..=k).map(|i| self.t0 + i as f64 * dt).collect();
                if t.last().is_some_and(|&l| l < self.t_final - 1e-12 * dt) {
                    t.push(self.t_final);
                }
                let x = tr.sample(&t);
                (t, x)
            }
        };
        Ok(SimulationResult {
            states: model.spec().states.clone(),
            t,
            x,
            steps: tr.t.len() - 1,
            rejected_steps: tr.rejected_steps,
        })
    }
}

impl SimulationResult {
    /// `t,<state names>` header and one row per sample.
    pub fn to_csv(&self) -> String {
        let mut out = format!("t,{}\n", self.states.join(","));
        for (t, x) in self.t.iter().zip(&self.x) {
            out.push_str(&t.to_string());
            for v in x {
                out.push(',');
                out.push_str(&v.to_string());
            }
            out.push('\n');
        }
        out
    }
}

/// Hairer's initial step heuristic (simplified: one explicit Euler probe is not taken).
fn initial_step(x: &[f64], f0: &[f64], span: f64, s: &IntegratorSettings) -> f64 {
    let n = x.len().max(1) as f64;
    let sc = |i: usize| s.atol + s.rtol * x[i].abs();
    let d0 = ((0..x.len()).map(|i| (x[i] / sc(i)).powi(2)).sum::<f64>() / n).sqrt();
    let d1 = ((0..x.len()).map(|i| (f0[i] / sc(i)).powi(2)).sum::<f64>() / n).sqrt();
    let h = if d0 < 1e-5 || d1 < 1e-5 {
        1e-6
    } else {
        0.01 * d0 / d1
    };
    let h = h.min(span);
    if s.max_step > 0.0 {
        h.min(s.max_step)
    } else {
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::ExprModel;

    #[test]
    fn harmonic_oscillator_over_many_periods() {
        // ẍ = −x: x(t) = cos t, energy conserved; 10 periods.
        let m = ExprModel::from_json(r#"{"states":["x","v"],"dynamics":["v","-x"]}"#).unwrap();
        let none = PiecewiseConstant::constant(0.0, vec![]);
        let tf = 20.0 * std::f64::consts::PI;
        let tr = simulate(
            &m,
            &[1.0, 0.0],
            &none,
            &none,
            0.0,
            tf,
            &IntegratorSettings::default(),
        )
        .unwrap();
        let xf = tr.final_state();
        assert!((xf[0] - 1.0).abs() < 1e-8 && xf[1].abs() < 1e-8, "{xf:?}");
        // Dense output between steps.
        for k in 0..100 {
            let t = tf * k as f64 / 100.0 + 0.0123;
            let x = tr.at(t);
            assert!(
                (x[0] - t.cos()).abs() < 1e-8,
                "t = {t}: {} vs {}",
                x[0],
                t.cos()
            );
        }
    }
}
