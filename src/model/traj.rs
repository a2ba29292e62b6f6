//! MODEL.md section 9: the trajectory branch (`traj.encoder`, `traj.interaction`, output norms).

use super::builder::Builder;
use super::graph::{Act, Op, TensorId, Transform};
use crate::config::dims;

const EPS: f32 = 1e-3;

/// The outputs of the trajectory branch that the cross-attention (section 10) consumes.
pub struct Traj {
    /// Kt `[B,64,384]`.
    pub keys: TensorId,
    /// Actor validity c `[B,64]` (0/1).
    pub actor_valid: TensorId,
}

/// Masked MHA (section 1) with tensorflow-addons' weights `prefix.{query,key,value,out}`.
pub fn mha(b: &mut Builder, prefix: &str, x: TensorId, y: TensorId, qmask: Option<TensorId>, kmask: TensorId) -> TensorId {
    let wq = b.weight_as(&format!("{prefix}.query.weight"), Transform::MhaIn);
    let wk = b.weight_as(&format!("{prefix}.key.weight"), Transform::MhaIn);
    let wv = b.weight_as(&format!("{prefix}.value.weight"), Transform::MhaIn);
    let spec = crate::weights::manifest::find(&format!("{prefix}.query.weight")).unwrap();
    let (heads, head_dim) = (spec.shape[0], spec.shape[2]);
    let q = b.dense_with(&format!("{prefix}.query"), x, wq, false, Act::None, None);
    let k = b.dense_with(&format!("{prefix}.key"), y, wk, false, Act::None, None);
    let v = b.dense_with(&format!("{prefix}.value"), y, wv, false, Act::None, None);
    let mut inputs = vec![q, k, v];
    inputs.extend(qmask);
    inputs.push(kmask);
    let s = b.shape(q).to_vec();
    let o = b.node(prefix, Op::Attention { heads, head_dim, query_mask: qmask.is_some() }, &inputs, s);
    b.dense(&format!("{prefix}.out"), o, true, Act::None, None)
}

/// The trajectory branch (section 9) on `actors [B,48,11,8]` and `occl [B,16,11,8]`: the 64
/// actors are encoded over their 11 steps, then interact; returns the keys and actor validity.
pub fn trajectory_branch(b: &mut Builder, actors: TensorId, occl: TensorId) -> Traj {
    b.section("9");
    let bs = b.batch();
    let (a, t) = (dims::ALL_ACTORS, dims::STEPS);
    let f = b.concat("traj.actors", &[actors, occl], 1); // [B,64,11,8]
    let m = b.node("traj.step_mask", Op::StepMask, &[f], vec![bs, a, t]);
    let c = b.node("traj.actor_valid", Op::AnyValid, &[m], vec![bs, a]);

    // traj.encoder, shared by the 64 actors (each actor is one attention group of 11 steps).
    let xy = b.slice("traj.encoder.motion", f, 3, 0, 5);
    let n = b.dense("traj.encoder.node_embed", xy, true, Act::Elu, None); // [B,64,11,64]
    let z = mha(b, "traj.encoder.attn", n, n, Some(m), m); // [B,64,11,320]
    let p = b.node("traj.encoder.pool", Op::MaxPool { axis: 2 }, &[z], vec![bs, a, 320]);
    let step0 = b.slice("traj.encoder.step0", f, 2, 0, 1);
    let onehot = b.slice("traj.encoder.type", step0, 3, 5, 3);
    let onehot = b.reshape("traj.encoder.type.rows", onehot, &[bs, a, 3]);
    let e = b.dense("traj.encoder.type_embed", onehot, false, Act::None, None); // [B,64,64]
    let pe = b.concat("traj.encoder.concat", &[p, e], 2);
    let h = b.dense("traj.encoder.fuse", pe, true, Act::Elu, None); // H [B,64,384]
    b.mark(h, "inter.traj.encoder.out");

    // traj.interaction (no residual inside the block, section 15.8).
    let eseg = b.weight_as("traj.seg_embed.weight", Transform::SegRows); // [64,384]
    let hm = b.node("traj.interaction.masked", Op::MaskRows, &[h, c], vec![bs, a, 384]);
    let query = b.add("traj.interaction.query", hm, eseg, Some(0));
    let att = mha(b, "traj.interaction.attn", query, hm, Some(c), c);
    let l1 = b.layer_norm("traj.interaction.norm1", att, EPS, Act::None);
    let f1 = b.dense("traj.interaction.ffn1", l1, true, Act::Elu, None);
    let f2 = b.dense("traj.interaction.ffn2", f1, true, Act::None, None);
    let v = b.layer_norm("traj.interaction.norm2", f2, EPS, Act::None);
    b.mark(v, "inter.traj.interaction.attn_out");

    let hv = b.add("traj.sum", h, v, None);
    let hve = b.add("traj.sum.seg", hv, eseg, Some(0));
    let obs = b.slice("traj.obs", hve, 1, 0, dims::ACTORS);
    let occ = b.slice("traj.occ", hve, 1, dims::ACTORS, dims::OCCL_ACTORS);
    let k_obs = b.layer_norm("traj.obs_norm", obs, EPS, Act::None);
    let k_occ = b.layer_norm("traj.occ_norm", occ, EPS, Act::None);
    let keys = b.concat("traj.out", &[k_obs, k_occ], 1);
    b.mark(keys, "inter.traj.out");
    Traj { keys, actor_valid: c }
}
