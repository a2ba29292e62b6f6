//! Convolutions (MODEL.md sections 1, 7, 11): nearest-Up2 + 3x3 conv as four 2x2 phase convs,
//! 3x3 `same` conv, TimeConv with pre-summed taps, grouped 3x3 conv, FG-MSA group projection.
//!
//! With the own kernels ([`super::kernels`]) the 3x3 and 2x2 convs are implicit GEMMs on the
//! image in place (one segment per kernel row; border pixels get only the taps inside the image)
//! and the 2-channel heads a dot-product kernel. On the fallback (the `gemm` crate) they run as
//! matrix products on a zero-padded copy of the image: with the padded row width `W+2`, output row `p = r*(W+2) + c` of kernel tap `(dr, dc)` reads padded
//! pixel `p + (1+dr)*(W+2) + (1+dc)`, so a tap's left operand is the padded image itself,
//! offset, with row stride `Cin`. Horizontally adjacent taps are adjacent in memory, so one
//! product with `k = taps*Cin` covers a whole kernel row. The two extra columns of each padded
//! row are computed and dropped.

use super::act;
use super::dense::{act_residual, epilogue};
use super::kernels::{self, Epilogue, Lhs, Narrow, Own, ProductClass, Rhs, Seg, SharedOut};
use super::matmul::{matmul, Dims, Mat, MatMut, Parallelism};
use super::workspace::{Scratch, Workspace};
use super::{Cx, View};
use crate::model::Act;
use rayon::prelude::*;

/// Zero-pad one image `[H,W,C]` by one pixel on every side, plus slack for the dropped columns.
fn pad_image<'w>(x: &[f32], h: usize, w: usize, c: usize, ws: &'w Workspace) -> Scratch<'w> {
    let wp = w + 2;
    let mut p = ws.take(((h + 2) * wp + 2) * c);
    for r in 0..h {
        let dst = ((r + 1) * wp + 1) * c;
        p[dst..dst + w * c].copy_from_slice(&x[r * w * c..(r + 1) * w * c]);
    }
    p
}

/// The sizes of one image of a conv on the gemm-crate path: `h x w` pixels, `ci` input and `co`
/// output channels.
#[derive(Clone, Copy, Debug)]
struct ConvShape {
    h: usize,
    w: usize,
    ci: usize,
    co: usize,
}

/// One kernel row of a conv: the products of `taps` horizontally adjacent pixels starting at
/// offset `(dr, dc)`, with kernel rows `w [taps*cin, co]` (row stride `ldw`).
struct KernelRow<'a> {
    dr: isize,
    dc: isize,
    taps: usize,
    w: &'a [f32],
    ldw: usize,
}

/// `acc = sum over kernel rows of shifted(xp) · w`: `acc [H*(W+2), co]`, row-major, or
/// column-major when `co` is too narrow for the product's vector kernel to fill.
fn conv_products(xp: &[f32], shape: &ConvShape, rows: &[KernelRow], acc: &mut [f32]) {
    let ConvShape { h, w, ci: cin, co } = *shape;
    let wp = w + 2;
    let m = h * wp;
    let (rs, cs) = if narrow(co) { (1, m) } else { (co, 1) };
    for (t, kr) in rows.iter().enumerate() {
        let off = ((1 + kr.dr) as usize * wp + (1 + kr.dc) as usize) * cin;
        let dims = Dims { m, n: co, k: kr.taps * cin };
        let dst = MatMut { data: &mut *acc, rs, cs };
        matmul(dims, Mat::rows(&xp[off..], cin), Mat::rows(kr.w, kr.ldw), dst, t > 0, Parallelism::None);
    }
}

/// Outputs too narrow for the matrix product's vector kernel (the 2-channel heads).
fn narrow(co: usize) -> bool {
    co <= 4
}

/// Copy `acc` row `r*(W+2)+c` plus the bias to output pixel `at(r, c)`.
fn scatter(acc: &[f32], shape: &ConvShape, bias: &[f32], out: &mut [f32], at: impl Fn(usize, usize) -> usize) {
    let ConvShape { h, w, co, .. } = *shape;
    let m = h * (w + 2);
    for r in 0..h {
        for c in 0..w {
            let p = r * (w + 2) + c;
            let dst = &mut out[at(r, c) * co..][..co];
            if narrow(co) {
                for e in 0..co {
                    dst[e] = acc[e * m + p] + bias[e];
                }
            } else {
                for ((d, &s), &b) in dst.iter_mut().zip(&acc[p * co..(p + 1) * co]).zip(bias) {
                    *d = s + b;
                }
            }
        }
    }
}

