//! Support for tests, benchmarks and `strajnet compare`: tensor comparisons with the golden
//! files' crop conventions ([`compare`]), single ops on the CPU path ([`cpu_eval_op`]) and the
//! model's stages run on their own ([`StageRunner`]).

pub mod compare;
pub mod fuzz;
pub mod ops;
pub use crate::stats::error_stats;
pub use compare::{compare_files, crop, errors, golden_window, Comparison};

use crate::cpu::kernels::KernelSet;
use crate::cpu::CpuModel;
use crate::error::Result;
use crate::exec::{Capture, ExecModel, ExecSession};
use crate::model::{Graph, Op};
use crate::tensors::Array;
use crate::weights::PreparedWeights;
use crate::{Inputs, Model};
use std::sync::Arc;

/// Evaluate one op on the CPU path, as a one-node graph on a CPU session (inputs in the op's
/// input order, every one a graph input).
pub fn cpu_eval_op(op: &Op, inputs: &[&Array], out_shape: &[usize]) -> Result<Array> {
    let shapes: Vec<&[usize]> = inputs.iter().map(|a| &a.shape[..]).collect();
    let graph = Arc::new(Graph::single_op(op, &shapes, out_shape));
    let model = CpuModel::new(Arc::new(PreparedWeights::default()), Some(1), KernelSet::best())?;
    Ok(model.session()?.run(&graph, inputs, Capture::None, false)?.output)
}

/// One stage of the model ([`crate::model::Stage`]) with the inputs it reads from one full run,
/// ready to be run on its own on the model's backend (for per-stage benchmarks).
pub struct StageRunner {
    name: String,
    flops: crate::model::Flops,
    graph: Arc<Graph>,
    feeds: Vec<Array>,
    session: Box<dyn ExecSession>,
}

impl StageRunner {
    /// Every stage of `model` on `inputs`: one full run keeps every tensor, then each stage
    /// becomes a graph of its own fed with the tensors it reads.
    pub fn all(model: &Model, inputs: &Inputs) -> Result<Vec<StageRunner>> {
        let (graph, feeds) = model.feeds(inputs)?;
        let full = model.exec_session()?.run(&graph, &feeds, Capture::All, false)?;
        let value = |t: usize| -> Array {
            if let Some(i) = graph.inputs.iter().position(|(_, id)| *id == t) {
                return feeds[i].clone();
            }
            full.captured.iter().find(|(id, _)| *id == t).map(|(_, a)| a.clone()).expect("every node output is captured")
        };
        let mut out = Vec::new();
        for stage in graph.stages() {
            let (sub, sources) = graph.subgraph(stage.nodes.clone());
            out.push(StageRunner {
                flops: graph.nodes_flops(stage.nodes.clone()),
                name: stage.name,
                graph: Arc::new(sub),
                feeds: sources.into_iter().map(value).collect(),
                session: model.exec_session()?,
            });
        }
        Ok(out)
    }

    /// The stage's name (`encoder.stage1`, `decoder.up2`, ...).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// FLOPs the stage executes.
    pub fn flops(&self) -> u64 {
        self.flops.executed
    }

    /// FLOPs of the stage as the model defines it (MODEL.md section 16).
    pub fn model_flops(&self) -> u64 {
        self.flops.model
    }

    /// Run the stage once; returns its last node's output.
    pub fn run(&mut self) -> Result<Array> {
        let feeds: Vec<&Array> = self.feeds.iter().collect();
        Ok(self.session.run(&self.graph, &feeds, Capture::None, false)?.output)
    }
}
