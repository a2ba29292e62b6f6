//! The executor interface both backends implement, and what lives above them.
//!
//! A backend is a pair of types: an [`ExecModel`], loaded once and shared by every thread (its
//! prepared weights; on the GPU also the device, the pipelines and the weight buffers), and the
//! [`ExecSession`]s it opens, one per stream of runs (activation storage, plans cached by graph
//! and capture set, timestamps). A session runs a [`Graph`] on feeds that were validated above
//! it, so neither backend checks inputs, knows the public API or depends on the other one.
//! Comparing the two ([`compare_steps`]) is done here, on captured tensors.

use crate::error::Result;
use crate::model::{Graph, TensorId};
use crate::tensors::Array;
use std::sync::Arc;

/// Which tensors a run returns besides the graph output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Capture {
    /// Only the output.
    #[default]
    None,
    /// The MODEL.md section 14 intermediates (`inter.*`).
    Intermediates,
    /// Every node's output (for step-by-step comparisons).
    All,
}

impl Capture {
    /// The tensors of `g` this capture returns, in tensor order.
    pub fn tensors(self, g: &Graph) -> Vec<TensorId> {
        match self {
            Capture::None => vec![],
            Capture::Intermediates => g.intermediates(),
            Capture::All => {
                let mut t: Vec<TensorId> = g.nodes.iter().map(|n| n.output).collect();
                t.sort_unstable();
                t
            }
        }
    }
}

/// Time spent in one stage of a run (see [`crate::model::Stage`]): wall time on the CPU, GPU time
/// from timestamp queries on the GPU.
#[derive(Clone, Debug, PartialEq)]
pub struct StageTime {
    /// The stage name (`encoder.stage1`, `decoder.up2`, ...).
    pub stage: String,
    /// The MODEL.md section of its first step.
    pub section: &'static str,
    /// Number of graph nodes in the stage.
    pub nodes: usize,
    /// Seconds.
    pub seconds: f64,
    /// FLOPs executed (2 per multiply-add; [`crate::model::Flops::executed`]): what rates are
    /// computed from.
    pub flops: u64,
    /// FLOPs as the model defines the stage's ops (MODEL.md section 16;
    /// [`crate::model::Flops::model`]).
    pub model_flops: u64,
}

/// What a backend session returns from one run.
#[derive(Debug)]
pub(crate) struct RunOutput {
    pub output: Array,
    /// The captured tensors, in the order of [`Capture::tensors`].
    pub captured: Vec<(TensorId, Array)>,
    /// Per-stage times when profiling was asked for (empty where the backend cannot time).
    pub stages: Vec<StageTime>,
}

/// A backend's shared, immutable part.
pub(crate) trait ExecModel: Send + Sync {
    /// One line naming the backend (`cpu (2 threads)`, the GPU adapter, ...).
    fn describe(&self) -> String;
    /// Whether this backend runs on a GPU.
    fn is_gpu(&self) -> bool;
    /// The CPU kernel set a CPU backend runs (`None` on a GPU).
    fn cpu_kernels(&self) -> Option<crate::cpu::kernels::KernelSet> {
        None
    }
    /// A new session: its own activation storage and plan cache.
    fn session(&self) -> Result<Box<dyn ExecSession>>;
}

/// One stream of runs on a backend.
pub(crate) trait ExecSession: Send {
    /// Run `graph` on `feeds` (one array per entry of `graph.inputs`, in that order, with the
    /// declared shapes) and return the output and the `capture`d tensors; with `profile`, also
    /// the per-stage times. The graph's weights are looked up by tensor name in the model's
    /// prepared weights; a graph without weight tensors (a single op) needs none.
    fn run(&mut self, graph: &Arc<Graph>, feeds: &[&Array], capture: Capture, profile: bool) -> Result<RunOutput>;
    /// Bytes of activation storage this session allocates for `graph` with `capture`.
    fn activation_bytes(&self, graph: &Graph, capture: Capture) -> Result<u64>;
    /// Test hook: lose the device under the session, as a driver reset or a removed GPU would
    /// (the GPU device is destroyed); a backend without a device does nothing.
    fn lose_device(&self) {}
}

/// A small cache of per-graph state (plans), keyed by the graph's identity and the capture set,
/// least recently used first out. The cache holds the graph so that its address stays unique.
pub(crate) struct PlanCache<T> {
    entries: Vec<(Arc<Graph>, Capture, T)>,
    capacity: usize,
}

impl<T> PlanCache<T> {
    pub fn new(capacity: usize) -> Self {
        PlanCache { entries: Vec::new(), capacity: capacity.max(1) }
    }