/// A convolution's (or TimeConv's) weights as the kernels read them: `w` in rows of `ld` values
/// (`co`, or a packed copy's row stride on the own kernels), the bias `[co]`, the activation
/// after the bias.
#[derive(Clone, Copy, Debug)]
pub struct ConvW<'a> {
    pub w: &'a [f32],
    pub ld: usize,
    pub bias: &'a [f32],
    pub co: usize,
    pub act: Act,
}

/// `(images, H, W, Cin)` of an `[..,H,W,Cin]` shape (the leading axes are images).
fn images(shape: &[usize]) -> (usize, usize, usize, usize) {
    let k = shape.len();
    (shape[..k - 3].iter().product(), shape[k - 3], shape[k - 2], shape[k - 1])
}

/// A stride-1 kernel for [`conv_kernel`]: tap `(ti, tj)` (`ti < kh`, `tj < kw`) of output
/// pixel `(r, c)` reads input pixel `(r + dr0 + ti, c + dc0 + tj)` (zero outside the image) and
/// weight rows `b0 + (ti*kw + tj)*Cin ..`.
struct Taps {
    kh: usize,
    kw: usize,
    dr0: isize,
    dc0: isize,
    b0: usize,
}

impl Taps {
    /// The four 2x2 phase kernels of an Up2 + 3x3 conv: phase (pr, pc) reads rows
    /// `r-1+pr+ti`, columns `c-1+pc+tj`; the B rows of tap (ti, tj) start at
    /// `((phase*2 + ti)*2 + tj)*Cin` (the `UpPhases` layout).
    fn up_phases(ci: usize) -> Vec<Taps> {
        (0..4).map(|p| Taps { kh: 2, kw: 2, dr0: (p / 2) as isize - 1, dc0: (p % 2) as isize - 1, b0: p * 4 * ci }).collect()
    }

    /// One segment per kernel row `ti_lo..ti_hi`, covering the taps `tj_lo..tj_hi` of it, for an
    /// image `w` pixels wide with `ci` channels.
    fn segs(&self, (w, ci): (usize, usize), (ti_lo, ti_hi): (usize, usize), (tj_lo, tj_hi): (usize, usize)) -> Vec<Seg> {
        (ti_lo..ti_hi)
            .map(|ti| Seg {
                a: ((self.dr0 + ti as isize) * w as isize + self.dc0 + tj_lo as isize) * ci as isize,
                b: self.b0 + (ti * self.kw + tj_lo) * ci,
                k: (tj_hi - tj_lo) * ci,
            })
            .collect()
    }

    /// The columns `[lo, hi)` whose taps are all inside an image `w` wide (empty: `lo == hi`).
    fn interior(&self, w: usize) -> (usize, usize) {
        let cols: Vec<usize> = (0..w).filter(|&c| tap_range(c, self.dc0, self.kw, w) == (0, self.kw)).collect();
        (cols.first().copied().unwrap_or(0), cols.last().map_or(0, |c| c + 1))
    }
}

/// The valid tap range `[lo, hi)` along one axis for output coordinate `r`: taps `t < k` read
/// input `r + d0 + t`, inside `0..len`.
fn tap_range(r: usize, d0: isize, k: usize, len: usize) -> (usize, usize) {
    let lo = (-(r as isize + d0)).clamp(0, k as isize) as usize;
    let hi = (len as isize - r as isize - d0).clamp(lo as isize, k as isize) as usize;
    (lo, hi)
}

/// Where [`conv_kernel`] writes: output pixel `(phase, r, c)` of image `img` at
/// `out[img*per_img + at(phase, r, c)..+co]`.
struct PhaseOut<'o, F> {
    out: &'o mut [f32],
    per_img: usize,
    at: F,
}

