//! Models `ẋ = f(x, u, w)`: the [`Model`] trait the algorithms use, and [`ExprModel`], a model
//! compiled from the JSON model format (`api/models.md`) with exact symbolic derivatives.

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::expr::{ExprPool, NodeId};
use super::parse::{Symbol, parse_expression};
use super::tape::{DomainError, Scalar, Tape};
use crate::sets::{Interval, IntervalMatrix};

/// Caps for models from untrusted input.
pub struct ModelLimits;

impl ModelLimits {
    pub const MAX_STATES: usize = 100;
    pub const MAX_INPUTS: usize = 50;
    pub const MAX_DISTURBANCES: usize = 50;
    pub const MAX_PARAMETERS: usize = 200;
    pub const MAX_NAME_LEN: usize = 64;
    pub const MAX_DEFINITIONS: usize = 500;
    /// Deepest expression graph (through definitions); bounds the differentiation recursion.
    pub const MAX_GRAPH_DEPTH: u32 = 1000;
}

/// Dimensions of a model; `z = [x; u; w]` has `states + inputs + disturbances` entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dims {
    pub states: usize,
    pub inputs: usize,
    pub disturbances: usize,
}

impl Dims {
    pub fn nz(&self) -> usize {
        self.states + self.inputs + self.disturbances
    }
}

/// Errors of model construction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    #[error("dynamics[{equation}] at character {position}: {message}")]
    Parse {
        equation: usize,
        position: usize,
        message: String,
    },
    #[error("definitions[{index}] at character {position}: {message}")]
    Definition {
        index: usize,
        position: usize,
        message: String,
    },
    #[error("model too large: {0}")]
    TooLarge(String),
}

/// Errors of model evaluation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    #[error("expected {expected} values for {what}, got {got}")]
    Dimension {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error(transparent)]
    Domain(#[from] DomainError),
    #[error("the dynamics evaluate to a non-finite value")]
    NonFinite,
}

/// Third-order derivatives `∂³fᵢ/∂z_j∂z_k∂z_l` of one component, stored sparsely for
/// `j ≤ k ≤ l` (the tensor is symmetric in j, k, l).
#[derive(Debug, Clone, PartialEq)]
pub struct ThirdOrder<T> {
    pub entries: Vec<(usize, usize, usize, T)>,
}

/// The Jacobian blocks `∂f/∂x`, `∂f/∂u`, `∂f/∂w`.
#[derive(Debug, Clone, PartialEq)]
pub struct JacobiansXuw {
    pub x: DMatrix<f64>,
    pub u: DMatrix<f64>,
    pub w: DMatrix<f64>,
}

/// `f(z) = A x + B u + E w + c` for models affine in `z`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearForm {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub e: DMatrix<f64>,
    pub c: DVector<f64>,
}

/// A system `ẋ = f(x, u, w)` with derivatives and interval enclosures. Implement it directly to
/// supply a model from Rust; [`ExprModel`] implements it for models given as expressions.
/// Vectors `z` are stacked `[x; u; w]`.
pub trait Model: Send + Sync {
    fn dims(&self) -> Dims;
    /// `f(x, u, w)` into `out` (length `states`).
    fn f(&self, x: &[f64], u: &[f64], w: &[f64], out: &mut [f64]) -> Result<(), EvalError>;
    /// Jacobian `∂f/∂z` (states × nz).
    fn jacobian(&self, z: &[f64]) -> Result<DMatrix<f64>, EvalError>;
    /// Hessian `∂²fᵢ/∂z²` (nz × nz) of every component.
    fn hessians(&self, z: &[f64]) -> Result<Vec<DMatrix<f64>>, EvalError>;
    /// Third-order derivatives of every component.
    fn third_order(&self, z: &[f64]) -> Result<Vec<ThirdOrder<f64>>, EvalError>;
    /// Enclosure of `f` over the box `z`.
    fn f_interval(&self, z: &[Interval]) -> Result<Vec<Interval>, EvalError>;
    /// Enclosure of the Jacobian over the box `z`.
    fn jacobian_interval(&self, z: &[Interval]) -> Result<IntervalMatrix, EvalError>;
    /// Enclosures of the Hessians over the box `z`.
    fn hessians_interval(&self, z: &[Interval]) -> Result<Vec<IntervalMatrix>, EvalError>;
    /// Enclosures of the third-order derivatives over the box `z`.
    fn third_order_interval(&self, z: &[Interval]) -> Result<Vec<ThirdOrder<Interval>>, EvalError>;
    /// `Some` if `f` is affine in `z`.
    fn linear_form(&self) -> Option<LinearForm> {
        None
    }
    /// The Jacobian split into `∂f/∂x`, `∂f/∂u`, `∂f/∂w`.
    fn jacobians_xuw(&self, z: &[f64]) -> Result<JacobiansXuw, EvalError> {
        let d = self.dims();
        let j = self.jacobian(z)?;
        Ok(JacobiansXuw {
            x: j.columns(0, d.states).into_owned(),
            u: j.columns(d.states, d.inputs).into_owned(),
            w: j.columns(d.states + d.inputs, d.disturbances).into_owned(),
        })
    }

