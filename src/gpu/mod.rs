//! The GPU path: the model graph ([`crate::model`]) planned into a static list of WGSL compute
//! dispatches ([`plan`]) and run on any wgpu adapter ([`execute`]).
//!
//! * [`device`]: adapter choice, requested limits, errors instead of panics.
//! * [`kernels`]: the shader families in `shaders/*.wgsl` and the pipeline cache.
//! * [`plan`]: steps, bindings, workgroup counts and liveness-based buffer reuse.
//! * [`execute`]: the shared model (device, pipelines, weights) and its sessions (buffers, bind
//!   groups, one encoder and one submission per run).
//! * [`ops`]: single kernels on host arrays (for tests and small jobs like the flow warp).

pub mod device;
pub mod execute;
pub mod kernels;
pub mod ops;
pub mod plan;

pub use execute::LoadTimes;
