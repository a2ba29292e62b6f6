//! Element-wise and data-movement kernels (`shaders/elementwise.wgsl`): one invocation per
//! output element, each kernel with its own parameter struct; and the flow warp of
//! `shaders/sample.wgsl`.

use super::{grid_1d, numel, u, Cx, Dispatch};
use crate::error::Result;
use crate::gpu::fuse::Unit;
use crate::gpu::kernels::{act_code, kernel_params, Kernel, KernelParams};
use crate::model::{Act, Node};

kernel_params! {
    /// The WGSL declarations of the element-wise kernels' parameter structs.
    pub const PARAMS;
    /// `a + b`, b repeated along one axis of length `axis` (1 if none), `inner` elements after it.
    pub struct AddParams { pub n: u32, pub axis: u32, pub inner: u32 }
    /// Window `[L,h_in,w_in,c] -> [L,h,w,c]` at (`top`, `left`), zero outside.
    pub struct WindowParams { pub n: u32, pub h_in: u32, pub w_in: u32, pub c: u32, pub h: u32, pub w: u32, pub top: i32, pub left: i32 }
    /// `x[outer, start..start+len, inner]` of `x [outer, axis, inner]`.
    pub struct SliceParams { pub n: u32, pub axis: u32, pub len: u32, pub start: u32, pub inner: u32 }
    /// One input `[outer, part, inner]` of a concatenation into `[outer, total, inner]` at `offset`.
    pub struct ConcatPartParams { pub n: u32, pub part: u32, pub total: u32, pub offset: u32, pub inner: u32 }
    /// `[B, rest] -> [B, reps, rest]`.
    pub struct RepeatParams { pub n: u32, pub rest: u32, pub reps: u32 }
    /// `x[..., 0] != 0` of actor features with `features` per step.
    pub struct StepMaskParams { pub n: u32, pub features: u32 }
    /// OR over the last axis (`steps` long) of a 0/1 mask.
    pub struct AnyValidParams { pub n: u32, pub steps: u32 }
    /// `x[.., a, :] * m[.., a]`, rows of `d`.
    pub struct MaskRowsParams { pub n: u32, pub d: u32 }
    /// Maximum over the middle axis of `[outer, axis, inner]`.
    pub struct MaxPoolParams { pub n: u32, pub axis: u32, pub inner: u32 }
    /// `[B,h,w,c] -> [B,h/p,w/p,p*p*c]`, features ordered (i, j, c).
    pub struct PatchifyParams { pub n: u32, pub h: u32, pub w: u32, pub c: u32, pub p: u32 }
    /// Patch-merging gather `[B,side,side,c] -> [B,side/2,side/2,4c]`.
    pub struct MergeGatherParams { pub n: u32, pub side: u32, pub c: u32 }
    /// FG-MSA reference points on `[.., h, w, 2]`.
    pub struct AddRefGridParams { pub n: u32, pub h: u32, pub w: u32 }
    /// Output assembly over `hw` pixels.
    pub struct LogitsParams { pub n: u32, pub hw: u32 }
    /// Per group: `act(x[.., g*c..(g+1)*c] · P)`, `x [B,hw,groups*c]`, `P [c,o]`.
    pub struct GroupProjectParams { pub n: u32, pub hw: u32, pub groups: u32, pub c: u32, pub o: u32, pub act_kind: u32, pub act_scale: f32 }
}
kernel_params! {
    /// Bilinear flow warp of `[L,h,w,c]` by `[L,h,w,2]`.
    pub struct FlowWarpParams { pub n: u32, pub h: u32, pub w: u32, pub c: u32 }
}

fn split3(s: &[usize], axis: usize) -> (usize, usize, usize) {
    (numel(&s[..axis]), s[axis], numel(&s[axis + 1..]))
}

/// One element-wise node being lowered (one invocation per output element); its methods, one
/// per op, are the arms of [`super::lower`]'s table.
pub(crate) struct Ew<'a> {
    cx: &'a Cx<'a>,
    node: &'a Node,
    /// Output elements.
    n_out: usize,
}

