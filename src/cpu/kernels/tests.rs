//! The own kernels of every set this CPU runs against plain scalar references (in f64) on random
//! inputs from fixed seeds and awkward sizes: ragged rows, columns and segments, outputs of 1 to
//! 288 columns (every ragged panel of every tile shape), tiny and empty products.

use super::*;
use crate::cpu::matmul::{matmul, Dims, Mat, MatMut};

/// The own sets this CPU runs (none on a CPU without AVX2).
fn own_sets() -> Vec<Own> {
    KernelSet::supported().into_iter().filter_map(KernelSet::own).collect()
}

fn rnd(seed: &mut u64) -> f32 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
}

fn rnds(seed: &mut u64, n: usize) -> Vec<f32> {
    (0..n).map(|_| rnd(seed)).collect()
}

/// The values the ELU tests run through: both sides of 0, the exp clamp, huge negatives,
/// infinities and NaN.
fn elu_inputs() -> Vec<f32> {
    let specials = [-1e10, -87.31, -87.3, 0.0, -0.0, 1e-30, 88.0, 100.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN];
    (0..4000).map(|i| (i as f32 - 2000.0) * 0.0517).chain(specials).collect()
}

/// The fused ELU is bitwise the scalar one, on every set.
#[test]
#[cfg(target_arch = "x86_64")]
fn fused_elu_is_the_scalar_elu() {
    let xs = elu_inputs();
    let check = |got: &[f32], x: &[f32], set: &str| {
        for (g, &x) in got.iter().zip(x) {
            let want = crate::cpu::act::elu(x);
            assert!(g.to_bits() == want.to_bits() || (g.is_nan() && want.is_nan()), "{set}: elu({x}) {g} vs {want}");
        }
    };
    let mut ran = 0;
    if avx512::detected() {
        for chunk in xs.chunks(16) {
            let mut v = [0f32; 16];
            v[..chunk.len()].copy_from_slice(chunk);
            // SAFETY: AVX-512 F is present.
            check(&unsafe { avx512::elu16(&v) }, &v, "avx512");
        }
        ran += 1;
    }
    if avx2::detected() {
        for chunk in xs.chunks(8) {
            let mut v = [0f32; 8];
            v[..chunk.len()].copy_from_slice(chunk);
            // SAFETY: AVX2 and FMA are present.
            check(&unsafe { avx2::elu8(&v) }, &v, "avx2");
        }
        ran += 1;
    }
    assert_eq!(ran, own_sets().len());
}

/// The attention softmax against the definition in f64: row lengths below, at and above one
/// vector and not a multiple of one, with and without the bias and the mask (-100 or 0, as the
/// shifted windows add), a row of -1e10 additions (uniform, as a fully masked query) and a NaN
/// (its row all NaN, the other rows untouched by it).
#[test]
fn softmax_rows_match_the_definition() {
    for own in own_sets() {
        let mut seed = 41u64;
        for n in [1, 3, 8, 13, 16, 17, 42, 64, 70] {
            let rows = 5;
            let logits: Vec<f32> = rnds(&mut seed, rows * n).iter().map(|v| v * 20.0).collect();
            let bias = rnds(&mut seed, rows * n);
            let mask: Vec<f32> = (0..rows * n).map(|e| if (e * 7) % 5 == 0 { -100.0 } else { 0.0 }).collect();
            for (b, m) in [(None, None), (Some(&bias[..]), None), (Some(&bias[..]), Some(&mask[..]))] {
                let mut got = logits.clone();
                got[n..2 * n].iter_mut().for_each(|v| *v += -1e10);
                let input = got.clone();
                own.softmax_rows(&mut got, n, b, m);
                for r in 0..rows {
                    let at = |j: usize| {
                        let e = r * n + j;
                        let v = input[e] + b.map_or(0.0, |b| b[e]);
                        (v + m.map_or(0.0, |m| m[e])) as f64
                    };
                    let mx = (0..n).map(at).fold(f64::NEG_INFINITY, f64::max);
                    let sum: f64 = (0..n).map(|j| (at(j) - mx).exp()).sum();
                    for j in 0..n {
                        let (g, w) = (got[r * n + j] as f64, (at(j) - mx).exp() / sum);
                        assert!((g - w).abs() < 1e-6, "{own:?} n {n} row {r} key {j}: {g} vs {w}");
                    }
                }
            }
            let mut got = logits.clone();
            got[2 * n + n / 2] = f32::NAN;
            own.softmax_rows(&mut got, n, None, None);
            assert!(got[2 * n..3 * n].iter().all(|v| v.is_nan()), "{own:?} n {n}: a NaN logit makes its row NaN");
            assert!(got[..2 * n].iter().chain(&got[3 * n..]).all(|v| v.is_finite()), "{own:?} n {n}: other rows");
        }
    }
}

