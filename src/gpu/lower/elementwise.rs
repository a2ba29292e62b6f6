//! Element-wise and data-movement kernels (`shaders/elementwise.wgsl`): one invocation per
//! output element, each kernel with its own parameter struct; and the flow warp of
//! `shaders/sample.wgsl`.

use super::{grid_1d, numel, u, Cx, Dispatch};
use crate::error::Result;
use crate::gpu::fuse::Unit;
use crate::gpu::kernels::{act_code, kernel_params, Kernel, KernelParams};
use crate::model::Op;

kernel_params! {
    /// `a + b`, b repeated along one axis of length `axis` (1 if none), `inner` elements after it.
    pub struct AddParams { pub n: u32, pub axis: u32, pub inner: u32 }
}
kernel_params! {
    /// Window `[L,h_in,w_in,c] -> [L,h,w,c]` at (`top`, `left`), zero outside.
    pub struct WindowParams { pub n: u32, pub h_in: u32, pub w_in: u32, pub c: u32, pub h: u32, pub w: u32, pub top: i32, pub left: i32 }
}
kernel_params! {
    /// `x[outer, start..start+len, inner]` of `x [outer, axis, inner]`.
    pub struct SliceParams { pub n: u32, pub axis: u32, pub len: u32, pub start: u32, pub inner: u32 }
}
kernel_params! {
    /// One input `[outer, part, inner]` of a concatenation into `[outer, total, inner]` at `offset`.
    pub struct ConcatPartParams { pub n: u32, pub part: u32, pub total: u32, pub offset: u32, pub inner: u32 }
}
kernel_params! {
    /// `[B, rest] -> [B, reps, rest]`.
    pub struct RepeatParams { pub n: u32, pub rest: u32, pub reps: u32 }
}
kernel_params! {
    /// `x[..., 0] != 0` of actor features with `features` per step.
    pub struct StepMaskParams { pub n: u32, pub features: u32 }
}
kernel_params! {
    /// OR over the last axis (`steps` long) of a 0/1 mask.
    pub struct AnyValidParams { pub n: u32, pub steps: u32 }
}
kernel_params! {
    /// `x[.., a, :] * m[.., a]`, rows of `d`.
    pub struct MaskRowsParams { pub n: u32, pub d: u32 }
}
kernel_params! {
    /// Maximum over the middle axis of `[outer, axis, inner]`.
    pub struct MaxPoolParams { pub n: u32, pub axis: u32, pub inner: u32 }
}
kernel_params! {
    /// `[B,h,w,c] -> [B,h/p,w/p,p*p*c]`, features ordered (i, j, c).
    pub struct PatchifyParams { pub n: u32, pub h: u32, pub w: u32, pub c: u32, pub p: u32 }
}
kernel_params! {
    /// Patch-merging gather `[B,side,side,c] -> [B,side/2,side/2,4c]`.
    pub struct MergeGatherParams { pub n: u32, pub side: u32, pub c: u32 }
}
kernel_params! {
    /// FG-MSA reference points on `[.., h, w, 2]`.
    pub struct AddRefGridParams { pub n: u32, pub h: u32, pub w: u32 }
}
kernel_params! {
    /// Output assembly over `hw` pixels.
    pub struct LogitsParams { pub n: u32, pub hw: u32 }
}
kernel_params! {
    /// Per group: `act(x[.., g*c..(g+1)*c] · P)`, `x [B,hw,groups*c]`, `P [c,o]`.
    pub struct GroupProjectParams { pub n: u32, pub hw: u32, pub groups: u32, pub c: u32, pub o: u32, pub act_kind: u32, pub act_scale: f32 }
}
kernel_params! {
    /// Bilinear flow warp of `[L,h,w,c]` by `[L,h,w,2]`.
    pub struct FlowWarpParams { pub n: u32, pub h: u32, pub w: u32, pub c: u32 }
}

/// The WGSL declarations of this family's parameter structs.
pub const PARAMS: [&str; 14] = [
    AddParams::WGSL,
    WindowParams::WGSL,
    SliceParams::WGSL,
    ConcatPartParams::WGSL,
    RepeatParams::WGSL,
    StepMaskParams::WGSL,
    AnyValidParams::WGSL,
    MaskRowsParams::WGSL,
    MaxPoolParams::WGSL,
    PatchifyParams::WGSL,
    MergeGatherParams::WGSL,
    AddRefGridParams::WGSL,
    LogitsParams::WGSL,
    GroupProjectParams::WGSL,
];

fn split3(s: &[usize], axis: usize) -> (usize, usize, usize) {
    (numel(&s[..axis]), s[axis], numel(&s[axis + 1..]))
}

