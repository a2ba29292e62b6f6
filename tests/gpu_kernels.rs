//! Every GPU kernel family against the CPU primitive (`strajnet::testing::cpu_eval_op`) on random inputs
//! with a fresh seed per run (printed; set `GPU_TEST_SEED` to replay), odd sizes, batch > 1,
//! all-masked attention rows, FG-MSA offsets that leave the grid, and split (chunked) dispatches.
//! Also: every shader file validates with naga, and the flow-warp kernel matches a CPU loop.

use strajnet::gpu::kernels::Family;
use strajnet::gpu::ops::GpuOps;
use strajnet::gpu::plan::PlanLimits;
use strajnet::model::{Act, Op};
use strajnet::tensors::Array;
use strajnet::testing::cpu_eval_op;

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
    fn mask(&mut self, shape: &[usize], p_one: f64) -> Array {
        let n = shape.iter().product();
        Array::new(shape, (0..n).map(|_| (self.next() < p_one) as u8 as f32).collect())
    }
}

fn seed() -> u64 {
    let s = std::env::var("GPU_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64 | 1);
    println!("seed {s} (replay with GPU_TEST_SEED={s})");
    s
}

fn gpu() -> GpuOps {
    GpuOps::new().unwrap_or_else(|e| {
        panic!(
            "no usable GPU adapter for the GPU kernel tests: {e}\n\
             Install Mesa's Vulkan driver (apt-get install mesa-vulkan-drivers) and run with WGPU_BACKEND=vulkan."
        )
    })
}

fn rel_l2(got: &Array, want: &Array) -> (f64, f64) {
    assert_eq!(got.shape, want.shape);
    let (mut num, mut den, mut mx) = (0f64, 0f64, 0f64);
    for (&g, &w) in got.data.iter().zip(&want.data) {
        assert!(g.is_finite(), "non-finite GPU value");
        let d = g as f64 - w as f64;
        num += d * d;
        den += (w as f64) * (w as f64);
        mx = mx.max(d.abs());
    }
    ((num / den.max(1e-30)).sqrt(), mx)
}

/// Compare the GPU kernel with the CPU primitive for one op.
fn check(g: &mut GpuOps, name: &str, op: Op, inputs: &[&Array], out_shape: &[usize]) {
    check_limits(g, name, op, inputs, out_shape, None)
}

fn check_limits(g: &mut GpuOps, name: &str, op: Op, inputs: &[&Array], out_shape: &[usize], limits: Option<PlanLimits>) {
    let want = cpu_eval_op(&op, inputs, out_shape).unwrap_or_else(|e| panic!("{name}: CPU: {e}"));
    let got = match limits {
        Some(l) => g.eval_op_with_limits(&op, inputs, out_shape, l),
        None => g.eval_op(&op, inputs, out_shape),
    }
    .unwrap_or_else(|e| panic!("{name}: {e}"));
    let (rel, mx) = rel_l2(&got, &want);
    println!("{name:<40} rel L2 {rel:.2e}  max abs {mx:.2e}");
    assert!(rel < 2e-6 && mx < 1e-4, "{name}: GPU differs from the CPU primitive: rel L2 {rel:.3e}, max abs {mx:.3e}");
}

#[test]
fn shaders_validate_with_naga() {
    for f in Family::ALL {
        let src = f.source();
        let module = naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| panic!("{}: {}", f.file(), e.emit_to_string(&src)));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{}: {}", f.file(), e.emit_to_string(&src)));
    }
    // Every kernel's entry point exists in its family's file.
    for k in strajnet::gpu::kernels::Kernel::ALL {
        let module = naga::front::wgsl::parse_str(&k.family().source()).unwrap();
        assert!(module.entry_points.iter().any(|e| e.name == k.entry()), "{:?}: no entry point `{}`", k, k.entry());
    }
}

#[test]
fn dense_and_layer_norm() {
    for direct in [false, true] {
        dense_and_layer_norm_with(direct);
    }
}

