//! The GPU path: the model graph ([`crate::model`]) planned once into a static list of WGSL
//! compute dispatches ([`plan`]) and run on any wgpu adapter ([`execute`]).
//!
//! * [`device`]: adapter choice, requested limits, errors instead of panics.
//! * [`kernels`]: the shader families in `shaders/*.wgsl` and the pipeline cache.
//! * [`plan`]: steps, bindings, workgroup counts and liveness-based buffer reuse.
//! * [`execute`]: buffers, bind groups, one encoder and one submission per run.
//! * [`check`]: the `--check` debug mode (first step that diverges from the CPU path).
//! * [`ops`]: single kernels on host arrays (for tests and small jobs like the flow warp).

pub mod check;
pub mod device;
pub mod execute;
pub mod kernels;
pub mod ops;
pub mod plan;

use crate::engine::RunOptions;
use crate::error::Result;
use crate::io::{Inputs, Outputs};
use crate::weights::Weights;

pub use device::hardware_adapter_available;
pub use execute::{LoadTimes, StageTime};

/// A loaded model on a GPU: weights uploaded, pipelines compiled, plan materialised.
/// `run` records and submits the plan; nothing is created per run (except when intermediates
/// are asked for, which need read-back buffers).
pub struct GpuExecutor {
    pub exec: execute::Executor,
}

impl GpuExecutor {
    /// `hardware_only`: refuse software adapters (used by `--backend auto`). Plans for batch 1
    /// with buffer reuse; another batch size is planned once on its first run.
    pub fn new(weights: Weights, hardware_only: bool) -> Result<Self> {
        Self::with_options(weights, hardware_only, 1, true)
    }

    /// Plan for `batch` at load; `reuse: false` gives every activation its own buffer (debugging).
    pub fn with_options(weights: Weights, hardware_only: bool, batch: usize, reuse: bool) -> Result<Self> {
        Ok(GpuExecutor { exec: execute::Executor::new(weights, hardware_only, batch, reuse)? })
    }

    /// Adapter name, backend and type.
    pub fn describe(&self) -> String {
        format!("gpu: {}", self.exec.ctx.describe())
    }

    pub fn run(&mut self, inputs: &Inputs, opts: RunOptions) -> Result<Outputs> {
        let g = &self.exec.prepared.plan.graph;
        let capture: Vec<usize> = if opts.intermediates && g.batch == inputs.batch() { inter_tensors(g) } else { vec![] };
        if opts.intermediates && capture.is_empty() {
            self.exec.ensure_batch(inputs.batch())?;
            return self.run(inputs, opts);
        }
        let (logits, inter) = self.exec.run(inputs, &capture)?;
        let g = &self.exec.prepared.plan.graph;
        let intermediates =
            inter.into_iter().map(|(t, a)| (g.tensor(t).inter.clone().expect("captured tensors are intermediates"), a)).collect();
        Ok(Outputs { logits, intermediates })
    }

    /// `--check`: the first step whose output differs from the CPU path (on this executor's own
    /// weights) by more than `tol` in relative L2, if any. See [`check`].
    pub fn check(&mut self, inputs: &Inputs, tol: f64) -> Result<Option<check::Divergence>> {
        let w = self.exec.host_weights().clone();
        check::first_divergence(self, &w, inputs, tol)
    }

    /// The plan currently loaded.
    pub fn plan(&self) -> &plan::Plan {
        &self.exec.prepared.plan
    }

    pub fn load_times(&self) -> LoadTimes {
        self.exec.load
    }

    /// Record per-stage timestamps on the following runs (when the adapter supports them).
    pub fn set_profiling(&mut self, on: bool) {
        self.exec.profile = on;
    }

    /// Per-stage GPU times of the last profiled run (empty without timestamp support).
    pub fn stage_times(&self) -> &[StageTime] {
        &self.exec.last_stage_times
    }
}

/// The graph tensors that are MODEL.md section 14 intermediates.
fn inter_tensors(g: &crate::model::Graph) -> Vec<usize> {
    (0..g.tensors.len()).filter(|&t| g.tensors[t].inter.is_some()).collect()
}
