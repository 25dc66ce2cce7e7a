//! Built-in models: the thesis benchmarks and the AROC benchmark systems, addressable by name
//! (`"vanderpol"`) or as families (`{"builtin": "tanks", "n": 6}`). Each is also shipped as a
//! JSON file under `examples/models/` (a test checks that both agree).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::model::{ExprModel, ModelError, ModelLimits, ModelSpec};

/// Names of all built-in models (families take `n`).
pub const BUILTINS: &[&str] = &[
    "vanderpol",
    "bicycle",
    "bicycle_thesis_literal",
    "car",
    "kinematic_car",
    "space_rendezvous",
    "tanks",
    "cart",
    "double_integrator",
    "truck",
    "platoon",
    "quadrotor2d",
    "robot_arm",
];

fn names(prefix: &str, n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("{prefix}{i}")).collect()
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

fn params(v: &[(&str, f64)]) -> BTreeMap<String, f64> {
    v.iter().map(|(k, x)| (k.to_string(), *x)).collect()
}

/// The single-track parameters of CommonRoad vehicle 1 (Ford Escort), exact unit conversions
/// of the public parameter file (spec piecewise-constant-synthesis §9.4; thesis footnotes at
/// seed lines 8566–8601), with `h_cg` as in the table the thesis cites.
fn vehicle_1() -> BTreeMap<String, f64> {
    params(&[
        ("m", 1225.887),
        ("Iz", 1538.853),
        ("lf", 0.88392),
        ("lr", 1.50876),
        ("hcg", 0.557784),
        ("CSf", 20.898),
        ("CSr", 20.898),
        ("mu", 1.0489),
        ("g", 9.81),
    ])
}

/// Thesis (5.39), controlled Van der Pol oscillator (μ = 1 in the thesis).
fn vanderpol() -> ModelSpec {
    ModelSpec {
        name: Some("vanderpol".into()),
        description: Some("Controlled Van der Pol oscillator, thesis (5.39)".into()),
        states: strings(&["x1", "x2"]),
        inputs: strings(&["u"]),
        disturbances: strings(&["w"]),
        parameters: params(&[("mu", 1.0)]),
        definitions: vec![],
        dynamics: strings(&["x2", "mu*(1 - x1^2)*x2 - x1 + u + w"]),
    }
}

/// Thesis (5.38) in the corrected CommonRoad single-track form (spec A-20): states slip angle,
/// yaw, yaw rate, velocity, position; inputs steering angle and acceleration.
fn bicycle() -> ModelSpec {
    ModelSpec {
        name: Some("bicycle".into()),
        description: Some(
            "Single-track model, thesis (5.38) corrected to the CommonRoad/CORA form (spec A-20); CommonRoad vehicle 1".into(),
        ),
        states: strings(&["beta", "psi", "dpsi", "v", "sx", "sy"]),
        inputs: strings(&["delta", "a"]),
        disturbances: vec![],
        parameters: vehicle_1(),
        definitions: strings(&[
            "cf = CSf*(g*lr - a*hcg)",
            "cr = CSr*(g*lf + a*hcg)",
            "l = lf + lr",
        ]),
        dynamics: strings(&[
            "mu/(v*l)*(cf*delta - (cr + cf)*beta + (cr*lr - cf*lf)*dpsi/v) - dpsi",
            "dpsi",
            "mu*m/(Iz*l)*(lf*cf*delta + (lr*cr - lf*cf)*beta - (lf^2*cf + lr^2*cr)*dpsi/v)",
            "a",
            "v*cos(beta + psi)",
            "v*sin(beta + psi)",
        ]),
    }
}

/// Thesis (5.38) exactly as printed (dimensionally inconsistent; kept for comparison only).
fn bicycle_thesis_literal() -> ModelSpec {
    let mut s = bicycle();
    s.name = Some("bicycle_thesis_literal".into());
    s.description = Some(
        "Single-track model exactly as printed in thesis (5.38); see spec A-20 before using".into(),
    );
    s.dynamics[0] = "mu/(v*l)*(((cr*lr - cf*lf)/v - 1)*dpsi + (cr + cf)*beta + cf*delta)".into();
    s.dynamics[2] =
        "-mu*m/(Iz*(lr + lf))*((lf^2*cf + lr^2*cr)/v*dpsi + (lr*cr - lf*cf)*beta + lf*cf*delta)"
            .into();
    s
}

