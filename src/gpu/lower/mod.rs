//! Lowering: each plan step (a [`Unit`] of one or more graph nodes, see [`super::fuse`]) becomes
//! the dispatches of one kernel family. One module per family, next to its WGSL file, with its
//! parameter structs (defined once with [`kernel_params!`](super::kernels::kernel_params),
//! mirrored in WGSL); [`lower`] names every op and calls its family's entry point
//! (`lower(cx, unit)`, or an [`elementwise::Ew`] method per element-wise op):
//!
//! | module | shader | ops |
//! |---|---|---|
//! | [`gemm`] | `matmul.wgsl`, `matmul_vec4.wgsl` | Dense (+ fused Add, batched), TimeConv, UpConv3x3 |
//! | [`conv`] | `conv.wgsl` | Conv3x3, GroupedConv3x3 |
//! | [`norm`] | `layer_norm.wgsl` | LayerNorm (+ fused Add, batched) |
//! | [`attention`] | `attention.wgsl` | Attention (batched) |
//! | [`window_attention`] | `window_attention.wgsl` | WindowAttention |
//! | [`deform`] | `deform_attention.wgsl` | DeformAttention (+ fused AddRefGrid) |
//! | [`elementwise`] | `elementwise.wgsl`, `sample.wgsl` | the others but Reshape (one [`elementwise::Ew`] method each) |

pub mod attention;
pub mod conv;
pub mod deform;
pub mod elementwise;
pub mod gemm;
pub mod norm;
pub mod window_attention;

use super::fuse::{constant_stride, Fusion, Loc, Member, Unit};
use super::kernels::{Dtype, Kernel, KernelParams};
use super::plan::{PlanLimits, Storage};
use crate::error::{Error, Result};
use crate::model::{Graph, Op, TensorId};
use std::ops::Range;

/// A range of a tensor's storage bound to one binding slot (bytes, relative to where the tensor
/// starts in its buffer); `tensor: None` is the plan's dummy buffer (bound where an optional
/// input such as a bias is absent).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Binding {
    pub tensor: Option<TensorId>,
    pub offset: u64,
    pub size: u64,
}

/// One dispatch: the kernel, its parameter block (the bytes of its `KernelParams` struct), the
/// output binding, the input bindings in binding order, the workgroup counts.
#[derive(Clone, Debug)]
pub struct Dispatch {
    pub kernel: Kernel,
    pub params: Vec<u8>,
    pub output: Binding,
    pub inputs: Vec<Binding>,
    pub workgroups: [u32; 3],
}

impl Dispatch {
    pub fn new<P: KernelParams>(kernel: Kernel, p: &P, output: Binding, inputs: Vec<Binding>, workgroups: [u32; 3]) -> Self {
        Dispatch { kernel, params: bytemuck::bytes_of(p).to_vec(), output, inputs, workgroups }
    }
}

pub const DUMMY: Binding = Binding { tensor: None, offset: 0, size: 16 };

/// "No grouping" in a view's rows-per-group.
pub const ALL_ROWS: u32 = u32::MAX;

/// A strided view operand of a view-capable kernel (GEMM, layer norm, attention), in elements
/// relative to the start of its binding: row `r` of member `z` starts at
/// `base + z * zstride + (r / rpo) * outer + (r % rpo) * ld`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ViewOp {
    pub binding: Binding,
    pub base: u32,
    pub rpo: u32,
    pub outer: u32,
    pub ld: u32,
    pub zstride: u32,
}

/// What a lowering needs: the graph, the adapter's limits, the storage precision and where
/// every tensor lives.
pub struct Cx<'a> {
    pub g: &'a Graph,
    pub limits: PlanLimits,
    pub dtype: Dtype,
    pub fusion: &'a Fusion,
    pub storage: &'a Storage,
}

pub(crate) fn numel(s: &[usize]) -> usize {
    s.iter().product()
}

/// `x` as a 32-bit kernel parameter (sizes, strides, offsets in elements), or an error where it
/// does not fit instead of a silently truncated value.
pub(crate) fn u(x: usize) -> Result<u32> {
    u32::try_from(x).map_err(|_| Error::Config(format!("a kernel parameter of {x} exceeds the GPU kernels' 32-bit range")))
}

