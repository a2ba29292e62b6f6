//! The GPU path: the model graph ([`crate::model`]) planned into a static list of WGSL compute
//! dispatches ([`plan`]) and run on any wgpu adapter ([`execute`]).
//!
//! * [`device`]: adapter choice, requested limits, errors instead of panics.
//! * [`kernels`]: the shader families in `shaders/*.wgsl`, the kernel parameter structs'
//!   definition macro, the GEMM tile and the pipeline cache.
//! * [`fuse`]: which nodes one plan step executes (epilogues, prologues, in-place views,
//!   batches).
//! * [`lower`]: one module per kernel family turning a step into dispatches.
//! * [`plan`]: steps, storage (weight arenas, liveness-based buffer reuse), binding chunking and
//!   plan queries.
//! * [`execute`]: the shared model (device, pipelines, weights) and its sessions (buffers, bind
//!   groups, one encoder and one submission per run).
//! * [`ops`]: single kernels on host arrays (for tests and small jobs like the flow warp).

pub mod device;
pub mod execute;
pub mod fuse;
pub mod kernels;
pub mod lower;
pub mod ops;
pub mod plan;
pub mod roofline;
pub mod summary;

pub use execute::LoadTimes;
