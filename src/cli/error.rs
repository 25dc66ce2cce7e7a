//! The command line's errors: what the user gets on stderr (`error: …`) with exit status 2.

use std::fmt::Display;
use std::path::Path;

/// Why a command failed.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A file (or stdin, `-`) could not be read, parsed or written: `PATH: why`.
    #[error("{path}: {message}")]
    File { path: String, message: String },
    /// The command line itself: a missing or contradictory option.
    #[error("{0}")]
    Usage(String),
    /// The result was computed and written, but it fails its checks (a controller that fails
    /// them, a sampled violation, no plan): the command exits non-zero.
    #[error("{0}")]
    Unverified(String),
    /// The computation (or a service command) failed.
    #[error("{0}")]
    Failed(String),
    /// Part of the command failed; `output` is what it produced all the same (a benchmark
    /// table with failed rows), printed before the error, and the command exits non-zero.
    #[error("{message}")]
    Incomplete { output: String, message: String },
}

impl CliError {
    /// What the command produced before it failed (printed to stdout all the same).
    pub fn output(&self) -> Option<&str> {
        match self {
            CliError::Incomplete { output, .. } => Some(output),
            _ => None,
        }
    }

    /// A problem with the file at `path`.
    pub fn file(path: &Path, e: impl Display) -> CliError {
        CliError::File {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }

    /// A failed computation.
    pub fn failed(e: impl Display) -> CliError {
        CliError::Failed(e.to_string())
    }
}
