//! Dynamics `ẋ = f(x, u, w)`: models as data (the JSON model format, `api/models.md`), exact
//! symbolic derivatives, interval enclosures, the built-in benchmark library, and accurate
//! simulation for verification. Knows nothing about sets beyond interval arithmetic.

pub mod expr;
pub mod library;
pub mod model;
pub mod normal_form;
pub mod parse;
pub mod simulate;
pub mod symmetry;
pub mod tape;

pub use library::{BUILTINS, BuiltinRef, ModelRef, builtin_spec};
pub use model::{
    Dims, Equations, EvalError, ExprModel, FeedbackNames, JacobiansXuw, LinearForm, Model,
    ModelError, ModelSpec, ThirdOrder,
};
pub use simulate::{
    InputLaw, IntegratorSettings, PiecewiseConstant, Signal, SimError, SimulationRequest,
    SimulationResult, Trajectory, random_piecewise_constant, simulate, uniform_grid,
};
pub use symmetry::{Evidence, Invariance, Mirror, Rotation, SymmetryError, SymmetryReport};