/// A stride-1 conv on the images `x [..,H,W,Cin]` with the own kernels, reading the images in
/// place (no padded copy, no im2col). `phases` holds one [`Taps`] per output phase (one for a
/// plain conv, four for Up2 + conv). One task per (image, phase, band of rows); in a task, the
/// pixels whose taps are all inside the image run row by row, one segment per kernel row, and
/// the border columns run down the column in tiles of rows with the same valid kernel rows.
/// Bias and ELU are fused into the stores; another activation runs after.
fn conv_kernel(own: Own, x: View, phases: &[Taps], wt: ConvW, dst: PhaseOut<impl Fn(usize, usize, usize) -> usize + Sync>) {
    let (n, h, w, ci) = images(x.shape);
    let epi = Epilogue { bias: Some(wt.bias), elu: wt.act == Act::Elu, residual: None };
    let rhs = Rhs { data: wt.w, ld: wt.ld, n: wt.co };
    // Where all phases' weights fit comfortably in L2, a task runs every phase of its rows (the
    // input rows are read once for all phases); otherwise one phase per task (its weights are
    // reused over all the image's rows).
    let phases_inside = phases.len() > 1 && 4 * phases.len() * phases[0].kh * phases[0].kw * ci * wt.co <= 1 << 20;
    let per_img = if phases_inside { 1 } else { phases.len() };
    let bands = 16usize.div_ceil(n * per_img).clamp(1, h);
    let band_rows = h.div_ceil(bands);
    let (out_img, at) = (dst.per_img, &dst.at);
    let shared = SharedOut::new(&mut dst.out[..n * out_img]);
    (0..n * per_img * bands).into_par_iter().for_each(|task| {
        let (img, pt, band) = (task / (per_img * bands), (task / bands) % per_img, task % bands);
        let my_phases = if phases_inside { 0..phases.len() } else { pt..pt + 1 };
        let ximg = &x.data[img * h * w * ci..(img + 1) * h * w * ci];
        let (r0, r1) = (band * band_rows, ((band + 1) * band_rows).min(h));
        for r in r0..r1 {
            for ph in my_phases.clone() {
                let t = &phases[ph];
                let (c_lo, c_hi) = t.interior(w);
                let sg = t.segs((w, ci), tap_range(r, t.dr0, t.kh, h), (0, t.kw));
                let lhs = Lhs { data: ximg, rows: c_hi - c_lo, row: |i| (r * w + c_lo + i) * ci, segs: &sg };
                // SAFETY: tasks write disjoint output pixels (their own image, phases and rows).
                unsafe { own.gemm_shared(lhs, rhs, epi, shared, |i| img * out_img + at(ph, r, c_lo + i)) };
            }
        }
        for ph in my_phases {
            let t = &phases[ph];
            let rows_of = |r: usize| tap_range(r, t.dr0, t.kh, h);
            let (c_lo, c_hi) = t.interior(w);
            for c in (0..c_lo).chain(c_hi.max(c_lo)..w) {
                let cols = tap_range(c, t.dc0, t.kw, w);
                let mut r = r0;
                while r < r1 {
                    let rows = rows_of(r);
                    let e = (r + 1..r1).find(|&e| rows_of(e) != rows).unwrap_or(r1);
                    let sg = t.segs((w, ci), rows, cols);
                    let lhs = Lhs { data: ximg, rows: e - r, row: |i| ((r + i) * w + c) * ci, segs: &sg };
                    // SAFETY: as above.
                    unsafe { own.gemm_shared(lhs, rhs, epi, shared, |i| img * out_img + at(ph, r + i, c)) };
                    r = e;
                }
            }
        }
    });
    if !matches!(wt.act, Act::None | Act::Elu) {
        dst.out[..n * out_img].par_chunks_mut(1 << 14).for_each(|o| act::apply_slice(wt.act, o));
    }
}

/// Nearest Up2 + 3x3 conv on `x [N,H,W,Cin]` with phase kernels `[2,2,2,2,Cin,Cout]` (rows of
/// `wt.ld` values: `Cout`, or a packed copy's row stride on the own kernels).
pub fn up_conv3x3(x: View, wt: ConvW, out: &mut [f32], cx: Cx) {
    let (n, h, w, ci) = images(x.shape);
    let (ho, wo, co) = (2 * h, 2 * w, wt.co);
    let per = ci * co;
    if let Some(own) = cx.own(ProductClass::Conv) {
        let dst = PhaseOut {
            out,
            per_img: ho * wo * co,
            at: |p: usize, r: usize, c: usize| ((2 * r + p / 2) * wo + 2 * c + p % 2) * co,
        };
        conv_kernel(own, x, &Taps::up_phases(ci), wt, dst);
        return;
    }
    assert_eq!(wt.ld, co, "the gemm-crate path reads unpacked weights");
    let shape = ConvShape { h, w, ci, co };
    out[..n * ho * wo * co].par_chunks_mut(ho * wo * co).enumerate().for_each(|(img, oimg)| {
        let xp = pad_image(&x.data[img * h * w * ci..(img + 1) * h * w * ci], h, w, ci, cx.ws);
        let mut acc = cx.ws.take(h * (w + 2) * co);
        for pr in 0..2 {
            for pc in 0..2 {
                // Phase (pr, pc) reads rows r-1+pr+ti, columns c-1+pc+tj, ti, tj in {0, 1}.
                let rows: Vec<KernelRow> = (0..2)
                    .map(|ti| KernelRow {
                        dr: pr as isize - 1 + ti as isize,
                        dc: pc as isize - 1,
                        taps: 2,
                        w: &wt.w[((pr * 2 + pc) * 2 + ti) * 2 * per..][..2 * per],
                        ldw: co,
                    })
                    .collect();
                conv_products(&xp, &shape, &rows, &mut acc);
                scatter(&acc, &shape, wt.bias, oimg, |r, c| (2 * r + pr) * wo + 2 * c + pc);
            }
        }
        act::apply_slice(wt.act, oimg);
    });
}