    /// `f` at a stacked `z`.
    fn f_z(&self, z: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        let d = self.dims();
        check_len("z", d.nz(), z.len())?;
        let (x, rest) = z.split_at(d.states);
        let (u, w) = rest.split_at(d.inputs);
        self.f(x, u, w, out)
    }
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), EvalError> {
    if expected == got {
        Ok(())
    } else {
        Err(EvalError::Dimension {
            what,
            expected,
            got,
        })
    }
}

/// The JSON model format.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    pub states: Vec<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inputs: Vec<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub disturbances: Vec<String>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub parameters: BTreeMap<String, f64>,
    /// Named intermediate expressions `"name = expression"`, in order; each may use the
    /// variables, parameters and earlier definitions.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub definitions: Vec<String>,
    pub dynamics: Vec<String>,
}

impl ModelSpec {
    /// The extended-state model of thesis sec. 5.2.5 for closed-loop reachability: the inputs
    /// (all of them) become states with zero derivative, followed by `factors` new states
    /// `beta1..` with zero derivative (the normalised initial-set factors, for zonotope-based
    /// closed loops that must recover β from the extended set). Disturbances stay inputs of
    /// the new model. State order: `[x; u; β]`.
    pub fn extended(&self, factors: usize) -> Result<ModelSpec, ModelError> {
        let mut out = self.clone();
        out.name = self.name.as_ref().map(|n| format!("{n}_extended"));
        out.states.extend(self.inputs.iter().cloned());
        out.inputs.clear();
        let taken: std::collections::HashSet<&String> = self
            .states
            .iter()
            .chain(&self.inputs)
            .chain(&self.disturbances)
            .chain(self.parameters.keys())
            .collect();
        for k in 1..=factors {
            let name = format!("beta{k}");
            if taken.contains(&name) {
                return Err(invalid(
                    "states",
                    format!("cannot add factor state `{name}`: the name is taken"),
                ));
            }
            out.states.push(name);
        }
        out.dynamics.extend(std::iter::repeat_n(
            "0".to_string(),
            self.inputs.len() + factors,
        ));
        Ok(out)
    }
}

/// Names of the variables [`ModelSpec::feedback_extended`] adds.
#[derive(Debug, Clone, PartialEq)]
pub struct FeedbackNames {
    /// Gain entry `K[i][j]` (input i, state j) is the parameter `gains[i][j]`.
    pub gains: Vec<Vec<String>>,
}

