//! Direct (grouped) 3x3 convolutions (`shaders/conv.wgsl`): the FG-MSA offset conv and the
//! decoder's 48 -> 2 heads; chunked over images when a binding would exceed the limit.

use super::{grid_1d, u, Cx, Dispatch};
use crate::error::{Error, Result};
use crate::gpu::fuse::Unit;
use crate::gpu::kernels::{act_code, kernel_params, Kernel};
use crate::model::{self, Op};

kernel_params! {
    /// `n` outputs of a `same` 3x3 conv over an `h x w` map, `cin` -> `cout` channels in
    /// `groups` groups, then the activation.
    pub struct Conv3x3Params {
        pub n: u32,
        pub h: u32,
        pub w: u32,
        pub cin: u32,
        pub cout: u32,
        pub groups: u32,
        pub act_kind: u32,
        pub act_scale: f32,
    }
}

pub(crate) fn lower(cx: &Cx, unit: &Unit) -> Result<Vec<Dispatch>> {
    let i = unit.members[0].node;
    let node = &cx.g.nodes[i];
    let (act, groups) = match &node.op {
        Op::Conv3x3 { act } => (*act, 1),
        Op::GroupedConv3x3 { groups } => (model::Act::None, *groups),
        other => return Err(Error::Internal(format!("conv: cannot lower {other:?}"))),
    };
    let xs = cx.shape(node.inputs[0]);
    let nd = xs.len();
    let (h, w, c) = (xs[nd - 3], xs[nd - 2], xs[nd - 1]);
    let l = super::numel(&xs[..nd - 3]);
    let co = *cx.shape(node.output).last().unwrap();
    if !c.is_multiple_of(groups) || !co.is_multiple_of(groups) {
        return cx.err(i, format!("{c} -> {co} channels do not split into {groups} groups"));
    }
    let (a, s) = act_code(act);
    let per = [cx.elem() * (h * w * c) as u64, cx.elem() * (h * w * co) as u64];
    let mut v = vec![];
    for r in cx.chunks(l, &per, usize::MAX, &node.label)? {
        let n = r.len() * h * w * co;
        let p = Conv3x3Params {
            n: u(n)?,
            h: u(h)?,
            w: u(w)?,
            cin: u(c)?,
            cout: u(co)?,
            groups: u(groups)?,
            act_kind: a,
            act_scale: s,
        };
        v.push(Dispatch::new(
            Kernel::Conv3x3,
            &p,
            cx.part(node.output, &r, per[1]),
            vec![cx.part(node.inputs[0], &r, per[0]), cx.whole(node.inputs[1]), cx.whole(node.inputs[2])],
            grid_1d(n),
        ));
    }
    Ok(v)
}