pub(crate) fn lower(cx: &Cx, unit: &Unit) -> Result<Vec<Dispatch>> {
    let i = unit.members[0].node;
    let node = &cx.g.nodes[i];
    let sh = |k: usize| cx.shape(node.inputs[k]);
    let out_shape = cx.shape(node.output);
    let out = cx.whole(node.output);
    let inp = |k: usize| cx.whole(node.inputs[k]);
    let n_out = numel(out_shape);
    let n = u(n_out);
    let ew = |kernel: Kernel, p: &dyn Fn() -> Vec<u8>, inputs| {
        vec![Dispatch { kernel, params: p(), output: out, inputs, workgroups: grid_1d(n_out) }]
    };
    fn b<P: KernelParams>(p: P) -> Vec<u8> {
        bytemuck::bytes_of(&p).to_vec()
    }
    Ok(match &node.op {
        Op::Add { broadcast } => {
            let (axis, inner) = match broadcast {
                Some(ax) => (out_shape[*ax], numel(&out_shape[ax + 1..])),
                None => (1, n_out),
            };
            ew(Kernel::Add, &|| b(AddParams { n, axis: u(axis), inner: u(inner) }), vec![inp(0), inp(1)])
        }
        Op::Patchify { p } => {
            let s = sh(0);
            ew(Kernel::Patchify, &|| b(PatchifyParams { n, h: u(s[1]), w: u(s[2]), c: u(s[3]), p: u(*p) }), vec![inp(0)])
        }
        Op::Window { top, left, h, w } => {
            let s = sh(0);
            let nd = s.len();
            let p = WindowParams {
                n,
                h_in: u(s[nd - 3]),
                w_in: u(s[nd - 2]),
                c: u(s[nd - 1]),
                h: u(*h),
                w: u(*w),
                top: *top as i32,
                left: *left as i32,
            };
            ew(Kernel::Window, &|| b(p), vec![inp(0)])
        }
        Op::MergeGather => {
            let s = sh(0);
            ew(Kernel::MergeGather, &|| b(MergeGatherParams { n, side: u(s[1]), c: u(s[3]) }), vec![inp(0)])
        }
        Op::GroupProject { groups, act } => {
            let s = sh(0);
            let (a, sc) = act_code(*act);
            let p = GroupProjectParams {
                n,
                hw: u(s[1] * s[2]),
                groups: u(*groups),
                c: u(s[3] / groups),
                o: u(*out_shape.last().unwrap()),
                act_kind: a,
                act_scale: sc,
            };
            ew(Kernel::GroupProject, &|| b(p), vec![inp(0), inp(1)])
        }
        Op::AddRefGrid => {
            let nd = out_shape.len();
            ew(Kernel::AddRefGrid, &|| b(AddRefGridParams { n, h: u(out_shape[nd - 3]), w: u(out_shape[nd - 2]) }), vec![inp(0)])
        }
        Op::Repeat { n: reps } => {
            let rest = numel(&sh(0)[1..]);
            ew(Kernel::Repeat, &|| b(RepeatParams { n, rest: u(rest), reps: u(*reps) }), vec![inp(0)])
        }
        Op::Slice { axis, start, len } => {
            let (_, a, inner) = split3(sh(0), *axis);
            let p = SliceParams { n, axis: u(a), len: u(*len), start: u(*start), inner: u(inner) };
            ew(Kernel::Slice, &|| b(p), vec![inp(0)])
        }
        Op::Concat { axis } => {
            let (_, total, inner) = split3(out_shape, *axis);
            let mut off = 0;
            let mut v = vec![];
            for k in 0..node.inputs.len() {
                let s = sh(k);
                let len = s[*axis];
                // Inputs whose producer wrote them straight into their slot need no copy.
                if !cx.fusion.written_in_place(node.inputs[k]) {
                    let nk = numel(s);
                    let p = ConcatPartParams { n: u(nk), part: u(len), total: u(total), offset: u(off), inner: u(inner) };
                    v.push(Dispatch::new(Kernel::ConcatPart, &p, out, vec![inp(k)], grid_1d(nk)));
                }
                off += len;
            }
            v
        }
        Op::StepMask => ew(Kernel::StepMask, &|| b(StepMaskParams { n, features: u(*sh(0).last().unwrap()) }), vec![inp(0)]),
        Op::AnyValid => ew(Kernel::AnyValid, &|| b(AnyValidParams { n, steps: u(*sh(0).last().unwrap()) }), vec![inp(0)]),
        Op::MaskRows => ew(Kernel::MaskRows, &|| b(MaskRowsParams { n, d: u(*out_shape.last().unwrap()) }), vec![inp(0), inp(1)]),
        Op::MaxPool { axis } => {
            let (_, a, inner) = split3(sh(0), *axis);
            ew(Kernel::MaxPool, &|| b(MaxPoolParams { n, axis: u(a), inner: u(inner) }), vec![inp(0)])
        }
        Op::Logits => {
            let s = sh(0);
            let nd = s.len();
            ew(Kernel::Logits, &|| b(LogitsParams { n, hw: u(s[nd - 3] * s[nd - 2]) }), vec![inp(0), inp(1)])
        }
        other => return cx.err(i, format!("no kernel for {other:?}")),
    })
}
