//! The CPU reference executor: one small function per op family ([`eval_op`] dispatches), run
//! node by node over the model graph. It is the oracle the GPU path is tested against.
//!
//! A [`CpuSession`] plans each graph it runs once: activations are assigned to slots by
//! liveness ([`crate::alloc`], the same assignment the GPU plan uses), each slot one buffer
//! allocated when the plan is made, so a session's activation memory is known before its first
//! run and does not grow with the number of runs. Kernel scratch comes from the session's
//! [`workspace::Workspace`].

pub mod act;
pub mod attention;
pub mod conv;
pub mod dense;
pub mod kernels;
pub mod layout;
pub mod matmul;
pub(crate) mod workspace;

use crate::alloc::{self, Liveness, Slots};
use crate::error::{Error, Result};
use crate::exec::{Capture, ExecModel, ExecSession, PlanCache, RunOutput, StageTime};
use crate::model::{Act, Graph, Op, TensorId, TensorKind};
use crate::tensors::Array;
use crate::weights::PreparedWeights;
use kernels::{KernelSet, Own, ProductClass};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use workspace::Workspace;

/// A tensor's data and shape, as an op reads it.
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    pub data: &'a [f32],
    pub shape: &'a [usize],
}

impl<'a> From<&'a Array> for View<'a> {
    fn from(a: &'a Array) -> Self {
        View { data: &a.data, shape: &a.shape }
    }
}

/// What an op needs besides its operands: the model's kernel set and the session's scratch.
#[derive(Clone, Copy)]
pub(crate) struct Cx<'a> {
    pub kernels: KernelSet,
    pub ws: &'a Workspace,
}

impl Cx<'_> {
    /// The own kernels that run products of `class` (`None`: the `gemm` crate runs them).
    pub fn own(&self, class: ProductClass) -> Option<Own> {
        self.kernels.own_for(class)
    }
}

/// Evaluate one op on its inputs (in the node's input order) into `out`, which holds exactly the
/// node's output (`out_shape`); every element of `out` is written. `packed`: the weight operand
/// (input 1) of a matrix-product op as a [`kernels::Packed`] copy, read instead of `inputs[1]`.
pub(crate) fn eval_op(op: &Op, inputs: &[View], packed: Option<&kernels::Packed>, out: &mut [f32], cx: Cx) {
    let x = inputs[0];
    let xs = x.shape;
    let last = |a: View| *a.shape.last().unwrap();
    // The product ops' weight operand: (data, row stride).
    let wmat = || packed.map_or_else(|| (inputs[1].data, last(inputs[1])), |p| (p.data(), p.ld));
    // A conv's weights, bias (input 2) and activation.
    let conv_w = |act: Act| {
        let (w, ld) = wmat();
        conv::ConvW { w, ld, bias: inputs[2].data, co: last(inputs[1]), act }
    };
    match op {
        Op::Dense { act, bias, residual } => {
            let w = inputs[1];
            let (wd, ld) = wmat();
            let mut i = 2;
            let b = bias.then(|| {
                i += 1;
                inputs[2].data
            });
            let r = residual.then(|| inputs[i].data);
            dense::dense(x.data, dense::Linear { w: wd, ld, k: w.shape[0], n: w.shape[1], bias: b, act: *act }, r, out, cx)
        }
        Op::LayerNorm { eps, act } => {
            let norm = dense::Norm { gamma: inputs[1].data, beta: inputs[2].data, eps: *eps, act: *act };
            dense::layer_norm(x.data, last(x), norm, out)
        }
        Op::Add { broadcast } => layout::add(x.data, xs, inputs[1].data, *broadcast, out),
        Op::Patchify { p } => layout::patchify(x.data, xs, *p, out),
        Op::Window { top, left, h, w } => layout::window(x.data, xs, *top, *left, *h, *w, out),
        Op::WindowAttention { heads, window, shift } => {
            let windows = attention::Windows { heads: *heads, win: *window, shift: *shift };
            attention::window_attention(x, inputs[1].data, windows, out, cx)
        }
        Op::MergeGather => layout::merge_gather(x.data, xs, out),
        Op::GroupedConv3x3 { groups } => {
            let wt = conv::GroupedW { w: inputs[1].data, bias: inputs[2].data, co: last(inputs[1]), groups: *groups };
            conv::grouped_conv3x3(x, wt, out, cx.ws)
        }
        Op::GroupProject { groups, act } => {
            let proj = conv::GroupProjection { p: inputs[1].data, o: inputs[1].shape[1], groups: *groups, act: *act };
            conv::group_project(x, proj, out)
        }
        Op::AddRefGrid => layout::add_ref_grid(x.data, xs, out),
        Op::DeformAttention { heads } => {
            let (qkv, pos_rpe) = ([x.data, inputs[1].data, inputs[2].data], (inputs[3].data, inputs[4].data));
            attention::deform_attention(qkv, pos_rpe, xs, *heads, out)
        }
        Op::Repeat { n } => layout::repeat(x.data, xs[0], *n, out),
        Op::Slice { axis, start, len } => layout::slice(x.data, xs, *axis, *start, *len, out),
        Op::Concat { axis } => {
            let parts: Vec<(&[f32], &[usize])> = inputs.iter().map(|a| (a.data, a.shape)).collect();
            layout::concat(&parts, *axis, out)
        }
        Op::Reshape => out.copy_from_slice(x.data),
        Op::StepMask => layout::step_mask(x.data, last(x), out),
        Op::AnyValid => layout::any_valid(x.data, last(x), out),
        Op::MaskRows => layout::mask_rows(x.data, inputs[1].data, last(x), out),
        Op::Attention { heads, head_dim, query_mask } => {
            let (q, k, v) = (inputs[0], inputs[1], inputs[2]);
            let (qm, km) = if *query_mask { (Some(inputs[3].data), inputs[4]) } else { (None, inputs[3]) };
            let n = q.shape[q.shape.len() - 2];
            let m = k.shape[k.shape.len() - 2];
            let groups = q.data.len() / (n * heads * head_dim);
            let sz = attention::Heads { groups, n, m, heads: *heads, d: *head_dim };
            attention::masked_attention([q.data, k.data, v.data], (qm, km.data), sz, out, cx)
        }
        Op::MaxPool { axis } => layout::max_pool(x.data, xs, *axis, out),
        Op::UpConv3x3 { act } => conv::up_conv3x3(x, conv_w(*act), out, cx),
        Op::Conv3x3 { act } => conv::conv3x3(x, conv_w(*act), out, cx),
        Op::TimeConv { act, residual } => conv::time_conv(x, conv_w(*act), residual.then(|| inputs[3].data), out, cx),
        Op::Logits => layout::logits(x.data, inputs[1].data, xs, out),
    }
}

