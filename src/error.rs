//! The library's typed errors. Only `cli` turns them into messages and exit codes.

use std::fmt;

/// Every fallible library call returns this.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    /// A file is not what it claims to be (not safetensors, truncated, bad gzip, ...).
    #[error("{origin}: {detail}")]
    Format { origin: String, detail: String },
    /// One named tensor is wrong (missing, wrong shape, wrong dtype, non-finite values, ...).
    #[error("tensor `{name}`: {problem}")]
    Tensor { name: String, problem: String },
    /// Several problems with a weights file, reported together.
    #[error("{0}")]
    Weights(WeightProblems),
    /// The preset / batch configuration is inconsistent.
    #[error("configuration: {0}")]
    Config(String),
    /// The GPU backend failed (no adapter, limits, device loss, out of memory, ...).
    #[error("gpu: {0}")]
    Gpu(String),
    /// Any other module's error with its context (scene pipeline, metrics, import, submit).
    #[error("{context}: {message}")]
    Other { context: String, message: String },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn io(path: impl fmt::Display, source: std::io::Error) -> Self {
        Error::Io { path: path.to_string(), source }
    }
    pub fn format(origin: impl fmt::Display, detail: impl fmt::Display) -> Self {
        Error::Format { origin: origin.to_string(), detail: detail.to_string() }
    }
    pub fn tensor(name: impl fmt::Display, problem: impl fmt::Display) -> Self {
        Error::Tensor { name: name.to_string(), problem: problem.to_string() }
    }
    pub fn other(context: impl fmt::Display, message: impl fmt::Display) -> Self {
        Error::Other { context: context.to_string(), message: message.to_string() }
    }
}

/// All problems found while validating a weights file against a preset.
#[derive(Debug, Default, Clone)]
pub struct WeightProblems {
    pub origin: String,
    pub preset: String,
    pub problems: Vec<String>,
}

impl fmt::Display for WeightProblems {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}: {} problem(s) with the weights for preset `{}`:", self.origin, self.problems.len(), self.preset)?;
        for p in &self.problems {
            writeln!(f, "  - {p}")?;
        }
        Ok(())
    }
}