/// Workgroup counts for a 1-D kernel of 256 invocations per workgroup over `n` items.
pub fn grid_1d(n: usize) -> [u32; 3] {
    let groups = n.div_ceil(256).max(1);
    let x = groups.min(32768);
    [x as u32, groups.div_ceil(x) as u32, 1]
}

/// Workgroup counts for one workgroup per item (rows), split over x and y.
pub fn grid_rows(rows: usize) -> [u32; 3] {
    let x = rows.clamp(1, 32768);
    [x as u32, rows.div_ceil(x).max(1) as u32, 1]
}

impl<'a> Cx<'a> {
    pub fn elem(&self) -> u64 {
        self.dtype.bytes()
    }
    pub fn shape(&self, t: TensorId) -> &'a [usize] {
        &self.g.tensor(t).shape
    }
    pub fn bytes(&self, t: TensorId) -> u64 {
        self.g.tensor(t).numel() as u64 * self.elem()
    }
    /// A whole contiguous tensor.
    pub fn whole(&self, t: TensorId) -> Binding {
        Binding { tensor: Some(t), offset: 0, size: self.bytes(t) }
    }
    /// Items `r` of a tensor split into items of `per_item` bytes.
    pub fn part(&self, t: TensorId, r: &Range<usize>, per_item: u64) -> Binding {
        Binding { tensor: Some(t), offset: r.start as u64 * per_item, size: r.len() as u64 * per_item }
    }
    /// Node `node` cannot be lowered: the engine built a graph its kernels do not support (a bug,
    /// [`Error::Internal`]).
    pub fn err<T>(&self, node: usize, m: impl std::fmt::Display) -> Result<T> {
        Err(Error::Internal(format!("step `{}`: {m}", self.g.nodes[node].label)))
    }

    /// Split `units` leading items into chunks whose bindings (`per_unit` bytes each) fit the
    /// binding limit, with at most `max_units` per chunk.
    pub fn chunks(&self, units: usize, per_unit: &[u64], max_units: usize, label: &str) -> Result<Vec<Range<usize>>> {
        let limits = self.limits;
        let widest = per_unit.iter().copied().max().unwrap_or(1).max(1);
        let mut c = ((limits.max_binding / widest) as usize).min(max_units).min(units);
        if c == 0 {
            return Err(Error::DeviceLimits(format!(
                "step `{label}` needs {widest} bytes per item in one binding, more than the adapter's \
                 max_storage_buffer_binding_size of {} bytes",
                limits.max_binding
            )));
        }
        if c < units {
            while c > 0 && per_unit.iter().any(|&b| !(b * c as u64).is_multiple_of(limits.offset_align)) {
                c -= 1;
            }
            if c == 0 {
                return Err(Error::DeviceLimits(format!(
                    "step `{label}` must be split across bindings but no chunk size gives offsets aligned \
                     to {} bytes",
                    limits.offset_align
                )));
            }
        }
        Ok((0..units).step_by(c).map(|s| s..(s + c).min(units)).collect())
    }

    /// Element offset of tensor `t` in its buffer.
    fn place(&self, t: TensorId) -> u64 {
        self.storage.offset[t] / self.elem()
    }

    /// The view operand of one member's tensor `t` whose rows are `ld` wide.
    fn view_one(&self, t: TensorId) -> Result<ViewOp> {
        let ld = u(*self.shape(t).last().unwrap_or(&1))?;
        Ok(match self.fusion.loc[t] {
            Loc::View { of, view } => ViewOp {
                binding: self.whole(of),
                base: u(view.base)?,
                rpo: view.rpo,
                outer: u(view.outer)?,
                ld: u(view.ld)?,
                zstride: 0,
            },
            _ => ViewOp { binding: self.whole(t), base: 0, rpo: ALL_ROWS, outer: 0, ld, zstride: 0 },
        })
    }

    /// The view operand reading (or writing) tensors `ts` as members `z = 0..` of a batched
    /// dispatch: one binding and a constant stride between the members. `None` when the members
    /// are not laid out that way.
    fn view(&self, ts: &[TensorId]) -> Result<Option<ViewOp>> {
        let first = self.view_one(ts[0])?;
        if ts.len() == 1 || ts.iter().all(|&t| t == ts[0]) {
            return Ok(Some(first));
        }
        let views: Vec<ViewOp> = ts.iter().map(|&t| self.view_one(t)).collect::<Result<_>>()?;
        Ok(self.batched_view(&views))
    }

    /// One view operand over the member views `views` (of different tensors), if they are at a
    /// constant stride in one binding.
    fn batched_view(&self, views: &[ViewOp]) -> Option<ViewOp> {
        let first = views[0];
        // The same storage, the same row layout, bases at a constant stride: the test fusion
        // batched the members by.
        let buf = |v: &ViewOp| v.binding.tensor.map(|t| self.storage.buffer_of[t]);
        let abs = |v: &ViewOp| v.binding.tensor.map_or(0, |t| self.place(t)) + v.base as u64;
        let members: Vec<_> = views.iter().map(|v| ((buf(v), v.rpo, v.outer, v.ld), abs(v))).collect();
        let step = constant_stride(&members)?;
        // One binding from the first member's storage to the end of the last one's.
        let last = views.last().unwrap();
        let t0 = first.binding.tensor?;
        let tl = last.binding.tensor?;
        let end = self.place(tl) * self.elem() + last.binding.offset + last.binding.size;
        let start = self.place(t0) * self.elem() + first.binding.offset;
        let size = end.checked_sub(start)?;
        if size > self.limits.max_binding || step > u32::MAX as u64 {
            return None;
        }
        Some(ViewOp { binding: Binding { tensor: Some(t0), offset: first.binding.offset, size }, zstride: step as u32, ..first })
    }

    /// The view operand of tensor `t(member)` of every member of `unit` (z = member). Fusion
    /// batched the members because these tensors are at a constant stride, so an error here is
    /// the planner's.
    pub fn members_view(&self, unit: &Unit, t: impl Fn(&Member) -> TensorId) -> Result<ViewOp> {
        let ts: Vec<TensorId> = unit.members.iter().map(t).collect();
        self.view(&ts)?.ok_or_else(|| {
            let label = &self.g.nodes[unit.members[0].node].label;
            Error::Config(format!("step `{label}`: operands not laid out for one batched dispatch"))
        })
    }

    /// The view operand of input `i` of every member of `unit`.
    pub fn input_view(&self, unit: &Unit, i: usize) -> Result<ViewOp> {
        self.members_view(unit, |m| self.g.nodes[m.node].inputs[i])
    }
}