/// Packed copies of the weights the own kernels multiply with ([`kernels::Packed`]), by
/// tensor name: made once per model, when the first plan that uses a weight is made, and shared
/// by all its sessions (bounded by the model's weights).
type PackCache = Arc<Mutex<HashMap<String, Arc<kernels::Packed>>>>;

/// The CPU backend's shared part: prepared weights, their packed copies, the kernel set and,
/// optionally, its own thread pool.
pub(crate) struct CpuModel {
    weights: Arc<PreparedWeights>,
    packs: PackCache,
    pool: Option<Arc<rayon::ThreadPool>>,
    kernels: KernelSet,
}

impl CpuModel {
    /// `threads`: the size of the model's own thread pool (`None`: rayon's global pool, one
    /// thread per core); `kernels`: the kernel set (one this CPU runs: [`KernelSet::resolve`]).
    pub fn new(weights: Arc<PreparedWeights>, threads: Option<usize>, kernels: KernelSet) -> Result<CpuModel> {
        if !kernels.detected() {
            return Err(Error::Config(format!("this CPU cannot run the `{}` kernels", kernels.name())));
        }
        let pool = match threads {
            None => None,
            Some(0) => return Err(Error::Config("the CPU backend needs at least one thread".into())),
            Some(n) => Some(Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .thread_name(|i| format!("strajnet-cpu-{i}"))
                    .build()
                    .map_err(|e| Error::Config(format!("cannot start {n} CPU threads: {e}")))?,
            )),
        };
        Ok(CpuModel { weights, packs: PackCache::default(), pool, kernels })
    }

    fn threads(&self) -> usize {
        self.pool.as_ref().map_or_else(rayon::current_num_threads, |p| p.current_num_threads())
    }
}

impl ExecModel for CpuModel {
    fn describe(&self) -> String {
        format!("cpu ({} threads, {})", self.threads(), self.kernels.describe())
    }

    fn cpu_kernels(&self) -> Option<KernelSet> {
        Some(self.kernels)
    }

    fn is_gpu(&self) -> bool {
        false
    }

    fn session(&self) -> Result<Box<dyn ExecSession>> {
        Ok(Box::new(CpuSession {
            weights: self.weights.clone(),
            packs: self.packs.clone(),
            pool: self.pool.clone(),
            plans: PlanCache::new(4),
            workspace: Workspace::new(),
            kernels: self.kernels,
        }))
    }
}