/// Rows gathered at arbitrary offsets, written in reverse order, with the fused ELU and residual.
#[test]
fn gathered_rows_with_elu_and_residual() {
    for own in own_sets() {
        let mut seed = 5u64;
        for (m, n, k) in [(11, 37, 9), (13, 48, 5), (3, 8, 1), (9, 17, 12)] {
            let a = rnds(&mut seed, 400);
            let b = rnds(&mut seed, k * n);
            let bias = rnds(&mut seed, n);
            let res = rnds(&mut seed, m * 2 * n);
            let arow = |i: usize| (i * 37) % 300;
            let crow = |i: usize| (m - 1 - i) * 2 * n;
            let mut c = vec![0f32; m * 2 * n];
            let epi = Epilogue { bias: Some(&bias), elu: true, residual: Some(&res) };
            let segs = [Seg { a: 3, b: 0, k }];
            own.gemm(Lhs { data: &a, rows: m, row: arow, segs: &segs }, Rhs { data: &b, ld: n, n }, epi, &mut c, crow);
            for i in 0..m {
                for j in 0..n {
                    let s: f64 = (0..k).map(|t| a[arow(i) + 3 + t] as f64 * b[t * n + j] as f64).sum::<f64>() + bias[j] as f64;
                    let want = crate::cpu::act::elu(s as f32) + res[crow(i) + j];
                    assert!((c[crow(i) + j] - want).abs() < 1e-5, "{own:?} {m}x{n}x{k}: ({i},{j})");
                }
            }
        }
    }
}

/// The plain product of segments in f64, plus the bias.
fn naive(a: &[f32], lda: usize, segs: &[Seg], b: &[f32], (m, n): (usize, usize), bias: &[f32]) -> Vec<f32> {
    (0..m * n)
        .map(|e| {
            let (i, j) = (e / n, e % n);
            let mut s = 0.0f64;
            for sg in segs {
                for t in 0..sg.k {
                    s += a[i * lda + sg.a as usize + t] as f64 * b[(sg.b + t) * n + j] as f64;
                }
            }
            (s + bias[j] as f64) as f32
        })
        .collect()
}

/// Random shapes with ragged rows, columns and segments against the naive product, with the
/// weights in place (odd row strides) and packed; nothing is written past column `n`.
#[test]
fn matches_naive_on_awkward_sizes() {
    let widths = [1, 2, 3, 5, 7, 8, 9, 15, 16, 17, 23, 24, 25, 31, 33, 40, 47, 48, 49, 63, 64, 65, 72, 100, 130, 288];
    for own in own_sets() {
        let mut seed = 11u64;
        for (wi, &n) in widths.iter().enumerate() {
            let (m, lda) = ([1, 2, 5, 6, 7, 9, 13, 17, 20][wi % 9], [7, 9, 33, 40, 19][wi % 5]);
            let segs = [Seg { a: 0, b: 0, k: 5 }, Seg { a: 11, b: 5, k: 3 }, Seg { a: 2, b: 8, k: 0 }, Seg { a: 4, b: 8, k: 6 }];
            let kt = 14;
            let a = rnds(&mut seed, (m - 1) * lda + 40);
            let bw = rnds(&mut seed, kt * n);
            let bias = rnds(&mut seed, n);
            let want = naive(&a, lda, &segs, &bw, (m, n), &bias);
            let packed = Packed::new(&bw, kt, n);
            let ldc = n + 3;
            for (b, ld) in [(&bw[..], n), (packed.data(), packed.ld)] {
                let mut c = vec![f32::NAN; m * ldc];
                let epi = Epilogue { bias: Some(&bias), ..Default::default() };
                own.gemm(strided(&a, &segs, m, (0, lda)), Rhs { data: b, ld, n }, epi, &mut c, |i| i * ldc);
                for i in 0..m {
                    for j in 0..n {
                        let (g, w) = (c[i * ldc + j], want[i * n + j]);
                        assert!((g - w).abs() < 1e-5, "{own:?} {m}x{n} (ld {ld}): ({i},{j}) {g} vs {w}");
                    }
                    assert!(c[i * ldc + n..(i + 1) * ldc].iter().all(|v| v.is_nan()), "{own:?} {m}x{n}: wrote past column n");
                }
            }
        }
    }
}