    /// The entry for `(graph, capture)`, made by `make` when missing (evicting the oldest).
    pub fn get_or_try_insert(
        &mut self,
        graph: &Arc<Graph>,
        capture: Capture,
        make: impl FnOnce() -> Result<T>,
    ) -> Result<&mut T> {
        let pos = self.entries.iter().position(|(g, c, _)| Arc::ptr_eq(g, graph) && *c == capture);
        let pos = match pos {
            Some(p) => p,
            None => {
                let value = make()?;
                if self.entries.len() >= self.capacity {
                    self.entries.remove(0);
                }
                self.entries.push((graph.clone(), capture, value));
                self.entries.len() - 1
            }
        };
        // Most recently used last.
        let e = self.entries.remove(pos);
        self.entries.push(e);
        Ok(&mut self.entries.last_mut().expect("just pushed").2)
    }
}

/// One step compared between two backends.
#[derive(Clone, Debug)]
pub struct StepError {
    /// Index of the node in the graph.
    pub step: usize,
    /// The node's label (`decoder.up3`, ...).
    pub label: String,
    /// Its MODEL.md section.
    pub section: &'static str,
    /// The tensor it produces (its `inter.*` name when it has one).
    pub tensor: String,
    /// Relative L2 error `||a - b|| / ||b||` against the reference backend.
    pub rel_l2: f64,
    /// Largest absolute difference.
    pub max_abs: f64,
}

impl std::fmt::Display for StepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "step {} `{}` (MODEL.md section {}, tensor `{}`): relative L2 {:.3e}, max abs {:.3e}",
            self.step, self.label, self.section, self.tensor, self.rel_l2, self.max_abs
        )
    }
}

/// Run `graph` on both sessions, capturing every node's output, and compare node by node in
/// execution order (`reference` is the oracle). Each backend computes from its own values, so an
/// error shows first at the node that introduces it.
pub(crate) fn compare_steps(
    test: &mut dyn ExecSession,
    reference: &mut dyn ExecSession,
    graph: &Arc<Graph>,
    feeds: &[&Array],
) -> Result<Vec<StepError>> {
    let got = test.run(graph, feeds, Capture::All, false)?;
    let want = reference.run(graph, feeds, Capture::All, false)?;
    fn find(out: &RunOutput, t: TensorId) -> Option<&Array> {
        out.captured.iter().find(|(id, _)| *id == t).map(|(_, a)| a)
    }
    let mut report = Vec::with_capacity(graph.nodes.len());
    for (i, node) in graph.nodes.iter().enumerate() {
        let (Some(a), Some(b)) = (find(&got, node.output), find(&want, node.output)) else {
            continue;
        };
        let (rel_l2, max_abs, _) = crate::stats::error_stats(&a.data, &b.data);
        let td = graph.tensor(node.output);
        report.push(StepError {
            step: i,
            label: node.label.clone(),
            section: node.section,
            tensor: td.inter.clone().unwrap_or_else(|| td.name.clone()),
            rel_l2,
            max_abs,
        });
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
    use crate::cpu::CpuModel;
    use crate::weights::{PreparedWeights, Weights};

    fn cpu_session(g: &Graph, seed: u64) -> Box<dyn ExecSession> {
        let prepared = Arc::new(PreparedWeights::new(g, &Weights::deterministic(Preset::Paper, seed)));
        CpuModel::new(prepared, None, crate::cpu::kernels::KernelSet::best()).unwrap().session().unwrap()
    }

    /// Two executors that differ only in their weights diverge first at the first step that
    /// uses a weight, and `compare_steps` says so with its label and section.
    #[test]
    fn a_planted_divergence_is_found_at_its_first_step() {
        let g = Arc::new(crate::model::build(Preset::Paper, 1));
        let inputs = crate::io::Inputs::synthetic(Preset::Paper, 1);
        let feeds: Vec<&Array> = g.inputs.iter().map(|(n, _)| inputs.by_name(n).unwrap()).collect();
        let steps = compare_steps(cpu_session(&g, 1).as_mut(), cpu_session(&g, 2).as_mut(), &g, &feeds).unwrap();
        assert_eq!(steps.len(), g.nodes.len());
        let first = steps.iter().find(|s| s.rel_l2 > 1e-4).expect("a divergence");
        assert_eq!(first.label, "encoder.patch_embed.ogm", "the first step with a weight");
        assert_eq!(first.section, "4");
        assert!(first.rel_l2 > 1e-2);
        assert!(steps[..first.step].iter().all(|s| s.rel_l2 == 0.0), "identical before it");
    }
}
