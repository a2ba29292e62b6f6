//! The static dispatch plan: the model graph turned, once at load, into an ordered list of
//! steps (one per graph node), each with its kernel, parameters, bindings and workgroup counts,
//! and an assignment of every tensor to a device buffer. Nothing here touches a device, so
//! `strajnet graph` can print a plan on a machine without a GPU.
//!
//! Buffers: weights, inputs and the output each own a buffer (pinned); activations share a pool
//! assigned by liveness (a tensor lives from its producer to its last consumer; tensors are
//! placed greedily, largest first, into the first pool buffer whose tenants' lifetimes do not
//! overlap). `Reshape` nodes alias their input's buffer and dispatch nothing.
//!
//! Bindings larger than the adapter's `max_storage_buffer_binding_size` are split: ops that are
//! independent per image or per row (dense, the convolutions) are dispatched per chunk of
//! leading items with binding offsets (aligned to `min_storage_buffer_offset_alignment`).

use super::kernels::{act_code, Kernel};
use crate::alloc::{self, Liveness};
use crate::config::Preset;
use crate::error::{Error, Result};
use crate::model::{self, Graph, Op, TensorId, TensorKind};
use std::ops::Range;
use std::sync::Arc;

/// The adapter limits the planner needs.
#[derive(Clone, Copy, Debug)]
pub struct PlanLimits {
    pub max_binding: u64,
    pub offset_align: u64,
    /// Use the register-only GEMM (software adapters) instead of the workgroup-tiled one.
    pub direct_gemm: bool,
}

impl PlanLimits {
    /// Mesa lavapipe's limits (128 MiB per binding, 256-byte offsets): used by `strajnet graph`
    /// when asked to plan without an adapter.
    pub const SOFTWARE: PlanLimits = PlanLimits { max_binding: 128 << 20, offset_align: 256, direct_gemm: true };
}

/// A range of a tensor bound to one binding slot; `tensor: None` is the plan's dummy buffer
/// (bound where an optional input such as a bias is absent).
#[derive(Clone, Copy, Debug)]
pub struct Binding {
    pub tensor: Option<TensorId>,
    pub offset: u64,
    pub size: u64,
}

#[derive(Clone, Debug)]
pub struct Dispatch {
    pub kernel: Kernel,
    pub params: [u32; 16],
    pub output: Binding,
    pub inputs: Vec<Binding>,
    pub workgroups: [u32; 3],
}

/// One graph node as executed.
#[derive(Clone, Debug)]
pub struct Step {
    pub node: usize,
    pub label: String,
    pub section: &'static str,
    pub op: &'static str,
    /// Empty for aliasing reshapes.
    pub dispatches: Vec<Dispatch>,
    pub flops: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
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
    /// The tensors stored here (aliases included).
    pub tensors: Vec<TensorId>,
}

/// The steps of one graph stage ([`crate::model::Stage`]): one compute pass (and one timestamp
/// pair). Steps and graph nodes correspond one to one.
#[derive(Clone, Debug)]
pub struct Stage {
    pub name: String,
    pub section: &'static str,
    pub steps: Range<usize>,
}

pub struct Plan {
    pub graph: Arc<Graph>,
    /// Tensors kept alive to the end of a run, to be read back besides the output.
    pub keep: Vec<TensorId>,
    pub steps: Vec<Step>,
    pub stages: Vec<Stage>,
    pub buffers: Vec<BufferSpec>,
    /// Tensor -> buffer (every tensor of the graph has one).
    pub buffer_of: Vec<usize>,
    pub reuse: bool,
    pub limits: PlanLimits,
    /// Sum of all activation tensors (what the pool would need without reuse).
    pub activation_bytes_no_reuse: u64,
}

/// Device memory of a plan, by role.
#[derive(Clone, Copy, Debug, Default)]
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

fn numel(s: &[usize]) -> usize {
    s.iter().product()
}

/// Workgroup counts for a 1-D kernel of 256 invocations per workgroup over `n` items.
pub fn grid_1d(n: usize) -> [u32; 3] {
    let groups = n.div_ceil(256).max(1);
    let x = groups.min(32768);
    [x as u32, groups.div_ceil(x) as u32, 1]
}

