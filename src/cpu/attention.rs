//! Attention ops: Swin window attention (section 5), masked multi-head attention (section 1)
//! and FG-MSA's attention with the sampled relative-position bias (section 7). Each is logits by
//! a matrix product, an op-specific bias, softmax, then the value product: on the `gemm` crate
//! through [`attend`], on the own kernels (window and masked attention) through their products
//! and softmax ([`kernels::Own::softmax_rows`]).

use super::act::exp;
use super::kernels::{self, Epilogue, Lhs, ProductClass, Rhs, Seg, SharedOut};
use super::matmul::{matmul, Dims, Mat, MatMut, Parallelism};
use super::workspace::Workspace;
use super::Cx;
use super::View;
use rayon::prelude::*;

/// Numerically stable softmax in place (the reference form, for the gemm-crate paths).
fn softmax(row: &mut [f32]) {
    let m = row.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
    let mut s = 0.0f32;
    for v in row.iter_mut() {
        *v = exp(*v - m);
        s += *v;
    }
    let inv = 1.0 / s;
    for v in row.iter_mut() {
        *v *= inv;
    }
}

/// A per-key logit rule `f(i, j, product) -> logit` as the row rule [`attend`] takes.
fn per_key(mut f: impl FnMut(usize, usize, f32) -> f32) -> impl FnMut(usize, &mut [f32]) {
    move |i, row| {
        for (j, l) in row.iter_mut().enumerate() {
            *l = f(i, j, *l);
        }
    }
}

/// One head's operands for [`attend`]: `q [n, d]`, `k [m, d]`, `v [m, d]`.
struct Head<'a> {
    q: Mat<'a>,
    k: Mat<'a>,
    v: Mat<'a>,
    n: usize,
    m: usize,
    d: usize,
}

/// One head of attention: `logits[i,j] = q_i · k_j`, turned into the softmax's inputs a row at
/// a time by `row_logits(i, row)` (the scale, biases and masks; see [`per_key`] for a per-key
/// rule), softmax over `j`, `out_i = sum_j a_ij v_j` into `out [n, d]`. `logits` is scratch of
/// `n*m`.
fn attend(head: &Head, logits: &mut [f32], out: MatMut, mut row_logits: impl FnMut(usize, &mut [f32])) {
    let Head { q, k, v, n, m, d } = *head;
    matmul(Dims { m: n, n: m, k: d }, q, k.t(), MatMut::rows(&mut *logits, m), false, Parallelism::None);
    for i in 0..n {
        let row = &mut logits[i * m..(i + 1) * m];
        row_logits(i, row);
        softmax(row);
    }
    matmul(Dims { m: n, n: d, k: m }, Mat::rows(logits, m), v, out, false, Parallelism::None);
}

/// The Swin shift-mask region of a coordinate of the shifted map (section 5).
fn region(r: usize, s: usize, w: usize, shift: usize) -> usize {
    if r < s - w {
        0
    } else if r < s - shift {
        1
    } else {
        2
    }
}

/// The windows of a Swin attention: heads, window side, cyclic shift (section 5).
#[derive(Clone, Copy, Debug)]
pub struct Windows {
    pub heads: usize,
    pub win: usize,
    pub shift: usize,
}

/// The geometry of a Swin window attention on `qkv [B,S,S,3C]`: `nw x nw` windows of `n = win²`
/// tokens per image, `heads` heads of `d` channels, the logit scale `d^-1/2`.
#[derive(Clone, Copy, Debug)]
struct WindowGrid {
    b: usize,
    s: usize,
    c: usize,
    heads: usize,
    win: usize,
    shift: usize,
    nw: usize,
    n: usize,
    d: usize,
    scale: f32,
}

impl WindowGrid {
    fn new(shape: &[usize], windows: Windows) -> WindowGrid {
        let Windows { heads, win, shift } = windows;
        let (b, s, c3) = (shape[0], shape[1], shape[3]);
        let c = c3 / 3;
        let d = c / heads;
        WindowGrid { b, s, c, heads, win, shift, nw: s / win, n: win * win, d, scale: (d as f32).powf(-0.5) }
    }

