//! Library errors and panics as Python exceptions.
//!
//! [`to_py`] is the one place that decides which Python exception a `strajnet::Error` becomes;
//! [`guarded`] turns a panic anywhere below (rayon threads included) into a `RuntimeError`
//! instead of letting it reach the interpreter.

use pyo3::exceptions::{PyFileNotFoundError, PyIsADirectoryError, PyOSError, PyPermissionError, PyRuntimeError, PyValueError};
use pyo3::PyErr;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// A `strajnet::Error` as a Python exception:
/// - an I/O failure (an `std::io::Error` in the source chain): `OSError`, or its subclass for
///   the error kind (`FileNotFoundError`, `PermissionError`, `IsADirectoryError`);
/// - a file that is not what it claims to be (not safetensors, corrupt gzip, a TFRecord whose
///   framing or checksums fail): `OSError`;
/// - a GPU failure (no adapter, device limits, out of memory, device lost, validation) or a bug
///   in the engine (`Error::Internal`): `RuntimeError`;
/// - everything else (a tensor's name, dtype, shape or values, the configuration, weights that
///   do not fit, a record's content, the metrics' inputs): `ValueError`.
///
/// The message is the library's, which names the tensor, file or record.
pub fn to_py(e: strajnet::Error) -> PyErr {
    let msg = e.to_string();
    exception(&e, msg)
}

/// As [`to_py`], the message prefixed with `context` (e.g. the file a record came from).
pub fn to_py_in(e: strajnet::Error, context: &str) -> PyErr {
    let msg = format!("{context}: {e}");
    exception(&e, msg)
}

fn exception(e: &strajnet::Error, msg: String) -> PyErr {
    use strajnet::Error;
    if let Error::Io { cause, .. } = e {
        return io_exception(cause, msg);
    }
    let mut source = std::error::Error::source(e);
    while let Some(s) = source {
        if let Some(io) = s.downcast_ref::<std::io::Error>() {
            return io_exception(io, msg);
        }
        source = s.source();
    }
    if matches!(e, Error::Io { .. } | Error::Format { .. }) {
        PyOSError::new_err(msg)
    } else if matches!(
        e,
        Error::NoAdapter(_)
            | Error::DeviceLimits(_)
            | Error::OutOfMemory(_)
            | Error::DeviceLost(_)
            | Error::Validation(_)
            | Error::Internal(_)
    ) {
        PyRuntimeError::new_err(msg)
    } else {
        PyValueError::new_err(msg)
    }
}

/// The `OSError` subclass of an I/O error's kind.
fn io_exception(io: &std::io::Error, msg: String) -> PyErr {
    match io.kind() {
        std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
        std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(msg),
        std::io::ErrorKind::IsADirectory => PyIsADirectoryError::new_err(msg),
        _ => PyOSError::new_err(msg),
    }
}

/// A `ValueError` about one named tensor, worded as the library words its own.
pub fn tensor_error(name: &str, problem: impl std::fmt::Display) -> PyErr {
    to_py(strajnet::Error::tensor(name, problem))
}

/// The text of a panic payload.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".to_string()
    }
}

/// The error a caught panic becomes.
pub fn panic_error(payload: &(dyn std::any::Any + Send)) -> PyErr {
    PyRuntimeError::new_err(format!("internal error in strajnet (please report it): {}", panic_message(payload)))
}

/// Run `f`, turning a panic into a `RuntimeError`.
pub fn guarded<T>(f: impl FnOnce() -> pyo3::PyResult<T>) -> pyo3::PyResult<T> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|p| Err(panic_error(p.as_ref())))
}

/// Run a library call, turning its error and any panic into Python exceptions.
pub fn lib<T>(f: impl FnOnce() -> strajnet::Result<T>) -> pyo3::PyResult<T> {
    guarded(|| f().map_err(to_py))
}
