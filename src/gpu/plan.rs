//! The static dispatch plan: the model graph turned, once per (graph, capture set), into an
//! ordered list of steps (one per [`Unit`](super::fuse::Unit): a node, or nodes fused by
//! [`super::fuse`]), each with its dispatches (kernel, parameter block, bindings, workgroup
//! counts, lowered by the family modules of [`super::lower`]), and an assignment of every tensor
//! to a device buffer. Nothing here touches a device, so `strajnet graph` can print a plan on a
//! machine without a GPU.
//!
//! Buffers: the weights live in one arena (or a few, each within the binding limit) at aligned
//! offsets laid out from the model graph ([`WeightLayout`]); inputs and the output each own a
//! buffer (pinned); activations share a pool assigned by liveness ([`crate::alloc`]: a tensor
//! lives from the first step that touches its storage to the last one). `Reshape` outputs alias
//! their input, views live inside the tensor they view, a batch's outputs are stacked in one
//! allocation. Bindings larger than the adapter's `max_storage_buffer_binding_size` are split:
//! ops that are independent per image or per row (dense, the convolutions) are dispatched per
//! chunk of leading items with binding offsets aligned to `min_storage_buffer_offset_alignment`.

use super::fuse::{self, FuseOptions, Fusion, Loc, Unit};
use super::kernels::{Dtype, Kernel};
use super::lower::{self, Binding, Cx, Dispatch};
use crate::alloc::{self, Liveness};
use crate::config::Preset;
use crate::error::{Error, Result};
use crate::model::{self, Graph, Op, TensorId, TensorKind};
use std::collections::HashMap;
use std::ops::Range;
use std::sync::Arc;

/// The adapter limits and capabilities the planner needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanLimits {
    pub max_binding: u64,
    pub offset_align: u64,
    /// Use the register-only GEMM (software adapters) instead of the workgroup-tiled one.
    pub direct_gemm: bool,
    /// The adapter has subgroup operations (reductions use them).
    pub subgroups: bool,
    /// The cooperative-matrix GEMM's configuration, where the adapter has a usable one (and
    /// it passed its load-time check): Dense, TimeConv and the decoder convolutions use it.
    pub coop: Option<super::kernels::CoopConfig>,
}

impl PlanLimits {
    /// Mesa lavapipe's limits (128 MiB per binding, 256-byte offsets, register-only GEMM): the
    /// plan tests' adapter.
    #[cfg(test)]
    pub const SOFTWARE: PlanLimits =
        PlanLimits { max_binding: 128 << 20, offset_align: 256, direct_gemm: true, subgroups: false, coop: None };
}

/// How a plan is made besides the adapter's limits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanOptions {
    pub limits: PlanLimits,
    /// Share pool buffers between tensors with disjoint lifetimes.
    pub reuse: bool,
    pub dtype: Dtype,
    /// Fuse element-wise ops, norms, slices, concatenations and batches into neighbours.
    pub fuse: bool,
}

impl PlanOptions {
    #[cfg(test)]
    pub fn new(limits: PlanLimits) -> Self {
        PlanOptions { limits, reuse: true, dtype: Dtype::F32, fuse: true }
    }
}

/// One step as executed: a graph node or several fused ones.
#[derive(Clone, Debug)]
pub struct Step {
    /// The graph nodes the step covers (in graph order).
    pub nodes: Vec<usize>,
    pub label: String,
    pub section: &'static str,
    pub stage: String,
    /// The op family, with what was fused (`dense+add`, `layer_norm x8`, ...).
    pub op: String,
    /// Empty for aliasing reshapes and in-place views.
    pub dispatches: Vec<Dispatch>,
    /// FLOPs of its nodes as executed ([`crate::model::Flops::executed`]).
    pub flops: u64,
    /// FLOPs of its nodes as the model defines them ([`crate::model::Flops::model`]).
    pub model_flops: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    Weight,
    Input,
    Output,
    /// Shared by activations with disjoint lifetimes.
    Pool,
}

#[derive(Clone, Debug)]
pub struct BufferSpec {
    pub role: Role,
    pub bytes: u64,
    /// The tensors stored here (aliases and views included).
    pub tensors: Vec<TensorId>,
}

