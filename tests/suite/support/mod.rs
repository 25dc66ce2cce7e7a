//! Helpers shared by the test modules.

#[cfg(feature = "service")]
pub mod browser;
pub mod closed_loop;
pub mod hs;
pub mod problems;
#[cfg(feature = "service")]
pub mod server;