/// Nearest Up2 + 3x3 conv (ELU or none) on `x [N,H,W,Cin]`, then a 3x3 `same` conv with
/// `head.co <= 4` outputs (a head, unpacked weights) on its result, in one pass with the own
/// kernels: the Up2 conv's output never exists as a whole. One task per (image, band of
/// low-resolution rows) computes the Up2 conv's output rows one at a time into a ring of 4 rows
/// (in cache) and each head row as soon as its three input rows are there; a band recomputes the
/// one output row above and below it that its head rows need. `out [N,2H,2W,head.co]`.
pub fn up_conv3x3_head(x: View, up: ConvW, head: ConvW, out: &mut [f32], cx: Cx) {
    let own = cx.own(ProductClass::Conv).expect("the fused Up2 conv + head runs on the own kernels");
    assert!(matches!(up.act, Act::None | Act::Elu) && narrow(head.co));
    let (n, h, w, ci) = images(x.shape);
    let (ho, wo, co, hco) = (2 * h, 2 * w, up.co, head.co);
    let phases = Taps::up_phases(ci);
    let epi = Epilogue { bias: Some(up.bias), elu: up.act == Act::Elu, residual: None };
    let rhs = Rhs { data: up.w, ld: up.ld, n: co };
    let narrow_head = Narrow { w: head.w, bias: head.bias, co: hco };
    let bands = 16usize.div_ceil(n).clamp(1, h);
    let band_rows = h.div_ceil(bands);
    let mut chunks: Vec<&mut [f32]> = Vec::new();
    for img in out[..n * ho * wo * hco].chunks_mut(ho * wo * hco) {
        chunks.extend(img.chunks_mut(2 * band_rows * wo * hco));
    }
    let bands = chunks.len() / n;
    chunks.into_par_iter().enumerate().for_each(|(task, oband)| {
        let (img, band) = (task / bands, task % bands);
        let ximg = &x.data[img * h * w * ci..(img + 1) * h * w * ci];
        let (r0, r1) = (band * band_rows, ((band + 1) * band_rows).min(h));
        let mut ring = cx.ws.take(4 * wo * co);
        let row_len = wo * co;
        // Output row `big` (= 2r + pr) of the Up2 conv into ring slot big % 4.
        let up_row = |big: usize, ring: &mut [f32]| {
            let (r, pr) = (big / 2, big % 2);
            let dst = &mut ring[(big % 4) * row_len..(big % 4 + 1) * row_len];
            for pc in 0..2 {
                let t = &phases[pr * 2 + pc];
                let rows = tap_range(r, t.dr0, t.kh, h);
                let (c_lo, c_hi) = t.interior(w);
                let sg = t.segs((w, ci), rows, (0, t.kw));
                let lhs = Lhs { data: ximg, rows: c_hi - c_lo, row: |i| (r * w + c_lo + i) * ci, segs: &sg };
                own.gemm(lhs, rhs, epi, dst, |i| (2 * (c_lo + i) + pc) * co);
                for c in (0..c_lo).chain(c_hi.max(c_lo)..w) {
                    let sg = t.segs((w, ci), rows, tap_range(c, t.dc0, t.kw, w));
                    own.gemm(Lhs { data: ximg, rows: 1, row: |_| (r * w + c) * ci, segs: &sg }, rhs, epi, dst, |_| {
                        (2 * c + pc) * co
                    });
                }
            }
        };
        let head_row = |big: usize, ring: &[f32], oband: &mut [f32]| {
            let slot = |b: usize| &ring[(b % 4) * row_len..(b % 4 + 1) * row_len];
            let rows = [(big > 0).then(|| slot(big - 1)), Some(slot(big)), (big + 1 < ho).then(|| slot(big + 1))];
            let o = &mut oband[(big - 2 * r0) * wo * hco..(big - 2 * r0 + 1) * wo * hco];
            own.conv3x3_narrow_rows(rows, (wo, co), narrow_head, o);
            act::apply_slice(head.act, o);
        };
        let (first, last) = ((2 * r0).saturating_sub(1), (2 * r1).min(ho - 1));
        for big in first..=last {
            up_row(big, &mut ring);
            if big >= 1 && big > 2 * r0 && big - 1 < 2 * r1 {
                head_row(big - 1, &ring, oband);
            }
        }
        if 2 * r1 == ho {
            head_row(ho - 1, &ring, oband);
        }
    });
}