/// Workgroup counts for one workgroup per item (rows), split over x and y.
fn grid_rows(rows: usize) -> [u32; 3] {
    let x = rows.clamp(1, 32768);
    [x as u32, rows.div_ceil(x).max(1) as u32, 1]
}

fn params(vals: &[u32]) -> [u32; 16] {
    let mut p = [0u32; 16];
    p[..vals.len()].copy_from_slice(vals);
    p
}

impl Plan {
    /// Plan `preset` at batch size `batch`.
    pub fn build(preset: Preset, batch: usize, limits: PlanLimits, reuse: bool) -> Result<Plan> {
        Self::from_graph(Arc::new(model::build(preset, batch)), limits, reuse, &[])
    }

    /// Plan `graph`; the tensors in `keep` stay in their buffers until the end of the run.
    pub fn from_graph(graph: Arc<Graph>, limits: PlanLimits, reuse: bool, keep: &[TensorId]) -> Result<Plan> {
        let mut steps = Vec::with_capacity(graph.nodes.len());
        for (i, node) in graph.nodes.iter().enumerate() {
            let dispatches = plan_node(&graph, i, limits)?;
            steps.push(Step {
                node: i,
                label: node.label.clone(),
                section: node.section,
                op: node.op.family(),
                dispatches,
                flops: graph.flops(node),
            });
        }
        let stages = graph.stages().into_iter().map(|s| Stage { name: s.name, section: s.section, steps: s.nodes }).collect();
        let (buffers, buffer_of, no_reuse) = assign_buffers(&graph, keep, reuse);
        let plan = Plan {
            graph,
            keep: keep.to_vec(),
            steps,
            stages,
            buffers,
            buffer_of,
            reuse,
            limits,
            activation_bytes_no_reuse: no_reuse,
        };
        plan.check_bindings()?;
        Ok(plan)
    }