/// Where a tensor's data lives during a run.
#[derive(Clone, Copy, Debug)]
enum Home {
    /// The feed of graph input `i`.
    Feed(usize),
    /// A prepared weight (index into the plan's weight list).
    Weight(usize),
    /// An activation slot.
    Slot(usize),
    /// Nowhere: an intermediate that a fused step never materialises.
    Fused,
}

/// A graph planned for the CPU: where every tensor lives, the slot buffers, and the packed weight
/// operand of each product node.
struct CpuPlan {
    homes: Vec<Home>,
    weights: Arc<PreparedWeights>,
    weight_names: Vec<String>,
    packed: Vec<Option<Arc<kernels::Packed>>>,
    /// [`fusions`]: node `i` and `i+1` run as one step.
    fused: Vec<bool>,
    buffers: Vec<Vec<f32>>,
    capture: Vec<TensorId>,
}

/// The weight of `node` that the own kernels read as the right-hand matrix of their products
/// (a graph weight, not a fed tensor), where the kernel set has own kernels.
fn packable(graph: &Graph, node: &crate::model::Node, kernels: KernelSet) -> Option<TensorId> {
    let w = *node.inputs.get(1)?;
    let wide = graph.tensors[w].shape.last().is_some_and(|&n| n > 4);
    let class = match node.op {
        Op::Dense { .. } | Op::TimeConv { .. } => ProductClass::Dense,
        Op::UpConv3x3 { .. } => ProductClass::Conv,
        Op::Conv3x3 { .. } if wide => ProductClass::Conv,
        _ => return None,
    };
    kernels.own_for(class)?;
    matches!(graph.tensors[w].kind, TensorKind::Weight { .. }).then_some(w)
}

/// The CPU plan's fusions: `fused[i]` is true where node `i` and node `i+1` run as one step,
/// which is where an Up2 conv (ELU or none) feeds a 3x3 conv with at most 4 outputs (the heads)
/// and nothing else reads the Up2 conv's output: not another node, not the caller (`keep`,
/// the graph output). With every tensor kept (`Capture::All`) nothing is fused, so each node's
/// output is computed and compared on its own. The fallback fuses nothing.
fn fusions(graph: &Graph, keep: &[TensorId], kernels: KernelSet) -> Vec<bool> {
    let mut fused = vec![false; graph.nodes.len()];
    if kernels.own_for(ProductClass::Conv).is_none() || kernels.own_for(ProductClass::Head).is_none() {
        return fused;
    }
    for i in 0..graph.nodes.len().saturating_sub(1) {
        let (a, b) = (&graph.nodes[i], &graph.nodes[i + 1]);
        let t = a.output;
        let narrow_head = matches!(b.op, Op::Conv3x3 { .. })
            && b.inputs[0] == t
            && graph.tensors[b.inputs[1]].shape.last().is_some_and(|&n| n <= 4);
        let readers = graph.nodes.iter().filter(|n| n.inputs.contains(&t)).count();
        fused[i] = matches!(a.op, Op::UpConv3x3 { act: Act::Elu | Act::None })
            && narrow_head
            && readers == 1
            && t != graph.output
            && !keep.contains(&t)
            && (i == 0 || !fused[i - 1]);
    }
    fused
}

/// Lifetimes as the fused plan runs them: a fused step reads its first node's inputs while it
/// writes its second node's output, so those inputs stay live through the second node.
fn live_with_fusions(graph: &Graph, keep: &[TensorId], fused: &[bool]) -> Liveness {
    let mut live = Liveness::of(graph, keep);
    for (i, &f) in fused.iter().enumerate() {
        if f {
            for &t in &graph.nodes[i].inputs {
                let r = live.root[t];
                if live.last[r] != usize::MAX {
                    live.last[r] = live.last[r].max(i + 1);
                }
            }
        }
    }
    live
}

/// The tensors that fused steps never materialise (no slot).
fn fused_away(graph: &Graph, fused: &[bool]) -> Vec<bool> {
    let mut away = vec![false; graph.tensors.len()];
    for (i, &f) in fused.iter().enumerate() {
        if f {
            away[graph.nodes[i].output] = true;
        }
    }
    away
}