/// Thesis (6.73) = AROC `car`: kinematic single-track car (v, Ψ, s_x, s_y), inputs
/// acceleration and steering rate, disturbances on both inputs.
fn car(name: &str) -> ModelSpec {
    ModelSpec {
        name: Some(name.into()),
        description: Some("Kinematic single-track car, thesis (6.73) / AROC car".into()),
        states: strings(&["v", "psi", "sx", "sy"]),
        inputs: strings(&["a", "omega"]),
        disturbances: strings(&["w1", "w2"]),
        parameters: BTreeMap::new(),
        definitions: vec![],
        dynamics: strings(&["a + w1", "omega + w2", "v*cos(psi)", "v*sin(psi)"]),
    }
}

/// Thesis (6.72), space rendezvous, in minutes with the thrust converted from N to
/// kg·m/min² (factor 3600). (6.72) has no disturbance although W ⊂ R² (spec feedback-synthesis
/// §7.1): reachsynth adds `disturbance_scale · w` to the accelerations, with scale 1 (w in
/// m/min²) by default. The spec's reconstruction, w on the thrust, is `disturbance_scale =
/// thrust_scale/msc = 7.2`; under it the thesis' W = ±0.1 is a 0.72 m/min² disturbance and
/// iPROC's verified csize stays far above the thesis' 0.15, while scale 1 reaches it (0.161 with
/// 400 reach steps per substep, 0.082 with 800; api/models.md). `c/r_c³` as in the ARCH benchmark.
fn space_rendezvous() -> ModelSpec {
    ModelSpec {
        name: Some("space_rendezvous".into()),
        description: Some(
            "Space rendezvous, thesis (6.72); time in minutes, thrust in N scaled by 3600 to kg m/min^2, w an acceleration in m/min^2 (times disturbance_scale)".into(),
        ),
        states: strings(&["sx", "sy", "vx", "vy"]),
        inputs: strings(&["Fx", "Fy"]),
        disturbances: strings(&["w1", "w2"]),
        parameters: params(&[
            ("c", 1.4350e18),
            ("r", 42164e3),
            ("msc", 500.0),
            ("thrust_scale", 3600.0),
            ("disturbance_scale", 1.0),
        ]),
        definitions: strings(&["n = sqrt(c/r^3)", "rc = sqrt((r + sx)^2 + sy^2)"]),
        dynamics: strings(&[
            "vx",
            "vy",
            "n^2*sx + 2*n*vy + c/r^2 - c/rc^3*(r + sx) + thrust_scale*Fx/msc + disturbance_scale*w1",
            "n^2*sy - 2*n*vx - c/rc^3*sy + thrust_scale*Fy/msc + disturbance_scale*w2",
        ]),
    }
}

/// Thesis sec. 6.3.10.3: a chain of `n` water tanks, inflow `u + w` into tank 1.
fn tanks(n: usize) -> ModelSpec {
    let mut dynamics = vec!["u + w - k*sqrt(2*g*x1)".to_string()];
    for i in 2..=n {
        dynamics.push(format!("k*(sqrt(2*g*x{}) - sqrt(2*g*x{i}))", i - 1));
    }
    ModelSpec {
        name: Some(format!("tanks{n}")),
        description: Some(format!("Chain of {n} water tanks, thesis sec. 6.3.10.3")),
        states: names("x", n),
        inputs: strings(&["u"]),
        disturbances: strings(&["w"]),
        parameters: params(&[("k", 0.015), ("g", 9.81)]),
        definitions: vec![],
        dynamics,
    }
}

/// AROC `cart`: nonlinear spring and damper (m = d = k = 1).
fn cart() -> ModelSpec {
    ModelSpec {
        name: Some("cart".into()),
        description: Some("AROC cart: mass with nonlinear spring and damper".into()),
        states: strings(&["x1", "x2"]),
        inputs: strings(&["u"]),
        disturbances: strings(&["w1", "w2"]),
        parameters: params(&[("m", 1.0), ("k", 1.0), ("d", 1.0)]),
        definitions: vec![],
        dynamics: strings(&["x2 + w1", "(-d*x2^2 - k*x1^3 + u)/m + w2"]),
    }
}