/// The steps of one graph stage ([`crate::model::Stage`]): one compute pass (and one timestamp
/// pair).
#[derive(Clone, Debug)]
pub struct Stage {
    pub name: String,
    pub section: &'static str,
    pub steps: Range<usize>,
    /// Graph nodes executed by the stage's steps.
    pub nodes: usize,
}

/// Where every tensor lives.
#[derive(Clone, Debug)]
pub struct Storage {
    /// Buffer of each materialised tensor.
    pub buffer_of: Vec<Option<usize>>,
    /// Byte offset of each tensor in its buffer.
    pub offset: Vec<u64>,
}

/// Where the weights of a model live: arenas (each within the binding limit) and each weight
/// tensor's arena and byte offset, by graph tensor name, in first-use order at aligned offsets.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WeightLayout {
    pub arenas: Vec<u64>,
    pub place: HashMap<String, (usize, u64)>,
}

impl WeightLayout {
    /// The layout of `g`'s weights for storage precision `dtype`.
    pub fn of(g: &Graph, dtype: Dtype, limits: PlanLimits) -> WeightLayout {
        let align = limits.offset_align.max(256);
        let mut l = WeightLayout::default();
        let mut cur = 0u64;
        for (_, t) in g.weights() {
            if l.place.contains_key(&t.name) {
                continue;
            }
            let bytes = t.numel() as u64 * dtype.bytes();
            if l.arenas.is_empty() || (cur > 0 && cur + bytes > limits.max_binding) {
                if let Some(last) = l.arenas.last_mut() {
                    *last = cur;
                }
                l.arenas.push(0);
                cur = 0;
            }
            l.place.insert(t.name.clone(), (l.arenas.len() - 1, cur));
            cur = (cur + bytes).next_multiple_of(align);
        }
        if let Some(last) = l.arenas.last_mut() {
            *last = cur.max(16);
        }
        l
    }
}

pub struct Plan {
    pub graph: Arc<Graph>,
    /// Tensors kept alive to the end of a run, to be read back besides the output.
    pub keep: Vec<TensorId>,
    pub options: PlanOptions,
    pub steps: Vec<Step>,
    pub stages: Vec<Stage>,
    pub buffers: Vec<BufferSpec>,
    pub storage: Storage,
    /// Sum of all activation allocations (what the pool would need without reuse).
    pub activation_bytes_no_reuse: u64,
}

/// Device memory of a plan, by role.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Memory {
    pub weights: u64,
    pub inputs: u64,
    pub output: u64,
    pub pool: u64,
    pub pool_no_reuse: u64,
}

impl Memory {
    pub fn total(&self) -> u64 {
        self.weights + self.inputs + self.output + self.pool
    }
    pub fn total_no_reuse(&self) -> u64 {
        self.weights + self.inputs + self.output + self.pool_no_reuse
    }
}

fn gpu_err(msg: impl Into<String>) -> Error {
    Error::DeviceLimits(msg.into())
}

impl Plan {
    /// Plan `preset` at batch size `batch` (weights laid out from the same graph).
    pub fn build(preset: Preset, batch: usize, opts: PlanOptions) -> Result<Plan> {
        Self::from_graph(Arc::new(model::build(preset, batch)), opts, &[], None)
    }

    /// Plan `graph`; the tensors in `keep` stay in their buffers until the end of the run.
    /// `weights` is the layout the model uploaded (default: laid out from `graph`).
    pub fn from_graph(
        graph: Arc<Graph>,
        opts: PlanOptions,
        keep: &[TensorId],
        weights: Option<Arc<WeightLayout>>,
    ) -> Result<Plan> {
        let g = &*graph;
        let weights = weights.unwrap_or_else(|| Arc::new(WeightLayout::of(g, opts.dtype, opts.limits)));
        let fusion = fusion_of(g, keep, opts, &weights);
        let (storage, buffers, no_reuse) = assign_storage(g, &fusion, keep, &weights, opts)?;
        let cx = Cx { g, limits: opts.limits, dtype: opts.dtype, fusion: &fusion, storage: &storage };
        let steps = fusion.units.iter().map(|unit| step_of(&cx, unit)).collect::<Result<Vec<Step>>>()?;
        let mut stages: Vec<Stage> = vec![];
        for (i, s) in steps.iter().enumerate() {
            match stages.last_mut() {
                Some(st) if st.name == s.stage => {
                    st.steps.end = i + 1;
                    st.nodes += s.nodes.len();
                }
                _ => stages.push(Stage { name: s.stage.clone(), section: s.section, steps: i..i + 1, nodes: s.nodes.len() }),
            }
        }
        let plan = Plan {
            graph: graph.clone(),
            keep: keep.to_vec(),
            options: opts,
            steps,
            stages,
            buffers,
            storage,
            activation_bytes_no_reuse: no_reuse,
        };
        plan.check_bindings()?;
        Ok(plan)
    }