impl ModelSpec {
    /// The closed loop of thesis sec. 6.3.2 with the continuous feedback
    /// `u = u_ff + K (x − x_ff − e)`: states `[x; x_ff; u_ff]` with
    /// `ẋ = f(x, u, w)`, `ẋ_ff = f(x_ff, u_ff, 0)`, `u̇_ff = 0`; disturbances `[w; e]`, where
    /// `e` (one per state) is the error of the online `x_ff` that the verified set covers
    /// (api/controller.md). The gain entries are parameters (set them in `parameters` before
    /// compiling). New names get the prefix `ff_`, `err_` or `gain_`, extended with `_` until
    /// no existing name clashes.
    pub fn feedback_extended(&self) -> Result<(ModelSpec, FeedbackNames), ModelError> {
        use std::collections::HashMap;
        let taken: std::collections::HashSet<String> = self
            .states
            .iter()
            .chain(&self.inputs)
            .chain(&self.disturbances)
            .chain(self.parameters.keys())
            .cloned()
            .chain(
                self.definitions
                    .iter()
                    .filter_map(|d| d.split_once('=').map(|(lhs, _)| lhs.trim().to_string())),
            )
            .collect();
        let prefix = |base: &str| -> String {
            let mut p = base.to_string();
            while taken.iter().any(|n| n.starts_with(&p)) {
                p.push('_');
            }
            p
        };
        let (ff, err, gain) = (prefix("ff_"), prefix("err_"), prefix("gain_"));
        let ff_name = |n: &str| format!("{ff}{n}");
        let def_names: Vec<String> = self
            .definitions
            .iter()
            .filter_map(|d| d.split_once('=').map(|(lhs, _)| lhs.trim().to_string()))
            .collect();
        // The x_ff copy: states and inputs renamed, disturbances 0, definitions renamed.
        let mut copy: HashMap<String, String> = HashMap::new();
        for n in self.states.iter().chain(&self.inputs).chain(&def_names) {
            copy.insert(n.clone(), ff_name(n));
        }
        for n in &self.disturbances {
            copy.insert(n.clone(), "0".into());
        }
        let rename = |field: String, src: &str| -> Result<String, ModelError> {
            super::parse::substitute_names(src, &copy).map_err(|e| ModelError::Invalid {
                field,
                message: e.message,
            })
        };
        let nx = self.states.len();
        let gains: Vec<Vec<String>> = (0..self.inputs.len())
            .map(|i| {
                (0..nx)
                    .map(|j| format!("{gain}{}_{}", i + 1, j + 1))
                    .collect()
            })
            .collect();
        let errors: Vec<String> = (1..=nx).map(|j| format!("{err}{j}")).collect();
        let mut out = self.clone();
        out.name = self.name.as_ref().map(|n| format!("{n}_feedback"));
        out.states = self
            .states
            .iter()
            .cloned()
            .chain(self.states.iter().map(|n| ff_name(n)))
            .chain(self.inputs.iter().map(|n| ff_name(n)))
            .collect();
        out.inputs.clear();
        out.disturbances.extend(errors.iter().cloned());
        for row in &gains {
            for g in row {
                out.parameters.insert(g.clone(), 0.0);
            }
        }
        // u_i = u_ff,i + Σ_j K_ij (x_j − x_ff,j − e_j), then f's definitions on x and u, then
        // their copies on x_ff and u_ff.
        let mut definitions: Vec<String> = self
            .inputs
            .iter()
            .zip(&gains)
            .map(|(u, row)| {
                let terms: Vec<String> = row
                    .iter()
                    .zip(self.states.iter().zip(&errors))
                    .map(|(g, (x, e))| format!("{g}*({x} - {} - {e})", ff_name(x)))
                    .collect();
                format!("{u} = {} + {}", ff_name(u), terms.join(" + "))
            })
            .collect();
        definitions.extend(self.definitions.iter().cloned());
        for (i, d) in self.definitions.iter().enumerate() {
            let (lhs, rhs) = d.split_once('=').ok_or_else(|| ModelError::Invalid {
                field: format!("definitions[{i}]"),
                message: "expected `name = expression`".into(),
            })?;
            definitions.push(format!(
                "{} = {}",
                ff_name(lhs.trim()),
                rename(format!("definitions[{i}]"), rhs)?
            ));
        }
        out.definitions = definitions;
        let mut dynamics = self.dynamics.clone();
        for (i, f) in self.dynamics.iter().enumerate() {
            dynamics.push(rename(format!("dynamics[{i}]"), f)?);
        }
        dynamics.extend(std::iter::repeat_n("0".to_string(), self.inputs.len()));
        out.dynamics = dynamics;
        Ok((out, FeedbackNames { gains }))
    }
}