    /// The (image, window row, window column) of window `w_id`.
    fn window(&self, w_id: usize) -> (usize, usize, usize) {
        let nw = self.nw;
        (w_id / (nw * nw), (w_id / nw) % nw, w_id % nw)
    }

    /// Token i of window (wr, wc) of the shifted map is original token ((8wr+y+s)%S, (8wc+x+s)%S).
    fn orig(&self, bi: usize, wr: usize, wc: usize, i: usize) -> usize {
        let WindowGrid { s, win, shift, .. } = *self;
        let r = (wr * win + i / win + shift) % s;
        let col = (wc * win + i % win + shift) % s;
        (bi * s + r) * s + col
    }

    /// The shift-mask region label of each token of window (wr, wc), and whether the labels
    /// differ (the window needs the mask).
    fn labels(&self, wr: usize, wc: usize) -> (Vec<usize>, bool) {
        let WindowGrid { s, win, shift, n, .. } = *self;
        let labels: Vec<usize> =
            (0..n).map(|i| 3 * region(wr * win + i / win, s, win, shift) + region(wc * win + i % win, s, win, shift)).collect();
        let masked = shift > 0 && labels.iter().any(|&l| l != labels[0]);
        (labels, masked)
    }
}

/// The relative-position bias `[heads, n, n]` of every (head, i, j) of a `win x win` window,
/// from `rpe [(2win-1)², heads]`; shared by all windows.
fn relative_bias(rpe: &[f32], win: usize, heads: usize) -> Vec<f32> {
    let n = win * win;
    let span = 2 * win - 1;
    let mut bias = vec![0.0f32; heads * n * n];
    for i in 0..n {
        for j in 0..n {
            let idx = (i / win + win - 1 - j / win) * span + (i % win + win - 1 - j % win);
            for h in 0..heads {
                bias[(h * n + i) * n + j] = rpe[idx * heads + h];
            }
        }
    }
    bias
}

/// Window attention on `qkv [B,S,S,3C]` with `rpe [225,heads]`; output `[B,S,S,C]`, unshifted.
pub fn window_attention(qkv: View, rpe: &[f32], windows: Windows, y: &mut [f32], cx: Cx) {
    let grid = WindowGrid::new(qkv.shape, windows);
    let bias = relative_bias(rpe, windows.win, windows.heads);
    match cx.own(ProductClass::Attention) {
        Some(own) => window_attention_own(own, &grid, qkv.data, &bias, y, cx.ws),
        None => window_attention_gemm(&grid, qkv.data, &bias, y),
    }
}

/// [`window_attention`] on the own kernels: one task per window, writing its tokens' rows of
/// `y` in place.
fn window_attention_own(own: kernels::Own, grid: &WindowGrid, qkv: &[f32], bias: &[f32], y: &mut [f32], ws: &Workspace) {
    let WindowGrid { b, s, c, heads, nw, n, d, scale, .. } = *grid;
    let c3 = 3 * c;
    let out = SharedOut::new(&mut y[..b * s * s * c]);
    (0..b * nw * nw).into_par_iter().for_each(|w_id| {
        let (bi, wr, wc) = grid.window(w_id);
        let toks: Vec<usize> = (0..n).map(|i| grid.orig(bi, wr, wc, i)).collect();
        // The window's q (scaled, as the reference), k transposed ([C, n]: B of q·kᵀ) and v; one
        // loop each, so that the q and v copies vectorise and the transpose writes in order.
        let mut q = ws.take(n * c);
        let mut kt = ws.take(c * n);
        let mut v = ws.take(n * c);
        for (i, &t) in toks.iter().enumerate() {
            let row = &qkv[t * c3..(t + 1) * c3];
            for (qe, &x) in q[i * c..(i + 1) * c].iter_mut().zip(&row[..c]) {
                *qe = x * scale;
            }
            v[i * c..(i + 1) * c].copy_from_slice(&row[2 * c..]);
        }
        for (e, kte) in kt.chunks_exact_mut(n).enumerate() {
            for (k, &t) in kte.iter_mut().zip(&toks) {
                *k = qkv[t * c3 + c + e];
            }
        }
        // The shift mask as additions (0 or -100) per (query, key), where the window has one.
        let (labels, masked) = grid.labels(wr, wc);
        let mut mask = ws.take(if masked { n * n } else { 0 });
        for (row, &li) in mask.chunks_exact_mut(n).zip(&labels) {
            for (m, &lj) in row.iter_mut().zip(&labels) {
                *m = if lj != li { -100.0 } else { 0.0 };
            }
        }
        let mask = masked.then_some(&mask[..]);
        let mut logits = ws.take(n * n);
        for h in 0..heads {
            let seg = [Seg { a: 0, b: 0, k: d }];
            let kth = Rhs { data: &kt[h * d * n..], ld: n, n };
            own.gemm(kernels::strided(&q, &seg, n, (h * d, c)), kth, Epilogue::default(), &mut logits, |i| i * n);
            own.softmax_rows(&mut logits, n, Some(&bias[h * n * n..(h + 1) * n * n]), mask);
            let seg = [Seg { a: 0, b: 0, k: n }];
            let (lhs, vh) = (Lhs { data: &logits, rows: n, row: |i| i * n, segs: &seg }, Rhs { data: &v[h * d..], ld: c, n: d });
            // SAFETY: each window writes its own tokens' rows, each head its own columns.
            unsafe { own.gemm_shared(lhs, vh, Epilogue::default(), out, |i| toks[i] * c + h * d) };
        }
    });
}

