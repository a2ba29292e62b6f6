//! The CPU reference executor: one small function per op family ([`eval_op`] dispatches), run
//! node by node over the model graph. It is the oracle the GPU path is tested against.

pub mod act;
pub mod attention;
pub mod conv;
pub mod dense;
pub mod layout;
pub mod matmul;
pub mod pool;

use crate::config::Preset;
use crate::engine::RunOptions;
use crate::error::Result;
use crate::io::{Inputs, Outputs};
use crate::model::{self, Graph, Op, TensorKind};
use crate::tensors::Array;
use crate::weights::Weights;
use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};

/// Evaluate one op on its inputs (in the node's input order); `out_shape` is the node's output.
pub fn eval_op(op: &Op, inputs: &[&Array], out_shape: &[usize]) -> Array {
    let x = inputs[0];
    let xs = &x.shape[..];
    let last = |a: &Array| *a.shape.last().unwrap();
    let data = match op {
        Op::Dense { act, bias, residual } => {
            let w = inputs[1];
            let mut i = 2;
            let b = bias.then(|| {
                i += 1;
                &inputs[2].data[..]
            });
            let r = residual.then(|| &inputs[i].data[..]);
            dense::dense(&x.data, &w.data, w.shape[0], w.shape[1], b, *act, r)
        }
        Op::LayerNorm { eps, act } => dense::layer_norm(&x.data, last(x), &inputs[1].data, &inputs[2].data, *eps, *act),
        Op::Add { broadcast } => layout::add(&x.data, xs, &inputs[1].data, *broadcast),
        Op::Patchify { p } => layout::patchify(&x.data, xs, *p),
        Op::Window { top, left, h, w } => layout::window(&x.data, xs, *top, *left, *h, *w),
        Op::WindowAttention { heads, window, shift } => {
            attention::window_attention(&x.data, xs, &inputs[1].data, *heads, *window, *shift)
        }
        Op::MergeGather => layout::merge_gather(&x.data, xs),
        Op::GroupedConv3x3 { groups } => {
            conv::grouped_conv3x3(&x.data, xs, &inputs[1].data, &inputs[2].data, last(inputs[1]), *groups)
        }
        Op::GroupProject { groups, act } => conv::group_project(&x.data, xs, &inputs[1].data, *groups, inputs[1].shape[1], *act),
        Op::AddRefGrid => layout::add_ref_grid(&x.data, xs),
        Op::DeformAttention { heads } => {
            attention::deform_attention(&x.data, &inputs[1].data, &inputs[2].data, &inputs[3].data, &inputs[4].data, xs, *heads)
        }
        Op::Repeat { n } => layout::repeat(&x.data, xs[0], *n),
        Op::Slice { axis, start, len } => layout::slice(&x.data, xs, *axis, *start, *len),
        Op::Concat { axis } => {
            let parts: Vec<(&[f32], &[usize])> = inputs.iter().map(|a| (&a.data[..], &a.shape[..])).collect();
            layout::concat(&parts, *axis)
        }
        Op::Reshape => {
            let mut v = pool::zeroed(x.len());
            v.copy_from_slice(&x.data);
            v
        }
        Op::StepMask => layout::step_mask(&x.data, last(x)),
        Op::AnyValid => layout::any_valid(&x.data, last(x)),
        Op::MaskRows => layout::mask_rows(&x.data, &inputs[1].data, last(x)),
        Op::Attention { heads, head_dim, query_mask } => {
            let (q, k, v) = (inputs[0], inputs[1], inputs[2]);
            let (qm, km) = if *query_mask { (Some(&inputs[3].data[..]), inputs[4]) } else { (None, inputs[3]) };
            let n = q.shape[q.shape.len() - 2];
            let m = k.shape[k.shape.len() - 2];
            let groups = q.len() / (n * heads * head_dim);
            attention::masked_attention(&q.data, &k.data, &v.data, qm, &km.data, groups, n, m, *heads, *head_dim)
        }
        Op::MaxPool { axis } => layout::max_pool(&x.data, xs, *axis),
        Op::UpConv3x3 { act } => conv::up_conv3x3(&x.data, xs, &inputs[1].data, &inputs[2].data, last(inputs[1]), *act),
        Op::Conv3x3 { act } => conv::conv3x3(&x.data, xs, &inputs[1].data, &inputs[2].data, last(inputs[1]), *act),
        Op::TimeConv { act, residual } => conv::time_conv(
            &x.data,
            xs,
            &inputs[1].data,
            &inputs[2].data,
            last(inputs[1]),
            *act,
            residual.then(|| &inputs[3].data[..]),
        ),
        Op::Logits => layout::logits(&x.data, &inputs[1].data, xs),
    };
    Array::new(out_shape, data)
}

/// The model graph and its prepared weights for one preset; graphs are built per batch size.
pub struct CpuExecutor {
    weights: Weights,
    graphs: HashMap<usize, (Graph, HashMap<usize, Array>)>,
    /// Wall time per MODEL.md section of the last run (for `bench` / `--repeat`).
    pub last_timings: Vec<(String, Duration, u64)>,
}