fn dense_and_layer_norm_with(direct: bool) {
    let mut r = Rng(seed());
    let mut g = gpu();
    g.direct_gemm = direct;
    println!("GEMM variant: {}", if direct { "gemm_direct" } else { "gemm (tiled)" });
    let x = r.normal(&[3, 5, 7], 1.0);
    let w = r.normal(&[7, 9], 0.5);
    let b = r.normal(&[9], 0.5);
    let res = r.normal(&[3, 5, 9], 1.0);
    check(
        &mut g,
        "dense gelu bias residual",
        Op::Dense { act: Act::Gelu, bias: true, residual: true },
        &[&x, &w, &b, &res],
        &[3, 5, 9],
    );
    check(&mut g, "dense elu no bias", Op::Dense { act: Act::Elu, bias: false, residual: false }, &[&x, &w], &[3, 5, 9]);
    check(&mut g, "dense tanh*8 bias", Op::Dense { act: Act::Tanh(8.0), bias: true, residual: false }, &[&x, &w, &b], &[3, 5, 9]);
    // Several tiles in both directions and a long K.
    let x = r.normal(&[2, 67, 131], 1.0);
    let w = r.normal(&[131, 77], 0.2);
    let b = r.normal(&[77], 0.5);
    check(&mut g, "dense 134x131x77", Op::Dense { act: Act::None, bias: true, residual: false }, &[&x, &w, &b], &[2, 67, 77]);
    // Channels multiples of 4: the vec4-load variant on GPUs.
    let x = r.normal(&[3, 45, 132], 1.0);
    let w = r.normal(&[132, 76], 0.2);
    let (b, res) = (r.normal(&[76], 0.5), r.normal(&[3, 45, 76], 1.0));
    check(
        &mut g,
        "dense 135x132x76 residual",
        Op::Dense { act: Act::Elu, bias: true, residual: true },
        &[&x, &w, &b, &res],
        &[3, 45, 76],
    );
    let x = r.normal(&[5, 13], 2.0);
    let (ga, be) = (r.normal(&[13], 1.0), r.normal(&[13], 1.0));
    check(&mut g, "layer_norm eps 1e-3 gelu", Op::LayerNorm { eps: 1e-3, act: Act::Gelu }, &[&x, &ga, &be], &[5, 13]);
    let x = r.normal(&[2, 9, 96], 3.0);
    let (ga, be) = (r.normal(&[96], 1.0), r.normal(&[96], 1.0));
    check(&mut g, "layer_norm eps 1e-5", Op::LayerNorm { eps: 1e-5, act: Act::None }, &[&x, &ga, &be], &[2, 9, 96]);
}