/// [`window_attention`] on the gemm crate (the reference form): each window into its own
/// buffer, then scattered to its tokens' rows of `y`.
fn window_attention_gemm(grid: &WindowGrid, qkv: &[f32], bias: &[f32], y: &mut [f32]) {
    let WindowGrid { b, c, heads, nw, n, d, scale, .. } = *grid;
    let c3 = 3 * c;
    let results: Vec<(usize, Vec<f32>)> = (0..b * nw * nw)
        .into_par_iter()
        .map(|w_id| {
            let (bi, wr, wc) = grid.window(w_id);
            let toks: Vec<usize> = (0..n).map(|i| grid.orig(bi, wr, wc, i)).collect();
            // gather the window's q (scaled), k, v rows
            let mut qkv_w = vec![0.0f32; n * c3];
            for (i, &t) in toks.iter().enumerate() {
                qkv_w[i * c3..(i + 1) * c3].copy_from_slice(&qkv[t * c3..(t + 1) * c3]);
                for e in 0..c {
                    qkv_w[i * c3 + e] *= scale;
                }
            }
            let (labels, masked) = grid.labels(wr, wc);
            let mut out = vec![0.0f32; n * c];
            let mut logits = vec![0.0f32; n * n];
            for h in 0..heads {
                let hb = &bias[h * n * n..(h + 1) * n * n];
                let (q, k, v) =
                    (Mat::rows(&qkv_w[h * d..], c3), Mat::rows(&qkv_w[c + h * d..], c3), Mat::rows(&qkv_w[2 * c + h * d..], c3));
                attend(
                    &Head { q, k, v, n, m: n, d },
                    &mut logits,
                    MatMut::rows(&mut out[h * d..], c),
                    per_key(|i, j, l| {
                        let l = l + hb[i * n + j];
                        if masked && labels[i] != labels[j] {
                            l + -100.0
                        } else {
                            l
                        }
                    }),
                );
            }
            (w_id, out)
        })
        .collect();
    for (w_id, out) in results {
        let (bi, wr, wc) = grid.window(w_id);
        for i in 0..n {
            let t = grid.orig(bi, wr, wc, i);
            y[t * c..(t + 1) * c].copy_from_slice(&out[i * c..(i + 1) * c]);
        }
    }
}

/// The sizes of a masked MHA: `groups` independent groups of `n` queries and `m` keys, `heads`
/// heads of `d` channels.
#[derive(Clone, Copy, Debug)]
pub struct Heads {
    pub groups: usize,
    pub n: usize,
    pub m: usize,
    pub heads: usize,
    pub d: usize,
}