/// Long reductions (K up to 1536, as in the decoder) with every panel width of the model's
/// layers, including the B operand read right up to the end of its buffer.
#[test]
fn long_reductions_and_model_widths() {
    for own in own_sets() {
        let mut seed = 23u64;
        for (m, n, k) in [(14, 48, 384), (9, 96, 512), (7, 128, 768), (6, 192, 1536), (20, 288, 96), (3, 126, 42), (5, 42, 64)] {
            let a = rnds(&mut seed, m * k);
            let b = rnds(&mut seed, k * n);
            let bias = vec![0f32; n];
            let segs = [Seg { a: 0, b: 0, k }];
            let want = naive(&a, k, &segs, &b, (m, n), &bias);
            let mut c = vec![f32::NAN; m * n];
            own.gemm(strided(&a, &segs, m, (0, k)), Rhs { data: &b, ld: n, n }, Epilogue::default(), &mut c, |i| i * n);
            for (e, (g, w)) in c.iter().zip(&want).enumerate() {
                assert!((g - w).abs() < 1e-4, "{own:?} {m}x{n}x{k}: element {e}: {g} vs {w}");
            }
        }
    }
}

/// Empty products write nothing; every panel width is a whole number of vectors and covers `n`.
#[test]
fn empty_products_and_panels() {
    for own in own_sets() {
        let mut c = vec![1f32; 4];
        let segs = [Seg { a: 0, b: 0, k: 2 }];
        own.gemm(strided(&[1.0; 4], &segs, 0, (0, 2)), Rhs { data: &[1.0; 4], ld: 2, n: 2 }, Epilogue::default(), &mut c, |i| i);
        own.gemm(strided(&[1.0; 4], &segs, 2, (0, 2)), Rhs { data: &[1.0; 4], ld: 2, n: 0 }, Epilogue::default(), &mut c, |i| i);
        assert_eq!(c, [1.0; 4]);
        for n in 1..300 {
            let p = own.panel_width(n);
            assert!(p >= 8 && p.is_multiple_of(8) && (p >= n || p >= 16), "{own:?}: panel {p} for {n}");
        }
    }
}

/// A 3x3 `same` conv with `co` outputs, output row `r`, straight from the definition in f64.
fn naive_narrow_row(x: &[f32], (h, w, ci): (usize, usize, usize), r: usize, head: Narrow) -> Vec<f32> {
    let co = head.co;
    let mut out = vec![0f32; w * co];
    for c in 0..w {
        for o in 0..co {
            let mut s = head.bias[o] as f64;
            for i in 0..3 {
                for j in 0..3 {
                    let (rr, cc) = (r as isize + i as isize - 1, c as isize + j as isize - 1);
                    if rr < 0 || cc < 0 || rr >= h as isize || cc >= w as isize {
                        continue;
                    }
                    for e in 0..ci {
                        let xv = x[((rr as usize) * w + cc as usize) * ci + e] as f64;
                        s += xv * head.w[((i * 3 + j) * ci + e) * co + o] as f64;
                    }
                }
            }
            out[c * co + o] = s as f32;
        }
    }
    out
}

/// The narrow-conv kernel against the definition: every `co` it takes, channel counts below,
/// at and above one vector and not a multiple of one, 1-pixel and 1-row images, and widths
/// around the kernel's four-pixel blocks.
#[test]
fn narrow_conv_rows_match_the_definition() {
    for own in own_sets() {
        let mut seed = 31u64;
        for co in 1..=4 {
            for (h, w, ci) in [(1, 1, 3), (3, 5, 8), (2, 6, 16), (4, 9, 17), (3, 13, 48), (1, 7, 70), (5, 2, 1), (3, 10, 33)] {
                let x = rnds(&mut seed, h * w * ci);
                let wt = rnds(&mut seed, 9 * ci * co);
                let bias = rnds(&mut seed, co);
                let head = Narrow { w: &wt, bias: &bias, co };
                for r in 0..h {
                    let mut got = vec![f32::NAN; w * co];
                    own.conv3x3_narrow_row(&x, (h, w, ci), r, head, &mut got);
                    let want = naive_narrow_row(&x, (h, w, ci), r, head);
                    for (e, (g, wv)) in got.iter().zip(&want).enumerate() {
                        assert!((g - wv).abs() < 1e-5, "{own:?} co {co} {h}x{w}x{ci} row {r}: element {e}: {g} vs {wv}");
                    }
                }
            }
        }
    }
}