/// Sparse derivative structure: one tape per order, with the index of every output.
#[derive(Debug, Clone)]
struct DerivativeTape<I> {
    tape: Tape,
    index: Vec<I>,
}

/// A model compiled from expressions.
#[derive(Debug, Clone)]
pub struct ExprModel {
    spec: ModelSpec,
    dims: Dims,
    names: Vec<String>,
    f: Tape,
    jacobian: DerivativeTape<(usize, usize)>,
    hessian: DerivativeTape<(usize, usize, usize)>,
    third: DerivativeTape<(usize, usize, usize, usize)>,
    linear: Option<LinearForm>,
    pool_size: usize,
}

thread_local! {
    /// (z buffer, tape workspace) for allocation-free f64 evaluation.
    static F64_WORK: RefCell<(Vec<f64>, Vec<f64>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> ModelError {
    ModelError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

fn check_names(
    field: &str,
    names: &[String],
    cap: usize,
    seen: &mut HashMap<String, String>,
) -> Result<(), ModelError> {
    if names.len() > cap {
        return Err(invalid(
            field,
            format!("{} names, more than the cap {cap}", names.len()),
        ));
    }
    for (i, n) in names.iter().enumerate() {
        check_identifier(&format!("{field}[{i}]"), n)?;
        if let Some(prev) = seen.insert(n.clone(), format!("{field}[{i}]")) {
            return Err(invalid(
                format!("{field}[{i}]"),
                format!("duplicate name `{n}` (also {prev})"),
            ));
        }
    }
    Ok(())
}

fn check_identifier(field: &str, n: &str) -> Result<(), ModelError> {
    let ok_start = n
        .chars()
        .next()
        .is_some_and(|c| c.is_alphabetic() || c == '_');
    if !ok_start || !n.chars().all(|c| c.is_alphanumeric() || c == '_') {
        return Err(invalid(
            field,
            format!("`{n}` is not a valid name (letters, digits, _; not starting with a digit)"),
        ));
    }
    if n.chars().count() > ModelLimits::MAX_NAME_LEN {
        return Err(invalid(
            field,
            format!("name longer than {} characters", ModelLimits::MAX_NAME_LEN),
        ));
    }
    if n == "pi" || super::expr::Func::from_name(n).is_some() {
        return Err(invalid(field, format!("`{n}` is reserved")));
    }
    Ok(())
}

/// A model's equations parsed into one expression pool: `f[i]` is the node of `ẋᵢ` over the
/// variables `z = [x; u; w]` (`names`), parameters and definitions substituted.
#[derive(Debug, Clone)]
pub struct Equations {
    pub pool: ExprPool,
    pub f: Vec<NodeId>,
    pub dims: Dims,
    pub names: Vec<String>,
}

impl ModelSpec {
    /// Validates names, caps and equation count and parses every equation (no derivatives).
    pub fn equations(&self) -> Result<Equations, ModelError> {
        let spec = self;
        if spec.states.is_empty() {
            return Err(invalid("states", "at least one state is needed"));
        }
        let mut seen = HashMap::new();
        check_names("states", &spec.states, ModelLimits::MAX_STATES, &mut seen)?;
        check_names("inputs", &spec.inputs, ModelLimits::MAX_INPUTS, &mut seen)?;
        check_names(
            "disturbances",
            &spec.disturbances,
            ModelLimits::MAX_DISTURBANCES,
            &mut seen,
        )?;
        if spec.parameters.len() > ModelLimits::MAX_PARAMETERS {
            return Err(invalid(
                "parameters",
                format!("more than {} parameters", ModelLimits::MAX_PARAMETERS),
            ));
        }
        for (name, v) in &spec.parameters {
            let field = format!("parameters.{name}");
            check_identifier(&field, name)?;
            if let Some(prev) = seen.insert(name.clone(), field.clone()) {
                return Err(invalid(
                    field,
                    format!("duplicate name `{name}` (also {prev})"),
                ));
            }
            if !v.is_finite() {
                return Err(invalid(field, "value is not finite"));
            }
        }
        if spec.dynamics.len() != spec.states.len() {
            return Err(invalid(
                "dynamics",
                format!(
                    "{} equations for {} states (one per state, in order)",
                    spec.dynamics.len(),
                    spec.states.len()
                ),
            ));
        }
        let dims = Dims {
            states: spec.states.len(),
            inputs: spec.inputs.len(),
            disturbances: spec.disturbances.len(),
        };
        let names: Vec<String> = spec
            .states
            .iter()
            .chain(&spec.inputs)
            .chain(&spec.disturbances)
            .cloned()
            .collect();
        let mut symbols: HashMap<String, Symbol> = names
            .iter()
            .enumerate()
            .map(|(k, n)| (n.clone(), Symbol::Var(k as u32)))
            .collect();
        for (n, v) in &spec.parameters {
            symbols.insert(n.clone(), Symbol::Const(*v));
        }
        let mut pool = ExprPool::new();
        if spec.definitions.len() > ModelLimits::MAX_DEFINITIONS {
            return Err(invalid(
                "definitions",
                format!("more than {} definitions", ModelLimits::MAX_DEFINITIONS),
            ));
        }
        for (i, def) in spec.definitions.iter().enumerate() {
            let field = format!("definitions[{i}]");
            let Some((lhs, rhs)) = def.split_once('=') else {
                return Err(invalid(field, "expected `name = expression`"));
            };
            let name = lhs.trim();
            check_identifier(&field, name)?;
            if let Some(prev) = seen.insert(name.to_string(), field.clone()) {
                return Err(invalid(
                    field,
                    format!("duplicate name `{name}` (also {prev})"),
                ));
            }
            let offset = lhs.chars().count() + 1;
            let e =
                parse_expression(rhs, &mut pool, &symbols).map_err(|e| ModelError::Definition {
                    index: i,
                    position: e.position + offset,
                    message: e.message,
                })?;
            symbols.insert(name.to_string(), Symbol::Expr(e));
        }
        let mut f_nodes = Vec::with_capacity(dims.states);
        for (i, src) in spec.dynamics.iter().enumerate() {
            let e = parse_expression(src, &mut pool, &symbols).map_err(|e| ModelError::Parse {
                equation: i,
                position: e.position,
                message: e.message,
            })?;
            f_nodes.push(e);
        }
        if let Some((i, _)) = f_nodes
            .iter()
            .enumerate()
            .find(|(_, e)| pool.depth(**e) > ModelLimits::MAX_GRAPH_DEPTH)
        {
            return Err(invalid(
                format!("dynamics[{i}]"),
                format!(
                    "expression (with its definitions) nested deeper than {}",
                    ModelLimits::MAX_GRAPH_DEPTH
                ),
            ));
        }
        Ok(Equations {
            pool,
            f: f_nodes,
            dims,
            names,
        })
    }
}

impl ExprModel {
    /// Validates and compiles a model: names, equation count, parse, all derivatives.
    pub fn from_spec(spec: ModelSpec) -> Result<ExprModel, ModelError> {
        let Equations {
            mut pool,
            f: f_nodes,
            dims,
            names,
        } = spec.equations()?;
        // Sparse derivatives: only over the variables each expression depends on.
        let mut jac = Vec::new();
        for (i, &fi) in f_nodes.iter().enumerate() {
            for &k in pool.deps(fi).to_vec().iter() {
                let d = pool.derivative(fi, k);
                if pool.as_const(d) != Some(0.0) {
                    jac.push(((i, k as usize), d));
                }
            }
        }
        let mut hes = Vec::new();
        for &((i, j), dj) in &jac {
            for &k in pool.deps(dj).to_vec().iter().filter(|&&k| k as usize >= j) {
                let d = pool.derivative(dj, k);
                if pool.as_const(d) != Some(0.0) {
                    hes.push(((i, j, k as usize), d));
                }
            }
        }
        let mut thi = Vec::new();
        for &((i, j, k), dk) in &hes {
            for &l in pool.deps(dk).to_vec().iter().filter(|&&l| l as usize >= k) {
                let d = pool.derivative(dk, l);
                if pool.as_const(d) != Some(0.0) {
                    thi.push(((i, j, k, l as usize), d));
                }
            }
        }
        pool.check_size()
            .map_err(|e| ModelError::TooLarge(e.to_string()))?;
        let linear = jac
            .iter()
            .all(|(_, d)| pool.as_const(*d).is_some())
            .then(|| {
                let nx = dims.states;
                let mut jz = DMatrix::zeros(nx, dims.nz());
                for &((i, k), d) in &jac {
                    jz[(i, k)] = pool.as_const(d).unwrap_or(0.0);
                }
                let zero_tape = Tape::compile(&pool, &f_nodes);
                let mut c = vec![0.0; nx];
                let ok = zero_tape
                    .eval(&vec![0.0; dims.nz()], &mut zero_tape.workspace(), &mut c)
                    .is_ok();
                (ok && c.iter().all(|v| v.is_finite())).then(|| LinearForm {
                    a: jz.columns(0, nx).into_owned(),
                    b: jz.columns(nx, dims.inputs).into_owned(),
                    e: jz.columns(nx + dims.inputs, dims.disturbances).into_owned(),
                    c: DVector::from_vec(c),
                })
            });
        fn tape_of<I: Copy>(pool: &ExprPool, entries: &[(I, NodeId)]) -> DerivativeTape<I> {
            let nodes: Vec<NodeId> = entries.iter().map(|e| e.1).collect();
            DerivativeTape {
                tape: Tape::compile(pool, &nodes),
                index: entries.iter().map(|e| e.0).collect(),
            }
        }
        Ok(ExprModel {
            f: Tape::compile(&pool, &f_nodes),
            jacobian: tape_of(&pool, &jac),
            hessian: tape_of(&pool, &hes),
            third: tape_of(&pool, &thi),
            linear: linear.flatten(),
            pool_size: pool.len(),
            spec,
            dims,
            names,
        })
    }

    /// Parses the JSON model format.
    pub fn from_json(text: &str) -> Result<ExprModel, ModelError> {
        let spec: ModelSpec =
            serde_json::from_str(text).map_err(|e| invalid("model", e.to_string()))?;
        ExprModel::from_spec(spec)
    }

    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    /// Names of `z = [x; u; w]`.
    pub fn variable_names(&self) -> &[String] {
        &self.names
    }

    /// Sizes of the compiled tapes: (pool nodes, f, Jacobian, Hessian, third-order instructions)
    /// and the number of structurally non-zero derivative entries (J, H with j ≤ k, T with
    /// j ≤ k ≤ l).
    pub fn tape_stats(&self) -> TapeStats {
        TapeStats {
            pool_nodes: self.pool_size,
            f_instructions: self.f.len(),
            jacobian_instructions: self.jacobian.tape.len(),
            hessian_instructions: self.hessian.tape.len(),
            third_order_instructions: self.third.tape.len(),
            jacobian_nonzeros: self.jacobian.index.len(),
            hessian_nonzeros: self.hessian.index.len(),
            third_order_nonzeros: self.third.index.len(),
        }
    }

    /// Groups the third-order tape outputs by component.
    fn third_order_from<T: Clone>(&self, values: Vec<T>) -> Vec<ThirdOrder<T>> {
        let mut t: Vec<ThirdOrder<T>> = (0..self.dims.states)
            .map(|_| ThirdOrder {
                entries: Vec::new(),
            })
            .collect();
        for (&(i, j, k, l), val) in self.third.index.iter().zip(values) {
            t[i].entries.push((j, k, l, val));
        }
        t
    }

    fn eval_tape<T: Scalar>(&self, tape: &Tape, z: &[T]) -> Result<Vec<T>, EvalError> {
        check_len("z", self.dims.nz(), z.len())?;
        let mut out = vec![T::from_f64(0.0); tape.num_outputs()];
        tape.eval(z, &mut tape.workspace(), &mut out)?;
        Ok(out)
    }
}

/// See [`ExprModel::tape_stats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct TapeStats {
    pub pool_nodes: usize,
    pub f_instructions: usize,
    pub jacobian_instructions: usize,
    pub hessian_instructions: usize,
    pub third_order_instructions: usize,
    pub jacobian_nonzeros: usize,
    pub hessian_nonzeros: usize,
    pub third_order_nonzeros: usize,
}

fn all_finite(v: &[f64]) -> Result<(), EvalError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(EvalError::NonFinite)
    }
}