/// Masked MHA core over groups: `q [G,N,h*d]`, `k, v [G,M,h*d]`, masks `[G,N]` (optional) /
/// `[G,M]`. Rows without a valid key become uniform averages, by literally adding -1e10 in f32.
pub fn masked_attention([q, k, v]: [&[f32]; 3], (qmask, kmask): (Option<&[f32]>, &[f32]), sz: Heads, out: &mut [f32], cx: Cx) {
    let Heads { groups, n, m, heads, d } = sz;
    let ws = cx.ws;
    let hd = heads * d;
    let scale = 1.0 / (d as f32).sqrt();
    if let Some(own) = cx.own(ProductClass::Attention) {
        // Tasks of (group, head, block of up to 64 queries).
        let qb = 64.min(n);
        let blocks = n.div_ceil(qb);
        let o = SharedOut::new(&mut out[..groups * n * hd]);
        (0..groups * heads * blocks).into_par_iter().for_each(|task| {
            let (g, h, blk) = (task / (heads * blocks), (task / blocks) % heads, task % blocks);
            let (i0, rows) = (blk * qb, qb.min(n - blk * qb));
            let mut qs = ws.take(rows * d);
            for i in 0..rows {
                for e in 0..d {
                    qs[i * d + e] = q[(g * n + i0 + i) * hd + h * d + e] * scale;
                }
            }
            let mut kt = ws.take(d * m);
            for j in 0..m {
                for e in 0..d {
                    kt[e * m + j] = k[(g * m + j) * hd + h * d + e];
                }
            }
            let km = &kmask[g * m..(g + 1) * m];
            let mut logits = ws.take(rows * m);
            let seg = [Seg { a: 0, b: 0, k: d }];
            own.gemm(
                kernels::strided(&qs, &seg, rows, (0, d)),
                Rhs { data: &kt, ld: m, n: m },
                Epilogue::default(),
                &mut logits,
                |i| i * m,
            );
            for (i, row) in logits.chunks_exact_mut(m).enumerate() {
                let qmi = qmask.map_or(1.0, |qm| qm[g * n + i0 + i]);
                for (l, &kmj) in row.iter_mut().zip(km) {
                    *l += (-1e10f32) * (1.0 - qmi * kmj);
                }
            }
            own.softmax_rows(&mut logits, m, None, None);
            let seg = [Seg { a: 0, b: 0, k: m }];
            let vh = Rhs { data: &v[g * m * hd + h * d..], ld: hd, n: d };
            // SAFETY: tasks write disjoint (query rows, head columns).
            unsafe {
                own.gemm_shared(kernels::strided(&logits, &seg, rows, (0, m)), vh, Epilogue::default(), o, |i| {
                    (g * n + i0 + i) * hd + h * d
                })
            };
        });
        return;
    }
    out[..groups * n * hd].par_chunks_mut(n * hd).enumerate().for_each(|(g, og)| {
        let qg: Vec<f32> = q[g * n * hd..(g + 1) * n * hd].iter().map(|x| x * scale).collect();
        let (kg, vg) = (&k[g * m * hd..(g + 1) * m * hd], &v[g * m * hd..(g + 1) * m * hd]);
        let km = &kmask[g * m..(g + 1) * m];
        let qm: Vec<f32> = qmask.map_or(vec![1.0; n], |qm| qm[g * n..(g + 1) * n].to_vec());
        let mut logits = vec![0.0f32; n * m];
        for h in 0..heads {
            let (qh, kh, vh) = (Mat::rows(&qg[h * d..], hd), Mat::rows(&kg[h * d..], hd), Mat::rows(&vg[h * d..], hd));
            let head = Head { q: qh, k: kh, v: vh, n, m, d };
            attend(
                &head,
                &mut logits,
                MatMut::rows(&mut og[h * d..], hd),
                per_key(|i, j, l| l + (-1e10f32) * (1.0 - qm[i] * km[j])),
            );
        }
    });
}

/// Side of FG-MSA's relative-position bias table (section 7.6).
const TABLE: usize = 31;