/// 3x3 conv with very few output channels (the 2-channel heads), where a product with `co`
/// columns cannot fill the matrix kernel: one product computes every pixel's contribution to
/// every tap, `Y[p, t*co + o] = xp[p] · W[t][:, o]` (9*co columns, the same FLOPs), then each
/// output sums its 9 taps from the neighbouring pixels' rows of `Y`.
fn conv3x3_narrow(xp: &[f32], shape: &ConvShape, wt: &[f32], bias: &[f32], out: &mut [f32], ws: &Workspace) {
    let ConvShape { h, w, ci, co } = *shape;
    let wp = w + 2;
    let m = (h + 2) * wp;
    let n = 9 * co;
    // W'[c, t*co + o] = wt[(t*ci + c)*co + o]
    let mut wt_t = vec![0.0f32; ci * n];
    for t in 0..9 {
        for c in 0..ci {
            for o in 0..co {
                wt_t[c * n + t * co + o] = wt[(t * ci + c) * co + o];
            }
        }
    }
    let mut y = ws.take(m * n);
    matmul(Dims { m, n, k: ci }, Mat::rows(xp, ci), Mat::rows(&wt_t, n), MatMut::rows(&mut y, n), false, Parallelism::None);
    for r in 0..h {
        for c in 0..w {
            let dst = &mut out[(r * w + c) * co..][..co];
            dst.copy_from_slice(bias);
            for t in 0..9 {
                let src = &y[((r + t / 3) * wp + c + t % 3) * n + t * co..][..co];
                for (d, &v) in dst.iter_mut().zip(src) {
                    *d += v;
                }
            }
        }
    }
}

/// 3x3 `same` conv on `x [N,H,W,Cin]` with `W [9*Cin,Cout]` (rows of `wt.ld` values).
pub fn conv3x3(x: View, wt: ConvW, out: &mut [f32], cx: Cx) {
    let (n, h, w, ci) = images(x.shape);
    let co = wt.co;
    let per = ci * co;
    let out = &mut out[..n * h * w * co];
    match cx.own(if narrow(co) { ProductClass::Head } else { ProductClass::Conv }) {
        Some(own) if narrow(co) => {
            assert_eq!(wt.ld, co, "narrow convs read unpacked weights");
            let head = Narrow { w: wt.w, bias: wt.bias, co };
            out.par_chunks_mut(w * co).enumerate().for_each(|(task, orow)| {
                let (img, r) = (task / h, task % h);
                own.conv3x3_narrow_row(&x.data[img * h * w * ci..(img + 1) * h * w * ci], (h, w, ci), r, head, orow);
                act::apply_slice(wt.act, orow);
            });
            return;
        }
        Some(own) => {
            let taps = [Taps { kh: 3, kw: 3, dr0: -1, dc0: -1, b0: 0 }];
            conv_kernel(own, x, &taps, wt, PhaseOut { out, per_img: h * w * co, at: |_, r: usize, c: usize| (r * w + c) * co });
            return;
        }
        None => {}
    }
    let shape = ConvShape { h, w, ci, co };
    if narrow(co) {
        out.par_chunks_mut(h * w * co).enumerate().for_each(|(img, oimg)| {
            let xp = pad_image(&x.data[img * h * w * ci..(img + 1) * h * w * ci], h, w, ci, cx.ws);
            conv3x3_narrow(&xp, &shape, wt.w, wt.bias, oimg, cx.ws);
            act::apply_slice(wt.act, oimg);
        });
        return;
    }
    assert_eq!(wt.ld, co, "the gemm-crate path reads unpacked weights");
    out.par_chunks_mut(h * w * co).enumerate().for_each(|(img, oimg)| {
        let xp = pad_image(&x.data[img * h * w * ci..(img + 1) * h * w * ci], h, w, ci, cx.ws);
        let rows: Vec<KernelRow> = (0..3)
            .map(|i| KernelRow { dr: i as isize - 1, dc: -1, taps: 3, w: &wt.w[i * 3 * per..][..3 * per], ldw: co })
            .collect();
        let mut acc = cx.ws.take(h * (w + 2) * co);
        conv_products(&xp, &shape, &rows, &mut acc);
        scatter(&acc, &shape, wt.bias, oimg, |r, c| r * w + c);
        act::apply_slice(wt.act, oimg);
    });
}

