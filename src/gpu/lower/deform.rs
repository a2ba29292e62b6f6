//! FG-MSA deformable attention (`shaders/deform_attention.wgsl`), with the reference grid of
//! AddRefGrid added in the kernel when the planner fused it.

use super::attention::per_query_kernel;
use super::{u, Cx, Dispatch};
use crate::error::{Error, Result};
use crate::gpu::fuse::Unit;
use crate::gpu::kernels::{kernel_params, Kernel};
use crate::model::Op;

kernel_params! {
    /// FG-MSA attention over `h x w` tokens of `c` channels, `heads` heads, a `table x table`
    /// bias table, q·k scale `scale`; `add_grid`: the fourth input holds offsets, not positions.
    pub struct DeformAttentionParams {
        pub total: u32,
        pub h: u32,
        pub w: u32,
        pub c: u32,
        pub heads: u32,
        pub table: u32,
        pub scale: f32,
        pub add_grid: u32,
    }
}

/// The most tokens the kernel holds per query (`MAXT` in the shader).
pub const MAX_TOKENS: usize = 256;

pub(crate) fn lower(cx: &Cx, unit: &Unit) -> Result<Vec<Dispatch>> {
    let i = unit.members[0].node;
    let node = &cx.g.nodes[i];
    let Op::DeformAttention { heads } = node.op else {
        return Err(Error::Internal(format!("deform attention: cannot lower {:?}", node.op)));
    };
    let s = cx.shape(node.inputs[0]);
    let (b, h, w, c) = (s[0], s[1], s[2], s[3]);
    let rows = cx.shape(node.inputs[4])[0];
    let t = (rows as f64).sqrt() as usize;
    if h * w > MAX_TOKENS || t * t != rows {
        return cx.err(i, format!("deformable attention supports up to {MAX_TOKENS} tokens and a square table (got {h}x{w})"));
    }
    // The positions, or the offsets they are computed from when AddRefGrid was fused in.
    let (pos, add_grid) = match unit.members[0].prologue {
        Some(grid_node) => (cx.g.nodes[grid_node].inputs[0], 1),
        None => (node.inputs[3], 0),
    };
    let total = b * heads * h * w;
    let p = DeformAttentionParams {
        total: u(total)?,
        h: u(h)?,
        w: u(w)?,
        c: u(c)?,
        heads: u(heads)?,
        table: u(t)?,
        scale: ((c / heads) as f32).powf(-0.5),
        add_grid,
    };
    let ins = vec![
        cx.whole(node.inputs[0]),
        cx.whole(node.inputs[1]),
        cx.whole(node.inputs[2]),
        cx.whole(pos),
        cx.whole(node.inputs[4]),
    ];
    let (kernel, grid) = per_query_kernel(cx, Kernel::DeformAttention, Kernel::DeformAttentionSubgroup, total, c / heads);
    Ok(vec![Dispatch::new(kernel, &p, cx.whole(node.output), ins, grid)])
}
