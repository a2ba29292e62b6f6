//! Swin (shifted-)window attention (`shaders/window_attention.wgsl`).

use super::{u, Cx, Dispatch};
use crate::error::{Error, Result};
use crate::gpu::fuse::Unit;
use crate::gpu::kernels::{kernel_params, Kernel};
use crate::model::Op;

kernel_params! {
    /// Window attention on a `side x side` token map of `c` channels, `heads` heads, cyclic
    /// shift `shift`, q scale `scale`; one workgroup per (window, head), y = batch item.
    pub struct WindowAttentionParams {
        pub side: u32,
        pub c: u32,
        pub heads: u32,
        pub shift: u32,
        pub scale: f32,
    }
}

/// The window side and the largest head dimension the kernel supports.
pub const WINDOW: usize = 8;
pub const MAX_HEAD_DIM: usize = 32;

pub(crate) fn lower(cx: &Cx, unit: &Unit) -> Result<Vec<Dispatch>> {
    let i = unit.members[0].node;
    let node = &cx.g.nodes[i];
    let Op::WindowAttention { heads, window, shift } = node.op else {
        return Err(Error::Internal(format!("window attention: cannot lower {:?}", node.op)));
    };
    let s = cx.shape(node.inputs[0]);
    let (b, side, c) = (s[0], s[1], cx.shape(node.output)[3]);
    let d = c / heads;
    if window != WINDOW || d > MAX_HEAD_DIM || side % WINDOW != 0 || s[2] != side {
        return cx.err(
            i,
            format!(
                "window attention needs window {WINDOW}, head dim <= {MAX_HEAD_DIM} and a square map (got window {window}, d {d}, {side}x{})",
                s[2]
            ),
        );
    }
    let nw = side / WINDOW;
    let p = WindowAttentionParams { side: u(side)?, c: u(c)?, heads: u(heads)?, shift: u(shift)?, scale: (d as f32).powf(-0.5) };
    let kernel = if cx.limits.subgroups { Kernel::WindowAttentionSubgroup } else { Kernel::WindowAttention };
    Ok(vec![Dispatch::new(
        kernel,
        &p,
        cx.whole(node.output),
        vec![cx.whole(node.inputs[0]), cx.whole(node.inputs[1])],
        [u(nw * nw * heads)?, u(b)?, 1],
    )])
}
