//! Command-line presentation shared by the `reachsynth` commands (no numerics here).

pub mod progress;
