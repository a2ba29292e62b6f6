//! strajnet: an inference engine for STrajNet (Liu, Huang, Lv, ICRA 2023), the occupancy-flow
//! prediction model, with an exact CPU reference path and a WGSL compute-shader GPU path.
//!
//! The model is described once, as data (`model`): a graph of ops labelled with the sections of
//! MODEL.md. The CPU executor runs that graph with plain Rust primitives (the oracle); the GPU
//! executor plans and dispatches the same graph on wgpu. Both implement one executor interface;
//! the public entry points are [`Model`] (loaded once, shared) and [`Session`] (one per thread).
//! Around it: [`weights`] (schema, validation, deterministic init, TensorFlow checkpoint
//! import), [`Inputs`] / [`Outputs`], [`scene`] (Waymo Open Motion records to model inputs and
//! truth), [`metrics`] (the official occupancy-flow metrics), [`render`] (pictures),
//! [`submit`] (challenge submissions) and [`eval`] (streaming, sharded evaluation); with the
//! `capi` feature, `capi`: the C interface of `include/strajnet.h`.

#![warn(missing_docs)]

pub(crate) mod alloc;
pub mod atomic;
#[cfg(feature = "capi")]
pub mod capi;
pub mod config;
pub(crate) mod cpu;
pub mod engine;
pub mod error;
#[cfg(feature = "eval")]
pub mod eval;
pub(crate) mod exec;
#[cfg(feature = "gpu")]
pub(crate) mod gpu;
pub mod io;
#[cfg(feature = "metrics")]
pub mod metrics;
pub mod model;
pub mod options;
#[cfg(feature = "render")]
pub mod render;
#[cfg(feature = "scene")]
pub mod scene;
pub(crate) mod stats;
#[cfg(feature = "submit")]
pub mod submit;
pub mod tensors;
pub mod testing;
pub mod weights;

pub use config::Preset;
pub use cpu::kernels::cpu_kernel_choices;
pub use engine::{cpu_activation_bytes, Model, Session};
pub use error::{Error, Result};
pub use exec::{StageTime, StepError};
#[cfg(feature = "gpu")]
pub use gpu::device::{adapter_features as gpu_adapters, AdapterFeatures};
#[cfg(feature = "gpu")]
pub use gpu::roofline;
#[cfg(feature = "gpu")]
pub use gpu::summary::{plan_summary, BufferRole, PlanBuffer, PlanMemory, PlanRequest, PlanStage, PlanStep, PlanSummary};
#[cfg(feature = "gpu")]
pub use gpu::LoadTimes;
pub use io::{Inputs, Outputs};
pub use options::{AdapterOptions, Backend, CpuBatch, CpuKernels, GemmVariant, ModelOptions, Precision, RunOptions};
pub use weights::Weights;