/// One query's FG-MSA logits: `row[j] = row[j] * scale + bilinear(table, x = ri - pos[j].1,
/// y = ci - pos[j].0)`, with the sampler of `act::bilinear_zero_border` written for a table
/// padded with a ring of zeros (`(TABLE + 2)^2`): the same f32 operations in the same order, so
/// the values are bitwise those of the sampler (a unit test checks), but no branches, so the row
/// vectorises (the clamped floors are whole numbers in 0..=TABLE; a NaN becomes 0, as the
/// sampler's integer conversion makes it).
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2+fma", "x86_64+sse4.1"))]
fn deform_bias_row(row: &mut [f32], scale: f32, padded: &[f32], ri: f32, ci: f32, pos: &[f32]) {
    const PW: usize = TABLE + 2;
    let top_left = (TABLE) as f32; // the largest floor: `wp - 2` of the sampler
    for (j, l) in row.iter_mut().enumerate() {
        let (qx, qy) = ((ri - pos[2 * j + 1]) + 1.0, (ci - pos[2 * j]) + 1.0);
        let fx = qx.floor().max(0.0).min(top_left);
        let fy = qy.floor().max(0.0).min(top_left);
        let ax = (qx - fx).clamp(0.0, 1.0);
        let ay = (qy - fy).clamp(0.0, 1.0);
        // SAFETY: fx and fy are whole numbers in 0..=TABLE (never NaN: `max` drops it).
        let at = unsafe { fy.to_int_unchecked::<u32>() as usize * PW + fx.to_int_unchecked::<u32>() as usize };
        let (tl, tr, bl, br) = (padded[at], padded[at + 1], padded[at + PW], padded[at + PW + 1]);
        let top = tl + ax * (tr - tl);
        let bottom = bl + ax * (br - bl);
        *l = *l * scale + (top + ay * (bottom - top));
    }
}