    pub fn limits(&self) -> PlanLimits {
        self.options.limits
    }

    fn check_bindings(&self) -> Result<()> {
        for s in &self.steps {
            for d in &s.dispatches {
                if d.inputs.len() != d.kernel.inputs() {
                    return Err(Error::Internal(format!(
                        "step `{}`: kernel `{}` reads {} tensors, the lowering bound {}",
                        s.label,
                        d.kernel.entry(),
                        d.kernel.inputs(),
                        d.inputs.len()
                    )));
                }
                for b in std::iter::once(&d.output).chain(&d.inputs) {
                    if b.size > self.limits().max_binding {
                        let name = b.tensor.map(|t| self.graph.tensor(t).name.clone()).unwrap_or_default();
                        return Err(gpu_err(format!(
                            "step `{}` binds `{name}` with {} bytes, more than the adapter's \
                             max_storage_buffer_binding_size of {} bytes",
                            s.label,
                            b.size,
                            self.limits().max_binding
                        )));
                    }
                }
            }
        }
        Ok(())
    }

    /// Absolute byte offset of a binding in its buffer.
    pub fn binding_offset(&self, b: &Binding) -> u64 {
        b.tensor.map_or(0, |t| self.storage.offset[t]) + b.offset
    }

    /// The buffer a binding reads (None: the dummy buffer).
    pub fn binding_buffer(&self, b: &Binding) -> Option<usize> {
        b.tensor.and_then(|t| self.storage.buffer_of[t])
    }

    /// The largest single binding of the plan (the storage-binding limit to request) and the
    /// tensor it binds.
    pub fn largest_binding(&self) -> (u64, String) {
        let mut best = (0u64, String::new());
        for s in &self.steps {
            for d in &s.dispatches {
                for b in std::iter::once(&d.output).chain(&d.inputs) {
                    if b.size > best.0 {
                        best = (b.size, b.tensor.map(|t| self.graph.tensor(t).name.clone()).unwrap_or_default());
                    }
                }
            }
        }
        best
    }

    /// The largest buffer (the buffer-size limit to request) and one tensor it holds.
    pub fn largest_buffer(&self) -> (u64, String) {
        self.buffers
            .iter()
            .max_by_key(|b| b.bytes)
            .map(|b| (b.bytes, b.tensors.first().map(|&t| self.graph.tensor(t).name.clone()).unwrap_or_default()))
            .unwrap_or_default()
    }

    pub fn dispatch_count(&self) -> usize {
        self.steps.iter().map(|s| s.dispatches.len()).sum()
    }

    /// The pipelines the plan uses (kernel and storage precision).
    pub fn kernels(&self) -> Vec<Kernel> {
        let mut k: Vec<Kernel> = self.steps.iter().flat_map(|s| s.dispatches.iter().map(|d| d.kernel)).collect();
        k.sort();
        k.dedup();
        k
    }

    pub fn memory(&self) -> Memory {
        let mut m = Memory { pool_no_reuse: self.activation_bytes_no_reuse, ..Default::default() };
        for b in &self.buffers {
            match b.role {
                Role::Weight => m.weights += b.bytes,
                Role::Input => m.inputs += b.bytes,
                Role::Output => m.output += b.bytes,
                Role::Pool => m.pool += b.bytes,
            }
        }
        m
    }

    /// Bytes a step reads and writes (each binding once, weights included): the memory traffic
    /// of a roofline.
    pub fn step_bytes(&self, s: &Step) -> u64 {
        s.dispatches
            .iter()
            .map(|d| d.output.size + d.inputs.iter().filter(|b| b.tensor.is_some()).map(|b| b.size).sum::<u64>())
            .sum()
    }
}

