//! The maneuver automaton over stored motion primitives (thesis sec. 3.1, Fig. 3.1): which
//! primitive may follow which under the symmetries of the dynamics, the vehicle's occupancy
//! of the plane, and the geometry both need.

pub mod area;
pub mod automaton;
pub mod bench;
pub mod commonroad;
pub mod library;
pub mod obstacles;
pub mod occupancy;
pub mod plan;
pub mod polygon;
pub mod successors;

pub use automaton::{Automaton, Edge, Placement};
pub use occupancy::{Occupancy, Pose, Vehicle, occupancies, occupancy_polygon};
pub use polygon::{ConvexPolygon, PolygonError};
pub use successors::{Invariance, Mirror, Rotation, may_follow, successors};
