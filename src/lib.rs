//! strajnet: an inference engine for STrajNet (Liu, Huang, Lv, ICRA 2023), the occupancy-flow
//! prediction model, with an exact CPU reference path and a WGSL compute-shader GPU path.
//!
//! The model is described once, as data ([`model`]): a graph of ops labelled with the sections of
//! MODEL.md. [`cpu`] executes that graph with plain Rust primitives (the oracle); [`gpu`] plans
//! and dispatches the same graph on wgpu. Around it: [`weights`] (schema, validation,
//! deterministic init, TensorFlow checkpoint import), [`io`] (model inputs and outputs),
//! [`scene`] (Waymo Open Motion records to model inputs and truth), [`metrics`] (the official
//! occupancy-flow metrics), [`render`] (pictures) and [`submit`] (challenge submissions).

pub mod compare;
pub mod config;
pub mod cpu;
pub mod engine;
pub mod error;
pub mod eval;
pub mod gpu;
pub mod io;
pub mod metrics;
pub mod model;
pub mod render;
pub mod scene;
pub mod submit;
pub mod tensors;
pub mod weights;

pub use config::Preset;
pub use engine::{Backend, Engine};
pub use error::{Error, Result};
pub use io::{Inputs, Outputs};
