//! The layer-norm family (`shaders/layer_norm.wgsl`, `shaders/layer_norm_subgroup.wgsl`):
//! LayerNorm + activation, with a fused residual Add, strided input / output / residual views
//! (slices and concatenation slots in place) and batching over the members of a unit.

use super::{grid_rows, u, Cx, Dispatch, DUMMY};
use crate::error::{Error, Result};
use crate::gpu::fuse::Unit;
use crate::gpu::kernels::{act_code, kernel_params, Kernel};
use crate::model::Op;

kernel_params! {
    /// LayerNorm of `rows` rows of `c` channels (batch member z = row / rows_per_z), then the
    /// activation, then (flags & 1) the residual. Views as in `GemmParams`; gamma and beta of
    /// member z start at `g_base + z * g_zstride`, `b_base + z * b_zstride`.
    pub struct LayerNormParams {
        pub rows: u32,
        pub c: u32,
        pub eps: f32,
        pub act_kind: u32,
        pub act_scale: f32,
        pub flags: u32,
        pub rows_per_z: u32,
        pub x_base: u32,
        pub x_rpo: u32,
        pub x_outer: u32,
        pub x_ld: u32,
        pub x_zstride: u32,
        pub y_base: u32,
        pub y_rpo: u32,
        pub y_outer: u32,
        pub y_ld: u32,
        pub y_zstride: u32,
        pub r_base: u32,
        pub r_rpo: u32,
        pub r_outer: u32,
        pub r_ld: u32,
        pub r_zstride: u32,
        pub g_base: u32,
        pub g_zstride: u32,
        pub b_base: u32,
        pub b_zstride: u32,
    }
}

pub(crate) fn lower(cx: &Cx, unit: &Unit) -> Result<Vec<Dispatch>> {
    let g = cx.g;
    let node = &g.nodes[unit.members[0].node];
    let Op::LayerNorm { eps, act } = node.op else {
        return Err(Error::Internal(format!("layer norm: cannot lower {:?}", node.op)));
    };
    let c = *cx.shape(node.output).last().unwrap();
    let rows_per_z = super::numel(cx.shape(node.output)) / c;
    let z = unit.members.len();
    let x = cx.input_view(unit, 0)?;
    let y = cx.members_view(unit, |m| m.add.map_or(g.nodes[m.node].output, |a| g.nodes[a.node].output))?;
    let gm = cx.input_view(unit, 1)?;
    let bt = cx.input_view(unit, 2)?;
    let r = match unit.members[0].add {
        // Members of one batch all fuse an Add or none does (fusion's batch key).
        Some(_) => Some(cx.members_view(unit, |m| m.add.expect("every member fuses an Add").other)?),
        None => None,
    };
    let (a, s) = act_code(act);
    let mut p = LayerNormParams {
        rows: u(rows_per_z * z)?,
        c: u(c)?,
        eps,
        act_kind: a,
        act_scale: s,
        flags: r.is_some() as u32,
        rows_per_z: u(rows_per_z)?,
        g_base: gm.base,
        g_zstride: gm.zstride,
        b_base: bt.base,
        b_zstride: bt.zstride,
        ..Default::default()
    };
    (p.x_base, p.x_rpo, p.x_outer, p.x_ld, p.x_zstride) = (x.base, x.rpo, x.outer, x.ld, x.zstride);
    (p.y_base, p.y_rpo, p.y_outer, p.y_ld, p.y_zstride) = (y.base, y.rpo, y.outer, y.ld, y.zstride);
    if let Some(r) = &r {
        (p.r_base, p.r_rpo, p.r_outer, p.r_ld, p.r_zstride) = (r.base, r.rpo, r.outer, r.ld, r.zstride);
    } else {
        p.r_rpo = super::ALL_ROWS;
    }
    let kernel = if cx.limits.subgroups { Kernel::LayerNormSubgroup } else { Kernel::LayerNorm };
    Ok(vec![Dispatch::new(
        kernel,
        &p,
        y.binding,
        vec![x.binding, gm.binding, bt.binding, r.map_or(DUMMY, |r| r.binding)],
        grid_rows(rows_per_z * z),
    )])
}
