//! MODEL.md section 10: per-waypoint cross-attention (`cross.wp0..7`), giving D0 `[B,8,16,16,384]`.

use super::builder::Builder;
use super::graph::{Act, TensorId};
use super::traj::mha;
use crate::config::dims;

const EPS: f32 = 1e-3;

/// Per-waypoint cross-attention (section 10): each waypoint's `queries [B,8,16,16,384]` slice
/// attends to the trajectory `keys [B,64,384]` masked by `actor_valid [B,64]`; returns D0
/// `[B,8,16,16,384]`. The eight waypoints are marked as repetitions of one block (the GPU
/// planner batches their layers).
pub fn cross_attention(b: &mut Builder, queries: TensorId, keys: TensorId, actor_valid: TensorId) -> TensorId {
    b.section("10");
    let s = b.shape(queries).to_vec(); // [B,8,16,16,384]
    let (bs, h, w, c) = (s[0], s[2], s[3], s[4]);
    let mut outs = Vec::new();
    let waypoints = b.repeated_block();
    for k in 0..dims::WAYPOINTS {
        b.repeat(waypoints, k);
        let p = format!("cross.wp{k}");
        let qk = b.slice(&format!("{p}.query"), queries, 1, k, 1);
        let qk = b.reshape(&format!("{p}.query.tokens"), qk, &[bs, h * w, c]);
        let a = mha(b, &format!("{p}.attn"), qk, keys, None, actor_valid);
        let l1 = b.layer_norm(&format!("{p}.norm1"), a, EPS, Act::None);
        let f1 = b.dense(&format!("{p}.ffn1"), l1, true, Act::Elu, None);
        let f2 = b.dense(&format!("{p}.ffn2"), f1, true, Act::None, None);
        let l2 = b.layer_norm(&format!("{p}.norm2"), f2, EPS, Act::None);
        let d = b.add(&format!("{p}.out"), l2, qk, None);
        outs.push(b.reshape(&format!("{p}.out.map"), d, &[bs, 1, h, w, c]));
    }
    b.end_repeat();
    let d0 = b.concat("cross.out", &outs, 1);
    b.mark(d0, "inter.cross.out");
    d0
}
