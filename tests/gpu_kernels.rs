//! Every case of the op-case table (`strajnet::testing::ops`) on every GPU adapter wgpu sees
//! and every kernel variant it can run (register-only and tiled GEMM, workgroup and subgroup
//! reductions, f32 and f16 storage, with and without wgpu's shader runtime checks), against the
//! CPU path: one test per op family, in the spirit of candle's `test_device!` and ggml's
//! test-backend-ops. Inputs use a fixed seed; `STRAJNET_TEST_SEED=N` draws fresh ones. Also:
//! every op has a case and a test, and the flow-warp kernel matches a CPU
//! loop and the metrics' own warp.
//! (naga validation of every shader in both precisions is a unit test of `gpu::kernels`.)

use strajnet::model::OpKind;
use strajnet::tensors::Array;
use strajnet::testing::ops::{cases, ops_without_a_case, OpDevice, DEFAULT_SEED};
use strajnet::Precision;

fn seed() -> u64 {
    match std::env::var("STRAJNET_TEST_SEED").ok().and_then(|s| s.parse().ok()) {
        Some(s) => {
            println!("seed {s} (from STRAJNET_TEST_SEED)");
            s
        }
        None => DEFAULT_SEED,
    }
}

fn devices() -> Vec<OpDevice> {
    OpDevice::all().unwrap_or_else(|e| {
        panic!(
            "no usable GPU adapter for the GPU kernel tests: {e}\n\
             Install Mesa's Vulkan driver (apt-get install mesa-vulkan-drivers) and run with WGPU_BACKEND=vulkan."
        )
    })
}

/// Run every case of `family` on every device and variant; fail with all the failures.
fn run_family(family: &str) {
    let seed = seed();
    let cases: Vec<_> = cases().into_iter().filter(|c| c.family() == family).collect();
    assert!(!cases.is_empty(), "no case for family `{family}`");
    let mut failures = vec![];
    for dev in devices() {
        println!("device: {}", dev.describe());
        let variants = dev.variants();
        let unchecked: Vec<_> = variants.iter().copied().filter(|v| !v.shader_checks).collect();
        let (first, last) = (unchecked[0], *unchecked.last().unwrap());
        for &v in &variants {
            // Parts of the model are large: they run in three variants only, all without shader
            // checks (the register-only GEMM with workgroup reductions, the tiled GEMM with the
            // adapter's reductions, f16).
            let model_variant = !v.shader_checks
                && (v == first
                    || v == last
                    || (v.precision == Precision::F32 && !v.direct_gemm && v.subgroups == last.subgroups));
            for case in &cases {
                if case.is_model_part() && !model_variant {
                    continue;
                }
                let r = dev.check(case, v, seed).unwrap_or_else(|e| panic!("{} [{v}]: {e}", case.name()));
                println!("  {:<46} [{v}] {r}", case.name());
                if !r.passed {
                    failures.push(format!("{} [{v}] on {}: {r}", case.name(), dev.describe()));
                }
            }
        }
    }
    assert!(failures.is_empty(), "GPU differs from the CPU path (seed {seed}):\n{}", failures.join("\n"));
}