/// TimeConv on a repeated input: `y[b,t] = act(x[b]·Keff[t] + bias) (+ r[b,t])`; `x [B,H,W,C]`,
/// `Keff [8,C,Co]` with rows of `keff.ld` values.
pub fn time_conv(x: View, keff: ConvW, residual: Option<&[f32]>, out: &mut [f32], cx: Cx) {
    let (b, h, w, ci) = images(x.shape);
    let (co, a, bias) = (keff.co, keff.act, keff.bias);
    let px = h * w;
    let steps = keff.w.len() / (ci * keff.ld);
    if let Some(own) = cx.own(ProductClass::Dense) {
        // Tasks of up to 256 pixels of one (batch, step) image.
        let per_task = 256.min(px);
        let tasks_per_img = px.div_ceil(per_task);
        let out = &mut out[..b * steps * px * co];
        let mut chunks: Vec<&mut [f32]> = Vec::with_capacity(b * steps * tasks_per_img);
        for img in out.chunks_mut(px * co) {
            chunks.extend(img.chunks_mut(per_task * co));
        }
        chunks.into_par_iter().enumerate().for_each(|(task, o)| {
            let (bt, p0) = (task / tasks_per_img, (task % tasks_per_img) * per_task);
            let (bi, t) = (bt / steps, bt % steps);
            let m = o.len() / co;
            let seg = [Seg { a: 0, b: 0, k: ci }];
            let res = residual.map(|r| &r[(bt * px + p0) * co..(bt * px + p0 + m) * co]);
            let fused = matches!(a, Act::None | Act::Elu);
            let epi = Epilogue { bias: Some(bias), elu: a == Act::Elu, residual: res.filter(|_| fused) };
            let kt = Rhs { data: &keff.w[t * ci * keff.ld..(t + 1) * ci * keff.ld], ld: keff.ld, n: co };
            own.gemm(kernels::strided(x.data, &seg, m, ((bi * px + p0) * ci, ci)), kt, epi, o, |i| i * co);
            if !fused {
                act_residual(o, a, res);
            }
        });
        return;
    }
    assert_eq!(keff.ld, co, "the gemm-crate path reads unpacked weights");
    out[..b * steps * px * co].par_chunks_mut(px * co).enumerate().for_each(|(bt, o)| {
        let (bi, t) = (bt / steps, bt % steps);
        let (xb, kt) = (Mat::rows(&x.data[bi * px * ci..], ci), Mat::rows(&keff.w[t * ci * co..], co));
        matmul(Dims { m: px, n: co, k: ci }, xb, kt, MatMut::rows(o, co), false, Parallelism::None);
        epilogue(o, co, Some(bias), a, residual.map(|r| &r[bt * px * co..(bt + 1) * px * co]));
    });
}

/// A grouped conv's weights `W [9*Cin/groups, co]`, its bias `[co]`, its number of groups.
#[derive(Clone, Copy, Debug)]
pub struct GroupedW<'a> {
    pub w: &'a [f32],
    pub bias: &'a [f32],
    pub co: usize,
    pub groups: usize,
}

/// Grouped 3x3 `same` conv: `x [B,H,W,Cin]`, `W [9*Cin/g, Cout]`. Group `g`'s products read
/// input channels `g*Cin/g..` (row stride Cin) and write output columns `g*Cout/g..`.
pub fn grouped_conv3x3(x: View, wt: GroupedW, out: &mut [f32], ws: &Workspace) {
    let GroupedW { w: wt, bias, co, groups } = wt;
    let (shape, x) = (x.shape, x.data);
    let (b, h, w, ci) = (shape[0], shape[1], shape[2], shape[3]);
    let (cig, cog) = (ci / groups, co / groups);
    let wp = w + 2;
    let m = h * wp;
    out[..b * h * w * co].par_chunks_mut(h * w * co).enumerate().for_each(|(bi, oimg)| {
        let xp = pad_image(&x[bi * h * w * ci..(bi + 1) * h * w * ci], h, w, ci, ws);
        let mut acc = ws.take(m * co);
        for g in 0..groups {
            for t in 0..9 {
                let (dr, dc) = (t / 3, t % 3);
                let off = (dr * wp + dc) * ci + g * cig;
                let wrow = &wt[t * cig * co + g * cog..];
                let dst = MatMut::rows(&mut acc[g * cog..], co);
                let dims = Dims { m, n: cog, k: cig };
                matmul(dims, Mat::rows(&xp[off..], ci), Mat::rows(wrow, co), dst, t > 0, Parallelism::None);
            }
        }
        scatter(&acc, &ConvShape { h, w, ci, co }, bias, oimg, |r, c| r * w + c);
    });
}

/// FG-MSA's group projection: the matrix `P [c, o]` every group is multiplied by, the number of
/// groups, the activation after the product.
#[derive(Clone, Copy, Debug)]
pub struct GroupProjection<'a> {
    pub p: &'a [f32],
    pub o: usize,
    pub groups: usize,
    pub act: Act,
}