/// What [`fuse`] decides for `g` with `keep` captured and the weights laid out as `weights`.
fn fusion_of(g: &Graph, keep: &[TensorId], opts: PlanOptions, weights: &WeightLayout) -> Fusion {
    let weight_place = |t: TensorId| weights.place.get(&g.tensor(t).name).copied();
    fuse::fuse(g, keep, &FuseOptions { enabled: opts.fuse, max_binding: opts.limits.max_binding, weight_place: &weight_place })
}

/// The step executing `unit`: its dispatches (none for a slice read in place), the op names
/// and label `strajnet graph` shows, its FLOPs.
fn step_of(cx: &Cx, unit: &Unit) -> Result<Step> {
    let g = cx.g;
    let m0 = &unit.members[0];
    let node = &g.nodes[m0.node];
    let in_place_slice = matches!(node.op, Op::Slice { .. }) && cx.fusion.loc[node.output].is_view();
    let dispatches = if in_place_slice { vec![] } else { lower::lower(cx, unit)? };
    let mut op = node.op.family().to_string();
    if let Some(p) = m0.prologue {
        op = format!("{}+{op}", g.nodes[p].op.family());
    }
    if m0.add.is_some() {
        op.push_str("+add");
    }
    if in_place_slice {
        op.push_str(" (view)");
    }
    if unit.members.len() > 1 {
        op = format!("{op} x{}", unit.members.len());
    }
    let label = if unit.members.len() > 1 {
        batch_label(&unit.members.iter().map(|m| g.nodes[m.node].label.as_str()).collect::<Vec<_>>())
    } else {
        m0.add.map_or(node.label.clone(), |a| {
            format!("{} (+{})", node.label, g.nodes[a.node].label.rsplit('.').next().unwrap_or(""))
        })
    };
    let flops = g.nodes_flops(unit.nodes.iter().copied());
    Ok(Step {
        nodes: unit.nodes.clone(),
        label,
        section: node.section,
        stage: g.nodes[unit.time].stage.clone(),
        op,
        dispatches,
        flops: flops.executed,
        model_flops: flops.model,
    })
}

/// The label of a batched step, for display: its members' labels with the part where they
/// differ written `*` (`cross.wp0.attn.query`, ... -> `cross.wp*.attn.query`).
fn batch_label(labels: &[&str]) -> String {
    let chars: Vec<Vec<char>> = labels.iter().map(|l| l.chars().collect()).collect();
    let first = &chars[0];
    let common = |a: &mut dyn Iterator<Item = (&char, &char)>| a.take_while(|(x, y)| x == y).count();
    let prefix = chars.iter().map(|c| common(&mut first.iter().zip(c))).min().unwrap_or(0);
    let suffix = chars
        .iter()
        .map(|c| common(&mut first.iter().rev().zip(c.iter().rev())).min(c.len() - prefix))
        .min()
        .unwrap_or(0)
        .min(first.len() - prefix);
    let (head, tail): (String, String) = (first[..prefix].iter().collect(), first[first.len() - suffix..].iter().collect());
    format!("{head}*{tail}")
}

/// Where tensors share storage: each tensor's storage root (reshapes alias their input, views
/// live in the tensor they view, stack members in the stack's first member) and, for stack
/// members, (stack, z).
struct Roots {
    root: Vec<TensorId>,
    stack_of: Vec<Option<(usize, usize)>>,
}

impl Roots {
    fn of(g: &Graph, f: &Fusion) -> Roots {
        let n = g.tensors.len();
        let mut root: Vec<TensorId> = (0..n).collect();
        let mut stack_of: Vec<Option<(usize, usize)>> = vec![None; n];
        for (si, s) in f.stacks.iter().enumerate() {
            for (z, &t) in s.iter().enumerate() {
                stack_of[t] = Some((si, z));
                root[t] = s[0];
            }
        }
        for node in &g.nodes {
            if node.op == Op::Reshape {
                root[node.output] = root[node.inputs[0]];
            }
        }
        let resolve = |t: TensorId| -> TensorId {
            match f.loc[t] {
                Loc::View { of, .. } => root[of],
                _ => root[t],
            }
        };
        Roots { root: (0..n).map(resolve).collect(), stack_of }
    }
}

