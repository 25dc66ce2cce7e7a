//! Solvers. `conic` is a leaf module (it knows nothing about sets); the set library uses it for
//! its LPs and SDPs. `nlp` is the smooth NLP solver (Sℓ1QP on Clarabel QPs) of the synthesis
//! algorithms; `lqr` solves CAREs with parameter derivatives of the gain; `expm` has the
//! matrix-exponential integrals of exact discretization.

pub mod conic;
pub mod expm;
pub mod lqr;
pub mod nlp;

pub use conic::{
    AffineExpr, ConicProblem, ConicSettings, ConicSolution, MatrixVar, OptimError, SparseRow,
    VarBlock,
};
pub use nlp::{KktResiduals, NlpError, NlpProblem, NlpSettings, NlpSolution, Triplets};