impl CpuExecutor {
    pub fn new(weights: Weights) -> Self {
        CpuExecutor { weights, graphs: HashMap::new(), last_timings: vec![] }
    }

    pub fn preset(&self) -> Preset {
        self.weights.preset
    }

    pub fn describe(&self) -> String {
        format!("cpu ({} threads)", rayon::current_num_threads())
    }

    fn prepare(&mut self, batch: usize) {
        if !self.graphs.contains_key(&batch) {
            let g = model::build(self.weights.preset, batch);
            let w = model::prepare::weights(&g, &self.weights).into_iter().collect();
            self.graphs.insert(batch, (g, w));
        }
    }

    /// The graph for `batch` (built on first use).
    pub fn graph(&mut self, batch: usize) -> &Graph {
        self.prepare(batch);
        &self.graphs[&batch].0
    }

    pub fn run(&mut self, inputs: &Inputs, opts: RunOptions) -> Result<Outputs> {
        let mut all = BTreeMap::new();
        let logits = self.run_graph(inputs, |t, a| {
            if let Some(name) = &t.inter {
                if opts.intermediates {
                    all.insert(name.clone(), a.clone());
                }
            }
        })?;
        Ok(Outputs { logits, intermediates: all })
    }

    /// Run every node; `observe` sees each produced tensor (for intermediates and `--check`).
    pub fn run_graph(&mut self, inputs: &Inputs, mut observe: impl FnMut(&model::TensorDef, &Array)) -> Result<Array> {
        let batch = inputs.batch();
        self.prepare(batch);
        let (g, weights) = &self.graphs[&batch];
        let mut values: Vec<Option<Array>> = vec![None; g.tensors.len()];
        for (name, id) in &g.inputs {
            let a = inputs.by_name(name).unwrap_or_else(|| unreachable!("unknown graph input {name}"));
            let mut v = pool::zeroed(a.len());
            v.copy_from_slice(&a.data);
            values[*id] = Some(Array::new(&a.shape, v));
        }
        // Free each activation after its last consumer.
        let mut last_use = vec![usize::MAX; g.tensors.len()];
        for (i, n) in g.nodes.iter().enumerate() {
            for &t in &n.inputs {
                last_use[t] = i;
            }
        }
        let mut timings: Vec<(String, Duration, u64)> = vec![];
        let mut per_family: BTreeMap<&'static str, (Duration, u64)> = BTreeMap::new();
        for (i, node) in g.nodes.iter().enumerate() {
            let start = Instant::now();
            let ins: Vec<&Array> = node
                .inputs
                .iter()
                .map(|&t| match &g.tensors[t].kind {
                    TensorKind::Weight { .. } => &weights[&t],
                    _ => values[t].as_ref().expect("graph order: input computed before use"),
                })
                .collect();
            let out = eval_op(&node.op, &ins, &g.tensors[node.output].shape);
            observe(&g.tensors[node.output], &out);
            values[node.output] = Some(out);
            for &t in &node.inputs {
                if last_use[t] == i && !matches!(g.tensors[t].kind, TensorKind::Weight { .. }) {
                    if let Some(a) = values[t].take() {
                        pool::recycle(a.data);
                    }
                }
            }
            let stage = stage_of(&node.label);
            let (el, fl) = (start.elapsed(), g.flops(node));
            let f = per_family.entry(node.op.family()).or_default();
            f.0 += el;
            f.1 += fl;
            match timings.last_mut() {
                Some((s, d, f)) if *s == stage => {
                    *d += el;
                    *f += fl;
                }
                _ => timings.push((stage, el, fl)),
            }
        }
        self.last_timings = timings;
        if std::env::var_os("STRAJNET_PROFILE").is_some() {
            for (fam, (d, fl)) in &per_family {
                let ms = d.as_secs_f64() * 1e3;
                eprintln!(
                    "profile {fam:18} {ms:9.1} ms {:9.2} GFLOP {:7.1} GFLOP/s",
                    *fl as f64 / 1e9,
                    *fl as f64 / 1e6 / ms.max(1e-9)
                );
            }
        }
        Ok(values[g.output].take().expect("logits computed"))
    }
}

/// The stage a node label belongs to, for per-stage timings (`encoder.stage1`, `decoder.up2`, ...).
pub fn stage_of(label: &str) -> String {
    let parts: Vec<&str> = label.split('.').collect();
    match parts.as_slice() {
        ["encoder", "patch_embed", ..]
        | ["encoder", "flow_norm", ..]
        | ["encoder", "embed", ..]
        | ["encoder", "embed_norm", ..] => "encoder.patch_embed".into(),
        ["encoder", "skip", ..] => "encoder.skips".into(),
        [a, b, ..] if *a == "encoder" || *a == "decoder" => format!("{a}.{b}"),
        ["cross", "query", ..] => "queries".into(),
        ["cross", ..] => "cross".into(),
        ["traj", ..] => "traj".into(),
        [a, ..] => a.to_string(),
        [] => String::new(),
    }
}