/// Asking for a set resolves to it where the CPU runs it and is an error naming it and the sets
/// the CPU does run where it does not; `auto` is the best supported set.
#[test]
fn resolving_a_kernel_set() {
    assert_eq!(KernelSet::resolve(CpuKernels::Auto).unwrap(), KernelSet::best());
    assert_eq!(KernelSet::supported().last(), Some(&KernelSet::Fallback));
    for set in KernelSet::ALL {
        match KernelSet::resolve(set.option()) {
            Ok(s) => assert!(s == set && set.detected()),
            Err(e) => {
                let m = e.to_string();
                assert!(!set.detected() && m.contains(set.name()) && m.contains("fallback"), "{m}");
            }
        }
        assert_eq!(set.own().is_some(), set.detected() && set != KernelSet::Fallback);
    }
}

/// CPU seconds of the calling thread (load-independent timing of single-threaded kernels).
fn thread_cpu_seconds() -> f64 {
    #[repr(C)]
    struct Timespec {
        sec: i64,
        nsec: i64,
    }
    extern "C" {
        fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
    }
    const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
    let mut ts = Timespec { sec: 0, nsec: 0 };
    // SAFETY: a plain libc call writing the struct it is given.
    let rc = unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0);
    ts.sec as f64 + ts.nsec as f64 * 1e-9
}

/// A product shape [`kernel_rates`] times.
struct RateShape {
    name: &'static str,
    /// (image width, Cin) for a conv row; (0, k) for a plain product
    conv: (usize, usize),
    m: usize,
    n: usize,
    calls: usize,
}

/// The model's product shapes: the Up2 convs as the conv kernel runs them (one image row of
/// interior pixels per call, two segments of `2*Cin`), dense layers in blocks of rows, TimeConv
/// tasks of 256 pixels, attention products.
const RATE_SHAPES: [RateShape; 15] = [
    RateShape { name: "up3 conv row 127x48 (2x192)", conv: (128, 96), m: 127, n: 48, calls: 256 },
    RateShape { name: "up2 conv row 63x96 (2x256)", conv: (64, 128), m: 63, n: 96, calls: 128 },
    RateShape { name: "up1 conv row 31x128 (2x384)", conv: (32, 192), m: 31, n: 128, calls: 64 },
    RateShape { name: "up0 conv row 15x192 (2x768)", conv: (16, 384), m: 15, n: 192, calls: 32 },
    RateShape { name: "skip1 TimeConv 256x128x96", conv: (0, 96), m: 256, n: 128, calls: 64 },
    RateShape { name: "skip0 TimeConv 256x192x192", conv: (0, 192), m: 256, n: 192, calls: 32 },
    RateShape { name: "s1 qkv 256x288x96", conv: (0, 96), m: 256, n: 288, calls: 32 },
    RateShape { name: "s1 proj 256x96x96", conv: (0, 96), m: 256, n: 96, calls: 64 },
    RateShape { name: "s1 fc1 256x384x96", conv: (0, 96), m: 256, n: 384, calls: 32 },
    RateShape { name: "s1 fc2 256x96x384", conv: (0, 384), m: 256, n: 96, calls: 32 },
    RateShape { name: "s2 fc1 256x768x192", conv: (0, 192), m: 256, n: 768, calls: 8 },
    RateShape { name: "s3 qkv 64x1152x384", conv: (0, 384), m: 64, n: 1152, calls: 8 },
    RateShape { name: "window q.kT 64x64x32", conv: (0, 32), m: 64, n: 64, calls: 512 },
    RateShape { name: "window a.v 64x32x64", conv: (0, 64), m: 64, n: 32, calls: 512 },
    RateShape { name: "cross a.v 64x42x64", conv: (0, 64), m: 64, n: 42, calls: 512 },
];

/// The least CPU time of five runs of `run`, in seconds.
fn best_of_five(mut run: impl FnMut()) -> f64 {
    (0..5)
        .map(|_| {
            let t = thread_cpu_seconds();
            run();
            thread_cpu_seconds() - t
        })
        .fold(f64::INFINITY, f64::min)
}

