//! The C interface: `include/strajnet.h` is generated from this module by cbindgen (the test
//! `tests/c_header.rs` fails when the checked-in header differs from a fresh generation), and
//! the shared and static libraries are this crate built with the `capi` feature as a `cdylib` /
//! `staticlib` (see `examples/c/Makefile` and `docs/c.md`).
//!
//! Every function is a thin shell over the library's own code: weights are resolved by
//! [`crate::Weights::resolve`], inputs are read by [`crate::Inputs::from_file`], frames are
//! validated by [`crate::scene::Frame::validate`], and so on, so the C caller gets the same
//! checks and the same messages as the Rust and Python callers. The rules of the boundary:
//! - every fallible function returns a [`StrajnetStatus`] and, on failure, leaves a message for
//!   [`strajnet_last_error`] (thread-local, owned by the library);
//! - nothing unwinds across the boundary: each body runs under `catch_unwind`, and a panic (a
//!   bug) becomes [`STRAJNET_ERROR_INTERNAL`];
//! - a required pointer that is NULL is [`STRAJNET_ERROR_NULL`] naming the parameter; enum codes
//!   arrive as integers and are range-checked (a C enum holding an unlisted value would be
//!   undefined behaviour in Rust);
//! - handles are opaque; the caller frees what it was given with the matching `_free`, and the
//!   header says next to every function who owns what it returns.

// The C names are the interface: `StrajnetModel`, `strajnet_model_load`, ...
#![allow(non_camel_case_types)]
// One pointer contract for every function, stated once (docs/c.md, the header's preamble):
// each pointer argument is NULL or valid for what the function documents doing with it.
#![allow(clippy::missing_safety_doc)]

mod error;
mod frame;
mod metrics;
mod model;
mod tensor;

pub use error::*;
pub use frame::*;
pub use metrics::*;
pub use model::*;
pub use tensor::*;