#[test]
fn elementwise_family() {
    let mut r = Rng(seed());
    let mut g = gpu();
    let a = r.normal(&[2, 3, 4], 1.0);
    check(&mut g, "add", Op::Add { broadcast: None }, &[&a, &r.normal(&[2, 3, 4], 1.0)], &[2, 3, 4]);
    check(&mut g, "add broadcast 0", Op::Add { broadcast: Some(0) }, &[&a, &r.normal(&[3, 4], 1.0)], &[2, 3, 4]);
    check(&mut g, "add broadcast 1", Op::Add { broadcast: Some(1) }, &[&a, &r.normal(&[2, 4], 1.0)], &[2, 3, 4]);
    let x = r.normal(&[2, 8, 12, 3], 1.0);
    check(&mut g, "patchify 4", Op::Patchify { p: 4 }, &[&x], &[2, 2, 3, 48]);
    let x = r.normal(&[2, 6, 7, 3], 1.0);
    check(&mut g, "window crop", Op::Window { top: 1, left: 2, h: 3, w: 4 }, &[&x], &[2, 3, 4, 3]);
    check(&mut g, "window pad", Op::Window { top: -2, left: -1, h: 9, w: 10 }, &[&x], &[2, 9, 10, 3]);
    let x = r.normal(&[2, 6, 6, 5], 1.0);
    check(&mut g, "merge gather", Op::MergeGather, &[&x], &[2, 3, 3, 20]);
    let x = r.normal(&[2, 4, 5], 1.0);
    check(&mut g, "repeat 3", Op::Repeat { n: 3 }, &[&x], &[2, 3, 4, 5]);
    let x = r.normal(&[2, 7, 4], 1.0);
    check(&mut g, "slice axis 1", Op::Slice { axis: 1, start: 2, len: 3 }, &[&x], &[2, 3, 4]);
    check(&mut g, "slice axis 2", Op::Slice { axis: 2, start: 1, len: 2 }, &[&x], &[2, 7, 2]);
    let y = r.normal(&[2, 5, 4], 1.0);
    check(&mut g, "concat axis 1", Op::Concat { axis: 1 }, &[&x, &y], &[2, 12, 4]);
    let z = r.normal(&[2, 7, 3], 1.0);
    check(&mut g, "concat axis 2", Op::Concat { axis: 2 }, &[&x, &z], &[2, 7, 7]);
    let mut f = r.normal(&[2, 5, 11, 8], 1.0);
    for (i, v) in f.data.iter_mut().enumerate() {
        if (i / 8) % 3 == 0 || i / (11 * 8) == 4 {
            *v = 0.0; // invalid steps, and one actor with no valid step at all
        }
    }
    check(&mut g, "step mask", Op::StepMask, &[&f], &[2, 5, 11]);
    let m = cpu_eval_op(&Op::StepMask, &[&f], &[2, 5, 11]).unwrap();
    check(&mut g, "any valid", Op::AnyValid, &[&m], &[2, 5]);
    let x = r.normal(&[2, 5, 7], 1.0);
    check(&mut g, "mask rows", Op::MaskRows, &[&x, &r.mask(&[2, 5], 0.5)], &[2, 5, 7]);
    let x = r.normal(&[2, 3, 11, 5], 1.0);
    check(&mut g, "max pool axis 2", Op::MaxPool { axis: 2 }, &[&x], &[2, 3, 5]);
    let x = r.normal(&[2, 3, 4, 5, 2], 3.0);
    check(&mut g, "add ref grid", Op::AddRefGrid, &[&x], &[2, 3, 4, 5, 2]);
    let (o, fl) = (r.normal(&[2, 8, 3, 5, 2], 1.0), r.normal(&[2, 8, 3, 5, 2], 1.0));
    check(&mut g, "logits", Op::Logits, &[&o, &fl], &[2, 3, 5, 32]);
    let x = r.normal(&[2, 4, 5, 12], 1.0);
    check(
        &mut g,
        "group project tanh*8",
        Op::GroupProject { groups: 3, act: Act::Tanh(8.0) },
        &[&x, &r.normal(&[4, 2], 1.0)],
        &[2, 3, 4, 5, 2],
    );
}

#[test]
fn attention_family() {
    let mut r = Rng(seed());
    let mut g = gpu();
    // Swin windows, both shifts, batch 2, 3 heads of 16 channels.
    let qkv = r.normal(&[2, 16, 16, 144], 1.0);
    let rpe = r.normal(&[225, 3], 1.0);
    for shift in [0, 4] {
        check(
            &mut g,
            &format!("window attention shift {shift}"),
            Op::WindowAttention { heads: 3, window: 8, shift },
            &[&qkv, &rpe],
            &[2, 16, 16, 48],
        );
    }
    // Masked MHA: some groups with every key masked, some queries masked (uniform rows).
    let (q, k, v) = (r.normal(&[3, 4, 10], 1.0), r.normal(&[3, 6, 10], 1.0), r.normal(&[3, 6, 10], 1.0));
    let mut km = r.mask(&[3, 6], 0.6);
    km.data[6..12].fill(0.0); // group 1: no valid key
    let mut qm = r.mask(&[3, 4], 0.6);
    qm.data[0] = 0.0;
    let op = Op::Attention { heads: 2, head_dim: 5, query_mask: true };
    check(&mut g, "attention query+key masks", op, &[&q, &k, &v, &qm, &km], &[3, 4, 10]);
    let op = Op::Attention { heads: 2, head_dim: 5, query_mask: false };
    check(&mut g, "attention key mask only", op.clone(), &[&q, &k, &v, &km], &[3, 4, 10]);
    // The masked rows are uniform averages of all values, exactly as the -1e10 rule implies.
    let got = g.eval_op(&op, &[&q, &k, &v, &km], &[3, 4, 10]).unwrap();
    for n in 0..4 {
        for c in 0..10 {
            let mean: f32 = (0..6).map(|m| v.data[(6 + m) * 10 + c]).sum::<f32>() / 6.0;
            let x = got.data[(4 + n) * 10 + c];
            assert!((x - mean).abs() < 1e-5, "all-masked row {n}: {x} vs uniform mean {mean}");
        }
    }
    // 64 keys (the most the kernel takes), 3 heads of 42 (cross-attention's shape).
    let (q, k, v) = (r.normal(&[2, 9, 126], 1.0), r.normal(&[2, 64, 126], 1.0), r.normal(&[2, 64, 126], 1.0));
    let km = r.mask(&[2, 64], 0.3);
    check(
        &mut g,
        "attention 64 keys",
        Op::Attention { heads: 3, head_dim: 42, query_mask: false },
        &[&q, &k, &v, &km],
        &[2, 9, 126],
    );
}

