//! The attention family (`shaders/attention.wgsl`): the masked MHA core, batched over the
//! members of a unit (cross-attention's eight waypoints run as one dispatch).

use super::{grid_1d, grid_rows, numel, u, Cx, Dispatch, DUMMY};
use crate::error::{Error, Result};
use crate::gpu::fuse::Unit;
use crate::gpu::kernels::{kernel_params, Kernel};
use crate::model::Op;

kernel_params! {
    /// Masked attention of `groups` groups of `n` queries over `m` keys, `heads` heads of `d`
    /// channels; one invocation per (member, group, head, query), `per_z` per member; each
    /// operand of member z starts at `*_base + z * *_zstride`.
    pub struct AttentionParams {
        pub total: u32,
        pub per_z: u32,
        pub n: u32,
        pub m: u32,
        pub heads: u32,
        pub d: u32,
        pub has_qmask: u32,
        pub scale: f32,
        pub q_base: u32,
        pub q_zstride: u32,
        pub k_base: u32,
        pub k_zstride: u32,
        pub v_base: u32,
        pub v_zstride: u32,
        pub y_base: u32,
        pub y_zstride: u32,
        pub qm_base: u32,
        pub qm_zstride: u32,
        pub km_base: u32,
        pub km_zstride: u32,
    }
}

/// The most keys the kernel holds per query (`MAXM` in the shader).
pub const MAX_KEYS: usize = 64;

/// Queries per workgroup of the subgroup kernels (`SG_QUERIES` in softmax_subgroup.wgsl).
const SUBGROUP_QUERIES: usize = 8;

/// The largest head the subgroup kernels take (`ONLINE_MAXV` in softmax_subgroup.wgsl); larger
/// heads run on the serial kernel.
const SUBGROUP_MAX_HEAD_DIM: usize = 64;

/// The kernel and workgroup grid of an attention over `queries` queries with heads of
/// `head_dim` channels: `subgroup` (8 queries per workgroup) where the adapter has subgroups
/// and the head fits it, else `serial` (one invocation per query). Shared by the masked MHA and
/// FG-MSA lowerings; the Swin window kernels keep one workgroup per window either way.
pub(crate) fn per_query_kernel(cx: &Cx, serial: Kernel, subgroup: Kernel, queries: usize, head_dim: usize) -> (Kernel, [u32; 3]) {
    if cx.limits.subgroups && head_dim <= SUBGROUP_MAX_HEAD_DIM {
        (subgroup, grid_rows(queries.div_ceil(SUBGROUP_QUERIES)))
    } else {
        (serial, grid_1d(queries))
    }
}

pub(crate) fn lower(cx: &Cx, unit: &Unit) -> Result<Vec<Dispatch>> {
    let g = cx.g;
    let i0 = unit.members[0].node;
    let node = &g.nodes[i0];
    let Op::Attention { heads, head_dim, query_mask } = node.op else {
        return Err(Error::Internal(format!("attention: cannot lower {:?}", node.op)));
    };
    let qs = cx.shape(node.inputs[0]);
    let ks = cx.shape(node.inputs[1]);
    let nq = qs[qs.len() - 2];
    let m = ks[ks.len() - 2];
    if m > MAX_KEYS {
        return cx.err(i0, format!("attention supports up to {MAX_KEYS} keys (got {m})"));
    }
    let groups = numel(qs) / (nq * heads * head_dim);
    let per_z = groups * heads * nq;
    let z = unit.members.len();
    let q = cx.input_view(unit, 0)?;
    let k = cx.input_view(unit, 1)?;
    let v = cx.input_view(unit, 2)?;
    let y = cx.members_view(unit, |mm| g.nodes[mm.node].output)?;
    let qm = if query_mask { Some(cx.input_view(unit, 3)?) } else { None };
    let km = cx.input_view(unit, 3 + query_mask as usize)?;
    if [&q, &k, &v, &y, &km].iter().any(|v| v.rpo != super::ALL_ROWS) {
        return cx.err(i0, "operands not laid out for one batched dispatch");
    }
    let p = AttentionParams {
        total: u(per_z * z)?,
        per_z: u(per_z)?,
        n: u(nq)?,
        m: u(m)?,
        heads: u(heads)?,
        d: u(head_dim)?,
        has_qmask: query_mask as u32,
        scale: 1.0 / (head_dim as f32).sqrt(),
        q_base: q.base,
        q_zstride: q.zstride,
        k_base: k.base,
        k_zstride: k.zstride,
        v_base: v.base,
        v_zstride: v.zstride,
        y_base: y.base,
        y_zstride: y.zstride,
        qm_base: qm.map_or(0, |x| x.base),
        qm_zstride: qm.map_or(0, |x| x.zstride),
        km_base: km.base,
        km_zstride: km.zstride,
    };
    let (kernel, grid) = per_query_kernel(cx, Kernel::Attention, Kernel::AttentionSubgroup, per_z * z, head_dim);
    Ok(vec![Dispatch::new(
        kernel,
        &p,
        y.binding,
        vec![q.binding, k.binding, v.binding, qm.map_or(DUMMY, |x| x.binding), km.binding],
        grid,
    )])
}
