//! The library's typed errors. A caller can tell every kind apart by matching on [`Error`]; only
//! the command-line tool turns them into messages and exit codes.

use std::fmt;

/// Every fallible library call returns this.
///
/// The variants are the kinds of failure a caller may want to handle differently: a file that
/// cannot be read ([`Error::Io`]) or is not what it claims to be ([`Error::Format`]), bad model
/// inputs ([`Error::Input`]) or weights ([`Error::Weight`], [`Error::Weights`]), an inconsistent
/// configuration, the GPU failures (no adapter, limits, out of memory, device loss, shader or
/// validation errors), and [`Error::Internal`]: a bug in the engine, not in what it was given.
///
/// ```
/// use strajnet::{Error, Inputs};
/// match Inputs::open("/nonexistent/scene.safetensors") {
///     Err(Error::Io { path, .. }) => assert_eq!(path, "/nonexistent/scene.safetensors"),
///     other => panic!("expected an I/O error, got {other:?}"),
/// }
/// ```
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{path}: {cause}")]
    Io {
        /// The file (or directory) concerned.
        path: String,
        /// What the operating system said.
        cause: std::io::Error,
    },
    /// A file or record is not what it claims to be (not safetensors, truncated, bad gzip, a
    /// corrupt TFRecord record, a protobuf that does not decode, ...).
    #[error("{}{detail}", if origin.is_empty() { String::new() } else { format!("{origin}: ") })]
    Format {
        /// The file (or stream) concerned (empty where only the record is known).
        origin: String,
        /// The index of the offending record within it, where the file is a sequence of records.
        record: Option<u64>,
        /// What is wrong (naming the record where there is one).
        detail: String,
    },
    /// A record of a file decodes but its content is not what the pipeline needs (a missing or
    /// mis-sized feature, no self-driving car, ...).
    #[error("{}record {record}: {problem}", if origin.is_empty() { String::new() } else { format!("{origin}: ") })]
    Record {
        /// The file concerned (empty where only the record is known).
        origin: String,
        /// The index of the record within the file.
        record: u64,
        /// What is wrong with its content.
        problem: String,
    },
    /// One model input tensor is wrong (missing, wrong shape or dtype, non-finite values, ...).
    #[error("input `{tensor}`: {problem}")]
    Input {
        /// The `input.*` name of the tensor.
        tensor: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A frame (`scene::Frame`, the scene as a driving stack gives it) is
    /// malformed: a ragged array, a non-finite value, a code out of range, an ego that is not
    /// valid at the current step.
    #[error("frame `{field}`: {problem}")]
    Frame {
        /// The offending field (`agents/x`, `ego`, `map/type`, ...).
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// One weight tensor is wrong.
    #[error("weight `{tensor}`: {problem}")]
    Weight {
        /// The weights.tsv name of the tensor.
        tensor: String,
        /// What is wrong with it.
        problem: String,
    },
    /// Several problems with a weights file, reported together.
    #[error("{0}")]
    Weights(WeightProblems),
    /// Another named tensor of a file is wrong (predictions, ground truth, golden files, ...).
    #[error("tensor `{name}`: {problem}")]
    Tensor {
        /// The tensor's name in its file.
        name: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The preset, batch or options are inconsistent or unsupported.
    #[error("configuration: {0}")]
    Config(String),
    /// No GPU adapter fits the request.
    #[error("gpu: {0}")]
    NoAdapter(String),
    /// The adapter's limits are too small for the plan (binding or buffer size, storage buffers,
    /// workgroup memory, features).
    #[error("gpu: {0}")]
    DeviceLimits(String),
    /// The device ran out of memory.
    #[error("gpu: {0}")]
    OutOfMemory(String),
    /// The device was lost (driver reset, removal, ...); the model must be loaded again.
    #[error("gpu: {0}")]
    DeviceLost(String),
    /// A shader failed to compile or a GPU command failed validation (a bug, not bad input).
    #[error("gpu: {0}")]
    Validation(String),
    /// A bug in the engine: one of its own invariants failed (a lowering, plan or fusion that
    /// does not fit the graph the engine built itself), whatever the caller passed.
    #[error("internal error (a bug in strajnet; please report it): {0}")]
    Internal(String),
    /// Any other failure of the scene, metrics, import or submission pipelines, with its context.
    #[error("{context}: {message}")]
    Other {
        /// What was being done or read.
        context: String,
        /// What went wrong.
        message: String,
    },
}

/// `Result` with [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl fmt::Display, cause: std::io::Error) -> Self {
        Error::Io { path: path.to_string(), cause }
    }
    /// `origin` (a file or stream) is malformed.
    pub fn format(origin: impl fmt::Display, detail: impl fmt::Display) -> Self {
        Error::Format { origin: origin.to_string(), record: None, detail: detail.to_string() }
    }
    /// Record `record` of `origin` is malformed: a [`Error::Format`] naming the record (`origin`
    /// may be empty, to be filled in by [`Error::with_origin`] where the file is known).
    pub fn format_record(origin: impl fmt::Display, record: u64, detail: impl fmt::Display) -> Self {
        Error::Format { origin: origin.to_string(), record: Some(record), detail: format!("record {record}: {detail}") }
    }
    /// Record `record` of `origin` decodes but its content is wrong: a [`Error::Record`]
    /// (`origin` may be empty).
    pub fn record(origin: impl fmt::Display, record: u64, problem: impl fmt::Display) -> Self {
        Error::Record { origin: origin.to_string(), record, problem: problem.to_string() }
    }
    /// A named tensor of a file is wrong.
    pub fn tensor(name: impl fmt::Display, problem: impl fmt::Display) -> Self {
        Error::Tensor { name: name.to_string(), problem: problem.to_string() }
    }
    /// A model input is wrong.
    pub fn input(tensor: impl fmt::Display, problem: impl fmt::Display) -> Self {
        Error::Input { tensor: tensor.to_string(), problem: problem.to_string() }
    }
    /// A frame's field is wrong.
    pub fn frame(field: impl fmt::Display, problem: impl fmt::Display) -> Self {
        Error::Frame { field: field.to_string(), problem: problem.to_string() }
    }
    /// A weight is wrong.
    pub fn weight(tensor: impl fmt::Display, problem: impl fmt::Display) -> Self {
        Error::Weight { tensor: tensor.to_string(), problem: problem.to_string() }
    }
    /// The same error with `origin` filled in where a [`Error::Format`] or [`Error::Record`]
    /// did not know its file (a record decoded from bytes knows only its index).
    pub fn with_origin(self, origin: impl fmt::Display) -> Self {
        match self {
            Error::Format { origin: o, record, detail } if o.is_empty() => {
                Error::Format { origin: origin.to_string(), record, detail }
            }
            Error::Record { origin: o, record, problem } if o.is_empty() => {
                Error::Record { origin: origin.to_string(), record, problem }
            }
            e => e,
        }
    }
    /// A failure of a pipeline stage, with its context.
    pub fn other(context: impl fmt::Display, message: impl fmt::Display) -> Self {
        Error::Other { context: context.to_string(), message: message.to_string() }
    }
    /// The same error with a [`Error::Tensor`] re-tagged as a model input problem.
    pub(crate) fn into_input(self) -> Self {
        match self {
            Error::Tensor { name, problem } => Error::Input { tensor: name, problem },
            e => e,
        }
    }
    /// The same error with a [`Error::Tensor`] re-tagged as a weight problem.
    pub(crate) fn into_weight(self) -> Self {
        match self {
            Error::Tensor { name, problem } => Error::Weight { tensor: name, problem },
            e => e,
        }
    }
}

/// All problems found while validating a weights file against a preset.
#[derive(Debug, Default, Clone)]
pub struct WeightProblems {
    /// The weights file.
    pub origin: String,
    /// The preset it was validated against.
    pub preset: String,
    /// One line per problem (missing tensor, wrong shape, unsupported dtype, ...).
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
