//! Solvers. `conic` is a leaf module (it knows nothing about sets); the set library uses it for
//! its LPs and SDPs. Later layers add the NLP solver, reference trajectories and LQR here.

pub mod conic;

pub use conic::{ConicProblem, ConicSettings, ConicSolution, OptimError, SparseRow};