impl CpuPlan {
    fn new(
        graph: &Graph,
        weights: &Arc<PreparedWeights>,
        packs: &PackCache,
        capture: Capture,
        kernels: KernelSet,
    ) -> Result<CpuPlan> {
        let keep = capture.tensors(graph);
        let fused = fusions(graph, &keep, kernels);
        let live = live_with_fusions(graph, &keep, &fused);
        let away = fused_away(graph, &fused);
        let slots = plan_slots(graph, &live, &away);
        let mut weight_names = Vec::new();
        let mut homes = Vec::with_capacity(graph.tensors.len());
        for (t, td) in graph.tensors.iter().enumerate() {
            let root = live.root[t];
            homes.push(match &graph.tensors[root].kind {
                TensorKind::Input => Home::Feed(
                    graph.inputs.iter().position(|(_, id)| *id == root).expect("graph inputs are listed in Graph::inputs"),
                ),
                TensorKind::Weight { .. } => {
                    weights.get(&td.name)?;
                    weight_names.push(td.name.clone());
                    Home::Weight(weight_names.len() - 1)
                }
                TensorKind::Activation if away[root] => Home::Fused,
                TensorKind::Activation => Home::Slot(slots.slot_of[t].expect("every activation has a slot")),
            });
        }
        let mut packed = Vec::with_capacity(graph.nodes.len());
        for node in &graph.nodes {
            packed.push(match packable(graph, node, kernels) {
                None => None,
                Some(w) => {
                    let td = &graph.tensors[w];
                    let mut cache = packs.lock().unwrap_or_else(|e| e.into_inner());
                    let p = match cache.get(&td.name) {
                        Some(p) => p.clone(),
                        None => {
                            let n = *td.shape.last().expect("a weight matrix");
                            let p = Arc::new(kernels::Packed::new(&weights.get(&td.name)?.data, td.numel() / n, n));
                            cache.insert(td.name.clone(), p.clone());
                            p
                        }
                    };
                    Some(p)
                }
            });
        }
        let buffers = slots.size.iter().map(|&n| vec![0.0f32; n as usize]).collect();
        Ok(CpuPlan { homes, weights: weights.clone(), weight_names, packed, fused, buffers, capture: keep })
    }
}

/// Every activation of `graph` in a slot, sized in f32 values, except those fused away.
fn plan_slots(graph: &Graph, live: &Liveness, away: &[bool]) -> Slots {
    alloc::assign(graph, live, |t| !away[t], |t| graph.tensors[t].numel() as u64, true)
}

/// One stream of CPU runs: plans (with their activation buffers) and kernel scratch.
pub(crate) struct CpuSession {
    weights: Arc<PreparedWeights>,
    packs: PackCache,
    pool: Option<Arc<rayon::ThreadPool>>,
    plans: PlanCache<CpuPlan>,
    workspace: Workspace,
    kernels: KernelSet,
}

impl ExecSession for CpuSession {
    fn run(&mut self, graph: &Arc<Graph>, feeds: &[&Array], capture: Capture, profile: bool) -> Result<RunOutput> {
        let weights = self.weights.clone();
        let packs = &self.packs;
        let kernels = self.kernels;
        let plan = self.plans.get_or_try_insert(graph, capture, || CpuPlan::new(graph, &weights, packs, capture, kernels))?;
        let cx = Cx { kernels, ws: &self.workspace };
        match &self.pool {
            Some(pool) => pool.install(|| run_plan(plan, graph, feeds, cx, profile)),
            None => run_plan(plan, graph, feeds, cx, profile),
        }
    }

    fn activation_bytes(&self, graph: &Graph, capture: Capture) -> Result<u64> {
        Ok(activation_bytes(graph, capture, self.kernels))
    }
}

/// Bytes of CPU activation storage for `graph` with `capture` on `kernels` (what a session
/// allocates; the fallback fuses nothing, so it needs more).
pub(crate) fn activation_bytes(graph: &Graph, capture: Capture, kernels: KernelSet) -> u64 {
    let keep = capture.tensors(graph);
    let fused = fusions(graph, &keep, kernels);
    let live = live_with_fusions(graph, &keep, &fused);
    let away = fused_away(graph, &fused);
    4 * plan_slots(graph, &live, &away).total()
}