/// One row of the [`kernel_rates`] table: GFLOP per CPU-second of each own set (`-` where this
/// CPU lacks it) and of the `gemm` crate on `s`, each warmed up by one run first.
fn product_rates(s: &RateShape, seed: &mut u64) -> String {
    let (w, ci) = s.conv;
    let (segs, k, lda, a_len) = if w > 0 {
        // Row r of an image `w` wide: pixels c_lo.., kernel rows r-1 and r, 2 taps each.
        (
            vec![Seg { a: -(((w + 1) * ci) as isize), b: 0, k: 2 * ci }, Seg { a: -(ci as isize), b: 2 * ci, k: 2 * ci }],
            4 * ci,
            ci,
            3 * w * ci,
        )
    } else {
        (vec![Seg { a: 0, b: 0, k: ci }], ci, ci, s.m * ci)
    };
    let a = rnds(seed, a_len + 2 * w * ci);
    let b = rnds(seed, k * s.n);
    let bias = rnds(seed, s.n);
    let packed = Packed::new(&b, k, s.n);
    let mut c = vec![0f32; s.m * s.n];
    let a0 = if w > 0 { (w + 1) * ci } else { 0 };
    let flops = 2.0 * (s.m * s.n * k * s.calls) as f64;
    let mut row = format!("{:<30}", s.name);
    for set in [KernelSet::Avx512, KernelSet::Avx2] {
        let Some(own) = set.own() else {
            row += &format!(" {:>9}", "-");
            continue;
        };
        let run = |c: &mut [f32]| {
            for _ in 0..s.calls {
                let epi = Epilogue { bias: Some(&bias), elu: w > 0, residual: None };
                own.gemm(strided(&a, &segs, s.m, (a0, lda)), Rhs { data: packed.data(), ld: packed.ld, n: s.n }, epi, c, |i| {
                    i * s.n
                });
            }
        };
        run(&mut c);
        row += &format!(" {:>9.1}", flops / best_of_five(|| run(&mut c)) / 1e9);
    }
    // The gemm crate on the same product (one call per segment, accumulated).
    let run = |c: &mut [f32]| {
        for _ in 0..s.calls {
            for (si, sg) in segs.iter().enumerate() {
                let a_off = (a0 as isize + sg.a) as usize;
                let (lhs, rhs) = (Mat::rows(&a[a_off..], lda), Mat::rows(&b[sg.b * s.n..], s.n));
                matmul(Dims { m: s.m, n: s.n, k: sg.k }, lhs, rhs, MatMut::rows(c, s.n), si > 0, gemm::Parallelism::None);
            }
        }
    };
    run(&mut c);
    row += &format!(" {:>9.1}", flops / best_of_five(|| run(&mut c)) / 1e9);
    row
}

/// The [`kernel_rates`] row of the 2-channel heads: one output row of 256 pixels from 48
/// channels, per call.
fn head_row_rates(seed: &mut u64) -> String {
    let (w, ci, co, calls) = (256, 48, 2, 256);
    let x = rnds(seed, 3 * w * ci);
    let wt = rnds(seed, 9 * ci * co);
    let bias = rnds(seed, co);
    let mut out = vec![0f32; w * co];
    let mut row = format!("{:<30}", "head row 256x2 (9x48)");
    for set in [KernelSet::Avx512, KernelSet::Avx2] {
        let Some(own) = set.own() else {
            row += &format!(" {:>9}", "-");
            continue;
        };
        let rows = [Some(&x[..w * ci]), Some(&x[w * ci..2 * w * ci]), Some(&x[2 * w * ci..])];
        let head = Narrow { w: &wt, bias: &bias, co };
        let best = best_of_five(|| {
            for _ in 0..calls {
                own.conv3x3_narrow_rows(rows, (w, ci), head, &mut out);
            }
        });
        row += &format!(" {:>9.1}", 2.0 * (w * co * 9 * ci * calls) as f64 / best / 1e9);
    }
    row
}

/// Single-threaded GFLOP per CPU-second of every own set and the `gemm` crate on the model's
/// product shapes ([`RATE_SHAPES`]) and the 2-channel heads. Not a test: `cargo test --release
/// --lib kernel_rates -- --ignored --nocapture` prints the table (docs/cpu.md).
#[test]
#[ignore]
fn kernel_rates() {
    let mut seed = 1u64;
    println!("{:<30} {:>9} {:>9} {:>9}", "shape (GFLOP per CPU-second)", "avx512", "avx2", "gemm");
    for s in &RATE_SHAPES {
        println!("{}", product_rates(s, &mut seed));
    }
    println!("{}", head_row_rates(&mut seed));
}