#[test]
fn deform_attention_family() {
    let mut r = Rng(seed());
    let mut g = gpu();
    // Grouped conv, group projection, reference grid, then FG-MSA attention with offsets that
    // reach well outside the table (|off| up to 20).
    let x = r.normal(&[2, 5, 7, 8], 1.0);
    check(
        &mut g,
        "grouped conv3x3 g=4",
        Op::GroupedConv3x3 { groups: 4 },
        &[&x, &r.normal(&[18, 12], 0.5), &r.normal(&[12], 0.5)],
        &[2, 5, 7, 12],
    );
    let (q, k, v) = (r.normal(&[2, 5, 6, 14], 1.0), r.normal(&[2, 5, 6, 14], 1.0), r.normal(&[2, 5, 6, 14], 1.0));
    let off = r.normal(&[2, 2, 5, 6, 2], 20.0);
    let pos = cpu_eval_op(&Op::AddRefGrid, &[&off], &[2, 2, 5, 6, 2]).unwrap();
    let rpe = r.normal(&[961, 2], 1.0);
    check(
        &mut g,
        "deform attention, offsets off the grid",
        Op::DeformAttention { heads: 2 },
        &[&q, &k, &v, &pos, &rpe],
        &[2, 5, 6, 14],
    );
    // The paper's shape: 16x16 tokens, 8 heads of 48, |off| < 8.
    let (q, k, v) = (r.normal(&[1, 16, 16, 384], 1.0), r.normal(&[1, 16, 16, 384], 1.0), r.normal(&[1, 16, 16, 384], 1.0));
    let off = r.normal(&[1, 8, 16, 16, 2], 8.0);
    let pos = cpu_eval_op(&Op::AddRefGrid, &[&off], &[1, 8, 16, 16, 2]).unwrap();
    let rpe = r.normal(&[961, 8], 1.0);
    check(&mut g, "deform attention 16x16x384", Op::DeformAttention { heads: 8 }, &[&q, &k, &v, &pos, &rpe], &[1, 16, 16, 384]);
}

#[test]
fn conv_family() {
    for direct in [false, true] {
        conv_family_with(direct);
    }
}

