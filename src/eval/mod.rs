//! Streaming, sharded evaluation of a model on Waymo Open Motion records with the official
//! occupancy-flow metrics (what `strajnet eval` runs).
//!
//! - [`source`]: which records a shard reads ([`plan`]: whole files balanced by size, or every
//!   n-th record of a shared file), readers that count the bytes they read and seek over other
//!   shards' payloads.
//! - [`pipeline`]: [`evaluate`]: reader, scene builders, the model (a callback on the calling
//!   thread) and the metrics, joined by bounded channels; progress through a callback; a
//!   [`Report`] with the exact sums, counts, busy times and bytes read.
//! - [`part`]: the part file of one shard and the exact [`merge`] of all of them.
//! - [`progress`]: the progress file that lets a killed run resume exactly ([`Options::resume`],
//!   [`Hooks::checkpoint`]).
//!
//! The library prints nothing and reads no environment variable.
//!
//! ```no_run
//! use strajnet::eval::{evaluate, Hooks, Options, Shard};
//! use strajnet::{Model, ModelOptions, Preset, Weights};
//! # fn main() -> strajnet::Result<()> {
//! let model = Model::load(Weights::deterministic(Preset::Paper, 1), &ModelOptions::default())?;
//! let mut session = model.session()?;
//! let opts = Options {
//!     files: vec!["validation_tfexample.tfrecord-00000-of-00150".into()],
//!     preset: strajnet::Preset::Paper,
//!     limit: None,
//!     shard: Shard::ALL,
//!     scene_threads: 1,
//!     resume: None,
//! };
//! let report = evaluate(&opts, &mut |inputs| session.run(inputs), Hooks::default())?;
//! println!("{}", report.aggregate.summary().to_table());
//! # Ok(()) }
//! ```

pub mod part;
pub mod pipeline;
pub mod progress;
pub mod source;

pub use part::{merge, Part, RunInfo, PART_FORMAT};
pub use pipeline::{
    evaluate, Busy, Checkpoint, CheckpointHook, Hooks, Options, Progress, Report, Resume, SceneHook, ScoredScene,
};
pub use progress::{ProgressFile, RunKey, PROGRESS_FORMAT};
pub use source::{file_sizes, plan, CountingReader, FileShare, Shard, ShareReader};
