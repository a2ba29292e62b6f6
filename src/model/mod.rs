//! The model, described once as data: [`build`] turns a preset and a batch size into a
//! [`Graph`] of ops labelled with MODEL.md sections. One file per part of MODEL.md; nothing
//! here computes (the `cpu` and `gpu` executors run the graph).

pub mod builder;
pub mod cross;
pub mod decoder;
pub mod embed;
pub mod fgmsa;
pub mod graph;
pub mod output;
pub mod prepare;
pub mod queries;
pub mod swin;
pub mod traj;

pub use graph::{Act, BlockId, Flops, Graph, Node, Op, OpKind, Repeat, Stage, TensorDef, TensorId, TensorKind, Transform};

use crate::config::{dims, Preset};
use builder::Builder;

/// The encoder's skip tensors (MODEL.md section 6), already cropped for `challenge`.
pub struct Skips {
    /// F, the flow-stage skip `[B,64,64,96]`.
    pub flow: TensorId,
    /// S1, the stage-1 skip `[B,64,64,96]`.
    pub s1: TensorId,
    /// S2, the stage-2 skip `[B,32,32,192]`.
    pub s2: TensorId,
    /// S3, the stage-3 output `[B,16,16,384]` (input to the queries, section 8).
    pub s3: TensorId,
}

/// The whole STrajNet forward pass for `preset` at batch size `batch`.
pub fn build(preset: Preset, batch: usize) -> Graph {
    assert!(batch >= 1, "batch size must be at least 1");
    let mut b = Builder::new(preset, batch);
    let g = preset.grid();
    let ogm = b.input(crate::io::OGM, &[batch, g, g, dims::STEPS]);
    let map = b.input(crate::io::MAP_IMAGE, &[batch, dims::MAP, dims::MAP, 3]);
    let flow = b.input(crate::io::VEC_FLOW, &[batch, g, g, 2]);
    let actors = b.input(crate::io::ACTORS, &[batch, dims::ACTORS, dims::STEPS, dims::FEATURES]);
    let occl = b.input(crate::io::OCCL_ACTORS, &[batch, dims::OCCL_ACTORS, dims::STEPS, dims::FEATURES]);

    let (x0, f0) = embed::patch_embeddings(&mut b, ogm, map, flow);
    let skips = swin::encoder(&mut b, x0, f0);
    let queries = queries::queries(&mut b, skips.s3);
    let traj = traj::trajectory_branch(&mut b, actors, occl);
    let d0 = cross::cross_attention(&mut b, queries, traj.keys, traj.actor_valid);
    let (occ, fl) = decoder::decoder(&mut b, d0, &skips);
    b.g.output = output::logits(&mut b, occ, fl);
    b.g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn graphs_build_and_use_every_weight() {
        for preset in Preset::ALL {
            for batch in [1, 2] {
                let g = build(preset, batch);
                assert_eq!(g.tensor(g.output).shape, vec![batch, dims::OUT, dims::OUT, dims::LOGITS]);
                let mut used: Vec<&str> = g
                    .weights()
                    .map(|(_, t)| match &t.kind {
                        TensorKind::Weight { source, .. } => source.as_str(),
                        _ => unreachable!(),
                    })
                    .collect();
                used.sort();
                used.dedup();
                let expected = crate::weights::manifest::for_preset(preset).count();
                assert_eq!(used.len(), expected, "{preset}: every weight of the preset is used once");
                let inter = g.tensors.iter().filter(|t| t.inter.is_some()).count();
                let expect_inter = if preset == Preset::Paper { 27 } else { 23 };
                assert_eq!(inter, expect_inter, "{preset}: intermediates");
            }
        }
    }

    /// The graph's FLOPs against MODEL.md section 16, row by row: each stage's model FLOPs
    /// (`Flops::model`) equal the table to its two decimals; the executed counts are those rows
    /// with the exact rewrites (an Up2 + 3x3 conv run as 2x2 phase convs, 4/9 of the work; a
    /// TimeConv on a repeated input as one pre-summed tap, 1/8) plus the element-wise work, and
    /// their totals the figures the docs give (90.70 / 115.63 GFLOP).
    #[test]
    fn flops_match_model_md() {
        let table: [(&[&str], f64, f64); 12] = [
            (&["encoder.patch_embed"], 0.20, 0.69),
            (&["encoder.flow_stage1"], 2.16, 8.66),
            (&["encoder.stage1"], 2.16, 8.66),
            (&["encoder.stage2"], 2.06, 8.25),
            (&["encoder.stage3"], 1.86, 7.45),
            (&["fgmsa"], 0.49, 0.0),
            (&["traj"], 0.44, 0.44),
            (&["cross"], 1.50, 1.50),
            (&["decoder.up0", "decoder.skip0"], 15.70, 15.70),
            (&["decoder.up1", "decoder.skip1", "decoder.flow_skip"], 27.38, 27.38),
            (&["decoder.up2", "decoder.up3", "decoder.occ_head"], 73.38, 73.38),
            (&["decoder.flow_up0", "decoder.flow_up1", "decoder.flow_head"], 73.38, 73.38),
        ];
        for (preset, executed) in [(Preset::Paper, 90_697_624_128u64), (Preset::Challenge, 115_634_592_320)] {
            let g = build(preset, 1);
            assert_eq!(g.total_flops(), executed, "{preset}: executed FLOPs");
            assert_eq!(build(preset, 2).pass_flops(), Flops { model: 2 * g.pass_flops().model, executed: 2 * executed });
            for n in &g.nodes {
                let f = g.op_flops(n);
                let want_executed = match n.op {
                    Op::UpConv3x3 { .. } => f.model / 9 * 4,
                    Op::TimeConv { .. } => f.model / 8,
                    // Element-wise work, which section 16 does not count.
                    _ if f.model == 0 => f.executed,
                    _ => f.model,
                };
                assert_eq!(f.executed, want_executed, "{preset} {}: executed against model FLOPs", n.label);
            }
            let nominal_exact = |stages: &[&str]| -> f64 {
                let idx = (0..g.nodes.len()).filter(|&i| stages.contains(&g.nodes[i].stage.as_str()));
                g.nodes_flops(idx).model as f64 / 1e9
            };
            let (mut total, mut rows) = (0.0, 0.0);
            for (stages, paper, challenge) in table {
                let want = if preset == Preset::Paper { paper } else { challenge };
                let got = nominal_exact(stages);
                assert_eq!((got * 100.0).round() / 100.0, want, "{preset} {stages:?}: GFLOP against MODEL.md section 16");
                total += got;
                rows += want;
            }
            // MODEL.md's paper rows add up to 200.71 while its total line says 200.8 (225.49 and
            // 225.5 for challenge): the rows are what is checked, the total against their sum.
            assert!((total - rows).abs() < 0.06, "{preset}: total {total} against the rows' sum {rows}");
            let model_total = g.pass_flops().model as f64 / 1e9;
            assert!((model_total - total).abs() < 1e-9, "{preset}: every model FLOP is in a row of the table");
        }
    }
}