/// Lifetimes of the storage roots in step indices: every step that reads or writes a tensor's
/// storage; `keep` and the output live to the end.
fn lifetimes(g: &Graph, f: &Fusion, keep: &[TensorId], root: &[TensorId]) -> Liveness {
    let n = g.tensors.len();
    let mut first = vec![usize::MAX; n];
    let mut last = vec![0usize; n];
    for (ui, u) in f.units.iter().enumerate() {
        for &nd in &u.nodes {
            let node = &g.nodes[nd];
            for &t in node.inputs.iter().chain(std::iter::once(&node.output)) {
                if f.loc[t] == Loc::Fused {
                    continue;
                }
                let r = root[t];
                first[r] = first[r].min(ui);
                last[r] = last[r].max(ui);
            }
        }
    }
    for f in first.iter_mut().filter(|f| **f == usize::MAX) {
        *f = 0;
    }
    for &t in keep.iter().chain(std::iter::once(&g.output)) {
        last[root[t]] = usize::MAX;
    }
    Liveness { root: root.to_vec(), first, last }
}

/// Storage assignment: weights in their arenas, inputs and the output root in their own
/// buffers, the other materialised activations in pool buffers by liveness over the steps (a
/// stack is one allocation). Returns (storage, buffers, pool bytes without reuse).
fn assign_storage(
    g: &Graph,
    f: &Fusion,
    keep: &[TensorId],
    weights: &WeightLayout,
    opts: PlanOptions,
) -> Result<(Storage, Vec<BufferSpec>, u64)> {
    let n = g.tensors.len();
    let elem = opts.dtype.bytes();
    let align = opts.limits.offset_align.max(4);
    let bytes = |t: TensorId| g.tensors[t].numel() as u64 * elem;
    let Roots { root, stack_of } = Roots::of(g, f);
    let stride = |t: TensorId| bytes(t).next_multiple_of(align);
    let size = |r: TensorId| -> u64 {
        match stack_of[r] {
            Some((si, _)) => f.stacks[si].iter().map(|&t| stride(t)).sum(),
            None => bytes(r),
        }
    };
    let out_root = root[g.output];
    let live = lifetimes(g, f, keep, &root);
    let slots = alloc::assign(g, &live, |t| t != out_root && f.loc[t] != Loc::Fused, size, opts.reuse);
    let mut buffers: Vec<BufferSpec> =
        slots.size.iter().map(|&b| BufferSpec { role: Role::Pool, bytes: b, tensors: vec![] }).collect();
    let mut storage = Storage { buffer_of: vec![None; n], offset: vec![0u64; n] };
    place_pinned(g, weights, &root, bytes, &mut storage, &mut buffers)?;
    let Storage { buffer_of, offset } = &mut storage;
    for t in 0..n {
        if f.loc[t] == Loc::Fused || matches!(g.tensors[t].kind, TensorKind::Weight { .. }) {
            continue;
        }
        let r = root[t];
        buffer_of[t] = match slots.slot_of[r] {
            Some(s) => Some(s),
            None => buffer_of[r],
        };
        if let Some((si, z)) = stack_of[t] {
            offset[t] = f.stacks[si][..z].iter().map(|&m| stride(m)).sum();
        }
    }
    // Reshapes sit where their input sits; views where the tensor they view sits.
    for node in &g.nodes {
        if node.op == Op::Reshape && f.loc[node.output] == Loc::Own {
            offset[node.output] = offset[node.inputs[0]];
        }
    }
    for t in 0..n {
        if let Loc::View { of, .. } = f.loc[t] {
            offset[t] = offset[of];
        }
        if let Some(b) = buffer_of[t] {
            buffers[b].tensors.push(t);
        }
    }
    Ok((storage, buffers, slots.size_without_reuse))
}