fn double_integrator() -> ModelSpec {
    ModelSpec {
        name: Some("double_integrator".into()),
        description: Some("AROC doubleIntegrator".into()),
        states: strings(&["x1", "x2"]),
        inputs: strings(&["u"]),
        disturbances: strings(&["w1", "w2"]),
        parameters: BTreeMap::new(),
        definitions: vec![],
        dynamics: strings(&["x2 + w1", "u + w2"]),
    }
}

/// AROC `truck`: semi-trailer truck (CommonRoad vehicle models).
fn truck() -> ModelSpec {
    ModelSpec {
        name: Some("truck".into()),
        description: Some("AROC truck: kinematic semi-trailer truck".into()),
        states: strings(&["delta", "psi", "alpha", "v", "sx", "sy"]),
        inputs: strings(&["ddelta", "a"]),
        disturbances: strings(&["w1", "w2"]),
        parameters: params(&[("l_wb", 3.6), ("l_wbt", 8.1)]),
        definitions: vec![],
        dynamics: strings(&[
            "ddelta + w1",
            "v*tan(delta)/l_wb",
            "-v*(sin(alpha)/l_wbt + tan(delta)/l_wb)",
            "a + w2",
            "v*cos(psi)",
            "v*sin(psi)",
        ]),
    }
}

/// AROC `platoon`: four vehicles, positions/velocities relative to the predecessor.
fn platoon() -> ModelSpec {
    ModelSpec {
        name: Some("platoon".into()),
        description: Some("AROC platoon of 4 vehicles".into()),
        states: names("x", 8),
        inputs: names("u", 4),
        disturbances: names("w", 4),
        parameters: BTreeMap::new(),
        definitions: vec![],
        dynamics: strings(&[
            "x2",
            "u1 + w1",
            "x4",
            "u1 - u2 + w1 - w2",
            "x6",
            "u2 - u3 + w2 - w3",
            "x8",
            "u3 - u4 + w3 - w4",
        ]),
    }
}

/// AROC `quadrotor2D` (safe-control-gym parameters).
fn quadrotor2d() -> ModelSpec {
    ModelSpec {
        name: Some("quadrotor2d".into()),
        description: Some("AROC quadrotor2D (planar quadrotor, safe-control-gym)".into()),
        states: strings(&["x", "z", "theta", "vx", "vz", "omega"]),
        inputs: strings(&["T1", "T2"]),
        disturbances: strings(&["w1", "w2", "w3"]),
        parameters: params(&[("m", 0.027), ("Iyy", 1.4e-5), ("l", 0.0397), ("g", 9.8)]),
        definitions: vec![],
        dynamics: strings(&[
            "vx",
            "vz",
            "omega",
            "sin(theta)*(T1 + T2)/m + w1",
            "cos(theta)*(T1 + T2)/m - g + w2",
            "(T2 - T1)*l/(sqrt(2)*Iyy) + w3",
        ]),
    }
}

/// AROC `robotArm`: planar two-link arm, joint angles and velocities, joint torques.
fn robot_arm() -> ModelSpec {
    ModelSpec {
        name: Some("robot_arm".into()),
        description: Some("AROC robotArm: planar two-link robot arm".into()),
        states: strings(&["q1", "q2", "dq1", "dq2"]),
        inputs: strings(&["tau1", "tau2"]),
        disturbances: names("w", 4),
        parameters: params(&[
            ("m1", 1.0),
            ("m2", 1.0),
            ("I1", 1.0),
            ("I2", 1.0),
            ("l1", 0.2),
            ("l2", 0.2),
            ("r1", 0.1),
            ("r2", 0.1),
        ]),
        definitions: strings(&[
            "a = I1 + I2 + m1*r1^2 + m2*(l1^2 + r2^2)",
            "b = m2*l1*r2",
            "c = I2 + m2*r2^2",
            "det = c*(a + 2*b*cos(q2)) - (c + b*cos(q2))^2",
            "p1 = b*sin(q2)*dq2*dq1 + b*sin(q2)*(dq1 + dq2)*dq2 + tau1",
            "p2 = -b*sin(q2)*dq1^2 + tau2",
        ]),
        dynamics: strings(&[
            "dq1 + w1",
            "dq2 + w2",
            "(c*p1 - (c + b*cos(q2))*p2)/det + w3",
            "(-(c + b*cos(q2))*p1 + (a + 2*b*cos(q2))*p2)/det + w4",
        ]),
    }
}

