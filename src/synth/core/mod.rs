//! The machinery every synthesis algorithm shares (thesis ch. 5, 6), beneath all of them: it
//! imports no algorithm. The problem and its validated setup, linearization and
//! discretization, the LP (5.12), the verified closed loops of generator-space laws, the
//! parameterized reachable set and the controller NLP built from it, the trust-region loop, the
//! reference trajectory (5.2) and the polynomial templates.

pub mod closed_loop;
pub mod controller_nlp;
pub mod discretize;
pub mod generator_lp;
pub mod param_reach;
pub mod polynomial;
pub mod problem;
pub mod reference;
pub mod result;
pub mod template_steps;
pub mod trust_region;