    fn check_bindings(&self) -> Result<()> {
        for s in &self.steps {
            for d in &s.dispatches {
                for b in std::iter::once(&d.output).chain(&d.inputs) {
                    if b.size > self.limits.max_binding {
                        let name = b.tensor.map(|t| self.graph.tensor(t).name.clone()).unwrap_or_default();
                        return Err(gpu_err(format!(
                            "step `{}` binds `{name}` with {} bytes, more than the adapter's \
                             max_storage_buffer_binding_size of {} bytes",
                            s.label, b.size, self.limits.max_binding
                        )));
                    }
                }
            }
        }
        Ok(())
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

    /// The kernels the plan uses (one pipeline each).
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
}

/// Buffer assignment: weights, inputs and the output root get their own buffers; the other
/// activations share pool buffers by liveness ([`crate::alloc`]; tensors in `keep` stay alive to
/// the end). Returns (buffers, tensor -> buffer, pool bytes without reuse).
fn assign_buffers(g: &Graph, keep: &[TensorId], reuse: bool) -> (Vec<BufferSpec>, Vec<usize>, u64) {
    let n = g.tensors.len();
    let live = Liveness::of(g, keep);
    let out_root = live.root[g.output];
    let bytes = |t: TensorId| g.tensors[t].bytes() as u64;
    let slots = alloc::assign(g, &live, |t| t != out_root, bytes, reuse);
    let mut buffers: Vec<BufferSpec> =
        slots.size.iter().map(|&b| BufferSpec { role: Role::Pool, bytes: b, tensors: vec![] }).collect();
    let mut buffer_of = vec![usize::MAX; n];
    for (t, td) in g.tensors.iter().enumerate() {
        if live.root[t] != t {
            continue;
        }
        let role = match td.kind {
            TensorKind::Weight { .. } => Role::Weight,
            TensorKind::Input => Role::Input,
            TensorKind::Activation if t == out_root => Role::Output,
            TensorKind::Activation => continue,
        };
        buffer_of[t] = buffers.len();
        buffers.push(BufferSpec { role, bytes: td.bytes() as u64, tensors: vec![] });
    }
    for t in 0..n {
        let r = live.root[t];
        buffer_of[t] = match slots.slot_of[r] {
            Some(s) => s,
            None => buffer_of[r],
        };
        buffers[buffer_of[t]].tensors.push(t);
    }
    (buffers, buffer_of, slots.size_without_reuse)
}

/// Split `units` leading items into chunks whose bindings (`per_unit` bytes each, in binding
/// order) fit `limits`, with at most `max_units` per chunk. `names` label the bindings for errors.
fn chunks(units: usize, per_unit: &[u64], max_units: usize, limits: PlanLimits, label: &str) -> Result<Vec<Range<usize>>> {
    let widest = per_unit.iter().copied().max().unwrap_or(1).max(1);
    let mut c = ((limits.max_binding / widest) as usize).min(max_units).min(units);
    if c == 0 {
        return Err(gpu_err(format!(
            "step `{label}` needs {widest} bytes per item in one binding, more than the adapter's \
             max_storage_buffer_binding_size of {} bytes",
            limits.max_binding
        )));
    }
    if c < units {
        while c > 0 && per_unit.iter().any(|&b| (b * c as u64) % limits.offset_align != 0) {
            c -= 1;
        }
        if c == 0 {
            return Err(gpu_err(format!(
                "step `{label}` must be split across bindings but no chunk size gives offsets aligned \
                 to {} bytes",
                limits.offset_align
            )));
        }
    }
    Ok((0..units).step_by(c).map(|s| s..(s + c).min(units)).collect())
}

fn whole(g: &Graph, t: TensorId) -> Binding {
    Binding { tensor: Some(t), offset: 0, size: g.tensor(t).bytes() as u64 }
}

const DUMMY: Binding = Binding { tensor: None, offset: 0, size: 16 };

/// A part of tensor `t`: items `r` of `per_item` bytes each.
fn part(t: TensorId, r: &Range<usize>, per_item: u64) -> Binding {
    Binding { tensor: Some(t), offset: r.start as u64 * per_item, size: r.len() as u64 * per_item }
}

/// The dispatches of node `i`.
fn plan_node(g: &Graph, i: usize, limits: PlanLimits) -> Result<Vec<Dispatch>> {
    let node = &g.nodes[i];
    let sh = |k: usize| g.tensor(node.inputs[k]).shape.clone();
    let out_shape = g.tensor(node.output).shape.clone();
    let out = node.output;
    let inp = |k: usize| node.inputs[k];
    let n_out = numel(&out_shape);
    let u = |x: usize| x as u32;
    let one = |kernel: Kernel, p: &[u32], inputs: Vec<Binding>, wg: [u32; 3]| {
        vec![Dispatch { kernel, params: params(p), output: whole(g, out), inputs, workgroups: wg }]
    };
    let ew = |kernel: Kernel, p: &[u32], inputs: Vec<Binding>| one(kernel, p, inputs, grid_1d(n_out));
    // The GEMM variant: register-only on software adapters; on GPUs the tiled one, with vec4
    // loads when input and output channels are multiples of 4.
    let gemm_for = |cin: usize, n: usize| {
        if limits.direct_gemm {
            Kernel::GemmDirect
        } else if cin % 4 == 0 && n % 4 == 0 {
            Kernel::GemmVec4
        } else {
            Kernel::Gemm
        }
    };
    let err = |m: String| Err(Error::Config(format!("step `{}`: {m}", node.label)));
    let split3 = |s: &[usize], axis: usize| -> (usize, usize, usize) { (numel(&s[..axis]), s[axis], numel(&s[axis + 1..])) };

    Ok(match &node.op {
        Op::Reshape => vec![],
        Op::Dense { act, bias, residual } => {
            let xs = sh(0);
            let k = *xs.last().unwrap();
            let n = *out_shape.last().unwrap();
            let rows = numel(&xs) / k;
            let (a, s) = act_code(*act);
            let flags = (*bias as u32) | ((*residual as u32) << 1);
            let per = [4 * k as u64, 4 * n as u64, 4 * n as u64];
            let mut v = vec![];
            for r in chunks(rows, &per, 65535 * 64, limits, &node.label)? {
                let bias_b = if *bias { whole(g, inp(2)) } else { DUMMY };
                let res_b = if *residual { part(inp(2 + *bias as usize), &r, per[2]) } else { DUMMY };
                v.push(Dispatch {
                    kernel: gemm_for(k, n),
                    params: params(&[u(r.len()), u(n), u(k), u(k), 1, 1, 1, 1, 0, 1, a, s.to_bits(), flags, 0]),
                    output: part(out, &r, per[1]),
                    inputs: vec![part(inp(0), &r, per[0]), whole(g, inp(1)), bias_b, res_b],
                    workgroups: [u(n.div_ceil(64)), u(r.len().div_ceil(64)), 1],
                });
            }
            v
        }
        Op::TimeConv { act, residual } => {
            // x [B,H,W,C] -> y [B,8,H,W,Co]; the 8 waypoints are the GEMM's phases.
            let xs = sh(0);
            let nd = xs.len();
            let (h, w, c) = (xs[nd - 3], xs[nd - 2], xs[nd - 1]);
            let l = numel(&xs[..nd - 3]);
            let co = *out_shape.last().unwrap();
            let phases = g.tensor(inp(1)).shape[0];
            let (a, s) = act_code(*act);
            let flags = 1 | ((*residual as u32) << 1);
            let per = [4 * (h * w * c) as u64, 4 * (phases * h * w * co) as u64];
            let mut v = vec![];
            for r in chunks(l, &per, 65535 * 64 / (h * w).max(1), limits, &node.label)? {
                let res_b = if *residual { part(inp(3), &r, per[1]) } else { DUMMY };
                let m = r.len() * h * w;
                v.push(Dispatch {
                    kernel: gemm_for(c, co),
                    params: params(&[u(m), u(co), u(c), u(c), u(h), u(w), 1, 1, 0, u(phases), a, s.to_bits(), flags, 0]),
                    output: part(out, &r, per[1]),
                    inputs: vec![part(inp(0), &r, per[0]), whole(g, inp(1)), whole(g, inp(2)), res_b],
                    workgroups: [u(co.div_ceil(64)), u(m.div_ceil(64)), u(phases)],
                });
            }
            v
        }
        Op::UpConv3x3 { act } => {
            let xs = sh(0);
            let nd = xs.len();
            let (h, w, c) = (xs[nd - 3], xs[nd - 2], xs[nd - 1]);
            let l = numel(&xs[..nd - 3]);
            let co = *out_shape.last().unwrap();
            let (a, s) = act_code(*act);
            let per = [4 * (h * w * c) as u64, 4 * (4 * h * w * co) as u64];
            let mut v = vec![];
            for r in chunks(l, &per, 65535 * 64 / (h * w).max(1), limits, &node.label)? {
                let m = r.len() * h * w;
                v.push(Dispatch {
                    kernel: gemm_for(c, co),
                    params: params(&[u(m), u(co), u(4 * c), u(c), u(h), u(w), 2, 2, 1, 4, a, s.to_bits(), 1, 1]),
                    output: part(out, &r, per[1]),
                    inputs: vec![part(inp(0), &r, per[0]), whole(g, inp(1)), whole(g, inp(2)), DUMMY],
                    workgroups: [u(co.div_ceil(64)), u(m.div_ceil(64)), 4],
                });
            }
            v
        }
        Op::Conv3x3 { .. } | Op::GroupedConv3x3 { .. } => {
            let (act, groups) = match &node.op {
                Op::Conv3x3 { act } => (*act, 1),
                Op::GroupedConv3x3 { groups } => (model::Act::None, *groups),
                _ => unreachable!(),
            };
            let xs = sh(0);
            let nd = xs.len();
            let (h, w, c) = (xs[nd - 3], xs[nd - 2], xs[nd - 1]);
            let l = numel(&xs[..nd - 3]);
            let co = *out_shape.last().unwrap();
            if c % groups != 0 || co % groups != 0 {
                return err(format!("{c} -> {co} channels do not split into {groups} groups"));
            }
            let (a, s) = act_code(act);
            let per = [4 * (h * w * c) as u64, 4 * (h * w * co) as u64];
            let mut v = vec![];
            for r in chunks(l, &per, usize::MAX, limits, &node.label)? {
                let n = r.len() * h * w * co;
                v.push(Dispatch {
                    kernel: Kernel::Conv3x3,
                    params: params(&[u(n), u(h), u(w), u(c), u(co), u(groups), a, s.to_bits()]),
                    output: part(out, &r, per[1]),
                    inputs: vec![part(inp(0), &r, per[0]), whole(g, inp(1)), whole(g, inp(2))],
                    workgroups: grid_1d(n),
                });
            }
            v
        }
        Op::LayerNorm { eps, act } => {
            let c = *out_shape.last().unwrap();
            let rows = n_out / c;
            let (a, s) = act_code(*act);
            one(
                Kernel::LayerNorm,
                &[u(rows), u(c), eps.to_bits(), a, s.to_bits()],
                vec![whole(g, inp(0)), whole(g, inp(1)), whole(g, inp(2))],
                grid_rows(rows),
            )
        }
        Op::Add { broadcast } => {
            let (axis, inner) = match broadcast {
                Some(ax) => (out_shape[*ax], numel(&out_shape[ax + 1..])),
                None => (1, n_out),
            };
            ew(Kernel::Add, &[u(n_out), u(axis), u(inner)], vec![whole(g, inp(0)), whole(g, inp(1))])
        }
        Op::Patchify { p } => {
            let s = sh(0);
            ew(Kernel::Patchify, &[u(n_out), u(s[1]), u(s[2]), u(s[3]), u(*p)], vec![whole(g, inp(0))])
        }
        Op::Window { top, left, h, w } => {
            let s = sh(0);
            let nd = s.len();
            ew(
                Kernel::Window,
                &[u(n_out), u(s[nd - 3]), u(s[nd - 2]), u(s[nd - 1]), u(*h), u(*w), *top as i32 as u32, *left as i32 as u32],
                vec![whole(g, inp(0))],
            )
        }
        Op::WindowAttention { heads, window, shift } => {
            let s = sh(0);
            let (b, side, c) = (s[0], s[1], out_shape[3]);
            let d = c / heads;
            if *window != 8 || d > 32 || side % 8 != 0 || s[2] != side {
                return err(format!(
                    "window attention needs window 8, head dim <= 32 and a square map (got window {window}, d {d}, {side}x{})",
                    s[2]
                ));
            }
            let nw = side / 8;
            one(
                Kernel::WindowAttention,
                &[u(side), u(c), u(*heads), u(*shift), (d as f32).powf(-0.5).to_bits()],
                vec![whole(g, inp(0)), whole(g, inp(1))],
                [u(nw * nw * heads), u(b), 1],
            )
        }
        Op::MergeGather => {
            let s = sh(0);
            ew(Kernel::MergeGather, &[u(n_out), u(s[1]), u(s[3])], vec![whole(g, inp(0))])
        }
        Op::GroupProject { groups, act } => {
            let s = sh(0);
            let hw = s[1] * s[2];
            let c = s[3] / groups;
            let o = *out_shape.last().unwrap();
            let (a, sc) = act_code(*act);
            ew(
                Kernel::GroupProject,
                &[u(n_out), u(hw), u(*groups), u(c), u(o), a, sc.to_bits()],
                vec![whole(g, inp(0)), whole(g, inp(1))],
            )
        }
        Op::AddRefGrid => {
            let nd = out_shape.len();
            ew(Kernel::AddRefGrid, &[u(n_out), u(out_shape[nd - 3]), u(out_shape[nd - 2])], vec![whole(g, inp(0))])
        }
        Op::DeformAttention { heads } => {
            let s = sh(0);
            let (b, h, w, c) = (s[0], s[1], s[2], s[3]);
            let t = (g.tensor(inp(4)).shape[0] as f64).sqrt() as usize;
            if h * w > 256 || t * t != g.tensor(inp(4)).shape[0] {
                return err(format!("deformable attention supports up to 256 tokens and a square table (got {h}x{w})"));
            }
            let total = b * heads * h * w;
            one(
                Kernel::DeformAttention,
                &[u(total), u(h), u(w), u(c), u(*heads), u(t), ((c / heads) as f32).powf(-0.5).to_bits()],
                (0..5).map(|k| whole(g, inp(k))).collect(),
                grid_1d(total),
            )
        }
        Op::Repeat { n } => {
            let rest = numel(&sh(0)[1..]);
            ew(Kernel::Repeat, &[u(n_out), u(rest), u(*n)], vec![whole(g, inp(0))])
        }
        Op::Slice { axis, start, len } => {
            let (_, a, inner) = split3(&sh(0), *axis);
            ew(Kernel::Slice, &[u(n_out), u(a), u(*len), u(*start), u(inner)], vec![whole(g, inp(0))])
        }
        Op::Concat { axis } => {
            let (_, total, inner) = split3(&out_shape, *axis);
            let mut off = 0;
            let mut v = vec![];
            for k in 0..node.inputs.len() {
                let s = sh(k);
                let n = numel(&s);
                v.push(Dispatch {
                    kernel: Kernel::ConcatPart,
                    params: params(&[u(n), u(s[*axis]), u(total), u(off), u(inner)]),
                    output: whole(g, out),
                    inputs: vec![whole(g, inp(k))],
                    workgroups: grid_1d(n),
                });
                off += s[*axis];
            }
            v
        }
        Op::StepMask => ew(Kernel::StepMask, &[u(n_out), u(*sh(0).last().unwrap())], vec![whole(g, inp(0))]),
        Op::AnyValid => ew(Kernel::AnyValid, &[u(n_out), u(*sh(0).last().unwrap())], vec![whole(g, inp(0))]),
        Op::MaskRows => {
            ew(Kernel::MaskRows, &[u(n_out), u(*out_shape.last().unwrap())], vec![whole(g, inp(0)), whole(g, inp(1))])
        }
        Op::Attention { heads, head_dim, query_mask } => {
            let qs = sh(0);
            let ks = sh(1);
            let nq = qs[qs.len() - 2];
            let m = ks[ks.len() - 2];
            if m > 64 {
                return err(format!("attention supports up to 64 keys (got {m})"));
            }
            let groups = numel(&qs) / (nq * heads * head_dim);
            let total = groups * heads * nq;
            let qm = if *query_mask { whole(g, inp(3)) } else { DUMMY };
            let km = whole(g, inp(3 + *query_mask as usize));
            one(
                Kernel::Attention,
                &[
                    u(total),
                    u(nq),
                    u(m),
                    u(*heads),
                    u(*head_dim),
                    *query_mask as u32,
                    (1.0 / (*head_dim as f32).sqrt()).to_bits(),
                ],
                vec![whole(g, inp(0)), whole(g, inp(1)), whole(g, inp(2)), qm, km],
                grid_1d(total),
            )
        }
        Op::MaxPool { axis } => {
            let (_, a, inner) = split3(&sh(0), *axis);
            ew(Kernel::MaxPool, &[u(n_out), u(a), u(inner)], vec![whole(g, inp(0))])
        }
        Op::Logits => {
            let s = sh(0);
            let nd = s.len();
            ew(Kernel::Logits, &[u(n_out), u(s[nd - 3] * s[nd - 2])], vec![whole(g, inp(0)), whole(g, inp(1))])
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Lifetimes (producer, last consumer) of every tensor stored in a pool buffer.
    fn lifetimes(p: &Plan) -> Vec<(usize, usize)> {
        let g = &p.graph;
        let mut iv = vec![(usize::MAX, 0usize); g.tensors.len()];
        for (i, n) in g.nodes.iter().enumerate() {
            iv[n.output].0 = iv[n.output].0.min(i);
            iv[n.output].1 = iv[n.output].1.max(i);
            for &t in &n.inputs {
                iv[t].1 = iv[t].1.max(i);
            }
        }
        iv
    }

    #[test]
    fn pool_buffers_never_hold_two_live_tensors() {
        for preset in Preset::ALL {
            for batch in [1, 2] {
                let p = Plan::build(preset, batch, PlanLimits::SOFTWARE, true).unwrap();
                let g = &p.graph;
                let iv = lifetimes(&p);
                // Storage roots: a reshape's output lives in its input's storage.
                let mut root: Vec<usize> = (0..g.tensors.len()).collect();
                for n in &g.nodes {
                    if n.op == Op::Reshape {
                        root[n.output] = root[n.inputs[0]];
                    }
                }
                let mut span = vec![(usize::MAX, 0usize); g.tensors.len()];
                for t in 0..g.tensors.len() {
                    let r = root[t];
                    span[r] = (span[r].0.min(iv[t].0), span[r].1.max(iv[t].1));
                }
                for b in p.buffers.iter().filter(|b| b.role == Role::Pool) {
                    let roots: Vec<usize> = b
                        .tensors
                        .iter()
                        .map(|&t| root[t])
                        .filter(|&r| r == root[r])
                        .collect::<std::collections::BTreeSet<_>>()
                        .into_iter()
                        .collect();
                    for (i, &a) in roots.iter().enumerate() {
                        assert!(g.tensor(a).bytes() as u64 <= b.bytes);
                        for &c in &roots[i + 1..] {
                            let (x, y) = (span[a], span[c]);
                            assert!(
                                x.1 < y.0 || y.1 < x.0,
                                "{preset} b{batch}: `{}` and `{}` share a buffer while both live",
                                g.tensor(a).name,
                                g.tensor(c).name
                            );
                        }
                    }
                }
                // Inputs and the output are pinned (their buffers hold nothing else).
                for (_, t) in &g.inputs {
                    let b = &p.buffers[p.buffer_of[*t]];
                    assert_eq!(b.role, Role::Input);
                    assert!(b.tensors.iter().all(|&x| root[x] == *t));
                }
                assert_eq!(p.buffers[p.buffer_of[g.output]].role, Role::Output);
                // Reuse saves most of the activation memory; no reuse is one buffer per tensor.
                let m = p.memory();
                assert!(m.pool * 2 < m.pool_no_reuse, "{preset}: {} vs {}", m.pool, m.pool_no_reuse);
                let q = Plan::build(preset, batch, PlanLimits::SOFTWARE, false).unwrap();
                assert_eq!(q.memory().pool, q.memory().pool_no_reuse);
            }
        }
    }

    #[test]
    fn reshapes_alias_and_bindings_fit_the_limit() {
        let p = Plan::build(Preset::Paper, 2, PlanLimits::SOFTWARE, true).unwrap();
        for s in &p.steps {
            let n = &p.graph.nodes[s.node];
            if n.op == Op::Reshape {
                assert!(s.dispatches.is_empty());
                assert_eq!(p.buffer_of[n.output], p.buffer_of[n.inputs[0]]);
            }
            for d in &s.dispatches {
                for b in std::iter::once(&d.output).chain(&d.inputs) {
                    assert!(b.size <= PlanLimits::SOFTWARE.max_binding);
                    assert_eq!(b.offset % PlanLimits::SOFTWARE.offset_align, 0);
                    if let Some(t) = b.tensor {
                        assert!(b.offset + b.size <= p.graph.tensor(t).bytes() as u64);
                    }
                }
                assert!(d.workgroups.iter().all(|&w| (1..=65535).contains(&w)), "{}: {:?}", s.label, d.workgroups);
            }
        }
        // The batch-2 decoder tensors exceed 128 MiB and must have been split.
        let up3 = p.steps.iter().find(|s| s.label == "decoder.up3").unwrap();
        assert!(up3.dispatches.len() > 1);
    }
}

#[cfg(test)]
mod kernel_choice {
    use super::*;

    #[test]
    fn gemm_variant_follows_channels_and_adapter() {
        let gpu = PlanLimits { direct_gemm: false, ..PlanLimits::SOFTWARE };
        let p = Plan::build(Preset::Paper, 1, gpu, true).unwrap();
        let kernel = |label: &str| p.steps.iter().find(|s| s.label == label).unwrap().dispatches[0].kernel;
        assert_eq!(kernel("decoder.up3"), Kernel::GemmVec4);
        assert_eq!(kernel("decoder.skip1"), Kernel::GemmVec4);
        assert_eq!(kernel("traj.encoder.node_embed"), Kernel::Gemm, "K = 5 is not a multiple of 4");
        let p = Plan::build(Preset::Paper, 1, PlanLimits::SOFTWARE, true).unwrap();
        assert!(p.steps.iter().flat_map(|s| &s.dispatches).all(|d| d.kernel != Kernel::Gemm && d.kernel != Kernel::GemmVec4));
    }
}
