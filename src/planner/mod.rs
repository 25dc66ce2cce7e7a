//! Maneuver-automaton queries over stored motion primitives (thesis sec. 3.1 remark, Fig. 3.1;
//! spec §11): which primitive may follow which, under the invariances of the dynamics.

pub mod successors;

pub use successors::{Invariance, Rotation, may_follow, successors};