macro_rules! family_tests {
    ($($name:ident => $family:literal),* $(,)?) => {
        $(#[test] fn $name() { run_family($family); })*
        const FAMILIES: &[&str] = &[$($family),*];
    };
}

family_tests! {
    dense => "dense",
    layer_norm => "layer_norm",
    add => "add",
    patchify => "patchify",
    window => "window",
    merge_gather => "merge_gather",
    repeat => "repeat",
    slice => "slice",
    concat => "concat",
    step_mask => "step_mask",
    any_valid => "any_valid",
    mask_rows => "mask_rows",
    max_pool => "max_pool",
    add_ref_grid => "add_ref_grid",
    logits => "logits",
    group_project => "group_project",
    window_attention => "window_attention",
    attention => "attention",
    grouped_conv3x3 => "grouped_conv3x3",
    deform_attention => "deform_attention",
    up_conv3x3 => "up_conv3x3",
    conv3x3 => "conv3x3",
    time_conv => "time_conv",
    fused_model_parts => "fused",
}

/// Every op has a case and a test here (`Reshape` dispatches nothing), and every case's family
/// has a test.
#[test]
fn every_op_has_a_case_and_a_test() {
    assert_eq!(ops_without_a_case(), Vec::<&str>::new(), "ops with no case in `testing::ops::cases`");
    for k in OpKind::ALL.iter().filter(|k| **k != OpKind::Reshape) {
        assert!(FAMILIES.contains(&k.name()), "op `{}` has no test in `family_tests!`", k.name());
    }
    for c in &cases() {
        assert!(FAMILIES.contains(&c.family()), "case `{}`: family `{}` has no test", c.name(), c.family());
    }
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self, shape: &[usize], scale: f32) -> Array {
        let n = shape.iter().product();
        Array::new(shape, (0..n).map(|_| ((self.next() * 2.0 - 1.0) as f32) * scale).collect())
    }
}

/// The sampler of MODEL.md section 1 as a plain loop (direct weights, not TF's lerps).
fn bilinear_ref(img: &[f32], h: usize, w: usize, c: usize, ch: usize, x: f32, y: f32) -> f32 {
    let (x0, y0) = (x.floor(), y.floor());
    let mut v = 0.0;
    for (yy, wy) in [(y0, 1.0 - (y - y0)), (y0 + 1.0, y - y0)] {
        for (xx, wx) in [(x0, 1.0 - (x - x0)), (x0 + 1.0, x - x0)] {
            if yy >= 0.0 && xx >= 0.0 && (yy as usize) < h && (xx as usize) < w {
                v += wy * wx * img[((yy as usize) * w + xx as usize) * c + ch];
            }
        }
    }
    v
}

#[test]
fn flow_warp_matches_cpu_loop() {
    let mut r = Rng(seed() | 1);
    for dev in devices() {
        let (l, h, w, c) = (3, 13, 17, 2);
        let origin = r.normal(&[l, h, w, c], 1.0);
        let flow = r.normal(&[l, h, w, 2], 6.0); // many samples leave the grid
        let got = dev.flow_warp(&origin, &flow).unwrap();
        let mut want = vec![0.0; origin.len()];
        for li in 0..l {
            for rr in 0..h {
                for cc in 0..w {
                    let p = (li * h + rr) * w + cc;
                    let (x, y) = (cc as f32 + flow.data[2 * p], rr as f32 + flow.data[2 * p + 1]);
                    for ch in 0..c {
                        want[p * c + ch] = bilinear_ref(&origin.data[li * h * w * c..(li + 1) * h * w * c], h, w, c, ch, x, y);
                    }
                }
            }
        }
        let (rel, mx, _) = strajnet::testing::error_stats(&got.data, &want);
        println!("{}: flow warp rel L2 {rel:.2e} max abs {mx:.2e}", dev.describe());
        assert!(rel < 1e-5 && mx < 1e-5);
        // Zero flow is the identity.
        assert_eq!(dev.flow_warp(&origin, &Array::zeros(&[l, h, w, 2])).unwrap().data, origin.data);
        // The occupancy-flow metrics' own warp (one channel per image) gives the same values.
        let (h, w) = (37, 29);
        let occ = Array::new(&[1, h, w, 1], (0..h * w).map(|_| (r.next() < 0.3) as u8 as f32).collect());
        let flow = r.normal(&[1, h, w, 2], 5.0);
        let got = dev.flow_warp(&occ, &flow).unwrap();
        let want = strajnet::metrics::warp::flow_warp(&occ.data, &flow.data, h, w);
        let (rel, mx, _) = strajnet::testing::error_stats(&got.data, &want);
        println!("flow warp vs metrics::warp::flow_warp: rel L2 {rel:.2e} max abs {mx:.2e}");
        assert!(rel < 1e-5 && mx < 1e-5);
    }
}