fn run_plan(plan: &mut CpuPlan, graph: &Graph, feeds: &[&Array], cx: Cx, profile: bool) -> Result<RunOutput> {
    let weights = plan.weights.clone();
    let weight_arrays: Vec<&Array> = plan.weight_names.iter().map(|n| weights.get(n)).collect::<Result<_>>()?;
    let mut node_seconds = vec![0f64; graph.nodes.len()];
    for (i, node) in graph.nodes.iter().enumerate() {
        let start = Instant::now();
        if i > 0 && plan.fused[i - 1] {
            continue; // ran with the node before it
        }
        // A fused step writes the second node's output.
        let step_out = if plan.fused[i] { &graph.nodes[i + 1] } else { node };
        let out_t = step_out.output;
        if node.op == Op::Reshape {
            continue; // the output shares its input's storage
        }
        let Home::Slot(os) = plan.homes[out_t] else { unreachable!("node outputs are activations") };
        let mut out_buf = std::mem::take(&mut plan.buffers[os]);
        {
            let data = |t: TensorId| -> &[f32] {
                let n = graph.tensors[t].numel();
                match plan.homes[t] {
                    Home::Feed(f) => &feeds[f].data[..n],
                    Home::Weight(w) => &weight_arrays[w].data[..n],
                    Home::Slot(s) => {
                        debug_assert!(s != os, "an op's input and output never share a slot");
                        &plan.buffers[s][..n]
                    }
                    Home::Fused => unreachable!("a fused-away tensor is never read"),
                }
            };
            let view = |t: TensorId| View { data: data(t), shape: &graph.tensors[t].shape };
            let ins: Vec<View> = node.inputs.iter().map(|&t| view(t)).collect();
            let out = &mut out_buf[..graph.tensors[out_t].numel()];
            match (&node.op, &step_out.op) {
                (Op::UpConv3x3 { act }, Op::Conv3x3 { act: hact }) if plan.fused[i] => {
                    let p = plan.packed[i].as_deref().expect("fused Up2 convs run on packed weights");
                    let (hw, hb) = (view(step_out.inputs[1]), view(step_out.inputs[2]));
                    let up =
                        conv::ConvW { w: p.data(), ld: p.ld, bias: ins[2].data, co: *ins[1].shape.last().unwrap(), act: *act };
                    let hco = *hw.shape.last().unwrap();
                    let head = conv::ConvW { w: hw.data, ld: hco, bias: hb.data, co: hco, act: *hact };
                    conv::up_conv3x3_head(ins[0], up, head, out, cx)
                }
                _ => eval_op(&node.op, &ins, plan.packed[i].as_deref(), out, cx),
            }
        }
        plan.buffers[os] = out_buf;
        node_seconds[i] = start.elapsed().as_secs_f64();
    }
    let read = |t: TensorId| -> Array {
        let td = &graph.tensors[t];
        let data = match plan.homes[t] {
            Home::Feed(f) => feeds[f].data.clone(),
            Home::Weight(w) => weight_arrays[w].data.clone(),
            Home::Slot(s) => plan.buffers[s][..td.numel()].to_vec(),
            Home::Fused => unreachable!("fused-away tensors are never kept"),
        };
        Array::new(&td.shape, data)
    };
    // A stage whose nodes all ran inside the step of the stage before it (a fusion) is reported
    // with that stage, as `first+second`, so that no stage shows a time it did not take.
    let stages = if profile {
        let mut out: Vec<StageTime> = Vec::new();
        for s in graph.stages() {
            let f = graph.nodes_flops(s.nodes.clone());
            let t = StageTime {
                section: s.section,
                nodes: s.nodes.len(),
                seconds: node_seconds[s.nodes.clone()].iter().sum(),
                flops: f.executed,
                model_flops: f.model,
                stage: s.name,
            };
            let inside_previous = s.nodes.clone().all(|i| i > 0 && plan.fused[i - 1]);
            match out.last_mut() {
                Some(prev) if inside_previous => {
                    let short = t.stage.rsplit('.').next().unwrap_or(&t.stage).to_string();
                    prev.stage = format!("{}+{short}", prev.stage);
                    prev.nodes += t.nodes;
                    prev.seconds += t.seconds;
                    prev.flops += t.flops;
                    prev.model_flops += t.model_flops;
                }
                _ => out.push(t),
            }
        }
        out
    } else {
        vec![]
    };
    let captured = plan.capture.iter().map(|&t| (t, read(t))).collect();
    Ok(RunOutput { output: read(graph.output), captured, stages })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;

    /// The heads are fused into their Up2 convs only when nothing reads the Up2 conv's output:
    /// never with every tensor captured (step-by-step comparisons), not when the intermediates
    /// are returned, always without capture (where the fused intermediate needs no slot).
    #[test]
    fn fusion_follows_the_capture() {
        let g = crate::model::build(Preset::Paper, 1);
        for k in KernelSet::supported() {
            let count = |c: Capture| fusions(&g, &c.tensors(&g), k).iter().filter(|&&f| f).count();
            assert_eq!(count(Capture::All), 0);
            assert_eq!(count(Capture::Intermediates), 0, "level3 / flow_level3 are intermediates");
            if k.own().is_none() {
                assert_eq!(count(Capture::None), 0, "the fallback fuses nothing");
                continue;
            }
            assert_eq!(count(Capture::None), 2, "{}: occ_head and flow_head", k.name());
            assert!(activation_bytes(&g, Capture::None, k) < activation_bytes(&g, Capture::Intermediates, k));
        }
    }
}
