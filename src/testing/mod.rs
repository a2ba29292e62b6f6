//! Support for tests, benchmarks and `strajnet compare`: tensor comparisons with the golden
//! files' crop conventions ([`compare`]), single ops on the CPU path ([`cpu_eval_op`]) and the
//! model's stages run on their own ([`StageRunner`]).

pub mod compare;
pub mod fuzz;
pub mod ops;
pub use compare::{compare_files, crop, error_stats, errors, golden_window, Comparison};

use crate::config::{dims, Preset};
use crate::cpu::kernels::KernelSet;
use crate::cpu::{CpuModel, PreparedWeights};
use crate::error::Result;
use crate::exec::{Capture, ExecModel, ExecSession};
use crate::model::{Graph, Op};
use crate::tensors::Array;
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

/// Which kernel runs each shape class of the CPU path with the kernel set `kernels` on this
/// machine, as `(shape class, kernel)` (printed by `strajnet bench`); an error where the CPU
/// cannot run the set.
pub fn cpu_kernel_choices(kernels: crate::CpuKernels) -> Result<Vec<(&'static str, String)>> {
    Ok(KernelSet::resolve(kernels)?.choices())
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

/// Deterministic synthetic inputs of the right shapes (a few occupied cells, small flows, a map
/// pattern and some valid actors), so that every branch of the model does real work.
pub fn synthetic_inputs(preset: Preset, batch: usize) -> Inputs {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let g = preset.grid();
    let mut arr = |shape: &[usize], f: &mut dyn FnMut(f64) -> f32| {
        let n = shape.iter().product();
        Array::new(shape, (0..n).map(|_| f(next())).collect())
    };
    Inputs {
        ogm: arr(&[batch, g, g, dims::STEPS], &mut |u| (u < 0.05) as u8 as f32),
        map_image: arr(&[batch, dims::MAP, dims::MAP, 3], &mut |u| ((u * 256.0).floor() as f32 - 128.0) / 256.0),
        vec_flow: arr(&[batch, g, g, 2], &mut |u| ((u * 64.0).floor() as f32 - 32.0) / 16.0),
        actors: arr(&[batch, dims::ACTORS, dims::STEPS, dims::FEATURES], &mut |u| {
            if u < 0.3 {
                0.0
            } else {
                (u as f32 - 0.5) * 4.0
            }
        }),
        occl_actors: arr(&[batch, dims::OCCL_ACTORS, dims::STEPS, dims::FEATURES], &mut |u| {
            if u < 0.5 {
                0.0
            } else {
                (u as f32 - 0.5) * 4.0
            }
        }),
    }
}