/// FG-MSA attention: `q, k, v [B,H,W,C]`, `pos [B,g,H,W,2]`, `rpe [31*31, g]`.
pub fn deform_attention([q, k, v]: [&[f32]; 3], (pos, rpe): (&[f32], &[f32]), shape: &[usize], heads: usize, y: &mut [f32]) {
    let (b, h, w, c) = (shape[0], shape[1], shape[2], shape[3]);
    let d = c / heads;
    let t = h * w;
    let scale = (d as f32).powf(-0.5);
    let mut per_head: Vec<(usize, Vec<f32>)> = (0..b * heads)
        .into_par_iter()
        .map(|bg| {
            let (bi, g) = (bg / heads, bg % heads);
            // The head's bias table with a ring of zeros: `bilinear_zero_border`'s reads, without
            // its border tests.
            let mut padded = vec![0f32; (TABLE + 2) * (TABLE + 2)];
            for r in 0..TABLE {
                for col in 0..TABLE {
                    padded[(r + 1) * (TABLE + 2) + col + 1] = rpe[(r * TABLE + col) * heads + g];
                }
            }
            let p = &pos[bg * t * 2..][..t * 2];
            let base = bi * t * c + g * d;
            let mut logits = vec![0.0f32; t * t];
            let mut out = vec![0.0f32; t * d];
            let head =
                Head { q: Mat::rows(&q[base..], c), k: Mat::rows(&k[base..], c), v: Mat::rows(&v[base..], c), n: t, m: t, d };
            attend(&head, &mut logits, MatMut::rows(&mut out, d), |i, row| {
                // column x = ri - pos[j].1, row y = ci - pos[j].0 (no centring, section 7.6);
                // the scale applies to the product, after it (section 7.6)
                deform_bias_row(row, scale, &padded, (i / w) as f32, (i % w) as f32, p);
            });
            (bg, out)
        })
        .collect();
    per_head.sort_by_key(|x| x.0);
    for (bg, out) in per_head {
        let (bi, g) = (bg / heads, bg % heads);
        for i in 0..t {
            y[(bi * t + i) * c + g * d..][..d].copy_from_slice(&out[i * d..(i + 1) * d]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::act::bilinear_zero_border;
    use super::*;

    /// The padded, branch-free bias row gives bitwise the sampler's values, at positions inside,
    /// on and far outside the table, and at infinities and NaN.
    #[test]
    fn deform_bias_row_equals_the_sampler() {
        let mut seed = 17u64;
        let table = rnd(&mut seed, TABLE * TABLE);
        let mut padded = vec![0f32; (TABLE + 2) * (TABLE + 2)];
        for r in 0..TABLE {
            padded[(r + 1) * (TABLE + 2) + 1..][..TABLE].copy_from_slice(&table[r * TABLE..][..TABLE]);
        }
        let specials = [0.0, 1.0, -1.0, 15.5, 30.0, 31.0, 32.0, -40.0, 1e9, f32::INFINITY, f32::NEG_INFINITY, f32::NAN];
        let n = 300;
        let mut pos: Vec<f32> = rnd(&mut seed, 2 * n).iter().map(|v| v * 40.0).collect();
        for (i, s) in specials.iter().enumerate() {
            pos[2 * i] = *s;
            pos[2 * (n - 1 - i) + 1] = *s;
        }
        for (ri, ci) in [(0.0, 0.0), (7.0, 12.0), (15.0, 15.0)] {
            let products = rnd(&mut seed, n);
            let mut row = products.clone();
            deform_bias_row(&mut row, 0.125, &padded, ri, ci, &pos);
            for j in 0..n {
                let want = products[j] * 0.125 + bilinear_zero_border(&table, TABLE, TABLE, ri - pos[2 * j + 1], ci - pos[2 * j]);
                assert!(row[j].to_bits() == want.to_bits() || (row[j].is_nan() && want.is_nan()), "j {j}: {} vs {want}", row[j]);
            }
        }
    }

    fn rnd(seed: &mut u64, n: usize) -> Vec<f32> {
        (0..n)
            .map(|_| {
                *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((*seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
            })
            .collect()
    }

    /// Masked MHA against the definition (section 1) in f64, with rows that have no valid key
    /// (uniform averages), ragged query blocks (70 queries) and a head size of 42.
    #[test]
    fn masked_attention_matches_the_definition() {
        let ws = crate::cpu::workspace::Workspace::new();
        for kernels in crate::cpu::kernels::KernelSet::supported() {
            masked_attention_on(Cx { kernels, ws: &ws });
        }
    }

    fn masked_attention_on(cx: Cx) {
        let mut seed = 21u64;
        let (groups, n, m, heads, d) = (2, 70, 9, 3, 42);
        let hd = heads * d;
        let q = rnd(&mut seed, groups * n * hd);
        let k = rnd(&mut seed, groups * m * hd);
        let v = rnd(&mut seed, groups * m * hd);
        let qmask: Vec<f32> = (0..groups * n).map(|i| (i % 5 != 0) as u8 as f32).collect();
        let kmask: Vec<f32> = (0..groups * m).map(|i| (i % 3 != 1 && i >= m) as u8 as f32).collect();
        let mut got = vec![f32::NAN; groups * n * hd];
        masked_attention([&q, &k, &v], (Some(&qmask), &kmask), Heads { groups, n, m, heads, d }, &mut got, cx);
        let scale = 1.0 / (d as f64).sqrt();
        for g in 0..groups {
            for h in 0..heads {
                for i in 0..n {
                    let logits: Vec<f64> = (0..m)
                        .map(|j| {
                            let dot: f64 = (0..d)
                                .map(|e| q[(g * n + i) * hd + h * d + e] as f64 * scale * k[(g * m + j) * hd + h * d + e] as f64)
                                .sum();
                            // adding -1e10 in f32 absorbs the logit: a fully masked row is uniform
                            let valid = qmask[g * n + i] * kmask[g * m + j];
                            if valid == 0.0 {
                                -1e10
                            } else {
                                dot
                            }
                        })
                        .collect();
                    let mx = logits.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                    let ex: Vec<f64> = logits.iter().map(|l| (l - mx).exp()).collect();
                    let sum: f64 = ex.iter().sum();
                    for e in 0..d {
                        let want: f64 = (0..m).map(|j| ex[j] / sum * v[(g * m + j) * hd + h * d + e] as f64).sum();
                        let g_ = got[(g * n + i) * hd + h * d + e] as f64;
                        assert!(
                            (g_ - want).abs() < 1e-5,
                            "{}: group {g} head {h} query {i} channel {e}: {g_} vs {want}",
                            cx.kernels.name()
                        );
                    }
                }
            }
        }
    }
}