impl<'a> Ew<'a> {
    pub fn new(cx: &'a Cx<'a>, unit: &Unit) -> Ew<'a> {
        let node = &cx.g.nodes[unit.members[0].node];
        Ew { cx, node, n_out: numel(cx.shape(node.output)) }
    }
    fn input(&self, k: usize) -> &'a [usize] {
        self.cx.shape(self.node.inputs[k])
    }
    fn out(&self) -> &'a [usize] {
        self.cx.shape(self.node.output)
    }
    fn n(&self) -> Result<u32> {
        u(self.n_out)
    }
    /// The one dispatch of `kernel` over every output element, reading the node's first
    /// `inputs` inputs.
    fn one<P: KernelParams>(&self, kernel: Kernel, p: P, inputs: usize) -> Result<Vec<Dispatch>> {
        let ins = (0..inputs).map(|k| self.cx.whole(self.node.inputs[k])).collect();
        Ok(vec![Dispatch::new(kernel, &p, self.cx.whole(self.node.output), ins, grid_1d(self.n_out))])
    }

    pub fn add(&self, broadcast: Option<usize>) -> Result<Vec<Dispatch>> {
        let out = self.out();
        let (axis, inner) = match broadcast {
            Some(ax) => (out[ax], numel(&out[ax + 1..])),
            None => (1, self.n_out),
        };
        self.one(Kernel::Add, AddParams { n: self.n()?, axis: u(axis)?, inner: u(inner)? }, 2)
    }
    pub fn patchify(&self, p: usize) -> Result<Vec<Dispatch>> {
        let s = self.input(0);
        self.one(Kernel::Patchify, PatchifyParams { n: self.n()?, h: u(s[1])?, w: u(s[2])?, c: u(s[3])?, p: u(p)? }, 1)
    }
    pub fn window(&self, top: isize, left: isize, h: usize, w: usize) -> Result<Vec<Dispatch>> {
        let s = self.input(0);
        let nd = s.len();
        let p = WindowParams {
            n: self.n()?,
            h_in: u(s[nd - 3])?,
            w_in: u(s[nd - 2])?,
            c: u(s[nd - 1])?,
            h: u(h)?,
            w: u(w)?,
            top: top as i32,
            left: left as i32,
        };
        self.one(Kernel::Window, p, 1)
    }
    pub fn merge_gather(&self) -> Result<Vec<Dispatch>> {
        let s = self.input(0);
        self.one(Kernel::MergeGather, MergeGatherParams { n: self.n()?, side: u(s[1])?, c: u(s[3])? }, 1)
    }
    pub fn group_project(&self, groups: usize, act: Act) -> Result<Vec<Dispatch>> {
        let s = self.input(0);
        let (a, sc) = act_code(act);
        let p = GroupProjectParams {
            n: self.n()?,
            hw: u(s[1] * s[2])?,
            groups: u(groups)?,
            c: u(s[3] / groups)?,
            o: u(*self.out().last().unwrap())?,
            act_kind: a,
            act_scale: sc,
        };
        self.one(Kernel::GroupProject, p, 2)
    }
    pub fn add_ref_grid(&self) -> Result<Vec<Dispatch>> {
        let out = self.out();
        let nd = out.len();
        self.one(Kernel::AddRefGrid, AddRefGridParams { n: self.n()?, h: u(out[nd - 3])?, w: u(out[nd - 2])? }, 1)
    }
    pub fn repeat(&self, reps: usize) -> Result<Vec<Dispatch>> {
        let rest = numel(&self.input(0)[1..]);
        self.one(Kernel::Repeat, RepeatParams { n: self.n()?, rest: u(rest)?, reps: u(reps)? }, 1)
    }
    pub fn slice(&self, axis: usize, start: usize, len: usize) -> Result<Vec<Dispatch>> {
        let (_, a, inner) = split3(self.input(0), axis);
        self.one(Kernel::Slice, SliceParams { n: self.n()?, axis: u(a)?, len: u(len)?, start: u(start)?, inner: u(inner)? }, 1)
    }
    /// One copy per input, except the inputs their producer wrote straight into their slot.
    pub fn concat(&self, axis: usize) -> Result<Vec<Dispatch>> {
        let (_, total, inner) = split3(self.out(), axis);
        let out = self.cx.whole(self.node.output);
        let mut off = 0;
        let mut v = vec![];
        for (k, &t) in self.node.inputs.iter().enumerate() {
            let s = self.input(k);
            let len = s[axis];
            if !self.cx.fusion.written_in_place(t) {
                let nk = numel(s);
                let p = ConcatPartParams { n: u(nk)?, part: u(len)?, total: u(total)?, offset: u(off)?, inner: u(inner)? };
                v.push(Dispatch::new(Kernel::ConcatPart, &p, out, vec![self.cx.whole(t)], grid_1d(nk)));
            }
            off += len;
        }
        Ok(v)
    }
    pub fn step_mask(&self) -> Result<Vec<Dispatch>> {
        self.one(Kernel::StepMask, StepMaskParams { n: self.n()?, features: u(*self.input(0).last().unwrap())? }, 1)
    }
    pub fn any_valid(&self) -> Result<Vec<Dispatch>> {
        self.one(Kernel::AnyValid, AnyValidParams { n: self.n()?, steps: u(*self.input(0).last().unwrap())? }, 1)
    }
    pub fn mask_rows(&self) -> Result<Vec<Dispatch>> {
        self.one(Kernel::MaskRows, MaskRowsParams { n: self.n()?, d: u(*self.out().last().unwrap())? }, 2)
    }
    pub fn max_pool(&self, axis: usize) -> Result<Vec<Dispatch>> {
        let (_, a, inner) = split3(self.input(0), axis);
        self.one(Kernel::MaxPool, MaxPoolParams { n: self.n()?, axis: u(a)?, inner: u(inner)? }, 1)
    }
    pub fn logits(&self) -> Result<Vec<Dispatch>> {
        let s = self.input(0);
        let nd = s.len();
        self.one(Kernel::Logits, LogitsParams { n: self.n()?, hw: u(s[nd - 3] * s[nd - 2])? }, 2)
    }
}
