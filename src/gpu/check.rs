//! `--check`: run the plan step by step on the GPU, compute the same graph on the CPU with
//! [`crate::cpu::eval_op`] (the CPU path's own primitives, on the CPU path's own values), and
//! compare every step's output; the first step whose relative L2 error exceeds the tolerance is
//! reported with its label and MODEL.md section. Every graph node has a CPU counterpart.

use super::GpuExecutor;
use crate::error::Result;
use crate::io::Inputs;
use crate::model::TensorKind;
use crate::tensors::Array;
use crate::weights::Weights;
use std::collections::HashMap;

/// One compared step.
#[derive(Clone, Debug)]
pub struct StepError {
    pub step: usize,
    pub label: String,
    pub section: &'static str,
    /// The graph tensor the step produces (its `inter.*` name when it has one).
    pub tensor: String,
    pub rel_l2: f64,
    pub max_abs: f64,
}

/// The first step that diverged.
pub type Divergence = StepError;

impl std::fmt::Display for StepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "step {} `{}` (MODEL.md section {}, tensor `{}`): relative L2 {:.3e}, max abs {:.3e}",
            self.step, self.label, self.section, self.tensor, self.rel_l2, self.max_abs
        )
    }
}

/// (relative L2, max abs) of `got` against `want` (see [`crate::compare::error_stats`]).
pub fn errors(got: &[f32], want: &[f32]) -> (f64, f64) {
    let (rel, max_abs, _) = crate::compare::error_stats(got, want);
    (rel, max_abs)
}

/// Compare every step (or stop at the first above `tol` when `stop_at_first`).
/// `weights` must be the weights `gpu` was loaded with for a meaningful comparison.
pub fn compare_steps(
    gpu: &mut GpuExecutor,
    weights: &Weights,
    inputs: &Inputs,
    tol: f64,
    stop_at_first: bool,
) -> Result<Vec<StepError>> {
    gpu.exec.ensure_batch(inputs.batch())?;
    let graph = gpu.plan().graph.clone();
    // CPU values: inputs and weights, then each node as the GPU reaches it; freed after last use.
    let mut vals: HashMap<usize, Array> = HashMap::new();
    for (name, t) in &graph.inputs {
        vals.insert(*t, super::execute::input_array(inputs, name)?.clone());
    }
    for (id, a) in crate::model::prepare::weights(&graph, weights) {
        vals.insert(id, a);
    }
    let mut last_use = vec![0usize; graph.tensors.len()];
    for (i, n) in graph.nodes.iter().enumerate() {
        for &t in &n.inputs {
            last_use[t] = i;
        }
    }
    let mut report = Vec::new();
    gpu.exec.run_stepwise(inputs, |si, got| {
        let node = &graph.nodes[si];
        let ins: Vec<&Array> = node.inputs.iter().map(|t| &vals[t]).collect();
        let want = crate::cpu::eval_op(&node.op, &ins, &graph.tensor(node.output).shape);
        let (rel, mx) = errors(&got.data, &want.data);
        let td = graph.tensor(node.output);
        report.push(StepError {
            step: si,
            label: node.label.clone(),
            section: node.section,
            tensor: td.inter.clone().unwrap_or_else(|| td.name.clone()),
            rel_l2: rel,
            max_abs: mx,
        });
        vals.insert(node.output, want);
        for &t in &node.inputs {
            if last_use[t] == si && !matches!(graph.tensor(t).kind, TensorKind::Weight { .. }) {
                vals.remove(&t);
            }
        }
        Ok(!(stop_at_first && rel > tol))
    })?;
    Ok(report)
}

/// The first step whose output's relative L2 error against the CPU path exceeds `tol`, if any.
pub fn first_divergence(gpu: &mut GpuExecutor, weights: &Weights, inputs: &Inputs, tol: f64) -> Result<Option<Divergence>> {
    let steps = compare_steps(gpu, weights, inputs, tol, true)?;
    Ok(steps.into_iter().find(|s| s.rel_l2 > tol))
}