/// Most tanks in the `tanks` family.
pub const MAX_TANKS: usize = ModelLimits::MAX_STATES;

/// The specification of a built-in model; `n` for families (`tanks`, default 2).
pub fn builtin_spec(name: &str, n: Option<usize>) -> Result<ModelSpec, ModelError> {
    let family = name == "tanks";
    if n.is_some() && !family {
        return Err(ModelError::Invalid {
            field: "n".into(),
            message: format!("`{name}` is not a family; `n` applies to: tanks"),
        });
    }
    Ok(match name {
        "vanderpol" => vanderpol(),
        "bicycle" => bicycle(),
        "bicycle_thesis_literal" => bicycle_thesis_literal(),
        "car" => car("car"),
        "kinematic_car" => car("kinematic_car"),
        "space_rendezvous" => space_rendezvous(),
        "tanks" => {
            let n = n.unwrap_or(2);
            if n == 0 || n > MAX_TANKS {
                return Err(ModelError::Invalid {
                    field: "n".into(),
                    message: format!("tanks needs 1 ≤ n ≤ {MAX_TANKS}, got {n}"),
                });
            }
            tanks(n)
        }
        "cart" => cart(),
        "double_integrator" => double_integrator(),
        "truck" => truck(),
        "platoon" => platoon(),
        "quadrotor2d" => quadrotor2d(),
        "robot_arm" => robot_arm(),
        other => {
            return Err(ModelError::Invalid {
                field: "model".into(),
                message: format!(
                    "unknown built-in model `{other}`; known: {}",
                    BUILTINS.join(", ")
                ),
            });
        }
    })
}

/// A reference to a built-in with options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuiltinRef {
    pub builtin: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub n: Option<usize>,
    /// Overrides of the model's parameters (names must exist).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub parameters: BTreeMap<String, f64>,
}

/// How a problem names its model: a built-in name, a built-in with options, or a full spec.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ModelRef {
    Name(String),
    Builtin(BuiltinRef),
    Spec(ModelSpec),
}

impl<'de> Deserialize<'de> for ModelRef {
    /// Dispatches on the shape (string, object with `builtin`, other object) so that errors
    /// come from the intended variant and name its field.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<ModelRef, D::Error> {
        use serde::de::Error;
        let v = Value::deserialize(d)?;
        match &v {
            Value::String(s) => Ok(ModelRef::Name(s.clone())),
            Value::Object(o) if o.contains_key("builtin") => serde_json::from_value(v)
                .map(ModelRef::Builtin)
                .map_err(D::Error::custom),
            Value::Object(_) => serde_json::from_value(v)
                .map(ModelRef::Spec)
                .map_err(D::Error::custom),
            _ => Err(D::Error::custom(
                "model must be a built-in name, {\"builtin\": …} or a model object",
            )),
        }
    }
}

impl ModelRef {
    /// The full specification this reference denotes.
    pub fn spec(&self) -> Result<ModelSpec, ModelError> {
        match self {
            ModelRef::Name(n) => builtin_spec(n, None),
            ModelRef::Builtin(b) => {
                let mut s = builtin_spec(&b.builtin, b.n)?;
                for (k, v) in &b.parameters {
                    match s.parameters.get_mut(k) {
                        Some(slot) => *slot = *v,
                        None => {
                            return Err(ModelError::Invalid {
                                field: format!("parameters.{k}"),
                                message: format!(
                                    "`{}` has no parameter `{k}` (it has: {})",
                                    b.builtin,
                                    s.parameters.keys().cloned().collect::<Vec<_>>().join(", ")
                                ),
                            });
                        }
                    }
                }
                Ok(s)
            }
            ModelRef::Spec(s) => Ok(s.clone()),
        }
    }

    /// Compiles the model.
    pub fn compile(&self) -> Result<ExprModel, ModelError> {
        ExprModel::from_spec(self.spec()?)
    }
}
