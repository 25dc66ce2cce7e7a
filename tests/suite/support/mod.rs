//! Helpers shared by the test modules.

pub mod closed_loop;
pub mod hs;
pub mod problems;
#[cfg(feature = "service")]
pub mod server;