fn conv_family_with(direct: bool) {
    let mut r = Rng(seed());
    let mut g = gpu();
    g.direct_gemm = direct;
    println!("GEMM variant: {}", if direct { "gemm_direct" } else { "gemm (tiled)" });
    let x = r.normal(&[3, 5, 7, 6], 1.0);
    let ph = r.normal(&[2, 2, 2, 2, 6, 70], 0.3);
    let b = r.normal(&[70], 0.3);
    check(&mut g, "up conv3x3 elu (6 -> 70)", Op::UpConv3x3 { act: Act::Elu }, &[&x, &ph, &b], &[3, 10, 14, 70]);
    let x = r.normal(&[3, 5, 6, 7], 1.0);
    check(
        &mut g,
        "conv3x3 (7 -> 2)",
        Op::Conv3x3 { act: Act::None },
        &[&x, &r.normal(&[63, 2], 0.3), &r.normal(&[2], 0.3)],
        &[3, 5, 6, 2],
    );
    check(
        &mut g,
        "conv3x3 elu (7 -> 5)",
        Op::Conv3x3 { act: Act::Elu },
        &[&x, &r.normal(&[63, 5], 0.3), &r.normal(&[5], 0.3)],
        &[3, 5, 6, 5],
    );
    let x = r.normal(&[3, 5, 7, 12], 1.0);
    let ph = r.normal(&[2, 2, 2, 2, 12, 68], 0.3);
    let b = r.normal(&[68], 0.3);
    check(&mut g, "up conv3x3 elu (12 -> 68)", Op::UpConv3x3 { act: Act::Elu }, &[&x, &ph, &b], &[3, 10, 14, 68]);
    let x = r.normal(&[2, 5, 6, 12], 1.0);
    let taps = r.normal(&[8, 12, 20], 0.3);
    let res = r.normal(&[2, 8, 5, 6, 20], 1.0);
    check(
        &mut g,
        "time conv elu + residual (12 -> 20)",
        Op::TimeConv { act: Act::Elu, residual: true },
        &[&x, &taps, &r.normal(&[20], 0.3), &res],
        &[2, 8, 5, 6, 20],
    );
    let x = r.normal(&[2, 5, 6, 7], 1.0);
    let taps = r.normal(&[8, 7, 9], 0.3);
    let res = r.normal(&[2, 8, 5, 6, 9], 1.0);
    check(
        &mut g,
        "time conv elu + residual",
        Op::TimeConv { act: Act::Elu, residual: true },
        &[&x, &taps, &r.normal(&[9], 0.3), &res],
        &[2, 8, 5, 6, 9],
    );

    // A decoder-sized up-conv, timed (not asserted) to show the kernel's speed on this adapter.
    let x = r.normal(&[1, 64, 64, 96], 1.0);
    let ph = r.normal(&[2, 2, 2, 2, 96, 48], 0.1);
    let b = r.normal(&[48], 0.1);
    let op = Op::UpConv3x3 { act: Act::Elu };
    g.eval_op(&op, &[&x, &ph, &b], &[1, 128, 128, 48]).unwrap(); // warm-up
    let t = std::time::Instant::now();
    let got = g.eval_op(&op, &[&x, &ph, &b], &[1, 128, 128, 48]).unwrap();
    let secs = t.elapsed().as_secs_f64();
    let want = cpu_eval_op(&op, &[&x, &ph, &b], &[1, 128, 128, 48]).unwrap();
    let (rel, _) = rel_l2(&got, &want);
    let gflop = 2.0 * 128.0 * 128.0 * 48.0 * 4.0 * 96.0 / 1e9;
    println!(
        "up conv 64x64x96 -> 128x128x48: {gflop:.2} GFLOP in {secs:.2} s incl. upload ({:.2} GFLOP/s), rel L2 {rel:.2e}",
        gflop / secs
    );
    assert!(rel < 2e-6);
}

#[test]
fn split_dispatches_match_whole_ones() {
    // A binding limit far below the tensors forces per-item chunks with aligned offsets.
    for direct in [false, true] {
        split_with(direct);
    }
}