/// The dispatches of one unit: every op named, so that a new op does not compile until it has a
/// lowering.
pub(crate) fn lower(cx: &Cx, unit: &Unit) -> Result<Vec<Dispatch>> {
    let node = &cx.g.nodes[unit.members[0].node];
    let ew = || elementwise::Ew::new(cx, unit);
    match &node.op {
        Op::Reshape => Ok(vec![]),
        Op::Dense { .. } | Op::TimeConv { .. } | Op::UpConv3x3 { .. } => gemm::lower(cx, unit),
        Op::Conv3x3 { .. } | Op::GroupedConv3x3 { .. } => conv::lower(cx, unit),
        Op::LayerNorm { .. } => norm::lower(cx, unit),
        Op::Attention { .. } => attention::lower(cx, unit),
        Op::WindowAttention { .. } => window_attention::lower(cx, unit),
        Op::DeformAttention { .. } => deform::lower(cx, unit),
        Op::Add { broadcast } => ew().add(*broadcast),
        Op::Patchify { p } => ew().patchify(*p),
        Op::Window { top, left, h, w } => ew().window(*top, *left, *h, *w),
        Op::MergeGather => ew().merge_gather(),
        Op::GroupProject { groups, act } => ew().group_project(*groups, *act),
        Op::AddRefGrid => ew().add_ref_grid(),
        Op::Repeat { n } => ew().repeat(*n),
        Op::Slice { axis, start, len } => ew().slice(*axis, *start, *len),
        Op::Concat { axis } => ew().concat(*axis),
        Op::StepMask => ew().step_mask(),
        Op::AnyValid => ew().any_valid(),
        Op::MaskRows => ew().mask_rows(),
        Op::MaxPool { axis } => ew().max_pool(*axis),
        Op::Logits => ew().logits(),
    }
}
