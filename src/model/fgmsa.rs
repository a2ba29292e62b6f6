//! MODEL.md section 7: FG-MSA (paper preset only). Returns `(Qf, flow_embed)`.
//! Released behaviour: keys and values come from the *unwarped* input (section 15.1); the
//! offsets act only through the sampled relative-position bias and the flow embedding.

use super::builder::Builder;
use super::graph::{Act, Op, TensorId};

/// Number of FG-MSA heads, which is also the number of offset groups.
pub const HEADS: usize = 8;
/// `tanh(.) * (H/2)` with H = W = 16.
pub const OFFSET_SCALE: f32 = 8.0;

/// FG-MSA (section 7) on S3 `x [B,16,16,384]`; returns `(Qf, flow_embed)`: Qf `[B,16,16,384]` is
/// `x` plus the attention output, `flow_embed [B,8,16,16,384]` embeds each group's offsets.
pub fn fgmsa(b: &mut Builder, x: TensorId) -> (TensorId, TensorId) {
    b.section("7");
    let s = b.shape(x).to_vec(); // [B,16,16,384]
    let q = b.dense("fgmsa.proj_q", x, true, Act::None, None);
    let conv_w = b.weight("fgmsa.offset.conv.weight");
    let conv_b = b.weight("fgmsa.offset.conv.bias");
    let o1 = b.node("fgmsa.offset.conv", Op::GroupedConv3x3 { groups: HEADS }, &[q, conv_w, conv_b], s.clone());
    let o3 = b.layer_norm("fgmsa.offset.norm", o1, 1e-3, Act::Gelu);
    let p = b.weight("fgmsa.offset.proj.weight");
    let off = b.node(
        "fgmsa.offset.proj",
        Op::GroupProject { groups: HEADS, act: Act::Tanh(OFFSET_SCALE) },
        &[o3, p],
        vec![s[0], HEADS, s[1], s[2], 2],
    );
    b.mark(off, "inter.fgmsa.offset");
    let pos = b.node("fgmsa.pos", Op::AddRefGrid, &[off], vec![s[0], HEADS, s[1], s[2], 2]);
    b.mark(pos, "inter.fgmsa.pos");
    let flow_embed = b.dense("fgmsa.flow_embed", off, true, Act::None, None);
    b.mark(flow_embed, "inter.fgmsa.flow_embed");
    let k = b.dense("fgmsa.proj_k", x, true, Act::None, None);
    let v = b.dense("fgmsa.proj_v", x, true, Act::None, None);
    let rpe = b.weight("fgmsa.rpe_table");
    let att = b.node("fgmsa.attn", Op::DeformAttention { heads: HEADS }, &[q, k, v, pos, rpe], s.clone());
    let y = b.dense("fgmsa.proj_out", att, true, Act::None, None);
    b.mark(y, "inter.fgmsa.attn_out");
    let qf = b.add("fgmsa.residual", x, y, None);
    (qf, flow_embed)
}