fn split_with(direct: bool) {
    let mut r = Rng(seed());
    let mut g = gpu();
    g.direct_gemm = direct;
    let align = g.ctx().limits.min_storage_buffer_offset_alignment as u64;
    let small = PlanLimits { max_binding: 64 * 1024, offset_align: align, direct_gemm: g.direct_gemm };
    let x = r.normal(&[6, 8, 8, 16], 1.0);
    let ph = r.normal(&[2, 2, 2, 2, 16, 32], 0.3);
    let b = r.normal(&[32], 0.3);
    let op = Op::UpConv3x3 { act: Act::Elu };
    let n = GpuOps::dispatches_for(&op, &[&x, &ph, &b], &[6, 16, 16, 32], small).unwrap();
    assert!(n > 1, "expected the up-conv to be split, got {n} dispatch");
    check_limits(&mut g, &format!("up conv split in {n}"), op.clone(), &[&x, &ph, &b], &[6, 16, 16, 32], Some(small));
    let x = r.normal(&[6, 16, 16, 16], 1.0);
    let op = Op::Conv3x3 { act: Act::None };
    let (w, b2) = (r.normal(&[144, 2], 0.3), r.normal(&[2], 0.3));
    let n = GpuOps::dispatches_for(&op, &[&x, &w, &b2], &[6, 16, 16, 2], small).unwrap();
    assert!(n > 1);
    check_limits(&mut g, &format!("conv3x3 split in {n}"), op, &[&x, &w, &b2], &[6, 16, 16, 2], Some(small));
    let x = r.normal(&[3, 8, 8, 16], 1.0);
    let taps = r.normal(&[8, 16, 16], 0.3);
    let res = r.normal(&[3, 8, 8, 8, 16], 1.0);
    let op = Op::TimeConv { act: Act::Elu, residual: true };
    let bb = r.normal(&[16], 0.3);
    let n = GpuOps::dispatches_for(&op, &[&x, &taps, &bb, &res], &[3, 8, 8, 8, 16], small).unwrap();
    assert!(n > 1);
    check_limits(&mut g, &format!("time conv split in {n}"), op, &[&x, &taps, &bb, &res], &[3, 8, 8, 8, 16], Some(small));
    let x = r.normal(&[1024, 48], 1.0);
    let (w, b3, res) = (r.normal(&[48, 40], 0.3), r.normal(&[40], 0.3), r.normal(&[1024, 40], 1.0));
    let op = Op::Dense { act: Act::Gelu, bias: true, residual: true };
    let n = GpuOps::dispatches_for(&op, &[&x, &w, &b3, &res], &[1024, 40], small).unwrap();
    assert!(n > 1);
    check_limits(&mut g, &format!("dense split in {n}"), op, &[&x, &w, &b3, &res], &[1024, 40], Some(small));
    // A tensor that cannot be split below the limit is a clear error naming the step.
    let x = r.normal(&[1, 128, 128, 8], 1.0);
    let err = g.eval_op_with_limits(&Op::MergeGather, &[&x], &[1, 64, 64, 32], small).unwrap_err().to_string();
    assert!(err.contains("merge_gather") && err.contains("max_storage_buffer_binding_size"), "{err}");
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
    let mut r = Rng(seed());
    let mut g = gpu();
    let (l, h, w, c) = (3, 13, 17, 2);
    let origin = r.normal(&[l, h, w, c], 1.0);
    let flow = r.normal(&[l, h, w, 2], 6.0); // many samples leave the grid
    let got = g.flow_warp(&origin, &flow).unwrap();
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
    let (rel, mx) = rel_l2(&got, &Array::new(&origin.shape, want));
    println!("flow warp rel L2 {rel:.2e} max abs {mx:.2e}");
    assert!(rel < 1e-5 && mx < 1e-5);
    // Zero flow is the identity.
    let zero = Array::zeros(&[l, h, w, 2]);
    assert_eq!(g.flow_warp(&origin, &zero).unwrap().data, origin.data);
    // The occupancy-flow metrics' own warp (one channel per image) gives the same values.
    let (h, w) = (37, 29);
    let occ = r.mask(&[1, h, w, 1], 0.3);
    let flow = r.normal(&[1, h, w, 2], 5.0);
    let got = g.flow_warp(&occ, &flow).unwrap();
    let want = strajnet::metrics::warp::flow_warp(&occ.data, &flow.data, h, w);
    let (rel, mx) = rel_l2(&got, &Array::new(&[1, h, w, 1], want));
    println!("flow warp vs metrics::warp::flow_warp: rel L2 {rel:.2e} max abs {mx:.2e}");
    assert!(rel < 1e-5 && mx < 1e-5);
}