/// The buffers that are not pool slots, appended to `buffers`: the weight arenas (unused ones
/// with no bytes), one per input, one for the output root; and where the weights, inputs and the
/// output root live in them.
fn place_pinned(
    g: &Graph,
    weights: &WeightLayout,
    root: &[TensorId],
    bytes: impl Fn(TensorId) -> u64,
    storage: &mut Storage,
    buffers: &mut Vec<BufferSpec>,
) -> Result<()> {
    let out_root = root[g.output];
    let arena0 = buffers.len();
    for &a in &weights.arenas {
        buffers.push(BufferSpec { role: Role::Weight, bytes: a, tensors: vec![] });
    }
    let mut arena_used = vec![false; weights.arenas.len()];
    for (t, td) in g.tensors.iter().enumerate() {
        match td.kind {
            TensorKind::Weight { .. } => {
                let &(a, off) = weights
                    .place
                    .get(&td.name)
                    .ok_or_else(|| Error::weight(&td.name, "is not among the model's prepared weights"))?;
                storage.buffer_of[t] = Some(arena0 + a);
                storage.offset[t] = off;
                arena_used[a] = true;
            }
            TensorKind::Input if root[t] == t => {
                storage.buffer_of[t] = Some(buffers.len());
                buffers.push(BufferSpec { role: Role::Input, bytes: bytes(t), tensors: vec![] });
            }
            TensorKind::Activation if t == out_root => {
                storage.buffer_of[t] = Some(buffers.len());
                buffers.push(BufferSpec { role: Role::Output, bytes: bytes(t), tensors: vec![] });
            }
            _ => {}
        }
    }
    // Unused arenas (a graph that reads none of their weights) are not allocated.
    for (a, used) in arena_used.iter().enumerate() {
        if !used {
            buffers[arena0 + a].bytes = 0;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(reuse: bool, fuse: bool) -> PlanOptions {
        PlanOptions { reuse, fuse, ..PlanOptions::new(PlanLimits::SOFTWARE) }
    }

    /// The plan's fusion, made again as [`Plan::from_graph`] made it.
    fn fusion(p: &Plan) -> Fusion {
        fusion_of(&p.graph, &p.keep, p.options, &WeightLayout::of(&p.graph, p.options.dtype, p.options.limits))
    }

    /// Lifetimes (first, last step) of every storage root (`root`) from the plan's steps.
    fn spans(p: &Plan, root: &[TensorId]) -> Vec<(usize, usize)> {
        let g = &p.graph;
        let loc = fusion(p).loc;
        let mut iv = vec![(usize::MAX, 0usize); g.tensors.len()];
        for (si, s) in p.steps.iter().enumerate() {
            for &nd in &s.nodes {
                let n = &g.nodes[nd];
                for &t in n.inputs.iter().chain(std::iter::once(&n.output)) {
                    if loc[t] == Loc::Fused {
                        continue;
                    }
                    let r = root[t];
                    iv[r] = (iv[r].0.min(si), iv[r].1.max(si));
                }
            }
        }
        iv
    }

    #[test]
    fn pool_buffers_never_hold_two_live_tensors() {
        for preset in Preset::ALL {
            for batch in [1, 2] {
                for fuse in [false, true] {
                    let p = Plan::build(preset, batch, opts(true, fuse)).unwrap();
                    let g = &p.graph;
                    let root = Roots::of(g, &fusion(&p)).root;
                    let span = spans(&p, &root);
                    let keep_to_end = root[g.output];
                    for b in p.buffers.iter().filter(|b| b.role == Role::Pool) {
                        let roots: Vec<usize> =
                            b.tensors.iter().map(|&t| root[t]).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
                        for (i, &a) in roots.iter().enumerate() {
                            for &c in &roots[i + 1..] {
                                let (x, y) = (span[a], span[c]);
                                assert!(
                                    x.1 < y.0 || y.1 < x.0,
                                    "{preset} b{batch} fuse {fuse}: `{}` and `{}` share a buffer while both live",
                                    g.tensor(a).name,
                                    g.tensor(c).name
                                );
                            }
                        }
                        assert!(!roots.contains(&keep_to_end));
                    }
                    // Inputs and the output are pinned (their buffers hold nothing else).
                    for (_, t) in &g.inputs {
                        let b = &p.buffers[p.storage.buffer_of[*t].unwrap()];
                        assert_eq!(b.role, Role::Input);
                        assert!(b.tensors.iter().all(|&x| root[x] == *t));
                    }
                    assert_eq!(p.buffers[p.storage.buffer_of[g.output].unwrap()].role, Role::Output);
                    let q = Plan::build(preset, batch, opts(false, fuse)).unwrap();
                    assert_eq!(q.memory().pool, q.memory().pool_no_reuse);
                }
            }
        }
    }

    #[test]
    fn reshapes_alias_and_bindings_fit_the_limit() {
        for fuse in [false, true] {
            let p = Plan::build(Preset::Paper, 2, opts(true, fuse)).unwrap();
            for s in &p.steps {
                for &nd in &s.nodes {
                    let n = &p.graph.nodes[nd];
                    if n.op == Op::Reshape {
                        assert!(s.dispatches.is_empty());
                        assert_eq!(p.storage.buffer_of[n.output], p.storage.buffer_of[n.inputs[0]]);
                    }
                }
                for d in &s.dispatches {
                    for b in std::iter::once(&d.output).chain(&d.inputs) {
                        assert!(b.size <= PlanLimits::SOFTWARE.max_binding);
                        assert_eq!(p.binding_offset(b) % PlanLimits::SOFTWARE.offset_align, 0, "{}", s.label);
                        if let Some(bi) = p.binding_buffer(b) {
                            assert!(p.binding_offset(b) + b.size <= p.buffers[bi].bytes, "{}: binding past its buffer", s.label);
                        }
                    }
                    assert!(d.workgroups.iter().all(|&w| (1..=65535).contains(&w)), "{}: {:?}", s.label, d.workgroups);
                    assert!(d.params.len() <= 256);
                }
            }
            // The batch-2 decoder tensors exceed 128 MiB and must have been split.
            let up3 = p.steps.iter().find(|s| s.label == "decoder.up3").unwrap();
            assert!(up3.dispatches.len() > 1);
        }
    }

    #[test]
    fn gemm_variant_follows_channels_and_adapter() {
        let gpu = PlanLimits { direct_gemm: false, ..PlanLimits::SOFTWARE };
        let p = Plan::build(Preset::Paper, 1, PlanOptions::new(gpu)).unwrap();
        let kernel = |label: &str| p.steps.iter().find(|s| s.label == label).unwrap().dispatches[0].kernel;
        assert_eq!(kernel("decoder.up3"), Kernel::GemmVec4);
        assert_eq!(kernel("decoder.skip1"), Kernel::GemmVec4);
        assert_eq!(kernel("traj.encoder.node_embed"), Kernel::Gemm, "K = 5 is not a multiple of 4");
        let p = Plan::build(Preset::Paper, 1, PlanOptions::new(PlanLimits::SOFTWARE)).unwrap();
        assert!(p.steps.iter().flat_map(|s| &s.dispatches).all(|d| d.kernel != Kernel::Gemm && d.kernel != Kernel::GemmVec4));
    }

    /// Capturing every node's output turns fusion off: one step per node.
    #[test]
    fn capture_all_keeps_one_step_per_node() {
        let g = Arc::new(model::build(Preset::Paper, 1));
        let all = crate::exec::Capture::All.tensors(&g);
        let p = Plan::from_graph(g.clone(), PlanOptions::new(PlanLimits::SOFTWARE), &all, None).unwrap();
        assert_eq!(p.steps.len(), g.nodes.len());
        assert!(p.steps.iter().all(|s| s.nodes.len() == 1));
        assert!(fusion(&p).loc.iter().all(|l| *l == Loc::Own));
    }

    /// Batching follows the model builder's repeat marks, never the labels: renaming the
    /// waypoint nodes leaves the cross-attention batched, with the same steps and dispatches.
    #[test]
    fn renamed_waypoints_batch_the_same() {
        for batch in [1, 2] {
            let g = model::build(Preset::Paper, batch);
            let mut renamed = g.clone();
            for n in &mut renamed.nodes {
                n.label = n.label.replace(".wp", ".waypoint_");
            }
            assert_ne!(
                g.nodes.iter().map(|n| &n.label).collect::<Vec<_>>(),
                renamed.nodes.iter().map(|n| &n.label).collect::<Vec<_>>()
            );
            let plan = |g: Graph| Plan::from_graph(Arc::new(g), PlanOptions::new(PlanLimits::SOFTWARE), &[], None).unwrap();
            let (p, q) = (plan(g), plan(renamed));
            let batched = |p: &Plan| p.steps.iter().filter(|s| s.op.ends_with(" x8")).count();
            assert!(batched(&p) >= 8, "the waypoints' dense, layer-norm and attention steps are batched");
            assert_eq!(batched(&q), batched(&p));
            assert_eq!(q.steps.len(), p.steps.len());
            assert_eq!(q.dispatch_count(), p.dispatch_count());
        }
    }

    #[test]
    fn batch_labels_star_where_members_differ() {
        assert_eq!(
            batch_label(&["cross.wp0.attn.query", "cross.wp1.attn.query", "cross.wp2.attn.query"]),
            "cross.wp*.attn.query"
        );
        assert_eq!(batch_label(&["a.x1", "a.x2"]), "a.x*");
    }
}