impl Model for ExprModel {
    fn dims(&self) -> Dims {
        self.dims
    }

    /// Allocation-free after the first call on a thread (thread-local workspace).
    fn f(&self, x: &[f64], u: &[f64], w: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        check_len("x", self.dims.states, x.len())?;
        check_len("u", self.dims.inputs, u.len())?;
        check_len("w", self.dims.disturbances, w.len())?;
        check_len("f output", self.dims.states, out.len())?;
        F64_WORK.with(|cell| {
            let (z, work) = &mut *cell.borrow_mut();
            z.clear();
            z.extend_from_slice(x);
            z.extend_from_slice(u);
            z.extend_from_slice(w);
            self.f.eval(z, work, out)
        })?;
        all_finite(out)
    }

    fn jacobian(&self, z: &[f64]) -> Result<DMatrix<f64>, EvalError> {
        let v = self.eval_tape(&self.jacobian.tape, z)?;
        all_finite(&v)?;
        let mut j = DMatrix::zeros(self.dims.states, self.dims.nz());
        for (&(i, k), val) in self.jacobian.index.iter().zip(v) {
            j[(i, k)] = val;
        }
        Ok(j)
    }

    fn hessians(&self, z: &[f64]) -> Result<Vec<DMatrix<f64>>, EvalError> {
        let v = self.eval_tape(&self.hessian.tape, z)?;
        all_finite(&v)?;
        let nz = self.dims.nz();
        let mut h = vec![DMatrix::zeros(nz, nz); self.dims.states];
        for (&(i, j, k), val) in self.hessian.index.iter().zip(v) {
            h[i][(j, k)] = val;
            h[i][(k, j)] = val;
        }
        Ok(h)
    }