/// Per group: `act(x[.., g*c..(g+1)*c] · P)`; `x [B,H,W,g*c] -> [B,g,H,W,o]`.
pub fn group_project(x: View, proj: GroupProjection, out: &mut [f32]) {
    let GroupProjection { p, o, groups, act: a } = proj;
    let (shape, x) = (x.shape, x.data);
    let (b, h, w, cg) = (shape[0], shape[1], shape[2], shape[3]);
    let c = cg / groups;
    let px = h * w;
    for bi in 0..b {
        for g in 0..groups {
            for pi in 0..px {
                let xin = &x[(bi * px + pi) * cg + g * c..][..c];
                for e in 0..o {
                    let s: f32 = (0..c).map(|l| xin[l] * p[l * o + e]).sum();
                    out[((bi * groups + g) * px + pi) * o + e] = act::apply(a, s);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::kernels::KernelSet;
    use crate::model::Transform;
    use crate::tensors::Array;

    /// One context per kernel set this CPU runs.
    fn contexts(ws: &Workspace) -> Vec<Cx<'_>> {
        KernelSet::supported().into_iter().map(|kernels| Cx { kernels, ws }).collect()
    }

    fn cw<'a>(w: &'a [f32], bias: &'a [f32], co: usize, act: Act) -> ConvW<'a> {
        ConvW { w, ld: co, bias, co, act }
    }

    fn rnd(seed: &mut u64, n: usize) -> Vec<f32> {
        (0..n)
            .map(|_| {
                *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((*seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
            })
            .collect()
    }

    /// `same` 3x3 conv of `x [n, h, w, ci]`, straight from the definition (MODEL.md section 1),
    /// in f64.
    fn naive_conv3x3(x: &[f32], [n, h, w, ci]: [usize; 4], k: &[f32], b: &[f32], co: usize) -> Vec<f32> {
        let mut out = vec![0f32; n * h * w * co];
        for img in 0..n {
            for r in 0..h {
                for c in 0..w {
                    for o in 0..co {
                        let mut s = b[o] as f64;
                        for i in 0..3 {
                            for j in 0..3 {
                                let (rr, cc) = (r as isize + i as isize - 1, c as isize + j as isize - 1);
                                if rr < 0 || cc < 0 || rr >= h as isize || cc >= w as isize {
                                    continue;
                                }
                                for e in 0..ci {
                                    let xv = x[((img * h + rr as usize) * w + cc as usize) * ci + e] as f64;
                                    s += xv * k[((i * 3 + j) * ci + e) * co + o] as f64;
                                }
                            }
                        }
                        out[((img * h + r) * w + c) * co + o] = s as f32;
                    }
                }
            }
        }
        out
    }

    fn close(got: &[f32], want: &[f32], what: &str) {
        assert_eq!(got.len(), want.len());
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((g - w).abs() <= 1e-4 * (1.0 + w.abs()), "{what}: element {i}: {g} vs {w}");
        }
    }

    /// The 3x3 conv (wide and 2-channel) and Up2 + 3x3 conv (through the phase kernels of
    /// `prepare`) against the definition, on awkward sizes: 1-pixel images, odd widths,
    /// channel counts that are not multiples of 16.
    #[test]
    fn convs_match_the_definition() {
        let ws = Workspace::new();
        for cx in contexts(&ws) {
            convs_match_the_definition_on(cx);
        }
    }

    fn convs_match_the_definition_on(cx: Cx) {
        let what = cx.kernels.name();
        let mut seed = 3u64;
        for &(n, h, w, ci, co) in &[
            (1, 1, 1, 3, 5),
            (2, 3, 7, 19, 37),
            (1, 5, 2, 16, 2),
            (2, 9, 11, 33, 48),
            (1, 4, 13, 20, 70),
            (1, 6, 9, 8, 1),
            (2, 2, 5, 9, 12),
        ] {
            let x = rnd(&mut seed, n * h * w * ci);
            let k = rnd(&mut seed, 9 * ci * co);
            let b = rnd(&mut seed, co);
            let shape = [n, h, w, ci];
            let mut got = vec![f32::NAN; n * h * w * co];
            conv3x3(View { data: &x, shape: &shape }, cw(&k, &b, co, Act::None), &mut got, cx);
            close(&got, &naive_conv3x3(&x, [n, h, w, ci], &k, &b, co), &format!("{what}: conv3x3 {shape:?} -> {co}"));
            if co <= 4 {
                continue;
            }
            // Up2 + conv = conv of the nearest-upsampled image.
            let (ho, wo) = (2 * h, 2 * w);
            let mut up = vec![0f32; n * ho * wo * ci];
            for img in 0..n {
                for r in 0..ho {
                    for c in 0..wo {
                        let src = ((img * h + r / 2) * w + c / 2) * ci;
                        up[((img * ho + r) * wo + c) * ci..][..ci].copy_from_slice(&x[src..src + ci]);
                    }
                }
            }
            let phases = crate::model::prepare::transform(&Array::new(&[3, 3, ci, co], k.clone()), Transform::UpPhases);
            let mut got = vec![f32::NAN; n * ho * wo * co];
            up_conv3x3(View { data: &x, shape: &shape }, cw(&phases, &b, co, Act::Elu), &mut got, cx);
            let want: Vec<f32> = naive_conv3x3(&up, [n, ho, wo, ci], &k, &b, co).into_iter().map(act::elu).collect();
            close(&got, &want, &format!("{what}: up_conv3x3 {shape:?} -> {co}"));
        }
    }

    /// The fused Up2 conv + head equals the two ops one after the other (bands of rows, image
    /// borders, 1-row images).
    #[test]
    fn fused_up_conv_and_head_equal_the_two_ops() {
        let ws = Workspace::new();
        for cx in contexts(&ws).into_iter().filter(|cx| cx.own(ProductClass::Conv).is_some()) {
            fused_up_conv_and_head_on(cx);
        }
    }

    fn fused_up_conv_and_head_on(cx: Cx) {
        let mut seed = 17u64;
        for &(n, h, w, ci, co, hco) in &[(2, 5, 3, 7, 19, 2), (1, 1, 4, 16, 48, 2), (3, 9, 6, 5, 33, 3), (1, 4, 7, 9, 16, 1)] {
            let x = rnd(&mut seed, n * h * w * ci);
            let k = rnd(&mut seed, 9 * ci * co);
            let b = rnd(&mut seed, co);
            let hk = rnd(&mut seed, 9 * co * hco);
            let hb = rnd(&mut seed, hco);
            let shape = [n, h, w, ci];
            let phases = crate::model::prepare::transform(&Array::new(&[3, 3, ci, co], k), Transform::UpPhases);
            let (ho, wo) = (2 * h, 2 * w);
            let mut mid = vec![f32::NAN; n * ho * wo * co];
            up_conv3x3(View { data: &x, shape: &shape }, cw(&phases, &b, co, Act::Elu), &mut mid, cx);
            let mut want = vec![f32::NAN; n * ho * wo * hco];
            conv3x3(View { data: &mid, shape: &[n, ho, wo, co] }, cw(&hk, &hb, hco, Act::None), &mut want, cx);
            let mut got = vec![f32::NAN; n * ho * wo * hco];
            let (up, head) = (cw(&phases, &b, co, Act::Elu), cw(&hk, &hb, hco, Act::None));
            up_conv3x3_head(View { data: &x, shape: &shape }, up, head, &mut got, cx);
            close(&got, &want, &format!("{}: up_conv3x3_head {shape:?} -> {co} -> {hco}", cx.kernels.name()));
        }
    }

    /// TimeConv with the fused ELU and residual against the definition.
    #[test]
    fn time_conv_matches_the_definition() {
        let ws = Workspace::new();
        for cx in contexts(&ws) {
            for (b, h, w, ci, co) in [(2, 3, 5, 21, 40), (1, 17, 19, 7, 9)] {
                time_conv_on(cx, (b, h, w, ci, co));
            }
        }
    }

    fn time_conv_on(cx: Cx, (b, h, w, ci, co): (usize, usize, usize, usize, usize)) {
        let mut seed = 9u64;
        let x = rnd(&mut seed, b * h * w * ci);
        let keff = rnd(&mut seed, 8 * ci * co);
        let bias = rnd(&mut seed, co);
        let res = rnd(&mut seed, b * 8 * h * w * co);
        let mut got = vec![f32::NAN; b * 8 * h * w * co];
        time_conv(View { data: &x, shape: &[b, h, w, ci] }, cw(&keff, &bias, co, Act::Elu), Some(&res), &mut got, cx);
        let px = h * w;
        let mut want = vec![0f32; got.len()];
        for bi in 0..b {
            for t in 0..8 {
                for p in 0..px {
                    for o in 0..co {
                        let s: f64 = (0..ci).map(|e| x[(bi * px + p) * ci + e] as f64 * keff[(t * ci + e) * co + o] as f64).sum();
                        let at = ((bi * 8 + t) * px + p) * co + o;
                        want[at] = act::elu((s + bias[o] as f64) as f32) + res[at];
                    }
                }
            }
        }
        close(&got, &want, &format!("{}: time_conv {b}x{h}x{w}x{ci} -> {co}", cx.kernels.name()));
    }
}
