//! MODEL.md sections 5 and 6: Swin blocks, patch merging, the encoder stages and the skips.

use super::builder::Builder;
use super::graph::{Act, Op, TensorId};
use super::Skips;
use crate::config::{dims, Preset};

const EPS: f32 = 1e-5;

/// One Swin block (section 5) on `[B,S,S,C]`. The qkv / proj Dense layers act per token, so
/// they commute with the cyclic shift and the window partition, which live in the attention op.
pub fn block(b: &mut Builder, prefix: &str, x: TensorId, heads: usize, shift: usize) -> TensorId {
    let c = *b.shape(x).last().unwrap();
    let u = b.layer_norm(&format!("{prefix}.norm1"), x, EPS, Act::None);
    let qkv = b.dense(&format!("{prefix}.attn.qkv"), u, true, Act::None, None);
    let rpe = b.weight(&format!("{prefix}.attn.rpe_table"));
    let mut s = b.shape(qkv).to_vec();
    *s.last_mut().unwrap() = c;
    let o = b.node(&format!("{prefix}.attn"), Op::WindowAttention { heads, window: dims::WINDOW, shift }, &[qkv, rpe], s);
    let x1 = b.dense(&format!("{prefix}.attn.proj"), o, true, Act::None, Some(x));
    let u2 = b.layer_norm(&format!("{prefix}.norm2"), x1, EPS, Act::None);
    let h = b.dense(&format!("{prefix}.mlp.fc1"), u2, true, Act::Gelu, None);
    b.dense(&format!("{prefix}.mlp.fc2"), h, true, Act::None, Some(x1))
}

/// Patch merging `[B,S,S,C] -> [B,S/2,S/2,2C]`.
pub fn merge(b: &mut Builder, prefix: &str, x: TensorId) -> TensorId {
    let s = b.shape(x).to_vec();
    let gathered = b.node(&format!("{prefix}.gather"), Op::MergeGather, &[x], vec![s[0], s[1] / 2, s[2] / 2, 4 * s[3]]);
    let n = b.layer_norm(&format!("{prefix}.norm"), gathered, EPS, Act::None);
    b.dense(&format!("{prefix}.reduction"), n, false, Act::None, None)
}

/// A stage of two blocks (shift 0, then window/2); returns the stage output before merging.
fn stage(b: &mut Builder, prefix: &str, x: TensorId, heads: usize) -> TensorId {
    let x = block(b, &format!("{prefix}.block0"), x, heads, 0);
    block(b, &format!("{prefix}.block1"), x, heads, dims::WINDOW / 2)
}

/// Centre crop `[S/4, 3S/4)` of a challenge feature map (section 6); identity for `paper`.
fn skip_crop(b: &mut Builder, label: &str, x: TensorId) -> TensorId {
    if b.g.preset == Preset::Paper {
        return x;
    }
    let s = b.shape(x)[1];
    b.window(label, x, (s / 4) as isize, (s / 4) as isize, s / 2, s / 2)
}

/// The encoder stages (section 6).
pub fn encoder(b: &mut Builder, x0: TensorId, f0: TensorId) -> Skips {
    b.section("5-6");
    let ff = stage(b, "encoder.flow_stage1", f0, 3);
    b.mark(ff, "inter.encoder.flow_stage1.skip");
    let fm = merge(b, "encoder.flow_stage1.merge", ff);
    b.mark(fm, "inter.encoder.flow_stage1.out");

    let s1f = stage(b, "encoder.stage1", x0, 3);
    b.mark(s1f, "inter.encoder.stage1.skip");
    let m1 = merge(b, "encoder.stage1.merge", s1f);
    let in2 = b.add("encoder.stage2.in", m1, fm, None);
    b.mark(in2, "inter.encoder.stage2.in");

    let s2f = stage(b, "encoder.stage2", in2, 6);
    b.mark(s2f, "inter.encoder.stage2.skip");
    let m2 = merge(b, "encoder.stage2.merge", s2f);
    b.mark(m2, "inter.encoder.stage3.in");

    let s3f = stage(b, "encoder.stage3", m2, 12);
    b.mark(s3f, "inter.encoder.stage3.out");

    Skips {
        flow: skip_crop(b, "encoder.skip.flow.crop", ff),
        s1: skip_crop(b, "encoder.skip.s1.crop", s1f),
        s2: skip_crop(b, "encoder.skip.s2.crop", s2f),
        s3: skip_crop(b, "encoder.skip.s3.crop", s3f),
    }
}
