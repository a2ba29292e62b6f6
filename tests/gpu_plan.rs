//! The GPU plan through the public plan summary (no device needed): the documented dispatch
//! counts and peak device memory (README and docs/gpu.md are the contract: these numbers are
//! theirs), and fusion staying off when every node's output is wanted.

use strajnet::{plan_summary, PlanRequest, Precision, Preset};

const MIB: f64 = (1u64 << 20) as f64;

fn summary(preset: Preset, batch: usize, f: impl FnOnce(&mut PlanRequest)) -> strajnet::PlanSummary {
    let mut r = PlanRequest::new(preset, batch);
    f(&mut r);
    plan_summary(&r).unwrap()
}

/// Peak device memory at batch 1, exactly the figures of docs/gpu.md and the README.
#[test]
fn peak_memory_is_the_documented_figure() {
    // (preset, peak bytes, peak MiB as documented, without reuse MiB as documented)
    let documented = [(Preset::Paper, PAPER_PEAK, "247.1", "576.1"), (Preset::Challenge, CHALLENGE_PEAK, "260.6", "951.5")];
    for (preset, bytes, mib, no_reuse) in documented {
        let s = summary(preset, 1, |_| {});
        assert_eq!(s.memory.total, bytes, "{preset}: peak device memory");
        assert_eq!(format!("{:.1}", s.memory.total as f64 / MIB), mib);
        assert_eq!(format!("{:.1}", s.memory.total_no_reuse as f64 / MIB), no_reuse);
        assert_eq!(s.memory.total, s.memory.weights + s.memory.inputs + s.memory.output + s.memory.pool);
        // f16 storage halves every buffer but the (padded) arena.
        let h = summary(preset, 1, |r| r.precision = Precision::F16);
        assert!(h.memory.total < s.memory.total / 2 + (1 << 20), "{preset}: f16 {} vs f32 {}", h.memory.total, s.memory.total);
    }
}

const PAPER_PEAK: u64 = 259_130_880;
const CHALLENGE_PEAK: u64 = 273_279_488;

/// At most 150 dispatches per paper forward pass (fused), 235 without fusion, as documented.
#[test]
fn dispatch_counts() {
    let paper = summary(Preset::Paper, 1, |_| {});
    assert_eq!(paper.dispatches, 137);
    assert!(paper.dispatches <= 150);
    assert_eq!(summary(Preset::Paper, 1, |r| r.fuse = false).dispatches, 235);
    assert_eq!(summary(Preset::Challenge, 1, |_| {}).dispatches, 133);
    assert_eq!(summary(Preset::Challenge, 1, |r| r.fuse = false).dispatches, 229);
    // The FLOPs executed do not depend on fusion: MODEL.md's 90.70 / 115.63 GFLOP as executed.
    assert_eq!(format!("{:.2}", paper.flops as f64 / 1e9), "90.70");
    assert_eq!(format!("{:.2}", summary(Preset::Challenge, 1, |_| {}).flops as f64 / 1e9), "115.63");
    // The model's FLOPs as MODEL.md section 16 counts them (its rows add up to 200.71 / 225.49),
    // per stage and in total.
    assert_eq!(format!("{:.2}", paper.model_flops as f64 / 1e9), "200.75");
    assert_eq!(format!("{:.2}", summary(Preset::Challenge, 1, |_| {}).model_flops as f64 / 1e9), "225.51");
    assert_eq!(paper.stages.iter().map(|s| s.model_flops).sum::<u64>(), paper.model_flops);
    assert_eq!(paper.stages.iter().map(|s| s.flops).sum::<u64>(), paper.flops);
    let up2 = paper.stages.iter().find(|s| s.name == "decoder.up2").unwrap();
    assert_eq!(up2.model_flops, up2.flops / 4 * 9, "an Up2 conv executes 4/9 of the model's FLOPs");
    // Stages are compute passes: fusion never merges two.
    assert_eq!(paper.stages.len(), summary(Preset::Paper, 1, |r| r.fuse = false).stages.len());
}