    fn third_order(&self, z: &[f64]) -> Result<Vec<ThirdOrder<f64>>, EvalError> {
        let v = self.eval_tape(&self.third.tape, z)?;
        all_finite(&v)?;
        Ok(self.third_order_from(v))
    }

    fn f_interval(&self, z: &[Interval]) -> Result<Vec<Interval>, EvalError> {
        self.eval_tape(&self.f, z)
    }

    fn jacobian_interval(&self, z: &[Interval]) -> Result<IntervalMatrix, EvalError> {
        let v = self.eval_tape(&self.jacobian.tape, z)?;
        let mut m = vec![vec![Interval::ZERO; self.dims.nz()]; self.dims.states];
        for (&(i, k), val) in self.jacobian.index.iter().zip(v) {
            m[i][k] = val;
        }
        Ok(IntervalMatrix::from_fn(
            self.dims.states,
            self.dims.nz(),
            |i, k| m[i][k],
        ))
    }

    fn hessians_interval(&self, z: &[Interval]) -> Result<Vec<IntervalMatrix>, EvalError> {
        let v = self.eval_tape(&self.hessian.tape, z)?;
        let nz = self.dims.nz();
        let mut m = vec![vec![Interval::ZERO; nz * nz]; self.dims.states];
        for (&(i, j, k), val) in self.hessian.index.iter().zip(v) {
            m[i][j + nz * k] = val;
            m[i][k + nz * j] = val;
        }
        Ok(m.iter()
            .map(|mi| IntervalMatrix::from_fn(nz, nz, |j, k| mi[j + nz * k]))
            .collect())
    }

    fn third_order_interval(&self, z: &[Interval]) -> Result<Vec<ThirdOrder<Interval>>, EvalError> {
        let v = self.eval_tape(&self.third.tape, z)?;
        Ok(self.third_order_from(v))
    }

    fn linear_form(&self) -> Option<LinearForm> {
        self.linear.clone()
    }
}
